#pragma once
/// @file Rasterisation of the packed grains (true labels by the voxel-centre rule, partial-volume
/// solid fraction by supersampling boundary voxels) and the µCT-like grey rendering.

#include <cstdint>
#include <vector>

#include "imaging/phantom/internal/grain.h"
#include "imaging/phantom/internal/packing.h"

namespace ct2dem::phantom::internal {

/// Volume dimensions in voxels.
struct Dims3 {
  int nx = 0, ny = 0, nz = 0;
  size_t count() const { return static_cast<size_t>(nx) * ny * nz; }
  size_t Index(int x, int y, int z) const { return (static_cast<size_t>(z) * ny + y) * nx + x; }
};

/// Labels (grain i gets id i + 1) by the voxel-centre rule on the exact SH surfaces, and the
/// solid fraction of every voxel (k³ supersampling of the voxels within a band around a
/// surface, using the cube-map tables). Parallel over slices, so deterministic. Returns the
/// number of voxel centres claimed by two grains (0 unless the grains overlap).
int64_t Rasterize(const std::vector<Grain>& grains, const Dims3& dims, const ShEvaluator& eval,
                  int supersampling, std::vector<uint32_t>& labels, std::vector<float>& fraction);

/// Grey-rendering parameters, in grey units and voxels.
struct GreyParameters {
  double pore = 0, solid = 0;  ///< nominal grey levels
  double blur = 0;             ///< Gaussian sigma, voxels
  double snr = 0;              ///< contrast / noise sigma; ≤ 0 = none
  double rings = 0;            ///< ring amplitude / contrast
  double cupping = 0;          ///< cupping amplitude / contrast
  int bits = 8;
  bool cylinder = true;  ///< field of view = circle of radius fov_radius around the axis
  double cx = 0, cy = 0, fov_radius = 0;
  uint64_t seed = 1;
};

/// Renders the fraction volume to quantised grey values (see phantom.h for the model).
std::vector<uint16_t> RenderGrey(const std::vector<float>& fraction, const Dims3& dims,
                                 const GreyParameters& p);

/// Separable Gaussian blur of a volume in place (sigma in voxels, kernel radius ⌈3σ⌉, borders
/// replicated). OpenMP over lines.
void GaussianBlur(std::vector<float>& volume, const Dims3& dims, double sigma);

}  // namespace ct2dem::phantom::internal
