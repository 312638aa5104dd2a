// One run, end to end (pipeline/run/run.hpp): a small scene reaches failure and writes a complete
// result.json, holds.csv and holds.h5; a finished run is not run again; a run directory of
// another scene is refused untouched; the packing is prepared once and reused; core labels.

#include "engine/analytic.hpp"
#include "tests/run_support.hpp"
#include "tests/support.hpp"
#include "engine/checkpoint.hpp"
#include "engine/diagnostics.hpp"
#include "engine/h5file.hpp"
#include "pipeline/io/files.hpp"
#include "pipeline/run/run.hpp"
#include "pipeline/scene/scene.hpp"

#include <rubble/version.hpp>

#include <gtest/gtest.h>
#include <omp.h>
#include <sys/stat.h>
#include <sys/wait.h>

#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <map>
#include <sstream>
#include <string>
#include <vector>

using namespace rubble;
using rubble::test::file_bytes;
using rubble::test::put_file_bytes;
using rubble::test::OneThread;
using rubble::test::Threads;
using rubble::test::fresh_run_dir;
using rubble::test::quiet_run_options;
using rubble::test::shared_packings;
namespace fs = std::filesystem;

namespace {

using rubble::test::kSmallScene;
using rubble::test::small_scene;

/// Every file under a directory with its size, modification time and content.
struct Entry {
    std::uintmax_t size;
    fs::file_time_type mtime;
    std::string content;
    bool operator==(const Entry&) const = default;
};
std::map<std::string, Entry> snapshot(const std::string& dir) {
    std::map<std::string, Entry> out;
    for (const auto& e : fs::recursive_directory_iterator(dir)) {
        if (!e.is_regular_file()) {
            out[e.path().string()] = Entry{0, e.last_write_time(), "(directory)"};
            continue;
        }
        out[e.path().string()] =
            Entry{e.file_size(), e.last_write_time(), read_file(e.path().string())};
    }
    return out;
}

std::vector<std::string> lines_of(const std::string& text) {
    std::vector<std::string> out;
    std::istringstream in(text);
    for (std::string l; std::getline(in, l);)
        out.push_back(l);
    return out;
}

/// Digest of a packing: positions, radii, masses and ids.
std::string packing_digest(const State& s) {
    Hasher h;
    h.add_vector(s.x);
    h.add_vector(s.r);
    h.add_vector(s.m);
    h.add_vector(s.id);
    return hex_digest(h.value());
}

std::vector<std::string> packing_files(const std::string& dir) {
    std::vector<std::string> out;
    for (const auto& e : fs::directory_iterator(dir)) {
        const std::string n = e.path().filename().string();
        if (n.rfind("packing-", 0) == 0 && n.size() > 3 && n.substr(n.size() - 3) == ".h5")
            out.push_back(n);
    }
    return out;
}

/// Runs and expects the directory to be refused, naming both run ids; nothing in it changes.
void expect_refused(const std::string& dir, const Scene& other, const Scene& owner) {
    const auto before = snapshot(dir);
    try {
        run_scene(other, quiet_run_options(dir));
        ADD_FAILURE() << "a run directory of another scene was accepted";
    } catch (const std::invalid_argument& e) {
        const std::string m = e.what();
        EXPECT_NE(m.find(run_id(other)), std::string::npos) << m;
        EXPECT_NE(m.find(run_id(owner)), std::string::npos) << m;
        EXPECT_NE(m.find(dir), std::string::npos) << m;
    }
    EXPECT_TRUE(snapshot(dir) == before) << "the refused run changed " << dir;
}

} // namespace

TEST(CompletedRun, ReachesFailureAndWritesResultHoldsCsvAndHoldsH5) {
    Threads threads(1);
    const Scene scene = small_scene();
    const std::string dir = fresh_run_dir("run", "complete");
    const RunOutcome out = run_scene(scene, quiet_run_options(dir));
    ASSERT_EQ(out.exit_code, 0);
    const nlohmann::json& r = out.result;
    EXPECT_EQ(r, nlohmann::json::parse(read_file(dir + "/result.json")));

    for (const char* key : {"status",
                            "stop_reason",
                            "failed",
                            "failure_mode",
                            "critical_spin",
                            "critical_hold",
                            "eps_at_critical",
                            "failure_hold",
                            "failed_in_first_hold",
                            "critical_spin_lower_bound",
                            "lower_bound_reason",
                            "creep_onset_hold",
                            "final_mass_fraction",
                            "fragments",
                            "escaped",
                            "holds",
                            "steps",
                            "wall_seconds",
                            "state_digest",
                            "version",
                            "revision",
                            "model_version",
                            "run_id",
                            "engine",
                            "packing",
                            "scene"})
        EXPECT_TRUE(r.contains(key)) << "result.json has no " << key;
    EXPECT_EQ(r.at("status"), "completed");
    EXPECT_EQ(r.at("stop_reason"), "failure_established");
    EXPECT_EQ(r.at("failed"), true);
    EXPECT_EQ(r.at("failed_in_first_hold"), false);
    // the qualifiers are those of the recorded holds: still rising at the end, or a peak
    {
        const std::vector<std::string> rows = lines_of(read_file(dir + "/holds.csv"));
        ASSERT_GE(rows.size(), 2u);
        const double last = std::stod(test::csv_cells(rows.back()).at(3));
        const bool rising = last > r.at("critical_spin").get<double>() + 0.5 * scene.spinup.d_omega &&
                            r.at("failure_mode") != "mass_loss";
        EXPECT_EQ(r.at("critical_spin_lower_bound").get<bool>(), rising);
        EXPECT_EQ(r.at("lower_bound_reason"), rising ? nlohmann::json("still_rising") : nlohmann::json());
    }
    // by the spin (spin_deficit; spin_stall or spin_lag with the stall and lag criteria) or by
    // mass loss
    const std::string mode = r.at("failure_mode");
    EXPECT_TRUE(mode.rfind("spin_", 0) == 0 || mode == "mass_loss") << mode;
    const int failure_hold = r.at("failure_hold"), critical_hold = r.at("critical_hold");
    const std::size_t holds = r.at("holds");
    EXPECT_GE(failure_hold, 3) << "the scene should hold for a few increments";
    EXPECT_LE(failure_hold, 12);
    EXPECT_LE(critical_hold, failure_hold);
    EXPECT_GE(critical_hold, 0);
    EXPECT_EQ(holds, std::size_t(failure_hold + scene.stop.holds_after_failure + 1));
    const std::uint64_t hold_steps = r.at("engine").at("hold_steps");
    EXPECT_EQ(r.at("steps").get<std::uint64_t>(), holds * hold_steps);
    EXPECT_GT(r.at("critical_spin").get<double>(), scene.spinup.omega0 - scene.spinup.d_omega);
    EXPECT_GE(r.at("eps_at_critical").get<double>(), 0.0);
    EXPECT_GT(r.at("final_mass_fraction").get<double>(), 0.0);
    EXPECT_LE(r.at("final_mass_fraction").get<double>(), 1.0);
    EXPECT_GE(r.at("wall_seconds").get<double>(), 0.0);
    EXPECT_EQ(r.at("state_digest").get<std::string>().size(), 16u);
    EXPECT_EQ(r.at("version"), kVersion);
    EXPECT_EQ(r.at("model_version"), kModelVersion);
    EXPECT_EQ(r.at("run_id"), run_id(scene));
    EXPECT_EQ(r.at("scene"), to_json(scene)) << "result.json records the resolved scene";
    EXPECT_EQ(parse_scene(r.at("scene")), scene);
    EXPECT_EQ(r.at("packing").at("key"), packing_key(scene));

    // holds.csv: the header and one row per hold, numbered from 0 without gaps
    const std::vector<std::string> csv = lines_of(read_file(dir + "/holds.csv"));
    ASSERT_EQ(csv.size(), holds + 1);
    EXPECT_EQ(csv[0], "hold,time,imposed_spin,measured_spin,a1,a2,a3,eps,mass_fraction,fragments,"
                      "kinetic,elastic,gravitational,max_overlap,contacts,disp_mean,disp_p90,"
                      "disp_core,disp_shell,core_share,disp_surface,disp_interior,disp_subsurface,"
                      "disp_inner,surf_radial_eq,surf_radial_mid,surf_radial_pol,surf_tangential_eq,"
                      "surf_tangential_mid,surf_tangential_pol,surf_toward_eq,sub_toward_eq,"
                      "radius_eq,radius_pol,"
                      "dent,lost_fraction,lost_low_lat,largest_fragment");
    for (std::size_t k = 1; k < csv.size(); ++k) {
        EXPECT_EQ(csv[k].substr(0, csv[k].find(',')), std::to_string(k - 1)) << csv[k];
        EXPECT_EQ(std::count(csv[k].begin(), csv[k].end(), ','), 37) << csv[k];
    }
    // the failure pattern: a label at the end, the critical and the failure hold, with the
    // numbers of those holds beside it
    const nlohmann::json& pattern = r.at("pattern");
    EXPECT_EQ(pattern.at("reference").at("since_hold"), 0);
    EXPECT_EQ(pattern.at("reference").at("body_grains"), 300);
    EXPECT_GT(pattern.at("reference").at("surface_grains").get<int>(), 50);
    EXPECT_EQ(pattern.at("critical").at("hold"), critical_hold);
    EXPECT_EQ(pattern.at("end").at("hold"), int(holds) - 1);
    EXPECT_EQ(r.at("failure_pattern"), pattern.at("end").at("label"));
    EXPECT_EQ(r.at("pattern_at_critical"), pattern.at("critical").at("label"));
    EXPECT_EQ(r.at("pattern_at_failure"), pattern.at("failure").at("label"));
    EXPECT_GT(pattern.at("end").at("disp_mean").get<double>(), 0.0);
    EXPECT_GE(pattern.at("end").at("disp_p90").get<double>(),
              pattern.at("critical").at("disp_p90").get<double>());
    // the critical spin is the measured spin of the critical hold
    {
        std::istringstream row(csv[std::size_t(critical_hold) + 1]);
        std::string cell;
        for (int c = 0; c < 4; ++c)
            std::getline(row, cell, ',');
        EXPECT_NEAR(std::stod(cell), r.at("critical_spin").get<double>(), 1e-9);
    }

    // holds.h5: the same records, column by column
    H5File h5(dir + "/holds.h5", H5File::Mode::Read);
    for (const char* col :
         {"hold", "time", "imposed_spin", "measured_spin", "a1", "a2", "a3", "eps", "mass_fraction",
          "fragments", "kinetic", "elastic", "gravitational", "max_overlap", "contacts", "disp_mean",
          "surf_toward_eq", "largest_fragment"}) {
        std::vector<double> v;
        h5.read(std::string("holds/") + col, v);
        EXPECT_EQ(v.size(), holds) << col;
        if (std::string(col) == "hold") {
            for (std::size_t k = 0; k < v.size(); ++k)
                EXPECT_EQ(v[k], double(k));
        }
        if (std::string(col) == "measured_spin" && v.size() == holds) {
            EXPECT_EQ(v[std::size_t(critical_hold)], r.at("critical_spin").get<double>());
        }
    }
    // the checkpoints of a finished run stay, rotated to the newest few
    const auto ckpts = list_checkpoints(dir + "/checkpoints");
    EXPECT_GE(ckpts.size(), 1u);
    EXPECT_LE(ckpts.size(), std::size_t(quiet_run_options(dir).keep_checkpoints));
}

TEST(CompletedRun, StartAboveTheCriticalSpinIsFlaggedAndNotPassedOffAsCritical) {
    // The small scene fails near 1.28; started at 2.0 it breaks up in its first hold, and
    // its peak spin is only that of what was left.
    Threads threads(1);
    Scene scene = small_scene();
    scene.spinup.omega0 = 2.0;
    scene.spinup.max_spin = 2.2;
    scene.stop.holds_after_failure = 1;
    const std::string dir = fresh_run_dir("run", "above_critical");
    const RunOutcome out = run_scene(scene, quiet_run_options(dir));
    ASSERT_EQ(out.exit_code, 0);
    const nlohmann::json& r = out.result;
    EXPECT_EQ(r.at("failed"), true);
    EXPECT_EQ(r.at("failure_hold"), 0);
    EXPECT_EQ(r.at("failed_in_first_hold"), true);
    EXPECT_EQ(nlohmann::json::parse(read_file(dir + "/result.json")).at("failed_in_first_hold"), true);
    // what it shed in that first hold counts: the reference is the body at the start of the
    // spin-up, not the first record (which has already lost it)
    const std::vector<std::string> rows = lines_of(read_file(dir + "/holds.csv"));
    ASSERT_GE(rows.size(), 2u);
    const double first = std::stod(test::csv_cells(rows[1]).at(8)); // mass_fraction
    EXPECT_NEAR(r.at("start_mass_fraction").get<double>(), 1.0, 1e-12);
    EXPECT_LT(first, 1.0 - scene.failure.mass_loss) << "the body should shed in its first hold";
    EXPECT_EQ(r.at("failure_mode"), "mass_loss");
}

TEST(CompletedRun, StartFractionStartsTheSpinUpAtThatFractionOfTheWeakestDruckerPragerSpin) {
    // homogeneous 0.1 (the shell's cohesion): Drucker-Prager 1.2217, so 0.95 of it starts
    // the small scene about where its omega0 does; three holds are enough to see the start
    Threads threads(1);
    Scene scene = small_scene();
    scene.spinup.omega0 = 0.0;
    scene.spinup.start_fraction = 0.95;
    const double start = 0.95 * drucker_prager_spin(0.1, scene.contact.friction_angle);
    scene.spinup.max_spin = start + 2.5 * scene.spinup.d_omega;
    ASSERT_NEAR(start_spin(scene), start, 1e-15);
    const std::string dir = fresh_run_dir("run", "start_fraction");
    const RunOutcome out = run_scene(scene, quiet_run_options(dir));
    ASSERT_EQ(out.exit_code, 0);
    EXPECT_DOUBLE_EQ(out.result.at("start_spin").get<double>(), start);
    // stopped at spinup.max_spin before any failure: its critical spin is a lower bound
    EXPECT_EQ(out.result.at("failed"), false);
    EXPECT_EQ(out.result.at("critical_spin_lower_bound"), true);
    EXPECT_EQ(out.result.at("lower_bound_reason"), "no_failure");
    const std::vector<std::string> csv = lines_of(read_file(dir + "/holds.csv"));
    ASSERT_GE(csv.size(), 3u);
    // hold k is imposed at start + k d_omega
    for (std::size_t k = 1; k < csv.size(); ++k) {
        std::vector<std::string> cells;
        std::stringstream row(csv[k]);
        for (std::string c; std::getline(row, c, ',');)
            cells.push_back(c);
        ASSERT_GE(cells.size(), 3u);
        EXPECT_NEAR(std::stod(cells[2]), start + double(k - 1) * scene.spinup.d_omega, 1e-9)
            << csv[k];
    }
}

TEST(CompletedRun, RerunReturnsTheSameResultAndChangesNothing) {
    Threads threads(1);
    const Scene scene = small_scene();
    const std::string dir = fresh_run_dir("run", "rerun");
    const RunOutcome first = run_scene(scene, quiet_run_options(dir));
    ASSERT_EQ(first.exit_code, 0);
    const auto before = snapshot(dir);

    const RunOutcome again = run_scene(scene, quiet_run_options(dir));
    EXPECT_EQ(again.exit_code, 0);
    EXPECT_EQ(again.result, first.result);
    EXPECT_TRUE(snapshot(dir) == before) << "re-running a finished run changed its directory";

    // a finished run directory is refused to another scene, untouched
    Scene other = scene;
    other.cohesion.shell = 0.05;
    expect_refused(dir, other, scene);
    // the refusal did not spoil it: the owner still gets its result
    EXPECT_EQ(run_scene(scene, quiet_run_options(dir)).result, first.result);
}

TEST(CompletedRun, StoppedRunDirectoryOfAnotherSceneIsRefusedUntouched) {
    Threads threads(1);
    const Scene scene = small_scene();
    const std::string dir = fresh_run_dir("run", "refuse_stopped");
    RunOptions o = quiet_run_options(dir);
    o.stop_at_step = 300;
    const RunOutcome out = run_scene(scene, o);
    ASSERT_EQ(out.exit_code, kExitCheckpointed);
    EXPECT_TRUE(out.result.is_null());
    ASSERT_FALSE(fs::exists(dir + "/result.json"));
    ASSERT_TRUE(fs::exists(dir + "/checkpoints/" + checkpoint_name(300)));

    Scene other = scene;
    other.spinup.omega0 = 1.1; // same packing, other run
    ASSERT_EQ(packing_key(other), packing_key(scene));
    expect_refused(dir, other, scene);
    Scene other_packing = scene;
    other_packing.seed = 2;
    expect_refused(dir, other_packing, scene);
}

/// Flips the lowest bit of the first occurrence of the 8 bytes of `value` in the file.
bool flip_value_in_file(const std::string& path, double value) {
    std::string bytes = read_file(path);
    const std::string pattern(reinterpret_cast<const char*>(&value), sizeof value);
    const std::size_t at = bytes.find(pattern);
    if (at == std::string::npos) return false;
    bytes[at] = static_cast<char>(bytes[at] ^ 1);
    std::ofstream(path, std::ios::binary | std::ios::trunc) << bytes;
    return true;
}

TEST(Packing, ADamagedCacheFileIsDetectedAndPreparedAgainTheSame) {
    Threads threads(1);
    const Scene scene = small_scene();
    const std::string cache = fresh_run_dir("run", "damaged_packing") + "/packings";
    PackingReport rep;
    const State fresh = obtain_packing(scene, cache, rep, true);
    const std::string path = cache + "/packing-" + packing_key(scene) + ".h5";
    EXPECT_NO_THROW(read_packing(path, packing_key(scene)));
    // one bit of one grain's position, then one bit of the recorded filling fraction: the
    // file's seal refuses it; a flipped value sealed anew (a crafted file) the packing's own
    // checksum does
    const std::string copy = path + ".damaged";
    for (const double value : {fresh.x[7].y(), rep.filling_fraction}) {
        for (const bool sealed_again : {false, true}) {
            put_file_bytes(copy, file_bytes(path));
            ASSERT_TRUE(flip_value_in_file(copy, value));
            if (sealed_again) put_file_bytes(copy, sealed_file_bytes(file_bytes(copy).substr(512)));
            try {
                read_packing(copy, packing_key(scene));
                ADD_FAILURE() << "a damaged packing was read";
            } catch (const PackingDamaged& e) {
                const char* why = sealed_again ? "checksum mismatch" : "damaged: checksum of the file";
                EXPECT_NE(std::string(e.what()).find(why), std::string::npos) << e.what();
            }
        }
    }
    // the HDF5 file alone, as a version before the seal wrote it: refused, not trusted
    put_file_bytes(copy, file_bytes(path).substr(512));
    try {
        read_packing(copy, packing_key(scene));
        ADD_FAILURE() << "an unsealed packing was read";
    } catch (const PackingDamaged& e) {
        EXPECT_NE(std::string(e.what()).find("written before packings were sealed"), std::string::npos)
            << e.what();
    }
    fs::remove(copy);
    // an unsealed cache file (a packing of an older rubble) is prepared again, the same
    put_file_bytes(path, file_bytes(path).substr(512));
    {
        PackingReport legacy_report;
        const State legacy = obtain_packing(scene, cache, legacy_report, true);
        EXPECT_EQ(packing_digest(legacy), packing_digest(fresh));
        EXPECT_TRUE(H5File(path, H5File::Mode::Read).sealed());
    }
    // the cache itself damaged: the next run prepares it again, bit for bit the same
    ASSERT_TRUE(flip_value_in_file(path, fresh.x[7].y()));
    PackingReport again_report;
    const State again = obtain_packing(scene, cache, again_report, true);
    EXPECT_EQ(packing_digest(again), packing_digest(fresh));
    EXPECT_NO_THROW(read_packing(path, packing_key(scene)));
}

TEST(Packing, PreparedOnceReusedByEveryRunOfTheSamePreparationAndReproducibleFromTheSeed) {
    Threads threads(1);
    const Scene scene = small_scene();
    const std::string base = fresh_run_dir("run", "packing");
    const std::string cache = base + "/packings";
    RunOptions o = quiet_run_options(base + "/a");
    o.packings_dir = cache;
    o.stop_at_step = 1;
    ASSERT_EQ(run_scene(scene, o).exit_code, kExitCheckpointed);
    const std::string file = "packing-" + packing_key(scene) + ".h5";
    ASSERT_EQ(packing_files(cache), std::vector<std::string>{file});
    struct stat st1 {};
    ASSERT_EQ(::stat((cache + "/" + file).c_str(), &st1), 0);
    const auto mtime1 = fs::last_write_time(cache + "/" + file);

    // another run of the same preparation (core, strengths and spin-up differ)
    Scene other = scene;
    other.core_radius = 0.5;
    other.cohesion.core = 0.01;
    other.spinup.omega0 = 1.0;
    ASSERT_EQ(packing_key(other), packing_key(scene));
    ASSERT_NE(run_id(other), run_id(scene));
    o.out_dir = base + "/b";
    ASSERT_EQ(run_scene(other, o).exit_code, kExitCheckpointed);
    EXPECT_EQ(packing_files(cache), std::vector<std::string>{file}) << "prepared again";
    struct stat st2 {};
    ASSERT_EQ(::stat((cache + "/" + file).c_str(), &st2), 0);
    EXPECT_EQ(st2.st_ino, st1.st_ino) << "the packing file was replaced";
    EXPECT_TRUE(fs::last_write_time(cache + "/" + file) == mtime1)
        << "the packing file was rewritten";

    // the same seed prepares the same packing, bit for bit, in another cache
    PackingReport rep_a, rep_b;
    const State a = read_packing(cache + "/" + file, packing_key(scene), &rep_a);
    const State b = obtain_packing(scene, base + "/packings-again", rep_b, true);
    EXPECT_EQ(packing_digest(a), packing_digest(b));
    EXPECT_EQ(rep_a.filling_fraction, rep_b.filling_fraction);
    EXPECT_EQ(a.size(), std::size_t(scene.particles));
    // and its preparation is what the key says: another seed is another packing
    Scene seed2 = scene;
    seed2.seed = 2;
    EXPECT_NE(packing_key(seed2), packing_key(scene));
}

TEST(Packing, GrainsWithinTheCoreRadiusAreCore) {
    Threads threads(1);
    Scene scene = small_scene();
    scene.core_radius = 0.6;
    scene.cohesion.interface = 0.05;
    scene.cohesion.core = 0.01;
    PackingReport rep;
    const State packing = obtain_packing(scene, shared_packings(), rep, true);
    // the packing is centred (model.md 7.4), so the core is about the origin
    Vec3 com = Vec3::Zero();
    double mass = 0.0;
    for (std::size_t i = 0; i < packing.size(); ++i) {
        com += packing.m[i] * packing.x[i];
        mass += packing.m[i];
    }
    EXPECT_LT((com / mass).norm(), 1e-12);

    const RunSetup run = setup_run(scene, packing);
    const State& s = run.sim->state;
    ASSERT_EQ(s.size(), packing.size());
    // the run keeps every grain where the packing has it (in its own slot order)
    std::map<std::uint32_t, std::size_t> packing_slot;
    for (std::size_t i = 0; i < packing.size(); ++i)
        packing_slot[packing.id[i]] = i;
    std::size_t core = 0;
    for (std::size_t i = 0; i < s.size(); ++i) {
        ASSERT_EQ(packing_slot.count(s.id[i]), 1u);
        const std::size_t p = packing_slot.at(s.id[i]);
        ASSERT_EQ(s.x[i], packing.x[p]);
        const bool inside = packing.x[p].norm() < scene.core_radius;
        EXPECT_EQ(s.region[i], std::uint8_t(inside ? Region::Core : Region::Shell))
            << "grain " << i;
        core += inside;
    }
    // about (0.6)^3 of the grains, with room for the surface roughness of a 300-grain ball
    EXPECT_GT(core, s.size() / 10);
    EXPECT_LT(core, s.size() / 2);
    // strengths by region pair: shell-shell > interface > core-core > 0
    EXPECT_GT(run.sim->contact.sigma_yy[0], run.sim->contact.sigma_yy[1]);
    EXPECT_GT(run.sim->contact.sigma_yy[1], run.sim->contact.sigma_yy[2]);
    EXPECT_GT(run.sim->contact.sigma_yy[2], 0.0);

    // and the run's checkpoint carries the same labels
    const std::string dir = fresh_run_dir("run", "core_labels");
    RunOptions o = quiet_run_options(dir);
    o.stop_at_step = 1;
    ASSERT_EQ(run_scene(scene, o).exit_code, kExitCheckpointed);
    H5File f(dir + "/checkpoints/" + checkpoint_name(1), H5File::Mode::Read);
    std::vector<std::uint8_t> region;
    std::vector<std::uint32_t> id;
    f.read("state/region", region);
    f.read("state/id", id);
    ASSERT_EQ(region.size(), s.size());
    std::map<std::uint32_t, std::uint8_t> by_id;
    for (std::size_t i = 0; i < s.size(); ++i)
        by_id[s.id[i]] = s.region[i];
    for (std::size_t i = 0; i < region.size(); ++i)
        EXPECT_EQ(region[i], by_id.at(id[i]));
}

namespace {

/// Runs the rubble binary with a shell command line's arguments; returns its exit status,
/// its standard output and error in the files <log>.out and <log>.err.
int rubble_exit(const std::string& args, const std::string& log) {
    const std::string cmd = std::string("'") + RUBBLE_BINARY + "' " + args + " > '" + log +
                            ".out' 2> '" + log + ".err' < /dev/null";
    const int st = std::system(cmd.c_str());
    return WIFEXITED(st) ? WEXITSTATUS(st) : -1;
}

} // namespace

TEST(RunSetup, AStepAboveTheStabilityLimitNamesTheSceneKeyAndAStableValue) {
    Threads threads(1);
    Scene scene = small_scene();
    // stiff, strongly damped rolling springs: 10 steps a contact is not stable for them
    scene.contact.mu_r = 10.0;
    scene.contact.eta_r = 10.0;
    scene.time.steps_per_contact = 10.0;
    PackingReport rep;
    const State packing = obtain_packing(scene, shared_packings(), rep, true);
    std::string why;
    try {
        setup_run(scene, packing);
        ADD_FAILURE() << "an unstable step was accepted";
    } catch (const std::invalid_argument& e) {
        why = e.what();
    }
    EXPECT_NE(why.find("the spin-up: time.steps_per_contact = 10 gives a time step of"), std::string::npos) << why;
    EXPECT_NE(why.find("contact.mu_r 10"), std::string::npos) << why;
    const std::size_t at = why.find("time.steps_per_contact ", why.find("stability limit"));
    ASSERT_NE(at, std::string::npos) << why;
    const double advised = std::stod(why.substr(at + std::string("time.steps_per_contact ").size()));
    EXPECT_GT(advised, 10.0) << why;
    scene.time.steps_per_contact = advised; // the advice holds
    EXPECT_NO_THROW(setup_run(scene, packing));
}

TEST(RunCommand, UnknownRubbleIsaIsAnErrorNamingTheVariableAndItsValue) {
    const std::string base = fresh_run_dir("run", "rubble_isa");
    fs::create_directories(base);
    // a short collapse (the demo's first 0.5 time units, some 2000 steps)
    EXPECT_EQ(rubble_exit("demo --time 0.5", base + "/unset"), 0);
    EXPECT_NE(read_file(base + "/unset.out").find("state digest"), std::string::npos);
    // the engine's choice of pair loop reads RUBBLE_ISA at its first force evaluation
    ASSERT_EQ(setenv("RUBBLE_ISA", "avx2", 1), 0);
    const int status = rubble_exit("demo --time 0.5", base + "/bad");
    unsetenv("RUBBLE_ISA");
    EXPECT_EQ(status, 1);
    const std::string err = read_file(base + "/bad.err");
    EXPECT_NE(err.find("RUBBLE_ISA"), std::string::npos) << err;
    EXPECT_NE(err.find("'avx2'"), std::string::npos) << err;
}

TEST(RunCommand, ExitStatusIs0Finished75Stopped1Error2Usage) {
    ASSERT_TRUE(fs::exists(RUBBLE_BINARY));
    const std::string base = fresh_run_dir("run", "exit_codes");
    fs::create_directories(base);
    // the small scene stopped after its first hold by the spin limit: 2100 steps
    Scene quick = small_scene();
    quick.spinup.max_spin = quick.spinup.omega0 + 0.5 * quick.spinup.d_omega;
    const std::string scene_file = base + "/quick.json", dir = base + "/run";
    std::ofstream(scene_file) << to_json(quick).dump();
    const std::string run = "run '" + scene_file + "' --out '" + dir + "' --packings '" +
                            shared_packings() + "' --threads 1 --checkpoint-minutes 0";

    EXPECT_EQ(rubble_exit(run + " --stop-at-step 100", base + "/stop"), kExitCheckpointed);
    EXPECT_FALSE(fs::exists(dir + "/result.json"));
    EXPECT_EQ(rubble_exit(run, base + "/finish"), 0);
    const nlohmann::json r = nlohmann::json::parse(read_file(dir + "/result.json"));
    EXPECT_EQ(r.at("stop_reason"), "max_spin");
    EXPECT_EQ(r.at("holds"), 1);
    EXPECT_EQ(rubble_exit(run, base + "/again"), 0);
    EXPECT_NE(read_file(base + "/again.out").find("already complete"), std::string::npos);

    // errors: a run directory of another scene, a missing scene file
    Scene other = quick;
    other.cohesion.shell = 0.05;
    const std::string other_file = base + "/other.json";
    std::ofstream(other_file) << to_json(other).dump();
    EXPECT_EQ(rubble_exit("run '" + other_file + "' --out '" + dir + "' --packings '" +
                              shared_packings() + "'",
                          base + "/refused"),
              1);
    const std::string err = read_file(base + "/refused.err");
    EXPECT_NE(err.find(run_id(other)), std::string::npos) << err;
    EXPECT_NE(err.find(run_id(quick)), std::string::npos) << err;
    EXPECT_EQ(
        rubble_exit("run '" + base + "/missing.json' --out '" + base + "/m'", base + "/missing"),
        1);

    // usage: a missing argument, an unknown option, a malformed value
    EXPECT_EQ(rubble_exit("run", base + "/usage1"), 2) << read_file(base + "/usage1.err");
    EXPECT_EQ(rubble_exit(run + " --no-such-option", base + "/usage2"), 2)
        << read_file(base + "/usage2.err");
    EXPECT_EQ(rubble_exit(run + " --keep many", base + "/usage3"), 2)
        << read_file(base + "/usage3.err");
    EXPECT_EQ(rubble_exit("--help", base + "/help"), 0);
}

// `bench scaling` (bench/README.md): two small balls built, settled and timed in turns in
// one process; each round's cost per grain over the first ball's. A smoke test of the
// command and its table (the figures of bench/RESULTS.md come from bench/run).
TEST(BenchCommand, ScalingTimesBallsInTurnsAndPrintsRatiosToTheFirst) {
    const std::string base = fresh_run_dir("run", "bench_scaling");
    fs::create_directories(base);
    const std::string scene = std::string(RUBBLE_SOURCE_DIR) + "/scenes/homogeneous_0.1.json";
    ASSERT_EQ(rubble_exit("bench scaling --scene '" + scene +
                              "' --balls 200 400 --settle 20 --rounds 3 --block 4000",
                          base + "/ok"),
              0)
        << read_file(base + "/ok.err");
    std::istringstream out(read_file(base + "/ok.out"));
    std::string line;
    std::map<int, std::vector<double>> timed; // grains -> step_ms, us/grain, ratios
    bool in_timing = false;
    while (std::getline(out, line)) {
        if (line.find("ratio(med)") != std::string::npos) in_timing = true;
        std::istringstream row(line);
        int grains = 0;
        if (!in_timing || !(row >> grains)) continue;
        std::vector<double> v;
        for (double x; row >> x;) v.push_back(x);
        timed[grains] = v;
    }
    ASSERT_EQ(timed.size(), 2u) << read_file(base + "/ok.out");
    for (const auto& [grains, v] : timed) {
        ASSERT_EQ(v.size(), 6u) << grains;
        EXPECT_GT(v[0], 0.0) << grains;                          // step_ms
        EXPECT_NEAR(v[1], 1e3 * v[0] / grains, 0.02 * v[1] + 1e-4) << grains; // us per grain
        EXPECT_LE(v[4], v[3]) << grains;                         // ratio min <= median
        EXPECT_LE(v[3], v[5]) << grains;                         // median <= max
    }
    EXPECT_EQ(timed[200][3], 1.0); // the first ball is the reference of every round
    EXPECT_GT(timed[400][3], 0.0);
    // bad input is refused naming the option
    EXPECT_EQ(rubble_exit("bench scaling --scene '" + scene + "' --rounds 0", base + "/bad"), 2);
    EXPECT_NE(read_file(base + "/bad.err").find("--rounds"), std::string::npos);
    EXPECT_NE(rubble_exit("bench scaling --scene '" + base + "/missing.json' --balls 200",
                          base + "/missing"),
              0);
    EXPECT_NE(read_file(base + "/missing.err").find("missing.json"), std::string::npos)
        << read_file(base + "/missing.err");
    // the prefetch's turns, on quenched balls: per round and ball an off and an on time,
    // and per ball the medians of their ratio
    ASSERT_EQ(rubble_exit("bench scaling --scene '" + scene +
                              "' --balls 200 400 --settle 40 --quench 2 --rounds 3 --block 4000 "
                              "--prefetch",
                          base + "/pf"),
              0)
        << read_file(base + "/pf.err");
    std::istringstream pf(read_file(base + "/pf.out"));
    int round_rows = 0;
    std::map<int, std::vector<double>> medians;
    bool in_medians = false;
    while (std::getline(pf, line)) {
        if (line.find("on/off(med)") != std::string::npos) in_medians = true;
        std::istringstream row(line);
        std::vector<double> v;
        for (double x; row >> x;) v.push_back(x);
        if (!in_medians && v.size() == 5) { // round, grains, off_ms, on_ms, on/off
            ++round_rows;
            EXPECT_GT(v[2], 0.0);
            EXPECT_GT(v[3], 0.0);
            EXPECT_NEAR(v[4], v[3] / v[2], 2e-3 * v[4] + 1e-3);
        }
        if (in_medians && v.size() == 4) medians[int(v[0])] = v;
    }
    EXPECT_EQ(round_rows, 6) << read_file(base + "/pf.out");
    ASSERT_EQ(medians.size(), 2u) << read_file(base + "/pf.out");
    for (const auto& [grains, v] : medians) {
        EXPECT_LE(v[2], v[1]) << grains; // min <= median <= max
        EXPECT_LE(v[1], v[3]) << grains;
    }
    EXPECT_EQ(rubble_exit("bench scaling --scene '" + scene + "' --quench -1", base + "/badq"), 2);
    EXPECT_NE(read_file(base + "/badq.err").find("--quench"), std::string::npos);
}
