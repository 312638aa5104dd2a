// Fuzz target: a scene file as `rubble scene resolve` reads it (the strict JSON reader,
// parse_scene's validation), then what resolve prints: the resolved scene, its run id and
// packing key, and the start spin the scene implies.

#include "fuzz/fuzz.hpp"
#include "pipeline/run/run.hpp"
#include "pipeline/scene/scene.hpp"

#include <exception>

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
    try {
        const rubble::Scene s =
            rubble::parse_scene(rubble::parse_json_text(rubble::fuzz::text(data, size), "scene"));
        const std::string shown = rubble::to_json(s).dump(2);
        const std::string ids = rubble::run_id(s) + rubble::packing_key(s);
        volatile double w0 = rubble::start_spin(s);
        (void)shown;
        (void)ids;
        (void)w0;
    } catch (const std::exception& e) {
        rubble::fuzz::expected(e);
        // an error the command line prints (std::invalid_argument naming the key and value)
    }
    return 0;
}
