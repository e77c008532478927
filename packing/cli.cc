#include "core/cli.h"

#include <fmt/format.h>
#include <omp.h>

#include <Eigen/Eigenvalues>
#include <algorithm>
#include <cctype>
#include <charconv>
#include <chrono>
#include <exception>
#include <filesystem>
#include <set>
#include <string>
#include <vector>

#include "core/agglomerates_schema.h"
#include "core/error.h"
#include "core/h5.h"
#include "core/log.h"
#include "core/mesh_io.h"
#include "core/progress.h"
#include "core/provenance.h"
#include "core/shapes_schema.h"
#include "core/vtk_io.h"
#include "packing/internal/mesh_query.h"
#include "packing/packing.h"

namespace ct2dem {
namespace {

namespace fs = std::filesystem;
using packing::GrainInput;
using packing::PackingOptions;

int64_t ParseInt(std::string_view s, std::string_view option, std::string_view whole) {
  int64_t v = 0;
  auto [p, ec] = std::from_chars(s.data(), s.data() + s.size(), v);
  if (ec != std::errc() || p != s.data() + s.size() || v < 0) {
    throw InvalidArgument(
        fmt::format("packing: {} '{}': '{}' is not a non-negative integer", option, whole, s));
  }
  return v;
}

// "3,17,40-45" → sorted unique ids.
std::vector<uint32_t> ParseGrainList(const std::string& text) {
  std::set<uint32_t> ids;
  size_t start = 0;
  while (start <= text.size()) {
    size_t end = text.find(',', start);
    if (end == std::string::npos) end = text.size();
    std::string_view item(text.data() + start, end - start);
    if (item.empty())
      throw InvalidArgument(fmt::format("packing: --grains '{}': empty item", text));
    const size_t dash = item.find('-');
    int64_t a = 0, b = 0;
    if (dash == std::string_view::npos) {
      a = b = ParseInt(item, "--grains", text);
    } else {
      a = ParseInt(item.substr(0, dash), "--grains", text);
      b = ParseInt(item.substr(dash + 1), "--grains", text);
    }
    if (a > b || b > UINT32_MAX) {
      throw InvalidArgument(fmt::format("packing: --grains '{}': bad range '{}'", text, item));
    }
    if (b - a > 10'000'000) {
      throw InvalidArgument(fmt::format("packing: --grains '{}': range '{}' too long", text, item));
    }
    for (int64_t v = a; v <= b; ++v) ids.insert(static_cast<uint32_t>(v));
    start = end + 1;
  }
  return {ids.begin(), ids.end()};
}

// Moves a mesh read from a file into its principal frame (centroid at the origin, longest axis
// along x), as the grain frame of shapes.h5. Volume moments of the signed tetrahedra from the
// origin: ∫ x xᵀ dV = V/20 (Σ v vᵀ + (Σ v)(Σ v)ᵀ) for a tetrahedron with one vertex at 0.
GrainInput GrainFromFile(const fs::path& path) {
  GrainInput g;
  g.id = 1;
  g.name = path.filename().string();
  g.mesh = ReadMeshFile(path, "packing");
  const packing::internal::MeshMeasures m = packing::internal::CheckMesh(g.mesh, g.name);
  Eigen::Vector3d first = Eigen::Vector3d::Zero();
  Eigen::Matrix3d second = Eigen::Matrix3d::Zero();
  double volume = 0;
  for (const auto& f : g.mesh.faces) {
    const Eigen::Vector3d a(g.mesh.vertices[static_cast<size_t>(f[0])].data());
    const Eigen::Vector3d b(g.mesh.vertices[static_cast<size_t>(f[1])].data());
    const Eigen::Vector3d c(g.mesh.vertices[static_cast<size_t>(f[2])].data());
    const double v = a.dot(b.cross(c)) / 6;
    volume += v;
    first += v * (a + b + c) / 4;
    const Eigen::Vector3d s = a + b + c;
    second +=
        v / 20 * (a * a.transpose() + b * b.transpose() + c * c.transpose() + s * s.transpose());
  }
  const Eigen::Vector3d centroid = first / volume;
  const Eigen::Matrix3d cov = second / volume - centroid * centroid.transpose();
  Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> es(cov);
  Eigen::Matrix3d rot;
  rot.col(0) = es.eigenvectors().col(2);
  rot.col(1) = es.eigenvectors().col(1);
  rot.col(2) = rot.col(0).cross(rot.col(1));
  for (auto& v : g.mesh.vertices) {
    const Eigen::Vector3d p = rot.transpose() * (Eigen::Vector3d(v.data()) - centroid);
    v = {p.x(), p.y(), p.z()};
  }
  g.centroid = {centroid.x(), centroid.y(), centroid.z()};
  for (int r = 0; r < 3; ++r) {
    for (int c = 0; c < 3; ++c) g.rotation[static_cast<size_t>(3 * r + c)] = rot(r, c);
  }
  g.volume = m.volume;
  return g;
}

// Re-throws `e` with "packing: " in front of its message, keeping its type (exit code).
[[noreturn]] void Rethrow(const Error& e) {
  const std::string msg = std::string(e.what()).starts_with("packing:")
                              ? std::string(e.what())
                              : "packing: " + std::string(e.what());
  if (dynamic_cast<const InvalidArgument*>(&e)) throw InvalidArgument(msg);
  if (dynamic_cast<const SchemaError*>(&e)) throw SchemaError(msg);
  if (dynamic_cast<const IoError*>(&e)) throw IoError(msg);
  if (dynamic_cast<const Cancelled*>(&e)) throw Cancelled(msg);
  throw Error(msg);
}

std::vector<GrainInput> LoadGrains(const fs::path& input, const std::vector<uint32_t>& ids,
                                   std::vector<InputRef>& inputs) {
  std::vector<GrainInput> grains;
  std::string ext = input.extension().string();
  std::transform(ext.begin(), ext.end(), ext.begin(),
                 [](unsigned char c) { return std::tolower(c); });
  try {
    if (ext == ".h5" || ext == ".hdf5") {
      h5::File file = OpenShapesFile(input);
      std::vector<ShapeRecord> shapes = ReadShapes(file, ids);
      for (ShapeRecord& s : shapes) {
        GrainInput g;
        g.id = s.id;
        g.name = fmt::format("grain {}", s.id);
        g.mesh = std::move(s.mesh);
        g.centroid = s.centroid;
        g.rotation = s.rotation;
        g.volume = s.volume;
        g.equivalent_diameter = s.equivalent_diameter;
        grains.push_back(std::move(g));
      }
    } else {
      if (!IsMeshFileName(input)) {
        throw InvalidArgument(fmt::format(
            "packing: {}: unknown input type '{}' (expected shapes.h5, .stl, .obj or .ply)",
            input.string(), ext));
      }
      GrainInput g = GrainFromFile(input);
      if (!ids.empty() && !(ids.size() == 1 && ids[0] == 1)) {
        throw InvalidArgument(fmt::format(
            "{}: a mesh file holds one grain, id 1; --grains asks for others", input.string()));
      }
      grains.push_back(std::move(g));
    }
  } catch (const Error& e) {
    Rethrow(e);
  }
  inputs.push_back(DescribeInput(input));
  return grains;
}

}  // namespace

int RunPacking(int argc, char** argv) {
  CLI::App app(
      "Fills grain surfaces (shapes.h5 or one STL/OBJ/PLY mesh) with bonded balls: crushable "
      "agglomerates for the DEM, with quality metrics.");
  CommonOptions common;
  AddCommonOptions(app, common, "ct2dem-packing");
  PackingOptions o;
  std::string input, output, vtu, grains_text, shard_text;
  std::string method = "random", distribution = "uniform", loose = "remove";
  app.add_option("input", input, "shapes.h5, or one closed mesh: .stl, .obj, .ply (metres)")
      ->required();
  app.add_option("-o,--output", output, "Output agglomerates.h5")->required();
  app.add_option("--method", method, "Ball placement: random (dense random packing), hcp, fcc")
      ->check(CLI::IsMember({"random", "hcp", "fcc"}))
      ->capture_default_str();
  app.add_option("--ratio", o.ratio, "Resolution: grain equivalent diameter / mean ball diameter")
      ->capture_default_str();
  app.add_option("--ball-radius", o.ball_radius, "Mean ball radius, m (instead of --ratio)");
  app.add_option("--r-min", o.r_min, "Smallest ball radius, m (with --r-max, instead of --ratio)");
  app.add_option("--r-max", o.r_max, "Largest ball radius, m");
  app.add_option("--size-distribution", distribution, "Ball radii (random): uniform or lognormal")
      ->check(CLI::IsMember({"uniform", "lognormal"}))
      ->capture_default_str();
  CLI::Option* radius_ratio =
      app.add_option("--radius-ratio", o.radius_ratio, "r_max / r_min of the random method, 1..3")
          ->capture_default_str();
  app.add_option("--solid-fraction", o.solid_fraction,
                 "Minimum interior solid fraction of the random packing")
      ->capture_default_str();
  app.add_option("--overlap-tolerance", o.overlap_tolerance,
                 "Largest allowed ball overlap / smaller radius")
      ->capture_default_str();
  app.add_option("--gap-tolerance", o.gap_tolerance, "Bond when gap <= this x smaller radius")
      ->capture_default_str();
  app.add_option("--bond-radius-multiplier", o.bond_radius_multiplier,
                 "Parallel-bond radius / smaller ball radius (lambda)")
      ->capture_default_str();
  app.add_option("--protrusion", o.protrusion,
                 "Allowed protrusion of a ball out of the surface / its radius")
      ->capture_default_str();
  app.add_option("--loose", loose, "Balls outside the main cluster: remove or bond")
      ->check(CLI::IsMember({"remove", "bond"}))
      ->capture_default_str();
  app.add_option("--flaws", o.flaws, "Fraction of balls removed at random (flaws)")
      ->capture_default_str();
  app.add_flag("--control-spheres", o.control_spheres,
               "Also pack a sphere of equal volume per grain (control agglomerate)");
  app.add_option("--grains", grains_text, "Grain ids to pack, e.g. 3,17,40-45 (default all)");
  app.add_option("--shard", shard_text,
                 "i/n: pack only every n-th selected grain from the i-th (0-based)");
  app.add_option("--vtu", vtu, "Also write the balls and bonds (world frame) for ParaView");
  ParseCommandLine(app, argc, argv, common);
  // A missing input is bad usage (exit 2), found before any option is checked or work done.
  try {
    RequireInputFile("input", input);
  } catch (const Error& e) {
    Rethrow(e);
  }
  o.method = method == "hcp"   ? packing::Method::kHcp
             : method == "fcc" ? packing::Method::kFcc
                               : packing::Method::kRandom;
  o.size_distribution = distribution == "lognormal" ? packing::SizeDistribution::kLognormal
                                                    : packing::SizeDistribution::kUniform;
  o.loose = loose == "bond" ? packing::LoosePolicy::kBond : packing::LoosePolicy::kRemove;
  // The default radius ratio belongs to the random method; an explicit one with a (mono-sized)
  // lattice asks for a size distribution the lattice cannot honour (packing.h, Method).
  if (o.method != packing::Method::kRandom && radius_ratio->count() > 0 && o.radius_ratio != 1) {
    throw InvalidArgument(
        fmt::format("packing: --radius-ratio {} with --method {}: a lattice is mono-sized (radii "
                    "drawn on lattice sites overlap or leave gaps); use --method random for a "
                    "size distribution, or --radius-ratio 1",
                    o.radius_ratio, method));
  }
  o.Validate();
  int64_t shard_i = 0, shard_n = 1;
  if (!shard_text.empty()) {
    const size_t slash = shard_text.find('/');
    if (slash == std::string::npos) {
      throw InvalidArgument(fmt::format("packing: --shard '{}': expected i/n", shard_text));
    }
    shard_i = ParseInt(std::string_view(shard_text).substr(0, slash), "--shard", shard_text);
    shard_n = ParseInt(std::string_view(shard_text).substr(slash + 1), "--shard", shard_text);
    if (shard_n < 1 || shard_i >= shard_n) {
      throw InvalidArgument(fmt::format("packing: --shard '{}': need 0 <= i < n", shard_text));
    }
  }
  const std::vector<uint32_t> ids =
      grains_text.empty() ? std::vector<uint32_t>{} : ParseGrainList(grains_text);
  const auto start = std::chrono::steady_clock::now();
  std::vector<InputRef> inputs;
  std::vector<GrainInput> all = LoadGrains(input, ids, inputs);
  std::vector<GrainInput> grains;
  for (size_t i = 0; i < all.size(); ++i) {
    if (static_cast<int64_t>(i % static_cast<size_t>(shard_n)) == shard_i)
      grains.push_back(std::move(all[i]));
  }
  if (grains.empty()) {
    throw InvalidArgument(fmt::format("packing: {}: the selection{}{} holds no grain", input,
                                      grains_text.empty() ? "" : " --grains " + grains_text,
                                      shard_text.empty() ? "" : " --shard " + shard_text));
  }

  // One task per agglomerate; a control follows its grain.
  struct Task {
    size_t grain;
    bool control;
  };
  std::vector<Task> tasks;
  for (size_t i = 0; i < grains.size(); ++i) {
    tasks.push_back({i, false});
    if (o.control_spheres) tasks.push_back({i, true});
  }
  std::vector<Agglomerate> aggs(tasks.size());
  std::vector<packing::PackStats> stats(tasks.size());
  std::vector<std::exception_ptr> errors(tasks.size());
  Progress progress(common.progress_mode());
  progress.Start("packing", tasks.size());
  std::atomic<bool> cancelled{false};
#pragma omp parallel for schedule(dynamic, 1)
  for (size_t t = 0; t < tasks.size(); ++t) {
    if (cancelled.load()) continue;
    try {
      aggs[t] =
          packing::PackGrain(grains[tasks[t].grain], o, common.seed, tasks[t].control, &stats[t]);
    } catch (...) {
      errors[t] = std::current_exception();
    }
    if (!progress.Advance()) cancelled = true;
  }
  progress.End();
  if (cancelled.load()) throw Cancelled("packing: cancelled");
  for (const auto& e : errors) {
    if (e) std::rethrow_exception(e);
  }

  // The .vtu first: if it fails, no agglomerates.h5 is left either.
  if (!vtu.empty()) {
    std::vector<std::array<double, 3>> pos;
    std::vector<double> rad;
    vtkio::Field grain_field{"grain", 1, {}}, control_field{"control", 1, {}};
    vtkio::Field bond_field{"bond_radius", 1, {}};
    std::vector<std::array<uint32_t, 2>> lines;
    for (const Agglomerate& a : aggs) {
      const auto base = static_cast<uint32_t>(pos.size());
      for (size_t b = 0; b < a.radii.size(); ++b) {
        const auto& p = a.positions[b];
        std::array<double, 3> w{};
        for (int r = 0; r < 3; ++r) {
          w[static_cast<size_t>(r)] = a.centroid[static_cast<size_t>(r)];
          for (int c = 0; c < 3; ++c)
            w[static_cast<size_t>(r)] +=
                a.rotation[static_cast<size_t>(3 * r + c)] * p[static_cast<size_t>(c)];
        }
        pos.push_back(w);
        rad.push_back(a.radii[b]);
        grain_field.values.push_back(a.id);
        control_field.values.push_back(a.control_of != 0 ? 1 : 0);
      }
      for (size_t k = 0; k < a.bonds.size(); ++k) {
        lines.push_back({base + a.bonds[k][0], base + a.bonds[k][1]});
        bond_field.values.push_back(a.bond_radii[k]);
      }
    }
    vtkio::WriteBalls(vtu, pos, rad, {grain_field, control_field}, lines, {bond_field});
  }

  h5::File file = h5::File::Create(output);
  Provenance prov;
  prov.schema = std::string(kAgglomeratesSchema);
  prov.version = kAgglomeratesVersion;
  prov.tool = "ct2dem-packing";
  Json opts = o.ToJson();
  opts["common"] = common.ToJson();
  opts["grains"] = grains_text;
  opts["shard"] = shard_text;
  prov.options = opts;
  prov.inputs = inputs;
  prov.fingerprint = common.fingerprint;
  WriteProvenance(file, prov);
  WriteAgglomerates(file, aggs, o.bond_radius_multiplier);
  file.Commit();

  int64_t balls = 0, bonds = 0, removed = 0;
  double sf = 0, verr = 0, coord = 0;
  for (const Agglomerate& a : aggs) {
    balls += static_cast<int64_t>(a.radii.size());
    bonds += static_cast<int64_t>(a.bonds.size());
    removed += a.removed_balls;
    sf += a.solid_fraction;
    verr += a.volume_error;
    coord += a.coordination;
  }
  const double n = static_cast<double>(aggs.size());
  const double seconds =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  Json j = Json::MakeObject();
  j["output"] = output;
  j["agglomerates"] = static_cast<int64_t>(aggs.size());
  j["balls"] = balls;
  j["bonds"] = bonds;
  j["removed_balls"] = removed;
  j["mean_solid_fraction"] = sf / n;
  j["mean_volume_error"] = verr / n;
  j["mean_coordination"] = coord / n;
  j["seconds"] = seconds;
  PrintSummary(common, j,
               fmt::format("{}: {} agglomerates, {} balls, {} bonds, {} balls removed; mean solid "
                           "fraction {:.3f}, volume error {:+.3f}, coordination {:.2f}; {:.2f} s",
                           output, aggs.size(), balls, bonds, removed, sf / n, verr / n, coord / n,
                           seconds));
  return 0;
}

}  // namespace ct2dem
