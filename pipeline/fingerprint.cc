#include "pipeline/fingerprint.h"

#include <fmt/format.h>
#include <sys/stat.h>

#include <algorithm>
#include <set>

#include "core/error.h"
#include "core/h5.h"
#include "core/hash.h"
#include "core/provenance.h"
#include "pipeline/internal/spawn.h"

namespace ct2dem::pipeline {

namespace fs = std::filesystem;

namespace {

// Size and mtime with nanoseconds (std::filesystem's clock conversions are awkward in C++20).
bool Stat(const fs::path& path, uint64_t* size, int64_t* mtime_ns) {
  struct stat st {};
  if (stat(path.c_str(), &st) != 0) return false;
  *size = static_cast<uint64_t>(st.st_size);
  *mtime_ns = static_cast<int64_t>(st.st_mtim.tv_sec) * 1'000'000'000 + st.st_mtim.tv_nsec;
  return true;
}

std::string HashFileCached(State& state, const fs::path& path) {
  uint64_t size = 0;
  int64_t mtime = 0;
  if (!Stat(path, &size, &mtime)) {
    throw IoError(fmt::format("ct2dem: {}: no such file", path.string()));
  }
  auto it = state.files.find(path.string());
  if (it != state.files.end() && it->second.size == size && it->second.mtime_ns == mtime) {
    return it->second.hash;
  }
  FileStamp stamp{size, mtime, HashFile(path)};
  state.files[path.string()] = stamp;
  return stamp.hash;
}

}  // namespace

std::string HashPath(State& state, const fs::path& path) {
  std::error_code ec;
  if (!fs::is_directory(path, ec)) return HashFileCached(state, path);
  std::vector<fs::path> files;
  for (auto it = fs::recursive_directory_iterator(path, ec); !ec && it != fs::end(it);
       it.increment(ec)) {
    if (it->path().filename().string().starts_with(".")) {
      if (it->is_directory()) it.disable_recursion_pending();
      continue;
    }
    if (it->is_regular_file()) files.push_back(fs::relative(it->path(), path));
  }
  if (ec) throw IoError(fmt::format("ct2dem: cannot list {}: {}", path.string(), ec.message()));
  std::sort(files.begin(), files.end());
  Hasher h;
  h.Update("ct2dem-directory-v1\n");
  for (const fs::path& rel : files) {
    h.Update(rel.generic_string());
    h.Update("\0", 1);
    h.Update(HashFileCached(state, path / rel));
    h.Update("\n");
  }
  return h.Digest();
}

std::string ToolVersion(State& state, const fs::path& executable) {
  uint64_t size = 0;
  int64_t mtime = 0;
  if (!Stat(executable, &size, &mtime)) {
    throw IoError(fmt::format("ct2dem: {}: no such executable", executable.string()));
  }
  auto it = state.tools.find(executable.string());
  if (it != state.tools.end() && it->second.size == size && it->second.mtime_ns == mtime) {
    return it->second.hash;
  }
  int code = 0;
  std::string out = internal::Capture({executable.string(), "--version"}, &code);
  while (!out.empty() && std::isspace(static_cast<unsigned char>(out.back()))) out.pop_back();
  if (code != 0 || out.empty()) {
    throw IoError(
        fmt::format("ct2dem: '{} --version' failed (exit {})", executable.string(), code));
  }
  state.tools[executable.string()] = FileStamp{size, mtime, out};
  return out;
}

OutputCheck CheckOutput(const fs::path& provenance_file, const std::string& expected_schema) {
  OutputCheck check;
  std::error_code ec;
  if (!fs::exists(provenance_file, ec)) {
    check.problem = "output missing";
    return check;
  }
  try {
    h5::File file = h5::File::Open(provenance_file);
    ProvenanceInfo info = ReadProvenance(file);
    if (!expected_schema.empty() && info.schema != expected_schema) {
      check.problem = fmt::format("output {} has schema '{}', expected '{}'",
                                  provenance_file.string(), info.schema, expected_schema);
      return check;
    }
    check.fingerprint = info.fingerprint;
    check.readable = true;
  } catch (const Error& e) {
    check.problem = fmt::format("output is not a readable ct2dem file ({})", e.what());
  }
  return check;
}

std::optional<GrainSet> ReadGrainIds(const fs::path& path) {
  try {
    std::error_code ec;
    if (!fs::is_regular_file(path, ec)) return std::nullopt;
    h5::File file = h5::File::Open(path);
    if (!file.Exists("grains/id")) return std::nullopt;
    std::vector<uint32_t> ids = file.Read<uint32_t>("grains/id");
    std::set<uint32_t> unique(ids.begin(), ids.end());
    return GrainSet(unique.begin(), unique.end());
  } catch (const Error&) {
    return std::nullopt;
  }
}

}  // namespace ct2dem::pipeline
