// bench_report: writes bench/REPORT.md (and its PNGs) from the CSVs of bench/TRADEOFF.md.
//   bench_report --md bench/REPORT.md --png-dir bench/REPORT_files --machine machine.txt
//                [--runs runs.csv] [--tradeoff A.csv ...] [--peers B.csv ...]
// A CSV that cannot be read is reported as a warning and in the stage's section, not fatal:
// the report shows whatever the stage benchmarks produced.

#include <fmt/format.h>

#include <fstream>

#include "bench/report/report.h"
#include "core/atomic_file.h"
#include "core/cli.h"
#include "core/error.h"
#include "core/log.h"

namespace {

namespace fs = std::filesystem;
namespace br = ct2dem::bench_report;

int Run(int argc, char** argv) {
  CLI::App app{"bench_report: bench/REPORT.md from the stage benchmarks' CSV files"};
  ct2dem::CommonOptions common;
  ct2dem::AddCommonOptions(app, common, "bench_report");
  std::string md, png_dir, machine, runs, command;
  std::vector<std::string> tradeoff, peers;
  app.add_option("--md", md, "Report to write")->required();
  app.add_option("--png-dir", png_dir, "Directory of the PNG plots")->required();
  app.add_option("--machine", machine, "key=value file: cpu, cores, ram, os, compiler, date");
  app.add_option("--runs", runs, "runs.csv of report.sh (status of every stage benchmark)");
  app.add_option("--tradeoff", tradeoff, "--tradeoff-csv files");
  app.add_option("--peers", peers, "--peers-csv files");
  app.add_option("--command", command, "Command line shown at the top of the report");
  ct2dem::ParseCommandLine(app, argc, argv, common);

  br::ReportInputs in;
  if (!machine.empty()) in.machine = br::ReadMachine(machine);
  if (!runs.empty()) in.runs = br::ReadRunsCsv(runs);
  auto note_bad = [&](const std::string& file, const std::string& why) {
    ct2dem::LogWarning("{}", why);
    // The stage of a bad file is its directory name when report.sh wrote it (WORK/<stage>/...).
    std::string stage = fs::path(file).parent_path().filename().string();
    for (br::StageRun& r : in.runs) {
      if (r.stage == stage) {
        r.status = "failed";
        r.detail = "unreadable CSV: " + why;
      }
    }
  };
  for (const std::string& f : tradeoff) {
    try {
      std::vector<br::TradeoffRow> rows = br::ReadTradeoffCsv(f);
      in.tradeoff.insert(in.tradeoff.end(), rows.begin(), rows.end());
    } catch (const ct2dem::Error& e) {
      note_bad(f, e.what());
    }
  }
  for (const std::string& f : peers) {
    try {
      std::vector<br::PeerRow> rows = br::ReadPeersCsv(f);
      in.peers.insert(in.peers.end(), rows.begin(), rows.end());
    } catch (const ct2dem::Error& e) {
      note_bad(f, e.what());
    }
  }
  in.png_dir = fs::absolute(png_dir);
  in.report_dir = fs::absolute(md).parent_path();
  in.command = command;
  std::string text = br::BuildReport(in);
  ct2dem::AtomicFile file(md);
  {
    std::ofstream out(file.temp_path());
    out << text;
    out.flush();
    if (!out) throw ct2dem::IoError(fmt::format("bench_report: cannot write {}", md));
  }
  file.Commit();
  fmt::print("wrote {} ({} curve rows, {} peer rows)\n", md, in.tradeoff.size(), in.peers.size());
  return 0;
}

}  // namespace

int main(int argc, char** argv) { return ct2dem::RunMain("bench_report", argc, argv, Run); }
