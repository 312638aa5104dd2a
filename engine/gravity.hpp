#pragma once
/// Self-gravity (docs/model.md section 4) behind one interface: direct summation is the
/// exact reference; a tree implements the same interface.

#include "engine/state.hpp"

#include <memory>
#include <string>
#include <vector>

namespace rubble {

/// Newtonian self-gravity between active particle centres, without softening.
class Gravity {
public:
    explicit Gravity(double g) : G(g) {}
    virtual ~Gravity() = default;
    /// Gravitational force on every slot (zero for inactive ones) into `force`.
    virtual void forces(const State& s, std::vector<Vec3>& force) = 0;
    /// Total potential energy -sum_{i<j} G m_i m_j / d_ij of the active particles.
    virtual double potential(const State& s) const = 0;
    /// Name of the method, for logs and results.
    virtual std::string name() const = 0;

    double G; ///< gravitational constant (1/pi in normalized units)
};

/// Direct O(N^2) summation. Each particle sums its own partners in slot order, so
/// the result is the same on any number of threads.
class DirectGravity final : public Gravity {
public:
    using Gravity::Gravity;
    void forces(const State& s, std::vector<Vec3>& force) override;
    /// Forces on the listed active slots only (out[k] for targets[k]), by the same
    /// arithmetic as forces(): the reference of the tree benchmark's subsampled targets.
    void forces_on(const State& s, const std::vector<std::size_t>& targets,
                   std::vector<Vec3>& out) const;
    double potential(const State& s) const override;
    std::string name() const override { return "direct"; }
};

}  // namespace rubble
