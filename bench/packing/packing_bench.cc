// Resolution study of ct2dem-packing (issue 5): ball count, volume error, Hausdorff distance,
// coordination and time against the resolution ratio D_eq / mean ball diameter, for the random
// and HCP methods, on a sphere, an elongated ellipsoid and an SH grain (and the grains of a
// shapes.h5 given with --shapes). Then the throughput case: 100 agglomerates of ~1,000 balls.
//
//   packing_bench [--out DIR] [--shapes shapes.h5] [--repeats 3] [--skip-throughput]
//
// Writes DIR/resolution.csv, DIR/throughput.csv and (with ct2dem_plot) DIR/resolution_*.png.
#include <fmt/format.h>
#include <omp.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <numbers>
#include <random>
#include <string>
#include <vector>

#include "core/cli.h"
#include "core/h5.h"
#include "core/provenance.h"
#include "core/sh_basis.h"
#include "core/shapes_schema.h"
#include "packing/packing.h"
#ifdef CT2DEM_HAVE_PLOT
#include "core/plot.h"
#endif

namespace ct2dem {
namespace {

namespace fs = std::filesystem;
using packing::GrainInput;
using packing::PackingOptions;

double Median(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  return v[v.size() / 2];
}

TriangleMesh ShMesh(const std::vector<double>& c, int degree, int level) {
  TriangleMesh m = packing::Icosphere(1.0, level);
  for (auto& v : m.vertices) {
    const double theta = std::acos(std::clamp(v[2], -1.0, 1.0));
    double phi = std::atan2(v[1], v[0]);
    if (phi < 0) phi += 2 * std::numbers::pi;
    const double r = sh::Evaluate(degree, c, theta, phi);
    v = {r * v[0], r * v[1], r * v[2]};
  }
  return m;
}

// A random smooth grain: a sphere of radius R plus decaying random SH terms up to degree 4.
std::vector<double> RandomGrainCoefficients(double radius, std::mt19937_64& rng) {
  std::normal_distribution<double> g(0, 1);
  std::vector<double> c(static_cast<size_t>(sh::CoefficientCount(4)), 0.0);
  c[0] = radius * std::sqrt(4 * std::numbers::pi);
  for (int l = 2; l <= 4; ++l) {
    for (int m = -l; m <= l; ++m)
      c[static_cast<size_t>(sh::Index(l, m))] = 0.12 * radius / l * g(rng);
  }
  return c;
}

GrainInput Named(std::string name, TriangleMesh mesh) {
  GrainInput g;
  g.id = 1;
  g.name = std::move(name);
  g.mesh = std::move(mesh);
  return g;
}

int Main(int argc, char** argv) {
  CLI::App app("packing resolution study");
  std::string out = "bench-packing-out", shapes;
  int repeats = 3;
  bool skip_throughput = false, only_throughput = false;
  app.add_option("--out", out, "output directory");
  app.add_option("--shapes", shapes, "optional shapes.h5 with real grains (first 3 are used)");
  app.add_option("--repeats", repeats, "timing repeats (median)");
  app.add_flag("--skip-throughput", skip_throughput, "skip the 100-agglomerate case");
  app.add_flag("--only-throughput", only_throughput, "run only the 100-agglomerate case");
  CommonOptions common;
  AddCommonOptions(app, common, "packing_bench");
  ParseCommandLine(app, argc, argv, common);
  fs::create_directories(out);

  std::vector<GrainInput> grains;
  grains.push_back(Named("sphere", packing::Icosphere(1e-3, 4)));
  TriangleMesh ell = packing::Icosphere(1.0, 4);
  for (auto& v : ell.vertices) v = {2.5e-3 * v[0], 1e-3 * v[1], 0.8e-3 * v[2]};
  grains.push_back(Named("ellipsoid 2.5:1:0.8", std::move(ell)));
  std::mt19937_64 rng(12);
  grains.push_back(Named("sh grain", ShMesh(RandomGrainCoefficients(1e-3, rng), 4, 4)));
  if (!shapes.empty()) {
    h5::File f = OpenShapesFile(shapes);
    auto recs = ReadShapes(f);
    for (size_t i = 0; i < recs.size() && i < 3; ++i) {
      GrainInput g = Named(fmt::format("real grain {}", recs[i].id), std::move(recs[i].mesh));
      g.volume = recs[i].volume;
      g.equivalent_diameter = recs[i].equivalent_diameter;
      grains.push_back(std::move(g));
    }
  }
  std::vector<double> ratios = {4, 6, 8, 10, 12, 16, 20};
  if (only_throughput) {
    grains.clear();
    ratios.clear();
  }
  std::ofstream csv(fs::path(out) / "resolution.csv");
  csv << "grain,method,ratio,balls,volume_error,hausdorff_over_deq,rms_over_deq,coordination,"
         "solid_fraction,max_overlap,seconds\n";
#ifdef CT2DEM_HAVE_PLOT
  plot::Figure verr{"Envelope volume error vs resolution",
                    "D_eq / mean ball diameter",
                    "|volume error|",
                    true,
                    true,
                    {}};
  plot::Figure haus{"Hausdorff distance vs resolution",
                    "D_eq / mean ball diameter",
                    "Hausdorff / D_eq",
                    true,
                    true,
                    {}};
  plot::Figure time{"Time per agglomerate (1 thread)", "balls", "seconds", true, true, {}};
#endif
  omp_set_num_threads(1);
  for (const GrainInput& g : grains) {
    for (packing::Method method : {packing::Method::kRandom, packing::Method::kHcp}) {
      const std::string mname = method == packing::Method::kRandom ? "random" : "hcp";
#ifdef CT2DEM_HAVE_PLOT
      plot::Series sv{g.name + " " + mname, {}, {}, plot::Style::kLineMarkers};
      plot::Series sh = sv, st = sv;
#endif
      for (double ratio : ratios) {
        PackingOptions o;
        o.method = method;
        o.ratio = ratio;
        std::vector<double> times;
        Agglomerate a;
        for (int r = 0; r < repeats; ++r) {
          const auto t0 = std::chrono::steady_clock::now();
          a = packing::PackGrain(g, o, 1);
          times.push_back(
              std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count());
        }
        const double t = Median(times);
        csv << fmt::format("{},{},{},{},{:.5f},{:.5f},{:.5f},{:.3f},{:.4f},{:.4f},{:.4f}\n", g.name,
                           mname, ratio, a.radii.size(), a.volume_error,
                           a.hausdorff / a.equivalent_diameter,
                           a.rms_distance / a.equivalent_diameter, a.coordination, a.solid_fraction,
                           a.max_overlap, t);
        csv.flush();
        fmt::print(
            "{:22s} {:6s} ratio {:4.0f}: {:6d} balls, volume error {:+.4f}, Hausdorff/D {:.4f}, "
            "Z {:.2f}, phi {:.3f}, {:.3f} s\n",
            g.name, mname, ratio, a.radii.size(), a.volume_error,
            a.hausdorff / a.equivalent_diameter, a.coordination, a.solid_fraction, t);
#ifdef CT2DEM_HAVE_PLOT
        sv.x.push_back(ratio);
        sv.y.push_back(std::abs(a.volume_error));
        sh.x.push_back(ratio);
        sh.y.push_back(a.hausdorff / a.equivalent_diameter);
        st.x.push_back(static_cast<double>(a.radii.size()));
        st.y.push_back(t);
#endif
      }
#ifdef CT2DEM_HAVE_PLOT
      verr.series.push_back(sv);
      haus.series.push_back(sh);
      time.series.push_back(st);
#endif
    }
  }
#ifdef CT2DEM_HAVE_PLOT
  if (!only_throughput) {
    plot::WritePng(fs::path(out) / "resolution_volume_error.png", verr);
    plot::WritePng(fs::path(out) / "resolution_hausdorff.png", haus);
    plot::WritePng(fs::path(out) / "resolution_time.png", time);
  }
#endif
  if (skip_throughput) return 0;

  // Throughput: 100 random SH grains (D_eq ≈ 2 mm) at the ratio that gives ~1,000 balls, through
  // the real command on 2 threads.
  std::vector<ShapeRecord> recs;
  for (uint32_t id = 1; id <= 100; ++id) {
    ShapeRecord s;
    s.id = id;
    s.degree = 4;
    s.coefficients = RandomGrainCoefficients(1e-3, rng);
    s.mesh = ShMesh(s.coefficients, 4, 3);
    const auto m = sh::MeasureSurface(4, s.coefficients);
    s.volume = m.volume;
    s.area = m.area;
    s.equivalent_diameter = std::cbrt(6 * m.volume / std::numbers::pi);
    recs.push_back(std::move(s));
  }
  const fs::path shapes_path = fs::path(out) / "throughput_shapes.h5";
  {
    h5::File f = h5::File::Create(shapes_path);
    Provenance p;
    p.schema = std::string(kShapesSchema);
    p.version = kShapesVersion;
    p.tool = "packing_bench";
    p.options = Json::MakeObject();
    WriteProvenance(f, p);
    WriteShapes(f, recs);
    f.Commit();
  }
  std::ofstream tcsv(fs::path(out) / "throughput.csv");
  tcsv << "threads,ratio,agglomerates,balls,seconds\n";
  for (int threads : {1, 2}) {
    const std::string agg = (fs::path(out) / "throughput_agglomerates.h5").string();
    std::vector<std::string> args = {
        "ct2dem-packing", shapes_path.string(),    "-o",         agg,    "--ratio", "12.5",
        "--threads",      std::to_string(threads), "--progress", "none", "--json"};
    std::vector<char*> av;
    for (auto& s : args) av.push_back(s.data());
    const auto t0 = std::chrono::steady_clock::now();
    RunPacking(static_cast<int>(av.size()), av.data());
    const double t = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    h5::File f = OpenAgglomeratesFile(agg);
    const auto n = f.OpenDataset("balls/radius").dims()[0];
    tcsv << fmt::format("{},12.5,100,{},{:.3f}\n", threads, n, t);
    fmt::print("throughput: {} thread(s): 100 agglomerates, {} balls in {:.2f} s\n", threads, n, t);
  }
  return 0;
}

}  // namespace
}  // namespace ct2dem

int main(int argc, char** argv) {
  return ct2dem::RunMain("packing_bench", argc, argv, ct2dem::Main);
}
