#include "imaging/passes.h"

#include <gtest/gtest.h>
#include <omp.h>

#include <cmath>
#include <limits>
#include <random>
#include <set>

#include "core/error.h"
#include "imaging/segment.h"
#include "tests/imaging/synthetic.h"

namespace ct2dem::imaging {
namespace {

using testing::Ball;

Grid MakeGrid(uint64_t nx, uint64_t ny, uint64_t nz, std::array<double, 3> spacing = {1, 1, 1}) {
  Grid g;
  g.shape = {nz, ny, nx};
  g.spacing = spacing;
  return g;
}

// Distance transform against brute force (min over every background voxel) on random
// anisotropic volumes. Both compute sqrt of the same sums of squares; the separable passes store
// squared distances in float, so the tolerance is float rounding (relative 1e-6, a few ulps).
TEST(DistanceTransform, MatchesBruteForceOnRandomAnisotropicVolumes) {
  std::mt19937_64 rng(7);
  for (int trial = 0; trial < 4; ++trial) {
    const Grid g = MakeGrid(13 + trial, 9, 7 + 2 * trial, {1.0, 1.7 + 0.3 * trial, 0.6});
    std::bernoulli_distribution solid(trial == 3 ? 0.97 : 0.7);
    std::vector<uint32_t> labels(g.size());
    for (uint32_t& l : labels) l = solid(rng) ? kSolid : 0;
    labels[5] = 0;  // at least one background voxel
    const std::vector<float> d = DistanceTransform(labels, g);
    for (uint64_t z = 0; z < g.nz(); ++z) {
      for (uint64_t y = 0; y < g.ny(); ++y) {
        for (uint64_t x = 0; x < g.nx(); ++x) {
          double best = std::numeric_limits<double>::infinity();
          for (uint64_t k = 0; k < g.size(); ++k) {
            if (labels[k] != 0) continue;
            const double bx = static_cast<double>(k % g.nx()) - x;
            const double by = static_cast<double>((k / g.nx()) % g.ny()) - y;
            const double bz = static_cast<double>(k / (g.nx() * g.ny())) - z;
            best = std::min(best, bx * bx * g.spacing[0] * g.spacing[0] +
                                      by * by * g.spacing[1] * g.spacing[1] +
                                      bz * bz * g.spacing[2] * g.spacing[2]);
          }
          const float got = d[g.Index(x, y, z)];
          ASSERT_NEAR(got, std::sqrt(best), 1e-6 * std::sqrt(best) + 1e-7)
              << "trial " << trial << " at " << x << "," << y << "," << z;
        }
      }
    }
  }
}

TEST(DistanceTransform, NoBackgroundGivesInfinity) {
  const Grid g = MakeGrid(4, 3, 2);
  std::vector<uint32_t> labels(g.size(), kSolid);
  const std::vector<float> d = DistanceTransform(labels, g);
  for (float v : d) EXPECT_TRUE(std::isinf(v));
}

// Two equal normal modes at bins 50 and 200 with the same spread: by symmetry the optimal
// split is the midpoint 125; discretisation allows one bin either way.
TEST(Otsu, SplitsASymmetricBimodalHistogramInTheMiddle) {
  std::vector<uint64_t> hist(256, 0);
  for (int i = 0; i < 256; ++i) {
    hist[i] = static_cast<uint64_t>(1e6 * (std::exp(-0.5 * std::pow((i - 50) / 12.0, 2)) +
                                           std::exp(-0.5 * std::pow((i - 200) / 12.0, 2))));
  }
  const int t = OtsuBin(hist);
  EXPECT_GE(t, 124);
  EXPECT_LE(t, 126);
  EXPECT_EQ(OtsuBin(std::vector<uint64_t>{0, 5, 0}), -1);
}

// A 3:1 mix of two well separated modes: the threshold still falls in the gap between them.
TEST(Otsu, VolumeThresholdFallsBetweenTheModes) {
  const Grid g = MakeGrid(40, 40, 10);
  std::vector<float> v(g.size());
  std::mt19937_64 rng(3);
  std::normal_distribution<float> a(60.0f, 5.0f), b(190.0f, 5.0f);
  for (size_t i = 0; i < v.size(); ++i) v[i] = (i % 4 == 0) ? b(rng) : a(rng);
  const float t = OtsuThreshold(v, g, {});
  EXPECT_GT(t, 85.0f);
  EXPECT_LT(t, 165.0f);
  std::vector<float> uniform(g.size(), 3.0f);
  EXPECT_THROW(OtsuThreshold(uniform, g, {}), InvalidArgument);
}

TEST(Gaussian, PreservesConstantsAndMatchesDirectConvolution) {
  const Grid g = MakeGrid(9, 8, 7, {1.0, 1.0, 2.0});
  std::vector<uint8_t> in(g.size(), 0);
  in[g.Index(4, 4, 3)] = 200;
  const std::vector<float> out = GaussianFilter(std::span<const uint8_t>(in), g, 1.0);
  // Mass is conserved away from the faces (kernel radius 3 fits inside in x and y; in z the
  // sigma is 0.5 voxel, radius 2, which also fits).
  double sum = 0;
  for (float v : out) sum += v;
  EXPECT_NEAR(sum, 200.0, 1e-3);
  // Separable product of normalised 1-D kernels.
  auto k1 = [](int d, double s) {
    double norm = 0;
    const int r = std::max(1, static_cast<int>(std::ceil(3 * s)));
    for (int i = -r; i <= r; ++i) norm += std::exp(-0.5 * i * i / (s * s));
    return std::abs(d) > r ? 0.0 : std::exp(-0.5 * d * d / (s * s)) / norm;
  };
  EXPECT_NEAR(out[g.Index(5, 3, 4)], 200.0 * k1(1, 1.0) * k1(-1, 1.0) * k1(1, 0.5), 1e-4);
  std::vector<uint16_t> flat(g.size(), 1234);
  for (float v : GaussianFilter(std::span<const uint16_t>(flat), g, 2.0))
    EXPECT_NEAR(v, 1234, 1e-2);
}

TEST(Median, RemovesAnImpulse) {
  const Grid g = MakeGrid(5, 5, 5);
  std::vector<uint8_t> in(g.size(), 10);
  in[g.Index(2, 2, 2)] = 255;
  const std::vector<float> out = MedianFilter3(std::span<const uint8_t>(in), g);
  for (float v : out) EXPECT_EQ(v, 10.0f);
}

TEST(FillHoles, FillsAnEnclosedCavityButNotAnOpenPore) {
  const Grid g = MakeGrid(12, 12, 12);
  std::vector<uint32_t> labels(g.size(), 0);
  // A solid cube 2..9 with a 2³ cavity at 4..5 and a tunnel at y = 7 open to x = 0.
  for (uint64_t z = 2; z <= 9; ++z) {
    for (uint64_t y = 2; y <= 9; ++y) {
      for (uint64_t x = 2; x <= 9; ++x) labels[g.Index(x, y, z)] = kSolid;
    }
  }
  for (uint64_t z = 4; z <= 5; ++z) {
    for (uint64_t y = 4; y <= 5; ++y) {
      for (uint64_t x = 4; x <= 5; ++x) labels[g.Index(x, y, z)] = 0;
    }
  }
  for (uint64_t x = 2; x <= 6; ++x) labels[g.Index(x, 7, 7)] = 0;
  EXPECT_EQ(FillHoles(labels, g, 6), 8u);
  EXPECT_EQ(labels[g.Index(4, 4, 4)], kSolid);
  EXPECT_EQ(labels[g.Index(6, 7, 7)], 0u);
}

TEST(RemoveSpecks, RemovesOnlyComponentsUnderTheSize) {
  const Grid g = MakeGrid(20, 10, 10);
  std::vector<uint32_t> labels(g.size(), 0);
  labels[g.Index(1, 1, 1)] = kSolid;                                    // 1 voxel
  for (uint64_t x = 5; x < 10; ++x) labels[g.Index(x, 5, 5)] = kSolid;  // 5 voxels
  for (uint64_t z = 2; z < 8; ++z) {
    for (uint64_t y = 2; y < 7; ++y) labels[g.Index(15, y, z)] = kSolid;  // 30 voxels
  }
  EXPECT_EQ(RemoveSpecks(labels, g, 10, 6), 2u);
  EXPECT_EQ(labels[g.Index(1, 1, 1)], 0u);
  EXPECT_EQ(labels[g.Index(7, 5, 5)], 0u);
  EXPECT_EQ(labels[g.Index(15, 4, 4)], kSolid);
  // Diagonal neighbours join under 26-connectivity only.
  std::vector<uint32_t> diag(g.size(), 0);
  for (uint64_t k = 0; k < 8; ++k) diag[g.Index(k + 1, k + 1, k + 1)] = kSolid;
  std::vector<uint32_t> diag26 = diag;
  EXPECT_EQ(RemoveSpecks(diag, g, 4, 6), 8u);
  EXPECT_EQ(RemoveSpecks(diag26, g, 4, 26), 0u);
}

std::vector<uint32_t> SolidOf(const std::vector<uint32_t>& truth) {
  std::vector<uint32_t> labels(truth.size());
  for (size_t i = 0; i < truth.size(); ++i) labels[i] = truth[i] ? kSolid : 0;
  return labels;
}

// Two balls of radius 8 overlapping by 2 voxels: the neck radius is sqrt(8² − 7²) ≈ 3.9, so the
// dynamic of the lower peak is ≈ 4 voxels; h = 2 keeps both, h = 6 merges them.
TEST(Watershed, SeparatesTwoTouchingSpheresAndMergesThemForLargeH) {
  const Grid g = MakeGrid(40, 24, 24);
  const std::vector<Ball> balls{{12, 12, 12, 8, 8, 8}, {26, 12, 12, 8, 8, 8}};
  const std::vector<uint32_t> truth = testing::TruthLabels(g, balls);
  for (int connectivity : {6, 26}) {
    std::vector<uint32_t> labels = SolidOf(truth);
    const std::vector<float> d = DistanceTransform(labels, g);
    std::vector<uint32_t> flood = labels;
    EXPECT_EQ(Watershed(flood, d, g, 2.0, connectivity).markers, 2u);
    const WatershedStats stats = WatershedAscent(labels, d, g, 2.0, connectivity);
    EXPECT_EQ(stats.markers, 2u);
    for (uint32_t k = 1; k <= 2; ++k) {
      const uint32_t found = testing::BestMatch(truth, k, labels);
      EXPECT_GT(testing::IoU(truth, k, labels, found), 0.9) << "ball " << k;
    }
    EXPECT_NE(testing::BestMatch(truth, 1, labels), testing::BestMatch(truth, 2, labels));
    std::vector<uint32_t> merged = SolidOf(truth);
    EXPECT_EQ(WatershedAscent(merged, d, g, 6.0, connectivity).markers, 1u);
  }
}

// A flat plateau (a box of solid whose distance map has a ridge of equal values) gives one
// maximum, not one per voxel.
TEST(Watershed, APlateauIsOneMaximum) {
  const Grid g = MakeGrid(30, 9, 9);
  std::vector<uint32_t> labels(g.size(), 0);
  for (uint64_t z = 1; z < 8; ++z) {
    for (uint64_t y = 1; y < 8; ++y) {
      for (uint64_t x = 1; x < 29; ++x) labels[g.Index(x, y, z)] = kSolid;
    }
  }
  const std::vector<float> d = DistanceTransform(labels, g);
  std::vector<uint32_t> flood = labels;
  EXPECT_EQ(Watershed(flood, d, g, 0.0, 6).maxima, 1u);
  const WatershedStats stats = WatershedAscent(labels, d, g, 0.0, 6);
  EXPECT_EQ(stats.maxima, 1u);
  EXPECT_EQ(stats.markers, 1u);
  for (size_t i = 0; i < labels.size(); ++i) EXPECT_LE(labels[i], 1u);
}

// Both watershed implementations apply the same h-maxima criterion, so they keep the same
// markers; their basin boundaries differ only where flooding order and steepest ascent disagree
// (a thin layer of voxels), hence the IoU bound.
TEST(Watershed, AscentAndFloodingAgree) {
  const Grid g = MakeGrid(48, 48, 40);
  std::vector<Ball> balls;
  std::mt19937_64 rng(9);
  std::uniform_real_distribution<double> u(-1.5, 1.5);
  for (int k = 0; k < 18; ++k) {
    balls.push_back({(k % 3 + 0.5) * 16 + u(rng), ((k / 3) % 3 + 0.5) * 16 + u(rng),
                     (k / 9 + 0.5) * 16 + 4 + u(rng), 8.5 + u(rng), 8.5, 8.5 - u(rng)});
  }
  const std::vector<uint32_t> truth = testing::TruthLabels(g, balls);
  for (int connectivity : {6, 26}) {
    for (double h : {0.5, 2.0}) {
      std::vector<uint32_t> flood = SolidOf(truth), ascent = SolidOf(truth);
      const std::vector<float> d = DistanceTransform(flood, g);
      const WatershedStats a = Watershed(flood, d, g, h, connectivity);
      const WatershedStats b = WatershedAscent(ascent, d, g, h, connectivity);
      EXPECT_EQ(a.maxima, b.maxima);
      ASSERT_EQ(a.markers, b.markers) << "connectivity " << connectivity << " h " << h;
      for (uint32_t k = 1; k <= a.markers; ++k) {
        const uint32_t m = testing::BestMatch(flood, k, ascent);
        EXPECT_GT(testing::IoU(flood, k, ascent, m), 0.9) << "basin " << k;
      }
    }
  }
}

TEST(MergeOverSegmented, MergesHalvesButNotTouchingBalls) {
  const Grid g = MakeGrid(40, 24, 24);
  const std::vector<Ball> balls{{12, 12, 12, 8, 8, 8}, {27, 12, 12, 8, 8, 8}};
  std::vector<uint32_t> labels = testing::TruthLabels(g, balls);
  // Split ball 1 into two halves (labels 1 and 3) along x = 12.
  for (uint64_t z = 0; z < g.nz(); ++z) {
    for (uint64_t y = 0; y < g.ny(); ++y) {
      for (uint64_t x = 12; x < 20; ++x) {
        uint32_t& l = labels[g.Index(x, y, z)];
        if (l == 1) l = 3;
      }
    }
  }
  // Half-ball: contact = π r² ≈ 201, surface ≈ 3π r² ≈ 603, ratio ≈ 1/3; the balls touch over a
  // few voxel faces (ratio ≈ 0.01).
  EXPECT_EQ(MergeOverSegmented(labels, g, 0.2), 1u);
  std::set<uint32_t> left;
  for (uint32_t l : labels) left.insert(l);
  EXPECT_EQ(left, (std::set<uint32_t>{0, 1, 2}));
}

TEST(DropSmallAndRelabel, DropsAndNumbersInRasterOrder) {
  const Grid g = MakeGrid(6, 1, 1);
  std::vector<uint32_t> labels{7, 7, 0, 9, 4, 4};
  const auto [kept, dropped] = DropSmallAndRelabel(labels, g, 2);
  EXPECT_EQ(kept, 2u);
  EXPECT_EQ(dropped, 1u);
  EXPECT_EQ(labels, (std::vector<uint32_t>{1, 1, 0, 0, 2, 2}));
}

TEST(GrainStats, BoundingBoxCentroidAndBorder) {
  const Grid g = MakeGrid(10, 10, 10);
  std::vector<uint32_t> labels(g.size(), 0);
  labels[g.Index(4, 5, 6)] = 1;
  labels[g.Index(6, 5, 6)] = 1;
  labels[g.Index(0, 3, 3)] = 2;
  const std::vector<GrainStats> s = ComputeGrainStats(labels, g, 2, {});
  EXPECT_EQ(s[0].voxel_count, 2);
  EXPECT_EQ(s[0].bbox_min, (std::array<int64_t, 3>{4, 5, 6}));
  EXPECT_EQ(s[0].bbox_max, (std::array<int64_t, 3>{6, 5, 6}));
  EXPECT_DOUBLE_EQ(s[0].centroid[0], 5.0);
  EXPECT_FALSE(s[0].touches_border);
  EXPECT_TRUE(s[1].touches_border);
  // Inside a field of view of radius 3 around (5, 5) the first grain reaches r = 1 only; a
  // circle of radius 2 puts it within 1.5 voxels of the edge.
  EXPECT_FALSE(ComputeGrainStats(labels, g, 2, {5, 5, 3.0})[0].touches_border);
  EXPECT_TRUE(ComputeGrainStats(labels, g, 2, {5, 5, 2.0})[0].touches_border);
}

InputVolume BallsInput(uint64_t n, double noise, uint64_t seed, std::vector<uint32_t>* truth) {
  Grid g = MakeGrid(n, n, n);
  std::vector<Ball> balls;
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  // A jittered 3×3×3 lattice of touching balls.
  const double step = n / 3.0;
  for (int k = 0; k < 27; ++k) {
    const double r = 0.5 * step + 0.5;
    balls.push_back({(k % 3 + 0.5) * step + u(rng), ((k / 3) % 3 + 0.5) * step + u(rng),
                     (k / 9 + 0.5) * step + u(rng), r, r, r});
  }
  if (truth) *truth = testing::TruthLabels(g, balls);
  InputVolume in;
  in.shape = g.shape;
  in.u8 = testing::GreyVolume(g, balls, noise, seed);
  return in;
}

// The whole pipeline gives byte-identical labels for 1 and 2 threads.
TEST(Segment, SameLabelsForAnyThreadCount) {
  SegmentOptions o;
  // This small ring-free lattice of balls (42³) measures a ring strength of 0.171: rotationally
  // ordered structure in a small field, which the detector cannot tell from rings, and from
  // 0.115 --rings off stops (imaging/rings.h). The test is about threads, not rings.
  o.allow_rings = true;
  std::vector<std::vector<uint32_t>> results;
  const int saved = omp_get_max_threads();
  for (int threads : {1, 2, 3}) {
    omp_set_num_threads(threads);
    results.push_back(Segment(BallsInput(42, 20.0, 11, nullptr), o, ProgressMode::kNone).labels);
  }
  omp_set_num_threads(saved);
  EXPECT_EQ(results[0], results[1]);
  EXPECT_EQ(results[0], results[2]);
}

// 27 touching balls of radius ≈ 9.5 voxels in noise (SNR = 130/20 = 6.5): each ball matched at
// IoU ≥ 0.8 (the boundary voxels lost to the contact planes and partial volume are ≈ 10 %).
TEST(Segment, FindsTouchingBallsInNoise) {
  std::vector<uint32_t> truth;
  SegmentOptions o;
  const SegmentResult r = Segment(BallsInput(54, 20.0, 5, &truth), o, ProgressMode::kNone);
  EXPECT_EQ(r.grains.size(), 27u);
  int matched = 0;
  for (uint32_t k = 1; k <= 27; ++k) {
    const uint32_t f = testing::BestMatch(truth, k, r.labels);
    if (f && testing::IoU(truth, k, r.labels, f) >= 0.8) ++matched;
  }
  EXPECT_EQ(matched, 27);
  EXPECT_FALSE(r.binary_input);
  EXPECT_GT(r.threshold, 60.0f);
  EXPECT_LT(r.threshold, 190.0f);
}

}  // namespace
}  // namespace ct2dem::imaging
