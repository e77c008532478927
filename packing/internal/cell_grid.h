#pragma once
/// @file A dense uniform cell grid over a point set, for neighbour searches between balls.

#include <Eigen/Core>
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <vector>

namespace ct2dem::packing::internal {

/// Points binned into cubic cells (counting sort, CSR). Rebuilt whenever points move.
class CellGrid {
 public:
  /// Bins `points` into cells of edge ≥ `cell` (m). The edge grows if the grid would have more
  /// than ~8 cells per point, so memory stays linear in the number of points.
  void Build(const std::vector<Eigen::Vector3d>& points, double cell) {
    lower_ = Eigen::Vector3d::Constant(0);
    Eigen::Vector3d upper = lower_;
    if (!points.empty()) {
      lower_ = points[0];
      upper = points[0];
      for (const auto& p : points) {
        lower_ = lower_.cwiseMin(p);
        upper = upper.cwiseMax(p);
      }
    }
    const Eigen::Vector3d ext = upper - lower_;
    const double limit = 8.0 * static_cast<double>(points.size()) + 64;
    cell_ = cell;
    for (;;) {
      for (int a = 0; a < 3; ++a) dims_[a] = static_cast<int64_t>(ext[a] / cell_) + 1;
      if (static_cast<double>(dims_[0]) * dims_[1] * dims_[2] <= limit) break;
      cell_ *= 1.5;
    }
    const size_t ncell = static_cast<size_t>(dims_[0] * dims_[1] * dims_[2]);
    start_.assign(ncell + 1, 0);
    cell_of_.resize(points.size());
    for (size_t i = 0; i < points.size(); ++i) {
      cell_of_[i] = CellIndex(points[i]);
      ++start_[cell_of_[i] + 1];
    }
    for (size_t c = 0; c < ncell; ++c) start_[c + 1] += start_[c];
    items_.resize(points.size());
    std::vector<uint32_t> fill(start_.begin(), start_.end() - 1);
    for (size_t i = 0; i < points.size(); ++i)
      items_[fill[cell_of_[i]]++] = static_cast<uint32_t>(i);
  }

  /// Calls f(j) for every point j in the 27 cells around `p` (p need not be a grid point).
  template <typename F>
  void ForNear(const Eigen::Vector3d& p, F&& f) const {
    int64_t c[3];
    for (int a = 0; a < 3; ++a) {
      c[a] = static_cast<int64_t>(std::floor((p[a] - lower_[a]) / cell_));
    }
    for (int64_t z = std::max<int64_t>(c[2] - 1, 0); z <= std::min(c[2] + 1, dims_[2] - 1); ++z) {
      for (int64_t y = std::max<int64_t>(c[1] - 1, 0); y <= std::min(c[1] + 1, dims_[1] - 1); ++y) {
        for (int64_t x = std::max<int64_t>(c[0] - 1, 0); x <= std::min(c[0] + 1, dims_[0] - 1);
             ++x) {
          const size_t cell = static_cast<size_t>((z * dims_[1] + y) * dims_[0] + x);
          for (uint32_t k = start_[cell]; k < start_[cell + 1]; ++k) f(items_[k]);
        }
      }
    }
  }

  /// Calls f(i, j) once for every pair i < j in the same or adjacent cells.
  template <typename F>
  void ForPairs(const std::vector<Eigen::Vector3d>& points, F&& f) const {
    for (size_t i = 0; i < points.size(); ++i) {
      ForNear(points[i], [&](uint32_t j) {
        if (j > i) f(static_cast<uint32_t>(i), j);
      });
    }
  }

  double cell() const { return cell_; }

 private:
  size_t CellIndex(const Eigen::Vector3d& p) const {
    int64_t c[3];
    for (int a = 0; a < 3; ++a) {
      c[a] = std::clamp<int64_t>(static_cast<int64_t>((p[a] - lower_[a]) / cell_), 0, dims_[a] - 1);
    }
    return static_cast<size_t>((c[2] * dims_[1] + c[1]) * dims_[0] + c[0]);
  }

  Eigen::Vector3d lower_ = Eigen::Vector3d::Zero();
  double cell_ = 1;
  int64_t dims_[3] = {1, 1, 1};
  std::vector<uint32_t> start_, items_;
  std::vector<size_t> cell_of_;
};

}  // namespace ct2dem::packing::internal
