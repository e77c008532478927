// Numerical stress tests of the DEM engine (issue 9, small versions; their bench-size versions
// are `dem_stress_bench`, bench/dem/stress_bench.cc, with results in bench/dem/STRESS.md):
// stiffness ratio 1e4 between walls and balls, radius ratio 10, a time step at 0.9–1.0×
// the critical step, bonds 1e4× stiffer than contacts. Each case either conserves energy within
// the stated error, or stops with a NumericalError and leaves a finite (last good) state: never
// NaN.
#include <gtest/gtest.h>

#include <cmath>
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

}  // namespace
}  // namespace ct2dem::dem
