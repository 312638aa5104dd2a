#include "pipeline/cli/bench.hpp"

#include "engine/isa.hpp"

#include "engine/analytic.hpp"
#include "engine/diagnostics.hpp"
#include "engine/gravity.hpp"
#include "engine/grains.hpp"
#include "engine/pair_loop.hpp"
#include "engine/pattern.hpp"
#include "engine/spinup.hpp"
#include "engine/random.hpp"
#include "engine/timestep.hpp"
#include "pipeline/run/run.hpp"
#include "pipeline/scene/setup.hpp"

#include <omp.h>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <ctime>
#include <fstream>
#include <memory>
#include <stdexcept>
#include <vector>

namespace rubble {

double median(std::vector<double> v) {
    if (v.empty()) return 0.0;
    std::sort(v.begin(), v.end());
    const std::size_t m = v.size() / 2;
    return v.size() % 2 ? v[m] : 0.5 * (v[m - 1] + v[m]);
}

double process_cpu_seconds() {
    timespec t{};
    clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &t);
    return double(t.tv_sec) + 1e-9 * double(t.tv_nsec);
}

std::string load_average() {
    std::ifstream f("/proc/loadavg");
    std::string line;
    std::getline(f, line);
    return line.empty() ? "unknown" : line;
}

namespace {

struct StepBenchOptions {
    std::string scene = "scenes/homogeneous_0.1.json";
    std::string packings = "packings";
    std::size_t ball = 0;
    std::uint64_t seed = 1;
    int settle = 200;
    int repeat = 200;
    std::vector<int> threads{1, 2};
    double skin = 0.0; ///< a fixed skin in mean radii; 0: the run's adaptive skin
    bool whole_list = false; ///< every pair of the list evaluated (no far part): the reference
    /// blocks of --repeat whole steps timed (the median and the least are printed): the
    /// machine's speed moves by 25 % within minutes, a single block reads whichever it got
    int step_blocks = 5;
};

double seconds_since(std::chrono::steady_clock::time_point t0) {
    return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}

/// Seconds per call: the median over `blocks` (5) blocks of `repeat` calls, of the wall
/// time and of the process CPU time, and the least block's wall time. The CPU time leaves
/// out the time other processes hold the core, but not the slow moments of this virtual
/// machine (it reads as the wall time then): the least block is the fast moments' figure.
struct CallTime {
    double wall = 0.0;
    double cpu = 0.0;
    double wall_min = 0.0;
};

template <class F> CallTime time_per_call(int repeat, F&& f, int blocks = 5) {
    std::vector<double> wall, cpu;
    for (int b = 0; b < blocks; ++b) {
        const auto t0 = std::chrono::steady_clock::now();
        const double c0 = process_cpu_seconds();
        for (int k = 0; k < repeat; ++k) f();
        cpu.push_back((process_cpu_seconds() - c0) / repeat);
        wall.push_back(seconds_since(t0) / repeat);
    }
    return {median(wall), median(cpu), *std::min_element(wall.begin(), wall.end())};
}

} // namespace

/// A lattice ball of n equal grains pressed 0.2 % into each other (about as deep as the
/// study's central contacts: every grain starts in contact with its 12 neighbours), in
/// Morton order as setup_run leaves a run's, with the scene's contact law, gravity and
/// cadence, and a run's adaptive skin.
std::unique_ptr<Simulation> lattice_ball_simulation(const Scene& sc, std::size_t n,
                                                    std::uint64_t seed) {
    ContactSettings cs = contact_settings(sc);
    cs.sigma_yy = contact_tensile_strength(sc.cohesion.shell, sc.contact.friction_angle, 0.63);
    GrainSpec spec;
    spec.count = n;
    spec.size_ratio = 1.0;
    Rng rng(seed);
    State st = lattice_ball(spec, -0.002, rng);
    st.reorder(spatial_order(st, 2.0 * packing_scales(st).mean_radius)); // as setup_run
    const ContactParams p = calibrated_contact(st, cs);
    const double dt = calibrated_time_step(st, p, cs);
    auto sim = std::make_unique<Simulation>(std::move(st), p, nullptr, dt, 0.0);
    set_run_skin(*sim, packing_scales(sim->state).mean_radius);
    sim->gravity = make_gravity(sc);
    set_gravity_cadence(*sim, sc, gravity_every(sc, sim->dt));
    return sim;
}

/// Spun near the study's failure range (0.8), so that contacts are loaded as in a run,
/// then `settle` steps. With `quench` > 0 the first half of the settle is cut into that
/// many parts, after each of which every grain is set back to the rigid spin 0.8 about the
/// origin (v = 0.8 z x x, w = 0.8 z): the ringing of the released lattice loses its
/// kinetic energy each time, and the ball settles towards rest in its frame, as a prepared
/// aggregate is; the second half runs free.
void spin_and_settle(Simulation& sim, int settle, int quench) {
    std::vector<std::uint8_t> all(sim.state.size(), 1);
    spin_up(sim.state, all, Vec3::Zero(), 0.8);
    sim.spin_frame();
    if (quench <= 0) {
        sim.advance(std::uint64_t(settle));
        return;
    }
    const std::uint64_t part = std::uint64_t(settle / 2 / quench);
    for (int q = 0; q < quench; ++q) {
        sim.advance(part);
        for (std::size_t i = 0; i < sim.state.size(); ++i) {
            sim.state.v[i].setZero();
            sim.state.w[i].setZero();
        }
        spin_up(sim.state, all, Vec3::Zero(), 0.8);
        sim.forces_valid = false; // the dashpots see the new velocities
        sim.spin_frame();
    }
    sim.advance(std::uint64_t(settle) - part * std::uint64_t(quench));
}

namespace {

/// The pair loop alone over the list's near pairs, as `Simulation::contact_forces` calls it
/// on one thread (forces straight to the grains), with the law's terms given: the scene's
/// own variant (law_terms) or every term compiled in (7: cohesion, friction, rolling,
/// with the scene's values, zero where the scene has none). The forces go to scratch
/// arrays and the spring increments are 0, so the state and its history are left as they
/// are but for the springs' turn into the current normals. Timed in alternating blocks of
/// `repeat` calls (6 of each, each variant first in every other block), so that both
/// see the same machine; medians of wall time
/// (the loop runs serially; idle OpenMP threads would add their spinning to CPU time).
struct LoopTimes {
    double scene = 0.0; ///< the scene's variant [s per call]
    double every = 0.0; ///< every term compiled in
};

LoopTimes time_pair_loop_variants(Simulation& s, int repeat) {
    PairLoopArgs a = pair_loop_args(s.state, s.neighbors);
    PackBuffer pack;
    std::vector<double> f(3 * s.state.size()), tau(3 * s.state.size());
    a.direct = true;
    a.pack = pack.get(s.state.size());
    a.f = f.data();
    a.tau = tau.data();
    const PairLoopFn loop = select_pair_loop();
    const int variants[2] = {law_terms(s.contact), 7};
    std::vector<double> t[2];
    for (int b = 0; b < 6; ++b)
        for (int u = 0; u < 2; ++u) {
            const int v = (b + u) % 2; // each variant first in every other block
            const auto t0 = std::chrono::steady_clock::now();
            for (int k = 0; k < repeat; ++k) (void)loop(a, s.contact, 0.0, variants[v]);
            t[v].push_back(seconds_since(t0) / repeat);
        }
    return {median(t[0]), median(t[1])};
}

int bench_step(const StepBenchOptions& o) {
    std::unique_ptr<Simulation> sim;
    Scene sc = load_scene(o.scene);
    if (o.ball > 0) {
        sim = lattice_ball_simulation(sc, o.ball, o.seed);
        std::printf("bench step: lattice ball of %zu equal grains pressed 0.2 %%, the scene's contact law (%s) "
                    "and gravity (%s every %d steps, %s)\n",
                    o.ball, o.scene.c_str(), sim->gravity->name().c_str(), sim->gravity_every,
                    sc.gravity.scheme.c_str());
    } else {
        PackingReport rep;
        RunSetup run = setup_run(sc, obtain_packing(sc, o.packings, rep, true));
        sim = std::move(run.sim);
        std::printf("bench step: prepared aggregate of %d grains (%s), contact terms: cohesion %s, "
                    "friction %s, rolling %s; gravity %s every %d steps, %s\n",
                    sc.particles, o.scene.c_str(), sim->contact.cohesion() ? "on" : "off",
                    sim->contact.friction() ? "on" : "off", sim->contact.rolling() ? "on" : "off",
                    sim->gravity->name().c_str(), sim->gravity_every, sc.gravity.scheme.c_str());
    }
    const double rmean = packing_scales(sim->state).mean_radius;
    if (o.skin > 0.0) { // the reference: a fixed skin
        sim->skin_max = 0.0;
        sim->neighbors.skin = o.skin * rmean;
    }
    if (o.whole_list) { // the reference: every listed pair evaluated every step
        sim->neighbors.split = false;
        sim->rebuild_neighbors();
    }
    spin_and_settle(*sim, o.settle);
    const std::size_t n = sim->state.size();
    // A pressed lattice starts with about 11 contacts a grain (12 inside); a scene without
    // the cohesion to hold it, spun to 0.8, comes apart in the settle, and what is timed is
    // a dispersing cloud, not an aggregate: say so.
    const double coordination = 2.0 * double(sim->stats.contacts) / double(n);
    if (o.ball > 0 && coordination < 6.0)
        std::printf("warning: the ball came apart in its %d settle steps (coordination %.2f, "
                    "about 11 when pressed): the scene's cohesion (%s) does not hold a lattice "
                    "pressed 0.2 %% and spun to 0.8, so these times are of a dispersing cloud, "
                    "not of an aggregate; use the prepared aggregate (no --ball) for this scene\n",
                    o.settle, coordination, sim->contact.cohesion() ? "on" : "off");
    std::printf("contacts %zu (coordination %.2f), neighbour pairs %zu (%llu near%s; skin %.3g mean radii, %s), "
                "max overlap %.3g, dt %.4g; pair loop: %s copy (RUBBLE_ISA=base for the other)\n",
                sim->stats.contacts, coordination,
                sim->neighbors.size(), static_cast<unsigned long long>(sim->neighbors.near),
                o.whole_list ? ", --whole-list" : "", sim->neighbors.skin / rmean,
                sim->skin_max > 0.0 ? "adaptive" : "fixed", sim->stats.max_overlap, sim->dt,
                pair_loop_isa());
    std::printf("pair loop alone, serial: the scene's variant (terms %d: cohesion %s, "
                "friction %s, rolling %s) against every term compiled in (its reference)\n",
                law_terms(sim->contact), sim->contact.cohesion() ? "on" : "off",
                sim->contact.friction() ? "on" : "off", sim->contact.rolling() ? "on" : "off");
    std::printf("%7s %11s %9s %10s %11s %11s %11s %12s %11s %11s %13s %11s %11s %9s\n", "threads",
                "contacts_ms", "loop_ms", "every_ms", "loop_ratio", "gravity_ms", "direct_ms",
                "grav/step_ms", "builds_ms", "builds/1e3", "step_ms", "step_min_ms", "step_cpu_ms",
                "speedup");
    double ref = 0.0;
    DirectGravity direct(kG);
    for (int t : o.threads) {
        omp_set_num_threads(t);
        Simulation& s = *sim;
        // the forces of the state as it is (the same pair loop as a step's; compute_forces()
        // would advance the springs by one increment a call, thousands before the steps)
        const CallTime tc = time_per_call(o.repeat, [&] { s.refresh_forces(); });
        const LoopTimes tl = time_pair_loop_variants(s, o.repeat);
        std::vector<Vec3> fg;
        const int rep_g = std::max(1, o.repeat / 20);
        const CallTime tg = time_per_call(rep_g, [&] { s.gravity->forces(s.state, fg); });
        // the reference of the gravity column: direct summation (skipped above 30 000 grains)
        const CallTime td = n <= 30000 ? time_per_call(std::max(1, rep_g / 4), [&] {
            direct.forces(s.state, fg);
        }) : CallTime{};
        NeighborList copy = s.neighbors;
        const CallTime tn = time_per_call(std::max(1, o.repeat / 20), [&] { copy.build(s.state); });
        s.forces_valid = false;
        const std::uint64_t b0 = s.neighbors.builds;
        // whole steps as a run takes them: runs of steps in one advance() (which fuses the
        // half kicks between steps)
        CallTime ts =
            time_per_call(1, [&] { s.advance(std::uint64_t(o.repeat)); }, o.step_blocks);
        ts.wall /= o.repeat;
        ts.cpu /= o.repeat;
        const double least = ts.wall_min / o.repeat;
        const double builds =
            1e3 * double(s.neighbors.builds - b0) / (double(o.step_blocks) * o.repeat);
        if (ref == 0.0) ref = ts.wall;
        std::printf("%7d %11.4f %9.4f %10.4f %11.3f %11.4f %11.4f %12.4f %11.4f %11.2f %13.4f "
                    "%11.4f %11.4f %9.2f\n",
                    t, 1e3 * tc.wall, 1e3 * tl.scene, 1e3 * tl.every, tl.scene / tl.every,
                    1e3 * tg.wall, 1e3 * td.wall, 1e3 * tg.wall / s.gravity_every, 1e3 * tn.wall,
                    builds, 1e3 * ts.wall, 1e3 * least, 1e3 * ts.cpu, ref / ts.wall);
    }
    if (sim->gravity_scheme == GravityScheme::Corotating)
        std::printf("corotating gravity: rms change from the held force over the last interval "
                    "of %d steps %.3g\n",
                    sim->gravity_every, sim->gravity_change);
    std::printf("contacts_ms: one contact force evaluation (list check, pair loop, preparation "
                "forces); loop_ms: the pair loop alone, the scene's variant, every_ms: with every "
                "term compiled in (the reference), loop_ratio: loop_ms / every_ms (serial, wall "
                "time, in alternating blocks); gravity_ms: one evaluation of the "
                "scene's gravity, direct_ms: of direct summation (the reference; 0 = not measured), "
                "grav/step_ms: gravity_ms over the cadence; builds_ms: one neighbour-list build, "
                "builds/1e3: builds per 1000 steps; step_ms: one whole step as a run takes it "
                "(--repeat steps in one advance(), rebuilds and gravity as they fall; the median "
                "of --step-blocks such blocks), step_min_ms: the least block (the machine's fast "
                "moments), step_cpu_ms: the median block's process CPU time; speedup: the first "
                "thread count's step over this one's (wall, medians)\n");
    return 0;
}

struct ScalingBenchOptions {
    std::string scene = "scenes/homogeneous_0.1.json";
    std::vector<std::size_t> balls{3000, 30000, 100000};
    std::uint64_t seed = 1;
    int settle = 4000;
    int rounds = 7;
    double block_steps = 600000.0; ///< grain-steps per timing block
    int threads = 1;
    bool prefetch = false; ///< time the contacts with the pair loop's hints off and on instead
    int quench = 0;        ///< velocity resets in the first half of the settle (spin_and_settle)
};

/// The contacts alone (one evaluation at the state, as bench step's contacts_ms: the
/// springs are not advanced) with the pair loop's prefetch hints (pair_loop.hpp,
/// kPrefetchFrom: the partners' records and sums, the pair data's streams) off and on: per ball and round one block of each, in alternating order,
/// in process CPU time; prints each round's on/off ratio and their medians. The hints
/// apply from kPrefetchFrom grains on; below it both blocks run the same code.
int prefetch_turns(std::vector<std::unique_ptr<Simulation>>& sims, const ScalingBenchOptions& o) {
    const std::size_t nb = sims.size();
    std::vector<std::vector<double>> ratio(nb);
    std::printf("%6s %9s %12s %12s %9s\n", "round", "grains", "off_ms", "on_ms", "on/off");
    for (int r = 0; r < o.rounds; ++r)
        for (std::size_t b = 0; b < nb; ++b) {
            Simulation& s = *sims[b];
            const std::uint64_t calls =
                std::max<std::uint64_t>(10, std::uint64_t(o.block_steps / double(s.state.size())));
            double t[2];
            for (int u = 0; u < 2; ++u) {
                const int v = (r + u) % 2; // 0: off, 1: on; each first in every other round
                s.pair_loop_hints = v == 1;
                const double c0 = process_cpu_seconds();
                for (std::uint64_t q = 0; q < calls; ++q) s.refresh_forces();
                t[v] = (process_cpu_seconds() - c0) / double(calls);
            }
            ratio[b].push_back(t[1] / t[0]);
            std::printf("%6d %9zu %12.6f %12.6f %9.4f\n", r, s.state.size(), 1e3 * t[0],
                        1e3 * t[1], t[1] / t[0]);
            std::fflush(stdout);
        }
    for (auto& s : sims) s->pair_loop_hints = true;
    std::printf("%9s %14s %12s %12s\n", "grains", "on/off(med)", "on/off(min)", "on/off(max)");
    for (std::size_t b = 0; b < nb; ++b) {
        const auto [lo, hi] = std::minmax_element(ratio[b].begin(), ratio[b].end());
        std::printf("%9zu %14.3f %12.3f %12.3f\n", sims[b]->state.size(), median(ratio[b]), *lo,
                    *hi);
    }
    std::printf("on/off: contacts with the pair loop's prefetch hints (partners, pair data streams) over "
                "without (pair_loop.hpp: from %zu grains on; below, the same code twice)\n",
                kPrefetchFrom);
    return 0;
}

/// The whole step of lattice balls of several sizes, timed in one process and in turns:
/// each round times one block of steps of every ball, so a change of the machine's speed
/// (shared machines swing by tens of per cent within minutes) falls on all sizes alike.
/// Each round's cost per grain-step is divided by the first ball's of the same round; the
/// medians of those ratios over the rounds are the figures.
int bench_scaling(const ScalingBenchOptions& o) {
    if (o.balls.empty()) throw std::invalid_argument("bench scaling: --balls is empty");
    if (o.rounds < 1) throw std::invalid_argument("bench scaling: --rounds must be at least 1");
    const Scene sc = load_scene(o.scene);
    omp_set_num_threads(o.threads);
    std::vector<std::unique_ptr<Simulation>> sims;
    std::printf("bench scaling: lattice balls pressed 0.2 %%, the scene's contact law and gravity "
                "(%s), spun to 0.8 and settled %d steps, %d thread(s), %d rounds\n",
                o.scene.c_str(), o.settle, o.threads, o.rounds);
    std::printf("%9s %9s %9s %11s %9s %12s\n", "grains", "contacts", "pairs", "dt", "K",
                "settle_s");
    for (std::size_t n : o.balls) {
        const auto t0 = std::chrono::steady_clock::now();
        sims.push_back(lattice_ball_simulation(sc, n, o.seed));
        spin_and_settle(*sims.back(), o.settle, o.quench);
        const Simulation& s = *sims.back();
        std::printf("%9zu %9zu %9zu %11.4g %9d %12.1f\n", n, s.stats.contacts, s.neighbors.size(),
                    s.dt, s.gravity_every, seconds_since(t0));
        std::fflush(stdout);
    }
    const std::size_t nb = sims.size();
    if (o.prefetch) return prefetch_turns(sims, o);
    std::vector<std::vector<double>> per_grain(nb), ratio(nb);
    for (int r = 0; r < o.rounds; ++r) {
        std::vector<double> t(nb);
        for (std::size_t b = 0; b < nb; ++b) {
            Simulation& s = *sims[b];
            // at least two gravity intervals, so that every block pays its share of
            // the evaluations
            const std::uint64_t steps = std::max<std::uint64_t>(
                {10, std::uint64_t(o.block_steps / double(s.state.size())),
                 2 * std::uint64_t(std::max(1, s.gravity_every))});
            // one thread: process CPU time (it leaves out the time other processes hold
            // the core); more: wall time (CPU time would add the threads up)
            const auto w0 = std::chrono::steady_clock::now();
            const double c0 = process_cpu_seconds();
            s.advance(steps);
            const double took =
                o.threads == 1 ? process_cpu_seconds() - c0 : seconds_since(w0);
            t[b] = took / double(steps) / double(s.state.size());
            per_grain[b].push_back(t[b]);
        }
        for (std::size_t b = 0; b < nb; ++b) ratio[b].push_back(t[b] / t[0]);
    }
    std::printf("%9s %14s %14s %12s %12s %12s %9s\n", "grains", "step_ms(med)", "us/grain(med)",
                "us/grain(min)", "ratio(med)", "ratio(min)", "ratio(max)");
    for (std::size_t b = 0; b < nb; ++b) {
        const double n = double(sims[b]->state.size());
        const double pg = median(per_grain[b]);
        std::printf("%9zu %14.4f %14.4f %12.4f %12.3f %12.3f %9.3f\n", sims[b]->state.size(),
                    1e3 * pg * n, 1e6 * pg,
                    1e6 * *std::min_element(per_grain[b].begin(), per_grain[b].end()),
                    median(ratio[b]), *std::min_element(ratio[b].begin(), ratio[b].end()),
                    *std::max_element(ratio[b].begin(), ratio[b].end()));
    }
    std::printf("step_ms, us/grain: %s of one whole step (advance(), gravity and list "
                "rebuilds as they fall), median over the rounds; ratio: cost per grain-step over the "
                "first ball's in the same round (median, least and largest over the rounds)\n",
                o.threads == 1 ? "process CPU time" : "wall time");
    return 0;
}

struct HoldEndBenchOptions {
    std::string scene = "scenes/homogeneous_0.1.json";
    std::string packings = "packings";
    int steps = 400;  ///< steps after the spin-up's start, before the timing
    int repeat = 20;  ///< calls per timing block
};

/// The cost of a hold's end (docs/model.md 9 and 9.1) against the hold it ends: the census
/// (contact components, the main body, its spin and DEEVE), the failure-pattern measures,
/// and the scene's hold of spinup.hold_steps steps, timed in the same process on one thread.
int bench_hold_end(const HoldEndBenchOptions& o) {
    omp_set_num_threads(1);
    const Scene sc = load_scene(o.scene);
    PackingReport rep;
    RunSetup run = setup_run(sc, obtain_packing(sc, o.packings, rep, true));
    Simulation& s = *run.sim;
    double total = 0.0;
    for (std::size_t i = 0; i < s.state.size(); ++i)
        if (s.state.active[i]) total += s.state.m[i];
    // as the spin-up starts: the reference, then the start spin, then some steps
    const BodyCensus start = census(s, total, run.spin.bulk_density);
    const PatternReference ref = pattern_reference(s.state, start.main);
    spin_up(s.state, start.main, start.body.com, run.spin.omega0);
    s.spin_frame();
    s.advance(std::uint64_t(o.steps));
    CallTime step = time_per_call(1, [&] { s.advance(std::uint64_t(o.steps)); });
    step.wall /= o.steps;
    step.cpu /= o.steps;
    BodyCensus c;
    const CallTime tc = time_per_call(o.repeat, [&] { c = census(s, total, run.spin.bulk_density); });
    HoldRecord r;
    const CallTime tp = time_per_call(o.repeat, [&] { measure_pattern(s.state, c, ref, total, r); });
    const double hold = step.wall * double(run.spin.hold_steps);
    const double hold_cpu = step.cpu * double(run.spin.hold_steps);
    std::printf("bench hold-end: prepared aggregate of %d grains (%s), one thread; a hold is %llu steps\n",
                sc.particles, o.scene.c_str(), static_cast<unsigned long long>(run.spin.hold_steps));
    std::printf("%12s %12s %12s %12s %14s %14s\n", "step_ms", "hold_s", "census_ms", "pattern_ms",
                "census/hold", "pattern/hold");
    std::printf("%12.4f %12.3f %12.4f %12.4f %13.4f%% %13.4f%%\n", 1e3 * step.wall, hold,
                1e3 * tc.wall, 1e3 * tp.wall, 100.0 * tc.wall / hold, 100.0 * tp.wall / hold);
    std::printf("process CPU: step %.4f ms, census %.4f ms, pattern %.4f ms; pattern/hold %.4f%%\n",
                1e3 * step.cpu, 1e3 * tc.cpu, 1e3 * tp.cpu, 100.0 * tp.cpu / hold_cpu);
    std::printf("step_ms: one whole step (the median of 5 blocks of %d steps after %d), hold_s: "
                "spinup.hold_steps of them; census_ms, pattern_ms: one census and one "
                "measure_pattern of that state (medians of 5 blocks of %d calls); the ratios: "
                "their time over the hold's, which a hold's end adds once\n",
                o.steps, o.steps, o.repeat);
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
    st->add_option("--ball", so.ball, "instead: a lattice ball of this many grains with the scene's contact law and gravity");
    st->add_option("--seed", so.seed, "seed")->capture_default_str();
    st->add_option("--settle", so.settle, "steps before timing")->capture_default_str();
    st->add_option("--repeat", so.repeat, "calls per timing block")->capture_default_str();
    st->add_option("--threads", so.threads, "thread counts to time")->capture_default_str();
    st->add_option("--skin", so.skin, "a fixed Verlet skin in mean radii (0: the run's adaptive skin)")
        ->capture_default_str()
        ->check(CLI::Range(0.0, 10.0));
    st->add_option("--step-blocks", so.step_blocks,
                   "blocks of --repeat whole steps timed (median and least printed)")
        ->capture_default_str()
        ->check(CLI::Range(1, 1000));
    st->add_flag("--whole-list", so.whole_list,
                 "evaluate every pair of the list every step, far ones too (the reference of the near/far split)");
    bind(st, [] { return bench_step(so); });

    static HoldEndBenchOptions ho;
    auto* he = b->add_subcommand("hold-end", "the cost of a hold's end measurements (census, "
                                             "failure-pattern measures) against the hold");
    he->add_option("--scene", ho.scene, "scene whose prepared aggregate is measured")->capture_default_str();
    he->add_option("--packings", ho.packings, "packing cache")->capture_default_str();
    he->add_option("--steps", ho.steps, "steps before the timing, and per timed block")
        ->capture_default_str()
        ->check(CLI::Range(1, 100000));
    he->add_option("--repeat", ho.repeat, "calls per timing block")->capture_default_str()->check(CLI::Range(1, 10000));
    bind(he, [] { return bench_hold_end(ho); });
    static ScalingBenchOptions sc;
    auto* sg = b->add_subcommand(
        "scaling", "the whole step's cost per grain against N, balls timed in turns in one process");
    sg->add_option("--scene", sc.scene, "scene whose contact law and gravity the balls take")
        ->capture_default_str();
    sg->add_option("--balls", sc.balls, "ball sizes (grains); the first is the reference")
        ->capture_default_str()
        ->check(CLI::Range(std::size_t(1), std::size_t(100000000)));
    sg->add_option("--seed", sc.seed, "seed")->capture_default_str();
    sg->add_option("--settle", sc.settle, "steps after the spin-up before timing")
        ->capture_default_str()
        ->check(CLI::Range(0, 100000000));
    sg->add_option("--rounds", sc.rounds, "rounds of timing blocks, every ball once per round")
        ->capture_default_str()
        ->check(CLI::Range(1, 100000));
    sg->add_option("--block", sc.block_steps, "grain-steps per timing block (steps = this / N, at least 10 and two gravity intervals)")
        ->capture_default_str()
        ->check(CLI::Range(1.0, 1e13));
    sg->add_option("--threads", sc.threads, "OpenMP threads")
        ->capture_default_str()
        ->check(CLI::Range(1, 1024));
    sg->add_option("--quench", sc.quench,
                   "reset every grain to the rigid spin this many times in the first half of "
                   "the settle (0: the released lattice rings on)")
        ->capture_default_str()
        ->check(CLI::Range(0, 1000));
    sg->add_flag("--prefetch", sc.prefetch,
                 "instead: the contacts alone with the pair loop's prefetch hints off and on, "
                 "in turns (their gain)");
    bind(sg, [] { return bench_scaling(sc); });
    register_gravity_bench(b, bind);
    register_accuracy_bench(b, bind);
    register_repose_bench(b, bind);
}

} // namespace rubble
