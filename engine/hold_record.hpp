#pragma once
/// One hold's record and the one list of its columns: holds.csv (writer and reader),
/// holds.h5, the checkpoint and the database all visit kHoldColumns, in its order, by its
/// names. A plain struct of the standard library only, so that the database layer can hold
/// it without knowing the engine.

#include <cstddef>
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
};

/// A named member of a record type: one column of its table.
template <class T, class M> struct Column {
    const char* name;
    M T::*member;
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
};

inline constexpr std::size_t kHoldColumnCount = std::tuple_size_v<decltype(kHoldColumns)>;

/// Calls f(index, name, member) for each hold column, in order.
template <class F> constexpr void for_each_hold_column(F&& f) {
    std::size_t k = 0;
    std::apply([&](const auto&... c) { (f(k++, c.name, c.member), ...); }, kHoldColumns);
}

} // namespace rubble
