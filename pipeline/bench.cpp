#include "pipeline/bench.hpp"

#include "engine/diagnostics.hpp"
#include "pipeline/setup.hpp"

#include <omp.h>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <vector>

namespace rubble {

namespace {

struct StepBenchOptions {
    std::size_t particles = 3000;
    std::uint64_t seed = 1;
    int settle = 3000;
    int repeat = 500;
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
    ContactSettings cs;
    cs.sigma_yy = 0.1; // every term of the contact law on
    auto sim = make_ball(o.particles, o.seed, cs, true);
    std::printf("bench step: dense self-gravitating ball of %zu grains (FCC start, settled %d "
                "steps), contacts with Hertz + dashpot + cohesion + friction + rolling, direct "
                "gravity\n",
                o.particles, o.settle);
    sim->advance(std::uint64_t(o.settle));
    std::printf("contacts %zu (%.2f per grain), max overlap %.3g, neighbour pairs %zu\n",
                sim->stats.contacts, 2.0 * double(sim->stats.contacts) / double(o.particles),
                sim->stats.max_overlap, sim->neighbors.size());
    std::printf("%8s %14s %14s %14s %10s\n", "threads", "contacts_ms", "gravity_ms", "step_ms",
                "speedup");
    double ref = 0.0;
    for (int t : o.threads) {
        omp_set_num_threads(t);
        Simulation& s = *sim;
        const int rep_c = o.repeat;
        const double tc = time_per_call(rep_c, [&] { s.compute_forces(); });
        std::vector<Vec3> fg;
        const int rep_g = std::max(1, o.repeat / 20);
        const double tg = time_per_call(rep_g, [&] { s.gravity->forces(s.state, fg); });
        const int rep_s = std::max(1, o.repeat / 20);
        const double ts = time_per_call(rep_s, [&] { s.step(); });
        if (ref == 0.0) ref = ts;
        std::printf("%8d %14.4f %14.4f %14.4f %10.2f\n", t, 1e3 * tc, 1e3 * tg, 1e3 * ts,
                    ref / ts);
    }
    std::printf("reference: the first thread count's whole step; speedup = reference / step\n");
    return 0;
}

} // namespace

void register_bench_commands(CLI::App& app,
                             const std::function<void(const CLI::App*, std::function<int()>)>& bind) {
    auto* b = app.add_subcommand("bench", "benchmarks (see bench/README.md)");
    b->require_subcommand(1);
    static StepBenchOptions so;
    auto* st = b->add_subcommand("step", "time one step of a dense self-gravitating ball");
    st->add_option("--particles", so.particles, "number of grains")->capture_default_str();
    st->add_option("--seed", so.seed, "seed")->capture_default_str();
    st->add_option("--settle", so.settle, "steps before timing")->capture_default_str();
    st->add_option("--repeat", so.repeat, "calls per timing block")->capture_default_str();
    st->add_option("--threads", so.threads, "thread counts to time")->capture_default_str();
    bind(st, [] { return bench_step(so); });
    register_gravity_bench(b, bind);
}

} // namespace rubble
