#pragma once
/// Aggregate preparation (MODEL.md section 7): random cloud, gravitational collapse
/// with drag, compaction in a shrinking rigid spherical wall, relaxation, centre of
/// mass to the origin, momenta zeroed.

#include "engine/gravity.hpp"
#include "engine/simulation.hpp"
#include "engine/state.hpp"

#include <functional>
#include <memory>
#include <string>

namespace rubble {

/// Settings of the preparation stages.
struct PreparationParams {
    double collapse_time = 10.0;    ///< stage 2 duration [1/sqrt(pi rho G)]
    double drag = 0.5;              ///< drag rate in stages 2-3 [sqrt(pi rho G)]
    double compaction_time = 4.0;   ///< stage 3: wall radius shrinks linearly to R
    double wall_hold_time = 1.0;    ///< stage 3: wall held at R
    double relax_time = 2.0;        ///< after the wall is removed, no drag but the dashpot
    double radius = 1.0;            ///< final wall radius R
    /// The wall stops shrinking once the pressure on it exceeds this [pi rho^2 G R^2]:
    /// polydisperse frictionless grains jam near phi = 0.64 in the bulk but looser at a
    /// wall, so a wall forced all the way to R (where sum r^3 = 0.63 R^3) would crush them.
    double wall_pressure = 1.0;
    int gravity_every = 50;         ///< gravity cadence during preparation
    double max_overlap = 0.05;      ///< overlap guard (fraction of the smaller radius)
};

/// What the preparation measured.
struct PackingReport {
    double filling_fraction;        ///< grain volume of centres within 0.8 R over that sphere's volume
    double filling_fraction_outer;  ///< total grain volume over the sphere of the outer radius
                                    ///< (after scaling; total over the R sphere is 0.63 / (R_dyn/R)^3)
    double outer_radius;            ///< max |x_i| + r_i after relaxation [R]
    double wall_radius;             ///< radius where the wall stopped [R]
    double dynamical_radius;        ///< sqrt(5 I_mean / 2M) before lengths were scaled to R [R]
    double ellipticity;             ///< DEEVE ellipticity of the whole packing
    double max_overlap;             ///< largest overlap over the smaller radius
    double kinetic_before_zero;     ///< kinetic energy just before the momenta were zeroed
    std::size_t contacts;           ///< closed contacts
    std::uint64_t steps;            ///< steps taken
};

/// Bulk filling fraction: grain volume of the particles whose centres lie within
/// `radius` of the centre of mass, over the volume of that sphere (centre counting,
/// unbiased for a homogeneous packing).
double filling_fraction(const State& s, double radius);

/// Runs stages 2-4 on a cloud (stage 1 is random_cloud). The contact parameters must be
/// frictionless and cohesionless (MODEL 7.6: friction and cohesion start at spin-up).
/// `progress(stage, sim)` is called now and then. Returns the prepared state.
State prepare_packing(State cloud, const ContactParams& contact, double dt,
                      std::unique_ptr<Gravity> gravity, const PreparationParams& p,
                      PackingReport& report,
                      const std::function<void(const std::string&, const Simulation&)>& progress = {});

/// Writes a packing (positions, radii, masses, ids) with string attributes.
void write_packing(const std::string& path, const State& s, const std::string& key,
                   const std::string& description, const PackingReport& report);
/// Reads a packing written by write_packing; the key must match (else throws).
State read_packing(const std::string& path, const std::string& key, PackingReport* report = nullptr);

}  // namespace rubble
