#include "dem/oedometer/assembly.h"

#include <gtest/gtest.h>

#include <cmath>

#include "core/error.h"
#include "core/h5.h"
#include "core/provenance.h"
#include "dem/oedometer/analysis.h"
#include "tests/dem/oedometer/test_agglomerates.h"
#include "tests/support/test_support.h"

namespace ct2dem::oedometer {
namespace {

using testing::LatticeEllipsoid;

std::vector<Agglomerate> Library() {
  return {LatticeEllipsoid(3, 1.0e-3, 0.7e-3, 0.5e-3, 0.1e-3),
          LatticeEllipsoid(8, 0.6e-3, 0.6e-3, 0.6e-3, 0.1e-3),
          LatticeEllipsoid(11, 0.8e-3, 0.5e-3, 0.4e-3, 0.08e-3)};
}

void ExpectNoOverlapInside(const Sample& s) {
  const double eps = 1e-12;
  for (size_t i = 0; i < s.grains.size(); ++i) {
    const auto& a = s.grains[i];
    const double rho = std::hypot(a.sphere_center[0], a.sphere_center[1]);
    EXPECT_LE(rho + a.sphere_radius, s.cylinder_radius + eps) << i;
    EXPECT_GE(a.sphere_center[2] - a.sphere_radius, -eps) << i;
    EXPECT_LE(a.sphere_center[2] + a.sphere_radius, s.height + eps) << i;
    for (size_t j = i + 1; j < s.grains.size(); ++j) {
      const auto& b = s.grains[j];
      const double d = std::hypot(a.sphere_center[0] - b.sphere_center[0],
                                  a.sphere_center[1] - b.sphere_center[1],
                                  a.sphere_center[2] - b.sphere_center[2]);
      EXPECT_GE(d, a.sphere_radius + b.sphere_radius) << i << " " << j;
    }
  }
  // Every ball lies inside its grain's bounding sphere, hence inside the cylinder.
  for (size_t b = 0; b < s.radii.size(); ++b) {
    const auto& g = s.grains[s.ball_grain[b]];
    const double d =
        std::hypot(s.positions[b][0] - g.sphere_center[0], s.positions[b][1] - g.sphere_center[1],
                   s.positions[b][2] - g.sphere_center[2]);
    EXPECT_LE(d + s.radii[b], g.sphere_radius * (1 + 1e-9) + eps) << b;
  }
}

TEST(AssemblyTest, RandomPicksDoNotOverlapAndStayInside) {
  AssemblyOptions o;
  o.pick = Pick::kRandom;
  o.count = 60;
  const Sample s = AssembleSample(Library(), o, 7);
  ASSERT_EQ(s.grains.size(), 60u);
  ExpectNoOverlapInside(s);
  EXPECT_TRUE(s.warnings.empty());
  // The default diameter is 5 × the largest grain (2·∛(abc) of grain 3).
  EXPECT_NEAR(2 * s.cylinder_radius, 5 * 2 * std::cbrt(1.0e-3 * 0.7e-3 * 0.5e-3), 1e-15);
  size_t balls = 0, bonds = 0;
  for (const auto& g : s.grains) {
    balls += g.ball_end - g.ball_begin;
    bonds += g.bond_end - g.bond_begin;
  }
  EXPECT_EQ(balls, s.radii.size());
  EXPECT_EQ(bonds, s.bonds.size());
  EXPECT_NEAR(
      s.BallVolume(),
      [&] {
        double v = 0;
        for (const auto& g : s.grains) v += g.ball_volume;
        return v;
      }(),
      1e-20);
}

TEST(AssemblyTest, RigidMotionKeepsBondLengths) {
  // Rotation and translation are rigid: every bond keeps its length (balls touch: 2r).
  AssemblyOptions o;
  o.pick = Pick::kList;
  o.grains = {3, 3, 8, 11};
  const Sample s = AssembleSample(Library(), o, 3);
  for (size_t p = 0; p < s.bonds.size(); ++p) {
    const auto& a = s.positions[s.bonds[p][0]];
    const auto& b = s.positions[s.bonds[p][1]];
    const double d = std::hypot(a[0] - b[0], a[1] - b[1], a[2] - b[2]);
    EXPECT_NEAR(d, s.radii[s.bonds[p][0]] + s.radii[s.bonds[p][1]], 1e-15) << p;
  }
  EXPECT_EQ(s.grains[0].source_id, 3u);
  EXPECT_EQ(s.grains[3].source_id, 11u);
}

TEST(AssemblyTest, DeterministicBySeed) {
  AssemblyOptions o;
  o.pick = Pick::kRandom;
  o.count = 25;
  const Sample a = AssembleSample(Library(), o, 42), b = AssembleSample(Library(), o, 42);
  const Sample c = AssembleSample(Library(), o, 43);
  ASSERT_EQ(a.positions.size(), b.positions.size());
  EXPECT_EQ(a.positions, b.positions);
  EXPECT_EQ(a.radii, b.radii);
  EXPECT_NE(a.positions, c.positions);
}

TEST(AssemblyTest, ColumnGrowsWhenCrowded) {
  // A tiny first column (bounding-sphere fraction 0.55) cannot hold 40 spheres by random
  // sequential placement (jamming near 0.38): it must grow, and still no overlap.
  AssemblyOptions o;
  o.pick = Pick::kRandom;
  o.count = 40;
  o.initial_fraction = 0.55;
  o.max_attempts = 200;
  const Sample s = AssembleSample(Library(), o, 5);
  double bs = 0;
  for (const auto& g : s.grains) bs += SphereVolume(g.sphere_radius);
  const double fraction = bs / CylinderVolume(s.cylinder_radius, s.height);
  EXPECT_LT(fraction, 0.55);
  ExpectNoOverlapInside(s);
}

TEST(AssemblyTest, ScalesToTargetD50AndCu) {
  AssemblyOptions o;
  o.pick = Pick::kRandom;
  o.count = 300;
  o.target_d50 = 2e-3;
  o.cylinder_diameter = 40e-3;
  {
    const Sample s = AssembleSample(Library(), o, 1);
    std::vector<double> d, m;
    for (const auto& g : s.grains) {
      d.push_back(g.equivalent_diameter);
      m.push_back(g.surface_volume);
    }
    // One common factor: the mass-weighted D50 of the discrete grading is hit to rounding.
    EXPECT_NEAR(GradingFromParticles(d, m).SizeAt(0.5), 2e-3, 1e-15);
  }
  o.target_cu = 2.0;
  const Sample s = AssembleSample(Library(), o, 1);
  std::vector<double> d, m;
  for (const auto& g : s.grains) {
    d.push_back(g.equivalent_diameter);
    m.push_back(g.surface_volume);
  }
  const Grading gr = GradingFromParticles(d, m);
  // Grains take the log-normal size of their mass-weighted mid-rank (iterated, as rescaling
  // changes the masses). The discrete grading of 300 grains steps by ~1/300 in mass fraction,
  // which moves D50 and D60/D10 by ~0.3 % (measured 0.13 % and 0.33 %); 1 % allows for it.
  EXPECT_NEAR(gr.SizeAt(0.5) / 2e-3, 1, 0.01);
  EXPECT_NEAR(gr.SizeAt(0.6) / gr.SizeAt(0.1) / 2.0, 1, 0.01);
  ExpectNoOverlapInside(s);
}

TEST(AssemblyTest, UniformRotations) {
  // For a uniform rotation, Q·e_z is uniform on the sphere: each component has mean 0 and mean
  // square 1/3 (standard errors 1/√(3N) and √(4/45)/√N; tolerances 4 of them, N = 20000).
  std::mt19937_64 rng(9);
  const int n = 20000;
  double mean[3] = {0, 0, 0}, sq[3] = {0, 0, 0};
  for (int i = 0; i < n; ++i) {
    const auto q = RandomRotation(rng);
    const double det = q[0] * (q[4] * q[8] - q[5] * q[7]) - q[1] * (q[3] * q[8] - q[5] * q[6]) +
                       q[2] * (q[3] * q[7] - q[4] * q[6]);
    ASSERT_NEAR(det, 1, 1e-12);
    for (int c = 0; c < 3; ++c) {
      mean[c] += q[3 * c + 2] / n;
      sq[c] += q[3 * c + 2] * q[3 * c + 2] / n;
    }
  }
  for (int c = 0; c < 3; ++c) {
    EXPECT_NEAR(mean[c], 0, 4 / std::sqrt(3.0 * n)) << c;
    EXPECT_NEAR(sq[c], 1.0 / 3, 4 * std::sqrt(4.0 / 45) / std::sqrt(n)) << c;
  }
}

TEST(AssemblyTest, BadInput) {
  AssemblyOptions o;
  EXPECT_THROW(AssembleSample({}, o, 1), InvalidArgument);
  o.cylinder_diameter = 1.5e-3;  // the 2 mm grain cannot fit
  try {
    AssembleSample(Library(), o, 1);
    ADD_FAILURE() << "no throw";
  } catch (const InvalidArgument& e) {
    EXPECT_NE(std::string(e.what()).find("too small"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("sample.cylinder_diameter"), std::string::npos);
  }
  o.cylinder_diameter = 6e-3;  // fits, but below 5 × 1.41 mm: warns
  EXPECT_FALSE(AssembleSample(Library(), o, 1).warnings.empty());
  o = {};
  o.pick = Pick::kList;
  o.grains = {3, 99};
  EXPECT_THROW(AssembleSample(Library(), o, 1), InvalidArgument);
  o = {};
  o.controls = true;
  EXPECT_THROW(AssembleSample(Library(), o, 1), InvalidArgument);
  o = {};
  o.pick = Pick::kRandom;
  EXPECT_THROW(o.Validate(), InvalidArgument);
  EXPECT_THROW(ParsePick("some"), InvalidArgument);
}

TEST(AssemblyTest, ControlsReplaceTheirGrains) {
  auto lib = Library();
  Agglomerate control = LatticeEllipsoid(8, 0.6e-3, 0.6e-3, 0.6e-3, 0.1e-3);
  control.control_of = 8;
  lib.push_back(control);
  AssemblyOptions o;
  o.pick = Pick::kList;
  o.grains = {8, 8};
  o.controls = true;
  const Sample s = AssembleSample(lib, o, 1);
  ASSERT_EQ(s.grains.size(), 2u);
  EXPECT_TRUE(s.grains[0].control);
  EXPECT_EQ(s.grains[0].source_index, 3u);
}

TEST(AssemblyTest, EmptyAgglomerateFileIsRefused) {
  ct2dem::testing::TempDir dir;
  const auto path = dir / "empty.h5";
  {
    h5::File f = h5::File::Create(path);
    WriteProvenance(
        f, {std::string(kAgglomeratesSchema), kAgglomeratesVersion, "test", Json(), {}, ""});
    WriteAgglomerates(f, {}, 1.0);
    f.Commit();
  }
  try {
    ReadLibrary(path);
    ADD_FAILURE() << "no throw";
  } catch (const InvalidArgument& e) {
    EXPECT_NE(std::string(e.what()).find("no agglomerates"), std::string::npos) << e.what();
  }
}

// Placement::kDrop: balls of different grains keep their gap, everything is inside the cylinder
// and above the floor, and every grain was lowered until it met a support (the floor or a ball
// of another grain) to rounding: its smallest clearance to a support is zero.
TEST(AssemblyTest, DropPlacementRestsEveryGrainOnASupport) {
  AssemblyOptions o;
  o.pick = Pick::kRandom;
  o.count = 40;
  o.placement = Placement::kDrop;
  o.drop_candidates = 16;
  const Sample s = AssembleSample(Library(), o, 9);
  ASSERT_EQ(s.grains.size(), 40u);
  const double tol = 1e-12;
  std::vector<double> support(s.grains.size(), 1e300);  // smallest clearance to a support
  double top = 0;
  for (size_t b = 0; b < s.radii.size(); ++b) {
    const auto& p = s.positions[b];
    const double r = s.radii[b];
    EXPECT_LE(std::hypot(p[0], p[1]) + r, s.cylinder_radius + tol) << b;
    const double floor_gap = p[2] - r * (1 + o.clearance);
    EXPECT_GE(floor_gap, -tol) << b;
    auto& g = support[s.ball_grain[b]];
    g = std::min(g, floor_gap);
    top = std::max(top, p[2] + r);
    for (size_t c = b + 1; c < s.radii.size(); ++c) {
      if (s.ball_grain[c] == s.ball_grain[b]) continue;
      const auto& q = s.positions[c];
      const double lim = r + s.radii[c] + o.clearance * std::min(r, s.radii[c]);
      const double d = std::hypot(p[0] - q[0], p[1] - q[1], p[2] - q[2]);
      EXPECT_GE(d, lim * (1 - 1e-9)) << b << " " << c;
      // A support lies below: the higher grain was lowered onto it.
      const uint32_t upper = p[2] > q[2] ? s.ball_grain[b] : s.ball_grain[c];
      support[upper] = std::min(support[upper], d - lim);
    }
  }
  for (size_t k = 0; k < s.grains.size(); ++k) EXPECT_LT(support[k], 1e-9 * 1e-3) << k;
  EXPECT_NEAR(s.height, top, 1e-15);
  // Rigid: bond lengths kept (bonded balls touch).
  for (size_t p = 0; p < s.bonds.size(); ++p) {
    const auto& a = s.positions[s.bonds[p][0]];
    const auto& b = s.positions[s.bonds[p][1]];
    EXPECT_NEAR(std::hypot(a[0] - b[0], a[1] - b[1], a[2] - b[2]),
                s.radii[s.bonds[p][0]] + s.radii[s.bonds[p][1]], 1e-15);
  }
}

// The point of kDrop: a column much closer to its settled height than random sequential
// placement of bounding spheres gives (the fall the settling run must simulate).
TEST(AssemblyTest, DropPlacementIsDenserThanRsa) {
  AssemblyOptions o;
  o.pick = Pick::kRandom;
  o.count = 60;
  o.initial_fraction = 0.3;
  const Sample rsa = AssembleSample(Library(), o, 4);
  o.placement = Placement::kDrop;
  const Sample drop = AssembleSample(Library(), o, 4);
  const double f_rsa = rsa.BallVolume() / CylinderVolume(rsa.cylinder_radius, rsa.height);
  const double f_drop = drop.BallVolume() / CylinderVolume(drop.cylinder_radius, drop.height);
  EXPECT_NEAR(rsa.BallVolume(), drop.BallVolume(), 1e-12 * rsa.BallVolume());
  // Bounding spheres at 0.3 hold balls at ~0.3 × (ball / bounding-sphere volume) ≈ 0.1; a
  // dropped column of these ellipsoids holds ≥ 0.25 (measured ~0.3). 2× is a safe margin.
  EXPECT_GT(f_drop, 2 * f_rsa) << f_drop << " " << f_rsa;
  const Sample again = AssembleSample(Library(), o, 4);
  EXPECT_EQ(again.positions, drop.positions);
}

TEST(AssemblyTest, PlacementOptionsValidated) {
  EXPECT_EQ(ParsePlacement("drop"), Placement::kDrop);
  EXPECT_EQ(ParsePlacement("rsa"), Placement::kRsa);
  EXPECT_THROW(ParsePlacement("pour"), InvalidArgument);
  AssemblyOptions o;
  o.drop_candidates = 0;
  EXPECT_THROW(o.Validate(), InvalidArgument);
}

}  // namespace
}  // namespace ct2dem::oedometer
