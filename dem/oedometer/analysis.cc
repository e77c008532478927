#include "dem/oedometer/analysis.h"

#include <fmt/format.h>

#include <algorithm>
#include <cmath>
#include <limits>
#include <numbers>
#include <numeric>

#include "core/error.h"

namespace ct2dem::oedometer {
namespace {

constexpr double kPi = std::numbers::pi;

[[noreturn]] void Bad(const std::string& message) {
  throw InvalidArgument("oedometer: " + message);
}

}  // namespace

double SphereVolume(double r) { return 4.0 / 3.0 * kPi * r * r * r; }

double CylinderVolume(double r, double h) { return kPi * r * r * h; }

double BallsVolume(std::span<const double> radii) {
  double v = 0;
  for (double r : radii) v += SphereVolume(r);
  return v;
}

double SphereSlabVolume(double zc, double r, double z0, double z1) {
  // The volume of a sphere below height t (relative to its centre, −r ≤ t ≤ r) is
  // π (r t² − t³/3 + 2r³/3): the spherical cap formula integrated from the bottom.
  auto below = [r](double t) {
    t = std::clamp(t, -r, r);
    return kPi * (r * r * t - t * t * t / 3.0 + 2.0 * r * r * r / 3.0);
  };
  if (z1 <= z0) return 0;
  return below(z1 - zc) - below(z0 - zc);
}

double BallsSlabVolume(std::span<const double> z, std::span<const double> radii, double z0,
                       double z1) {
  if (z.size() != radii.size()) {
    Bad(fmt::format("slab volume: {} heights but {} radii", z.size(), radii.size()));
  }
  if (!(z1 >= z0)) Bad(fmt::format("slab volume: z1 = {} below z0 = {}", z1, z0));
  double v = 0;
  for (size_t i = 0; i < z.size(); ++i) v += SphereSlabVolume(z[i], radii[i], z0, z1);
  return v;
}

double VoidRatio(double container_volume, double solid_volume) {
  if (!(solid_volume > 0) || !std::isfinite(solid_volume)) {
    Bad(fmt::format("void ratio: solid volume {} m^3 is not positive", solid_volume));
  }
  if (!std::isfinite(container_volume) || container_volume < solid_volume * (1 - 1e-12)) {
    Bad(fmt::format("void ratio: container volume {} m^3 is smaller than the solid volume {} m^3",
                    container_volume, solid_volume));
  }
  return std::max(0.0, (container_volume - solid_volume) / solid_volume);
}

// ---------------------------------------------------------------------------------------------
// Grading

void Grading::Validate() const {
  if (size.empty() || size.size() != passing.size()) {
    Bad(fmt::format("grading: {} sizes and {} fractions", size.size(), passing.size()));
  }
  for (size_t i = 0; i < size.size(); ++i) {
    if (!(size[i] > 0) || !std::isfinite(size[i])) {
      Bad(fmt::format("grading: size {} is not positive", size[i]));
    }
    if (!(passing[i] >= 0 && passing[i] <= 1 + 1e-12)) {
      Bad(fmt::format("grading: fraction passing {} outside [0, 1]", passing[i]));
    }
    if (i > 0 && (size[i] < size[i - 1] || passing[i] < passing[i - 1] - 1e-12)) {
      Bad(fmt::format("grading: point {} (size {}, passing {}) is out of order", i, size[i],
                      passing[i]));
    }
  }
  if (std::abs(passing.back() - 1) > 1e-9) {
    Bad(fmt::format("grading: last fraction passing is {}, not 1", passing.back()));
  }
}

double Grading::PassingAt(double d) const {
  if (size.empty() || d < size.front()) return 0;
  // Last point with size ≤ d: at a jump this takes the upper value, as F(d) counts d_i ≤ d.
  auto it = std::upper_bound(size.begin(), size.end(), d);
  const size_t i = static_cast<size_t>(it - size.begin()) - 1;
  if (i + 1 >= size.size()) return 1;
  const double t = std::log(d / size[i]) / std::log(size[i + 1] / size[i]);
  return passing[i] + t * (passing[i + 1] - passing[i]);
}

double Grading::SizeAt(double fraction) const {
  if (size.empty()) Bad("grading: empty curve");
  for (size_t i = 0; i < size.size(); ++i) {
    if (passing[i] >= fraction) {
      if (i == 0 || passing[i] == passing[i - 1] || size[i] == size[i - 1]) return size[i];
      const double t = (fraction - passing[i - 1]) / (passing[i] - passing[i - 1]);
      return size[i - 1] * std::pow(size[i] / size[i - 1], t);
    }
  }
  return size.back();
}

Grading GradingFromParticles(std::span<const double> diameters, std::span<const double> masses) {
  if (diameters.size() != masses.size()) {
    Bad(fmt::format("grading: {} diameters but {} masses", diameters.size(), masses.size()));
  }
  if (diameters.empty()) Bad("grading: no particles");
  std::vector<size_t> order(diameters.size());
  std::iota(order.begin(), order.end(), 0);
  double total = 0;
  for (size_t i = 0; i < diameters.size(); ++i) {
    if (!(diameters[i] > 0) || !std::isfinite(diameters[i])) {
      Bad(fmt::format("grading: particle {} has diameter {}", i, diameters[i]));
    }
    if (!(masses[i] >= 0) || !std::isfinite(masses[i])) {
      Bad(fmt::format("grading: particle {} has mass {}", i, masses[i]));
    }
    total += masses[i];
  }
  if (!(total > 0)) Bad("grading: the particles have no mass");
  std::stable_sort(order.begin(), order.end(),
                   [&](size_t a, size_t b) { return diameters[a] < diameters[b]; });
  Grading g;
  double cumulative = 0;
  for (size_t k = 0; k < order.size();) {
    const double d = diameters[order[k]];
    const double before = cumulative / total;
    while (k < order.size() && diameters[order[k]] == d) cumulative += masses[order[k++]];
    g.size.push_back(d);
    g.passing.push_back(before);
    g.size.push_back(d);
    g.passing.push_back(k == order.size() ? 1.0 : cumulative / total);
  }
  return g;
}

double EquivalentDiameter(double volume) { return std::cbrt(6.0 * volume / kPi); }

double SingleBallFraction(std::span<const uint32_t> fragment, std::span<const double> volumes) {
  if (fragment.size() != volumes.size()) {
    Bad(fmt::format("single-ball fraction: {} fragment ids for {} ball volumes", fragment.size(),
                    volumes.size()));
  }
  uint32_t nf = 0;
  for (uint32_t f : fragment) nf = std::max(nf, f + 1);
  std::vector<uint32_t> count(nf, 0);
  for (uint32_t f : fragment) ++count[f];
  double single = 0, total = 0;
  for (size_t b = 0; b < fragment.size(); ++b) {
    total += volumes[b];
    if (count[fragment[b]] == 1) single += volumes[b];
  }
  return total > 0 ? single / total : 0;
}

Grading FractalGrading(double d_min, double d_max, double fractal_dimension, int points) {
  if (!(d_min > 0) || !(d_max > d_min)) {
    Bad(fmt::format("fractal grading: need 0 < d_min < d_max, got {} and {}", d_min, d_max));
  }
  if (!(fractal_dimension < 3)) {
    Bad(fmt::format("fractal grading: fractal dimension {} must be below 3", fractal_dimension));
  }
  if (points < 2) Bad(fmt::format("fractal grading: {} points", points));
  const double q = 3 - fractal_dimension;
  const double lo = std::pow(d_min, q), hi = std::pow(d_max, q);
  Grading g;
  for (int i = 0; i < points; ++i) {
    const double d = d_min * std::pow(d_max / d_min, static_cast<double>(i) / (points - 1));
    g.size.push_back(i == points - 1 ? d_max : d);
    g.passing.push_back(i == points - 1 ? 1.0 : (std::pow(d, q) - lo) / (hi - lo));
  }
  return g;
}

double AreaUnder(const Grading& grading, double a, double b) {
  if (!(b > a) || !(a > 0)) return 0;
  std::vector<double> cuts{a};
  for (double s : grading.size) {
    if (s > a && s < b) cuts.push_back(s);
  }
  cuts.push_back(b);
  // F is linear in log d on each piece, so the midpoint rule (in log d) is exact; it also sidesteps
  // the one-sided limits at jumps.
  double area = 0;
  for (size_t i = 0; i + 1 < cuts.size(); ++i) {
    if (cuts[i + 1] <= cuts[i]) continue;
    const double mid = std::sqrt(cuts[i] * cuts[i + 1]);
    area += std::log10(cuts[i + 1] / cuts[i]) * grading.PassingAt(mid);
  }
  return area;
}

double HardinScaledCutoff(double d50_sample, double d50_reference, double d_floor) {
  if (!(d50_sample > 0) || !(d50_reference > 0) || !(d_floor >= 0)) {
    Bad(fmt::format("Hardin cut-off: sizes must be positive (D50 {}, reference {}, floor {})",
                    d50_sample, d50_reference, d_floor));
  }
  return std::max(0.074e-3 * d50_sample / d50_reference, d_floor);
}

double HardinPotential(const Grading& grading, const HardinOptions& options) {
  grading.Validate();
  if (!(options.cutoff > 0)) Bad(fmt::format("Hardin: cut-off {} m", options.cutoff));
  const double top = grading.size.back();
  if (top <= options.cutoff) return 0;
  return std::log10(top / options.cutoff) - AreaUnder(grading, options.cutoff, top);
}

double HardinBreakage(const Grading& initial, const Grading& current,
                      const HardinOptions& options) {
  const double bp0 = HardinPotential(initial, options);
  if (!(bp0 > 0)) {
    Bad(fmt::format("Hardin: the initial grading lies below the cut-off {} m", options.cutoff));
  }
  return (bp0 - HardinPotential(current, options)) / bp0;
}

double EinavBreakage(const Grading& initial, const Grading& current, const EinavOptions& options) {
  initial.Validate();
  current.Validate();
  const double d_max = options.d_max > 0 ? options.d_max : initial.size.back();
  const double d_min =
      options.d_min > 0 ? options.d_min : std::min(initial.size.front(), current.size.front());
  if (!(d_min < d_max)) {
    Bad(fmt::format("Einav: smallest size {} m is not below the largest {} m", d_min, d_max));
  }
  const Grading ultimate = FractalGrading(d_min, d_max, options.fractal_dimension);
  const double a0 = AreaUnder(initial, d_min, d_max);
  const double bp = AreaUnder(ultimate, d_min, d_max) - a0;
  if (!(bp > 0)) {
    Bad(
        fmt::format("Einav: the initial grading is not coarser than the ultimate one "
                    "(potential area {})",
                    bp));
  }
  return (AreaUnder(current, d_min, d_max) - a0) / bp;
}

// ---------------------------------------------------------------------------------------------
// The e–log σ curve

LineFit FitLine(std::span<const double> x, std::span<const double> y) {
  if (x.size() != y.size()) Bad(fmt::format("line fit: {} x but {} y", x.size(), y.size()));
  if (x.size() < 2) Bad(fmt::format("line fit: {} points, need 2", x.size()));
  const double n = static_cast<double>(x.size());
  double mx = 0, my = 0;
  for (size_t i = 0; i < x.size(); ++i) {
    if (!std::isfinite(x[i]) || !std::isfinite(y[i])) {
      Bad(fmt::format("line fit: point {} is ({}, {})", i, x[i], y[i]));
    }
    mx += x[i];
    my += y[i];
  }
  mx /= n;
  my /= n;
  double sxx = 0, sxy = 0, syy = 0;
  for (size_t i = 0; i < x.size(); ++i) {
    sxx += (x[i] - mx) * (x[i] - mx);
    sxy += (x[i] - mx) * (y[i] - my);
    syy += (y[i] - my) * (y[i] - my);
  }
  if (!(sxx > 0)) Bad("line fit: all x are equal");
  LineFit f;
  f.slope = sxy / sxx;
  f.intercept = my - f.slope * mx;
  double ss_res = 0;
  for (size_t i = 0; i < x.size(); ++i) {
    const double r = y[i] - (f.intercept + f.slope * x[i]);
    ss_res += r * r;
  }
  f.r2 = syy > 0 ? 1 - ss_res / syy : 1;
  f.points = static_cast<int>(x.size());
  return f;
}

namespace {

void CheckCurve(std::span<const double> stress, std::span<const double> e, size_t min_points) {
  if (stress.size() != e.size()) {
    Bad(fmt::format("e-log sigma curve: {} stresses but {} void ratios", stress.size(), e.size()));
  }
  if (stress.size() < min_points) {
    Bad(fmt::format("e-log sigma curve: {} points, need at least {}", stress.size(), min_points));
  }
  for (size_t i = 0; i < stress.size(); ++i) {
    if (!(stress[i] > 0) || !std::isfinite(stress[i]) || !std::isfinite(e[i])) {
      Bad(fmt::format("e-log sigma curve: point {} is (sigma {} Pa, e {})", i, stress[i], e[i]));
    }
  }
}

LineFit FitFrom(std::span<const double> stress, std::span<const double> e, double from,
                bool log_e) {
  CheckCurve(stress, e, 2);
  std::vector<double> x, y;
  for (size_t i = 0; i < stress.size(); ++i) {
    if (stress[i] < from) continue;
    if (log_e && !(e[i] > 0))
      Bad(fmt::format("log e-log sigma: void ratio {} at point {}", e[i], i));
    x.push_back(std::log10(stress[i]));
    y.push_back(log_e ? std::log10(e[i]) : e[i]);
  }
  if (x.size() < 2) {
    Bad(fmt::format("e-log sigma curve: {} points at sigma >= {} Pa, need 2", x.size(), from));
  }
  return FitLine(x, y);
}

}  // namespace

YieldResult YieldStress(std::span<const double> stress, std::span<const double> e, double ncl_from,
                        const YieldOptions& options) {
  CheckCurve(stress, e, 5);
  for (size_t i = 1; i < stress.size(); ++i) {
    if (!(stress[i] > stress[i - 1])) {
      Bad(fmt::format("yield stress: stress must increase (point {}: {} Pa after {} Pa)", i,
                      stress[i], stress[i - 1]));
    }
  }
  if (!(options.grid > 0) || !(options.smoothing > 0)) {
    Bad(fmt::format("yield stress: grid {} and smoothing {} must be positive", options.grid,
                    options.smoothing));
  }
  const size_t n = stress.size();
  std::vector<double> x(n);
  for (size_t i = 0; i < n; ++i) x[i] = std::log10(stress[i]);

  // Resample on a uniform grid so that the smoothing weighs every part of the curve alike,
  // however unevenly the outputs were spaced.
  const double x0 = x.front(), x1 = x.back();
  const int m = std::max(5, static_cast<int>(std::ceil((x1 - x0) / options.grid)) + 1);
  const double h = (x1 - x0) / (m - 1);
  std::vector<double> gx(m), ge(m);
  size_t seg = 0;
  for (int k = 0; k < m; ++k) {
    gx[k] = k == m - 1 ? x1 : x0 + k * h;
    while (seg + 2 < n && x[seg + 1] < gx[k]) ++seg;
    const double t = (gx[k] - x[seg]) / (x[seg + 1] - x[seg]);
    ge[k] = e[seg] + std::clamp(t, 0.0, 1.0) * (e[seg + 1] - e[seg]);
  }

  // Local quadratic regression with Gaussian weights gives e' and e'' directly; unlike a moving
  // average it reproduces straight segments exactly, also at the ends of the curve.
  const double s2 = options.smoothing * options.smoothing;
  const int reach = static_cast<int>(std::ceil(4 * options.smoothing / h));
  std::vector<double> d1(m), d2(m);
  for (int k = 0; k < m; ++k) {
    double s[5] = {0, 0, 0, 0, 0}, t[3] = {0, 0, 0};
    for (int j = std::max(0, k - reach); j <= std::min(m - 1, k + reach); ++j) {
      const double u = gx[j] - gx[k];
      const double w = std::exp(-0.5 * u * u / s2);
      double p = w;
      for (int q = 0; q < 5; ++q) {
        s[q] += p;
        if (q < 3) t[q] += p * ge[j];
        p *= u;
      }
    }
    // Normal equations [s0 s1 s2; s1 s2 s3; s2 s3 s4] [a b c] = [t0 t1 t2], solved by Cramer.
    const double a11 = s[0], a12 = s[1], a13 = s[2], a22 = s[2], a23 = s[3], a33 = s[4];
    const double det = a11 * (a22 * a33 - a23 * a23) - a12 * (a12 * a33 - a23 * a13) +
                       a13 * (a12 * a23 - a22 * a13);
    const double det_b = a11 * (t[1] * a33 - a23 * t[2]) - t[0] * (a12 * a33 - a23 * a13) +
                         a13 * (a12 * t[2] - t[1] * a13);
    const double det_c = a11 * (a22 * t[2] - t[1] * a23) - a12 * (a12 * t[2] - t[1] * a13) +
                         t[0] * (a12 * a23 - a22 * a13);
    d1[k] = det_b / det;
    d2[k] = 2 * det_c / det;
  }
  int best = 0;
  double best_kappa = -std::numeric_limits<double>::infinity();
  for (int k = 0; k < m; ++k) {
    const double kappa = -d2[k] / std::pow(1 + d1[k] * d1[k], 1.5);
    if (kappa > best_kappa) {
      best_kappa = kappa;
      best = k;
    }
  }
  YieldResult r;
  const double xp = gx[best];
  r.max_curvature_stress = std::pow(10.0, xp);
  r.e_at_max_curvature = ge[best];
  r.tangent_slope = d1[best];

  double from = ncl_from > 0 ? ncl_from : 2 * r.max_curvature_stress;
  size_t post = 0;
  for (double s : stress) post += s >= from ? 1 : 0;
  if (ncl_from <= 0 && post < 3) from = stress[n - std::max<size_t>(2, n / 3)];
  r.ncl_from = from;
  r.ncl = FitFrom(stress, e, from, false);

  // Casagrande: the bisector of the horizontal (angle 0) and the tangent (angle atan e') through
  // P, with e and log10 σ in their own units (a decade drawn as long as a unit of e).
  const double bisector = std::tan(0.5 * std::atan(r.tangent_slope));
  const double denom = bisector - r.ncl.slope;
  r.casagrande_stress = std::numeric_limits<double>::quiet_NaN();
  // The construction assumes the curve concave from P on to the NCL: the NCL then is steeper
  // than the tangent at P and lies on or above P, so the bisector meets it at or after P. A
  // curve that steepens and flattens again after its knee (crushing, then the densest packing
  // approached) breaks that: its fitted NCL is shallower than the tangent or passes below P, and
  // the bisector meets it far from any yield the curve shows (0.135 MPa against 3.03 MPa by
  // maximum curvature on the bundled sample, session 9). No answer (NaN) then. P is known to
  // about the smoothing width, hence the tolerance on "at or after P".
  if (r.ncl.slope < r.tangent_slope && std::abs(denom) >= 1e-12) {
    const double xc = (r.ncl.intercept - r.e_at_max_curvature + bisector * xp) / denom;
    // And an interpolation: a bisector meeting the NCL outside the measured curve gives no
    // Casagrande yield stress rather than an extrapolated one (1.9e12 Pa was seen).
    if (xc >= xp - options.smoothing && xc >= x0 && xc <= x1)
      r.casagrande_stress = std::pow(10.0, xc);
  }
  return r;
}

LineFit CompressionLine(std::span<const double> stress, std::span<const double> e, double from) {
  return FitFrom(stress, e, from, false);
}

LineFit LogLogSlope(std::span<const double> stress, std::span<const double> e, double from) {
  return FitFrom(stress, e, from, true);
}

double McDowellSlope(double size_effect_b) {
  if (!(size_effect_b > 0)) Bad(fmt::format("McDowell slope: size effect b = {}", size_effect_b));
  return 1 / (2 * size_effect_b);
}

double WeibullSizeEffect(double weibull_modulus) {
  if (!(weibull_modulus > 0))
    Bad(fmt::format("Weibull modulus {} is not positive", weibull_modulus));
  return 3 / weibull_modulus;
}

// ---------------------------------------------------------------------------------------------
// Strength statistics

WeibullFit FitWeibull(std::span<const double> strengths) {
  const size_t n = strengths.size();
  if (n < 3) Bad(fmt::format("Weibull fit: {} strengths, need at least 3", n));
  std::vector<double> s(strengths.begin(), strengths.end());
  for (size_t i = 0; i < n; ++i) {
    if (!(s[i] > 0) || !std::isfinite(s[i])) {
      Bad(fmt::format("Weibull fit: strength {} at index {}", s[i], i));
    }
  }
  std::sort(s.begin(), s.end());
  std::vector<double> x(n), y(n);
  for (size_t i = 0; i < n; ++i) {
    const double pf = (static_cast<double>(i + 1) - 0.3) / (static_cast<double>(n) + 0.4);
    x[i] = std::log(s[i]);
    y[i] = std::log(-std::log(1 - pf));
  }
  const LineFit f = FitLine(x, y);
  WeibullFit w;
  w.m = f.slope;
  w.sigma0 = std::exp(-f.intercept / f.slope);
  w.r2 = f.r2;
  w.n = static_cast<int>(n);
  return w;
}

SizeEffectFit FitSizeEffect(std::span<const double> sizes, std::span<const double> strengths) {
  if (sizes.size() != strengths.size()) {
    Bad(fmt::format("size effect: {} sizes but {} strengths", sizes.size(), strengths.size()));
  }
  std::vector<double> x, y;
  for (size_t i = 0; i < sizes.size(); ++i) {
    if (!(sizes[i] > 0) || !(strengths[i] > 0)) {
      Bad(fmt::format("size effect: point {} is (d {}, sigma {})", i, sizes[i], strengths[i]));
    }
    x.push_back(std::log(sizes[i]));
    y.push_back(std::log(strengths[i]));
  }
  if (x.empty() || std::all_of(x.begin(), x.end(), [&](double v) { return v == x[0]; })) {
    Bad("size effect: need at least 2 distinct sizes");
  }
  const LineFit f = FitLine(x, y);
  return {-f.slope, f.r2, f.points};
}

}  // namespace ct2dem::oedometer
