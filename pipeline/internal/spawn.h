#pragma once
/// @file Child processes for the driver: posix_spawn with stdout+stderr to a log file, waiting,
/// and capturing a short output (`--version`).

#include <sys/types.h>

#include <filesystem>
#include <string>
#include <vector>

namespace ct2dem::pipeline::internal {

/// Starts argv[0] (a path) with `argv`, stdin from /dev/null, stdout and stderr appended to
/// `log`. Returns the pid. Throws IoError when the log cannot be opened or the spawn fails.
pid_t Spawn(const std::vector<std::string>& argv, const std::filesystem::path& log);

/// Runs argv to completion and returns its stdout (stderr discarded). `exit_code` receives the
/// exit code (-1 when killed). Throws IoError when it cannot start.
std::string Capture(const std::vector<std::string>& argv, int* exit_code);

/// How a child ended.
struct ExitStatus {
  pid_t pid = -1;
  int code = -1;   ///< exit code, or -1 when killed by a signal
  int signal = 0;  ///< the signal that killed it, or 0
};

/// Waits for any child to end (retrying on EINTR).
ExitStatus WaitAny();

/// Quotes a word for a POSIX shell (for logs, dry runs and exported Makefiles).
std::string ShellQuote(const std::string& word);

}  // namespace ct2dem::pipeline::internal
