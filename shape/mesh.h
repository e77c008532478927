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

/// True if the closed mesh is a radial graph about the origin: every face, seen from the origin,
/// turns counter-clockwise (det[v0 v1 v2] > 0), and the faces' solid angles add up to 4π (the
/// mesh winds once around the origin). O(F), ~0.1 ms for 5 120 faces.
///
/// Why this rules out self-intersection (so CGAL's does_self_intersect is optional). Let M be a
/// closed, consistently oriented mesh (CheckMesh; for BuildShMesh the icosphere's connectivity,
/// checked once per level) and f(p) = p/|p| its radial projection onto the unit sphere S².
///  1. det > 0 on a face means the origin is not in the face's plane and f maps the face
///     homeomorphically, orientation-preserving, onto a spherical triangle.
///  2. Across an edge the two faces have opposite edge directions; both being positive, their
///     images lie on opposite sides of the edge's arc, so f is a local homeomorphism there.
///     Around a vertex the images of its fan wind w ≥ 1 times about the vertex's image: f is a
///     branched covering of S², with branch points only at vertices with w > 1.
///  3. Its degree d (sheets over every point) is the total covered solid angle over 4π, and a
///     branch point's w is at most d. So d = 1 leaves no branch point: f is a bijection (and M
///     has genus 0, as Riemann–Hurwitz 2 − 2g = 2d − Σ (w_p − 1) then requires).
///  4. Two distinct points of M at the same place in space would have the same image under f,
///     so an M with d = 1 is embedded: no self-intersections, every ray from the origin crosses
///     it exactly once (star-shaped about the origin).
/// For BuildShMesh meshes (vertex i = r_i u_i on the icosphere's directions) det[v0 v1 v2] =
/// r0 r1 r2 det[u0 u1 u2], so the test passes whenever all r_i > 0 and fails where the surface
/// folds through the origin. The test is sufficient, not necessary: a mesh may fail it (a face
/// turned away from the origin) yet not intersect itself; such grains are rejected as not
/// meshable rather than written with a fold. tests/shape/descriptors_test.cc
/// (Mesh.RadialGraphTestCatchesFoldsAndAgreesWithCgal) checks that CGAL finds no intersection in
/// a sample of meshes that pass, and that folded meshes fail.
bool IsRadialGraph(const TriangleMesh& mesh);

/// IsRadialGraph for a mesh of BuildShMesh(·, level), in O(V + F) without trigonometry: its
/// faces must be the level's icosphere faces and every vertex r_i u_i must have r_i > 0 (u_i
/// the icosphere direction) and every face det[v0 v1 v2] > 0. Then the radial projection of the
/// mesh is the icosphere's own spherical triangulation, which covers the sphere exactly once, so
/// the covering degree is 1 without summing solid angles; the same conclusion as IsRadialGraph
/// (which tests/shape checks against it). False for any other mesh.
bool IsRadialShMesh(const TriangleMesh& mesh, int level);

/// IsRadialShMesh for a mesh whose faces are known to be the level's icosphere faces (as
/// BuildShMesh(·, level) returns them): the same answer without comparing the 20 · 4^level
/// faces again (FinishRecord; ~0.5 % of the whole command's CPU at level 4).
bool IsRadialShMeshOnIcosphere(const TriangleMesh& mesh, int level);

/// Signed volume enclosed by a closed mesh (> 0 when outward).
double MeshVolume(const TriangleMesh& mesh);

/// Convexity V/V_hull of a BuildShMesh mesh of icosphere level `mesh_level`, from its coarser
/// level `hull_level` (≤ mesh_level): the first 10·4^hull_level + 2 vertices of a level-k
/// icosphere are those of every coarser level, so the level-`hull_level` mesh is a sub-mesh with
/// the same vertices. Both V and V_hull are taken on that sub-mesh, so the chord error of the
/// coarse polyhedron (inscribed in the surface) enters both and mostly cancels. The hull costs
/// ~4× less per level dropped; the convexity error this introduces against the full-level hull
/// is measured in bench/shape/RESULTS.md. Returns min(1, V / V_hull), 0 for a degenerate hull.
/// Throws InvalidArgument for levels outside 0..7, hull_level > mesh_level, or a mesh whose size
/// is not that of the level.
double ShMeshConvexity(const TriangleMesh& mesh, int mesh_level, int hull_level);

/// Volume of the convex hull of `points` (CGAL convex_hull_3). 0 for fewer than 4 points or
/// coplanar points.
double ConvexHullVolume(const std::vector<std::array<double, 3>>& points);

/// Volume of the convex hull of `points` by an incremental (quickhull-style) hull in double
/// precision, ~4-6x faster than ConvexHullVolume for the 642 points of a level-3 SH mesh. Points
/// within 1e-10 × the cloud's extent of a face are taken as on it, so the volume agrees with
/// ConvexHullVolume to ~1e-10 relative (tests/shape/descriptors_test.cc); nearly degenerate
/// clouds and any round-off inconsistency fall back to ConvexHullVolume. Deterministic (depends
/// on the points and their order only). Used by ShMeshConvexity.
double FastConvexHullVolume(const std::vector<std::array<double, 3>>& points);

}  // namespace ct2dem::shape
