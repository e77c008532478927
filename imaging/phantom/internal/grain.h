#pragma once
/// @file One phantom grain: its analytic shape (ellipsoid × SH perturbation), the band-limited SH
/// truth surface fitted to it, fast evaluation of that surface, and a cube-map table of its
/// radial function for the packing and the rasteriser. Lengths in voxels, at unit scale (the
/// packing scales a grain by `scale`, which multiplies every radius).

#include <array>
#include <cstdint>
#include <vector>

#include "imaging/phantom/internal/random.h"

namespace ct2dem::phantom::internal {

using Vec3 = std::array<double, 3>;
using Mat3 = std::array<double, 9>;  ///< row-major

/// Evaluates r(u) = Σ c_lm Y_lm(u) (core/sh_basis.h convention) at unit vectors without any
/// trigonometric call: cos θ = z, sin θ = √(x² + y²), cos mφ and sin mφ by complex products, and
/// the normalised Legendre recurrence with precomputed factors.
class ShEvaluator {
 public:
  explicit ShEvaluator(int degree);
  int degree() const { return degree_; }
  /// r at the unit vector (x, y, z) for coefficients `c` ((L+1)² values).
  double Eval(const double* c, double x, double y, double z) const;
  /// The coefficients reordered for EvalPacked: for m = 0..L, for l = m..L: (c_lm, c_l,−m), so
  /// the inner loop reads memory in order ((L+1)(L+2) values).
  std::vector<double> Pack(const std::vector<double>& c) const;
  /// Eval on Pack()ed coefficients; the same value, about twice as fast.
  double EvalPacked(const double* packed, double x, double y, double z) const;

 private:
  int degree_;
  std::vector<double> diag_, sub_, a_, b_;
  std::vector<double> am_, bm_;  // a_, b_ in the packed (m-major) order
};

/// The analytic radial function the truth is fitted to: an ellipsoid with semi-axes
/// (a, b, c) along the grain axes, times (1 + roughness · P(u)), P of unit RMS on the sphere.
struct AnalyticShape {
  Vec3 semi_axes{1, 1, 1};
  double roughness = 0;
  int perturbation_degree = 0;
  std::vector<double> perturbation;  ///< SH coefficients of P (degree perturbation_degree)

  /// r at the unit vector u (grain frame); `eval` must have degree perturbation_degree.
  double Radius(const ShEvaluator& eval, const Vec3& u) const;
};

/// Draws the shape of one grain of equivalent diameter `diameter` (voxels): axis ratios around
/// the means (clamped to [0.35, 1]), the ellipsoid scaled to that volume, and the perturbation.
AnalyticShape DrawShape(double diameter, double elongation, double flatness, double roughness,
                        int perturbation_degree, Rng& rng);

/// Projects `shape` on SH of degree L by Gauss–Legendre quadrature (3L rings, 6L points per
/// ring). Returns (L+1)² coefficients.
std::vector<double> FitSh(const AnalyticShape& shape, int degree);

/// Largest |r_SH − r_analytic| over `samples` Fibonacci directions (voxels).
double FitError(const AnalyticShape& shape, const std::vector<double>& coefficients, int degree,
                int samples);

/// Volume centroid of the SH solid in the grain frame by exact quadrature of ∫ r⁴/4 û dΩ / V
/// (the integrand has degree 4L+1: 2L+2 Gauss–Legendre rings and 4L+4 points per ring are exact).
Vec3 VolumeCentroid(const ShEvaluator& eval, const std::vector<double>& coefficients);

/// A uniformly random rotation (Shoemake 1992, from a uniform unit quaternion).
Mat3 RandomRotation(Rng& rng);

/// `n` directions of a Fibonacci sphere lattice (nearly uniform).
std::vector<Vec3> FibonacciSphere(int n);

/// The radial function of a grain in the WORLD frame (r(R^T u)) tabulated on a cube map of
/// 6 × n × n nodes (gnomonic coordinates u, v in [−1, 1] per face) and bilinearly interpolated.
/// `tolerance` bounds the interpolation error: (max Δ²_u + max Δ²_v)/8 over the table (the
/// bilinear error bound with discrete second differences for the derivatives), doubled, plus
/// float rounding. Callers that need the exact surface evaluate the SH when a point is within
/// `tolerance` of the tabulated radius.
class RadialTable {
 public:
  RadialTable() = default;
  /// Tabulates r for the coefficients `c` (grain frame) and `world_from_grain`.
  void Build(const ShEvaluator& eval, const std::vector<double>& c, const Mat3& world_from_grain,
             int n);
  /// Interpolated r in the direction of the non-zero world vector (x, y, z).
  double Lookup(double x, double y, double z) const {
    const double ax = x < 0 ? -x : x, ay = y < 0 ? -y : y, az = z < 0 ? -z : z;
    int face;
    double u, v;
    if (ax >= ay && ax >= az) {
      const double inv = 1.0 / ax;
      face = x > 0 ? 0 : 1;
      u = y * inv;
      v = z * inv;
    } else if (ay >= az) {
      const double inv = 1.0 / ay;
      face = y > 0 ? 2 : 3;
      u = x * inv;
      v = z * inv;
    } else {
      const double inv = 1.0 / az;
      face = z > 0 ? 4 : 5;
      u = x * inv;
      v = y * inv;
    }
    const double gi = (u + 1.0) * half_, gj = (v + 1.0) * half_;
    int i0 = static_cast<int>(gi), j0 = static_cast<int>(gj);
    if (i0 > n_ - 2) i0 = n_ - 2;
    if (j0 > n_ - 2) j0 = n_ - 2;
    const double fi = gi - i0, fj = gj - j0;
    const float* p = values_.data() + (static_cast<size_t>(face) * n_ + i0) * n_ + j0;
    return (1.0 - fi) * ((1.0 - fj) * p[0] + fj * p[1]) +
           fi * ((1.0 - fj) * p[n_] + fj * p[n_ + 1]);
  }
  double tolerance() const { return tolerance_; }
  double max_radius() const { return max_radius_; }  ///< ≥ every r (tolerance included)
  double min_radius() const { return min_radius_; }  ///< ≤ every r
  double max_tan() const { return max_tan_; }  ///< bound on tan(angle normal, radial direction)

 private:
  int n_ = 0;
  double half_ = 0;
  std::vector<float> values_;
  double tolerance_ = 0, max_radius_ = 0, min_radius_ = 0, max_tan_ = 0;
};

/// Everything the phantom knows about one grain.
struct Grain {
  double drawn_diameter = 0;                 ///< voxels, from the grading (unit scale)
  AnalyticShape shape;                       ///< unit scale
  std::vector<double> coefficients;          ///< truth SH, unit scale, voxels, grain frame
  std::vector<double> packed;                ///< the same, ShEvaluator::Pack()ed
  Mat3 rotation{1, 0, 0, 0, 1, 0, 0, 0, 1};  ///< world_from_grain
  RadialTable table;                         ///< world-oriented, unit scale
  double volume = 0, area = 0;  ///< unit scale, voxels³ / voxels², by sh::MeasureSurface
  Vec3 centroid_offset{};       ///< unit scale, grain frame: volume centroid − SH centre
  double fit_error = 0;         ///< unit scale, voxels
  std::vector<Vec3> coarse;     ///< world-oriented surface offsets at unit scale (packing)
  std::vector<Vec3> fine;       ///< denser, exact surface offsets (final checks)
  Vec3 centre{};                ///< voxel coordinates of the SH centre
  double scale = 1;             ///< radii are `scale` × the unit-scale ones

  /// Exact radius (voxels, at `scale`) in the world direction of the unit vector u.
  double ExactRadius(const ShEvaluator& eval, const Vec3& u) const;
  /// Fills `fine` with `count` exact surface offsets (unit scale, world-oriented).
  void MakeFineSamples(const ShEvaluator& eval, int count);
};

}  // namespace ct2dem::phantom::internal
