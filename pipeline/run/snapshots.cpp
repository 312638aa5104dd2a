#include "pipeline/run/snapshots.hpp"

#include "engine/h5file.hpp"
#include "pipeline/io/files.hpp"

#include <unistd.h>

#include <algorithm>
#include <cstdio>
#include <filesystem>
#include <set>
#include <sstream>

namespace rubble {

namespace fs = std::filesystem;

namespace {

constexpr const char* kDir = "snapshots";

std::vector<float> flat(const std::vector<Vec3>& v) {
    std::vector<float> out;
    out.reserve(3 * v.size());
    for (const Vec3& a : v)
        for (int k = 0; k < 3; ++k)
            out.push_back(float(a[k]));
    return out;
}

/// The hold a snapshot file name stands for, or false if it is not one.
bool hold_of(const std::string& name, int& hold) {
    if (name == "initial.h5") {
        hold = kInitialSnapshot;
        return true;
    }
    if (name.size() != 13 || name.rfind("hold-", 0) != 0 || name.substr(10) != ".h5")
        return false;
    const std::string digits = name.substr(5, 5);
    if (!std::all_of(digits.begin(), digits.end(), [](char c) { return c >= '0' && c <= '9'; }))
        return false;
    hold = std::stoi(digits);
    return true;
}

} // namespace

std::string snapshot_file(int hold) {
    if (hold == kInitialSnapshot)
        return std::string(kDir) + "/initial.h5";
    if (hold < 0 || hold > 99999)
        throw std::invalid_argument("snapshot_file: hold must be in [0, 99999], got " +
                                    std::to_string(hold));
    char buf[32];
    std::snprintf(buf, sizeof buf, "%s/hold-%05d.h5", kDir, hold);
    return buf;
}

void write_snapshot(const std::string& run_dir, const State& s, int hold, double time,
                    double imposed_spin) {
    make_dirs(run_dir + "/" + kDir);
    const std::string path = run_dir + "/" + snapshot_file(hold);
    const std::string tmp = path + ".tmp." + std::to_string(::getpid());
    {
        H5File f(tmp, H5File::Mode::Create);
        f.write("id", s.id);
        f.write("position", flat(s.x), 3);
        f.write("velocity", flat(s.v), 3);
        f.write("spin", flat(s.w), 3);
        f.write("radius", std::vector<float>(s.r.begin(), s.r.end()), 0);
        f.write("region", s.region);
        f.write("active", s.active);
        if (hold == kInitialSnapshot) { // the Polyvertex connectivity of every grid
            std::vector<std::uint32_t> index(s.size());
            for (std::size_t i = 0; i < index.size(); ++i)
                index[i] = std::uint32_t(i);
            f.write("index", index);
        }
        f.set_attr("hold", double(hold));
        f.set_attr("time", time);
        f.set_attr("imposed_spin", imposed_spin);
        f.set_attr("particles", std::uint64_t(s.size()));
        f.flush();
    }
    sync_path(tmp);
    fs::rename(tmp, path);
}

std::vector<SnapshotInfo> list_snapshots(const std::string& run_dir) {
    std::vector<SnapshotInfo> out;
    const fs::path dir = fs::path(run_dir) / kDir;
    if (!fs::is_directory(dir))
        return out;
    for (const auto& e : fs::directory_iterator(dir)) {
        int hold = 0;
        if (!e.is_regular_file() || !hold_of(e.path().filename().string(), hold))
            continue;
        const H5File f(e.path().string(), H5File::Mode::Read);
        SnapshotInfo si;
        si.file = snapshot_file(hold);
        si.hold = hold;
        si.time = f.attr_double("time");
        si.imposed_spin = f.attr_double("imposed_spin");
        si.particles = std::size_t(f.attr_u64("particles"));
        out.push_back(si);
    }
    std::sort(out.begin(), out.end(),
              [](const SnapshotInfo& a, const SnapshotInfo& b) { return a.hold < b.hold; });
    return out;
}

void drop_snapshots_after(const std::string& run_dir, int last_hold) {
    const fs::path dir = fs::path(run_dir) / kDir;
    if (!fs::is_directory(dir))
        return;
    std::vector<fs::path> gone;
    for (const auto& e : fs::directory_iterator(dir)) {
        const std::string name = e.path().filename().string();
        int hold = 0;
        if (name.find(".tmp.") != std::string::npos || (hold_of(name, hold) && hold > last_hold))
            gone.push_back(e.path());
    }
    for (const auto& p : gone)
        fs::remove(p);
}

std::vector<int> kept_holds(const std::vector<HoldRecord>& holds, const CriticalSpin& cs,
                            int every) {
    std::set<int> keep;
    if (holds.empty())
        return {};
    keep.insert(holds.back().hold);
    if (cs.critical_hold >= 0)
        keep.insert(cs.critical_hold);
    if (cs.failure_hold >= 0) {
        keep.insert(cs.failure_hold);
        if (cs.failure_hold > holds.front().hold)
            keep.insert(cs.failure_hold - 1);
    }
    if (every > 0)
        for (const HoldRecord& h : holds)
            if (h.hold % every == 0)
                keep.insert(h.hold);
    return {keep.begin(), keep.end()};
}

void prune_snapshots(const std::string& run_dir, const std::vector<int>& keep) {
    const std::set<int> k(keep.begin(), keep.end());
    for (const SnapshotInfo& si : list_snapshots(run_dir))
        if (si.hold != kInitialSnapshot && !k.count(si.hold))
            fs::remove(fs::path(run_dir) / si.file);
}

void write_xdmf(const std::string& run_dir) {
    std::ostringstream o;
    o.precision(10);
    o << "<?xml version=\"1.0\" ?>\n"
         "<Xdmf Version=\"3.0\">\n"
         "  <Domain>\n"
         "    <Grid Name=\"spin-up\" GridType=\"Collection\" CollectionType=\"Temporal\">\n";
    for (const SnapshotInfo& si : list_snapshots(run_dir)) {
        const std::string n = std::to_string(si.particles);
        auto item = [&](const std::string& dims, const char* type, int precision,
                        const std::string& dataset) {
            o << "          <DataItem Dimensions=\"" << dims << "\" NumberType=\"" << type
              << "\" Precision=\"" << precision << "\" Format=\"HDF\">" << si.file << ":/"
              << dataset << "</DataItem>\n";
        };
        auto attribute = [&](const char* name, bool vector, const char* type, int precision) {
            o << "        <Attribute Name=\"" << name << "\" AttributeType=\""
              << (vector ? "Vector" : "Scalar") << "\" Center=\"Node\">\n";
            item(vector ? n + " 3" : n, type, precision, name);
            o << "        </Attribute>\n";
        };
        o << "      <Grid Name=\""
          << (si.hold == kInitialSnapshot ? std::string("initial")
                                          : "hold " + std::to_string(si.hold))
          << "\" GridType=\"Uniform\">\n"
          << "        <Time Value=\"" << si.time << "\"/>\n"
          << "        <Information Name=\"hold\" Value=\"" << si.hold << "\"/>\n"
          << "        <Information Name=\"imposed_spin\" Value=\"" << si.imposed_spin << "\"/>\n"
          << "        <Topology TopologyType=\"Polyvertex\" NumberOfElements=\"" << n
          << "\" NodesPerElement=\"1\">\n"
          << "          <DataItem Dimensions=\"" << n
          << "\" NumberType=\"UInt\" Precision=\"4\" Format=\"HDF\">"
          << snapshot_file(kInitialSnapshot) << ":/index</DataItem>\n"
          << "        </Topology>\n"
          << "        <Geometry GeometryType=\"XYZ\">\n";
        item(n + " 3", "Float", 4, "position");
        o << "        </Geometry>\n";
        attribute("radius", false, "Float", 4);
        attribute("region", false, "UChar", 1);
        attribute("active", false, "UChar", 1);
        attribute("id", false, "UInt", 4);
        attribute("velocity", true, "Float", 4);
        attribute("spin", true, "Float", 4);
        o << "      </Grid>\n";
    }
    o << "    </Grid>\n"
         "  </Domain>\n"
         "</Xdmf>\n";
    write_file_atomic(run_dir + "/snapshots.xmf", o.str());
}

} // namespace rubble
