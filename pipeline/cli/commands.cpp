#include "pipeline/cli/commands.hpp"

#include "engine/diagnostics.hpp"
#include "pipeline/cli/bench.hpp"
#include "pipeline/study/collect.hpp"
#include "pipeline/cli/commands_slurm.hpp"
#include "pipeline/io/files.hpp"
#include "pipeline/report/report.hpp"
#include "engine/timestep.hpp"
#include "pipeline/run/run.hpp"
#include "pipeline/scene/scene.hpp"
#include "pipeline/scene/setup.hpp"
#include "pipeline/study/sweep.hpp"
#include "pipeline/study/runner.hpp"
#include "pipeline/report/table.hpp"
#include "db/database.hpp"

#include <omp.h>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <functional>
#include <filesystem>
#include <map>
#include <set>
#include <string>
#include <thread>

namespace rubble {

namespace {

std::map<const CLI::App*, std::function<int()>>& actions() {
    static std::map<const CLI::App*, std::function<int()>> a;
    return a;
}

void print_energies(const Simulation& sim) {
    const Energies e = energies(sim);
    std::printf("%8llu %9.4f %13.6e %13.6e %13.6e %14.7e %14.7e %6zu %9.2e\n",
                static_cast<unsigned long long>(sim.step_count), sim.time,
                e.kinetic_translation + e.kinetic_spin, e.elastic, e.gravitational, e.total(),
                e.angular_momentum.norm(), sim.stats.contacts, sim.stats.max_overlap);
}

struct DemoOptions {
    std::size_t particles = 400;
    std::uint64_t seed = 1;
    double cloud = 2.0;
    double time = 6.0;
    int threads = 0;
};

int demo(const DemoOptions& o) {
    if (o.threads > 0) omp_set_num_threads(o.threads);
    GrainSpec gs;
    gs.count = o.particles;
    Rng rng(o.seed);
    State s = random_cloud(gs, o.cloud, rng);
    ContactSettings cs;
    ContactParams p = calibrated_contact(s, cs);
    const double dt = calibrated_time_step(s, p, cs);
    const double skin = 0.3 * packing_scales(s).mean_radius;
    Simulation sim(std::move(s), p, std::make_unique<DirectGravity>(kG), dt, skin);
    std::printf("rubble demo: collapse of %zu grains from a cloud of radius %.2f R, direct "
                "gravity, full contact law (k_n = %.4g, gamma_n = %.4g, dt = %.4g)\n",
                o.particles, o.cloud, p.k_n, p.gamma_n, dt);
    std::printf("%8s %9s %13s %13s %13s %14s %14s %6s %9s\n", "step", "time", "kinetic",
                "elastic", "gravity", "total", "|L|", "cont", "max_ov");
    const auto t0 = std::chrono::steady_clock::now();
    const std::uint64_t nsteps = std::uint64_t(o.time / dt);
    const std::uint64_t every = std::max<std::uint64_t>(1, nsteps / 12);
    sim.refresh_forces();
    print_energies(sim);
    for (std::uint64_t k = 1; k <= nsteps; ++k) {
        sim.step();
        if (k % every == 0 || k == nsteps) print_energies(sim);
    }
    const double wall =
        std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    std::printf("steps %llu, wall %.2f s (%.3f ms/step), state digest %s\n",
                static_cast<unsigned long long>(nsteps), wall, 1e3 * wall / double(nsteps),
                hex_digest(state_digest(sim)).c_str());
    return 0;
}

} // namespace

void register_commands(CLI::App& app) {
    auto* d = app.add_subcommand("demo", "a small self-gravitating collapse; prints its energies");
    static DemoOptions demo_opts;
    d->add_option("--particles", demo_opts.particles, "number of grains")->capture_default_str();
    d->add_option("--seed", demo_opts.seed, "random seed")->capture_default_str();
    d->add_option("--cloud", demo_opts.cloud, "initial cloud radius [R]")->capture_default_str();
    d->add_option("--time", demo_opts.time, "simulated time")->capture_default_str();
    d->add_option("--threads", demo_opts.threads, "OpenMP threads (0: default)");
    actions()[d] = [] { return demo(demo_opts); };

    static std::string scene_path;
    static RunOptions run_opts;
    auto* runc = app.add_subcommand("run", "run one scene to its end (spin-up until failure)");
    runc->add_option("scene", scene_path, "scene file (JSON, docs/scene.md)")->required();
    runc->add_option("--out", run_opts.out_dir, "run directory")->required();
    runc->add_option("--packings", run_opts.packings_dir,
                  "packing cache directory (default: <out>/../packings)");
    runc->add_option("--threads", run_opts.threads, "OpenMP threads (0: default)");
    runc->add_flag("--quiet", run_opts.quiet, "no progress lines");
    runc->add_option("--checkpoint-minutes", run_opts.checkpoint_minutes,
                  "wall minutes between checkpoints (0: off)")->capture_default_str();
    runc->add_option("--checkpoint-steps", run_opts.checkpoint_steps,
                  "steps between checkpoints (0: off)")->capture_default_str();
    runc->add_option("--keep", run_opts.keep_checkpoints, "newest checkpoints kept")->capture_default_str();
    runc->add_option("--stop-at-step", run_opts.stop_at_step,
                  "checkpoint and exit with status 75 at this step (testing)");
    actions()[runc] = [] { return run_scene(load_scene(scene_path), run_opts).exit_code; };

    static std::string prep_scene;
    static std::string prep_dir = "packings";
    static int prep_threads = 0;
    auto* pr = app.add_subcommand("prepare", "prepare (or find cached) the packing of a scene");
    pr->add_option("scene", prep_scene, "scene file")->required();
    pr->add_option("--packings", prep_dir, "packing cache directory")->capture_default_str();
    pr->add_option("--threads", prep_threads, "OpenMP threads (0: default)");
    actions()[pr] = [] {
        if (prep_threads > 0) omp_set_num_threads(prep_threads);
        PackingReport rep;
        const Scene sc = load_scene(prep_scene);
        State s = obtain_packing(sc, prep_dir, rep, false);
        std::printf("packing %s: N %zu, filling fraction %.4f (centres within 0.8 R), wall "
                    "stopped at %.4f, dynamical radius %.4f (scaled to 1), outer radius %.4f "
                    "(filling %.4f), ellipticity %.5f, max overlap %.4g\n",
                    packing_key(sc).c_str(), s.size(), rep.filling_fraction, rep.wall_radius,
                    rep.dynamical_radius, rep.outer_radius, rep.filling_fraction_outer,
                    rep.ellipticity, rep.max_overlap);
        return 0;
    };

    auto* sc = app.add_subcommand("scene", "scene files");
    sc->require_subcommand(1);
    auto* schema = sc->add_subcommand("schema", "print every scene key as Markdown");
    actions()[schema] = [] {
        std::printf("%s", scene_schema_markdown().c_str());
        return 0;
    };
    static std::string resolve_path;
    auto* resolve = sc->add_subcommand("resolve", "print the resolved scene and its run id");
    resolve->add_option("scene", resolve_path, "scene file")->required();
    actions()[resolve] = [] {
        const Scene s = load_scene(resolve_path);
        std::printf("%s\nrun_id %s\npacking_key %s\n", to_json(s).dump(2).c_str(),
                    run_id(s).c_str(), packing_key(s).c_str());
        return 0;
    };

    auto* sw = app.add_subcommand("sweep", "parameter sweeps (docs/sweep.md)");
    sw->require_subcommand(1);
    static std::vector<std::string> plan_specs;
    static int plan_jobs = 0;
    static bool plan_brief = false;
    auto* plan = sw->add_subcommand("plan", "print the expanded runs of sweep specs and their "
                                            "projected cost; runs nothing");
    plan->add_option("spec", plan_specs, "sweep spec files")->required();
    plan->add_option("--jobs", plan_jobs, "workers the projected wall time assumes (0: the cores)");
    plan->add_flag("--brief", plan_brief, "the counts and the projected cost only, not every run");
    actions()[plan] = [] {
        const int jobs = plan_jobs > 0 ? plan_jobs : std::max(1, static_cast<int>(std::thread::hardware_concurrency()));
        std::set<std::string> distinct, packings;
        std::map<std::string, double> time_steps;
        double run_seconds = 0.0, packing_seconds = 0.0;
        for (const auto& path : plan_specs) {
            const SweepPlan p = load_sweep(path);
            std::printf("sweep %s: %zu runs: %zu points x %zu replicate%s (seeds", p.name.c_str(),
                        p.runs.size(), p.points, p.seeds.size(), p.seeds.size() == 1 ? "" : "s");
            for (const auto seed : p.seeds) std::printf(" %llu", static_cast<unsigned long long>(seed));
            std::printf(")\n");
            for (const auto& r : p.runs) {
                // the time step depends on the grains and the contact settings alone: one
                // cloud per packing and contact law, not one per run
                const nlohmann::json sj = to_json(r.scene);
                const std::string dt_key =
                    packing_key(r.scene) + sj["contact"].dump() + sj["time"].dump();
                if (!time_steps.count(dt_key)) time_steps[dt_key] = run_time_step(r.scene);
                const RunCost c = projected_cost(r.scene, time_steps[dt_key]);
                if (!plan_brief)
                    std::printf("  %s  N %d  seed %-3llu core_radius %-5g shell %-6g interface %-6g "
                            "core %-6g start %-7.4g ~%4.0f holds ~%6.0f s  %s\n",
                            r.run_id.c_str(), r.scene.particles,
                            static_cast<unsigned long long>(r.scene.seed), r.scene.core_radius,
                            r.scene.cohesion.shell, r.scene.cohesion.interface, r.scene.cohesion.core,
                            start_spin(r.scene), c.holds, c.run_seconds, point_text(r.point).c_str());
                if (distinct.insert(r.run_id).second) run_seconds += c.run_seconds;
                if (packings.insert(packing_key(r.scene)).second) packing_seconds += c.packing_seconds;
            }
        }
        if (plan_specs.size() > 1) std::printf("distinct runs: %zu\n", distinct.size());
        const double total = run_seconds + packing_seconds;
        std::printf("projected cost: %.1f core-hours (%zu runs, %zu packings), about %s on %d "
                    "job%s of one thread (a projection: the critical spin taken as the "
                    "Drucker-Prager spin, %.0f ns per grain-step as measured here)\n",
                    total / 3600.0, distinct.size(), packings.size(),
                    format_hms(total / jobs).c_str(), jobs, jobs == 1 ? "" : "s",
                    kGrainStepSeconds * 1e9);
        return 0;
    };

    static RunnerOptions ro;
    auto* srun = sw->add_subcommand(
        "run", "run every unfinished run of one or more sweeps, as one queue; resumable");
    srun->add_option("spec", ro.spec_paths,
                     "sweep spec files (several: one queue, in the order given)")->required();
    srun->add_option("--db", ro.db_path, "results database (SQLite)")->required();
    srun->add_option("--jobs", ro.jobs, "worker processes at once")->capture_default_str();
    srun->add_option("--runs-dir", ro.runs_dir, "run directories (default: <db dir>/runs)");
    srun->add_option("--threads", ro.threads, "threads per worker (0: cores / jobs)");
    srun->add_option("--lease", ro.lease_seconds, "lease of a claimed run [s]")->capture_default_str();
    srun->add_option("--max-attempts", ro.max_attempts, "tries of a failing run")->capture_default_str();
    srun->add_flag("--quiet", ro.quiet, "no progress lines");
    srun->add_flag("--replace", ro.replace,
                   "a sweep recorded with another spec takes this one (done runs it still lists "
                   "are kept: adding replicates reuses the runs already done)");
    actions()[srun] = [] {
        ro.rubble_binary = std::filesystem::canonical("/proc/self/exe").string();
        return run_sweep(ro);
    };

    static std::string status_db, status_sweep;
    auto* sst = sw->add_subcommand("status", "where the sweeps of a database stand");
    sst->add_option("--db", status_db, "results database")->required();
    sst->add_option("--sweep", status_sweep, "one sweep (default: all)");
    actions()[sst] = [] {
        // Reads only (issue 31, item 11): a writer holding the lock neither blocks nor fails
        // it. Results that batch tasks left in run directories are counted, not recorded:
        // `sweep collect` records them.
        if (!std::filesystem::exists(status_db))
            throw std::invalid_argument("--db: no database at " + status_db);
        const Database db(status_db, Database::ReadOnly{});
        if (!status_sweep.empty() && !db.sweep_spec(status_sweep))
            throw std::invalid_argument("--sweep: no sweep '" + status_sweep + "' in " + status_db);
        std::vector<std::string> names = status_sweep.empty() ? db.sweeps() : std::vector<std::string>{status_sweep};
        int uncollected = 0;
        for (const auto& n : names) {
            const SweepStatus s = db.sweep_status(n);
            std::printf("sweep %s: %zu runs: done %d, running %d, failed %d, pending %d\n", n.c_str(),
                        s.runs.size(), s.done, s.running, s.failed, s.pending);
            std::printf("%s", batch_jobs_text(db, n).c_str());
            for (const auto& r : s.runs) {
                const bool left = r.status != "done" &&
                                  (std::filesystem::exists(r.run_dir + "/result.json") ||
                                   std::filesystem::exists(r.run_dir + "/" + kTaskFailureFile));
                uncollected += left;
                std::printf("  %s  %-8s attempts %d%s%s%s\n", r.run_id.c_str(), r.status.c_str(), r.attempts,
                            r.lease_holder.empty() ? "" : ("  lease " + r.lease_holder).c_str(),
                            left ? "  (finished in its directory, not collected)" : "",
                            r.error.empty() ? "" : ("  error: " + r.error.substr(0, r.error.find('\n'))).c_str());
            }
        }
        if (names.empty()) std::printf("no sweeps in %s\n", status_db.c_str());
        if (uncollected > 0)
            std::printf("%d run(s) finished in their directories but not collected: rubble sweep "
                        "collect --db %s\n", uncollected, status_db.c_str());
        return 0;
    };

    static std::string q_db, q_sweep, q_sql, q_format = "table";
    static bool q_stats = false, q_patterns = false;
    auto* q = app.add_subcommand("query", "query the results database (default: critical spins)");
    q->add_option("--db", q_db, "results database")->required();
    q->add_option("--sweep", q_sweep, "sweep whose critical-spin table to print");
    q->add_flag("--stats", q_stats,
                "the statistics of each point over its replicates (critical_spin_stats) "
                "instead of one row per run");
    q->add_flag("--patterns", q_patterns,
                "each run's failure pattern: its labels (at the end, the critical and the "
                "failure hold) and the pattern measures of its last hold (failure_patterns)");
    q->add_option("--sql", q_sql,
                  "a read-only SQL statement instead (stopped after 60 s; values up to 16 MB, "
                  "results up to a million rows)");
    q->add_option("--format", q_format, "table, csv or json")->capture_default_str();
    actions()[q] = [] {
        if (!std::filesystem::exists(q_db)) throw std::invalid_argument("--db: no database at " + q_db);
        if (!q_sql.empty() && q_stats) throw std::invalid_argument("--stats: not with --sql");
        if (!q_sql.empty() && q_patterns) throw std::invalid_argument("--patterns: not with --sql");
        if (q_stats && q_patterns) throw std::invalid_argument("--patterns: not with --stats");
        const Database db(q_db, Database::ReadOnly{});
        QueryResult res;
        if (!q_sql.empty()) {
            res = db.query(q_sql);
        } else {
            std::string sweep = q_sweep;
            if (sweep.empty()) {
                const auto all = db.sweeps();
                if (all.size() != 1)
                    throw std::invalid_argument("--sweep: the database holds " + std::to_string(all.size()) +
                                                " sweeps; name one");
                sweep = all.front();
            }
            if (!q_sweep.empty()) {
                const auto all = db.sweeps();
                if (std::find(all.begin(), all.end(), sweep) == all.end())
                    throw std::invalid_argument("--sweep: no sweep '" + sweep + "' in " + q_db);
            }
            res = q_stats      ? db.critical_spin_stats(sweep)
                  : q_patterns ? db.failure_patterns(sweep)
                               : db.critical_spins(sweep);
        }
        std::printf("%s", format_result(res, q_format).c_str());
        return 0;
    };

    register_slurm_commands(sw, [](const CLI::App* sub, std::function<int()> f) {
        actions()[sub] = std::move(f);
    });

    register_bench_commands(app, [](const CLI::App* sub, std::function<int()> f) {
        actions()[sub] = std::move(f);
    });
    register_report_commands(app, [](const CLI::App* sub, std::function<int()> f) {
        actions()[sub] = std::move(f);
    });
}

int run_selected(const CLI::App& app) {
    for (const CLI::App* sub : app.get_subcommands()) {
        const CLI::App* leaf = sub;
        while (!leaf->get_subcommands().empty()) leaf = leaf->get_subcommands().front();
        auto it = actions().find(leaf);
        if (it != actions().end()) return it->second();
    }
    std::printf("%s", app.help().c_str());
    return 2;
}

} // namespace rubble
