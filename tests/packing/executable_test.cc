// Runs the real ct2dem-packing executable (integration label).
#include <gtest/gtest.h>

#include "packing/packing.h"
#include "tests/packing/test_meshes.h"
#include "tests/support/test_support.h"

namespace ct2dem {
namespace {

using ::ct2dem::testing::TempDir;
using packing::Icosphere;

// The installed executable: --help works and a bad input gives exit 2 (integration).
TEST(PackingExecutable, HelpAndBadInput) {
  const auto bin = ::ct2dem::testing::BinDir();
  if (bin.empty()) GTEST_SKIP() << "CT2DEM_BIN_DIR is not set (run through ctest)";
  const std::string exe = (bin / "ct2dem-packing").string();
  const auto help = ::ct2dem::testing::RunCommand(exe + " --help");
  EXPECT_EQ(help.exit_code, 0);
  EXPECT_NE(help.output.find("--control-spheres"), std::string::npos);
  TempDir dir;
  TriangleMesh open = Icosphere(1e-3, 1);
  open.faces.pop_back();
  packing::test::WriteObj((dir / "open.obj").string(), open);
  const auto bad = ::ct2dem::testing::RunCommand(exe + " " + (dir / "open.obj").string() + " -o " +
                                                 (dir / "o.h5").string());
  EXPECT_EQ(bad.exit_code, 2) << bad.output;
  EXPECT_FALSE(std::filesystem::exists(dir / "o.h5"));
}

}  // namespace
}  // namespace ct2dem
