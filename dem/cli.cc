#include "dem/cli.h"

#include <fmt/format.h>
#include <omp.h>

#include <exception>
#include <filesystem>
#include <sstream>

#include "core/agglomerates_schema.h"
#include "core/cli.h"
#include "core/error.h"
#include "core/log.h"
#include "core/provenance.h"
#include "core/results_schema.h"
#include "core/table.h"
#include "dem/crush.h"
#ifdef CT2DEM_DEM_HAVE_PLOT
#include "core/plot.h"
#endif

namespace ct2dem::dem {
namespace {

namespace fs = std::filesystem;

std::vector<uint32_t> ParseIdList(const std::string& text) {
  std::vector<uint32_t> ids;
  std::stringstream in(text);
  std::string item;
  while (std::getline(in, item, ',')) {
    if (item.empty()) continue;
    try {
      size_t used = 0;
      const unsigned long v = std::stoul(item, &used);
      if (used != item.size() || v > UINT32_MAX) throw std::invalid_argument(item);
      ids.push_back(static_cast<uint32_t>(v));
    } catch (const std::exception&) {
      throw InvalidArgument(fmt::format("dem: --grains {}: '{}' is not a grain id", text, item));
    }
  }
  if (ids.empty()) throw InvalidArgument(fmt::format("dem: --grains '{}': no grain ids", text));
  return ids;
}

void WriteRun(h5::Group& run, const CrushResult& r) {
  WriteSeries(run, r.series);
  for (const BallSnapshot& s : r.snapshots) WriteSnapshot(run, s);
  WriteFragments(run, r.fragments);
  WriteSummary(run, r.Summary());
}

void WriteGrainTable(h5::Group& root, const std::vector<CrushResult>& results) {
  h5::Group g = root.RequireGroup("grains");
  auto col = [&](auto get) {
    using T = decltype(get(results[0]));
    std::vector<T> v;
    for (const CrushResult& r : results) v.push_back(get(r));
    return v;
  };
  table::Write(g, "id", col([](const CrushResult& r) { return r.grain_id; }));
  table::Write(g, "control_of", col([](const CrushResult& r) { return r.control_of; }));
  table::Write(g, "balls",
               col([](const CrushResult& r) { return static_cast<uint64_t>(r.balls); }));
  table::Write(g, "bonds",
               col([](const CrushResult& r) { return static_cast<uint64_t>(r.bonds); }));
  table::Write(g, "equivalent_diameter",
               col([](const CrushResult& r) { return r.equivalent_diameter; }));
  table::Write(g, "initial_gap", col([](const CrushResult& r) { return r.initial_gap; }));
  table::Write(g, "crushed",
               col([](const CrushResult& r) { return static_cast<uint8_t>(r.crushed); }));
  table::Write(g, "peak_force", col([](const CrushResult& r) { return r.peak_force; }));
  table::Write(g, "crushing_force", col([](const CrushResult& r) { return r.crushing_force; }));
  table::Write(g, "crushing_strength",
               col([](const CrushResult& r) { return r.crushing_strength; }));
  table::Write(g, "first_break_step", col([](const CrushResult& r) { return r.first_break_step; }));
  table::Write(g, "broken_tension", col([](const CrushResult& r) { return r.broken_tension; }));
  table::Write(g, "broken_shear", col([](const CrushResult& r) { return r.broken_shear; }));
  table::Write(g, "fragments", col([](const CrushResult& r) {
                 return static_cast<uint64_t>(r.fragments.volume.size());
               }));
  table::Write(g, "largest_fragment_ratio",
               col([](const CrushResult& r) { return r.largest_fragment_ratio; }));
  // Pattern as a code: 0 intact, 1 chipping, 2 splitting, 3 fragmentation.
  table::Write(g, "pattern", col([](const CrushResult& r) {
                 return static_cast<uint8_t>(r.pattern == "chipping"        ? 1
                                             : r.pattern == "splitting"     ? 2
                                             : r.pattern == "fragmentation" ? 3
                                                                            : 0);
               }));
  g.OpenDataset("pattern").SetAttribute("codes",
                                        "0 intact, 1 chipping, 2 splitting, 3 fragmentation");
}

void WritePlots(const fs::path& out, const std::vector<CrushResult>& results, const Json& batch) {
#ifdef CT2DEM_DEM_HAVE_PLOT
  const fs::path stem = out.parent_path() / out.stem();
  plot::Figure fd;
  fd.title = "Platen force against displacement";
  fd.x_label = "displacement (mm)";
  fd.y_label = "force (N)";
  for (size_t k = 0; k < results.size() && k < 12; ++k) {
    plot::Series s;
    s.label = "grain " + results[k].label;
    for (double d : results[k].series.column("displacement")) s.x.push_back(d * 1e3);
    s.y = results[k].series.column("force");
    fd.series.push_back(std::move(s));
  }
  try {
    plot::WritePng(stem.string() + "_force.png", fd);
  } catch (const InvalidArgument& e) {
    LogWarning("force plot skipped: {}", e.what());
  }
  std::vector<double> strength;
  for (const CrushResult& r : results) {
    if (r.crushed && r.control_of == 0) strength.push_back(r.crushing_strength);
  }
  const Json* w = batch.Find("real") ? batch.Find("real")->Find("weibull") : nullptr;
  if (strength.size() >= 3 && w && w->Find("m")) {
    std::sort(strength.begin(), strength.end());
    plot::Figure fw;
    fw.title = "Weibull plot of crushing strength";
    fw.x_label = "ln(sigma_f / MPa)";
    fw.y_label = "ln(-ln Ps)";
    plot::Series pts, fit;
    pts.label = "grains (median ranks)";
    pts.style = plot::Style::kMarkers;
    const double n = static_cast<double>(strength.size());
    for (size_t i = 0; i < strength.size(); ++i) {
      const double pf = (static_cast<double>(i + 1) - 0.3) / (n + 0.4);
      pts.x.push_back(std::log(strength[i] / 1e6));
      pts.y.push_back(std::log(-std::log(1 - pf)));
    }
    const double m = w->Find("m")->as_double(), s0 = w->Find("sigma0")->as_double();
    fit.label = fmt::format("fit m = {:.2f}, sigma0 = {:.3g} MPa", m, s0 / 1e6);
    for (double x : {pts.x.front(), pts.x.back()}) {
      fit.x.push_back(x);
      fit.y.push_back(m * (x - std::log(s0 / 1e6)));
    }
    fw.series = {pts, fit};
    plot::WritePng(stem.string() + "_weibull.png", fw);
  }
#else
  (void)out;
  (void)results;
  (void)batch;
#endif
}

int Crush(const CommonOptions& common, const std::string& input, const std::string& scene_path,
          const std::string& output, int64_t grain, const std::string& grains, bool all,
          bool with_controls, bool allow_supercritical) {
  if (output.empty()) throw InvalidArgument("dem: crush needs -o results.h5");
  if (scene_path.empty()) throw InvalidArgument("dem: crush needs --scene scene.toml");
  const int selectors = (grain >= 0) + !grains.empty() + all;
  if (selectors > 1) throw InvalidArgument("dem: give only one of --grain, --grains, --all");
  // Missing inputs are bad usage (exit 2), found before any work.
  RequireInputFile("input", input);
  RequireInputFile("--scene", scene_path);
  CrushScene scene = LoadCrushScene(scene_path);
  if (allow_supercritical) scene.engine.allow_supercritical = true;

  std::vector<uint32_t> ids;
  if (grain >= 0) ids = {static_cast<uint32_t>(grain)};
  if (!grains.empty()) ids = ParseIdList(grains);
  h5::File in = OpenAgglomeratesFile(input);
  std::vector<Agglomerate> aggs = ReadAgglomerates(in, ids, with_controls);
  in.Close();
  if (selectors == 0) {
    size_t real = 0;
    for (const Agglomerate& a : aggs) real += a.control_of == 0;
    if (real != 1) {
      throw InvalidArgument(fmt::format(
          "dem: {} holds {} agglomerates: choose --grain ID, --grains L or --all", input, real));
    }
  }
  if (!with_controls) {
    std::erase_if(aggs, [](const Agglomerate& a) { return a.control_of != 0; });
  }
  if (aggs.empty()) throw InvalidArgument(fmt::format("dem: {}: no agglomerates to crush", input));
  for (const Agglomerate& a : aggs) {
    if (a.radii.empty()) {
      throw InvalidArgument(fmt::format("dem: {}: grain {} has no balls", input, a.id));
    }
  }

  const fs::path out(output);
  std::string vtk_dir;
  bool vtk_dir_made = false;  // by this run: removed again if the run fails (no partial output)
  if (scene.vtk) {
    vtk_dir = (out.parent_path() / (out.stem().string() + "_vtk")).string();
    vtk_dir_made = fs::create_directories(vtk_dir);
  }
  std::vector<CrushResult> results(aggs.size());
  std::vector<std::exception_ptr> errors(aggs.size());
  LogInfo("crushing {} agglomerate(s)", aggs.size());
  Progress progress(common.progress_mode());
  progress.Start("crush", aggs.size());
  // One agglomerate per thread; the engine inside runs on one thread (nested regions are
  // inactive), and its results do not depend on the thread count anyway.
  const bool batch = aggs.size() > 1;
#pragma omp parallel for schedule(dynamic, 1) if (batch)
  for (size_t k = 0; k < aggs.size(); ++k) {
    try {
      const Agglomerate& a = aggs[k];
      const uint64_t seed = common.seed * 1000003ULL + a.id * 2ULL + (a.control_of != 0);
      const std::string label =
          a.control_of != 0 ? fmt::format("{}_control", a.id) : fmt::format("{}", a.id);
      const std::string prefix =
          vtk_dir.empty() ? "" : (fs::path(vtk_dir) / ("grain_" + label)).string();
      results[k] = RunCrush(a, scene, seed, prefix);
      LogInfo("grain {}: {} balls, peak {:.4g} N, strength {:.4g} MPa, {} bonds broken, {}", label,
              results[k].balls, results[k].peak_force, results[k].crushing_strength / 1e6,
              results[k].broken_tension + results[k].broken_shear, results[k].pattern);
    } catch (...) {
      errors[k] = std::current_exception();
    }
    progress.Advance();
  }
  progress.End();
  for (const auto& e : errors) {
    if (!e) continue;
    std::error_code ignored;
    if (vtk_dir_made) fs::remove_all(vtk_dir, ignored);
    std::rethrow_exception(e);
  }

  const Json batch_summary = SummarizeBatch(results);
  h5::File file = h5::File::Create(out);
  Provenance prov;
  prov.schema = std::string(kResultsSchema);
  prov.version = kResultsVersion;
  prov.tool = "ct2dem-dem";
  Json options = Json::MakeObject();
  options["command"] = "crush";
  options["scene"] = scene.ToJson();
  options["common"] = common.ToJson();
  options["grains"] = std::vector<uint32_t>(ids);
  options["with_controls"] = with_controls;
  prov.options = options;
  prov.inputs.push_back(DescribeInput(input));
  prov.inputs.push_back(DescribeInput(scene_path));
  prov.fingerprint = common.fingerprint;
  WriteProvenance(file, prov);
  if (results.size() == 1) {
    WriteRun(file, results[0]);
  } else {
    for (const CrushResult& r : results) {
      h5::Group run = file.RequireGroup("runs/" + r.label);
      WriteRun(run, r);
    }
  }
  WriteGrainTable(file, results);
  Json summary = batch_summary;
  if (results.size() == 1) {
    const Json one = results[0].Summary();
    for (const auto& [k, v] : one.as_object()) summary[k] = v;
  }
  summary["density_scale"] = scene.engine.density_scale;
  WriteSummary(file, summary);
  file.Commit();
  if (scene.plots) WritePlots(out, results, batch_summary);

  std::string text;
  for (const CrushResult& r : results) {
    text += fmt::format(
        "grain {}: d = {:.4g} mm, peak force {:.4g} N, crushing strength {:.4g} MPa "
        "({}), {} fragments, largest {:.2f}, {}\n",
        r.label, r.initial_gap * 1e3, r.peak_force, r.crushing_strength / 1e6,
        r.crushed ? "crushed" : "not crushed", r.fragments.volume.size(), r.largest_fragment_ratio,
        r.pattern);
  }
  if (const Json* w = batch_summary.Find("real")->Find("weibull"); w && w->Find("m")) {
    text += fmt::format("Weibull: m = {:.3g}, sigma0 = {:.4g} MPa, R² = {:.3f} (n = {})\n",
                        w->Find("m")->as_double(), w->Find("sigma0")->as_double() / 1e6,
                        w->Find("r2")->as_double(), w->Find("n")->as_int());
  }
  Json j = summary;
  j["output"] = output;
  PrintSummary(common, j, text);
  for (const CrushResult& r : results) {
    if (r.numerical_failure) {
      throw NumericalError(
          fmt::format("{} (last good state written to {})", r.failure_message, output));
    }
  }
  return 0;
}

}  // namespace

int RunDem(int argc, char** argv) {
  CLI::App app{
      "ct2dem-dem: bonded-particle DEM: single-particle crushing (crush) and, later, "
      "oedometer compression"};
  CommonOptions common;
  AddCommonOptions(app, common, "ct2dem-dem");
  app.require_subcommand(1);
  std::string input, scene, output, grains;
  int64_t grain = -1;
  bool all = false, with_controls = false, allow_supercritical = false;
  CLI::App* crush = app.add_subcommand("crush", "Crush agglomerates between two platens");
  crush->fallthrough();
  crush->add_option("input", input, "agglomerates.h5")->required();
  crush->add_option("--scene", scene, "Scene file (TOML), see samples/crush_scene.toml")
      ->required();
  crush->add_option("-o,--output", output, "Output results.h5")->required();
  crush->add_option("--grain", grain, "Grain id to crush")->check(CLI::NonNegativeNumber);
  crush->add_option("--grains", grains, "Comma-separated grain ids to crush (in parallel)");
  crush->add_flag("--all", all, "Crush every real-shape agglomerate (in parallel)");
  crush->add_flag("--with-controls", with_controls,
                  "Also crush each grain's spherical control agglomerate and compare");
  crush->add_flag("--allow-supercritical", allow_supercritical,
                  "Accept a time.step above the critical step");
  CLI::App* oed = app.add_subcommand("oedometer", "One-dimensional compression (not yet here)");
  oed->allow_extras();
  ParseCommandLine(app, argc, argv, common);
  if (oed->parsed()) {
    throw InvalidArgument(
        "dem: oedometer is not implemented in ct2dem-dem yet (see the oedometer issue)");
  }
  return Crush(common, input, scene, output, grain, grains, all, with_controls,
               allow_supercritical);
}

}  // namespace ct2dem::dem
