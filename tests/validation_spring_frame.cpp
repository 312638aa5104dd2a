// The frame the contact springs live in (docs/model.md 3.2, 3.3: the tilt and the twirl) and the
// force their limits are taken on (the limit basis). A spring is attached to both grains at
// the contact point: in a rigidly turning body it turns with them, so every contact force
// seen from the body stays what it was. The sliding and rolling limits of a cohesive
// contact, on the net normal force or on its repulsive part, against their closed forms.

#include "engine/isa.hpp"
#include "engine/contact_law.hpp"
#include "tests/support.hpp"
#include "engine/pair_loop.hpp"
#include "engine/simulation.hpp"

#include <Eigen/Geometry>
#include <gtest/gtest.h>
#include <omp.h>

#include <algorithm>
#include <cmath>
#include <vector>

using namespace rubble;
using rubble::test::OneThread;
using rubble::test::Threads;
using rubble::test::shared_packings;

namespace {

/// The study's law at a stiffness of 1e4: Hertz, dashpot, cohesion, friction, rolling.
ContactParams full_law(bool turning) {
    ContactParams p;
    p.k_n = 1e4;
    p.gamma_n = 5.0;
    p.mu = 0.5;
    p.mu_r = 0.8;
    p.eta_r = 0.3;
    p.sigma_yy = {2.0, 2.0, 2.0};
    p.turning_springs = turning;
    return p;
}

/// The body's turn about the oblique axis u at spin |Omega| after time t.
Eigen::Matrix3d turn(const Vec3& Omega, double t) {
    return Eigen::AngleAxisd(Omega.norm() * t, Omega.normalized()).toRotationMatrix();
}

/// Largest change over a whole turn of a rigidly spinning dimer's force and torques, seen in
/// the body frame, relative to their sizes at the start; also the tangential force's size.
struct TurnDrift {
    double force = 0.0;    ///< max |R^T F - F_0| / |F_0|
    double torque = 0.0;   ///< max |R^T tau_i - tau_i0| / |tau_i0|
    double tangential = 0.0; ///< |F_t| at the start over mu F_n: the spring's load
    double rolling = 0.0;    ///< |M| at the start over its limit
};

/// A cohesive dimer, its tangential spring and its rolling and twisting spring loaded to
/// below their limits (sticking), then turned rigidly through a full turn about an oblique
/// axis in `steps` steps of the law (reference evaluate<>()), the positions, velocities
/// and spins of the rigid motion set exactly at every step.
TurnDrift dimer_turn(bool turning, int steps) {
    const ContactParams p = full_law(turning);
    const double ri = 1.0, rj = 0.8, mi = 4.2, mj = 2.1;
    // overlap where Hertz is 1.5 times the cohesion: the contact is pressed
    const double Fc = pair_constants(ri, rj, mi, mj).coh_area * p.sigma_yy[0];
    const double xi = std::pow(1.5 * Fc / p.k_n, 2.0 / 3.0);
    const Vec3 n0 = Vec3(0.3, -0.5, 0.8).normalized(); // from j to i, 37 deg off the axis
    const Vec3 c0(0.4, 0.1, -0.3);                     // the pair's centre, off the axis
    const Vec3 xi0 = c0 + 0.5 * (ri + rj - xi) * n0, xj0 = c0 - 0.5 * (ri + rj - xi) * n0;
    const Vec3 Omega = 1.2 * Vec3(0.2, 0.1, 1.0).normalized();
    const double period = 2.0 * M_PI / Omega.norm(), dt = period / steps;
    // loaded springs in the tangent plane at the start (a shear and a roll and twist that
    // happened before): a third of the sliding limit, half the rolling limit
    const double fn = p.k_n * xi * std::sqrt(xi) - Fc, kt = p.kt_ratio * 1.5 * p.k_n * std::sqrt(xi);
    Vec3 t1 = Vec3(1.0, 0.0, 0.0);
    t1 = (t1 - t1.dot(n0) * n0).normalized();
    const Vec3 t2 = n0.cross(t1);
    History h;
    h.n = n0;
    h.s = (0.33 * p.mu * std::abs(fn) / kt) * (0.6 * t1 + 0.8 * t2);
    const double Rr = ri * rj / (ri + rj);
    h.M = 0.5 * p.mu_r * Rr * std::abs(fn) * (0.48 * t1 - 0.6 * t2 + 0.64 * n0); // with twist
    TurnDrift d;
    ContactForce first{};
    for (int k = 0; k <= steps; ++k) {
        const Eigen::Matrix3d R = turn(Omega, k * dt);
        Geometry g;
        const Vec3 xa = R * xi0, xb = R * xj0;
        g.xi = ri + rj - (xa - xb).norm();
        g.n = (xa - xb).normalized();
        g.ri = ri;
        g.rj = rj;
        g.mi = mi;
        g.mj = mj;
        g.vi = Omega.cross(xa);
        g.vj = Omega.cross(xb);
        g.wi = g.wj = Omega;
        g.sigma_yy = p.sigma_yy[0];
        g.dt = dt;
        // the history as the step before left it: at k = 0 the loaded springs, turned into
        // the frame of one step before so that the first step turns them into this one
        if (k == 0) {
            const Eigen::Matrix3d Rb = turn(Omega, -dt);
            h.n = Rb * h.n;
            h.s = Rb * h.s;
            h.M = Rb * h.M;
        }
        const ContactForce cf = evaluate<true, true, true>(g, p, h);
        const Vec3 F = R.transpose() * cf.F, T = R.transpose() * cf.tau_i;
        if (k == 0) {
            first = ContactForce{F, T, Vec3::Zero(), cf.fn};
            const Vec3 ft = cf.F - cf.F.dot(g.n) * g.n;
            d.tangential = ft.norm() / (p.mu * std::abs(cf.fn));
            d.rolling = h.M.norm() / (p.mu_r * Rr * std::abs(cf.fn));
            continue;
        }
        d.force = std::max(d.force, (F - first.F).norm() / first.F.norm());
        d.torque = std::max(d.torque, (T - first.tau_i).norm() / first.tau_i.norm());
    }
    return d;
}

} // namespace

TEST(SpringFrame, StickingDimerInRigidRotationKeepsItsBodyFrameForceAndTorqueTo1e8) {
    const TurnDrift d = dimer_turn(true, 200000);
    ASSERT_GT(d.tangential, 0.2); // the springs are loaded, and sticking
    ASSERT_LT(d.tangential, 0.5);
    ASSERT_GT(d.rolling, 0.3);
    ASSERT_LT(d.rolling, 0.7);
    EXPECT_LT(d.force, 1e-8);
    EXPECT_LT(d.torque, 1e-8);
    RecordProperty("force_drift", std::to_string(d.force));
    RecordProperty("torque_drift", std::to_string(d.torque));
}

TEST(SpringFrame, TheTwirlsErrorOverATurnFallsAsTheSquareOfTheStep) {
    // Cayley form: 2 pi theta^2 / 12 a turn, theta the twirl of one step
    const TurnDrift a = dimer_turn(true, 20000), b = dimer_turn(true, 40000);
    EXPECT_GT(a.force, 1e-10); // above round-off, so that the ratio means something
    EXPECT_NEAR(a.force / b.force, 4.0, 0.4);
    EXPECT_NEAR(a.torque / b.torque, 4.0, 0.4);
}

TEST(SpringFrame, InTheLabFrameASpinningBodysSpringsStayFixedInSpaceAndItsForcesTurn) {
    // The springs carried by the tilt alone (contact.spring_frame "lab"): over a turn the
    // tangential force has turned against the body by 2 pi (Omega . n) / |Omega| about n (here
    // the normal is 37 deg off the axis: 288 deg), whatever the step.
    for (const int steps : {20000, 200000}) {
        const TurnDrift d = dimer_turn(false, steps);
        EXPECT_GT(d.force, 0.05) << steps;
        EXPECT_GT(d.torque, 0.05) << steps;
    }
}

namespace {

/// A cluster of seven grains (a centre and six neighbours, pressed into it), all pairs in
/// contact, turned rigidly through the engine's pair loop (Simulation::compute_forces); the
/// springs loaded first by a shear and a relative spin of each grain. Returns the largest
/// change over a turn of any grain's force and torque in the body frame, relative to the
/// largest force and torque.
std::pair<double, double> cluster_turn(bool turning, int steps) {
    OneThread one;
    ContactParams p = full_law(turning);
    State s;
    const double r = 0.5, m = 1.0;
    s.add(Vec3(0.05, -0.02, 0.03), r, m, 0);
    const Vec3 dirs[6] = {Vec3(1, 0.1, 0), Vec3(-1, 0.2, 0.1), Vec3(0.1, 1, -0.1),
                          Vec3(0, -1, 0.3), Vec3(0.2, 0.1, 1), Vec3(-0.1, 0, -1)};
    for (int k = 0; k < 6; ++k) {
        const double rk = r * (0.8 + 0.05 * k);
        s.add(s.x[0] + (r + rk - 0.004 * (1 + k % 3)) * dirs[k].normalized(), rk, m * rk * rk * rk / (r * r * r),
              std::uint32_t(k + 1));
    }
    const double dt = 1e-5;
    Simulation sim(s, p, nullptr, dt, 0.05);
    sim.rebuild_neighbors();
    // load the springs: each outer grain slides and rolls a little against the centre
    for (int k = 0; k < 2000; ++k) {
        for (std::size_t i = 1; i < sim.state.size(); ++i) {
            const Vec3 d = (sim.state.x[i] - sim.state.x[0]).normalized();
            Vec3 u = Vec3(0.3, -0.2, 0.5).cross(d);
            sim.state.v[i] = 0.02 * u;
            sim.state.w[i] = 0.05 * (d + 0.5 * u);
        }
        sim.compute_forces();
    }
    const std::vector<Vec3> x0 = sim.state.x;
    Vec3 com = Vec3::Zero();
    for (const Vec3& x : x0) com += x / double(x0.size());
    const Vec3 Omega = 1.2 * Vec3(-0.3, 0.4, 1.0).normalized();
    const double period = 2.0 * M_PI / Omega.norm();
    sim.dt = period / steps;
    std::vector<Vec3> f0, t0;
    double fmax = 0.0, tmax = 0.0, df = 0.0, dtq = 0.0;
    for (int k = 0; k <= steps; ++k) {
        const Eigen::Matrix3d R = turn(Omega, k * sim.dt);
        for (std::size_t i = 0; i < x0.size(); ++i) {
            sim.state.x[i] = com + R * (x0[i] - com);
            sim.state.v[i] = Omega.cross(sim.state.x[i] - com);
            sim.state.w[i] = Omega;
        }
        sim.compute_forces();
        if (k == 0) {
            for (std::size_t i = 0; i < x0.size(); ++i) {
                f0.push_back(sim.state.f[i]);
                t0.push_back(sim.state.tau[i]);
                fmax = std::max(fmax, f0.back().norm());
                tmax = std::max(tmax, t0.back().norm());
            }
            continue;
        }
        for (std::size_t i = 0; i < x0.size(); ++i) {
            df = std::max(df, (R.transpose() * sim.state.f[i] - f0[i]).norm());
            dtq = std::max(dtq, (R.transpose() * sim.state.tau[i] - t0[i]).norm());
        }
    }
    EXPECT_EQ(sim.stats.contacts, 6u);
    return {df / fmax, dtq / tmax};
}

} // namespace

TEST(SpringFrame, LoadedClusterInRigidRotationKeepsItsBodyFrameForcesTo1e8InEveryPairLoopCopy) {
    // The first k = 0 forces already hold the turn of one step (the springs were loaded
    // at rest): what is compared is every later step against that one.
    std::vector<PairLoopFn> copies = {&isa_base::pair_loop};
    if (PairLoopFn avx = avx512_pair_loop()) copies.push_back(avx);
    for (PairLoopFn fn : copies) {
        force_pair_loop(fn);
        const auto [df, dtq] = cluster_turn(true, 100000);
        EXPECT_LT(df, 1e-8);
        EXPECT_LT(dtq, 1e-8);
        const auto [lf, ltq] = cluster_turn(false, 100000);
        EXPECT_GT(lf, 1e-3); // the lab frame: the forces turn against the body
    }
    force_pair_loop(nullptr);
}

// ---------------------------------------------------------------------------------------
// The limit basis (model.md 3.2): a cohesive pair at rest, pulled tangentially and twisted
// into a roll until both springs are fully mobilised. Net: mu |f_e - F_c|; repulsive:
// mu f_e. Three loads: pressed (f_e = 2 F_c), balanced (f_e = F_c: the net basis leaves it
// no friction at all) and pulled (f_e = F_c / 2: net friction grows as the pair is pulled).

TEST(LimitBasis, CohesivePairSlidesAndRollsAtTheClosedFormLimitOfEachBasis) {
    const double ri = 1.0, rj = 0.7, mi = 1.0, mj = 0.343, dt = 1e-4;
    for (const bool repulsive : {false, true}) {
        for (const double load : {2.0, 1.0, 0.5}) {
            ContactParams p = full_law(true);
            p.gamma_n = 0.0;
            p.repulsive_limit = repulsive;
            const PairConstants pc = pair_constants(ri, rj, mi, mj);
            const double Fc = pc.coh_area * p.sigma_yy[0];
            const double xi = std::pow(load * Fc / p.k_n, 2.0 / 3.0);
            const double fe = p.k_n * xi * std::sqrt(xi);
            const double Fn = repulsive ? fe : std::abs(fe - Fc);
            Geometry g{};
            g.xi = xi;
            g.n = Vec3(0.0, 0.0, 1.0);
            g.ri = ri;
            g.rj = rj;
            g.mi = mi;
            g.mj = mj;
            g.vi = Vec3(1e-2, 0.0, 0.0); // the pull: i slides along +x over j
            g.vj = Vec3::Zero();
            // a roll about y with opposite spins (no mean spin about n, so no twirl)
            g.wi = Vec3(0.0, 0.3, 0.0);
            g.wj = Vec3(0.0, -0.3, 0.0);
            g.sigma_yy = p.sigma_yy[0];
            g.dt = dt;
            History h;
            ContactForce cf{};
            for (int k = 0; k < 20000; ++k) cf = evaluate<true, true, true>(g, p, h);
            const double ft = std::hypot(cf.F.x(), cf.F.y());
            const double M = h.M.norm();
            const double Rr = pc.roll_radius;
            EXPECT_NEAR(cf.fn, fe - Fc, 1e-12 * Fc);
            EXPECT_NEAR(ft, p.mu * Fn, 1e-12 * Fc) << "repulsive " << repulsive << " load " << load;
            EXPECT_NEAR(M, p.mu_r * Rr * Fn, 1e-12 * Rr * Fc)
                << "repulsive " << repulsive << " load " << load;
            if (Fn > 1e-9 * Fc) {
                // friction opposes the contact point's slip, vc = v_i - v_j + w_i x l_i - w_j x l_j
                const double vcx = g.vi.x() - 0.3 * (ri - 0.5 * xi) + 0.3 * (rj - 0.5 * xi);
                EXPECT_LT(cf.F.x() * vcx, 0.0);
                EXPECT_LT(h.M.y(), 0.0); // the rolling moment opposes the roll
            }
        }
    }
}
