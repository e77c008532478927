#pragma once
/// @file Settling of an assembled oedometer sample with every agglomerate as a rigid clump.
///
/// Why: settling the bonded agglomerates under gravity costs the bonded engine's time step
/// (√(m/Σk) of one ball held by its bonds) and its full bond pass for every step of a fall and
/// collapse that takes ~10⁵ steps (bench/dem/oedometer_RESULTS.md). Bonds do not break while a
/// column settles under its own weight (the weight stresses are ~1 % of the bond strengths), so
/// the grains may as well be rigid while they settle: the clump's critical step is that of a
/// whole grain's mass on its few inter-grain contacts (several times the ball's), there is no
/// bond pass, and only the contacts between different grains are computed. The bonded engine
/// then takes over at the clumps' rest positions (bonds unstressed, grain geometry unchanged)
/// for a short final settling with its own criterion. This is what PFC users do with clumps
/// replaced by bonded clusters after deposition.
///
/// Model (SI units), each grain k a rigid body of its balls:
///   - mass M_k = Σ ρ (4/3)π r³, centre of mass X_k, inertia tensor about X_k from the balls
///     (point masses plus (2/5) m r² each); inertial mass and inertia multiplied by the density
///     scale S (gravity acts on the real mass, as in the engine).
///   - contacts between balls of different grains only; linear law as the engine's
///     (dem/contact.h): k_n = E*·π·min(r_i, r_j)²/(r_i + r_j), k_s = k_n/κ*, incremental shear
///     force on the tangent plane capped by Coulomb μ·F_n. Balls against the floor and the
///     cylinder (or the box) with k_n = E*·π·r (L = r for a wall). The cylinder (box) and the
///     seating platen are frictionless, so no weight hangs on them (the floor carries it all);
///     the floor has Coulomb friction `floor_friction` (shear spring k_s = k_n/κ* per ball):
///     without it a grain that lands alone on the floor slides on for ever (no net force, so
///     local damping cannot stop it). The wall friction of compression applies afterwards.
///   - PFC local damping α on each component of a grain's force and torque.
///   - semi-implicit Euler (velocity first, then position; the same order as the engine's
///     velocity Verlet for a velocity-independent force), orientation by a unit quaternion.
///     The gyroscopic term ω × Iω is left out: it vanishes as the grains come to rest, which is
///     all this phase needs.
///   - time step: safety × the smallest of √(M_k/ΣK_k) and √(I_min,k/(ΣK_k ρ_k²)) over grains,
///     with ΣK_k the normal stiffness of every ball pair and wall within the time-step skin
///     (`skin`) of grain k (an upper bound of its contacts until a ball has moved half that
///     skin; ρ_k the largest distance of its balls from X_k). Recomputed then. The pair list
///     has a wider skin (`skin` + `list_skin`) and is rebuilt less often; it never changes the
///     result.
///   - optional seating platen (seat_stress > 0): a frictionless plane above the column, moved by
///     a proportional servo towards the seating stress (PFC style: speed = G·(σ_seat − σ) with
///     G = 0.5·A/(k_c·Δt), k_c the stiffness of the balls touching it, and the speed capped by
///     seat_inertial_number). It flattens the column's rough top while the grains
///     are cheap to move, instead of at the start of compression.
///   - stops when the mean unbalanced force ratio over grains, mean |F_k + M_k g| / mean contact
///     force (over ball–ball and ball–wall contacts, as PFC's), is ≤ `equilibrium_ratio` and the
///     translational kinetic energy is ≤ `kinetic_ratio` × (Σ m g r over the balls + σ_seat·A·r̄,
///     the seating load's work over a mean radius) (the bonded settling's two criteria,
///     dem/oedometer/scene.h), and the seating platen holds its stress within seat_tolerance,
///     checked every `check_every` steps.

#include <array>
#include <cstdint>
#include <functional>
#include <vector>

#include "dem/oedometer/assembly.h"

namespace ct2dem::oedometer {

struct RigidSettleOptions {
  double modulus = 1e9;         ///< Pa, linear E* of the contact law
  double stiffness_ratio = 1;   ///< k_n/k_s
  double friction = 0.1;        ///< ball–ball μ between grains
  double floor_friction = 0.1;  ///< ball–floor μ (≥ 0; the side walls and platen have none)
  double density = 2650;        ///< kg/m³
  double density_scale = 1;     ///< inertial mass multiplier (≥ 1)
  double gravity = 9.81;        ///< m/s², along −z, on the real mass
  double local_damping = 0.7;   ///< α in [0, 1)
  double safety_factor = 0.5;   ///< of the critical step (0, 1]
  /// Skin of the time step, as a fraction of the mean ball radius: the step is recomputed from
  /// the pairs and walls within it whenever a ball has moved half of it.
  double skin = 0.2;
  /// Extra skin of the pair list (fraction of the mean radius) beyond `skin`: the list is rebuilt
  /// when a ball has moved half of it. It changes only the run time, never the result (the pairs
  /// beyond the reach carry no force; the time step uses only those within `skin`).
  double list_skin = 1.0;
  /// Pa; > 0: a top platen, servo-controlled to this vertical stress, flattens the column while
  /// it settles (the seating load of an oedometer test, e.g. ASTM D2435's few kPa); 0 = none.
  double seat_stress = 0;
  /// Inertial number that limits the seating platen's speed, I = v/H · D50 · √(S ρ / σ_seat).
  double seat_inertial_number = 0.05;
  double seat_tolerance = 0.05;  ///< relative error of the seating stress that counts as held
  double equilibrium_ratio = 1e-3;
  double kinetic_ratio = 1e-4;
  int64_t max_steps = 2000000;
  int check_every = 500;
};

struct RigidSettleResult {
  std::vector<std::array<double, 3>> positions;  ///< m, ball centres at rest
  int64_t steps = 0;
  int64_t rebuilds = 0;         ///< Verlet list rebuilds (the first one included)
  double unbalanced_ratio = 0;  ///< at the last check
  double time_step = 0;         ///< s, the smallest used
  double platen_z = 0;          ///< m, seating platen height at the end (seat_stress > 0)
  double platen_stress = 0;     ///< Pa, its stress at the end
  bool settled = false;         ///< false: max_steps reached first
};

/// The state at a check: step, unbalanced force ratio, kinetic energy over its criterion's
/// scale, seating platen stress (Pa; 0 without a platen).
struct RigidCheck {
  int64_t step = 0;
  double unbalanced_ratio = 0, kinetic = 0, platen_stress = 0;
};
/// Called at every check; false cancels (the result is returned as it is, settled = false).
using RigidCheckCallback = std::function<bool(const RigidCheck&)>;

/// Settles `sample` (balls grouped by Sample::grains) with rigid grains on the floor z = 0
/// inside the cylinder of radius sample.cylinder_radius (or the square box around it). Throws
/// InvalidArgument for bad options and NumericalError when a force or position turns non-finite.
RigidSettleResult SettleRigid(const Sample& sample, bool box, const RigidSettleOptions& options,
                              const RigidCheckCallback& on_check = {});

}  // namespace ct2dem::oedometer
