#pragma once
/// Closed-form results the simulations are compared with.

#include <cmath>

namespace rubble {

/// Critical spin of a homogeneous self-gravitating sphere by the Drucker-Prager criterion
/// on its volume-averaged stress (docs/model.md section 11): Omega_c^2 = (5k + 4 alpha) /
/// (1/sqrt(3) + 2 alpha), alpha = 2 sin(phi) / (sqrt(3)(3 - sin(phi))),
/// k = 6 Y cos(phi) / (sqrt(3)(3 - sin(phi))). Y: cohesion [pi rho^2 G R^2]; phi in degrees.
inline double drucker_prager_spin(double Y, double friction_angle_deg) {
    const double phi = friction_angle_deg * M_PI / 180.0;
    const double s = std::sin(phi), c = std::cos(phi), r3 = std::sqrt(3.0);
    const double alpha = 2.0 * s / (r3 * (3.0 - s));
    const double k = 6.0 * Y * c / (r3 * (3.0 - s));
    return std::sqrt((5.0 * k + 4.0 * alpha) / (1.0 / r3 + 2.0 * alpha));
}

/// Contact tensile strength from a normalized cohesive strength (docs/model.md 3.4):
/// sigma_t = sigma_c / tan(theta), sigma_yy = sigma_t sqrt(3) / (phi cos 45 deg).
inline double contact_tensile_strength(double sigma_c, double friction_angle_deg, double phi) {
    const double sigma_t = sigma_c / std::tan(friction_angle_deg * M_PI / 180.0);
    return sigma_t * std::sqrt(3.0) / (phi * std::cos(M_PI / 4.0));
}

}  // namespace rubble
