#include "core/atomic_file.h"

#include <fmt/format.h>
#include <unistd.h>

#include <atomic>
#include <system_error>

#include "core/error.h"

namespace ct2dem {

namespace fs = std::filesystem;

AtomicFile::AtomicFile(fs::path path) : final_path_(std::move(path)) {
  if (final_path_.empty()) throw InvalidArgument("output path is empty");
  fs::path dir = final_path_.parent_path();
  if (dir.empty()) dir = ".";
  std::error_code ec;
  if (!fs::is_directory(dir, ec)) {
    throw IoError(fmt::format("{}: output directory '{}' does not exist", final_path_.string(),
                              dir.string()));
  }
  if (fs::is_directory(final_path_, ec)) {
    throw IoError(fmt::format("{}: is a directory, expected a file name", final_path_.string()));
  }
  // A counter keeps two outputs of one process apart.
  static std::atomic<int> counter{0};
  temp_path_ = dir / fmt::format(".{}.tmp-{}-{}", final_path_.filename().string(), getpid(),
                                 counter.fetch_add(1));
}

AtomicFile::AtomicFile(AtomicFile&& other) noexcept
    : final_path_(std::move(other.final_path_)),
      temp_path_(std::move(other.temp_path_)),
      done_(other.done_) {
  other.done_ = true;
}

AtomicFile::~AtomicFile() { Discard(); }

void AtomicFile::Commit() {
  if (done_) throw IoError(fmt::format("{}: committed twice", final_path_.string()));
  std::error_code ec;
  fs::rename(temp_path_, final_path_, ec);
  if (ec) {
    throw IoError(fmt::format("{}: cannot rename from {}: {}", final_path_.string(),
                              temp_path_.string(), ec.message()));
  }
  done_ = true;
}

void AtomicFile::Discard() noexcept {
  if (done_) return;
  std::error_code ec;
  fs::remove(temp_path_, ec);
  done_ = true;
}

}  // namespace ct2dem
