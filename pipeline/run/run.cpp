#include "pipeline/run/run.hpp"

#include "engine/analytic.hpp"
#include "engine/checkpoint.hpp"
#include "engine/diagnostics.hpp"
#include "engine/grains.hpp"
#include "engine/h5file.hpp"
#include "engine/timestep.hpp"
#include "engine/tree_gravity.hpp"
#include "pipeline/io/files.hpp"
#include "pipeline/scene/setup.hpp"
#include "pipeline/run/snapshots.hpp"

#include <rubble/version.hpp>

#include <omp.h>

#include <chrono>
#include <fcntl.h>
#include <sys/file.h>
#include <unistd.h>
#include <csignal>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <sstream>

namespace rubble {

ContactSettings contact_settings(const Scene& s) {
    ContactSettings cs;
    static_cast<ContactMaterial&>(cs) = s.contact;
    cs.turning_springs = s.contact.spring_frame == "turning";
    cs.repulsive_limit = s.contact.limit_basis == "repulsive";
    cs.steps_per_contact = s.time.steps_per_contact;
    return cs;
}

std::unique_ptr<Gravity> make_gravity(const Scene& s) {
    if (s.gravity.method == "tree") return std::make_unique<TreeGravity>(kG, s.gravity.theta);
    return std::make_unique<DirectGravity>(kG);
}

std::string packing_key(const Scene& s) {
    return text_hash(packing_json(s).dump() + "|model " + kModelVersion);
}

State scene_cloud(const Scene& s) {
    GrainSpec gs;
    gs.count = std::size_t(s.particles);
    gs.size_ratio = s.grains.size_ratio;
    gs.filling_fraction = s.grains.filling_fraction;
    Rng rng(s.seed);
    return random_cloud(gs, s.preparation.cloud_radius, rng);
}

std::string run_id(const Scene& s) { return text_hash(to_json(s).dump() + "|model " + kModelVersion); }

namespace {

/// The engine refuses a step above the explicit stability limit of its contacts (checked at
/// the default guard when a Simulation is made, then at time.max_overlap); said here first,
/// in the scene's terms: the step is set by time.steps_per_contact, and strong damping
/// (a small contact.restitution), stiff rolling springs or a large overlap limit lower the
/// limit.
void require_stable_step(const Scene& s, const State& st, const ContactParams& cp, double dt,
                         const char* stage) {
    const double lim = stable_time_step(st, cp, std::max(s.time.max_overlap, Guards{}.max_overlap));
    if (dt <= lim) return;
    std::ostringstream m;
    m.precision(6);
    m << stage << ": time.steps_per_contact = " << s.time.steps_per_contact << " gives a time step of "
      << dt << ", above the stability limit " << lim << " of these contacts (contact.restitution "
      << s.contact.restitution << ", contact.mu_r " << cp.mu_r << ", contact.eta_r " << cp.eta_r
      << ", time.max_overlap " << s.time.max_overlap << "); time.steps_per_contact "
      << std::ceil(s.time.steps_per_contact * dt / lim) << " or more is stable";
    throw std::invalid_argument(m.str());
}

} // namespace

State obtain_packing(const Scene& s, const std::string& dir, PackingReport& report, bool quiet) {
    const std::string key = packing_key(s);
    const std::string path = dir + "/packing-" + key + ".h5";
    make_dirs(dir);
    // Workers of a sweep that need the same packing prepare it once: the others wait on
    // the lock, then read the cached file.
    const int lock_fd = ::open((path + ".lock").c_str(), O_RDWR | O_CREAT, 0644);
    if (lock_fd < 0 || ::flock(lock_fd, LOCK_EX) != 0)
        throw std::runtime_error("cannot lock " + path + ".lock");
    struct LockGuard {
        int fd;
        ~LockGuard() { ::close(fd); }
    } lock_guard{lock_fd};
    remove_stale_temporaries(dir, false); // packings of dead processes (other keys' included)
    if (std::filesystem::exists(path)) {
        // A cache file that cannot be read as it was written (a flipped bit, a cut file) is
        // prepared again, under the same lock: every run of a sweep shares it.
        try {
            State cached = read_packing(path, key, &report);
            if (!quiet) std::printf("packing: cached %s\n", path.c_str());
            return cached;
        } catch (const std::exception& e) {
            std::fprintf(stderr, "packing: the cached file cannot be used (%s); preparing it again\n",
                         e.what());
            std::filesystem::remove(path);
        }
    }
    make_dirs(dir);
    State cloud = scene_cloud(s);
    ContactSettings cs = contact_settings(s);
    cs.mu = cs.mu_r = 0.0; // model.md 7.2: frictionless, cohesionless collapse
    cs.sigma_yy = 0.0;
    const ContactParams cp = calibrated_contact(cloud, cs);
    const double dt = calibrated_time_step(cloud, cp, cs);
    require_stable_step(s, cloud, cp, dt, "the packing's preparation");
    PreparationParams pp;
    static_cast<PreparationSettings&>(pp) = s.preparation;
    pp.max_overlap = s.time.max_overlap;
    if (!quiet)
        std::printf("packing: preparing N = %d, seed %llu (k_n %.4g, dt %.4g)\n", s.particles,
                    static_cast<unsigned long long>(s.seed), cp.k_n, dt);
    const auto t0 = std::chrono::steady_clock::now();
    auto progress = [&](const std::string& stage, const Simulation& sim) {
        if (quiet) return;
        const double el = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
        std::printf("  %-10s t %7.3f  contacts %6zu  max overlap %.3g  elapsed %s\n", stage.c_str(),
                    sim.time, sim.stats.contacts, sim.stats.max_overlap, format_hms(el).c_str());
        std::fflush(stdout);
    };
    State packed = prepare_packing(std::move(cloud), cp, dt, make_gravity(s), pp, report, progress);
    const std::string tmp = path + ".tmp." + std::to_string(::getpid());
    write_packing(tmp, packed, key, packing_json(s).dump(), report);
    sync_path(tmp);
    std::filesystem::rename(tmp, path);
    if (!quiet)
        std::printf("packing: filling fraction %.4f (centres within 0.8 R), wall stopped at %.4f "
                    "(interior %.4f, pressure %.3g), dynamical radius %.4f scaled to 1, outer "
                    "radius %.4f, ellipticity %.4g, %.1f s -> %s\n",
                    report.filling_fraction, report.wall_radius, report.wall_stop_filling,
                    report.wall_stop_pressure, report.dynamical_radius, report.outer_radius,
                    report.ellipticity,
                    std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count(),
                    path.c_str());
    return packed;
}

double gravity_interval(double accuracy, double max_spin) {
    const double omega = std::max(max_spin, std::sqrt(4.0 / 3.0));
    return std::sqrt(12.0 * accuracy) / omega;
}

double run_time_step(const Scene& s) {
    const State cloud = scene_cloud(s);
    const ContactSettings cs = contact_settings(s);
    return calibrated_time_step(cloud, calibrated_contact(cloud, cs), cs);
}

RunCost projected_cost(const Scene& s, double dt) {
    const double critical = std::min(s.spinup.max_spin,
                                     drucker_prager_spin(s.cohesion.shell, s.contact.friction_angle));
    RunCost c;
    c.holds = std::max(0.0, std::ceil((critical - start_spin(s)) / s.spinup.d_omega)) + 1.0 +
              s.stop.holds_after_failure;
    c.steps = c.holds * std::ceil(s.spinup.hold_time / dt);
    c.run_seconds = c.steps * s.particles * kGrainStepSeconds;
    c.packing_seconds = kPackingSeconds3000 * std::pow(s.particles / 3000.0, 1.5);
    return c;
}

int gravity_every(const Scene& s, double dt) {
    if (s.gravity.every > 0) return s.gravity.every;
    const double tau = gravity_interval(s.gravity.accuracy, s.spinup.max_spin);
    const double k = std::min(tau / dt, s.gravity.kick_limit * s.time.steps_per_contact);
    return std::max(1, int(std::floor(k * (1.0 + 1e-12)))); // 1/3 of 30 steps is 10, not 9
}

void set_gravity_cadence(Simulation& sim, const Scene& s, int every) {
    sim.gravity_every = every;
    sim.gravity_scheme =
        s.gravity.scheme == "corotating" ? GravityScheme::Corotating : GravityScheme::Impulse;
    sim.gravity_tolerance = 0.0;
    sim.gravity_max_every = every;
    if (sim.gravity_scheme == GravityScheme::Corotating && s.gravity.every == 0) {
        // the interval follows the measured change of gravity; it starts at the impulse
        // bound and may grow to max_interval
        sim.gravity_tolerance = s.gravity.tolerance;
        sim.gravity_max_every =
            std::max(every, int(std::floor(s.gravity.max_interval / sim.dt * (1.0 + 1e-12))));
    }
}

RunSetup setup_run(const Scene& s, State st) {
    // model.md 7.5: core by distance from the centre of mass (the packing is centred).
    for (std::size_t i = 0; i < st.size(); ++i)
        st.region[i] = std::uint8_t(st.x[i].norm() < s.core_radius ? Region::Core : Region::Shell);
    // Slots in space-filling-curve order, so that neighbours sit near each other in memory
    // (the packing keeps its grains in the order they were drawn, at random places).
    st.reorder(spatial_order(st, 2.0 * packing_scales(st).mean_radius));
    // the scales of the grains in their run order: the calibration, the time step and the skin
    const PackingScales scales = packing_scales(st);
    ContactSettings cs = contact_settings(s);
    ContactParams cp = calibrated_contact(scales, cs);
    // model.md 3.4 fixes phi = 0.63 in this mapping, whatever the grains' filling fraction.
    const double th = s.contact.friction_angle, phi = 0.63;
    cp.sigma_yy = {contact_tensile_strength(s.cohesion.shell, th, phi),
                   contact_tensile_strength(s.cohesion.interface, th, phi),
                   contact_tensile_strength(s.cohesion.core, th, phi)};
    double dt = calibrated_time_step(scales, cp, cs);
    require_stable_step(s, st, cp, dt, "the spin-up");
    const int every = gravity_every(s, dt);
    RunSetup out;
    out.spin.omega0 = start_spin(s);
    out.spin.d_omega = s.spinup.d_omega;
    out.spin.max_spin = s.spinup.max_spin;
    out.spin.samples = s.spinup.samples;
    out.spin.holds_after_failure = s.stop.holds_after_failure;
    static_cast<FailureThresholds&>(out.spin.failure) = s.failure;
    out.spin.failure.d_omega = s.spinup.d_omega;
    out.spin.removal_radius = s.escape.removal_radius;
    out.spin.G = kG;
    // A hold is a whole number of spin-sample intervals and, for the impulse scheme (whose
    // spin increments must fall between blocks), of gravity blocks; dt is shortened so that
    // it lasts exactly T_hold. The corotating hold turns at the new spin from the increment
    // on, wherever it falls in an interval.
    const bool corotating = s.gravity.scheme == "corotating";
    const std::uint64_t unit =
        2 * std::uint64_t(s.spinup.samples) * (corotating ? 1u : std::uint64_t(every));
    const std::uint64_t blocks = std::max<std::uint64_t>(
        1, std::uint64_t(std::ceil(s.spinup.hold_time / dt / double(unit))));
    out.spin.hold_steps = blocks * unit;
    dt = s.spinup.hold_time / double(out.spin.hold_steps);
    out.sim = std::make_unique<Simulation>(std::move(st), cp, make_gravity(s), dt, 0.0,
                                           Guards{.max_overlap = s.time.max_overlap});
    set_run_skin(*out.sim, scales.mean_radius);
    set_gravity_cadence(*out.sim, s, every);
    return out;
}

std::string holds_csv_header() {
    std::string h;
    for_each_hold_column([&](std::size_t k, const char* name, auto) {
        if (k) h += ',';
        h += name;
    });
    return h;
}

namespace {

std::string holds_csv(const std::vector<HoldRecord>& holds) {
    std::ostringstream o;
    o.precision(10);
    o << holds_csv_header() << '\n';
    for (const HoldRecord& h : holds) {
        for_each_hold_column([&](std::size_t k, const char*, auto member) { o << (k ? "," : "") << h.*member; });
        o << '\n';
    }
    return o.str();
}

void write_holds_h5(const std::string& path, const std::vector<HoldRecord>& holds) {
    const std::string tmp = path + ".tmp";
    {
        H5File f(tmp, H5File::Mode::Create);
        for_each_hold_column([&](std::size_t, const char* name, auto member) {
            std::vector<double> v;
            for (const HoldRecord& h : holds) v.push_back(double(h.*member));
            f.write(std::string("holds/") + name, v);
        });
        f.flush();
    }
    sync_path(tmp);
    std::filesystem::rename(tmp, path);
}

} // namespace

namespace {

volatile std::sig_atomic_t g_signal = 0;
extern "C" void on_signal(int sig) { g_signal = sig; }

/// Installs the stop handlers for the lifetime of a run and restores the old ones.
class SignalGuard {
public:
    explicit SignalGuard(bool on) : m_on(on) {
        g_signal = 0;
        if (!m_on) return;
        struct sigaction sa {};
        sa.sa_handler = on_signal;
        sigemptyset(&sa.sa_mask);
        for (int k = 0; k < kCount; ++k) sigaction(kSignals[k], &sa, &m_old[k]);
    }
    ~SignalGuard() {
        // After a stop signal the handlers stay: the same request often comes twice (Slurm's
        // scancel signals the run and the batch shell, which forwards it), and a second one
        // must not kill the run on its way out with its checkpoint written (status 143
        // instead of 75).
        if (m_on && g_signal == 0)
            for (int k = 0; k < kCount; ++k) sigaction(kSignals[k], &m_old[k], nullptr);
    }

private:
    // SIGHUP (the terminal or its ssh session gone), SIGQUIT and SIGPIPE (progress lines to
    // a closed pipe) stop the run as SIGTERM does, instead of ending it without a checkpoint.
    static constexpr int kCount = 6;
    static constexpr int kSignals[kCount] = {SIGINT, SIGTERM, SIGUSR1, SIGHUP, SIGQUIT, SIGPIPE};
    bool m_on;
    struct sigaction m_old[kCount];
};

} // namespace

bool failed_in_first_hold(const CriticalSpin& cs) { return cs.failed && cs.failure_hold == 0; }

nlohmann::json critical_spin_json(const CriticalSpin& cs) {
    return {{"failed", cs.failed},
            {"failure_mode", cs.failure_mode},
            {"critical_spin", cs.critical_spin},
            {"critical_hold", cs.critical_hold},
            {"eps_at_critical", cs.eps_at_critical},
            {"failure_hold", cs.failure_hold},
            {"failed_in_first_hold", failed_in_first_hold(cs)},
            {"critical_spin_lower_bound", cs.lower_bound},
            {"lower_bound_reason", cs.lower_bound_reason.empty() ? nlohmann::json(nullptr)
                                                                 : nlohmann::json(cs.lower_bound_reason)},
            {"creep_onset_hold", cs.creep_onset_hold < 0 ? nlohmann::json(nullptr)
                                                         : nlohmann::json(cs.creep_onset_hold)}};
}

nlohmann::json pattern_json(const std::vector<HoldRecord>& holds, int hold,
                            const PatternThresholds& t) {
    const auto at = std::find_if(holds.begin(), holds.end(), [&](const HoldRecord& h) { return h.hold == hold; });
    if (at == holds.end()) return nullptr;
    nlohmann::json p;
    p["hold"] = hold;
    p["label"] = failure_pattern(holds, std::size_t(at - holds.begin()), t);
    for_each_hold_column([&](std::size_t k, const char* name, auto member) {
        if (k >= kFirstPatternColumn) p[name] = (*at).*member;
    });
    return p;
}

nlohmann::json patterns_json(const SpinUpState& st, const CriticalSpin& cs) {
    const PatternThresholds t;
    nlohmann::json r;
    const PatternReference& ref = st.pattern;
    r["reference"] = {{"since_hold", ref.since_hold},
                      {"grain_radius", ref.grain_radius},
                      {"body_radius", ref.body_radius},
                      {"body_grains", std::count(ref.body.begin(), ref.body.end(), 1)},
                      {"surface_grains", std::count(ref.surface.begin(), ref.surface.end(), 1)}};
    r["thresholds"] = {{"fission_fraction", t.fission_fraction},
                       {"shed_fraction", t.shed_fraction},
                       {"deformed", t.deformed},
                       {"toward", t.toward},
                       {"slip", t.slip},
                       {"reaches", t.reaches}};
    r["critical"] = cs.critical_hold < 0 ? nlohmann::json(nullptr) : pattern_json(st.holds, cs.critical_hold, t);
    r["failure"] = cs.failure_hold < 0 ? nlohmann::json(nullptr) : pattern_json(st.holds, cs.failure_hold, t);
    r["end"] = st.holds.empty() ? nlohmann::json(nullptr) : pattern_json(st.holds, st.holds.back().hold, t);
    return r;
}

namespace {

nlohmann::json make_result(const Scene& s, const RunSetup& run, const SpinUpState& st,
                           const PackingReport& prep, double wall, double ckpt_seconds,
                           int ckpt_count, const std::string& error) {
    const Simulation& sim = *run.sim;
    const CriticalSpin cs = analyze_holds(st.holds, run.spin.failure, st.start_mass_fraction);
    const BodyCensus c = census(sim, st.initial_mass);
    nlohmann::json r;
    r["status"] = error.empty() ? "completed" : "error";
    if (!error.empty()) r["error"] = error;
    r["stop_reason"] = st.stop_reason;
    r.update(critical_spin_json(cs));
    r["pattern"] = patterns_json(st, cs);
    auto label = [&](const char* which) {
        const nlohmann::json& p = r["pattern"][which];
        return p.is_null() ? nlohmann::json(nullptr) : p["label"];
    };
    r["failure_pattern"] = label("end");
    r["pattern_at_critical"] = label("critical");
    r["pattern_at_failure"] = label("failure");
    r["final_mass_fraction"] = c.mass_fraction;
    r["fragments"] = c.fragments;
    r["fragment_clusters"] = c.clusters;
    r["fragment_single_grains"] = c.single_grains;
    const std::size_t nl = std::min<std::size_t>(10, c.fragment_sizes.size());
    r["largest_fragments"] =
        std::vector<std::size_t>(c.fragment_sizes.begin(), c.fragment_sizes.begin() + std::ptrdiff_t(nl));
    r["escaped"] = st.escaped;
    r["start_mass_fraction"] = std::isnan(st.start_mass_fraction) ? nlohmann::json(nullptr)
                                                                  : nlohmann::json(st.start_mass_fraction);
    r["holds"] = st.holds.size();
    r["steps"] = sim.step_count;
    r["wall_seconds"] = wall;
    r["checkpoint_seconds"] = ckpt_seconds;
    r["checkpoints_written"] = ckpt_count;
    r["state_digest"] = hex_digest(state_digest(sim));
    r["version"] = kVersion;
    r["revision"] = kRevision;
    r["model_version"] = kModelVersion;
    r["run_id"] = run_id(s);
    r["start_spin"] = start_spin(s);
    r["analytic_drucker_prager_spin"] =
        drucker_prager_spin(s.cohesion.shell, s.contact.friction_angle);
    r["engine"] = {{"k_n", sim.contact.k_n},
                   {"gamma_n", sim.contact.gamma_n},
                   {"dt", sim.dt},
                   {"gravity_scheme", s.gravity.scheme},
                   {"gravity_every", sim.gravity_every},
                   {"gravity_change", sim.gravity_change},
                   {"hold_steps", run.spin.hold_steps},
                   {"sigma_yy", sim.contact.sigma_yy}};
    r["packing"] = {{"key", packing_key(s)},
                    {"filling_fraction", prep.filling_fraction},
                    {"filling_fraction_outer", prep.filling_fraction_outer},
                    {"outer_radius", prep.outer_radius},
                    {"filling_fraction_within", 0.8},
                    {"wall_radius", prep.wall_radius},
                    {"wall_stop_filling", prep.wall_stop_filling},
                    {"wall_stop_pressure", prep.wall_stop_pressure},
                    {"dynamical_radius_before_scaling", prep.dynamical_radius},
                    {"ellipticity", prep.ellipticity},
                    {"max_overlap", prep.max_overlap},
                    {"contacts", prep.contacts}};
    r["scene"] = to_json(s);
    return r;
}

} // namespace

RunOutcome run_scene(const Scene& s, const RunOptions& o) {
    if (o.threads > 0) omp_set_num_threads(o.threads);
    const std::string id = run_id(s);
    const std::string scene_text = to_json(s).dump();
    const std::string ckdir = o.out_dir + "/checkpoints";
    const std::string result_path = o.out_dir + "/result.json";
    // A directory of another scene is refused before anything is written to it.
    auto refuse_other = [&](const std::string& other_scene, const std::string& where) {
        if (other_scene != scene_text)
            throw std::invalid_argument(
                "run directory " + o.out_dir + " holds a run of a different scene (" + where +
                "; its run_id " + text_hash(other_scene + "|model " + kModelVersion) +
                ", this scene's " + id + "); use another --out");
    };
    // One process per run directory: a second one waits here until the first has gone
    // (e.g. a worker orphaned by a killed runner, finishing its last checkpoint), and only
    // then looks at what the directory holds.
    make_dirs(o.out_dir);
    const int lock_fd = ::open((o.out_dir + "/.lock").c_str(), O_RDWR | O_CREAT, 0644);
    if (lock_fd < 0 || ::flock(lock_fd, LOCK_EX) != 0)
        throw std::runtime_error("cannot lock run directory " + o.out_dir);
    struct LockGuard {
        int fd;
        ~LockGuard() { ::close(fd); }
    } lock_guard{lock_fd};
    // what atomic writes of a killed process left (under the lock the directory is ours)
    remove_stale_temporaries(o.out_dir, true);
    remove_stale_temporaries(ckdir, true);
    if (std::filesystem::exists(result_path)) {
        const nlohmann::json old = nlohmann::json::parse(read_file(result_path));
        refuse_other(old.at("scene").dump(), "result.json");
        if (old.value("status", "") == "completed") {
            if (!o.quiet) std::printf("run %s: already complete in %s\n", id.c_str(), o.out_dir.c_str());
            return {old, 0};
        }
    }
    const auto ckpts = list_checkpoints(ckdir);
    if (!ckpts.empty()) {
        // the scene must match even if the newest file is damaged: the first checkpoint whose
        // attributes are intact (their own checksum) decides; a damaged one is skipped here
        // and falls back at the load like any other damaged file
        for (const auto& path : ckpts) {
            try {
                const CheckpointMeta m = read_checkpoint_meta(path);
                refuse_other(m.scene, "checkpoint " + path);
                break;
            } catch (const std::runtime_error&) {
            }
        }
    }
    make_dirs(ckdir);
    const std::string packings =
        o.packings_dir.empty()
            ? (std::filesystem::absolute(o.out_dir).parent_path() / "packings").string()
            : o.packings_dir;
    const auto t0 = std::chrono::steady_clock::now();
    auto elapsed = [&] {
        return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    };
    // Signals are taken from here on: one that comes while the packing is prepared or the
    // checkpoint loaded stops the run at its first chunk (checkpointed, exit 75) instead of
    // killing it (SIGUSR1's default) with nothing saved.
    SignalGuard guard(o.handle_signals);
    PackingReport prep;
    const State packing = obtain_packing(s, packings, prep, o.quiet);
    RunSetup run = setup_run(s, packing);
    if (!std::filesystem::exists(o.out_dir + "/" + snapshot_file(kInitialSnapshot)))
        write_snapshot(o.out_dir, run.sim->state, kInitialSnapshot, run.sim->time, start_spin(s));
    SpinUpState st;
    CheckpointMeta meta{scene_text, id, kVersion, kModelVersion, 0.0};
    for (const auto& path : ckpts) {
        try {
            load_checkpoint(path, *run.sim, st, meta);
            if (!o.quiet)
                std::printf("run %s: resuming from %s (step %llu, hold %d)\n", id.c_str(),
                            path.c_str(), static_cast<unsigned long long>(run.sim->step_count),
                            st.hold);
            break;
        } catch (const std::exception& e) {
            std::fprintf(stderr, "rubble: checkpoint %s is unusable (%s); trying the previous one\n",
                         path.c_str(), e.what());
            run = setup_run(s, packing);
            st = SpinUpState{};
            meta = CheckpointMeta{scene_text, id, kVersion, kModelVersion, 0.0};
        }
    }
    // snapshots of holds past the checkpoint are written again (pipeline/run/snapshots.hpp)
    drop_snapshots_after(o.out_dir, st.holds.empty() ? kInitialSnapshot : st.holds.back().hold);
    const double wall_before = meta.wall_seconds;
    Simulation& sim = *run.sim;
    if (!o.quiet)
        std::printf("run %s: N %d, R_b %.3g, cohesion shell %.3g interface %.3g core %.3g; "
                    "spin-up from %.5g; dt %.4g, %llu steps per hold, gravity %s %s every %d "
                    "steps%s, %d threads\n",
                    id.c_str(), s.particles, s.core_radius, s.cohesion.shell, s.cohesion.interface,
                    s.cohesion.core, start_spin(s), sim.dt, static_cast<unsigned long long>(run.spin.hold_steps),
                    s.gravity.method.c_str(), s.gravity.scheme.c_str(), sim.gravity_every,
                    sim.gravity_tolerance > 0.0 ? " at first (then from gravity.tolerance)" : "",
                    omp_get_max_threads());
    write_file_atomic(o.out_dir + "/holds.csv", holds_csv(st.holds));

    double ckpt_seconds = 0.0;
    int ckpt_count = 0;
    double last_ckpt = elapsed();
    auto checkpoint = [&] {
        const double c0 = elapsed();
        meta.wall_seconds = wall_before + c0;
        save_checkpoint(ckdir + "/" + checkpoint_name(sim.step_count), sim, st, meta);
        const auto all = list_checkpoints(ckdir);
        for (std::size_t k = std::size_t(std::max(1, o.keep_checkpoints)); k < all.size(); ++k)
            std::filesystem::remove(all[k]);
        last_ckpt = elapsed();
        ckpt_seconds += last_ckpt - c0;
        ++ckpt_count;
    };

    const double t_run0 = elapsed();
    std::uint64_t builds_hold = sim.neighbors.builds; // list builds before this hold (progress)
    const std::size_t holds0 = st.holds.size();
    std::string error;
    try {
        while (!st.finished) {
            if (o.stop_at_step > 0 && sim.step_count >= o.stop_at_step) {
                checkpoint();
                if (!o.quiet)
                    std::printf("run %s: stop requested at step %llu; checkpointed\n", id.c_str(),
                                static_cast<unsigned long long>(sim.step_count));
                return {nlohmann::json(), kExitCheckpointed};
            }
            std::uint64_t chunk = std::min<std::uint64_t>(200, run.spin.hold_steps - st.hold_step);
            if (o.stop_at_step > sim.step_count)
                chunk = std::min(chunk, o.stop_at_step - sim.step_count);
            if (o.checkpoint_steps > 0)
                chunk = std::min(chunk, o.checkpoint_steps - sim.step_count % o.checkpoint_steps);
            const std::size_t before = st.holds.size();
            advance_spinup(sim, run.spin, st, chunk);
            const bool hold_end = st.holds.size() != before;
            if (hold_end) {
                write_file_atomic(o.out_dir + "/holds.csv", holds_csv(st.holds));
                write_snapshot(o.out_dir, sim.state, st.holds.back().hold, sim.time,
                               st.holds.back().imposed_spin);
                write_xdmf(o.out_dir);
                if (!st.finished) checkpoint();
                if (!o.quiet) {
                    const HoldRecord& h = st.holds.back();
                    const double per_hold =
                        (elapsed() - t_run0) / double(std::max<std::size_t>(1, st.holds.size() - holds0));
                    const CriticalSpin cs = analyze_holds(st.holds, run.spin.failure, st.start_mass_fraction);
                    const int left =
                        cs.failed ? std::max(0, cs.failure_hold + s.stop.holds_after_failure - h.hold)
                                  : int(std::floor((s.spinup.max_spin - h.imposed_spin) / s.spinup.d_omega));
                    char grav[64] = "";
                    if (sim.gravity_scheme == GravityScheme::Corotating)
                        std::snprintf(grav, sizeof grav, "  gravity every %d (change %.2g)",
                                      sim.gravity_every, sim.gravity_change);
                    std::printf("hold %4d  spin %.5f (imposed %.5f)  eps %.4f  mass %.4f  frag %zu  "
                                "elapsed %s  remaining %s%s%s  lists %llu\n",
                                h.hold, h.measured_spin, h.imposed_spin, h.eps, h.mass_fraction,
                                h.fragments, format_hms(wall_before + elapsed()).c_str(),
                                cs.failed ? "" : "<= ", format_hms(per_hold * left).c_str(), grav,
                                static_cast<unsigned long long>(sim.neighbors.builds - builds_hold));
                    builds_hold = sim.neighbors.builds;
                    std::fflush(stdout);
                }
            }
            if (st.finished) break;
            const bool timed = o.checkpoint_minutes > 0 && elapsed() - last_ckpt > 60.0 * o.checkpoint_minutes;
            const bool by_steps = o.checkpoint_steps > 0 && sim.step_count % o.checkpoint_steps == 0;
            if (!hold_end && (timed || by_steps)) checkpoint();
            const bool stop = g_signal != 0 || (o.stop_at_step > 0 && sim.step_count >= o.stop_at_step);
            if (stop) {
                if (!hold_end) checkpoint();
                if (!o.quiet)
                    std::printf("run %s: %s at step %llu; checkpointed, resume with the same command\n",
                                id.c_str(), g_signal ? "signal" : "stop requested",
                                static_cast<unsigned long long>(sim.step_count));
                return {nlohmann::json(), kExitCheckpointed};
            }
        }
    } catch (const SimulationError& e) {
        error = e.what();
    }
    write_file_atomic(o.out_dir + "/holds.csv", holds_csv(st.holds));
    write_holds_h5(o.out_dir + "/holds.h5", st.holds);
    prune_snapshots(o.out_dir, kept_holds(st.holds, analyze_holds(st.holds, run.spin.failure, st.start_mass_fraction),
                                          s.output.snapshot_every));
    write_xdmf(o.out_dir);
    const nlohmann::json r =
        make_result(s, run, st, prep, wall_before + elapsed(), ckpt_seconds, ckpt_count, error);
    write_file_atomic(result_path, r.dump(2) + "\n");
    if (!o.quiet)
        std::printf("result: %s, critical spin %.5f at hold %d (eps %.4f), failure hold %d (%s), "
                    "final mass fraction %.4f, %llu steps, %s, digest %s\n",
                    r["status"].get<std::string>().c_str(), r["critical_spin"].get<double>(),
                    r["critical_hold"].get<int>(), r["eps_at_critical"].get<double>(),
                    r["failure_hold"].get<int>(), r["failure_mode"].get<std::string>().c_str(),
                    r["final_mass_fraction"].get<double>(),
                    static_cast<unsigned long long>(sim.step_count),
                    format_hms(wall_before + elapsed()).c_str(),
                    r["state_digest"].get<std::string>().c_str());
    if (r["critical_spin_lower_bound"].get<bool>() && !o.quiet)
        std::printf("note: the critical spin %.5f is a lower bound (%s): %s\n",
                    r["critical_spin"].get<double>(), r["lower_bound_reason"].get<std::string>().c_str(),
                    r["lower_bound_reason"] == "no_failure"
                        ? "the run ended before any failure"
                        : "the spin was still rising when the run stopped; no peak was seen");
    if (r["failed_in_first_hold"].get<bool>())
        std::fprintf(stderr,
                     "run %s: warning: the body failed in its first hold; it started above its "
                     "critical spin, which lies below its start spin %g: the peak spin %.5f is "
                     "not a critical spin (result.json: failed_in_first_hold)\n",
                     id.c_str(), start_spin(s), r["critical_spin"].get<double>());
    if (!error.empty()) throw SimulationError(error + " (holds so far kept in " + o.out_dir + ")");
    return {r, 0};
}

}  // namespace rubble
