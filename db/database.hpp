#pragma once
/// The results database (SQLite): sweeps, runs and their leases, results, per-hold time
/// series, and the critical_spins view. The only code that speaks SQL; the schema is in
/// db/README.md. No SQLite type appears in this header: callers see strings, numbers and JSON.
///
/// Concurrency: every process (or thread) opens its own Database. The file is in WAL mode
/// with a busy timeout, and every write is one BEGIN IMMEDIATE transaction, so any number
/// of workers may claim and finish runs of the same file at once.

#include "engine/hold_record.hpp"

#include <nlohmann/json.hpp>

#include <cstdint>
#include <functional>
#include <memory>
#include <optional>
#include <stdexcept>
#include <string>
#include <vector>

namespace rubble {

/// A database error: what was being done, on which file, and SQLite's message.
class DatabaseError : public std::runtime_error {
public:
    /// Busy: another connection held the lock past the busy timeout (try again later);
    /// Full: the storage refused a write (SQLITE_FULL, SQLITE_IOERR: a full disk).
    enum class Kind { Other, Busy, Full };
    explicit DatabaseError(const std::string& what, Kind kind = Kind::Other)
        : std::runtime_error(what), m_kind(kind) {}
    Kind kind() const { return m_kind; }
    bool busy() const { return m_kind == Kind::Busy; }
    bool full() const { return m_kind == Kind::Full; }

private:
    Kind m_kind;
};

/// One step of the schema: applied to a database whose user_version is below `version`,
/// in one transaction that also sets user_version = version.
struct Migration {
    int version;             ///< user_version after this step (1, 2, ...)
    std::string description; ///< what the step changes (for error messages)
    std::string sql;         ///< statements of the step
};

/// The schema as its list of steps, oldest first (version 1 creates everything).
const std::vector<Migration>& schema_migrations();

/// A run a sweep needs, as the sweep expansion planned it.
struct PlannedRun {
    std::string run_id;              ///< hash of the resolved scene and the model version
    std::string scene_json;          ///< the resolved scene (canonical JSON)
    std::string run_dir;             ///< run directory (checkpoints, result.json)
    double core_radius = 0.0;        ///< R_b [R]; 0 = homogeneous
    double shell_cohesion = 0.0;     ///< sigma_c shell-shell [pi rho^2 G R^2]
    double interface_cohesion = 0.0; ///< sigma_c core-shell [pi rho^2 G R^2]
    double core_cohesion = 0.0;      ///< sigma_c core-core [pi rho^2 G R^2]
    int particles = 0;               ///< N
    std::int64_t seed = 1;           ///< packing seed
    /// The axis values that made the run in its sweep (JSON object, dotted keys, the seed
    /// not among them): the replicates of one point share it. "" for none.
    std::string point_json;
    int replicate = 0;               ///< index of the run's packing among its point's
};

/// A run handed to a worker by claim_run.
struct Claim {
    std::string run_id;     ///< the run
    std::string scene_json; ///< its resolved scene
    std::string run_dir;    ///< its run directory (resume from its checkpoints)
    int attempts = 0;       ///< claims of this run so far, this one included
};


/// Where one run of a sweep stands.
struct RunStatus {
    std::string run_id;        ///< the run
    std::string status;        ///< pending, running, done or failed
    int attempts = 0;          ///< claims so far
    std::string error;         ///< last error text ("" if none)
    std::string lease_holder;  ///< worker holding the lease ("" if none)
    double lease_expiry = 0.0; ///< lease end [unix epoch s]; 0 if none
    std::string run_dir;       ///< run directory
};

/// Where a sweep stands: counts by status and every run in sweep order.
struct SweepStatus {
    std::string sweep;           ///< sweep name
    int pending = 0;             ///< runs never claimed (or released)
    int running = 0;             ///< runs under a lease (live or expired)
    int done = 0;                ///< runs with a result
    int failed = 0;              ///< runs whose last attempt failed
    std::vector<RunStatus> runs; ///< in sweep order
    /// Appends a run and counts it by its status.
    void add(RunStatus r);
};

/// A table of values: column names and rows (JSON null, integers, doubles or strings).
struct QueryResult {
    std::vector<std::string> columns;              ///< column names
    std::vector<std::vector<nlohmann::json>> rows; ///< one vector per row, one value per column
};

/// Bounds of Database::query (a statement from the command line may read without end).
struct QueryLimits {
    double seconds = 60.0;           ///< the statement is stopped after this
    int value_bytes = 16 << 20;      ///< the longest string or blob it may make (SQLITE_LIMIT_LENGTH)
    std::size_t rows = 1000000;      ///< the most rows of its result
};

namespace detail {
struct DatabaseImpl; ///< the SQLite connections (db/database.cpp)
}

/// A connection to the results database.
class Database {
public:
    /// Opens (or creates) the file, sets WAL mode, a 30 s busy timeout and foreign keys,
    /// and brings the schema up to date by applying the steps of schema_migrations().
    explicit Database(const std::string& path);
    /// Tag of the read-only constructor.
    struct ReadOnly {};
    /// Opens the file to read only (status, query, report): nothing is written, not even the
    /// journal mode or a schema upgrade, and no write lock is waited for (a writer holding
    /// the lock does not block a reader in WAL mode). A missing file, or one of another
    /// schema version, is an error naming it; every writing method fails.
    Database(const std::string& path, ReadOnly);
    /// Same, with another list of schema steps (for testing the upgrade mechanism).
    Database(const std::string& path, const std::vector<Migration>& migrations);
    ~Database();
    Database(const Database&) = delete;
    Database& operator=(const Database&) = delete;
    Database(Database&&) noexcept;
    Database& operator=(Database&&) noexcept;

    /// The file this connection is open on.
    const std::string& path() const;
    /// The schema version of the file (PRAGMA user_version).
    int schema_version() const;
    /// The journal mode of the file ("wal" once opened).
    std::string journal_mode() const;
    /// Replaces the clock used for leases [unix epoch s] (tests move time by hand).
    void set_clock(std::function<double()> now);

    /// Records a sweep and the runs it needs, in one transaction: the sweep is created, or
    /// left as it is when the same name has the same spec and runs; runs already known (by
    /// run_id, e.g. shared with another sweep) are linked, not duplicated. The same name
    /// with a different spec or run list is an error naming the sweep unless `replace`,
    /// which stores the new spec and links (runs themselves are never deleted). A known
    /// run_id with a different scene is an error.
    void add_sweep(const std::string& name, const std::string& spec_json,
                   const std::vector<PlannedRun>& runs, bool replace = false);
    /// Names of the sweeps, sorted.
    std::vector<std::string> sweeps() const;
    /// The stored spec of a sweep (canonical JSON), if the sweep exists.
    std::optional<std::string> sweep_spec(const std::string& name) const;

    /// Claims one run of the sweep for `worker`, atomically: first a run whose lease has
    /// expired (its worker died; resumed from its checkpoints), then a pending run, then a
    /// failed run with attempts < max_attempts; each kind in sweep order. The run becomes
    /// running under a lease of lease_seconds, attempts + 1. A run whose lease expired
    /// with attempts >= max_attempts is marked failed (it keeps killing its workers)
    /// instead. Runs listed in `skip` are not handed out (the runner's runs whose workers
    /// were killed by a signal). Nothing to claim: nullopt.
    std::optional<Claim> claim_run(const std::string& sweep, const std::string& worker,
                                   double lease_seconds, int max_attempts,
                                   const std::vector<std::string>& skip = {});
    /// Extends the lease to now + lease_seconds if `worker` still holds it; false if the
    /// run was taken over, finished or released (the worker should stop).
    bool heartbeat(const std::string& run_id, const std::string& worker, double lease_seconds);
    /// Records the run's result.json and its holds, in one transaction: the results row and
    /// the holds are replaced if present (a result collected twice is stored once), the run
    /// becomes done and its lease and error are cleared. Accepted from any worker (results
    /// are deterministic; collecting from run directories holds no lease). A result whose
    /// run_id differs from run_id is an error.
    void finish_run(const std::string& run_id, const std::string& worker,
                    const nlohmann::json& result, const std::vector<HoldRecord>& holds);
    /// Marks the run failed with its error text and clears the lease, if `worker` holds it;
    /// false (nothing changed) if it does not.
    bool fail_run(const std::string& run_id, const std::string& worker,
                  const std::string& error_text);
    /// Marks the run failed with its error text without a lease, for a result collected
    /// from a run directory (a batch task that failed): unless the run is done or held
    /// under a live lease. False (nothing changed) then.
    bool record_failure(const std::string& run_id, const std::string& by,
                        const std::string& error_text);
    /// Gives the run back (pending, lease cleared, this attempt not counted), if `worker`
    /// holds it: for a worker that checkpointed and stopped on a signal, or one stopped by
    /// what is no error of the run (killed by a signal, a full disk). A non-empty `note`
    /// replaces the run's error text (what stopped it). False if `worker` does not hold it.
    bool release_run(const std::string& run_id, const std::string& worker,
                     const std::string& note = "");

    /// Counts and per-run rows of a sweep; error if the sweep is unknown.
    SweepStatus sweep_status(const std::string& name) const;
    /// True if the run has a results row.
    bool has_result(const std::string& run_id) const;
    /// The recorded result.json of a run, if it has a results row.
    std::optional<nlohmann::json> result(const std::string& run_id) const;
    /// The per-hold time series of a run, ordered by hold (empty if none recorded).
    std::vector<HoldRecord> holds(const std::string& run_id) const;
    /// The critical_spins view for one sweep, ordered by core_radius, core_cohesion (then
    /// interface_cohesion, shell_cohesion, run_id).
    QueryResult critical_spins(const std::string& sweep) const;
    /// The critical_spin_stats view for one sweep (one row per point: its replicates, the
    /// mean, standard deviation, standard error and range of the critical spin and of the
    /// ellipticity at critical over the done ones), in the order of critical_spins.
    QueryResult critical_spin_stats(const std::string& sweep) const;
    /// The failure_patterns view for one sweep (one row per run: its labels, and the
    /// pattern measures of its last hold), in the order of critical_spins.
    QueryResult failure_patterns(const std::string& sweep) const;
    /// Runs one read-only statement (SELECT, WITH, VALUES, EXPLAIN or a reading PRAGMA) on
    /// a read-only connection; anything that could write, or more than one statement, is
    /// refused with an error, and so is a statement that runs past the limits.
    QueryResult query(const std::string& sql, const QueryLimits& limits = {}) const;
    /// Records a batch job submitted for a sweep (e.g. a Slurm job array); repeated
    /// (scheduler, job_id) pairs are stored once.
    void record_job(const std::string& sweep, const std::string& scheduler,
                    const std::string& job_id);

private:
    std::unique_ptr<detail::DatabaseImpl> m_impl;
};

} // namespace rubble
