// The Slurm side of sweeps without a cluster (issue 9): time limits as Slurm reads them,
// the job-array script (its options, its run list, bash syntax), bad submit settings
// refused naming the option and the value, sbatch's job id, and `collect` taking run
// directories into the database (completed, engine error, task failure, unreadable
// results reported while the others are collected). tests/integration_slurm.sh runs
// the same against a real Slurm.
#include "db/database.hpp"
#include "pipeline/study/collect.hpp"
#include "pipeline/run/run.hpp"
#include "pipeline/io/files.hpp"
#include "pipeline/study/slurm.hpp"
#include "tests/support.hpp"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <unistd.h>

#include <cstdlib>
#include <filesystem>
#include <map>
#include <sstream>
#include <string>
#include <vector>

namespace rubble {
namespace {

/// The header of holds.csv as written before the failure-pattern measures (its columns
/// before kFirstPatternColumn, through contacts): still read, the measures 0.
std::string first_hold_columns() {
    std::string h;
    for_each_hold_column([&](std::size_t k, const char* name, auto) {
        if (k < kFirstPatternColumn) h += (k ? "," : "") + std::string(name);
    });
    return h;
}

namespace fs = std::filesystem;
using nlohmann::json;
using ::testing::HasSubstr;
using ::testing::Not;

using rubble::test::TempDir;

SlurmScriptSettings settings() {
    SlurmScriptSettings s;
    s.sweep = "demo";
    s.sweep_dir = "/shared/study/sweeps/demo";
    s.packings_dir = "/shared/study/runs/packings";
    s.rubble_binary = "/opt/rubble/bin/rubble";
    s.partition = "short";
    s.time_limit = "1:00:00";
    s.cpus_per_task = 4;
    s.max_parallel = 2;
    s.signal_seconds = 300;
    return s;
}

std::vector<SlurmTask> three_tasks() {
    return {{"aaaa", "/shared/study/runs/aaaa", "core_radius=0.5"},
            {"bbbb", "/shared/study/runs/bbbb", "core_radius=0.7"},
            {"cccc", "/shared/study/runs/it's here", "core_radius=0"}};
}

std::string invalid_message(const SlurmScriptSettings& s) {
    try {
        (void)slurm_script(s, three_tasks());
    } catch (const std::invalid_argument& e) {
        return e.what();
    }
    return "(accepted)";
}

TEST(SlurmTime, EveryFormSlurmAcceptsGivesItsSeconds) {
    EXPECT_EQ(slurm_time_seconds("30"), 30 * 60);
    EXPECT_EQ(slurm_time_seconds("30:15"), 30 * 60 + 15);
    EXPECT_EQ(slurm_time_seconds("2:00:05"), 2 * 3600 + 5);
    EXPECT_EQ(slurm_time_seconds("1-12"), 36 * 3600);
    EXPECT_EQ(slurm_time_seconds("1-12:30"), 36 * 3600 + 30 * 60);
    EXPECT_EQ(slurm_time_seconds("2-00:00:10"), 48 * 3600 + 10);
    for (const char* bad : {"", "ten", "1h", "1:2:3:4", "-5", "1-", "1.5"})
        EXPECT_FALSE(slurm_time_seconds(bad).has_value()) << bad;
}

TEST(SlurmScript, AsksForAThrottledRequeueableArrayWithTheSignalBeforeTheLimit) {
    const std::string sc = slurm_script(settings(), three_tasks());
    EXPECT_THAT(sc, HasSubstr("#SBATCH --array=0-2%2\n"));
    EXPECT_THAT(sc, HasSubstr("#SBATCH --cpus-per-task=4\n"));
    EXPECT_THAT(sc, HasSubstr("#SBATCH --time=1:00:00\n"));
    EXPECT_THAT(sc, HasSubstr("#SBATCH --partition=short\n"));
    EXPECT_THAT(sc, HasSubstr("#SBATCH --requeue\n"));
    EXPECT_THAT(sc, HasSubstr("#SBATCH --signal=B:USR1@300\n"));
    EXPECT_THAT(sc, HasSubstr("#SBATCH --open-mode=append\n"));
    EXPECT_THAT(sc, HasSubstr("#SBATCH --output=/shared/study/sweeps/demo/slurm-%A_%a.out\n"));
    // task k runs the k-th run directory, quoted for bash
    EXPECT_THAT(sc, HasSubstr("    '/shared/study/runs/aaaa'  # 0: core_radius=0.5\n"
                              "    '/shared/study/runs/bbbb'  # 1: core_radius=0.7\n"
                              "    '/shared/study/runs/it'\\''s here'  # 2: core_radius=0\n"));
    EXPECT_THAT(sc, HasSubstr("scontrol requeue \"$SLURM_JOB_ID\""));
    EXPECT_THAT(sc, HasSubstr(std::string("rm -f \"$run_dir/") + kTaskFailureFile + "\""));
}

TEST(SlurmScript, WithoutThrottleTimeOrPartitionLeavesThemToTheCluster) {
    SlurmScriptSettings s = settings();
    s.max_parallel = 0;
    s.time_limit.clear();
    s.partition.clear();
    s.extra = {"--account=proj42", "--qos=long"};
    const std::string sc = slurm_script(s, three_tasks());
    EXPECT_THAT(sc, HasSubstr("#SBATCH --array=0-2\n"));
    EXPECT_THAT(sc, Not(HasSubstr("--time=")));
    EXPECT_THAT(sc, Not(HasSubstr("--partition=")));
    EXPECT_THAT(sc, HasSubstr("#SBATCH --account=proj42\n#SBATCH --qos=long\n"));
}

TEST(SlurmScript, IsValidBash) {
    TempDir tmp;
    const std::string path = tmp.file("job.sbatch");
    write_file_atomic(path, slurm_script(settings(), three_tasks()));
    EXPECT_EQ(std::system(("bash -n " + path).c_str()), 0);
}

// scancel signals the whole batch step: the task's shell traps TERM and passes it on, and
// the run gets it a second time from Slurm. The run checkpoints and exits 75; the task
// must see 75 every time. (Its wait, interrupted by the trap, once lost the status and
// recorded the cancelled run as a failure with "status -1", in 1 of 5 runs under the real
// Slurm of tests/integration_slurm.sh; with that wait, this loop saw exit 255 in 4 to 7
// of its 20 rounds.)
TEST(SlurmScript, TaskKeepsTheRunsCheckpointStatusWhenSignalledTwice) {
    TempDir tmp;
    const std::string run_dir = tmp.file("run");
    fs::create_directories(run_dir);
    // a stand-in for `rubble run`: ready once its handler is in place, then "checkpoints"
    write_file_atomic(tmp.file("fake-rubble"),
                      "#!/bin/bash\n"
                      "trap 'exit 75' TERM INT USR1\n"
                      "touch \"" + tmp.file("ready") + "\"\n"
                      "while :; do sleep 0.01; done\n");
    fs::permissions(tmp.file("fake-rubble"), fs::perms::owner_all);
    SlurmScriptSettings s = settings();
    s.sweep_dir = tmp.dir.string();
    s.rubble_binary = tmp.file("fake-rubble");
    write_file_atomic(tmp.file("job.sbatch"), slurm_script(s, {{"aaaa", run_dir, "a"}}));
    const int rounds = 20;
    write_file_atomic(
        tmp.file("drive.sh"),
        "cd \"" + tmp.dir.string() + "\"\n"
        "export SLURM_ARRAY_TASK_ID=0 SLURM_ARRAY_JOB_ID=7 SLURM_JOB_ID=8\n"
        "for k in $(seq " + std::to_string(rounds) + "); do\n"
        "    rm -f ready\n"
        "    setsid bash job.sbatch & p=$!\n"
        "    until [ -f ready ]; do sleep 0.01; done\n"
        "    kill -TERM -- -$p\n"
        "    sleep 0.0$((k % 4))\n"
        "    kill -TERM -- -$p 2>/dev/null\n"
        "    wait $p\n"
        "    echo $? >> codes\n"
        "done\n");
    ASSERT_EQ(std::system(("bash " + tmp.file("drive.sh") + " 2>/dev/null").c_str()), 0);
    const std::string codes = read_file(tmp.file("codes"));
    std::string expected;
    for (int k = 0; k < rounds; ++k)
        expected += "75\n";
    EXPECT_EQ(codes, expected);
    const std::string log = read_file(run_dir + "/run.log");
    EXPECT_THAT(log, Not(HasSubstr("run exited with status")));
    EXPECT_THAT(log, HasSubstr("checkpointed and stopped by a signal"));
    EXPECT_FALSE(fs::exists(run_dir + "/" + kTaskFailureFile));
}

// A run stopped by a storage fault (exit 74) is not a failure of the run: the task records
// none (collect leaves the run pending, to be submitted again) and ends with 74.
TEST(SlurmScript, AStorageFaultOfTheRunIsNoFailureAndEndsTheTaskWith74) {
    TempDir tmp;
    const std::string run_dir = tmp.file("run");
    fs::create_directories(run_dir);
    write_file_atomic(tmp.file("fake-rubble"), "#!/bin/bash\necho 'No space left on device' >&2\nexit 74\n");
    fs::permissions(tmp.file("fake-rubble"), fs::perms::owner_all);
    SlurmScriptSettings s = settings();
    s.sweep_dir = tmp.dir.string();
    s.rubble_binary = tmp.file("fake-rubble");
    write_file_atomic(tmp.file("job.sbatch"), slurm_script(s, {{"aaaa", run_dir, "a"}}));
    const int st = std::system(("cd '" + tmp.dir.string() +
                                "' && SLURM_ARRAY_TASK_ID=0 SLURM_ARRAY_JOB_ID=7 SLURM_JOB_ID=8 bash job.sbatch")
                                   .c_str());
    ASSERT_TRUE(WIFEXITED(st));
    EXPECT_EQ(WEXITSTATUS(st), 74);
    EXPECT_FALSE(fs::exists(run_dir + "/" + kTaskFailureFile));
    const std::string log = read_file(run_dir + "/run.log");
    EXPECT_THAT(log, HasSubstr("storage fault (status 74"));
    EXPECT_THAT(log, HasSubstr("No space left on device"));
}

TEST(SlurmScript, BadSettingsAreRefusedNamingTheOptionAndTheValue) {
    SlurmScriptSettings s = settings();
    s.cpus_per_task = 0;
    EXPECT_EQ(invalid_message(s), "--cpus-per-task: must be >= 1, got 0");
    s = settings();
    s.max_parallel = -1;
    EXPECT_EQ(invalid_message(s), "--max-parallel: must be >= 0 (0: no limit), got -1");
    s = settings();
    s.time_limit = "ten";
    EXPECT_THAT(invalid_message(s), HasSubstr("--time: must be a Slurm time limit"));
    EXPECT_THAT(invalid_message(s), HasSubstr("got 'ten'"));
    s = settings();
    s.time_limit = "5";
    s.signal_seconds = 300;
    EXPECT_THAT(invalid_message(s),
                HasSubstr("--signal-seconds: 300 s is not shorter than --time 5 (300 s)"));
    s = settings();
    s.signal_seconds = 0;
    EXPECT_EQ(invalid_message(s), "--signal-seconds: must be in [1, 65535], got 0");
    s = settings();
    s.partition = "a b";
    EXPECT_EQ(invalid_message(s), "--partition: must be one word, got 'a b'");
    s = settings();
    s.extra = {"--account=x\n#SBATCH --exclusive"};
    EXPECT_THAT(invalid_message(s), HasSubstr("--sbatch-option: must be one line"));
    s = settings();
    s.extra = {"account=x"};
    EXPECT_THAT(
        invalid_message(s),
        HasSubstr("--sbatch-option: must be an sbatch option starting with '-', got 'account=x'"));
}

TEST(SbatchOutput, JobIdWithOrWithoutClusterAndNoneRefused) {
    EXPECT_EQ(parse_sbatch_job_id("1234\n"), "1234");
    EXPECT_EQ(parse_sbatch_job_id("1234;cluster\n"), "1234");
    EXPECT_THROW(parse_sbatch_job_id(""), std::runtime_error);
    EXPECT_THROW(parse_sbatch_job_id("sbatch: error: Batch job submission failed\n"),
                 std::runtime_error);
}

// --- collect

struct CollectFixture {
    TempDir tmp;
    std::string runs = tmp.file("runs");
    Database db{tmp.file("results.db")};

    PlannedRun planned(const std::string& id) {
        PlannedRun r;
        r.run_id = id;
        r.scene_json = json{{"id", id}}.dump();
        r.run_dir = runs + "/" + id;
        r.particles = 400;
        return r;
    }
    void add(const std::vector<std::string>& ids) {
        std::vector<PlannedRun> p;
        for (const auto& id : ids)
            p.push_back(planned(id));
        db.add_sweep("s", json{{"name", "s"}}.dump(), p);
        for (const auto& id : ids)
            make_dirs(runs + "/" + id);
    }
    void write(const std::string& id, const std::string& name, const std::string& text) {
        write_file_atomic(runs + "/" + id + "/" + name, text);
    }
    /// A completed result.json whose critical hold is hold 1 of its two holds.
    json result_of(const std::string& id, double spin) const {
        return json{{"status", "completed"},  {"run_id", id},           {"critical_spin", spin},
                    {"critical_hold", 1},      {"eps_at_critical", 0.02}, {"failed", true},
                    {"failure_mode", "spin_stall"}, {"failure_hold", 1},   {"holds", 2},
                    {"final_mass_fraction", 1.0},   {"state_digest", "d" + id},
                    {"model_version", "5"}};
    }
    std::string holds_csv(double spin) const {
        std::ostringstream o;
        o.precision(17);
        o << first_hold_columns() << "\n0,0.6,1,0.99,1,1,1,0.01,1,0,0.1,0.01,-1,0.01,900\n"
          << "1,1.2,1.02," << spin << ",1,1,1,0.02,1,0,0.1,0.01,-1,0.01,890\n";
        return o.str();
    }
    void complete(const std::string& id, double spin) {
        write(id, "result.json", result_of(id, spin).dump());
        write(id, "holds.csv", holds_csv(spin));
    }
    RunStatus status_of(const std::string& id) {
        for (const auto& r : db.sweep_status("s").runs)
            if (r.run_id == id)
                return r;
        return {};
    }
};

TEST(Collect, CompletedErrorAndFailedTasksAreRecordedAndUnfinishedRunsLeftPending) {
    CollectFixture f;
    f.add({"done1", "error1", "crash1", "running1"});
    f.complete("done1", 1.25);
    f.write(
        "error1", "result.json",
        json{{"status", "error"}, {"run_id", "error1"}, {"error", "overlap 0.2 > 0.1 at step 7"}}
            .dump());
    f.write("crash1", kTaskFailureFile, "slurm task 3_2: rubble run exited with status 137");
    f.write("running1", "run.log", "hold 3 ...\n");

    const CollectReport rep = collect_results(f.db, {}, "collect:test");
    EXPECT_EQ(rep.collected, 1);
    EXPECT_EQ(rep.failed, 2);
    EXPECT_EQ(rep.unfinished, 1);
    EXPECT_TRUE(rep.problems.empty());
    EXPECT_EQ(f.status_of("done1").status, "done");
    EXPECT_TRUE(f.db.has_result("done1"));
    const auto holds = f.db.query("SELECT count(*) FROM holds WHERE run_id = 'done1'");
    EXPECT_EQ(holds.rows.at(0).at(0).get<int>(), 2);
    EXPECT_EQ(f.status_of("error1").status, "failed");
    EXPECT_THAT(f.status_of("error1").error, HasSubstr("overlap 0.2 > 0.1 at step 7"));
    EXPECT_EQ(f.status_of("crash1").status, "failed");
    EXPECT_THAT(f.status_of("crash1").error, HasSubstr("exited with status 137"));
    EXPECT_EQ(f.status_of("running1").status, "pending");

    // collecting again changes nothing and counts nothing new
    const CollectReport again = collect_results(f.db, {"s"}, "collect:test");
    EXPECT_EQ(again.collected, 0);
    EXPECT_EQ(again.failed, 0);
    EXPECT_EQ(again.unfinished, 1);

    // a failed run whose later task completed is done
    f.complete("crash1", 1.3);
    EXPECT_EQ(collect_results(f.db, {}, "collect:test").collected, 1);
    EXPECT_EQ(f.status_of("crash1").status, "done");
    EXPECT_EQ(f.status_of("crash1").error, "");
}

TEST(Collect, UnreadableResultsAreNamedAndTheOtherRunsStillCollected) {
    CollectFixture f;
    f.add({"bad_json", "other_run", "bad_holds", "good"});
    f.write("bad_json", "result.json", "{\"status\": \"compl");
    f.write("other_run", "result.json", json{{"status", "completed"}, {"run_id", "zzzz"}}.dump());
    f.complete("bad_holds", 1.1);
    f.write("bad_holds", "holds.csv", first_hold_columns() + "\n0,0.6,one,1,1,1,1,1,1,1,1,1,1,1,1\n");
    f.complete("good", 1.2);

    const CollectReport rep = collect_results(f.db, {}, "collect:test");
    EXPECT_EQ(rep.collected, 1);
    ASSERT_EQ(rep.problems.size(), 3u);
    EXPECT_THAT(rep.problems[0], HasSubstr("bad_json/result.json: not JSON"));
    EXPECT_THAT(
        rep.problems[1],
        HasSubstr("other_run/result.json: run_id: zzzz, but the directory is of run other_run"));
    EXPECT_THAT(rep.problems[2], HasSubstr("bad_holds/holds.csv: line 2: not a number: 'one'"));
    EXPECT_EQ(f.status_of("good").status, "done");
    for (const char* id : {"bad_json", "other_run", "bad_holds"})
        EXPECT_EQ(f.status_of(id).status, "pending") << id;
}

TEST(Collect, BrokenRunDirectoriesAreReportedAndLeftForARerunNeverRecorded) {
    CollectFixture f;
    const std::vector<std::string> ids = {"cut", "header_only", "trailing_text", "nan_cell",
                                          "text_spin", "bare", "wrong_spin", "gap", "bad_label",
                                          "good"};
    f.add(ids);
    for (const auto& id : ids) f.complete(id, 1.01);
    const std::string header = first_hold_columns() + "\n";
    // holds.csv cut at a row boundary: one of its two holds
    f.write("cut", "holds.csv", header + "0,0.6,1,0.99,1,1,1,0.01,1,0,0.1,0.01,-1,0.01,900\n");
    f.write("header_only", "holds.csv", header);
    f.write("trailing_text", "holds.csv",
            header + "0,0.6xyz,1,0.99,1,1,1,0.01,1,0,0.1,0.01,-1,0.01,900\n");
    f.write("nan_cell", "holds.csv", header + "0,0.6,1,nan,1,1,1,0.01,1,0,0.1,0.01,-1,0.01,900\n");
    json text = f.result_of("text_spin", 1.01);
    text["critical_spin"] = "abc";
    f.write("text_spin", "result.json", text.dump());
    json label = f.result_of("bad_label", 1.01);
    label["failure_pattern"] = 3;
    f.write("bad_label", "result.json", label.dump());
    f.write("bare", "result.json", json{{"status", "completed"}, {"run_id", "bare"}}.dump());
    f.write("wrong_spin", "result.json", f.result_of("wrong_spin", 1.2).dump());
    f.write("gap", "holds.csv",
            header + "0,0.6,1,0.99,1,1,1,0.01,1,0,0.1,0.01,-1,0.01,900\n"
                     "2,1.2,1.02,1.01,1,1,1,0.02,1,0,0.1,0.01,-1,0.01,890\n");

    const CollectReport rep = collect_results(f.db, {}, "collect:test");
    EXPECT_EQ(rep.collected, 1);
    std::map<std::string, std::string> problem;
    for (const auto& p : rep.problems) problem[p.substr(4, p.find(':') - 4)] = p;
    EXPECT_THAT(problem["cut"], HasSubstr("holds: 2, but holds.csv has 1 rows"));
    EXPECT_THAT(problem["header_only"], HasSubstr("no holds"));
    EXPECT_THAT(problem["trailing_text"], HasSubstr("not a number: '0.6xyz'"));
    EXPECT_THAT(problem["nan_cell"], HasSubstr("not a finite number: 'nan'"));
    EXPECT_THAT(problem["text_spin"], HasSubstr("critical_spin: not a finite number, got \"abc\""));
    EXPECT_THAT(problem["bare"], HasSubstr("missing"));
    EXPECT_THAT(problem["wrong_spin"], HasSubstr("do not match hold 1"));
    EXPECT_THAT(problem["gap"], HasSubstr("hold 2 where hold 1 comes next"));
    EXPECT_THAT(problem["bad_label"], HasSubstr("failure_pattern: not a failure-pattern label, got 3"));
    EXPECT_EQ(rep.problems.size(), ids.size() - 1);
    for (const auto& id : ids)
        EXPECT_EQ(f.status_of(id).status, id == "good" ? "done" : "pending") << id;
    EXPECT_EQ(f.db.query("SELECT count(*) FROM results").rows.at(0).at(0), 1);
}

TEST(Collect, HoldsCsvIsReadByItsHeadersNamesInAnyOrderAndAWrongHeaderIsNamed) {
    rubble::test::TempDir tmp;
    const std::string path = tmp.file("holds.csv");
    // the writer's order, then the same columns reversed: the same records
    // the first 15 columns, then the failure-pattern measures (added later)
    const std::string first0 = "0,0.6,1,0.99,1.1,1.05,0.95,0.01,1,0,0.1,0.01,-1,0.01,900";
    const std::string first1 = "1,1.2,1.02,1.01,1.1,1.05,0.95,0.02,0.98,3,0.1,0.01,-1,0.01,890";
    std::string pattern;
    for (std::size_t k = kFirstPatternColumn; k < kHoldColumnCount; ++k) pattern += "," + std::to_string(0.01 * double(k));
    const std::string row0 = first0 + pattern, row1 = first1 + pattern;
    auto reversed = [](const std::string& line) {
        std::vector<std::string> c = rubble::test::csv_cells(line);
        std::reverse(c.begin(), c.end());
        std::string out;
        for (std::size_t k = 0; k < c.size(); ++k) out += (k ? "," : "") + c[k];
        return out;
    };
    rubble::test::put_file_bytes(path, holds_csv_header() + "\n" + row0 + "\n" + row1 + "\n");
    const std::vector<HoldRecord> a = read_holds_csv(path);
    rubble::test::put_file_bytes(path, reversed(holds_csv_header()) + "\n" + reversed(row0) + "\n" +
                                           reversed(row1) + "\n");
    const std::vector<HoldRecord> b = read_holds_csv(path);
    ASSERT_EQ(a.size(), 2u);
    ASSERT_EQ(b.size(), 2u);
    for (std::size_t i = 0; i < 2; ++i) {
        for_each_hold_column([&](std::size_t, const char* name, auto member) {
            EXPECT_EQ(a[i].*member, b[i].*member) << name << " of hold " << i;
        });
    }
    EXPECT_EQ(b[1].fragments, 3u);
    EXPECT_EQ(b[1].contacts, 890u);
    EXPECT_EQ(b[1].mass_fraction, 0.98);
    EXPECT_DOUBLE_EQ(b[1].largest_fragment, 0.01 * double(kHoldColumnCount - 1));
    // a file written before the pattern measures: its 15 columns, the measures 0
    std::string header = holds_csv_header();
    rubble::test::put_file_bytes(path, first_hold_columns() + "\n" + first0 + "\n" + first1 + "\n");
    const std::vector<HoldRecord> old = read_holds_csv(path);
    ASSERT_EQ(old.size(), 2u);
    EXPECT_EQ(old[1].contacts, 890u);
    EXPECT_EQ(old[1].disp_p90, 0.0);
    EXPECT_EQ(old[1].largest_fragment, 0.0);
    // a column missing, named twice, or one more
    auto refused = [&](const std::string& h, const std::string& why) {
        rubble::test::put_file_bytes(path, h + "\n" + row0 + "\n");
        try {
            read_holds_csv(path);
            ADD_FAILURE() << h << " was read";
        } catch (const std::runtime_error& e) {
            EXPECT_THAT(e.what(), HasSubstr(why)) << h;
        }
    };
    auto swapped = [&](const std::string& from, const std::string& to) {
        std::string h = header;
        h.replace(h.find(from), from.size(), to);
        return h;
    };
    refused(swapped(",contacts,", ",contact,"), "column contacts missing");
    refused(swapped(",largest_fragment", ",eps"), "column eps named twice");
    refused(header + ",extra", "1 of them not a column of holds.csv");
    // a count that is negative
    rubble::test::put_file_bytes(path, header + "\n0,0.6,1,0.99,1,1,1,0.01,1,-1,0.1,0.01,-1,0.01,900" +
                                           pattern + "\n");
    EXPECT_THROW(read_holds_csv(path), std::runtime_error);
}

TEST(Collect, RunUnderALiveLocalLeaseIsNotMarkedFailedFromItsDirectory) {
    CollectFixture f;
    f.add({"leased"});
    ASSERT_TRUE(f.db.claim_run("s", "host:1:0", 600.0, 3).has_value());
    f.write("leased", kTaskFailureFile, "an old failure");
    const CollectReport rep = collect_results(f.db, {}, "collect:test");
    EXPECT_EQ(rep.failed, 0);
    EXPECT_EQ(f.status_of("leased").status, "running");
}

} // namespace
} // namespace rubble
