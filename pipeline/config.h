#pragma once
/// @file The pipeline file (TOML) as the driver sees it: named jobs, each running one stage
/// executable on inputs (paths or other jobs' outputs) into one output, with an options table
/// passed to the stage generically as `--key value`.
///
/// ```toml
/// [pipeline]
/// report = "out/report.md"          # optional, relative to this file
/// state = "out/.ct2dem"             # optional: state, logs and shards (default .ct2dem here)
///
/// [jobs.imaging]
/// stage = "imaging"                 # phantom | imaging | shape | packing | dem
/// input = "phantom"                 # a job name (its output) or a path; or inputs = [...]
/// output = "out/labels.h5"
/// options = { voxel-size = 1e-5, min-voxels = 50 }
///
/// [jobs.crush]
/// stage = "dem"
/// command = "crush"                 # dem only: crush | oedometer
/// input = "packing"
/// files = { scene = "crush_scene.toml" }   # options whose value is an input file (hashed)
/// grains = "1-20"                   # selection; pulled upstream by shape and packing
/// output = "out/crush.h5"
/// ```
///
/// Relative paths are resolved against the TOML file's directory. A string input that equals a
/// job name refers to that job's output ("phantom" = the phantom's `slices/` directory;
/// "phantom:truth.h5" = a file inside a directory output); write "./name" for a file of that
/// name.

#include <cstdint>
#include <filesystem>
#include <map>
#include <optional>
#include <string>
#include <vector>

#include "core/json.h"

namespace ct2dem::pipeline {

/// Stages the driver knows how to call.
inline constexpr const char* kStages[] = {"phantom", "imaging", "shape", "packing", "dem"};

/// True for stages that work grain by grain (accept `--grains` and `--shard i/n`).
bool IsPerGrainStage(const std::string& stage);

/// A sorted set of grain ids.
using GrainSet = std::vector<uint32_t>;

/// Parses "3,17,40-45" into a sorted, duplicate-free set. Throws InvalidArgument naming `what`.
GrainSet ParseGrainSet(const std::string& text, const std::string& what);
/// "3,17,40,41" (plain comma list, the form every stage accepts).
std::string FormatGrainSet(const GrainSet& grains);
/// "3,17,40-45" (compact, for people).
std::string FormatGrainRanges(const GrainSet& grains);

/// One input of a job.
struct InputSpec {
  std::string option;          ///< "" for a positional input; else the option name (`--scene`)
  std::string text;            ///< as written in the TOML
  std::string job;             ///< the producing job's name, or "" for a plain path
  std::string subpath;         ///< "truth.h5" in "phantom:truth.h5"
  std::filesystem::path path;  ///< resolved absolute path (filled for job refs by ResolveInputs)
  int line = 0;                ///< line in the TOML file
};

/// One job of the pipeline.
struct Job {
  std::string name;
  std::string stage;
  std::string command;  ///< dem: crush | oedometer; empty otherwise
  std::vector<InputSpec> inputs;
  std::filesystem::path output;       ///< absolute
  Json options = Json::MakeObject();  ///< the options table, canonical (sorted keys)
  std::optional<GrainSet> grains;     ///< explicit selection (`grains = ...`)
  int shards = 0;                     ///< `shards = N`: used by `export` (per-grain stages)
  int line = 0;                       ///< line of the job's table header
  int stage_line = 0;                 ///< line of `stage = ...`
  int output_line = 0;
  std::vector<size_t> deps;  ///< indices of jobs whose outputs this job reads
};

/// The whole pipeline file.
struct Pipeline {
  std::filesystem::path file;       ///< absolute path of the TOML file
  std::filesystem::path dir;        ///< its directory
  std::filesystem::path state_dir;  ///< dir/.ct2dem
  std::filesystem::path report;     ///< where the Markdown report goes
  std::vector<Job> jobs;            ///< in topological order (producers first)

  /// Index of the job named `name`, or -1.
  int Find(const std::string& name) const;
  /// "file.toml:LINE" for messages.
  std::string Where(int line) const;
};

/// Reads and checks a pipeline file: syntax, unknown keys, stages, inputs that name jobs,
/// duplicate outputs, cycles. Every error names the file and line. Throws InvalidArgument.
Pipeline LoadPipeline(const std::filesystem::path& file);

/// The path a consumer reads for `input` (for a job reference: the producer's output, or
/// `slices/` of a phantom directory, or the subpath).
std::filesystem::path InputPath(const Pipeline& pipeline, const InputSpec& input);

/// True when the job's output is a directory (the phantom's).
bool HasDirectoryOutput(const Job& job);

/// The HDF5 file holding the job's provenance: the output itself, or DIR/truth.h5.
std::filesystem::path ProvenanceFile(const Job& job);

/// The schema the job's output must have (ct2dem/truth, labels, shapes, agglomerates, results).
std::string ExpectedSchema(const Job& job);

/// The option arguments of the job: `--key value` in key order; booleans true as bare `--key`
/// (false omitted); arrays joined by commas.
std::vector<std::string> OptionArgs(const Json& options);

}  // namespace ct2dem::pipeline
