#pragma once
/// The measurements of docs/model.md section 9 (main body, spin, DEEVE shape, fragments,
/// escape test of section 6, critical spin from the hold series) as pure functions.

#include "engine/hold_record.hpp"
#include "engine/simulation.hpp"
#include "engine/state.hpp"

#include <Eigen/Core>

#include <cstdint>
#include <limits>
#include <string>
#include <vector>

namespace rubble {

/// Connected components of the contact graph of the active particles, one index per slot
/// (-1 for inactive slots). A contact is a pair of sim.neighbors with overlap
/// r_i + r_j - |x_i - x_j| > 0 at the current positions; if the list is stale for the
/// current positions a fresh one is built locally, so no contact is missed. Components
/// are numbered 0, 1, ... in ascending order of their smallest stable id.
std::vector<std::int32_t> contact_components(const Simulation& sim);

/// Mass, motion and shape of a set of particles (docs/model.md section 9).
struct BodyMeasure {
    std::size_t count = 0;    ///< number of particles
    double mass = 0.0;        ///< M [rho R^3]
    double extent = 0.0;      ///< largest |x_i - x_cm| over the members [R]
    Vec3 com = Vec3::Zero();  ///< centre of mass x_cm [R]
    Vec3 v_cm = Vec3::Zero(); ///< velocity of the centre of mass [R sqrt(pi rho G)]
    Eigen::Matrix3d inertia =
        Eigen::Matrix3d::Zero(); ///< I about x_cm, grains' own (2/5) m r^2 included [rho R^5]
    Vec3 angular_momentum =
        Vec3::Zero(); ///< L about x_cm, orbital plus grain spins I_i w_i [rho R^5 sqrt(pi rho G)]
    Vec3 omega = Vec3::Zero();   ///< spin vector I^{-1} L [sqrt(pi rho G)]
    Vec3 moments = Vec3::Zero(); ///< principal moments I_1 <= I_2 <= I_3 [rho R^5]
    Eigen::Matrix3d axes =
        Eigen::Matrix3d::Identity(); ///< columns: unit principal axes of I_1, I_2, I_3 (along a_1,
                                     ///< a_2, a_3), right-handed
    double a1 = 0.0;                 ///< DEEVE semi-axis a_1 (longest) [R]
    double a2 = 0.0;                 ///< DEEVE semi-axis a_2 [R]
    double a3 = 0.0;                 ///< DEEVE semi-axis a_3 (shortest) [R]
    double q2 = 1.0;                 ///< q_2 = a_2 / a_1 (1 for an empty body)
    double q3 = 1.0;                 ///< q_3 = a_3 / a_1 (1 for an empty body)
    double eps = 0.0;                ///< ellipticity 1 - (q_2 + q_3) / 2 (0 for a sphere)
};

/// Measures the active slots with member[i] != 0 (member has one entry per slot).
/// omega = I^{-1} L through the eigen-decomposition of I (directions whose moment is below
/// 1e-12 of the largest are left out, so a degenerate body gives no NaN). DEEVE: from the
/// principal moments, a_1^2 = (5/2M)(I_2 + I_3 - I_1), a_2^2 = (5/2M)(I_1 + I_3 - I_2),
/// a_3^2 = (5/2M)(I_1 + I_2 - I_3), then scaled together so that a_1 a_2 a_3 = 3 V / (4 pi)
/// with the body's volume V = M / bulk_density [rho]. One grain gives a sphere.
BodyMeasure measure_body(const State& s, const std::vector<std::uint8_t>& member,
                         double bulk_density = 1.0);

/// The main body and the debris (docs/model.md section 9: failure pattern).
struct BodyCensus {
    std::vector<std::uint8_t> main; ///< per slot: 1 if the particle is in the main body
    BodyMeasure body;               ///< measure of the main body
    double mass_fraction = 0.0;     ///< main body mass over the total mass passed in
    std::size_t fragments = 0; ///< components other than the main body (clusters + single grains)
    std::size_t clusters = 0;  ///< of those, components of 2 or more grains
    std::size_t single_grains = 0; ///< of those, lone grains
    std::vector<std::size_t>
        fragment_sizes;                  ///< particle counts of the other components, descending
    std::vector<double> fragment_masses; ///< their masses, in the order of fragment_sizes [rho R^3]
};

/// Census of the active particles: the main body is the contact component of the largest
/// mass (ties: the one with the smallest id); total_mass is the initial total mass, so that
/// escaped (inactive) grains count as lost. Fragments of equal size are ordered by mass
/// (descending), then smallest id. bulk_density scales the DEEVE as in measure_body.
BodyCensus census(const Simulation& sim, double total_mass, double bulk_density = 1.0);

/// Escape test of docs/model.md section 6: the active slots, ascending, that are not in the main
/// body, lie farther than removal_radius [R] from its centre of mass, and have positive
/// two-body energy per unit mass 0.5 |v - v_cm|^2 - G M / d relative to it. Membership
/// needs no list: a grain is also required to lie beyond main.extent, the farthest member,
/// so a member is never selected (a debris grain inside that distance waits for a later
/// test). The caller deactivates the grains returned.
std::vector<std::uint32_t> escaping_slots(const State& s, const BodyMeasure& main,
                                          double removal_radius, double G);


/// When a hold counts as failed (docs/model.md section 9: critical spin).
///
/// While the body holds its shape, every increment adds I d_omega to L and the measured
/// spin follows the imposed staircase, one step per hold. After failure it stops
/// following: a deformed body has more inertia for the same L, a shedding body loses
/// angular momentum with its mass. Two spin tests, in units of the step d_omega (the
/// resolution of the staircase):
/// - stall: a hold gains less than its increment minus deficit * d_omega (default half
///   a step). This is the failure of a body that gives way: its spin stops rising.
/// - lag: the measured spin has fallen behind the staircase by more than lag * d_omega
///   (default 3 steps). A body that bulges elastically lags a little more at every hold
///   (its inertia grows with the spin: N = 3000 runs lag 0.6 step at spin 1.05 while
///   still gaining 97 % of every step), so a cumulative test at half a step would call
///   elastic stretching failure; three steps catches slow plastic creep instead.
/// Mass loss catches shedding before it shows in the spin: the default 0.002 is about 6
/// grains of 3000, more than the flicker of a loose surface grain or two.
/// The three thresholds a scene gives (its `failure` section is one): their one home.
struct FailureThresholds {
    /// Stall when a hold's spin gain < its imposed gain - deficit * d_omega.
    double deficit = 0.5;
    /// Lag when measured_spin < imposed_spin - lag * d_omega.
    double lag = 3.0;
    /// Or when the main body has lost more than this fraction of the initial mass since the
    /// start of the spin-up: reference - mass_fraction > mass_loss, the reference being the
    /// main body's mass fraction when the spin-up started (so grains loose before it are not
    /// counted as failure, and a body that sheds in its first hold is); for a series without
    /// it, the first record's.
    double mass_loss = 0.002;

    bool operator==(const FailureThresholds&) const = default; ///< every member equal
};

/// The thresholds and what the spin-up sets: the increment, creep and lower-bound rules.
struct FailureCriteria : FailureThresholds {
    /// d_omega, the spin increment of one hold [sqrt(pi rho G)] (study value 5.5e-3).
    double d_omega = 5.5e-3;
    /// The onset of creep: the first hold that keeps less than this fraction of its
    /// increment (gain in measured spin over gain in imposed spin). Reported, never a stop.
    double creep_keep = 0.9;
    /// A stopped run's critical spin is a lower bound when its last record lies more than
    /// this times d_omega above the critical spin: the spin was still rising when the run
    /// stopped, and no peak was seen (docs/model.md section 9).
    double still_rising = 0.5;
};

/// The critical spin of a hold series.
struct CriticalSpin {
    bool failed = false;        ///< some hold meets a failure criterion
    int failure_hold = -1;      ///< hold number of the first record that meets one, -1 if none
    double critical_spin = 0.0; ///< peak measured_spin over the records up to and including the
                                ///< failure (all if none) [sqrt(pi rho G)]
    int critical_hold = -1; ///< hold number of that peak (the first, if repeated); -1 if no records
    double eps_at_critical = 0.0; ///< ellipticity at the critical hold
    std::string failure_mode =
        "none"; ///< "none", "spin_stall", "spin_deficit" or "mass_loss" (mass loss named first)
    /// The critical spin is only a lower bound on the body's: no failure was found
    /// (reason "no_failure"), or the spin was still rising when the records end
    /// (reason "still_rising": the last record lies more than still_rising * d_omega above
    /// the critical spin, as a creeping body stopped by the lag test does). "" otherwise.
    bool lower_bound = false;
    std::string lower_bound_reason; ///< "", "no_failure" or "still_rising"
    /// The onset of creep: hold number of the first record after the first whose gain in
    /// measured spin is below creep_keep times its gain in imposed spin; -1 if none.
    int creep_onset_hold = -1;
};

/// Analyzes a hold series in record order. Throws std::invalid_argument for d_omega <= 0, a
/// negative deficit or mass_loss, creep_keep outside [0, 1] or a negative still_rising.
/// reference_mass is the main body's mass fraction at the start of the spin-up
/// (SpinUpState::start_mass_fraction); NaN: the first record's (a series without it).
CriticalSpin analyze_holds(const std::vector<HoldRecord>& holds, const FailureCriteria& c,
                           double reference_mass = std::numeric_limits<double>::quiet_NaN());

/// Stopping rule of docs/model.md section 9: failure found and at least holds_after_failure
/// records after the failure record.
bool failure_established(const std::vector<HoldRecord>& holds, const FailureCriteria& c,
                         int holds_after_failure,
                         double reference_mass = std::numeric_limits<double>::quiet_NaN());

} // namespace rubble
