#include "db/database.hpp"
#include "tests/db_support.hpp"
#include "tests/support.hpp"

#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <sqlite3.h>

#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <functional>
#include <map>
#include <set>
#include <sstream>
#include <string>
#include <vector>

namespace rubble {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;
using ::testing::ElementsAre;
using ::testing::HasSubstr;

using rubble::test::planned_run;
using rubble::test::TempDir;

std::vector<PlannedRun> planned_runs(int n, const std::string& prefix = "r") {
    std::vector<PlannedRun> runs;
    for (int k = 0; k < n; ++k) {
        char id[32];
        std::snprintf(id, sizeof id, "%s%04d", prefix.c_str(), k);
        runs.push_back(planned_run(id, 0.5 + 0.1 * (k % 5), 0.01 * (1 + k / 5)));
    }
    return runs;
}

/// A result.json as run_scene writes it (the fields the database keeps).
json result_of(const std::string& run_id, double critical_spin) {
    return json{{"status", "completed"},
                {"stop_reason", "failure_established"},
                {"failed", true},
                {"failure_mode", "spin_deficit"},
                {"critical_spin", critical_spin},
                {"critical_hold", 7},
                {"eps_at_critical", 0.12},
                {"failure_hold", 8},
                {"final_mass_fraction", 0.97},
                {"fragments", 3},
                {"escaped", 12},
                {"steps", std::uint64_t(123456)},
                {"wall_seconds", 61.5},
                {"state_digest", "abcdef0123456789"},
                {"version", "0.1.0"},
                {"model_version", "1"},
                {"run_id", run_id},
                {"failure_pattern", "internal"},
                {"pattern_at_critical", "none"},
                {"pattern_at_failure", "internal"},
                {"packing", {{"key", "k"}}}};
}

std::vector<HoldRecord> holds_of(int n) {
    std::vector<HoldRecord> h;
    for (int k = 0; k < n; ++k) {
        HoldRecord r;
        r.hold = k;
        r.time = 1.95 * (k + 1);
        r.imposed_spin = 0.0055 * k;
        r.measured_spin = 0.0055 * k - 1e-4;
        r.a1 = 1.0;
        r.a2 = 0.99;
        r.a3 = 0.98;
        r.eps = 0.01 * k;
        r.mass_fraction = 1.0;
        r.fragments = 0;
        r.contacts = 9000 + k;
        r.disp_core = 0.25 * k;
        r.disp_surface = 0.1 * k;
        r.largest_fragment = 0.001 * k;
        h.push_back(r);
    }
    return h;
}

/// A single number from a query.
json scalar(const Database& db, const std::string& sql) {
    const QueryResult q = db.query(sql);
    if (q.rows.size() != 1 || q.rows[0].size() != 1)
        throw std::runtime_error("not one value: " + sql);
    return q.rows[0][0];
}

std::int64_t count(const Database& db, const std::string& sql) {
    return scalar(db, sql).get<std::int64_t>();
}

/// A test clock: leases are measured against `t`, moved by hand.
struct Clock {
    double t = 1.0e9;
    void attach(Database& db) {
        db.set_clock([this] { return t; });
    }
};

std::string read_text(const std::string& path) {
    std::ifstream in(path);
    std::stringstream ss;
    ss << in.rdbuf();
    return ss.str();
}

bool have_sqlite_shell() {
    return std::system("command -v sqlite3 > /dev/null 2>&1") == 0;
}

/// Output of a shell command (stdout and stderr) and its exit status.
std::pair<int, std::string> shell(const std::string& cmd) {
    std::string out;
    FILE* p = ::popen((cmd + " 2>&1").c_str(), "r");
    if (!p)
        return {-1, ""};
    char buf[4096];
    std::size_t n;
    while ((n = std::fread(buf, 1, sizeof buf, p)) > 0)
        out.append(buf, n);
    const int st = ::pclose(p);
    return {WIFEXITED(st) ? WEXITSTATUS(st) : -1, out};
}

const std::vector<std::string> kTables = {"sweeps",  "runs",  "sweep_runs",
                                          "results", "holds", "jobs"};

// --- schema --------------------------------------------------------------------------------

TEST(DatabaseSchema, NewFileGetsEveryTableTheViewAndTheCurrentVersion) {
    TempDir tmp;
    Database db(tmp.file("a.db"));
    EXPECT_EQ(db.schema_version(), 5);
    EXPECT_EQ(db.schema_version(), schema_migrations().back().version);
    EXPECT_EQ(scalar(db, "PRAGMA user_version"), 5);
    for (const auto& t : kTables)
        EXPECT_EQ(count(db, "SELECT count(*) FROM sqlite_master WHERE type = 'table' AND name = '" +
                                t + "'"),
                  1)
            << t;
    EXPECT_EQ(count(db, "SELECT count(*) FROM sqlite_master WHERE type = 'view' AND name = "
                        "'critical_spins'"),
              1);
    EXPECT_EQ(count(db, "SELECT count(*) FROM sqlite_master WHERE type = 'view' AND name = "
                        "'critical_spin_stats'"),
              1);
}

TEST(DatabaseSchema, FailurePatternsViewGivesEachRunsLabelsAndItsLastHoldsMeasures) {
    TempDir tmp;
    Database db(tmp.file("a.db"));
    db.add_sweep("s", "{}", {planned_run("a", 0.5, 0.01), planned_run("b", 0.7, 0.01)});
    ASSERT_EQ(db.claim_run("s", "w", 60, 3)->run_id, "a");
    db.finish_run("a", "w", result_of("a", 1.2), holds_of(5));
    const QueryResult q = db.failure_patterns("s");
    ASSERT_EQ(q.rows.size(), 2u);
    auto col = [&](const std::string& name) {
        const auto it = std::find(q.columns.begin(), q.columns.end(), name);
        EXPECT_NE(it, q.columns.end()) << name;
        return std::size_t(it - q.columns.begin());
    };
    const auto& a = q.rows[0];
    EXPECT_EQ(a[col("run_id")], "a");
    EXPECT_EQ(a[col("failure_pattern")], "internal");
    EXPECT_EQ(a[col("pattern_at_critical")], "none");
    EXPECT_EQ(a[col("pattern_at_failure")], "internal");
    EXPECT_EQ(a[col("end_hold")], 4);                    // the last of holds 0..4
    EXPECT_DOUBLE_EQ(a[col("disp_core")].get<double>(), 1.0); // 0.25 * 4
    EXPECT_DOUBLE_EQ(a[col("disp_surface")].get<double>(), 0.4);
    EXPECT_DOUBLE_EQ(a[col("largest_fragment")].get<double>(), 0.004);
    // a run not done: its row, no label and no measures
    const auto& b = q.rows[1];
    EXPECT_EQ(b[col("run_id")], "b");
    EXPECT_TRUE(b[col("failure_pattern")].is_null());
    EXPECT_TRUE(b[col("disp_core")].is_null());
    // the labels are in results, as result.json gave them
    EXPECT_EQ(scalar(db, "SELECT failure_pattern FROM results WHERE run_id = 'a'"), "internal");
}

TEST(DatabaseSchema, ResultsAndHoldsRefuseAValueOfTheWrongType) {
    TempDir tmp;
    const std::string path = tmp.file("a.db");
    { Database db(path); }
    sqlite3* c = nullptr;
    ASSERT_EQ(sqlite3_open(path.c_str(), &c), SQLITE_OK);
    auto exec = [&](const std::string& sql) {
        char* err = nullptr;
        const int rc = sqlite3_exec(c, sql.c_str(), nullptr, nullptr, &err);
        const std::string msg = err ? err : "";
        sqlite3_free(err);
        return std::pair{rc, msg};
    };
    ASSERT_EQ(exec("INSERT INTO runs (run_id, scene, run_dir, core_radius, shell_cohesion, "
                   "interface_cohesion, core_cohesion, particles, created) "
                   "VALUES ('a', '{}', 'runs/a', 0, 0.1, 0.1, 0.1, 300, 0)")
                  .first,
              SQLITE_OK);
    // a number as text that is a number is stored as the number; anything else is refused
    EXPECT_EQ(exec("INSERT INTO results (run_id, critical_spin, result, recorded) "
                   "VALUES ('a', '1.25', '{}', 0)")
                  .first,
              SQLITE_OK);
    EXPECT_EQ(exec("DELETE FROM results").first, SQLITE_OK);
    const auto [rc, msg] = exec("INSERT INTO results (run_id, critical_spin, result, recorded) "
                                "VALUES ('a', 'abc', '{}', 0)");
    EXPECT_EQ(rc, SQLITE_CONSTRAINT) << msg;
    EXPECT_NE(msg.find("results.critical_spin"), std::string::npos) << msg;
    const auto [rc2, msg2] = exec("INSERT INTO holds (run_id, hold, measured_spin, contacts) "
                                  "VALUES ('a', 0, 1.0, 2.5)");
    EXPECT_EQ(rc2, SQLITE_CONSTRAINT) << msg2;
    EXPECT_NE(msg2.find("holds.contacts"), std::string::npos) << msg2;
    sqlite3_close(c);
}

TEST(DatabaseSchema, TheHoldsTableHasTheColumnsOfTheHoldRecordInOrder) {
    TempDir tmp;
    Database db(tmp.file("a.db"));
    const QueryResult q = db.query("SELECT name FROM pragma_table_info('holds') ORDER BY cid");
    std::vector<std::string> table, record{"run_id"};
    for (const auto& row : q.rows) table.push_back(row[0].get<std::string>());
    for_each_hold_column([&](std::size_t, const char* name, auto) { record.push_back(name); });
    EXPECT_EQ(table, record);
}

TEST(DatabaseOpen, AMissingDirectoryOrAMissingFileToReadIsNamed) {
    TempDir tmp;
    const std::string in_missing = tmp.file("no/such/dir/a.db");
    try {
        Database db(in_missing);
        ADD_FAILURE() << "opened " << in_missing;
    } catch (const DatabaseError& e) {
        EXPECT_THAT(e.what(), HasSubstr("its directory " + tmp.file("no/such/dir") + " does not exist"));
    }
    EXPECT_FALSE(std::filesystem::exists(tmp.file("no")));
    try {
        Database db(tmp.file("absent.db"), Database::ReadOnly{});
        ADD_FAILURE() << "opened a file that is not there";
    } catch (const DatabaseError& e) {
        EXPECT_THAT(e.what(), HasSubstr("absent.db: no such file"));
    }
    EXPECT_FALSE(std::filesystem::exists(tmp.file("absent.db")));
}

TEST(DatabaseSchema, FileIsInWalMode) {
    TempDir tmp;
    Database db(tmp.file("a.db"));
    EXPECT_EQ(db.journal_mode(), "wal");
    // persistent: a second connection sees it too
    Database again(tmp.file("a.db"));
    EXPECT_EQ(again.journal_mode(), "wal");
    EXPECT_TRUE(fs::exists(tmp.file("a.db-wal")));
}

TEST(DatabaseSchema, ForeignKeysAreEnforced) {
    TempDir tmp;
    Database db(tmp.file("a.db"));
    try {
        db.record_job("no_such_sweep", "slurm", "123");
        FAIL() << "a job of an unknown sweep was recorded";
    } catch (const DatabaseError& e) {
        EXPECT_THAT(e.what(), HasSubstr("FOREIGN KEY"));
        EXPECT_THAT(e.what(), HasSubstr("no_such_sweep"));
    }
}

TEST(DatabaseSchema, VersionZeroFileIsUpgradedInPlace) {
    TempDir tmp;
    // an empty file is a version-0 SQLite database
    const std::string empty = tmp.file("empty.db");
    std::ofstream(empty).close();
    ASSERT_EQ(fs::file_size(empty), 0u);
    {
        Database db(empty);
        EXPECT_EQ(db.schema_version(), schema_migrations().back().version);
        EXPECT_EQ(count(db, "SELECT count(*) FROM runs"), 0);
        db.add_sweep("s", "{}", {planned_run("a")});
    }
    Database reopened(empty);
    EXPECT_EQ(count(reopened, "SELECT count(*) FROM runs"), 1);

    // a version-0 database made by the sqlite3 shell, with a table of someone else's
    if (!have_sqlite_shell())
        GTEST_SKIP() << "no sqlite3 shell";
    const std::string made = tmp.file("made.db");
    const auto [rc, out] = shell("sqlite3 '" + made +
                                 "' \"CREATE TABLE notes (x TEXT); INSERT INTO notes VALUES "
                                 "('kept'); PRAGMA user_version;\"");
    ASSERT_EQ(rc, 0) << out;
    ASSERT_EQ(out, "0\n");
    Database db(made);
    EXPECT_EQ(db.schema_version(), schema_migrations().back().version);
    EXPECT_EQ(scalar(db, "SELECT x FROM notes"), "kept");
    EXPECT_EQ(count(db, "SELECT count(*) FROM sweeps"), 0);
}

TEST(DatabaseSchema, NextStepIsAppliedOnceKeepingDataAndANewerFileIsRefused) {
    TempDir tmp;
    const std::string path = tmp.file("a.db");
    std::vector<Migration> steps = schema_migrations();
    const int next = steps.back().version + 1;
    steps.push_back({next, "add runs.note", "ALTER TABLE runs ADD COLUMN note TEXT;"});
    {
        Database v1(path);
        v1.add_sweep("s", "{}", planned_runs(3));
    }
    {
        Database v2(path, steps);
        EXPECT_EQ(v2.schema_version(), next);
        EXPECT_EQ(count(v2, "SELECT count(*) FROM pragma_table_info('runs') WHERE name = 'note'"),
                  1);
        EXPECT_EQ(count(v2, "SELECT count(*) FROM runs"), 3);
    }
    // opening again applies nothing (ALTER TABLE twice would fail)
    EXPECT_NO_THROW(Database(path, steps));
    try {
        Database old(path);
        FAIL() << "a newer file was opened by an older program";
    } catch (const DatabaseError& e) {
        EXPECT_THAT(e.what(), HasSubstr("schema version " + std::to_string(next) + " is newer"));
    }
    // a list with a gap is a programming error
    std::vector<Migration> gap = schema_migrations();
    gap.push_back({next + 1, "gap", "SELECT 1;"});
    EXPECT_THROW(Database(tmp.file("b.db"), gap), std::invalid_argument);
}

TEST(DatabaseSchema, FailedStepLeavesTheVersionAndNamesTheStep) {
    TempDir tmp;
    const std::string path = tmp.file("a.db");
    std::vector<Migration> steps = schema_migrations();
    const int latest = steps.back().version;
    steps.push_back({latest + 1, "broken step", "ALTER TABLE no_such_table ADD COLUMN x;"});
    try {
        Database db(path, steps);
        FAIL() << "a broken step was applied";
    } catch (const DatabaseError& e) {
        EXPECT_THAT(e.what(), HasSubstr("version " + std::to_string(latest + 1) + " (broken step)"));
        EXPECT_THAT(e.what(), HasSubstr("no_such_table"));
    }
    Database db(path);
    EXPECT_EQ(db.schema_version(), latest);
}

// --- sweeps --------------------------------------------------------------------------------

TEST(AddSweep, SameSweepTwiceAddsNoRuns) {
    TempDir tmp;
    Database db(tmp.file("a.db"));
    const auto runs = planned_runs(5);
    db.add_sweep("core_size", R"({"grid": {"core_radius": [0.5, 0.6]}})", runs);
    // the same spec written differently is the same spec
    db.add_sweep("core_size", R"({ "grid" : { "core_radius" : [ 0.5, 0.6 ] } })", runs);
    EXPECT_EQ(count(db, "SELECT count(*) FROM runs"), 5);
    EXPECT_EQ(count(db, "SELECT count(*) FROM sweep_runs"), 5);
    EXPECT_EQ(count(db, "SELECT count(*) FROM sweeps"), 1);
    EXPECT_THAT(db.sweeps(), ElementsAre("core_size"));
    EXPECT_EQ(db.sweep_spec("core_size"), R"({"grid":{"core_radius":[0.5,0.6]}})");
    EXPECT_FALSE(db.sweep_spec("other"));
    const SweepStatus st = db.sweep_status("core_size");
    EXPECT_EQ(st.pending, 5);
    EXPECT_EQ(st.running + st.done + st.failed, 0);
    ASSERT_EQ(st.runs.size(), 5u);
    EXPECT_EQ(st.runs[0].run_dir, "runs/r0000");
    EXPECT_EQ(st.runs[0].attempts, 0);
}

TEST(AddSweep, RunListedTwiceInOneSweepIsOneRun) {
    TempDir tmp;
    Database db(tmp.file("a.db"));
    db.add_sweep("s", "{}", {planned_run("a"), planned_run("b"), planned_run("a")});
    EXPECT_EQ(count(db, "SELECT count(*) FROM runs"), 2);
    EXPECT_EQ(count(db, "SELECT count(*) FROM sweep_runs"), 2);
}

TEST(AddSweep, TwoSweepsSharingARunHaveOneRunRowAndTwoLinks) {
    TempDir tmp;
    Database db(tmp.file("a.db"));
    const PlannedRun shared = planned_run("homog", 0.0, 0.1);
    db.add_sweep("core_size", R"({"a": 1})", {planned_run("x", 0.5), shared});
    PlannedRun again = shared;
    again.run_dir = "elsewhere/homog"; // another sweep's directory: the first one is kept
    db.add_sweep("core_strength", R"({"b": 2})", {again, planned_run("y", 0.7)});
    EXPECT_EQ(count(db, "SELECT count(*) FROM runs"), 3);
    EXPECT_EQ(count(db, "SELECT count(*) FROM runs WHERE run_id = 'homog'"), 1);
    EXPECT_EQ(count(db, "SELECT count(*) FROM sweep_runs WHERE run_id = 'homog'"), 2);
    EXPECT_EQ(scalar(db, "SELECT run_dir FROM runs WHERE run_id = 'homog'"), "runs/homog");
    EXPECT_THAT(db.sweeps(), ElementsAre("core_size", "core_strength"));

    // finished through one sweep, done in both
    Clock clock;
    clock.attach(db);
    auto c = db.claim_run("core_strength", "w", 60, 3);
    ASSERT_TRUE(c);
    EXPECT_EQ(c->run_id, "homog");
    EXPECT_EQ(c->run_dir, "runs/homog");
    db.finish_run(c->run_id, "w", result_of("homog", 0.3), holds_of(2));
    EXPECT_EQ(db.sweep_status("core_size").done, 1);
    EXPECT_EQ(db.sweep_status("core_strength").done, 1);
    auto next = db.claim_run("core_size", "w", 60, 3);
    ASSERT_TRUE(next);
    EXPECT_EQ(next->run_id, "x");
}

TEST(AddSweep, DifferentSpecUnderTheSameNameIsRefusedUnlessReplacing) {
    TempDir tmp;
    Database db(tmp.file("a.db"));
    db.add_sweep("core_size", R"({"v": 1})", planned_runs(3));
    try {
        db.add_sweep("core_size", R"({"v": 2})", planned_runs(3));
        FAIL() << "a different spec was accepted";
    } catch (const DatabaseError& e) {
        EXPECT_THAT(e.what(), HasSubstr("sweep 'core_size'"));
        EXPECT_THAT(e.what(), HasSubstr("different spec"));
    }
    // same spec, different runs (the model version changed): also refused
    EXPECT_THROW(db.add_sweep("core_size", R"({"v": 1})", planned_runs(3, "q")), DatabaseError);
    EXPECT_EQ(db.sweep_spec("core_size"), R"({"v":1})");

    db.add_sweep("core_size", R"({"v": 2})", planned_runs(2, "q"), /*replace=*/true);
    EXPECT_EQ(db.sweep_spec("core_size"), R"({"v":2})");
    const SweepStatus st = db.sweep_status("core_size");
    ASSERT_EQ(st.runs.size(), 2u);
    EXPECT_EQ(st.runs[0].run_id, "q0000");
    EXPECT_EQ(count(db, "SELECT count(*) FROM runs"), 5); // runs are never deleted
}

TEST(AddSweep, KnownRunIdWithAnotherSceneIsRefusedAndNothingIsStored) {
    TempDir tmp;
    Database db(tmp.file("a.db"));
    db.add_sweep("one", "{}", {planned_run("a")});
    PlannedRun clash = planned_run("a");
    clash.scene_json = R"({"something": "else"})";
    try {
        db.add_sweep("two", "{}", {planned_run("b"), clash});
        FAIL() << "a run_id with two scenes was accepted";
    } catch (const DatabaseError& e) {
        EXPECT_THAT(e.what(), HasSubstr("run a"));
        EXPECT_THAT(e.what(), HasSubstr("different scene"));
    }
    // one transaction: neither the sweep nor run b was kept
    EXPECT_THAT(db.sweeps(), ElementsAre("one"));
    EXPECT_EQ(count(db, "SELECT count(*) FROM runs"), 1);
}

TEST(AddSweep, InvalidJsonIsRefusedNamingIt) {
    TempDir tmp;
    Database db(tmp.file("a.db"));
    try {
        db.add_sweep("s", "{not json", {});
        FAIL();
    } catch (const DatabaseError& e) {
        EXPECT_THAT(e.what(), HasSubstr("sweep 's': spec: not valid JSON"));
    }
}

// --- claims ------------------------------------------------------------------------------------

TEST(ClaimRun, HandsOutRunsInSweepOrderThenNothing) {
    TempDir tmp;
    Database db(tmp.file("a.db"));
    // sweep order, not run_id order
    db.add_sweep("s", "{}", {planned_run("c"), planned_run("a"), planned_run("b")});
    std::vector<std::string> got;
    while (auto c = db.claim_run("s", "w", 60, 3)) {
        EXPECT_EQ(c->attempts, 1);
        EXPECT_EQ(c->run_dir, "runs/" + c->run_id);
        EXPECT_EQ(json::parse(c->scene_json).at("id"), c->run_id);
        got.push_back(c->run_id);
    }
    EXPECT_THAT(got, ElementsAre("c", "a", "b"));
    EXPECT_THROW(db.claim_run("no_such_sweep", "w", 60, 3), DatabaseError);
    EXPECT_THROW(db.claim_run("s", "w", 0, 3), std::invalid_argument);
    EXPECT_THROW(db.claim_run("s", "w", 60, 0), std::invalid_argument);
}

TEST(ClaimRun, HeldLeaseIsNotClaimedByAnotherWorker) {
    TempDir tmp;
    Database db(tmp.file("a.db"));
    Clock clock;
    clock.attach(db);
    db.add_sweep("s", "{}", {planned_run("a")});
    auto a = db.claim_run("s", "alice", 100, 3);
    ASSERT_TRUE(a);
    clock.t += 99;
    EXPECT_FALSE(db.claim_run("s", "bob", 100, 3));
    const RunStatus r = db.sweep_status("s").runs.at(0);
    EXPECT_EQ(r.status, "running");
    EXPECT_EQ(r.lease_holder, "alice");
    EXPECT_DOUBLE_EQ(r.lease_expiry, 1.0e9 + 100);
}

TEST(ClaimRun, ExpiredLeaseIsClaimedAgainAsSecondAttempt) {
    TempDir tmp;
    Database db(tmp.file("a.db"));
    Clock clock;
    clock.attach(db);
    db.add_sweep("s", "{}", {planned_run("a"), planned_run("b")});
    ASSERT_EQ(db.claim_run("s", "alice", 100, 3)->run_id, "a");
    clock.t += 101; // alice died
    // the dead worker's run comes before the pending one: it has checkpoints to resume
    auto again = db.claim_run("s", "bob", 100, 3);
    ASSERT_TRUE(again);
    EXPECT_EQ(again->run_id, "a");
    EXPECT_EQ(again->attempts, 2);
    EXPECT_EQ(db.sweep_status("s").runs.at(0).lease_holder, "bob");
}

TEST(ClaimRun, LeaseExpiredAtTheAttemptLimitMakesTheRunFailed) {
    TempDir tmp;
    Database db(tmp.file("a.db"));
    Clock clock;
    clock.attach(db);
    db.add_sweep("s", "{}", {planned_run("a")});
    ASSERT_TRUE(db.claim_run("s", "w1", 10, 2));
    clock.t += 11;
    ASSERT_EQ(db.claim_run("s", "w2", 10, 2)->attempts, 2);
    clock.t += 11;
    EXPECT_FALSE(db.claim_run("s", "w3", 10, 2));
    const RunStatus r = db.sweep_status("s").runs.at(0);
    EXPECT_EQ(r.status, "failed");
    EXPECT_THAT(r.error, HasSubstr("lease of worker w2 expired on attempt 2 of 2"));
    EXPECT_EQ(r.lease_holder, "");
}

TEST(Heartbeat, ExtendsTheLeaseAndIsRefusedAfterTakeover) {
    TempDir tmp;
    Database db(tmp.file("a.db"));
    Clock clock;
    clock.attach(db);
    db.add_sweep("s", "{}", {planned_run("a")});
    ASSERT_TRUE(db.claim_run("s", "alice", 100, 3));
    clock.t += 90;
    EXPECT_TRUE(db.heartbeat("a", "alice", 100)); // now until t0 + 190
    clock.t += 90;
    EXPECT_FALSE(db.claim_run("s", "bob", 100, 3));
    clock.t += 20; // alice hung past her lease
    ASSERT_TRUE(db.claim_run("s", "bob", 100, 3));
    EXPECT_FALSE(db.heartbeat("a", "alice", 100));
    EXPECT_TRUE(db.heartbeat("a", "bob", 100));
    // alice may not fail bob's run either
    EXPECT_FALSE(db.fail_run("a", "alice", "late"));
    EXPECT_EQ(db.sweep_status("s").runs.at(0).status, "running");
    EXPECT_FALSE(db.heartbeat("no_such_run", "bob", 100));
}

TEST(ReleaseRun, GivesTheRunBackWithoutCountingTheAttempt) {
    TempDir tmp;
    Database db(tmp.file("a.db"));
    db.add_sweep("s", "{}", {planned_run("a")});
    ASSERT_TRUE(db.claim_run("s", "alice", 100, 3));
    EXPECT_FALSE(db.release_run("a", "bob"));
    EXPECT_TRUE(db.release_run("a", "alice"));
    const RunStatus r = db.sweep_status("s").runs.at(0);
    EXPECT_EQ(r.status, "pending");
    EXPECT_EQ(r.attempts, 0);
    EXPECT_EQ(r.lease_holder, "");
    EXPECT_EQ(db.claim_run("s", "bob", 100, 3)->attempts, 1);
}

// --- results ---------------------------------------------------------------------------------

TEST(FinishRun, TwiceKeepsOneResultRowAndTheHoldsOnce) {
    TempDir tmp;
    Database db(tmp.file("a.db"));
    db.add_sweep("s", "{}", {planned_run("a"), planned_run("b")});
    ASSERT_TRUE(db.claim_run("s", "w", 60, 3));
    EXPECT_FALSE(db.has_result("a"));
    db.finish_run("a", "w", result_of("a", 0.25), holds_of(4));
    db.finish_run("a", "collector", result_of("a", 0.26), holds_of(3)); // collected again
    EXPECT_TRUE(db.has_result("a"));
    EXPECT_FALSE(db.has_result("b"));
    EXPECT_EQ(count(db, "SELECT count(*) FROM results"), 1);
    EXPECT_EQ(count(db, "SELECT count(*) FROM holds WHERE run_id = 'a'"), 3);
    EXPECT_EQ(scalar(db, "SELECT critical_spin FROM results WHERE run_id = 'a'"), 0.26);
    // columns typed as the JSON fields; the whole result kept
    const QueryResult q = db.query(
        "SELECT status, stop_reason, failed, failure_mode, critical_hold, eps_at_critical, "
        "failure_hold, final_mass_fraction, fragments, escaped, steps, wall_seconds, "
        "state_digest, version, model_version, result FROM results");
    ASSERT_EQ(q.rows.size(), 1u);
    const auto& row = q.rows[0];
    EXPECT_EQ(row[0], "completed");
    EXPECT_EQ(row[1], "failure_established");
    EXPECT_EQ(row[2], 1);
    EXPECT_EQ(row[3], "spin_deficit");
    EXPECT_EQ(row[4], 7);
    EXPECT_EQ(row[5], 0.12);
    EXPECT_EQ(row[6], 8);
    EXPECT_EQ(row[7], 0.97);
    EXPECT_EQ(row[8], 3);
    EXPECT_EQ(row[9], 12);
    EXPECT_EQ(row[10], 123456);
    EXPECT_EQ(row[11], 61.5);
    EXPECT_EQ(row[12], "abcdef0123456789");
    EXPECT_EQ(row[13], "0.1.0");
    EXPECT_EQ(row[14], "1");
    EXPECT_EQ(json::parse(row[15].get<std::string>()), result_of("a", 0.26));
    const QueryResult h = db.query("SELECT hold, time, contacts FROM holds ORDER BY hold");
    ASSERT_EQ(h.rows.size(), 3u);
    EXPECT_EQ(h.rows[2][0], 2);
    EXPECT_EQ(h.rows[2][1], 1.95 * 3);
    EXPECT_EQ(h.rows[2][2], 9002);
    const RunStatus r = db.sweep_status("s").runs.at(0);
    EXPECT_EQ(r.status, "done");
    EXPECT_EQ(r.lease_holder, "");
    EXPECT_EQ(scalar(db, "SELECT finished_by FROM runs WHERE run_id = 'a'"), "collector");
    // a done run is not handed out again
    EXPECT_EQ(db.claim_run("s", "w", 60, 3)->run_id, "b");
    EXPECT_FALSE(db.claim_run("s", "w", 60, 3));
}

TEST(FinishRun, ResultOfAnotherRunOrAnUnknownRunIsRefused) {
    TempDir tmp;
    Database db(tmp.file("a.db"));
    db.add_sweep("s", "{}", {planned_run("a")});
    EXPECT_THROW(db.finish_run("a", "w", result_of("b", 0.2), {}), DatabaseError);
    EXPECT_THROW(db.finish_run("zzz", "w", result_of("zzz", 0.2), {}), DatabaseError);
    EXPECT_THROW(db.finish_run("a", "w", json::array(), {}), DatabaseError);
    // a hold number twice: the whole transaction is refused
    auto twice = holds_of(2);
    twice[1].hold = 0;
    EXPECT_THROW(db.finish_run("a", "w", result_of("a", 0.2), twice), DatabaseError);
    EXPECT_FALSE(db.has_result("a"));
    EXPECT_EQ(db.sweep_status("s").runs.at(0).status, "pending");
}

TEST(FailRun, FailedRunIsRetriedUpToTheLimitKeepingItsError) {
    TempDir tmp;
    Database db(tmp.file("a.db"));
    db.add_sweep("s", "{}", {planned_run("a"), planned_run("b")});
    auto c = db.claim_run("s", "w", 60, 3);
    ASSERT_EQ(c->run_id, "a");
    EXPECT_TRUE(db.fail_run("a", "w", "boom 1"));
    EXPECT_EQ(db.sweep_status("s").runs.at(0).error, "boom 1");
    EXPECT_EQ(db.sweep_status("s").failed, 1);
    // pending runs first, then retries
    EXPECT_EQ(db.claim_run("s", "w", 60, 3)->run_id, "b");
    db.finish_run("b", "w", result_of("b", 0.2), {});
    for (int attempt = 2; attempt <= 3; ++attempt) {
        auto retry = db.claim_run("s", "w", 60, 3);
        ASSERT_TRUE(retry) << attempt;
        EXPECT_EQ(retry->run_id, "a");
        EXPECT_EQ(retry->attempts, attempt);
        // the last error is visible while the retry runs
        EXPECT_EQ(db.sweep_status("s").runs.at(0).error, "boom " + std::to_string(attempt - 1));
        EXPECT_TRUE(db.fail_run("a", "w", "boom " + std::to_string(attempt)));
    }
    EXPECT_FALSE(db.claim_run("s", "w", 60, 3));
    const RunStatus r = db.sweep_status("s").runs.at(0);
    EXPECT_EQ(r.status, "failed");
    EXPECT_EQ(r.attempts, 3);
    EXPECT_EQ(r.error, "boom 3");
    // a larger limit (a later runner) tries again, and success clears the error
    auto more = db.claim_run("s", "w", 60, 4);
    ASSERT_TRUE(more);
    db.finish_run("a", "w", result_of("a", 0.2), {});
    EXPECT_EQ(db.sweep_status("s").runs.at(0).error, "");
    EXPECT_EQ(db.sweep_status("s").done, 2);
}

// --- the view and queries ----------------------------------------------------------------------

TEST(CriticalSpinsView, HasTheDocumentedColumnsOrderedByCoreRadiusAndStrength) {
    TempDir tmp;
    Database db(tmp.file("a.db"));
    db.add_sweep("s", "{}",
                 {planned_run("p", 0.7, 0.05), planned_run("q", 0.5, 0.30), planned_run("r", 0.5, 0.01)});
    db.add_sweep("t", "{}", {planned_run("z", 0.9, 0.01)});
    ASSERT_TRUE(db.claim_run("s", "w", 60, 3));
    db.finish_run("p", "w", result_of("p", 0.31), {});
    const QueryResult q = db.critical_spins("s");
    EXPECT_THAT(q.columns,
                ElementsAre("sweep", "run_id", "core_radius", "shell_cohesion",
                            "interface_cohesion", "core_cohesion", "particles", "seed",
                            "replicate", "critical_spin", "critical_spin_lower_bound",
                            "lower_bound_reason", "measurement", "eps_at_critical", "critical_hold",
                            "creep_onset_hold", "failure_hold", "failure_mode",
                            "final_mass_fraction", "status", "state_digest", "point"));
    auto at = [&](std::size_t row, const std::string& col) {
        const auto c = std::find(q.columns.begin(), q.columns.end(), col);
        return q.rows.at(row).at(static_cast<std::size_t>(c - q.columns.begin()));
    };
    ASSERT_EQ(q.rows.size(), 3u);
    EXPECT_EQ(at(0, "run_id"), "r");
    EXPECT_EQ(at(1, "run_id"), "q");
    EXPECT_EQ(at(2, "run_id"), "p");
    EXPECT_EQ(at(2, "sweep"), "s");
    EXPECT_EQ(at(2, "core_radius"), 0.7);
    EXPECT_EQ(at(2, "shell_cohesion"), 0.1);
    EXPECT_EQ(at(2, "interface_cohesion"), 0.05);
    EXPECT_EQ(at(2, "core_cohesion"), 0.05);
    EXPECT_EQ(at(2, "particles"), 3000);
    EXPECT_EQ(at(2, "seed"), 1);
    EXPECT_EQ(at(2, "replicate"), 0);
    EXPECT_EQ(at(2, "critical_spin"), 0.31);
    EXPECT_EQ(at(2, "eps_at_critical"), 0.12);
    EXPECT_EQ(at(2, "failure_hold"), 8);
    EXPECT_EQ(at(2, "failure_mode"), "spin_deficit");
    EXPECT_EQ(at(2, "final_mass_fraction"), 0.97);
    EXPECT_EQ(at(2, "status"), "done");
    EXPECT_EQ(at(2, "state_digest"), "abcdef0123456789");
    EXPECT_EQ(at(2, "measurement"), 1);
    EXPECT_TRUE(at(0, "measurement").is_null());
    EXPECT_TRUE(at(0, "critical_spin").is_null()); // not finished yet
    EXPECT_EQ(at(0, "status"), "pending");
    EXPECT_TRUE(db.critical_spins("nothing").rows.empty());
}

/// A replicate of a point: run `id` of point `point`, packing seed `seed`.
PlannedRun replicate_of(const std::string& id, const std::string& point, int seed, int replicate) {
    PlannedRun r = planned_run(id);
    r.seed = seed;
    r.point_json = point;
    r.replicate = replicate;
    return r;
}

/// Column `col` of row `row` of a query result.
json cell(const QueryResult& q, std::size_t row, const std::string& col) {
    const auto c = std::find(q.columns.begin(), q.columns.end(), col);
    if (c == q.columns.end()) throw std::out_of_range("no column " + col);
    return q.rows.at(row).at(static_cast<std::size_t>(c - q.columns.begin()));
}

TEST(CriticalSpinStats, MeanStandardDeviationErrorAndRangeOfEachPointsDoneReplicates) {
    TempDir tmp;
    Database db(tmp.file("a.db"));
    const std::string a = R"({"core_radius":0.5})", b = R"({"core_radius":0.7})";
    db.add_sweep("s", R"({"replicates":3})",
                 {replicate_of("a1", a, 1, 0), replicate_of("b1", b, 1, 0), replicate_of("a2", a, 2, 1),
                  replicate_of("b2", b, 2, 1), replicate_of("a3", a, 3, 2)});
    // point a: spins 1.0, 1.2, 1.1 and eps 0.01, 0.03, 0.02, one of them a lower bound
    const std::map<std::string, std::pair<double, double>> done = {
        {"a1", {1.0, 0.01}}, {"a2", {1.2, 0.03}}, {"a3", {1.1, 0.02}}, {"b1", {0.9, 0.05}}};
    for (const auto& [id, v] : done) {
        json r = result_of(id, v.first);
        r["eps_at_critical"] = v.second;
        r["critical_spin_lower_bound"] = id == "a2";
        r["lower_bound_reason"] = id == "a2" ? json("still_rising") : json(nullptr);
        r["creep_onset_hold"] = 5;
        db.finish_run(id, "w", r, {});
    }
    const QueryResult q = db.critical_spin_stats("s");
    ASSERT_EQ(q.rows.size(), 2u);
    EXPECT_EQ(cell(q, 0, "point"), a);
    EXPECT_EQ(cell(q, 0, "replicates"), 3);
    EXPECT_EQ(cell(q, 0, "n"), 3);
    // by hand: mean 1.1; deviations -0.1, 0.1, 0; std sqrt(0.02 / 2) = 0.1; stderr 0.1 / sqrt 3
    EXPECT_NEAR(cell(q, 0, "critical_spin_mean").get<double>(), 1.1, 1e-12);
    EXPECT_NEAR(cell(q, 0, "critical_spin_std").get<double>(), 0.1, 1e-12);
    EXPECT_NEAR(cell(q, 0, "critical_spin_stderr").get<double>(), 0.1 / std::sqrt(3.0), 1e-12);
    EXPECT_EQ(cell(q, 0, "critical_spin_min"), 1.0);
    EXPECT_EQ(cell(q, 0, "critical_spin_max"), 1.2);
    EXPECT_NEAR(cell(q, 0, "eps_at_critical_mean").get<double>(), 0.02, 1e-12);
    EXPECT_NEAR(cell(q, 0, "eps_at_critical_std").get<double>(), 0.01, 1e-12);
    EXPECT_NEAR(cell(q, 0, "eps_at_critical_stderr").get<double>(), 0.01 / std::sqrt(3.0), 1e-12);
    EXPECT_EQ(cell(q, 0, "eps_at_critical_min"), 0.01);
    EXPECT_EQ(cell(q, 0, "eps_at_critical_max"), 0.03);
    EXPECT_EQ(cell(q, 0, "lower_bounds"), 1);
    // point b: one of its two replicates done: a mean but no spread
    EXPECT_EQ(cell(q, 1, "point"), b);
    EXPECT_EQ(cell(q, 1, "replicates"), 2);
    EXPECT_EQ(cell(q, 1, "n"), 1);
    EXPECT_EQ(cell(q, 1, "critical_spin_mean"), 0.9);
    EXPECT_TRUE(cell(q, 1, "critical_spin_std").is_null());
    EXPECT_TRUE(cell(q, 1, "critical_spin_stderr").is_null());
    EXPECT_EQ(cell(q, 1, "core_radius"), 0.5); // planned_run() gives every run core radius 0.5
    // the per-run view carries the qualifiers
    const QueryResult runs = db.critical_spins("s");
    for (std::size_t k = 0; k < runs.rows.size(); ++k)
        if (cell(runs, k, "run_id") == "a2") {
            EXPECT_EQ(cell(runs, k, "critical_spin_lower_bound"), 1);
            EXPECT_EQ(cell(runs, k, "lower_bound_reason"), "still_rising");
            EXPECT_EQ(cell(runs, k, "creep_onset_hold"), 5);
            EXPECT_EQ(cell(runs, k, "seed"), 2);
            EXPECT_EQ(cell(runs, k, "replicate"), 1);
        }
}

TEST(CriticalSpinStats, RunsThatAreNotMeasurementsAreLeftOutAndCounted) {
    TempDir tmp;
    Database db(tmp.file("a.db"));
    const std::string a = R"({"core_radius":0.5})";
    db.add_sweep("s", R"({"replicates":4})",
                 {replicate_of("a1", a, 1, 0), replicate_of("a2", a, 2, 1), replicate_of("a3", a, 3, 2),
                  replicate_of("a4", a, 4, 3)});
    db.finish_run("a1", "w", result_of("a1", 1.0), {});
    db.finish_run("a2", "w", result_of("a2", 1.2), {});
    json first = result_of("a3", 0.004); // lost its spin in its first hold
    first["failed_in_first_hold"] = true;
    db.finish_run("a3", "w", first, {});
    json error = result_of("a4", 0.3); // stopped by the engine: holds so far only
    error["status"] = "error";
    db.finish_run("a4", "w", error, {});
    const QueryResult q = db.critical_spin_stats("s");
    ASSERT_EQ(q.rows.size(), 1u);
    EXPECT_EQ(cell(q, 0, "replicates"), 4);
    EXPECT_EQ(cell(q, 0, "n"), 2);
    EXPECT_EQ(cell(q, 0, "not_measurements"), 2);
    EXPECT_NEAR(cell(q, 0, "critical_spin_mean").get<double>(), 1.1, 1e-12);
    EXPECT_EQ(cell(q, 0, "critical_spin_min"), 1.0);
    const QueryResult runs = db.critical_spins("s");
    std::map<std::string, json> measured;
    for (std::size_t k = 0; k < runs.rows.size(); ++k)
        measured[cell(runs, k, "run_id").get<std::string>()] = cell(runs, k, "measurement");
    EXPECT_EQ(measured["a1"], 1);
    EXPECT_EQ(measured["a3"], 0);
    EXPECT_EQ(measured["a4"], 0);
}

TEST(DatabaseSchema, VersionOneFileIsUpgradedToReplicatesKeepingItsRunsAndResults) {
    TempDir tmp;
    const std::string path = tmp.file("v1.db");
    if (!have_sqlite_shell())
        GTEST_SKIP() << "no sqlite3 shell";
    {
        // a version-1 file with a sweep of two runs, one done, as version 1 wrote them
        const std::vector<Migration> v1(schema_migrations().begin(), schema_migrations().begin() + 1);
        Database old(path, v1);
        ASSERT_EQ(old.schema_version(), 1);
    }
    json res = result_of("a", 1.25);
    res["critical_spin_lower_bound"] = true;
    res["lower_bound_reason"] = "still_rising";
    res["creep_onset_hold"] = 3;
    const std::string sql =
        "INSERT INTO sweeps VALUES ('s', '{}', 0, 0);"
        "INSERT INTO runs (run_id, scene, run_dir, core_radius, shell_cohesion, interface_cohesion, "
        "core_cohesion, particles, status, created) VALUES "
        "('a', '{\"seed\":4,\"core_radius\":0.5}', 'runs/a', 0.5, 0.1, 0.05, 0.01, 3000, 'done', 0),"
        "('b', '{\"seed\":1,\"core_radius\":0.7}', 'runs/b', 0.7, 0.1, 0.05, 0.01, 3000, 'pending', 0);"
        "INSERT INTO sweep_runs VALUES ('s', 'a', 0), ('s', 'b', 1);"
        "INSERT INTO results (run_id, status, critical_spin, result, recorded) VALUES ('a', "
        "'completed', 1.25, '" +
        res.dump() + "', 0);";
    const std::string file = tmp.file("v1.sql");
    std::ofstream(file) << sql;
    const auto [rc, out] = shell("sqlite3 -bail '" + path + "' < '" + file + "'");
    ASSERT_EQ(rc, 0) << out;
    Database db(path);
    EXPECT_EQ(db.schema_version(), schema_migrations().back().version);
    const QueryResult q = db.critical_spins("s");
    ASSERT_EQ(q.rows.size(), 2u);
    EXPECT_EQ(cell(q, 0, "run_id"), "a");
    EXPECT_EQ(cell(q, 0, "critical_spin"), 1.25);
    EXPECT_EQ(cell(q, 0, "seed"), 4);                          // from the stored scene
    EXPECT_EQ(cell(q, 0, "critical_spin_lower_bound"), 1);     // from the stored result.json
    EXPECT_EQ(cell(q, 0, "lower_bound_reason"), "still_rising");
    EXPECT_EQ(cell(q, 0, "creep_onset_hold"), 3);
    // a version-1 run has no point: its parameters are its point
    EXPECT_EQ(json::parse(cell(q, 0, "point").get<std::string>()).at("core_radius"), 0.5);
    const QueryResult st = db.critical_spin_stats("s");
    ASSERT_EQ(st.rows.size(), 2u);
    EXPECT_EQ(cell(st, 0, "n"), 1);
    EXPECT_EQ(cell(st, 1, "n"), 0);
    EXPECT_TRUE(cell(st, 1, "critical_spin_mean").is_null());
}

TEST(Query, ReturnsColumnsAndTypedValues) {
    TempDir tmp;
    Database db(tmp.file("a.db"));
    const QueryResult q = db.query("  -- a comment\n SELECT 1 AS i, 2.5 AS x, 'text' AS s, "
                                   "NULL AS n, x'0aff' AS b;  ");
    EXPECT_THAT(q.columns, ElementsAre("i", "x", "s", "n", "b"));
    ASSERT_EQ(q.rows.size(), 1u);
    EXPECT_TRUE(q.rows[0][0].is_number_integer());
    EXPECT_EQ(q.rows[0][0], 1);
    EXPECT_EQ(q.rows[0][1], 2.5);
    EXPECT_EQ(q.rows[0][2], "text");
    EXPECT_TRUE(q.rows[0][3].is_null());
    EXPECT_EQ(q.rows[0][4], "x'0AFF'");
    EXPECT_EQ(db.query("WITH a(v) AS (VALUES (1), (2)) SELECT v FROM a").rows.size(), 2u);
    EXPECT_FALSE(db.query("PRAGMA table_info(runs)").rows.empty());
    try {
        db.query("SELECT no_such_column FROM runs");
        FAIL();
    } catch (const DatabaseError& e) {
        EXPECT_THAT(e.what(), HasSubstr("no_such_column"));
    }
}

TEST(Query, RefusesAnyStatementThatWrites) {
    TempDir tmp;
    Database db(tmp.file("a.db"));
    db.add_sweep("s", "{}", planned_runs(3));
    for (const std::string sql :
         {"DELETE FROM runs",
          "insert into jobs (sweep, scheduler, job_id, submitted) values "
          "('s', 'x', 'y', 0)",
          "UPDATE runs SET status = 'done'", "DROP TABLE holds", "PRAGMA user_version = 7",
          "PRAGMA journal_mode = DELETE", "SELECT 1; DELETE FROM runs",
          "WITH a AS (SELECT 1) DELETE FROM runs", "ATTACH DATABASE 'x.db' AS x", "BEGIN",
          "CREATE TABLE t (x)", "VACUUM", "REPLACE INTO sweeps VALUES ('a', '{}', 0, 0)"}) {
        try {
            db.query(sql);
            ADD_FAILURE() << "accepted: " << sql;
        } catch (const DatabaseError& e) {
            EXPECT_THAT(e.what(), HasSubstr("refused")) << sql;
        }
    }
    // even a statement SQLite calls read-only cannot write: the connection is read-only
    try {
        db.query("PRAGMA query_only = 0");
    } catch (const DatabaseError&) {
    }
    EXPECT_THROW(db.query("PRAGMA user_version = 7"), DatabaseError);
    EXPECT_EQ(count(db, "SELECT count(*) FROM runs"), 3);
    EXPECT_EQ(db.schema_version(), schema_migrations().back().version);
    EXPECT_EQ(db.journal_mode(), "wal");
}

TEST(RecordJob, SameJobTwiceIsStoredOnce) {
    TempDir tmp;
    Database db(tmp.file("a.db"));
    db.add_sweep("s", "{}", {});
    db.record_job("s", "slurm", "4242");
    db.record_job("s", "slurm", "4242");
    db.record_job("s", "slurm", "4243");
    EXPECT_EQ(count(db, "SELECT count(*) FROM jobs WHERE sweep = 's'"), 2);
}

// --- several processes ---------------------------------------------------------------------------

/// Forks `n` children that wait on a pipe, then all run `body(k)` at once; returns their
/// exit statuses (0 = body returned normally).
std::vector<int> run_children(int n, const std::function<void(int)>& body) {
    int gate[2];
    if (::pipe(gate) != 0)
        throw std::runtime_error("pipe");
    std::vector<pid_t> pids;
    for (int k = 0; k < n; ++k) {
        const pid_t pid = ::fork();
        if (pid < 0)
            throw std::runtime_error("fork");
        if (pid == 0) {
            ::close(gate[1]);
            char c;
            while (::read(gate[0], &c, 1) > 0) {
            } // returns 0 when the parent closes its end: everyone starts together
            int code = 0;
            try {
                body(k);
            } catch (const std::exception& e) {
                std::fprintf(stderr, "child %d: %s\n", k, e.what());
                code = 1;
            }
            std::fflush(nullptr);
            ::_exit(code);
        }
        pids.push_back(pid);
    }
    ::close(gate[0]);
    ::close(gate[1]);
    std::vector<int> codes;
    for (const pid_t pid : pids) {
        int st = 0;
        ::waitpid(pid, &st, 0);
        codes.push_back(WIFEXITED(st) ? WEXITSTATUS(st) : -1);
    }
    return codes;
}

TEST(Concurrency, ProcessesClaimingAtOnceClaimEveryRunExactlyOnce) {
    TempDir tmp;
    const std::string path = tmp.file("a.db");
    constexpr int kRuns = 240;
    constexpr int kWorkers = 4;
    {
        Database db(path);
        db.add_sweep("s", "{}", planned_runs(kRuns));
    } // closed before forking: every child opens its own connection
    const auto codes = run_children(kWorkers, [&](int k) {
        Database db(path);
        const std::string worker = "worker" + std::to_string(k);
        std::ofstream log(tmp.file(worker + ".txt"));
        while (auto c = db.claim_run("s", worker, 3600, 3)) {
            log << c->run_id << "\n";
            ::usleep(2000); // the run: gives the other workers time to claim meanwhile
            if (!db.heartbeat(c->run_id, worker, 3600))
                throw std::runtime_error("lost lease of " + c->run_id);
            db.finish_run(c->run_id, worker, result_of(c->run_id, 0.3), holds_of(3));
        }
    });
    EXPECT_THAT(codes, ::testing::Each(0));
    std::map<std::string, int> claimed;
    std::set<int> busy_workers;
    for (int k = 0; k < kWorkers; ++k) {
        std::ifstream in(tmp.file("worker" + std::to_string(k) + ".txt"));
        std::string id;
        while (std::getline(in, id)) {
            ++claimed[id];
            busy_workers.insert(k);
        }
    }
    EXPECT_EQ(claimed.size(), std::size_t(kRuns));
    for (const auto& [id, n] : claimed)
        EXPECT_EQ(n, 1) << id << " claimed " << n << " times";
    Database db(path);
    const SweepStatus st = db.sweep_status("s");
    EXPECT_EQ(st.done, kRuns);
    for (const RunStatus& r : st.runs)
        EXPECT_EQ(r.attempts, 1) << r.run_id;
    EXPECT_EQ(count(db, "SELECT count(*) FROM results"), kRuns);
    EXPECT_EQ(count(db, "SELECT count(*) FROM holds"), 3 * kRuns);
    EXPECT_GE(busy_workers.size(), 2u) << "the workers did not overlap: nothing was tested";
    std::printf("[          ] %d runs claimed by %zu of %d workers\n", kRuns, busy_workers.size(),
                kWorkers);
}

TEST(Concurrency, ProcessesOpeningANewFileAtOnceCreateTheSchemaOnce) {
    TempDir tmp;
    const std::string path = tmp.file("new.db");
    const auto codes = run_children(4, [&](int) {
        Database db(path);
        db.add_sweep("s", "{}", planned_runs(20));
        if (db.schema_version() != schema_migrations().back().version)
            throw std::runtime_error("version");
    });
    EXPECT_THAT(codes, ::testing::Each(0));
    Database db(path);
    EXPECT_EQ(db.schema_version(), schema_migrations().back().version);
    EXPECT_EQ(db.journal_mode(), "wal");
    EXPECT_EQ(count(db, "SELECT count(*) FROM runs"), 20);
    EXPECT_EQ(count(db, "SELECT count(*) FROM sweep_runs"), 20);
}

// --- db/README.md
// ---------------------------------------------------------------------------------

/// The text of db/README.md between "### `name`" and the next heading.
std::string readme_section(const std::string& readme, const std::string& name) {
    const std::string head = "### `" + name + "`";
    const std::size_t a = readme.find(head);
    if (a == std::string::npos)
        return "";
    const std::size_t b = readme.find("\n#", a + head.size());
    return readme.substr(a, b == std::string::npos ? std::string::npos : b - a);
}

TEST(DbReadme, DocumentsEveryTableViewAndColumnAndNothingElse) {
    TempDir tmp;
    Database db(tmp.file("a.db"));
    const std::string readme = read_text(std::string(RUBBLE_SOURCE_DIR) + "/db/README.md");
    ASSERT_FALSE(readme.empty());
    const QueryResult objects =
        db.query("SELECT name FROM sqlite_master WHERE type IN ('table', 'view') AND name NOT LIKE "
                 "'sqlite_%' ORDER BY name");
    ASSERT_EQ(objects.rows.size(), kTables.size() + 3); // and the three views
    for (const auto& row : objects.rows) {
        const std::string name = row[0].get<std::string>();
        const std::string section = readme_section(readme, name);
        ASSERT_FALSE(section.empty()) << "db/README.md has no section ### `" << name << "`";
        std::set<std::string> actual;
        for (const auto& c : db.query("SELECT name FROM pragma_table_info('" + name + "')").rows)
            actual.insert(c[0].get<std::string>());
        std::set<std::string> documented;
        std::istringstream lines(section);
        for (std::string line; std::getline(lines, line);)
            if (line.rfind("| `", 0) == 0)
                documented.insert(line.substr(3, line.find('`', 3) - 3));
        EXPECT_EQ(documented, actual) << "columns of " << name;
    }
}

/// The ```sql blocks of db/README.md.
std::vector<std::string> readme_queries() {
    const std::string readme = read_text(std::string(RUBBLE_SOURCE_DIR) + "/db/README.md");
    std::vector<std::string> out;
    std::size_t p = 0;
    while ((p = readme.find("```sql\n", p)) != std::string::npos) {
        p += 7;
        const std::size_t e = readme.find("```", p);
        out.push_back(readme.substr(p, e - p));
        p = e + 3;
    }
    return out;
}

/// A database with a bit of everything: done, failed, running on an expired lease, pending.
void populate(const std::string& path) {
    Database db(path);
    db.set_clock([] { return 1.0e9; }); // 2001: every lease has long expired
    db.add_sweep("core_size", R"({"grid": "..."})",
                 {planned_run("a", 0.5, 0.01), planned_run("b", 0.5, 0.05), planned_run("c", 0.7, 0.01),
                  planned_run("d", 0.9, 0.01)});
    db.add_sweep("core_strength", "{}", {planned_run("a", 0.5, 0.01), planned_run("e", 0.5, 0.3)});
    for (const std::string id : {"a", "b"}) {
        ASSERT_EQ(db.claim_run("core_size", "w", 60, 3)->run_id, id);
        db.finish_run(id, "w", result_of(id, 0.3), holds_of(5));
    }
    ASSERT_EQ(db.claim_run("core_size", "w", 60, 3)->run_id, "c");
    db.fail_run("c", "w", "overlap guard: 0.06 > 0.05 at step 1234");
    ASSERT_EQ(db.claim_run("core_size", "w", 60, 3)->run_id, "d");
}

TEST(DbReadme, ShellQueriesRunOnAPopulatedDatabase) {
    TempDir tmp;
    const std::string path = tmp.file("results.db");
    populate(path);
    const auto queries = readme_queries();
    ASSERT_GE(queries.size(), 3u);
    const bool shell_present = have_sqlite_shell();
    for (const std::string& sql : queries) {
        Database db(path);
        const QueryResult q = db.query(sql);
        EXPECT_FALSE(q.rows.empty()) << sql;
        if (!shell_present)
            continue;
        const std::string file = tmp.file("q.sql");
        std::ofstream(file) << sql;
        const auto [rc, out] = shell("sqlite3 -bail -header -csv '" + path + "' < '" + file + "'");
        EXPECT_EQ(rc, 0) << sql << "\n" << out;
        // header plus one line per row
        EXPECT_EQ(std::count(out.begin(), out.end(), '\n'), std::ptrdiff_t(q.rows.size() + 1))
            << sql << "\n"
            << out;
    }
    if (!shell_present)
        GTEST_SKIP() << "no sqlite3 shell: queries checked through query() only";
    // the failed run and the expired lease are what the third query finds
    const std::string third = tmp.file("q3.sql");
    std::ofstream(third) << queries.at(2);
    const auto [rc, out] = shell("sqlite3 -bail -csv '" + path + "' < '" + third + "'");
    EXPECT_EQ(rc, 0);
    EXPECT_THAT(out, HasSubstr("overlap guard"));
    EXPECT_THAT(out, HasSubstr("d,running,1,w,"));
}

} // namespace
} // namespace rubble
