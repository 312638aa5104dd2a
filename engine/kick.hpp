#pragma once
/// The corotating half kick over every grain, on raw arrays. Compiled twice, as the pair
/// loop is (engine/pair_loop.hpp): for the build's instruction set (isa_base) and, when the
/// build targets x86-64-v3, for x86-64-v4 (isa_avx512: eight grains to a vector, the
/// grains' three components sorted into lanes by permutes). Both give the same bits: per
/// grain the same multiplications and additions in the same order, without contraction.
/// The simulation takes the copy of the pair loop's instruction set (select_kick(), engine/isa.hpp).

#include <array>
#include <cstddef>
#include <cstdint>

namespace rubble {

/// What the kick reads and writes (a Vec3 is 3 doubles) and how.
struct KickArgs {
    double* x = nullptr;
    double* v = nullptr;
    double* w = nullptr;
    const double* f = nullptr;
    const double* tau = nullptr;
    const double* g = nullptr;            ///< f_grav, turned by rot
    const std::uint8_t* active = nullptr; ///< an inactive grain keeps its values
    const double* kv = nullptr;           ///< h / m
    const double* kw = nullptr;           ///< h / I
    std::size_t n = 0;
    std::array<double, 9> rot{};          ///< R, row-major
    double dt = 0.0;
    std::array<double, 3> spin{};         ///< Omega of the list's frame
    bool drift = false;                   ///< then x += dt v
    bool twice = false;                   ///< the put-off kick and this one in one pass
    bool probe = false;                   ///< sum the magnitudes (KickSums::sum)
};

struct KickSums {
    double sum = 0.0; ///< probe: |x| + |v| + |w| (as written) + |f_grav|, over every grain
    double u2 = 0.0;  ///< drift: the largest |v - Omega x|^2 of an active grain (x before it)
};

/// v += kv (f + R g), w += kw tau (twice: both twice, v + dv + dv), then with drift
/// x += dt v, for every active grain; R g is ((R00 g0 + R01 g1) + R02 g2, ...). The probe's
/// sum adds in an order that depends on the copy and the threads: it only decides whether
/// a sum is below 2^250, which any order decides alike but for sums at the bound, where
/// either decision gives the same bits (Simulation::sound_after_kick). Serial below 20 000
/// grains (no parallel region), else one contiguous range a thread.
using KickFn = KickSums (*)(const KickArgs&);

namespace isa_base {
KickSums kick(const KickArgs& a);
}
namespace isa_avx512 {
/// Defined only when the build compiles the AVX-512 copy (RUBBLE_AVX512_PAIR_LOOP).
KickSums kick(const KickArgs& a);
}


} // namespace rubble
