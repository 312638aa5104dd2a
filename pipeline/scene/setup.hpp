#pragma once
/// Building simulations from a few settings: shared by the command line, the tests
/// and the benchmarks.

#include "engine/calibration.hpp"
#include "engine/grains.hpp"
#include "engine/simulation.hpp"

#include <cstdint>
#include <memory>

namespace rubble {

/// The Verlet skin of a run: adaptive (Simulation::skin_min, skin_max) from 0.05 to 0.5
/// mean radii, starting thin. The skin changes no result, only the cost
/// (bench/RESULTS.md, "Adaptive skin").
void set_run_skin(Simulation& sim, double mean_radius);

/// A dense self-gravitating ball of n grains on a lattice (lattice_ball), with the given
/// contact settings and direct gravity (or none); the skin of a run (set_run_skin).
std::unique_ptr<Simulation> make_ball(std::size_t n, std::uint64_t seed, const ContactSettings& cs,
                                      bool with_gravity, double gap = 0.002);

}  // namespace rubble
