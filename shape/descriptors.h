#pragma once
/// @file Shape descriptors of an SH surface r(θ,φ) (star-shaped about the origin of the grain
/// frame), by quadrature on a Gauss–Legendre grid with exact SH derivatives.
///
/// Definitions (V volume, A area):
///  - sphericity Ψ = (36 π V²)^(1/3) / A (Wadell's true sphericity; 1 for a sphere).
///  - roundness: a 3-D, curvature-based extension of Wadell's roundness (mean radius of
///    curvature of the corners over the radius of the largest inscribed circle). At every point
///    of the surface take the largest principal curvature κ_max (convex = positive) and its radius
///    ρ = 1/κ_max; with r_in the radius of the largest sphere centred at the grain centroid that
///    fits inside (= min r(θ,φ) for a star-shaped surface),
///        roundness = (1/A) ∫_S min(1, ρ / r_in) dA,   with min(1, ·) = 1 where κ_max ≤ 0.
///    Smooth, rounded parts (ρ ≥ r_in) count fully, sharp corners and edges (ρ ≪ r_in) count
///    ρ/r_in. It is 1 for a sphere and for any shape whose curvature radius never drops below
///    r_in, tends to 0 for sharp-edged shapes, and like Wadell's index lies in (0, 1].
///    Curvatures come from the first and second fundamental forms of X(θ,φ) = r(θ,φ) u(θ,φ),
///    with r's derivatives from the SH expansion (no finite differences).

#include <span>
#include <vector>

#include "shape/sh_transform.h"

namespace ct2dem::shape {

/// Measures of an SH surface; units of r (m) unless noted.
struct SurfaceDescriptors {
  double volume = 0;      ///< ∫ r³/3 dΩ
  double area = 0;        ///< ∫ |X_θ × X_φ| dθ dφ
  double sphericity = 0;  ///< (36 π V²)^(1/3) / A
  double roundness = 0;   ///< see the file comment
  double min_radius = 0;  ///< min r on the grid (≤ 0: not a valid surface)
  double max_radius = 0;  ///< max r on the grid
};

/// Descriptors of r = Σ c Y using `grid` (a transform made with second derivatives, of degree ≥
/// the coefficients' degree). A grid of n_θ ≥ 2L + 8 rings integrates the volume exactly and the
/// area to ~1e-8 relative for smooth grains (tested against core's MeasureSurface).
SurfaceDescriptors DescribeSurface(std::span<const double> coefficients, const ShTransform& grid);

/// Per-node geometry of an SH surface on a grid, from GridFields.
struct CurvatureFields {
  std::vector<double> mean;        ///< mean curvature (κ1 + κ2)/2, convex > 0 (1/units of r)
  std::vector<double> max;         ///< largest principal curvature, convex > 0
  std::vector<double> cos_radial;  ///< cosine between the outward normal and the radial direction
  std::vector<double> area;        ///< area element of the node, w_i Δφ |X_θ × X_φ| / sin θ
};

/// Curvatures from the first and second fundamental forms of X = r(θ,φ) u(θ,φ).
CurvatureFields Curvatures(const GridFields& fields, const ShTransform& grid);

/// Rings of the descriptor grid recommended for degree L: max(2L + 8, 24).
int DescriptorRings(int degree);

}  // namespace ct2dem::shape
