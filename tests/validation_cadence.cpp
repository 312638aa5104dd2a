// Gravity at its own cadence (docs/model.md section 4): the impulse error estimate behind
// gravity.accuracy, checked on a two-body circular orbit integrated by the engine's
// step with gravity kicks K contact steps apart; and the corotating scheme, which on the
// same orbit holds gravity exactly however long the interval.

#include "engine/grains.hpp"
#include "engine/gravity.hpp"
#include "engine/simulation.hpp"
#include "pipeline/run/run.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <memory>

using namespace rubble;

namespace {

/// Two equal masses a distance 1 apart, orbiting at angular rate omega on the circular
/// orbit of continuous gravity, stepped with gravity kicks tau = K dt apart for `orbits`
/// orbits. Returns the
/// effective strength of gravity, GM_eff / GM - 1, from Kepler's third law n^2 a^3 =
/// G M_eff, with the mean motion n from the angle swept and the semi-major axis a from
/// the extreme separations at the kicks (where the kicked orbit's vertices lie).
double effective_gravity_excess(double omega, double tau, int K, double orbits,
                                GravityScheme scheme = GravityScheme::Impulse,
                                double* radial_range = nullptr) {
    const double G = kG, d = 1.0;
    const double M = omega * omega * d * d * d / G;
    const double x = omega * tau, dt = tau / K;
    State s;
    s.add(Vec3(0.5 * d, 0.0, 0.0), 1e-3, 0.5 * M, 0);
    s.add(Vec3(-0.5 * d, 0.0, 0.0), 1e-3, 0.5 * M, 1);
    s.v[0] = Vec3(0.0, 0.5 * omega * d, 0.0);
    s.v[1] = -s.v[0];
    s.w[0] = s.w[1] = Vec3(0.0, 0.0, omega); // locked: I^-1 L is the orbit's rate exactly
    ContactParams p;  // k_n = 0: no contacts, and no contact stability limit
    Simulation sim(std::move(s), p, std::make_unique<DirectGravity>(G), dt, 0.0);
    sim.gravity_every = K;
    sim.gravity_scheme = scheme;
    const long blocks = long(std::ceil(orbits * 2.0 * M_PI / x));
    double rmin = d, rmax = d, angle = 0.0;
    Vec3 prev = sim.state.x[0] - sim.state.x[1];
    for (long b = 0; b < blocks; ++b) {
        sim.advance(std::uint64_t(K));
        const Vec3 sep = sim.state.x[0] - sim.state.x[1];
        rmin = std::min(rmin, sep.norm());
        rmax = std::max(rmax, sep.norm());
        angle += std::atan2(prev.cross(sep).z(), prev.dot(sep));
        prev = sep;
    }
    if (radial_range) *radial_range = (rmax - rmin) / d;
    const double n = angle / sim.time, a = 0.5 * (rmin + rmax);
    return n * n * a * a * a / (G * M) - 1.0;
}

} // namespace

TEST(GravityCadence, KickedOrbitFeelsGravityStrongerByOmegaTauSquaredOverTwelve) {
    // The orbit starts with the continuous circular velocity, so the kicked orbit is
    // eccentric by about x^2 / 4, which changes the measured excess by a relative O(x^2)
    // (3.6 % at x = 0.2): the range that matters, accuracy <= 1e-3 or x <= 0.11, is tested.
    for (const double x : {0.05, 0.1, 0.15}) {
        const double predicted = x * x / 12.0;
        const double measured = effective_gravity_excess(1.0, x, 10, 6.0);
        EXPECT_NEAR(measured / predicted, 1.0, 0.03) << "Omega tau = " << x;
    }
}

TEST(GravityCadence, IntervalFromAccuracyMeetsTheBound) {
    // A body spinning at spin (here the orbit's own rate) with gravity kicks
    // gravity_interval(accuracy, spin) apart feels gravity too strong by `accuracy`.
    for (const double spin : {1.2, 2.0}) {
        for (const double accuracy : {1e-4, 1e-3}) {
            const double tau = gravity_interval(accuracy, spin);
            const double measured = effective_gravity_excess(spin, tau, 10, 6.0);
            EXPECT_NEAR(measured / accuracy, 1.0, 0.03) << "spin " << spin << ", accuracy " << accuracy;
        }
    }
    // below sqrt(4/3) the surface orbit sets the interval
    EXPECT_DOUBLE_EQ(gravity_interval(1e-4, 0.5), gravity_interval(1e-4, std::sqrt(4.0 / 3.0)));
}

TEST(GravityCadence, EveryFromSceneTakesTheTighterBoundAndHonoursAnExplicitValue) {
    Scene s;
    s.spinup.max_spin = 2.0;
    s.gravity.accuracy = 1e-4;
    s.gravity.kick_limit = 100.0; // out of the way
    const double dt = 1e-4;
    const double tau = std::sqrt(12.0 * 1e-4) / 2.0;
    EXPECT_EQ(gravity_every(s, dt), int(std::floor(tau / dt)));
    // the surface orbit bounds Omega from below
    s.spinup.max_spin = 0.5;
    EXPECT_EQ(gravity_every(s, dt), int(std::floor(std::sqrt(12.0 * 1e-4 / (4.0 / 3.0)) / dt)));
    // the resonance bound: at most kick_limit contact durations, steps_per_contact steps each
    s.gravity.kick_limit = 0.5;
    s.time.steps_per_contact = 30;
    EXPECT_EQ(gravity_every(s, dt), 15);
    s.time.steps_per_contact = 41;
    EXPECT_EQ(gravity_every(s, dt), 20);
    s.gravity.every = 7;
    EXPECT_EQ(gravity_every(s, dt), 7);
    s.gravity.every = 0;
    EXPECT_EQ(gravity_every(s, 1.0), 1) << "at least one step";
}

TEST(GravityCadence, CorotatingHoldKeepsARigidlyTurningOrbitExactAtAnyInterval) {
    // A circular orbit turns rigidly, so gravity turned with I^-1 L is the exact force, and
    // only the error of the fine step dt remains, the same order as leapfrog's own with
    // gravity every step ((Omega dt)^2 / 12 = 2e-6 here), at an interval where the impulse
    // scheme is far off: Omega tau = 0.5 (12 evaluations per orbit) with K = 100, where the
    // impulse excess is about (0.5)^2 / 12 = 2e-2.
    const double x = 0.5;
    double r_every = 0.0, r_corot = 0.0, r_imp = 0.0;
    const double every =
        effective_gravity_excess(1.0, x / 100, 1, 3.0, GravityScheme::Impulse, &r_every);
    const double corot =
        effective_gravity_excess(1.0, x, 100, 3.0, GravityScheme::Corotating, &r_corot);
    const double imp = effective_gravity_excess(1.0, x, 100, 3.0, GravityScheme::Impulse, &r_imp);
    std::printf("every step:            excess %+.3e, radial range %.3e\n", every, r_every);
    std::printf("corotating, K = 100:   excess %+.3e, radial range %.3e\n", corot, r_corot);
    std::printf("impulse,    K = 100:   excess %+.3e, radial range %.3e\n", imp, r_imp);
    EXPECT_LT(std::abs(corot - every), 1e-5);
    EXPECT_LT(r_corot, 1e-4) << "the orbit stays circular";
    EXPECT_GT(imp, 1e-2) << "the comparison: impulse kicks this far apart are far off";
    EXPECT_GT(r_imp, 1e-2);
}
