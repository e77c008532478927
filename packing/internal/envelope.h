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
  /// Centres of the envelope boundary voxels (envelope voxels with an outside 6-neighbour), m;
  /// what EnvelopeDistances measures from. Filled by MeasureEnvelope only.
  std::vector<Eigen::Vector3d> boundary;
};

/// Measures the envelope of balls (x, r) closed by a probe of radius `probe`, on a grid of
/// spacing `voxel` (raised so the grid has at most `max_voxels`). `mesh` and `query` are the grain
/// surface (for distances; without a query the distances stay 0 and EnvelopeDistances can add
/// them later); `depth` (m) defines the interior, measured to ±√3 voxel. Needs at least one
/// ball. Envelope and union volumes are the same voxel sets as MeasureEnvelopeReference's.
EnvelopeMetrics MeasureEnvelope(const std::vector<Eigen::Vector3d>& x, const std::vector<double>& r,
                                double probe, double voxel, double depth, const TriangleMesh& mesh,
                                const MeshQuery* query, size_t max_voxels = 2'500'000);

/// The distance part of MeasureEnvelope, for metrics measured without a query: sets
/// `m.hausdorff` and `m.rms_distance` (m) from `m.boundary`, `m.voxel` and the grain surface.
void EnvelopeDistances(const TriangleMesh& mesh, const MeshQuery& query, EnvelopeMetrics& m);

/// The first implementation of MeasureEnvelope (full distance transforms for the outside set,
/// the interior depth and the surface → envelope distances; boundary not filled). Kept so that
/// tests can state the error of the faster one; not used by the stage.
EnvelopeMetrics MeasureEnvelopeReference(const std::vector<Eigen::Vector3d>& x,
                                         const std::vector<double>& r, double probe, double voxel,
                                         double depth, const TriangleMesh& mesh,
                                         const MeshQuery* query, size_t max_voxels = 2'500'000);

/// Squared Euclidean distance transform (in voxel units²) of a boolean grid [nz][ny][nx]: distance
/// from each voxel to the nearest `true` voxel (a large value when there is none).
std::vector<float> SquaredDistanceTransform(const std::vector<uint8_t>& seeds, int64_t nx,
                                            int64_t ny, int64_t nz);

}  // namespace ct2dem::packing::internal
