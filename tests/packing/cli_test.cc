// RunPacking end to end, in-process, on files written by the test.
#include "core/cli.h"

#include <gtest/gtest.h>

#include <cmath>
#include <numbers>

#include "core/agglomerates_schema.h"
#include "core/h5.h"
#include "core/provenance.h"
#include "core/shapes_schema.h"
#include "packing/packing.h"
#include "tests/packing/test_meshes.h"
#include "tests/support/test_support.h"

namespace ct2dem {
namespace {

using ::ct2dem::testing::CallWithArgs;
using ::ct2dem::testing::ListFiles;
using ::ct2dem::testing::TempDir;
using packing::Icosphere;

int RunTool(std::vector<std::string> args) {
  args.insert(args.begin(), "ct2dem-packing");
  args.push_back("--progress");
  args.push_back("none");
  args.push_back("-q");
  return CallWithArgs(
      [](int argc, char** argv) { return RunMain("packing", argc, argv, RunPacking); }, args);
}

ShapeRecord Record(uint32_t id, TriangleMesh mesh, std::vector<double> coefficients, int degree) {
  ShapeRecord r;
  r.id = id;
  r.degree = degree;
  r.coefficients = std::move(coefficients);
  r.mesh = std::move(mesh);
  r.volume = packing::test::Volume(r.mesh);
  r.equivalent_diameter = std::cbrt(6 * r.volume / std::numbers::pi);
  r.centroid = {1e-3 * id, 2e-3, -1e-3};
  r.rotation = {0, -1, 0, 1, 0, 0, 0, 0, 1};  // 90° about z
  return r;
}

// shapes.h5 with a sphere (3), an ellipsoid (5) and an SH grain (8), with provenance.
void WriteShapesFile(const std::filesystem::path& path) {
  const double y00 = 1 / std::sqrt(4 * std::numbers::pi);
  std::vector<ShapeRecord> grains;
  grains.push_back(Record(3, Icosphere(1e-3, 3), {1e-3 / y00}, 0));
  grains.push_back(Record(5, packing::test::Ellipsoid(1.6e-3, 1e-3, 0.8e-3, 3), {1e-3 / y00}, 0));
  std::vector<double> c;
  TriangleMesh sh = packing::test::ShSurface(1e-3, 3, &c);
  grains.push_back(Record(8, std::move(sh), c, 3));
  h5::File f = h5::File::Create(path);
  Provenance p;
  p.schema = std::string(kShapesSchema);
  p.version = kShapesVersion;
  p.tool = "packing-test";
  p.options = Json::MakeObject();
  WriteProvenance(f, p);
  WriteShapes(f, grains);
  f.Commit();
}

TEST(RunPacking, ShapesFileToAgglomeratesWithControlsAndVtu) {
  TempDir dir;
  WriteShapesFile(dir / "shapes.h5");
  ASSERT_EQ(RunTool({(dir / "shapes.h5").string(), "-o", (dir / "agg.h5").string(), "--ratio", "5",
                     "--grains", "3,8", "--control-spheres", "--vtu", (dir / "agg.vtu").string()}),
            0);
  EXPECT_TRUE(std::filesystem::exists(dir / "agg.vtu"));
  h5::File f = OpenAgglomeratesFile(dir / "agg.h5");
  const ProvenanceInfo info = ReadProvenance(f);
  EXPECT_EQ(info.schema, kAgglomeratesSchema);
  EXPECT_NE(info.options.find("\"ratio\":5"), std::string::npos) << info.options;
  EXPECT_NE(info.inputs.find("shapes.h5"), std::string::npos);
  h5::File shapes_file = OpenShapesFile(dir / "shapes.h5");
  const auto shapes = ReadShapes(shapes_file, {3, 8});
  const auto aggs = ReadAgglomerates(f);
  ASSERT_EQ(aggs.size(), 4u);
  const std::vector<uint32_t> ids{3, 3, 8, 8}, controls{0, 3, 0, 8};
  for (size_t i = 0; i < 4; ++i) {
    EXPECT_EQ(aggs[i].id, ids[i]);
    EXPECT_EQ(aggs[i].control_of, controls[i]);
    const ShapeRecord& s = shapes[i / 2];
    EXPECT_EQ(aggs[i].centroid, s.centroid);
    EXPECT_EQ(aggs[i].rotation, s.rotation);
    EXPECT_DOUBLE_EQ(aggs[i].grain_volume, s.volume);
    EXPECT_DOUBLE_EQ(aggs[i].equivalent_diameter, s.equivalent_diameter);
    EXPECT_GT(aggs[i].radii.size(), 20u);
    EXPECT_GT(aggs[i].coordination, 3.0);
    EXPECT_LT(std::abs(aggs[i].volume_error), 0.5);
    EXPECT_GT(aggs[i].hausdorff, 0.0);
    EXPECT_LE(aggs[i].rms_distance, aggs[i].hausdorff);
    EXPECT_LE(aggs[i].max_overlap, 0.01);
  }
  // Positions are in the grain frame: inside the grain's own surface (sphere 3: |p| + r ≤ R).
  for (size_t b = 0; b < aggs[0].radii.size(); ++b) {
    const auto& p = aggs[0].positions[b];
    EXPECT_LE(std::sqrt(p[0] * p[0] + p[1] * p[1] + p[2] * p[2]) + aggs[0].radii[b],
              1e-3 * (1 + 1e-12));
  }
}

std::vector<Agglomerate> ReadAll(const std::filesystem::path& p) {
  return ReadAgglomerates(OpenAgglomeratesFile(p));
}

void ExpectSame(const std::vector<Agglomerate>& a, const std::vector<Agglomerate>& b) {
  ASSERT_EQ(a.size(), b.size());
  for (size_t i = 0; i < a.size(); ++i) {
    EXPECT_EQ(a[i].positions, b[i].positions);
    EXPECT_EQ(a[i].radii, b[i].radii);
    EXPECT_EQ(a[i].bonds, b[i].bonds);
    EXPECT_EQ(a[i].bond_radii, b[i].bond_radii);
    EXPECT_EQ(a[i].solid_fraction, b[i].solid_fraction);
    EXPECT_EQ(a[i].volume_error, b[i].volume_error);
    EXPECT_EQ(a[i].hausdorff, b[i].hausdorff);
    EXPECT_EQ(a[i].fabric, b[i].fabric);
  }
}

// Each agglomerate's generator is seeded from (seed, grain id), so 1 and 2 threads give the same
// file contents, and so does a run on a subset of the grains.
TEST(RunPacking, SameSeedSameContentsForOneAndTwoThreads) {
  TempDir dir;
  WriteShapesFile(dir / "shapes.h5");
  const std::string in = (dir / "shapes.h5").string();
  ASSERT_EQ(RunTool({in, "-o", (dir / "t1.h5").string(), "--ratio", "4", "--threads", "1", "--seed",
                     "5"}),
            0);
  ASSERT_EQ(RunTool({in, "-o", (dir / "t2.h5").string(), "--ratio", "4", "--threads", "2", "--seed",
                     "5"}),
            0);
  ASSERT_EQ(RunTool({in, "-o", (dir / "s6.h5").string(), "--ratio", "4", "--seed", "6"}), 0);
  ASSERT_EQ(RunTool({in, "-o", (dir / "g8.h5").string(), "--ratio", "4", "--seed", "5", "--shard",
                     "1/2"}),
            0);
  const auto t1 = ReadAll(dir / "t1.h5"), t2 = ReadAll(dir / "t2.h5");
  ExpectSame(t1, t2);
  const auto s6 = ReadAll(dir / "s6.h5");
  EXPECT_NE(t1[0].positions, s6[0].positions);
  // --shard 1/2 of (3, 5, 8) is grain 5 alone, packed exactly as in the full run.
  const auto g = ReadAll(dir / "g8.h5");
  ASSERT_EQ(g.size(), 1u);
  EXPECT_EQ(g[0].id, 5u);
  ExpectSame(g, {t1[1]});
}

TEST(RunPacking, MeshFileBecomesGrainOneInItsPrincipalFrame) {
  TempDir dir;
  TriangleMesh m = packing::test::Ellipsoid(0.8e-3, 1.6e-3, 1e-3, 3);  // longest along y
  for (auto& v : m.vertices) v[0] += 5e-3;
  packing::test::WriteBinaryStl((dir / "grain.stl").string(), m);
  ASSERT_EQ(RunTool({(dir / "grain.stl").string(), "-o", (dir / "a.h5").string(), "--ratio", "4"}),
            0);
  const auto aggs = ReadAll(dir / "a.h5");
  ASSERT_EQ(aggs.size(), 1u);
  EXPECT_EQ(aggs[0].id, 1u);
  // Centroid of the file's mesh; first principal axis (world_from_grain column 0) along ±y.
  EXPECT_NEAR(aggs[0].centroid[0], 5e-3, 1e-9);
  EXPECT_NEAR(std::abs(aggs[0].rotation[3]), 1.0, 1e-6);
  EXPECT_NEAR(aggs[0].grain_volume, packing::test::Volume(m), 1e-6 * packing::test::Volume(m));
}

struct BadCase {
  std::string name;
  std::vector<std::string> args;  // {in} is replaced by the input file
  std::string input;              // which input: shapes, open, inverted, selfx, agg
  int code;
  std::string message;
};

// Every bad input of issue 5: a clear message naming the problem, exit 2 (3 for a file of the
// wrong schema, as DESIGN.md maps schema errors), and no output file.
TEST(RunPacking, BadInputExitsWithCodeAndLeavesNoOutput) {
  TempDir dir;
  WriteShapesFile(dir / "shapes.h5");
  TriangleMesh open = Icosphere(1e-3, 2);
  open.faces.pop_back();
  packing::test::WriteObj((dir / "open.obj").string(), open);
  TriangleMesh inverted = Icosphere(1e-3, 2);
  for (auto& f : inverted.faces) std::swap(f[1], f[2]);
  packing::test::WriteAsciiStl((dir / "inverted.stl").string(), inverted);
  TriangleMesh twin = Icosphere(1e-3, 2);
  const auto base = static_cast<int32_t>(twin.vertices.size());
  for (auto v : Icosphere(1e-3, 2).vertices) twin.vertices.push_back({v[0] + 5e-4, v[1], v[2]});
  for (auto f : Icosphere(1e-3, 2).faces)
    twin.faces.push_back({f[0] + base, f[1] + base, f[2] + base});
  packing::test::WritePly((dir / "selfx.ply").string(), twin);
  ASSERT_EQ(RunTool({(dir / "shapes.h5").string(), "-o", (dir / "agg.h5").string(), "--ratio", "3",
                     "--grains", "3"}),
            0);
  const std::vector<BadCase> cases = {
      {"open mesh", {}, "open.obj", 2, "mesh is open"},
      {"inverted orientation", {}, "inverted.stl", 2, "inverted"},
      {"self-intersection", {}, "selfx.ply", 2, "intersects itself"},
      {"grain smaller than one ball",
       {"--ball-radius", "5e-3"},
       "shapes.h5",
       2,
       "smaller than one ball"},
      {"r_min > r_max", {"--r-min", "2e-4", "--r-max", "1e-4"}, "shapes.h5", 2, "--r-min"},
      {"unreachable solid fraction",
       {"--solid-fraction", "0.7"},
       "shapes.h5",
       2,
       "cannot be reached"},
      {"empty selection", {"--shard", "5/9"}, "shapes.h5", 2, "holds no grain"},
      {"unknown grain", {"--grains", "3,99"}, "shapes.h5", 2, "grain 99"},
      {"bad grain list", {"--grains", "3,,4"}, "shapes.h5", 2, "--grains"},
      {"radius ratio with a lattice",
       {"--method", "hcp", "--radius-ratio", "1.5"},
       "shapes.h5",
       2,
       "mono-sized"},
      {"lognormal with a lattice",
       {"--method", "fcc", "--size-distribution", "lognormal"},
       "shapes.h5",
       2,
       "mono-sized"},
      {"wrong schema", {}, "agg.h5", 3, "schema"},
      // Missing input: usage error (exit 2, core's RequireInputFile), for both input kinds, and
      // a directory is refused the same way.
      {"missing input", {}, "nothing.h5", 2, "nothing.h5"},
      {"missing mesh file", {}, "nothing.stl", 2, "nothing.stl"},
      {"directory as input", {}, ".", 2, "is a directory"},
  };
  const auto before = ListFiles(dir.path());
  for (const BadCase& c : cases) {
    std::vector<std::string> args = {(dir / c.input).string(), "-o", (dir / "out.h5").string(),
                                     "--vtu", (dir / "out.vtu").string()};
    args.insert(args.end(), c.args.begin(), c.args.end());
    ::testing::internal::CaptureStderr();
    const int code = RunTool(args);
    const std::string err = ::testing::internal::GetCapturedStderr();
    EXPECT_EQ(code, c.code) << c.name << ": " << err;
    EXPECT_NE(err.find(c.message), std::string::npos) << c.name << ": " << err;
    EXPECT_EQ(err.rfind("packing: ", 0), 0u) << c.name << ": " << err;
    EXPECT_EQ(ListFiles(dir.path()), before) << c.name;
  }
}

}  // namespace
}  // namespace ct2dem
