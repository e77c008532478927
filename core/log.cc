#include "core/log.h"

#include <atomic>
#include <cstdio>
#include <mutex>

namespace ct2dem {
namespace {

struct Logger {
  std::mutex mutex;
  std::atomic<int> level{static_cast<int>(LogLevel::kInfo)};
  std::string prefix = "ct2dem";
  bool bar_active = false;
};

Logger& TheLogger() {
  static Logger logger;
  return logger;
}

}  // namespace

void SetLogLevel(LogLevel level) { TheLogger().level = static_cast<int>(level); }

LogLevel GetLogLevel() { return static_cast<LogLevel>(TheLogger().level.load()); }

void SetLogPrefix(std::string_view prefix) {
  Logger& logger = TheLogger();
  std::lock_guard lock(logger.mutex);
  logger.prefix = std::string(prefix);
}

void LogMessage(LogLevel level, std::string_view message) {
  Logger& logger = TheLogger();
  if (static_cast<int>(level) > logger.level.load()) return;
  std::string line;
  if (level == LogLevel::kWarning) {
    line = fmt::format("{}: warning: {}\n", logger.prefix, message);
  } else if (level == LogLevel::kDebug) {
    line = fmt::format("{}: debug: {}\n", logger.prefix, message);
  } else {
    line = fmt::format("{}: {}\n", logger.prefix, message);
  }
  std::lock_guard lock(logger.mutex);
  if (logger.bar_active) std::fputs("\r\033[K", stderr);
  std::fwrite(line.data(), 1, line.size(), stderr);
  std::fflush(stderr);
}

namespace internal {

void SetBarActive(bool active) {
  Logger& logger = TheLogger();
  std::lock_guard lock(logger.mutex);
  logger.bar_active = active;
}

void WriteStderr(std::string_view text) {
  Logger& logger = TheLogger();
  std::lock_guard lock(logger.mutex);
  std::fwrite(text.data(), 1, text.size(), stderr);
  std::fflush(stderr);
}

}  // namespace internal
}  // namespace ct2dem
