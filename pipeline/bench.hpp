#pragma once
/// `rubble bench ...`: timing commands whose output carries its own reference.

#include <CLI/CLI.hpp>

#include <functional>
#include <vector>

namespace rubble {

/// The median of v (the mean of the two middle values for an even count; 0 when empty):
/// the figure every bench reports of its repeated timings.
double median(std::vector<double> v);

/// Adds the `bench` subcommands; `bind` attaches each leaf's action.
void register_bench_commands(CLI::App& app,
                             const std::function<void(const CLI::App*, std::function<int()>)>& bind);

/// Adds `bench gravity` (pipeline/bench_gravity.cpp): tree against direct gravity.
void register_gravity_bench(CLI::App* bench,
                            const std::function<void(const CLI::App*, std::function<int()>)>& bind);

/// Adds `bench accuracy` (pipeline/bench_accuracy.cpp): the work-precision benchmark.
void register_accuracy_bench(CLI::App* bench,
                             const std::function<void(const CLI::App*, std::function<int()>)>& bind);

}  // namespace rubble
