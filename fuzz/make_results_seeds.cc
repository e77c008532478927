// Writes the seed files of fuzz_results into DIR with core's own writers (WriteProvenance,
// WriteSeries, WriteSummary), so the seeds have the layout ct2dem-dem writes: a single run at the
// root, a batch under /runs, and hand-made breaks of the series contract (columns of different
// lengths, a 2-D column, an integer and an empty column, a group and a wrong-typed unit inside
// /series, a compressed column, a newer schema). Kept small (a few kB each) for the fuzzer.
//   make_results_seeds DIR
#include <cstdio>
#include <filesystem>
#include <functional>
#include <string>
#include <vector>

#include "core/h5.h"
#include "core/provenance.h"
#include "core/results_schema.h"

namespace {

using ct2dem::h5::File;
using ct2dem::h5::Group;

ct2dem::SeriesTable Series(size_t rows) {
  ct2dem::SeriesTable t;
  t.AddColumn("time", "s");
  t.AddColumn("gap", "m");
  t.AddColumn("force", "N");
  for (size_t r = 0; r < rows; ++r) t.AddRow({1e-6 * r, 1e-3 - 1e-6 * r, 0.5 * r});
  return t;
}

void Seed(const std::filesystem::path& dir, const std::string& name,
          const std::function<void(File&)>& fill, ct2dem::SchemaVersion version = {1, 0}) {
  File f = File::Create(dir / name);
  ct2dem::Provenance p;
  p.schema = std::string(ct2dem::kResultsSchema);
  p.version = version;
  p.tool = "make_results_seeds";
  WriteProvenance(f, p);
  fill(f);
  f.Commit();
}

}  // namespace

int main(int argc, char** argv) {
  if (argc != 2) {
    std::fprintf(stderr, "usage: %s DIR\n", argv[0]);
    return 2;
  }
  const std::filesystem::path dir = argv[1];
  std::filesystem::create_directories(dir);
  Seed(dir, "single", [](File& f) {
    WriteSeries(f, Series(6));
    WriteSummary(f, ct2dem::Json::Parse(R"({"grain": 5, "crushed": true, "note": "x"})"));
  });
  Seed(dir, "batch", [](File& f) {
    for (const char* run : {"runs/3", "runs/3_control", "runs/7"}) {
      Group g = f.RequireGroup(run);
      WriteSeries(g, Series(4));
    }
  });
  Seed(dir, "lengths_differ", [](File& f) {
    Group g = f.RequireGroup("series");
    g.Write<double>("force", std::vector<double>{1, 2, 3});
    g.Write<double>("time", std::vector<double>{0, 1, 2, 3, 4, 5, 6, 7});
  });
  Seed(dir, "batch_lengths_differ", [](File& f) {
    Group g = f.RequireGroup("runs/1/series");
    g.Write<double>("a_first", std::vector<double>{1});
    g.Write<double>("b_second", std::vector<double>{1, 2, 3, 4, 5, 6, 7, 8, 9});
  });
  Seed(dir, "two_d_column", [](File& f) {
    Group g = f.RequireGroup("series");
    g.Write<double>("time", std::vector<double>{0, 1, 2, 3});
    g.Write<double>("position", std::vector<double>(12, 1.0), {4, 3});
  });
  Seed(dir, "integer_and_empty", [](File& f) {
    Group g = f.RequireGroup("series");
    g.Write<uint8_t>("broken", std::vector<uint8_t>{0, 1, 2});
    g.Write<double>("empty", std::vector<double>{});
  });
  Seed(dir, "group_in_series", [](File& f) {
    Group g = f.RequireGroup("series");
    g.Write<double>("time", std::vector<double>{0, 1});
    g.RequireGroup("nested");
  });
  Seed(dir, "numeric_unit", [](File& f) {
    Group g = f.RequireGroup("series");
    g.Write<double>("time", std::vector<double>{0, 1}).SetAttribute("unit", 3.0);
  });
  Seed(dir, "deflated", [](File& f) {
    ct2dem::h5::DatasetOptions o;
    o.chunk = {16};
    o.deflate = 4;
    Group g = f.RequireGroup("series");
    g.Write<double>("time", std::vector<double>(64, 2.5), {}, o);
  });
  Seed(dir, "no_series", [](File& f) { f.RequireGroup("runs/1/fragments"); });
  Seed(dir, "newer_major", [](File& f) { WriteSeries(f, Series(2)); }, {2, 0});
  return 0;
}
