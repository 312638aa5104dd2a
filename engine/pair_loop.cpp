// The pair loop (pair_loop.hpp). This file is compiled once per instruction set, each
// time into its own namespace (RUBBLE_ISA_NS), with the contact kernel's templates in
// it too: no function of one copy can stand in for the other's at link time. It touches
// memory through raw arrays only, so that no out-of-line library function is compiled
// here with the wider instruction set.

#ifndef RUBBLE_ISA_NS
#define RUBBLE_ISA_NS isa_base
#endif

#include "engine/pair_loop.hpp"

#include "engine/contact_kernel.hpp"

#include <cstring>

namespace rubble::RUBBLE_ISA_NS {

namespace {

// The pair loop runs over the list in blocks of ContactBlock::N consecutive pairs:
// evaluate_pairs() (contact_kernel.hpp, bit for bit evaluate<>()) runs the law over
// every pair of the block as one vector loop, after a scalar pass has read the grains'
// values by slot, advancing the history columns in place (an open pair's history
// ends); a scalar pass then lists the block's closed pairs without a branch, and hands
// each one's force and torques on: directly to the grains, in pair order, or to the
// per-pair records for a gather that sums every slot's pairs in pair order too (the
// same bits).
template <bool kCoh, bool kFric, bool kRoll, bool kDirect>
PairLoopResult loop(const PairLoopArgs& a, const ContactParams& p, double dt) {
    const std::size_t np = a.np;
    constexpr std::size_t kB = ContactBlock::N;
    constexpr std::size_t kAhead = 2; // blocks
    const bool prefetch = a.prefetch && a.n >= kPrefetchFrom;
    const std::size_t nblocks = (np + kB - 1) / kB;
    std::size_t contacts = 0;
    double maxov = 0.0;
    std::size_t maxp = 0;
    if constexpr (kDirect) {
        std::memset(a.f, 0, 3 * a.n * sizeof(double));
        std::memset(a.tau, 0, 3 * a.n * sizeof(double));
    }
    PairSource src{a.pi, a.pj, a.rp, a.ca, a.rr, a.ir, a.x, a.v, a.w, a.r, {}};
    for (int c = 0; c < 10; ++c) src.h[c] = a.h[c];
    src.prefetch = prefetch;
    src.np = np;
#if defined(__AVX512F__)
    if (a.pack) { // records for the vector staging (the base copy stages from the arrays)
        constexpr std::size_t kChunk = 4096;
        if (a.n >= 20000) {
#pragma omp parallel for schedule(static)
            for (std::size_t lo = 0; lo < a.n; lo += kChunk)
                pack_grains(a.x, a.v, a.w, a.r, a.n, a.pack, lo, lo + kChunk < a.n ? lo + kChunk : a.n);
        } else { // no parallel region at all: a region of one thread costs a team's setup
            pack_grains(a.x, a.v, a.w, a.r, a.n, a.pack, 0, a.n);
        }
        src.pack = a.pack;
        src.n = a.n;
    }
#endif
    // The blocks, by the team when there is one (the gather path); adding directly, in the
    // calling thread with no parallel region (one of one thread costs a team's setup, and
    // the orphaned worksharing loop then runs every block in order).
    auto run_blocks = [&] {
        double my_max = 0.0;
        std::size_t my_p = 0, my_contacts = 0;
        ContactBlock B;
        std::uint32_t idx[kB], open[kB]; // closed and open pairs of a block
#pragma omp for schedule(static)
        for (std::size_t blk = 0; blk < nblocks; ++blk) {
            const std::size_t k0 = blk * kB, len = k0 + kB < np ? kB : np - k0;
            // The grain records of the pairs kAhead blocks on, asked for ahead of their
            // staging, and (direct) the force and torque sums the adding will write: of each
            // pair's upper slot, whose records jump about memory (the list runs in the
            // order of the lower slot, whose records come in turn). Only from
            // kPrefetchFrom grains on, where the records are out of the L2 cache. A hint
            // only: no value changes.
            if (prefetch && blk + kAhead < nblocks) {
                const std::size_t q0 = k0 + kAhead * kB, q1 = q0 + kB < np ? q0 + kB : np;
                for (std::size_t q = q0; q < q1; ++q) {
                    const std::size_t j = a.pi[q] < a.pj[q] ? a.pj[q] : a.pi[q];
                    if constexpr (kDirect) { // its sums, read and written by the adding
                        __builtin_prefetch(a.f + 3 * j, 1, 3);
                        __builtin_prefetch(a.tau + 3 * j, 1, 3);
                    }
                    if (src.pack) {
                        __builtin_prefetch(src.pack + 8 * j, 0, 3);
                        __builtin_prefetch(src.pack + 8 * a.n + 4 * j, 0, 3);
                    } else {
                        __builtin_prefetch(a.x + 3 * j, 0, 3);
                        __builtin_prefetch(a.v + 3 * j, 0, 3);
                        __builtin_prefetch(a.w + 3 * j, 0, 3);
                        __builtin_prefetch(a.r + j, 0, 3);
                    }
                }
            }
            evaluate_pairs<kCoh, kFric, kRoll>(src, k0, len, B, p, dt);
            std::size_t nb = 0, no = 0;
            for (std::size_t b = 0; b < len; ++b) {
                const bool closed = B.closed[b] != 0;
                idx[nb] = std::uint32_t(b);
                open[no] = std::uint32_t(b);
                nb += closed;
                no += !closed;
            }
            if constexpr (!kDirect)
                for (std::size_t o = 0; o < no; ++o)
                    std::memset(a.out + 9 * (k0 + open[o]), 0, 9 * sizeof(double));
            for (std::size_t c = 0; c < nb; ++c) {
                const std::size_t b = idx[c], k = k0 + b;
                if constexpr (kDirect) {
                    double* fi = a.f + 3 * a.pi[k];
                    double* fj = a.f + 3 * a.pj[k];
                    double* ti = a.tau + 3 * a.pi[k];
                    double* tj = a.tau + 3 * a.pj[k];
                    fi[0] += B.Fx[b];
                    fi[1] += B.Fy[b];
                    fi[2] += B.Fz[b];
                    ti[0] += B.tix[b];
                    ti[1] += B.tiy[b];
                    ti[2] += B.tiz[b];
                    fj[0] -= B.Fx[b];
                    fj[1] -= B.Fy[b];
                    fj[2] -= B.Fz[b];
                    tj[0] += B.tjx[b];
                    tj[1] += B.tjy[b];
                    tj[2] += B.tjz[b];
                } else {
                    double* o = a.out + 9 * k;
                    o[0] = B.Fx[b];
                    o[1] = B.Fy[b];
                    o[2] = B.Fz[b];
                    o[3] = B.tix[b];
                    o[4] = B.tiy[b];
                    o[5] = B.tiz[b];
                    o[6] = B.tjx[b];
                    o[7] = B.tjy[b];
                    o[8] = B.tjz[b];
                }
                const double ov = B.ov[b];
                if (ov > my_max || (ov == my_max && k < my_p)) {
                    my_max = ov;
                    my_p = k;
                }
            }
            my_contacts += nb;
        }
#pragma omp critical
        {
            contacts += my_contacts;
            if (my_max > maxov || (my_max == maxov && my_p < maxp)) {
                maxov = my_max;
                maxp = my_p;
            }
        }
    };
    if constexpr (kDirect) {
        run_blocks();
    } else {
#pragma omp parallel
        run_blocks();
    }
    return {contacts, maxov, maxp};
}

template <bool kDirect> PairLoopResult dispatch(const PairLoopArgs& a, const ContactParams& p,
                                                double dt, int terms) {
    switch (terms) {
    case 0: return loop<false, false, false, kDirect>(a, p, dt);
    case 1: return loop<false, false, true, kDirect>(a, p, dt);
    case 2: return loop<false, true, false, kDirect>(a, p, dt);
    case 3: return loop<false, true, true, kDirect>(a, p, dt);
    case 4: return loop<true, false, false, kDirect>(a, p, dt);
    case 5: return loop<true, false, true, kDirect>(a, p, dt);
    case 6: return loop<true, true, false, kDirect>(a, p, dt);
    default: return loop<true, true, true, kDirect>(a, p, dt);
    }
}

} // namespace

PairLoopResult pair_loop(const PairLoopArgs& a, const ContactParams& p, double dt, int terms) {
    return a.direct ? dispatch<true>(a, p, dt, terms) : dispatch<false>(a, p, dt, terms);
}

} // namespace rubble::RUBBLE_ISA_NS
