#pragma once
/// Aggregate preparation (docs/model.md section 7): random cloud, gravitational collapse
/// with drag, compaction in a shrinking rigid spherical wall, relaxation, centre of
/// mass to the origin, momenta zeroed.

#include "engine/gravity.hpp"
#include "engine/simulation.hpp"
#include "engine/state.hpp"

#include <functional>
#include <memory>
#include <stdexcept>
#include <string>

namespace rubble {

/// The preparation's settings a scene gives (its `preparation` section, ContactSpec's
/// sibling): the one home of their defaults.
struct PreparationSettings {
    double collapse_time = 10.0;    ///< stage 2 duration [1/sqrt(pi rho G)]
    double drag = 0.5;              ///< drag rate in stages 2-3 [sqrt(pi rho G)]
    double compaction_time = 4.0;   ///< stage 3: wall radius shrinks linearly to R
    /// The wall stops shrinking once the interior filling fraction (filling_fraction of the
    /// centres within 0.8 of the dynamical radius, what the report gives) reaches this;
    /// 0: by the wall pressure alone.
    double target_filling = 0.63;
    /// The wall also stops once the pressure on it exceeds this [pi rho^2 G R^2]: a bound
    /// that keeps a packing which cannot reach target_filling from being crushed.
    double wall_pressure = 10.0;
    double relax_time = 2.0;        ///< after the wall is removed, no drag but the dashpot
    /// Sliding friction of the contacts in stages 2-3 and the relaxation (a preparation
    /// device: frictional grains jam looser than frictionless ones; rolling, cohesion and
    /// the run's own friction stay off until the spin-up).
    double mu = 0.3;
    int gravity_every = 50;         ///< gravity cadence during preparation

    bool operator==(const PreparationSettings&) const = default; ///< every member equal
};

/// Settings of the preparation stages: the scene's, and those only the engine sets.
struct PreparationParams : PreparationSettings {
    double wall_hold_time = 1.0;    ///< stage 3: wall held where it stopped
    double release_time = 1.0;      ///< stage 3: the wall withdrawn slowly, drag on
    double release_expansion = 0.02; ///< stage 3: the wall's radius grows by this fraction
    double radius = 1.0;            ///< final wall radius R
    /// Stage 1 postscript: the cloud is stretched along its principal axes (never shrunk)
    /// so that its second moments are isotropic, removing the random ellipsoidal seed that
    /// the collapse would otherwise amplify into an elongated body.
    bool isotropic_cloud = true;
    double max_overlap = 0.05;      ///< overlap guard (fraction of the smaller radius)
};

/// What the preparation measured.
struct PackingReport {
    double filling_fraction;        ///< grain volume of centres within 0.8 R over that sphere's volume
    double filling_fraction_outer;  ///< total grain volume over the sphere of the outer radius
                                    ///< (after scaling; total over the R sphere is 0.63 / (R_dyn/R)^3)
    double outer_radius;            ///< max |x_i| + r_i after relaxation [R]
    double wall_radius;             ///< radius where the wall stopped [R]
    double wall_stop_filling;       ///< interior filling fraction when the wall stopped
    double wall_stop_pressure;      ///< pressure on the wall when it stopped [pi rho^2 G R^2]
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
/// frictionless and cohesionless (model.md 7.6: friction and cohesion of the run start at
/// spin-up); the preparation's own sliding friction is `p.mu`.
/// `progress(stage, sim)` is called now and then. Returns the prepared state.
State prepare_packing(State cloud, const ContactParams& contact, double dt,
                      std::unique_ptr<Gravity> gravity, const PreparationParams& p,
                      PackingReport& report,
                      const std::function<void(const std::string&, const Simulation&)>& progress = {});

/// Writes a packing (positions, radii, masses, ids) with string attributes.
void write_packing(const std::string& path, const State& s, const std::string& key,
                   const std::string& description, const PackingReport& report);
/// A packing file that cannot be verified: its seal or its checksum does not match, or it
/// was written before packings were sealed.
class PackingDamaged : public std::runtime_error {
public:
    using std::runtime_error::runtime_error;
};

/// Reads a packing written by write_packing; the key must match (else throws), the file
/// must be sealed and its contents match their checksum (else PackingDamaged: the cache
/// prepares it again).
State read_packing(const std::string& path, const std::string& key, PackingReport* report = nullptr);

}  // namespace rubble
