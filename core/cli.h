#pragma once
/// @file Command-line conventions shared by every executable: the common flags, parsing with
/// clear usage errors, and RunMain, the one place that catches exceptions and maps them to
/// exit codes (DESIGN.md: 0 ok, 1 runtime/numerical, 2 usage/input, 3 I/O/schema).

#include <CLI/CLI.hpp>
#include <cstdint>
#include <functional>
#include <string>
#include <string_view>

#include "core/json.h"
#include "core/progress.h"

namespace ct2dem {

/// Flags every executable has.
struct CommonOptions {
  int threads = 0;                ///< OpenMP threads; 0 = all cores
  uint64_t seed = 1;              ///< seed of the run's one random generator
  int verbose = 0;                ///< count of -v
  bool quiet = false;             ///< -q: errors only
  std::string progress = "auto";  ///< auto|bar|plain|json|none
  bool json = false;              ///< --json: print the result summary as one JSON object
  std::string fingerprint;        ///< set by the pipeline driver; stored in the output's provenance

  /// The progress mode after parsing (throws InvalidArgument for a bad --progress).
  ProgressMode progress_mode() const { return ParseProgressMode(progress); }
  /// Options that affect results (seed; threads affect results only through reductions, so
  /// they are recorded too), as JSON for provenance.
  Json ToJson() const;
};

/// Adds --threads, --seed, -v, -q, --progress, --json, --fingerprint and --version to `app`.
/// `tool` is the executable name used by --version.
void AddCommonOptions(CLI::App& app, CommonOptions& options, std::string_view tool);

/// Parses the command line. On --help/--version prints to stdout and throws ExitRequest(0);
/// on a parse error throws InvalidArgument with CLI11's message and a pointer to --help.
/// Then applies the common options: log level, OpenMP threads.
void ParseCommandLine(CLI::App& app, int argc, const char* const* argv,
                      const CommonOptions& options);

/// Applies log level and thread count of `options` (called by ParseCommandLine).
void ApplyCommonOptions(const CommonOptions& options);

/// Thrown to end a command early with an exit code, e.g. after --help. Not an error.
struct ExitRequest {
  int code = 0;
};

/// Runs `fn`, catching everything: prints "stage: message" to stderr and returns the exit code.
/// Installs a SIGINT handler that requests cancellation of running Progress objects (a second
/// Ctrl-C kills). Sets the log prefix to `stage`.
int RunMain(std::string_view stage, int argc, char** argv,
            const std::function<int(int, char**)>& fn);

/// Checks that `path`, given by command-line option `option` (e.g. "--input"), names an
/// existing regular file; otherwise throws InvalidArgument (exit 2) naming both. Every stage
/// calls this for its inputs before any work, so a missing input is exit 2 everywhere (a file
/// that exists but cannot be read or has the wrong schema stays IoError/SchemaError, exit 3).
void RequireInputFile(std::string_view option, const std::string& path);

/// Prints the result summary: `json` as one line on stdout with --json, otherwise `text`.
void PrintSummary(const CommonOptions& options, const Json& json, std::string_view text);

}  // namespace ct2dem
