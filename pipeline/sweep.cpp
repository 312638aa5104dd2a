#include "pipeline/sweep.hpp"

#include "pipeline/files.hpp"
#include "pipeline/run.hpp"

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

} // namespace

std::string point_text(const json& point) {
    std::string out;
    for (const auto& [k, v] : point.items()) out += (out.empty() ? "" : " ") + k + "=" + v.dump();
    return out.empty() ? "(base)" : out;
}

SweepPlan expand_sweep(const json& spec) {
    if (!spec.is_object()) bad("sweep: the spec must be a JSON object");
    static const std::set<std::string> known{"name", "base", "grid", "zip", "extra", "description"};
    for (const auto& [k, v] : spec.items())
        if (!known.count(k))
            bad("sweep: unknown key '" + k + "' (known: name, base, grid, zip, extra, description)");
    if (!spec.contains("name") || !spec["name"].is_string() || spec["name"].get<std::string>().empty())
        bad("sweep: 'name' must be a non-empty string");
    const std::string name = spec["name"];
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
    std::set<std::string> ids;
    for (const json& p : points) {
        json scene = base;
        for (const auto& [k, v] : p.items()) set_dotted(scene, k, v);
        PlannedScene ps;
        try {
            ps.scene = parse_scene(scene);
        } catch (const std::invalid_argument& e) {
            bad("sweep " + name + ": run " + point_text(p) + ": " + e.what());
        }
        ps.run_id = run_id(ps.scene);
        ps.point = p;
        if (ids.insert(ps.run_id).second) plan.runs.push_back(std::move(ps));
    }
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
