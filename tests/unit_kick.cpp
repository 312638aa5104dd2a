// The corotating half kick (engine/kick.hpp) against a reference written per grain with
// Eigen, as Simulation's kick was before the kernel: velocities, spins and positions equal
// bit for bit, inactive grains untouched, the largest |v - Omega x|^2 exact and the
// probe's sum equal up to its order, for every combination of drift, twice and probe, on
// grain counts that leave every remainder of eight, with every compiled copy (base and
// AVX-512).

#include "engine/isa.hpp"
#include "engine/kick.hpp"
#include "engine/pair_loop.hpp"
#include "engine/random.hpp"
#include "engine/state.hpp"

#include <gtest/gtest.h>

#include <omp.h>

#include <cmath>
#include <cstring>
#include <vector>

using namespace rubble;

namespace {

using RowMat3 = Eigen::Matrix<double, 3, 3, Eigen::RowMajor>;

struct Grains {
    std::vector<Vec3> x, v, w, f, tau, g;
    std::vector<std::uint8_t> active;
    std::vector<double> kv, kw;
};

Grains random_grains(std::size_t n, std::uint64_t seed) {
    Rng rng(seed);
    Grains s;
    auto vec = [&](double scale) {
        return Vec3(rng.uniform(-scale, scale), rng.uniform(-scale, scale), rng.uniform(-scale, scale));
    };
    for (std::size_t i = 0; i < n; ++i) {
        s.x.push_back(vec(1.0));
        s.v.push_back(vec(0.5));
        s.w.push_back(vec(2.0));
        s.f.push_back(vec(30.0));
        s.tau.push_back(vec(0.3));
        s.g.push_back(vec(20.0));
        s.active.push_back(rng.uniform() < 0.85 ? 1 : 0);
        s.kv.push_back(rng.uniform(1e-4, 1e-3));
        s.kw.push_back(rng.uniform(1e-3, 1e-1));
    }
    return s;
}

KickArgs args_of(Grains& s, const std::array<double, 9>& rot, const std::array<double, 3>& spin,
                 bool drift, bool twice, bool probe) {
    KickArgs a;
    a.x = s.x.data()->data();
    a.v = s.v.data()->data();
    a.w = s.w.data()->data();
    a.f = s.f.data()->data();
    a.tau = s.tau.data()->data();
    a.g = s.g.data()->data();
    a.active = s.active.data();
    a.kv = s.kv.data();
    a.kw = s.kw.data();
    a.n = s.x.size();
    a.rot = rot;
    a.dt = 1.3e-4;
    a.spin = spin;
    a.drift = drift;
    a.twice = twice;
    a.probe = probe;
    return a;
}

/// The kick per grain, with Eigen's products.
KickSums reference(Grains& s, const KickArgs& a) {
    const Eigen::Map<const RowMat3> R(a.rot.data());
    const Vec3 omega(a.spin[0], a.spin[1], a.spin[2]);
    KickSums out;
    for (std::size_t i = 0; i < s.x.size(); ++i) {
        if (s.active[i]) {
            const Vec3 dv = s.kv[i] * (s.f[i] + R * s.g[i]);
            const Vec3 dw = s.kw[i] * s.tau[i];
            s.v[i] += dv;
            s.w[i] += dw;
            if (a.twice) {
                s.v[i] += dv;
                s.w[i] += dw;
            }
            if (a.drift) {
                out.u2 = std::max(out.u2, (s.v[i] - omega.cross(s.x[i])).squaredNorm());
                s.x[i] = s.x[i] + a.dt * s.v[i];
            }
        }
        out.sum += s.x[i].cwiseAbs().sum() + s.v[i].cwiseAbs().sum() + s.w[i].cwiseAbs().sum() +
                   s.g[i].cwiseAbs().sum();
    }
    return out;
}

::testing::AssertionResult same_bits(const std::vector<Vec3>& a, const std::vector<Vec3>& b,
                                     const char* what) {
    for (std::size_t i = 0; i < a.size(); ++i)
        if (std::memcmp(a[i].data(), b[i].data(), 3 * sizeof(double)) != 0)
            return ::testing::AssertionFailure() << what << " of grain " << i << ": "
                                                 << a[i].transpose() << " vs " << b[i].transpose();
    return ::testing::AssertionSuccess();
}

std::vector<std::pair<const char*, KickFn>> copies() {
    std::vector<std::pair<const char*, KickFn>> out{{"base", &isa_base::kick}};
#ifdef RUBBLE_AVX512_PAIR_LOOP
    if (avx512_pair_loop()) out.emplace_back("avx512", &isa_avx512::kick);
#endif
    return out;
}

} // namespace

TEST(Kick, EveryCopyIsTheKickPerGrainBitForBit) {
    const RowMat3 R = Eigen::AngleAxisd(0.37, Vec3(0.2, -0.5, 1.0).normalized()).toRotationMatrix();
    std::array<double, 9> rot;
    for (int k = 0; k < 9; ++k) rot[std::size_t(k)] = R(k / 3, k % 3);
    const std::array<double, 3> spin{0.05, -0.1, 1.2};
    int checked = 0;
    for (const std::size_t n : {0u, 1u, 7u, 8u, 13u, 64u, 3001u}) {
        for (int flags = 0; flags < 8; ++flags) {
            const bool drift = flags & 4, twice = flags & 2, probe = flags & 1;
            Grains want = random_grains(n, 100 + n);
            const Grains start = want;
            const KickSums ref = reference(want, args_of(want, rot, spin, drift, twice, probe));
            for (const auto& [name, kick] : copies()) {
                Grains got = start;
                const KickSums k = kick(args_of(got, rot, spin, drift, twice, probe));
                SCOPED_TRACE(::testing::Message() << name << " n " << n << " drift " << drift
                                                  << " twice " << twice << " probe " << probe);
                EXPECT_TRUE(same_bits(got.v, want.v, "v"));
                EXPECT_TRUE(same_bits(got.w, want.w, "w"));
                EXPECT_TRUE(same_bits(got.x, want.x, "x"));
                if (drift) EXPECT_NEAR(k.u2, ref.u2, 1e-15 * ref.u2);
                else EXPECT_EQ(k.u2, 0.0);
                if (probe) EXPECT_NEAR(k.sum, ref.sum, 1e-13 * ref.sum);
                else EXPECT_EQ(k.sum, 0.0);
                ++checked;
            }
        }
    }
    EXPECT_GE(checked, 56);
}

TEST(Kick, CopiesAgreeExactlyOnTheLargestSpeedAndOnOneAndTwoThreads) {
    // From 20 000 grains the kick runs one range a thread: the same bits, and the same
    // largest speed (a maximum does not depend on its order).
    const std::array<double, 9> rot{1, 0, 0, 0, 1, 0, 0, 0, 1};
    const std::array<double, 3> spin{0.0, 0.0, 0.9};
    const Grains start = random_grains(25001, 7);
    std::vector<Grains> outs;
    std::vector<double> u2s;
    for (const auto& [name, kick] : copies())
        for (int threads = 1; threads <= 2; ++threads) {
            const int saved = omp_get_max_threads();
            omp_set_num_threads(threads);
            Grains g = start;
            u2s.push_back(kick(args_of(g, rot, spin, true, true, true)).u2);
            omp_set_num_threads(saved);
            outs.push_back(std::move(g));
        }
    for (std::size_t k = 1; k < outs.size(); ++k) {
        EXPECT_TRUE(same_bits(outs[k].x, outs[0].x, "x")) << "run " << k;
        EXPECT_TRUE(same_bits(outs[k].v, outs[0].v, "v")) << "run " << k;
        EXPECT_EQ(u2s[k], u2s[0]) << "run " << k;
    }
    EXPECT_GT(u2s[0], 0.0);
}
