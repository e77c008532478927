#pragma once
/// @file Pure analysis of one-dimensional (oedometer) compression: void ratio, grading curves,
/// relative breakage (Hardin 1985; Einav 2007), yield stress and compression index of the e–log σ
/// curve, the log e–log σ slope of McDowell & de Bono (2013), and Weibull statistics of particle
/// strength with its size effect. No DEM engine is needed: every function works on plain arrays,
/// so the same code analyses a simulation, a laboratory test or a synthetic curve. SI units.
///
/// Void ratio, e = V_v / V_s = (V − V_s) / V_s, with V the container volume and V_s the solid
/// volume. Two solid volumes are offered, and every output names which one it used:
///  - "surface": V_s = Σ_g V_g s_g³, the volume enclosed by each grain's SH surface (agglomerates
///    schema `/grains/grain_volume`) times the cube of the scale factor the sample applied. It is
///    the void ratio a laboratory would measure (mass / specific gravity) and does not change when
///    grains break (fragments keep the solid they came from).
///  - "balls": V_s = Σ_b (4/3) π r_b³, the volume of the elementary balls, the DEM's own solid.
///    Overlaps between balls of one agglomerate are not subtracted (the packing stage reports
///    them, `/grains/max_overlap`; a 1 % overlap changes V_s by far less than 1 %). Because balls
///    fill only a solid fraction φ_a < 1 of each surface, e_balls > e_surface:
///    1 + e_balls = (1 + e_surface) / φ_a.
/// For a cylinder of radius R between platens a gap h apart, V = π R² h.

#include <cstdint>
#include <span>
#include <string_view>
#include <vector>

namespace ct2dem::oedometer {

// ---------------------------------------------------------------------------------------------
// Volumes and void ratio

/// Volume of a sphere of radius `r` (m → m³).
double SphereVolume(double r);
/// Volume of a cylinder of radius `r` and height `h` (m → m³).
double CylinderVolume(double r, double h);
/// Σ (4/3) π r³ over `radii` (m³); overlaps are not subtracted (see the file comment).
double BallsVolume(std::span<const double> radii);
/// Volume of the part of a sphere (centre height `zc`, radius `r`) between the horizontal planes
/// z = z0 and z = z1 (z0 ≤ z1), from the spherical-segment formula; m³.
double SphereSlabVolume(double zc, double r, double z0, double z1);
/// Σ of SphereSlabVolume over balls: the solid volume of a horizontal measurement layer
/// (`z` holds the ball centre heights). Throws InvalidArgument if sizes differ or z1 < z0.
double BallsSlabVolume(std::span<const double> z, std::span<const double> radii, double z0,
                       double z1);
/// e = (V − V_s) / V_s. Throws InvalidArgument naming the values when V_s ≤ 0 or V < V_s
/// would give e < 0 by more than rounding (a solid larger than its container).
double VoidRatio(double container_volume, double solid_volume);

// ---------------------------------------------------------------------------------------------
// Grading curves

/// A grading curve: fraction passing by mass (0..1) against size (m). Between points the curve
/// is linear in log10(size), as on a semi-log grading plot; below the first point it is 0, above
/// the last 1. A jump (a discrete set of fragments) is two points at the same size.
struct Grading {
  std::vector<double> size;     ///< m, ascending (repeats allowed for jumps), > 0
  std::vector<double> passing;  ///< fraction passing, non-decreasing, ends at 1

  /// Fraction passing at size `d` (m).
  double PassingAt(double d) const;
  /// Size at which `fraction` passes (0 < fraction ≤ 1), e.g. D50 = SizeAt(0.5); m.
  double SizeAt(double fraction) const;
  /// Throws InvalidArgument when the arrays are empty, of different lengths, unsorted, or the
  /// fractions leave [0, 1] or decrease.
  void Validate() const;
};

/// The mass-weighted grading of discrete particles (fragments): F(d) = Σ_{d_i ≤ d} m_i / Σ m_i,
/// an exact step function (two points per distinct size). `diameters` are equivalent diameters
/// (m, > 0) and `masses` any mass-proportional weight (kg or m³, ≥ 0, not all zero).
/// Throws InvalidArgument on bad input.
Grading GradingFromParticles(std::span<const double> diameters, std::span<const double> masses);

/// Equivalent diameter of a volume, (6 V / π)^(1/3) (m³ → m).
double EquivalentDiameter(double volume);

/// Mass fraction of the solid that sits in fragments of a single ball: material broken down to
/// the agglomerates' resolution, which cannot break further and piles up at the ball size of the
/// grading curve. `fragment[b]` is ball b's fragment, `volumes[b]` its volume (or any
/// mass-proportional weight). 0 for no balls. Throws InvalidArgument when the lengths differ.
double SingleBallFraction(std::span<const uint32_t> fragment, std::span<const double> volumes);

/// Einav's (2007) ultimate fractal grading F_u(d) = (d^(3−D) − d_m^(3−D)) / (d_M^(3−D) −
/// d_m^(3−D)) on [d_m, d_M], sampled at `points` log-spaced sizes (piecewise log-linear between
/// them; 400 points keep the area error below 1e-5 of the total). Requires 0 < d_m < d_M,
/// D < 3, points ≥ 2; throws InvalidArgument otherwise.
Grading FractalGrading(double d_min, double d_max, double fractal_dimension = 2.6,
                       int points = 400);

/// ∫ F(d) d(log10 d) over [a, b] (exact for the piecewise log-linear curve); decades.
double AreaUnder(const Grading& grading, double a, double b);

/// Options of Hardin's relative breakage.
struct HardinOptions {
  /// Cut-off size below which a particle has no breakage potential (m). Hardin (1985) used the
  /// No. 200 sieve, 0.074 mm, for natural sands. Use HardinScaledCutoff for scaled samples.
  double cutoff = 0.074e-3;
};

/// Hardin's cut-off scaled to a sample: 0.074 mm · (D50_sample / D50_reference). Hardin's
/// 0.074 mm stands in the ratio 0.074 / D50_reference to a natural sand of median size
/// D50_reference (default 0.5 mm, a medium sand), so a sample of grains scaled up or down by
/// DEM keeps the same relative cut-off. The cut-off is raised to at least `d_floor` (pass the
/// elementary ball diameter: no fragment can be smaller than one ball, so a cut-off below it
/// only makes Br unreachable). Throws InvalidArgument for non-positive sizes.
double HardinScaledCutoff(double d50_sample, double d50_reference = 0.5e-3, double d_floor = 0);

/// Hardin's (1985) breakage potential B_p = ∫ (1 − F(d)) d(log10 d) over d ≥ cutoff (decades).
double HardinPotential(const Grading& grading, const HardinOptions& options = {});
/// Hardin's relative breakage B_r = (B_p0 − B_p) / B_p0 from the initial and current gradings
/// (0 = unchanged, 1 = everything below the cut-off). Throws InvalidArgument when the initial
/// grading lies wholly below the cut-off (B_p0 = 0).
double HardinBreakage(const Grading& initial, const Grading& current,
                      const HardinOptions& options = {});

/// Options of Einav's relative breakage.
struct EinavOptions {
  double fractal_dimension = 2.6;  ///< D of the ultimate grading (Einav 2007; sands 2.5–2.9)
  /// Smallest size of the ultimate grading (m); 0 = the smallest size of the initial or current
  /// grading, whichever is smaller. For DEM pass the elementary ball diameter.
  double d_min = 0;
  /// Largest size (m); 0 = the largest size of the initial grading.
  double d_max = 0;
};

/// Einav's (2007) relative breakage B_r = B / B_p, where B = ∫ (F − F_0) d(log10 d) is the area
/// between the current and initial gradings and B_p = ∫ (F_u − F_0) d(log10 d) the area between
/// the ultimate fractal grading and the initial one, both over [d_min, d_max]. It is 0 for an
/// unchanged grading, 1 for the ultimate one, and exactly a for F = (1 − a) F_0 + a F_u (the
/// breakage-mechanics assumption), whatever the size measure. Throws InvalidArgument when
/// B_p ≤ 0 (initial grading already at or beyond the ultimate one).
double EinavBreakage(const Grading& initial, const Grading& current,
                     const EinavOptions& options = {});

// ---------------------------------------------------------------------------------------------
// The e–log σ curve

/// A straight-line fit y = intercept + slope·x by least squares.
struct LineFit {
  double slope = 0, intercept = 0;
  double r2 = 0;  ///< coefficient of determination (1 for a perfect fit; 1 when all y equal)
  int points = 0;
};
/// Least-squares line through (x, y). Throws InvalidArgument with fewer than 2 points, sizes
/// that differ, non-finite values, or all x equal.
LineFit FitLine(std::span<const double> x, std::span<const double> y);

/// Options of the yield-stress analysis of an e–log σ curve.
struct YieldOptions {
  /// The curve is resampled on a uniform grid in log10 σ with this spacing (decades) and
  /// smoothed by a Gaussian of standard deviation `smoothing` (decades) before the curvature is
  /// taken; the yield stress is then known to about ±grid / 2.
  double grid = 0.005;
  double smoothing = 0.05;
};

/// Result of the yield analysis.
struct YieldResult {
  double max_curvature_stress = 0;  ///< Pa, point of maximum curvature of e(log10 σ)
  double casagrande_stress = 0;     ///< Pa, Casagrande's (1936) construction; NaN when it
                                    ///< does not apply: the NCL not steeper than the tangent at
                                    ///< P, the bisector meeting it before P (by more than the
                                    ///< smoothing width) or outside the measured stress range
  double e_at_max_curvature = 0;
  double tangent_slope = 0;  ///< de/dlog10σ at the point of maximum curvature
  LineFit ncl;               ///< e = intercept + slope·log10 σ fitted for σ ≥ ncl_from
  double ncl_from = 0;       ///< Pa
};

/// Yield stress of the loading branch of an e–log σ curve (`stress` in Pa, > 0, increasing;
/// `e` void ratio). Maximum curvature κ = −e'' / (1 + e'²)^(3/2) of the smoothed curve e(x),
/// x = log10 σ. Casagrande: through the point P of maximum curvature draw the horizontal and the
/// tangent, bisect the angle between them, and intersect the bisector with the normal compression
/// line (fitted by least squares to the points with σ ≥ `ncl_from`; 0 = 2 × the maximum-curvature
/// stress, or the last third of the points when that leaves fewer than 3). Throws
/// InvalidArgument with fewer than 5 points, non-increasing stress, or no post-yield points.
YieldResult YieldStress(std::span<const double> stress, std::span<const double> e,
                        double ncl_from = 0, const YieldOptions& options = {});

/// Compression index C_c = −de/dlog10σ of the normal compression line, fitted by least squares
/// over the points with σ ≥ `from` (Pa). Returns the fit (slope = −C_c). Throws InvalidArgument
/// with fewer than 2 such points.
LineFit CompressionLine(std::span<const double> stress, std::span<const double> e, double from);

/// McDowell & de Bono (2013): on the normal compression line of a crushable aggregate
/// log e = const − (1/(2b)) log σ, where b is the size effect of particle strength
/// (σ_av ∝ d^(−b), b = 3/m for Weibull statistics of modulus m). Fits log10 e against
/// log10 σ over σ ≥ `from` and returns the fit (slope = −1/(2b)). Throws InvalidArgument with
/// fewer than 2 points or e ≤ 0.
LineFit LogLogSlope(std::span<const double> stress, std::span<const double> e, double from);
/// The slope magnitude 1/(2b) McDowell & de Bono predict for a size effect b (> 0).
double McDowellSlope(double size_effect_b);
/// The size effect of Weibull statistics, b = 3/m (m > 0).
double WeibullSizeEffect(double weibull_modulus);

// ---------------------------------------------------------------------------------------------
// Particle strength statistics

/// Weibull fit P_s(σ) = exp(−(σ/σ_0)^m).
struct WeibullFit {
  double m = 0;       ///< Weibull modulus
  double sigma0 = 0;  ///< characteristic stress (37 % survive), same unit as the input
  double r2 = 0;      ///< of the linearised fit
  int n = 0;
};
/// Fits Weibull statistics to crushing strengths (> 0, at least 3): median ranks
/// P_f,i = (i − 0.3)/(n + 0.4) of the sorted strengths, P_s = 1 − P_f, least squares of
/// ln(−ln P_s) = m ln σ − m ln σ_0. Throws InvalidArgument otherwise.
WeibullFit FitWeibull(std::span<const double> strengths);

/// Size effect of strength, σ ∝ d^(−b): least squares of ln σ against ln d over all given
/// (size, strength) pairs (e.g. σ_0 of several size classes, or every crushed particle).
/// Returns b and the fit's R². Throws InvalidArgument with fewer than 2 distinct sizes or
/// non-positive values.
struct SizeEffectFit {
  double b = 0;
  double r2 = 0;
  int n = 0;
};
SizeEffectFit FitSizeEffect(std::span<const double> sizes, std::span<const double> strengths);

}  // namespace ct2dem::oedometer
