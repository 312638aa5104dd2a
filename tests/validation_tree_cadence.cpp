// The default gravity (tree, held and turned with the body between evaluations whose
// interval follows gravity.tolerance) against the reference (direct summation every step)
// on the quantity the study measures: the critical spin of a small aggregate, from the same
// packing (issue 6, must-show 4).
//
// The creep to failure is chaotic: a perturbation at round-off level (gravity every 2
// steps instead of 1) moves the failure of this aggregate by a hold, about one increment
// (bench/RESULTS.md at 0f2a56a, "Gravity cadence"). One run against one run is a coin toss at half an
// increment. So each side is the mean of three runs whose T_hold differs by 1e-4 relative
// (the noise-floor method of `rubble bench accuracy`), and the means are compared.

#include "engine/measure.hpp"
#include "engine/spinup.hpp"
#include "pipeline/run/run.hpp"
#include "pipeline/scene/scene.hpp"

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include <cmath>
#include <cstdio>
#include <string>

using namespace rubble;

namespace {

// The preparation of tests/integration_run.cpp's small scene (so the packing is shared),
// spun from just below its failure in increments of 0.02.
const char* const kScene = R"({
  "particles": 300,
  "spinup": {"omega0": 1.12, "hold_time": 0.5, "d_omega": 0.02},
  "preparation": {"collapse_time": 6, "compaction_time": 2, "relax_time": 1}
})";

/// Counts the evaluations of the gravity it wraps.
class Counting final : public Gravity {
public:
    explicit Counting(std::unique_ptr<Gravity> g) : Gravity(g->G), m_inner(std::move(g)) {}
    void forces(const State& s, std::vector<Vec3>& f) override {
        ++evaluations;
        m_inner->forces(s, f);
    }
    double potential(const State& s) const override { return m_inner->potential(s); }
    std::string name() const override { return m_inner->name(); }
    std::uint64_t evaluations = 0;

private:
    std::unique_ptr<Gravity> m_inner;
};

struct Outcome {
    CriticalSpin critical;
    int gravity_every = 0;
    std::uint64_t gravity_evaluations = 0;
    std::uint64_t steps = 0;
    std::size_t holds = 0;
};

Outcome spin_to_failure(const Scene& sc, const State& packing) {
    RunSetup run = setup_run(sc, packing);
    auto counting = std::make_unique<Counting>(std::move(run.sim->gravity));
    Counting* counter = counting.get();
    run.sim->gravity = std::move(counting);
    SpinUpState st;
    const std::string error = spin_to_end(*run.sim, run.spin, st);
    EXPECT_EQ(error, "");
    Outcome o;
    o.critical = analyze_holds(st.holds, run.spin.failure);
    o.gravity_every = run.sim->gravity_every;
    o.gravity_evaluations = counter->evaluations;
    o.steps = run.sim->step_count;
    o.holds = st.holds.size();
    return o;
}

/// Mean critical spin over three runs with T_hold x (1, 1 + 1e-4, 1 + 2e-4).
double mean_critical_spin(Scene sc, const State& packing, const char* label, Outcome& first) {
    const double hold = sc.spinup.hold_time;
    double sum = 0.0;
    for (int k = 0; k < 3; ++k) {
        sc.spinup.hold_time = hold * (1.0 + 1e-4 * k);
        const Outcome o = spin_to_failure(sc, packing);
        std::printf("%s, %llu gravity evaluations in %llu steps (last interval %d), T_hold %.5f: "
                    "critical %.5f at hold %d, failure at hold %d\n",
                    label, static_cast<unsigned long long>(o.gravity_evaluations),
                    static_cast<unsigned long long>(o.steps), o.gravity_every,
                    sc.spinup.hold_time, o.critical.critical_spin, o.critical.critical_hold,
                    o.critical.failure_hold);
        EXPECT_GE(o.critical.failure_hold, 0) << label << ": no failure within the spin range";
        if (k == 0) first = o;
        sum += o.critical.critical_spin;
    }
    return sum / 3.0;
}

} // namespace

TEST(TreeAndCadence, CriticalSpinWithinHalfAnIncrementOfDirectSummationEveryStep) {
    const Scene tree = parse_scene(nlohmann::json::parse(kScene));
    ASSERT_EQ(tree.gravity.method, "tree") << "the default gravity is the tree";
    ASSERT_EQ(tree.gravity.every, 0) << "the default cadence comes from the scene's bounds";
    ASSERT_EQ(tree.gravity.scheme, "corotating") << "the default scheme";
    PackingReport rep;
    const State packing =
        obtain_packing(tree, std::string(RUBBLE_BINARY) + "-test-packings", rep, true);

    Scene direct = tree;
    direct.gravity.method = "direct";
    direct.gravity.every = 1;
    direct.gravity.scheme = "impulse"; // K = 1: plain leapfrog

    Outcome a, b;
    const double mean_tree = mean_critical_spin(tree, packing, "tree", a);
    const double mean_direct = mean_critical_spin(direct, packing, "direct", b);
    std::printf("mean critical spin: tree %.5f, direct every step %.5f, difference %.3f increments\n",
                mean_tree, mean_direct, (mean_tree - mean_direct) / tree.spinup.d_omega);
    EXPECT_LT(10 * a.gravity_evaluations, a.steps) << "the default cadence should skip most steps";
    EXPECT_GE(b.gravity_evaluations, b.steps) << "direct: every step";
    EXPECT_LT(std::abs(mean_tree - mean_direct), 0.5 * tree.spinup.d_omega);
}
