#pragma once
/// Support for the tests that run scenes in process (integration_run, integration_restart):
/// a fresh run directory in the build tree and the options of a quiet run.

#include "pipeline/run/run.hpp"
#include "tests/support.hpp"

#include <filesystem>
#include <string>

namespace rubble::test {

/// A fresh directory for one test in the build tree, `<rubble>-test-runs/<group>/<name>`:
/// removed first if it exists, its parent created; kept afterwards, to be looked at.
inline std::string fresh_run_dir(const std::string& group, const std::string& name) {
    const std::string d = std::string(RUBBLE_BINARY) + "-test-runs/" + group + "/" + name;
    std::filesystem::remove_all(d);
    std::filesystem::create_directories(std::filesystem::path(d).parent_path());
    return d;
}

/// The options of an in-process run into `out`: one thread, quiet, the packing cache the
/// tests share, no checkpoints on a timer and no signal handlers.
inline RunOptions quiet_run_options(const std::string& out) {
    RunOptions o;
    o.out_dir = out;
    o.packings_dir = shared_packings();
    o.threads = 1;
    o.quiet = true;
    o.checkpoint_minutes = 0.0;
    o.handle_signals = false;
    return o;
}

}  // namespace rubble::test
