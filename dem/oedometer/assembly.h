#pragma once
/// @file Geometry of an oedometer sample: pick N agglomerates from an agglomerates.h5 library,
/// rotate each uniformly at random, optionally scale them to a target grading, and place them
/// without overlap in a cylinder by random sequential placement of their bounding spheres, or by
/// a sequential geometric drop of the grains themselves (Placement). No DEM engine is needed;
/// the scene settles the result under gravity afterwards.
///
/// Frame: the cylinder axis is the z axis through the origin, the floor is z = 0, and the sample
/// occupies 0 ≤ z ≤ height. SI units.

#include <array>
#include <cstdint>
#include <filesystem>
#include <random>
#include <string>
#include <vector>

#include "core/agglomerates_schema.h"
#include "core/json.h"

namespace ct2dem::oedometer {

/// Key of a uniform-grid cell (cell indices within ±2²⁰ each, 21 bits per axis), for the
/// placement grid, which grows one grain at a time (the settling's and the scene's neighbour
/// searches over a fixed set of balls use BallGrid, dem/oedometer/grid.h).
inline uint64_t GridCellKey(int64_t a, int64_t b, int64_t c) {
  constexpr int64_t kOff = 1 << 20;
  return (static_cast<uint64_t>(a + kOff) << 42) | (static_cast<uint64_t>(b + kOff) << 21) |
         static_cast<uint64_t>(c + kOff);
}

/// How agglomerates are chosen from the library.
enum class Pick {
  kAll,     ///< every agglomerate once (of the chosen kind: real-shape or control)
  kList,    ///< the grain ids in `grains`, in order, repeats allowed
  kRandom,  ///< `count` picks with replacement, uniform over the library (seeded)
};

/// How the picked agglomerates are put into the cylinder before settling.
enum class Placement {
  /// Random sequential placement of the grains' bounding spheres in a column sized for
  /// `initial_fraction`: no two bounding spheres overlap. Loose (bounding-sphere fraction ≤ ~0.35,
  /// a solid fraction of ~0.1–0.2), so settling starts with a long fall.
  kRsa,
  /// Sequential geometric drop of the grains themselves (their balls, in their random rotation):
  /// each grain in turn, in random order, is tried at `drop_candidates` random horizontal
  /// positions; at each it is lowered vertically until its first ball meets the floor or a ball
  /// already placed (a gap of `clearance` × the smaller radius is kept), and the lowest of the
  /// candidates is kept. No rolling, so each grain rests on one point and settling only has to
  /// let it tip over into a stable position: a column close to its settled height (solid
  /// fraction ~0.35–0.45), and far fewer settling steps than kRsa.
  kDrop,
};

/// Parses "rsa|drop"; throws InvalidArgument naming sample.placement.
Placement ParsePlacement(const std::string& text);

/// Parses "all|list|random"; throws InvalidArgument naming `key`.
Pick ParsePick(const std::string& text, const std::string& key = "sample.pick");

/// Options of the sample assembly. Every length in m.
struct AssemblyOptions {
  Pick pick = Pick::kAll;
  std::vector<uint32_t> grains;  ///< grain ids (shapes.h5 ids) for Pick::kList
  int count = 0;                 ///< number of picks for Pick::kRandom (> 0)
  /// Use the spherical control agglomerates (`control_of` ≠ 0) of the picked grains instead of
  /// the real-shape ones: the same grains, volumes and balls per grain, for shape comparisons.
  bool controls = false;
  bool rotate = true;  ///< uniform random rotation of each agglomerate
  /// Target median size D50 (m, mass-weighted, of the grains' equivalent diameters); 0 = keep
  /// the sizes of the library.
  double target_d50 = 0;
  /// Target uniformity coefficient Cu = D60/D10 (> 1); 0 = keep the spread (only D50 is
  /// matched, by one common scale factor). With Cu, each grain's size is mapped by its
  /// mass-weighted quantile onto a log-normal grading of that D50 and Cu.
  double target_cu = 0;
  /// Cylinder diameter (m); 0 = `diameter_ratio` × the largest grain (equivalent diameter).
  double cylinder_diameter = 0;
  /// The scene warns when the cylinder diameter is below this multiple of the largest grain
  /// (wall effects on the void ratio and K0 grow quickly below 5).
  double diameter_ratio = 5;
  Placement placement = Placement::kRsa;
  /// Random horizontal positions tried per grain by Placement::kDrop (the lowest is kept; > 0).
  int drop_candidates = 32;
  /// Placement::kRsa: bounding-sphere volume fraction the first column height is sized for; the
  /// column grows when a grain cannot be placed (0 < f < 0.6).
  double initial_fraction = 0.2;
  int max_attempts = 2000;  ///< kRsa: random trials per grain before the column grows (> 0)
  double growth = 0.1;      ///< kRsa: relative growth of the column height when it must grow
  /// Clearance between bounding spheres (kRsa) or between balls of different grains (kDrop), as
  /// a fraction of the smaller radius (≥ 0).
  double clearance = 0.01;

  /// Throws InvalidArgument naming the scene key (`sample.<name>`) and the value.
  void Validate() const;
  Json ToJson() const;
};

/// One agglomerate of the sample.
struct PlacedGrain {
  uint32_t source_id = 0;     ///< `/grains/id` in the library
  uint32_t source_index = 0;  ///< index into the library vector
  bool control = false;       ///< a spherical control agglomerate
  double scale = 1;           ///< length scale applied to the library agglomerate
  std::array<double, 9> rotation{1, 0, 0, 0, 1, 0, 0, 0, 1};  ///< world_from_grain, row-major
  std::array<double, 3> origin{};         ///< m, world position of the grain frame origin
  std::array<double, 3> sphere_center{};  ///< m, bounding sphere centre (world)
  double sphere_radius = 0;               ///< m
  uint32_t ball_begin = 0, ball_end = 0;  ///< balls [begin, end) of Sample::radii
  uint32_t bond_begin = 0, bond_end = 0;  ///< bonds [begin, end) of Sample::bonds
  double surface_volume = 0;              ///< m³, SH-surface volume × scale³
  double ball_volume = 0;                 ///< m³, Σ (4/3)π r³ of its balls
  double equivalent_diameter = 0;         ///< m, of the grain (surface), scaled
};

/// An assembled sample (before settling).
struct Sample {
  double cylinder_radius = 0;  ///< m
  double height = 0;           ///< m, column height the bounding spheres were placed in
  std::vector<PlacedGrain> grains;
  std::vector<std::array<double, 3>> positions;  ///< m, world
  std::vector<double> radii;                     ///< m
  std::vector<uint32_t> ball_grain;              ///< index into `grains` of each ball
  std::vector<std::array<uint32_t, 2>> bonds;    ///< global ball indices, i < j
  std::vector<double> bond_radii;                ///< m (0 = λ·min r, decided by the engine)
  std::vector<std::string> warnings;             ///< also logged

  /// Σ surface volumes (m³): the solid volume of the "surface" void ratio.
  double SurfaceVolume() const;
  /// Σ ball volumes (m³): the solid volume of the "balls" void ratio.
  double BallVolume() const;
  /// Largest grain equivalent diameter (m).
  double MaxGrainDiameter() const;
};

/// Reads every agglomerate of an agglomerates.h5 file. Throws IoError/SchemaError from core,
/// and InvalidArgument ("oedometer: <file> holds no agglomerates") for an empty library.
std::vector<Agglomerate> ReadLibrary(const std::filesystem::path& path);

/// A uniformly distributed random rotation (Shoemake 1992, from a uniform unit quaternion),
/// row-major 3×3.
std::array<double, 9> RandomRotation(std::mt19937_64& rng);

/// A double uniform in (0, 1) from 53 random bits (portable, unlike the std distributions).
double Uniform01(std::mt19937_64& rng);

/// Builds the sample: picks, rotates, scales and places the agglomerates (deterministic for a
/// given seed). Throws InvalidArgument with a clear message for an empty library, an unknown
/// grain id, a pick with no control agglomerate when `controls` is set, or a cylinder narrower
/// than the largest bounding sphere. A cylinder narrower than `diameter_ratio` × the largest
/// grain only warns (Sample::warnings and the log).
Sample AssembleSample(const std::vector<Agglomerate>& library, const AssemblyOptions& options,
                      uint64_t seed);

}  // namespace ct2dem::oedometer
