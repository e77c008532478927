#pragma once
/// @file Logging to stderr with levels. The logger is the one mutable global of the project.

#include <fmt/format.h>

#include <string>
#include <string_view>

namespace ct2dem {

/// Verbosity, from quiet (errors only) to debug.
enum class LogLevel : int { kError = 0, kWarning = 1, kInfo = 2, kDebug = 3 };

/// Sets the global level (RunMain sets it from -v / -q). Thread-safe.
void SetLogLevel(LogLevel level);
/// Current global level.
LogLevel GetLogLevel();
/// Sets the prefix of every line, normally the stage name ("imaging").
void SetLogPrefix(std::string_view prefix);
/// Writes one line "prefix: message" to stderr if `level` is enabled. Thread-safe; clears an
/// active progress bar line first so the two do not interleave.
void LogMessage(LogLevel level, std::string_view message);

/// fmt-style helpers: LogInfo("read {} slices", n).
template <typename... Args>
void LogError(fmt::format_string<Args...> f, Args&&... args) {
  LogMessage(LogLevel::kError, fmt::format(f, std::forward<Args>(args)...));
}
template <typename... Args>
void LogWarning(fmt::format_string<Args...> f, Args&&... args) {
  if (GetLogLevel() >= LogLevel::kWarning)
    LogMessage(LogLevel::kWarning, fmt::format(f, std::forward<Args>(args)...));
}
template <typename... Args>
void LogInfo(fmt::format_string<Args...> f, Args&&... args) {
  if (GetLogLevel() >= LogLevel::kInfo)
    LogMessage(LogLevel::kInfo, fmt::format(f, std::forward<Args>(args)...));
}
template <typename... Args>
void LogDebug(fmt::format_string<Args...> f, Args&&... args) {
  if (GetLogLevel() >= LogLevel::kDebug)
    LogMessage(LogLevel::kDebug, fmt::format(f, std::forward<Args>(args)...));
}

namespace internal {
/// Used by Progress: a bar line is on screen and must be cleared before a log line.
void SetBarActive(bool active);
/// Writes raw text to stderr under the logger's lock.
void WriteStderr(std::string_view text);
}  // namespace internal

}  // namespace ct2dem
