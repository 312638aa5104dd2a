#pragma once
/// Calibration of the contact law to a set of grains (docs/model.md section 3.5): the
/// stiffness from the typical overlap, the dashpot from the restitution at the surface
/// escape speed, and the time step from the Hertz duration of the smallest pair.

#include "engine/contact_law.hpp"
#include "engine/state.hpp"
#include "engine/timestep.hpp"

namespace rubble {

/// What calibration turns into ContactParams: the material, which terms of the law are on,
/// the tensile strength and the time step's resolution.
struct ContactSettings : ContactMaterial {
    bool turning_springs = true;   ///< ContactParams::turning_springs (contact.spring_frame)
    bool repulsive_limit = false;  ///< ContactParams::repulsive_limit (contact.limit_basis)
    double sigma_yy = 0.0;         ///< tensile strength of every contact [stress]
    double steps_per_contact = 30; ///< time step = Hertz duration / this
};

/// Contact parameters calibrated to the particles of s (stiffness by overlap, dashpot
/// by restitution at the escape speed of the body of radius 1).
ContactParams calibrated_contact(const State& s, const ContactSettings& cs);
/// The same from the particles' scales (packing_scales(s)), for a caller that has them.
ContactParams calibrated_contact(const PackingScales& sc, const ContactSettings& cs);

/// Time step for these contact parameters: Hertz duration of the smallest pair at the
/// surface escape speed over cs.steps_per_contact.
double calibrated_time_step(const State& s, const ContactParams& p, const ContactSettings& cs);
/// The same from the particles' scales.
double calibrated_time_step(const PackingScales& sc, const ContactParams& p, const ContactSettings& cs);

} // namespace rubble
