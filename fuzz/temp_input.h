#pragma once
// Fuzz helper: the fuzzer's bytes as a file, for readers that only take a path. The file lives
// in a per-process directory under /tmp (so parallel fuzzer processes do not share it) and is
// removed when the object goes out of scope.
#include <unistd.h>

#include <cstddef>
#include <cstdint>
#include <filesystem>
#include <fstream>
#include <string>
#include <system_error>

namespace ct2dem::fuzz {

class TempInput {
 public:
  // `name` is the file name inside the directory (its extension picks the reader).
  TempInput(const std::string& tag, const std::string& name)
      : dir_(std::filesystem::temp_directory_path() /
             ("ct2dem-fuzz-" + tag + "-" + std::to_string(getpid()))) {
    std::error_code ec;
    std::filesystem::remove_all(dir_, ec);
    std::filesystem::create_directories(dir_);
    path_ = dir_ / name;
  }
  ~TempInput() {
    std::error_code ec;
    std::filesystem::remove_all(dir_, ec);
  }
  TempInput(const TempInput&) = delete;
  TempInput& operator=(const TempInput&) = delete;

  // Writes `size` bytes to `name` inside the directory; returns its path.
  std::filesystem::path Write(const std::string& name, const uint8_t* data, size_t size) const {
    const std::filesystem::path p = dir_ / name;
    std::ofstream out(p, std::ios::binary);
    out.write(reinterpret_cast<const char*>(data), static_cast<std::streamsize>(size));
    return p;
  }
  std::filesystem::path Write(const uint8_t* data, size_t size) const {
    return Write(path_.filename().string(), data, size);
  }
  const std::filesystem::path& dir() const { return dir_; }
  const std::filesystem::path& path() const { return path_; }

 private:
  std::filesystem::path dir_;
  std::filesystem::path path_;
};

}  // namespace ct2dem::fuzz
