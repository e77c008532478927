#pragma once
/// @file The make-style driver: decides which jobs are stale (fingerprint of stage, tool
/// version, canonical options and input content hashes, compared with the one stored in the
/// existing output), runs them as separate processes (in parallel with -j), keeps per-job logs,
/// pulls grain selections upstream and reuses per-grain shards when a selection grows.

#include <filesystem>
#include <optional>
#include <string>
#include <vector>

#include "core/json.h"
#include "pipeline/config.h"

namespace ct2dem::pipeline {

/// How to run.
struct DriverOptions {
  std::filesystem::path bin_dir;   ///< where ct2dem-<stage> live; empty = next to ct2dem
  int jobs = 1;                    ///< jobs run at once (-j)
  bool dry_run = false;            ///< decide and print, run nothing
  bool force_all = false;          ///< --force: rerun every selected job
  std::vector<std::string> force;  ///< --force STAGE|JOB: rerun those
  std::vector<std::string>
      targets;  ///< jobs to bring up to date (with what they need); empty = all
};

/// What happened to one job.
struct JobOutcome {
  std::string name;
  std::string stage;
  /// "up_to_date", "ran", "failed", "stale" (status / dry run), "not_run" (after a failure).
  std::string action;
  std::vector<std::string> reasons;  ///< why it is stale / ran
  std::string fingerprint;
  std::string command;      ///< shell form of the stage command (last one for sharded jobs)
  std::string grains;       ///< effective selection ("" = all)
  int stage_runs = 0;       ///< stage processes started (shards count separately)
  bool merged = false;      ///< output assembled from shards
  double seconds = 0;       ///< wall time spent on the job in this run
  double last_seconds = 0;  ///< wall time of the run that made the current output (0 = unknown)
  std::string error;
  std::filesystem::path log;
};

/// The driver's own report of a run or a status query.
struct RunReport {
  std::vector<JobOutcome> jobs;
  double seconds = 0;
  bool ok = true;
  /// One JSON object: {"ok":..,"seconds":..,"jobs":[{name, stage, action, reasons, ...}]}.
  Json ToJson() const;
  /// Human-readable lines.
  std::string ToText(bool with_commands) const;
};

/// The grain selection each job needs (nullopt = all grains / not per-grain): a job's own
/// `grains`, else for shape and packing the union of what their consumers need.
std::vector<std::optional<GrainSet>> DemandedGrains(const Pipeline& pipeline);

/// Runs the pipeline (or, with dry_run, only decides). Throws InvalidArgument (exit 2) for
/// missing executables, missing source inputs or unknown targets, naming the TOML line; a
/// failing stage is reported in the result (ok = false), not thrown.
RunReport RunPipelineJobs(const Pipeline& pipeline, const DriverOptions& options);

/// Status: like a dry run, with reasons.
RunReport PipelineStatus(const Pipeline& pipeline, const DriverOptions& options);

/// Removes the outputs of the selected jobs (all when no targets) and, when removing all, the
/// state directory. Returns the removed paths.
std::vector<std::filesystem::path> CleanPipeline(const Pipeline& pipeline,
                                                 const DriverOptions& options);

/// The stage command of a job with its current inputs (for graph/export), without fingerprint.
std::vector<std::string> StageCommand(const Pipeline& pipeline, const Job& job,
                                      const std::filesystem::path& bin_dir,
                                      const std::optional<GrainSet>& grains,
                                      const std::filesystem::path& output);

/// The default bin dir: the directory of the running executable.
std::filesystem::path DefaultBinDir();

}  // namespace ct2dem::pipeline
