#pragma once
/// A scene: every parameter of one run, read from JSON (documented in docs/scene.md).
/// Unknown keys and out-of-range values are refused with a message naming the key and
/// the value. The resolved scene (every default filled in) is canonical JSON: it is what
/// results record and what a run's identity is hashed from.

#include "engine/contact_law.hpp"
#include "engine/measure.hpp"
#include "engine/prepare.hpp"

#include <nlohmann/json.hpp>

#include <cstdint>
#include <string>
#include <string_view>

namespace rubble {

/// Normalized cohesive strengths sigma_c of the three region pairs [pi rho^2 G R^2].
struct Cohesion {
    double shell = 0.1;      ///< shell-shell
    double interface = 0.1;  ///< core-shell
    double core = 0.1;       ///< core-core

    bool operator==(const Cohesion&) const = default; ///< every member equal
};

/// Spin-up protocol (docs/model.md section 8).
struct SpinupSpec {
    double omega0 = 0.0;       ///< initial spin [sqrt(pi rho G)]
    double d_omega = 5.5e-3;   ///< spin increment per hold
    double hold_time = 1.95;   ///< T_hold [1/sqrt(pi rho G)]
    double max_spin = 2.0;     ///< stop when the imposed spin exceeds this
    int samples = 10;          ///< spin samples averaged over the second half of a hold
    /// > 0: start at this fraction of the Drucker-Prager spin of the weakest cohesion
    /// instead of omega0 (start_spin())
    double start_fraction = 0.0;

    bool operator==(const SpinupSpec&) const = default; ///< every member equal
};

/// Stopping rule.
struct StopSpec {
    int holds_after_failure = 3; ///< holds run after the first hold of failure

    bool operator==(const StopSpec&) const = default; ///< every member equal
};

/// Failure detection (see engine/measure.hpp).
struct FailureSpec : FailureThresholds {
    bool operator==(const FailureSpec&) const = default; ///< every member equal
};

/// Grain sizes (docs/model.md section 2).
struct GrainsSpec {
    double size_ratio = 1.4;         ///< r_max / r_min
    double filling_fraction = 0.63;  ///< phi

    bool operator==(const GrainsSpec&) const = default; ///< every member equal
};

/// Contact law (docs/model.md section 3): the engine's material (its defaults are
/// ContactMaterial's), and what the scene says in words of its own.
struct ContactSpec : ContactMaterial {
    double friction_angle = 35.0;    ///< theta of sigma_t = sigma_c / tan(theta) [deg]
    std::string spring_frame = "turning"; ///< springs carried by tilt and twirl, or "lab" (tilt only)
    std::string limit_basis = "net"; ///< friction and rolling limits on |f_n|, or "repulsive"

    bool operator==(const ContactSpec&) const = default; ///< every member equal
};

/// Self-gravity (docs/model.md section 4).
struct GravitySpec {
    std::string method = "tree";     ///< "direct" or "tree"
    std::string scheme = "corotating"; ///< between evaluations: "corotating" hold or "impulse" kicks
    double theta = 0.5;              ///< tree opening angle
    int every = 0;                   ///< steps between evaluations; 0 = chosen from `accuracy`
    double accuracy = 1e-4;          ///< impulse error bound when every = 0 (gravity_interval())
    double kick_limit = 1.0 / 3.0;   ///< kicks at most this many contact durations apart when every = 0
    double tolerance = 3e-4;         ///< corotating, every = 0: target change of gravity over an interval
    double max_interval = 0.1;       ///< corotating, every = 0: longest interval [1/sqrt(pi rho G)]

    bool operator==(const GravitySpec&) const = default; ///< every member equal
};

/// Time stepping (docs/model.md section 5).
struct TimeSpec {
    double steps_per_contact = 30.0; ///< Hertz duration of the smallest pair / dt
    double max_overlap = 0.05;       ///< stop when an overlap passes this fraction of a radius

    bool operator==(const TimeSpec&) const = default; ///< every member equal
};

/// Escaping grains (docs/model.md section 6).
struct EscapeSpec {
    double removal_radius = 3.0;     ///< unbound grains beyond this distance leave [R]

    bool operator==(const EscapeSpec&) const = default; ///< every member equal
};

/// Aggregate preparation (docs/model.md section 7).
struct PreparationSpec : PreparationSettings {
    double cloud_radius = 2.5;       ///< initial random cloud [R]

    bool operator==(const PreparationSpec&) const = default; ///< every member equal
};

/// What a run writes besides its results (pipeline/run/snapshots.hpp).
struct OutputSpec {
    int snapshot_every = 1; ///< holds between kept snapshots; 0 = only the ones render needs

    bool operator==(const OutputSpec&) const = default; ///< every member equal
};

/// Every parameter of a run.
struct Scene {
    int particles = 3000;            ///< N
    std::uint64_t seed = 1;          ///< seed of the random placement
    double core_radius = 0.0;        ///< R_b [R]; 0 = homogeneous
    Cohesion cohesion;
    SpinupSpec spinup;
    StopSpec stop;
    FailureSpec failure;
    GrainsSpec grains;
    ContactSpec contact;
    GravitySpec gravity;
    TimeSpec time;
    EscapeSpec escape;
    PreparationSpec preparation;
    OutputSpec output;

    bool operator==(const Scene&) const = default; ///< every member equal
};

/// Parses and validates a scene; throws std::invalid_argument naming the key and value.
Scene parse_scene(const nlohmann::json& j);

/// The spin the spin-up starts at: spinup.omega0, or, with spinup.start_fraction > 0,
/// that fraction of the Drucker-Prager spin (docs/model.md section 11, friction angle
/// contact.friction_angle) of the body's weakest cohesion: the shell's when core_radius
/// is 0, else the least of shell, interface and core. A lower bound of the critical spin
/// times the fraction; docs/defaults.md gives the evidence for the study's 0.65.
double start_spin(const Scene& s);
/// Reads a JSON file strictly: a key given twice in one object is refused ("<kind>: duplicate
/// key 'a.b'"); malformed JSON gives the parser's position; every error names the path.
nlohmann::json read_json_file(const std::string& path, const std::string& kind);
/// The same strict reading of JSON text held in memory (errors name no file).
nlohmann::json parse_json_text(std::string_view text, const std::string& kind);
/// Reads a scene file (JSON); errors name the file.
Scene load_scene(const std::string& path);
/// The resolved scene: every key with its value.
nlohmann::json to_json(const Scene& s);
/// The preparation-relevant part of a scene (what determines the packing).
nlohmann::json packing_json(const Scene& s);
/// Markdown documentation of every key: type, default, range, meaning.
std::string scene_schema_markdown();

}  // namespace rubble
