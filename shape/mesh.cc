#include "shape/mesh.h"

#include <CGAL/Exact_predicates_inexact_constructions_kernel.h>
#include <CGAL/Polygon_mesh_processing/self_intersections.h>
#include <CGAL/Surface_mesh.h>
#include <CGAL/convex_hull_3.h>
#include <fmt/format.h>

#include <Eigen/Dense>
#include <algorithm>
#include <cmath>
#include <map>
#include <memory>
#include <mutex>
#include <numbers>
#include <unordered_map>

#include "core/error.h"
#include "core/sh_basis.h"

namespace ct2dem::shape {
namespace {

using Kernel = CGAL::Exact_predicates_inexact_constructions_kernel;
using Point = Kernel::Point_3;
using SurfaceMesh = CGAL::Surface_mesh<Point>;

using Vec3 = std::array<double, 3>;

Vec3 Normalized(Vec3 v) {
  const double n = std::sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2]);
  return {v[0] / n, v[1] / n, v[2] / n};
}

double Det(const Vec3& a, const Vec3& b, const Vec3& c) {
  return a[0] * (b[1] * c[2] - b[2] * c[1]) - a[1] * (b[0] * c[2] - b[2] * c[0]) +
         a[2] * (b[0] * c[1] - b[1] * c[0]);
}

TriangleMesh BuildIcosphere(int level) {
  const double t = (1.0 + std::sqrt(5.0)) / 2.0;
  TriangleMesh m;
  const Vec3 base[12] = {{-1, t, 0},  {1, t, 0},  {-1, -t, 0}, {1, -t, 0}, {0, -1, t},  {0, 1, t},
                         {0, -1, -t}, {0, 1, -t}, {t, 0, -1},  {t, 0, 1},  {-t, 0, -1}, {-t, 0, 1}};
  for (const Vec3& v : base) m.vertices.push_back(Normalized(v));
  m.faces = {{0, 11, 5},  {0, 5, 1},  {0, 1, 7},  {0, 7, 10}, {0, 10, 11}, {1, 5, 9}, {5, 11, 4},
             {11, 10, 2}, {10, 7, 6}, {7, 1, 8},  {3, 9, 4},  {3, 4, 2},   {3, 2, 6}, {3, 6, 8},
             {3, 8, 9},   {4, 9, 5},  {2, 4, 11}, {6, 2, 10}, {8, 6, 7},   {9, 8, 1}};
  for (int k = 0; k < level; ++k) {
    std::unordered_map<uint64_t, int32_t> midpoint;
    auto mid = [&](int32_t a, int32_t b) {
      const uint64_t key =
          (static_cast<uint64_t>(std::min(a, b)) << 32) | static_cast<uint64_t>(std::max(a, b));
      auto it = midpoint.find(key);
      if (it != midpoint.end()) return it->second;
      const Vec3& p = m.vertices[static_cast<size_t>(a)];
      const Vec3& q = m.vertices[static_cast<size_t>(b)];
      m.vertices.push_back(Normalized({p[0] + q[0], p[1] + q[1], p[2] + q[2]}));
      const auto id = static_cast<int32_t>(m.vertices.size() - 1);
      midpoint.emplace(key, id);
      return id;
    };
    std::vector<std::array<int32_t, 3>> faces;
    faces.reserve(m.faces.size() * 4);
    for (const auto& f : m.faces) {
      const int32_t a = mid(f[0], f[1]), b = mid(f[1], f[2]), c = mid(f[2], f[0]);
      faces.push_back({f[0], a, c});
      faces.push_back({f[1], b, a});
      faces.push_back({f[2], c, b});
      faces.push_back({a, b, c});
    }
    m.faces = std::move(faces);
  }
  return m;
}

// The basis at the icosphere vertices, [vertex][coefficient], is tabulated once per (level,
// degree) while the table stays under kMaxBasisValues doubles (32 MB; e.g. level 4 up to
// degree 40): a tabulated product is ~2× faster than evaluating (bench/shape, --evaluator).
// Above that (level 5 at degree 100 would need 835 MB) each vertex is evaluated with core's
// allocation-free evaluator from its cached direction.
constexpr size_t kMaxBasisValues = size_t{4} << 20;

struct MeshBasis {
  TriangleMesh sphere;
  std::vector<sh::Direction> directions;
  /// The icosphere is symmetric under each reflection of a coordinate, exactly in floating
  /// point (its 12 base vertices are (±1, ±t, 0), (0, ±1, ±t), (±t, 0, ±1), and a normalised
  /// midpoint of reflected vertices is the reflected one): the vertices fall into orbits of the
  /// group g ∈ {0..7} (bit a of g: coordinate a negated). orbit[i][g] is the image of the orbit's
  /// representative under g (an orbit on a coordinate plane repeats vertices). Every real SH is
  /// even or odd under each reflection (x → −x: (−1)^m for m ≥ 0, (−1)^(|m|+1) for m < 0; y → −y:
  /// −1 for m < 0; z → −z: (−1)^(l+|m|)), so its class c ∈ {0..7} (bit a: odd under reflection
  /// a) gives Y(g u) = (−1)^popcount(g & c) Y(u). The basis is tabulated at the representatives
  /// only, the columns grouped by class, and r(g u) = Σ_c (−1)^popcount(g & c) S_c(u) with S_c
  /// the product over class c's columns (an 8-point Walsh–Hadamard transform): ~1/8 of the full
  /// table to stream from memory per mesh (1/4 of the earlier antipodal halving's; the sums
  /// split differently, so vertices differ from that one's in the last bits).
  std::vector<std::array<int32_t, 8>> orbit;
  /// [representative][coefficient], class 0's columns first, then class 1's, …; column k of the
  /// table is coefficient column_index[k]. Empty when not tabulated.
  Eigen::MatrixXd basis;
  std::array<Eigen::Index, 9> class_start{};
  std::vector<int> column_index;
};

// The orbits of a vertex set under the reflections of the coordinates; empty if some image is
// not in the set (then the full evaluation is used).
std::vector<std::array<int32_t, 8>> ReflectionOrbits(const std::vector<Vec3>& v) {
  std::map<Vec3, int32_t> index;
  for (size_t i = 0; i < v.size(); ++i) index.emplace(v[i], static_cast<int32_t>(i));
  std::vector<std::array<int32_t, 8>> orbits;
  std::vector<bool> done(v.size(), false);
  for (size_t i = 0; i < v.size(); ++i) {
    if (done[i]) continue;
    std::array<int32_t, 8> o{};
    for (int g = 0; g < 8; ++g) {
      Vec3 w = v[i];
      for (int a = 0; a < 3; ++a) {
        if (g & (1 << a)) w[static_cast<size_t>(a)] = -w[static_cast<size_t>(a)];
      }
      auto it = index.find(w);
      if (it == index.end()) return {};
      o[static_cast<size_t>(g)] = it->second;
      done[static_cast<size_t>(it->second)] = true;
    }
    orbits.push_back(o);
  }
  return orbits;
}

// Class of the real SH (l, m) under the coordinate reflections (bit a set: odd under a).
int ReflectionClass(int l, int m) {
  const int am = std::abs(m);
  const bool odd_x = m >= 0 ? (am % 2 == 1) : (am % 2 == 0);
  const bool odd_y = m < 0;
  const bool odd_z = (l + am) % 2 == 1;
  return (odd_x ? 1 : 0) | (odd_y ? 2 : 0) | (odd_z ? 4 : 0);
}

const MeshBasis& GetMeshBasis(int level, int degree) {
  static std::mutex mutex;
  static std::map<std::pair<int, int>, std::unique_ptr<MeshBasis>> cache;
  std::lock_guard lock(mutex);
  const size_t nv = 10 * (size_t{1} << (2 * level)) + 2;
  const int nc = sh::CoefficientCount(degree);
  const bool tabulate = nv * static_cast<size_t>(nc) <= kMaxBasisValues;
  auto& slot = cache[{level, tabulate ? degree : -1}];
  if (!slot) {
    auto b = std::make_unique<MeshBasis>();
    b->sphere = BuildIcosphere(level);
    // Checked once here, so meshes built on these faces need no edge test of their own.
    const MeshCheck check = CheckMesh(b->sphere, false, true);
    if (!check.ok())
      throw Error("shape: icosphere level " + std::to_string(level) + ": " + check.problem);
    for (const Vec3& u : b->sphere.vertices) {
      b->directions.push_back(sh::Direction::FromVector(u[0], u[1], u[2]));
    }
    if (tabulate) b->orbit = ReflectionOrbits(b->sphere.vertices);
    if (tabulate && !b->orbit.empty()) {
      for (int c = 0; c < 8; ++c) {
        b->class_start[static_cast<size_t>(c)] = static_cast<Eigen::Index>(b->column_index.size());
        for (int l = 0; l <= degree; ++l) {
          for (int m = -l; m <= l; ++m) {
            if (ReflectionClass(l, m) == c) b->column_index.push_back(sh::Index(l, m));
          }
        }
      }
      b->class_start[8] = nc;
      b->basis.resize(static_cast<Eigen::Index>(b->orbit.size()), nc);
      std::vector<double> y(static_cast<size_t>(nc)), yg(static_cast<size_t>(nc));
      auto angles = [](const Vec3& u, double& theta, double& phi) {
        theta = std::acos(std::clamp(u[2], -1.0, 1.0));
        phi = std::atan2(u[1], u[0]);
      };
      for (size_t i = 0; i < b->orbit.size(); ++i) {
        const Vec3& u = b->sphere.vertices[static_cast<size_t>(b->orbit[i][0])];
        double theta, phi;
        angles(u, theta, phi);
        sh::EvaluateBasis(degree, theta, phi, y);
        for (Eigen::Index k = 0; k < nc; ++k) {
          b->basis(static_cast<Eigen::Index>(i), k) =
              y[static_cast<size_t>(b->column_index[static_cast<size_t>(k)])];
        }
      }
      // The classes checked once against the basis at a generic direction and its images.
      const Vec3 u0 = Normalized({0.31, 0.52, 0.79});
      double theta, phi;
      angles(u0, theta, phi);
      sh::EvaluateBasis(degree, theta, phi, y);
      for (int a = 0; a < 3; ++a) {
        Vec3 w = u0;
        w[static_cast<size_t>(a)] = -w[static_cast<size_t>(a)];
        angles(w, theta, phi);
        sh::EvaluateBasis(degree, theta, phi, yg);
        for (int l = 0; l <= degree; ++l) {
          for (int m = -l; m <= l; ++m) {
            const auto k = static_cast<size_t>(sh::Index(l, m));
            const double sign = (ReflectionClass(l, m) >> a) & 1 ? -1.0 : 1.0;
            if (std::abs(yg[k] - sign * y[k]) > 1e-9 * (1 + std::abs(y[k]))) {
              throw Error(fmt::format("shape: Y_{},{} is not of reflection class {}", l, m,
                                      ReflectionClass(l, m)));
            }
          }
        }
      }
    }
    slot = std::move(b);
  }
  return *slot;
}

void CheckLevel(int level) {
  if (level < 0 || level > 7) {
    throw InvalidArgument(fmt::format("shape: --mesh-level {} is outside 0..7", level));
  }
}

}  // namespace

TriangleMesh Icosphere(int level) {
  CheckLevel(level);
  return BuildIcosphere(level);
}

TriangleMesh BuildShMesh(std::span<const double> coefficients, int level) {
  CheckLevel(level);
  const int degree = static_cast<int>(std::lround(std::sqrt(coefficients.size()))) - 1;
  if (degree < 0 || static_cast<size_t>(sh::CoefficientCount(degree)) != coefficients.size()) {
    throw InvalidArgument(
        fmt::format("shape: {} is not a number of SH coefficients", coefficients.size()));
  }
  const MeshBasis& b = GetMeshBasis(level, degree);
  Eigen::Map<const Eigen::VectorXd> c(coefficients.data(),
                                      static_cast<Eigen::Index>(coefficients.size()));
  Eigen::VectorXd r(static_cast<Eigen::Index>(b.sphere.vertices.size()));
  if (b.basis.size() > 0) {
    const auto reps = static_cast<Eigen::Index>(b.orbit.size());
    Eigen::VectorXd cc(static_cast<Eigen::Index>(b.column_index.size()));
    for (Eigen::Index k = 0; k < cc.size(); ++k) {
      cc(k) = c(b.column_index[static_cast<size_t>(k)]);
    }
    Eigen::Matrix<double, Eigen::Dynamic, 8> s(reps, 8);
    for (int cl = 0; cl < 8; ++cl) {
      const Eigen::Index first = b.class_start[static_cast<size_t>(cl)];
      const Eigen::Index count = b.class_start[static_cast<size_t>(cl) + 1] - first;
      if (count > 0) {
        s.col(cl).noalias() = b.basis.middleCols(first, count) * cc.segment(first, count);
      } else {
        s.col(cl).setZero();
      }
    }
    for (Eigen::Index i = 0; i < reps; ++i) {
      // r(g u) = Σ_c (−1)^popcount(g & c) S_c: the Walsh–Hadamard transform in three stages.
      std::array<double, 8> h;
      for (int cl = 0; cl < 8; ++cl) h[static_cast<size_t>(cl)] = s(i, cl);
      for (size_t bit = 1; bit < 8; bit <<= 1) {
        for (size_t j = 0; j < 8; ++j) {
          if (j & bit) continue;
          const double p = h[j], q = h[j | bit];
          h[j] = p + q;
          h[j | bit] = p - q;
        }
      }
      // An orbit on a coordinate plane names a vertex more than once: the first image sets it.
      const std::array<int32_t, 8>& o = b.orbit[static_cast<size_t>(i)];
      for (size_t g = 8; g-- > 0;) r(o[g]) = h[g];
    }
  } else {
    for (size_t i = 0; i < b.directions.size(); ++i) {
      r(static_cast<Eigen::Index>(i)) = sh::Evaluate(degree, coefficients, b.directions[i]);
    }
  }
  TriangleMesh m;
  m.faces = b.sphere.faces;
  m.vertices.resize(b.sphere.vertices.size());
  for (size_t i = 0; i < m.vertices.size(); ++i) {
    const Vec3& u = b.sphere.vertices[i];
    const double ri = r(static_cast<Eigen::Index>(i));
    m.vertices[i] = {ri * u[0], ri * u[1], ri * u[2]};
  }
  return m;
}

double MeshVolume(const TriangleMesh& mesh) {
  double v = 0;
  for (const auto& f : mesh.faces) {
    v += Det(mesh.vertices[static_cast<size_t>(f[0])], mesh.vertices[static_cast<size_t>(f[1])],
             mesh.vertices[static_cast<size_t>(f[2])]);
  }
  return v / 6.0;
}

bool IsRadialGraph(const TriangleMesh& mesh) {
  double solid_angle = 0;
  for (const auto& f : mesh.faces) {
    const Vec3& a = mesh.vertices[static_cast<size_t>(f[0])];
    const Vec3& b = mesh.vertices[static_cast<size_t>(f[1])];
    const Vec3& c = mesh.vertices[static_cast<size_t>(f[2])];
    const double det = Det(a, b, c);
    if (!(det > 0)) return false;
    // Van Oosterom & Strackee (1983): tan(Ω/2) = det / (|a||b||c| + (a·b)|c| + (a·c)|b| +
    // (b·c)|a|); with det > 0, Ω = 2 atan2(det, ·) ∈ (0, 2π).
    auto dot = [](const Vec3& p, const Vec3& q) { return p[0] * q[0] + p[1] * q[1] + p[2] * q[2]; };
    const double la = std::sqrt(dot(a, a)), lb = std::sqrt(dot(b, b)), lc = std::sqrt(dot(c, c));
    const double denom = la * lb * lc + dot(a, b) * lc + dot(a, c) * lb + dot(b, c) * la;
    solid_angle += 2 * std::atan2(det, denom);
  }
  // The total is 4π times the covering degree (an integer ≥ 1): test it against 4π ± 2π.
  return !mesh.faces.empty() && std::abs(solid_angle - 4 * std::numbers::pi) < 2 * std::numbers::pi;
}

bool IsRadialShMesh(const TriangleMesh& mesh, int level) {
  CheckLevel(level);
  if (mesh.faces != GetMeshBasis(level, 0).sphere.faces) return false;
  return IsRadialShMeshOnIcosphere(mesh, level);
}

bool IsRadialShMeshOnIcosphere(const TriangleMesh& mesh, int level) {
  CheckLevel(level);
  const TriangleMesh& sphere = GetMeshBasis(level, 0).sphere;
  if (mesh.vertices.size() != sphere.vertices.size() || mesh.faces.size() != sphere.faces.size()) {
    return false;
  }
  for (size_t i = 0; i < mesh.vertices.size(); ++i) {
    const Vec3& v = mesh.vertices[i];
    const Vec3& u = sphere.vertices[i];
    // v = r u exactly by construction; r > 0 is the sign of v·u.
    if (!(v[0] * u[0] + v[1] * u[1] + v[2] * u[2] > 0)) return false;
  }
  for (const auto& f : mesh.faces) {
    if (!(Det(mesh.vertices[static_cast<size_t>(f[0])], mesh.vertices[static_cast<size_t>(f[1])],
              mesh.vertices[static_cast<size_t>(f[2])]) > 0)) {
      return false;
    }
  }
  return true;
}

MeshCheck CheckMesh(const TriangleMesh& mesh, bool self_intersection, bool topology) {
  MeshCheck out;
  const auto nv = static_cast<int64_t>(mesh.vertices.size());
  if (mesh.faces.empty()) {
    out.problem = "mesh has no faces";
    return out;
  }
  if (topology) {
    // Directed edges: a closed, consistently oriented 2-manifold has each undirected edge exactly
    // twice, once in each direction.
    std::vector<std::pair<uint64_t, int>> edges;
    edges.reserve(mesh.faces.size() * 3);
    for (size_t fi = 0; fi < mesh.faces.size(); ++fi) {
      const auto& f = mesh.faces[fi];
      for (int k = 0; k < 3; ++k) {
        const int64_t a = f[static_cast<size_t>(k)], b = f[static_cast<size_t>((k + 1) % 3)];
        if (a < 0 || a >= nv || b < 0 || b >= nv) {
          out.problem =
              fmt::format("face {} refers to vertex {} of {}", fi, a < 0 || a >= nv ? a : b, nv);
          return out;
        }
        if (a == b) {
          out.problem = fmt::format("face {} repeats vertex {}", fi, a);
          return out;
        }
        const uint64_t lo = static_cast<uint64_t>(std::min(a, b)),
                       hi = static_cast<uint64_t>(std::max(a, b));
        edges.emplace_back((lo << 32) | hi, a < b ? 1 : -1);
      }
    }
    std::sort(edges.begin(), edges.end());
    out.closed = true;
    for (size_t i = 0; i < edges.size();) {
      size_t j = i;
      int balance = 0;
      while (j < edges.size() && edges[j].first == edges[i].first) balance += edges[j++].second;
      if (j - i != 2 || balance != 0) {
        out.closed = false;
        out.problem = fmt::format(
            "mesh is not closed: edge ({}, {}) is used by {} face(s){}", edges[i].first >> 32,
            edges[i].first & 0xffffffffu, j - i,
            j - i == 2 ? " with the same orientation (faces are not consistently oriented)" : "");
        return out;
      }
      i = j;
    }
  } else {
    out.closed = true;
  }
  out.volume = MeshVolume(mesh);
  out.outward = out.volume > 0;
  if (!out.outward) {
    out.problem = fmt::format("mesh is oriented inwards (signed volume {:.4g} ≤ 0)", out.volume);
    return out;
  }
  if (self_intersection) {
    SurfaceMesh sm;
    std::vector<SurfaceMesh::Vertex_index> vid;
    vid.reserve(mesh.vertices.size());
    for (const Vec3& v : mesh.vertices) vid.push_back(sm.add_vertex(Point(v[0], v[1], v[2])));
    for (const auto& f : mesh.faces) {
      if (sm.add_face(vid[static_cast<size_t>(f[0])], vid[static_cast<size_t>(f[1])],
                      vid[static_cast<size_t>(f[2])]) == SurfaceMesh::null_face()) {
        out.problem = "mesh is not a 2-manifold (CGAL refused a face)";
        return out;
      }
    }
    out.self_intersecting = CGAL::Polygon_mesh_processing::does_self_intersect(sm);
    if (out.self_intersecting) {
      out.problem = "mesh intersects itself";
      return out;
    }
  }
  return out;
}

double ConvexHullVolume(const std::vector<std::array<double, 3>>& points) {
  if (points.size() < 4) return 0.0;
  std::vector<Point> p;
  p.reserve(points.size());
  for (const Vec3& v : points) p.emplace_back(v[0], v[1], v[2]);
  // The indexed-triangle-set output avoids building a halfedge structure for the hull. Its
  // overload without traits uses the bare kernel (CGAL 5.5: Kernel_traits<Point>::type), i.e.
  // constructed Plane_3 objects and dynamically filtered side tests; the traits the other
  // overloads default to for a filtered kernel (planes as point triples, tested by the
  // statically filtered Orientation_3) give the same hull ~2x faster, so they are passed here.
  // (The traits overload has an undeducible template parameter, hence the explicit arguments.)
  using Traits = CGAL::Convex_hull_traits_3<Kernel, CGAL::Default, CGAL::Tag_true>;
  using PointVector = std::vector<Point>;
  using FaceVector = std::vector<std::array<std::size_t, 3>>;
  PointVector hull_points;
  FaceVector hull_faces;
  CGAL::convex_hull_3<PointVector::iterator, void, PointVector, FaceVector, Traits>(
      p.begin(), p.end(), hull_points, hull_faces, Traits());
  if (hull_faces.size() < 4) return 0.0;  // coplanar or collinear points
  // CGAL returns the same hull in an order that depends on the heap's state (its containers
  // follow allocation addresses), i.e. on which grains the thread fitted before. Summing in a
  // canonical order makes the volume bit-identical across runs and thread counts: each face
  // starts at its lexicographically smallest corner (a rotation keeps its orientation), and the
  // determinants are added in sorted order.
  std::vector<double> dets;
  dets.reserve(hull_faces.size());
  for (const auto& f : hull_faces) {
    std::array<Vec3, 3> tri{};
    for (size_t k = 0; k < 3; ++k) {
      const Point& q = hull_points[f[k]];
      tri[k] = {q.x(), q.y(), q.z()};
    }
    const size_t first =
        static_cast<size_t>(std::min_element(tri.begin(), tri.end()) - tri.begin());
    std::rotate(tri.begin(), tri.begin() + static_cast<std::ptrdiff_t>(first), tri.end());
    dets.push_back(Det(tri[0], tri[1], tri[2]));
  }
  std::sort(dets.begin(), dets.end());
  double v = 0;
  for (double d : dets) v += d;
  return std::abs(v) / 6.0;
}

namespace {

// One face of QuickHull's polytope: outward (counter-clockwise seen from outside), its plane
// n·x = d with |n| = 1, the faces across its edges (v[k], v[k+1]) and the head of the list of
// points above it that are not yet on the hull.
struct HullFace {
  std::array<int, 3> v{}, nb{};
  Vec3 n{};
  double d = 0;
  int outside = -1;
  int seen = 0, visible = 0;  // BFS stamps
  bool alive = true;
};

struct HorizonEdge {
  int a, b, across;  // edge a → b of a visible face; `across` is the non-visible face beyond it
};

// Per-thread scratch of QuickHull, so a grain allocates nothing once a thread is warmed up.
struct HullScratch {
  std::vector<Vec3> p;
  std::vector<HullFace> faces;
  std::vector<int> next;        // next point in the same outside list
  std::vector<int> start_face;  // new face whose horizon edge starts at a vertex, or -1
  std::vector<int> stack, visible, fresh;
  std::vector<HorizonEdge> horizon;
};

double Dist(const HullFace& f, const Vec3& q) {
  return f.n[0] * q[0] + f.n[1] * q[1] + f.n[2] * q[2] - f.d;
}

// Plane of (a, b, c); false if the triangle is degenerate at the scale `tiny`.
bool SetPlane(HullFace& f, const std::vector<Vec3>& p, double tiny) {
  const Vec3& a = p[static_cast<size_t>(f.v[0])];
  const Vec3& b = p[static_cast<size_t>(f.v[1])];
  const Vec3& c = p[static_cast<size_t>(f.v[2])];
  const Vec3 u{b[0] - a[0], b[1] - a[1], b[2] - a[2]}, w{c[0] - a[0], c[1] - a[1], c[2] - a[2]};
  Vec3 n{u[1] * w[2] - u[2] * w[1], u[2] * w[0] - u[0] * w[2], u[0] * w[1] - u[1] * w[0]};
  const double len = std::sqrt(n[0] * n[0] + n[1] * n[1] + n[2] * n[2]);
  if (!(len > tiny)) return false;
  for (double& x : n) x /= len;
  f.n = n;
  f.d = n[0] * a[0] + n[1] * a[1] + n[2] * a[2];
  return true;
}

// Incremental (quickhull-style) convex hull volume in double precision. Points closer than
// eps = 1e-10 × the cloud's extent to a face count as on or below it: they change the volume by
// at most eps × area, i.e. ~1e-10 relative. Returns false when the cloud is nearly degenerate
// (no well-shaped initial tetrahedron) or when round-off makes the visible region inconsistent
// (its horizon is not a simple cycle); the caller then uses CGAL's exact-predicate hull.
// Deterministic: the result depends only on the points and their order.
bool QuickHull(const std::vector<Vec3>& points, double& volume) {
  thread_local HullScratch s;
  const size_t n = points.size();
  if (n < 4) return false;
  Vec3 centre{0, 0, 0};
  for (const Vec3& q : points)
    for (size_t k = 0; k < 3; ++k) centre[k] += q[k];
  for (double& c : centre) c /= static_cast<double>(n);
  s.p.resize(n);
  double scale = 0;
  for (size_t i = 0; i < n; ++i) {
    for (size_t k = 0; k < 3; ++k) {
      s.p[i][k] = points[i][k] - centre[k];
      scale = std::max(scale, std::abs(s.p[i][k]));
    }
  }
  if (!(scale > 0) || !std::isfinite(scale)) return false;
  const double eps = 1e-10 * scale;
  const std::vector<Vec3>& p = s.p;
  auto sq = [](const Vec3& a, const Vec3& b) {
    return (a[0] - b[0]) * (a[0] - b[0]) + (a[1] - b[1]) * (a[1] - b[1]) +
           (a[2] - b[2]) * (a[2] - b[2]);
  };
  // Initial tetrahedron: the lowest x, the point farthest from it, the farthest from their
  // line, the farthest from their plane; each must be well clear of degeneracy.
  int i0 = 0;
  for (size_t i = 1; i < n; ++i)
    if (p[i][0] < p[static_cast<size_t>(i0)][0]) i0 = static_cast<int>(i);
  int i1 = -1;
  double best = 0;
  for (size_t i = 0; i < n; ++i) {
    const double d = sq(p[i], p[static_cast<size_t>(i0)]);
    if (d > best) best = d, i1 = static_cast<int>(i);
  }
  if (i1 < 0 || std::sqrt(best) < 1e-3 * scale) return false;
  const Vec3& a0 = p[static_cast<size_t>(i0)];
  const Vec3 axis =
      Normalized({p[static_cast<size_t>(i1)][0] - a0[0], p[static_cast<size_t>(i1)][1] - a0[1],
                  p[static_cast<size_t>(i1)][2] - a0[2]});
  int i2 = -1;
  best = 0;
  for (size_t i = 0; i < n; ++i) {
    const Vec3 r{p[i][0] - a0[0], p[i][1] - a0[1], p[i][2] - a0[2]};
    const double t = r[0] * axis[0] + r[1] * axis[1] + r[2] * axis[2];
    const double d = r[0] * r[0] + r[1] * r[1] + r[2] * r[2] - t * t;
    if (d > best) best = d, i2 = static_cast<int>(i);
  }
  if (i2 < 0 || std::sqrt(best) < 1e-3 * scale) return false;
  s.faces.clear();
  HullFace base;
  base.v = {i0, i1, i2};
  if (!SetPlane(base, p, 1e-6 * scale * scale)) return false;
  int i3 = -1;
  best = 0;
  for (size_t i = 0; i < n; ++i) {
    const double d = std::abs(Dist(base, p[i]));
    if (d > best) best = d, i3 = static_cast<int>(i);
  }
  if (i3 < 0 || best < 1e-3 * scale) return false;
  if (Dist(base, p[static_cast<size_t>(i3)]) > 0) std::swap(base.v[1], base.v[2]);
  const int a = base.v[0], b = base.v[1], c = base.v[2], d = i3;
  const std::array<std::array<int, 3>, 4> tet{{{a, b, c}, {a, d, b}, {b, d, c}, {c, d, a}}};
  for (const auto& t : tet) {
    HullFace f;
    f.v = t;
    if (!SetPlane(f, p, 1e-6 * scale * scale)) return false;
    s.faces.push_back(f);
  }
  Vec3 inner{0, 0, 0};
  for (int i : {a, b, c, d})
    for (size_t k = 0; k < 3; ++k) inner[k] += 0.25 * p[static_cast<size_t>(i)][k];
  for (const HullFace& f : s.faces) {
    if (!(Dist(f, inner) < 0)) return false;  // not outward: should not happen
  }
  for (size_t f = 0; f < 4; ++f) {
    for (size_t k = 0; k < 3; ++k) {
      const int u = s.faces[f].v[k], w = s.faces[f].v[(k + 1) % 3];
      s.faces[f].nb[k] = -1;
      for (size_t g = 0; g < 4; ++g) {
        for (size_t m = 0; m < 3; ++m) {
          if (s.faces[g].v[m] == w && s.faces[g].v[(m + 1) % 3] == u) {
            s.faces[f].nb[k] = static_cast<int>(g);
          }
        }
      }
      if (s.faces[f].nb[k] < 0) return false;
    }
  }
  s.next.assign(n, -1);
  s.start_face.assign(n, -1);
  auto assign = [&](int q, const int* cand, size_t count) {
    for (size_t j = 0; j < count; ++j) {
      HullFace& f = s.faces[static_cast<size_t>(cand[j])];
      if (Dist(f, p[static_cast<size_t>(q)]) > eps) {
        s.next[static_cast<size_t>(q)] = f.outside;
        f.outside = q;
        return;
      }
    }
  };
  const int first4[4] = {0, 1, 2, 3};
  for (size_t i = 0; i < n; ++i) {
    const int q = static_cast<int>(i);
    if (q == a || q == b || q == c || q == d) continue;
    assign(q, first4, 4);
  }
  int stamp = 0;
  for (size_t fi = 0; fi < s.faces.size(); ++fi) {
    if (!s.faces[fi].alive || s.faces[fi].outside < 0) continue;
    // The point farthest above this face joins the hull.
    int apex = -1;
    double far = -1;
    for (int q = s.faces[fi].outside; q >= 0; q = s.next[static_cast<size_t>(q)]) {
      const double dq = Dist(s.faces[fi], p[static_cast<size_t>(q)]);
      if (dq > far) far = dq, apex = q;
    }
    const Vec3& pa = p[static_cast<size_t>(apex)];
    // Faces that see it: connected through edges, starting from this one.
    ++stamp;
    s.visible.clear();
    s.stack.assign(1, static_cast<int>(fi));
    s.faces[fi].seen = s.faces[fi].visible = stamp;
    while (!s.stack.empty()) {
      const int f = s.stack.back();
      s.stack.pop_back();
      s.visible.push_back(f);
      for (int g : s.faces[static_cast<size_t>(f)].nb) {
        HullFace& fg = s.faces[static_cast<size_t>(g)];
        if (fg.seen == stamp) continue;
        fg.seen = stamp;
        if (Dist(fg, pa) > eps) {
          fg.visible = stamp;
          s.stack.push_back(g);
        }
      }
    }
    s.horizon.clear();
    for (int f : s.visible) {
      const HullFace& hf = s.faces[static_cast<size_t>(f)];
      for (size_t k = 0; k < 3; ++k) {
        if (s.faces[static_cast<size_t>(hf.nb[k])].visible != stamp) {
          s.horizon.push_back({hf.v[k], hf.v[(k + 1) % 3], hf.nb[k]});
        }
      }
    }
    // A cone of new faces from the horizon to the apex.
    s.fresh.clear();
    bool ok = true;
    for (const HorizonEdge& h : s.horizon) {
      if (s.start_face[static_cast<size_t>(h.a)] >= 0) {
        ok = false;  // the horizon passes a vertex twice: not a simple cycle
        break;
      }
      HullFace f;
      f.v = {h.a, h.b, apex};
      f.nb = {h.across, -1, -1};
      if (!SetPlane(f, p, 1e-14 * scale * scale)) {
        ok = false;
        break;
      }
      const int idx = static_cast<int>(s.faces.size());
      HullFace& across = s.faces[static_cast<size_t>(h.across)];
      bool linked = false;
      for (size_t m = 0; m < 3; ++m) {
        if (across.v[m] == h.b && across.v[(m + 1) % 3] == h.a) {
          across.nb[m] = idx;
          linked = true;
        }
      }
      s.start_face[static_cast<size_t>(h.a)] = idx;
      s.fresh.push_back(idx);
      s.faces.push_back(f);
      if (!linked) {
        ok = false;
        break;
      }
    }
    if (ok) {
      for (int idx : s.fresh) {
        HullFace& f = s.faces[static_cast<size_t>(idx)];
        const int g = s.start_face[static_cast<size_t>(f.v[1])];
        if (g < 0) {
          ok = false;
          break;
        }
        f.nb[1] = g;  // edge b → apex borders the new face on edge (b, c), at its apex → b
        s.faces[static_cast<size_t>(g)].nb[2] = idx;
      }
    }
    for (const HorizonEdge& h : s.horizon) s.start_face[static_cast<size_t>(h.a)] = -1;
    if (!ok) return false;
    // The visible faces' other points go to the first new face they are above, or are inside.
    for (int f : s.visible) {
      HullFace& hf = s.faces[static_cast<size_t>(f)];
      for (int q = hf.outside; q >= 0;) {
        const int nq = s.next[static_cast<size_t>(q)];
        if (q != apex) assign(q, s.fresh.data(), s.fresh.size());
        q = nq;
      }
      hf.outside = -1;
      hf.alive = false;
    }
  }
  double v = 0;
  for (const HullFace& f : s.faces) {
    if (!f.alive) continue;
    v += Det(p[static_cast<size_t>(f.v[0])], p[static_cast<size_t>(f.v[1])],
             p[static_cast<size_t>(f.v[2])]);
  }
  volume = v / 6.0;
  return std::isfinite(volume) && volume > 0;
}

}  // namespace

double FastConvexHullVolume(const std::vector<std::array<double, 3>>& points) {
  double v = 0;
  if (QuickHull(points, v)) return v;
  return ConvexHullVolume(points);
}

double ShMeshConvexity(const TriangleMesh& mesh, int mesh_level, int hull_level) {
  CheckLevel(mesh_level);
  CheckLevel(hull_level);
  if (hull_level > mesh_level) {
    throw InvalidArgument(
        fmt::format("shape: --hull-level {} is above --mesh-level {}", hull_level, mesh_level));
  }
  const TriangleMesh& coarse = GetMeshBasis(hull_level, 0).sphere;
  if (mesh.vertices.size() != GetMeshBasis(mesh_level, 0).sphere.vertices.size()) {
    throw InvalidArgument(fmt::format("shape: a mesh of {} vertices is not of icosphere level {}",
                                      mesh.vertices.size(), mesh_level));
  }
  const size_t nv = coarse.vertices.size();
  std::vector<Vec3> points(mesh.vertices.begin(),
                           mesh.vertices.begin() + static_cast<std::ptrdiff_t>(nv));
  double volume = 0;
  for (const auto& f : coarse.faces) {
    volume += Det(points[static_cast<size_t>(f[0])], points[static_cast<size_t>(f[1])],
                  points[static_cast<size_t>(f[2])]);
  }
  volume /= 6.0;
  const double hull = FastConvexHullVolume(points);
  return hull > 0 ? std::min(1.0, volume / hull) : 0.0;
}

}  // namespace ct2dem::shape
