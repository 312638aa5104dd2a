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

// The pair loop runs over the list in blocks of ContactBatch::N pairs: a scalar pass
// sorts the closed contacts of the block from the open ones without a branch, writing
// their geometry (d, r_i, r_j) to the batch as it goes (an open pair's history ends);
// evaluate_staged() (contact_kernel.hpp, bit for bit evaluate<>()) runs the law over
// them vectorised after stage_inputs() has gathered velocities, spins and history by
// index; a last pass writes the history back and hands each contact's force and
// torques on: directly to the grains, in pair order, or to the per-pair records for a
// gather that sums every slot's pairs in pair order too (the same bits).
template <bool kCoh, bool kFric, bool kRoll, bool kDirect>
PairLoopResult loop(const PairLoopArgs& a, const ContactParams& p, double dt) {
    const std::size_t np = a.np;
    constexpr std::size_t kB = ContactBatch::N;
    static_assert(kB % 8 == 0, "a block pads its closed pairs to whole vectors of 8");
    const std::size_t nblocks = (np + kB - 1) / kB;
    std::size_t contacts = 0;
    double maxov = 0.0;
    std::size_t maxp = 0;
    const double* X = a.x;
    const double* R = a.r;
    double* H = a.hist;
    if constexpr (kDirect) {
        std::memset(a.f, 0, 3 * a.n * sizeof(double));
        std::memset(a.tau, 0, 3 * a.n * sizeof(double));
    }
    const PairSource src{a.pi, a.pj, a.x, a.v, a.w, a.r, a.m, a.hist};
#pragma omp parallel if(!kDirect)
    {
        double my_max = 0.0;
        std::size_t my_p = 0;
        ContactBatch B;
        std::uint32_t idx[kB], open[kB]; // closed and open pairs of a block
#pragma omp for schedule(static) reduction(+ : contacts)
        for (std::size_t blk = 0; blk < nblocks; ++blk) {
            const std::size_t k0 = blk * kB, k1 = k0 + kB < np ? k0 + kB : np;
            // Branch-free compaction: the block's closed pairs to idx (and their
            // geometry to B), its open ones to open.
            std::size_t nb = 0, no = 0;
            for (std::size_t k = k0; k < k1; ++k) {
                const std::size_t i = a.pi[k], j = a.pj[k];
                const double dx = X[3 * i] - X[3 * j];
                const double dy = X[3 * i + 1] - X[3 * j + 1];
                const double dz = X[3 * i + 2] - X[3 * j + 2];
                const double dist2 = (dx * dx + dy * dy) + dz * dz;
                const double ri = R[i], rj = R[j];
                const double rs = ri + rj;
                const bool closed = !(dist2 >= rs * rs) & (a.active[i] != 0) & (a.active[j] != 0);
                idx[nb] = std::uint32_t(k);
                B.dx[nb] = dx;
                B.dy[nb] = dy;
                B.dz[nb] = dz;
                B.ri[nb] = ri;
                B.rj[nb] = rj;
                open[no] = std::uint32_t(k);
                if constexpr (kCoh) B.rp[nb] = region_pair(a.region[i], a.region[j]);
                nb += closed;
                no += !closed;
            }
            for (std::size_t o = 0; o < no; ++o) {
                // the contact opened: its history ends (written only if there was one)
                const std::size_t k = open[o];
                if (H[10 * k + 9] != 0.0) std::memset(H + 10 * k, 0, 10 * sizeof(double));
                if constexpr (!kDirect) std::memset(a.out + 9 * k, 0, 9 * sizeof(double));
            }
            // pad to whole vectors with copies of the last closed pair (their results are
            // not used), so that the kernel never runs its scalar remainder loop
            std::size_t nv = nb;
            if (nb > 0)
                for (; nv % 8 != 0; ++nv) {
                    idx[nv] = idx[nb - 1];
                    B.dx[nv] = B.dx[nb - 1];
                    B.dy[nv] = B.dy[nb - 1];
                    B.dz[nv] = B.dz[nb - 1];
                    B.ri[nv] = B.ri[nb - 1];
                    B.rj[nv] = B.rj[nb - 1];
                    if constexpr (kCoh) B.rp[nv] = B.rp[nb - 1];
                }
            stage_inputs<kCoh, kFric, kRoll, false>(src, idx, nv, B);
            evaluate_staged<kCoh, kFric, kRoll>(nv, B, p, dt);
            for (std::size_t b = 0; b < nb; ++b) {
                const std::size_t k = idx[b];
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
                double* h = H + 10 * k;
                if constexpr (kFric) {
                    h[0] = B.sx[b];
                    h[1] = B.sy[b];
                    h[2] = B.sz[b];
                }
                if constexpr (kRoll) {
                    h[3] = B.Mx[b];
                    h[4] = B.My[b];
                    h[5] = B.Mz[b];
                }
                h[6] = B.nx[b];
                h[7] = B.ny[b];
                h[8] = B.nz[b];
                h[9] += dt;
                const double ov = B.ov[b];
                if (ov > my_max || (ov == my_max && k < my_p)) {
                    my_max = ov;
                    my_p = k;
                }
            }
            contacts += nb;
        }
#pragma omp critical
        {
            if (my_max > maxov || (my_max == maxov && my_p < maxp)) {
                maxov = my_max;
                maxp = my_p;
            }
        }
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
