#include "pipeline/merge.h"

#include <fmt/format.h>

#include <algorithm>
#include <set>

#include "core/agglomerates_schema.h"
#include "core/error.h"
#include "core/h5.h"
#include "core/shapes_schema.h"
#include "core/version.h"

namespace ct2dem::pipeline {

namespace fs = std::filesystem;

namespace {

// Which ids to take from each shard: the wanted ids it holds that no earlier shard gave.
// `producers` gets the distinct `producer` attributes of the shards that contribute grains.
template <typename Record>
std::vector<Record> Collect(const std::vector<fs::path>& shards, const GrainSet& ids,
                            const std::string& schema, double* lambda,
                            std::vector<std::string>* producers) {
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
    if (std::find(producers->begin(), producers->end(), info.producer) == producers->end()) {
      producers->push_back(info.producer);
    }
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
  std::vector<std::string> producers;
  {
    h5::File first = h5::File::Open(shards.front());
    ProvenanceInfo info = ReadProvenance(first);
    schema = info.schema;
    producers.push_back(info.producer);  // kept only if no shard contributes a grain
  }
  std::vector<std::string> contributing;
  h5::File out = h5::File::Create(output);
  size_t count = 0;
  if (schema == kShapesSchema) {
    std::vector<ShapeRecord> records =
        Collect<ShapeRecord>(shards, ids, schema, nullptr, &contributing);
    provenance.schema = std::string(kShapesSchema);
    provenance.version = kShapesVersion;
    WriteShapes(out, records);
    count = records.size();
  } else if (schema == kAgglomeratesSchema) {
    double lambda = 0;
    std::vector<Agglomerate> records =
        Collect<Agglomerate>(shards, ids, schema, &lambda, &contributing);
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
  // The data were computed by the stage that wrote the shards, not by the driver: the producer
  // names that stage (tool, version, git SHA, as the shards carry it) and then the merge step,
  // e.g. "ct2dem-packing 0.1.0 (abc); shards merged by ct2dem merge 0.1.0 (abc)".
  if (!contributing.empty()) producers = contributing;
  std::string stage;
  for (const std::string& p : producers)
    stage += fmt::format("{}{}", stage.empty() ? "" : " + ", p.empty() ? "unknown producer" : p);
  out.SetAttribute("producer", fmt::format("{}; shards merged by {}", stage,
                                           ProducerString(provenance.tool + " merge")));
  std::string from;
  for (const fs::path& s : shards)
    from += fmt::format("{}{}", from.empty() ? "" : "\n", s.string());
  out.SetAttribute("merged_from", from);
  out.Commit();
  return count;
}

}  // namespace ct2dem::pipeline
