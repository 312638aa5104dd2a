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
#include <cstdint>
#include <cstddef>

namespace rubble {

/// One batch of closed contacts. The pair loop fills the inputs, evaluate_batch()
/// computes the outputs and the new springs, the pair loop scatters them back.
struct ContactBatch {
    static constexpr std::size_t N = 64; ///< contacts per batch
    // --- inputs: geometry as the pair loop has it
    alignas(64) double dx[N], dy[N], dz[N]; ///< x_i - x_j
    alignas(64) double dist2[N];            ///< |x_i - x_j|^2 (< rs^2)
    alignas(64) double rs[N];               ///< r_i + r_j
    alignas(64) double ri[N], rj[N];        ///< radii
    alignas(64) double mi[N], mj[N];        ///< masses (rolling only)
    alignas(64) double vx[N], vy[N], vz[N]; ///< v_i - v_j
    alignas(64) double wix[N], wiy[N], wiz[N]; ///< spin of i (friction, rolling)
    alignas(64) double wjx[N], wjy[N], wjz[N]; ///< spin of j
    alignas(64) double sig[N];              ///< tensile strength (cohesion only)
    // --- history: read, and overwritten with the advanced history
    alignas(64) double sx[N], sy[N], sz[N];    ///< tangential spring (friction only)
    alignas(64) double Mx[N], My[N], Mz[N];    ///< rolling spring (rolling only)
    alignas(64) double hnx[N], hny[N], hnz[N]; ///< previous normal in, current normal out
    // --- outputs
    alignas(64) double Fx[N], Fy[N], Fz[N];       ///< force on i
    alignas(64) double tix[N], tiy[N], tiz[N];    ///< torque on i
    alignas(64) double tjx[N], tjy[N], tjz[N];    ///< torque on j
    alignas(64) double ov[N];                     ///< xi / min(r_i, r_j)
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

/// evaluate<kCohesion, kFriction, kRolling>() for contacts [0, count) of the batch, with
/// the geometry xi = rs - sqrt(dist2), n = d / sqrt(dist2) of the pair loop. The age
/// of the history is left to the caller (age += dt).
template <bool kCohesion, bool kFriction, bool kRolling>
void evaluate_batch(ContactBatch& B, std::size_t count, const ContactParams& p, double dt) {
    const double k_n = p.k_n, gamma_n = p.gamma_n, kt_ratio = p.kt_ratio, mu = p.mu;
    const double mu_r = p.mu_r, eta_r = p.eta_r;
    const bool clamp = p.clamp_normal;
#pragma omp simd
    for (std::size_t b = 0; b < count; ++b) {
        // geometry (the pair loop's)
        const double dist = std::sqrt(B.dist2[b]);
        const double xi = B.rs[b] - dist;
        const double nx = B.dx[b] / dist, ny = B.dy[b] / dist, nz = B.dz[b] / dist;
        const double ri = B.ri[b], rj = B.rj[b];
        B.ov[b] = xi / (rj < ri ? rj : ri); // std::min(ri, rj)

        const double sqrt_xi = std::sqrt(xi);
        const double vrx = B.vx[b], vry = B.vy[b], vrz = B.vz[b];
        const double vn = (vrx * nx + vry * ny) + vrz * nz;

        // 3.1 normal
        double fn = k_n * xi * sqrt_xi - gamma_n * vn;
        fn = (clamp && fn < 0.0) ? 0.0 : fn;
        if constexpr (kCohesion) {
            const double ri2 = ri * ri, rj2 = rj * rj;
            fn -= 2.0 * M_PI * ri2 * rj2 / (ri2 + rj2) * B.sig[b];
        }
        double Fx = fn * nx, Fy = fn * ny, Fz = fn * nz;
        double tix = 0.0, tiy = 0.0, tiz = 0.0;
        double tjx = 0.0, tjy = 0.0, tjz = 0.0;
        if constexpr (kFriction || kRolling) {
            const double fn_abs = std::abs(fn);
            const double ax = B.hnx[b], ay = B.hny[b], az = B.hnz[b]; // previous normal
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
        B.hnx[b] = nx;
        B.hny[b] = ny;
        B.hnz[b] = nz;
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

}  // namespace rubble
