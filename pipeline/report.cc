#include "pipeline/report.h"

#include <fmt/format.h>

#include <algorithm>
#include <fstream>
#include <set>

#include "core/atomic_file.h"
#include "core/error.h"
#include "core/h5.h"
#include "core/hash.h"
#include "core/provenance.h"
#ifdef CT2DEM_HAVE_PLOT
#include "core/plot.h"
#endif

namespace ct2dem::pipeline {

namespace fs = std::filesystem;

namespace {

// A root or /summary attribute as text, whatever its type.
std::string AttributeText(const h5::Object& object, const std::string& name) {
  try {
    std::vector<double> v = object.GetArray<double>(name);
    std::string out;
    for (double x : v) out += fmt::format("{}{:.6g}", out.empty() ? "" : ", ", x);
    return v.size() == 1 ? out : "[" + out + "]";
  } catch (const Error&) {
  }
  try {
    std::string s = object.GetString(name);
    if (s.size() > 120) s = s.substr(0, 117) + "...";
    return s;
  } catch (const Error&) {
    return "?";
  }
}

std::string Relative(const fs::path& path, const fs::path& base) {
  fs::path rel = path.lexically_relative(base);
  return rel.empty() ? path.string() : rel.generic_string();
}

// PNG plots that belong to an output: inside a directory output, or next to a file output with
// a name starting with its stem ("results.h5" → "results_weibull.png").
std::vector<fs::path> PlotsOf(const Job& job) {
  std::vector<fs::path> plots;
  std::error_code ec;
  fs::path dir = HasDirectoryOutput(job) ? job.output : job.output.parent_path();
  std::string stem = HasDirectoryOutput(job) ? "" : job.output.stem().string();
  if (!fs::is_directory(dir, ec)) return plots;
  for (const auto& e : fs::directory_iterator(dir, ec)) {
    std::string name = e.path().filename().string();
    if (e.path().extension() == ".png" && name.starts_with(stem)) plots.push_back(e.path());
  }
  std::sort(plots.begin(), plots.end());
  return plots;
}

// Quantile of sorted values (linear interpolation).
double Quantile(const std::vector<double>& sorted, double q) {
  double pos = q * static_cast<double>(sorted.size() - 1);
  size_t i = static_cast<size_t>(pos);
  if (i + 1 >= sorted.size()) return sorted.back();
  return sorted[i] + (pos - static_cast<double>(i)) * (sorted[i + 1] - sorted[i]);
}

// Distributions of per-grain columns (shape descriptors, crushing strengths) as a table, and as
// a cumulative plot next to the report when ct2dem_plot is built.
void DescribeColumns(std::string& md, const h5::File& f, const Job& job, const fs::path& base) {
  static const char* kColumns[] = {"sphericity",        "elongation",   "flatness",
                                   "convexity",         "roundness",    "equivalent_diameter",
                                   "solid_fraction",    "coordination", "volume_error",
                                   "crushing_strength", "peak_force",   "largest_fragment_ratio"};
  std::vector<std::pair<std::string, std::vector<double>>> columns;
  for (const char* name : kColumns) {
    std::string path = fmt::format("grains/{}", name);
    if (!f.Exists(path)) continue;
    h5::Dataset ds = f.OpenDataset(path);
    if (ds.dims().size() != 1 || ds.size() == 0) continue;
    std::vector<double> v = ds.Read<double>();
    std::sort(v.begin(), v.end());
    columns.emplace_back(name, std::move(v));
  }
  if (columns.empty()) return;
  md += "\n| per grain | n | min | 10 % | median | 90 % | max |\n";
  md += "| --- | ---: | ---: | ---: | ---: | ---: | ---: |\n";
  for (const auto& [name, v] : columns) {
    md += fmt::format("| {} | {} | {:.4g} | {:.4g} | {:.4g} | {:.4g} | {:.4g} |\n", name, v.size(),
                      v.front(), Quantile(v, 0.1), Quantile(v, 0.5), Quantile(v, 0.9), v.back());
  }
#ifdef CT2DEM_HAVE_PLOT
  // Dimensionless descriptors share one axis [0, 1]; others are not plotted here.
  plot::Figure fig{fmt::format("{}: shape descriptors", job.name),
                   "value",
                   "fraction of grains",
                   false,
                   false,
                   {}};
  for (const auto& [name, v] : columns) {
    if (name != "sphericity" && name != "elongation" && name != "flatness" && name != "convexity" &&
        name != "roundness") {
      continue;
    }
    plot::Series series{name, {}, {}, plot::Style::kLine};
    for (size_t i = 0; i < v.size(); ++i) {
      series.x.push_back(v[i]);
      series.y.push_back(static_cast<double>(i + 1) / static_cast<double>(v.size()));
    }
    fig.series.push_back(std::move(series));
  }
  if (fig.series.empty()) return;
  fs::path png = base / fmt::format("{}_descriptors.png", job.name);
  try {
    // Drawn beside the old plot and kept only when it differs, so a run that changed nothing
    // leaves the report's plots untouched (same mtime), like the stage outputs.
    fs::path fresh = base / fmt::format(".{}_descriptors.new.png", job.name);
    plot::WritePng(fresh, fig);
    std::error_code ec;
    if (fs::exists(png, ec) && HashFile(png) == HashFile(fresh)) {
      fs::remove(fresh, ec);
    } else {
      fs::rename(fresh, png);
    }
    md += fmt::format("\n![{} descriptors]({})\n", job.name, png.filename().string());
  } catch (const Error& e) {
    md += fmt::format("\n(descriptor plot not drawn: {})\n", e.what());
  }
#else
  (void)job;
  (void)base;
#endif
}

void DescribeOutput(std::string& md, const Job& job, const fs::path& base) {
  static const std::set<std::string> kProvenance = {"schema",      "schema_version", "producer",
                                                    "options",     "inputs",         "created",
                                                    "fingerprint", "merged_from"};
  fs::path file = ProvenanceFile(job);
  std::error_code ec;
  if (!fs::exists(file, ec)) {
    md += "- output: missing\n";
    return;
  }
  md += fmt::format("- output: [{}]({})\n", Relative(job.output, base), Relative(job.output, base));
  try {
    h5::File f = h5::File::Open(file);
    ProvenanceInfo info = ReadProvenance(f);
    md += fmt::format("- schema `{}` {}, producer `{}`, created {}\n", info.schema,
                      info.version.ToString(), info.producer, info.created);
    if (f.Exists("grains/id")) {
      md += fmt::format("- grains: {}\n", f.OpenDataset("grains/id").size());
    }
    if (f.Exists("balls/radius")) {
      md += fmt::format("- balls: {}\n", f.OpenDataset("balls/radius").size());
    }
    if (f.Exists("bonds/radius")) {
      md += fmt::format("- bonds: {}\n", f.OpenDataset("bonds/radius").size());
    }
    for (const std::string& name : f.AttributeNames()) {
      if (kProvenance.count(name)) continue;
      md += fmt::format("- {}: {}\n", name, AttributeText(f, name));
    }
    DescribeColumns(md, f, job, base);
    if (f.Exists("summary")) {
      h5::Group summary = f.OpenGroup("summary");
      std::vector<std::string> names = summary.AttributeNames();
      if (!names.empty()) {
        md += "\n| summary | value |\n| --- | --- |\n";
        for (const std::string& name : names) {
          std::string text = AttributeText(summary, name);
          // A JSON summary (the DEM writes one) gets a row per member.
          Json parsed;
          bool is_object = false;
          try {
            parsed = Json::Parse(summary.GetString(name));
            is_object = parsed.is_object();
          } catch (const Error&) {
          }
          if (!is_object) {
            md += fmt::format("| {} | {} |\n", name, text);
            continue;
          }
          for (const auto& [key, value] : parsed.as_object()) {
            std::string v = value.is_number()   ? fmt::format("{:.6g}", value.as_double())
                            : value.is_string() ? value.as_string()
                                                : value.Dump();
            std::replace(v.begin(), v.end(), '|', '/');
            md += fmt::format("| {}.{} | {} |\n", name, key, v);
          }
        }
        md += "\n";
      }
    }
  } catch (const Error& e) {
    md += fmt::format("- could not read the output: {}\n", e.what());
  }
  for (const fs::path& png : PlotsOf(job)) {
    md += fmt::format("\n![{}]({})\n", png.filename().string(), Relative(png, base));
  }
}

}  // namespace

std::string RunReportMarkdown(const Pipeline& pipeline, const RunReport& report,
                              const fs::path& report_path) {
  fs::path base = report_path.parent_path();
  std::string md = "# ct2dem run report\n\n";
  md += fmt::format("Pipeline `{}`, finished {} UTC, {:.1f} s, {}.\n\n", pipeline.file.string(),
                    UtcNow(), report.seconds, report.ok ? "all jobs succeeded" : "**FAILED**");
  md += "| job | stage | result | time (s) | made in (s) | grains | why it ran |\n";
  md += "| --- | --- | --- | ---: | ---: | --- | --- |\n";
  for (const JobOutcome& o : report.jobs) {
    std::string why;
    for (const std::string& r : o.reasons) why += fmt::format("{}{}", why.empty() ? "" : "; ", r);
    if (!o.error.empty()) why += fmt::format("{}{}", why.empty() ? "" : "; ", o.error);
    std::replace(why.begin(), why.end(), '|', '/');
    md += fmt::format("| {} | {} | {} | {:.1f} | {:.1f} | {} | {} |\n", o.name, o.stage, o.action,
                      o.seconds, o.last_seconds, o.grains.empty() ? "all" : o.grains, why);
  }
  for (const JobOutcome& o : report.jobs) {
    int k = pipeline.Find(o.name);
    if (k < 0) continue;
    md += fmt::format("\n## {} ({})\n\n", o.name, o.stage);
    if (!o.log.empty())
      md += fmt::format("- log: [{}]({})\n", Relative(o.log, base), Relative(o.log, base));
    DescribeOutput(md, pipeline.jobs[k], base);
  }
  return md;
}

void WriteRunReport(const Pipeline& pipeline, const RunReport& report) {
  auto write = [](const fs::path& path, const std::string& text) {
    fs::create_directories(path.parent_path());
    AtomicFile file(path);
    {
      std::ofstream out(file.temp_path());
      out << text;
      out.flush();
      if (!out) throw IoError(fmt::format("ct2dem: cannot write {}", path.string()));
    }
    file.Commit();
  };
  write(pipeline.state_dir / "last_run.json", report.ToJson().Pretty() + "\n");
  write(pipeline.report, RunReportMarkdown(pipeline, report, pipeline.report));
}

}  // namespace ct2dem::pipeline
