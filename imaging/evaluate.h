#pragma once
/// @file Comparing a segmentation with ground truth (phantom tests and benchmarks).

#include <cstdint>
#include <span>
#include <vector>

namespace ct2dem::imaging {

/// How a found label volume compares with a true one (same shape, 0 = background).
struct MatchStats {
  uint64_t truth_grains = 0;  ///< labels present in the truth
  uint64_t found_grains = 0;  ///< labels present in the segmentation
  uint64_t matched = 0;       ///< truth grains matched one-to-one (mutual best IoU >= min_iou)
  uint64_t over = 0;          ///< truth grains covered >= 10 % each by two or more found grains
  uint64_t under = 0;         ///< found grains covering >= 10 % each of two or more truth grains
  double median_volume_error = 0;  ///< median |V_found − V_true| / V_true over matched grains
  double median_iou = 0;           ///< median best IoU over truth grains

  double matched_fraction() const {
    return truth_grains ? static_cast<double>(matched) / static_cast<double>(truth_grains) : 0;
  }
  double over_fraction() const {
    return truth_grains ? static_cast<double>(over) / static_cast<double>(truth_grains) : 0;
  }
  double under_fraction() const {
    return found_grains ? static_cast<double>(under) / static_cast<double>(found_grains) : 0;
  }
};

/// Matches grains by voxel overlap. A truth grain is matched when its best-IoU found grain has it
/// as its own best-IoU truth grain and the IoU is at least `min_iou` (one-to-one by
/// construction). Over-/under-segmentation use the 10 % coverage rule of the scikit-image peer
/// (bench/imaging/README.md).
MatchStats MatchLabels(std::span<const uint32_t> truth, std::span<const uint32_t> found,
                       double min_iou = 0.8);

}  // namespace ct2dem::imaging
