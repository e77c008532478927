// Resolution study of ct2dem-packing (issue 5): ball count, volume error, Hausdorff distance,
// coordination and time against the resolution ratio D_eq / mean ball diameter, for the random
// and HCP methods, on a sphere, an elongated ellipsoid and an SH grain (and up to --real grains
// of a shapes.h5 given with --shapes: interior, star-shaped ones first). Then the throughput
// case: 100 agglomerates of ~1,000 balls.
//
//   packing_bench [--out DIR] [--shapes shapes.h5] [--real 5] [--repeats 3] [--skip-throughput]
//                 [--tradeoff-csv FILE] [--quick]
//
// Writes DIR/resolution.csv, DIR/throughput.csv and (with ct2dem_plot) DIR/resolution_*.png
// (DIR/real_*.png for real grains); with --tradeoff-csv the run-time-against-error rows of
// bench/TRADEOFF.md (sphere and ellipsoid, random and HCP, knob resolution_ratio). --quick: the
// sphere and the ellipsoid at ratios 4, 6, 8, 12, 16, one repeat, no throughput case.
// Times are CPU seconds of the packing thread (one thread per agglomerate), as the machine is
// shared; the throughput case also reports wall time and the load average.
#include <fmt/format.h>
#include <omp.h>
#include <sys/resource.h>
#include <time.h>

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
#include "core/error.h"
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

double ThreadCpuSeconds() {
  timespec t{};
  clock_gettime(CLOCK_THREAD_CPUTIME_ID, &t);
  return static_cast<double>(t.tv_sec) + 1e-9 * static_cast<double>(t.tv_nsec);
}

double ProcessCpuSeconds() {
  rusage u{};
  getrusage(RUSAGE_SELF, &u);
  return static_cast<double>(u.ru_utime.tv_sec + u.ru_stime.tv_sec) +
         1e-6 * static_cast<double>(u.ru_utime.tv_usec + u.ru_stime.tv_usec);
}

std::string LoadAverage() {
  std::ifstream f("/proc/loadavg");
  double a = 0, b = 0, c = 0;
  f >> a >> b >> c;
  return fmt::format("{:.2f} {:.2f} {:.2f}", a, b, c);
}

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
  std::string tradeoff_csv;
  int repeats = 3, real = 5;
  bool skip_throughput = false, only_throughput = false, quick = false, only_real = false;
  app.add_option("--out", out, "output directory");
  app.add_option("--shapes", shapes,
                 "optional shapes.h5 with real grains (star-shaped, largest first)");
  app.add_option("--real", real, "how many real grains of --shapes to pack");
  app.add_flag("--only-real", only_real, "pack only the real grains of --shapes");
  app.add_option("--tradeoff-csv", tradeoff_csv,
                 "write run time against error rows (bench/TRADEOFF.md) to this file");
  app.add_flag("--quick", quick,
               "sphere and ellipsoid at ratios 4, 6, 8, 12, 16, one repeat, no throughput");
  app.add_option("--repeats", repeats, "timing repeats (median)");
  app.add_flag("--skip-throughput", skip_throughput, "skip the 100-agglomerate case");
  app.add_flag("--only-throughput", only_throughput, "run only the 100-agglomerate case");
  CommonOptions common;
  AddCommonOptions(app, common, "packing_bench");
  ParseCommandLine(app, argc, argv, common);
  fs::create_directories(out);
  if (quick) {
    repeats = 1;
    skip_throughput = true;
  }

  std::vector<GrainInput> grains;
  grains.push_back(Named("sphere", packing::Icosphere(1e-3, 4)));
  TriangleMesh ell = packing::Icosphere(1.0, 4);
  for (auto& v : ell.vertices) v = {2.5e-3 * v[0], 1e-3 * v[1], 0.8e-3 * v[2]};
  grains.push_back(Named("ellipsoid 2.5:1:0.8", std::move(ell)));
  std::mt19937_64 rng(12);
  TriangleMesh sh_mesh = ShMesh(RandomGrainCoefficients(1e-3, rng), 4, 4);
  if (!quick) grains.push_back(Named("sh grain", std::move(sh_mesh)));
  size_t synthetic = grains.size();
  if (only_real) {
    grains.clear();
    synthetic = 0;
  }
  if (!shapes.empty()) {
    h5::File f = OpenShapesFile(shapes);
    auto recs = ReadShapes(f);
    // Star-shaped grains only (the others carry a fallback surface), largest first: the small
    // ones cannot be packed at ratio 20 with balls of a few voxels anyway.
    std::stable_sort(recs.begin(), recs.end(), [](const ShapeRecord& a, const ShapeRecord& b) {
      if (a.star_shaped != b.star_shaped) return a.star_shaped;
      return a.volume > b.volume;
    });
    for (size_t i = 0; i < recs.size() && static_cast<int>(grains.size() - synthetic) < real; ++i) {
      GrainInput g = Named(fmt::format("real grain {}", recs[i].id), std::move(recs[i].mesh));
      g.id = recs[i].id;
      g.volume = recs[i].volume;
      g.equivalent_diameter = recs[i].equivalent_diameter;
      fmt::print("real grain {}: D_eq {:.4g} m, {} faces, elongation {:.2f}, star-shaped {}\n",
                 recs[i].id, recs[i].equivalent_diameter, g.mesh.faces.size(), recs[i].elongation,
                 recs[i].star_shaped);
      grains.push_back(std::move(g));
    }
  }
  std::vector<double> ratios = {4, 6, 8, 10, 12, 16, 20};
  if (quick) ratios = {4, 6, 8, 12, 16};
  if (only_throughput) {
    grains.clear();
    ratios.clear();
  }
  std::ofstream csv(fs::path(out) / "resolution.csv");
  csv << "grain,method,ratio,balls,volume_error,hausdorff_over_deq,rms_over_deq,coordination,"
         "solid_fraction,max_overlap,cpu_seconds\n";
  std::ofstream tradeoff;
  if (!tradeoff_csv.empty()) {
    if (fs::path(tradeoff_csv).has_parent_path())
      fs::create_directories(fs::path(tradeoff_csv).parent_path());
    tradeoff.open(tradeoff_csv);
    if (!tradeoff) throw IoError(fmt::format("packing_bench: cannot write {}", tradeoff_csv));
    tradeoff << "stage,case,knob,knob_value,error_name,error,error_unit,time_s,time_kind,threads,"
                "repeats\n";
  }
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
  plot::Figure time{"CPU time per agglomerate (1 thread)", "balls", "CPU seconds", true, true, {}};
  plot::Figure rverr{"Real grains: envelope volume error vs resolution",
                     "D_eq / mean ball diameter",
                     "|volume error|",
                     true,
                     true,
                     {}};
  plot::Figure rhaus{"Real grains: Hausdorff distance vs resolution",
                     "D_eq / mean ball diameter",
                     "Hausdorff / D_eq",
                     true,
                     true,
                     {}};
#endif
  omp_set_num_threads(1);
  for (size_t gi = 0; gi < grains.size(); ++gi) {
    const GrainInput& g = grains[gi];
    const bool is_real = gi >= synthetic;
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
        bool failed = false;
        for (int r = 0; r < repeats && !failed; ++r) {
          const double t0 = ThreadCpuSeconds();
          try {
            a = packing::PackGrain(g, o, 1);
          } catch (const InvalidArgument& e) {
            // A real grain too small or too thin for this ratio: reported, not fatal.
            fmt::print("{} {} ratio {}: {}\n", g.name, mname, ratio, e.what());
            failed = true;
          }
          times.push_back(ThreadCpuSeconds() - t0);
        }
        if (failed) continue;
        const double t = Median(times);
        if (tradeoff.is_open() && !is_real && gi < 2) {
          const std::string kase =
              fmt::format("{}_{}", gi == 0 ? "sphere" : "ellipsoid_2.5_1_0.8", mname);
          tradeoff << fmt::format(
              "packing,{},resolution_ratio,{},volume_error,{:.6g},1,{:.6g},cpu,1,{}\n", kase, ratio,
              std::abs(a.volume_error), t, repeats);
          tradeoff << fmt::format(
              "packing,{},resolution_ratio,{},hausdorff_over_deq,{:.6g},1,{:.6g},cpu,1,{}\n", kase,
              ratio, a.hausdorff / a.equivalent_diameter, t, repeats);
          tradeoff.flush();
        }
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
      (is_real ? rverr : verr).series.push_back(sv);
      (is_real ? rhaus : haus).series.push_back(sh);
      time.series.push_back(st);
#endif
    }
  }
#ifdef CT2DEM_HAVE_PLOT
  if (!only_throughput) {
    if (!verr.series.empty()) {
      plot::WritePng(fs::path(out) / "resolution_volume_error.png", verr);
      plot::WritePng(fs::path(out) / "resolution_hausdorff.png", haus);
    }
    plot::WritePng(fs::path(out) / "resolution_time.png", time);
    if (!rverr.series.empty()) {
      plot::WritePng(fs::path(out) / "real_volume_error.png", rverr);
      plot::WritePng(fs::path(out) / "real_hausdorff.png", rhaus);
    }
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
  tcsv << "threads,ratio,agglomerates,balls,wall_seconds,cpu_seconds,load_average\n";
  for (int threads : {1, 2}) {
    const std::string agg = (fs::path(out) / "throughput_agglomerates.h5").string();
    std::vector<std::string> args = {
        "ct2dem-packing", shapes_path.string(),    "-o",         agg,    "--ratio", "12.5",
        "--threads",      std::to_string(threads), "--progress", "none", "--json"};
    std::vector<char*> av;
    for (auto& s : args) av.push_back(s.data());
    const std::string load = LoadAverage();
    const auto t0 = std::chrono::steady_clock::now();
    const double c0 = ProcessCpuSeconds();
    RunPacking(static_cast<int>(av.size()), av.data());
    const double cpu = ProcessCpuSeconds() - c0;
    const double t = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    h5::File f = OpenAgglomeratesFile(agg);
    const auto n = f.OpenDataset("balls/radius").dims()[0];
    tcsv << fmt::format("{},12.5,100,{},{:.3f},{:.3f},{}\n", threads, n, t, cpu, load);
    fmt::print(
        "throughput: {} thread(s): 100 agglomerates, {} balls in {:.2f} s wall, {:.2f} CPU-s "
        "(load average before: {})\n",
        threads, n, t, cpu, load);
  }
  return 0;
}

}  // namespace
}  // namespace ct2dem

int main(int argc, char** argv) {
  return ct2dem::RunMain("packing_bench", argc, argv, ct2dem::Main);
}
