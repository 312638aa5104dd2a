#include "engine/isa.hpp"

#include <cstdlib>
#include <stdexcept>
#include <string>

namespace rubble {

namespace {
PairLoopFn g_forced_pair_loop = nullptr;
} // namespace

PairLoopFn avx512_pair_loop() {
#ifdef RUBBLE_AVX512_PAIR_LOOP
    if (__builtin_cpu_supports("avx512f") && __builtin_cpu_supports("avx512dq") &&
        __builtin_cpu_supports("avx512vl") && __builtin_cpu_supports("avx512bw"))
        return &isa_avx512::pair_loop;
#endif
    return nullptr;
}

PairLoopFn select_pair_loop() {
    if (g_forced_pair_loop) return g_forced_pair_loop;
    static const PairLoopFn fn = [] {
        const char* env = std::getenv("RUBBLE_ISA");
        const std::string want = env ? env : "";
        const PairLoopFn wide = avx512_pair_loop();
        if (want.empty()) return wide ? wide : &isa_base::pair_loop;
        if (want == "base") return &isa_base::pair_loop;
        if (want == "avx512" && wide) return wide;
        throw std::invalid_argument(
            want == "avx512" ? "RUBBLE_ISA: avx512, but this build or processor has no AVX-512 pair loop"
                             : "RUBBLE_ISA: must be base or avx512 (or unset), got '" + want + "'");
    }();
    return fn;
}

KickFn select_kick() {
#ifdef RUBBLE_AVX512_PAIR_LOOP
    if (select_pair_loop() != &isa_base::pair_loop) return &isa_avx512::kick;
#endif
    return &isa_base::kick;
}

const char* pair_loop_isa() {
    return select_pair_loop() == &isa_base::pair_loop ? "base" : "avx512";
}

void force_pair_loop(PairLoopFn fn) {
    g_forced_pair_loop = fn;
}

} // namespace rubble
