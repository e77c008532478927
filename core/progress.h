#pragma once
/// @file Progress reporting for long operations: a text bar with rate and ETA on a terminal,
/// plain periodic lines otherwise, JSON lines for tools, or nothing. Cancellable.

#include <atomic>
#include <chrono>
#include <cstdint>
#include <functional>
#include <mutex>
#include <string>
#include <string_view>

namespace ct2dem {

/// How progress is shown. kAuto picks kBar on a terminal and kPlain otherwise.
enum class ProgressMode { kAuto, kBar, kPlain, kJson, kNone };

/// Parses "auto|bar|plain|json|none"; throws InvalidArgument naming --progress otherwise.
ProgressMode ParseProgressMode(std::string_view text);

/// Requests cancellation of every running Progress (called by the SIGINT handler of RunMain).
/// Async-signal-safe.
void RequestCancel() noexcept;
/// True once RequestCancel was called (until ResetCancel).
bool CancelRequested() noexcept;
/// Clears a cancellation request (for tests).
void ResetCancel() noexcept;

/// One long task: Start, then Update/Advance (from any thread), then End.
///
///   Progress progress(ProgressMode::kAuto);
///   progress.Start("watershed", n);
///   for (...) { if (!progress.Advance()) throw Cancelled(...); }
///   progress.End();
///
/// Update and Advance return false when the user asked to cancel; the caller then stops and
/// throws ct2dem::Cancelled. Output goes to stderr (or to the sink given for tests).
class Progress {
 public:
  /// Output sink; defaults to stderr through the logger's lock.
  using Sink = std::function<void(std::string_view)>;

  explicit Progress(ProgressMode mode = ProgressMode::kAuto, Sink sink = {});
  ~Progress();
  Progress(const Progress&) = delete;
  Progress& operator=(const Progress&) = delete;

  /// Begins a task of `total` units (0 if unknown). Ends any task still running.
  void Start(std::string_view task, uint64_t total);
  /// Sets the completed fraction in [0, 1] (for tasks measured as a fraction).
  bool Update(double fraction);
  /// Adds `units` done; thread-safe and cheap (one atomic add; output at most every 100 ms).
  bool Advance(uint64_t units = 1);
  /// Finishes the task: prints the final line with elapsed time.
  void End();
  /// Seconds since Start.
  double Elapsed() const;
  /// The mode after resolving kAuto.
  ProgressMode mode() const { return mode_; }

 private:
  void Report(bool final);

  ProgressMode mode_;
  Sink sink_;
  std::string task_;
  uint64_t total_ = 0;
  std::atomic<uint64_t> done_{0};
  std::atomic<int64_t> next_report_ns_{0};
  std::chrono::steady_clock::time_point start_;
  std::chrono::steady_clock::time_point last_plain_;
  bool running_ = false;
  std::mutex mutex_;
};

}  // namespace ct2dem
