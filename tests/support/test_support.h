#pragma once
/// @file Helpers shared by the test suites.

#include <cstdlib>
#include <filesystem>
#include <string>
#include <vector>

namespace ct2dem::testing {

/// A fresh directory under the system temp dir, removed (recursively) on destruction.
class TempDir {
 public:
  TempDir();
  ~TempDir();
  TempDir(const TempDir&) = delete;
  TempDir& operator=(const TempDir&) = delete;
  const std::filesystem::path& path() const { return path_; }
  std::filesystem::path operator/(const std::string& name) const { return path_ / name; }

 private:
  std::filesystem::path path_;
};

/// Calls RunXxx(argc, argv) style functions with a vector of arguments (argv[0] included).
int CallWithArgs(int (*fn)(int, char**), std::vector<std::string> args);

/// Directory holding the built executables (CT2DEM_BIN_DIR if set, else the build's bin/).
std::filesystem::path BinDir();
/// The source tree root (CT2DEM_SOURCE_DIR if set, else the configured source dir).
std::filesystem::path SourceDir();
/// ../shared/data relative to the source tree, or "" when absent (tests then GTEST_SKIP).
std::filesystem::path SharedDataDir();

/// Result of running a command through the shell.
struct CommandResult {
  int exit_code = -1;
  std::string output;  ///< stdout and stderr together
};
/// Runs `command` with /bin/sh, capturing stdout+stderr.
CommandResult RunCommand(const std::string& command);

/// Lists the regular files of `dir` (names only, sorted), for no-output-left checks.
std::vector<std::string> ListFiles(const std::filesystem::path& dir);

}  // namespace ct2dem::testing
