#include "shape/sh_transform.h"

#include <gtest/gtest.h>

#include <cmath>
#include <numbers>
#include <random>

#include "core/error.h"
#include "core/sh_basis.h"

namespace ct2dem::shape {
namespace {

std::vector<double> RandomCoefficients(int degree, uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::normal_distribution<double> n(0, 1);
  std::vector<double> c(static_cast<size_t>(sh::CoefficientCount(degree)));
  for (double& v : c) v = n(rng);
  return c;
}

// Synthesis then analysis on the Gauss–Legendre grid is the identity for band-limited data:
// quadrature is exact for products of degree ≤ 2L with n_θ ≥ L+1, so only round-off (~1e-14
// at these degrees for O(1) coefficients) remains; 1e-10 is the bound.
TEST(ShTransform, RecoversRandomBandLimitedCoefficients) {
  for (int degree : {0, 1, 5, 20, 64}) {
    for (int extra : {0, 7}) {
      ShTransform t(degree, degree + 1 + extra);
      const auto c = RandomCoefficients(degree, 11 + degree);
      const auto back = t.Analyze(t.Synthesize(c));
      ASSERT_EQ(back.size(), c.size());
      double err = 0;
      for (size_t k = 0; k < c.size(); ++k) err = std::max(err, std::abs(back[k] - c[k]));
      EXPECT_LE(err, 1e-10) << "degree " << degree << " rings " << degree + 1 + extra;
    }
  }
}

// Synthesis agrees with core's pointwise evaluation (same convention: cos ↔ m>0, sin ↔ m<0).
TEST(ShTransform, SynthesisMatchesCoreBasis) {
  const int degree = 12;
  ShTransform t(degree, 15);
  const auto c = RandomCoefficients(degree, 5);
  const auto r = t.Synthesize(c);
  for (int i = 0; i < t.n_theta(); i += 3) {
    for (int j = 0; j < t.n_phi(); j += 5) {
      const double expect = sh::Evaluate(degree, c, t.theta(i), t.phi(j));
      EXPECT_NEAR(r[static_cast<size_t>(i * t.n_phi() + j)], expect,
                  1e-12 * (1 + std::abs(expect)));
    }
  }
}

// The transform of each sampled basis function Y_k is the unit vector e_k: orthonormality of
// the discrete basis at degree 150, through the FFT path. Round-off of the recurrences and of
// 302-point FFTs stays ~1e-13; bound 1e-10 as in the issue.
TEST(ShTransform, OrthonormalAtDegree150) {
  const int degree = 150;
  ShTransform t(degree);
  const int n = sh::CoefficientCount(degree);
  const std::vector<int> sample = {sh::Index(0, 0),    sh::Index(1, -1),    sh::Index(10, 3),
                                   sh::Index(75, -40), sh::Index(149, 149), sh::Index(150, -150),
                                   sh::Index(150, 0),  sh::Index(150, 1),   sh::Index(120, -119)};
  for (int k : sample) {
    std::vector<double> e(static_cast<size_t>(n), 0.0);
    e[static_cast<size_t>(k)] = 1.0;
    const auto back = t.Analyze(t.Synthesize(e));
    double err = 0;
    for (int q = 0; q < n; ++q) {
      err = std::max(err, std::abs(back[static_cast<size_t>(q)] - (q == k ? 1.0 : 0.0)));
    }
    EXPECT_LE(err, 1e-10) << "coefficient " << k;
  }
}

// Derivative fields match core's EvaluateWithGradient; second derivatives match central
// differences of the first (h = 1e-5: truncation ~h² r''' plus round-off 1e-16/h ≈ 1e-11).
TEST(ShTransform, DerivativeFields) {
  const int degree = 10;
  ShTransform t(degree, 24, true);
  const auto c = RandomCoefficients(degree, 9);
  const GridFields f = t.SynthesizeFields(c);
  const double h = 1e-5;
  for (int i = 1; i < t.n_theta(); i += 5) {
    for (int j = 0; j < t.n_phi(); j += 7) {
      const size_t k = static_cast<size_t>(i * t.n_phi() + j);
      const double th = t.theta(i), ph = t.phi(j);
      const auto g = sh::EvaluateWithGradient(degree, c, th, ph);
      EXPECT_NEAR(f.r[k], g.r, 1e-11);
      EXPECT_NEAR(f.r_t[k], g.dr_dtheta, 1e-10);
      EXPECT_NEAR(f.r_p[k], g.dr_dphi, 1e-10);
      const auto gp = sh::EvaluateWithGradient(degree, c, th + h, ph);
      const auto gm = sh::EvaluateWithGradient(degree, c, th - h, ph);
      const auto pp = sh::EvaluateWithGradient(degree, c, th, ph + h);
      const auto pm = sh::EvaluateWithGradient(degree, c, th, ph - h);
      EXPECT_NEAR(f.r_tt[k], (gp.dr_dtheta - gm.dr_dtheta) / (2 * h), 1e-5);
      EXPECT_NEAR(f.r_tp[k], (gp.dr_dphi - gm.dr_dphi) / (2 * h), 1e-5);
      EXPECT_NEAR(f.r_pp[k], (pp.dr_dphi - pm.dr_dphi) / (2 * h), 1e-5);
    }
  }
}

TEST(ShTransform, RejectsTooFewRings) {
  EXPECT_THROW(ShTransform(20, 10), InvalidArgument);
  EXPECT_THROW(ShTransform(-1), InvalidArgument);
}

// Least squares without regularisation recovers band-limited data exactly (to the conditioning
// of the normal equations, ~1e-10 for 2000 random points at L = 8).
TEST(LeastSquares, RecoversBandLimitedFromScatteredPoints) {
  const int degree = 8;
  const auto c = RandomCoefficients(degree, 3);
  std::mt19937_64 rng(4);
  std::uniform_real_distribution<double> u(0, 1);
  std::vector<double> th, ph, r;
  for (int k = 0; k < 2000; ++k) {
    th.push_back(std::acos(2 * u(rng) - 1));
    ph.push_back(2 * std::numbers::pi * u(rng));
    r.push_back(sh::Evaluate(degree, c, th.back(), ph.back()));
  }
  const auto back = FitLeastSquares(degree, th, ph, r, 0.0);
  for (size_t k = 0; k < c.size(); ++k) EXPECT_NEAR(back[k], c[k], 1e-9);
  // Regularisation damps high degrees (penalty 1e-5 · 72² ≈ 5 % at l = 8) and leaves the mean
  // radius nearly alone (it couples to the others only through the random sampling).
  const auto reg = FitLeastSquares(degree, th, ph, r, 1e-5);
  EXPECT_NEAR(reg[0], c[0], 0.05 * std::abs(c[0]));
  double hi = 0, hi_true = 0;
  for (int m = -degree; m <= degree; ++m) {
    hi += std::pow(reg[static_cast<size_t>(sh::Index(degree, m))], 2);
    hi_true += std::pow(c[static_cast<size_t>(sh::Index(degree, m))], 2);
  }
  EXPECT_LT(hi, 0.98 * hi_true);
  EXPECT_THROW(FitLeastSquares(degree, std::vector<double>(10, 1.0), std::vector<double>(10, 1.0),
                               std::vector<double>(10, 1.0), 0.0),
               InvalidArgument);
}

}  // namespace
}  // namespace ct2dem::shape
