#pragma once
/// @file Schema and provenance attributes carried by the root of every output file (DESIGN.md):
/// schema, schema_version, producer, options (canonical JSON), inputs (JSON list of {path, hash,
/// schema}), created (UTC), and fingerprint (set by the pipeline driver; empty otherwise).

#include <filesystem>
#include <string>
#include <string_view>
#include <vector>

#include "core/h5.h"
#include "core/json.h"

namespace ct2dem {

/// MAJOR.MINOR. A reader accepts its own major version and any minor; it refuses a newer major.
struct SchemaVersion {
  int major = 1;
  int minor = 0;
  std::string ToString() const;
  /// Parses "1.0"; throws SchemaError on anything else.
  static SchemaVersion Parse(std::string_view text);
};

/// One input of a stage, recorded in the output for reproducibility and staleness checks.
struct InputRef {
  std::string path;
  std::string hash;    ///< "xxh3-128:<hex>" of the file content
  std::string schema;  ///< the input's schema attribute if it is a ct2dem HDF5 file, else ""
  Json ToJson() const;
};

/// Hashes `path` and reads its schema if it is a ct2dem HDF5 file.
InputRef DescribeInput(const std::filesystem::path& path);

/// Everything written to the root of an output file.
struct Provenance {
  std::string schema;     ///< e.g. "ct2dem/labels"
  SchemaVersion version;  ///< version of that schema this code writes
  std::string tool;       ///< e.g. "ct2dem-imaging"
  Json options;           ///< every option that affects the output
  std::vector<InputRef> inputs;
  std::string fingerprint;  ///< from --fingerprint (pipeline driver); may be empty
};

/// Writes the provenance attributes to `root` (normally the file root).
void WriteProvenance(h5::Group& root, const Provenance& provenance);

/// What a reader learns from a file's root attributes.
struct ProvenanceInfo {
  std::string schema;
  SchemaVersion version;
  std::string producer;
  std::string options;  ///< canonical JSON text
  std::string inputs;   ///< JSON text
  std::string created;
  std::string fingerprint;
};

/// Reads the provenance attributes (missing ones are empty). Throws SchemaError if `schema` or
/// `schema_version` is missing: the file is not a ct2dem file.
ProvenanceInfo ReadProvenance(const h5::Group& root);

/// Checks that `file` has schema `expected` and a major version not newer than `supported`.
/// Throws SchemaError naming the file, what it has and what was expected. Returns its version.
SchemaVersion CheckSchema(const h5::File& file, std::string_view expected, SchemaVersion supported);

/// Current UTC time, ISO 8601 ("2026-12-13T17:55:00Z").
std::string UtcNow();

}  // namespace ct2dem
