// The step guards (docs/model.md section 5): the refusal of an unstable step, the runaway-
// overlap stop and the non-finite-state stop, each naming what went wrong.

#include "engine/gravity.hpp"
#include "tests/support.hpp"
#include "engine/simulation.hpp"
#include "engine/timestep.hpp"

#include <gtest/gtest.h>
#include <omp.h>

#include <cmath>
#include <cstring>
#include <functional>
#include <sstream>
#include <string>

using namespace rubble;
using rubble::test::OneThread;
using rubble::test::Threads;
using rubble::test::shared_packings;

namespace {

State pair_at(double d, std::uint32_t id0, std::uint32_t id1, double r = 0.05) {
    const double m = 4.0 / 3.0 * M_PI * r * r * r / 0.63;
    State s;
    s.add(Vec3::Zero(), r, m, id0);
    s.add(Vec3(d, 0.0, 0.0), r, m, id1);
    return s;
}

ContactParams params(double k_n, double gamma_n) {
    ContactParams p;
    p.k_n = k_n;
    p.gamma_n = gamma_n;
    return p;
}

std::string formatted(double x) { // as the engine prints it
    std::ostringstream o;
    o.precision(6);
    o << x;
    return o.str();
}

bool contains(const std::string& s, const std::string& what) {
    return s.find(what) != std::string::npos;
}

} // namespace

TEST(TimeStepGuard, ConstructorRefusesStepAboveStabilityLimitAndNamesTheLimit) {
    const State s = pair_at(0.2, 0, 1);
    const ContactParams p = params(1e5, 0.01);
    const double lim = stable_time_step(s, p, Guards{}.max_overlap);
    ASSERT_GT(lim, 0.0);
    try {
        Simulation sim(s, p, nullptr, 1.5 * lim, 0.01);
        FAIL() << "a step of 1.5 x the stability limit was accepted";
    } catch (const std::invalid_argument& e) {
        const std::string m = e.what();
        EXPECT_TRUE(contains(m, "stability limit")) << m;
        EXPECT_TRUE(contains(m, formatted(lim))) << m << " (limit " << formatted(lim) << ")";
    }
    EXPECT_NO_THROW(Simulation(s, p, nullptr, 0.99 * lim, 0.01));
    EXPECT_THROW(Simulation(s, p, nullptr, 0.0, 0.01), std::invalid_argument);
    EXPECT_THROW(Simulation(s, p, nullptr, NAN, 0.01), std::invalid_argument);
}

TEST(TimeStepGuard, CheckTimeStepRefusesAStepRaisedAfterConstruction) {
    const State s = pair_at(0.2, 0, 1);
    const ContactParams p = params(1e5, 0.01);
    Simulation sim(s, p, nullptr, 1e-6, 0.01);
    const double lim = stable_time_step(s, p, sim.guards.max_overlap);
    sim.dt = 2.0 * lim;
    EXPECT_THROW(sim.check_time_step(), std::invalid_argument);
    sim.dt = 0.5 * lim;
    EXPECT_NO_THROW(sim.check_time_step());
}

TEST(TimeStepGuard, TheConstructorChecksTheStepAtTheGuardsItIsGiven) {
    // A deeper overlap guard linearises the Hertz spring stiffer, so its limit is lower: a
    // step between the two limits passes at the default guard and is refused at the deeper
    // one when the guards come with the construction (they used to be set after it, unchecked).
    const State s = pair_at(0.2, 0, 1);
    const ContactParams p = params(1e5, 0.01);
    const double lim_default = stable_time_step(s, p, Guards{}.max_overlap);
    const double lim_deep = stable_time_step(s, p, 0.2);
    ASSERT_LT(lim_deep, lim_default);
    const double dt = 0.5 * (lim_deep + lim_default);
    EXPECT_NO_THROW(Simulation(s, p, nullptr, dt, 0.01));
    try {
        Simulation sim(s, p, nullptr, dt, 0.01, Guards{.max_overlap = 0.2});
        FAIL() << "a step above the limit at the given guard was accepted";
    } catch (const std::invalid_argument& e) {
        const std::string m = e.what();
        EXPECT_TRUE(contains(m, "overlap limit 0.2 ")) << m;
        EXPECT_TRUE(contains(m, formatted(lim_deep))) << m;
    }
    const Simulation sim(s, p, nullptr, 0.9 * lim_deep, 0.01, Guards{.max_overlap = 0.2});
    EXPECT_EQ(sim.guards.max_overlap, 0.2);
}

TEST(TimeStepGuard, UndampedNormalLimitIsTwoOverOmegaAtTheOverlapLimit) {
    const State s = pair_at(0.2, 0, 1);
    ContactParams p = params(1e5, 0.0);
    p.mu = 0.0;
    p.mu_r = 0.0;
    const double xi = 0.05 * s.r[0], mstar = 0.5 * s.m[0];
    const double omega = std::sqrt(1.5 * p.k_n * std::sqrt(xi) / mstar);
    EXPECT_NEAR(stable_time_step(s, p, 0.05) * omega, 2.0, 1e-12);
}

TEST(TimeStepGuard, LeapfrogTurnsUnstableJustAboveTheLimitAndNotBelow) {
    // A pair held by cohesion at exactly the overlap limit (5 % of the radius), where the
    // limit linearizes the Hertz spring; undamped, frictionless. Kicked by 1e-3 of the
    // overlap, the oscillation stays small at 0.97 x the limit and explodes at 1.03 x.
    OneThread one_thread;
    const double r = 0.05, xi0 = 0.05 * r;
    ContactParams p = params(1e5, 0.0);
    p.mu = 0.0;
    p.mu_r = 0.0;
    const double fc = p.k_n * std::pow(xi0, 1.5);
    p.sigma_yy = {fc / (M_PI * r * r), 0.0, 0.0}; // 2 pi r^4 / (2 r^2) sigma = f_c
    const double lim = stable_time_step(pair_at(1.0, 0, 1, r), p, 0.05);
    auto amplitude = [&](double factor) {
        Simulation sim(pair_at(2.0 * r - xi0 * (1.0 + 1e-3), 0, 1, r), p, nullptr, 0.5 * lim, 0.01);
        sim.guards.max_overlap = 1.0;
        sim.dt = factor * lim;
        double worst = 0.0;
        try {
            for (int k = 0; k < 2000; ++k) {
                sim.step();
                const double xi = 2.0 * r - (sim.state.x[0] - sim.state.x[1]).norm();
                worst = std::max(worst, std::abs(xi - xi0) / xi0);
                if (worst > 1.0) break; // separated or crushed: unstable
            }
        } catch (const SimulationError&) {
            worst = INFINITY;
        }
        return worst;
    };
    EXPECT_LT(amplitude(0.97), 1e-2);
    EXPECT_GT(amplitude(1.03), 1.0);
}

namespace {
/// Soft contacts and a head-on speed far above what they can take (ids 7 and 42).
std::unique_ptr<Simulation> head_on_pair(std::unique_ptr<Gravity> g) {
    const ContactParams p = params(1e3, 0.0);
    const double r = 0.05, v = 5.0;
    State s = pair_at(2.0 * r + 1e-4, 7, 42, r);
    s.v[0] = Vec3(0.5 * v, 0.0, 0.0);
    s.v[1] = Vec3(-0.5 * v, 0.0, 0.0);
    const double mstar = 0.5 * s.m[0];
    EXPECT_GT(hertz_max_overlap(mstar, p.k_n, v), 0.2 * r); // it would reach 20 % and more
    const double dt = std::min(hertz_duration(mstar, p.k_n, v) / 100.0,
                               0.5 * stable_time_step(s, p, 0.05));
    return std::make_unique<Simulation>(std::move(s), p, std::move(g), dt, 0.1 * r);
}
} // namespace

TEST(OverlapGuard, RunawayOverlapStopsNamingStepParticlesAndOverlap) {
    OneThread one_thread;
    auto owner = head_on_pair(nullptr);
    Simulation& sim = *owner;
    double last_ok = 0.0;
    std::string message;
    try {
        for (int k = 0; k < 100000; ++k) {
            sim.step();
            last_ok = sim.stats.max_overlap;
        }
    } catch (const SimulationError& e) {
        message = e.what();
    }
    ASSERT_FALSE(message.empty()) << "no stop";
    EXPECT_TRUE(contains(message, "step " + std::to_string(sim.step_count))) << message;
    EXPECT_TRUE(contains(message, "particles 7 and 42")) << message;
    EXPECT_TRUE(contains(message, "overlap")) << message;
    // it stopped at the first step past the limit, not later
    EXPECT_GT(sim.stats.max_overlap, sim.guards.max_overlap);
    EXPECT_LE(last_ok, sim.guards.max_overlap);
    EXPECT_LT(sim.stats.max_overlap, 0.06);
}

TEST(FiniteStateGuard, NaNVelocityStopsTheSameStepNamingTheParticle) {
    OneThread one_thread;
    // an isolated particle (no contact, no gravity): nothing else can be blamed
    State s = pair_at(1.0, 5, 13);
    Simulation sim(std::move(s), params(1e5, 0.0), nullptr, 1e-5, 0.01);
    sim.step();
    sim.state.v[1].y() = NAN;
    try {
        sim.step();
        FAIL() << "a NaN velocity went unnoticed";
    } catch (const SimulationError& e) {
        const std::string m = e.what();
        // caught before the step's drift carries it into the position
        EXPECT_TRUE(contains(m, "step 2: velocity of particle 13 is not finite at the start of the step"))
            << m;
        EXPECT_EQ(sim.step_count, 1u);
    }
}

TEST(FiniteStateGuard, NaNSpinIsReportedAsSpinOfItsParticle) {
    OneThread one_thread;
    State s = pair_at(1.0, 5, 13);
    Simulation sim(std::move(s), params(1e5, 0.0), nullptr, 1e-5, 0.01);
    sim.state.w[1].z() = NAN;
    try {
        sim.step();
        FAIL() << "a NaN spin went unnoticed";
    } catch (const SimulationError& e) {
        const std::string m = e.what();
        EXPECT_TRUE(contains(m, "spin of particle 13 is not finite")) << m;
        EXPECT_TRUE(contains(m, "step 1:")) << m;
    }
}

// A NaN velocity set on particle 13 of a pair in contact reaches its partner through the
// contact force within the step, and both positions are drifted to NaN by its end. The
// check before the step names it where it was set (the check after the step alone named
// "position of particle 5", the partner, first in slot order).
TEST(FiniteStateGuard, NaNVelocityInContactIsReportedAsVelocityOfItsOwnParticle) {
    for (const bool whole_call : {false, true}) {
        OneThread one_thread;
        State s = pair_at(2.0 * 0.05 - 1e-5, 5, 13); // in contact
        Simulation sim(std::move(s), params(1e5, 0.0), nullptr, 1e-5, 0.01);
        sim.state.v[1].x() = NAN;
        try {
            if (whole_call) sim.advance(10);
            else sim.step();
            FAIL() << "a NaN velocity went unnoticed";
        } catch (const SimulationError& e) {
            const std::string m = e.what();
            EXPECT_TRUE(contains(m, "step 1: velocity of particle 13 is not finite")) << m;
        }
        EXPECT_EQ(sim.step_count, 0u) << "no step is taken from a non-finite state";
        EXPECT_TRUE(sim.state.x[0].allFinite() && sim.state.x[1].allFinite());
    }
}

// A force that overflows inside the step (a finite state, whose relative velocity is
// beyond the largest double) becomes NaN (inf times 0), then the kick carries it into both
// velocities and the drift into both positions. The guard names the force, where it arose,
// not the position of the first grain in slot order.
TEST(FiniteStateGuard, NonFiniteContactForceIsNamedAsTheOrigin) {
    OneThread one_thread;
    State s = pair_at(2.0 * 0.05 - 1e-5, 5, 13); // in contact
    s.v[0] = Vec3(1e308, 0.0, 0.0);              // approaching at 2e308: inf
    s.v[1] = Vec3(-1e308, 0.0, 0.0);
    Simulation sim(std::move(s), params(1e5, 0.0), nullptr, 1e-5, 0.01);
    try {
        sim.step();
        FAIL() << "a non-finite force went unnoticed";
    } catch (const SimulationError& e) {
        const std::string m = e.what();
        EXPECT_TRUE(contains(m, "step 1: force of particle 5 is not finite")) << m;
    }
    EXPECT_FALSE(sim.state.x[0].allFinite()) << "the test meant the NaN to reach the positions";
}

namespace {
/// What a guard stop leaves: its message and the state it stopped in.
struct Stop {
    std::string message;
    std::vector<Vec3> x, v, w;
    std::uint64_t step = 0;
};

/// Runs `go` on a fresh corotating self-gravitating simulation made by `make` until a guard
/// stops it.
template <class Make, class Go> Stop stop_of(Make&& make, Go&& go) {
    std::unique_ptr<Simulation> sim = make();
    Stop out;
    try {
        go(*sim);
    } catch (const SimulationError& e) {
        out.message = e.what();
    }
    out.x = sim->state.x;
    out.v = sim->state.v;
    out.w = sim->state.w;
    out.step = sim->step_count;
    return out;
}

/// The isolated pair of pair_at(1.0, 5, 13) (no contact) with corotating direct gravity
/// held for 50 steps.
std::unique_ptr<Simulation> corotating_pair() {
    auto sim = std::make_unique<Simulation>(pair_at(1.0, 5, 13), params(1e5, 0.0),
                                            std::make_unique<DirectGravity>(1.0), 1e-5, 0.01);
    sim->gravity_scheme = GravityScheme::Corotating;
    sim->gravity_every = 50;
    return sim;
}

/// Positions, velocities and spins equal bit for bit, NaN included.
void expect_same_state(const Stop& a, const Stop& b) {
    ASSERT_EQ(a.x.size(), b.x.size());
    for (std::size_t i = 0; i < a.x.size(); ++i) {
        EXPECT_EQ(std::memcmp(a.x[i].data(), b.x[i].data(), sizeof(Vec3)), 0) << "x of slot " << i;
        EXPECT_EQ(std::memcmp(a.v[i].data(), b.v[i].data(), sizeof(Vec3)), 0) << "v of slot " << i;
        EXPECT_EQ(std::memcmp(a.w[i].data(), b.w[i].data(), sizeof(Vec3)), 0) << "w of slot " << i;
    }
}
} // namespace

TEST(Guards, StopAlikeInsideAdvanceWhereHalfKicksAreFused) {
    // advance() fuses a step's second half kick with the next step's first, but only after
    // a read-only pass has found that the guards would pass: a stop inside advance() must
    // name the same step, particles and quantity and leave the same state as step() does.
    OneThread one_thread;
    // the runaway overlap of the test above, with corotating gravity held for 50 steps
    auto overlap = [] {
        auto sim = head_on_pair(std::make_unique<DirectGravity>(1.0));
        sim->gravity_scheme = GravityScheme::Corotating;
        sim->gravity_every = 50;
        return sim;
    };
    // a spin that turns non-finite at the first step
    auto spin = [] {
        auto sim = corotating_pair();
        sim->state.w[1].z() = NAN;
        return sim;
    };
    for (const auto& [name, make] : {std::pair{"overlap", std::function(overlap)},
                                     std::pair{"spin", std::function(spin)}}) {
        SCOPED_TRACE(name);
        const Stop by_step = stop_of(make, [](Simulation& s) {
            for (int k = 0; k < 100000; ++k) s.step();
        });
        const Stop by_advance = stop_of(make, [](Simulation& s) { s.advance(100000); });
        ASSERT_FALSE(by_step.message.empty()) << "no stop";
        EXPECT_EQ(by_advance.message, by_step.message);
        EXPECT_EQ(by_advance.step, by_step.step);
        expect_same_state(by_advance, by_step);
    }
}

TEST(Guards, ANonFiniteHeldGravityStopsInsideAdvanceAtTheStepOfStepByStep) {
    // Inside advance() the test before a put-off kick reads x, v, w and the held gravity
    // through the step's first half kick (its probe), and the forces made since by itself.
    // The held gravity is the one input no check at the call's start sees: made NaN between
    // calls, the stop inside advance() must come at the same step, with the same message
    // and state, as step by step (where the check after the first step names it).
    OneThread one_thread;
    auto make = [] {
        auto sim = corotating_pair();
        sim->advance(10); // gravity evaluated at the first step, held for 50
        sim->f_grav[1].x() = NAN;
        return sim;
    };
    const Stop by_step = stop_of(make, [](Simulation& s) {
        for (int k = 0; k < 100; ++k) s.step();
    });
    const Stop by_advance = stop_of(make, [](Simulation& s) { s.advance(100); });
    EXPECT_NE(by_step.message.find("gravity of particle"), std::string::npos) << by_step.message;
    EXPECT_EQ(by_step.step, 11u);
    EXPECT_EQ(by_advance.message, by_step.message);
    EXPECT_EQ(by_advance.step, by_step.step);
    expect_same_state(by_advance, by_step);
}

TEST(Guards, AHugeButFiniteVelocityRunsOnInsideAdvanceAsStepByStep) {
    // sound_after_kick() is a sufficient test only: a velocity of 1e80 (finite, but above
    // its 2^250 bound) fails it, and the run must then go on exactly as step by step, with
    // no stop (check_state() decides, and passes). This checks the outcome, not which path
    // advance() took: both give the same bits here.
    OneThread one_thread;
    auto make = [] {
        auto sim = corotating_pair();
        sim->state.v[0].z() = 1e80;
        return sim;
    };
    const Stop by_step = stop_of(make, [](Simulation& s) {
        for (int k = 0; k < 120; ++k) s.step();
    });
    const Stop by_advance = stop_of(make, [](Simulation& s) { s.advance(120); });
    EXPECT_EQ(by_step.message, "");
    EXPECT_EQ(by_advance.message, "");
    EXPECT_EQ(by_advance.step, 120u);
    expect_same_state(by_advance, by_step);
    EXPECT_GT(by_advance.x[0].z(), 1e75);
}
