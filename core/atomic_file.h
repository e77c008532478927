#pragma once
/// @file Output files written under a temporary name and renamed on success, so a failed or
/// killed run never leaves a file that looks valid (DESIGN.md).

#include <filesystem>

namespace ct2dem {

/// A file being written. Write to temp_path(); Commit() renames it to the final path. If the
/// object is destroyed without Commit (an exception), the temporary file is removed. A killed
/// process leaves only ".NAME.tmp-PID", never NAME.
class AtomicFile {
 public:
  /// Prepares to write `path`. Throws IoError when its directory does not exist.
  explicit AtomicFile(std::filesystem::path path);
  ~AtomicFile();
  AtomicFile(const AtomicFile&) = delete;
  AtomicFile& operator=(const AtomicFile&) = delete;
  AtomicFile(AtomicFile&& other) noexcept;
  AtomicFile& operator=(AtomicFile&&) = delete;

  /// Where to write now.
  const std::filesystem::path& temp_path() const { return temp_path_; }
  /// The name the file gets on Commit.
  const std::filesystem::path& final_path() const { return final_path_; }
  /// Renames the temporary file to the final path (replacing it). Throws IoError.
  void Commit();
  /// Removes the temporary file now (idempotent).
  void Discard() noexcept;

 private:
  std::filesystem::path final_path_;
  std::filesystem::path temp_path_;
  bool done_ = false;
};

}  // namespace ct2dem
