#pragma once
/// One hold's record and the one list of its columns: holds.csv (writer and reader),
/// holds.h5, the checkpoint and the database all visit kHoldColumns, in its order, by its
/// names. A plain struct of the standard library only, so that the database layer can hold
/// it without knowing the engine.

#include <cstddef>
#include <string_view>
#include <tuple>

namespace rubble {

/// What a spin-up records at the end of each hold (docs/model.md section 9).
struct HoldRecord {
    int hold = 0;               ///< hold number
    double time = 0.0;          ///< t at the end of the hold [1/sqrt(pi rho G)]
    double imposed_spin = 0.0;  ///< omega_0 + (increments so far) d_omega [sqrt(pi rho G)]
    double measured_spin = 0.0; ///< omega_z of the main body, averaged over the second half of the
                                ///< hold [sqrt(pi rho G)]
    double a1 = 0.0;            ///< DEEVE a_1 [R]
    double a2 = 0.0;            ///< DEEVE a_2 [R]
    double a3 = 0.0;            ///< DEEVE a_3 [R]
    double eps = 0.0;           ///< ellipticity 1 - (q_2 + q_3) / 2
    double mass_fraction = 0.0; ///< main body mass over the initial total mass
    std::size_t fragments = 0;  ///< components other than the main body
    double kinetic = 0.0;       ///< kinetic energy, translation plus spin [rho R^5 pi rho G]
    /// Contact potential energy: Hertz elastic plus the cohesive potential (-F_c xi per closed
    /// contact, negative), Energies::elastic + Energies::cohesive, so that kinetic + elastic
    /// + gravitational is the total energy with cohesion on [rho R^5 pi rho G]
    double elastic = 0.0;
    double gravitational = 0.0; ///< gravitational energy [rho R^5 pi rho G]
    double max_overlap = 0.0;   ///< largest xi / min(r_i, r_j)
    std::size_t contacts = 0;   ///< closed contacts

    // The failure-pattern measures (docs/model.md section 9.1, engine/pattern.hpp), from the
    // state and the state at the start of the spin-up. Displacements are non-rigid (the
    // body's least-squares rigid motion since the start removed), in mean grain radii, over
    // the grains of the main body that were in it at the start. A region without grains
    // gives 0. Added after model version 5 (the physics unchanged): a file written before
    // them holds none (0).
    double disp_mean = 0.0;  ///< mean |u| [grain radii]
    double disp_p90 = 0.0;   ///< 90th percentile of |u| [grain radii]
    double disp_core = 0.0;  ///< mean |u| of core grains [grain radii]
    double disp_shell = 0.0; ///< mean |u| of shell grains [grain radii]
    double core_share = 0.0; ///< the core's part of sum m |u| (0 to 1)
    double disp_surface = 0.0;  ///< mean |u| of the surface layer (at the start) [grain radii]
    double disp_interior = 0.0; ///< mean |u| of the grains below it [grain radii]
    double disp_subsurface = 0.0; ///< mean |u| of the layer beneath it (PatternReference::surface 2) [grain radii]
    double disp_inner = 0.0;    ///< mean |u| of the grains that started within R_0 / 2 [grain radii]
    /// Mean radial part of u (outward positive) of the surface layer, by latitude band at the
    /// start (equatorial |lat| < 30 deg, middle 30-60, polar > 60) [grain radii]
    double surf_radial_eq = 0.0;
    double surf_radial_mid = 0.0; ///< see surf_radial_eq
    double surf_radial_pol = 0.0; ///< see surf_radial_eq
    /// Mean magnitude of the tangential part of u of the surface layer, by band [grain radii]
    double surf_tangential_eq = 0.0;
    double surf_tangential_mid = 0.0; ///< see surf_tangential_eq
    double surf_tangential_pol = 0.0; ///< see surf_tangential_eq
    /// Mean meridional part of u toward the equator of the surface grains above 15 deg of
    /// latitude (positive: toward the equator) [grain radii]
    double surf_toward_eq = 0.0;
    double sub_toward_eq = 0.0; ///< the same of the layer beneath the surface layer [grain radii]
    double radius_eq = 0.0;  ///< mean distance from the centre of mass of the equatorial surface grains [R]
    double radius_pol = 0.0; ///< the same of the polar surface grains [R]
    /// Deepest dent: the largest inward mean radial u of a surface patch against the mean of
    /// its latitude band (the axisymmetric flattening removed; >= 0) [grain radii]
    double dent = 0.0;
    double lost_fraction = 0.0;    ///< mass of the start's main body no longer in it, over the initial mass
    double lost_low_lat = 0.0;     ///< the part of that mass that started below 30 deg of latitude (0 to 1)
    double largest_fragment = 0.0; ///< the largest component besides the main body, over the initial mass
};

/// A named member of a record type: one column of its table.
template <class T, class M> struct Column {
    const char* name;
    M T::*member;
    /// Added after the first files: a file written before it lacks the column, which then
    /// reads as the member's default (0).
    bool added = false;
};

/// The columns of a hold record, in the order of every file and table that holds them.
inline constexpr auto kHoldColumns = std::tuple{
    Column<HoldRecord, int>{"hold", &HoldRecord::hold},
    Column<HoldRecord, double>{"time", &HoldRecord::time},
    Column<HoldRecord, double>{"imposed_spin", &HoldRecord::imposed_spin},
    Column<HoldRecord, double>{"measured_spin", &HoldRecord::measured_spin},
    Column<HoldRecord, double>{"a1", &HoldRecord::a1},
    Column<HoldRecord, double>{"a2", &HoldRecord::a2},
    Column<HoldRecord, double>{"a3", &HoldRecord::a3},
    Column<HoldRecord, double>{"eps", &HoldRecord::eps},
    Column<HoldRecord, double>{"mass_fraction", &HoldRecord::mass_fraction},
    Column<HoldRecord, std::size_t>{"fragments", &HoldRecord::fragments},
    Column<HoldRecord, double>{"kinetic", &HoldRecord::kinetic},
    Column<HoldRecord, double>{"elastic", &HoldRecord::elastic},
    Column<HoldRecord, double>{"gravitational", &HoldRecord::gravitational},
    Column<HoldRecord, double>{"max_overlap", &HoldRecord::max_overlap},
    Column<HoldRecord, std::size_t>{"contacts", &HoldRecord::contacts},
    Column<HoldRecord, double>{"disp_mean", &HoldRecord::disp_mean, true},
    Column<HoldRecord, double>{"disp_p90", &HoldRecord::disp_p90, true},
    Column<HoldRecord, double>{"disp_core", &HoldRecord::disp_core, true},
    Column<HoldRecord, double>{"disp_shell", &HoldRecord::disp_shell, true},
    Column<HoldRecord, double>{"core_share", &HoldRecord::core_share, true},
    Column<HoldRecord, double>{"disp_surface", &HoldRecord::disp_surface, true},
    Column<HoldRecord, double>{"disp_interior", &HoldRecord::disp_interior, true},
    Column<HoldRecord, double>{"disp_subsurface", &HoldRecord::disp_subsurface, true},
    Column<HoldRecord, double>{"disp_inner", &HoldRecord::disp_inner, true},
    Column<HoldRecord, double>{"surf_radial_eq", &HoldRecord::surf_radial_eq, true},
    Column<HoldRecord, double>{"surf_radial_mid", &HoldRecord::surf_radial_mid, true},
    Column<HoldRecord, double>{"surf_radial_pol", &HoldRecord::surf_radial_pol, true},
    Column<HoldRecord, double>{"surf_tangential_eq", &HoldRecord::surf_tangential_eq, true},
    Column<HoldRecord, double>{"surf_tangential_mid", &HoldRecord::surf_tangential_mid, true},
    Column<HoldRecord, double>{"surf_tangential_pol", &HoldRecord::surf_tangential_pol, true},
    Column<HoldRecord, double>{"surf_toward_eq", &HoldRecord::surf_toward_eq, true},
    Column<HoldRecord, double>{"sub_toward_eq", &HoldRecord::sub_toward_eq, true},
    Column<HoldRecord, double>{"radius_eq", &HoldRecord::radius_eq, true},
    Column<HoldRecord, double>{"radius_pol", &HoldRecord::radius_pol, true},
    Column<HoldRecord, double>{"dent", &HoldRecord::dent, true},
    Column<HoldRecord, double>{"lost_fraction", &HoldRecord::lost_fraction, true},
    Column<HoldRecord, double>{"lost_low_lat", &HoldRecord::lost_low_lat, true},
    Column<HoldRecord, double>{"largest_fragment", &HoldRecord::largest_fragment, true},
};

inline constexpr std::size_t kHoldColumnCount = std::tuple_size_v<decltype(kHoldColumns)>;

/// The failure-pattern measures are the columns from this one (disp_mean) to the last.
inline constexpr std::size_t kFirstPatternColumn = 15;
static_assert(std::string_view(std::get<kFirstPatternColumn>(kHoldColumns).name) == "disp_mean");
static_assert(std::string_view(std::get<kFirstPatternColumn - 1>(kHoldColumns).name) == "contacts");

/// Calls f(index, name, member) for each hold column, in order.
template <class F> constexpr void for_each_hold_column(F&& f) {
    std::size_t k = 0;
    std::apply([&](const auto&... c) { (f(k++, c.name, c.member), ...); }, kHoldColumns);
}

/// Whether hold column k was added after the first files (Column::added).
constexpr bool hold_column_added(std::size_t k) {
    bool out = false;
    std::size_t i = 0;
    std::apply([&](const auto&... c) { ((out = i++ == k ? c.added : out), ...); }, kHoldColumns);
    return out;
}

} // namespace rubble
