#pragma once
/// The run's random numbers: a seeded 64-bit generator with a portable uniform
/// distribution (std::uniform_real_distribution differs between libraries).

#include <cstdint>

namespace rubble {

/// splitmix64-seeded xoshiro256** generator; its state is four words (a run draws
/// nothing after preparation, so checkpoints need none).
class Rng {
public:
    /// Seeds all four words from one 64-bit seed through splitmix64.
    explicit Rng(std::uint64_t seed = 0) {
        for (auto& w : s) {
            seed += 0x9e3779b97f4a7c15ull;
            std::uint64_t z = seed;
            z = (z ^ (z >> 30)) * 0xbf58476d1ce4e5b9ull;
            z = (z ^ (z >> 27)) * 0x94d049bb133111ebull;
            w = z ^ (z >> 31);
        }
    }
    /// Next 64 random bits.
    std::uint64_t next() {
        const std::uint64_t result = rotl(s[1] * 5, 7) * 9;
        const std::uint64_t t = s[1] << 17;
        s[2] ^= s[0];
        s[3] ^= s[1];
        s[1] ^= s[2];
        s[0] ^= s[3];
        s[2] ^= t;
        s[3] = rotl(s[3], 45);
        return result;
    }
    /// Uniform in [0, 1) with 53 random bits.
    double uniform() { return double(next() >> 11) * 0x1.0p-53; }
    /// Uniform in [a, b).
    double uniform(double a, double b) { return a + (b - a) * uniform(); }

    std::uint64_t s[4]; ///< generator state

private:
    static std::uint64_t rotl(std::uint64_t x, int k) { return (x << k) | (x >> (64 - k)); }
};

}  // namespace rubble
