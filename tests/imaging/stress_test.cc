// Non-local means (--denoise nlmeans) and issue 9's numerical stress of the imaging stage: SNR 2
// and strong ring artefacts on the 128³ phantom either meet a stated accuracy or stop with a
// clear error; pure noise (no grains) is refused rather than segmented into garbage.
#include <gtest/gtest.h>

#include <cmath>

#include "core/error.h"
#include "imaging/evaluate.h"
#include "imaging/passes.h"
#include "imaging/phantom/phantom.h"
#include "imaging/segment.h"

namespace ct2dem::imaging {
namespace {

phantom::PhantomOptions Options128(double snr) {
  phantom::PhantomOptions po;
  po.size = 128;
  po.grains = 70;
  po.snr = snr;
  po.blur = 1;
  po.seed = 3;
  return po;
}

InputVolume Input(const phantom::Phantom& ph) {
  InputVolume in;
  in.shape = ph.geometry.shape;
  if (ph.grey.empty()) return in;
  const bool sixteen = *std::max_element(ph.grey.begin(), ph.grey.end()) > 255;
  in.dtype = sixteen ? Dtype::kUInt16 : Dtype::kUInt8;
  if (sixteen) {
    in.u16 = ph.grey;
  } else {
    in.u8.assign(ph.grey.begin(), ph.grey.end());
  }
  return in;
}

MatchStats SegmentAndMatch(const phantom::Phantom& ph, SegmentOptions o) {
  o.voxel_size = ph.geometry.voxel_size;
  const SegmentResult r = Segment(Input(ph), o, ProgressMode::kNone);
  const MatchStats m = MatchLabels(ph.labels, r.labels, 0.8);
  std::cerr << "  " << m.truth_grains << " true, " << m.found_grains << " found, "
            << 100 * m.matched_fraction() << " % matched, over " << m.over << ", under " << m.under
            << "\n";
  return m;
}

// RMS difference to the noise-free rendering, inside the field of view (the phantom keeps the
// outside at the pore value without noise).
template <typename T>
double RmsError(std::span<const T> a, const std::vector<uint16_t>& clean) {
  double s = 0;
  for (size_t i = 0; i < clean.size(); ++i) {
    const double d = static_cast<double>(a[i]) - clean[i];
    s += d * d;
  }
  return std::sqrt(s / static_cast<double>(clean.size()));
}

// Non-local means on a noisy 64³ phantom (SNR 3) moves the grey values towards the noise-free
// rendering of the same grains: the RMS error must at least halve. For Gaussian noise at SNR 3
// (σ = contrast/3) averaging ≥ 4 similar patches halves it; NLM on 21×21 windows finds many more
// in the flat grain and pore interiors, while edges keep part of the error. The 16-bit volume is
// the same one scaled by 257 (filtered with OpenCV's L1 patch distance).
TEST(NonLocalMeans, HalvesTheErrorToTheNoiseFreeVolumeIn8And16Bit) {
  phantom::PhantomOptions po;
  po.size = 64;
  po.grains = 14;
  po.min_solid_fraction = 0;
  po.seed = 5;
  po.snr = 0;
  const phantom::Phantom clean = phantom::GeneratePhantom(po);
  const double contrast = static_cast<double>(clean.solid_grey) - clean.pore_grey;
  const double sigma = contrast / 3;
  Grid g;
  g.shape = clean.geometry.shape;
  std::vector<uint8_t> noisy8(clean.grey.size());
  std::vector<uint16_t> noisy16(clean.grey.size()), clean16(clean.grey.size());
  uint64_t state = 99;
  auto normal = [&] {
    double s = 0;  // sum of 12 uniforms − 6 ≈ N(0, 1), deterministic
    for (int k = 0; k < 12; ++k) {
      state = state * 6364136223846793005ULL + 1442695040888963407ULL;
      s += static_cast<double>(state >> 11) / 9007199254740992.0;
    }
    return s - 6;
  };
  for (size_t i = 0; i < clean.grey.size(); ++i) {
    const double v = clean.grey[i] + sigma * normal();
    noisy8[i] = static_cast<uint8_t>(std::clamp(std::lround(v), 0L, 255L));
    noisy16[i] = static_cast<uint16_t>(std::clamp(std::lround(257 * v), 0L, 65535L));
    clean16[i] = static_cast<uint16_t>(257 * clean.grey[i]);
  }
  {
    const std::vector<float> out = NonLocalMeans(std::span<const uint8_t>(noisy8), g, 0);
    const double before = RmsError(std::span<const uint8_t>(noisy8), clean.grey);
    const double after = RmsError(std::span<const float>(out), clean.grey);
    std::cerr << "8-bit: RMS error to the noise-free volume " << before << " -> " << after << "\n";
    EXPECT_LT(after, 0.5 * before);
  }
  {
    const std::vector<float> out = NonLocalMeans(std::span<const uint16_t>(noisy16), g, 0);
    const double before = RmsError(std::span<const uint16_t>(noisy16), clean16);
    const double after = RmsError(std::span<const float>(out), clean16);
    std::cerr << "16-bit: RMS error to the noise-free volume " << before << " -> " << after << "\n";
    EXPECT_LT(after, 0.5 * before);
  }
  // The noise estimate (h = 0 uses it) recovers σ within 20 %: the median x-difference is
  // dominated by flat interiors.
  const double est = EstimateNoiseSigma(std::span<const uint8_t>(noisy8), g);
  EXPECT_NEAR(est, sigma, 0.2 * sigma);
}

// SNR 2 (noise σ half the contrast): the default Gaussian (σ = 1 voxel) averages ~ (2√π)^{3/2}
// ≈ 6.7 voxels' worth of noise, an effective SNR of ~ 13, so the segmentation stays close to
// the SNR 5 result. Stated accuracy at SNR 2: ≥ 90 % matched at IoU ≥ 0.8, over- and
// under-segmentation ≤ 5 % each (measured: 100 %, 0, 0). The same bar holds for
// --denoise nlmeans (h from the noise estimate), issue 3's 95 % bar being for SNR 5.
TEST(Stress, Snr2MeetsTheStatedAccuracyWithGaussianAndNonLocalMeans) {
  const phantom::Phantom ph = phantom::GeneratePhantom(Options128(2));
  for (const char* denoise : {"gaussian", "nlmeans"}) {
    SegmentOptions o;
    o.denoise = denoise;
    const MatchStats m = SegmentAndMatch(ph, o);
    EXPECT_GE(m.matched_fraction(), 0.90) << denoise;
    EXPECT_LE(m.over_fraction(), 0.05) << denoise;
    EXPECT_LE(m.under_fraction(), 0.05) << denoise;
  }
}

// Strong rings (amplitude 1.0, the phantom's maximum: offsets of N(0, 1) × the grain/pore
// contrast on 20 % of the radii around the rotation axis, so some rings shift a voxel across
// the threshold) at SNR 5, --rings auto: it measures 0.15 (above kRingStrengthThreshold and
// kRingResidualWarning) and corrects them (imaging/rings.h, 31 px window for rings this strong).
// Stated accuracy: issue 3's ≥ 95 % matched at IoU ≥ 0.8 (measured 100 %, no over- or
// under-segmentation, session 7; 97.1 % with the 15 px window; 88.6 % uncorrected, and at 256³
// 48–74 %, see bench/imaging/RESULTS.md). The default --rings off must stop on them with
// NumericalError. Corrected against uncorrected in detail: tests/imaging/rings_test.cc.
TEST(Stress, StrongRingsMeetTheStatedAccuracy) {
  phantom::PhantomOptions po = Options128(5);
  po.ring_artifacts = 1.0;
  const phantom::Phantom ph = phantom::GeneratePhantom(po);
  SegmentOptions o;
  o.rings = "auto";
  const MatchStats m = SegmentAndMatch(ph, o);
  EXPECT_GE(m.matched_fraction(), 0.95);
  EXPECT_LE(m.over_fraction(), 0.05);
  EXPECT_LE(m.under_fraction(), 0.05);
  // The default --rings off stops on them: a clear numerical error, not a result cut along the
  // rings (issue 9's contract; bench/imaging/RESULTS.md: 48–74 % matched at 256³ uncorrected).
  o.rings = "off";
  o.voxel_size = ph.geometry.voxel_size;
  try {
    Segment(Input(ph), o, ProgressMode::kNone);
    ADD_FAILURE() << "--rings off must stop on rings of amplitude 1.0";
  } catch (const NumericalError& e) {
    const std::string msg = e.what();
    EXPECT_NE(msg.find("--rings auto"), std::string::npos) << msg;
    EXPECT_NE(msg.find("--allow-rings"), std::string::npos) << msg;
  }
}

// Noise only (no grains, σ = 40 grey levels): the histogram is unimodal (Otsu η ≈ 2/π < 0.65,
// kMinSeparability), so there is no
// solid/pore boundary to find; the stage must say so instead of labelling noise blobs.
TEST(Stress, PureNoiseIsRefusedWithAClearError) {
  InputVolume in;
  in.shape = {48, 64, 64};
  in.dtype = Dtype::kUInt8;
  in.u8.resize(in.size());
  uint64_t state = 12345;
  for (uint8_t& v : in.u8) {
    // Sum of 12 uniforms − 6: approximately standard normal (deterministic LCG).
    double s = 0;
    for (int k = 0; k < 12; ++k) {
      state = state * 6364136223846793005ULL + 1442695040888963407ULL;
      s += static_cast<double>(state >> 11) / 9007199254740992.0;
    }
    v = static_cast<uint8_t>(std::clamp(128.0 + 40.0 * (s - 6.0), 0.0, 255.0));
  }
  SegmentOptions o;
  o.denoise = "none";
  try {
    Segment(std::move(in), o, ProgressMode::kNone);
    FAIL() << "noise without grains must not be segmented";
  } catch (const NumericalError& e) {
    EXPECT_NE(std::string(e.what()).find("bimodal"), std::string::npos) << e.what();
  }
}

}  // namespace
}  // namespace ct2dem::imaging
