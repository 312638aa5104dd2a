// Failure patterns as numbers (engine/pattern.hpp, docs/model.md section 9.1), on
// constructed states: a lattice ball moved rigidly, its core expanded, its surface slid
// toward the equator, split in two, shedding a few grains.

#include "engine/pattern.hpp"

#include "engine/measure.hpp"
#include "engine/simulation.hpp"

#include <gtest/gtest.h>

#include <Eigen/Geometry>

#include <cmath>

namespace rubble {
namespace {

constexpr double kGrain = 0.1; ///< grain radius of the lattice ball [R]

/// A simple cubic lattice of spacing 2 kGrain within the unit sphere, the grains a little
/// larger than half the spacing (1 %) so that neighbours touch and a small stretch keeps them
/// in contact; core grains within core_radius.
State lattice_ball(double core_radius) {
    State s;
    std::uint32_t id = 0;
    const int n = int(1.0 / (2.0 * kGrain)) + 1;
    for (int i = -n; i <= n; ++i)
        for (int j = -n; j <= n; ++j)
            for (int k = -n; k <= n; ++k) {
                const Vec3 x = 2.0 * kGrain * Vec3(i, j, k);
                if (x.norm() + kGrain > 1.0)
                    continue;
                const double r = 1.01 * kGrain;
                s.add(x, r, r * r * r, id++, x.norm() < core_radius ? Region::Core : Region::Shell);
            }
    return s;
}

/// The reference of a ball taken whole (every grain in the body), for tests that pick the
/// start's surface layer.
PatternReference whole_ball_reference(const State& s) {
    return pattern_reference(s, std::vector<std::uint8_t>(s.size(), 1));
}

/// The census and pattern measures of `now`, against the reference taken of `start`.
struct Measured {
    HoldRecord record;
    BodyCensus census;
};

Measured measure(const State& start, const State& now) {
    Simulation a(start, ContactParams{}, nullptr, 1.0, 0.0);
    double total = 0.0;
    for (double m : start.m) total += m;
    const PatternReference ref = pattern_reference(start, census(a, total).main);
    Simulation b(now, ContactParams{}, nullptr, 1.0, 0.0);
    Measured out;
    out.census = census(b, total);
    measure_pattern(b.state, out.census, ref, total, out.record);
    return out;
}

std::string label_of(const HoldRecord& r) { return failure_pattern({r}, 0); }

TEST(PatternReference, TheSurfaceLayerIsTheOutermostGrainsOfEveryDirection) {
    const State s = lattice_ball(0.0);
    const PatternReference ref = whole_ball_reference(s);
    EXPECT_NEAR(ref.grain_radius, 1.01 * kGrain, 1e-12);
    std::size_t surface = 0;
    for (std::size_t i = 0; i < s.size(); ++i) {
        if (ref.surface[i] != 1)
            continue;
        ++surface;
        // within one grain diameter (and the lattice's ruggedness) of the outer radius
        EXPECT_GT(s.x[i].norm() + s.r[i], ref.body_radius - 4.0 * kGrain) << i;
    }
    // the outer shell of a 500-grain ball holds a good part of it, not all and not few
    EXPECT_GT(surface, s.size() / 4);
    EXPECT_LT(surface, 3 * s.size() / 4);
    // the layer beneath: deeper than the surface layer, not deeper than two more diameters
    std::size_t beneath = 0;
    for (std::size_t i = 0; i < s.size(); ++i)
        if (ref.surface[i] == 2) {
            ++beneath;
            EXPECT_GT(s.x[i].norm() + s.r[i], ref.body_radius - 8.0 * kGrain) << i;
        }
    EXPECT_GT(beneath, s.size() / 8);
    EXPECT_EQ(ref.since_hold, 0);
    EXPECT_TRUE(ref.taken());
}

TEST(PatternMeasures, ARigidlyRotatedAndTranslatedBodyHasNoNonRigidDisplacement) {
    const State start = lattice_ball(0.5);
    State now = start;
    const Eigen::Matrix3d R =
        (Eigen::AngleAxisd(2.3, Vec3(0.3, -0.5, 0.8).normalized()) * Eigen::AngleAxisd(40.0, Vec3::UnitZ()))
            .toRotationMatrix();
    const Vec3 shift(3.7, -1.2, 0.4);
    for (Vec3& x : now.x) x = R * x + shift;
    const Measured m = measure(start, now);
    const HoldRecord& r = m.record;
    for (double v : {r.disp_mean, r.disp_p90, r.disp_core, r.disp_shell, r.disp_surface,
                     r.disp_interior, r.disp_inner, r.surf_radial_eq, r.surf_radial_mid,
                     r.surf_radial_pol, r.surf_tangential_eq, r.surf_tangential_mid,
                     r.surf_tangential_pol, r.surf_toward_eq, r.dent, r.lost_fraction,
                     r.largest_fragment})
        EXPECT_NEAR(v, 0.0, 1e-12);
    // the outline is the start's: a sphere, as wide at the equator as at the poles
    EXPECT_NEAR(r.radius_eq, r.radius_pol, 0.1);
    EXPECT_GT(r.radius_eq, 0.7);
    EXPECT_EQ(label_of(r), "none");
}

TEST(PatternMeasures, ACoreExpandedRadiallyGivesTheInternalSignature) {
    const State start = lattice_ball(0.6);
    State now = start;
    // the core grains grown with it, so that they stay in contact
    for (std::size_t i = 0; i < now.size(); ++i)
        if (now.region[i] == std::uint8_t(Region::Core)) {
            now.x[i] *= 1.2;
            now.r[i] *= 1.2;
        }
    const Measured m = measure(start, now);
    const HoldRecord& r = m.record;
    EXPECT_GT(r.disp_core, 0.5); // 20 % of up to 0.6 R, in grain radii of 0.1 R
    EXPECT_NEAR(r.disp_surface, 0.0, 1e-9);
    EXPECT_GT(r.core_share, 0.99);
    EXPECT_GT(r.disp_inner, r.disp_surface);
    EXPECT_EQ(r.lost_fraction, 0.0);
    EXPECT_EQ(label_of(r), "internal");
}

TEST(PatternMeasures, ASurfaceLayerSlidTowardTheEquatorGivesSurfaceFlow) {
    const State start = lattice_ball(0.5);
    const PatternReference ref = whole_ball_reference(start);
    State now = start;
    // every surface grain above 10 deg turned along its meridian 0.1 rad toward the equator
    for (std::size_t i = 0; i < now.size(); ++i) {
        if (ref.surface[i] != 1)
            continue;
        const Vec3 x = now.x[i];
        const double lat = std::asin(x.z() / x.norm());
        if (std::abs(lat) < 10.0 * M_PI / 180.0)
            continue;
        // a positive turn about z x x moves a point south, by the Rodrigues formula
        const Vec3 axis = Vec3::UnitZ().cross(x).normalized();
        now.x[i] = Eigen::AngleAxisd(std::copysign(0.1, lat), axis) * x;
    }
    const Measured m = measure(start, now);
    const HoldRecord& r = m.record;
    EXPECT_GT(r.surf_toward_eq, 0.5);
    EXPECT_GT(r.surf_tangential_mid, 5.0 * std::abs(r.surf_radial_mid));
    EXPECT_GT(r.disp_surface, 10.0 * r.disp_interior);
    EXPECT_NEAR(r.sub_toward_eq, 0.0, 1e-9); // the layer beneath stayed
    EXPECT_NEAR(r.disp_subsurface, 0.0, 1e-9);
    EXPECT_LT(r.core_share, 0.01);
    EXPECT_EQ(label_of(r), "surface_flow");
}

TEST(PatternMeasures, ABodyFlatteningAsAWholeIsInternalNotSurfaceFlow) {
    // a volume-keeping flattening of 10 %: the surface moves toward the equator, but every
    // layer about in proportion to its radius, so the surface does not slide over the layer
    // beneath it
    const State start = lattice_ball(0.5);
    State now = start;
    const double f = 0.9, g = 1.0 / std::sqrt(f);
    for (Vec3& x : now.x) x = Vec3(g * x.x(), g * x.y(), f * x.z());
    for (double& r : now.r) r *= 1.1; // the stretched lattice stays in contact
    const Measured m = measure(start, now);
    const HoldRecord& r = m.record;
    EXPECT_GT(r.surf_toward_eq, 0.0);
    EXPECT_GT(r.sub_toward_eq, 0.5 * r.surf_toward_eq);
    EXPECT_GT(r.disp_subsurface, 0.5 * r.disp_surface);
    EXPECT_GT(r.surf_radial_eq, 0.0);
    EXPECT_LT(r.surf_radial_pol, 0.0);
    // an axisymmetric flattening is no dent
    EXPECT_LT(r.dent, 0.25 * std::abs(r.surf_radial_pol));
    EXPECT_EQ(label_of(r), "internal");
}

TEST(PatternMeasures, APatchOfTheSurfacePushedInIsADent) {
    const State start = lattice_ball(0.5);
    const PatternReference ref = whole_ball_reference(start);
    State now = start;
    int pushed = 0;
    for (std::size_t i = 0; i < now.size(); ++i) {
        const Vec3 e = now.x[i].normalized();
        if (ref.surface[i] == 1 && e.x() > std::cos(25.0 * M_PI / 180.0)) {
            now.x[i] -= kGrain * e; // one grain radius in
            ++pushed;
        }
    }
    ASSERT_GE(pushed, 3);
    const Measured m = measure(start, now);
    // a pit of one grain radius reads diluted by the patches it shares with grains that
    // stayed (about 1/32 of the surface each at 500 grains, 1/162 at 3000) and by the fit,
    // which moves the body toward it
    EXPECT_GT(m.record.dent, 0.2);
    EXPECT_LE(m.record.dent, 1.0 + 1e-9);
    EXPECT_LT(measure(start, start).record.dent, 1e-12);
}

TEST(PatternMeasures, TwoSeparatedHalvesGiveFission) {
    const State start = lattice_ball(0.0);
    State now = start;
    for (Vec3& x : now.x)
        if (x.x() > 1e-9) x.x() += 0.5; // a gap of 0.3 R: no contact across it
    const Measured m = measure(start, now);
    const HoldRecord& r = m.record;
    EXPECT_EQ(m.census.fragments, 1u);
    EXPECT_GT(r.largest_fragment, 0.3);
    EXPECT_NEAR(r.lost_fraction, r.largest_fragment, 1e-12); // the half that left the main body
    EXPECT_EQ(label_of(r), "fission");
    // the main half did not move against itself
    EXPECT_NEAR(r.disp_p90, 0.0, 1e-9);
}

TEST(PatternMeasures, GrainsLeavingFromTheEquatorGiveShedding) {
    const State start = lattice_ball(0.0);
    const PatternReference ref = whole_ball_reference(start);
    State now = start;
    int gone = 0;
    for (std::size_t i = 0; i < now.size() && gone < 6; ++i)
        if (ref.surface[i] == 1 && std::abs(now.x[i].z()) < 0.05) {
            now.active[i] = 0; // escaped and removed
            ++gone;
        }
    ASSERT_EQ(gone, 6);
    const Measured m = measure(start, now);
    const HoldRecord& r = m.record;
    EXPECT_NEAR(r.lost_fraction, 6.0 / double(start.size()), 1e-12);
    EXPECT_DOUBLE_EQ(r.lost_low_lat, 1.0);
    EXPECT_EQ(r.largest_fragment, 0.0);
    EXPECT_EQ(label_of(r), "shedding");
}

TEST(PatternMeasures, AnElasticStretchIsNotDeformation) {
    const State start = lattice_ball(0.5);
    State now = start;
    for (Vec3& x : now.x) x = Vec3(1.002 * x.x(), 1.002 * x.y(), 0.998 * x.z()); // a bulge
    const Measured m = measure(start, now);
    EXPECT_GT(m.record.surf_radial_eq, 0.0);
    EXPECT_LT(m.record.surf_radial_pol, 0.0);
    EXPECT_LT(m.record.disp_p90, 0.1);
    // the outline: wider at the equator and flatter at the poles than at the start (a
    // cubic lattice's own outline is not round, so the start is the comparison)
    const Measured before = measure(start, start);
    // (a grain at latitude l moves out by 0.002 cos 2l of its radius)
    EXPECT_GT(m.record.radius_eq / before.record.radius_eq, 1.001);
    EXPECT_LE(m.record.radius_eq / before.record.radius_eq, 1.002);
    EXPECT_LT(m.record.radius_pol / before.record.radius_pol, 0.999);
    EXPECT_GE(m.record.radius_pol / before.record.radius_pol, 0.998);
    EXPECT_EQ(label_of(m.record), "none");
}

TEST(FailurePattern, TheLabelsAreTestedInTheirDocumentedOrder) {
    HoldRecord deformed;
    deformed.disp_p90 = 1.0;
    deformed.disp_subsurface = 0.5;
    deformed.disp_surface = 1.0;
    EXPECT_EQ(label_of(deformed), "internal");
    // the same surface motion, mostly toward the equator: internal while the layer beneath
    // follows it, surface flow once the surface slides over it
    HoldRecord flow = deformed;
    flow.surf_tangential_mid = 1.0;
    flow.surf_toward_eq = 0.8;
    flow.sub_toward_eq = 0.5;
    EXPECT_EQ(label_of(flow), "internal");
    flow.sub_toward_eq = 0.39;
    EXPECT_EQ(label_of(flow), "surface_flow");
    HoldRecord shed = deformed;
    shed.lost_fraction = 0.003;
    EXPECT_EQ(label_of(shed), "shedding");
    // a fragment of an earlier hold counts at a later one
    HoldRecord split = deformed;
    split.largest_fragment = 0.06;
    EXPECT_EQ(failure_pattern({split, shed}, 1), "fission");
    EXPECT_EQ(failure_pattern({shed, split}, 0), "shedding");
    // neither signature
    HoldRecord mixed;
    mixed.disp_p90 = 1.0;
    mixed.disp_surface = 1.0;
    mixed.disp_subsurface = 0.4;
    mixed.surf_radial_mid = 1.0;
    mixed.surf_tangential_mid = 0.5;
    EXPECT_EQ(label_of(mixed), "mixed");
    // below the deformation threshold
    HoldRecord still;
    still.disp_p90 = 0.49;
    still.disp_core = 0.49;
    EXPECT_EQ(label_of(still), "none");
    EXPECT_THROW(failure_pattern({still}, 1), std::out_of_range);
}

} // namespace
} // namespace rubble
