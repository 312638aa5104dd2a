#pragma once
/// The local sweep runner: runs of a sweep claimed from the database under leases and
/// executed, each in its own `rubble run` worker process, a few at a time.

#include "db/database.hpp"
#include "pipeline/study/sweep.hpp"

#include <string>
#include <vector>

namespace rubble {

/// Settings of `rubble sweep run`.
struct RunnerOptions {
    /// Sweep spec files, run as one queue: runs are claimed from the first sweep that has
    /// one left, so a worker freed by the end of one sweep starts on the next at once.
    std::vector<std::string> spec_paths;
    std::string db_path;          ///< results database
    std::string runs_dir;         ///< run directories; empty = <db dir>/runs
    int jobs = 1;                 ///< worker processes at once
    int threads = 0;              ///< OpenMP threads per worker; 0 = cores / jobs
    double lease_seconds = 60.0;  ///< lease of a claimed run; heartbeats every lease / 6
    int max_attempts = 3;         ///< a run that fails this often stays failed
    std::string rubble_binary;    ///< the executable to start workers with
    bool quiet = false;           ///< no progress lines
    /// A sweep recorded with another spec (say, one that now asks for replicates) takes
    /// the new one: its links are replaced, results of runs it still lists are kept.
    bool replace = false;
};

/// The run directories' parent: runs_dir made absolute, or <db dir>/runs if empty.
std::string resolve_runs_dir(const std::string& db_path, const std::string& runs_dir);
/// The sweep's runs as the database records them, each in runs_dir/<run_id>.
std::vector<PlannedRun> planned_runs(const SweepPlan& plan, const std::string& runs_dir);

/// Runs every unfinished run of the sweeps, as one queue in the order given; returns the
/// exit status: 0 all done; 1 some runs failed (engine errors, each counted as an attempt;
/// the advice names the --max-attempts that retries them); 74 stopped by a storage fault
/// (the runs directory or the database full: no run is failed or left under a lease, no
/// result is lost; free space and run again); 75 stopped by a signal with the runs
/// checkpointed, or runs given back because a signal killed their workers (not counted as
/// attempts, not started again by this runner; run again to resume them). A database lock
/// held past the busy timeout is waited for. Every spec is loaded and validated before
/// anything is written.
int run_sweep(const RunnerOptions& o);

}  // namespace rubble
