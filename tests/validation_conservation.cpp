// Conservation laws of the whole step (docs/model.md section 5): energy of the conservative
// system, linear and angular momentum with every force on.

#include "engine/diagnostics.hpp"
#include "tests/support.hpp"
#include "engine/random.hpp"
#include "engine/timestep.hpp"
#include "pipeline/scene/setup.hpp"

#include <gtest/gtest.h>
#include <omp.h>

#include <algorithm>
#include <cmath>
#include <cstdio>

using namespace rubble;
using rubble::test::OneThread;
using rubble::test::Threads;
using rubble::test::shared_packings;

namespace {

/// Random velocities (each component uniform in [-dv, dv]), a solid rotation omega about z,
/// a drift u along x and random spins (each component uniform in [-spin, spin]).
void stir(State& s, std::uint64_t seed, double dv, double omega, double u, double spin) {
    Rng rng(seed);
    for (std::size_t i = 0; i < s.size(); ++i) {
        s.v[i] = Vec3(rng.uniform(-dv, dv), rng.uniform(-dv, dv), rng.uniform(-dv, dv)) +
                 omega * Vec3(-s.x[i].y(), s.x[i].x(), 0.0) + Vec3(u, 0.0, 0.0);
        s.w[i] = Vec3(rng.uniform(-spin, spin), rng.uniform(-spin, spin), rng.uniform(-spin, spin));
    }
}

} // namespace

TEST(EnergyConservation, ConservativeClusterHasBoundedLeapfrogErrorWithoutSecularDrift) {
    // Undamped, frictionless, cohesionless, self-gravitating: kinetic + Hertz + gravity is
    // the Hamiltonian. 120 grains from the (loose, polydisperse) lattice ball: its collapse
    // heats it, and without damping it stays a dense collisional gas with ~20 contacts
    // at any time that keep opening and closing (the Hertz force is only C^1 at xi = 0:
    // the hard case for the integrator). One thread: the run is small and long.
    OneThread one_thread;
    ContactSettings cs;
    cs.restitution = 1.0; // gamma_n = 0
    cs.mu = 0.0;
    cs.mu_r = 0.0;
    cs.sigma_yy = 0.0;
    auto sim = make_ball(120, 7, cs, true);
    ASSERT_EQ(sim->contact.gamma_n, 0.0);
    const double vesc = escape_speed(kG, packing_scales(sim->state).total_mass, 1.0);
    stir(sim->state, 99, 0.01 * vesc, 0.0, 0.0, 0.0);
    const Energies e0 = energies(*sim);
    const double E0 = e0.total();
    const double scale = std::abs(e0.gravitational);
    const long steps = 100000, every = 20;
    std::vector<double> dE;
    std::size_t contacts = 0;
    double contact_sum = 0.0, elastic_sum = 0.0;
    for (long k = 0; k < steps; ++k) {
        sim->step();
        if ((k + 1) % every == 0) {
            const Energies e = energies(*sim);
            dE.push_back(std::abs(e.total() - E0) / scale);
            elastic_sum += e.elastic;
            contacts = std::max(contacts, sim->stats.contacts);
            contact_sum += double(sim->stats.contacts);
        }
    }
    const double mean_contacts = contact_sum / double(dE.size());
    const double mean_elastic = elastic_sum / double(dE.size());
    const std::size_t tenth = dE.size() / 10;
    const double first = *std::max_element(dE.begin(), dE.begin() + long(tenth));
    const double last = *std::max_element(dE.end() - long(tenth), dE.end());
    const double overall = *std::max_element(dE.begin(), dE.end());
    const double overall_el = overall * scale / mean_elastic; // in units of the elastic energy
    std::printf("energy: max |dE|/|U0| first tenth %.3e, last tenth %.3e, overall %.3e "
                "(%.3e of the mean elastic energy); contacts mean %.1f max %zu, builds %llu\n",
                first, last, overall, overall_el, mean_contacts, contacts,
                static_cast<unsigned long long>(sim->neighbors.builds));
    RecordProperty("dE_first_tenth", std::to_string(first));
    RecordProperty("dE_last_tenth", std::to_string(last));
    // Bound: the leapfrog error is bounded and oscillates, of order (omega dt)^2 / 8 of the
    // contact energy in play: at 30 steps per (escape-speed) Hertz duration, omega dt ~ pi/30,
    // (pi/30)^2 / 8 = 1.4e-3 of the elastic energy (measured: max |dE| = 3.0e-3 of the mean
    // elastic energy, which is ~0.2 % of |U|, so 3e-6 to 6e-6 of |U|). Asserted: 1e-2 of the
    // mean elastic energy and 3e-5 of |U|. No secular growth: the last tenth of the run may
    // not exceed the first tenth by more than a factor 2.
    EXPECT_GT(mean_contacts, 10.0); // the contacts are really there all along
    EXPECT_LT(overall_el, 1e-2);
    EXPECT_LT(overall, 3e-5);
    EXPECT_LT(last, 2.0 * first + 1e-8);
}

TEST(MomentumConservation, EveryForceOnConservesLinearAndAngularMomentum) {
    // Damping, friction, rolling, cohesion and gravity: internal forces in equal and
    // opposite pairs, torques balanced by lever arms, so P and L = sum m x cross v + I w are
    // invariants of the kick-drift-kick step up to round-off.
    OneThread one_thread;
    ContactSettings cs;
    cs.sigma_yy = 0.05;
    auto sim = make_ball(200, 3, cs, true);
    ASSERT_GT(sim->contact.gamma_n, 0.0);
    ASSERT_TRUE(sim->contact.friction() && sim->contact.rolling() && sim->contact.cohesion());
    const double vesc = escape_speed(kG, packing_scales(sim->state).total_mass, 1.0);
    stir(sim->state, 1234, 0.1 * vesc, 0.3, 0.1 * vesc, 1.0);
    const Energies e0 = energies(*sim);
    double worst_L = 0.0, worst_P = 0.0;
    std::size_t contacts = 0;
    for (int k = 0; k < 10000; ++k) {
        sim->step();
        if ((k + 1) % 50 == 0) {
            const Energies e = energies(*sim);
            worst_L = std::max(worst_L, (e.angular_momentum - e0.angular_momentum).norm());
            worst_P = std::max(worst_P, (e.momentum - e0.momentum).norm());
            contacts = std::max(contacts, sim->stats.contacts);
        }
    }
    const Energies e1 = energies(*sim);
    ASSERT_GT(contacts, 200u);
    // the dissipative terms did work: a large share of the stirring energy is gone
    EXPECT_LT(e1.kinetic_translation + e1.kinetic_spin,
              0.8 * (e0.kinetic_translation + e0.kinetic_spin));
    const double rel_L = worst_L / e0.angular_momentum.norm();
    const double rel_P = worst_P / e0.momentum.norm();
    std::printf("momenta: max |dL|/|L0| %.3e, max |dP|/|P0| %.3e, contacts %zu\n", rel_L, rel_P,
                contacts);
    EXPECT_LT(rel_L, 1e-10);
    EXPECT_LT(rel_P, 1e-10);
}
