#include "engine/simulation.hpp"

#include "engine/contact_kernel.hpp"
#include "engine/measure.hpp"
#include "engine/timestep.hpp"

#include <algorithm>
#include <cmath>
#include <sstream>

namespace rubble {

Simulation::Simulation(State s, ContactParams c, std::unique_ptr<Gravity> g, double dt_,
                       double skin)
    : state(std::move(s)), contact(c), gravity(std::move(g)), neighbors(skin), dt(dt_) {
    check_time_step();
}

void Simulation::check_time_step() const {
    if (!(dt > 0.0) || !std::isfinite(dt)) {
        std::ostringstream m;
        m << "time step must be positive and finite, got " << dt;
        throw std::invalid_argument(m.str());
    }
    if (state.size() < 2 || contact.k_n <= 0.0) return;
    const double lim = stable_time_step(state, contact, guards.max_overlap);
    if (dt > lim) {
        std::ostringstream m;
        m.precision(6);
        m << "time step " << dt << " is above the stability limit " << lim
          << " of the contact stiffness k_n = " << contact.k_n
          << " (smallest pair at the overlap limit " << guards.max_overlap
          << " of its radius); use dt <= " << lim;
        throw std::invalid_argument(m.str());
    }
}

namespace {

// The pair loop runs over the list in blocks of ContactBatch::N pairs: a scalar pass
// lists the closed contacts of the block without a branch (an open pair's history
// ends and its result is zeroed); evaluate_batch() (contact_kernel.hpp, bit for bit
// evaluate<>()) runs the law over them vectorised, gathering positions, velocities,
// spins and history by index; a last pass scatters forces and history back.
template <bool kCoh, bool kFric, bool kRoll>
void pair_loop(const State& s, NeighborList& nl, const ContactParams& p, double dt,
               std::vector<PairForce>& out, ContactStats& st) {
    const std::size_t np = nl.size();
    constexpr std::size_t kB = ContactBatch::N;
    static_assert(kB % 4 == 0, "a block pads its closed pairs to whole vectors of 4");
    const std::size_t nblocks = (np + kB - 1) / kB;
    std::size_t contacts = 0;
    double maxov = 0.0;
    std::size_t maxp = 0;
    // In parallel from 20 000 pairs: the study's N = 3000 aggregate (13 657 pairs) gains
    // nothing from a second thread here, and its whole step lost 15 % to it (0.50-0.56 ms
    // against 0.43-0.44 serial, bench step --threads 2); 30 000 balls (172 134 pairs) run
    // 2.0x faster on two.
#pragma omp parallel if(np >= 20000)
    {
        double my_max = 0.0;
        std::size_t my_p = 0;
        ContactBatch B;
        const PairSource src = PairSource::of(s, nl.pi, nl.pj, nl.hist);
        std::uint32_t idx[kB], open[kB]; // closed and open pairs of a block
#pragma omp for schedule(static) reduction(+ : contacts)
        for (std::size_t blk = 0; blk < nblocks; ++blk) {
            const std::size_t k0 = blk * kB, k1 = std::min(np, k0 + kB);
            // Branch-free compaction: the block's closed pairs to idx, its open ones to open.
            std::size_t nb = 0, no = 0;
            for (std::size_t k = k0; k < k1; ++k) {
                const std::uint32_t i = nl.pi[k], j = nl.pj[k];
                const Vec3 d = s.x[i] - s.x[j];
                const double dist2 = d.squaredNorm();
                const double rs = s.r[i] + s.r[j];
                const bool closed = !(dist2 >= rs * rs) & (s.active[i] != 0) & (s.active[j] != 0);
                idx[nb] = std::uint32_t(k);
                open[no] = std::uint32_t(k);
                if constexpr (kCoh) B.rp[nb] = region_pair(s.region[i], s.region[j]);
                nb += closed;
                no += !closed;
            }
            for (std::size_t o = 0; o < no; ++o) {
                // the contact opened: its history ends (written only if there was one)
                const std::size_t k = open[o];
                if (nl.hist[k].age != 0.0) nl.hist[k] = History{};
                out[k].F.setZero();
                out[k].tau_i.setZero();
                out[k].tau_j.setZero();
            }
            // pad to whole vectors with copies of the last closed pair (their results are
            // not used), so that the kernel never runs its scalar remainder loop
            std::size_t nv = nb;
            if (nb > 0)
                for (; nv % 4 != 0; ++nv) {
                    idx[nv] = idx[nb - 1];
                    if constexpr (kCoh) B.rp[nv] = B.rp[nb - 1];
                }
            evaluate_batch<kCoh, kFric, kRoll>(src, idx, nv, B, p, dt);
            for (std::size_t b = 0; b < nb; ++b) {
                const std::size_t k = idx[b];
                PairForce& o = out[k];
                o.F = Vec3(B.Fx[b], B.Fy[b], B.Fz[b]);
                o.tau_i = Vec3(B.tix[b], B.tiy[b], B.tiz[b]);
                o.tau_j = Vec3(B.tjx[b], B.tjy[b], B.tjz[b]);
                History& h = nl.hist[k];
                if constexpr (kFric) h.s = Vec3(B.sx[b], B.sy[b], B.sz[b]);
                if constexpr (kRoll) h.M = Vec3(B.Mx[b], B.My[b], B.Mz[b]);
                h.n = Vec3(B.nx[b], B.ny[b], B.nz[b]);
                h.age += dt;
                const double ov = B.ov[b];
                if (ov > my_max || (ov == my_max && k < my_p)) {
                    my_max = ov;
                    my_p = k;
                }
            }
            contacts += nb;
        }
#pragma omp critical
        {
            if (my_max > maxov || (my_max == maxov && my_p < maxp)) {
                maxov = my_max;
                maxp = my_p;
            }
        }
    }
    st.contacts = contacts;
    st.max_overlap = maxov;
    st.max_i = np ? s.id[nl.pi[maxp]] : 0;
    st.max_j = np ? s.id[nl.pj[maxp]] : 0;
}

using PairLoop = void (*)(const State&, NeighborList&, const ContactParams&, double,
                          std::vector<PairForce>&, ContactStats&);

PairLoop select_pair_loop(const ContactParams& p) {
    static const PairLoop table[8] = {
        pair_loop<false, false, false>, pair_loop<false, false, true>,
        pair_loop<false, true, false>,  pair_loop<false, true, true>,
        pair_loop<true, false, false>,  pair_loop<true, false, true>,
        pair_loop<true, true, false>,   pair_loop<true, true, true>,
    };
    const int idx = (p.cohesion() ? 4 : 0) + (p.friction() ? 2 : 0) + (p.rolling() ? 1 : 0);
    return table[idx];
}

} // namespace

void Simulation::contact_forces() {
    State& s = state;
    NeighborList& nl = neighbors;
    const std::size_t np = nl.size();
    m_pair.resize(np);
    select_pair_loop(contact)(s, nl, contact, dt, m_pair, stats);
    // Gather: every slot sums its own pairs in pair order, the same on any thread count.
    const std::size_t n = s.size();
#pragma omp parallel for if(n >= 4000) schedule(static)
    for (std::size_t i = 0; i < n; ++i) {
        Vec3 f = Vec3::Zero(), t = Vec3::Zero();
        for (std::uint32_t e = nl.offset[i]; e < nl.offset[i + 1]; ++e) {
            const std::uint32_t code = nl.entry[e];
            const std::size_t k = code >> 1;
            const PairForce& pf = m_pair[k];
            if (code & 1u) {
                f -= pf.F;
                t += pf.tau_j;
            } else {
                f += pf.F;
                t += pf.tau_i;
            }
        }
        s.f[i] = f;
        s.tau[i] = t;
    }
}

void Simulation::preparation_forces() {
    State& s = state;
    const std::size_t n = s.size();
    const PreparationForces& pr = prep;
    if (pr.wall_radius <= 0.0 && pr.drag <= 0.0) return;
#pragma omp parallel for if(n >= 20000) schedule(static)
    for (std::size_t i = 0; i < n; ++i) {
        if (!s.active[i]) continue;
        if (pr.wall_radius > 0.0) {
            const double d = s.x[i].norm();
            const double xi = d + s.r[i] - pr.wall_radius;
            if (xi > 0.0 && d > 0.0) {
                const Vec3 nrm = -s.x[i] / d; // from the wall towards the centre
                const double vn = s.v[i].dot(nrm);
                double fn = pr.wall_k * xi * std::sqrt(xi) - pr.wall_gamma * vn;
                if (fn < 0.0) fn = 0.0;
                s.f[i] += fn * nrm;
            }
        }
        if (pr.drag > 0.0) {
            s.f[i] -= pr.drag * s.m[i] * s.v[i];
            s.tau[i] -= pr.drag * s.inertia(i) * s.w[i];
        }
    }
}

void Simulation::compute_forces() {
    if (neighbors.stale(state)) neighbors.build(state);
    contact_forces();
    preparation_forces();
    forces_valid = true;
}

void Simulation::compute_gravity() {
    if (gravity) gravity->forces(state, f_grav);
    gravity_valid = true;
    if (gravity_scheme == GravityScheme::Corotating) {
        gravity_rotation = {1, 0, 0, 0, 1, 0, 0, 0, 1};
        gravity_next = step_count + std::uint64_t(gravity_every);
        spin_frame();
    }
}

namespace {
using RowMat3 = Eigen::Matrix<double, 3, 3, Eigen::RowMajor>;
Eigen::Map<const RowMat3> as_matrix(const std::array<double, 9>& a) {
    return Eigen::Map<const RowMat3>(a.data());
}

// Rotation by the angle |w| dt about w (Rodrigues); the identity for w = 0.
RowMat3 turn(const Vec3& w, double dt) {
    const double angle = w.norm() * dt;
    if (angle == 0.0) return RowMat3::Identity();
    const Vec3 u = w / w.norm();
    RowMat3 k;
    k << 0.0, -u.z(), u.y(), u.z(), 0.0, -u.x(), -u.y(), u.x(), 0.0;
    return RowMat3::Identity() + std::sin(angle) * k + (1.0 - std::cos(angle)) * (k * k);
}
} // namespace

void Simulation::spin_frame() {
    if (gravity_scheme != GravityScheme::Corotating) return;
    const Vec3 w = measure_body(state, state.active).omega;
    gravity_spin = {w.x(), w.y(), w.z()};
}

Vec3 Simulation::gravity_force(std::size_t i) const {
    if (gravity_scheme == GravityScheme::Corotating) return as_matrix(gravity_rotation) * f_grav[i];
    return f_grav[i];
}

namespace {
// v += (tau / m) F for every active particle.
void gravity_impulse(State& s, const std::vector<Vec3>& fg, double tau) {
    const std::size_t n = s.size();
#pragma omp parallel for if(n >= 20000) schedule(static)
    for (std::size_t i = 0; i < n; ++i)
        if (s.active[i]) s.v[i] += (tau / s.m[i]) * fg[i];
}
} // namespace

void Simulation::check_state() const {
    const State& s = state;
    if (stats.max_overlap > guards.max_overlap) {
        std::ostringstream m;
        m << "step " << step_count << ": overlap of particles " << stats.max_i << " and "
          << stats.max_j << " is " << stats.max_overlap
          << " of the smaller radius, above the limit " << guards.max_overlap
          << " (contacts too soft for the impact speed, or the time step too large)";
        throw SimulationError(m.str());
    }
    const std::size_t n = s.size();
    for (std::size_t i = 0; i < n; ++i) {
        const char* what = nullptr;
        if (!s.x[i].allFinite()) what = "position";
        else if (!s.v[i].allFinite()) what = "velocity";
        else if (!s.w[i].allFinite()) what = "spin";
        else if (!s.f[i].allFinite()) what = "force";
        else if (!s.tau[i].allFinite()) what = "torque";
        if (what) {
            std::ostringstream m;
            m << "step " << step_count << ": " << what << " of particle " << s.id[i]
              << " is not finite";
            throw SimulationError(m.str());
        }
    }
}

void Simulation::step() {
    State& s = state;
    const std::size_t n = s.size();
    if (gravity_every < 1) throw std::invalid_argument("gravity_every must be >= 1");
    if (!forces_valid) compute_forces();
    if (gravity && !gravity_valid) compute_gravity();
    if (gravity && gravity_scheme == GravityScheme::Corotating) {
        step_corotating();
        return;
    }
    const double h = 0.5 * dt;
    // Impulse multiple time stepping: gravity kicks K dt / 2 at both ends of a block of
    // K contact steps (Tuckerman, Berne & Martyna 1992); K = 1 is plain leapfrog.
    const double tau_g = 0.5 * dt * double(gravity_every);
    if (gravity && gravity_phase() == 0) gravity_impulse(s, f_grav, tau_g);
    // 1. half kick with the forces of the last step; 2. drift.
#pragma omp parallel for if(n >= 20000) schedule(static)
    for (std::size_t i = 0; i < n; ++i) {
        if (!s.active[i]) continue;
        s.v[i] += (h / s.m[i]) * s.f[i];
        s.w[i] += (h / s.inertia(i)) * s.tau[i];
        s.x[i] += dt * s.v[i];
    }
    // 3-4. neighbours if stale, then forces at the new positions; velocity-dependent
    // terms see the half-step velocities v(t + dt/2), w(t + dt/2).
    compute_forces();
    // 5. second half kick.
#pragma omp parallel for if(n >= 20000) schedule(static)
    for (std::size_t i = 0; i < n; ++i) {
        if (!s.active[i]) continue;
        s.v[i] += (h / s.m[i]) * s.f[i];
        s.w[i] += (h / s.inertia(i)) * s.tau[i];
    }
    ++step_count;
    time += dt;
    if (gravity && gravity_phase() == 0) {
        compute_gravity();
        gravity_impulse(s, f_grav, tau_g);
    }
    // 6. guards.
    if (guards.check_every > 0 && step_count % std::uint64_t(guards.check_every) == 0)
        check_state();
}

void Simulation::step_corotating() {
    State& s = state;
    const std::size_t n = s.size();
    const double h = 0.5 * dt;
    // Half kick with the contact forces and the turned gravity, then (if asked) the drift.
    auto half_kick = [&](bool drift) {
        const RowMat3 R = as_matrix(gravity_rotation);
#pragma omp parallel for if(n >= 20000) schedule(static)
        for (std::size_t i = 0; i < n; ++i) {
            if (!s.active[i]) continue;
            s.v[i] += (h / s.m[i]) * (s.f[i] + R * f_grav[i]);
            s.w[i] += (h / s.inertia(i)) * s.tau[i];
            if (drift) s.x[i] += dt * s.v[i];
        }
    };
    // 1. half kick with the forces of the current positions; 2. drift.
    half_kick(true);
    // The body has turned by its spin over dt.
    {
        const RowMat3 R = turn(Vec3(gravity_spin[0], gravity_spin[1], gravity_spin[2]), dt) *
                          as_matrix(gravity_rotation);
        std::copy(R.data(), R.data() + 9, gravity_rotation.begin());
    }
    // 3-4. neighbours if stale, then contact forces at the new positions.
    compute_forces();
    ++step_count;
    time += dt;
    // 5. at the end of an interval of K steps, gravity anew; the change from the held force
    // it replaces is the error the hold had reached (one serial pass: the same on any
    // thread count), and with a tolerance it sets the next interval.
    const bool evaluate = step_count >= gravity_next;
    if (evaluate) {
        std::vector<Vec3> held(n);
        const RowMat3 R = as_matrix(gravity_rotation);
        for (std::size_t i = 0; i < n; ++i) held[i] = R * f_grav[i];
        gravity->forces(s, f_grav);
        gravity_valid = true;
        gravity_rotation = {1, 0, 0, 0, 1, 0, 0, 0, 1};
        double num = 0.0, den = 0.0;
        for (std::size_t i = 0; i < n; ++i) {
            if (!s.active[i]) continue;
            num += (f_grav[i] - held[i]).squaredNorm();
            den += f_grav[i].squaredNorm();
        }
        gravity_change = den > 0.0 ? std::sqrt(num / den) : 0.0;
        if (gravity_tolerance > 0.0) {
            // the change grows with the interval: aim the next one at the tolerance, moving
            // by at most a factor 2 per evaluation
            double f = gravity_change > 0.0 ? gravity_tolerance / gravity_change : 2.0;
            f = std::clamp(f, 0.5, 2.0);
            const double k = std::floor(double(gravity_every) * f);
            gravity_every = int(std::clamp(k, 1.0, double(std::max(1, gravity_max_every))));
        }
        gravity_next = step_count + std::uint64_t(gravity_every);
    }
    // 6. second half kick.
    half_kick(false);
    // The body's spin for the next interval, from the full-step velocities.
    if (evaluate) spin_frame();
    // 7. guards.
    if (guards.check_every > 0 && step_count % std::uint64_t(guards.check_every) == 0)
        check_state();
}

void Simulation::advance(std::uint64_t nsteps) {
    for (std::uint64_t k = 0; k < nsteps; ++k) step();
}

}  // namespace rubble
