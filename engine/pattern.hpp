#pragma once
/// Failure patterns as numbers (docs/model.md section 9.1): how and where a body gives way,
/// measured at every hold end from the state and the state at the start of the spin-up.
///
/// The displacement field is each grain's displacement since the start with the body's
/// least-squares rigid motion removed (the mass-weighted Kabsch fit: the rotation R and the
/// centres of mass c_0, c that minimise sum m |x - c - R (x_0 - c_0)|^2), expressed in the
/// frame of the start: u = R^T (x - c) - (x_0 - c_0). Its summaries by region, by depth and
/// by latitude, the outline's radii, the deepest dent and the mass lost go into the hold
/// record; a label (failure_pattern) is derived from them by documented thresholds, with
/// the numbers beside it.

#include "engine/hold_record.hpp"
#include "engine/measure.hpp"
#include "engine/state.hpp"

#include <cstdint>
#include <string>
#include <vector>

namespace rubble {

/// The state at the start of the spin-up, as the pattern measures compare with it. Per slot.
struct PatternReference {
    std::vector<Vec3> x;                ///< positions at the start [R] (empty: not taken)
    /// Per slot: 1 for a grain of the surface layer at the start, 2 for one of the layer
    /// beneath it, 0 for the grains deeper down and those not in the body.
    std::vector<std::uint8_t> surface;
    std::vector<std::uint8_t> body;     ///< 1 for a grain of the main body at the start
    double grain_radius = 0.0;          ///< mean radius of the body's grains [R]
    double body_radius = 0.0;           ///< the body's outer radius at the start, max |x_0 - c_0| + r [R]
    /// Hold at whose start the reference was taken: 0 for the spin-up's start; a run
    /// resumed from a checkpoint written before the pattern measures takes it at the resume.
    int since_hold = 0;

    bool taken() const { return !x.empty(); } ///< a reference was taken
};

/// The reference of the state now: positions, the main body (main, per slot), its surface
/// layer and grain radius. The surface layer: directions from the centre of mass are split
/// into equal-area cells (bands of equal height in sin(latitude), twice as many longitudes);
/// a grain is in it when its outer edge |x_0 - c_0| + r lies within one mean grain diameter
/// of the outermost edge of its cell, in the layer beneath it when within two more.
PatternReference pattern_reference(const State& s, const std::vector<std::uint8_t>& main,
                                   int since_hold = 0);

/// Fills the pattern columns of r (HoldRecord::disp_mean ... largest_fragment) from the state,
/// its census c (total_mass: the initial total mass) and the reference. A reference not taken,
/// or a body of fewer than 3 grains in common with it, leaves the displacement columns 0.
void measure_pattern(const State& s, const BodyCensus& c, const PatternReference& ref,
                     double total_mass, HoldRecord& r);

/// The least-squares rigid motion of the grains with use[i] != 0 from x0 to x, mass-weighted:
/// x ~ c + R (x0 - c0). Returns R (a proper rotation); c0 and c are set.
Eigen::Matrix3d rigid_fit(const State& s, const std::vector<Vec3>& x0,
                          const std::vector<std::uint8_t>& use, Vec3& c0, Vec3& c);

/// The thresholds of the failure-pattern label (docs/defaults.md, "Failure patterns").
struct PatternThresholds {
    /// fission: a component besides the main body of at least this fraction of the mass.
    double fission_fraction = 0.05;
    /// shedding: the main body has lost more than this fraction of the mass (the mass-loss
    /// failure threshold, about 6 grains of 3000).
    double shed_fraction = 0.002;
    /// deformed: the 90th percentile of |u|, or the mean |u| of the core, at least this many
    /// grain radii (elastic bulging stays below it; see docs/defaults.md).
    double deformed = 0.5;
    /// surface_flow: at middle latitudes the surface layer's motion is mostly tangential
    /// and mostly toward the equator (surf_toward_eq >= toward * surf_tangential_mid) ...
    double toward = 0.5;
    /// ... and it moves toward the equator at least `slip` times as far as the layer beneath
    /// it: it slides over that layer. (A body flattening as a whole moves its surface
    /// toward the equator too, but each layer about in proportion to its radius: about 1.2
    /// times the layer beneath at N = 3000.)
    double slip = 2.0;
    /// internal: the layer beneath the surface moves at least this fraction of the surface
    /// layer's mean |u|: the deformation reaches inside the body.
    double reaches = 0.5;
};

/// The labels failure_pattern gives, in the order of its tests.
inline constexpr const char* kPatternLabels[] = {"fission",      "shedding", "none",
                                                 "surface_flow", "internal", "mixed"};

/// The label of holds[k], the first of these that holds:
/// - fission: the largest fragment of holds[0..k] reached fission_fraction;
/// - shedding: holds[k].lost_fraction > shed_fraction;
/// - none: not deformed (PatternThresholds::deformed);
/// - surface_flow: surf_tangential_mid > |surf_radial_mid|, surf_toward_eq > 0,
///   surf_toward_eq >= toward * surf_tangential_mid and surf_toward_eq >= slip * sub_toward_eq;
/// - internal: disp_subsurface >= reaches * disp_surface (the deformation reaches below the
///   surface layer: the body yields from the inside, or as a whole);
/// - mixed: deformed, but neither signature (the surface layer moving alone, not toward
///   the equator).
/// Throws std::out_of_range for k >= holds.size().
std::string failure_pattern(const std::vector<HoldRecord>& holds, std::size_t k,
                            const PatternThresholds& t = {});

} // namespace rubble
