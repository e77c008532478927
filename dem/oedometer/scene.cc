#include "dem/oedometer/scene.h"

#include <fmt/format.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <ctime>
#include <memory>
#include <numbers>
#include <numeric>
#include <unordered_set>

#include "core/error.h"
#include "core/log.h"
#include "core/progress.h"
#include "dem/oedometer/grid.h"
#include "dem/oedometer/rigid_settle.h"

namespace ct2dem::oedometer {
namespace {

using dem::Vec3;
constexpr double kPi = std::numbers::pi;
// Below this many balls the output rows' overlap search runs serially (fork/join costs more).
constexpr uint32_t kParallelOverlapBalls = 8192;

// Thrown inside the run to stop it with a failure that still writes the state reached.
struct RunFailure {
  std::string message;
  int exit_code;
};

struct Walls {
  size_t bottom = 0, top = 0, cylinder = 0;
  bool box = false;              // four plane side walls instead of the cylinder
  std::array<size_t, 4> side{};  // the side planes of the box (x+, x-, y+, y-)
};

std::unique_ptr<dem::Engine> BuildEngine(const SceneOptions& o, const Sample& s,
                                         const std::vector<Vec3>& x, double friction,
                                         double wall_friction, double gravity, bool energy,
                                         double top_z, Walls& walls, double bottom_z = 0,
                                         double cylinder_radius = 0, double damping = -1) {
  dem::ContactParams contact = o.contact;
  contact.friction = friction;
  dem::EngineOptions eo = o.engine;
  if (damping >= 0) eo.local_damping = damping;
  eo.gravity = Vec3{0, 0, -gravity};
  eo.track_energy = energy;
  auto e = std::make_unique<dem::Engine>(contact, o.bond, eo);
  for (size_t i = 0; i < x.size(); ++i) e->AddBall(x[i], s.radii[i], o.density);
  for (size_t b = 0; b < s.bonds.size(); ++b) {
    e->AddBond(s.bonds[b][0], s.bonds[b][1], s.bond_radii[b]);
  }
  dem::PlaneWall bottom;
  bottom.point = {0, 0, bottom_z};
  bottom.normal = {0, 0, 1};
  bottom.friction = wall_friction;
  walls.bottom = e->AddPlane(bottom);
  dem::PlaneWall top;
  top.point = {0, 0, top_z};
  top.normal = {0, 0, -1};
  top.friction = wall_friction;
  walls.top = e->AddPlane(top);
  const double radius = cylinder_radius > 0 ? cylinder_radius : s.cylinder_radius;
  walls.box = o.box;
  if (o.box) {
    // The square box circumscribing the cylinder: every placed grain is inside it.
    const Vec3 normals[4] = {{-1, 0, 0}, {1, 0, 0}, {0, -1, 0}, {0, 1, 0}};
    for (int k = 0; k < 4; ++k) {
      dem::PlaneWall side;
      side.normal = normals[k];
      side.point = -radius * normals[k];
      side.friction = wall_friction;
      walls.side[k] = e->AddPlane(side);
    }
    return e;
  }
  dem::CylinderWall cyl;
  cyl.point = {0, 0, 0};
  cyl.axis = {0, 0, 1};
  cyl.radius = radius;
  cyl.friction = wall_friction;
  walls.cylinder = e->AddCylinder(cyl);
  return e;
}

// Ball–ball overlaps found on a uniform grid (output steps only; the engine's own lists are
// private and this keeps the measurement independent of its neighbour-list state).
struct Overlap {
  uint32_t i, j;
  double delta;
};
std::vector<Overlap> FindOverlaps(const std::vector<Vec3>& x, const std::vector<double>& r) {
  double rmax = 0;
  for (double v : r) rmax = std::max(rmax, v);
  if (x.empty() || !(rmax > 0)) return {};
  const BallGrid grid(x, 2 * rmax);
  // Per ball i its overlaps with j > i, sorted by j: the whole list sorted by (i, j).
  return CollectByBall<Overlap>(static_cast<uint32_t>(x.size()), kParallelOverlapBalls,
                                [&](uint32_t i, std::vector<Overlap>& out) {
                                  const size_t first = out.size();
                                  const Vec3 xi = x[i];
                                  grid.ForEachNear(i, [&](uint32_t j, const Vec3& xj) {
                                    if (j <= i) return;
                                    const double delta = r[i] + r[j] - dem::Norm(xj - xi);
                                    if (delta > 0) out.push_back({i, j, delta});
                                  });
                                  std::sort(
                                      out.begin() + static_cast<std::ptrdiff_t>(first), out.end(),
                                      [](const Overlap& a, const Overlap& b) { return a.j < b.j; });
                                });
}

// Elastic normal force of an overlap, with the engine's laws (dem/contact.h).
double ContactForce(const dem::ContactParams& c, double ri, double rj, double delta) {
  if (c.model == dem::ContactModel::kLinear) {
    const double rmin = std::min(ri, rj);
    return c.modulus * kPi * rmin * rmin / (ri + rj) * delta;
  }
  const double e_star = c.modulus / (2 * (1 - c.poisson * c.poisson));
  const double rs = ri * rj / (ri + rj);
  return 4.0 / 3.0 * e_star * std::sqrt(rs) * delta * std::sqrt(delta);
}

uint64_t PairKey(uint32_t a, uint32_t b) {
  return (static_cast<uint64_t>(std::min(a, b)) << 32) | std::max(a, b);
}

class Scene {
 public:
  Scene(const std::vector<Agglomerate>& library, const SceneOptions& o, uint64_t seed,
        const RowCallback& on_row, const SettleCallback& on_settle)
      : o_(o), seed_(seed), on_row_(on_row), on_settle_(on_settle) {
    o_.Validate();
    res_.sample = AssembleSample(library, o_.sample, seed);
    const Sample& s = res_.sample;
    area_ = o_.box ? 4 * s.cylinder_radius * s.cylinder_radius
                   : kPi * s.cylinder_radius * s.cylinder_radius;
    solid_surface_ = s.SurfaceVolume();
    solid_balls_ = s.BallVolume();
    phi_.resize(s.grains.size());
    for (size_t g = 0; g < s.grains.size(); ++g) {
      phi_[g] = s.grains[g].surface_volume > 0
                    ? s.grains[g].ball_volume / s.grains[g].surface_volume
                    : 1.0;
    }
    d_min_ = 1e300;
    for (size_t b = 0; b < s.radii.size(); ++b) {
      d_min_ = std::min(d_min_, 2 * s.radii[b] / std::cbrt(phi_[s.ball_grain[b]]));
    }
    res_.d_min = d_min_;
  }

  OedometerResult Run() {
    CheckRequestedStep();
    const auto t0 = std::chrono::steady_clock::now();
    const std::clock_t c0 = std::clock();
    try {
      Settle();
      settle_wall_ = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
      settle_cpu_ = static_cast<double>(std::clock() - c0) / CLOCKS_PER_SEC;
      Compress();
    } catch (const RunFailure& f) {
      res_.failed = true;
      res_.failure = f.message;
      res_.failure_exit = f.exit_code;
      LogError("{}", f.message);
    }
    // Wall and CPU (all threads) seconds of settling and of compression, for the benchmarks.
    const double wall =
        std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    const double cpu = static_cast<double>(std::clock() - c0) / CLOCKS_PER_SEC;
    if (engine_) Finish();
    res_.summary = AnalyseCurve(res_.rows);
    res_.summary["settle_wall_s"] = settle_wall_;
    res_.summary["settle_cpu_s"] = settle_cpu_;
    res_.summary["run_wall_s"] = wall;
    res_.summary["run_cpu_s"] = cpu;
    res_.summary["settle_steps"] = res_.settle_steps;
    // Where the engine's time went (Engine::timings, per pass; LAMMPS's timing breakdown): the
    // bonded settling's and the compression's engines. The compression's wall time beyond its
    // engine's total is the scene's own work: output rows (overlaps, fragments, gradings,
    // energy), the platen control and the snapshots.
    if (engine_ && !settle_timed_) settle_timings_ = engine_->timings();
    res_.summary["settle_engine_timings"] = settle_timings_.ToJson();
    if (engine_ && compressing_) {
      const dem::Timings& t = engine_->timings();
      const double compression_wall = wall - settle_wall_;
      res_.summary["compression_engine_timings"] = t.ToJson();
      res_.summary["compression_wall_s"] = compression_wall;
      if (compression_wall > 0 && t.total > 0) {
        const double rate = static_cast<double>(res_.sample.radii.size()) *
                            static_cast<double>(t.steps) / compression_wall;
        res_.summary["compression_ball_steps_per_s"] = rate;
        const double f = 100 / compression_wall;
        LogInfo(
            "compression: {} steps of {} balls in {:.1f} s ({:.3g} ball-steps/s); engine: pair "
            "{:.0f} %, walls {:.1f} %, integrate {:.0f} %, neighbour lists {:.1f} %, checks {:.1f} "
            "%, other {:.1f} %; outputs and control {:.0f} %",
            t.steps, res_.sample.radii.size(), compression_wall, rate, f * t.pair, f * t.walls,
            f * t.integrate, f * t.neighbor, f * t.check, f * t.other,
            std::max(0.0, f * (compression_wall - t.total)));
      }
    }
    res_.summary["settle_unbalanced_ratio"] = settle_ratio_;
    if (o_.rigid_settling) {
      // The rigid-clump phase (included in settle_*_s; settle_steps counts the bonded phase).
      res_.summary["rigid_settle_steps"] = rigid_.steps;
      res_.summary["rigid_settle_time_step"] = rigid_.time_step;
      res_.summary["rigid_settle_unbalanced_ratio"] = rigid_.ratio;
      res_.summary["rigid_settle_cpu_s"] = rigid_.cpu;
      res_.summary["rigid_settle_wall_s"] = rigid_.wall;
    }
    res_.summary["balls"] = static_cast<int64_t>(res_.sample.radii.size());
    res_.summary["bonds"] = static_cast<int64_t>(res_.sample.bonds.size());
    res_.summary["grains"] = static_cast<int64_t>(res_.sample.grains.size());
    res_.summary["time_step"] = res_.time_step;
    res_.summary["critical_time_step"] = res_.critical_time_step;
    res_.summary["max_platen_speed"] = max_speed_;
    res_.summary["hardin_cutoff"] = res_.hardin_cutoff;
    res_.summary["failed"] = res_.failed;
    if (res_.failed) res_.summary["failure"] = res_.failure;
    if (!res_.rows.empty()) {
      const OutputRow& last = res_.rows.back();
      double peak = 0;
      for (const auto& r : res_.rows) peak = std::max(peak, r.stress_top);
      res_.summary["peak_stress"] = peak;
      res_.summary["compression_steps"] = last.step;
      res_.summary["ball_steps"] = static_cast<double>(res_.sample.radii.size()) *
                                   static_cast<double>(res_.settle_steps + last.step);
      res_.summary["final_void_ratio"] = last.void_ratio;
      res_.summary["initial_void_ratio"] = res_.rows.front().void_ratio;
      res_.summary["breakage_hardin"] = last.breakage_hardin;
      res_.summary["breakage_einav"] = last.breakage_einav;
      res_.summary["single_ball_fraction"] = last.single_ball_fraction;
      res_.summary["bonds_broken"] = last.broken_tension + last.broken_shear;
      double worst = 0;
      for (const auto& r : res_.rows) {
        if (r.phase != 0 && r.work_boundary + r.work_gravity > 0) {
          worst = std::max(worst, std::abs(r.balance_error));
        }
      }
      res_.summary["max_energy_balance_error"] = worst;
    }
    return std::move(res_);
  }

 private:
  // Runs `steps`, turning an engine failure into a RunFailure (the engine restored its last
  // good state).
  void Advance(int64_t steps) {
    try {
      engine_->Run(steps);
    } catch (const NumericalError& e) {
      // A step the user forced above the critical one is bad input (exit 2); otherwise the
      // failure is numerical (exit 1).
      const bool forced = o_.engine.time_step > 0 && o_.engine.allow_supercritical &&
                          o_.engine.time_step > engine_->critical_time_step();
      throw RunFailure{
          std::string(e.what()) +
              (forced
                   ? fmt::format(" (time.step = {:.4g} s was forced above the critical {:.4g} s)",
                                 o_.engine.time_step, engine_->critical_time_step())
                   : ""),
          forced ? 2 : 1};
    } catch (const std::exception& e) {
      // Not a ct2dem error: the engine failed before its own check caught the bad state (e.g. a
      // neighbour rebuild on non-finite positions). The state of the last output is kept.
      const bool forced =
          o_.engine.time_step > 0 && o_.engine.time_step > engine_->critical_time_step();
      engine_state_bad_ = true;
      throw RunFailure{
          fmt::format("oedometer: the engine failed at step {} ({}){}", engine_->step(), e.what(),
                      forced ? fmt::format("; time.step = {:.4g} s was forced above "
                                           "the critical {:.4g} s",
                                           o_.engine.time_step, engine_->critical_time_step())
                             : ""),
          forced ? 2 : 1};
    }
    if (CancelRequested()) throw RunFailure{"oedometer: cancelled", 1};
    if (compressing_) CheckHealth();
  }

  // Between the engine's own checks (every time.check_interval steps) an unstable step can blow
  // the sample apart and push both platens past the target; a cheap check after every chunk
  // catches it: non-finite positions, or kinetic energy above the engine's blow-up factor times
  // the energy put in.
  void CheckHealth() {
    const bool forced =
        o_.engine.time_step > 0 && o_.engine.time_step > engine_->critical_time_step();
    const auto& x = engine_->positions();
    for (size_t i = 0; i < engine_->num_owned(); ++i) {
      if (!std::isfinite(x[i].x) || !std::isfinite(x[i].y) || !std::isfinite(x[i].z)) {
        engine_state_bad_ = true;
        throw RunFailure{fmt::format("oedometer: step {}: ball {} has a non-finite position{}",
                                     engine_->step(), i, ForcedNote(forced)),
                         forced ? 2 : 1};
      }
    }
    const dem::Energy e = engine_->ComputeEnergy();
    const double put_in = stored0_ + std::abs(e.boundary_work) + 1e-30;
    if (e.kinetic > engine_->options().blowup_factor * put_in) {
      engine_state_bad_ = true;
      throw RunFailure{fmt::format("oedometer: step {}: kinetic energy {:.4g} J exceeds {} times "
                                   "the energy put in ({:.4g} J): the run is unstable{}",
                                   engine_->step(), e.kinetic, engine_->options().blowup_factor,
                                   put_in, ForcedNote(forced)),
                       forced ? 2 : 1};
    }
  }

  std::string ForcedNote(bool forced) const {
    if (!forced) return "";
    return fmt::format(" (time.step = {:.4g} s was forced above the critical {:.4g} s)",
                       o_.engine.time_step, engine_->critical_time_step());
  }

  // A time.step above the critical step of the assembled sample (its bonds and walls) is
  // refused before any work, as the engine refuses it (InvalidArgument naming both steps: exit
  // 2, nothing written), rather than after settling. Contacts made later can only lower the
  // critical step; the engine checks again when the compression starts.
  // The top platen before settling: just above the assembled column.
  double InitialPlatenZ() const { return res_.sample.height * (1 + 1e-6) + 1e-9; }

  void CheckRequestedStep() const {
    if (!(o_.engine.time_step > 0) || o_.engine.allow_supercritical) return;
    const Sample& s = res_.sample;
    SceneOptions eo = o_;
    eo.engine.allow_wall_overlap = true;
    Walls w;
    auto e = BuildEngine(eo, s, Positions(), o_.contact.friction, o_.wall_friction, o_.gravity,
                         false, InitialPlatenZ(), w);
    e->Initialize(seed_);
  }

  void Initialize() {
    try {
      engine_->Initialize(seed_);
    } catch (const InvalidArgument& e) {
      throw RunFailure{e.what(), 2};
    }
    res_.time_step = engine_->time_step();
    res_.critical_time_step = engine_->critical_time_step();
  }

  std::vector<Vec3> Positions() const {
    std::vector<Vec3> x(res_.sample.positions.size());
    for (size_t i = 0; i < x.size(); ++i) {
      x[i] = {res_.sample.positions[i][0], res_.sample.positions[i][1],
              res_.sample.positions[i][2]};
    }
    return x;
  }

  double TopOfBalls() const {
    double top = 0;
    const auto& x = engine_->positions();
    const auto& r = engine_->radii();
    for (size_t i = 0; i < engine_->num_owned(); ++i) top = std::max(top, x[i].z + r[i]);
    return top;
  }

  // Mean unbalanced force ratio (file comment of scene.h).
  double UnbalancedRatio() const {
    const auto& x = engine_->positions();
    const auto& r = engine_->radii();
    const auto& f = engine_->forces();
    const size_t n = engine_->num_owned();
    double fsum = 0;
    for (size_t i = 0; i < n; ++i) fsum += dem::Norm(f[i]);
    double csum = 0;
    int64_t count = 0;
    // Bonded neighbours touch with no load in an unloaded agglomerate; counting them would
    // dilute the mean contact force (by the bonds-per-contact ratio, ~100). A bonded pair counts
    // once, by its bond force, and only when it carries load.
    std::unordered_set<uint64_t> bonded;
    std::vector<double> bond_force;
    double f_max = 0;
    for (size_t b = 0; b < engine_->num_bonds(); ++b) {
      if (engine_->bond_status(b) != dem::BondStatus::kIntact) continue;
      const auto ij = engine_->bond_balls(b);
      bonded.insert(PairKey(ij[0], ij[1]));
      bond_force.push_back(std::abs(engine_->bond_normal_force(b)) +
                           dem::Norm(engine_->bond_shear_force(b)));
    }
    std::vector<double> contact_force;
    for (const Overlap& ov : FindOverlaps(x, r)) {
      if (bonded.count(PairKey(ov.i, ov.j))) continue;
      contact_force.push_back(ContactForce(engine_->contact(), r[ov.i], r[ov.j], ov.delta));
    }
    for (double v : bond_force) f_max = std::max(f_max, v);
    for (double v : contact_force) f_max = std::max(f_max, v);
    for (const auto* list : {&bond_force, &contact_force}) {
      for (double v : *list) {
        if (v > 1e-9 * f_max) {
          csum += v;
          ++count;
        }
      }
    }
    if (count == 0 || !(csum > 0)) return std::numeric_limits<double>::infinity();
    return (fsum / static_cast<double>(n)) / (csum / static_cast<double>(count));
  }

  // Translational kinetic energy (inertial mass) against Σ m g r. Rotation is left out: a ball
  // can spin about its contact normal with nothing to stop it (neither contact law has twisting
  // resistance, and an unbonded ball has no bond to twist), so a sample at rest may keep a
  // constant rotational energy forever (seen: 1e-3 of the scale, unbalanced ratio 1e-13).
  bool KineticSettled() const {
    const auto& r = engine_->radii();
    const auto& m = engine_->masses();
    const auto& v = engine_->velocities();
    double scale = 0, kinetic = 0;
    for (size_t i = 0; i < engine_->num_owned(); ++i) {
      scale += m[i] * o_.gravity * r[i];
      kinetic += 0.5 * m[i] * o_.engine.density_scale * dem::Norm2(v[i]);
    }
    return kinetic <= o_.kinetic_ratio * scale;
  }

  void Settle() {
    const Sample& s = res_.sample;
    const double friction =
        o_.deposition_friction >= 0 ? o_.deposition_friction : o_.contact.friction;
    std::vector<Vec3> start = Positions();
    double top_z = InitialPlatenZ();
    if (o_.rigid_settling && (o_.gravity > 0 || o_.seat_stress > 0)) {
      RigidSettleOptions ro;
      ro.modulus = o_.contact.modulus;
      ro.stiffness_ratio = o_.contact.stiffness_ratio;
      ro.friction = friction;
      ro.floor_friction = friction;
      ro.density = o_.density;
      ro.density_scale = o_.engine.density_scale;
      ro.gravity = o_.gravity;
      ro.local_damping =
          o_.deposition_damping >= 0 ? o_.deposition_damping : o_.engine.local_damping;
      ro.safety_factor = o_.engine.safety_factor;
      ro.equilibrium_ratio = o_.equilibrium_ratio;
      ro.kinetic_ratio = o_.kinetic_ratio;
      ro.max_steps = o_.max_settle_steps;
      ro.check_every = static_cast<int>(o_.check_every);
      ro.seat_stress = o_.seat_stress;
      LogInfo("settling {} agglomerates as rigid clumps under g = {} m/s^2", s.grains.size(),
              o_.gravity);
      const auto c0 = std::clock();
      const auto t0 = std::chrono::steady_clock::now();
      const RigidSettleResult rr = SettleRigid(s, o_.box, ro, [&](const RigidCheck& c) {
        LogDebug(
            "rigid settling: step {}, unbalanced force ratio {:.3g}, kinetic {:.3g} of the "
            "scale, seating stress {:.4g} Pa",
            c.step, c.unbalanced_ratio, c.kinetic, c.platen_stress);
        return !on_settle_ || on_settle_(c.step, c.unbalanced_ratio);
      });
      rigid_.steps = rr.steps;
      rigid_.time_step = rr.time_step;
      rigid_.ratio = rr.unbalanced_ratio;
      rigid_.cpu = static_cast<double>(std::clock() - c0) / CLOCKS_PER_SEC;
      rigid_.wall = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
      if (!rr.settled) {
        throw RunFailure{
            fmt::format("oedometer: the rigid grains did not settle in "
                        "deposition.max_steps = {} steps (unbalanced force ratio "
                        "{:.3g}, criterion {:.3g})",
                        o_.max_settle_steps, rr.unbalanced_ratio, o_.equilibrium_ratio),
            1};
      }
      for (size_t i = 0; i < start.size(); ++i) {
        start[i] = {rr.positions[i][0], rr.positions[i][1], rr.positions[i][2]};
      }
      if (o_.seat_stress > 0) {
        top_z = rr.platen_z;
        LogInfo("seating platen at {:.6g} m, {:.4g} Pa", rr.platen_z, rr.platen_stress);
      }
      LogInfo(
          "rigid clumps settled after {} steps (step {:.4g} s, {} neighbour list rebuilds); the "
          "bonded agglomerates take over",
          rr.steps, rr.time_step, rr.rebuilds);
    }
    // Rigid clumps at rest press into the floor and the cylinder by their elastic overlaps: the
    // bonded engine starts from those contacts (the walls stay where they are).
    SceneOptions eo = o_;
    if (o_.rigid_settling) eo.engine.allow_wall_overlap = true;
    engine_ = BuildEngine(eo, s, start, friction, o_.wall_friction, o_.gravity, false, top_z,
                          walls_, 0, 0, o_.deposition_damping);
    // The floor has the deposition friction while the sample settles (a grain alone on a
    // lubricated floor would slide on for ever); the side walls keep the compression's.
    engine_->plane(walls_.bottom).friction = friction;
    Initialize();
    LogInfo("settling {} agglomerates ({} balls, {} bonds) under g = {} m/s^2; time step {:.4g} s",
            s.grains.size(), s.radii.size(), s.bonds.size(), o_.gravity, res_.time_step);
    if (o_.gravity > 0) {
      for (;;) {
        Advance(o_.check_every);
        res_.settle_steps = engine_->step();
        const double ratio = UnbalancedRatio();
        LogDebug("settling: step {}, unbalanced force ratio {:.3g}, top of the balls {:.4g} m",
                 engine_->step(), ratio, TopOfBalls());
        if (on_settle_ && !on_settle_(engine_->step(), ratio)) {
          throw RunFailure{"oedometer: cancelled while settling", 1};
        }
        if (ratio <= o_.equilibrium_ratio && KineticSettled()) {
          settle_ratio_ = ratio;
          break;
        }
        if (engine_->step() >= o_.max_settle_steps) {
          throw RunFailure{fmt::format("oedometer: the sample did not settle in "
                                       "deposition.max_steps = {} steps (unbalanced force ratio "
                                       "{:.3g}, criterion {:.3g})",
                                       o_.max_settle_steps, ratio, o_.equilibrium_ratio),
                           1};
        }
      }
    }
    LogInfo("settled after {} steps", res_.settle_steps);
  }

  // Rebuilds the engine from the settled state for compression: real friction, wall friction,
  // energy tracking. Bonds restart with zero force at the settled geometry (their settling loads
  // are of the order of the grains' weight, negligible against MPa).
  void Compress() {
    const Sample& s = res_.sample;
    const std::vector<Vec3> settled = engine_->positions();
    settle_timings_ = engine_->timings();
    settle_timed_ = true;
    Walls w;
    engine_.reset();
    // Settled balls press slightly into the floor and the cylinder; the rebuilt walls start just
    // outside them (the engine refuses walls inside balls). The shift is the elastic overlap under
    // the grains' weight, far below a ball radius.
    double bottom_z = 0, radius = s.cylinder_radius;
    for (size_t i = 0; i < settled.size(); ++i) {
      bottom_z = std::min(bottom_z, settled[i].z - s.radii[i]);
      radius = std::max(radius, (o_.box ? std::max(std::abs(settled[i].x), std::abs(settled[i].y))
                                        : std::hypot(settled[i].x, settled[i].y)) +
                                    s.radii[i]);
    }
    bottom_z -= 1e-12 + 1e-9 * s.cylinder_radius * (bottom_z < 0);
    radius *= radius > s.cylinder_radius ? 1 + 1e-9 : 1;
    engine_ = BuildEngine(o_, s, settled, o_.contact.friction, o_.wall_friction,
                          o_.compression_gravity, true, 0, w, bottom_z, radius);
    walls_ = w;
    engine_->plane(walls_.top).point.z = 0;  // placed below after the balls are known
    {
      double top = 0;
      for (size_t i = 0; i < settled.size(); ++i) top = std::max(top, settled[i].z + s.radii[i]);
      engine_->plane(walls_.top).point.z = top * (1 + 1e-9) + 1e-12;
    }
    Initialize();
    compressing_ = true;
    gap0_ = Gap();
    z_start_.resize(settled.size());
    for (size_t i = 0; i < settled.size(); ++i) z_start_[i] = settled[i].z;
    const dem::Energy e0 = engine_->ComputeEnergy();
    stored0_ = e0.kinetic + e0.contact_strain + e0.bond_strain;

    // Initial grading and the breakage references.
    std::vector<double> d, v;
    Fragments(nullptr, &d, &v);
    res_.initial_grading = GradingFromParticles(d, v);
    const double d50 = res_.initial_grading.SizeAt(0.5);
    res_.hardin_cutoff =
        o_.hardin_cutoff > 0 ? o_.hardin_cutoff : HardinScaledCutoff(d50, 0.5e-3, d_min_);
    Record(0);
    Keep(res_.rows.back().stress_top, res_.initial_grading);

    d50_ = d50;
    speed_ = SpeedFor(0);
    LogInfo("compressing at {:.4g} m/s (strain rate {:.4g} 1/s{}) to {:.4g} Pa", speed_,
            speed_ / gap0_,
            o_.strain_rate > 0 || !o_.rate_follows_stress
                ? ""
                : ", rising with the stress to keep the inertial number",
            o_.target_stress);
    if (o_.control == SceneOptions::Control::kStrain) {
      StrainControl();
    } else {
      ServoControl();
    }
  }

  double Gap() const {
    return engine_->plane(walls_.top).point.z - engine_->plane(walls_.bottom).point.z;
  }
  double BottomStress() const {
    return -dem::Dot(engine_->plane_force(walls_.bottom), engine_->plane(walls_.bottom).normal) /
           area_;
  }
  double TopStress() const {
    return -dem::Dot(engine_->plane_force(walls_.top), engine_->plane(walls_.top).normal) / area_;
  }

  void CheckReachable(double stress) const {
    const double strain = 1 - Gap() / gap0_;
    double rmax = 0;
    for (double r : engine_->radii()) rmax = std::max(rmax, r);
    if (strain >= o_.max_strain || Gap() <= 2 * rmax) {
      throw RunFailure{
          fmt::format("oedometer: compression.target_stress = {:.4g} Pa cannot be reached: the "
                      "platen gap is down to {:.4g} m (strain {:.3f}, compression.max_strain = "
                      "{}) at a stress of {:.4g} Pa",
                      o_.target_stress, Gap(), strain, o_.max_strain, stress),
          2};
    }
  }

  // Platen speed (m/s) while the sample carries the vertical stress `stress`: the given strain
  // rate, or (compression.strain_rate = 0) the rate that keeps the inertial number
  // I = rate x D50 x sqrt(rho_scaled / sigma) at compression.inertial_number, with sigma the
  // stress carried now (compression.rate_follows_stress) or fixed at sigma_ref = target/100. The
  // stress used is clamped to [sigma_ref, target]: the loose start is never driven faster than
  // with the fixed rule, and the speed never exceeds the one at the target.
  double SpeedFor(double stress) const {
    if (o_.strain_rate > 0) return o_.strain_rate * gap0_;
    const double sigma_ref = std::max(o_.target_stress / 100, 1e3);
    const double sigma =
        o_.rate_follows_stress ? std::clamp(stress, sigma_ref, o_.target_stress) : sigma_ref;
    return o_.inertial_number * std::sqrt(sigma / (o_.density * o_.engine.density_scale)) / d50_ *
           gap0_;
  }

  void StrainControl() {
    bool approach = o_.approach_factor > 1;
    const double dt = engine_->time_step();
    int phase = 1;
    double strain_at_row = 0, stress_at_row = 0;
    size_t next_grading = 0;
    std::vector<double> grading_at = o_.grading_at;
    std::sort(grading_at.begin(), grading_at.end());
    double stress = 0, top_stress = 0;
    auto record = [&](int ph) {
      Record(ph);
      strain_at_row = res_.rows.back().strain;
      stress_at_row = std::min(res_.rows.back().stress_top, res_.rows.back().stress_bottom);
    };
    for (;;) {
      // The speed follows the stress (when asked); a chunk is compression.control_strain at the
      // current speed, so the stride in strain stays the same as the platen speeds up, and it
      // does not depend on the output settings (rows are taken at chunk ends: they never change
      // the run).
      // The stress the whole sample carries (as for the target): a platen striking a grain reads a
      // high stress for an instant, which must not speed the platen up.
      const double speed = SpeedFor(std::max(0.0, std::min(top_stress, BottomStress()))) *
                           (approach ? o_.approach_factor : 1.0);
      engine_->plane(walls_.top).velocity = {0, 0, phase == 2 ? speed : -speed};
      max_speed_ = std::max(max_speed_, speed);
      const int64_t chunk =
          std::max<int64_t>(1, static_cast<int64_t>(o_.control_strain * gap0_ / (speed * dt)));
      Advance(chunk);
      // The target counts when both platens carry it: a platen striking a lone grain reads a
      // high stress for an instant, the bottom platen only once the load crosses the sample.
      top_stress = TopStress();
      stress = std::min(top_stress, BottomStress());
      if (approach && top_stress >= o_.approach_fraction * o_.target_stress) approach = false;
      if (phase == 1) {
        while (next_grading < grading_at.size() && stress >= grading_at[next_grading]) {
          record(1);
          Keep(stress, LastGrading());
          ++next_grading;
        }
        if (stress >= o_.target_stress) {
          record(1);
          if (!(o_.unload_to > 0)) break;
          phase = 2;
          continue;
        }
        CheckReachable(stress);
      } else if (top_stress <= o_.unload_to) {
        record(2);
        break;
      }
      const double strain = 1 - Gap() / gap0_;
      const bool by_strain = std::abs(strain - strain_at_row) >= o_.output_strain;
      // Rows also every output.stress_step decades of stress, so that the elastic part of the
      // curve (little strain, two decades of stress) has enough points for the yield analysis.
      const bool by_stress = o_.output_stress_step > 0 && stress > 0 && stress_at_row > 0 &&
                             std::abs(std::log10(stress / stress_at_row)) >= o_.output_stress_step;
      if (by_strain || by_stress) record(phase);
    }
  }

  void ServoControl() {
    std::vector<double> levels = o_.stress_levels;
    if (levels.empty()) {
      for (int k = 0; k <= 10; ++k)
        levels.push_back(o_.target_stress * std::pow(100.0, (k - 10) / 10.0));
    }
    dem::PlaneWall& top = engine_->plane(walls_.top);
    // Proportional servo (PFC style), saturating at the platen speed when the error exceeds 10 %
    // of the level, and bounded for stability: gain·k_wall·Δt ≤ 0.5 with k_wall the stiffness of a
    // layer of balls under the platen.
    double r_mean = 0;
    for (double r : engine_->radii()) r_mean += r / static_cast<double>(engine_->radii().size());
    const double k_ball = o_.contact.modulus * kPi * r_mean;
    const double k_wall = k_ball * area_ / (4 * r_mean * r_mean);
    const double dt = engine_->time_step();
    for (double level : levels) {
      top.servo.enabled = true;
      top.servo.target_stress = level;
      top.servo.area = area_;
      top.servo.max_speed = speed_;
      top.servo.gain = std::min(speed_ / (0.1 * level), 0.5 * area_ / (k_wall * dt));
      int64_t steps = 0;
      for (;;) {
        Advance(o_.check_every);
        steps += o_.check_every;
        const double stress = TopStress();
        if (std::abs(stress - level) <= o_.servo_tolerance * level &&
            UnbalancedRatio() <= 10 * o_.equilibrium_ratio) {
          break;
        }
        CheckReachable(stress);
        if (steps >= o_.max_settle_steps) {
          throw RunFailure{fmt::format("oedometer: servo level {:.4g} Pa not held within {} "
                                       "steps (stress {:.4g} Pa)",
                                       level, steps, stress),
                           1};
        }
      }
      Record(3);
      for (double g : o_.grading_at) {
        if (std::abs(g - level) <= o_.servo_tolerance * level) {
          Keep(level, LastGrading());
        }
      }
    }
  }

  // Fragments of the current state: fragment of each ball, diameters, ball volumes.
  void Fragments(std::vector<uint32_t>* of_ball, std::vector<double>* diam,
                 std::vector<double>* vol) const {
    const std::vector<uint32_t> frag = FindFragments(*engine_);
    const auto& r = engine_->radii();
    uint32_t nf = 0;
    for (uint32_t f : frag) nf = std::max(nf, f + 1);
    std::vector<double> v(nf, 0), phi(nf, 1);
    for (size_t b = 0; b < frag.size(); ++b) {
      v[frag[b]] += SphereVolume(r[b]);
      phi[frag[b]] = phi_[res_.sample.ball_grain[b]];
    }
    if (diam) {
      diam->resize(nf);
      for (uint32_t f = 0; f < nf; ++f) (*diam)[f] = EquivalentDiameter(v[f] / phi[f]);
    }
    if (vol) *vol = v;
    if (of_ball) *of_ball = frag;
  }

  void Keep(double stress, Grading grading) {
    KeptGrading k;
    k.stress = stress;
    k.grading = std::move(grading);
    k.step = engine_->step();
    k.time = engine_->time();
    const auto& x = engine_->positions();
    for (size_t i = 0; i < engine_->num_owned(); ++i)
      k.positions.push_back({x[i].x, x[i].y, x[i].z});
    k.fragment = FindFragments(*engine_);
    for (size_t b = 0; b < engine_->num_bonds(); ++b) {
      k.bond_state.push_back(static_cast<uint8_t>(engine_->bond_status(b)));
    }
    res_.gradings.push_back(std::move(k));
  }

  Grading LastGrading() const {
    std::vector<double> d, v;
    Fragments(nullptr, &d, &v);
    return GradingFromParticles(d, v);
  }

  void Record(int phase) {
    OutputRow row;
    row.phase = phase;
    row.step = engine_->step();
    row.time = engine_->time();
    row.gap = Gap();
    row.strain = 1 - row.gap / gap0_;
    row.stress_top = TopStress();
    row.stress_bottom =
        -dem::Dot(engine_->plane_force(walls_.bottom), engine_->plane(walls_.bottom).normal) /
        area_;
    const double sv = 0.5 * (row.stress_top + row.stress_bottom);
    const double r_cyl = res_.sample.cylinder_radius;
    if (walls_.box) {
      double sum = 0;
      for (size_t k : walls_.side)
        sum += std::abs(dem::Dot(engine_->plane_force(k), engine_->plane(k).normal));
      row.stress_lateral = sum / (8 * r_cyl * row.gap);
    } else {
      row.stress_lateral =
          engine_->cylinder_normal_force_sum(walls_.cylinder) / (2 * kPi * r_cyl * row.gap);
    }
    row.k0 = sv > 0 ? row.stress_lateral / sv : 0;
    const double volume = area_ * row.gap;
    row.void_ratio_surface = volume > solid_surface_ ? VoidRatio(volume, solid_surface_) : 0;
    if (volume <= solid_surface_ && !warned_surface_) {
      // Balls fill only part of each surface; pulverised agglomerates (or soft contacts) can pack
      // into less than the grains' surface volume, where e_surface means nothing.
      warned_surface_ = true;
      LogWarning(
          "oedometer: step {}: the platen gap holds less than the grains' SH-surface volume; "
          "void_ratio_surface is clamped to 0 from here (use void_ratio_balls)",
          engine_->step());
    }
    row.void_ratio_balls = volume > solid_balls_ ? VoidRatio(volume, solid_balls_) : 0;
    row.void_ratio = o_.solid_from_surface ? row.void_ratio_surface : row.void_ratio_balls;
    row.broken_tension = engine_->broken_tension();
    row.broken_shear = engine_->broken_shear();
    row.bonds_intact =
        static_cast<int64_t>(engine_->num_bonds()) - row.broken_tension - row.broken_shear;

    // Coordination.
    const auto& x = engine_->positions();
    const auto& r = engine_->radii();
    std::unordered_set<uint64_t> bonded;
    for (size_t b = 0; b < engine_->num_bonds(); ++b) {
      if (engine_->bond_status(b) != dem::BondStatus::kIntact) continue;
      const auto ij = engine_->bond_balls(b);
      bonded.insert(PairKey(ij[0], ij[1]));
    }
    int64_t ball_pairs = static_cast<int64_t>(bonded.size());
    std::unordered_set<uint64_t> grain_pairs;
    const auto& bg = res_.sample.ball_grain;
    for (const Overlap& ov : FindOverlaps(x, r)) {
      if (!bonded.count(PairKey(ov.i, ov.j))) ++ball_pairs;
      if (bg[ov.i] != bg[ov.j]) grain_pairs.insert(PairKey(bg[ov.i], bg[ov.j]));
    }
    row.coordination_ball = 2.0 * static_cast<double>(ball_pairs) / static_cast<double>(r.size());
    row.coordination_grain = 2.0 * static_cast<double>(grain_pairs.size()) /
                             static_cast<double>(res_.sample.grains.size());

    // Fragments, grading, breakage.
    std::vector<double> d, v;
    std::vector<uint32_t> frag;
    Fragments(&frag, &d, &v);
    row.fragments = static_cast<int64_t>(d.size());
    {
      std::vector<double> ball_volume(r.size());
      for (size_t b = 0; b < r.size(); ++b) ball_volume[b] = SphereVolume(r[b]);
      row.single_ball_fraction = SingleBallFraction(frag, ball_volume);
    }
    const Grading g = GradingFromParticles(d, v);
    row.breakage_hardin =
        HardinBreakage(res_.initial_grading.size.empty() ? g : res_.initial_grading, g,
                       {.cutoff = res_.hardin_cutoff > 0 ? res_.hardin_cutoff : d_min_});
    EinavOptions eo{.fractal_dimension = o_.fractal_dimension, .d_min = d_min_, .d_max = 0};
    const Grading& g0 = res_.initial_grading.size.empty() ? g : res_.initial_grading;
    eo.d_max = g0.size.back();
    row.breakage_einav = d_min_ < eo.d_max ? EinavBreakage(g0, g, eo) : 0;
    row.unbalanced_ratio = UnbalancedRatio();

    // Energy budget since the start of compression.
    const dem::Energy e = engine_->ComputeEnergy();
    row.work_boundary = e.boundary_work;
    if (o_.compression_gravity > 0) {
      const auto& m = engine_->masses();
      double wg = 0;
      for (size_t i = 0; i < z_start_.size(); ++i) {
        wg += -o_.compression_gravity * m[i] * (x[i].z - z_start_[i]);
      }
      row.work_gravity = wg;
    }
    row.kinetic = e.kinetic;
    row.contact_strain = e.contact_strain;
    row.bond_strain = e.bond_strain;
    row.friction = e.friction;
    row.viscous = e.viscous;
    row.local_damping = e.local_damping;
    row.bond_released = e.bond_released;
    const double input = row.work_boundary + row.work_gravity;
    const double stored = row.kinetic + row.contact_strain + row.bond_strain - stored0_;
    const double dissipated = row.friction + row.viscous + row.local_damping + row.bond_released;
    row.balance_error = input > 0 ? (input - stored - dissipated) / input : 0;
    LogInfo(
        "step {} strain {:.4f}: sigma top {:.4g} Pa, bottom {:.4g} Pa, lateral {:.4g} Pa, e "
        "{:.4f}, bonds broken {}/{}, Br {:.4f} (Einav), energy error {:.2g}",
        row.step, row.strain, row.stress_top, row.stress_bottom, row.stress_lateral, row.void_ratio,
        row.broken_tension, row.broken_shear, row.breakage_einav, row.balance_error);
    res_.rows.push_back(row);
    last_x_.assign(x.begin(), x.begin() + engine_->num_owned());
    if (on_row_ && !on_row_(row)) throw RunFailure{"oedometer: cancelled", 1};
  }

  void Finish() {
    res_.positions.assign(engine_->positions().begin(),
                          engine_->positions().begin() + engine_->num_owned());
    bool finite = !engine_state_bad_;
    for (const Vec3& p : res_.positions) {
      finite = finite && std::isfinite(p.x) && std::isfinite(p.y) && std::isfinite(p.z);
    }
    if (!finite) {
      res_.positions = last_x_;
      if (res_.positions.empty()) res_.positions = Positions();
      res_.radii = res_.sample.radii;
      res_.fragment_of_ball.assign(res_.radii.size(), 0);
      res_.fragment_volume.clear();
      res_.fragment_diameter.clear();
      return;
    }
    res_.radii.assign(engine_->radii().begin(), engine_->radii().begin() + engine_->num_owned());
    Fragments(&res_.fragment_of_ball, &res_.fragment_diameter, &res_.fragment_volume);
    if (!res_.initial_grading.size.empty() && !res_.rows.empty()) {
      const double s = res_.rows.back().stress_top;
      if (res_.gradings.empty() || res_.gradings.back().stress != s || res_.gradings.size() == 1) {
        Keep(s, LastGrading());
      }
    }
  }

  SceneOptions o_;
  uint64_t seed_;
  RowCallback on_row_;
  SettleCallback on_settle_;
  OedometerResult res_;
  std::unique_ptr<dem::Engine> engine_;
  Walls walls_;
  double area_ = 0, solid_surface_ = 0, solid_balls_ = 0, d_min_ = 0;
  std::vector<double> phi_;
  double gap0_ = 0, speed_ = 0, max_speed_ = 0, d50_ = 0, stored0_ = 0, settle_ratio_ = 0;
  std::vector<double> z_start_;
  std::vector<Vec3> last_x_;  // positions at the last output, kept in case the engine's go bad
  bool engine_state_bad_ = false;
  bool compressing_ = false;
  bool warned_surface_ = false;
  double settle_wall_ = 0, settle_cpu_ = 0;
  dem::Timings settle_timings_;  // the bonded settling engine's passes
  bool settle_timed_ = false;    // settle_timings_ taken (engine_ is no longer the settling's)
  struct {
    int64_t steps = 0;
    double time_step = 0, ratio = 0, cpu = 0, wall = 0;
  } rigid_;
};

}  // namespace

std::vector<uint32_t> FindFragments(const dem::Engine& engine) {
  const size_t n = engine.num_owned();
  std::vector<uint32_t> parent(n);
  std::iota(parent.begin(), parent.end(), 0);
  auto find = [&](uint32_t a) {
    while (parent[a] != a) a = parent[a] = parent[parent[a]];
    return a;
  };
  for (size_t b = 0; b < engine.num_bonds(); ++b) {
    if (engine.bond_status(b) != dem::BondStatus::kIntact) continue;
    const auto ij = engine.bond_balls(b);
    const uint32_t a = find(ij[0]), c = find(ij[1]);
    // The smaller root wins, so a fragment's root is its smallest ball.
    if (a != c) parent[std::max(a, c)] = std::min(a, c);
  }
  std::vector<uint32_t> label(n, UINT32_MAX), out(n);
  uint32_t next = 0;
  for (uint32_t i = 0; i < n; ++i) {
    const uint32_t root = find(i);
    if (label[root] == UINT32_MAX) label[root] = next++;
    out[i] = label[root];
  }
  return out;
}

Json AnalyseCurve(const std::vector<OutputRow>& rows) {
  Json j = Json::MakeObject();
  std::vector<double> s, e, e_balls;
  double peak = 0;
  for (const auto& r : rows) peak = std::max(peak, r.stress_top);
  for (const auto& r : rows) {
    if (r.phase == 2) continue;
    // Points before the platen carries load (or 4 decades below the peak) are not on the
    // compression curve.
    if (!(r.stress_top > 1e-4 * peak)) continue;
    if (!s.empty() && r.stress_top <= s.back()) continue;  // loading branch, increasing stress
    s.push_back(r.stress_top);
    e.push_back(r.void_ratio);
    e_balls.push_back(r.void_ratio_balls);
  }
  j["curve_points"] = static_cast<int64_t>(s.size());
  if (s.size() < 5) return j;
  try {
    const YieldResult y = YieldStress(s, e);
    j["yield_stress_max_curvature"] = y.max_curvature_stress;
    j["yield_stress_casagrande"] = y.casagrande_stress;
    j["compression_index"] = -y.ncl.slope;
    j["ncl_r2"] = y.ncl.r2;
    j["ncl_from"] = y.ncl_from;
    // McDowell & de Bono's log e - log sigma slope over the same normal compression line, with
    // the chosen void ratio and with the balls' one (the surface void ratio tends to 0 once
    // grains are pulverised into balls that pack denser than they filled the grains, which bends
    // log e down; the balls' one counts the agglomerates' inner pores as voids and does not).
    const auto loglog = [&](const std::vector<double>& ev, const char* suffix) {
      bool positive = true;
      for (size_t i = 0; i < s.size(); ++i) positive = positive && (s[i] < y.ncl_from || ev[i] > 0);
      if (!positive) return;
      const LineFit f = LogLogSlope(s, ev, y.ncl_from);
      j[fmt::format("loglog_slope{}", suffix)] = -f.slope;
      j[fmt::format("loglog_r2{}", suffix)] = f.r2;
      if (f.slope < 0) j[fmt::format("size_effect_b_from_slope{}", suffix)] = 1 / (2 * -f.slope);
    };
    loglog(e, "");
    loglog(e_balls, "_balls");
  } catch (const InvalidArgument& err) {
    j["analysis_error"] = err.what();
  }
  return j;
}

OedometerResult RunOedometerScene(const std::vector<Agglomerate>& library,
                                  const SceneOptions& options, uint64_t seed,
                                  const RowCallback& on_row, const SettleCallback& on_settle) {
  Scene scene(library, options, seed, on_row, on_settle);
  return scene.Run();
}

}  // namespace ct2dem::oedometer
