// The corotating half kick (kick.hpp). This file is compiled once per instruction set,
// each time into its own namespace (RUBBLE_ISA_NS), as engine/pair_loop.cpp is.

#ifndef RUBBLE_ISA_NS
#define RUBBLE_ISA_NS isa_base
#endif

#include "engine/kick.hpp"

#include <omp.h>

#include <algorithm>
#include <cmath>

#if defined(__AVX512F__)
#include <immintrin.h>
#endif

namespace rubble::RUBBLE_ISA_NS {

namespace {

/// Grains lo .. hi - 1, one at a time.
template <bool kDrift, bool kTwice, bool kProbe>
KickSums kick_scalar(const KickArgs& a, std::size_t lo, std::size_t hi) {
    double* __restrict X = a.x;
    double* __restrict V = a.v;
    double* __restrict W = a.w;
    const double* __restrict F = a.f;
    const double* __restrict T = a.tau;
    const double* __restrict G = a.g;
    const std::uint8_t* __restrict A = a.active;
    const double* __restrict KV = a.kv;
    const double* __restrict KW = a.kw;
    const double r00 = a.rot[0], r01 = a.rot[1], r02 = a.rot[2], r10 = a.rot[3], r11 = a.rot[4],
                 r12 = a.rot[5], r20 = a.rot[6], r21 = a.rot[7], r22 = a.rot[8];
    const double ox = a.spin[0], oy = a.spin[1], oz = a.spin[2], dt = a.dt;
    // (|x| + |v|) + (|w| + |g|), summed over the components
    auto mag = [](const double* x, const double* v, const double* w, const double* g) {
        double m[3];
        for (int c = 0; c < 3; ++c)
            m[c] = (std::abs(x[c]) + std::abs(v[c])) + (std::abs(w[c]) + std::abs(g[c]));
        return (m[0] + m[1]) + m[2];
    };
    double sum = 0.0, u2 = 0.0;
    for (std::size_t i = lo; i < hi; ++i) {
        const std::size_t i3 = 3 * i;
        if (!A[i]) {
            if constexpr (kProbe) sum += mag(X + i3, V + i3, W + i3, G + i3);
            continue;
        }
        const double g0 = G[i3], g1 = G[i3 + 1], g2 = G[i3 + 2];
        const double fv = KV[i], fw = KW[i];
        const double dv0 = fv * (F[i3] + ((r00 * g0 + r01 * g1) + r02 * g2));
        const double dv1 = fv * (F[i3 + 1] + ((r10 * g0 + r11 * g1) + r12 * g2));
        const double dv2 = fv * (F[i3 + 2] + ((r20 * g0 + r21 * g1) + r22 * g2));
        const double dw0 = fw * T[i3], dw1 = fw * T[i3 + 1], dw2 = fw * T[i3 + 2];
        double v[3] = {V[i3] + dv0, V[i3 + 1] + dv1, V[i3 + 2] + dv2};
        double w[3] = {W[i3] + dw0, W[i3 + 1] + dw1, W[i3 + 2] + dw2};
        if constexpr (kTwice) {
            v[0] += dv0;
            v[1] += dv1;
            v[2] += dv2;
            w[0] += dw0;
            w[1] += dw1;
            w[2] += dw2;
        }
        V[i3] = v[0];
        V[i3 + 1] = v[1];
        V[i3 + 2] = v[2];
        W[i3] = w[0];
        W[i3 + 1] = w[1];
        W[i3 + 2] = w[2];
        double x[3] = {X[i3], X[i3 + 1], X[i3 + 2]};
        if constexpr (kDrift) {
            const double ux = v[0] - (oy * x[2] - oz * x[1]);
            const double uy = v[1] - (oz * x[0] - ox * x[2]);
            const double uz = v[2] - (ox * x[1] - oy * x[0]);
            const double q = (ux * ux + uy * uy) + uz * uz;
            u2 = q > u2 ? q : u2;
            for (int c = 0; c < 3; ++c) x[c] = x[c] + dt * v[c];
            X[i3] = x[0];
            X[i3 + 1] = x[1];
            X[i3 + 2] = x[2];
        }
        if constexpr (kProbe) sum += mag(x, v, w, G + i3);
    }
    return {sum, u2};
}

#if defined(__AVX512F__)
// GCC 12 warns that the intrinsics' undefined pass-through operand "may be used
// uninitialized", or is (the reductions': false positives, the unmasked forms never read it).
#pragma GCC diagnostic push
#if !defined(__clang__) // clang has no -Wmaybe-uninitialized
#pragma GCC diagnostic ignored "-Wmaybe-uninitialized"
#endif
#pragma GCC diagnostic ignored "-Wuninitialized"

/// Lane indices of the two-source permutes that sort eight grains' 24 values (x0 y0 z0 x1
/// ...) into one vector a component, and back. Value g of the 24 is in load g / 8, lane
/// g % 8; a permute of (a, b) takes lane l of a as index l and of b as 8 + l.
struct Lanes {
    long long first[3][8];  ///< component c from loads 0 and 1 (its values below 16)
    long long second[3][8]; ///< then from that and load 2 (its values from 16 on)
    long long mix[3][8];    ///< store m from the x and y vectors (its z lanes left 0)
    long long put[3][8];    ///< then from that and the z vector
};
constexpr Lanes make_lanes() {
    Lanes t{};
    for (int c = 0; c < 3; ++c)
        for (int k = 0; k < 8; ++k) {
            const int g = 3 * k + c;
            t.first[c][k] = g < 16 ? g : 0;
            t.second[c][k] = g < 16 ? k : 8 + (g - 16);
        }
    for (int m = 0; m < 3; ++m)
        for (int p = 0; p < 8; ++p) {
            const int g = 8 * m + p, k = g / 3, c = g % 3;
            t.mix[m][p] = c == 0 ? k : (c == 1 ? 8 + k : 0);
            t.put[m][p] = c == 2 ? 8 + k : p;
        }
    return t;
}
constexpr Lanes kLanes = make_lanes();

struct Sorter {
    __m512i first[3], second[3], mix[3], put[3];
    Sorter() {
        for (int c = 0; c < 3; ++c) {
            first[c] = _mm512_loadu_si512(kLanes.first[c]);
            second[c] = _mm512_loadu_si512(kLanes.second[c]);
            mix[c] = _mm512_loadu_si512(kLanes.mix[c]);
            put[c] = _mm512_loadu_si512(kLanes.put[c]);
        }
    }
    /// Eight grains' Vec3s at p into one vector a component.
    [[gnu::always_inline]] void load(const double* p, __m512d out[3]) const {
        const __m512d l0 = _mm512_loadu_pd(p), l1 = _mm512_loadu_pd(p + 8), l2 = _mm512_loadu_pd(p + 16);
        for (int c = 0; c < 3; ++c)
            out[c] = _mm512_permutex2var_pd(_mm512_permutex2var_pd(l0, first[c], l1), second[c], l2);
    }
    /// And back.
    [[gnu::always_inline]] void store(double* p, const __m512d in[3]) const {
        for (int m = 0; m < 3; ++m)
            _mm512_storeu_pd(p + 8 * m, _mm512_permutex2var_pd(_mm512_permutex2var_pd(in[0], mix[m], in[1]),
                                                               put[m], in[2]));
    }
};

/// Grains lo .. hi - 1, eight to a vector (the last ones as kick_scalar()): per lane the
/// scalar's operations in its order; an inactive lane's values are stored back as they were.
template <bool kDrift, bool kTwice, bool kProbe>
KickSums kick_vector(const KickArgs& a, std::size_t lo, std::size_t hi) {
    const Sorter S;
    __m512d r[9];
    for (int k = 0; k < 9; ++k) r[k] = _mm512_set1_pd(a.rot[std::size_t(k)]);
    const __m512d ox = _mm512_set1_pd(a.spin[0]), oy = _mm512_set1_pd(a.spin[1]),
                  oz = _mm512_set1_pd(a.spin[2]), dt = _mm512_set1_pd(a.dt);
    __m512d sum = _mm512_setzero_pd(), u2 = _mm512_setzero_pd();
    std::size_t i = lo;
    for (; i + 8 <= hi; i += 8) {
        const std::size_t i3 = 3 * i;
        const __mmask8 act = __mmask8(
            _mm_test_epi8_mask(_mm_loadl_epi64(reinterpret_cast<const __m128i*>(a.active + i)),
                               _mm_set1_epi8(-1)) & 0xffu);
        __m512d g[3], f[3], t[3], v[3], w[3], x[3];
        S.load(a.g + i3, g);
        S.load(a.f + i3, f);
        S.load(a.tau + i3, t);
        S.load(a.v + i3, v);
        S.load(a.w + i3, w);
        S.load(a.x + i3, x);
        const __m512d fv = _mm512_loadu_pd(a.kv + i), fw = _mm512_loadu_pd(a.kw + i);
        __m512d nv[3], nw[3];
        for (int c = 0; c < 3; ++c) {
            const __m512d rg = _mm512_add_pd(_mm512_add_pd(_mm512_mul_pd(r[3 * c], g[0]),
                                                           _mm512_mul_pd(r[3 * c + 1], g[1])),
                                             _mm512_mul_pd(r[3 * c + 2], g[2]));
            const __m512d dv = _mm512_mul_pd(fv, _mm512_add_pd(f[c], rg));
            const __m512d dw = _mm512_mul_pd(fw, t[c]);
            __m512d a1 = _mm512_add_pd(v[c], dv), b1 = _mm512_add_pd(w[c], dw);
            if constexpr (kTwice) {
                a1 = _mm512_add_pd(a1, dv);
                b1 = _mm512_add_pd(b1, dw);
            }
            nv[c] = _mm512_mask_mov_pd(v[c], act, a1);
            nw[c] = _mm512_mask_mov_pd(w[c], act, b1);
        }
        S.store(a.v + i3, nv);
        S.store(a.w + i3, nw);
        if constexpr (kDrift) {
            const __m512d ux = _mm512_sub_pd(nv[0], _mm512_sub_pd(_mm512_mul_pd(oy, x[2]), _mm512_mul_pd(oz, x[1])));
            const __m512d uy = _mm512_sub_pd(nv[1], _mm512_sub_pd(_mm512_mul_pd(oz, x[0]), _mm512_mul_pd(ox, x[2])));
            const __m512d uz = _mm512_sub_pd(nv[2], _mm512_sub_pd(_mm512_mul_pd(ox, x[1]), _mm512_mul_pd(oy, x[0])));
            const __m512d q = _mm512_maskz_mov_pd(
                act, _mm512_add_pd(_mm512_add_pd(_mm512_mul_pd(ux, ux), _mm512_mul_pd(uy, uy)),
                                   _mm512_mul_pd(uz, uz)));
            u2 = _mm512_max_pd(q, u2); // q > u2 ? q : u2, a NaN q ignored, as the scalar's
            for (int c = 0; c < 3; ++c)
                x[c] = _mm512_mask_mov_pd(x[c], act, _mm512_add_pd(x[c], _mm512_mul_pd(dt, nv[c])));
            S.store(a.x + i3, x);
        }
        if constexpr (kProbe) {
            __m512d m[3];
            for (int c = 0; c < 3; ++c)
                m[c] = _mm512_add_pd(_mm512_add_pd(_mm512_abs_pd(x[c]), _mm512_abs_pd(nv[c])),
                                     _mm512_add_pd(_mm512_abs_pd(nw[c]), _mm512_abs_pd(g[c])));
            sum = _mm512_add_pd(sum, _mm512_add_pd(_mm512_add_pd(m[0], m[1]), m[2]));
        }
    }
    const KickSums tail = kick_scalar<kDrift, kTwice, kProbe>(a, i, hi);
    return {_mm512_reduce_add_pd(sum) + tail.sum, std::max(_mm512_reduce_max_pd(u2), tail.u2)};
}
#pragma GCC diagnostic pop
#endif

template <bool kDrift, bool kTwice, bool kProbe>
KickSums kick_range(const KickArgs& a, std::size_t lo, std::size_t hi) {
#if defined(__AVX512F__)
    return kick_vector<kDrift, kTwice, kProbe>(a, lo, hi);
#else
    return kick_scalar<kDrift, kTwice, kProbe>(a, lo, hi);
#endif
}

/// Serially below 20 000 grains, with no parallel region (one of one thread costs a
/// team's setup: 1-2 % of the study's step, with the pair loop's two), else one contiguous
/// range a thread.
template <bool kDrift, bool kTwice, bool kProbe> KickSums kick_all(const KickArgs& a) {
    const std::size_t n = a.n;
    if (n < 20000) return kick_range<kDrift, kTwice, kProbe>(a, 0, n);
    double sum = 0.0, u2 = 0.0;
#pragma omp parallel reduction(+ : sum) reduction(max : u2)
    {
        const std::size_t t = std::size_t(omp_get_thread_num()), nt = std::size_t(omp_get_num_threads());
        const KickSums k = kick_range<kDrift, kTwice, kProbe>(a, n * t / nt, n * (t + 1) / nt);
        sum += k.sum;
        u2 = std::max(u2, k.u2);
    }
    return {sum, u2};
}

} // namespace

KickSums kick(const KickArgs& a) {
    const int which = (a.drift ? 4 : 0) + (a.twice ? 2 : 0) + (a.probe ? 1 : 0);
    switch (which) {
    case 0: return kick_all<false, false, false>(a);
    case 1: return kick_all<false, false, true>(a);
    case 2: return kick_all<false, true, false>(a);
    case 3: return kick_all<false, true, true>(a);
    case 4: return kick_all<true, false, false>(a);
    case 5: return kick_all<true, false, true>(a);
    case 6: return kick_all<true, true, false>(a);
    default: return kick_all<true, true, true>(a);
    }
}

} // namespace rubble::RUBBLE_ISA_NS
