#pragma once
/// @file Envelope metrics of an agglomerate on a voxel grid (definitions in packing/packing.h).

#include <Eigen/Core>
#include <vector>

#include "core/shapes_schema.h"
#include "packing/internal/mesh_query.h"

namespace ct2dem::packing::internal {

/// What MeasureEnvelope returns.
struct EnvelopeMetrics {
  double voxel = 0;                    ///< m, grid spacing used
  double envelope_volume = 0;          ///< m³
  double union_volume = 0;             ///< m³, union of the balls
  double interior_volume = 0;          ///< m³, envelope deeper than `depth`
  double interior_solid_fraction = 0;  ///< ball-covered fraction of the interior (0 if empty)
  double hausdorff = 0;                ///< m
  double rms_distance = 0;             ///< m
};

/// Measures the envelope of balls (x, r) closed by a probe of radius `probe`, on a grid of
/// spacing `voxel` (raised so the grid has at most `max_voxels`). `mesh` and `query` are the grain
/// surface (for distances); `depth` (m) defines the interior. Needs at least one ball.
EnvelopeMetrics MeasureEnvelope(const std::vector<Eigen::Vector3d>& x, const std::vector<double>& r,
                                double probe, double voxel, double depth, const TriangleMesh& mesh,
                                const MeshQuery* query, size_t max_voxels = 2'500'000);

/// Squared Euclidean distance transform (in voxel units²) of a boolean grid [nz][ny][nx]: distance
/// from each voxel to the nearest `true` voxel (a large value when there is none).
std::vector<float> SquaredDistanceTransform(const std::vector<uint8_t>& seeds, int64_t nx,
                                            int64_t ny, int64_t nz);

}  // namespace ct2dem::packing::internal
