#pragma once
/// @file The driver's small state file, `.ct2dem/state.json` next to the pipeline TOML: a cache of
/// content hashes keyed by size + mtime (so unchanged files are not rehashed), the tool versions,
/// and what each job last ran with (to explain why a job is stale). It is only a cache: deleting
/// it costs rehashing, never a wrong result, because the truth is the fingerprint stored in each
/// output.

#include <cstdint>
#include <filesystem>
#include <map>
#include <string>
#include <vector>

#include "core/json.h"
#include "pipeline/config.h"

namespace ct2dem::pipeline {

/// A file's size and modification time with the content hash computed for them.
struct FileStamp {
  uint64_t size = 0;
  int64_t mtime_ns = 0;
  std::string hash;
};

/// What a job's last successful run used, component by component.
struct JobRecord {
  std::string fingerprint;
  std::string tool;                           ///< `--version` output of the executable
  std::string options;                        ///< canonical JSON of the options
  std::map<std::string, std::string> inputs;  ///< input label → content hash
  double seconds = 0;                         ///< wall time of the last run
  std::string finished;                       ///< UTC
};

/// A shard of a per-grain job: one run for a subset of grains, kept to be merged.
struct ShardRecord {
  std::string file;  ///< path
  GrainSet grains;   ///< grains it was asked for (some may be absent, e.g. border grains)
};

/// The state file.
class State {
 public:
  /// Reads `path`; a missing or unreadable file gives an empty state (it is a cache).
  static State Load(const std::filesystem::path& path);
  /// Writes the state atomically (temporary name + rename). Throws IoError.
  void Save() const;

  std::map<std::string, FileStamp> files;  ///< absolute path → stamp
  std::map<std::string, FileStamp> tools;  ///< executable → stamp with `hash` = version text
  std::map<std::string, JobRecord> jobs;   ///< job name → last run
  /// job name → base fingerprint (without grain selection) the shards belong to, and shards.
  std::map<std::string, std::pair<std::string, std::vector<ShardRecord>>> shards;

 private:
  std::filesystem::path path_;
};

}  // namespace ct2dem::pipeline
