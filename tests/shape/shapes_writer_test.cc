#include "shape/shapes_writer.h"

#include <fmt/format.h>
#include <gtest/gtest.h>

#include <random>

#include "core/error.h"
#include "core/sh_basis.h"
#include "shape/mesh.h"
#include "tests/support/test_support.h"

namespace ct2dem::shape {
namespace {

using ::ct2dem::testing::TempDir;

// `n` records as the shape stage makes them: icosphere meshes of `level` (faces the
// icosphere's, vertices scaled at random), degrees mixed up to 6 (zero padding of /sh), plus
// some odd ones: a grain without a mesh, a grain whose faces are not the icosphere's (so a
// chunk differs from its neighbours) and a grain with fewer vertices, unless `odd` is false.
std::vector<ShapeRecord> Records(size_t n, int level, uint64_t seed, bool odd = true) {
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> u(0.5, 1.5);
  const TriangleMesh sphere = Icosphere(level);
  std::vector<ShapeRecord> out(n);
  for (size_t i = 0; i < n; ++i) {
    ShapeRecord& g = out[i];
    g.id = static_cast<uint32_t>(3 * i + 1);
    g.degree = static_cast<int32_t>(i % 7);
    g.centroid = {u(rng), u(rng), u(rng)};
    for (double& r : g.rotation) r = u(rng);
    g.fit_rms = u(rng);
    g.star_shaped = i % 5 != 0;
    g.volume = u(rng);
    g.area = u(rng);
    g.equivalent_diameter = u(rng);
    g.principal_lengths = {u(rng), u(rng), u(rng)};
    g.sphericity = u(rng);
    g.elongation = u(rng);
    g.flatness = u(rng);
    g.convexity = u(rng);
    g.roundness = u(rng);
    g.coefficients.resize(static_cast<size_t>(sh::CoefficientCount(g.degree)));
    for (double& c : g.coefficients) c = u(rng) - 1;
    if (odd && i % 97 == 13) continue;  // no mesh
    g.mesh = sphere;
    for (auto& v : g.mesh.vertices) {
      const double s = u(rng);
      for (double& x : v) x *= s;
    }
    if (odd && i % 211 == 7) std::swap(g.mesh.faces[3][0], g.mesh.faces[3][1]);
    if (odd && i % 307 == 11) {
      g.mesh.vertices.resize(g.mesh.vertices.size() / 2);
      g.mesh.faces.resize(g.mesh.faces.size() / 3);
    }
  }
  return out;
}

// Every dataset of /grains, /sh and /meshes of `b` equals `a`'s: names, element type, shape,
// chunk shape and filters, values; chunked datasets also stored chunk by chunk with the same
// bytes and filter masks.
void ExpectSameShapes(const h5::File& a, const h5::File& b) {
  for (const char* group : {"grains", "sh", "meshes"}) {
    const h5::Group ga = a.OpenGroup(group), gb = b.OpenGroup(group);
    ASSERT_EQ(ga.List(), gb.List()) << group;
    for (const std::string& name : ga.List()) {
      SCOPED_TRACE(std::string(group) + "/" + name);
      const h5::Dataset da = ga.OpenDataset(name), db = gb.OpenDataset(name);
      ASSERT_EQ(da.type(), db.type());
      ASSERT_EQ(da.dims(), db.dims());
      const h5::ChunkLayout la = da.Layout(), lb = db.Layout();
      EXPECT_EQ(la.chunk, lb.chunk);
      EXPECT_EQ(la.filters, lb.filters);
      EXPECT_EQ(da.Read<double>(), db.Read<double>());
      EXPECT_EQ(da.AttributeNames(), db.AttributeNames());
      if (la.chunk.empty()) continue;
      const h5::Dims d = da.dims();
      for (uint64_t r = 0; r < d[0]; r += la.chunk[0]) {
        std::vector<uint8_t> ra, rb;
        uint32_t ma = 0, mb = 0;
        ASSERT_TRUE(da.ReadRawChunk({r, 0}, ra, ma));
        ASSERT_TRUE(db.ReadRawChunk({r, 0}, rb, mb));
        EXPECT_EQ(ra, rb) << "chunk at row " << r;
        EXPECT_EQ(ma, mb);
      }
    }
  }
  EXPECT_EQ(a.OpenDataset("sh/coefficients").Get<int32_t>("degree"),
            b.OpenDataset("sh/coefficients").Get<int32_t>("degree"));
}

// WriteShapesParallel against core's WriteShapes on the same records: large sets (faces and
// coefficients deflated by chunks here, with equal neighbouring chunks and odd grains), a small
// set (columns too small to be compressed, written through HDF5), an empty set; 1 and 3
// threads; and the meshes given apart from the records (MeshViews) instead of in them.
TEST(ShapesWriter, SameFileAsWriteShapes) {
  TempDir dir;
  struct Case {
    size_t n;
    int level;
    bool odd;
  };
  // 1024 grains of 320 faces: HDF5's chunks of /meshes/faces are 81,920 rows = 256 grains, all
  // four the same bytes (deflated once per thread's range).
  for (const Case c : {Case{1024, 2, false}, Case{1500, 2, true}, Case{700, 3, true},
                       Case{3, 1, true}, Case{0, 1, true}}) {
    const std::vector<ShapeRecord> records = Records(c.n, c.level, 7 + c.n, c.odd);
    const auto ref_path = dir / fmt::format("ref_{}.h5", c.n);
    {
      h5::File f = h5::File::Create(ref_path);
      WriteShapes(f, records);
      f.Commit();
    }
    const h5::File ref = h5::File::Open(ref_path);
    for (int threads : {1, 3}) {
      for (bool views : {false, true}) {
        SCOPED_TRACE(
            fmt::format("{} grains, level {}, {} threads, views {}", c.n, c.level, threads, views));
        std::vector<ShapeRecord> stripped = records;
        MeshViews mv;
        if (views) {
          for (size_t i = 0; i < records.size(); ++i) {
            mv.vertices.emplace_back(records[i].mesh.vertices);
            mv.faces.emplace_back(records[i].mesh.faces);
            stripped[i].mesh = {};
          }
        }
        const auto path = dir / fmt::format("new_{}_{}_{}.h5", c.n, threads, views);
        {
          h5::File f = h5::File::Create(path);
          WriteShapesParallel(f, stripped, mv, threads);
          f.Commit();
        }
        ExpectSameShapes(ref, h5::File::Open(path));
        if (views && c.n > 0) {
          EXPECT_EQ(ReadShapes(h5::File::Open(path), {records[1].id})[0].mesh.faces,
                    records[1].mesh.faces);
        }
      }
    }
  }
}

TEST(ShapesWriter, RefusesACoefficientCountThatIsNotTheDegrees) {
  TempDir dir;
  std::vector<ShapeRecord> records = Records(4, 1, 3);
  records[2].coefficients.pop_back();
  h5::File f = h5::File::Create(dir / "bad.h5");
  EXPECT_THROW(WriteShapesParallel(f, records, {}, 2), Error);
}

}  // namespace
}  // namespace ct2dem::shape
