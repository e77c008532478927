#include "core/progress.h"

#include <fmt/format.h>
#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <csignal>
#include <cstdio>

#include "core/error.h"
#include "core/log.h"

namespace ct2dem {
namespace {

// sig_atomic_t-compatible flag: written by the signal handler, read by workers.
std::atomic<bool> g_cancel{false};

constexpr int64_t kReportIntervalNs = 100'000'000;  // bar refresh: 10 per second at most
constexpr double kPlainIntervalS = 5.0;             // plain lines: one per 5 s at most

std::string FormatDuration(double seconds) {
  if (!std::isfinite(seconds) || seconds < 0) return "--:--";
  auto s = static_cast<int64_t>(seconds + 0.5);
  if (s >= 3600) return fmt::format("{}:{:02}:{:02}", s / 3600, (s / 60) % 60, s % 60);
  return fmt::format("{:02}:{:02}", s / 60, s % 60);
}

std::string JsonEscape(std::string_view text) {
  std::string out;
  for (char c : text) {
    if (c == '"' || c == '\\') {
      out += '\\';
      out += c;
    } else if (static_cast<unsigned char>(c) < 0x20) {
      out += fmt::format("\\u{:04x}", static_cast<int>(c));
    } else {
      out += c;
    }
  }
  return out;
}

}  // namespace

ProgressMode ParseProgressMode(std::string_view text) {
  if (text == "auto") return ProgressMode::kAuto;
  if (text == "bar") return ProgressMode::kBar;
  if (text == "plain") return ProgressMode::kPlain;
  if (text == "json") return ProgressMode::kJson;
  if (text == "none") return ProgressMode::kNone;
  throw InvalidArgument(
      fmt::format("--progress: '{}' is not one of auto, bar, plain, json, none", text));
}

void RequestCancel() noexcept { g_cancel.store(true); }
bool CancelRequested() noexcept { return g_cancel.load(std::memory_order_relaxed); }
void ResetCancel() noexcept { g_cancel.store(false); }

Progress::Progress(ProgressMode mode, Sink sink) : mode_(mode), sink_(std::move(sink)) {
  if (mode_ == ProgressMode::kAuto) {
    mode_ = (!sink_ && isatty(STDERR_FILENO)) ? ProgressMode::kBar : ProgressMode::kPlain;
  }
  if (!sink_) sink_ = [](std::string_view text) { internal::WriteStderr(text); };
}

Progress::~Progress() {
  if (running_) {
    try {
      End();
    } catch (...) {  // a destructor never throws
    }
  }
}

void Progress::Start(std::string_view task, uint64_t total) {
  if (running_) End();
  std::lock_guard lock(mutex_);
  task_ = std::string(task);
  total_ = total;
  done_ = 0;
  start_ = std::chrono::steady_clock::now();
  last_plain_ = start_;
  next_report_ns_ = 0;
  running_ = true;
  if (mode_ == ProgressMode::kBar) internal::SetBarActive(true);
  if (mode_ == ProgressMode::kJson) {
    sink_(fmt::format("{{\"event\":\"start\",\"task\":\"{}\",\"total\":{}}}\n", JsonEscape(task_),
                      total_));
  }
}

bool Progress::Update(double fraction) {
  fraction = std::clamp(fraction, 0.0, 1.0);
  if (total_ == 0) total_ = 1'000'000;
  done_.store(static_cast<uint64_t>(fraction * static_cast<double>(total_)));
  return Advance(0);
}

bool Progress::Advance(uint64_t units) {
  if (units) done_.fetch_add(units, std::memory_order_relaxed);
  if (mode_ != ProgressMode::kNone) {
    int64_t now = std::chrono::duration_cast<std::chrono::nanoseconds>(
                      std::chrono::steady_clock::now() - start_)
                      .count();
    int64_t next = next_report_ns_.load(std::memory_order_relaxed);
    if (now >= next && next_report_ns_.compare_exchange_strong(next, now + kReportIntervalNs)) {
      std::unique_lock lock(mutex_, std::try_to_lock);
      if (lock.owns_lock()) Report(false);
    }
  }
  return !CancelRequested();
}

double Progress::Elapsed() const {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - start_).count();
}

void Progress::Report(bool final) {
  if (!running_) return;
  const double elapsed = Elapsed();
  const uint64_t done = final && total_ ? std::max<uint64_t>(done_.load(), total_) : done_.load();
  const double fraction =
      total_ ? std::min(1.0, static_cast<double>(done) / static_cast<double>(total_)) : 0.0;
  const double rate = elapsed > 0 ? static_cast<double>(done) / elapsed : 0.0;
  const double eta =
      (rate > 0 && total_) ? static_cast<double>(total_ - std::min(done, total_)) / rate : NAN;
  switch (mode_) {
    case ProgressMode::kBar: {
      constexpr int kWidth = 30;
      const int filled = static_cast<int>(fraction * kWidth);
      std::string bar(static_cast<size_t>(filled), '#');
      bar.resize(kWidth, '.');
      std::string line = total_ ? fmt::format("\r\033[K{} [{}] {:5.1f}% {}/{} {:.3g}/s ", task_,
                                              bar, 100 * fraction, done, total_, rate)
                                : fmt::format("\r\033[K{} {} {:.3g}/s ", task_, done, rate);
      line += final ? fmt::format("in {}\n", FormatDuration(elapsed))
                    : fmt::format("ETA {}", FormatDuration(eta));
      sink_(line);
      break;
    }
    case ProgressMode::kPlain: {
      auto now = std::chrono::steady_clock::now();
      if (!final && std::chrono::duration<double>(now - last_plain_).count() < kPlainIntervalS) {
        return;
      }
      last_plain_ = now;
      if (final) {
        sink_(fmt::format("{}: done {} in {}\n", task_, done, FormatDuration(elapsed)));
      } else if (total_) {
        sink_(fmt::format("{}: {:.1f}% ({}/{}), ETA {}\n", task_, 100 * fraction, done, total_,
                          FormatDuration(eta)));
      } else {
        sink_(fmt::format("{}: {} done\n", task_, done));
      }
      break;
    }
    case ProgressMode::kJson:
      sink_(fmt::format(
          "{{\"event\":\"{}\",\"task\":\"{}\",\"done\":{},\"total\":{},\"elapsed_s\":{:.3f}}}\n",
          final ? "end" : "progress", JsonEscape(task_), done, total_, elapsed));
      break;
    default:
      break;
  }
}

void Progress::End() {
  std::lock_guard lock(mutex_);
  if (!running_) return;
  Report(true);
  running_ = false;
  if (mode_ == ProgressMode::kBar) internal::SetBarActive(false);
}

}  // namespace ct2dem
