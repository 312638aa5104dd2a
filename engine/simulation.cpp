#include "engine/simulation.hpp"

#include "engine/isa.hpp"
#include "engine/measure.hpp"
#include "engine/timestep.hpp"

#include <omp.h>

#include <algorithm>
#include <initializer_list>
#include <utility>
#include <cstdlib>
#include <string>
#include <bit>
#include <cmath>
#include <span>
#include <sstream>

namespace rubble {

Simulation::Simulation(State s, ContactParams c, std::unique_ptr<Gravity> g, double dt_,
                       double skin, Guards guards_)
    : state(std::move(s)), contact(c), gravity(std::move(g)), neighbors(skin), guards(guards_),
      dt(dt_) {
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
          << " of its radius); the step must be at most " << lim;
        throw std::invalid_argument(m.str());
    }
}

double* PackBuffer::get(std::size_t n) {
    m_store.resize(kPackDoubles * n + 8);
    const std::uintptr_t at = reinterpret_cast<std::uintptr_t>(m_store.data());
    return m_store.data() + ((64 - at % 64) % 64) / sizeof(double);
}

PairLoopArgs pair_loop_args(const State& s, NeighborList& nl, bool hints) {
    static_assert(sizeof(Vec3) == 3 * sizeof(double), "Vec3 must be 3 packed doubles");
    PairLoopArgs a;
    a.x = reinterpret_cast<const double*>(s.x.data());
    a.v = reinterpret_cast<const double*>(s.v.data());
    a.w = reinterpret_cast<const double*>(s.w.data());
    a.r = s.r.data();
    a.n = s.size();
    a.prefetch = hints;
    a.pi = nl.pi.data();
    a.pj = nl.pj.data();
    a.rp = nl.regions.data();
    a.ca = nl.coh_area.data();
    a.rr = nl.roll_radius.data();
    a.ir = nl.roll_inertia.data();
    for (int c = 0; c < HistoryColumns::kColumns; ++c) a.h[c] = nl.hist.tiles(c);
    a.np = nl.near; // the far pairs are open: nothing to evaluate
    return a;
}

void Simulation::contact_forces(double spring_dt) {
    State& s = state;
    NeighborList& nl = neighbors;
    const std::size_t np = nl.near;
    static_assert(sizeof(PairForce) == 9 * sizeof(double), "PairForce must be 9 packed doubles");
    PairLoopArgs a = pair_loop_args(s, nl, pair_loop_hints);
    // Serial below 20 000 pairs: the study's N = 3000 aggregate (13 657 pairs) gains
    // nothing from a second thread in the pair loop, and its whole step lost 15 % to it
    // (0.50-0.56 ms against 0.43-0.44 serial, bench step --threads 2); 30 000 balls
    // (172 134 pairs) run 2.0x faster on two. Serially the forces go straight to the
    // grains; in parallel through the per-pair records and the gather (the same bits).
    a.direct = np < 20000 || omp_get_max_threads() == 1;
    a.pack = m_pack.get(s.size());
    if (a.direct) {
        a.f = reinterpret_cast<double*>(s.f.data());
        a.tau = reinterpret_cast<double*>(s.tau.data());
    } else {
        m_pair.resize(np);
        a.out = reinterpret_cast<double*>(m_pair.data());
    }
    const PairLoopResult r = select_pair_loop()(a, contact, spring_dt, law_terms(contact));
    stats.contacts = r.contacts;
    stats.max_overlap = r.max_overlap;
    stats.max_i = np ? s.id[nl.pi[r.max_pair]] : 0;
    stats.max_j = np ? s.id[nl.pj[r.max_pair]] : 0;
    if (a.direct) return;
    // Gather: every slot sums its own pairs in pair order, the same on any thread count.
    const std::size_t n = s.size();
#pragma omp parallel for schedule(static)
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

void Simulation::rebuild_neighbors() {
    if (skin_max > 0.0) {
        const State& s = state;
        const BodyMeasure b = measure_body(s, s.active);
        double u2 = 0.0;
        for (std::size_t i = 0; i < s.size(); ++i) {
            if (!s.active[i]) continue;
            const Vec3 u = s.v[i] - b.v_cm - b.omega.cross(s.x[i] - b.com);
            u2 = std::max(u2, u.squaredNorm());
        }
        neighbors.skin = std::clamp(2.0 * std::sqrt(u2) * dt * kSkinLife, skin_min, skin_max);
    }
    neighbors.build(state);
}

// From outside the steps the state may have been changed since the list's last test: the
// motion bound holds only if one pass finds it does.
void Simulation::compute_forces() {
    track_motion();
    evaluate_forces(dt);
}

void Simulation::refresh_forces() {
    track_motion();
    evaluate_forces(0.0);
}

void Simulation::track_motion() {
    m_drift = Drift{neighbors.motion_holds(state) ? 0.0 : kUnknownMotion};
}

void Simulation::drifted(double u2_max, const std::array<double, 9>& q,
                         const std::array<double, 3>& omega) {
    // every active grain moved by dt |v - Omega x| against the frame at most (the list's
    // slack covers the rounding)
    Drift& d = m_drift;
    d.moved += dt * std::sqrt(u2_max);
    const double w2 = (omega[0] * omega[0] + omega[1] * omega[1]) + omega[2] * omega[2];
    d.angle += std::sqrt(w2) * dt;
    std::array<double, 9> t{};
    for (int r = 0; r < 3; ++r)
        for (int k = 0; k < 3; ++k)
            t[std::size_t(3 * r + k)] = (q[std::size_t(3 * r)] * d.turn[std::size_t(k)] +
                                         q[std::size_t(3 * r + 1)] * d.turn[std::size_t(3 + k)]) +
                                        q[std::size_t(3 * r + 2)] * d.turn[std::size_t(6 + k)];
    d.turn = t;
}

void Simulation::evaluate_forces(double spring_dt) {
    if (neighbors.stale_after(state, m_drift)) rebuild_neighbors();
    else if (neighbors.far_closed_after(state)) neighbors.partition(state);
    m_drift = Drift{}; // the list was tested (or built) at these positions
    contact_forces(spring_dt);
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

namespace {
// True when no coordinate of a position, velocity, spin, force or torque is a NaN or an
// infinity: an exponent field of all ones. One pass of integer tests that vectorises,
// instead of five allFinite() per grain; check_state() looks for the culprit only when
// this fails.
bool all_finite(std::initializer_list<const std::vector<Vec3>*> arrays) {
    constexpr std::uint64_t kExp = 0x7ff0000000000000ull;
    bool bad = false;
    for (const std::vector<Vec3>* a : arrays) {
        const double* d = reinterpret_cast<const double*>(a->data());
        const std::size_t m = 3 * a->size();
        std::uint64_t any = 0;
        for (std::size_t k = 0; k < m; ++k) {
            const std::uint64_t e = std::bit_cast<std::uint64_t>(d[k]) & kExp;
            any |= std::uint64_t(e == kExp);
        }
        bad = bad || any != 0;
    }
    return !bad;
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
    if (all_finite({&s.x, &s.v, &s.w, &s.f, &s.tau})) return;
    // Positions, velocities and spins were finite when the step began (check_start() before
    // a call, this check after each step before it; with check_every > 1 the origin may lie
    // some steps back), so a non-finite value arose in it: first in the forces (contacts,
    // gravity), which the
    // kick carries into the velocities and the drift into the positions. The first
    // non-finite quantity in that order names the origin (lowest slot among the grains).
    struct Kind {
        const std::vector<Vec3>* values;
        const char* name;
    };
    const Kind kinds[] = {{&s.f, "force"},           {&s.tau, "torque"},
                          {&f_grav, "gravity"},      {&s.v, "velocity"},
                          {&s.w, "spin"},            {&s.x, "position"}};
    for (const Kind& k : kinds)
        for (std::size_t i = 0; i < k.values->size() && i < s.size(); ++i)
            if (!(*k.values)[i].allFinite()) {
                std::ostringstream m;
                m << "step " << step_count << ": " << k.name << " of particle " << s.id[i]
                  << " is not finite";
                throw SimulationError(m.str());
            }
    throw SimulationError("step " + std::to_string(step_count) +
                          ": a position, velocity, spin, force or torque is not finite");
}

void Simulation::check_start() const {
    const State& s = state;
    if (guards.check_every <= 0 || all_finite({&s.x, &s.v, &s.w})) return;
    const std::pair<const std::vector<Vec3>*, const char*> kinds[] = {
        {&s.v, "velocity"}, {&s.w, "spin"}, {&s.x, "position"}};
    for (const auto& [values, name] : kinds)
        for (std::size_t i = 0; i < s.size(); ++i)
            if (!(*values)[i].allFinite()) {
                std::ostringstream m;
                m << "step " << step_count + 1 << ": " << name << " of particle " << s.id[i]
                  << " is not finite at the start of the step (set before it)";
                throw SimulationError(m.str());
            }
}

void Simulation::step() {
    check_start();
    track_motion();
    step_once(false);
}

void Simulation::step_once(bool may_defer) {
    State& s = state;
    const std::size_t n = s.size();
    if (gravity_every < 1) throw std::invalid_argument("gravity_every must be >= 1");
    if (!forces_valid) evaluate_forces(0.0); // the forces of the state as it is: no spring moves
    if (gravity && !gravity_valid) compute_gravity();
    if (gravity && gravity_scheme == GravityScheme::Corotating) {
        step_corotating(may_defer);
        return;
    }
    const double h = 0.5 * dt;
    // Impulse multiple time stepping: gravity kicks K dt / 2 at both ends of a block of
    // K contact steps (Tuckerman, Berne & Martyna 1992); K = 1 is plain leapfrog.
    const double tau_g = 0.5 * dt * double(gravity_every);
    // 0. at a gravity block's start, the gravity impulse
    if (gravity && gravity_phase() == 0) gravity_impulse(s, f_grav, tau_g);
    // 1. half kick with the forces of the last step; 2. drift (the largest speed bounds
    // how far any grain moved, for the list's test).
    double v2 = 0.0;
#pragma omp parallel for if(n >= 20000) schedule(static) reduction(max : v2)
    for (std::size_t i = 0; i < n; ++i) {
        if (!s.active[i]) continue;
        s.v[i] += (h / s.m[i]) * s.f[i];
        s.w[i] += (h / s.inertia(i)) * s.tau[i];
        s.x[i] += dt * s.v[i];
        v2 = std::max(v2, s.v[i].squaredNorm());
    }
    drifted(v2, {1, 0, 0, 0, 1, 0, 0, 0, 1}, {0, 0, 0}); // against a frame at rest
    // 3-4. neighbours if stale, then forces at the new positions; velocity-dependent
    // terms see the half-step velocities v(t + dt/2), w(t + dt/2).
    evaluate_forces(dt);
    // 5. second half kick.
#pragma omp parallel for if(n >= 20000) schedule(static)
    for (std::size_t i = 0; i < n; ++i) {
        if (!s.active[i]) continue;
        s.v[i] += (h / s.m[i]) * s.f[i];
        s.w[i] += (h / s.inertia(i)) * s.tau[i];
    }
    ++step_count;
    time += dt;
    // 6. at a gravity block's end, gravity at the new positions and its impulse
    if (gravity && gravity_phase() == 0) {
        compute_gravity();
        gravity_impulse(s, f_grav, tau_g);
    }
    // 7. guards.
    if (guards.check_every > 0 && step_count % std::uint64_t(guards.check_every) == 0)
        check_state();
}

namespace {
constexpr std::uint64_t kExpBits = 0x7ff0000000000000ull, kExpBias = 1023;
std::uint64_t exponent_of(double x) { return (std::bit_cast<std::uint64_t>(x) & kExpBits) >> 52; }
} // namespace

bool Simulation::kick_factors_bounded() const {
    // m >= 2^-400, 2^-100 <= r < 2^250 and h <= 2^100 bound the kick's factors: h/m <= 2^500,
    // h/I = h/(0.4 m r^2) < 2^702. Masses and radii do not change inside advance(), so this
    // is tested once per call, not every step.
    const State& s = state;
    if (!(0.5 * dt <= 0x1p100)) return false;
    std::uint64_t any = 0;
    for (std::size_t i = 0; i < s.size(); ++i) {
        const std::uint64_t em = exponent_of(s.m[i]), er = exponent_of(s.r[i]);
        any |= std::uint64_t(std::signbit(s.m[i]) || em < kExpBias - 400 || em == 0x7ff);
        any |= std::uint64_t(std::signbit(s.r[i]) || er < kExpBias - 100 || er >= kExpBias + 250);
    }
    return any == 0;
}

bool Simulation::sound_after_kick(bool kicked_sound) const {
    // check_state() after the half kick v += (h/m)(f + R f_grav), w += (h/I) tau passes
    // when the overlap guard passes and every x, v, w, f and tau is finite. A sufficient
    // test that reads the arrays once, by exponent bits (it vectorises, and does none of
    // the kick's arithmetic), given kick_factors_bounded(): every value the kick reads
    // below 2^250 in magnitude and every entry of R below 2. Then |f + R f_grav| < 2^253
    // and every kicked value stays below 2^956: finite. When the test fails, the kick is
    // done and check_state() decides. With kicked_sound the step's first half kick has
    // already bounded x, v, w and f_grav as it wrote or read them (half_kick's probe: their
    // magnitudes sum to less than 2^250): only the forces made since are read here.
    const State& s = state;
    if (stats.max_overlap > guards.max_overlap) return false;
    if (f_grav.size() != s.size()) return false;
    std::uint64_t bad = 0;
    for (const double r : gravity_rotation) bad |= std::uint64_t(exponent_of(r) > kExpBias);
    const std::vector<Vec3>* all[] = {&s.f, &s.tau, &f_grav, &s.x, &s.v, &s.w};
    for (const std::vector<Vec3>* a : std::span(all, kicked_sound ? 2 : 6)) {
        const double* d = reinterpret_cast<const double*>(a->data());
        const std::size_t m = 3 * a->size();
        std::uint64_t any = 0;
        for (std::size_t k = 0; k < m; ++k) any |= std::uint64_t(exponent_of(d[k]) >= kExpBias + 250);
        bad |= any;
    }
    return bad == 0;
}

void Simulation::step_corotating(bool may_defer) {
    // Is this step's end a guard check, a gravity evaluation? Nothing before them moves
    // step_count, gravity_next or the guards.
    const std::uint64_t next = step_count + 1;
    const bool check = guards.check_every > 0 && next % std::uint64_t(guards.check_every) == 0;
    const bool evaluate = next >= gravity_next;
    if (!m_kick_cached) fill_kick_factors(); // step(): this step's own factors
    // 1-2. half kick (fused with the last step's second when that was put off), drift; the
    // probe when this step's second kick may be put off past a check
    const KickSums first = corotating_kick(true, m_kick_pending, may_defer && check && !evaluate);
    m_kick_pending = false;
    // 3. the body's frame turns by its spin over dt, the list's drift bound with it
    turn_frame(first.u2);
    // 4-5. neighbours if stale, then the contact forces at the new positions
    evaluate_forces(dt);
    ++step_count;
    time += dt;
    // 6. at the end of an interval, gravity anew and the next interval
    if (evaluate) renew_gravity();
    // 7. second half kick, or put off to the next step's first when nothing reads the
    // velocities before it (advance()); the body's spin anew after an evaluation
    if (may_defer && !evaluate && (!check || sound_after_kick(first.sum < 0x1p250))) {
        m_kick_pending = true;
        return;
    }
    corotating_kick(false, false, false);
    if (evaluate) spin_frame();
    // 8. guards
    if (check) check_state();
}

KickSums Simulation::corotating_kick(bool drift, bool twice, bool probe) {
    // The kicked velocities are held in registers and stored once (v + dv + dv rounds as
    // two passes would; engine/kick.cpp). The factors h/m and h/I are m_kick_v, m_kick_w.
    // With drift the pass also takes the largest |v - Omega x|^2 (x before the drift)
    // against the frame turning at the body's spin Omega (drifted()). With probe it sums
    // the magnitudes of what sound_after_kick() would read of x, v, w (as written) and
    // f_grav (as read): the sum is below 2^250 only if every one of them is (a NaN or an
    // overflow fails).
    State& s = state;
    KickArgs ka;
    ka.x = s.x.data()->data();
    ka.v = s.v.data()->data();
    ka.w = s.w.data()->data();
    ka.f = s.f.data()->data();
    ka.tau = s.tau.data()->data();
    ka.g = f_grav.data()->data();
    ka.active = s.active.data();
    ka.kv = m_kick_v.data();
    ka.kw = m_kick_w.data();
    ka.n = s.size();
    ka.dt = dt;
    ka.rot = gravity_rotation; // as it is at this kick (the second comes after the turn)
    ka.spin = gravity_spin;
    ka.drift = drift;
    ka.twice = twice;
    ka.probe = probe;
    return select_kick()(ka);
}

void Simulation::turn_frame(double u2max) {
    const RowMat3 Q = turn(Vec3(gravity_spin[0], gravity_spin[1], gravity_spin[2]), dt);
    const RowMat3 R = Q * as_matrix(gravity_rotation);
    std::copy(R.data(), R.data() + 9, gravity_rotation.begin());
    std::array<double, 9> q;
    std::copy(Q.data(), Q.data() + 9, q.begin());
    drifted(u2max, q, gravity_spin);
}

void Simulation::renew_gravity() {
    // The change from the held force it replaces is the error the hold had reached (one
    // serial pass: the same on any thread count); with a tolerance it sets the next interval.
    State& s = state;
    const std::size_t n = s.size();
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
        // the change grows with the interval: aim the next one at the tolerance, moving by
        // at most a factor 2 per evaluation
        double f = gravity_change > 0.0 ? gravity_tolerance / gravity_change : 2.0;
        f = std::clamp(f, 0.5, 2.0);
        const double k = std::floor(double(gravity_every) * f);
        gravity_every = int(std::clamp(k, 1.0, double(std::max(1, gravity_max_every))));
    }
    gravity_next = step_count + std::uint64_t(gravity_every);
}

void Simulation::advance(std::uint64_t nsteps) {
    // a kick is put off only when its factors are bounded (sound_after_kick's premise)
    if (nsteps > 0) {
        check_start();
        track_motion();
    }
    const bool fuse = nsteps > 1 && kick_factors_bounded();
    // the kick's factors, once for the call (masses and radii do not change inside it)
    struct Cached {
        bool& on;
        ~Cached() { on = false; }
    } cached{m_kick_cached};
    if (nsteps > 1 && gravity && gravity_scheme == GravityScheme::Corotating) kick_factors();
    for (std::uint64_t k = 0; k < nsteps; ++k) step_once(fuse && k + 1 < nsteps);
}

void Simulation::kick_factors() {
    fill_kick_factors();
    m_kick_cached = true;
}

void Simulation::fill_kick_factors() {
    const State& s = state;
    const std::size_t n = s.size();
    const double h = 0.5 * dt;
    m_kick_v.resize(n);
    m_kick_w.resize(n);
    for (std::size_t i = 0; i < n; ++i) {
        m_kick_v[i] = h / s.m[i];
        m_kick_w[i] = h / s.inertia(i);
    }
}

}  // namespace rubble
