#include "engine/timestep.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <stdexcept>

namespace rubble {

double hertz_max_overlap(double mstar, double k_n, double v) {
    return std::pow(5.0 * mstar * v * v / (4.0 * k_n), 0.4);
}

double hertz_duration(double mstar, double k_n, double v) {
    return 2.9433 * std::pow(5.0 * mstar / (4.0 * k_n), 0.4) * std::pow(v, -0.2);
}

namespace {
double explicit_limit(double omega, double zeta) {
    return 2.0 / omega * (std::sqrt(1.0 + zeta * zeta) - zeta);
}
} // namespace

double stable_time_step(const State& s, const ContactParams& p, double max_overlap) {
    // The smallest pair is the stiffest per unit mass.
    double rmin = std::numeric_limits<double>::infinity(), mmin = rmin;
    for (std::size_t i = 0; i < s.size(); ++i) {
        if (s.r[i] < rmin) {
            rmin = s.r[i];
            mmin = s.m[i];
        }
    }
    const double mstar = 0.5 * mmin;
    const double xi = max_overlap * rmin;
    const double kn = hertz_tangent_stiffness(p.k_n, xi);
    const double wn = std::sqrt(kn / mstar);
    double lim = explicit_limit(wn, p.gamma_n / (2.0 * std::sqrt(kn * mstar)));
    if (p.friction()) {
        // tangential: effective mass 1 / (2/m + 2 r^2/I) = m / 7 for two equal spheres
        const double kt = p.kt_ratio * kn;
        lim = std::min(lim, explicit_limit(std::sqrt(kt / (mmin / 7.0)), 0.0));
    }
    if (p.rolling()) {
        const double Rr = 0.5 * rmin;
        const double kr = 2.25 * p.k_n * std::sqrt(xi) * p.mu_r * p.mu_r * Rr * Rr;
        const double I = 0.4 * mmin * rmin * rmin;
        const double Ic = 1.4 * mmin * rmin * rmin;
        const double Cr = p.eta_r * 2.0 * std::sqrt(0.5 * Ic * kr);
        const double Irel = 0.5 * I; // relative rotation of two equal spheres
        const double wr = std::sqrt(kr / Irel);
        lim = std::min(lim, explicit_limit(wr, Cr / (2.0 * std::sqrt(kr * Irel))));
    }
    return lim;
}

double stiffness_for_overlap(double rbar, double fraction, double Pc, double phi, double Z) {
    const double f = 4.0 * M_PI * rbar * rbar * Pc / (phi * Z);
    const double xi = fraction * rbar;
    return f / (xi * std::sqrt(xi));
}

double restitution(double mstar, double k_n, double gamma_n, double v, bool clamp) {
    // Velocity Verlet on the separation, the velocity-dependent force taken at the
    // trapezoidal velocity (two fixed-point iterations): second order, 20000 steps per
    // contact, far finer than the engine's step. Returns the rebound speed over v.
    const double h = hertz_duration(mstar, k_n, v) / 20000.0;
    auto accel = [&](double sep, double rate) { // rate = d(sep)/dt = v_n
        if (sep >= 0.0) return 0.0;
        const double xi = -sep;
        double f = k_n * xi * std::sqrt(xi) - gamma_n * rate;
        if (clamp && f < 0.0) f = 0.0;
        return f / mstar;
    };
    double sep = 0.0, rate = -v;
    double a = accel(-1e-300, rate);
    for (long k = 0; k < 10000000 && (sep < 0.0 || k == 0); ++k) {
        sep += rate * h + 0.5 * a * h * h;
        double un = rate + a * h, an = a;
        for (int it = 0; it < 2; ++it) {
            an = accel(sep, un);
            un = rate + 0.5 * (a + an) * h;
        }
        rate = un;
        a = an;
    }
    return rate / v;
}

double dashpot_for_restitution(double mstar, double k_n, double v, double e, bool clamp) {
    if (!(e > 0.0 && e <= 1.0)) throw std::invalid_argument("restitution must be in (0, 1]");
    if (e == 1.0) return 0.0;
    double lo = 0.0, hi = 1.0;
    while (restitution(mstar, k_n, hi, v, clamp) > e) hi *= 2.0;
    for (int it = 0; it < 60; ++it) {
        const double mid = 0.5 * (lo + hi);
        (restitution(mstar, k_n, mid, v, clamp) > e ? lo : hi) = mid;
    }
    return 0.5 * (lo + hi);
}

}  // namespace rubble

namespace rubble {

PackingScales packing_scales(const State& s) {
    PackingScales sc{0.0, std::numeric_limits<double>::infinity(), 0.0, 0.0, 0.0};
    std::size_t n = 0;
    for (std::size_t i = 0; i < s.size(); ++i) {
        if (!s.active[i]) continue;
        sc.mean_radius += s.r[i];
        sc.mean_mass += s.m[i];
        sc.total_mass += s.m[i];
        if (s.r[i] < sc.min_radius) {
            sc.min_radius = s.r[i];
            sc.min_mass = s.m[i];
        }
        ++n;
    }
    if (n == 0) throw std::invalid_argument("packing_scales: no active particles");
    sc.mean_radius /= double(n);
    sc.mean_mass /= double(n);
    return sc;
}

double escape_speed(double G, double M, double R) { return std::sqrt(2.0 * G * M / R); }

double contact_time_step(const PackingScales& sc, double k_n, double v_ref,
                         double steps_per_contact) {
    return hertz_duration(0.5 * sc.min_mass, k_n, v_ref) / steps_per_contact;
}

}  // namespace rubble
