// Fuzz target: a sweep spec as `rubble sweep plan` and `sweep run` read it (load_sweep: the
// strict JSON reader, expand_sweep with every run's scene validated), then each run's
// point as plan prints it.

#include "fuzz/fuzz.hpp"
#include "pipeline/scene/scene.hpp"
#include "pipeline/study/sweep.hpp"

#include <exception>

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
    try {
        const rubble::SweepPlan p =
            rubble::expand_sweep(rubble::parse_json_text(rubble::fuzz::text(data, size), "sweep"));
        std::size_t chars = 0;
        for (const auto& r : p.runs)
            chars += rubble::point_text(r.point).size() + r.run_id.size();
        volatile std::size_t sink = chars;
        (void)sink;
    } catch (const std::exception& e) {
        rubble::fuzz::expected(e);
        // an error the command line prints (std::invalid_argument naming the problem)
    }
    return 0;
}
