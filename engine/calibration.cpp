#include "engine/calibration.hpp"

#include "engine/grains.hpp"
#include "engine/timestep.hpp"

namespace rubble {

ContactParams calibrated_contact(const State& s, const ContactSettings& cs) {
    return calibrated_contact(packing_scales(s), cs);
}

ContactParams calibrated_contact(const PackingScales& sc, const ContactSettings& cs) {
    ContactParams p;
    // central pressure 2/3, filling fraction 0.63, coordination 6 (docs/model.md 3.5)
    p.k_n = stiffness_for_overlap(sc.mean_radius, cs.overlap, 2.0 / 3.0, 0.63, 6.0);
    p.mu = cs.mu;
    p.mu_r = cs.mu_r;
    p.eta_r = cs.eta_r;
    p.kt_ratio = cs.kt_ratio;
    p.turning_springs = cs.turning_springs;
    p.repulsive_limit = cs.repulsive_limit;
    p.sigma_yy = {cs.sigma_yy, cs.sigma_yy, cs.sigma_yy};
    const double v = escape_speed(kG, sc.total_mass, 1.0);
    p.gamma_n = cs.restitution < 1.0
                    ? dashpot_for_restitution(0.5 * sc.mean_mass, p.k_n, v, cs.restitution,
                                              p.clamp_normal)
                    : 0.0;
    return p;
}

double calibrated_time_step(const State& s, const ContactParams& p, const ContactSettings& cs) {
    return calibrated_time_step(packing_scales(s), p, cs);
}

double calibrated_time_step(const PackingScales& sc, const ContactParams& p, const ContactSettings& cs) {
    return contact_time_step(sc, p.k_n, escape_speed(kG, sc.total_mass, 1.0),
                             cs.steps_per_contact);
}

} // namespace rubble
