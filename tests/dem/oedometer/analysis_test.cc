#include "dem/oedometer/analysis.h"

#include <gtest/gtest.h>

#include <cmath>
#include <numbers>
#include <random>
#include <vector>

#include "core/error.h"

namespace ct2dem::oedometer {
namespace {

constexpr double kPi = std::numbers::pi;

double Uniform(std::mt19937_64& rng) { return (static_cast<double>(rng() >> 11) + 0.5) * 0x1p-53; }

// ---------------------------------------------------------------------------------------------
// Void ratio of lattices

TEST(VoidRatioTest, SimpleCubicLatticeInABox) {
  // n³ spheres of radius r on a simple cubic lattice fill a box of side 2rn: φ = π/6 exactly,
  // so e = 6/π − 1. The only error is rounding (1e-12 relative).
  const int n = 6;
  const double r = 1e-4;
  std::vector<double> z, radii;
  for (int i = 0; i < n; ++i)
    for (int j = 0; j < n; ++j)
      for (int k = 0; k < n; ++k) {
        z.push_back(r * (2 * k + 1));
        radii.push_back(r);
      }
  const double side = 2 * r * n;
  EXPECT_NEAR(VoidRatio(side * side * side, BallsVolume(radii)), 6 / kPi - 1, 1e-12);
  // A measurement layer of two lattice periods at an arbitrary offset cuts spheres into
  // segments; the segments of one period always add up to one sphere per column, so φ = π/6.
  const double z0 = 1.37 * r, z1 = z0 + 4 * r;
  EXPECT_NEAR(VoidRatio(side * side * (z1 - z0), BallsSlabVolume(z, radii, z0, z1)), 6 / kPi - 1,
              1e-12);
}

TEST(VoidRatioTest, FaceCentredCubicLatticeLayer) {
  // FCC: 4 spheres of radius a/(2√2) per cubic cell of side a, φ = π/(3√2), e = 3√2/π − 1 =
  // 0.350474... The lattice is periodic in x and y (each sphere counted once); a layer of two
  // cells in z at an arbitrary offset is measured by the segment volumes (rounding only).
  const int n = 4;
  const double a = 1e-3, r = a / (2 * std::sqrt(2.0));
  const double basis[4][3] = {{0, 0, 0}, {0.5, 0.5, 0}, {0.5, 0, 0.5}, {0, 0.5, 0.5}};
  std::vector<double> z, radii;
  for (int i = 0; i < n; ++i)
    for (int j = 0; j < n; ++j)
      for (int k = 0; k < n; ++k)
        for (const auto& b : basis) {
          z.push_back(a * (k + b[2]));
          radii.push_back(r);
        }
  const double expected = 3 * std::sqrt(2.0) / kPi - 1;
  EXPECT_NEAR(expected, 0.350474, 1e-6);
  const double z0 = 0.731 * a, z1 = z0 + 2 * a;
  const double side = n * a;
  EXPECT_NEAR(VoidRatio(side * side * (z1 - z0), BallsSlabVolume(z, radii, z0, z1)), expected,
              1e-12);
}

TEST(VoidRatioTest, SphereSlabVolumeIsExact) {
  const double r = 2.0;
  EXPECT_NEAR(SphereSlabVolume(0, r, -5, 5), SphereVolume(r), 1e-12);
  EXPECT_NEAR(SphereSlabVolume(0, r, 0, 5), SphereVolume(r) / 2, 1e-12);
  // A cap of height h has volume π h² (3r − h) / 3.
  const double h = 0.7;
  EXPECT_NEAR(SphereSlabVolume(0, r, r - h, 9), kPi * h * h * (3 * r - h) / 3, 1e-12);
  EXPECT_EQ(SphereSlabVolume(0, r, 3, 4), 0);
}

TEST(VoidRatioTest, RejectsImpossibleVolumes) {
  EXPECT_THROW(VoidRatio(1, 0), InvalidArgument);
  EXPECT_THROW(VoidRatio(1, 2), InvalidArgument);
  EXPECT_DOUBLE_EQ(VoidRatio(3, 2), 0.5);
}

// ---------------------------------------------------------------------------------------------
// Gradings and breakage

TEST(GradingTest, FromParticlesIsMassWeightedStep) {
  const std::vector<double> d{2e-3, 1e-3, 1e-3, 4e-3}, m{2, 1, 1, 4};
  const Grading g = GradingFromParticles(d, m);
  EXPECT_NO_THROW(g.Validate());
  EXPECT_DOUBLE_EQ(g.PassingAt(0.5e-3), 0);
  EXPECT_DOUBLE_EQ(g.PassingAt(1e-3), 0.25);
  EXPECT_DOUBLE_EQ(g.PassingAt(1.5e-3), 0.25);
  EXPECT_DOUBLE_EQ(g.PassingAt(2e-3), 0.5);
  EXPECT_DOUBLE_EQ(g.PassingAt(5e-3), 1);
  EXPECT_DOUBLE_EQ(g.SizeAt(0.5), 2e-3);
  EXPECT_THROW(GradingFromParticles(std::vector<double>{}, std::vector<double>{}), InvalidArgument);
  EXPECT_THROW(GradingFromParticles(std::vector<double>{1e-3}, std::vector<double>{0}),
               InvalidArgument);
}

TEST(GradingTest, SingleBallFractionCountsFragmentsOfOneBall) {
  // Fragments {0: balls 0, 1}, {1: ball 2}, {2: balls 3, 4, 5}, {3: ball 6}: the singletons are
  // balls 2 and 6, so the fraction is (3 + 7) / (1 + 2 + ... + 7) = 10 / 28.
  const std::vector<uint32_t> frag{0, 0, 1, 2, 2, 2, 3};
  const std::vector<double> v{1, 2, 3, 4, 5, 6, 7};
  EXPECT_DOUBLE_EQ(SingleBallFraction(frag, v), 10.0 / 28.0);
  // All bonded together: none; all apart: all; no balls: 0.
  EXPECT_EQ(SingleBallFraction(std::vector<uint32_t>(7, 0), v), 0);
  EXPECT_DOUBLE_EQ(SingleBallFraction(std::vector<uint32_t>{6, 5, 4, 3, 2, 1, 0}, v), 1);
  EXPECT_EQ(SingleBallFraction(std::vector<uint32_t>{}, std::vector<double>{}), 0);
  EXPECT_THROW(SingleBallFraction(frag, std::vector<double>{1, 2}), InvalidArgument);
}

TEST(GradingTest, AreaOfLogLinearCurveIsExact) {
  // F rises linearly in log10 d from 0 at 1 mm to 1 at 10 mm: the area over [1, 10] mm is 0.5
  // decade, and over [0.1, 100] mm it is 0.5 + 1 (F = 1 over the last decade).
  Grading g{{1e-3, 1e-2}, {0, 1}};
  EXPECT_NEAR(AreaUnder(g, 1e-3, 1e-2), 0.5, 1e-14);
  EXPECT_NEAR(AreaUnder(g, 1e-4, 1e-1), 1.5, 1e-14);
  EXPECT_NEAR(g.SizeAt(0.5), std::sqrt(1e-3 * 1e-2), 1e-15);
}

TEST(BreakageTest, UnchangedGradingHasNoBreakage) {
  const std::vector<double> d{0.4e-3, 0.6e-3, 0.8e-3, 1.1e-3}, m{1, 2, 3, 1};
  const Grading g = GradingFromParticles(d, m);
  EXPECT_NEAR(HardinBreakage(g, g), 0, 1e-15);
  EXPECT_NEAR(EinavBreakage(g, g, {.fractal_dimension = 2.6, .d_min = 0.01e-3}), 0, 1e-15);
}

TEST(BreakageTest, UltimateGradingGivesEinavOne) {
  const std::vector<double> d{0.5e-3, 0.7e-3, 1e-3}, m{1, 1, 1};
  const Grading initial = GradingFromParticles(d, m);
  EinavOptions options{.fractal_dimension = 2.6, .d_min = 0.02e-3, .d_max = 1e-3};
  const Grading ultimate = FractalGrading(options.d_min, options.d_max, 2.6);
  EXPECT_NEAR(EinavBreakage(initial, ultimate, options), 1, 1e-12);
}

TEST(BreakageTest, EinavMixtureGivesItsFraction) {
  // Breakage mechanics assumes F = (1 − B_r) F_0 + B_r F_u; Einav's measure must return B_r.
  // Both curves are piecewise log-linear on the union of their points, so the mixture is exact
  // there and B_r is recovered to rounding.
  const Grading initial{{1e-3, 2e-3}, {0, 1}};
  EinavOptions options{.fractal_dimension = 2.6, .d_min = 0.05e-3, .d_max = 2e-3};
  const Grading ultimate = FractalGrading(options.d_min, options.d_max, 2.6, 60);
  std::vector<double> sizes = ultimate.size;
  sizes.push_back(1e-3);
  std::sort(sizes.begin(), sizes.end());
  for (double a : {0.1, 0.37, 0.8}) {
    Grading mix;
    for (double s : sizes) {
      mix.size.push_back(s);
      mix.passing.push_back((1 - a) * initial.PassingAt(s) + a * ultimate.PassingAt(s));
    }
    // EinavBreakage samples the ultimate curve with its own 400 points; the 60-point mixture
    // differs from it by the log-linear interpolation error of F_u, about 1e-4 of B_p here.
    EXPECT_NEAR(EinavBreakage(initial, mix, options), a, 2e-3) << a;
  }
}

TEST(BreakageTest, HardinCountsTheAreaAboveTheCutoff) {
  // A single size 1 mm with cut-off 0.1 mm has B_p0 = 1 decade. Crushing half the mass to 0.1 mm
  // (the cut-off) removes half of it: B_r = 0.5. Crushing all of it below the cut-off: B_r = 1.
  const HardinOptions options{.cutoff = 0.1e-3};
  const Grading initial = GradingFromParticles(std::vector<double>{1e-3}, std::vector<double>{1});
  EXPECT_NEAR(HardinPotential(initial, options), 1, 1e-14);
  const Grading half =
      GradingFromParticles(std::vector<double>{0.1e-3, 1e-3}, std::vector<double>{1, 1});
  EXPECT_NEAR(HardinBreakage(initial, half, options), 0.5, 1e-14);
  const Grading fines = GradingFromParticles(std::vector<double>{0.05e-3}, std::vector<double>{1});
  EXPECT_NEAR(HardinBreakage(initial, fines, options), 1, 1e-14);
  EXPECT_THROW(HardinBreakage(fines, fines, options), InvalidArgument);
}

TEST(BreakageTest, ScaledHardinCutoff) {
  EXPECT_NEAR(HardinScaledCutoff(0.5e-3), 0.074e-3, 1e-18);
  EXPECT_NEAR(HardinScaledCutoff(5e-3), 0.74e-3, 1e-15);
  EXPECT_NEAR(HardinScaledCutoff(0.5e-3, 0.5e-3, 0.1e-3), 0.1e-3, 1e-18);
  EXPECT_THROW(HardinScaledCutoff(0), InvalidArgument);
}

// ---------------------------------------------------------------------------------------------
// The e–log σ curve

struct Bilinear {
  double sigma_y = 2e6, e_y = 0.8, cr = 0.02, cc = 0.35;
  double operator()(double s) const {
    const double x = std::log10(s / sigma_y);
    return e_y - (x < 0 ? cr : cc) * x;
  }
};

TEST(YieldTest, BilinearCurveGivesItsKneeAndCc) {
  // e = e_y − C_r log(σ/σ_y) before the knee and e_y − C_c log(σ/σ_y) after. The smoothed curve's
  // curvature peaks at the knee, shifted by the (1 + e'²)^(3/2) factor by ~s²·(its log
  // derivative) ≈ 0.002 decade, plus half the 0.005-decade grid: 0.01 decade (2.3 %) covers both.
  // The NCL passes through the knee, so Casagrande's bisector meets it there too.
  Bilinear curve;
  std::vector<double> s, e;
  for (int i = 0; i <= 60; ++i) {
    s.push_back(1e5 * std::pow(10.0, i * 3.0 / 60));  // 0.1 to 100 MPa
    e.push_back(curve(s.back()));
  }
  const YieldResult y = YieldStress(s, e);
  EXPECT_NEAR(std::log10(y.max_curvature_stress / curve.sigma_y), 0, 0.01);
  EXPECT_NEAR(std::log10(y.casagrande_stress / curve.sigma_y), 0, 0.01);
  EXPECT_NEAR(-y.ncl.slope, curve.cc, 1e-12);
  EXPECT_NEAR(y.ncl.r2, 1, 1e-12);
  const LineFit ncl = CompressionLine(s, e, 3e6);
  EXPECT_NEAR(-ncl.slope, curve.cc, 1e-12);
}

TEST(YieldTest, UnevenSamplingDoesNotMoveTheKnee) {
  // Strain-controlled outputs crowd at high stress; resampling keeps the answer.
  Bilinear curve{.sigma_y = 5e6};
  std::vector<double> s, e;
  for (int i = 0; i <= 80; ++i) {
    const double t = i / 80.0;
    s.push_back(1e5 * std::pow(10.0, 3 * std::sqrt(t)));
    e.push_back(curve(s.back()));
  }
  const YieldResult y = YieldStress(s, e);
  EXPECT_NEAR(std::log10(y.max_curvature_stress / curve.sigma_y), 0, 0.01);
  EXPECT_NEAR(std::log10(y.casagrande_stress / curve.sigma_y), 0, 0.01);
}

TEST(YieldTest, CasagrandeOnASmoothCurve) {
  // A smooth knee: e = e0 − C_c·softplus(x − x_y) with a 0.15-decade width. Casagrande's
  // construction lies at the intersection of the bisector and the NCL asymptote; for this
  // symmetric shape both yield estimates must lie within ±0.15 decade of x_y.
  const double xy = std::log10(3e6), w = 0.15, cc = 0.3;
  std::vector<double> s, e;
  for (int i = 0; i <= 120; ++i) {
    const double x = 5 + i * 3.0 / 120;
    s.push_back(std::pow(10.0, x));
    e.push_back(0.9 - cc * w * std::log1p(std::exp((x - xy) / w)));
  }
  const YieldResult y = YieldStress(s, e);
  EXPECT_NEAR(std::log10(y.max_curvature_stress), xy, w);
  EXPECT_NEAR(std::log10(y.casagrande_stress), xy, w);
  EXPECT_NEAR(-y.ncl.slope, cc, 0.01);
}

TEST(YieldTest, CasagrandeIsNotExtrapolatedBeyondTheCurve) {
  // A knee followed by lock-up (the curve flattens again): the NCL fitted over the last points is
  // shallower than the bisector through the knee, so the two meet far outside the measured
  // range. The construction then has no answer (NaN), never an extrapolated stress.
  std::vector<double> s, e;
  for (int i = 0; i <= 120; ++i) {
    const double x = 5 + i * 3.0 / 120;
    double ev = 1.0 - 0.02 * (x - 5);
    if (x > 6.5) ev -= 0.6 * (std::min(x, 6.8) - 6.5);
    if (x > 6.8) ev -= 0.005 * (x - 6.8);
    s.push_back(std::pow(10.0, x));
    e.push_back(ev);
  }
  const YieldResult y = YieldStress(s, e);
  EXPECT_TRUE(std::isnan(y.casagrande_stress)) << y.casagrande_stress;
  EXPECT_GT(y.max_curvature_stress, s.front());
  EXPECT_LT(y.max_curvature_stress, s.back());
}

TEST(YieldTest, CasagrandeNeedsTheNclAboveTheKnee) {
  // A knee, then a steep stretch that flattens again inside the range (crushing, then the
  // densest packing approached as e -> 0: the bundled oedometer sample's shape, session 9). The
  // line fitted over the last points then passes below the knee P, and the bisector through P
  // meets it to the left of P, at a stress the curve shows no yield at (the bundled sample gave
  // 0.135 MPa against 3.03 MPa by maximum curvature). Casagrande's construction assumes the
  // curve concave from P to the normal compression line, so that the line lies on or above P
  // and is steeper than the tangent there; otherwise it has no answer (NaN).
  std::vector<double> s, e;
  for (int i = 0; i <= 120; ++i) {
    const double x = 5 + i * 3.0 / 120;
    double ev = 1.0 - 0.02 * (x - 5);
    if (x > 6.5) ev -= 0.9 * (std::min(x, 6.9) - 6.5);
    if (x > 6.9) ev -= 0.43 * (x - 6.9);
    s.push_back(std::pow(10.0, x));
    e.push_back(ev);
  }
  const YieldResult y = YieldStress(s, e);
  EXPECT_TRUE(std::isnan(y.casagrande_stress))
      << y.casagrande_stress << " Pa, maximum curvature at " << y.max_curvature_stress << " Pa";
  EXPECT_NEAR(std::log10(y.max_curvature_stress), 6.5, 0.1);
}

TEST(YieldTest, RejectsBadCurves) {
  std::vector<double> s{1, 2, 3}, e{1, 0.9, 0.8};
  EXPECT_THROW(YieldStress(s, e), InvalidArgument);
  std::vector<double> s2{1, 2, 2, 4, 5}, e2{1, 0.9, 0.8, 0.7, 0.6};
  EXPECT_THROW(YieldStress(s2, e2), InvalidArgument);
}

TEST(LogLogTest, PowerLawNclGivesMcDowellSlope) {
  // McDowell & de Bono: e = e_y (σ/σ_y)^(−1/(2b)). With m = 6, b = 0.5 and slope 1.
  const double m = 6, b = WeibullSizeEffect(m);
  EXPECT_DOUBLE_EQ(b, 0.5);
  std::vector<double> s, e;
  for (int i = 0; i <= 20; ++i) {
    s.push_back(1e6 * std::pow(10.0, i / 10.0));
    e.push_back(0.7 * std::pow(s.back() / 1e6, -McDowellSlope(b)));
  }
  const LineFit f = LogLogSlope(s, e, 1e6);
  EXPECT_NEAR(-f.slope, 1.0, 1e-12);
  EXPECT_THROW(LogLogSlope(s, std::vector<double>(s.size(), 0.0), 1e6), InvalidArgument);
}

// ---------------------------------------------------------------------------------------------
// Weibull statistics

std::vector<double> DrawWeibull(double m, double sigma0, int n, uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::vector<double> s(n);
  for (double& v : s) v = sigma0 * std::pow(-std::log(Uniform(rng)), 1 / m);
  return s;
}

TEST(WeibullTest, RecoversModulusAndScale) {
  // For median-rank regression the estimate of m scatters with a relative standard deviation of
  // about 1/sqrt(n) (0.94/sqrt(n) measured by the Monte Carlo test below), and ln sigma0 with
  // about 1.1/(m sqrt(n)) (the asymptotic value for the Weibull scale). n = 2000 gives 2.2 % on m
  // and 0.7 % on sigma0 at m = 3.5; the tolerances are 3 standard deviations.
  const double m = 3.5, sigma0 = 12e6;
  const int n = 2000;
  for (uint64_t seed : {1u, 2u, 3u}) {
    const WeibullFit f = FitWeibull(DrawWeibull(m, sigma0, n, seed));
    EXPECT_NEAR(f.m / m, 1, 3 / std::sqrt(n)) << seed;
    EXPECT_NEAR(std::log(f.sigma0 / sigma0), 0, 3 * 1.1 / (m * std::sqrt(n))) << seed;
    EXPECT_GT(f.r2, 0.97);
    EXPECT_EQ(f.n, n);
  }
}

TEST(WeibullTest, ScatterMatchesTheStatedError) {
  // 400 samples of n = 30 from m = 5. Median-rank regression of ln(-ln Ps) on ln sigma is known to
  // underestimate m for small n (measured here: mean 0.944, i.e. -5.6 %); the mean over 400 draws
  // is known to sd/sqrt(400) = 0.9 %, so [0.90, 0.99] is a > 4-sigma band around that bias. The
  // relative scatter sd*sqrt(n) (measured 0.94) must lie in [0.7, 1.2], the 1/sqrt(n) stated above.
  const double m = 5, sigma0 = 1;
  const int n = 30, reps = 400;
  double sum = 0, sum2 = 0;
  for (int r = 0; r < reps; ++r) {
    const double est = FitWeibull(DrawWeibull(m, sigma0, n, 100 + r)).m / m;
    sum += est;
    sum2 += est * est;
  }
  const double mean = sum / reps, sd = std::sqrt(sum2 / reps - mean * mean);
  EXPECT_GT(mean, 0.90);
  EXPECT_LT(mean, 0.99);
  EXPECT_GT(sd * std::sqrt(n), 0.7);
  EXPECT_LT(sd * std::sqrt(n), 1.2);
}

TEST(WeibullTest, SizeEffectFromSeveralSizes) {
  // σ0 ∝ d^(−3/m): strengths of four size classes with exact power law give b = 3/m to rounding.
  const double m = 4;
  std::vector<double> d{0.5e-3, 1e-3, 2e-3, 4e-3}, s;
  for (double di : d) s.push_back(10e6 * std::pow(di / 1e-3, -3 / m));
  const SizeEffectFit f = FitSizeEffect(d, s);
  EXPECT_NEAR(f.b, 0.75, 1e-12);
  EXPECT_NEAR(f.r2, 1, 1e-12);
  EXPECT_THROW(FitSizeEffect(std::vector<double>{1e-3, 1e-3}, std::vector<double>{1, 2}),
               InvalidArgument);
  EXPECT_THROW(FitWeibull(std::vector<double>{1, 2}), InvalidArgument);
}

}  // namespace
}  // namespace ct2dem::oedometer
