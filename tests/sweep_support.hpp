#pragma once
/// What the integration tests of sweeps share: small fast scenes, a temporary directory per
/// test, sweep specs and runner command lines, and the runs table as the database holds it.

#include "db/database.hpp"
#include "pipeline/io/files.hpp"
#include "pipeline/study/sweep.hpp"
#include "tests/process.hpp"
#include "tests/support.hpp"

#include <gtest/gtest.h>
#include <sqlite3.h>
#include <nlohmann/json.hpp>

#include <cstdint>
#include <filesystem>
#include <fstream>
#include <map>
#include <sstream>
#include <string>
#include <vector>

namespace rubble::test {

namespace fs = std::filesystem;
using nlohmann::json;

inline const std::string kBinary = RUBBLE_BINARY;

/// 200 grains, a short preparation (about a second), spin-up from 1.2 in steps of 0.03:
/// fails at hold 1 and stops after hold 2 (a fraction of a second per run).
inline const json kFastBase = json::parse(R"({
    "particles": 200,
    "cohesion": {"shell": 0.1, "interface": 0.05, "core": 0.01},
    "spinup": {"omega0": 1.2, "d_omega": 0.03, "hold_time": 0.4},
    "stop": {"holds_after_failure": 1},
    "preparation": {"collapse_time": 5, "compaction_time": 1.5, "relax_time": 0.5}
})");

/// The same from spin 0.9: about 10 holds, two seconds a run (long enough to be killed in).
inline json longer_base() {
    json b = kFastBase;
    b["spinup"]["omega0"] = 0.9;
    return b;
}

inline std::size_t occurrences(const std::string& text, const std::string& what) {
    std::size_t n = 0;
    for (std::size_t p = text.find(what); p != std::string::npos; p = text.find(what, p + what.size())) ++n;
    return n;
}

inline std::size_t line_count(const std::string& path) { return occurrences(read_text(path), "\n"); }

/// A sweep spec written to a file.
inline std::string write_spec(const TempDir& tmp, const std::string& name, const json& base, const json& grid,
                       const json& zip = nullptr) {
    json spec{{"name", name}, {"base", base}, {"grid", grid}};
    if (!zip.is_null()) spec["zip"] = zip;
    const std::string path = tmp.file(name + ".json");
    std::ofstream(path) << spec.dump(2) << "\n";
    return path;
}

inline std::vector<std::string> sweep_run_args(const std::string& spec, const std::string& db,
                                        std::vector<std::string> more = {}) {
    std::vector<std::string> a{kBinary, "sweep", "run", spec, "--db", db, "--jobs", "1", "--threads", "1"};
    a.insert(a.end(), more.begin(), more.end());
    return a;
}

inline std::vector<std::string> run_ids(const std::string& spec) {
    std::vector<std::string> out;
    for (const auto& r : load_sweep(spec).runs) out.push_back(r.run_id);
    return out;
}

/// Lines "start <id> (attempt k)" of a runner's output, as ids.
inline std::vector<std::string> started(const std::string& runner_out) {
    std::vector<std::string> ids;
    std::istringstream in(runner_out);
    std::string line;
    while (std::getline(in, line))
        if (line.rfind("start ", 0) == 0) ids.push_back(line.substr(6, line.find(' ', 6) - 6));
    return ids;
}

/// How many `rubble run` processes started on the run (each prints "run <id>: N ...").
inline std::size_t worker_starts(const std::string& run_dir, const std::string& id) {
    return occurrences(read_text(run_dir + "/run.log"), "run " + id + ": N ");
}

/// One run's row of the runs table joined with its result.
struct RunRow {
    std::string status;
    int attempts = 0;
    std::string error, finished_by, run_dir;
    int results = 0;            ///< rows in results
    json critical_spin, state_digest, steps, critical_hold, recorded;
};

inline std::map<std::string, RunRow> runs_table(const std::string& db_path) {
    Database db(db_path);
    const QueryResult q = db.query(
        "SELECT r.run_id, r.status, r.attempts, coalesce(r.error, ''), coalesce(r.finished_by, ''), "
        "r.run_dir, (SELECT count(*) FROM results AS x WHERE x.run_id = r.run_id), s.critical_spin, "
        "s.state_digest, s.steps, s.critical_hold, s.recorded "
        "FROM runs AS r LEFT JOIN results AS s ON s.run_id = r.run_id ORDER BY r.run_id");
    std::map<std::string, RunRow> out;
    for (const auto& row : q.rows) {
        RunRow r;
        r.status = row[1].get<std::string>();
        r.attempts = row[2].get<int>();
        r.error = row[3].get<std::string>();
        r.finished_by = row[4].get<std::string>();
        r.run_dir = row[5].get<std::string>();
        r.results = row[6].get<int>();
        r.critical_spin = row[7];
        r.state_digest = row[8];
        r.steps = row[9];
        r.critical_hold = row[10];
        r.recorded = row[11];
        out[row[0].get<std::string>()] = r;
    }
    return out;
}

inline std::int64_t scalar(const std::string& db_path, const std::string& sql) {
    Database db(db_path);
    return db.query(sql).rows.at(0).at(0).get<std::int64_t>();
}

/// Every result and hold of a database, one line each, for comparing two sweeps.
inline std::string results_text(const std::string& db_path) {
    const Database db(db_path, Database::ReadOnly{});
    std::string out;
    for (const char* sql :
         {"SELECT run_id, runs.status, state_digest, critical_spin, critical_hold, eps_at_critical, "
          "failure_hold, steps FROM runs JOIN results USING (run_id) ORDER BY run_id",
          "SELECT run_id, hold, time, imposed_spin, measured_spin, a1, a2, a3, eps, mass_fraction, "
          "fragments, kinetic, elastic, gravitational, max_overlap, contacts FROM holds ORDER BY "
          "run_id, hold"})
        for (const auto& row : db.query(sql).rows) {
            for (const auto& v : row) out += v.dump() + " ";
            out += "\n";
        }
    return out;
}

/// The file's PRAGMA integrity_check ("ok" when intact), read only, whatever its schema
/// version: a disk that filled while the file was being made leaves one at version 0,
/// which rubble's readers refuse (a writing command makes its schema once there is room).
inline std::string integrity(const std::string& db_path) {
    sqlite3* c = nullptr;
    if (sqlite3_open_v2(db_path.c_str(), &c, SQLITE_OPEN_READONLY, nullptr) != SQLITE_OK) {
        const std::string why = c ? sqlite3_errmsg(c) : "out of memory";
        sqlite3_close(c);
        return "cannot open: " + why;
    }
    std::string out;
    sqlite3_stmt* st = nullptr;
    if (sqlite3_prepare_v2(c, "PRAGMA integrity_check", -1, &st, nullptr) == SQLITE_OK &&
        sqlite3_step(st) == SQLITE_ROW)
        out = reinterpret_cast<const char*>(sqlite3_column_text(st, 0));
    else
        out = std::string("cannot check: ") + sqlite3_errmsg(c);
    sqlite3_finalize(st);
    sqlite3_close(c);
    return out;
}

} // namespace rubble::test
