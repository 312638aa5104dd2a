#include "pipeline/study/sweep.hpp"

#include "pipeline/io/files.hpp"
#include "pipeline/run/run.hpp"

#include <algorithm>
#include <cctype>
#include <set>
#include <sstream>
#include <stdexcept>

namespace rubble {

namespace {

using nlohmann::json;

[[noreturn]] void bad(const std::string& msg) { throw std::invalid_argument(msg); }

/// The resolved default scene, whose dotted paths are the valid axis names.
bool is_scene_key(const std::string& dotted) {
    static const json defaults = to_json(Scene{});
    std::string pointer(1, '/');
    pointer.reserve(dotted.size() + 1);
    for (char c : dotted) pointer.push_back(c == '.' ? '/' : c);
    const json::json_pointer p(pointer);
    return defaults.contains(p) && !defaults.at(p).is_object();
}

void set_dotted(json& j, const std::string& dotted, const json& value) {
    json* cur = &j;
    std::size_t start = 0;
    while (true) {
        const std::size_t dot = dotted.find('.', start);
        const std::string part = dotted.substr(start, dot == std::string::npos ? dotted.npos : dot - start);
        if (dot == std::string::npos) {
            (*cur)[part] = value;
            return;
        }
        if (!cur->contains(part) || !(*cur)[part].is_object()) (*cur)[part] = json::object();
        cur = &(*cur)[part];
        start = dot + 1;
    }
}

/// Axes of a section: name -> non-empty array of values, names must be scene keys.
std::vector<std::pair<std::string, json>> axes(const json& spec, const std::string& section,
                                               const std::string& name) {
    std::vector<std::pair<std::string, json>> out;
    if (!spec.contains(section)) return out;
    const json& a = spec.at(section);
    if (!a.is_object()) bad("sweep " + name + ": '" + section + "' must be an object of axes");
    for (const auto& [key, values] : a.items()) {
        if (!is_scene_key(key))
            bad("sweep " + name + ": " + section + " axis '" + key + "' names no scene key");
        if (!values.is_array())
            bad("sweep " + name + ": " + section + " axis '" + key + "' must be an array, got " + values.dump());
        if (values.empty()) bad("sweep " + name + ": " + section + " axis '" + key + "' is empty");
        out.emplace_back(key, values);
    }
    return out;
}

bool is_seed(const json& v) { return v.is_number_integer() && (v.is_number_unsigned() || v.get<std::int64_t>() >= 0); }

/// The packing seeds of `replicates`: a count n gives the base scene's seed and the n - 1
/// after it; a list gives itself. Without the key, the base scene's seed alone.
std::vector<std::uint64_t> replicate_seeds(const json& spec, const json& base,
                                           const std::vector<json>& points, const std::string& name) {
    std::uint64_t first = Scene{}.seed;
    if (base.contains("seed")) {
        const json& s = base["seed"];
        if (!is_seed(s))
            bad("sweep " + name + ": base.seed must be a non-negative integer, got " + s.dump());
        first = s.get<std::uint64_t>();
    }
    if (!spec.contains("replicates")) return {first};
    for (const json& p : points)
        if (p.contains("seed"))
            bad("sweep " + name + ": 'replicates' sets every run's packing seed; the point " +
                point_text(p) + " sets seed as an axis (use one or the other)");
    const json& r = spec["replicates"];
    std::vector<std::uint64_t> seeds;
    if (r.is_number_integer() || r.is_number_unsigned()) {
        const std::int64_t n = r.get<std::int64_t>();
        if (n < 1 || n > 1000)
            bad("sweep " + name + ": 'replicates' must be a count in [1, 1000] or a list of seeds, got " +
                r.dump());
        for (std::int64_t k = 0; k < n; ++k) seeds.push_back(first + static_cast<std::uint64_t>(k));
    } else if (r.is_array()) {
        if (r.empty()) bad("sweep " + name + ": 'replicates' is an empty list of seeds");
        std::set<std::uint64_t> seen;
        for (const json& s : r) {
            if (!is_seed(s))
                bad("sweep " + name + ": 'replicates': a seed must be a non-negative integer, got " +
                    s.dump());
            if (!seen.insert(s.get<std::uint64_t>()).second)
                bad("sweep " + name + ": 'replicates': seed " + s.dump() + " is listed twice");
            seeds.push_back(s.get<std::uint64_t>());
        }
    } else {
        bad("sweep " + name + ": 'replicates' must be a count in [1, 1000] or a list of seeds, got " +
            r.dump());
    }
    return seeds;
}

/// Refuses a spec that expands into more than kMaxSweepRuns runs (points x replicates, before
/// duplicates are removed), before anything is expanded: a few short axes cross into millions
/// of points, each a scene to validate and hash (a 400-byte spec took minutes).
void refuse_too_many_runs(const json& spec, const std::vector<std::pair<std::string, json>>& grid,
                          const std::vector<std::pair<std::string, json>>& zip,
                          const std::string& name) {
    // in double: the product of the axis lengths may not fit an integer, and it only needs
    // to be compared with the limit
    double points = !grid.empty() || !zip.empty() || !spec.contains("extra") ? 1.0 : 0.0;
    std::string shape;
    for (const auto& [k, v] : grid) {
        points *= double(v.size());
        shape += (shape.empty() ? "" : " x ") + std::to_string(v.size());
    }
    if (!zip.empty()) {
        points *= double(zip.front().second.size());
        shape += (shape.empty() ? "" : " x ") + std::to_string(zip.front().second.size()) + " (zip)";
    }
    if (spec.contains("extra") && spec["extra"].is_array()) {
        points += double(spec["extra"].size());
        shape += (shape.empty() ? "" : " + ") + std::to_string(spec["extra"].size()) + " extra";
    }
    std::uint64_t replicates = 1; // a count out of range is refused later, by replicate_seeds
    if (spec.contains("replicates")) {
        const json& r = spec["replicates"];
        if (r.is_number_unsigned())
            replicates = r.get<std::uint64_t>();
        else if (r.is_array())
            replicates = r.size();
    }
    if (points * double(replicates) > double(kMaxSweepRuns)) {
        std::ostringstream msg;
        msg << "sweep " << name << ": " << points << " points (" << shape << ") x " << replicates
            << " replicates is more than the " << kMaxSweepRuns
            << " runs a sweep may have (split it into several sweeps)";
        bad(msg.str());
    }
}

} // namespace

std::string point_text(const json& point) {
    std::string out;
    for (const auto& [k, v] : point.items()) out += (out.empty() ? "" : " ") + k + "=" + v.dump();
    return out.empty() ? "(base)" : out;
}

SweepPlan expand_sweep(const json& spec) {
    if (!spec.is_object()) bad("sweep: the spec must be a JSON object");
    static const std::set<std::string> known{"name",  "base",        "grid",      "zip",
                                             "extra", "description", "replicates"};
    for (const auto& [k, v] : spec.items())
        if (!known.count(k))
            bad("sweep: unknown key '" + k +
                "' (known: name, base, grid, zip, extra, replicates, description)");
    if (!spec.contains("name") || !spec["name"].is_string() || spec["name"].get<std::string>().empty())
        bad("sweep: 'name' must be a non-empty string");
    const std::string name = spec["name"];
    // the name is a database key, a directory name (docs/cluster.md) and a word in file names
    // of the report: letters, digits and . _ -, starting with a letter or digit
    const bool good_name =
        name.size() <= 100 && std::isalnum(static_cast<unsigned char>(name.front())) &&
        std::all_of(name.begin(), name.end(), [](char c) {
            return std::isalnum(static_cast<unsigned char>(c)) || c == '.' || c == '_' || c == '-';
        });
    if (!good_name)
        bad("sweep: 'name' must be letters, digits, '.', '_' or '-', starting with a letter or "
            "digit, at most 100 characters, got " + spec["name"].dump());
    const json base = spec.value("base", json::object());
    if (!base.is_object()) bad("sweep " + name + ": 'base' must be a scene object");
    const auto grid = axes(spec, "grid", name);
    const auto zip = axes(spec, "zip", name);
    for (const auto& [k, v] : zip)
        if (v.size() != zip.front().second.size())
            bad("sweep " + name + ": zip axes must have equal lengths: '" + zip.front().first + "' has " +
                std::to_string(zip.front().second.size()) + ", '" + k + "' has " + std::to_string(v.size()));
    std::set<std::string> seen_axes;
    for (const auto* list : {&grid, &zip})
        for (const auto& [k, v] : *list)
            if (!seen_axes.insert(k).second)
                bad("sweep " + name + ": axis '" + k + "' appears in both grid and zip");

    refuse_too_many_runs(spec, grid, zip, name);

    // Points: the grid crossed (first axis slowest, in key order), each crossed with the zip
    // tuples. A spec of extra points only runs just those, not the base as well.
    std::vector<json> points;
    if (!grid.empty() || !zip.empty() || !spec.contains("extra")) points.push_back(json::object());
    for (const auto& [k, values] : grid) {
        std::vector<json> next;
        if (points.empty()) points.push_back(json::object());
        for (const json& p : points)
            for (const json& v : values) {
                json q = p;
                q[k] = v;
                next.push_back(q);
            }
        points.swap(next);
    }
    if (!zip.empty()) {
        std::vector<json> next;
        for (const json& p : points)
            for (std::size_t i = 0; i < zip.front().second.size(); ++i) {
                json q = p;
                for (const auto& [k, values] : zip) q[k] = values[i];
                next.push_back(q);
            }
        points.swap(next);
    }
    if (spec.contains("extra")) {
        const json& extra = spec["extra"];
        if (!extra.is_array()) bad("sweep " + name + ": 'extra' must be an array of points");
        for (const json& e : extra) {
            if (!e.is_object() || e.empty())
                bad("sweep " + name + ": an 'extra' point must be a non-empty object of scene keys, got " + e.dump());
            for (const auto& [k, v] : e.items())
                if (!is_scene_key(k)) bad("sweep " + name + ": extra point key '" + k + "' names no scene key");
            points.push_back(e);
        }
    }

    SweepPlan plan;
    plan.name = name;
    plan.spec = spec;
    plan.seeds = replicate_seeds(spec, base, points, name);
    // Replicate-major: every point's first packing before any point's second, so that an
    // interrupted study has a whole first pass.
    std::set<std::string> ids;
    std::set<std::string> distinct_points;
    for (std::size_t rep = 0; rep < plan.seeds.size(); ++rep)
        for (const json& p : points) {
            json scene = base;
            for (const auto& [k, v] : p.items()) set_dotted(scene, k, v);
            if (spec.contains("replicates")) scene["seed"] = plan.seeds[rep];
            PlannedScene ps;
            try {
                ps.scene = parse_scene(scene);
            } catch (const std::invalid_argument& e) {
                bad("sweep " + name + ": run " + point_text(p) + ": " + e.what());
            }
            ps.run_id = run_id(ps.scene);
            ps.point = p;
            ps.replicate = static_cast<int>(rep);
            if (ids.insert(ps.run_id).second) {
                distinct_points.insert(p.dump());
                plan.runs.push_back(std::move(ps));
            }
        }
    plan.points = distinct_points.size();
    return plan;
}

SweepPlan load_sweep(const std::string& path) {
    const json spec = read_json_file(path, "sweep");
    try {
        return expand_sweep(spec);
    } catch (const std::invalid_argument& e) {
        throw std::invalid_argument(path + ": " + e.what());
    }
}

}  // namespace rubble
