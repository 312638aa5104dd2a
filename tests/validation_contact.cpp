// Two-particle validation of the contact law (docs/model.md sections 3 and 13), run through
// the real engine (Simulation::step, or a minimal loop around Simulation::compute_forces
// where an external force is needed), plus direct checks of evaluate<>().

#include "engine/contact_law.hpp"
#include "tests/support.hpp"
#include "engine/simulation.hpp"
#include "engine/diagnostics.hpp"
#include "engine/timestep.hpp"

#include <gtest/gtest.h>
#include <omp.h>

#include <algorithm>
#include <cmath>
#include <memory>
#include <tuple>
#include <vector>

using namespace rubble;
using rubble::test::OneThread;
using rubble::test::Threads;
using rubble::test::shared_packings;

namespace {

/// Two particles: slot 0 (id 0) at the origin, slot 1 (id 1) at distance d along +x.
/// The pair normal n (from 1 to 0) is then -x.
State two_particles(double r0, double r1, double m0, double m1, double d) {
    State s;
    s.add(Vec3::Zero(), r0, m0, 0);
    s.add(Vec3(d, 0.0, 0.0), r1, m1, 1);
    return s;
}

double overlap(const State& s) { return s.r[0] + s.r[1] - (s.x[0] - s.x[1]).norm(); }
Vec3 normal(const State& s) { return (s.x[0] - s.x[1]).normalized(); }

ContactParams normal_only(double k_n, double gamma_n, bool clamp) {
    ContactParams p;
    p.k_n = k_n;
    p.gamma_n = gamma_n;
    p.mu = 0.0;
    p.mu_r = 0.0;
    p.clamp_normal = clamp;
    return p;
}

/// One head-on collision through Simulation::step.
struct Collision {
    double t_in = NAN, t_out = NAN; ///< interpolated crossing times of xi = 0
    double xi_max = 0.0;            ///< peak overlap (parabola through the top three samples)
    double e = NAN;                 ///< rebound over approach normal speed
    double min_fn = INFINITY;       ///< smallest normal force on slot 0 while in contact
    bool separated = false;
    double dt = 0.0;
};

Collision collide(double r0, double r1, double m0, double m1, double v, const ContactParams& p,
                  double steps_per_contact) {
    const double M = m0 + m1, mstar = m0 * m1 / M;
    const double dt = hertz_duration(mstar, p.k_n, v) / steps_per_contact;
    const double gap = 3.37 * v * dt; // first contact falls inside a step
    State s = two_particles(r0, r1, m0, m1, r0 + r1 + gap);
    s.v[0] = Vec3(v * m1 / M, 0.0, 0.0); // centre of mass at rest, approach speed v
    s.v[1] = Vec3(-v * m0 / M, 0.0, 0.0);
    Simulation sim(std::move(s), p, nullptr, dt, 0.1 * std::min(r0, r1));
    Collision c;
    c.dt = dt;
    std::vector<double> xi{overlap(sim.state)}, t{0.0};
    const long max_steps = long(50 * steps_per_contact);
    long after = 0;
    for (long k = 0; k < max_steps && after < 5; ++k) {
        sim.step();
        xi.push_back(overlap(sim.state));
        t.push_back(sim.time);
        const double a = xi[xi.size() - 2], b = xi.back();
        if (b > 0.0) c.min_fn = std::min(c.min_fn, sim.state.f[0].dot(normal(sim.state)));
        if (a <= 0.0 && b > 0.0 && std::isnan(c.t_in)) c.t_in = t[t.size() - 2] + dt * (-a) / (b - a);
        if (a > 0.0 && b <= 0.0) {
            c.t_out = t[t.size() - 2] + dt * a / (a - b);
            c.separated = true;
        }
        if (c.separated) ++after;
    }
    const auto top = std::max_element(xi.begin(), xi.end()) - xi.begin();
    if (top > 0 && top + 1 < long(xi.size())) {
        const double ym = xi[top - 1], y0 = xi[top], yp = xi[top + 1];
        c.xi_max = y0 - (yp - ym) * (yp - ym) / (8.0 * (yp - 2.0 * y0 + ym));
    }
    c.e = -(sim.state.v[0].x() - sim.state.v[1].x()) / v;
    return c;
}

Geometry resting_geometry(double xi, double ri, double rj, double mi, double mj, double dt) {
    Geometry g;
    g.xi = xi;
    g.n = Vec3(1.0, 0.0, 0.0);
    g.ri = ri;
    g.rj = rj;
    g.mi = mi;
    g.mj = mj;
    g.vi = g.vj = g.wi = g.wj = Vec3::Zero();
    g.sigma_yy = 0.0;
    g.dt = dt;
    return g;
}

double cohesive_force(double ri, double rj, double sigma) {
    const double a = ri * ri, b = rj * rj;
    return 2.0 * M_PI * a * b / (a + b) * sigma;
}

} // namespace

// ---------------------------------------------------------------------------------------
// Hertz (docs/model.md 13): xi_max = (5 m* v^2 / (4 k_n))^{2/5}, duration 2.9433 xi_max / v.

TEST(HertzContact, MaxOverlapAndDurationMatchAnalyticWithinHalfPercent) {
    OneThread one_thread;
    struct Case { double r0, r1, m0, m1, v; };
    const Case cases[] = {{1.0, 1.0, 2.0, 2.0, 1.0},    // m* = 1
                          {0.5, 1.0, 1.0, 3.0, 0.1},    // m* = 0.75, unequal radii
                          {1.0, 0.8, 5.0, 1.25, 0.02}}; // m* = 1
    for (const Case& cs : cases) {
        const ContactParams p = normal_only(1e4, 0.0, true);
        const Collision c = collide(cs.r0, cs.r1, cs.m0, cs.m1, cs.v, p, 200);
        const double mstar = cs.m0 * cs.m1 / (cs.m0 + cs.m1);
        const double xi_ref = std::pow(5.0 * mstar * cs.v * cs.v / (4.0 * 1e4), 0.4);
        const double t_ref = 2.9433 * xi_ref / cs.v;
        ASSERT_TRUE(c.separated);
        EXPECT_NEAR(c.xi_max / xi_ref, 1.0, 5e-3) << "v = " << cs.v;
        EXPECT_NEAR((c.t_out - c.t_in) / t_ref, 1.0, 5e-3) << "v = " << cs.v;
        // the helpers in timestep.hpp say the same
        EXPECT_NEAR(hertz_max_overlap(mstar, 1e4, cs.v) / xi_ref, 1.0, 1e-12);
        EXPECT_NEAR(hertz_duration(mstar, 1e4, cs.v) / t_ref, 1.0, 1e-12);
        // without damping the collision is elastic: the leapfrog returns the energy
        EXPECT_NEAR(c.e, 1.0, 1e-4) << "v = " << cs.v;
        RecordProperty("xi_rel_err_v" + std::to_string(cs.v), std::to_string(c.xi_max / xi_ref - 1));
        RecordProperty("tc_rel_err_v" + std::to_string(cs.v),
                       std::to_string((c.t_out - c.t_in) / t_ref - 1));
    }
}

// ---------------------------------------------------------------------------------------
// Linear dashpot (docs/model.md 13): m* = 1, k_n = 1e4, gamma_n = 0.5, no clamping.

namespace {
const double kSpeeds[5] = {1e-3, 1e-2, 1e-1, 1.0, 10.0};
const double kRestitution[5] = {0.91372, 0.94485, 0.96491, 0.97775, 0.98591};
// radius 10 keeps the overlap at v = 10 (0.17) below 2 % of a radius
constexpr double kR = 10.0;
} // namespace

TEST(DashpotRestitution, UnclampedMatchesModelTableWithin0002) {
    OneThread one_thread;
    for (int k = 0; k < 5; ++k) {
        const Collision c = collide(kR, kR, 2.0, 2.0, kSpeeds[k], normal_only(1e4, 0.5, false), 200);
        ASSERT_TRUE(c.separated) << "v = " << kSpeeds[k];
        EXPECT_NEAR(c.e, kRestitution[k], 0.002) << "v = " << kSpeeds[k];
        RecordProperty("e_unclamped_v" + std::to_string(kSpeeds[k]), std::to_string(c.e));
        // the reference quadrature in timestep.cpp reproduces the table too
        EXPECT_NEAR(restitution(1.0, 1e4, 0.5, kSpeeds[k], false), kRestitution[k], 2e-5);
    }
}

TEST(DashpotRestitution, UnclampedNetForceDoesTurnAttractiveNearSeparation) {
    OneThread one_thread;
    // The contrast case for the clamp test below: without the clamp the dashpot pulls.
    const Collision c = collide(kR, kR, 2.0, 2.0, 1e-3, normal_only(1e4, 0.5, false), 200);
    EXPECT_LT(c.min_fn, 0.0);
}

TEST(DashpotRestitution, ClampedNormalForceIsNeverAttractive) {
    OneThread one_thread;
    for (int k = 0; k < 5; ++k) {
        const Collision c = collide(kR, kR, 2.0, 2.0, kSpeeds[k], normal_only(1e4, 0.5, true), 200);
        ASSERT_TRUE(c.separated);
        // normal force on slot 0 along n (from 1 to 0): repulsive or zero at every step in contact
        EXPECT_GE(c.min_fn, 0.0) << "v = " << kSpeeds[k];
    }
}

TEST(DashpotRestitution, ClampedEngineMatchesReferenceQuadratureWithin0002) {
    OneThread one_thread;
    for (int k = 0; k < 5; ++k) {
        const Collision c = collide(kR, kR, 2.0, 2.0, kSpeeds[k], normal_only(1e4, 0.5, true), 200);
        const double ref = restitution(1.0, 1e4, 0.5, kSpeeds[k], true);
        EXPECT_NEAR(c.e, ref, 0.002) << "v = " << kSpeeds[k];
        // clamping removes the attractive tail, so less energy is lost than in the table
        EXPECT_GT(ref, kRestitution[k]);
        RecordProperty("e_clamped_v" + std::to_string(kSpeeds[k]), std::to_string(c.e));
    }
}

TEST(DashpotRestitution, CalibratedDashpotGivesRequestedRestitutionInEngine) {
    OneThread one_thread;
    // dashpot_for_restitution (used by calibrated_contact) inverts restitution(); the engine
    // must then bounce at that restitution.
    const double gamma = dashpot_for_restitution(1.0, 1e4, 0.3, 0.5, true);
    const Collision c = collide(kR, kR, 2.0, 2.0, 0.3, normal_only(1e4, gamma, true), 200);
    EXPECT_NEAR(c.e, 0.5, 0.005);
}

// ---------------------------------------------------------------------------------------
// Cohesion (docs/model.md 3.1): f_c = 2 pi r_i^2 r_j^2 / (r_i^2 + r_j^2) sigma_yy while overlapping.

namespace {
struct CohesivePair {
    double r0 = 1.0, r1 = 0.7;
    double m0 = 4.0 / 3.0 * M_PI * 1.0, m1 = 4.0 / 3.0 * M_PI * 0.343;
    double k_n = 1e4;
    double xi_eq = 0.005; // the overlap the test aims at (sigma follows from it)
    double sigma = 0.0, fc = 0.0, gamma = 0.0, dt = 0.0;
    std::unique_ptr<Simulation> sim;

    CohesivePair() {
        fc = k_n * std::pow(xi_eq, 1.5);
        sigma = fc / cohesive_force(r0, r1, 1.0);
        const double mstar = m0 * m1 / (m0 + m1);
        const double klin = 1.5 * k_n * std::sqrt(xi_eq);
        const double omega = std::sqrt(klin / mstar);
        gamma = 0.5 * 2.0 * std::sqrt(klin * mstar); // damping ratio 0.5 at the equilibrium
        dt = 2.0 * M_PI / omega / 100.0;
        ContactParams p = normal_only(k_n, gamma, true);
        p.sigma_yy = {sigma, 0.0, 0.0};
        // start at half the equilibrium overlap, at rest
        sim = std::make_unique<Simulation>(two_particles(r0, r1, m0, m1, r0 + r1 - 0.5 * xi_eq), p,
                                           nullptr, dt, 0.05);
    }
};
} // namespace

TEST(Cohesion, RestingPairSettlesWhereHertzBalancesCohesion) {
    OneThread one_thread;
    CohesivePair cp;
    Simulation& sim = *cp.sim;
    double min_xi = INFINITY;
    for (int k = 0; k < 3000; ++k) {
        sim.step();
        min_xi = std::min(min_xi, overlap(sim.state));
    }
    // the predicted overlap from the formula, independently of how sigma was chosen
    const double fc = cohesive_force(cp.r0, cp.r1, cp.sigma);
    const double xi_pred = std::pow(fc / cp.k_n, 2.0 / 3.0);
    EXPECT_GT(min_xi, 0.0) << "the pair separated while settling";
    EXPECT_NEAR(overlap(sim.state) / xi_pred, 1.0, 1e-3);
    EXPECT_LT((sim.state.v[0] - sim.state.v[1]).norm(), 1e-6);
    RecordProperty("settled_xi_rel_err", std::to_string(overlap(sim.state) / xi_pred - 1));
}

TEST(Cohesion, StaticNetForceIsMinusCohesionAtTouchAndZeroAtBalance) {
    OneThread one_thread;
    const double ri = 1.0, rj = 0.7, sigma = 2.0, kn = 1e4;
    ContactParams p = normal_only(kn, 0.3, true);
    const double fc = cohesive_force(ri, rj, sigma);
    Geometry g = resting_geometry(1e-14, ri, rj, 1.0, 1.0, 1e-3);
    g.sigma_yy = sigma;
    History h;
    // at a vanishing overlap the whole pull is the cohesive force
    EXPECT_NEAR((evaluate<true, false, false>(g, p, h).fn) / -fc, 1.0, 1e-9);
    // at k_n xi^{3/2} = f_c the net force vanishes
    g.xi = std::pow(fc / kn, 2.0 / 3.0);
    h = History{};
    EXPECT_NEAR((evaluate<true, false, false>(g, p, h).fn), 0.0, 1e-12 * fc);
    // the clamp acts before cohesion is added: a fast-separating pair, whose dashpot would
    // pull, is held by exactly f_c, no more
    g.xi = 1e-6;
    g.vi = Vec3(10.0, 0.0, 0.0); // separating fast along n
    h = History{};
    EXPECT_NEAR((evaluate<true, false, false>(g, p, h).fn) / -fc, 1.0, 1e-12);
}

namespace {
/// From the settled cohesive pair, a pulling force on each particle along the pair axis
/// ramped from 0 to `fraction` f_c over t_ramp and then held; own KDK loop around
/// compute_forces (there is no external-force hook). Returns the overlap history.
std::vector<double> pull_apart(double fraction) {
    CohesivePair cp;
    Simulation& sim = *cp.sim;
    sim.advance(3000); // settle
    State& s = sim.state;
    const double h = 0.5 * sim.dt, t_ramp = 5.0, t_hold = 3.0;
    auto pull = [&](double t) {
        return std::min(t / t_ramp, 1.0) * fraction * cp.fc;
    };
    std::vector<double> xi;
    double t = 0.0;
    Vec3 fext = Vec3::Zero(); // on slot 0; slot 1 gets -fext
    while (t < t_ramp + t_hold) {
        s.v[0] += (h / s.m[0]) * (s.f[0] + fext);
        s.v[1] += (h / s.m[1]) * (s.f[1] - fext);
        s.x[0] += sim.dt * s.v[0];
        s.x[1] += sim.dt * s.v[1];
        t += sim.dt;
        sim.compute_forces();
        fext = pull(t) * normal(s); // along n: pulls 0 away from 1
        s.v[0] += (h / s.m[0]) * (s.f[0] + fext);
        s.v[1] += (h / s.m[1]) * (s.f[1] - fext);
        xi.push_back(overlap(s));
    }
    return xi;
}
} // namespace

TEST(Cohesion, PullSlightlyBelowCohesiveForceKeepsContact) {
    OneThread one_thread;
    const std::vector<double> xi = pull_apart(0.995);
    EXPECT_GT(*std::min_element(xi.begin(), xi.end()), 0.0);
    // and the held overlap is where k_n xi^{3/2} = f_c - pull = 0.005 f_c
    const double fc = CohesivePair().fc;
    EXPECT_NEAR(xi.back() / std::pow(0.005 * fc / 1e4, 2.0 / 3.0), 1.0, 0.01);
}

TEST(Cohesion, PullSlightlyAboveCohesiveForceSeparates) {
    OneThread one_thread;
    const std::vector<double> xi = pull_apart(1.005);
    EXPECT_LT(xi.back(), -1e-3); // open, and moving apart
    EXPECT_LT(xi.back(), xi[xi.size() - 100]);
}

// ---------------------------------------------------------------------------------------
// Sliding friction (docs/model.md 3.2).

TEST(SlidingFriction, SpringLoadsLinearlyThenSaturatesAtMuFnAndUnloadsElastically) {
    OneThread one_thread;
    // prescribed tangential velocity u y at a fixed overlap: s grows by u dt per call
    ContactParams p = normal_only(1e4, 0.0, true);
    p.mu = 0.5;
    const double xi = 1e-3, dt = 1e-4, u = 0.2;
    Geometry g = resting_geometry(xi, 1.0, 1.0, 1.0, 1.0, dt);
    g.vi = Vec3(0.0, u, 0.0);
    const double fn = 1e4 * std::pow(xi, 1.5);
    const double kt = p.kt_ratio * 1.5 * 1e4 * std::sqrt(xi);
    const double flim = p.mu * fn;
    History h;
    int k_slip = -1;
    double ft_max = 0.0;
    for (int k = 1; k <= 400; ++k) {
        const ContactForce cf = evaluate<false, true, false>(g, p, h);
        const double ft = cf.F.y();
        ft_max = std::max(ft_max, std::abs(ft));
        ASSERT_LE(std::abs(ft), flim * (1.0 + 1e-12)) << "call " << k;
        if (kt * u * dt * k < flim) {
            EXPECT_NEAR(ft, -kt * u * dt * k, 1e-12 * flim) << "call " << k; // stick: -k_t s
        } else {
            if (k_slip < 0) k_slip = k;
            EXPECT_NEAR(ft, -flim, 1e-12 * flim) << "call " << k; // slide: -mu |f_n|
        }
    }
    ASSERT_GT(k_slip, 0);
    EXPECT_NEAR(ft_max, flim, 1e-12 * flim);
    // reversing: the spring was shortened to the limit, so it unloads with slope k_t at once
    g.vi = Vec3(0.0, -u, 0.0);
    for (int k = 1; k <= 10; ++k) {
        const ContactForce cf = evaluate<false, true, false>(g, p, h);
        EXPECT_NEAR(cf.F.y(), -flim + kt * u * dt * k, 1e-9 * flim);
    }
}

TEST(SlidingFriction, SpringIsCarriedIntoTheRotatedTangentPlane) {
    OneThread one_thread;
    ContactParams p = normal_only(1e4, 0.0, true);
    p.mu = 1e6; // never slides here
    Geometry g = resting_geometry(1e-3, 1.0, 1.0, 1.0, 1.0, 1e-3);
    g.vi = Vec3(0.0, 1.0, 0.0);
    History h;
    evaluate<false, true, false>(g, p, h);
    const double s0 = h.s.norm();
    ASSERT_GT(s0, 0.0);
    // the pair turns by 0.1 rad about z without relative motion at the contact point
    g.vi.setZero();
    const double a = 0.1;
    g.n = Vec3(std::cos(a), std::sin(a), 0.0);
    const ContactForce cf = evaluate<false, true, false>(g, p, h);
    EXPECT_NEAR(h.s.norm() / s0, 1.0, 1e-12);
    EXPECT_NEAR(h.s.dot(g.n), 0.0, 1e-15);
    EXPECT_NEAR(h.s.normalized().dot(Vec3(-std::sin(a), std::cos(a), 0.0)), 1.0, 1e-12);
    EXPECT_NEAR((cf.F - cf.F.dot(g.n) * g.n).norm() / (p.kt_ratio * 1.5 * 1e4 * std::sqrt(1e-3) * s0),
                1.0, 1e-12);
}

TEST(SlidingFriction, PressedPairSticksBelowMuFnAndSlidesAtMuFnInEngine) {
    OneThread one_thread;
    // Two equal spheres pressed together by a constant load N along the pair axis, pulled
    // apart tangentially by T(t) ramped slowly from 0 to 1.1 mu N. Spins are held at zero
    // (infinite moment of inertia) so that the pull can only be resisted by sliding
    // friction. Own KDK loop around compute_forces: state.f holds the contact force alone.
    ContactParams p = normal_only(1e4, 20.0, true);
    p.mu = 0.5;
    const double r = 1.0, m = 1.0, N = 1.0;
    const double xi0 = std::pow(N / p.k_n, 2.0 / 3.0);
    const double kt = p.kt_ratio * 1.5 * p.k_n * std::sqrt(xi0);
    const double dt = 2e-3;
    Simulation sim(two_particles(r, r, m, m, 2.0 * r - xi0), p, nullptr, dt, 0.1);
    State& s = sim.state;
    const double h = 0.5 * dt, t_settle = 2.0, t_ramp = 20.0, T_end = 1.1 * p.mu * N;
    auto ext = [&](double t) { // external force on slot 0 (slot 1 gets the opposite)
        const Vec3 n = normal(s);
        Vec3 y(0.0, 1.0, 0.0);
        y -= y.dot(n) * n;
        y.normalize();
        const double T = t < t_settle ? 0.0 : T_end * std::min((t - t_settle) / t_ramp, 1.0);
        return std::make_pair(Vec3(-N * n + T * y), T);
    };
    auto kick = [&](const Vec3& fe) {
        s.v[0] += (h / m) * (s.f[0] + fe);
        s.v[1] += (h / m) * (s.f[1] - fe);
        s.w[0].setZero();
        s.w[1].setZero();
    };
    sim.refresh_forces(); // the forces at t = 0: no spring increment before the first step
    auto [fe, T] = ext(0.0);
    double t = 0.0, worst_ratio = 0.0, worst_stick_err = 0.0, max_stick_disp = 0.0;
    double slide_disp = 0.0, min_slide_ratio = INFINITY;
    const double y_start = s.x[0].y() - s.x[1].y();
    while (t < t_settle + t_ramp) {
        kick(fe);
        s.x[0] += dt * s.v[0];
        s.x[1] += dt * s.v[1];
        t += dt;
        sim.compute_forces();
        std::tie(fe, T) = ext(t);
        kick(fe);
        const Vec3 n = normal(s);
        const double fn = s.f[0].dot(n);
        const Vec3 ft = s.f[0] - fn * n;
        ASSERT_GT(overlap(s), 0.0);
        const double ratio = ft.norm() / (p.mu * std::abs(fn));
        worst_ratio = std::max(worst_ratio, ratio);
        const double disp = std::abs(s.x[0].y() - s.x[1].y() - y_start);
        if (t > t_settle + 1.0 && T < 0.95 * p.mu * N) { // sticking
            worst_stick_err = std::max(worst_stick_err, std::abs(ft.norm() - T) / (p.mu * N));
            max_stick_disp = std::max(max_stick_disp, disp);
        }
        if (T > 1.05 * p.mu * N) { // sliding
            min_slide_ratio = std::min(min_slide_ratio, ratio);
            slide_disp = disp;
        }
    }
    EXPECT_LE(worst_ratio, 1.0 + 1e-12);               // never above mu |f_n|
    EXPECT_LT(worst_stick_err, 0.02);                  // stick: friction balances the pull
    EXPECT_LT(max_stick_disp, 2.0 * p.mu * N / kt);    // ... with a spring-sized displacement
    EXPECT_GT(min_slide_ratio, 1.0 - 1e-9);            // slide: friction is mu |f_n| exactly
    EXPECT_GT(slide_disp, 5.0 * p.mu * N / kt);        // ... and the pair slips
    RecordProperty("stick_force_err", std::to_string(worst_stick_err));
    RecordProperty("slide_displacement", std::to_string(slide_disp));
}

// The spring integrates the tangential velocity, s += v_t dt, once per step (docs/model.md 3.2):
// after k steps at a constant tangential velocity u it holds u k dt. The first forces of a
// run (step() with forces_valid false) and the forces after grains are removed between
// holds (refresh_forces) are those of the state as it is: they must not add an increment
// of their own (they did, and the first step's spring held 2 u dt).
TEST(SlidingFriction, SpringHoldsTheTangentialDisplacementOfTheStepsTaken) {
    OneThread one_thread;
    ContactParams p = normal_only(1e6, 0.0, true);
    p.mu = 1e6; // sticking throughout
    const double r = 1.0, m = 1.0, dt = 1e-4, u = 1e-3;
    const double xi0 = 1e-4;
    for (const int steps : {1, 3}) {
        Simulation sim(two_particles(r, r, m, m, 2.0 * r - xi0), p, nullptr, dt, 0.1);
        sim.state.v[0] = Vec3(0.0, 0.5 * u, 0.0); // slot 0 (id 0, the pair's i) moves +y
        sim.state.v[1] = Vec3(0.0, -0.5 * u, 0.0);
        sim.advance(std::uint64_t(steps));
        ASSERT_EQ(sim.neighbors.hist.size(), 1u);
        const double sy = sim.neighbors.hist.value(0, 1);
        // the spring's own force slows the slip by a relative k_t dt^2 / m per step: 1e-4
        EXPECT_NEAR(sy, u * steps * dt, 1e-3 * u * steps * dt) << steps << " steps";
        // the forces of the same state again: the spring stays where it is
        const double before = sy;
        sim.refresh_forces();
        EXPECT_NEAR(sim.neighbors.hist.value(0, 1), before, 1e-15) << steps << " steps";
        EXPECT_NEAR(sim.neighbors.hist.age(0), steps * dt, 1e-12) << steps << " steps";
    }
}

// ---------------------------------------------------------------------------------------
// Rolling and twisting resistance (docs/model.md 3.3).

TEST(RollingResistance, TorqueGrowsLinearlyWithKrAndSaturatesAtMuRRrFn) {
    OneThread one_thread;
    for (const double kn : {1e4, 2e4}) {
        ContactParams p = normal_only(kn, 0.0, true);
        p.mu = 0.0;
        p.mu_r = 0.8;
        p.eta_r = 0.3;
        const double ri = 1.0, rj = 0.5, mi = 2.0, mj = 0.3, xi = 1e-3, dt = 1e-4;
        Geometry g = resting_geometry(xi, ri, rj, mi, mj, dt);
        const Vec3 wrel(0.3, 1.0, -0.2); // rolling and twisting (x is the normal)
        // opposite spins: the pair has no mean spin about n, so the springs do not twirl
        // (contact.spring_frame) and the closed form below holds in either frame
        g.wi = 0.5 * wrel;
        g.wj = -0.5 * wrel;
        const double fn = kn * std::pow(xi, 1.5);
        const double Rr = ri * rj / (ri + rj);
        const double kr = 2.25 * (fn / xi) * p.mu_r * p.mu_r * Rr * Rr; // k_n_sec = |f_e| / xi
        const double Ii = 1.4 * mi * ri * ri, Ij = 1.4 * mj * rj * rj, Ir = Ii * Ij / (Ii + Ij);
        const double Cr = p.eta_r * 2.0 * std::sqrt(Ir * kr);
        const double mmax = p.mu_r * Rr * fn;
        History h;
        int saturated_at = -1;
        for (int k = 1; k <= 2000; ++k) {
            const ContactForce cf = evaluate<false, false, true>(g, p, h);
            EXPECT_EQ(cf.tau_i, -cf.tau_j);
            ASSERT_LE(h.M.norm(), mmax * (1.0 + 1e-12));
            const Vec3 spring = -kr * dt * double(k) * wrel;
            if (spring.norm() < mmax * (1.0 - 1e-9)) {
                // elastic: M_k = -k_r theta, plus the damping -C_r wrel
                EXPECT_LT((h.M - spring).norm(), 1e-10 * spring.norm()) << "call " << k;
                EXPECT_LT((cf.tau_i - (spring - Cr * wrel)).norm(), 1e-10 * cf.tau_i.norm());
            } else if (spring.norm() > mmax * (1.0 + 1e-9)) {
                if (saturated_at < 0) saturated_at = k;
                // fully mobilised: |M| = mu_r R_r |f_n| along -wrel, and no damping
                EXPECT_NEAR(h.M.norm() / mmax, 1.0, 1e-12);
                EXPECT_NEAR(h.M.normalized().dot(-wrel.normalized()), 1.0, 1e-12);
                EXPECT_EQ(cf.tau_i, h.M) << "damping must be zero once saturated";
            }
        }
        ASSERT_GT(saturated_at, 1);
        // the call count to saturation is mmax / (k_r |wrel| dt): linear in 1 / k_r
        EXPECT_NEAR(double(saturated_at), mmax / (kr * wrel.norm() * dt), 1.0);
    }
}

// ---------------------------------------------------------------------------------------
// Tangential force, torques, angular momentum (docs/model.md 3.2, 3.3).

TEST(ContactTorque, TorquesAreLeverArmCrossTangentialForce) {
    OneThread one_thread;
    ContactParams p;
    p.k_n = 1e4;
    p.gamma_n = 0.5;
    p.mu = 0.5;
    p.mu_r = 0.0; // rolling moment is tested separately; here only lever arms
    Geometry g;
    g.xi = 2e-3;
    g.n = Vec3(0.3, -0.5, 0.8).normalized();
    g.ri = 1.0;
    g.rj = 0.6;
    g.mi = 1.0;
    g.mj = 0.4;
    g.vi = Vec3(0.1, 0.2, -0.3);
    g.vj = Vec3(-0.2, 0.05, 0.1);
    g.wi = Vec3(1.0, -2.0, 0.5);
    g.wj = Vec3(0.3, 0.7, -1.1);
    g.sigma_yy = 0.0;
    g.dt = 1e-3;
    History h;
    ContactForce cf{};
    for (int k = 0; k < 5; ++k) cf = evaluate<false, true, false>(g, p, h);
    const Vec3 ft = cf.F - cf.F.dot(g.n) * g.n;
    ASSERT_GT(ft.norm(), 0.0);
    const Vec3 li = -(g.ri - 0.5 * g.xi) * g.n; // centre of i to the contact point
    const Vec3 lj = (g.rj - 0.5 * g.xi) * g.n;  // centre of j to the contact point
    EXPECT_LT((cf.tau_i - li.cross(ft)).norm(), 1e-12 * cf.tau_i.norm());
    EXPECT_LT((cf.tau_j - lj.cross(-ft)).norm(), 1e-12 * cf.tau_j.norm());
    // zero total torque about any origin: x_i x F + tau_i + x_j x (-F) + tau_j = 0
    const Vec3 xj(0.4, -1.0, 2.0);
    const Vec3 xi_ = xj + (g.ri + g.rj - g.xi) * g.n;
    const Vec3 total = xi_.cross(cf.F) + cf.tau_i - xj.cross(cf.F) + cf.tau_j;
    EXPECT_LT(total.norm(), 1e-12 * (xi_.norm() * cf.F.norm()));
}

TEST(ContactTorque, ObliqueCollisionConservesPairAngularMomentum) {
    OneThread one_thread;
    // A glancing collision with every term on: friction and rolling spin the particles up,
    // the orbital plus spin angular momentum about the origin stays put.
    ContactParams p;
    p.k_n = 1e4;
    p.gamma_n = 1.0;
    p.mu = 0.5;
    p.mu_r = 0.8;
    p.sigma_yy = {0.5, 0.5, 0.5};
    const double v = 0.2, r0 = 1.0, r1 = 0.7, m0 = 4.2, m1 = 1.4;
    const double dt = hertz_duration(m0 * m1 / (m0 + m1), p.k_n, v) / 200.0;
    State s = two_particles(r0, r1, m0, m1, r0 + r1 + 0.01);
    s.x[1] += Vec3(0.0, 0.6, 0.2); // impact parameter
    s.v[0] = Vec3(v, 0.1, 0.0);
    s.v[1] = Vec3(-v * m0 / m1, 0.0, 0.05);
    s.w[0] = Vec3(0.0, 0.0, 2.0);
    s.w[1] = Vec3(-1.0, 0.0, 0.0);
    Simulation sim(std::move(s), p, nullptr, dt, 0.1);
    const Energies e0 = energies(sim);
    const Vec3 w0 = sim.state.w[0];
    std::size_t max_contacts = 0;
    double worst_L = 0.0, worst_P = 0.0;
    for (int k = 0; k < 3000; ++k) {
        sim.step();
        max_contacts = std::max(max_contacts, sim.stats.contacts);
        const Energies e = energies(sim);
        worst_L = std::max(worst_L, (e.angular_momentum - e0.angular_momentum).norm());
        worst_P = std::max(worst_P, (e.momentum - e0.momentum).norm());
    }
    ASSERT_EQ(max_contacts, 1u);
    EXPECT_GT((sim.state.w[0] - w0).norm(), 0.1); // the torques did act
    EXPECT_LT(worst_L, 1e-12 * e0.angular_momentum.norm());
    EXPECT_LT(worst_P, 1e-12 * e0.momentum.norm() + 1e-14);
    RecordProperty("pair_L_rel_err", std::to_string(worst_L / e0.angular_momentum.norm()));
}
