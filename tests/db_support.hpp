#pragma once
/// Support for the database tests (unit_db, unit_db_read): a planned run.

#include "db/database.hpp"

#include <nlohmann/json.hpp>

#include <string>

namespace rubble::test {

/// A planned run with the given parameters; its scene JSON holds the id and the two swept
/// values, its directory is `runs/<id>`.
inline PlannedRun planned_run(const std::string& id, double core_radius = 0.5,
                              double core = 0.01, int particles = 3000) {
    PlannedRun r;
    r.run_id = id;
    r.scene_json =
        nlohmann::json{{"id", id}, {"core_radius", core_radius}, {"core", core}}.dump();
    r.run_dir = "runs/" + id;
    r.core_radius = core_radius;
    r.shell_cohesion = 0.1;
    r.interface_cohesion = 0.05;
    r.core_cohesion = core;
    r.particles = particles;
    return r;
}

}  // namespace rubble::test
