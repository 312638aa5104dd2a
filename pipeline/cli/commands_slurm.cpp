#include "pipeline/cli/commands_slurm.hpp"

#include "db/database.hpp"
#include "pipeline/io/files.hpp"
#include "pipeline/study/collect.hpp"
#include "pipeline/study/slurm.hpp"


#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <stdexcept>

namespace rubble {

int collect_and_report(const std::string& db_path, const std::string& sweep, bool quiet) {
    if (!std::filesystem::exists(db_path))
        throw std::invalid_argument("--db: no database at " + db_path);
    Database db(db_path);
    if (!sweep.empty() && !db.sweep_spec(sweep))
        throw std::invalid_argument("--sweep: no sweep '" + sweep + "' in " + db_path);
    const CollectReport rep = collect_results(
        db, sweep.empty() ? std::vector<std::string>{} : std::vector<std::string>{sweep},
        "collect:" + host_name());
    for (const auto& p : rep.problems)
        std::fprintf(stderr, "rubble: collect: %s\n", p.c_str());
    if (!quiet)
        std::printf(
            "collect: %d result(s) recorded, %d failure(s) recorded, %d run(s) unfinished%s\n",
            rep.collected, rep.failed, rep.unfinished,
            rep.problems.empty()
                ? ""
                : (", " + std::to_string(rep.problems.size()) + " unreadable (see above)").c_str());
    return int(rep.problems.size());
}

std::string batch_jobs_text(const Database& db, const std::string& sweep) {
    std::string quoted;
    for (char c : sweep)
        quoted += c == '\'' ? std::string("''") : std::string(1, c);
    const QueryResult jobs = db.query("SELECT scheduler, job_id FROM jobs WHERE sweep = '" +
                                      quoted + "' ORDER BY scheduler, id");
    std::string text, ids, scheduler;
    for (const auto& row : jobs.rows) {
        const std::string sch = row.at(0).get<std::string>(), id = row.at(1).get<std::string>();
        if (sch != scheduler) {
            text += (scheduler.empty() ? "" : "; ") + sch + " ";
            scheduler = sch;
        } else {
            text += ", ";
        }
        text += id;
        if (sch == "slurm")
            ids += (ids.empty() ? "" : ",") + id;
    }
    if (text.empty())
        return "";
    return "  batch jobs: " + text + (ids.empty() ? "" : " (watch: squeue -j " + ids + ")") + "\n";
}

void register_slurm_commands(
    CLI::App* sw, const std::function<void(const CLI::App*, std::function<int()>)>& bind) {
    static SlurmSubmitOptions so;
    static bool slurm = false;
    auto* sub =
        sw->add_subcommand("submit", "hand the unfinished runs of a sweep to a batch scheduler "
                                     "(a Slurm job array); see README, Clusters");
    sub->add_option("spec", so.spec_path, "sweep spec file")->required();
    sub->add_option("--db", so.db_path, "results database (SQLite; the tasks never open it)")
        ->required();
    sub->add_flag("--slurm", slurm, "submit to Slurm with sbatch (the one scheduler so far)");
    sub->add_option("--runs-dir", so.runs_dir,
                    "run directories, on a filesystem the nodes share "
                    "(default: <db dir>/runs)");
    sub->add_option("--partition", so.partition, "Slurm partition (default: the cluster's)");
    sub->add_option("--time", so.time_limit, "time limit of each task (minutes, H:M:S, D-H:M:S)");
    sub->add_option("--cpus-per-task", so.cpus_per_task, "CPUs of a task, and its run's threads")
        ->capture_default_str();
    sub->add_option("--max-parallel", so.max_parallel, "array tasks running at once (0: no limit)")
        ->capture_default_str();
    sub->add_option("--signal-seconds", so.signal_seconds,
                    "USR1 this long before the time limit: checkpoint and requeue [s]")
        ->capture_default_str();
    sub->add_option("--sbatch-option", so.extra,
                    "another #SBATCH line, e.g. --account=proj (repeatable)");
    sub->add_option("--sbatch", so.sbatch, "sbatch command (default: $RUBBLE_SBATCH or sbatch)");
    sub->add_option("--squeue", so.squeue, "squeue command (default: $RUBBLE_SQUEUE or squeue)");
    sub->add_flag("--dry-run", so.dry_run, "write the script (dry-run.sbatch), submit nothing");
    sub->add_flag("--quiet", so.quiet, "no progress lines");
    bind(sub, [sub] {
        if (!slurm)
            throw std::invalid_argument("--slurm: name the scheduler (only Slurm is supported)");
        if (sub->count("--sbatch") == 0)
            if (const char* e = std::getenv("RUBBLE_SBATCH"); e && *e)
                so.sbatch = e;
        if (sub->count("--squeue") == 0)
            if (const char* e = std::getenv("RUBBLE_SQUEUE"); e && *e)
                so.squeue = e;
        so.rubble_binary = std::filesystem::canonical("/proc/self/exe").string();
        return submit_slurm(so);
    });

    static std::string c_db, c_sweep;
    static bool c_quiet = false;
    auto* col = sw->add_subcommand("collect", "record the results finished run directories hold "
                                              "(batch tasks never write the database)");
    col->add_option("--db", c_db, "results database")->required();
    col->add_option("--sweep", c_sweep, "one sweep (default: all)");
    col->add_flag("--quiet", c_quiet, "no summary line");
    bind(col, [] { return collect_and_report(c_db, c_sweep, c_quiet) == 0 ? 0 : 1; });
}

} // namespace rubble
