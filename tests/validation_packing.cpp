// The prepared packing (docs/model.md section 7, issue 28 part 3): the study's filling fraction
// 0.63 +- 0.01 in the body's interior, as result.json reports it, and a body as round as
// its grains allow. Two seeds at N = 1000 prepared afresh (about 12 s each on one thread).
// The figures printed here are the ones bench/RESULTS.md ("Packing") quotes.

#include "engine/measure.hpp"
#include "tests/support.hpp"
#include "engine/prepare.hpp"
#include "pipeline/run/run.hpp"
#include "pipeline/scene/scene.hpp"

#include <gtest/gtest.h>
#include <omp.h>

#include <cstdio>
#include <filesystem>
#include <string>
#include <vector>

using namespace rubble;
using rubble::test::OneThread;
using rubble::test::Threads;
using rubble::test::shared_packings;

namespace {

/// A cache of this test's own, emptied first: the packings are prepared, not read.
std::string fresh_packings() {
    const std::string dir = std::string(RUBBLE_BINARY) + "-validation-packings";
    std::filesystem::remove_all(dir);
    return dir;
}

} // namespace

TEST(Packing, ReachesTheStudysFillingFractionAndIsRound) {
    const OneThread one;
    const std::string dir = fresh_packings();
    for (const std::uint64_t seed : {1u, 2u}) {
        Scene s;
        s.particles = 1000;
        s.seed = seed;
        PackingReport rep{};
        const State p = obtain_packing(s, dir, rep, true);
        std::printf("N 1000 seed %llu: filling fraction %.4f (wall stopped at interior %.4f, "
                    "pressure %.3g), outer radius %.4f, ellipticity %.5f, max overlap %.4f\n",
                    static_cast<unsigned long long>(seed), rep.filling_fraction,
                    rep.wall_stop_filling, rep.wall_stop_pressure, rep.outer_radius,
                    rep.ellipticity, rep.max_overlap);
        // model.md 7.3: 0.63 +- 0.01 in the interior (centres within 0.8 R)
        EXPECT_GE(rep.filling_fraction, 0.62) << "seed " << seed;
        EXPECT_LE(rep.filling_fraction, 0.64) << "seed " << seed;
        EXPECT_DOUBLE_EQ(rep.filling_fraction, filling_fraction(p, 0.8)) << "seed " << seed;
        // the wall did compress the body (it stopped at the target or at its pressure bound:
        // seed 2 at the bound, interior 0.6276)
        EXPECT_GT(rep.wall_stop_pressure, 0.0) << "seed " << seed;
        EXPECT_GT(rep.wall_stop_filling, 0.62) << "seed " << seed;
        // round: the prepared body's own ellipticity well below the 0.034 (N = 1000) of the
        // frictionless preparation this replaced (measured 0.0023-0.0072 as the contact law
        // changed under it: the collapse is chaotic), and no grain far outside the sphere
        // (measured 1.049-1.059: the grains that touched the wall; a grain radius is 0.086 R)
        std::vector<std::uint8_t> all(p.size(), 1);
        const BodyMeasure b = measure_body(p, all);
        EXPECT_DOUBLE_EQ(rep.ellipticity, b.eps) << "seed " << seed;
        EXPECT_LT(rep.ellipticity, 0.01) << "seed " << seed;
        EXPECT_GT(rep.outer_radius, 1.0) << "seed " << seed;
        EXPECT_LT(rep.outer_radius, 1.08) << "seed " << seed;
        EXPECT_LT(rep.max_overlap, 0.02) << "seed " << seed;
        // the cached file gives the same report
        PackingReport again{};
        const State q =
            read_packing(dir + "/packing-" + packing_key(s) + ".h5", packing_key(s), &again);
        EXPECT_EQ(again.filling_fraction, rep.filling_fraction);
        EXPECT_EQ(again.ellipticity, rep.ellipticity);
        EXPECT_EQ(again.outer_radius, rep.outer_radius);
        EXPECT_EQ(again.wall_stop_filling, rep.wall_stop_filling);
        EXPECT_EQ(q.x, p.x);
    }
    std::filesystem::remove_all(dir);
}
