#pragma once
/// The time step: kick-drift-kick leapfrog for positions and spins (docs/model.md section 5),
/// with contacts through a Verlet list and self-gravity behind the Gravity interface.

#include "engine/contact_law.hpp"
#include "engine/gravity.hpp"
#include "engine/kick.hpp"
#include "engine/neighbor.hpp"
#include "engine/pair_loop.hpp"
#include "engine/state.hpp"

#include <array>
#include <cstdint>
#include <limits>
#include <memory>
#include <stdexcept>
#include <string>

namespace rubble {

/// A run that cannot continue: the message names the step, the particles and the quantity.
class SimulationError : public std::runtime_error {
public:
    using std::runtime_error::runtime_error;
};

/// One pair's contribution, as the pair loop leaves it for the gather.
struct PairForce {
    Vec3 F;     ///< force on i (j gets -F)
    Vec3 tau_i; ///< torque on i
    Vec3 tau_j; ///< torque on j
};

/// Contact statistics of the last force evaluation.
struct ContactStats {
    std::size_t contacts = 0;     ///< closed contacts
    double max_overlap = 0.0;     ///< largest xi / min(r_i, r_j)
    std::uint32_t max_i = 0, max_j = 0; ///< ids of the pair with the largest overlap
};

/// Optional forces used while preparing an aggregate (docs/model.md section 7).
struct PreparationForces {
    double wall_radius = 0.0;  ///< rigid spherical wall at the origin, radius [R]; 0 = none
    double wall_k = 0.0;       ///< Hertz stiffness of the wall contact
    double wall_gamma = 0.0;   ///< dashpot of the wall contact
    double drag = 0.0;         ///< linear drag rate: f -= drag m v, tau -= drag I w [1/time]
};

/// How gravity enters the steps between two evaluations (docs/model.md section 4: evaluated
/// less often than every step).
enum class GravityScheme : std::uint8_t {
    /// Impulse multiple time stepping (Tuckerman, Berne & Martyna 1992): kicks of K dt / 2
    /// at both ends of a block of K contact steps; K = 1 is plain leapfrog.
    Impulse = 0,
    /// The last evaluation, turned with the body: every step applies R f_grav, where R is the
    /// rotation at the body's spin I^{-1} L (all active grains, grain spins included) over
    /// the time since the evaluation. A rigidly spinning body keeps its exact gravity, and no
    /// kick excites the contact oscillation; what is held is only the body's deformation.
    Corotating = 1,
};

/// Settings of the step guards.
struct Guards {
    double max_overlap = 0.05; ///< stop when xi / min(r_i, r_j) exceeds this
    int check_every = 1;       ///< steps between finite-state checks
};

/// One simulation: state, contact history, gravity and the clock.
class Simulation {
public:
    /// Checks dt against the stability limit at the guards' overlap limit (check_time_step).
    Simulation(State state, ContactParams contact, std::unique_ptr<Gravity> gravity, double dt,
               double skin, Guards guards = {});

    State state;                       ///< particles
    ContactParams contact;             ///< contact law parameters
    std::unique_ptr<Gravity> gravity;  ///< null: no self-gravity
    NeighborList neighbors;            ///< candidate pairs and contact history
    PreparationForces prep;            ///< walls and drag (preparation only)
    Guards guards;                     ///< stop conditions
    double dt;                         ///< time step [1/sqrt(pi rho G)]
    std::uint64_t step_count = 0;      ///< steps taken
    double time = 0.0;                 ///< simulated time
    int gravity_every = 1;             ///< K: gravity evaluated every K steps
    GravityScheme gravity_scheme = GravityScheme::Impulse; ///< how gravity enters between evaluations
    bool forces_valid = false;         ///< state.f / state.tau hold the forces of the current x
    bool gravity_valid = false;        ///< f_grav holds gravity at the last block boundary
    ContactStats stats;                ///< of the last force evaluation
    std::vector<Vec3> f_grav;          ///< gravitational force of the last evaluation
    /// Corotating scheme: rotation of the body since the last evaluation (row-major), at the
    /// current positions' time; the force on slot i is R f_grav[i].
    std::array<double, 9> gravity_rotation{1, 0, 0, 0, 1, 0, 0, 0, 1};
    /// Corotating scheme: the spin I^{-1} L that turns R, set at each evaluation and after
    /// every change of the velocities from outside the step (spin_frame()).
    std::array<double, 3> gravity_spin{0, 0, 0};
    /// Corotating scheme: rms over the active grains of |g_new - R g_old|, relative to the
    /// rms |g_new|, at the last evaluation that ended a whole interval of K steps (the error
    /// the held force had reached); 0 before the first.
    double gravity_change = 0.0;
    /// Corotating scheme: the step at which gravity is evaluated next.
    std::uint64_t gravity_next = 0;
    /// Corotating scheme: target of gravity_change. When positive, each evaluation sets the
    /// next interval K from the last: K (tolerance / change), within a factor 2 of it and
    /// within [1, gravity_max_every]. 0 keeps K fixed.
    double gravity_tolerance = 0.0;
    /// Corotating scheme: the longest interval the tolerance may reach, in steps.
    int gravity_max_every = 1;
    /// Adaptive Verlet skin [R]: when skin_max > 0, every rebuild picks the list's skin
    /// from the state, so that at the grains' speeds against the rigid motion of the
    /// active set (centre-of-mass velocity and spin I^{-1} L) the fastest grain would
    /// move skin / 2 in kSkinLife steps, within [skin_min, skin_max]. A quiet body keeps
    /// a thin list (fewer open pairs in the pair loop); a failing one a thick list
    /// (fewer rebuilds). The skin changes no result: only closed pairs add forces, in
    /// pair order, and the list holds every pair that can close (bench/RESULTS.md).
    double skin_min = 0.0;
    double skin_max = 0.0;              ///< 0: the list keeps the skin it was given
    static constexpr double kSkinLife = 150.0; ///< steps a list should last (adaptive skin)

    /// Advances by one step. Impulse scheme, in order: gravity impulse (K dt / 2, at the start
    /// of a gravity block), half kick (forces of the last step), drift, neighbour-list check,
    /// forces (contacts, preparation forces), half kick, gravity evaluation and impulse
    /// (K dt / 2, at the end of a block), guards. Corotating scheme: half kick (contact forces
    /// and R f_grav), drift, R turned by the body's spin over dt, neighbour-list check,
    /// contact forces, at the end of K steps gravity anew (R = 1, gravity_change measured),
    /// half kick, the body's spin measured anew after an evaluation, guards.
    /// state.f holds the non-gravitational forces.
    void step();
    /// Advances by n steps, as n calls of step() do, bit for bit. In the corotating scheme
    /// the second half kick of a step is put off and done in one pass with the next step's
    /// first (both add the same forces) whenever nothing reads the velocities in between:
    /// not after a gravity evaluation (the spin is measured), and at a guard check only
    /// when a read-only pass has found the state the check would see sound (otherwise the
    /// kick is done at once and the check throws as in step()). The last step's kick is
    /// never put off: between calls the state is always whole.
    void advance(std::uint64_t n);
    /// Evaluates contact (and preparation) forces and torques at the current positions, as
    /// a step does after its drift: the contact springs advance over dt with the current
    /// (half-step) velocities, s += v_t dt and M -= k_r dt w_rel, and the ages by dt.
    void compute_forces();
    /// The forces and torques of the state as it is, without moving a spring: the law with
    /// no spring increment (the springs only turned into the current normals, and a contact
    /// closed since the last evaluation starting at zero). For the first forces of a run, and
    /// after the state changed between steps (grains removed); compute_forces() there would
    /// add one step's spring increment that no step took. step() calls it when forces_valid
    /// is false.
    void refresh_forces();
    /// Rebuilds the neighbour list, with the adaptive skin when it is on.
    void rebuild_neighbors();
    /// Evaluates gravity at the current positions into f_grav (corotating: R = 1 and the
    /// body's spin measured anew).
    void compute_gravity();
    /// Corotating scheme: measures the body's spin I^{-1} L anew; to be called whenever the
    /// velocities were changed outside step() (a spin increment). No-op for impulse.
    void spin_frame();
    /// Gravitational force on slot i as the step applies it now: f_grav[i], turned by R in
    /// the corotating scheme.
    Vec3 gravity_force(std::size_t i) const;
    /// Position inside the current gravity block: step_count mod K (impulse scheme).
    int gravity_phase() const { return int(step_count % std::uint64_t(gravity_every)); }
    /// Checks that the time step is below the stability limit; throws with the limit.
    void check_time_step() const;

    /// The pair loop's prefetch hints (pair_loop.hpp, kPrefetchFrom: the partners' records
    /// and sums, the pair data's streams), on by default. They change no value: `bench
    /// scaling --prefetch` times the contacts with them off and on, in turns.
    bool pair_loop_hints = true;

private:
    void step_once(bool may_defer);
    /// One step of the corotating scheme, as ARCHITECTURE.md "The step" lists its phases.
    void step_corotating(bool may_defer);
    /// The corotating half kick of every active grain (phases 1 and 7): with drift, the
    /// drift after it; with twice, two half kicks in one pass (the last step's put-off
    /// second and this step's first); with probe, the sum sound_after_kick() builds on.
    KickSums corotating_kick(bool drift, bool twice, bool probe);
    /// Phase 3: the frame R turned by the body's spin over dt, and the list's drift bound
    /// with the same rotation (u2max: the drift's largest |v - Omega x|^2).
    void turn_frame(double u2max);
    /// Phase 6: gravity at the new positions, its change from the held force
    /// (gravity_change) and, with a tolerance, the next interval.
    void renew_gravity();
    /// Would check_state() pass once the second half kick is done? Read-only; sufficient
    /// only, and only when kick_factors_bounded().
    /// kicked_sound: the step's first half kick has tested x, v, w and f_grav already.
    bool sound_after_kick(bool kicked_sound) const;
    /// h/m and h/I of every grain into m_kick_v and m_kick_w, for the corotating half kicks
    /// of one advance() call (the divisions the kick would make, the same bits).
    void kick_factors();
    /// The same factors into m_kick_v and m_kick_w, without marking them cached (a step()
    /// outside advance() makes its own).
    void fill_kick_factors();
    /// Masses, radii and dt keep the kick's factors below the bounds sound_after_kick()
    /// assumes (tested once per advance()).
    bool kick_factors_bounded() const;
    /// The forces at the positions as they are; the list tested with the motion bound
    /// m_moved first (NeighborList::stale_after).
    void evaluate_forces(double spring_dt);
    /// m_moved at a call's start: 0 when the list's motion bound holds for the state as it
    /// is (NeighborList::motion_holds, one pass), else not known.
    void track_motion();
    /// A drift: u2_max the largest |v - Omega x|^2 among the active grains (x before the
    /// drift), q = turn(Omega, dt) the frame's rotation over it (m_drift, NeighborList::Drift).
    void drifted(double u2_max, const std::array<double, 9>& q, const std::array<double, 3>& omega);
    void contact_forces(double spring_dt);
    void preparation_forces();
    /// The guard after a step: the overlap limit, then every position, velocity, spin,
    /// force and torque finite; a non-finite one is named in the order a step makes them
    /// (forces first).
    void check_state() const;
    /// The guard before a step() or advance() call (the state may have been changed
    /// between calls): every position, velocity and spin finite. One pass per call.
    void check_start() const;
    std::vector<PairForce> m_pair; ///< per-pair results of the last contact evaluation
    PackBuffer m_pack;             ///< the pair loop's packed grain records
    bool m_kick_pending = false;   ///< the last step's second half kick is not done yet (advance())
    std::vector<double> m_kick_v, m_kick_w; ///< h/m and h/I per slot (kick_factors())
    bool m_kick_cached = false;    ///< m_kick_v and m_kick_w hold this advance() call's factors
    static constexpr double kUnknownMotion = std::numeric_limits<double>::infinity();
    /// How the active grains may have moved since the list's last test (the drifts since,
    /// NeighborList::stale_after); moved = kUnknownMotion when not known. None between a
    /// call's start (track_motion()) and its first drift, and after every test; never saved:
    /// it is none at every call's end when the list's bound holds, and track_motion() finds
    /// that out.
    Drift m_drift{kUnknownMotion};
};

}  // namespace rubble
