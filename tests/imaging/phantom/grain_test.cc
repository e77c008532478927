#include "imaging/phantom/internal/grain.h"

#include <gtest/gtest.h>

#include <cmath>
#include <numbers>

#include "core/sh_basis.h"

namespace ct2dem::phantom::internal {
namespace {

Vec3 RandomDirection(Rng& rng) {
  const double z = rng.Uniform(-1, 1), phi = rng.Uniform(0, 2 * std::numbers::pi);
  const double s = std::sqrt(1 - z * z);
  return {s * std::cos(phi), s * std::sin(phi), z};
}

TEST(ShEvaluator, AgreesWithCoreBasis) {
  // The fast evaluator must be the same function as core/sh_basis.h (the file convention);
  // both are double recurrences, so they agree to round-off (1e-12 of the coefficient scale).
  Rng rng(7);
  for (int degree : {0, 1, 5, 20, 33}) {
    std::vector<double> c(static_cast<size_t>(sh::CoefficientCount(degree)));
    for (double& v : c) v = rng.Normal();
    const ShEvaluator eval(degree);
    for (int k = 0; k < 50; ++k) {
      const Vec3 u = RandomDirection(rng);
      const double theta = std::acos(u[2]), phi = std::atan2(u[1], u[0]);
      EXPECT_NEAR(eval.Eval(c.data(), u[0], u[1], u[2]), sh::Evaluate(degree, c, theta, phi),
                  1e-11 * (degree + 1) * (degree + 1));
      const std::vector<double> packed = eval.Pack(c);
      EXPECT_NEAR(eval.EvalPacked(packed.data(), u[0], u[1], u[2]),
                  eval.Eval(c.data(), u[0], u[1], u[2]), 1e-12 * (degree + 1) * (degree + 1));
    }
    // The poles (sin θ = 0) are handled without dividing by zero.
    EXPECT_NEAR(eval.Eval(c.data(), 0, 0, 1), sh::Evaluate(degree, c, 0.0, 0.0), 1e-10);
  }
}

TEST(FitSh, TruthSurfaceMatchesAnalyticShapeToTheFitError) {
  // The truth is the degree-20 projection of ellipsoid × (1 + ε P). The ellipsoid's SH series
  // converges geometrically (ratio ~ (a − c)/(a + c) per degree pair), and P has degree ≤ 10, so
  // the truncation error at L = 20 of the default shapes is ~1e-3 of the radius: we require
  // 5e-3 (and the error the phantom reports must bound what we sample here).
  Rng rng(11);
  for (int grain = 0; grain < 5; ++grain) {
    const AnalyticShape shape = DrawShape(20.0, 0.8, 0.8, 0.04, 10, rng);
    const std::vector<double> c = FitSh(shape, 20);
    const double reported = FitError(shape, c, 20, 2000);
    const ShEvaluator eval(20), pert(10);
    double worst = 0;
    for (int k = 0; k < 3000; ++k) {
      const Vec3 u = RandomDirection(rng);
      worst =
          std::max(worst, std::abs(eval.Eval(c.data(), u[0], u[1], u[2]) - shape.Radius(pert, u)));
    }
    EXPECT_LT(worst, 5e-3 * 10.0) << "grain " << grain;
    // Fibonacci sampling of 2000 points finds the worst error to within a small factor.
    EXPECT_LT(worst, 2.0 * reported + 1e-9) << "grain " << grain;
  }
  // A pure sphere (no perturbation) is exactly c_00 = r √(4π).
  Rng rng2(3);
  const AnalyticShape sphere = DrawShape(10.0, 1.0, 1.0, 0.0, 10, rng2);
  if (sphere.semi_axes[0] == sphere.semi_axes[2]) {
    const std::vector<double> c = FitSh(sphere, 12);
    EXPECT_NEAR(c[0], sphere.semi_axes[0] * std::sqrt(4 * std::numbers::pi), 1e-10);
    for (size_t k = 1; k < c.size(); ++k) EXPECT_NEAR(c[k], 0.0, 1e-10);
  }
}

TEST(FitSh, VolumeOfEllipsoidFitConvergesToAnalytic) {
  // Without perturbation the truth volume tends to 4/3 π a b c as L grows (the SH series of an
  // ellipsoid's radial function converges geometrically); at L = 20 the relative volume error of
  // these mildly elongated ellipsoids is below 1e-4.
  Rng rng(5);
  const AnalyticShape e = DrawShape(20.0, 0.8, 0.8, 0.0, 0, rng);
  const std::vector<double> c = FitSh(e, 20);
  const double v = sh::MeasureSurface(20, c).volume;
  const double exact =
      4.0 / 3.0 * std::numbers::pi * e.semi_axes[0] * e.semi_axes[1] * e.semi_axes[2];
  EXPECT_NEAR(v / exact, 1.0, 1e-4);
  // The volume centroid of a centred ellipsoid is its centre.
  const Vec3 centroid = VolumeCentroid(ShEvaluator(20), c);
  for (double x : centroid) EXPECT_NEAR(x, 0.0, 1e-9 * 10);
}

TEST(RadialTable, InterpolationStaysWithinItsTolerance) {
  // The rasteriser and the non-overlap check trust `tolerance()` as a bound on the table error:
  // sample many random directions and require it.
  Rng rng(13);
  const ShEvaluator eval(20);
  for (int grain = 0; grain < 4; ++grain) {
    const AnalyticShape shape = DrawShape(30.0, 0.7, 0.7, 0.06, 10, rng);
    const std::vector<double> c = FitSh(shape, 20);
    const Mat3 rot = RandomRotation(rng);
    RadialTable table;
    table.Build(eval, c, rot, 49);
    Grain g;
    g.coefficients = c;
    g.packed = eval.Pack(c);
    g.rotation = rot;
    double worst = 0;
    for (int k = 0; k < 20000; ++k) {
      const Vec3 u = RandomDirection(rng);
      const double exact = g.ExactRadius(eval, u);
      worst = std::max(worst, std::abs(table.Lookup(u[0], u[1], u[2]) - exact));
      EXPECT_LE(exact, table.max_radius());
      EXPECT_GE(exact, table.min_radius());
    }
    EXPECT_LE(worst, table.tolerance()) << "grain " << grain;
    // And the tolerance is a useful one: well below a voxel for a 30-voxel grain.
    EXPECT_LT(table.tolerance(), 0.1);
  }
}

TEST(RandomRotation, IsOrthonormalAndUniform) {
  // Uniform rotations map +z to a uniform direction: the mean of the image of e_z over n draws
  // is ~N(0, 1/(3n)) per component; 5 sigma with n = 4000 is 0.046.
  Rng rng(17);
  Vec3 mean{};
  const int n = 4000;
  for (int k = 0; k < n; ++k) {
    const Mat3 r = RandomRotation(rng);
    for (int i = 0; i < 3; ++i) {
      for (int j = 0; j < 3; ++j) {
        double dot = 0;
        for (int m = 0; m < 3; ++m) dot += r[3 * i + m] * r[3 * j + m];
        EXPECT_NEAR(dot, i == j ? 1.0 : 0.0, 1e-12);
      }
    }
    const double det = r[0] * (r[4] * r[8] - r[5] * r[7]) - r[1] * (r[3] * r[8] - r[5] * r[6]) +
                       r[2] * (r[3] * r[7] - r[4] * r[6]);
    EXPECT_NEAR(det, 1.0, 1e-12);
    for (int i = 0; i < 3; ++i) mean[i] += r[3 * i + 2] / n;
  }
  for (double m : mean) EXPECT_LT(std::abs(m), 0.046);
}

TEST(Rng, NormalHasUnitMomentsAndIsReproducible) {
  // Box–Muller: mean 0, variance 1; with n = 100000 the sample mean has sigma 0.0032 and the
  // variance sigma 0.0045 (5 sigma bounds below).
  Rng a(99), b(99);
  double sum = 0, sum2 = 0;
  const int n = 100000;
  for (int k = 0; k < n; ++k) {
    const double x = a.Normal();
    ASSERT_EQ(x, b.Normal());
    sum += x;
    sum2 += x * x;
  }
  EXPECT_NEAR(sum / n, 0.0, 0.016);
  EXPECT_NEAR(sum2 / n, 1.0, 0.023);
  EXPECT_NE(StreamSeed(1, Stream::kShape, 0), StreamSeed(1, Stream::kShape, 1));
  EXPECT_NE(StreamSeed(1, Stream::kShape, 0), StreamSeed(2, Stream::kShape, 0));
}

}  // namespace
}  // namespace ct2dem::phantom::internal
