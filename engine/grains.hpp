#pragma once
/// Grain sizes and random placement (docs/model.md sections 2 and 7.1).

#include "engine/random.hpp"
#include "engine/state.hpp"

#include <cstdint>

namespace rubble {

/// Normalized units (docs/model.md section 1): R = 1, rho = 1, G = 1/pi.
inline constexpr double kG = 1.0 / 3.14159265358979323846;

/// How the grains are drawn.
struct GrainSpec {
    std::size_t count = 3000;        ///< N
    double size_ratio = 7.0 / 5.0;   ///< r_max / r_min
    double filling_fraction = 0.63;  ///< phi: sum r^3 = phi R^3
    double bulk_density = 1.0;       ///< rho [rho]; grain density rho / phi
};

/// Particles with radii uniform in [r_min, r_max], scaled so sum r_i^3 = phi R^3, masses
/// from the grain density rho/phi, placed at random without overlap in a sphere of radius
/// `cloud_radius`, at rest. Ids are 0..N-1 in draw order.
State random_cloud(const GrainSpec& spec, double cloud_radius, Rng& rng);

}  // namespace rubble

namespace rubble {

/// N grains drawn as in random_cloud, on the sites of a face-centred cubic lattice
/// nearest the origin, with nearest-neighbour spacing (2 r_max)(1 + gap): a dense ball
/// without overlaps, at rest. For tests and benchmarks that need contacts at once.
State lattice_ball(const GrainSpec& spec, double gap, Rng& rng);

}  // namespace rubble
