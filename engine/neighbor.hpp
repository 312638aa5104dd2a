#pragma once
/// Verlet neighbour list built from a cell list, and the contact history it carries.

#include "engine/contact_law.hpp"
#include "engine/state.hpp"

#include <array>
#include <cstddef>
#include <cstdint>
#include <new>
#include <vector>

namespace rubble {

/// Key of a contact: the two stable ids, lower first. History is stored under it,
/// so it survives list rebuilds and particle reordering.
inline std::uint64_t pair_key(std::uint32_t a, std::uint32_t b) {
    return a < b ? (std::uint64_t(a) << 32) | b : (std::uint64_t(b) << 32) | a;
}

/// One closed contact's history, as saved and hashed: sorted by key.
struct ContactRecord {
    std::uint64_t key; ///< pair_key of the two ids
    History h;         ///< history, oriented from the lower id (i) to the higher (j)
};

/// An allocator whose blocks start on a multiple of kAlign bytes.
template <class T, std::size_t kAlign> struct AlignedAllocator {
    using value_type = T;
    template <class U> struct rebind { using other = AlignedAllocator<U, kAlign>; };
    AlignedAllocator() = default;
    template <class U> AlignedAllocator(const AlignedAllocator<U, kAlign>&) {}
    T* allocate(std::size_t n) {
        return static_cast<T*>(::operator new(n * sizeof(T), std::align_val_t(kAlign)));
    }
    void deallocate(T* p, std::size_t) { ::operator delete(p, std::align_val_t(kAlign)); }
    template <class U> bool operator==(const AlignedAllocator<U, kAlign>&) const { return true; }
};

/// The pairs' contact histories, ten values a pair (s, M and n by component, then the age),
/// stored in tiles of kTile pairs: a tile holds its pairs' values of column 0 (one cache
/// line of 8 doubles), then of column 1, and so on. The pair loop loads and stores eight
/// pairs' values of a column as one vector, and walks the history as one stream of tiles
/// rather than ten streams of columns (at 100 000 grains 0.82-0.87 of the loop's time,
/// measured at 0bf460c: `git show 0bf460c:bench/RESULTS.md`). The list is padded to whole
/// tiles with zero histories.
class HistoryColumns {
public:
    static constexpr int kColumns = 10;       ///< sx sy sz Mx My Mz nx ny nz age
    static constexpr std::size_t kTile = kHistoryTile;            ///< pairs a tile
    static constexpr std::size_t kTileDoubles = kTile * kColumns; ///< doubles a tile
    /// np zero histories.
    void assign(std::size_t np) {
        m_np = np;
        m_data.assign((np + kTile - 1) / kTile * kTileDoubles, 0.0);
    }
    std::size_t size() const { return m_np; }
    /// Column c of the first tile: pair k's value of column c is at
    /// tiles(c)[(k / kTile) * kTileDoubles + k % kTile] (the pair loop's view); nullptr for
    /// an empty list.
    double* tiles(int c) { return m_np ? m_data.data() + std::size_t(c) * kTile : nullptr; }
    const double* tiles(int c) const {
        return m_np ? m_data.data() + std::size_t(c) * kTile : nullptr;
    }
    double value(std::size_t k, int c) const { return m_data[index(k, c)]; }
    double age(std::size_t k) const { return value(k, 9); }
    /// Pair k is a contact with a history: it has been evaluated closed, which sets its
    /// normal (a unit vector; an open pair's history is zero). Its age may still be 0
    /// after an evaluation that does not advance the springs (Simulation::refresh_forces).
    bool exists(std::size_t k) const {
        return value(k, 6) != 0.0 || value(k, 7) != 0.0 || value(k, 8) != 0.0;
    }
    History get(std::size_t k) const {
        const double* t = m_data.data() + index(k, 0);
        History h;
        h.s = Vec3(t[0], t[kTile], t[2 * kTile]);
        h.M = Vec3(t[3 * kTile], t[4 * kTile], t[5 * kTile]);
        h.n = Vec3(t[6 * kTile], t[7 * kTile], t[8 * kTile]);
        h.age = t[9 * kTile];
        return h;
    }
    void set(std::size_t k, const History& h) {
        double* t = m_data.data() + index(k, 0);
        for (int c = 0; c < 3; ++c) {
            t[std::size_t(c) * kTile] = h.s[c];
            t[std::size_t(3 + c) * kTile] = h.M[c];
            t[std::size_t(6 + c) * kTile] = h.n[c];
        }
        t[9 * kTile] = h.age;
    }
    /// The histories as rows (for the checkpoint, which stores them as before).
    std::vector<History> rows() const {
        std::vector<History> out(size());
        for (std::size_t k = 0; k < out.size(); ++k) out[k] = get(k);
        return out;
    }
    void assign_rows(const std::vector<History>& rows) {
        assign(rows.size());
        for (std::size_t k = 0; k < rows.size(); ++k) set(k, rows[k]);
    }

private:
    static std::size_t index(std::size_t k, int c) {
        return (k / kTile) * kTileDoubles + std::size_t(c) * kTile + k % kTile;
    }
    std::size_t m_np = 0;
    std::vector<double, AlignedAllocator<double, 64>> m_data;
};

/// What the grains did since the list's last staleness test, as the steps' drifts bound
/// it (NeighborList::stale_after): against a frame turning about the origin, every active
/// grain's displacement x_new - Q x_old is at most moved plus the frame's curvature term.
struct Drift {
    /// Sum over the drifts of dt max |v - Omega x| over the active grains (Omega the frame's
    /// spin, x before the drift); +infinity: not known (the full test).
    double moved = 0.0;
    /// The frame's rotation over the drifts, Q = turn(Omega, dt) composed (row-major).
    std::array<double, 9> turn{1, 0, 0, 0, 1, 0, 0, 0, 1};
    /// Sum of the drifts' angles |Omega| dt.
    double angle = 0.0;
};

/// Candidate pairs within r_i + r_j + skin, with per-pair history and the
/// per-particle gather index. Pair (i, j) always has id[i] < id[j], and both grains
/// are active: a grain that leaves (model.md 6) leaves the list at the rebuild that follows.
///
/// The list is held in two parts, each in slot order (ascending lower slot, then higher
/// slot): the near pairs [0, near), in contact or within near_margin() of it at the
/// last build, and every pair that has closed since, which the pair loop evaluates
/// every step; then the far pairs [near, size()), open and with zero history, of which
/// a step only tests that none has closed (far_closed(); if one has, partition() moves
/// it near before the forces). A grain's contacts are summed in the order of its
/// partners' slots whatever the split, so the forces do not depend on it: the same
/// bits as one list evaluated whole.
class NeighborList {
public:
    /// skin: extra distance beyond contact kept in the list [R].
    explicit NeighborList(double skin_ = 0.0) : skin(skin_) {}

    double skin;                          ///< Verlet skin [R]
    std::vector<std::uint32_t> pi, pj;    ///< slots of each pair (id[pi] < id[pj])
    std::vector<std::uint64_t> key;       ///< pair_key of each pair
    HistoryColumns hist;                  ///< history of each pair (zero when open)
    /// Per-pair constants of the contact law, derived from the state at build and assign
    /// with the law's own arithmetic (contact_law.hpp), so that the pair loop loads them
    /// instead of computing them every step: region_pair() of the two grains; the
    /// cohesion area 2 pi r_i^2 r_j^2 / (r_i^2 + r_j^2); the rolling radius
    /// r_i r_j / (r_i + r_j); the reduced rotational inertia I_i I_j / (I_i + I_j) with
    /// I = 1.4 m r^2.
    std::vector<std::int32_t> regions;
    std::vector<double> coh_area, roll_radius, roll_inertia;
    std::vector<std::uint32_t> offset;    ///< CSR: entries of slot k are [offset[k], offset[k+1])
    std::vector<std::uint32_t> entry;     ///< 2 * pair + (0 if the slot is pi, 1 if pj)
    std::vector<Vec3> x_ref;              ///< positions at the last build
    std::uint64_t builds = 0;             ///< number of builds so far
    bool split = true;                    ///< false: every pair near (the reference)
    std::uint64_t near = 0;               ///< pairs [0, near) are near, the rest far
    std::uint64_t partitions = 0;         ///< partitions so far: one per build, one per far pair closing

    /// The staleness test's memory (stale_after()): while reach >= 0, every active grain
    /// lies within reach of where the rigid motion `motion` carries its x_ref, x -> R (x_ref
    /// - c_ref) + c, and the list holds every pair that can close while reach stays below
    /// skin / 2. motion holds R (row-major), c, c_ref, then the scale of the coordinates
    /// (what the rounding slack is taken relative to). Negative: not known (a full test next).
    /// Saved in checkpoints, so that a restarted run tests on the same steps.
    std::array<double, 16> motion{1, 0, 0, 0, 1, 0, 0, 0, 1, 0, 0, 0, 0, 0, 0, 0};
    double reach = -1.0;

    /// True when the list may miss a contact: some active particle has moved more than
    /// skin / 2 from its build position, even after removing the best-fitting rigid
    /// motion of all active particles (which changes no pair distance), or the particle
    /// count changed. The full test, every time; reads and changes no memory.
    bool stale(const State& s) const;
    /// stale() with the motion bound: d bounds how the grains moved since the last
    /// stale_after() or build (the step's drift), or d.moved is +infinity when that is
    /// not known. The motion turns with the frame (R <- Q R, c <- Q c), and reach grows by
    /// d.moved and the curvature term (angle^2 / 2 + angle^3 / 6) |x| (and a rounding
    /// slack): while it stays below skin / 2 the list is fresh with no pass over the
    /// grains. Otherwise the full test, which sets reach and motion anew from its fit when
    /// the list is fresh. Sufficient as stale() is, but not on the same steps: the rebuilds
    /// may come later, which moves no bit of a run (the skin is a cost knob).
    bool stale_after(const State& s, const Drift& d);
    /// Whether reach still bounds every active grain's distance from where motion carries
    /// its x_ref, in the state as it is: one pass, for a call's start, where the state may
    /// have been changed from outside the steps. False when reach is not known.
    bool motion_holds(const State& s) const;
    /// Rebuilds from the state, carrying every closed contact's history over by key,
    /// then partitions.
    void build(const State& s);
    /// True when some far pair is in contact at the state's positions (the pair loop's
    /// own test: |d|^2 < (r_i + r_j)^2).
    bool far_closed(const State& s) const;
    /// far_closed(), on the steps where a far pair can have closed: each test leaves the
    /// room min (|d| - r_i - r_j) over the far pairs (bounded below with one square root),
    /// and each stale_after() with a known drift takes twice its bound off it (two grains
    /// each moved that far at most against one rigid frame, which keeps distances). While
    /// the room is positive no far pair has closed and no pass is made, so the partitions
    /// come on the same steps as with far_closed() every step. Not saved: a restarted run
    /// tests at its first step and finds the same.
    bool far_closed_after(const State& s);
    /// Splits the list anew, keeping the slot order of each part: near are the pairs in
    /// contact or with a gap below near_margin(), and unless fresh (as after a build)
    /// the pairs near already; the others go far, their history zeroed (an open pair's
    /// history ends, as the pair loop would end it). The per-pair constants and the
    /// gather index (near pairs only) are rebuilt.
    void partition(const State& s, bool fresh = false);
    /// Gap below which an open pair is put near at a build: a tenth of the skin, so
    /// that the contacts about to close are evaluated from the start. On the study's
    /// N = 3000 aggregate it keeps 3 % more pairs near than are in contact and leaves
    /// 14 % of the list far, at 9 partitions in 5 holds (with no margin: 396).
    double near_margin() const { return 0.1 * skin; }
    /// Closed contacts, sorted by key (the canonical contact store).
    std::vector<ContactRecord> contacts() const;
    /// Replaces the history with the given records (after build(); unknown keys are an error).
    void restore(const std::vector<ContactRecord>& records);
    /// Re-creates a list saved as (pi, pj, key, hist, x_ref, builds) for state s: the
    /// gather index and the per-pair constants are rebuilt exactly as build() makes them, so
    /// stepping continues bit for bit. A pair out of range or with an inactive grain is
    /// an error.
    /// near_: the near part's length as saved (above the pair count: every pair near,
    /// as lists saved before the partition were).
    void assign(std::vector<std::uint32_t> pi_, std::vector<std::uint32_t> pj_,
                std::vector<std::uint64_t> key_, HistoryColumns hist_,
                std::vector<Vec3> x_ref_, std::uint64_t builds_, const State& s,
                std::uint64_t near_ = ~std::uint64_t(0));
    /// Number of pairs in the list.
    std::size_t size() const { return pi.size(); }

private:
    void carry_history(const State& s, const std::vector<std::uint32_t>& npi,
                       const std::vector<std::uint32_t>& npj,
                       const std::vector<std::uint64_t>& nkey, HistoryColumns& nhist) const;
    void index(const State& s);
    /// The pairs' indices in slot order (the near and far parts merged), or nothing when
    /// a part is not in slot order (a list assigned from elsewhere).
    std::vector<std::uint32_t> slot_order() const;
    /// A digest of the slots' ids (FNV-1a): equal when no slot changed its grain.
    static std::uint64_t ids_digest(const State& s);
    std::uint64_t m_ids = 0; ///< ids_digest() at the last build or assign
    /// far_closed_after()'s room: no far pair's gap is below it; not positive: not known.
    double m_far_room = -1.0;
    /// The buffers the last build or partition replaced, kept for the next one to fill and
    /// swap in: a fresh allocation of the list's size (46 MB of history at 100 000 grains)
    /// is mapped anew by the system and page-faulted in as it is zeroed, which on a ringing
    /// 100 000 ball took 13 % of the step (measured at 0bf460c).
    std::vector<std::uint32_t> m_spare_pi, m_spare_pj;
    std::vector<std::uint64_t> m_spare_key;
    HistoryColumns m_spare_hist;
};

}  // namespace rubble
