// The driver of bench/ab_pair_loop: two revisions' pair loops (ab_side.cpp, compiled once
// per side) timed in one process, in alternating blocks on the same lists, so that a slow
// minute of a shared machine falls on both. See bench/README.md.

#include "bench/ab/ab_input.hpp"
#include "engine/neighbor.hpp"
#include "engine/pair_loop.hpp"
#include "engine/simulation.hpp"
#include "engine/spinup.hpp"
#include "pipeline/cli/bench.hpp"
#include "pipeline/run/run.hpp"
#include "pipeline/scene/scene.hpp"

#include <omp.h>

#include <algorithm>
#include <cstdio>
#include <cstdlib>
#include <stdexcept>
#include <string>
#include <vector>

using namespace rubble;

namespace {

// What both sides read and write: the list's arrays, a copy of its history (in the tiles of
// HistoryColumns: both revisions must store it so; the entries of AbInput::h past the
// list's columns are null, as a revision with more columns would need another tile), one
// packed-record buffer.
struct Input {
    std::vector<double, AlignedAllocator<double, 64>> tiles;
    PackBuffer pack;
    AbInput in;
};

void prepare(Input& sd, Simulation& sim, std::vector<double>& f, std::vector<double>& tau) {
    const PairLoopArgs a = pair_loop_args(sim.state, sim.neighbors);
    AbInput& in = sd.in;
    in.x = a.x;
    in.v = a.v;
    in.w = a.w;
    in.r = a.r;
    in.n = a.n;
    in.pi = a.pi;
    in.pj = a.pj;
    in.rp = a.rp;
    in.ca = a.ca;
    in.rr = a.rr;
    in.ir = a.ir;
    in.np = a.np;
    const std::size_t np = sim.neighbors.size();
    constexpr std::size_t kTile = HistoryColumns::kTile;
    const std::size_t doubles = (np + kTile - 1) / kTile * HistoryColumns::kTileDoubles;
    sd.tiles.assign(a.h[0], a.h[0] + doubles); // a.h[0]: the start of the list's tiles
    for (int c = 0; c < AbInput::kMaxColumns; ++c)
        in.h[c] = c < HistoryColumns::kColumns ? sd.tiles.data() + std::size_t(c) * kTile
                                               : nullptr;
    in.f = f.data();
    in.tau = tau.data();
    in.pack = sd.pack.get(sim.state.size());
    in.params = &sim.contact;
    in.dt = 0.0;
    in.terms = law_terms(sim.contact);
}

void compare(const char* name, Simulation& sim, int blocks, int calls) {
    // Both sides on the same memory. With a copy each, the sides' data lay on different
    // physical pages, and at 100 000 grains the same code read 0.89-1.02 (2026-12-15, the
    // log at `git show 0bf460c:bench/RESULTS.md`). At spring dt 0 the springs only turn
    // into the current normals, but their values still move in the last bits every call, so
    // each side reads what the other left. The time does not depend on it: the law is
    // branch-free, and which pairs are closed depends on the positions only.
    std::vector<double> f(3 * sim.state.size()), tau(3 * sim.state.size());
    Input shared;
    prepare(shared, sim, f, tau);
    (void)ab_side_a(&shared.in, 1); // the first call turns the springs into the normals
    std::vector<double> ta, tb, ratio;
    for (int k = 0; k < blocks; ++k) {
        const bool a_first = k % 2 == 0; // each side first in every other block
        for (int u = 0; u < 2; ++u) {
            const bool side_a = (u == 0) == a_first;
            const double t = side_a ? ab_side_a(&shared.in, calls) : ab_side_b(&shared.in, calls);
            (side_a ? ta : tb).push_back(t);
        }
        ratio.push_back(tb.back() / ta.back());
    }
    std::printf("%-28s %9zu %10.4f %10.4f %10.4f %8.4f %8.4f\n", name, shared.in.np, median(ta) * 1e3,
                median(tb) * 1e3, median(ratio), *std::min_element(ratio.begin(), ratio.end()),
                *std::max_element(ratio.begin(), ratio.end()));
}

int number(const char* s, const char* what) {
    char* end = nullptr;
    const long v = std::strtol(s, &end, 10);
    if (!end || *end || v <= 0) throw std::invalid_argument(std::string(what) + ": must be a positive integer, got '" + s + "'");
    return int(v);
}

} // namespace

int main(int argc, char** argv) try {
    // ab_pair_loop SCENE PACKINGS BLOCKS [N ...]: the scene's prepared aggregate (none when
    // PACKINGS is "-"), then a lattice ball of each N, on one thread.
    if (argc < 4) throw std::invalid_argument("usage: ab_pair_loop SCENE PACKINGS BLOCKS [N ...]");
    omp_set_num_threads(1);
    const Scene sc = load_scene(argv[1]);
    const int blocks = number(argv[3], "BLOCKS");
    std::vector<int> balls;
    for (int k = 4; k < argc; ++k) balls.push_back(number(argv[k], "N"));
    std::printf("%-28s %9s %10s %10s %10s %8s %8s\n", "list", "pairs", "a_ms", "b_ms", "b/a", "min", "max");
    if (std::string(argv[2]) != "-") {
        PackingReport rep;
        RunSetup run = setup_run(sc, obtain_packing(sc, argv[2], rep, true));
        spin_and_settle(*run.sim, 1000);
        compare("prepared aggregate", *run.sim, blocks, 200);
    }
    for (const int n : balls) {
        auto sim = lattice_ball_simulation(sc, std::size_t(n), 1);
        spin_and_settle(*sim, 300);
        const int calls = std::max(1, int(600000 / std::max(1, n))); // about 0.2 s a block
        compare(("lattice ball " + std::to_string(n)).c_str(), *sim, blocks, calls);
    }
    std::printf("a_ms, b_ms: one pair-loop call of each side (median over the blocks); b/a: the "
                "median of the blocks' ratios, min and max over them\n");
    return 0;
} catch (const std::exception& e) {
    std::fprintf(stderr, "ab_pair_loop: %s\n", e.what());
    return 2;
}
