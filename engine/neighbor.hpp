#pragma once
/// Verlet neighbour list built from a cell list, and the contact history it carries.

#include "engine/contact_law.hpp"
#include "engine/state.hpp"

#include <cstdint>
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

/// Candidate pairs within r_i + r_j + skin, with per-pair history and the
/// per-particle gather index. Pair (i, j) always has id[i] < id[j].
class NeighborList {
public:
    /// skin: extra distance beyond contact kept in the list [R].
    explicit NeighborList(double skin_ = 0.0) : skin(skin_) {}

    double skin;                          ///< Verlet skin [R]
    std::vector<std::uint32_t> pi, pj;    ///< slots of each pair (id[pi] < id[pj])
    std::vector<std::uint64_t> key;       ///< pair_key of each pair
    std::vector<History> hist;            ///< history of each pair (zero when open)
    std::vector<std::uint32_t> offset;    ///< CSR: entries of slot k are [offset[k], offset[k+1])
    std::vector<std::uint32_t> entry;     ///< 2 * pair + (0 if the slot is pi, 1 if pj)
    std::vector<Vec3> x_ref;              ///< positions at the last build
    std::uint64_t builds = 0;             ///< number of builds so far

    /// True when the list may miss a contact: some active particle has moved more than
    /// skin / 2 from its build position, even after removing the best-fitting rigid
    /// motion of all active particles (which changes no pair distance), or the particle
    /// count changed.
    bool stale(const State& s) const;
    /// Rebuilds from the state, carrying every closed contact's history over by key.
    void build(const State& s);
    /// Closed contacts, sorted by key (the canonical contact store).
    std::vector<ContactRecord> contacts() const;
    /// Replaces the history with the given records (after build(); unknown keys are an error).
    void restore(const std::vector<ContactRecord>& records);
    /// Re-creates a list saved as (pi, pj, key, hist, x_ref, builds) for n slots: the gather
    /// index is rebuilt exactly as build() makes it, so stepping continues bit for bit.
    void assign(std::vector<std::uint32_t> pi_, std::vector<std::uint32_t> pj_,
                std::vector<std::uint64_t> key_, std::vector<History> hist_,
                std::vector<Vec3> x_ref_, std::uint64_t builds_, std::size_t n);
    /// Number of pairs in the list.
    std::size_t size() const { return pi.size(); }

private:
    void assign_history(std::vector<ContactRecord> old);
    void index(std::size_t n);
};

}  // namespace rubble
