// Slab processing (imaging/slab.h): the labels of a phantom segmented in overlapping z-slabs
// match the in-memory segmentation, the peak estimate respects --memory-limit, and a halo too
// short for the grains stops the run with an error naming --halo.
#include "imaging/slab.h"

#include <gtest/gtest.h>

#include <fstream>

#include "core/error.h"
#include "core/h5.h"
#include "core/labels_schema.h"
#include "imaging/cli.h"
#include "imaging/evaluate.h"
#include "imaging/phantom/phantom.h"
#include "imaging/segment.h"
#include "tests/support/test_support.h"

namespace ct2dem::imaging {
namespace {

namespace fs = std::filesystem;
using ct2dem::testing::TempDir;

// A 128 × 128 × `nz` cylinder phantom at SNR 5 (the accuracy test's settings), written as raw
// uint8, and its in-memory segmentation.
struct Case {
  phantom::Phantom ph;
  fs::path raw;
  ReadOptions read;
  SegmentOptions seg;
  SegmentResult in_memory;
  uint64_t longest = 0;  ///< z-extent of the longest grain in memory (slices)
};

// `copies` > 1 stacks copies of the phantom along z (a taller volume without generating one).
Case MakeCase(const TempDir& dir, int copies = 1) {
  Case c;
  phantom::PhantomOptions po;
  po.size = 128;
  po.grains = 70;
  po.snr = 5;
  po.blur = 1;
  po.seed = 3;
  c.ph = phantom::GeneratePhantom(po);
  c.raw = dir / "grey.raw";
  std::vector<uint8_t> bytes;
  for (int k = 0; k < copies; ++k) bytes.insert(bytes.end(), c.ph.grey.begin(), c.ph.grey.end());
  std::ofstream(c.raw, std::ios::binary)
      .write(reinterpret_cast<const char*>(bytes.data()),
             static_cast<std::streamsize>(bytes.size()));
  c.read.input = c.raw.string();
  c.read.shape = c.ph.geometry.shape;
  c.read.shape[0] *= static_cast<uint64_t>(copies);
  c.seg.voxel_size = c.ph.geometry.voxel_size;
  c.in_memory = Segment(ReadVolume(c.read), c.seg, ProgressMode::kNone);
  for (const GrainRecord& g : c.in_memory.grains) {
    c.longest = std::max<uint64_t>(c.longest, g.bbox_max[2] - g.bbox_min[2] + 1);
  }
  return c;
}

std::vector<uint32_t> ReadLabels(const fs::path& path) {
  h5::File f = h5::File::Open(path);
  return f.OpenDataset("labels").Read<uint32_t>();
}

// Grain boundaries of the stitched result come from the same voxels as in memory, so the two
// agree up to the few voxels where the denoised grey near a cut face differs (it does not: the
// halo exceeds the Gaussian's reach) and grains whose h-maxima dynamics depend on voxels more
// than a halo away. Issue 3's bar: the same grain count and ≥ 99 % matched at IoU ≥ 0.95.
TEST(Slabs, ThreeSlabsMatchTheInMemoryLabelsAndCheckTheHalo) {
  TempDir dir;
  Case c = MakeCase(dir, 2);  // 256 slices: three slabs of 86 core slices + halos fit in it
  ASSERT_LT(c.longest, 60u);
  SlabOptions so;
  so.halo = c.longest + 1;  // just above the longest grain (~45 slices: d50 = 20, elongated)
  so.core_slices = 86;
  std::vector<fs::path> files;
  SegmentResult r;
  {
    h5::File file = h5::File::Create(dir / "labels.h5");
    r = SegmentInSlabs(c.read, c.seg, so, file, false, ProgressMode::kNone, &files);
    file.Commit();
  }
  EXPECT_EQ(r.slabs, 3u);
  EXPECT_EQ(files.size(), 1u);
  const std::vector<uint32_t> labels = ReadLabels(dir / "labels.h5");
  ASSERT_EQ(labels.size(), c.in_memory.labels.size());
  EXPECT_EQ(r.grains.size(), c.in_memory.grains.size());
  EXPECT_FLOAT_EQ(r.threshold, c.in_memory.threshold);
  EXPECT_NEAR(r.fov.r, c.in_memory.fov.r, 1e-9);
  const MatchStats m = MatchLabels(c.in_memory.labels, labels, 0.95);
  std::cerr << "slabs: " << m.found_grains << " grains vs " << m.truth_grains << " in memory, "
            << m.matched << " matched at IoU >= 0.95\n";
  EXPECT_GE(m.matched_fraction(), 0.99);
  uint64_t equal = 0;
  for (size_t i = 0; i < labels.size(); ++i) equal += labels[i] == c.in_memory.labels[i];
  std::cerr << "identical labels on " << 100.0 * equal / labels.size() << " % of voxels\n";
  // The grain table follows the labels: same ids, counts, border flags for identical grains.
  uint64_t same_rows = 0;
  for (size_t k = 0; k < std::min(r.grains.size(), c.in_memory.grains.size()); ++k) {
    same_rows += r.grains[k].voxel_count == c.in_memory.grains[k].voxel_count &&
                 r.grains[k].touches_border == c.in_memory.grains[k].touches_border;
  }
  EXPECT_GE(same_rows, 0.99 * r.grains.size());

  // A halo shorter than the grains is an error naming --halo, and no silent cut.
  so.halo = 3;
  so.core_slices = 40;
  h5::File file = h5::File::Create(dir / "short_halo.h5");
  try {
    SegmentInSlabs(c.read, c.seg, so, file, false, ProgressMode::kNone, nullptr);
    FAIL() << "a 3-slice halo must not pass for 20-voxel grains";
  } catch (const InvalidArgument& e) {
    EXPECT_NE(std::string(e.what()).find("--halo 3"), std::string::npos) << e.what();
  }
}

TEST(Slabs, PlanFitsTheMemoryLimitOrSaysWhy) {
  const std::array<uint64_t, 3> shape{1024, 1024, 1024};
  SlabOptions so;
  so.memory_limit = uint64_t{4} << 30;
  so.halo = 48;
  const SlabPlan p = PlanSlabs(shape, 1, so);
  EXPECT_LE(p.peak_bytes, so.memory_limit);
  EXPECT_GE(p.count, 3u);
  EXPECT_GE(p.core * p.count, shape[0]);
  so.memory_limit = uint64_t{500} << 20;  // 97 slices of 1024² at 9 bytes do not fit
  EXPECT_THROW(PlanSlabs(shape, 1, so), InvalidArgument);
}

// End to end: a --memory-limit below the in-memory need switches to slabs; the file is valid
// and has the in-memory grain count.
TEST(Slabs, CommandSwitchesToSlabsUnderTheMemoryLimit) {
  TempDir dir;
  Case c = MakeCase(dir, 2);
  // The command subtracts what the process holds already (here the test's phantom and the
  // in-memory result); 34 MB of working memory are below the 37.7 MB in-memory need.
  const uint64_t limit = ProcessResidentBytes() + (uint64_t{34} << 20);
  ASSERT_GT(InMemoryBytes(c.read.shape, 1), uint64_t{34} << 20);
  const fs::path out = dir / "labels.h5";
  std::vector<std::string> args{
      "ct2dem-imaging",      c.raw.string(), "-o",
      out.string(),          "--shape",      "256,128,128",
      "--voxel-size",        "1e-5",         "--memory-limit",
      std::to_string(limit), "--halo",       std::to_string(c.longest + 1),
      "--progress",          "none",         "--json"};
  std::vector<char*> argv;
  for (std::string& a : args) argv.push_back(a.data());
  ::testing::internal::CaptureStdout();
  const int code = RunImaging(static_cast<int>(argv.size()), argv.data());
  const std::string out_text = ::testing::internal::GetCapturedStdout();
  ASSERT_EQ(code, 0);
  EXPECT_NE(out_text.find("\"slabs\""), std::string::npos);
  SlabOptions so;
  so.memory_limit = uint64_t{34} << 20;  // the working memory the command had
  so.halo = c.longest + 1;
  const SlabPlan plan = PlanSlabs(c.read.shape, 1, so);
  EXPECT_GE(plan.count, 3u);
  EXPECT_LE(plan.peak_bytes, so.memory_limit);
  h5::File f = OpenLabelsFile(out);
  const std::vector<GrainRecord> grains = ReadGrainTable(f);
  const std::vector<uint32_t> labels = f.OpenDataset("labels").Read<uint32_t>();
  const MatchStats m = MatchLabels(c.in_memory.labels, labels, 0.95);
  EXPECT_EQ(grains.size(), c.in_memory.grains.size());
  EXPECT_GE(m.matched_fraction(), 0.99);
}

}  // namespace
}  // namespace ct2dem::imaging
