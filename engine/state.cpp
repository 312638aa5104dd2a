#include "engine/state.hpp"

#include <algorithm>
#include <cmath>
#include <numeric>
#include <stdexcept>

namespace rubble {

std::size_t State::add(const Vec3& pos, double radius, double mass, std::uint32_t pid,
                       Region reg) {
    x.push_back(pos);
    v.push_back(Vec3::Zero());
    w.push_back(Vec3::Zero());
    f.push_back(Vec3::Zero());
    tau.push_back(Vec3::Zero());
    r.push_back(radius);
    m.push_back(mass);
    region.push_back(static_cast<std::uint8_t>(reg));
    active.push_back(1);
    id.push_back(pid);
    return x.size() - 1;
}

void State::resize(std::size_t n) {
    x.resize(n, Vec3::Zero());
    v.resize(n, Vec3::Zero());
    w.resize(n, Vec3::Zero());
    f.resize(n, Vec3::Zero());
    tau.resize(n, Vec3::Zero());
    r.resize(n, 0.0);
    m.resize(n, 0.0);
    region.resize(n, 0);
    active.resize(n, 1);
    id.resize(n, 0);
}

namespace {
template <class T> void permute(std::vector<T>& a, const std::vector<std::size_t>& order) {
    std::vector<T> out;
    out.reserve(a.size());
    for (std::size_t k : order) out.push_back(a[k]);
    a.swap(out);
}
}  // namespace

void State::reorder(const std::vector<std::size_t>& order) {
    if (order.size() != size()) throw std::invalid_argument("State::reorder: size mismatch");
    permute(x, order);
    permute(v, order);
    permute(w, order);
    permute(f, order);
    permute(tau, order);
    permute(r, order);
    permute(m, order);
    permute(region, order);
    permute(active, order);
    permute(id, order);
}

std::uint64_t spread_bits3(std::uint64_t v) {
    v &= 0x1fffff;
    v = (v | v << 32) & 0x1f00000000ffffull;
    v = (v | v << 16) & 0x1f0000ff0000ffull;
    v = (v | v << 8) & 0x100f00f00f00f00full;
    v = (v | v << 4) & 0x10c30c30c30c30c3ull;
    v = (v | v << 2) & 0x1249249249249249ull;
    return v;
}

std::vector<std::size_t> spatial_order(const State& s, double cell) {
    const std::size_t n = s.size();
    std::vector<std::size_t> order(n);
    std::iota(order.begin(), order.end(), std::size_t(0));
    if (n == 0 || !(cell > 0.0)) return order;
    Vec3 lo = s.x[0];
    for (const Vec3& p : s.x) lo = lo.cwiseMin(p);
    std::vector<std::uint64_t> code(n);
    for (std::size_t i = 0; i < n; ++i) {
        std::uint64_t c[3];
        for (int d = 0; d < 3; ++d)
            c[d] = std::uint64_t(std::min(std::floor((s.x[i][d] - lo[d]) / cell), 2097151.0));
        code[i] = spread_bits3(c[0]) | spread_bits3(c[1]) << 1 | spread_bits3(c[2]) << 2;
    }
    std::stable_sort(order.begin(), order.end(),
                     [&](std::size_t a, std::size_t b) { return code[a] < code[b]; });
    return order;
}

}  // namespace rubble
