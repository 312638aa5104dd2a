#pragma once
/// The contact pair loop over a Verlet list, on raw arrays. It is compiled twice: for
/// the build's instruction set (isa_base) and, when the build targets x86-64-v3, once
/// more for x86-64-v4 (isa_avx512: eight pairs per vector instead of four). The
/// simulation picks the AVX-512 copy at run time when the processor has it
/// (select_pair_loop, engine/isa.hpp). Both copies give the same bits: the law uses only IEEE-exact
/// operations (add, multiply, divide, sqrt, selects) without contraction
/// (tests/unit_contact_kernel.cpp compares them).

#include "engine/contact_law.hpp"

#include <cstddef>
#include <cstdint>
#include <vector>

namespace rubble {

class NeighborList;

/// What the pair loop reads and writes, as flat arrays (a Vec3 is 3 doubles; a pair's
/// force record 9: F, tau_i, tau_j). Every pair joins two active grains (NeighborList).
struct PairLoopArgs {
    const double* x = nullptr;         ///< positions, 3 per slot
    const double* v = nullptr;         ///< velocities, 3 per slot
    const double* w = nullptr;         ///< spins, 3 per slot
    const double* r = nullptr;         ///< radii
    std::size_t n = 0;                 ///< slots
    const std::uint32_t* pi = nullptr; ///< slot i of each pair
    const std::uint32_t* pj = nullptr; ///< slot j of each pair
    const std::int32_t* rp = nullptr;  ///< region_pair of each pair
    const double* ca = nullptr;        ///< PairConstants::coh_area of each pair
    const double* rr = nullptr;        ///< PairConstants::roll_radius of each pair
    const double* ir = nullptr;        ///< PairConstants::roll_inertia of each pair
    double* h[10] = {};                ///< history, HistoryColumns::tiles(c) of each column; advanced in place
    std::size_t np = 0;                ///< pairs
    /// direct: forces and torques added to f and tau (3 per slot, zeroed first), serially
    /// in pair order; otherwise each pair's record goes to out (9 per pair; zero for an
    /// open pair) for a gather, and the blocks run in parallel.
    bool direct = true;
    double* f = nullptr;          ///< direct: total contact force per slot
    double* tau = nullptr;        ///< direct: total contact torque per slot
    double* out = nullptr;        ///< otherwise: per-pair records
    /// Scratch for the packed grain records of the AVX-512 staging (kPackDoubles per slot,
    /// starting on 64 bytes: PackBuffer::get), filled by the loop; nullptr: the loop stages
    /// from x, v, w and r (the same bits).
    double* pack = nullptr;
    /// Ask for the grain records of the pairs ahead (kPrefetchFrom); a hint, same bits.
    bool prefetch = true;
};

/// From this many slots on, the pair loop asks for the grain records of the pairs two
/// blocks ahead of their staging (and, adding directly, for their force and torque sums),
/// and for the pair data (history, constants, slots) a block ahead of each tile's law
/// (contact_kernel.hpp, kStreamAhead: at 100 000 grains 0.69-0.71 of the loop's time with
/// it, at 30 000 0.88; at 3000 and 10 000 it gains nothing measurable; bench/RESULTS.md,
/// "Scaling").
/// The records (96 bytes a grain) outgrow the L2 cache (1 MB on the machine measured) at
/// about 10 000 grains: there the records' hints cost 4 %, at 15 000 they gain 4 %, at
/// 30 000 and 100 000 13-14 % of the contacts' time; with the sums' hints the contacts take
/// 0.92 and 0.78 of their time without any (`bench scaling --prefetch`, 2026-12-23).
inline constexpr std::size_t kPrefetchFrom = 15000;


/// Doubles per slot of the pair loop's packed grain records (contact_kernel.hpp,
/// pack_grains).
inline constexpr std::size_t kPackDoubles = 12;

/// An aligned scratch buffer for PairLoopArgs::pack, owned outside the loop's copies (no
/// library code is compiled in them).
class PackBuffer {
public:
    /// kPackDoubles per slot for n slots, starting on 64 bytes (valid until the next call).
    double* get(std::size_t n);

private:
    std::vector<double> m_store;
};

/// What the pair loop measured.
struct PairLoopResult {
    std::size_t contacts = 0;   ///< closed contacts
    double max_overlap = 0.0;   ///< largest xi / min(r_i, r_j)
    std::size_t max_pair = 0;   ///< the pair of it (lowest index among equals)
};

/// The terms of a law as the index of its compiled variant: 4 cohesion + 2 friction + rolling.
inline int law_terms(const ContactParams& p) {
    return (p.cohesion() ? 4 : 0) + (p.friction() ? 2 : 0) + (p.rolling() ? 1 : 0);
}

/// The arrays of a state and its list, for the pair loop (direct, with f and tau unset).
PairLoopArgs pair_loop_args(const State& s, NeighborList& nl, bool hints = true);

using PairLoopFn = PairLoopResult (*)(const PairLoopArgs&, const ContactParams&, double dt,
                                      int terms);

namespace isa_base {
PairLoopResult pair_loop(const PairLoopArgs& a, const ContactParams& p, double dt, int terms);
}
namespace isa_avx512 {
/// Defined only when the build compiles the AVX-512 copy (RUBBLE_AVX512_PAIR_LOOP).
PairLoopResult pair_loop(const PairLoopArgs& a, const ContactParams& p, double dt, int terms);
}


} // namespace rubble
