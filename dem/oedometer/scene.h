#pragma once
/// @file The oedometer scene on the DEM engine (ct2dem_dem): settle an assembled sample under
/// gravity in a rigid cylinder between two platens, then compress it one-dimensionally by the top
/// platen, strain-controlled (constant speed) or stress-controlled (servo through stress levels),
/// with optional unloading; measure at every output step the platen and lateral stresses, K0,
/// void ratio, bond breakage, coordination, fragments, grading, relative breakage and the energy
/// budget. SI units.
///
/// Definitions used in the outputs:
///  - σ_top, σ_bottom: normal force of the balls on the platen / (π R²), compression positive.
///    The target stress counts as reached when min(σ_top, σ_bottom) reaches it (a platen striking
///    a lone grain reads a high stress for an instant).
///  - σ_lateral: Σ normal forces on the cylinder / (2π R h), h the platen gap; K0 = σ_lateral /
///    σ_v with σ_v = (σ_top + σ_bottom)/2.
///  - void ratio: e = (π R² h − V_s)/V_s with V_s from the SH surfaces or the balls (see
///    dem/oedometer/analysis.h); both are written, `void_ratio` is the one chosen. e_surface is
///    clamped to 0 (with a warning) once the gap holds less than the surface volume, which
///    pulverised agglomerates or soft contacts can reach at high stress.
///  - fragments: clusters of balls joined by intact bonds (union-find). The equivalent diameter of
///    a fragment is that of its ball volume divided by the solid fraction φ_g of the grain it
///    came from (ball volume / surface volume), d = (6 V_balls / (π φ_g))^(1/3), so that an
///    intact grain has its own equivalent diameter and breakage starts from zero.
///  - grading: mass-weighted, of fragment equivalent diameters; Hardin's and Einav's B_r against
///    the grading after settling.
///  - coordination: ball level Z_b = 2 × (ball–ball pairs that overlap or share an intact bond) /
///    balls; grain level Z_g = 2 × (pairs of distinct original agglomerates with at least one
///    overlapping ball pair) / agglomerates.
///  - energy budget (from the start of compression): input W = boundary work of the platens +
///    work of gravity; stored S = kinetic + contact strain + bond strain; dissipated
///    D = friction + viscous dashpots + local damping + strain energy released by broken bonds.
///    balance error = (W − ΔS − D) / max(W, ε); it closes to the accuracy of the engine's
///    incremental estimates (see the scene test for the measured figure).
///  - equilibrium (end of settling, servo levels): mean unbalanced force ratio
///    R_f = mean |F_ball| / mean contact force ≤ `equilibrium_ratio` (contacts: unbonded
///    overlapping pairs by their elastic normal force, intact bonds by |F̄n| + |F̄s|, each only
///    when it carries more than 1e-9 of the largest), and kinetic energy
///    ≤ `kinetic_ratio` × Σ m |g| r (the energy that lifts every ball by its radius), counting
///    translation only (a ball may spin about its contact normal forever: nothing resists it). The
///    contact forces are the elastic normal forces from the overlaps; F_ball is the engine's net
///    force (after local damping, within a factor 1 ± α of the undamped one).

#include <array>
#include <cstdint>
#include <filesystem>
#include <functional>
#include <string>
#include <vector>

#include "core/json.h"
#include "dem/engine.h"
#include "dem/oedometer/analysis.h"
#include "dem/oedometer/assembly.h"

namespace ct2dem::oedometer {

/// Everything a scene file sets. Defaults in brackets; units SI.
struct SceneOptions {
  dem::ContactParams contact;  ///< [contact]
  dem::BondParams bond;        ///< [bond]
  dem::EngineOptions engine;   ///< [time] and damping; gravity is set by `gravity` below
  double density = 2650;       ///< kg/m³ of the ball material [2650]
  AssemblyOptions sample;      ///< [sample]
  /// sample.container = "box": four plane side walls (the square circumscribing the cylinder)
  /// instead of the cylinder; stresses then use the square's area 4R² and perimeter 8R [false].
  bool box = false;

  // [deposition]
  /// m/s², along −z, while settling [9.81]. A larger value settles faster (the grains are
  /// rebuilt at rest for compression, where `compression.gravity` applies).
  double gravity = 9.81;
  double deposition_friction = -1;  ///< μ while settling, ball–ball and ball–floor (the side
                                    ///< walls keep wall_friction); < 0 = contact.friction [-1]
  /// Local damping while settling; < 0 = time.local_damping [-1]. Local damping opposes the
  /// force along the velocity, so α = 0.7 lets a falling ball accelerate at only 0.3 g: a lower
  /// value shortens the fall (equilibrium is still judged by the same criterion).
  double deposition_damping = -1;
  /// Settle with every agglomerate as a rigid clump first (dem/oedometer/rigid_settle.h: no
  /// bond pass, the step of a grain rather than of a ball, only contacts between grains), then
  /// hand the rest positions to the bonded engine for the final settling under the same
  /// criterion, which then takes few steps [false].
  bool rigid_settling = false;
  /// Pa; with rigid_settling, a top platen servo-controlled to this stress flattens the column's
  /// top while the clumps settle (a seating load), and stays fixed where it ended while the
  /// bonded agglomerates settle; compression starts with it lifted off. 0 = none [0].
  double seat_stress = 0;
  double equilibrium_ratio = 1e-3;     ///< mean unbalanced force ratio to stop settling [1e-3]
  double kinetic_ratio = 1e-4;         ///< kinetic energy criterion (see the file comment)
  int64_t max_settle_steps = 2000000;  ///< settling that does not reach equilibrium fails
  int64_t check_every = 500;           ///< steps between equilibrium checks [500]

  // [compression]
  enum class Control { kStrain, kServo };
  Control control = Control::kStrain;
  double target_stress = 20e6;    ///< Pa, vertical stress to reach [20 MPa]
  double strain_rate = 0;         ///< 1/s; 0 = from `inertial_number` [0]
  double inertial_number = 1e-3;  ///< I = ε̇ D50 √(ρ/σ_ref), σ_ref = target/100 [1e-3]
  /// With strain_rate = 0: the rate keeps I = `inertial_number` at the vertical stress the sample
  /// carries now (at least σ_ref), so the platen speeds up as √σ; false: at σ_ref throughout.
  /// Quasi-statics is judged at the stress that resists the platen [false].
  bool rate_follows_stress = false;
  double unload_to = 0;               ///< Pa; > 0 unloads to this stress after the target [0]
  std::vector<double> stress_levels;  ///< Pa, servo mode: levels held in turn (last = target)
  double servo_tolerance = 0.01;      ///< relative stress error for a servo level to count [0.01]
  double wall_friction = 0;           ///< μ of platens and cylinder [0: lubricated]
  double compression_gravity = 9.81;  ///< m/s² during compression; 0 = none [9.81]
  /// The platen moves this many times faster until it first carries `approach_fraction` ×
  /// target_stress, so that a loose sample does not cost steps before any contact [3].
  double approach_factor = 3;
  double approach_fraction = 1e-3;
  double max_strain = 0.95;  ///< strain at which the target counts as unreachable
  /// Strain between updates of the platen speed and checks of the target (strain control). It
  /// is a control knob, not an output one: the output settings do not change the run [5e-4].
  double control_strain = 5e-4;

  // [output]
  double output_strain = 0.005;  ///< strain between output steps (strain control)
  /// Decades of stress between output steps as well (strain control); 0 = by strain only [0].
  double output_stress_step = 0;
  std::vector<double> grading_at;  ///< Pa, stresses at which gradings are kept
  bool solid_from_surface = true;  ///< void_ratio from SH surfaces (else from balls)
  double hardin_cutoff = 0;        ///< m; 0 = HardinScaledCutoff(D50, 0.5 mm, ball size)
  double fractal_dimension = 2.6;  ///< Einav's ultimate grading
  bool plots = true;               ///< PNG plots next to the results file
  bool vtk = true;                 ///< .vtu/.pvd snapshots at the kept gradings

  /// Throws InvalidArgument naming the scene key and value.
  void Validate() const;
  Json ToJson() const;
};

/// Reads a scene TOML file. Every key has a default; an unknown key or table throws
/// InvalidArgument naming it (typos must not pass silently), as does a value of the wrong type.
SceneOptions ReadScene(const std::filesystem::path& path);
/// Same from TOML text (`origin` names the source in messages).
SceneOptions ParseScene(std::string_view text, const std::string& origin = "scene");

/// One output step.
struct OutputRow {
  int phase = 0;  ///< 0 end of settling, 1 loading, 2 unloading, 3 servo level
  int64_t step = 0;
  double time = 0, gap = 0, strain = 0;
  double stress_top = 0, stress_bottom = 0, stress_lateral = 0, k0 = 0;
  double void_ratio = 0, void_ratio_surface = 0, void_ratio_balls = 0;
  int64_t broken_tension = 0, broken_shear = 0, bonds_intact = 0;
  double coordination_ball = 0, coordination_grain = 0;
  int64_t fragments = 0;
  /// Mass fraction of the balls in single-ball fragments (broken to the resolution limit).
  double single_ball_fraction = 0;
  double breakage_hardin = 0, breakage_einav = 0;
  double unbalanced_ratio = 0;
  // Energies since the start of compression (J).
  double work_boundary = 0, work_gravity = 0, kinetic = 0, contact_strain = 0, bond_strain = 0;
  double friction = 0, viscous = 0, local_damping = 0, bond_released = 0;
  double balance_error = 0;
};

/// A grading kept at a stress, with the state of the balls then (a snapshot).
struct KeptGrading {
  double stress = 0;  ///< Pa (σ_top when it was taken)
  Grading grading;
  int64_t step = 0;
  double time = 0;                               ///< s
  std::vector<std::array<double, 3>> positions;  ///< m
  std::vector<uint32_t> fragment;                ///< fragment of each ball
  std::vector<uint8_t> bond_state;               ///< 0 intact, 1 tension, 2 shear (per bond)
};

/// Everything the scene produces.
struct OedometerResult {
  Sample sample;
  std::vector<OutputRow> rows;
  Grading initial_grading;
  std::vector<KeptGrading> gradings;
  // Final state.
  std::vector<dem::Vec3> positions;
  std::vector<double> radii;
  std::vector<uint32_t> fragment_of_ball;
  std::vector<double> fragment_volume;    ///< m³ of balls
  std::vector<double> fragment_diameter;  ///< m (see the file comment)
  int64_t settle_steps = 0;
  double time_step = 0, critical_time_step = 0, hardin_cutoff = 0, d_min = 0;
  bool failed = false;
  std::string failure;  ///< message when `failed`
  int failure_exit = 0;
  Json summary;  ///< analysis (yield, Cc, slopes) and run figures
};

/// Called after every output row (for progress); return false to cancel.
using RowCallback = std::function<bool(const OutputRow&)>;
/// Called at every settling check (deposition.check_every steps) with the step and the mean
/// unbalanced force ratio (for progress); return false to cancel.
using SettleCallback = std::function<bool(int64_t step, double unbalanced_ratio)>;

/// Assembles, settles and compresses. Never throws for a failure during the run (target
/// unreachable, unstable step, cancel): it stops, keeps the last good state, and sets `failed`,
/// `failure` and `failure_exit` (2 for bad input, 1 for a numerical failure) so that the caller
/// writes what was reached before reporting. Throws InvalidArgument for bad options or a sample
/// that cannot be assembled.
OedometerResult RunOedometerScene(const std::vector<Agglomerate>& library,
                                  const SceneOptions& options, uint64_t seed,
                                  const RowCallback& on_row = {},
                                  const SettleCallback& on_settle = {});

/// Fragments: union-find over the intact bonds of `engine`. Returns the fragment index of each
/// ball, numbered in order of their smallest ball.
std::vector<uint32_t> FindFragments(const dem::Engine& engine);

/// Analysis of a finished run (yield, Cc, log e–log σ slope, McDowell's b) as JSON; fields are
/// left out when the curve has too few post-yield points.
Json AnalyseCurve(const std::vector<OutputRow>& rows);

}  // namespace ct2dem::oedometer
