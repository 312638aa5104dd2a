// Sweep specs in process (pipeline/study/sweep.hpp): the study's sweeps expand to the runs of
// docs/model.md section 12, the run identity is the resolved scene, and bad specs are refused
// with a message naming the problem. The binary's side (sweep plan, sweep run) is in
// tests/integration_sweep.cpp.
#include "db/database.hpp"
#include "pipeline/run/run.hpp"
#include "pipeline/study/runner.hpp"
#include "pipeline/study/sweep.hpp"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <unistd.h>

#include <cmath>
#include <algorithm>
#include <filesystem>
#include <fstream>
#include <map>
#include <set>
#include <stdexcept>
#include <string>
#include <tuple>
#include <vector>

namespace rubble {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;
using ::testing::AllOf;
using ::testing::HasSubstr;

const std::string kSweeps = std::string(RUBBLE_SOURCE_DIR) + "/sweeps/";

/// (core_radius, shell, interface, core) of a planned run.
using Strengths = std::tuple<double, double, double, double>;
Strengths strengths(const PlannedScene& r) {
    return {r.scene.core_radius, r.scene.cohesion.shell, r.scene.cohesion.interface,
            r.scene.cohesion.core};
}

std::set<std::string> ids(const SweepPlan& p) {
    std::set<std::string> out;
    for (const auto& r : p.runs) out.insert(r.run_id);
    return out;
}

/// The message expand_sweep throws for a spec, or "" if it expands.
std::string expand_error(const json& spec) {
    try {
        expand_sweep(spec);
    } catch (const std::invalid_argument& e) {
        return e.what();
    }
    return "";
}

/// A spec file in the test's temporary directory, removed at the end of the scope.
struct SpecFile {
    std::string path;
    explicit SpecFile(const std::string& text) {
        const auto* info = ::testing::UnitTest::GetInstance()->current_test_info();
        path = (fs::path(::testing::TempDir()) /
                (std::string("rubble_unit_sweep_") + info->name() + "_" + std::to_string(::getpid()) +
                 ".json"))
                   .string();
        std::ofstream(path) << text;
    }
    ~SpecFile() { fs::remove(path); }
};

/// The message load_sweep throws for a spec file's text, or "" if it loads.
std::string load_error(const std::string& text) {
    SpecFile f(text);
    try {
        load_sweep(f.path);
    } catch (const std::invalid_argument& e) {
        const std::string what = e.what();
        EXPECT_THAT(what, HasSubstr(f.path)) << "the error names the file";
        return what;
    }
    return "";
}

/// A small valid spec to break in one place at a time.
json good_spec() {
    return json::parse(R"({
        "name": "t",
        "base": {"particles": 200, "cohesion": {"shell": 0.1}},
        "grid": {"core_radius": [0.5, 0.7]},
        "zip": {"cohesion.interface": [0.05, 0.08], "cohesion.core": [0.01, 0.07]}
    })");
}

// --- the study's sweeps (docs/model.md section 12), each point on three packings -----------

/// The runs of the first replicate (packing seed 1) of a plan.
std::vector<PlannedScene> first_replicate(const SweepPlan& p) {
    std::vector<PlannedScene> out;
    for (const auto& r : p.runs)
        if (r.replicate == 0) out.push_back(r);
    return out;
}

TEST(StudySweeps, CoreSizeHasSevenPointsOnThreePackings) {
    const SweepPlan full = load_sweep(kSweeps + "core_size.json");
    EXPECT_EQ(full.name, "core_size");
    EXPECT_EQ(full.runs.size(), 21u);
    EXPECT_EQ(full.points, 7u);
    EXPECT_EQ(full.seeds, (std::vector<std::uint64_t>{1, 2, 3}));
    const auto p = first_replicate(full);
    ASSERT_EQ(p.size(), 7u);
    std::set<Strengths> got;
    for (const auto& r : p) {
        got.insert(strengths(r));
        EXPECT_EQ(r.scene.particles, 3000);
        EXPECT_EQ(r.scene.seed, 1u);
    }
    const std::set<Strengths> want{{0.5, 0.1, 0.05, 0.01}, {0.6, 0.1, 0.05, 0.01}, {0.7, 0.1, 0.05, 0.01},
                                   {0.8, 0.1, 0.05, 0.01}, {0.9, 0.1, 0.05, 0.01}, {0.0, 0.1, 0.1, 0.1},
                                   {0.0, 0.01, 0.01, 0.01}};
    EXPECT_EQ(got, want);
}

TEST(StudySweeps, CoreStrengthHasTwentyOnePointsWithTheStrengthsPairedNotCrossed) {
    const SweepPlan full = load_sweep(kSweeps + "core_strength.json");
    EXPECT_EQ(full.name, "core_strength");
    EXPECT_EQ(full.runs.size(), 63u);
    const auto p = first_replicate(full);
    ASSERT_EQ(p.size(), 21u);
    const std::vector<std::pair<double, double>> pairs{
        {0.05, 0.01}, {0.06, 0.03},  {0.07, 0.05}, {0.08, 0.07}, {0.095, 0.09},
        {0.11, 0.15}, {0.12, 0.20}, {0.13, 0.30}, {0.14, 0.40}, {0.15, 0.50}};
    // expansion order: the grid axis slowest, then the zipped pairs, then the extra point
    std::vector<Strengths> want;
    for (double rb : {0.5, 0.7})
        for (const auto& [i, c] : pairs) want.emplace_back(rb, 0.1, i, c);
    want.emplace_back(0.0, 0.1, 0.1, 0.1);
    std::vector<Strengths> got;
    for (const auto& r : p) got.push_back(strengths(r));
    EXPECT_EQ(got, want);
}

TEST(StudySweeps, EveryBodyIsSpunUpFromRestAndTheStartComparisonsRunsAreTheStudys) {
    // the fast start biases the ellipticity at critical (docs/study.md, "The start"): the
    // study's bodies start from rest, and the start comparison's runs from rest are then
    // the study's own runs of those points
    std::set<std::string> study = ids(load_sweep(kSweeps + "core_size.json"));
    study.merge(ids(load_sweep(kSweeps + "core_strength.json")));
    for (const char* f : {"core_size.json", "core_strength.json"})
        for (const auto& r : load_sweep(kSweeps + f).runs) {
            EXPECT_EQ(r.scene.spinup.start_fraction, 0.0) << f << " " << r.run_id;
            EXPECT_EQ(r.scene.spinup.omega0, 0.0) << f << " " << r.run_id;
        }
    const std::set<std::string> rest = ids(load_sweep(kSweeps + "start_bias.json"));
    EXPECT_EQ(rest.size(), 9u);
    for (const auto& id : rest) EXPECT_EQ(study.count(id), 1u) << id;
}

TEST(StudySweeps, TogetherTheyAreTwentyFiveDistinctPointsSharingThreeOnThreePackings) {
    const SweepPlan size = load_sweep(kSweeps + "core_size.json");
    const SweepPlan strength = load_sweep(kSweeps + "core_strength.json");
    EXPECT_EQ(ids(size).size(), 21u);
    EXPECT_EQ(ids(strength).size(), 63u);
    std::set<std::string> all = ids(size);
    all.merge(ids(strength));
    EXPECT_EQ(all.size(), 75u);
    // the shared runs are R_b 0.5 and 0.7 at (0.05, 0.01) and the homogeneous 0.1 aggregate
    std::set<Strengths> shared;
    const std::set<std::string> b = ids(strength);
    for (const auto& r : size.runs)
        if (b.count(r.run_id)) shared.insert(strengths(r));
    EXPECT_EQ(shared, (std::set<Strengths>{{0.5, 0.1, 0.05, 0.01}, {0.7, 0.1, 0.05, 0.01}, {0.0, 0.1, 0.1, 0.1}}));
}

// --- expansion and identity ----------------------------------------------------------------

TEST(SweepExpansion, RunIdIsTheResolvedScenesRunIdAndPointsNameTheAxisValues) {
    const SweepPlan p = expand_sweep(good_spec());
    ASSERT_EQ(p.runs.size(), 4u);
    for (const auto& r : p.runs) {
        EXPECT_EQ(r.run_id, run_id(r.scene));
        EXPECT_EQ(r.scene.particles, 200);
    }
    EXPECT_EQ(p.runs[0].point,
              (json{{"core_radius", 0.5}, {"cohesion.interface", 0.05}, {"cohesion.core", 0.01}}));
    EXPECT_EQ(point_text(p.runs[3].point), "cohesion.core=0.07 cohesion.interface=0.08 core_radius=0.7");
    EXPECT_EQ(point_text(json::object()), "(base)");
}

TEST(SweepExpansion, SameResolvedSceneIsOneRunHoweverItIsWritten) {
    // a grid point, an extra point repeating it, and 200.0 for 200: one run
    json spec = json::parse(R"({
        "name": "dup",
        "base": {"particles": 200.0, "core_radius": 0.5},
        "grid": {"core_radius": [0.5, 0.7]},
        "extra": [{"core_radius": 0.5}, {"particles": 200, "core_radius": 0.7}]
    })");
    const SweepPlan p = expand_sweep(spec);
    ASSERT_EQ(p.runs.size(), 2u);
    EXPECT_EQ(p.runs[0].scene.core_radius, 0.5);
    EXPECT_EQ(p.runs[1].scene.core_radius, 0.7);
    // the same scene in another sweep (base and axis swapped) has the same identity
    const SweepPlan q = expand_sweep(json::parse(R"({
        "name": "other", "base": {"particles": 200, "core_radius": 0.7}})"));
    ASSERT_EQ(q.runs.size(), 1u);
    EXPECT_EQ(q.runs[0].run_id, p.runs[1].run_id);
}

TEST(SweepExpansion, SpecWithoutAxesIsItsBaseScene) {
    const SweepPlan p = expand_sweep(json::parse(R"({"name": "one", "base": {"particles": 200}})"));
    ASSERT_EQ(p.runs.size(), 1u);
    EXPECT_EQ(p.runs[0].point, json::object());
    EXPECT_EQ(p.runs[0].scene.particles, 200);
}

TEST(SweepExpansion, ZipAlonePairsItsAxes) {
    json spec = good_spec();
    spec.erase("grid");
    const SweepPlan p = expand_sweep(spec);
    ASSERT_EQ(p.runs.size(), 2u);
    EXPECT_EQ(strengths(p.runs[0]), Strengths(0.0, 0.1, 0.05, 0.01));
    EXPECT_EQ(strengths(p.runs[1]), Strengths(0.0, 0.1, 0.08, 0.07));
}

TEST(SweepExpansion, NegativeZeroIsZeroOneRunOneIdentity) {
    // a sweep over 0.0 and -0.0 plans one run, the run of a scene that writes 0
    json spec = json::parse(R"({"name": "z", "base": {"particles": 200},
                                "grid": {"core_radius": [0.0, -0.0]}})");
    const SweepPlan p = expand_sweep(spec);
    ASSERT_EQ(p.runs.size(), 1u);
    EXPECT_FALSE(std::signbit(p.runs[0].scene.core_radius));
    const SweepPlan q = expand_sweep(json::parse(R"({"name": "z", "base": {"particles": 200, "core_radius": 0}})"));
    EXPECT_EQ(q.runs[0].run_id, p.runs[0].run_id);
    // every number key: -0.0 where 0 is allowed
    const Scene neg = parse_scene(json::parse(R"({"particles": 200, "spinup": {"omega0": -0.0}})"));
    const Scene pos = parse_scene(json::parse(R"({"particles": 200, "spinup": {"omega0": 0}})"));
    EXPECT_EQ(run_id(neg), run_id(pos));
    EXPECT_EQ(to_json(neg).dump(), to_json(pos).dump());
}

// --- replicates -------------------------------------------------------------------------

TEST(SweepReplicates, ACountRunsEveryPointOnThatManyPackingsReplicateMajor) {
    json spec = good_spec();
    spec["replicates"] = 3;
    const SweepPlan one = expand_sweep(good_spec());
    const SweepPlan p = expand_sweep(spec);
    ASSERT_EQ(p.runs.size(), 3 * one.runs.size());
    EXPECT_EQ(p.points, one.runs.size());
    EXPECT_EQ(p.seeds, (std::vector<std::uint64_t>{1, 2, 3}));
    std::set<std::string> distinct;
    for (std::size_t k = 0; k < p.runs.size(); ++k) {
        const PlannedScene& r = p.runs[k];
        const std::size_t point = k % one.runs.size(), rep = k / one.runs.size();
        EXPECT_EQ(r.replicate, static_cast<int>(rep));
        EXPECT_EQ(r.scene.seed, 1 + rep);
        EXPECT_EQ(r.point, one.runs[point].point); // the seed is not part of the point
        EXPECT_EQ(r.run_id, run_id(r.scene));
        // everything but the seed as the point's single run has it
        Scene same = r.scene;
        same.seed = one.runs[point].scene.seed;
        EXPECT_EQ(run_id(same), one.runs[point].run_id);
        distinct.insert(r.run_id);
    }
    EXPECT_EQ(distinct.size(), p.runs.size());
    // the first replicate is the run the spec without replicates plans: an existing run's
    // result is reused, not computed again
    for (std::size_t k = 0; k < one.runs.size(); ++k)
        EXPECT_EQ(p.runs[k].run_id, one.runs[k].run_id);
}

TEST(SweepReplicates, AListGivesTheSeedsAndTheBaseSeedStartsACount) {
    json spec = good_spec();
    spec["replicates"] = json::array({7, 3});
    SweepPlan p = expand_sweep(spec);
    EXPECT_EQ(p.seeds, (std::vector<std::uint64_t>{7, 3}));
    EXPECT_EQ(p.runs.front().scene.seed, 7u);
    EXPECT_EQ(p.runs.back().scene.seed, 3u);
    spec["replicates"] = 2;
    spec["base"]["seed"] = 10;
    p = expand_sweep(spec);
    EXPECT_EQ(p.seeds, (std::vector<std::uint64_t>{10, 11}));
    // a seed two sweeps share is one run: the replicates of a sweep that adds packings later
    // find the ones already computed
    json more = spec;
    more["name"] = "more";
    more["replicates"] = json::array({11, 12});
    const SweepPlan q = expand_sweep(more);
    EXPECT_EQ(q.runs.front().run_id, p.runs[p.runs.size() / 2].run_id);
}

TEST(SweepReplicates, AddingReplicatesToARecordedSweepKeepsItsDoneRunsAndAddsTheRest) {
    const std::string db_path = (fs::path(::testing::TempDir()) /
                                 ("rubble_unit_sweep_reps_" + std::to_string(::getpid()) + ".db"))
                                    .string();
    fs::remove(db_path);
    {
        Database db(db_path);
        const SweepPlan one = expand_sweep(good_spec());
        db.add_sweep(one.name, one.spec.dump(), planned_runs(one, "runs"));
        // the first point's run is done
        const auto claim = db.claim_run(one.name, "w", 60, 3);
        ASSERT_TRUE(claim);
        db.finish_run(claim->run_id, "w",
                      json{{"run_id", claim->run_id}, {"status", "completed"}, {"critical_spin", 1.2}}, {});
        // the same sweep asks for three packings: its spec changed, so it is replaced; the
        // done run is the first replicate of its point and is not run again
        json spec = good_spec();
        spec["replicates"] = 3;
        const SweepPlan three = expand_sweep(spec);
        db.add_sweep(three.name, three.spec.dump(), planned_runs(three, "runs"), true);
        const SweepStatus st = db.sweep_status(three.name);
        EXPECT_EQ(st.runs.size(), 3 * one.runs.size());
        EXPECT_EQ(st.done, 1);
        EXPECT_EQ(st.pending, static_cast<int>(3 * one.runs.size()) - 1);
        EXPECT_EQ(db.query("SELECT count(*) FROM runs").rows.at(0).at(0), 3 * one.runs.size());
        EXPECT_EQ(db.result(claim->run_id)->at("critical_spin"), 1.2);
        // its point has three replicates, one of them done
        const QueryResult q = db.critical_spin_stats(three.name);
        ASSERT_EQ(q.rows.size(), one.runs.size());
        const auto col = [&](const std::string& c) {
            return std::size_t(std::find(q.columns.begin(), q.columns.end(), c) - q.columns.begin());
        };
        int done_points = 0;
        for (const auto& row : q.rows) {
            EXPECT_EQ(row.at(col("replicates")), 3);
            done_points += row.at(col("n")).get<int>();
        }
        EXPECT_EQ(done_points, 1);
    }
    fs::remove(db_path);
    fs::remove(db_path + "-wal");
    fs::remove(db_path + "-shm");
}

TEST(SweepReplicates, BadReplicatesAreRefusedNamingTheValue) {
    for (const char* bad : {"0", "-2", "1.5", "\"3\"", "[]", "[1, 1]", "[-1]", "[2.5]", "{}", "1001"}) {
        json spec = good_spec();
        spec["replicates"] = json::parse(bad);
        try {
            expand_sweep(spec);
            ADD_FAILURE() << "accepted replicates " << bad;
        } catch (const std::invalid_argument& e) {
            EXPECT_THAT(e.what(), HasSubstr("replicates")) << bad;
        }
    }
    json spec = good_spec();
    spec["replicates"] = 2;
    spec["grid"]["seed"] = json::array({1, 2});
    try {
        expand_sweep(spec);
        ADD_FAILURE() << "accepted replicates with a seed axis";
    } catch (const std::invalid_argument& e) {
        EXPECT_THAT(e.what(), AllOf(HasSubstr("replicates"), HasSubstr("seed")));
    }
}

// --- bad specs (issue 5, item 5): each refused with a message naming the problem ----------

TEST(SweepSpecErrors, MalformedJsonNamesTheFileAndTheParserPosition) {
    const std::string e = load_error("{\"name\": \"t\",\n \"grid\": {\"core_radius\": [0.5, ]}}");
    EXPECT_THAT(e, AllOf(HasSubstr("malformed JSON"), HasSubstr("line 2")));
}

TEST(SweepSpecErrors, NamesThatCannotBeAKeyADirectoryAndAFileNameAreRefused) {
    for (const char* bad : {" ", "a\nb", "a b", "../up", "-x", "", "x/y"}) {
        json spec = good_spec();
        spec["name"] = bad;
        try {
            expand_sweep(spec);
            ADD_FAILURE() << "accepted the name " << json(bad).dump();
        } catch (const std::invalid_argument& e) {
            EXPECT_THAT(e.what(), HasSubstr("'name'")) << bad;
        }
    }
    for (const char* fine : {"core_size", "a.b-c_1", "2026"}) {
        json spec = good_spec();
        spec["name"] = fine;
        EXPECT_EQ(expand_sweep(spec).name, fine);
    }
}

TEST(SweepSpecErrors, ANumberTooLargeForADoubleNamesTheFile) {
    const std::string e = load_error(R"({"name": "t", "base": {"particles": 1e400}})");
    EXPECT_THAT(e, AllOf(HasSubstr("malformed JSON"), HasSubstr("number overflow")));
}

TEST(SweepSpecErrors, UnknownTopLevelKeyIsNamed) {
    json spec = good_spec();
    spec["gird"] = {{"core_radius", {0.5}}};
    EXPECT_THAT(expand_error(spec), HasSubstr("unknown key 'gird'"));
    EXPECT_THAT(load_error(spec.dump()), HasSubstr("unknown key 'gird'"));
}

TEST(SweepSpecErrors, UnknownKeyInTheBaseSceneIsNamed) {
    json spec = good_spec();
    spec["base"]["contact"] = {{"muu", 0.4}};
    EXPECT_THAT(expand_error(spec), HasSubstr("unknown key 'contact.muu'"));
}

TEST(SweepSpecErrors, EmptyAxisIsNamed) {
    json spec = good_spec();
    spec["grid"]["core_radius"] = json::array();
    EXPECT_THAT(expand_error(spec), AllOf(HasSubstr("'core_radius'"), HasSubstr("is empty")));
    json z = good_spec();
    z["zip"]["cohesion.core"] = json::array();
    // an empty zip axis is an empty axis (or of unequal length): refused either way
    EXPECT_THAT(expand_error(z), HasSubstr("cohesion.core"));
}

TEST(SweepSpecErrors, ZipAxesOfUnequalLengthAreNamedWithTheirLengths) {
    json spec = good_spec();
    spec["zip"]["cohesion.core"] = {0.01, 0.07, 0.09};
    EXPECT_THAT(expand_error(spec),
                AllOf(HasSubstr("equal lengths"), HasSubstr("'cohesion.interface' has 2"),
                      HasSubstr("'cohesion.core' has 3")));
}

TEST(SweepSpecErrors, CoreRadiusOutsideZeroOneIsRefusedNamingTheRun) {
    for (double bad : {1.0, 1.2, -0.1}) {
        json spec = good_spec();
        spec["grid"]["core_radius"] = {0.5, bad};
        const std::string e = expand_error(spec);
        EXPECT_THAT(e, AllOf(HasSubstr("core_radius"), HasSubstr("[0, 1)"))) << bad;
        EXPECT_THAT(e, HasSubstr("run ")) << "names the run point: " << e;
    }
    json base = good_spec();
    base.erase("grid");
    base["base"]["core_radius"] = 1.0;
    EXPECT_THAT(expand_error(base), AllOf(HasSubstr("scene.core_radius"), HasSubstr("[0, 1)")));
}

TEST(SweepSpecErrors, NegativeStrengthIsRefusedNamingTheKey) {
    json spec = good_spec();
    spec["zip"]["cohesion.core"] = {0.01, -0.07};
    EXPECT_THAT(expand_error(spec),
                AllOf(HasSubstr("cohesion.core"), HasSubstr("[0, 100]"), HasSubstr("-0.07")));
    json base = good_spec();
    base["base"]["cohesion"]["shell"] = -0.1;
    EXPECT_THAT(expand_error(base), AllOf(HasSubstr("cohesion.shell"), HasSubstr("[0, 100]")));
    json extra = good_spec();
    extra["extra"] = {{{"core_radius", 0.0}, {"cohesion.interface", -1e-3}}};
    EXPECT_THAT(expand_error(extra), AllOf(HasSubstr("cohesion.interface"), HasSubstr("[0, 100]")));
}

TEST(SweepSpecErrors, AxisThatNamesNoSceneKeyIsNamed) {
    json spec = good_spec();
    spec["grid"]["core_raduis"] = {0.5};
    EXPECT_THAT(expand_error(spec), AllOf(HasSubstr("grid axis 'core_raduis'"), HasSubstr("names no scene key")));
    // a section is not a key, nor is a key written the scene file's nested way
    json section = good_spec();
    section["zip"]["cohesion"] = {0.1, 0.2};
    EXPECT_THAT(expand_error(section), HasSubstr("zip axis 'cohesion' names no scene key"));
    json extra = good_spec();
    extra["extra"] = {{{"cohesion.cor", 0.1}}};
    EXPECT_THAT(expand_error(extra), HasSubstr("extra point key 'cohesion.cor' names no scene key"));
}

TEST(SweepSpecErrors, OtherMalformedSpecsAreRefused) {
    EXPECT_THAT(expand_error(json::array()), HasSubstr("must be a JSON object"));
    json noname = good_spec();
    noname.erase("name");
    EXPECT_THAT(expand_error(noname), HasSubstr("'name'"));
    json notarray = good_spec();
    notarray["grid"]["core_radius"] = 0.5;
    EXPECT_THAT(expand_error(notarray), HasSubstr("must be an array"));
    json both = good_spec();
    both["grid"]["cohesion.core"] = {0.01};
    EXPECT_THAT(expand_error(both), HasSubstr("appears in both grid and zip"));
    json extra = good_spec();
    extra["extra"] = {json::object()};
    EXPECT_THAT(expand_error(extra), HasSubstr("'extra' point must be a non-empty object"));
    json badtype = good_spec();
    badtype["grid"]["particles"] = {200, 2.5};
    EXPECT_THAT(expand_error(badtype), AllOf(HasSubstr("particles"), HasSubstr("integer")));
}

TEST(SweepSpecErrors, DuplicateKeyInASpecFileIsRefusedLikeInASceneFile) {
    // docs/scene.md: "A key given twice in one object is refused too"; the base of a sweep
    // is a scene, and nlohmann would silently keep the last value.
    EXPECT_THAT(load_error(R"({"name": "t", "base": {"particles": 200, "particles": 3000}})"),
                HasSubstr("duplicate key"));
    EXPECT_THAT(load_error(R"({"name": "t", "grid": {"core_radius": [0.5]}, "grid": {"core_radius": [0.7]}})"),
                HasSubstr("duplicate key"));
}

TEST(SweepSpecErrors, MissingFileIsNamed) {
    try {
        load_sweep("/nonexistent/rubble/spec.json");
        FAIL() << "no error";
    } catch (const std::exception& e) {
        EXPECT_THAT(std::string(e.what()), HasSubstr("/nonexistent/rubble/spec.json"));
    }
}

} // namespace
} // namespace rubble
