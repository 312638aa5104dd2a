// The spin increment of the protocol itself (engine/spinup.cpp end_hold, docs/model.md section 8)
// on a set-up run: at a hold's end the main body gains exactly I_body z dOmega of angular
// momentum about its centre of mass, I_body including the grains' own (2/5) m r^2, and no
// other grain changes. Two runs from the same packing, one with the increment and one
// without, are bit-identical up to the hold's end, so their difference is the increment.

#include "engine/measure.hpp"
#include "tests/support.hpp"
#include "pipeline/run/run.hpp"
#include "pipeline/scene/scene.hpp"

#include <Eigen/Core>
#include <gtest/gtest.h>
#include <omp.h>

#include <cmath>
#include <cstdio>
#include <string>
#include <vector>

using namespace rubble;
using rubble::test::OneThread;
using rubble::test::Threads;
using rubble::test::shared_packings;

namespace {

/// The packing of integration_run's small scene (300 grains, a short preparation), from the
/// cache the integration tests share.
using rubble::test::small_scene;

} // namespace

TEST(SpinUp, HoldEndIncrementAddsInertiaTimesDOmegaToTheMainBody) {
    Threads threads(1);
    Scene scene = small_scene();
    scene.core_radius = 0.5;
    scene.cohesion.interface = 0.05;
    scene.cohesion.core = 0.01;
    scene.spinup.omega0 = 0.8;
    PackingReport rep;
    const State packing = obtain_packing(scene, shared_packings(), rep, true);
    RunSetup with = setup_run(scene, packing);
    RunSetup without = setup_run(scene, packing);
    without.spin.d_omega = 0.0;
    const double d_omega = with.spin.d_omega;
    ASSERT_GT(d_omega, 0.0);
    SpinUpState st_with, st_without;
    // one hold and its end, where the increment is given
    const std::uint64_t n = with.spin.hold_steps;
    ASSERT_EQ(advance_spinup(*with.sim, with.spin, st_with, n), n);
    ASSERT_EQ(advance_spinup(*without.sim, without.spin, st_without, n), n);
    ASSERT_EQ(st_with.hold, 1);
    ASSERT_EQ(st_with.escaped, 0u);
    const State& a = without.sim->state;
    const State& b = with.sim->state;
    ASSERT_EQ(a.x, b.x); // the same positions: only the increment differs

    const BodyCensus c = census(*without.sim, st_without.initial_mass);
    // the centre of mass and inertia tensor of the main body, from the grains
    Vec3 com = Vec3::Zero();
    double mass = 0.0;
    std::size_t members = 0;
    for (std::size_t i = 0; i < a.size(); ++i) {
        if (!c.main[i] || !a.active[i])
            continue;
        com += a.m[i] * a.x[i];
        mass += a.m[i];
        ++members;
    }
    com /= mass;
    Eigen::Matrix3d I = Eigen::Matrix3d::Zero();
    double own = 0.0;
    Vec3 dL = Vec3::Zero(); // grain by grain: m d x (v_b - v_a) + (2/5) m r^2 (w_b - w_a)
    for (std::size_t i = 0; i < a.size(); ++i) {
        if (!c.main[i] || !a.active[i]) {
            EXPECT_EQ(a.v[i], b.v[i]) << "debris slot " << i << " was spun";
            EXPECT_EQ(a.w[i], b.w[i]) << "debris slot " << i << " was spun";
            continue;
        }
        const Vec3 d = a.x[i] - com;
        const double Ii = 0.4 * a.m[i] * a.r[i] * a.r[i];
        I += a.m[i] * (d.squaredNorm() * Eigen::Matrix3d::Identity() - d * d.transpose()) +
             Ii * Eigen::Matrix3d::Identity();
        own += Ii;
        dL += a.m[i] * d.cross(b.v[i] - a.v[i]) + Ii * (b.w[i] - a.w[i]);
    }
    const Vec3 expected = I.col(2) * d_omega;
    const double rel = (dL - expected).norm() / expected.norm();
    std::printf("main body %zu of %zu grains; dL (%.6e, %.6e, %.6e), I z dOmega (%.6e, %.6e, "
                "%.6e), relative error %.2e; off-axis part of I z %.2e of I_zz, grain spins' "
                "share %.2e\n",
                members, a.size(), dL.x(), dL.y(), dL.z(), expected.x(), expected.y(), expected.z(),
                rel, std::hypot(I(0, 2), I(1, 2)) / I(2, 2), own / I(2, 2));
    // a real packing: I z is not exactly along z, and the grains' own inertia matters
    EXPECT_GT(std::hypot(I(0, 2), I(1, 2)), 1e-6 * I(2, 2));
    EXPECT_GT(own, 1e-3 * I(2, 2));
    // round-off of v + dOmega z x d against |v| ~ 0.8 |d|: ~1e-15 relative measured
    EXPECT_LT(rel, 1e-12);
}
