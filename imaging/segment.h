#pragma once
/// @file The imaging pipeline: denoise → threshold → fill holes → remove specks → distance map →
/// h-maxima marker watershed → optional merge → drop small grains → relabel → grain table.
/// Working memory: the input, plus 8 bytes per voxel (uint32 labels + float distance map; the
/// float grey volume exists only until the threshold, before the distance map).

#include <array>
#include <cstdint>
#include <functional>
#include <optional>
#include <string>
#include <vector>

#include "core/json.h"
#include "core/labels_schema.h"
#include "core/progress.h"
#include "imaging/passes.h"
#include "imaging/reader.h"

namespace ct2dem::imaging {

/// Options of the segmentation passes; defaults work on real sand scans.
struct SegmentOptions {
  std::array<double, 3> voxel_size{1.0, 1.0, 1.0};  ///< metres (x, y, z), > 0
  std::string denoise = "gaussian";  ///< gaussian | median (3×3×3) | nlmeans (per slice) | none
  double sigma = 1.0;                ///< Gaussian sigma, in voxels (of the smallest voxel size)
  double nlm_h = 0;  ///< nlmeans filter strength h, grey levels of the input; 0 = from the noise
  /// Ring-artefact correction (imaging/rings.h), after the denoise step: off (never; warns when
  /// the measured ring strength is at or above kRingStrengthThreshold), on (always), auto
  /// (when the strength is at or above kRingStrengthThreshold). The strength is measured in
  /// every mode on greyscale input. Default off: the detector cannot tell rings from
  /// rotationally ordered structure in a small field (a 54³ 3×3×3 ball lattice measures 0.082,
  /// and correcting it breaks 2 of its 27 grains), so a clean scan is never changed unasked;
  /// strong rings get the warning instead, and rings at or above kRingResidualWarning (which
  /// cut grains) stop the run with NumericalError unless `allow_rings`.
  std::string rings = "off";
  /// --allow-rings: with --rings off, keep rings at or above kRingResidualWarning uncorrected
  /// (the run proceeds with the warning and records `rings_allowed`) instead of stopping.
  bool allow_rings = false;
  std::string ring_centre = "slice";  ///< rotation centre: slice | fov | cx,cy (original pixels)
  /// Radial median length of the ring correction, pixels; 0 = by the measured strength (15, or
  /// 31 from kRingResidualWarning: RingWindowFor in imaging/rings.h).
  double ring_window = 0;
  std::optional<double> threshold;   ///< grey value of the solid/pore boundary; unset = Otsu
  std::string solid = "bright";      ///< bright | dark: which side of the threshold is solid
  bool fill_holes = true;            ///< fill pores enclosed in the solid (3-D)
  uint64_t min_speck = 27;           ///< remove solid components below this many voxels (0 = off)
  std::string fov = "auto";          ///< auto | none | cx,cy,r (pixels of the original slices)
  double h = 2.0;                    ///< h of the h-maxima markers, voxels
  int connectivity = 6;              ///< 6 or 26: solid connectivity (watershed, specks)
  std::string watershed = "ascent";  ///< ascent (raster order, fast) | flood (priority flooding)
  double merge_ratio = 0.0;          ///< merge pairs with contact/smaller surface > ratio; 0 = off
  uint64_t min_voxels = 50;          ///< drop grains with fewer voxels

  /// Throws InvalidArgument naming the option and value.
  void Validate() const;
  /// The options as JSON (for provenance).
  Json ToJson() const;
};

/// Time of one pass.
struct PassTime {
  std::string name;
  double seconds = 0;
};

/// Everything the pipeline produces.
struct SegmentResult {
  VolumeGeometry geometry;          ///< of the (cropped) volume
  std::vector<uint32_t> labels;     ///< z, y, x; 0 = background, 1..N grains
  std::vector<GrainRecord> grains;  ///< one per label, id = label
  bool binary_input = false;        ///< input was {0,1} or {0,255}: threshold skipped
  float threshold = 0;              ///< grey threshold used
  double separability = 0;          ///< Otsu's η of the grey histogram (0 when not Otsu)
  double ring_strength = 0;         ///< RMS ring image / grain–pore contrast (0 on binary input)
  double ring_rms = 0;              ///< RMS of the ring image, grey levels of the input
  bool rings_corrected = false;     ///< the ring correction was applied
  double ring_window = 0;           ///< radial median length the correction used, pixels
  /// Rings at or above kRingResidualWarning kept uncorrected because of --allow-rings.
  bool rings_allowed = false;
  std::array<double, 2> ring_centre{};  ///< rotation centre used, voxels of the cropped volume
  bool solid_is_bright = true;
  FieldOfView fov;              ///< in voxels of the cropped volume (r = 0: none)
  double solid_fraction = 0;    ///< after threshold, of the voxels inside the FOV
  uint64_t holes_filled = 0;    ///< voxels
  uint64_t specks_removed = 0;  ///< components
  /// Counts of the passes; in slab processing summed over slabs (halos counted in each slab
  /// that reads them), except `markers` = grains after stitching, before --min-voxels.
  uint64_t maxima = 0;            ///< regional maxima of the distance map
  uint64_t markers = 0;           ///< h-maxima markers = grains found by the watershed
  uint64_t merged = 0;            ///< merges of over-segmented pairs
  uint64_t dropped = 0;           ///< grains under --min-voxels
  uint64_t on_border = 0;         ///< grains touching the volume or FOV border
  uint64_t slabs = 0;             ///< slab processing: number of slabs (0 = in memory)
  uint64_t halo = 0;              ///< slab processing: halo slices
  std::vector<PassTime> timings;  ///< slab processing: summed over slabs

  /// The summary (counts, threshold, timings) as JSON.
  Json Summary() const;
};

/// Called with the filtered grey volume, its threshold and polarity, before it is freed.
using GrayCallback =
    std::function<void(const std::vector<float>& gray, float threshold, bool solid_is_bright)>;

/// Runs the pipeline on `input` (consumed, freed as soon as possible). Throws InvalidArgument
/// (exit 2) when the volume is uniform, all background or all solid, or no grain is left.
/// Solid fraction solid / valid of the thresholded voxels inside the field of view; throws
/// InvalidArgument (exit 2) naming `threshold` when nothing, or everything, is solid. Shared by
/// the in-memory and the slab paths.
double SolidFractionOrThrow(uint64_t solid, uint64_t valid, double threshold);

SegmentResult Segment(InputVolume input, const SegmentOptions& options, ProgressMode mode,
                      const GrayCallback& gray = {});

/// True if every voxel is 0 or 1, or every voxel is 0 or 255 (both values present or not).
bool IsBinary(const InputVolume& input);

/// Finds the reconstructed circle of a CT stack: the image corners hold one constant fill value
/// (over all slices) well below the typical content; the circle is fitted (Kåsa least squares) to
/// the boundary of the region connected to the image edge that stays at the fill value, then
/// shrunk by one voxel. Returns r = 0 when there is no such region.
FieldOfView DetectFieldOfView(const InputVolume& input);

}  // namespace ct2dem::imaging
