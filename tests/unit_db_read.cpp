// The database's read functions for the report (issue 8): Database::result gives back the
// recorded result.json, Database::holds the per-hold time series in hold order with every
// column as stored; unknown runs give nothing.
#include "db/database.hpp"
#include "tests/db_support.hpp"
#include "tests/support.hpp"

#include <gtest/gtest.h>

#include <unistd.h>

#include <filesystem>
#include <string>
#include <vector>

namespace rubble {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;

using rubble::test::planned_run;
using rubble::test::TempDir;

TEST(DatabaseRead, ResultAndHoldsComeBackAsRecorded) {
    TempDir tmp;
    Database db((tmp.dir / "r.db").string());
    db.add_sweep("s", R"({"name":"s"})",
                 {planned_run("a", 0.5, 0.01, 200), planned_run("b", 0.5, 0.01, 200)});
    ASSERT_TRUE(db.claim_run("s", "w", 60, 3).has_value());
    const json result = {
        {"status", "completed"},        {"run_id", "a"},     {"critical_spin", 1.25},
        {"critical_hold", 4},           {"failure_hold", 5}, {"eps_at_critical", 0.07},
        {"scene", {{"particles", 200}}}};
    std::vector<HoldRecord> holds;
    for (int k = 2; k >= 0; --k) { // recorded out of order: read back in hold order
        HoldRecord h;
        h.hold = k;
        h.time = 0.4 * (k + 1);
        h.imposed_spin = 1.0 + 0.03 * k;
        h.measured_spin = 0.99 + 0.03 * k;
        h.a1 = 1.01;
        h.a2 = 1.0 - 0.001 * k;
        h.a3 = 0.98;
        h.eps = 0.01 * k;
        h.mass_fraction = 1.0 - 0.1 * k;
        h.fragments = k;
        h.kinetic = 0.5 + k;
        h.elastic = 1e-4 * k;
        h.gravitational = -2.0 - k;
        h.max_overlap = 0.003 * k;
        h.contacts = 900 + k;
        holds.push_back(h);
    }
    db.finish_run("a", "w", result, holds);

    const auto r = db.result("a");
    ASSERT_TRUE(r.has_value());
    EXPECT_EQ(*r, result);
    const auto back = db.holds("a");
    ASSERT_EQ(back.size(), 3u);
    for (std::size_t k = 0; k < 3; ++k) {
        const HoldRecord& h = back[k];
        const HoldRecord& w = holds[2 - k];
        EXPECT_EQ(h.hold, int(k));
        EXPECT_EQ(h.time, w.time);
        EXPECT_EQ(h.imposed_spin, w.imposed_spin);
        EXPECT_EQ(h.measured_spin, w.measured_spin);
        EXPECT_EQ(h.a1, w.a1);
        EXPECT_EQ(h.a2, w.a2);
        EXPECT_EQ(h.a3, w.a3);
        EXPECT_EQ(h.eps, w.eps);
        EXPECT_EQ(h.mass_fraction, w.mass_fraction);
        EXPECT_EQ(h.fragments, w.fragments);
        EXPECT_EQ(h.kinetic, w.kinetic);
        EXPECT_EQ(h.elastic, w.elastic);
        EXPECT_EQ(h.gravitational, w.gravitational);
        EXPECT_EQ(h.max_overlap, w.max_overlap);
        EXPECT_EQ(h.contacts, w.contacts);
    }
    // a planned run without a result, and a run the database does not know
    EXPECT_FALSE(db.result("b").has_value());
    EXPECT_TRUE(db.holds("b").empty());
    EXPECT_FALSE(db.result("nosuch").has_value());
    EXPECT_TRUE(db.holds("nosuch").empty());
}

} // namespace
} // namespace rubble
