#pragma once
/// @file Spherical-harmonic analysis and synthesis on a Gauss–Legendre grid (FFTW in φ, Legendre
/// sums in θ), and regularised least squares for scattered samples. Convention of
/// core/sh_basis.h: real orthonormal Y_lm, index l² + l + m, cos ↔ m > 0, sin ↔ m < 0.
///
/// Grid: n_θ rings at θ_i = arccos(x_i) (x_i the Gauss–Legendre nodes, ascending, so θ descends
/// from near π to near 0), n_φ = 2 n_θ points per ring at φ_j = 2π j / n_φ. Samples are stored
/// ring-major: value (i, j) at i·n_φ + j. With n_θ ≥ L + 1 the discrete inner product is exact
/// for products of two functions of degree ≤ L, so analysis is the exact inverse of synthesis
/// for band-limited data (up to round-off).

#include <memory>
#include <span>
#include <vector>

namespace ct2dem::shape {

/// Fields synthesised on the grid, with the derivatives needed for curvature.
struct GridFields {
  std::vector<double> r, r_t, r_p, r_tt, r_tp, r_pp;  ///< r, ∂θ, ∂φ, ∂θθ, ∂θφ, ∂φφ; ring-major
};

/// Precomputed grid, Legendre tables and FFTW plans for one (degree, n_θ). Immutable after
/// construction, so one object can be shared by all threads (FFTW's execute functions with new
/// arrays are thread-safe; planning is serialised internally).
class ShTransform {
 public:
  /// `degree` L ≥ 0; `n_theta` ≥ L + 1 (0 = L + 1). Throws InvalidArgument otherwise.
  /// `with_second_derivatives` tabulates d²ŷ/dθ² too (needed by SynthesizeFields).
  explicit ShTransform(int degree, int n_theta = 0, bool with_second_derivatives = false);
  ~ShTransform();
  ShTransform(const ShTransform&) = delete;
  ShTransform& operator=(const ShTransform&) = delete;

  int degree() const { return degree_; }
  int n_theta() const { return n_theta_; }
  int n_phi() const { return n_phi_; }
  size_t size() const { return static_cast<size_t>(n_theta_) * static_cast<size_t>(n_phi_); }
  /// Colatitude of ring i (rad).
  double theta(int i) const { return theta_[static_cast<size_t>(i)]; }
  /// Azimuth of point j of a ring (rad).
  double phi(int j) const;
  /// Gauss–Legendre weight of ring i (in cos θ); Σ w_i = 2.
  double weight(int i) const { return weight_[static_cast<size_t>(i)]; }

  /// Coefficients (L+1)² of the samples (size() values, ring-major): c_lm = Σ w_i Δφ r Y_lm.
  std::vector<double> Analyze(std::span<const double> samples) const;
  /// r on the grid from coefficients of degree ≤ L (coefficients.size() = (l+1)² for some l ≤ L,
  /// missing ones are zero).
  std::vector<double> Synthesize(std::span<const double> coefficients) const;
  /// r and its first and second derivatives on the grid. Needs with_second_derivatives.
  GridFields SynthesizeFields(std::span<const double> coefficients) const;
  /// Area-weighted RMS over the sphere, sqrt(Σ w_i Δφ v² / 4π), of ring-major values.
  double WeightedRms(std::span<const double> values) const;

 private:
  struct Plans;
  int degree_, n_theta_, n_phi_;
  bool second_;
  std::vector<double> theta_, weight_;
  std::vector<double> p_, dp_, ddp_;  ///< [ring][LegendreIndex] tables of ŷ, dŷ/dθ, d²ŷ/dθ²
  std::unique_ptr<Plans> plans_;
};

/// Regularised least-squares fit of r(θ_k, φ_k) = Σ c Y at scattered samples: minimises
/// Σ_k (r_k − Σ c Y)² + λ Σ_lm l²(l+1)² c_lm², where λ = `lambda` · N / (4π) so that the
/// penalty's weight does not depend on the number of samples (it approximates
/// λ ∫ |Δ_S r|² dΩ against ∫ (r − r_fit)² dΩ ⋅ N/4π). Solved by Cholesky (Eigen LDLT) of the
/// normal equations. Throws InvalidArgument when the sizes differ or N < (L+1)² with λ = 0.
std::vector<double> FitLeastSquares(int degree, std::span<const double> theta,
                                    std::span<const double> phi, std::span<const double> r,
                                    double lambda = 0.0);

}  // namespace ct2dem::shape
