#include "shape/cli.h"

#include <gtest/gtest.h>

#include <cmath>
#include <fstream>
#include <numbers>

#include "core/cli.h"
#include "core/h5.h"
#include "core/provenance.h"
#include "core/shapes_schema.h"
#include "core/table.h"
#include "tests/shape/shape_test_util.h"
#include "tests/support/test_support.h"

namespace ct2dem::shape {
namespace {

using ::ct2dem::testing::CallWithArgs;
using ::ct2dem::testing::ListFiles;
using ::ct2dem::testing::TempDir;
using testing::SyntheticGrain;

constexpr double kVoxel = 2e-5;

int RunCli(std::vector<std::string> args) {
  args.insert(args.begin(), "ct2dem-shape");
  args.push_back("--progress=none");
  args.push_back("-q");
  return CallWithArgs([](int argc, char** argv) { return RunMain("shape", argc, argv, RunShape); },
                      args);
}

// Three grains of radius ~12 voxels in a 40 x 40 x 88 volume; grain 3 (centre z = 78) is cut by
// the last slice, so it touches the border. Optional small grain 4 (radius 3 voxels, too small for
// degree 20).
struct Fixture {
  std::array<uint64_t, 3> shape{88, 40, 40};
  std::vector<uint32_t> labels;
  std::vector<float> gray;
  explicit Fixture(bool small_grain = false) {
    std::vector<SyntheticGrain> g(3);
    for (int i = 0; i < 3; ++i) {
      g[static_cast<size_t>(i)].id = static_cast<uint32_t>(i + 1);
      g[static_cast<size_t>(i)].coefficients =
          testing::RandomGrainCoefficients(6, 12.0, 0.1, static_cast<uint64_t>(10 + i));
    }
    g[0].centre = {19.5, 19.5, 20.0};
    g[1].centre = {19.5, 19.5, 50.0};
    g[2].centre = {19.5, 19.5, 78.0};
    if (small_grain) {
      SyntheticGrain s;
      s.id = 4;
      s.coefficients = {3.0 * 2 * std::sqrt(std::numbers::pi)};
      s.centre = {5, 5, 35};
      g.push_back(s);
    }
    labels = testing::Rasterize(shape, g, &gray);
  }
  void Write(const std::filesystem::path& p, bool with_gray = true) const {
    testing::WriteLabels(p, shape, labels, kVoxel, with_gray ? &gray : nullptr);
  }
};

TEST(ShapeCli, EndToEndWritesShapesVtpAndStl) {
  TempDir dir;
  Fixture fx;
  fx.Write(dir / "labels.h5");
  ASSERT_EQ(RunCli({(dir / "labels.h5").string(), "-o", (dir / "shapes.h5").string(), "--vtp",
                    (dir / "all.vtp").string(), "--stl-grain", "2", "--stl",
                    (dir / "g2.stl").string(), "--fingerprint", "abc"}),
            0);
  h5::File f = OpenShapesFile(dir / "shapes.h5");
  const ProvenanceInfo info = ReadProvenance(f);
  EXPECT_EQ(info.fingerprint, "abc");
  EXPECT_NE(info.options.find("\"degree\":20"), std::string::npos);
  const auto shapes = ReadShapes(f);
  ASSERT_EQ(shapes.size(), 2u);  // grain 3 is on the border
  EXPECT_EQ(shapes[0].id, 1u);
  EXPECT_EQ(shapes[1].id, 2u);
  for (const ShapeRecord& s : shapes) {
    EXPECT_EQ(s.degree, 20);
    EXPECT_EQ(s.mesh.vertices.size(), 2562u);
    EXPECT_EQ(s.mesh.faces.size(), 5120u);
    EXPECT_TRUE(s.star_shaped);
    const double v = 4.0 / 3 * std::numbers::pi * std::pow(12 * kVoxel, 3);
    EXPECT_NEAR(s.volume / v, 1.0, 0.1);  // radius 12 perturbed by ~10 %
    EXPECT_NEAR(s.equivalent_diameter, std::cbrt(6 * s.volume / std::numbers::pi), 1e-15);
  }
  // Diagnostics columns: the voxel centroid is the frame origin for these compact grains.
  {
    const h5::Group g = f.OpenGroup("grains");
    const auto moved = table::Read<int32_t>(g, "origin_moved", 2);
    const auto vc = table::ReadArray<double, 3>(g, "voxel_centroid", 2);
    for (size_t i = 0; i < 2; ++i) {
      EXPECT_EQ(moved[i], 0);
      for (size_t a = 0; a < 3; ++a) EXPECT_DOUBLE_EQ(vc[i][a], shapes[i].centroid[a]);
    }
  }
  // The optional CGAL test agrees (and is recorded in the options).
  ASSERT_EQ(RunCli({(dir / "labels.h5").string(), "-o", (dir / "checked.h5").string(),
                    "--check-self-intersection", "--grains", "1"}),
            0);
  EXPECT_NE(ReadProvenance(OpenShapesFile(dir / "checked.h5"))
                .options.find("\"check_self_intersection\":true"),
            std::string::npos);
  EXPECT_TRUE(std::filesystem::exists(dir / "all.vtp"));
  EXPECT_TRUE(std::filesystem::exists(dir / "g2.stl"));
  EXPECT_EQ(std::filesystem::file_size(dir / "g2.stl"), 84u + 50u * 5120u);

  // The exported STL (world coordinates) fits back through the least-squares path.
  ASSERT_EQ(
      RunCli({(dir / "g2.stl").string(), "-o", (dir / "from_stl.h5").string(), "--degree", "12"}),
      0);
  h5::File g = OpenShapesFile(dir / "from_stl.h5");
  const auto back = ReadShapes(g);
  ASSERT_EQ(back.size(), 1u);
  EXPECT_NEAR(back[0].volume / shapes[1].volume, 1.0, 0.01);
  for (int a = 0; a < 3; ++a) {
    EXPECT_NEAR(back[0].centroid[static_cast<size_t>(a)],
                shapes[1].centroid[static_cast<size_t>(a)], 0.2 * kVoxel);
  }
}

TEST(ShapeCli, SelectionShardAndBorder) {
  TempDir dir;
  Fixture fx;
  fx.Write(dir / "labels.h5", false);
  const std::string in = (dir / "labels.h5").string();
  auto ids = [&](const std::string& name) {
    h5::File f = OpenShapesFile(dir / name);
    std::vector<uint32_t> out;
    for (const auto& s : ReadShapes(f)) out.push_back(s.id);
    return out;
  };
  ASSERT_EQ(RunCli({in, "-o", (dir / "a.h5").string()}), 0);
  EXPECT_EQ(ids("a.h5"), (std::vector<uint32_t>{1, 2}));
  ASSERT_EQ(RunCli({in, "-o", (dir / "b.h5").string(), "--keep-border"}), 0);
  EXPECT_EQ(ids("b.h5"), (std::vector<uint32_t>{1, 2, 3}));
  ASSERT_EQ(RunCli({in, "-o", (dir / "c.h5").string(), "--keep-border", "--grains", "3,1"}), 0);
  EXPECT_EQ(ids("c.h5"), (std::vector<uint32_t>{1, 3}));
  ASSERT_EQ(RunCli({in, "-o", (dir / "d.h5").string(), "--keep-border", "--shard", "1/2"}), 0);
  EXPECT_EQ(ids("d.h5"), (std::vector<uint32_t>{2}));
  // More shards than grains: the empty part is still a valid (empty) shapes file.
  ASSERT_EQ(RunCli({in, "-o", (dir / "empty.h5").string(), "--shard", "5/6"}), 0);
  EXPECT_TRUE(ids("empty.h5").empty());
  ASSERT_EQ(RunCli({in, "-o", (dir / "e.h5").string(), "--target-error", "0.5", "--max-degree",
                    "16", "--mesh-level", "2", "--threads", "2"}),
            0);
  h5::File f = OpenShapesFile(dir / "e.h5");
  for (const auto& s : ReadShapes(f)) {
    EXPECT_LE(s.degree, 16);
    EXPECT_LE(s.fit_rms, 0.5 * kVoxel);
    EXPECT_EQ(s.mesh.faces.size(), 320u);
  }
}

// Same output for 1 and 2 threads (grains are independent; no reductions across grains).
TEST(ShapeCli, DeterministicAcrossThreadCounts) {
  TempDir dir;
  Fixture fx;
  fx.Write(dir / "labels.h5");
  const std::string in = (dir / "labels.h5").string();
  ASSERT_EQ(RunCli({in, "-o", (dir / "t1.h5").string(), "--threads", "1"}), 0);
  ASSERT_EQ(RunCli({in, "-o", (dir / "t2.h5").string(), "--threads", "2"}), 0);
  h5::File a = OpenShapesFile(dir / "t1.h5"), b = OpenShapesFile(dir / "t2.h5");
  const auto sa = ReadShapes(a), sb = ReadShapes(b);
  ASSERT_EQ(sa.size(), sb.size());
  for (size_t i = 0; i < sa.size(); ++i) {
    EXPECT_EQ(sa[i].coefficients, sb[i].coefficients);
    EXPECT_EQ(sa[i].mesh.vertices, sb[i].mesh.vertices);
    EXPECT_EQ(sa[i].roundness, sb[i].roundness);
    // CGAL's hull comes out in a heap-dependent order; ConvexHullVolume sums it canonically.
    EXPECT_EQ(sa[i].convexity, sb[i].convexity);
  }
}

// Every dataset of shapes.h5 under /grains, /sh and /meshes, element for element (read as
// double: exact for every stored type).
void ExpectSameContent(const std::filesystem::path& a, const std::filesystem::path& b) {
  h5::File fa = h5::File::Open(a), fb = h5::File::Open(b);
  for (const char* group : {"grains", "sh", "meshes"}) {
    const h5::Group ga = fa.OpenGroup(group), gb = fb.OpenGroup(group);
    ASSERT_EQ(ga.List(), gb.List()) << group;
    for (const std::string& name : ga.List()) {
      h5::Dims da, db;
      const auto va = ga.Read<double>(name, &da), vb = gb.Read<double>(name, &db);
      EXPECT_EQ(da, db) << group << "/" << name;
      EXPECT_TRUE(va == vb) << group << "/" << name << " differs";
    }
  }
}

// The read budget (batches of z slabs, each slab buffer reused) and the input's layout (/gray
// chunked + deflated and decoded by ChunkReader on all threads, or contiguous and read by
// H5Dread) must not change a bit of the output. With --read-budget-mb 1 (131,072 voxels = 81 z
// planes of 40 × 40) the three grains go in two batches (z 2-68 and 55-87 with the margin).
TEST(ShapeCli, ReadBudgetAndLayoutDoNotChangeOutput) {
  TempDir dir;
  Fixture fx;
  fx.Write(dir / "chunked.h5");
  testing::WriteLabels(dir / "contiguous.h5", fx.shape, fx.labels, kVoxel, &fx.gray, true);
  const std::string chunked = (dir / "chunked.h5").string();
  ASSERT_EQ(RunCli({chunked, "-o", (dir / "one.h5").string(), "--keep-border", "--threads", "2"}),
            0);
  for (const char* threads : {"1", "2"}) {
    ASSERT_EQ(RunCli({chunked, "-o", (dir / "batches.h5").string(), "--keep-border", "--threads",
                      threads, "--read-budget-mb", "1"}),
              0);
    ExpectSameContent(dir / "one.h5", dir / "batches.h5");
    ASSERT_EQ(RunCli({(dir / "contiguous.h5").string(), "-o", (dir / "contig.h5").string(),
                      "--keep-border", "--threads", threads, "--read-budget-mb", "1"}),
              0);
    ExpectSameContent(dir / "one.h5", dir / "contig.h5");
  }
  h5::File f = OpenShapesFile(dir / "one.h5");
  EXPECT_EQ(ReadShapes(f).size(), 3u);
  EXPECT_NE(RunCli({chunked, "-o", (dir / "bad.h5").string(), "--read-budget-mb", "0"}), 0);
  EXPECT_FALSE(std::filesystem::exists(dir / "bad.h5"));
}

// Batches whose slabs share a row of 64-plane chunks: the slab before reads to the end of that
// row and the next one starts from the shared planes (moved to the front of the buffers) instead
// of inflating the row again. Five grains stacked in z in a 200 x 40 x 40 volume; with
// --read-budget-mb 2 (163 planes of 40 x 40, two chunk rows and more) they go in batches cut one
// chunk row short of that. Same output as one batch, on 1 and 2 threads, with /gray decoded by
// chunks and read by H5Dread (contiguous).
TEST(ShapeCli, BatchesSharingAChunkRowGiveTheSameOutput) {
  TempDir dir;
  const std::array<uint64_t, 3> shape{200, 40, 40};
  std::vector<SyntheticGrain> g(5);
  for (size_t i = 0; i < g.size(); ++i) {
    g[i].id = static_cast<uint32_t>(i + 1);
    g[i].coefficients = testing::RandomGrainCoefficients(6, 12.0, 0.1, 20 + i);
    g[i].centre = {19.5, 19.5, 20.0 + 40.0 * static_cast<double>(i)};
  }
  std::vector<float> gray;
  const std::vector<uint32_t> labels = testing::Rasterize(shape, g, &gray);
  testing::WriteLabels(dir / "chunked.h5", shape, labels, kVoxel, &gray);
  testing::WriteLabels(dir / "contiguous.h5", shape, labels, kVoxel, &gray, true);
  ASSERT_EQ(RunCli({(dir / "chunked.h5").string(), "-o", (dir / "one.h5").string(), "--degree", "8",
                    "--threads", "2"}),
            0);
  for (const char* threads : {"1", "2"}) {
    for (const char* input : {"chunked.h5", "contiguous.h5"}) {
      SCOPED_TRACE(std::string(input) + ", threads " + threads);
      ASSERT_EQ(RunCli({(dir / input).string(), "-o", (dir / "batches.h5").string(), "--degree",
                        "8", "--threads", threads, "--read-budget-mb", "2"}),
                0);
      ExpectSameContent(dir / "one.h5", dir / "batches.h5");
    }
  }
  EXPECT_EQ(ReadShapes(OpenShapesFile(dir / "one.h5")).size(), 5u);
}

// Without --skip-bad, --vtp and --stl each grain's vertices go to shapes.h5 as soon as it is
// fitted (at its row of /meshes/vertices, in whatever order the threads finish), otherwise they
// are kept until the end and written with the rest: the same file content either way, on 1 and
// 2 threads, in one batch or several (--read-budget-mb 1: two batches, the fits out of grain
// order).
TEST(ShapeCli, VerticesWrittenWhileFittingGiveTheSameContent) {
  TempDir dir;
  Fixture fx;
  fx.Write(dir / "labels.h5");
  const std::string in = (dir / "labels.h5").string();
  ASSERT_EQ(RunCli({in, "-o", (dir / "kept.h5").string(), "--keep-border", "--skip-bad"}), 0);
  for (const char* threads : {"1", "2"}) {
    for (const char* budget : {"256", "1"}) {
      SCOPED_TRACE(std::string("threads ") + threads + ", read budget " + budget + " MB");
      ASSERT_EQ(RunCli({in, "-o", (dir / "streamed.h5").string(), "--keep-border", "--threads",
                        threads, "--read-budget-mb", budget}),
                0);
      ExpectSameContent(dir / "kept.h5", dir / "streamed.h5");
      ASSERT_EQ(RunCli({in, "-o", (dir / "vtp.h5").string(), "--keep-border", "--threads", threads,
                        "--read-budget-mb", budget, "--vtp", (dir / "m.vtp").string()}),
                0);
      ExpectSameContent(dir / "kept.h5", dir / "vtp.h5");
    }
  }
  EXPECT_EQ(ReadShapes(OpenShapesFile(dir / "streamed.h5")).size(), 3u);
}

TEST(ShapeCli, BadInputExitsWithoutOutput) {
  TempDir dir;
  Fixture fx(true);
  fx.Write(dir / "labels.h5");
  const std::string in = (dir / "labels.h5").string();
  const std::string out = (dir / "out.h5").string();
  auto no_output = [&] {
    for (const std::string& name : ListFiles(dir.path())) {
      EXPECT_TRUE(name == "labels.h5" || name == "shapes.h5" || name == "open.stl" ||
                  name == "notes.txt")
          << "left behind: " << name;
    }
  };
  EXPECT_EQ(RunCli({(dir / "missing.h5").string(), "-o", out}), 2);
  no_output();
  // Grain 4 is too small for degree 20.
  EXPECT_EQ(RunCli({in, "-o", out}), 2);
  no_output();
  EXPECT_EQ(RunCli({in, "-o", out, "--grains", "99"}), 2);
  no_output();
  EXPECT_EQ(RunCli({in, "-o", out, "--degree", "-3"}), 2);
  EXPECT_EQ(RunCli({in, "-o", out, "--shard", "2/2"}), 2);
  EXPECT_EQ(RunCli({in, "-o", out, "--grains", "1", "--stl-grain", "2", "--stl",
                    (dir / "x.stl").string()}),
            2);
  no_output();
  // A ct2dem file of another schema: schema error (exit 3, DESIGN.md).
  ASSERT_EQ(RunCli({in, "-o", (dir / "shapes.h5").string(), "--grains", "1"}), 0);
  EXPECT_EQ(RunCli({(dir / "shapes.h5").string(), "-o", out}), 3);
  no_output();
  {
    std::ofstream txt(dir / "notes.txt");
    txt << "not hdf5\n";
  }
  EXPECT_NE(RunCli({(dir / "notes.txt").string(), "-o", out}), 0);
  no_output();
  // --skip-bad reports grain 4 and fits the rest (grain 3 is on the border).
  ASSERT_EQ(RunCli({in, "-o", out, "--skip-bad"}), 0);
  {
    h5::File f = OpenShapesFile(out);
    EXPECT_EQ(ReadShapes(f).size(), 2u);
  }
  std::filesystem::remove(out);
  // NaN in /gray.
  auto gray = fx.gray;
  gray[(20 * 40 + 19) * 40 + 19] = NAN;
  testing::WriteLabels(dir / "labels.h5", fx.shape, fx.labels, kVoxel, &gray);
  EXPECT_EQ(RunCli({in, "-o", out, "--grains", "1"}), 2);
  no_output();
  // A mesh file that is not closed.
  {
    std::ofstream stl(dir / "open.stl");
    stl << "solid x\nfacet normal 0 0 1\nouter loop\nvertex 0 0 0\nvertex 1 0 0\nvertex 0 1 0\n"
           "endloop\nendfacet\nendsolid x\n";
  }
  EXPECT_EQ(RunCli({(dir / "open.stl").string(), "-o", out}), 2);
  no_output();
}

// Without --skip-bad the error names the bad grain of the lowest id, whatever the order the
// grains are fitted in and the thread count. The ids are reversed against z, so the grains are
// fitted (in the order of their boxes' last plane) from the highest id down: before the rule,
// the first failure stopped the run and 1 thread reported grain 4, 2 threads either.
TEST(ShapeCli, BadGrainReportedIsTheLowestIdOnAnyThreadCount) {
  TempDir dir;
  Fixture fx(true);
  auto labels = fx.labels;
  for (uint32_t& l : labels) {
    if (l != 0) l = 5 - l;  // z = 20 -> 4, the small one (z = 35) -> 1, z = 50 -> 3, z = 78 -> 2
  }
  testing::WriteLabels(dir / "labels.h5", fx.shape, labels, kVoxel, &fx.gray);
  const std::string in = (dir / "labels.h5").string();
  const std::string out = (dir / "out.h5").string();
  for (const char* threads : {"1", "2", "2", "2"}) {
    ::testing::internal::CaptureStderr();
    const int code =
        RunCli({in, "-o", out, "--degree", "150", "--keep-border", "--threads", threads});
    const std::string err = ::testing::internal::GetCapturedStderr();
    EXPECT_EQ(code, 2);
    EXPECT_NE(err.find("shape: grain 1: has"), std::string::npos) << threads << " threads: " << err;
    EXPECT_FALSE(std::filesystem::exists(out));
  }
}

TEST(ShapeCli, ExecutableRuns) {
  if (::ct2dem::testing::BinDir().empty()) GTEST_SKIP() << "CT2DEM_BIN_DIR not set (run via ctest)";
  const auto r = ::ct2dem::testing::RunCommand(
      (::ct2dem::testing::BinDir() / "ct2dem-shape").string() + " --help");
  EXPECT_EQ(r.exit_code, 0) << r.output;
  EXPECT_NE(r.output.find("--target-error"), std::string::npos);
}

}  // namespace
}  // namespace ct2dem::shape
