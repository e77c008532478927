#include "dem/oedometer/cli.h"

#include <fmt/format.h>

#include <cmath>
#include <set>
#include <sstream>

#include "core/error.h"
#include "core/log.h"
#include "core/plot.h"
#include "core/progress.h"
#include "core/provenance.h"
#include "core/results_schema.h"
#include "core/table.h"
#include "core/vtk_io.h"

namespace ct2dem::oedometer {
namespace fs = std::filesystem;

namespace {

SeriesTable MakeSeries(const std::vector<OutputRow>& rows) {
  struct Col {
    const char* name;
    const char* unit;
    double (*get)(const OutputRow&);
  };
  static const Col kCols[] = {
      {"phase", "0 settled, 1 loading, 2 unloading, 3 servo level",
       [](const OutputRow& r) { return static_cast<double>(r.phase); }},
      {"step", "", [](const OutputRow& r) { return static_cast<double>(r.step); }},
      {"time", "s", [](const OutputRow& r) { return r.time; }},
      {"gap", "m", [](const OutputRow& r) { return r.gap; }},
      {"strain", "", [](const OutputRow& r) { return r.strain; }},
      {"stress_top", "Pa", [](const OutputRow& r) { return r.stress_top; }},
      {"stress_bottom", "Pa", [](const OutputRow& r) { return r.stress_bottom; }},
      {"stress_lateral", "Pa", [](const OutputRow& r) { return r.stress_lateral; }},
      {"k0", "", [](const OutputRow& r) { return r.k0; }},
      {"void_ratio", "", [](const OutputRow& r) { return r.void_ratio; }},
      {"void_ratio_surface", "", [](const OutputRow& r) { return r.void_ratio_surface; }},
      {"void_ratio_balls", "", [](const OutputRow& r) { return r.void_ratio_balls; }},
      {"broken_tension", "",
       [](const OutputRow& r) { return static_cast<double>(r.broken_tension); }},
      {"broken_shear", "", [](const OutputRow& r) { return static_cast<double>(r.broken_shear); }},
      {"bonds_intact", "", [](const OutputRow& r) { return static_cast<double>(r.bonds_intact); }},
      {"coordination_ball", "", [](const OutputRow& r) { return r.coordination_ball; }},
      {"coordination_grain", "", [](const OutputRow& r) { return r.coordination_grain; }},
      {"fragments", "", [](const OutputRow& r) { return static_cast<double>(r.fragments); }},
      {"single_ball_fraction", "", [](const OutputRow& r) { return r.single_ball_fraction; }},
      {"breakage_hardin", "", [](const OutputRow& r) { return r.breakage_hardin; }},
      {"breakage_einav", "", [](const OutputRow& r) { return r.breakage_einav; }},
      {"unbalanced_ratio", "", [](const OutputRow& r) { return r.unbalanced_ratio; }},
      {"work_boundary", "J", [](const OutputRow& r) { return r.work_boundary; }},
      {"work_gravity", "J", [](const OutputRow& r) { return r.work_gravity; }},
      {"kinetic_energy", "J", [](const OutputRow& r) { return r.kinetic; }},
      {"contact_strain_energy", "J", [](const OutputRow& r) { return r.contact_strain; }},
      {"bond_strain_energy", "J", [](const OutputRow& r) { return r.bond_strain; }},
      {"friction_dissipation", "J", [](const OutputRow& r) { return r.friction; }},
      {"viscous_dissipation", "J", [](const OutputRow& r) { return r.viscous; }},
      {"local_damping_dissipation", "J", [](const OutputRow& r) { return r.local_damping; }},
      {"bond_failure_energy", "J", [](const OutputRow& r) { return r.bond_released; }},
      {"energy_balance_error", "", [](const OutputRow& r) { return r.balance_error; }},
  };
  SeriesTable t;
  for (const Col& c : kCols) t.AddColumn(c.name, c.unit);
  for (const OutputRow& r : rows) {
    std::vector<double> v;
    for (const Col& c : kCols) v.push_back(c.get(r));
    t.AddRow(v);
  }
  return t;
}

}  // namespace

std::vector<Agglomerate> SelectGrains(const std::vector<Agglomerate>& library,
                                      const std::string& list, const std::string& input) {
  std::set<uint32_t> ids;
  std::stringstream ss(list);
  std::string item;
  while (std::getline(ss, item, ',')) {
    size_t used = 0;
    unsigned long v = 0;
    try {
      v = std::stoul(item, &used);
    } catch (const std::exception&) {
      used = 0;
    }
    if (item.empty() || used != item.size() || v > UINT32_MAX) {
      throw InvalidArgument(
          fmt::format("oedometer: --grains {}: '{}' is not a grain id", list, item));
    }
    ids.insert(static_cast<uint32_t>(v));
  }
  if (ids.empty()) throw InvalidArgument(fmt::format("oedometer: --grains '{}': no ids", list));
  std::vector<Agglomerate> out;
  std::set<uint32_t> found;
  for (const Agglomerate& a : library) {
    const uint32_t grain = a.control_of != 0 ? a.control_of : a.id;
    if (ids.count(grain)) {
      out.push_back(a);
      if (a.control_of == 0) found.insert(a.id);
    }
  }
  // The pipeline driver passes the ids it asked the upstream stages for; the shape stage may have
  // dropped some of them (bad or border grains), so a missing id is reported, not an error.
  if (found.empty()) {
    throw InvalidArgument(
        fmt::format("oedometer: --grains {}: none of these grains is in {}", list, input));
  }
  if (found.size() < ids.size()) {
    LogInfo("oedometer: --grains: {} of the {} ids are in {}; using those", found.size(),
            ids.size(), input);
  }
  return out;
}

void WriteResults(const fs::path& path, const OedometerResult& r, const SceneOptions& options,
                  const CommonOptions& common, const fs::path& input) {
  h5::File f = h5::File::Create(path);
  Json opts = options.ToJson();
  opts["common"] = common.ToJson();
  WriteProvenance(f, {std::string(kResultsSchema),
                      kResultsVersion,
                      "ct2dem-dem oedometer",
                      opts,
                      {DescribeInput(input)},
                      common.fingerprint});
  WriteSeries(f, MakeSeries(r.rows));

  h5::Group gr = f.RequireGroup("gradings");
  for (size_t k = 0; k < r.gradings.size(); ++k) {
    const KeptGrading& kg = r.gradings[k];
    h5::Group g = gr.RequireGroup(fmt::format("{}", k));
    table::Write(g, "size", kg.grading.size);
    table::Write(g, "passing", kg.grading.passing);
    g.SetAttribute("stress", kg.stress);
    g.SetAttribute("step", kg.step);
    // The state of the balls when the grading was taken (the final state is written below).
    if (!kg.positions.empty() && k + 1 < r.gradings.size()) {
      BallSnapshot s;
      s.step = kg.step;
      s.time = kg.time;
      s.position = kg.positions;
      s.velocity.assign(kg.positions.size(), {0, 0, 0});
      s.radius = r.sample.radii;
      s.fragment = kg.fragment;
      s.bond_pairs = r.sample.bonds;
      s.bond_state = kg.bond_state;
      if (!f.Exists(fmt::format("snapshots/{}", s.step))) WriteSnapshot(f, s);
    }
  }
  h5::Group sg = f.RequireGroup("sample");
  sg.SetAttribute("cylinder_radius", r.sample.cylinder_radius);
  sg.SetAttribute("placement_height", r.sample.height);
  sg.SetAttribute("surface_volume", r.sample.SurfaceVolume());
  sg.SetAttribute("ball_volume", r.sample.BallVolume());
  h5::Group grains = sg.RequireGroup("grains");
  auto col = [&](auto get) {
    using T = decltype(get(r.sample.grains[0]));
    std::vector<T> v;
    for (const PlacedGrain& g : r.sample.grains) v.push_back(get(g));
    return v;
  };
  if (!r.sample.grains.empty()) {
    table::Write(grains, "source_id", col([](const PlacedGrain& g) { return g.source_id; }));
    table::Write(grains, "control",
                 col([](const PlacedGrain& g) { return static_cast<uint8_t>(g.control); }));
    table::Write(grains, "scale", col([](const PlacedGrain& g) { return g.scale; }));
    table::Write(grains, "origin", col([](const PlacedGrain& g) { return g.origin; }));
    table::Write(grains, "rotation", col([](const PlacedGrain& g) { return g.rotation; }));
    table::Write(grains, "ball_offset",
                 col([](const PlacedGrain& g) { return static_cast<uint64_t>(g.ball_begin); }));
    table::Write(grains, "surface_volume",
                 col([](const PlacedGrain& g) { return g.surface_volume; }));
    table::Write(grains, "ball_volume", col([](const PlacedGrain& g) { return g.ball_volume; }));
    table::Write(grains, "equivalent_diameter",
                 col([](const PlacedGrain& g) { return g.equivalent_diameter; }));
  }
  if (!r.positions.empty()) {
    BallSnapshot s;
    s.step = r.rows.empty() ? 0 : r.rows.back().step;
    s.time = r.rows.empty() ? 0 : r.rows.back().time;
    for (const auto& p : r.positions) s.position.push_back({p.x, p.y, p.z});
    s.velocity.assign(r.positions.size(), {0, 0, 0});
    s.radius = r.radii;
    s.fragment = r.fragment_of_ball;
    s.bond_pairs = r.sample.bonds;
    if (!r.gradings.empty() && r.gradings.back().bond_state.size() == r.sample.bonds.size()) {
      s.bond_state = r.gradings.back().bond_state;
    }
    if (!f.Exists(fmt::format("snapshots/{}", s.step))) WriteSnapshot(f, s);
    FragmentTable ft;
    ft.ball_fragment = r.fragment_of_ball;
    ft.balls.assign(r.fragment_volume.size(), 0);
    for (uint32_t fr : r.fragment_of_ball) ++ft.balls[fr];
    ft.volume = r.fragment_volume;
    ft.equivalent_diameter = r.fragment_diameter;
    WriteFragments(f, ft);
  }
  WriteSummary(f, r.summary);
  f.Commit();
}

void WriteVtk(const fs::path& path, const OedometerResult& r) {
  const fs::path dir = path.parent_path();
  const std::string stem = path.stem().string();
  std::vector<std::pair<double, std::string>> entries;
  for (size_t k = 0; k < r.gradings.size(); ++k) {
    const KeptGrading& kg = r.gradings[k];
    if (kg.positions.size() != r.sample.radii.size()) continue;
    std::vector<vtkio::Field> balls(2);
    balls[0].name = "fragment";
    balls[1].name = "grain";
    for (size_t b = 0; b < kg.positions.size(); ++b) {
      balls[0].values.push_back(b < kg.fragment.size() ? kg.fragment[b] : 0);
      balls[1].values.push_back(r.sample.ball_grain[b]);
    }
    vtkio::Field state{"bond_state", 1, {}};
    for (size_t p = 0; p < r.sample.bonds.size(); ++p) {
      state.values.push_back(p < kg.bond_state.size() ? kg.bond_state[p] : 0);
    }
    const std::string name = fmt::format("{}_{:03d}.vtu", stem, k);
    vtkio::WriteBalls(dir / name, kg.positions, r.sample.radii, balls, r.sample.bonds, {state});
    entries.emplace_back(kg.stress, name);
  }
  if (!entries.empty()) vtkio::WritePvd(dir / (stem + ".pvd"), entries);
}

void WritePlots(const fs::path& path, const OedometerResult& r) {
  const std::string stem = (path.parent_path() / path.stem()).string();
  auto write = [](const std::string& file, const plot::Figure& fig) {
    try {
      plot::WritePng(file, fig);
    } catch (const InvalidArgument& e) {
      LogWarning("oedometer: plot {} skipped: {}", file, e.what());
    }
  };
  plot::Figure fe{
      "Oedometer compression", "vertical stress (MPa)", "void ratio e", true, false, {}};
  plot::Series load{"loading", {}, {}, plot::Style::kLineMarkers};
  plot::Series unload{"unloading", {}, {}, plot::Style::kLineMarkers};
  plot::Series br_h{"Hardin Br", {}, {}, plot::Style::kLineMarkers};
  plot::Series br_e{"Einav Br", {}, {}, plot::Style::kLineMarkers};
  for (const OutputRow& row : r.rows) {
    if (!(row.stress_top > 0)) continue;
    plot::Series& s = row.phase == 2 ? unload : load;
    s.x.push_back(row.stress_top / 1e6);
    s.y.push_back(row.void_ratio);
    br_h.x.push_back(row.stress_top / 1e6);
    br_h.y.push_back(row.breakage_hardin);
    br_e.x.push_back(row.stress_top / 1e6);
    br_e.y.push_back(row.breakage_einav);
  }
  fe.series.push_back(load);
  if (!unload.x.empty()) fe.series.push_back(unload);
  write(stem + "_e_log_sigma.png", fe);
  plot::Figure fb{"Relative breakage", "vertical stress (MPa)", "Br", true, false, {br_h, br_e}};
  write(stem + "_breakage.png", fb);
  plot::Figure fg{"Grading", "size (mm)", "fraction passing", true, false, {}};
  for (const KeptGrading& k : r.gradings) {
    plot::Series s{fmt::format("{:.3g} MPa", k.stress / 1e6), {}, {}, plot::Style::kLine};
    for (size_t i = 0; i < k.grading.size.size(); ++i) {
      s.x.push_back(k.grading.size[i] * 1e3);
      s.y.push_back(k.grading.passing[i]);
    }
    fg.series.push_back(std::move(s));
  }
  write(stem + "_grading.png", fg);
}

int RunOedometer(int argc, char** argv) {
  CLI::App app{"ct2dem-dem oedometer: one-dimensional compression of crushable agglomerates"};
  CommonOptions common;
  AddCommonOptions(app, common, "ct2dem-dem");
  std::string input, scene_path, output, grains;
  bool allow_supercritical = false;
  app.add_option("input", input, "agglomerates.h5")->required();
  app.add_option("--scene", scene_path,
                 "Scene file (TOML), see samples/oedometer_scene.toml; defaults when omitted");
  app.add_option("-o,--output", output, "Output results.h5")->required();
  app.add_option("--grains", grains,
                 "Comma-separated grain ids: use only these agglomerates of the input (and their "
                 "controls); the scene's sample.pick then chooses among them");
  app.add_flag("--allow-supercritical", allow_supercritical,
               "Accept a time.step above the critical step");
  ParseCommandLine(app, argc, argv, common);
  RequireInputFile("input", input);
  if (!scene_path.empty()) RequireInputFile("--scene", scene_path);

  SceneOptions options = scene_path.empty() ? SceneOptions{} : ReadScene(scene_path);
  if (allow_supercritical) options.engine.allow_supercritical = true;
  options.Validate();
  std::vector<Agglomerate> library = ReadLibrary(input);
  if (!grains.empty()) library = SelectGrains(library, grains, input);

  // Two tasks: settling, measured by the unbalanced force ratio falling (in decades) from its
  // first value to deposition.equilibrium_ratio, then compression, by log stress from the first
  // loaded row up to the target.
  // Both measures go up and down on the way (a grain tips over, the platen stress drops as grains
  // crush), so each bar shows the furthest point reached: it never runs backwards and its ETA
  // stays meaningful.
  Progress progress(common.progress_mode());
  progress.Start("oedometer settling", 0);
  const double target = options.target_stress;
  double first_ratio = 0, furthest = 0, stress_from = 0;
  bool compressing = false;
  OedometerResult result = RunOedometerScene(
      library, options, common.seed,
      [&](const OutputRow& row) {
        if (!compressing) {
          progress.Start("oedometer compression", 0);
          compressing = true;
          furthest = 0;
        }
        // Decades of stress from the first loaded row (at least target/1e4) to the target: the
        // platen's first contact is already several decades above 1 Pa.
        if (stress_from == 0 && row.stress_top > 0)
          stress_from = std::max(row.stress_top, target * 1e-4);
        const double f =
            stress_from > 0 && target > stress_from
                ? std::clamp(std::log(std::max(row.stress_top, stress_from) / stress_from) /
                                 std::log(target / stress_from),
                             0.0, 1.0)
                : 0.0;
        furthest = std::max(furthest, f);
        return progress.Update(furthest);
      },
      [&](int64_t /*step*/, double ratio) {
        if (!std::isfinite(ratio)) return progress.Update(furthest);
        if (first_ratio == 0) first_ratio = std::max(ratio, options.equilibrium_ratio * 10);
        const double f = std::log(first_ratio / std::max(ratio, options.equilibrium_ratio)) /
                         std::log(first_ratio / options.equilibrium_ratio);
        furthest = std::max(furthest, std::clamp(f, 0.0, 1.0));
        return progress.Update(furthest);
      });
  progress.End();

  const fs::path out(output);
  if (result.failed) {
    const fs::path failed = out.parent_path() / (out.stem().string() + ".failed.h5");
    try {
      WriteResults(failed, result, options, common, input);
      LogError("oedometer: the state reached is in {}", failed.string());
    } catch (const Error& e) {
      LogError("oedometer: could not write the state reached: {}", e.what());
    }
    if (result.failure_exit == 2) throw InvalidArgument(result.failure);
    throw NumericalError(result.failure);
  }
  WriteResults(out, result, options, common, input);
  if (options.plots) WritePlots(out, result);
  if (options.vtk) WriteVtk(out, result);

  const Json& s = result.summary;
  auto num = [&](const char* key) {
    const Json* v = s.Find(key);
    return v && v->is_number() ? v->as_double() : std::nan("");
  };
  PrintSummary(
      common, s,
      fmt::format("oedometer: {} grains, {} balls; e {:.4f} -> {:.4f} at {:.4g} MPa; yield "
                  "{:.4g} MPa (max curvature), {:.4g} MPa (Casagrande); Cc {:.4g}; Br "
                  "Hardin {:.4f}, Einav {:.4f}; energy balance error {:.3g}\n",
                  num("grains"), num("balls"), num("initial_void_ratio"), num("final_void_ratio"),
                  num("peak_stress") / 1e6, num("yield_stress_max_curvature") / 1e6,
                  num("yield_stress_casagrande") / 1e6, num("compression_index"),
                  num("breakage_hardin"), num("breakage_einav"), num("max_energy_balance_error")));
  return 0;
}

}  // namespace ct2dem::oedometer
