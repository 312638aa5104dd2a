#pragma once
/// The soft-sphere contact law of MODEL.md section 3, as one pure function of the
/// pair geometry, the parameters and the pair's history.

#include "engine/state.hpp"

#include <array>
#include <cmath>
#include <cstddef>

namespace rubble {

/// Index of the cohesive strength of a contact: the sum of the two region labels
/// (0 shell-shell, 1 interface, 2 core-core).
inline int region_pair(std::uint8_t a, std::uint8_t b) { return int(a) + int(b); }

/// Parameters of the contact law (MODEL.md section 3).
struct ContactParams {
    double k_n = 0.0;        ///< Hertz stiffness k_n [force / length^{3/2}]
    double gamma_n = 0.0;    ///< linear normal dashpot gamma_n [force / velocity]
    double kt_ratio = 2.0 / 7.0; ///< k_t over the tangent normal stiffness dF_e/dxi = 1.5 k_n sqrt(xi)
    double mu = 0.5;         ///< sliding friction coefficient
    double mu_r = 0.8;       ///< rolling friction coefficient (0 switches rolling off)
    double eta_r = 0.3;      ///< rolling damping ratio
    std::array<double, 3> sigma_yy{0.0, 0.0, 0.0}; ///< contact tensile strength by region_pair [stress]
    /// When true the elastic plus dashpot part of the normal force is never attractive
    /// (the dashpot cannot pull a separating pair together); cohesion is added after.
    bool clamp_normal = true;

    bool cohesion() const { return sigma_yy[0] > 0 || sigma_yy[1] > 0 || sigma_yy[2] > 0; }
    bool friction() const { return mu > 0; }
    bool rolling() const { return mu_r > 0; }
};

/// What the law needs of one pair. n points from j to i; lever arms follow from it.
struct Geometry {
    double xi;        ///< overlap r_i + r_j - |x_i - x_j| (> 0)
    Vec3 n;           ///< unit normal from j to i
    double ri, rj;    ///< radii
    double mi, mj;    ///< masses
    Vec3 vi, vj;      ///< velocities at force time
    Vec3 wi, wj;      ///< spins at force time
    double sigma_yy;  ///< tensile strength of this contact
    double dt;        ///< time step
};

/// Pairs a tile of the history store (HistoryColumns): one cache line of doubles a column.
inline constexpr std::size_t kHistoryTile = 8;

/// History of one contact: lives as long as the contact is closed.
struct History {
    Vec3 s = Vec3::Zero();  ///< tangential spring displacement, in the tangent plane of n_prev
    Vec3 M = Vec3::Zero();  ///< rotational (rolling and twisting) spring moment on i
    Vec3 n = Vec3::Zero();  ///< normal at the last evaluation (zero before the first)
    double age = 0.0;       ///< time since the contact formed
};

/// Result for one pair: force on i (j gets -F) and the torque on each.
struct ContactForce {
    Vec3 F;       ///< force on i
    Vec3 tau_i;   ///< torque on i about its centre
    Vec3 tau_j;   ///< torque on j about its centre
    double fn;    ///< signed normal force (positive repulsive)
};

/// Minimal rotation taking unit vector a to unit vector b, applied to x (Rodrigues).
inline Vec3 rotate_between(const Vec3& a, const Vec3& b, const Vec3& x) {
    const Vec3 k = a.cross(b);
    const double c = a.dot(b);
    return c * x + k.cross(x) + k * (k.dot(x) / (1.0 + c));
}

/// The minimal rotation from the previous normal to the current one, computed once
/// per contact and applied to both springs (s and M).
struct NormalRotation {
    Vec3 k;      ///< n_prev x n
    double c;    ///< n_prev . n
    double opc;  ///< 1 + c
    explicit NormalRotation(const Vec3& a, const Vec3& b) : k(a.cross(b)), c(a.dot(b)), opc(1.0 + c) {}
    /// rotate_between(a, b, x), with the same arithmetic.
    Vec3 operator()(const Vec3& x) const { return c * x + k.cross(x) + k * (k.dot(x) / opc); }
};

/// The parts of the law that depend on the two grains only, computed as evaluate<>()
/// computes them (the pair loop keeps them per pair: NeighborList).
struct PairConstants {
    double coh_area;     ///< 2 pi r_i^2 r_j^2 / (r_i^2 + r_j^2): cohesion force over sigma_yy
    double roll_radius;  ///< R_r = r_i r_j / (r_i + r_j)
    /// I_r = I_i I_j / (I_i + I_j), each grain's inertia about the contact point
    /// (parallel axes: (2/5) m r^2 + m r^2 = 1.4 m r^2)
    double roll_inertia;
};
inline PairConstants pair_constants(double ri, double rj, double mi, double mj) {
    const double ri2 = ri * ri, rj2 = rj * rj;
    const double Ii = 1.4 * mi * ri * ri, Ij = 1.4 * mj * rj * rj;
    return {2.0 * M_PI * ri2 * rj2 / (ri2 + rj2), ri * rj / (ri + rj), Ii * Ij / (Ii + Ij)};
}

/// Evaluates the contact law for one closed contact and advances its history.
/// Terms are selected at compile time so that a scene without cohesion, friction
/// or rolling pays nothing for them. Always inlined into the pair loop, so that the
/// Geometry and the result live in registers.
template <bool kCohesion, bool kFriction, bool kRolling>
[[gnu::always_inline]] inline ContactForce evaluate(const Geometry& g, const ContactParams& p,
                                                    History& h) {
    ContactForce out;
    const Vec3& n = g.n;
    const double sqrt_xi = std::sqrt(g.xi);
    const Vec3 vrel = g.vi - g.vj;
    const double vn = vrel.dot(n); // negative while approaching

    // 3.1 normal: Hertz elastic k_n xi^{3/2} and linear dashpot -gamma_n v_n.
    double fn = p.k_n * g.xi * sqrt_xi - p.gamma_n * vn;
    if (p.clamp_normal && fn < 0.0) fn = 0.0;
    if constexpr (kCohesion) {
        // constant attraction while overlapping: 2 pi r_i^2 r_j^2 / (r_i^2 + r_j^2) sigma_yy
        fn -= pair_constants(g.ri, g.rj, g.mi, g.mj).coh_area * g.sigma_yy;
    }
    out.fn = fn;
    out.F = fn * n;
    out.tau_i.setZero();
    out.tau_j.setZero();
    if constexpr (kFriction || kRolling) {
        const double fn_abs = std::abs(fn);
        const bool first = h.n.squaredNorm() == 0.0;
        const NormalRotation rot(h.n, n);
        const double kn_sqrt_xi = p.k_n * sqrt_xi;

        if constexpr (kFriction) {
            // 3.2 tangential spring at the contact point, local Coulomb limit.
            const double ai = g.ri - 0.5 * g.xi, aj = g.rj - 0.5 * g.xi;
            const Vec3 li = -ai * n;
            const Vec3 lj = aj * n;
            const Vec3 vc = vrel + g.wi.cross(li) - g.wj.cross(lj);
            const Vec3 vt = vc - vc.dot(n) * n;
            Vec3 s = first ? Vec3::Zero() : rot(h.s);
            s -= s.dot(n) * n; // remove round-off drift out of the tangent plane
            s += vt * g.dt;
            const double kt = p.kt_ratio * 1.5 * p.k_n * sqrt_xi;
            Vec3 ft = -kt * s;
            const double flim = p.mu * fn_abs;
            const double ft2 = ft.squaredNorm();
            if (ft2 > flim * flim) {
                const double scale = flim / std::sqrt(ft2);
                ft *= scale;
                s *= scale;
            }
            h.s = s;
            out.F += ft;
            out.tau_i = li.cross(ft);
            out.tau_j = -lj.cross(ft);
        }
        if constexpr (kRolling) {
            // 3.3 rolling and twisting: elastic-plastic spring-dashpot, Ai et al. 2011 (type
            // C), on the whole relative rotation (omega_i - omega_j) dt.
            const PairConstants pc = pair_constants(g.ri, g.rj, g.mi, g.mj);
            const double Rr = pc.roll_radius;
            const double kr = 2.25 * kn_sqrt_xi * p.mu_r * p.mu_r * Rr * Rr;
            const Vec3 wrel = g.wi - g.wj;
            Vec3 M = first ? Vec3::Zero() : rot(h.M);
            M -= kr * g.dt * wrel;
            const double mmax = p.mu_r * Rr * fn_abs;
            const double m2 = M.squaredNorm();
            Vec3 Mt = M;
            if (m2 >= mmax * mmax) {
                M *= (m2 > 0.0 ? mmax / std::sqrt(m2) : 0.0); // fully mobilised: no damping
                Mt = M;
            } else {
                Mt -= p.eta_r * 2.0 * std::sqrt(pc.roll_inertia * kr) * wrel;
            }
            h.M = M;
            out.tau_i += Mt;
            out.tau_j -= Mt;
        }
    }
    h.n = n;
    h.age += g.dt;
    return out;
}

/// Tangent normal stiffness dF_e/dxi at overlap xi.
inline double hertz_tangent_stiffness(double k_n, double xi) { return 1.5 * k_n * std::sqrt(xi); }
/// Elastic energy of a Hertz contact, (2/5) k_n xi^{5/2}.
inline double hertz_energy(double k_n, double xi) { return 0.4 * k_n * xi * xi * std::sqrt(xi); }

}  // namespace rubble
