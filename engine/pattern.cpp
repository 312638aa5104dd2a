#include "engine/pattern.hpp"

#include <Eigen/SVD>

#include <algorithm>
#include <cmath>
#include <stdexcept>

namespace rubble {

namespace {

constexpr double kSin30 = 0.5;
constexpr double kSin60 = 0.86602540378443865;
constexpr double kSin15 = 0.25881904510252076;

/// Equal-area direction cells: `bands` bands of equal height in z = sin(latitude), 2 * bands
/// longitudes each.
struct DirectionCells {
    int bands = 2;
    explicit DirectionCells(std::size_t grains)
        : bands(std::clamp(int(std::lround(std::sqrt(double(grains) / 40.0))), 2, 16)) {}
    int count() const { return 2 * bands * bands; }
    int band_of_cell(int cell) const { return cell / (2 * bands); }
    int of(const Vec3& unit) const {
        const int b = std::min(bands - 1, int(std::floor(0.5 * (unit.z() + 1.0) * bands)));
        const int longitudes = 2 * bands;
        const double phi = std::atan2(unit.y(), unit.x()) + M_PI; // [0, 2 pi]
        const int l = std::min(longitudes - 1, int(std::floor(phi / (2.0 * M_PI) * longitudes)));
        return std::max(b, 0) * longitudes + std::max(l, 0);
    }
};

/// The mass-weighted centre of the grains with mask[i] != 0 at positions x (per slot).
Vec3 centre(const State& s, const std::vector<Vec3>& x, const std::vector<std::uint8_t>& mask) {
    Vec3 mx = Vec3::Zero();
    double m = 0.0;
    for (std::size_t i = 0; i < s.size(); ++i)
        if (mask[i]) {
            mx += s.m[i] * x[i];
            m += s.m[i];
        }
    return m > 0.0 ? Vec3(mx / m) : Vec3::Zero();
}

Vec3 unit_or_z(const Vec3& r) {
    const double n = r.norm();
    return n > 0.0 ? Vec3(r / n) : Vec3::UnitZ();
}

/// Running mean.
struct Mean {
    double sum = 0.0;
    std::size_t n = 0;
    void add(double v) {
        sum += v;
        ++n;
    }
    double value() const { return n ? sum / double(n) : 0.0; }
};

} // namespace

PatternReference pattern_reference(const State& s, const std::vector<std::uint8_t>& main,
                                   int since_hold) {
    const std::size_t n = s.size();
    if (main.size() != n)
        throw std::invalid_argument("pattern_reference: main has " + std::to_string(main.size()) +
                                    " entries, the state " + std::to_string(n) + " slots");
    PatternReference ref;
    ref.since_hold = since_hold;
    ref.x = s.x;
    ref.body.assign(n, 0);
    ref.surface.assign(n, 0);
    std::size_t count = 0;
    double rsum = 0.0;
    for (std::size_t i = 0; i < n; ++i)
        if (main[i] && s.active[i]) {
            ref.body[i] = 1;
            ++count;
            rsum += s.r[i];
        }
    if (count == 0)
        return ref;
    ref.grain_radius = rsum / double(count);
    const Vec3 c0 = centre(s, ref.x, ref.body);
    const DirectionCells cells(count);
    std::vector<double> edge(std::size_t(cells.count()), 0.0);
    for (std::size_t i = 0; i < n; ++i) {
        if (!ref.body[i])
            continue;
        const Vec3 r0 = s.x[i] - c0;
        const double e = r0.norm() + s.r[i];
        double& cell = edge[std::size_t(cells.of(unit_or_z(r0)))];
        cell = std::max(cell, e);
        ref.body_radius = std::max(ref.body_radius, e);
    }
    const double layer = 2.0 * ref.grain_radius;
    for (std::size_t i = 0; i < n; ++i) {
        if (!ref.body[i])
            continue;
        const Vec3 r0 = s.x[i] - c0;
        const double depth = edge[std::size_t(cells.of(unit_or_z(r0)))] - (r0.norm() + s.r[i]);
        if (depth <= layer)
            ref.surface[i] = 1;
        else if (depth <= 3.0 * layer)
            ref.surface[i] = 2;
    }
    return ref;
}

Eigen::Matrix3d rigid_fit(const State& s, const std::vector<Vec3>& x0,
                          const std::vector<std::uint8_t>& use, Vec3& c0, Vec3& c) {
    c0 = centre(s, x0, use);
    c = centre(s, s.x, use);
    Eigen::Matrix3d H = Eigen::Matrix3d::Zero(); // sum m (x0 - c0) (x - c)^T
    for (std::size_t i = 0; i < s.size(); ++i)
        if (use[i])
            H += s.m[i] * (x0[i] - c0) * (s.x[i] - c).transpose();
    const Eigen::JacobiSVD<Eigen::Matrix3d> svd(H, Eigen::ComputeFullU | Eigen::ComputeFullV);
    const Eigen::Matrix3d U = svd.matrixU(), V = svd.matrixV();
    Eigen::Matrix3d D = Eigen::Matrix3d::Identity();
    D(2, 2) = (V * U.transpose()).determinant() < 0.0 ? -1.0 : 1.0; // a rotation, not a reflection
    return V * D * U.transpose();
}

void measure_pattern(const State& s, const BodyCensus& c, const PatternReference& ref,
                     double total_mass, HoldRecord& r) {
    r.disp_mean = r.disp_p90 = r.disp_core = r.disp_shell = r.core_share = 0.0;
    r.disp_surface = r.disp_interior = r.disp_subsurface = r.disp_inner = 0.0;
    r.surf_radial_eq = r.surf_radial_mid = r.surf_radial_pol = 0.0;
    r.surf_tangential_eq = r.surf_tangential_mid = r.surf_tangential_pol = 0.0;
    r.surf_toward_eq = r.sub_toward_eq = r.radius_eq = r.radius_pol = r.dent = 0.0;
    r.lost_fraction = r.lost_low_lat = r.largest_fragment = 0.0;
    for (double m : c.fragment_masses)
        r.largest_fragment = std::max(r.largest_fragment, m / total_mass);
    const std::size_t n = s.size();
    if (!ref.taken() || ref.x.size() != n || !(ref.grain_radius > 0.0))
        return;
    if (c.main.size() != n)
        throw std::invalid_argument("measure_pattern: the census has " + std::to_string(c.main.size()) +
                                    " slots, the state " + std::to_string(n));

    // Mass lost from the start's body, and where it started.
    const Vec3 c_ref = centre(s, ref.x, ref.body);
    double lost = 0.0, lost_low = 0.0;
    std::vector<std::uint8_t> use(n, 0);
    std::size_t used = 0;
    for (std::size_t i = 0; i < n; ++i) {
        if (!ref.body[i])
            continue;
        if (s.active[i] && c.main[i]) {
            use[i] = 1;
            ++used;
            continue;
        }
        lost += s.m[i];
        if (std::abs(unit_or_z(ref.x[i] - c_ref).z()) < kSin30)
            lost_low += s.m[i];
    }
    r.lost_fraction = lost / total_mass;
    r.lost_low_lat = lost > 0.0 ? lost_low / lost : 0.0;
    if (used < 3)
        return;

    Vec3 c0, c1;
    const Eigen::Matrix3d R = rigid_fit(s, ref.x, use, c0, c1);
    const Eigen::Matrix3d Rt = R.transpose();
    const double a = ref.grain_radius;
    const DirectionCells cells(std::size_t(std::count(ref.body.begin(), ref.body.end(), 1)));
    std::vector<Mean> patch(std::size_t(cells.count()));
    std::vector<double> mags;
    mags.reserve(used);
    Mean all, core, shell, surface, interior, subsurface, inner, toward, sub_toward, radius_eq,
        radius_pol;
    Mean radial[3], tangential[3];
    double sum_mu = 0.0, core_mu = 0.0;
    for (std::size_t i = 0; i < n; ++i) {
        if (!use[i])
            continue;
        const Vec3 r0 = ref.x[i] - c0;
        const Vec3 now = Rt * (s.x[i] - c1);
        const Vec3 u = (now - r0) / a;
        const double mag = u.norm();
        mags.push_back(mag);
        all.add(mag);
        sum_mu += s.m[i] * mag;
        if (s.region[i] == std::uint8_t(Region::Core)) {
            core.add(mag);
            core_mu += s.m[i] * mag;
        } else {
            shell.add(mag);
        }
        const Vec3 dir0 = ref.x[i] - c_ref;
        if (dir0.norm() < 0.5 * ref.body_radius)
            inner.add(mag);
        const Vec3 e_r = unit_or_z(dir0);
        const double sin_lat = e_r.z();
        const double cos_lat = std::sqrt(std::max(0.0, 1.0 - sin_lat * sin_lat));
        // the meridional part toward the equator, above 15 deg (at a pole no meridian points anywhere)
        const bool meridian = std::abs(sin_lat) >= kSin15 && cos_lat > 1e-9;
        const double toward_part =
            meridian ? -std::copysign(1.0, sin_lat) * u.dot((Vec3::UnitZ() - sin_lat * e_r) / cos_lat) : 0.0;
        if (ref.surface[i] != 1) {
            interior.add(mag);
            if (ref.surface[i] == 2) {
                subsurface.add(mag);
                if (meridian)
                    sub_toward.add(toward_part);
            }
            continue;
        }
        surface.add(mag);
        const double ur = u.dot(e_r);
        const double ut = (u - ur * e_r).norm();
        const int band = std::abs(sin_lat) < kSin30 ? 0 : std::abs(sin_lat) < kSin60 ? 1 : 2;
        radial[band].add(ur);
        tangential[band].add(ut);
        if (band == 0)
            radius_eq.add(now.norm());
        else if (band == 2)
            radius_pol.add(now.norm());
        if (meridian)
            toward.add(toward_part);
        patch[std::size_t(cells.of(e_r))].add(ur);
    }
    // the 90th percentile by nearest rank: the smallest value with 90 % of the grains at or below it
    const std::size_t rank = std::size_t(std::ceil(0.9 * double(mags.size()))) - 1;
    std::nth_element(mags.begin(), mags.begin() + std::ptrdiff_t(rank), mags.end());
    r.disp_mean = all.value();
    r.disp_p90 = mags[rank];
    r.disp_core = core.value();
    r.disp_shell = shell.value();
    r.core_share = sum_mu > 0.0 ? core_mu / sum_mu : 0.0;
    r.disp_surface = surface.value();
    r.disp_interior = interior.value();
    r.disp_subsurface = subsurface.value();
    r.disp_inner = inner.value();
    r.surf_radial_eq = radial[0].value();
    r.surf_radial_mid = radial[1].value();
    r.surf_radial_pol = radial[2].value();
    r.surf_tangential_eq = tangential[0].value();
    r.surf_tangential_mid = tangential[1].value();
    r.surf_tangential_pol = tangential[2].value();
    r.surf_toward_eq = toward.value();
    r.sub_toward_eq = sub_toward.value();
    r.radius_eq = radius_eq.value();
    r.radius_pol = radius_pol.value();
    // a dent: a patch pushed in against its latitude band (the band's own mean, the body's
    // axisymmetric flattening or bulging, removed)
    std::vector<Mean> band(std::size_t(cells.bands));
    auto band_of = [&](std::size_t k) -> Mean& { return band[std::size_t(cells.band_of_cell(int(k)))]; };
    for (std::size_t k = 0; k < patch.size(); ++k) {
        band_of(k).sum += patch[k].sum;
        band_of(k).n += patch[k].n;
    }
    double deepest = 0.0;
    for (std::size_t k = 0; k < patch.size(); ++k)
        if (patch[k].n >= 3)
            deepest = std::max(deepest, band_of(k).value() - patch[k].value());
    r.dent = deepest;
}

std::string failure_pattern(const std::vector<HoldRecord>& holds, std::size_t k,
                            const PatternThresholds& t) {
    if (k >= holds.size())
        throw std::out_of_range("failure_pattern: hold index " + std::to_string(k) + " of " +
                                std::to_string(holds.size()) + " records");
    double fragment = 0.0;
    for (std::size_t j = 0; j <= k; ++j)
        fragment = std::max(fragment, holds[j].largest_fragment);
    const HoldRecord& h = holds[k];
    if (fragment >= t.fission_fraction)
        return "fission";
    if (h.lost_fraction > t.shed_fraction)
        return "shedding";
    if (!(h.disp_p90 >= t.deformed || h.disp_core >= t.deformed))
        return "none";
    if (h.surf_tangential_mid > std::abs(h.surf_radial_mid) && h.surf_toward_eq > 0.0 &&
        h.surf_toward_eq >= t.toward * h.surf_tangential_mid &&
        h.surf_toward_eq >= t.slip * h.sub_toward_eq)
        return "surface_flow";
    if (h.disp_subsurface >= t.reaches * h.disp_surface)
        return "internal";
    return "mixed";
}

} // namespace rubble
