#pragma once
/// Contact time scales and the choice of stiffness, damping and time step
/// (docs/model.md sections 3.5 and 5).

#include "engine/contact_law.hpp"
#include "engine/state.hpp"

namespace rubble {

/// Hertz contact duration 2.9433 (5 m* / (4 k_n))^{2/5} v^{-1/5} (no damping).
double hertz_duration(double mstar, double k_n, double v);
/// Hertz maximum overlap (5 m* v^2 / (4 k_n))^{2/5}.
double hertz_max_overlap(double mstar, double k_n, double v);

/// Largest stable leapfrog step for the contacts of `s`: the smallest pair, linearized
/// at the overlap limit (max_overlap of its radius); the minimum over the normal
/// spring-dashpot, the tangential spring and the rolling spring-dashpot. For an oscillator
/// of frequency w and damping ratio z the explicit limit is (2/w)(sqrt(1+z^2) - z).
double stable_time_step(const State& s, const ContactParams& p, double max_overlap);

/// Stiffness k_n that gives overlap `fraction` of the mean radius under the mean contact
/// force at the centre of the aggregate, 4 pi rbar^2 P_c / (phi Z) (docs/model.md 3.5).
double stiffness_for_overlap(double mean_radius, double fraction, double central_pressure,
                             double filling_fraction, double coordination);

/// Coefficient of restitution of a head-on collision of reduced mass m* at speed v,
/// integrated finely (reference quadrature, not the engine's stepping).
double restitution(double mstar, double k_n, double gamma_n, double v, bool clamp);
/// gamma_n that gives restitution e at speed v (bisection on restitution()).
double dashpot_for_restitution(double mstar, double k_n, double v, double e, bool clamp);

}  // namespace rubble

namespace rubble {

/// Reference quantities of a packing that the contact calibration uses.
struct PackingScales {
    double mean_radius;   ///< rbar [R]
    double min_radius;    ///< r_min [R]
    double mean_mass;     ///< mbar
    double min_mass;      ///< mass of the smallest grain
    double total_mass;    ///< M
};
/// Scales of the active particles of s.
PackingScales packing_scales(const State& s);

/// Surface escape speed sqrt(2 G M / R) of a body of mass M and radius R.
double escape_speed(double G, double M, double R);

/// Time step: Hertz duration of the smallest pair at speed v_ref over steps_per_contact.
double contact_time_step(const PackingScales& sc, double k_n, double v_ref,
                         double steps_per_contact);

}  // namespace rubble
