// A signal that comes while `rubble run` prepares its packing (issue 9: Slurm's USR1 before
// the time limit can come at any time, the first task of a sweep prepares the packing):
// the run is not killed (SIGUSR1's default action); it finishes the preparation, caches
// the packing, stops at its first chunk with a checkpoint and exits 75. SIGHUP, SIGQUIT and
// SIGPIPE stop a run as SIGTERM does (issue 31, item 13).
#include "engine/checkpoint.hpp"

#include <gtest/gtest.h>

#include <fcntl.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

namespace rubble {
namespace {

namespace fs = std::filesystem;

std::string read_all(const std::string& path) {
    std::ifstream in(path);
    std::stringstream ss;
    ss << in.rdbuf();
    return ss.str();
}

/// The step in a checkpoint's name (checkpoints/ckpt-<step>.h5).
std::uint64_t step_of(const std::string& path) {
    const std::string name = fs::path(path).stem().string();
    return std::stoull(name.substr(name.find('-') + 1));
}

/// A fresh directory for one test with the scene of a short 200-grain run, and the paths
/// of its run directory, packing cache and output log.
struct RunFiles {
    fs::path dir;
    std::string scene, out, packings, log;
};
RunFiles run_files(const std::string& name) {
    RunFiles f;
    f.dir = fs::path(::testing::TempDir()) /
            ("rubble_run_signals_" + name + "_" + std::to_string(::getpid()));
    fs::remove_all(f.dir);
    fs::create_directories(f.dir);
    f.scene = (f.dir / "scene.json").string();
    f.out = (f.dir / "run").string();
    f.packings = (f.dir / "packings").string();
    f.log = (f.dir / "out.log").string();
    std::ofstream(f.scene) << R"({"particles": 200, "cohesion": {"shell": 0.1},
        "spinup": {"omega0": 1.2, "d_omega": 0.03, "hold_time": 0.4},
        "stop": {"holds_after_failure": 1},
        "preparation": {"collapse_time": 5, "compaction_time": 1.5, "relax_time": 0.5}})";
    return f;
}

/// Starts `rubble run scene --out out --packings packings --threads 1` with its output in
/// log; returns its pid (negative if fork failed).
pid_t start_run(const std::string& scene, const std::string& out, const std::string& packings,
                const std::string& log) {
    const pid_t pid = ::fork();
    if (pid != 0) return pid;
    const int fd = ::open(log.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
    ::dup2(fd, 1);
    ::dup2(fd, 2);
    std::vector<std::string> args{RUBBLE_BINARY, "run",    scene,       "--out", out,
                                  "--packings",  packings, "--threads", "1"};
    std::vector<char*> argv;
    for (auto& a : args)
        argv.push_back(a.data());
    argv.push_back(nullptr);
    ::execv(RUBBLE_BINARY, argv.data());
    ::_exit(127);
}

TEST(RunSignals, SignalDuringPackingPreparationStopsAtTheFirstChunkWithThePackingCached) {
    const RunFiles f = run_files("prep");
    const fs::path& dir = f.dir;
    const std::string &scene = f.scene, &out = f.out, &packings = f.packings, &log = f.log;
    for (const int sig : {SIGUSR1, SIGTERM}) {
        fs::remove_all(out);
        fs::remove_all(packings);
        const pid_t pid = start_run(scene, out, packings, log);
        ASSERT_GE(pid, 0);
        // The lock beside the packing is taken just before the preparation starts.
        const auto t0 = std::chrono::steady_clock::now();
        bool preparing = false;
        while (!preparing && std::chrono::steady_clock::now() - t0 < std::chrono::seconds(60)) {
            if (fs::exists(packings))
                for (const auto& e : fs::directory_iterator(packings))
                    if (e.path().extension() == ".lock")
                        preparing = true;
            if (!preparing)
                std::this_thread::sleep_for(std::chrono::milliseconds(1));
        }
        ASSERT_TRUE(preparing) << "no packing lock within 60 s";
        ::kill(pid, sig);
        int status = 0;
        ::waitpid(pid, &status, 0);
        const std::string text = read_all(log);
        ASSERT_TRUE(WIFEXITED(status))
            << "signal " << sig << ": killed, wait status " << status << "\n"
            << text;
        EXPECT_EQ(WEXITSTATUS(status), 75) << text;
        EXPECT_NE(text.find("packing: filling fraction"), std::string::npos)
            << "preparation not finished:\n"
            << text;
        EXPECT_NE(text.find("signal at step"), std::string::npos) << text;
        const auto ck = list_checkpoints(out + "/checkpoints");
        ASSERT_EQ(ck.size(), 1u) << text;
        EXPECT_LE(step_of(ck.front()), 200u) << "not stopped at the first chunk: " << ck.front();
        bool cached = false;
        for (const auto& e : fs::directory_iterator(packings))
            if (e.path().extension() == ".h5")
                cached = true;
        EXPECT_TRUE(cached) << "the packing was not cached";
    }
    if (!::testing::Test::HasFailure())
        fs::remove_all(dir);
}

TEST(RunSignals, TermRepeatedUntilTheRunExitsStillEndsWithStatus75AndItsCheckpoint) {
    // Slurm's scancel signals the run and its batch shell, which forwards the signal: the
    // run sees the same request twice, and the second may come after its checkpoint, on its
    // way out. It must not kill the run then (status 143 instead of 75).
    const RunFiles f = run_files("repeat");
    const fs::path& dir = f.dir;
    const std::string &scene = f.scene, &out = f.out, &packings = f.packings, &log = f.log;
    const pid_t pid = start_run(scene, out, packings, log);
    ASSERT_GE(pid, 0);
    // Wait for the spin-up to start, then TERM every millisecond until the process is gone.
    const auto t0 = std::chrono::steady_clock::now();
    while (read_all(log).find("steps per hold") == std::string::npos &&
           std::chrono::steady_clock::now() - t0 < std::chrono::seconds(60))
        std::this_thread::sleep_for(std::chrono::milliseconds(2));
    int status = 0, sent = 0;
    while (::waitpid(pid, &status, WNOHANG) == 0) {
        ::kill(pid, SIGTERM);
        ++sent;
        std::this_thread::sleep_for(std::chrono::milliseconds(1));
    }
    const std::string text = read_all(log);
    ASSERT_TRUE(WIFEXITED(status)) << sent << " TERMs: killed, wait status " << status << "\n"
                                   << text;
    EXPECT_EQ(WEXITSTATUS(status), 75) << text;
    EXPECT_GT(sent, 1) << "the signal came only once";
    EXPECT_NE(text.find("signal at step"), std::string::npos) << text;
    EXPECT_FALSE(list_checkpoints(out + "/checkpoints").empty()) << text;
    if (!::testing::Test::HasFailure())
        fs::remove_all(dir);
}

TEST(RunSignals, HupQuitAndPipeCheckpointAndExit75AsTermDoesAndTheRunResumesToTheSameBits) {
    const RunFiles f = run_files("hup");
    // the uninterrupted run
    int status = 0;
    pid_t pid = start_run(f.scene, f.out + "-whole", f.packings, f.log + "-whole");
    ASSERT_GE(pid, 0);
    ::waitpid(pid, &status, 0);
    ASSERT_TRUE(WIFEXITED(status) && WEXITSTATUS(status) == 0) << read_all(f.log + "-whole");
    const std::string whole = read_all(f.out + "-whole/result.json");
    const std::string digest = whole.substr(whole.find("\"state_digest\""), 40);
    for (const int sig : {SIGHUP, SIGQUIT, SIGPIPE}) {
        SCOPED_TRACE("signal " + std::to_string(sig));
        const std::string out = f.out + "-" + std::to_string(sig);
        pid = start_run(f.scene, out, f.packings, f.log);
        ASSERT_GE(pid, 0);
        const auto t0 = std::chrono::steady_clock::now();
        while (read_all(f.log).find("hold    0") == std::string::npos &&
               std::chrono::steady_clock::now() - t0 < std::chrono::seconds(60))
            std::this_thread::sleep_for(std::chrono::milliseconds(2));
        ::kill(pid, sig);
        ::waitpid(pid, &status, 0);
        const std::string text = read_all(f.log);
        ASSERT_TRUE(WIFEXITED(status)) << "killed, wait status " << status << "\n" << text;
        EXPECT_EQ(WEXITSTATUS(status), 75) << text;
        EXPECT_NE(text.find("signal at step"), std::string::npos) << text;
        EXPECT_FALSE(list_checkpoints(out + "/checkpoints").empty()) << text;
        EXPECT_FALSE(fs::exists(out + "/result.json"));
        pid = start_run(f.scene, out, f.packings, f.log);
        ::waitpid(pid, &status, 0);
        ASSERT_TRUE(WIFEXITED(status) && WEXITSTATUS(status) == 0) << read_all(f.log);
        EXPECT_NE(read_all(f.log).find("resuming from"), std::string::npos);
        const std::string r = read_all(out + "/result.json");
        EXPECT_EQ(r.substr(r.find("\"state_digest\""), 40), digest);
    }
    if (!::testing::Test::HasFailure())
        fs::remove_all(f.dir);
}

} // namespace
} // namespace rubble
