#include "core/cli.h"

#include <omp.h>

#include <csignal>
#include <cstdio>
#include <exception>
#include <filesystem>
#include <iostream>
#include <new>

#include <fmt/format.h>

#include "core/error.h"
#include "core/log.h"
#include "core/version.h"

namespace ct2dem {
namespace {

extern "C" void HandleSigint(int) {
  if (CancelRequested()) {
    std::signal(SIGINT, SIG_DFL);
    std::raise(SIGINT);
    return;
  }
  RequestCancel();
}

bool MessageStartsWithStage(std::string_view message, std::string_view stage) {
  return message.size() > stage.size() && message.substr(0, stage.size()) == stage &&
         message[stage.size()] == ':';
}

}  // namespace

Json CommonOptions::ToJson() const {
  Json j = Json::MakeObject();
  j["seed"] = seed;
  j["threads"] = threads > 0 ? threads : omp_get_max_threads();
  return j;
}

void AddCommonOptions(CLI::App& app, CommonOptions& options, std::string_view tool) {
  app.set_version_flag("--version", ProducerString(tool));
  app.add_option("--threads", options.threads, "OpenMP threads (0 = all cores)")
      ->check(CLI::NonNegativeNumber)
      ->capture_default_str();
  app.add_option("--seed", options.seed, "Seed of the run's random generator")
      ->capture_default_str();
  app.add_flag("-v,--verbose", options.verbose, "More log output (repeat for debug)");
  app.add_flag("-q,--quiet", options.quiet, "Errors only");
  app.add_option("--progress", options.progress, "Progress display: auto, bar, plain, json, none")
      ->check(CLI::IsMember({"auto", "bar", "plain", "json", "none"}))
      ->capture_default_str();
  app.add_flag("--json", options.json, "Print the result summary as one JSON object on stdout");
  app.add_option("--fingerprint", options.fingerprint,
                 "Fingerprint to record in the output (set by the ct2dem driver)")
      ->group("");  // hidden: for the pipeline driver
}

void ApplyCommonOptions(const CommonOptions& options) {
  if (options.quiet) {
    SetLogLevel(LogLevel::kError);
  } else if (options.verbose > 0) {
    SetLogLevel(LogLevel::kDebug);
  } else {
    SetLogLevel(LogLevel::kInfo);
  }
  if (options.threads > 0) omp_set_num_threads(options.threads);
}

void ParseCommandLine(CLI::App& app, int argc, const char* const* argv,
                      const CommonOptions& options) {
  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    if (e.get_exit_code() == 0) {  // --help or --version
      app.exit(e, std::cout, std::cerr);
      throw ExitRequest{0};
    }
    throw InvalidArgument(fmt::format("{}\nRun with --help for more information.", e.what()));
  }
  ApplyCommonOptions(options);
}

int RunMain(std::string_view stage, int argc, char** argv,
            const std::function<int(int, char**)>& fn) {
  SetLogPrefix(stage);
  ResetCancel();
  auto previous = std::signal(SIGINT, HandleSigint);
  auto report = [&](std::string_view message) {
    if (MessageStartsWithStage(message, stage)) {
      LogMessage(LogLevel::kError, message.substr(stage.size() + 2));
    } else {
      LogMessage(LogLevel::kError, message);
    }
  };
  int code = 0;
  try {
    code = fn(argc, argv);
  } catch (const ExitRequest& request) {
    code = request.code;
  } catch (const Error& e) {
    report(e.what());
    code = static_cast<int>(e.exit_code());
  } catch (const std::bad_alloc&) {
    report("out of memory");
    code = static_cast<int>(ExitCode::kRuntime);
  } catch (const std::exception& e) {
    report(fmt::format("internal error: {}", e.what()));
    code = static_cast<int>(ExitCode::kRuntime);
  } catch (...) {
    report("internal error: unknown exception");
    code = static_cast<int>(ExitCode::kRuntime);
  }
  std::signal(SIGINT, previous);
  return code;
}

void RequireInputFile(std::string_view option, const std::string& path) {
  std::error_code ec;
  const auto status = std::filesystem::status(path, ec);
  if (path.empty()) {
    throw InvalidArgument(fmt::format("{}: no input file given", option));
  }
  if (ec || !std::filesystem::exists(status)) {
    throw InvalidArgument(fmt::format("{}: input file '{}' does not exist", option, path));
  }
  if (std::filesystem::is_directory(status)) {
    throw InvalidArgument(fmt::format("{}: '{}' is a directory, expected a file", option, path));
  }
}

void PrintSummary(const CommonOptions& options, const Json& json, std::string_view text) {
  if (options.json) {
    std::cout << json.Dump() << '\n';
  } else {
    std::cout << text;
    if (!text.empty() && text.back() != '\n') std::cout << '\n';
  }
  std::cout.flush();
}

}  // namespace ct2dem
