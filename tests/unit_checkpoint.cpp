// Checkpoints (engine/checkpoint.hpp): a saved and loaded simulation and protocol are the
// same bits and step on identically; the one field list covers every member of the saved
// structures, so a member added to one of them but not to the list fails here; damaged
// files are refused. Layout: docs/checkpoint.md.

#include "engine/checkpoint.hpp"
#include "tests/support.hpp"
#include "engine/diagnostics.hpp"
#include "engine/h5file.hpp"
#include "engine/random.hpp"
#include "engine/spinup.hpp"
#include "engine/timestep.hpp"
#include "pipeline/scene/setup.hpp"
#include "tests/stir.hpp"

#include <gtest/gtest.h>
#include <omp.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <set>
#include <string>
#include <utility>
#include <vector>

using namespace rubble;
using rubble::test::file_bytes;
using rubble::test::put_file_bytes;
using rubble::test::OneThread;
using rubble::test::Threads;
using rubble::test::shared_packings;
namespace fs = std::filesystem;

namespace {

/// A fresh scratch directory in the build tree, for this test only.
std::string scratch(const std::string& name) {
    const std::string d = std::string(RUBBLE_BINARY) + "-test-unit-checkpoint/" + name;
    fs::remove_all(d);
    fs::create_directories(d);
    return d;
}

/// A dense self-gravitating ball with every term on: contacts with friction, rolling and
/// cohesion (two region pairs), gravity every K = 3 steps, a wall and drag, stirred so that
/// contacts slide, roll, open and close.
std::unique_ptr<Simulation> busy_ball() {
    ContactSettings cs;
    cs.sigma_yy = 0.05;
    auto sim = make_ball(300, 11, cs, true);
    State& s = sim->state;
    test::stir(s, 0.05, 12, kG);
    for (std::size_t i = 0; i < s.size(); ++i)
        s.region[i] = std::uint8_t(s.x[i].norm() < 0.5 ? Region::Core : Region::Shell);
    sim->contact.sigma_yy = {0.05, 0.03, 0.01};
    sim->gravity_every = 3;
    sim->guards.check_every = 2;
    sim->guards.max_overlap = 0.2;
    sim->prep.wall_radius = 3.0; // far outside: present in the state, no grain reaches it
    sim->prep.wall_k = sim->contact.k_n;
    sim->prep.wall_gamma = 0.01;
    sim->prep.drag = 1e-3;
    sim->advance(3000); // the lattice closes into contacts
    return sim;
}

/// Protocol settings for the busy ball: holds of 48 steps (16 gravity blocks), 2 samples.
SpinUpParams busy_protocol() {
    SpinUpParams p;
    p.omega0 = 0.1;
    p.d_omega = 0.01;
    p.hold_steps = 48;
    p.samples = 2;
    p.G = kG;
    p.failure.d_omega = p.d_omega;
    p.failure.deficit = 1e9; // a stirred ball is no spinning body: never detect failure
    p.failure.mass_loss = 0.99;
    return p;
}

/// A simulation and protocol whose every field differs from the busy ball's, so that a
/// field the loader skipped shows up as a difference.
std::unique_ptr<Simulation> poisoned_simulation() {
    ContactParams c;
    c.k_n = 7.0;
    c.gamma_n = 7.0;
    c.kt_ratio = 0.7;
    c.mu = 7.0;
    c.mu_r = 7.0;
    c.eta_r = 7.0;
    c.sigma_yy = {7.0, 7.0, 7.0};
    c.clamp_normal = false;
    auto sim =
        std::make_unique<Simulation>(State{}, c, std::make_unique<DirectGravity>(kG), 7.0, 7.0);
    sim->step_count = 7;
    sim->time = 7.0;
    sim->gravity_every = 7;
    sim->forces_valid = false;
    sim->gravity_valid = false;
    sim->stats = ContactStats{7, 7.0, 7, 7};
    sim->guards = Guards{7.0, 7};
    sim->prep = PreparationForces{7.0, 7.0, 7.0, 7.0};
    sim->neighbors.builds = 7;
    sim->gravity_rotation.fill(7.0);
    sim->gravity_spin.fill(7.0);
    sim->gravity_change = 7.0;
    sim->gravity_next = 7;
    sim->gravity_tolerance = 7.0;
    sim->gravity_max_every = 7;
    sim->skin_min = 7.0;
    sim->skin_max = 7.0;
    return sim;
}

SpinUpState poisoned_protocol() {
    SpinUpState st;
    st.started = false;
    st.hold = 77;
    st.hold_step = 77;
    st.spin_sum = 7.0;
    st.spin_samples = 77;
    st.sample_body = {7};
    st.initial_mass = 7.0;
    st.escaped = 7;
    st.finished = true;
    st.stop_reason = "poison";
    st.holds.resize(1);
    return st;
}

/// Flips one bit in the middle of the raw bytes of dataset `name` (stored contiguously and
/// uncompressed, so its values appear verbatim in the file).
void flip_dataset_bit(const std::string& path, const std::string& name) {
    std::vector<Vec3> v;
    {
        H5File f(path, H5File::Mode::Read);
        f.read(name, v);
    }
    const std::string raw(reinterpret_cast<const char*>(v.data()), v.size() * sizeof(Vec3));
    std::string bytes = file_bytes(path);
    const std::size_t at = bytes.find(raw);
    ASSERT_NE(at, std::string::npos) << name << " not found verbatim in " << path;
    ASSERT_EQ(bytes.find(raw, at + 1), std::string::npos) << name << " found twice";
    bytes[at + raw.size() / 2] = char(bytes[at + raw.size() / 2] ^ 0x01);
    put_file_bytes(path, bytes);
}

// --- Aggregate arity: the number of members of an aggregate, by brace initialization.

/// Converts to anything: T{Any{}, ..., Any{}} compiles exactly when T has at least that
/// many members (each initializer takes one member whole, so no brace elision).
struct Any {
    template <class T> operator T() const; // declared only: used in unevaluated contexts
};

template <class T, std::size_t... I> constexpr bool brace_initializable(std::index_sequence<I...>) {
    return requires {
        T{(void(I), Any{})...};
    };
}

/// Number of members of the aggregate T.
template <class T, std::size_t N = 0> constexpr std::size_t arity() {
    static_assert(std::is_aggregate_v<T>);
    if constexpr (N > 64 || !brace_initializable<T>(std::make_index_sequence<N + 1>{}))
        return N;
    else
        return arity<T, N + 1>();
}

// The trick itself, on members like those of the saved structures.
struct ArityProbe {
    Vec3 a;
    std::array<double, 3> b;
    std::vector<Vec3> c;
    std::string d;
    bool e = true;
    std::uint32_t f = 0, g = 0;
    void member_function() {}
};
static_assert(arity<ArityProbe>() == 7);
static_assert(arity<History>() == 4);

/// Number of entries directly under a prefix of the field list: names after the prefix,
/// cut at their next '/' (a group of columns, such as spinup/holds/, counts once).
std::size_t entries_under(const std::string& prefix) {
    std::set<std::string> first;
    for (const std::string& n : checkpoint_field_names()) {
        if (n.rfind(prefix, 0) != 0)
            continue;
        const std::string rest = n.substr(prefix.size());
        first.insert(rest.substr(0, rest.find('/')));
    }
    return first.size();
}

bool listed(const std::string& name) {
    for (const std::string& n : checkpoint_field_names())
        if (n == name)
            return true;
    return false;
}

} // namespace

/// Saves the busy ball inside a gravity block, loads it into a poisoned simulation, and
/// steps both on across a spin increment: the same bits all the way.
void round_trip(GravityScheme scheme, const std::string& name) {
    Threads threads(1);
    auto a = busy_ball();
    a->gravity_scheme = scheme;
    a->gravity_valid = false; // the scheme's own state from the next step on
    if (scheme == GravityScheme::Corotating) {
        a->gravity_tolerance = 1e-4; // intervals that move
        a->gravity_max_every = 20;
    }
    const SpinUpParams p = busy_protocol();
    SpinUpState sa;
    // 3 holds, then into the second half of the fourth (spin samples taken), mid gravity block
    ASSERT_EQ(advance_spinup(*a, p, sa, 3 * 48 + 37), 3u * 48 + 37);
    ASSERT_EQ(sa.holds.size(), 3u);
    ASSERT_EQ(sa.hold_step, 37u);
    ASSERT_EQ(sa.spin_samples, 1);
    if (scheme == GravityScheme::Impulse) {
        ASSERT_NE(a->gravity_phase(), 0) << "the checkpoint must fall inside a gravity block";
    }
    std::printf("busy ball: %zu contacts, %zu pairs, %llu builds\n", a->stats.contacts,
                a->neighbors.size(), static_cast<unsigned long long>(a->neighbors.builds));
    ASSERT_GT(a->stats.contacts, 100u);
    std::size_t with_history = 0;
    for (const auto& c : a->neighbors.contacts())
        with_history += c.h.s.squaredNorm() > 0.0 && c.h.M.squaredNorm() > 0.0;
    ASSERT_GT(with_history, 50u) << "contacts must carry spring history";
    ASSERT_GT(a->neighbors.builds, 1u);

    if (scheme == GravityScheme::Corotating) {
        ASSERT_GT(a->gravity_change, 0.0) << "an interval has ended and was measured";
        ASSERT_NE(a->gravity_rotation[1], 0.0) << "the saved rotation is mid-interval, not 1";
        ASSERT_GT(a->gravity_next, a->step_count);
        ASSERT_NE(a->gravity_every, 3) << "the tolerance has moved the interval";
        std::printf("corotating: interval %d steps, change %.3g\n", a->gravity_every, a->gravity_change);
    }
    const std::string dir = scratch(name);
    const std::string path = dir + "/" + checkpoint_name(a->step_count);
    CheckpointMeta meta{"{\"scene\": 1}", "0123456789abcdef", "9.9.9", "42", 12.5};
    save_checkpoint(path, *a, sa, meta);
    EXPECT_FALSE(fs::exists(path + ".tmp")) << "the temporary file is renamed away";

    auto b = poisoned_simulation();
    b->gravity_scheme =
        scheme == GravityScheme::Impulse ? GravityScheme::Corotating : GravityScheme::Impulse;
    SpinUpState sb = poisoned_protocol();
    CheckpointMeta mb;
    load_checkpoint(path, *b, sb, mb);
    EXPECT_EQ(mb.scene, meta.scene);
    EXPECT_EQ(mb.run_id, meta.run_id);
    EXPECT_EQ(mb.version, meta.version);
    EXPECT_EQ(mb.model_version, meta.model_version);
    EXPECT_EQ(mb.wall_seconds, meta.wall_seconds);

    const std::vector<std::string> diff = compare_checkpoint_fields(*a, sa, *b, sb);
    EXPECT_TRUE(diff.empty()) << "first differing field: " << diff.front();
    EXPECT_EQ(hex_digest(state_digest(*a)), hex_digest(state_digest(*b)));
    // the derived gather index is rebuilt as a build makes it
    EXPECT_EQ(a->neighbors.offset, b->neighbors.offset);
    EXPECT_EQ(a->neighbors.entry, b->neighbors.entry);

    // on across the end of the hold, a spin increment and several gravity blocks
    ASSERT_EQ(advance_spinup(*a, p, sa, 100), 100u);
    ASSERT_EQ(advance_spinup(*b, p, sb, 100), 100u);
    ASSERT_EQ(sa.holds.size(), 5u);
    EXPECT_EQ(hex_digest(state_digest(*a)), hex_digest(state_digest(*b)));
    const std::vector<std::string> after = compare_checkpoint_fields(*a, sa, *b, sb);
    EXPECT_TRUE(after.empty()) << "first differing field: " << after.front();
}

TEST(CheckpointRoundTrip, SavedAndLoadedStateIsEqualBitForBitAndStepsOnIdentically) {
    round_trip(GravityScheme::Impulse, "round_trip");
}

TEST(CheckpointRoundTrip, CorotatingGravityResumesMidIntervalBitForBit) {
    round_trip(GravityScheme::Corotating, "round_trip_corotating");
}

TEST(CheckpointRoundTrip, ComparisonNamesTheFieldThatDiffers) {
    auto a = busy_ball();
    auto b = busy_ball();
    SpinUpState sa, sb;
    EXPECT_TRUE(compare_checkpoint_fields(*a, sa, *b, sb).empty());
    b->state.w[17].z() = std::nextafter(b->state.w[17].z(), 1e9);
    sb.holds.resize(1);
    sb.holds[0].eps = 0.25;
    const std::vector<std::string> diff = compare_checkpoint_fields(*a, sa, *b, sb);
    // a longer holds array changes every column of it
    EXPECT_EQ(diff.front(), "state/w");
    EXPECT_NE(std::find(diff.begin(), diff.end(), "spinup/holds/eps"), diff.end());
}

TEST(CheckpointFields, EveryMemberOfTheSavedAggregatesIsListed) {
    // A member added to one of these structures but not to checkpoint_fields() changes the
    // left side and not the right: this is the test that fails.
    EXPECT_EQ(arity<State>(), entries_under("state/"));
    EXPECT_EQ(arity<SpinUpState>(), entries_under("spinup/"));
    EXPECT_EQ(arity<HoldRecord>(), entries_under("spinup/holds/"));
    EXPECT_EQ(arity<PatternReference>(), entries_under("spinup/pattern/"));
    EXPECT_EQ(arity<History>(), entries_under("neighbors/hist/"));
    EXPECT_EQ(arity<ContactStats>(), entries_under("sim/stats/"));
    EXPECT_EQ(arity<Guards>(), entries_under("sim/guards/"));
    EXPECT_EQ(arity<PreparationForces>(), entries_under("sim/prep/"));
    EXPECT_EQ(arity<ContactParams>(), entries_under("contact/"));
    // the hand counts, so that a broken arity trick cannot pass by agreeing with a broken list
    EXPECT_EQ(arity<State>(), 10u);
    EXPECT_EQ(arity<SpinUpState>(), 13u);
    EXPECT_EQ(arity<HoldRecord>(), 38u);
    EXPECT_EQ(arity<PatternReference>(), 6u);
    EXPECT_EQ(arity<ContactParams>(), 10u);
}

TEST(CheckpointFields, EveryPublicDataMemberOfSimulationAndNeighborListIsCovered) {
    // Simulation and NeighborList are classes (constructors), so their members cannot be
    // counted by the aggregate trick. Their public data members, each with where it is saved:
    const char* const sim_fields[] = {
        "sim/dt",           "sim/step_count",    "sim/time",  "sim/gravity_every",
        "sim/forces_valid", "sim/gravity_valid", "sim/f_grav", "sim/gravity_scheme",
        "sim/gravity_rotation", "sim/gravity_spin", "sim/gravity_change", "sim/gravity_next",
        "sim/gravity_tolerance", "sim/gravity_max_every", "sim/skin_min", "sim/skin_max"};
    for (const char* n : sim_fields)
        EXPECT_TRUE(listed(n)) << n;
    // state -> state/*, contact -> contact/*, stats, guards, prep -> sim/<group>/* (counted
    // above); gravity is not saved: it is rebuilt from the scene (its choice and theta).
    EXPECT_EQ(entries_under("sim/"), std::size(sim_fields) + 3); // + stats, guards, prep
    const char* const nl_fields[] = {"neighbors/skin",   "neighbors/pi",    "neighbors/pj",
                                     "neighbors/key",    "neighbors/x_ref", "neighbors/builds",
                                     "neighbors/near",   "neighbors/partitions",
                                     "neighbors/motion", "neighbors/reach"};
    for (const char* n : nl_fields)
        EXPECT_TRUE(listed(n)) << n;
    // + hist (a group of columns); offset and entry (the gather index) are derived: rebuilt
    // by NeighborList::assign on load.
    EXPECT_EQ(entries_under("neighbors/"), std::size(nl_fields) + 1);

    // A new data member of either class changes its size, and so fails here, unless it fits
    // in existing padding (in Simulation: a 1- or 2-byte member after gravity_valid). The
    // mirrors list every member in declaration order, private scratch included.
    struct SimulationMirror {
        State state;
        ContactParams contact;
        std::unique_ptr<Gravity> gravity;
        NeighborList neighbors;
        PreparationForces prep;
        Guards guards;
        double dt;
        std::uint64_t step_count;
        double time;
        int gravity_every;
        GravityScheme gravity_scheme;
        bool forces_valid;
        bool gravity_valid;
        ContactStats stats;
        std::vector<Vec3> f_grav;
        std::array<double, 9> gravity_rotation;
        std::array<double, 3> gravity_spin;
        double gravity_change;
        std::uint64_t gravity_next;
        double gravity_tolerance;
        int gravity_max_every;
        double skin_min;
        double skin_max;
        bool pair_loop_hints;          // not saved: a hint that changes no value (bench scaling --prefetch)
        std::vector<PairForce> m_pair; // scratch of the pair loop
        PackBuffer m_pack;             // scratch of the pair loop (packed grain records)
        bool m_kick_pending;           // never true between calls (advance())
        std::vector<double> m_kick_v, m_kick_w; // scratch of advance() (the kick's factors)
        bool m_kick_cached;            // never true between calls (advance())
        Drift m_drift;                 // none or not known between calls (track_motion())
    };
    EXPECT_EQ(sizeof(Simulation), sizeof(SimulationMirror))
        << "Simulation has a member the checkpoint list may not cover";
    struct NeighborListMirror {
        double skin;
        std::vector<std::uint32_t> pi, pj;
        std::vector<std::uint64_t> key;
        HistoryColumns hist;
        std::vector<std::int32_t> regions;                       // derived at assign
        std::vector<double> coh_area, roll_radius, roll_inertia; // derived at assign
        std::vector<std::uint32_t> offset, entry;
        std::vector<Vec3> x_ref;
        std::uint64_t builds;
        bool split; // not saved: the switch of bench step's reference, changes no bit
        std::uint64_t near;
        std::uint64_t partitions;
        std::array<double, 16> motion;
        double reach;
        std::uint64_t m_ids; // derived at assign
        double m_far_room;   // a hint (far_closed_after): the same partitions without it
        std::vector<std::uint32_t> m_spare_pi, m_spare_pj; // scratch of build and partition
        std::vector<std::uint64_t> m_spare_key;            // scratch
        HistoryColumns m_spare_hist;                       // scratch
    };
    EXPECT_EQ(sizeof(NeighborList), sizeof(NeighborListMirror))
        << "NeighborList has a member the checkpoint list may not cover";
}

TEST(CheckpointFields, NamesAreUniqueAndDocumented) {
    const std::vector<std::string> names = checkpoint_field_names();
    EXPECT_EQ(std::set<std::string>(names.begin(), names.end()).size(), names.size());
    const std::string doc = file_bytes(std::string(RUBBLE_SOURCE_DIR) + "/docs/checkpoint.md");
    ASSERT_FALSE(doc.empty()) << "docs/checkpoint.md is missing";
    for (const std::string& n : names)
        EXPECT_NE(doc.find("`/" + n + "`"), std::string::npos)
            << "docs/checkpoint.md does not list `/" << n << "`";
}

TEST(CheckpointFiles, TruncatedAlteredAndForeignFilesAreRefused) {
    auto a = busy_ball();
    SpinUpState sa;
    advance_spinup(*a, busy_protocol(), sa, 60);
    const std::string dir = scratch("damaged");
    CheckpointMeta meta{"{}", "id", "v", "m", 0.0};
    const std::string good = dir + "/good.h5";
    save_checkpoint(good, *a, sa, meta);
    const std::string bytes = file_bytes(good);

    auto expect_refused = [&](const std::string& path, const std::string& why) {
        auto b = poisoned_simulation();
        SpinUpState sb;
        CheckpointMeta mb;
        try {
            load_checkpoint(path, *b, sb, mb);
            ADD_FAILURE() << path << " was accepted";
        } catch (const std::runtime_error& e) {
            EXPECT_NE(std::string(e.what()).find(path), std::string::npos) << e.what();
            EXPECT_NE(std::string(e.what()).find(why), std::string::npos) << e.what();
        }
    };
    const std::string half = dir + "/half.h5";
    put_file_bytes(half, bytes.substr(0, bytes.size() / 2));
    expect_refused(half, "");
    const std::string short_tail = dir + "/short.h5";
    put_file_bytes(short_tail, bytes.substr(0, bytes.size() - 100));
    expect_refused(short_tail, "");

    // the seal (H5File) covers every byte: a flipped value, a flipped seal byte
    const std::string flipped = dir + "/flipped.h5";
    put_file_bytes(flipped, bytes);
    flip_dataset_bit(flipped, "state/x");
    expect_refused(flipped, "damaged: checksum of the file");
    for (const std::size_t at : {std::size_t(3), std::size_t(17), std::size_t(30), std::size_t(279), std::size_t(511)}) {
        std::string b = bytes;
        b[at] = char(b[at] ^ 0x10);
        const std::string path = dir + "/seal-" + std::to_string(at) + ".h5";
        put_file_bytes(path, b);
        expect_refused(path, "damaged: ");
    }

    // Under the seal, the checkpoint's own checksums (as in a file of a version before the
    // seal: the HDF5 file alone): a flipped value is refused by the data checksum ...
    const std::string unsealed_bytes = bytes.substr(512);
    ASSERT_EQ(unsealed_bytes.substr(1, 3), "HDF");
    const std::string unsealed = dir + "/unsealed.h5";
    put_file_bytes(unsealed, unsealed_bytes);
    {
        auto b = poisoned_simulation();
        SpinUpState sb;
        CheckpointMeta mb;
        EXPECT_NO_THROW(load_checkpoint(unsealed, *b, sb, mb));
    }
    flip_dataset_bit(unsealed, "state/x");
    expect_refused(unsealed, "checksum mismatch");

    // ... and the attributes by theirs: one byte of the scene or the run id changed (the
    // same length, so the file stays well-formed HDF5) is refused
    {
        CheckpointMeta named{"{\"particles\": 3000}", "run-0123456789ab", "v", "m", 12.5};
        const std::string src = dir + "/named.h5";
        save_checkpoint(src, *a, sa, named);
        const std::string named_bytes = file_bytes(src).substr(512);
        for (const auto& [from, to] : {std::pair<std::string, std::string>{"3000}", "3001}"},
                                       {"run-0123456789ab", "run-0123456789ac"}}) {
            std::string altered = named_bytes;
            const std::size_t at = altered.find(from);
            ASSERT_NE(at, std::string::npos) << from;
            ASSERT_EQ(altered.find(from, at + 1), std::string::npos) << from << " found twice";
            altered.replace(at, from.size(), to);
            const std::string path = dir + "/altered-" + to + ".h5";
            put_file_bytes(path, altered);
            expect_refused(path, "meta_checksum mismatch");
        }
        auto b = poisoned_simulation();
        SpinUpState sb;
        CheckpointMeta mb;
        load_checkpoint(src, *b, sb, mb); // unaltered: loads, every attribute back
        EXPECT_EQ(mb.scene, named.scene);
        EXPECT_EQ(mb.run_id, named.run_id);
        EXPECT_EQ(mb.wall_seconds, named.wall_seconds);
    }

    const std::string foreign = dir + "/foreign.h5";
    {
        H5File f(foreign, H5File::Mode::Create);
        f.write("x", a->state.x);
        f.set_attr("format", std::string("rubble-packing-1"));
    }
    expect_refused(foreign, "not a rubble-checkpoint-1 file");

    // the good file still loads
    auto b = poisoned_simulation();
    SpinUpState sb;
    CheckpointMeta mb;
    load_checkpoint(good, *b, sb, mb);
    EXPECT_TRUE(compare_checkpoint_fields(*a, sa, *b, sb).empty());
}

TEST(CheckpointFiles, ListedNewestFirstIgnoringTemporaryAndOtherFiles) {
    const std::string dir = scratch("listing");
    EXPECT_EQ(checkpoint_name(42), "ckpt-000000000042.h5");
    for (std::uint64_t s : {900ull, 12000ull, 5ull, 123456789012ull})
        put_file_bytes(dir + "/" + checkpoint_name(s), "x");
    put_file_bytes(dir + "/" + checkpoint_name(99999) + ".tmp", "x"); // an interrupted write
    put_file_bytes(dir + "/notes.h5", "x");
    const std::vector<std::string> got = list_checkpoints(dir);
    const std::vector<std::string> want = {
        dir + "/" + checkpoint_name(123456789012), dir + "/" + checkpoint_name(12000),
        dir + "/" + checkpoint_name(900), dir + "/" + checkpoint_name(5)};
    EXPECT_EQ(got, want);
    EXPECT_TRUE(list_checkpoints(dir + "/missing").empty());
}

TEST(CheckpointFiles, AFileWrittenBeforeTheAdaptiveSkinFieldsLoads) {
    // tests/data/checkpoint-1db4063-small-6000.h5: `rubble run scenes/small.json
    // --stop-at-step 6000` of revision 1db4063, before sim/skin_min and sim/skin_max were
    // saved. It loads, its checksum taken without them, and the two keep the values the
    // run set up (bench/RESULTS.md: resumed by the new binary, the run ends on the digest of
    // one that never stopped).
    const std::string path =
        std::string(RUBBLE_SOURCE_DIR) + "/tests/data/checkpoint-1db4063-small-6000.h5";
    auto b = poisoned_simulation();
    SpinUpState sb;
    CheckpointMeta mb;
    ASSERT_NO_THROW(load_checkpoint(path, *b, sb, mb));
    EXPECT_EQ(b->step_count, 6000u);
    EXPECT_EQ(b->state.size(), 300u);
    EXPECT_EQ(b->skin_min, 7.0);
    EXPECT_EQ(b->skin_max, 7.0);
    EXPECT_GT(b->neighbors.size(), 0u);
    // nor neighbors/near and neighbors/partitions: every pair near, as such lists were
    EXPECT_EQ(b->neighbors.near, b->neighbors.size());
    EXPECT_EQ(b->neighbors.partitions, 0u);
    EXPECT_EQ(b->neighbors.entry.size(), 2 * b->neighbors.size());
}
