#include "core/cli.h"

#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <iterator>
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>

#include "core/h5.h"
#include "core/provenance.h"
#include "core/truth_schema.h"
#include "imaging/phantom/phantom.h"
#include "tests/support/test_support.h"

namespace ct2dem::phantom {
namespace {

namespace fs = std::filesystem;

int RunTool(std::vector<std::string> args) {
  args.insert(args.begin(), "ct2dem-phantom");
  return testing::CallWithArgs(
      [](int argc, char** argv) { return RunMain("phantom", argc, argv, RunPhantom); }, args);
}

std::vector<std::string> SmallArgs(const fs::path& out) {
  return {"-o", out.string(), "--size", "48", "--grains", "8", "--min-solid-fraction",
          "0",  "--progress", "none",   "-q"};
}

std::string ReadBytes(const fs::path& p) {
  std::ifstream in(p, std::ios::binary);
  return std::string(std::istreambuf_iterator<char>(in), {});
}

TEST(RunPhantom, HelpListsEveryOption) {
  ::testing::internal::CaptureStdout();
  EXPECT_EQ(RunTool({"--help"}), 0);
  const std::string help = ::testing::internal::GetCapturedStdout();
  for (const char* flag : {"--output",
                           "--size",
                           "--size-z",
                           "--grains",
                           "--voxel-size",
                           "--container",
                           "--d50",
                           "--size-spread",
                           "--elongation",
                           "--flatness",
                           "--roughness",
                           "--perturbation-degree",
                           "--truth-degree",
                           "--min-solid-fraction",
                           "--supersampling",
                           "--blur",
                           "--snr",
                           "--bits",
                           "--ring-artifacts",
                           "--cupping",
                           "--hdf5-grey",
                           "--seed",
                           "--threads",
                           "--progress",
                           "--json",
                           "metres",
                           "voxels"}) {
    EXPECT_NE(help.find(flag), std::string::npos) << flag;
  }
}

TEST(RunPhantom, BadOptionsExitTwoAndWriteNothing) {
  testing::TempDir tmp;
  const std::vector<std::vector<std::string>> bad = {
      {"--size", "-5"},
      {"--bits", "12"},
      {"--min-solid-fraction", "0.9"},
      {"--grains", "1"},
      {"--container", "sphere"},
      {"--roughness", "0.5"},
      {"--size", "32", "--grains", "5000"},
      {"--voxel-size", "-1e-5"},
      {"--no-such-option"},
      // Passes Validate, but the packing of 8 grains in 48³ jams far below 0.6.
      {"--size", "48", "--grains", "8", "--min-solid-fraction", "0.6"}};
  int k = 0;
  for (const auto& extra : bad) {
    const fs::path out = tmp / ("out" + std::to_string(k++));
    std::vector<std::string> args = {"-o", out.string(), "--progress", "none"};
    args.insert(args.end(), extra.begin(), extra.end());
    ::testing::internal::CaptureStderr();
    EXPECT_EQ(RunTool(args), 2) << extra[0];
    const std::string err = ::testing::internal::GetCapturedStderr();
    // The message names the offending option.
    bool named = false;
    for (const std::string& a : extra)
      named = named || (a.rfind("--", 0) == 0 && err.find(a) != std::string::npos);
    EXPECT_TRUE(named) << err;
    EXPECT_FALSE(fs::exists(out)) << extra[0];
  }
}

TEST(RunPhantom, SameSeedGivesIdenticalFilesForAnyThreadCount) {
  testing::TempDir tmp;
  auto a_args = SmallArgs(tmp / "a");
  a_args.insert(a_args.end(), {"--threads", "1", "--hdf5-grey"});
  auto b_args = SmallArgs(tmp / "b");
  b_args.insert(b_args.end(), {"--threads", "2", "--hdf5-grey"});
  auto c_args = SmallArgs(tmp / "c");
  c_args.insert(c_args.end(), {"--seed", "7"});
  ASSERT_EQ(RunTool(a_args), 0);
  ASSERT_EQ(RunTool(b_args), 0);
  ASSERT_EQ(RunTool(c_args), 0);
  const std::vector<std::string> slices = testing::ListFiles(tmp / "a" / "slices");
  ASSERT_EQ(slices.size(), 48u);
  EXPECT_EQ(slices.front(), "slice_0000.tif");
  EXPECT_EQ(testing::ListFiles(tmp / "b" / "slices"), slices);
  for (const std::string& s : slices) {
    EXPECT_EQ(ReadBytes(tmp / "a" / "slices" / s), ReadBytes(tmp / "b" / "slices" / s)) << s;
  }
  // Every dataset of truth.h5 is identical (attributes hold the creation time, not compared).
  h5::File fa = h5::File::Open(tmp / "a" / "truth.h5");
  h5::File fb = h5::File::Open(tmp / "b" / "truth.h5");
  h5::File fc = h5::File::Open(tmp / "c" / "truth.h5");
  for (const char* name : {"labels",
                           "slices",
                           "grains/id",
                           "grains/voxel_count",
                           "grains/bbox_min",
                           "grains/bbox_max",
                           "grains/centroid",
                           "grains/equivalent_diameter",
                           "grains/touches_border",
                           "truth/id",
                           "truth/centroid",
                           "truth/volume_centroid",
                           "truth/rotation",
                           "truth/volume",
                           "truth/area",
                           "truth/equivalent_diameter",
                           "truth/semi_axes",
                           "truth/fit_error",
                           "truth/neighbours",
                           "sh/coefficients"}) {
    EXPECT_EQ(fa.Read<double>(name), fb.Read<double>(name)) << name;
  }
  EXPECT_NE(fa.Read<double>("labels"), fc.Read<double>("labels"));
  EXPECT_EQ(fa.GetString("options"), fb.GetString("options"));
}

TEST(RunPhantom, TruthFileHasSchemaProvenanceAndReadableTables) {
  testing::TempDir tmp;
  ASSERT_EQ(RunTool(SmallArgs(tmp / "p")), 0);
  const fs::path truth = tmp / "p" / "truth.h5";
  h5::File f = h5::File::Open(truth);
  EXPECT_EQ(CheckSchema(f, kTruthSchema, kTruthVersion).major, 1);
  const ProvenanceInfo info = ReadProvenance(f);
  EXPECT_NE(info.producer.find("ct2dem-phantom"), std::string::npos);
  EXPECT_NE(info.options.find("\"grains\":8"), std::string::npos) << info.options;
  EXPECT_FALSE(info.created.empty());
  int degree = 0;
  const std::vector<TruthGrain> grains = ReadTruthGrains(f, &degree);
  EXPECT_EQ(degree, 20);
  EXPECT_EQ(ReadGrainTable(f).size(), grains.size());
  const VolumeGeometry g = ReadVolumeGeometry(f);
  EXPECT_EQ(g.nx(), 48u);
  EXPECT_DOUBLE_EQ(g.voxel_size[0], 1e-5);
  EXPECT_GT(f.Get<double>("solid_fraction"), 0.2);
  // h5dump -A shows the provenance attributes (the brief's acceptance check).
  const testing::CommandResult r = testing::RunCommand("h5dump -A " + truth.string());
  if (r.exit_code == 127) GTEST_SKIP() << "h5dump not installed";
  for (const char* attr : {"schema", "ct2dem/truth", "schema_version", "producer", "options",
                           "inputs", "created", "fingerprint"}) {
    EXPECT_NE(r.output.find(attr), std::string::npos) << attr;
  }
}

TEST(RunPhantom, SlicesReadableByOpenCvWithTheRightDepth) {
  testing::TempDir tmp;
  for (const char* bits : {"8", "16"}) {
    const fs::path out = tmp / (std::string("b") + bits);
    auto args = SmallArgs(out);
    args.insert(args.end(), {"--bits", bits, "--ring-artifacts", "0.05", "--cupping", "0.1"});
    ASSERT_EQ(RunTool(args), 0);
    const std::vector<std::string> slices = testing::ListFiles(out / "slices");
    ASSERT_EQ(slices.size(), 48u);
    const cv::Mat m = cv::imread((out / "slices" / slices[24]).string(), cv::IMREAD_UNCHANGED);
    ASSERT_FALSE(m.empty());
    EXPECT_EQ(m.depth(), std::string(bits) == "8" ? CV_8U : CV_16U);
    EXPECT_EQ(m.channels(), 1);
    EXPECT_EQ(m.cols, 48);
    EXPECT_EQ(m.rows, 48);
    double lo = 0, hi = 0;
    cv::minMaxLoc(m, &lo, &hi);
    EXPECT_LT(lo, hi);  // grains and pores, not a blank image
  }
}

TEST(RunPhantom, ExecutableRunsAndPrintsJsonSummary) {
  if (testing::BinDir().empty()) GTEST_SKIP() << "CT2DEM_BIN_DIR not set (run through ctest)";
  testing::TempDir tmp;
  const testing::CommandResult r = testing::RunCommand(
      (testing::BinDir() / "ct2dem-phantom").string() + " -o " + (tmp / "x").string() +
      " --size 48 --grains 8 --min-solid-fraction 0 --json --progress none -q");
  ASSERT_EQ(r.exit_code, 0) << r.output;
  EXPECT_NE(r.output.find("\"solid_fraction\":"), std::string::npos) << r.output;
  EXPECT_NE(r.output.find("\"mean_neighbours\":"), std::string::npos) << r.output;
  EXPECT_TRUE(fs::exists(tmp / "x" / "truth.h5"));
}

}  // namespace
}  // namespace ct2dem::phantom
