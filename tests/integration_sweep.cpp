// Sweeps with the real binary (issue 5): `rubble sweep plan` of the study's sweeps; bad specs
// refused before anything is written; `rubble sweep run` killed with SIGKILL and started
// again finishes with the results of an uninterrupted sweep; two runners at once run no run
// twice; a finished sweep is not run again; a run shared by two sweeps is computed once;
// several specs in one `sweep run` form one queue in their order; a
// failing run is retried up to --max-attempts and keeps its error; a run under an expired
// foreign lease is taken over; `rubble query` and `rubble sweep status` print what the
// database holds. Small scenes (200 grains, short protocol): a run takes a second or two.
#include "db/database.hpp"
#include "engine/checkpoint.hpp"
#include "pipeline/study/runner.hpp"
#include "pipeline/study/sweep.hpp"
#include "tests/process.hpp"
#include "tests/sweep_support.hpp"
#include "tests/support.hpp"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <fcntl.h>
#include <signal.h>
#include <sys/file.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <functional>
#include <map>
#include <set>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

namespace rubble {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;
using ::testing::AllOf;
using ::testing::HasSubstr;
using ::testing::Not;
using test::Child;
using test::Ran;
using test::read_text;
using test::run;
using test::spawn;
using test::wait_for;

using rubble::host_name; // the lease holder's name, as the runner writes it
using test::kBinary;
using test::kFastBase;
using test::longer_base;
using test::line_count;
using test::occurrences;
using test::run_ids;
using test::runs_table;
using test::RunRow;
using test::scalar;
using test::started;
using test::sweep_run_args;
using test::TempDir;
using test::worker_starts;
using test::write_spec;

const std::string kSweeps = std::string(RUBBLE_SOURCE_DIR) + "/sweeps/";

// --- sweep plan (issue 5, item 1) ----------------------------------------------------------

TEST(SweepPlanCommand, StudySweepsGiveSevenAndTwentyOnePointsOnThreePackingsAndTwentyFiveTogether) {
    TempDir tmp;
    const Ran size = run({kBinary, "sweep", "plan", kSweeps + "core_size.json"}, tmp.file("size"));
    ASSERT_EQ(size.code, 0) << size.err;
    EXPECT_THAT(size.out, HasSubstr("sweep core_size: 21 runs: 7 points x 3 replicates (seeds 1 2 3)\n"));
    const Ran strength = run({kBinary, "sweep", "plan", kSweeps + "core_strength.json"}, tmp.file("strength"));
    ASSERT_EQ(strength.code, 0) << strength.err;
    EXPECT_THAT(strength.out, HasSubstr("sweep core_strength: 63 runs: 21 points x 3 replicates (seeds 1 2 3)\n"));

    const Ran both = run({kBinary, "sweep", "plan", kSweeps + "core_size.json", kSweeps + "core_strength.json"},
                         tmp.file("both"));
    ASSERT_EQ(both.code, 0) << both.err;
    EXPECT_THAT(both.out, AllOf(HasSubstr("sweep core_size: 21 runs"), HasSubstr("sweep core_strength: 63 runs"),
                                HasSubstr("distinct runs: 75\n"),
                                HasSubstr("projected cost: "), HasSubstr("(75 runs, 3 packings)")));
    // every run line names a run of the in-process expansion, and the distinct ones are 75:
    // the 25 points three sweeps share, each on three packings
    std::set<std::string> printed;
    std::size_t lines = 0;
    std::istringstream in(both.out);
    for (std::string line; std::getline(in, line);)
        if (line.rfind("  ", 0) == 0) {
            ++lines;
            printed.insert(line.substr(2, line.find(' ', 2) - 2));
        }
    EXPECT_EQ(lines, 84u);
    std::set<std::string> expected;
    for (const auto& id : run_ids(kSweeps + "core_size.json")) expected.insert(id);
    for (const auto& id : run_ids(kSweeps + "core_strength.json")) expected.insert(id);
    EXPECT_EQ(printed, expected);
    EXPECT_EQ(printed.size(), 75u);
    // --brief: the counts and the cost, no run lines
    const Ran brief = run({kBinary, "sweep", "plan", "--brief", "--jobs", "2", kSweeps + "core_size.json"},
                          tmp.file("brief"));
    ASSERT_EQ(brief.code, 0) << brief.err;
    EXPECT_THAT(brief.out, AllOf(HasSubstr("21 runs"), HasSubstr("on 2 jobs")));
    EXPECT_THAT(brief.out, Not(HasSubstr("\n  ")));
}

// --- bad specs (issue 5, item 5) -----------------------------------------------------------

struct BadSpec {
    std::string what;    ///< the problem
    std::string text;    ///< the spec file
    std::string message; ///< what the error must say
};

std::vector<BadSpec> bad_specs() {
    auto spec = [](const std::function<void(json&)>& change) {
        json s{{"name", "bad"}, {"base", kFastBase}, {"grid", {{"core_radius", {0.5, 0.7}}}}};
        change(s);
        return s.dump(2);
    };
    return {
        {"malformed JSON", R"({"name": "bad", "grid": {"core_radius": [0.5, 0.7}})", "malformed JSON"},
        {"unknown key", spec([](json& s) { s["grids"] = s["grid"]; }), "unknown key 'grids'"},
        {"unknown scene key in the base", spec([](json& s) { s["base"]["spinup"]["omega_0"] = 1.0; }),
         "unknown key 'spinup.omega_0'"},
        {"empty axis", spec([](json& s) { s["grid"]["core_radius"] = json::array(); }),
         "grid axis 'core_radius' is empty"},
        {"zip axes of unequal length",
         spec([](json& s) { s["zip"] = {{"cohesion.interface", {0.05, 0.06}}, {"cohesion.core", {0.01}}}; }),
         "zip axes must have equal lengths"},
        {"core_radius 1", spec([](json& s) { s["grid"]["core_radius"] = {0.5, 1.0}; }),
         "scene.core_radius: must be in [0, 1), got 1"},
        {"core_radius negative", spec([](json& s) { s["grid"]["core_radius"] = {-0.2}; }),
         "scene.core_radius: must be in [0, 1)"},
        {"negative strength", spec([](json& s) { s["grid"]["cohesion.core"] = {0.01, -0.01}; }),
         "scene.cohesion.core: must be in [0, 100]"},
        {"axis naming no scene key", spec([](json& s) { s["grid"]["cohesion.coer"] = {0.01}; }),
         "grid axis 'cohesion.coer' names no scene key"},
    };
}

/// Every file under a directory with its content and modification time.
std::map<std::string, std::pair<std::string, fs::file_time_type>> snapshot(const fs::path& dir) {
    std::map<std::string, std::pair<std::string, fs::file_time_type>> out;
    for (const auto& e : fs::recursive_directory_iterator(dir))
        if (e.is_regular_file()) out[e.path().string()] = {read_text(e.path().string()), e.last_write_time()};
    return out;
}

TEST(SweepBadSpec, EachIsRefusedNamingTheProblemBeforeAnythingIsWritten) {
    TempDir tmp;
    // an existing database, which a refused spec must leave as it is
    const fs::path keep = tmp.dir / "existing";
    fs::create_directories(keep);
    const std::string existing = (keep / "results.db").string();
    {
        Database db(existing);
        PlannedRun r;
        r.run_id = "0123456789abcdef";
        r.scene_json = "{}";
        r.run_dir = (keep / "runs" / r.run_id).string();
        db.add_sweep("kept", R"({"name":"kept"})", {r});
    }
    const auto before = snapshot(keep);
    ASSERT_EQ(before.size(), 1u) << "only results.db (the WAL is checkpointed on close)";

    for (const BadSpec& b : bad_specs()) {
        SCOPED_TRACE(b.what);
        const std::string spec = tmp.file("bad.json");
        std::ofstream(spec) << b.text;
        const fs::path fresh = tmp.dir / "fresh";
        fs::remove_all(fresh);
        fs::create_directories(fresh);
        const std::string db = (fresh / "results.db").string();

        const Ran r = run(sweep_run_args(spec, db), tmp.file("run"));
        EXPECT_EQ(r.code, 1);
        EXPECT_THAT(r.err, AllOf(HasSubstr("rubble: error: "), HasSubstr(spec), HasSubstr(b.message)));
        EXPECT_THAT(r.out, Not(HasSubstr("start ")));
        EXPECT_TRUE(fs::is_empty(fresh)) << "nothing written: no database, no runs directory";

        const Ran onto = run(sweep_run_args(spec, existing), tmp.file("onto"));
        EXPECT_EQ(onto.code, 1);
        EXPECT_THAT(onto.err, HasSubstr(b.message));
        EXPECT_EQ(snapshot(keep), before) << "the existing database is untouched";

        const Ran plan = run({kBinary, "sweep", "plan", spec}, tmp.file("plan"));
        EXPECT_EQ(plan.code, 1);
        EXPECT_THAT(plan.err, HasSubstr(b.message));
    }
}

// --- a runner killed part-way (issue 5, item 2) --------------------------------------------

TEST(SweepRunner, KilledWithSigkillPartWayThenStartedAgainFinishesWithTheUninterruptedResults) {
    TempDir tmp;
    const json grid{{"core_radius", {0.5, 0.6, 0.7}}};
    // the uninterrupted sweep
    fs::create_directories(tmp.dir / "whole");
    const std::string whole_spec = write_spec(tmp, "kill", longer_base(), grid);
    const std::string whole_db = tmp.file("whole/results.db");
    const Ran whole = run(sweep_run_args(whole_spec, whole_db), tmp.file("whole"));
    ASSERT_EQ(whole.code, 0) << whole.out << whole.err;
    const auto reference = runs_table(whole_db);
    ASSERT_EQ(reference.size(), 3u);

    // the same sweep in another directory, killed while its second run is part-way
    fs::create_directories(tmp.dir / "cut");
    const std::string db = tmp.file("cut/results.db");
    const std::vector<std::string> ids = run_ids(whole_spec);
    const std::string runs = tmp.file("cut/runs");
    const Child runner = spawn(sweep_run_args(whole_spec, db), tmp.file("cut1"));
    const std::string second = runs + "/" + ids[1];
    const auto t0 = std::chrono::steady_clock::now();
    while (!(fs::exists(second + "/holds.csv") && line_count(second + "/holds.csv") >= 3)) {
        ASSERT_EQ(::waitpid(runner.pid, nullptr, WNOHANG), 0) << "the runner ended early: " << runner.out();
        ASSERT_LT(std::chrono::steady_clock::now() - t0, std::chrono::seconds(90)) << runner.out();
        std::this_thread::sleep_for(std::chrono::milliseconds(20));
    }
    ASSERT_EQ(::kill(runner.pid, SIGKILL), 0);
    int status = 0;
    ASSERT_EQ(::waitpid(runner.pid, &status, 0), runner.pid); // reaped, as a shell would
    ASSERT_TRUE(WIFSIGNALED(status) && WTERMSIG(status) == SIGKILL);
    EXPECT_FALSE(fs::exists(second + "/result.json")) << "killed part-way";

    // the database as the killed runner left it: one done, one under its (dead) lease, one pending
    {
        const auto t = runs_table(db);
        EXPECT_EQ(t.at(ids[0]).status, "done");
        EXPECT_EQ(t.at(ids[1]).status, "running");
        EXPECT_EQ(t.at(ids[2]).status, "pending");
        const Ran st = run({kBinary, "sweep", "status", "--db", db}, tmp.file("status"));
        EXPECT_EQ(st.code, 0);
        EXPECT_THAT(st.out, HasSubstr("sweep kill: 3 runs: done 1, running 1, failed 0, pending 1\n"));
        EXPECT_THAT(st.out, HasSubstr(ids[1] + "  running  attempts 1  lease " + host_name() + ":" +
                                      std::to_string(runner.pid) + ":1"));
    }

    // started again (default lease 60 s: the dead runner's lease is released at once)
    const auto r0 = std::chrono::steady_clock::now();
    const Ran again = run(sweep_run_args(whole_spec, db), tmp.file("cut2"));
    ASSERT_EQ(again.code, 0) << again.out << again.err;
    EXPECT_LT(std::chrono::steady_clock::now() - r0, std::chrono::seconds(50)) << "did not wait for the lease";
    EXPECT_EQ(started(again.out), (std::vector<std::string>{ids[1], ids[2]})) << again.out;
    EXPECT_THAT(again.out, HasSubstr("start " + ids[1] + " (attempt 1)"));

    const auto t = runs_table(db);
    ASSERT_EQ(t.size(), 3u);
    EXPECT_EQ(scalar(db, "SELECT count(*) FROM results"), 3);
    EXPECT_EQ(scalar(db, "SELECT count(DISTINCT run_id) FROM results"), 3);
    for (const auto& id : ids) {
        SCOPED_TRACE(id);
        const RunRow& r = t.at(id);
        const RunRow& ref = reference.at(id);
        EXPECT_EQ(r.status, "done");
        EXPECT_EQ(r.results, 1);
        EXPECT_EQ(r.attempts, 1) << "a released claim is not counted";
        EXPECT_EQ(r.critical_spin, ref.critical_spin);
        EXPECT_EQ(r.critical_hold, ref.critical_hold);
        EXPECT_EQ(r.state_digest, ref.state_digest);
        EXPECT_EQ(r.steps, ref.steps);
    }
    // the first run was not run again; the second resumed from a checkpoint
    EXPECT_EQ(worker_starts(runs + "/" + ids[0], ids[0]), 1u);
    EXPECT_EQ(worker_starts(runs + "/" + ids[2], ids[2]), 1u);
    const std::string log = read_text(second + "/run.log");
    EXPECT_EQ(worker_starts(second, ids[1]), 2u) << log;
    EXPECT_THAT(log, HasSubstr("signal at step")) << "the orphaned worker checkpointed on SIGTERM";
    EXPECT_THAT(log, HasSubstr("resuming from " + second + "/checkpoints/")) << log;
}

// --- two runners at once (issue 5, item 3) -------------------------------------------------

TEST(SweepRunner, TwoRunnersStartedAtOnceRunNoRunTwice) {
    TempDir tmp;
    const std::string spec = write_spec(tmp, "pair", kFastBase, {{"core_radius", {0.5, 0.6}}},
                                        {{"cohesion.interface", {0.05, 0.08}}, {"cohesion.core", {0.01, 0.07}}});
    const std::string db = tmp.file("results.db");
    const std::vector<std::string> ids = run_ids(spec);
    ASSERT_EQ(ids.size(), 4u);
    const Child a = spawn(sweep_run_args(spec, db), tmp.file("a"));
    const Child b = spawn(sweep_run_args(spec, db), tmp.file("b"));
    EXPECT_EQ(wait_for(a), 0) << a.out() << a.err();
    EXPECT_EQ(wait_for(b), 0) << b.out() << b.err();

    const std::vector<std::string> sa = started(a.out()), sb = started(b.out());
    std::multiset<std::string> all(sa.begin(), sa.end());
    all.insert(sb.begin(), sb.end());
    EXPECT_EQ(all, std::multiset<std::string>(ids.begin(), ids.end()))
        << "each run started once, by one runner\n" << a.out() << "\n" << b.out();
    EXPECT_FALSE(sa.empty()) << "both runners took part";
    EXPECT_FALSE(sb.empty()) << "both runners took part";

    const auto t = runs_table(db);
    ASSERT_EQ(t.size(), 4u);
    std::set<std::string> runners;
    for (const auto& id : ids) {
        SCOPED_TRACE(id);
        const RunRow& r = t.at(id);
        EXPECT_EQ(r.status, "done");
        EXPECT_EQ(r.attempts, 1);
        EXPECT_EQ(r.results, 1);
        EXPECT_EQ(worker_starts(r.run_dir, id), 1u) << read_text(r.run_dir + "/run.log");
        runners.insert(r.finished_by.substr(0, r.finished_by.rfind(':')));
    }
    EXPECT_EQ(runners, (std::set<std::string>{host_name() + ":" + std::to_string(a.pid),
                                              host_name() + ":" + std::to_string(b.pid)}));
}

// --- a finished sweep, a shared run --------------------------------------------------------

TEST(SweepRunner, FinishedSweepRunAgainDoesNothingAndSaysSo) {
    TempDir tmp;
    const std::string spec = write_spec(tmp, "again", kFastBase, {{"core_radius", {0.5, 0.7}}});
    const std::string db = tmp.file("results.db");
    const Ran first = run(sweep_run_args(spec, db), tmp.file("first"));
    ASSERT_EQ(first.code, 0) << first.out << first.err;
    EXPECT_THAT(first.out, HasSubstr("sweep again: 2 of 2 runs done, 0 failed, 0 pending"));
    const auto before = runs_table(db);
    std::map<std::string, std::string> logs;
    for (const auto& [id, r] : before) logs[id] = read_text(r.run_dir + "/run.log");

    const Ran second = run(sweep_run_args(spec, db), tmp.file("second"));
    EXPECT_EQ(second.code, 0) << second.err;
    EXPECT_THAT(second.out, HasSubstr("sweep again: all 2 runs done; nothing to do"));
    EXPECT_TRUE(started(second.out).empty()) << second.out;
    const auto after = runs_table(db);
    ASSERT_EQ(after.size(), 2u);
    for (const auto& [id, r] : after) {
        EXPECT_EQ(r.attempts, 1);
        EXPECT_EQ(r.recorded, before.at(id).recorded) << "the result was not recorded again";
        EXPECT_EQ(read_text(r.run_dir + "/run.log"), logs.at(id)) << "no worker was started";
    }
    const Ran st = run({kBinary, "sweep", "status", "--db", db}, tmp.file("status"));
    EXPECT_EQ(st.code, 0);
    EXPECT_THAT(st.out, HasSubstr("sweep again: 2 runs: done 2, running 0, failed 0, pending 0\n"));
    for (const auto& [id, r] : after) EXPECT_THAT(st.out, HasSubstr(id + "  done     attempts 1\n"));
}

TEST(SweepRunner, RunSharedByTwoSweepsIsComputedOnce) {
    TempDir tmp;
    const std::string spec_a = write_spec(tmp, "share_a", kFastBase, {{"core_radius", {0.5, 0.6}}});
    const std::string spec_b = write_spec(tmp, "share_b", kFastBase, {{"core_radius", {0.6, 0.7}}});
    const std::string db = tmp.file("results.db");
    const auto ida = run_ids(spec_a), idb = run_ids(spec_b);
    ASSERT_EQ(ida[1], idb[0]) << "R_b 0.6 is the same run in both";

    const Ran a = run(sweep_run_args(spec_a, db), tmp.file("a"));
    ASSERT_EQ(a.code, 0) << a.out << a.err;
    const Ran b = run(sweep_run_args(spec_b, db), tmp.file("b"));
    ASSERT_EQ(b.code, 0) << b.out << b.err;
    EXPECT_EQ(started(b.out), std::vector<std::string>{idb[1]}) << "only R_b 0.7 is computed\n" << b.out;
    EXPECT_THAT(b.out, HasSubstr("sweep share_b: done 1, running 0, failed 0, pending 1"))
        << "the shared run is done before share_b starts";

    const auto t = runs_table(db);
    EXPECT_EQ(t.size(), 3u);
    EXPECT_EQ(scalar(db, "SELECT count(*) FROM sweep_runs"), 4);
    EXPECT_EQ(scalar(db, "SELECT count(*) FROM results"), 3);
    EXPECT_EQ(t.at(ida[1]).attempts, 1);
    EXPECT_EQ(worker_starts(t.at(ida[1]).run_dir, ida[1]), 1u);
    // both sweeps' critical-spin tables have the shared run with its one result
    Database d(db);
    for (const std::string sweep : {"share_a", "share_b"}) {
        const QueryResult q = d.critical_spins(sweep);
        ASSERT_EQ(q.rows.size(), 2u) << sweep;
        const auto col = std::find(q.columns.begin(), q.columns.end(), "critical_spin") - q.columns.begin();
        for (const auto& row : q.rows) EXPECT_TRUE(row[std::size_t(col)].is_number()) << sweep;
    }
    // two sweeps in the database: query needs --sweep
    const Ran q = run({kBinary, "query", "--db", db}, tmp.file("q"));
    EXPECT_EQ(q.code, 1);
    EXPECT_THAT(q.err, HasSubstr("holds 2 sweeps; name one"));
}

TEST(SweepRunner, SeveralSpecsRunAsOneQueueInTheOrderGivenSharedRunsOnce) {
    TempDir tmp;
    const std::string spec_a = write_spec(tmp, "queue_a", kFastBase, {{"core_radius", {0.5, 0.6}}});
    const std::string spec_b = write_spec(tmp, "queue_b", kFastBase, {{"core_radius", {0.6, 0.7}}});
    const std::string db = tmp.file("results.db");
    const auto ida = run_ids(spec_a), idb = run_ids(spec_b);
    ASSERT_EQ(ida[1], idb[0]) << "R_b 0.6 is the same run in both";

    std::vector<std::string> args = sweep_run_args(spec_a, db);
    args.insert(args.begin() + 4, spec_b); // sweep run A B --db ...
    const Ran r = run(args, tmp.file("queue"));
    ASSERT_EQ(r.code, 0) << r.out << r.err;
    EXPECT_EQ(started(r.out), (std::vector<std::string>{ida[0], ida[1], idb[1]}))
        << "queue_a's runs, then queue_b's, the shared one once\n" << r.out;
    EXPECT_THAT(r.out, HasSubstr("sweeps queue_a, queue_b: done 3, running 0, failed 0, pending 0"));
    EXPECT_THAT(r.out, HasSubstr("sweep queue_a: 2 of 2 runs done, 0 failed, 0 pending"));
    EXPECT_THAT(r.out, HasSubstr("sweep queue_b: 2 of 2 runs done, 0 failed, 0 pending"));
    const auto t = runs_table(db);
    EXPECT_EQ(t.size(), 3u);
    EXPECT_EQ(scalar(db, "SELECT count(*) FROM sweep_runs"), 4);
    EXPECT_EQ(scalar(db, "SELECT count(*) FROM results"), 3);
    EXPECT_EQ(worker_starts(t.at(ida[1]).run_dir, ida[1]), 1u);

    // run again: nothing to do, for both
    const Ran again = run(args, tmp.file("again"));
    EXPECT_EQ(again.code, 0) << again.err;
    EXPECT_THAT(again.out, HasSubstr("sweeps queue_a, queue_b: all 3 runs done; nothing to do"));

    // a bad spec anywhere in the list: refused, naming it, before anything is written
    const std::string bad = tmp.file("bad.json");
    std::ofstream(bad) << R"({"name": "bad", "base": {"particles": 1}})";
    fs::create_directories(tmp.dir / "fresh");
    const std::string fresh = (tmp.dir / "fresh" / "results.db").string();
    std::vector<std::string> bad_args = sweep_run_args(spec_a, fresh);
    bad_args.insert(bad_args.begin() + 4, bad);
    const Ran refused = run(bad_args, tmp.file("refused"));
    EXPECT_EQ(refused.code, 1);
    EXPECT_THAT(refused.err, AllOf(HasSubstr("rubble: error: "), HasSubstr(bad)));
    EXPECT_TRUE(fs::is_empty(tmp.dir / "fresh")) << "nothing written";

    // the same sweep name twice is refused too, naming both files
    std::vector<std::string> twice = sweep_run_args(spec_a, fresh);
    twice.insert(twice.begin() + 4, spec_a);
    const Ran dup = run(twice, tmp.file("dup"));
    EXPECT_EQ(dup.code, 1);
    EXPECT_THAT(dup.err, HasSubstr("sweep name 'queue_a' is also the name of " + spec_a));
    EXPECT_TRUE(fs::is_empty(tmp.dir / "fresh"));
}

// --- a failing run -------------------------------------------------------------------------

TEST(SweepRunner, FailingRunIsRetriedUpToMaxAttemptsAndKeepsItsError) {
    TempDir tmp;
    // time.max_overlap 0.001, half the typical overlap (contact.overlap 0.002): the packing's
    // preparation (which honours the same guard) passes it, so rubble run exits 1
    const std::string spec = write_spec(tmp, "failing", kFastBase, {{"time.max_overlap", {0.05, 0.001}}});
    const std::string db = tmp.file("results.db");
    const auto ids = run_ids(spec);
    const std::string good = ids[0], bad = ids[1];

    const Ran r = run(sweep_run_args(spec, db, {"--max-attempts", "2"}), tmp.file("r1"));
    EXPECT_EQ(r.code, 1) << r.out << r.err;
    EXPECT_EQ(started(r.out), (std::vector<std::string>{good, bad, bad})) << r.out;
    EXPECT_EQ(occurrences(r.out, "fail  " + bad + ": exit 1"), 2u) << r.out;
    EXPECT_THAT(r.out, HasSubstr("sweep failing: 1 of 2 runs done, 1 failed, 0 pending"));
    auto t = runs_table(db);
    EXPECT_EQ(t.at(good).status, "done");
    EXPECT_EQ(t.at(good).attempts, 1);
    EXPECT_EQ(t.at(bad).status, "failed");
    EXPECT_EQ(t.at(bad).attempts, 2);
    EXPECT_EQ(t.at(bad).results, 0);
    EXPECT_THAT(t.at(bad).error, AllOf(HasSubstr("worker exited with status 1"), HasSubstr("run.log"),
                                       HasSubstr("above the limit 0.001")));
    EXPECT_EQ(occurrences(read_text(t.at(bad).run_dir + "/run.log"), "rubble: error: "), 2u);

    const Ran st = run({kBinary, "sweep", "status", "--db", db, "--sweep", "failing"}, tmp.file("st"));
    EXPECT_EQ(st.code, 0);
    EXPECT_THAT(st.out, HasSubstr("sweep failing: 2 runs: done 1, running 0, failed 1, pending 0\n"));
    EXPECT_THAT(st.out, HasSubstr(bad + "  failed   attempts 2  error: worker exited with status 1"));

    // at the limit: not tried again
    const Ran r2 = run(sweep_run_args(spec, db, {"--max-attempts", "2"}), tmp.file("r2"));
    EXPECT_EQ(r2.code, 1);
    EXPECT_TRUE(started(r2.out).empty()) << r2.out;
    EXPECT_EQ(runs_table(db).at(bad).attempts, 2);
    // a higher limit: one more try, the error kept
    const Ran r3 = run(sweep_run_args(spec, db, {"--max-attempts", "3"}), tmp.file("r3"));
    EXPECT_EQ(r3.code, 1);
    EXPECT_EQ(started(r3.out), std::vector<std::string>{bad}) << r3.out;
    t = runs_table(db);
    EXPECT_EQ(t.at(bad).attempts, 3);
    EXPECT_EQ(t.at(bad).status, "failed");
    EXPECT_THAT(t.at(bad).error, HasSubstr("above the limit 0.001"));
    EXPECT_EQ(t.at(good).attempts, 1);
}

// --- leases --------------------------------------------------------------------------------

TEST(SweepRunner, RunUnderAnExpiredForeignLeaseIsTakenOver) {
    TempDir tmp;
    const std::string spec = write_spec(tmp, "foreign", kFastBase, {{"core_radius", {0.5}}});
    const std::string db = tmp.file("results.db");
    // a worker on another host claimed the run and vanished; its lease ends in 3 s
    const SweepPlan plan = load_sweep(spec);
    {
        Database d(db);
        d.add_sweep(plan.name, plan.spec.dump(), planned_runs(plan, tmp.file("runs")));
        ASSERT_TRUE(d.claim_run(plan.name, "elsewhere.invalid:1:0", 3.0, 3).has_value());
    }
    const auto t0 = std::chrono::steady_clock::now();
    const Ran r = run(sweep_run_args(spec, db, {"--lease", "5"}), tmp.file("r"));
    ASSERT_EQ(r.code, 0) << r.out << r.err;
    EXPECT_GT(std::chrono::steady_clock::now() - t0, std::chrono::milliseconds(2500))
        << "waited for the foreign lease to expire";
    EXPECT_THAT(r.out, HasSubstr("start " + plan.runs[0].run_id + " (attempt 2)"));
    const RunRow row = runs_table(db).at(plan.runs[0].run_id);
    EXPECT_EQ(row.status, "done");
    EXPECT_EQ(row.attempts, 2);
    EXPECT_EQ(row.finished_by.rfind(host_name() + ":", 0), 0u) << row.finished_by;
}

// --- query (and the README's queries on a real sweep database) -----------------------------

/// CSV cells of one line (no quoted cells expected here).
TEST(SweepReplicatesCommand, ASweepThatGainsReplicatesIsReplacedOnAskingAndKeepsItsDoneRun) {
    TempDir tmp;
    const std::string db = tmp.file("results.db");
    const std::string spec = write_spec(tmp, "reps", kFastBase, {{"core_radius", {0.5}}});
    const Ran first = run(sweep_run_args(spec, db), tmp.file("first"));
    ASSERT_EQ(first.code, 0) << first.out << first.err;
    const std::string id = run_ids(spec).at(0);
    const auto stamp = fs::last_write_time(tmp.file("runs/" + id + "/result.json"));

    json more = json::parse(read_text(spec));
    more["replicates"] = 2;
    std::ofstream(spec) << more.dump(2) << "\n";
    // the recorded sweep has another spec: refused, and the message says how to go on
    const Ran refused = run(sweep_run_args(spec, db), tmp.file("refused"));
    EXPECT_NE(refused.code, 0);
    EXPECT_THAT(refused.err, AllOf(HasSubstr("reps"), HasSubstr("--replace")));
    // --replace: the second packing is run, the first is not run again
    const Ran replaced = run(sweep_run_args(spec, db, {"--replace"}), tmp.file("replaced"));
    ASSERT_EQ(replaced.code, 0) << replaced.out << replaced.err;
    EXPECT_EQ(fs::last_write_time(tmp.file("runs/" + id + "/result.json")), stamp);
    Database d(db);
    const SweepStatus st = d.sweep_status("reps");
    EXPECT_EQ(st.runs.size(), 2u);
    EXPECT_EQ(st.done, 2);
    const QueryResult q = d.critical_spin_stats("reps");
    ASSERT_EQ(q.rows.size(), 1u);
    const auto n = std::find(q.columns.begin(), q.columns.end(), "n") - q.columns.begin();
    EXPECT_EQ(q.rows[0][std::size_t(n)], 2);
    // and query --stats prints it
    const Ran stats = run({kBinary, "query", "--db", db, "--stats", "--format", "csv"}, tmp.file("stats"));
    ASSERT_EQ(stats.code, 0) << stats.err;
    EXPECT_THAT(stats.out, AllOf(HasSubstr("critical_spin_stderr"), HasSubstr("reps,")));
}

TEST(SweepQuery, CsvMatchesTheDatabaseAndTheRunDirectories) {
    TempDir tmp;
    // named core_size so that db/README.md's queries apply as written
    const std::string spec = write_spec(tmp, "core_size", kFastBase, {{"core_radius", {0.5, 0.7}}});
    const std::string db = tmp.file("results.db");
    const Ran r = run(sweep_run_args(spec, db), tmp.file("r"));
    ASSERT_EQ(r.code, 0) << r.out << r.err;

    Database d(db);
    const QueryResult want = d.critical_spins("core_size");
    ASSERT_EQ(want.rows.size(), 2u);
    const Ran q = run({kBinary, "query", "--db", db, "--format", "csv"}, tmp.file("q"));
    ASSERT_EQ(q.code, 0) << q.err;
    std::istringstream in(q.out);
    std::string line;
    std::getline(in, line);
    std::vector<std::string> header = test::csv_cells(line);
    EXPECT_EQ(header, want.columns);
    std::size_t k = 0;
    for (; std::getline(in, line); ++k) {
        ASSERT_LT(k, want.rows.size()) << q.out;
        const auto cells = test::csv_cells(line);
        ASSERT_EQ(cells.size(), want.columns.size()) << line;
        for (std::size_t c = 0; c < cells.size(); ++c) {
            const json& v = want.rows[k][c];
            SCOPED_TRACE(want.columns[c]);
            if (v.is_null())
                EXPECT_EQ(cells[c], "");
            else if (v.is_string())
                EXPECT_EQ(cells[c], v.get<std::string>());
            else if (v.is_number_integer())
                EXPECT_EQ(std::stoll(cells[c]), v.get<std::int64_t>());
            else
                EXPECT_EQ(std::stod(cells[c]), v.get<double>()) << "exact: " << cells[c];
        }
    }
    EXPECT_EQ(k, want.rows.size());

    // the database holds what the run directories hold
    const auto col = [&](const std::string& name) {
        return std::size_t(std::find(want.columns.begin(), want.columns.end(), name) - want.columns.begin());
    };
    for (const auto& row : want.rows) {
        const std::string id = row[col("run_id")].get<std::string>();
        const json result = json::parse(read_text(tmp.file("runs/" + id + "/result.json")));
        EXPECT_EQ(row[col("critical_spin")].get<double>(), result["critical_spin"].get<double>());
        EXPECT_EQ(row[col("state_digest")].get<std::string>(), result["state_digest"].get<std::string>());
        EXPECT_EQ(row[col("eps_at_critical")].get<double>(), result["eps_at_critical"].get<double>());
        EXPECT_EQ(row[col("status")].get<std::string>(), "done");
        const std::size_t holds = line_count(tmp.file("runs/" + id + "/holds.csv")) - 1;
        EXPECT_EQ(scalar(db, "SELECT count(*) FROM holds WHERE run_id = '" + id + "'"), std::int64_t(holds));
    }

    // query --patterns: each run's failure-pattern labels as result.json gives them, and
    // its last hold's measures as holds.csv gives them
    const Ran pq = run({kBinary, "query", "--db", db, "--patterns", "--format", "json"}, tmp.file("pq"));
    ASSERT_EQ(pq.code, 0) << pq.err;
    const json patterns = json::parse(pq.out);
    ASSERT_EQ(patterns.size(), 2u);
    for (const json& p : patterns) {
        const std::string id = p.at("run_id").get<std::string>();
        const json result = json::parse(read_text(tmp.file("runs/" + id + "/result.json")));
        EXPECT_EQ(p.at("failure_pattern"), result.at("failure_pattern")) << id;
        EXPECT_EQ(p.at("pattern_at_critical"), result.at("pattern_at_critical")) << id;
        EXPECT_EQ(p.at("end_hold"), result.at("pattern").at("end").at("hold")) << id;
        EXPECT_NEAR(p.at("disp_p90").get<double>(),
                    result.at("pattern").at("end").at("disp_p90").get<double>(), 1e-9) << id;
    }
    const Ran both = run({kBinary, "query", "--db", db, "--patterns", "--stats"}, tmp.file("both"));
    EXPECT_NE(both.code, 0);
    EXPECT_THAT(both.err, HasSubstr("--patterns: not with --stats"));

    // --format json and --sql give the same values
    const Ran j = run({kBinary, "query", "--db", db, "--format", "json", "--sql",
                       "SELECT run_id, critical_spin FROM results ORDER BY run_id"},
                      tmp.file("j"));
    ASSERT_EQ(j.code, 0) << j.err;
    const json arr = json::parse(j.out);
    ASSERT_EQ(arr.size(), 2u);
    for (const auto& o : arr)
        EXPECT_EQ(o["critical_spin"].get<double>(),
                  json::parse(read_text(tmp.file("runs/" + o["run_id"].get<std::string>() + "/result.json")))
                      ["critical_spin"]
                          .get<double>());

    // db/README.md's first query with the plain sqlite3 shell on this real database
    // (tests/unit_db.cpp runs every README query on a synthetic one)
    if (std::system("command -v sqlite3 > /dev/null 2>&1") != 0) GTEST_SKIP() << "no sqlite3 shell";
    const std::string readme = read_text(std::string(RUBBLE_SOURCE_DIR) + "/db/README.md");
    const std::size_t p = readme.find("```sql\n");
    ASSERT_NE(p, std::string::npos);
    const std::string sql = readme.substr(p + 7, readme.find("```", p + 7) - p - 7);
    ASSERT_THAT(sql, HasSubstr("FROM critical_spins WHERE sweep = 'core_size'"));
    std::ofstream(tmp.file("q1.sql")) << sql;
    const Ran sh = run({"/bin/sh", "-c", "sqlite3 -bail -csv '" + db + "' < '" + tmp.file("q1.sql") + "'"},
                       tmp.file("sh"));
    ASSERT_EQ(sh.code, 0) << sh.err;
    std::istringstream rows(sh.out);
    k = 0;
    for (; std::getline(rows, line); ++k) {
        ASSERT_LT(k, want.rows.size()) << sh.out;
        const auto cells = test::csv_cells(line); // core_radius, interface, core, critical_spin, eps, mode, status
        ASSERT_EQ(cells.size(), 7u) << line;
        EXPECT_EQ(std::stod(cells[0]), want.rows[k][col("core_radius")].get<double>());
        EXPECT_NEAR(std::stod(cells[3]), want.rows[k][col("critical_spin")].get<double>(), 1e-12);
        EXPECT_EQ(cells[6], "done");
    }
    EXPECT_EQ(k, 2u);
}

// --- the run directory lock the restart relies on ------------------------------------------

TEST(SweepRunDirectoryLock, WorkerThatWaitedOnTheLockResumesFromTheNewestCheckpoint) {
    // After a runner is killed, its orphaned worker writes a last checkpoint (SIGTERM) while
    // the successor's worker waits on the run directory's lock (pipeline/run/run.cpp: "a second
    // one waits here until the first has gone ... finishing its last checkpoint"). The
    // successor should then resume from that checkpoint, not from one listed before it
    // waited. Here the test holds the lock while the newer checkpoint appears.
    TempDir tmp;
    const std::string scene = tmp.file("scene.json");
    std::ofstream(scene) << longer_base().dump();
    const std::string packings = tmp.file("packings"), x = tmp.file("x"), y = tmp.file("y");
    auto run_args = [&](const std::string& out, int stop) {
        return std::vector<std::string>{kBinary, "run", scene, "--out", out, "--packings", packings,
                                        "--threads", "1", "--checkpoint-minutes", "0",
                                        "--stop-at-step", std::to_string(stop)};
    };
    const Ran a = run(run_args(x, 3000), tmp.file("a"));
    ASSERT_EQ(a.code, 75) << a.out << a.err;
    fs::copy(x, y, fs::copy_options::recursive);
    const Ran b = run(run_args(y, 6000), tmp.file("b"));
    ASSERT_EQ(b.code, 75) << b.out << b.err;
    ASSERT_TRUE(fs::exists(y + "/checkpoints/" + checkpoint_name(6000)));

    const int fd = ::open((x + "/.lock").c_str(), O_RDWR | O_CREAT | O_CLOEXEC, 0644); // not inherited
    ASSERT_GE(fd, 0);
    ASSERT_EQ(::flock(fd, LOCK_EX), 0);
    const Child c = spawn(run_args(x, 6100), tmp.file("c"));
    std::this_thread::sleep_for(std::chrono::milliseconds(1500)); // it starts and waits on the lock
    ASSERT_EQ(::waitpid(c.pid, nullptr, WNOHANG), 0) << "it waits on the lock";
    // meanwhile the first process writes its last checkpoint
    fs::copy_file(y + "/checkpoints/" + checkpoint_name(6000), x + "/checkpoints/" + checkpoint_name(6000));
    ::close(fd);
    EXPECT_EQ(wait_for(c), 75) << c.out() << c.err();
    EXPECT_THAT(c.out(), HasSubstr("resuming from " + x + "/checkpoints/" + checkpoint_name(6000)))
        << "resumed from a checkpoint listed before it took the lock:\n" << c.out();
}

} // namespace
} // namespace rubble
