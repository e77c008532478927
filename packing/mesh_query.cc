// The only file of the packing stage that includes CGAL (its headers are slow to compile).
#include "packing/internal/mesh_query.h"

#include <CGAL/AABB_face_graph_triangle_primitive.h>
#include <CGAL/AABB_traits.h>
#include <CGAL/AABB_tree.h>
#include <CGAL/Exact_predicates_inexact_constructions_kernel.h>
#include <CGAL/Polygon_mesh_processing/measure.h>
#include <CGAL/Polygon_mesh_processing/polygon_soup_to_polygon_mesh.h>
#include <CGAL/Polygon_mesh_processing/self_intersections.h>
#include <CGAL/Side_of_triangle_mesh.h>
#include <CGAL/Surface_mesh.h>
#include <CGAL/boost/graph/helpers.h>
#include <fmt/format.h>

#include <cmath>
#include <vector>

#include "core/error.h"

namespace ct2dem::packing::internal {
namespace {

using Kernel = CGAL::Exact_predicates_inexact_constructions_kernel;
using Point = Kernel::Point_3;
using Mesh = CGAL::Surface_mesh<Point>;
using Primitive = CGAL::AABB_face_graph_triangle_primitive<Mesh>;
using Tree = CGAL::AABB_tree<CGAL::AABB_traits<Kernel, Primitive>>;
using SideOf = CGAL::Side_of_triangle_mesh<Mesh, Kernel, CGAL::Default, Tree>;
namespace pmp = CGAL::Polygon_mesh_processing;

Point ToPoint(const std::array<double, 3>& v) { return Point(v[0], v[1], v[2]); }

// Builds a Surface_mesh from a soup already known to be a consistently oriented manifold.
Mesh BuildMesh(const TriangleMesh& mesh) {
  std::vector<Point> points;
  points.reserve(mesh.vertices.size());
  for (const auto& v : mesh.vertices) points.push_back(ToPoint(v));
  std::vector<std::array<size_t, 3>> faces;
  faces.reserve(mesh.faces.size());
  for (const auto& f : mesh.faces) {
    faces.push_back(
        {static_cast<size_t>(f[0]), static_cast<size_t>(f[1]), static_cast<size_t>(f[2])});
  }
  Mesh out;
  pmp::polygon_soup_to_polygon_mesh(points, faces, out);
  return out;
}

}  // namespace

MeshMeasures CheckMesh(const TriangleMesh& mesh, std::string_view what) {
  auto fail = [&](const std::string& why) {
    return InvalidArgument(fmt::format("packing: {}: {}", what, why));
  };
  if (mesh.faces.size() < 4 || mesh.vertices.size() < 4) {
    throw fail(fmt::format("mesh has {} faces and {} vertices; a closed surface needs at least 4",
                           mesh.faces.size(), mesh.vertices.size()));
  }
  for (size_t i = 0; i < mesh.vertices.size(); ++i) {
    for (double c : mesh.vertices[i]) {
      if (!std::isfinite(c)) throw fail(fmt::format("vertex {} has a non-finite coordinate", i));
    }
  }
  const auto nv = static_cast<int64_t>(mesh.vertices.size());
  std::vector<std::array<size_t, 3>> soup;
  soup.reserve(mesh.faces.size());
  for (size_t i = 0; i < mesh.faces.size(); ++i) {
    const auto& f = mesh.faces[i];
    for (int32_t v : f) {
      if (v < 0 || v >= nv) throw fail(fmt::format("face {} refers to vertex {} of {}", i, v, nv));
    }
    if (f[0] == f[1] || f[1] == f[2] || f[0] == f[2]) {
      throw fail(fmt::format("face {} uses the same vertex twice (degenerate)", i));
    }
    soup.push_back(
        {static_cast<size_t>(f[0]), static_cast<size_t>(f[1]), static_cast<size_t>(f[2])});
  }
  if (!pmp::is_polygon_soup_a_polygon_mesh(soup)) {
    throw fail(
        "mesh is not a consistently oriented manifold surface (an edge is used twice in the same "
        "direction, by more than two faces, or a vertex is singular)");
  }
  Mesh m = BuildMesh(mesh);
  size_t border = 0;
  for (auto h : m.halfedges()) {
    if (m.is_border(h)) ++border;
  }
  if (border > 0) throw fail(fmt::format("mesh is open ({} border edges)", border));
  MeshMeasures out;
  for (auto f : m.faces()) {
    out.area += CGAL::to_double(pmp::face_area(f, m));
  }
  CGAL::Bbox_3 box = CGAL::bbox_3(m.points().begin(), m.points().end());
  out.lower = {box.xmin(), box.ymin(), box.zmin()};
  out.upper = {box.xmax(), box.ymax(), box.zmax()};
  const double scale = (out.upper - out.lower).norm();
  for (auto f : m.faces()) {
    if (CGAL::to_double(pmp::face_area(f, m)) <= 1e-24 * scale * scale) {
      throw fail(fmt::format("face {} has zero area (degenerate)", static_cast<size_t>(f)));
    }
  }
  if (pmp::does_self_intersect(m)) throw fail("mesh intersects itself");
  out.volume = CGAL::to_double(pmp::volume(m));
  if (out.volume < 0) {
    throw fail(
        fmt::format("mesh orientation is inverted (signed volume {:.6g} m³ < 0): faces must be "
                    "counter-clockwise seen from outside",
                    out.volume));
  }
  if (out.volume == 0) throw fail("mesh encloses no volume");
  return out;
}

struct MeshQuery::Impl {
  Mesh mesh;
  Tree tree;
  std::unique_ptr<SideOf> side;
};

MeshQuery::MeshQuery(const TriangleMesh& mesh) : impl_(std::make_unique<Impl>()) {
  impl_->mesh = BuildMesh(mesh);
  impl_->tree.insert(faces(impl_->mesh).first, faces(impl_->mesh).second, impl_->mesh);
  impl_->tree.build();
  impl_->tree.accelerate_distance_queries();
  impl_->side = std::make_unique<SideOf>(impl_->tree);
}

MeshQuery::~MeshQuery() = default;

double MeshQuery::Closest(const Eigen::Vector3d& p, Eigen::Vector3d* closest) const {
  const Point q(p.x(), p.y(), p.z());
  const Point c = impl_->tree.closest_point(q);
  Eigen::Vector3d cv(c.x(), c.y(), c.z());
  if (closest) *closest = cv;
  return (p - cv).norm();
}

bool MeshQuery::Inside(const Eigen::Vector3d& p) const {
  return (*impl_->side)(Point(p.x(), p.y(), p.z())) != CGAL::ON_UNBOUNDED_SIDE;
}

double MeshQuery::SignedDistance(const Eigen::Vector3d& p, Eigen::Vector3d* inward) const {
  Eigen::Vector3d c;
  const double d = Closest(p, &c);
  const bool inside = Inside(p);
  if (inward) {
    if (d > 0) {
      *inward = inside ? Eigen::Vector3d((p - c) / d) : Eigen::Vector3d((c - p) / d);
    } else {
      *inward = Eigen::Vector3d::Zero();
    }
  }
  return inside ? d : -d;
}

}  // namespace ct2dem::packing::internal
