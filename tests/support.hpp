#pragma once
/// Test support shared by the test files: the OpenMP thread count for a scope, a fresh
/// directory for one test, the packing cache the tests of one build share, the small scene
/// of the run tests, and a CSV line's cells.

#include "pipeline/scene/scene.hpp"

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>
#include <omp.h>
#include <unistd.h>

#include <filesystem>
#include <fstream>
#include <iterator>
#include <string>
#include <vector>

namespace rubble::test {

/// Sets the OpenMP thread count for the scope, restoring it afterwards.
struct Threads {
    int saved = omp_get_max_threads();
    explicit Threads(int n) { omp_set_num_threads(n); }
    ~Threads() { omp_set_num_threads(saved); }
};

/// One thread for the scope: small systems, where thread barriers would dominate.
struct OneThread : Threads {
    OneThread() : Threads(1) {}
};

/// A fresh, empty directory for one test, named after its suite, its name and the process:
/// removed at the end unless the test failed (then it is kept to be looked at).
struct TempDir {
    std::filesystem::path dir;
    TempDir() {
        const auto* info = ::testing::UnitTest::GetInstance()->current_test_info();
        dir = std::filesystem::path(::testing::TempDir()) /
              (std::string("rubble_") + info->test_suite_name() + "_" + info->name() + "_" +
               std::to_string(::getpid()));
        std::filesystem::remove_all(dir);
        std::filesystem::create_directories(dir);
    }
    ~TempDir() {
        if (!::testing::Test::HasFailure()) std::filesystem::remove_all(dir);
    }
    TempDir(const TempDir&) = delete;
    TempDir& operator=(const TempDir&) = delete;
    std::string file(const std::string& name) const { return (dir / name).string(); }
};

/// The small scene of the run, restart and spin-up tests: 300 grains, a short preparation,
/// started close to its critical spin with a coarse increment, so that a run is seconds.
inline constexpr const char* kSmallScene = R"({
  "particles": 300,
  "spinup": {"omega0": 1.16, "hold_time": 0.5, "d_omega": 0.02},
  "preparation": {"collapse_time": 6, "compaction_time": 2, "relax_time": 1}
})";

inline Scene small_scene() { return parse_scene(nlohmann::json::parse(kSmallScene)); }

/// The packing cache the tests of this build share (prepared once, then read).
inline std::string shared_packings() {
    return std::string(RUBBLE_BINARY) + "-test-packings";
}

/// The cells of one CSV line as RFC 4180 writes them (rubble's CSV does): a cell in double
/// quotes may hold commas, and "" in it is one quote.
inline std::vector<std::string> csv_cells(const std::string& line) {
    std::vector<std::string> out(1);
    bool quoted = false;
    for (std::size_t i = 0; i < line.size(); ++i) {
        const char c = line[i];
        if (quoted) {
            if (c == '"' && i + 1 < line.size() && line[i + 1] == '"') {
                out.back() += '"';
                ++i;
            } else if (c == '"') {
                quoted = false;
            } else {
                out.back() += c;
            }
        } else if (c == '"') {
            quoted = true;
        } else if (c == ',') {
            out.emplace_back();
        } else {
            out.back() += c;
        }
    }
    return out;
}

/// The bytes of a file (empty when it cannot be read).
inline std::string file_bytes(const std::string& path) {
    std::ifstream in(path, std::ios::binary);
    return std::string(std::istreambuf_iterator<char>(in), {});
}

/// Writes bytes to path (created or truncated).
inline void put_file_bytes(const std::string& path, const std::string& bytes) {
    std::ofstream out(path, std::ios::binary | std::ios::trunc);
    out.write(bytes.data(), std::streamsize(bytes.size()));
}

} // namespace rubble::test
