// Numerical stability under stress (issue 7): the step size against the energy error of
// an undamped cluster, spins far beyond failure, cohesion five times the study's
// strongest, grains shot in at several times the escape speed, a long undamped run. In
// each case the run either stays accurate or stops with the engine's own error naming
// what went wrong; never a non-finite number in a result, never a silently wrong one.
// The figures printed here are the ones bench/RESULTS.md quotes.

#include "engine/diagnostics.hpp"
#include "tests/support.hpp"
#include "engine/measure.hpp"
#include "engine/random.hpp"
#include "engine/spinup.hpp"
#include "engine/timestep.hpp"
#include "pipeline/run/run.hpp"
#include "pipeline/scene/setup.hpp"

#include <gtest/gtest.h>
#include <omp.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <string>
#include <vector>

using namespace rubble;
using rubble::test::OneThread;
using rubble::test::Threads;
using rubble::test::shared_packings;

namespace {


/// Random velocities, each component uniform in [-dv, dv].
void stir(State& s, std::uint64_t seed, double dv) {
    Rng rng(seed);
    for (std::size_t i = 0; i < s.size(); ++i)
        s.v[i] = Vec3(rng.uniform(-dv, dv), rng.uniform(-dv, dv), rng.uniform(-dv, dv));
}

/// Undamped, frictionless, cohesionless settings: kinetic + Hertz + gravity is conserved.
ContactSettings conservative(double steps_per_contact) {
    ContactSettings cs;
    cs.restitution = 1.0;
    cs.mu = 0.0;
    cs.mu_r = 0.0;
    cs.sigma_yy = 0.0;
    cs.steps_per_contact = steps_per_contact;
    return cs;
}

struct EnergyRun {
    double max_err = 0.0;     ///< max |E - E0| / mean elastic energy
    double max_err_u = 0.0;   ///< max |E - E0| / |U0|
    double first = 0.0;       ///< max |E - E0| / |U0| over the first tenth
    double last = 0.0;        ///< ... over the last tenth
    double drift = 0.0;       ///< least-squares slope of (E - E0)/|U0| over the run, times its length
    double mean_contacts = 0.0;
    long steps = 0;
    std::string error;        ///< the engine's message if it stopped the run
};

/// The conservative 120-grain cluster of validation_conservation, stirred, run for
/// simulated time t_end at the given steps per contact (or dt_factor times that step).
EnergyRun energy_run(double spc, double t_end, double dt_factor = 1.0) {
    auto sim = make_ball(120, 7, conservative(spc), true);
    sim->dt *= dt_factor;
    const double vesc = escape_speed(kG, packing_scales(sim->state).total_mass, 1.0);
    stir(sim->state, 99, 0.01 * vesc);
    const Energies e0 = energies(*sim);
    const double E0 = e0.total(), U0 = std::abs(e0.gravitational);
    EnergyRun out;
    out.steps = long(std::ceil(t_end / sim->dt));
    const long every = std::max(1L, out.steps / 2000);
    std::vector<double> t, dE;
    double el = 0.0, ct = 0.0;
    try {
        for (long k = 0; k < out.steps; ++k) {
            sim->step();
            if ((k + 1) % every == 0) {
                const Energies e = energies(*sim);
                t.push_back(sim->time);
                dE.push_back((e.total() - E0) / U0);
                el += e.elastic;
                ct += double(sim->stats.contacts);
            }
        }
    } catch (const SimulationError& e) {
        out.error = e.what();
    }
    const std::size_t n = dE.size();
    if (n == 0) return out;
    double mx = 0.0;
    for (double d : dE) mx = std::max(mx, std::abs(d));
    out.max_err_u = mx;
    out.max_err = mx * U0 / (el / double(n));
    out.mean_contacts = ct / double(n);
    const std::size_t tenth = std::max<std::size_t>(1, n / 10);
    for (std::size_t k = 0; k < tenth; ++k) {
        out.first = std::max(out.first, std::abs(dE[k]));
        out.last = std::max(out.last, std::abs(dE[n - 1 - k]));
    }
    double tm = 0.0, em = 0.0;
    for (std::size_t k = 0; k < n; ++k) tm += t[k], em += dE[k];
    tm /= double(n), em /= double(n);
    double sxy = 0.0, sxx = 0.0;
    for (std::size_t k = 0; k < n; ++k) sxy += (t[k] - tm) * (dE[k] - em), sxx += (t[k] - tm) * (t[k] - tm);
    out.drift = sxx > 0.0 ? sxy / sxx * (t.back() - t.front()) : 0.0;
    return out;
}

/// A prepared N = 300 aggregate of the test scenes (packing shared with the other tests).
Scene small_scene(double cohesion, double omega0, double max_spin, double hold_time) {
    Scene s;
    s.particles = 300;
    s.cohesion = {cohesion, cohesion, cohesion};
    s.spinup.omega0 = omega0;
    s.spinup.max_spin = max_spin;
    s.spinup.hold_time = hold_time;
    return s;
}

/// Every number of every hold record is finite.
void expect_finite_holds(const std::vector<HoldRecord>& holds) {
    for (const HoldRecord& h : holds) {
        for (double v : {h.time, h.imposed_spin, h.measured_spin, h.a1, h.a2, h.a3, h.eps,
                         h.mass_fraction, h.kinetic, h.elastic, h.gravitational, h.max_overlap})
            EXPECT_TRUE(std::isfinite(v)) << "hold " << h.hold << " has a non-finite field";
    }
}

} // namespace

TEST(StabilityMap, EnergyErrorOfUndampedClusterFallsAsTheSquareOfTheStepAndTheGuardRefusesTheUnstable) {
    // The study's stiffness (contact.overlap 0.002), Hertz + gravity, no damping: the map of
    // steps per contact against the energy error over the same simulated time.
    OneThread one;
    auto probe = make_ball(120, 7, conservative(30), true);
    const double dt30 = probe->dt;
    const double lim = stable_time_step(probe->state, probe->contact, probe->guards.max_overlap);
    const double t_end = 6000 * dt30;
    std::printf("stability map: 120-grain undamped cluster, overlap 0.002, simulated time %.3g; "
                "stability limit dt %.4g = %.2f steps per contact\n",
                t_end, lim, 30.0 * dt30 / lim);
    std::printf("%8s %10s %8s %14s %14s %12s %9s  %s\n", "spc", "dt", "steps", "max|dE|/E_el",
                "max|dE|/|U|", "drift/|U|", "contacts", "outcome");
    std::vector<double> spcs{5, 7.5, 10, 15, 20, 30, 60};
    std::vector<EnergyRun> runs;
    for (double spc : spcs) {
        runs.push_back(energy_run(spc, t_end));
        const EnergyRun& r = runs.back();
        std::printf("%8.1f %10.4g %8ld %14.3e %14.3e %12.3e %9.1f  %s\n", spc, dt30 * 30.0 / spc,
                    r.steps, r.max_err, r.max_err_u, r.drift, r.mean_contacts,
                    r.error.empty() ? "ran" : r.error.c_str());
        EXPECT_TRUE(r.error.empty()) << "spc " << spc << ": " << r.error;
        EXPECT_GT(r.mean_contacts, 10.0);
    }
    // Second order: halving the step (10 -> 20, 15 -> 30) cuts the error by about 4; the
    // contacts open and close (Hertz is only C^1 at contact), so allow down to 2.5.
    EXPECT_GT(runs[2].max_err / runs[4].max_err, 2.5);
    EXPECT_GT(runs[3].max_err / runs[5].max_err, 2.5);
    // At the default 30 steps per contact the error is a small fraction of the contact
    // energy in play, and even at the scene's smallest allowed value (5) it stays bounded.
    EXPECT_LT(runs[5].max_err, 1e-2);
    EXPECT_LT(runs[0].max_err, 0.5);
    // Past the stability limit the engine refuses the step, naming the limit.
    auto sim = make_ball(120, 7, conservative(30), true);
    sim->dt = 1.01 * lim;
    try {
        sim->check_time_step();
        FAIL() << "a step above the stability limit was accepted";
    } catch (const std::invalid_argument& e) {
        std::printf("dt = 1.01 x limit: refused: %s\n", e.what());
        EXPECT_NE(std::string(e.what()).find("stability limit"), std::string::npos);
    }
    // Just below the limit (the limit is taken at the 5 % overlap guard, so the actual
    // contacts are far from it): the run is stable or stops by a guard, never non-finite.
    const EnergyRun edge = energy_run(30, t_end, 0.99 * lim / dt30);
    std::printf("dt = 0.99 x limit (%.2f steps per contact): max|dE|/E_el %.3e, max|dE|/|U| %.3e, %s\n",
                30.0 * dt30 / (0.99 * lim), edge.max_err, edge.max_err_u,
                edge.error.empty() ? "ran" : edge.error.c_str());
    EXPECT_TRUE(std::isfinite(edge.max_err_u));
}

TEST(LongUndampedRun, EnergyDriftStaysBelowTheBoundedOscillationOver20000ContactDurations) {
    // 600 000 steps at the default 30 per contact (20 000 contact durations, 100 times the
    // stability map's runs): the drift of the energy against its oscillation.
    OneThread one;
    auto probe = make_ball(120, 7, conservative(30), true);
    const EnergyRun r = energy_run(30, 600000 * probe->dt);
    std::printf("long undamped run: %ld steps, max|dE|/|U| %.3e (first tenth %.3e, last tenth "
                "%.3e), fitted drift over the run %.3e of |U|, max|dE| / E_el %.3e\n",
                r.steps, r.max_err_u, r.first, r.last, r.drift, r.max_err);
    ASSERT_TRUE(r.error.empty()) << r.error;
    // Measured: a slow growth of 1.5e-5 |U| over the run, 1.5 times the size of the
    // oscillation (leapfrog's bounded-error guarantee needs a smooth force; Hertz's
    // xi^{3/2} is not smooth where contacts open and close). Bounded here at 3 times the
    // oscillation and 1e-4 |U|: a real instability would grow far past both.
    EXPECT_LT(std::abs(r.drift), 3.0 * r.max_err_u);
    EXPECT_LT(std::abs(r.drift), 1e-4);
    EXPECT_LT(r.last, 3.0 * r.first + 1e-8);
    EXPECT_LT(r.max_err, 1e-2);
}

TEST(SpinFarBeyondFailure, AggregateSpunToThreeTimesItsLimitFailsWithFiniteResults) {
    // N = 300, cohesion 0.1 (critical spin ~1.2), started at 3.5: it flies apart; grains
    // escape and are removed, the main body is what is left.
    OneThread one;
    const Scene s = small_scene(0.1, 3.5, 3.52, 0.5);
    PackingReport rep;
    RunSetup run = setup_run(s, obtain_packing(s, shared_packings(), rep, true));
    SpinUpState st;
    const std::string error = spin_to_end(*run.sim, run.spin, st);
    const CriticalSpin cs = analyze_holds(st.holds, run.spin.failure);
    const BodyCensus c = census(*run.sim, st.initial_mass);
    std::printf("spin 3.5: %s; %zu holds, failed %d (%s) at hold %d, critical spin %.4f, main "
                "body mass fraction %.4f, fragments %zu, escaped %llu, max overlap %.3g\n",
                error.empty() ? "ran to its stop" : error.c_str(), st.holds.size(), cs.failed,
                cs.failure_mode.c_str(), cs.failure_hold, cs.critical_spin, c.mass_fraction,
                c.fragments, static_cast<unsigned long long>(st.escaped), run.sim->stats.max_overlap);
    expect_finite_holds(st.holds);
    ASSERT_TRUE(error.empty()) << error;
    EXPECT_TRUE(cs.failed);
    // It fails in its very first hold, so its "critical spin" is only the spin of what is
    // left of the main body then, not a critical spin: a reader must check that the
    // failure hold is after the first (bench accuracy marks such a case).
    EXPECT_EQ(cs.failure_hold, 0);
    EXPECT_EQ(cs.critical_hold, 0);
    EXPECT_LT(cs.critical_spin, s.spinup.omega0);
    EXPECT_LT(c.mass_fraction, 0.9);
    EXPECT_TRUE(std::isfinite(cs.critical_spin) && std::isfinite(cs.eps_at_critical));
}

TEST(StrongCohesion, FiveTimesTheStrongestCohesionHoldsTogetherWithinTheOverlapGuard) {
    // Cohesion 2.5 (5 x the study's strongest core, 0.5) on a packing made without it: the
    // cohesive pull (~20 x the central gravitational contact force) snaps the grains
    // deeper together; the dashpot damps it. The run must stay finite and the body whole.
    OneThread one;
    const Scene s = small_scene(2.5, 1.0, 1.0 + 3.5 * 0.0055, 0.5);
    PackingReport rep;
    RunSetup run = setup_run(s, obtain_packing(s, shared_packings(), rep, true));
    SpinUpState st;
    std::string error;
    double worst_overlap = 0.0;
    try {
        while (!st.finished) {
            advance_spinup(*run.sim, run.spin, st, 200);
            worst_overlap = std::max(worst_overlap, run.sim->stats.max_overlap);
        }
    } catch (const SimulationError& e) {
        error = e.what();
    }
    const CriticalSpin cs = analyze_holds(st.holds, run.spin.failure);
    std::printf("cohesion 2.5: %s; %zu holds, spin %.5f (imposed %.5f), eps %.4f, mass fraction "
                "%.4f, largest overlap %.4f of a radius (guard %.2f), failed %d\n",
                error.empty() ? "ran to its stop" : error.c_str(), st.holds.size(),
                st.holds.empty() ? NAN : st.holds.back().measured_spin,
                st.holds.empty() ? NAN : st.holds.back().imposed_spin,
                st.holds.empty() ? NAN : st.holds.back().eps,
                st.holds.empty() ? NAN : st.holds.back().mass_fraction, worst_overlap,
                run.sim->guards.max_overlap, cs.failed);
    expect_finite_holds(st.holds);
    ASSERT_TRUE(error.empty()) << error;
    ASSERT_EQ(st.holds.size(), 4u);
    EXPECT_FALSE(cs.failed);
    EXPECT_EQ(st.holds.back().mass_fraction, 1.0);
    // the body follows the staircase (far below its limit, Drucker-Prager ~3.7)
    EXPECT_NEAR(st.holds.back().measured_spin, st.holds.back().imposed_spin, 3 * 0.0055);
    EXPECT_LT(worst_overlap, run.sim->guards.max_overlap);
}

TEST(Projectiles, GrainsShotInRunWhenHertzPredictsTheOverlapBelowTheGuardAndStopByItAbove) {
    // Four grains of the mean size shot radially into the prepared N = 300 aggregate from
    // 1.6 R at k times the surface escape speed, at the default stiffness (overlap 0.002)
    // and 8x stiffer (0.0005). The Hertz maximum overlap of a mean pair at the impact speed,
    // (5 m* v^2 / (4 k_n))^{2/5} over the mean radius, says which impacts the contacts can
    // take: well below the 5 % guard the run must complete, finite and momentum-conserving;
    // well above it the engine must stop naming the pair and the overlap.
    OneThread one;
    const Scene base = small_scene(0.1, 0.0, 0.1, 0.5);
    PackingReport rep;
    const State packing = obtain_packing(base, shared_packings(), rep, true);
    struct Shot { double k, overlap; };
    int ran = 0, stopped = 0;
    for (const Shot shot : {Shot{1, 0.002}, Shot{2, 0.002}, Shot{3, 0.002}, Shot{10, 0.002},
                            Shot{30, 0.002}, Shot{3, 0.0005}, Shot{10, 0.0005}}) {
        Scene s = base;
        s.contact.overlap = shot.overlap;
        // direct summation: its pair forces are equal and opposite bit for bit, so momentum
        // is conserved to round-off (the tree's is to its force error, about 1e-5)
        s.gravity.method = "direct";
        RunSetup run = setup_run(s, packing);
        Simulation& sim = *run.sim;
        State& st = sim.state;
        double rmean = 0.0, mmean = 0.0;
        for (std::size_t i = 0; i < st.size(); ++i) rmean += st.r[i], mmean += st.m[i];
        rmean /= double(st.size());
        mmean /= double(st.size());
        const double vesc = escape_speed(kG, packing_scales(st).total_mass, 1.0);
        const Vec3 dirs[4] = {Vec3(1, 0, 0), Vec3(0, -1, 0), Vec3(0, 0.6, 0.8), Vec3(-0.8, 0, -0.6)};
        const std::uint32_t n0 = std::uint32_t(st.size());
        for (int p = 0; p < 4; ++p) {
            const std::size_t slot = st.add(1.6 * dirs[p], rmean, mmean, n0 + std::uint32_t(p));
            st.v[slot] = -shot.k * vesc * dirs[p];
        }
        sim.forces_valid = sim.gravity_valid = false;
        // impact speed: launch speed plus the fall from 1.6 R to the surface
        const double v_imp = vesc * std::sqrt(shot.k * shot.k + 1.0 - 1.0 / 1.6);
        const double predicted = hertz_max_overlap(0.5 * mmean, sim.contact.k_n, v_imp) / rmean;
        const Energies e0 = energies(sim);
        std::string error;
        const std::uint64_t steps = std::uint64_t(std::ceil(1.5 / (shot.k * vesc) / sim.dt)) + 2000;
        double peak = 0.0; // largest overlap over the run
        try {
            for (std::uint64_t k = 0; k < steps; ++k) {
                sim.step();
                peak = std::max(peak, sim.stats.max_overlap);
            }
        } catch (const SimulationError& e) {
            error = e.what();
            peak = std::max(peak, sim.stats.max_overlap);
        }
        const Energies e1 = energies(sim);
        const double dP = (e1.momentum - e0.momentum).norm() / e0.momentum.norm();
        bool finite = true;
        for (std::size_t i = 0; i < st.size(); ++i)
            finite = finite && st.x[i].allFinite() && st.v[i].allFinite() && st.w[i].allFinite();
        std::printf("projectiles at %g v_esc (impact %.3g), overlap %g: Hertz overlap %.4f of the "
                    "mean radius; %s; %llu steps, peak overlap %.4f, |dP|/|P0| %.2e\n",
                    shot.k, v_imp, shot.overlap, predicted, error.empty() ? "ran" : error.c_str(),
                    static_cast<unsigned long long>(sim.step_count), peak, dP);
        EXPECT_LT(dP, 1e-9);
        if (error.empty()) {
            ++ran;
            EXPECT_TRUE(finite);
            EXPECT_LT(peak, sim.guards.max_overlap);
            EXPECT_GT(peak, 1e-3); // the grains did hit
            EXPECT_LT(predicted, 1.5 * sim.guards.max_overlap) << "a run past the guard";
        } else {
            ++stopped;
            EXPECT_NE(error.find("overlap of particles"), std::string::npos) << error;
            EXPECT_NE(error.find("above the limit"), std::string::npos) << error;
            EXPECT_GT(predicted, 0.5 * sim.guards.max_overlap) << "stopped though Hertz says it fits";
        }
    }
    EXPECT_GT(ran, 0);
    EXPECT_GT(stopped, 0);
}
