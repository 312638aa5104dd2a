#include "engine/tree_gravity.hpp"

#include <omp.h>

#include <algorithm>
#include <cassert>
#include <cmath>
#include <cstdint>
#include <stdexcept>

namespace rubble {

namespace {

/// Lanes of the interaction sums: each target sums its lists in kLanes interleaved partial
/// sums combined in a fixed order, so vectorization never changes the bits.
constexpr std::size_t kLanes = 8;
/// The terms are evaluated and summed in single precision (float square root and division
/// are correctly rounded, so the bits are still fixed), kChunk list entries at a time; each
/// lane's chunk sum is then added to the lane's double total. The rounding, in the worst
/// case of one group spanning a 3000-point ball, is 5e-7 of the force rms and 7.5e-6 at
/// most (OneLeafOfThousandsIsTheDirectSumToSinglePrecision): far below the expansion's
/// error (theta 0.5: 4e-4 rms).
constexpr std::size_t kChunk = 64;
static_assert(kChunk % kLanes == 0);
/// Padding entries of the lists: zero mass and moments (they contribute exactly zero), at
/// this offset from the group, where every power of 1/r the sums take is a normal float.
constexpr float kFar = 1e4f;
/// An accepted leaf with at most this many particles is summed directly (exact, cheaper).
constexpr std::int32_t kDirectLeafMax = 2;
/// Bits of the Morton key per axis.
constexpr int kBits = 21;

/// What the walk reads of a node (one cache line).
struct WalkNode {
    double cx, cy, cz;     ///< centre of mass
    double open2;          ///< accepted when squared distance > open2
    std::int32_t begin;    ///< first sorted particle
    std::int32_t end;      ///< one past the last
    std::int32_t next;     ///< node after this subtree (pre-order)
    std::int32_t leaf;     ///< 1 for a leaf
};

/// Mass and traceless quadrupole about the centre of mass, Q = sum m (3 r r^T - r^2 I).
struct Multipole {
    double m, qxx, qyy, qzz, qxy, qxz, qyz;
};

/// Bounding box of a node's positions.
struct Box {
    double lo[3], hi[3];
};

/// A target group: consecutive sibling subtrees (from node `first` on) holding the
/// sorted particles [begin, end), at most group_size of them.
struct Group {
    std::int32_t first, begin, end;
    Box box; ///< of the positions
};

/// One thread's interaction lists (structure of arrays, padded to kLanes), in single
/// precision, positions relative to the group's box centre (ox, oy, oz): the differences
/// the sums take then keep the float's relative precision at every distance. The arrays
/// are sized once to the largest possible lists and filled by index: no allocation per
/// walk.
struct Work {
    std::vector<float> nx, ny, nz, nm, qxx, qyy, qzz, qxy, qxz, qyz; // accepted nodes
    std::vector<float> sx, sy, sz, sm;                                // direct particles
    double ox = 0, oy = 0, oz = 0; ///< origin of the group's lists
    std::size_t nodes = 0;     ///< accepted nodes before padding
    std::size_t particles = 0; ///< direct particles before padding
    std::size_t nn = 0;        ///< accepted nodes after padding
    std::size_t np = 0;        ///< direct particles after padding

    void reserve(std::size_t max_nodes, std::size_t max_particles) {
        if (nx.size() < max_nodes + kLanes)
            for (auto* v : {&nx, &ny, &nz, &nm, &qxx, &qyy, &qzz, &qxy, &qxz, &qyz})
                v->resize(max_nodes + kLanes);
        if (sx.size() < max_particles + kLanes)
            for (auto* v : {&sx, &sy, &sz, &sm}) v->resize(max_particles + kLanes);
    }
    /// Empty lists about the centre of the group's box.
    void start(const Box& b) {
        ox = 0.5 * (b.lo[0] + b.hi[0]);
        oy = 0.5 * (b.lo[1] + b.hi[1]);
        oz = 0.5 * (b.lo[2] + b.hi[2]);
        nn = np = 0;
    }
    void push_node(const WalkNode& n, const Multipole& p) {
        nx[nn] = float(n.cx - ox);
        ny[nn] = float(n.cy - oy);
        nz[nn] = float(n.cz - oz);
        nm[nn] = float(p.m);
        qxx[nn] = float(p.qxx);
        qyy[nn] = float(p.qyy);
        qzz[nn] = float(p.qzz);
        qxy[nn] = float(p.qxy);
        qxz[nn] = float(p.qxz);
        qyz[nn] = float(p.qyz);
        ++nn;
    }
    void push_particles(const double* px, const double* py, const double* pz, const double* pm,
                        std::int32_t b, std::int32_t e) {
        for (std::int32_t k = b; k < e; ++k, ++np) {
            sx[np] = float(px[k] - ox);
            sy[np] = float(py[k] - oy);
            sz[np] = float(pz[k] - oz);
            sm[np] = float(pm[k]);
        }
    }
    void pad() {
        nodes = nn;
        for (; nn % kLanes; ++nn) {
            nx[nn] = ny[nn] = nz[nn] = kFar;
            nm[nn] = qxx[nn] = qyy[nn] = qzz[nn] = qxy[nn] = qxz[nn] = qyz[nn] = 0.0f;
        }
        particles = np;
        for (; np % kLanes; ++np) {
            sx[np] = sy[np] = sz[np] = kFar;
            sm[np] = 0.0f;
        }
    }
};

double lane_sum(const double* l) {
    static_assert(kLanes == 8);
    return ((l[0] + l[1]) + (l[2] + l[3])) + ((l[4] + l[5]) + (l[6] + l[7]));
}

/// Sums term(k, ax, ay, az, ap) over the list entries k < n (a multiple of kLanes): each
/// lane adds its entries' terms in single precision, kChunk entries at a time, then adds
/// the chunk's sum to its double total; the lanes are combined in a fixed order into a
/// (and phi).
template <bool Pot, class Term>
inline void sum_lanes(std::size_t n, Term term, double a[3], double& phi) {
    alignas(64) double tx[kLanes] = {}, ty[kLanes] = {}, tz[kLanes] = {}, tp[kLanes] = {};
    for (std::size_t j0 = 0; j0 < n; j0 += kChunk) {
        const std::size_t j1 = j0 + kChunk < n ? j0 + kChunk : n;
        alignas(32) float lx[kLanes] = {}, ly[kLanes] = {}, lz[kLanes] = {}, lp[kLanes] = {};
        for (std::size_t j = j0; j < j1; j += kLanes) {
#pragma omp simd
            for (std::size_t l = 0; l < kLanes; ++l) term(j + l, lx[l], ly[l], lz[l], lp[l]);
        }
#pragma omp simd
        for (std::size_t l = 0; l < kLanes; ++l) {
            tx[l] += double(lx[l]);
            ty[l] += double(ly[l]);
            tz[l] += double(lz[l]);
            if constexpr (Pot) tp[l] += double(lp[l]);
        }
    }
    a[0] += lane_sum(tx);
    a[1] += lane_sum(ty);
    a[2] += lane_sum(tz);
    if constexpr (Pot) phi += lane_sum(tp);
}

/// Acceleration / G (and potential / -G) at (x, y, z), relative to the lists' origin,
/// from the accepted nodes of w.
template <bool Pot>
inline void sum_nodes(const Work& w, float x, float y, float z, double a[3], double& phi) {
    const float* __restrict cx = w.nx.data();
    const float* __restrict cy = w.ny.data();
    const float* __restrict cz = w.nz.data();
    const float* __restrict cm = w.nm.data();
    const float* __restrict qxx = w.qxx.data();
    const float* __restrict qyy = w.qyy.data();
    const float* __restrict qzz = w.qzz.data();
    const float* __restrict qxy = w.qxy.data();
    const float* __restrict qxz = w.qxz.data();
    const float* __restrict qyz = w.qyz.data();
    sum_lanes<Pot>(
        w.nn,
        [=](std::size_t k, float& ax, float& ay, float& az, float& ap) {
            // d points from the target to the node:
            // a = M d/r^3 - Q d/r^5 + 5/2 (d.Q.d) d/r^7
            const float dx = cx[k] - x, dy = cy[k] - y, dz = cz[k] - z;
            const float r2 = dx * dx + dy * dy + dz * dz;
            const float rinv = 1.0f / std::sqrt(r2);
            const float rinv2 = rinv * rinv;
            const float rinv3 = rinv * rinv2;
            const float rinv5 = rinv3 * rinv2;
            const float qdx = qxx[k] * dx + qxy[k] * dy + qxz[k] * dz;
            const float qdy = qxy[k] * dx + qyy[k] * dy + qyz[k] * dz;
            const float qdz = qxz[k] * dx + qyz[k] * dy + qzz[k] * dz;
            const float dqd = dx * qdx + dy * qdy + dz * qdz;
            const float c = cm[k] * rinv3 + 2.5f * dqd * (rinv5 * rinv2);
            ax += c * dx - rinv5 * qdx;
            ay += c * dy - rinv5 * qdy;
            az += c * dz - rinv5 * qdz;
            if constexpr (Pot) ap += cm[k] * rinv + 0.5f * dqd * rinv5;
        },
        a, phi);
}

/// Acceleration / G (and potential / -G) at (x, y, z), relative to the lists' origin,
/// from the direct particles of w. The caller replaces the target's own entry by a
/// padding entry (zero mass, far away), so the self term is exactly zero and the loop has
/// no branch.
template <bool Pot>
inline void sum_particles(const Work& w, float x, float y, float z, double a[3],
                          double& phi) {
    const float* __restrict px = w.sx.data();
    const float* __restrict py = w.sy.data();
    const float* __restrict pz = w.sz.data();
    const float* __restrict pm = w.sm.data();
    sum_lanes<Pot>(
        w.np,
        [=](std::size_t k, float& ax, float& ay, float& az, float& ap) {
            const float dx = px[k] - x, dy = py[k] - y, dz = pz[k] - z;
            const float r2 = dx * dx + dy * dy + dz * dz;
            const float rinv = 1.0f / std::sqrt(r2);
            const float mr = pm[k] * rinv;
            const float c = mr * (rinv * rinv);
            ax += c * dx;
            ay += c * dy;
            az += c * dz;
            if constexpr (Pot) ap += mr;
        },
        a, phi);
}

} // namespace

struct TreeGravity::Impl {
    // Sorted active particles.
    std::vector<std::uint64_t> key, key_tmp;
    std::vector<std::uint32_t> slot, slot_tmp;
    std::vector<std::uint32_t> count;
    std::vector<double> px, py, pz, pm;
    // Nodes in pre-order.
    std::vector<WalkNode> node;
    std::vector<Multipole> mp;
    std::vector<Box> box;
    std::vector<Group> groups;
    std::size_t nleaves = 0;
    // Per thread and per group.
    std::vector<Work> work;
    std::vector<double> group_energy;

    void build(const State& s, double theta, int leaf_size, int group_size);
    void split(std::int32_t b, std::int32_t e, int level, int leaf_size, int group_size,
               bool in_group);
    void moments(double theta);
    /// Forces into `force` (if not null) and returns sum 0.5 m phi if Pot.
    template <bool Pot>
    double evaluate(double G, std::vector<Vec3>* force, Stats* stats);
};

// The build is serial (O(N) plus the sort, a few per cent of an evaluation), so an
// evaluation opens one parallel region, and the tree never depends on the threads.
void TreeGravity::Impl::build(const State& s, double theta, int leaf_size, int group_size) {
    const std::size_t n = s.size();
    // Active slots in slot order, and their bounding cube.
    slot.clear();
    for (std::size_t i = 0; i < n; ++i)
        if (s.active[i]) slot.push_back(std::uint32_t(i));
    const std::size_t na = slot.size();
    if (na >= std::size_t(INT32_MAX)) throw std::length_error("TreeGravity: too many particles");
    node.clear();
    mp.clear();
    box.clear();
    groups.clear();
    nleaves = 0;
    if (na == 0) return;
    double lo[3] = {s.x[slot[0]].x(), s.x[slot[0]].y(), s.x[slot[0]].z()};
    double hi[3] = {lo[0], lo[1], lo[2]};
    for (std::size_t k = 1; k < na; ++k) {
        const Vec3& p = s.x[slot[k]];
        for (int a = 0; a < 3; ++a) {
            lo[a] = std::min(lo[a], p[a]);
            hi[a] = std::max(hi[a], p[a]);
        }
    }
    const double extent = std::max({hi[0] - lo[0], hi[1] - lo[1], hi[2] - lo[2]});
    if (!std::isfinite(extent)) throw std::runtime_error("TreeGravity: non-finite position");
    const double cells = double(1u << kBits);
    const double scale = extent > 0 ? cells / extent : 0.0;
    key.resize(na);
    for (std::size_t k = 0; k < na; ++k) {
        const Vec3& p = s.x[slot[k]];
        std::uint64_t c[3];
        for (int a = 0; a < 3; ++a)
            c[a] = std::uint64_t(std::min(cells - 1.0, std::floor((p[a] - lo[a]) * scale)));
        key[k] = spread_bits3(c[0]) << 2 | spread_bits3(c[1]) << 1 | spread_bits3(c[2]);
    }
    // Stable LSD radix sort of (key, slot) from slot order: ties keep slot order.
    key_tmp.resize(na);
    slot_tmp.resize(na);
    constexpr int kDigit = 11;
    count.assign(std::size_t(1) << kDigit, 0);
    for (int shift = 0; shift < 3 * kBits; shift += kDigit) {
        std::fill(count.begin(), count.end(), 0u);
        for (std::size_t k = 0; k < na; ++k) ++count[(key[k] >> shift) & ((1u << kDigit) - 1)];
        if (count[(key[0] >> shift) & ((1u << kDigit) - 1)] == na) continue; // one bucket
        std::uint32_t sum = 0;
        for (auto& c : count) {
            const std::uint32_t t = c;
            c = sum;
            sum += t;
        }
        for (std::size_t k = 0; k < na; ++k) {
            const std::uint32_t d = std::uint32_t((key[k] >> shift) & ((1u << kDigit) - 1));
            key_tmp[count[d]] = key[k];
            slot_tmp[count[d]] = slot[k];
            ++count[d];
        }
        key.swap(key_tmp);
        slot.swap(slot_tmp);
    }
    px.resize(na);
    py.resize(na);
    pz.resize(na);
    pm.resize(na);
    for (std::size_t k = 0; k < na; ++k) {
        const std::size_t i = slot[k];
        px[k] = s.x[i].x();
        py[k] = s.x[i].y();
        pz[k] = s.x[i].z();
        pm[k] = s.m[i];
    }
    split(0, std::int32_t(na), 0, leaf_size, group_size, false);
    moments(theta);
    for (Group& g : groups) {
        g.box = Box{{px[g.begin], py[g.begin], pz[g.begin]}, {px[g.begin], py[g.begin], pz[g.begin]}};
        for (std::int32_t k = g.begin; k < g.end; ++k) {
            g.box.lo[0] = std::min(g.box.lo[0], px[k]);
            g.box.lo[1] = std::min(g.box.lo[1], py[k]);
            g.box.lo[2] = std::min(g.box.lo[2], pz[k]);
            g.box.hi[0] = std::max(g.box.hi[0], px[k]);
            g.box.hi[1] = std::max(g.box.hi[1], py[k]);
            g.box.hi[2] = std::max(g.box.hi[2], pz[k]);
        }
    }
}

void TreeGravity::Impl::split(std::int32_t b, std::int32_t e, int level, int leaf_size,
                              int group_size, bool in_group) {
    const std::int32_t me = std::int32_t(node.size());
    node.push_back(WalkNode{0, 0, 0, 0, b, e, me + 1, 1});
    if (!in_group && e - b <= group_size) { // only the root gets here with a small range
        groups.push_back(Group{me, b, e, {}});
        in_group = true;
    }
    if (e - b <= leaf_size) {
        if (!in_group) groups.push_back(Group{me, b, e, {}}); // (group_size >= leaf_size)
        ++nleaves;
        return;
    }
    // Skip the levels at which every particle falls into the same octant.
    while (level < kBits && (key[b] >> 3 * (kBits - 1 - level)) ==
                                (key[e - 1] >> 3 * (kBits - 1 - level)))
        ++level;
    if (level == kBits) { // identical keys: one leaf, however many
        if (!in_group) groups.push_back(Group{me, b, e, {}});
        ++nleaves;
        return;
    }
    node[me].leaf = 0;
    const int shift = 3 * (kBits - 1 - level);
    // Children, in octant order. Outside a group, consecutive children of at most
    // group_size particles are packed into target groups of at most group_size.
    Group pending{-1, 0, 0, {}};
    auto flush = [&] {
        if (pending.first >= 0) groups.push_back(pending);
        pending.first = -1;
    };
    for (std::int32_t c = b; c < e;) {
        const std::uint64_t digit = (key[c] >> shift) & 7;
        std::int32_t ce = c + 1;
        while (ce < e && ((key[ce] >> shift) & 7) == digit) ++ce;
        if (in_group) {
            split(c, ce, level + 1, leaf_size, group_size, true);
        } else if (ce - c <= group_size) {
            if (pending.first >= 0 && pending.end - pending.begin + (ce - c) > group_size) flush();
            if (pending.first < 0) pending = Group{std::int32_t(node.size()), c, c, {}};
            pending.end = ce;
            split(c, ce, level + 1, leaf_size, group_size, true);
        } else {
            flush();
            split(c, ce, level + 1, leaf_size, group_size, false);
        }
        c = ce;
    }
    flush();
    node[me].next = std::int32_t(node.size());
}

void TreeGravity::Impl::moments(double theta) {
    const std::size_t nn = node.size();
    mp.assign(nn, Multipole{0, 0, 0, 0, 0, 0, 0});
    box.resize(nn);
    for (std::size_t ii = nn; ii-- > 0;) {
        WalkNode& n = node[ii];
        Multipole& q = mp[ii];
        Box& bx = box[ii];
        double m = 0, sx = 0, sy = 0, sz = 0;
        if (n.leaf) {
            bx = Box{{px[n.begin], py[n.begin], pz[n.begin]}, {px[n.begin], py[n.begin], pz[n.begin]}};
            for (std::int32_t k = n.begin; k < n.end; ++k) {
                m += pm[k];
                sx += pm[k] * px[k];
                sy += pm[k] * py[k];
                sz += pm[k] * pz[k];
                bx.lo[0] = std::min(bx.lo[0], px[k]);
                bx.lo[1] = std::min(bx.lo[1], py[k]);
                bx.lo[2] = std::min(bx.lo[2], pz[k]);
                bx.hi[0] = std::max(bx.hi[0], px[k]);
                bx.hi[1] = std::max(bx.hi[1], py[k]);
                bx.hi[2] = std::max(bx.hi[2], pz[k]);
            }
        } else {
            bx = box[ii + 1];
            for (std::int32_t c = std::int32_t(ii) + 1; c < n.next; c = node[c].next) {
                m += mp[c].m;
                sx += mp[c].m * node[c].cx;
                sy += mp[c].m * node[c].cy;
                sz += mp[c].m * node[c].cz;
                for (int a = 0; a < 3; ++a) {
                    bx.lo[a] = std::min(bx.lo[a], box[c].lo[a]);
                    bx.hi[a] = std::max(bx.hi[a], box[c].hi[a]);
                }
            }
        }
        const double mid[3] = {0.5 * (bx.lo[0] + bx.hi[0]), 0.5 * (bx.lo[1] + bx.hi[1]),
                               0.5 * (bx.lo[2] + bx.hi[2])};
        if (m > 0) {
            // Clamped into the box against rounding: a node inside a target group is then
            // at distance exactly 0 from it and always opened.
            n.cx = std::clamp(sx / m, bx.lo[0], bx.hi[0]);
            n.cy = std::clamp(sy / m, bx.lo[1], bx.hi[1]);
            n.cz = std::clamp(sz / m, bx.lo[2], bx.hi[2]);
        } else {
            n.cx = mid[0];
            n.cy = mid[1];
            n.cz = mid[2];
        }
        q.m = m;
        // Quadrupole about the centre of mass: members (leaf) or children (parallel axes).
        auto add = [&q](double w, double rx, double ry, double rz) {
            const double r2 = rx * rx + ry * ry + rz * rz;
            q.qxx += w * (3 * rx * rx - r2);
            q.qyy += w * (3 * ry * ry - r2);
            q.qzz += w * (3 * rz * rz - r2);
            q.qxy += w * (3 * rx * ry);
            q.qxz += w * (3 * rx * rz);
            q.qyz += w * (3 * ry * rz);
        };
        if (n.leaf) {
            for (std::int32_t k = n.begin; k < n.end; ++k)
                add(pm[k], px[k] - n.cx, py[k] - n.cy, pz[k] - n.cz);
        } else {
            for (std::int32_t c = std::int32_t(ii) + 1; c < n.next; c = node[c].next) {
                const Multipole& qc = mp[c];
                q.qxx += qc.qxx;
                q.qyy += qc.qyy;
                q.qzz += qc.qzz;
                q.qxy += qc.qxy;
                q.qxz += qc.qxz;
                q.qyz += qc.qyz;
                add(qc.m, node[c].cx - n.cx, node[c].cy - n.cy, node[c].cz - n.cz);
            }
        }
        // Opening rule: accepted when d > s/theta + delta.
        const double size = std::max({bx.hi[0] - bx.lo[0], bx.hi[1] - bx.lo[1], bx.hi[2] - bx.lo[2]});
        const double ox = n.cx - mid[0], oy = n.cy - mid[1], oz = n.cz - mid[2];
        const double delta = std::sqrt(ox * ox + oy * oy + oz * oz);
        const double open = size / theta + delta;
        n.open2 = open * open;
    }
}

template <bool Pot>
double TreeGravity::Impl::evaluate(double G, std::vector<Vec3>* force, Stats* stats) {
    const std::size_t ng = groups.size();
    const std::size_t nthreads = std::size_t(omp_get_max_threads());
    if (work.size() < nthreads) work.resize(nthreads);
    if constexpr (Pot) group_energy.assign(ng, 0.0);
    std::size_t node_terms = 0, particle_terms = 0;
    const std::int32_t nn = std::int32_t(node.size());
#pragma omp parallel reduction(+ : node_terms, particle_terms)
    {
        Work& w = work[std::size_t(omp_get_thread_num())];
        w.reserve(node.size(), px.size());
#pragma omp for schedule(dynamic, 2)
        for (std::size_t g = 0; g < ng; ++g) {
            const std::int32_t gi = groups[g].first;
            const Box& gb = groups[g].box;
            const std::int32_t gbeg = groups[g].begin, gend = groups[g].end;
            w.start(gb);
            std::size_t own = 0;
            for (std::int32_t i = 0; i < nn;) {
                // The group's own leaves follow in pre-order (never accepted, distance 0):
                // its particles are contiguous in the list from here, in sorted order.
                if (i == gi) own = w.np;
                const WalkNode& nd = node[i];
                const double dx = std::max({gb.lo[0] - nd.cx, 0.0, nd.cx - gb.hi[0]});
                const double dy = std::max({gb.lo[1] - nd.cy, 0.0, nd.cy - gb.hi[1]});
                const double dz = std::max({gb.lo[2] - nd.cz, 0.0, nd.cz - gb.hi[2]});
                const double d2 = dx * dx + dy * dy + dz * dz;
                const bool accept = d2 > nd.open2;
                if (accept && !(nd.leaf && nd.end - nd.begin <= kDirectLeafMax)) {
                    w.push_node(nd, mp[std::size_t(i)]);
                    i = nd.next;
                } else if (nd.leaf) {
                    w.push_particles(px.data(), py.data(), pz.data(), pm.data(), nd.begin, nd.end);
                    i = nd.next;
                } else {
                    ++i;
                }
            }
            w.pad();
            node_terms += w.nodes * std::size_t(gend - gbeg);
            particle_terms += (w.particles - 1) * std::size_t(gend - gbeg);
            double eg = 0.0;
            for (std::int32_t k = gbeg; k < gend; ++k) {
                double a[3] = {0, 0, 0};
                double phi = 0;
                const float tx = float(px[k] - w.ox), ty = float(py[k] - w.oy),
                            tz = float(pz[k] - w.oz);
                sum_nodes<Pot>(w, tx, ty, tz, a, phi);
                const std::size_t self = own + std::size_t(k - gbeg);
                assert(w.sx[self] == tx && w.sy[self] == ty && w.sz[self] == tz);
                const float self_m = w.sm[self];
                w.sx[self] = w.sy[self] = w.sz[self] = kFar;
                w.sm[self] = 0.0f;
                sum_particles<Pot>(w, tx, ty, tz, a, phi);
                w.sx[self] = tx;
                w.sy[self] = ty;
                w.sz[self] = tz;
                w.sm[self] = self_m;
                if (force) {
                    const double gm = G * pm[k];
                    (*force)[slot[k]] = Vec3(gm * a[0], gm * a[1], gm * a[2]);
                }
                if constexpr (Pot) eg += pm[k] * phi;
            }
            if constexpr (Pot) group_energy[g] = eg;
        }
    }
    if (stats) {
        stats->particles = px.size();
        stats->nodes = node.size();
        stats->leaves = nleaves;
        stats->groups = ng;
        const double np = std::max<double>(1.0, double(px.size()));
        stats->node_terms = double(node_terms) / np;
        stats->particle_terms = double(particle_terms) / np;
    }
    double e = 0.0;
    if constexpr (Pot)
        for (double v : group_energy) e += v; // group order
    return -0.5 * G * e;
}

TreeGravity::TreeGravity(double g, double theta, int leaf_size, int group_size)
    : Gravity(g), theta_(theta), leaf_size_(leaf_size), group_size_(group_size),
      impl_(std::make_unique<Impl>()) {
    if (!(theta > 0.0 && theta <= 1.0))
        throw std::invalid_argument("TreeGravity: theta must be in (0, 1]");
    if (leaf_size < 1) throw std::invalid_argument("TreeGravity: leaf_size must be >= 1");
    if (group_size < leaf_size)
        throw std::invalid_argument("TreeGravity: group_size must be >= leaf_size");
}

TreeGravity::~TreeGravity() = default;
TreeGravity::TreeGravity(TreeGravity&&) noexcept = default;
TreeGravity& TreeGravity::operator=(TreeGravity&&) noexcept = default;

void TreeGravity::forces(const State& s, std::vector<Vec3>& force) {
    force.resize(s.size());
    for (auto& f : force) f.setZero();
    impl_->build(s, theta_, leaf_size_, group_size_);
    impl_->evaluate<false>(G, &force, &stats_);
}

double TreeGravity::potential(const State& s) const {
    Impl t;
    t.build(s, theta_, leaf_size_, group_size_);
    return t.evaluate<true>(G, nullptr, nullptr);
}

} // namespace rubble
