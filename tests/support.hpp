#pragma once
/// Test support shared by the test files: the OpenMP thread count for a scope, and the
/// packing cache the tests of one build share.

#include <omp.h>

#include <string>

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

} // namespace rubble::test
