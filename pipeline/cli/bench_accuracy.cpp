// `rubble bench accuracy`: the work-precision benchmark of docs/model.md section 10. A reduced
// aggregate is spun up to failure with a converged reference setting and with runs that
// move one knob at a time from rubble's defaults; for each, the cost (wall and CPU time,
// steps) and the error of the critical spin and of the ellipticity at critical spin
// against the reference. Every case runs in its own `rubble bench accuracy --worker`
// process (one thread), up to --jobs at a time; finished cases are kept in the work
// directory, so an interrupted benchmark resumes where it stopped.
#include "pipeline/cli/bench.hpp"

#include "engine/measure.hpp"
#include "engine/spinup.hpp"
#include "pipeline/io/files.hpp"
#include "pipeline/run/run.hpp"
#include "pipeline/scene/scene.hpp"

#include <nlohmann/json.hpp>
#include <omp.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <ctime>
#include <filesystem>
#include <map>
#include <set>
#include <sstream>
#include <string>
#include <sys/wait.h>
#include <unistd.h>
#include <vector>

namespace rubble {

namespace {

struct AccuracyOptions {
    std::string work = "out/bench-accuracy";  ///< case files, results, table, CSV
    std::string packings;                     ///< packing cache; empty = <work>/packings
    int particles = 300;                      ///< N of the reduced aggregate
    double omega0 = 0.9;                      ///< spin-up start of every case but the omega0 scan
    double cohesion = 0.1;                    ///< homogeneous cohesive strength
    int jobs = 1;                             ///< worker processes at once
    std::vector<std::string> only;            ///< run only these cases (plus the reference)
    bool check3000 = false;                   ///< also the N = 3000 pair (defaults, accurate)
    bool list = false;                        ///< print the cases and stop
    std::string plot = "bench/accuracy_plot.py"; ///< plot script ("" = no plot)
    std::string png;                          ///< plot file; empty = <work>/accuracy.png
    std::string worker;                       ///< internal: run this case file
};

/// One run of the benchmark: a scene and the packing it starts from.
struct Case {
    std::string name;     ///< file name and table row
    std::string knob;     ///< which knob moved ("reference", "default", a scene key)
    std::string value;    ///< its value, as printed
    nlohmann::json patch; ///< merged into the base scene
    std::string group = "reduced"; ///< "reduced" or "n3000": the reference it is compared with
};

std::string fmt(double v, int prec = 6) {
    std::ostringstream o;
    o.precision(prec);
    o << v;
    return o.str();
}

/// The reference's numerical knobs, each at the accurate end of its scan at once; the
/// protocol (T_hold) is the study's unless hold_time says otherwise.
nlohmann::json reference_patch(double omega0, double hold_time) {
    return {{"time", {{"steps_per_contact", 60}}},
            {"contact", {{"overlap", 0.0005}}},
            {"gravity", {{"method", "direct"}, {"every", 1}}},
            {"spinup", {{"hold_time", hold_time}, {"omega0", omega0}}}};
}

std::vector<Case> make_cases(const AccuracyOptions& o) {
    std::vector<Case> c;
    // The reference: converged numerics, the study's protocol (T_hold 1.95).
    c.push_back({"reference_1.95", "reference", "-", reference_patch(o.omega0, 1.95)});
    // The same numerics with a slower spin-up (T_hold 3.9): the protocol's own effect.
    c.push_back({"reference", "reference (slow spin-up)", "hold 3.9", reference_patch(o.omega0, 3.9)});
    c.push_back({"default", "default", "-", nlohmann::json::object()});
    // The impulse scheme at its own defaults (kicks a third of a contact apart, K = 10).
    c.push_back({"impulse", "gravity.scheme", "impulse", {{"gravity", {{"scheme", "impulse"}}}}});
    for (double v : {10.0, 15.0, 20.0, 45.0, 60.0})
        c.push_back({"spc_" + fmt(v), "time.steps_per_contact", fmt(v),
                     {{"time", {{"steps_per_contact", v}}}}});
    for (double v : {0.00025, 0.0005, 0.001, 0.005, 0.01})
        c.push_back({"overlap_" + fmt(v), "contact.overlap", fmt(v), {{"contact", {{"overlap", v}}}}});
    for (double v : {0.5, 0.8})
        c.push_back({"tree_" + fmt(v), "gravity.theta (tree)", fmt(v),
                     {{"gravity", {{"method", "tree"}, {"theta", v}}}}});
    c.push_back({"gevery_1", "gravity.every", "1", {{"gravity", {{"every", 1}}}}});
    // Direct summation at the defaults' other numerics: every step (plain leapfrog), and the
    // default corotating cadence; they separate the tree's share from the cadence's.
    c.push_back({"direct_every_1", "gravity.method direct, every step", "1",
                 {{"gravity", {{"method", "direct"}, {"every", 1}, {"scheme", "impulse"}}}}});
    c.push_back({"direct_corot", "gravity.method direct, corotating", "tolerance",
                 {{"gravity", {{"method", "direct"}}}}});
    // Kicks this many contact durations apart (accuracy out of the way). The benchmark of
    // bench/RESULTS.md ran the same cadences as gravity.interval 0.003, 0.01, 0.03, 0.1
    // (K = 10, 35, 106, 356 at N = 300): kick_limit 1/3 is K = 10, the default.
    for (double v : {1.0 / 3.0, 1.0, 3.0, 10.0})
        c.push_back({"gkick_" + fmt(v), "gravity.kick_limit (impulse)", fmt(v),
                     {{"gravity", {{"scheme", "impulse"}, {"kick_limit", v}, {"accuracy", 0.01}}}}});
    // The corotating scheme: the last evaluation held every step, turned with the body's
    // spin, at fixed K (no kicks to excite the contacts).
    for (int k : {10, 30, 100, 300, 1000})
        c.push_back({"corot_" + std::to_string(k), "gravity.every (corotating)", std::to_string(k),
                     {{"gravity", {{"scheme", "corotating"}, {"every", k}}}}});
    // ... and with the interval set by gravity.tolerance (up to gravity.max_interval 0.1).
    for (double v : {1e-4, 3e-4, 1e-3})
        c.push_back({"corot_tol_" + fmt(v), "gravity.tolerance (corotating)", fmt(v),
                     {{"gravity", {{"scheme", "corotating"}, {"tolerance", v}}}}});
    for (double v : {0.0, 0.5, 0.8, 1.0})
        c.push_back({"omega0_" + fmt(v), "spinup.omega0", fmt(v), {{"spinup", {{"omega0", v}}}}});
    for (double v : {0.5, 1.0, 3.9})
        c.push_back({"hold_" + fmt(v), "spinup.hold_time", fmt(v), {{"spinup", {{"hold_time", v}}}}});
    // Two knobs at once, where single knobs interact (gravity cadence and stiffness).
    // (kick_limit scales with the contact duration, so the stiffer run kicks more often)
    c.push_back({"combo_default_ov0.0005", "combination", "default cadence + overlap 0.0005",
                 {{"contact", {{"overlap", 0.0005}}}}});
    c.push_back({"combo_g1_ov0.0005", "combination", "every 1 + overlap 0.0005",
                 {{"gravity", {{"every", 1}}}, {"contact", {{"overlap", 0.0005}}}}});
    // Not a knob: other packings of the same scene (the seed), for the scale of the
    // aggregate-to-aggregate scatter the numerical errors compare with.
    for (int seed : {2, 3})
        c.push_back({"seed_" + std::to_string(seed), "seed (packing)", std::to_string(seed),
                     {{"seed", seed}}});
    // Not a knob either: the defaults with T_hold moved by 0.03 % (dt moves with it, the
    // steps per hold stay): a change far too small to matter numerically or physically,
    // so the difference from `default` is the noise floor of the critical spin on one
    // packing (the creep to failure is chaotic: any perturbation gives another trajectory).
    for (double v : {1.9485, 1.949, 1.9495, 1.9505, 1.951, 1.9515})
        c.push_back({"jitter_" + fmt(v), "noise floor", fmt(v), {{"spinup", {{"hold_time", v}}}}});
    // The reference's own noise floor: the reference with T_hold moved like the jitters.
    for (double v : {1.9495, 1.9505})
        c.push_back({"refjitter_" + fmt(v), "noise floor (reference)", fmt(v),
                     reference_patch(o.omega0, v)});
    if (o.check3000) {
        // The study's size: the defaults against the reduced study's most accurate
        // affordable setting (stiffer contacts, more steps per contact, gravity every step).
        Case d{"n3000_default", "default", "-", nlohmann::json::object(), "n3000"};
        Case a{"n3000_accurate", "reference", "-",
               {{"time", {{"steps_per_contact", 45}}}, {"gravity", {{"every", 1}}}}, "n3000"};
        c.push_back(a);
        c.push_back(d);
    }
    return c;
}

/// Base scene of a group: rubble's defaults, the group's N, homogeneous cohesion, omega0.
nlohmann::json base_scene(const AccuracyOptions& o, const std::string& group) {
    nlohmann::json j = to_json(Scene{});
    j["particles"] = group == "n3000" ? 3000 : o.particles;
    j["cohesion"] = {{"shell", o.cohesion}, {"interface", o.cohesion}, {"core", o.cohesion}};
    j["spinup"]["omega0"] = o.omega0;
    return j;
}

/// Runs one case file in this process on one thread; writes its result file.
int run_worker(const std::string& case_path) {
    omp_set_num_threads(1);
    const nlohmann::json c = nlohmann::json::parse(read_file(case_path));
    const std::string out = case_path.substr(0, case_path.size() - std::string(".case.json").size()) +
                            ".result.json";
    if (std::filesystem::exists(out)) { // another benchmark process ran it meanwhile
        const nlohmann::json old = nlohmann::json::parse(read_file(out));
        if (old.at("scene") == c.at("scene") && old.at("packing_scene") == c.at("packing_scene")) {
            std::printf("%-18s already done\n", c.at("name").get<std::string>().c_str());
            return 0;
        }
    }
    const Scene s = parse_scene(c.at("scene"));
    const Scene ps = parse_scene(c.at("packing_scene"));
    PackingReport rep;
    const State packing = obtain_packing(ps, c.at("packings").get<std::string>(), rep, true);
    const auto t0 = std::chrono::steady_clock::now();
    const double c0 = process_cpu_seconds();
    RunSetup run = setup_run(s, packing);
    SpinUpState st;
    const std::string error = spin_to_end(*run.sim, run.spin, st);
    const double wall = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    const double cpu = process_cpu_seconds() - c0;
    const CriticalSpin cs = analyze_holds(st.holds, run.spin.failure, st.start_mass_fraction);
    nlohmann::json r = c;
    r["status"] = error.empty() ? "completed" : "error";
    if (!error.empty()) r["error"] = error;
    r.update(critical_spin_json(cs));
    r["holds"] = st.holds.size();
    r["steps"] = run.sim->step_count;
    r["wall_seconds"] = wall;
    r["cpu_seconds"] = cpu;
    r["dt"] = run.sim->dt;
    r["k_n"] = run.sim->contact.k_n;
    r["gravity_every"] = run.sim->gravity_every;
    r["hold_steps"] = run.spin.hold_steps;
    r["packing_key"] = packing_key(ps);
    std::vector<double> imposed, measured, eps;
    for (const HoldRecord& h : st.holds) {
        imposed.push_back(h.imposed_spin);
        measured.push_back(h.measured_spin);
        eps.push_back(h.eps);
    }
    r["series"] = {{"imposed_spin", imposed}, {"measured_spin", measured}, {"eps", eps}};
    const bool finite = std::isfinite(cs.critical_spin) && std::isfinite(cs.eps_at_critical);
    if (!finite) r["status"] = "non-finite result";
    // A run that fails in its first hold started above its critical spin: its peak is only
    // the spin of what was left, not a critical spin.
    if (finite && error.empty() && failed_in_first_hold(cs))
        r["status"] = "failed in its first hold";
    write_file_atomic(out, r.dump(1) + "\n");
    std::printf("%-18s %s: critical spin %.5f at hold %d, eps %.4f, failure hold %d, %llu steps, "
                "wall %.1f s, cpu %.1f s%s%s\n",
                c.at("name").get<std::string>().c_str(), r["status"].get<std::string>().c_str(),
                cs.critical_spin, cs.critical_hold, cs.eps_at_critical, cs.failure_hold,
                static_cast<unsigned long long>(run.sim->step_count), wall, cpu,
                error.empty() ? "" : "; ", error.c_str());
    std::fflush(stdout);
    return finite ? 0 : 1;
}

/// Starts `self bench accuracy --worker case_path`; returns the child's pid.
pid_t spawn_worker(const std::string& self, const std::string& case_path) {
    const pid_t pid = ::fork();
    if (pid < 0) throw std::runtime_error("bench accuracy: fork failed");
    if (pid == 0) {
        const char* argv[] = {self.c_str(), "bench", "accuracy", "--worker", case_path.c_str(), nullptr};
        ::execv(self.c_str(), const_cast<char* const*>(argv));
        std::perror("bench accuracy: execv");
        ::_exit(127);
    }
    return pid;
}

/// Row of the table: a finished case against its group's reference.
struct Row {
    nlohmann::json r;
    double err_spin = NAN, err_rel = NAN, err_domega = NAN, err_eps = NAN, speedup = NAN;
    bool pareto = false;
};

int bench_accuracy(const AccuracyOptions& o) {
    if (!o.worker.empty()) return run_worker(o.worker);
    const std::string work = std::filesystem::absolute(o.work).string();
    const std::string packings =
        o.packings.empty() ? work + "/packings" : std::filesystem::absolute(o.packings).string();
    make_dirs(work + "/cases");
    std::vector<Case> cases = make_cases(o);
    std::printf("bench accuracy: homogeneous aggregate of cohesion %g, N = %d (and N = 3000: %s), "
                "spin-up from %g unless the case moves omega0; %zu cases, %d jobs; work %s\n",
                o.cohesion, o.particles, o.check3000 ? "yes" : "no", o.omega0, cases.size(), o.jobs,
                work.c_str());
    std::printf("load average at start: %s\n", load_average().c_str());
    // Write the case files; prepare each group's packing here, once, before the workers.
    std::vector<std::string> pending;
    std::map<std::string, double> cost;
    std::set<std::string> prepared; // packing keys already obtained
    for (const Case& c : cases) {
        nlohmann::json base = base_scene(o, c.group);
        if (c.patch.contains("seed")) base["seed"] = c.patch["seed"];
        // the packing: the defaults' for every knob (see bench/README.md)
        const Scene ps = parse_scene(base);
        nlohmann::json sj = base;
        sj.merge_patch(c.patch);
        const Scene s = parse_scene(sj);
        nlohmann::json cf = {{"name", c.name}, {"knob", c.knob}, {"value", c.value},
                             {"group", c.group}, {"scene", to_json(s)},
                             {"packing_scene", to_json(ps)}, {"packings", packings}};
        const std::string path = work + "/cases/" + c.name + ".case.json";
        const std::string res = work + "/cases/" + c.name + ".result.json";
        if (std::filesystem::exists(res)) {
            const nlohmann::json old = nlohmann::json::parse(read_file(res));
            if (old.at("scene") == cf.at("scene") && old.at("packing_scene") == cf.at("packing_scene"))
                continue; // done before, same case
        }
        if (!o.only.empty() && std::find(o.only.begin(), o.only.end(), c.name) == o.only.end())
            continue; // not asked for; its result, if any, is still in the table
        if (o.list) {
            std::printf("  %-18s %s\n", c.name.c_str(), c.patch.dump().c_str());
            continue;
        }
        write_file_atomic(path, cf.dump(1) + "\n");
        // a rough cost, for the order: steps ~ holds x T_hold x spc / overlap^0.6
        const double holds = std::max(1.0, (1.25 - start_spin(s)) / s.spinup.d_omega);
        const double grav = s.gravity.every == 1 ? 2.5 : 1.0;
        pending.push_back(path);
        cost[path] = holds * s.spinup.hold_time * s.time.steps_per_contact *
                     std::pow(s.contact.overlap, -0.6) * grav * double(s.particles);
        if (prepared.insert(packing_key(ps)).second) {
            PackingReport rep;
            obtain_packing(ps, packings, rep, false);
        }
    }
    if (o.list) return 0;
    // Most expensive first (the reference), so the last job does not run alone for long.
    std::stable_sort(pending.begin(), pending.end(),
                     [&](const std::string& a, const std::string& b) { return cost[a] > cost[b]; });
    const std::string self = std::filesystem::read_symlink("/proc/self/exe").string();
    std::map<pid_t, std::string> running;
    std::size_t next = 0;
    int failures = 0;
    while (next < pending.size() || !running.empty()) {
        while (next < pending.size() && int(running.size()) < std::max(1, o.jobs)) {
            running[spawn_worker(self, pending[next])] = pending[next];
            ++next;
        }
        int status = 0;
        const pid_t pid = ::wait(&status);
        if (pid < 0) break;
        auto it = running.find(pid);
        if (it == running.end()) continue;
        if (!WIFEXITED(status) || WEXITSTATUS(status) != 0) {
            std::fprintf(stderr, "bench accuracy: worker for %s ended with status %d\n",
                         it->second.c_str(), status);
            ++failures;
        }
        running.erase(it);
    }
    std::printf("load average at end: %s\n", load_average().c_str());

    // The table: every case with a result, against its group's reference.
    std::vector<Row> rows;
    std::map<std::string, nlohmann::json> refs;
    for (const Case& c : cases) {
        const std::string res = work + "/cases/" + c.name + ".result.json";
        if (!std::filesystem::exists(res)) continue;
        Row row;
        row.r = nlohmann::json::parse(read_file(res));
        // labels from the case list (the result file keeps those it was run under)
        row.r["name"] = c.name;
        row.r["knob"] = c.knob;
        row.r["value"] = c.value;
        if (c.knob == "reference") refs[c.group] = row.r;
        rows.push_back(row);
    }
    const double d_omega = Scene{}.spinup.d_omega;
    for (Row& row : rows) {
        const auto it = refs.find(row.r.at("group").get<std::string>());
        if (it == refs.end() || row.r.at("status") != "completed") continue;
        const nlohmann::json& ref = it->second;
        const double w = row.r.at("critical_spin").get<double>();
        const double wr = ref.at("critical_spin").get<double>();
        row.err_spin = w - wr;
        row.err_rel = (w - wr) / wr;
        row.err_domega = (w - wr) / d_omega;
        row.err_eps = row.r.at("eps_at_critical").get<double>() - ref.at("eps_at_critical").get<double>();
        row.speedup = ref.at("cpu_seconds").get<double>() / row.r.at("cpu_seconds").get<double>();
    }
    // Pareto front (reduced group): no other case both cheaper (CPU) and more accurate.
    for (Row& a : rows) {
        if (!std::isfinite(a.err_spin) || a.r.at("group") != "reduced" ||
            a.r.at("knob") == "seed (packing)" || a.r.at("knob").get<std::string>().starts_with("noise floor"))
            continue;
        a.pareto = true;
        for (const Row& b : rows) {
            if (&a == &b || !std::isfinite(b.err_spin) || b.r.at("group") != "reduced" ||
                b.r.at("knob") == "seed (packing)" ||
                b.r.at("knob").get<std::string>().starts_with("noise floor"))
                continue;
            const double ta = a.r.at("cpu_seconds"), tb = b.r.at("cpu_seconds");
            const double ea = std::abs(a.err_spin), eb = std::abs(b.err_spin);
            if (tb <= ta && eb <= ea && (tb < ta || eb < ea)) a.pareto = false;
        }
    }
    std::ostringstream md, csv;
    md << "| case | knob | value | N | steps | dt | K | wall s | cpu s | speed-up | critical spin | "
          "error | error [d_omega] | crit. hold | fail hold | eps | eps error | Pareto |\n"
          "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|\n";
    csv << "case,knob,value,group,particles,status,steps,dt,gravity_every,wall_seconds,cpu_seconds,"
           "speedup,critical_spin,error,error_rel,error_domega,critical_hold,failure_hold,eps,"
           "eps_error,pareto\n";
    for (const Row& row : rows) {
        const nlohmann::json& r = row.r;
        const bool ok = r.at("status") == "completed";
        const int n = r.at("scene").at("particles");
        auto num = [&](double v, int prec) { return std::isfinite(v) ? fmt(v, prec) : std::string("-"); };
        md << "| " << r.at("name").get<std::string>() << " | " << r.at("knob").get<std::string>()
           << " | " << r.at("value").get<std::string>() << " | " << n << " | "
           << r.at("steps").get<std::uint64_t>() << " | " << fmt(r.at("dt"), 4) << " | "
           << r.at("gravity_every").get<int>() << " | " << fmt(r.at("wall_seconds"), 4) << " | "
           << fmt(r.at("cpu_seconds"), 4) << " | " << num(row.speedup, 3) << " | "
           << (ok ? fmt(r.at("critical_spin"), 6) : r.at("status").get<std::string>()) << " | "
           << (std::isfinite(row.err_rel) ? fmt(100.0 * row.err_rel, 3) + " %" : "-") << " | "
           << num(row.err_domega, 3) << " | " << r.at("critical_hold").get<int>() << " | "
           << r.at("failure_hold").get<int>() << " | " << fmt(r.at("eps_at_critical"), 4) << " | "
           << num(row.err_eps, 3) << " | " << (row.pareto ? "yes" : "") << " |\n";
        csv << r.at("name").get<std::string>() << ',' << r.at("knob").get<std::string>() << ','
            << r.at("value").get<std::string>() << ',' << r.at("group").get<std::string>() << ','
            << n << ',' << r.at("status").get<std::string>() << ','
            << r.at("steps").get<std::uint64_t>() << ',' << fmt(r.at("dt"), 8) << ','
            << r.at("gravity_every").get<int>() << ',' << fmt(r.at("wall_seconds"), 6) << ','
            << fmt(r.at("cpu_seconds"), 6) << ',' << num(row.speedup, 6) << ','
            << fmt(r.at("critical_spin"), 10) << ',' << num(row.err_spin, 8) << ','
            << num(row.err_rel, 8) << ',' << num(row.err_domega, 6) << ','
            << r.at("critical_hold").get<int>() << ',' << r.at("failure_hold").get<int>() << ','
            << fmt(r.at("eps_at_critical"), 8) << ',' << num(row.err_eps, 8) << ','
            << (row.pareto ? 1 : 0) << '\n';
    }
    // The noise floor: spread of the critical spin over the default and its jittered copies;
    // and the same for the reference, whose mean is then what the default's mean is
    // compared with (single runs differ by the noise).
    auto spins_of = [&](const std::string& a, const std::string& b) {
        std::vector<double> v;
        for (const Row& row : rows)
            if (row.r.at("status") == "completed" && row.r.at("group") == "reduced" &&
                (row.r.at("knob") == a || row.r.at("knob") == b))
                v.push_back(row.r.at("critical_spin").get<double>());
        return v;
    };
    auto mean_sd = [](const std::vector<double>& v) {
        double mean = 0.0, var = 0.0;
        for (double w : v) mean += w;
        mean /= double(v.size());
        for (double w : v) var += (w - mean) * (w - mean);
        return std::pair{mean, std::sqrt(var / double(v.size() - 1))};
    };
    const std::vector<double> floor_spins = spins_of("noise floor", "default");
    const std::vector<double> ref_spins = spins_of("noise floor (reference)", "reference");
    if (floor_spins.size() >= 2) {
        const auto [mean, sd] = mean_sd(floor_spins);
        const auto [lo, hi] = std::minmax_element(floor_spins.begin(), floor_spins.end());
        md << "\nNoise floor (default and its " << floor_spins.size() - 1
           << " jittered copies): critical spin mean " << fmt(mean, 6) << ", standard deviation "
           << fmt(sd, 3) << " (" << fmt(sd / d_omega, 3) << " d_omega, " << fmt(100.0 * sd / mean, 3)
           << " %), range " << fmt(*lo, 6) << " to " << fmt(*hi, 6) << " ("
           << fmt((*hi - *lo) / d_omega, 3) << " d_omega).\n";
        if (ref_spins.size() >= 2) {
            const auto [rmean, rsd] = mean_sd(ref_spins);
            md << "Reference and its " << ref_spins.size() - 1 << " jittered copies: mean "
               << fmt(rmean, 6) << ", standard deviation " << fmt(rsd / d_omega, 3)
               << " d_omega. Default set minus reference set: " << fmt(100.0 * (mean - rmean) / rmean, 3)
               << " % (" << fmt((mean - rmean) / d_omega, 3) << " d_omega).\n";
        }
    }
    write_file_atomic(work + "/accuracy.md", md.str());
    write_file_atomic(work + "/accuracy.csv", csv.str());
    std::printf("%s", md.str().c_str());
    std::printf("error: critical spin minus the reference's (relative, and in units of d_omega = %g); "
                "eps error likewise; speed-up: reference CPU time over the case's; Pareto: no other "
                "N = %d case is both cheaper in CPU time and closer in critical spin\n",
                d_omega, o.particles);
    std::printf("table: %s/accuracy.md, %s/accuracy.csv\n", work.c_str(), work.c_str());
    if (!o.plot.empty() && std::filesystem::exists(o.plot)) {
        const std::string png = o.png.empty() ? work + "/accuracy.png" : o.png;
        // Debian's interpreter, which python3-matplotlib (tools/install-deps) is for.
        const std::string py = std::filesystem::exists("/usr/bin/python3") ? "/usr/bin/python3" : "python3";
        const std::string cmd = py + " '" + o.plot + "' '" + work + "/accuracy.csv' '" + png + "'";
        const int rc = std::system(cmd.c_str());
        std::printf("plot: %s (%s)\n", png.c_str(), rc == 0 ? "written" : "FAILED: see the message above");
    }
    return failures == 0 ? 0 : 1;
}

} // namespace

void register_accuracy_bench(CLI::App* bench,
                             const std::function<void(const CLI::App*, std::function<int()>)>& bind) {
    static AccuracyOptions ao;
    auto* a = bench->add_subcommand("accuracy", "work-precision: error of critical spin and "
                                                "ellipticity against run time, knob by knob");
    a->add_option("--work", ao.work, "directory of case files, results, table, CSV")->capture_default_str();
    a->add_option("--packings", ao.packings, "packing cache (default <work>/packings)");
    a->add_option("--particles", ao.particles, "N of the reduced aggregate")->capture_default_str();
    a->add_option("--omega0", ao.omega0, "spin-up start of every case but the omega0 scan")->capture_default_str();
    a->add_option("--cohesion", ao.cohesion, "homogeneous cohesive strength")->capture_default_str();
    a->add_option("--jobs", ao.jobs, "worker processes at once (one thread each)")->capture_default_str();
    a->add_option("--only", ao.only, "run only these cases (the table shows every case with a result)");
    a->add_flag("--check3000", ao.check3000, "also the N = 3000 pair: defaults and an accurate setting");
    a->add_flag("--list", ao.list, "print the cases still to run and stop");
    a->add_option("--plot", ao.plot, "plot script (\"\" = no plot)")->capture_default_str();
    a->add_option("--png", ao.png, "plot file (default <work>/accuracy.png)");
    a->add_option("--worker", ao.worker, "internal: run one case file");
    bind(a, [] { return bench_accuracy(ao); });
}

} // namespace rubble
