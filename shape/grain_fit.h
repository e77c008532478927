#pragma once
/// @file Fitting one grain: principal frame from voxel moments, r(θ,φ) by rays from the
/// centroid, SH analysis, degree choice, closed mesh, descriptors.
///
/// Surface placement. Without grey values the grain's label mask (1 inside, 0 outside; other
/// grains count as outside) is smoothed by a Gaussian of σ = `smoothing` voxels and the surface
/// is its 0.5 level set. With /gray the surface is where the smoothed, trilinearly interpolated
/// grey value equals the threshold, after setting the voxels of other grains to the mirrored
/// pore level 2·threshold − (mean grey of the grain), so touching neighbours do not merge into
/// the grain. Blurring moves a curved level set inwards by σ² H (H the mean curvature); this is
/// corrected to first order from the curvature of a first fit (σ² = smoothing² for the mask,
/// smoothing² + gray_blur² for grey values).
/// Each ray marches from the centroid in steps of ≤ 0.5 voxel to the edge of the grain's box or
/// to the blur's reach beyond the farthest voxel of the grain, whichever comes first;
/// every inside→outside change is a crossing; the last one is refined by the Illinois variant
/// of regula falsi (six steps and a secant, ~1e-5 voxel). Steps that provably cannot add a
/// crossing (nearer than the nearest cell not wholly inside, or past the first step beyond the
/// farthest cell not wholly outside) are skipped, and cells wholly inside or outside are not
/// interpolated; the crossings are those of taking and interpolating every step.
///
/// Ray origin. Rays start at the voxel centroid, unless it lies outside the grain (shell
/// fragments, crescents, bent grains): then they start at the grain's most interior voxel, the
/// maximum of its (chamfer, metric) distance map, found by MostInteriorVoxel. The ray origin is
/// the origin of the grain frame and is stored as ShapeRecord::centroid (the schema's "origin of
/// the grain frame"); the voxel centroid goes to FitInfo::voxel_centroid and the additive
/// shapes.h5 column /grains/voxel_centroid, and FitInfo::origin_moved (/grains/origin_moved)
/// flags such grains. The principal axes stay those of the voxel moments.
///
/// Star-shape test and fallback. A ray with more than one crossing makes the grain
/// non-star-shaped: star_shaped = 0, the number of such rays is kept,
/// and the outermost crossing is used (so the SH surface fills re-entrant pockets). The extra
/// error this causes is measured as the relative difference between the SH volume and the voxel
/// volume (`volume_vs_voxels`), which is stored for every grain and logged for non-star ones.
///
/// Bad grains (InvalidArgument naming the grain): absent from the labels, fewer voxels than the
/// degree needs, flat or needle-like, NaN in the grey values. A surface that cannot be meshed
/// (r ≤ 0 somewhere, a mesh that fails CheckMesh) is a NumericalError.

#include <array>
#include <cstdint>
#include <map>
#include <memory>
#include <mutex>
#include <vector>

#include "core/json.h"
#include "core/labels_schema.h"
#include "core/shapes_schema.h"
#include "shape/sh_transform.h"

namespace ct2dem::shape {

/// Options of the fit (one set for a run).
struct FitOptions {
  int degree = 20;          ///< SH degree L when no target error is set (--degree)
  double target_error = 0;  ///< voxels; > 0 picks per grain the smallest L whose RMS radial
                            ///< error is below it (--target-error)
  int max_degree = 40;      ///< upper bound of L with --target-error (--max-degree)
  int rings = 0;            ///< θ rings of the ray grid, ≥ L + 1; 0 = auto (--rings)
  int mesh_level = 4;       ///< icosphere subdivision of the output mesh (--mesh-level)
  int hull_level = 3;       ///< icosphere level of the convexity's hull, ≤ mesh_level (the
                            ///< coarser one is used if not); see ShMeshConvexity (--hull-level)
  double smoothing = 0.8;   ///< voxels, σ of the Gaussian applied to the mask or grey values
  double gray_blur = 0;     ///< voxels, known blur σ already in /gray (PSF + filters), for the
                            ///< curvature correction (--gray-blur)
  /// Also run CGAL's does_self_intersect on every mesh (--check-self-intersection). Off by
  /// default: the always-on radial-graph test already proves these meshes embedded (see
  /// shape/mesh.h), and CGAL's test costs ~10 ms per level-4 mesh.
  bool check_self_intersection = false;
  /// Throws InvalidArgument naming the option and value.
  void Validate() const;
  /// The options as JSON (for provenance).
  Json ToJson() const;
  /// θ rings used for analysis at degree L.
  int RingsFor(int degree) const;
};

/// The neighbourhood of one grain cut from labels.h5 (its bbox plus a margin).
struct GrainBox {
  uint32_t id = 0;
  std::array<int64_t, 3> offset{};  ///< voxel index (x, y, z) of the box's first voxel
  std::array<int64_t, 3> size{};    ///< voxels (x, y, z)
  std::vector<uint32_t> labels;     ///< z-y-x, size[0]·size[1]·size[2]
  std::vector<float> gray;          ///< empty, or grey values like `labels`
  double threshold = 0;             ///< grey level of the solid/pore boundary
  bool solid_is_bright = true;
  std::array<double, 3> voxel_size{1, 1, 1};  ///< m (x, y, z)
  std::array<double, 3> origin{0, 0, 0};      ///< m, centre of voxel (0, 0, 0) of the volume
};

/// Margin (voxels) to add around a bbox for the smoothing kernel and the marching.
int BoxMargin(const FitOptions& options);

/// Diagnostics of one fit beyond the ShapeRecord.
struct FitInfo {
  int64_t voxel_count = 0;
  /// Centroid of the grain's voxels (m, world). The origin of the grain frame (ShapeRecord::
  /// centroid, where the rays start and r(θ,φ) is measured from) is this point, except when it
  /// lies outside the grain (origin_moved).
  std::array<double, 3> voxel_centroid{};
  /// The centroid was outside the grain, so the frame origin is the voxel farthest from the
  /// grain's boundary (maximum of its distance map) instead.
  bool origin_moved = false;
  int multi_crossing_rays = 0;  ///< rays with > 1 crossing (0 for a star-shaped grain)
  double volume_vs_voxels = 0;  ///< (V_SH − V_voxels) / V_voxels
  int analysis_degree = 0;      ///< degree of the transform before truncation
  /// CPU time (s) of the calling thread in the phases: box set-up + moments + field, rays, SH
  /// analysis and degree choice, descriptors, mesh + checks, convex hull.
  double t_setup = 0, t_rays = 0, t_transform = 0, t_describe = 0, t_mesh = 0, t_hull = 0;
};

/// Result of FitGrain.
struct GrainFit {
  ShapeRecord record;
  FitInfo info;
};

/// Shared, lazily built transforms (one per degree and ring count). Thread-safe.
class TransformCache {
 public:
  const ShTransform& Get(int degree, int n_theta, bool second);

 private:
  std::mutex mutex_;
  std::map<std::array<int, 3>, std::unique_ptr<ShTransform>> cache_;
};

/// Keeps freed heap memory in the process (glibc: mmap threshold 256 MiB, trim threshold 1 GiB)
/// so each grain's buffers (a few 100 kB) are reused rather than returned to the kernel and
/// faulted in again: on the 2-vCPU VM of bench/shape/RESULTS.md a page fault costs ~10 µs and
/// fresh buffers took ~75 % of a grain's set-up time. Process-wide; RunShape calls it once
/// before fitting. A no-op without glibc.
void KeepFreedMemoryForReuse();

/// Throws NumericalError "shape: grain <id>: <field> is <value> …" when any number of the
/// record (centroid, rotation, fit_rms, volume, area, equivalent_diameter, principal_lengths,
/// the descriptors, a coefficient, a mesh vertex) is NaN or infinite: no NaN ever reaches
/// shapes.h5. FinishRecord ends with it (so --skip-bad can skip such a grain) and RunShape runs
/// it again on every record before it creates the output.
void RequireFinite(const ShapeRecord& record);

/// Fits one grain. Throws InvalidArgument for a bad grain, NumericalError for an unmeshable
/// surface; messages start "shape: grain <id>: ".
GrainFit FitGrain(const GrainBox& box, const FitOptions& options, TransformCache& transforms);

/// Fills the descriptors, mesh and checks of `record` from its id, degree and coefficients
/// (grain frame). Throws NumericalError when the surface has r ≤ 0 or its mesh fails CheckMesh.
void FinishRecord(ShapeRecord& record, const FitOptions& options, TransformCache& transforms,
                  FitInfo* timing = nullptr);

/// Fits a closed triangle mesh given in world coordinates (e.g. read from STL): principal frame
/// from the solid's volume moments, then regularised least squares (FitLeastSquares, penalty
/// `lambda`) of the vertices' radii, degree `options.degree`. Star-shaped means every face turns
/// counter-clockwise seen from the centroid. Throws InvalidArgument when the mesh is not closed
/// and outward (CheckMesh) or has fewer vertices than the degree needs.
GrainFit FitMesh(const TriangleMesh& mesh, uint32_t id, const FitOptions& options, double lambda,
                 TransformCache& transforms);

/// Principal frame of a point cloud of voxel centres (m): centroid and world_from_grain
/// (row-major, columns = axes by decreasing variance, right-handed; each of the first two axes
/// points to the side of positive third moment, or of its largest component when the third
/// moment vanishes). `variances` receives the eigenvalues (m², decreasing).
void PrincipalFrame(const std::vector<std::array<double, 3>>& points,
                    std::array<double, 3>& centroid, std::array<double, 9>& rotation,
                    std::array<double, 3>& variances);

}  // namespace ct2dem::shape
