#include "core/mesh_io.h"

#include <fmt/format.h>
#include <gtest/gtest.h>

#include <algorithm>
#include <bit>
#include <cstring>
#include <fstream>
#include <random>

#include "core/error.h"
#include "packing/internal/mesh_query.h"
#include "tests/packing/test_meshes.h"
#include "tests/support/test_support.h"

namespace ct2dem::packing {
namespace {

using ::ct2dem::testing::TempDir;

void WriteText(const std::filesystem::path& p, const std::string& text) {
  std::ofstream(p, std::ios::binary) << text;
}

// The reader as packing calls it (shape calls the same one with "shape").
TriangleMesh ReadMeshFile(const std::filesystem::path& p) {
  return ct2dem::ReadMeshFile(p, "packing");
}

std::string ReadText(const std::filesystem::path& p) {
  std::ifstream in(p, std::ios::binary);
  return std::string(std::istreambuf_iterator<char>(in), {});
}

// Every format round-trips the icosphere: same faces, merged STL vertices, same volume (binary
// STL stores floats: 1e-6 relative).
TEST(ReadMeshFile, AllFormatsRoundTripAClosedMesh) {
  TempDir dir;
  const TriangleMesh m = Icosphere(1e-3, 2);
  const double volume = test::Volume(m);
  test::WriteAsciiStl((dir / "a.stl").string(), m);
  test::WriteBinaryStl((dir / "b.STL").string(), m);
  test::WriteObj((dir / "c.obj").string(), m);
  test::WritePly((dir / "d.ply").string(), m);
  for (const char* name : {"a.stl", "b.STL", "c.obj", "d.ply"}) {
    const TriangleMesh r = ReadMeshFile(dir / name);
    EXPECT_EQ(r.faces.size(), m.faces.size()) << name;
    EXPECT_EQ(r.vertices.size(), m.vertices.size()) << name;
    EXPECT_NEAR(test::Volume(r) / volume, 1.0, 1e-6) << name;
    EXPECT_NO_THROW(internal::CheckMesh(r, name)) << name;
  }
}

TEST(ReadMeshFile, ObjPolygonsSlashesNegativeIndicesAndComments) {
  TempDir dir;
  // A cube of quads, with texture/normal indices and relative (negative) indices.
  WriteText(
      dir / "cube.obj",
      "# cube\no cube\nv 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nv 0 0 1\nv 1 0 1\nv 1 1 1\nv 0 1 1\n"
      "vn 0 0 1\nvt 0 0\nf 1/1/1 4/1/1 3/1/1 2/1/1\nf 5//1 6//1 7//1 8//1\nf 1 2 6 5\n"
      "f 2 3 7 6\nf 3 4 8 7\nf -8 -4 -1 -5\n");
  const TriangleMesh m = ReadMeshFile(dir / "cube.obj");
  EXPECT_EQ(m.faces.size(), 12u);
  EXPECT_NEAR(test::Volume(m), 1.0, 1e-12);
  EXPECT_NO_THROW(internal::CheckMesh(m, "cube.obj"));
}

TEST(ReadMeshFile, PlyWithExtraPropertiesAndElements) {
  TempDir dir;
  WriteText(dir / "t.ply",
            "ply\nformat ascii 1.0\nelement vertex 4\nproperty double x\nproperty double y\n"
            "property double z\nproperty uchar red\nelement face 4\nproperty list uchar int "
            "vertex_indices\nproperty int flags\nelement edge 1\nproperty int a\nproperty int b\n"
            "end_header\n0 0 0 1\n1 0 0 1\n0 1 0 1\n0 0 1 1\n3 0 2 1 7\n3 0 1 3 7\n3 0 3 2 7\n"
            "3 1 2 3 7\n0 1\n");
  const TriangleMesh m = ReadMeshFile(dir / "t.ply");
  EXPECT_EQ(m.faces.size(), 4u);
  EXPECT_NEAR(test::Volume(m), 1.0 / 6, 1e-12);
}

void ExpectInvalid(const std::filesystem::path& p, const std::string& fragment);

// The icosphere as binary PLY of either byte order: float x y z plus a double property that is
// not read, an int32 flag after the face list, and an extra element after the faces.
std::string BinaryPly(const TriangleMesh& m, bool big_endian) {
  auto put = [&](std::string& out, const void* p, size_t n) {
    std::string b(static_cast<const char*>(p), n);
    if (big_endian == (std::endian::native == std::endian::little))
      std::reverse(b.begin(), b.end());
    out += b;
  };
  std::string s = fmt::format(
      "ply\nformat {} 1.0\ncomment ct2dem test\nelement vertex {}\nproperty float x\n"
      "property float y\nproperty float z\nproperty double quality\nelement face {}\n"
      "property list uchar uint vertex_indices\nproperty int flags\nelement extra 1\n"
      "property list ushort short items\nend_header\n",
      big_endian ? "binary_big_endian" : "binary_little_endian", m.vertices.size(), m.faces.size());
  for (const auto& v : m.vertices) {
    for (double c : v) {
      const auto f = static_cast<float>(c);
      put(s, &f, 4);
    }
    const double q = 0.5;
    put(s, &q, 8);
  }
  for (const auto& f : m.faces) {
    const uint8_t n = 3;
    s += static_cast<char>(n);
    for (int32_t i : f) {
      const auto u = static_cast<uint32_t>(i);
      put(s, &u, 4);
    }
    const int32_t flags = 7;
    put(s, &flags, 4);
  }
  const uint16_t items = 2;
  const int16_t item[2] = {-1, 1};
  put(s, &items, 2);
  put(s, &item[0], 2);
  put(s, &item[1], 2);
  return s;
}

// Binary PLY of both byte orders (the shape stage read only little-endian, packing only ASCII
// before their readers became one): same faces and vertices as the mesh written, volume within
// float precision; a truncated file names the element and row.
TEST(ReadMeshFile, BinaryPlyOfBothByteOrders) {
  TempDir dir;
  const TriangleMesh m = Icosphere(1e-3, 2);
  const double volume = test::Volume(m);
  for (bool big : {false, true}) {
    const std::string name = big ? "big.ply" : "little.ply";
    const std::string bytes = BinaryPly(m, big);
    WriteText(dir / name, bytes);
    const TriangleMesh r = ReadMeshFile(dir / name);
    ASSERT_EQ(r.faces.size(), m.faces.size()) << name;
    ASSERT_EQ(r.vertices.size(), m.vertices.size()) << name;
    EXPECT_EQ(r.faces, m.faces) << name;
    EXPECT_NEAR(test::Volume(r) / volume, 1.0, 1e-6) << name;
    WriteText(dir / ("cut_" + name), bytes.substr(0, bytes.size() - 40));
    ExpectInvalid(dir / ("cut_" + name), "element 'face'");
  }
}

void ExpectInvalid(const std::filesystem::path& p, const std::string& fragment) {
  try {
    ReadMeshFile(p);
    FAIL() << p << " accepted";
  } catch (const InvalidArgument& e) {
    EXPECT_NE(std::string(e.what()).find(fragment), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find(p.filename().string()), std::string::npos) << e.what();
  }
}

TEST(ReadMeshFile, MalformedFilesNameTheProblem) {
  TempDir dir;
  WriteText(dir / "a.obj", "v 0 0 0\nv 1 0 0\nf 1 2 3\n");
  ExpectInvalid(dir / "a.obj", "vertex 3");
  WriteText(dir / "b.obj", "v 0 0 nan\n");
  ExpectInvalid(dir / "b.obj", "line 1");
  WriteText(dir / "c.ply", "ply\nformat binary_little_endian 1.0\nend_header\n");
  ExpectInvalid(dir / "c.ply", "needs 'vertex' and 'face'");
  WriteText(dir / "c2.ply", "ply\nformat binary_middle_endian 1.0\nend_header\n");
  ExpectInvalid(dir / "c2.ply", "binary_big_endian");
  WriteText(dir / "d.ply",
            "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\n"
            "property float z\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n"
            "0 0 0\n1 0 0\n");
  ExpectInvalid(dir / "d.ply", "ends inside");
  WriteText(dir / "e.stl", "solid x\n facet normal 0 0 1\n  outer loop\n   vertex 0 0 0\n");
  ExpectInvalid(dir / "e.stl", "endsolid");
  WriteText(dir / "f.stl", std::string(100, '\0'));
  ExpectInvalid(dir / "f.stl", "binary STL");
  WriteText(dir / "g.off", "OFF\n");
  ExpectInvalid(dir / "g.off", "unknown mesh file type");
  WriteText(dir / "h.obj", "# nothing\n");
  ExpectInvalid(dir / "h.obj", "no faces");
  EXPECT_THROW(ReadMeshFile(dir / "missing.stl"), IoError);
}

// Mutated valid files (random byte flips, truncation, insertions) either parse or throw
// InvalidArgument: never a crash, hang or another exception type. 150 mutants per format.
TEST(ReadMeshFile, SurvivesMutatedInput) {
  TempDir dir;
  const TriangleMesh m = Icosphere(1.0, 0);
  test::WriteAsciiStl((dir / "s.stl").string(), m);
  test::WriteBinaryStl((dir / "b.stl").string(), m);
  test::WriteObj((dir / "o.obj").string(), m);
  test::WritePly((dir / "p.ply").string(), m);
  std::mt19937_64 rng(99);
  for (const char* name : {"s.stl", "b.stl", "o.obj", "p.ply"}) {
    const std::string good = ReadText(dir / name);
    const std::string ext = std::filesystem::path(name).extension().string();
    for (int k = 0; k < 150; ++k) {
      std::string bad = good;
      const int kind = static_cast<int>(rng() % 3);
      if (kind == 0) {
        for (int f = 0; f < 1 + static_cast<int>(rng() % 8); ++f) {
          bad[rng() % bad.size()] = static_cast<char>(rng() % 256);
        }
      } else if (kind == 1) {
        bad.resize(rng() % bad.size());
      } else {
        bad.insert(rng() % bad.size(), std::string(1 + rng() % 5, static_cast<char>(rng() % 128)));
      }
      const auto path = dir / ("m" + ext);
      WriteText(path, bad);
      try {
        const TriangleMesh r = ReadMeshFile(path);
        for (const auto& f : r.faces) {
          for (int32_t v : f) {
            ASSERT_GE(v, 0);
            ASSERT_LT(static_cast<size_t>(v), r.vertices.size());
          }
        }
      } catch (const InvalidArgument&) {
      }
    }
  }
}

}  // namespace
}  // namespace ct2dem::packing
