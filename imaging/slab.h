#pragma once
/// @file The imaging pipeline on volumes larger than memory: overlapping z-slabs with a halo.
///
/// Three streaming passes over the input, each reading one slab at a time through the reader's
/// crop: (1) field of view (per-column range over z), binary detection and the value range;
/// (2) unless --threshold is given, the Otsu histogram of the denoised volume (each slab read
/// with the denoise reach as margin, so that the histogram is that of the whole volume);
/// (3) segmentation: each slab is read with `halo` slices on both sides, segmented as in
/// Segment() (fill holes … merge) and relabelled; the labels of its core slices are written
/// to /labels with provisional ids. Grains cut by a slab boundary are unified by their overlap
/// in the 2·halo slices that two neighbouring slabs both segment: a pair is joined when each is
/// the other's largest overlap and the overlap holds at least half of the smaller of the two
/// (within those slices). A stitched grain longer (in z) than the halo stops the run with an
/// error naming --halo: only grains no longer than the halo are seen whole by every slab that
/// writes part of them. (A grain touching a slab's cut face is not itself an error: a grain cut
/// there may lose its own maximum and join a neighbour in that slab, but only in the halo, which
/// the neighbouring slab writes.) Finally
/// grains under --min-voxels are dropped, the rest renumbered 1..N in raster order of their
/// first voxel (as Segment() does) and /labels rewritten slab by slab.
///
/// For grains shorter than the halo (and denoise reach shorter than the halo) every grain is
/// segmented from the same voxels as in memory, so the labels match Segment() up to grains
/// whose watershed depends on voxels more than a halo away (rare; tested on phantoms).

#include <cstdint>
#include <filesystem>
#include <vector>

#include "core/h5.h"
#include "imaging/reader.h"
#include "imaging/segment.h"

namespace ct2dem::imaging {

/// How to cut the volume into slabs.
struct SlabOptions {
  uint64_t memory_limit = 0;  ///< bytes of working memory; 0 = no limit (one slab)
  uint64_t halo = 48;         ///< slices read on each side of a slab's core; > the longest grain
  uint64_t core_slices = 0;   ///< core slices per slab; 0 = as many as the memory limit allows
  /// Bytes the process holds already (code, libraries, caches: ProcessResidentBytes() before the
  /// run), subtracted from memory_limit so that the peak RSS stays under it.
  uint64_t baseline = 0;
};

/// Resident set size of this process now (bytes; 0 where /proc/self/statm is unavailable).
uint64_t ProcessResidentBytes();

/// The slab layout.
struct SlabPlan {
  uint64_t core = 0;        ///< core slices per slab (the last one may be shorter)
  uint64_t count = 0;       ///< number of slabs
  uint64_t halo = 0;        ///< halo slices on each side
  uint64_t peak_bytes = 0;  ///< estimated peak working memory
};

/// Estimated working memory of Segment() on a volume of `shape` (z, y, x) with voxels of
/// `input_bytes` bytes: the input plus 8 bytes per voxel (labels + distance map or grey).
uint64_t InMemoryBytes(const std::array<uint64_t, 3>& shape, uint64_t input_bytes);

/// Chooses the slab layout for a volume of `shape` under `options`. Throws InvalidArgument
/// naming --memory-limit and --halo when even a one-slice core does not fit.
SlabPlan PlanSlabs(const std::array<uint64_t, 3>& shape, uint64_t input_bytes,
                   const SlabOptions& options);

/// Runs the pipeline slab by slab on the input of `read`, writing /labels, /grains (and /gray
/// when `keep_gray`) into `file`. Returns the result without the label volume (labels empty);
/// `files` receives the input files read (for provenance). Throws as Segment() does, and
/// InvalidArgument when a grain is longer than the halo (before anything is renumbered).
SegmentResult SegmentInSlabs(const ReadOptions& read, const SegmentOptions& options,
                             const SlabOptions& slabs, h5::Group& file, bool keep_gray,
                             ProgressMode mode, std::vector<std::filesystem::path>* files);

}  // namespace ct2dem::imaging
