// Benchmarks of the shape stage (bench/shape/RESULTS.md):
//   1. error against degree L = 2..40 for voxelised SH grains ~30 voxels across (mask and grey
//      surfaces): RMS radial error of the fitted surface against the truth, volume and
//      sphericity errors, time per grain;
//   2. transform against regularised least squares on the same samples;
//   3. throughput of the whole command (labels.h5 → shapes.h5) on the threads given, and of
//      the per-grain kernel alone (--kernel);
// Usage: shape_bench OUT_DIR [--quick]. Writes CSV files and PNG plots into OUT_DIR.

#include <fmt/format.h>
#include <omp.h>
#include <spawn.h>
#include <sys/resource.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdlib>
#include <ctime>
#include <filesystem>
#include <fstream>
#include <map>
#include <numbers>
#include <random>
#include <string>
#include <tuple>
#include <vector>

#include "core/cli.h"
#include "core/error.h"
#include "core/log.h"
#include "core/plot.h"
#include "core/sh_basis.h"
#include "core/shapes_schema.h"
#include "core/table.h"
#include "shape/cli.h"
#include "shape/grain_fit.h"
#include "shape/mesh.h"
#include "shape/sh_transform.h"
#include "tests/shape/shape_test_util.h"

namespace fs = std::filesystem;
using namespace ct2dem;
using namespace ct2dem::shape;

namespace {

constexpr double kVoxel = 1e-5;

double Now() {
  return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count();
}

double Median(std::vector<double> v) {
  if (v.empty()) return NAN;
  std::sort(v.begin(), v.end());
  const size_t n = v.size();
  return n % 2 ? v[n / 2] : 0.5 * (v[n / 2 - 1] + v[n / 2]);
}

std::array<double, 9> RandomRotation(std::mt19937_64& rng) {
  std::normal_distribution<double> n(0, 1);
  double q[4], s = 0;
  for (double& x : q) {
    x = n(rng);
    s += x * x;
  }
  for (double& x : q) x /= std::sqrt(s);
  const double w = q[0], x = q[1], y = q[2], z = q[3];
  return {1 - 2 * (y * y + z * z), 2 * (x * y - z * w),     2 * (x * z + y * w),
          2 * (x * y + z * w),     1 - 2 * (x * x + z * z), 2 * (y * z - x * w),
          2 * (x * z - y * w),     2 * (y * z + x * w),     1 - 2 * (x * x + y * y)};
}

// A sand-like truth grain: an ellipsoid (b/a, c/b ~ 0.8) times (1 + 5 % random SH of degrees
// 2..12), projected on SH of degree 30 (in voxels).
std::vector<double> TruthCoefficients(double radius, std::mt19937_64& rng) {
  std::uniform_real_distribution<double> u(0.7, 0.9);
  const double a = 1.0, b = u(rng), c = b * u(rng);
  const double k = radius / std::cbrt(a * b * c);
  const auto pert = testing::RandomGrainCoefficients(12, 1.0, 0.08, rng());
  ShTransform t(30, 62);
  std::vector<double> r(t.size());
  for (int i = 0; i < t.n_theta(); ++i) {
    for (int j = 0; j < t.n_phi(); ++j) {
      const double st = std::sin(t.theta(i)), ct = std::cos(t.theta(i));
      const double x = st * std::cos(t.phi(j)), y = st * std::sin(t.phi(j)), z = ct;
      const double e = 1.0 / std::sqrt(x * x / (a * a) + y * y / (b * b) + z * z / (c * c));
      const double p = sh::Evaluate(12, pert, t.theta(i), t.phi(j));  // ≈ 1 + perturbation
      r[static_cast<size_t>(i * t.n_phi() + j)] = k * e * p;
    }
  }
  return t.Analyze(r);
}

struct Grain {
  testing::SyntheticGrain g;
  double volume, sphericity;  // truth (m³, -)
};

GrainBox MakeBox(const std::array<uint64_t, 3>& shape, const std::vector<uint32_t>& labels,
                 const std::vector<float>* gray, uint32_t id) {
  GrainBox b;
  b.id = id;
  b.size = {static_cast<int64_t>(shape[2]), static_cast<int64_t>(shape[1]),
            static_cast<int64_t>(shape[0])};
  b.labels = labels;
  if (gray) b.gray = *gray;
  b.threshold = 0.5;
  b.voxel_size = {kVoxel, kVoxel, kVoxel};
  return b;
}

// RMS over the mesh vertices of the radial distance to the truth surface, along the truth
// frame's rays (voxels).
double RadialErrorVsTruth(const ShapeRecord& r, const testing::SyntheticGrain& g) {
  const int tl = static_cast<int>(std::lround(std::sqrt(g.coefficients.size()))) - 1;
  double sum = 0;
  for (const auto& v : r.mesh.vertices) {
    double w[3];
    for (int a = 0; a < 3; ++a) {
      w[a] = r.centroid[static_cast<size_t>(a)] / kVoxel +
             (r.rotation[static_cast<size_t>(3 * a)] * v[0] +
              r.rotation[static_cast<size_t>(3 * a + 1)] * v[1] +
              r.rotation[static_cast<size_t>(3 * a + 2)] * v[2]) /
                 kVoxel -
             g.centre[static_cast<size_t>(a)];
    }
    double q[3];
    for (int a = 0; a < 3; ++a) {
      q[a] = g.rotation[static_cast<size_t>(a)] * w[0] +
             g.rotation[static_cast<size_t>(3 + a)] * w[1] +
             g.rotation[static_cast<size_t>(6 + a)] * w[2];
    }
    const double rq = std::sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2]);
    const double th = std::acos(std::clamp(q[2] / rq, -1.0, 1.0)), ph = std::atan2(q[1], q[0]);
    const double e = rq - sh::Evaluate(tl, g.coefficients, th, ph);
    sum += e * e;
  }
  return std::sqrt(sum / static_cast<double>(r.mesh.vertices.size()));
}

// One row of bench/TRADEOFF.md's CSV.
struct TradeoffRow {
  std::string case_name, error_name, error_unit;
  int degree;
  double error, time_s;
  int repeats;
};

void ErrorVsDegree(const fs::path& out, int n_grains, std::vector<TradeoffRow>* tradeoff) {
  std::mt19937_64 rng(2026);
  const std::array<uint64_t, 3> shape{44, 44, 44};
  struct Sample {
    std::vector<uint32_t> labels;
    std::vector<float> gray;
    Grain truth;
  };
  std::vector<Sample> grains;
  for (int k = 0; k < n_grains; ++k) {
    Sample s;
    s.truth.g.id = 1;
    s.truth.g.coefficients = TruthCoefficients(15.0, rng);
    std::uniform_real_distribution<double> jitter(-0.5, 0.5);
    s.truth.g.centre = {21.5 + jitter(rng), 21.5 + jitter(rng), 21.5 + jitter(rng)};
    s.truth.g.rotation = RandomRotation(rng);
    s.labels = testing::Rasterize(shape, {s.truth.g}, &s.gray);
    const auto m = sh::MeasureSurface(30, s.truth.g.coefficients);
    s.truth.volume = m.volume * std::pow(kVoxel, 3);
    s.truth.sphericity = std::cbrt(36 * std::numbers::pi * m.volume * m.volume) / m.area;
    grains.push_back(std::move(s));
  }
  std::ofstream phases(out / "phases.csv");
  phases << "surface,degree,setup_ms,rays_ms,transform_ms,describe_ms,mesh_checks_ms,hull_ms\n";
  std::ofstream csv(out / "error_vs_degree.csv");
  csv << "surface,degree,rms_radial_vox,volume_err_pct,sphericity_err,fit_rms_vox,ms_per_grain,cpu_"
         "ms_per_grain\n";
  plot::Figure rms_fig{
      "Shape fit error vs SH degree (30-voxel grains, median of " + std::to_string(n_grains) + ")",
      "degree L",
      "error",
      false,
      true,
      {}};
  plot::Figure time_fig{"CPU time per grain vs SH degree (1 thread)",
                        "degree L",
                        "CPU ms per grain",
                        false,
                        true,
                        {}};
  for (int use_gray = 0; use_gray < 2; ++use_gray) {
    const std::string name = use_gray ? "grey" : "mask";
    plot::Series rms{name + ": RMS radial (voxels)", {}, {}, plot::Style::kLineMarkers};
    plot::Series vol{name + ": |volume error| (fraction)", {}, {}, plot::Style::kLineMarkers};
    plot::Series sph{name + ": |sphericity error|", {}, {}, plot::Style::kLineMarkers};
    plot::Series tim{name, {}, {}, plot::Style::kLineMarkers};
    for (int degree = 2; degree <= 40; degree += degree < 10 ? 2 : 5) {
      TransformCache cache;
      FitOptions opt;
      opt.degree = degree;
      std::vector<double> e_r, e_v, e_s, e_fit, t_ms, cpu_ms;
      std::array<std::vector<double>, 6> ph;
      // Warm the caches (transforms, mesh basis) outside the timing.
      FitGrain(MakeBox(shape, grains[0].labels, use_gray ? &grains[0].gray : nullptr, 1), opt,
               cache);
      for (const Sample& s : grains) {
        const GrainBox box = MakeBox(shape, s.labels, use_gray ? &s.gray : nullptr, 1);
        const double t0 = Now();
        const std::clock_t c0 = std::clock();
        const GrainFit f = FitGrain(box, opt, cache);
        t_ms.push_back(1e3 * (Now() - t0));
        cpu_ms.push_back(1e3 * static_cast<double>(std::clock() - c0) / CLOCKS_PER_SEC);
        e_r.push_back(RadialErrorVsTruth(f.record, s.truth.g));
        const double p[6] = {f.info.t_setup,    f.info.t_rays, f.info.t_transform,
                             f.info.t_describe, f.info.t_mesh, f.info.t_hull};
        for (size_t k = 0; k < 6; ++k) ph[k].push_back(1e3 * p[k]);
        e_v.push_back(f.record.volume / s.truth.volume - 1);
        e_s.push_back(f.record.sphericity - s.truth.sphericity);
        e_fit.push_back(f.record.fit_rms / kVoxel);
      }
      csv << fmt::format("{},{},{:.4f},{:.4f},{:.5f},{:.4f},{:.3f},{:.3f}\n", name, degree,
                         Median(e_r), 100 * Median(e_v), Median(e_s), Median(e_fit), Median(t_ms),
                         Median(cpu_ms));
      phases << fmt::format("{},{},{:.3f},{:.3f},{:.3f},{:.3f},{:.3f},{:.3f}\n", name, degree,
                            Median(ph[0]), Median(ph[1]), Median(ph[2]), Median(ph[3]),
                            Median(ph[4]), Median(ph[5]));
      if (tradeoff) {
        // Errors as magnitudes (smaller is better), medians over the grains; time = median CPU
        // seconds of one FitGrain (rays, transform, descriptors, mesh, hull), 1 thread.
        auto med_abs = [](std::vector<double> v) {
          for (double& x : v) x = std::abs(x);
          return Median(v);
        };
        const std::string case_name = "sh_grain30_" + name;
        const double t = 1e-3 * Median(cpu_ms);
        tradeoff->push_back(
            {case_name, "rms_radial_error", "voxel", degree, Median(e_r), t, n_grains});
        tradeoff->push_back({case_name, "volume_error", "1", degree, med_abs(e_v), t, n_grains});
        tradeoff->push_back(
            {case_name, "sphericity_error", "1", degree, med_abs(e_s), t, n_grains});
      }
      rms.x.push_back(degree);
      rms.y.push_back(Median(e_r));
      vol.x.push_back(degree);
      vol.y.push_back(std::abs(Median(e_v)));
      sph.x.push_back(degree);
      sph.y.push_back(std::abs(Median(e_s)));
      tim.x.push_back(degree);
      tim.y.push_back(Median(cpu_ms));
      fmt::print(
          stderr, "{} L={}: rms {:.3f} vox, vol {:+.3f} %, sph {:+.4f}, {:.2f} ms ({:.2f} cpu)\n",
          name, degree, Median(e_r), 100 * Median(e_v), Median(e_s), Median(t_ms), Median(cpu_ms));
    }
    rms_fig.series.push_back(rms);
    rms_fig.series.push_back(vol);
    rms_fig.series.push_back(sph);
    time_fig.series.push_back(tim);
  }
  plot::WritePng(out / "error_vs_degree.png", rms_fig);
  plot::WritePng(out / "time_vs_degree.png", time_fig);
}

// Per-phase CPU time of FitGrain (thread CPU clock) at L = 20 for 30-voxel grains, mask and
// grey, with the given options; one row per phase (medians over the grains) in profile.csv.
void Profile(const fs::path& out, int n_grains, const FitOptions& base, const std::string& tag) {
  std::mt19937_64 rng(2026);
  const std::array<uint64_t, 3> shape{44, 44, 44};
  std::vector<std::vector<uint32_t>> labels;
  std::vector<std::vector<float>> grays;
  for (int k = 0; k < n_grains; ++k) {
    testing::SyntheticGrain g;
    g.coefficients = TruthCoefficients(15.0, rng);
    std::uniform_real_distribution<double> jitter(-0.5, 0.5);
    g.centre = {21.5 + jitter(rng), 21.5 + jitter(rng), 21.5 + jitter(rng)};
    g.rotation = RandomRotation(rng);
    std::vector<float> gray;
    labels.push_back(testing::Rasterize(shape, {g}, &gray));
    grays.push_back(std::move(gray));
  }
  const bool exists = fs::exists(out / "profile.csv");
  std::ofstream csv(out / "profile.csv", std::ios::app);
  if (!exists) csv << "variant,surface,phase,cpu_ms_median\n";
  for (int use_gray = 0; use_gray < 2; ++use_gray) {
    TransformCache cache;
    FitGrain(MakeBox(shape, labels[0], use_gray ? &grays[0] : nullptr, 1), base, cache);
    std::array<std::vector<double>, 7> ph;
    // SHAPE_PROFILE_REPEATS=N fits each grain N times and keeps each phase's least time: on a
    // shared machine the least of a few repeats is the figure least disturbed by other users.
    const char* rep_env = std::getenv("SHAPE_PROFILE_REPEATS");
    const int repeats = rep_env ? std::max(1, std::atoi(rep_env)) : 1;
    for (int k = 0; k < n_grains; ++k) {
      const GrainBox box = MakeBox(shape, labels[static_cast<size_t>(k)],
                                   use_gray ? &grays[static_cast<size_t>(k)] : nullptr, 1);
      std::array<double, 6> p;
      p.fill(INFINITY);
      for (int rep = 0; rep < repeats; ++rep) {
        const GrainFit f = FitGrain(box, base, cache);
        const double q[6] = {f.info.t_setup,    f.info.t_rays, f.info.t_transform,
                             f.info.t_describe, f.info.t_mesh, f.info.t_hull};
        for (size_t i = 0; i < 6; ++i) p[i] = std::min(p[i], q[i]);
      }
      double total = 0;
      for (size_t i = 0; i < 6; ++i) {
        ph[i].push_back(1e3 * p[i]);
        total += p[i];
      }
      ph[6].push_back(1e3 * total);
    }
    const char* names[7] = {"setup+smoothing", "rays", "transform", "descriptors",
                            "mesh+checks",     "hull", "total"};
    std::string line;
    for (size_t i = 0; i < 7; ++i) {
      csv << fmt::format("{},{},{},{:.3f}\n", tag, use_gray ? "grey" : "mask", names[i],
                         Median(ph[i]));
      line += fmt::format(" {} {:.3f}", names[i], Median(ph[i]));
    }
    fmt::print(stderr, "{} {}:{} (CPU ms, median of {})\n", tag, use_gray ? "grey" : "mask", line,
               n_grains);
  }
}

double ThreadCpu() {
  timespec ts{};
  clock_gettime(CLOCK_THREAD_CPUTIME_ID, &ts);
  return static_cast<double>(ts.tv_sec) + 1e-9 * static_cast<double>(ts.tv_nsec);
}

// Convexity from a coarser hull (ShMeshConvexity) against the full-level hull and against a
// level-6 reference, for sand-like grains (convexity ~0.97) and strongly lobed ones (~0.8).
void HullError(const fs::path& out, int n_grains) {
  std::mt19937_64 rng(99);
  std::ofstream csv(out / "hull_error.csv");
  csv << "family,mesh_level,hull_level,median_abs_err_vs_level6,max_abs_err_vs_level6,"
         "max_abs_err_vs_full_level,cpu_ms_median\n";
  for (int family = 0; family < 2; ++family) {
    std::vector<std::vector<double>> grains;
    for (int k = 0; k < n_grains; ++k) {
      if (family == 0) {
        grains.push_back(TruthCoefficients(15.0, rng));
      } else {
        grains.push_back(testing::RandomGrainCoefficients(8, 15.0, 0.35, rng()));
      }
    }
    std::vector<double> ref;
    for (const auto& c : grains) ref.push_back(ShMeshConvexity(BuildShMesh(c, 6), 6, 6));
    const int mesh_level = 4;
    std::vector<double> full;
    for (int hull_level = mesh_level; hull_level >= 1; --hull_level) {
      std::vector<double> err, err_full, ms;
      for (size_t k = 0; k < grains.size(); ++k) {
        const TriangleMesh m = BuildShMesh(grains[k], mesh_level);
        const double t0 = ThreadCpu();
        const double cv = ShMeshConvexity(m, mesh_level, hull_level);
        ms.push_back(1e3 * (ThreadCpu() - t0));
        if (hull_level == mesh_level) full.push_back(cv);
        err.push_back(std::abs(cv - ref[k]));
        err_full.push_back(std::abs(cv - full[k]));
      }
      const std::string fam = family == 0 ? "sand-like" : "lobed";
      csv << fmt::format("{},{},{},{:.5f},{:.5f},{:.5f},{:.3f}\n", fam, mesh_level, hull_level,
                         Median(err), *std::max_element(err.begin(), err.end()),
                         *std::max_element(err_full.begin(), err_full.end()), Median(ms));
      fmt::print(stderr,
                 "{} hull level {}: |err| vs level 6 median {:.5f} max {:.5f}, vs level 4 max "
                 "{:.5f}, {:.3f} ms (median convexity {:.4f})\n",
                 fam, hull_level, Median(err), *std::max_element(err.begin(), err.end()),
                 *std::max_element(err_full.begin(), err_full.end()), Median(ms), Median(ref));
    }
  }
}

// The evaluator core/sh_basis had before (a heap table of ŷ and two square roots per (l, m),
// std::cos/sin per m), kept here as the baseline of `--evaluator`.
sh::RadialSample OldEvaluateWithGradient(int degree, std::span<const double> c, double theta,
                                         double phi) {
  const size_t n = static_cast<size_t>(sh::LegendreCount(degree));
  std::vector<double> p(n), dp(n);
  const double x = std::cos(theta), st = std::sin(theta);
  double diag = 1.0 / std::sqrt(4.0 * std::numbers::pi);
  for (int m = 0; m <= degree; ++m) {
    if (m > 0) diag *= std::sqrt((2.0 * m + 1.0) / (2.0 * m)) * st;
    p[static_cast<size_t>(sh::LegendreIndex(m, m))] = diag;
    if (m + 1 <= degree) {
      p[static_cast<size_t>(sh::LegendreIndex(m + 1, m))] = std::sqrt(2.0 * m + 3.0) * x * diag;
    }
    for (int l = m + 2; l <= degree; ++l) {
      const double a = std::sqrt((4.0 * l * l - 1.0) / (static_cast<double>(l) * l - m * m));
      const double b =
          std::sqrt(((l - 1.0) * (l - 1.0) - m * m) / (4.0 * (l - 1.0) * (l - 1.0) - 1.0));
      p[static_cast<size_t>(sh::LegendreIndex(l, m))] =
          a * (x * p[static_cast<size_t>(sh::LegendreIndex(l - 1, m))] -
               b * p[static_cast<size_t>(sh::LegendreIndex(l - 2, m))]);
    }
  }
  for (int m = 0; m <= degree; ++m) {
    for (int l = m; l <= degree; ++l) {
      double v = l * x * p[static_cast<size_t>(sh::LegendreIndex(l, m))];
      if (l > m) {
        v -= std::sqrt((2.0 * l + 1.0) / (2.0 * l - 1.0) * (l - m) * (l + m)) *
             p[static_cast<size_t>(sh::LegendreIndex(l - 1, m))];
      }
      dp[static_cast<size_t>(sh::LegendreIndex(l, m))] = v / st;
    }
  }
  sh::RadialSample out;
  for (int m = 0; m <= degree; ++m) {
    const double cm = std::cos(m * phi), sm = std::sin(m * phi);
    for (int l = m; l <= degree; ++l) {
      const double y = p[static_cast<size_t>(sh::LegendreIndex(l, m))];
      const double dy = dp[static_cast<size_t>(sh::LegendreIndex(l, m))];
      if (m == 0) {
        out.r += c[static_cast<size_t>(sh::Index(l, 0))] * y;
        out.dr_dtheta += c[static_cast<size_t>(sh::Index(l, 0))] * dy;
      } else {
        const double a = std::numbers::sqrt2 * c[static_cast<size_t>(sh::Index(l, m))];
        const double b = std::numbers::sqrt2 * c[static_cast<size_t>(sh::Index(l, -m))];
        out.r += y * (a * cm + b * sm);
        out.dr_dtheta += dy * (a * cm + b * sm);
        out.dr_dphi += y * m * (-a * sm + b * cm);
      }
    }
  }
  return out;
}

// Point evaluation of r (and its gradient) at the 2 562 vertices of a level-4 icosphere: the
// old evaluator, the new one from angles and from cached directions, and the tabulated basis
// times coefficients (what BuildShMesh does). CPU µs per point, and the largest difference.
void EvaluatorBench(const fs::path& out) {
  std::ofstream csv(out / "evaluator.csv");
  csv << "degree,method,us_per_point,max_abs_diff_vs_old\n";
  const TriangleMesh sphere = Icosphere(4);
  std::vector<double> th, ph;
  std::vector<sh::Direction> dirs;
  for (const auto& u : sphere.vertices) {
    th.push_back(std::acos(std::clamp(u[2], -1.0, 1.0)));
    ph.push_back(std::atan2(u[1], u[0]));
    dirs.push_back(sh::Direction::FromVector(u[0], u[1], u[2]));
  }
  const size_t np = th.size();
  for (int degree : {10, 20, 40, 100}) {
    const auto c = testing::RandomGrainCoefficients(degree, 1.0, 0.1, 5);
    auto time_it = [&](auto&& f, std::vector<double>& res) {
      std::vector<double> us;
      for (int rep = 0; rep < 5; ++rep) {
        const double t0 = ThreadCpu();
        for (size_t i = 0; i < np; ++i) res[i] = f(i);
        us.push_back(1e6 * (ThreadCpu() - t0) / static_cast<double>(np));
      }
      return Median(us);
    };
    std::vector<double> old_r(np), old_g(np), new_r(np), new_g(np), dir_r(np), gemv_r(np);
    const double t_old_g = time_it(
        [&](size_t i) { return OldEvaluateWithGradient(degree, c, th[i], ph[i]).dr_dtheta; },
        old_g);
    const double t_new_g = time_it(
        [&](size_t i) { return sh::EvaluateWithGradient(degree, c, th[i], ph[i]).dr_dtheta; },
        new_g);
    const double t_old = time_it(
        [&](size_t i) { return OldEvaluateWithGradient(degree, c, th[i], ph[i]).r; }, old_r);
    const double t_new =
        time_it([&](size_t i) { return sh::Evaluate(degree, c, th[i], ph[i]); }, new_r);
    const double t_dir = time_it([&](size_t i) { return sh::Evaluate(degree, c, dirs[i]); }, dir_r);
    // Tabulated basis (the table itself is built once per (level, degree) and not timed).
    const int nc = sh::CoefficientCount(degree);
    std::vector<double> basis(np * static_cast<size_t>(nc));
    for (size_t i = 0; i < np; ++i) {
      sh::EvaluateBasis(
          degree, th[i], ph[i],
          std::span<double>(basis.data() + i * static_cast<size_t>(nc), static_cast<size_t>(nc)));
    }
    const double t_gemv = time_it(
        [&](size_t i) {
          double r = 0;
          const double* b = basis.data() + i * static_cast<size_t>(nc);
          for (int k = 0; k < nc; ++k) r += b[k] * c[static_cast<size_t>(k)];
          return r;
        },
        gemv_r);
    auto diff = [&](const std::vector<double>& a, const std::vector<double>& b) {
      double d = 0;
      for (size_t i = 0; i < np; ++i) d = std::max(d, std::abs(a[i] - b[i]));
      return d;
    };
    const std::pair<std::string, std::pair<double, double>> rows[] = {
        {"old r", {t_old, 0.0}},
        {"new r (angles)", {t_new, diff(new_r, old_r)}},
        {"new r (cached direction)", {t_dir, diff(dir_r, old_r)}},
        {"tabulated basis dot c", {t_gemv, diff(gemv_r, old_r)}},
        {"old r + gradient", {t_old_g, 0.0}},
        {"new r + gradient", {t_new_g, diff(new_g, old_g)}},
    };
    for (const auto& [name, v] : rows) {
      csv << fmt::format("{},{},{:.4f},{:.3g}\n", degree, name, v.first, v.second);
      fmt::print(stderr, "L={} {}: {:.4f} us/point, max diff {:.3g}\n", degree, name, v.first,
                 v.second);
    }
  }
}

// Transform vs least squares on the same Gauss–Legendre samples of a degree-30 truth with
// 0.1-voxel noise, fitted at degree 20; and least squares on as many random scattered points.
void TransformVsLeastSquares(const fs::path& out, bool quick) {
  std::mt19937_64 rng(7);
  std::normal_distribution<double> noise(0, 0.1);
  std::uniform_real_distribution<double> u(0, 1);
  std::ofstream csv(out / "transform_vs_lsq.csv");
  csv << "method,degree,points,rms_coefficient_error_vox,ms\n";
  for (int degree : {10, 20, 30}) {
    if (quick && degree > 20) break;  // least squares at L = 30 takes ~10 s
    const auto truth = TruthCoefficients(15.0, rng);
    FitOptions opt;
    ShTransform t(degree, opt.RingsFor(degree));
    std::vector<double> th, ph, r;
    for (int i = 0; i < t.n_theta(); ++i) {
      for (int j = 0; j < t.n_phi(); ++j) {
        th.push_back(t.theta(i));
        ph.push_back(t.phi(j));
        r.push_back(sh::Evaluate(30, truth, th.back(), ph.back()) + noise(rng));
      }
    }
    auto err = [&](const std::vector<double>& c) {
      double e = 0;
      for (size_t k = 0; k < truth.size(); ++k) {
        const double v = k < c.size() ? c[k] : 0.0;
        e += (v - truth[k]) * (v - truth[k]);
      }
      return std::sqrt(e / (4 * std::numbers::pi));  // = RMS radial error over the sphere
    };
    const int reps = 20;
    double t0 = Now();
    std::vector<double> ct;
    for (int k = 0; k < reps; ++k) ct = t.Analyze(r);
    const double ms_t = 1e3 * (Now() - t0) / reps;
    t0 = Now();
    const auto cl = FitLeastSquares(degree, th, ph, r, 0.0);
    const double ms_l = 1e3 * (Now() - t0);
    t0 = Now();
    const auto cr = FitLeastSquares(degree, th, ph, r, 1e-7);
    const double ms_r = 1e3 * (Now() - t0);
    std::vector<double> sth, sph, sr;
    for (size_t k = 0; k < r.size(); ++k) {
      sth.push_back(std::acos(2 * u(rng) - 1));
      sph.push_back(2 * std::numbers::pi * u(rng));
      sr.push_back(sh::Evaluate(30, truth, sth.back(), sph.back()) + noise(rng));
    }
    t0 = Now();
    const auto cs = FitLeastSquares(degree, sth, sph, sr, 1e-7);
    const double ms_s = 1e3 * (Now() - t0);
    const size_t n = r.size();
    csv << fmt::format("transform (GL grid),{},{},{:.4f},{:.3f}\n", degree, n, err(ct), ms_t);
    csv << fmt::format("least squares (GL grid),{},{},{:.4f},{:.3f}\n", degree, n, err(cl), ms_l);
    csv << fmt::format("regularised LS 1e-7 (GL grid),{},{},{:.4f},{:.3f}\n", degree, n, err(cr),
                       ms_r);
    csv << fmt::format("regularised LS 1e-7 (random points),{},{},{:.4f},{:.3f}\n", degree, n,
                       err(cs), ms_s);
    fmt::print(stderr,
               "L={} n={}: transform {:.4f} vox {:.3f} ms | LS {:.4f} {:.1f} ms | rLS {:.4f} | "
               "scattered rLS {:.4f} {:.1f} ms\n",
               degree, n, err(ct), ms_t, err(cl), ms_l, err(cr), err(cs), ms_s);
  }
}

// A labels.h5 of per_axis_x × per_axis_y × per_axis_z sand-like grains (30 voxels across, one
// per 36³ cell, grey + labels), stored as ct2dem-imaging stores them (testing::WriteLabels).
// Returns the number of grains.
size_t WriteGrainGrid(const fs::path& labels_path, int per_axis_x, int per_axis_y, int per_axis_z) {
  std::mt19937_64 rng(11);
  const int cell = 36;
  const std::array<uint64_t, 3> shape{static_cast<uint64_t>(per_axis_z * cell),
                                      static_cast<uint64_t>(per_axis_y * cell),
                                      static_cast<uint64_t>(per_axis_x * cell)};
  std::vector<testing::SyntheticGrain> grains;
  uint32_t id = 1;
  for (int z = 0; z < per_axis_z; ++z)
    for (int y = 0; y < per_axis_y; ++y)
      for (int x = 0; x < per_axis_x; ++x) {
        testing::SyntheticGrain g;
        g.id = id++;
        g.coefficients = TruthCoefficients(15.0, rng);
        g.coefficients.resize(static_cast<size_t>(sh::CoefficientCount(16)));
        g.centre = {x * cell + 17.5, y * cell + 17.5, z * cell + 17.5};
        g.rotation = RandomRotation(rng);
        grains.push_back(std::move(g));
      }
  std::vector<float> gray;
  const auto labels = testing::Rasterize(shape, grains, &gray);
  testing::WriteLabels(labels_path, shape, labels, kVoxel, &gray);
  return grains.size();
}

// CPU seconds (user, system) and wall seconds of one run of the ct2dem-shape executable, a fresh
// process as a user runs it (start-up, page faults of fresh memory and all).
struct ProcessRun {
  int rc = -1;
  double wall = 0, user = 0, sys = 0;
};

ProcessRun RunExecutable(const fs::path& exe, const std::vector<std::string>& args) {
  std::vector<std::string> all = {exe.string()};
  all.insert(all.end(), args.begin(), args.end());
  std::vector<char*> argv;
  for (auto& a : all) argv.push_back(a.data());
  argv.push_back(nullptr);
  ProcessRun r;
  const double t0 = Now();
  pid_t pid = 0;
  if (posix_spawn(&pid, exe.c_str(), nullptr, nullptr, argv.data(), environ) != 0) return r;
  int status = 0;
  rusage ru{};
  if (wait4(pid, &status, 0, &ru) != pid) return r;
  r.wall = Now() - t0;
  r.rc = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
  r.user =
      static_cast<double>(ru.ru_utime.tv_sec) + 1e-6 * static_cast<double>(ru.ru_utime.tv_usec);
  r.sys = static_cast<double>(ru.ru_stime.tv_sec) + 1e-6 * static_cast<double>(ru.ru_stime.tv_usec);
  return r;
}

std::string LoadAverage() {
  std::ifstream f("/proc/loadavg");
  std::string a, b, c;
  f >> a >> b >> c;
  return a + " " + b + " " + c;
}

// The whole command, as a user runs it, on 1,152 grains (12 × 12 × 8 cells of 36³; 432 × 432 ×
// 288 voxels, 54 Mi voxels: two batches at the default read budget), `repeats` fresh processes
// per thread count, `exe` = the ct2dem-shape next to this program unless SHAPE_BENCH_EXE names
// another (for before/after runs of two builds on the same file). The labels file is kept in
// OUT_DIR and reused by later runs.
void ThroughputLarge(const fs::path& out, const fs::path& exe, int repeats) {
  const fs::path labels_path = out / "throughput_large_labels.h5";
  const size_t n = 12 * 12 * 8;
  if (!fs::exists(labels_path)) {
    const double t0 = Now();
    WriteGrainGrid(labels_path, 12, 12, 8);
    fmt::print(stderr, "wrote {} ({} grains) in {:.1f} s\n", labels_path.string(), n, Now() - t0);
  }
  const bool exists = fs::exists(out / "throughput_large.csv");
  std::ofstream csv(out / "throughput_large.csv", std::ios::app);
  if (!exists) {
    csv << "exe,threads,repeat,grains,wall_s,user_s,sys_s,grains_per_second,cpu_ms_per_grain,"
           "loadavg\n";
  }
  for (int threads : {2, 1}) {
    std::vector<double> walls, cpus;
    for (int rep = 0; rep < repeats; ++rep) {
      const std::string load = LoadAverage();
      const ProcessRun r = RunExecutable(
          exe, {labels_path.string(), "-o", (out / "throughput_large_shapes.h5").string(),
                "--threads", std::to_string(threads), "--progress=none", "-q", "--keep-border"});
      if (r.rc != 0) {
        fmt::print(stderr, "{} failed (exit {})\n", exe.string(), r.rc);
        return;
      }
      walls.push_back(r.wall);
      cpus.push_back(r.user + r.sys);
      csv << fmt::format("{},{},{},{},{:.3f},{:.3f},{:.3f},{:.1f},{:.3f},{}\n", exe.string(),
                         threads, rep, n, r.wall, r.user, r.sys, static_cast<double>(n) / r.wall,
                         1e3 * (r.user + r.sys) / static_cast<double>(n), load);
      csv.flush();
    }
    fmt::print(
        stderr,
        "whole command, {} grains, {} thread(s), {}: median {:.2f} s wall = {:.0f} grains/s; "
        "median {:.2f} CPU s = {:.2f} CPU-ms per grain (load {})\n",
        n, threads, exe.string(), Median(walls), static_cast<double>(n) / Median(walls),
        Median(cpus), 1e3 * Median(cpus) / static_cast<double>(n), LoadAverage());
  }
}

// Whole command on a labels.h5 of n grains (30 voxels across, one per 36³ cell).
void Throughput(const fs::path& out, int per_axis_x, int per_axis_y, int per_axis_z) {
  const fs::path labels_path = out / "throughput_labels.h5";
  const size_t grain_count = WriteGrainGrid(labels_path, per_axis_x, per_axis_y, per_axis_z);
  std::ofstream csv(out / "throughput.csv");
  csv << "threads,variant,grains,seconds,grains_per_second,cpu_seconds,grains_per_cpu_second\n";
  struct Variant {
    std::string name;
    std::vector<std::string> args;
  };
  const std::vector<Variant> variants = {
      {"default (L=20, mesh level 4, hull level 3)", {}},
      {"old checks (CGAL self-intersection, hull level 4)",
       {"--check-self-intersection", "--hull-level", "4"}},
      {"mesh level 3", {"--mesh-level", "3"}},
  };
  for (int threads : {1, 2}) {
    for (const Variant& v : variants) {
      std::vector<std::string> args = {"ct2dem-shape",
                                       labels_path.string(),
                                       "-o",
                                       (out / "throughput_shapes.h5").string(),
                                       "--threads",
                                       std::to_string(threads),
                                       "--progress=none",
                                       "-q",
                                       "--keep-border"};
      args.insert(args.end(), v.args.begin(), v.args.end());
      std::vector<char*> argv;
      for (auto& a : args) argv.push_back(a.data());
      argv.push_back(nullptr);
      const double t0 = Now();
      const std::clock_t c0 = std::clock();
      const int rc = RunMain("shape", static_cast<int>(args.size()), argv.data(), RunShape);
      const double s = Now() - t0;
      const double cpu = static_cast<double>(std::clock() - c0) / CLOCKS_PER_SEC;
      const double n = static_cast<double>(grain_count);
      csv << fmt::format("{},{},{},{:.3f},{:.1f},{:.3f},{:.1f}\n", threads, v.name, grain_count, s,
                         n / s, cpu, n / cpu);
      fmt::print(stderr,
                 "threads {} {}: rc {} {} grains in {:.2f} s = {:.0f} grains/s ({:.2f} CPU s, "
                 "{:.0f} grains per CPU s)\n",
                 threads, v.name, rc, grain_count, s, n / s, cpu, n / cpu);
    }
  }
  if (!std::getenv("SHAPE_BENCH_KEEP")) {
    fs::remove(labels_path);
    fs::remove(out / "throughput_shapes.h5");
  }
}

// The per-grain kernel alone — what the goal names: ray casting + SH fit + mesh +
// descriptors (FitGrain on a box already in memory; no HDF5, no box cut, no writing), over 384
// sand-like grains 30 voxels across in 44³ grey + label boxes (96 distinct boxes, each fitted 4
// times, so the boxes stay in memory), L = 20, on 1 and 2 threads, 3 repeats each.
void Kernel(const fs::path& out) {
  std::mt19937_64 rng(2027);
  const std::array<uint64_t, 3> shape{44, 44, 44};
  constexpr int kDistinct = 96, kGrains = 384, kRepeats = 3;
  std::vector<GrainBox> boxes;
  for (int k = 0; k < kDistinct; ++k) {
    testing::SyntheticGrain g;
    g.coefficients = TruthCoefficients(15.0, rng);
    g.coefficients.resize(static_cast<size_t>(sh::CoefficientCount(16)));  // as Throughput
    std::uniform_real_distribution<double> jitter(-0.5, 0.5);
    g.centre = {21.5 + jitter(rng), 21.5 + jitter(rng), 21.5 + jitter(rng)};
    g.rotation = RandomRotation(rng);
    std::vector<float> gray;
    const auto labels = testing::Rasterize(shape, {g}, &gray);
    boxes.push_back(MakeBox(shape, labels, &gray, 1));
  }
  const FitOptions opt;  // L = 20, mesh level 4, hull level 3
  TransformCache cache;
  FitGrain(boxes[0], opt, cache);  // builds the transforms and mesh tables once
  const bool exists = fs::exists(out / "kernel.csv");
  std::ofstream csv(out / "kernel.csv", std::ios::app);
  if (!exists)
    csv << "threads,repeat,grains,wall_s,cpu_s,grains_per_second,grains_per_cpu_second\n";
  for (int threads : {1, 2}) {
    std::vector<double> walls, cpus;
    for (int rep = 0; rep < kRepeats; ++rep) {
      std::vector<GrainFit> fits(kGrains);  // kept, as the command keeps every record
      const double t0 = Now();
      const std::clock_t c0 = std::clock();
#pragma omp parallel for num_threads(threads) schedule(dynamic, 1)
      for (int i = 0; i < kGrains; ++i) {
        fits[static_cast<size_t>(i)] =
            FitGrain(boxes[static_cast<size_t>(i % kDistinct)], opt, cache);
      }
      const double wall = Now() - t0;
      const double cpu = static_cast<double>(std::clock() - c0) / CLOCKS_PER_SEC;
      walls.push_back(wall);
      cpus.push_back(cpu);
      csv << fmt::format("{},{},{},{:.3f},{:.3f},{:.1f},{:.1f}\n", threads, rep, kGrains, wall, cpu,
                         kGrains / wall, kGrains / cpu);
    }
    fmt::print(stderr,
               "kernel, {} thread(s): median {:.3f} s wall = {:.0f} grains/s; median {:.3f} CPU s "
               "= {:.0f} grains per CPU-s\n",
               threads, Median(walls), kGrains / Median(walls), Median(cpus),
               kGrains / Median(cpus));
  }
}

// ---- Numerical stress (issue 9), larger versions of tests/shape/stress_test.cc ----------------

// One row of stress.csv: a case, its parameter, what happened and the error against its bound.
struct StressRow {
  std::string test, param, outcome;  // outcome: ok | refused | FAIL (…)
  double error = NAN, bound = NAN;
  std::string note;
};

void WriteStress(const fs::path& out, const std::vector<StressRow>& rows) {
  std::ofstream csv(out / "stress.csv");
  csv << "test,param,outcome,error,bound,note\n";
  int fails = 0;
  for (const StressRow& r : rows) {
    csv << fmt::format("{},{},{},{:.4g},{:.4g},{}\n", r.test, r.param, r.outcome, r.error, r.bound,
                       r.note);
    if (r.outcome.rfind("FAIL", 0) == 0) ++fails;
  }
  fmt::print(stderr, "stress: {} rows, {} failures\n", rows.size(), fails);
}

double CoefficientRms(const std::vector<double>& a, const std::vector<double>& b) {
  double e = 0;
  for (size_t k = 0; k < std::max(a.size(), b.size()); ++k) {
    const double d = (k < a.size() ? a[k] : 0.0) - (k < b.size() ? b[k] : 0.0);
    e += d * d;
  }
  return std::sqrt(e / (4 * std::numbers::pi));
}

// Runs the whole command on `labels` and reads shapes.h5 back; every number of every record
// must be finite (RequireFinite on what was written, not on what was in memory). Returns the
// records by grain id; `rc` receives the exit code.
std::map<uint32_t, ShapeRecord> RunAndReadBack(const fs::path& labels, const fs::path& shapes,
                                               std::vector<std::string> extra, int& rc,
                                               std::string& problem) {
  std::vector<std::string> args = {
      "ct2dem-shape", labels.string(), "-o",         shapes.string(), "--progress=none",
      "-q",           "--keep-border", "--skip-bad", "--threads",     "2"};
  args.insert(args.end(), extra.begin(), extra.end());
  std::vector<char*> argv;
  for (auto& a : args) argv.push_back(a.data());
  argv.push_back(nullptr);
  rc = RunMain("shape", static_cast<int>(args.size()), argv.data(), RunShape);
  std::map<uint32_t, ShapeRecord> by_id;
  if (rc != 0) return by_id;
  h5::File f = OpenShapesFile(shapes);
  for (ShapeRecord& r : ReadShapes(f)) {
    try {
      RequireFinite(r);
    } catch (const Error& e) {
      problem = e.what();
    }
    by_id[r.id] = std::move(r);
  }
  const auto vv = table::Read<double>(f.OpenGroup("grains"), "volume_vs_voxels");
  for (double v : vv) {
    if (!std::isfinite(v)) problem = "non-finite /grains/volume_vs_voxels in the file";
  }
  return by_id;
}

void StressNoisyTransform(std::vector<StressRow>& rows) {
  // Predicted error of a transform fit of white noise σ: ≈ σ/√4.5 ≈ 0.47 σ (see the CI test);
  // bound 0.3–0.7 σ for every realisation. Unweighted least squares on the same samples weighs
  // the noise differently from the quadrature, so its error differs by a few per cent from one
  // realisation to the next (2 % for the CI test's seed; 3.5 % seen here at L = 10, where only
  // 121 coefficients average the noise): bound 5 % (L ≤ 30).
  std::mt19937_64 rng(91);
  for (int degree : {10, 30, 60, 100, 150}) {
    FitOptions opt;
    const ShTransform t(degree, opt.RingsFor(degree));
    for (double sigma : {1e-3, 1e-2, 1e-1}) {
      std::vector<double> ratios;
      bool finite = true;
      double ls_dev = 0;
      for (int rep = 0; rep < 10; ++rep) {
        const auto truth = testing::RandomGrainCoefficients(degree, 1.0, 0.1, rng());
        std::vector<double> r = t.Synthesize(truth);
        std::normal_distribution<double> noise(0, sigma);
        for (double& v : r) v += noise(rng);
        const auto c = t.Analyze(r);
        for (double v : c) finite = finite && std::isfinite(v);
        const double err = CoefficientRms(c, truth);
        ratios.push_back(err / sigma);
        if (degree <= 30 && rep < 2) {
          std::vector<double> th, ph;
          for (int i = 0; i < t.n_theta(); ++i)
            for (int j = 0; j < t.n_phi(); ++j) {
              th.push_back(t.theta(i));
              ph.push_back(t.phi(j));
            }
          const auto cl = FitLeastSquares(degree, th, ph, r, 0.0);
          ls_dev = std::max(ls_dev, std::abs(CoefficientRms(cl, truth) / err - 1.0));
        }
      }
      const double lo = *std::min_element(ratios.begin(), ratios.end());
      const double hi = *std::max_element(ratios.begin(), ratios.end());
      const bool ok = finite && lo > 0.3 && hi < 0.7 && ls_dev < 0.05;
      rows.push_back({"noisy_transform", fmt::format("L={} sigma={:g}", degree, sigma),
                      ok ? "ok" : "FAIL", hi, 0.7,
                      fmt::format("error/sigma {:.3f}..{:.3f} (10 runs){}", lo, hi,
                                  degree <= 30 ? fmt::format("; LS deviation {:.4f}", ls_dev)
                                               : std::string())});
      fmt::print(stderr, "noisy transform L={} σ={:g}: {:.3f}..{:.3f}\n", degree, sigma, lo, hi);
    }
  }
}

// 27 sand-like grains (30 voxels across) in a grey volume with Gaussian noise of σ_n (contrast
// 1, so SNR = 1/σ_n), labels exact: the sub-voxel surface comes from noisy grey values.
void StressNoisyGrains(const fs::path& out, std::vector<StressRow>& rows) {
  std::mt19937_64 rng(5);
  // Cells wide enough for the long semi-axis: ≈ 15 / (b c)^(1/3) · 1.08, at most ≈ 23 voxels
  // for the flattest truth (b = 0.7, c = 0.49).
  const int cell = 50, per = 3;
  const std::array<uint64_t, 3> shape{per * cell, per * cell, per * cell};
  std::vector<testing::SyntheticGrain> grains;
  std::map<uint32_t, std::pair<double, double>> truth;  // volume m³, sphericity
  uint32_t id = 1;
  for (int z = 0; z < per; ++z)
    for (int y = 0; y < per; ++y)
      for (int x = 0; x < per; ++x) {
        testing::SyntheticGrain g;
        g.id = id++;
        g.coefficients = TruthCoefficients(15.0, rng);
        std::uniform_real_distribution<double> jitter(-0.5, 0.5);
        g.centre = {x * cell + 24.5 + jitter(rng), y * cell + 24.5 + jitter(rng),
                    z * cell + 24.5 + jitter(rng)};
        g.rotation = RandomRotation(rng);
        const auto m = sh::MeasureSurface(30, g.coefficients);
        truth[g.id] = {m.volume * std::pow(kVoxel, 3),
                       std::cbrt(36 * std::numbers::pi * m.volume * m.volume) / m.area};
        grains.push_back(std::move(g));
      }
  std::vector<float> clean;
  const auto labels = testing::Rasterize(shape, grains, &clean);
  struct Level {
    double sigma_n, vol_bound, sph_bound;
    std::vector<std::string> args;
  };
  // Bounds: the 1 % / 0.02 down to SNR 5; looser below (stated, not tuned to pass).
  const std::vector<Level> levels = {{0.0, 0.01, 0.02, {}},
                                     {0.05, 0.01, 0.02, {}},
                                     {0.1, 0.01, 0.02, {}},
                                     {0.2, 0.01, 0.02, {}},
                                     {0.35, 0.03, 0.05, {}},
                                     {0.5, 0.05, 0.1, {}},
                                     {0.5, 0.03, 0.05, {"--smoothing", "1.5"}}};
  for (const Level& lv : levels) {
    std::vector<float> gray = clean;
    std::normal_distribution<double> noise(0, lv.sigma_n);
    if (lv.sigma_n > 0)
      for (float& v : gray) v += static_cast<float>(noise(rng));
    const fs::path lp = out / "stress_noise_labels.h5", sp = out / "stress_noise_shapes.h5";
    testing::WriteLabels(lp, shape, labels, kVoxel, &gray);
    int rc = 0;
    std::string problem;
    const auto got = RunAndReadBack(lp, sp, lv.args, rc, problem);
    double worst_v = 0, worst_s = 0;
    int non_star = 0;
    for (const auto& [gid, rec] : got) {
      worst_v = std::max(worst_v, std::abs(rec.volume / truth[gid].first - 1));
      worst_s = std::max(worst_s, std::abs(rec.sphericity - truth[gid].second));
      non_star += rec.star_shaped ? 0 : 1;
    }
    const int refused = static_cast<int>(grains.size() - got.size());
    const bool ok =
        rc == 0 && problem.empty() && worst_v <= lv.vol_bound && worst_s <= lv.sph_bound;
    std::string param = fmt::format(
        "SNR={}", lv.sigma_n > 0 ? fmt::format("{:.1f}", 1 / lv.sigma_n) : std::string("inf"));
    for (const auto& a : lv.args) param += " " + a;
    rows.push_back({"noisy_grey_grains", param,
                    ok ? "ok" : fmt::format("FAIL (rc {} {})", rc, problem), worst_v, lv.vol_bound,
                    fmt::format("worst |volume err| {:.4f} (bound {}); worst |sphericity err| "
                                "{:.4f} (bound {}); {} of {} fitted; {} flagged non-star",
                                worst_v, lv.vol_bound, worst_s, lv.sph_bound, got.size(),
                                grains.size(), non_star)});
    fmt::print(stderr, "noisy grains {}: vol {:.4f} sph {:.4f} fitted {} non-star {} refused {}\n",
               param, worst_v, worst_s, got.size(), non_star, refused);
    fs::remove(lp);
    fs::remove(sp);
  }
}

// Degree-100 surfaces from mild to wild (60 of them), straight through FinishRecord at mesh
// level 5; and 8 grains of 64 voxels across fitted at --degree 100 by the whole command.
void StressDegree100(const fs::path& out, std::vector<StressRow>& rows) {
  int ok = 0, refused = 0, bad = 0;
  double worst_mesh = 0;
  for (int k = 0; k < 10; ++k) {
    const double amplitude = 0.05 * std::pow(2.0, k);  // 0.05 … 25.6
    int k_ok = 0, k_ref = 0;
    for (uint64_t seed = 1; seed <= 6; ++seed) {
      ShapeRecord rec;
      rec.id = static_cast<uint32_t>(100 * k + seed);
      rec.degree = 100;
      rec.coefficients = testing::RandomGrainCoefficients(100, 1e-4, amplitude, 1000 * k + seed);
      FitOptions opt;
      opt.mesh_level = 5;
      TransformCache cache;
      try {
        FinishRecord(rec, opt, cache);
        ++k_ok;
        const double dm = std::abs(MeshVolume(rec.mesh) / rec.volume - 1);
        if (amplitude <= 0.2) worst_mesh = std::max(worst_mesh, dm);
        if (!(rec.sphericity > 0 && rec.sphericity <= 1 + 1e-9) || (amplitude <= 0.2 && dm > 0.01))
          ++bad;
      } catch (const NumericalError& e) {
        ++k_ref;
        if (std::string(e.what()).find("grain " + std::to_string(rec.id)) == std::string::npos)
          ++bad;
      }
    }
    ok += k_ok;
    refused += k_ref;
    rows.push_back({"degree100_surface", fmt::format("amplitude={:g}", amplitude),
                    fmt::format("ok {} / refused {}", k_ok, k_ref), NAN, NAN, ""});
  }
  rows.push_back({"degree100_surface", "all 60", bad == 0 ? "ok" : "FAIL", worst_mesh, 0.01,
                  fmt::format("{} fitted, {} refused with a NumericalError naming the grain; worst "
                              "mesh-vs-quadrature volume {:.5f} for amplitude <= 0.2",
                              ok, refused, worst_mesh)});
  fmt::print(stderr, "degree 100 surfaces: {} ok, {} refused, {} bad\n", ok, refused, bad);

  std::mt19937_64 rng(12);
  // R = 32 voxels (degree 100 needs R ≥ 101/√(4π) ≈ 28.5); the long semi-axis reaches
  // ≈ 32 / 0.8 · 1.08 ≈ 43 voxels (up to 49 for the flattest truth), hence cells of 104.
  const int cell = 104, per = 2;
  const std::array<uint64_t, 3> shape{per * cell, per * cell, per * cell};
  std::vector<testing::SyntheticGrain> grains;
  std::map<uint32_t, std::pair<double, double>> truth;
  uint32_t id = 1;
  for (int z = 0; z < per; ++z)
    for (int y = 0; y < per; ++y)
      for (int x = 0; x < per; ++x) {
        testing::SyntheticGrain g;
        g.id = id++;
        g.coefficients = TruthCoefficients(32.0, rng);
        g.centre = {x * cell + 51.5, y * cell + 51.5, z * cell + 51.5};
        g.rotation = RandomRotation(rng);
        const auto m = sh::MeasureSurface(30, g.coefficients);
        truth[g.id] = {m.volume * std::pow(kVoxel, 3),
                       std::cbrt(36 * std::numbers::pi * m.volume * m.volume) / m.area};
        grains.push_back(std::move(g));
      }
  std::vector<float> gray;
  const auto labels = testing::Rasterize(shape, grains, &gray);
  const fs::path lp = out / "stress_l100_labels.h5", sp = out / "stress_l100_shapes.h5";
  testing::WriteLabels(lp, shape, labels, kVoxel, &gray);
  struct Variant {
    std::string name;
    std::vector<std::string> args;
    double vol_bound, sph_bound;
  };
  for (const Variant& v :
       {Variant{"--degree 100", {"--degree", "100"}, 0.01, 0.05},
        Variant{
            "--degree 100 --mesh-level 5", {"--degree", "100", "--mesh-level", "5"}, 0.01, 0.05},
        Variant{"--target-error 0.1 --max-degree 100",
                {"--target-error", "0.1", "--max-degree", "100"},
                0.01,
                0.02}}) {
    int rc = 0;
    std::string problem;
    const auto got = RunAndReadBack(lp, sp, v.args, rc, problem);
    double worst_v = 0, worst_s = 0;
    int max_degree = 0;
    for (const auto& [gid, rec] : got) {
      worst_v = std::max(worst_v, std::abs(rec.volume / truth[gid].first - 1));
      worst_s = std::max(worst_s, std::abs(rec.sphericity - truth[gid].second));
      max_degree = std::max(max_degree, rec.degree);
    }
    const bool good =
        rc == 0 && problem.empty() && worst_v <= v.vol_bound && worst_s <= v.sph_bound;
    rows.push_back({"degree100_grains", v.name,
                    good ? "ok" : fmt::format("FAIL (rc {} {})", rc, problem), worst_v, v.vol_bound,
                    fmt::format("8 grains 64 voxels across (grey): {} fitted (largest degree {}), "
                                "worst |volume err| {:.4f}, worst |sphericity err| {:.4f} (bound "
                                "{})",
                                got.size(), max_degree, worst_v, worst_s, v.sph_bound)});
    fmt::print(stderr, "degree 100 grains {}: fitted {} vol {:.4f} sph {:.4f}\n", v.name,
               got.size(), worst_v, worst_s);
  }
  fs::remove(lp);
  fs::remove(sp);
}

// Balls of radius R with an undercut slot (narrow mouth, wide pocket) of growing depth, as in the
// CI test but for three sizes and two mouth widths, 42 grains: each is fitted with finite numbers
// (star-shaped without a resolved overhang, flagged non-star once the pocket hides from the
// centre, SH volume within 5 % of the voxels) or refused with a NumericalError naming it; the
// whole command on all of them with --skip-bad writes a file without a non-finite number.
void StressNearNonStar(const fs::path& out, std::vector<StressRow>& rows) {
  int fitted = 0, refused = 0, flagged = 0, bad = 0;
  const int cell_pad = 6;
  // All grains side by side in one volume for the whole-command run.
  std::vector<std::tuple<double, double, int>> cases;
  for (double radius : {12.0, 18.0, 24.0})
    for (double mouth : {1.5, 2.5})
      for (int depth = 0; depth <= 6; ++depth) cases.emplace_back(radius, mouth, depth);
  const int cell = 2 * 24 + 2 * cell_pad;
  const int nx = 7, ny = 6;
  const std::array<uint64_t, 3> shape{static_cast<uint64_t>(cell), static_cast<uint64_t>(ny * cell),
                                      static_cast<uint64_t>(nx * cell)};
  std::vector<uint32_t> all(shape[0] * shape[1] * shape[2], 0);
  for (size_t ci = 0; ci < cases.size(); ++ci) {
    const auto [radius, mouth, depth] = cases[ci];
    const auto id = static_cast<uint32_t>(ci + 1);
    const int n = static_cast<int>(2 * radius) + 2 * cell_pad;
    const double c0 = 0.5 * (n - 1);
    const double tip = radius - 1 - 0.5 * radius / 6.0 * depth;  // depth 6 reaches half-way in
    std::vector<uint32_t> labels(static_cast<size_t>(n) * n * n, 0);
    for (int z = 0; z < n; ++z)
      for (int y = 0; y < n; ++y)
        for (int x = 0; x < n; ++x) {
          const double dx = x - c0, dy = y - c0, dz = z - c0;
          const bool ball = dx * dx + dy * dy + dz * dz <= radius * radius;
          const double half = 0.45 * radius;
          const bool mouth_cut = dx > tip + 3 && std::abs(dy) < mouth && std::abs(dz) < half;
          const bool pocket =
              dx > tip && dx <= tip + 3 && std::abs(dy) < mouth + 3 && std::abs(dz) < half;
          if (ball && !(depth > 0 && (mouth_cut || pocket))) {
            labels[(static_cast<size_t>(z) * n + y) * n + x] = id;
            const size_t gx = static_cast<size_t>(ci % nx) * cell + x,
                         gy = static_cast<size_t>(ci / nx) * cell + y, gz = static_cast<size_t>(z);
            all[(gz * shape[1] + gy) * shape[2] + gx] = id;
          }
        }
    GrainBox box;
    box.id = id;
    box.size = {n, n, n};
    box.labels = std::move(labels);
    box.voxel_size = {kVoxel, kVoxel, kVoxel};
    TransformCache cache;
    const std::string param = fmt::format("R={} mouth={} depth={}", radius, mouth, depth);
    try {
      const GrainFit f = FitGrain(box, FitOptions{}, cache);
      RequireFinite(f.record);
      ++fitted;
      flagged += f.record.star_shaped ? 0 : 1;
      const bool good =
          std::abs(f.info.volume_vs_voxels) < 0.05 &&
          (depth > 0 || (f.record.star_shaped && std::abs(f.info.volume_vs_voxels) < 0.01));
      if (!good) ++bad;
      rows.push_back({"near_non_star", param, good ? "ok" : "FAIL",
                      std::abs(f.info.volume_vs_voxels), depth > 0 ? 0.05 : 0.01,
                      fmt::format("{}; {} rays with > 1 crossing; SH vs voxel volume {:+.4f}",
                                  f.record.star_shaped ? "star-shaped" : "flagged non-star",
                                  f.info.multi_crossing_rays, f.info.volume_vs_voxels)});
    } catch (const NumericalError& e) {
      ++refused;
      const bool named =
          std::string(e.what()).find("grain " + std::to_string(id)) != std::string::npos;
      if (!named || depth == 0) ++bad;
      std::string msg = e.what();
      std::replace(msg.begin(), msg.end(), ',', ';');
      rows.push_back(
          {"near_non_star", param, named && depth > 0 ? "refused" : "FAIL", NAN, NAN, msg});
    }
  }
  const fs::path lp = out / "stress_slot_labels.h5", sp = out / "stress_slot_shapes.h5";
  testing::WriteLabels(lp, shape, all, kVoxel);
  int rc = 0;
  std::string problem;
  const auto got = RunAndReadBack(lp, sp, {}, rc, problem);
  const bool file_ok = rc == 0 && problem.empty() && static_cast<int>(got.size()) == fitted;
  rows.push_back({"near_non_star", "whole command --skip-bad", file_ok ? "ok" : "FAIL", NAN, NAN,
                  fmt::format("{} of {} grains written (FitGrain alone fitted {}; {} refused; {} "
                              "flagged non-star); every number in shapes.h5 finite: {}",
                              got.size(), cases.size(), fitted, refused, flagged,
                              problem.empty() ? "yes" : problem)});
  fmt::print(stderr, "near-non-star: fitted {} refused {} flagged {} bad {}; file {}\n", fitted,
             refused, flagged, bad, file_ok ? "ok" : "FAIL");
  fs::remove(lp);
  fs::remove(sp);
}

}  // namespace

int main(int argc, char** argv) {
  const char* usage =
      "usage: shape_bench OUT_DIR [--quick] [--tradeoff-csv FILE]\n"
      "       shape_bench OUT_DIR --profile|--evaluator|--hull|--throughput|--throughput-full|"
      "--stress|--kernel|--throughput-large\n";
  if (argc < 2 || argv[1][0] == '-') {
    fmt::print(stderr, "{}", usage);
    return 2;
  }
  const fs::path out = argv[1];
  std::string mode;
  bool quick = false;
  fs::path tradeoff_csv;
  for (int i = 2; i < argc; ++i) {
    const std::string a = argv[i];
    if (a == "--quick") {
      quick = true;
    } else if (a == "--tradeoff-csv" && i + 1 < argc) {
      tradeoff_csv = argv[++i];
    } else if (a == "--profile" || a == "--evaluator" || a == "--hull" || a == "--throughput" ||
               a == "--throughput-full" || a == "--stress" || a == "--kernel" ||
               a == "--throughput-large") {
      mode = a;
    } else {
      fmt::print(stderr, "shape_bench: unknown or incomplete option '{}'\n{}", a, usage);
      return 2;
    }
  }
  fs::create_directories(out);
  SetLogLevel(LogLevel::kError);
  KeepFreedMemoryForReuse();  // as RunShape does
  omp_set_num_threads(1);
  if (mode == "--profile") {
    FitOptions opt;
    Profile(out, 12, opt, "default");
    return 0;
  }
  if (mode == "--stress") {
    std::vector<StressRow> rows;
    StressNoisyTransform(rows);
    StressNoisyGrains(out, rows);
    StressDegree100(out, rows);
    StressNearNonStar(out, rows);
    WriteStress(out, rows);
    return 0;
  }
  if (mode == "--kernel") {
    Kernel(out);
    return 0;
  }
  if (mode == "--throughput-large") {
    const char* exe = std::getenv("SHAPE_BENCH_EXE");
    const char* reps = std::getenv("SHAPE_BENCH_REPEATS");
    ThroughputLarge(
        out, exe ? fs::path(exe) : fs::absolute(fs::path(argv[0])).parent_path() / "ct2dem-shape",
        reps ? std::max(1, std::atoi(reps)) : 3);
    return 0;
  }
  if (mode == "--evaluator") {
    EvaluatorBench(out);
    return 0;
  }
  if (mode == "--hull") {
    HullError(out, 12);
    return 0;
  }
  if (mode == "--throughput" || mode == "--throughput-full") {
    if (mode == "--throughput") {
      Throughput(out, 4, 4, 2);  // 32 grains
    } else {
      Throughput(out, 8, 8, 6);  // 384 grains
    }
    return 0;
  }
  std::vector<TradeoffRow> rows;
  ErrorVsDegree(out, quick ? 3 : 12, &rows);
  if (!tradeoff_csv.empty()) {
    // Written as soon as the sweep is done, to a temporary name renamed when complete.
    if (tradeoff_csv.has_parent_path()) fs::create_directories(tradeoff_csv.parent_path());
    const fs::path tmp = tradeoff_csv.string() + ".tmp";
    {
      std::ofstream f(tmp);
      f << "stage,case,knob,knob_value,error_name,error,error_unit,time_s,time_kind,threads,"
           "repeats\n";
      for (const TradeoffRow& r : rows) {
        f << fmt::format("shape,{},degree,{},{},{:.6g},{},{:.6g},cpu,1,{}\n", r.case_name, r.degree,
                         r.error_name, r.error, r.error_unit, r.time_s, r.repeats);
      }
      if (!f) {
        fmt::print(stderr, "shape_bench: cannot write {}\n", tmp.string());
        return 1;
      }
    }
    fs::rename(tmp, tradeoff_csv);
  }
  TransformVsLeastSquares(out, quick);
  if (quick) {
    Throughput(out, 4, 4, 2);
  } else {
    Throughput(out, 8, 8, 6);
  }
  return 0;
}
