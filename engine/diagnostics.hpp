#pragma once
/// Energies, momenta and the state digest.

#include "engine/simulation.hpp"

#include <cstdint>
#include <string>

namespace rubble {

/// Energies and momenta of the active particles.
struct Energies {
    double kinetic_translation = 0.0; ///< sum m v^2 / 2
    double kinetic_spin = 0.0;        ///< sum I w^2 / 2
    double elastic = 0.0;             ///< Hertz energy sum (2/5) k_n xi^{5/2}
    double spring = 0.0;              ///< tangential and rotational spring energy
    /// Cohesive potential U_c = -sum F_c xi over the closed contacts, F_c = coh_area sigma_yy
    /// the constant attraction of model.md 3.1 (its force -dU_c/dx_i = -F_c n); <= 0
    double cohesive = 0.0;
    double gravitational = 0.0;       ///< -sum G m_i m_j / d_ij
    Vec3 momentum = Vec3::Zero();     ///< sum m v
    Vec3 angular_momentum = Vec3::Zero(); ///< sum m x cross v + I w (about the origin)
    /// Kinetic plus elastic plus cohesive plus gravitational (springs excluded: they are
    /// dissipative): the Hamiltonian of an undamped, frictionless body.
    double total() const {
        return kinetic_translation + kinetic_spin + elastic + cohesive + gravitational;
    }
};

/// Computes energies and momenta of the simulation's current state.
Energies energies(const Simulation& sim);

/// 64-bit FNV-1a over bytes; streaming.
class Hasher {
public:
    /// Adds n bytes.
    void add(const void* data, std::size_t n);
    /// Adds a trivially copyable vector's contents and its length.
    template <class T> void add_vector(const std::vector<T>& v) {
        const std::uint64_t n = v.size();
        add(&n, sizeof n);
        if (n) add(v.data(), n * sizeof(T));
    }
    /// The digest so far.
    std::uint64_t value() const { return m_h; }

private:
    std::uint64_t m_h = 1469598103934665603ull;
};

/// Digest of every state array, the contact history (by key), the step and the time.
std::uint64_t state_digest(const Simulation& sim);
/// The digest as 16 hex digits.
std::string hex_digest(std::uint64_t d);

}  // namespace rubble
