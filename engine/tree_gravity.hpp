#pragma once
/// Barnes-Hut tree gravity with quadrupole moments (docs/model.md section 4), behind the
/// `Gravity` interface.
///
/// Method.
/// - The active particles are sorted by a 63-bit Morton key of their position in the
///   bounding cube (stable LSD radix sort from slot order, so ties keep slot order).
/// - An octree is built over the sorted order: a node is a contiguous range of sorted
///   particles; a range of more than `leaf_size` particles is split by the next octant
///   bits of the key (levels where all particles share an octant are skipped). Nodes are
///   stored flat in depth-first (pre-)order with a `next` index (the node after the
///   subtree), so the walk is a loop, not a recursion.
/// - Moments bottom-up in reverse node order: mass, centre of mass, traceless quadrupole
///   Q = sum m (3 r r^T - r^2 I) about the centre of mass (children combined by the
///   parallel-axis rule in child order), and the tight bounding box of the positions.
/// - Opening rule. A node of size s (largest side of its bounding box) whose centre of
///   mass is at distance d from the target is accepted when s / (d - delta) < theta,
///   i.e. d > s/theta + delta, where delta is the offset of the centre of mass from the
///   box centre. The delta term is the safety rule: for theta <= 1 an accepted node has
///   d > s + delta > (sqrt(3)/2) s + delta >= the largest distance of a member from the
///   centre of mass, so the expansion converges, and a node containing the target or
///   close to it is always opened.
/// - Walk per target group. A group is a run of consecutive sibling subtrees holding at
///   most `group_size` particles (contiguous in sorted order). The rule is applied with d
///   the distance from the node's centre of mass to the group's bounding box, so it holds
///   for every target of the group (more conservative than a per-particle walk, and the
///   walk is shared by the group). The walk yields two lists in traversal order: accepted
///   nodes (monopole + quadrupole) and the particles of opened leaves (direct sums; an
///   accepted leaf of one or two particles is also summed directly). Every target of the
///   group sums both lists in list order, in a fixed number of interleaved lanes combined
///   in a fixed order, so the result depends only on the input, never on the number of
///   threads or on memory alignment. The self term is removed exactly (the target's own
///   list entry is swapped for a zero-mass padding entry). No softening.
/// - Precision. The lists hold positions relative to the group's box centre, masses and
///   moments in single precision, and the terms are evaluated and summed in single
///   precision (IEEE float square root and division are correctly rounded, so the bits are
///   as fixed as in double), 64 list entries at a time, each lane's partial sum then added
///   to its double total. The rounding is 5e-7 of a force rms even with one group spanning
///   a whole 3000-point ball (its worst case; tests/unit_tree_gravity.cpp), far below the
///   expansion's 4e-4 at the default theta; the float lanes (twice as many per vector,
///   with a cheaper divider) make the sums about twice as fast (measured at
///   0bf460c: `git show 0bf460c:bench/RESULTS.md`). Direct summation stays in double.
/// - The build is serial and deterministic; the walks run in parallel over groups, each
///   writing only its own particles' forces.
/// Inactive slots are not in the tree and get zero force.
#include "engine/gravity.hpp"

#include <cstddef>
#include <memory>
#include <string>
#include <vector>

namespace rubble {

class TreeGravity final : public Gravity {
public:
    /// Default opening angle: rms relative force error ~4e-4 (target 1e-3) on uniform
    /// random balls of 3000 to 100000 grains, and >10x faster than direct summation at
    /// 30000 (tests/unit_tree_gravity.cpp, bench/RESULTS.md "Gravity (tree vs direct)").
    static constexpr double kDefaultTheta = 0.5;
    /// Default largest number of particles in a leaf.
    static constexpr int kDefaultLeafSize = 16;
    /// Default largest number of particles in a target group.
    static constexpr int kDefaultGroupSize = 32;

    /// theta in (0, 1]; 1 <= leaf_size <= group_size.
    TreeGravity(double g, double theta, int leaf_size = kDefaultLeafSize,
                int group_size = kDefaultGroupSize);
    ~TreeGravity() override;
    TreeGravity(TreeGravity&&) noexcept;
    TreeGravity& operator=(TreeGravity&&) noexcept;

    /// Builds the tree of the active particles and evaluates every force (buffers are
    /// kept between calls).
    void forces(const State& s, std::vector<Vec3>& force) override;
    /// sum_i 0.5 m_i phi_i with phi_i from the same tree and opening rule (approximate).
    double potential(const State& s) const override;
    std::string name() const override { return "tree"; }

    double theta() const { return theta_; }
    int leaf_size() const { return leaf_size_; }
    int group_size() const { return group_size_; }

    /// Counts of the last forces() call.
    struct Stats {
        std::size_t particles = 0;     ///< active particles in the tree
        std::size_t nodes = 0;         ///< tree nodes
        std::size_t leaves = 0;        ///< leaves
        std::size_t groups = 0;        ///< target groups
        double node_terms = 0.0;       ///< multipole interactions per particle
        double particle_terms = 0.0;   ///< direct interactions per particle
    };
    const Stats& stats() const { return stats_; }

    struct Impl; ///< tree and per-thread buffers (tree_gravity.cpp)

private:
    double theta_;
    int leaf_size_;
    int group_size_;
    std::unique_ptr<Impl> impl_;
    Stats stats_;
};

}  // namespace rubble
