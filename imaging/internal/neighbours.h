#pragma once
/// @file Voxel neighbourhoods (6 or 26) with bounds checks only at the volume faces.

#include <array>
#include <cstdint>
#include <cstdlib>
#include <vector>

#include "imaging/passes.h"

namespace ct2dem::imaging::internal {

/// Linear offsets and (dx, dy, dz) steps of a 6- or 26-neighbourhood on `grid`.
class Neighbourhood {
 public:
  Neighbourhood(const Grid& grid, int connectivity)
      : nx_(grid.nx()), ny_(grid.ny()), nz_(grid.nz()) {
    for (int dz = -1; dz <= 1; ++dz) {
      for (int dy = -1; dy <= 1; ++dy) {
        for (int dx = -1; dx <= 1; ++dx) {
          const int manhattan = std::abs(dx) + std::abs(dy) + std::abs(dz);
          if (manhattan == 0 || (connectivity == 6 && manhattan > 1)) continue;
          steps_.push_back({dx, dy, dz});
          offsets_.push_back((static_cast<int64_t>(dz) * static_cast<int64_t>(ny_) + dy) *
                                 static_cast<int64_t>(nx_) +
                             dx);
        }
      }
    }
  }

  /// Calls f(neighbour_index) for every in-volume neighbour of voxel `index`, in a fixed order.
  template <typename F>
  void ForEach(uint64_t index, F&& f) const {
    uint64_t x, y, z;
    if (index <= 0xFFFFFFFFu) {  // 32-bit division is several times faster
      const uint32_t i32 = static_cast<uint32_t>(index), nx32 = static_cast<uint32_t>(nx_);
      const uint32_t t = i32 / nx32;
      x = i32 - t * nx32;
      y = t % static_cast<uint32_t>(ny_);
      z = t / static_cast<uint32_t>(ny_);
    } else {
      const uint64_t t = index / nx_;
      x = index - t * nx_;
      y = t % ny_;
      z = t / ny_;
    }
    const size_t n = offsets_.size();
    if (x > 0 && y > 0 && z > 0 && x + 1 < nx_ && y + 1 < ny_ && z + 1 < nz_) {
      for (size_t k = 0; k < n; ++k)
        f(static_cast<uint64_t>(static_cast<int64_t>(index) + offsets_[k]));
      return;
    }
    for (size_t k = 0; k < n; ++k) {
      const auto& s = steps_[k];
      if ((s[0] < 0 && x == 0) || (s[0] > 0 && x + 1 >= nx_) || (s[1] < 0 && y == 0) ||
          (s[1] > 0 && y + 1 >= ny_) || (s[2] < 0 && z == 0) || (s[2] > 0 && z + 1 >= nz_)) {
        continue;
      }
      f(static_cast<uint64_t>(static_cast<int64_t>(index) + offsets_[k]));
    }
  }

  size_t size() const { return offsets_.size(); }

 private:
  uint64_t nx_, ny_, nz_;
  std::vector<std::array<int, 3>> steps_;
  std::vector<int64_t> offsets_;
};

}  // namespace ct2dem::imaging::internal
