#include "db/database.hpp"

#include <sqlite3.h>
#include <sys/statvfs.h>

#include <algorithm>
#include <cctype>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <limits>
#include <set>
#include <thread>
#include <type_traits>
#include <utility>

namespace rubble {

namespace {

/// How long a statement waits for another writer: 30 s, or RUBBLE_DB_BUSY_TIMEOUT_MS (for
/// tests of a lock held past it).
int busy_timeout_ms() {
    static const int ms = [] {
        const char* e = std::getenv("RUBBLE_DB_BUSY_TIMEOUT_MS");
        const long v = e ? std::strtol(e, nullptr, 10) : 0;
        return v > 0 && v < 3600000 ? int(v) : 30000;
    }();
    return ms;
}

// Version 1: everything. A later version is one more entry of the list below, whose SQL
// changes a version-1 database into a version-2 one (ALTER TABLE ..., CREATE ..., and
// DROP VIEW / CREATE VIEW for a view that changes); db/README.md then documents it.
const char* const kSchemaV1 = R"sql(
CREATE TABLE sweeps (
    name    TEXT PRIMARY KEY,
    spec    TEXT NOT NULL,
    created REAL NOT NULL,
    updated REAL NOT NULL
);
CREATE TABLE runs (
    run_id             TEXT PRIMARY KEY,
    scene              TEXT NOT NULL,
    run_dir            TEXT NOT NULL,
    core_radius        REAL NOT NULL,
    shell_cohesion     REAL NOT NULL,
    interface_cohesion REAL NOT NULL,
    core_cohesion      REAL NOT NULL,
    particles          INTEGER NOT NULL,
    status             TEXT NOT NULL DEFAULT 'pending'
                       CHECK (status IN ('pending', 'running', 'done', 'failed')),
    attempts           INTEGER NOT NULL DEFAULT 0,
    lease_holder       TEXT,
    lease_expiry       REAL,
    error              TEXT,
    created            REAL NOT NULL,
    started            REAL,
    finished           REAL,
    finished_by        TEXT
);
CREATE INDEX runs_by_status ON runs (status);
CREATE TABLE sweep_runs (
    sweep    TEXT NOT NULL REFERENCES sweeps (name) ON DELETE CASCADE,
    run_id   TEXT NOT NULL REFERENCES runs (run_id),
    position INTEGER NOT NULL,
    PRIMARY KEY (sweep, run_id),
    UNIQUE (sweep, position)
);
CREATE INDEX sweep_runs_by_run ON sweep_runs (run_id);
CREATE TABLE results (
    run_id              TEXT PRIMARY KEY REFERENCES runs (run_id),
    status              TEXT,
    stop_reason         TEXT,
    failed              INTEGER,
    failure_mode        TEXT,
    critical_spin       REAL,
    critical_hold       INTEGER,
    eps_at_critical     REAL,
    failure_hold        INTEGER,
    final_mass_fraction REAL,
    fragments           INTEGER,
    escaped             INTEGER,
    steps               INTEGER,
    wall_seconds        REAL,
    state_digest        TEXT,
    version             TEXT,
    model_version       TEXT,
    result              TEXT NOT NULL,
    recorded            REAL NOT NULL
);
CREATE TABLE holds (
    run_id        TEXT NOT NULL REFERENCES runs (run_id),
    hold          INTEGER NOT NULL,
    time          REAL,
    imposed_spin  REAL,
    measured_spin REAL,
    a1            REAL,
    a2            REAL,
    a3            REAL,
    eps           REAL,
    mass_fraction REAL,
    fragments     INTEGER,
    kinetic       REAL,
    elastic       REAL,
    gravitational REAL,
    max_overlap   REAL,
    contacts      INTEGER,
    PRIMARY KEY (run_id, hold)
) WITHOUT ROWID;
CREATE TABLE jobs (
    id        INTEGER PRIMARY KEY,
    sweep     TEXT NOT NULL REFERENCES sweeps (name) ON DELETE CASCADE,
    scheduler TEXT NOT NULL,
    job_id    TEXT NOT NULL,
    submitted REAL NOT NULL,
    UNIQUE (scheduler, job_id)
);
CREATE VIEW critical_spins AS
SELECT l.sweep               AS sweep,
       r.run_id              AS run_id,
       r.core_radius         AS core_radius,
       r.shell_cohesion      AS shell_cohesion,
       r.interface_cohesion  AS interface_cohesion,
       r.core_cohesion       AS core_cohesion,
       r.particles           AS particles,
       s.critical_spin       AS critical_spin,
       s.eps_at_critical     AS eps_at_critical,
       s.failure_hold        AS failure_hold,
       s.failure_mode        AS failure_mode,
       s.final_mass_fraction AS final_mass_fraction,
       r.status              AS status,
       s.state_digest        AS state_digest
FROM sweep_runs AS l
JOIN runs AS r ON r.run_id = l.run_id
LEFT JOIN results AS s ON s.run_id = r.run_id;
)sql";

// Version 2: replicate packings and the critical spin's qualifiers. runs.seed is the packing
// seed; sweep_runs.point the axis values that made the run (canonical JSON, without the seed)
// and sweep_runs.replicate its packing's index among the point's; results gains the lower
// bound flag and reason and the onset of creep. The critical_spins view shows them, and
// critical_spin_stats gives the statistics of each point's replicates. Rows of version 1 have
// no point: their point is their parameters (core radius, the three cohesions, N).
const char* const kSchemaV2 = R"sql(
ALTER TABLE runs ADD COLUMN seed INTEGER;
UPDATE runs SET seed = json_extract(scene, '$.seed');
ALTER TABLE sweep_runs ADD COLUMN point TEXT;
ALTER TABLE sweep_runs ADD COLUMN replicate INTEGER NOT NULL DEFAULT 0;
ALTER TABLE results ADD COLUMN critical_spin_lower_bound INTEGER;
ALTER TABLE results ADD COLUMN lower_bound_reason TEXT;
ALTER TABLE results ADD COLUMN creep_onset_hold INTEGER;
UPDATE results SET
    critical_spin_lower_bound = json_extract(result, '$.critical_spin_lower_bound'),
    lower_bound_reason = json_extract(result, '$.lower_bound_reason'),
    creep_onset_hold = json_extract(result, '$.creep_onset_hold');
DROP VIEW critical_spins;
CREATE VIEW critical_spins AS
SELECT l.sweep                     AS sweep,
       r.run_id                    AS run_id,
       r.core_radius               AS core_radius,
       r.shell_cohesion            AS shell_cohesion,
       r.interface_cohesion        AS interface_cohesion,
       r.core_cohesion             AS core_cohesion,
       r.particles                 AS particles,
       r.seed                      AS seed,
       l.replicate                 AS replicate,
       s.critical_spin             AS critical_spin,
       s.critical_spin_lower_bound AS critical_spin_lower_bound,
       s.lower_bound_reason        AS lower_bound_reason,
       s.eps_at_critical           AS eps_at_critical,
       s.critical_hold             AS critical_hold,
       s.creep_onset_hold          AS creep_onset_hold,
       s.failure_hold              AS failure_hold,
       s.failure_mode              AS failure_mode,
       s.final_mass_fraction       AS final_mass_fraction,
       r.status                    AS status,
       s.state_digest              AS state_digest,
       COALESCE(l.point, json_object('core_radius', r.core_radius,
                                     'cohesion.shell', r.shell_cohesion,
                                     'cohesion.interface', r.interface_cohesion,
                                     'cohesion.core', r.core_cohesion,
                                     'particles', r.particles)) AS point
FROM sweep_runs AS l
JOIN runs AS r ON r.run_id = l.run_id
LEFT JOIN results AS s ON s.run_id = r.run_id;
CREATE VIEW critical_spin_stats AS
WITH done AS (
    SELECT * FROM critical_spins WHERE status = 'done' AND critical_spin IS NOT NULL
),
groups AS (
    SELECT sweep, point,
           MIN(core_radius) AS core_radius, MIN(shell_cohesion) AS shell_cohesion,
           MIN(interface_cohesion) AS interface_cohesion, MIN(core_cohesion) AS core_cohesion,
           MIN(particles) AS particles
    FROM critical_spins GROUP BY sweep, point
),
moments AS (
    SELECT sweep, point, COUNT(*) AS n,
           AVG(critical_spin) AS spin_mean, MIN(critical_spin) AS spin_min,
           MAX(critical_spin) AS spin_max,
           AVG(eps_at_critical) AS eps_mean, MIN(eps_at_critical) AS eps_min,
           MAX(eps_at_critical) AS eps_max,
           SUM(critical_spin_lower_bound) AS lower_bounds
    FROM done GROUP BY sweep, point
),
squares AS (
    SELECT d.sweep, d.point,
           SUM((d.critical_spin - m.spin_mean) * (d.critical_spin - m.spin_mean)) AS spin_ss,
           SUM((d.eps_at_critical - m.eps_mean) * (d.eps_at_critical - m.eps_mean)) AS eps_ss
    FROM done AS d JOIN moments AS m ON m.sweep = d.sweep AND m.point = d.point
    GROUP BY d.sweep, d.point
)
SELECT g.sweep AS sweep, g.point AS point, g.core_radius AS core_radius,
       g.shell_cohesion AS shell_cohesion, g.interface_cohesion AS interface_cohesion,
       g.core_cohesion AS core_cohesion, g.particles AS particles,
       (SELECT COUNT(*) FROM critical_spins AS c WHERE c.sweep = g.sweep AND c.point = g.point)
           AS replicates,
       COALESCE(m.n, 0) AS n,
       m.spin_mean AS critical_spin_mean,
       CASE WHEN m.n > 1 THEN sqrt(q.spin_ss / (m.n - 1)) END AS critical_spin_std,
       CASE WHEN m.n > 1 THEN sqrt(q.spin_ss / (m.n - 1) / m.n) END AS critical_spin_stderr,
       m.spin_min AS critical_spin_min, m.spin_max AS critical_spin_max,
       m.eps_mean AS eps_at_critical_mean,
       CASE WHEN m.n > 1 THEN sqrt(q.eps_ss / (m.n - 1)) END AS eps_at_critical_std,
       CASE WHEN m.n > 1 THEN sqrt(q.eps_ss / (m.n - 1) / m.n) END AS eps_at_critical_stderr,
       m.eps_min AS eps_at_critical_min, m.eps_max AS eps_at_critical_max,
       COALESCE(m.lower_bounds, 0) AS lower_bounds
FROM groups AS g
LEFT JOIN moments AS m ON m.sweep = g.sweep AND m.point = g.point
LEFT JOIN squares AS q ON q.sweep = g.sweep AND q.point = g.point;
)sql";

// Version 3: a result that is not a measurement is marked and left out of the statistics:
// results.failed_in_first_hold (the body started above its critical spin), and the view's
// `measurement` (1 for a completed run that did not fail in its first hold; 0 for those and
// for runs the engine stopped with an error); critical_spin_stats counts only measurements
// and says how many runs it left out.
const char* const kSchemaV3 = R"sql(
ALTER TABLE results ADD COLUMN failed_in_first_hold INTEGER;
UPDATE results SET failed_in_first_hold = json_extract(result, '$.failed_in_first_hold');
DROP VIEW critical_spin_stats;
DROP VIEW critical_spins;
CREATE VIEW critical_spins AS
SELECT l.sweep                     AS sweep,
       r.run_id                    AS run_id,
       r.core_radius               AS core_radius,
       r.shell_cohesion            AS shell_cohesion,
       r.interface_cohesion        AS interface_cohesion,
       r.core_cohesion             AS core_cohesion,
       r.particles                 AS particles,
       r.seed                      AS seed,
       l.replicate                 AS replicate,
       s.critical_spin             AS critical_spin,
       s.critical_spin_lower_bound AS critical_spin_lower_bound,
       s.lower_bound_reason        AS lower_bound_reason,
       CASE WHEN s.run_id IS NULL THEN NULL
            ELSE (s.status IS 'completed' AND COALESCE(s.failed_in_first_hold, 0) = 0) END
                                   AS measurement,
       s.eps_at_critical           AS eps_at_critical,
       s.critical_hold             AS critical_hold,
       s.creep_onset_hold          AS creep_onset_hold,
       s.failure_hold              AS failure_hold,
       s.failure_mode              AS failure_mode,
       s.final_mass_fraction       AS final_mass_fraction,
       r.status                    AS status,
       s.state_digest              AS state_digest,
       COALESCE(l.point, json_object('core_radius', r.core_radius,
                                     'cohesion.shell', r.shell_cohesion,
                                     'cohesion.interface', r.interface_cohesion,
                                     'cohesion.core', r.core_cohesion,
                                     'particles', r.particles)) AS point
FROM sweep_runs AS l
JOIN runs AS r ON r.run_id = l.run_id
LEFT JOIN results AS s ON s.run_id = r.run_id;
CREATE VIEW critical_spin_stats AS
WITH done AS (
    SELECT * FROM critical_spins
    WHERE status = 'done' AND critical_spin IS NOT NULL AND measurement = 1
),
groups AS (
    SELECT sweep, point,
           MIN(core_radius) AS core_radius, MIN(shell_cohesion) AS shell_cohesion,
           MIN(interface_cohesion) AS interface_cohesion, MIN(core_cohesion) AS core_cohesion,
           MIN(particles) AS particles
    FROM critical_spins GROUP BY sweep, point
),
moments AS (
    SELECT sweep, point, COUNT(*) AS n,
           AVG(critical_spin) AS spin_mean, MIN(critical_spin) AS spin_min,
           MAX(critical_spin) AS spin_max,
           AVG(eps_at_critical) AS eps_mean, MIN(eps_at_critical) AS eps_min,
           MAX(eps_at_critical) AS eps_max,
           SUM(critical_spin_lower_bound) AS lower_bounds
    FROM done GROUP BY sweep, point
),
squares AS (
    SELECT d.sweep, d.point,
           SUM((d.critical_spin - m.spin_mean) * (d.critical_spin - m.spin_mean)) AS spin_ss,
           SUM((d.eps_at_critical - m.eps_mean) * (d.eps_at_critical - m.eps_mean)) AS eps_ss
    FROM done AS d JOIN moments AS m ON m.sweep = d.sweep AND m.point = d.point
    GROUP BY d.sweep, d.point
)
SELECT g.sweep AS sweep, g.point AS point, g.core_radius AS core_radius,
       g.shell_cohesion AS shell_cohesion, g.interface_cohesion AS interface_cohesion,
       g.core_cohesion AS core_cohesion, g.particles AS particles,
       (SELECT COUNT(*) FROM critical_spins AS c WHERE c.sweep = g.sweep AND c.point = g.point)
           AS replicates,
       COALESCE(m.n, 0) AS n,
       m.spin_mean AS critical_spin_mean,
       CASE WHEN m.n > 1 THEN sqrt(q.spin_ss / (m.n - 1)) END AS critical_spin_std,
       CASE WHEN m.n > 1 THEN sqrt(q.spin_ss / (m.n - 1) / m.n) END AS critical_spin_stderr,
       m.spin_min AS critical_spin_min, m.spin_max AS critical_spin_max,
       m.eps_mean AS eps_at_critical_mean,
       CASE WHEN m.n > 1 THEN sqrt(q.eps_ss / (m.n - 1)) END AS eps_at_critical_std,
       CASE WHEN m.n > 1 THEN sqrt(q.eps_ss / (m.n - 1) / m.n) END AS eps_at_critical_stderr,
       m.eps_min AS eps_at_critical_min, m.eps_max AS eps_at_critical_max,
       COALESCE(m.lower_bounds, 0) AS lower_bounds,
       (SELECT COUNT(*) FROM critical_spins AS c
        WHERE c.sweep = g.sweep AND c.point = g.point AND c.measurement = 0) AS not_measurements
FROM groups AS g
LEFT JOIN moments AS m ON m.sweep = g.sweep AND m.point = g.point
LEFT JOIN squares AS q ON q.sweep = g.sweep AND q.point = g.point;
)sql";

// Version 4: results and holds are STRICT tables, so the database itself refuses a value of
// the wrong type (TEXT in a REAL column: a result.json's "critical_spin": "abc" was once
// stored as text), as collect's strict reading does before it. SQLite cannot make a table
// STRICT in place: each is made anew, filled, the old one dropped and the new one renamed
// (legacy_alter_table keeps the views, which name the table, as they are). A value of the
// wrong type recorded before (by a collect of version 2) stops this step, naming the column
// (db/README.md says how to remove that run's result).
const char* const kSchemaV4 = R"sql(
PRAGMA legacy_alter_table = ON;
CREATE TABLE results_strict (
    run_id                    TEXT PRIMARY KEY REFERENCES runs (run_id),
    status                    TEXT,
    stop_reason               TEXT,
    failed                    INTEGER,
    failure_mode              TEXT,
    critical_spin             REAL,
    critical_hold             INTEGER,
    eps_at_critical           REAL,
    failure_hold              INTEGER,
    final_mass_fraction       REAL,
    fragments                 INTEGER,
    escaped                   INTEGER,
    steps                     INTEGER,
    wall_seconds              REAL,
    state_digest              TEXT,
    version                   TEXT,
    model_version             TEXT,
    result                    TEXT NOT NULL,
    recorded                  REAL NOT NULL,
    critical_spin_lower_bound INTEGER,
    lower_bound_reason        TEXT,
    creep_onset_hold          INTEGER,
    failed_in_first_hold      INTEGER
) STRICT;
INSERT INTO results_strict
    (run_id, status, stop_reason, failed, failure_mode, critical_spin, critical_hold,
     eps_at_critical, failure_hold, final_mass_fraction, fragments, escaped, steps,
     wall_seconds, state_digest, version, model_version, result, recorded,
     critical_spin_lower_bound, lower_bound_reason, creep_onset_hold, failed_in_first_hold)
SELECT run_id, status, stop_reason, failed, failure_mode, critical_spin, critical_hold,
       eps_at_critical, failure_hold, final_mass_fraction, fragments, escaped, steps,
       wall_seconds, state_digest, version, model_version, result, recorded,
       critical_spin_lower_bound, lower_bound_reason, creep_onset_hold, failed_in_first_hold
FROM results;
DROP TABLE results;
ALTER TABLE results_strict RENAME TO results;
CREATE TABLE holds_strict (
    run_id        TEXT NOT NULL REFERENCES runs (run_id),
    hold          INTEGER NOT NULL,
    time          REAL,
    imposed_spin  REAL,
    measured_spin REAL,
    a1            REAL,
    a2            REAL,
    a3            REAL,
    eps           REAL,
    mass_fraction REAL,
    fragments     INTEGER,
    kinetic       REAL,
    elastic       REAL,
    gravitational REAL,
    max_overlap   REAL,
    contacts      INTEGER,
    PRIMARY KEY (run_id, hold)
) STRICT, WITHOUT ROWID;
INSERT INTO holds_strict SELECT * FROM holds;
DROP TABLE holds;
ALTER TABLE holds_strict RENAME TO holds;
PRAGMA legacy_alter_table = OFF;
)sql";

// Version 5: failure patterns as numbers. holds gains the pattern measures of every hold
// end (NULL for holds recorded before them); results the labels at the end of the run, at
// the critical hold and at the failure hold; the view failure_patterns gives each run's
// labels and the measures of its last hold beside its critical spin.
const char* const kSchemaV5 = R"sql(
ALTER TABLE holds ADD COLUMN disp_mean REAL;
ALTER TABLE holds ADD COLUMN disp_p90 REAL;
ALTER TABLE holds ADD COLUMN disp_core REAL;
ALTER TABLE holds ADD COLUMN disp_shell REAL;
ALTER TABLE holds ADD COLUMN core_share REAL;
ALTER TABLE holds ADD COLUMN disp_surface REAL;
ALTER TABLE holds ADD COLUMN disp_interior REAL;
ALTER TABLE holds ADD COLUMN disp_subsurface REAL;
ALTER TABLE holds ADD COLUMN disp_inner REAL;
ALTER TABLE holds ADD COLUMN surf_radial_eq REAL;
ALTER TABLE holds ADD COLUMN surf_radial_mid REAL;
ALTER TABLE holds ADD COLUMN surf_radial_pol REAL;
ALTER TABLE holds ADD COLUMN surf_tangential_eq REAL;
ALTER TABLE holds ADD COLUMN surf_tangential_mid REAL;
ALTER TABLE holds ADD COLUMN surf_tangential_pol REAL;
ALTER TABLE holds ADD COLUMN surf_toward_eq REAL;
ALTER TABLE holds ADD COLUMN sub_toward_eq REAL;
ALTER TABLE holds ADD COLUMN radius_eq REAL;
ALTER TABLE holds ADD COLUMN radius_pol REAL;
ALTER TABLE holds ADD COLUMN dent REAL;
ALTER TABLE holds ADD COLUMN lost_fraction REAL;
ALTER TABLE holds ADD COLUMN lost_low_lat REAL;
ALTER TABLE holds ADD COLUMN largest_fragment REAL;
ALTER TABLE results ADD COLUMN failure_pattern TEXT;
ALTER TABLE results ADD COLUMN pattern_at_critical TEXT;
ALTER TABLE results ADD COLUMN pattern_at_failure TEXT;
UPDATE results SET
    failure_pattern = json_extract(result, '$.failure_pattern'),
    pattern_at_critical = json_extract(result, '$.pattern_at_critical'),
    pattern_at_failure = json_extract(result, '$.pattern_at_failure');
CREATE VIEW failure_patterns AS
SELECT c.sweep                AS sweep,
       c.run_id               AS run_id,
       c.core_radius          AS core_radius,
       c.shell_cohesion       AS shell_cohesion,
       c.interface_cohesion   AS interface_cohesion,
       c.core_cohesion        AS core_cohesion,
       c.particles            AS particles,
       c.seed                 AS seed,
       c.replicate            AS replicate,
       c.critical_spin        AS critical_spin,
       c.measurement          AS measurement,
       s.failure_pattern      AS failure_pattern,
       s.pattern_at_critical  AS pattern_at_critical,
       s.pattern_at_failure   AS pattern_at_failure,
       h.hold                 AS end_hold,
       h.disp_mean AS disp_mean,
       h.disp_p90 AS disp_p90,
       h.disp_core AS disp_core,
       h.disp_shell AS disp_shell,
       h.core_share AS core_share,
       h.disp_surface AS disp_surface,
       h.disp_interior AS disp_interior,
       h.disp_subsurface AS disp_subsurface,
       h.disp_inner AS disp_inner,
       h.surf_radial_eq AS surf_radial_eq,
       h.surf_tangential_eq AS surf_tangential_eq,
       h.surf_radial_mid AS surf_radial_mid,
       h.surf_tangential_mid AS surf_tangential_mid,
       h.surf_toward_eq AS surf_toward_eq,
       h.sub_toward_eq AS sub_toward_eq,
       h.radius_eq AS radius_eq,
       h.radius_pol AS radius_pol,
       h.dent AS dent,
       h.lost_fraction AS lost_fraction,
       h.lost_low_lat AS lost_low_lat,
       h.largest_fragment AS largest_fragment,
       c.point                AS point
FROM critical_spins AS c
LEFT JOIN results AS s ON s.run_id = c.run_id
LEFT JOIN holds AS h ON h.run_id = c.run_id
    AND h.hold = (SELECT MAX(e.hold) FROM holds AS e WHERE e.run_id = c.run_id);
)sql";

/// Seconds since the Unix epoch, from the system clock.
double system_now() {
    using namespace std::chrono;
    return duration<double>(system_clock::now().time_since_epoch()).count();
}

/// The canonical text of a JSON document (sorted keys, no spaces); `what` names it in errors.
std::string canonical_json(const std::string& text, const std::string& what) {
    try {
        return nlohmann::json::parse(text).dump();
    } catch (const nlohmann::json::exception& e) {
        throw DatabaseError(what + ": not valid JSON: " + e.what());
    }
}

std::string upper_word(const std::string& s, std::size_t& i) {
    std::string w;
    while (i < s.size() && std::isalpha(static_cast<unsigned char>(s[i])))
        w += static_cast<char>(std::toupper(static_cast<unsigned char>(s[i++])));
    return w;
}

/// Index of the first character of s at or after i that is neither blank, ';' nor comment.
std::size_t skip_blank(const std::string& s, std::size_t i, bool semicolons) {
    while (i < s.size()) {
        const char c = s[i];
        if (std::isspace(static_cast<unsigned char>(c)) || (semicolons && c == ';')) {
            ++i;
        } else if (s.compare(i, 2, "--") == 0) {
            const std::size_t e = s.find('\n', i);
            i = e == std::string::npos ? s.size() : e + 1;
        } else if (s.compare(i, 2, "/*") == 0) {
            const std::size_t e = s.find("*/", i + 2);
            i = e == std::string::npos ? s.size() : e + 2;
        } else {
            break;
        }
    }
    return i;
}

} // namespace

const std::vector<Migration>& schema_migrations() {
    static const std::vector<Migration> steps = {
        {1, "create sweeps, runs, sweep_runs, results, holds, jobs and the critical_spins view",
         kSchemaV1},
        {2, "replicates (runs.seed, sweep_runs.point and replicate), the critical spin's lower "
            "bound and onset of creep, the critical_spin_stats view",
         kSchemaV2},
        {3, "results.failed_in_first_hold; critical_spins.measurement; critical_spin_stats counts "
            "only measurements (not_measurements: the runs it left out)",
         kSchemaV3},
        {4, "results and holds as STRICT tables: a value of the wrong type is refused", kSchemaV4},
        {5, "failure patterns: the pattern measures in holds, the labels in results, the "
            "failure_patterns view",
         kSchemaV5},
    };
    return steps;
}

// --- connection, statements, transactions ---------------------------------------------

/// The connections of a Database and its lease clock.

struct detail::DatabaseImpl {
    std::string path;
    sqlite3* db = nullptr;
    mutable sqlite3* ro = nullptr; ///< read-only connection for query(), opened when first needed
    std::function<double()> now = system_now;

    DatabaseImpl() = default;
    DatabaseImpl(const DatabaseImpl&) = delete;
    DatabaseImpl& operator=(const DatabaseImpl&) = delete;
    ~DatabaseImpl() {
        if (ro)
            sqlite3_close_v2(ro);
        if (db)
            sqlite3_close_v2(db);
    }

    /// The system's word for a storage fault: the errno of SQLite's failed call, or, when it
    /// kept none, "No space left on device" if the database's filesystem is full.
    std::string storage_cause(sqlite3* c) const {
        if (const int e = sqlite3_system_errno(c); e != 0)
            return std::string(": ") + std::strerror(e);
        std::string dir = path.substr(0, path.find_last_of('/') == std::string::npos ? 0 : path.find_last_of('/'));
        struct statvfs v {};
        if (::statvfs(dir.empty() ? "." : dir.c_str(), &v) == 0 &&
            static_cast<unsigned long long>(v.f_bavail) * v.f_frsize < 65536)
            return ": No space left on device (" + std::to_string(static_cast<unsigned long long>(v.f_bavail) * v.f_frsize) +
                   " bytes free on the filesystem of " + (dir.empty() ? "." : dir) + ")";
        return "";
    }

    /// The kind of error of an SQLite result code.
    static DatabaseError::Kind error_kind(int rc) {
        switch (rc & 0xff) {
        case SQLITE_BUSY:
        case SQLITE_LOCKED: return DatabaseError::Kind::Busy;
        case SQLITE_FULL:
        case SQLITE_IOERR: return DatabaseError::Kind::Full;
        default: return DatabaseError::Kind::Other;
        }
    }

    /// Throws a DatabaseError naming the file, what was being done and SQLite's message.
    [[noreturn]] void fail(sqlite3* c, const std::string& what) const {
        std::string msg = "database " + path + ": " + what;
        if (c) {
            msg += ": ";
            msg += sqlite3_errmsg(c);
            msg += " (sqlite code " + std::to_string(sqlite3_extended_errcode(c)) + ")";
            if (error_kind(sqlite3_errcode(c)) == DatabaseError::Kind::Full)
                msg += storage_cause(c);
        }
        throw DatabaseError(msg, c ? error_kind(sqlite3_errcode(c)) : DatabaseError::Kind::Other);
    }

    /// Runs statements that return nothing.
    void exec(const std::string& sql, const std::string& what) const {
        char* err = nullptr;
        if (const int rc = sqlite3_exec(db, sql.c_str(), nullptr, nullptr, &err); rc != SQLITE_OK) {
            std::string m = err ? err : sqlite3_errmsg(db);
            sqlite3_free(err);
            if (error_kind(rc) == DatabaseError::Kind::Full)
                m += storage_cause(db);
            throw DatabaseError("database " + path + ": " + what + ": " + m, error_kind(rc));
        }
    }
};

using Impl = detail::DatabaseImpl;

namespace {

/// A prepared statement; errors name the file and what the statement was doing.
class Stmt {
public:
    Stmt(const Impl& d, sqlite3* c, const char* sql, std::string what)
        : m_d(d), m_c(c), m_what(std::move(what)) {
        if (sqlite3_prepare_v2(m_c, sql, -1, &m_st, nullptr) != SQLITE_OK)
            m_d.fail(m_c, m_what + " (preparing)");
    }
    Stmt(const Impl& d, const char* sql, std::string what) : Stmt(d, d.db, sql, std::move(what)) {}
    ~Stmt() { sqlite3_finalize(m_st); }
    Stmt(const Stmt&) = delete;
    Stmt& operator=(const Stmt&) = delete;

    Stmt& bind(int i, const std::string& v) {
        check(sqlite3_bind_text(m_st, i, v.data(), static_cast<int>(v.size()), SQLITE_TRANSIENT));
        return *this;
    }
    Stmt& bind(int i, const char* v) { return bind(i, std::string(v)); }
    Stmt& bind(int i, double v) {
        check(std::isfinite(v) ? sqlite3_bind_double(m_st, i, v) : sqlite3_bind_null(m_st, i));
        return *this;
    }
    Stmt& bind(int i, std::int64_t v) {
        check(sqlite3_bind_int64(m_st, i, v));
        return *this;
    }
    Stmt& bind(int i, int v) { return bind(i, static_cast<std::int64_t>(v)); }
    Stmt& bind_null(int i) {
        check(sqlite3_bind_null(m_st, i));
        return *this;
    }
    /// A JSON value as the closest SQL value (objects and arrays as JSON text).
    Stmt& bind(int i, const nlohmann::json& v) {
        switch (v.type()) {
        case nlohmann::json::value_t::null:
        case nlohmann::json::value_t::discarded:
            return bind_null(i);
        case nlohmann::json::value_t::boolean:
            return bind(i, std::int64_t(v.get<bool>() ? 1 : 0));
        case nlohmann::json::value_t::number_integer:
            return bind(i, v.get<std::int64_t>());
        case nlohmann::json::value_t::number_unsigned: {
            const auto u = v.get<std::uint64_t>();
            if (u <= static_cast<std::uint64_t>(std::numeric_limits<std::int64_t>::max()))
                return bind(i, static_cast<std::int64_t>(u));
            return bind(i, static_cast<double>(u));
        }
        case nlohmann::json::value_t::number_float:
            return bind(i, v.get<double>());
        case nlohmann::json::value_t::string:
            return bind(i, v.get<std::string>());
        default:
            return bind(i, v.dump());
        }
    }

    /// Next row: true if there is one.
    bool step() {
        const int rc = sqlite3_step(m_st);
        if (rc == SQLITE_ROW)
            return true;
        if (rc == SQLITE_DONE)
            return false;
        m_d.fail(m_c, m_what);
    }
    /// Runs a statement that returns no rows.
    void run() {
        while (step()) {
        }
    }
    /// Rows changed by the last run().
    int changes() const { return sqlite3_changes(m_c); }

    bool is_null(int c) const { return sqlite3_column_type(m_st, c) == SQLITE_NULL; }
    std::int64_t int64(int c) const { return sqlite3_column_int64(m_st, c); }
    int integer(int c) const { return sqlite3_column_int(m_st, c); }
    double real(int c) const { return sqlite3_column_double(m_st, c); }
    std::string text(int c) const {
        const auto* p = sqlite3_column_text(m_st, c);
        return p ? std::string(reinterpret_cast<const char*>(p),
                               static_cast<std::size_t>(sqlite3_column_bytes(m_st, c)))
                 : std::string();
    }
    /// A column as JSON: null, integer, double or string (a blob as "x'<hex>'").
    nlohmann::json value(int c) const {
        switch (sqlite3_column_type(m_st, c)) {
        case SQLITE_NULL:
            return nullptr;
        case SQLITE_INTEGER:
            return int64(c);
        case SQLITE_FLOAT:
            return real(c);
        case SQLITE_BLOB: {
            const auto* p = static_cast<const unsigned char*>(sqlite3_column_blob(m_st, c));
            const int n = sqlite3_column_bytes(m_st, c);
            static const char* hex = "0123456789ABCDEF";
            std::string s = "x'";
            for (int k = 0; k < n; ++k) {
                s += hex[p[k] >> 4];
                s += hex[p[k] & 15];
            }
            return s + "'";
        }
        default:
            return text(c);
        }
    }
    /// Every remaining row, with the column names; more than max_rows is an error.
    QueryResult table(std::size_t max_rows = std::numeric_limits<std::size_t>::max()) {
        QueryResult q;
        const int n = sqlite3_column_count(m_st);
        for (int c = 0; c < n; ++c)
            q.columns.emplace_back(sqlite3_column_name(m_st, c));
        while (step()) {
            if (q.rows.size() == max_rows)
                throw DatabaseError("database " + m_d.path + ": " + m_what + ": more than " +
                                    std::to_string(max_rows) + " rows");
            auto& row = q.rows.emplace_back();
            for (int c = 0; c < n; ++c)
                row.push_back(value(c));
        }
        return q;
    }
    sqlite3_stmt* handle() const { return m_st; }

private:
    void check(int rc) const {
        if (rc != SQLITE_OK)
            m_d.fail(m_c, m_what + " (binding)");
    }
    const Impl& m_d;
    sqlite3* m_c;
    std::string m_what;
    sqlite3_stmt* m_st = nullptr;
};

/// BEGIN IMMEDIATE ... COMMIT, rolled back if not committed. IMMEDIATE takes the write lock
/// at the start (waiting up to the busy timeout), so a read followed by a write in the same
/// transaction never sees another writer in between: that is what makes claims atomic.
class Transaction {
public:
    Transaction(const Impl& d, std::string what) : m_d(d), m_what(std::move(what)) {
        m_d.exec("BEGIN IMMEDIATE", m_what + " (beginning the transaction)");
    }
    ~Transaction() {
        if (!m_done)
            sqlite3_exec(m_d.db, "ROLLBACK", nullptr, nullptr, nullptr);
    }
    Transaction(const Transaction&) = delete;
    Transaction& operator=(const Transaction&) = delete;
    void commit() {
        m_d.exec("COMMIT", m_what + " (committing)");
        m_done = true;
    }

private:
    const Impl& m_d;
    std::string m_what;
    bool m_done = false;
};

int read_user_version(const Impl& d) {
    Stmt s(d, "PRAGMA user_version", "reading the schema version");
    return s.step() ? s.integer(0) : 0;
}

/// Brings the schema to the last version of `steps`, one transaction per step. The version
/// is read again inside each transaction, so two processes opening a new file at once
/// apply every step exactly once.
void migrate(const Impl& d, const std::vector<Migration>& steps) {
    if (steps.empty())
        throw std::invalid_argument("database: empty list of schema steps");
    for (std::size_t k = 0; k < steps.size(); ++k)
        if (steps[k].version != static_cast<int>(k) + 1)
            throw std::invalid_argument("database: schema step " + std::to_string(k) +
                                        " has version " + std::to_string(steps[k].version) +
                                        ", expected " + std::to_string(k + 1));
    const int latest = steps.back().version;
    auto newer = [&](int v) {
        return DatabaseError("database " + d.path + ": schema version " + std::to_string(v) +
                             " is newer than this rubble knows (" + std::to_string(latest) +
                             "); use a newer rubble");
    };
    int v = read_user_version(d);
    if (v > latest)
        throw newer(v);
    while (v < latest) {
        Transaction tx(d, "upgrading the schema");
        v = read_user_version(d);
        if (v > latest)
            throw newer(v);
        if (v == latest)
            break;
        const Migration& m = steps[static_cast<std::size_t>(v)];
        d.exec(m.sql, "upgrading the schema to version " + std::to_string(m.version) + " (" +
                          m.description + ")");
        d.exec("PRAGMA user_version = " + std::to_string(m.version),
               "setting the schema version to " + std::to_string(m.version));
        tx.commit();
        v = m.version;
    }
}

bool in_memory(const std::string& path) {
    return path.empty() || path == ":memory:";
}

} // namespace

// --- opening ---------------------------------------------------------------------------

Database::Database(const std::string& path) : Database(path, schema_migrations()) {}

Database::Database(const std::string& path, ReadOnly)
    : m_impl(std::make_unique<detail::DatabaseImpl>()) {
    Impl& d = *m_impl;
    d.path = path;
    if (!in_memory(path) && !std::filesystem::exists(path))
        throw DatabaseError("database " + path + ": no such file (a reading command does not create one)");
    if (sqlite3_open_v2(path.c_str(), &d.db, SQLITE_OPEN_READONLY, nullptr) != SQLITE_OK)
        d.fail(d.db, "opening read-only");
    sqlite3_extended_result_codes(d.db, 1);
    sqlite3_busy_timeout(d.db, busy_timeout_ms());
    const int v = read_user_version(d), latest = schema_migrations().back().version;
    if (v != latest)
        throw DatabaseError("database " + path + ": schema version " + std::to_string(v) +
                            (v > latest ? " is newer than this rubble knows (" + std::to_string(latest) +
                                              "); use a newer rubble"
                                        : ", this rubble reads version " + std::to_string(latest) +
                                              ": a writing command (rubble sweep collect) upgrades it"));
}

Database::Database(const std::string& path, const std::vector<Migration>& migrations)
    : m_impl(std::make_unique<detail::DatabaseImpl>()) {
    Impl& d = *m_impl;
    d.path = path;
    // SQLite says only "unable to open database file" of a file in a directory that is not there
    if (const std::filesystem::path dir = std::filesystem::path(path).parent_path();
        !in_memory(path) && !dir.empty() && !std::filesystem::is_directory(dir))
        throw DatabaseError("database " + path + ": its directory " + dir.string() +
                            " does not exist (create it first)");
    if (sqlite3_open_v2(path.c_str(), &d.db, SQLITE_OPEN_READWRITE | SQLITE_OPEN_CREATE, nullptr) !=
        SQLITE_OK)
        d.fail(d.db, "opening");
    sqlite3_extended_result_codes(d.db, 1);
    sqlite3_busy_timeout(d.db, busy_timeout_ms());
    // WAL: readers never block the writer and the writer never blocks readers. Switching a
    // new file to WAL needs a moment of exclusive access; another process doing the same at
    // that instant can make it report busy, so it is retried within the busy timeout.
    if (!in_memory(path)) {
        const auto give_up =
            std::chrono::steady_clock::now() + std::chrono::milliseconds(busy_timeout_ms());
        for (;;) {
            sqlite3_stmt* st = nullptr;
            int rc = sqlite3_prepare_v2(d.db, "PRAGMA journal_mode = WAL", -1, &st, nullptr);
            std::string mode;
            if (rc == SQLITE_OK) {
                rc = sqlite3_step(st);
                if (rc == SQLITE_ROW) {
                    const auto* p = sqlite3_column_text(st, 0);
                    mode = p ? reinterpret_cast<const char*>(p) : "";
                    rc = SQLITE_OK;
                }
            }
            sqlite3_finalize(st);
            if (rc == SQLITE_OK && mode == "wal")
                break;
            const bool busy = (rc & 0xff) == SQLITE_BUSY || (rc & 0xff) == SQLITE_LOCKED;
            if ((rc == SQLITE_OK || busy) && std::chrono::steady_clock::now() < give_up) {
                std::this_thread::sleep_for(std::chrono::milliseconds(20));
                continue;
            }
            if (rc == SQLITE_OK)
                throw DatabaseError("database " + path + ": setting WAL mode: journal mode is '" +
                                    mode + "'");
            d.fail(d.db, "setting WAL mode");
        }
    }
    // In WAL mode NORMAL never corrupts the file; a power cut may undo the last commits
    // (a claim or a result), which the leases and the run directories recover.
    d.exec("PRAGMA synchronous = NORMAL", "setting synchronous mode");
    d.exec("PRAGMA foreign_keys = ON", "enabling foreign keys");
    migrate(d, migrations);
}

Database::~Database() = default;
Database::Database(Database&&) noexcept = default;
Database& Database::operator=(Database&&) noexcept = default;

const std::string& Database::path() const {
    return m_impl->path;
}

int Database::schema_version() const {
    return read_user_version(*m_impl);
}

std::string Database::journal_mode() const {
    Stmt s(*m_impl, "PRAGMA journal_mode", "reading the journal mode");
    return s.step() ? s.text(0) : std::string();
}

void Database::set_clock(std::function<double()> now) {
    if (!now)
        throw std::invalid_argument("Database::set_clock: empty clock");
    m_impl->now = std::move(now);
}

// --- sweeps ------------------------------------------------------------------------------

void Database::add_sweep(const std::string& name, const std::string& spec_json,
                         const std::vector<PlannedRun>& runs, bool replace) {
    const Impl& d = *m_impl;
    if (name.empty())
        throw std::invalid_argument("add_sweep: empty sweep name");
    const std::string spec = canonical_json(spec_json, "sweep '" + name + "': spec");
    // The runs in sweep order, each once (a point listed twice is one run).
    std::vector<const PlannedRun*> planned;
    std::set<std::string> seen;
    for (const PlannedRun& r : runs) {
        if (r.run_id.empty())
            throw std::invalid_argument("sweep '" + name + "': a run without run_id");
        if (seen.insert(r.run_id).second)
            planned.push_back(&r);
    }
    const std::string what = "adding sweep '" + name + "'";
    Transaction tx(d, what);
    const double now = d.now();

    std::optional<std::string> old_spec;
    {
        Stmt s(d, "SELECT spec FROM sweeps WHERE name = ?1", what + ": reading the sweep");
        s.bind(1, name);
        if (s.step())
            old_spec = s.text(0);
    }
    if (old_spec) {
        std::vector<std::string> old_runs;
        Stmt s(d, "SELECT run_id FROM sweep_runs WHERE sweep = ?1 ORDER BY position",
               what + ": reading its runs");
        s.bind(1, name);
        while (s.step())
            old_runs.push_back(s.text(0));
        bool same_runs = old_runs.size() == planned.size();
        for (std::size_t k = 0; same_runs && k < planned.size(); ++k)
            same_runs = old_runs[k] == planned[k]->run_id;
        if (*old_spec == spec && same_runs)
            return; // known: nothing to do (rolled back)
        if (!replace)
            throw DatabaseError(
                "database " + d.path + ": sweep '" + name + "' is already recorded with " +
                (*old_spec != spec
                     ? std::string("a different spec")
                     : "the same spec but different runs (" + std::to_string(old_runs.size()) +
                           " recorded, " + std::to_string(planned.size()) +
                           " now; model version changed?)") +
                "; give it another name or replace it (rubble sweep run --replace: the "
                "results of runs the new spec still lists are kept)");
        Stmt u(d, "UPDATE sweeps SET spec = ?2, updated = ?3 WHERE name = ?1",
               what + ": replacing its spec");
        u.bind(1, name).bind(2, spec).bind(3, now).run();
        Stmt del(d, "DELETE FROM sweep_runs WHERE sweep = ?1", what + ": unlinking its runs");
        del.bind(1, name).run();
    } else {
        Stmt ins(d, "INSERT INTO sweeps (name, spec, created, updated) VALUES (?1, ?2, ?3, ?3)",
                 what);
        ins.bind(1, name).bind(2, spec).bind(3, now).run();
    }

    Stmt find(d, "SELECT scene FROM runs WHERE run_id = ?1", what + ": looking up a run");
    Stmt ins(d,
             "INSERT INTO runs (run_id, scene, run_dir, core_radius, shell_cohesion, "
             "interface_cohesion, core_cohesion, particles, status, attempts, created, seed) "
             "VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8, 'pending', 0, ?9, ?10)",
             what + ": inserting a run");
    Stmt link(d,
              "INSERT INTO sweep_runs (sweep, run_id, position, point, replicate) "
              "VALUES (?1, ?2, ?3, ?4, ?5)",
              what + ": linking a run");
    int position = 0;
    for (const PlannedRun* r : planned) {
        const std::string scene = canonical_json(r->scene_json, "run " + r->run_id + ": scene");
        sqlite3_reset(find.handle());
        find.bind(1, r->run_id);
        const bool known = find.step();
        const std::string known_scene = known ? find.text(0) : std::string();
        sqlite3_reset(find.handle());
        if (known) {
            // Known (another sweep, or an earlier version of this one): one run. Its run
            // directory stays the one it was first given (its checkpoints are there).
            if (known_scene != scene)
                throw DatabaseError("database " + d.path + ": sweep '" + name + "': run " +
                                    r->run_id +
                                    " is recorded with a different scene (same run_id)");
        } else {
            sqlite3_reset(ins.handle());
            ins.bind(1, r->run_id)
                .bind(2, scene)
                .bind(3, r->run_dir)
                .bind(4, r->core_radius)
                .bind(5, r->shell_cohesion)
                .bind(6, r->interface_cohesion)
                .bind(7, r->core_cohesion)
                .bind(8, r->particles)
                .bind(9, now)
                .bind(10, r->seed)
                .run();
        }
        sqlite3_reset(link.handle());
        link.bind(1, name).bind(2, r->run_id).bind(3, position++);
        if (r->point_json.empty())
            link.bind_null(4);
        else
            link.bind(4, canonical_json(r->point_json, "run " + r->run_id + ": point"));
        link.bind(5, r->replicate).run();
    }
    tx.commit();
}

std::vector<std::string> Database::sweeps() const {
    Stmt s(*m_impl, "SELECT name FROM sweeps ORDER BY name", "listing the sweeps");
    std::vector<std::string> out;
    while (s.step())
        out.push_back(s.text(0));
    return out;
}

std::optional<std::string> Database::sweep_spec(const std::string& name) const {
    Stmt s(*m_impl, "SELECT spec FROM sweeps WHERE name = ?1",
           "reading the spec of sweep '" + name + "'");
    s.bind(1, name);
    if (!s.step())
        return std::nullopt;
    return s.text(0);
}

// --- claims and leases ---------------------------------------------------------------------

std::optional<Claim> Database::claim_run(const std::string& sweep, const std::string& worker,
                                         double lease_seconds, int max_attempts,
                                         const std::vector<std::string>& skip) {
    const Impl& d = *m_impl;
    if (worker.empty())
        throw std::invalid_argument("claim_run: empty worker name");
    if (!(lease_seconds > 0.0))
        throw std::invalid_argument("claim_run: lease_seconds must be > 0, got " +
                                    std::to_string(lease_seconds));
    if (max_attempts < 1)
        throw std::invalid_argument("claim_run: max_attempts must be >= 1, got " +
                                    std::to_string(max_attempts));
    const std::string what = "claiming a run of sweep '" + sweep + "' for " + worker;
    Transaction tx(d, what);
    const double now = d.now();
    {
        Stmt s(d, "SELECT 1 FROM sweeps WHERE name = ?1", what);
        s.bind(1, sweep);
        if (!s.step())
            throw DatabaseError("database " + d.path + ": " + what + ": no sweep named '" + sweep +
                                "'");
    }
    // A run whose workers died max_attempts times is not handed out again.
    {
        Stmt s(d,
               "UPDATE runs SET status = 'failed', "
               "error = 'lease of worker ' || lease_holder || ' expired on attempt ' || "
               "attempts || ' of ' || ?3 || ' (the worker died or hung)', "
               "lease_holder = NULL, lease_expiry = NULL "
               "WHERE status = 'running' AND lease_expiry <= ?2 AND attempts >= ?3 "
               "AND run_id IN (SELECT run_id FROM sweep_runs WHERE sweep = ?1)",
               what + ": failing runs whose leases expired too often");
        s.bind(1, sweep).bind(2, now).bind(3, max_attempts).run();
    }
    std::optional<Claim> c;
    {
        std::string skipped;
        for (std::size_t k = 0; k < skip.size(); ++k)
            skipped += (k ? ", ?" : " AND r.run_id NOT IN (?") + std::to_string(k + 4);
        if (!skip.empty())
            skipped += ")";
        const std::string sql =
            "SELECT r.run_id, r.scene, r.run_dir, r.attempts FROM sweep_runs AS l "
            "JOIN runs AS r ON r.run_id = l.run_id WHERE l.sweep = ?1 AND ("
            "(r.status = 'running' AND r.lease_expiry <= ?2) OR r.status = 'pending' OR "
            "(r.status = 'failed' AND r.attempts < ?3))" +
            skipped +
            " ORDER BY CASE r.status WHEN 'running' THEN 0 WHEN 'pending' THEN 1 ELSE 2 END, "
            "l.position LIMIT 1";
        Stmt s(d, sql.c_str(), what + ": choosing a run");
        s.bind(1, sweep).bind(2, now).bind(3, max_attempts);
        for (std::size_t k = 0; k < skip.size(); ++k)
            s.bind(static_cast<int>(k) + 4, skip[k]);
        if (s.step())
            c = Claim{s.text(0), s.text(1), s.text(2), s.integer(3) + 1};
    }
    if (c) {
        Stmt u(d,
               "UPDATE runs SET status = 'running', lease_holder = ?2, lease_expiry = ?3, "
               "attempts = attempts + 1, started = ?4 WHERE run_id = ?1",
               what + ": taking the lease of run " + c->run_id);
        u.bind(1, c->run_id).bind(2, worker).bind(3, now + lease_seconds).bind(4, now).run();
    }
    tx.commit();
    return c;
}

bool Database::heartbeat(const std::string& run_id, const std::string& worker,
                         double lease_seconds) {
    const Impl& d = *m_impl;
    if (!(lease_seconds > 0.0))
        throw std::invalid_argument("heartbeat: lease_seconds must be > 0, got " +
                                    std::to_string(lease_seconds));
    const std::string what = "extending the lease of run " + run_id + " for " + worker;
    Transaction tx(d, what);
    Stmt s(d,
           "UPDATE runs SET lease_expiry = ?3 "
           "WHERE run_id = ?1 AND status = 'running' AND lease_holder = ?2",
           what);
    s.bind(1, run_id).bind(2, worker).bind(3, d.now() + lease_seconds).run();
    const bool held = s.changes() == 1;
    tx.commit();
    return held;
}

void Database::finish_run(const std::string& run_id, const std::string& worker,
                          const nlohmann::json& result, const std::vector<HoldRecord>& holds) {
    const Impl& d = *m_impl;
    const std::string what = "recording the result of run " + run_id;
    if (!result.is_object())
        throw DatabaseError("database " + d.path + ": " + what + ": result is not a JSON object");
    if (result.contains("run_id") && result["run_id"] != run_id)
        throw DatabaseError("database " + d.path + ": " + what + ": the result is of run " +
                            result["run_id"].dump());
    Transaction tx(d, what);
    const double now = d.now();
    {
        Stmt s(d, "SELECT 1 FROM runs WHERE run_id = ?1", what);
        s.bind(1, run_id);
        if (!s.step())
            throw DatabaseError("database " + d.path + ": " + what + ": no such run");
    }
    // result.json's fields, each in its column (absent: NULL); the whole text in `result`.
    static const char* const kFields[] = {
        "status",        "stop_reason",     "failed",       "failure_mode",        "critical_spin",
        "critical_hold", "eps_at_critical", "failure_hold", "final_mass_fraction", "fragments",
        "escaped",       "steps",           "wall_seconds", "state_digest",        "version",
        "model_version", "critical_spin_lower_bound", "lower_bound_reason", "creep_onset_hold",
        "failed_in_first_hold", "failure_pattern", "pattern_at_critical", "pattern_at_failure"};
    constexpr int kNumFields = sizeof(kFields) / sizeof(kFields[0]);
    std::string cols = "run_id", params = "?1";
    for (int k = 0; k < kNumFields; ++k) {
        cols += std::string(", ") + kFields[k];
        params += ", ?" + std::to_string(k + 2);
    }
    cols += ", result, recorded";
    params += ", ?" + std::to_string(kNumFields + 2) + ", ?" + std::to_string(kNumFields + 3);
    const std::string sql = "INSERT OR REPLACE INTO results (" + cols + ") VALUES (" + params + ")";
    {
        Stmt s(d, sql.c_str(), what + ": results row");
        s.bind(1, run_id);
        for (int k = 0; k < kNumFields; ++k) {
            const auto it = result.find(kFields[k]);
            if (it == result.end())
                s.bind_null(k + 2);
            else
                s.bind(k + 2, *it);
        }
        s.bind(kNumFields + 2, result.dump()).bind(kNumFields + 3, now).run();
    }
    {
        Stmt s(d, "DELETE FROM holds WHERE run_id = ?1", what + ": clearing old holds");
        s.bind(1, run_id).run();
    }
    {
        std::string hold_cols = "run_id", hold_params = "?1";
        for_each_hold_column([&](std::size_t k, const char* name, auto) {
            hold_cols += std::string(", ") + name;
            hold_params += ", ?" + std::to_string(k + 2);
        });
        const std::string hold_sql = "INSERT INTO holds (" + hold_cols + ") VALUES (" + hold_params + ")";
        Stmt s(d, hold_sql.c_str(), what + ": holds");
        for (const HoldRecord& h : holds) {
            sqlite3_reset(s.handle());
            s.bind(1, run_id);
            for_each_hold_column([&](std::size_t k, const char*, auto member) {
                using M = std::remove_reference_t<decltype(h.*member)>;
                if constexpr (std::is_integral_v<M>)
                    s.bind(int(k) + 2, static_cast<std::int64_t>(h.*member));
                else
                    s.bind(int(k) + 2, h.*member);
            });
            s.run();
        }
    }
    {
        Stmt s(d,
               "UPDATE runs SET status = 'done', lease_holder = NULL, lease_expiry = NULL, "
               "error = NULL, finished = ?2, finished_by = ?3 WHERE run_id = ?1",
               what + ": marking it done");
        s.bind(1, run_id).bind(2, now).bind(3, worker).run();
    }
    tx.commit();
}

bool Database::fail_run(const std::string& run_id, const std::string& worker,
                        const std::string& error_text) {
    const Impl& d = *m_impl;
    const std::string what = "recording the failure of run " + run_id + " by " + worker;
    Transaction tx(d, what);
    Stmt s(d,
           "UPDATE runs SET status = 'failed', error = ?3, lease_holder = NULL, "
           "lease_expiry = NULL, finished = ?4, finished_by = ?2 "
           "WHERE run_id = ?1 AND status = 'running' AND lease_holder = ?2",
           what);
    s.bind(1, run_id).bind(2, worker).bind(3, error_text).bind(4, d.now()).run();
    const bool held = s.changes() == 1;
    tx.commit();
    return held;
}

bool Database::record_failure(const std::string& run_id, const std::string& by,
                              const std::string& error_text) {
    const Impl& d = *m_impl;
    const std::string what = "recording the failure of run " + run_id + " collected by " + by;
    Transaction tx(d, what);
    const double now = d.now();
    Stmt s(d,
           "UPDATE runs SET status = 'failed', error = ?3, lease_holder = NULL, "
           "lease_expiry = NULL, finished = ?4, finished_by = ?2 "
           "WHERE run_id = ?1 AND status != 'done' "
           "AND NOT (status = 'running' AND lease_expiry > ?4)",
           what);
    s.bind(1, run_id).bind(2, by).bind(3, error_text).bind(4, now).run();
    const bool changed = s.changes() == 1;
    tx.commit();
    return changed;
}

bool Database::release_run(const std::string& run_id, const std::string& worker,
                           const std::string& note) {
    const Impl& d = *m_impl;
    const std::string what = "releasing run " + run_id + " by " + worker;
    Transaction tx(d, what);
    Stmt s(d,
           "UPDATE runs SET status = 'pending', attempts = max(attempts - 1, 0), "
           "lease_holder = NULL, lease_expiry = NULL, "
           "error = CASE WHEN ?3 = '' THEN error ELSE ?3 END "
           "WHERE run_id = ?1 AND status = 'running' AND lease_holder = ?2",
           what);
    s.bind(1, run_id).bind(2, worker).bind(3, note).run();
    const bool held = s.changes() == 1;
    tx.commit();
    return held;
}

// --- queries -------------------------------------------------------------------------------

SweepStatus Database::sweep_status(const std::string& name) const {
    const Impl& d = *m_impl;
    const std::string what = "reading the status of sweep '" + name + "'";
    if (!sweep_spec(name))
        throw DatabaseError("database " + d.path + ": " + what + ": no sweep named '" + name + "'");
    SweepStatus st;
    st.sweep = name;
    Stmt s(d,
           "SELECT r.run_id, r.status, r.attempts, r.error, r.lease_holder, r.lease_expiry, "
           "r.run_dir FROM sweep_runs AS l JOIN runs AS r ON r.run_id = l.run_id "
           "WHERE l.sweep = ?1 ORDER BY l.position",
           what);
    s.bind(1, name);
    while (s.step()) {
        RunStatus r{s.text(0), s.text(1), s.integer(2),
                    s.text(3), s.text(4), s.is_null(5) ? 0.0 : s.real(5),
                    s.text(6)};
        st.add(std::move(r));
    }
    return st;
}

void SweepStatus::add(RunStatus r) {
    if (r.status == "pending")
        ++pending;
    else if (r.status == "running")
        ++running;
    else if (r.status == "done")
        ++done;
    else
        ++failed;
    runs.push_back(std::move(r));
}

bool Database::has_result(const std::string& run_id) const {
    Stmt s(*m_impl, "SELECT 1 FROM results WHERE run_id = ?1",
           "looking up the result of run " + run_id);
    s.bind(1, run_id);
    return s.step();
}

std::optional<nlohmann::json> Database::result(const std::string& run_id) const {
    const std::string what = "reading the result of run " + run_id;
    Stmt s(*m_impl, "SELECT result FROM results WHERE run_id = ?1", what);
    s.bind(1, run_id);
    if (!s.step())
        return std::nullopt;
    try {
        return nlohmann::json::parse(s.text(0));
    } catch (const nlohmann::json::exception& e) {
        throw DatabaseError("database " + m_impl->path + ": " + what + ": not JSON: " + e.what());
    }
}

std::vector<HoldRecord> Database::holds(const std::string& run_id) const {
    std::string cols;
    for_each_hold_column([&](std::size_t k, const char* name, auto) {
        if (k) cols += ", ";
        cols += name;
    });
    const std::string sql = "SELECT " + cols + " FROM holds WHERE run_id = ?1 ORDER BY hold";
    Stmt s(*m_impl, sql.c_str(), "reading the holds of run " + run_id);
    s.bind(1, run_id);
    std::vector<HoldRecord> out;
    while (s.step()) {
        HoldRecord h;
        for_each_hold_column([&](std::size_t k, const char*, auto member) {
            using M = std::remove_reference_t<decltype(h.*member)>;
            if constexpr (std::is_integral_v<M>)
                h.*member = static_cast<M>(s.int64(int(k)));
            else
                h.*member = s.real(int(k));
        });
        out.push_back(h);
    }
    return out;
}

QueryResult Database::failure_patterns(const std::string& sweep) const {
    Stmt s(*m_impl,
           "SELECT * FROM failure_patterns WHERE sweep = ?1 ORDER BY core_radius, core_cohesion, "
           "interface_cohesion, shell_cohesion, point, replicate, run_id",
           "reading the failure patterns of sweep '" + sweep + "'");
    s.bind(1, sweep);
    return s.table();
}

QueryResult Database::critical_spins(const std::string& sweep) const {
    Stmt s(*m_impl,
           "SELECT * FROM critical_spins WHERE sweep = ?1 ORDER BY core_radius, core_cohesion, "
           "interface_cohesion, shell_cohesion, point, replicate, run_id",
           "reading the critical spins of sweep '" + sweep + "'");
    s.bind(1, sweep);
    return s.table();
}

QueryResult Database::critical_spin_stats(const std::string& sweep) const {
    Stmt s(*m_impl,
           "SELECT * FROM critical_spin_stats WHERE sweep = ?1 ORDER BY core_radius, "
           "core_cohesion, interface_cohesion, shell_cohesion, point",
           "reading the critical-spin statistics of sweep '" + sweep + "'");
    s.bind(1, sweep);
    return s.table();
}

QueryResult Database::query(const std::string& sql, const QueryLimits& limits) const {
    const Impl& d = *m_impl;
    auto refuse = [&](const std::string& why) -> DatabaseError {
        return DatabaseError("database " + d.path + ": query refused: " + why + ": " + sql);
    };
    std::size_t i = skip_blank(sql, 0, false);
    const std::string first = upper_word(sql, i);
    static const std::set<std::string> kReading = {"SELECT", "WITH", "VALUES", "EXPLAIN", "PRAGMA"};
    if (!kReading.count(first))
        throw refuse("only SELECT, WITH, VALUES, EXPLAIN and PRAGMA statements are allowed");
    sqlite3* c = d.db;
    if (!in_memory(d.path)) {
        // A read-only connection: even a statement SQLite thinks reads (PRAGMA query_only,
        // PRAGMA optimize) cannot change the file through it.
        if (!d.ro) {
            if (sqlite3_open_v2(d.path.c_str(), &d.ro, SQLITE_OPEN_READONLY, nullptr) !=
                SQLITE_OK) {
                sqlite3* bad = d.ro;
                d.ro = nullptr;
                std::string m = bad ? sqlite3_errmsg(bad) : "out of memory";
                sqlite3_close_v2(bad);
                throw DatabaseError("database " + d.path + ": opening read-only: " + m);
            }
            sqlite3_busy_timeout(d.ro, busy_timeout_ms());
        }
        c = d.ro;
    }
    sqlite3_stmt* raw = nullptr;
    const char* tail = nullptr;
    if (sqlite3_prepare_v2(c, sql.c_str(), static_cast<int>(sql.size()), &raw, &tail) !=
        SQLITE_OK) {
        sqlite3_finalize(raw);
        d.fail(c, "preparing the query: " + sql);
    }
    sqlite3_finalize(raw);
    if (tail && skip_blank(sql, static_cast<std::size_t>(tail - sql.c_str()), true) < sql.size())
        throw refuse("one statement only");
    Stmt s(d, c, sql.c_str(), "running the query: " + sql);
    if (!sqlite3_stmt_readonly(s.handle()))
        throw refuse("the statement would write");
    // A statement reads without end (an endless recursive WITH) or makes values of any size
    // (randomblob(1e9)): it is stopped at limits.seconds, a value is at most
    // limits.value_bytes long and the result at most limits.rows rows.
    using Clock = std::chrono::steady_clock;
    const Clock::time_point deadline =
        Clock::now() + std::chrono::duration_cast<Clock::duration>(
                           std::chrono::duration<double>(limits.seconds));
    const auto past_deadline = [](void* end) -> int {
        return Clock::now() > *static_cast<const Clock::time_point*>(end) ? 1 : 0;
    };
    sqlite3_progress_handler(c, 1000, past_deadline,
                             const_cast<void*>(static_cast<const void*>(&deadline)));
    const int old_length = sqlite3_limit(c, SQLITE_LIMIT_LENGTH, limits.value_bytes);
    struct Restore {
        sqlite3* c;
        int length;
        ~Restore() {
            sqlite3_progress_handler(c, 0, nullptr, nullptr);
            sqlite3_limit(c, SQLITE_LIMIT_LENGTH, length);
        }
    } restore{c, old_length};
    try {
        return s.table(limits.rows);
    } catch (const DatabaseError&) {
        if (Clock::now() > deadline) {
            char took[32];
            std::snprintf(took, sizeof took, "%g", limits.seconds);
            throw refuse(std::string("stopped after ") + took + " s");
        }
        throw;
    }
}

void Database::record_job(const std::string& sweep, const std::string& scheduler,
                          const std::string& job_id) {
    const Impl& d = *m_impl;
    const std::string what =
        "recording " + scheduler + " job " + job_id + " of sweep '" + sweep + "'";
    Transaction tx(d, what);
    Stmt s(d,
           "INSERT OR IGNORE INTO jobs (sweep, scheduler, job_id, submitted) "
           "VALUES (?1, ?2, ?3, ?4)",
           what);
    s.bind(1, sweep).bind(2, scheduler).bind(3, job_id).bind(4, d.now()).run();
    tx.commit();
}

} // namespace rubble
