// Fuzz target: `rubble query --sql`: the statement given to Database::query (the read-only
// guard, a read-only connection to a database file holding one sweep with a result and
// its holds), then the rows in each of the command's formats.

#include "db/database.hpp"
#include "fuzz/fuzz.hpp"
#include "pipeline/report/table.hpp"

#include <exception>

namespace {

const rubble::Database& database() {
    static rubble::Database db = [] {
        rubble::Database d(rubble::fuzz::scratch_dir() + "/query.db");
        rubble::PlannedRun r;
        r.run_id = "00000000fuzz0000";
        r.scene_json = R"({"particles":10,"core_radius":0.5})";
        r.run_dir = rubble::fuzz::scratch_dir() + "/run";
        r.core_radius = 0.5;
        r.particles = 10;
        r.point_json = R"({"core_radius":0.5})";
        d.add_sweep("fuzz", R"({"name":"fuzz"})", {r});
        const nlohmann::json result = {
            {"run_id", r.run_id},      {"status", "completed"}, {"failed", true},
            {"failure_mode", "lag"},   {"critical_spin", 0.5},  {"critical_hold", 1},
            {"eps_at_critical", 0.01}, {"failure_hold", 2},     {"holds", 3},
            {"state_digest", "00"},    {"model_version", "0"},  {"final_mass_fraction", 0.9}};
        std::vector<rubble::HoldRecord> holds(3);
        for (int h = 0; h < 3; ++h) {
            holds[h].hold = h;
            holds[h].measured_spin = 0.25 * h;
        }
        d.finish_run(r.run_id, "fuzz", result, holds);
        return d;
    }();
    return db;
}

} // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
    try {
        // the command line's limits but the time: a statement is stopped at a tenth of the
        // fuzzer's one-second timeout (the limit is what is tested, not its value; at a
        // quarter, an endless WITH RECURSIVE took 0.26 s alone and over 1 s beside two
        // other jobs on two cores)
        // The same for the longest value: 1 MB instead of 16 (zeroblob(15000000) is 0.35 s
        // of the command in release, 90 MB of table, and 4.2 s under the sanitizers).
        rubble::QueryLimits limits;
        limits.seconds = 0.1;
        limits.value_bytes = 1 << 20;
        const rubble::QueryResult res =
            database().query(std::string(rubble::fuzz::text(data, size)), limits);
        std::size_t chars = 0;
        for (const char* format : {"table", "csv", "json"})
            chars += rubble::format_result(res, format).size();
        volatile std::size_t sink = chars;
        (void)sink;
    } catch (const std::exception& e) {
        rubble::fuzz::expected(e);
        // a refused or failing statement: DatabaseError naming the database and the cause
    }
    return 0;
}
