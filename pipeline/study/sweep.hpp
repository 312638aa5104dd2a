#pragma once
/// Sweep specs (docs/sweep.md): a base scene, crossed `grid` axes, paired `zip` axes and
/// `extra` single points, each point run once per replicate packing, expanded into fully
/// resolved runs with their identities.

#include "pipeline/scene/scene.hpp"

#include <nlohmann/json.hpp>

#include <cstdint>
#include <string>
#include <vector>

namespace rubble {

/// One run of a sweep.
struct PlannedScene {
    std::string run_id;           ///< hash of the resolved scene and the model version
    Scene scene;                  ///< resolved parameters
    nlohmann::json point;         ///< the axis values that made this run (dotted keys)
    int replicate = 0;            ///< index of the run's packing among its point's (0, 1, ...)
};

/// An expanded sweep.
struct SweepPlan {
    std::string name;                  ///< sweep name
    nlohmann::json spec;               ///< the spec as given (canonical)
    std::vector<PlannedScene> runs;    ///< in expansion order, duplicates removed
    /// The packing seeds every point is run with, one run each (`replicates`; without it
    /// the one seed of the base scene).
    std::vector<std::uint64_t> seeds;
    std::size_t points = 0;            ///< distinct points (runs = points x seeds, less duplicates)
};

/// The most runs one sweep may expand into (its points times its replicates, counted before
/// duplicates are removed; as many as the most replicates of one point): a spec beyond it is
/// refused before it is expanded. Expanding 1000 runs takes 0.06 s (0.6 s under the
/// sanitizers of the fuzz build).
inline constexpr std::size_t kMaxSweepRuns = 1000;

/// Expands a spec; throws std::invalid_argument naming the problem (and the run point,
/// for a scene that fails validation) before anything is written anywhere.
SweepPlan expand_sweep(const nlohmann::json& spec);
/// Reads and expands a spec file; errors name the file.
SweepPlan load_sweep(const std::string& path);
/// The point as "core_radius=0.5 cohesion.core=0.01".
std::string point_text(const nlohmann::json& point);

}  // namespace rubble
