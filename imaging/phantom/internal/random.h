#pragma once
/// @file Random streams of the phantom: std::mt19937_64 engines seeded by SplitMix64 from
/// (seed, stream, index), with our own uniform and normal transforms, so results do not depend
/// on the standard library's distributions (implementation-defined) or on the thread count.

#include <cmath>
#include <cstdint>
#include <numbers>
#include <random>

namespace ct2dem::phantom::internal {

/// Streams of one run; each grain, slice, ... draws from its own engine.
enum class Stream : uint64_t { kShape = 1, kPlacement = 2, kNoise = 3, kRings = 4 };

/// SplitMix64 step (Steele, Lea & Flood 2014): a well-mixed 64-bit value from a counter.
inline uint64_t SplitMix64(uint64_t x) {
  x += 0x9e3779b97f4a7c15ULL;
  x = (x ^ (x >> 30)) * 0xbf58476d1ce4e5b9ULL;
  x = (x ^ (x >> 27)) * 0x94d049bb133111ebULL;
  return x ^ (x >> 31);
}

/// Seed of engine `index` of `stream` for the run seed `seed`.
inline uint64_t StreamSeed(uint64_t seed, Stream stream, uint64_t index) {
  return SplitMix64(SplitMix64(SplitMix64(seed) ^ static_cast<uint64_t>(stream)) ^ index);
}

/// A mt19937_64 engine with portable transforms.
class Rng {
 public:
  explicit Rng(uint64_t seed) : engine_(seed) {}
  /// Uniform in [0, 1), 53 random bits.
  double Uniform() { return static_cast<double>(engine_() >> 11) * 0x1.0p-53; }
  /// Uniform in [lo, hi).
  double Uniform(double lo, double hi) { return lo + (hi - lo) * Uniform(); }
  /// Standard normal by the Box–Muller transform (both values used).
  double Normal() {
    if (has_spare_) {
      has_spare_ = false;
      return spare_;
    }
    const double u1 = (static_cast<double>(engine_() >> 11) + 0.5) * 0x1.0p-53;  // (0, 1)
    const double u2 = Uniform();
    const double radius = std::sqrt(-2.0 * std::log(u1));
    const double angle = 2.0 * std::numbers::pi * u2;
    spare_ = radius * std::sin(angle);
    has_spare_ = true;
    return radius * std::cos(angle);
  }

 private:
  std::mt19937_64 engine_;
  bool has_spare_ = false;
  double spare_ = 0;
};

}  // namespace ct2dem::phantom::internal
