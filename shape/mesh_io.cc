#include "shape/mesh_io.h"

#include <fmt/format.h>

#include <array>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <fstream>
#include <string>

#include "core/atomic_file.h"
#include "core/error.h"

namespace ct2dem::shape {
namespace {

using Vec3 = std::array<double, 3>;

Vec3 FaceNormal(const Vec3& a, const Vec3& b, const Vec3& c) {
  const Vec3 u{b[0] - a[0], b[1] - a[1], b[2] - a[2]}, v{c[0] - a[0], c[1] - a[1], c[2] - a[2]};
  Vec3 n{u[1] * v[2] - u[2] * v[1], u[2] * v[0] - u[0] * v[2], u[0] * v[1] - u[1] * v[0]};
  const double len = std::sqrt(n[0] * n[0] + n[1] * n[1] + n[2] * n[2]);
  if (len > 0) {
    for (double& x : n) x /= len;
  }
  return n;
}

}  // namespace

void WriteStl(const std::filesystem::path& path, const TriangleMesh& mesh, bool binary) {
  AtomicFile file(path);
  {
    std::ofstream out(file.temp_path(), std::ios::binary);
    if (!out) throw IoError(fmt::format("shape: {}: cannot write", path.string()));
    auto vtx = [&](int32_t i) -> const Vec3& { return mesh.vertices[static_cast<size_t>(i)]; };
    if (binary) {
      char header[80] = {};
      std::snprintf(header, sizeof(header), "ct2dem-shape binary STL");
      out.write(header, 80);
      const auto count = static_cast<uint32_t>(mesh.faces.size());
      out.write(reinterpret_cast<const char*>(&count), 4);
      for (const auto& f : mesh.faces) {
        const Vec3 n = FaceNormal(vtx(f[0]), vtx(f[1]), vtx(f[2]));
        float buf[12];
        for (int k = 0; k < 3; ++k) buf[k] = static_cast<float>(n[static_cast<size_t>(k)]);
        for (int c = 0; c < 3; ++c) {
          for (int k = 0; k < 3; ++k) {
            buf[3 + 3 * c + k] =
                static_cast<float>(vtx(f[static_cast<size_t>(c)])[static_cast<size_t>(k)]);
          }
        }
        out.write(reinterpret_cast<const char*>(buf), 48);
        const uint16_t attr = 0;
        out.write(reinterpret_cast<const char*>(&attr), 2);
      }
    } else {
      out << "solid ct2dem\n";
      for (const auto& f : mesh.faces) {
        const Vec3 n = FaceNormal(vtx(f[0]), vtx(f[1]), vtx(f[2]));
        out << fmt::format("facet normal {:.9g} {:.9g} {:.9g}\n outer loop\n", n[0], n[1], n[2]);
        for (int c = 0; c < 3; ++c) {
          const Vec3& v = vtx(f[static_cast<size_t>(c)]);
          out << fmt::format("  vertex {:.9g} {:.9g} {:.9g}\n", v[0], v[1], v[2]);
        }
        out << " endloop\nendfacet\n";
      }
      out << "endsolid ct2dem\n";
    }
    out.flush();
    if (!out) throw IoError(fmt::format("shape: {}: write failed", path.string()));
  }
  file.Commit();
}

}  // namespace ct2dem::shape
