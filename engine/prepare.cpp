#include "engine/prepare.hpp"

#include "engine/diagnostics.hpp"
#include "engine/h5file.hpp"
#include "engine/measure.hpp"

#include <Eigen/Eigenvalues>
#include <cmath>
#include <stdexcept>
#include <string>

namespace rubble {

namespace {

// Centre of mass of every grain (serial, in slot order).
Vec3 centre_of_mass(const State& s) {
    Vec3 com = Vec3::Zero();
    double mt = 0.0;
    for (std::size_t i = 0; i < s.size(); ++i) {
        com += s.m[i] * s.x[i];
        mt += s.m[i];
    }
    return com / mt;
}

} // namespace

double filling_fraction(const State& s, double radius) {
    const Vec3 com = centre_of_mass(s);
    double vol = 0.0;
    for (std::size_t i = 0; i < s.size(); ++i)
        if ((s.x[i] - com).norm() < radius) vol += 4.0 / 3.0 * M_PI * std::pow(s.r[i], 3);
    return vol / (4.0 / 3.0 * M_PI * std::pow(radius, 3));
}

namespace {

void centre(State& s, bool zero_velocities) {
    Vec3 com = Vec3::Zero(), p = Vec3::Zero();
    double mt = 0.0;
    for (std::size_t i = 0; i < s.size(); ++i) {
        com += s.m[i] * s.x[i];
        p += s.m[i] * s.v[i];
        mt += s.m[i];
    }
    com /= mt;
    p /= mt;
    for (std::size_t i = 0; i < s.size(); ++i) {
        s.x[i] -= com;
        if (zero_velocities) {
            s.v[i].setZero();
            s.w[i].setZero();
        } else {
            s.v[i] -= p;
        }
    }
}

// Elastic pressure on the wall: sum of the wall's Hertz forces over its area. Serial,
// so that the decision it drives is the same on any number of threads.
double wall_pressure(const State& s, double rw, double k) {
    double f = 0.0;
    for (std::size_t i = 0; i < s.size(); ++i) {
        const double xi = s.x[i].norm() + s.r[i] - rw;
        if (xi > 0.0) f += k * xi * std::sqrt(xi);
    }
    return f / (4.0 * M_PI * rw * rw);
}

double outer_radius(const State& s) {
    double r = 0.0;
    for (std::size_t i = 0; i < s.size(); ++i) r = std::max(r, s.x[i].norm() + s.r[i]);
    return r;
}

// Stretches the cloud along the principal axes of its second moments about the centre of
// mass, each by sqrt(lambda_max / lambda_k) >= 1, so that the moments become isotropic.
// Only stretched, so no pair comes closer than it was: no overlap is made. Serial sums.
void make_isotropic(State& s) {
    const Vec3 c = centre_of_mass(s);
    Eigen::Matrix3d T = Eigen::Matrix3d::Zero();
    for (std::size_t i = 0; i < s.size(); ++i) {
        const Vec3 y = s.x[i] - c;
        T += s.m[i] * y * y.transpose();
    }
    const Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> es(T);
    const Eigen::Vector3d l = es.eigenvalues();
    if (!(l.minCoeff() > 0.0)) return;
    const double lmax = l.maxCoeff();
    const Eigen::Vector3d stretch(std::sqrt(lmax / l[0]), std::sqrt(lmax / l[1]),
                                  std::sqrt(lmax / l[2]));
    const Eigen::Matrix3d A =
        es.eigenvectors() * stretch.asDiagonal() * es.eigenvectors().transpose();
    for (auto& x : s.x) x = c + A * (x - c);
}

// Dynamical radius sqrt(5 I_mean / 2M) of all grains.
double dynamical_radius(const State& s) {
    std::vector<std::uint8_t> every(s.size(), 1);
    const BodyMeasure b = measure_body(s, every);
    return std::sqrt(2.5 * (b.moments[0] + b.moments[1] + b.moments[2]) / 3.0 / b.mass);
}

// The filling fraction the report gives after scaling to the dynamical radius (the interior
// fraction is scale-free): centres within 0.8 of the dynamical radius.
double interior_filling(const State& s) { return filling_fraction(s, 0.8 * dynamical_radius(s)); }

} // namespace

State prepare_packing(State cloud, const ContactParams& contact, double dt,
                      std::unique_ptr<Gravity> gravity, const PreparationParams& p,
                      PackingReport& report,
                      const std::function<void(const std::string&, const Simulation&)>& progress) {
    if (contact.cohesion() || contact.friction() || contact.rolling())
        throw std::invalid_argument(
            "prepare_packing: the contact parameters must be frictionless and cohesionless "
            "(the preparation's friction is PreparationParams::mu)");
    if (!(p.mu >= 0.0))
        throw std::invalid_argument("preparation.mu: must be >= 0, got " + std::to_string(p.mu));
    double rmean = 0.0;
    for (double r : cloud.r) rmean += r;
    rmean /= double(cloud.size());
    if (p.isotropic_cloud) make_isotropic(cloud);
    ContactParams cp = contact;
    cp.mu = p.mu; // the preparation's own friction (docs/defaults.md, "Packing")
    Simulation sim(std::move(cloud), cp, std::move(gravity), dt, 0.3 * rmean,
                   Guards{.max_overlap = p.max_overlap});
    sim.gravity_every = p.gravity_every;
    auto steps_for = [&](double t) {
        const auto k = std::uint64_t(std::ceil(t / dt / p.gravity_every));
        return k * std::uint64_t(p.gravity_every);
    };
    auto run = [&](const std::string& stage, std::uint64_t n, auto&& per_step) {
        const std::uint64_t every = std::max<std::uint64_t>(1, n / 10);
        for (std::uint64_t k = 0; k < n; ++k) {
            per_step(k, n);
            sim.step();
            if (progress && (k + 1) % every == 0) progress(stage, sim);
        }
    };
    // 2. collapse with drag.
    sim.prep.drag = p.drag;
    run("collapse", steps_for(p.collapse_time), [](std::uint64_t, std::uint64_t) {});
    // 3. compaction: a rigid wall from the outer radius down towards R, stopped once the
    // interior reaches the target filling fraction (or the wall pressure its bound), held,
    // then withdrawn slowly (a sudden release lets the compressed surface spring out).
    centre(sim.state, false);
    sim.forces_valid = sim.gravity_valid = false;
    sim.neighbors.builds = 0;
    const double r0 = std::max(outer_radius(sim.state), p.radius);
    sim.prep.wall_k = contact.k_n;
    sim.prep.wall_gamma = contact.gamma_n;
    const std::uint64_t nshrink = steps_for(p.compaction_time);
    bool stopped = false;
    double rw = r0;
    report.wall_stop_filling = 0.0;
    report.wall_stop_pressure = 0.0;
    run("compaction", nshrink, [&](std::uint64_t k, std::uint64_t n) {
        if (!stopped && k % std::uint64_t(p.gravity_every) == 0) {
            // serial measurements: the decision is the same on any number of threads
            const double pw = wall_pressure(sim.state, rw, sim.prep.wall_k);
            const double phi = p.target_filling > 0.0 ? interior_filling(sim.state) : 0.0;
            if (pw > p.wall_pressure || (p.target_filling > 0.0 && phi >= p.target_filling)) {
                stopped = true;
                report.wall_stop_pressure = pw;
                report.wall_stop_filling =
                    p.target_filling > 0.0 ? phi : interior_filling(sim.state);
            }
        }
        if (!stopped) rw = r0 + (p.radius - r0) * double(k + 1) / double(n);
        sim.prep.wall_radius = rw;
    });
    if (!stopped) {
        report.wall_stop_pressure = wall_pressure(sim.state, rw, sim.prep.wall_k);
        report.wall_stop_filling = interior_filling(sim.state);
    }
    report.wall_radius = rw;
    run("wall hold", steps_for(p.wall_hold_time), [](std::uint64_t, std::uint64_t) {});
    run("release", steps_for(p.release_time), [&](std::uint64_t k, std::uint64_t n) {
        sim.prep.wall_radius = rw * (1.0 + p.release_expansion * double(k + 1) / double(n));
    });
    // relaxation: wall and drag removed (the preparation's friction kept).
    sim.prep.wall_radius = 0.0;
    sim.prep.drag = 0.0;
    sim.forces_valid = false;
    run("relax", steps_for(p.relax_time), [](std::uint64_t, std::uint64_t) {});
    // 4. centre of mass to the origin, momenta zeroed.
    const Energies e = energies(sim);
    report.kinetic_before_zero = e.kinetic_translation + e.kinetic_spin;
    report.steps = sim.step_count;
    State out = std::move(sim.state);
    centre(out, true);
    for (std::size_t i = 0; i < out.size(); ++i) {
        out.f[i].setZero();
        out.tau[i].setZero();
    }
    // Normalized units need a body of radius R and bulk density rho = M / (4/3 pi R^3): the
    // packing, whose grains jam looser at the wall, ends a little larger than R. Lengths
    // (positions and radii) are scaled so that the body's dynamical radius, that of the
    // uniform sphere with the same mean moment of inertia, is R; masses are kept.
    {
        std::vector<std::uint8_t> every(out.size(), 1);
        const BodyMeasure b = measure_body(out, every);
        const double Imean = (b.moments[0] + b.moments[1] + b.moments[2]) / 3.0;
        report.dynamical_radius = std::sqrt(2.5 * Imean / b.mass);
        const double lambda = p.radius / report.dynamical_radius;
        for (std::size_t i = 0; i < out.size(); ++i) {
            out.x[i] *= lambda;
            out.r[i] *= lambda;
        }
    }
    report.filling_fraction = filling_fraction(out, 0.8 * p.radius);
    report.outer_radius = outer_radius(out);
    double vg = 0.0;
    for (double r : out.r) vg += 4.0 / 3.0 * M_PI * r * r * r;
    report.filling_fraction_outer = vg / (4.0 / 3.0 * M_PI * std::pow(report.outer_radius, 3));
    std::vector<std::uint8_t> all(out.size(), 1);
    report.ellipticity = measure_body(out, all).eps;
    report.max_overlap = sim.stats.max_overlap;
    report.contacts = sim.stats.contacts;
    return out;
}

namespace {

/// FNV-1a over what a packing file holds: the key, the description, the grains' x, r, m and
/// id, and the report's numbers, in the order write_packing writes them.
std::uint64_t packing_checksum(const State& s, const std::string& key,
                               const std::string& description, const PackingReport& r) {
    Hasher h;
    for (const std::string* t : {&key, &description}) {
        const std::uint64_t n = t->size();
        h.add(&n, sizeof n);
        h.add(t->data(), t->size());
    }
    h.add_vector(s.x);
    h.add_vector(s.r);
    h.add_vector(s.m);
    h.add_vector(s.id);
    for (double v : {r.filling_fraction, r.filling_fraction_outer, r.outer_radius, r.wall_radius,
                     r.wall_stop_filling, r.wall_stop_pressure, r.dynamical_radius, r.ellipticity,
                     r.max_overlap, r.kinetic_before_zero})
        h.add(&v, sizeof v);
    const std::uint64_t counts[2] = {std::uint64_t(r.contacts), r.steps};
    h.add(counts, sizeof counts);
    return h.value();
}

} // namespace

void write_packing(const std::string& path, const State& s, const std::string& key,
                   const std::string& description, const PackingReport& r) {
    H5File f(path, H5File::Mode::Create);
    f.write("x", s.x);
    f.write("r", s.r);
    f.write("m", s.m);
    f.write("id", s.id);
    f.set_attr("format", std::string("rubble-packing-1"));
    f.set_attr("key", key);
    f.set_attr("description", description);
    f.set_attr("filling_fraction", r.filling_fraction);
    f.set_attr("filling_fraction_outer", r.filling_fraction_outer);
    f.set_attr("outer_radius", r.outer_radius);
    f.set_attr("wall_radius", r.wall_radius);
    f.set_attr("wall_stop_filling", r.wall_stop_filling);
    f.set_attr("wall_stop_pressure", r.wall_stop_pressure);
    f.set_attr("dynamical_radius", r.dynamical_radius);
    f.set_attr("ellipticity", r.ellipticity);
    f.set_attr("max_overlap", r.max_overlap);
    f.set_attr("kinetic_before_zero", r.kinetic_before_zero);
    f.set_attr("contacts", std::uint64_t(r.contacts));
    f.set_attr("steps", r.steps);
    f.set_attr("checksum", packing_checksum(s, key, description, r));
    f.flush();
}

State read_packing(const std::string& path, const std::string& key, PackingReport* report) {
    PackingReport own;
    PackingReport* r = report ? report : &own;
    const H5File f = [&] {
        try {
            return H5File(path, H5File::Mode::Read);
        } catch (const H5Damaged& e) {
            throw PackingDamaged(e.what());
        }
    }();
    // A packing of a version before the seal cannot be verified whole (its HDF5 structure
    // would reach libhdf5 unchecked, and packings from before their checksum not even their
    // values): it is a cache, so it is prepared again, to the same bits, rather than trusted.
    if (!f.sealed())
        throw PackingDamaged("packing " + path + ": written before packings were sealed (an older "
                             "rubble), so it cannot be verified");
    if (f.attr_string("key") != key)
        throw std::runtime_error("packing " + path + ": key " + f.attr_string("key") +
                                 " does not match the scene's packing key " + key);
    State s;
    f.read("x", s.x);
    const std::size_t n = s.x.size();
    f.read("r", s.r);
    f.read("m", s.m);
    f.read("id", s.id);
    if (s.r.size() != n || s.m.size() != n || s.id.size() != n)
        throw std::runtime_error("packing " + path + ": arrays of different lengths");
    s.v.assign(n, Vec3::Zero());
    s.w.assign(n, Vec3::Zero());
    s.f.assign(n, Vec3::Zero());
    s.tau.assign(n, Vec3::Zero());
    s.region.assign(n, 0);
    s.active.assign(n, 1);
    {
        r->filling_fraction = f.attr_double("filling_fraction");
        r->filling_fraction_outer = f.attr_double("filling_fraction_outer");
        r->outer_radius = f.attr_double("outer_radius");
        r->wall_radius = f.attr_double("wall_radius");
        r->wall_stop_filling = f.attr_double("wall_stop_filling");
        r->wall_stop_pressure = f.attr_double("wall_stop_pressure");
        r->dynamical_radius = f.attr_double("dynamical_radius");
        r->ellipticity = f.attr_double("ellipticity");
        r->max_overlap = f.attr_double("max_overlap");
        r->kinetic_before_zero = f.attr_double("kinetic_before_zero");
        r->contacts = std::size_t(f.attr_u64("contacts"));
        r->steps = f.attr_u64("steps");
    }
    // Below the seal, the packing's own checksum (every sealed packing has one).
    const std::uint64_t want = f.attr_u64("checksum");
    const std::uint64_t got = packing_checksum(s, f.attr_string("key"), f.attr_string("description"), *r);
    if (want != got)
        throw PackingDamaged("packing " + path + ": checksum mismatch (stored " + hex_digest(want) +
                             ", computed " + hex_digest(got) + "): the file is damaged");
    return s;
}

}  // namespace rubble
