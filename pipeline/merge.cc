#include "pipeline/merge.h"

#include <fmt/format.h>

#include <algorithm>
#include <set>

#include "core/agglomerates_schema.h"
#include "core/error.h"
#include "core/h5.h"
#include "core/shapes_schema.h"

namespace ct2dem::pipeline {

namespace fs = std::filesystem;

namespace {

// Which ids to take from each shard: the wanted ids it holds that no earlier shard gave.
template <typename Record>
std::vector<Record> Collect(const std::vector<fs::path>& shards, const GrainSet& ids,
                            const std::string& schema, double* lambda) {
  std::set<uint32_t> wanted(ids.begin(), ids.end());
  std::set<uint32_t> taken;
  std::vector<Record> out;
  bool first = true;
  for (const fs::path& path : shards) {
    h5::File file = h5::File::Open(path);
    ProvenanceInfo info = ReadProvenance(file);
    if (info.schema != schema) {
      throw SchemaError(fmt::format("ct2dem: merge: {} has schema '{}', expected '{}'",
                                    path.string(), info.schema, schema));
    }
    std::vector<uint32_t> have = file.Read<uint32_t>("grains/id");
    std::vector<uint32_t> take;
    for (uint32_t id : std::set<uint32_t>(have.begin(), have.end())) {
      if ((wanted.empty() || wanted.count(id)) && !taken.count(id)) take.push_back(id);
    }
    if (take.empty()) continue;
    taken.insert(take.begin(), take.end());
    std::vector<Record> part;
    if constexpr (std::is_same_v<Record, ShapeRecord>) {
      part = ReadShapes(file, take);
    } else {
      double shard_lambda = 0;
      part = ReadAgglomerates(file, take, true, &shard_lambda);
      if (!first && shard_lambda != *lambda) {
        throw SchemaError(
            fmt::format("ct2dem: merge: {} has bond radius multiplier {}, "
                        "earlier shards {}",
                        path.string(), shard_lambda, *lambda));
      }
      *lambda = shard_lambda;
    }
    first = false;
    for (Record& r : part) out.push_back(std::move(r));
  }
  // Sort by id; a control agglomerate keeps its place after its grain's real one.
  std::stable_sort(out.begin(), out.end(), [](const Record& a, const Record& b) {
    if constexpr (std::is_same_v<Record, ShapeRecord>) {
      return a.id < b.id;
    } else {
      return std::pair(a.id, a.control_of != 0) < std::pair(b.id, b.control_of != 0);
    }
  });
  return out;
}

}  // namespace

size_t MergeShards(const std::vector<fs::path>& shards, const GrainSet& ids, const fs::path& output,
                   Provenance provenance) {
  if (shards.empty()) throw InvalidArgument("ct2dem: merge: no shard files");
  std::string schema;
  {
    h5::File first = h5::File::Open(shards.front());
    schema = ReadProvenance(first).schema;
  }
  h5::File out = h5::File::Create(output);
  size_t count = 0;
  if (schema == kShapesSchema) {
    std::vector<ShapeRecord> records = Collect<ShapeRecord>(shards, ids, schema, nullptr);
    provenance.schema = std::string(kShapesSchema);
    provenance.version = kShapesVersion;
    WriteShapes(out, records);
    count = records.size();
  } else if (schema == kAgglomeratesSchema) {
    double lambda = 0;
    std::vector<Agglomerate> records = Collect<Agglomerate>(shards, ids, schema, &lambda);
    provenance.schema = std::string(kAgglomeratesSchema);
    provenance.version = kAgglomeratesVersion;
    WriteAgglomerates(out, records, lambda);
    count = records.size();
  } else {
    throw SchemaError(
        fmt::format("ct2dem: merge: {} has schema '{}'; only '{}' and '{}' "
                    "shards can be merged",
                    shards.front().string(), schema, kShapesSchema, kAgglomeratesSchema));
  }
  WriteProvenance(out, provenance);
  std::string from;
  for (const fs::path& s : shards)
    from += fmt::format("{}{}", from.empty() ? "" : "\n", s.string());
  out.SetAttribute("merged_from", from);
  out.Commit();
  return count;
}

}  // namespace ct2dem::pipeline
