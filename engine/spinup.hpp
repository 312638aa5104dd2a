#pragma once
/// The spin-up protocol (docs/model.md section 8) and its per-hold measurements (section 9):
/// holds of fixed length, the spin of the main body raised by d_omega between holds,
/// the spin averaged over the second half of every hold, escaped grains removed.

#include "engine/measure.hpp"
#include "engine/pattern.hpp"
#include "engine/simulation.hpp"

#include <cstdint>
#include <limits>
#include <string>
#include <vector>

namespace rubble {

/// Settings of the protocol.
struct SpinUpParams {
    double omega0 = 0.0;          ///< spin given at the start [sqrt(pi rho G)]
    double d_omega = 5.5e-3;      ///< increment between holds
    double max_spin = 2.0;        ///< no hold is started above this imposed spin
    std::uint64_t hold_steps = 0; ///< steps per hold (T_hold / dt), a multiple of 2 * samples * K
    int samples = 10;             ///< spin samples in the second half of a hold
    int holds_after_failure = 3;  ///< stopping rule
    FailureCriteria failure;      ///< failure detection
    double removal_radius = 3.0;  ///< escape distance from the main body [R]
    double bulk_density = 1.0;    ///< rho, for the DEEVE volume
    double G = 0.0;               ///< gravitational constant
};

/// Where the protocol is: everything a restart needs besides the simulation.
struct SpinUpState {
    bool started = false;                 ///< omega0 applied, initial mass recorded
    int hold = 0;                         ///< current hold number
    std::uint64_t hold_step = 0;          ///< steps taken in the current hold
    double spin_sum = 0.0;                ///< sum of the spin samples of this hold
    int spin_samples = 0;                 ///< number of samples in spin_sum
    std::vector<std::uint8_t> sample_body;///< main body (per slot) used by this hold's samples
    double initial_mass = 0.0;            ///< total mass at the start [rho R^3]
    /// The main body's mass over initial_mass when the spin-up started: the reference of
    /// the mass-loss test (FailureCriteria::mass_loss). NaN for a run resumed from a
    /// checkpoint written before it was kept (the first record is the reference then).
    double start_mass_fraction = std::numeric_limits<double>::quiet_NaN();
    std::uint64_t escaped = 0;            ///< grains removed so far
    bool finished = false;                ///< the protocol has stopped
    std::string stop_reason;              ///< "failure_established" or "max_spin"
    std::vector<HoldRecord> holds;        ///< one record per finished hold
    /// The state the failure-pattern measures compare with: the start of the spin-up (a run
    /// resumed from a checkpoint written before them takes it at the resume).
    PatternReference pattern;
};

/// Imposed spin of hold h.
inline double imposed_spin(const SpinUpParams& p, int hold) { return p.omega0 + hold * p.d_omega; }

/// Adds d_omega about +z through com to the members: v += d_omega z x (x - com), w += d_omega z.
void spin_up(State& s, const std::vector<std::uint8_t>& member, const Vec3& com, double d_omega);

/// Runs the protocol for at most max_steps steps; returns the steps taken. Stops early at
/// the end of a hold when the protocol finishes. Hold ends are where measurements happen.
std::uint64_t advance_spinup(Simulation& sim, const SpinUpParams& p, SpinUpState& st,
                             std::uint64_t max_steps);

/// Runs the protocol until it finishes, hold by hold, without checkpoints. Returns "" or,
/// when the engine stopped the run (a SimulationError), its message; the holds measured
/// until then stay in st.
std::string spin_to_end(Simulation& sim, const SpinUpParams& p, SpinUpState& st);

}  // namespace rubble
