#pragma once
/// Building simulations from a few settings: shared by the command line, the tests
/// and the benchmarks.

#include "engine/grains.hpp"
#include "engine/simulation.hpp"

#include <cstdint>
#include <memory>

namespace rubble {

/// Which terms of the contact law are on, and how stiff and damped the contacts are.
struct ContactSettings {
    double overlap = 0.002;         ///< typical central overlap over the mean radius (model.md 3.5)
    double restitution = 0.5;       ///< at the surface escape speed, mean pair
    double mu = 0.5;                ///< sliding friction
    double mu_r = 0.8;              ///< rolling friction
    double eta_r = 0.3;             ///< rolling damping ratio
    double kt_ratio = 2.0 / 7.0;    ///< k_t over the tangent normal stiffness
    bool turning_springs = true;    ///< ContactParams::turning_springs (contact.spring_frame)
    bool repulsive_limit = false;   ///< ContactParams::repulsive_limit (contact.limit_basis)
    double sigma_yy = 0.0;          ///< tensile strength of every contact [stress]
    double steps_per_contact = 30;  ///< time step = Hertz duration / this
};

/// Contact parameters calibrated to the particles of s (stiffness by overlap, dashpot
/// by restitution at the escape speed of the body of radius 1).
ContactParams calibrated_contact(const State& s, const ContactSettings& cs);

/// Time step for these contact parameters: Hertz duration of the smallest pair at the
/// surface escape speed over cs.steps_per_contact.
double calibrated_time_step(const State& s, const ContactParams& p, const ContactSettings& cs);

/// The Verlet skin of a run: adaptive (Simulation::skin_min, skin_max) from 0.05 to 0.5
/// mean radii, starting thin. The skin changes no result, only the cost
/// (bench/RESULTS.md, "Adaptive skin").
void set_run_skin(Simulation& sim, double mean_radius);

/// A dense self-gravitating ball of n grains on a lattice (lattice_ball), with the given
/// contact settings and direct gravity (or none); the skin of a run (set_run_skin).
std::unique_ptr<Simulation> make_ball(std::size_t n, std::uint64_t seed, const ContactSettings& cs,
                                      bool with_gravity, double gap = 0.002);

}  // namespace rubble
