// Numerical stress tests of the DEM engine (issue 9, small versions; their bench-size versions
// are `dem_stress_bench`, bench/dem/stress_bench.cc, with results in bench/dem/STRESS.md):
// stiffness ratio 1e4 between walls and balls, radius ratio 10, a time step at 0.9–1.0×
// the critical step, bonds 1e4× stiffer than contacts. Each case either conserves energy within
// the stated error, or stops with a NumericalError and leaves a finite (last good) state: never
// NaN.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <string>

#include "core/error.h"
#include "dem/engine.h"

namespace ct2dem::dem {
namespace {

constexpr double kR = 1e-3;    // m
constexpr double kRho = 2650;  // kg/m³
constexpr double kE = 1e8;     // Pa, linear effective modulus

ContactParams Elastic(ContactModel model = ContactModel::kLinear) {
  ContactParams c;
  c.model = model;
  c.modulus = model == ContactModel::kLinear ? kE : 7e10;
  c.restitution = 1.0;
  c.friction = 0.5;
  return c;
}

EngineOptions Undamped(double safety) {
  EngineOptions o;
  o.local_damping = 0;
  o.safety_factor = safety;
  o.check_interval = 200;
  return o;
}

bool AllFinite(const Engine& e) {
  for (size_t i = 0; i < e.num_balls(); ++i) {
    for (const Vec3* v : {&e.positions()[i], &e.velocities()[i], &e.angular_velocities()[i]}) {
      if (!std::isfinite(v->x) || !std::isfinite(v->y) || !std::isfinite(v->z)) return false;
    }
  }
  return true;
}

double Mechanical(const Engine& e) {
  const Energy en = e.ComputeEnergy();
  return en.kinetic + en.contact_strain + en.bond_strain - en.boundary_work - en.gravity_work;
}

// Largest relative drift of the mechanical energy over `chunks` × `steps` steps.
double Drift(Engine& e, int chunks, int steps) {
  const double e0 = Mechanical(e);
  double worst = 0;
  for (int k = 0; k < chunks; ++k) {
    e.Run(steps);
    worst = std::max(worst, std::abs(Mechanical(e) - e0) / e0);
  }
  return worst;
}

// Two balls stacked on a floor 1e4× stiffer than the ball–ball contact, dropped onto it.
Engine StiffFloor(double safety, double time_step = 0) {
  EngineOptions o = Undamped(safety);
  o.time_step = time_step;
  o.allow_supercritical = time_step > 0;
  Engine e(Elastic(), BondParams{}, o);
  e.AddBall({0, 0, 1.001 * kR}, kR, kRho);
  e.AddBall({0, 0, 3.002 * kR}, kR, kRho);
  PlaneWall floor;
  floor.stiffness_factor = 1e4;
  e.AddPlane(floor);
  e.Initialize(1);
  e.mutable_velocities()[0] = {0, 0, -0.1};
  e.mutable_velocities()[1] = {0, 0, -0.1};
  return e;
}

TEST(StressTest, WallStiffnessRatio1e4ConservesEnergy) {
  Engine e = StiffFloor(0.1);
  // The critical step follows the stiff wall: √(m/k_wall) is 100× below the ball–ball one.
  const double m = kRho * 4.0 / 3.0 * M_PI * kR * kR * kR;
  const double k_wall = 1e4 * kE * M_PI * kR;
  EXPECT_LT(e.critical_time_step(), std::sqrt(m / k_wall) * 1.0001);
  // Energy drift ≤ 1e-3: velocity Verlet at 0.1× the critical step errs by ≈ (ω dt)²/8 inside
  // the stiff contact and returns to the exact energy after it; 1e-3 bounds that with margin.
  EXPECT_LT(Drift(e, 50, 200), 1e-3);
  EXPECT_TRUE(AllFinite(e));
}

TEST(StressTest, WallStiffnessRatio1e4WithTheSoftStepStopsCleanly) {
  // A step chosen for the soft ball–ball contact only is 100× above the wall's: the run must
  // stop with a NumericalError naming the step, and keep the last good (finite) state.
  const double m = kRho * 4.0 / 3.0 * M_PI * kR * kR * kR;
  const double soft = std::sqrt(m / (kE * M_PI * kR / 2));
  Engine e = StiffFloor(0.25, 0.25 * soft);
  try {
    e.Run(200000);
    FAIL() << "no numerical error";
  } catch (const NumericalError& err) {
    EXPECT_NE(std::string(err.what()).find("step"), std::string::npos) << err.what();
  }
  EXPECT_TRUE(AllFinite(e));
}

TEST(StressTest, RadiusRatio10ConservesEnergy) {
  // A big ball (10 r) hit by small balls from three sides, no damping. The critical step is the
  // small balls' (m ∝ r³, k ∝ r). Drift ≤ 1e-3 at 0.2× critical (see the wall case).
  Engine e(Elastic(), BondParams{}, Undamped(0.2));
  const double big = 10 * kR;
  e.AddBall({0, 0, 0}, big, kRho);
  const Vec3 dirs[3] = {{1, 0, 0}, {0, 1, 0}, {0, 0, 1}};
  for (const Vec3& d : dirs) e.AddBall(d * (big + 1.01 * kR), kR, kRho);
  e.Initialize(1);
  for (int k = 1; k <= 3; ++k) e.mutable_velocities()[k] = dirs[k - 1] * -0.2;
  EXPECT_LT(Drift(e, 40, 500), 1e-3);
  EXPECT_TRUE(AllFinite(e));
  // The small balls bounced off: all three moving away from the big one at the end.
  for (int k = 1; k <= 3; ++k) EXPECT_GT(Dot(e.velocities()[k], dirs[k - 1]), 0);
}

// A chain of 5 bonded balls with bonds `ratio`× stiffer than the contacts, stretched and
// twisted, free (no walls, no damping).
Engine StiffBonds(double ratio, double safety, double time_step = 0) {
  EngineOptions o = Undamped(safety);
  o.time_step = time_step;
  o.allow_supercritical = time_step > 0;
  BondParams b;
  b.modulus = ratio * kE;
  b.unbreakable = true;
  Engine e(Elastic(), b, o);
  for (int k = 0; k < 5; ++k) e.AddBall({2 * kR * k, 0, 0}, kR, kRho);
  for (uint32_t k = 0; k + 1 < 5; ++k) e.AddBond(k, k + 1);
  e.Initialize(1);
  e.mutable_velocities()[4] = {0.01, 0.005, 0};
  e.mutable_angular_velocities()[0] = {1, 0, 2};
  return e;
}

class CriticalFractionTest : public ::testing::TestWithParam<double> {};

TEST_P(CriticalFractionTest, StiffBondsAtTheCriticalStepStayBounded) {
  // Bonds 1e4× stiffer than contacts at 0.9 and 1.0× the critical step √(m/Σk): the bound is
  // below the velocity-Verlet limit 2/ω_max, so the run stays stable, but the energy error is
  // large (not conserved to 1e-3): ≤ 20 % here, the (ω dt)²/8-type error of the stiffest mode.
  // A result at this step is usable only for the stated error; dem_stress_bench's crush_1e4
  // case quantifies it on the crushing strength (bench/dem/STRESS.md).
  Engine e = StiffBonds(1e4, GetParam());
  EXPECT_LT(Drift(e, 50, 200), 0.2);
  EXPECT_TRUE(AllFinite(e));
}

INSTANTIATE_TEST_SUITE_P(Fractions, CriticalFractionTest, ::testing::Values(0.9, 1.0),
                         [](const auto& p) { return p.param == 0.9 ? "x0_9" : "x1_0"; });

TEST(StressTest, StiffBondsConserveEnergyAtASmallStep) {
  // The same chain at 0.05× the critical step: drift ≤ 1e-3.
  Engine e = StiffBonds(1e4, 0.05);
  EXPECT_LT(Drift(e, 50, 400), 1e-3);
}

TEST(StressTest, StiffBondsWithTheContactStepStopCleanly) {
  // The step of the contacts alone is 100× above the bonds' critical step: NumericalError, last
  // good state finite.
  const double m = kRho * 4.0 / 3.0 * M_PI * kR * kR * kR;
  const double contact = std::sqrt(m / (kE * M_PI * kR / 2));
  Engine e = StiffBonds(1e4, 0.25, 0.25 * contact);
  EXPECT_THROW(e.Run(200000), NumericalError);
  EXPECT_TRUE(AllFinite(e));
}

TEST(StressTest, BondOutsideTheVerletListActsAsInside) {
  // A bond whose balls start 3 radii apart (gap above the skin: not in the pair list, updated by
  // the separate bond pass) has the same axial stiffness as one between touching balls:
  // k = k̄n Ā with k̄n = Ē/(r_i + r_j) for both (incremental law: the gap does not enter), to
  // rounding. Compare the normal force after the same imposed stretch.
  auto force = [](double gap) {
    EngineOptions o = Undamped(0.1);
    BondParams b;
    b.modulus = kE;
    b.unbreakable = true;
    Engine e(Elastic(), b, o);
    e.AddBall({0, 0, 0}, kR, kRho);
    e.AddBall({2 * kR + gap, 0, 0}, kR, kRho);
    e.AddBond(0, 1, kR);
    e.SetDriven(0, true);
    e.SetDriven(1, true);
    e.Initialize(1);
    e.mutable_velocities()[1] = {1e-3, 0, 0};
    const int64_t steps = 1000;
    e.Run(steps);
    const double stretch = 1e-3 * e.time_step() * steps;
    return e.bond_normal_force(0) / stretch;
  };
  const double kn_a = kE / (2 * kR) * M_PI * kR * kR;
  EXPECT_NEAR(force(0) / kn_a, 1.0, 1e-9);
  EXPECT_NEAR(force(3 * kR) / kn_a, 1.0, 1e-9);
}

// --- friction work (track_energy) ---
//
// The energy budget with sliding: stored (kinetic + contact strain) + dissipated (friction,
// dashpots, damping) − work put in (walls, gravity) is constant up to the integrator's own
// error, which for velocity Verlet is second order in the step. The engine's friction work
// (dem/engine.cc, PairPass) is the trapezoid of the shear spring's increment minus its stored
// energy; the estimate it replaced (slip distance × the end-of-step limit) was first order: it
// fails every bound below by 10–10⁴×.

double Budget(const Engine& e) {
  const Energy en = e.ComputeEnergy();
  return en.kinetic + en.contact_strain + en.bond_strain + en.friction + en.viscous +
         en.local_damping + en.bond_released - en.boundary_work - en.gravity_work;
}

// Largest |budget − budget₀| over `chunks` checkpoints of a run of `steps` steps.
double BudgetError(Engine& e, int64_t steps, int chunks) {
  const double b0 = Budget(e);
  double worst = 0;
  for (int k = 0; k < chunks; ++k) {
    e.Run(std::max<int64_t>(1, steps / chunks));
    worst = std::max(worst, std::abs(Budget(e) - b0));
  }
  return worst;
}

constexpr double kG = 9.81;  // m/s²

// A ball (r = 1 mm, no dashpot, no damping) launched at v0 along a floor with friction μ under
// gravity, without spin; it starts at half its equilibrium overlap, so the normal force
// oscillates between 0.5 and 1.5 m g while it slides (the limit μ F_n changes every step:
// where the old estimate went wrong).
Engine SlidingBall(double safety, double mu, double v0) {
  ContactParams c = Elastic();
  c.friction = mu;
  EngineOptions o = Undamped(safety);
  o.gravity = {0, 0, -kG};
  o.track_energy = true;
  o.allow_wall_overlap = true;
  o.check_interval = 1000;
  Engine e(c, BondParams{}, o);
  const double m = kRho * 4.0 / 3.0 * M_PI * kR * kR * kR;
  const double kn = kE * M_PI * kR;  // ball–plane k_n of the linear model (factor 1)
  e.AddBall({0, 0, kR - 0.5 * m * kG / kn}, kR, kRho);
  e.AddPlane(PlaneWall{});
  e.Initialize(1);
  e.mutable_velocities()[0] = {v0, 0, 0};
  return e;
}

TEST(StressTest, SlidingOnAPlaneDissipatesCoulombWorkAndTheBudgetCloses) {
  // Coulomb: the friction μ m g decelerates the ball and spins it up (I = 2/5 m r²) until it
  // rolls, at t* = 2 v0/(7 μ g) and v = 5/7 v0; the contact point slips v0²/(7 μ g), so the
  // friction dissipates D = μ m g · v0²/(7 μ g) = m v0²/7, whatever μ (here t* = 29 ms).
  const double mu = 0.5, v0 = 0.5;
  const double m = kRho * 4.0 / 3.0 * M_PI * kR * kR * kR;
  const double kn = kE * M_PI * kR, ks = kn;  // κ* = 1
  const double k0 = 0.5 * m * v0 * v0, d_exact = m * v0 * v0 / 7;
  // The budget's error is the integrator's on the contact's stiff modes: velocity Verlet's
  // energy in a mode of frequency ω oscillates by (ω dt)²/4 of it. The modes are the normal
  // bounce (energy ½ k_n (δ_eq/2)²) and the tangential spring against the ball's inertia
  // (at most (μ · 1.5 m g)²/(2 k_s)), whose ω² = k_s (1/m + r²/I) = 3.5 k_s/m is above the
  // ω² = k/m the critical step is set from: ω dt ≤ ~2 f at f × critical. So the bound is
  // (2 f)²/4 = f² of those energies (measured 0.2–0.25 of it at 0.1–0.8×); the old estimate
  // was off by 1e-5 K0 at 0.2× (first order: twice that at 0.4×), 10⁴× this bound.
  const double delta_eq = m * kG / kn;
  const double e_modes =
      0.5 * kn * (0.25 * delta_eq * delta_eq) + std::pow(mu * 1.5 * m * kG, 2) / (2 * ks);
  for (double f : {0.2, 0.4}) {
    SCOPED_TRACE(f);
    Engine e = SlidingBall(f, mu, v0);
    const int64_t steps = std::llround(0.06 / e.time_step());  // 2 t*: slides, then rolls
    const double err = BudgetError(e, steps, 60);
    EXPECT_LT(err, f * f * e_modes) << err / k0;
    // The dissipated energy against Coulomb's: the normal force's mean over the slip is m g
    // up to the unfinished last bounce (period 37 µs against t* = 29 ms, amplitude 0.5 m g):
    // ≤ 0.5 · 37e-6/(π · 29e-3) = 2e-4 relative, measured 5.5e-7 at every step; 5e-6 (the
    // old estimate: 3e-5 at 0.2×, 6e-5 at 0.4×).
    const Energy en = e.ComputeEnergy();
    EXPECT_NEAR(en.friction / d_exact, 1, 5e-6);
    EXPECT_NEAR(e.velocities()[0].x / v0, 5.0 / 7.0, 1e-4);  // rolling
    EXPECT_NEAR(e.angular_velocities()[0].y * kR / v0, 5.0 / 7.0, 1e-4);
    EXPECT_TRUE(AllFinite(e));
  }
}

// Ball j (spinning) strikes ball i (at rest, spinning about another axis) obliquely, 30°
// off the line of centres: the contact slides, the slip direction and the normal force change
// through the contact (free balls, no walls, no damping).
Engine Oblique(double safety, double mu) {
  ContactParams c = Elastic();
  c.friction = mu;
  EngineOptions o = Undamped(safety);
  o.track_energy = true;
  Engine e(c, BondParams{}, o);
  e.AddBall({0, 0, 0}, kR, kRho);
  e.AddBall({-1.75 * kR, 1.0 * kR, 0}, kR, kRho);
  e.Initialize(1);
  e.mutable_velocities()[1] = {0.5, 0, 0};
  e.mutable_angular_velocities()[1] = {0, 0, 300};
  e.mutable_angular_velocities()[0] = {0, 100, 0};
  return e;
}

TEST(StressTest, ObliqueFrictionalCollisionClosesItsBudget) {
  // Stated f²/4 of the energy (the shadow-energy error of velocity Verlet at f × critical,
  // the bench's bound without its 1e-3 allowance for contacts opening mid-step). Measured
  // 2.5e-4, 6.4e-4 and 2.6e-3 at 0.05, 0.1 and 0.2×: the same as the frictionless twin of
  // this collision (1.3e-4, 6.4e-4, 1.9e-3), i.e. the integration's error, not the friction
  // accounting's. The old estimate gave 4.1e-3, 8.3e-3, 1.8e-2 (first order).
  for (double f : {0.05, 0.1, 0.2}) {
    SCOPED_TRACE(f);
    for (double mu : {0.5, 0.0}) {
      Engine e = Oblique(f, mu);
      const double k0 = e.ComputeEnergy().kinetic;
      const int64_t steps = std::llround(2e-4 / e.time_step());  // in at 40 µs, out at 60 µs
      const double err = BudgetError(e, steps, 100) / k0;
      EXPECT_LT(err, f * f / 4) << "mu " << mu;
      const Energy en = e.ComputeEnergy();
      if (mu > 0) {
        EXPECT_GT(en.friction, 0.1 * k0);  // it slid (14 % of the energy dissipated)
      } else {
        EXPECT_LT(std::abs(en.friction), 1e-12 * k0);  // μ = 0: nothing (rounding only)
      }
      EXPECT_EQ(e.CountContacts(), 0);  // apart again
      EXPECT_TRUE(AllFinite(e));
    }
  }
}

// 27 balls (3 × 3 × 3, r = 1 mm, friction 0.5) rattling in a closed box at up to 0.5 m/s, with
// local damping 0.7 and no gravity: the damping takes most of the energy out.
Engine Rattling(double safety) {
  EngineOptions o = Undamped(safety);
  o.local_damping = 0.7;
  o.track_energy = true;
  Engine e(Elastic(), BondParams{}, o);
  const double pitch = 2.2 * kR, side = 3 * pitch;
  for (int k = 0; k < 3; ++k) {
    for (int j = 0; j < 3; ++j) {
      for (int i = 0; i < 3; ++i) {
        e.AddBall({1.1 * kR + i * pitch, 1.1 * kR + j * pitch, 1.1 * kR + k * pitch}, kR, kRho);
      }
    }
  }
  const Vec3 normals[3] = {{1, 0, 0}, {0, 1, 0}, {0, 0, 1}};
  for (const Vec3& n : normals) {
    PlaneWall lo, hi;
    lo.normal = n;
    hi.point = n * side;
    hi.normal = n * -1.0;
    e.AddPlane(lo);
    e.AddPlane(hi);
  }
  e.Initialize(1);
  uint64_t state = 12345;  // a fixed LCG: the same velocities on every platform
  auto u = [&] {
    state = state * 6364136223846793005ull + 1442695040888963407ull;
    return static_cast<double>(state >> 11) / 9007199254740992.0 * 2 - 1;
  };
  for (Vec3& v : e.mutable_velocities()) v = Vec3{u(), u(), u()} * 0.5;
  return e;
}

TEST(StressTest, LocalDampingWorkClosesTheBudget) {
  // The local damping's work is taken at the velocity each step ends with (dem/engine.cc,
  // GatherIntegrate): velocity Verlet's own work, so the budget closes to second order; stated
  // f²/4 of the initial energy, as the free cases. Measured 1.1e-4, 3.4e-4 and 1.6e-3 at 0.1,
  // 0.2 and 0.4× (83 % of the energy to the damping, 17 % to friction). At the half-step
  // velocity (before session 6) it was 6.7e-3, 1.4e-2, 3.1e-2: first order, 2.7× the bound at
  // 0.1×.
  for (double f : {0.1, 0.2, 0.4}) {
    SCOPED_TRACE(f);
    Engine e = Rattling(f);
    const double k0 = e.ComputeEnergy().kinetic;
    const int64_t steps = std::llround(4e-3 / e.time_step());
    const double err = BudgetError(e, steps, 50) / k0;
    const Energy en = e.ComputeEnergy();
    EXPECT_LT(err, f * f / 4);
    EXPECT_GT(en.local_damping, 0.5 * k0);  // the damping took most of it
    EXPECT_GT(en.friction, 0.0);
    EXPECT_LT(en.kinetic, 0.05 * k0);
    EXPECT_TRUE(AllFinite(e));
  }
}

}  // namespace
}  // namespace ct2dem::dem
