#include "engine/diagnostics.hpp"

#include <cmath>
#include <cstdio>

namespace rubble {

Energies energies(const Simulation& sim) {
    const State& s = sim.state;
    Energies e;
    for (std::size_t i = 0; i < s.size(); ++i) {
        if (!s.active[i]) continue;
        e.kinetic_translation += 0.5 * s.m[i] * s.v[i].squaredNorm();
        e.kinetic_spin += 0.5 * s.inertia(i) * s.w[i].squaredNorm();
        e.momentum += s.m[i] * s.v[i];
        e.angular_momentum += s.m[i] * s.x[i].cross(s.v[i]) + s.inertia(i) * s.w[i];
    }
    const NeighborList& nl = sim.neighbors;
    const ContactParams& p = sim.contact;
    for (std::size_t k = 0; k < nl.size(); ++k) {
        const std::uint32_t i = nl.pi[k], j = nl.pj[k];
        if (!s.active[i] || !s.active[j]) continue;
        const double xi = s.r[i] + s.r[j] - (s.x[i] - s.x[j]).norm();
        if (xi <= 0.0) continue;
        e.elastic += hertz_energy(p.k_n, xi);
        if (p.cohesion()) {
            const double sigma = p.sigma_yy[std::size_t(region_pair(s.region[i], s.region[j]))];
            e.cohesive -= pair_constants(s.r[i], s.r[j], s.m[i], s.m[j]).coh_area * sigma * xi;
        }
        const History h = nl.hist.get(k);
        const double kt = p.kt_ratio * hertz_tangent_stiffness(p.k_n, xi);
        e.spring += 0.5 * kt * h.s.squaredNorm();
        if (p.rolling()) {
            const double Rr = s.r[i] * s.r[j] / (s.r[i] + s.r[j]);
            const double kr = 2.25 * p.k_n * std::sqrt(xi) * p.mu_r * p.mu_r * Rr * Rr;
            if (kr > 0.0) e.spring += 0.5 * h.M.squaredNorm() / kr;
        }
    }
    if (sim.gravity) e.gravitational = sim.gravity->potential(s);
    return e;
}

void Hasher::add(const void* data, std::size_t n) {
    const auto* b = static_cast<const unsigned char*>(data);
    std::uint64_t h = m_h;
    for (std::size_t k = 0; k < n; ++k) {
        h ^= b[k];
        h *= 1099511628211ull;
    }
    m_h = h;
}

std::uint64_t state_digest(const Simulation& sim) {
    const State& s = sim.state;
    Hasher h;
    h.add_vector(s.x);
    h.add_vector(s.v);
    h.add_vector(s.w);
    h.add_vector(s.f);
    h.add_vector(s.tau);
    h.add_vector(s.r);
    h.add_vector(s.m);
    h.add_vector(s.region);
    h.add_vector(s.active);
    h.add_vector(s.id);
    for (const ContactRecord& c : sim.neighbors.contacts()) {
        h.add(&c.key, sizeof c.key);
        h.add(c.h.s.data(), 3 * sizeof(double));
        h.add(c.h.M.data(), 3 * sizeof(double));
        h.add(c.h.n.data(), 3 * sizeof(double));
        h.add(&c.h.age, sizeof c.h.age);
    }
    h.add(&sim.step_count, sizeof sim.step_count);
    h.add(&sim.time, sizeof sim.time);
    return h.value();
}

std::string hex_digest(std::uint64_t d) {
    char buf[17];
    std::snprintf(buf, sizeof buf, "%016llx", static_cast<unsigned long long>(d));
    return buf;
}

}  // namespace rubble
