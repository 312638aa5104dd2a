#include "engine/neighbor.hpp"

#include <Eigen/SVD>

#include <omp.h>

#include <algorithm>
#include <cmath>
#include <limits>
#include <stdexcept>
#include <string>

namespace rubble {

namespace {

/// A rigid motion x -> R (x_ref - c_ref) + c as NeighborList::motion holds it: R
/// row-major, c, c_ref, then a coordinate scale (set by the caller).
using Motion = std::array<double, 16>;
constexpr Motion kIdentity{1, 0, 0, 0, 1, 0, 0, 0, 1, 0, 0, 0, 0, 0, 0, 0};

/// The rigid motion that best fits (Kabsch) a sample of the active particles, every k-th
/// slot (k = 1 + n / 1024: all of them up to 1023 particles, about a thousand beyond),
/// about their centroids c_ref and c, from the sums H = sum (x_ref - c_ref)(x - c)^T =
/// sum x_ref x^T - n c_ref c^T. Any rigid motion changes no pair distance, so any one
/// makes the residual test sufficient. False when no particle is active.
bool fit_rigid(const State& s, const std::vector<Vec3>& x_ref, Motion& out) {
    const std::size_t n = s.size();
    auto fit_sample = [&](std::size_t k, Vec3& c_ref, Vec3& c, Eigen::Matrix3d& H) {
        Vec3 sum_ref = Vec3::Zero(), sum = Vec3::Zero();
        H.setZero();
        std::size_t na = 0;
        for (std::size_t i = 0; i < n; i += k) {
            if (!s.active[i]) continue;
            sum_ref += x_ref[i];
            sum += s.x[i];
            H.noalias() += x_ref[i] * s.x[i].transpose();
            ++na;
        }
        if (na == 0) return na;
        c_ref = sum_ref / double(na);
        c = sum / double(na);
        H.noalias() -= double(na) * c_ref * c.transpose();
        return na;
    };
    Vec3 c_ref = Vec3::Zero(), c = Vec3::Zero();
    Eigen::Matrix3d H;
    std::size_t na = fit_sample(1 + n / 1024, c_ref, c, H);
    if (na < 4) na = fit_sample(1, c_ref, c, H); // too few sampled: all of them
    if (na == 0) return false;
    const Eigen::JacobiSVD<Eigen::Matrix3d> svd(H, Eigen::ComputeFullU | Eigen::ComputeFullV);
    Eigen::Matrix3d D = Eigen::Matrix3d::Identity();
    if ((svd.matrixV() * svd.matrixU().transpose()).determinant() < 0.0) D(2, 2) = -1.0;
    const Eigen::Matrix3d R = svd.matrixV() * D * svd.matrixU().transpose();
    for (int a = 0; a < 3; ++a)
        for (int b = 0; b < 3; ++b) out[std::size_t(3 * a + b)] = R(a, b);
    for (int a = 0; a < 3; ++a) {
        out[std::size_t(9 + a)] = c[a];
        out[std::size_t(12 + a)] = c_ref[a];
    }
    out[15] = 0.0;
    return true;
}

/// What residuals() measured over the active particles.
struct Residuals {
    double plain2 = 0.0; ///< largest |x - x_ref|^2
    double rigid2 = 0.0; ///< largest |(x - c) - R (x_ref - c_ref)|^2
    double xmax = 0.0;   ///< largest |coordinate| of x
    bool finite = true;  ///< no residual was NaN (a NaN never raises a maximum)
};

/// One pass over the active particles, in chunks, for both tests at once (a body at rest,
/// a spinning body): the largest plain displacement, the largest residual of the motion m
/// (the identity gives exactly the plain one) and the largest coordinate. Stops once
/// both maxima exceed stop2 (then they are only known to exceed it). Serial, so the same
/// on any thread count.
Residuals residuals(const State& s, const std::vector<Vec3>& x_ref, const Motion& m, double stop2) {
    const std::size_t n = s.size();
    constexpr std::size_t kChunk = 256;
    const double* __restrict X = s.x.data()->data();
    const double* __restrict Y = x_ref.data()->data();
    const std::uint8_t* __restrict A = s.active.data();
    const double r00 = m[0], r01 = m[1], r02 = m[2], r10 = m[3], r11 = m[4], r12 = m[5],
                 r20 = m[6], r21 = m[7], r22 = m[8];
    const double cx = m[9], cy = m[10], cz = m[11], ax = m[12], ay = m[13], az = m[14];
    Residuals out;
    for (std::size_t lo = 0; lo < n && !(out.plain2 > stop2 && out.rigid2 > stop2); lo += kChunk) {
        const std::size_t hi = lo + kChunk < n ? lo + kChunk : n;
        double p = 0.0, q = 0.0, xm = 0.0;
        int nan = 0;
        for (std::size_t i = lo; i < hi; ++i) {
            const double x = X[3 * i], y = X[3 * i + 1], z = X[3 * i + 2];
            const double rx = Y[3 * i], ry = Y[3 * i + 1], rz = Y[3 * i + 2];
            const double dx = x - rx, dy = y - ry, dz = z - rz;
            const double ux = rx - ax, uy = ry - ay, uz = rz - az;
            const double ex = (x - cx) - ((r00 * ux + r01 * uy) + r02 * uz);
            const double ey = (y - cy) - ((r10 * ux + r11 * uy) + r12 * uz);
            const double ez = (z - cz) - ((r20 * ux + r21 * uy) + r22 * uz);
            const double act = A[i] != 0 ? 1.0 : 0.0; // an inactive grain counts 0
            const double d2 = act * ((dx * dx + dy * dy) + dz * dz);
            const double e2 = act * ((ex * ex + ey * ey) + ez * ez);
            const double a = act * std::max(std::max(std::abs(x), std::abs(y)), std::abs(z));
            p = d2 > p ? d2 : p;
            q = e2 > q ? e2 : q;
            xm = a > xm ? a : xm;
            nan |= int(e2 != e2) | int(d2 != d2);
        }
        out.plain2 = std::max(out.plain2, p);
        out.rigid2 = std::max(out.rigid2, q);
        out.xmax = std::max(out.xmax, xm);
        out.finite = out.finite && nan == 0;
    }
    return out;
}

/// The slack of the motion bound's arithmetic, relative to the coordinates' scale: the
/// drift's rounding (x + dt v rounds to within an ulp of |x|), the residuals' (a few ulps
/// of the coordinates they subtract) and the speed's. 2^-40 is 4096 ulps of the scale.
constexpr double kSlack = 0x1p-40;

/// The slots of a pair as one sortable key, lower slot first: the list's order.
std::uint64_t slot_pair(std::uint64_t a, std::uint64_t b) {
    return a < b ? (a << 32) | b : (b << 32) | a;
}

} // namespace

std::uint64_t NeighborList::ids_digest(const State& s) {
    std::uint64_t h = 1469598103934665603ull ^ s.size();
    for (std::uint32_t id : s.id) h = (h ^ id) * 1099511628211ull;
    return h;
}

bool NeighborList::stale(const State& s) const {
    if (x_ref.size() != s.size() || builds == 0) return true;
    // A grain that moved more than skin/2 may have closed a pair the list lacks, but a
    // rigid motion of the whole set changes no pair distance: what counts is the motion
    // left after the best rigid fit. A spinning body keeps its list until its grains
    // move against each other.
    Motion fit;
    if (!fit_rigid(s, x_ref, fit)) return false;
    const double lim2 = 0.25 * skin * skin;
    const Residuals r = residuals(s, x_ref, fit, lim2);
    return r.plain2 > lim2 && r.rigid2 > lim2;
}

bool NeighborList::stale_after(const State& s, const Drift& d) {
    if (x_ref.size() != s.size() || builds == 0) {
        reach = -1.0;
        return true;
    }
    const double half = 0.5 * skin;
    const double scale = motion[15];
    // Known motion: every grain lay within reach of motion(x_ref) = y_ref at the last test,
    // at y; now it is at x, and x - Q y_ref = (x - Q y) + Q (y - y_ref): within reach plus
    // |x - Q y| = |dt (v - Omega y) - (Q - I - dt [Omega]x) y| <= moved + curvature |y|
    // of Q y_ref (Rodrigues: |Q - I - angle K| <= angle^2 / 2 + angle^3 / 6), with |y|
    // below the scale's bound 2 scale + skin. Rounded up by the slack: step.
    const bool known = reach >= 0.0 && d.moved <= half && d.angle <= 1.0;
    double step = 0.0;
    if (known) {
        const double a = d.angle;
        const double curve = (0.5 * a * a + a * a * a / 6.0) * (2.0 * scale + skin);
        step = (d.moved * (1.0 + kSlack) + curve * (1.0 + kSlack)) + kSlack * (scale + half);
    }
    // a far pair's gap shrinks by at most twice what each grain moved against the frame
    m_far_room = known ? m_far_room - 2.0 * step : -1.0;
    if (known) {
        const double next = reach + step;
        if (next <= half - 4.0 * kSlack * scale) {
            // the motion turned with the frame: R <- Q R, c <- Q c
            const std::array<double, 9>& q = d.turn;
            Motion m = motion;
            for (int r = 0; r < 3; ++r) {
                for (int k = 0; k < 3; ++k)
                    m[std::size_t(3 * r + k)] = (q[std::size_t(3 * r)] * motion[std::size_t(k)] +
                                                 q[std::size_t(3 * r + 1)] * motion[std::size_t(3 + k)]) +
                                                q[std::size_t(3 * r + 2)] * motion[std::size_t(6 + k)];
                m[std::size_t(9 + r)] = (q[std::size_t(3 * r)] * motion[9] + q[std::size_t(3 * r + 1)] * motion[10]) +
                                        q[std::size_t(3 * r + 2)] * motion[11];
            }
            motion = m;
            reach = next;
            return false;
        }
    }
    // The full test (stale()), keeping what it measured when the list is fresh.
    reach = -1.0;
    Motion fit;
    if (!fit_rigid(s, x_ref, fit)) return false;
    const double lim2 = half * half;
    const Residuals r = residuals(s, x_ref, fit, lim2);
    if (r.plain2 > lim2 && r.rigid2 > lim2) return true;
    if (!r.finite) return false; // fresh as stale() decides, but nothing to bound with
    const bool plain = r.plain2 <= r.rigid2;
    motion = plain ? kIdentity : fit;
    const double c = std::max({std::abs(motion[9]), std::abs(motion[10]), std::abs(motion[11]),
                               std::abs(motion[12]), std::abs(motion[13]), std::abs(motion[14])});
    motion[15] = (r.xmax + std::sqrt(r.plain2)) + 2.0 * c; // bounds |x|, |x_ref|, |c|, |c_ref|
    reach = std::sqrt(plain ? r.plain2 : r.rigid2) + kSlack * motion[15];
    return false;
}

bool NeighborList::motion_holds(const State& s) const {
    if (!(reach >= 0.0) || x_ref.size() != s.size() || builds == 0) return false;
    const double lim = reach + kSlack * motion[15];
    const Residuals r = residuals(s, x_ref, motion, lim * lim);
    return r.finite && std::sqrt(r.rigid2) <= lim;
}

namespace {

/// A uniform grid over the active particles' bounding box.
struct CellGrid {
    Vec3 lo;
    double h = 1.0;
    long nx = 1, ny = 1, nz = 1;
    std::vector<std::uint32_t> start; // cell c holds sorted[start[c] .. start[c+1])
    std::vector<std::uint32_t> sorted;
    std::vector<long> cell_of;

    long cell(const Vec3& p, long& ix, long& iy, long& iz) const {
        ix = std::clamp(long((p.x() - lo.x()) / h), 0L, nx - 1);
        iy = std::clamp(long((p.y() - lo.y()) / h), 0L, ny - 1);
        iz = std::clamp(long((p.z() - lo.z()) / h), 0L, nz - 1);
        return (iz * ny + iy) * nx + ix;
    }
};

CellGrid make_grid(const State& s, double cutoff) {
    CellGrid g;
    const std::size_t n = s.size();
    Vec3 lo = Vec3::Constant(1e300), hi = Vec3::Constant(-1e300);
    std::size_t n_active = 0;
    for (std::size_t i = 0; i < n; ++i) {
        if (!s.active[i]) continue;
        lo = lo.cwiseMin(s.x[i]);
        hi = hi.cwiseMax(s.x[i]);
        ++n_active;
    }
    if (n_active == 0) lo = hi = Vec3::Zero();
    g.lo = lo;
    const Vec3 ext = hi - lo;
    // Cells no smaller than the cutoff, and no more cells than a few per particle,
    // so that a few far-away grains cannot make the grid huge.
    const double max_cells = std::max<double>(8.0, 4.0 * double(n_active));
    double h = std::max(cutoff, 1e-12);
    while ((std::floor(ext.x() / h) + 1) * (std::floor(ext.y() / h) + 1) *
               (std::floor(ext.z() / h) + 1) >
           max_cells)
        h *= 1.25;
    g.h = h;
    g.nx = long(ext.x() / h) + 1;
    g.ny = long(ext.y() / h) + 1;
    g.nz = long(ext.z() / h) + 1;
    const std::size_t ncell = std::size_t(g.nx * g.ny * g.nz);
    g.cell_of.assign(n, -1);
    std::vector<std::uint32_t> count(ncell + 1, 0);
    for (std::size_t i = 0; i < n; ++i) {
        if (!s.active[i]) continue;
        long ix, iy, iz;
        g.cell_of[i] = g.cell(s.x[i], ix, iy, iz);
        ++count[std::size_t(g.cell_of[i]) + 1];
    }
    for (std::size_t c = 0; c < ncell; ++c) count[c + 1] += count[c];
    g.start = count;
    g.sorted.resize(n_active);
    std::vector<std::uint32_t> fill(count.begin(), count.end() - 1);
    for (std::size_t i = 0; i < n; ++i) // slot order inside each cell
        if (s.active[i]) g.sorted[fill[std::size_t(g.cell_of[i])]++] = std::uint32_t(i);
    return g;
}

} // namespace

void NeighborList::build(const State& s) {
    const std::size_t n = s.size();
    double rmax = 0.0;
    for (std::size_t i = 0; i < n; ++i)
        if (s.active[i]) rmax = std::max(rmax, s.r[i]);
    const CellGrid g = make_grid(s, 2.0 * rmax + skin);

    // For slot i, the candidates j > i in the 27 surrounding cells, ascending.
    auto candidates = [&](std::size_t i, auto&& emit) {
        if (!s.active[i]) return;
        long ix, iy, iz;
        g.cell(s.x[i], ix, iy, iz);
        for (long dz = -1; dz <= 1; ++dz) {
            const long cz = iz + dz;
            if (cz < 0 || cz >= g.nz) continue;
            for (long dy = -1; dy <= 1; ++dy) {
                const long cy = iy + dy;
                if (cy < 0 || cy >= g.ny) continue;
                for (long dx = -1; dx <= 1; ++dx) {
                    const long cx = ix + dx;
                    if (cx < 0 || cx >= g.nx) continue;
                    const std::size_t c = std::size_t((cz * g.ny + cy) * g.nx + cx);
                    for (std::uint32_t k = g.start[c]; k < g.start[c + 1]; ++k) {
                        const std::uint32_t j = g.sorted[k];
                        if (j <= i) continue;
                        const double cut = s.r[i] + s.r[j] + skin;
                        if ((s.x[i] - s.x[j]).squaredNorm() < cut * cut) emit(j);
                    }
                }
            }
        }
    };

    // One pass over contiguous ranges of slots, one range per thread, concatenated in
    // slot order: the pair order depends on slots only, never on the number of threads.
    std::vector<std::uint32_t> count(n + 1, 0);
    std::vector<std::vector<std::uint32_t>> found;
#pragma omp parallel if(n >= 4000)
    {
#pragma omp single
        found.resize(std::size_t(omp_get_num_threads()));
        const std::size_t t = std::size_t(omp_get_thread_num()), nt = found.size();
        const std::size_t lo = n * t / nt, hi = n * (t + 1) / nt;
        std::vector<std::uint32_t>& buf = found[t];
        buf.reserve(8 * (hi - lo));
        for (std::size_t i = lo; i < hi; ++i) {
            const std::size_t first = buf.size();
            candidates(i, [&](std::uint32_t j) { buf.push_back(j); });
            std::sort(buf.begin() + std::ptrdiff_t(first), buf.end());
            count[i + 1] = std::uint32_t(buf.size() - first);
        }
    }
    for (std::size_t i = 0; i < n; ++i) count[i + 1] += count[i];
    const std::size_t np = count[n];
    std::vector<std::uint32_t> npi(np), npj(np);
    std::vector<std::uint64_t> nkey(np);
    std::size_t at = 0; // the ranges' candidates, in slot order
    for (const auto& buf : found) {
        std::copy(buf.begin(), buf.end(), npj.begin() + std::ptrdiff_t(at));
        at += buf.size();
    }
    for (std::size_t i = 0; i < n; ++i) {
        for (std::uint32_t k = count[i]; k < count[i + 1]; ++k) {
            std::uint32_t a = std::uint32_t(i), b = npj[k];
            if (s.id[a] > s.id[b]) std::swap(a, b);
            npi[k] = a;
            npj[k] = b;
            nkey[k] = pair_key(s.id[a], s.id[b]);
        }
    }
    HistoryColumns& nhist = m_spare_hist; // its capacity kept from the last time
    nhist.assign(np);
    carry_history(s, npi, npj, nkey, nhist);
    pi = std::move(npi);
    pj = std::move(npj);
    key = std::move(nkey);
    std::swap(hist, nhist);
    m_ids = ids_digest(s);
    x_ref = s.x;
    ++builds;
    // every grain at its x_ref: reach 0 under the identity, at the scale of the coordinates
    motion = kIdentity;
    motion[15] = residuals(s, x_ref, kIdentity, 0.0).xmax;
    reach = 0.0;
    partition(s, true);
}

namespace {

/// What one pass over the far pairs [near, np) found: whether one is in contact (the pair
/// loop's own test, |d|^2 < (r_i + r_j)^2), and, when none is, the least dist^2 - rs^2 and
/// the largest dist^2 and rs.
struct FarScan {
    bool closed = false;
    double num = std::numeric_limits<double>::infinity(), d2max = 0.0, rsmax = 0.0;
};

/// In chunks, with no branch inside a chunk (one test per chunk, not per pair); stops at
/// the first chunk with a closed pair.
FarScan scan_far(const State& s, const std::vector<std::uint32_t>& pi,
                 const std::vector<std::uint32_t>& pj, std::size_t near) {
    const double* __restrict X = reinterpret_cast<const double*>(s.x.data());
    const double* __restrict R = s.r.data();
    const std::size_t np = pi.size();
    constexpr std::size_t kChunk = 256;
    FarScan out;
    for (std::size_t k0 = near; k0 < np; k0 += kChunk) {
        const std::size_t k1 = std::min(np, k0 + kChunk);
        bool any = false;
        double lo = out.num, hd = 0.0, hr = 0.0;
        for (std::size_t k = k0; k < k1; ++k) {
            const std::size_t i3 = 3 * std::size_t(pi[k]), j3 = 3 * std::size_t(pj[k]);
            const double dx = X[i3] - X[j3], dy = X[i3 + 1] - X[j3 + 1], dz = X[i3 + 2] - X[j3 + 2];
            const double dist2 = (dx * dx + dy * dy) + dz * dz;
            const double rs = R[pi[k]] + R[pj[k]];
            any |= !(dist2 >= rs * rs);
            const double g = dist2 - rs * rs;
            lo = g < lo ? g : lo;
            hd = dist2 > hd ? dist2 : hd;
            hr = rs > hr ? rs : hr;
        }
        if (any) {
            out.closed = true;
            return out;
        }
        out.num = std::min(out.num, lo);
        out.d2max = std::max(out.d2max, hd);
        out.rsmax = std::max(out.rsmax, hr);
    }
    return out;
}

} // namespace

bool NeighborList::far_closed_after(const State& s) {
    if (m_far_room > 0.0) return false;
    const FarScan f = scan_far(s, pi, pj, near);
    if (f.closed) {
        m_far_room = -1.0;
        return true;
    }
    // (|d| - rs) = (dist^2 - rs^2) / (|d| + rs) is at least the least numerator over the
    // largest denominator, rounded down (the numerators' rounding is below the slack of
    // dist^2 + rs^2). No far pair: none can close before the next partition, which resets
    // the room.
    const double den = std::sqrt(f.d2max) + f.rsmax;
    m_far_room = near >= pi.size()
                     ? std::numeric_limits<double>::infinity()
                     : (f.num - kSlack * (f.d2max + f.rsmax * f.rsmax)) / den * (1.0 - kSlack);
    return false;
}

bool NeighborList::far_closed(const State& s) const { return scan_far(s, pi, pj, near).closed; }

void NeighborList::partition(const State& s, bool fresh) {
    const std::size_t np = pi.size();
    const double m = near_margin();
    // each part in slot order: the two parts as they are merged, or (a list assigned in
    // another order) sorted
    std::vector<std::uint32_t> by_slot = slot_order();
    if (by_slot.size() != np) {
        by_slot.resize(np);
        for (std::size_t k = 0; k < np; ++k) by_slot[k] = std::uint32_t(k);
        std::stable_sort(by_slot.begin(), by_slot.end(), [&](std::uint32_t a, std::uint32_t b) {
            return slot_pair(pi[a], pj[a]) < slot_pair(pi[b], pj[b]);
        });
    }
    std::vector<std::uint32_t> order;
    order.reserve(np);
    std::vector<std::uint32_t> far_pairs;
    const std::size_t was_near = fresh ? 0 : std::min<std::size_t>(near, np);
    for (const std::uint32_t k : by_slot) {
        const std::size_t i = pi[k], j = pj[k];
        const Vec3 d = s.x[i] - s.x[j];
        const double dist2 = (d.x() * d.x() + d.y() * d.y()) + d.z() * d.z();
        const double rs = s.r[i] + s.r[j];
        const bool keep = !split || k < was_near || !(dist2 >= rs * rs) || dist2 < (rs + m) * (rs + m);
        (keep ? order : far_pairs).push_back(k);
    }
    const std::size_t nnear = order.size();
    order.insert(order.end(), far_pairs.begin(), far_pairs.end());
    // into the spare buffers (their capacity kept from the last time), then swapped in
    std::vector<std::uint32_t>& npi = m_spare_pi;
    std::vector<std::uint32_t>& npj = m_spare_pj;
    std::vector<std::uint64_t>& nkey = m_spare_key;
    HistoryColumns& nhist = m_spare_hist;
    npi.resize(np);
    npj.resize(np);
    nkey.resize(np);
    nhist.assign(np);
    for (std::size_t k = 0; k < np; ++k) {
        const std::size_t q = order[k];
        npi[k] = pi[q];
        npj[k] = pj[q];
        nkey[k] = key[q];
        if (k < nnear) nhist.set(k, hist.get(q)); // a far pair's history stays zero
    }
    std::swap(pi, npi);
    std::swap(pj, npj);
    std::swap(key, nkey);
    std::swap(hist, nhist);
    near = nnear;
    ++partitions;
    m_far_room = -1.0; // a new far part
    index(s);
}

std::vector<std::uint32_t> NeighborList::slot_order() const {
    const std::size_t np = pi.size(), nn = std::min<std::size_t>(near, np);
    auto slots = [&](std::size_t k) { return slot_pair(pi[k], pj[k]); };
    for (std::size_t k = 1; k < np; ++k)
        if (k != nn && !(slots(k - 1) < slots(k))) return {};
    std::vector<std::uint32_t> out(np);
    std::size_t a = 0, b = nn;
    for (std::size_t k = 0; k < np; ++k)
        out[k] = std::uint32_t((b >= np || (a < nn && slots(a) < slots(b))) ? a++ : b++);
    return out;
}

void NeighborList::index(const State& s) {
    // Gather index, in pair order for every slot; the region pair of every pair.
    const std::size_t n = s.size();
    const std::size_t np = pi.size();
    regions.resize(np);
    coh_area.resize(np);
    roll_radius.resize(np);
    roll_inertia.resize(np);
    for (std::size_t p = 0; p < np; ++p) {
        const std::size_t i = pi[p], j = pj[p];
        regions[p] = region_pair(s.region[i], s.region[j]);
        const PairConstants c = pair_constants(s.r[i], s.r[j], s.m[i], s.m[j]);
        coh_area[p] = c.coh_area;
        roll_radius[p] = c.roll_radius;
        roll_inertia[p] = c.roll_inertia;
    }
    // the gather index covers the near pairs, the only ones the pair loop evaluates
    const std::size_t nn = std::min<std::size_t>(near, np);
    offset.assign(n + 1, 0);
    for (std::size_t p = 0; p < nn; ++p) {
        ++offset[pi[p] + 1];
        ++offset[pj[p] + 1];
    }
    for (std::size_t i = 0; i < n; ++i) offset[i + 1] += offset[i];
    entry.resize(2 * nn);
    std::vector<std::uint32_t> fill(offset.begin(), offset.end() - 1);
    for (std::size_t p = 0; p < nn; ++p) {
        entry[fill[pi[p]]++] = std::uint32_t(2 * p);
        entry[fill[pj[p]]++] = std::uint32_t(2 * p + 1);
    }
}

void NeighborList::assign(std::vector<std::uint32_t> pi_, std::vector<std::uint32_t> pj_,
                          std::vector<std::uint64_t> key_, HistoryColumns hist_,
                          std::vector<Vec3> x_ref_, std::uint64_t builds_, const State& s,
                          std::uint64_t near_) {
    const std::size_t np = pi_.size(), n = s.size();
    if (pj_.size() != np || key_.size() != np || hist_.size() != np || x_ref_.size() != n)
        throw std::runtime_error("NeighborList::assign: arrays of inconsistent lengths");
    for (std::size_t p = 0; p < np; ++p) {
        if (pi_[p] >= n || pj_[p] >= n)
            throw std::runtime_error("NeighborList::assign: pair slot out of range");
        if (!s.active[pi_[p]] || !s.active[pj_[p]])
            throw std::runtime_error("NeighborList::assign: pair " + std::to_string(p) +
                                     " joins an inactive grain (id " +
                                     std::to_string(s.id[s.active[pi_[p]] ? pj_[p] : pi_[p]]) + ")");
    }
    pi = std::move(pi_);
    pj = std::move(pj_);
    key = std::move(key_);
    hist = std::move(hist_);
    x_ref = std::move(x_ref_);
    builds = builds_;
    near = std::min<std::uint64_t>(near_, np);
    m_ids = ids_digest(s);
    motion = kIdentity; // not known: the checkpoint's loader sets them after
    reach = -1.0;
    m_far_room = -1.0;
    index(s);
}

void NeighborList::carry_history(const State& s, const std::vector<std::uint32_t>& npi,
                                 const std::vector<std::uint32_t>& npj,
                                 const std::vector<std::uint64_t>& nkey,
                                 HistoryColumns& nhist) const {
    // A contact that is no longer a candidate pair has opened by more than the skin and
    // its history is dropped. When the slots still hold the ids they held at the last
    // build and each part of that list runs in slot order (as build() and partition()
    // make them), the two lists are merged by (lower slot, higher slot) in one pass;
    // otherwise the history goes over by key.
    const std::size_t np_old = key.size(), np = nkey.size();
    const auto slots = slot_pair;
    const std::vector<std::uint32_t> old_order =
        np_old > 0 && m_ids == ids_digest(s) ? slot_order() : std::vector<std::uint32_t>{};
    if (!old_order.empty()) {
        std::size_t q = 0; // position in old_order
        auto old_slots = [&](std::size_t u) {
            const std::size_t k = old_order[u];
            return slots(pi[k], pj[k]);
        };
        for (std::size_t p = 0; p < np && q < np_old; ++p) {
            const std::uint64_t t = slots(npi[p], npj[p]);
            while (q < np_old && old_slots(q) < t) ++q;
            if (q < np_old && old_slots(q) == t && hist.exists(old_order[q])) {
                const std::size_t k = old_order[q];
                if (key[k] != nkey[p])
                    throw std::logic_error("NeighborList::build: pair " + std::to_string(p) +
                                           " changed its ids between builds");
                nhist.set(p, hist.get(k));
            }
        }
        return;
    }
    const std::vector<ContactRecord> old = contacts();
    for (std::size_t p = 0; p < np; ++p) {
        auto it = std::lower_bound(old.begin(), old.end(), nkey[p],
                                   [](const ContactRecord& c, std::uint64_t k) { return c.key < k; });
        if (it != old.end() && it->key == nkey[p]) nhist.set(p, it->h);
    }
}

std::vector<ContactRecord> NeighborList::contacts() const {
    std::vector<ContactRecord> out;
    for (std::size_t p = 0; p < key.size(); ++p)
        if (hist.exists(p)) out.push_back({key[p], hist.get(p)});
    std::sort(out.begin(), out.end(),
              [](const ContactRecord& a, const ContactRecord& b) { return a.key < b.key; });
    return out;
}

void NeighborList::restore(const std::vector<ContactRecord>& records) {
    hist.assign(key.size());
    std::vector<ContactRecord> sorted = records;
    std::sort(sorted.begin(), sorted.end(),
              [](const ContactRecord& a, const ContactRecord& b) { return a.key < b.key; });
    std::size_t matched = 0;
    for (std::size_t p = 0; p < key.size(); ++p) {
        auto it = std::lower_bound(sorted.begin(), sorted.end(), key[p],
                                   [](const ContactRecord& c, std::uint64_t k) { return c.key < k; });
        if (it != sorted.end() && it->key == key[p]) {
            hist.set(p, it->h);
            ++matched;
        }
    }
    if (matched != sorted.size())
        throw std::runtime_error("NeighborList::restore: " + std::to_string(sorted.size() - matched) +
                                 " contact records name pairs that are not neighbours");
}

}  // namespace rubble
