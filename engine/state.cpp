#include "engine/state.hpp"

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

}  // namespace rubble
