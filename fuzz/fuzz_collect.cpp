// Fuzz target: a run directory as `rubble sweep collect` reads it (read_run_directory:
// result.json, and for a completed run holds.csv, read strictly and checked against each
// other), then a completed run recorded in a database as collect records it (finish_run).
//
// Framing of one input: the bytes up to the first line that is exactly
// "--- holds.csv ---" are result.json, the bytes after that line holds.csv; an input
// without that line has no holds.csv. The run directory is of run kRunId.

#include "db/database.hpp"
#include "fuzz/fuzz.hpp"
#include "pipeline/study/collect.hpp"

#include <exception>
#include <filesystem>

namespace {

constexpr const char* kRunId = "00000000fuzz0000";
constexpr std::string_view kSeparator = "\n--- holds.csv ---\n";

rubble::Database& database() {
    static rubble::Database db = [] {
        rubble::Database d(":memory:");
        rubble::PlannedRun r;
        r.run_id = kRunId;
        r.scene_json = "{}";
        r.run_dir = rubble::fuzz::scratch_dir() + "/run";
        d.add_sweep("fuzz", "{}", {r});
        return d;
    }();
    return db;
}

} // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
    const std::string dir = rubble::fuzz::scratch_dir() + "/run";
    std::filesystem::create_directories(dir);
    const std::string_view in = rubble::fuzz::text(data, size);
    const auto cut = in.find(kSeparator);
    rubble::fuzz::write_bytes(dir + "/result.json", in.substr(0, cut));
    if (cut == std::string_view::npos)
        std::filesystem::remove(dir + "/holds.csv");
    else
        rubble::fuzz::write_bytes(dir + "/holds.csv", in.substr(cut + kSeparator.size()));
    try {
        const rubble::RunDirectory o = rubble::read_run_directory(dir, kRunId);
        if (o.kind == rubble::RunDirectory::Kind::Completed)
            database().finish_run(kRunId, "fuzz", o.result, o.holds);
    } catch (const std::exception& e) {
        rubble::fuzz::expected(e);
        // a problem collect reports, naming the file and the field
    }
    return 0;
}
