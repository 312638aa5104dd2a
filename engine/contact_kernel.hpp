#pragma once
/// The contact law of contact_law.hpp over a block of consecutive pairs of the
/// Verlet list, written so that the compiler vectorises it (AVX2: four pairs per
/// instruction, AVX-512: eight). Every quantity is computed with the same operations in the same
/// order as evaluate<>() (the reference), branches become selects, and with
/// -ffp-contract=off vector sqrt, division, multiplication and addition round exactly
/// like their scalar forms: the results are bit for bit those of evaluate<>()
/// (tests/unit_contact_kernel.cpp checks it).

#include "engine/contact_law.hpp"

#include <bit>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <vector>

#if defined(__AVX512F__)
#include <immintrin.h>
#endif

// The namespace of the instruction set this file is compiled for (engine/pair_loop.cpp
// is compiled once per set): templates of different sets never share a symbol.
#ifndef RUBBLE_KERNEL_NS
#define RUBBLE_KERNEL_NS kernel_base
#endif

namespace rubble {
inline namespace RUBBLE_KERNEL_NS {

/// Where the kernel reads and writes: the state's arrays (a Vec3 is 3 doubles), and the
/// list's pairs, their region pairs and their history (HistoryColumns order: sx sy sz Mx My
/// Mz nx ny nz age), stored in tiles of kHistoryTile pairs (HistoryColumns::tiles()).
struct PairSource {
    const std::uint32_t* pi; ///< slot i of each pair
    const std::uint32_t* pj; ///< slot j of each pair
    const std::int32_t* rp;  ///< region_pair of each pair (cohesion only)
    const double* ca;        ///< PairConstants::coh_area of each pair (cohesion only)
    const double* rr;        ///< PairConstants::roll_radius of each pair (rolling only)
    const double* ir;        ///< PairConstants::roll_inertia of each pair (rolling only)
    const double* x;         ///< positions, 3 per slot
    const double* v;         ///< velocities, 3 per slot
    const double* w;         ///< spins, 3 per slot
    const double* r;         ///< radii
    /// Column c of the history's first tile (HistoryColumns::tiles(c)): pair k's value at
    /// h[c][(k / kHistoryTile) * 10 kHistoryTile + k % kHistoryTile]; advanced in place.
    double* h[10];
    /// Packed grain records (pack_grains()), or nullptr: stage from x, v, w and r.
    const double* pack = nullptr;
    std::size_t n = 0; ///< slots (where the packed spins start)
    /// Ask for the pair data kStreamAhead pairs on as each tile is evaluated (a hint: the
    /// same bits), up to pair np: the history tile, the per-pair constants, the slots and
    /// the region pairs. The processor measured does not fetch these sequential streams
    /// ahead by itself well enough once they come from memory (bench/RESULTS.md, "Scaling").
    bool prefetch = false;
    std::size_t np = 0; ///< pairs in the arrays (the hints go no further)
};

/// How far ahead of the tile being evaluated PairSource::prefetch asks for the pair data:
/// 16 tiles (a block of 128 pairs). At 100 000 grains 8, 16 and 32 tiles gave the same.
inline constexpr std::size_t kStreamAhead = 16 * kHistoryTile;

/// The packed grain records the AVX-512 staging reads: for slot i, 8 doubles at
/// pack + 8 i (x y z r vx vy vz r: one cache line), and 4 at pack + 8 n + 4 i
/// (wx wy wz 0). The buffer holds 12 doubles per slot (kPackDoubles, pair_loop.hpp) and
/// starts on 64 bytes. pack_grains fills the records of slots lo .. hi - 1 (of n) from x,
/// v, w and r (copies: the values staged from them are the same bits).
inline void pack_grains(const double* x, const double* v, const double* w, const double* r,
                        std::size_t n, double* pack, std::size_t lo, std::size_t hi) {
    double* __restrict P = pack;
    double* __restrict W = pack + 8 * n;
    for (std::size_t i = lo; i < hi; ++i) {
        double* p = P + 8 * i;
        double* q = W + 4 * i;
        p[0] = x[3 * i];
        p[1] = x[3 * i + 1];
        p[2] = x[3 * i + 2];
        p[3] = r[i];
        p[4] = v[3 * i];
        p[5] = v[3 * i + 1];
        p[6] = v[3 * i + 2];
        p[7] = r[i];
        q[0] = w[3 * i];
        q[1] = w[3 * i + 1];
        q[2] = w[3 * i + 2];
        q[3] = 0.0;
    }
}

/// What evaluate_pairs() leaves for the pair loop to hand on, for one block of
/// consecutive pairs of the list: whether each is closed, and a closed pair's force,
/// torques and overlap (an open pair's values are undefined).
struct ContactBlock {
    static constexpr std::size_t N = 128; ///< pairs per block
    // inputs, read by slot (stage_pairs)
    alignas(64) double dx[N], dy[N], dz[N];    ///< x_i - x_j
    alignas(64) double ri[N], rj[N];           ///< radii
    alignas(64) double vx[N], vy[N], vz[N];    ///< v_i - v_j
    alignas(64) double wix[N], wiy[N], wiz[N]; ///< spin of i (friction, rolling)
    alignas(64) double wjx[N], wjy[N], wjz[N]; ///< spin of j
    alignas(64) double sig[N];                 ///< tensile strength of the pair (cohesion only)
    // results
    alignas(64) double Fx[N], Fy[N], Fz[N];    ///< force on i
    alignas(64) double tix[N], tiy[N], tiz[N]; ///< torque on i
    alignas(64) double tjx[N], tjy[N], tjz[N]; ///< torque on j
    alignas(64) double ov[N];                  ///< xi / min(r_i, r_j)
    alignas(64) std::int64_t closed[N];        ///< 1 when the pair is in contact, else 0
};

/// a where the mask m is all ones, b where it is zero: blend() with the mask made outside the
/// vector loop (a select on a loop-invariant bool inside it stops GCC 12 vectorising the loop:
/// "control flow in loop").
[[gnu::always_inline]] inline double blend_mask(std::uint64_t m, double a, double b) {
    return std::bit_cast<double>((std::bit_cast<std::uint64_t>(a) & m) |
                                 (std::bit_cast<std::uint64_t>(b) & ~m));
}

/// c ? a : b, as a bit blend that uses both a and b. With a plain ?: GCC sinks the
/// computation of a value used by one side into a branch, and then does not
/// if-convert the branch because its floating-point operations "could trap": the loop
/// would not vectorise. The blend is exact (it moves bits, it computes nothing).
/// It spells out blend_mask's two lines rather than calling it: with the call (one more
/// level of inlining) GCC 12 schedules and allocates the AVX-512 pair loop otherwise, the
/// same bits at 1.02x the step's time (bench/RESULTS.md "Step and scaling", before and after
/// the reorganisation).
[[gnu::always_inline]] inline double blend(bool c, double a, double b) {
    const std::uint64_t m = std::uint64_t(0) - std::uint64_t(c);
    return std::bit_cast<double>((std::bit_cast<std::uint64_t>(a) & m) |
                                 (std::bit_cast<std::uint64_t>(b) & ~m));
}

/// A spring (h) carried with the pair into o: turned by NormalRotation(n_prev, n) = (k, c,
/// 1 + c) (the tilt), then about n by tw (the twirl: twirl(), or twirl_tangent() for the
/// spring s, which is put back into the tangent plane after), with the reference's
/// arithmetic; zero for a contact's first evaluation.
template <bool kTangent>
[[gnu::always_inline]] inline void turn_spring(bool first, double kx, double ky, double kz,
                                               double c, double opc, const Twirl& tw, double nx,
                                               double ny, double nz, double hx, double hy,
                                               double hz, double& ox, double& oy, double& oz) {
    const double q = ((kx * hx + ky * hy) + kz * hz) / opc;
    double rx = (c * hx + (ky * hz - kz * hy)) + kx * q;
    double ry = (c * hy + (kz * hx - kx * hz)) + ky * q;
    double rz = (c * hz + (kx * hy - ky * hx)) + kz * q;
    if constexpr (kTangent)
        twirl_tangent(tw, nx, ny, nz, rx, ry, rz);
    else
        twirl(tw, nx, ny, nz, rx, ry, rz);
    ox = blend(first, 0.0, rx);
    oy = blend(first, 0.0, ry);
    oz = blend(first, 0.0, rz);
}

#if defined(__AVX512F__)
// GCC 12 warns that the intrinsics' undefined pass-through operand "may be used
// uninitialized" (a false positive: the unmasked forms never read it). Clang has no such
// warning (nor the group).
#pragma GCC diagnostic push
#if !defined(__clang__)
#pragma GCC diagnostic ignored "-Wmaybe-uninitialized"
#endif
/// Rows r[0..7] of 8 doubles into columns c[0..7] (c[k][l] = r[l][k]).
[[gnu::always_inline]] inline void transpose8(const __m512d r[8], __m512d c[8]) {
    __m512d t[8], u[8];
    for (int k = 0; k < 4; ++k) {
        t[2 * k] = _mm512_unpacklo_pd(r[2 * k], r[2 * k + 1]);
        t[2 * k + 1] = _mm512_unpackhi_pd(r[2 * k], r[2 * k + 1]);
    }
    for (int h = 0; h < 2; ++h) { // rows 4h .. 4h + 3
        const __m512d* a = t + 4 * h;
        __m512d* o = u + 4 * h;
        o[0] = _mm512_shuffle_f64x2(a[0], a[2], 0x88);
        o[1] = _mm512_shuffle_f64x2(a[1], a[3], 0x88);
        o[2] = _mm512_shuffle_f64x2(a[0], a[2], 0xDD);
        o[3] = _mm512_shuffle_f64x2(a[1], a[3], 0xDD);
    }
    for (int k = 0; k < 4; ++k) {
        c[k] = _mm512_shuffle_f64x2(u[k], u[k + 4], 0x88);
        c[k + 4] = _mm512_shuffle_f64x2(u[k], u[k + 4], 0xDD);
    }
}

/// stage_pairs() from the packed records, eight pairs at a time: per pair one record
/// row of i and one of j (a cache line each), the differences taken in the row
/// (x_i - x_j and v_i - v_j: the same subtractions), then transposed into the block's
/// columns; the spins likewise. Returns how many pairs it staged (a multiple of 8).
template <bool kSpins>
std::size_t stage_packed(const PairSource& src, std::size_t k0, std::size_t count, ContactBlock& B,
                         std::size_t n) {
    const std::uint32_t* __restrict Pi = src.pi + k0;
    const std::uint32_t* __restrict Pj = src.pj + k0;
    const double* P = src.pack;
    const double* W = src.pack + 8 * n;
    std::size_t b = 0;
    for (; b + 8 <= count; b += 8) {
        __m512d row[8], col[8];
        for (int l = 0; l < 8; ++l) {
            const __m512d gi = _mm512_load_pd(P + 8 * std::size_t(Pi[b + l]));
            const __m512d gj = _mm512_load_pd(P + 8 * std::size_t(Pj[b + l]));
            // lanes 0-2, 4-6: i - j; lane 7: r_j; lane 3: r_i
            const __m512d d = _mm512_mask_sub_pd(gj, 0x77, gi, gj);
            row[l] = _mm512_mask_mov_pd(d, 0x08, gi);
        }
        transpose8(row, col);
        double* const to[8] = {B.dx, B.dy, B.dz, B.ri, B.vx, B.vy, B.vz, B.rj};
        for (int c = 0; c < 8; ++c)
            _mm512_store_pd(to[c] + b, col[c]);
        if constexpr (kSpins) {
            for (int l = 0; l < 8; ++l) {
                const __m256d wi = _mm256_load_pd(W + 4 * std::size_t(Pi[b + l]));
                const __m256d wj = _mm256_load_pd(W + 4 * std::size_t(Pj[b + l]));
                row[l] = _mm512_insertf64x4(_mm512_zextpd256_pd512(wi), wj, 1);
            }
            transpose8(row, col); // columns 3 and 7 are the records' padding
            double* const tw[8] = {B.wix, B.wiy, B.wiz, nullptr, B.wjx, B.wjy, B.wjz, nullptr};
            for (int c = 0; c < 8; ++c)
                if (tw[c])
                    _mm512_store_pd(tw[c] + b, col[c]);
        }
    }
    return b;
}
#pragma GCC diagnostic pop
#endif

/// GCC: no loop vectorisation in this function (its scalar loads and stores are cheaper than
/// the gathers GCC would make of them). Clang knows no such attribute (the fuzz build).
#if defined(__clang__)
#define RUBBLE_NO_TREE_VECTORIZE
#else
#define RUBBLE_NO_TREE_VECTORIZE [[gnu::optimize("no-tree-vectorize")]]
#endif

/// Stages the pairs k0 .. k0 + count into B, read by slot: d = x_i - x_j, the radii, the
/// relative velocity and (with kSpins) both spins. With packed records (AVX-512 copy)
/// stage_packed() takes eight pairs at a time; otherwise, and for the last pairs, scalar
/// loads and stores (on the processor measured, AMD Zen 5, cheaper than vector gathers:
/// bench/RESULTS.md).
template <bool kSpins>
RUBBLE_NO_TREE_VECTORIZE void stage_pairs(const PairSource& src, std::size_t k0,
                                          std::size_t count, ContactBlock& B) {
    std::size_t b0 = 0;
#if defined(__AVX512F__)
    if (src.pack)
        b0 = stage_packed<kSpins>(src, k0, count, B, src.n);
#endif
    const std::uint32_t* __restrict Pi = src.pi + k0;
    const std::uint32_t* __restrict Pj = src.pj + k0;
    const double* __restrict X = src.x;
    const double* __restrict V = src.v;
    const double* __restrict W = src.w;
    const double* __restrict R = src.r;
    for (std::size_t b = b0; b < count; ++b) { // the rest (or all), from the state's arrays
        const std::size_t i = Pi[b], j = Pj[b];
        const std::size_t i3 = 3 * i, j3 = 3 * j;
        B.dx[b] = X[i3] - X[j3];
        B.dy[b] = X[i3 + 1] - X[j3 + 1];
        B.dz[b] = X[i3 + 2] - X[j3 + 2];
        B.ri[b] = R[i];
        B.rj[b] = R[j];
        B.vx[b] = V[i3] - V[j3];
        B.vy[b] = V[i3 + 1] - V[j3 + 1];
        B.vz[b] = V[i3 + 2] - V[j3 + 2];
        if constexpr (kSpins) {
            B.wix[b] = W[i3];
            B.wiy[b] = W[i3 + 1];
            B.wiz[b] = W[i3 + 2];
            B.wjx[b] = W[j3];
            B.wjy[b] = W[j3 + 1];
            B.wjz[b] = W[j3 + 2];
        }
    }
}

/// evaluate<kCohesion, kFriction, kRolling>() over the pairs k0 .. k0 + count of the
/// source (count <= ContactBlock::N; k0 a multiple of kHistoryTile), closed or open:
/// stage_pairs(), then one vector loop of kHistoryTile pairs a tile over the staged pairs,
/// the history (a tile's column) and the per-pair constants loaded and stored as whole
/// vectors. A closed pair (|d|^2 < (r_i + r_j)^2, xi = r_i + r_j - |d|, n = d / |d|) gets the
/// law, bit for bit, and its history advanced (the age too); an open one (whose lanes
/// compute garbage, then discarded) gets its history zeroed. The closed flags and results
/// go to B. The tile that holds the pair k0 + count - 1 is evaluated whole: its pairs past
/// the block are staged as open pairs, so their history is zeroed. They must be pairs that
/// are open with a zero history: past the end of the list (HistoryColumns pads it) or far
/// (NeighborList: the far pairs follow the near ones, open, with zero history).
template <bool kCohesion, bool kFriction, bool kRolling>
void evaluate_pairs(const PairSource& src, std::size_t k0, std::size_t count, ContactBlock& B,
                    const ContactParams& p, double dt) {
    stage_pairs<kFriction || kRolling>(src, k0, count, B);
    constexpr std::size_t kT = kHistoryTile, kTileDoubles = 10 * kHistoryTile;
    const std::size_t tiles = (count + kT - 1) / kT;
    for (std::size_t b = count; b < tiles * kT; ++b) { // the last tile's pairs past the block:
        B.dx[b] = B.dy[b] = B.dz[b] = 1.0;             // open (|d| > r_i + r_j = 0)
        B.ri[b] = B.rj[b] = 0.0;
        B.vx[b] = B.vy[b] = B.vz[b] = 0.0;
        B.wix[b] = B.wiy[b] = B.wiz[b] = B.wjx[b] = B.wjy[b] = B.wjz[b] = 0.0;
        B.sig[b] = 0.0;
    }
    if constexpr (kCohesion) { // the region pair's strength, as a double: the vector loop
        // then holds doubles only (eight pairs to a vector, not sixteen in two halves)
        const std::int32_t* __restrict RP = src.rp + k0;
        const double s0 = p.sigma_yy[0], s1 = p.sigma_yy[1], s2 = p.sigma_yy[2];
        for (std::size_t b = 0; b < count; ++b) {
            const std::int32_t rp = RP[b];
            B.sig[b] = rp == 0 ? s0 : (rp == 1 ? s1 : s2);
        }
    }
    const double k_n = p.k_n, gamma_n = p.gamma_n, kt_ratio = p.kt_ratio, mu = p.mu;
    const double mu_r = p.mu_r, eta_r = p.eta_r;
    const bool clamp = p.clamp_normal;
    const std::uint64_t repulsive = std::uint64_t(0) - std::uint64_t(p.repulsive_limit); // mask
    const double twirl_q = twirl_factor(p.turning_springs, dt);
    alignas(64) double tail[3][kT]; // the last tile's constants, zero past the block
    for (std::size_t t = 0; t < tiles; ++t) {
        const std::size_t b0 = t * kT, at = (k0 / kT + t) * kTileDoubles; // pair k0 + b0's tile
        const double* ca = src.ca + k0 + b0;
        const double* rr = src.rr + k0 + b0;
        const double* ir = src.ir + k0 + b0;
        if (b0 + kT > count) { // the constants' arrays end with the list: read no further
            for (std::size_t l = 0; l < kT; ++l) {
                const bool in = b0 + l < count;
                tail[0][l] = kCohesion && in ? ca[l] : 0.0;
                tail[1][l] = kRolling && in ? rr[l] : 0.0;
                tail[2][l] = kRolling && in ? ir[l] : 0.0;
            }
            ca = tail[0];
            rr = tail[1];
            ir = tail[2];
        }
        const double* __restrict CA = ca;
        const double* __restrict RR = rr;
        const double* __restrict IR = ir;
        double* __restrict Hsx = src.h[0] + at;
        double* __restrict Hsy = src.h[1] + at;
        double* __restrict Hsz = src.h[2] + at;
        double* __restrict HMx = src.h[3] + at;
        double* __restrict HMy = src.h[4] + at;
        double* __restrict HMz = src.h[5] + at;
        double* __restrict Hnx = src.h[6] + at;
        double* __restrict Hny = src.h[7] + at;
        double* __restrict Hnz = src.h[8] + at;
        double* __restrict Hage = src.h[9] + at;
        if (src.prefetch && k0 + b0 + kStreamAhead < src.np) {
            const std::size_t q = k0 + b0 + kStreamAhead; // a tile's first pair
            const double* h = src.h[0] + (q / kT) * kTileDoubles;
            for (std::size_t c = 0; c < 10; ++c) // the tile's ten columns: one line each
                __builtin_prefetch(h + c * kT, 1, 3);
            // the constants the variant reads (a tile's: one line each), the slots and the
            // region pairs (half a line)
            if constexpr (kCohesion) {
                __builtin_prefetch(src.ca + q, 0, 3);
                __builtin_prefetch(src.rp + q, 0, 3);
            }
            if constexpr (kRolling) {
                __builtin_prefetch(src.rr + q, 0, 3);
                __builtin_prefetch(src.ir + q, 0, 3);
            }
            __builtin_prefetch(src.pi + q, 0, 3);
            __builtin_prefetch(src.pj + q, 0, 3);
        }
#pragma omp simd
        for (std::size_t l = 0; l < kT; ++l) {
            const std::size_t b = b0 + l; // the pair in the block (B), lane l of the tile
            // geometry, as the scalar pair loop computes it
            const double dx = B.dx[b], dy = B.dy[b], dz = B.dz[b];
            const double dist2 = (dx * dx + dy * dy) + dz * dz;
            const double ri = B.ri[b], rj = B.rj[b];
            const double rs = ri + rj;
            const bool closed = !(dist2 >= rs * rs);
            B.closed[b] = closed ? 1 : 0;
            const double dist = std::sqrt(dist2);
            const double xi = rs - dist;
            const double nx = dx / dist, ny = dy / dist, nz = dz / dist;
            B.ov[b] = xi / (rj < ri ? rj : ri); // std::min(ri, rj)

            const double sqrt_xi = std::sqrt(xi);
            const double vrx = B.vx[b], vry = B.vy[b], vrz = B.vz[b];
            const double vn = (vrx * nx + vry * ny) + vrz * nz;

            // 3.1 normal
            double fn = k_n * xi * sqrt_xi - gamma_n * vn;
            fn = (clamp && fn < 0.0) ? 0.0 : fn;
            const double fn_rep = std::max(0.0, fn); // max(f_e + f_d, 0): (0 < fn) ? fn : 0
            if constexpr (kCohesion) {
                fn -= CA[l] * B.sig[b];
            }
            double Fx = fn * nx, Fy = fn * ny, Fz = fn * nz;
            double tix = 0.0, tiy = 0.0, tiz = 0.0;
            double tjx = 0.0, tjy = 0.0, tjz = 0.0;
            if constexpr (kFriction || kRolling) {
                const double fn_lim = blend_mask(repulsive, fn_rep, std::abs(fn)); // F_n of limits
                const double ax = Hnx[l], ay = Hny[l], az = Hnz[l]; // previous normal
                const bool first = ((ax * ax + ay * ay) + az * az) == 0.0;
                // NormalRotation(n_prev, n)
                const double kx = ay * nz - az * ny, ky = az * nx - ax * nz, kz = ax * ny - ay * nx;
                const double c = (ax * nx + ay * ny) + az * nz;
                const double opc = 1.0 + c;
                const double kn_sqrt_xi = k_n * sqrt_xi;
                const double wix = B.wix[b], wiy = B.wiy[b], wiz = B.wiz[b];
                const double wjx = B.wjx[b], wjy = B.wjy[b], wjz = B.wjz[b];
                const Twirl tw = twirl_of(
                    twirl_angle(twirl_q, wix + wjx, wiy + wjy, wiz + wjz, nx, ny, nz));

                if constexpr (kFriction) {
                    // 3.2 tangential spring
                    const double ai = ri - 0.5 * xi, aj = rj - 0.5 * xi;
                    const double mai = -ai;
                    const double lix = mai * nx, liy = mai * ny, liz = mai * nz;
                    const double ljx = aj * nx, ljy = aj * ny, ljz = aj * nz;
                    // vc = vrel + wi x li - wj x lj
                    const double vcx = (vrx + (wiy * liz - wiz * liy)) - (wjy * ljz - wjz * ljy);
                    const double vcy = (vry + (wiz * lix - wix * liz)) - (wjz * ljx - wjx * ljz);
                    const double vcz = (vrz + (wix * liy - wiy * lix)) - (wjx * ljy - wjy * ljx);
                    const double vcn = (vcx * nx + vcy * ny) + vcz * nz;
                    const double vtx = vcx - vcn * nx, vty = vcy - vcn * ny, vtz = vcz - vcn * nz;
                    // s = first ? 0 : twirled_tangent(rot(h.s))
                    double sx, sy, sz;
                    turn_spring<true>(first, kx, ky, kz, c, opc, tw, nx, ny, nz, Hsx[l], Hsy[l], Hsz[l], sx, sy,
                                sz);
                    const double sn = (sx * nx + sy * ny) + sz * nz;
                    sx = sx - sn * nx;
                    sy = sy - sn * ny;
                    sz = sz - sn * nz;
                    sx = sx + vtx * dt;
                    sy = sy + vty * dt;
                    sz = sz + vtz * dt;
                    const double kt = kt_ratio * 1.5 * k_n * sqrt_xi;
                    const double mkt = -kt;
                    double ftx = mkt * sx, fty = mkt * sy, ftz = mkt * sz;
                    const double flim = mu * fn_lim;
                    const double ft2 = (ftx * ftx + fty * fty) + ftz * ftz;
                    const bool slide = ft2 > flim * flim;
                    const double scale = flim / std::sqrt(ft2);
                    const double ftxs = ftx * scale, ftys = fty * scale, ftzs = ftz * scale;
                    const double sxs = sx * scale, sys = sy * scale, szs = sz * scale;
                    ftx = blend(slide, ftxs, ftx);
                    fty = blend(slide, ftys, fty);
                    ftz = blend(slide, ftzs, ftz);
                    sx = blend(slide, sxs, sx);
                    sy = blend(slide, sys, sy);
                    sz = blend(slide, szs, sz);
                    Hsx[l] = blend(closed, sx, 0.0);
                    Hsy[l] = blend(closed, sy, 0.0);
                    Hsz[l] = blend(closed, sz, 0.0);
                    Fx = Fx + ftx;
                    Fy = Fy + fty;
                    Fz = Fz + ftz;
                    tix = liy * ftz - liz * fty;
                    tiy = liz * ftx - lix * ftz;
                    tiz = lix * fty - liy * ftx;
                    tjx = -(ljy * ftz - ljz * fty);
                    tjy = -(ljz * ftx - ljx * ftz);
                    tjz = -(ljx * fty - ljy * ftx);
                }
                if constexpr (kRolling) {
                    // 3.3 rolling and twisting
                    const double Rr = RR[l];
                    const double kr = 2.25 * kn_sqrt_xi * mu_r * mu_r * Rr * Rr;
                    const double wrx = wix - wjx, wry = wiy - wjy, wrz = wiz - wjz;
                    double Mx, My, Mz; // first ? 0 : twirled(rot(h.M))
                    turn_spring<false>(first, kx, ky, kz, c, opc, tw, nx, ny, nz, HMx[l], HMy[l], HMz[l], Mx, My,
                                Mz);
                    const double krdt = kr * dt;
                    Mx = Mx - krdt * wrx;
                    My = My - krdt * wry;
                    Mz = Mz - krdt * wrz;
                    const double mmax = mu_r * Rr * fn_lim;
                    const double m2 = (Mx * Mx + My * My) + Mz * Mz;
                    const bool full = m2 >= mmax * mmax;
                    const double fs0 = mmax / std::sqrt(m2);
                    const double fs = blend(m2 > 0.0, fs0, 0.0);
                    const double damp = eta_r * 2.0 * std::sqrt(IR[l] * kr);
                    const double Mxs = Mx * fs, Mys = My * fs, Mzs = Mz * fs;
                    const double Mxd = Mx - damp * wrx, Myd = My - damp * wry,
                                 Mzd = Mz - damp * wrz;
                    const double Mtx = blend(full, Mxs, Mxd);
                    const double Mty = blend(full, Mys, Myd);
                    const double Mtz = blend(full, Mzs, Mzd);
                    HMx[l] = blend(closed, blend(full, Mxs, Mx), 0.0);
                    HMy[l] = blend(closed, blend(full, Mys, My), 0.0);
                    HMz[l] = blend(closed, blend(full, Mzs, Mz), 0.0);
                    tix = tix + Mtx;
                    tiy = tiy + Mty;
                    tiz = tiz + Mtz;
                    tjx = tjx - Mtx;
                    tjy = tjy - Mty;
                    tjz = tjz - Mtz;
                }
            }
            if constexpr (!kFriction) { // unused, but an open pair's history ends whole
                Hsx[l] = blend(closed, Hsx[l], 0.0);
                Hsy[l] = blend(closed, Hsy[l], 0.0);
                Hsz[l] = blend(closed, Hsz[l], 0.0);
            }
            if constexpr (!kRolling) {
                HMx[l] = blend(closed, HMx[l], 0.0);
                HMy[l] = blend(closed, HMy[l], 0.0);
                HMz[l] = blend(closed, HMz[l], 0.0);
            }
            Hnx[l] = blend(closed, nx, 0.0);
            Hny[l] = blend(closed, ny, 0.0);
            Hnz[l] = blend(closed, nz, 0.0);
            Hage[l] = blend(closed, Hage[l] + dt, 0.0);
            B.Fx[b] = Fx;
            B.Fy[b] = Fy;
            B.Fz[b] = Fz;
            B.tix[b] = tix;
            B.tiy[b] = tiy;
            B.tiz[b] = tiz;
            B.tjx[b] = tjx;
            B.tjy[b] = tjy;
            B.tjz[b] = tjz;
        }
    }
}

} // namespace RUBBLE_KERNEL_NS
} // namespace rubble
