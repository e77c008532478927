#include "packing/packing.h"

#include <fmt/format.h>
#include <gtest/gtest.h>

#include <numbers>
#include <queue>
#include <random>

#include "core/error.h"
#include "packing/internal/envelope.h"
#include "packing/internal/mesh_query.h"
#include "tests/packing/test_meshes.h"

namespace ct2dem::packing {
namespace {

using test::Vec;
constexpr double kPi = std::numbers::pi;

GrainInput Grain(TriangleMesh mesh, uint32_t id = 1) {
  GrainInput g;
  g.id = id;
  g.name = fmt::format("grain {}", id);
  g.mesh = std::move(mesh);
  return g;
}

Vec P(const Agglomerate& a, size_t i) { return Vec(a.positions[i].data()); }

// Breadth-first search over the bonds, independent of the code's union-find.
bool Connected(const Agglomerate& a) {
  const size_t n = a.radii.size();
  std::vector<std::vector<uint32_t>> adj(n);
  for (const auto& b : a.bonds) {
    adj[b[0]].push_back(b[1]);
    adj[b[1]].push_back(b[0]);
  }
  std::vector<uint8_t> seen(n, 0);
  std::queue<uint32_t> q;
  q.push(0);
  seen[0] = 1;
  size_t count = 1;
  while (!q.empty()) {
    const uint32_t i = q.front();
    q.pop();
    for (uint32_t j : adj[i]) {
      if (!seen[j]) {
        seen[j] = 1;
        ++count;
        q.push(j);
      }
    }
  }
  return count == n;
}

double BruteMaxOverlap(const Agglomerate& a) {
  double worst = 0;
  for (size_t i = 0; i < a.radii.size(); ++i) {
    for (size_t j = i + 1; j < a.radii.size(); ++j) {
      const double d = a.radii[i] + a.radii[j] - (P(a, i) - P(a, j)).norm();
      worst = std::max(worst, d / std::min(a.radii[i], a.radii[j]));
    }
  }
  return worst;
}

// Fraction of random points of the ball |p| < radius that lie in some ball (Monte Carlo,
// independent of the voxel estimate of the code).
double MonteCarloFraction(const Agglomerate& a, const Vec& centre, double radius, int samples) {
  std::mt19937_64 rng(7);
  std::uniform_real_distribution<double> u(-1, 1);
  int inside = 0, total = 0;
  while (total < samples) {
    const Vec p(u(rng), u(rng), u(rng));
    if (p.squaredNorm() > 1) continue;
    const Vec q = centre + radius * p;
    ++total;
    for (size_t i = 0; i < a.radii.size(); ++i) {
      if ((q - P(a, i)).squaredNorm() <= a.radii[i] * a.radii[i]) {
        ++inside;
        break;
      }
    }
  }
  return static_cast<double>(inside) / total;
}

TEST(Icosphere, ClosedOutwardAndConvergesToTheSphereVolume) {
  const TriangleMesh m = Icosphere(2.0, 3);
  EXPECT_EQ(m.faces.size(), 1280u);
  const auto measures = internal::CheckMesh(m, "icosphere");
  // The inscribed polyhedron of 1280 faces lacks 0.86 % of the sphere volume.
  EXPECT_NEAR(measures.volume / (4.0 / 3.0 * kPi * 8), 1.0, 1e-2);
  EXPECT_LT(measures.volume, 4.0 / 3.0 * kPi * 8);
}

TEST(MeshQuery, SignedDistanceMatchesBruteForce) {
  const TriangleMesh m = test::ShSurface(1.0, 2);
  internal::CheckMesh(m, "sh");
  internal::MeshQuery q(m);
  std::mt19937_64 rng(3);
  std::uniform_real_distribution<double> u(-1.6, 1.6);
  for (int k = 0; k < 200; ++k) {
    const Vec p(u(rng), u(rng), u(rng));
    // Distances agree to round-off; the sign test agrees everywhere except within round-off of
    // the surface, which random points never hit.
    EXPECT_NEAR(q.SignedDistance(p), test::BruteSignedDistance(m, p), 1e-12) << p.transpose();
  }
}

TEST(CheckMesh, RejectsOpenInvertedSelfIntersectingAndDegenerateMeshes) {
  TriangleMesh open = Icosphere(1.0, 1);
  open.faces.pop_back();
  EXPECT_THROW(
      {
        try {
          internal::CheckMesh(open, "grain 5");
        } catch (const InvalidArgument& e) {
          EXPECT_NE(std::string(e.what()).find("packing: grain 5: mesh is open"), std::string::npos)
              << e.what();
          throw;
        }
      },
      InvalidArgument);
  TriangleMesh inverted = Icosphere(1.0, 1);
  for (auto& f : inverted.faces) std::swap(f[1], f[2]);
  try {
    internal::CheckMesh(inverted, "grain 6");
    FAIL() << "inverted mesh accepted";
  } catch (const InvalidArgument& e) {
    EXPECT_NE(std::string(e.what()).find("inverted"), std::string::npos) << e.what();
  }
  // Two overlapping spheres in one mesh: closed and oriented, but self-intersecting.
  TriangleMesh twin = Icosphere(1.0, 1);
  const TriangleMesh other = Icosphere(1.0, 1);
  const auto base = static_cast<int32_t>(twin.vertices.size());
  for (auto v : other.vertices) twin.vertices.push_back({v[0] + 0.5, v[1], v[2]});
  for (auto f : other.faces) twin.faces.push_back({f[0] + base, f[1] + base, f[2] + base});
  try {
    internal::CheckMesh(twin, "grain 7");
    FAIL() << "self-intersecting mesh accepted";
  } catch (const InvalidArgument& e) {
    EXPECT_NE(std::string(e.what()).find("intersects itself"), std::string::npos) << e.what();
  }
  // One face flipped: inconsistent orientation.
  TriangleMesh flipped = Icosphere(1.0, 1);
  std::swap(flipped.faces[3][1], flipped.faces[3][2]);
  EXPECT_THROW(internal::CheckMesh(flipped, "grain 8"), InvalidArgument);
  TriangleMesh bad_index = Icosphere(1.0, 1);
  bad_index.faces[0][0] = 1000;
  EXPECT_THROW(internal::CheckMesh(bad_index, "grain 9"), InvalidArgument);
  EXPECT_THROW(internal::CheckMesh(TriangleMesh{}, "grain 10"), InvalidArgument);
}

// Every kept ball lies inside the ANALYTIC sphere: the icosphere is inscribed in it, so a ball
// inside the mesh is inside the sphere; |c| + r ≤ R to round-off (1e-12 R).
TEST(PackGrain, RandomBallsInsideSphereConnectedNoOverlap) {
  const double R = 1e-3;
  PackingOptions o;
  o.ratio = 7;
  const Agglomerate a = PackGrain(Grain(Icosphere(R, 3)), o, 42);
  ASSERT_GT(a.radii.size(), 100u);
  for (size_t i = 0; i < a.radii.size(); ++i) {
    EXPECT_LE(P(a, i).norm() + a.radii[i], R * (1 + 1e-12)) << "ball " << i;
  }
  EXPECT_TRUE(Connected(a));
  EXPECT_LE(BruteMaxOverlap(a), o.overlap_tolerance);
  EXPECT_NEAR(a.max_overlap, BruteMaxOverlap(a), 1e-12);
  // Radii within the uniform law: mean radius D_eq/(2·7) (D_eq of the mesh volume), ratio 1.5.
  const double d_eq = std::cbrt(6 * test::Volume(Icosphere(R, 3)) / kPi);
  const double rmean = d_eq / 14, rmin = 2 * rmean / 2.5;
  EXPECT_GE(a.r_min, rmin * (1 - 1e-12));
  EXPECT_LE(a.r_max, 1.5 * rmin * (1 + 1e-12));
  EXPECT_NEAR(a.coordination, 2.0 * a.bonds.size() / a.radii.size(), 1e-12);
  for (size_t k = 0; k < a.bonds.size(); ++k) {
    const auto [i, j] = a.bonds[k];
    EXPECT_LT(i, j);
    const double gap = (P(a, i) - P(a, j)).norm() - a.radii[i] - a.radii[j];
    EXPECT_LE(gap, o.gap_tolerance * std::min(a.radii[i], a.radii[j]) * (1 + 1e-12));
    EXPECT_DOUBLE_EQ(a.bond_radii[k], std::min(a.radii[i], a.radii[j]));
  }
  // Fabric eigenvalues of ⟨n⊗n⟩ sum to 1 (trace of a mean of unit dyads) and are sorted.
  EXPECT_NEAR(a.fabric[0] + a.fabric[1] + a.fabric[2], 1.0, 1e-12);
  EXPECT_GE(a.fabric[0], a.fabric[1]);
  EXPECT_GE(a.fabric[1], a.fabric[2]);
}

// Ellipsoid: the polyhedron is inscribed in the analytic ellipsoid, so 200 points on each
// ball's surface must satisfy x²/a² + y²/b² + z²/c² ≤ 1 (+1e-9 for round-off).
TEST(PackGrain, EllipsoidBallsInsideAnalyticSurface) {
  const double a = 2e-3, b = 1e-3, c = 0.7e-3;
  PackingOptions o;
  o.ratio = 6;
  o.size_distribution = SizeDistribution::kLognormal;
  o.radius_ratio = 2;
  const Agglomerate ag = PackGrain(Grain(test::Ellipsoid(a, b, c, 3)), o, 5);
  ASSERT_GT(ag.radii.size(), 50u);
  std::vector<Vec> dirs;
  const double golden = kPi * (3 - std::sqrt(5.0));
  for (int k = 0; k < 200; ++k) {
    const double z = 1 - 2 * (k + 0.5) / 200, rho = std::sqrt(1 - z * z);
    dirs.emplace_back(rho * std::cos(golden * k), rho * std::sin(golden * k), z);
  }
  for (size_t i = 0; i < ag.radii.size(); ++i) {
    for (const Vec& d : dirs) {
      const Vec p = P(ag, i) + ag.radii[i] * d;
      const double q = p.x() * p.x() / (a * a) + p.y() * p.y() / (b * b) + p.z() * p.z() / (c * c);
      ASSERT_LE(q, 1 + 1e-9) << "ball " << i;
    }
  }
  // Lognormal radii with ratio 2 stay within [r̄/√2, r̄√2].
  EXPECT_LE(ag.r_max / ag.r_min, 2 * (1 + 1e-12));
  EXPECT_TRUE(Connected(ag));
}

// A non-convex SH grain: the inside rule is checked by brute force (winding number and
// point-triangle distances), independently of CGAL. Also with a protrusion of 0.4 r.
TEST(PackGrain, ShGrainInsideRuleByBruteForceWithAndWithoutProtrusion) {
  const TriangleMesh mesh = test::ShSurface(1e-3, 3);
  for (double protrusion : {0.0, 0.4}) {
    PackingOptions o;
    o.ratio = 6;
    o.protrusion = protrusion;
    const Agglomerate a = PackGrain(Grain(mesh), o, 11);
    ASSERT_GT(a.radii.size(), 50u);
    int protruding = 0;
    for (size_t i = 0; i < a.radii.size(); ++i) {
      const double sd = test::BruteSignedDistance(mesh, P(a, i));
      EXPECT_GT(sd, 0) << "centre of ball " << i << " outside";
      EXPECT_GE(sd, (1 - protrusion) * a.radii[i] * (1 - 1e-9)) << "ball " << i;
      if (sd < a.radii[i] * (1 - 1e-6)) ++protruding;
    }
    if (protrusion == 0) {
      EXPECT_EQ(protruding, 0);
    } else {
      EXPECT_GT(protruding, 0) << "protrusion allowed but never used";
    }
    EXPECT_TRUE(Connected(a));
  }
}

// HCP spheres of radius r in contact fill π/(3√2) = 0.7405 of space. In a sphere of radius 16 r
// the interior (Monte Carlo over |p| < R − 3r, 20 000 samples, σ ≈ 0.003) must be within 0.015;
// the stored voxel estimate (h = r/3, depth 2r) within 0.02.
TEST(PackGrain, HcpInLargeSphereApproachesCloseFraction) {
  const double R = 1e-3;
  PackingOptions o;
  o.method = Method::kHcp;
  o.ratio = 16;
  const Agglomerate a = PackGrain(Grain(Icosphere(R, 4)), o, 3);
  const double r = a.radii[0];
  EXPECT_DOUBLE_EQ(a.r_min, a.r_max);
  const double ideal = kPi / (3 * std::sqrt(2.0));
  EXPECT_NEAR(MonteCarloFraction(a, Vec::Zero(), R - 3 * r, 20000), ideal, 0.015);
  EXPECT_NEAR(a.solid_fraction, ideal, 0.02);
  for (size_t i = 0; i < a.radii.size(); ++i) EXPECT_LE(P(a, i).norm() + r, R * (1 + 1e-12));
  // Interior balls of a close packing have 12 touching neighbours; the mean is lower because of
  // the surface.
  EXPECT_GT(a.coordination, 9.0);
  EXPECT_LE(a.coordination, 12.0);
  EXPECT_TRUE(Connected(a));
}

TEST(PackGrain, FccMatchesCloseFractionToo) {
  PackingOptions o;
  o.method = Method::kFcc;
  o.ratio = 12;
  const Agglomerate a = PackGrain(Grain(Icosphere(1e-3, 3)), o, 3);
  EXPECT_NEAR(MonteCarloFraction(a, Vec::Zero(), 1e-3 - 3 * a.radii[0], 10000),
              kPi / (3 * std::sqrt(2.0)), 0.02);
}

// Random packing: interior solid fraction ≥ 0.60 (issue 5), measured independently by Monte
// Carlo (10 000 samples, σ ≈ 0.005, so 0.59 is a 2σ margin) and by the code's estimate.
TEST(PackGrain, RandomPackingReachesSixtyPercentInTheInterior) {
  const double R = 1e-3;
  PackingOptions o;
  o.ratio = 10;
  const Agglomerate a = PackGrain(Grain(Icosphere(R, 3)), o, 9);
  EXPECT_GE(a.solid_fraction, 0.60);
  EXPECT_GE(MonteCarloFraction(a, Vec::Zero(), R - 2.5 * a.r_max, 10000), 0.59);
  EXPECT_LE(a.max_overlap, o.overlap_tolerance);
}

TEST(PackGrain, SameSeedSameAgglomerateOtherSeedDiffers) {
  PackingOptions o;
  o.ratio = 5;
  const GrainInput g = Grain(test::Ellipsoid(1.5e-3, 1e-3, 0.8e-3, 2), 4);
  const Agglomerate a = PackGrain(g, o, 1), b = PackGrain(g, o, 1), c = PackGrain(g, o, 2);
  EXPECT_EQ(a.positions, b.positions);
  EXPECT_EQ(a.radii, b.radii);
  EXPECT_EQ(a.bonds, b.bonds);
  EXPECT_EQ(a.volume_error, b.volume_error);
  EXPECT_NE(a.positions, c.positions);
}

// The envelope of finer packings follows the ellipsoid better: |volume error| decreases from
// ratio 4 to 7 to 11 (the envelope loses about a layer of r/2 at the wall, so the error scales
// like 1/ratio, far above the few-percent noise of one packing).
TEST(PackGrain, EllipsoidVolumeErrorDecreasesWithResolution) {
  const GrainInput g = Grain(test::Ellipsoid(2e-3, 1.2e-3, 1e-3, 3), 2);
  std::vector<double> errors;
  for (double ratio : {4.0, 7.0, 11.0}) {
    PackingOptions o;
    o.ratio = ratio;
    errors.push_back(std::abs(PackGrain(g, o, 1).volume_error));
  }
  EXPECT_GT(errors[0], errors[1]);
  EXPECT_GT(errors[1], errors[2]);
  EXPECT_LT(errors[2], 0.15);
}

TEST(PackGrain, ControlSphereHasTheGrainVolumeAndBallSize) {
  GrainInput g = Grain(test::Ellipsoid(2e-3, 1e-3, 0.8e-3, 3), 17);
  g.volume = test::Volume(g.mesh);
  g.centroid = {1, 2, 3};
  PackingOptions o;
  o.ratio = 6;
  const Agglomerate grain = PackGrain(g, o, 1);
  const Agglomerate control = PackGrain(g, o, 1, true);
  EXPECT_EQ(control.id, 17u);
  EXPECT_EQ(control.control_of, 17u);
  EXPECT_EQ(grain.control_of, 0u);
  EXPECT_DOUBLE_EQ(control.grain_volume, g.volume);
  EXPECT_EQ(control.centroid, g.centroid);
  // The control polyhedron (level-4 icosphere) has the grain's volume, so its vertices lie on a
  // sphere slightly larger than r_eq: scale by the polyhedron's volume deficit.
  const double r_eq = std::cbrt(3 * g.volume / (4 * kPi)) *
                      std::cbrt(4.0 / 3.0 * kPi / test::Volume(Icosphere(1.0, 4)));
  for (size_t i = 0; i < control.radii.size(); ++i) {
    EXPECT_LE(P(control, i).norm() + control.radii[i], r_eq * (1 + 1e-9));
  }
  // Same ball-size law (bounds of the uniform law) and about the same number of balls.
  EXPECT_GE(control.r_min, grain.r_min * 0.8);
  EXPECT_LE(control.r_max, grain.r_max * 1.25);
  EXPECT_NEAR(static_cast<double>(control.radii.size()) / grain.radii.size(), 1.0, 0.25);
}

TEST(PackGrain, FlawsRemoveTheRequestedFractionAndStayConnected) {
  PackingOptions o;
  o.ratio = 7;
  o.flaws = 0.1;
  PackStats stats;
  const GrainInput g = Grain(Icosphere(1e-3, 3));
  PackingOptions plain = o;
  plain.flaws = 0;
  const Agglomerate full = PackGrain(g, plain, 8);
  const Agglomerate a = PackGrain(g, o, 8, false, &stats);
  EXPECT_EQ(stats.flaws_removed, std::llround(0.1 * static_cast<double>(full.radii.size())));
  EXPECT_EQ(a.removed_balls, stats.flaws_removed + stats.loose_removed);
  EXPECT_EQ(a.radii.size() + static_cast<size_t>(a.removed_balls), full.radii.size());
  EXPECT_TRUE(Connected(a));
}

// Two separate spheres in one mesh: the bond graph has two clusters. "remove" keeps one sphere's
// balls; "bond" keeps all and adds one bridging bond.
TEST(PackGrain, LooseClustersRemovedOrBonded) {
  TriangleMesh twin = Icosphere(1e-3, 2);
  const TriangleMesh other = Icosphere(1e-3, 2);
  const auto base = static_cast<int32_t>(twin.vertices.size());
  for (auto v : other.vertices) twin.vertices.push_back({v[0] + 3e-3, v[1], v[2]});
  for (auto f : other.faces) twin.faces.push_back({f[0] + base, f[1] + base, f[2] + base});
  GrainInput g = Grain(twin);
  g.equivalent_diameter = 2e-3;
  PackingOptions o;
  o.ratio = 4;
  PackStats removed, bonded;
  o.loose = LoosePolicy::kRemove;
  const Agglomerate a = PackGrain(g, o, 1, false, &removed);
  o.loose = LoosePolicy::kBond;
  const Agglomerate b = PackGrain(g, o, 1, false, &bonded);
  EXPECT_GT(removed.loose_removed, 10);
  EXPECT_EQ(a.removed_balls, removed.loose_removed);
  for (size_t i = 0; i < a.radii.size(); ++i) {
    EXPECT_EQ(P(a, i).x() > 1.5e-3, P(a, 0).x() > 1.5e-3) << "both spheres kept";
  }
  EXPECT_GE(bonded.loose_bonded, 1);
  EXPECT_EQ(b.radii.size(), a.radii.size() + static_cast<size_t>(removed.loose_removed));
  EXPECT_TRUE(Connected(b));
}

TEST(PackGrain, GrainSmallerThanOneBallIsAnError) {
  PackingOptions o;
  o.ball_radius = 2e-3;
  try {
    PackGrain(Grain(Icosphere(1e-3, 2), 12), o, 1);
    FAIL() << "accepted";
  } catch (const InvalidArgument& e) {
    EXPECT_NE(std::string(e.what()).find("grain 12"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("smaller than one ball"), std::string::npos) << e.what();
  }
}

TEST(PackingOptions, ValidateNamesTheOption) {
  auto message = [](const PackingOptions& o) {
    try {
      o.Validate();
    } catch (const InvalidArgument& e) {
      return std::string(e.what());
    }
    return std::string();
  };
  PackingOptions o;
  EXPECT_EQ(message(o), "");
  o.r_min = 2e-5;
  o.r_max = 1e-5;
  EXPECT_NE(message(o).find("--r-min"), std::string::npos);
  o = {};
  o.solid_fraction = 0.7;
  EXPECT_NE(message(o).find("cannot be reached"), std::string::npos);
  o = {};
  o.radius_ratio = 4;
  EXPECT_NE(message(o).find("--radius-ratio"), std::string::npos);
  o = {};
  o.protrusion = 1;
  EXPECT_NE(message(o).find("--protrusion"), std::string::npos);
  o = {};
  o.flaws = 0.9;
  EXPECT_NE(message(o).find("--flaws"), std::string::npos);
  o = {};
  o.r_min = 1e-5;
  o.r_max = 4e-5;
  EXPECT_NE(message(o).find("ratio 3"), std::string::npos);
  // Lattices are mono-sized (packing.h, Method): a distribution with a lattice is refused.
  for (Method m : {Method::kHcp, Method::kFcc}) {
    o = {};
    o.method = m;
    EXPECT_EQ(message(o), "");  // the default radius ratio belongs to the random method
    o.size_distribution = SizeDistribution::kLognormal;
    EXPECT_NE(message(o).find("mono-sized"), std::string::npos);
    o = {};
    o.method = m;
    o.r_min = 1e-5;
    o.r_max = 1.5e-5;
    EXPECT_NE(message(o).find("mono-sized"), std::string::npos);
  }
}

// A lattice's balls all have the mean radius, whatever radius ratio the random method would use.
TEST(PackGrain, LatticeIsMonoSized) {
  PackingOptions o;
  o.method = Method::kHcp;
  o.ratio = 6;
  o.radius_ratio = 2.5;  // ignored by the lattice (the command line refuses it explicitly)
  const Agglomerate a = PackGrain(Grain(Icosphere(1e-3, 3)), o, 1);
  ASSERT_GT(a.radii.size(), 10u);
  EXPECT_EQ(a.r_min, a.r_max);
  EXPECT_NEAR(a.r_min, a.equivalent_diameter / 12, 1e-12 * a.r_min);
}

// The envelope of one ball is the ball itself (a closing keeps a convex set): its voxel volume
// is within 1 % at h = r/8 and within 5 % at h = r/3 (lattice noise of a single ball, the worst
// case), and the distance to the ball's own icosphere is within 1.5 voxels.
TEST(Envelope, SingleBallVolumeAndDistance) {
  const double r = 1.0;
  const TriangleMesh mesh = Icosphere(r, 4);
  internal::MeshQuery q(mesh);
  const auto e = internal::MeasureEnvelope({Vec::Zero()}, {r}, 0.5 * r, r / 8, 0.3, mesh, &q);
  EXPECT_NEAR(e.envelope_volume / (4.0 / 3.0 * kPi), 1.0, 0.01);
  EXPECT_NEAR(e.union_volume, e.envelope_volume, 1e-12);
  EXPECT_LE(e.hausdorff, 1.5 * e.voxel);
  EXPECT_GT(e.interior_solid_fraction, 0.999);
  const auto e3 = internal::MeasureEnvelope({Vec::Zero()}, {r}, r, r / 3, 0.3, mesh, &q);
  EXPECT_NEAR(e3.envelope_volume / (4.0 / 3.0 * kPi), 1.0, 0.05);
}

// Many separate balls at random positions (gaps larger than the probe, so nothing is closed):
// the voxel count at h = r/3, as used for agglomerates, is within 0.7 % of the exact volume
// because the per-ball noise averages out (≈ 3 %/√300).
TEST(Envelope, VoxelCountOfManyBallsIsUnbiased) {
  std::vector<Vec> x;
  std::vector<double> r;
  std::mt19937_64 rng(4);
  std::uniform_real_distribution<double> u(0, 1);
  double exact = 0;
  for (int i = 0; i < 7; ++i) {
    for (int j = 0; j < 7; ++j) {
      for (int k = 0; k < 6; ++k) {
        const double rad = 0.8 + 0.4 * u(rng);
        x.emplace_back(5.0 * i + u(rng), 5.0 * j + u(rng), 5.0 * k + u(rng));
        r.push_back(rad);
        exact += 4.0 / 3.0 * kPi * rad * rad * rad;
      }
    }
  }
  const auto e = internal::MeasureEnvelope(x, r, 1.0, 1.0 / 3, 0.3, {}, nullptr, 5'000'000);
  EXPECT_NEAR(e.union_volume / exact, 1.0, 0.007);
  EXPECT_NEAR(e.envelope_volume / exact, 1.0, 0.007);
}

// Closing by the probe fills the throat between touching balls and any enclosed pore: 12 balls
// around a central gap enclose it.
TEST(Envelope, ClosingFillsEnclosedPores) {
  std::vector<Vec> x;
  std::vector<double> r;
  for (int i = -1; i <= 1; i += 2) {
    for (int j = -1; j <= 1; j += 2) {
      for (int k = -1; k <= 1; k += 2) {
        x.emplace_back(i, j, k);
        r.push_back(1.0);
      }
    }
  }
  const auto e = internal::MeasureEnvelope(x, r, 1.0, 0.1, 0.5, {}, nullptr);
  // 8 unit balls at the corners of a cube of edge 2: the pore at the centre (distance √3 - 1 from
  // the balls) cannot be reached by a probe of radius 1, so the envelope exceeds the union.
  EXPECT_GT(e.envelope_volume, e.union_volume + 0.5);
}

TEST(Envelope, DistanceTransformMatchesBruteForce) {
  const int64_t nx = 7, ny = 5, nz = 6;
  std::vector<uint8_t> seeds(static_cast<size_t>(nx * ny * nz), 0);
  std::mt19937_64 rng(1);
  for (int k = 0; k < 6; ++k) seeds[rng() % seeds.size()] = 1;
  const auto d2 = internal::SquaredDistanceTransform(seeds, nx, ny, nz);
  for (int64_t z = 0; z < nz; ++z) {
    for (int64_t y = 0; y < ny; ++y) {
      for (int64_t xx = 0; xx < nx; ++xx) {
        double best = 1e30;
        for (size_t s = 0; s < seeds.size(); ++s) {
          if (!seeds[s]) continue;
          const int64_t sx = static_cast<int64_t>(s) % nx, sy = (static_cast<int64_t>(s) / nx) % ny,
                        sz = static_cast<int64_t>(s) / (nx * ny);
          best = std::min<double>(
              best, (sx - xx) * (sx - xx) + (sy - y) * (sy - y) + (sz - z) * (sz - z));
        }
        EXPECT_EQ(d2[static_cast<size_t>((z * ny + y) * nx + xx)], best);
      }
    }
  }
}

// The fast envelope (stamped dilation for the outside set, interior depth on a 2h grid, exact
// nearest-voxel search for surface → envelope distances) against the first implementation (three
// full distance transforms), on agglomerates of a sphere and an elongated ellipsoid, random and
// HCP, at ratio 10 (~500 balls) with the stage's settings (h = r/3, probe r, depth 2 r_max).
TEST(Envelope, FastMatchesReferenceOnSphereAndEllipsoid) {
  struct Case {
    const char* name;
    TriangleMesh mesh;
    Method method;
  };
  std::vector<Case> cases = {
      {"sphere random", Icosphere(1e-3, 4), Method::kRandom},
      {"sphere hcp", Icosphere(1e-3, 4), Method::kHcp},
      {"ellipsoid random", test::Ellipsoid(2.5e-3, 1e-3, 0.8e-3, 4), Method::kRandom},
      {"ellipsoid hcp", test::Ellipsoid(2.5e-3, 1e-3, 0.8e-3, 4), Method::kHcp}};
  for (const Case& c : cases) {
    PackingOptions o;
    o.method = c.method;
    o.ratio = 10;
    const Agglomerate a = PackGrain(Grain(c.mesh), o, 3);
    std::vector<Vec> x;
    for (size_t i = 0; i < a.radii.size(); ++i) x.push_back(P(a, i));
    const double r_mean = a.equivalent_diameter / (2 * o.ratio);
    const double r_max = *std::max_element(a.radii.begin(), a.radii.end());
    internal::MeshQuery q(c.mesh);
    const auto fast =
        internal::MeasureEnvelope(x, a.radii, r_mean, r_mean / 3, 2 * r_max, c.mesh, &q);
    const auto ref =
        internal::MeasureEnvelopeReference(x, a.radii, r_mean, r_mean / 3, 2 * r_max, c.mesh, &q);
    const double h = ref.voxel;
    ASSERT_EQ(fast.voxel, h) << c.name;
    // Same voxel sets (the stamped dilation is the thresholded transform, the row spans are the
    // clearance thresholds): equal up to a voxel whose centre lies on a sphere within rounding
    // (one voxel is 2.5e-6 of these volumes).
    EXPECT_NEAR(fast.envelope_volume / ref.envelope_volume, 1.0, 1e-5) << c.name;
    EXPECT_NEAR(fast.union_volume / ref.union_volume, 1.0, 1e-5) << c.name;
    // The interior's depth is known to ±√3 h ≈ 0.58 r_mean (coarse transform), an error that
    // falls on both sides of the true depth: measured, the interior volume moves by < 1 % and
    // its solid fraction by < 0.003 (allowed: 5 % and 0.005, the margin of the stage's check
    // against --solid-fraction).
    EXPECT_NEAR(fast.interior_volume / ref.interior_volume, 1.0, 0.05) << c.name;
    EXPECT_NEAR(fast.interior_solid_fraction, ref.interior_solid_fraction, 0.005) << c.name;
    // Distances: mesh samples now measured from their own position instead of the nearest voxel
    // centre (≤ √3/2 h apart), so each distance moves by less than one voxel.
    EXPECT_NEAR(fast.hausdorff, ref.hausdorff, h) << c.name;
    EXPECT_NEAR(fast.rms_distance, ref.rms_distance, 0.5 * h) << c.name;
    fmt::print(
        "{}: volume {:.6g}/{:.6g} interior {:.4g}/{:.4g} phi {:.4f}/{:.4f} H/h {:.3f}/{:.3f} "
        "rms/h {:.3f}/{:.3f}\n",
        c.name, fast.envelope_volume, ref.envelope_volume, fast.interior_volume,
        ref.interior_volume, fast.interior_solid_fraction, ref.interior_solid_fraction,
        fast.hausdorff / h, ref.hausdorff / h, fast.rms_distance / h, ref.rms_distance / h);
  }
}

}  // namespace
}  // namespace ct2dem::packing
