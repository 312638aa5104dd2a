#include "engine/grains.hpp"

#include <cmath>
#include <sstream>
#include <stdexcept>
#include <unordered_map>

namespace rubble {

State random_cloud(const GrainSpec& spec, double cloud_radius, Rng& rng) {
    const std::size_t n = spec.count;
    if (n == 0) throw std::invalid_argument("particles: must be at least 1, got 0");
    if (!(spec.size_ratio >= 1.0)) {
        std::ostringstream m;
        m << "size_ratio: must be >= 1, got " << spec.size_ratio;
        throw std::invalid_argument(m.str());
    }
    std::vector<double> r(n);
    double sum3 = 0.0;
    for (auto& ri : r) {
        ri = rng.uniform(1.0, spec.size_ratio);
        sum3 += ri * ri * ri;
    }
    const double scale = std::cbrt(spec.filling_fraction / sum3);
    const double rho_g = spec.bulk_density / spec.filling_fraction;
    double rmax = 0.0;
    for (auto& ri : r) {
        ri *= scale;
        rmax = std::max(rmax, ri);
    }
    // Random sequential placement, overlap checks through a hash grid.
    const double h = 2.0 * rmax;
    auto cell_key = [&](const Vec3& p, int dx, int dy, int dz) {
        const long ix = long(std::floor(p.x() / h)) + dx, iy = long(std::floor(p.y() / h)) + dy,
                   iz = long(std::floor(p.z() / h)) + dz;
        return (std::uint64_t(ix + (1 << 20)) << 42) | (std::uint64_t(iy + (1 << 20)) << 21) |
               std::uint64_t(iz + (1 << 20));
    };
    std::unordered_map<std::uint64_t, std::vector<std::uint32_t>> grid; // lookup only
    State s;
    for (std::size_t i = 0; i < n; ++i) {
        const double ri = r[i];
        const double rc = cloud_radius - ri;
        if (rc <= 0) throw std::invalid_argument("cloud radius smaller than a grain");
        bool placed = false;
        for (int attempt = 0; attempt < 100000 && !placed; ++attempt) {
            Vec3 p(rng.uniform(-rc, rc), rng.uniform(-rc, rc), rng.uniform(-rc, rc));
            if (p.squaredNorm() > rc * rc) continue;
            bool ok = true;
            for (int dz = -1; dz <= 1 && ok; ++dz)
                for (int dy = -1; dy <= 1 && ok; ++dy)
                    for (int dx = -1; dx <= 1 && ok; ++dx) {
                        auto it = grid.find(cell_key(p, dx, dy, dz));
                        if (it == grid.end()) continue;
                        for (std::uint32_t j : it->second) {
                            const double c = ri + s.r[j];
                            if ((p - s.x[j]).squaredNorm() < c * c) {
                                ok = false;
                                break;
                            }
                        }
                    }
            if (!ok) continue;
            const double mass = 4.0 / 3.0 * M_PI * rho_g * ri * ri * ri;
            s.add(p, ri, mass, std::uint32_t(i));
            grid[cell_key(p, 0, 0, 0)].push_back(std::uint32_t(i));
            placed = true;
        }
        if (!placed) {
            std::ostringstream m;
            m << "cloud radius " << cloud_radius << " too small to place " << n
              << " grains without overlap";
            throw std::invalid_argument(m.str());
        }
    }
    return s;
}

}  // namespace rubble

namespace rubble {

State lattice_ball(const GrainSpec& spec, double gap, Rng& rng) {
    // Radii and masses exactly as random_cloud draws them.
    State drawn = random_cloud(spec, 1e6, rng);
    double rmax = 0.0;
    for (double r : drawn.r) rmax = std::max(rmax, r);
    const double d = 2.0 * rmax * (1.0 + gap);
    const double a = d * std::sqrt(2.0); // cubic cell edge
    const std::size_t n = drawn.size();
    const long half = long(std::cbrt(double(n) / 4.0)) + 2;
    std::vector<Vec3> sites;
    const double basis[4][3] = {{0, 0, 0}, {0.5, 0.5, 0}, {0.5, 0, 0.5}, {0, 0.5, 0.5}};
    for (long i = -half; i <= half; ++i)
        for (long j = -half; j <= half; ++j)
            for (long k = -half; k <= half; ++k)
                for (const auto& b : basis)
                    sites.emplace_back(a * (double(i) + b[0]), a * (double(j) + b[1]),
                                       a * (double(k) + b[2]));
    std::stable_sort(sites.begin(), sites.end(), [](const Vec3& p, const Vec3& q) {
        const double np = p.squaredNorm(), nq = q.squaredNorm();
        if (np != nq) return np < nq;
        if (p.x() != q.x()) return p.x() < q.x();
        if (p.y() != q.y()) return p.y() < q.y();
        return p.z() < q.z();
    });
    if (sites.size() < n) throw std::logic_error("lattice_ball: too few sites");
    Vec3 com = Vec3::Zero();
    double mtot = 0.0;
    for (std::size_t i = 0; i < n; ++i) {
        drawn.x[i] = sites[i];
        com += drawn.m[i] * sites[i];
        mtot += drawn.m[i];
    }
    com /= mtot;
    for (auto& x : drawn.x) x -= com;
    return drawn;
}

}  // namespace rubble
