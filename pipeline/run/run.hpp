#pragma once
/// One run: scene -> packing (prepared once, cached) -> labels and strengths -> spin-up
/// -> result.json and the per-hold time series.

#include "engine/prepare.hpp"
#include "engine/simulation.hpp"
#include "engine/spinup.hpp"
#include "pipeline/scene/scene.hpp"
#include "pipeline/scene/setup.hpp"

#include <nlohmann/json.hpp>

#include <memory>
#include <string>

namespace rubble {

/// Version of the model: changes whenever the same scene would give different results.
/// Part of every run identity and packing key.
inline constexpr const char* kModelVersion = "5"; // 2: failure by stall or 3-step lag; 3: rigid-motion list staleness, tree gravity and cadence by accuracy by default; 4: the tree sums its terms in single precision; 5: springs carried by tilt and twirl (contact.spring_frame), the limits' basis (contact.limit_basis), the packing prepared to 0.63

/// Where a run writes and how it runs.
struct RunOptions {
    std::string out_dir;       ///< run directory (result.json, holds.csv, holds.h5)
    std::string packings_dir;  ///< packing cache; empty = <out_dir>/../packings
    int threads = 0;           ///< OpenMP threads; 0 = the default
    bool quiet = false;        ///< no progress lines
    double checkpoint_minutes = 3.0;     ///< wall time between checkpoints (0: off)
    std::uint64_t checkpoint_steps = 0;  ///< steps between checkpoints (0: off)
    int keep_checkpoints = 3;            ///< newest checkpoints kept
    std::uint64_t stop_at_step = 0;      ///< checkpoint and stop at this step (0: never), for tests
    bool handle_signals = true;          ///< SIGINT, SIGTERM, SIGUSR1, SIGHUP, SIGQUIT, SIGPIPE: checkpoint and stop
};

/// Exit status of a run that checkpointed and stopped before its end (resumable).
inline constexpr int kExitCheckpointed = 75;

/// How a call of run_scene ended.
struct RunOutcome {
    nlohmann::json result;     ///< result.json's content (empty when not finished)
    int exit_code = 0;         ///< 0 finished, kExitCheckpointed stopped and resumable
};

/// Identity of the packing a scene needs: hash of its preparation parameters and the model version.
std::string packing_key(const Scene& s);
/// Identity of a run: hash of the canonical resolved scene and the model version.
std::string run_id(const Scene& s);

/// The packing of the scene, from the cache or prepared now (and then cached).
State obtain_packing(const Scene& s, const std::string& packings_dir, PackingReport& report,
                     bool quiet);

/// True when the body failed in its first hold: it started above its critical spin (which
/// lies below spinup.omega0), and the peak spin is that of what was left, not a critical spin.
bool failed_in_first_hold(const CriticalSpin& cs);
/// The fields of result.json that analyze_holds gives (failed, failure_mode, critical_spin,
/// critical_hold, eps_at_critical, failure_hold), failed_in_first_hold,
/// critical_spin_lower_bound with its lower_bound_reason (null when the critical spin is a
/// peak) and creep_onset_hold (null when no hold kept less than 90 % of its increment).
nlohmann::json critical_spin_json(const CriticalSpin& cs);

/// result.json's "pattern": the reference (since_hold, grain and body radius, grains of the
/// body and of its surface layer), the label thresholds, and at the critical hold, the
/// failure hold and the last hold (null when there is none) the label and the pattern
/// measures of that hold's record (docs/model.md section 9.1).
nlohmann::json patterns_json(const SpinUpState& st, const CriticalSpin& cs);
/// One hold's entry of patterns_json ({"hold", "label", the measures}); null if no record
/// has that hold number.
nlohmann::json pattern_json(const std::vector<HoldRecord>& holds, int hold, const PatternThresholds& t);

/// The scene's grains at rest in their random cloud, drawn from its seed (docs/model.md 7.1):
/// where a packing's preparation starts, and what fixes its radii and the time step.
State scene_cloud(const Scene& s);

/// What a run of a scene is projected to cost on one core of this machine, before it runs.
struct RunCost {
    double holds = 0.0;          ///< from the start spin to the estimated critical spin, and after
    double steps = 0.0;          ///< holds x steps per hold
    double run_seconds = 0.0;    ///< steps x N x kGrainStepSeconds
    double packing_seconds = 0.0; ///< preparing the packing (shared by the runs that share it)
};
/// Seconds of one grain-step of a spin-up run on one core: the mean of the 20 runs of the
/// contact-mechanics benchmark (N = 3000, model 5, 2 jobs of one thread: 36-55 ns,
/// bench/RESULTS.md, "The study").
constexpr double kGrainStepSeconds = 4.6e-8;
/// Seconds to prepare a packing of N = 3000 on one core (bench/RESULTS.md, "Packing"); it
/// grows as N^1.5 (1000: 5 s, 10 000: 188 s).
constexpr double kPackingSeconds3000 = 35.0;
/// The projection: the critical spin is taken as the Drucker-Prager spin of the shell
/// cohesion (within 20 % of the measured ones of the study's bodies), capped by
/// spinup.max_spin; the holds after failure are added. A projection, not a measurement.
/// dt is the run's time step (run_time_step).
RunCost projected_cost(const Scene& s, double dt);
/// The time step a run of the scene takes, from its grains and contact settings (the
/// packing's rescaling changes it by a few per cent).
double run_time_step(const Scene& s);

/// The contact settings of a scene (its contact and time keys).
ContactSettings contact_settings(const Scene& s);

/// Time between gravity kicks for an impulse error bound (docs/model.md section 4). Kicks
/// tau apart stand in for a force turning at rate Omega; a circular orbit under such
/// kicks needs 4 sin^2(Omega tau / 2) / (Omega tau)^2 = 1 - (Omega tau)^2 / 12 of the
/// true force, so the relative error of the gravity impulse is (Omega tau)^2 / 12. The
/// fastest turning is the body's spin, at most max_spin, or a grain orbiting at the
/// surface, sqrt(4/3) in the normalized units: tau = sqrt(12 accuracy) / Omega.
double gravity_interval(double accuracy, double max_spin);
/// Steps between gravity evaluations: gravity.every if set, else the largest K with
/// K dt <= gravity_interval(gravity.accuracy, spinup.max_spin) and K <=
/// gravity.kick_limit * time.steps_per_contact (dt is the Hertz duration of the smallest
/// pair over steps_per_contact), at least 1. The second bound is the excitation of the
/// contact oscillation by the impulse kicks, which makes bodies fail lower the coarser the
/// kicks: on 300-grain aggregates 2 contact durations (K = 61) fail 2 increments low, 1.2
/// durations (K = 35) 4 d_omega low, while 1/3 (K = 10) and 1/2 (K = 15) stay within the
/// run-to-run spread of K = 1 (bench/RESULTS.md at 0f2a56a, "Gravity cadence", docs/defaults.md).
int gravity_every(const Scene& s, double dt);

/// The scene's gravity cadence on a simulation whose dt is final: the scheme, K = every
/// (gravity_every() of the scene) and, for the corotating scheme with gravity.every = 0,
/// the tolerance and the longest interval (gravity.max_interval / dt).
void set_gravity_cadence(Simulation& sim, const Scene& s, int every);


/// A simulation set up for the spin-up of a scene, with its protocol settings.
struct RunSetup {
    std::unique_ptr<Simulation> sim;  ///< labelled, with the scene's contact law and gravity
    SpinUpParams spin;                ///< protocol settings (hold_steps chosen here)
};
/// Builds the spin-up simulation from a prepared packing (model.md 7.5, 3.4, 5).
RunSetup setup_run(const Scene& s, State packing);

/// Gravity of the scene (direct or tree).
std::unique_ptr<Gravity> make_gravity(const Scene& s);

/// Runs the scene to its end, or until a signal or stop_at_step, checkpointing as it goes;
/// resumes from the newest valid checkpoint of the run directory. A run directory of a
/// different scene is refused. Throws SimulationError if the engine stops the run
/// (result.json then records the error and the holds so far).
RunOutcome run_scene(const Scene& s, const RunOptions& o);

/// The header line of holds.csv: the names of kHoldColumns, in order (the reader,
/// study/collect's read_holds_csv, reads it by these names).
std::string holds_csv_header();

}  // namespace rubble
