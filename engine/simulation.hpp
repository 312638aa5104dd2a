#pragma once
/// The time step: kick-drift-kick leapfrog for positions and spins (MODEL.md section 5),
/// with contacts through a Verlet list and self-gravity behind the Gravity interface.

#include "engine/contact_law.hpp"
#include "engine/gravity.hpp"
#include "engine/neighbor.hpp"
#include "engine/state.hpp"

#include <cstdint>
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

/// Optional forces used while preparing an aggregate (MODEL.md section 7).
struct PreparationForces {
    double wall_radius = 0.0;  ///< rigid spherical wall at the origin, radius [R]; 0 = none
    double wall_k = 0.0;       ///< Hertz stiffness of the wall contact
    double wall_gamma = 0.0;   ///< dashpot of the wall contact
    double drag = 0.0;         ///< linear drag rate: f -= drag m v, tau -= drag I w [1/time]
};

/// Settings of the step guards.
struct Guards {
    double max_overlap = 0.05; ///< stop when xi / min(r_i, r_j) exceeds this
    int check_every = 1;       ///< steps between finite-state checks
};

/// One simulation: state, contact history, gravity and the clock.
class Simulation {
public:
    Simulation(State state, ContactParams contact, std::unique_ptr<Gravity> gravity, double dt,
               double skin);

    State state;                       ///< particles
    ContactParams contact;             ///< contact law parameters
    std::unique_ptr<Gravity> gravity;  ///< null: no self-gravity
    NeighborList neighbors;            ///< candidate pairs and contact history
    PreparationForces prep;            ///< walls and drag (preparation only)
    Guards guards;                     ///< stop conditions
    double dt;                         ///< time step [1/sqrt(pi rho G)]
    std::uint64_t step_count = 0;      ///< steps taken
    double time = 0.0;                 ///< simulated time
    int gravity_every = 1;             ///< K: gravity evaluated every K steps (impulse MTS)
    bool forces_valid = false;         ///< state.f / state.tau hold the forces of the current x
    bool gravity_valid = false;        ///< f_grav holds gravity at the last block boundary
    ContactStats stats;                ///< of the last force evaluation
    std::vector<Vec3> f_grav;          ///< gravitational force of the last evaluation

    /// Advances by one step. Phases, in order: gravity impulse (K dt / 2, at the start of a
    /// gravity block), half kick (forces of the last step), drift, neighbour-list check,
    /// forces (contacts, preparation forces), half kick, gravity evaluation and impulse
    /// (K dt / 2, at the end of a block), guards. state.f holds the non-gravitational forces.
    void step();
    /// Advances by n steps.
    void advance(std::uint64_t n);
    /// Evaluates contact (and preparation) forces and torques at the current positions.
    void compute_forces();
    /// Evaluates gravity at the current positions into f_grav.
    void compute_gravity();
    /// Position inside the current gravity block: step_count mod K.
    int gravity_phase() const { return int(step_count % std::uint64_t(gravity_every)); }
    /// Checks that the time step is below the stability limit; throws with the limit.
    void check_time_step() const;

private:
    void contact_forces();
    void preparation_forces();
    void check_state() const;
    std::vector<PairForce> m_pair; ///< per-pair results of the last contact evaluation
};

}  // namespace rubble
