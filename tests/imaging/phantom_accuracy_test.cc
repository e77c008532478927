// Issue 3's accuracy criterion on the phantom: 128³, >= 60 touching grains, SNR 5, blur 1 voxel
// → at least 95 % of the true grains matched one-to-one at IoU >= 0.8.
#include <gtest/gtest.h>

#include "imaging/evaluate.h"
#include "imaging/phantom/phantom.h"
#include "imaging/segment.h"

namespace ct2dem::imaging {
namespace {

TEST(PhantomAccuracy, MatchesNinetyFivePercentOfGrainsAtSnr5) {
  phantom::PhantomOptions po;
  po.size = 128;
  po.grains = 70;
  po.snr = 5;
  po.blur = 1;
  po.seed = 3;
  const phantom::Phantom ph = phantom::GeneratePhantom(po);
  uint32_t max_label = 0;
  for (uint32_t l : ph.labels) max_label = std::max(max_label, l);
  ASSERT_GE(max_label, 60u) << "the phantom must hold at least 60 grains";

  InputVolume in;
  in.shape = ph.geometry.shape;
  in.dtype = Dtype::kUInt8;
  in.u8.assign(ph.grey.begin(), ph.grey.end());
  SegmentOptions o;  // the defaults must do it
  o.voxel_size = ph.geometry.voxel_size;
  const SegmentResult r = Segment(std::move(in), o, ProgressMode::kNone);
  const MatchStats m = MatchLabels(ph.labels, r.labels, 0.8);
  RecordProperty("matched_fraction", std::to_string(m.matched_fraction()));
  std::cerr << "phantom: " << m.truth_grains << " true grains, " << m.found_grains << " found, "
            << m.matched << " matched (" << 100 * m.matched_fraction() << " %), over " << m.over
            << ", under " << m.under << ", median volume error " << m.median_volume_error << "\n";
  EXPECT_GE(m.matched_fraction(), 0.95);
  EXPECT_TRUE(r.fov.active()) << "the cylinder's field of view should be detected";
}

}  // namespace
}  // namespace ct2dem::imaging
