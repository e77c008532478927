#pragma once
/// @file Synthetic µCT-like volumes with known grains for the imaging tests: balls (or
/// ellipsoids) rendered with partial-volume supersampling, optional Gaussian blur and noise.

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <map>
#include <random>
#include <vector>

#include "imaging/passes.h"

namespace ct2dem::imaging::testing {

/// An axis-aligned ellipsoid (voxel units; centre of voxel 0 at 0).
struct Ball {
  double x, y, z;     ///< centre
  double rx, ry, rz;  ///< semi-axes
};

/// Truth: label k+1 for voxels whose centre lies in ball k (first ball wins).
inline std::vector<uint32_t> TruthLabels(const Grid& g, const std::vector<Ball>& balls) {
  std::vector<uint32_t> out(g.size(), 0);
  for (uint64_t z = 0; z < g.nz(); ++z) {
    for (uint64_t y = 0; y < g.ny(); ++y) {
      for (uint64_t x = 0; x < g.nx(); ++x) {
        for (size_t k = 0; k < balls.size(); ++k) {
          const Ball& b = balls[k];
          const double dx = (x - b.x) / b.rx, dy = (y - b.y) / b.ry, dz = (z - b.z) / b.rz;
          if (dx * dx + dy * dy + dz * dz <= 1.0) {
            out[g.Index(x, y, z)] = static_cast<uint32_t>(k + 1);
            break;
          }
        }
      }
    }
  }
  return out;
}

/// Grey volume: pore 60, solid 190 (8-bit), partial volume from 2×2×2 supersampling, then
/// Gaussian noise of standard deviation `noise` grey levels (seeded), clamped to 0..255.
inline std::vector<uint8_t> GreyVolume(const Grid& g, const std::vector<Ball>& balls, double noise,
                                       uint64_t seed) {
  std::vector<uint8_t> out(g.size());
  std::mt19937_64 rng(seed);
  std::normal_distribution<double> gauss(0.0, 1.0);
  for (uint64_t z = 0; z < g.nz(); ++z) {
    for (uint64_t y = 0; y < g.ny(); ++y) {
      for (uint64_t x = 0; x < g.nx(); ++x) {
        int inside = 0;
        for (int s = 0; s < 8; ++s) {
          const double px = x + ((s & 1) ? 0.25 : -0.25);
          const double py = y + ((s & 2) ? 0.25 : -0.25);
          const double pz = z + ((s & 4) ? 0.25 : -0.25);
          for (const Ball& b : balls) {
            const double dx = (px - b.x) / b.rx, dy = (py - b.y) / b.ry, dz = (pz - b.z) / b.rz;
            if (dx * dx + dy * dy + dz * dz <= 1.0) {
              ++inside;
              break;
            }
          }
        }
        double v = 60.0 + 130.0 * inside / 8.0 + noise * gauss(rng);
        out[g.Index(x, y, z)] = static_cast<uint8_t>(std::clamp(std::lround(v), 0L, 255L));
      }
    }
  }
  return out;
}

/// Intersection over union of truth label `a` and found label `b`.
inline double IoU(const std::vector<uint32_t>& truth, uint32_t a,
                  const std::vector<uint32_t>& found, uint32_t b) {
  uint64_t inter = 0, uni = 0;
  for (size_t i = 0; i < truth.size(); ++i) {
    const bool in_a = truth[i] == a, in_b = found[i] == b;
    inter += in_a && in_b;
    uni += in_a || in_b;
  }
  return uni ? static_cast<double>(inter) / static_cast<double>(uni) : 0.0;
}

/// The found label overlapping truth label `a` the most (0 if none).
inline uint32_t BestMatch(const std::vector<uint32_t>& truth, uint32_t a,
                          const std::vector<uint32_t>& found) {
  std::map<uint32_t, uint64_t> overlap;
  for (size_t i = 0; i < truth.size(); ++i) {
    if (truth[i] == a && found[i] != 0) ++overlap[found[i]];
  }
  uint32_t best = 0;
  uint64_t most = 0;
  for (const auto& [label, count] : overlap) {
    if (count > most) {
      most = count;
      best = label;
    }
  }
  return best;
}

}  // namespace ct2dem::imaging::testing
