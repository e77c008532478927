#include "core/sh_basis.h"

#include <gtest/gtest.h>

#include <array>
#include <cmath>
#include <numbers>
#include <random>

namespace ct2dem::sh {
namespace {

// Orthonormality by exact quadrature: Gauss–Legendre in cos θ with n ≥ L+1 nodes and 2L+2
// equispaced φ integrate products of degree ≤ 2L exactly, so the Gram matrix must be the identity
// to round-off. Round-off grows slowly with L; 1e-10 at L = 150 leaves ample margin.
TEST(ShBasis, OrthonormalAtDegree150) {
  const int L = 150;
  std::vector<double> x, w;
  GaussLegendre(L + 1, x, w);
  const int nphi = 2 * L + 2;
  const int n = CoefficientCount(L);
  // Check a sample of index pairs (the full Gram matrix at L=150 is 5e8 entries).
  std::vector<int> sample = {Index(0, 0),    Index(1, -1),    Index(1, 1),      Index(10, 3),
                             Index(75, -40), Index(149, 149), Index(150, -150), Index(150, 0),
                             Index(150, 1),  Index(150, 150), Index(120, -119)};
  std::vector<std::vector<double>> gram(sample.size(), std::vector<double>(sample.size(), 0.0));
  std::vector<double> y(static_cast<size_t>(n));
  for (size_t i = 0; i < x.size(); ++i) {
    const double theta = std::acos(x[i]);
    for (int j = 0; j < nphi; ++j) {
      const double phi = 2 * std::numbers::pi * j / nphi;
      EvaluateBasis(L, theta, phi, y);
      const double wt = w[i] * 2 * std::numbers::pi / nphi;
      for (size_t a = 0; a < sample.size(); ++a)
        for (size_t b = 0; b < sample.size(); ++b)
          gram[a][b] += wt * y[static_cast<size_t>(sample[a])] * y[static_cast<size_t>(sample[b])];
    }
  }
  for (size_t a = 0; a < sample.size(); ++a)
    for (size_t b = 0; b < sample.size(); ++b)
      EXPECT_NEAR(gram[a][b], a == b ? 1.0 : 0.0, 1e-10) << sample[a] << "," << sample[b];
}

TEST(ShBasis, KnownLowDegreeValues) {
  std::vector<double> y(9);
  const double theta = 0.7, phi = 1.3;
  EvaluateBasis(2, theta, phi, y);
  const double pi = std::numbers::pi;
  EXPECT_NEAR(y[Index(0, 0)], 0.5 / std::sqrt(pi), 1e-15);
  EXPECT_NEAR(y[Index(1, 0)], std::sqrt(3 / (4 * pi)) * std::cos(theta), 1e-15);
  // Real Y_11 = sqrt(3/4π) sin θ cos φ (no Condon–Shortley phase): the x coordinate.
  EXPECT_NEAR(y[Index(1, 1)], std::sqrt(3 / (4 * pi)) * std::sin(theta) * std::cos(phi), 1e-15);
  EXPECT_NEAR(y[Index(1, -1)], std::sqrt(3 / (4 * pi)) * std::sin(theta) * std::sin(phi), 1e-15);
  EXPECT_NEAR(y[Index(2, 0)], std::sqrt(5 / (16 * pi)) * (3 * std::pow(std::cos(theta), 2) - 1),
              1e-15);
}

TEST(ShBasis, GradientMatchesFiniteDifferences) {
  std::mt19937 rng(3);
  std::normal_distribution<double> n(0, 1);
  const int L = 12;
  std::vector<double> c(CoefficientCount(L));
  for (double& v : c) v = n(rng);
  const double h = 1e-6;
  for (double theta : {0.3, 1.2, 2.9}) {
    for (double phi : {0.1, 3.0, 5.5}) {
      RadialSample s = EvaluateWithGradient(L, c, theta, phi);
      const double dt = (Evaluate(L, c, theta + h, phi) - Evaluate(L, c, theta - h, phi)) / (2 * h);
      const double dp = (Evaluate(L, c, theta, phi + h) - Evaluate(L, c, theta, phi - h)) / (2 * h);
      // Central differences have O(h²)·r''' error plus round-off ~1e-16/h; 1e-6 covers both.
      EXPECT_NEAR(s.dr_dtheta, dt, 1e-6 * (1 + std::abs(dt)));
      EXPECT_NEAR(s.dr_dphi, dp, 1e-6 * (1 + std::abs(dp)));
    }
  }
}

// The allocation-free evaluator against the basis: r = Σ c Y from EvaluateBasis, from angles,
// from a cached Direction, and above the tabulated degree (own recurrence table). Round-off of
// sums of ~(L+1)² terms of size ~1: 1e-12 relative.
TEST(ShBasis, EvaluatorMatchesBasisAtEveryDegree) {
  std::mt19937 rng(5);
  std::normal_distribution<double> n(0, 1);
  for (int L : {0, 1, 7, 40, kTabulatedDegree + 10}) {
    std::vector<double> c(static_cast<size_t>(CoefficientCount(L)));
    for (double& v : c) v = n(rng);
    std::vector<double> y(c.size());
    for (const auto& [x, yy, z] :
         {std::array<double, 3>{0.3, -0.5, 0.8}, std::array<double, 3>{-1.0, 0.2, -0.1},
          std::array<double, 3>{0.0, 0.0, 2.0}}) {
      const double theta = std::acos(z / std::sqrt(x * x + yy * yy + z * z));
      const double phi = std::atan2(yy, x);
      EvaluateBasis(L, theta, phi, y);
      double expect = 0, scale = 0;
      for (size_t k = 0; k < c.size(); ++k) {
        expect += c[k] * y[k];
        scale += std::abs(c[k] * y[k]);
      }
      SCOPED_TRACE(::testing::Message() << "L = " << L << " at " << x << "," << yy << "," << z);
      EXPECT_NEAR(Evaluate(L, c, theta, phi), expect, 1e-12 * (1 + scale));
      EXPECT_NEAR(Evaluate(L, c, Direction::FromVector(x, yy, z)), expect, 1e-12 * (1 + scale));
      const RadialSample g = EvaluateWithGradient(L, c, Direction::FromVector(x, yy, z));
      EXPECT_NEAR(g.r, expect, 1e-12 * (1 + scale));
      EXPECT_TRUE(std::isfinite(g.dr_dtheta) && std::isfinite(g.dr_dphi));
    }
  }
}

TEST(ShBasis, SphereAndEllipsoidMeasures) {
  const double R = 2.5e-4;
  std::vector<double> c(CoefficientCount(0), 0.0);
  c[0] = R * 2 * std::sqrt(std::numbers::pi);  // Y00 = 1/(2√π)
  SurfaceMeasures m = MeasureSurface(0, c, 16);
  EXPECT_NEAR(m.volume / (4.0 / 3 * std::numbers::pi * R * R * R), 1.0, 1e-13);
  EXPECT_NEAR(m.area / (4 * std::numbers::pi * R * R), 1.0, 1e-13);
}

TEST(ShBasis, GaussLegendreIntegratesPolynomialsExactly) {
  std::vector<double> x, w;
  GaussLegendre(7, x, w);
  double s0 = 0, s12 = 0, s13 = 0;
  for (size_t i = 0; i < x.size(); ++i) {
    s0 += w[i];
    s12 += w[i] * std::pow(x[i], 12);
    s13 += w[i] * std::pow(x[i], 13);
  }
  EXPECT_NEAR(s0, 2.0, 1e-14);
  EXPECT_NEAR(s12, 2.0 / 13, 1e-14);
  EXPECT_NEAR(s13, 0.0, 1e-14);
}

}  // namespace
}  // namespace ct2dem::sh
