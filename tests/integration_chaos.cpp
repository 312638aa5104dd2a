// A sweep under random `kill -9` (issue 31, "keep it so"): the runner alone (its workers
// then checkpoint on their parent-death SIGTERM), one of its workers, or the whole process
// group, at random moments, the same command started again after each; at the end every
// run is done once, with the digests, critical spins, steps and holds of the uninterrupted
// sweep, the database's integrity check is ok and no temporary file is left.
// RUBBLE_CHAOS_KILLS (default 5), RUBBLE_CHAOS_SEED (default: from the clock, printed) and
// RUBBLE_CHAOS_RUNS (runs in the sweep, default 3) set it; bench/README.md, "Faults", gives
// the 20-kill run.
#include "db/database.hpp"
#include "tests/process.hpp"
#include "tests/sweep_support.hpp"

#include <gtest/gtest.h>

#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <random>
#include <string>
#include <thread>
#include <vector>

namespace rubble {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;
using test::Child;
using test::Ran;
using test::results_text;
using test::run;
using test::spawn;
using test::TempDir;

int env_int(const char* name, int fallback) {
    const char* v = std::getenv(name);
    return v ? std::atoi(v) : fallback;
}

std::int64_t count(const std::string& db_path, const std::string& sql) {
    const Database db(db_path, Database::ReadOnly{});
    return db.query(sql).rows.at(0).at(0).get<std::int64_t>();
}

TEST(Chaos, RandomKill9sOfTheRunnerItsWorkersAndItsGroupLoseNoRunDuplicateNoneAndChangeNoBit) {
    TempDir tmp;
    const int kills = env_int("RUBBLE_CHAOS_KILLS", 5);
    const int runs = std::max(1, env_int("RUBBLE_CHAOS_RUNS", 3));
    const unsigned seed = std::getenv("RUBBLE_CHAOS_SEED")
                              ? unsigned(std::strtoul(std::getenv("RUBBLE_CHAOS_SEED"), nullptr, 10))
                              : unsigned(std::chrono::steady_clock::now().time_since_epoch().count());
    std::printf("chaos: %d kills over a sweep of %d runs, RUBBLE_CHAOS_SEED=%u\n", kills, runs, seed);
    std::mt19937 rng(seed);
    json radii = json::array();
    for (int k = 0; k < runs; ++k) radii.push_back(0.3 + 0.5 * k / std::max(1, runs - 1));
    const std::string spec = test::write_spec(tmp, "chaos", test::longer_base(), {{"core_radius", radii}});
    auto args = [&](const std::string& db) {
        return std::vector<std::string>{test::kBinary, "sweep", "run", spec, "--db", db, "--jobs", "2", "--threads", "1"};
    };

    fs::create_directories(tmp.dir / "whole");
    const std::string whole_db = tmp.file("whole/results.db");
    const auto t0 = std::chrono::steady_clock::now();
    const Ran whole = run(args(whole_db), tmp.file("whole"), 600.0);
    ASSERT_EQ(whole.code, 0) << whole.out << whole.err;
    const double wall = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    const std::string reference = results_text(whole_db);

    fs::create_directories(tmp.dir / "chaos");
    const std::string db = tmp.file("chaos/results.db");
    int done = 0, starts = 0, by_kind[3] = {0, 0, 0};
    // kills spread over the sweep's uninterrupted time, each after a random delay
    std::uniform_real_distribution<double> delay(0.05, std::max(0.2, 2.0 * wall / std::max(1, kills)));
    Child runner;
    bool alive = false;
    while (done < kills) {
        if (!alive) {
            runner = spawn(args(db), tmp.file("chaos/runner-" + std::to_string(starts++)), true);
            alive = true;
        }
        std::this_thread::sleep_for(std::chrono::duration<double>(delay(rng)));
        int status = 0;
        if (::waitpid(runner.pid, &status, WNOHANG) == runner.pid) {
            alive = false;
            const int code = test::shell_status(status);
            ASSERT_TRUE(code == 0 || code == 75) << "runner exit " << code << "\n" << runner.out() << runner.err();
            if (code == 0) break; // the sweep ended before all kills landed
            continue;
        }
        int kind = std::uniform_int_distribution<int>(0, 2)(rng);
        const std::vector<pid_t> workers = test::children_of(runner.pid);
        if (kind == 1 && workers.empty()) kind = 0;
        if (kind == 0) ::kill(runner.pid, SIGKILL);
        if (kind == 1) ::kill(workers[std::uniform_int_distribution<std::size_t>(0, workers.size() - 1)(rng)], SIGKILL);
        if (kind == 2) ::kill(-runner.pid, SIGKILL);
        ++done;
        ++by_kind[kind];
        if (kind != 1) {
            ::waitpid(runner.pid, &status, 0);
            alive = false;
            // the runner's orphaned workers checkpoint and go (the next one waits for their
            // run directory's lock in any case)
        }
    }
    // to the end: the same command until it says done
    int restarts = 0;
    for (int code = -1; code != 0 && restarts < 20; ++restarts) {
        if (alive) {
            code = test::wait_for(runner, 600.0);
            alive = false;
        } else {
            const Ran r = run(args(db), tmp.file("chaos/end-" + std::to_string(restarts)), 600.0);
            code = r.code;
            ASSERT_TRUE(code == 0 || code == 75) << r.out << r.err;
        }
    }
    std::printf("chaos: %d kills (%d of the runner, %d of a worker, %d of the group), %d runner "
                "starts, %d to finish\n",
                done, by_kind[0], by_kind[1], by_kind[2], starts, restarts);
    EXPECT_EQ(count(db, "SELECT count(*) FROM runs WHERE status = 'done'"), runs) << "runs lost";
    EXPECT_EQ(count(db, "SELECT count(*) FROM results"), runs) << "results duplicated or lost";
    EXPECT_EQ(count(db, "SELECT count(*) FROM holds"), count(whole_db, "SELECT count(*) FROM holds"));
    EXPECT_EQ(results_text(db), reference) << "not the bits of the uninterrupted sweep";
    EXPECT_EQ(test::integrity(db), "ok");
    for (const auto& e : fs::recursive_directory_iterator(tmp.dir / "chaos"))
        EXPECT_EQ(e.path().filename().string().find(".tmp"), std::string::npos) << "left behind: " << e.path();
    std::printf("chaos: %lld of %d runs done, %lld results, %lld holds (uninterrupted: %lld), %s\n",
                static_cast<long long>(count(db, "SELECT count(*) FROM runs WHERE status = 'done'")), runs,
                static_cast<long long>(count(db, "SELECT count(*) FROM results")),
                static_cast<long long>(count(db, "SELECT count(*) FROM holds")),
                static_cast<long long>(count(whole_db, "SELECT count(*) FROM holds")),
                results_text(db) == reference ? "every digest, spin, step count and hold equal"
                                              : "RESULTS DIFFER");
}

} // namespace
} // namespace rubble
