#pragma once
/// @file Schema `ct2dem/truth` (truth.h5), the exact ground truth written by ct2dem-phantom.
///
/// Layout:
///   /labels, /grains/...   as in labels.h5 (labels_schema.h): the true grains, voxelised by the
///                          voxel-centre rule (a voxel belongs to the grain whose surface contains
///                          its centre)
///   /truth/id                  uint32 [N]  (same ids as /labels)
///   /truth/centroid            double [N][3] m, world: the origin of the grain frame (the SH
///                              expansion centre; equal to the analytic centroid to round-off is
///                              NOT guaranteed — see /truth/volume_centroid)
///   /truth/volume_centroid     double [N][3] m, world: the analytic centroid of the solid
///   /truth/rotation            double [N][3][3] world_from_grain, row-major: p_world =
///                              centroid + R · p_grain
///   /truth/volume              double [N] m³, by quadrature of the SH surface
///   /truth/area                double [N] m², by quadrature of the SH surface
///   /truth/equivalent_diameter double [N] m, (6 V / π)^(1/3)
///   /truth/semi_axes           double [N][3] m, the ellipsoid semi-axes before perturbation
///   /sh/coefficients           double [N][(L+1)²] r(θ,φ) in the grain frame (m), convention of
///                              core/sh_basis.h; attribute `degree` = L
///   /slices (optional)         uint8|uint16 [z][y][x] the rendered grey volume
/// Root attribute `solid_fraction` (in the container) and the provenance attributes.

#include <array>
#include <cstdint>
#include <string_view>
#include <vector>

#include "core/h5.h"
#include "core/provenance.h"

namespace ct2dem {

inline constexpr std::string_view kTruthSchema = "ct2dem/truth";
inline constexpr SchemaVersion kTruthVersion{1, 0};

/// One true grain.
struct TruthGrain {
  uint32_t id = 0;
  std::array<double, 3> centroid{};                           ///< m, world, SH expansion centre
  std::array<double, 3> volume_centroid{};                    ///< m, world, centroid of the solid
  std::array<double, 9> rotation{1, 0, 0, 0, 1, 0, 0, 0, 1};  ///< world_from_grain, row-major
  double volume = 0;                                          ///< m³
  double area = 0;                                            ///< m²
  double equivalent_diameter = 0;                             ///< m
  std::array<double, 3> semi_axes{};                          ///< m
  std::vector<double> coefficients;                           ///< (L+1)² SH coefficients of r (m)
};

/// Writes /truth and /sh (degree L = the largest of the grains; shorter sets are zero-padded).
void WriteTruthGrains(h5::Group& root, const std::vector<TruthGrain>& grains);
/// Reads /truth and /sh.
std::vector<TruthGrain> ReadTruthGrains(const h5::Group& root, int* degree = nullptr);

}  // namespace ct2dem
