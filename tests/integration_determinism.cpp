// The determinism contract (ARCHITECTURE.md): the same run gives the same bits on any
// number of threads, and particle order is not part of the physics.

#include "engine/isa.hpp"
#include "engine/checkpoint.hpp"
#include "tests/support.hpp"
#include "engine/diagnostics.hpp"
#include "engine/grains.hpp"
#include "engine/pair_loop.hpp"
#include "engine/random.hpp"
#include "engine/timestep.hpp"
#include "engine/tree_gravity.hpp"
#include "pipeline/scene/setup.hpp"

#include <gtest/gtest.h>
#include <omp.h>

#include <algorithm>
#include <cstring>
#include <numeric>

using namespace rubble;
using rubble::test::OneThread;
using rubble::test::Threads;
using rubble::test::shared_packings;

namespace {

/// Random velocities, a slow rotation and random spins, so that contacts slide, roll,
/// open and close.
void stir(Simulation& sim, std::uint64_t seed) {
    const double vesc = escape_speed(kG, packing_scales(sim.state).total_mass, 1.0);
    Rng rng(seed);
    State& s = sim.state;
    for (std::size_t i = 0; i < s.size(); ++i) {
        const double dv = 0.05 * vesc;
        s.v[i] = Vec3(rng.uniform(-dv, dv), rng.uniform(-dv, dv), rng.uniform(-dv, dv)) +
                 0.2 * Vec3(-s.x[i].y(), s.x[i].x(), 0.0);
        s.w[i] = Vec3(rng.uniform(-1, 1), rng.uniform(-1, 1), rng.uniform(-1, 1));
    }
}

/// A self-gravitating ball (make_ball) with every contact term on, stirred.
std::unique_ptr<Simulation> stirred_ball(std::size_t n, std::uint64_t seed) {
    ContactSettings cs;
    cs.sigma_yy = 0.05;
    auto sim = make_ball(n, seed, cs, true);
    stir(*sim, seed + 1);
    return sim;
}

/// n grains (radii ratio size_ratio) on a lattice pressed 0.2 % into each other, cohesion
/// 0.05, a skin so thin that the list is rebuilt every few steps.
std::unique_ptr<Simulation> pressed_ball(std::size_t n, double size_ratio, std::uint64_t seed,
                                         std::unique_ptr<Gravity> gravity) {
    GrainSpec spec;
    spec.count = n;
    spec.size_ratio = size_ratio;
    Rng rng(seed);
    State s = lattice_ball(spec, -0.002, rng);
    ContactSettings cs;
    cs.sigma_yy = 0.05;
    const ContactParams p = calibrated_contact(s, cs);
    const double dt = calibrated_time_step(s, p, cs);
    const double rbar = packing_scales(s).mean_radius;
    return std::make_unique<Simulation>(std::move(s), p, std::move(gravity), dt, 1e-3 * rbar);
}

bool same_history(const History& a, const History& b) {
    return std::memcmp(a.s.data(), b.s.data(), 3 * sizeof(double)) == 0 &&
           std::memcmp(a.M.data(), b.M.data(), 3 * sizeof(double)) == 0 &&
           std::memcmp(a.n.data(), b.n.data(), 3 * sizeof(double)) == 0 &&
           std::memcmp(&a.age, &b.age, sizeof(double)) == 0;
}

} // namespace

TEST(Determinism, OneAndTwoThreadsGiveTheSameStateDigest) {
    std::uint64_t digest[2] = {0, 0};
    std::uint64_t builds[2] = {0, 0};
    std::size_t contacts[2] = {0, 0};
    for (int t = 1; t <= 2; ++t) {
        Threads threads(t);
        ASSERT_EQ(omp_get_max_threads(), t);
        auto sim = stirred_ball(300, 21);
        sim->advance(10000);
        digest[t - 1] = state_digest(*sim);
        builds[t - 1] = sim->neighbors.builds;
        contacts[t - 1] = sim->stats.contacts;
    }
    EXPECT_GT(builds[0], 2u);     // the list was rebuilt during the run
    EXPECT_GT(contacts[0], 300u); // a dense packing
    EXPECT_EQ(builds[0], builds[1]);
    EXPECT_EQ(hex_digest(digest[0]), hex_digest(digest[1]));
}

TEST(Determinism, LargeBallOnOneAndTwoThreadsGivesTheSameStateDigest) {
    // The engine runs its loops serially below a size threshold (direct gravity from 1000
    // grains, the list build from 4000, the pair loop and its gather from 20 000 pairs), so
    // the ball of the test above exercises no threads at all today. Here every parallel loop
    // runs: 4500 equal grains on a lattice pressed 0.2 % into each other (12 contacts each
    // at once), a skin so thin that the list is rebuilt every few steps, 60 steps. One
    // thread adds contact forces to the grains as the pair loop goes, two go through
    // per-pair records and the gather.
    std::uint64_t digest[2] = {0, 0};
    std::uint64_t builds[2] = {0, 0};
    std::size_t pairs = 0, contacts = 0;
    for (int t = 1; t <= 2; ++t) {
        Threads threads(t);
        auto owner = pressed_ball(4500, 1.0, 4, std::make_unique<DirectGravity>(kG));
        Simulation& sim = *owner;
        stir(sim, 5);
        sim.advance(60);
        digest[t - 1] = state_digest(sim);
        builds[t - 1] = sim.neighbors.builds;
        pairs = sim.neighbors.size();
        contacts = sim.stats.contacts;
    }
    EXPECT_GE(pairs, 8000u);
    EXPECT_GT(contacts, 20000u);
    EXPECT_GT(builds[0], 5u);
    EXPECT_EQ(builds[0], builds[1]);
    EXPECT_EQ(hex_digest(digest[0]), hex_digest(digest[1]));
}

TEST(Determinism, AdaptiveSkinOnOneAndTwoThreadsGivesTheSameListsAndStateDigest) {
    // The ball above, without gravity, with a run's adaptive skin (set_run_skin): each
    // rebuild picks the skin from serial sums, so the lists (skin, builds, pairs) and the
    // state are the same on one thread and on two.
    std::uint64_t digest[2] = {0, 0}, builds[2] = {0, 0};
    double skin[2] = {0.0, 0.0};
    std::size_t pairs[2] = {0, 0};
    for (int t = 1; t <= 2; ++t) {
        Threads threads(t);
        auto owner = pressed_ball(4500, 1.0, 4, nullptr); // no gravity: 600 steps are cheap
        Simulation& sim = *owner;
        set_run_skin(sim, packing_scales(sim.state).mean_radius);
        stir(sim, 5);
        sim.advance(600);
        digest[t - 1] = state_digest(sim);
        builds[t - 1] = sim.neighbors.builds;
        skin[t - 1] = sim.neighbors.skin;
        pairs[t - 1] = sim.neighbors.size();
    }
    std::printf("adaptive skin: %llu builds, last skin %.4g R, %zu pairs\n",
                static_cast<unsigned long long>(builds[0]), skin[0], pairs[0]);
    EXPECT_GT(builds[0], 1u);
    EXPECT_EQ(builds[0], builds[1]);
    EXPECT_EQ(skin[0], skin[1]);
    EXPECT_EQ(pairs[0], pairs[1]);
    EXPECT_EQ(hex_digest(digest[0]), hex_digest(digest[1]));
}

TEST(Determinism, BaseAndAvx512PairLoopsGiveTheSameStateDigest) {
    // The pair loop's two compiled copies (engine/pair_loop.hpp) over a whole stepped run:
    // the ball of the test above, 60 steps, on one thread and on two.
    const PairLoopFn wide = avx512_pair_loop();
    if (!wide)
        GTEST_SKIP() << "no AVX-512 copy built, or this processor cannot run it";
    for (int t = 1; t <= 2; ++t) {
        Threads threads(t);
        std::uint64_t digest[2] = {0, 0};
        for (int copy = 0; copy < 2; ++copy) {
            force_pair_loop(copy == 0 ? &isa_base::pair_loop : wide);
            auto owner = pressed_ball(4500, 1.0, 4, std::make_unique<DirectGravity>(kG));
            Simulation& sim = *owner;
            stir(sim, 5);
            sim.advance(60);
            digest[copy] = state_digest(sim);
        }
        force_pair_loop(nullptr);
        EXPECT_EQ(hex_digest(digest[0]), hex_digest(digest[1])) << t << " threads";
    }
}

TEST(Determinism, ReorderAndRebuildKeepsEveryContactRecordBitForBit) {
    Threads threads(1);
    auto a = stirred_ball(250, 8);
    auto b = stirred_ball(250, 8);
    a->advance(2000);
    b->advance(2000);
    ASSERT_EQ(state_digest(*a), state_digest(*b));
    const std::vector<ContactRecord> before = b->neighbors.contacts();
    ASSERT_GT(before.size(), 200u);
    std::size_t sliding = 0;
    for (const auto& c : before) sliding += c.h.s.squaredNorm() > 0.0 && c.h.M.squaredNorm() > 0.0;
    ASSERT_GT(sliding, before.size() / 2); // the records carry real spring history

    // a random permutation of the slots
    std::vector<std::size_t> order(b->state.size());
    std::iota(order.begin(), order.end(), 0);
    Rng rng(5);
    for (std::size_t k = order.size() - 1; k > 0; --k)
        std::swap(order[k], order[std::size_t(rng.next() % (k + 1))]);
    b->state.reorder(order);
    // Simulation keeps the gravity of the last block boundary in f_grav, by slot, outside
    // State: it has to follow the permutation too (State::reorder cannot know about it).
    const std::vector<Vec3> fg = b->f_grav;
    for (std::size_t k = 0; k < order.size(); ++k) b->f_grav[k] = fg[order[k]];
    b->neighbors.build(b->state);

    const std::vector<ContactRecord> after = b->neighbors.contacts();
    ASSERT_EQ(after.size(), before.size());
    for (std::size_t k = 0; k < before.size(); ++k) {
        EXPECT_EQ(after[k].key, before[k].key);
        EXPECT_TRUE(same_history(after[k].h, before[k].h)) << "record " << k;
    }
    // every pair is still oriented from the lower id
    for (std::size_t p = 0; p < b->neighbors.size(); ++p)
        ASSERT_LT(b->state.id[b->neighbors.pi[p]], b->state.id[b->neighbors.pj[p]]);

    // and the reordered run follows the original (only summation order differs)
    a->advance(200);
    b->advance(200);
    std::vector<std::size_t> slot_of(a->state.size());
    for (std::size_t i = 0; i < b->state.size(); ++i) slot_of[b->state.id[i]] = i;
    double worst = 0.0;
    for (std::size_t i = 0; i < a->state.size(); ++i) {
        const std::size_t j = slot_of[a->state.id[i]];
        worst = std::max(worst, (a->state.x[i] - b->state.x[j]).norm() / a->state.r[i]);
    }
    EXPECT_LT(worst, 1e-9);
    EXPECT_EQ(a->neighbors.contacts().size(), b->neighbors.contacts().size());
}

namespace {
/// Tree gravity every K = 7 steps in the given scheme, on a ball large enough that the tree
/// walk, the pair loop and the gather all run in parallel: the digests of 1 and 2 threads.
void tree_at_cadence_on_one_and_two_threads(GravityScheme scheme) {
    std::uint64_t digest[2] = {0, 0};
    std::uint64_t builds[2] = {0, 0};
    for (int t = 1; t <= 2; ++t) {
        Threads threads(t);
        auto owner = pressed_ball(4500, 1.4, 8, std::make_unique<TreeGravity>(kG, 0.5));
        Simulation& sim = *owner;
        sim.gravity_every = 7;
        sim.gravity_scheme = scheme;
        stir(sim, 9);
        sim.advance(70);
        digest[t - 1] = state_digest(sim);
        builds[t - 1] = sim.neighbors.builds;
    }
    EXPECT_GT(builds[0], 1u);
    EXPECT_EQ(builds[0], builds[1]);
    EXPECT_EQ(hex_digest(digest[0]), hex_digest(digest[1]));
}
} // namespace

TEST(Determinism, TreeGravityAtItsCadenceOnOneAndTwoThreadsGivesTheSameStateDigest) {
    // The impulse scheme's kicks.
    tree_at_cadence_on_one_and_two_threads(GravityScheme::Impulse);
}

TEST(Determinism, AdvanceFusingHalfKicksGivesTheBitsOfStepByStep) {
    // advance() does a step's second half kick in one pass with the next step's first
    // wherever nothing reads the velocities between (Simulation::advance): the same bits
    // as step() called as often, with corotating tree gravity re-evaluated at its cadence
    // (where no kick is put off) and the finite-state guard checking every step.
    std::uint64_t digest[2] = {0, 0};
    for (int by_advance = 0; by_advance < 2; ++by_advance) {
        Threads threads(1);
        auto owner = pressed_ball(4500, 1.4, 8, std::make_unique<TreeGravity>(kG, 0.5));
        Simulation& sim = *owner;
        sim.gravity_every = 7;
        sim.gravity_scheme = GravityScheme::Corotating;
        ASSERT_EQ(sim.guards.check_every, 1);
        stir(sim, 9);
        if (by_advance) {
            sim.advance(30);
            sim.advance(1);
            sim.advance(39);
        } else {
            for (int k = 0; k < 70; ++k) sim.step();
        }
        EXPECT_EQ(sim.step_count, 70u);
        digest[by_advance] = state_digest(sim);
    }
    EXPECT_EQ(hex_digest(digest[0]), hex_digest(digest[1]));
}

TEST(Determinism, TheListsTestsFallOnTheSameStepsHoweverTheStepsAreCalled) {
    // The staleness test's motion bound lives across calls (NeighborList::reach, saved in
    // checkpoints): each call's start checks it against the state (motion_holds) and goes
    // on with it, so one advance(), uneven pieces and step() by step rebuild the list on
    // the same steps, and every checkpoint field, the list's included, comes out the same.
    // (Were each call to start with a full test, the bound would restart from other fits:
    // the pieces' lists would hold other motions and reaches, and in time rebuild on other
    // steps. Checked: with that change this test fails on neighbors/motion and reach.)
    std::unique_ptr<Simulation> sims[3];
    for (int how = 0; how < 3; ++how) {
        Threads threads(1);
        sims[how] = pressed_ball(1500, 1.4, 5, std::make_unique<TreeGravity>(kG, 0.5));
        Simulation& sim = *sims[how];
        sim.gravity_every = 5;
        sim.gravity_scheme = GravityScheme::Corotating;
        sim.neighbors.skin = 0.05 * packing_scales(sim.state).mean_radius; // lasts some steps
        stir(sim, 6);
        if (how == 0) {
            sim.advance(240);
        } else if (how == 1) {
            for (const std::uint64_t k : {37u, 1u, 90u, 2u, 55u, 55u}) sim.advance(k);
        } else {
            for (int k = 0; k < 240; ++k) sim.step();
        }
        ASSERT_EQ(sim.step_count, 240u);
    }
    EXPECT_GE(sims[0]->neighbors.builds, 3u) << "too few rebuilds to tell";
    SpinUpState sp[3];
    for (int how = 1; how < 3; ++how) {
        const std::vector<std::string> diff = compare_checkpoint_fields(*sims[0], sp[0], *sims[how], sp[how]);
        std::string names;
        for (const std::string& d : diff) names += d + " ";
        EXPECT_TRUE(diff.empty()) << (how == 1 ? "pieces" : "step by step") << " differ in " << names;
    }
}

TEST(Determinism, CorotatingTreeGravityOnOneAndTwoThreadsGivesTheSameStateDigest) {
    // The corotating hold: the spin I^-1 L and the change are serial sums.
    tree_at_cadence_on_one_and_two_threads(GravityScheme::Corotating);
}

TEST(Determinism, EverySpringFrameAndLimitBasisGivesTheSameBitsOnOneAndTwoThreads) {
    // contact.spring_frame (the twirl) and contact.limit_basis on the parallel path: the
    // pressed 4500-grain ball of LargeBallOnOneAndTwoThreadsGivesTheSameStateDigest (per-pair
    // records and the gather on two threads), cohesion on so that the two bases differ; each
    // choice changes the run.
    std::vector<std::uint64_t> seen;
    for (const bool turning : {true, false}) {
        for (const bool repulsive : {false, true}) {
            std::uint64_t digest[2] = {0, 0};
            for (int t = 1; t <= 2; ++t) {
                Threads threads(t);
                auto owner = pressed_ball(4500, 1.0, 4, std::make_unique<DirectGravity>(kG));
                Simulation& sim = *owner;
                sim.contact.turning_springs = turning;
                sim.contact.repulsive_limit = repulsive;
                stir(sim, 5);
                sim.advance(40);
                digest[t - 1] = state_digest(sim);
            }
            EXPECT_EQ(hex_digest(digest[0]), hex_digest(digest[1]))
                << "turning " << turning << " repulsive " << repulsive;
            for (std::uint64_t d : seen)
                EXPECT_NE(d, digest[0]) << "turning " << turning << " repulsive " << repulsive;
            seen.push_back(digest[0]);
        }
    }
}
