// Readers, the ct2dem-imaging command end to end, and every bad input of issue 3 (exit 2, a
// message naming the file or option, and no output file).
#include "core/cli.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <fstream>
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>

#include "core/h5.h"
#include "core/labels_schema.h"
#include "core/provenance.h"
#include "imaging/cli.h"
#include "imaging/reader.h"
#include "tests/imaging/synthetic.h"
#include "tests/support/test_support.h"

namespace ct2dem::imaging {
namespace {

namespace fs = std::filesystem;
using ct2dem::testing::TempDir;

Grid SmallGrid() {
  Grid g;
  g.shape = {20, 24, 36};  // z, y, x
  return g;
}

// Two touching balls, the scene of most tests here.
std::vector<testing::Ball> TwoBalls() { return {{11, 12, 10, 7, 7, 7}, {24, 12, 10, 7, 7, 7}}; }

std::vector<uint8_t> TwoBallsGrey() { return testing::GreyVolume(SmallGrid(), TwoBalls(), 8.0, 1); }

cv::Mat Slice(const std::vector<uint8_t>& v, const Grid& g, uint64_t z) {
  cv::Mat m(static_cast<int>(g.ny()), static_cast<int>(g.nx()), CV_8U);
  std::copy_n(v.data() + z * g.nx() * g.ny(), g.nx() * g.ny(), m.data);
  return m;
}

void WriteSlices(const fs::path& dir, const std::vector<uint8_t>& v, const Grid& g,
                 const std::string& ext = ".tif", bool sixteen = false) {
  fs::create_directories(dir);
  for (uint64_t z = 0; z < g.nz(); ++z) {
    cv::Mat m = Slice(v, g, z);
    if (sixteen) m.convertTo(m, CV_16U, 257.0);
    // Unpadded numbers, so that only natural order reads them right.
    ASSERT_TRUE(cv::imwrite((dir / ("slice_" + std::to_string(z) + ext)).string(), m));
  }
}

struct RunResult {
  int code;
  std::string err;
};

RunResult Imaging(std::vector<std::string> args) {
  args.insert(args.begin(), "ct2dem-imaging");
  args.push_back("--progress");
  args.push_back("none");
  ::testing::internal::CaptureStderr();
  ::testing::internal::CaptureStdout();
  const int code = ct2dem::testing::CallWithArgs(
      [](int argc, char** argv) { return RunMain("imaging", argc, argv, RunImaging); }, args);
  ::testing::internal::GetCapturedStdout();
  return {code, ::testing::internal::GetCapturedStderr()};
}

TEST(NaturalLess, OrdersNumbersByValue) {
  EXPECT_TRUE(NaturalLess("slice_2.tif", "slice_10.tif"));
  EXPECT_FALSE(NaturalLess("slice_10.tif", "slice_2.tif"));
  EXPECT_TRUE(NaturalLess("a9", "b1"));
  EXPECT_TRUE(NaturalLess("CT001", "CT002"));
  EXPECT_FALSE(NaturalLess("x", "x"));
}

TEST(Reader, SliceDirectoryMultipageRawAndHdf5GiveTheSameVolume) {
  TempDir tmp;
  const Grid g = SmallGrid();
  const std::vector<uint8_t> grey = TwoBallsGrey();
  WriteSlices(tmp / "tif", grey, g);
  WriteSlices(tmp / "png", grey, g, ".png");
  ReadOptions o;
  o.input = (tmp / "tif").string();
  InputVolume v = ReadVolume(o);
  EXPECT_EQ(v.shape, g.shape);
  EXPECT_EQ(v.dtype, Dtype::kUInt8);
  EXPECT_EQ(v.u8, grey);
  o.input = (tmp / "png").string();
  EXPECT_EQ(ReadVolume(o).u8, grey);

  std::vector<cv::Mat> pages;
  for (uint64_t z = 0; z < g.nz(); ++z) pages.push_back(Slice(grey, g, z));
  ASSERT_TRUE(cv::imwritemulti((tmp / "stack.tif").string(), pages));
  o.input = (tmp / "stack.tif").string();
  EXPECT_EQ(ReadVolume(o).u8, grey);

  // Raw big-endian uint16.
  {
    std::ofstream raw(tmp / "v.raw", std::ios::binary);
    for (uint8_t b : grey) {
      const uint16_t value = static_cast<uint16_t>(b) * 100;
      const char bytes[2] = {static_cast<char>(value >> 8), static_cast<char>(value & 0xFF)};
      raw.write(bytes, 2);
    }
  }
  o.input = (tmp / "v.raw").string();
  o.shape = g.shape;
  o.dtype = "uint16";
  o.endian = "big";
  v = ReadVolume(o);
  ASSERT_EQ(v.u16.size(), grey.size());
  for (size_t i = 0; i < grey.size(); ++i) ASSERT_EQ(v.u16[i], grey[i] * 100);

  // HDF5 dataset with a crop.
  {
    h5::File f = h5::File::Create(tmp / "v.h5");
    f.Write<uint8_t>("scan/grey", grey, {g.nz(), g.ny(), g.nx()});
    f.Commit();
  }
  ReadOptions h;
  h.input = (tmp / "v.h5").string() + ":/scan/grey";
  h.roi = Roi::Parse("3,4,5,10,6,2");
  v = ReadVolume(h);
  EXPECT_EQ(v.shape, (std::array<uint64_t, 3>{2, 6, 10}));
  EXPECT_EQ(v.u8[0], grey[g.Index(3, 4, 5)]);
  EXPECT_EQ(v.u8.back(), grey[g.Index(12, 9, 6)]);
}

TEST(Reader, SixteenBitSlicesAndRoi) {
  TempDir tmp;
  const Grid g = SmallGrid();
  const std::vector<uint8_t> grey = TwoBallsGrey();
  WriteSlices(tmp / "s", grey, g, ".tif", true);
  ReadOptions o;
  o.input = (tmp / "s").string();
  o.roi = Roi::Parse("1,2,3,4,5,6");
  const InputVolume v = ReadVolume(o);
  EXPECT_EQ(v.dtype, Dtype::kUInt16);
  EXPECT_EQ(v.shape, (std::array<uint64_t, 3>{6, 5, 4}));
  EXPECT_EQ(v.offset, (std::array<uint64_t, 3>{1, 2, 3}));
  EXPECT_EQ(v.u16[0], grey[g.Index(1, 2, 3)] * 257);
}

TEST(ImagingCommand, WritesLabelsGrainTableGrayAndXdmf) {
  TempDir tmp;
  const Grid g = SmallGrid();
  WriteSlices(tmp / "s", TwoBallsGrey(), g);
  const fs::path out = tmp / "out" / "labels.h5";
  fs::create_directories(out.parent_path());
  const RunResult r = Imaging({(tmp / "s").string(), "-o", out.string(), "--voxel-size", "2e-5",
                               "--keep-gray", "--fingerprint", "fp123"});
  ASSERT_EQ(r.code, 0) << r.err;
  h5::File f = OpenLabelsFile(out);
  const VolumeGeometry geo = ReadVolumeGeometry(f);
  EXPECT_EQ(geo.shape, g.shape);
  EXPECT_DOUBLE_EQ(geo.voxel_size[1], 2e-5);
  const std::vector<GrainRecord> grains = ReadGrainTable(f);
  ASSERT_EQ(grains.size(), 2u);
  const std::vector<uint32_t> labels = f.Read<uint32_t>("labels");
  const std::vector<uint32_t> truth = testing::TruthLabels(g, TwoBalls());
  for (uint32_t k = 1; k <= 2; ++k) {
    const uint32_t found = testing::BestMatch(truth, k, labels);
    EXPECT_GT(testing::IoU(truth, k, labels, found), 0.8);
    const GrainRecord& rec = grains[found - 1];
    // Ball volume 4/3 π 7³ ≈ 1437 voxels; the contact plane and partial volume shift it by a
    // few percent.
    EXPECT_NEAR(static_cast<double>(rec.voxel_count), 1437.0, 150.0);
    EXPECT_NEAR(rec.centroid[0], TwoBalls()[k - 1].x * 2e-5, 1.0 * 2e-5);
    EXPECT_NEAR(rec.equivalent_diameter, 14 * 2e-5, 1.0 * 2e-5);
    EXPECT_FALSE(rec.touches_border);
  }
  const ProvenanceInfo p = ReadProvenance(f);
  EXPECT_EQ(p.fingerprint, "fp123");
  EXPECT_NE(p.options.find("\"h\":2"), std::string::npos);
  EXPECT_NE(p.inputs.find("slice_0.tif"), std::string::npos);
  h5::Dataset gray = f.OpenDataset("gray");
  EXPECT_EQ(gray.dims(), (h5::Dims{g.nz(), g.ny(), g.nx()}));
  EXPECT_GT(gray.Get<double>("threshold"), 60.0);
  EXPECT_EQ(gray.Get<int>("solid_is_bright"), 1);
  std::ifstream xdmf(tmp / "out" / "labels.xdmf");
  std::string text((std::istreambuf_iterator<char>(xdmf)), std::istreambuf_iterator<char>());
  EXPECT_NE(text.find("labels.h5:/labels"), std::string::npos);
  EXPECT_NE(text.find("Dimensions=\"21 25 37\""), std::string::npos);
  EXPECT_NE(text.find("labels.h5:/gray"), std::string::npos);
}

TEST(ImagingCommand, BinaryInputSkipsTheThreshold) {
  TempDir tmp;
  const Grid g = SmallGrid();
  std::vector<uint8_t> binary(g.size());
  const std::vector<uint32_t> truth = testing::TruthLabels(g, TwoBalls());
  for (size_t i = 0; i < binary.size(); ++i) binary[i] = truth[i] ? 255 : 0;
  WriteSlices(tmp / "s", binary, g, ".png");
  const fs::path out = tmp / "l.h5";
  const RunResult r = Imaging({(tmp / "s").string(), "-o", out.string(), "--json"});
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_NE(r.err.find("binary"), std::string::npos);
  h5::File f = OpenLabelsFile(out);
  EXPECT_EQ(ReadGrainTable(f).size(), 2u);
}

// Strong rings and the command: 24 slices of 64 × 64 px, five balls (radius 8, contrast 130,
// noise σ 4) and rings about the slice centre of ±0.5 × the contrast on radii 10–11, 20–21 and
// 26 (strength ~0.2, above kRingResidualWarning 0.115). With the default --rings off the
// command stops with NumericalError (exit 1, DESIGN.md's numerical failure) before writing
// anything, and the message names the stage, the strength, the limit and the ways out; with
// --allow-rings it writes the uncorrected result, warns, and records rings_allowed = 1 (the
// /labels attribute and the options); with --rings auto it corrects them (ring_corrected = 1).
TEST(ImagingCommand, StrongRingsStopUnlessCorrectedOrAllowed) {
  TempDir tmp;
  Grid g;
  g.shape = {24, 64, 64};
  const std::vector<testing::Ball> balls{{16, 16, 12, 8, 8, 8},
                                         {40, 14, 12, 8, 8, 8},
                                         {48, 40, 12, 8, 8, 8},
                                         {20, 44, 12, 8, 8, 8},
                                         {32, 30, 12, 8, 8, 8}};
  std::vector<uint8_t> v = testing::GreyVolume(g, balls, 4.0, 2);
  for (uint64_t z = 0; z < g.nz(); ++z) {
    for (uint64_t y = 0; y < g.ny(); ++y) {
      for (uint64_t x = 0; x < g.nx(); ++x) {
        const double r = std::hypot(x - 31.5, y - 31.5);
        const double ring = (r >= 10 && r < 12)   ? 65
                            : (r >= 20 && r < 22) ? -65
                            : (r >= 26 && r < 27) ? 65
                                                  : 0;
        uint8_t& p = v[g.Index(x, y, z)];
        p = static_cast<uint8_t>(std::clamp(p + ring, 0.0, 255.0));
      }
    }
  }
  WriteSlices(tmp / "s", v, g);
  const std::string in = (tmp / "s").string();
  fs::create_directories(tmp / "out");
  const fs::path out = tmp / "out" / "labels.h5";
  RunResult r = Imaging({in, "-o", out.string()});
  EXPECT_EQ(r.code, 1) << r.err;
  for (const char* needle : {"imaging: ring artefacts: ring strength", "0.115", "--rings auto",
                             "--ring-centre", "--allow-rings"}) {
    EXPECT_NE(r.err.find(needle), std::string::npos) << needle << " in: " << r.err;
  }
  EXPECT_TRUE(ct2dem::testing::ListFiles(tmp / "out").empty());

  r = Imaging({in, "-o", out.string(), "--allow-rings"});
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_NE(r.err.find("kept by --rings off --allow-rings: no accuracy is stated"),
            std::string::npos)
      << r.err;
  {
    h5::File f = OpenLabelsFile(out);
    h5::Dataset labels = f.OpenDataset("labels");
    EXPECT_GE(labels.Get<double>("ring_strength"), 0.115);
    EXPECT_EQ(labels.Get<int>("ring_corrected"), 0);
    EXPECT_EQ(labels.Get<int>("rings_allowed"), 1);
    EXPECT_NE(ReadProvenance(f).options.find("\"allow_rings\":true"), std::string::npos);
  }
  const fs::path corrected = tmp / "out" / "auto.h5";
  r = Imaging({in, "-o", corrected.string(), "--rings", "auto"});
  ASSERT_EQ(r.code, 0) << r.err;
  h5::File f = OpenLabelsFile(corrected);
  h5::Dataset labels = f.OpenDataset("labels");
  EXPECT_EQ(labels.Get<int>("ring_corrected"), 1);
  EXPECT_EQ(labels.Get<int>("rings_allowed"), 0);
}

class BadInput : public ::testing::Test {
 protected:
  void SetUp() override {
    WriteSlices(tmp_ / "good", TwoBallsGrey(), SmallGrid());
    fs::create_directories(tmp_ / "out");
  }
  // Runs with `args` then -o out/labels.h5; expects exit 2, `needle` in the message, no output.
  void Expect(std::vector<std::string> args, const std::string& needle) {
    args.push_back("-o");
    args.push_back((tmp_ / "out" / "labels.h5").string());
    const RunResult r = Imaging(args);
    EXPECT_EQ(r.code, 2) << r.err;
    EXPECT_NE(r.err.find(needle), std::string::npos) << "message: " << r.err;
    EXPECT_NE(r.err.find("imaging:"), std::string::npos) << r.err;
    EXPECT_TRUE(ct2dem::testing::ListFiles(tmp_ / "out").empty());
  }
  fs::path Dir(const std::string& name) {
    fs::copy(tmp_ / "good", tmp_ / name);
    return tmp_ / name;
  }
  TempDir tmp_;
};

TEST_F(BadInput, MissingInputOrSlice) {
  Expect({(tmp_ / "nothing").string()}, "nothing");
  const fs::path gap = Dir("gap");
  fs::remove(gap / "slice_7.tif");
  Expect({gap.string()}, "slice number 7 is missing");
}

TEST_F(BadInput, UnreadableSlice) {
  const fs::path d = Dir("garbage");
  std::ofstream(d / "slice_3.tif") << "not a tiff";
  Expect({d.string()}, "slice_3.tif");
}

TEST_F(BadInput, SlicesOfDifferentSizeOrDepth) {
  const fs::path size = Dir("size");
  cv::imwrite((size / "slice_4.tif").string(), cv::Mat(10, 10, CV_8U, cv::Scalar(100)));
  Expect({size.string()}, "same size");
  const fs::path depth = Dir("depth");
  cv::imwrite((depth / "slice_4.tif").string(),
              cv::Mat(static_cast<int>(SmallGrid().ny()), static_cast<int>(SmallGrid().nx()),
                      CV_16U, cv::Scalar(100)));
  Expect({depth.string()}, "bit depth");
}

TEST_F(BadInput, RawShapeDtypeAndEndian) {
  std::ofstream(tmp_ / "v.raw", std::ios::binary) << std::string(1000, '\1');
  const std::string raw = (tmp_ / "v.raw").string();
  Expect({raw, "--shape", "10,10,11"}, "--shape 10,10,11");
  Expect({raw, "--shape", "10,10,10", "--dtype", "int64"}, "--dtype 'int64'");
  Expect({raw, "--shape", "10,10,10", "--endian", "middle"}, "--endian");
  Expect({raw}, "--shape");
  Expect({raw, "--shape", "10,x,10"}, "--shape");
}

TEST_F(BadInput, Hdf5DatasetOfUnsupportedType) {
  {
    h5::File f = h5::File::Create(tmp_ / "v.h5");
    f.Write<int32_t>("v", std::vector<int32_t>(8, 1), {2, 2, 2});
    f.Commit();
  }
  Expect({(tmp_ / "v.h5").string() + ":/v"}, "unsupported dtype int32");
}

TEST_F(BadInput, VoxelSizeRoiAndOptions) {
  const std::string good = (tmp_ / "good").string();
  Expect({good, "--voxel-size", "0"}, "--voxel-size 0");
  Expect({good, "--voxel-size", "1e-5,-1e-5,1e-5"}, "--voxel-size");
  Expect({good, "--roi", "30,0,0,10,5,5"}, "--roi 30,0,0,10,5,5");
  Expect({good, "--roi", "1,2,3"}, "--roi");
  Expect({good, "--connectivity", "8"}, "--connectivity 8");
  Expect({good, "--denoise", "bilateral"}, "--denoise 'bilateral'");
  Expect({good, "--denoise", "nlmeans", "--nlm-h", "-1"}, "--nlm-h -1");
  Expect({good, "--fov", "1,2"}, "--fov");
  // 100K is below the in-memory need (155 kB): slabs, which do not fit either.
  Expect({good, "--memory-limit", "100K"}, "--memory-limit of 102400 bytes");
  Expect({good, "--memory-limit", "lots"}, "--memory-limit 'lots'");
}

TEST_F(BadInput, AllBackgroundAllSolidOrNoGrains) {
  const fs::path dark = tmp_ / "dark";
  WriteSlices(dark, std::vector<uint8_t>(SmallGrid().size(), 7), SmallGrid());
  Expect({dark.string()}, "uniform");
  const std::string good = (tmp_ / "good").string();
  Expect({good, "--threshold", "250"}, "all background");
  Expect({good, "--threshold", "1"}, "all solid");
  Expect({good, "--min-voxels", "100000"}, "no grain left");
}

}  // namespace
}  // namespace ct2dem::imaging
