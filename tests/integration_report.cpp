// Results people can look at (issue 8), with the real binary: `rubble report` of a small
// version of the demo sweep writes valid PNGs that index.html links and CSVs that match the
// database; `rubble render` of one of its runs writes the sections and the displacement
// figure; a run's snapshots.xmf is well-formed XML whose DataItems name HDF5 datasets of
// the declared shapes; a run resumed from an older checkpoint, with later snapshots left
// (one of them damaged), ends with the same snapshot series as an uninterrupted run; a
// missing python module or database is named. Runs of 200 grains: seconds each.
#include "db/database.hpp"
#include "engine/checkpoint.hpp"
#include "engine/h5file.hpp"
#include "pipeline/files.hpp"
#include "pipeline/run.hpp"
#include "pipeline/scene.hpp"
#include "pipeline/snapshots.hpp"
#include "tests/support.hpp"

#include <gtest/gtest.h>

#include <fcntl.h>
#include <sys/file.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <cctype>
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
    for (const char* kind : {"spin_time", "strength", "radius", "mass"})
        EXPECT_TRUE(figs.contains(kind)) << "no " << kind << " figure";
    const std::string html = read_file(report + "/index.html");
    for (const auto& [kind, file] : figs.items()) {
        const std::string f = file.get<std::string>();
        EXPECT_EQ(png_problem(report + "/" + f), "") << f;
        EXPECT_NE(html.find("<img src=\"" + f + "\""), std::string::npos) << f << " not shown";
    }
    for (const char* csv : {"minidemo_critical_spins.csv", "minidemo_eps_at_critical.csv"})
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
            // the run's own record of the analytic spin (pipeline/run.cpp) is the same number
            EXPECT_EQ(r["drucker_prager_spin"].get<double>(),
                      d.result(r["run_id"])->at("analytic_drucker_prager_spin").get<double>());
        } else {
            EXPECT_TRUE(r["drucker_prager_spin"].is_null());
        }
    }
    EXPECT_EQ(homogeneous, 1);
}

TEST_F(Report, RenderOfADemoRunWritesSectionsAndDisplacements) {
    const Database d(db);
    const QueryResult q = d.query("SELECT r.run_dir FROM runs AS r JOIN sweep_runs AS l ON "
                                  "l.run_id = r.run_id WHERE l.sweep = 'minidemo' AND "
                                  "r.core_radius = 0.5 ORDER BY r.core_cohesion LIMIT 1");
    ASSERT_EQ(q.rows.size(), 1u);
    const std::string run_dir = q.rows[0][0];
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
