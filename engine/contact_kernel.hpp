#pragma once
/// The contact law of contact_law.hpp over a batch of closed contacts held as a
/// structure of arrays, written so that the compiler vectorises it (AVX2: four pairs
/// per instruction). Every quantity is computed with the same operations in the same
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

// The namespace of the instruction set this file is compiled for (engine/pair_loop.cpp
// is compiled once per set): templates of different sets never share a symbol.
#ifndef RUBBLE_KERNEL_NS
#define RUBBLE_KERNEL_NS kernel_base
#endif

namespace rubble {
inline namespace RUBBLE_KERNEL_NS {

/// Where the kernel reads its inputs: the state's arrays, the list's pairs and their
/// history, as flat arrays of doubles (a Vec3 is 3 doubles, a History 10).
struct PairSource {
    const std::uint32_t* pi; ///< slot i of each pair
    const std::uint32_t* pj; ///< slot j of each pair
    const double* x;         ///< positions, 3 per slot
    const double* v;         ///< velocities, 3 per slot
    const double* w;         ///< spins, 3 per slot
    const double* r;         ///< radii
    const double* m;         ///< masses
    const double* hist;      ///< History of each pair: s, M, n, age (10 doubles)

    /// The source of a state, a list's pairs and their histories.
    static PairSource of(const State& s, const std::vector<std::uint32_t>& pi,
                         const std::vector<std::uint32_t>& pj, const std::vector<History>& hist) {
        static_assert(sizeof(Vec3) == 3 * sizeof(double), "Vec3 must be 3 packed doubles");
        static_assert(sizeof(History) == 10 * sizeof(double) && offsetof(History, s) == 0 &&
                          offsetof(History, M) == 24 && offsetof(History, n) == 48,
                      "History must be s, M, n, age as 10 packed doubles");
        return {pi.data(),
                pj.data(),
                reinterpret_cast<const double*>(s.x.data()),
                reinterpret_cast<const double*>(s.v.data()),
                reinterpret_cast<const double*>(s.w.data()),
                s.r.data(),
                s.m.data(),
                reinterpret_cast<const double*>(hist.data())};
    }
};

/// One batch of closed contacts: the region pair (given by the pair loop), the inputs
/// as evaluate_batch() stages them from the source, and the results it leaves for the
/// pair loop to scatter: forces, torques and the advanced history (without the age).
struct ContactBatch {
    static constexpr std::size_t N = 128; ///< contacts per batch
    alignas(64) std::int32_t rp[N];       ///< region_pair of the contact (cohesion only)
    // inputs, staged by evaluate_batch() from the source
    alignas(64) double dx[N], dy[N], dz[N];    ///< x_i - x_j
    alignas(64) double ri[N], rj[N];           ///< radii
    alignas(64) double mi[N], mj[N];           ///< masses (rolling only)
    alignas(64) double vx[N], vy[N], vz[N];    ///< v_i - v_j
    alignas(64) double wix[N], wiy[N], wiz[N]; ///< spin of i (friction, rolling)
    alignas(64) double wjx[N], wjy[N], wjz[N]; ///< spin of j
    // history: staged, then overwritten in place with the advanced history
    alignas(64) double sx[N], sy[N], sz[N]; ///< tangential spring s (friction only)
    alignas(64) double Mx[N], My[N], Mz[N]; ///< rolling spring M (rolling only)
    alignas(64) double nx[N], ny[N], nz[N]; ///< normal: n_prev in, n out
    // results
    alignas(64) double Fx[N], Fy[N], Fz[N];    ///< force on i
    alignas(64) double tix[N], tiy[N], tiz[N]; ///< torque on i
    alignas(64) double tjx[N], tjy[N], tjz[N]; ///< torque on j
    alignas(64) double ov[N];                  ///< xi / min(r_i, r_j)
};

/// c ? a : b, as a bit blend that uses both a and b. With a plain ?: GCC sinks the
/// computation of a value used by one side into a branch, and then does not
/// if-convert the branch because its floating-point operations "could trap": the loop
/// would not vectorise. The blend is exact (it moves bits, it computes nothing).
[[gnu::always_inline]] inline double blend(bool c, double a, double b) {
    const std::uint64_t m = std::uint64_t(0) - std::uint64_t(c);
    return std::bit_cast<double>((std::bit_cast<std::uint64_t>(a) & m) |
                                 (std::bit_cast<std::uint64_t>(b) & ~m));
}

/// Stages the inputs of the closed pairs idx[0 .. count) of the source in B as a
/// structure of arrays (scalar loads and stores: cheaper here than the vector loop's
/// emulated gathers). With kGeometry false the pair loop has already written the
/// geometry (dx, dy, dz, ri, rj) while it sorted the closed pairs from the open ones.
template <bool kCohesion, bool kFriction, bool kRolling, bool kGeometry>
void stage_inputs(const PairSource& src, const std::uint32_t* idx, std::size_t count,
                  ContactBatch& B) {
    const double* X = src.x;
    const double* V = src.v;
    const double* W = src.w;
    const double* H = src.hist;
    const double* R = src.r;
    const double* Ms = src.m;
    const std::uint32_t* Pi = src.pi;
    const std::uint32_t* Pj = src.pj;
    for (std::size_t b = 0; b < count; ++b) {
        const std::size_t k = idx[b];
        const std::size_t i = Pi[k], j = Pj[k];
        if constexpr (kGeometry) {
            B.dx[b] = X[3 * i] - X[3 * j];
            B.dy[b] = X[3 * i + 1] - X[3 * j + 1];
            B.dz[b] = X[3 * i + 2] - X[3 * j + 2];
            B.ri[b] = R[i];
            B.rj[b] = R[j];
        }
        B.vx[b] = V[3 * i] - V[3 * j];
        B.vy[b] = V[3 * i + 1] - V[3 * j + 1];
        B.vz[b] = V[3 * i + 2] - V[3 * j + 2];
        if constexpr (kFriction || kRolling) {
            B.wix[b] = W[3 * i];
            B.wiy[b] = W[3 * i + 1];
            B.wiz[b] = W[3 * i + 2];
            B.wjx[b] = W[3 * j];
            B.wjy[b] = W[3 * j + 1];
            B.wjz[b] = W[3 * j + 2];
            const std::size_t hk = 10 * k; // the pair's History: s, M, n, age
            B.nx[b] = H[hk + 6];
            B.ny[b] = H[hk + 7];
            B.nz[b] = H[hk + 8];
            if constexpr (kFriction) {
                B.sx[b] = H[hk];
                B.sy[b] = H[hk + 1];
                B.sz[b] = H[hk + 2];
            }
            if constexpr (kRolling) {
                B.mi[b] = Ms[i];
                B.mj[b] = Ms[j];
                B.Mx[b] = H[hk + 3];
                B.My[b] = H[hk + 4];
                B.Mz[b] = H[hk + 5];
            }
        }
    }
}

/// evaluate<kCohesion, kFriction, kRolling>() over the first count staged contacts of
/// B (count <= ContactBatch::N), with the geometry of the pair loop:
/// d = x_i - x_j, xi = r_i + r_j - |d|, n = d / |d|. Results and the advanced history
/// (without the age) go to B.
template <bool kCohesion, bool kFriction, bool kRolling>
void evaluate_staged(std::size_t count, ContactBatch& B, const ContactParams& p, double dt) {
    const double k_n = p.k_n, gamma_n = p.gamma_n, kt_ratio = p.kt_ratio, mu = p.mu;
    const double mu_r = p.mu_r, eta_r = p.eta_r;
    const double sig0 = p.sigma_yy[0], sig1 = p.sigma_yy[1], sig2 = p.sigma_yy[2];
    const bool clamp = p.clamp_normal;
#pragma omp simd
    for (std::size_t b = 0; b < count; ++b) {
        // geometry, as the pair loop computes it
        const double dx = B.dx[b], dy = B.dy[b], dz = B.dz[b];
        const double dist2 = (dx * dx + dy * dy) + dz * dz;
        const double ri = B.ri[b], rj = B.rj[b];
        const double rs = ri + rj;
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
        if constexpr (kCohesion) {
            const double ri2 = ri * ri, rj2 = rj * rj;
            const std::int32_t rp = B.rp[b];
            const double sig = rp == 0 ? sig0 : (rp == 1 ? sig1 : sig2);
            fn -= 2.0 * M_PI * ri2 * rj2 / (ri2 + rj2) * sig;
        }
        double Fx = fn * nx, Fy = fn * ny, Fz = fn * nz;
        double tix = 0.0, tiy = 0.0, tiz = 0.0;
        double tjx = 0.0, tjy = 0.0, tjz = 0.0;
        if constexpr (kFriction || kRolling) {
            const double fn_abs = std::abs(fn);
            const double ax = B.nx[b], ay = B.ny[b], az = B.nz[b]; // previous normal
            const bool first = ((ax * ax + ay * ay) + az * az) == 0.0;
            // NormalRotation(n_prev, n)
            const double kx = ay * nz - az * ny, ky = az * nx - ax * nz, kz = ax * ny - ay * nx;
            const double c = (ax * nx + ay * ny) + az * nz;
            const double opc = 1.0 + c;
            const double kn_sqrt_xi = k_n * sqrt_xi;
            const double wix = B.wix[b], wiy = B.wiy[b], wiz = B.wiz[b];
            const double wjx = B.wjx[b], wjy = B.wjy[b], wjz = B.wjz[b];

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
                // s = first ? 0 : rot(h.s)
                const double hx = B.sx[b], hy = B.sy[b], hz = B.sz[b];
                const double q = ((kx * hx + ky * hy) + kz * hz) / opc;
                const double rx = (c * hx + (ky * hz - kz * hy)) + kx * q;
                const double ry = (c * hy + (kz * hx - kx * hz)) + ky * q;
                const double rz = (c * hz + (kx * hy - ky * hx)) + kz * q;
                double sx = blend(first, 0.0, rx);
                double sy = blend(first, 0.0, ry);
                double sz = blend(first, 0.0, rz);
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
                const double flim = mu * fn_abs;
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
                B.sx[b] = sx;
                B.sy[b] = sy;
                B.sz[b] = sz;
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
                const double Rr = ri * rj / (ri + rj);
                const double kr = 2.25 * kn_sqrt_xi * mu_r * mu_r * Rr * Rr;
                const double wrx = wix - wjx, wry = wiy - wjy, wrz = wiz - wjz;
                const double hx = B.Mx[b], hy = B.My[b], hz = B.Mz[b];
                const double q = ((kx * hx + ky * hy) + kz * hz) / opc;
                const double rx = (c * hx + (ky * hz - kz * hy)) + kx * q;
                const double ry = (c * hy + (kz * hx - kx * hz)) + ky * q;
                const double rz = (c * hz + (kx * hy - ky * hx)) + kz * q;
                double Mx = blend(first, 0.0, rx);
                double My = blend(first, 0.0, ry);
                double Mz = blend(first, 0.0, rz);
                const double krdt = kr * dt;
                Mx = Mx - krdt * wrx;
                My = My - krdt * wry;
                Mz = Mz - krdt * wrz;
                const double mmax = mu_r * Rr * fn_abs;
                const double m2 = (Mx * Mx + My * My) + Mz * Mz;
                const bool full = m2 >= mmax * mmax;
                const double fs0 = mmax / std::sqrt(m2);
                const double fs = blend(m2 > 0.0, fs0, 0.0);
                const double mi = B.mi[b], mj = B.mj[b];
                const double Ii = 1.4 * mi * ri * ri, Ij = 1.4 * mj * rj * rj;
                const double Ir = Ii * Ij / (Ii + Ij);
                const double damp = eta_r * 2.0 * std::sqrt(Ir * kr);
                const double Mxs = Mx * fs, Mys = My * fs, Mzs = Mz * fs;
                const double Mxd = Mx - damp * wrx, Myd = My - damp * wry, Mzd = Mz - damp * wrz;
                const double Mtx = blend(full, Mxs, Mxd);
                const double Mty = blend(full, Mys, Myd);
                const double Mtz = blend(full, Mzs, Mzd);
                B.Mx[b] = blend(full, Mxs, Mx);
                B.My[b] = blend(full, Mys, My);
                B.Mz[b] = blend(full, Mzs, Mz);
                tix = tix + Mtx;
                tiy = tiy + Mty;
                tiz = tiz + Mtz;
                tjx = tjx - Mtx;
                tjy = tjy - Mty;
                tjz = tjz - Mtz;
            }
        }
        B.nx[b] = nx;
        B.ny[b] = ny;
        B.nz[b] = nz;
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

/// evaluate<kCohesion, kFriction, kRolling>() for the closed pairs idx[0 .. count) of
/// the source (count <= ContactBatch::N): stage_inputs() then evaluate_staged(). The
/// history's age is left to the caller.
template <bool kCohesion, bool kFriction, bool kRolling>
void evaluate_batch(const PairSource& src, const std::uint32_t* idx, std::size_t count,
                    ContactBatch& B, const ContactParams& p, double dt) {
    stage_inputs<kCohesion, kFriction, kRolling, true>(src, idx, count, B);
    evaluate_staged<kCohesion, kFriction, kRolling>(count, B, p, dt);
}

} // namespace RUBBLE_KERNEL_NS
} // namespace rubble
