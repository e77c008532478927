#include "pipeline/cli.h"

#include <fmt/format.h>

#include <fstream>
#include <iostream>
#include <sstream>

#include "core/atomic_file.h"
#include "core/cli.h"
#include "core/error.h"
#include "core/log.h"
#include "core/provenance.h"
#include "pipeline/config.h"
#include "pipeline/driver.h"
#include "pipeline/graph.h"
#include "pipeline/merge.h"
#include "pipeline/report.h"

namespace ct2dem::pipeline {

namespace fs = std::filesystem;

namespace {

void WriteText(const fs::path& path, const std::string& text) {
  AtomicFile file(path);
  {
    std::ofstream out(file.temp_path());
    out << text;
    out.flush();
    if (!out) throw IoError(fmt::format("ct2dem: cannot write {}", path.string()));
  }
  file.Commit();
}

int Merge(const CommonOptions& common, const std::vector<std::string>& args,
          const std::string& output) {
  if (output.empty()) throw InvalidArgument("ct2dem: merge needs -o OUTPUT");
  if (args.empty()) throw InvalidArgument("ct2dem: merge needs shard files");
  std::vector<fs::path> shards(args.begin(), args.end());
  Provenance prov;
  prov.tool = "ct2dem";
  prov.options = Json::MakeObject();
  for (const fs::path& s : shards) prov.inputs.push_back(DescribeInput(s));
  prov.fingerprint = common.fingerprint;
  size_t n = MergeShards(shards, {}, output, prov);
  Json j = Json::MakeObject();
  j["grains"] = static_cast<int64_t>(n);
  j["output"] = output;
  PrintSummary(common, j,
               fmt::format("merged {} grains from {} shards into {}", n, shards.size(), output));
  return 0;
}

}  // namespace

int RunPipeline(int argc, char** argv) {
  CLI::App app{
      "ct2dem: runs the ct2dem stages named in a pipeline TOML file, make-style: a job reruns "
      "only when its fingerprint (stage, tool version, options, input contents) changed."};
  CommonOptions common;
  AddCommonOptions(app, common, "ct2dem");
  std::string command;
  std::vector<std::string> args;
  DriverOptions options;
  std::string force;
  std::string bin_dir;
  std::string format = "make";
  std::string output;
  app.add_option("command", command,
                 "run | status | clean | graph | export | merge (join shard files)")
      ->required()
      ->check(CLI::IsMember({"run", "status", "clean", "graph", "export", "merge"}));
  app.add_option("file", args, "FILE.toml [TARGET...]  (merge: SHARD...)");
  app.add_option("-j,--jobs", options.jobs, "Jobs run at once")
      ->check(CLI::Range(1, 256))
      ->capture_default_str();
  app.add_flag("-n,--dry-run", options.dry_run, "Show what would run, run nothing");
  CLI::Option* force_opt =
      app.add_option("--force", force,
                     "Rerun every selected job, or those of a STAGE or job name (comma list)")
          ->expected(0, 1);
  app.add_option("--bin-dir", bin_dir,
                 "Directory of the ct2dem-<stage> executables (default: next to ct2dem)");
  app.add_option("--format", format, "export: make or snakemake")
      ->check(CLI::IsMember({"make", "snakemake"}))
      ->capture_default_str();
  app.add_option("-o,--output", output, "export: file to write (default stdout); merge: output");
  ParseCommandLine(app, argc, argv, common);

  if (command == "merge") return Merge(common, args, output);

  if (force_opt->count() > 0) {
    // `--force FILE.toml` means --force (everything) followed by the file.
    if (force.ends_with(".toml")) {
      args.insert(args.begin(), force);
      force.clear();
    }
    if (force.empty()) {
      options.force_all = true;
    } else {
      std::stringstream in(force);
      std::string part;
      while (std::getline(in, part, ',')) {
        if (!part.empty()) options.force.push_back(part);
      }
    }
  }
  if (args.empty()) throw InvalidArgument(fmt::format("ct2dem: {} needs a FILE.toml", command));
  options.bin_dir = bin_dir;
  options.targets.assign(args.begin() + 1, args.end());
  Pipeline pipeline = LoadPipeline(args.front());
  fs::path bin = bin_dir.empty() ? DefaultBinDir() : fs::absolute(bin_dir);

  if (command == "graph") {
    std::string dot = GraphDot(pipeline);
    if (output.empty()) {
      std::cout << dot;
    } else {
      WriteText(output, dot);
    }
    return 0;
  }
  if (command == "export") {
    std::string text = ExportWorkflow(
        pipeline, format == "make" ? ExportFormat::kMake : ExportFormat::kSnakemake, bin);
    if (output.empty()) {
      std::cout << text;
    } else {
      WriteText(output, text);
    }
    return 0;
  }
  if (command == "clean") {
    std::vector<fs::path> removed = CleanPipeline(pipeline, options);
    Json j = Json::MakeObject();
    Json list = Json::MakeArray();
    std::string text;
    for (const fs::path& p : removed) {
      list.push_back(p.string());
      text += "removed " + p.string() + "\n";
    }
    j["removed"] = std::move(list);
    PrintSummary(common, j, text.empty() ? "nothing to remove" : text);
    return 0;
  }
  if (command == "status") {
    RunReport report = PipelineStatus(pipeline, options);
    PrintSummary(common, report.ToJson(), report.ToText(false));
    return 0;
  }
  RunReport report = RunPipelineJobs(pipeline, options);
  if (!options.dry_run) {
    try {
      WriteRunReport(pipeline, report);
      LogInfo("report: {}", pipeline.report.string());
    } catch (const Error& e) {
      LogWarning("cannot write the report: {}", e.what());
    }
  }
  PrintSummary(common, report.ToJson(), report.ToText(options.dry_run));
  return report.ok ? 0 : 1;
}

}  // namespace ct2dem::pipeline
