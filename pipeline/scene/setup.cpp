#include "pipeline/scene/setup.hpp"

#include "engine/timestep.hpp"

namespace rubble {

void set_run_skin(Simulation& sim, double mean_radius) {
    sim.skin_min = 0.05 * mean_radius;
    sim.skin_max = 0.5 * mean_radius;
    sim.neighbors.skin = sim.skin_min;
}

std::unique_ptr<Simulation> make_ball(std::size_t n, std::uint64_t seed, const ContactSettings& cs,
                                      bool with_gravity, double gap) {
    GrainSpec gs;
    gs.count = n;
    Rng rng(seed);
    State s = lattice_ball(gs, gap, rng);
    ContactParams p = calibrated_contact(s, cs);
    const double dt = calibrated_time_step(s, p, cs);
    std::unique_ptr<Gravity> g;
    if (with_gravity) g = std::make_unique<DirectGravity>(kG);
    const double rmean = packing_scales(s).mean_radius;
    auto sim = std::make_unique<Simulation>(std::move(s), p, std::move(g), dt, 0.0);
    set_run_skin(*sim, rmean);
    return sim;
}

}  // namespace rubble
