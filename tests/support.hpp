#pragma once
/// Test support shared by the test files: the OpenMP thread count for a scope, the packing
/// cache the tests of one build share, and a CSV line's cells.

#include <omp.h>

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

} // namespace rubble::test
