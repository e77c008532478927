#include "shape/descriptors.h"

#include <gtest/gtest.h>

#include <cmath>
#include <numbers>
#include <random>

#include "core/error.h"
#include "core/sh_basis.h"
#include "shape/mesh.h"
#include "shape/sh_transform.h"
#include "tests/shape/shape_test_util.h"

namespace ct2dem::shape {
namespace {

constexpr double kPi = std::numbers::pi;

// SH coefficients of an ellipsoid's radial function, by transform at degree L.
std::vector<double> EllipsoidCoefficients(double a, double b, double c, int degree) {
  ShTransform t(degree, 2 * degree + 2);
  std::vector<double> r(t.size());
  for (int i = 0; i < t.n_theta(); ++i) {
    for (int j = 0; j < t.n_phi(); ++j) {
      const double st = std::sin(t.theta(i)), ct = std::cos(t.theta(i));
      const double x = st * std::cos(t.phi(j)), y = st * std::sin(t.phi(j)), z = ct;
      r[static_cast<size_t>(i * t.n_phi() + j)] =
          1.0 / std::sqrt(x * x / (a * a) + y * y / (b * b) + z * z / (c * c));
    }
  }
  return t.Analyze(r);
}

// Exact area of an ellipsoid by dense Gauss–Legendre quadrature of its parametric form (smooth
// periodic integrand: converged to ~1e-14 with 200 × 400 points).
double EllipsoidArea(double a, double b, double c) {
  std::vector<double> x, w;
  sh::GaussLegendre(200, x, w);
  double area = 0;
  for (size_t i = 0; i < x.size(); ++i) {
    const double ct = x[i], st = std::sqrt(1 - ct * ct);
    for (int j = 0; j < 400; ++j) {
      const double p = 2 * kPi * j / 400, cp = std::cos(p), sp = std::sin(p);
      // |X_θ × X_φ| / sin θ for X = (a sθ cφ, b sθ sφ, c cθ).
      const double nx = b * c * st * cp, ny = a * c * st * sp, nz = a * b * ct;
      area += w[i] * std::sqrt(nx * nx + ny * ny + nz * nz) * 2 * kPi / 400;
    }
  }
  return area;
}

TEST(Descriptors, Sphere) {
  const double radius = 3e-4;
  std::vector<double> c = {radius * 2 * std::sqrt(kPi)};
  ShTransform grid(0, DescriptorRings(0), true);
  const SurfaceDescriptors d = DescribeSurface(c, grid);
  // Exact quadrature of constants: only round-off.
  EXPECT_NEAR(d.volume / (4.0 / 3 * kPi * std::pow(radius, 3)), 1.0, 1e-12);
  EXPECT_NEAR(d.area / (4 * kPi * radius * radius), 1.0, 1e-12);
  EXPECT_NEAR(d.sphericity, 1.0, 1e-12);
  // κ_max = H + sqrt(H² − K) with H² − K = 0 up to round-off ε ~ 1e-17, whose square root
  // gives a relative error ~ 1e-8 at umbilic points.
  EXPECT_NEAR(d.roundness, 1.0, 1e-7);
  EXPECT_NEAR(d.min_radius, radius, 1e-15);
}

// Ellipsoids of aspect up to 2: the radial function is analytic, its SH series converges
// geometrically, so at L = 40 the truncation error of volume and area is < 1e-7 relative.
TEST(Descriptors, EllipsoidsAgainstAnalytic) {
  const double axes[][3] = {{1.0, 0.8, 0.6}, {1.0, 1.0, 0.5}, {1.2, 0.9, 0.9}};
  for (const auto& ax : axes) {
    const auto c = EllipsoidCoefficients(ax[0], ax[1], ax[2], 40);
    ShTransform grid(40, DescriptorRings(40), true);
    const SurfaceDescriptors d = DescribeSurface(c, grid);
    const double v = 4.0 / 3 * kPi * ax[0] * ax[1] * ax[2];
    const double a = EllipsoidArea(ax[0], ax[1], ax[2]);
    EXPECT_NEAR(d.volume / v, 1.0, 1e-7);
    EXPECT_NEAR(d.area / a, 1.0, 1e-7);
    EXPECT_NEAR(d.sphericity, std::cbrt(36 * kPi * v * v) / a, 1e-7);
    // The grid misses the exact minimum direction (a pole, not a Gauss–Legendre node): r there
    // exceeds the semi-axis by O(θ_1²) with θ_1 ≈ 2.4/n_θ.
    EXPECT_NEAR(d.min_radius, ax[2] < ax[1] ? ax[2] : ax[1], 1e-3);
    // Core's independent quadrature (φ by explicit trigonometric sums).
    const auto m = sh::MeasureSurface(40, c);
    EXPECT_NEAR(d.volume / m.volume, 1.0, 1e-10);
    EXPECT_NEAR(d.area / m.area, 1.0, 1e-8);
  }
}

// Roundness: 1 for a sphere (above), below 1 for an ellipsoid whose sharpest curvature radius
// (b²/a... here c²/a = 0.36 at the tips) is under r_in = 0.6, and decreasing as the ellipsoid
// gets sharper.
TEST(Descriptors, RoundnessDecreasesWithSharperTips) {
  ShTransform grid(40, DescriptorRings(40), true);
  const double near_sphere =
      DescribeSurface(EllipsoidCoefficients(1.0, 0.97, 0.95, 40), grid).roundness;
  const double mild = DescribeSurface(EllipsoidCoefficients(1.0, 0.8, 0.6, 40), grid).roundness;
  const double sharp = DescribeSurface(EllipsoidCoefficients(1.0, 0.5, 0.4, 40), grid).roundness;
  EXPECT_GT(near_sphere, 0.97);  // c²/a = 0.90 vs r_in = 0.95 at the tips
  EXPECT_LT(mild, near_sphere);
  EXPECT_LT(sharp, mild);
  EXPECT_GT(sharp, 0.0);
}

TEST(Mesh, IcosphereIsClosedOutwardAndRadial) {
  for (int level = 0; level <= 4; ++level) {
    const TriangleMesh m = Icosphere(level);
    EXPECT_EQ(m.vertices.size(), 10u * (1u << (2 * level)) + 2u);
    EXPECT_EQ(m.faces.size(), 20u * (1u << (2 * level)));
    const MeshCheck check = CheckMesh(m, level <= 2);
    EXPECT_TRUE(check.ok()) << check.problem;
    EXPECT_TRUE(IsRadialGraph(m));
  }
  // An inscribed polyhedron: volume below the ball's, converging as h² (level 4: −0.3 %).
  const double v = MeshVolume(Icosphere(4));
  EXPECT_LT(v, 4.0 / 3 * kPi);
  EXPECT_GT(v, 0.995 * 4.0 / 3 * kPi);
}

TEST(Mesh, CheckFindsOpenFlippedAndSelfIntersectingMeshes) {
  TriangleMesh open = Icosphere(1);
  open.faces.pop_back();
  EXPECT_FALSE(CheckMesh(open).closed);
  EXPECT_NE(CheckMesh(open).problem.find("not closed"), std::string::npos);

  TriangleMesh flipped = Icosphere(1);
  for (auto& f : flipped.faces) std::swap(f[1], f[2]);
  MeshCheck c = CheckMesh(flipped);
  EXPECT_TRUE(c.closed);
  EXPECT_FALSE(c.outward);

  // Pull one vertex through the opposite side of the sphere: closed and (still) positive
  // volume, but it pierces other faces.
  TriangleMesh pierced = Icosphere(2);
  pierced.vertices[0] = {-pierced.vertices[0][0] * 1.5, -pierced.vertices[0][1] * 1.5,
                         -pierced.vertices[0][2] * 1.5};
  c = CheckMesh(pierced);
  EXPECT_TRUE(c.closed);
  EXPECT_TRUE(c.self_intersecting) << c.problem;
  EXPECT_FALSE(IsRadialGraph(pierced));
}

// The radial-graph test (every face counter-clockwise seen from the centre, winding once) is
// what rules out self-intersection by default (argument in shape/mesh.h). Over a sample of SH
// meshes from mild to wild perturbations, whenever it passes CGAL's exact test must find no
// intersection; folded meshes (r through zero, a vertex dragged across its neighbours) must
// fail it, and CGAL finds those intersecting.
TEST(Mesh, RadialGraphTestCatchesFoldsAndAgreesWithCgal) {
  int passed = 0, folded = 0;
  for (uint64_t seed = 1; seed <= 24; ++seed) {
    const double amplitude = 0.1 * static_cast<double>(seed);  // 0.1 … 2.4, decaying as l⁻²
    const auto c = testing::RandomGrainCoefficients(8, 1.0, amplitude, seed);
    const TriangleMesh m = BuildShMesh(c, 3);
    const bool radial = IsRadialGraph(m);
    // The O(V + F) test FinishRecord uses for SH meshes gives the same answer.
    EXPECT_EQ(IsRadialShMesh(m, 3), radial) << "seed " << seed;
    const MeshCheck cgal = CheckMesh(m, true, false);
    if (radial) {
      ++passed;
      EXPECT_FALSE(cgal.self_intersecting) << "seed " << seed << ": radial yet CGAL intersects";
    } else {
      ++folded;
    }
  }
  // The sample must exercise both outcomes.
  EXPECT_GE(passed, 3);
  EXPECT_GE(folded, 3);

  // A vertex dragged sideways past its neighbours and out: its faces turn away from the centre
  // and cut through the faces around vertex 40.
  TriangleMesh dragged = Icosphere(2);
  const auto far = dragged.vertices[40];
  dragged.vertices[0] = {1.3 * far[0], 1.3 * far[1], 1.3 * far[2]};
  EXPECT_FALSE(IsRadialGraph(dragged));
  EXPECT_FALSE(IsRadialShMesh(dragged, 2));  // not r·u on the icosphere's directions
  EXPECT_TRUE(CheckMesh(dragged, true).self_intersecting);

  // A deep radial dent is no fold: both tests accept it.
  TriangleMesh dent = Icosphere(2);
  for (double& x : dent.vertices[0]) x *= 0.2;
  EXPECT_TRUE(IsRadialGraph(dent));
  EXPECT_TRUE(CheckMesh(dent, true).ok());

  // A mesh covering the sphere twice (every face positive, winding number 2) is refused: here
  // two copies of the icosphere, one slightly larger, which intersect nowhere but are not one
  // radial graph (and would not be closed as one surface of genus 0).
  TriangleMesh twice = Icosphere(1);
  const TriangleMesh inner = Icosphere(1);
  const auto base = static_cast<int32_t>(twice.vertices.size());
  for (const auto& v : inner.vertices)
    twice.vertices.push_back({0.5 * v[0], 0.5 * v[1], 0.5 * v[2]});
  for (const auto& f : inner.faces) twice.faces.push_back({f[0] + base, f[1] + base, f[2] + base});
  EXPECT_FALSE(IsRadialGraph(twice));
}

// BuildShMesh sums the tabulated basis by reflection classes (shape/mesh.cc, MeshBasis): every
// vertex must still be r(u) u with r evaluated directly. The bound 1e-13 of the radius scale is
// ~500 ulp: both are sums of ~441 terms of size ≤ the radius, rounded in different orders (the
// whole command's vertices moved by ≤ 3e-15 relative when the sums were regrouped).
TEST(Mesh, ShMeshVerticesAreTheDirectlyEvaluatedSurface) {
  for (int level : {0, 1, 3, 4}) {
    for (int degree : {0, 1, 2, 7, 20}) {
      const auto c = testing::RandomGrainCoefficients(degree, 15.0, 0.3, 11 + degree);
      const TriangleMesh m = BuildShMesh(c, level);
      const TriangleMesh sphere = Icosphere(level);
      ASSERT_EQ(m.vertices.size(), sphere.vertices.size());
      ASSERT_EQ(m.faces, sphere.faces);
      double worst = 0;
      for (size_t i = 0; i < m.vertices.size(); ++i) {
        const auto& u = sphere.vertices[i];
        const double r = sh::Evaluate(degree, c, sh::Direction::FromVector(u[0], u[1], u[2]));
        for (size_t a = 0; a < 3; ++a)
          worst = std::max(worst, std::abs(m.vertices[i][a] - r * u[a]));
      }
      EXPECT_LE(worst, 1e-13 * 15.0) << "level " << level << ", degree " << degree;
    }
  }
}

TEST(Mesh, ShMeshOfSphereAndHull) {
  const double radius = 2.0;
  const std::vector<double> c = {radius * 2 * std::sqrt(kPi)};
  const TriangleMesh m = BuildShMesh(c, 3);
  for (const auto& v : m.vertices) {
    EXPECT_NEAR(std::sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2]), radius, 1e-12);
  }
  // The hull of a convex polyhedron's vertices is the polyhedron itself.
  EXPECT_NEAR(ConvexHullVolume(m.vertices) / MeshVolume(m), 1.0, 1e-10);
  EXPECT_NEAR(ConvexHullVolume({{0, 0, 0},
                                {1, 0, 0},
                                {0, 1, 0},
                                {0, 0, 1},
                                {1, 1, 1},
                                {1, 1, 0},
                                {1, 0, 1},
                                {0, 1, 1},
                                {0.5, 0.5, 0.5}}),
              1.0, 1e-12);
  EXPECT_EQ(ConvexHullVolume({{0, 0, 0}, {1, 0, 0}, {0, 1, 0}, {1, 1, 0}}), 0.0);
  // Convexity from a coarser level's hull: a ball is convex at every level.
  EXPECT_NEAR(ShMeshConvexity(m, 3, 2), 1.0, 1e-10);
  EXPECT_NEAR(ShMeshConvexity(m, 3, 3), 1.0, 1e-10);
  EXPECT_THROW(ShMeshConvexity(m, 3, 4), InvalidArgument);
  EXPECT_THROW(ShMeshConvexity(m, 4, 2), InvalidArgument);  // not a level-4 mesh
}

// FastConvexHullVolume (double-precision incremental hull) against CGAL's exact-predicate
// hull. Tolerance 1e-9 relative: the fast hull takes points within 1e-10 × the cloud's extent
// of a face as on it, which moves the volume by at most that times the area (~1e-10 relative
// for these clouds); the rest is round-off.
TEST(Mesh, FastHullAgreesWithCgal) {
  auto check = [](const std::vector<std::array<double, 3>>& pts, const char* what) {
    const double ref = ConvexHullVolume(pts);
    const double fast = FastConvexHullVolume(pts);
    EXPECT_NEAR(fast, ref, 1e-9 * std::abs(ref)) << what << ", " << pts.size() << " points";
    EXPECT_EQ(fast, FastConvexHullVolume(pts)) << what << ": not deterministic";
  };
  std::mt19937_64 rng(42);
  std::uniform_real_distribution<double> u(-1, 1);
  std::normal_distribution<double> g(0, 1);
  for (size_t n : {4, 10, 100, 1000}) {
    std::vector<std::array<double, 3>> cube, ball, shell;
    for (size_t i = 0; i < n; ++i) {
      cube.push_back({u(rng), u(rng), u(rng)});
      std::array<double, 3> d{g(rng), g(rng), g(rng)};
      const double r = std::sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2]);
      shell.push_back({d[0] / r, d[1] / r, d[2] / r});
      const double s = std::cbrt(0.5 + 0.5 * u(rng));
      ball.push_back({s * d[0] / r + 3, s * d[1] / r - 7, s * d[2] / r + 1e3});  // off-centre
    }
    check(cube, "uniform in a cube");
    check(shell, "on a sphere");
    check(ball, "in a ball far from the origin");
  }
  // SH grains as ShMeshConvexity sees them: sand-like, lobed, and strongly non-convex.
  for (double amplitude : {0.05, 0.3, 0.8}) {
    for (uint64_t seed = 1; seed <= 5; ++seed) {
      const auto c = testing::RandomGrainCoefficients(12, 15.0, amplitude, seed);
      const TriangleMesh m = BuildShMesh(c, 3);
      if (!IsRadialShMesh(m, 3)) continue;  // a folded surface is refused before the hull
      check(m.vertices, "SH grain");
    }
  }
  // Degenerate clouds: many coplanar and cospherical points (icosphere rings, a grid, a cube
  // with points on its faces and edges) — exactly where a tolerance matters.
  const std::vector<double> ball_c = {2 * 2 * std::sqrt(kPi)};
  check(BuildShMesh(ball_c, 3).vertices, "icosphere");
  std::vector<std::array<double, 3>> grid;
  for (int x = 0; x < 5; ++x)
    for (int y = 0; y < 5; ++y)
      for (int z = 0; z < 5; ++z) grid.push_back({0.25 * x, 0.25 * y, 0.25 * z});
  check(grid, "5x5x5 grid");
  EXPECT_NEAR(FastConvexHullVolume(grid), 1.0, 1e-12);
  EXPECT_EQ(FastConvexHullVolume({{0, 0, 0}, {1, 0, 0}, {0, 1, 0}, {1, 1, 0}}), 0.0);
  EXPECT_EQ(FastConvexHullVolume({{0, 0, 0}, {1, 1, 1}, {2, 2, 2}}), 0.0);
}

}  // namespace
}  // namespace ct2dem::shape
