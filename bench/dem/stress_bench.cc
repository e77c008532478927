// dem_stress_bench [--quick] [--csv FILE] [--threads N]: the large (bench) version of issue 9's
// numerical stress cases of the DEM engine (tests/dem/stress_test.cc runs small ones in CI):
//   wall_1e4     dense cubic bed of balls touching a box whose six walls are 1e4× stiffer than the
//                ball–ball contacts (the critical step follows the walls);
//   radius_10    8 big balls (radius 10 r) in a box among thousands of small ones (radius r);
//   bonds_1e4    a free FCC sphere agglomerate whose (unbreakable) bonds are 1e4× stiffer than
//                the contacts, stretched and spun;
//   crush_1e4    the same agglomerate with breakable bonds 1e4× stiffer, crushed between platens
//                (dem::RunCrush, the stage's own crushing test);
// each at several fractions of the critical step, up to 0.9 and 1.0×, and each once at a step
// far above critical (allow_supercritical), which must stop with a NumericalError and leave a
// finite state. A case either meets its stated error (energy balance, or crushing strength
// against the smallest step) or stops with a NumericalError; a non-finite number anywhere in the
// engine state or the CSV is a failure. Prints a Markdown table, exit 1 if a case breaks the
// contract. Results: bench/dem/STRESS.md.
//   dem_stress_bench [--quick] --crush-sweep F1,F2,… [--speed V] [--damping A] [--series N]
// runs only crush_1e4 at those step factors, with that platen speed (m/s, default 2), local
// damping (0.7) and sampling interval (20 steps), to separate the causes of its strength error.
//   dem_stress_bench [--quick] [--csv FILE] --only CASE   (wall_1e4, radius_10, bonds_1e4 or
// crush_1e4) runs that case's rows of the table alone.
// crush_1e4 compares the platen stress at the first bond break (the time step's error), not σ_f,
// whose branch after the first break is reported as information (STRESS.md).
#include <fmt/format.h>
#include <omp.h>
#include <sys/resource.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <iostream>
#include <random>
#include <string>
#include <vector>

#include "core/cli.h"
#include "core/error.h"
#include "dem/crush.h"
#include "dem/engine.h"
#include "tests/dem/agglomerate_fixture.h"

namespace {

using ct2dem::dem::BondParams;
using ct2dem::dem::ContactParams;
using ct2dem::dem::Engine;
using ct2dem::dem::EngineOptions;
using ct2dem::dem::Vec3;

constexpr double kR = 1e-3;    // m, small-ball radius of the engine cases
constexpr double kRho = 2650;  // kg/m³
constexpr double kE = 1e8;     // Pa, linear contact modulus of the engine cases

double CpuSeconds() {
  rusage u{};
  getrusage(RUSAGE_SELF, &u);
  return static_cast<double>(u.ru_utime.tv_sec + u.ru_stime.tv_sec) +
         1e-6 * static_cast<double>(u.ru_utime.tv_usec + u.ru_stime.tv_usec);
}

ContactParams Elastic() {
  ContactParams c;
  c.model = ct2dem::dem::ContactModel::kLinear;
  c.modulus = kE;
  c.restitution = 1.0;  // no dashpot
  c.friction = 0.5;     // sliding is dissipated, and counted (track_energy)
  return c;
}

EngineOptions Undamped(double safety, double time_step) {
  EngineOptions o;
  o.local_damping = 0;
  o.safety_factor = safety;
  o.time_step = time_step;
  o.allow_supercritical = time_step > 0;
  o.check_interval = 200;
  o.track_energy = true;
  return o;
}

bool Finite(const Vec3& v) {
  return std::isfinite(v.x) && std::isfinite(v.y) && std::isfinite(v.z);
}

// The state a caller writes (positions, velocities, angular velocities): the contract.
bool AllFinite(const Engine& e) {
  for (size_t i = 0; i < e.num_balls(); ++i) {
    if (!Finite(e.positions()[i]) || !Finite(e.velocities()[i]) ||
        !Finite(e.angular_velocities()[i])) {
      return false;
    }
  }
  return true;
}

// Forces and torques of the last step computed, and the bond forces (not part of the restored
// state: reported apart).
bool ForcesFinite(const Engine& e) {
  for (size_t i = 0; i < e.num_balls(); ++i) {
    if (!Finite(e.forces()[i]) || !Finite(e.torques()[i])) return false;
  }
  for (size_t b = 0; b < e.num_bonds(); ++b) {
    if (!std::isfinite(e.bond_normal_force(b)) || !Finite(e.bond_shear_force(b))) return false;
  }
  return true;
}

// Energy balance: what is stored (kinetic, contact and bond strain) plus what was dissipated
// (friction, dashpots, local damping, released by broken bonds) minus the work put in by walls
// and gravity: constant for an exact integrator.
struct Balance {
  double total = 0, present = 0;
};
Balance EnergyBalance(const Engine& e) {
  const ct2dem::dem::Energy en = e.ComputeEnergy();
  const double stored = en.kinetic + en.contact_strain + en.bond_strain;
  const double lost = en.friction + en.viscous + en.local_damping + en.bond_released;
  return {stored + lost - en.boundary_work - en.gravity_work, stored + lost};
}

// Runs `steps` in `chunks`; the largest |balance − balance₀| over the largest energy present.
double EnergyError(Engine& e, int64_t steps, int chunks) {
  const Balance b0 = EnergyBalance(e);
  double worst = 0, scale = b0.present;
  for (int k = 0; k < chunks; ++k) {
    e.Run(std::max<int64_t>(1, steps / chunks));
    const Balance b = EnergyBalance(e);
    scale = std::max(scale, b.present);
    worst = std::max(worst, std::abs(b.total - b0.total));
  }
  return worst / scale;
}

void RandomVelocities(Engine& e, double speed, uint64_t seed, size_t first = 0) {
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> u(-speed, speed);
  std::vector<Vec3>& v = e.mutable_velocities();
  for (size_t i = first; i < v.size(); ++i) v[i] = {u(rng), u(rng), u(rng)};
}

ct2dem::dem::PlaneWall Wall(Vec3 point, Vec3 normal, double stiffness) {
  ct2dem::dem::PlaneWall w;
  w.point = point;
  w.normal = normal;
  w.stiffness_factor = stiffness;
  return w;
}

void AddBox(Engine& e, double lx, double ly, double lz, double stiffness) {
  e.AddPlane(Wall({0, 0, 0}, {0, 0, 1}, stiffness));
  e.AddPlane(Wall({0, 0, lz}, {0, 0, -1}, stiffness));
  e.AddPlane(Wall({0, 0, 0}, {1, 0, 0}, stiffness));
  e.AddPlane(Wall({lx, 0, 0}, {-1, 0, 0}, stiffness));
  e.AddPlane(Wall({0, 0, 0}, {0, 1, 0}, stiffness));
  e.AddPlane(Wall({0, ly, 0}, {0, -1, 0}, stiffness));
}

// wall_1e4: n × n × n/2 balls on a cubic lattice (spacing 2r, just not touching) filling a box
// whose walls are 1e4× stiffer than the ball–ball contact, random velocities of 0.1 m/s.
Engine StiffWallBed(int n, double safety, double time_step) {
  Engine e(Elastic(), BondParams{}, Undamped(safety, time_step));
  const double gap = 1e-4 * kR, pitch = 2 * kR + gap;
  const int nz = std::max(2, n / 2);
  for (int k = 0; k < nz; ++k) {
    for (int j = 0; j < n; ++j) {
      for (int i = 0; i < n; ++i) {
        e.AddBall({kR + gap + i * pitch, kR + gap + j * pitch, kR + gap + k * pitch}, kR, kRho);
      }
    }
  }
  AddBox(e, n * pitch + gap, n * pitch + gap, nz * pitch + gap, 1e4);
  e.Initialize(1);
  RandomVelocities(e, 0.1, 7);
  return e;
}

// radius_10: 8 balls of radius 10 r at the centres of the octants of a cube of side 2·(10 r +
// c), c = 3 r, and small balls (r) on a 2.2 r lattice wherever they fit; small balls move at
// up to 0.5 m/s, big ones start at rest. Walls as stiff as the contacts.
Engine RadiusRatioBox(bool quick, double safety, double time_step, double friction = 0.5) {
  ContactParams contact = Elastic();
  contact.friction = friction;
  Engine e(contact, BondParams{}, Undamped(safety, time_step));
  const double big = 10 * kR, c = quick ? 1.5 * kR : 3 * kR, side = 4 * (big + c);
  std::vector<Vec3> centres;
  for (int k = 0; k < 2; ++k) {
    for (int j = 0; j < 2; ++j) {
      for (int i = 0; i < 2; ++i) {
        const Vec3 p{(2 * i + 1) * (big + c), (2 * j + 1) * (big + c), (2 * k + 1) * (big + c)};
        centres.push_back(p);
        e.AddBall(p, big, kRho);
      }
    }
  }
  const double pitch = 2.2 * kR;
  const int n = static_cast<int>((side - 2.2 * kR) / pitch) + 1;
  for (int k = 0; k < n; ++k) {
    for (int j = 0; j < n; ++j) {
      for (int i = 0; i < n; ++i) {
        const Vec3 p{1.1 * kR + i * pitch, 1.1 * kR + j * pitch, 1.1 * kR + k * pitch};
        if (p.x > side - 1.1 * kR || p.y > side - 1.1 * kR || p.z > side - 1.1 * kR) continue;
        bool free = true;
        for (const Vec3& q : centres) {
          const Vec3 d = p - q;
          if (std::sqrt(ct2dem::dem::Dot(d, d)) < big + 1.1 * kR) free = false;
        }
        if (free) e.AddBall(p, kR, kRho);
      }
    }
  }
  AddBox(e, side, side, side, 1.0);
  e.Initialize(1);
  RandomVelocities(e, 0.5, 11, centres.size());
  for (size_t i = 0; i < centres.size(); ++i) e.mutable_velocities()[i] = {0, 0, 0};
  return e;
}

// bonds_1e4: an FCC sphere of `per_diameter` balls across, every touching pair bonded with a
// bond 1e4× stiffer than the contacts (unbreakable), free, random velocities (0.01 m/s) and spin.
Engine StiffBondSphere(double per_diameter, double safety, double time_step) {
  BondParams b;
  b.modulus = 1e4 * kE;
  b.unbreakable = true;
  Engine e(Elastic(), b, Undamped(safety, time_step));
  const double diameter = per_diameter * 2 * kR;
  const ct2dem::Agglomerate a = ct2dem::testing::FccSphere(1, diameter / 2, kR);
  for (size_t i = 0; i < a.radii.size(); ++i) {
    e.AddBall({a.positions[i][0], a.positions[i][1], a.positions[i][2]}, a.radii[i], kRho);
  }
  for (size_t k = 0; k < a.bonds.size(); ++k) e.AddBond(a.bonds[k][0], a.bonds[k][1]);
  e.Initialize(1);
  RandomVelocities(e, 0.01, 13);
  std::mt19937_64 rng(17);
  std::uniform_real_distribution<double> u(-5, 5);
  for (Vec3& w : e.mutable_angular_velocities()) w = {u(rng), u(rng), u(rng)};
  return e;
}

struct Row {
  std::string name;
  double dt_factor = 0;  // × critical step (the supercritical runs: their multiple)
  size_t balls = 0;
  int64_t steps = 0;
  std::string outcome;     // "result" or "stopped: …"
  std::string error_name;  // what `error` measures
  double error = 0, bound = 0;
  double cpu_s = 0;
  std::string verdict;
};

std::vector<Row> rows;

void Print(const Row& r) {
  std::cout << fmt::format("| {} | {:g} | {} | {} | {} | {} | {:.3g} | ≤ {:.3g} | {:.1f} | {} |",
                           r.name, r.dt_factor, r.balls, r.steps, r.outcome, r.error_name, r.error,
                           r.bound, r.cpu_s, r.verdict)
            << std::endl;
  rows.push_back(r);
}

// An energy case at `factor` × the critical step; `bound` is the stated error.
template <typename Make>
void EnergyCase(const std::string& name, double factor, double bound, double crit_steps, int chunks,
                Make make) {
  const double c0 = CpuSeconds();
  Engine e = make(factor, 0.0);
  Row r{name, factor, e.num_balls(), 0, "result", "energy balance error", 0, bound, 0, "ok"};
  // The same simulated time at every factor: crit_steps steps of the critical step.
  r.steps = static_cast<int64_t>(std::llround(crit_steps / factor));
  try {
    r.error = EnergyError(e, r.steps, chunks);
    if (!std::isfinite(r.error) || !AllFinite(e)) {
      r.verdict = "FAIL: non-finite";
    } else if (r.error > bound) {
      r.verdict = "FAIL: above the stated error";
    }
  } catch (const ct2dem::NumericalError& err) {
    r.outcome = fmt::format("stopped: {}", std::string(err.what()).substr(0, 80));
    r.error = 0;
    r.verdict = AllFinite(e) ? "FAIL: stopped below critical" : "FAIL: non-finite state";
  }
  r.cpu_s = CpuSeconds() - c0;
  Print(r);
}

// A run at `multiple` × the critical step: must stop with a NumericalError, state finite.
template <typename Make>
void SupercriticalCase(const std::string& name, double multiple, int64_t steps, Make make) {
  const double c0 = CpuSeconds();
  double crit = 0;
  {
    Engine probe = make(0.5, 0.0);
    crit = probe.critical_time_step();
  }
  Engine e = make(0.5, multiple * crit);
  Row r{name, multiple, e.num_balls(), steps, "", "must stop", 0, 0, 0, "ok"};
  try {
    e.Run(steps);
    r.outcome = "ran to the end";
    r.verdict = "FAIL: no NumericalError";
  } catch (const ct2dem::NumericalError& err) {
    std::string msg = err.what();
    for (char& ch : msg) {
      if (ch == '|' || ch == '\n') ch = ' ';
    }
    r.outcome = fmt::format("stopped: {}", msg.substr(0, 110));
    if (!AllFinite(e)) r.verdict = "FAIL: non-finite state after the stop";
    // The engine restores x, v, ω, walls, energies and (since f11b615) the forces of the last
    // good check; say so if the forces are not finite.
    if (!ForcesFinite(e))
      r.outcome += "; x, v, ω restored and finite, forces of the failed step not";
  }
  r.steps = e.step();
  r.cpu_s = CpuSeconds() - c0;
  Print(r);
}

// The knobs of the crush_1e4 case that --crush-sweep varies (defaults: the case as run in the
// table).
struct CrushKnobs {
  double platen_speed = 2.0;  // m/s, both platens together
  double local_damping = 0.7;
  int series_interval = 20;  // steps between force samples
};

// crush_1e4: dem::RunCrush of an FCC sphere (2 mm, `per_diameter` balls across) whose bonds are
// 1e4× stiffer than its contacts (Ē = 1e13 Pa against E* = 1e9 Pa), σ̄c = τ̄c = 10 MPa.
ct2dem::dem::CrushResult CrushStiff(double per_diameter, double factor,
                                    const CrushKnobs& knobs = {}) {
  const double diameter = 2e-3;
  const double r = diameter / (2 * per_diameter);
  const ct2dem::Agglomerate a = ct2dem::testing::FccSphere(1, diameter / 2, r);
  ct2dem::dem::CrushScene s;
  s.engine.safety_factor = factor;
  s.bond.modulus = 1e4 * s.contact.modulus;
  s.bond.tensile.mean = 1e7;
  s.bond.shear.mean = 1e7;
  // 10× the tradeoff bench's 0.2 m/s: the stiff bonds make the critical step 100× smaller, so
  // at 0.2 m/s a crush would take 100× the steps. The inertial number is then ~5e-3 (not
  // quasi-static); the case measures the step's effect at a fixed speed, not the strength.
  s.platen_speed = knobs.platen_speed;
  s.engine.local_damping = knobs.local_damping;
  s.series_interval = knobs.series_interval;
  s.max_inertial_number = 1;  // the 2 m/s case is dynamic on purpose (warning only)
  s.post_failure_strain = 0.01;
  s.vtk = false;
  s.plots = false;
  return ct2dem::dem::RunCrush(a, s, 1);
}

// The platen stress when the first bond breaks: the largest sampled stress up to and including
// the first sample with a broken bond (that sample may already be a little past the peak), and
// the strain there. {-1, -1} if no bond broke.
struct FirstBreak {
  double stress = -1, strain = -1;
};
FirstBreak FirstBreakPeak(const ct2dem::dem::CrushResult& res) {
  FirstBreak fb;
  const auto& broken_t = res.series.column("broken_tension");
  const auto& broken_s = res.series.column("broken_shear");
  const auto& stress = res.series.column("stress");
  const auto& strain = res.series.column("strain");
  double peak = -1, peak_strain = -1;
  for (size_t row = 0; row < res.series.rows(); ++row) {
    if (stress[row] > peak) {
      peak = stress[row];
      peak_strain = strain[row];
    }
    if (broken_t[row] + broken_s[row] > 0) {
      fb.stress = peak;
      fb.strain = peak_strain;
      break;
    }
  }
  return fb;
}

// crush_1e4 measures the time step's error on the crushing strength, so it compares the stress
// at which the first bond breaks, not σ_f: with local damping 0.7 a run either cascades at the
// first break (σ_f = that stress) or the damping arrests the cascade and the partly broken
// sphere reloads to a second peak 6-7 % higher, and which branch a run takes is not monotonic
// in the step (session 5's sweep, STRESS.md), so σ_f against the 0.1× run measures the branch.
// σ_f and the branch are still printed, as information.
void CrushCases(bool quick) {
  const double per_diameter = quick ? 6 : 8;
  const std::vector<double> factors =
      quick ? std::vector<double>{0.1, 0.9, 1.0} : std::vector<double>{0.1, 0.25, 0.5, 0.9, 1.0};
  double reference = 0;
  for (double f : factors) {
    const double c0 = CpuSeconds();
    const ct2dem::dem::CrushResult res = CrushStiff(per_diameter, f);
    Row r{"crush_1e4", f, res.balls, res.steps, "", "first-break stress rel. error vs 0.1x",
          0,           0, 0,         "ok"};
    // Stated: 0.3 %. The 20 runs of session 5's sweep (0.1-1.0x, two platen speeds, damping 0.3
    // and 0.7, sampling every 1 or 20 steps) put the first sample after the first break at
    // 13.765-13.783 MPa (one at 13.704, already past the peak, which this max avoids): 0.13 %,
    // about what 20 steps move the stress at 1.0x (≈ 1e-5 strain at a slope of 1.3 GPa: 1e-3 of
    // it), i.e. the sampling's resolution, not an integration error (with this max the table's
    // five runs agree within 5e-5, STRESS.md). A loading error of the stiff bonds would grow as
    // (dt/dt_c)²: their energy error is 3.1e-2 at 1.0x (bonds_1e4), 10x this bound. So 0.3 % is
    // ~2x the measured 0.13 % and 3x one sampling interval, and far below the 6-7 % between the
    // branches that the former σ_f comparison reported.
    r.bound = 0.003;
    if (res.numerical_failure) {
      r.outcome = "stopped: " + res.failure_message.substr(0, 80);
      r.verdict = "FAIL: stopped below critical";
    } else if (!res.crushed) {
      r.outcome = "not crushed";
      r.verdict = "FAIL: not crushed";
    } else {
      const FirstBreak fb = FirstBreakPeak(res);
      // Information: the branch after the first break. Cascade: σ_f is the first-break peak
      // (within 1 %); arrested: the sphere reloaded to a higher second peak.
      const bool cascade = std::abs(res.crushing_strength - fb.stress) <= 0.01 * fb.stress;
      r.outcome = fmt::format(
          "first break {:.5g} MPa at strain {:.4g}; σ_f = {:.4g} MPa ({}), {} bonds broken, {}",
          fb.stress / 1e6, fb.strain, res.crushing_strength / 1e6,
          cascade ? "cascade" : "arrested, 2nd peak", res.broken_tension + res.broken_shear,
          res.pattern);
      if (reference == 0) reference = fb.stress;
      r.error = std::abs(fb.stress - reference) / reference;
      if (fb.stress <= 0) {
        r.verdict = "FAIL: no bond broke";
      } else if (!std::isfinite(res.crushing_strength) || !std::isfinite(res.peak_force) ||
                 !std::isfinite(res.failure_strain) || !std::isfinite(r.error)) {
        r.verdict = "FAIL: non-finite";
      } else if (r.error > r.bound) {
        r.verdict = "FAIL: above the stated error";
      }
    }
    r.cpu_s = CpuSeconds() - c0;
    Print(r);
  }
}

// --crush-sweep: crush_1e4 alone at each time-step factor, with the knobs given, one line per
// run with what separates the causes of a strength change: the loading before the first bond
// breaks (stress and strain at the first sample with a broken bond) against what follows it.
void CrushSweep(double per_diameter, const std::vector<double>& factors, const CrushKnobs& k) {
  std::cout << fmt::format(
      "crush_1e4 sweep: {} balls across, platen speed {} m/s, local damping {}, series every {} "
      "steps\n| dt (× crit) | dt (s) | steps | first break: strain | stress (MPa) | σ_f (MPa) | "
      "failure strain | bonds broken | I | CPU s |\n|---|---|---|---|---|---|---|---|---|---|\n",
      per_diameter, k.platen_speed, k.local_damping, k.series_interval);
  for (double f : factors) {
    const double c0 = CpuSeconds();
    const ct2dem::dem::CrushResult res = CrushStiff(per_diameter, f, k);
    double first_strain = -1, first_stress = -1;
    const auto& broken_t = res.series.column("broken_tension");
    const auto& broken_s = res.series.column("broken_shear");
    for (size_t row = 0; row < res.series.rows(); ++row) {
      if (broken_t[row] + broken_s[row] > 0) {
        first_strain = res.series.column("strain")[row];
        first_stress = res.series.column("stress")[row];
        break;
      }
    }
    std::cout << fmt::format(
                     "| {:g} | {:.4g} | {} | {:.5g} | {:.5g} | {:.5g} | {:.5g} | {} | {:.2g} | "
                     "{:.1f} |",
                     f, res.time_step, res.steps, first_strain, first_stress / 1e6,
                     res.crushing_strength / 1e6, res.failure_strain,
                     res.broken_tension + res.broken_shear, res.inertial_number, CpuSeconds() - c0)
              << (res.numerical_failure ? " stopped: " + res.failure_message : std::string())
              << std::endl;
  }
}

std::vector<double> ParseList(const std::string& text) {
  std::vector<double> v;
  size_t at = 0;
  while (at <= text.size()) {
    const size_t comma = std::min(text.find(',', at), text.size());
    v.push_back(std::stod(text.substr(at, comma - at)));
    at = comma + 1;
  }
  return v;
}

int Main(int argc, char** argv) {
  bool quick = false;
  std::string csv_path;
  int threads = 1;
  std::vector<double> sweep;
  CrushKnobs knobs;
  std::string only;
  for (int k = 1; k < argc; ++k) {
    const std::string a = argv[k];
    if (a == "--quick") {
      quick = true;
    } else if (a == "--csv" && k + 1 < argc) {
      csv_path = argv[++k];
    } else if (a == "--threads" && k + 1 < argc) {
      threads = std::stoi(argv[++k]);
    } else if (a == "--crush-sweep" && k + 1 < argc) {
      sweep = ParseList(argv[++k]);
    } else if (a == "--speed" && k + 1 < argc) {
      knobs.platen_speed = std::stod(argv[++k]);
    } else if (a == "--damping" && k + 1 < argc) {
      knobs.local_damping = std::stod(argv[++k]);
    } else if (a == "--only" && k + 1 < argc) {
      only = argv[++k];
      if (only != "wall_1e4" && only != "radius_10" && only != "bonds_1e4" && only != "crush_1e4")
        throw ct2dem::InvalidArgument(
            fmt::format("dem_stress_bench: --only {}: no such case", only));
    } else if (a == "--series" && k + 1 < argc) {
      knobs.series_interval = std::stoi(argv[++k]);
    } else {
      throw ct2dem::InvalidArgument(fmt::format("dem_stress_bench: unknown argument '{}'", a));
    }
  }
  omp_set_num_threads(threads);
  if (!sweep.empty()) {
    CrushSweep(quick ? 6 : 8, sweep, knobs);
    return 0;
  }
  std::cout << "| case | dt (× critical) | balls | steps | outcome | measured | value | stated "
               "| CPU s | verdict |\n|---|---|---|---|---|---|---|---|---|---|\n";
  // Stated energy errors. Velocity Verlet keeps a shadow energy of a harmonic mode: the energy
  // itself oscillates by ≈ (ω dt)²/4 of that mode's energy, and the engine's critical step
  // √(m/Σk) keeps ω_max dt ≤ f (f = dt factor). So f²/4 bounds the error whatever share of the
  // energy the stiffest mode holds, plus the error of contacts opening and closing between steps
  // (a contact that begins mid-step): stated f²/4 + 1e-3, i.e. 3.5e-3 at 0.1×, 0.2035 at 0.9×.
  auto stated = [](double f) { return f * f / 4 + 1e-3; };
  const int n_bed = quick ? 8 : 16;  // 256 or 2,048 balls
  auto bed = [&](double f, double dt) { return StiffWallBed(n_bed, f, dt); };
  auto rad = [&](double f, double dt) { return RadiusRatioBox(quick, f, dt); };
  const double per_d = quick ? 8 : 14;
  auto bonds = [&](double f, double dt) { return StiffBondSphere(per_d, f, dt); };
  const std::vector<double> factors =
      quick ? std::vector<double>{0.1, 0.9, 1.0} : std::vector<double>{0.1, 0.5, 0.9, 1.0};
  // Simulated time: wall_1e4 and bonds_1e4 3,000 critical steps (≈ 1.4 contact periods of the
  // soft contacts for the bed: every ball meets its neighbours and the walls); radius_10 1,500.
  auto want = [&](const char* name) { return only.empty() || only == name; };
  if (want("wall_1e4")) {
    for (double f : factors) EnergyCase("wall_1e4", f, stated(f), 3000, 20, bed);
    // A step chosen for the ball–ball contacts alone: 100× the walls' critical step.
    SupercriticalCase("wall_1e4 (soft step)", 100, 20000, bed);
  }
  if (want("radius_10")) {
    for (double f : factors) EnergyCase("radius_10", f, stated(f), 1500, 20, rad);
    // The same without friction: separates the integration error from that of the incremental
    // friction-work estimate (track_energy).
    auto rad0 = [&](double f, double dt) { return RadiusRatioBox(quick, f, dt, 0.0); };
    for (double f : factors) EnergyCase("radius_10 (μ = 0)", f, stated(f), 1500, 20, rad0);
    // A step chosen for the big balls alone: √(m_big/k_big) = 10^{3/2}/√10 = 10× the small one's.
    SupercriticalCase("radius_10 (big-ball step)", 10, 20000, rad);
  }
  if (want("bonds_1e4")) {
    for (double f : factors) EnergyCase("bonds_1e4", f, stated(f), 3000, 20, bonds);
    // 0.05×: the conservation bound of the CI test (1e-3) at bench size.
    EnergyCase("bonds_1e4", 0.05, 1e-3, 3000, 20, bonds);
    // The contacts' own step: 100× the bonds' critical step.
    SupercriticalCase("bonds_1e4 (contact step)", 100, 20000, bonds);
  }
  if (want("crush_1e4")) CrushCases(quick);

  int failures = 0;
  for (const Row& r : rows) failures += r.verdict != "ok";
  std::cout << fmt::format(
      "\n{} cases, {} breaking the contract; {} thread(s); CPU s of the process.\n", rows.size(),
      failures, threads);
  if (!csv_path.empty()) {
    std::ofstream out(csv_path);
    out << "case,dt_factor,balls,steps,outcome,measured,value,stated,cpu_s,threads,verdict\n";
    for (const Row& r : rows) {
      std::string o = r.outcome;
      for (char& ch : o) {
        if (ch == '"' || ch == ',') ch = ';';
      }
      for (double v : {r.dt_factor, r.error, r.bound, r.cpu_s}) {
        if (!std::isfinite(v)) throw ct2dem::NumericalError("dem_stress_bench: non-finite value");
      }
      out << fmt::format("{},{:g},{},{},\"{}\",{},{:.6g},{:.6g},{:.4g},{},{}\n", r.name,
                         r.dt_factor, r.balls, r.steps, o, r.error_name, r.error, r.bound, r.cpu_s,
                         threads, r.verdict);
    }
    if (!out) throw ct2dem::IoError(fmt::format("dem_stress_bench: cannot write {}", csv_path));
  }
  return failures == 0 ? 0 : 1;
}

}  // namespace

int main(int argc, char** argv) { return ct2dem::RunMain("dem_stress_bench", argc, argv, Main); }
