#pragma once
/// `rubble sweep submit --slurm`: a sweep handed to Slurm as a job array, one array task
/// per unfinished run. Tasks never open the database (SQLite's locks are unreliable on
/// shared filesystems): each writes its run directory, and collect_results records it.

#include <cstdint>
#include <optional>
#include <string>
#include <vector>

namespace rubble {

/// Settings of `rubble sweep submit --slurm`.
struct SlurmSubmitOptions {
    std::string spec_path;          ///< sweep spec file
    std::string db_path;            ///< results database (read and written here only)
    std::string runs_dir;           ///< run directories; empty = <db dir>/runs
    std::string partition;          ///< --partition; empty = the cluster's default
    std::string time_limit;         ///< --time of each task (Slurm syntax); empty = default
    int cpus_per_task = 1;          ///< --cpus-per-task, also the run's threads
    int max_parallel = 0;           ///< array throttle %K; 0 = none
    int signal_seconds = 300;       ///< USR1 this long before the time limit [s]
    std::vector<std::string> extra; ///< further sbatch options, one #SBATCH line each
    std::string sbatch = "sbatch";  ///< sbatch command (RUBBLE_SBATCH overrides the default)
    std::string squeue = "squeue";  ///< squeue command (RUBBLE_SQUEUE overrides the default)
    std::string rubble_binary;      ///< the executable the tasks run (visible on the nodes)
    bool dry_run = false;           ///< write the script, submit nothing
    bool quiet = false;             ///< no progress lines
};

/// One array task of a script: a run and its directory.
struct SlurmTask {
    std::string run_id;  ///< the run
    std::string run_dir; ///< absolute run directory (scene.json, checkpoints, result.json)
    std::string label;   ///< the sweep point, for the reader of the script
};

/// What goes into a script besides its tasks.
struct SlurmScriptSettings {
    std::string sweep;              ///< sweep name
    std::string sweep_dir;          ///< where the script and the Slurm output files live
    std::string packings_dir;       ///< the packing cache of the runs
    std::string rubble_binary;      ///< executable
    std::string partition;          ///< may be empty
    std::string time_limit;         ///< may be empty
    int cpus_per_task = 1;          ///< CPUs and threads of a task
    int max_parallel = 0;           ///< 0 = no throttle
    int signal_seconds = 300;       ///< USR1 before the time limit [s]
    std::vector<std::string> extra; ///< further #SBATCH options
};

/// A Slurm time limit (minutes, M:S, H:M:S, D-H, D-H:M, D-H:M:S) in seconds; nullopt if
/// the text is not one.
std::optional<std::int64_t> slurm_time_seconds(const std::string& text);

/// The batch script of a job array over the tasks (task k runs tasks[k]). Throws
/// std::invalid_argument naming the setting for values sbatch would misread.
std::string slurm_script(const SlurmScriptSettings& s, const std::vector<SlurmTask>& tasks);

/// The job id in sbatch --parsable output ("123" or "123;cluster"); throws if there is none.
std::string parse_sbatch_job_id(const std::string& output);

/// Collects finished run directories, writes the script for the runs still unfinished
/// (not done, no completed result, no array task of an earlier job queued or running),
/// submits it and records the job. Returns the exit status (0 also when nothing is left).
int submit_slurm(const SlurmSubmitOptions& o);

} // namespace rubble
