#pragma once
/// Test support: stirring a ball so that its grains move against each other.

#include "engine/random.hpp"
#include "engine/state.hpp"
#include "engine/timestep.hpp"

#include <cstdint>

namespace rubble::test {

/// Every grain gets a velocity uniform in [-dv, dv] per component, dv = frac times the
/// surface escape speed of the body of radius 1, and a spin uniform in [-1, 1] per
/// component, from Rng(seed), grain by grain.
inline void stir(State& s, double frac, std::uint64_t seed, double G) {
    const double dv = frac * escape_speed(G, packing_scales(s).total_mass, 1.0);
    Rng rng(seed);
    for (std::size_t i = 0; i < s.size(); ++i) {
        s.v[i] = Vec3(rng.uniform(-dv, dv), rng.uniform(-dv, dv), rng.uniform(-dv, dv));
        s.w[i] = Vec3(rng.uniform(-1, 1), rng.uniform(-1, 1), rng.uniform(-1, 1));
    }
}

} // namespace rubble::test
