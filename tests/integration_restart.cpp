// Restarts (issue 4): a run stopped anywhere and resumed, in process or as the real binary
// (stop_at_step, SIGTERM, SIGUSR1, SIGINT, SIGKILL), ends with the same state digest, the
// same result and the same holds.csv as the uninterrupted run; a checkpoint written on one
// thread resumes on two to the same bits; a truncated or altered newest checkpoint is
// skipped for the previous one.

#include "engine/checkpoint.hpp"
#include "tests/run_support.hpp"
#include "tests/support.hpp"
#include "engine/diagnostics.hpp"
#include "engine/grains.hpp"
#include "engine/h5file.hpp"
#include "pipeline/io/files.hpp"
#include "pipeline/run/run.hpp"
#include "pipeline/scene/scene.hpp"

#include <gtest/gtest.h>
#include <omp.h>

#include <fcntl.h>
#include <signal.h>
#include <spawn.h>
#include <sys/file.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <string>
#include <thread>
#include <vector>

extern char** environ;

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

/// The scene of tests/integration_run.cpp: 300 grains; at this writing it fails at hold 6 and
/// stops after 10 holds of 2100 steps.
using rubble::test::kSmallScene;
using rubble::test::small_scene;

std::string root() {
    return std::string(RUBBLE_BINARY) + "-test-runs/restart";
}

/// The uninterrupted run of the small scene, shared by the tests of this file: computed once
/// (under a lock, tests run as parallel processes) and again whenever the test or rubble
/// binary is newer than it.
std::string reference_dir() {
    return root() + "/reference";
}
nlohmann::json reference() {
    Threads threads(1);
    fs::create_directories(root());
    const int fd = ::open((root() + "/reference.lock").c_str(), O_RDWR | O_CREAT, 0644);
    if (fd < 0 || ::flock(fd, LOCK_EX) != 0)
        throw std::runtime_error("cannot lock the reference");
    struct Unlock {
        int fd;
        ~Unlock() { ::close(fd); }
    } unlock{fd};
    const std::string result = reference_dir() + "/result.json";
    if (fs::exists(result)) {
        const auto t = fs::last_write_time(result);
        if (t < fs::last_write_time("/proc/self/exe") || t < fs::last_write_time(RUBBLE_BINARY))
            fs::remove_all(reference_dir());
    }
    const RunOutcome out = run_scene(small_scene(), quiet_run_options(reference_dir()));
    if (out.exit_code != 0)
        throw std::runtime_error("the reference run did not finish");
    return out.result;
}

/// result.json without what legitimately differs between an interrupted run and an
/// uninterrupted one (wall time and checkpoint bookkeeping).
nlohmann::json science(nlohmann::json r) {
    r.erase("wall_seconds");
    r.erase("checkpoint_seconds");
    r.erase("checkpoints_written");
    return r;
}

/// The time series of a finished run match the reference's: holds.csv byte for byte,
/// holds.h5 column for column.
void expect_same_series(const std::string& dir, const std::string& ref) {
    EXPECT_EQ(file_bytes(dir + "/holds.csv"), file_bytes(ref + "/holds.csv"));
    H5File a(dir + "/holds.h5", H5File::Mode::Read), b(ref + "/holds.h5", H5File::Mode::Read);
    for (const char* col : {"hold", "time", "measured_spin", "eps", "mass_fraction", "kinetic"}) {
        std::vector<double> va, vb;
        a.read(std::string("holds/") + col, va);
        b.read(std::string("holds/") + col, vb);
        EXPECT_EQ(va, vb) << "holds.h5 column " << col;
    }
}

/// Expects a finished run in dir equal to the reference.
void expect_as_reference(const std::string& dir, const nlohmann::json& ref) {
    ASSERT_TRUE(fs::exists(dir + "/result.json")) << dir << " did not finish";
    const nlohmann::json r = nlohmann::json::parse(read_file(dir + "/result.json"));
    EXPECT_EQ(r.at("state_digest"), ref.at("state_digest"))
        << "(the rubble binary and the test binary must be built from the same sources)";
    for (const char* key : {"critical_spin", "critical_hold", "eps_at_critical", "failure_hold",
                            "final_mass_fraction", "fragments", "steps", "holds", "failure_mode"})
        EXPECT_EQ(r.at(key), ref.at(key)) << key;
    EXPECT_EQ(science(r), science(ref));
    expect_same_series(dir, reference_dir());
}

/// Step of a checkpoint file, from its name.
std::uint64_t step_of(const std::string& path) {
    const std::string n = fs::path(path).filename().string();
    return std::stoull(n.substr(5, n.size() - 8));
}

/// The real binary in the background, its output in files beside the run directory.
class Child {
public:
    Child(const std::vector<std::string>& args, const std::string& log) : m_log(log) {
        if (!fs::exists(RUBBLE_BINARY))
            throw std::runtime_error(std::string("no ") + RUBBLE_BINARY);
        std::vector<char*> argv;
        argv.push_back(const_cast<char*>(RUBBLE_BINARY));
        for (const std::string& a : args)
            argv.push_back(const_cast<char*>(a.c_str()));
        argv.push_back(nullptr);
        posix_spawn_file_actions_t fa;
        posix_spawn_file_actions_init(&fa);
        posix_spawn_file_actions_addopen(&fa, 0, "/dev/null", O_RDONLY, 0);
        posix_spawn_file_actions_addopen(&fa, 1, (log + ".out").c_str(),
                                         O_WRONLY | O_CREAT | O_TRUNC, 0644);
        posix_spawn_file_actions_addopen(&fa, 2, (log + ".err").c_str(),
                                         O_WRONLY | O_CREAT | O_TRUNC, 0644);
        const int rc = posix_spawn(&m_pid, RUBBLE_BINARY, &fa, nullptr, argv.data(), environ);
        posix_spawn_file_actions_destroy(&fa);
        if (rc != 0)
            throw std::runtime_error("cannot start " + std::string(RUBBLE_BINARY));
    }
    ~Child() {
        if (!m_done) {
            ::kill(m_pid, SIGKILL);
            wait();
        }
    }
    /// True once the process has ended (reaps it).
    bool ended() {
        if (!m_done && ::waitpid(m_pid, &m_status, WNOHANG) == m_pid)
            m_done = true;
        return m_done;
    }
    /// Waits for the end; returns the wait status.
    int wait() {
        if (!m_done && ::waitpid(m_pid, &m_status, 0) == m_pid)
            m_done = true;
        return m_status;
    }
    void signal(int sig) { ::kill(m_pid, sig); }
    std::string out() const { return file_bytes(m_log + ".out"); }
    std::string err() const { return file_bytes(m_log + ".err"); }

private:
    std::string m_log;
    pid_t m_pid = -1;
    int m_status = 0;
    bool m_done = false;
};

/// Waits until the run has written a checkpoint of a step after `after`; returns its step,
/// or 0 if the process ended first or nothing came within two minutes.
std::uint64_t wait_for_checkpoint(Child& c, const std::string& dir, std::uint64_t after) {
    const auto t0 = std::chrono::steady_clock::now();
    while (std::chrono::steady_clock::now() - t0 < std::chrono::minutes(2)) {
        const auto ck = list_checkpoints(dir + "/checkpoints");
        if (!ck.empty() && step_of(ck.front()) > after)
            return step_of(ck.front());
        if (c.ended())
            return 0;
        std::this_thread::sleep_for(std::chrono::milliseconds(2));
    }
    return 0;
}

/// Arguments of `rubble run` for the small scene, written to a file beside the run directory.
std::vector<std::string> run_args(const std::string& dir, std::uint64_t checkpoint_steps) {
    const std::string scene_file = dir + ".scene.json";
    put_file_bytes(scene_file, kSmallScene);
    std::vector<std::string> a = {"run",       scene_file,   "--out",
                                  dir,         "--packings", shared_packings(),
                                  "--threads", "1",          "--checkpoint-minutes",
                                  "0"};
    if (checkpoint_steps) {
        a.push_back("--checkpoint-steps");
        a.push_back(std::to_string(checkpoint_steps));
    }
    return a;
}

} // namespace

TEST(Restart, StoppedAtThreeStepsAndResumedEachTimeGivesTheUninterruptedResult) {
    Threads threads(1);
    const nlohmann::json ref = reference();
    const std::uint64_t H = ref.at("engine").at("hold_steps");
    const std::string ref_csv = file_bytes(reference_dir() + "/holds.csv");
    const std::uint64_t holds = ref.at("holds");
    ASSERT_GE(holds, 6u);
    const std::string dir = fresh_run_dir("restart", "stops");
    // first half of hold 1; exactly the end of hold 3; second half of the last hold but one,
    // while its spin samples are being summed
    for (const std::uint64_t stop : {H + 500, 4 * H, (holds - 2) * H + H / 2 + 400}) {
        RunOptions o = quiet_run_options(dir);
        o.stop_at_step = stop;
        const RunOutcome out = run_scene(small_scene(), o);
        ASSERT_EQ(out.exit_code, kExitCheckpointed) << "stop at " << stop;
        EXPECT_TRUE(out.result.is_null());
        EXPECT_FALSE(fs::exists(dir + "/result.json"));
        const auto ck = list_checkpoints(dir + "/checkpoints");
        ASSERT_FALSE(ck.empty());
        EXPECT_EQ(ck.front(), dir + "/checkpoints/" + checkpoint_name(stop));
        // holds.csv so far: the reference's first rows, no duplicate, no gap
        const std::size_t done = stop / H;
        std::size_t cut = 0;
        for (std::size_t k = 0; k <= done; ++k)
            cut = ref_csv.find('\n', cut) + 1;
        EXPECT_EQ(file_bytes(dir + "/holds.csv"), ref_csv.substr(0, cut)) << "stop at " << stop;
    }
    const RunOutcome out = run_scene(small_scene(), quiet_run_options(dir));
    ASSERT_EQ(out.exit_code, 0);
    EXPECT_EQ(science(out.result), science(ref));
    expect_as_reference(dir, ref);
}

TEST(Restart, CheckpointWrittenOnOneThreadResumesOnTwoToTheSameBits) {
    // The engine runs a loop in parallel only above a size (direct gravity from 1000 grains,
    // the gather from 4000, the pair loop from 8000 pairs), so this scene has 4500 grains.
    // Preparing them would take minutes; the packing is a monodisperse FCC ball (every
    // nearest pair overlapping by 0.002 r, so every contact is closed from the start),
    // written into the cache under the scene's packing key.
    const Scene scene = parse_scene(nlohmann::json::parse(R"({
      "particles": 4500,
      "grains": {"size_ratio": 1.0},
      "spinup": {"omega0": 0.5, "d_omega": 0.02, "hold_time": 0.012, "samples": 1},
      "gravity": {"every": 10}
    })"));
    const std::string base = fresh_run_dir("restart", "threads");
    const std::string cache = base + "/packings";
    fs::create_directories(cache);
    GrainSpec gs;
    gs.count = std::size_t(scene.particles);
    gs.size_ratio = scene.grains.size_ratio;
    gs.filling_fraction = scene.grains.filling_fraction;
    Rng rng(scene.seed);
    const State ball = lattice_ball(gs, -0.001, rng);
    write_packing(cache + "/packing-" + packing_key(scene) + ".h5", ball, packing_key(scene),
                  packing_json(scene).dump(), PackingReport{});

    const std::uint64_t H = setup_run(scene, ball).spin.hold_steps;
    ASSERT_GE(H, 20u);
    ASSERT_LE(H, 200u) << "keep the test short";
    const std::uint64_t s1 = H / 2 + 3, s2 = H + H / 2 + 7; // the 2-thread leg crosses a hold end

    RunOptions oa = quiet_run_options(base + "/a");
    oa.packings_dir = cache;
    oa.stop_at_step = s1;
    {
        Threads t(1);
        ASSERT_EQ(run_scene(scene, oa).exit_code, kExitCheckpointed);
    }
    fs::copy(base + "/a", base + "/b", fs::copy_options::recursive);
    RunOptions ob = oa;
    ob.out_dir = base + "/b";
    ob.stop_at_step = oa.stop_at_step = s2;
    {
        Threads t(1);
        ASSERT_EQ(run_scene(scene, oa).exit_code, kExitCheckpointed);
    }
    {
        Threads t(1);
        ob.threads = 2;
        ASSERT_EQ(run_scene(scene, ob).exit_code, kExitCheckpointed);
        EXPECT_EQ(omp_get_max_threads(), 2);
    }

    RunSetup ra = setup_run(scene, ball), rb = setup_run(scene, ball);
    SpinUpState sa, sb;
    CheckpointMeta ma, mb;
    load_checkpoint(base + "/a/checkpoints/" + checkpoint_name(s2), *ra.sim, sa, ma);
    load_checkpoint(base + "/b/checkpoints/" + checkpoint_name(s2), *rb.sim, sb, mb);
    ASSERT_EQ(ra.sim->step_count, s2);
    ASSERT_EQ(sa.holds.size(), 1u);
    // every parallel loop ran on two threads
    EXPECT_GE(ra.sim->neighbors.size(), 8000u);
    EXPECT_GE(ra.sim->state.size(), 4000u);
    EXPECT_GT(ra.sim->stats.contacts, 4500u);
    const std::vector<std::string> diff = compare_checkpoint_fields(*ra.sim, sa, *rb.sim, sb);
    EXPECT_TRUE(diff.empty()) << diff.size() << " fields differ, the first " << diff.front();
    EXPECT_EQ(hex_digest(state_digest(*ra.sim)), hex_digest(state_digest(*rb.sim)));
}

TEST(Restart, BinaryKilledWithSigkillResumesToTheSameDigest) {
    const nlohmann::json ref = reference();
    const std::string dir = fresh_run_dir("restart", "sigkill");
    {
        Child c(run_args(dir, 700), dir + ".1");
        const std::uint64_t first = wait_for_checkpoint(c, dir, 0);
        ASSERT_GT(first, 0u) << c.out() << c.err();
        ASSERT_GT(wait_for_checkpoint(c, dir, first), 0u) << c.out() << c.err();
        c.signal(SIGKILL);
        const int st = c.wait();
        ASSERT_TRUE(WIFSIGNALED(st) && WTERMSIG(st) == SIGKILL) << "status " << st;
    }
    ASSERT_FALSE(fs::exists(dir + "/result.json"));
    const std::uint64_t newest = step_of(list_checkpoints(dir + "/checkpoints").front());
    Child c(run_args(dir, 700), dir + ".2");
    const int st = c.wait();
    ASSERT_TRUE(WIFEXITED(st) && WEXITSTATUS(st) == 0) << "status " << st << "\n" << c.err();
    EXPECT_NE(c.out().find("resuming from " + dir + "/checkpoints/" + checkpoint_name(newest)),
              std::string::npos)
        << c.out();
    expect_as_reference(dir, ref);
}

TEST(Restart, BinaryStoppedBySigtermSigusr1AndSigintExits75AndResumesToTheSameDigest) {
    const nlohmann::json ref = reference();
    const std::string dir = fresh_run_dir("restart", "signals");
    std::uint64_t last = 0;
    int leg = 0;
    for (const int sig : {SIGTERM, SIGUSR1, SIGINT}) {
        Child c(run_args(dir, 700), dir + "." + std::to_string(++leg));
        // the handlers are installed before the first checkpoint of a leg can be written
        const std::uint64_t got = wait_for_checkpoint(c, dir, last);
        ASSERT_GT(got, 0u) << c.out() << c.err();
        c.signal(sig);
        const int st = c.wait();
        ASSERT_TRUE(WIFEXITED(st)) << "signal " << sig << ": status " << st;
        EXPECT_EQ(WEXITSTATUS(st), kExitCheckpointed) << "signal " << sig << "\n" << c.err();
        EXPECT_NE(c.out().find("signal at step"), std::string::npos) << c.out();
        EXPECT_FALSE(fs::exists(dir + "/result.json"));
        const std::uint64_t now = step_of(list_checkpoints(dir + "/checkpoints").front());
        EXPECT_GE(now, got);
        last = now;
    }
    Child c(run_args(dir, 700), dir + ".end");
    const int st = c.wait();
    ASSERT_TRUE(WIFEXITED(st) && WEXITSTATUS(st) == 0) << "status " << st << "\n" << c.err();
    EXPECT_NE(c.out().find("resuming from " + dir + "/checkpoints/" + checkpoint_name(last)),
              std::string::npos)
        << c.out();
    expect_as_reference(dir, ref);
}

namespace {

/// Runs the small scene in process to a stop early in the last hold but one (checkpoints
/// kept: the ends of the two holds before and the stop); returns the stop's checkpoint, the
/// previous one through `previous`.
std::string stopped_late(const std::string& dir, const nlohmann::json& ref, std::string& previous) {
    Threads threads(1);
    const std::uint64_t H = ref.at("engine").at("hold_steps"), holds = ref.at("holds");
    RunOptions o = quiet_run_options(dir);
    o.stop_at_step = (holds - 2) * H + 500;
    if (run_scene(small_scene(), o).exit_code != kExitCheckpointed)
        throw std::runtime_error("the run did not stop");
    const auto ck = list_checkpoints(dir + "/checkpoints");
    if (ck.size() < 2)
        throw std::runtime_error("fewer than two checkpoints");
    previous = ck[1];
    return ck[0];
}

/// Flips one bit in the middle of the raw bytes of a Vec3 dataset of a checkpoint.
void flip_dataset_bit(const std::string& path, const std::string& name) {
    std::vector<Vec3> v;
    {
        H5File f(path, H5File::Mode::Read);
        f.read(name, v);
    }
    const std::string raw(reinterpret_cast<const char*>(v.data()), v.size() * sizeof(Vec3));
    std::string bytes = file_bytes(path);
    const std::size_t at = bytes.find(raw);
    if (at == std::string::npos)
        throw std::runtime_error(name + " not found verbatim in " + path);
    bytes[at + raw.size() / 2] = char(bytes[at + raw.size() / 2] ^ 0x01);
    put_file_bytes(path, bytes);
}

} // namespace

TEST(Restart, AFlippedByteInTheNewestCheckpointsSceneFallsBackInsteadOfRefusingTheRun) {
    const nlohmann::json ref = reference();
    const std::string dir = fresh_run_dir("restart", "scene_flip");
    std::string previous;
    const std::string newest = stopped_late(dir, ref, previous);
    // one byte of the scene attribute: still a string, now of a "different scene"
    std::string bytes = file_bytes(newest);
    const std::string scene = read_checkpoint_meta(newest).scene;
    const std::size_t at = bytes.find(scene);
    ASSERT_NE(at, std::string::npos);
    const std::size_t k = at + scene.find("\"seed\"") + 1;
    bytes[k] = char(bytes[k] ^ 0x01);
    put_file_bytes(newest, bytes);
    EXPECT_THROW(read_checkpoint_meta(newest), std::runtime_error);

    Child c(run_args(dir, 0), dir + ".resume");
    const int st = c.wait();
    ASSERT_TRUE(WIFEXITED(st) && WEXITSTATUS(st) == 0) << "status " << st << "\n" << c.err();
    EXPECT_EQ(c.err().find("different scene"), std::string::npos) << c.err();
    EXPECT_NE(c.err().find("damaged: checksum of the file"), std::string::npos) << c.err();
    EXPECT_NE(c.out().find("resuming from " + previous), std::string::npos) << c.out();
    expect_as_reference(dir, ref);
}

TEST(Restart, TruncatedNewestCheckpointFallsBackToThePreviousOne) {
    const nlohmann::json ref = reference();
    const std::string dir = fresh_run_dir("restart", "truncated");
    std::string previous;
    const std::string newest = stopped_late(dir, ref, previous);
    const auto size = fs::file_size(newest);
    fs::resize_file(newest, size / 2);

    Child c(run_args(dir, 0), dir + ".resume");
    const int st = c.wait();
    ASSERT_TRUE(WIFEXITED(st) && WEXITSTATUS(st) == 0) << "status " << st << "\n" << c.err();
    EXPECT_NE(c.err().find("checkpoint " + newest + " is unusable"), std::string::npos) << c.err();
    EXPECT_NE(c.out().find("resuming from " + previous), std::string::npos) << c.out();
    expect_as_reference(dir, ref);
}

TEST(Restart, AlteredNewestCheckpointFailsItsChecksumAndIsSkipped) {
    const nlohmann::json ref = reference();
    const std::string dir = fresh_run_dir("restart", "altered");
    std::string previous;
    const std::string newest = stopped_late(dir, ref, previous);
    flip_dataset_bit(newest, "state/v");
    {
        const RunSetup probe = setup_run(small_scene(), [] {
            PackingReport rep;
            return obtain_packing(small_scene(), shared_packings(), rep, true);
        }());
        SpinUpState sp;
        CheckpointMeta m;
        try {
            load_checkpoint(newest, *probe.sim, sp, m);
            ADD_FAILURE() << "the altered checkpoint loaded";
        } catch (const std::runtime_error& e) {
            EXPECT_NE(std::string(e.what()).find("damaged: checksum of the file"), std::string::npos)
                << e.what();
        }
    }

    Child c(run_args(dir, 0), dir + ".resume");
    const int st = c.wait();
    ASSERT_TRUE(WIFEXITED(st) && WEXITSTATUS(st) == 0) << "status " << st << "\n" << c.err();
    EXPECT_NE(c.err().find("checkpoint " + newest + " is unusable"), std::string::npos) << c.err();
    EXPECT_NE(c.err().find("damaged: checksum of the file"), std::string::npos) << c.err();
    EXPECT_NE(c.out().find("resuming from " + previous), std::string::npos) << c.out();
    expect_as_reference(dir, ref);
}
