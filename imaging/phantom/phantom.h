#pragma once
/// @file The synthetic µCT phantom: densely packed star-shaped grains with exact ground truth,
/// rendered as a µCT scan would show them (partial volume, blur, cupping, rings, noise).
///
/// Grains. Each grain is an ellipsoid (semi-axes a ≥ b ≥ c with b/a and c/b drawn around
/// --elongation and --flatness) times (1 + ε P(θ,φ)), P a random real SH series of degrees
/// 2..--perturbation-degree with unit RMS over the sphere, ε = --roughness. That radial function
/// is projected on real SH of degree PhantomOptions::truth_degree (Gauss–Legendre quadrature) and
/// the truth grain is DEFINED as that band-limited SH surface r(θ,φ) in the grain frame, so its
/// coefficients are exact by construction; volume and area come from sh::MeasureSurface, the
/// volume centroid from quadrature of ∫ r⁴/4 û dΩ. Orientations are uniform random rotations.
///
/// Sizes. Equivalent diameters are lognormal (median --d50, sigma --size-spread). The packing
/// (inflate-and-relax, Lubachevsky–Stillinger-like) scales every grain by ONE common factor until
/// the packing jams, so the count --grains and the container fix the final size; the grading's
/// shape is kept and the final median (d50 × scale) is reported (Phantom::final_d50). With
/// --grains 0 the count is derived from --d50 so that the final median is close to --d50.
///
/// Container. "cylinder": axis along z through the volume centre, radius min(nx, ny)/2 − 1.5
/// voxels (the field of view is the inscribed circle min(nx, ny)/2), flat ends 1 voxel inside the
/// first and last slice. "box": 1 voxel inside every face. Grains never cross the container.
///
/// Rendering. Grey = pore + (solid − pore) · f, f the solid fraction of the voxel (1 inside, 0
/// outside, supersampled k³ for voxels near a surface); then Gaussian blur (PSF), cupping
/// (multiplies solid attenuation by 1 − c (1 − ρ²/R²), ρ the distance from the axis), concentric
/// rings around the axis, Gaussian noise, quantisation. Outside the cylinder's field of view every
/// voxel is the nominal pore grey WITHOUT noise (as a reconstruction mask would leave it).
///
/// Determinism. Every random number comes from std::mt19937_64 streams derived from --seed with
/// our own uniform → normal transforms (Box–Muller), never std::*_distribution, so the output is
/// the same on every platform and for any thread count.

#include <cstdint>
#include <filesystem>
#include <string>
#include <vector>

#include "core/cli.h"
#include "core/json.h"
#include "core/labels_schema.h"
#include "core/progress.h"
#include "core/truth_schema.h"

namespace ct2dem::phantom {

/// Options of the phantom; lengths in voxels unless stated.
struct PhantomOptions {
  int size = 256;                      ///< voxels along x and y (and z unless size_z > 0)
  int size_z = 0;                      ///< voxels along z (0 = size)
  int grains = 200;                    ///< number of grains requested (0 = derived from d50)
  double voxel_size = 1e-5;            ///< m
  std::string container = "cylinder";  ///< "cylinder" (axis z, field of view circle) or "box"
  double d50 = 20;                     ///< median equivalent diameter of the drawn grading, voxels
  double size_spread = 0.15;           ///< lognormal sigma of the diameter
  double elongation = 0.8;             ///< mean b/a of the base ellipsoid (1 = none)
  double flatness = 0.8;               ///< mean c/b
  double roughness = 0.04;             ///< relative amplitude (RMS) of the random SH perturbation
  int perturbation_degree = 10;        ///< max degree of the perturbation (≤ 10)
  /// Packing must reach it or GeneratePhantom throws InvalidArgument. Walls limit small
  /// containers: 60 grains in 128³ reach ~0.46-0.48, 200 in 256³ ~0.52, but 14 grains in 64³
  /// only ~0.41, so small test phantoms should set 0.
  double min_solid_fraction = 0.45;
  int supersampling = 4;      ///< per axis, for partial-volume grey values of boundary voxels
  double blur = 1.0;          ///< Gaussian PSF sigma, voxels (0 = none)
  double snr = 10;            ///< (solid grey - pore grey) / noise sigma; <= 0 = no noise
  int bits = 8;               ///< 8 or 16
  double ring_artifacts = 0;  ///< ring amplitude relative to contrast (0 = none)
  double cupping = 0;         ///< beam-hardening cupping amplitude relative to contrast
  uint64_t seed = 1;          ///< seed of every random stream
  int truth_degree = 20;      ///< SH degree L of the truth surfaces (8..40)

  /// Throws InvalidArgument naming the option (--size) and its value.
  void Validate() const;
  /// Every option that affects the output, as JSON (for provenance).
  Json ToJson() const;
};

/// A generated phantom. Lengths in the grain table and truth are metres (world frame: voxel
/// (i, j, k) has its centre at (i, j, k) · voxel_size, origin 0).
struct Phantom {
  VolumeGeometry geometry;                 ///< core/labels_schema.h
  std::vector<uint16_t> grey;              ///< [z][y][x] rendered values (0..255 or 0..65535)
  std::vector<uint32_t> labels;            ///< [z][y][x] true labels (voxel-centre rule), 0 = pore
  std::vector<GrainRecord> grain_table;    ///< as labels.h5's /grains, from the true labels
  std::vector<TruthGrain> grains;          ///< core/truth_schema.h: exact SH coefficients etc.
  double solid_fraction = 0;               ///< analytic grain volume / container volume
  uint16_t pore_grey = 0, solid_grey = 0;  ///< nominal grey levels before blur/noise

  // Diagnostics of the packing (also in the summary and truth.h5 root attributes).
  int truth_degree = 0;                ///< L of the truth SH
  double container_volume = 0;         ///< m³, analytic
  double scale = 1;                    ///< common factor the packing applied to the grading
  double final_d50 = 0;                ///< m, median truth equivalent diameter
  std::vector<int> neighbours;         ///< per grain: grains within a 1-voxel gap
  double mean_neighbours = 0;          ///< mean of `neighbours`
  double fraction_two_neighbours = 0;  ///< fraction of grains with ≥ 2 neighbours
  double min_gap = 0;                  ///< voxels: smallest radial gap between any two grains
  int grains_shrunk = 0;               ///< shrunk by the final exact non-overlap check
  int grains_rejected = 0;             ///< removed by it
  std::vector<double> fit_error;       ///< m, per grain: max |SH truth − analytic| sampled
};

/// Generates the phantom. Throws InvalidArgument for bad options or a --min-solid-fraction the
/// packing cannot reach, Cancelled when `progress` reports cancellation.
Phantom GeneratePhantom(const PhantomOptions& options, Progress* progress = nullptr);

/// Writes dir/slices/slice_0000.tif ... (one 8/16-bit TIFF per z) and dir/truth.h5 (schema
/// ct2dem/truth, core/truth_schema.h + labels + grain table + provenance); with_hdf5_grey also
/// stores the grey volume as /slices in truth.h5. Creates `dir` if needed; a failed write leaves
/// neither slices/ nor truth.h5 (they are written under temporary names and renamed). Throws
/// IoError.
void WritePhantom(const Phantom& phantom, const PhantomOptions& options,
                  const std::filesystem::path& dir, bool with_hdf5_grey,
                  const CommonOptions& common);

/// The command `ct2dem-phantom -o DIR [--size ...] ...` (in cli.cc). Returns the exit code;
/// throws ct2dem errors (RunMain maps them).
int RunPhantom(int argc, char** argv);

}  // namespace ct2dem::phantom
