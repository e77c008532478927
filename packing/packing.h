#pragma once
/// @file Packing stage: fills each closed grain surface with elementary balls (a lattice or a
/// dense random packing), bonds neighbours with parallel bonds (Potyondy & Cundall 2004), keeps
/// one connected cluster, optionally removes random balls as flaws (McDowell & Harireche 2002),
/// and measures the agglomerate (solid fraction, coordination, envelope volume error, Hausdorff
/// and RMS distance to the surface, bond fabric, largest overlap).
///
/// Definitions used for the metrics (all computed by packing/envelope.cc on a voxel grid of
/// spacing h = r_mean / 3, coarsened to stay below 2.5 M voxels):
///  - envelope: the union of the balls closed by a probe ball of radius r_mean (the region a
///    rolling probe of radius r_mean coming from outside cannot reach, i.e. a morphological
///    closing). The probe cannot pass the throats of a bonded packing, so internal pores belong
///    to the envelope, while the dimples between outer balls of size ≥ r_mean are partly kept.
///    Its volume is a binary voxel count (unbiased: ball centres sit at random sub-voxel
///    positions; the noise of one ball cap, ~3 % of a ball at h = r/3, averages out: < 0.7 % for
///    300 balls, tests/packing Envelope.*).
///  - interior solid fraction: ball-covered fraction of the envelope voxels deeper than 2 r_max
///    below the envelope surface (depth from a distance transform on a 2h grid, so to ±√3 h ≈
///    ±0.6 r_mean; against the full-resolution depth the fraction moves by < 0.003, tests/packing
///    Envelope.FastMatchesReferenceOnSphereAndEllipsoid); if that region holds less than 200
///    mean ball volumes (ratio ≲ 9 for a sphere), the union-of-balls volume over the envelope
///    volume instead.
///  - Hausdorff / RMS distance: between envelope boundary voxel centres (up to 2500 of them) and
///    the grain surface (exact distance to the mesh), and between mesh samples (vertices and
///    face centroids, up to 2500) and the nearest envelope boundary voxel centre (exact search);
///    both directions pooled; resolution ± h.

#include <cstdint>
#include <string>
#include <vector>

#include "core/agglomerates_schema.h"
#include "core/json.h"
#include "core/shapes_schema.h"

namespace ct2dem {

namespace packing {

/// How balls are placed. The lattices are mono-sized on purpose: HCP and FCC are the regular
/// reference fabrics (solid fraction π/√18 = 0.7405, coordination 12, known anisotropy). Radii
/// drawn from a distribution on lattice sites either overlap (r above half the site spacing) or
/// leave gaps, and relaxing the overlaps destroys the lattice, which is then a random packing
/// started from a lattice (what kRandom does better). So a size distribution given with a
/// lattice (lognormal radii, r_min ≠ r_max, or on the command line an explicit
/// --radius-ratio ≠ 1) is refused with InvalidArgument, never silently ignored.
enum class Method { kRandom, kHcp, kFcc };
/// Distribution of ball radii for the random method.
enum class SizeDistribution { kUniform, kLognormal };
/// What happens to balls that are not bonded to the main cluster.
enum class LoosePolicy { kRemove, kBond };

/// Options of the packing stage (command line names in brackets).
struct PackingOptions {
  Method method = Method::kRandom;  ///< [--method random|hcp|fcc]
  /// [--ratio] grain equivalent diameter / mean ball diameter; used when ball_radius and
  /// r_min/r_max are 0.
  double ratio = 10;
  double ball_radius = 0;  ///< [--ball-radius] m, mean ball radius; 0 = from ratio
  double r_min = 0;        ///< [--r-min] m, explicit smallest radius (with r_max); 0 = derived
  double r_max = 0;        ///< [--r-max] m, explicit largest radius
  SizeDistribution size_distribution = SizeDistribution::kUniform;  ///< [--size-distribution]
  /// [--radius-ratio] r_max / r_min of the random method, in [1, 3]; not used by the
  /// mono-sized lattices (see Method).
  double radius_ratio = 1.5;
  /// [--solid-fraction] minimum interior solid fraction of the random method (≤ 0.66, random
  /// close packing); a grain whose packing stays below it is an error.
  double solid_fraction = 0.60;
  double overlap_tolerance = 0.01;  ///< [--overlap-tolerance] largest overlap / smaller radius
  double gap_tolerance = 0.05;      ///< [--gap-tolerance] bond when gap ≤ this × smaller radius
  double bond_radius_multiplier = 1.0;  ///< [--bond-radius-multiplier] λ in (0, 1]
  /// [--protrusion] a ball may stick out of the surface by this fraction of its radius, [0, 1).
  double protrusion = 0;
  LoosePolicy loose = LoosePolicy::kRemove;  ///< [--loose remove|bond]
  double flaws = 0;              ///< [--flaws] fraction of balls removed at random, [0, 0.5]
  bool control_spheres = false;  ///< [--control-spheres] also pack a sphere of equal volume

  /// Throws InvalidArgument naming the option and value when an option is out of range.
  void Validate() const;
  /// Every option that affects the output, for provenance.
  Json ToJson() const;
};

/// One surface to fill: a closed mesh in the grain frame plus the record fields copied to the
/// agglomerate.
struct GrainInput {
  uint32_t id = 0;
  std::string name;   ///< for messages: "grain 17" or the mesh file name
  TriangleMesh mesh;  ///< m, grain frame, outward orientation
  std::array<double, 3> centroid{};
  std::array<double, 9> rotation{1, 0, 0, 0, 1, 0, 0, 0, 1};
  double volume = 0;               ///< m³; 0 = take the mesh volume
  double equivalent_diameter = 0;  ///< m; 0 = from the volume
};

/// Counters of one agglomerate beyond the schema columns.
struct PackStats {
  int64_t loose_removed = 0;  ///< balls removed because they were not in the main cluster
  int64_t flaws_removed = 0;
  int64_t loose_bonded = 0;     ///< clusters joined to the main one by an extra bond
  int64_t outside_removed = 0;  ///< balls dropped by the final exact inside check
  int iterations = 0;           ///< relaxation sweeps (random method)
};

/// Fills `grain` and measures the result. The mean ball radius comes from the options and
/// grain.equivalent_diameter (or `mean_radius` when > 0, used for control spheres so that they
/// get the same ball size). Deterministic in `seed`. With `control`, packs a sphere of the
/// grain's volume instead and marks the agglomerate as its control.
/// Throws InvalidArgument ("packing: grain 17: ...") for a bad mesh, a grain smaller than one
/// ball, or a solid fraction that cannot be reached.
Agglomerate PackGrain(const GrainInput& grain, const PackingOptions& options, uint64_t seed,
                      bool control = false, PackStats* stats = nullptr);

/// A subdivided icosahedron of radius `radius` (vertices on the sphere), outward oriented;
/// level 0 has 20 faces, each level ×4.
TriangleMesh Icosphere(double radius, int level);

/// Seed of one agglomerate's generator from the run seed, the grain id and whether it is a
/// control, so that results do not depend on the thread count or the grain selection.
uint64_t GrainSeed(uint64_t run_seed, uint32_t grain_id, bool control);

}  // namespace packing

/// The ct2dem-packing command (see --help). Returns the exit code; throws ct2dem errors.
int RunPacking(int argc, char** argv);

}  // namespace ct2dem
