#pragma once
/// Which copy of the pair loop and the corotating kick runs: the AVX-512 one where it was
/// built and the processor has it, else the base (AVX2) one. Both give the same bits
/// (engine/pair_loop.hpp), so the choice moves only time.

#include "engine/kick.hpp"
#include "engine/pair_loop.hpp"

namespace rubble {

/// The copy for this processor: isa_avx512 when it was built and the processor has
/// AVX-512 (F, DQ, VL, BW), else isa_base. The environment variable RUBBLE_ISA = base or
/// avx512 asks for one copy (any other value, or avx512 where there is none, throws
/// std::invalid_argument naming it). Chosen once per process, unless overridden below.
PairLoopFn select_pair_loop();
/// The kick of the pair loop's instruction set.
KickFn select_kick();
/// "avx512" or "base": the copy select_pair_loop() returns.
const char* pair_loop_isa();
/// The one override: makes select_pair_loop() (and select_kick()) return fn's copy from
/// now on (nullptr: the processor's choice again). For tests that compare the copies on
/// whole runs.
void force_pair_loop(PairLoopFn fn);
/// The AVX-512 copy if it was built and this processor can run it, else nullptr.
PairLoopFn avx512_pair_loop();

} // namespace rubble
