#pragma once
/// Results from run directories into the database: for runs executed where the database
/// cannot be written safely (batch tasks on a shared filesystem), each run leaves its
/// result.json and holds.csv in its directory and `rubble sweep collect` records them.

#include "db/database.hpp"

#include <string>
#include <vector>

namespace rubble {

/// A run directory's holds.csv as hold records, read strictly and by the header's names:
/// every column of kHoldColumns named once and no other, as many cells a row, each a whole
/// finite number (a non-negative integer where the column is one), the holds numbered
/// 0, 1, ... without gaps, at least one row. Throws naming the file, the line and the cell.
std::vector<HoldRecord> read_holds_csv(const std::string& path);

/// Checks that a completed result.json is whole and agrees with its holds before it is
/// recorded: the fields the database and the report read are there with their types, its
/// `holds` count is the number of rows, and its critical hold is one of them with that
/// hold's measured spin and ellipticity. Throws naming the file and the field.
void check_result(const nlohmann::json& result, const std::vector<HoldRecord>& holds,
                  const std::string& path);

/// What one collection did.
struct CollectReport {
    int collected = 0;                 ///< completed results recorded (runs now done)
    int failed = 0;                    ///< runs recorded as failed (error result or task failure)
    int unfinished = 0;                ///< runs not done with nothing finished in their directory
    std::vector<std::string> problems; ///< unreadable results, each naming the file and the cause
};

/// Name of the file a batch task leaves in a run directory when the run exited with an
/// error and wrote no result (the task's exit status and the end of run.log).
inline constexpr const char* kTaskFailureFile = "task-failure.txt";

/// What a run directory holds, as collect reads it.
struct RunDirectory {
    enum class Kind {
        Unfinished,  ///< neither result.json nor a task-failure file
        Completed,   ///< a completed result.json, checked against its holds.csv
        Error,       ///< a result.json of an engine error
        TaskFailure, ///< a task-failure file and no result.json
    };
    Kind kind = Kind::Unfinished;
    nlohmann::json result;      ///< result.json (Completed, Error)
    std::vector<HoldRecord> holds; ///< holds.csv (Completed)
    std::string failure;        ///< what failed (Error, TaskFailure)
};

/// Reads a run directory of run `run_id` strictly (result.json of that run, holds.csv by
/// read_holds_csv and check_result); throws naming the file and the field.
RunDirectory read_run_directory(const std::string& run_dir, const std::string& run_id);

/// Records every finished run directory of the sweeps (all sweeps of the database if
/// `sweeps` is empty) that the database does not hold as done yet: a completed result.json
/// becomes its results row and holds (the run done); a result.json of an engine error, or
/// a task-failure file, marks the run failed with its text. A file that cannot be read or
/// belongs to another run is a problem named in the report; the other runs are collected.
CollectReport collect_results(Database& db, const std::vector<std::string>& sweeps,
                              const std::string& collector);

} // namespace rubble
