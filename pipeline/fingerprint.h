#pragma once
/// @file Content hashes of job inputs (cached by size + mtime in the state), tool versions, and
/// what an existing output says about itself.

#include <filesystem>
#include <optional>
#include <string>

#include "pipeline/config.h"
#include "pipeline/state.h"

namespace ct2dem::pipeline {

/// Content hash of a file, or of a directory (its regular files, recursively, in sorted order of
/// their relative paths, names starting with '.' skipped). Uses and updates the cache in `state`:
/// a file whose size and mtime are unchanged is not reread. Throws IoError when unreadable or
/// missing.
std::string HashPath(State& state, const std::filesystem::path& path);

/// The `--version` output of `executable` (trimmed), cached by the executable's size and mtime.
/// Throws IoError when it cannot run or fails.
std::string ToolVersion(State& state, const std::filesystem::path& executable);

/// What the driver finds at a job's output.
struct OutputCheck {
  bool readable = false;    ///< a ct2dem HDF5 file of the expected schema
  std::string fingerprint;  ///< its `fingerprint` attribute (may be empty)
  std::string problem;      ///< why it is not usable ("missing", "not HDF5: ...")
};

/// Reads the provenance file of an output (DIR/truth.h5 for directory outputs) and checks its
/// schema against `expected_schema` ("" = any). Never throws for a bad file: the problem is
/// described instead, so that the job is rebuilt.
OutputCheck CheckOutput(const std::filesystem::path& provenance_file,
                        const std::string& expected_schema);

/// The ids in `/grains/id` of an HDF5 file, or nullopt when it has none or cannot be read.
std::optional<GrainSet> ReadGrainIds(const std::filesystem::path& path);

}  // namespace ct2dem::pipeline
