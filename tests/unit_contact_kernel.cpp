// The contact kernel over a block of list pairs (engine/contact_kernel.hpp) against the
// scalar reference evaluate<>() (engine/contact_law.hpp): forces, torques and advanced
// histories equal bit for bit (and open pairs' histories zeroed, pairs outside the block
// untouched), for every combination of terms, on random pairs that cover first contacts,
// sticking and sliding springs, rolling springs below and at their limit, clamped and
// unclamped normal forces. And the pair loop of Simulation::compute_forces() against a
// scalar loop over the same list calling evaluate<>() (the pair loop before the kernel),
// with every compiled copy of the loop (base and AVX-512 instruction sets), each both
// adding forces to the grains directly and through per-pair records and the gather.

#include "engine/isa.hpp"
#include "engine/contact_kernel.hpp"
#include "engine/contact_law.hpp"
#include "engine/neighbor.hpp"
#include "engine/pair_loop.hpp"
#include "engine/random.hpp"
#include "engine/simulation.hpp"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstring>
#include <limits>
#include <numeric>
#include <vector>

using namespace rubble;

namespace {

/// Bitwise equality of two doubles (+0 and -0 differ, NaN equals the same NaN).
bool same_bits(double a, double b) {
    return std::memcmp(&a, &b, sizeof a) == 0;
}

::testing::AssertionResult same_bits(const Vec3& a, const Vec3& b) {
    for (int c = 0; c < 3; ++c)
        if (!same_bits(a[c], b[c]))
            return ::testing::AssertionFailure()
                   << "component " << c << ": " << a[c] << " vs " << b[c] << " (" << a.transpose()
                   << " vs " << b.transpose() << ")";
    return ::testing::AssertionSuccess();
}

Vec3 random_unit(Rng& rng) {
    for (;;) {
        const Vec3 v(rng.uniform(-1, 1), rng.uniform(-1, 1), rng.uniform(-1, 1));
        const double n2 = v.squaredNorm();
        if (n2 > 1e-4 && n2 <= 1.0)
            return v / std::sqrt(n2);
    }
}

/// Random vector with a magnitude spread over several decades around `scale`.
Vec3 random_vec(Rng& rng, double scale) {
    return random_unit(rng) * scale * std::pow(10.0, rng.uniform(-3.0, 1.0));
}

/// One random closed pair as the pair loop sees it, with a history.
struct RandomPair {
    Vec3 xi, xj, vi, vj, wi, wj;
    double ri, rj, mi, mj, sigma;
    History h;
};

RandomPair random_pair(Rng& rng, const ContactParams& p) {
    RandomPair q;
    q.ri = rng.uniform(0.5, 1.5);
    q.rj = rng.uniform(0.5, 1.5);
    q.mi = q.ri * q.ri * q.ri * rng.uniform(0.8, 1.2);
    q.mj = q.rj * q.rj * q.rj * rng.uniform(0.8, 1.2);
    const Vec3 n = random_unit(rng);
    const double xi = std::min(q.ri, q.rj) * std::pow(10.0, rng.uniform(-6.0, -1.3));
    q.xj = Vec3(rng.uniform(-5, 5), rng.uniform(-5, 5), rng.uniform(-5, 5));
    q.xi = q.xj + (q.ri + q.rj - xi) * n;
    const double vs = std::sqrt(p.k_n) * 1e-3; // speeds from resting to impact-like
    q.vi = random_vec(rng, vs);
    q.vj = random_vec(rng, vs);
    q.wi = random_vec(rng, vs);
    q.wj = random_vec(rng, vs);
    if (rng.uniform() < 0.1)
        q.vj = q.vi; // no relative motion
    if (rng.uniform() < 0.1)
        q.wj = q.wi;
    // history: none (first contact), or an earlier normal near n with springs in its
    // tangent plane of sizes from far below to far above their limits
    const double u = rng.uniform();
    if (u < 0.15) {
        q.h = History{};
    } else {
        const Vec3 nprev = u < 0.25 ? n : (n + random_vec(rng, 1e-3)).normalized();
        q.h.n = nprev;
        const double fscale = p.k_n * xi * std::sqrt(xi);
        const double kt = p.kt_ratio * 1.5 * p.k_n * std::sqrt(xi);
        Vec3 s = random_vec(rng, fscale / kt);
        s -= s.dot(nprev) * nprev;
        q.h.s = s;
        q.h.M = random_vec(rng, fscale * std::min(q.ri, q.rj));
        if (rng.uniform() < 0.05)
            q.h.s.setZero();
        if (rng.uniform() < 0.05)
            q.h.M.setZero();
        q.h.age = rng.uniform(1e-4, 1.0);
    }
    return q;
}

ContactParams random_params(Rng& rng, int terms) {
    ContactParams p;
    p.k_n = std::pow(10.0, rng.uniform(3.0, 7.0));
    p.gamma_n = rng.uniform() < 0.1 ? 0.0 : std::sqrt(p.k_n) * rng.uniform(0.0, 2.0);
    p.kt_ratio = rng.uniform(0.2, 1.0);
    p.mu = (terms & 2) ? rng.uniform(0.1, 1.0) : 0.0;
    p.mu_r = (terms & 1) ? rng.uniform(0.05, 1.0) : 0.0;
    p.eta_r = rng.uniform(0.0, 1.0);
    if (terms & 4)
        p.sigma_yy = {rng.uniform(0, 1) * p.k_n * 1e-3,
                      rng.uniform() < 0.3 ? 0.0 : rng.uniform(0, 1) * p.k_n * 1e-2,
                      rng.uniform(0, 1) * p.k_n};
    p.clamp_normal = rng.uniform() < 0.7;
    p.turning_springs = rng.uniform() < 0.7; // both frames and both bases, bit for bit
    p.repulsive_limit = rng.uniform() < 0.5;
    return p;
}

/// Counts of the branches the random pairs took in the reference.
struct Coverage {
    int first = 0, sliding = 0, sticking = 0, rolling_full = 0, rolling_elastic = 0, clamped = 0,
        attractive = 0;
};

template <bool kC, bool kF, bool kR> void compare_batches(std::uint64_t seed, Coverage& cov) {
    Rng rng(seed);
    const double dt = 1e-4;
    for (int trial = 0; trial < 200; ++trial) {
        const ContactParams p = random_params(rng, (kC ? 4 : 0) + (kF ? 2 : 0) + (kR ? 1 : 0));
        const std::size_t count = 1 + std::size_t(rng.next() % ContactBlock::N);
        // the block starts at list index k0, on a tile of the history (the pairs before it
        // must stay untouched); after it come the rest of its last tile (far pairs: open, a
        // zero history, which stays zero) and a tile more, which must stay untouched; pair
        // b's grains sit at shuffled slots, so that the gathers by slot are exercised; one
        // pair in ten is open (a little apart, with a stale history that must end)
        constexpr std::size_t kT = HistoryColumns::kTile;
        const std::size_t k0 = kT * std::size_t(rng.next() % 5);
        const std::size_t end_tile = (k0 + count + kT - 1) / kT * kT, np = end_tile + kT;
        std::vector<std::uint32_t> slot(2 * count);
        std::iota(slot.begin(), slot.end(), 0u);
        for (std::size_t a = slot.size(); a > 1; --a)
            std::swap(slot[a - 1], slot[std::size_t(rng.next() % a)]);
        State st;
        st.x.resize(2 * count);
        st.v.resize(2 * count);
        st.w.resize(2 * count);
        st.r.resize(2 * count);
        st.m.resize(2 * count);
        st.region.assign(2 * count, 0);
        ContactBlock B;
        std::vector<std::uint32_t> pi(np, 0), pj(np, 0);
        std::vector<std::int32_t> rps(np, 0);
        std::vector<double> ca(np, 0.0), rr(np, 0.0), ir(np, 0.0);
        HistoryColumns hist;
        hist.assign(np);
        History untouched;
        untouched.s = Vec3(1, 2, 3);
        untouched.M = Vec3(4, 5, 6);
        untouched.n = Vec3(0, 0, 1);
        untouched.age = 7.0;
        for (std::size_t k = 0; k < k0; ++k)
            hist.set(k, untouched);
        for (std::size_t k = end_tile; k < np; ++k)
            hist.set(k, untouched);
        std::vector<RandomPair> pairs(count);
        std::vector<bool> closed(count);
        std::vector<ContactForce> ref(count);
        std::vector<History> ref_h(count);
        for (std::size_t b = 0; b < count; ++b) {
            RandomPair& q = pairs[b];
            q = random_pair(rng, p);
            closed[b] = rng.uniform() >= 0.1;
            if (!closed[b]) { // move i out of contact along the normal
                const Vec3 n = (q.xi - q.xj).normalized();
                q.xi = q.xj + (q.ri + q.rj) * (1.0 + rng.uniform(1e-9, 0.2)) * n;
                if (q.h.age == 0.0) {
                    q.h.n = n;
                    q.h.s = Vec3(1e-3, 0, 0);
                    q.h.age = 1.0;
                }
            }
            const std::size_t k = k0 + b;
            const std::uint32_t si = slot[2 * b], sj = slot[2 * b + 1];
            pi[k] = si;
            pj[k] = sj;
            st.x[si] = q.xi;
            st.x[sj] = q.xj;
            st.r[si] = q.ri;
            st.r[sj] = q.rj;
            st.m[si] = q.mi;
            st.m[sj] = q.mj;
            st.v[si] = q.vi;
            st.v[sj] = q.vj;
            st.w[si] = q.wi;
            st.w[sj] = q.wj;
            // the strength comes from the region pair: one of the three, or zero
            const int rp = int(rng.next() % 3);
            st.region[si] = std::uint8_t(rp == 2 ? 1 : 0);
            st.region[sj] = std::uint8_t(rp >= 1 ? 1 : 0);
            q.sigma = p.sigma_yy[std::size_t(rp)];
            rps[k] = region_pair(st.region[si], st.region[sj]);
            const PairConstants pc = pair_constants(q.ri, q.rj, q.mi, q.mj);
            ca[k] = pc.coh_area;
            rr[k] = pc.roll_radius;
            ir[k] = pc.roll_inertia;
            hist.set(k, q.h);
            if (!closed[b]) {
                ref_h[b] = History{};
                continue;
            }
            const Vec3 d = q.xi - q.xj;
            const double dist2 = d.squaredNorm();
            const double rs = q.ri + q.rj;
            ASSERT_LT(dist2, rs * rs);
            // the reference, with the geometry as the scalar pair loop made it
            const double dist = std::sqrt(dist2);
            Geometry g;
            g.xi = rs - dist;
            g.n = d / dist;
            g.ri = q.ri;
            g.rj = q.rj;
            g.mi = q.mi;
            g.mj = q.mj;
            g.vi = q.vi;
            g.vj = q.vj;
            g.wi = q.wi;
            g.wj = q.wj;
            g.sigma_yy = q.sigma;
            g.dt = dt;
            ref_h[b] = q.h;
            ref[b] = evaluate<kC, kF, kR>(g, p, ref_h[b]);
            // coverage of the branches
            if (q.h.n.squaredNorm() == 0.0)
                ++cov.first;
            if (kF) {
                const double kt = p.kt_ratio * 1.5 * p.k_n * std::sqrt(g.xi);
                const Vec3 ft = -kt * ref_h[b].s;
                const double flim = p.mu * std::abs(ref[b].fn);
                if (ft.norm() >= flim * (1 - 1e-12))
                    ++cov.sliding;
                else
                    ++cov.sticking;
            }
            if (kR) {
                const double Rr = q.ri * q.rj / (q.ri + q.rj);
                if (ref_h[b].M.norm() >= p.mu_r * Rr * std::abs(ref[b].fn) * (1 - 1e-12))
                    ++cov.rolling_full;
                else
                    ++cov.rolling_elastic;
            }
            const double fe = p.k_n * g.xi * std::sqrt(g.xi);
            const double vn = (q.vi - q.vj).dot(g.n);
            if (fe - p.gamma_n * vn < 0.0)
                ++cov.clamped;
            if (ref[b].fn < 0.0)
                ++cov.attractive;
        }
        PairSource src{pi.data(),
                       pj.data(),
                       rps.data(),
                       ca.data(),
                       rr.data(),
                       ir.data(),
                       reinterpret_cast<const double*>(st.x.data()),
                       reinterpret_cast<const double*>(st.v.data()),
                       reinterpret_cast<const double*>(st.w.data()),
                       st.r.data(),
                       {}};
        for (int c = 0; c < HistoryColumns::kColumns; ++c)
            src.h[c] = hist.tiles(c);
        evaluate_pairs<kC, kF, kR>(src, k0, count, B, p, dt);
        for (std::size_t k = 0; k < np; ++k) {
            if (k >= k0 && k < k0 + count) continue;
            const History h = hist.get(k);
            if (k < k0 || k >= end_tile)
                ASSERT_TRUE(same_bits(h.s, untouched.s) && same_bits(h.M, untouched.M) &&
                            same_bits(h.n, untouched.n) && same_bits(h.age, untouched.age))
                    << "pair " << k << " outside the block's tiles";
            else
                ASSERT_TRUE(same_bits(h.s, Vec3::Zero().eval()) &&
                            same_bits(h.M, Vec3::Zero().eval()) &&
                            same_bits(h.n, Vec3::Zero().eval()) && same_bits(h.age, 0.0))
                    << "far pair " << k << " in the block's last tile: s " << h.s.transpose() << " M " << h.M.transpose() << " n " << h.n.transpose() << " age " << h.age;
        }
        for (std::size_t b = 0; b < count; ++b) {
            SCOPED_TRACE(::testing::Message() << "trial " << trial << " pair " << b
                                              << (closed[b] ? " closed" : " open"));
            const History h = hist.get(k0 + b);
            ASSERT_EQ(B.closed[b], closed[b] ? 1 : 0);
            ASSERT_TRUE(same_bits(h.n, ref_h[b].n));
            ASSERT_TRUE(same_bits(h.s, ref_h[b].s));
            ASSERT_TRUE(same_bits(h.M, ref_h[b].M));
            ASSERT_TRUE(same_bits(h.age, ref_h[b].age));
            if (!closed[b])
                continue;
            const ContactForce& r = ref[b];
            ASSERT_TRUE(same_bits(Vec3(B.Fx[b], B.Fy[b], B.Fz[b]), r.F));
            ASSERT_TRUE(same_bits(Vec3(B.tix[b], B.tiy[b], B.tiz[b]), r.tau_i));
            ASSERT_TRUE(same_bits(Vec3(B.tjx[b], B.tjy[b], B.tjz[b]), r.tau_j));
            const double xi =
                (pairs[b].ri + pairs[b].rj) - std::sqrt((pairs[b].xi - pairs[b].xj).squaredNorm());
            ASSERT_TRUE(same_bits(B.ov[b], xi / std::min(pairs[b].ri, pairs[b].rj)));
        }
    }
}

template <bool kC, bool kF, bool kR> void check_terms(std::uint64_t seed) {
    Coverage cov;
    compare_batches<kC, kF, kR>(seed, cov);
    if (::testing::Test::HasFatalFailure())
        return;
    EXPECT_GT(cov.first, 100);
    EXPECT_GT(cov.clamped, 100);
    if (kC) {
        EXPECT_GT(cov.attractive, 100);
    }
    if (kF) {
        EXPECT_GT(cov.sliding, 100);
        EXPECT_GT(cov.sticking, 100);
    }
    if (kR) {
        EXPECT_GT(cov.rolling_full, 100);
        EXPECT_GT(cov.rolling_elastic, 100);
    }
}

} // namespace

TEST(ContactKernel, BitwiseEqualToEvaluateWithNoTangentialTerms) {
    check_terms<false, false, false>(1);
}
TEST(ContactKernel, BitwiseEqualToEvaluateWithRolling) {
    check_terms<false, false, true>(2);
}
TEST(ContactKernel, BitwiseEqualToEvaluateWithFriction) {
    check_terms<false, true, false>(3);
}
TEST(ContactKernel, BitwiseEqualToEvaluateWithFrictionAndRolling) {
    check_terms<false, true, true>(4);
}
TEST(ContactKernel, BitwiseEqualToEvaluateWithCohesion) {
    check_terms<true, false, false>(5);
}
TEST(ContactKernel, BitwiseEqualToEvaluateWithCohesionAndRolling) {
    check_terms<true, false, true>(6);
}
TEST(ContactKernel, BitwiseEqualToEvaluateWithCohesionAndFriction) {
    check_terms<true, true, false>(7);
}
TEST(ContactKernel, BitwiseEqualToEvaluateWithAllTerms) {
    check_terms<true, true, true>(8);
}

namespace {

/// The pair loop and gather as they were before the batched kernel: one pair at a time
/// through evaluate<>(), open pairs' history cleared, forces summed per slot in pair order.
template <bool kC, bool kF, bool kR>
void reference_forces(const State& s, NeighborList& nl, const ContactParams& p, double dt,
                      std::vector<Vec3>& f, std::vector<Vec3>& tau, std::size_t& contacts) {
    const std::size_t np = nl.size();
    std::vector<ContactForce> pf(np);
    contacts = 0;
    for (std::size_t k = 0; k < np; ++k) {
        const std::uint32_t i = nl.pi[k], j = nl.pj[k];
        const Vec3 d = s.x[i] - s.x[j];
        const double dist2 = d.squaredNorm();
        const double rs = s.r[i] + s.r[j];
        pf[k].F.setZero();
        pf[k].tau_i.setZero();
        pf[k].tau_j.setZero();
        if (dist2 >= rs * rs || !s.active[i] || !s.active[j]) {
            if (nl.hist.age(k) != 0.0)
                nl.hist.set(k, History{});
            continue;
        }
        const double dist = std::sqrt(dist2);
        Geometry g;
        g.xi = rs - dist;
        g.n = d / dist;
        g.ri = s.r[i];
        g.rj = s.r[j];
        g.mi = s.m[i];
        g.mj = s.m[j];
        g.vi = s.v[i];
        g.vj = s.v[j];
        g.wi = s.w[i];
        g.wj = s.w[j];
        g.sigma_yy = p.sigma_yy[std::size_t(region_pair(s.region[i], s.region[j]))];
        g.dt = dt;
        History h = nl.hist.get(k);
        pf[k] = evaluate<kC, kF, kR>(g, p, h); // advances the age too
        nl.hist.set(k, h);
        ++contacts;
    }
    const std::size_t n = s.size();
    f.assign(n, Vec3::Zero());
    tau.assign(n, Vec3::Zero());
    for (std::size_t i = 0; i < n; ++i) {
        Vec3 fi = Vec3::Zero(), ti = Vec3::Zero();
        for (std::uint32_t e = nl.offset[i]; e < nl.offset[i + 1]; ++e) {
            const std::uint32_t code = nl.entry[e];
            const ContactForce& c = pf[code >> 1];
            if (code & 1u) {
                fi -= c.F;
                ti += c.tau_j;
            } else {
                fi += c.F;
                ti += c.tau_i;
            }
        }
        f[i] = fi;
        tau[i] = ti;
    }
}

/// A random loose clump: overlapping grains of two regions, some inactive.
State random_clump(std::size_t n, Rng& rng, double side = 6.0) {
    State s;
    for (std::size_t i = 0; i < n; ++i) {
        const Vec3 x(rng.uniform(0, side), rng.uniform(0, side), rng.uniform(0, side));
        const double r = rng.uniform(0.4, 0.6);
        s.add(x, r, r * r * r, std::uint32_t((i * 7919) % n),
              rng.uniform() < 0.5 ? Region::Shell : Region::Core);
        s.v[i] = random_vec(rng, 1.0);
        s.w[i] = random_vec(rng, 1.0);
        if (i % 37 == 5)
            s.active[i] = 0;
    }
    return s;
}

/// Every compiled copy of the pair loop this processor can run, by name.
std::vector<std::pair<const char*, PairLoopFn>> runnable_pair_loops() {
    std::vector<std::pair<const char*, PairLoopFn>> v{{"base", &isa_base::pair_loop}};
    if (PairLoopFn wide = avx512_pair_loop())
        v.emplace_back("avx512", wide);
    return v;
}

/// One copy of the pair loop, direct or through per-pair records gathered per slot in
/// pair order, staging from packed grain records (pack: the buffer) or from the state's
/// arrays (pack null), on list `nl` (its history advanced in place): contact forces and
/// torques.
void run_pair_loop(PairLoopFn fn, bool direct, PackBuffer* pack, const State& s, NeighborList& nl,
                   const ContactParams& p, double dt, std::vector<Vec3>& f, std::vector<Vec3>& tau,
                   PairLoopResult& res, bool hints = true) {
    const std::size_t n = s.size(), np = nl.size();
    f.assign(n, Vec3::Constant(7.0)); // the direct loop must zero them itself
    tau.assign(n, Vec3::Constant(7.0));
    std::vector<double> rec(9 * np, 3.0); // records of open pairs must be zeroed too
    PairLoopArgs a = pair_loop_args(s, nl, hints);
    a.direct = direct;
    a.f = reinterpret_cast<double*>(f.data());
    a.tau = reinterpret_cast<double*>(tau.data());
    a.out = rec.data();
    if (pack) { // garbage in the buffer: the loop must fill every record it reads
        double* b = pack->get(n);
        std::fill(b, b + kPackDoubles * n, std::numeric_limits<double>::quiet_NaN());
        a.pack = b;
    }
    res = fn(a, p, dt, law_terms(p));
    if (direct)
        return;
    for (std::size_t i = 0; i < n; ++i) {
        Vec3 fi = Vec3::Zero(), ti = Vec3::Zero();
        for (std::uint32_t e = nl.offset[i]; e < nl.offset[i + 1]; ++e) {
            const std::uint32_t code = nl.entry[e];
            const double* r = &rec[9 * (code >> 1)];
            if (code & 1u) {
                fi -= Vec3(r[0], r[1], r[2]);
                ti += Vec3(r[6], r[7], r[8]);
            } else {
                fi += Vec3(r[0], r[1], r[2]);
                ti += Vec3(r[3], r[4], r[5]);
            }
        }
        f[i] = fi;
        tau[i] = ti;
    }
}

template <bool kC, bool kF, bool kR> void check_pair_loop(std::uint64_t seed) {
    Rng rng(seed);
    ContactParams p;
    p.k_n = 1e5;
    p.gamma_n = 30.0;
    p.mu = kF ? 0.6 : 0.0;
    p.mu_r = kR ? 0.3 : 0.0;
    if (kC)
        p.sigma_yy = {20.0, 40.0, 80.0};
    State s = random_clump(300, rng);
    const double dt = 1e-4;
    Simulation sim(s, p, nullptr, dt, 0.1);
    sim.guards.max_overlap = 1e9; // the random clump overlaps deeply
    NeighborList ref(0.1);
    for (int it = 0; it < 40; ++it) {
        sim.compute_forces(); // builds the list when stale
        if (ref.stale(sim.state))
            ref.build(sim.state);
        ASSERT_EQ(ref.pi, sim.neighbors.pi);
        std::vector<Vec3> f, tau;
        std::size_t contacts = 0;
        const NeighborList before = ref; // the history the evaluation starts from
        reference_forces<kC, kF, kR>(sim.state, ref, p, dt, f, tau, contacts);
        // every compiled copy of the loop (base, AVX-512), direct and through the gather,
        // staging from packed records (the AVX-512 copy's vector staging) or not
        PackBuffer buffer;
        for (const auto& [name, fn] : runnable_pair_loops())
            for (bool direct : {true, false})
                for (bool packed : {false, true}) {
                    SCOPED_TRACE(::testing::Message() << "evaluation " << it << " copy " << name
                                                      << (direct ? " direct" : " gathered")
                                                      << (packed ? " packed" : ""));
                    NeighborList c = before;
                    std::vector<Vec3> fc, tc;
                    PairLoopResult res;
                    run_pair_loop(fn, direct, packed ? &buffer : nullptr, sim.state, c, p, dt, fc,
                                  tc, res);
                    ASSERT_EQ(res.contacts, contacts);
                    ASSERT_TRUE(same_bits(res.max_overlap, sim.stats.max_overlap));
                    for (std::size_t i = 0; i < fc.size(); ++i) {
                        ASSERT_TRUE(same_bits(fc[i], f[i])) << "slot " << i;
                        ASSERT_TRUE(same_bits(tc[i], tau[i])) << "slot " << i;
                    }
                    for (std::size_t k = 0; k < c.size(); ++k) {
                        const History hc = c.hist.get(k), hr = ref.hist.get(k);
                        ASSERT_TRUE(same_bits(hc.s, hr.s)) << "pair " << k;
                        ASSERT_TRUE(same_bits(hc.M, hr.M)) << "pair " << k;
                        ASSERT_TRUE(same_bits(hc.n, hr.n)) << "pair " << k;
                        ASSERT_TRUE(same_bits(hc.age, hr.age)) << "pair " << k;
                    }
                }
        ASSERT_GT(contacts, 100u);
        ASSERT_EQ(contacts, sim.stats.contacts);
        for (std::size_t i = 0; i < sim.state.size(); ++i) {
            SCOPED_TRACE(::testing::Message() << "evaluation " << it << " slot " << i);
            ASSERT_TRUE(same_bits(sim.state.f[i], f[i]));
            ASSERT_TRUE(same_bits(sim.state.tau[i], tau[i]));
        }
        for (std::size_t k = 0; k < ref.size(); ++k) {
            SCOPED_TRACE(::testing::Message() << "evaluation " << it << " pair " << k);
            const History a = sim.neighbors.hist.get(k), b = ref.hist.get(k);
            ASSERT_TRUE(same_bits(a.s, b.s));
            ASSERT_TRUE(same_bits(a.M, b.M));
            ASSERT_TRUE(same_bits(a.n, b.n));
            ASSERT_TRUE(same_bits(a.age, b.age));
        }
        // move on: grains drift and spin, some contacts open and others close
        for (std::size_t i = 0; i < sim.state.size(); ++i) {
            sim.state.x[i] += 0.01 * random_vec(rng, 1.0);
            sim.state.v[i] += random_vec(rng, 0.3);
            sim.state.w[i] += random_vec(rng, 0.3);
        }
    }
}

} // namespace

TEST(ContactKernel, PairLoopBitwiseEqualToScalarLoopWithNoTangentialTerms) {
    check_pair_loop<false, false, false>(11);
}
TEST(ContactKernel, PairLoopBitwiseEqualToScalarLoopWithAllTerms) {
    check_pair_loop<true, true, true>(12);
}
TEST(ContactKernel, PairLoopBitwiseEqualToScalarLoopWithFrictionOnly) {
    check_pair_loop<false, true, false>(13);
}
TEST(ContactKernel, PairLoopBitwiseEqualToScalarLoopWithCohesionAndRolling) {
    check_pair_loop<true, false, true>(14);
}

// The partner prefetch and the pair data's stream hints (pair_loop.hpp, kPrefetchFrom;
// contact_kernel.hpp, kStreamAhead) are hints: with them on, every copy
// of the loop, direct and gathered, packed or not, gives the bits it gives with them off,
// on a clump large enough for the hints to run; and both give the scalar reference's bits
// (the clumps of the tests above are too small for the hinted path).
TEST(ContactKernel, PairLoopHintsChangeNoBit) {
    Rng rng(11);
    const std::size_t n = kPrefetchFrom + 500;
    // as dense as the 300-grain clumps above
    State s = random_clump(n, rng, 6.0 * std::cbrt(double(n) / 300.0));
    ContactParams p;
    p.k_n = 1e5;
    p.gamma_n = 30.0;
    p.mu = 0.6;
    p.mu_r = 0.3;
    p.sigma_yy = {20.0, 40.0, 80.0};
    NeighborList nl(0.1);
    nl.build(s);
    ASSERT_GT(nl.size(), 4 * ContactBlock::N); // more blocks than the hint looks ahead
    NeighborList ref = nl;
    std::vector<Vec3> fr, tr;
    std::size_t contacts = 0;
    reference_forces<true, true, true>(s, ref, p, 1e-4, fr, tr, contacts);
    PackBuffer buffer;
    for (const auto& [name, fn] : runnable_pair_loops())
        for (bool direct : {true, false})
            for (bool packed : {false, true}) {
                SCOPED_TRACE(::testing::Message() << "copy " << name
                                                  << (direct ? " direct" : " gathered")
                                                  << (packed ? " packed" : ""));
                NeighborList off = nl, on = nl;
                std::vector<Vec3> f0, t0, f1, t1;
                PairLoopResult r0, r1;
                run_pair_loop(fn, direct, packed ? &buffer : nullptr, s, off, p, 1e-4, f0, t0, r0, false);
                run_pair_loop(fn, direct, packed ? &buffer : nullptr, s, on, p, 1e-4, f1, t1, r1, true);
                ASSERT_GT(r0.contacts, n);
                ASSERT_EQ(r0.contacts, contacts);
                ASSERT_EQ(r0.contacts, r1.contacts);
                ASSERT_EQ(r0.max_pair, r1.max_pair);
                ASSERT_TRUE(same_bits(r0.max_overlap, r1.max_overlap));
                for (std::size_t i = 0; i < n; ++i) {
                    ASSERT_TRUE(same_bits(f0[i], f1[i])) << "slot " << i;
                    ASSERT_TRUE(same_bits(t0[i], t1[i])) << "slot " << i;
                    ASSERT_TRUE(same_bits(f1[i], fr[i])) << "slot " << i;
                    ASSERT_TRUE(same_bits(t1[i], tr[i])) << "slot " << i;
                }
                for (std::size_t k = 0; k < nl.size(); ++k) {
                    const History a = off.hist.get(k), b = on.hist.get(k), c = ref.hist.get(k);
                    ASSERT_TRUE(same_bits(a.s, b.s) && same_bits(a.M, b.M) &&
                                same_bits(a.n, b.n) && same_bits(a.age, b.age))
                        << "pair " << k;
                    ASSERT_TRUE(same_bits(b.s, c.s) && same_bits(b.M, c.M) &&
                                same_bits(b.n, c.n) && same_bits(b.age, c.age))
                        << "pair " << k;
                }
            }
}
