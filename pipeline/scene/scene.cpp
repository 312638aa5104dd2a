#include "pipeline/scene/scene.hpp"

#include "engine/analytic.hpp"

#include <algorithm>
#include <charconv>
#include <cmath>
#include <cstddef>
#include <fstream>
#include <limits>
#include <optional>
#include <set>
#include <span>
#include <stdexcept>
#include <string_view>
#include <variant>
#include <vector>

namespace rubble {

namespace {

using nlohmann::json;

// ---------------------------------------------------------------------------------------------
// The key table. Every key of a scene is one row: its dotted path (which is also the member
// expression, see RUBBLE_KEY), its allowed range, its one-line meaning and whether it determines
// the prepared packing. Parsing, validation, to_json, packing_json and the Markdown schema all
// walk this one table; the type and the default come from the member itself.

/// One end of an allowed interval.
struct Bound {
    double value;
    bool inclusive;
};

/// Allowed interval of a numeric key; an absent end is unbounded.
struct Range {
    std::optional<Bound> lo;
    std::optional<Bound> hi;
};

constexpr Range unbounded() {
    return {};
}
constexpr Range at_least(double a) {
    return {Bound{a, true}, std::nullopt};
}
constexpr Range above(double a) {
    return {Bound{a, false}, std::nullopt};
}
constexpr Range closed(double a, double b) {
    return {Bound{a, true}, Bound{b, true}};
}
constexpr Range closed_open(double a, double b) {
    return {Bound{a, true}, Bound{b, false}};
}
constexpr Range open_closed(double a, double b) {
    return {Bound{a, false}, Bound{b, true}};
}
constexpr Range open(double a, double b) {
    return {Bound{a, false}, Bound{b, false}};
}

/// Where a key's value lives in a Scene; the alternative also gives the key's JSON type.
using Field = std::variant<double& (*)(Scene&), int& (*)(Scene&), std::uint64_t& (*)(Scene&),
                           std::string& (*)(Scene&)>;

/// Does the key determine the prepared packing (docs/model.md section 7, steps 1-4)?
constexpr bool kPacking = true;
constexpr bool kRun = false;

/// One row of the key table.
struct Key {
    std::string_view path;                          ///< dotted path, e.g. "spinup.d_omega"
    Field field;                                    ///< accessor of the member
    Range range;                                    ///< allowed values of a number
    std::string_view doc;                           ///< one-line meaning, with its unit
    bool packing = kRun;                            ///< part of packing_json
    std::span<const std::string_view> choices = {}; ///< allowed values of a string
    std::string_view greater_than = {};             ///< path of a key this value must exceed
};

constexpr std::string_view kGravityMethods[] = {"direct", "tree"};
constexpr std::string_view kGravitySchemes[] = {"impulse", "corotating"};
constexpr std::string_view kSpringFrames[] = {"turning", "lab"};
constexpr std::string_view kLimitBases[] = {"net", "repulsive"};

// The path is the member expression, so a row cannot name one key and read another.
// clang-format off
#define RUBBLE_KEY(member) #member, +[](Scene& s) -> auto& { return s.member; }

constexpr Key kKeys[] = {
    {RUBBLE_KEY(particles), closed(10, 1e7), "N, the number of grains", kPacking},
    {RUBBLE_KEY(seed), at_least(0), "seed of the random placement", kPacking},
    {RUBBLE_KEY(core_radius), closed_open(0, 1), "R_b, radius of the core [R]; 0 = homogeneous"},

    {RUBBLE_KEY(cohesion.shell), closed(0, 100), "sigma_c of shell-shell contacts [pi rho^2 G R^2]"},
    {RUBBLE_KEY(cohesion.interface), closed(0, 100),
     "sigma_c of core-shell contacts [pi rho^2 G R^2]"},
    {RUBBLE_KEY(cohesion.core), closed(0, 100), "sigma_c of core-core contacts [pi rho^2 G R^2]"},

    {RUBBLE_KEY(spinup.omega0), closed(0, 10), "initial spin about +z [sqrt(pi rho G)]"},
    {RUBBLE_KEY(spinup.start_fraction), closed_open(0, 1),
     "> 0: start at this fraction of the Drucker-Prager spin of the weakest cohesion instead of "
     "omega0 (docs/defaults.md)"},
    {RUBBLE_KEY(spinup.d_omega), open_closed(0, 0.1), "spin increment per hold [sqrt(pi rho G)]"},
    {RUBBLE_KEY(spinup.hold_time), closed(0.01, 1000), "T_hold, time between increments [1/sqrt(pi rho G)]"},
    {RUBBLE_KEY(spinup.max_spin), unbounded(),
     "stop when the imposed spin exceeds this [sqrt(pi rho G)]", kRun, {}, "spinup.omega0"},
    {RUBBLE_KEY(spinup.samples), at_least(1),
     "spin samples averaged over the second half of a hold"},

    {RUBBLE_KEY(stop.holds_after_failure), at_least(0),
     "holds run after the first hold of failure"},

    {RUBBLE_KEY(failure.deficit), closed(0.01, 10),
     "failure (stall): a hold gains less than its increment minus this times d_omega"},
    {RUBBLE_KEY(failure.lag), closed(0.1, 100),
     "failure (lag): the measured spin below the imposed one by more than this times d_omega"},
    {RUBBLE_KEY(failure.mass_loss), closed(1e-5, 0.5),
     "failure also: the main body lost more than this fraction of its mass"},

    {RUBBLE_KEY(grains.size_ratio), at_least(1), "r_max / r_min of the uniform radius distribution",
     kPacking},
    {RUBBLE_KEY(grains.filling_fraction), open_closed(0, 0.74), "phi = sum r_i^3 / R^3", kPacking},

    {RUBBLE_KEY(contact.overlap), closed(1e-5, 0.05),
     "typical central overlap over the mean radius (sets k_n)", kPacking},
    {RUBBLE_KEY(contact.restitution), closed(0.01, 1),
     "restitution at the surface escape speed, mean pair (sets gamma_n)", kPacking},
    {RUBBLE_KEY(contact.mu), closed(0, 10), "sliding friction coefficient"},
    {RUBBLE_KEY(contact.mu_r), closed(0, 10), "rolling friction coefficient"},
    {RUBBLE_KEY(contact.eta_r), closed(0, 10), "rolling damping ratio"},
    {RUBBLE_KEY(contact.kt_ratio), open_closed(0, 1), "k_t over the linearized normal stiffness",
     kPacking},
    {RUBBLE_KEY(contact.friction_angle), open(0, 90),
     "theta of sigma_t = sigma_c / tan(theta) [deg]"},
    {RUBBLE_KEY(contact.spring_frame), unbounded(),
     "the tangential and rolling springs are carried with the pair by the tilt of the normal and "
     "the twirl about it by the pair's mean spin (turning: attached to both grains), or by the "
     "tilt alone (lab: a spring in a rigidly spinning body stays fixed in space)",
     kRun, kSpringFrames},
    {RUBBLE_KEY(contact.limit_basis), unbounded(),
     "the normal force of the sliding and rolling limits mu F_n, mu_r R_r F_n: net, the magnitude of f_n with "
     "cohesion (the study's text), or repulsive, max(f_e + f_d, 0) without it (adhesive-contact "
     "practice)",
     kRun, kLimitBases},

    {RUBBLE_KEY(gravity.method), unbounded(), "self-gravity by direct summation or a tree",
     kPacking, kGravityMethods},
    {RUBBLE_KEY(gravity.theta), open_closed(0, 1),
     "tree opening angle (at most 1, where the expansion converges)", kPacking},
    {RUBBLE_KEY(gravity.scheme), unbounded(),
     "between evaluations: impulse kicks at both ends of K steps, or the last evaluation held "
     "every step and turned with the body's spin I^-1 L", kRun, kGravitySchemes},
    {RUBBLE_KEY(gravity.every), at_least(0),
     "steps between gravity evaluations; 0 = chosen by the scheme (corotating: from "
     "gravity.tolerance; impulse: from gravity.accuracy and gravity.kick_limit)"},
    {RUBBLE_KEY(gravity.accuracy), open_closed(0, 0.01),
     "impulse, every = 0: bound on the impulse error (Omega tau)^2 / 12 of gravity kicks tau apart, "
     "Omega = max(spinup.max_spin, sqrt(4/3))"},
    {RUBBLE_KEY(gravity.kick_limit), open_closed(0, 100),
     "impulse, every = 0: kicks at most this many Hertz durations of the smallest pair apart "
     "(impulse kicks excite the contact oscillation; docs/defaults.md)"},
    {RUBBLE_KEY(gravity.tolerance), open_closed(0, 0.1),
     "corotating, every = 0: each interval is set so that gravity changes by about this (rms, "
     "relative) from the held force over it"},
    {RUBBLE_KEY(gravity.max_interval), above(0),
     "corotating, every = 0: the longest interval between evaluations [1/sqrt(pi rho G)]"},

    {RUBBLE_KEY(time.steps_per_contact), at_least(10), "Hertz duration of the smallest pair over dt",
     kPacking},
    {RUBBLE_KEY(time.max_overlap), open_closed(0, 0.5),
     "stop when an overlap passes this fraction of a radius", kPacking},

    {RUBBLE_KEY(escape.removal_radius), above(1), "unbound grains beyond this distance leave [R]"},

    {RUBBLE_KEY(preparation.cloud_radius), above(1), "radius of the initial random cloud [R]",
     kPacking},
    {RUBBLE_KEY(preparation.collapse_time), above(0),
     "gravitational collapse with drag [1/sqrt(pi rho G)]", kPacking},
    {RUBBLE_KEY(preparation.drag), at_least(0),
     "drag rate during collapse and compaction [sqrt(pi rho G)]", kPacking},
    {RUBBLE_KEY(preparation.compaction_time), above(0),
     "the wall shrinks to R over this time [1/sqrt(pi rho G)]", kPacking},
    {RUBBLE_KEY(preparation.target_filling), closed_open(0, 0.74),
     "the wall stops shrinking once the interior filling fraction (grain volume of the centres "
     "within 0.8 of the dynamical radius, as result.json reports it) reaches this; 0 = by "
     "preparation.wall_pressure alone", kPacking},
    {RUBBLE_KEY(preparation.wall_pressure), above(0),
     "the wall also stops once its pressure exceeds this [pi rho^2 G R^2]", kPacking},
    {RUBBLE_KEY(preparation.relax_time), above(0),
     "relaxation after the wall is removed [1/sqrt(pi rho G)]", kPacking},
    {RUBBLE_KEY(preparation.mu), at_least(0),
     "sliding friction of the contacts during collapse, compaction and relaxation (a "
     "preparation device: frictional grains jam looser; the run's friction starts at spin-up)",
     kPacking},
    {RUBBLE_KEY(preparation.gravity_every), at_least(1),
     "steps between gravity evaluations during preparation", kPacking},

    {RUBBLE_KEY(output.snapshot_every), at_least(0),
     "keep the snapshot of every this many holds (besides the initial, critical, failure and last); 0 = those only"},
};
// clang-format on

#undef RUBBLE_KEY

// ---------------------------------------------------------------------------------------------
// Compile-time checks that the table covers the structs of scene.hpp: a member added there
// without a row here (or a row given twice) fails to build.

/// Converts to anything: counts the members of an aggregate by how many initializers it takes.
struct AnyMember {
    template <class T> operator T() const; // declared only: used in unevaluated contexts
};

template <class T, class... A> constexpr std::size_t member_count() {
    if constexpr (requires { T{A{}..., AnyMember{}}; })
        return member_count<T, A..., AnyMember>();
    else
        return sizeof...(A);
}

constexpr std::string_view section_of(std::string_view path) {
    const auto dot = path.find('.');
    return dot == std::string_view::npos ? std::string_view{} : path.substr(0, dot);
}

constexpr std::size_t rows_in(std::string_view section) {
    std::size_t n = 0;
    for (const Key& k : kKeys)
        if (section_of(k.path) == section)
            ++n;
    return n;
}

/// Top-level members of Scene: plain keys plus one per section.
constexpr std::size_t top_level_rows() {
    std::size_t n = 0;
    for (std::size_t i = 0; i < std::size(kKeys); ++i) {
        const std::string_view sec = section_of(kKeys[i].path);
        bool first = true;
        for (std::size_t j = 0; j < i; ++j)
            if (!sec.empty() && section_of(kKeys[j].path) == sec)
                first = false;
        if (first)
            ++n;
    }
    return n;
}

constexpr bool paths_unique_and_plain() {
    for (std::size_t i = 0; i < std::size(kKeys); ++i) {
        for (std::size_t j = 0; j < i; ++j)
            if (kKeys[i].path == kKeys[j].path)
                return false;
        // Sections are one level deep, and the doc fits in a Markdown table cell.
        if (kKeys[i].path.find('.') != kKeys[i].path.rfind('.'))
            return false;
        if (kKeys[i].doc.find_first_of("|\n") != std::string_view::npos)
            return false;
    }
    return true;
}

static_assert(paths_unique_and_plain(), "kKeys: a path is repeated or a doc has '|'");
static_assert(top_level_rows() == member_count<Scene>(), "a member of Scene has no row in kKeys");
static_assert(rows_in("cohesion") == member_count<Cohesion>(), "Cohesion: add its row to kKeys");
static_assert(rows_in("spinup") == member_count<SpinupSpec>(), "SpinupSpec: add its row to kKeys");
static_assert(rows_in("stop") == member_count<StopSpec>(), "StopSpec: add its row to kKeys");
static_assert(rows_in("failure") == member_count<FailureThresholds>(), "FailureThresholds: add its row");
static_assert(rows_in("grains") == member_count<GrainsSpec>(), "GrainsSpec: add its row to kKeys");
// ContactSpec's first element is its base, ContactMaterial, one element of many members
static_assert(rows_in("contact") == member_count<ContactMaterial>() + member_count<ContactSpec>() - 1,
              "ContactSpec or ContactMaterial: add its row");
static_assert(rows_in("gravity") == member_count<GravitySpec>(), "GravitySpec: add its row");
static_assert(rows_in("time") == member_count<TimeSpec>(), "TimeSpec: add its row to kKeys");
static_assert(rows_in("escape") == member_count<EscapeSpec>(), "EscapeSpec: add its row to kKeys");
static_assert(rows_in("preparation") ==
                  member_count<PreparationSettings>() + member_count<PreparationSpec>() - 1,
              "PreparationSpec or PreparationSettings: add its row to kKeys");
static_assert(rows_in("output") == member_count<OutputSpec>(), "OutputSpec: add its row to kKeys");

// ---------------------------------------------------------------------------------------------
// Formatting.

/// Shortest decimal that reads back as x: 0.0055, 30, 1e-08.
std::string format_number(double x) {
    char buf[64];
    const auto r = std::to_chars(buf, buf + sizeof buf, x);
    return std::string(buf, r.ptr);
}

/// A JSON value as it appears in a message, shortened if long.
std::string shown(const json& v) {
    if (v.is_number_float() && !std::isfinite(v.get<double>()))
        return format_number(v.get<double>()); // dump() would print null
    std::string s = v.dump();
    if (s.size() > 60)
        s = s.substr(0, 57) + "...";
    return s;
}

std::string bound_text(const Bound& b) {
    return format_number(b.value);
}

/// "[0, 1)", ">= 0", "> 0"; empty when unbounded.
std::string interval_text(const Range& r) {
    if (r.lo && r.hi)
        return std::string(r.lo->inclusive ? "[" : "(") + bound_text(*r.lo) + ", " +
               bound_text(*r.hi) + (r.hi->inclusive ? "]" : ")");
    if (r.lo)
        return std::string(r.lo->inclusive ? ">= " : "> ") + bound_text(*r.lo);
    if (r.hi)
        return std::string(r.hi->inclusive ? "<= " : "< ") + bound_text(*r.hi);
    return {};
}

/// What follows "must be": "in [0, 1)", ">= 0".
std::string range_phrase(const Range& r) {
    return (r.lo && r.hi ? "in " : "") + interval_text(r);
}

std::string choices_text(std::span<const std::string_view> choices) {
    std::string s;
    for (std::size_t i = 0; i < choices.size(); ++i)
        s += (i ? ", \"" : "\"") + std::string(choices[i]) + "\"";
    return s;
}

[[noreturn]] void fail(std::string_view path, const std::string& what, const std::string& got) {
    throw std::invalid_argument("scene." + std::string(path) + ": " + what + ", got " + got);
}

[[noreturn]] void fail(std::string_view path, const std::string& what, const json& got) {
    fail(path, what, shown(got));
}

// ---------------------------------------------------------------------------------------------
// Reading values.

bool within(double x, const Range& r) {
    if (r.lo && (r.lo->inclusive ? x < r.lo->value : x <= r.lo->value))
        return false;
    if (r.hi && (r.hi->inclusive ? x > r.hi->value : x >= r.hi->value))
        return false;
    return true;
}

void check_range(const Key& k, double x, const json& v) {
    if (!within(x, k.range))
        fail(k.path, "must be " + range_phrase(k.range), v);
}

void read_into(const Key& k, const json& v, double& out) {
    if (!v.is_number())
        fail(k.path, "must be a number", v);
    const double x = v.get<double>();
    if (!std::isfinite(x))
        fail(k.path, "must be finite", v);
    check_range(k, x, v);
    out = x == 0.0 ? 0.0 : x; // -0.0 is 0: one resolved scene, one run id
}

/// The value of an integer key as a double (exact for the bounds used): a JSON integer, or a
/// number with an integral value (3000.0 is read as 3000, 2.5 is refused).
double integral_value(const Key& k, const json& v) {
    if (!v.is_number())
        fail(k.path, "must be an integer", v);
    const double x = v.get<double>();
    if (v.is_number_float() && (!std::isfinite(x) || std::trunc(x) != x))
        fail(k.path, "must be an integer", v);
    check_range(k, x, v);
    return x;
}

void read_into(const Key& k, const json& v, int& out) {
    const double x = integral_value(k, v);
    constexpr int lo = std::numeric_limits<int>::min();
    constexpr int hi = std::numeric_limits<int>::max();
    if (x < lo)
        fail(k.path, "must be >= " + std::to_string(lo), v);
    if (x > hi)
        fail(k.path, "must be <= " + std::to_string(hi), v);
    out = static_cast<int>(x);
}

void read_into(const Key& k, const json& v, std::uint64_t& out) {
    const double x = integral_value(k, v);
    if (v.is_number_unsigned()) {
        out = v.get<std::uint64_t>(); // exact, even above 2^53
        return;
    }
    if (x < 0)
        fail(k.path, "must be >= 0", v);
    constexpr double two_to_64 = 18446744073709551616.0;
    if (x >= two_to_64)
        fail(k.path, "must be <= " + std::to_string(std::numeric_limits<std::uint64_t>::max()), v);
    out = v.is_number_integer() ? static_cast<std::uint64_t>(v.get<std::int64_t>())
                                : static_cast<std::uint64_t>(x);
}

void read_into(const Key& k, const json& v, std::string& out) {
    if (!v.is_string())
        fail(k.path, "must be a string", v);
    const auto& s = v.get_ref<const std::string&>();
    if (!k.choices.empty() && std::find(k.choices.begin(), k.choices.end(), s) == k.choices.end())
        fail(k.path, "must be one of " + choices_text(k.choices), v);
    out = s;
}

const Key* find_key(std::string_view path) {
    for (const Key& k : kKeys)
        if (k.path == path)
            return &k;
    return nullptr;
}

bool is_section(std::string_view path) {
    return !path.empty() && std::any_of(std::begin(kKeys), std::end(kKeys),
                                        [&](const Key& k) { return section_of(k.path) == path; });
}

double number_at(const Key& k, Scene& s) {
    return std::visit(
        [&](auto ref) -> double {
            if constexpr (std::is_arithmetic_v<std::remove_reference_t<decltype(ref(s))>>)
                return static_cast<double>(ref(s));
            else
                throw std::logic_error("scene: greater_than on a string key");
        },
        k.field);
}

json value_at(const Key& k, Scene& s) {
    return std::visit([&](auto ref) { return json(ref(s)); }, k.field);
}

/// The keys of s (all, or only the packing ones) as nested objects.
json keys_to_json(const Scene& s, bool packing_only) {
    Scene copy = s; // the accessors take a mutable scene
    json j = json::object();
    for (const Key& k : kKeys) {
        if (packing_only && !k.packing)
            continue;
        std::string pointer;
        for (const char c : k.path)
            pointer += c == '.' ? '/' : c;
        j[json::json_pointer("/" + pointer)] = value_at(k, copy);
    }
    return j;
}

// ---------------------------------------------------------------------------------------------
// Unknown keys: suggest the closest known one.

std::size_t edit_distance(std::string_view a, std::string_view b) {
    std::vector<std::size_t> row(b.size() + 1);
    for (std::size_t j = 0; j <= b.size(); ++j)
        row[j] = j;
    for (std::size_t i = 1; i <= a.size(); ++i) {
        std::size_t diag = row[0];
        row[0] = i;
        for (std::size_t j = 1; j <= b.size(); ++j) {
            const std::size_t up = row[j];
            row[j] = std::min({row[j] + 1, row[j - 1] + 1, diag + (a[i - 1] != b[j - 1])});
            diag = up;
        }
    }
    return row[b.size()];
}

std::string_view last_name(std::string_view path) {
    const auto dot = path.rfind('.');
    return dot == std::string_view::npos ? path : path.substr(dot + 1);
}

/// The known key or section closest to path, if close enough to be a typo or a key put in the
/// wrong section ('mu' or 'spinup.mu' for 'contact.mu').
std::optional<std::string> suggestion(std::string_view path) {
    std::vector<std::string_view> candidates;
    for (const Key& k : kKeys) {
        const std::string_view sec = section_of(k.path);
        if (!sec.empty() &&
            std::find(candidates.begin(), candidates.end(), sec) == candidates.end())
            candidates.push_back(sec);
        candidates.push_back(k.path);
    }
    const std::string_view name = last_name(path);
    const std::size_t limit = std::max<std::size_t>(1, name.size() / 3);
    std::optional<std::string> best;
    std::size_t best_score = limit + 1;
    for (const std::string_view c : candidates) {
        // A right name in the wrong section costs one edit.
        const std::size_t score =
            std::min(edit_distance(path, c), edit_distance(name, last_name(c)) + 1);
        if (score < best_score) {
            best_score = score;
            best = std::string(c);
        }
    }
    return best;
}

[[noreturn]] void unknown_key(const std::string& path) {
    std::string msg = "scene: unknown key '" + path + "'";
    if (const auto s = suggestion(path))
        msg += "; did you mean '" + *s + "'?";
    throw std::invalid_argument(msg);
}

void read_object(const json& obj, const std::string& prefix, Scene& s) {
    for (const auto& item : obj.items()) {
        // not a structured binding: the lambda below captures v (clang 14 refuses that)
        const std::string& name = item.key();
        const json& v = item.value();
        if (name.find('.') != std::string::npos)
            throw std::invalid_argument("scene: key '" + (prefix.empty() ? "" : prefix + ".") +
                                        name + "' contains '.'; write sections as nested objects");
        const std::string path = prefix.empty() ? name : prefix + "." + name;
        if (const Key* k = find_key(path)) {
            std::visit([&](auto ref) { read_into(*k, v, ref(s)); }, k->field);
        } else if (is_section(path)) {
            if (!v.is_object())
                fail(path, "must be an object", v);
            read_object(v, path, s);
        } else {
            unknown_key(path);
        }
    }
}

/// Throws if a key appears twice in one object: nlohmann would silently keep the last one;
/// and if objects and arrays nest deeper than kMaxDepth: no scene or spec needs more than a
/// few levels, and a document nested thousands deep would exhaust the stack where it is
/// formatted or destroyed.
class DuplicateKeyCheck {
public:
    static constexpr int kMaxDepth = 32;
    explicit DuplicateKeyCheck(std::string kind) : m_kind(std::move(kind)) {}
    bool operator()(int depth, json::parse_event_t event, json& parsed) {
        if ((event == json::parse_event_t::object_start || event == json::parse_event_t::array_start) &&
            depth >= kMaxDepth)
            throw std::invalid_argument(m_kind + ": objects and arrays nested deeper than " +
                                        std::to_string(kMaxDepth) + " levels" +
                                        (m_pending.empty() ? "" : " (under '" + m_pending + "')"));
        switch (event) {
        case json::parse_event_t::object_start:
            m_frames.push_back({m_pending, {}});
            break;
        case json::parse_event_t::object_end:
            m_frames.pop_back();
            break;
        case json::parse_event_t::key: {
            Frame& f = m_frames.back();
            const auto& name = parsed.get_ref<const std::string&>();
            m_pending = f.path.empty() ? name : f.path + "." + name;
            if (!f.seen.insert(name).second)
                throw std::invalid_argument(m_kind + ": duplicate key '" + m_pending + "'");
            break;
        }
        default:
            break;
        }
        return true;
    }

private:
    struct Frame {
        std::string path;
        std::set<std::string> seen;
    };
    std::string m_kind;
    std::vector<Frame> m_frames;
    std::string m_pending;
};

} // namespace

Scene parse_scene(const json& j) {
    if (!j.is_object())
        throw std::invalid_argument("scene: must be an object, got " + shown(j));
    Scene s;
    read_object(j, "", s);
    for (const Key& k : kKeys) {
        if (k.greater_than.empty())
            continue;
        const Key* other = find_key(k.greater_than);
        const double x = number_at(k, s);
        const double y = number_at(*other, s);
        if (!(x > y))
            fail(k.path, "must be > " + std::string(other->path) + " (" + format_number(y) + ")",
                 format_number(x));
    }
    if (s.spinup.start_fraction > 0.0) {
        if (s.spinup.omega0 > 0.0)
            fail("spinup.start_fraction",
                 "cannot be combined with spinup.omega0 = " + format_number(s.spinup.omega0) +
                     " (set one of the two)",
                 format_number(s.spinup.start_fraction));
        const double w0 = start_spin(s);
        if (!(s.spinup.max_spin > w0))
            fail("spinup.max_spin",
                 "must be > the start spin " + format_number(w0) + " that spinup.start_fraction = " +
                     format_number(s.spinup.start_fraction) + " gives",
                 format_number(s.spinup.max_spin));
    }
    return s;
}

double start_spin(const Scene& s) {
    if (!(s.spinup.start_fraction > 0.0))
        return s.spinup.omega0;
    const double weakest =
        s.core_radius > 0.0
            ? std::min({s.cohesion.shell, s.cohesion.interface, s.cohesion.core})
            : s.cohesion.shell;
    return s.spinup.start_fraction * drucker_prager_spin(weakest, s.contact.friction_angle);
}

namespace {

/// The strict parse of read_json_file and parse_json_text; errors name `where` (a path, or
/// nothing).
template <class Input> json parse_strict(Input&& in, const std::string& kind, const std::string& where) {
    const std::string prefix = where.empty() ? "" : where + ": ";
    try {
        return json::parse(std::forward<Input>(in), DuplicateKeyCheck{kind});
    } catch (const json::exception& e) {
        // a parse error, or out_of_range.406 ("number overflow parsing '1e400'"): e.what() is
        // "[json.exception.parse_error.101] parse error at line 3, column 1: ..."
        std::string what = e.what();
        if (const auto close = what.find("] "); what.starts_with("[json.") && close != what.npos)
            what = what.substr(close + 2);
        throw std::invalid_argument(prefix + "malformed JSON: " + what);
    } catch (const std::invalid_argument& e) {
        throw std::invalid_argument(prefix + e.what());
    }
}

} // namespace

json read_json_file(const std::string& path, const std::string& kind) {
    std::ifstream in(path);
    if (!in)
        throw std::runtime_error(path + ": cannot open " + kind + " file");
    return parse_strict(in, kind, path);
}

json parse_json_text(std::string_view text, const std::string& kind) {
    return parse_strict(text, kind, "");
}

Scene load_scene(const std::string& path) {
    const json j = read_json_file(path, "scene");
    try {
        return parse_scene(j);
    } catch (const std::invalid_argument& e) {
        throw std::invalid_argument(path + ": " + e.what());
    }
}

json to_json(const Scene& s) {
    return keys_to_json(s, false);
}

json packing_json(const Scene& s) {
    return keys_to_json(s, true);
}

std::string scene_schema_markdown() {
    Scene defaults;
    std::string md = "| key | type | default | range | meaning |\n|---|---|---|---|---|\n";
    for (const Key& k : kKeys) {
        const char* type = std::visit(
            [](auto ref) {
                using T = std::remove_reference_t<decltype(ref(std::declval<Scene&>()))>;
                if constexpr (std::is_same_v<T, double>)
                    return "number";
                else if constexpr (std::is_same_v<T, int>)
                    return "integer";
                else if constexpr (std::is_same_v<T, std::uint64_t>)
                    return "integer (64-bit)";
                else
                    return "string";
            },
            k.field);
        const json d = value_at(k, defaults);
        const std::string def = d.is_number_float() ? format_number(d.get<double>()) : d.dump();
        std::string range;
        if (!k.choices.empty()) {
            for (std::size_t i = 0; i < k.choices.size(); ++i)
                range += (i ? " or `\"" : "`\"") + std::string(k.choices[i]) + "\"`";
        } else {
            std::string r = interval_text(k.range);
            if (!k.greater_than.empty())
                r += (r.empty() ? "> " : " and > ") + std::string(k.greater_than);
            range = r.empty() ? "any" : "`" + r + "`";
        }
        md += "| `" + std::string(k.path) + "` | " + type + " | `" + def + "` | " + range + " | " +
              std::string(k.doc) + " |\n";
    }
    md +=
        "\nThe packing (`packing_json`, what a prepared aggregate is cached by) is determined by ";
    bool first = true;
    for (const Key& k : kKeys) {
        if (!k.packing)
            continue;
        md += (first ? "`" : ", `") + std::string(k.path) + "`";
        first = false;
    }
    md += ".\n";
    return md;
}

} // namespace rubble
