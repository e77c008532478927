#include "core/cli.h"

#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>

#include "core/error.h"
#include "tests/support/test_support.h"

namespace ct2dem {
namespace {

int Throwing(int argc, char** argv) {
  std::string what = argc > 1 ? argv[1] : "";
  if (what == "usage") throw InvalidArgument("test: --foo: -3 is negative");
  if (what == "io") throw IoError("test: in.h5: no such file");
  if (what == "schema") throw SchemaError("test: in.h5: schema is 'x', expected 'y'");
  if (what == "numeric") throw NumericalError("test: NaN in velocity of ball 7");
  if (what == "std") throw std::runtime_error("boom");
  if (what == "other") throw 42;
  return 0;
}

int CallMain(const std::string& what) {
  return testing::CallWithArgs(
      [](int argc, char** argv) { return RunMain("test", argc, argv, Throwing); }, {"test", what});
}

TEST(RunMain, MapsErrorsToDesignExitCodes) {
  EXPECT_EQ(CallMain("ok"), 0);
  EXPECT_EQ(CallMain("usage"), 2);
  EXPECT_EQ(CallMain("io"), 3);
  EXPECT_EQ(CallMain("schema"), 3);
  EXPECT_EQ(CallMain("numeric"), 1);
  EXPECT_EQ(CallMain("std"), 1);
  EXPECT_EQ(CallMain("other"), 1);
}

TEST(RunMain, PrintsStageAndMessageOnce) {
  ::testing::internal::CaptureStderr();
  CallMain("usage");
  std::string err = ::testing::internal::GetCapturedStderr();
  EXPECT_EQ(err, "test: --foo: -3 is negative\n");
}

int ParseOnly(int argc, char** argv) {
  CLI::App app("test tool");
  CommonOptions common;
  AddCommonOptions(app, common, "ct2dem-test");
  int n = 1;
  app.add_option("--n", n, "a positive number")->check(CLI::PositiveNumber);
  ParseCommandLine(app, argc, argv, common);
  return n == 5 ? 0 : 10;
}

int CallParse(std::vector<std::string> args) {
  args.insert(args.begin(), "test");
  return testing::CallWithArgs(
      [](int argc, char** argv) { return RunMain("test", argc, argv, ParseOnly); }, args);
}

TEST(RunMain, CommonFlagsHelpVersionAndUsageErrors) {
  ::testing::internal::CaptureStdout();
  EXPECT_EQ(CallParse({"--help"}), 0);
  std::string help = ::testing::internal::GetCapturedStdout();
  for (const char* flag :
       {"--threads", "--seed", "--verbose", "--quiet", "--progress", "--version"}) {
    EXPECT_NE(help.find(flag), std::string::npos) << flag;
  }
  ::testing::internal::CaptureStdout();
  EXPECT_EQ(CallParse({"--version"}), 0);
  EXPECT_NE(::testing::internal::GetCapturedStdout().find("ct2dem-test 0."), std::string::npos);
  EXPECT_EQ(CallParse({"--n", "5"}), 0);
  ::testing::internal::CaptureStderr();
  EXPECT_EQ(CallParse({"--n", "-1"}), 2);
  EXPECT_NE(::testing::internal::GetCapturedStderr().find("--n"), std::string::npos);
  EXPECT_EQ(CallParse({"--no-such-flag"}), 2);
  EXPECT_EQ(CallParse({"--progress", "fancy"}), 2);
  EXPECT_EQ(CallParse({"--n", "5", "--threads", "1", "-q", "--progress", "none"}), 0);
}

}  // namespace
}  // namespace ct2dem

TEST(RequireInputFile, MissingEmptyAndDirectoryAreUsageErrorsNamingOptionAndPath) {
  const auto dir = std::filesystem::temp_directory_path();
  const std::string missing = (dir / "ct2dem-no-such-file.h5").string();
  try {
    ct2dem::RequireInputFile("--input", missing);
    FAIL() << "no throw for a missing file";
  } catch (const ct2dem::InvalidArgument& e) {
    EXPECT_NE(std::string(e.what()).find("--input"), std::string::npos);
    EXPECT_NE(std::string(e.what()).find(missing), std::string::npos);
    EXPECT_EQ(e.exit_code(), ct2dem::ExitCode::kUsage);
  }
  EXPECT_THROW(ct2dem::RequireInputFile("--input", ""), ct2dem::InvalidArgument);
  EXPECT_THROW(ct2dem::RequireInputFile("--input", dir.string()), ct2dem::InvalidArgument);
  const auto file = dir / "ct2dem-require-input-test.txt";
  { std::ofstream(file) << "x"; }
  EXPECT_NO_THROW(ct2dem::RequireInputFile("--input", file.string()));
  std::filesystem::remove(file);
}
