#pragma once
/// @file bench/REPORT.md from the CSVs of bench/TRADEOFF.md: the run-time-against-error curve of
/// every stage's main accuracy knob (PNG plots), the side-by-side tables with the peers, and for
/// every figure the machine, the thread count and the load average at the time it was measured.
/// `bench/report.sh` runs the stage benchmarks and calls `bench_report` (report_main.cc), which
/// is a thin layer over these functions so they are unit-tested on synthetic CSVs.

#include <filesystem>
#include <string>
#include <vector>

namespace ct2dem::bench_report {

/// One row of a `--tradeoff-csv` file (header in kTradeoffHeader).
struct TradeoffRow {
  std::string stage, case_name, knob;
  double knob_value = 0;
  std::string error_name;
  double error = 0;
  std::string error_unit;
  double time_s = 0;
  std::string time_kind;  ///< "wall" or "cpu"
  int threads = 0;
  int repeats = 0;
};

/// One row of a `--peers-csv` file (header in kPeersHeader).
struct PeerRow {
  std::string stage, scene, code;
  int threads = 0;
  std::string metric;
  double value = 0;
  std::string unit;
};

/// What happened to one stage benchmark in the report run (written by report.sh to runs.csv:
/// `stage,status,seconds,threads,load_before,load_after,detail`).
struct StageRun {
  std::string stage;
  std::string status;  ///< "ok", "failed", "missing" (no benchmark / no CSV), "skipped"
  double seconds = 0;  ///< wall time of the benchmark run
  int threads = 0;     ///< OMP_NUM_THREADS given to it
  std::string load_before, load_after;  ///< /proc/loadavg's three numbers
  std::string detail;                   ///< command, or why it is missing / failed
};

/// The machine (report.sh writes `key=value` lines: cpu, cores, ram, os, compiler, date, ...).
struct Machine {
  std::vector<std::pair<std::string, std::string>> entries;
  /// Value of `key`, or "unknown".
  std::string Get(const std::string& key) const;
};

inline constexpr const char* kTradeoffHeader =
    "stage,case,knob,knob_value,error_name,error,error_unit,time_s,time_kind,threads,repeats";
inline constexpr const char* kPeersHeader = "stage,scene,code,threads,metric,value,unit";

/// Splits one CSV line (double-quoted fields with "" escapes allowed).
std::vector<std::string> SplitCsvLine(const std::string& line);

/// Reads a tradeoff CSV. Throws InvalidArgument naming `file:line` for a wrong header, a wrong
/// number of fields or a field that is not a number where one is needed.
std::vector<TradeoffRow> ReadTradeoffCsv(const std::filesystem::path& file);
/// Reads a peers CSV; errors as ReadTradeoffCsv.
std::vector<PeerRow> ReadPeersCsv(const std::filesystem::path& file);
/// Reads report.sh's runs.csv (header `stage,status,seconds,threads,load_before,load_after,
/// detail`).
std::vector<StageRun> ReadRunsCsv(const std::filesystem::path& file);
/// Reads `key=value` lines (blank lines and `#` comments ignored).
Machine ReadMachine(const std::filesystem::path& file);

/// One curve: the rows of one (stage, case, knob, error_name), sorted by knob value.
struct Curve {
  std::string stage, case_name, knob, error_name, error_unit, time_kind;
  std::vector<int> threads;  ///< distinct thread counts of its rows
  std::vector<TradeoffRow> points;
};

/// Groups rows into curves, in order of first appearance (stage order of `stages` first; stages
/// not listed come after, alphabetically).
std::vector<Curve> GroupCurves(const std::vector<TradeoffRow>& rows,
                               const std::vector<std::string>& stages);

/// Inputs of the report.
struct ReportInputs {
  Machine machine;
  std::vector<StageRun> runs;
  std::vector<TradeoffRow> tradeoff;
  std::vector<PeerRow> peers;
  std::vector<std::string> stages = {"imaging", "shape", "packing", "dem", "oedometer"};
  std::filesystem::path png_dir;     ///< where the PNGs go (created)
  std::filesystem::path report_dir;  ///< directory of REPORT.md (links are relative to it)
  bool draw_png = true;              ///< false: no PNG written (links still listed)
  std::string command;               ///< the command that made the report (shown at the top)
};

/// Writes the PNGs and returns the Markdown of REPORT.md. A stage without rows is listed with
/// its run status (missing / failed and why), never silently dropped.
std::string BuildReport(const ReportInputs& in);

/// File-name-safe form of a label ("dem/strength rel" → "dem_strength_rel").
std::string Slug(const std::string& text);

}  // namespace ct2dem::bench_report
