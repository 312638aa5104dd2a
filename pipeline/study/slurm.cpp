#include "pipeline/study/slurm.hpp"

#include "db/database.hpp"
#include "pipeline/study/collect.hpp"
#include "pipeline/io/files.hpp"
#include "pipeline/study/runner.hpp"
#include "pipeline/study/sweep.hpp"

#include <rubble/version.hpp>

#include <poll.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cerrno>
#include <cstdio>
#include <cstring>
#include <ctime>
#include <filesystem>
#include <map>
#include <regex>
#include <set>
#include <sstream>
#include <stdexcept>

namespace rubble {

namespace {

namespace fs = std::filesystem;

/// Text for a bash single-quoted word.
std::string shell_quote(const std::string& s) {
    std::string out = "'";
    for (char c : s) {
        if (c == '\'')
            out += "'\\''";
        else
            out += c;
    }
    return out + "'";
}

std::string utc_now() {
    const std::time_t t = std::time(nullptr);
    std::tm tm{};
    ::gmtime_r(&t, &tm);
    char buf[32];
    std::strftime(buf, sizeof buf, "%Y-%m-%dT%H:%M:%SZ", &tm);
    return buf;
}

/// A directory name from a sweep name: letters, digits, '.', '_' and '-' kept.
std::string safe_name(const std::string& name) {
    std::string out;
    for (char c : name)
        out += (std::isalnum(static_cast<unsigned char>(c)) || c == '.' || c == '_' || c == '-')
                   ? c
                   : '_';
    return out;
}

struct Captured {
    int status = 0;  ///< exit status (128 + signal if killed; 127 if not started)
    std::string out; ///< standard output
    std::string err; ///< standard error
};

/// Runs a command (no shell) and captures what it prints.
Captured run_command(const std::vector<std::string>& args) {
    int out_pipe[2], err_pipe[2];
    if (::pipe(out_pipe) != 0 || ::pipe(err_pipe) != 0)
        throw std::runtime_error(std::string("pipe: ") + std::strerror(errno));
    const pid_t pid = ::fork();
    if (pid < 0)
        throw std::runtime_error(std::string("fork: ") + std::strerror(errno));
    if (pid == 0) {
        ::dup2(out_pipe[1], 1);
        ::dup2(err_pipe[1], 2);
        ::close(out_pipe[0]);
        ::close(err_pipe[0]);
        ::close(out_pipe[1]);
        ::close(err_pipe[1]);
        std::vector<char*> argv;
        std::vector<std::string> copy = args;
        for (auto& a : copy)
            argv.push_back(a.data());
        argv.push_back(nullptr);
        ::execvp(argv[0], argv.data());
        std::fprintf(stderr, "cannot run %s: %s\n", args[0].c_str(), std::strerror(errno));
        ::_exit(127);
    }
    ::close(out_pipe[1]);
    ::close(err_pipe[1]);
    Captured c;
    pollfd fds[2] = {{out_pipe[0], POLLIN, 0}, {err_pipe[0], POLLIN, 0}};
    std::string* sinks[2] = {&c.out, &c.err};
    int open_fds = 2;
    while (open_fds > 0) {
        if (::poll(fds, 2, -1) < 0) {
            if (errno == EINTR)
                continue;
            break;
        }
        for (int k = 0; k < 2; ++k) {
            if (fds[k].fd < 0 || !(fds[k].revents & (POLLIN | POLLHUP | POLLERR)))
                continue;
            char buf[4096];
            const ssize_t n = ::read(fds[k].fd, buf, sizeof buf);
            if (n > 0) {
                sinks[k]->append(buf, std::size_t(n));
            } else if (n == 0 || errno != EINTR) {
                ::close(fds[k].fd);
                fds[k].fd = -1;
                --open_fds;
            }
        }
    }
    int status = 0;
    while (::waitpid(pid, &status, 0) < 0 && errno == EINTR) {
    }
    c.status = WIFEXITED(status) ? WEXITSTATUS(status) : 128 + WTERMSIG(status);
    return c;
}

std::string first_line(const std::string& text) {
    const std::string t = text.substr(0, text.find('\n'));
    return t.empty() ? "(no output)" : t;
}

void check_option_text(const std::string& name, const std::string& value) {
    if (value.find_first_of("\n\r") != std::string::npos)
        throw std::invalid_argument(name + ": must be one line, got '" + value + "'");
}

/// Array tasks of earlier jobs of the sweep that Slurm still lists (queued, running,
/// requeued, completing): their run directories.
std::set<std::string> active_run_dirs(const SlurmSubmitOptions& o, Database& db,
                                      const std::string& sweep, const std::string& sweep_dir) {
    std::string quoted;
    for (char c : sweep)
        quoted += c == '\'' ? std::string("''") : std::string(1, c);
    const QueryResult jobs =
        db.query("SELECT job_id FROM jobs WHERE scheduler = 'slurm' AND sweep = '" + quoted + "'");
    std::set<std::string> ids;
    for (const auto& row : jobs.rows)
        ids.insert(row.at(0).get<std::string>());
    std::set<std::string> dirs;
    if (ids.empty())
        return dirs;
    // Every job of the user, one line per array task; jobs Slurm has forgotten are not listed.
    const Captured q =
        run_command({o.squeue, "--noheader", "--array", "--me", "--format=%F|%K|%T"});
    if (q.status != 0)
        throw std::runtime_error("cannot ask Slurm which tasks of sweep " + sweep +
                                 " are still queued or running: " + o.squeue +
                                 " exited with status " + std::to_string(q.status) + ": " +
                                 first_line(q.err + q.out));
    std::map<std::string, std::vector<std::string>> task_dirs; // job id -> run dir per task
    std::istringstream lines(q.out);
    std::string line;
    while (std::getline(lines, line)) {
        const auto a = line.find('|'), b = line.rfind('|');
        if (a == std::string::npos || a == b)
            continue;
        const std::string job = line.substr(0, a), task = line.substr(a + 1, b - a - 1);
        if (!ids.count(job))
            continue;
        if (!task_dirs.count(job)) {
            std::vector<std::string>& list = task_dirs[job];
            const std::string path = sweep_dir + "/job-" + job + ".runs";
            std::istringstream in(fs::exists(path) ? read_file(path) : std::string());
            for (std::string d; std::getline(in, d);)
                list.push_back(d);
        }
        const std::vector<std::string>& list = task_dirs[job];
        char* end = nullptr;
        const long k = std::strtol(task.c_str(), &end, 10);
        if (end != task.c_str() && *end == '\0' && k >= 0 && std::size_t(k) < list.size())
            dirs.insert(list[std::size_t(k)]);
        else // a task we cannot place (a range still pending): hold back all of its job's runs
            dirs.insert(list.begin(), list.end());
    }
    return dirs;
}

} // namespace

std::optional<std::int64_t> slurm_time_seconds(const std::string& text) {
    static const std::regex re(R"(^(?:(\d+)-)?(\d+)(?::(\d+))?(?::(\d+))?$)");
    std::smatch m;
    if (!std::regex_match(text, m, re))
        return std::nullopt;
    auto num = [&](int k) { return m[k].matched ? std::stoll(m[k].str()) : 0LL; };
    const int fields = 1 + int(m[3].matched) + int(m[4].matched);
    if (m[1].matched) { // days-hours[:minutes[:seconds]]
        return ((num(1) * 24 + num(2)) * 60 + num(3)) * 60 + num(4);
    }
    if (fields == 1)
        return num(2) * 60; // minutes
    if (fields == 2)
        return num(2) * 60 + num(3);             // minutes:seconds
    return (num(2) * 60 + num(3)) * 60 + num(4); // hours:minutes:seconds
}

std::string parse_sbatch_job_id(const std::string& output) {
    std::string t = output.substr(0, output.find_first_of(";\n"));
    while (!t.empty() && std::isspace(static_cast<unsigned char>(t.back())))
        t.pop_back();
    if (t.empty() || t.find_first_not_of("0123456789") != std::string::npos)
        throw std::runtime_error("sbatch printed no job id: '" + first_line(output) + "'");
    return t;
}

std::string slurm_script(const SlurmScriptSettings& s, const std::vector<SlurmTask>& tasks) {
    if (tasks.empty())
        throw std::invalid_argument("slurm script of sweep " + s.sweep + ": no tasks");
    if (s.cpus_per_task < 1)
        throw std::invalid_argument("--cpus-per-task: must be >= 1, got " +
                                    std::to_string(s.cpus_per_task));
    if (s.max_parallel < 0)
        throw std::invalid_argument("--max-parallel: must be >= 0 (0: no limit), got " +
                                    std::to_string(s.max_parallel));
    if (s.signal_seconds < 1 || s.signal_seconds > 65535)
        throw std::invalid_argument("--signal-seconds: must be in [1, 65535], got " +
                                    std::to_string(s.signal_seconds));
    if (!s.partition.empty() && s.partition.find_first_of(" \t\n\r") != std::string::npos)
        throw std::invalid_argument("--partition: must be one word, got '" + s.partition + "'");
    if (!s.time_limit.empty()) {
        const auto limit = slurm_time_seconds(s.time_limit);
        if (!limit || *limit <= 0)
            throw std::invalid_argument(
                "--time: must be a Slurm time limit (minutes, M:S, H:M:S, D-H, "
                "D-H:M or D-H:M:S) above zero, got '" +
                s.time_limit + "'");
        if (*limit <= s.signal_seconds)
            throw std::invalid_argument("--signal-seconds: " + std::to_string(s.signal_seconds) +
                                        " s is not shorter than --time " + s.time_limit + " (" +
                                        std::to_string(*limit) +
                                        " s): tasks would stop as they start");
    }
    for (const auto& e : s.extra) {
        check_option_text("--sbatch-option", e);
        if (e.empty() || e[0] != '-')
            throw std::invalid_argument(
                "--sbatch-option: must be an sbatch option starting with '-', got '" + e + "'");
    }

    std::ostringstream o;
    o << "#!/bin/bash\n"
      << "# rubble sweep '" << s.sweep << "': " << tasks.size()
      << " run(s) as a Slurm job array, one\n"
      << "# array task per run. Written by `rubble sweep submit --slurm` (rubble " << kVersion
      << ", " << kRevision << ")\n"
      << "# at " << utc_now() << ".\n"
      << "#\n"
      << "# Each task runs `rubble run` in its run directory, resuming from the newest checkpoint\n"
      << "# there, and never opens the database: `rubble sweep collect` records what the tasks\n"
      << "# leave (result.json, holds.csv). Slurm sends USR1 " << s.signal_seconds
      << " s before the time limit (Slurm may\n"
      << "# send it up to 60 s earlier); the run checkpoints and the task requeues itself.\n"
      << "#SBATCH --job-name=rubble-" << safe_name(s.sweep) << "\n"
      << "#SBATCH --array=0-" << (tasks.size() - 1);
    if (s.max_parallel > 0)
        o << "%" << s.max_parallel;
    o << "\n"
      << "#SBATCH --ntasks=1\n"
      << "#SBATCH --cpus-per-task=" << s.cpus_per_task << "\n";
    if (!s.time_limit.empty())
        o << "#SBATCH --time=" << s.time_limit << "\n";
    if (!s.partition.empty())
        o << "#SBATCH --partition=" << s.partition << "\n";
    o << "#SBATCH --requeue\n"
      << "#SBATCH --signal=B:USR1@" << s.signal_seconds << "\n"
      << "#SBATCH --open-mode=append\n"
      << "#SBATCH --chdir=" << s.sweep_dir << "\n"
      << "#SBATCH --output=" << s.sweep_dir << "/slurm-%A_%a.out\n";
    for (const auto& e : s.extra)
        o << "#SBATCH " << e << "\n";
    o << "\n"
      << "rubble=" << shell_quote(s.rubble_binary) << "\n"
      << "packings=" << shell_quote(s.packings_dir) << "\n"
      << "runs=(\n";
    for (std::size_t k = 0; k < tasks.size(); ++k)
        o << "    " << shell_quote(tasks[k].run_dir) << "  # " << k << ": "
          << (tasks[k].label.empty() ? tasks[k].run_id : tasks[k].label) << "\n";
    o << ")\n"
      << R"SH(
run_dir=${runs[${SLURM_ARRAY_TASK_ID:?not a Slurm array task}]:-}
if [ -z "$run_dir" ]; then
    echo "rubble: array task $SLURM_ARRAY_TASK_ID has no run (this script has ${#runs[@]})" >&2
    exit 1
fi
log="$run_dir/run.log"
threads=${SLURM_CPUS_PER_TASK:-1}
note() { echo "$(date -u +%Y-%m-%dT%H:%M:%SZ) slurm task ${SLURM_ARRAY_JOB_ID}_${SLURM_ARRAY_TASK_ID} (job $SLURM_JOB_ID): $*" >> "$log"; }

# USR1 (the time limit is near): the run checkpoints and the task requeues itself.
# TERM or INT (scancel, preemption, the time limit itself): the run checkpoints and the
# task ends; Slurm requeues a preempted task, a cancelled one is submitted again.
# `rubble run` turns USR1, TERM and INT into a checkpoint and exit status 75.
child=
near_limit=0
stop=
trap 'note "USR1: the time limit is near; checkpointing"; near_limit=1; stop=USR1; [ -n "$child" ] && kill -USR1 "$child" 2>/dev/null' USR1
trap 'note "TERM or INT: checkpointing"; stop=TERM; [ -n "$child" ] && kill -TERM "$child" 2>/dev/null' TERM INT

rm -f "$run_dir/)SH"
      << kTaskFailureFile << R"SH("
note "start on $(hostname), restart ${SLURM_RESTART_COUNT:-0}, $threads thread(s)"
"$rubble" run "$run_dir/scene.json" --out "$run_dir" --packings "$packings" \
    --threads "$threads" >> "$log" 2>&1 &
child=$!
[ -n "$stop" ] && kill "-$stop" "$child" 2>/dev/null
# Poll, then wait once the run is gone: bash reaps it in the background and keeps its
# status. A `wait "$child"` interrupted by a trapped signal can lose that status (bash
# 5.2 then reports -1 for the run, seen after scancel); a foreground sleep only defers
# the trap by at most 0.2 s.
while kill -0 "$child" 2>/dev/null; do
    sleep 0.2
done
wait "$child"
code=$?

case $code in
0)
    note "run finished"
    exit 0
    ;;
75)
    if [ "$near_limit" = 1 ]; then
        note "checkpointed before the time limit; requeueing"
        # the requeue ends this task at once: nothing may follow it
        scontrol requeue "$SLURM_JOB_ID" && exit 0
        note "scontrol requeue failed; submit the sweep again to resume from the checkpoint"
    else
        note "checkpointed and stopped by a signal; submit the sweep again to resume"
    fi
    exit 75
    ;;
74)
    # a storage fault (the disk full or failing), not an error of the run: its
    # checkpoints are intact and no failure is recorded, so collect leaves it pending
    note "storage fault (status 74, the cause is above); the run's checkpoints are kept: free space and submit the sweep again"
    exit 74
    ;;
*)
    note "run exited with status $code"
    {
        echo "slurm task ${SLURM_ARRAY_JOB_ID}_${SLURM_ARRAY_TASK_ID} (job $SLURM_JOB_ID) on $(hostname): rubble run exited with status $code; end of $log:"
        tail -n 15 "$log"
    } > "$run_dir/)SH"
      << kTaskFailureFile << R"SH(.tmp" && mv "$run_dir/)SH" << kTaskFailureFile
      << R"SH(.tmp" "$run_dir/)SH" << kTaskFailureFile << R"SH("
    exit "$code"
    ;;
esac
)SH";
    return o.str();
}

int submit_slurm(const SlurmSubmitOptions& o) {
    const SweepPlan plan = load_sweep(o.spec_path); // validated before anything is written
    const std::string runs_dir = resolve_runs_dir(o.db_path, o.runs_dir);
    const std::string sweep_dir =
        (fs::path(runs_dir).parent_path() / "sweeps" / safe_name(plan.name)).string();
    SlurmScriptSettings ss;
    ss.sweep = plan.name;
    ss.sweep_dir = sweep_dir;
    ss.packings_dir = runs_dir + "/packings";
    ss.rubble_binary = o.rubble_binary;
    ss.partition = o.partition;
    ss.time_limit = o.time_limit;
    ss.cpus_per_task = o.cpus_per_task;
    ss.max_parallel = o.max_parallel;
    ss.signal_seconds = o.signal_seconds;
    ss.extra = o.extra;
    { // the settings are checked before the database or a directory is touched
        SlurmTask probe{"", "/", ""};
        (void)slurm_script(ss, {probe});
    }

    Database db(o.db_path);
    db.add_sweep(plan.name, plan.spec.dump(), planned_runs(plan, runs_dir));
    const CollectReport rep = collect_results(db, {plan.name}, "collect:" + host_name());
    for (const auto& p : rep.problems)
        std::fprintf(stderr, "rubble: collect: %s\n", p.c_str());
    if (!o.quiet && (rep.collected > 0 || rep.failed > 0))
        std::printf("sweep %s: collected %d result(s), %d failure(s) from run directories\n",
                    plan.name.c_str(), rep.collected, rep.failed);

    const std::set<std::string> active =
        o.dry_run ? std::set<std::string>{} : active_run_dirs(o, db, plan.name, sweep_dir);
    std::map<std::string, std::string> labels;
    for (const auto& r : plan.runs)
        labels[r.run_id] = point_text(r.point);
    std::vector<SlurmTask> tasks;
    int done = 0, held = 0, unreadable = 0;
    for (const RunStatus& r : db.sweep_status(plan.name).runs) {
        if (r.status == "done") {
            ++done;
            continue;
        }
        const std::string result_path = r.run_dir + "/result.json";
        if (fs::exists(result_path)) {
            // a completed result collect could not take (reported above) is not run again
            try {
                if (nlohmann::json::parse(read_file(result_path)).value("status", "") ==
                    "completed") {
                    ++unreadable;
                    continue;
                }
            } catch (const std::exception&) {
                ++unreadable;
                continue;
            }
        }
        if (active.count(r.run_dir)) {
            ++held;
            continue;
        }
        tasks.push_back({r.run_id, r.run_dir, labels[r.run_id]});
    }
    if (!o.quiet && held > 0)
        std::printf(
            "sweep %s: %d run(s) still queued or running in earlier jobs; not submitted again\n",
            plan.name.c_str(), held);
    if (tasks.empty()) {
        if (!o.quiet)
            std::printf("sweep %s: nothing to submit (%d of %zu runs done)\n", plan.name.c_str(),
                        done, plan.runs.size());
        return rep.problems.empty() ? 0 : 1;
    }

    make_dirs(sweep_dir);
    make_dirs(ss.packings_dir);
    std::map<std::string, std::string> scenes; // run id -> resolved scene (its identity)
    for (const auto& r : plan.runs)
        scenes[r.run_id] = to_json(r.scene).dump(2) + "\n";
    std::string runs_list;
    for (const SlurmTask& t : tasks) {
        make_dirs(t.run_dir);
        write_file_atomic(t.run_dir + "/scene.json", scenes.at(t.run_id));
        fs::remove(t.run_dir + "/" + kTaskFailureFile);
        runs_list += t.run_dir + "\n";
    }
    const std::string script = slurm_script(ss, tasks);
    const std::string pending_path =
        sweep_dir + "/submit-" + std::to_string(::getpid()) + ".sbatch";
    write_file_atomic(pending_path, script);
    if (o.dry_run) {
        const std::string path = sweep_dir + "/dry-run.sbatch";
        fs::rename(pending_path, path);
        if (!o.quiet)
            std::printf("sweep %s: %zu run(s) to submit; script written to %s (not submitted)\n",
                        plan.name.c_str(), tasks.size(), path.c_str());
        return 0;
    }
    const Captured sb = run_command({o.sbatch, "--parsable", pending_path});
    if (sb.status != 0)
        throw std::runtime_error("sbatch (" + o.sbatch + ") exited with status " +
                                 std::to_string(sb.status) + ": " + first_line(sb.err + sb.out) +
                                 "; the script is " + pending_path + "; nothing was submitted");
    const std::string job = parse_sbatch_job_id(sb.out);
    const std::string script_path = sweep_dir + "/job-" + job + ".sbatch";
    // The task -> run list first: a later submit reads it to hold back active tasks.
    write_file_atomic(sweep_dir + "/job-" + job + ".runs", runs_list);
    fs::rename(pending_path, script_path);
    db.record_job(plan.name, "slurm", job);
    if (!o.quiet) {
        std::printf("sweep %s: submitted %zu run(s) as Slurm job array %s (%d of %zu runs done)\n",
                    plan.name.c_str(), tasks.size(), job.c_str(), done, plan.runs.size());
        std::printf(
            "  script %s\n  output %s/slurm-%s_<task>.out, each run's log in <run dir>/run.log\n"
            "  watch: squeue -j %s; collect: rubble sweep collect --db %s\n",
            script_path.c_str(), sweep_dir.c_str(), job.c_str(), job.c_str(), o.db_path.c_str());
    }
    return rep.problems.empty() ? 0 : 1;
}

} // namespace rubble
