#pragma once
/// @file Uniform cell grid over ball centres, stored in cell order, for neighbour queries; and
/// a deterministic parallel collection of per-ball results.
///
/// Why: the rigid settler's Verlet rebuild and the output steps' overlap search both need every
/// ball pair within a reach. Both used a hash map of per-cell vectors, walked serially: at
/// 98,356 balls the rigid rebuild took most of a 12.6 ms step (bench/dem/oedometer_RESULTS.md
/// §3f) from allocations and random memory access. Here the balls are counting-sorted into a
/// dense array of cells (O(N + cells)), the centres are copied in that order so that a cell's
/// candidates are read contiguously, and the per-ball loops run in parallel over blocks whose
/// outputs are concatenated in ball order, so the result does not depend on the thread count.
///
/// Cells are cubes of edge ≥ the requested one (enlarged when the bounding box would need more
/// than ~4 cells per ball, e.g. a loose column); a query visits the 27 cells around a ball, so
/// it finds every ball whose centre lies within one requested cell edge.

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <vector>

#include "core/error.h"
#include "dem/vec3.h"

namespace ct2dem::oedometer {

class BallGrid {
 public:
  /// `x`: ball centres (m, finite); `cell`: m, > 0, at least the largest reach of any query.
  BallGrid(const std::vector<dem::Vec3>& x, double cell) {
    const size_t n = x.size();
    dem::Vec3 lo{0, 0, 0}, hi{0, 0, 0};
    if (n > 0) lo = hi = x[0];
    for (const dem::Vec3& p : x) {
      lo = {std::min(lo.x, p.x), std::min(lo.y, p.y), std::min(lo.z, p.z)};
      hi = {std::max(hi.x, p.x), std::max(hi.y, p.y), std::max(hi.z, p.z)};
    }
    if (!std::isfinite(lo.x + lo.y + lo.z + hi.x + hi.y + hi.z) || !(cell > 0)) {
      throw NumericalError("oedometer: a ball centre or the grid cell is not finite");
    }
    // At most ~4 cells per ball: a larger cell still finds every pair.
    const double max_cells = 4.0 * static_cast<double>(n) + 64;
    for (;;) {
      const double ex = (hi.x - lo.x) / cell + 1, ey = (hi.y - lo.y) / cell + 1,
                   ez = (hi.z - lo.z) / cell + 1;
      if (ex * ey * ez > max_cells) {
        cell *= std::max(1.25, std::cbrt(ex * ey * ez / max_cells));
        continue;
      }
      nx_ = static_cast<int64_t>(ex);
      ny_ = static_cast<int64_t>(ey);
      nz_ = static_cast<int64_t>(ez);
      break;
    }
    lo_ = lo;
    inv_cell_ = 1 / cell;
    const size_t cells = static_cast<size_t>(nx_ * ny_ * nz_);
    cell_of_.resize(n);
    start_.assign(cells + 1, 0);
    for (size_t i = 0; i < n; ++i) {
      const Cell c = CellOf(x[i]);
      cell_of_[i] = static_cast<uint32_t>((c.z * ny_ + c.y) * nx_ + c.x);
      ++start_[cell_of_[i] + 1];
    }
    for (size_t c = 0; c < cells; ++c) start_[c + 1] += start_[c];
    ball_.resize(n);
    xs_.resize(n);
    std::vector<uint32_t> fill(start_.begin(), start_.end() - 1);
    for (size_t i = 0; i < n; ++i) {  // stable: a cell's balls in increasing index
      const uint32_t k = fill[cell_of_[i]]++;
      ball_[k] = static_cast<uint32_t>(i);
      xs_[k] = x[i];
    }
  }

  /// Calls f(j, x_j) for every ball j (i itself included) in the 27 cells around ball i, cell by
  /// cell, each cell's balls in increasing index.
  template <class F>
  void ForEachNear(uint32_t i, F&& f) const {
    const int64_t c = cell_of_[i];
    const int64_t cx = c % nx_, cy = (c / nx_) % ny_, cz = c / (nx_ * ny_);
    for (int64_t z = std::max<int64_t>(cz - 1, 0); z <= std::min(cz + 1, nz_ - 1); ++z) {
      for (int64_t y = std::max<int64_t>(cy - 1, 0); y <= std::min(cy + 1, ny_ - 1); ++y) {
        const int64_t row = (z * ny_ + y) * nx_;
        // The three cells along x are contiguous in the sorted array.
        const uint32_t b = start_[row + std::max<int64_t>(cx - 1, 0)];
        const uint32_t e = start_[row + std::min(cx + 1, nx_ - 1) + 1];
        for (uint32_t k = b; k < e; ++k) f(ball_[k], xs_[k]);
      }
    }
  }

 private:
  struct Cell {
    int64_t x, y, z;
  };
  Cell CellOf(const dem::Vec3& p) const {
    auto axis = [](double v, int64_t n) {
      return std::clamp<int64_t>(static_cast<int64_t>(v), 0, n - 1);
    };
    return {axis((p.x - lo_.x) * inv_cell_, nx_), axis((p.y - lo_.y) * inv_cell_, ny_),
            axis((p.z - lo_.z) * inv_cell_, nz_)};
  }

  dem::Vec3 lo_{};
  double inv_cell_ = 1;
  int64_t nx_ = 1, ny_ = 1, nz_ = 1;
  std::vector<uint32_t> cell_of_, start_, ball_;
  std::vector<dem::Vec3> xs_;
};

/// Runs visit(i, out) for every ball i < n, appending ball i's results to `out`, in parallel
/// over blocks of balls (when n ≥ parallel_from), and returns the results in ball order: the
/// same vector for any thread count.
template <class T, class Visit>
std::vector<T> CollectByBall(uint32_t n, uint32_t parallel_from, Visit&& visit) {
  constexpr uint32_t kBlock = 2048;
  const int64_t blocks = (int64_t{n} + kBlock - 1) / kBlock;
  std::vector<std::vector<T>> part(static_cast<size_t>(blocks));
#pragma omp parallel for schedule(dynamic, 1) if (n >= parallel_from)
  for (int64_t blk = 0; blk < blocks; ++blk) {
    const uint32_t end = std::min<uint32_t>(n, static_cast<uint32_t>((blk + 1) * kBlock));
    for (uint32_t i = static_cast<uint32_t>(blk * kBlock); i < end; ++i) {
      visit(i, part[static_cast<size_t>(blk)]);
    }
  }
  size_t total = 0;
  for (const auto& p : part) total += p.size();
  std::vector<T> out;
  out.reserve(total);
  for (const auto& p : part) out.insert(out.end(), p.begin(), p.end());
  return out;
}

}  // namespace ct2dem::oedometer
