#pragma once
/// Subcommands of the `rubble` command line.

#include <CLI/CLI.hpp>

namespace rubble {

/// Adds every subcommand to the app.
void register_commands(CLI::App& app);
/// Runs the subcommand that was parsed; returns the process exit code.
int run_selected(const CLI::App& app);

}  // namespace rubble
