// The default gravity (tree, kicks at the cadence of gravity.accuracy) against the
// reference (direct summation every step) on the quantity the study measures: the
// critical spin of a small aggregate, from the same packing (issue 6, must-show 4).

#include "engine/measure.hpp"
#include "engine/spinup.hpp"
#include "pipeline/run.hpp"
#include "pipeline/scene.hpp"

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include <cmath>
#include <cstdio>
#include <string>

using namespace rubble;

namespace {

// The preparation of tests/integration_run.cpp's small scene (so the packing is shared),
// spun from just below its failure in increments of 0.01.
const char* const kScene = R"({
  "particles": 300,
  "spinup": {"omega0": 1.12, "hold_time": 0.5, "d_omega": 0.01},
  "preparation": {"collapse_time": 6, "compaction_time": 2, "relax_time": 1}
})";

struct Outcome {
    CriticalSpin critical;
    int gravity_every = 0;
    std::uint64_t gravity_evaluations = 0;
    std::size_t holds = 0;
};

Outcome spin_to_failure(const Scene& sc, const State& packing) {
    RunSetup run = setup_run(sc, packing);
    SpinUpState st;
    while (!st.finished) advance_spinup(*run.sim, run.spin, st, 100000);
    Outcome o;
    o.critical = analyze_holds(st.holds, run.spin.failure);
    o.gravity_every = run.sim->gravity_every;
    o.gravity_evaluations = run.sim->step_count / std::uint64_t(run.sim->gravity_every);
    o.holds = st.holds.size();
    return o;
}

} // namespace

TEST(TreeAndCadence, CriticalSpinWithinHalfAnIncrementOfDirectSummationEveryStep) {
    const Scene tree = parse_scene(nlohmann::json::parse(kScene));
    ASSERT_EQ(tree.gravity.method, "tree") << "the default gravity is the tree";
    ASSERT_EQ(tree.gravity.every, 0) << "the default cadence comes from gravity.accuracy";
    PackingReport rep;
    const State packing =
        obtain_packing(tree, std::string(RUBBLE_BINARY) + "-test-packings", rep, true);

    Scene direct = tree;
    direct.gravity.method = "direct";
    direct.gravity.every = 1;

    const Outcome a = spin_to_failure(tree, packing);
    const Outcome b = spin_to_failure(direct, packing);
    std::printf("tree, every %d: critical %.5f at hold %d (%zu holds); direct every step: "
                "critical %.5f at hold %d (%zu holds)\n",
                a.gravity_every, a.critical.critical_spin, a.critical.critical_hold, a.holds,
                b.critical.critical_spin, b.critical.critical_hold, b.holds);
    ASSERT_GT(a.gravity_every, 10) << "the default cadence should skip most steps";
    ASSERT_GE(a.critical.failure_hold, 0) << "the tree run must fail within its spin range";
    ASSERT_GE(b.critical.failure_hold, 0) << "the direct run must fail within its spin range";
    EXPECT_LT(std::abs(a.critical.critical_spin - b.critical.critical_spin),
              0.5 * tree.spinup.d_omega);
}
