// Throughput of the DEM engine on the scenes of /work/shared/peers (gen_scenes.py): (a) an FCC
// agglomerate of ~N bonded balls crushed between two platens, (b) a bed of 20,000 balls under
// gravity compressed by a lid. Same material and numerics as the peers: r = 1e-4 m,
// ρ = 2650 kg/m³, k_n = 1e5 N/m, k_s = 0.5 k_n, μ = 0.5, Δt = 5e-8 s, bond strength 0.1 N.
// Prints one JSON line per run.
//
//   bench_dem agg [N=10000] [steps=2000] [threads=1]
//   bench_dem bed [prep_steps=27000] [steps=2500] [threads=1]
//   bench_dem tradeoff [--quick] [--tradeoff-csv FILE] [--plot PNG]
//     crushing strength of a sphere agglomerate against resolution (balls per diameter) and
//     time-step factor; CSV as bench/TRADEOFF.md, one JSON line per run on stdout.
#include <fmt/format.h>
#include <omp.h>
#include <sys/resource.h>

#include <chrono>
#include <cmath>
#include <cstdlib>
#include <cstring>
#include <ctime>
#include <fstream>
#include <map>
#include <random>
#include <sstream>
#include <string>
#include <vector>

#include "core/cli.h"
#include "core/error.h"
#include "dem/crush.h"
#include "dem/engine.h"
#include "tests/dem/agglomerate_fixture.h"
#ifdef CT2DEM_BENCH_HAVE_PLOT
#include "core/plot.h"
#endif

using namespace ct2dem::dem;

namespace {

constexpr double kR = 1e-4, kRho = 2650, kKn = 1e5, kDt = 5e-8, kMu = 0.5;

// Linear model: k_n = E* π r̄²/(r_i + r_j) = E* π r/2 for equal balls → E* = 2 k_n/(π r).
ContactParams PeerContact(double restitution) {
  ContactParams c;
  c.model = ContactModel::kLinear;
  c.modulus = 2 * kKn / (M_PI * kR);
  c.stiffness_ratio = 2.0;
  c.friction = kMu;
  c.restitution = restitution;
  return c;
}

double CpuSeconds() {
  timespec t{};
  clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &t);
  return static_cast<double>(t.tv_sec) + 1e-9 * static_cast<double>(t.tv_nsec);
}

double PeakRssMb() {
  rusage u{};
  getrusage(RUSAGE_SELF, &u);
  return static_cast<double>(u.ru_maxrss) / 1024.0;
}

// FNV-1a over the bits of every position and velocity: equal hashes for 1 and 2 threads check
// that the engine's results do not depend on the thread count on the full-size scenes.
std::string StateHash(const Engine& e) {
  uint64_t h = 1469598103934665603ull;
  auto add = [&](double v) {
    uint64_t bits;
    std::memcpy(&bits, &v, sizeof bits);
    for (int k = 0; k < 8; ++k) {
      h ^= (bits >> (8 * k)) & 0xff;
      h *= 1099511628211ull;
    }
  };
  for (size_t i = 0; i < e.num_balls(); ++i) {
    for (int k = 0; k < 3; ++k) {
      add(e.positions()[i][k]);
      add(e.velocities()[i][k]);
    }
  }
  return fmt::format("{:016x}", h);
}

Vec3 Rotate(Vec3 p) {
  const double a = 17 * M_PI / 180, b = 29 * M_PI / 180, c = 41 * M_PI / 180;
  double y = p.y * std::cos(c) - p.z * std::sin(c), z = p.y * std::sin(c) + p.z * std::cos(c);
  p.y = y;
  p.z = z;
  double x = p.x * std::cos(b) + p.z * std::sin(b);
  z = -p.x * std::sin(b) + p.z * std::cos(b);
  p.x = x;
  p.z = z;
  x = p.x * std::cos(a) - p.y * std::sin(a);
  y = p.x * std::sin(a) + p.y * std::cos(a);
  return {x, y, p.z};
}

std::vector<std::array<int, 3>> FccBall(double rc) {
  const double a = 2 * std::sqrt(2.0) * kR;
  const int n = static_cast<int>(rc / a) + 2;
  std::vector<std::array<int, 3>> pts;
  const int basis[4][3] = {{0, 0, 0}, {1, 1, 0}, {1, 0, 1}, {0, 1, 1}};
  for (int k = -n; k <= n; ++k) {
    for (int j = -n; j <= n; ++j) {
      for (int i = -n; i <= n; ++i) {
        for (const auto& b : basis) {
          const std::array<int, 3> h{2 * i + b[0], 2 * j + b[1], 2 * k + b[2]};
          const double x = h[0] * a / 2, y = h[1] * a / 2, z = h[2] * a / 2;
          if (x * x + y * y + z * z <= rc * rc * (1 + 1e-12)) pts.push_back(h);
        }
      }
    }
  }
  return pts;
}

int Agg(int target, int64_t steps, int threads) {
  double rc = 2 * kR, best_rc = rc;
  size_t best = 0;
  for (;; rc += 0.05 * kR) {
    const size_t c = FccBall(rc).size();
    if (best == 0 ||
        std::abs(static_cast<double>(c) - target) < std::abs(static_cast<double>(best) - target)) {
      best = c;
      best_rc = rc;
    }
    if (c > 1.1 * target) break;
  }
  const auto pts = FccBall(best_rc);
  EngineOptions o;
  o.time_step = kDt;
  o.allow_supercritical = true;  // the peers' step; our √(m/Σk) bound is conservative
  o.local_damping = 0;           // the peers run undamped
  o.skin = 0.4;
  // CT2DEM_BENCH_ENERGY=1: track friction/dashpot/damping work as the oedometer does (not the
  // peers' work; for the cost of energy tracking, bench/dem/RESULTS.md).
  const char* energy_env = std::getenv("CT2DEM_BENCH_ENERGY");
  o.track_energy = energy_env != nullptr && std::string(energy_env) == "1";
  BondParams bp;
  bp.modulus = 2 * kKn / (M_PI * kR);  // k̄n Ā = Ē/(2r) π r² = k_n
  bp.stiffness_ratio = 2.0;
  bp.tensile.mean = 0.1 / (M_PI * kR * kR);  // 0.1 N over Ā
  bp.shear.mean = 0.1 / (M_PI * kR * kR);
  Engine e(PeerContact(1.0), bp, o);
  const double a = 2 * std::sqrt(2.0) * kR;
  double zmin = 1e9, zmax = -1e9;
  for (const auto& h : pts) {
    const Vec3 x = Rotate({h[0] * a / 2, h[1] * a / 2, h[2] * a / 2});
    e.AddBall(x, kR, kRho);
    zmin = std::min(zmin, x.z - kR);
    zmax = std::max(zmax, x.z + kR);
  }
  for (uint32_t i = 0; i < pts.size(); ++i) {
    for (uint32_t j = i + 1; j < pts.size(); ++j) {
      const int dx = pts[i][0] - pts[j][0], dy = pts[i][1] - pts[j][1], dz = pts[i][2] - pts[j][2];
      if (dx * dx + dy * dy + dz * dz == 2 && std::abs(dz) <= 1) e.AddBond(i, j);
    }
  }
  PlaneWall bot, top;
  // The peers' platens have k_n = 1e5 N/m; ct2dem's wall contact is E* π r = 2 k_n at factor 1.
  bot.stiffness_factor = top.stiffness_factor = 0.5;
  bot.point = {0, 0, zmin - 1e-12};
  bot.velocity = {0, 0, 0.2};
  top.point = {0, 0, zmax + 1e-12};
  top.normal = {0, 0, -1};
  top.velocity = {0, 0, -0.2};
  e.AddPlane(bot);
  e.AddPlane(top);
  omp_set_num_threads(threads);
  e.Initialize(1);
  const int64_t bonds0 = static_cast<int64_t>(e.num_bonds());
  double peak = 0;
  int64_t peak_step = 0;
  const auto t0 = std::chrono::steady_clock::now();
  const double c0 = CpuSeconds();
  for (int64_t s = 0; s < steps; s += 10) {
    e.Run(10);
    const double f = e.plane_force(1).z;
    if (f > peak) {
      peak = f;
      peak_step = e.step();
    }
  }
  const double wall = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  const double cpu = CpuSeconds() - c0;
  fmt::print(
      "{{\"code\":\"ct2dem\",\"scene\":\"agg\",\"N\":{},\"steps\":{},\"threads\":{},\"wall_s\":{:."
      "3f},\"cpu_s\":{:.3f},\"ball_steps_per_cpu_s\":{:.4g},"
      "\"ball_steps_per_s\":{:.4g},\"bonds_initial\":{},\"bonds_final\":{},\"contacts\":{},"
      "\"peak_force_top\":{:.5g},\"peak_step\":{},\"first_break_step\":{},\"rebuilds\":{},"
      "\"peak_rss_mb\":{:.1f},\"pairs\":{},\"cross_pairs\":{},\"slabs\":{},\"hash\":\"{}\","
      "\"kernel\":\"{}\",\"track_energy\":{},\"timings\":{}}}\n",
      pts.size(), steps, threads, wall, cpu, static_cast<double>(pts.size()) * steps / cpu,
      static_cast<double>(pts.size()) * steps / wall, bonds0,
      bonds0 - e.broken_tension() - e.broken_shear(), e.CountContacts(), peak, peak_step,
      e.first_break_step(), e.rebuilds(), PeakRssMb(), e.num_pairs(), e.num_cross_pairs(),
      e.num_slabs(), StateHash(e), e.kernel(), o.track_energy, e.timings().ToJson().Dump());
  fmt::print(stderr, "{}", e.timings().Table());
  return 0;
}

// Verlet skin of the bed (fraction of r): CT2DEM_BENCH_SKIN overrides the default.
double BedSkin() {
  const char* e = std::getenv("CT2DEM_BENCH_SKIN");
  return e ? std::atof(e) : 0.4;
}

int Bed(int64_t prep, int64_t steps, int threads, const std::string& data = "",
        const std::string& lid_file = "") {
  const int nx = 20, ny = 20, nz = 50;
  const double sp = 2.1 * kR, jit = 0.04 * kR;
  EngineOptions o;
  o.time_step = kDt;
  o.allow_supercritical = true;  // the peers' step; our √(m/Σk) bound is conservative
  o.local_damping = 0;
  o.skin = BedSkin();
  o.gravity = {0, 0, -9.81};
  o.allow_wall_overlap = !data.empty();  // the peers' dense state has balls overlapping walls
  Engine e(PeerContact(0.5), BondParams{}, o);
  std::mt19937_64 rng(12345);
  std::uniform_real_distribution<double> u(-jit, jit);
  double z_lid = nz * sp;
  std::map<int64_t, std::array<double, 6>> vel;
  if (!data.empty()) {
    // The peers' dense start (LAMMPS write_data, atom_style sphere): "id type d rho x y z ...",
    // then "Velocities": "id vx vy vz wx wy wz".
    std::ifstream in(data);
    std::string line, section;
    std::map<int64_t, Vec3> pos;
    while (std::getline(in, line)) {
      if (line.rfind("Atoms", 0) == 0 || line.rfind("Velocities", 0) == 0) {
        section = line.substr(0, 5);
        continue;
      }
      std::istringstream ls(line);
      int64_t id;
      if (!(ls >> id)) continue;
      if (section == "Atoms") {
        int type;
        double d, rho, x, y, z;
        if (ls >> type >> d >> rho >> x >> y >> z) pos[id] = {x, y, z};
      } else if (section == "Veloc") {
        std::array<double, 6> v{};
        if (ls >> v[0] >> v[1] >> v[2] >> v[3] >> v[4] >> v[5]) vel[id] = v;
      }
    }
    if (pos.empty()) {
      throw ct2dem::InvalidArgument(fmt::format(
          "bench_dem bedfile: {}: no balls read (expected a LAMMPS data file with an Atoms "
          "section, atom_style sphere)",
          data));
    }
    for (const auto& [id, x] : pos) e.AddBall(x, kR, kRho);
    std::ifstream lf(lid_file);
    std::string w1, w2, w3;
    // "variable zlid0 equal <z>"
    if (!(lf >> w1 >> w2 >> w3 >> z_lid) || w1 != "variable" || !std::isfinite(z_lid)) {
      throw ct2dem::InvalidArgument(fmt::format(
          "bench_dem bedfile: {}: expected 'variable zlid0 equal <z>' (the lid height)", lid_file));
    }
  }
  for (int k = 0; k < (data.empty() ? nz : 0); ++k) {
    for (int j = 0; j < ny; ++j) {
      for (int i = 0; i < nx; ++i) {
        e.AddBall({(i + 0.5) * sp + u(rng), (j + 0.5) * sp + u(rng), (k + 0.5) * sp + u(rng)}, kR,
                  kRho);
      }
    }
  }
  const double lx = nx * sp, ly = ny * sp;
  auto plane = [&](Vec3 p, Vec3 n, Vec3 v = {}) {
    PlaneWall w;
    w.stiffness_factor = 0.5;  // the peers' walls have k_n = 1e5 N/m (E* π r = 2 k_n)
    w.point = p;
    w.normal = n;
    w.velocity = v;
    return e.AddPlane(w);
  };
  plane({0, 0, 0}, {1, 0, 0});
  plane({lx, 0, 0}, {-1, 0, 0});
  plane({0, 0, 0}, {0, 1, 0});
  plane({0, ly, 0}, {0, -1, 0});
  plane({0, 0, 0}, {0, 0, 1});
  // The peers' prep compresses the loose lattice at 2 m/s; their measured run (in.bed's default
  // vlid) moves the lid at 0.5 m/s.
  const double v_lid = data.empty() ? 2.0 : 0.5;
  const size_t lid = plane({0, 0, z_lid}, {0, 0, -1}, {0, 0, -v_lid});
  omp_set_num_threads(threads);
  e.Initialize(1);
  if (!vel.empty()) {
    size_t i = 0;
    for (const auto& [id, v] : vel) {
      if (i >= e.num_balls()) break;
      e.mutable_velocities()[i] = {v[0], v[1], v[2]};
      e.mutable_angular_velocities()[i] = {v[3], v[4], v[5]};
      ++i;
    }
  }
  e.Run(prep);       // as the peers' dense start: the lid has compressed the loose lattice
  e.ResetTimings();  // the timed steps only
  const auto t0 = std::chrono::steady_clock::now();
  const double c0 = CpuSeconds();
  e.Run(steps);
  const double wall = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  const double cpu = CpuSeconds() - c0;
  const size_t n = e.num_balls();
  fmt::print(
      "{{\"code\":\"ct2dem\",\"scene\":\"bed\",\"N\":{},\"prep_steps\":{},\"steps\":{},\"threads\":"
      "{},"
      "\"wall_s\":{:.3f},\"cpu_s\":{:.3f},\"ball_steps_per_cpu_s\":{:.4g},"
      "\"ball_steps_per_s\":{:.4g},\"contacts\":{},\"lid_force\":{:.5g},"
      "\"rebuilds\":{},\"peak_rss_mb\":{:.1f},\"pairs\":{},\"cross_pairs\":{},\"slabs\":{},"
      "\"hash\":\"{}\",\"kernel\":\"{}\",\"timings\":{}}}\n",
      n, prep, steps, threads, wall, cpu, static_cast<double>(n) * steps / cpu,
      static_cast<double>(n) * steps / wall, e.CountContacts(), e.plane_force(lid).z, e.rebuilds(),
      PeakRssMb(), e.num_pairs(), e.num_cross_pairs(), e.num_slabs(), StateHash(e), e.kernel(),
      e.timings().ToJson().Dump());
  fmt::print(stderr, "{}", e.timings().Table());
  return 0;
}

// STREAM-like triad a = b + s·c on 3 × 64 MB arrays (well beyond the caches): the sustainable
// memory bandwidth that bounds the engine's passes.
int Stream(int threads) {
  omp_set_num_threads(threads);
  const size_t n = size_t{8} << 20;
  std::vector<double> a(n, 0), b(n, 1), c(n, 2);
  double best = 0;
  for (int rep = 0; rep < 5; ++rep) {
    const auto t0 = std::chrono::steady_clock::now();
#pragma omp parallel for schedule(static)
    for (size_t i = 0; i < n; ++i) a[i] = b[i] + 3.0 * c[i];
    const double t = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    best = std::max(best, 3.0 * 8.0 * static_cast<double>(n) / t / 1e9);
  }
  fmt::print("{{\"code\":\"stream_triad\",\"threads\":{},\"best_GB_per_s\":{:.2f},\"check\":{}}}\n",
             threads, best, a[n / 2]);
  return 0;
}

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
    if (!out) throw std::runtime_error("bench_dem: cannot write " + csv);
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
  const std::string scene = argc > 1 ? argv[1] : "agg";
  if (scene == "tradeoff") {
    bool quick = false;
    std::string csv, png;
    for (int k = 2; k < argc; ++k) {
      const std::string a = argv[k];
      if (a == "--quick") {
        quick = true;
      } else if (a == "--tradeoff-csv" && k + 1 < argc) {
        csv = argv[++k];
      } else if (a == "--plot" && k + 1 < argc) {
        png = argv[++k];
      } else {
        fmt::print(stderr, "bench_dem tradeoff: unknown argument '{}'\n", a);
        return 2;
      }
    }
    return Tradeoff(quick, csv, png);
  }
  auto arg = [&](int k, int64_t def) { return argc > k ? std::atoll(argv[k]) : def; };
  if (scene == "agg")
    return Agg(static_cast<int>(arg(2, 10000)), arg(3, 2000), static_cast<int>(arg(4, 1)));
  if (scene == "stream") return Stream(static_cast<int>(arg(2, 1)));
  if (scene == "bed") return Bed(arg(2, 27000), arg(3, 2500), static_cast<int>(arg(4, 1)));
  // bench_dem bedfile data/bed_dense.lmp data/bed_dense.lid [steps] [threads]
  if (scene == "bedfile" && argc > 3) {
    try {
      // A wrong path must not run an empty bed (it used to run 0 balls and print a result).
      ct2dem::RequireInputFile("bench_dem bedfile <data>", argv[2]);
      ct2dem::RequireInputFile("bench_dem bedfile <lid>", argv[3]);
      return Bed(0, arg(4, 2500), static_cast<int>(arg(5, 1)), argv[2], argv[3]);
    } catch (const ct2dem::InvalidArgument& e) {
      fmt::print(stderr, "{}\n", e.what());
      return 2;
    }
  }
  fmt::print(stderr, "usage: bench_dem agg [N] [steps] [threads] | bed [prep] [steps] [threads]\n");
  return 2;
}
