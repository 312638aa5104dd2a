#pragma once
/// `rubble bench ...`: timing commands whose output carries its own reference.

#include <CLI/CLI.hpp>

#include <cstdint>
#include <functional>
#include <memory>
#include <string>
#include <vector>

namespace rubble {

struct Scene;
class Simulation;

/// A lattice ball of n equal grains pressed 0.2 % into each other (every grain in contact
/// with its 12 neighbours), in Morton order as setup_run leaves a run's, with the scene's
/// contact law, gravity and cadence, and a run's adaptive skin: `bench step --ball`,
/// `bench scaling` and bench/ab_pair_loop time it.
std::unique_ptr<Simulation> lattice_ball_simulation(const Scene& sc, std::size_t n,
                                                    std::uint64_t seed);

/// Spins the simulation's grains rigidly to 0.8 about the origin and advances `settle`
/// steps; with `quench` > 0 the first half of the settle is cut into that many parts, the
/// grains set back to the rigid spin after each (bench/README.md, `bench scaling --quench`).
void spin_and_settle(Simulation& sim, int settle, int quench = 0);

/// The median of v (the mean of the two middle values for an even count; 0 when empty):
/// the figure every bench reports of its repeated timings.
double median(std::vector<double> v);

/// CPU time of the whole process so far [s] (every thread): the benches' CPU figure.
double process_cpu_seconds();

/// The first line of /proc/loadavg, "unknown" if it cannot be read: printed at a bench's
/// start and end, since other work on the machine skews wall times.
std::string load_average();

/// Adds the `bench` subcommands; `bind` attaches each leaf's action.
void register_bench_commands(CLI::App& app,
                             const std::function<void(const CLI::App*, std::function<int()>)>& bind);

/// Adds `bench gravity` (pipeline/cli/bench_gravity.cpp): tree against direct gravity.
void register_gravity_bench(CLI::App* bench,
                            const std::function<void(const CLI::App*, std::function<int()>)>& bind);

/// Adds `bench accuracy` (pipeline/cli/bench_accuracy.cpp): the work-precision benchmark.
void register_accuracy_bench(CLI::App* bench,
                             const std::function<void(const CLI::App*, std::function<int()>)>& bind);

/// Adds `bench repose` (pipeline/cli/bench_repose.cpp): the angle of repose of a cohesionless
/// heap under uniform gravity, a direct measurement of the contact law's friction angle.
void register_repose_bench(CLI::App* bench,
                           const std::function<void(const CLI::App*, std::function<int()>)>& bind);

}  // namespace rubble
