#pragma once
/// @file Joining per-grain shard outputs (shapes.h5 or agglomerates.h5 written for subsets of the
/// grains) into one file, with core's schema readers and writers.

#include <filesystem>
#include <string>
#include <vector>

#include "core/json.h"
#include "core/provenance.h"
#include "pipeline/config.h"

namespace ct2dem::pipeline {

/// Writes `output` (atomically) with the grains `ids` taken from `shards` (each grain from the
/// first shard that has it; ids present in no shard are skipped), sorted by id. The schema
/// (`ct2dem/shapes` or `ct2dem/agglomerates`) is the first shard's; all shards must share it.
/// `provenance.schema`/`version` are filled in here. `ids` empty = every grain of every shard.
/// The `producer` attribute names the stage that wrote the shards and then the merge step:
/// "<shard producer>; shards merged by <provenance.tool> merge <version> (<git SHA>)" (distinct
/// shard producers joined by " + "); `merged_from` lists the shard paths.
/// Returns the number of grains written. Throws SchemaError for a bad or mixed shard, IoError.
size_t MergeShards(const std::vector<std::filesystem::path>& shards, const GrainSet& ids,
                   const std::filesystem::path& output, Provenance provenance);

}  // namespace ct2dem::pipeline
