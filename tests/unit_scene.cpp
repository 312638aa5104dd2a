#include "pipeline/scene/scene.hpp"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <unistd.h>

#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <functional>
#include <limits>
#include <sstream>
#include <string>
#include <vector>

namespace rubble {
namespace {

using nlohmann::json;
using ::testing::HasSubstr;
using ::testing::Not;

/// The message parse_scene throws for j, or "" if it parses.
std::string parse_error(const json& j) {
    try {
        parse_scene(j);
    } catch (const std::invalid_argument& e) {
        return e.what();
    }
    return "";
}

/// Every leaf of a scene JSON as (json pointer, value), in key order.
void leaves(const json& j, const std::string& prefix,
            std::vector<std::pair<std::string, json>>& out) {
    for (const auto& [name, v] : j.items()) {
        if (v.is_object())
            leaves(v, prefix + "/" + name, out);
        else
            out.emplace_back(prefix + "/" + name, v);
    }
}

std::vector<std::pair<std::string, json>> leaves(const json& j) {
    std::vector<std::pair<std::string, json>> out;
    leaves(j, "", out);
    return out;
}

std::string read_text(const std::string& path) {
    std::ifstream in(path);
    std::stringstream ss;
    ss << in.rdbuf();
    return ss.str();
}

/// A file in the test's temporary directory, removed at the end of the scope.
struct TempFile {
    std::string path;
    TempFile(const std::string& name, const std::string& text)
        : path(::testing::TempDir() + "rubble_unit_scene_" + name) {
        std::ofstream(path) << text;
    }
    ~TempFile() { std::filesystem::remove(path); }
};

TEST(SceneDefaults, AreTheStudysValues) {
    const Scene s;
    EXPECT_EQ(s.particles, 3000);
    EXPECT_EQ(s.core_radius, 0.0);
    EXPECT_EQ(s.spinup.omega0, 0.0);
    EXPECT_EQ(s.spinup.d_omega, 5.5e-3);
    EXPECT_EQ(s.spinup.hold_time, 1.95);
    EXPECT_EQ(s.cohesion.shell, 0.1);
    EXPECT_EQ(s.cohesion.interface, 0.1);
    EXPECT_EQ(s.cohesion.core, 0.1);
    EXPECT_EQ(s.contact.mu, 0.5);
    EXPECT_EQ(s.contact.mu_r, 0.8);
    EXPECT_EQ(s.contact.eta_r, 0.3);
    EXPECT_EQ(s.contact.friction_angle, 35.0);
    EXPECT_EQ(s.grains.size_ratio, 1.4);
    EXPECT_EQ(s.grains.filling_fraction, 0.63);
    EXPECT_EQ(s.gravity.method, "tree");
}

TEST(SceneParse, EmptyObjectGivesDefaults) {
    EXPECT_EQ(parse_scene(json::object()), Scene{});
}

TEST(SceneParse, ReadsNestedValues) {
    const Scene s = parse_scene(json::parse(R"({
        "particles": 500, "seed": 7, "core_radius": 0.5,
        "cohesion": {"core": 0.01, "interface": 0.05},
        "spinup": {"omega0": 0.9, "hold_time": 0.5},
        "gravity": {"method": "tree", "theta": 0.7}
    })"));
    EXPECT_EQ(s.particles, 500);
    EXPECT_EQ(s.seed, 7u);
    EXPECT_EQ(s.core_radius, 0.5);
    EXPECT_EQ(s.cohesion.core, 0.01);
    EXPECT_EQ(s.cohesion.interface, 0.05);
    EXPECT_EQ(s.cohesion.shell, 0.1);
    EXPECT_EQ(s.spinup.omega0, 0.9);
    EXPECT_EQ(s.spinup.hold_time, 0.5);
    EXPECT_EQ(s.spinup.d_omega, 5.5e-3);
    EXPECT_EQ(s.gravity.method, "tree");
    EXPECT_EQ(s.gravity.theta, 0.7);
}

TEST(SceneParse, RefusesANonObject) {
    EXPECT_EQ(parse_error(json::array()), "scene: must be an object, got []");
    EXPECT_EQ(parse_error(json(3)), "scene: must be an object, got 3");
    EXPECT_EQ(parse_error(json()), "scene: must be an object, got null");
}

TEST(SceneParse, RefusesAnUnknownKeyAndSuggestsTheCloseOne) {
    EXPECT_EQ(parse_error(json::parse(R"({"contact": {"muu": 0.5}})")),
              "scene: unknown key 'contact.muu'; did you mean 'contact.mu'?");
    EXPECT_EQ(parse_error(json::parse(R"({"grains": {"filing_fraction": 0.6}})")),
              "scene: unknown key 'grains.filing_fraction'; did you mean "
              "'grains.filling_fraction'?");
    // a right name in the wrong section
    EXPECT_EQ(parse_error(json::parse(R"({"hold_time": 1})")),
              "scene: unknown key 'hold_time'; did you mean 'spinup.hold_time'?");
    EXPECT_EQ(parse_error(json::parse(R"({"spinup": {"mu": 0.5}})")),
              "scene: unknown key 'spinup.mu'; did you mean 'contact.mu'?");
    // a misspelt section
    EXPECT_EQ(parse_error(json::parse(R"({"contakt": {"mu": 0.5}})")),
              "scene: unknown key 'contakt'; did you mean 'contact'?");
}

TEST(SceneParse, RefusesAnUnknownKeyWithoutAFarFetchedSuggestion) {
    EXPECT_EQ(parse_error(json::parse(R"({"colour": "red"})")), "scene: unknown key 'colour'");
    EXPECT_EQ(parse_error(json::parse(R"({"contact": {"youngs_modulus": 1e7}})")),
              "scene: unknown key 'contact.youngs_modulus'");
}

TEST(SceneParse, RefusesDottedKeys) {
    EXPECT_THAT(parse_error(json::parse(R"({"contact.mu": 0.5})")),
                HasSubstr("scene: key 'contact.mu' contains '.'"));
}

TEST(SceneParse, RefusesAWrongTypeNamingKeyAndValue) {
    EXPECT_EQ(parse_error(json::parse(R"({"spinup": {"hold_time": "abc"}})")),
              "scene.spinup.hold_time: must be a number, got \"abc\"");
    EXPECT_EQ(parse_error(json::parse(R"({"contact": {"mu": true}})")),
              "scene.contact.mu: must be a number, got true");
    EXPECT_EQ(parse_error(json::parse(R"({"core_radius": null})")),
              "scene.core_radius: must be a number, got null");
    EXPECT_EQ(parse_error(json::parse(R"({"gravity": {"method": 1}})")),
              "scene.gravity.method: must be a string, got 1");
    EXPECT_EQ(parse_error(json::parse(R"({"particles": {"n": 3}})")),
              "scene.particles: must be an integer, got {\"n\":3}");
}

TEST(SceneParse, RefusesASectionThatIsNotAnObject) {
    EXPECT_EQ(parse_error(json::parse(R"({"cohesion": 0.1})")),
              "scene.cohesion: must be an object, got 0.1");
    EXPECT_EQ(parse_error(json::parse(R"({"spinup": [1, 2]})")),
              "scene.spinup: must be an object, got [1,2]");
}

TEST(SceneParse, IntegersMustBeIntegers) {
    EXPECT_EQ(parse_error(json::parse(R"({"particles": 2.5})")),
              "scene.particles: must be an integer, got 2.5");
    EXPECT_EQ(parse_error(json::parse(R"({"spinup": {"samples": 1.5}})")),
              "scene.spinup.samples: must be an integer, got 1.5");
    EXPECT_EQ(parse_error(json::parse(R"({"seed": 1.5})")),
              "scene.seed: must be an integer, got 1.5");
    EXPECT_EQ(parse_error(json::parse(R"({"particles": 3e9})")),
              "scene.particles: must be in [10, 1e+07], got 3000000000.0");
    // an integral value written as a float is that integer
    EXPECT_EQ(parse_scene(json::parse(R"({"particles": 3000.0})")).particles, 3000);
}

TEST(SceneParse, SeedIsAnyUnsigned64BitInteger) {
    EXPECT_EQ(parse_error(json::parse(R"({"seed": -1})")), "scene.seed: must be >= 0, got -1");
    EXPECT_EQ(parse_scene(json::parse(R"({"seed": 18446744073709551615})")).seed,
              std::numeric_limits<std::uint64_t>::max());
    EXPECT_EQ(parse_scene(json::parse(R"({"seed": 0})")).seed, 0u);
    EXPECT_THAT(parse_error(json::parse(R"({"seed": 1e20})")),
                HasSubstr("scene.seed: must be <= 18446744073709551615, got 1e+20"));
}

TEST(SceneParse, RefusesOutOfRangeValuesNamingKeyRangeAndValue) {
    const std::vector<std::pair<std::string, std::string>> cases = {
        {R"({"particles": 1})", "scene.particles: must be in [10, 1e+07], got 1"},
        {R"({"core_radius": 1.2})", "scene.core_radius: must be in [0, 1), got 1.2"},
        {R"({"core_radius": 1})", "scene.core_radius: must be in [0, 1), got 1"},
        {R"({"core_radius": -0.1})", "scene.core_radius: must be in [0, 1), got -0.1"},
        {R"({"cohesion": {"shell": -0.1}})", "scene.cohesion.shell: must be in [0, 100], got -0.1"},
        {R"({"cohesion": {"interface": -1}})", "scene.cohesion.interface: must be in [0, 100], got -1"},
        {R"({"cohesion": {"core": -0.1}})", "scene.cohesion.core: must be in [0, 100], got -0.1"},
        {R"({"spinup": {"omega0": -0.1}})", "scene.spinup.omega0: must be in [0, 10], got -0.1"},
        {R"({"spinup": {"d_omega": 0}})", "scene.spinup.d_omega: must be in (0, 0.1], got 0"},
        {R"({"spinup": {"hold_time": -1.0}})", "scene.spinup.hold_time: must be in [0.01, 1000], got -1.0"},
        {R"({"spinup": {"samples": 0}})", "scene.spinup.samples: must be >= 1, got 0"},
        {R"({"stop": {"holds_after_failure": -1}})",
         "scene.stop.holds_after_failure: must be >= 0, got -1"},
        {R"({"failure": {"deficit": 0}})", "scene.failure.deficit: must be in [0.01, 10], got 0"},
        {R"({"failure": {"mass_loss": 1}})", "scene.failure.mass_loss: must be in [1e-05, 0.5], got 1"},
        {R"({"grains": {"size_ratio": 0.9}})", "scene.grains.size_ratio: must be >= 1, got 0.9"},
        {R"({"grains": {"filling_fraction": 0}})",
         "scene.grains.filling_fraction: must be in (0, 0.74], got 0"},
        {R"({"grains": {"filling_fraction": 0.75}})",
         "scene.grains.filling_fraction: must be in (0, 0.74], got 0.75"},
        {R"({"contact": {"overlap": 0.06}})",
         "scene.contact.overlap: must be in [1e-05, 0.05], got 0.06"},
        {R"({"contact": {"overlap": 0}})", "scene.contact.overlap: must be in [1e-05, 0.05], got 0"},
        {R"({"contact": {"restitution": 0}})",
         "scene.contact.restitution: must be in [0.01, 1], got 0"},
        {R"({"contact": {"restitution": 1.1}})",
         "scene.contact.restitution: must be in [0.01, 1], got 1.1"},
        {R"({"contact": {"mu": -0.1}})", "scene.contact.mu: must be in [0, 10], got -0.1"},
        {R"({"contact": {"mu_r": -0.1}})", "scene.contact.mu_r: must be in [0, 10], got -0.1"},
        {R"({"contact": {"eta_r": -0.1}})", "scene.contact.eta_r: must be in [0, 10], got -0.1"},
        {R"({"contact": {"kt_ratio": 0}})", "scene.contact.kt_ratio: must be in (0, 1], got 0"},
        {R"({"contact": {"kt_ratio": 1.5}})", "scene.contact.kt_ratio: must be in (0, 1], got 1.5"},
        {R"({"contact": {"friction_angle": 90}})",
         "scene.contact.friction_angle: must be in (0, 90), got 90"},
        {R"({"contact": {"friction_angle": 0}})",
         "scene.contact.friction_angle: must be in (0, 90), got 0"},
        {R"({"gravity": {"theta": 0}})", "scene.gravity.theta: must be in (0, 1], got 0"},
        {R"({"gravity": {"theta": 1.2}})", "scene.gravity.theta: must be in (0, 1], got 1.2"},
        {R"({"gravity": {"every": -1}})", "scene.gravity.every: must be >= 0, got -1"},
        {R"({"gravity": {"accuracy": 0}})", "scene.gravity.accuracy: must be in (0, 0.01], got 0"},
        {R"({"gravity": {"kick_limit": -1}})", "scene.gravity.kick_limit: must be in (0, 100], got -1"},
        {R"({"time": {"steps_per_contact": 9}})",
         "scene.time.steps_per_contact: must be >= 10, got 9"},
        {R"({"time": {"max_overlap": 0.6}})",
         "scene.time.max_overlap: must be in (0, 0.5], got 0.6"},
        {R"({"time": {"max_overlap": 0}})", "scene.time.max_overlap: must be in (0, 0.5], got 0"},
        {R"({"escape": {"removal_radius": 1}})", "scene.escape.removal_radius: must be > 1, got 1"},
        {R"({"preparation": {"cloud_radius": 1}})",
         "scene.preparation.cloud_radius: must be > 1, got 1"},
        {R"({"preparation": {"collapse_time": 0}})",
         "scene.preparation.collapse_time: must be > 0, got 0"},
        {R"({"preparation": {"compaction_time": 0}})",
         "scene.preparation.compaction_time: must be > 0, got 0"},
        {R"({"preparation": {"relax_time": 0}})",
         "scene.preparation.relax_time: must be > 0, got 0"},
        {R"({"preparation": {"drag": -0.5}})", "scene.preparation.drag: must be >= 0, got -0.5"},
        {R"({"preparation": {"gravity_every": 0}})",
         "scene.preparation.gravity_every: must be >= 1, got 0"},
    };
    for (const auto& [input, message] : cases)
        EXPECT_EQ(parse_error(json::parse(input)), message);
}

TEST(SceneParse, AcceptsTheClosedEndsOfEachRange) {
    const Scene s = parse_scene(json::parse(R"({
        "particles": 10, "seed": 0, "core_radius": 0,
        "cohesion": {"shell": 0, "interface": 0, "core": 0},
        "spinup": {"samples": 1},
        "stop": {"holds_after_failure": 0},
        "grains": {"size_ratio": 1, "filling_fraction": 0.74},
        "contact": {"overlap": 0.05, "restitution": 1, "mu": 0, "mu_r": 0, "eta_r": 0,
                    "kt_ratio": 1},
        "gravity": {"method": "tree", "theta": 1, "every": 0},
        "time": {"steps_per_contact": 10, "max_overlap": 0.5},
        "preparation": {"drag": 0, "gravity_every": 1}
    })"));
    EXPECT_EQ(s.grains.filling_fraction, 0.74);
    EXPECT_EQ(s.time.max_overlap, 0.5);
}

TEST(SceneParse, MaxSpinMustExceedOmega0) {
    EXPECT_EQ(parse_error(json::parse(R"({"spinup": {"omega0": 0.9, "max_spin": 0.5}})")),
              "scene.spinup.max_spin: must be > spinup.omega0 (0.9), got 0.5");
    // the default max_spin (2) is checked too
    EXPECT_EQ(parse_error(json::parse(R"({"spinup": {"omega0": 2}})")),
              "scene.spinup.max_spin: must be > spinup.omega0 (2), got 2");
    EXPECT_EQ(
        parse_scene(json::parse(R"({"spinup": {"omega0": 2, "max_spin": 2.5}})")).spinup.max_spin,
        2.5);
}

TEST(SceneParse, GravityMethodIsOneOfTheChoices) {
    EXPECT_EQ(parse_error(json::parse(R"({"gravity": {"method": "fmm"}})")),
              "scene.gravity.method: must be one of \"direct\", \"tree\", got \"fmm\"");
    EXPECT_EQ(parse_scene(json::parse(R"({"gravity": {"method": "tree"}})")).gravity.method,
              "tree");
}

TEST(SceneParse, RefusesNonFiniteNumbers) {
    json j;
    j["contact"]["mu"] = std::numeric_limits<double>::infinity();
    EXPECT_EQ(parse_error(j), "scene.contact.mu: must be finite, got inf");
    j["contact"]["mu"] = std::nan("");
    EXPECT_EQ(parse_error(j), "scene.contact.mu: must be finite, got nan");
}

/// A scene with every value away from its default (and still valid).
Scene every_value_changed() {
    Scene s;
    s.particles = 1234;
    s.seed = 18446744073709551615u;
    s.core_radius = 0.7;
    s.cohesion = {0.11, 0.06, 0.03};
    s.spinup = {0.8, 1e-3, 0.75, 1.6, 4}; // start_fraction: its own test (not with omega0)
    s.stop.holds_after_failure = 12;
    s.failure = {0.25, 0.2};
    s.grains = {1.2, 0.6};
    s.contact = {{0.001, 0.3, 0.4, 0.5, 0.2, 0.25}, 30.0}; // ContactMaterial, friction_angle
    s.gravity = {"direct", "corotating", 0.6, 5, 0.002, 0.7, 1e-3, 0.05};
    s.time = {40.0, 0.1};
    s.escape.removal_radius = 4.0;
    s.preparation.cloud_radius = 3.0;
    s.preparation.collapse_time = 12.0;
    s.preparation.drag = 0.4;
    s.preparation.compaction_time = 5.0;
    s.preparation.target_filling = 0.6;
    s.preparation.wall_pressure = 1.5;
    s.preparation.relax_time = 20.0;
    s.preparation.mu = 0.2;
    s.preparation.gravity_every = 40;
    return s;
}

TEST(SceneJson, RoundTripsEveryValue) {
    EXPECT_EQ(parse_scene(to_json(Scene{})), Scene{});
    const Scene s = every_value_changed();
    ASSERT_NE(s, Scene{});
    EXPECT_EQ(parse_scene(to_json(s)), s);
    // and through text: the canonical dump reads back to the same scene and the same text
    const std::string text = to_json(s).dump();
    EXPECT_EQ(parse_scene(json::parse(text)), s);
    EXPECT_EQ(to_json(parse_scene(json::parse(text))).dump(), text);
}

TEST(SceneJson, StartFractionRoundTripsAndSetsTheStartFromTheWeakestCohesion) {
    Scene s;
    s.spinup.start_fraction = 0.65;
    s.core_radius = 0.5;
    s.cohesion = {0.1, 0.05, 0.01};
    EXPECT_EQ(parse_scene(to_json(s)), s);
    // docs/model.md 11 at 35 degrees: Omega_c^2 = 0.97205 + 5.2057 Y
    EXPECT_NEAR(start_spin(s), 0.65 * std::sqrt(0.97205 + 5.2057 * 0.01), 1e-4);
    s.cohesion = {0.1, 0.11, 0.15}; // a strong core: the shell is the weakest
    EXPECT_NEAR(start_spin(s), 0.65 * 1.2217, 1e-4);
    s.core_radius = 0.0; // homogeneous: only shell contacts exist
    s.cohesion = {0.1, 0.01, 0.01};
    EXPECT_NEAR(start_spin(s), 0.65 * 1.2217, 1e-4);
    s.spinup.start_fraction = 0.0; // off: omega0 itself
    s.spinup.omega0 = 0.3;
    EXPECT_EQ(start_spin(s), 0.3);
}

TEST(SceneJson, StartFractionWithOmega0OrAboveMaxSpinIsRefusedNamingBoth) {
    json j = {{"spinup", {{"omega0", 0.5}, {"start_fraction", 0.65}}}};
    try {
        parse_scene(j);
        FAIL() << "accepted omega0 with start_fraction";
    } catch (const std::invalid_argument& e) {
        const std::string m = e.what();
        EXPECT_NE(m.find("spinup.start_fraction"), std::string::npos) << m;
        EXPECT_NE(m.find("spinup.omega0 = 0.5"), std::string::npos) << m;
        EXPECT_NE(m.find("0.65"), std::string::npos) << m;
    }
    j = {{"spinup", {{"start_fraction", 0.9}, {"max_spin", 1.0}}}};
    try {
        parse_scene(j);
        FAIL() << "accepted a start above max_spin";
    } catch (const std::invalid_argument& e) {
        const std::string m = e.what();
        EXPECT_NE(m.find("spinup.max_spin"), std::string::npos) << m;
        EXPECT_NE(m.find("start_fraction = 0.9"), std::string::npos) << m;
    }
    j = {{"spinup", {{"start_fraction", 1.0}}}};
    EXPECT_THROW(parse_scene(j), std::invalid_argument);
}

TEST(SceneJson, HasEveryKeyNestedAsInTheInput) {
    const json j = to_json(Scene{});
    EXPECT_EQ(j.at("particles"), 3000);
    EXPECT_EQ(j.at("seed"), 1u);
    EXPECT_EQ(j.at("spinup").at("d_omega"), 5.5e-3);
    EXPECT_EQ(j.at("contact").at("mu_r"), 0.8);
    EXPECT_EQ(j.at("gravity").at("method"), "tree");
    EXPECT_EQ(j.at("preparation").at("gravity_every"), 50);
    // every leaf is a number or a string, every section an object
    for (const auto& [pointer, v] : leaves(j))
        EXPECT_TRUE(v.is_number() || v.is_string()) << pointer;
}

// Table-driven from to_json itself, so a key added later is covered without editing this test:
// changing one key in the input changes exactly that key of the resolved scene.
TEST(SceneJson, EveryKeyIsReadIntoTheFieldItIsWrittenFrom) {
    const json defaults = to_json(Scene{});
    const auto all = leaves(defaults);
    ASSERT_GE(all.size(), 30u);
    for (const auto& [pointer, v] : all) {
        std::vector<json> candidates;
        if (v.is_string()) {
            candidates = {"tree", "direct", "impulse", "corotating", "lab", "turning", "net",
                          "repulsive"};
        } else if (v.is_number_float()) {
            const double d = v.get<double>();
            candidates = {d * 1.01, d * 0.99, d + 0.01, d + 1};
        } else {
            const auto d = v.get<std::int64_t>();
            candidates = {d + 1, d - 1};
        }
        bool changed = false;
        for (const json& c : candidates) {
            if (c == v)
                continue;
            json input = json::object();
            input[json::json_pointer(pointer)] = c;
            if (!parse_error(input).empty())
                continue;
            json expected = defaults;
            expected[json::json_pointer(pointer)] = c;
            EXPECT_EQ(to_json(parse_scene(input)), expected) << pointer;
            changed = true;
            break;
        }
        EXPECT_TRUE(changed) << "no valid value other than the default for " << pointer;
    }
}

TEST(ScenePacking, HoldsWhatDeterminesThePackingOnly) {
    const json p = packing_json(Scene{});
    for (const char* k : {"particles", "seed", "grains", "time", "preparation"})
        EXPECT_TRUE(p.contains(k)) << k;
    EXPECT_FALSE(p.contains("core_radius"));
    EXPECT_FALSE(p.contains("cohesion"));
    EXPECT_FALSE(p.contains("spinup"));
    EXPECT_FALSE(p.contains("stop"));
    EXPECT_FALSE(p.contains("failure"));
    EXPECT_EQ(p.at("contact"), json::parse(R"({"overlap": 0.002, "restitution": 0.5,
                                                "kt_ratio": 0.2857142857142857})"));
    EXPECT_EQ(p.at("gravity"), json::parse(R"({"method": "tree", "theta": 0.5})"));
    EXPECT_EQ(p.at("grains"), to_json(Scene{}).at("grains"));
    EXPECT_EQ(p.at("preparation"), to_json(Scene{}).at("preparation"));
}

TEST(ScenePacking, IsTheSameAcrossCoreAndStrengthAndDiffersWithTheSeed) {
    const Scene a;
    Scene b;
    b.core_radius = 0.5;
    b.cohesion = {0.1, 0.05, 0.01};
    b.spinup.hold_time = 0.5;
    b.contact.mu = 0.3;
    b.contact.friction_angle = 30;
    EXPECT_EQ(packing_json(a).dump(), packing_json(b).dump());
    Scene c;
    c.seed = 2;
    EXPECT_NE(packing_json(a).dump(), packing_json(c).dump());
}

TEST(SceneLoad, NamesAMissingFile) {
    const std::string path = ::testing::TempDir() + "rubble_unit_scene_no_such_file.json";
    try {
        load_scene(path);
        FAIL() << "no exception";
    } catch (const std::exception& e) {
        EXPECT_THAT(e.what(), HasSubstr(path));
    }
}

TEST(SceneLoad, NamesTheFileAndPositionOfMalformedJson) {
    const TempFile f("malformed.json", "{\n  \"particles\": 300,\n}\n");
    try {
        load_scene(f.path);
        FAIL() << "no exception";
    } catch (const std::invalid_argument& e) {
        EXPECT_THAT(e.what(), HasSubstr(f.path + ": "));
        EXPECT_THAT(e.what(), HasSubstr("line 3, column 1"));
    }
}

TEST(SceneLoad, NamesTheFileOfAnInvalidScene) {
    const TempFile f("invalid.json", R"({"contact": {"muu": 0.5}})");
    try {
        load_scene(f.path);
        FAIL() << "no exception";
    } catch (const std::invalid_argument& e) {
        EXPECT_EQ(std::string(e.what()),
                  f.path + ": scene: unknown key 'contact.muu'; did you mean 'contact.mu'?");
    }
}

TEST(SceneLoad, RefusesADuplicateKey) {
    const TempFile f("duplicate.json", R"({"spinup": {"hold_time": 1, "hold_time": 2}})");
    try {
        load_scene(f.path);
        FAIL() << "no exception";
    } catch (const std::invalid_argument& e) {
        EXPECT_EQ(std::string(e.what()), f.path + ": scene: duplicate key 'spinup.hold_time'");
    }
    const TempFile g("nested_same_names.json", R"({"cohesion": {"core": 0.01}, "time": {}})");
    EXPECT_EQ(load_scene(g.path).cohesion.core, 0.01);
}

TEST(SceneSchema, ListsEveryKey) {
    const std::string md = scene_schema_markdown();
    for (const auto& [pointer, v] : leaves(to_json(Scene{}))) {
        std::string path = pointer.substr(1);
        for (char& c : path)
            if (c == '/')
                c = '.';
        EXPECT_THAT(md, HasSubstr("| `" + path + "` |")) << path;
    }
    EXPECT_THAT(md, HasSubstr("| `core_radius` | number | `0` | `[0, 1)` |"));
    EXPECT_THAT(md, HasSubstr("| `spinup.d_omega` | number | `0.0055` | `(0, 0.1]` |"));
    EXPECT_THAT(md, HasSubstr("| `spinup.max_spin` | number | `2` | `> spinup.omega0` |"));
    EXPECT_THAT(
        md, HasSubstr("| `gravity.method` | string | `\"tree\"` | `\"direct\"` or `\"tree\"` |"));
}

TEST(SceneSchema, DocsContainTheGeneratedTableVerbatim) {
    const std::string doc = read_text(RUBBLE_SOURCE_DIR "/docs/scene.md");
    const std::string md = scene_schema_markdown();
    EXPECT_NE(doc.find(md), std::string::npos)
        << "docs/scene.md is out of date; replace its table with:\n"
        << md;
}

std::vector<std::filesystem::path> scene_files() {
    std::vector<std::filesystem::path> files;
    for (const auto& e : std::filesystem::directory_iterator(RUBBLE_SOURCE_DIR "/scenes"))
        if (e.path().extension() == ".json")
            files.push_back(e.path());
    std::sort(files.begin(), files.end());
    return files;
}

TEST(SceneFiles, EveryFileInScenesParses) {
    const auto files = scene_files();
    EXPECT_GE(files.size(), 3u);
    for (const auto& f : files)
        EXPECT_NO_THROW(load_scene(f.string())) << f;
}

TEST(SceneFiles, StudyScenesHoldTheStudysValues) {
    const std::string dir = RUBBLE_SOURCE_DIR "/scenes/";
    const Scene h = load_scene(dir + "homogeneous_0.1.json");
    EXPECT_EQ(h.particles, 3000);
    EXPECT_EQ(h.core_radius, 0.0);
    EXPECT_EQ(h.cohesion, (Cohesion{0.1, 0.1, 0.1}));

    const Scene w = load_scene(dir + "weak_core_0.5.json");
    EXPECT_EQ(w.particles, 3000);
    EXPECT_EQ(w.core_radius, 0.5);
    EXPECT_EQ(w.cohesion, (Cohesion{0.1, 0.05, 0.01}));

    const Scene s = load_scene(dir + "small.json");
    Scene expected;
    expected.particles = 300;
    expected.spinup.omega0 = 0.9;
    expected.spinup.hold_time = 0.5;
    EXPECT_EQ(s, expected);
}

TEST(SceneFile, DeeplyNestedJsonIsRefusedNamingTheDepthNotCrashing) {
    // 120 KB of nested arrays under one key (it crashed while formatting the error), and
    // nested objects 100 000 deep (31 s to refuse): both refused at once
    const std::string dir = ::testing::TempDir();
    for (const std::string& text :
         {"{\"particles\": " + std::string(60000, '[') + std::string(60000, ']') + "}",
          [] {
              std::string t;
              for (int k = 0; k < 100000; ++k) t += "{\"a\": ";
              return t + "1" + std::string(100000, '}');
          }()}) {
        const std::string path = dir + "/rubble_deep_" + std::to_string(::getpid()) + ".json";
        std::ofstream(path) << text;
        const auto t0 = std::chrono::steady_clock::now();
        try {
            load_scene(path);
            ADD_FAILURE() << "a deeply nested scene was accepted";
        } catch (const std::invalid_argument& e) {
            EXPECT_THAT(e.what(), HasSubstr("nested deeper than 32 levels"));
            EXPECT_THAT(e.what(), HasSubstr(path));
        }
        EXPECT_LT(std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count(), 1.0);
        std::remove(path.c_str());
    }
    // a scene nested as deep as a scene is still reads
    const std::string ok = dir + "/rubble_shallow_" + std::to_string(::getpid()) + ".json";
    std::ofstream(ok) << R"({"particles": 300, "cohesion": {"shell": 0.1}})";
    EXPECT_EQ(load_scene(ok).particles, 300);
    std::remove(ok.c_str());
}

} // namespace
} // namespace rubble
