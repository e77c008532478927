// A stand-in for every stage executable, so the driver's tests need none of the real stages.
// Its role comes from the name it is called by (ct2dem-phantom, -imaging, -shape, -packing,
// -dem). It reads its inputs through core's schema readers, writes a small output of the right
// schema with provenance (including --fingerprint), and appends one JSON line per start and end
// to $CT2DEM_FAKE_LOG. Control options: --fail-if FILE (exit 1 when FILE exists), --die-if FILE
// (SIGKILL itself half-way through writing its output when FILE exists), --sleep SECONDS.

#include <fmt/format.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <csignal>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <thread>

#include "core/agglomerates_schema.h"
#include "core/cli.h"
#include "core/error.h"
#include "core/h5.h"
#include "core/hash.h"
#include "core/provenance.h"
#include "core/shapes_schema.h"

namespace {

namespace fs = std::filesystem;
using ct2dem::Json;

void LogEvent(const std::string& role, const std::string& event, const std::string& grains,
              const std::string& output) {
  const char* path = std::getenv("CT2DEM_FAKE_LOG");
  if (!path) return;
  Json j = Json::MakeObject();
  j["role"] = role;
  j["event"] = event;
  j["pid"] = static_cast<int64_t>(getpid());
  j["grains"] = grains;
  j["output"] = output;
  j["t"] =
      std::chrono::duration<double>(std::chrono::system_clock::now().time_since_epoch()).count();
  std::ofstream(path, std::ios::app) << j.Dump() << "\n";
}

std::vector<uint32_t> Select(const std::vector<uint32_t>& all, const std::string& grains,
                             const std::string& shard) {
  std::vector<uint32_t> out;
  std::vector<uint32_t> wanted;
  if (!grains.empty()) {
    std::stringstream in(grains);
    std::string part;
    while (std::getline(in, part, ',')) wanted.push_back(static_cast<uint32_t>(std::stoul(part)));
  }
  int index = 0, count = 1;
  if (!shard.empty()) std::sscanf(shard.c_str(), "%d/%d", &index, &count);
  size_t k = 0;
  for (uint32_t id : all) {
    bool keep = wanted.empty() || std::find(wanted.begin(), wanted.end(), id) != wanted.end();
    if (keep && static_cast<int>(k++ % count) == index) out.push_back(id);
  }
  for (uint32_t id : wanted) {
    if (std::find(all.begin(), all.end(), id) == all.end()) {
      throw ct2dem::InvalidArgument(fmt::format("fake: grain {} is not in the input", id));
    }
  }
  return out;
}

// A number that depends on the options, so an option change changes the output's content.
double OptionSalt(const Json& options) {
  std::string h = ct2dem::HashText(options.Dump());
  return static_cast<double>(std::stoul(h.substr(h.size() - 6), nullptr, 16) % 1000) / 1000.0;
}

int RunFake(int argc, char** argv) {
  std::string role = fs::path(argv[0]).filename().string();
  if (role.starts_with("ct2dem-")) role = role.substr(7);
  CLI::App app{"fake ct2dem stage for the driver's tests"};
  ct2dem::CommonOptions common;
  ct2dem::AddCommonOptions(app, common, "ct2dem-" + role);
  std::vector<std::string> positionals;
  std::string output, grains, scene, shard, fail_if, die_if;
  double sleep_s = 0;
  app.add_option("args", positionals);
  app.add_option("-o", output)->required();
  app.add_option("--grains", grains);
  app.add_option("--scene", scene);
  app.add_option("--shard", shard);
  app.add_option("--fail-if", fail_if);
  app.add_option("--die-if", die_if);
  app.add_option("--sleep", sleep_s);
  app.allow_extras();
  ct2dem::ParseCommandLine(app, argc, argv, common);
  Json options = Json::MakeObject();
  for (const std::string& extra : app.remaining()) options[extra] = true;
  options["grains"] = grains;
  if (!scene.empty()) options["scene_hash"] = ct2dem::HashFile(scene);

  LogEvent(role, "start", grains, output);
  if (!fail_if.empty() && fs::exists(fail_if)) throw ct2dem::Error("fake: told to fail");
  if (sleep_s > 0) std::this_thread::sleep_for(std::chrono::duration<double>(sleep_s));
  bool die = !die_if.empty() && fs::exists(die_if);
  double salt = OptionSalt(options);

  ct2dem::Provenance prov;
  prov.tool = "ct2dem-" + role;
  prov.options = options;
  prov.fingerprint = common.fingerprint;
  fs::path h5_path = output;
  if (role == "phantom") {
    fs::create_directories(fs::path(output) / "slices");
    std::ofstream(fs::path(output) / "slices" / "slice_0000.tif") << options.Dump();
    h5_path = fs::path(output) / "truth.h5";
    prov.schema = "ct2dem/truth";
  } else if (role == "imaging") {
    prov.schema = "ct2dem/labels";
    prov.inputs.push_back(ct2dem::DescribeInput(positionals.at(0) + "/slice_0000.tif"));
  } else if (role == "shape") {
    prov.schema = std::string(ct2dem::kShapesSchema);
    prov.version = ct2dem::kShapesVersion;
  } else if (role == "packing") {
    prov.schema = std::string(ct2dem::kAgglomeratesSchema);
    prov.version = ct2dem::kAgglomeratesVersion;
  } else {
    prov.schema = "ct2dem/results";
  }

  ct2dem::h5::File out = ct2dem::h5::File::Create(h5_path);
  if (role == "phantom" || role == "imaging") {
    std::vector<uint32_t> ids;
    for (uint32_t i = 1; i <= 30; ++i) ids.push_back(i);
    out.Write<uint32_t>("grains/id", ids);
    out.Write<double>("grains/salt", std::vector<double>{salt});
  } else if (role == "shape") {
    ct2dem::h5::File in = ct2dem::h5::File::Open(positionals.at(0));
    std::vector<uint32_t> ids = Select(in.Read<uint32_t>("grains/id"), grains, shard);
    std::vector<ct2dem::ShapeRecord> records;
    for (uint32_t id : ids) {
      ct2dem::ShapeRecord r;
      r.id = id;
      r.degree = 1;
      r.coefficients = {id + salt, 0, 0, 0};
      r.volume = id;
      r.mesh.vertices = {{0, 0, 0}, {1, 0, 0}, {0, 1, 0}, {0, 0, 1}};
      r.mesh.faces = {{0, 2, 1}, {0, 1, 3}, {0, 3, 2}, {1, 2, 3}};
      records.push_back(r);
    }
    ct2dem::WriteShapes(out, records);
  } else if (role == "packing") {
    ct2dem::h5::File in = ct2dem::OpenShapesFile(positionals.at(0));
    std::vector<uint32_t> ids = Select(in.Read<uint32_t>("grains/id"), grains, shard);
    std::vector<ct2dem::Agglomerate> aggs;
    for (const ct2dem::ShapeRecord& s : ct2dem::ReadShapes(in, ids)) {
      ct2dem::Agglomerate a;
      a.id = s.id;
      a.positions = {{0, 0, 0}, {1, 0, 0}};
      a.radii = {s.coefficients[0] + salt, 0.5};
      a.bonds = {{0, 1}};
      a.bond_radii = {0.25};
      aggs.push_back(a);
    }
    ct2dem::WriteAgglomerates(out, aggs, 1.0);
  } else {
    ct2dem::h5::File in = ct2dem::OpenAgglomeratesFile(positionals.at(1));
    std::vector<uint32_t> ids = Select(in.Read<uint32_t>("grains/id"), grains, "");
    double sum = salt;
    for (const ct2dem::Agglomerate& a : ct2dem::ReadAgglomerates(in, ids)) sum += a.radii[0];
    out.Write<uint32_t>("grains/id", ids);
    ct2dem::h5::Group summary = out.CreateGroup("summary");
    summary.SetAttribute("radius_sum", sum);
    summary.SetAttribute("command", positionals.at(0));
  }
  ct2dem::WriteProvenance(out, prov);
  if (die) {
    LogEvent(role, "die", grains, output);
    std::raise(SIGKILL);
  }
  out.Commit();
  LogEvent(role, "end", grains, output);
  return 0;
}

}  // namespace

int main(int argc, char** argv) { return ct2dem::RunMain("fake", argc, argv, RunFake); }
