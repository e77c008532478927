#pragma once
/// @file The job graph for people and for other workflow engines: Graphviz DOT, and a Makefile
/// or Snakefile that runs the same stage commands (with `--shard i/n` rules and a merge step for
/// per-grain jobs that set `shards = N`), so a cluster scheduler can run them.

#include <filesystem>
#include <string>

#include "pipeline/config.h"

namespace ct2dem::pipeline {

/// DOT text of the job graph (jobs as boxes with stage and output, edges from producer to
/// consumer labelled with the grain selection pulled upstream).
std::string GraphDot(const Pipeline& pipeline);

/// Export formats.
enum class ExportFormat { kMake, kSnakemake };

/// A Makefile or Snakefile running the pipeline's stages from `bin_dir`; the merge rules call
/// `ct2dem merge` found in `bin_dir` too.
std::string ExportWorkflow(const Pipeline& pipeline, ExportFormat format,
                           const std::filesystem::path& bin_dir);

}  // namespace ct2dem::pipeline
