#pragma once
/// Particle state as a structure of arrays, in normalized units (docs/model.md section 1).

#include <Eigen/Core>
#include <Eigen/Geometry>

#include <cstdint>
#include <vector>

namespace rubble {

using Vec3 = Eigen::Vector3d;

/// Region label of a grain (docs/model.md section 2); fixed at preparation.
enum class Region : std::uint8_t { Shell = 0, Core = 1 };

/// The particles. Arrays are indexed by slot; `id` is the stable identity that
/// survives reordering and is what contact history and outputs refer to.
struct State {
    std::vector<Vec3> x;              ///< position x_i [R]
    std::vector<Vec3> v;              ///< velocity v_i [R sqrt(pi rho G)]
    std::vector<Vec3> w;              ///< spin omega_i [sqrt(pi rho G)]
    std::vector<Vec3> f;              ///< total force of the last evaluation [rho R^4 pi rho G]
    std::vector<Vec3> tau;            ///< total torque of the last evaluation
    std::vector<double> r;            ///< radius r_i [R]
    std::vector<double> m;            ///< mass m_i [rho R^3]
    std::vector<std::uint8_t> region; ///< Region as an integer (0 shell, 1 core)
    std::vector<std::uint8_t> active; ///< 1 while the grain takes part in contacts and gravity
    std::vector<std::uint32_t> id;    ///< stable particle id

    /// Number of particles (active or not).
    std::size_t size() const { return x.size(); }
    /// Appends a particle at rest; returns its slot.
    std::size_t add(const Vec3& pos, double radius, double mass, std::uint32_t pid,
                    Region reg = Region::Shell);
    /// Moment of inertia of a solid sphere, (2/5) m r^2.
    double inertia(std::size_t i) const { return 0.4 * m[i] * r[i] * r[i]; }
    /// Resizes every array to n (new entries zero, active).
    void resize(std::size_t n);
    /// Permutes every array so that new slot k holds old slot order[k].
    void reorder(const std::vector<std::size_t>& order);
};

/// The low 21 bits of v spread to every third bit (one axis of a 63-bit Morton key).
std::uint64_t spread_bits3(std::uint64_t v);

/// Slots in the order of a Morton (Z-order) curve through cells of edge `cell` over the
/// particles' bounding box, ties by slot: grains near each other in space get slots near
/// each other, so the contact loop's gathers stay in cache. For State::reorder.
std::vector<std::size_t> spatial_order(const State& s, double cell);

}  // namespace rubble
