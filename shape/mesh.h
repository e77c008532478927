#pragma once
/// @file Closed triangle meshes of SH surfaces (vertices of a subdivided icosahedron moved to
/// r(θ,φ)), their checks (closed, outward, free of self-intersections) and measures (volume,
/// convex-hull volume). Meshes use core's TriangleMesh (counter-clockwise seen from outside).

#include <array>
#include <span>
#include <string>
#include <vector>

#include "core/shapes_schema.h"

namespace ct2dem::shape {

/// Unit-sphere icosahedron subdivided `level` times (each triangle split in 4, new vertices
/// projected to the sphere): 10·4^level + 2 vertices, 20·4^level faces, outward
/// counter-clockwise. 0 ≤ level ≤ 7, else InvalidArgument (--mesh-level).
TriangleMesh Icosphere(int level);

/// The mesh of r(θ,φ) = Σ c Y (degree L = sqrt(coefficients.size()) − 1): the vertices of
/// Icosphere(level) scaled to r along their direction. Units of r (m). The basis at the
/// vertices is tabulated once per (level, L) and shared between threads.
TriangleMesh BuildShMesh(std::span<const double> coefficients, int level);

/// Result of CheckMesh.
struct MeshCheck {
  bool closed = false;   ///< every edge is shared by exactly two faces, in opposite directions
  bool outward = false;  ///< signed volume > 0
  bool self_intersecting = false;  ///< CGAL does_self_intersect (only when asked)
  double volume = 0;               ///< signed volume (divergence theorem), units of the vertices³
  std::string problem;             ///< first problem found, "" when the mesh is good
  bool ok() const { return problem.empty(); }
};

/// Checks a mesh: closed and consistently oriented, outward, and (if `self_intersection`) free
/// of self-intersections by CGAL::Polygon_mesh_processing::does_self_intersect. Also rejects
/// out-of-range indices and degenerate (zero-area) faces.
/// `topology` = false skips the edge test (for meshes whose faces are known to be those of a
/// checked mesh, e.g. BuildShMesh's icosphere faces).
MeshCheck CheckMesh(const TriangleMesh& mesh, bool self_intersection = true, bool topology = true);

/// True if the mesh is a radial graph about the origin: every face, seen from the origin, turns
/// counter-clockwise (det[v0 v1 v2] > 0). For meshes built on an icosphere this implies that
/// every ray from the origin crosses the surface once, so the mesh cannot self-intersect; a
/// cheap sufficient test.
bool IsRadialGraph(const TriangleMesh& mesh);

/// Signed volume enclosed by a closed mesh (> 0 when outward).
double MeshVolume(const TriangleMesh& mesh);

/// Volume of the convex hull of `points` (CGAL convex_hull_3). 0 for fewer than 4 points or
/// coplanar points.
double ConvexHullVolume(const std::vector<std::array<double, 3>>& points);

}  // namespace ct2dem::shape
