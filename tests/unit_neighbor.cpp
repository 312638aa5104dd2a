// The Verlet neighbour list (engine/neighbor.hpp): completeness against brute force, the
// skin/2 staleness rule, contact history carried over rebuilds by id pair, and the
// adaptive skin (Simulation::skin_min, skin_max).

#include "engine/diagnostics.hpp"
#include "engine/neighbor.hpp"
#include "engine/timestep.hpp"
#include "engine/random.hpp"
#include "engine/simulation.hpp"
#include "pipeline/scene/setup.hpp"
#include "tests/stir.hpp"

#include <gtest/gtest.h>
#include <omp.h>

#include <algorithm>
#include <cstring>
#include <limits>
#include <numeric>
#include <set>
#include <utility>

using namespace rubble;

namespace {

/// n particles at random in a box of side 1 (overlaps allowed), radii in [0.02, 0.06],
/// a few far outliers, every 11th inactive, ids a shuffled permutation of 0..n-1.
State random_state(std::size_t n, std::uint64_t seed) {
    Rng rng(seed);
    std::vector<std::uint32_t> ids(n);
    std::iota(ids.begin(), ids.end(), 0u);
    for (std::size_t k = n - 1; k > 0; --k) std::swap(ids[k], ids[std::size_t(rng.next() % (k + 1))]);
    State s;
    for (std::size_t i = 0; i < n; ++i) {
        Vec3 x(rng.uniform(), rng.uniform(), rng.uniform());
        if (i % 97 == 13) x *= 40.0; // outliers stretch the grid
        s.add(x, rng.uniform(0.02, 0.06), 1.0, ids[i]);
        if (i % 11 == 4) s.active[i] = 0;
    }
    return s;
}

std::set<std::pair<std::uint32_t, std::uint32_t>> brute_force(const State& s, double skin) {
    std::set<std::pair<std::uint32_t, std::uint32_t>> out;
    for (std::size_t i = 0; i < s.size(); ++i)
        for (std::size_t j = i + 1; j < s.size(); ++j) {
            if (!s.active[i] || !s.active[j]) continue;
            const double cut = s.r[i] + s.r[j] + skin;
            if ((s.x[i] - s.x[j]).squaredNorm() < cut * cut)
                out.insert({std::min(s.id[i], s.id[j]), std::max(s.id[i], s.id[j])});
        }
    return out;
}

bool same_history(const History& a, const History& b) {
    return std::memcmp(a.s.data(), b.s.data(), 3 * sizeof(double)) == 0 &&
           std::memcmp(a.M.data(), b.M.data(), 3 * sizeof(double)) == 0 &&
           std::memcmp(a.n.data(), b.n.data(), 3 * sizeof(double)) == 0 && a.age == b.age;
}

/// Gives every pair of the list in contact a distinct, recognisable history (as the
/// pair loop leaves them: an open pair's history is zero).
void stamp_history(NeighborList& nl, const State& s) {
    for (std::size_t p = 0; p < nl.size(); ++p) {
        const std::size_t i = nl.pi[p], j = nl.pj[p];
        if ((s.x[i] - s.x[j]).norm() >= s.r[i] + s.r[j]) continue;
        const double k = double(nl.key[p] % 100003);
        History h;
        h.s = Vec3(k, 1.0, -2.0) * 1e-6;
        h.M = Vec3(-1.0, k, 3.0) * 1e-7;
        h.n = Vec3(0.0, 0.0, 1.0);
        h.age = 1e-3 * (1.0 + k);
        nl.hist.set(p, h);
    }
}

/// 3000 steps of a stirred, cohesive, self-gravitating ball of 300 grains on one thread,
/// configured by `set` before the first step.
template <class F> std::unique_ptr<Simulation> stirred_ball_run(F&& set) {
    const int saved_threads = omp_get_max_threads();
    omp_set_num_threads(1);
    ContactSettings cs;
    cs.sigma_yy = 0.05;
    auto sim = make_ball(300, 11, cs, true);
    set(*sim);
    test::stir(sim->state, 0.05, 12, kG);
    sim->gravity_every = 3;
    sim->advance(3000);
    omp_set_num_threads(saved_threads);
    return sim;
}

} // namespace

TEST(NeighborList, ContainsExactlyThePairsWithinRadiiPlusSkin) {
    for (const double skin : {0.0, 0.01, 0.03}) {
        const State s = random_state(1500, 17);
        NeighborList nl(skin);
        nl.build(s);
        std::set<std::pair<std::uint32_t, std::uint32_t>> listed;
        for (std::size_t p = 0; p < nl.size(); ++p) {
            const std::uint32_t a = s.id[nl.pi[p]], b = s.id[nl.pj[p]];
            ASSERT_LT(a, b) << "pair " << p << " not oriented from the lower id";
            ASSERT_EQ(nl.key[p], pair_key(a, b));
            ASSERT_TRUE(listed.insert({a, b}).second) << "pair listed twice";
        }
        const auto truth = brute_force(s, skin);
        ASSERT_GT(truth.size(), 1000u);
        EXPECT_EQ(listed, truth) << "skin " << skin;
        // the gather index lists every near pair once under each of its two slots, and
        // no far pair
        std::vector<std::size_t> seen(nl.size(), 0);
        for (std::size_t i = 0; i < s.size(); ++i)
            for (std::uint32_t e = nl.offset[i]; e < nl.offset[i + 1]; ++e) {
                const std::uint32_t code = nl.entry[e], p = code >> 1;
                EXPECT_EQ((code & 1u) ? nl.pj[p] : nl.pi[p], i);
                ++seen[p];
            }
        for (std::size_t p = 0; p < nl.size(); ++p)
            EXPECT_EQ(seen[p], p < nl.near ? 2u : 0u) << "pair " << p << ", near " << nl.near;
    }
}

TEST(NeighborList, StaleExactlyWhenAParticleMovesMoreThanHalfTheSkin) {
    State s = random_state(400, 3);
    const double skin = 0.02;
    NeighborList nl(skin);
    EXPECT_TRUE(nl.stale(s)) << "never built";
    nl.build(s);
    EXPECT_FALSE(nl.stale(s));
    const Vec3 dir = Vec3(1.0, -2.0, 0.5).normalized();
    const std::size_t i = 101; // active
    ASSERT_TRUE(s.active[i]);
    const Vec3 x0 = s.x[i];
    s.x[i] = x0 + 0.499 * skin * dir;
    EXPECT_FALSE(nl.stale(s));
    // one grain alone: the best rigid fit follows it by 1/364 of its move (364 active
    // grains), so the residual passes skin/2 once the move passes skin/2 * 364/363
    s.x[i] = x0 + 0.5 * skin * (364.0 / 363.0) * 0.999 * dir;
    EXPECT_FALSE(nl.stale(s));
    s.x[i] = x0 + 0.5 * skin * (364.0 / 363.0) * 1.001 * dir;
    EXPECT_TRUE(nl.stale(s));
    s.x[i] = x0;
    // every particle moving by just under skin/2 is still fine
    for (auto& x : s.x) x += 0.499 * skin * dir;
    EXPECT_FALSE(nl.stale(s));
    for (auto& x : s.x) x -= 0.499 * skin * dir;
    // an inactive particle may move anywhere
    const std::size_t k = 4;
    ASSERT_FALSE(s.active[k]);
    s.x[k] += Vec3(5.0, 0.0, 0.0);
    EXPECT_FALSE(nl.stale(s));
    // a change of particle count always is
    s.add(Vec3(0.5, 0.5, 0.5), 0.03, 1.0, 9999);
    EXPECT_TRUE(nl.stale(s));
}

TEST(NeighborList, StaleOnLargeSetsAgainstTheFitOfASample) {
    // From 1024 particles on, the rigid motion is fitted to every k-th slot (k = 1 + n/1024;
    // 3 here) and every active particle is tested against it: any rigid motion keeps every
    // pair distance, so the test stays sufficient.
    State s = random_state(3000, 5);
    const double skin = 0.02;
    NeighborList nl(skin);
    nl.build(s);
    EXPECT_FALSE(nl.stale(s));
    // a large rigid turn and shift of the whole set: every grain far from where it was built
    const Eigen::Matrix3d R = Eigen::AngleAxisd(1.1, Vec3(0.3, -1.0, 0.4).normalized()).toRotationMatrix();
    const Vec3 shift(2.0, -3.0, 0.5);
    for (auto& x : s.x) x = R * x + shift;
    EXPECT_FALSE(nl.stale(s)) << "a rigid motion changes no pair distance";
    const Vec3 dir = Vec3(1.0, 2.0, -0.5).normalized();
    // slot 1 is not in the sample: the fit does not follow it at all
    ASSERT_TRUE(s.active[1]);
    const Vec3 x1 = s.x[1];
    s.x[1] = x1 + 0.49 * skin * dir;
    EXPECT_FALSE(nl.stale(s));
    s.x[1] = x1 + 0.51 * skin * dir;
    EXPECT_TRUE(nl.stale(s));
    s.x[1] = x1;
    // slot 3 is: the fit follows it by about 1/900 of its move, so 0.51 skin still leaves a
    // residual beyond skin/2
    ASSERT_TRUE(s.active[3]);
    s.x[3] += 0.51 * skin * dir;
    EXPECT_TRUE(nl.stale(s));
    s.x[3] -= 0.51 * skin * dir;
    // the last slot, past the last full chunk of the residual pass
    const std::size_t last = s.size() - 1;
    ASSERT_TRUE(s.active[last]);
    s.x[last] += 0.51 * skin * dir;
    EXPECT_TRUE(nl.stale(s));
}

TEST(NeighborList, StaleFitsAllGrainsWhenTheSampleHoldsTooFewActiveOnes) {
    // 2000 grains: the sample is every 2nd slot. With every even slot inactive it holds no
    // active grain, and the fit must fall back to all of them (a sample of none would have
    // no fit and no test at all).
    State s = random_state(2000, 7);
    for (std::size_t i = 0; i < s.size(); ++i) s.active[i] = i % 2 == 1 && i % 11 != 4;
    const double skin = 0.02;
    NeighborList nl(skin);
    nl.build(s);
    const Eigen::Matrix3d R = Eigen::AngleAxisd(0.7, Vec3(1.0, 0.2, -0.3).normalized()).toRotationMatrix();
    for (auto& x : s.x) x = R * x + Vec3(0.5, 0.0, -1.0);
    EXPECT_FALSE(nl.stale(s)) << "a rigid motion changes no pair distance";
    ASSERT_TRUE(s.active[1]);
    s.x[1] += 0.51 * skin * Vec3(0.0, 0.0, 1.0);
    EXPECT_TRUE(nl.stale(s));
}

TEST(NeighborList, HistorySurvivesRebuildMovesAndReordering) {
    State s = random_state(800, 9);
    const double skin = 0.02;
    NeighborList nl(skin);
    nl.build(s);
    stamp_history(nl, s);
    const std::vector<ContactRecord> before = nl.contacts();
    ASSERT_GT(before.size(), nl.size() / 2);
    ASSERT_TRUE(std::is_sorted(before.begin(), before.end(),
                               [](const ContactRecord& a, const ContactRecord& b) { return a.key < b.key; }));

    // small moves (keeping every listed pair inside the cutoff) and a rebuild
    Rng rng(1);
    for (auto& x : s.x) x += 0.1 * skin * Vec3(rng.uniform(-1, 1), rng.uniform(-1, 1), rng.uniform(-1, 1));
    // a reordering of the slots as well
    std::vector<std::size_t> order(s.size());
    std::iota(order.begin(), order.end(), 0);
    std::reverse(order.begin(), order.end());
    std::rotate(order.begin(), order.begin() + 123, order.end());
    s.reorder(order);
    nl.build(s);
    const std::vector<ContactRecord> after = nl.contacts();
    // every old record is still there with the same history; new candidate pairs are empty
    std::size_t matched = 0;
    for (const ContactRecord& c : before) {
        auto it = std::lower_bound(after.begin(), after.end(), c.key,
                                   [](const ContactRecord& r, std::uint64_t k) { return r.key < k; });
        if (it != after.end() && it->key == c.key) {
            EXPECT_TRUE(same_history(it->h, c.h));
            ++matched;
        }
    }
    // pairs that moved apart beyond r_i + r_j + skin drop out; with moves of 0.1 skin each
    // only those that were already near the cutoff can
    EXPECT_GT(matched, before.size() * 9 / 10);
    EXPECT_EQ(after.size(), matched);
    for (std::size_t p = 0; p < nl.size(); ++p) {
        const std::uint32_t a = s.id[nl.pi[p]], b = s.id[nl.pj[p]];
        ASSERT_LT(a, b);
        const double cut = s.r[nl.pi[p]] + s.r[nl.pj[p]] + skin;
        ASSERT_LT((s.x[nl.pi[p]] - s.x[nl.pj[p]]).norm(), cut);
    }

    // separating a listed pair beyond the cutoff drops its history
    const std::uint32_t i = nl.pi[0], j = nl.pj[0];
    const std::uint64_t gone = nl.key[0];
    s.x[j] = s.x[i] + Vec3(1.0, 0.0, 0.0) * (s.r[i] + s.r[j] + 3.0 * skin);
    s.x[j] += Vec3(0.0, 80.0, 0.0); // well clear of everybody
    nl.build(s);
    for (const ContactRecord& c : nl.contacts()) EXPECT_NE(c.key, gone);

    // restore() refuses records of pairs that are not neighbours
    std::vector<ContactRecord> bad = nl.contacts();
    bad.push_back({gone, History{}});
    EXPECT_THROW(nl.restore(bad), std::runtime_error);
    EXPECT_NO_THROW(nl.restore(nl.contacts()));
}

TEST(NeighborList, SlidingContactKeepsItsSpringAcrossRebuildsInEngine) {
    // The same sliding, rolling contact with a skin so thin that the list is rebuilt many
    // times during the contact, and with a skin so wide that it never is: bit for bit equal.
    const int saved_threads = omp_get_max_threads();
    omp_set_num_threads(1);
    auto run = [](double skin) {
        ContactParams p;
        p.k_n = 1e4;
        p.gamma_n = 0.5;
        p.sigma_yy = {2.0, 2.0, 2.0}; // holds the pair together while it slides
        State s;
        s.add(Vec3::Zero(), 0.5, 1.0, 0);
        s.add(Vec3(0.999, 0.0, 0.0), 0.5, 1.0, 1);
        s.v[0] = Vec3(0.0, 0.2, 0.0);
        s.w[1] = Vec3(0.0, 0.0, 3.0);
        auto sim = std::make_unique<Simulation>(std::move(s), p, nullptr, 2e-4, skin);
        sim->advance(3000);
        return sim;
    };
    auto thin = run(1e-4), wide = run(0.5);
    omp_set_num_threads(saved_threads);
    ASSERT_GT(thin->neighbors.builds, 20u);
    ASSERT_EQ(wide->neighbors.builds, 1u);
    ASSERT_EQ(thin->stats.contacts, 1u);
    const auto a = thin->neighbors.contacts(), b = wide->neighbors.contacts();
    ASSERT_EQ(a.size(), 1u);
    ASSERT_EQ(b.size(), 1u);
    EXPECT_GT(a[0].h.s.norm(), 0.0);
    EXPECT_GT(a[0].h.age, 0.5); // the contact lived through the whole run
    EXPECT_TRUE(same_history(a[0].h, b[0].h));
    for (std::size_t i = 0; i < 2; ++i) {
        EXPECT_EQ(thin->state.x[i], wide->state.x[i]);
        EXPECT_EQ(thin->state.w[i], wide->state.w[i]);
    }
}

/// The rotation by angle a about the unit axis u.
static Eigen::Matrix3d rotation(double a, const Vec3& u) {
    return Eigen::AngleAxisd(a, u.normalized()).toRotationMatrix();
}

TEST(NeighborList, ARigidMotionOfTheWholeSetLeavesTheListValid) {
    State s = random_state(400, 5);
    const double skin = 0.02;
    NeighborList nl(skin);
    nl.build(s);
    const std::vector<Vec3> x0 = s.x;
    // a spinning body turns far beyond skin/2 at its surface, but no pair distance changes
    const Eigen::Matrix3d R = rotation(0.7, Vec3(0.2, -0.1, 1.0));
    for (std::size_t i = 0; i < s.size(); ++i) s.x[i] = R * x0[i] + Vec3(0.3, -0.2, 0.1);
    EXPECT_FALSE(nl.stale(s));
    // the same motion plus a relative move of skin/2 and a bit more is stale
    const std::size_t i = 101;
    ASSERT_TRUE(s.active[i]);
    s.x[i] += 0.52 * skin * Vec3(0.0, 1.0, 0.0);
    EXPECT_TRUE(nl.stale(s));
}

TEST(NeighborList, AListThatIsNotStaleHoldsEveryContact) {
    // A rotated, translated and jiggled set: whenever stale() says no, every pair within
    // r_i + r_j at the new positions is in the list built at the old ones.
    int fresh = 0;
    for (std::uint64_t seed = 1; seed <= 20; ++seed) {
        State s = random_state(600, seed);
        const double skin = 0.02;
        NeighborList nl(skin);
        nl.build(s);
        std::set<std::pair<std::uint32_t, std::uint32_t>> listed;
        for (std::size_t p = 0; p < nl.size(); ++p) listed.insert({s.id[nl.pi[p]], s.id[nl.pj[p]]});
        Rng rng(100 + seed);
        const Eigen::Matrix3d R = rotation(rng.uniform(-3.0, 3.0), Vec3(rng.uniform(), rng.uniform(), 1.0));
        const double jiggle = rng.uniform(0.3, 0.52) * skin;
        for (std::size_t i = 0; i < s.size(); ++i) {
            const Vec3 d(rng.uniform(-1.0, 1.0), rng.uniform(-1.0, 1.0), rng.uniform(-1.0, 1.0));
            s.x[i] = R * s.x[i] + Vec3(1.0, 2.0, 3.0) + jiggle * d.normalized() * rng.uniform();
        }
        if (nl.stale(s)) continue;
        ++fresh;
        const auto touching = brute_force(s, 0.0);
        for (const auto& pr : touching)
            EXPECT_TRUE(listed.count(pr)) << "seed " << seed << ": contact " << pr.first << "-"
                                          << pr.second << " missing from a list called fresh";
    }
    EXPECT_GE(fresh, 5) << "too few fresh lists to test";
}

TEST(NeighborList, AssignRefusesAPairWithAnInactiveGrainAndNamesIt) {
    // The pair loop reads no activity flags: a list loaded from a checkpoint must join
    // active grains only, as build() makes it.
    State s = random_state(400, 7);
    NeighborList nl(0.01);
    nl.build(s);
    ASSERT_GT(nl.size(), 0u);
    const std::uint32_t slot = nl.pj[0];
    NeighborList ok = nl;
    EXPECT_NO_THROW(ok.assign(nl.pi, nl.pj, nl.key, nl.hist, nl.x_ref, nl.builds, s));
    EXPECT_EQ(ok.regions, nl.regions);
    EXPECT_EQ(ok.roll_inertia, nl.roll_inertia);
    s.active[slot] = 0;
    NeighborList bad = nl;
    try {
        bad.assign(nl.pi, nl.pj, nl.key, nl.hist, nl.x_ref, nl.builds, s);
        FAIL() << "a pair joining an inactive grain was accepted";
    } catch (const std::runtime_error& e) {
        const std::string m = e.what();
        EXPECT_NE(m.find("inactive"), std::string::npos) << m;
        EXPECT_NE(m.find("id " + std::to_string(s.id[slot])), std::string::npos) << m;
    }
}

TEST(NeighborList, RebuildCarriesHistoryAlikeByMergeAndByKey) {
    // build() merges the old list into the new one when the old runs in slot order over
    // unchanged slots; handed the same list in another pair order it goes by key. Both
    // must give the same list with the same histories.
    State s = random_state(800, 4);
    const double skin = 0.02;
    NeighborList a(skin);
    a.build(s);
    stamp_history(a, s);
    const std::size_t np = a.size(), stamped = a.contacts().size();
    std::vector<std::uint32_t> pi(np), pj(np);
    std::vector<std::uint64_t> key(np);
    std::vector<History> rows(np);
    for (std::size_t p = 0; p < np; ++p) { // reversed pair order
        pi[p] = a.pi[np - 1 - p];
        pj[p] = a.pj[np - 1 - p];
        key[p] = a.key[np - 1 - p];
        rows[p] = a.hist.get(np - 1 - p);
    }
    HistoryColumns h;
    h.assign_rows(rows);
    NeighborList b(skin);
    b.assign(pi, pj, key, h, a.x_ref, a.builds, s);
    Rng rng(3);
    for (auto& x : s.x) x += 0.3 * skin * Vec3(rng.uniform(-1, 1), rng.uniform(-1, 1), rng.uniform(-1, 1));
    a.build(s);
    b.build(s);
    ASSERT_EQ(a.key, b.key);
    ASSERT_EQ(a.pi, b.pi);
    ASSERT_EQ(a.pj, b.pj);
    std::size_t carried = 0;
    for (std::size_t p = 0; p < a.size(); ++p) {
        EXPECT_TRUE(same_history(a.hist.get(p), b.hist.get(p))) << "pair " << p;
        carried += a.hist.age(p) > 0.0;
    }
    EXPECT_GT(carried, stamped * 8 / 10);
}

namespace {

/// The motion a list's bound claims (NeighborList::motion): x_ref -> R (x_ref - c_ref) + c.
Vec3 claimed(const NeighborList& nl, std::size_t i) {
    const auto& m = nl.motion;
    const Vec3 u = nl.x_ref[i] - Vec3(m[12], m[13], m[14]);
    return Vec3((m[0] * u[0] + m[1] * u[1]) + m[2] * u[2], (m[3] * u[0] + m[4] * u[1]) + m[5] * u[2],
                (m[6] * u[0] + m[7] * u[1]) + m[8] * u[2]) +
           Vec3(m[9], m[10], m[11]);
}

/// Steps a random set as a spinning body's drift does (x += dt v), with each grain's
/// velocity v = Omega x + jiggle (|jiggle| <= U, new each step), handing the list the
/// Drift the simulation would (dt max |v - Omega x|, the step's rotation Q, |Omega| dt),
/// rebuilding it when stale_after() says so and partitioning when far_closed_after()
/// does. At every step where the list is called fresh: every touching pair is listed,
/// every active grain lies within reach of where the bound's motion carries it, and
/// far_closed_after() agrees with far_closed(). Returns how many steps the bound alone
/// decided (the motion turned by Q, no full test).
int step_against_the_bound(std::uint64_t seed, const Vec3& omega, double U, int steps) {
    State s = random_state(500, seed);
    const double skin = 0.02, dt = 1e-3;
    NeighborList nl(skin);
    nl.build(s);
    Rng rng(seed + 50);
    const Eigen::Matrix3d Q = rotation(omega.norm() * dt, omega);
    Drift d;
    for (int c = 0; c < 9; ++c) d.turn[std::size_t(c)] = Q(c / 3, c % 3);
    d.angle = omega.norm() * dt;
    int by_bound = 0;
    for (int step = 0; step < steps; ++step) {
        double u2 = 0.0;
        for (std::size_t i = 0; i < s.size(); ++i) {
            if (!s.active[i]) continue;
            const Vec3 j(rng.uniform(-1, 1), rng.uniform(-1, 1), rng.uniform(-1, 1));
            const Vec3 v = omega.cross(s.x[i]) + U * rng.uniform() * j.normalized();
            u2 = std::max(u2, (v - omega.cross(s.x[i])).squaredNorm());
            s.x[i] = s.x[i] + dt * v;
        }
        d.moved = dt * std::sqrt(u2);
        const auto before = nl.motion;
        if (nl.stale_after(s, d)) {
            nl.build(s);
            continue;
        }
        // the motion the bound alone would leave: R <- Q R, c <- Q c
        bool turned = true;
        for (int r = 0; r < 3; ++r) {
            for (int k = 0; k < 3; ++k)
                turned = turned && nl.motion[std::size_t(3 * r + k)] ==
                                       (d.turn[std::size_t(3 * r)] * before[std::size_t(k)] +
                                        d.turn[std::size_t(3 * r + 1)] * before[std::size_t(3 + k)]) +
                                           d.turn[std::size_t(3 * r + 2)] * before[std::size_t(6 + k)];
        }
        by_bound += turned;
        EXPECT_LE(nl.reach, 0.5 * skin) << "seed " << seed << " step " << step;
        for (std::size_t i = 0; i < s.size(); ++i) {
            if (s.active[i]) {
                EXPECT_LE((s.x[i] - claimed(nl, i)).norm(), nl.reach)
                    << "seed " << seed << " step " << step << ": grain " << i << " outside the reach";
            }
        }
        std::set<std::pair<std::uint32_t, std::uint32_t>> listed;
        for (std::size_t p = 0; p < nl.size(); ++p) listed.insert({s.id[nl.pi[p]], s.id[nl.pj[p]]});
        for (const auto& pr : brute_force(s, 0.0))
            EXPECT_TRUE(listed.count(pr)) << "seed " << seed << " step " << step << ": contact "
                                          << pr.first << "-" << pr.second << " missing";
        const bool closed = nl.far_closed(s);
        EXPECT_EQ(nl.far_closed_after(s), closed) << "seed " << seed << " step " << step;
        if (closed) nl.partition(s);
    }
    return by_bound;
}

} // namespace

TEST(MotionBound, AListCalledFreshByTheBoundHoldsEveryContact) {
    // grains jiggling against a slow spin: the bound decides most steps alone
    for (std::uint64_t seed = 1; seed <= 3; ++seed)
        EXPECT_GT(step_against_the_bound(seed, Vec3(0.1, -0.2, 1.3), 0.4, 150), 60) << "seed " << seed;
}

TEST(MotionBound, ARigidSpinDriftedByLeapfrogIsBoundedByTheCurvatureTerm) {
    // v = Omega x exactly: v - Omega x is 0, yet x + dt Omega x leaves the exact rotation by
    // (angle^2 / 2) |x| a step, which only the curvature term bounds (5.1e-3 rad a step
    // here; the outliers at 40 move 5e-4 against the frame a step)
    for (std::uint64_t seed = 1; seed <= 2; ++seed)
        EXPECT_GT(step_against_the_bound(seed, Vec3(1.0, 0.5, -5.0), 0.0, 80), 20) << "seed " << seed;
}

TEST(MotionBound, AGrainMovedFromOutsideTheStepsIsSeenAtTheCallsStart) {
    State s = random_state(500, 4);
    const double skin = 0.02;
    NeighborList nl(skin);
    nl.build(s);
    EXPECT_TRUE(nl.motion_holds(s)) << "just built: every grain at its x_ref";
    EXPECT_EQ(nl.reach, 0.0);
    const std::size_t i = 101;
    ASSERT_TRUE(s.active[i]);
    // a move from outside that the bound did not see: not within reach 0
    s.x[i] += Vec3(0.0, 1e-9, 0.0);
    EXPECT_FALSE(nl.motion_holds(s));
    // the full test then decides, and the bound starts again from its fit
    Drift unknown;
    unknown.moved = std::numeric_limits<double>::infinity();
    EXPECT_FALSE(nl.stale_after(s, unknown));
    EXPECT_TRUE(nl.motion_holds(s));
    EXPECT_GT(nl.reach, 0.0);
    s.x[i] += Vec3(0.0, 0.6 * skin, 0.0);
    EXPECT_FALSE(nl.motion_holds(s));
    EXPECT_TRUE(nl.stale_after(s, unknown)) << "0.6 skin against every rigid motion";
    EXPECT_LT(nl.reach, 0.0) << "a stale list has no bound";
    EXPECT_FALSE(nl.motion_holds(s));
}

TEST(AdaptiveSkin, FollowsTheFastestGrainAgainstTheRigidMotion) {
    State s = random_state(400, 3);
    const Vec3 V(0.3, -0.1, 0.2), omega(0.2, 0.5, -1.1);
    for (std::size_t i = 0; i < s.size(); ++i) {
        s.v[i] = V + omega.cross(s.x[i]);
        s.w[i] = omega;
    }
    const double dt = 1e-3;
    Simulation sim(s, ContactParams{}, nullptr, dt, 0.0);
    sim.skin_min = 0.01;
    sim.skin_max = 0.2;
    sim.rebuild_neighbors();
    EXPECT_EQ(sim.neighbors.skin, 0.01) << "a rigid motion alone asks for the thinnest list";
    // one grain moving at 0.1 against the rest: it would move skin / 2 in kSkinLife steps
    const std::size_t k = 200;
    ASSERT_TRUE(sim.state.active[k]);
    sim.state.v[k] += Vec3(0.0, 0.1, 0.0);
    sim.rebuild_neighbors();
    EXPECT_NEAR(sim.neighbors.skin, 2.0 * 0.1 * dt * Simulation::kSkinLife, 0.002);
    sim.state.v[k] += Vec3(0.0, 10.0, 0.0);
    sim.rebuild_neighbors();
    EXPECT_EQ(sim.neighbors.skin, 0.2);
    // off: the skin stays what it is
    sim.skin_max = 0.0;
    sim.neighbors.skin = 0.05;
    sim.rebuild_neighbors();
    EXPECT_EQ(sim.neighbors.skin, 0.05);
}

TEST(AdaptiveSkin, ChangesNoBitOfARun) {
    // A stirred, cohesive, self-gravitating ball with the run's adaptive skin and with a
    // fixed one: only closed pairs add forces, in pair order, so every bit is the same.
    auto adaptive = stirred_ball_run([](Simulation&) {});
    auto fixed = stirred_ball_run([](Simulation& sim) {
        sim.skin_max = 0.0;
        sim.neighbors.skin = 0.3 * packing_scales(sim.state).mean_radius;
    });
    std::printf("adaptive: %llu builds, skin %.4g; fixed: %llu builds, skin %.4g\n",
                static_cast<unsigned long long>(adaptive->neighbors.builds), adaptive->neighbors.skin,
                static_cast<unsigned long long>(fixed->neighbors.builds), fixed->neighbors.skin);
    ASSERT_GT(adaptive->neighbors.builds, 2u);
    ASSERT_NE(adaptive->neighbors.skin, fixed->neighbors.skin);
    ASSERT_GT(adaptive->stats.contacts, 300u);
    EXPECT_EQ(hex_digest(state_digest(*adaptive)), hex_digest(state_digest(*fixed)));
}

namespace {
std::uint64_t slots_of(const NeighborList& nl, std::size_t p) {
    const std::uint64_t a = std::min(nl.pi[p], nl.pj[p]), b = std::max(nl.pi[p], nl.pj[p]);
    return (a << 32) | b;
}
double gap(const State& s, const NeighborList& nl, std::size_t p) {
    const std::size_t i = nl.pi[p], j = nl.pj[p];
    return (s.x[i] - s.x[j]).norm() - (s.r[i] + s.r[j]);
}
} // namespace

TEST(NeighborList, SplitsIntoNearAndFarPartsEachInSlotOrder) {
    State s = random_state(1500, 21);
    const double skin = 0.03;
    NeighborList nl(skin);
    nl.build(s);
    stamp_history(nl, s);
    const std::size_t np = nl.size();
    ASSERT_GT(nl.near, np / 4);
    ASSERT_LT(nl.near, np);
    const auto pairs_before = brute_force(s, skin);
    auto check = [&](const char* when) {
        SCOPED_TRACE(when);
        for (std::size_t p = 1; p < np; ++p) {
            if (p == nl.near) continue;
            ASSERT_LT(slots_of(nl, p - 1), slots_of(nl, p)) << "pair " << p;
        }
        for (std::size_t p = nl.near; p < np; ++p) {
            ASSERT_GT(gap(s, nl, p), 0.0) << "far pair " << p << " is in contact";
            const History h = nl.hist.get(p);
            ASSERT_EQ(h.age, 0.0);
            ASSERT_EQ(h.s.squaredNorm() + h.M.squaredNorm() + h.n.squaredNorm(), 0.0);
        }
        std::set<std::pair<std::uint32_t, std::uint32_t>> listed;
        for (std::size_t p = 0; p < np; ++p) listed.insert({s.id[nl.pi[p]], s.id[nl.pj[p]]});
        ASSERT_EQ(listed, pairs_before) << "the split only reorders the list";
    };
    check("after the build");
    // at a build, near are exactly the pairs in contact or within the margin
    for (std::size_t p = 0; p < np; ++p)
        EXPECT_EQ(p < nl.near, gap(s, nl, p) < nl.near_margin()) << "pair " << p;
    EXPECT_FALSE(nl.far_closed(s));

    // close a far pair: the test sees it, a partition moves it near with a zero history,
    // and the pairs that were near stay near (with their histories)
    const std::size_t q = nl.near + (np - nl.near) / 2;
    const std::uint64_t key = nl.key[q];
    const std::size_t i = nl.pi[q], j = nl.pj[q];
    const Vec3 d = (s.x[j] - s.x[i]).normalized();
    const double g = gap(s, nl, q);
    s.x[i] += 0.5 * (g + 1e-4) * d;
    s.x[j] -= 0.5 * (g + 1e-4) * d;
    ASSERT_LT(gap(s, nl, q), 0.0);
    EXPECT_TRUE(nl.far_closed(s));
    const std::vector<ContactRecord> hist_before = nl.contacts();
    const std::uint64_t near_before = nl.near, parts = nl.partitions;
    nl.partition(s);
    EXPECT_EQ(nl.partitions, parts + 1);
    EXPECT_GE(nl.near, near_before + 1);
    EXPECT_FALSE(nl.far_closed(s));
    const auto at = std::find(nl.key.begin(), nl.key.end(), key);
    ASSERT_NE(at, nl.key.end());
    EXPECT_LT(std::size_t(at - nl.key.begin()), nl.near) << "the closed pair is near";
    const std::vector<ContactRecord> hist_after = nl.contacts();
    ASSERT_EQ(hist_before.size(), hist_after.size());
    for (std::size_t k = 0; k < hist_before.size(); ++k) {
        EXPECT_EQ(hist_before[k].key, hist_after[k].key);
        EXPECT_TRUE(same_history(hist_before[k].h, hist_after[k].h));
    }
    // the moved pair is near, the slot order of each part holds (pairs_before is by id,
    // and moving two grains a little changed no pair of the list within the test)
    for (std::size_t p = 1; p < np; ++p) {
        if (p == nl.near) continue;
        ASSERT_LT(slots_of(nl, p - 1), slots_of(nl, p)) << "pair " << p;
    }

    // switched off, every pair is near
    NeighborList whole(skin);
    whole.split = false;
    whole.build(s);
    EXPECT_EQ(whole.near, whole.size());
    EXPECT_FALSE(whole.far_closed(s));
}

TEST(NeighborList, TheSplitChangesNoBitOfARun) {
    // The stirred ball with the list split into near and far pairs and with every pair
    // evaluated: a grain's contacts are summed in its partners' slot order either way, so
    // every bit is the same.
    auto with_split = [](bool split) {
        return stirred_ball_run([split](Simulation& sim) {
            sim.neighbors.split = split;
            sim.neighbors.builds = 0; // the first step builds the list with this setting
        });
    };
    auto split = with_split(true), whole = with_split(false);
    const NeighborList& nl = split->neighbors;
    std::printf("split: %llu builds, %llu partitions, %llu of %zu pairs near, %zu contacts\n",
                static_cast<unsigned long long>(nl.builds),
                static_cast<unsigned long long>(nl.partitions),
                static_cast<unsigned long long>(nl.near), nl.size(), split->stats.contacts);
    ASSERT_GT(nl.partitions, nl.builds) << "some far pair must close during the run";
    ASSERT_LT(nl.near, nl.size());
    ASSERT_EQ(whole->neighbors.near, whole->neighbors.size());
    ASSERT_GT(split->stats.contacts, 300u);
    EXPECT_EQ(hex_digest(state_digest(*split)), hex_digest(state_digest(*whole)));
}
