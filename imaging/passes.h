#pragma once
/// @file The individual passes of the imaging pipeline, on whole in-memory volumes stored z, y, x
/// (slowest first). Each pass is deterministic and gives the same result for any OpenMP thread
/// count (no floating-point reductions across threads).
///
/// During segmentation a single uint32 array carries the phase and then the labels: 0 is
/// background (pore, or outside the field of view), kSolid is solid not yet assigned to a grain,
/// and 1..N are grains. This keeps the working set at 8 bytes per voxel (labels + distance map).

#include <array>
#include <cstdint>
#include <span>
#include <vector>

#include "core/progress.h"

namespace ct2dem::imaging {

/// Label value of a solid voxel that belongs to no grain yet.
inline constexpr uint32_t kSolid = 0xFFFFFFFFu;
/// Largest valid grain label (values above are reserved for pass-internal marks).
inline constexpr uint32_t kMaxLabel = 0xFFFFFF00u;

/// Volume extents (z, y, x) and voxel size (x, y, z) in any consistent length unit.
struct Grid {
  std::array<uint64_t, 3> shape{0, 0, 0};        ///< voxels (z, y, x)
  std::array<double, 3> spacing{1.0, 1.0, 1.0};  ///< voxel size (x, y, z), > 0

  uint64_t nx() const { return shape[2]; }
  uint64_t ny() const { return shape[1]; }
  uint64_t nz() const { return shape[0]; }
  uint64_t size() const { return shape[0] * shape[1] * shape[2]; }
  uint64_t Index(uint64_t x, uint64_t y, uint64_t z) const {
    return (z * shape[1] + y) * shape[2] + x;
  }
};

/// Circular field of view in the x-y plane (voxel units, centre of voxel 0 at 0). r <= 0 = none.
struct FieldOfView {
  double cx = 0;
  double cy = 0;
  double r = 0;
  bool active() const { return r > 0; }
  /// True if the column (x, y) is inside the reconstructed circle.
  bool Inside(double x, double y) const {
    return !active() || (x - cx) * (x - cx) + (y - cy) * (y - cy) <= r * r;
  }
};

/// Separable 3-D Gaussian filter of `in` (any arithmetic voxel type) into float. `sigma` is in
/// units of the smallest voxel size; each axis uses sigma · min_spacing / spacing_axis. The kernel
/// is truncated at 3 sigma and the volume mirrored at its faces. sigma <= 0 copies.
template <typename T>
std::vector<float> GaussianFilter(std::span<const T> in, const Grid& grid, double sigma,
                                  Progress* progress = nullptr);

/// 3-D median over the 3×3×3 neighbourhood (clipped at the faces), into float.
template <typename T>
std::vector<float> MedianFilter3(std::span<const T> in, const Grid& grid,
                                 Progress* progress = nullptr);

/// Non-local means per z-slice (OpenCV's cv::fastNlMeansDenoising, 7×7 patches, 21×21 search
/// window; Buades, Coll & Morel, "A non-local algorithm for image denoising", CVPR 2005), into
/// float. `h` is the filter strength in grey levels of the input; h <= 0 takes the noise level
/// estimated by EstimateNoiseSigma(). 8-bit input is filtered as is (patch distance L2);
/// 16-bit input as 16-bit with the L1 patch distance (OpenCV filters 16-bit only with L1);
/// float input is scaled linearly from its [min, max] onto 0..65535, filtered as 16-bit and
/// scaled back (so it is quantised to (max − min)/65535). Slices are independent, so the
/// result does not depend on the thread count.
template <typename T>
std::vector<float> NonLocalMeans(std::span<const T> in, const Grid& grid, double h,
                                 Progress* progress = nullptr);

/// Robust noise standard deviation of a volume: 1.4826 · median |v(x+1) − v(x)| / √2 over
/// x-neighbour pairs (pairs inside flat regions dominate the median, so edges barely bias it).
template <typename T>
double EstimateNoiseSigma(std::span<const T> in, const Grid& grid);

/// Converts to float without filtering.
template <typename T>
std::vector<float> ToFloat(std::span<const T> in);

/// Otsu threshold of the 3-D histogram of `values` (a volume on `grid`), restricted to the
/// columns (x, y) where `column_valid` [ny][nx] is non-zero (every voxel when it is empty), from
/// `bins` equal bins over [min, max]. Returns the grey value separating the classes (the upper
/// edge of the last bin of the dark class). Throws InvalidArgument ("imaging: ...") when all
/// valid voxels have the same value.
/// When `separability` is given it receives OtsuSeparability() of the histogram.
float OtsuThreshold(std::span<const float> values, const Grid& grid,
                    std::span<const uint8_t> column_valid, int bins = 1024,
                    double* separability = nullptr);

/// Otsu's separability η = σ²_between / σ²_total of the split after bin `t` (0..1). A unimodal
/// Gaussian histogram gives 2/π ≈ 0.64, a uniform one 0.75; two equal classes of contrast c
/// under Gaussian noise σ give s²/(s² + 4) with s = c/σ (0.9 at s = 6).
double OtsuSeparability(std::span<const uint64_t> histogram, int t);

/// Below this separability the histogram is taken as not bimodal (no solid/pore boundary): it
/// separates no better than a single Gaussian does (2/π ≈ 0.637); for two equal classes that
/// is an effective SNR under ~ 2.7 after denoising (≥ 9 % of the voxels on the wrong side).
/// Unequal classes lower η at the same contrast (the IDOX scan, 18 % binder, gives 0.67), so
/// the bound sits just above the unimodal value rather than at a contrast target.
inline constexpr double kMinSeparability = 0.65;

/// Otsu's threshold index on a histogram: the last bin of the dark class, maximising the
/// between-class variance; when empty bins follow the best split (equal variance), the middle
/// of that gap. Returns -1 when fewer than two bins are populated.
int OtsuBin(std::span<const uint64_t> histogram);

/// Fills enclosed pores: background voxels (label 0) not connected to the volume faces by a
/// 6-connected path of background (as scipy.ndimage.binary_fill_holes) become kSolid (voxels
/// outside the field of view are background reaching the faces). Returns the number of voxels
/// filled.
uint64_t FillHoles(std::vector<uint32_t>& labels, const Grid& grid, int solid_connectivity,
                   Progress* progress = nullptr);

/// Removes connected components of kSolid smaller than `min_voxels` (setting them to 0).
/// Returns the number of components removed.
uint64_t RemoveSpecks(std::vector<uint32_t>& labels, const Grid& grid, uint64_t min_voxels,
                      int connectivity, Progress* progress = nullptr);

/// Exact Euclidean distance (not squared) from every non-zero voxel of `labels` to the nearest
/// zero voxel, with anisotropic spacing, in the units of `grid.spacing`; 0 on background.
/// Outside the volume counts as not background (like scipy's distance_transform_edt). When the
/// volume holds no background at all every distance is +infinity. Felzenszwalb & Huttenlocher,
/// "Distance transforms of sampled functions", Theory of Computing 8 (2012) 415–428: separable
/// lower envelope of parabolas, linear time per line.
std::vector<float> DistanceTransform(std::span<const uint32_t> labels, const Grid& grid,
                                     Progress* progress = nullptr);

/// Result of the marker-controlled watershed.
struct WatershedStats {
  uint64_t maxima = 0;   ///< regional maxima of the distance map (basins before merging)
  uint64_t markers = 0;  ///< h-maxima markers (basins kept), = grains before size filtering
};

/// Marker-controlled watershed of the solid (kSolid voxels of `labels`) on the distance map,
/// with the h-maxima of `distance` as markers, in one flooding: every regional maximum (a
/// connected plateau with no higher neighbour) starts a basin; basins are flooded in order of
/// decreasing distance (a bucket queue on the distance quantised to 1/1024 voxel, first-in
/// first-out within a bucket, so plateaus are split by geodesic distance);
/// when two basins first meet at level v, the one with the lower peak P is merged into the other
/// if P − v < h. A maximum is kept exactly when its dynamic is >= h, which is the definition of
/// the h-maxima markers (Soille, Morphological Image Analysis, 2nd ed., 2003, §6.3.4), and the
/// merged basins end as a marker-controlled watershed from those markers would. Labels are
/// 1..markers in raster order of the kept maxima. `connectivity` is 6 or 26. Serial.
WatershedStats Watershed(std::vector<uint32_t>& labels, std::span<const float> distance,
                         const Grid& grid, double h, int connectivity,
                         Progress* progress = nullptr);

/// The same segmentation criterion as Watershed, computed in raster order (several times faster
/// on large volumes, where the flooding order defeats the caches): every solid voxel points to
/// its highest neighbour when that is strictly higher (steepest ascent; first in neighbour order on
/// ties); groups of equal distance with no way up are regional maxima (one basin each), other
/// groups drain through their exits by breadth-first distance. Adjacent basins meet at their pass
/// value (the highest min(d(p), d(q)) over adjacent voxels of the two); processing the passes in
/// decreasing order with the rule of Watershed (the lower peak P vanishes if P − pass < h) merges
/// exactly the basins whose maxima have a dynamic below h. Basin boundaries follow steepest
/// ascent instead of flooding order, so a few boundary voxels differ from Watershed. Falls back
/// to Watershed for volumes of 2³² − 256 voxels or more. Parallel where it reads only `distance`.
WatershedStats WatershedAscent(std::vector<uint32_t>& labels, std::span<const float> distance,
                               const Grid& grid, double h, int connectivity,
                               Progress* progress = nullptr);

/// Merges adjacent grains whose shared face area (6-connected voxel faces, weighted by face
/// area) exceeds `ratio` times the surface area of the smaller of the two (its faces to any
/// other label or background). Pairs are merged in decreasing order of that ratio. Labels are
/// not renumbered (call Relabel). Returns the number of merges.
uint64_t MergeOverSegmented(std::vector<uint32_t>& labels, const Grid& grid, double ratio);

/// Sets grains with fewer than `min_voxels` voxels to 0, then renumbers the remaining grains
/// 1..N in raster order of their first voxel. Returns {N, dropped}.
std::array<uint64_t, 2> DropSmallAndRelabel(std::vector<uint32_t>& labels, const Grid& grid,
                                            uint64_t min_voxels);

/// Per-grain statistics of a relabelled volume (labels 1..count).
struct GrainStats {
  int64_t voxel_count = 0;
  std::array<int64_t, 3> bbox_min{};  ///< (x, y, z)
  std::array<int64_t, 3> bbox_max{};
  std::array<double, 3> centroid{};  ///< voxel index units (x, y, z)
  bool touches_border = false;       ///< on a volume face or within 1.5 voxels of the FOV edge
};

/// Computes the grain statistics (exact integer sums, so independent of thread count).
std::vector<GrainStats> ComputeGrainStats(std::span<const uint32_t> labels, const Grid& grid,
                                          uint32_t count, const FieldOfView& fov);

}  // namespace ct2dem::imaging
