// `rubble bench repose`: the angle of repose of a cohesionless heap of the scene's grains
// under uniform gravity, on a rough floor of fixed grains, as a direct measurement of the
// friction angle the contact law gives (docs/model.md 3.3 says 35 degrees "is to be measured").
//
// Nothing of the engine is changed: uniform gravity (and the lifted cylinder that forms the
// heap) enter through the Gravity interface, evaluated every step (impulse scheme, K = 1:
// plain velocity Verlet); the floor grains are ordinary grains of huge mass, put back to
// their places and to rest after every step.
#include "pipeline/cli/bench.hpp"

#include "engine/grains.hpp"
#include "engine/gravity.hpp"
#include "engine/random.hpp"
#include "engine/simulation.hpp"
#include "engine/timestep.hpp"
#include "pipeline/run/run.hpp"
#include "pipeline/scene/scene.hpp"
#include "pipeline/scene/setup.hpp"

#include <omp.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <ctime>
#include <fstream>
#include <limits>
#include <stdexcept>
#include <string>
#include <unordered_map>
#include <vector>

namespace rubble {

namespace {

constexpr double kPi = 3.14159265358979323846;
/// Floor grains are this many times heavier than their size says: a partner of infinite mass
/// as far as the contact law's pair constants (the rolling inertia) and the kicks go.
constexpr double kFloorMassFactor = 1e9;

struct ReposeOptions {
    std::string scene = "scenes/homogeneous_0.1.json";
    std::size_t particles = 4000;       ///< grains of the heap
    std::vector<double> mu;             ///< empty: the scene's
    std::vector<double> mu_r;           ///< empty: the scene's
    std::vector<std::string> frame;     ///< empty: the scene's contact.spring_frame
    std::vector<std::uint64_t> seeds{1};
    int threads = 1;
    double g = 0.5;                     ///< gravity [R (pi rho G)] (README: the heap's stresses as the aggregate's)
    double aspect = 1.0;                ///< settled column height over its diameter
    double column_radius = 0.0;         ///< 0: from N and the aspect
    double fill = 0.3;                  ///< filling fraction of the random column before it falls
    double fill_drag = 2.0;             ///< drag rate while the column settles in the cylinder
    double lift_speed = 0.05;           ///< of the cylinder [R sqrt(pi rho G)]; 0: removed at once
    double floor_radius = 4.0;          ///< [R]
    int sectors = 8;
    double window_lo = 0.2, window_hi = 0.8; ///< fit window, fractions of the heap height
    double rest = 1e-6;                 ///< at rest: mean kinetic energy a grain / (m g d) below this
    double max_fill = 10.0;             ///< longest settle in the cylinder [time]
    double max_settle = 40.0;           ///< longest settle after the cylinder is gone [time]
    std::string profile;                ///< CSV of the surface profiles ("" = none)
    bool single = false;                ///< instead: one grain dropped on the floor
};

/// Uniform gravity -g z on every active grain that is not a floor grain (Region::Core), and
/// the frictionless, undamped, zero-thickness wall of a vertical cylinder of radius
/// wall_radius about the z axis from wall_bottom up (Hertz k_n delta^{3/2} on each side and
/// at its lower edge), while wall_radius > 0.
class UniformGravity final : public Gravity {
public:
    UniformGravity(double g, double wall_k) : Gravity(0.0), m_g(g), m_k(wall_k) {}
    double wall_radius = 0.0;
    double wall_bottom = 0.0;
    double max_wall_overlap = 0.0; ///< largest delta / r seen

    static bool floor_grain(const State& s, std::size_t i) {
        return s.region[i] == std::uint8_t(Region::Core);
    }
    void forces(const State& s, std::vector<Vec3>& f) override {
        f.assign(s.size(), Vec3::Zero());
        for (std::size_t i = 0; i < s.size(); ++i) {
            if (!s.active[i] || floor_grain(s, i)) continue;
            f[i] = Vec3(0.0, 0.0, -s.m[i] * m_g);
            if (wall_radius <= 0.0) continue;
            const double rho = std::hypot(s.x[i].x(), s.x[i].y());
            if (rho <= 0.0) continue;
            const Vec3 out(s.x[i].x() / rho, s.x[i].y() / rho, 0.0);
            // the centre's distance from the wall, and the direction from the wall to it:
            // above the lower edge the wall's face (inside pushed in, outside out), below it
            // the edge itself (a circle at wall_bottom), so that a grain that passed under
            // the edge cannot come up into the wall
            Vec3 dir = rho < wall_radius ? Vec3(-out) : out;
            double dist = std::abs(rho - wall_radius);
            const double dz = s.x[i].z() - wall_bottom;
            if (dz < 0.0) {
                dist = std::hypot(rho - wall_radius, dz);
                if (dist <= 0.0) continue;
                dir = ((rho - wall_radius) * out + Vec3(0.0, 0.0, dz)) / dist;
            }
            const double d = s.r[i] - dist;
            if (d <= 0.0) continue;
            f[i] += m_k * d * std::sqrt(d) * dir;
            max_wall_overlap = std::max(max_wall_overlap, d / s.r[i]);
        }
    }
    double potential(const State& s) const override {
        double u = 0.0;
        for (std::size_t i = 0; i < s.size(); ++i)
            if (s.active[i] && !floor_grain(s, i)) u += s.m[i] * m_g * s.x[i].z();
        return u;
    }
    std::string name() const override { return "uniform"; }

private:
    double m_g, m_k;
};

/// Random sequential placement with a hash grid of cells of edge `cell`.
class Placer {
public:
    explicit Placer(double cell) : m_h(cell) {}
    /// Distance from p to the nearest surface of the placed spheres, capped at `cap`
    /// (at most the cell edge less the largest radius placed; negative when p is inside one).
    double clearance(const Vec3& p, double cap) const {
        double c = cap;
        for (int dz = -1; dz <= 1; ++dz)
            for (int dy = -1; dy <= 1; ++dy)
                for (int dx = -1; dx <= 1; ++dx) {
                    auto it = m_grid.find(key(p, dx, dy, dz));
                    if (it == m_grid.end()) continue;
                    for (std::size_t j : it->second)
                        c = std::min(c, (p - m_x[j]).norm() - m_r[j]);
                }
        return c;
    }
    bool fits(const Vec3& p, double r) const { return clearance(p, r + 1.0) >= r; }
    void add(const Vec3& p, double r) {
        m_grid[key(p, 0, 0, 0)].push_back(m_x.size());
        m_x.push_back(p);
        m_r.push_back(r);
    }
    const std::vector<Vec3>& x() const { return m_x; }
    const std::vector<double>& r() const { return m_r; }

private:
    std::uint64_t key(const Vec3& p, int dx, int dy, int dz) const {
        const long ix = long(std::floor(p.x() / m_h)) + dx, iy = long(std::floor(p.y() / m_h)) + dy,
                   iz = long(std::floor(p.z() / m_h)) + dz;
        return (std::uint64_t(ix + (1 << 20)) << 42) | (std::uint64_t(iy + (1 << 20)) << 21) |
               std::uint64_t(iz + (1 << 20));
    }
    double m_h;
    std::unordered_map<std::uint64_t, std::vector<std::size_t>> m_grid;
    std::vector<Vec3> m_x;
    std::vector<double> m_r;
};

/// The scene's grains: radii and grain density of random_cloud at the scene's N, the pool
/// the heap's and the floor's radii are drawn from (with replacement).
struct GrainPool {
    std::vector<double> r;
    double rho_g = 0.0;
    double rmin = 0.0, rmax = 0.0, rmean = 0.0;
    double mass(double radius) const { return 4.0 / 3.0 * kPi * rho_g * radius * radius * radius; }
    double draw(Rng& rng) const {
        return r[std::min(r.size() - 1, std::size_t(rng.uniform() * double(r.size())))];
    }
};

/// A rough floor: one layer of grains with centres on z = 0 in the disc of radius R, placed
/// at random (radii from the pool) until 20 000 attempts in a row fail, then every hole
/// through which a grain of the smallest radius could still pass (found on a grid of
/// spacing r_min / 8) filled with a grain as large as the hole allows (at least 0.9 r_min).
/// Returns the number of hole fillers.
std::size_t make_floor(const GrainPool& pool, double R, Rng& rng, Placer& pl) {
    int fails = 0;
    while (fails < 20000) {
        const double r = pool.draw(rng);
        const Vec3 p(rng.uniform(-R, R), rng.uniform(-R, R), 0.0);
        if (std::hypot(p.x(), p.y()) > R || !pl.fits(p, r)) {
            ++fails;
            continue;
        }
        pl.add(p, r);
        fails = 0;
    }
    const double h = pool.rmin / 8.0;
    std::size_t fillers = 0;
    for (double y = -R; y <= R; y += h)
        for (double x = -R; x <= R; x += h) {
            if (std::hypot(x, y) > R) continue;
            const Vec3 p(x, y, 0.0);
            const double c = pl.clearance(p, pool.rmax);
            if (c >= 0.9 * pool.rmin) {
                pl.add(p, std::min(c, pool.rmax));
                ++fillers;
            }
        }
    return fillers;
}

struct Setup {
    std::unique_ptr<Simulation> sim;
    UniformGravity* gravity = nullptr;
    std::vector<std::size_t> floor_slots;
    std::vector<Vec3> floor_x;
    std::vector<std::uint32_t> floor_id;
    std::size_t fillers = 0;
    double column_radius = 0.0, column_top = 0.0;
    double mean_mass = 0.0; ///< of the heap's grains
};

/// Kinetic energy (translation and spin) of the active heap grains.
double heap_kinetic(const State& s) {
    double k = 0.0;
    for (std::size_t i = 0; i < s.size(); ++i)
        if (s.active[i] && !UniformGravity::floor_grain(s, i))
            k += 0.5 * s.m[i] * s.v[i].squaredNorm() + 0.5 * s.inertia(i) * s.w[i].squaredNorm();
    return k;
}

struct ReposeCase {
    double mu, mu_r;
    std::string frame;
    std::uint64_t seed;
};

/// The contact law of the scene with the case's mu, mu_r and frame and no cohesion,
/// calibrated (k_n, gamma_n) and timed (dt) as a run of the scene would be, on the cloud of
/// the scene's grains.
struct Law {
    ContactParams p;
    double dt = 0.0;
    double stable = 0.0;
    Guards guards; ///< the scene's overlap guard
};

Law make_law(const Scene& sc, const State& cloud, const ReposeCase& c) {
    ContactSettings cs = contact_settings(sc);
    cs.mu = c.mu;
    cs.mu_r = c.mu_r;
    cs.turning_springs = c.frame == "turning";
    cs.sigma_yy = 0.0; // cohesionless heap
    Law l;
    l.p = calibrated_contact(cloud, cs);
    l.p.sigma_yy = {0.0, 0.0, 0.0};
    l.dt = calibrated_time_step(cloud, l.p, cs);
    l.guards.max_overlap = sc.time.max_overlap;
    l.stable = stable_time_step(cloud, l.p, l.guards.max_overlap);
    if (l.dt > l.stable)
        throw std::invalid_argument("bench repose: dt " + std::to_string(l.dt) +
                                    " above the stability limit " + std::to_string(l.stable));
    return l;
}

/// Builds floor and (unless `single`) the random column in its cylinder, sorted in
/// space-filling-curve order as setup_run sorts a run's grains.
Setup build(const ReposeOptions& o, const GrainPool& pool, const Law& law, std::uint64_t seed,
            bool single, double floor_radius) {
    Rng rng(seed * 7919 + 17);
    Placer fl(2.0 * pool.rmax);
    Setup su;
    su.fillers = make_floor(pool, floor_radius, rng, fl);
    State st;
    std::uint32_t id = 0;
    for (std::size_t k = 0; k < fl.x().size(); ++k)
        st.add(fl.x()[k], fl.r()[k], kFloorMassFactor * pool.mass(fl.r()[k]), id++, Region::Core);
    double mass = 0.0;
    if (single) {
        // one grain of the mean radius just above the floor's highest point under it
        const double r = pool.rmean;
        const Vec3 p(0.3 * r, 0.2 * r, 0.0);
        double top = 0.0;
        for (std::size_t k = 0; k < fl.x().size(); ++k) {
            const double d = std::hypot(fl.x()[k].x() - p.x(), fl.x()[k].y() - p.y());
            const double c = fl.r()[k] + r;
            if (d < c) top = std::max(top, std::sqrt(c * c - d * d));
        }
        st.add(Vec3(p.x(), p.y(), top + 0.01 * r), r, pool.mass(r), id++);
        mass = pool.mass(r);
        su.column_top = top + r;
    } else {
        std::vector<double> radii(o.particles);
        double vol = 0.0;
        for (double& r : radii) {
            r = pool.draw(rng);
            vol += 4.0 / 3.0 * kPi * r * r * r;
        }
        std::sort(radii.begin(), radii.end(), std::greater<>()); // large first: placement fills
        // settled column of bulk filling about 0.6, height aspect * diameter
        const double Rc = o.column_radius > 0.0
                              ? o.column_radius
                              : std::cbrt(vol / 0.6 / (2.0 * kPi * o.aspect));
        const double height = vol / (kPi * Rc * Rc * o.fill);
        const double z0 = pool.rmax; // above the floor's tops
        Placer cl(2.0 * pool.rmax);
        for (double r : radii) {
            bool placed = false;
            for (int a = 0; a < 1000000 && !placed; ++a) {
                const double rc = Rc - r;
                const Vec3 p(rng.uniform(-rc, rc), rng.uniform(-rc, rc),
                             rng.uniform(z0 + r, z0 + height - r));
                if (std::hypot(p.x(), p.y()) > rc || !cl.fits(p, r)) continue;
                cl.add(p, r);
                st.add(p, r, pool.mass(r), id++);
                mass += pool.mass(r);
                placed = true;
            }
            if (!placed)
                throw std::invalid_argument("bench repose: cannot place the column at filling " +
                                            std::to_string(o.fill) + " (lower --fill)");
        }
        su.column_radius = Rc;
        su.column_top = z0 + height;
        mass /= double(o.particles);
    }
    su.mean_mass = mass;
    st.reorder(spatial_order(st, 2.0 * pool.rmean));
    auto g = std::make_unique<UniformGravity>(o.g, law.p.k_n);
    su.gravity = g.get();
    su.sim = std::make_unique<Simulation>(std::move(st), law.p, std::move(g), law.dt, 0.0,
                                          law.guards);
    Simulation& sim = *su.sim;
    set_run_skin(sim, pool.rmean);
    sim.gravity_every = 1;
    sim.gravity_scheme = GravityScheme::Impulse;
    for (std::size_t i = 0; i < sim.state.size(); ++i)
        if (UniformGravity::floor_grain(sim.state, i)) {
            su.floor_slots.push_back(i);
            su.floor_x.push_back(sim.state.x[i]);
            su.floor_id.push_back(sim.state.id[i]);
        }
    return su;
}

/// The floor back in place and at rest; returns the largest distance it had moved in the step.
double hold_floor(Setup& su) {
    State& s = su.sim->state;
    double d = 0.0;
    for (std::size_t k = 0; k < su.floor_slots.size(); ++k) {
        const std::size_t i = su.floor_slots[k];
        d = std::max(d, (s.x[i] - su.floor_x[k]).norm());
        s.x[i] = su.floor_x[k];
        s.v[i].setZero();
        s.w[i].setZero();
    }
    return d;
}

/// Heap grains that fell below the floor (off its edge or through it) leave: their count.
std::size_t drop_lost(Setup& su, double zmin) {
    Simulation& sim = *su.sim;
    State& s = sim.state;
    std::size_t n = 0;
    for (std::size_t i = 0; i < s.size(); ++i)
        if (s.active[i] && !UniformGravity::floor_grain(s, i) && s.x[i].z() < zmin) {
            s.active[i] = 0;
            ++n;
        }
    if (n > 0) { // as end_hold removes escaping grains
        sim.rebuild_neighbors();
        sim.refresh_forces();
        sim.compute_gravity();
    }
    return n;
}

struct RunLog {
    double floor_drift = 0.0;     ///< largest floor displacement within one step
    double max_overlap = 0.0;     ///< largest contact overlap / min radius
    std::size_t lost = 0;
    std::uint64_t steps = 0;
    double fill_time = 0.0, lift_time = 0.0, settle_time = 0.0;
    double ke_ratio = 0.0;        ///< at the end
    double rest_overlap = 0.0;    ///< largest contact overlap / min radius at the end
    bool at_rest = false;
};

/// Advances until `until(t)` says stop; the floor held after every step, lost grains
/// dropped, progress every 2 time units. `wall(t)` sets the cylinder for the time a step
/// ends at.
template <class Until, class Wall>
void advance_phase(Setup& su, RunLog& log, const char* phase, double zmin, double ke_unit,
                   Until&& until, Wall&& wall) {
    Simulation& sim = *su.sim;
    const std::uint64_t check = std::max<std::uint64_t>(1, std::uint64_t(0.05 / sim.dt));
    double next_print = sim.time + 2.0;
    for (;;) {
        wall(sim.time + sim.dt);
        sim.step();
        ++log.steps;
        log.floor_drift = std::max(log.floor_drift, hold_floor(su));
        log.max_overlap = std::max(log.max_overlap, sim.stats.max_overlap);
        if (sim.step_count % check) continue;
        log.lost += drop_lost(su, zmin);
        log.ke_ratio = heap_kinetic(sim.state) / ke_unit;
        if (sim.time >= next_print) {
            std::printf("    %-7s t %7.2f  ke/(N m g d) %9.3e  contacts %6zu  max overlap %.4f  "
                        "wall %s\n",
                        phase, sim.time, log.ke_ratio, sim.stats.contacts, sim.stats.max_overlap,
                        su.gravity->wall_radius > 0.0
                            ? ("bottom " + std::to_string(su.gravity->wall_bottom)).c_str()
                            : "gone");
            std::fflush(stdout);
            next_print += 2.0;
        }
        if (until(sim.time, log.ke_ratio)) break;
    }
}

/// Least-squares slope of h against r.
struct LineFit {
    double slope = std::numeric_limits<double>::quiet_NaN();
    std::size_t n = 0;
};
LineFit fit_line(const std::vector<std::pair<double, double>>& pts) {
    LineFit f;
    f.n = pts.size();
    if (pts.size() < 3) return f;
    double sr = 0, sh = 0, srr = 0, srh = 0;
    for (const auto& [r, h] : pts) {
        sr += r;
        sh += h;
        srr += r * r;
        srh += r * h;
    }
    const double n = double(pts.size());
    const double den = n * srr - sr * sr;
    if (den > 0) f.slope = (n * srh - sr * sh) / den;
    return f;
}
double angle_of(double slope) { return std::atan(-slope) * 180.0 / kPi; }

struct SurfaceFit {
    std::vector<double> sector_angle; ///< NaN where fewer than 3 bins in the window
    double mean = 0.0, se = 0.0, pooled = 0.0;
    double height = 0.0;              ///< apex: the highest grain top above z = 0
    double toe = 0.0;                 ///< largest radius with a surface above the window's foot
    std::size_t bins = 0;             ///< bins in the window, all sectors
    int good = 0;                     ///< sectors with a fit
    Vec3 offset = Vec3::Zero();       ///< heap's centre of mass off the axis (x, y)
};

/// The surface h(r) of each sector (the highest grain top, z + r, per radial bin one mean
/// diameter wide, about the z axis), fitted by least squares over the bins whose height lies
/// in [lo, hi] of the apex's, between the last bin above the window and the first below it;
/// angle = atan(-dh/dr).
SurfaceFit fit_surface(const State& s, const ReposeOptions& o, double bin, std::FILE* csv,
                       const ReposeCase& c) {
    const int ns = std::max(1, o.sectors);
    double rmax = 0.0;
    double m = 0.0;
    SurfaceFit out;
    for (std::size_t i = 0; i < s.size(); ++i)
        if (s.active[i] && !UniformGravity::floor_grain(s, i)) {
            rmax = std::max(rmax, std::hypot(s.x[i].x(), s.x[i].y()));
            out.offset += s.m[i] * s.x[i];
            m += s.m[i];
        }
    out.offset /= m;
    out.offset.z() = 0.0;
    const std::size_t nb = std::size_t(rmax / bin) + 1;
    const double none = -std::numeric_limits<double>::infinity();
    std::vector<std::vector<double>> h(std::size_t(ns), std::vector<double>(nb, none));
    for (std::size_t i = 0; i < s.size(); ++i) {
        if (!s.active[i] || UniformGravity::floor_grain(s, i)) continue;
        const double rho = std::hypot(s.x[i].x(), s.x[i].y());
        double phi = std::atan2(s.x[i].y(), s.x[i].x());
        if (phi < 0) phi += 2.0 * kPi;
        const std::size_t k = std::min(std::size_t(ns - 1), std::size_t(phi / (2.0 * kPi) * ns));
        const std::size_t b = std::min(nb - 1, std::size_t(rho / bin));
        h[k][b] = std::max(h[k][b], s.x[i].z() + s.r[i]);
    }
    for (const auto& hs : h)
        for (double v : hs) out.height = std::max(out.height, v);
    const double lo = o.window_lo * out.height, hi = o.window_hi * out.height;
    std::vector<std::pair<double, double>> all;
    std::vector<double> good;
    for (int k = 0; k < ns; ++k) {
        // the slope: from outside the last bin above the window (the top) out to the first
        // bin below it (the toe); bins without grains are left out
        const std::vector<double>& hk = h[std::size_t(k)];
        std::size_t first = 0;
        for (std::size_t b = 0; b < nb; ++b)
            if (hk[b] > hi) first = b + 1;
        std::size_t last = first;
        while (last < nb && !(hk[last] > none && hk[last] < lo)) ++last;
        std::vector<std::pair<double, double>> pts;
        for (std::size_t b = 0; b < nb; ++b) {
            const double v = hk[b];
            const bool in = b >= first && b < last && v >= lo && v <= hi;
            if (in) pts.emplace_back((double(b) + 0.5) * bin, v);
            if (v >= lo) out.toe = std::max(out.toe, (double(b) + 1.0) * bin);
            if (csv && v > none)
                std::fprintf(csv, "%g,%g,%s,%llu,%d,%.6f,%.6f,%d\n", c.mu, c.mu_r, c.frame.c_str(),
                             static_cast<unsigned long long>(c.seed), k, (double(b) + 0.5) * bin, v,
                             in ? 1 : 0);
        }
        all.insert(all.end(), pts.begin(), pts.end());
        const LineFit f = fit_line(pts);
        const double a = std::isfinite(f.slope) ? angle_of(f.slope)
                                                : std::numeric_limits<double>::quiet_NaN();
        out.sector_angle.push_back(a);
        if (std::isfinite(a)) good.push_back(a);
    }
    out.bins = all.size();
    out.good = int(good.size());
    const LineFit pf = fit_line(all);
    out.pooled = std::isfinite(pf.slope) ? angle_of(pf.slope) : std::numeric_limits<double>::quiet_NaN();
    if (!good.empty()) {
        for (double a : good) out.mean += a;
        out.mean /= double(good.size());
        double var = 0.0;
        for (double a : good) var += (a - out.mean) * (a - out.mean);
        out.se = good.size() > 1 ? std::sqrt(var / double(good.size() - 1) / double(good.size()))
                                 : std::numeric_limits<double>::quiet_NaN();
    } else {
        out.mean = out.se = std::numeric_limits<double>::quiet_NaN();
    }
    return out;
}

/// One grain of the mean radius dropped 1 % of its radius above the floor: it must come to
/// rest in its pocket and stay there.
int single_grain(const ReposeOptions& o, const GrainPool& pool, const Law& law, const ReposeCase& c) {
    Setup su = build(o, pool, law, c.seed, true, 10.0 * pool.rmax);
    Simulation& sim = *su.sim;
    std::size_t g = 0;
    for (std::size_t i = 0; i < sim.state.size(); ++i)
        if (!UniformGravity::floor_grain(sim.state, i)) g = i;
    RunLog log;
    const double unit = su.mean_mass * o.g * 2.0 * pool.rmean;
    std::printf("single grain (r %.4f) dropped onto a floor of %zu grains: mu %g, mu_r %g, %s\n",
                sim.state.r[g], su.floor_slots.size(), c.mu, c.mu_r, c.frame.c_str());
    std::printf("%8s %14s %14s %14s %12s\n", "t", "ke/(m g d)", "|dx_h|/r", "z/r", "overlap");
    Vec3 x1 = Vec3::Zero();
    double drift = 0.0;
    for (double tend : {0.5, 1.0, 2.0, 4.0, 8.0}) {
        advance_phase(su, log, "single", -1.0, unit,
                      [&](double t, double) { return t >= tend - 0.5 * sim.dt; },
                      [](double) {});
        const Vec3 x = sim.state.x[g];
        if (tend == 2.0) x1 = x;
        if (tend > 2.0) drift = (x - x1).norm() / sim.state.r[g];
        std::printf("%8.2f %14.3e %14.3e %14.6f %12.3e\n", sim.time,
                    heap_kinetic(sim.state) / unit,
                    std::hypot(x.x() - 0.3 * pool.rmean, x.y() - 0.2 * pool.rmean) / sim.state.r[g],
                    x.z() / sim.state.r[g], sim.stats.max_overlap);
    }
    std::printf("drift from t = 2 to 8: %.3e radii; floor moved at most %.3e radii within a step "
                "(put back after each)\n",
                drift, log.floor_drift / pool.rmean);
    return 0;
}

int bench_repose(const ReposeOptions& o) {
    if (o.particles < 10) throw std::invalid_argument("bench repose: --particles must be >= 10");
    if (!(o.window_lo >= 0.0 && o.window_lo < o.window_hi && o.window_hi <= 1.0))
        throw std::invalid_argument("bench repose: --window needs 0 <= lo < hi <= 1");
    omp_set_num_threads(o.threads);
    const Scene sc = load_scene(o.scene);
    // the scene's grains, drawn as a run draws them
    const State cloud = scene_cloud(sc);
    GrainPool pool;
    pool.r = cloud.r;
    pool.rho_g = cloud.m[0] / (4.0 / 3.0 * kPi * std::pow(cloud.r[0], 3));
    pool.rmin = *std::min_element(cloud.r.begin(), cloud.r.end());
    pool.rmax = *std::max_element(cloud.r.begin(), cloud.r.end());
    for (double r : cloud.r) pool.rmean += r;
    pool.rmean /= double(cloud.r.size());

    std::vector<ReposeCase> cases;
    const std::vector<double> mus = o.mu.empty() ? std::vector<double>{sc.contact.mu} : o.mu;
    const std::vector<double> murs = o.mu_r.empty() ? std::vector<double>{sc.contact.mu_r} : o.mu_r;
    const std::vector<std::string> frames =
        o.frame.empty() ? std::vector<std::string>{sc.contact.spring_frame} : o.frame;
    for (double mu : mus)
        for (double mur : murs)
            for (const std::string& fr : frames)
                for (std::uint64_t seed : o.seeds) {
                    if (fr != "turning" && fr != "lab")
                        throw std::invalid_argument("bench repose: --spring-frame is turning or lab, got " + fr);
                    cases.push_back({mu, mur, fr, seed});
                }
    const Law law0 = make_law(sc, cloud, cases.front());
    std::printf("bench repose: %s grains (N = %d drawn as a run draws them: r %.4f-%.4f, mean "
                "%.4f, grain density %.4f), uniform gravity g = %.4g, no cohesion; contact law "
                "of the scene (%s) with mu, mu_r, frame per case: k_n %.5g, gamma_n %.5g, "
                "kt_ratio %.4g, eta_r %.3g, limit basis %s; dt %.4g (stable limit %.4g), "
                "%d thread(s)\n",
                o.single ? "one grain of the" : "heap of the scene's", sc.particles, pool.rmin,
                pool.rmax, pool.rmean, pool.rho_g, o.g, o.scene.c_str(), law0.p.k_n,
                law0.p.gamma_n, law0.p.kt_ratio, law0.p.eta_r, sc.contact.limit_basis.c_str(),
                law0.dt, law0.stable, o.threads);
    if (o.single) {
        for (const ReposeCase& c : cases) single_grain(o, pool, make_law(sc, cloud, c), c);
        return 0;
    }
    std::FILE* csv = nullptr;
    if (!o.profile.empty()) {
        csv = std::fopen(o.profile.c_str(), "w");
        if (!csv) throw std::runtime_error("bench repose: cannot write " + o.profile);
        std::fprintf(csv, "mu,mu_r,frame,seed,sector,r,h,in_window\n");
    }
    struct Row {
        ReposeCase c;
        SurfaceFit fit;
        RunLog log;
        double wall_s, cpu_s;
        std::size_t n_floor;
    };
    std::vector<Row> rows;
    for (const ReposeCase& c : cases) {
        const auto t0 = std::chrono::steady_clock::now();
        const double c0 = process_cpu_seconds();
        const Law law = make_law(sc, cloud, c);
        Setup su = build(o, pool, law, c.seed, false, o.floor_radius);
        Simulation& sim = *su.sim;
        const double unit = double(o.particles) * su.mean_mass * o.g * 2.0 * pool.rmean;
        const double zmin = -2.0 * pool.rmax;
        std::printf("case mu %g, mu_r %g, %s, seed %llu: %zu floor grains (%zu hole fillers) in "
                    "radius %.3g; column radius %.4f, random fill to z = %.4f (filling %.2f)\n",
                    c.mu, c.mu_r, c.frame.c_str(), static_cast<unsigned long long>(c.seed),
                    su.floor_slots.size(), su.fillers, o.floor_radius, su.column_radius,
                    su.column_top, o.fill);
        std::fflush(stdout);
        RunLog log;
        UniformGravity& gr = *su.gravity;
        gr.wall_radius = su.column_radius;
        gr.wall_bottom = 0.0;
        // 1. the column settles in the cylinder (with drag: impacts gentle enough for the
        //    overlap guard)
        sim.prep.drag = o.fill_drag;
        advance_phase(su, log, "fill", zmin, unit,
                      [&](double t, double ke) { return (t >= 1.0 && ke < 1e-4) || t >= o.max_fill; },
                      [](double) {});
        sim.prep.drag = 0.0;
        sim.forces_valid = false; // the step's forces without the drag
        log.fill_time = sim.time;
        // the settled column's top
        double top = 0.0;
        for (std::size_t i = 0; i < sim.state.size(); ++i)
            if (sim.state.active[i] && !UniformGravity::floor_grain(sim.state, i))
                top = std::max(top, sim.state.x[i].z() + sim.state.r[i]);
        // 2. the cylinder is lifted (or removed at once)
        const double t_lift = sim.time;
        if (o.lift_speed > 0.0) {
            const double end = top + 2.0 * pool.rmax;
            // ends once the edge is above every grain (or at `end`)
            advance_phase(su, log, "lift", zmin, unit,
                          [&](double, double) {
                              double h = 0.0;
                              for (std::size_t i = 0; i < sim.state.size(); ++i)
                                  if (sim.state.active[i] && !UniformGravity::floor_grain(sim.state, i))
                                      h = std::max(h, sim.state.x[i].z() + sim.state.r[i]);
                              return gr.wall_radius <= 0.0 || gr.wall_bottom > h;
                          },
                          [&](double t) {
                              gr.wall_bottom = o.lift_speed * (t - t_lift);
                              if (gr.wall_bottom > end) gr.wall_radius = 0.0;
                          });
        }
        gr.wall_radius = 0.0;
        log.lift_time = sim.time - t_lift;
        // 3. the heap comes to rest
        const double t_free = sim.time;
        advance_phase(su, log, "settle", zmin, unit,
                      [&](double t, double ke) {
                          return (t - t_free >= 1.0 && ke < o.rest) || t - t_free >= o.max_settle;
                      },
                      [](double) {});
        log.settle_time = sim.time - t_free;
        log.at_rest = log.ke_ratio < o.rest;
        log.rest_overlap = sim.stats.max_overlap;
        // the floor must still be where it was, in the same slots (no reordering)
        for (std::size_t k = 0; k < su.floor_slots.size(); ++k) {
            const std::size_t i = su.floor_slots[k];
            if (sim.state.id[i] != su.floor_id[k] || !UniformGravity::floor_grain(sim.state, i) ||
                sim.state.x[i] != su.floor_x[k])
                throw std::runtime_error("bench repose: the floor moved or was reordered");
        }
        Row row{c, fit_surface(sim.state, o, 2.0 * pool.rmean, csv, c), log,
                std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count(),
                process_cpu_seconds() - c0, su.floor_slots.size()};
        std::printf("  -> angle %.2f +- %.2f deg (%d sectors: ", row.fit.mean, row.fit.se,
                    row.fit.good);
        for (double a : row.fit.sector_angle) std::printf("%.1f ", a);
        std::printf("), pooled %.2f; heap height %.3f, toe %.3f, centre off axis %.3f; fill "
                    "%.1f, lift %.1f, settle %.1f time units (%s, ke ratio %.2e); max overlap "
                    "%.4f (at rest %.4f), wall %.4f; %zu lost; %llu steps, %.0f s\n",
                    row.fit.pooled, row.fit.height, row.fit.toe, row.fit.offset.norm(),
                    log.fill_time, log.lift_time, log.settle_time,
                    log.at_rest ? "at rest" : "NOT at rest", log.ke_ratio, log.max_overlap,
                    log.rest_overlap, gr.max_wall_overlap, log.lost, static_cast<unsigned long long>(log.steps),
                    row.wall_s);
        std::fflush(stdout);
        rows.push_back(row);
    }
    if (csv) std::fclose(csv);
    std::printf("\n%5s %5s %8s %6s %5s %8s %6s %8s %7s %7s %6s %5s %9s %8s %8s\n", "mu", "mu_r",
                "frame", "N", "seed", "angle", "se", "pooled", "height", "toe", "rest", "lost",
                "overlap", "wall_s", "cpu_s");
    for (const Row& r : rows)
        std::printf("%5g %5g %8s %6zu %5llu %8.2f %6.2f %8.2f %7.3f %7.3f %6s %5zu %9.4f %8.0f "
                    "%8.0f\n",
                    r.c.mu, r.c.mu_r, r.c.frame.c_str(), o.particles,
                    static_cast<unsigned long long>(r.c.seed), r.fit.mean, r.fit.se, r.fit.pooled,
                    r.fit.height, r.fit.toe, r.log.at_rest ? "yes" : "no", r.log.lost,
                    r.log.max_overlap, r.wall_s, r.cpu_s);
    std::printf("angle: mean over %d azimuthal sectors of atan(-dh/dr), h(r) the highest grain "
                "top per radial bin of one mean diameter, fitted where h is %.2f-%.2f of the "
                "heap height; se: standard error over the sectors; pooled: one fit to every "
                "sector's bins; rest: mean kinetic energy a grain below %.1e m g d; overlap: "
                "largest xi / min(r_i, r_j) of the run; lift speed %g (0: cylinder removed at "
                "once)\n",
                o.sectors, o.window_lo, o.window_hi, o.rest, o.lift_speed);
    return 0;
}

} // namespace

void register_repose_bench(CLI::App* bench,
                           const std::function<void(const CLI::App*, std::function<int()>)>& bind) {
    static ReposeOptions o;
    auto* r = bench->add_subcommand(
        "repose", "angle of repose of a cohesionless heap under uniform gravity (friction angle)");
    r->add_option("--scene", o.scene, "scene whose grains and contact law the heap takes")
        ->capture_default_str();
    r->add_option("--particles", o.particles, "grains of the heap")->capture_default_str();
    r->add_option("--mu", o.mu, "sliding friction (default: the scene's; several: one case each)");
    r->add_option("--mu-r", o.mu_r, "rolling friction (default: the scene's; several: one case each)");
    r->add_option("--spring-frame", o.frame, "turning or lab (default: the scene's; several: one case each)");
    r->add_option("--seed", o.seeds, "seeds of floor and column (several: one case each)")
        ->capture_default_str();
    r->add_option("--threads", o.threads, "OpenMP threads")->capture_default_str()->check(CLI::Range(1, 1024));
    r->add_option("--g", o.g, "uniform gravity")->capture_default_str()->check(CLI::PositiveNumber);
    r->add_option("--aspect", o.aspect, "settled column height over its diameter (sets the column radius)")
        ->capture_default_str()->check(CLI::PositiveNumber);
    r->add_option("--column-radius", o.column_radius, "column radius (0: from --aspect)")->capture_default_str();
    r->add_option("--fill", o.fill, "filling fraction of the random column")->capture_default_str()
        ->check(CLI::Range(0.01, 0.35));
    r->add_option("--fill-drag", o.fill_drag, "drag rate while the column settles in the cylinder")
        ->capture_default_str();
    r->add_option("--lift-speed", o.lift_speed, "speed of the cylinder (0: removed at once)")
        ->capture_default_str();
    r->add_option("--floor-radius", o.floor_radius, "radius of the floor")->capture_default_str()
        ->check(CLI::PositiveNumber);
    r->add_option("--sectors", o.sectors, "azimuthal sectors")->capture_default_str()->check(CLI::Range(1, 360));
    r->add_option("--window-lo", o.window_lo, "fit window, lower end (fraction of the heap height)")
        ->capture_default_str();
    r->add_option("--window-hi", o.window_hi, "fit window, upper end (fraction of the heap height)")
        ->capture_default_str();
    r->add_option("--rest", o.rest, "at rest: mean kinetic energy a grain over m g d below this")
        ->capture_default_str();
    r->add_option("--max-fill", o.max_fill, "longest settle in the cylinder")->capture_default_str();
    r->add_option("--max-settle", o.max_settle, "longest settle after the cylinder")->capture_default_str();
    r->add_option("--profile", o.profile, "CSV of the surface profiles");
    r->add_flag("--single", o.single, "instead: one grain dropped on the floor (sanity check)");
    bind(r, [] { return bench_repose(o); });
}

} // namespace rubble
