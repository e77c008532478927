#pragma once
/// @file Real orthonormal spherical harmonics, shared by the phantom (truth) and the shape stage.
///
/// Convention (fixed by schema; every file's `/sh/coefficients` uses it):
///  - θ is the colatitude from +z (0..π), φ the azimuth from +x towards +y (0..2π).
///  - Y_lm(θ,φ) = √2 ŷ_lm(θ) cos(mφ) for m > 0, ŷ_l0(θ) for m = 0, √2 ŷ_l|m|(θ) sin(|m|φ) for m <
///  0,
///    where ŷ_lm = sqrt((2l+1)/(4π) (l-m)!/(l+m)!) P_l^m(cos θ) WITHOUT the Condon–Shortley phase.
///    So ∫ Y_lm Y_l'm' dΩ = δ_ll' δ_mm' over the unit sphere (SHTOOLS "ortho", csphase = 1).
///  - Coefficient of (l, m) is at index l² + l + m; degree L has (L+1)² coefficients.
///  - A grain surface is r(θ,φ) = Σ c_lm Y_lm(θ,φ), in metres, in the grain's principal frame.
///
/// ŷ_lm is computed by the standard fully normalised three-term recurrences in double (Holmes &
/// Featherstone 2002, without their scaling: values that would underflow are below 1e-300 and
/// contribute nothing), stable to degree ≥ 150.

#include <span>
#include <vector>

namespace ct2dem::sh {

/// Number of coefficients of degree L: (L+1)².
constexpr int CoefficientCount(int degree) { return (degree + 1) * (degree + 1); }
/// Index of (l, m), -l ≤ m ≤ l.
constexpr int Index(int l, int m) { return l * l + l + m; }
/// Index of (l, m ≥ 0) in a triangular Legendre table: l(l+1)/2 + m.
constexpr int LegendreIndex(int l, int m) { return l * (l + 1) / 2 + m; }
/// Size of a triangular Legendre table of degree L.
constexpr int LegendreCount(int degree) { return (degree + 1) * (degree + 2) / 2; }

/// A direction given by its trigonometric values, so that repeated evaluations along fixed
/// directions (mesh vertices, ray grids) pay no trigonometric functions.
struct Direction {
  double cos_theta = 1, sin_theta = 0, cos_phi = 1, sin_phi = 0;
  /// From angles (rad).
  static Direction FromAngles(double theta, double phi);
  /// From a non-zero vector (need not be unit); φ = 0 on the z axis.
  static Direction FromVector(double x, double y, double z);
};

/// ŷ_lm(θ) for 0 ≤ m ≤ l ≤ L into `out` (size LegendreCount(L)), and if `dtheta` is not empty,
/// dŷ_lm/dθ too. Needs sin θ > 0 for the derivative (Gauss–Legendre nodes never hit a pole).
void NormalizedLegendre(int degree, double theta, std::span<double> out,
                        std::span<double> dtheta = {});

/// All (L+1)² real SH at (θ, φ) into `out`. Allocation-free.
void EvaluateBasis(int degree, double theta, double phi, std::span<double> out);

/// r(θ, φ) = Σ c Y; `coefficients` has at least (L+1)² entries.
///
/// Evaluation (this and the overloads below) is allocation-free and O(L²) per point with
/// ~5 flops per coefficient: the recurrence factors of ŷ_lm are tabulated once (immutable,
/// degree ≤ kTabulatedDegree; computed on the fly above), the Legendre values are consumed as
/// the recurrence runs up in l for each m (no table of ŷ), and cos mφ, sin mφ come from the
/// angle-addition recurrence. Against the previous evaluator (a ŷ table on the heap and two
/// square roots per (l, m)) it is ~4× faster at L = 20 (bench/shape/RESULTS.md, `shape_bench
/// --evaluator`).
double Evaluate(int degree, std::span<const double> coefficients, double theta, double phi);
/// r at a direction given by its trigonometric values.
double Evaluate(int degree, std::span<const double> coefficients, const Direction& direction);

/// r and its partial derivatives ∂r/∂θ, ∂r/∂φ at (θ, φ). At the poles (sin θ = 0) the
/// derivatives are reported as 0.
struct RadialSample {
  double r = 0, dr_dtheta = 0, dr_dphi = 0;
};
RadialSample EvaluateWithGradient(int degree, std::span<const double> coefficients, double theta,
                                  double phi);
RadialSample EvaluateWithGradient(int degree, std::span<const double> coefficients,
                                  const Direction& direction);

/// Degree up to which the Legendre recurrence factors are tabulated.
inline constexpr int kTabulatedDegree = 160;

/// Gauss–Legendre nodes x_i (ascending, in (-1, 1)) and weights w_i on [-1, 1], n ≥ 1.
/// Newton iteration on P_n, accurate to ~1e-15.
void GaussLegendre(int n, std::vector<double>& nodes, std::vector<double>& weights);

/// Volume and area of the star-shaped surface r(θ,φ) by Gauss–Legendre quadrature in cos θ and
/// the trapezoidal rule in φ (exact for trigonometric polynomials), with `n_theta` rings and
/// 2·n_theta points per ring. V = ∫ r³/3 dΩ; A = ∫ r sqrt(r² sin²θ + r_θ² sin²θ + r_φ²) dθ dφ.
/// For a band-limited r of degree L, n_theta ≥ 2L+2 makes the volume exact to round-off; the area
/// integrand is not polynomial, so the default takes 4L+8 rings (error < 1e-10 relative for the
/// smooth shapes tested).
struct SurfaceMeasures {
  double volume = 0;
  double area = 0;
  double min_radius = 0;  ///< smallest r on the grid (≤ 0 means the SH is not a valid surface)
};
SurfaceMeasures MeasureSurface(int degree, std::span<const double> coefficients, int n_theta = 0);

}  // namespace ct2dem::sh
