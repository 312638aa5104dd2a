#pragma once
// What bench/ab_pair_loop hands each of its two compiled copies of the pair loop: raw
// arrays only, so that the two revisions need to agree on nothing but these fields and on
// ContactParams (engine/contact_law.hpp of the working tree).

#include "engine/contact_law.hpp"

#include <cstddef>
#include <cstdint>

namespace rubble {

struct AbInput {
    const double* x = nullptr;          ///< positions, 3 per slot
    const double* v = nullptr;          ///< velocities, 3 per slot
    const double* w = nullptr;          ///< spins, 3 per slot
    const double* r = nullptr;          ///< radii
    std::size_t n = 0;                  ///< slots
    const std::uint32_t* pi = nullptr;  ///< the list's pairs
    const std::uint32_t* pj = nullptr;
    const std::int32_t* rp = nullptr;   ///< per-pair constants
    const double* ca = nullptr;
    const double* rr = nullptr;
    const double* ir = nullptr;
    static constexpr int kMaxColumns = 16;
    double* h[kMaxColumns] = {};        ///< history: HistoryColumns::tiles(c) of a copy (then null), shared by both sides
    std::size_t np = 0;                 ///< pairs evaluated (the near part)
    double* f = nullptr;                ///< force sums (3 per slot), scratch
    double* tau = nullptr;              ///< torque sums, scratch
    double* pack = nullptr;             ///< packed-record scratch (kPackDoubles per slot, 64-byte aligned)
    const ContactParams* params = nullptr;
    double dt = 0.0;                    ///< spring increment (0: springs only turned)
    int terms = 7;                      ///< law_terms() of the params
};

}  // namespace rubble

/// Each side defines one: `calls` evaluations of its pair loop (forces straight to the
/// grains, serially); returns the seconds a call.
extern "C" double ab_side_a(const rubble::AbInput* in, int calls);
extern "C" double ab_side_b(const rubble::AbInput* in, int calls);
