#pragma once
/// The soft-sphere contact law of docs/model.md section 3, as one pure function of the
/// pair geometry, the parameters and the pair's history.

#include "engine/state.hpp"

#include <algorithm>
#include <array>
#include <cmath>
#include <cstddef>

namespace rubble {

/// Index of the cohesive strength of a contact: the sum of the two region labels
/// (0 shell-shell, 1 interface, 2 core-core).
inline int region_pair(std::uint8_t a, std::uint8_t b) { return int(a) + int(b); }

/// The grains' contact material before calibration: the one home of these constants'
/// defaults (docs/model.md section 3 and 3.5). The scene's `contact` section is one
/// (ContactSpec), calibration reads it (engine/calibration.hpp: stiffness from `overlap`,
/// dashpot from `restitution`), and ContactParams takes the rest as they are.
struct ContactMaterial {
    double overlap = 0.002;      ///< typical central overlap over the mean radius (sets k_n)
    double restitution = 0.5;    ///< at the surface escape speed, mean pair (sets gamma_n)
    double mu = 0.5;             ///< sliding friction coefficient
    double mu_r = 0.8;           ///< rolling friction coefficient (0 switches rolling off)
    double eta_r = 0.3;          ///< rolling damping ratio
    double kt_ratio = 2.0 / 7.0; ///< k_t over the tangent normal stiffness dF_e/dxi = 1.5 k_n sqrt(xi)

    bool operator==(const ContactMaterial&) const = default; ///< every member equal
};

/// Parameters of the contact law (docs/model.md section 3).
struct ContactParams {
    double k_n = 0.0;        ///< Hertz stiffness k_n [force / length^{3/2}]
    double gamma_n = 0.0;    ///< linear normal dashpot gamma_n [force / velocity]
    double kt_ratio = ContactMaterial{}.kt_ratio; ///< ContactMaterial::kt_ratio
    double mu = ContactMaterial{}.mu;             ///< ContactMaterial::mu
    double mu_r = ContactMaterial{}.mu_r;         ///< ContactMaterial::mu_r (0 switches rolling off)
    double eta_r = ContactMaterial{}.eta_r;       ///< ContactMaterial::eta_r
    std::array<double, 3> sigma_yy{0.0, 0.0, 0.0}; ///< contact tensile strength by region_pair [stress]
    /// When true the elastic plus dashpot part of the normal force is never attractive
    /// (the dashpot cannot pull a separating pair together); cohesion is added after.
    bool clamp_normal = true;
    /// The springs' frame (model.md 3.2, scene key contact.spring_frame): true ("turning") turns
    /// s and M about the current normal by the pair's mean spin about it after the tilt, so
    /// that a spring stays attached to both grains; false ("lab") carries them by the tilt
    /// alone, so that a spring in a rigidly spinning body stays fixed in space.
    bool turning_springs = true;
    /// The force that sets both limits, mu F_n and mu_r R_r F_n (model.md 3.2, scene key
    /// contact.limit_basis): false ("net") F_n = |f_n|, cohesion included; true ("repulsive")
    /// F_n = max(f_e + f_d, 0), the compressive part without cohesion.
    bool repulsive_limit = false;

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

/// The twirl (model.md 3.2): the rotation about the current normal n by the pair's mean spin
/// about it, theta = 0.5 (omega_i + omega_j) . n dt, as a series without a division: cos =
/// 1 - theta^2 / 2 and sin = theta (1 - theta^2 / 6). It turns by theta + O(theta^5) and
/// scales a vector by 1 - theta^4 / 24 + O(theta^6): never longer (the twirl cannot pump
/// energy into a spring) and at the study's theta (spin 1.3, dt 1.3e-4: 1.7e-4) shorter by
/// 4e-17 a step, below round-off. Only IEEE-exact operations, written once for the reference
/// and the vector kernel (the same bits).
struct Twirl {
    double cs; ///< cos of the turn
    double sn; ///< sin of the turn
    double oc; ///< 1 - cos, for the part along n
};
/// The twirl of angle theta.
[[gnu::always_inline]] inline Twirl twirl_of(double theta) {
    const double t2 = theta * theta;
    const double h = 0.5 * t2;
    return {1.0 - h, theta - theta * (t2 * (1.0 / 6.0)), h};
}
/// The factor of the twirl's angle: 0.5 dt, or 0 for springs in the lab frame (the twirl is
/// then the identity). Outside the vector loop: a select in it would stop GCC vectorising
/// the loop ("control flow in loop").
inline double twirl_factor(bool turning, double dt) { return turning ? 0.5 * dt : 0.0; }
/// The twirl's angle, theta = q (w_i + w_j) . n with q = twirl_factor(); w = w_i + w_j.
[[gnu::always_inline]] inline double twirl_angle(double q, double wx, double wy, double wz,
                                                 double nx, double ny, double nz) {
    return q * ((wx * nx + wy * ny) + wz * nz);
}
/// Turns (x, y, z) about the unit vector n by tw (Rodrigues: cos x + sin n x x + (1 - cos)
/// (n . x) n), in place.
[[gnu::always_inline]] inline void twirl(const Twirl& tw, double nx, double ny, double nz,
                                         double& x, double& y, double& z) {
    const double q = tw.oc * ((nx * x + ny * y) + nz * z);
    const double cx = ny * z - nz * y, cy = nz * x - nx * z, cz = nx * y - ny * x;
    const double ox = (tw.cs * x + tw.sn * cx) + q * nx;
    const double oy = (tw.cs * y + tw.sn * cy) + q * ny;
    const double oz = (tw.cs * z + tw.sn * cz) + q * nz;
    x = ox;
    y = oy;
    z = oz;
}
/// twirl() without its part along n, for a spring that is put back into the tangent plane
/// right after (s): the same vector once projected, three products and a sum fewer.
[[gnu::always_inline]] inline void twirl_tangent(const Twirl& tw, double nx, double ny, double nz,
                                                 double& x, double& y, double& z) {
    const double cx = ny * z - nz * y, cy = nz * x - nx * z, cz = nx * y - ny * x;
    const double ox = tw.cs * x + tw.sn * cx;
    const double oy = tw.cs * y + tw.sn * cy;
    const double oz = tw.cs * z + tw.sn * cz;
    x = ox;
    y = oy;
    z = oz;
}
/// twirl_tangent() on a Vec3.
inline Vec3 twirled_tangent(const Twirl& tw, const Vec3& n, Vec3 v) {
    twirl_tangent(tw, n.x(), n.y(), n.z(), v.x(), v.y(), v.z());
    return v;
}
/// twirl() on a Vec3.
inline Vec3 twirled(const Twirl& tw, const Vec3& n, Vec3 v) {
    twirl(tw, n.x(), n.y(), n.z(), v.x(), v.y(), v.z());
    return v;
}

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
    const double fn_rep = std::max(0.0, fn); // max(f_e + f_d, 0), as (0 < fn) ? fn : 0
    if constexpr (kCohesion) {
        // constant attraction while overlapping: 2 pi r_i^2 r_j^2 / (r_i^2 + r_j^2) sigma_yy
        fn -= pair_constants(g.ri, g.rj, g.mi, g.mj).coh_area * g.sigma_yy;
    }
    out.fn = fn;
    out.F = fn * n;
    out.tau_i.setZero();
    out.tau_j.setZero();
    if constexpr (kFriction || kRolling) {
        // F_n of the limits (model.md 3.2): the net normal force, or its repulsive part
        const double fn_lim = p.repulsive_limit ? fn_rep : std::abs(fn);
        const bool first = h.n.squaredNorm() == 0.0;
        // the springs are carried with the pair: the tilt (the minimal rotation from the
        // last normal to this one), then the twirl about this one
        const NormalRotation rot(h.n, n);
        const Vec3 wsum = g.wi + g.wj;
        const Twirl tw = twirl_of(twirl_angle(twirl_factor(p.turning_springs, g.dt), wsum.x(),
                                                   wsum.y(), wsum.z(), n.x(), n.y(), n.z()));
        const double kn_sqrt_xi = p.k_n * sqrt_xi;

        if constexpr (kFriction) {
            // 3.2 tangential spring at the contact point, local Coulomb limit.
            const double ai = g.ri - 0.5 * g.xi, aj = g.rj - 0.5 * g.xi;
            const Vec3 li = -ai * n;
            const Vec3 lj = aj * n;
            const Vec3 vc = vrel + g.wi.cross(li) - g.wj.cross(lj);
            const Vec3 vt = vc - vc.dot(n) * n;
            Vec3 s = first ? Vec3::Zero() : twirled_tangent(tw, n, rot(h.s));
            s -= s.dot(n) * n; // remove round-off drift out of the tangent plane
            s += vt * g.dt;
            const double kt = p.kt_ratio * 1.5 * p.k_n * sqrt_xi;
            Vec3 ft = -kt * s;
            const double flim = p.mu * fn_lim;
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
            Vec3 M = first ? Vec3::Zero() : twirled(tw, n, rot(h.M));
            M -= kr * g.dt * wrel;
            const double mmax = p.mu_r * Rr * fn_lim;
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
