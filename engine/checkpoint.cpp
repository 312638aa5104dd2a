#include "engine/checkpoint.hpp"

#include "engine/diagnostics.hpp"
#include "engine/h5file.hpp"

#include <fcntl.h>
#include <unistd.h>

#include <algorithm>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <initializer_list>
#include <limits>
#include <stdexcept>
#include <string_view>
#include <type_traits>

namespace rubble {

namespace {

constexpr const char* kFormat = "rubble-checkpoint-1";

/// The one list of checkpoint fields. Every visitor sees the same names in the same order.
/// Composite arrays (contact history, hold records) are visited column by column.
template <class V> void checkpoint_fields(V& v, Simulation& sim, SpinUpState& sp) {
    State& s = sim.state;
    v("state/x", s.x);
    v("state/v", s.v);
    v("state/w", s.w);
    v("state/f", s.f);
    v("state/tau", s.tau);
    v("state/r", s.r);
    v("state/m", s.m);
    v("state/region", s.region);
    v("state/active", s.active);
    v("state/id", s.id);

    v("sim/step_count", sim.step_count);
    v("sim/time", sim.time);
    v("sim/dt", sim.dt);
    v("sim/gravity_every", sim.gravity_every);
    v("sim/forces_valid", sim.forces_valid);
    v("sim/gravity_valid", sim.gravity_valid);
    v("sim/f_grav", sim.f_grav);
    std::uint8_t scheme = std::uint8_t(sim.gravity_scheme);
    v("sim/gravity_scheme", scheme);
    if constexpr (V::kLoads) {
        if (scheme > std::uint8_t(GravityScheme::Corotating))
            throw std::runtime_error("checkpoint: sim/gravity_scheme is " + std::to_string(int(scheme)) +
                                     ", not 0 (impulse) or 1 (corotating)");
        sim.gravity_scheme = GravityScheme(scheme);
    }
    v("sim/gravity_rotation", sim.gravity_rotation);
    v("sim/gravity_spin", sim.gravity_spin);
    v("sim/gravity_change", sim.gravity_change);
    v("sim/gravity_next", sim.gravity_next);
    v("sim/gravity_tolerance", sim.gravity_tolerance);
    v("sim/gravity_max_every", sim.gravity_max_every);
    v("sim/stats/contacts", sim.stats.contacts);
    v("sim/stats/max_overlap", sim.stats.max_overlap);
    v("sim/stats/max_i", sim.stats.max_i);
    v("sim/stats/max_j", sim.stats.max_j);
    v("sim/guards/max_overlap", sim.guards.max_overlap);
    v("sim/guards/check_every", sim.guards.check_every);
    v("sim/prep/wall_radius", sim.prep.wall_radius);
    v("sim/prep/wall_k", sim.prep.wall_k);
    v("sim/prep/wall_gamma", sim.prep.wall_gamma);
    v("sim/prep/drag", sim.prep.drag);

    ContactParams& c = sim.contact;
    v("contact/k_n", c.k_n);
    v("contact/gamma_n", c.gamma_n);
    v("contact/kt_ratio", c.kt_ratio);
    v("contact/mu", c.mu);
    v("contact/mu_r", c.mu_r);
    v("contact/eta_r", c.eta_r);
    v("contact/sigma_yy", c.sigma_yy);
    v("contact/clamp_normal", c.clamp_normal);
    // added with model version 5: a file without them was written by an engine whose
    // springs were carried by the tilt alone and whose limits were on |f_n| (lab, net)
    v.optional("contact/turning_springs", c.turning_springs);
    v.optional("contact/repulsive_limit", c.repulsive_limit);

    NeighborList& nl = sim.neighbors;
    v("neighbors/skin", nl.skin);
    v("neighbors/pi", nl.pi);
    v("neighbors/pj", nl.pj);
    v("neighbors/key", nl.key);
    // stored as rows of (s, M, n, age), as before the list held them as columns
    std::vector<History> hist = nl.hist.rows();
    v.columns("neighbors/hist", hist, Column<History, Vec3>{"s", &History::s},
              Column<History, Vec3>{"M", &History::M}, Column<History, Vec3>{"n", &History::n},
              Column<History, double>{"age", &History::age});
    if constexpr (V::kLoads) nl.hist.assign_rows(hist);
    v("neighbors/x_ref", nl.x_ref);
    v("neighbors/builds", nl.builds);
    // added after the format's first files: a file without them loads (optional())
    v.optional("sim/skin_min", sim.skin_min);
    v.optional("sim/skin_max", sim.skin_max);
    // the near part's length (NeighborList): a file without it holds every pair near
    v.optional("neighbors/near", nl.near);
    v.optional("neighbors/partitions", nl.partitions);
    // the staleness test's motion bound (NeighborList::reach): a file without it loads with
    // the bound not known (a full test at the first step)
    v.optional("neighbors/motion", nl.motion);
    v.optional("neighbors/reach", nl.reach);

    v("spinup/started", sp.started);
    v("spinup/hold", sp.hold);
    v("spinup/hold_step", sp.hold_step);
    v("spinup/spin_sum", sp.spin_sum);
    v("spinup/spin_samples", sp.spin_samples);
    v("spinup/sample_body", sp.sample_body);
    v("spinup/initial_mass", sp.initial_mass);
    // added with the start-of-spin-up reference of the mass-loss test: a file without it
    // loads with NaN (the first record is the reference, as when it was written)
    v.optional("spinup/start_mass_fraction", sp.start_mass_fraction);
    v("spinup/escaped", sp.escaped);
    v("spinup/finished", sp.finished);
    v("spinup/stop_reason", sp.stop_reason);
    std::apply([&](const auto&... col) { v.columns("spinup/holds", sp.holds, col...); }, kHoldColumns);
    // added with the failure-pattern measures (after model version 5): a file without them loads
    // with no reference, which the spin-up then takes at the state it resumes from
    PatternReference& pr = sp.pattern;
    v.optional("spinup/pattern/x", pr.x);
    v.optional("spinup/pattern/surface", pr.surface);
    v.optional("spinup/pattern/body", pr.body);
    v.optional("spinup/pattern/grain_radius", pr.grain_radius);
    v.optional("spinup/pattern/body_radius", pr.body_radius);
    v.optional("spinup/pattern/since_hold", pr.since_hold);
}

/// Visits composite arrays as one column per member, through the visitor's own operator().
template <class Self> struct ColumnSupport {
    template <class T, class... M>
    void columns(const std::string& base, std::vector<T>& rows, const Column<T, M>&... cols) {
        Self& self = static_cast<Self&>(*this);
        auto one = [&](const auto& c) {
            using F = std::remove_reference_t<decltype(std::declval<T&>().*c.member)>;
            std::vector<F> col;
            col.reserve(rows.size());
            for (const T& r : rows) col.push_back(r.*c.member);
            if (c.added) // a file written before the column lacks it
                self.optional(base + "/" + c.name, col);
            else
                self(base + "/" + c.name, col);
            if constexpr (Self::kLoads) {
                // a column the file lacks (Load::optional noted it): the rows keep their default
                if (c.added && !self.absent.empty() && self.absent.back() == base + "/" + c.name) return;
                rows.resize(col.size());
                for (std::size_t i = 0; i < col.size(); ++i) rows[i].*c.member = col[i];
            }
        };
        (one(cols), ...);
    }
};

/// Collects (name, bytes) of every field: the checksum and the comparison use it.
struct Dump : ColumnSupport<Dump> {
    static constexpr bool kLoads = false;
    std::vector<std::pair<std::string, std::string>> fields;
    const std::vector<std::string>* absent = nullptr; ///< optional fields a file lacked
    template <class T> void optional(const std::string& name, const T& v) {
        if (!absent || std::find(absent->begin(), absent->end(), name) == absent->end())
            (*this)(name, v);
    }
    template <class T> void operator()(const std::string& name, const std::vector<T>& v) {
        static_assert(std::is_trivially_copyable_v<T> || std::is_same_v<T, Vec3>);
        fields.emplace_back(name, std::string(reinterpret_cast<const char*>(v.data()), v.size() * sizeof(T)));
    }
    void operator()(const std::string& name, const std::string& v) { fields.emplace_back(name, v); }
    template <class T> void operator()(const std::string& name, const T& v) {
        static_assert(std::is_trivially_copyable_v<T> || std::is_same_v<T, Vec3>);
        fields.emplace_back(name, std::string(reinterpret_cast<const char*>(&v), sizeof(T)));
    }
};

/// Names of the fields, for the layout docs and the tests.
struct Names : ColumnSupport<Names> {
    static constexpr bool kLoads = false;
    std::vector<std::string> names;
    template <class T> void operator()(const std::string& name, const T&) { names.push_back(name); }
    template <class T> void optional(const std::string& name, const T& v) { (*this)(name, v); }
};

std::uint64_t checksum(Simulation& sim, SpinUpState& sp,
                       const std::vector<std::string>* absent = nullptr) {
    Dump d;
    d.absent = absent;
    checkpoint_fields(d, sim, sp);
    Hasher h;
    for (const auto& [name, bytes] : d.fields) {
        h.add(name.data(), name.size());
        const std::uint64_t n = bytes.size();
        h.add(&n, sizeof n);
        h.add(bytes.data(), bytes.size());
    }
    return h.value();
}

/// FNV-1a over the root attributes that are not fields: for each of scene, run_id,
/// version and model_version its length (8 bytes) and bytes, then wall_seconds' 8 bytes.
std::uint64_t meta_checksum(const CheckpointMeta& m) {
    Hasher h;
    for (const std::string* s : {&m.scene, &m.run_id, &m.version, &m.model_version}) {
        const std::uint64_t n = s->size();
        h.add(&n, sizeof n);
        h.add(s->data(), s->size());
    }
    h.add(&m.wall_seconds, sizeof m.wall_seconds);
    return h.value();
}

// Scalars are stored as one-element datasets so the whole state is in datasets that
// h5py users can read uniformly; strings as root attributes.
struct Save : ColumnSupport<Save> {
    static constexpr bool kLoads = false;
    H5File& f;
    explicit Save(H5File& file) : f(file) {}
    void operator()(const std::string& n, const std::vector<Vec3>& v) { f.write(n, v); }
    void operator()(const std::string& n, const std::vector<double>& v) { f.write(n, v); }
    void operator()(const std::string& n, const std::vector<std::uint8_t>& v) { f.write(n, v); }
    void operator()(const std::string& n, const std::vector<std::uint32_t>& v) { f.write(n, v); }
    void operator()(const std::string& n, const std::vector<std::uint64_t>& v) { f.write(n, v); }
    void operator()(const std::string& n, const std::vector<int>& v) { f.write(n, v); }
    void operator()(const std::string& n, const std::string& v) { f.set_attr(n, v); }
    template <std::size_t N> void operator()(const std::string& n, const std::array<double, N>& v) {
        f.write(n, std::vector<double>(v.begin(), v.end()));
    }
    void operator()(const std::string& n, std::uint8_t v) { f.write(n, std::vector<std::uint8_t>{v}); }
    void operator()(const std::string& n, double v) { f.write(n, std::vector<double>{v}); }
    void operator()(const std::string& n, bool v) { f.write(n, std::vector<std::uint8_t>{v}); }
    void operator()(const std::string& n, int v) { f.write(n, std::vector<int>{v}); }
    void operator()(const std::string& n, std::uint32_t v) { f.write(n, std::vector<std::uint32_t>{v}); }
    void operator()(const std::string& n, std::uint64_t v) { f.write(n, std::vector<std::uint64_t>{v}); }
    template <class T> void optional(const std::string& n, const T& v) { (*this)(n, v); }
};

struct Load : ColumnSupport<Load> {
    static constexpr bool kLoads = true;
    const H5File& f;
    explicit Load(const H5File& file) : f(file) {}
    template <class T> void operator()(const std::string& n, std::vector<T>& v) { f.read(n, v); }
    void operator()(const std::string& n, std::string& v) { v = f.attr_string(n); }
    template <std::size_t N> void operator()(const std::string& n, std::array<double, N>& v) {
        std::vector<double> t;
        f.read(n, t);
        if (t.size() != N)
            throw std::runtime_error(f.path() + ": " + n + " must hold " + std::to_string(N) + " values");
        std::copy(t.begin(), t.end(), v.begin());
    }
    template <class T> void scalar(const std::string& n, T& v) {
        std::vector<std::conditional_t<std::is_same_v<T, bool>, std::uint8_t, T>> t;
        f.read(n, t);
        if (t.size() != 1) throw std::runtime_error(f.path() + ": " + n + " must hold 1 value");
        v = T(t[0]);
    }
    void operator()(const std::string& n, double& v) { scalar(n, v); }
    void operator()(const std::string& n, bool& v) { scalar(n, v); }
    void operator()(const std::string& n, int& v) { scalar(n, v); }
    void operator()(const std::string& n, std::uint32_t& v) { scalar(n, v); }
    void operator()(const std::string& n, std::uint64_t& v) { scalar(n, v); }
    void operator()(const std::string& n, std::uint8_t& v) { scalar(n, v); }
    /// A field a file written before it existed lacks: the value is left as it is, and
    /// the checksum is computed without it.
    std::vector<std::string> absent;
    template <class T> void optional(const std::string& n, T& v) {
        if (f.exists(n)) (*this)(n, v);
        else absent.push_back(n);
    }
};

void fsync_file(const std::string& path) {
    const int fd = ::open(path.c_str(), O_RDONLY);
    if (fd < 0) return;
    ::fsync(fd);
    ::close(fd);
}

} // namespace

std::string checkpoint_name(std::uint64_t step) {
    char buf[40];
    std::snprintf(buf, sizeof buf, "ckpt-%012llu.h5", static_cast<unsigned long long>(step));
    return buf;
}

std::vector<std::string> list_checkpoints(const std::string& dir) {
    std::vector<std::string> out;
    if (!std::filesystem::is_directory(dir)) return out;
    for (const auto& e : std::filesystem::directory_iterator(dir)) {
        const std::string name = e.path().filename().string();
        if (name.rfind("ckpt-", 0) == 0 && name.size() > 8 && name.substr(name.size() - 3) == ".h5")
            out.push_back(e.path().string());
    }
    std::sort(out.begin(), out.end(), std::greater<>());
    return out;
}

void save_checkpoint(const std::string& path, Simulation& sim, SpinUpState& spin,
                     CheckpointMeta& meta) {
    const std::string tmp = path + ".tmp";
    {
        H5File f(tmp, H5File::Mode::Create);
        Save sv(f);
        checkpoint_fields(sv, sim, spin);
        f.set_attr("format", std::string(kFormat));
        f.set_attr("scene", meta.scene);
        f.set_attr("run_id", meta.run_id);
        f.set_attr("version", meta.version);
        f.set_attr("model_version", meta.model_version);
        f.set_attr("wall_seconds", meta.wall_seconds);
        f.set_attr("checksum", checksum(sim, spin));
        f.set_attr("meta_checksum", meta_checksum(meta));
        f.flush();
    }
    fsync_file(tmp);
    std::filesystem::rename(tmp, path);
    fsync_file(std::filesystem::path(path).parent_path().string());
}

namespace {

/// The root attributes of an open checkpoint, verified against meta_checksum (files written
/// before the attributes had their own checksum are read without the check).
CheckpointMeta checked_meta(const H5File& f, const std::string& path) {
    CheckpointMeta meta;
    meta.scene = f.attr_string("scene");
    meta.run_id = f.attr_string("run_id");
    meta.version = f.attr_string("version");
    meta.model_version = f.attr_string("model_version");
    meta.wall_seconds = f.attr_double("wall_seconds");
    if (f.has_attr("meta_checksum")) {
        const std::uint64_t want_meta = f.attr_u64("meta_checksum");
        const std::uint64_t got_meta = meta_checksum(meta);
        if (want_meta != got_meta)
            throw std::runtime_error(
                "checkpoint " + path + ": meta_checksum mismatch (stored " + hex_digest(want_meta) +
                ", computed " + hex_digest(got_meta) +
                "): the scene, run_id, version, model_version or wall_seconds attribute was altered");
    }
    return meta;
}

} // namespace

CheckpointMeta read_checkpoint_meta(const std::string& path) {
    H5File f(path, H5File::Mode::Read);
    if (!f.has_attr("format") || f.attr_string("format") != kFormat)
        throw std::runtime_error("checkpoint " + path + ": not a " + kFormat + " file");
    return checked_meta(f, path);
}

void load_checkpoint(const std::string& path, Simulation& sim, SpinUpState& spin,
                     CheckpointMeta& meta) {
    H5File f(path, H5File::Mode::Read);
    if (!f.has_attr("format") || f.attr_string("format") != kFormat)
        throw std::runtime_error("checkpoint " + path + ": not a " + kFormat + " file");
    if (!f.has_attr("checksum"))
        throw std::runtime_error("checkpoint " + path + ": no checksum (incomplete write)");
    Load ld(f);
    checkpoint_fields(ld, sim, spin);
    const std::uint64_t want = f.attr_u64("checksum");
    const std::uint64_t got = checksum(sim, spin, &ld.absent);
    if (want != got)
        throw std::runtime_error("checkpoint " + path + ": checksum mismatch (stored " +
                                 hex_digest(want) + ", computed " + hex_digest(got) + ")");
    meta = checked_meta(f, path);
    // The checksum shows that the file is as it was written, not that this code wrote it:
    // every per-grain array must have one value per grain before one is indexed by another.
    {
        const State& s = sim.state;
        const std::size_t n = s.x.size();
        const std::pair<const char*, std::size_t> lengths[] = {
            {"state/v", s.v.size()},     {"state/w", s.w.size()},         {"state/f", s.f.size()},
            {"state/tau", s.tau.size()}, {"state/r", s.r.size()},         {"state/m", s.m.size()},
            {"state/region", s.region.size()}, {"state/active", s.active.size()},
            {"state/id", s.id.size()},   {"sim/f_grav", sim.f_grav.size()}};
        for (const auto& [name, m] : lengths)
            // gravity not evaluated yet: no forces of it to hold
            if (m != n && !(m == 0 && !sim.gravity_valid && std::string_view(name) == "sim/f_grav"))
                throw std::runtime_error("checkpoint " + path + ": " + name + " holds " +
                                         std::to_string(m) + " values, state/x " +
                                         std::to_string(n));
    }
    // The gather index is derived: rebuild it exactly as a build makes it.
    NeighborList& nl = sim.neighbors;
    auto has = [&](const char* name) {
        return std::find(ld.absent.begin(), ld.absent.end(), name) == ld.absent.end();
    };
    const bool has_near = has("neighbors/near");
    if (!has("contact/turning_springs")) sim.contact.turning_springs = false;
    if (!has("contact/repulsive_limit")) sim.contact.repulsive_limit = false;
    if (!has("neighbors/partitions")) nl.partitions = 0;
    if (!has("spinup/start_mass_fraction"))
        spin.start_mass_fraction = std::numeric_limits<double>::quiet_NaN();
    const bool has_reach = has("neighbors/motion") && has("neighbors/reach");
    const std::array<double, 16> motion = nl.motion;
    const double reach = nl.reach;
    nl.assign(std::move(nl.pi), std::move(nl.pj), std::move(nl.key), std::move(nl.hist),
              std::move(nl.x_ref), nl.builds, sim.state, has_near ? nl.near : ~std::uint64_t(0));
    if (has_reach) { // assign() forgets them
        nl.motion = motion;
        nl.reach = reach;
    }
}

std::vector<std::string> compare_checkpoint_fields(Simulation& a, SpinUpState& sa, Simulation& b,
                                                   SpinUpState& sb) {
    Dump da, db;
    checkpoint_fields(da, a, sa);
    checkpoint_fields(db, b, sb);
    std::vector<std::string> diff;
    for (std::size_t k = 0; k < da.fields.size(); ++k)
        if (da.fields[k].second != db.fields[k].second) diff.push_back(da.fields[k].first);
    return diff;
}

std::vector<std::string> checkpoint_field_names() {
    State s;
    Simulation sim(s, ContactParams{}, nullptr, 1.0, 0.0);
    SpinUpState sp;
    Names n;
    checkpoint_fields(n, sim, sp);
    return n.names;
}

}  // namespace rubble
