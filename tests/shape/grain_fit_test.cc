#include "shape/grain_fit.h"

#include <gtest/gtest.h>

#include <cmath>
#include <cstdlib>
#include <numbers>
#include <string>
#include <vector>

#include "core/error.h"
#include "core/sh_basis.h"
#include "shape/mesh.h"
#include "tests/shape/shape_test_util.h"

namespace ct2dem::shape {
namespace {

using testing::Rasterize;
using testing::SyntheticGrain;

constexpr double kVoxel = 1e-5;

// Rotation about a unit axis by an angle (row-major).
std::array<double, 9> Rotation(std::array<double, 3> axis, double angle) {
  const double n = std::sqrt(axis[0] * axis[0] + axis[1] * axis[1] + axis[2] * axis[2]);
  for (double& a : axis) a /= n;
  const double c = std::cos(angle), s = std::sin(angle), t = 1 - c;
  const auto [x, y, z] = axis;
  return {t * x * x + c,     t * x * y - s * z, t * x * z + s * y, t * x * y + s * z, t * y * y + c,
          t * y * z - s * x, t * x * z - s * y, t * y * z + s * x, t * z * z + c};
}

GrainBox BoxOf(const std::array<uint64_t, 3>& shape, const std::vector<uint32_t>& labels,
               uint32_t id, const std::vector<float>* gray = nullptr) {
  GrainBox b;
  b.id = id;
  b.size = {static_cast<int64_t>(shape[2]), static_cast<int64_t>(shape[1]),
            static_cast<int64_t>(shape[0])};
  b.labels = labels;
  if (gray) b.gray = *gray;
  b.threshold = 0.5;
  b.voxel_size = {kVoxel, kVoxel, kVoxel};
  return b;
}

struct Truth {
  double volume, area, sphericity;
};

Truth TruthOf(const std::vector<double>& c) {
  const int degree = static_cast<int>(std::lround(std::sqrt(c.size()))) - 1;
  const auto m = sh::MeasureSurface(degree, c);
  const double v = m.volume * std::pow(kVoxel, 3), a = m.area * kVoxel * kVoxel;
  return {v, a, std::cbrt(36 * std::numbers::pi * v * v) / a};
}

// Voxelised SH grains ≥ 30 voxels across (radius 17 voxels, perturbed to degree 8, rotated):
// the bounds, volume error ≤ 1 % and sphericity error ≤ 0.02, with the smoothed mask
// and with grey values. Voxelisation noise on a 34-voxel grain is ~0.1 voxel RMS in r, i.e.
// ~0.3 % in volume; the Gaussian's curvature shift σ²/R ≈ 0.04 voxel adds ~0.7 % for the mask.
TEST(FitGrain, VoxelisedShGrainsMatchTruth) {
  const std::array<uint64_t, 3> shape{48, 48, 48};
  for (uint64_t seed : {1u, 2u, 3u}) {
    SyntheticGrain g;
    g.id = 5;
    g.coefficients = testing::RandomGrainCoefficients(8, 17.0, 0.12, seed);
    g.centre = {23.6, 24.1, 23.9};
    g.rotation =
        Rotation({1.0, 2.0, 0.5 * static_cast<double>(seed)}, 0.7 * static_cast<double>(seed));
    std::vector<float> gray;
    const auto labels = Rasterize(shape, {g}, &gray);
    const Truth truth = TruthOf(g.coefficients);
    TransformCache cache;
    FitOptions opt;
    for (bool use_gray : {false, true}) {
      const GrainFit f = FitGrain(BoxOf(shape, labels, 5, use_gray ? &gray : nullptr), opt, cache);
      const ShapeRecord& r = f.record;
      SCOPED_TRACE(::testing::Message() << "seed " << seed << (use_gray ? " gray" : " mask"));
      EXPECT_TRUE(r.star_shaped);
      EXPECT_EQ(r.degree, 20);
      EXPECT_NEAR(r.volume / truth.volume, 1.0, 0.01);
      EXPECT_NEAR(r.sphericity, truth.sphericity, 0.02);
      EXPECT_LT(r.fit_rms / kVoxel, 0.3);
      // Centroid within 0.6 voxel of the SH expansion centre (no l = 1 terms, so the solid's
      // centroid differs from it only at second order in the perturbation).
      for (int a = 0; a < 3; ++a) {
        EXPECT_NEAR(r.centroid[static_cast<size_t>(a)] / kVoxel, g.centre[static_cast<size_t>(a)],
                    0.6);
      }
      EXPECT_GE(r.principal_lengths[0], r.principal_lengths[1]);
      EXPECT_GE(r.principal_lengths[1], r.principal_lengths[2]);
      EXPECT_GT(r.convexity, 0.9);
      EXPECT_LE(r.convexity, 1.0);
      EXPECT_GT(r.roundness, 0.0);
      EXPECT_LE(r.roundness, 1.0);
      const MeshCheck check = CheckMesh(r.mesh, false);
      EXPECT_TRUE(check.ok()) << check.problem;
      EXPECT_NEAR(check.volume / r.volume, 1.0, 0.01);
    }
  }
}

// Exact area of an ellipsoid by Gauss–Legendre × trapezoid quadrature of its parametric form
// (smooth periodic integrand, converged to ~1e-13 with 120 × 240 points).
double EllipsoidArea(double a, double b, double c) {
  std::vector<double> x, w;
  sh::GaussLegendre(120, x, w);
  double area = 0;
  for (size_t i = 0; i < x.size(); ++i) {
    const double ct = x[i], st = std::sqrt(1 - ct * ct);
    for (int j = 0; j < 240; ++j) {
      const double p = 2 * std::numbers::pi * j / 240;
      const double nx = b * c * st * std::cos(p), ny = a * c * st * std::sin(p), nz = a * b * ct;
      area += w[i] * std::sqrt(nx * nx + ny * ny + nz * nz) * 2 * std::numbers::pi / 240;
    }
  }
  return area;
}

// Anisotropic voxels (1, 1.5, 2) × 10 µm: a sphere and a rotated ellipsoid sampled by the
// voxel-centre rule in metres must come out right in metres. The coarsest axis has 2e-5 m
// voxels, so the voxelisation noise in r is ~0.1 of those (~2 µm) on radii of 150-300 µm,
// ≲ 1 % of volume and area; the blur's curvature shift is corrected with an isotropic σ
// (σ_vox times the geometric-mean voxel), which leaves a bias of order (σ_z² − σ²)/R ≈ 0.3 %.
// Measured: volume −0.36 % / −0.33 %, area −0.18 % / −0.18 %, sphericity −0.0006 / −0.0004
// (sphere / ellipsoid). Bounds: volume 1 %, area 1 %, sphericity 0.005 (the phantom
// bounds are 1 % and 0.02).
TEST(FitGrain, AnisotropicVoxelsGiveMetricDescriptors) {
  const std::array<double, 3> voxel{1e-5, 1.5e-5, 2e-5};
  struct Case {
    std::array<double, 3> semi;  // m, along the ellipsoid's own axes
    std::array<double, 9> rotation;
  };
  const Case cases[] = {{{2.4e-4, 2.4e-4, 2.4e-4}, {1, 0, 0, 0, 1, 0, 0, 0, 1}},
                        {{3.0e-4, 2.2e-4, 1.6e-4}, Rotation({1.0, -0.4, 0.7}, 0.9)}};
  for (const Case& cs : cases) {
    const auto [a, b, c] = cs.semi;
    const double ext = 1.25 * a;
    std::array<int64_t, 3> n{};
    for (size_t k = 0; k < 3; ++k) n[k] = static_cast<int64_t>(std::ceil(2 * ext / voxel[k])) + 1;
    GrainBox box;
    box.id = 3;
    box.size = n;
    box.voxel_size = voxel;
    box.labels.assign(static_cast<size_t>(n[0] * n[1] * n[2]), 0);
    const std::array<double, 3> centre{ext + 0.3 * voxel[0], ext - 0.2 * voxel[1],
                                       ext + 0.1 * voxel[2]};
    const auto& R = cs.rotation;  // world_from_ellipsoid, row-major
    for (int64_t z = 0; z < n[2]; ++z)
      for (int64_t y = 0; y < n[1]; ++y)
        for (int64_t x = 0; x < n[0]; ++x) {
          const double w[3] = {x * voxel[0] - centre[0], y * voxel[1] - centre[1],
                               z * voxel[2] - centre[2]};
          double q[3];
          for (int k = 0; k < 3; ++k) q[k] = R[k] * w[0] + R[3 + k] * w[1] + R[6 + k] * w[2];
          if (q[0] * q[0] / (a * a) + q[1] * q[1] / (b * b) + q[2] * q[2] / (c * c) <= 1)
            box.labels[static_cast<size_t>((z * n[1] + y) * n[0] + x)] = 3;
        }
    TransformCache cache;
    FitOptions opt;
    opt.degree = 12;
    const GrainFit f = FitGrain(box, opt, cache);
    const double v = 4.0 / 3 * std::numbers::pi * a * b * c, area = EllipsoidArea(a, b, c);
    const double sph = std::cbrt(36 * std::numbers::pi * v * v) / area;
    SCOPED_TRACE(::testing::Message()
                 << "semi-axes " << a << " " << b << " " << c << ": volume "
                 << f.record.volume / v - 1 << ", area " << f.record.area / area - 1
                 << ", sphericity " << f.record.sphericity - sph);
    EXPECT_TRUE(f.record.star_shaped);
    EXPECT_NEAR(f.record.volume / v, 1.0, 0.01);
    EXPECT_NEAR(f.record.area / area, 1.0, 0.01);
    EXPECT_NEAR(f.record.sphericity, sph, 0.005);
    // Principal lengths in metres, longest first: 2a, 2b, 2c within two coarse voxels.
    EXPECT_NEAR(f.record.principal_lengths[0], 2 * a, 2 * voxel[2]);
    EXPECT_NEAR(f.record.principal_lengths[2], 2 * c, 2 * voxel[2]);
    for (size_t k = 0; k < 3; ++k) EXPECT_NEAR(f.record.centroid[k], centre[k], 0.5 * voxel[k]);
  }
}

// The rotation is right-handed, orthonormal, longest axis first; for a prolate ellipsoid along
// world y the first axis is ±y.
TEST(FitGrain, PrincipalFrameOfEllipsoid) {
  const std::array<uint64_t, 3> shape{40, 56, 40};
  std::vector<uint32_t> labels(shape[0] * shape[1] * shape[2], 0);
  for (uint64_t z = 0; z < shape[0]; ++z)
    for (uint64_t y = 0; y < shape[1]; ++y)
      for (uint64_t x = 0; x < shape[2]; ++x) {
        const double dx = (x - 19.5) / 12.0, dy = (y - 27.5) / 22.0, dz = (z - 19.5) / 15.0;
        if (dx * dx + dy * dy + dz * dz <= 1) labels[(z * shape[1] + y) * shape[2] + x] = 3;
      }
  TransformCache cache;
  const GrainFit f = FitGrain(BoxOf(shape, labels, 3), FitOptions{}, cache);
  const auto& R = f.record.rotation;
  EXPECT_NEAR(std::abs(R[3]), 1.0, 1e-6);  // column 0 = ±y
  EXPECT_NEAR(std::abs(R[7]), 1.0, 1e-6);  // column 1 = ±z (15 > 12)
  const double det = R[0] * (R[4] * R[8] - R[5] * R[7]) - R[1] * (R[3] * R[8] - R[5] * R[6]) +
                     R[2] * (R[3] * R[7] - R[4] * R[6]);
  EXPECT_NEAR(det, 1.0, 1e-12);
  // Principal lengths ≈ 44, 30, 24 voxels (voxelisation and the smoothing: ±1 voxel).
  EXPECT_NEAR(f.record.principal_lengths[0] / kVoxel, 44, 1.0);
  EXPECT_NEAR(f.record.principal_lengths[1] / kVoxel, 30, 1.0);
  EXPECT_NEAR(f.record.principal_lengths[2] / kVoxel, 24, 1.0);
  EXPECT_NEAR(f.record.elongation, 30.0 / 44, 0.03);
  EXPECT_NEAR(f.record.flatness, 24.0 / 30, 0.04);
}

// A cup: a ball with a deep conical pocket reaching past the centroid's shell. Rays into the
// pocket cross the surface more than once.
TEST(FitGrain, DetectsNonStarShape) {
  const std::array<uint64_t, 3> shape{44, 44, 44};
  std::vector<uint32_t> labels(shape[0] * shape[1] * shape[2], 0);
  for (uint64_t z = 0; z < shape[0]; ++z)
    for (uint64_t y = 0; y < shape[1]; ++y)
      for (uint64_t x = 0; x < shape[2]; ++x) {
        const double dx = x - 21.5, dy = y - 21.5, dz = z - 21.5;
        const bool ball = dx * dx + dy * dy + dz * dz <= 18 * 18;
        // A slot from the +x side, 6 voxels wide in y, reaching x > 6 (past the centre's
        // neighbourhood but not through it).
        const bool slot = dx > 6 && std::abs(dy) < 3 && std::abs(dz) < 12;
        // A pocket whose rim overhangs: a cavity at dx ∈ [9, 15], open by the slot.
        const bool cavity = dx > 9 && dx < 15 && dy * dy + dz * dz < 11 * 11;
        if (ball && !slot && !cavity) labels[(z * shape[1] + y) * shape[2] + x] = 9;
      }
  TransformCache cache;
  const GrainFit f = FitGrain(BoxOf(shape, labels, 9), FitOptions{}, cache);
  EXPECT_FALSE(f.record.star_shaped);
  EXPECT_GT(f.info.multi_crossing_rays, 0);
  // Fallback to the outermost crossing fills the cavity: the SH volume exceeds the voxels'.
  EXPECT_GT(f.info.volume_vs_voxels, 0.005);
}

// A C-shaped grain (240° of a torus, major radius 13, tube radius 6 voxels): its centroid,
// 13 sin(120°)/(2π/3) ≈ 5.4 voxels from the axis, lies in the gap, outside the tube (7..19).
// Rays from it would miss the solid; they start at the most interior voxel instead, which
// becomes the frame origin, and the grain is fitted as non-star-shaped.
TEST(FitGrain, CentroidOutsideGrainUsesMostInteriorOrigin) {
  const std::array<uint64_t, 3> shape{24, 50, 50};
  std::vector<uint32_t> labels(shape[0] * shape[1] * shape[2], 0);
  const double cx = 24.5, cy = 24.5, cz = 11.5;
  for (uint64_t z = 0; z < shape[0]; ++z)
    for (uint64_t y = 0; y < shape[1]; ++y)
      for (uint64_t x = 0; x < shape[2]; ++x) {
        const double dx = x - cx, dy = y - cy, dz = z - cz;
        const double rho = std::hypot(dx, dy);
        const double angle = std::atan2(dy, dx);  // the arc is |angle| ≤ 120°
        const bool tube = (rho - 13) * (rho - 13) + dz * dz <= 36;
        if (tube && std::abs(angle) <= 2 * std::numbers::pi / 3)
          labels[(z * shape[1] + y) * shape[2] + x] = 4;
      }
  TransformCache cache;
  FitOptions opt;
  opt.degree = 8;
  const GrainBox box = BoxOf(shape, labels, 4);
  const GrainFit f = FitGrain(box, opt, cache);
  EXPECT_TRUE(f.info.origin_moved);
  EXPECT_FALSE(f.record.star_shaped);
  // The voxel centroid is in the gap, on the +x side of the axis (the arc's middle is at +x).
  EXPECT_GT(f.info.voxel_centroid[0] / kVoxel, cx + 3);
  EXPECT_LT(f.info.voxel_centroid[0] / kVoxel, cx + 7);
  // The frame origin is in the tube, on its centre line (distance map maximum), and a voxel
  // of the grain.
  const double ox = f.record.centroid[0] / kVoxel, oy = f.record.centroid[1] / kVoxel,
               oz = f.record.centroid[2] / kVoxel;
  EXPECT_NEAR(std::hypot(ox - cx, oy - cy), 13.0, 1.5);
  EXPECT_NEAR(oz, cz, 1.0);
  const auto vi = [](double v) { return static_cast<uint64_t>(std::lround(v)); };
  EXPECT_EQ(labels[(vi(oz) * shape[1] + vi(oy)) * shape[2] + vi(ox)], 4u);
  // Seen from the middle of the arc almost all of the C is star-shaped (a few rays graze the
  // tube's inner side twice), so the fit is close to the voxels: 5 % bounds the outermost-
  // crossing fallback's extra volume on those rays (measured −0.1 %).
  EXPECT_LT(std::abs(f.info.volume_vs_voxels), 0.05);
  EXPECT_TRUE(std::isfinite(f.record.sphericity));
  EXPECT_GT(f.record.sphericity, 0.0);
}

// The AVX2 loops of FitGrain (blur rows, ray march, refinement) do the scalar loops' float and
// double operations lane by lane, so the fits are the same to the bit: compared here against
// CT2DEM_SHAPE_SIMD=0 (the scalar loops) on grains that take every path: the mask and grey
// fields, other blur widths, rays leaving the box, several crossings (a cup) and rays from a
// moved origin (a C, whose centroid is outside). On a CPU without AVX2 both runs are scalar.
TEST(FitGrain, SimdLoopsGiveTheScalarLoopsResults) {
  struct Case {
    std::string name;
    GrainBox box;
    FitOptions options;
  };
  std::vector<Case> cases;
  {
    const std::array<uint64_t, 3> shape{44, 46, 48};
    SyntheticGrain g;
    g.id = 5;
    g.coefficients = testing::RandomGrainCoefficients(8, 17.0, 0.12, 4);
    g.centre = {23.6, 22.1, 21.4};
    g.rotation = Rotation({1.0, 2.0, 0.5}, 0.9);
    std::vector<float> gray;
    const auto labels = Rasterize(shape, {g}, &gray);
    cases.push_back({"mask", BoxOf(shape, labels, 5), FitOptions{}});
    cases.push_back({"gray", BoxOf(shape, labels, 5, &gray), FitOptions{}});
    FitOptions wide;
    wide.smoothing = 1.3;  // 11 taps instead of 7
    cases.push_back({"gray, smoothing 1.3", BoxOf(shape, labels, 5, &gray), wide});
  }
  {
    // A ball cut by the box (rays leave it) with a slot into it (several crossings).
    const std::array<uint64_t, 3> shape{40, 40, 40};
    std::vector<uint32_t> labels(shape[0] * shape[1] * shape[2], 0);
    for (uint64_t z = 0; z < shape[0]; ++z)
      for (uint64_t y = 0; y < shape[1]; ++y)
        for (uint64_t x = 0; x < shape[2]; ++x) {
          const double dx = x - 21.5, dy = y - 20.5, dz = z - 19.5;
          const bool ball = dx * dx + dy * dy + dz * dz <= 17.5 * 17.5;
          const bool slot = dx > 5 && std::abs(dy) < 3 && std::abs(dz) < 10;
          if (ball && !slot) labels[(z * shape[1] + y) * shape[2] + x] = 9;
        }
    FitOptions opt;
    opt.smoothing = 0.5;  // 5 taps
    cases.push_back({"cup", BoxOf(shape, labels, 9), opt});
  }
  {
    const std::array<uint64_t, 3> shape{24, 50, 50};
    std::vector<uint32_t> labels(shape[0] * shape[1] * shape[2], 0);
    for (uint64_t z = 0; z < shape[0]; ++z)
      for (uint64_t y = 0; y < shape[1]; ++y)
        for (uint64_t x = 0; x < shape[2]; ++x) {
          const double dx = x - 24.5, dy = y - 24.5, dz = z - 11.5;
          const double rho = std::hypot(dx, dy);
          if ((rho - 13) * (rho - 13) + dz * dz <= 36 &&
              std::abs(std::atan2(dy, dx)) <= 2 * std::numbers::pi / 3)
            labels[(z * shape[1] + y) * shape[2] + x] = 4;
        }
    FitOptions opt;
    opt.degree = 8;
    cases.push_back({"C", BoxOf(shape, labels, 4), opt});
  }
  for (const Case& c : cases) {
    SCOPED_TRACE(c.name);
    TransformCache cache;
    ASSERT_EQ(unsetenv("CT2DEM_SHAPE_SIMD"), 0);
    const GrainFit simd = FitGrain(c.box, c.options, cache);
    ASSERT_EQ(setenv("CT2DEM_SHAPE_SIMD", "0", 1), 0);
    const GrainFit scalar = FitGrain(c.box, c.options, cache);
    ASSERT_EQ(unsetenv("CT2DEM_SHAPE_SIMD"), 0);
    const ShapeRecord &a = simd.record, &b = scalar.record;
    EXPECT_EQ(simd.info.multi_crossing_rays, scalar.info.multi_crossing_rays);
    EXPECT_EQ(simd.info.origin_moved, scalar.info.origin_moved);
    EXPECT_EQ(a.star_shaped, b.star_shaped);
    EXPECT_EQ(a.coefficients, b.coefficients);  // exactly: the same rays, the same roots
    EXPECT_EQ(a.fit_rms, b.fit_rms);
    EXPECT_EQ(a.volume, b.volume);
    EXPECT_EQ(a.convexity, b.convexity);
    EXPECT_EQ(a.mesh.vertices, b.mesh.vertices);
    // The paths meant to be taken are taken.
    if (c.name == "cup") {
      EXPECT_GT(scalar.info.multi_crossing_rays, 0);
    }
    if (c.name == "C") {
      EXPECT_TRUE(scalar.info.origin_moved);
    }
  }
}

TEST(FitGrain, RejectsBadGrains) {
  TransformCache cache;
  FitOptions opt;
  // Too small for degree 20: a ball of radius 4 voxels (~270 voxels).
  {
    const std::array<uint64_t, 3> shape{16, 16, 16};
    SyntheticGrain g;
    g.coefficients = {4.0 * 2 * std::sqrt(std::numbers::pi)};
    g.centre = {7.5, 7.5, 7.5};
    const auto labels = Rasterize(shape, {g});
    try {
      FitGrain(BoxOf(shape, labels, 1), opt, cache);
      ADD_FAILURE() << "no error";
    } catch (const InvalidArgument& e) {
      EXPECT_NE(std::string(e.what()).find("too few for SH degree 20"), std::string::npos)
          << e.what();
    }
    FitOptions low = opt;
    low.degree = 4;
    EXPECT_NO_THROW(FitGrain(BoxOf(shape, labels, 1), low, cache));
  }
  // Flat plate 40 x 40 x 2 and needle 40 x 2 x 2.
  for (int needle = 0; needle < 2; ++needle) {
    const std::array<uint64_t, 3> shape{12, 48, 48};
    std::vector<uint32_t> labels(shape[0] * shape[1] * shape[2], 0);
    for (uint64_t z = 5; z < 7; ++z)
      for (uint64_t y = 4; y < (needle ? 6u : 44u); ++y)
        for (uint64_t x = 4; x < 44; ++x) labels[(z * shape[1] + y) * shape[2] + x] = 2;
    try {
      FitGrain(BoxOf(shape, labels, 2), opt, cache);
      ADD_FAILURE() << "no error";
    } catch (const InvalidArgument& e) {
      EXPECT_NE(std::string(e.what()).find(needle ? "needle" : "flat"), std::string::npos)
          << e.what();
      EXPECT_EQ(std::string(e.what()).rfind("shape: grain 2: ", 0), 0u) << e.what();
    }
  }
  // NaN in the grey values; a grain absent from its box.
  {
    const std::array<uint64_t, 3> shape{40, 40, 40};
    SyntheticGrain g;
    g.coefficients = {15.0 * 2 * std::sqrt(std::numbers::pi)};
    g.centre = {19.5, 19.5, 19.5};
    std::vector<float> gray;
    const auto labels = Rasterize(shape, {g}, &gray);
    gray[gray.size() / 2 + 3] = NAN;
    EXPECT_THROW(FitGrain(BoxOf(shape, labels, 1, &gray), opt, cache), InvalidArgument);
    EXPECT_THROW(FitGrain(BoxOf(shape, labels, 4), opt, cache), InvalidArgument);
  }
}

// With --target-error the degree is the smallest meeting the target: a sphere needs L ≤ 2,
// a rough grain more; the reported RMS is below the target.
TEST(FitGrain, TargetErrorPicksDegree) {
  const std::array<uint64_t, 3> shape{48, 48, 48};
  SyntheticGrain g;
  g.coefficients = testing::RandomGrainCoefficients(10, 17.0, 0.15, 7);
  g.centre = {23.5, 23.5, 23.5};
  std::vector<float> gray;
  const auto labels = Rasterize(shape, {g}, &gray);
  TransformCache cache;
  FitOptions opt;
  opt.target_error = 0.3;
  opt.max_degree = 30;
  const GrainFit f = FitGrain(BoxOf(shape, labels, 1, &gray), opt, cache);
  EXPECT_GT(f.record.degree, 3);
  EXPECT_LT(f.record.degree, 30);
  EXPECT_LE(f.record.fit_rms / kVoxel, 0.3);
  EXPECT_EQ(f.record.coefficients.size(),
            static_cast<size_t>(sh::CoefficientCount(f.record.degree)));
}

TEST(FitMesh, LeastSquaresOnClosedMeshAndRejectsOpenOne) {
  // An ellipsoid mesh (level-4 icosphere scaled), shifted and rotated in world coordinates.
  TriangleMesh m = Icosphere(4);
  const auto R = Rotation({0.3, 1.0, 0.2}, 0.9);
  for (auto& v : m.vertices) {
    const std::array<double, 3> p{3e-4 * v[0], 2e-4 * v[1], 1.5e-4 * v[2]};
    for (int a = 0; a < 3; ++a) {
      v[static_cast<size_t>(a)] = 1e-3 * (a + 1) + R[static_cast<size_t>(3 * a)] * p[0] +
                                  R[static_cast<size_t>(3 * a + 1)] * p[1] +
                                  R[static_cast<size_t>(3 * a + 2)] * p[2];
    }
  }
  TransformCache cache;
  FitOptions opt;
  opt.degree = 12;
  const GrainFit f = FitMesh(m, 1, opt, 1e-7, cache);
  EXPECT_TRUE(f.record.star_shaped);
  const double v = 4.0 / 3 * std::numbers::pi * 3e-4 * 2e-4 * 1.5e-4;
  // The input mesh (inscribed polyhedron) has −0.3 % volume; the SH fit through its vertices
  // bulges between them, so ±1 %.
  EXPECT_NEAR(f.record.volume / v, 1.0, 0.01);
  EXPECT_NEAR(f.record.centroid[0], 1e-3, 1e-7);
  EXPECT_NEAR(f.record.principal_lengths[0], 6e-4, 6e-6);
  EXPECT_NEAR(f.record.principal_lengths[2], 3e-4, 6e-6);
  m.faces.pop_back();
  EXPECT_THROW(FitMesh(m, 1, opt, 1e-7, cache), InvalidArgument);
}

}  // namespace
}  // namespace ct2dem::shape
