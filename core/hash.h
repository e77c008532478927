#pragma once
/// @file Content hashes (XXH3-128 from libxxhash), streamed so multi-GB files are fine.

#include <cstddef>
#include <filesystem>
#include <span>
#include <string>
#include <string_view>

namespace ct2dem {

/// Hash of a file's bytes, "xxh3-128:<32 hex digits>". Reads in 4 MiB blocks.
/// Throws IoError naming the file when it cannot be read.
std::string HashFile(const std::filesystem::path& path);
/// Hash of a byte string, same format as HashFile.
std::string HashBytes(std::span<const std::byte> bytes);
/// Hash of text, same format as HashFile.
std::string HashText(std::string_view text);

/// Incremental hasher for data assembled piece by piece (e.g. a fingerprint).
class Hasher {
 public:
  Hasher();
  ~Hasher();
  Hasher(const Hasher&) = delete;
  Hasher& operator=(const Hasher&) = delete;
  /// Adds bytes.
  void Update(const void* data, size_t size);
  /// Adds text.
  void Update(std::string_view text) { Update(text.data(), text.size()); }
  /// The digest of everything added, "xxh3-128:<hex>".
  std::string Digest() const;

 private:
  void* state_;
};

}  // namespace ct2dem
