#include "dem/oedometer/rigid_settle.h"

#include <gtest/gtest.h>

#include <cmath>
#include <numbers>

#include "core/error.h"
#include "tests/dem/oedometer/test_agglomerates.h"

namespace ct2dem::oedometer {
namespace {

using testing::LatticeEllipsoid;

constexpr double kPi = std::numbers::pi;

std::vector<Agglomerate> Library() {
  return {LatticeEllipsoid(1, 0.5e-3, 0.35e-3, 0.25e-3, 0.05e-3),
          LatticeEllipsoid(2, 0.4e-3, 0.4e-3, 0.3e-3, 0.05e-3)};
}

RigidSettleOptions Options() {
  RigidSettleOptions o;
  o.modulus = 1e8;
  o.friction = 0.3;
  o.density_scale = 100;
  o.gravity = 1e4;
  o.check_every = 200;
  o.max_steps = 400000;
  return o;
}

double Dist(const std::array<double, 3>& a, const std::array<double, 3>& b) {
  return std::hypot(a[0] - b[0], a[1] - b[1], a[2] - b[2]);
}

// `count` grains dropped into a cylinder `diameter` wide (seeded).
Sample DroppedColumn(int count, double diameter, uint64_t seed) {
  AssemblyOptions a;
  a.pick = Pick::kRandom;
  a.count = count;
  a.placement = Placement::kDrop;
  a.cylinder_diameter = diameter;
  return AssembleSample(Library(), a, seed);
}

double BallWeight(const RigidSettleOptions& o, double r) {
  return o.density * 4.0 / 3.0 * kPi * r * r * r * o.gravity;
}

// Normal force of the floor on a ball at rest (the wall law of rigid_settle.h, F = E*·π·r·δ).
double FloorForce(const RigidSettleOptions& o, const std::array<double, 3>& p, double r) {
  return p[2] < r ? o.modulus * kPi * r * (r - p[2]) : 0.0;
}

// A column of grains settles as rigid bodies. Checks:
//  - rigid: every distance between two balls of one grain is kept (to rounding of the rotation
//    updates, 1e-9 relative);
//  - statics: with frictionless walls the floor alone carries the weight of every grain, so the
//    floor's contact forces (from the final overlaps, F = E*·π·r·δ) sum to Σ M g. The residual
//    is bounded by the unbalanced force left at the stop: Σ|F_k| ≤ N R_f · (mean contact force),
//    and the mean contact force is at most the total weight here, so with R_f ≤ 1e-3 and N = 12
//    grains the relative residual is ≤ ~1.2e-2; 2e-2 leaves margin.
//  - nothing leaves the cylinder by more than the elastic overlap, and the column got lower.
TEST(RigidSettleTest, ColumnComesToRestAndTheFloorCarriesTheWeight) {
  const Sample s = DroppedColumn(12, 2.5e-3, 2);
  const RigidSettleOptions o = Options();
  const RigidSettleResult r = SettleRigid(s, false, o);
  ASSERT_TRUE(r.settled) << r.unbalanced_ratio;
  EXPECT_LE(r.unbalanced_ratio, o.equilibrium_ratio);
  ASSERT_EQ(r.positions.size(), s.radii.size());
  for (const PlacedGrain& g : s.grains) {
    for (uint32_t b = g.ball_begin + 1; b < g.ball_end; ++b) {
      const double d0 = Dist(s.positions[b], s.positions[g.ball_begin]);
      EXPECT_NEAR(Dist(r.positions[b], r.positions[g.ball_begin]), d0, 1e-9 * d0);
    }
  }
  double weight = 0, floor = 0, top0 = 0, top = 0;
  for (size_t b = 0; b < s.radii.size(); ++b) {
    const double rad = s.radii[b];
    const auto& p = r.positions[b];
    weight += BallWeight(o, rad);
    floor += FloorForce(o, p, rad);
    EXPECT_LE(std::hypot(p[0], p[1]) + rad, s.cylinder_radius + 0.01 * rad) << b;
    EXPECT_GE(p[2], 0.99 * rad) << b;  // overlaps under ~10 grains' weight are ≪ 1 % of r
    top0 = std::max(top0, s.positions[b][2] + rad);
    top = std::max(top, p[2] + rad);
  }
  EXPECT_NEAR(floor / weight, 1.0, 2e-2);
  EXPECT_LT(top, top0);
  EXPECT_GT(r.time_step, 0);
}

// Grains that touch only the walls (few grains in a wide cylinder): the unbalanced force ratio
// counts the ball-wall contacts (before, it had no contact to divide by and stayed infinite), and
// the floor's friction stops a grain that tips over and slides (on a frictionless floor nothing
// resists the slide: local damping acts only on a net force). Two grains, 6 mm wide: they land
// apart. The floor carries their weight within the bound of the first test (N = 2: 2e-3).
TEST(RigidSettleTest, GrainsAloneOnTheFloorComeToRest) {
  const Sample s = DroppedColumn(2, 6e-3, 5);
  RigidSettleOptions o = Options();
  o.max_steps = 200000;
  const RigidSettleResult r = SettleRigid(s, false, o);
  ASSERT_TRUE(r.settled) << r.unbalanced_ratio;
  EXPECT_LE(r.unbalanced_ratio, o.equilibrium_ratio);
  double weight = 0, floor = 0;
  for (size_t b = 0; b < s.radii.size(); ++b) {
    weight += BallWeight(o, s.radii[b]);
    floor += FloorForce(o, r.positions[b], s.radii[b]);
  }
  EXPECT_NEAR(floor / weight, 1.0, 2e-3);
  o.floor_friction = -0.1;
  EXPECT_THROW(SettleRigid(s, false, o), InvalidArgument);
}

// With a seating platen the floor carries the weight plus the seating load (frictionless walls),
// the platen holds its stress, and the column ends under it: no ball overlaps the platen by more
// than the whole seating load could press it.
TEST(RigidSettleTest, SeatingPlatenHoldsItsStress) {
  const Sample s = DroppedColumn(12, 2.5e-3, 2);
  RigidSettleOptions o = Options();
  o.seat_stress = 2e3;
  const RigidSettleResult r = SettleRigid(s, false, o);
  ASSERT_TRUE(r.settled) << r.unbalanced_ratio << " " << r.platen_stress << " " << r.platen_z;
  EXPECT_NEAR(r.platen_stress, o.seat_stress, o.seat_tolerance * o.seat_stress);
  const double area = kPi * s.cylinder_radius * s.cylinder_radius;
  double weight = 0, floor = 0;
  for (size_t b = 0; b < s.radii.size(); ++b) {
    const double rad = s.radii[b];
    const auto& p = r.positions[b];
    weight += BallWeight(o, rad);
    floor += FloorForce(o, p, rad);
    // No ball presses into the platen deeper than the whole seating load would push it.
    const double delta_max = r.platen_stress * area / (o.modulus * kPi * rad);
    EXPECT_LE(p[2] + rad - r.platen_z, delta_max * (1 + 1e-6)) << b;
  }
  // Residual as in the test above (R_f ≤ 1e-3 over 12 grains), plus the servo tolerance on the
  // seating share of the load.
  const double load = weight + r.platen_stress * area;
  EXPECT_NEAR(floor / load, 1.0, 2e-2);
}

TEST(RigidSettleTest, DeterministicAndValidated) {
  const Sample s = DroppedColumn(5, 2e-3, 5);
  RigidSettleOptions o = Options();
  o.max_steps = 3000;  // the state after a fixed number of steps, settled or not
  const RigidSettleResult r1 = SettleRigid(s, true, o), r2 = SettleRigid(s, true, o);
  EXPECT_EQ(r1.positions, r2.positions);
  EXPECT_EQ(r1.steps, r2.steps);
  o.local_damping = 1;
  EXPECT_THROW(SettleRigid(s, false, o), InvalidArgument);
  o = Options();
  o.safety_factor = 0;
  EXPECT_THROW(SettleRigid(s, false, o), InvalidArgument);
  EXPECT_THROW(SettleRigid(Sample{}, false, Options()), InvalidArgument);
}

// The pair list's extra skin trades list rebuilds against pairs per step and must not change
// the result: pairs beyond r_i + r_j carry no force (their shear is reset), and the time step
// is taken from the pairs within the time-step skin, on the same schedule, whatever the list
// holds. So positions are bit-identical between a list rebuilt nearly every step (extra skin
// 1e-3 of a radius) and the default and a wide one.
TEST(RigidSettleTest, ListSkinChangesOnlyTheRunTime) {
  const Sample s = DroppedColumn(8, 2.5e-3, 7);
  RigidSettleOptions o = Options();
  o.max_steps = 3000;
  o.list_skin = 1e-3;
  const RigidSettleResult tight = SettleRigid(s, false, o);
  o.list_skin = 1.0;
  const RigidSettleResult normal = SettleRigid(s, false, o);
  o.list_skin = 3.0;
  const RigidSettleResult wide = SettleRigid(s, false, o);
  EXPECT_EQ(tight.positions, normal.positions);
  EXPECT_EQ(tight.positions, wide.positions);
  EXPECT_EQ(tight.time_step, normal.time_step);
  EXPECT_EQ(tight.steps, wide.steps);
  EXPECT_GT(tight.rebuilds, 3 * normal.rebuilds);
  EXPECT_GE(normal.rebuilds, wide.rebuilds);
  o.list_skin = 0;
  EXPECT_THROW(SettleRigid(s, false, o), InvalidArgument);
}

}  // namespace
}  // namespace ct2dem::oedometer
