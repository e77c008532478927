// Numerical stress tests of the shape stage (issue 9), small enough for CI; bench/shape runs
// larger versions (`shape_bench OUT --stress`). Each case must either give a result within a
// stated error or stop with a clear NumericalError, and never produce a non-finite number.

#include <gtest/gtest.h>

#include <cmath>
#include <numbers>
#include <random>

#include "core/error.h"
#include "core/sh_basis.h"
#include "shape/grain_fit.h"
#include "shape/mesh.h"
#include "shape/sh_transform.h"
#include "tests/shape/shape_test_util.h"

namespace ct2dem::shape {
namespace {

constexpr double kVoxel = 1e-5;

double RmsDifference(const std::vector<double>& a, const std::vector<double>& b) {
  double e = 0;
  for (size_t k = 0; k < std::max(a.size(), b.size()); ++k) {
    const double d = (k < a.size() ? a[k] : 0.0) - (k < b.size() ? b[k] : 0.0);
    e += d * d;
  }
  return std::sqrt(e / (4 * std::numbers::pi));  // Parseval: RMS of the difference over S²
}

// White noise of σ on every sample of the Gauss–Legendre grid (n_θ = 1.5 (L+1), n_φ = 2 n_θ,
// N = 4.5 (L+1)² points) projects onto the (L+1)² basis functions with variance ≈ σ² 4π/N
// each, so the fitted surface's RMS error is ≈ σ sqrt((L+1)²/N) = σ/√4.5 ≈ 0.47 σ. Bound:
// 0.3–0.7 σ (the quadrature weights are not uniform, which raises it slightly). Least squares on
// the same samples must agree with the transform to 2 %.
TEST(ShapeStress, NoisyRadiiGiveThePredictedError) {
  std::mt19937_64 rng(17);
  for (int degree : {10, 30, 100}) {
    const auto truth = testing::RandomGrainCoefficients(degree, 1.0, 0.1, 3);
    FitOptions opt;
    const ShTransform t(degree, opt.RingsFor(degree));
    std::vector<double> r = t.Synthesize(truth);
    const double sigma = 0.01;
    std::normal_distribution<double> noise(0, sigma);
    for (double& v : r) v += noise(rng);
    const std::vector<double> c = t.Analyze(r);
    const double err = RmsDifference(c, truth);
    SCOPED_TRACE(::testing::Message() << "L = " << degree << ": error " << err / sigma << " σ");
    EXPECT_GT(err, 0.3 * sigma);
    EXPECT_LT(err, 0.7 * sigma);
    for (double v : c) ASSERT_TRUE(std::isfinite(v));
    if (degree <= 30) {
      std::vector<double> th, ph;
      for (int i = 0; i < t.n_theta(); ++i)
        for (int j = 0; j < t.n_phi(); ++j) {
          th.push_back(t.theta(i));
          ph.push_back(t.phi(j));
        }
      const auto cl = FitLeastSquares(degree, th, ph, r, 0.0);
      EXPECT_NEAR(RmsDifference(cl, truth) / err, 1.0, 0.02);
    }
  }
}

// Degree 100 surfaces with noisy high-degree content, from mild to wild: the descriptors and the
// mesh either come out finite and consistent (mesh volume within 1 % of the quadrature volume at
// mesh level 5, whose edges of ~0.05 rad resolve degree ≤ 20 features; the tail above carries
// < 0.2 % of the radius here) or FinishRecord stops with a NumericalError (r ≤ 0, a fold).
TEST(ShapeStress, Degree100SurfacesAreFiniteOrRefused) {
  int ok = 0, refused = 0;
  for (uint64_t seed = 1; seed <= 6; ++seed) {
    ShapeRecord rec;
    rec.id = static_cast<uint32_t>(seed);
    rec.degree = 100;
    const double amplitude = 0.05 * std::pow(4.0, static_cast<double>(seed - 1));  // 0.05 … 51
    rec.coefficients = testing::RandomGrainCoefficients(100, 1e-4, amplitude, seed);
    FitOptions opt;
    opt.mesh_level = 5;
    TransformCache cache;
    try {
      FinishRecord(rec, opt, cache);
      ++ok;
      EXPECT_GT(rec.volume, 0.0);
      EXPECT_GT(rec.sphericity, 0.0);
      EXPECT_LE(rec.sphericity, 1.0 + 1e-9);
      if (amplitude <= 0.2) {
        EXPECT_NEAR(MeshVolume(rec.mesh) / rec.volume, 1.0, 0.01) << "seed " << seed;
      }
    } catch (const NumericalError& e) {
      ++refused;
      EXPECT_NE(std::string(e.what()).find("grain " + std::to_string(seed)), std::string::npos)
          << e.what();
    }
  }
  EXPECT_GE(ok, 2);       // the mild ones fit
  EXPECT_GE(refused, 1);  // the wild ones (r through 0) are refused, not written
}

// A ball (radius 18 voxels) with an undercut slot of growing depth: from star-shaped, through
// a shallow pocket whose overhang hides less than a voxel from the centre, to a deep one. Each
// grain either fits with finite numbers, flagged non-star-shaped once the overhang is resolved,
// with the SH volume within 5 % of the voxels' (the outermost-crossing fallback fills only the
// slot, ≤ 3 % of the ball), or stops with a NumericalError naming it (a deep, narrow notch can
// ring the degree-20 surface through r ≤ 0). Never a silently star-shaped or non-finite fit.
TEST(ShapeStress, NearNonStarGrainsAreFlaggedOrRefused) {
  const std::array<uint64_t, 3> shape{44, 44, 44};
  int fitted = 0;
  for (int depth = 0; depth <= 4; ++depth) {
    std::vector<uint32_t> labels(shape[0] * shape[1] * shape[2], 0);
    const double tip = 17.0 - 3.0 * depth;  // slot from the +x surface down to x = tip
    for (uint64_t z = 0; z < shape[0]; ++z)
      for (uint64_t y = 0; y < shape[1]; ++y)
        for (uint64_t x = 0; x < shape[2]; ++x) {
          const double dx = x - 21.5, dy = y - 21.5, dz = z - 21.5;
          const bool ball = dx * dx + dy * dy + dz * dz <= 18 * 18;
          // Narrow at the mouth (|dy| < 2), wide at the bottom (|dy| < 5).
          const bool mouth = dx > tip + 3 && std::abs(dy) < 2 && std::abs(dz) < 8;
          const bool pocket = dx > tip && dx <= tip + 3 && std::abs(dy) < 5 && std::abs(dz) < 8;
          if (ball && !(depth > 0 && (mouth || pocket))) {
            labels[(z * shape[1] + y) * shape[2] + x] = 2;
          }
        }
    GrainBox box;
    box.id = 2;
    box.size = {44, 44, 44};
    box.labels = labels;
    box.voxel_size = {kVoxel, kVoxel, kVoxel};
    TransformCache cache;
    SCOPED_TRACE(::testing::Message() << "slot depth " << depth);
    try {
      const GrainFit f = FitGrain(box, FitOptions{}, cache);
      ++fitted;
      RequireFinite(f.record);
      // Depth 1's overhang is under a voxel and smoothed away (measured: star-shaped, 0 rays
      // with several crossings): either flag is right there.
      if (depth == 0) {
        EXPECT_TRUE(f.record.star_shaped);
      }
      if (depth >= 2) {
        EXPECT_FALSE(f.record.star_shaped) << f.info.multi_crossing_rays;
      }
      EXPECT_LT(std::abs(f.info.volume_vs_voxels), 0.05);
    } catch (const NumericalError& e) {
      EXPECT_GE(depth, 2) << e.what();  // the ball and the shallow slot must fit
      EXPECT_NE(std::string(e.what()).find("grain 2"), std::string::npos) << e.what();
    }
  }
  EXPECT_GE(fitted, 2);
}

TEST(ShapeStress, NonFiniteRecordIsRefusedNamingGrainAndField) {
  ShapeRecord r;
  r.id = 42;
  r.coefficients = {1.0};
  RequireFinite(r);  // all zero / finite: fine
  r.sphericity = NAN;
  try {
    RequireFinite(r);
    FAIL() << "NaN sphericity accepted";
  } catch (const NumericalError& e) {
    const std::string m = e.what();
    EXPECT_NE(m.find("grain 42"), std::string::npos) << m;
    EXPECT_NE(m.find("sphericity"), std::string::npos) << m;
  }
  r.sphericity = 0.9;
  r.mesh.vertices = {{0, 0, 0}, {0, INFINITY, 0}};
  EXPECT_THROW(RequireFinite(r), NumericalError);
}

}  // namespace
}  // namespace ct2dem::shape
