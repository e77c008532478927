#pragma once
/// @file The bonded-particle DEM engine: spheres, linear or Hertz–Mindlin contacts with
/// friction, Potyondy–Cundall parallel bonds, plane and cylinder walls (with velocity or a stress
/// servo), gravity, local and viscous damping, velocity-Verlet integration, cell + Verlet
/// neighbour lists with a skin. Equations and sign conventions: dem/contact.h.
///
/// Layout (for speed, and for MPI domain decomposition later):
///   - Ball state is structure-of-arrays (positions, velocities, ω, forces, torques, radius,
///     mass, inertia, stable id). Balls [0, num_owned) are integrated; the arrays may hold ghost
///     copies after them (none yet): force passes read ghosts, integration skips them.
///   - Bonds and contact history are keyed by stable ball ids, so a rebuild (or a future
///     re-ordering or migration of balls) keeps the shear springs and bond forces.
///   - The balls are split into slabs, contiguous ranges of indices (a power of two of them,
///     from the ball count only: never from the thread count), and the Verlet list is ordered
///     by rows (one ball i each) in index order. A pair belongs to the slab of its ball i. One
///     thread owns a slab in the pair pass and adds the pair forces straight into its own
///     balls' accumulators; only the pairs whose ball j lies in another slab (the slab
///     surfaces when indices are spatially local: 9 % of the pairs in the 10k agglomerate)
///     write an output slot, which one gather pass per ball adds afterwards. Per ball the order
///     of additions is fixed (walls; its slab's pairs in list order; other slabs' pairs in list
///     order; bonds outside the list): no atomics, no per-thread buffers, and the result is
///     bit-identical for ANY thread count. Energies are reduced over fixed blocks
///     (or slabs), also thread-count independent.
///   - Only the passes a scene needs run: no bonds → no bond pass, no walls → no wall pass, no
///     gravity → no gravity term, energy accounting only when asked.
///
/// Typical use (see dem/crush.cc, and the oedometer):
///   Engine e(contact, bond, options);
///   for (...) e.AddBall(x, r, density);
///   e.AddBond(i, j, bond_radius);
///   size_t top = e.AddPlane({...});
///   e.Initialize(seed);              // masses, strengths, time step, neighbour lists
///   while (...) { e.Run(100); e.plane_force(top); ... }

#include <array>
#include <cstdint>
#include <string>
#include <string_view>
#include <vector>

#include "core/json.h"
#include "dem/contact.h"
#include "dem/vec3.h"

namespace ct2dem::dem {

/// Parameters of the ball–ball contact law (and, with the wall's friction, ball–wall).
struct ContactParams {
  ContactModel model = ContactModel::kLinear;
  /// Pa. Linear: effective modulus E* of the deformability method (k_n = E* π r̄²/L).
  /// Hertz–Mindlin: Young's modulus E of the ball material.
  double modulus = 1e9;
  double stiffness_ratio = 1.0;  ///< κ* = k_n/k_s, linear model (> 0)
  double poisson = 0.25;         ///< ν, Hertz–Mindlin (−1 < ν < 0.5)
  double friction = 0.5;         ///< μ ball–ball (≥ 0)
  double restitution = 1.0;      ///< e of the normal and shear dashpots, (0, 1]; 1 = no dashpot
  /// Throws InvalidArgument naming `prefix`.key and the value.
  void Validate(std::string_view prefix = "contact") const;
  Json ToJson() const;
};

/// A strength drawn per bond.
struct Strength {
  enum class Kind { kConstant, kNormal, kWeibull };
  Kind kind = Kind::kConstant;
  double mean = 1e7;   ///< Pa. Constant value, normal mean, or Weibull scale σ₀
  double sd = 0;       ///< Pa, normal only (draws ≤ 0 are redrawn)
  double modulus = 0;  ///< Weibull modulus m (> 0), Weibull only
  void Validate(std::string_view prefix) const;
  Json ToJson() const;
};

/// Parallel-bond parameters (Potyondy & Cundall 2004).
struct BondParams {
  double modulus = 1e9;          ///< Pa, bond modulus Ē; k̄_n = Ē/(r_i + r_j)
  double stiffness_ratio = 1.0;  ///< κ̄ = k̄_n/k̄_s (> 0)
  double radius_multiplier = 1;  ///< λ, used when AddBond gets radius 0
  Strength tensile{};            ///< σ̄_c
  Strength shear{};              ///< τ̄_c
  bool unbreakable = false;      ///< never fail (no failure test)
  void Validate(std::string_view prefix = "bond") const;
  Json ToJson() const;
};

/// Stress servo of a plane wall: v = clamp(gain·(σ − σ_target), ±max_speed) along −normal
/// (towards the balls when the measured compressive stress is below the target).
struct WallServo {
  bool enabled = false;
  double target_stress = 0;  ///< Pa, compressive positive
  double area = 0;           ///< m², area the wall force is divided by
  double gain = 0;           ///< m/(s·Pa)
  double max_speed = 0;      ///< m/s
};

/// An infinite plane wall. Balls live on the side `normal` points to.
struct PlaneWall {
  Vec3 point;            ///< m, a point on the plane (moves with `velocity`)
  Vec3 normal{0, 0, 1};  ///< unit normal into the ball side (normalised by AddPlane)
  Vec3 velocity;         ///< m/s; ignored when the servo is enabled
  double friction = -1;  ///< μ ball–wall; < 0 = the ball–ball friction
  WallServo servo;
  /// Multiplier of the contact modulus for contacts with this wall (> 0; 1 = the ball–ball
  /// modulus): a stiffer (or softer) wall. Enters the critical step.
  double stiffness_factor = 1;
};

/// A fixed cylinder wall; balls live inside it.
struct CylinderWall {
  Vec3 point;          ///< m, a point on the axis
  Vec3 axis{0, 0, 1};  ///< axis direction (normalised by AddCylinder)
  double radius = 0;   ///< m
  double friction = -1;
  double stiffness_factor = 1;  ///< as PlaneWall::stiffness_factor
};

/// Engine options.
struct EngineOptions {
  double time_step = 0;              ///< s; 0 = safety_factor × critical step
  double safety_factor = 0.25;       ///< of the critical step, (0, 1]
  bool allow_supercritical = false;  ///< accept a time_step above the critical step
  double local_damping = 0.7;        ///< α_l, [0, 1)
  double density_scale = 1;    ///< inertial mass multiplier (≥ 1; gravity uses the real mass)
  double skin = 0.1;           ///< Verlet skin as a fraction of the largest radius (> 0)
  int check_interval = 1000;   ///< steps between NaN / blow-up checks (> 0)
  double blowup_factor = 100;  ///< kinetic energy above this × energy put in = blow-up
  double hertz_reference_overlap =
      0.01;                   ///< δ/R* at which Hertz stiffness enters the critical step
  Vec3 gravity;               ///< m/s²
  bool track_energy = false;  ///< accumulate friction/damping/bond energies every step
  /// Accept balls overlapping walls at set-up (restarting from a state made elsewhere). Off: a
  /// wall starting inside a ball is an InvalidArgument.
  bool allow_wall_overlap = false;
  void Validate() const;
  Json ToJson() const;
};

/// State of one bond, as reported (Bonds()).
enum class BondStatus : uint8_t { kIntact = 0, kBrokenTension = 1, kBrokenShear = 2 };

/// Cumulative energies (J). strain/kinetic are current values; the others accumulate.
struct Energy {
  double kinetic = 0;         ///< ½ m v² + ½ I ω² (inertial mass)
  double contact_strain = 0;  ///< elastic energy in contacts
  double bond_strain = 0;     ///< elastic energy in intact bonds
  double boundary_work = 0;   ///< work done by walls on the balls (trapezoid of force × move)
  double gravity_work = 0;    ///< work done by gravity (accumulated every step: Σ m g·Δx)
  double friction = 0;        ///< dissipated by sliding (track_energy; derivation: PairPass)
  double viscous = 0;         ///< dissipated by dashpots (track_energy)
  double local_damping = 0;   ///< dissipated by local damping (track_energy; full-step v, ω)
  double bond_released = 0;   ///< strain energy of bonds at the step they broke
};

/// Wall-clock seconds (CPU seconds of the process when the environment variable
/// CT2DEM_DEM_TIMINGS is "cpu": for measuring on a shared machine) spent in Engine::Run, per pass
/// (as LAMMPS's "MPI task timing breakdown"), accumulated with one steady_clock read at each pass
/// boundary of a step (never per pair or per ball; the cost is a few clock reads per step and
/// nothing here changes a result).
///   pair      ball–ball contacts and the bonds updated with them, plus the bonds outside the
///             Verlet list (PairPass + BondPass)
///   walls     ball–plane and ball–cylinder contacts (WallPass)
///   integrate the first half-kick and drift, then the gather of cross-slab and bond outputs,
///             gravity, local damping and the second half-kick (GatherIntegrate)
///   neighbor  Verlet-list rebuilds (BuildNeighbors, with their wall lists)
///   check     NaN / blow-up checks every check_interval steps (energy, last-good copy)
///   other     total minus the above (servo walls, loop overhead)
/// Every field is ≥ 0 and the six sum to `total` (other is the remainder, floored at 0).
struct Timings {
  double pair = 0, walls = 0, integrate = 0, neighbor = 0, check = 0, other = 0;
  double total = 0;   ///< s, wall clock inside Run
  int64_t steps = 0;  ///< steps timed
  /// Seconds of the named pass ("pair", "walls", "integrate", "neighbor", "check", "other").
  /// Throws InvalidArgument for another name.
  double seconds(std::string_view pass) const;
  /// A text table, one line per pass: name, seconds, % of total; then total, steps and
  /// µs per step. Fractions are of `total` (0 when nothing was timed).
  std::string Table() const;
  Json ToJson() const;  ///< {"pair": s, ..., "total": s, "steps": n}
};

/// The engine. Not copyable (large); movable.
class Engine {
 public:
  Engine(const ContactParams& contact, const BondParams& bond, const EngineOptions& options);

  /// Adds a ball (m, m, kg/m³); returns its index (= its stable id while nothing is reordered).
  /// Throws InvalidArgument for radius or density ≤ 0.
  uint32_t AddBall(const Vec3& position, double radius, double density);
  /// Adds a parallel bond between balls i and j (indices); radius 0 = λ·min(r_i, r_j).
  void AddBond(uint32_t i, uint32_t j, double radius = 0);
  /// Adds a plane wall; returns its index.
  size_t AddPlane(const PlaneWall& wall);
  /// Adds a cylinder wall; returns its index.
  size_t AddCylinder(const CylinderWall& wall);
  /// Sets μ ball–ball (≥ 0) after construction, before or after Initialize; it applies from
  /// the next step (shear springs above the new Coulomb limit slide back to it then). Walls
  /// whose own friction is < 0 follow it. Throws InvalidArgument for μ < 0 or NaN.
  void SetFriction(double ball_ball);
  /// Sets μ ball–wall of every plane and cylinder wall (≥ 0), or < 0 to make the walls follow
  /// the ball–ball μ again. Applies from the next step. Throws InvalidArgument for NaN.
  void SetWallFriction(double ball_wall);
  /// Marks a ball as driven: its velocity and ω are not changed by forces (tests, boundary
  /// balls). Call before or after Initialize.
  void SetDriven(uint32_t i, bool driven);

  /// Validates the set-up, draws bond strengths (seeded), computes masses, the critical step
  /// and the time step, builds the neighbour lists. Throws InvalidArgument when a requested
  /// step exceeds the critical step (naming both) unless allowed, or when a wall starts inside
  /// a ball (naming wall and ball).
  void Initialize(uint64_t seed);

  /// Advances `steps` steps. Every check_interval steps it checks for NaN and energy blow-up
  /// and keeps a copy of the last good state; on failure it restores that state (positions,
  /// velocities, ω, forces, torques, wall forces, bond forces and states, break counts,
  /// energies, the pair and wall lists with their contact history; the lists are rebuilt at the
  /// next step) and throws NumericalError naming step, ball (or bond, wall) and quantity.
  void Run(int64_t steps);

  // --- state ---
  size_t num_balls() const { return x_.size(); }
  size_t num_owned() const { return num_owned_; }
  const std::vector<Vec3>& positions() const { return x_; }
  const std::vector<Vec3>& velocities() const { return v_; }
  const std::vector<Vec3>& angular_velocities() const { return w_; }
  /// Velocities to set (after Initialize); the energy given this way counts as energy put in
  /// for the blow-up check.
  std::vector<Vec3>& mutable_velocities() {
    rebaseline_ = true;
    return v_;
  }
  std::vector<Vec3>& mutable_angular_velocities() {
    rebaseline_ = true;
    return w_;
  }
  /// Total force (N) and torque (N·m) on each ball at the last step (after damping).
  const std::vector<Vec3>& forces() const { return f_; }
  const std::vector<Vec3>& torques() const { return t_; }
  const std::vector<double>& radii() const { return r_; }
  const std::vector<double>& masses() const { return m_; }  ///< real (unscaled) mass, kg
  const std::vector<uint32_t>& ids() const { return id_; }

  size_t num_bonds() const { return bi_.size(); }
  /// Ball indices of bond b.
  std::array<uint32_t, 2> bond_balls(size_t b) const { return {bi_[b], bj_[b]}; }
  BondStatus bond_status(size_t b) const { return static_cast<BondStatus>(bstate_[BondSlot(b)]); }
  int64_t bond_break_step(size_t b) const { return bbreak_[BondSlot(b)]; }
  /// Bond force state: normal force (N, tension > 0), shear force (N, on ball j), twisting
  /// moment (N·m), bending moment (N·m, on ball j).
  double bond_normal_force(size_t b) const { return BondField(kFn)[BondSlot(b)]; }
  Vec3 bond_shear_force(size_t b) const { return BondVec(kFsX, BondSlot(b)); }
  double bond_twist_moment(size_t b) const { return BondField(kMt)[BondSlot(b)]; }
  Vec3 bond_bending_moment(size_t b) const { return BondVec(kMbX, BondSlot(b)); }
  /// Bond geometry: radius R̄ (m), area Ā, Ī, J̄; strengths σ̄_c, τ̄_c (Pa).
  double bond_radius(size_t b) const { return brad_[b]; }
  double bond_tensile_strength(size_t b) const { return BondField(kSigmaC)[BondSlot(b)]; }
  double bond_shear_strength(size_t b) const { return BondField(kTauC)[BondSlot(b)]; }
  /// Stresses σ_max and τ_max of bond b now (Pa), as in the failure criterion.
  std::array<double, 2> BondStresses(size_t b) const;
  int64_t broken_tension() const { return broken_tension_; }
  int64_t broken_shear() const { return broken_shear_; }
  int64_t first_break_step() const { return first_break_step_; }

  size_t num_planes() const { return planes_.size(); }
  PlaneWall& plane(size_t k) { return planes_[k]; }
  const PlaneWall& plane(size_t k) const { return planes_[k]; }
  /// Force the balls exert on plane k at the last step (N).
  Vec3 plane_force(size_t k) const { return plane_force_[k]; }
  size_t num_cylinders() const { return cylinders_.size(); }
  /// Force the balls exert on cylinder k at the last step (N), and the sum of its magnitudes
  /// of normal forces (N), for lateral stress.
  Vec3 cylinder_force(size_t k) const { return cyl_force_[k]; }
  double cylinder_normal_force_sum(size_t k) const { return cyl_normal_sum_[k]; }

  /// Number of ball–ball contacts with overlap > 0 at the last step.
  int64_t CountContacts() const;
  /// Current energies (kinetic and strain evaluated now; kinetic excludes driven balls).
  Energy ComputeEnergy() const;

  double time_step() const { return dt_; }
  double critical_time_step() const { return dt_crit_; }
  double time() const { return time_; }
  int64_t step() const { return step_; }
  int64_t rebuilds() const { return rebuilds_; }
  /// Pairs in the Verlet list, and those of them whose balls lie in different slabs (gathered).
  size_t num_pairs() const { return pj_.size(); }
  size_t num_cross_pairs() const { return cross_out_.size(); }
  size_t num_slabs() const { return slab_row_.empty() ? 0 : slab_row_.size() - 1; }
  const EngineOptions& options() const { return options_; }
  const ContactParams& contact() const { return contact_; }
  const BondParams& bond_params() const { return bond_; }
  /// The pair-pass kernel in use: "avx512" (linear model, when the CPU has AVX-512 F/DQ/VL/BW),
  /// "avx2" (linear model with bonds, when the CPU has AVX2 but not AVX-512) or "scalar"
  /// (otherwise, or when the environment variable CT2DEM_DEM_SIMD is "0" at construction;
  /// "avx2" there caps the choice at the AVX2 pass, for comparing the two). Results, energies
  /// included, are bit-identical either way.
  std::string_view kernel() const;
  /// Time spent in Run since construction or the last ResetTimings(), per pass (Timings).
  const Timings& timings() const { return timings_; }
  void ResetTimings() { timings_ = {}; }
  /// Recomputes the critical step from the current contacts and bonds (s).
  double ComputeCriticalTimeStep() const;

 private:
  struct Snapshot;
  void BuildNeighbors();
  void BuildBondGather();
  // One step. fuse_next: the next step follows in this Run with no check in between, so this
  // step's integration also does the next step's half kick and drift (GatherIntegrate).
  void Step(bool fuse_next);
  // The first half kick and the drift of a step (when the step before did not do them), with
  // the gravity work and the largest squared displacement since the last rebuild.
  double Drift();
  void WallPass();
  template <ContactModel kModel, bool kEnergy>
  void PairPass();
  // The linear model's pair pass over slab `sl` in AVX2, four pairs per instruction; the same
  // IEEE operations per pair in the same order as PairPass (results, and with kEnergy the
  // friction and dashpot work in block_sums_[2 sl], [2 sl + 1], are bit-identical). Called
  // only when the CPU has AVX2 (checked once) and the scene has bonds (kBonds = true; the false
  // variant is kept correct but not used). Returns bonds broken.
  template <bool kBonds, bool kEnergy>
  int64_t PairSlabAvx2(size_t sl, double dt, double mu, bool breakable);
  // The same on eight consecutive pairs per instruction in AVX-512 (dem/pair_avx512.cc), with
  // or without bonds (kBonds = false: the contact-only pass) and energy accounting.
  template <bool kBonds, bool kEnergy>
  int64_t PairSlabAvx512(size_t sl, double dt, double mu, bool breakable);
  template <bool kEnergy>
  void BondPass();
  void FinishBreaks();
  // Gathers the cross-slab and bond outputs, adds gravity and local damping, stores f_ and
  // t_ (unless drift) and does the second half kick. drift: then also the next step's first
  // half kick and drift (the same operations in the same order as Drift, on the same values:
  // bit-identical), its gravity work into gravity_sums_ (added at the next step) and its
  // largest displacement into drift_max_d2_; f_ and t_ are then not stored (nothing reads them
  // before the next non-fused step, which stores them: forces() at the end of a Run, Check,
  // SaveGood).
  template <bool kEnergy>
  void GatherIntegrate(bool drift);
  // The cross-slab slots and outer bonds of ball i added to f and t (dem/engine.cc).
  template <typename V>
  void AddOuterOutputs(size_t i, bool bonds, V& f, V& t) const;
  // GatherIntegrate<false> over the balls [b, e) of one block, eight at a time in AVX-512 with
  // a scalar tail (dem/engine.cc; CPU with AVX-512 only), bit-identical to IntegrateBlock:
  // the same IEEE operations per ball in the same order. The block's gravity work is added to
  // wsum ball by ball in index order, and max_d2 raised to its squared displacements.
  void IntegrateBlockAvx512(size_t b, size_t e, bool drift, double& wsum, double& max_d2);
  template <bool kEnergy, bool kDrift>
  void IntegrateBlock(size_t b, size_t e, double& e_damp, double& wsum, double& max_d2);
  void Check();
  void SaveGood();
  void RestoreGood();
  double WallContactStiffness(double r, double m, double& ks, double factor = 1) const;
  double BondEnergy(size_t s) const;  // s: a slot

  ContactParams contact_;
  BondParams bond_;
  EngineOptions options_;
  bool initialized_ = false;
  bool rebaseline_ = false;
  // The widest SIMD pair pass the CPU has and the environment allows: 0 scalar, 1 AVX2,
  // 2 AVX-512 (see kernel()).
  int simd_ = 0;
  enum class PairKernel { kScalar, kAvx2, kAvx512 };
  PairKernel ChoosePairKernel() const;

  // A force or torque accumulator: a Vec3 padded to 32 bytes (w unused), so that the AVX-512
  // pair pass adds a pair's output with one 256-bit load, add and store per ball (a masked
  // 3-double store does not forward to the next load of the same ball: measured, session 8).
  // Used as a Vec3 everywhere else (+=, -=, copies to and from Vec3). Not derived from Vec3
  // on purpose: a Vec3A* must not convert to a Vec3* silently (such a view steps 24 bytes over
  // 32-byte records and gave wrong results without a compiler message, session 8).
  struct alignas(32) Vec3A {
    double x = 0, y = 0, z = 0, w = 0;
    Vec3A() = default;
    Vec3A(const Vec3& v) : x(v.x), y(v.y), z(v.z) {}  // NOLINT(google-explicit-constructor)
    operator Vec3() const { return {x, y, z}; }       // NOLINT(google-explicit-constructor)
    // Vec3's operators, component by component in the same order (the same bits).
    Vec3A& operator+=(const Vec3& o) {
      x += o.x;
      y += o.y;
      z += o.z;
      return *this;
    }
    Vec3A& operator-=(const Vec3& o) {
      x -= o.x;
      y -= o.y;
      z -= o.z;
      return *this;
    }
  };
  static_assert(sizeof(Vec3A) == 32);

  // Ball state (SoA).
  std::vector<Vec3> x_, v_, w_, f_, t_, x_build_;
  std::vector<Vec3A> acc_f_, acc_t_;  // force and torque sums of the step (N, N m)
  std::vector<double> r_, m_, inv_m_, inv_i_, density_;
  std::vector<uint32_t> id_;
  std::vector<uint8_t> driven_;
  size_t num_owned_ = 0;

  // Output of one interaction: force on ball j, torques on i and j.
  struct Out {
    Vec3 f, ti, tj;
  };
  // Output of a cross-slab pair for its ball j: force and torque on j.
  struct OutJ {
    Vec3 f, t;
  };
  // Per-pair constants of the contact law, set at each rebuild from radii and masses. Linear:
  // k_n, k_s, c_n, c_s. Hertz–Mindlin: R*, m*, α√(m* K_h), unused.
  struct PairConst {
    double a, b, c, d;
  };
  // Verlet pair list (i < j by index) with contact history, ordered by rows (one ball i each,
  // in order_), then j.
  std::vector<uint32_t> pi_, pj_;
  std::vector<uint64_t> pkey_;  // (min id << 32) | max id
  std::vector<Vec3> pshear_;    // shear force history (on j)
  std::vector<double> pfn_;     // elastic normal force at the last step (N), 0 = no contact
  std::vector<PairConst> pc_;
  std::vector<uint32_t> order_;       // balls in row order (index order today)
  std::vector<uint32_t> row_;         // pairs of row q: [row_[q], row_[q + 1])
  std::vector<uint32_t> row_of_;      // per ball: its row q
  std::vector<uint32_t> slab_row_;    // rows of slab s: [slab_row_[s], slab_row_[s + 1])
  std::vector<uint32_t> slab_cross_;  // first cross-slab output slot of slab s
  std::vector<uint16_t> slab_of_;     // per ball
  std::vector<OutJ> cross_out_;       // one slot per cross-slab pair, in list order
  std::vector<uint32_t> gather_off_, gather_idx_;  // per ball j: its cross-slab slots
  std::vector<uint32_t> gather_ball_;              // per gather entry k: its ball j
  // Buffers of BuildNeighbors kept between rebuilds (the previous list's rows and shear
  // history, the cell sort, per-block candidate lists): no allocation in a rebuild once the
  // sizes have settled.
  struct NeighborScratch {
    std::vector<uint32_t> old_row, old_row_of, old_pj;
    std::vector<Vec3> old_shear;
    std::vector<PairConst> old_pc;
    std::vector<uint32_t> cell_of, start, by_cell;
    std::vector<double> xs, ys, zs;  // positions in cell order, by component
    std::vector<double> rc;
    std::vector<std::vector<uint32_t>> found;
  } scratch_;

  // Bonds. bi_, bj_, brad_ are in the order of AddBond (the public bond index b). Everything
  // else per bond is in *slot* order: the bonds sorted by (i, j), stable (Initialize), which is
  // the order in which the Verlet list (rows of ball i in index order, then j) meets them, so
  // that the bonded pairs of eight consecutive list pairs have (usually) eight consecutive
  // slots and the SIMD pair passes read and write their fields with plain vector loads and
  // stores. bslot_[b] is b's slot, bpub_[s] the bond in slot s; the accessors take b.
  // Loops over all bonds that add something up (energies, stiffness, break counts) run in b
  // order, as before the slots existed (the same sums, the same bits).
  std::vector<uint32_t> bi_, bj_;
  std::vector<double> brad_;
  std::vector<uint32_t> bslot_, bpub_;
  size_t BondSlot(size_t b) const { return bslot_.empty() ? b : bslot_[b]; }
  // A bond's constants and force state, as the scalar code uses them (UpdateBond).
  struct BondConst {
    double kn_a, ks_a, kn_i, ks_j;        // k̄n Ā, k̄s Ā, k̄n Ī, k̄s J̄
    double inv_area, r_over_i, r_over_j;  // 1/Ā, R̄/Ī, R̄/J̄
    double sigma_c, tau_c;                // strengths (Pa)
  };
  struct BondForce {
    double fn = 0, mt = 0;  // tension-positive normal force, twisting moment
    Vec3 fs, mb;            // shear force and bending moment on ball j
  };
  // Stored as structure of arrays: field k of slot s at bsoa_[k * bstride_ + s], the fields in
  // the order of BondConst then BondForce. bstride_ ≥ bonds + 8, so an eight-lane load from
  // any slot stays inside its field's array (the padding holds zeros, never a bond's value).
  enum BondFieldId : int {
    kKnA,
    kKsA,
    kKnI,
    kKsJ,
    kInvArea,
    kROverI,
    kROverJ,
    kSigmaC,
    kTauC,  // constants
    kFn,
    kMt,
    kFsX,
    kFsY,
    kFsZ,
    kMbX,
    kMbY,
    kMbZ,  // force state
    kBondFields
  };
  static constexpr int kBondConstFields = kFn, kBondStateFields = kBondFields - kFn;
  std::vector<double> bsoa_;
  size_t bstride_ = 0;
  const double* BondField(int k) const { return bsoa_.data() + k * bstride_; }
  double* BondField(int k) { return bsoa_.data() + k * bstride_; }
  Vec3 BondVec(int k, size_t s) const {
    return {BondField(k)[s], BondField(k + 1)[s], BondField(k + 2)[s]};
  }
  BondConst LoadBondConst(size_t s) const;
  BondForce LoadBondForce(size_t s) const;
  void StoreBondForce(size_t s, const BondForce& st);
  std::vector<Out> bout_;
  std::vector<uint8_t> bstate_;
  std::vector<int64_t> bbreak_;
  std::vector<uint32_t> bgather_off_, bgather_idx_;  // over orphan_ only (slots)
  static constexpr uint32_t kNoBond = 0xffffffffu;
  // Per pair: the slot of its intact bond (updated in the pair pass), or kNoBond (no bond, or
  // broken: the pass that breaks it clears the link; BuildBondGather).
  std::vector<uint32_t> pbond_;
  std::vector<uint8_t> pcross_;   // per pair: 1 when its ball j lies in another slab (+ 8 padding)
  std::vector<uint32_t> orphan_;  // slots of the bonds whose balls are not in the pair list
  static int UpdateBond(const BondConst& c, BondForce& st, const Vec3& n, double vn, const Vec3& vs,
                        const Vec3& dth, double dt, bool breakable);
  int64_t broken_tension_ = 0, broken_shear_ = 0, first_break_step_ = -1;

  // Walls.
  std::vector<PlaneWall> planes_;
  std::vector<CylinderWall> cylinders_;
  std::vector<Vec3> plane_force_, cyl_force_, plane_build_;
  std::vector<double> cyl_normal_sum_;
  struct WallList {
    std::vector<uint32_t> ball;
    std::vector<Vec3> shear;
    std::vector<Vec3> force;  // on the ball
    std::vector<double> fn;   // normal force on the ball (N), with damping
    std::vector<double> fe;   // elastic normal force (N)
    std::vector<double> ks;   // shear stiffness at the last step (N/m)
    // Linear model: k_n, k_s, c_n, c_s of each listed ball against this wall (they depend on
    // its radius and mass and the wall's stiffness factor only), computed by the wall pass
    // with the expressions it used per step, when the list was rebuilt (cleared) or the
    // factor changed.
    std::vector<std::array<double, 4>> linear;
    double linear_factor = 0;
  };
  std::vector<WallList> plane_lists_, cyl_lists_;
  // The linear model's contacts of plane wall `wall` with the entries [b, e) of its list
  // (friction mu, step dt), eight entries per instruction in AVX-512 (dem/wall_avx512.cc; CPU
  // with AVX-512 only, no energy accounting), bit-identical to WallPass's scalar loop: the
  // same IEEE operations per entry in the same order, the same stores, one addition per
  // touching entry into its ball's sums. list.linear must be current (WallPass sets it).
  void PlaneWallBlockAvx512(WallList& list, size_t b, size_t e, const PlaneWall& wall, double mu,
                            double dt);

  // Time.
  double dt_ = 0, dt_crit_ = 0, time_ = 0;
  int64_t step_ = 0, rebuilds_ = 0;
  double skin_ = 0;
  double hertz_alpha_ = 0, linear_beta_ = 0;

  // Energy accumulators.
  Energy acc_energy_;
  double energy_in_ = 0;  // initial energy, for the blow-up test
  std::vector<double> block_sums_;
  std::vector<double>
      gravity_sums_;  // per-block gravity work of one step (kept: no allocation per step)

  Timings timings_;

  // Last good state.
  struct Good {
    int64_t step = -1;
    double time = 0;
    std::vector<Vec3> x, v, w;
    std::vector<PlaneWall> planes;
    Energy energy;
    std::vector<Vec3> f, t, plane_force, cyl_force;
    std::vector<double> cyl_normal_sum;
    std::vector<double> bs;  // the force-state fields of bsoa_
    std::vector<uint8_t> bstate;
    std::vector<int64_t> bbreak;
    int64_t broken_tension = 0, broken_shear = 0, first_break_step = -1;
    std::vector<uint32_t> pi, pj, row, row_of;
    std::vector<Vec3> pshear;
    std::vector<double> pfn;
    std::vector<WallList> plane_lists, cyl_lists;
  } good_;
  bool rebuild_pending_ = false;  // after RestoreGood: rebuild the lists at the next step
  // The last step's GatherIntegrate did this step's half kick and drift (Step(fuse_next)).
  bool drifted_ = false;
  double drift_max_d2_ = 0;
  std::vector<double> block_max_;  // per-block largest squared displacement (fused drift)
};

}  // namespace ct2dem::dem
