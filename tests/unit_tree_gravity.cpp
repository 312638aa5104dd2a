// Tree gravity against direct summation (docs/model.md section 4).
#include "engine/grains.hpp"
#include "engine/gravity.hpp"
#include "engine/random.hpp"
#include "engine/tree_gravity.hpp"

#include <gtest/gtest.h>
#include <omp.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <vector>

namespace rubble {
namespace {

/// n points uniform in the unit ball, masses uniform in [0.5, 1.5] / n.
State uniform_sphere(std::size_t n, std::uint64_t seed) {
    Rng rng(seed);
    State s;
    while (s.size() < n) {
        const Vec3 p(rng.uniform(-1, 1), rng.uniform(-1, 1), rng.uniform(-1, 1));
        if (p.squaredNorm() > 1.0) continue;
        s.add(p, 0.01, rng.uniform(0.5, 1.5) / double(n), std::uint32_t(s.size()));
    }
    return s;
}

struct Errors {
    double rms = 0, max = 0;
};

Errors relative_errors(const State& s, const std::vector<Vec3>& ref, const std::vector<Vec3>& f) {
    Errors e;
    std::size_t n = 0;
    for (std::size_t i = 0; i < s.size(); ++i) {
        if (!s.active[i]) continue;
        const double r = (f[i] - ref[i]).norm() / ref[i].norm();
        e.rms += r * r;
        e.max = std::max(e.max, r);
        ++n;
    }
    e.rms = std::sqrt(e.rms / double(n));
    return e;
}

Errors tree_errors(const State& s, double theta, const std::vector<Vec3>& ref) {
    TreeGravity tree(kG, theta);
    std::vector<Vec3> f;
    tree.forces(s, f);
    return relative_errors(s, ref, f);
}

class TreeGravityTest : public ::testing::Test {
protected:
    static void SetUpTestSuite() {
        sphere_ = new State(uniform_sphere(3000, 7));
        direct_ = new std::vector<Vec3>();
        DirectGravity(kG).forces(*sphere_, *direct_);
    }
    static void TearDownTestSuite() {
        delete sphere_;
        delete direct_;
    }
    static State* sphere_;
    static std::vector<Vec3>* direct_;
};
State* TreeGravityTest::sphere_ = nullptr;
std::vector<Vec3>* TreeGravityTest::direct_ = nullptr;

TEST_F(TreeGravityTest, DefaultThetaIsAccurate) {
    const Errors e = tree_errors(*sphere_, TreeGravity::kDefaultTheta, *direct_);
    RecordProperty("rms", std::to_string(e.rms));
    RecordProperty("max", std::to_string(e.max));
    // The target is 1e-3; the default theta gives about 4e-4, and 5e-4 guards that margin.
    EXPECT_LT(e.rms, 5e-4) << "rms relative force error at the default theta";
    EXPECT_LT(e.max, 1e-2) << "largest relative force error at the default theta";
}

TEST_F(TreeGravityTest, ErrorDecreasesWithTheta) {
    double last_rms = 1e300, first_max = 0, last_max = 0;
    for (double theta : {1.0, 0.8, 0.6, 0.4, 0.25}) {
        const Errors e = tree_errors(*sphere_, theta, *direct_);
        EXPECT_LT(e.rms, 0.8 * last_rms) << "theta " << theta;
        last_rms = e.rms;
        if (first_max == 0) first_max = e.max;
        last_max = e.max;
    }
    EXPECT_LT(last_rms, 1e-4);
    EXPECT_LT(last_max, 0.1 * first_max);
}

TEST_F(TreeGravityTest, SameBitsOnAnyNumberOfThreads) {
    const int saved = omp_get_max_threads();
    std::vector<Vec3> f1;
    TreeGravity t1(kG, TreeGravity::kDefaultTheta);
    omp_set_num_threads(1);
    t1.forces(*sphere_, f1);
    const double e1 = t1.potential(*sphere_);
    for (int threads : {2, 3}) {
        omp_set_num_threads(threads);
        TreeGravity t2(kG, TreeGravity::kDefaultTheta);
        std::vector<Vec3> f2;
        t2.forces(*sphere_, f2);
        t2.forces(*sphere_, f2); // reused buffers give the same bits too
        const double e2 = t2.potential(*sphere_);
        ASSERT_EQ(f1.size(), f2.size());
        EXPECT_EQ(0, std::memcmp(f1.data(), f2.data(), f1.size() * sizeof(Vec3)))
            << threads << " threads";
        EXPECT_EQ(0, std::memcmp(&e1, &e2, sizeof(double))) << threads << " threads";
    }
    omp_set_num_threads(saved);
}

TEST_F(TreeGravityTest, MomentumIsNearlyConserved) {
    TreeGravity tree(kG, TreeGravity::kDefaultTheta);
    std::vector<Vec3> f;
    tree.forces(*sphere_, f);
    Vec3 sum = Vec3::Zero();
    double mag = 0;
    for (const Vec3& v : f) {
        sum += v;
        mag += v.norm();
    }
    EXPECT_LT(sum.norm() / mag, 1e-4);
}

TEST_F(TreeGravityTest, PotentialMatchesDirect) {
    const double ref = DirectGravity(kG).potential(*sphere_);
    for (double theta : {TreeGravity::kDefaultTheta, 0.25}) {
        const double e = TreeGravity(kG, theta).potential(*sphere_);
        EXPECT_LT(std::abs(e - ref), 5e-5 * std::abs(ref)) << "theta " << theta;
    }
}

TEST(TreeGravity, InactiveParticlesAreIgnored) {
    // The full state with some slots inactive, some of them placed on top of active
    // grains and far outside the ball, against the state of the active grains only.
    const State base = uniform_sphere(2000, 11);
    State full = base;
    State compact;
    for (std::size_t i = 0; i < base.size(); ++i) {
        if (i % 7 == 3) {
            full.active[i] = 0;
            if (i % 2) full.x[i] = base.x[i - 1];        // coincides with an active grain
            else full.x[i] = Vec3(50.0, -30.0, 1e3);      // would stretch the tree
            full.m[i] = 1e6;                              // would dominate if counted
        } else {
            compact.add(base.x[i], base.r[i], base.m[i], base.id[i]);
        }
    }
    TreeGravity tree(kG, TreeGravity::kDefaultTheta);
    std::vector<Vec3> ff, fc;
    tree.forces(full, ff);
    tree.forces(compact, fc);
    std::size_t k = 0;
    for (std::size_t i = 0; i < full.size(); ++i) {
        if (!full.active[i]) {
            EXPECT_EQ(ff[i], Vec3::Zero()) << "slot " << i;
            continue;
        }
        // Same active set in the same relative order: the same tree, the same bits.
        EXPECT_EQ(ff[i], fc[k]) << "slot " << i;
        ++k;
    }
    EXPECT_EQ(k, compact.size());
    EXPECT_EQ(tree.potential(full), tree.potential(compact));
    // and close to the direct sum over the active grains
    std::vector<Vec3> fd;
    DirectGravity(kG).forces(full, fd);
    EXPECT_LT(relative_errors(full, fd, ff).rms, 1e-3);
}

/// Sum over j != i of G m_i m_j / d_ij^2: the scale of the force on i against which the
/// rounding of its terms is measured (the vector sum itself may nearly cancel).
double term_scale(const State& s, std::size_t i) {
    double t = 0.0;
    for (std::size_t j = 0; j < s.size(); ++j)
        if (j != i) t += kG * s.m[i] * s.m[j] / (s.x[j] - s.x[i]).squaredNorm();
    return t;
}

TEST(TreeGravity, SmallSystemsAreDirectSumsInSinglePrecision) {
    // Fewer particles than a leaf: one leaf, a direct sum, no self term. The terms are
    // evaluated in single precision (tree_gravity.cpp, kChunk): a few float roundings
    // per term, about 1e-7 of the terms' magnitudes (the next test measures a long list).
    const State s = uniform_sphere(10, 3);
    std::vector<Vec3> ft, fd;
    TreeGravity tree(kG, TreeGravity::kDefaultTheta);
    tree.forces(s, ft);
    EXPECT_EQ(tree.stats().node_terms, 0.0);
    DirectGravity(kG).forces(s, fd);
    for (std::size_t i = 0; i < s.size(); ++i)
        EXPECT_LT((ft[i] - fd[i]).norm(), 1e-6 * term_scale(s, i)) << i;
    EXPECT_NEAR(TreeGravity(kG, 0.5).potential(s), DirectGravity(kG).potential(s),
                1e-6 * std::abs(DirectGravity(kG).potential(s)));
}

TEST(TreeGravity, OneLeafOfThousandsIsTheDirectSumToSinglePrecision) {
    // A leaf as large as the system: every force is the direct sum of 2999 terms in float,
    // through 47 chunks of 64 (tree_gravity.cpp, kChunk), each lane's chunk sums added in
    // double. The worst case of the scheme: the one group spans the whole ball, so the
    // positions, relative to its centre, are rounded to 6e-8 of the ball's radius, and a
    // close pair's term carries that over its distance (random points come within 1e-3).
    // Measured: rms 2.3e-7 and largest 5.8e-6 of the terms' magnitudes; relative to the
    // forces themselves rms 5.1e-7, largest 7.5e-6.
    const State s = uniform_sphere(3000, 9);
    TreeGravity tree(kG, TreeGravity::kDefaultTheta, 4096, 4096);
    std::vector<Vec3> ft, fd;
    tree.forces(s, ft);
    ASSERT_EQ(tree.stats().leaves, 1u);
    ASSERT_EQ(tree.stats().node_terms, 0.0);
    DirectGravity(kG).forces(s, fd);
    double worst = 0.0, rms = 0.0;
    for (std::size_t i = 0; i < s.size(); ++i) {
        const double e = (ft[i] - fd[i]).norm() / term_scale(s, i);
        worst = std::max(worst, e);
        rms += e * e;
    }
    rms = std::sqrt(rms / double(s.size()));
    const Errors rel = relative_errors(s, fd, ft);
    std::printf("one leaf of 3000 in single precision: rounding / term magnitudes rms %.2e, "
                "max %.2e; relative force error rms %.2e, max %.2e\n",
                rms, worst, rel.rms, rel.max);
    EXPECT_LT(rms, 1e-6);
    EXPECT_LT(worst, 2e-5);
    EXPECT_LT(rel.rms, 1e-5);
    EXPECT_GT(worst, 1e-9) << "the float rounding shows (sums in double would give 1e-15)";
}

TEST(TreeGravity, NodeTermIsTheQuadrupoleExpansion) {
    // A heavy clump of 16 (one leaf) and seven light clumps of 10 (masses 1e-6), one in each
    // other octant of the root: each light clump is a leaf and a target group of its own,
    // and its targets sum the heavy clump as one accepted node (monopole + quadrupole, in
    // single precision). The light clumps' own forces are 1e-6 of that. Against the same
    // expansion evaluated here in double (and the light clumps summed directly):
    // a = G M d/r^3 - G Q d/r^5 + 5/2 G (d.Q.d) d/r^7, d from the target to the centre of
    // mass, Q = sum m (3 r r^T - r^2 I) about it (docs/model.md 4: -grad of the potential
    // -G (M/r + d.Q.d / (2 r^5))). The clump's size over its distance makes the quadrupole
    // term about 1e-2 of the monopole's, so a wrong coefficient shows far above the
    // single-precision rounding (the 1e-6 tolerance below).
    Rng rng(11);
    State s;
    const Vec3 clump(1.1, 0.9, 1.3);
    for (int k = 0; k < 16; ++k) {
        const Vec3 p(rng.uniform(-0.4, 0.4), rng.uniform(-0.4, 0.4), rng.uniform(-0.4, 0.4));
        s.add(clump + p, 0.001, rng.uniform(0.5, 1.5), std::uint32_t(s.size()));
    }
    const std::size_t light0 = s.size();
    for (int o = 0; o < 7; ++o) { // octants ---, +--, -+-, ++-, --+, +-+, -++
        const Vec3 sign(o & 1 ? 1 : -1, o & 2 ? 1 : -1, o & 4 ? 1 : -1);
        const Vec3 c = sign.cwiseProduct(Vec3(rng.uniform(1.2, 1.8), rng.uniform(1.2, 1.8),
                                              rng.uniform(1.2, 1.8)));
        for (int k = 0; k < 10; ++k) {
            const Vec3 p(rng.uniform(-0.1, 0.1), rng.uniform(-0.1, 0.1), rng.uniform(-0.1, 0.1));
            s.add(c + p, 0.001, 1e-6 * rng.uniform(0.5, 1.5), std::uint32_t(s.size()));
        }
    }
    TreeGravity tree(kG, TreeGravity::kDefaultTheta, 16, 16);
    std::vector<Vec3> ft, fd;
    tree.forces(s, ft);
    ASSERT_GT(tree.stats().node_terms, 0.0);
    DirectGravity(kG).forces(s, fd);
    double M = 0.0;
    Vec3 com = Vec3::Zero();
    for (std::size_t k = 0; k < light0; ++k) {
        M += s.m[k];
        com += s.m[k] * s.x[k];
    }
    com /= M;
    Eigen::Matrix3d Q = Eigen::Matrix3d::Zero();
    for (std::size_t k = 0; k < light0; ++k) {
        const Vec3 r = s.x[k] - com;
        Q += s.m[k] * (3.0 * r * r.transpose() - r.squaredNorm() * Eigen::Matrix3d::Identity());
    }
    for (std::size_t i = light0; i < s.size(); ++i) {
        Vec3 a = Vec3::Zero(); // the light particles, directly
        for (std::size_t l = light0; l < s.size(); ++l)
            if (l != i) {
                const Vec3 d = s.x[l] - s.x[i];
                a += s.m[l] * d / std::pow(d.norm(), 3);
            }
        const Vec3 d = com - s.x[i];
        const double r = d.norm();
        const Vec3 quad = -Q * d / std::pow(r, 5) + 2.5 * d.dot(Q * d) * d / std::pow(r, 7);
        a += M * d / std::pow(r, 3) + quad;
        EXPECT_GT(quad.norm(), 3e-3 * M / (r * r)) << "target " << i << ": a weak quadrupole";
        const Vec3 expect = kG * s.m[i] * a;
        EXPECT_LT((ft[i] - expect).norm(), 1e-6 * term_scale(s, i)) << "target " << i;
        // and the expansion is the direct sum to its truncation (the octupole, 1e-3)
        EXPECT_LT((expect - fd[i]).norm(), 1e-2 * fd[i].norm()) << "target " << i;
    }
}

TEST(TreeGravity, DegenerateInputs) {
    TreeGravity tree(kG, TreeGravity::kDefaultTheta);
    std::vector<Vec3> f;
    State empty;
    tree.forces(empty, f);
    EXPECT_TRUE(f.empty());
    EXPECT_EQ(tree.potential(empty), 0.0);
    State one;
    one.add(Vec3(0.3, 0.1, 0.2), 0.1, 1.0, 0);
    one.add(Vec3(0.0, 0.0, 0.0), 0.1, 1.0, 1);
    one.active[1] = 0;
    tree.forces(one, f);
    ASSERT_EQ(f.size(), 2u);
    EXPECT_EQ(f[0], Vec3::Zero());
    EXPECT_EQ(f[1], Vec3::Zero());
    EXPECT_THROW(TreeGravity(kG, 0.0), std::invalid_argument);
    EXPECT_THROW(TreeGravity(kG, 1.5), std::invalid_argument);
}

TEST(TreeGravity, ClusteredDistributionIsAccurate) {
    // A dense clump and a sparse halo (very different leaf sizes and a deep tree).
    Rng rng(5);
    State s;
    for (std::uint32_t i = 0; i < 3000; ++i) {
        const double r = i < 2000 ? 0.05 : 1.0;
        Vec3 p;
        do p = Vec3(rng.uniform(-1, 1), rng.uniform(-1, 1), rng.uniform(-1, 1));
        while (p.squaredNorm() > 1.0);
        s.add(r * p + Vec3(0.5, 0, 0) * double(i % 2), 0.001, 1.0 / 3000, i);
    }
    std::vector<Vec3> fd;
    DirectGravity(kG).forces(s, fd);
    const Errors e = tree_errors(s, TreeGravity::kDefaultTheta, fd);
    EXPECT_LT(e.rms, 1e-3);
}

} // namespace
} // namespace rubble
