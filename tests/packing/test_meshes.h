#pragma once
// Meshes and independent geometry checks for the packing tests. Nothing here calls the code
// under test: inside tests use the generalised winding number and brute-force distances.

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <fstream>
#include <numbers>
#include <string>
#include <vector>

#include "core/sh_basis.h"
#include "core/shapes_schema.h"
#include "packing/packing.h"

namespace ct2dem::packing::test {

using Vec = Eigen::Vector3d;

inline Vec V(const TriangleMesh& m, int32_t i) {
  return Vec(m.vertices[static_cast<size_t>(i)].data());
}

/// Axis-aligned ellipsoid with semi-axes a, b, c (vertices on the ellipsoid, so the polyhedron is
/// inside it).
inline TriangleMesh Ellipsoid(double a, double b, double c, int level) {
  TriangleMesh m = Icosphere(1.0, level);
  for (auto& v : m.vertices) v = {a * v[0], b * v[1], c * v[2]};
  return m;
}

/// A star-shaped SH surface r(θ,φ) = R (1 + 0.15 Y20/Y00-ish + 0.1 Y31 + 0.08 Y3-2) in core's
/// convention, sampled on an icosphere.
inline TriangleMesh ShSurface(double radius, int level,
                              std::vector<double>* coefficients = nullptr) {
  std::vector<double> c(static_cast<size_t>(sh::CoefficientCount(3)), 0.0);
  const double y00 = 1 / std::sqrt(4 * std::numbers::pi);
  c[static_cast<size_t>(sh::Index(0, 0))] = radius / y00;
  c[static_cast<size_t>(sh::Index(2, 0))] = 0.25 * radius;
  c[static_cast<size_t>(sh::Index(3, 1))] = 0.2 * radius;
  c[static_cast<size_t>(sh::Index(3, -2))] = 0.15 * radius;
  TriangleMesh m = Icosphere(1.0, level);
  for (auto& v : m.vertices) {
    const double theta = std::acos(std::clamp(v[2], -1.0, 1.0));
    const double phi = std::atan2(v[1], v[0]);
    const double r = sh::Evaluate(3, c, theta, phi < 0 ? phi + 2 * std::numbers::pi : phi);
    v = {r * v[0], r * v[1], r * v[2]};
  }
  if (coefficients) *coefficients = c;
  return m;
}

/// Mesh volume by the divergence theorem.
inline double Volume(const TriangleMesh& m) {
  double v = 0;
  for (const auto& f : m.faces) v += V(m, f[0]).dot(V(m, f[1]).cross(V(m, f[2]))) / 6;
  return v;
}

/// Distance from p to triangle abc (Ericson, Real-Time Collision Detection, 5.1.5).
inline double PointTriangleDistance(const Vec& p, const Vec& a, const Vec& b, const Vec& c) {
  const Vec ab = b - a, ac = c - a, ap = p - a;
  const double d1 = ab.dot(ap), d2 = ac.dot(ap);
  if (d1 <= 0 && d2 <= 0) return (p - a).norm();
  const Vec bp = p - b;
  const double d3 = ab.dot(bp), d4 = ac.dot(bp);
  if (d3 >= 0 && d4 <= d3) return (p - b).norm();
  const double vc = d1 * d4 - d3 * d2;
  if (vc <= 0 && d1 >= 0 && d3 <= 0) return (p - (a + d1 / (d1 - d3) * ab)).norm();
  const Vec cp = p - c;
  const double d5 = ab.dot(cp), d6 = ac.dot(cp);
  if (d6 >= 0 && d5 <= d6) return (p - c).norm();
  const double vb = d5 * d2 - d1 * d6;
  if (vb <= 0 && d2 >= 0 && d6 <= 0) return (p - (a + d2 / (d2 - d6) * ac)).norm();
  const double va = d3 * d6 - d5 * d4;
  if (va <= 0 && (d4 - d3) >= 0 && (d5 - d6) >= 0) {
    return (p - (b + (d4 - d3) / ((d4 - d3) + (d5 - d6)) * (c - b))).norm();
  }
  const double denom = 1 / (va + vb + vc);
  return (p - (a + ab * (vb * denom) + ac * (vc * denom))).norm();
}

/// Generalised winding number (Van Oosterom & Strackee solid angles / 4π): ≈1 inside, ≈0 outside.
inline double WindingNumber(const TriangleMesh& m, const Vec& p) {
  double w = 0;
  for (const auto& f : m.faces) {
    const Vec a = V(m, f[0]) - p, b = V(m, f[1]) - p, c = V(m, f[2]) - p;
    const double la = a.norm(), lb = b.norm(), lc = c.norm();
    const double num = a.dot(b.cross(c));
    const double den = la * lb * lc + a.dot(b) * lc + b.dot(c) * la + c.dot(a) * lb;
    w += 2 * std::atan2(num, den);
  }
  return w / (4 * std::numbers::pi);
}

/// Signed distance by brute force (positive inside).
inline double BruteSignedDistance(const TriangleMesh& m, const Vec& p) {
  double d = std::numeric_limits<double>::infinity();
  for (const auto& f : m.faces)
    d = std::min(d, PointTriangleDistance(p, V(m, f[0]), V(m, f[1]), V(m, f[2])));
  return WindingNumber(m, p) > 0.5 ? d : -d;
}

inline void WriteObj(const std::string& path, const TriangleMesh& m) {
  std::ofstream o(path);
  o.precision(17);
  for (const auto& v : m.vertices) o << "v " << v[0] << ' ' << v[1] << ' ' << v[2] << '\n';
  for (const auto& f : m.faces) o << "f " << f[0] + 1 << ' ' << f[1] + 1 << ' ' << f[2] + 1 << '\n';
}

inline void WriteAsciiStl(const std::string& path, const TriangleMesh& m) {
  std::ofstream o(path);
  o.precision(17);
  o << "solid test\n";
  for (const auto& f : m.faces) {
    o << "  facet normal 0 0 0\n    outer loop\n";
    for (int32_t v : f) {
      o << "      vertex " << m.vertices[static_cast<size_t>(v)][0] << ' '
        << m.vertices[static_cast<size_t>(v)][1] << ' ' << m.vertices[static_cast<size_t>(v)][2]
        << '\n';
    }
    o << "    endloop\n  endfacet\n";
  }
  o << "endsolid test\n";
}

inline void WriteBinaryStl(const std::string& path, const TriangleMesh& m) {
  std::ofstream o(path, std::ios::binary);
  char header[80] = "binary stl written by the packing tests";
  o.write(header, 80);
  const auto n = static_cast<uint32_t>(m.faces.size());
  o.write(reinterpret_cast<const char*>(&n), 4);
  for (const auto& f : m.faces) {
    float rec[12] = {0, 0, 0};
    for (int k = 0; k < 3; ++k) {
      for (int a = 0; a < 3; ++a) {
        rec[3 + 3 * k + a] = static_cast<float>(
            m.vertices[static_cast<size_t>(f[static_cast<size_t>(k)])][static_cast<size_t>(a)]);
      }
    }
    o.write(reinterpret_cast<const char*>(rec), 48);
    const uint16_t attr = 0;
    o.write(reinterpret_cast<const char*>(&attr), 2);
  }
}

inline void WritePly(const std::string& path, const TriangleMesh& m) {
  std::ofstream o(path);
  o.precision(17);
  o << "ply\nformat ascii 1.0\ncomment test\nelement vertex " << m.vertices.size()
    << "\nproperty float x\nproperty float y\nproperty float z\nelement face " << m.faces.size()
    << "\nproperty list uchar int vertex_indices\nend_header\n";
  for (const auto& v : m.vertices) o << v[0] << ' ' << v[1] << ' ' << v[2] << '\n';
  for (const auto& f : m.faces) o << "3 " << f[0] << ' ' << f[1] << ' ' << f[2] << '\n';
}

}  // namespace ct2dem::packing::test
