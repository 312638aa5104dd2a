#include "engine/measure.hpp"

#include <Eigen/Eigenvalues>

#include <algorithm>
#include <cmath>
#include <numeric>
#include <sstream>
#include <stdexcept>

namespace rubble {

namespace {

/// Union-find over slots with path halving; the final numbering does not depend on the
/// order of the unions.
struct DisjointSets {
    std::vector<std::uint32_t> parent;
    explicit DisjointSets(std::size_t n) : parent(n) {
        std::iota(parent.begin(), parent.end(), std::uint32_t(0));
    }
    std::uint32_t find(std::uint32_t a) {
        while (parent[a] != a) {
            parent[a] = parent[parent[a]];
            a = parent[a];
        }
        return a;
    }
    void unite(std::uint32_t a, std::uint32_t b) {
        a = find(a);
        b = find(b);
        if (a == b)
            return;
        if (a < b)
            parent[b] = a;
        else
            parent[a] = b;
    }
};

void unite_contacts(const State& s, const NeighborList& nl, DisjointSets& ds) {
    for (std::size_t k = 0; k < nl.size(); ++k) {
        const std::uint32_t i = nl.pi[k], j = nl.pj[k];
        if (!s.active[i] || !s.active[j])
            continue;
        const double rs = s.r[i] + s.r[j];
        if ((s.x[i] - s.x[j]).squaredNorm() < rs * rs)
            ds.unite(i, j);
    }
}

} // namespace

std::vector<std::int32_t> contact_components(const Simulation& sim) {
    const State& s = sim.state;
    const std::size_t n = s.size();
    DisjointSets ds(n);
    if (sim.neighbors.stale(s)) {
        // The list may miss contacts at these positions: use a fresh one.
        NeighborList fresh(0.0);
        fresh.build(s);
        unite_contacts(s, fresh, ds);
    } else {
        unite_contacts(s, sim.neighbors, ds);
    }
    // Smallest id of every root, then roots ordered by it.
    constexpr std::uint32_t kNone = 0xffffffffu;
    std::vector<std::uint32_t> min_id(n, kNone);
    for (std::size_t i = 0; i < n; ++i) {
        if (!s.active[i])
            continue;
        const std::uint32_t root = ds.find(std::uint32_t(i));
        min_id[root] = std::min(min_id[root], s.id[i]);
    }
    std::vector<std::uint32_t> roots;
    for (std::size_t i = 0; i < n; ++i)
        if (min_id[i] != kNone)
            roots.push_back(std::uint32_t(i));
    std::sort(roots.begin(), roots.end(), [&](std::uint32_t a, std::uint32_t b) {
        return min_id[a] != min_id[b] ? min_id[a] < min_id[b] : a < b;
    });
    std::vector<std::int32_t> index_of_root(n, -1);
    for (std::size_t c = 0; c < roots.size(); ++c)
        index_of_root[roots[c]] = std::int32_t(c);
    std::vector<std::int32_t> comp(n, -1);
    for (std::size_t i = 0; i < n; ++i)
        if (s.active[i])
            comp[i] = index_of_root[ds.find(std::uint32_t(i))];
    return comp;
}

BodyMeasure measure_body(const State& s, const std::vector<std::uint8_t>& member,
                         double bulk_density) {
    if (member.size() != s.size()) {
        std::ostringstream m;
        m << "measure_body: member has " << member.size() << " entries, the state " << s.size()
          << " slots";
        throw std::invalid_argument(m.str());
    }
    if (!(bulk_density > 0.0)) {
        std::ostringstream m;
        m << "measure_body: bulk_density must be > 0, got " << bulk_density;
        throw std::invalid_argument(m.str());
    }
    BodyMeasure b;
    const std::size_t n = s.size();
    auto in = [&](std::size_t i) { return member[i] != 0 && s.active[i] != 0; };

    // First pass: mass, centre of mass and its velocity.
    Vec3 mx = Vec3::Zero(), mv = Vec3::Zero();
    for (std::size_t i = 0; i < n; ++i) {
        if (!in(i))
            continue;
        ++b.count;
        b.mass += s.m[i];
        mx += s.m[i] * s.x[i];
        mv += s.m[i] * s.v[i];
    }
    if (b.count == 0 || !(b.mass > 0.0))
        return b;
    b.com = mx / b.mass;
    b.v_cm = mv / b.mass;

    // Second pass, relative to the centre of mass: I = sum m (|r|^2 E - r r^T) + (2/5) m a^2 E,
    // L = sum m r x (v - v_cm) + (2/5) m a^2 w.
    Eigen::Matrix3d I = Eigen::Matrix3d::Zero();
    Vec3 L = Vec3::Zero();
    double extent2 = 0.0;
    for (std::size_t i = 0; i < n; ++i) {
        if (!in(i))
            continue;
        const Vec3 d = s.x[i] - b.com;
        const double d2 = d.squaredNorm();
        const double own = s.inertia(i);
        I -= s.m[i] * (d * d.transpose());
        I.diagonal().array() += s.m[i] * d2 + own;
        L += s.m[i] * d.cross(s.v[i] - b.v_cm) + own * s.w[i];
        extent2 = std::max(extent2, d2);
    }
    I = 0.5 * (I + I.transpose()).eval();
    b.inertia = I;
    b.angular_momentum = L;
    b.extent = std::sqrt(extent2);

    const Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> es(I);
    Vec3 lam = es.eigenvalues(); // ascending
    Eigen::Matrix3d V = es.eigenvectors();
    // Deterministic orientation: largest component of each axis positive, right-handed.
    for (int k = 0; k < 2; ++k) {
        Eigen::Index imax = 0;
        V.col(k).cwiseAbs().maxCoeff(&imax);
        if (V(imax, k) < 0.0)
            V.col(k) = -V.col(k);
    }
    V.col(2) = V.col(0).cross(V.col(1)).normalized();
    b.moments = lam;
    b.axes = V;

    // omega = I^{-1} L = sum_k (e_k . L / I_k) e_k, leaving out vanishing moments.
    const double lmax = std::max(lam(2), 0.0);
    for (int k = 0; k < 3; ++k)
        if (lam(k) > 1e-12 * lmax)
            b.omega += (V.col(k).dot(L) / lam(k)) * V.col(k);

    // DEEVE, the dynamically equivalent equal-volume ellipsoid (docs/model.md section 9): a uniform
    // ellipsoid of semi-axes a has moments (M/5)(a_2^2 + a_3^2) etc.; inverted here.
    const double f = 2.5 / b.mass;
    double a1s = f * (lam(1) + lam(2) - lam(0));
    double a2s = f * (lam(0) + lam(2) - lam(1));
    double a3s = f * (lam(0) + lam(1) - lam(2));
    double a1 = std::sqrt(std::max(a1s, 0.0)), a2 = std::sqrt(std::max(a2s, 0.0)),
           a3 = std::sqrt(std::max(a3s, 0.0));
    const double prod = a1 * a2 * a3;
    if (prod > 0.0) {
        const double volume = b.mass / bulk_density;
        const double scale = std::cbrt(3.0 * volume / (4.0 * M_PI) / prod);
        a1 *= scale;
        a2 *= scale;
        a3 *= scale;
    }
    b.a1 = a1;
    b.a2 = a2;
    b.a3 = a3;
    if (a1 > 0.0) {
        b.q2 = a2 / a1;
        b.q3 = a3 / a1;
    }
    b.eps = 1.0 - 0.5 * (b.q2 + b.q3);
    return b;
}

BodyCensus census(const Simulation& sim, double total_mass, double bulk_density) {
    if (!(total_mass > 0.0)) {
        std::ostringstream m;
        m << "census: total_mass must be > 0, got " << total_mass;
        throw std::invalid_argument(m.str());
    }
    const State& s = sim.state;
    const std::size_t n = s.size();
    const std::vector<std::int32_t> comp = contact_components(sim);
    std::size_t nc = 0;
    for (std::int32_t c : comp)
        nc = std::max(nc, std::size_t(c + 1));
    std::vector<double> mass(nc, 0.0);
    std::vector<std::size_t> count(nc, 0);
    for (std::size_t i = 0; i < n; ++i) {
        if (comp[i] < 0)
            continue;
        mass[std::size_t(comp[i])] += s.m[i];
        ++count[std::size_t(comp[i])];
    }
    BodyCensus out;
    out.main.assign(n, 0);
    if (nc == 0) {
        out.body = measure_body(s, out.main, bulk_density);
        return out;
    }
    // Components are numbered by smallest id, so the first maximum wins ties.
    std::size_t main = 0;
    for (std::size_t c = 1; c < nc; ++c)
        if (mass[c] > mass[main])
            main = c;
    for (std::size_t i = 0; i < n; ++i)
        if (comp[i] == std::int32_t(main))
            out.main[i] = 1;
    out.body = measure_body(s, out.main, bulk_density);
    out.mass_fraction = mass[main] / total_mass;

    std::vector<std::size_t> others;
    for (std::size_t c = 0; c < nc; ++c)
        if (c != main)
            others.push_back(c);
    std::sort(others.begin(), others.end(), [&](std::size_t a, std::size_t b) {
        if (count[a] != count[b])
            return count[a] > count[b];
        if (mass[a] != mass[b])
            return mass[a] > mass[b];
        return a < b;
    });
    out.fragments = others.size();
    for (std::size_t c : others) {
        out.fragment_sizes.push_back(count[c]);
        out.fragment_masses.push_back(mass[c]);
        if (count[c] >= 2)
            ++out.clusters;
        else
            ++out.single_grains;
    }
    return out;
}

std::vector<std::uint32_t> escaping_slots(const State& s, const BodyMeasure& main,
                                          double removal_radius, double G) {
    std::vector<std::uint32_t> out;
    if (main.count == 0)
        return out;
    const double beyond = std::max(removal_radius, main.extent);
    for (std::size_t i = 0; i < s.size(); ++i) {
        if (!s.active[i])
            continue;
        const double d = (s.x[i] - main.com).norm();
        if (!(d > beyond))
            continue;
        const double e = 0.5 * (s.v[i] - main.v_cm).squaredNorm() - G * main.mass / d;
        if (e > 0.0)
            out.push_back(std::uint32_t(i));
    }
    return out;
}

namespace {

void check_criteria(const FailureCriteria& c) {
    std::ostringstream m;
    if (!(c.d_omega > 0.0))
        m << "failure criteria: d_omega must be > 0, got " << c.d_omega;
    else if (!(c.deficit >= 0.0))
        m << "failure criteria: deficit must be >= 0, got " << c.deficit;
    else if (!(c.creep_keep >= 0.0 && c.creep_keep <= 1.0))
        m << "failure criteria: creep_keep must be in [0, 1], got " << c.creep_keep;
    else if (!(c.still_rising >= 0.0))
        m << "failure criteria: still_rising must be >= 0, got " << c.still_rising;
    else if (!(c.lag > 0.0))
        m << "failure criteria: lag must be > 0, got " << c.lag;
    else if (!(c.mass_loss >= 0.0))
        m << "failure criteria: mass_loss must be >= 0, got " << c.mass_loss;
    else
        return;
    throw std::invalid_argument(m.str());
}

/// Index of the first record that meets a criterion (holds.size() if none), and its mode.
std::size_t first_failure(const std::vector<HoldRecord>& holds, const FailureCriteria& c,
                          std::string& mode, double reference_mass) {
    check_criteria(c);
    mode = "none";
    if (holds.empty())
        return 0;
    const double ref_mass = std::isnan(reference_mass) ? holds.front().mass_fraction : reference_mass;
    for (std::size_t k = 0; k < holds.size(); ++k) {
        const HoldRecord& h = holds[k];
        if (ref_mass - h.mass_fraction > c.mass_loss) {
            mode = "mass_loss";
            return k;
        }
        // the hold gained less spin than it was given, by more than deficit * d_omega
        const bool stall =
            k == 0 ? h.measured_spin < h.imposed_spin - c.deficit * c.d_omega
                   : h.measured_spin - holds[k - 1].measured_spin <
                         h.imposed_spin - holds[k - 1].imposed_spin - c.deficit * c.d_omega;
        if (stall) {
            mode = "spin_stall";
            return k;
        }
        if (h.measured_spin < h.imposed_spin - c.lag * c.d_omega) {
            mode = "spin_deficit";
            return k;
        }
    }
    return holds.size();
}

} // namespace

CriticalSpin analyze_holds(const std::vector<HoldRecord>& holds, const FailureCriteria& c,
                           double reference_mass) {
    CriticalSpin out;
    const std::size_t kf = first_failure(holds, c, out.failure_mode, reference_mass);
    if (holds.empty())
        return out;
    out.failed = kf < holds.size();
    out.failure_hold = out.failed ? holds[kf].hold : -1;
    const std::size_t last = out.failed ? kf : holds.size() - 1;
    std::size_t peak = 0;
    for (std::size_t k = 1; k <= last; ++k)
        if (holds[k].measured_spin > holds[peak].measured_spin)
            peak = k;
    out.critical_spin = holds[peak].measured_spin;
    out.critical_hold = holds[peak].hold;
    out.eps_at_critical = holds[peak].eps;
    if (!out.failed) {
        out.lower_bound = true;
        out.lower_bound_reason = "no_failure";
    } else if (out.failure_mode != "mass_loss" &&
               holds.back().measured_spin > out.critical_spin + c.still_rising * c.d_omega) {
        out.lower_bound = true;
        out.lower_bound_reason = "still_rising";
    }
    for (std::size_t k = 1; k < holds.size(); ++k) {
        const double given = holds[k].imposed_spin - holds[k - 1].imposed_spin;
        const double kept = holds[k].measured_spin - holds[k - 1].measured_spin;
        if (given > 0.0 && kept < c.creep_keep * given) {
            out.creep_onset_hold = holds[k].hold;
            break;
        }
    }
    return out;
}

bool failure_established(const std::vector<HoldRecord>& holds, const FailureCriteria& c,
                         int holds_after_failure, double reference_mass) {
    std::string mode;
    const std::size_t kf = first_failure(holds, c, mode, reference_mass);
    if (kf >= holds.size())
        return false;
    const std::size_t after = holds.size() - 1 - kf;
    return holds_after_failure <= 0 || after >= std::size_t(holds_after_failure);
}

} // namespace rubble
