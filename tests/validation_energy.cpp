// Energy with cohesion on (docs/model.md 3.1): the cohesive force is a constant attraction
// F_c = coh_area sigma_yy while a pair overlaps, the force of the potential U_c = -F_c xi per
// closed contact, and energies() counts it (Energies::cohesive, in total() and in the hold
// records' contact energy). And the corotating gravity scheme (ARCHITECTURE.md, the step) at
// a nonzero spin: an undamped, frictionless, cohesive, spinning aggregate keeps its energy and
// angular momentum over many holds. (Every other conservation test runs impulse gravity every
// step and no cohesion.) Friction and rolling are off here: with them the energy is not a
// conserved quantity, and these tests must not depend on the tangential law.

#include "engine/diagnostics.hpp"
#include "tests/support.hpp"
#include "engine/measure.hpp"
#include "engine/random.hpp"
#include "engine/spinup.hpp"
#include "pipeline/run/run.hpp"
#include "pipeline/scene/scene.hpp"

#include <gtest/gtest.h>
#include <omp.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <string>
#include <vector>

using namespace rubble;
using rubble::test::OneThread;
using rubble::test::Threads;
using rubble::test::shared_packings;

namespace {

constexpr double kPi = 3.14159265358979323846;

/// The undamped, frictionless, cohesive law: Hertz plus cohesion only (k_n = 1e4).
ContactParams cohesive_law(double shell, double interface, double core) {
    ContactParams p;
    p.k_n = 1e4;
    p.gamma_n = 0.0;
    p.mu = 0.0;
    p.mu_r = 0.0;
    p.eta_r = 0.0;
    p.sigma_yy = {shell, interface, core};
    return p;
}

/// Overlap at which the Hertz repulsion of a pair balances its cohesion: k_n xi^{3/2} = F_c.
double balanced_overlap(const ContactParams& p, double ri, double rj, int region_pair_index) {
    const double fc = 2.0 * kPi * ri * ri * rj * rj / (ri * ri + rj * rj) *
                      p.sigma_yy[std::size_t(region_pair_index)];
    return std::cbrt((fc / p.k_n) * (fc / p.k_n));
}

/// What a conservation run measured: the largest departures of E = total() and of E without
/// the cohesive potential from their starting values, and the span of U_c.
struct EnergyWatch {
    double with_uc = 0.0;     ///< max |E - E0|
    double without_uc = 0.0;  ///< max |(E - U_c) - (E0 - U_c0)|
    double uc_span = 0.0;     ///< max U_c - min U_c
    double oscillation = 0.0; ///< max kinetic energy: the energy in play
    std::size_t min_contacts = ~std::size_t(0);
};

EnergyWatch run_and_watch(Simulation& sim, long steps) {
    sim.refresh_forces(); // builds the list: energies() sees the contacts of its pairs only
    const Energies e0 = energies(sim);
    EnergyWatch d;
    double uc_min = e0.cohesive, uc_max = e0.cohesive;
    for (long k = 0; k < steps; ++k) {
        sim.step();
        const Energies e = energies(sim);
        d.with_uc = std::max(d.with_uc, std::abs(e.total() - e0.total()));
        d.without_uc =
            std::max(d.without_uc, std::abs((e.total() - e.cohesive) - (e0.total() - e0.cohesive)));
        uc_min = std::min(uc_min, e.cohesive);
        uc_max = std::max(uc_max, e.cohesive);
        d.oscillation = std::max(d.oscillation, e.kinetic_translation + e.kinetic_spin);
        d.min_contacts = std::min(d.min_contacts, sim.stats.contacts);
    }
    d.uc_span = uc_max - uc_min;
    return d;
}

/// A grain of radius r at x, its mass from the grain density 1 / 0.63.
void add_grain(State& s, const Vec3& x, double r, Region reg) {
    const double m = 4.0 / 3.0 * kPi * r * r * r / 0.63;
    s.add(x, r, m, std::uint32_t(s.size()), reg);
}

/// Time step: 1/100 of the period of small oscillations of the stiffest pair about its
/// balanced overlap, omega^2 = (3/2) k_n sqrt(xi) / m*.
double oscillation_step(const State& s, const ContactParams& p) {
    double w2 = 0.0;
    for (std::size_t i = 0; i < s.size(); ++i)
        for (std::size_t j = i + 1; j < s.size(); ++j) {
            const double xi =
                balanced_overlap(p, s.r[i], s.r[j], region_pair(s.region[i], s.region[j]));
            const double mstar = s.m[i] * s.m[j] / (s.m[i] + s.m[j]);
            w2 = std::max(w2, 1.5 * p.k_n * std::sqrt(xi) / mstar);
        }
    return 2.0 * kPi / std::sqrt(w2) / 100.0;
}

/// A prepared N = 300 aggregate (the default preparation, the packing validation_stress
/// uses), from the cache the validation tests share.
Scene aggregate_scene() {
    Scene s;
    s.particles = 300;
    s.gravity.method = "direct"; // exact and conservative: what is tested is the scheme
    s.gravity.scheme = "corotating";
    s.core_radius = 0.5;
    s.cohesion.shell = 0.1;
    s.cohesion.interface = 0.07;
    s.cohesion.core = 0.05;
    return s;
}

/// Undamped, frictionless, no rolling: Hertz, cohesion and gravity, a Hamiltonian system.
void make_conservative(Simulation& sim) {
    sim.contact.gamma_n = 0.0;
    sim.contact.mu = 0.0;
    sim.contact.mu_r = 0.0;
    sim.contact.eta_r = 0.0;
}

} // namespace

TEST(CohesivePotential, UndampedCohesiveDimerConservesEnergyOnlyWithTheCohesivePotential) {
    // Two grains pressed to their balanced overlap and set oscillating along and across the
    // normal (no gravity). The pair never opens: E = kinetic + Hertz - F_c xi is smooth and
    // the leapfrog error is (omega dt)^2 / 8 ~ 5e-4 of the oscillation energy.
    OneThread one;
    const ContactParams p = cohesive_law(20.0, 20.0, 20.0);
    State s;
    const double ri = 0.05, rj = 0.06;
    const double xi_eq = balanced_overlap(p, ri, rj, 0);
    add_grain(s, Vec3(0, 0, 0), ri, Region::Shell);
    add_grain(s, Vec3(ri + rj - xi_eq, 0, 0), rj, Region::Shell);
    const double mstar = s.m[0] * s.m[1] / (s.m[0] + s.m[1]);
    const double w = std::sqrt(1.5 * p.k_n * std::sqrt(xi_eq) / mstar);
    const double amplitude = 0.4 * xi_eq; // the overlap swings from 0.6 to 1.4 xi_eq
    const double vrel = amplitude * w;
    // momentum zero: the relative speed shared by the masses; a little sideways motion too
    s.v[0] = Vec3(vrel * s.m[1] / (s.m[0] + s.m[1]), 0.05 * vrel, 0.0);
    s.v[1] = -s.v[0] * (s.m[0] / s.m[1]);
    const double dt = oscillation_step(s, p);
    Simulation sim(std::move(s), p, nullptr, dt, 0.01);
    const EnergyWatch d = run_and_watch(sim, 5000); // 50 periods
    std::printf("dimer: xi_eq %.3e, max |dE| %.3e with U_c, %.3e without; U_c spans %.3e, "
                "oscillation energy %.3e; contacts at least %zu\n",
                xi_eq, d.with_uc, d.without_uc, d.uc_span, d.oscillation, d.min_contacts);
    ASSERT_EQ(d.min_contacts, 1u); // closed all along
    EXPECT_LT(d.with_uc, 3e-3 * d.oscillation);
    // without U_c the "energy" swings by about F_c times the overlap's swing
    EXPECT_GT(d.without_uc, 0.5 * d.oscillation);
}

TEST(CohesivePotential, UndampedCohesiveClusterOfThreeRegionPairsConservesEnergyOnlyWithIt) {
    // Four grains of different radii at the corners of a tetrahedron, every pair at its
    // balanced overlap (so the cluster is at rest in equilibrium), two core and two shell
    // grains with a different strength for each region pair: U_c must take each pair's
    // sigma_yy. Random velocities set it ringing; all six contacts stay closed.
    OneThread one;
    const ContactParams p = cohesive_law(30.0, 12.0, 20.0);
    const double r[4] = {0.05, 0.055, 0.047, 0.052};
    const Region reg[4] = {Region::Core, Region::Core, Region::Shell, Region::Shell};
    double d[4][4];
    for (int i = 0; i < 4; ++i)
        for (int j = 0; j < 4; ++j)
            d[i][j] =
                i == j
                    ? 0.0
                    : r[i] + r[j] -
                          balanced_overlap(p, r[i], r[j],
                                           region_pair(std::uint8_t(reg[i]), std::uint8_t(reg[j])));
    // corners from the six edge lengths
    const Vec3 p0(0, 0, 0), p1(d[0][1], 0, 0);
    const double x2 = (d[0][2] * d[0][2] - d[1][2] * d[1][2] + d[0][1] * d[0][1]) / (2 * d[0][1]);
    const Vec3 p2(x2, std::sqrt(d[0][2] * d[0][2] - x2 * x2), 0);
    const double x3 = (d[0][3] * d[0][3] - d[1][3] * d[1][3] + d[0][1] * d[0][1]) / (2 * d[0][1]);
    const double y3 =
        (d[0][3] * d[0][3] - d[2][3] * d[2][3] + p2.squaredNorm() - 2 * x3 * p2.x()) / (2 * p2.y());
    const Vec3 p3(x3, y3, std::sqrt(d[0][3] * d[0][3] - x3 * x3 - y3 * y3));
    State s;
    const Vec3 corners[4] = {p0, p1, p2, p3};
    for (int i = 0; i < 4; ++i)
        add_grain(s, corners[i], r[i], reg[i]);
    for (int i = 0; i < 4; ++i)
        for (int j = i + 1; j < 4; ++j)
            ASSERT_NEAR((s.x[i] - s.x[j]).norm(), d[i][j], 1e-12);
    // random velocities with zero total momentum, a fifth of the speed that would open a pair
    const double xi_min = balanced_overlap(p, r[2], r[3], 0);
    const double mstar = s.m[2] * s.m[3] / (s.m[2] + s.m[3]);
    const double vmax = 0.2 * xi_min * std::sqrt(1.5 * p.k_n * std::sqrt(xi_min) / mstar);
    Rng rng(5);
    Vec3 P = Vec3::Zero();
    double M = 0.0;
    for (int i = 0; i < 4; ++i) {
        s.v[i] = vmax * Vec3(rng.uniform(-1, 1), rng.uniform(-1, 1), rng.uniform(-1, 1));
        P += s.m[i] * s.v[i];
        M += s.m[i];
    }
    for (int i = 0; i < 4; ++i)
        s.v[i] -= P / M;
    const double dt = oscillation_step(s, p);
    Simulation sim(std::move(s), p, nullptr, dt, 0.01);
    sim.refresh_forces();
    // the corners balance: no net force on any grain at the start
    for (int i = 0; i < 4; ++i)
        ASSERT_LT(sim.state.f[i].norm(), 1e-12 * p.k_n * 1e-4);
    const EnergyWatch dr = run_and_watch(sim, 10000);
    std::printf("cluster: max |dE| %.3e with U_c, %.3e without; U_c spans %.3e, oscillation "
                "energy %.3e; contacts at least %zu\n",
                dr.with_uc, dr.without_uc, dr.uc_span, dr.oscillation, dr.min_contacts);
    ASSERT_EQ(dr.min_contacts, 6u);
    EXPECT_LT(dr.with_uc, 3e-3 * dr.oscillation);
    EXPECT_GT(dr.without_uc, 0.3 * dr.oscillation);
}

TEST(CohesivePotential, HoldRecordsCountItInTheContactEnergy) {
    // One hold of a cohesive set-up run that stops at its end (max_spin): the record's
    // kinetic + elastic + gravitational is energies().total() of the state it was taken from,
    // cohesive potential included, and that potential is a real part of it.
    OneThread one;
    Scene scene = aggregate_scene();
    scene.spinup.omega0 = 0.6;
    scene.spinup.max_spin = 0.6;
    scene.spinup.hold_time = 0.5;
    PackingReport rep;
    const State packing = obtain_packing(scene, shared_packings(), rep, true);
    RunSetup run = setup_run(scene, packing);
    SpinUpState st;
    spin_to_end(*run.sim, run.spin, st);
    ASSERT_EQ(st.holds.size(), 1u);
    ASSERT_EQ(st.stop_reason, "max_spin");
    ASSERT_EQ(st.escaped, 0u);
    const HoldRecord& h = st.holds.back();
    const Energies e = energies(*run.sim);
    std::printf("hold record: kinetic %.6e, elastic %.6e, gravitational %.6e; energies(): "
                "Hertz %.6e, cohesive %.6e\n",
                h.kinetic, h.elastic, h.gravitational, e.elastic, e.cohesive);
    EXPECT_LT(e.cohesive, -0.1 * e.elastic);
    EXPECT_NEAR(h.kinetic + h.elastic + h.gravitational, e.total(),
                1e-13 * std::abs(e.gravitational));
    EXPECT_NEAR(h.elastic, e.elastic + e.cohesive, 1e-15 * e.elastic);
}

TEST(CorotatingGravity, UndampedCohesiveSpinningBodyKeepsEnergyAndAngularMomentumOverManyHolds) {
    // The prepared 300-grain aggregate with a core (three strengths), direct gravity in the
    // run's corotating scheme (tolerance 3e-4, interval up to 0.1 time units = 356 steps),
    // spun to 0.4 about z through its centre of mass, frictionless. It first settles for
    // three holds with the scene's dashpot (switching cohesion on sets it ringing); then,
    // undamped, it is a Hamiltonian system (Hertz, cohesion, gravity) and a quiet one: all
    // its ~935 contacts stay closed, so the cohesive force never jumps. 20 holds follow.
    OneThread one;
    Scene scene = aggregate_scene();
    // strengths ten times the study's: frictionless grains held by the study's cohesion
    // rearrange in some packings (model 5's 300-grain packing opened two thirds of its
    // contacts), and a contact that opens makes the cohesive force jump
    scene.cohesion.shell = 1.0;
    scene.cohesion.interface = 0.7;
    scene.cohesion.core = 0.5;
    PackingReport rep;
    const State packing = obtain_packing(scene, shared_packings(), rep, true);
    RunSetup run = setup_run(scene, packing);
    Simulation& sim = *run.sim;
    ASSERT_EQ(sim.gravity_scheme, GravityScheme::Corotating);
    ASSERT_GT(sim.gravity_tolerance, 0.0);
    const double damping = sim.contact.gamma_n;
    ASSERT_GT(damping, 0.0);
    make_conservative(sim);
    const double spin = 0.4;
    const std::vector<std::uint8_t> all(sim.state.size(), 1);
    spin_up(sim.state, all, measure_body(sim.state, all).com, spin);
    sim.spin_frame();
    sim.contact.gamma_n = damping;
    sim.advance(3 * run.spin.hold_steps);
    sim.contact.gamma_n = 0.0;

    const Energies e0 = energies(sim);
    const double U0 = std::abs(e0.gravitational);
    const double L0 = e0.angular_momentum.norm();
    const int holds = 20, per_hold = 10;
    const std::uint64_t chunk = run.spin.hold_steps / per_hold;
    double dE = 0.0, dL = 0.0, dE_first = 0.0, dL_first = 0.0;
    double contact_energy = 0.0; // mean Hertz + |U_c|: the energy of the contact network
    std::size_t min_contacts = ~std::size_t(0), max_contacts = 0;
    int max_every = 0;
    const auto t0 = std::chrono::steady_clock::now();
    for (int k = 0; k < holds * per_hold; ++k) {
        sim.advance(chunk);
        const Energies e = energies(sim);
        dE = std::max(dE, std::abs(e.total() - e0.total()) / U0);
        dL = std::max(dL, (e.angular_momentum - e0.angular_momentum).norm() / L0);
        if (k < per_hold)
            dE_first = dE, dL_first = dL;
        contact_energy += e.elastic - e.cohesive;
        min_contacts = std::min(min_contacts, sim.stats.contacts);
        max_contacts = std::max(max_contacts, sim.stats.contacts);
        max_every = std::max(max_every, sim.gravity_every);
    }
    const double wall =
        std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    contact_energy /= double(holds * per_hold);
    const double spin_end = measure_body(sim.state, all).omega.z();
    std::printf("corotating, spin %.2f, %d holds of %llu steps (%.1f s): max |dE|/|U0| %.3e "
                "(first hold %.3e; %.3e of the contact energy %.3e), max |dL|/|L0| %.3e (first "
                "hold %.3e); spin at the end %.5f, contacts %zu-%zu, gravity interval up to %d "
                "steps\n",
                spin, holds, static_cast<unsigned long long>(run.spin.hold_steps), wall, dE,
                dE_first, dE * U0 / contact_energy, contact_energy, dL, dL_first, spin_end,
                min_contacts, max_contacts, max_every);
    RecordProperty("dE_max", std::to_string(dE));
    RecordProperty("dL_max", std::to_string(dL));
    // the body stayed a body, spinning, and its gravity was really held
    EXPECT_GT(min_contacts, 2 * sim.state.size());
    EXPECT_NEAR(spin_end, spin, 0.02 * spin); // 0.4047: the strong cohesion pulls the body in
    EXPECT_GT(max_every, 100); // the gravity was held for long intervals (243 steps measured)
    // Measured (this packing, one thread): max |dE|/|U0| 7.0e-6 (2e-3 of the contact energy),
    // growing about linearly from 8e-7 after the first hold; max |dL|/|L0| 4.4e-4, growing by
    // ~2e-5 a hold, nearly all of it across the spin axis. The same body in the impulse scheme
    // with gravity every step keeps both to round-off (8e-13 and 4e-15): everything above is
    // the held gravity's. Both errors shrink with the interval (at 89 steps: 7e-7 and 1.1e-4).
    // The drift of L comes from turning the held gravity at I^-1 L with the grains' own spins
    // included: frictionless grains keep their spin while the body precesses, so the frame
    // turns slightly off the mass distribution's rotation, a steady torque (turned at the
    // orbital spin alone, the same run keeps |dL|/|L0| at a bounded 4e-5). Bounds: three
    // times the measured values; a frame not turned at all gives |dL|/|L0| of order 0.1.
    // Model 5 (the packing of preparation.mu 0.3, the springs' twirl; strengths ten times the
    // study's, 2026-12-24): max |dE|/|U0| 5.9e-5 (5.6e-4 of the contact energy), max |dL|/|L0|
    // 2.8e-4, contacts 930-931, intervals up to 243 steps. Bounds: about 3.4 and 5 times those
    // (the held gravity not turned, on this body: 1.2e-3 and 1.4e-2, intervals of 3 steps).
    EXPECT_LT(dE, 2e-4);
    EXPECT_LT(dL, 1.5e-3);
}
