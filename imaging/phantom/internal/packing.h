#pragma once
/// @file Dense random packing of the phantom grains without overlap: inflate-and-relax with one
/// common scale factor (Lubachevsky–Stillinger-like; orientations fixed), then an exact
/// non-overlap check on dense surface samples with a safety gap that shrinks or removes any
/// offender. Lengths in voxels.

#include <cstdint>
#include <vector>

#include "core/progress.h"
#include "imaging/phantom/internal/grain.h"

namespace ct2dem::phantom::internal {

/// The region grains must stay inside (voxel coordinates of voxel centres).
struct Container {
  bool cylinder = true;
  double cx = 0, cy = 0, radius = 0;  ///< cylinder axis (parallel to z) and radius
  Vec3 lo{}, hi{};                    ///< box bounds; for the cylinder only z is used
  /// Analytic volume, voxels³.
  double Volume() const;
};

/// Tuning of the packing (lengths in voxels).
struct PackingOptions {
  double initial_fraction = 0.2;  ///< solid fraction of the random start
  double push_gap = 0.15;         ///< relaxation separates surfaces to this radial gap
  double safety_gap = 0.05;       ///< final check: every sampled radial gap must exceed it
  double contact_gap = 1.0;       ///< neighbours: grains closer than this
  int max_iterations = 3000;      ///< relaxation sweeps in all (deterministic budget)
  double push_factor = 0.8;       ///< each grain of an overlapping pair moves by this × overlap
  double contact_normal_weight = 0.5;  ///< push direction: 0 = centre line, 1 = contact normal
  int patience = 20;                   ///< sweeps without growth before the growth rate halves
  /// The scale grows while the mean overlap / mean radius is below this: a soft compression
  /// (larger values reach denser packings; the strict relaxation at the end removes every
  /// overlap). 0.15 reaches 0.47-0.48 for 60 grains in 128³, 0.06 only ~0.46.
  double allowed_overlap = 0.15;
  double fine_density = 2.0;  ///< final-check samples per voxel² of surface
};

/// What the packing reached.
struct PackingResult {
  double scale = 0;             ///< common scale applied to the unit-scale grains
  int iterations = 0;           ///< relaxation sweeps used
  int shrunk = 0;               ///< grains shrunk by the final check
  int rejected = 0;             ///< grains removed by the final check (removed from `grains`)
  double min_gap = 0;           ///< smallest radial gap between two grains, voxels
  std::vector<int> neighbours;  ///< per (remaining) grain: grains within contact_gap
};

/// Packs `grains` (unit scale, `coarse` filled) into `container`: sets centre and scale of each,
/// fills `fine`, and erases rejected grains. Deterministic for a given seed and any thread count.
/// Throws Cancelled if `progress` reports cancellation.
PackingResult PackGrains(std::vector<Grain>& grains, const Container& container,
                         const ShEvaluator& eval, uint64_t seed, const PackingOptions& options,
                         Progress* progress);

/// Largest radial penetration (voxels) of the `fine` samples of `a` into `b`, using the exact SH
/// surface of `b` near its surface; values ≤ −margin are reported only as "≤ −margin" (the
/// search stops once a sample is closer than `margin`). −inf when no sample is within reach.
double ExactPenetration(const Grain& a, const Grain& b, const ShEvaluator& eval, double margin);

}  // namespace ct2dem::phantom::internal
