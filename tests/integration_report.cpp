// Results people can look at (issue 8), with the real binary: `rubble report` of a small
// version of the demo sweep writes valid PNGs that index.html links, CSVs that match the
// database, and each run's failure-pattern labels and measures at its last hold with their
// figure; `rubble render` of one of its runs writes the sections and the displacement
// figures, whose fields are the engine's (the hold records' pattern columns), from the
// checkpoints' pattern reference or, without checkpoints, from the initial snapshot; a run's
// snapshots.xmf is well-formed XML whose DataItems name HDF5 datasets of
// the declared shapes; a run resumed from an older checkpoint, with later snapshots left
// (one of them damaged), ends with the same snapshot series as an uninterrupted run; a
// missing python module or database is named. Runs of 200 grains: seconds each.
// Replicates (issue 29), on a database built through the Database API (no simulation): the
// report's statistics over each point's replicates (report.json, the stats CSV, the table
// of index.html) are the replicates' mean and standard error, the ellipticity and
// Drucker-Prager figures are drawn where the sweep supports them, and the analytic curve is
// engine/analytic.hpp's; results with and without the failure-pattern fields.
#include "db/database.hpp"
#include "engine/analytic.hpp"
#include "engine/checkpoint.hpp"
#include "engine/h5file.hpp"
#include "pipeline/io/files.hpp"
#include "pipeline/run/run.hpp"
#include "pipeline/scene/scene.hpp"
#include "pipeline/run/snapshots.hpp"
#include "tests/support.hpp"

#include <gtest/gtest.h>

#include <fcntl.h>
#include <sys/file.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <cctype>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <functional>
#include <map>
#include <set>
#include <sstream>
#include <string>
#include <vector>

namespace rubble {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;

const std::string kBinary = RUBBLE_BINARY;

/// The demo sweep (sweeps/demo.json: core radius 0.5 and 0.7 crossed with two (interface,
/// core) pairs, plus the homogeneous 0.1 aggregate) on 200 grains with a short protocol:
/// each run fails within a few holds.
const json kSweep = json::parse(R"({
    "name": "minidemo",
    "description": "the demo sweep on 200 grains",
    "base": {
        "particles": 200,
        "cohesion": {"shell": 0.1},
        "spinup": {"omega0": 1.1, "d_omega": 0.03, "hold_time": 0.4},
        "stop": {"holds_after_failure": 1},
        "preparation": {"collapse_time": 5, "compaction_time": 1.5, "relax_time": 0.5}
    },
    "grid": {"core_radius": [0.5, 0.7]},
    "zip": {"cohesion.interface": [0.05, 0.08], "cohesion.core": [0.01, 0.07]},
    "extra": [{"core_radius": 0.0, "cohesion.interface": 0.1, "cohesion.core": 0.1}]
})");

std::string root() {
    return kBinary + "-test-runs/report";
}

/// Runs a command (argv[0] a path), stdout and stderr to files; returns the exit status.
struct Ran {
    int code = -1;
    std::string out, err;
};
Ran run(const std::vector<std::string>& args, const std::string& log_stem,
        const std::vector<std::pair<std::string, std::string>>& env = {}) {
    const pid_t pid = ::fork();
    if (pid == 0) {
        const int o = ::open((log_stem + ".out").c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
        const int e = ::open((log_stem + ".err").c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
        ::dup2(o, 1);
        ::dup2(e, 2);
        for (const auto& [k, v] : env)
            ::setenv(k.c_str(), v.c_str(), 1);
        std::vector<char*> argv;
        for (const auto& a : args)
            argv.push_back(const_cast<char*>(a.c_str()));
        argv.push_back(nullptr);
        ::execv(argv[0], argv.data());
        ::_exit(127);
    }
    int status = 0;
    ::waitpid(pid, &status, 0);
    Ran r;
    r.code = WIFEXITED(status) ? WEXITSTATUS(status) : 128 + WTERMSIG(status);
    r.out = read_file(log_stem + ".out");
    r.err = read_file(log_stem + ".err");
    return r;
}

/// The sweep and its report, shared by the tests of the file. ctest runs every test in its
/// own process (two at once with -j2), so they live in a directory named after the times of
/// the binary and of tools/plot_report.py, made under a file lock: the first process runs the sweep
/// and the report, the others find them done (`sweep run` of a finished sweep runs nothing).
class Report : public ::testing::Test {
protected:
    static std::string dir, db, report, scratch;
    static bool ready;

    static void SetUpTestSuite() {
        // the binary and the plotting script make the report
        const auto built = fs::last_write_time(kBinary).time_since_epoch().count() ^
                           fs::last_write_time(RUBBLE_SOURCE_DIR "/tools/plot_report.py")
                               .time_since_epoch()
                               .count();
        dir = root() + "/sweep-" + std::to_string(static_cast<unsigned long long>(built));
        db = dir + "/results.db";
        report = dir + "/report";
        scratch = dir + "/scratch-" + std::to_string(::getpid());
        fs::create_directories(scratch);
        const int lock = ::open((root() + "/.lock").c_str(), O_RDWR | O_CREAT, 0644);
        ::flock(lock, LOCK_EX);
        struct Unlock {
            int fd;
            ~Unlock() { ::close(fd); }
        } unlock{lock};
        for (const auto& e : fs::directory_iterator(root())) // sweeps of older builds
            if (e.path().filename().string().rfind("sweep-", 0) == 0 && e.path() != fs::path(dir))
                fs::remove_all(e.path());
        if (fs::exists(report + "/index.html")) {
            ready = true;
            return;
        }
        std::ofstream(dir + "/minidemo.json") << kSweep.dump(2) << "\n";
        const Ran s = run({kBinary, "sweep", "run", dir + "/minidemo.json", "--db", db, "--jobs",
                           "2", "--threads", "1", "--quiet"},
                          scratch + "/sweep");
        if (s.code != 0) {
            ADD_FAILURE() << "sweep run failed: " << s.out << s.err;
            return;
        }
        fs::remove_all(report);
        const Ran r = run({kBinary, "report", "--db", db, "--out", report}, scratch + "/report");
        if (r.code != 0) {
            ADD_FAILURE() << "report failed: " << r.out << r.err;
            fs::remove_all(report);
            return;
        }
        ready = true;
    }
    static void TearDownTestSuite() {
        if (!::testing::Test::HasFailure())
            fs::remove_all(scratch);
    }
    void SetUp() override { ASSERT_TRUE(ready) << "the sweep or its report failed (see above)"; }
};
std::string Report::dir, Report::db, Report::report, Report::scratch;
bool Report::ready = false;

/// PNG signature, IHDR width and height (big-endian) and file size; empty reason if valid.
std::string png_problem(const std::string& path) {
    const std::string b = read_file(path);
    const std::string sig("\x89PNG\r\n\x1a\n", 8);
    if (b.size() < 33 || b.compare(0, 8, sig) != 0)
        return "no PNG signature";
    if (b.compare(12, 4, "IHDR") != 0)
        return "first chunk is not IHDR";
    auto be32 = [&](std::size_t at) {
        return (std::uint32_t(std::uint8_t(b[at])) << 24) |
               (std::uint32_t(std::uint8_t(b[at + 1])) << 16) |
               (std::uint32_t(std::uint8_t(b[at + 2])) << 8) |
               std::uint32_t(std::uint8_t(b[at + 3]));
    };
    const std::uint32_t w = be32(16), h = be32(20);
    if (w < 300 || w > 5000 || h < 200 || h > 5000)
        return "size " + std::to_string(w) + " x " + std::to_string(h) + " out of range";
    if (b.size() < 10000)
        return "only " + std::to_string(b.size()) + " bytes";
    if (b.compare(b.size() - 8, 4, "IEND") != 0)
        return "no IEND chunk at the end";
    return "";
}

std::vector<std::vector<std::string>> read_csv(const std::string& path) {
    std::vector<std::vector<std::string>> rows;
    std::istringstream in(read_file(path));
    std::string line;
    while (std::getline(in, line))
        rows.push_back(test::csv_cells(line));
    return rows;
}

TEST_F(Report, EveryFigureIsAValidPngOfSensibleSizeAndIndexLinksIt) {
    const json data = json::parse(read_file(report + "/report.json"));
    ASSERT_EQ(data["sweeps"].size(), 1u);
    const json& figs = data["sweeps"][0]["figures"];
    for (const char* kind : {"spin_time", "strength", "radius", "mass", "patterns"})
        EXPECT_TRUE(figs.contains(kind)) << "no " << kind << " figure";
    EXPECT_EQ(figs.value("patterns", ""), "minidemo_patterns.png");
    const std::string html = read_file(report + "/index.html");
    // four cored points and a homogeneous body: the ellipticity and Drucker-Prager figures
    for (const char* kind : {"eps", "drucker_prager"})
        EXPECT_TRUE(figs.contains(kind)) << "no " << kind << " figure";
    for (const auto& [kind, file] : figs.items()) {
        const std::string f = file.get<std::string>();
        EXPECT_EQ(png_problem(report + "/" + f), "") << f;
        EXPECT_NE(html.find("<img src=\"" + f + "\""), std::string::npos) << f << " not shown";
    }
    for (const char* csv : {"minidemo_critical_spins.csv", "minidemo_eps_at_critical.csv",
                            "minidemo_critical_spin_stats.csv"})
        EXPECT_NE(html.find(std::string("href=\"") + csv + "\""), std::string::npos) << csv;
    EXPECT_NE(html.find("Ellipticity at critical spin"), std::string::npos);
}

TEST_F(Report, CsvFilesMatchTheDatabase) {
    const Database d(db);
    const QueryResult q = d.critical_spins("minidemo");
    ASSERT_EQ(q.rows.size(), 5u);
    const auto spins = read_csv(report + "/minidemo_critical_spins.csv");
    ASSERT_EQ(spins.size(), q.rows.size() + 1);
    ASSERT_EQ(spins[0], q.columns);
    auto col = [&](const std::string& name) {
        return std::size_t(std::find(q.columns.begin(), q.columns.end(), name) - q.columns.begin());
    };
    for (std::size_t i = 0; i < q.rows.size(); ++i) {
        ASSERT_EQ(spins[i + 1].size(), q.columns.size());
        for (std::size_t c = 0; c < q.columns.size(); ++c) {
            const json& v = q.rows[i][c];
            if (v.is_number_float())
                EXPECT_EQ(std::stod(spins[i + 1][c]), v.get<double>()) << q.columns[c];
            else if (v.is_string())
                EXPECT_EQ(spins[i + 1][c], v.get<std::string>()) << q.columns[c];
            else if (v.is_null())
                EXPECT_EQ(spins[i + 1][c], "") << q.columns[c];
            else
                EXPECT_EQ(spins[i + 1][c], v.dump()) << q.columns[c];
        }
        EXPECT_EQ(q.rows[i][col("status")], "done");
    }

    // the ellipticity table: one cell per run, at its strengths and core radius
    const auto eps = read_csv(report + "/minidemo_eps_at_critical.csv");
    ASSERT_GE(eps.size(), 2u);
    std::map<double, std::size_t> radius_col;
    for (std::size_t c = 3; c < eps[0].size(); ++c) {
        ASSERT_EQ(eps[0][c].rfind("R_b=", 0), 0u) << eps[0][c];
        radius_col[std::stod(eps[0][c].substr(4))] = c;
    }
    EXPECT_EQ(radius_col.size(), 3u); // 0 (homogeneous), 0.5, 0.7
    std::size_t cells = 0;
    for (std::size_t r = 1; r < eps.size(); ++r)
        for (std::size_t c = 3; c < eps[r].size(); ++c)
            cells += !eps[r][c].empty();
    EXPECT_EQ(cells, q.rows.size());
    for (const auto& row : q.rows) {
        const double sh = row[col("shell_cohesion")], in = row[col("interface_cohesion")],
                     co = row[col("core_cohesion")], rb = row[col("core_radius")];
        const auto it = std::find_if(eps.begin() + 1, eps.end(), [&](const auto& e) {
            return std::stod(e[0]) == sh && std::stod(e[1]) == in && std::stod(e[2]) == co;
        });
        ASSERT_NE(it, eps.end()) << "no row for " << sh << " " << in << " " << co;
        ASSERT_TRUE(radius_col.count(rb));
        EXPECT_EQ(std::stod((*it)[radius_col[rb]]), row[col("eps_at_critical")].get<double>());
    }
}

TEST_F(Report, ReportJsonHoldsTheDatabaseTimeSeriesAndTheDruckerPragerSpin) {
    const Database d(db);
    const json data = json::parse(read_file(report + "/report.json"));
    int homogeneous = 0;
    for (const json& r : data["sweeps"][0]["runs"]) {
        const auto holds = d.holds(r["run_id"]);
        ASSERT_FALSE(holds.empty());
        ASSERT_EQ(r["holds"]["measured_spin"].size(), holds.size());
        for (std::size_t k = 0; k < holds.size(); ++k) {
            EXPECT_EQ(r["holds"]["measured_spin"][k].get<double>(), holds[k].measured_spin);
            EXPECT_EQ(r["holds"]["mass_fraction"][k].get<double>(), holds[k].mass_fraction);
        }
        EXPECT_EQ(r["critical_hold"], d.result(r["run_id"])->at("critical_hold"));
        if (r["core_radius"].get<double>() == 0.0) {
            ++homogeneous;
            // the run's own record of the analytic spin (pipeline/run/run.cpp) is the same number
            EXPECT_EQ(r["drucker_prager_spin"].get<double>(),
                      d.result(r["run_id"])->at("analytic_drucker_prager_spin").get<double>());
        } else {
            EXPECT_TRUE(r["drucker_prager_spin"].is_null());
        }
    }
    EXPECT_EQ(homogeneous, 1);
}

const std::set<std::string> kPatternLabels = {"fission",      "shedding", "none",
                                               "surface_flow", "internal", "mixed"};

TEST_F(Report, ReportJsonAndIndexCarryTheFailurePatternOfEveryRun) {
    const Database d(db);
    const json data = json::parse(read_file(report + "/report.json"));
    const json& sw = data["sweeps"][0];
    EXPECT_EQ(sw["patterns_against"], json({"core_cohesion", "core_radius"}));
    const std::string html = read_file(report + "/index.html");
    EXPECT_NE(html.find("<th>failure mode</th><th>failure pattern</th>"), std::string::npos);
    EXPECT_NE(html.find("labels are derived from these numbers by the documented thresholds of "
                        "docs/model.md section 9.1"),
              std::string::npos);
    for (const json& r : sw["runs"]) {
        SCOPED_TRACE(r["run_id"].get<std::string>());
        const json res = *d.result(r["run_id"]);
        for (const char* k : {"failure_pattern", "pattern_at_critical", "pattern_at_failure"})
            EXPECT_EQ(r[k], res[k]) << k;
        ASSERT_TRUE(r["failure_pattern"].is_string());
        EXPECT_TRUE(kPatternLabels.count(r["failure_pattern"])) << r["failure_pattern"];
        // pattern_end is result.json's pattern.end: the last hold, its label and its measures
        ASSERT_TRUE(r["pattern_end"].is_object());
        EXPECT_EQ(r["pattern_end"], res["pattern"]["end"]);
        const auto holds = d.holds(r["run_id"]);
        ASSERT_FALSE(holds.empty());
        EXPECT_EQ(r["pattern_end"]["hold"], holds.back().hold);
        EXPECT_EQ(r["pattern_end"]["label"], r["failure_pattern"]);
        // the database's holds come from holds.csv (10 significant digits)
        EXPECT_NEAR(r["pattern_end"]["disp_surface"].get<double>(), holds.back().disp_surface,
                    1e-9);
        EXPECT_NEAR(r["pattern_end"]["lost_fraction"].get<double>(), holds.back().lost_fraction,
                    1e-9);
        const std::string mode =
            r["failure_mode"].is_string() ? r["failure_mode"].get<std::string>() : std::string();
        EXPECT_NE(html.find("<td>" + mode + "</td><td>" + r["failure_pattern"].get<std::string>() +
                            "</td>"),
                  std::string::npos);
    }
}

/// The hold record of a hold of a run from the database.
HoldRecord hold_of(const Database& d, const std::string& run_id, int hold) {
    for (const HoldRecord& h : d.holds(run_id))
        if (h.hold == hold)
            return h;
    ADD_FAILURE() << "run " << run_id << " has no hold " << hold;
    return {};
}

/// Every field of displacement.json against the engine's hold record of its hold: render's
/// field is the engine's (the snapshot's float positions: 1e-5 grain radii).
void expect_fields_match_the_engine(const Database& d, const std::string& run_id,
                                    const json& fields) {
    for (const json& f : fields) {
        SCOPED_TRACE(f["output"].get<std::string>());
        const HoldRecord h = hold_of(d, run_id, f["hold"]);
        const std::map<std::string, double> engine = {
            {"disp_mean", h.disp_mean},
            {"disp_p90", h.disp_p90},
            {"disp_core", h.disp_core},
            {"disp_shell", h.disp_shell},
            {"disp_surface", h.disp_surface},
            {"disp_interior", h.disp_interior},
            {"disp_inner", h.disp_inner},
            {"surf_radial_eq", h.surf_radial_eq},
            {"surf_radial_mid", h.surf_radial_mid},
            {"surf_radial_pol", h.surf_radial_pol},
            {"surf_tangential_eq", h.surf_tangential_eq},
            {"surf_tangential_mid", h.surf_tangential_mid},
            {"surf_tangential_pol", h.surf_tangential_pol},
            {"surf_toward_eq", h.surf_toward_eq},
            {"radius_eq", h.radius_eq},
            {"radius_pol", h.radius_pol},
            {"lost_fraction", h.lost_fraction}};
        for (const auto& [k, v] : engine)
            EXPECT_NEAR(f.at(k).get<double>(), v, 1e-5) << k;
        EXPECT_GT(h.disp_mean, 0.0);
    }
}

TEST_F(Report, RenderOfADemoRunWritesSectionsAndDisplacements) {
    const Database d(db);
    const QueryResult q = d.query("SELECT r.run_dir, r.run_id FROM runs AS r JOIN sweep_runs AS l "
                                  "ON l.run_id = r.run_id WHERE l.sweep = 'minidemo' AND "
                                  "r.core_radius = 0.5 ORDER BY r.core_cohesion LIMIT 1");
    ASSERT_EQ(q.rows.size(), 1u);
    const std::string run_dir = q.rows[0][0], run_id = q.rows[0][1];
    const std::string out = scratch + "/render";
    const Ran r = run({kBinary, "render", run_dir, "--out", out}, out);
    ASSERT_EQ(r.code, 0) << r.out << r.err;
    for (const char* f : {"section_critical.png", "section_end.png", "displacement.png"})
        EXPECT_EQ(png_problem(out + "/" + f), "") << f;
    const json spec = json::parse(read_file(out + "/render.json"));
    const json res = json::parse(read_file(run_dir + "/result.json"));
    EXPECT_EQ(spec["sections"][0]["hold"], res["critical_hold"]);
    if (res["failure_hold"].get<int>() > 0) {
        EXPECT_EQ(spec["displacement"]["hold"].get<int>(), res["failure_hold"].get<int>() - 1);
    }
    // the field at the last hold too, which result.json's failure_pattern describes
    const int last = res["holds"].get<int>() - 1;
    const bool past = spec["displacement"]["hold"].get<int>() != last;
    ASSERT_EQ(spec.contains("displacement_end"), past);
    if (past) {
        EXPECT_EQ(spec["displacement_end"]["hold"], last);
        EXPECT_EQ(png_problem(out + "/displacement_end.png"), "");
    }
    EXPECT_EQ(spec["failure_pattern"], res["failure_pattern"]);

    // the start is the checkpoints' failure-pattern reference; the fields are the engine's
    EXPECT_EQ(spec["reference"]["source"], "checkpoint");
    const json disp = json::parse(read_file(out + "/displacement.json"));
    EXPECT_EQ(disp["reference"]["source"], "checkpoint");
    EXPECT_EQ(disp["reference"]["grain_radius"].get<double>(),
              res["pattern"]["reference"]["grain_radius"].get<double>());
    EXPECT_EQ(disp["reference"]["surface_grains"], res["pattern"]["reference"]["surface_grains"]);
    ASSERT_EQ(disp["fields"].size(), past ? 2u : 1u);
    EXPECT_EQ(disp["fields"][0]["hold"], spec["displacement"]["hold"]);
    EXPECT_EQ(disp["fields"].back()["hold"], last);
    expect_fields_match_the_engine(d, run_id, disp["fields"]);

    // without checkpoints: the initial snapshot, with the body and the surface layer found
    // by the engine's rules, gives the same fields
    const std::string bare = scratch + "/bare-run";
    fs::remove_all(bare);
    fs::copy(run_dir, bare, fs::copy_options::recursive);
    fs::remove_all(bare + "/checkpoints");
    const std::string out2 = scratch + "/render-bare";
    const Ran r2 = run({kBinary, "render", bare, "--out", out2}, out2);
    ASSERT_EQ(r2.code, 0) << r2.out << r2.err;
    const json disp2 = json::parse(read_file(out2 + "/displacement.json"));
    EXPECT_EQ(disp2["reference"]["source"], "initial_snapshot");
    EXPECT_NE(disp2["reference"]["note"].get<std::string>().find("snapshots/initial.h5"),
              std::string::npos);
    EXPECT_EQ(disp2["reference"]["surface_grains"], res["pattern"]["reference"]["surface_grains"]);
    EXPECT_EQ(png_problem(out2 + "/displacement.png"), "");
    expect_fields_match_the_engine(d, run_id, disp2["fields"]);
}

TEST_F(Report, MissingPythonModulesDatabaseAndSweepAreNamed) {
    // a matplotlib that cannot be imported, first on the python path
    const std::string fake = scratch + "/fake_python_path/matplotlib";
    fs::create_directories(fake);
    std::ofstream(fake + "/__init__.py") << "raise ImportError('hidden by the test')\n";
    const Ran m = run({kBinary, "report", "--db", db, "--out", scratch + "/nompl"},
                      scratch + "/nompl", {{"PYTHONPATH", scratch + "/fake_python_path"}});
    EXPECT_EQ(m.code, 1);
    EXPECT_NE(m.err.find("module(s) missing: matplotlib"), std::string::npos) << m.err;
    EXPECT_NE(m.err.find("python3-matplotlib"), std::string::npos) << m.err;

    const Ran n = run({kBinary, "report", "--db", dir + "/none.db", "--out", scratch + "/r2"},
                      scratch + "/nodb");
    EXPECT_EQ(n.code, 1);
    EXPECT_NE(n.err.find("--db: no database at " + dir + "/none.db"), std::string::npos) << n.err;
    const Ran s =
        run({kBinary, "report", "--db", db, "--sweep", "nosuch", "--out", scratch + "/r3"},
            scratch + "/nosweep");
    EXPECT_EQ(s.code, 1);
    EXPECT_NE(s.err.find("--sweep: no sweep named 'nosuch'"), std::string::npos) << s.err;
    const Ran p = run({kBinary, "render", dir, "--out", scratch + "/r4"}, scratch + "/norun");
    EXPECT_EQ(p.code, 1);
    EXPECT_NE(p.err.find("no result.json in " + dir), std::string::npos) << p.err;
}

// --- replicates -----------------------------------------------------------------------------

/// One point of the replicate sweep: its parameters and its replicates' critical spins and
/// ellipticities (NaN: the replicate is not done), the lower-bound reason of each ("" none).
struct RepPoint {
    double core_radius, shell, interface, core;
    std::vector<double> spins, eps;
    std::vector<std::string> lower_bound;
    std::string point_json() const {
        return json{{"core_radius", core_radius},
                    {"cohesion.shell", shell},
                    {"cohesion.interface", interface},
                    {"cohesion.core", core}}
            .dump();
    }
};

const double kPending = std::nan("");

/// Four cored points (R_b 0.5, 0.7 by two strength sets) and two homogeneous bodies, three
/// packings each; one cored replicate not done, two lower bounds.
const std::vector<RepPoint> kRepPoints = {
    {0.5, 0.1, 0.05, 0.01, {1.02, 1.08, 1.11}, {0.010, 0.030, 0.026}, {"", "still_rising", ""}},
    {0.5, 0.1, 0.08, 0.07, {1.15, 1.19, 1.14}, {0.041, 0.052, 0.047}, {"", "", ""}},
    {0.7, 0.1, 0.05, 0.01, {0.98, 1.01, 0.97}, {0.020, 0.018, 0.025}, {"", "", ""}},
    {0.7, 0.1, 0.08, 0.07, {1.21, kPending, 1.26}, {0.061, kPending, 0.058}, {"", "", ""}},
    {0.0, 0.05, 0.05, 0.05, {1.10, 1.13, 1.09}, {0.031, 0.029, 0.035}, {"", "", ""}},
    {0.0, 0.1, 0.1, 0.1, {1.22, 1.25, 1.20}, {0.044, 0.050, 0.040}, {"", "", "no_failure"}},
};

std::string rep_run_id(std::size_t point, std::size_t replicate) {
    return "rep" + std::to_string(point) + "-" + std::to_string(replicate);
}

/// The failure-pattern label of a replicate's result; "" for the third replicate of every
/// point, whose result.json is of a version before the pattern measures.
std::string rep_pattern(std::size_t point, std::size_t replicate) {
    static const char* labels[] = {"fission", "shedding", "none", "surface_flow", "internal", "mixed"};
    return replicate == 2 ? "" : labels[(2 * point + replicate) % 6];
}

/// The measures of result.json's pattern.end of a replicate (made-up numbers).
json rep_pattern_end(std::size_t point, std::size_t replicate) {
    const double p = double(point), k = double(replicate);
    return {{"hold", 5},
            {"label", rep_pattern(point, replicate)},
            {"disp_core", 0.1 + 0.05 * p + 0.01 * k},
            {"disp_shell", 0.3 + 0.04 * p - 0.02 * k},
            {"disp_surface", 0.5 + 0.03 * p + 0.02 * k},
            {"disp_interior", 0.2 + 0.03 * p},
            {"surf_radial_eq", 0.2 - 0.05 * p},
            {"surf_toward_eq", 0.1 + 0.02 * p + 0.01 * k},
            {"radius_eq", 1.0 + 0.01 * p},
            {"radius_pol", 0.95 - 0.01 * p},
            {"lost_fraction", 0.001 * p + 0.002 * k},
            {"largest_fragment", 0.01 * k}};
}

/// A database of the replicate sweep "reps" (every point) and of "single" (the three
/// replicates of the first point only), built through the Database API, and its report.
class ReportReplicates : public ::testing::Test {
protected:
    static std::string dir, db, report, scratch;
    static bool ready;

    static void build_database() {
        fs::remove(db);
        Database d(db);
        std::vector<PlannedRun> all, single;
        for (std::size_t p = 0; p < kRepPoints.size(); ++p) {
            const RepPoint& pt = kRepPoints[p];
            for (std::size_t k = 0; k < pt.spins.size(); ++k) {
                PlannedRun r;
                r.run_id = rep_run_id(p, k);
                r.scene_json = json{{"point", p}, {"seed", k + 1}}.dump();
                r.run_dir = dir + "/runs/" + r.run_id;
                r.core_radius = pt.core_radius;
                r.shell_cohesion = pt.shell;
                r.interface_cohesion = pt.interface;
                r.core_cohesion = pt.core;
                r.particles = 1000;
                r.seed = std::int64_t(k + 1);
                r.point_json = pt.point_json();
                r.replicate = int(k);
                all.push_back(r);
                if (p == 0)
                    single.push_back(r);
            }
        }
        d.add_sweep("reps", R"({"replicates":3,"description":"replicates by hand"})", all);
        d.add_sweep("single", R"({"replicates":3})", single);
        for (std::size_t p = 0; p < kRepPoints.size(); ++p) {
            const RepPoint& pt = kRepPoints[p];
            for (std::size_t k = 0; k < pt.spins.size(); ++k) {
                if (std::isnan(pt.spins[k]))
                    continue;
                const bool lb = !pt.lower_bound[k].empty();
                json res = {
                    {"run_id", rep_run_id(p, k)},
                    {"status", "completed"},
                    {"failed", !lb || pt.lower_bound[k] == "still_rising"},
                    {"failure_mode", lb && pt.lower_bound[k] == "no_failure" ? json(nullptr)
                                                                             : json("shedding")},
                    {"critical_spin", pt.spins[k]},
                    {"critical_hold", 3},
                    {"creep_onset_hold", 2 + int(k)},
                    {"critical_spin_lower_bound", lb},
                    {"lower_bound_reason", lb ? json(pt.lower_bound[k]) : json(nullptr)},
                    {"eps_at_critical", pt.eps[k]},
                    {"failure_hold", lb && pt.lower_bound[k] == "no_failure" ? -1 : 4},
                    {"final_mass_fraction", 0.98},
                    {"state_digest", rep_run_id(p, k) + "-digest"},
                    {"scene",
                     {{"spinup", {{"hold_time", 0.4}}}, {"contact", {{"friction_angle", 35.0}}}}}};
                if (const std::string label = rep_pattern(p, k); !label.empty()) {
                    res["failure_pattern"] = label;
                    res["pattern_at_critical"] = "none";
                    res["pattern_at_failure"] = label;
                    res["pattern"] = {{"reference", {{"since_hold", 0}, {"grain_radius", 0.06}}},
                                      {"thresholds",
                                       {{"fission_fraction", 0.05},
                                        {"shed_fraction", 0.002},
                                        {"deformed", 0.5},
                                        {"toward", 0.5}}},
                                      {"critical", nullptr},
                                      {"failure", nullptr},
                                      {"end", rep_pattern_end(p, k)}};
                }
                std::vector<HoldRecord> holds;
                for (int h = 0; h < 6; ++h) {
                    HoldRecord x;
                    x.hold = h;
                    x.time = 0.4 * (h + 1);
                    x.imposed_spin = pt.spins[k] - 0.09 + 0.03 * h;
                    x.measured_spin = x.imposed_spin - (h > 3 ? 0.02 * (h - 3) : 0.001);
                    x.eps = pt.eps[k] * (0.5 + 0.15 * h);
                    x.mass_fraction = h > 3 ? 1.0 - 0.01 * (h - 3) : 1.0;
                    holds.push_back(x);
                }
                d.finish_run(rep_run_id(p, k), "test", res, holds);
            }
        }
    }

    static void SetUpTestSuite() {
        // the binary, the plotting script and this test's database make the report
        const auto built = fs::last_write_time(kBinary).time_since_epoch().count() ^
                           fs::last_write_time(RUBBLE_SOURCE_DIR "/tools/plot_report.py")
                               .time_since_epoch()
                               .count() ^
                           fs::last_write_time("/proc/self/exe").time_since_epoch().count();
        dir = root() + "/replicates-" + std::to_string(static_cast<unsigned long long>(built));
        db = dir + "/results.db";
        report = dir + "/report";
        scratch = dir + "/scratch-" + std::to_string(::getpid());
        fs::create_directories(scratch);
        const int lock = ::open((root() + "/.lock").c_str(), O_RDWR | O_CREAT, 0644);
        ::flock(lock, LOCK_EX);
        struct Unlock {
            int fd;
            ~Unlock() { ::close(fd); }
        } unlock{lock};
        for (const auto& e : fs::directory_iterator(root())) // reports of older builds
            if (e.path().filename().string().rfind("replicates-", 0) == 0 &&
                e.path() != fs::path(dir))
                fs::remove_all(e.path());
        if (fs::exists(report + "/index.html")) {
            ready = true;
            return;
        }
        build_database();
        fs::remove_all(report);
        const Ran r = run({kBinary, "report", "--db", db, "--out", report}, scratch + "/report");
        if (r.code != 0) {
            ADD_FAILURE() << "report failed: " << r.out << r.err;
            fs::remove_all(report);
            return;
        }
        ready = true;
    }
    static void TearDownTestSuite() {
        if (!::testing::Test::HasFailure())
            fs::remove_all(scratch);
    }
    void SetUp() override { ASSERT_TRUE(ready) << "the database or its report failed (see above)"; }

    /// The sweep of report.json by name.
    static json sweep_of(const std::string& name) {
        const json data = json::parse(read_file(report + "/report.json"));
        for (const json& sw : data["sweeps"])
            if (sw["name"] == name)
                return sw;
        ADD_FAILURE() << "no sweep " << name << " in report.json";
        return json::object();
    }
};
std::string ReportReplicates::dir, ReportReplicates::db, ReportReplicates::report,
    ReportReplicates::scratch;
bool ReportReplicates::ready = false;

/// n, mean and standard error (sample standard deviation over sqrt n; NaN for n < 2) of the
/// values that are not NaN, computed here by hand.
struct Moments {
    int n = 0;
    double mean = 0, stderr_ = std::nan("");
};
Moments moments(const std::vector<double>& v) {
    Moments m;
    double sum = 0;
    for (double x : v)
        if (!std::isnan(x)) {
            ++m.n;
            sum += x;
        }
    m.mean = sum / m.n;
    if (m.n > 1) {
        double ss = 0;
        for (double x : v)
            if (!std::isnan(x))
                ss += (x - m.mean) * (x - m.mean);
        m.stderr_ = std::sqrt(ss / (m.n - 1)) / std::sqrt(double(m.n));
    }
    return m;
}

TEST_F(ReportReplicates, ReportJsonStatsAreTheMeanAndStandardErrorOfTheReplicates) {
    const json sw = sweep_of("reps");
    ASSERT_TRUE(sw.contains("stats"));
    ASSERT_EQ(sw["stats"].size(), kRepPoints.size());
    for (std::size_t p = 0; p < kRepPoints.size(); ++p) {
        const RepPoint& pt = kRepPoints[p];
        const auto it = std::find_if(sw["stats"].begin(), sw["stats"].end(), [&](const json& s) {
            return s["point"] == pt.point_json();
        });
        ASSERT_NE(it, sw["stats"].end()) << "no stats row for " << pt.point_json();
        const json& s = *it;
        SCOPED_TRACE(pt.point_json());
        EXPECT_EQ(s["core_radius"].get<double>(), pt.core_radius);
        EXPECT_EQ(s["core_cohesion"].get<double>(), pt.core);
        EXPECT_EQ(s["replicates"], 3);
        for (const auto& [key, values] :
             {std::pair{"critical_spin", pt.spins}, std::pair{"eps_at_critical", pt.eps}}) {
            const Moments m = moments(values);
            EXPECT_EQ(s["n"], m.n);
            EXPECT_NEAR(s[std::string(key) + "_mean"].get<double>(), m.mean, 1e-12) << key;
            ASSERT_TRUE(s[std::string(key) + "_stderr"].is_number()) << key;
            EXPECT_NEAR(s[std::string(key) + "_stderr"].get<double>(), m.stderr_, 1e-12) << key;
        }
        int lower = 0;
        for (const std::string& r : pt.lower_bound)
            lower += !r.empty();
        EXPECT_EQ(s["lower_bounds"], lower);
    }
    // the point with a replicate not done: n = 2 of 3
    EXPECT_EQ(moments(kRepPoints[3].spins).n, 2);
    // every run carries its replicate and the qualifiers of its critical spin
    ASSERT_EQ(sw["runs"].size(), 18u);
    for (const json& r : sw["runs"]) {
        const std::string id = r["run_id"];
        const std::size_t p = std::stoul(id.substr(3)), k = std::stoul(id.substr(id.find('-') + 1));
        SCOPED_TRACE(id);
        EXPECT_EQ(r["seed"], int(k + 1));
        EXPECT_EQ(r["replicate"], int(k));
        EXPECT_EQ(r["point"], kRepPoints[p].point_json());
        if (std::isnan(kRepPoints[p].spins[k])) {
            EXPECT_TRUE(r["critical_spin_lower_bound"].is_null());
            continue;
        }
        const std::string reason = kRepPoints[p].lower_bound[k];
        EXPECT_EQ(r["critical_spin_lower_bound"], !reason.empty());
        EXPECT_EQ(r["lower_bound_reason"], reason.empty() ? json(nullptr) : json(reason));
        EXPECT_EQ(r["creep_onset_hold"], int(2 + k));
    }
}

TEST_F(ReportReplicates, EpsAndDruckerPragerFiguresWhereTheSweepHasThemWithTheAnalyticCurve) {
    const json sw = sweep_of("reps");
    const std::string html = read_file(report + "/index.html");
    for (const char* kind : {"spin_time", "strength", "radius", "eps", "drucker_prager", "mass"})
        EXPECT_TRUE(sw["figures"].contains(kind)) << "reps: no " << kind << " figure";
    EXPECT_EQ(sw["figures"].value("eps", ""), "reps_eps_at_critical.png");
    EXPECT_EQ(sw["figures"].value("drucker_prager", ""), "reps_drucker_prager.png");
    for (const auto& [kind, file] : sw["figures"].items()) {
        const std::string f = file.get<std::string>();
        EXPECT_EQ(png_problem(report + "/" + f), "") << f;
        EXPECT_NE(html.find("<img src=\"" + f + "\""), std::string::npos) << f << " not shown";
    }
    // the analytic curve is engine/analytic.hpp's, Y from 0 to 1.5 x the largest cohesion
    const json& c = sw["drucker_prager_curve"];
    EXPECT_EQ(c["friction_angle"].get<double>(), 35.0);
    ASSERT_GE(c["cohesion"].size(), 50u);
    ASSERT_EQ(c["spin"].size(), c["cohesion"].size());
    EXPECT_EQ(c["cohesion"].front().get<double>(), 0.0);
    EXPECT_NEAR(c["cohesion"].back().get<double>(), 0.15, 1e-12);
    for (std::size_t k = 0; k < c["spin"].size(); ++k)
        EXPECT_EQ(c["spin"][k].get<double>(),
                  drucker_prager_spin(c["cohesion"][k].get<double>(), 35.0));
    EXPECT_NE(html.find("volume-averaged Drucker-Prager limit"), std::string::npos);
    // one cored point and no homogeneous body: neither figure, nor the curve
    const json one = sweep_of("single");
    EXPECT_TRUE(one["figures"].contains("spin_time"));
    for (const char* kind : {"eps", "drucker_prager", "strength", "radius"})
        EXPECT_FALSE(one["figures"].contains(kind)) << "single: a " << kind << " figure";
    EXPECT_FALSE(one.contains("drucker_prager_curve"));
    EXPECT_FALSE(fs::exists(report + "/single_eps_at_critical.png"));
}

TEST_F(ReportReplicates, PatternFigureAndLabelsWhereTheResultsHaveThem) {
    const json sw = sweep_of("reps");
    const std::string html = read_file(report + "/index.html");
    EXPECT_EQ(sw["figures"].value("patterns", ""), "reps_patterns.png");
    EXPECT_EQ(png_problem(report + "/reps_patterns.png"), "");
    EXPECT_NE(html.find("<img src=\"reps_patterns.png\""), std::string::npos);
    EXPECT_EQ(sw["patterns_against"], json({"core_cohesion", "core_radius"}));
    EXPECT_NE(html.find("(fission: a fragment of at least 0.05 of the mass; shedding: more than "
                        "0.002 of it lost"),
              std::string::npos);
    ASSERT_EQ(sw["runs"].size(), 18u);
    for (const json& r : sw["runs"]) {
        const std::string id = r["run_id"];
        const std::size_t p = std::stoul(id.substr(3)), k = std::stoul(id.substr(id.find('-') + 1));
        SCOPED_TRACE(id);
        const std::string label = std::isnan(kRepPoints[p].spins[k]) ? "" : rep_pattern(p, k);
        const std::string mode = r["failure_mode"].is_string() ? r["failure_mode"].get<std::string>()
                                                               : std::string();
        if (label.empty()) {
            // not done, or a result written before the pattern measures
            for (const char* key :
                 {"failure_pattern", "pattern_at_critical", "pattern_at_failure", "pattern_end"})
                EXPECT_TRUE(r[key].is_null()) << key;
            EXPECT_NE(html.find("<td>" + id + "</td>"), std::string::npos);
            continue;
        }
        EXPECT_EQ(r["failure_pattern"], label);
        EXPECT_EQ(r["pattern_at_critical"], "none");
        EXPECT_EQ(r["pattern_at_failure"], label);
        EXPECT_EQ(r["pattern_end"], rep_pattern_end(p, k));
        EXPECT_NE(html.find("<td>" + mode + "</td><td>" + label + "</td>"), std::string::npos);
    }
    // a row without a label shows "-" in the failure-pattern column
    EXPECT_NE(html.find("<td>shedding</td><td>-</td>"), std::string::npos);
    // one point: nothing to draw the measures against
    const json one = sweep_of("single");
    EXPECT_FALSE(one["figures"].contains("patterns"));
    EXPECT_FALSE(fs::exists(report + "/single_patterns.png"));
}

TEST_F(ReportReplicates, StatsCsvMatchesTheDatabase) {
    const Database d(db);
    for (const char* sweep : {"reps", "single"}) {
        SCOPED_TRACE(sweep);
        const QueryResult q = d.critical_spin_stats(sweep);
        ASSERT_EQ(q.rows.size(), std::string(sweep) == "reps" ? kRepPoints.size() : 1u);
        const auto rows = read_csv(report + "/" + sweep + "_critical_spin_stats.csv");
        ASSERT_EQ(rows.size(), q.rows.size() + 1);
        ASSERT_EQ(rows[0], q.columns);
        for (std::size_t i = 0; i < q.rows.size(); ++i) {
            ASSERT_EQ(rows[i + 1].size(), q.columns.size());
            for (std::size_t c = 0; c < q.columns.size(); ++c) {
                const json& v = q.rows[i][c];
                if (v.is_number_float())
                    EXPECT_EQ(std::stod(rows[i + 1][c]), v.get<double>()) << q.columns[c];
                else if (v.is_string())
                    EXPECT_EQ(rows[i + 1][c], v.get<std::string>()) << q.columns[c];
                else if (v.is_null())
                    EXPECT_EQ(rows[i + 1][c], "") << q.columns[c];
                else
                    EXPECT_EQ(rows[i + 1][c], v.dump()) << q.columns[c];
            }
        }
    }
}

TEST_F(ReportReplicates, IndexHasTheStatisticsTableAndTheReplicatesOfEachPoint) {
    const std::string html = read_file(report + "/index.html");
    const std::size_t reps = html.find("<h2>Sweep reps</h2>"), single = html.find("<h2>Sweep single");
    ASSERT_NE(reps, std::string::npos);
    ASSERT_NE(single, std::string::npos);
    const std::string part = html.substr(reps, single > reps ? single - reps : std::string::npos);
    EXPECT_NE(part.find("<h3>Statistics over replicates</h3>"), std::string::npos);
    EXPECT_NE(part.find("href=\"reps_critical_spin_stats.csv\""), std::string::npos);
    EXPECT_NE(part.find("Every point has 3 replicates"), std::string::npos);
    EXPECT_NE(part.find("+- one standard error over n packings"), std::string::npos);
    for (const char* th : {"<th>seed</th>", "<th>lower bound (reason)</th>",
                           "<th>creep onset hold</th>", "<th>replicates</th>", "<th>n</th>",
                           "<th>critical spin mean &plusmn; stderr</th>"})
        EXPECT_NE(part.find(th), std::string::npos) << th;
    EXPECT_NE(part.find("<td>yes (still_rising)</td>"), std::string::npos);
    EXPECT_NE(part.find("<td>yes (no_failure)</td>"), std::string::npos);
    // a row of the statistics table: the first point, mean +- stderr of both quantities
    auto g = [](double v) {
        char b[32];
        std::snprintf(b, sizeof b, "%.5g", v);
        return std::string(b);
    };
    const Moments w = moments(kRepPoints[0].spins), e = moments(kRepPoints[0].eps);
    const std::string row = "<td>3</td><td>3</td><td>" + g(w.mean) + " &plusmn; " +
                            g(w.stderr_) + "</td>";
    EXPECT_NE(part.find(row), std::string::npos) << row;
    EXPECT_NE(part.find("<td>" + g(e.mean) + " &plusmn; " + g(e.stderr_) + "</td>"),
              std::string::npos);
    // the point with two of its three replicates done
    const Moments w3 = moments(kRepPoints[3].spins);
    EXPECT_NE(part.find("<td>3</td><td>2</td><td>" + g(w3.mean) + " &plusmn; " + g(w3.stderr_)),
              std::string::npos);
}

// --- XDMF ---------------------------------------------------------------------------------

/// An element of a small XML reader: enough for XDMF (no CDATA, no entities in text).
struct Element {
    std::string name;
    std::map<std::string, std::string> attrs;
    std::string text;
    std::vector<Element> children;
};

/// Parses a whole document; throws std::runtime_error on anything not well-formed.
Element parse_xml(const std::string& s) {
    std::size_t p = 0;
    auto fail = [&](const std::string& why) {
        throw std::runtime_error("XML at offset " + std::to_string(p) + ": " + why);
    };
    auto skip_ws = [&] {
        while (p < s.size() && std::isspace(static_cast<unsigned char>(s[p])))
            ++p;
    };
    std::function<Element()> element = [&]() -> Element {
        if (s[p] != '<')
            fail("expected '<'");
        ++p;
        Element e;
        while (p < s.size() && !std::isspace(static_cast<unsigned char>(s[p])) && s[p] != '>' &&
               s[p] != '/')
            e.name += s[p++];
        if (e.name.empty())
            fail("empty tag name");
        while (true) {
            skip_ws();
            if (p >= s.size())
                fail("unterminated tag " + e.name);
            if (s.compare(p, 2, "/>") == 0) {
                p += 2;
                return e;
            }
            if (s[p] == '>') {
                ++p;
                break;
            }
            std::string key;
            while (p < s.size() && s[p] != '=' && !std::isspace(static_cast<unsigned char>(s[p])))
                key += s[p++];
            skip_ws();
            if (p >= s.size() || s[p] != '=')
                fail("attribute " + key + " without '='");
            ++p;
            skip_ws();
            if (s[p] != '"')
                fail("attribute " + key + " not quoted");
            const std::size_t end = s.find('"', p + 1);
            if (end == std::string::npos)
                fail("unterminated attribute " + key);
            if (e.attrs.count(key))
                fail("attribute " + key + " given twice");
            e.attrs[key] = s.substr(p + 1, end - p - 1);
            p = end + 1;
        }
        while (true) {
            const std::size_t lt = s.find('<', p);
            if (lt == std::string::npos)
                fail("unclosed element " + e.name);
            e.text += s.substr(p, lt - p);
            p = lt;
            if (s.compare(p, 2, "</") == 0) {
                const std::size_t gt = s.find('>', p);
                if (gt == std::string::npos || s.substr(p + 2, gt - p - 2) != e.name)
                    fail("element " + e.name + " closed by " + s.substr(p, 20));
                p = gt + 1;
                return e;
            }
            e.children.push_back(element());
        }
    };
    skip_ws();
    if (s.compare(p, 5, "<?xml") == 0)
        p = s.find("?>", p) + 2;
    skip_ws();
    Element root = element();
    skip_ws();
    if (p != s.size())
        fail("content after the root element");
    return root;
}

void collect(const Element& e, const std::string& name, std::vector<const Element*>& out) {
    if (e.name == name)
        out.push_back(&e);
    for (const Element& c : e.children)
        collect(c, name, out);
}

TEST_F(Report, XdmfParsesAndItsDatasetsHaveTheDeclaredShapes) {
    const Database d(db);
    const QueryResult q = d.query("SELECT r.run_dir, x.result FROM runs AS r JOIN results AS x ON "
                                  "x.run_id = r.run_id ORDER BY r.run_id LIMIT 1");
    ASSERT_EQ(q.rows.size(), 1u);
    const std::string run_dir = q.rows[0][0];
    const json res = json::parse(q.rows[0][1].get<std::string>());
    const Element doc = parse_xml(read_file(run_dir + "/snapshots.xmf"));
    ASSERT_EQ(doc.name, "Xdmf");
    std::vector<const Element*> grids;
    collect(doc, "Grid", grids);
    ASSERT_GE(grids.size(), 2u);
    ASSERT_EQ(grids[0]->attrs.at("CollectionType"), "Temporal");
    const auto snaps = list_snapshots(run_dir);
    ASSERT_EQ(grids.size() - 1, snaps.size());
    double last_time = -1e300;
    std::set<std::string> files;
    for (std::size_t g = 1; g < grids.size(); ++g) {
        const Element& grid = *grids[g];
        std::vector<const Element*> times, topo, items, attrs;
        collect(grid, "Time", times);
        collect(grid, "Topology", topo);
        collect(grid, "DataItem", items);
        collect(grid, "Attribute", attrs);
        ASSERT_EQ(times.size(), 1u);
        const double t = std::stod(times[0]->attrs.at("Value"));
        EXPECT_GT(t, last_time) << "times not increasing at grid " << g;
        last_time = t;
        ASSERT_EQ(topo.size(), 1u);
        EXPECT_EQ(topo[0]->attrs.at("TopologyType"), "Polyvertex");
        const std::uint64_t n = std::stoull(topo[0]->attrs.at("NumberOfElements"));
        EXPECT_EQ(n, std::uint64_t(res["scene"]["particles"].get<int>()));
        std::set<std::string> names;
        for (const Element* a : attrs)
            names.insert(a->attrs.at("Name"));
        EXPECT_EQ(names,
                  (std::set<std::string>{"radius", "region", "active", "id", "velocity", "spin"}));
        ASSERT_EQ(items.size(), 8u); // connectivity, geometry, six attributes
        for (const Element* it : items) {
            EXPECT_EQ(it->attrs.at("Format"), "HDF");
            std::string ref = it->text;
            ref.erase(std::remove_if(ref.begin(), ref.end(), ::isspace), ref.end());
            const std::size_t colon = ref.find(':');
            ASSERT_NE(colon, std::string::npos) << ref;
            const std::string file = ref.substr(0, colon), dataset = ref.substr(colon + 1);
            files.insert(file);
            const H5File f(run_dir + "/" + file, H5File::Mode::Read);
            std::vector<std::uint64_t> dims;
            std::istringstream ds(it->attrs.at("Dimensions"));
            for (std::uint64_t v; ds >> v;)
                dims.push_back(v);
            EXPECT_EQ(f.shape(dataset), dims) << ref;
            EXPECT_EQ(dims[0], n) << ref;
            if (it->attrs.at("NumberType") == "Float") {
                EXPECT_EQ(it->attrs.at("Precision"), "4");
                std::vector<float> v;
                f.read(dataset, v, dims.size() == 2 ? dims[1] : 0);
                EXPECT_EQ(v.size(), dims.size() == 2 ? dims[0] * dims[1] : dims[0]);
            }
        }
    }
    EXPECT_EQ(files.size(), snaps.size());
    // what render needs is there: the start, the critical hold, the hold before failure, the end
    std::set<int> holds;
    for (const auto& s : snaps)
        holds.insert(s.hold);
    EXPECT_TRUE(holds.count(kInitialSnapshot));
    EXPECT_TRUE(holds.count(res["critical_hold"].get<int>()));
    if (res["failure_hold"].get<int>() > 0) {
        EXPECT_TRUE(holds.count(res["failure_hold"].get<int>() - 1));
    }
    EXPECT_TRUE(holds.count(res["holds"].get<int>() - 1));
}

// --- resume ---------------------------------------------------------------------------------

/// Every dataset of every snapshot file, as floats (ids, regions and flags converted).
std::map<std::string, std::vector<float>> snapshot_contents(const std::string& run_dir) {
    std::map<std::string, std::vector<float>> out;
    for (const auto& s : list_snapshots(run_dir)) {
        const H5File f(run_dir + "/" + s.file, H5File::Mode::Read);
        for (const char* d : {"position", "velocity", "spin"})
            f.read(d, out[s.file + ":" + d], 3);
        f.read("radius", out[s.file + ":radius"], 0);
        for (const char* d : {"region", "active"}) {
            std::vector<std::uint8_t> v;
            f.read(d, v);
            out[s.file + ":" + d].assign(v.begin(), v.end());
        }
        std::vector<std::uint32_t> id;
        f.read("id", id);
        out[s.file + ":id"].assign(id.begin(), id.end());
        out[s.file + ":attrs"] = {float(f.attr_double("hold")), float(f.attr_double("time")),
                                  float(f.attr_double("imposed_spin"))};
    }
    return out;
}

TEST(Snapshots, ResumedRunEndsWithTheSnapshotSeriesOfAnUninterruptedRun) {
    // 200 grains, about eight holds, every third snapshot kept besides the ones render needs
    const Scene scene = parse_scene(json::parse(R"({
        "particles": 200, "core_radius": 0.5,
        "cohesion": {"shell": 0.1, "interface": 0.05, "core": 0.01},
        "spinup": {"omega0": 1.0, "d_omega": 0.03, "hold_time": 0.4},
        "stop": {"holds_after_failure": 1},
        "preparation": {"collapse_time": 5, "compaction_time": 1.5, "relax_time": 0.5},
        "output": {"snapshot_every": 3}
    })"));
    const std::string base = root() + "/resume";
    fs::remove_all(base);
    RunOptions o;
    o.packings_dir = base + "/packings";
    o.threads = 1;
    o.quiet = true;
    o.checkpoint_minutes = 0.0;
    o.handle_signals = false;

    o.out_dir = base + "/whole";
    const RunOutcome whole = run_scene(scene, o);
    ASSERT_EQ(whole.exit_code, 0);
    const int holds = whole.result["holds"];
    ASSERT_GE(holds, 4);
    const auto expected = snapshot_contents(o.out_dir);
    std::set<int> kept;
    for (const auto& s : list_snapshots(o.out_dir))
        kept.insert(s.hold);
    std::set<int> want{kInitialSnapshot, whole.result["critical_hold"].get<int>(), holds - 1};
    for (int h = 0; h < holds; h += 3)
        want.insert(h);
    if (whole.result["failure_hold"].get<int>() >= 0) {
        want.insert(whole.result["failure_hold"].get<int>());
        if (whole.result["failure_hold"].get<int>() > 0)
            want.insert(whole.result["failure_hold"].get<int>() - 1);
    }
    EXPECT_EQ(kept, want);
    EXPECT_LT(kept.size(), std::size_t(holds) + 1) << "nothing pruned: choose a longer run";

    // A run that went on past its newest checkpoint and died: checkpoints at every hold end;
    // stopped two holds before its end, then the newest checkpoint removed, so the run
    // resumes three holds back with the snapshots of the later holds on disk, one damaged.
    o.out_dir = base + "/resumed";
    o.keep_checkpoints = 100;
    const std::uint64_t hold_steps = whole.result["engine"]["hold_steps"];
    o.stop_at_step = hold_steps * std::uint64_t(holds - 1) + 7;
    ASSERT_EQ(run_scene(scene, o).exit_code, kExitCheckpointed);
    auto ckpts = list_checkpoints(o.out_dir + "/checkpoints");
    ASSERT_GE(ckpts.size(), 3u);
    fs::remove(ckpts[0]); // the stop checkpoint, mid-hold
    fs::remove(ckpts[1]); // the checkpoint at the end of hold holds - 2
    const std::string late = o.out_dir + "/" + snapshot_file(holds - 2);
    ASSERT_TRUE(fs::exists(late));
    fs::resize_file(late, 100);
    std::ofstream(o.out_dir + "/snapshots/hold-00003.h5.tmp.1") << "partial";
    o.stop_at_step = 0;
    const RunOutcome resumed = run_scene(scene, o);
    ASSERT_EQ(resumed.exit_code, 0);
    EXPECT_EQ(resumed.result["state_digest"], whole.result["state_digest"]);
    EXPECT_EQ(snapshot_contents(o.out_dir), expected);
    EXPECT_FALSE(fs::exists(o.out_dir + "/snapshots/hold-00003.h5.tmp.1"));
    EXPECT_EQ(read_file(o.out_dir + "/snapshots.xmf"), read_file(base + "/whole/snapshots.xmf"));
}

TEST(Snapshots, KeptHoldsAreTheCriticalFailureLastAndEveryKth) {
    std::vector<HoldRecord> holds(10);
    for (int k = 0; k < 10; ++k)
        holds[std::size_t(k)].hold = k;
    CriticalSpin cs;
    cs.critical_hold = 5;
    cs.failure_hold = 7;
    EXPECT_EQ(kept_holds(holds, cs, 0), (std::vector<int>{5, 6, 7, 9}));
    EXPECT_EQ(kept_holds(holds, cs, 4), (std::vector<int>{0, 4, 5, 6, 7, 8, 9}));
    EXPECT_EQ(kept_holds(holds, cs, 1).size(), 10u);
    cs.failure_hold = -1;
    cs.critical_hold = 9;
    EXPECT_EQ(kept_holds(holds, cs, 0), (std::vector<int>{9}));
    EXPECT_TRUE(kept_holds({}, cs, 1).empty());
}

} // namespace
} // namespace rubble
