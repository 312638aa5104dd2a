#include "pipeline/report/report.hpp"

#include "db/database.hpp"
#include "engine/analytic.hpp"
#include "engine/checkpoint.hpp"
#include "engine/h5file.hpp"
#include "pipeline/io/files.hpp"
#include "pipeline/run/snapshots.hpp"
#include "pipeline/report/table.hpp"

#include <fcntl.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cstdlib>
#include <filesystem>
#include <map>
#include <optional>
#include <set>
#include <sstream>
#include <stdexcept>
#include <tuple>

#ifndef RUBBLE_TOOLS_DIR
#define RUBBLE_TOOLS_DIR ""
#endif

namespace rubble {

namespace fs = std::filesystem;
using nlohmann::json;

// --- finding and running the scripts ------------------------------------------------------

std::string find_tool(const std::string& name) {
    std::vector<fs::path> places;
    if (const char* env = std::getenv("RUBBLE_TOOLS_DIR"); env && *env)
        places.emplace_back(env);
    std::error_code ec;
    const fs::path exe = fs::canonical("/proc/self/exe", ec);
    if (!ec)
        places.push_back(exe.parent_path().parent_path() / "tools");
    if (std::string(RUBBLE_TOOLS_DIR).size())
        places.emplace_back(RUBBLE_TOOLS_DIR);
    std::string looked;
    for (const fs::path& p : places) {
        if (fs::is_regular_file(p / name))
            return (p / name).string();
        looked += (looked.empty() ? "" : ", ") + p.string();
    }
    throw std::runtime_error(
        "cannot find tools/" + name + " (looked in " + looked +
        "); set RUBBLE_TOOLS_DIR to the tools directory of the rubble sources");
}

namespace {

/// Runs a program with its output discarded; its exit status (127 if it could not start).
int quiet_status(const std::vector<std::string>& args) {
    std::vector<char*> argv;
    std::vector<std::string> a = args;
    for (auto& x : a)
        argv.push_back(x.data());
    argv.push_back(nullptr);
    const pid_t pid = ::fork();
    if (pid < 0)
        return 127;
    if (pid == 0) {
        const int null = ::open("/dev/null", O_WRONLY);
        ::dup2(null, 1);
        ::dup2(null, 2);
        ::execv(argv[0], argv.data());
        ::_exit(127);
    }
    int status = 0;
    while (::waitpid(pid, &status, 0) < 0)
        if (errno != EINTR)
            return 127;
    return WIFEXITED(status) ? WEXITSTATUS(status) : 128;
}

/// $RUBBLE_PYTHON if set; else the first python3 on the PATH, then /usr/bin/python3 (where
/// Debian's python3-matplotlib lives), that imports the modules; else the first found (the
/// script then names what is missing).
std::string find_python(const std::vector<std::string>& modules) {
    if (const char* env = std::getenv("RUBBLE_PYTHON"); env && *env) {
        if (::access(env, X_OK) != 0)
            throw std::runtime_error(std::string("RUBBLE_PYTHON: not an executable: ") + env);
        return env;
    }
    std::vector<std::string> found;
    const char* path = std::getenv("PATH");
    std::istringstream dirs(path ? path : "");
    std::string d;
    auto consider = [&](const std::string& p) {
        if (::access(p.c_str(), X_OK) == 0 &&
            std::find(found.begin(), found.end(), p) == found.end())
            found.push_back(p);
    };
    while (std::getline(dirs, d, ':'))
        consider((d.empty() ? std::string(".") : d) + "/python3");
    consider("/usr/bin/python3");
    if (found.empty())
        throw std::runtime_error(
            "python3 not found on the PATH; install the Debian packages python3, "
            "python3-matplotlib, python3-numpy and python3-h5py (tools/install-deps "
            "does), or set RUBBLE_PYTHON");
    std::string imports = "import ";
    for (std::size_t k = 0; k < modules.size(); ++k)
        imports += (k ? ", " : "") + modules[k];
    for (const std::string& p : found)
        if (quiet_status({p, "-c", imports}) == 0)
            return p;
    return found.front();
}

} // namespace

void run_python(const std::string& script, const std::vector<std::string>& args) {
    const std::string python = find_python({"matplotlib", "numpy", "h5py"});
    std::vector<std::string> a{python, script};
    a.insert(a.end(), args.begin(), args.end());
    std::vector<char*> argv;
    for (auto& s : a)
        argv.push_back(s.data());
    argv.push_back(nullptr);
    std::fflush(stdout);
    const pid_t pid = ::fork();
    if (pid < 0)
        throw std::runtime_error("cannot fork to run " + script);
    if (pid == 0) {
        ::execv(python.c_str(), argv.data());
        ::_exit(127);
    }
    int status = 0;
    while (::waitpid(pid, &status, 0) < 0)
        if (errno != EINTR)
            throw std::runtime_error("waiting for " + script + " failed");
    if (!WIFEXITED(status) || WEXITSTATUS(status) != 0) {
        const int code = WIFEXITED(status) ? WEXITSTATUS(status) : 128 + WTERMSIG(status);
        throw std::runtime_error(
            python + " " + script + " failed (status " + std::to_string(code) +
            (code == 3 ? "; python3 modules are missing, see above)" : "; see its message above)"));
    }
}

// --- the report's data ---------------------------------------------------------------------

namespace {

json column(const QueryResult& q, const std::vector<json>& row, const std::string& name) {
    const auto it = std::find(q.columns.begin(), q.columns.end(), name);
    if (it == q.columns.end())
        throw std::logic_error("critical_spins has no column " + name);
    return row[std::size_t(it - q.columns.begin())];
}

double number(const json& v) {
    return v.is_number() ? v.get<double>() : 0.0;
}

std::string fmt(double v) {
    std::ostringstream o;
    o << v;
    return o.str();
}

std::string run_label(const json& r) {
    if (r["core_radius"].get<double>() == 0.0)
        return "homogeneous " + fmt(r["shell_cohesion"].get<double>());
    return "R_b " + fmt(r["core_radius"].get<double>()) + ", core " +
           fmt(r["core_cohesion"].get<double>()) + ", interface " +
           fmt(r["interface_cohesion"].get<double>()) + ", shell " +
           fmt(r["shell_cohesion"].get<double>());
}

/// Key of a row of the ellipticity table.
using Strengths = std::tuple<double, double, double>;

} // namespace

json report_data(const Database& db, const std::vector<std::string>& sweeps) {
    json out;
    out["database"] = db.path();
    out["sweeps"] = json::array();
    for (const std::string& name : sweeps) {
        const QueryResult q = db.critical_spins(name);
        json sw;
        sw["name"] = name;
        const auto spec = db.sweep_spec(name);
        sw["description"] =
            spec ? json::parse(*spec).value("description", std::string()) : std::string();
        sw["runs"] = json::array();
        for (const auto& row : q.rows) {
            json r;
            const std::string id = column(q, row, "run_id").get<std::string>();
            r["run_id"] = id;
            for (const char* c :
                 {"core_radius", "shell_cohesion", "interface_cohesion", "core_cohesion"})
                r[c] = number(column(q, row, c));
            r["particles"] = column(q, row, "particles");
            r["seed"] = column(q, row, "seed");
            r["replicate"] = column(q, row, "replicate");
            r["point"] = column(q, row, "point");
            r["status"] = column(q, row, "status");
            r["critical_spin"] = column(q, row, "critical_spin");
            r["eps_at_critical"] = column(q, row, "eps_at_critical");
            const json lb = column(q, row, "critical_spin_lower_bound");
            r["critical_spin_lower_bound"] =
                lb.is_number() ? json(lb.get<int>() != 0) : json(nullptr);
            r["lower_bound_reason"] = column(q, row, "lower_bound_reason");
            r["creep_onset_hold"] = column(q, row, "creep_onset_hold");
            r["failure_mode"] = column(q, row, "failure_mode");
            r["final_mass_fraction"] = column(q, row, "final_mass_fraction");
            const json fh = column(q, row, "failure_hold");
            r["failure_hold"] = fh.is_number() && fh.get<int>() >= 0 ? fh : json(nullptr);
            r["critical_hold"] = nullptr;
            r["drucker_prager_spin"] = nullptr;
            r["hold_time"] = nullptr;
            r["friction_angle"] = nullptr;
            // the failure-pattern labels and the measures at the last hold (docs/model.md
            // 9.1); null for results written before them
            for (const char* k : {"failure_pattern", "pattern_at_critical", "pattern_at_failure"})
                r[k] = nullptr;
            r["pattern_end"] = nullptr;
            if (const auto res = db.result(id)) {
                if (res->contains("critical_hold") && res->at("critical_hold").get<int>() >= 0)
                    r["critical_hold"] = res->at("critical_hold");
                for (const char* k :
                     {"failure_pattern", "pattern_at_critical", "pattern_at_failure"})
                    if (res->contains(k) && res->at(k).is_string())
                        r[k] = res->at(k);
                if (res->contains("pattern") && res->at("pattern").is_object()) {
                    const json& p = res->at("pattern");
                    if (p.contains("end") && p.at("end").is_object())
                        r["pattern_end"] = p.at("end");
                    if (!sw.contains("pattern_thresholds") && p.contains("thresholds"))
                        sw["pattern_thresholds"] = p.at("thresholds");
                }
                const json& scene = res->at("scene");
                r["hold_time"] = scene.at("spinup").at("hold_time");
                r["friction_angle"] = scene.at("contact").at("friction_angle");
                // model.md 11: with no core every contact is shell-shell, so Y = sigma_c shell
                if (r["core_radius"].get<double>() == 0.0)
                    r["drucker_prager_spin"] =
                        drucker_prager_spin(r["shell_cohesion"].get<double>(),
                                            scene.at("contact").at("friction_angle").get<double>());
            }
            json h = {{"hold", json::array()},          {"time", json::array()},
                      {"imposed_spin", json::array()},  {"measured_spin", json::array()},
                      {"mass_fraction", json::array()}, {"eps", json::array()}};
            for (const HoldRecord& x : db.holds(id)) {
                h["hold"].push_back(x.hold);
                h["time"].push_back(x.time);
                h["imposed_spin"].push_back(x.imposed_spin);
                h["measured_spin"].push_back(x.measured_spin);
                h["mass_fraction"].push_back(x.mass_fraction);
                h["eps"].push_back(x.eps);
            }
            r["holds"] = h;
            r["label"] = run_label(r);
            sw["runs"].push_back(r);
        }

        // The statistics over each point's replicates, one object per row of the view.
        const QueryResult st = db.critical_spin_stats(name);
        sw["stats"] = json::array();
        for (const auto& row : st.rows) {
            json p = json::object();
            for (std::size_t c = 0; c < st.columns.size(); ++c)
                p[st.columns[c]] = row[c];
            sw["stats"].push_back(p);
        }

        // Which figures the sweep supports.
        std::set<double> radii, strengths;
        bool any_holds = false, any_pattern = false;
        for (const json& r : sw["runs"]) {
            any_holds = any_holds || !r["holds"]["time"].empty();
            any_pattern = any_pattern || r["pattern_end"].is_object();
            if (r["core_radius"].get<double>() > 0 && r["critical_spin"].is_number()) {
                radii.insert(r["core_radius"].get<double>());
                strengths.insert(r["core_cohesion"].get<double>());
            }
        }
        int cored_points = 0;
        for (const json& p : sw["stats"])
            cored_points += number(p["core_radius"]) > 0 && p["eps_at_critical_mean"].is_number();
        // model.md 11: the homogeneous bodies against the analytic limit at their friction
        // angle (that of the first homogeneous run with a result), Y = the shell cohesion
        std::optional<double> angle;
        double max_y = 0.0;
        for (const json& r : sw["runs"])
            if (r["core_radius"].get<double>() == 0.0) {
                max_y = std::max(max_y, r["shell_cohesion"].get<double>());
                if (!angle && r["friction_angle"].is_number())
                    angle = r["friction_angle"].get<double>();
            }
        if (angle) {
            const double top = max_y > 0 ? 1.5 * max_y : 0.1;
            constexpr int kSamples = 61;
            json y = json::array(), w = json::array();
            for (int k = 0; k < kSamples; ++k) {
                const double c = top * k / (kSamples - 1);
                y.push_back(c);
                w.push_back(drucker_prager_spin(c, *angle));
            }
            sw["drucker_prager_curve"] = {{"friction_angle", *angle}, {"cohesion", y}, {"spin", w}};
        }
        json fig = json::object();
        if (any_holds)
            fig["spin_time"] = name + "_spin_time.png";
        if (strengths.size() >= 2)
            fig["strength"] = name + "_critical_vs_strength.png";
        if (radii.size() >= 2)
            fig["radius"] = name + "_critical_vs_radius.png";
        if (cored_points >= 2)
            fig["eps"] = name + "_eps_at_critical.png";
        if (angle)
            fig["drucker_prager"] = name + "_drucker_prager.png";
        if (any_holds)
            fig["mass"] = name + "_mass_fraction.png";
        // the pattern measures at the last hold against what the strength and radius
        // figures have on their abscissae
        json against = json::array();
        if (strengths.size() >= 2)
            against.push_back("core_cohesion");
        if (radii.size() >= 2)
            against.push_back("core_radius");
        if (any_pattern && !against.empty()) {
            fig["patterns"] = name + "_patterns.png";
            sw["patterns_against"] = against;
        }
        sw["figures"] = fig;

        // Ellipticity at critical spin: strengths by core radius.
        std::set<Strengths> rows;
        std::set<double> cols;
        std::map<std::pair<Strengths, double>, std::vector<double>> cells;
        for (const json& r : sw["runs"]) {
            if (!r["eps_at_critical"].is_number())
                continue;
            const Strengths k{r["shell_cohesion"].get<double>(),
                              r["interface_cohesion"].get<double>(),
                              r["core_cohesion"].get<double>()};
            rows.insert(k);
            cols.insert(r["core_radius"].get<double>());
            cells[{k, r["core_radius"].get<double>()}].push_back(
                r["eps_at_critical"].get<double>());
        }
        json t;
        t["core_radius"] = json(std::vector<double>(cols.begin(), cols.end()));
        t["rows"] = json::array();
        for (const Strengths& k : rows) {
            json row{{"shell_cohesion", std::get<0>(k)},
                     {"interface_cohesion", std::get<1>(k)},
                     {"core_cohesion", std::get<2>(k)},
                     {"eps", json::array()}};
            for (double c : cols) {
                const auto it = cells.find({k, c});
                row["eps"].push_back(it == cells.end() ? json::array() : json(it->second));
            }
            t["rows"].push_back(row);
        }
        sw["eps_table"] = t;
        out["sweeps"].push_back(sw);
    }
    return out;
}

std::string eps_table_csv(const json& sw) {
    const json& t = sw.at("eps_table");
    std::ostringstream o;
    o << "shell_cohesion,interface_cohesion,core_cohesion";
    for (const json& c : t["core_radius"])
        o << ",R_b=" << c.dump();
    o << "\n";
    for (const json& row : t["rows"]) {
        o << row["shell_cohesion"].dump() << ',' << row["interface_cohesion"].dump() << ','
          << row["core_cohesion"].dump();
        for (const json& cell : row["eps"]) {
            o << ',';
            // several runs with the same strengths and radius (other parameters differ)
            for (std::size_t k = 0; k < cell.size(); ++k)
                o << (k ? ";" : "") << cell[k].dump();
        }
        o << "\n";
    }
    return o.str();
}

// --- index.html ----------------------------------------------------------------------------

namespace {

std::string esc(const std::string& s) {
    std::string o;
    for (char c : s) {
        switch (c) {
        case '&':
            o += "&amp;";
            break;
        case '<':
            o += "&lt;";
            break;
        case '>':
            o += "&gt;";
            break;
        case '"':
            o += "&quot;";
            break;
        default:
            o += c;
        }
    }
    return o;
}

std::string cell_text(const json& v) {
    if (v.is_null())
        return "";
    if (v.is_number_float()) {
        char buf[32];
        std::snprintf(buf, sizeof buf, "%.5g", v.get<double>());
        return buf;
    }
    if (v.is_string())
        return v.get<std::string>();
    return v.dump();
}

/// The figures of a sweep in the order index.html shows them.
constexpr const char* kFigureOrder[] = {"spin_time",      "strength", "radius",  "eps",
                                        "drucker_prager", "mass",     "patterns"};

/// "3" or "2 to 3": the range of a column of the statistics rows.
std::string count_range(const json& stats, const char* col) {
    int lo = 0, hi = 0;
    bool first = true;
    for (const json& p : stats) {
        const int v = p[col].is_number() ? p[col].get<int>() : 0;
        lo = first ? v : std::min(lo, v);
        hi = first ? v : std::max(hi, v);
        first = false;
    }
    return lo == hi ? std::to_string(lo) : std::to_string(lo) + " to " + std::to_string(hi);
}

/// How many replicates (packings) the points of a sweep have, as a sentence.
std::string replicates_sentence(const json& sw) {
    const json& stats = sw["stats"];
    if (stats.empty())
        return "The sweep has no points.";
    const std::string r = count_range(stats, "replicates"), n = count_range(stats, "n");
    std::string s = (r.find(' ') == std::string::npos ? "Every point has " + r
                                                      : "The points have " + r) +
                    (r == "1" ? " replicate (packing)" : " replicates (packings)");
    s += n == r && r.find(' ') == std::string::npos
             ? ", all done."
             : "; n, the replicates done with a critical spin, is " + n + ".";
    return s;
}

/// What the markers of the figures with replicates are.
std::string bars_text(const json& sw) {
    return " Markers: the mean over a point's replicates, bars +- one standard error over n "
           "packings (n = " +
           count_range(sw["stats"], "n") +
           "; a point with n = 1 has no bar); faint dots: each replicate; open triangles: "
           "critical spins that are only lower bounds (no failure, or the spin still rising "
           "when the run stopped).";
}

/// The caption of the failure-pattern figure: its rows, its panels and where the labels come from.
std::string patterns_caption(const json& sw) {
    std::vector<std::string> rows;
    for (const json& a : sw.value("patterns_against", json::array()))
        rows.push_back(a == "core_cohesion"
                           ? "against core strength (core-core cohesion; the cored runs)"
                           : "against core radius (homogeneous bodies at R_b = 0, without a "
                             "core value)");
    std::string against = rows.size() == 2 ? "in one row " + rows[0] + " and in one " + rows[1]
                          : rows.empty()   ? std::string()
                                           : rows[0];
    std::string s =
        "Failure patterns as numbers: the measures of each run at its last hold (result.json "
        "pattern.end), " +
        against +
        ". (a) the mean non-rigid displacement since the start of the spin-up (the body's "
        "least-squares rigid motion removed) of the core grains, the shell grains and the "
        "surface layer, in grain radii; (b) the surface layer's mean radial displacement "
        "below 30 deg of latitude (outward positive) and its mean meridional displacement "
        "toward the equator above 15 deg, in grain radii; (c) the mean distance from the "
        "centre of mass of the equatorial (below 30 deg) and the polar (above 60 deg) "
        "surface grains, in R; (d) the mass of the start's main body no longer in it and the "
        "largest fragment besides it, as fractions of the initial mass. Each replicate is a "
        "point whose marker is its failure-pattern label (fission, shedding, none, "
        "surface_flow, internal, mixed; legend), lines join the means over a point's "
        "replicates. The labels are derived from these numbers by the documented thresholds "
        "of docs/model.md section 9.1";
    if (sw.contains("pattern_thresholds")) {
        const json& t = sw["pattern_thresholds"];
        s += " (fission: a fragment of at least " + cell_text(t.value("fission_fraction", json())) +
             " of the mass; shedding: more than " + cell_text(t.value("shed_fraction", json())) +
             " of it lost; none: the 90th percentile and the core's mean of the displacement "
             "below " +
             cell_text(t.value("deformed", json())) +
             " grain radii; surface_flow: at middle latitudes the surface layer moving mostly "
             "tangentially, toward the equator by at least " +
             cell_text(t.value("toward", json())) + " of that and " +
             cell_text(t.value("slip", json())) +
             " times as far as the layer beneath it; internal: the layer beneath moving at least " +
             cell_text(t.value("reaches", json())) + " of the surface layer's displacement)";
    }
    return s + "; the critical-spin table gives each run's label at its last hold.";
}

std::string caption(const std::string& kind, const json& sw) {
    const std::string homogeneous_bands =
        " Homogeneous bodies: the mean over their replicates (dashed) with a shaded +- one "
        "standard error band.";
    if (kind == "spin_time")
        return "Spin against time, one panel per point with each of its replicates (packing "
               "seed) in its own colour: the imposed staircase (grey), the measured spin of the "
               "main body at each hold end (line and dots), the critical spin (star and dashed "
               "line) and the first hold of failure (dotted); lower-bound critical spins are "
               "noted in the legend. " +
               replicates_sentence(sw);
    if (kind == "strength")
        return "Critical spin against core strength (core-core cohesion), one line per core "
               "radius." +
               bars_text(sw) + homogeneous_bands +
               " Dotted: the Drucker-Prager spin of a homogeneous sphere of the same strength "
               "(docs/model.md 11).";
    if (kind == "radius")
        return "Critical spin against core radius, one line per set of strengths." +
               bars_text(sw) + homogeneous_bands + " Dotted: their Drucker-Prager spin.";
    if (kind == "eps")
        return "Ellipticity at the critical spin against core strength (left, one line per core "
               "radius) and against core radius (right, one line per set of strengths). "
               "Markers: the mean over a point's replicates, bars +- one standard error over n "
               "packings (n = " +
               count_range(sw["stats"], "n") +
               "; none for n = 1); faint dots: each replicate." + homogeneous_bands;
    if (kind == "drucker_prager") {
        std::string angle;
        if (sw.contains("drucker_prager_curve"))
            angle = " at the friction angle " +
                    cell_text(sw["drucker_prager_curve"]["friction_angle"]) + " deg";
        return "Critical spin of the homogeneous bodies against their cohesion Y (the shell "
               "cohesion), over the volume-averaged Drucker-Prager limit of a homogeneous "
               "sphere" +
               angle + " (line; docs/model.md section 11)." + bars_text(sw);
    }
    if (kind == "mass")
        return "Main-body mass over the initial mass against time, one line per run: a slow "
               "decline is shedding, a sudden drop is fission (x: first hold of failure).";
    if (kind == "patterns")
        return patterns_caption(sw);
    return "";
}

/// "mean +- stderr" (the stderr left out when null), "" when there is no mean.
std::string mean_pm(const json& mean, const json& err) {
    if (!mean.is_number())
        return "";
    return cell_text(mean) + (err.is_number() ? " &plusmn; " + cell_text(err) : std::string());
}

std::string range_text(const json& lo, const json& hi) {
    if (!lo.is_number())
        return "";
    return cell_text(lo) + " &ndash; " + cell_text(hi);
}

std::string index_html(const json& data, const std::map<std::string, std::string>& spin_csv,
                       const std::map<std::string, std::string>& eps_csv,
                       const std::map<std::string, std::string>& stats_csv) {
    std::ostringstream o;
    o << "<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n"
         "<title>rubble report</title>\n<style>\n"
         "body { font-family: sans-serif; max-width: 1100px; margin: 2em auto; }\n"
         "table { border-collapse: collapse; font-size: 0.85em; margin: 1em 0; }\n"
         "td, th { border: 1px solid #bbb; padding: 0.2em 0.5em; text-align: right; }\n"
         "figure { margin: 1.5em 0; } img { max-width: 100%; }\n"
         "figcaption { font-size: 0.9em; color: #333; }\n</style>\n</head>\n<body>\n"
         "<h1>rubble report</h1>\n<p>Database <code>"
      << esc(data["database"].get<std::string>())
      << "</code>. Spins in units of sqrt(pi rho G), times in 1/sqrt(pi rho G), strengths in "
         "pi rho^2 G R^2. Data of the figures: <a href=\"report.json\">report.json</a>.</p>\n";
    for (const json& sw : data["sweeps"]) {
        const std::string name = sw["name"];
        o << "<h2>Sweep " << esc(name) << "</h2>\n";
        if (!sw["description"].get<std::string>().empty())
            o << "<p>" << esc(sw["description"]) << "</p>\n";
        o << "<p>" << esc(replicates_sentence(sw)) << "</p>\n";
        for (const char* kind : kFigureOrder) {
            if (!sw["figures"].contains(kind))
                continue;
            const std::string file = sw["figures"][kind];
            o << "<figure>\n<a href=\"" << esc(file) << "\"><img src=\"" << esc(file) << "\" alt=\""
              << esc(kind) << "\"></a>\n<figcaption>" << esc(caption(kind, sw))
              << "</figcaption>\n</figure>\n";
        }
        o << "<h3>Critical spins</h3>\n<p><a href=\"" << esc(spin_csv.at(name))
          << "\">CSV</a>; statistics over replicates: <a href=\"" << esc(stats_csv.at(name))
          << "\">CSV</a></p>\n<table>\n<tr><th>run</th><th>R_b</th><th>shell</th><th>interface</th>"
             "<th>core</th><th>N</th><th>seed</th><th>status</th><th>critical spin</th>"
             "<th>lower bound (reason)</th><th>critical hold</th><th>creep onset hold</th>"
             "<th>eps at critical</th><th>failure hold</th><th>failure mode</th>"
             "<th>failure pattern</th><th>final mass fraction</th><th>Drucker-Prager</th></tr>\n";
        auto cells = [&](const json& r, std::initializer_list<const char*> cols) {
            for (const char* c : cols)
                o << "<td>" << esc(cell_text(r[c])) << "</td>";
        };
        for (const json& r : sw["runs"]) {
            o << "<tr>";
            cells(r, {"run_id", "core_radius", "shell_cohesion", "interface_cohesion",
                      "core_cohesion", "particles", "seed", "status", "critical_spin"});
            std::string lb;
            if (r["critical_spin_lower_bound"].is_boolean())
                lb = r["critical_spin_lower_bound"].get<bool>()
                         ? "yes" + (r["lower_bound_reason"].is_string()
                                        ? " (" + r["lower_bound_reason"].get<std::string>() + ")"
                                        : std::string())
                         : "no";
            o << "<td>" << esc(lb) << "</td>";
            cells(r, {"critical_hold", "creep_onset_hold", "eps_at_critical", "failure_hold",
                      "failure_mode"});
            // the label at the last hold (docs/model.md 9.1); "-" for a result without one
            o << "<td>"
              << (r["failure_pattern"].is_string() ? esc(r["failure_pattern"].get<std::string>())
                                                   : std::string("-"))
              << "</td>";
            cells(r, {"final_mass_fraction", "drucker_prager_spin"});
            o << "</tr>\n";
        }
        o << "</table>\n<h3>Statistics over replicates</h3>\n<p>"
          << esc(replicates_sentence(sw))
          << " Over the n done replicates of each point: the mean &plusmn; one standard error, "
             "the standard deviation and the range. <a href=\""
          << esc(stats_csv.at(name))
          << "\">CSV</a></p>\n<table>\n<tr><th>R_b</th><th>shell</th><th>interface</th>"
             "<th>core</th><th>N</th><th>replicates</th><th>n</th>"
             "<th>critical spin mean &plusmn; stderr</th><th>std</th><th>min &ndash; max</th>"
             "<th>eps at critical mean &plusmn; stderr</th><th>std</th><th>min &ndash; max</th>"
             "<th>lower bounds</th></tr>\n";
        for (const json& p : sw["stats"]) {
            o << "<tr>";
            cells(p, {"core_radius", "shell_cohesion", "interface_cohesion", "core_cohesion",
                      "particles", "replicates", "n"});
            o << "<td>" << mean_pm(p["critical_spin_mean"], p["critical_spin_stderr"])
              << "</td><td>" << cell_text(p["critical_spin_std"]) << "</td><td>"
              << range_text(p["critical_spin_min"], p["critical_spin_max"]) << "</td><td>"
              << mean_pm(p["eps_at_critical_mean"], p["eps_at_critical_stderr"])
              << "</td><td>" << cell_text(p["eps_at_critical_std"]) << "</td><td>"
              << range_text(p["eps_at_critical_min"], p["eps_at_critical_max"]) << "</td><td>"
              << cell_text(p["lower_bounds"]) << "</td></tr>\n";
        }
        o << "</table>\n<h3>Ellipticity at critical spin</h3>\n<p>Rows: strengths (shell, "
             "interface, core); columns: core radius R_b (0: homogeneous). <a href=\""
          << esc(eps_csv.at(name))
          << "\">CSV</a></p>\n<table>\n<tr><th>shell</th><th>interface</th>"
             "<th>core</th>";
        const json& t = sw["eps_table"];
        for (const json& c : t["core_radius"])
            o << "<th>R_b = " << cell_text(c) << "</th>";
        o << "</tr>\n";
        for (const json& row : t["rows"]) {
            o << "<tr><td>" << cell_text(row["shell_cohesion"]) << "</td><td>"
              << cell_text(row["interface_cohesion"]) << "</td><td>"
              << cell_text(row["core_cohesion"]) << "</td>";
            for (const json& cell : row["eps"]) {
                std::string s;
                for (const json& v : cell)
                    s += (s.empty() ? "" : "; ") + cell_text(v);
                o << "<td>" << s << "</td>";
            }
            o << "</tr>\n";
        }
        o << "</table>\n";
    }
    o << "</body>\n</html>\n";
    return o.str();
}

} // namespace

std::vector<std::string> write_report(const ReportOptions& o) {
    if (!fs::exists(o.db_path))
        throw std::invalid_argument("--db: no database at " + o.db_path);
    if (o.out_dir.empty())
        throw std::invalid_argument("--out: an output directory is needed");
    const std::string script = find_tool("plot_report.py");
    const Database db(o.db_path, Database::ReadOnly{});
    std::vector<std::string> names = db.sweeps();
    if (!o.sweep.empty()) {
        if (std::find(names.begin(), names.end(), o.sweep) == names.end())
            throw std::invalid_argument("--sweep: no sweep named '" + o.sweep + "' in " +
                                        o.db_path);
        names = {o.sweep};
    }
    if (names.empty())
        throw std::invalid_argument("--db: no sweeps in " + o.db_path);
    const json data = report_data(db, names);
    make_dirs(o.out_dir);
    std::vector<std::string> files;
    std::map<std::string, std::string> spin_csv, eps_csv, stats_csv;
    for (const json& sw : data["sweeps"]) {
        const std::string name = sw["name"];
        spin_csv[name] = name + "_critical_spins.csv";
        eps_csv[name] = name + "_eps_at_critical.csv";
        stats_csv[name] = name + "_critical_spin_stats.csv";
        write_file_atomic(o.out_dir + "/" + spin_csv[name],
                          format_result(db.critical_spins(name), "csv"));
        write_file_atomic(o.out_dir + "/" + eps_csv[name], eps_table_csv(sw));
        write_file_atomic(o.out_dir + "/" + stats_csv[name],
                          format_result(db.critical_spin_stats(name), "csv"));
        files.push_back(spin_csv[name]);
        files.push_back(eps_csv[name]);
        files.push_back(stats_csv[name]);
    }
    write_file_atomic(o.out_dir + "/report.json", data.dump(1) + "\n");
    files.push_back("report.json");
    run_python(script, {o.out_dir + "/report.json", o.out_dir});
    for (const json& sw : data["sweeps"])
        for (const auto& [kind, file] : sw["figures"].items()) {
            if (!fs::exists(o.out_dir + "/" + file.get<std::string>()))
                throw std::runtime_error(script + " did not write " + file.get<std::string>());
            files.push_back(file);
        }
    write_file_atomic(o.out_dir + "/index.html", index_html(data, spin_csv, eps_csv, stats_csv));
    files.push_back("index.html");
    return files;
}

// --- render ----------------------------------------------------------------------------------

namespace {

/// Where the displacements of a render start from: the failure-pattern reference of the
/// run's newest checkpoint that holds one and reads whole (spinup/pattern/x and surface, the
/// positions at the start of the spin-up and the surface layer, per slot with state/id), else
/// the initial snapshot (a run written before the pattern measures, or its checkpoints removed).
json pattern_reference_source(const std::string& run_dir) {
    std::string why = "no checkpoints in " + run_dir + "/checkpoints";
    for (const std::string& path : list_checkpoints(run_dir + "/checkpoints")) {
        try {
            const H5File f(path, H5File::Mode::Read);
            if (!f.exists("spinup/pattern/x") || !f.exists("spinup/pattern/surface") ||
                !f.exists("state/id")) {
                why = "checkpoint " + fs::path(path).filename().string() +
                      " has no spinup/pattern (written before the pattern measures)";
                continue;
            }
            std::vector<std::int32_t> since{0};
            if (f.exists("spinup/pattern/since_hold"))
                f.read("spinup/pattern/since_hold", since);
            return {{"source", "checkpoint"},
                    {"file", fs::absolute(path).string()},
                    {"since_hold", since.empty() ? 0 : since[0]}};
        } catch (const std::exception& e) {
            why = "checkpoint " + fs::path(path).filename().string() + " unreadable (" + e.what() +
                  ")";
        }
    }
    return {{"source", "initial_snapshot"}, {"why", why}};
}

} // namespace

std::vector<std::string> write_render(const RenderOptions& o) {
    const std::string result_path = o.run_dir + "/result.json";
    if (!fs::exists(result_path))
        throw std::invalid_argument("RUN_DIR: no result.json in " + o.run_dir +
                                    " (render needs a finished run)");
    if (o.out_dir.empty())
        throw std::invalid_argument("--out: an output directory is needed");
    const std::string script = find_tool("plot_render.py");
    const json res = json::parse(read_file(result_path));
    const auto snaps = list_snapshots(o.run_dir);
    std::map<int, SnapshotInfo> by_hold;
    for (const auto& s : snaps)
        by_hold[s.hold] = s;
    if (!by_hold.count(kInitialSnapshot) || by_hold.size() < 2)
        throw std::invalid_argument("RUN_DIR: " + o.run_dir +
                                    " has no snapshot series (snapshots/initial.h5 and hold "
                                    "snapshots; written by rubble runs since issue 8)");
    auto state = [&](const std::string& name, int hold, const std::string& what) {
        const auto it = by_hold.find(hold);
        if (it == by_hold.end())
            throw std::runtime_error("RUN_DIR: " + o.run_dir + " has no snapshot of hold " +
                                     std::to_string(hold) + " (" + what + ")");
        return json{{"name", name},
                    {"what", what},
                    {"file", (fs::absolute(o.run_dir) / it->second.file).string()},
                    {"hold", hold},
                    {"time", it->second.time},
                    {"imposed_spin", it->second.imposed_spin}};
    };
    const int last = by_hold.rbegin()->first;
    const int critical = res.value("critical_hold", -1);
    const int failure = res.value("failure_hold", -1);
    const int first_hold = std::next(by_hold.begin())->first;
    json spec;
    spec["run_id"] = res.value("run_id", std::string());
    const json& sc = res.at("scene");
    spec["title"] = "run " + res.value("run_id", std::string()) + ": N " +
                    std::to_string(sc.at("particles").get<int>()) + ", R_b " +
                    fmt(sc.at("core_radius").get<double>()) + ", cohesion shell " +
                    fmt(sc.at("cohesion").at("shell").get<double>()) + " interface " +
                    fmt(sc.at("cohesion").at("interface").get<double>()) + " core " +
                    fmt(sc.at("cohesion").at("core").get<double>());
    spec["critical_spin"] = res.value("critical_spin", 0.0);
    spec["initial"] = state("initial", kInitialSnapshot, "before spin-up");
    spec["sections"] = json::array();
    if (critical >= 0)
        spec["sections"].push_back(state("critical", critical, "at the critical spin"));
    spec["sections"].push_back(state("end", last, "at the end of the run"));
    if (failure > first_hold)
        spec["displacement"] = state("before_failure", failure - 1, "the hold before failure");
    else
        spec["displacement"] = state("before_failure", last,
                                     failure >= 0 ? "the failure hold (failure at the first hold)"
                                                  : "the last hold (no failure)");
    // the last hold, which result.json's failure_pattern and pattern.end describe
    if (spec["displacement"]["hold"].get<int>() != last)
        spec["displacement_end"] = state("end", last, "the last hold");
    spec["failure_pattern"] = res.value("failure_pattern", json());
    spec["pattern_end"] = res.contains("pattern") && res.at("pattern").is_object()
                              ? res.at("pattern").value("end", json())
                              : json();
    spec["reference"] = pattern_reference_source(o.run_dir);
    json outputs = json::array();
    for (const json& s : spec["sections"])
        outputs.push_back("section_" + s["name"].get<std::string>() + ".png");
    outputs.push_back("displacement.png");
    if (spec.contains("displacement_end"))
        outputs.push_back("displacement_end.png");
    outputs.push_back("displacement.json");
    spec["outputs"] = outputs;
    make_dirs(o.out_dir);
    write_file_atomic(o.out_dir + "/render.json", spec.dump(1) + "\n");
    run_python(script, {o.out_dir + "/render.json", o.out_dir});
    std::vector<std::string> files{"render.json"};
    for (const json& f : outputs) {
        if (!fs::exists(o.out_dir + "/" + f.get<std::string>()))
            throw std::runtime_error(script + " did not write " + f.get<std::string>());
        files.push_back(f);
    }
    return files;
}

// --- command line ----------------------------------------------------------------------------

void register_report_commands(
    CLI::App& app, const std::function<void(const CLI::App*, std::function<int()>)>& add) {
    static ReportOptions ro;
    auto* rep = app.add_subcommand("report", "figures and tables of the sweeps of a database "
                                             "(PNG, CSV, index.html)");
    rep->add_option("--db", ro.db_path, "results database")->required();
    rep->add_option("--sweep", ro.sweep, "one sweep (default: every sweep)");
    rep->add_option("--out", ro.out_dir, "output directory")->required();
    add(rep, [] {
        const auto files = write_report(ro);
        std::printf("report: %zu files in %s; open %s/index.html\n", files.size(),
                    ro.out_dir.c_str(), ro.out_dir.c_str());
        return 0;
    });

    static RenderOptions rr;
    auto* ren = app.add_subcommand("render", "cross-sections of a finished run from its snapshots "
                                             "(PNG)");
    ren->add_option("run_dir", rr.run_dir, "run directory")->required();
    ren->add_option("--out", rr.out_dir, "output directory")->required();
    add(ren, [] {
        const auto files = write_render(rr);
        std::printf("render: %zu files in %s\n", files.size(), rr.out_dir.c_str());
        for (const auto& f : files)
            std::printf("  %s\n", f.c_str());
        return 0;
    });
}

} // namespace rubble
