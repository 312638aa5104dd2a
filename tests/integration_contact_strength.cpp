// The strength of every contact of a set-up run (docs/model.md 3.4 and 7.5): two core grains use
// the core strength, two shell grains the shell strength, one of each the interface
// strength, each mapped sigma_yy = sigma_c / tan(theta) sqrt(3) / (phi cos 45 deg). The
// reference is computed here from the grains' distances to the centre of mass and R_b alone
// (not from region labels, region_pair or contact_tensile_strength), and checked against
// the strength the neighbour list hands the pair loop and against the forces the pair loop
// actually produces.

#include "pipeline/run/run.hpp"
#include "tests/support.hpp"
#include "pipeline/scene/scene.hpp"

#include <gtest/gtest.h>
#include <omp.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdio>
#include <string>
#include <vector>

using namespace rubble;
using rubble::test::OneThread;
using rubble::test::Threads;
using rubble::test::shared_packings;

namespace {

/// The packing of integration_run's small scene (300 grains, a short preparation), from the
/// cache the integration tests share.
using rubble::test::small_scene;

/// model.md 3.4, written out: sigma_t = sigma_c / tan(35 deg), sigma_yy = sigma_t sqrt(3) /
/// (0.63 cos 45 deg).
double mapped(double sigma_c) {
    const double pi = 3.14159265358979323846;
    return sigma_c / std::tan(35.0 * pi / 180.0) * std::sqrt(3.0) / (0.63 * std::cos(pi / 4.0));
}

} // namespace

TEST(ContactStrength, CoreShellPairsGetTheInterfaceStrengthInASetUpRun) {
    Threads threads(1);
    Scene scene = small_scene();
    scene.core_radius = 0.6;
    scene.cohesion.shell = 0.1;
    scene.cohesion.interface = 0.05;
    scene.cohesion.core = 0.01;
    ASSERT_EQ(scene.contact.friction_angle, 35.0);
    PackingReport rep;
    const State packing = obtain_packing(scene, shared_packings(), rep, true);
    RunSetup run = setup_run(scene, packing);
    Simulation& sim = *run.sim;
    State& s = sim.state;
    // at rest, with no spring stretched yet: the contact force is the normal force alone,
    // elastic plus cohesion (no dashpot, no tangential or rolling term)
    for (std::size_t i = 0; i < s.size(); ++i)
        s.v[i] = s.w[i] = Vec3::Zero();
    sim.refresh_forces();

    // the reference labels: centre within R_b of the centre of mass
    Vec3 com = Vec3::Zero();
    double mass = 0.0;
    for (std::size_t i = 0; i < s.size(); ++i)
        com += s.m[i] * s.x[i], mass += s.m[i];
    com /= mass;
    std::vector<bool> in_core(s.size());
    for (std::size_t i = 0; i < s.size(); ++i)
        in_core[i] = (s.x[i] - com).norm() < 0.6;
    auto reference = [&](std::size_t i, std::size_t j) {
        if (in_core[i] && in_core[j])
            return mapped(0.01);
        if (!in_core[i] && !in_core[j])
            return mapped(0.1);
        return mapped(0.05); // one of each: the interface
    };

    // 1. the strength the list gives every closed pair
    const NeighborList& nl = sim.neighbors;
    ASSERT_EQ(nl.regions.size(), nl.size());
    std::array<std::size_t, 3> counts{0, 0, 0}; // shell-shell, interface, core-core
    std::size_t mismatched = 0;
    for (std::size_t k = 0; k < nl.size(); ++k) {
        const std::uint32_t i = nl.pi[k], j = nl.pj[k];
        if ((s.x[i] - s.x[j]).norm() >= s.r[i] + s.r[j])
            continue;
        const double ref = reference(i, j);
        const double used = sim.contact.sigma_yy[std::size_t(nl.regions[k])];
        ++counts[in_core[i] + in_core[j]];
        if (std::abs(used - ref) > 1e-14 * ref) {
            if (++mismatched <= 5)
                ADD_FAILURE() << "contact of slots " << i << " (" << (in_core[i] ? "core" : "shell")
                              << ") and " << j << " (" << (in_core[j] ? "core" : "shell")
                              << "): sigma_yy " << used << ", reference " << ref;
        }
    }
    std::printf("closed contacts: %zu shell-shell, %zu interface, %zu core-core; sigma_yy "
                "reference %.6f / %.6f / %.6f, %zu mismatched\n",
                counts[0], counts[1], counts[2], mapped(0.1), mapped(0.05), mapped(0.01),
                mismatched);
    EXPECT_EQ(mismatched, 0u);
    // every kind of contact is there in numbers
    for (std::size_t c = 0; c < 3; ++c)
        EXPECT_GT(counts[c], 30u) << "region pair " << c;

    // 2. the forces the pair loop made with them: on every grain, the sum over its closed
    // contacts of (k_n xi^{3/2} - 2 pi r_i^2 r_j^2 / (r_i^2 + r_j^2) sigma_yy) n, by brute force
    double scale = 0.0; // the largest cohesive force of a contact
    std::vector<Vec3> f(s.size(), Vec3::Zero());
    for (std::size_t i = 0; i < s.size(); ++i) {
        for (std::size_t j = i + 1; j < s.size(); ++j) {
            const Vec3 d = s.x[i] - s.x[j];
            const double dist = d.norm();
            const double xi = s.r[i] + s.r[j] - dist;
            if (xi <= 0.0)
                continue;
            const double ri2 = s.r[i] * s.r[i], rj2 = s.r[j] * s.r[j];
            const double fc =
                2.0 * 3.14159265358979323846 * ri2 * rj2 / (ri2 + rj2) * reference(i, j);
            const Vec3 F = (sim.contact.k_n * xi * std::sqrt(xi) - fc) * (d / dist);
            f[i] += F;
            f[j] -= F;
            scale = std::max(scale, fc);
        }
    }
    double worst = 0.0;
    std::size_t worst_slot = 0;
    for (std::size_t i = 0; i < s.size(); ++i) {
        const double e = (s.f[i] - f[i]).norm();
        if (e > worst)
            worst = e, worst_slot = i;
    }
    std::printf("contact forces against the reference: worst |f - f_ref| %.3e (slot %zu), "
                "%.3e of the largest cohesive force %.3e\n",
                worst, worst_slot, worst / scale, scale);
    // round-off of sums of a few terms of size ~scale: measured ~1e-16 of it; the
    // strengths differ by half of it and more
    EXPECT_LT(worst, 1e-12 * scale)
        << "slot " << worst_slot << " (" << (in_core[worst_slot] ? "core" : "shell") << ")";
}
