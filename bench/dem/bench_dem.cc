// Throughput of the DEM engine on the scenes of /work/shared/peers (gen_scenes.py): (a) an FCC
// agglomerate of ~N bonded balls crushed between two platens, (b) a bed of 20,000 balls under
// gravity compressed by a lid. Same material and numerics as the peers: r = 1e-4 m,
// ρ = 2650 kg/m³, k_n = 1e5 N/m, k_s = 0.5 k_n, μ = 0.5, Δt = 5e-8 s, bond strength 0.1 N.
// Prints one JSON line per run.
//
//   bench_dem agg [N=10000] [steps=2000] [threads=1]
//   bench_dem bed [prep_steps=27000] [steps=2500] [threads=1]
//   bench_dem bedfile DATA LID [steps=2500] [threads=1]
//   bench_dem stream [threads=1]
//   bench_dem tradeoff [--quick] [--tradeoff-csv FILE] [--plot PNG]
//     crushing strength of a sphere agglomerate against resolution (balls per diameter) and
//     time-step factor; CSV as bench/TRADEOFF.md, one JSON line per run on stdout. Runs
//     bench_dem_tradeoff (tradeoff_bench.cc) from bench_dem's directory.
//
// The peers are timed as whole processes, so bench_dem's set-up counts: it links only the engine
// (no HDF5, VTK or OpenCV: the crushing scene behind `tradeoff` lives in the other executable),
// and its JSON gives `setup_cpu_s`, the process's CPU time before the timed steps.
#include <fmt/format.h>
#include <omp.h>
#include <sys/resource.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <charconv>
#include <chrono>
#include <cmath>
#include <cstdlib>
#include <cstring>
#include <ctime>
#include <fstream>
#include <random>
#include <string>
#include <vector>

#include "bench/dem/cpu_seconds.h"
#include "core/cli.h"
#include "core/error.h"
#include "dem/engine.h"

using namespace ct2dem::dem;
using ct2dem::bench::CpuSeconds;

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

// Squared distance from the origin of the FCC lattice point h (in units of a/2), m².
double FccDistance2(const std::array<int, 3>& h, double a) {
  const double x = h[0] * a / 2, y = h[1] * a / 2, z = h[2] * a / 2;
  return x * x + y * y + z * z;
}

// The FCC lattice points of the box |i|, |j|, |k| ≤ n cells (it holds every point within n·a of
// the origin), in the order k, j, i, basis: the order of the agglomerate's balls.
std::vector<std::array<int, 3>> FccBox(int n) {
  std::vector<std::array<int, 3>> pts;
  pts.reserve(4 * static_cast<size_t>(2 * n + 1) * (2 * n + 1) * (2 * n + 1));
  const int basis[4][3] = {{0, 0, 0}, {1, 1, 0}, {1, 0, 1}, {0, 1, 1}};
  for (int k = -n; k <= n; ++k) {
    for (int j = -n; j <= n; ++j) {
      for (int i = -n; i <= n; ++i) {
        for (const auto& b : basis) pts.push_back({2 * i + b[0], 2 * j + b[1], 2 * k + b[2]});
      }
    }
  }
  return pts;
}

std::vector<std::array<int, 3>> FccBall(double rc) {
  const double a = 2 * std::sqrt(2.0) * kR;
  std::vector<std::array<int, 3>> pts;
  for (const auto& h : FccBox(static_cast<int>(rc / a) + 2)) {
    if (FccDistance2(h, a) <= rc * rc * (1 + 1e-12)) pts.push_back(h);
  }
  return pts;
}

// The radius whose FCC ball has the count nearest `target`: the first best of rc = 2r, 2.05r, …,
// stopping past 1.1 × target. Counted from the sorted squared distances of one box of points with
// the same comparison as FccBall, so the radius is the one FccBall(rc) at each step would give
// (that took ≈ 440 lattice sweeps for 10,000 balls, ≈ 0.03 CPU s of the set-up).
double FccRadiusNear(int target) {
  const double a = 2 * std::sqrt(2.0) * kR;
  // The sorted box holds every point within n·a of the origin: first sized for 1.1 × target
  // points (4 per a³) plus a margin, grown if the search goes beyond it.
  int n = static_cast<int>(std::cbrt(3 * 1.1 * target / (16 * M_PI))) + 2;
  std::vector<double> d2;
  double rc = 2 * kR, best_rc = rc;
  size_t best = 0;
  for (;; rc += 0.05 * kR) {
    if (d2.empty() || rc * (1 + 1e-6) >= n * a) {
      if (!d2.empty()) n = std::max(2 * n, static_cast<int>(rc / a) + 2);
      d2.clear();
      for (const auto& h : FccBox(n)) d2.push_back(FccDistance2(h, a));
      std::sort(d2.begin(), d2.end());
    }
    const size_t c = static_cast<size_t>(
        std::upper_bound(d2.begin(), d2.end(), rc * rc * (1 + 1e-12)) - d2.begin());
    if (best == 0 ||
        std::abs(static_cast<double>(c) - target) < std::abs(static_cast<double>(best) - target)) {
      best = c;
      best_rc = rc;
    }
    if (c > 1.1 * target) break;
  }
  return best_rc;
}

// Bonds between touching balls of the FCC ball `pts` (lattice offsets (±1, ±1, 0) and its
// permutations), as pairs (i, j), i < j, in the order of the all-pairs loop (i, then j
// ascending), found through a dense grid of the lattice: O(N) instead of O(N²) (the all-pairs
// loop took ≈ 0.05 CPU s for 10,000 balls).
std::vector<std::pair<uint32_t, uint32_t>> FccBonds(const std::vector<std::array<int, 3>>& pts) {
  std::array<int, 3> lo{0, 0, 0}, hi{0, 0, 0};
  for (const auto& h : pts) {
    for (int k = 0; k < 3; ++k) {
      lo[k] = std::min(lo[k], h[k]);
      hi[k] = std::max(hi[k], h[k]);
    }
  }
  const int64_t sx = hi[0] - lo[0] + 1, sy = hi[1] - lo[1] + 1, sz = hi[2] - lo[2] + 1;
  auto cell = [&](int x, int y, int z) -> int64_t {
    if (x < lo[0] || x > hi[0] || y < lo[1] || y > hi[1] || z < lo[2] || z > hi[2]) return -1;
    return (static_cast<int64_t>(z - lo[2]) * sy + (y - lo[1])) * sx + (x - lo[0]);
  };
  std::vector<int64_t> index(static_cast<size_t>(sx * sy * sz), -1);
  for (size_t i = 0; i < pts.size(); ++i) {
    index[static_cast<size_t>(cell(pts[i][0], pts[i][1], pts[i][2]))] = static_cast<int64_t>(i);
  }
  static constexpr int kNeighbour[12][3] = {{1, 1, 0}, {1, -1, 0}, {-1, 1, 0}, {-1, -1, 0},
                                            {1, 0, 1}, {1, 0, -1}, {-1, 0, 1}, {-1, 0, -1},
                                            {0, 1, 1}, {0, 1, -1}, {0, -1, 1}, {0, -1, -1}};
  std::vector<std::pair<uint32_t, uint32_t>> bonds;
  bonds.reserve(pts.size() * 6);
  for (size_t i = 0; i < pts.size(); ++i) {
    uint32_t js[12];  // the neighbours after i, kept ascending (insertion)
    int m = 0;
    for (const auto& d : kNeighbour) {
      const int64_t c = cell(pts[i][0] + d[0], pts[i][1] + d[1], pts[i][2] + d[2]);
      if (c < 0 || index[static_cast<size_t>(c)] <= static_cast<int64_t>(i)) continue;
      const auto j = static_cast<uint32_t>(index[static_cast<size_t>(c)]);
      int p = m++;
      for (; p > 0 && js[p - 1] > j; --p) js[p] = js[p - 1];
      js[p] = j;
    }
    for (int k = 0; k < m; ++k) bonds.emplace_back(static_cast<uint32_t>(i), js[k]);
  }
  return bonds;
}

int Agg(int target, int64_t steps, int threads) {
  const auto pts = FccBall(FccRadiusNear(target));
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
  // CT2DEM_BENCH_BOND_FRACTION=f (0 < f < 1): only that fraction of the lattice bonds (every
  // pair the same odds, seeded by its index): the other neighbours are contact candidates at
  // exactly 2 r that touch only once pressed, a list of bonded pairs among idle ones as in the
  // oedometer's (bench/dem/RESULTS.md, session 7). Unset: every bond (the peers' scene).
  const char* fraction_env = std::getenv("CT2DEM_BENCH_BOND_FRACTION");
  const double fraction = fraction_env ? std::atof(fraction_env) : 1.0;
  uint64_t k = 0;
  for (const auto& [i, j] : FccBonds(pts)) {
    const uint64_t h = (++k * 0x9e3779b97f4a7c15ull) >> 11;
    if (fraction >= 1 || static_cast<double>(h) * 0x1p-53 < fraction) e.AddBond(i, j);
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
  const double init0 = CpuSeconds();
  e.Initialize(1);
  const double init_cpu = CpuSeconds() - init0;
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
      "\"kernel\":\"{}\",\"track_energy\":{},\"setup_cpu_s\":{:.3f},\"initialize_cpu_s\":{:.3f},"
      "\"timings\":{}}}\n",
      pts.size(), steps, threads, wall, cpu, static_cast<double>(pts.size()) * steps / cpu,
      static_cast<double>(pts.size()) * steps / wall, bonds0,
      bonds0 - e.broken_tension() - e.broken_shear(), e.CountContacts(), peak, peak_step,
      e.first_break_step(), e.rebuilds(), PeakRssMb(), e.num_pairs(), e.num_cross_pairs(),
      e.num_slabs(), StateHash(e), e.kernel(), o.track_energy, c0, init_cpu,
      e.timings().ToJson().Dump());
  fmt::print(stderr, "{}", e.timings().Table());
  return 0;
}

// Verlet skin of the bed (fraction of r): CT2DEM_BENCH_SKIN overrides the default.
double BedSkin() {
  const char* e = std::getenv("CT2DEM_BENCH_SKIN");
  return e ? std::atof(e) : 0.4;
}

// A LAMMPS data file (write_data, atom_style sphere): the Atoms ("id type d rho x y z ...") and
// Velocities ("id vx vy vz wx wy wz") sections, each sorted by id (the last line of an id wins).
struct LammpsSphereData {
  std::vector<std::pair<int64_t, Vec3>> positions;
  std::vector<std::pair<int64_t, std::array<double, 6>>> velocities;
};

// Whitespace-separated numbers of one line [p, end). std::from_chars rounds correctly, as the
// strtod behind operator>> does (the same doubles, so the same hashes), at a fraction of the
// istringstream-per-line cost (≈ 0.05 CPU s of the 20,000-ball file).
struct LineNumbers {
  const char* p;
  const char* end;
  template <typename T>
  bool Next(T& v) {
    while (p < end && (*p == ' ' || *p == '\t' || *p == '\r')) ++p;
    const auto [q, ec] = std::from_chars(p, end, v);
    if (ec != std::errc() || (q < end && *q != ' ' && *q != '\t' && *q != '\r')) return false;
    p = q;
    return true;
  }
};

template <typename T>
void SortById(std::vector<std::pair<int64_t, T>>& rows) {
  std::stable_sort(rows.begin(), rows.end(),
                   [](const auto& x, const auto& y) { return x.first < y.first; });
  size_t m = 0;
  for (size_t k = 0; k < rows.size(); ++k) {
    if (m > 0 && rows[m - 1].first == rows[k].first) {
      rows[m - 1] = rows[k];
    } else {
      rows[m++] = rows[k];
    }
  }
  rows.resize(m);
}

LammpsSphereData ReadLammpsSphereData(const std::string& path) {
  // Line by line into one reused buffer: reading the whole 2.6 MB file first cost ~650 fresh
  // pages (page faults are a large part of the set-up on this VM).
  std::ifstream in(path);
  LammpsSphereData out;
  enum class Section { kOther, kAtoms, kVelocities } section = Section::kOther;
  std::string line;
  while (std::getline(in, line)) {
    if (line.rfind("Atoms", 0) == 0) {
      section = Section::kAtoms;
      continue;
    }
    if (line.rfind("Velocities", 0) == 0) {
      section = Section::kVelocities;
      continue;
    }
    LineNumbers ln{line.data(), line.data() + line.size()};
    int64_t id = 0;
    if (!ln.Next(id)) continue;
    if (section == Section::kAtoms) {
      int type = 0;
      double d = 0, rho = 0;
      Vec3 x;
      if (ln.Next(type) && ln.Next(d) && ln.Next(rho) && ln.Next(x.x) && ln.Next(x.y) &&
          ln.Next(x.z)) {
        out.positions.emplace_back(id, x);
      }
    } else if (section == Section::kVelocities) {
      std::array<double, 6> v{};
      if (ln.Next(v[0]) && ln.Next(v[1]) && ln.Next(v[2]) && ln.Next(v[3]) && ln.Next(v[4]) &&
          ln.Next(v[5])) {
        out.velocities.emplace_back(id, v);
      }
    }
  }
  SortById(out.positions);
  SortById(out.velocities);
  return out;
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
  std::vector<std::pair<int64_t, std::array<double, 6>>> vel;
  if (!data.empty()) {
    // The peers' dense start (LAMMPS write_data, atom_style sphere): "id type d rho x y z ...",
    // then "Velocities": "id vx vy vz wx wy wz".
    const LammpsSphereData file = ReadLammpsSphereData(data);
    const auto& pos = file.positions;
    vel = file.velocities;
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
  const double init0 = CpuSeconds();
  e.Initialize(1);
  const double init_cpu = CpuSeconds() - init0;
  if (!vel.empty()) {
    size_t i = 0;
    for (const auto& [id, v] : vel) {
      if (i >= e.num_balls()) break;
      e.mutable_velocities()[i] = {v[0], v[1], v[2]};
      e.mutable_angular_velocities()[i] = {v[3], v[4], v[5]};
      ++i;
    }
  }
  const double setup_cpu = CpuSeconds();  // the process so far: loading, the bed, Initialize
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
      "\"hash\":\"{}\",\"kernel\":\"{}\",\"setup_cpu_s\":{:.3f},\"initialize_cpu_s\":{:.3f},"
      "\"timings\":{}}}\n",
      n, prep, steps, threads, wall, cpu, static_cast<double>(n) * steps / cpu,
      static_cast<double>(n) * steps / wall, e.CountContacts(), e.plane_force(lid).z, e.rebuilds(),
      PeakRssMb(), e.num_pairs(), e.num_cross_pairs(), e.num_slabs(), StateHash(e), e.kernel(),
      setup_cpu, init_cpu, e.timings().ToJson().Dump());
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

// `bench_dem tradeoff [--quick] [--tradeoff-csv FILE] [--plot PNG]` (bench/report.sh's command)
// runs bench_dem_tradeoff from bench_dem's own directory with the same arguments.
int RunTradeoff(int argc, char** argv) {
  std::string self(4096, '\0');
  const ssize_t len = readlink("/proc/self/exe", self.data(), self.size() - 1);
  if (len <= 0) {
    fmt::print(stderr, "bench_dem tradeoff: cannot find bench_dem's directory: {}\n",
               std::strerror(errno));
    return 1;
  }
  self.resize(static_cast<size_t>(len));
  const std::string exe = self.substr(0, self.rfind('/') + 1) + "bench_dem_tradeoff";
  std::vector<char*> args{const_cast<char*>(exe.c_str())};
  for (int k = 2; k < argc; ++k) args.push_back(argv[k]);
  args.push_back(nullptr);
  execv(exe.c_str(), args.data());
  fmt::print(stderr,
             "bench_dem tradeoff: cannot run {}: {} (build the bench_dem_tradeoff target)\n", exe,
             std::strerror(errno));
  return 2;
}

}  // namespace

int main(int argc, char** argv) {
  const std::string scene = argc > 1 ? argv[1] : "agg";
  if (scene == "tradeoff") return RunTradeoff(argc, argv);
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
  fmt::print(stderr,
             "usage: bench_dem agg [N] [steps] [threads] | bed [prep] [steps] [threads] | bedfile "
             "DATA LID [steps] [threads] | stream [threads] | tradeoff [--quick] [--tradeoff-csv "
             "FILE] [--plot PNG]\n");
  return 2;
}
