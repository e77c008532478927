#include "core/hash.h"

#include <fmt/format.h>
#include <xxhash.h>

#include <algorithm>
#include <filesystem>
#include <fstream>
#include <memory>

#include "core/error.h"

namespace ct2dem {
namespace {

std::string FormatDigest(XXH128_hash_t h) {
  return fmt::format("xxh3-128:{:016x}{:016x}", h.high64, h.low64);
}

}  // namespace

Hasher::Hasher() : state_(XXH3_createState()) {
  if (!state_) throw Error("hash: out of memory");
  XXH3_128bits_reset(static_cast<XXH3_state_t*>(state_));
}

Hasher::~Hasher() { XXH3_freeState(static_cast<XXH3_state_t*>(state_)); }

void Hasher::Update(const void* data, size_t size) {
  XXH3_128bits_update(static_cast<XXH3_state_t*>(state_), data, size);
}

std::string Hasher::Digest() const {
  return FormatDigest(XXH3_128bits_digest(static_cast<XXH3_state_t*>(state_)));
}

std::string HashFile(const std::filesystem::path& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw IoError(fmt::format("{}: cannot open for hashing", path.string()));
  Hasher hasher;
  // A buffer no larger than the file (at most 1 MiB) and not zero-filled: hashing a small
  // provenance file or PNG touches a few pages instead of faulting in 4 MiB of zeros.
  std::error_code ec;
  const uintmax_t size = std::filesystem::file_size(path, ec);
  const size_t capacity =
      static_cast<size_t>(std::clamp<uintmax_t>(ec ? (1u << 20) : size, 1, 1u << 20));
  const auto buffer = std::make_unique_for_overwrite<char[]>(capacity);
  while (in) {
    in.read(buffer.get(), static_cast<std::streamsize>(capacity));
    hasher.Update(buffer.get(), static_cast<size_t>(in.gcount()));
  }
  if (in.bad()) throw IoError(fmt::format("{}: read error while hashing", path.string()));
  return hasher.Digest();
}

std::string HashBytes(std::span<const std::byte> bytes) {
  return FormatDigest(XXH3_128bits(bytes.data(), bytes.size()));
}

std::string HashText(std::string_view text) {
  return FormatDigest(XXH3_128bits(text.data(), text.size()));
}

}  // namespace ct2dem
