#pragma once
/// Results people can look at: `rubble report` (figures and tables of the sweeps of a
/// database, index.html) and `rubble render` (cross-sections and displacement fields of
/// one run from its snapshots). The data are gathered here in C++ (through rubble::Database, never SQL)
/// and written as JSON; the Python scripts tools/plot_report.py and tools/plot_render.py
/// (matplotlib, numpy, h5py from Debian) only draw PNGs from it.

#include <CLI/CLI.hpp>
#include <nlohmann/json.hpp>

#include <functional>
#include <string>
#include <vector>

namespace rubble {

class Database;

/// What `rubble report` reads and writes.
struct ReportOptions {
    std::string db_path; ///< results database
    std::string sweep;   ///< one sweep; empty = every sweep of the database
    std::string out_dir; ///< figures, CSV, report.json, index.html
};

/// The data of the report of the sweeps (figure names, runs with their holds, results and
/// replicate (seed, point), the statistics over each point's replicates (the rows of
/// critical_spin_stats), the ellipticity table and, with homogeneous runs, the analytic
/// Drucker-Prager curve), as written to report.json.
nlohmann::json report_data(const Database& db, const std::vector<std::string>& sweeps);

/// The ellipticity at critical spin of one sweep as CSV: one row per (shell, interface,
/// core) cohesion, one column per core radius; empty where no finished run.
std::string eps_table_csv(const nlohmann::json& sweep_data);

/// Writes the report: <sweep>_*.png, <sweep>_critical_spins.csv, <sweep>_eps_at_critical.csv,
/// <sweep>_critical_spin_stats.csv, report.json and index.html. Returns the files written (relative to out_dir).
std::vector<std::string> write_report(const ReportOptions& o);

/// What `rubble render` reads and writes.
struct RenderOptions {
    std::string run_dir; ///< a finished run (result.json, snapshots/)
    std::string out_dir; ///< PNGs and render.json
};

/// Writes the shape renders of a run: section_critical.png, section_end.png,
/// displacement.png (the hold before failure) and, when the run went on past it,
/// displacement_end.png (the last hold): the non-rigid displacement since the start of the
/// spin-up (docs/model.md 9.1), its radial and tangential parts, the surface layer marked;
/// the start is the failure-pattern reference of the newest checkpoint that holds one, else
/// the initial snapshot. displacement.json gives the summaries of each displacement field
/// as the hold record's columns. Returns the files written (relative to out_dir).
std::vector<std::string> write_render(const RenderOptions& o);

/// The path of tools/<name>: $RUBBLE_TOOLS_DIR, then <binary>/../tools, then the source
/// tree the binary was built from. Throws naming the places looked in.
std::string find_tool(const std::string& name);

/// Runs python3 ($RUBBLE_PYTHON, else the first on the PATH or /usr/bin/python3 that has
/// matplotlib, numpy and h5py) on a script; throws if python3 is missing
/// or the script fails (it prints which modules are missing, with their Debian packages).
void run_python(const std::string& script, const std::vector<std::string>& args);

/// Adds `report` and `render` to the command line.
void register_report_commands(
    CLI::App& app, const std::function<void(const CLI::App*, std::function<int()>)>& add);

} // namespace rubble
