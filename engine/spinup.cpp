#include "engine/spinup.hpp"

#include "engine/diagnostics.hpp"

#include <stdexcept>

namespace rubble {

void spin_up(State& s, const std::vector<std::uint8_t>& member, const Vec3& com, double d_omega) {
    const Vec3 dw(0.0, 0.0, d_omega);
    for (std::size_t i = 0; i < s.size(); ++i) {
        if (!member[i] || !s.active[i]) continue;
        s.v[i] += dw.cross(s.x[i] - com);
        s.w[i] += dw;
    }
}

namespace {

void end_hold(Simulation& sim, const SpinUpParams& p, SpinUpState& st) {
    const BodyCensus c = census(sim, st.initial_mass, p.bulk_density);
    const Energies e = energies(sim);
    HoldRecord r;
    r.hold = st.hold;
    r.time = sim.time;
    r.imposed_spin = imposed_spin(p, st.hold);
    r.measured_spin = st.spin_samples ? st.spin_sum / st.spin_samples : c.body.omega.z();
    r.a1 = c.body.a1;
    r.a2 = c.body.a2;
    r.a3 = c.body.a3;
    r.eps = c.body.eps;
    r.mass_fraction = c.mass_fraction;
    r.fragments = c.fragments;
    r.kinetic = e.kinetic_translation + e.kinetic_spin;
    r.elastic = e.elastic + e.cohesive; // the contacts' potential: Hertz plus cohesion
    r.gravitational = e.gravitational;
    r.max_overlap = sim.stats.max_overlap;
    r.contacts = sim.stats.contacts;
    measure_pattern(sim.state, c, st.pattern, st.initial_mass, r);
    st.holds.push_back(r);

    // model.md 6: unbound grains far from the main body leave the computation.
    const auto gone = escaping_slots(sim.state, c.body, p.removal_radius, p.G);
    if (!gone.empty()) {
        for (std::uint32_t i : gone) sim.state.active[i] = 0;
        st.escaped += gone.size();
        sim.rebuild_neighbors();
        sim.refresh_forces(); // the same positions: no spring may move again
        if (sim.gravity) sim.compute_gravity();
    }

    if (failure_established(st.holds, p.failure, p.holds_after_failure, st.start_mass_fraction)) {
        st.finished = true;
        st.stop_reason = "failure_established";
    } else if (imposed_spin(p, st.hold + 1) > p.max_spin * (1.0 + 1e-12)) {
        st.finished = true;
        st.stop_reason = "max_spin";
    } else {
        spin_up(sim.state, c.main, c.body.com, p.d_omega);
        sim.spin_frame(); // the corotating gravity turns at the new spin
        ++st.hold;
    }
    st.hold_step = 0;
    st.spin_sum = 0.0;
    st.spin_samples = 0;
}

} // namespace

std::uint64_t advance_spinup(Simulation& sim, const SpinUpParams& p, SpinUpState& st,
                             std::uint64_t max_steps) {
    const std::uint64_t unit = 2 * std::uint64_t(p.samples);
    if (p.hold_steps == 0 || p.hold_steps % unit != 0)
        throw std::invalid_argument("spin-up: hold_steps must be a positive multiple of 2 * samples");
    if (!st.started) {
        for (std::size_t i = 0; i < sim.state.size(); ++i)
            if (sim.state.active[i]) st.initial_mass += sim.state.m[i];
        const BodyCensus c = census(sim, st.initial_mass, p.bulk_density);
        st.start_mass_fraction = c.mass_fraction;
        st.pattern = pattern_reference(sim.state, c.main);
        if (p.omega0 != 0.0) {
            spin_up(sim.state, c.main, c.body.com, p.omega0);
            sim.spin_frame();
        }
        st.started = true;
    }
    if (!st.pattern.taken()) // resumed from a checkpoint written before the pattern measures
        st.pattern = pattern_reference(sim.state, census(sim, st.initial_mass, p.bulk_density).main,
                                       st.hold);
    const std::uint64_t half = p.hold_steps / 2;
    const std::uint64_t every = half / std::uint64_t(p.samples);
    std::uint64_t taken = 0;
    while (taken < max_steps && !st.finished) {
        // up to the next step after which the protocol looks at the state (the middle of
        // the hold, a spin sample, the hold's end) in one advance(), which may fuse the
        // half kicks of the steps between (the same bits as step by step)
        const std::uint64_t next =
            std::min(p.hold_steps, st.hold_step < half ? half
                                                       : half + ((st.hold_step - half) / every + 1) * every);
        const std::uint64_t k = std::min(next - st.hold_step, max_steps - taken);
        const std::uint64_t s0 = sim.step_count;
        try {
            sim.advance(k);
        } catch (...) { // the steps taken before the failure count
            st.hold_step += sim.step_count - s0;
            throw;
        }
        st.hold_step += k;
        taken += k;
        if (st.hold_step == half) st.sample_body = census(sim, st.initial_mass, p.bulk_density).main;
        if (st.hold_step > half && (st.hold_step - half) % every == 0) {
            st.spin_sum += measure_body(sim.state, st.sample_body, p.bulk_density).omega.z();
            ++st.spin_samples;
        }
        if (st.hold_step == p.hold_steps) end_hold(sim, p, st);
    }
    return taken;
}

std::string spin_to_end(Simulation& sim, const SpinUpParams& p, SpinUpState& st) {
    try {
        while (!st.finished) advance_spinup(sim, p, st, p.hold_steps);
    } catch (const SimulationError& e) {
        return e.what();
    }
    return {};
}

}  // namespace rubble
