#include "bench/report/report.h"

#include <fmt/format.h>

#include <algorithm>
#include <cmath>
#include <fstream>
#include <map>
#include <set>

#include "core/error.h"
#include "core/plot.h"

namespace ct2dem::bench_report {

namespace fs = std::filesystem;

namespace {

// Lines of a CSV file with their numbers; the header is checked against `header`.
std::vector<std::pair<int, std::vector<std::string>>> ReadCsv(const fs::path& file,
                                                              const std::string& header) {
  std::ifstream in(file);
  if (!in) throw IoError(fmt::format("bench_report: cannot read {}", file.string()));
  std::vector<std::pair<int, std::vector<std::string>>> rows;
  std::string line;
  int number = 0;
  size_t columns = SplitCsvLine(header).size();
  bool seen_header = false;
  while (std::getline(in, line)) {
    ++number;
    if (!line.empty() && line.back() == '\r') line.pop_back();
    if (line.empty() || line[0] == '#') continue;
    if (!seen_header) {
      if (line != header) {
        throw InvalidArgument(fmt::format("bench_report: {}:{}: header '{}', expected '{}'",
                                          file.string(), number, line, header));
      }
      seen_header = true;
      continue;
    }
    std::vector<std::string> fields = SplitCsvLine(line);
    if (fields.size() != columns) {
      throw InvalidArgument(fmt::format("bench_report: {}:{}: {} fields, expected {}",
                                        file.string(), number, fields.size(), columns));
    }
    rows.emplace_back(number, std::move(fields));
  }
  if (!seen_header) {
    throw InvalidArgument(
        fmt::format("bench_report: {}: empty (no header '{}')", file.string(), header));
  }
  return rows;
}

double Number(const std::string& text, const fs::path& file, int line, const char* column) {
  try {
    size_t used = 0;
    double v = std::stod(text, &used);
    if (used == text.size()) return v;
  } catch (const std::exception&) {
  }
  throw InvalidArgument(fmt::format("bench_report: {}:{}: column {}: '{}' is not a number",
                                    file.string(), line, column, text));
}

int Integer(const std::string& text, const fs::path& file, int line, const char* column) {
  double v = Number(text, file, line, column);
  if (v != std::floor(v) || v < 0 || v > 1e9) {
    throw InvalidArgument(fmt::format("bench_report: {}:{}: column {}: '{}' is not a count",
                                      file.string(), line, column, text));
  }
  return static_cast<int>(v);
}

// The Hershey font of the plots has ASCII only.
std::string Ascii(const std::string& s) {
  std::string out;
  for (unsigned char c : s) out += c < 128 ? static_cast<char>(c) : '?';
  return out;
}

std::string Num(double v) { return fmt::format("{:.4g}", v); }

std::string Cell(const std::string& s) {
  std::string out;
  for (char c : s) {
    if (c == '|')
      out += "\\|";
    else if (c == '\n')
      out += ' ';
    else
      out += c;
  }
  return out;
}

std::string RunLine(const StageRun* run) {
  if (!run) return "benchmark not run by this report (no entry in runs.csv)";
  std::string load = run->load_before.empty() ? std::string()
                                              : fmt::format("; load average {} before, {} after",
                                                            run->load_before, run->load_after);
  if (run->status == "ok") {
    return fmt::format("benchmark ran in {:.0f} s wall with OMP_NUM_THREADS={}{}", run->seconds,
                       run->threads, load);
  }
  return fmt::format("**{}**: {}{}", run->status, run->detail, load);
}

}  // namespace

std::string Machine::Get(const std::string& key) const {
  for (const auto& [k, v] : entries) {
    if (k == key) return v;
  }
  return "unknown";
}

std::vector<std::string> SplitCsvLine(const std::string& line) {
  std::vector<std::string> out(1);
  bool quoted = false;
  for (size_t i = 0; i < line.size(); ++i) {
    char c = line[i];
    if (quoted) {
      if (c == '"' && i + 1 < line.size() && line[i + 1] == '"') {
        out.back() += '"';
        ++i;
      } else if (c == '"') {
        quoted = false;
      } else {
        out.back() += c;
      }
    } else if (c == '"') {
      quoted = true;
    } else if (c == ',') {
      out.emplace_back();
    } else {
      out.back() += c;
    }
  }
  return out;
}

std::vector<TradeoffRow> ReadTradeoffCsv(const fs::path& file) {
  std::vector<TradeoffRow> rows;
  for (const auto& [n, f] : ReadCsv(file, kTradeoffHeader)) {
    TradeoffRow r;
    r.stage = f[0];
    r.case_name = f[1];
    r.knob = f[2];
    r.knob_value = Number(f[3], file, n, "knob_value");
    r.error_name = f[4];
    r.error = Number(f[5], file, n, "error");
    r.error_unit = f[6];
    r.time_s = Number(f[7], file, n, "time_s");
    r.time_kind = f[8];
    r.threads = Integer(f[9], file, n, "threads");
    r.repeats = Integer(f[10], file, n, "repeats");
    if (r.stage.empty() || r.knob.empty() || r.error_name.empty()) {
      throw InvalidArgument(
          fmt::format("bench_report: {}:{}: empty stage, knob or error_name", file.string(), n));
    }
    rows.push_back(std::move(r));
  }
  return rows;
}

std::vector<PeerRow> ReadPeersCsv(const fs::path& file) {
  std::vector<PeerRow> rows;
  for (const auto& [n, f] : ReadCsv(file, kPeersHeader)) {
    PeerRow r;
    r.stage = f[0];
    r.scene = f[1];
    r.code = f[2];
    r.threads = Integer(f[3], file, n, "threads");
    r.metric = f[4];
    r.value = Number(f[5], file, n, "value");
    r.unit = f[6];
    rows.push_back(std::move(r));
  }
  return rows;
}

std::vector<StageRun> ReadRunsCsv(const fs::path& file) {
  std::vector<StageRun> runs;
  for (const auto& [n, f] :
       ReadCsv(file, "stage,status,seconds,threads,load_before,load_after,detail")) {
    StageRun r;
    r.stage = f[0];
    r.status = f[1];
    r.seconds = Number(f[2], file, n, "seconds");
    r.threads = Integer(f[3], file, n, "threads");
    r.load_before = f[4];
    r.load_after = f[5];
    r.detail = f[6];
    runs.push_back(std::move(r));
  }
  return runs;
}

Machine ReadMachine(const fs::path& file) {
  std::ifstream in(file);
  if (!in) throw IoError(fmt::format("bench_report: cannot read {}", file.string()));
  Machine m;
  std::string line;
  while (std::getline(in, line)) {
    if (line.empty() || line[0] == '#') continue;
    size_t eq = line.find('=');
    if (eq == std::string::npos) continue;
    m.entries.emplace_back(line.substr(0, eq), line.substr(eq + 1));
  }
  return m;
}

std::vector<Curve> GroupCurves(const std::vector<TradeoffRow>& rows,
                               const std::vector<std::string>& stages) {
  auto rank = [&](const std::string& stage) {
    auto it = std::find(stages.begin(), stages.end(), stage);
    return it == stages.end() ? stages.size() : static_cast<size_t>(it - stages.begin());
  };
  std::vector<Curve> curves;
  for (const TradeoffRow& r : rows) {
    auto it = std::find_if(curves.begin(), curves.end(), [&](const Curve& c) {
      return c.stage == r.stage && c.case_name == r.case_name && c.knob == r.knob &&
             c.error_name == r.error_name;
    });
    if (it == curves.end()) {
      curves.push_back(
          {r.stage, r.case_name, r.knob, r.error_name, r.error_unit, r.time_kind, {}, {}});
      it = curves.end() - 1;
    }
    it->points.push_back(r);
    if (std::find(it->threads.begin(), it->threads.end(), r.threads) == it->threads.end()) {
      it->threads.push_back(r.threads);
    }
    if (it->time_kind != r.time_kind) it->time_kind = "mixed";
  }
  for (Curve& c : curves) {
    std::stable_sort(
        c.points.begin(), c.points.end(),
        [](const TradeoffRow& a, const TradeoffRow& b) { return a.knob_value < b.knob_value; });
    std::sort(c.threads.begin(), c.threads.end());
  }
  std::stable_sort(curves.begin(), curves.end(), [&](const Curve& a, const Curve& b) {
    size_t ra = rank(a.stage), rb = rank(b.stage);
    if (ra != rb) return ra < rb;
    if (ra == stages.size()) return a.stage < b.stage;
    return false;
  });
  return curves;
}

std::string Slug(const std::string& text) {
  std::string out;
  for (char c : text) {
    bool ok = (c >= 'a' && c <= 'z') || (c >= 'A' && c <= 'Z') || (c >= '0' && c <= '9') ||
              c == '-' || c == '.';
    if (ok) {
      out += c;
    } else if (out.empty() || out.back() != '_') {
      out += '_';
    }
  }
  while (!out.empty() && out.back() == '_') out.pop_back();
  return out.empty() ? "x" : out;
}

std::string BuildReport(const ReportInputs& in) {
  std::vector<Curve> curves = GroupCurves(in.tradeoff, in.stages);
  // Every stage that has a run, a row or is expected, in the expected order.
  std::vector<std::string> stages = in.stages;
  auto add = [&](const std::string& s) {
    if (std::find(stages.begin(), stages.end(), s) == stages.end()) stages.push_back(s);
  };
  for (const StageRun& r : in.runs) add(r.stage);
  for (const TradeoffRow& r : in.tradeoff) add(r.stage);
  for (const PeerRow& r : in.peers) add(r.stage);

  std::string machine =
      fmt::format("{}, {} cores, {} RAM, {}", in.machine.Get("cpu"), in.machine.Get("cores"),
                  in.machine.Get("ram"), in.machine.Get("os"));
  std::string md = "# Run time against error, all stages\n\n";
  md += fmt::format(
      "Generated by `{}` on {} (do not edit by hand). Machine for every figure: {}; compiler {}. "
      "The machine is shared: wall times move with the load average, which is given for every "
      "benchmark; compare ratios within one figure. CSV contract: "
      "[TRADEOFF.md](TRADEOFF.md).\n\n",
      in.command.empty() ? "bench/report.sh" : in.command, in.machine.Get("date"), machine,
      in.machine.Get("compiler"));

  md += "| stage | benchmark | curves | peer rows |\n| --- | --- | ---: | ---: |\n";
  for (const std::string& s : stages) {
    const StageRun* run = nullptr;
    for (const StageRun& r : in.runs) {
      if (r.stage == s) run = &r;
    }
    size_t n_curves =
        std::count_if(curves.begin(), curves.end(), [&](const Curve& c) { return c.stage == s; });
    size_t n_peers = std::count_if(in.peers.begin(), in.peers.end(),
                                   [&](const PeerRow& p) { return p.stage == s; });
    std::string status = run ? run->status : (n_curves + n_peers ? "ok (CSV given)" : "missing");
    md += fmt::format("| {} | {} | {} | {} |\n", s, status, n_curves, n_peers);
  }

  if (in.draw_png) fs::create_directories(in.png_dir);
  fs::path rel_dir = in.png_dir.lexically_relative(in.report_dir);
  for (const std::string& s : stages) {
    const StageRun* run = nullptr;
    for (const StageRun& r : in.runs) {
      if (r.stage == s) run = &r;
    }
    md += fmt::format("\n## {}\n\n{}.\n", s, RunLine(run));
    std::vector<const Curve*> mine;
    for (const Curve& c : curves) {
      if (c.stage == s) mine.push_back(&c);
    }
    if (mine.empty()) {
      md +=
          "\nNo run-time-against-error rows for this stage (missing: its benchmark did not "
          "write a `--tradeoff-csv` file).\n";
    }
    // One figure per error measure: every case and knob of the stage as one series.
    std::vector<std::string> errors;
    for (const Curve* c : mine) {
      if (std::find(errors.begin(), errors.end(), c->error_name) == errors.end()) {
        errors.push_back(c->error_name);
      }
    }
    for (const std::string& e : errors) {
      plot::Figure fig;
      std::set<int> threads;
      std::set<std::string> kinds, units;
      bool all_positive = true;
      for (const Curve* c : mine) {
        if (c->error_name != e) continue;
        plot::Series series{Ascii(fmt::format("{} ({})", c->case_name, c->knob)),
                            {},
                            {},
                            plot::Style::kLineMarkers};
        for (const TradeoffRow& p : c->points) {
          series.x.push_back(p.time_s);
          series.y.push_back(p.error);
          all_positive &= p.error > 0;
        }
        fig.series.push_back(std::move(series));
        threads.insert(c->threads.begin(), c->threads.end());
        kinds.insert(c->time_kind);
        units.insert(c->error_unit);
      }
      std::string kind = kinds.size() == 1 ? *kinds.begin() : "mixed";
      std::string unit = units.size() == 1 ? *units.begin() : "mixed units";
      fig.title = Ascii(fmt::format("{}: {} against run time", s, e));
      fig.x_label = Ascii(fmt::format("run time, s ({})", kind));
      fig.y_label = Ascii(fmt::format("{} [{}]", e, unit));
      fig.log_x = true;
      fig.log_y = all_positive;
      std::string name = Slug(fmt::format("{}_{}", s, e)) + ".png";
      std::string thread_text;
      for (int t : threads) thread_text += (thread_text.empty() ? "" : "/") + std::to_string(t);
      md += fmt::format("\n### {}: {} against run time\n\n", s, e);
      bool drawn = false;
      if (in.draw_png) {
        try {
          plot::WritePng(in.png_dir / name, fig);
          drawn = true;
        } catch (const Error& err) {
          md += fmt::format("(plot not drawn: {})\n\n", err.what());
        }
      }
      if (drawn || !in.draw_png)
        md += fmt::format("![{} {}]({})\n\n", s, e, (rel_dir / name).string());
      md += fmt::format("Machine: {}; threads: {}; time: {}; {}.\n\n", machine, thread_text, kind,
                        run && !run->load_before.empty()
                            ? fmt::format("load average {} → {}", run->load_before, run->load_after)
                            : std::string("load average: not recorded"));
      md += fmt::format("| case | knob | value | {} [{}] | time s | threads | repeats |\n", Cell(e),
                        Cell(unit));
      md += "| --- | --- | ---: | ---: | ---: | ---: | ---: |\n";
      for (const Curve* c : mine) {
        if (c->error_name != e) continue;
        for (const TradeoffRow& p : c->points) {
          md += fmt::format("| {} | {} | {} | {} | {} | {} | {} |\n", Cell(c->case_name),
                            Cell(c->knob), Num(p.knob_value), Num(p.error), Num(p.time_s),
                            p.threads, p.repeats);
        }
      }
    }
    // Peers: one table per scene, one column per (code, threads).
    std::vector<std::string> scenes;
    for (const PeerRow& p : in.peers) {
      if (p.stage == s && std::find(scenes.begin(), scenes.end(), p.scene) == scenes.end()) {
        scenes.push_back(p.scene);
      }
    }
    if (scenes.empty()) {
      md +=
          "\nNo peer comparison rows for this stage (its benchmark wrote no `--peers-csv` "
          "file).\n";
    }
    for (const std::string& scene : scenes) {
      std::vector<std::pair<std::string, int>> columns;
      std::vector<std::pair<std::string, std::string>> metrics;  // (metric, unit)
      std::map<std::tuple<std::string, std::string, int>, double> value;
      for (const PeerRow& p : in.peers) {
        if (p.stage != s || p.scene != scene) continue;
        std::pair<std::string, int> col{p.code, p.threads};
        if (std::find(columns.begin(), columns.end(), col) == columns.end()) {
          columns.push_back(col);
        }
        std::pair<std::string, std::string> m{p.metric, p.unit};
        if (std::find(metrics.begin(), metrics.end(), m) == metrics.end()) metrics.push_back(m);
        value[{p.metric, p.code, p.threads}] = p.value;
      }
      md += fmt::format("\n### {}: peers side by side, scene `{}`\n\nMachine: {}; {}.\n\n", s,
                        scene, machine,
                        run && !run->load_before.empty()
                            ? fmt::format("load average {} → {}", run->load_before, run->load_after)
                            : std::string("load average: not recorded"));
      md += "| metric | unit |";
      std::string rule = "| --- | --- |";
      for (const auto& [code, t] : columns) {
        md += fmt::format(" {} ({} thread{}) |", Cell(code), t, t == 1 ? "" : "s");
        rule += " ---: |";
      }
      md += "\n" + rule + "\n";
      for (const auto& [metric, unit] : metrics) {
        md += fmt::format("| {} | {} |", Cell(metric), Cell(unit));
        for (const auto& [code, t] : columns) {
          auto it = value.find({metric, code, t});
          md += it == value.end() ? " – |" : fmt::format(" {} |", Num(it->second));
        }
        md += "\n";
      }
    }
  }
  return md;
}

}  // namespace ct2dem::bench_report
