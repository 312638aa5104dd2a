// Faults of the machine around a run or a sweep (issue 31, items 6, 11, 12, 13): a full disk
// (a small tmpfs, filled at random points or before a step) ends a run or a sweep with
// status 74 and "No space left on device", never a crash, and loses nothing (the same
// command resumes to the uninterrupted bits; the database's integrity check stays ok); a
// full database leaves the finished run unfailed, its result in its directory; a lock held
// past the busy timeout is waited for; `sweep status` reads only; a worker killed by a
// signal is given back, not counted as an attempt; stale temporaries of dead processes are
// removed. RUBBLE_DISKFULL_POINTS (default 3) and RUBBLE_DISKFULL_SEED set the random fills
// (bench/README.md, "Faults": the 20-point run).
#include "db/database.hpp"
#include "pipeline/study/sweep.hpp"
#include "tests/process.hpp"
#include "tests/sweep_support.hpp"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <sqlite3.h>

#include <fcntl.h>
#include <signal.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cerrno>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <random>
#include <string>
#include <thread>
#include <vector>

namespace rubble {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;
using ::testing::AllOf;
using ::testing::AnyOf;
using ::testing::HasSubstr;
using ::testing::Not;
using test::Child;
using test::kBinary;
using test::kFastBase;
using test::longer_base;
using test::Ran;
using test::integrity;
using test::read_text;
using test::results_text;
using test::run;
using test::run_ids;
using test::runs_table;
using test::spawn;
using test::sweep_run_args;
using test::TempDir;
using test::wait_for;
using test::write_spec;

constexpr int kIoError = 74;

/// A tmpfs of `kib` KiB mounted at `dir` for the scope (unmounted at the end); `mounted`
/// false with the reason when this machine cannot (not root, no mount in the container).
struct Tmpfs {
    std::string dir, why;
    bool mounted = false;
    Tmpfs(const std::string& at, int kib) : dir(at) {
        fs::create_directories(dir);
        const std::string cmd =
            "mount -t tmpfs -o size=" + std::to_string(kib) + "k tmpfs '" + dir + "' 2>&1";
        FILE* p = ::popen(cmd.c_str(), "r");
        char buf[512];
        while (p && std::fgets(buf, sizeof buf, p)) why += buf;
        mounted = p && ::pclose(p) == 0;
        if (!mounted && why.empty()) why = "mount failed";
    }
    ~Tmpfs() {
        if (mounted && std::system(("umount '" + dir + "' 2>/dev/null").c_str()) != 0)
            (void)std::system(("umount -l '" + dir + "'").c_str());
    }
};

#define SKIP_UNLESS_MOUNTED(t)                                                                   \
    if (!(t).mounted)                                                                            \
    GTEST_SKIP() << "cannot mount a tmpfs at " << (t).dir << " (" << (t).why                     \
                 << "): the disk-full tests need root and the mount capability"

/// Fills the filesystem of dir with dir/filler until it is full, then gives `leave` bytes
/// back (rounded to its pages).
void fill(const std::string& dir, std::size_t leave) {
    const std::string path = dir + "/filler";
    const int fd = ::open(path.c_str(), O_WRONLY | O_CREAT | O_APPEND, 0644);
    ASSERT_GE(fd, 0) << std::strerror(errno);
    std::vector<char> chunk(1 << 16, 'x');
    for (std::size_t n = chunk.size(); n > 0; n /= 2)
        while (::write(fd, chunk.data(), n) == ssize_t(n)) {
        }
    const off_t size = ::lseek(fd, 0, SEEK_END);
    if (leave > 0) {
        ASSERT_EQ(::ftruncate(fd, size > off_t(leave) ? size - off_t(leave) : 0), 0);
    }
    ::close(fd);
}
void unfill(const std::string& dir) { fs::remove(dir + "/filler"); }

/// The random fills: RUBBLE_DISKFULL_POINTS (default 3) and RUBBLE_DISKFULL_SEED (default:
/// from the clock), printed so that a failure can be repeated.
struct Points {
    int count = 3;
    unsigned seed = 0;
    std::mt19937 rng;
    Points() {
        if (const char* n = std::getenv("RUBBLE_DISKFULL_POINTS")) count = std::max(1, std::atoi(n));
        const char* s = std::getenv("RUBBLE_DISKFULL_SEED");
        seed = s ? unsigned(std::strtoul(s, nullptr, 10))
                 : unsigned(std::chrono::steady_clock::now().time_since_epoch().count());
        rng.seed(seed);
        std::printf("disk full at %d random points, RUBBLE_DISKFULL_SEED=%u\n", count, seed);
    }
    double uniform(double a, double b) { return std::uniform_real_distribution<double>(a, b)(rng); }
    /// The next point: a fill after up to max_delay seconds leaving 0-128 KiB (less than
    /// one checkpoint); its description, for a trace.
    std::string next(int p, double max_delay, double& delay, std::size_t& leave) {
        delay = uniform(0.0, max_delay);
        leave = std::size_t(uniform(0.0, 128.0 * 1024.0));
        return "point " + std::to_string(p) + ": fill after " + std::to_string(delay) + " s leaving " +
               std::to_string(leave) + " bytes";
    }
};

/// Starts the command, fills the disk of `dir` after `delay` seconds leaving `leave` bytes,
/// and waits for the command: it must end by itself (no signal), either finished (0) or
/// stopped by the full disk (74, naming "No space left on device" and how to resume);
/// counted in the tally. Its output, for more checks.
struct Tally {
    int stopped = 0, finished = 0, crashed = 0, other = 0;
    /// The summary line of `points` fills of `what`s; `rest`: what every one also showed.
    void print(int points, const char* what, const char* rest) const {
        std::printf("%d points: %d %ss stopped with status 74, %d finished before the disk filled, "
                    "%d crashed, %d other statuses; %s unless said above\n",
                    points, stopped, what, finished, crashed, other, rest);
    }
};
Ran fill_while_running(const std::vector<std::string>& args, const std::string& log_stem,
                       const std::string& dir, double delay, std::size_t leave, Tally& tally) {
    const Child c = spawn(args, log_stem);
    std::this_thread::sleep_for(std::chrono::duration<double>(delay));
    fill(dir, leave);
    const Ran r{wait_for(c), c.out(), c.err()};
    EXPECT_LT(r.code, 128) << "killed by signal " << r.code - 128 << "\n" << r.out << r.err;
    EXPECT_THAT(r.code, AnyOf(0, kIoError)) << r.out << r.err;
    if (r.code == kIoError) {
        ++tally.stopped;
        EXPECT_THAT(r.err, AllOf(HasSubstr("No space left on device"), HasSubstr("run the same command")));
    }
    tally.finished += r.code == 0;
    tally.crashed += r.code >= 128;
    tally.other += r.code != 0 && r.code != kIoError && r.code < 128;
    return r;
}

double seconds_since(std::chrono::steady_clock::time_point t0) {
    return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}

/// A scene file of the longer 200-grain run (about ten holds).
std::string write_scene(const TempDir& tmp) {
    const std::string path = tmp.file("scene.json");
    std::ofstream(path) << longer_base().dump();
    return path;
}

std::vector<std::string> run_args(const std::string& scene, const std::string& out,
                                  const std::string& packings) {
    return {kBinary, "run", scene, "--out", out, "--packings", packings, "--threads", "1",
            "--checkpoint-steps", "100"};
}

// --- item 6: a full disk during a run ---------------------------------------------------------

TEST(DiskFull, ARunFilledAtRandomPointsExits74NamingTheCauseNeverCrashesAndResumesToTheSameBits) {
    TempDir tmp;
    const std::string scene = write_scene(tmp);
    const auto t0 = std::chrono::steady_clock::now();
    const Ran ref = run(run_args(scene, tmp.file("ref"), tmp.file("ref-packings")), tmp.file("ref"));
    ASSERT_EQ(ref.code, 0) << ref.out << ref.err;
    const double wall = seconds_since(t0);
    const json reference = json::parse(read_text(tmp.file("ref/result.json")));
    const std::string reference_holds = read_text(tmp.file("ref/holds.csv"));

    Tmpfs disk(tmp.file("disk"), 8192);
    SKIP_UNLESS_MOUNTED(disk);
    Points points;
    Tally tally;
    for (int p = 0; p < points.count; ++p) {
        const std::string out = disk.dir + "/run-" + std::to_string(p);
        const std::string packings = disk.dir + "/packings";
        if (p % 3 == 0) fs::remove_all(packings); // so that a fill can hit the preparation too
        double delay = 0.0;
        std::size_t leave = 0;
        SCOPED_TRACE(points.next(p, 0.6 * wall, delay, leave)); // the reference prepared the packing
        fill_while_running(run_args(scene, out, packings), tmp.file("cut" + std::to_string(p)), disk.dir,
                           delay, leave, tally);
        unfill(disk.dir);
        const Ran again = run(run_args(scene, out, packings), tmp.file("again" + std::to_string(p)));
        ASSERT_EQ(again.code, 0) << again.out << again.err;
        const json r = json::parse(read_text(out + "/result.json"));
        EXPECT_EQ(r["state_digest"], reference["state_digest"]);
        EXPECT_EQ(r["critical_spin"], reference["critical_spin"]);
        EXPECT_EQ(r["steps"], reference["steps"]);
        EXPECT_EQ(read_text(out + "/holds.csv"), reference_holds);
        fs::remove_all(out);
    }
    tally.print(points.count, "run", "every run resumed to the uninterrupted digest");
}

// --- item 11: a full disk during a sweep ------------------------------------------------------

TEST(DiskFull, ASweepFilledAtRandomPointsExits74LosesNothingKeepsTheDatabaseIntactAndResumes) {
    TempDir tmp;
    const json grid{{"core_radius", {0.5, 0.7}}};
    const std::string spec = write_spec(tmp, "full", longer_base(), grid);
    fs::create_directories(tmp.dir / "ref");
    const auto t0 = std::chrono::steady_clock::now();
    const Ran ref = run(sweep_run_args(spec, tmp.file("ref/results.db")), tmp.file("ref"));
    ASSERT_EQ(ref.code, 0) << ref.out << ref.err;
    const double wall = seconds_since(t0);
    const std::string reference = results_text(tmp.file("ref/results.db"));

    Tmpfs disk(tmp.file("disk"), 8192);
    SKIP_UNLESS_MOUNTED(disk);
    Points points;
    Tally tally;
    for (int p = 0; p < points.count; ++p) {
        const std::string dir = disk.dir + "/sweep-" + std::to_string(p);
        fs::create_directories(dir);
        const std::string db = dir + "/results.db";
        double delay = 0.0;
        std::size_t leave = 0;
        SCOPED_TRACE(points.next(p, 0.8 * wall, delay, leave));
        fill_while_running(sweep_run_args(spec, db), tmp.file("cut" + std::to_string(p)), disk.dir, delay,
                           leave, tally);
        unfill(disk.dir); // (a reader may need room for the database's shared-memory file)
        if (fs::exists(db)) {
            EXPECT_EQ(integrity(db), "ok");
            for (const auto& [id, row] : runs_table(db)) EXPECT_NE(row.status, "failed") << id << ": " << row.error;
        }
        const Ran again = run(sweep_run_args(spec, db), tmp.file("again" + std::to_string(p)));
        ASSERT_EQ(again.code, 0) << again.out << again.err;
        EXPECT_EQ(integrity(db), "ok");
        EXPECT_EQ(results_text(db), reference);
        fs::remove_all(dir);
    }
    tally.print(points.count, "sweep",
                "no run failed, every integrity check ok and every sweep resumed to the "
                "uninterrupted results");
}

TEST(DiskFull, ARunsDirectoryFullBeforeAWorkerStartsGivesTheRunBackAndExits74) {
    TempDir tmp;
    const std::string spec = write_spec(tmp, "nospace", kFastBase, {{"core_radius", {0.5}}});
    const std::string db = tmp.file("results.db");
    Tmpfs disk(tmp.file("runs"), 1024);
    SKIP_UNLESS_MOUNTED(disk);
    fill(disk.dir, 0);
    const Ran r = run(sweep_run_args(spec, db, {"--runs-dir", disk.dir}), tmp.file("r"));
    EXPECT_EQ(r.code, kIoError) << r.out << r.err;
    EXPECT_THAT(r.err, AllOf(HasSubstr("No space left on device"), HasSubstr("run the same command")));
    const std::string id = run_ids(spec).at(0);
    {
        const auto row = runs_table(db).at(id);
        EXPECT_EQ(row.status, "pending") << "not left running under the runner's lease";
        EXPECT_EQ(row.attempts, 0);
        EXPECT_THAT(row.error, HasSubstr("No space left on device"));
    }
    unfill(disk.dir);
    const Ran again = run(sweep_run_args(spec, db, {"--runs-dir", disk.dir}), tmp.file("again"));
    ASSERT_EQ(again.code, 0) << again.out << again.err;
    const auto row = runs_table(db).at(id);
    EXPECT_EQ(row.status, "done");
    EXPECT_EQ(row.attempts, 1);
}

TEST(DiskFull, AFullDatabaseNeitherFailsTheFinishedRunNorLosesItsResult) {
    TempDir tmp;
    const std::string spec = write_spec(tmp, "dbfull", longer_base(), {{"core_radius", {0.5}}});
    Tmpfs disk(tmp.file("db"), 1024);
    SKIP_UNLESS_MOUNTED(disk);
    const std::string db = disk.dir + "/results.db";
    const std::string runs = tmp.file("runs");
    const Child c = spawn(sweep_run_args(spec, db, {"--runs-dir", runs}), tmp.file("r"));
    const auto t0 = std::chrono::steady_clock::now();
    while (c.out().find("start ") == std::string::npos && seconds_since(t0) < 60)
        std::this_thread::sleep_for(std::chrono::milliseconds(5));
    fill(disk.dir, 0); // the worker runs on; its result cannot be recorded
    const int code = wait_for(c);
    const std::string err = c.err();
    EXPECT_EQ(code, kIoError) << c.out() << err;
    EXPECT_THAT(err, AllOf(HasSubstr("database or disk is full"), HasSubstr("No space left on device"),
                           HasSubstr("run the same command")));
    const std::string id = run_ids(spec).at(0);
    EXPECT_EQ(integrity(db), "ok");
    EXPECT_NE(runs_table(db).at(id).status, "failed");
    const json result = json::parse(read_text(runs + "/" + id + "/result.json"));
    EXPECT_EQ(result["status"], "completed") << "the result waits in its run directory";
    unfill(disk.dir);
    const Ran again = run(sweep_run_args(spec, db, {"--runs-dir", runs}), tmp.file("again"));
    ASSERT_EQ(again.code, 0) << again.out << again.err;
    const auto row = runs_table(db).at(id);
    EXPECT_EQ(row.status, "done");
    EXPECT_EQ(row.state_digest, result["state_digest"]);
    EXPECT_THAT(read_text(runs + "/" + id + "/run.log"), HasSubstr("already complete"));
    EXPECT_EQ(integrity(db), "ok");
}

// --- item 11: locks ---------------------------------------------------------------------------

/// Holds the write lock of a database (BEGIN IMMEDIATE) until released.
struct WriteLock {
    sqlite3* db = nullptr;
    explicit WriteLock(const std::string& path) {
        EXPECT_EQ(sqlite3_open(path.c_str(), &db), SQLITE_OK);
        EXPECT_EQ(sqlite3_exec(db, "BEGIN IMMEDIATE", nullptr, nullptr, nullptr), SQLITE_OK)
            << sqlite3_errmsg(db);
    }
    void release() {
        if (db) {
            sqlite3_exec(db, "COMMIT", nullptr, nullptr, nullptr);
            sqlite3_close(db);
            db = nullptr;
        }
    }
    ~WriteLock() { release(); }
};

TEST(DatabaseLock, HeldPastTheBusyTimeoutItIsWaitedForAndCostsTheRunNoAttempt) {
    TempDir tmp;
    const std::string spec = write_spec(tmp, "locked", kFastBase, {{"core_radius", {0.5}}});
    const std::string db = tmp.file("results.db");
    // a busy timeout of 0.3 s, and a lock held for 4 s while the run finishes
    const Child c = spawn(sweep_run_args(spec, db), tmp.file("r"), false,
                          {{"RUBBLE_DB_BUSY_TIMEOUT_MS", "300"}});
    const auto t0 = std::chrono::steady_clock::now();
    while (c.out().find("start ") == std::string::npos && seconds_since(t0) < 60)
        std::this_thread::sleep_for(std::chrono::milliseconds(5));
    {
        WriteLock lock(db);
        std::this_thread::sleep_for(std::chrono::seconds(4));
    }
    const int code = wait_for(c);
    EXPECT_EQ(code, 0) << c.out() << c.err();
    EXPECT_THAT(c.err(), HasSubstr("locked"));
    const auto row = runs_table(db).at(run_ids(spec).at(0));
    EXPECT_EQ(row.status, "done") << row.error;
    EXPECT_EQ(row.attempts, 1);
    EXPECT_EQ(row.error, "");
}

TEST(SweepStatusCommand, ReadsOnlySoAWriterHoldingTheLockNeitherBlocksNorFailsIt) {
    TempDir tmp;
    const std::string spec = write_spec(tmp, "reader", kFastBase, {{"core_radius", {0.5}}});
    const std::string db = tmp.file("results.db");
    ASSERT_EQ(run(sweep_run_args(spec, db), tmp.file("r")).code, 0);
    const std::string id = run_ids(spec).at(0);
    // the result as a batch task leaves it: in its directory, not in the database
    {
        sqlite3* h = nullptr;
        ASSERT_EQ(sqlite3_open(db.c_str(), &h), SQLITE_OK);
        ASSERT_EQ(sqlite3_exec(h, "DELETE FROM holds; DELETE FROM results; UPDATE runs SET status = 'pending'",
                               nullptr, nullptr, nullptr), SQLITE_OK);
        sqlite3_close(h);
    }
    WriteLock lock(db);
    const auto t0 = std::chrono::steady_clock::now();
    const Ran st = run({kBinary, "sweep", "status", "--db", db}, tmp.file("status"), 60.0);
    EXPECT_LT(seconds_since(t0), 5.0) << "waited for the lock";
    EXPECT_EQ(st.code, 0) << st.out << st.err;
    EXPECT_THAT(st.out, AllOf(HasSubstr("sweep reader: 1 runs: done 0, running 0, failed 0, pending 1"),
                              HasSubstr("not collected"), HasSubstr("rubble sweep collect --db " + db)));
    lock.release();
    EXPECT_EQ(runs_table(db).at(id).status, "pending") << "status recorded nothing";
}

// --- item 12: a worker killed by a signal -------------------------------------------------------

TEST(SweepRunner, AWorkerKilledBySignalsIsGivenBackUncountedAndNamedNeverFailed) {
    TempDir tmp;
    const std::string spec = write_spec(tmp, "oom", longer_base(), {{"core_radius", {0.5}}});
    const std::string db = tmp.file("results.db");
    const std::string id = run_ids(spec).at(0);
    const std::string holds = tmp.file("runs/" + id + "/holds.csv");
    // killed three times (the default --max-attempts), each time once the run has a hold
    for (int k = 0; k < 3; ++k) {
        SCOPED_TRACE("kill " + std::to_string(k + 1));
        const Child c = spawn(sweep_run_args(spec, db), tmp.file("r" + std::to_string(k)));
        const std::size_t before = fs::exists(holds) ? test::line_count(holds) : 0;
        const auto t0 = std::chrono::steady_clock::now();
        std::vector<pid_t> workers;
        while (seconds_since(t0) < 60) {
            workers = test::children_of(c.pid);
            if (!workers.empty() && fs::exists(holds) && test::line_count(holds) > std::max<std::size_t>(before, 1))
                break;
            std::this_thread::sleep_for(std::chrono::milliseconds(5));
        }
        ASSERT_EQ(workers.size(), 1u);
        ::kill(workers[0], SIGKILL);
        const int code = wait_for(c);
        EXPECT_EQ(code, 75) << c.out() << c.err();
        EXPECT_THAT(c.err(), AllOf(HasSubstr("SIGKILL"), HasSubstr("not an engine error"),
                                   HasSubstr("run the same command again")));
        const auto row = runs_table(db).at(id);
        EXPECT_EQ(row.status, "pending");
        EXPECT_EQ(row.attempts, 0);
        EXPECT_THAT(row.error, HasSubstr("killed by SIGKILL"));
    }
    const Ran last = run(sweep_run_args(spec, db), tmp.file("last"));
    EXPECT_EQ(last.code, 0) << last.out << last.err;
    const auto row = runs_table(db).at(id);
    EXPECT_EQ(row.status, "done");
    EXPECT_EQ(row.attempts, 1);
}

// --- item 13: stale temporaries -----------------------------------------------------------------

/// A pid that was a process and is no more.
pid_t dead_pid() {
    const pid_t p = ::fork();
    if (p == 0) ::_exit(0);
    ::waitpid(p, nullptr, 0);
    return p;
}

TEST(StaleTemporaries, ThoseOfDeadProcessesAndAllInTheLockedRunDirectoryAreRemovedALiveOnesKept) {
    TempDir tmp;
    const std::string scene = write_scene(tmp);
    const std::string out = tmp.file("run"), packings = tmp.file("packings");
    fs::create_directories(out + "/checkpoints");
    fs::create_directories(packings);
    const std::string dead = std::to_string(dead_pid()), live = std::to_string(::getpid());
    const std::vector<std::string> stale{out + "/holds.csv.tmp." + dead, out + "/result.json.tmp." + live,
                                         out + "/holds.h5.tmp",
                                         out + "/checkpoints/ckpt-000000000100.h5.tmp",
                                         packings + "/packing-0123456789abcdef.h5.tmp." + dead};
    const std::string kept = packings + "/packing-fedcba9876543210.h5.tmp." + live;
    for (const auto& f : stale) std::ofstream(f) << "partial";
    std::ofstream(kept) << "being written by a live process";
    const Ran r = run({kBinary, "run", scene, "--out", out, "--packings", packings, "--threads", "1",
                       "--stop-at-step", "1"},
                      tmp.file("r"));
    EXPECT_EQ(r.code, 75) << r.out << r.err;
    for (const auto& f : stale) EXPECT_FALSE(fs::exists(f)) << f;
    EXPECT_TRUE(fs::exists(kept)) << "the temporary of a live process in the shared cache";
}

} // namespace
} // namespace rubble
