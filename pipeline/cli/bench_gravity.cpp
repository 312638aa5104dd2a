// `rubble bench gravity`: tree gravity against direct summation, time and force error,
// both measured in the same run on the same states.
#include "pipeline/cli/bench.hpp"

#include "engine/gravity.hpp"
#include "engine/grains.hpp"
#include "engine/random.hpp"
#include "engine/tree_gravity.hpp"

#include <omp.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <ctime>
#include <string>
#include <vector>

namespace rubble {

namespace {

struct GravityBenchOptions {
    std::vector<std::size_t> particles{3000, 30000, 100000};
    std::vector<double> theta{0.3, 0.4, 0.5, 0.6, 0.7, 0.8};
    std::vector<int> threads;
    std::uint64_t seed = 1;
    int leaf = TreeGravity::kDefaultLeafSize;
    int group = TreeGravity::kDefaultGroupSize;
    std::size_t direct_max = 30000;    ///< above this N, direct runs on a subsample of targets
    std::size_t direct_targets = 2000; ///< targets of the subsample
    double budget = 3.0;               ///< seconds of timed calls per measurement
    int rounds = 3;                    ///< interleaved rounds of direct and tree calls
};

/// n points uniform in the unit ball (rejection from the cube), equal masses summing to
/// the mass of the unit ball at density 1.
State uniform_ball(std::size_t n, std::uint64_t seed) {
    Rng rng(seed);
    State s;
    const double m = 4.0 / 3.0 * 3.14159265358979323846 / double(n);
    while (s.size() < n) {
        const Vec3 p(rng.uniform(-1, 1), rng.uniform(-1, 1), rng.uniform(-1, 1));
        if (p.squaredNorm() <= 1.0) s.add(p, 0.0, m, std::uint32_t(s.size()));
    }
    return s;
}

/// Wall and process CPU (all threads) seconds of calls, sampled in rounds.
struct Samples {
    std::vector<double> wall, cpu;
    /// Calls f until `budget` seconds have passed (at least once, at most `cap` calls).
    template <class F> void take(double budget, int cap, F&& f) {
        const auto start = std::chrono::steady_clock::now();
        for (int k = 0; k < cap; ++k) {
            const auto t0 = std::chrono::steady_clock::now();
            const std::clock_t c0 = std::clock();
            f();
            cpu.push_back(double(std::clock() - c0) / CLOCKS_PER_SEC);
            const auto t1 = std::chrono::steady_clock::now();
            wall.push_back(std::chrono::duration<double>(t1 - t0).count());
            if (std::chrono::duration<double>(t1 - start).count() >= budget) break;
        }
    }
};

int bench_gravity(const GravityBenchOptions& o) {
    std::vector<int> threads = o.threads;
    if (threads.empty()) threads.push_back(omp_get_max_threads());
    const int rounds = std::max(1, o.rounds);
    std::printf("bench gravity: uniform random ball (seed %llu), equal masses; tree = Barnes-Hut "
                "octree, monopole + quadrupole, leaf %d, target group %d; error = |F_tree - "
                "F_direct| / |F_direct| per particle (rms and max). Times: medians of forces() "
                "calls (tree times include the build), direct and tree calls interleaved in %d "
                "rounds so both see the same machine load; speedup = direct / tree in wall "
                "time, cpu_x = the same in process CPU time (all threads)\n",
                static_cast<unsigned long long>(o.seed), o.leaf, o.group, rounds);
    std::printf("load average at start: %s\n", load_average().c_str());
    std::printf("%7s %3s %5s %12s %10s %8s %7s %10s %10s %7s %7s\n", "N", "thr", "theta",
                "direct_ms", "tree_ms", "speedup", "cpu_x", "rms_err", "max_err", "nodes/p",
                "parts/p");
    const int saved = omp_get_max_threads();
    for (std::size_t n : o.particles) {
        const State s = uniform_ball(n, o.seed);
        const bool full = n <= o.direct_max;
        // Reference forces (all, or on a subsample of targets evenly spread over slots).
        std::vector<std::size_t> targets;
        if (full) {
            for (std::size_t i = 0; i < n; ++i) targets.push_back(i);
        } else {
            const std::size_t m = std::min(n, o.direct_targets);
            for (std::size_t k = 0; k < m; ++k) targets.push_back(k * n / m);
        }
        const double extrapolate = double(n) / double(targets.size());
        for (int t : threads) {
            omp_set_num_threads(t);
            DirectGravity direct(kG);
            std::vector<Vec3> ref;
            auto direct_call = [&] {
                if (full) direct.forces(s, ref);
                else DirectGravity(kG).forces_on(s, targets, ref);
            };
            std::vector<TreeGravity> trees;
            std::vector<std::vector<Vec3>> ft(o.theta.size());
            for (double theta : o.theta) trees.emplace_back(kG, theta, o.leaf, o.group);
            // Warm-up calls (buffers, caches), which also give the forces compared.
            direct_call();
            for (std::size_t k = 0; k < trees.size(); ++k) trees[k].forces(s, ft[k]);
            Samples ds;
            std::vector<Samples> ts(trees.size());
            const double slice = o.budget / rounds;
            for (int r = 0; r < rounds; ++r) {
                ds.take(slice, 1000, direct_call);
                for (std::size_t k = 0; k < trees.size(); ++k)
                    ts[k].take(slice, 1000, [&] { trees[k].forces(s, ft[k]); });
            }
            const double dw = median(ds.wall) * (full ? 1.0 : extrapolate);
            const double dc = median(ds.cpu) * (full ? 1.0 : extrapolate);
            for (std::size_t k = 0; k < trees.size(); ++k) {
                double rms = 0.0, mx = 0.0;
                for (std::size_t j = 0; j < targets.size(); ++j) {
                    const double e = (ft[k][targets[j]] - ref[j]).norm() / ref[j].norm();
                    rms += e * e;
                    mx = std::max(mx, e);
                }
                rms = std::sqrt(rms / double(targets.size()));
                const double tw = median(ts[k].wall), tc = median(ts[k].cpu);
                std::printf("%7zu %3d %5.2f %11.3f%s %10.3f %8.1f %7.1f %10.2e %10.2e %7.0f %7.0f\n",
                            n, t, o.theta[k], 1e3 * dw, full ? " " : "*", 1e3 * tw, dw / tw,
                            tc > 0 ? dc / tc : 0.0, rms, mx, trees[k].stats().node_terms,
                            trees[k].stats().particle_terms);
            }
            if (full && n > o.direct_targets) {
                // Check of the extrapolation used above direct_max.
                std::vector<std::size_t> sub;
                for (std::size_t k = 0; k < o.direct_targets; ++k)
                    sub.push_back(k * n / o.direct_targets);
                std::vector<Vec3> fs;
                Samples ss;
                for (int r = 0; r < rounds; ++r) {
                    ss.take(0.0, 1, [&] { DirectGravity(kG).forces_on(s, sub, fs); });
                    ds.take(0.0, 1, direct_call);
                }
                std::printf("        (check of the extrapolation, N=%zu, %d threads: direct on %zu "
                            "targets x%.0f = %.3f ms; full direct %.3f ms)\n",
                            n, t, sub.size(), double(n) / double(sub.size()),
                            1e3 * median(ss.wall) * double(n) / double(sub.size()),
                            1e3 * median(ds.wall));
            }
            std::fflush(stdout);
        }
        if (!full)
            std::printf("* N=%zu: direct measured on %zu targets (every %zu-th slot) against all "
                        "%zu sources, time extrapolated x%.0f; errors over those targets\n",
                        n, targets.size(), n / targets.size(), n, extrapolate);
    }
    omp_set_num_threads(saved);
    std::printf("load average at end: %s\n", load_average().c_str());
    std::printf("nodes/p and parts/p: multipole and direct terms per particle\n");
    return 0;
}

} // namespace

void register_gravity_bench(CLI::App* bench,
                            const std::function<void(const CLI::App*, std::function<int()>)>& bind) {
    static GravityBenchOptions o;
    auto* g = bench->add_subcommand("gravity", "tree gravity against direct: time and force error");
    g->add_option("--particles", o.particles, "numbers of grains")->capture_default_str();
    g->add_option("--theta", o.theta, "opening angles of the tree")->capture_default_str();
    g->add_option("--threads", o.threads, "thread counts to time (default: all)");
    g->add_option("--seed", o.seed, "seed of the random balls")->capture_default_str();
    g->add_option("--leaf", o.leaf, "largest leaf of the tree")->capture_default_str();
    g->add_option("--group", o.group, "largest target group of the tree")->capture_default_str();
    g->add_option("--direct-max", o.direct_max,
                  "largest N with a full direct evaluation; above it, a subsample of targets")
        ->capture_default_str();
    g->add_option("--direct-targets", o.direct_targets, "targets of the direct subsample")
        ->capture_default_str();
    g->add_option("--budget", o.budget,
                  "seconds of timed calls per measurement (at least one call per round)")
        ->capture_default_str();
    g->add_option("--rounds", o.rounds, "interleaved rounds of direct and tree calls")
        ->capture_default_str();
    bind(g, [] { return bench_gravity(o); });
}

} // namespace rubble
