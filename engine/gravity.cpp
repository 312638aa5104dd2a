#include "engine/gravity.hpp"

#include <cmath>

namespace rubble {

namespace {
// Adds the pull of partners [b0, b1) on (xa, ya, za, ma). G (m_a m_b) / d^3: the product
// m_a m_b commutes exactly, so the force of b on a is bit for bit the negative of that of a
// on b. The simd reduction order is fixed by the binary, so the sum is the same on any
// number of threads.
void partner_sum(const double* __restrict px, const double* __restrict py,
                 const double* __restrict pz, const double* __restrict pm, std::size_t b0,
                 std::size_t b1, double xa, double ya, double za, double ma, double g, double& fx,
                 double& fy, double& fz) {
    double sx = 0.0, sy = 0.0, sz = 0.0;
#pragma omp simd reduction(+ : sx, sy, sz)
    for (std::size_t b = b0; b < b1; ++b) {
        const double dx = px[b] - xa, dy = py[b] - ya, dz = pz[b] - za;
        const double d2 = dx * dx + dy * dy + dz * dz;
        const double c = g * (ma * pm[b]) / (d2 * std::sqrt(d2));
        sx += c * dx;
        sy += c * dy;
        sz += c * dz;
    }
    fx += sx;
    fy += sy;
    fz += sz;
}
} // namespace

void DirectGravity::forces_on(const State& s, const std::vector<std::size_t>& targets,
                              std::vector<Vec3>& out) const {
    // Compact the active particles so the inner loop is branch-free and contiguous.
    const std::size_t n = s.size();
    std::vector<std::size_t> act, pos(n, n);
    act.reserve(n);
    for (std::size_t i = 0; i < n; ++i)
        if (s.active[i]) {
            pos[i] = act.size();
            act.push_back(i);
        }
    const std::size_t na = act.size();
    std::vector<double> px(na), py(na), pz(na), pm(na);
    for (std::size_t k = 0; k < na; ++k) {
        px[k] = s.x[act[k]].x();
        py[k] = s.x[act[k]].y();
        pz[k] = s.x[act[k]].z();
        pm[k] = s.m[act[k]];
    }
    out.assign(targets.size(), Vec3::Zero());
    const double g = G;
    const std::size_t nt = targets.size();
#pragma omp parallel for if(nt * na >= 1000000) schedule(static)
    for (std::size_t t = 0; t < nt; ++t) {
        const std::size_t a = pos[targets[t]];
        if (a == n) continue; // inactive target: no force
        double fx = 0, fy = 0, fz = 0;
        const double xa = px[a], ya = py[a], za = pz[a], ma = pm[a];
        partner_sum(px.data(), py.data(), pz.data(), pm.data(), 0, a, xa, ya, za, ma, g, fx, fy,
                    fz);
        partner_sum(px.data(), py.data(), pz.data(), pm.data(), a + 1, na, xa, ya, za, ma, g, fx,
                    fy, fz);
        out[t] = Vec3(fx, fy, fz);
    }
}

void DirectGravity::forces(const State& s, std::vector<Vec3>& force) {
    std::vector<std::size_t> all(s.size());
    for (std::size_t i = 0; i < all.size(); ++i) all[i] = i;
    forces_on(s, all, force);
}

double DirectGravity::potential(const State& s) const {
    const std::size_t n = s.size();
    std::vector<double> row(n, 0.0);
#pragma omp parallel for if(n >= 1000) schedule(dynamic, 16)
    for (std::size_t i = 0; i < n; ++i) {
        if (!s.active[i]) continue;
        double e = 0.0;
        for (std::size_t j = i + 1; j < n; ++j) {
            if (!s.active[j]) continue;
            e -= G * (s.m[i] * s.m[j]) / (s.x[i] - s.x[j]).norm();
        }
        row[i] = e;
    }
    double e = 0.0;
    for (double v : row) e += v; // fixed order
    return e;
}

}  // namespace rubble
