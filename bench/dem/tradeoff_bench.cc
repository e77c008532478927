// The DEM stage's run-time-against-error curve (bench/TRADEOFF.md): crushing strength of a sphere
// agglomerate against resolution (balls per diameter) and time-step factor; CSV as
// bench/TRADEOFF.md, one JSON line per run on stdout, optionally a PNG of strength against
// resolution.
//
//   bench_dem_tradeoff [--quick] [--tradeoff-csv FILE] [--plot PNG]
//
// `bench_dem tradeoff ...` runs this executable (it sits next to bench_dem). It is separate
// because the crushing scene (dem/crush.cc: results.h5, VTK, PNG plots) pulls HDF5, VTK and
// OpenCV with their ~150 shared libraries into the process, and loading them cost bench_dem's
// peer scenes ≈ 0.25 CPU s per run (bench/dem/RESULTS.md).
#include <fmt/format.h>
#include <omp.h>

#include <cmath>
#include <fstream>
#include <stdexcept>
#include <string>
#include <vector>

#include "bench/dem/cpu_seconds.h"
#include "dem/crush.h"
#include "tests/dem/agglomerate_fixture.h"
#ifdef CT2DEM_BENCH_HAVE_PLOT
#include "core/plot.h"
#endif

using namespace ct2dem::dem;
using ct2dem::bench::CpuSeconds;

namespace {

// One crushing test of an FCC sphere agglomerate of diameter 2 mm with `per_diameter` balls
// across it: the linear model with E* = 1 GPa, bonds Ē = 1 GPa, λ = 1, σ̄c = τ̄c = 10 MPa
// (constant), local damping 0.7, platens closing at 0.2 m/s. Returns σ_f (Pa) and
// the CPU time; prints one JSON line.
struct CrushPoint {
  double per_diameter = 0, dt_factor = 0, strength = 0, cpu_s = 0;
  size_t balls = 0;
  int64_t steps = 0;
};
CrushPoint CrushSphere(double per_diameter, double dt_factor) {
  const double diameter = 2e-3;
  const double r = diameter / (2 * per_diameter);
  const ct2dem::Agglomerate a = ct2dem::testing::FccSphere(1, diameter / 2, r);
  CrushScene s;
  s.engine.safety_factor = dt_factor;
  s.platen_speed = 0.2;  // inertial number ≤ 5e-4 at 6 balls per diameter, less when finer
  s.bond.tensile.mean = 1e7;
  s.bond.shear.mean = 1e7;
  s.series_interval = 20;
  s.post_failure_strain = 0.01;
  s.vtk = false;
  s.plots = false;
  const double c0 = CpuSeconds();
  const CrushResult res = RunCrush(a, s, 1);
  CrushPoint pt{per_diameter,      dt_factor,      res.crushing_strength,
                CpuSeconds() - c0, a.radii.size(), res.steps};
  fmt::print(
      "{{\"code\":\"ct2dem\",\"scene\":\"crush_sphere\",\"balls_per_diameter\":{},\"dt_factor\":{},"
      "\"balls\":{},\"bonds\":{},\"steps\":{},\"crushed\":{},\"strength_MPa\":{:.5g},"
      "\"peak_force_N\":{:.5g},\"first_break_step\":{},\"pattern\":\"{}\",\"cpu_s\":{:.3f}}}\n",
      per_diameter, dt_factor, a.radii.size(), a.bonds.size(), res.steps, res.crushed,
      res.crushing_strength / 1e6, res.peak_force, res.first_break_step, res.pattern, pt.cpu_s);
  std::fflush(stdout);
  return pt;
}

int Tradeoff(bool quick, const std::string& csv, const std::string& png) {
  omp_set_num_threads(1);
  const std::vector<double> res =
      quick ? std::vector<double>{6, 8, 10} : std::vector<double>{6, 8, 10, 14};
  const std::vector<double> dts = quick ? std::vector<double>{0.1, 0.5, 0.9}
                                        : std::vector<double>{0.05, 0.1, 0.25, 0.5, 0.9, 1.0};
  const double dt_res = 8;  // resolution of the time-step sweep
  std::vector<CrushPoint> by_res, by_dt;
  for (double n : res) by_res.push_back(CrushSphere(n, 0.25));
  for (double f : dts) by_dt.push_back(CrushSphere(dt_res, f));
  if (!csv.empty()) {
    std::ofstream out(csv);
    out << "stage,case,knob,knob_value,error_name,error,error_unit,time_s,time_kind,threads,"
           "repeats\n";
    const double ref_res = by_res.back().strength, ref_dt = by_dt.front().strength;
    for (const CrushPoint& p : by_res) {
      out << fmt::format(
          "dem,sphere_agglomerate_2mm,resolution_ratio,{},strength_rel_error,{:.6g},1,"
          "{:.4g},cpu,1,1\n",
          p.per_diameter, std::abs(p.strength - ref_res) / ref_res, p.cpu_s);
    }
    for (const CrushPoint& p : by_dt) {
      out << fmt::format(
          "dem,sphere_agglomerate_2mm_d{},dt_factor,{},strength_rel_error,{:.6g},1,"
          "{:.4g},cpu,1,1\n",
          dt_res, p.dt_factor, std::abs(p.strength - ref_dt) / ref_dt, p.cpu_s);
    }
    if (!out) throw std::runtime_error("cannot write --tradeoff-csv " + csv);
  }
#ifdef CT2DEM_BENCH_HAVE_PLOT
  if (!png.empty()) {
    ct2dem::plot::Figure f;
    f.title = "Sphere agglomerate (2 mm): crushing strength against resolution";
    f.x_label = "balls per diameter";
    f.y_label = "crushing strength (MPa)";
    ct2dem::plot::Series sr;
    sr.label = "dt = 0.25 x critical";
    sr.style = ct2dem::plot::Style::kLineMarkers;
    for (const CrushPoint& p : by_res) {
      sr.x.push_back(p.per_diameter);
      sr.y.push_back(p.strength / 1e6);
    }
    f.series.push_back(sr);
    ct2dem::plot::WritePng(png, f);
  }
#else
  (void)png;
#endif
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  bool quick = false;
  std::string csv, png;
  for (int k = 1; k < argc; ++k) {
    const std::string a = argv[k];
    if (a == "--quick") {
      quick = true;
    } else if (a == "--tradeoff-csv" && k + 1 < argc) {
      csv = argv[++k];
    } else if (a == "--plot" && k + 1 < argc) {
      png = argv[++k];
    } else if (a == "-h" || a == "--help") {
      fmt::print(
          "usage: bench_dem tradeoff [--quick] [--tradeoff-csv FILE] [--plot PNG]\n"
          "Crushing strength of an FCC sphere agglomerate against resolution and time-step "
          "factor\n(bench/dem/RESULTS.md); --tradeoff-csv writes bench/TRADEOFF.md rows, --plot "
          "the PNG.\n");
      return 0;
    } else {
      fmt::print(stderr,
                 "bench_dem tradeoff: unknown argument '{}' (usage: bench_dem tradeoff [--quick] "
                 "[--tradeoff-csv FILE] [--plot PNG])\n",
                 a);
      return 2;
    }
  }
  try {
    return Tradeoff(quick, csv, png);
  } catch (const std::exception& e) {
    fmt::print(stderr, "bench_dem tradeoff: {}\n", e.what());
    return 1;
  }
}
