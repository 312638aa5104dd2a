// Self-gravity (docs/model.md section 4 and 13): the direct sum against the uniform sphere,
// exact action-reaction, and force as the gradient of the potential.

#include "engine/grains.hpp"
#include "engine/gravity.hpp"
#include "engine/random.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <cstring>
#include <vector>

using namespace rubble;

namespace {

/// Equal points, one at the centre of every cell of a cubic lattice of spacing a whose
/// centre lies inside the unit sphere; total mass M.
State lattice_sphere(double a, double M) {
    State s;
    const long L = long(1.0 / a) + 2;
    std::uint32_t id = 0;
    for (long i = -L; i <= L; ++i)
        for (long j = -L; j <= L; ++j)
            for (long k = -L; k <= L; ++k) {
                const Vec3 p = a * Vec3(double(i) + 0.5, double(j) + 0.5, double(k) + 0.5);
                if (p.squaredNorm() < 1.0) s.add(p, 0.5 * a, 1.0, id++);
            }
    for (double& m : s.m) m = M / double(s.size());
    return s;
}

State random_points(std::size_t n, std::uint64_t seed) {
    GrainSpec spec;
    spec.count = n;
    Rng rng(seed);
    return random_cloud(spec, 2.0, rng);
}

} // namespace

TEST(DirectGravity, LatticeSpherePotentialWithinOnePercentOfUniformSphere) {
    // Lattice: spacing a = 0.1016 (cell centres inside the unit sphere): N = 4032 points.
    // Discreteness: each point stands for a cube of side a, so the body the lattice samples
    // has the volume N a^3, i.e. radius R = (3 N a^3 / (4 pi))^{1/3} = 1.0032; and the pair
    // sum leaves out the self-energy of every cube, -0.94116 G m^2 / a each, which is
    // +0.4 % of the total at this N (it falls as N^{-2/3}).
    const double a = 0.1016, M = 2.5, G = kG;
    const State s = lattice_sphere(a, M);
    const double N = double(s.size());
    ASSERT_GT(s.size(), 3900u);
    ASSERT_LT(s.size(), 4200u);
    const double R = std::cbrt(3.0 * N * a * a * a / (4.0 * M_PI));
    const double U_ref = -3.0 * G * M * M / (5.0 * R);
    DirectGravity grav(G);
    const double U = grav.potential(s);
    EXPECT_NEAR(U / U_ref, 1.0, 0.01);
    // with the cube self-energies restored the lattice is within 0.3 %
    const double m = M / N;
    const double U_cubes = U - N * 0.9411563 * G * m * m / a;
    EXPECT_NEAR(U_cubes / U_ref, 1.0, 0.003);
    RecordProperty("N", std::to_string(s.size()));
    RecordProperty("U_over_ref", std::to_string(U / U_ref));
    RecordProperty("U_corrected_over_ref", std::to_string(U_cubes / U_ref));
}

TEST(DirectGravity, PairForcesAreBitwiseEqualAndOpposite) {
    DirectGravity grav(kG);
    Rng rng(77);
    for (int trial = 0; trial < 2000; ++trial) {
        State s;
        s.add(Vec3(rng.uniform(-1, 1), rng.uniform(-1, 1), rng.uniform(-1, 1)), 0.05,
              rng.uniform(1e-3, 1e-1), 0);
        s.add(Vec3(rng.uniform(-1, 1), rng.uniform(-1, 1), rng.uniform(-1, 1)), 0.05,
              rng.uniform(1e-3, 1e-1), 1);
        std::vector<Vec3> f;
        grav.forces(s, f);
        ASSERT_EQ(f.size(), 2u);
        const Vec3 minus = -f[1];
        ASSERT_EQ(std::memcmp(f[0].data(), minus.data(), 3 * sizeof(double)), 0)
            << "trial " << trial << ": " << f[0].transpose() << " vs " << f[1].transpose();
        // Newton: G m_i m_j / d^2 towards the other particle
        const Vec3 d = s.x[1] - s.x[0];
        const Vec3 expect = kG * s.m[0] * s.m[1] / d.squaredNorm() * d.normalized();
        ASSERT_LT((f[0] - expect).norm(), 1e-14 * expect.norm());
        ASSERT_NEAR(grav.potential(s) / (-kG * s.m[0] * s.m[1] / d.norm()), 1.0, 1e-15);
    }
}

TEST(DirectGravity, ForcesOnRandomCloudSumToZero) {
    const State s = random_points(500, 11);
    DirectGravity grav(kG);
    std::vector<Vec3> f;
    grav.forces(s, f);
    Vec3 sum = Vec3::Zero();
    double scale = 0.0;
    for (const Vec3& fi : f) {
        sum += fi;
        scale += fi.norm();
    }
    EXPECT_LT(sum.norm(), 1e-14 * scale);
}

TEST(DirectGravity, InactiveParticlesNeitherFeelNorExertGravity) {
    State s = random_points(200, 5);
    State kept;
    for (std::size_t i = 0; i < s.size(); ++i) {
        if (i % 7 == 3) s.active[i] = 0;
        else kept.add(s.x[i], s.r[i], s.m[i], s.id[i]);
    }
    DirectGravity grav(kG);
    std::vector<Vec3> f, fk;
    grav.forces(s, f);
    grav.forces(kept, fk);
    std::size_t k = 0;
    for (std::size_t i = 0; i < s.size(); ++i) {
        if (!s.active[i]) {
            EXPECT_EQ(f[i], Vec3::Zero());
            continue;
        }
        EXPECT_LT((f[i] - fk[k]).norm(), 1e-13 * fk[k].norm()) << "slot " << i;
        ++k;
    }
    EXPECT_NEAR(grav.potential(s) / grav.potential(kept), 1.0, 1e-13);
}

TEST(DirectGravity, ForceIsMinusGradientOfPotential) {
    State s = random_points(60, 3);
    DirectGravity grav(kG);
    std::vector<Vec3> f;
    grav.forces(s, f);
    const double h = 1e-5;
    double worst = 0.0;
    for (std::size_t i = 0; i < s.size(); i += 7) {
        Vec3 grad;
        for (int c = 0; c < 3; ++c) {
            const double x0 = s.x[i][c];
            s.x[i][c] = x0 + h;
            const double up = grav.potential(s);
            s.x[i][c] = x0 - h;
            const double dn = grav.potential(s);
            s.x[i][c] = x0;
            grad[c] = (up - dn) / (2.0 * h);
        }
        worst = std::max(worst, (f[i] + grad).norm() / f[i].norm());
    }
    EXPECT_LT(worst, 1e-6);
    RecordProperty("worst_rel_err", std::to_string(worst));
}
