// The spin-up increment (docs/model.md section 8): v_i += dOmega z x (x_i - x_cm), w_i += dOmega z
// for every grain of the main body adds exactly I_body z dOmega of angular momentum about the
// centre of mass, I_body the body's inertia tensor including each grain's own (2/5) m r^2.
// The reference here is computed from the grains directly (not by measure_body).

#include "engine/grains.hpp"
#include "engine/random.hpp"
#include "engine/spinup.hpp"

#include <Eigen/Core>
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <vector>

using namespace rubble;

namespace {

/// Inertia tensor about c of the active members, grains' own (2/5) m r^2 included.
Eigen::Matrix3d body_inertia(const State& s, const std::vector<std::uint8_t>& member,
                             const Vec3& c) {
    Eigen::Matrix3d I = Eigen::Matrix3d::Zero();
    for (std::size_t i = 0; i < s.size(); ++i) {
        if (!member[i] || !s.active[i])
            continue;
        const Vec3 d = s.x[i] - c;
        I += s.m[i] * (d.squaredNorm() * Eigen::Matrix3d::Identity() - d * d.transpose()) +
             0.4 * s.m[i] * s.r[i] * s.r[i] * Eigen::Matrix3d::Identity();
    }
    return I;
}

/// Centre of mass of the active members.
Vec3 centre_of_mass(const State& s, const std::vector<std::uint8_t>& member) {
    Vec3 mx = Vec3::Zero();
    double m = 0.0;
    for (std::size_t i = 0; i < s.size(); ++i) {
        if (!member[i] || !s.active[i])
            continue;
        mx += s.m[i] * s.x[i];
        m += s.m[i];
    }
    return mx / m;
}

/// Angular momentum about c of the active members of b minus that of a, taken grain by grain
/// (m d x (v_b - v_a) + (2/5) m r^2 (w_b - w_a)), so that the large L of the spin before the
/// increment does not cost digits.
Vec3 angular_momentum_change(const State& a, const State& b,
                             const std::vector<std::uint8_t>& member, const Vec3& c) {
    Vec3 dL = Vec3::Zero();
    for (std::size_t i = 0; i < a.size(); ++i) {
        if (!member[i] || !a.active[i])
            continue;
        dL += a.m[i] * (a.x[i] - c).cross(b.v[i] - a.v[i]) +
              0.4 * a.m[i] * a.r[i] * a.r[i] * (b.w[i] - a.w[i]);
    }
    return dL;
}

/// A lopsided body: 400 polydisperse grains in a random cloud, squeezed into a triaxial
/// ellipsoid whose axes are tilted off z, shifted off the origin, already spinning about a
/// tilted axis with random motions on top. Its inertia tensor has off-diagonal terms of a
/// few percent of its diagonal, so I z is not along z.
State lopsided_body() {
    GrainSpec gs;
    gs.count = 400;
    Rng rng(2024);
    State s = random_cloud(gs, 1.6, rng);
    const Eigen::Matrix3d tilt =
        (Eigen::AngleAxisd(0.5, Vec3(1, 2, 0.5).normalized())).toRotationMatrix();
    const Eigen::Matrix3d squeeze = Vec3(1.3, 0.8, 0.6).asDiagonal();
    const Vec3 offset(0.3, -0.7, 1.1);
    const Vec3 spin(0.2, -0.3, 0.9);
    for (std::size_t i = 0; i < s.size(); ++i) {
        s.x[i] = tilt * squeeze * s.x[i] + offset;
        s.v[i] = spin.cross(s.x[i] - offset) +
                 Vec3(rng.uniform(-0.1, 0.1), rng.uniform(-0.1, 0.1), rng.uniform(-0.1, 0.1));
        s.w[i] = spin + Vec3(rng.uniform(-1, 1), rng.uniform(-1, 1), rng.uniform(-1, 1));
    }
    return s;
}

} // namespace

TEST(SpinUp, IncrementAddsInertiaTimesDOmegaOfAngularMomentum) {
    State before = lopsided_body();
    const std::size_t n = before.size();
    // the main body: all but every seventh grain (debris); every eleventh grain inactive
    std::vector<std::uint8_t> member(n, 1);
    for (std::size_t i = 0; i < n; i += 7)
        member[i] = 0;
    for (std::size_t i = 3; i < n; i += 11)
        before.active[i] = 0;
    const Vec3 com = centre_of_mass(before, member);
    const Eigen::Matrix3d I = body_inertia(before, member, com);
    // the body is lopsided: I z has x and y components of more than a percent of I_zz
    const Vec3 Iz = I.col(2);
    ASSERT_GT(std::hypot(Iz.x(), Iz.y()), 1e-2 * Iz.z());
    // the grains' own inertia is a part of I_zz far above round-off
    double own = 0.0;
    for (std::size_t i = 0; i < n; ++i)
        if (member[i] && before.active[i])
            own += 0.4 * before.m[i] * before.r[i] * before.r[i];
    ASSERT_GT(own, 1e-4 * Iz.z());

    for (const double d_omega : {5.5e-3, -2e-2, 0.3}) {
        State after = before;
        spin_up(after, member, com, d_omega);
        const Vec3 dL = angular_momentum_change(before, after, member, com);
        const Vec3 expected = Iz * d_omega;
        const double rel = (dL - expected).norm() / expected.norm();
        std::printf("dOmega %+.4f: dL (%.6e, %.6e, %.6e), I z dOmega (%.6e, %.6e, %.6e), "
                    "relative error %.2e (grain spins' share of I_zz %.2e)\n",
                    d_omega, dL.x(), dL.y(), dL.z(), expected.x(), expected.y(), expected.z(), rel,
                    own / Iz.z());
        // round-off: each grain's v_b - v_a carries a rounding of |v| ~ 1 against a change of
        // |dOmega| |d| ~ 5e-3, about 1e-14 relative; measured 1e-15 to 1e-14
        EXPECT_LT(rel, 1e-12) << "dOmega " << d_omega;
        // the increment moves no centre of mass: sum m dOmega z x (x - x_cm) = 0
        Vec3 dP = Vec3::Zero();
        double mass = 0.0;
        for (std::size_t i = 0; i < n; ++i) {
            if (!member[i] || !before.active[i])
                continue;
            dP += before.m[i] * (after.v[i] - before.v[i]);
            mass += before.m[i];
        }
        EXPECT_LT(dP.norm(), 1e-12 * mass * std::abs(d_omega));
        // debris and inactive grains are left exactly as they were
        for (std::size_t i = 0; i < n; ++i) {
            if (member[i] && before.active[i])
                continue;
            EXPECT_EQ(after.v[i], before.v[i]) << "slot " << i;
            EXPECT_EQ(after.w[i], before.w[i]) << "slot " << i;
        }
    }
}
