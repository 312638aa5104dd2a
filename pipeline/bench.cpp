#include "pipeline/bench.hpp"

#include "engine/diagnostics.hpp"
#include "pipeline/run.hpp"
#include "pipeline/setup.hpp"

#include <omp.h>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <vector>

namespace rubble {

namespace {

struct StepBenchOptions {
    std::string scene = "scenes/homogeneous_0.1.json";
    std::string packings = "packings";
    std::size_t ball = 0;
    std::uint64_t seed = 1;
    int settle = 200;
    int repeat = 200;
    std::vector<int> threads{1, 2};
};

double seconds_since(std::chrono::steady_clock::time_point t0) {
    return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}

/// Median over 5 blocks of `repeat` calls of f, in seconds per call.
template <class F> double time_per_call(int repeat, F&& f) {
    std::vector<double> blocks;
    for (int b = 0; b < 5; ++b) {
        const auto t0 = std::chrono::steady_clock::now();
        for (int k = 0; k < repeat; ++k) f();
        blocks.push_back(seconds_since(t0) / repeat);
    }
    std::sort(blocks.begin(), blocks.end());
    return blocks[2];
}

int bench_step(const StepBenchOptions& o) {
    std::unique_ptr<Simulation> sim;
    if (o.ball > 0) {
        ContactSettings cs;
        cs.sigma_yy = 0.1;
        sim = make_ball(o.ball, o.seed, cs, true);
        std::printf("bench step: dense self-gravitating lattice ball of %zu grains, every contact "
                    "term, direct gravity every step\n", o.ball);
    } else {
        const Scene sc = load_scene(o.scene);
        PackingReport rep;
        RunSetup run = setup_run(sc, obtain_packing(sc, o.packings, rep, true));
        sim = std::move(run.sim);
        std::printf("bench step: prepared aggregate of %d grains (%s), contact terms: cohesion %s, "
                    "friction %s, rolling %s; gravity %s every %d steps\n",
                    sc.particles, o.scene.c_str(), sim->contact.cohesion() ? "on" : "off",
                    sim->contact.friction() ? "on" : "off", sim->contact.rolling() ? "on" : "off",
                    sim->gravity->name().c_str(), sim->gravity_every);
        // spin it near the study's failure range so contacts are loaded as in a run
        std::vector<std::uint8_t> all(sim->state.size(), 1);
        spin_up(sim->state, all, Vec3::Zero(), 0.8);
    }
    sim->advance(std::uint64_t(o.settle));
    const std::size_t n = sim->state.size();
    std::printf("contacts %zu (coordination %.2f), neighbour pairs %zu, max overlap %.3g, dt %.4g\n",
                sim->stats.contacts, 2.0 * double(sim->stats.contacts) / double(n),
                sim->neighbors.size(), sim->stats.max_overlap, sim->dt);
    std::printf("%8s %12s %12s %12s %14s %12s %10s\n", "threads", "contacts_ms", "gravity_ms",
                "grav/step_ms", "neighbours_ms", "step_ms", "speedup");
    double ref = 0.0;
    for (int t : o.threads) {
        omp_set_num_threads(t);
        Simulation& s = *sim;
        const double tc = time_per_call(o.repeat, [&] { s.compute_forces(); });
        std::vector<Vec3> fg;
        const int rep_g = std::max(1, o.repeat / 20);
        const double tg = time_per_call(rep_g, [&] { s.gravity->forces(s.state, fg); });
        const double tn = time_per_call(std::max(1, o.repeat / 20), [&] { s.neighbors.build(s.state); });
        s.forces_valid = false;
        const double ts = time_per_call(o.repeat, [&] { s.step(); });
        if (ref == 0.0) ref = ts;
        std::printf("%8d %12.4f %12.4f %12.4f %14.4f %12.4f %10.2f\n", t, 1e3 * tc, 1e3 * tg,
                    1e3 * tg / s.gravity_every, 1e3 * tn, 1e3 * ts, ref / ts);
    }
    std::printf("contacts_ms: one contact force evaluation; gravity_ms: one gravity evaluation "
                "(grav/step_ms: amortised over the cadence); neighbours_ms: one list build; "
                "step_ms: one whole step as a run takes it (rebuilds and gravity included as "
                "they fall); speedup: the first thread count's step over this one's\n");
    return 0;
}

} // namespace

void register_bench_commands(CLI::App& app,
                             const std::function<void(const CLI::App*, std::function<int()>)>& bind) {
    auto* b = app.add_subcommand("bench", "benchmarks (see bench/README.md)");
    b->require_subcommand(1);
    static StepBenchOptions so;
    auto* st = b->add_subcommand("step", "time one step of a dense self-gravitating ball");
    st->add_option("--scene", so.scene, "scene whose prepared aggregate is stepped")->capture_default_str();
    st->add_option("--packings", so.packings, "packing cache")->capture_default_str();
    st->add_option("--ball", so.ball, "instead: a lattice ball of this many grains, direct gravity every step");
    st->add_option("--seed", so.seed, "seed")->capture_default_str();
    st->add_option("--settle", so.settle, "steps before timing")->capture_default_str();
    st->add_option("--repeat", so.repeat, "calls per timing block")->capture_default_str();
    st->add_option("--threads", so.threads, "thread counts to time")->capture_default_str();
    bind(st, [] { return bench_step(so); });
    register_gravity_bench(b, bind);
    register_accuracy_bench(b, bind);
}

} // namespace rubble
