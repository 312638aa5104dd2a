// Measurements of docs/model.md section 9: spin, DEEVE, components, census, escape, holds.

#include "engine/grains.hpp"
#include "engine/measure.hpp"
#include "engine/random.hpp"
#include "engine/simulation.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>

using namespace rubble;

namespace {

std::vector<std::uint8_t> all_members(const State& s) {
    return std::vector<std::uint8_t>(s.size(), 1);
}

Simulation make_sim(State s) {
    ContactParams p;
    p.k_n = 1e4;
    return Simulation(std::move(s), p, nullptr, 1e-5, 0.05);
}

/// Grains of edge h (mass h^3, radius h/2) on a cubic lattice offset by `shift`, kept where
/// inside(x) holds.
template <class Inside>
State lattice_body(double h, const Vec3& shift, double reach, Inside inside) {
    State s;
    const long n = long(std::ceil(reach / h)) + 1;
    std::uint32_t id = 0;
    for (long i = -n; i <= n; ++i)
        for (long j = -n; j <= n; ++j)
            for (long k = -n; k <= n; ++k) {
                const Vec3 x = h * Vec3(double(i), double(j), double(k)) + shift;
                if (inside(x))
                    s.add(x, 0.5 * h, h * h * h, id++);
            }
    return s;
}

} // namespace

// ---------------------------------------------------------------- spin

TEST(MeasureBody, RigidRotationGivesImposedSpinWithComMotion) {
    GrainSpec spec;
    spec.count = 400;
    Rng rng(7);
    State s = random_cloud(spec, 1.6, rng);
    const Vec3 shift(3.0, -2.0, 1.0), vcm(0.4, -0.7, 0.25);
    for (auto& x : s.x)
        x += shift;
    Vec3 com = Vec3::Zero();
    double M = 0.0;
    for (std::size_t i = 0; i < s.size(); ++i) {
        com += s.m[i] * s.x[i];
        M += s.m[i];
    }
    com /= M;
    const double Omega = 0.83;
    const Vec3 zhat = Vec3::UnitZ();
    for (std::size_t i = 0; i < s.size(); ++i) {
        s.v[i] = vcm + Omega * zhat.cross(s.x[i] - com);
        s.w[i] = Omega * zhat;
    }
    const BodyMeasure b = measure_body(s, all_members(s));
    EXPECT_EQ(b.count, s.size());
    EXPECT_NEAR(b.mass, M, 1e-12 * M);
    EXPECT_NEAR((b.com - com).norm(), 0.0, 1e-12);
    EXPECT_NEAR((b.v_cm - vcm).norm(), 0.0, 1e-12);
    EXPECT_NEAR(b.omega.z(), Omega, 1e-9 * Omega);
    EXPECT_NEAR(b.omega.x(), 0.0, 1e-9 * Omega);
    EXPECT_NEAR(b.omega.y(), 0.0, 1e-9 * Omega);
    // L = I Omega z with the grains' own spin included.
    EXPECT_NEAR((b.angular_momentum - b.inertia * (Omega * zhat)).norm(), 0.0,
                1e-12 * b.angular_momentum.norm());
    std::printf("rigid rotation: omega = (%.3e, %.3e, %.15f), relative error %.2e\n", b.omega.x(),
                b.omega.y(), b.omega.z(), std::abs(b.omega.z() - Omega) / Omega);
}

TEST(MeasureBody, GrainSpinsCountInAngularMomentum) {
    // Grains at rest spinning about z: L comes only from the spins, omega = sum I_i w / I_tot.
    GrainSpec spec;
    spec.count = 50;
    Rng rng(3);
    State s = random_cloud(spec, 2.0, rng);
    double own = 0.0;
    for (std::size_t i = 0; i < s.size(); ++i) {
        s.w[i] = Vec3(0, 0, 2.0);
        own += s.inertia(i);
    }
    const BodyMeasure b = measure_body(s, all_members(s));
    EXPECT_NEAR(b.angular_momentum.z(), 2.0 * own, 1e-12 * own);
    const Vec3 expect = b.inertia.inverse() * Vec3(0, 0, 2.0 * own);
    EXPECT_NEAR((b.omega - expect).norm(), 0.0, 1e-9 * expect.norm());
    EXPECT_GT(b.omega.z(), 0.0);
    EXPECT_LT(b.omega.z(), 2.0 * 0.2); // spins alone carry a small fraction of I
}

TEST(MeasureBody, SingleGrainIsASphereOfItsRadiusWithoutNaN) {
    State s;
    const double r = 0.07, rho_g = 1.0 / 0.63;
    s.add(Vec3(0.3, 0.1, -0.2), r, 4.0 / 3.0 * M_PI * rho_g * r * r * r, 5);
    s.w[0] = Vec3(0.1, -0.2, 0.9);
    s.v[0] = Vec3(1, 2, 3);
    const BodyMeasure b = measure_body(s, all_members(s), rho_g);
    EXPECT_EQ(b.count, 1u);
    EXPECT_NEAR((b.omega - s.w[0]).norm(), 0.0, 1e-12);
    EXPECT_NEAR(b.a1, r, 1e-12);
    EXPECT_NEAR(b.a2, r, 1e-12);
    EXPECT_NEAR(b.a3, r, 1e-12);
    EXPECT_NEAR(b.eps, 0.0, 1e-12);
    EXPECT_TRUE(b.axes.allFinite());
    EXPECT_DOUBLE_EQ(b.extent, 0.0);
}

TEST(MeasureBody, EmptyAndInactiveMembersGiveZeroBody) {
    State s;
    s.add(Vec3(1, 0, 0), 0.1, 1.0, 0);
    s.add(Vec3(2, 0, 0), 0.1, 1.0, 1);
    s.active[1] = 0;
    std::vector<std::uint8_t> member{0, 1}; // the only member is inactive
    const BodyMeasure b = measure_body(s, member);
    EXPECT_EQ(b.count, 0u);
    EXPECT_EQ(b.mass, 0.0);
    EXPECT_TRUE(b.omega.allFinite());
    EXPECT_EQ(b.eps, 0.0);
    EXPECT_THROW(measure_body(s, std::vector<std::uint8_t>{1}), std::invalid_argument);
}

// ---------------------------------------------------------------- DEEVE

TEST(MeasureBody, DeeveOfRotatedLatticeEllipsoidWithinOnePercent) {
    const Vec3 semi(1.0, 0.8, 0.6);
    const Eigen::Matrix3d Rot =
        (Eigen::AngleAxisd(0.7, Vec3(1, 2, 3).normalized()) * Eigen::AngleAxisd(1.9, Vec3::UnitX()))
            .toRotationMatrix();
    const Vec3 centre(0.31, -0.12, 0.57);
    const double h = 0.04;
    State s = lattice_body(h, Vec3(0.013, 0.027, 0.0071), 1.7, [&](const Vec3& x) {
        const Vec3 y = Rot.transpose() * (x - centre); // body frame
        return y.cwiseQuotient(semi).squaredNorm() <= 1.0;
    });
    const BodyMeasure b = measure_body(s, all_members(s), 1.0);
    const double e1 = b.a1 / semi(0) - 1, e2 = b.a2 / semi(1) - 1, e3 = b.a3 / semi(2) - 1;
    std::printf("lattice ellipsoid: N = %zu, a = (%.5f, %.5f, %.5f), relative errors "
                "(%.2e, %.2e, %.2e), eps %.5f (exact %.5f)\n",
                b.count, b.a1, b.a2, b.a3, e1, e2, e3, b.eps, 1 - 0.5 * (0.8 + 0.6));
    EXPECT_GT(b.count, 20000u);
    EXPECT_LT(std::abs(e1), 0.01);
    EXPECT_LT(std::abs(e2), 0.01);
    EXPECT_LT(std::abs(e3), 0.01);
    EXPECT_NEAR(b.q2, 0.8, 0.01);
    EXPECT_NEAR(b.q3, 0.6, 0.01);
    EXPECT_NEAR(b.eps, 0.3, 0.01);
    EXPECT_LT((b.com - centre).norm(), 0.01);
    // Principal axes are the rotated body axes (up to sign).
    for (int k = 0; k < 3; ++k)
        EXPECT_GT(std::abs(b.axes.col(k).dot(Rot.col(k))), 0.999) << k;
    EXPECT_NEAR(b.axes.determinant(), 1.0, 1e-12);
    // The moments themselves: (M/5)(b^2 + c^2) and its permutations.
    const double M = b.mass;
    EXPECT_NEAR(b.moments(0) / (M / 5 * (0.64 + 0.36)), 1.0, 0.01);
    EXPECT_NEAR(b.moments(1) / (M / 5 * (1.0 + 0.36)), 1.0, 0.01);
    EXPECT_NEAR(b.moments(2) / (M / 5 * (1.0 + 0.64)), 1.0, 0.01);
    EXPECT_LE(b.moments(0), b.moments(1));
    EXPECT_LE(b.moments(1), b.moments(2));
}

TEST(MeasureBody, LatticeSphereHasEllipticityBelowOnePercent) {
    const double h = 0.05;
    State s = lattice_body(h, Vec3(0.011, 0.023, 0.017), 1.1,
                           [](const Vec3& x) { return x.squaredNorm() <= 1.0; });
    const BodyMeasure b = measure_body(s, all_members(s), 1.0);
    std::printf("lattice sphere: N = %zu, a = (%.5f, %.5f, %.5f), eps %.2e\n", b.count, b.a1, b.a2,
                b.a3, b.eps);
    EXPECT_LT(b.eps, 0.01);
    EXPECT_GE(b.eps, 0.0);
    EXPECT_NEAR(b.a1, 1.0, 0.01);
    EXPECT_NEAR(b.a3, 1.0, 0.01);
    // Volume scaling: a denser bulk density shrinks the body by its cube root.
    const BodyMeasure d = measure_body(s, all_members(s), 8.0);
    EXPECT_NEAR(d.a1, 0.5 * b.a1, 1e-12);
    EXPECT_NEAR(d.eps, b.eps, 1e-12);
}

// ---------------------------------------------------------------- components and census

namespace {

/// Cluster B (ids 3, 4, 20; mass 6) near y = 2, cluster A (ids 10..14; mass 5) along x, two
/// single grains (ids 0 and 7) 0.01 apart (inside the skin, not touching), bridged by an
/// inactive grain (id 1). Slots are not in id order.
State two_clusters() {
    State s;
    const double r = 0.1;
    s.add(Vec3(0.0, 0.0, 0.0), r, 1.0, 12);   // A
    s.add(Vec3(5.0, 5.0, 5.0), r, 1.0, 7);    // single
    s.add(Vec3(0.19, 0.0, 0.0), r, 1.0, 13);  // A
    s.add(Vec3(0.0, 2.0, 0.0), r, 2.0, 20);   // B
    s.add(Vec3(-0.19, 0.0, 0.0), r, 1.0, 11); // A
    s.add(Vec3(5.105, 5.0, 5.0), r, 1.0, 1);  // inactive, overlaps both singles
    s.add(Vec3(0.19, 2.0, 0.0), r, 2.0, 3);   // B
    s.add(Vec3(0.38, 0.0, 0.0), r, 1.0, 14);  // A
    s.add(Vec3(5.21, 5.0, 5.0), r, 1.0, 0);   // single
    s.add(Vec3(0.095, 2.17, 0.0), r, 2.0, 4); // B
    s.add(Vec3(-0.38, 0.0, 0.0), r, 1.0, 10); // A
    s.active[5] = 0;
    return s;
}

} // namespace

TEST(ContactComponents, TwoClustersTwoSinglesNumberedBySmallestId) {
    Simulation sim = make_sim(two_clusters());
    sim.neighbors.build(sim.state);
    const std::vector<std::int32_t> c = contact_components(sim);
    // Numbering by smallest id: {0} -> 0, B (min id 3) -> 1, {7} -> 2, A (min id 10) -> 3.
    const std::vector<std::int32_t> expect{3, 2, 3, 1, 3, -1, 1, 3, 0, 1, 3};
    EXPECT_EQ(c, expect);
}

TEST(ContactComponents, StaleListIsRebuiltLocally) {
    Simulation sim = make_sim(two_clusters());
    // Never built: the function must not depend on the caller having built the list.
    const std::vector<std::int32_t> c0 = contact_components(sim);
    sim.neighbors.build(sim.state);
    // Move cluster A's end grain far away after the build: the list no longer covers it.
    sim.state.x[10] = Vec3(-3.0, 0.0, 0.0);
    const std::vector<std::int32_t> c1 = contact_components(sim);
    EXPECT_EQ(c0, (std::vector<std::int32_t>{3, 2, 3, 1, 3, -1, 1, 3, 0, 1, 3}));
    // id 10 left A: A's smallest id is now 11, the lone id 10 is numbered before it.
    EXPECT_EQ(c1, (std::vector<std::int32_t>{4, 2, 4, 1, 4, -1, 1, 4, 0, 1, 3}));
}

TEST(Census, HeavierClusterIsMainAndFragmentsAreCounted) {
    Simulation sim = make_sim(two_clusters());
    sim.neighbors.build(sim.state);
    const double total = 5.0 + 6.0 + 1.0 + 1.0 + 1.0; // includes the inactive grain
    const BodyCensus c = census(sim, total);
    EXPECT_EQ(c.main, (std::vector<std::uint8_t>{0, 0, 0, 1, 0, 0, 1, 0, 0, 1, 0}));
    EXPECT_EQ(c.body.count, 3u);
    EXPECT_DOUBLE_EQ(c.body.mass, 6.0);
    EXPECT_DOUBLE_EQ(c.mass_fraction, 6.0 / 14.0);
    EXPECT_EQ(c.fragments, 3u);
    EXPECT_EQ(c.clusters, 1u);
    EXPECT_EQ(c.single_grains, 2u);
    EXPECT_EQ(c.fragment_sizes, (std::vector<std::size_t>{5, 1, 1}));
    EXPECT_EQ(c.fragment_masses, (std::vector<double>{5.0, 1.0, 1.0}));
    EXPECT_NEAR((c.body.com - Vec3(0.095, 6.17 / 3.0, 0.0)).norm(), 0.0, 1e-12);
}

TEST(Census, MassTieGoesToComponentWithSmallestId) {
    State s;
    s.add(Vec3(0, 0, 0), 0.1, 1.0, 9);
    s.add(Vec3(0.19, 0, 0), 0.1, 1.0, 8);
    s.add(Vec3(3, 0, 0), 0.1, 1.0, 2);
    s.add(Vec3(3.19, 0, 0), 0.1, 1.0, 5);
    Simulation sim = make_sim(std::move(s));
    sim.neighbors.build(sim.state);
    const BodyCensus c = census(sim, 4.0);
    EXPECT_EQ(c.main, (std::vector<std::uint8_t>{0, 0, 1, 1}));
    EXPECT_DOUBLE_EQ(c.mass_fraction, 0.5);
    EXPECT_EQ(c.fragment_sizes, (std::vector<std::size_t>{2}));
    EXPECT_EQ(c.clusters, 1u);
    EXPECT_EQ(c.single_grains, 0u);
}

TEST(Census, AllInactiveGivesEmptyMainBody) {
    State s;
    s.add(Vec3(0, 0, 0), 0.1, 1.0, 0);
    s.add(Vec3(0.19, 0, 0), 0.1, 1.0, 1);
    s.active[0] = s.active[1] = 0;
    Simulation sim = make_sim(std::move(s));
    const BodyCensus c = census(sim, 2.0);
    EXPECT_EQ(c.body.count, 0u);
    EXPECT_EQ(c.mass_fraction, 0.0);
    EXPECT_EQ(c.fragments, 0u);
}

// ---------------------------------------------------------------- escape

TEST(EscapingSlots, SelectsUnboundGrainsBeyondRemovalRadiusRelativeToBody) {
    const double G = kG, r = 0.1, Omega = 40.0;
    const Vec3 c0(1, 2, 3), vcm(0.3, 0, 0);
    State s;
    s.add(c0, r, 1.0, 0);
    const Vec3 dirs[6] = {Vec3::UnitX(),  -Vec3::UnitX(), Vec3::UnitY(),
                          -Vec3::UnitY(), Vec3::UnitZ(),  -Vec3::UnitZ()};
    for (int k = 0; k < 6; ++k)
        s.add(c0 + 0.19 * dirs[k], r, 1.0, std::uint32_t(1 + k));
    // Members spin fast: on their own energy they would be unbound.
    for (std::size_t i = 0; i < 7; ++i)
        s.v[i] = vcm + Omega * Vec3::UnitZ().cross(s.x[i] - c0);
    std::vector<std::uint8_t> member(7, 1);
    const double M = 7.0, d = 5.0, vesc = std::sqrt(2.0 * G * M / d);
    const std::size_t t_unbound = s.add(c0 + Vec3(0, d, 0), 0.01, 1e-3, 100);
    s.v[t_unbound] = vcm + 1.01 * vesc * Vec3::UnitX();
    const std::size_t t_bound = s.add(c0 + Vec3(d, 0, 0), 0.01, 1e-3, 101);
    s.v[t_bound] = vcm + 0.99 * vesc * Vec3::UnitX(); // unbound if v_cm were ignored
    const std::size_t t_near = s.add(c0 + Vec3(0, 0, 2.0), 0.01, 1e-3, 102);
    s.v[t_near] = vcm + 10.0 * vesc * Vec3::UnitZ();
    const std::size_t t_gone = s.add(c0 + Vec3(0, 0, -d), 0.01, 1e-3, 103);
    s.v[t_gone] = vcm + 10.0 * vesc * Vec3::UnitZ();
    s.active[t_gone] = 0;
    member.resize(s.size(), 0);
    const BodyMeasure b = measure_body(s, member);
    ASSERT_DOUBLE_EQ(b.mass, M);
    EXPECT_NEAR(b.extent, 0.19, 1e-12);

    EXPECT_EQ(escaping_slots(s, b, 3.0, G), (std::vector<std::uint32_t>{std::uint32_t(t_unbound)}));
    // A removal radius inside the body: members stay, the fast near grain goes.
    EXPECT_EQ(escaping_slots(s, b, 0.05, G),
              (std::vector<std::uint32_t>{std::uint32_t(t_unbound), std::uint32_t(t_near)}));
    // Twice the mass binds the 1.01 v_esc grain.
    BodyMeasure heavy = b;
    heavy.mass = 2.0 * M;
    EXPECT_TRUE(escaping_slots(s, heavy, 3.0, G).empty());
}

// ---------------------------------------------------------------- holds

namespace {

constexpr double kStep = 5.5e-3;

/// A staircase of n holds numbered from 1: imposed 0.2 + k d_omega, measured a little below.
std::vector<HoldRecord> staircase(int n) {
    std::vector<HoldRecord> h;
    for (int k = 0; k < n; ++k) {
        HoldRecord r;
        r.hold = k + 1;
        r.time = 1.95 * (k + 1);
        r.imposed_spin = 0.2 + k * kStep;
        r.measured_spin = r.imposed_spin - 0.05 * kStep;
        r.eps = 0.001 * k;
        r.mass_fraction = 0.9993;
        h.push_back(r);
    }
    return h;
}

FailureCriteria criteria() {
    FailureCriteria c;
    c.d_omega = kStep;
    return c;
}

} // namespace

TEST(AnalyzeHolds, CleanStaircaseNeverFailsAndPeaksAtLastHold) {
    const auto h = staircase(30);
    const CriticalSpin cs = analyze_holds(h, criteria());
    EXPECT_FALSE(cs.failed);
    EXPECT_EQ(cs.failure_hold, -1);
    EXPECT_EQ(cs.failure_mode, "none");
    EXPECT_DOUBLE_EQ(cs.critical_spin, h.back().measured_spin);
    EXPECT_EQ(cs.critical_hold, 30);
    EXPECT_DOUBLE_EQ(cs.eps_at_critical, h.back().eps);
    EXPECT_FALSE(failure_established(h, criteria(), 0));
}

TEST(AnalyzeHolds, DropBelowHalfStepIsFailureAndCriticalIsPeakBefore) {
    auto h = staircase(16);
    // Hold 10 (index 9): a deficit just inside the threshold, still rising: the peak.
    h[9].measured_spin = h[9].imposed_spin - 0.49 * kStep;
    // Hold 11: just beyond; lower than hold 10.
    h[10].measured_spin = h[10].imposed_spin - 1.6 * kStep;
    // Later holds spin up again above the peak: they come after failure and do not count.
    for (std::size_t k = 11; k < h.size(); ++k)
        h[k].measured_spin = h[k].imposed_spin;
    const CriticalSpin cs = analyze_holds(h, criteria());
    EXPECT_TRUE(cs.failed);
    EXPECT_EQ(cs.failure_mode, "spin_stall");
    EXPECT_EQ(cs.failure_hold, 11);
    EXPECT_EQ(cs.critical_hold, 10);
    EXPECT_DOUBLE_EQ(cs.critical_spin, h[9].measured_spin);
    EXPECT_DOUBLE_EQ(cs.eps_at_critical, h[9].eps);

    // The threshold scales with deficit: at deficit 0.4 hold 10 already fails.
    FailureCriteria tight = criteria();
    tight.deficit = 0.4;
    const CriticalSpin ct = analyze_holds(h, tight);
    EXPECT_EQ(ct.failure_hold, 10);
    EXPECT_EQ(ct.critical_hold, 10); // the failure hold itself is included
}

TEST(AnalyzeHolds, FailureHoldItselfCanBeThePeak) {
    auto h = staircase(8);
    h[5].measured_spin = h[5].imposed_spin - 0.6 * kStep; // fails but above hold 5's spin
    const CriticalSpin cs = analyze_holds(h, criteria());
    EXPECT_EQ(cs.failure_hold, 6);
    EXPECT_EQ(cs.critical_hold, 6);
    EXPECT_DOUBLE_EQ(cs.critical_spin, h[5].measured_spin);
}

TEST(AnalyzeHolds, SheddingWhileSpinFollowsIsMassLoss) {
    auto h = staircase(12);
    const double mf[12] = {0.9993, 0.9993, 0.9995, 0.9990, 0.9985, 0.9980,
                           0.9975, 0.9972, 0.9960, 0.9900, 0.9800, 0.97};
    for (std::size_t k = 0; k < h.size(); ++k)
        h[k].mass_fraction = mf[k];
    const CriticalSpin cs = analyze_holds(h, criteria());
    // Loss from the first record 0.9993: hold 8 (0.9972) is 0.0021 > 0.002.
    EXPECT_TRUE(cs.failed);
    EXPECT_EQ(cs.failure_mode, "mass_loss");
    EXPECT_EQ(cs.failure_hold, 8);
    EXPECT_EQ(cs.critical_hold, 8);
    EXPECT_DOUBLE_EQ(cs.critical_spin, h[7].measured_spin);
}

TEST(AnalyzeHolds, NoisyFollowingSeriesReachesMaxSpinWithoutFailure) {
    auto h = staircase(20);
    // Within tolerance, noisy: every hold gains more than half a step (a hold whose spin
    // falls, so that the peak is not at the end, is a stall by definition), some holds
    // above the imposed spin.
    const double dev[5] = {-0.27, 0.18, -0.12, 0.06, -0.24};
    for (std::size_t k = 0; k < h.size(); ++k)
        h[k].measured_spin = h[k].imposed_spin + dev[k % 5] * kStep;
    const CriticalSpin cs = analyze_holds(h, criteria());
    EXPECT_FALSE(cs.failed);
    EXPECT_EQ(cs.failure_mode, "none");
    EXPECT_EQ(cs.critical_hold, 20);
    EXPECT_DOUBLE_EQ(cs.critical_spin, h[19].measured_spin);
    // the same noise at twice the amplitude stalls where a hold gains only 1 - 0.9 steps
    auto loud = staircase(20);
    for (std::size_t k = 0; k < loud.size(); ++k)
        loud[k].measured_spin = loud[k].imposed_spin + 2.0 * dev[k % 5] * kStep;
    EXPECT_EQ(analyze_holds(loud, criteria()).failure_mode, "spin_stall");
}

TEST(AnalyzeHolds, ElasticLagThatKeepsGainingIsNotFailure) {
    // As in the N = 3000 runs: every hold gains 97 % of its step, so the lag grows to
    // 0.03 k steps; at 30 holds it is 0.9 step, still below the 3-step lag limit.
    auto h = staircase(30);
    for (std::size_t k = 0; k < h.size(); ++k)
        h[k].measured_spin = h[k].imposed_spin - 0.03 * double(k) * kStep;
    const CriticalSpin cs = analyze_holds(h, criteria());
    EXPECT_FALSE(cs.failed) << cs.failure_mode;
    EXPECT_EQ(cs.critical_hold, 30);
}

TEST(AnalyzeHolds, SlowCreepPastThreeStepsOfLagIsFailure) {
    // Each hold gains 0.8 of its step (no stall), so the lag passes 3 steps at k = 16.
    auto h = staircase(25);
    for (std::size_t k = 0; k < h.size(); ++k)
        h[k].measured_spin = h[k].imposed_spin - 0.2 * double(k) * kStep;
    const CriticalSpin cs = analyze_holds(h, criteria());
    EXPECT_TRUE(cs.failed);
    EXPECT_EQ(cs.failure_mode, "spin_deficit");
    EXPECT_EQ(cs.failure_hold, 17); // index 16, hold numbers start at 1
    EXPECT_EQ(cs.critical_hold, 17); // still rising: the failure hold is the peak
    FailureCriteria loose = criteria();
    loose.lag = 10.0;
    EXPECT_FALSE(analyze_holds(h, loose).failed);
}

TEST(FailureEstablished, CountsRecordsAfterTheFailure) {
    auto h = staircase(11);
    h[10].measured_spin = h[10].imposed_spin - kStep; // failure at the last record
    EXPECT_TRUE(failure_established(h, criteria(), 0));
    EXPECT_FALSE(failure_established(h, criteria(), 1));
    for (int extra = 1; extra <= 3; ++extra) {
        HoldRecord r = h.back();
        r.hold += 1;
        r.imposed_spin += kStep;
        h.push_back(r);
        EXPECT_TRUE(failure_established(h, criteria(), extra)) << extra;
        EXPECT_FALSE(failure_established(h, criteria(), extra + 1)) << extra;
    }
    EXPECT_FALSE(failure_established(staircase(11), criteria(), 0));
    EXPECT_FALSE(failure_established({}, criteria(), 0));
}

TEST(AnalyzeHolds, CriticalSpinIsALowerBoundWhenNoFailureOrTheSpinStillRisesAfterIt) {
    // no failure: the spin was still following the staircase when the records end
    CriticalSpin cs = analyze_holds(staircase(20), criteria());
    EXPECT_TRUE(cs.lower_bound);
    EXPECT_EQ(cs.lower_bound_reason, "no_failure");

    // a creeping body: it keeps 80 % of each increment from hold 6 on, so the lag test fires,
    // and the holds after it still rise: the critical spin is where the lag crossed 3 steps
    auto creep = staircase(30);
    for (std::size_t k = 5; k < creep.size(); ++k)
        creep[k].measured_spin = creep[k - 1].measured_spin + 0.8 * kStep;
    cs = analyze_holds(creep, criteria());
    ASSERT_TRUE(cs.failed);
    EXPECT_EQ(cs.failure_mode, "spin_deficit");
    EXPECT_TRUE(cs.lower_bound);
    EXPECT_EQ(cs.lower_bound_reason, "still_rising");
    EXPECT_EQ(cs.creep_onset_hold, 6); // the first hold that kept less than 90 %

    // a real peak: the spin falls after it; not a lower bound
    auto peak = staircase(20);
    for (std::size_t k = 12; k < peak.size(); ++k)
        peak[k].measured_spin = peak[11].measured_spin - 2.0 * kStep * double(k - 11);
    cs = analyze_holds(peak, criteria());
    ASSERT_TRUE(cs.failed);
    EXPECT_FALSE(cs.lower_bound);
    EXPECT_EQ(cs.lower_bound_reason, "");
    EXPECT_EQ(cs.critical_hold, 12);
    EXPECT_EQ(cs.creep_onset_hold, 13);

    // a stall that flattens: later records within still_rising * d_omega of the peak are a
    // plateau, not a rise; just above it they are
    auto stall = staircase(20);
    for (std::size_t k = 12; k < stall.size(); ++k) stall[k].measured_spin = stall[11].measured_spin;
    stall.back().measured_spin = stall[11].measured_spin + 0.49 * kStep;
    cs = analyze_holds(stall, criteria());
    ASSERT_TRUE(cs.failed);
    EXPECT_EQ(cs.failure_mode, "spin_stall");
    EXPECT_FALSE(cs.lower_bound);
    stall.back().measured_spin = stall[11].measured_spin + 0.51 * kStep;
    EXPECT_TRUE(analyze_holds(stall, criteria()).lower_bound);

    // mass loss is a failure however the spin moves
    auto shed = creep;
    for (std::size_t k = 8; k < shed.size(); ++k) shed[k].mass_fraction = 0.99;
    cs = analyze_holds(shed, criteria());
    EXPECT_EQ(cs.failure_mode, "mass_loss");
    EXPECT_FALSE(cs.lower_bound);

    // a clean staircase has no onset of creep
    EXPECT_EQ(analyze_holds(staircase(20), criteria()).creep_onset_hold, -1);
}

TEST(AnalyzeHolds, MassLostInTheFirstHoldCountsAgainstTheMassAtTheStartOfTheSpinUp) {
    // a body that shed 1 % before its first record and holds its spin from then on
    auto h = staircase(12);
    for (auto& r : h) r.mass_fraction = 0.9893;
    // against the first record (no start reference) nothing is lost
    EXPECT_FALSE(analyze_holds(h, criteria()).failed);
    // against the main body at the start of the spin-up (0.9993) the first hold lost 1 %
    const CriticalSpin cs = analyze_holds(h, criteria(), 0.9993);
    ASSERT_TRUE(cs.failed);
    EXPECT_EQ(cs.failure_mode, "mass_loss");
    EXPECT_EQ(cs.failure_hold, 1);
    EXPECT_TRUE(failure_established(h, criteria(), 3, 0.9993));
    EXPECT_FALSE(failure_established(h, criteria(), 3));
    // grains loose before the spin-up are not a failure: the reference is the main body then
    EXPECT_FALSE(analyze_holds(h, criteria(), 0.9894).failed);
}

TEST(AnalyzeHolds, EmptySeriesAndBadCriteria) {
    const CriticalSpin cs = analyze_holds({}, criteria());
    EXPECT_FALSE(cs.failed);
    EXPECT_EQ(cs.critical_hold, -1);
    FailureCriteria bad = criteria();
    bad.d_omega = 0.0;
    EXPECT_THROW(analyze_holds(staircase(3), bad), std::invalid_argument);
    bad = criteria();
    bad.deficit = -1.0;
    EXPECT_THROW(analyze_holds(staircase(3), bad), std::invalid_argument);
    bad = criteria();
    bad.creep_keep = 1.5;
    EXPECT_THROW(analyze_holds(staircase(3), bad), std::invalid_argument);
    bad = criteria();
    bad.still_rising = -0.1;
    EXPECT_THROW(analyze_holds(staircase(3), bad), std::invalid_argument);
}
