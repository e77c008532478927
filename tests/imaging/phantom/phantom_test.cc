#include "imaging/phantom/phantom.h"

#include <gtest/gtest.h>

#include <cmath>
#include <map>
#include <numbers>
#include <set>

#include "core/error.h"
#include "core/sh_basis.h"
#include "imaging/phantom/internal/random.h"

namespace ct2dem::phantom {
namespace {

using Vec3 = std::array<double, 3>;

// A small phantom for the fast tests (the packing of so few grains in so small a container jams
// below 0.45 because of the walls, so the solid-fraction requirement is tested on 128³ below).
PhantomOptions Small() {
  PhantomOptions o;
  o.size = 64;
  o.grains = 14;
  o.min_solid_fraction = 0;
  o.voxel_size = 2e-5;
  return o;
}

// Radius of a truth grain (metres) in the world direction u, by the core SH basis (not the
// phantom's own evaluator, so the two implementations check each other).
double TruthRadius(const TruthGrain& g, int degree, const Vec3& u) {
  const auto& r = g.rotation;  // world_from_grain: grain = Rᵀ world
  const Vec3 v{r[0] * u[0] + r[3] * u[1] + r[6] * u[2], r[1] * u[0] + r[4] * u[1] + r[7] * u[2],
               r[2] * u[0] + r[5] * u[1] + r[8] * u[2]};
  return sh::Evaluate(degree, g.coefficients, std::acos(std::clamp(v[2], -1.0, 1.0)),
                      std::atan2(v[1], v[0]));
}

// True when the voxel bounding boxes of two grains, grown by `pad` voxels, intersect: grains
// farther apart cannot touch (their surfaces are within a voxel of their labelled voxels).
bool BoxesNear(const GrainRecord& a, const GrainRecord& b, int64_t pad) {
  for (int k = 0; k < 3; ++k) {
    if (a.bbox_max[k] + pad < b.bbox_min[k] || b.bbox_max[k] + pad < a.bbox_min[k]) return false;
  }
  return true;
}

TEST(GeneratePhantom, GrainsNeverOverlapOnDenseSurfaceSamples) {
  const PhantomOptions o = Small();
  const Phantom p = GeneratePhantom(o);
  ASSERT_GE(p.grains.size(), 10u);
  const int L = p.truth_degree;
  internal::Rng rng(2024);
  int pairs_checked = 0;
  for (size_t a = 0; a < p.grains.size(); ++a) {
    const TruthGrain& ga = p.grains[a];
    for (size_t b = 0; b < p.grains.size(); ++b) {
      if (a == b) continue;
      const TruthGrain& gb = p.grains[b];
      if (!BoxesNear(p.grain_table[a], p.grain_table[b], 2)) continue;
      ++pairs_checked;
      // Random directions, independent of the packing's samples: no point of a's exact
      // surface lies inside b.
      for (int k = 0; k < 1000; ++k) {
        const double z = rng.Uniform(-1, 1), phi = rng.Uniform(0, 2 * std::numbers::pi);
        const Vec3 u{std::sqrt(1 - z * z) * std::cos(phi), std::sqrt(1 - z * z) * std::sin(phi), z};
        const double ra = TruthRadius(ga, L, u);
        Vec3 d;
        for (int m = 0; m < 3; ++m) d[m] = ga.centroid[m] + ra * u[m] - gb.centroid[m];
        const double rr = std::sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2]);
        const Vec3 ub{d[0] / rr, d[1] / rr, d[2] / rr};
        ASSERT_GT(rr, TruthRadius(gb, L, ub)) << "grain " << ga.id << " enters grain " << gb.id;
      }
    }
  }
  EXPECT_GE(pairs_checked, static_cast<int>(p.grains.size()));
}

TEST(GeneratePhantom, DensePackingWithContacts) {
  // The sizes of the brief: 128³ with 60 grains must reach 0.45 with contacts everywhere.
  PhantomOptions o;
  o.size = 128;
  o.grains = 60;
  const Phantom p = GeneratePhantom(o);
  EXPECT_GE(p.solid_fraction, 0.45);
  EXPECT_GE(p.grains.size(), 58u);  // the exact check may reject one or two grains at most
  // Most grains within 1 voxel of two or more others (radial gaps, which bound the true gap
  // from above, so this never overstates).
  EXPECT_GE(p.fraction_two_neighbours, 0.8);
  EXPECT_GT(p.min_gap, 0.0);  // never overlapping
  // Independent check from the true labels: grains whose voxels touch (26-neighbourhood).
  const size_t nx = p.geometry.nx(), ny = p.geometry.ny(), nz = p.geometry.nz();
  std::vector<std::set<uint32_t>> touching(p.grains.size() + 1);
  for (size_t z = 1; z + 1 < nz; ++z) {
    for (size_t y = 1; y + 1 < ny; ++y) {
      for (size_t x = 1; x + 1 < nx; ++x) {
        const uint32_t a = p.labels[p.geometry.Index(x, y, z)];
        if (a == 0) continue;
        for (int dz = -1; dz <= 1; ++dz) {
          for (int dy = -1; dy <= 1; ++dy) {
            for (int dx = -1; dx <= 1; ++dx) {
              const uint32_t b = p.labels[p.geometry.Index(x + dx, y + dy, z + dz)];
              if (b != 0 && b != a) touching[a].insert(b);
            }
          }
        }
      }
    }
  }
  int with_two = 0;
  for (size_t id = 1; id < touching.size(); ++id) with_two += touching[id].size() >= 2;
  EXPECT_GE(with_two, static_cast<int>(0.6 * p.grains.size()));
}

TEST(GeneratePhantom, TruthVolumeMatchesVoxelCountWithinPartialVolumeError) {
  // Voxel-centre counting of a smooth body of area A at a random offset to the grid is unbiased,
  // with variance ≈ Σ_{k≠0} |χ̂(2πk)|² ~ A/h² · h⁶ · c. For a ball, χ̂(ξ) ≈ −4πR cos(ξR)/ξ², so
  // Var = R²/(2π²) · Σ_{k≠0}|k|⁻⁴ = 0.837 R² = 0.0666 A/h² (Σ|k|⁻⁴ = 16.53 over Z³), i.e.
  // σ ≈ 0.26 √(A/h²) voxels. We allow 1.5 σ_ball · 4 = 1.55 √(A/h²) voxels per grain (4σ with a
  // factor 1.5 for non-spherical grains), and for the sum over all grains 4 √(Σ σ²) — a
  // systematic error (e.g. a half-voxel offset or a wrong scale) would exceed both by far.
  PhantomOptions o = Small();
  o.blur = 0;
  o.snr = 0;
  o.bits = 16;
  const Phantom p = GeneratePhantom(o);
  const double h = o.voxel_size, h3 = h * h * h;
  std::map<uint32_t, int64_t> count;
  for (uint32_t l : p.labels) {
    if (l) ++count[l];
  }
  double sum_error = 0, sum_var = 0, sum_volume = 0;
  for (size_t i = 0; i < p.grains.size(); ++i) {
    const TruthGrain& g = p.grains[i];
    const double area_vox = g.area / (h * h);
    const double sigma = 1.5 * 0.26 * std::sqrt(area_vox);
    const double error = static_cast<double>(count[g.id]) - g.volume / h3;  // voxels
    EXPECT_LT(std::abs(error), 4 * sigma) << "grain " << g.id << " volume " << g.volume / h3;
    EXPECT_EQ(p.grain_table[i].voxel_count, count[g.id]);
    sum_error += error;
    sum_var += sigma * sigma;
    sum_volume += g.volume / h3;
    // The voxel centroid is the analytic volume centroid to well within a voxel.
    for (int k = 0; k < 3; ++k) {
      EXPECT_NEAR(p.grain_table[i].centroid[k], g.volume_centroid[k], 0.3 * h);
    }
    EXPECT_NEAR(g.equivalent_diameter, std::cbrt(6 * g.volume / std::numbers::pi), 1e-12);
  }
  EXPECT_LT(std::abs(sum_error), 4 * std::sqrt(sum_var));
  // The partial-volume grey values add up to the analytic volume: without blur and noise the
  // sum of (grey − pore)/contrast over the volume is Σ V; supersampling k³ = 64 points per
  // boundary voxel leaves a per-voxel error of ~1/64 with random sign, so 0.3 % is generous.
  double grey_volume = 0;
  for (uint16_t v : p.grey) grey_volume += (v - p.pore_grey) / double(p.solid_grey - p.pore_grey);
  EXPECT_NEAR(grey_volume / sum_volume, 1.0, 3e-3);
  // Solid fraction as documented: analytic volume over the analytic container volume.
  EXPECT_NEAR(p.solid_fraction, sum_volume * h3 / p.container_volume, 1e-9);
}

TEST(GeneratePhantom, SameSeedSameOutputAndSeedsDiffer) {
  PhantomOptions o = Small();
  o.size = 48;
  o.grains = 8;
  const Phantom a = GeneratePhantom(o);
  const Phantom b = GeneratePhantom(o);
  EXPECT_EQ(a.labels, b.labels);
  EXPECT_EQ(a.grey, b.grey);
  ASSERT_EQ(a.grains.size(), b.grains.size());
  for (size_t i = 0; i < a.grains.size(); ++i) {
    EXPECT_EQ(a.grains[i].coefficients, b.grains[i].coefficients);
    EXPECT_EQ(a.grains[i].centroid, b.grains[i].centroid);
  }
  o.seed = 2;
  const Phantom c = GeneratePhantom(o);
  EXPECT_NE(a.labels, c.labels);
}

TEST(GeneratePhantom, GreyLevelsAndContainer) {
  PhantomOptions o = Small();
  o.blur = 0;
  o.snr = 8;
  const Phantom p = GeneratePhantom(o);
  // Deep inside grains (label and all 6 neighbours the same) and deep in the pores the grey is
  // the nominal level plus noise of sigma contrast/snr = 16: the means over thousands of voxels
  // are within 1 grey level (standard error < 0.3).
  const size_t nx = p.geometry.nx(), ny = p.geometry.ny(), nz = p.geometry.nz();
  double solid = 0, pore = 0, solid_var = 0;
  int64_t n_solid = 0, n_pore = 0;
  const double c = 0.5 * (nx - 1);
  for (size_t z = 2; z + 2 < nz; ++z) {
    for (size_t y = 1; y + 1 < ny; ++y) {
      for (size_t x = 1; x + 1 < nx; ++x) {
        if (std::hypot(x - c, y - c) > 0.5 * nx - 3) continue;
        const size_t v = p.geometry.Index(x, y, z);
        const uint32_t l = p.labels[v];
        bool uniform = true;
        for (size_t w : {v - 1, v + 1, v - nx, v + nx, v - nx * ny, v + nx * ny}) {
          uniform = uniform && p.labels[w] == l;
        }
        if (!uniform) continue;
        if (l) {
          solid += p.grey[v];
          solid_var += std::pow(p.grey[v] - double(p.solid_grey), 2);
          ++n_solid;
        } else {
          pore += p.grey[v];
          ++n_pore;
        }
      }
    }
  }
  ASSERT_GT(n_solid, 1000);
  ASSERT_GT(n_pore, 1000);
  EXPECT_NEAR(solid / n_solid, p.solid_grey, 1.0);
  EXPECT_NEAR(pore / n_pore, p.pore_grey, 1.0);
  EXPECT_NEAR(std::sqrt(solid_var / n_solid), (p.solid_grey - p.pore_grey) / 8.0, 1.0);
  // Outside the field of view: the nominal pore grey, no noise, no grain.
  EXPECT_EQ(p.grey[p.geometry.Index(0, 0, nz / 2)], p.pore_grey);
  EXPECT_EQ(p.labels[p.geometry.Index(0, 0, nz / 2)], 0u);
  for (const GrainRecord& r : p.grain_table) EXPECT_FALSE(r.touches_border);
}

TEST(PhantomOptions, ValidateNamesTheOption) {
  auto message = [](PhantomOptions o) {
    try {
      o.Validate();
    } catch (const InvalidArgument& e) {
      return std::string(e.what());
    }
    return std::string();
  };
  PhantomOptions o;
  EXPECT_EQ(message(o), "");
  o.size = -5;
  EXPECT_NE(message(o).find("--size -5"), std::string::npos) << message(o);
  o = PhantomOptions();
  o.bits = 12;
  EXPECT_NE(message(o).find("--bits 12"), std::string::npos);
  o = PhantomOptions();
  o.min_solid_fraction = 0.8;
  EXPECT_NE(message(o).find("cannot be reached"), std::string::npos);
  o = PhantomOptions();
  o.grains = 2;
  EXPECT_NE(message(o).find("too big for the container"), std::string::npos) << message(o);
  o = PhantomOptions();
  o.size = 32;
  o.grains = 5000;
  EXPECT_NE(message(o).find("too many grains"), std::string::npos);
  o = PhantomOptions();
  o.container = "sphere";
  EXPECT_NE(message(o).find("--container sphere"), std::string::npos);
  o = PhantomOptions();
  o.voxel_size = 0;
  EXPECT_NE(message(o).find("--voxel-size"), std::string::npos);
  o = PhantomOptions();
  o.d50 = 1000;
  o.grains = 0;
  EXPECT_NE(message(o).find("too big for the container"), std::string::npos) << message(o);
}

TEST(GeneratePhantom, UnreachableSolidFractionIsInvalidArgument) {
  PhantomOptions o = Small();
  o.size = 48;
  o.grains = 8;
  o.min_solid_fraction = 0.6;  // allowed by Validate, but 8 grains in 48³ jam far below
  EXPECT_THROW(GeneratePhantom(o), InvalidArgument);
}

}  // namespace
}  // namespace ct2dem::phantom
