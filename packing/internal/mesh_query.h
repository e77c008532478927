#pragma once
/// @file Geometric queries on one closed grain surface (CGAL AABB tree + Side_of_triangle_mesh),
/// kept behind a pimpl so that only packing/mesh_query.cc includes CGAL.

#include <Eigen/Core>
#include <memory>
#include <string_view>

#include "core/shapes_schema.h"

namespace ct2dem::packing::internal {

/// Volume, area and bounding box of a mesh that passed CheckMesh.
struct MeshMeasures {
  double volume = 0;  ///< m³ (positive: outward orientation)
  double area = 0;    ///< m²
  Eigen::Vector3d lower = Eigen::Vector3d::Zero(), upper = Eigen::Vector3d::Zero();  ///< bbox, m
};

/// Checks that `mesh` is a closed, manifold, consistently and outward oriented triangle mesh
/// without self-intersections or degenerate faces. `what` names it in messages ("grain 17",
/// "a.stl"). Throws InvalidArgument("packing: <what>: ...") otherwise.
MeshMeasures CheckMesh(const TriangleMesh& mesh, std::string_view what);

/// Distance and inside queries on a checked mesh. Thread-safe for concurrent const queries.
class MeshQuery {
 public:
  /// Builds the AABB tree. Precondition: CheckMesh(mesh) passed.
  explicit MeshQuery(const TriangleMesh& mesh);
  ~MeshQuery();
  MeshQuery(const MeshQuery&) = delete;
  MeshQuery& operator=(const MeshQuery&) = delete;

  /// Closest point of the surface to `p`; returns the (unsigned) distance, m.
  double Closest(const Eigen::Vector3d& p, Eigen::Vector3d* closest) const;
  /// True when `p` is inside or on the surface.
  bool Inside(const Eigen::Vector3d& p) const;
  /// Signed distance to the surface, positive inside, m. `inward` (if not null) receives the unit
  /// direction of steepest increase of the signed distance (from the closest point into the solid).
  double SignedDistance(const Eigen::Vector3d& p, Eigen::Vector3d* inward = nullptr) const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace ct2dem::packing::internal
