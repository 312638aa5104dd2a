#pragma once
/// `rubble sweep submit` and `rubble sweep collect` (pipeline/cli/commands_slurm.cpp).

#include "db/database.hpp"

#include <CLI/CLI.hpp>

#include <functional>
#include <string>

namespace rubble {

/// Adds `submit` and `collect` to the `sweep` subcommand; `bind` attaches each leaf's action.
void register_slurm_commands(
    CLI::App* sweep, const std::function<void(const CLI::App*, std::function<int()>)>& bind);

/// Collects the finished run directories of the sweeps of a database (all if `sweep` is
/// empty) and prints one line of what was taken; returns the number of problems found.
int collect_and_report(const std::string& db_path, const std::string& sweep, bool quiet);

/// "  batch jobs: slurm 12, 15 (watch: squeue -j 12,15)\n" for the jobs recorded for a
/// sweep, "" if none.
std::string batch_jobs_text(const Database& db, const std::string& sweep);

} // namespace rubble
