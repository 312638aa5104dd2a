// docs/model.md section 11 (Drucker-Prager spin limit) and 3.4 (strength mapping).
#include "engine/analytic.hpp"

#include <gtest/gtest.h>

#include <cmath>

using namespace rubble;

TEST(DruckerPrager, CohesionlessAndStudyStrengthMatchModelValues) {
    EXPECT_NEAR(drucker_prager_spin(0.0, 35.0), 0.9859, 5e-5);
    EXPECT_NEAR(drucker_prager_spin(0.1, 35.0), 1.2217, 5e-5);
}

TEST(DruckerPrager, SquareIsLinearInCohesionWithModelCoefficients) {
    // Omega_c^2 = 0.97205 + 5.2057 Y at phi_f = 35 deg
    for (double Y : {0.0, 0.01, 0.05, 0.1, 0.3, 0.5}) {
        const double w = drucker_prager_spin(Y, 35.0);
        EXPECT_NEAR(w * w, 0.97205 + 5.2057 * Y, 1e-4) << "Y = " << Y;
    }
}

TEST(DruckerPrager, LimitRisesWithFrictionAngle) {
    EXPECT_LT(drucker_prager_spin(0.0, 25.0), drucker_prager_spin(0.0, 35.0));
    EXPECT_LT(drucker_prager_spin(0.0, 35.0), drucker_prager_spin(0.0, 45.0));
}

TEST(StrengthMapping, TensileStrengthFollowsModelFormula) {
    // sigma_t = sigma_c / tan(35 deg); sigma_yy = sigma_t sqrt(3) / (0.63 cos 45 deg)
    const double sc = 0.1;
    const double st = sc / std::tan(35.0 * M_PI / 180.0);
    EXPECT_NEAR(st, 0.142815, 1e-6);
    const double syy = contact_tensile_strength(sc, 35.0, 0.63);
    EXPECT_NEAR(syy, st * std::sqrt(3.0) / (0.63 * std::sqrt(0.5)), 1e-12);
    EXPECT_NEAR(syy, 0.555275, 1e-5);
    EXPECT_EQ(contact_tensile_strength(0.0, 35.0, 0.63), 0.0);
}
