#pragma once
/// @file Helpers of the shape tests: SH grains rasterised into label volumes, labels.h5 files.

#include <array>
#include <cstdint>
#include <filesystem>
#include <vector>

#include "core/labels_schema.h"

namespace ct2dem::shape::testing {

/// A grain to rasterise: r(θ,φ) = Σ c Y in the frame given by `rotation` (world_from_grain,
/// row-major) at `centre` (voxel units). Coefficients in voxels.
struct SyntheticGrain {
  uint32_t id = 1;
  std::vector<double> coefficients;
  std::array<double, 3> centre{};
  std::array<double, 9> rotation{1, 0, 0, 0, 1, 0, 0, 0, 1};
};

/// SH coefficients (in voxels) of a smooth random grain: mean radius `radius`, relative
/// perturbation amplitude decaying like l^-2 for 2 ≤ l ≤ `degree` (no l = 1 translation).
std::vector<double> RandomGrainCoefficients(int degree, double radius, double amplitude,
                                            uint64_t seed);

/// Labels [z][y][x] of `shape` (z, y, x) with each grain's voxels (voxel-centre rule).
/// If `gray` is not null it receives a partial-volume grey image (solid 1, pore 0, threshold
/// 0.5) from 4³ sub-samples per voxel.
std::vector<uint32_t> Rasterize(const std::array<uint64_t, 3>& shape,
                                const std::vector<SyntheticGrain>& grains,
                                std::vector<float>* gray = nullptr);

/// Writes a labels.h5 (provenance, /labels, grain table computed from the volume, optional
/// /gray with threshold 0.5). Voxel size `voxel` m, origin 0. /labels is stored as
/// CreateLabelVolume stores it (chunked 64³, shuffle + deflate 4); /gray as ct2dem-imaging stores
/// it (imaging/output.cc: chunks of min(64, extent), shuffle + deflate 1), or contiguous and
/// uncompressed with `contiguous_gray` (a layout the shape stage reads through H5Dread).
void WriteLabels(const std::filesystem::path& path, const std::array<uint64_t, 3>& shape,
                 const std::vector<uint32_t>& labels, double voxel,
                 const std::vector<float>* gray = nullptr, bool contiguous_gray = false);

}  // namespace ct2dem::shape::testing
