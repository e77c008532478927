// Physics validation of the DEM engine against analytic results and conservation laws.
#include "dem/engine.h"

#include <fmt/format.h>
#include <gtest/gtest.h>
#include <omp.h>

#include <algorithm>
#include <cmath>
#include <map>
#include <memory>
#include <random>
#include <string>

#include "core/error.h"

namespace ct2dem::dem {
namespace {

constexpr double kR = 1e-3;       // m
constexpr double kRho = 2650;     // kg/m³
constexpr double kLinearE = 1e8;  // Pa, effective modulus of the linear model
constexpr double kHertzE = 7e10;  // Pa, Young's modulus (quartz-like) for Hertz
constexpr double kNu = 0.25;

ContactParams Contact(ContactModel model, double restitution = 1.0, double friction = 0.5) {
  ContactParams c;
  c.model = model;
  c.modulus = model == ContactModel::kLinear ? kLinearE : kHertzE;
  c.poisson = kNu;
  c.restitution = restitution;
  c.friction = friction;
  return c;
}

EngineOptions Quiet(double safety = 0.02) {
  EngineOptions o;
  o.local_damping = 0;
  o.safety_factor = safety;
  return o;
}

double MassOf(double r) { return kRho * 4.0 / 3.0 * M_PI * r * r * r; }

std::string ModelName(const ::testing::TestParamInfo<ContactModel>& info) {
  return info.param == ContactModel::kLinear ? "Linear" : "HertzMindlin";
}

// Head-on collision of two equal balls; returns the measured restitution, peak force and
// contact duration.
struct Collision {
  double restitution = 0, peak_force = 0, duration = 0;
};
Collision Collide(ContactModel model, double e, double speed) {
  Engine engine(Contact(model, e), BondParams{}, Quiet(0.01));
  engine.AddBall({0, 0, 0}, kR, kRho);
  engine.AddBall({2 * kR + 1e-6, 0, 0}, kR, kRho);
  engine.Initialize(1);
  engine.mutable_velocities()[0] = {speed / 2, 0, 0};
  engine.mutable_velocities()[1] = {-speed / 2, 0, 0};
  Collision c;
  bool touched = false;
  int64_t contact_steps = 0;
  for (int s = 0; s < 2000000; ++s) {
    engine.Run(1);
    const double gap = engine.positions()[1].x - engine.positions()[0].x - 2 * kR;
    if (gap < 0) {
      touched = true;
      ++contact_steps;
      c.peak_force = std::max(c.peak_force, std::abs(engine.forces()[1].x));
    } else if (touched) {
      break;
    }
  }
  c.duration = static_cast<double>(contact_steps) * engine.time_step();
  c.restitution = (engine.velocities()[1].x - engine.velocities()[0].x) / speed;
  return c;
}

class ContactModelTest : public ::testing::TestWithParam<ContactModel> {};

TEST_P(ContactModelTest, NormalRestitutionMatchesInput) {
  for (double e : {0.3, 0.5, 0.8, 0.95}) {
    const Collision c = Collide(GetParam(), e, 0.2);
    // The dashpot law reproduces e exactly in continuous time (linear: closed form; Hertz: α
    // inverted from the dimensionless ODE). The remaining error is the O(ω·Δt) of sampling the
    // contact at ≥ 300 steps (Δt = 0.01 × critical), well under 1e-3.
    EXPECT_NEAR(c.restitution, e, 1e-3) << "e = " << e;
  }
}

TEST_P(ContactModelTest, PeakForceAndDurationMatchAnalytic) {
  const double v = 0.2;  // m/s approach speed
  const Collision c = Collide(GetParam(), 1.0, v);
  const double mstar = MassOf(kR) / 2;
  double f_peak, t_c;
  if (GetParam() == ContactModel::kLinear) {
    // Undamped linear spring: F_max = v √(m* k), t_c = π √(m*/k).
    const double kn = kLinearE * M_PI * kR * kR / (2 * kR);
    f_peak = v * std::sqrt(mstar * kn);
    t_c = M_PI * std::sqrt(mstar / kn);
  } else {
    // Hertz (Johnson 1985 §11.4): K = (4/3) E* √R*, δ_max = (5 m* v²/(4K))^{2/5},
    // F_max = K δ_max^{3/2}, t_c = 2.9432 δ_max/v (2∫₀¹ dx/√(1−x^{5/2}) = 2.94325).
    const double e_star = kHertzE / (2 * (1 - kNu * kNu));
    const double k = 4.0 / 3.0 * e_star * std::sqrt(kR / 2);
    const double dmax = std::pow(5 * mstar * v * v / (4 * k), 0.4);
    f_peak = k * std::pow(dmax, 1.5);
    t_c = 2.94325 * dmax / v;
  }
  // 1 %: the peak is sampled at discrete steps (≥ 300 per contact, error ~ (π/300)²/2 ≈ 5e-5)
  // and the duration is counted in whole steps (± 1/300).
  EXPECT_NEAR(c.peak_force / f_peak, 1.0, 0.01);
  EXPECT_NEAR(c.duration / t_c, 1.0, 0.01);
}

TEST_P(ContactModelTest, EnergyConservedWithoutDamping) {
  // Six balls rattling frictionless in a box of six walls: every contact is elastic and
  // undamped, so kinetic + strain energy is conserved up to the integrator's error.
  Engine engine(Contact(GetParam(), 1.0, 0.0), BondParams{}, Quiet(0.02));
  const double box = 8 * kR;
  const Vec3 normals[6] = {{1, 0, 0}, {-1, 0, 0}, {0, 1, 0}, {0, -1, 0}, {0, 0, 1}, {0, 0, -1}};
  for (const Vec3& n : normals) {
    PlaneWall w;
    w.normal = n;
    w.point = {n.x < 0 ? box : 0, n.y < 0 ? box : 0, n.z < 0 ? box : 0};
    engine.AddPlane(w);
  }
  std::mt19937_64 rng(3);
  std::uniform_real_distribution<double> u(-1, 1);
  const Vec3 start[6] = {{2, 2, 2}, {5, 2, 2}, {2, 5, 2}, {5, 5, 5}, {2, 5, 5}, {5, 2, 5}};
  for (const Vec3& s : start) engine.AddBall(s * kR, kR, kRho);
  engine.Initialize(1);
  for (auto& v : engine.mutable_velocities()) v = Vec3{u(rng), u(rng), u(rng)} * 0.5;
  auto total = [&] {
    const Energy e = engine.ComputeEnergy();
    return e.kinetic + e.contact_strain;
  };
  const double e0 = total();
  double worst = 0;
  for (int chunk = 0; chunk < 100; ++chunk) {
    engine.Run(1000);
    worst = std::max(worst, std::abs(total() - e0) / e0);
  }
  EXPECT_EQ(engine.step(), 100000);
  // 1e-4: velocity Verlet is symplectic, so the energy error does not grow; what remains is the
  // O((ω Δt)²) error of each contact entry/exit sampled at Δt = 0.02 × critical.
  EXPECT_LE(worst, 1e-4);
}

INSTANTIATE_TEST_SUITE_P(Models, ContactModelTest,
                         ::testing::Values(ContactModel::kLinear, ContactModel::kHertzMindlin),
                         ModelName);

// --- parallel bonds ---

BondParams Bond(double strength = 1e12) {
  BondParams b;
  b.modulus = 1e9;
  b.stiffness_ratio = 2.0;
  b.tensile.mean = strength;
  b.shear.mean = strength;
  return b;
}

// Two touching balls along z with a bond; both driven (kinematics imposed), so the forces on
// them are the bond's reaction to the imposed relative motion.
struct BondedPair {
  Engine engine;
  explicit BondedPair(ContactModel model, const BondParams& bond = Bond())
      : engine(Contact(model), bond, Quiet(0.1)) {
    engine.AddBall({0, 0, 0}, kR, kRho);
    engine.AddBall({0, 0, 2 * kR}, kR, kRho);
    engine.AddBond(0, 1);
    engine.SetDriven(0, true);
    engine.SetDriven(1, true);
    engine.Initialize(1);
  }
  double kn() const { return 1e9 / (2 * kR); }  // k̄n = Ē/L, L = 2r
  double ks() const { return kn() / 2.0; }
  double area() const { return M_PI * kR * kR; }
  double inertia() const { return M_PI * std::pow(kR, 4) / 4; }
};

class BondTest : public ::testing::TestWithParam<ContactModel> {};

// Beam theory for the bond as a beam of length L = r_i + r_j, modulus E = k̄n L, shear modulus
// G = k̄s L: axial k = EA/L, shear k = GA/L, bending k = EI/L, twisting k = GJ/L.
// The imposed motion is 1e-4 of the radius, so geometric non-linearity (rotation of the
// contact plane) is ~1e-8: the 1 % tolerance covers only the rounding of the step count.
TEST_P(BondTest, AxialStiffnessMatchesBeamTheory) {
  BondedPair pair(GetParam());
  const double v = 1e-3;
  pair.engine.mutable_velocities()[1] = {0, 0, v};
  pair.engine.Run(100);
  const double u = pair.engine.positions()[1].z - 2 * kR;
  const double k = -pair.engine.forces()[1].z / u;
  EXPECT_NEAR(k / (pair.kn() * pair.area()), 1.0, 0.01);
  EXPECT_NEAR(pair.engine.forces()[0].z, -pair.engine.forces()[1].z, 1e-12);
}

TEST_P(BondTest, ShearStiffnessMatchesBeamTheory) {
  BondedPair pair(GetParam());
  pair.engine.mutable_velocities()[1] = {1e-3, 0, 0};
  pair.engine.Run(100);
  const double u = pair.engine.positions()[1].x;
  const double k = -pair.engine.forces()[1].x / u;
  EXPECT_NEAR(k / (pair.ks() * pair.area()), 1.0, 0.01);
}

TEST_P(BondTest, BendingStiffnessMatchesBeamTheory) {
  BondedPair pair(GetParam());
  // Opposite rotations about x: pure bending, no shear at the contact point.
  const double w = 1e-2;
  pair.engine.mutable_angular_velocities()[0] = {-w, 0, 0};
  pair.engine.mutable_angular_velocities()[1] = {w, 0, 0};
  pair.engine.Run(100);
  const double phi = 2 * w * pair.engine.time();
  const double k = -pair.engine.torques()[1].x / phi;
  EXPECT_NEAR(k / (pair.kn() * pair.inertia()), 1.0, 0.01);
  EXPECT_NEAR(pair.engine.forces()[1].x, 0.0, 1e-9 * pair.kn() * pair.area() * kR);
}

TEST_P(BondTest, TwistingStiffnessMatchesBeamTheory) {
  BondedPair pair(GetParam());
  const double w = 1e-2;
  pair.engine.mutable_angular_velocities()[0] = {0, 0, -w};
  pair.engine.mutable_angular_velocities()[1] = {0, 0, w};
  pair.engine.Run(100);
  const double phi = 2 * w * pair.engine.time();
  const double k = -pair.engine.torques()[1].z / phi;
  EXPECT_NEAR(k / (pair.ks() * 2 * pair.inertia()), 1.0, 0.01);
}

TEST_P(BondTest, BreaksInTensionAtTheCriterionStress) {
  const double sigma_c = 2e6;
  BondParams bp = Bond(1e12);
  bp.tensile.mean = sigma_c;
  BondedPair pair(GetParam(), bp);
  const double v = 1e-2;
  pair.engine.mutable_velocities()[1] = {0, 0, v};
  const double increment = pair.kn() * v * pair.engine.time_step();  // Δσ per step
  double last_sigma = 0;
  int guard = 0;
  while (pair.engine.bond_status(0) == BondStatus::kIntact && ++guard < 1000000) {
    last_sigma = pair.engine.BondStresses(0)[0];
    pair.engine.Run(1);
  }
  ASSERT_EQ(pair.engine.bond_status(0), BondStatus::kBrokenTension);
  EXPECT_EQ(pair.engine.broken_tension(), 1);
  // Broken at the first step whose stress reaches σ̄c: the stress one step before is below σ̄c
  // by at most one increment (plus rounding).
  EXPECT_LT(last_sigma, sigma_c);
  EXPECT_GE(last_sigma + increment * (1 + 1e-9), sigma_c);
  EXPECT_EQ(pair.engine.forces()[1].z, 0.0);  // a broken bond in tension carries nothing
}

TEST_P(BondTest, BreaksInShearAtTheCriterionStress) {
  const double tau_c = 1e6;
  BondParams bp = Bond(1e12);
  bp.shear.mean = tau_c;
  BondedPair pair(GetParam(), bp);
  const double v = 1e-2;
  pair.engine.mutable_velocities()[1] = {v, 0, 0};
  const double increment = pair.ks() * v * pair.engine.time_step();
  double last_tau = 0;
  int guard = 0;
  while (pair.engine.bond_status(0) == BondStatus::kIntact && ++guard < 1000000) {
    last_tau = pair.engine.BondStresses(0)[1];
    pair.engine.Run(1);
  }
  ASSERT_EQ(pair.engine.bond_status(0), BondStatus::kBrokenShear);
  EXPECT_EQ(pair.engine.broken_shear(), 1);
  EXPECT_LT(last_tau, tau_c);
  EXPECT_GE(last_tau + increment * (1 + 1e-6), tau_c);
}

INSTANTIATE_TEST_SUITE_P(Models, BondTest,
                         ::testing::Values(ContactModel::kLinear, ContactModel::kHertzMindlin),
                         ModelName);

// --- time step ---

Engine BondedChain(ContactModel model, double time_step, bool allow = false) {
  EngineOptions o = Quiet(0.25);
  o.time_step = time_step;
  o.allow_supercritical = allow;
  o.check_interval = 100;
  Engine e(Contact(model), Bond(), o);
  for (int k = 0; k < 4; ++k) e.AddBall({0, 0, 2 * kR * k}, kR, kRho);
  for (uint32_t k = 0; k + 1 < 4; ++k) e.AddBond(k, k + 1);
  return e;
}

double CriticalOf(ContactModel model) {
  Engine e = BondedChain(model, 0);
  e.Initialize(1);
  return e.critical_time_step();
}

void Perturb(Engine& e) {
  std::mt19937_64 rng(5);
  std::uniform_real_distribution<double> u(-1, 1);
  for (auto& v : e.mutable_velocities()) v = Vec3{u(rng), u(rng), u(rng)} * 1e-3;
  for (auto& w : e.mutable_angular_velocities()) w = Vec3{u(rng), u(rng), u(rng)} * 1.0;
}

TEST_P(BondTest, StepJustBelowCriticalIsStable) {
  const double crit = CriticalOf(GetParam());
  Engine e = BondedChain(GetParam(), 0.99 * crit);
  e.Initialize(1);
  Perturb(e);
  const Energy e0 = e.ComputeEnergy();
  const double total0 = e0.kinetic + e0.bond_strain + e0.contact_strain;
  e.Run(20000);
  const Energy e1 = e.ComputeEnergy();
  // Stable = bounded: an unstable mode would grow by orders of magnitude in 20000 steps. The
  // 5 % allows the incremental bond law's small non-conservation under large rotations.
  EXPECT_LT(e1.kinetic + e1.bond_strain + e1.contact_strain, 1.05 * total0);
}

TEST_P(BondTest, StepAboveCriticalIsRefusedNamingBothSteps) {
  const double crit = CriticalOf(GetParam());
  Engine e = BondedChain(GetParam(), 1.2 * crit);
  try {
    e.Initialize(1);
    FAIL() << "expected InvalidArgument";
  } catch (const InvalidArgument& err) {
    const std::string msg = err.what();
    EXPECT_NE(msg.find("time.step"), std::string::npos) << msg;
    EXPECT_NE(msg.find("critical"), std::string::npos) << msg;
    EXPECT_NE(msg.find(fmt::format("{:.6g}", 1.2 * crit)), std::string::npos) << msg;
    EXPECT_NE(msg.find(fmt::format("{:.6g}", crit)), std::string::npos) << msg;
  }
}

TEST_P(BondTest, SupercriticalStepBlowsUpWithANumericalError) {
  const double crit = CriticalOf(GetParam());
  Engine e = BondedChain(GetParam(), 4 * crit, /*allow=*/true);
  e.Initialize(1);
  Perturb(e);
  try {
    e.Run(100000);
    FAIL() << "expected NumericalError";
  } catch (const NumericalError& err) {
    const std::string msg = err.what();
    EXPECT_NE(msg.find("step"), std::string::npos) << msg;
    EXPECT_NE(msg.find("ball"), std::string::npos) << msg;
    // The engine rolled back to the last good check.
    EXPECT_EQ(e.step() % 100, 0);
    for (const Vec3& x : e.positions()) EXPECT_TRUE(std::isfinite(x.x + x.y + x.z));
  }
}

// --- neighbour lists and threads ---

// A small bonded cube of 4×4×4 balls hit by a platen, long enough to rebuild the lists.
Engine Cube(double skin, ContactModel model = ContactModel::kLinear, double strength = 2e6,
            bool track_energy = false, double time_step = 0, int check_interval = 1000,
            double blowup_factor = 100, bool bonds = true) {
  EngineOptions o;
  o.skin = skin;
  o.track_energy = track_energy;
  o.time_step = time_step;
  o.allow_supercritical = time_step > 0;
  o.check_interval = check_interval;
  o.blowup_factor = blowup_factor;
  o.local_damping = 0.3;
  BondParams b = Bond(strength);
  b.shear.mean = 2 * strength;
  Engine e(Contact(model, 0.5), b, o);
  for (int z = 0; z < 4; ++z) {
    for (int y = 0; y < 4; ++y) {
      for (int x = 0; x < 4; ++x) e.AddBall(Vec3{1.0 * x, 1.0 * y, 1.0 * z} * (2 * kR), kR, kRho);
    }
  }
  for (uint32_t i = 0; i < 64; ++i) {
    for (uint32_t j = i + 1; j < 64; ++j) {
      if (bonds && std::abs(Norm(e.positions()[i] - e.positions()[j]) - 2 * kR) < 1e-9) {
        e.AddBond(i, j);
      }
    }
  }
  PlaneWall bottom;
  bottom.point = {0, 0, -kR - 1e-6};
  e.AddPlane(bottom);
  PlaneWall top;
  top.normal = {0, 0, -1};
  top.point = {0, 0, 7 * kR + 1e-6};
  top.velocity = {0, 0, -0.5};
  e.AddPlane(top);
  return e;
}

TEST(EngineTest, SameResultForAnyThreadCount) {
  std::vector<Vec3> ref;
  for (int threads : {1, 2}) {
    omp_set_num_threads(threads);
    Engine e = Cube(0.1);
    e.Initialize(1);
    e.Run(3000);
    if (ref.empty()) {
      ref = e.positions();
      EXPECT_GT(e.rebuilds(), 1);
    } else {
      for (size_t i = 0; i < ref.size(); ++i) {
        ASSERT_EQ(ref[i].x, e.positions()[i].x);
        ASSERT_EQ(ref[i].y, e.positions()[i].y);
        ASSERT_EQ(ref[i].z, e.positions()[i].z);
      }
    }
  }
  omp_set_num_threads(omp_get_num_procs());
}

// What a run of the bit-agreement tests below leaves, to compare with the scalar (or one-Run)
// reference. f and t only where a test records them (empty otherwise).
struct SimdRun {
  std::string kernel;
  std::vector<Vec3> x, v, w, f, t;
  int64_t broken = 0;
  size_t pairs = 0, cross = 0, slabs = 0, bonds = 0;
  Energy en;
};

// Positions, velocities, spins (forces and torques where recorded), bonds broken and every
// energy term equal bit for bit.
void ExpectSameBits(const SimdRun& ref, const SimdRun& r) {
  EXPECT_EQ(ref.broken, r.broken);
  ASSERT_EQ(ref.x.size(), r.x.size());
  ASSERT_EQ(ref.f.size(), r.f.size());
  for (size_t i = 0; i < ref.x.size(); ++i) {
    for (int c = 0; c < 3; ++c) {
      ASSERT_EQ(ref.x[i][c], r.x[i][c]) << "ball " << i;
      ASSERT_EQ(ref.v[i][c], r.v[i][c]) << "ball " << i;
      ASSERT_EQ(ref.w[i][c], r.w[i][c]) << "ball " << i;
      if (!ref.f.empty()) {
        ASSERT_EQ(ref.f[i][c], r.f[i][c]) << "ball " << i;
        ASSERT_EQ(ref.t[i][c], r.t[i][c]) << "ball " << i;
      }
    }
  }
  EXPECT_EQ(ref.en.gravity_work, r.en.gravity_work);
  EXPECT_EQ(ref.en.friction, r.en.friction);
  EXPECT_EQ(ref.en.viscous, r.en.viscous);
  EXPECT_EQ(ref.en.local_damping, r.en.local_damping);
  EXPECT_EQ(ref.en.boundary_work, r.en.boundary_work);
  EXPECT_EQ(ref.en.bond_released, r.en.bond_released);
  EXPECT_EQ(ref.en.contact_strain, r.en.contact_strain);
  EXPECT_EQ(ref.en.bond_strain, r.en.bond_strain);
  EXPECT_EQ(ref.en.kinetic, r.en.kinetic);
}

// The pass the next Engine constructed chooses (it reads CT2DEM_DEM_SIMD then): "0" the scalar
// one, "avx2" at most AVX2, nullptr the widest the CPU has.
void SelectSimd(const char* simd) {
  if (simd) {
    setenv("CT2DEM_DEM_SIMD", simd, 1);
  } else {
    unsetenv("CT2DEM_DEM_SIMD");
  }
}

TEST(EngineTest, IntegrationIsTheSameFusedOrNotAndInAnySimd) {
  // Inside a Run, each step's integration also does the next step's half kick and drift
  // (GatherIntegrate with drift), except before a check and at the end of the Run; with
  // AVX-512 the integration runs eight balls per instruction. Neither may change a bit: the
  // same scene run in one Run and in pieces (1 and 7 steps: mostly unfused steps), on the
  // scalar and the widest integration, must agree on positions, velocities, spins, forces,
  // torques and energies (gravity work included). The scene exercises every branch of the
  // integration: 4101 balls (three blocks, two slabs with cross-slab pairs, a tail of five
  // balls after the last group of eight), bonds half kept (bonds outside the list too, after
  // rebuilds), gravity, local damping, a driven ball, walls, checks every 50 steps.
  auto run = [](const char* simd, int piece, bool energy) {
    setenv("CT2DEM_DEM_SIMD", simd, 1);
    EngineOptions o;
    o.local_damping = 0.7;
    o.gravity = {0, 0, -9.81};
    o.check_interval = 50;
    o.skin = 0.1;
    o.track_energy = energy;
    Engine e(Contact(ContactModel::kLinear, 0.5), Bond(3e5), o);
    unsetenv("CT2DEM_DEM_SIMD");
    for (int z = 0; z < 16; ++z) {
      for (int y = 0; y < 16; ++y) {
        for (int x = 0; x < 16; ++x)
          e.AddBall(Vec3{1.0 * x, 1.0 * y, 1.0 * z} * (2 * kR), kR, kRho);
      }
    }
    for (int k = 0; k < 5; ++k) e.AddBall(Vec3{3.0 * k, 2, 35} * kR, kR, kRho);
    std::mt19937_64 rng(3);
    for (uint32_t i = 0; i < 4096; ++i) {
      for (uint32_t j : {i + 1, i + 16, i + 256}) {
        if (j < 4096 && std::abs(Norm(e.positions()[i] - e.positions()[j]) - 2 * kR) < 1e-9 &&
            rng() % 2 == 0) {
          e.AddBond(i, j);
        }
      }
    }
    PlaneWall bottom;
    bottom.point = {0, 0, -kR - 1e-6};
    e.AddPlane(bottom);
    PlaneWall top;
    top.normal = {0, 0, -1};
    top.point = {0, 0, 40 * kR};
    top.velocity = {0, 0, -2};
    e.AddPlane(top);
    e.SetDriven(100, true);
    e.Initialize(1);
    std::uniform_real_distribution<double> u(-0.5, 0.5);
    for (Vec3& vi : e.mutable_velocities()) vi = {u(rng), u(rng), u(rng)};
    for (Vec3& wi : e.mutable_angular_velocities()) wi = Vec3{u(rng), u(rng), u(rng)} * (1 / kR);
    for (int done = 0; done < 420; done += piece) e.Run(std::min(piece, 420 - done));
    SimdRun r;
    r.kernel = std::string(e.kernel());
    r.x = e.positions();
    r.v = e.velocities();
    r.w = e.angular_velocities();
    r.f = e.forces();
    r.t = e.torques();
    r.en = e.ComputeEnergy();
    EXPECT_GT(e.rebuilds(), 1);
    EXPECT_GT(e.num_cross_pairs(), 0u);
    EXPECT_EQ(e.num_slabs(), 2u);
    return r;
  };
  omp_set_num_threads(1);
  for (bool energy : {false, true}) {
    const SimdRun ref = run("0", 420, energy);
    EXPECT_EQ(ref.kernel, "scalar");
    if (energy) {
      EXPECT_GT(ref.en.local_damping, 0.0);  // the damping branch with energy is exercised
    }
    for (const char* simd : {"0", "1"}) {
      for (int piece : {420, 7, 1}) {
        if (piece == 420 && simd[0] == '0') continue;
        SCOPED_TRACE(fmt::format("CT2DEM_DEM_SIMD={}, Run({}), energy {}", simd, piece, energy));
        ExpectSameBits(ref, run(simd, piece, energy));
      }
    }
  }
  omp_set_num_threads(omp_get_num_procs());
}

TEST(EngineTest, AvxAndScalarPairPassesAgreeBitForBit) {
  // The SIMD pair passes (AVX2, AVX-512, chosen at run time) perform the scalar pass's IEEE
  // operations lane by lane, so each must agree exactly with the scalar one, through contacts,
  // sliding, bonds breaking and rebuilds, with and without energy tracking (then the friction,
  // dashpot and damping work too), with bonds and contact-only (AVX-512 only: the AVX2 pass
  // leaves contact-only scenes to the scalar one), with short rows (skin 0.1 r: lanes from
  // several balls i) and long ones (skin 1.5 r: eight lanes of one ball i, and pairs that do
  // not touch). CT2DEM_DEM_SIMD=0 selects the scalar pass and =avx2 caps it at AVX2 when an
  // engine is constructed; unset, the widest the CPU has.
  using Result = SimdRun;
  auto run = [](const char* simd, bool bonds, double skin, bool energy) {
    SelectSimd(simd);
    // Weak bonds: some break.
    Engine e = Cube(skin, ContactModel::kLinear, 3e5, energy, 0, 1000, 100, bonds);
    unsetenv("CT2DEM_DEM_SIMD");
    Result r;
    r.kernel = std::string(e.kernel());
    e.Initialize(1);
    // Random (seeded) velocities and spins pull bonds apart and shear them as well.
    std::mt19937_64 rng(7);
    std::uniform_real_distribution<double> u(-0.2, 0.2);
    for (Vec3& vi : e.mutable_velocities()) vi = {u(rng), u(rng), u(rng)};
    for (Vec3& wi : e.mutable_angular_velocities()) wi = Vec3{u(rng), u(rng), u(rng)} * (1 / kR);
    e.Run(3000);
    r.x = e.positions();
    r.v = e.velocities();
    r.w = e.angular_velocities();
    r.broken = e.broken_tension() + e.broken_shear();
    r.en = e.ComputeEnergy();
    return r;
  };
  omp_set_num_threads(1);
  const bool have_avx2 = __builtin_cpu_supports("avx2");
  const bool have_avx512 = __builtin_cpu_supports("avx512f") &&
                           __builtin_cpu_supports("avx512dq") &&
                           __builtin_cpu_supports("avx512vl") && __builtin_cpu_supports("avx512bw");
  int compared = 0;
  for (bool bonds : {true, false}) {
    for (double skin : {0.1, 1.5}) {
      for (bool energy : {false, true}) {
        SCOPED_TRACE(fmt::format("{}, skin {}, {}", bonds ? "bonded" : "contact-only", skin,
                                 energy ? "energy tracked" : "no energy tracking"));
        const Result ref = run("0", bonds, skin, energy);
        EXPECT_EQ(ref.kernel, "scalar");
        if (bonds) {
          EXPECT_GT(ref.broken, 0) << "broken";  // the failure path is exercised
          EXPECT_LT(ref.broken, 144) << "broken";
        }
        if (energy) {
          // Both dissipation terms of the pair pass are exercised (sliding, dashpots: e = 0.5).
          EXPECT_GT(ref.en.friction, 0.0);
          EXPECT_GT(ref.en.viscous, 0.0);
        }
        // The kernel each setting must choose on this CPU.
        const std::string avx2 = have_avx2 && bonds ? "avx2" : "scalar";
        const std::string widest = have_avx512 ? "avx512" : avx2;
        for (const char* simd : {"avx2", static_cast<const char*>(nullptr)}) {
          const Result r = run(simd, bonds, skin, energy);
          EXPECT_EQ(r.kernel, simd ? avx2 : widest);
          if (r.kernel == "scalar") continue;
          SCOPED_TRACE(r.kernel);
          ++compared;
          ExpectSameBits(ref, r);
        }
      }
    }
  }
  omp_set_num_threads(omp_get_num_procs());
  if (!have_avx2) GTEST_SKIP() << "this CPU has no AVX2: no SIMD pair pass was checked";
  if (!have_avx512) {
    GTEST_SKIP() << "this CPU has no AVX-512 (F, DQ, VL, BW): only the AVX2 pass was checked ("
                 << compared << " runs)";
  }
  // AVX2 (capped): bonded × 4; unset: AVX-512, bonded and contact-only × 4.
  EXPECT_EQ(compared, 4 + 8);
}

// `blocks` blocks of 5 × 4 × 4 balls (radii 0.97–1 r drawn from `rng`, on a lattice of 2 r),
// `across` blocks to a row in x and in y, 0.1 r between the blocks' faces. Returns the block
// pitch; `bonds` gets every lattice neighbour pair (at 2 r) of each block, block by block, i < j.
Vec3 AddBlocks(Engine& e, int blocks, int across, std::mt19937_64& rng,
               std::vector<std::pair<uint32_t, uint32_t>>& bonds) {
  std::uniform_real_distribution<double> size(0.97, 1.0);
  const Vec3 pitch = Vec3{5, 4, 4} * (2 * kR) + Vec3{0.1, 0.1, 0.1} * kR;
  for (int c = 0; c < blocks; ++c) {
    const Vec3 corner{(c % across) * pitch.x, (c / across % across) * pitch.y,
                      (c / (across * across)) * pitch.z};
    const uint32_t base = static_cast<uint32_t>(e.num_balls());
    for (int k = 0; k < 80; ++k) {
      const Vec3 p = corner + Vec3{1.0 * (k % 5), 1.0 * (k / 5 % 4), 1.0 * (k / 20)} * (2 * kR);
      e.AddBall(p, kR * size(rng), kRho);
    }
    for (uint32_t i = 0; i < 80; ++i) {
      for (uint32_t j = i + 1; j < 80; ++j) {
        const double d = Norm(e.positions()[base + i] - e.positions()[base + j]);
        if (std::abs(d - 2 * kR) < 1e-9) bonds.emplace_back(base + i, base + j);
      }
    }
  }
  return pitch;
}

TEST(EngineTest, AvxAndScalarPairPassesAgreeOnMixedLists) {
  // The oedometer's lists mix bonded grains with contact candidates that do not touch (between
  // grains, and pairs whose bond broke). Here: 64 bonded blocks of 5×4×4 balls (radii 0.97–1 r
  // on a lattice of 2 r: bonded pairs with and without contact), 0.1 r apart, listed with a skin
  // of the largest radius (so are the blocks' diagonal neighbours, which do not touch): 5120
  // balls in two slabs, with pairs and bonds across the slab boundary. The blocks are driven
  // into each other (contacts form, bonds break), then apart (contacts open). The AVX-512 bonded
  // pass compacts the active pairs of such lists (consecutive ones take contiguous loads, others
  // a load per lane) and adds their outputs in list order; it, and the AVX2 pass, must give the
  // scalar pass's numbers bit for bit.
  using Result = SimdRun;
  auto run = [](const char* simd, bool energy) {
    SelectSimd(simd);
    EngineOptions o;
    o.skin = 1.0;
    o.track_energy = energy;
    o.local_damping = 0.3;
    BondParams b = Bond(1.2e6);
    b.shear.mean = 2.4e6;
    Engine e(Contact(ContactModel::kLinear, 0.5), b, o);
    unsetenv("CT2DEM_DEM_SIMD");
    std::mt19937_64 rng(11);
    // 63 blocks: the slab boundary (ball 2520) falls inside block 31, so bonded pairs reach
    // across it too.
    std::vector<std::pair<uint32_t, uint32_t>> bonds;
    const Vec3 pitch = AddBlocks(e, 63, 4, rng, bonds);
    for (const auto& [i, j] : bonds) e.AddBond(i, j);
    e.Initialize(1);
    Result r;
    r.kernel = std::string(e.kernel());
    r.pairs = e.num_pairs();
    r.cross = e.num_cross_pairs();
    r.slabs = e.num_slabs();
    r.bonds = e.num_bonds();
    // Converging (the gaps between the cubes close within ~250 steps, bonded pairs with a gap
    // come into contact) plus random velocities and spins.
    const Vec3 centre = Vec3{2 * pitch.x, 2 * pitch.y, 2 * pitch.z} - Vec3{1, 1, 1} * kR;
    std::uniform_real_distribution<double> u(-0.3, 0.3);
    for (uint32_t i = 0; i < e.num_balls(); ++i) {
      e.mutable_velocities()[i] =
          (e.positions()[i] - centre) * -300.0 + Vec3{u(rng), u(rng), u(rng)};
    }
    for (Vec3& wi : e.mutable_angular_velocities()) wi = Vec3{u(rng), u(rng), u(rng)} * (1 / kR);
    e.Run(300);
    // Then apart again: contacts open (between the cubes, and where bonds broke).
    for (Vec3& vi : e.mutable_velocities()) vi = vi * -1.0;
    e.Run(200);
    r.x = e.positions();
    r.v = e.velocities();
    r.w = e.angular_velocities();
    r.broken = e.broken_tension() + e.broken_shear();
    r.en = e.ComputeEnergy();
    return r;
  };
  omp_set_num_threads(1);
  const bool have_avx2 = __builtin_cpu_supports("avx2");
  const bool have_avx512 = __builtin_cpu_supports("avx512f") &&
                           __builtin_cpu_supports("avx512dq") &&
                           __builtin_cpu_supports("avx512vl") && __builtin_cpu_supports("avx512bw");
  int compared = 0;
  for (bool energy : {false, true}) {
    SCOPED_TRACE(energy ? "energy tracked" : "no energy tracking");
    const Result ref = run("0", energy);
    EXPECT_EQ(ref.kernel, "scalar");
    EXPECT_EQ(ref.slabs, 2u);
    EXPECT_GT(ref.cross, 0u);
    // 63 × 184 bonds; the list holds more pairs than that again that do not touch. About half
    // of the bonds break (not all: bonded lanes stay): more idle lanes as it runs.
    EXPECT_EQ(ref.bonds, 63 * 184u);
    EXPECT_GT(ref.pairs, 2 * ref.bonds);
    EXPECT_GT(ref.broken, static_cast<int64_t>(ref.bonds / 4)) << "broken";
    EXPECT_LT(ref.broken, static_cast<int64_t>(ref.bonds * 3 / 4)) << "broken";
    for (const char* simd : {"avx2", static_cast<const char*>(nullptr)}) {
      const Result r = run(simd, energy);
      if (r.kernel == "scalar") continue;
      SCOPED_TRACE(r.kernel);
      ++compared;
      ExpectSameBits(ref, r);
    }
  }
  omp_set_num_threads(omp_get_num_procs());
  if (!have_avx2) GTEST_SKIP() << "this CPU has no AVX2: no SIMD pair pass was checked";
  if (!have_avx512) {
    GTEST_SKIP() << "this CPU has no AVX-512 (F, DQ, VL, BW): only the AVX2 pass was checked ("
                 << compared << " runs)";
  }
  EXPECT_EQ(compared, 4);
}

// The engine keeps the bonds' fields in slot order (sorted by ball indices, the order in which
// the Verlet list meets them) and maps the bond index of AddBond to its slot. The same bonds
// added in another order (shuffled, and with i and j swapped) must give the same motion bit for
// bit and, bond by bond (matched by its balls), the same accessors: status, break step,
// forces, moments, strengths, stresses. Blocks of bonded balls are driven into each other so
// that bonds break (slots of broken bonds between intact ones: the passes' gathered path) and
// compared in the scalar, AVX2 and AVX-512 passes.
TEST(EngineTest, AvxAndScalarWallPassesAgreeBitForBit) {
  // The AVX-512 plane-wall pass (linear model, no energy tracking: eight list entries per
  // instruction) performs the scalar wall loop's IEEE operations lane by lane, so it must agree
  // with it exactly. 600 balls (radii 0.9–1 r, on a lattice of 2.2 r) with random (seeded)
  // velocities and spins in a box of six plane walls: a floor, a tilted side (its normal not
  // along an axis), a side moving inward, a fixed side and a servo lid; balls hit the walls and
  // leave them (entries entering and leaving contact, list tails of 1–7 lanes), with a wall
  // friction of 0.3 (spun balls slide, others stick; the energy-tracked scalar run below shows
  // the sliding: ball–ball friction is so high that only the walls dissipate friction work).
  // Positions, velocities, spins, forces, torques and every wall's force compared after each
  // of 40 Runs of 50 steps.
  struct Trace {
    std::vector<SimdRun> runs;
    std::vector<Vec3> wall;
    double friction = 0;
  };
  auto run = [](const char* simd, bool energy) {
    SelectSimd(simd);
    EngineOptions o;
    o.skin = 0.3;
    o.track_energy = energy;
    o.local_damping = 0.1;
    o.gravity = {0, 0, -9.81};
    Engine e(Contact(ContactModel::kLinear, 0.5, 1e3), BondParams{}, o);
    unsetenv("CT2DEM_DEM_SIMD");
    std::mt19937_64 rng(11);
    std::uniform_real_distribution<double> size(0.9, 1.0), u(-0.3, 0.3);
    for (int k = 0; k < 600; ++k) {
      const Vec3 p = Vec3{1.0 * (k % 10), 1.0 * (k / 10 % 10), 1.0 * (k / 100)} * (2.2 * kR);
      e.AddBall(p, kR * size(rng), kRho);
    }
    const double lo = -kR - 1e-5, hi = 9 * 2.2 * kR + kR + 1e-5;
    PlaneWall floor;
    floor.point = {0, 0, lo};
    e.AddPlane(floor);
    PlaneWall tilted;  // x = lo at the bottom, leaning outward by 0.1 per unit height
    tilted.normal = Vec3{1, 0, 0.1} * (1 / std::sqrt(1.01));
    tilted.point = {lo, 0, 0};
    e.AddPlane(tilted);
    PlaneWall moving;
    moving.normal = {-1, 0, 0};
    moving.point = {hi, 0, 0};
    moving.velocity = {-0.05, 0, 0};
    e.AddPlane(moving);
    PlaneWall front;
    front.point = {0, lo, 0};
    front.normal = {0, 1, 0};
    e.AddPlane(front);
    PlaneWall back;
    back.point = {0, hi, 0};
    back.normal = {0, -1, 0};
    e.AddPlane(back);
    PlaneWall lid;
    lid.normal = {0, 0, -1};
    lid.point = {0, 0, 5 * 2.2 * kR + kR + 1e-5};
    lid.servo = {true, 2e3, (hi - lo) * (hi - lo), 1e-5, 0.05};  // pushes down at 0.05 m/s
    e.AddPlane(lid);
    e.SetWallFriction(0.3);
    e.Initialize(1);
    for (Vec3& vi : e.mutable_velocities()) vi = {u(rng), u(rng), u(rng)};
    for (Vec3& wi : e.mutable_angular_velocities()) wi = Vec3{u(rng), u(rng), u(rng)} * (1 / kR);
    Trace tr;
    for (int piece = 0; piece < 40; ++piece) {
      e.Run(50);
      SimdRun r;
      r.kernel = std::string(e.kernel());
      r.x = e.positions();
      r.v = e.velocities();
      r.w = e.angular_velocities();
      r.f = e.forces();
      r.t = e.torques();
      tr.runs.push_back(std::move(r));
      for (size_t k = 0; k < e.num_planes(); ++k) tr.wall.push_back(e.plane_force(k));
    }
    tr.friction = e.ComputeEnergy().friction;
    return tr;
  };
  omp_set_num_threads(1);
  const Trace ref = run("0", false);
  const Trace vec = run(nullptr, false);
  omp_set_num_threads(omp_get_num_procs());
  // The scene exercises the walls: every wall touched at some point, the lid's servo moving.
  ASSERT_EQ(ref.wall.size(), 40u * 6);
  for (size_t k = 0; k < 6; ++k) {
    bool touched = false;
    for (size_t p = 0; p < 40; ++p) touched = touched || Norm2(ref.wall[6 * p + k]) > 0;
    EXPECT_TRUE(touched) << "wall " << k;
  }
  const Trace energy = run("0", true);
  EXPECT_GT(energy.friction, 0.0) << "no wall contact slid";
  ASSERT_EQ(ref.runs.size(), vec.runs.size());
  for (size_t p = 0; p < ref.runs.size(); ++p) {
    SCOPED_TRACE(fmt::format("after Run {} of 50 steps, kernel {}", p + 1, vec.runs[p].kernel));
    ExpectSameBits(ref.runs[p], vec.runs[p]);
    for (size_t k = 0; k < 6; ++k) {
      for (int c = 0; c < 3; ++c) {
        ASSERT_EQ(ref.wall[6 * p + k][c], vec.wall[6 * p + k][c]) << "wall " << k;
      }
    }
  }
  if (!(__builtin_cpu_supports("avx512f") && __builtin_cpu_supports("avx512dq") &&
        __builtin_cpu_supports("avx512vl") && __builtin_cpu_supports("avx512bw"))) {
    GTEST_SKIP() << "this CPU has no AVX-512: only the scalar wall pass ran";
  }
}

TEST(EngineTest, BondAccessorsFollowTheBondWhateverTheOrderOfAddBond) {
  struct Result {
    std::string kernel;
    std::vector<Vec3> x, w;
    int64_t broken = 0;
    Energy en;
    std::map<std::pair<uint32_t, uint32_t>, std::vector<double>> bonds;
  };
  auto run = [](const char* simd, bool shuffle) {
    setenv("CT2DEM_DEM_SIMD", simd, 1);
    EngineOptions o;
    o.skin = 1.0;
    o.local_damping = 0.3;
    BondParams b = Bond(1.2e6);
    b.shear.mean = 2.4e6;
    Engine e(Contact(ContactModel::kLinear, 0.5), b, o);
    unsetenv("CT2DEM_DEM_SIMD");
    std::mt19937_64 rng(5);
    std::vector<std::pair<uint32_t, uint32_t>> bonds;
    const Vec3 pitch = AddBlocks(e, 8, 2, rng, bonds);
    if (shuffle) {
      std::mt19937_64 order(17);
      std::shuffle(bonds.begin(), bonds.end(), order);
    }
    for (size_t k = 0; k < bonds.size(); ++k) {
      const auto [i, j] = bonds[k];
      if (shuffle && k % 3 == 0) {
        e.AddBond(j, i);
      } else {
        e.AddBond(i, j);
      }
    }
    e.Initialize(1);
    const Vec3 centre = Vec3{pitch.x, pitch.y, pitch.z} - Vec3{1, 1, 1} * kR;
    std::uniform_real_distribution<double> u(-0.3, 0.3);
    for (uint32_t i = 0; i < e.num_balls(); ++i) {
      e.mutable_velocities()[i] =
          (e.positions()[i] - centre) * -300.0 + Vec3{u(rng), u(rng), u(rng)};
    }
    for (Vec3& wi : e.mutable_angular_velocities()) wi = Vec3{u(rng), u(rng), u(rng)} * (1 / kR);
    e.Run(300);
    Result r;
    r.kernel = std::string(e.kernel());
    r.x = e.positions();
    r.w = e.angular_velocities();
    r.broken = e.broken_tension() + e.broken_shear();
    r.en = e.ComputeEnergy();
    for (size_t k = 0; k < e.num_bonds(); ++k) {
      const auto balls = e.bond_balls(k);
      const Vec3 fs = e.bond_shear_force(k), mb = e.bond_bending_moment(k);
      const auto st = e.BondStresses(k);
      r.bonds[{balls[0], balls[1]}] = {static_cast<double>(e.bond_status(k)),
                                       static_cast<double>(e.bond_break_step(k)),
                                       e.bond_normal_force(k),
                                       fs.x,
                                       fs.y,
                                       fs.z,
                                       e.bond_twist_moment(k),
                                       mb.x,
                                       mb.y,
                                       mb.z,
                                       e.bond_tensile_strength(k),
                                       e.bond_shear_strength(k),
                                       e.bond_radius(k),
                                       st[0],
                                       st[1]};
    }
    return r;
  };
  omp_set_num_threads(1);
  int compared = 0;
  for (const char* simd : {"0", "avx2", "1"}) {
    SCOPED_TRACE(simd);
    const Result a = run(simd, false), b = run(simd, true);
    EXPECT_EQ(a.kernel, b.kernel);
    // Some bonds broke, not all.
    EXPECT_GT(a.broken, 20);
    EXPECT_LT(a.broken, static_cast<int64_t>(a.bonds.size()) / 2);
    EXPECT_EQ(a.broken, b.broken);
    ASSERT_EQ(a.bonds.size(), b.bonds.size());
    for (const auto& [balls, fields] : a.bonds) {
      const auto it = b.bonds.find(balls);
      ASSERT_NE(it, b.bonds.end());
      for (size_t f = 0; f < fields.size(); ++f) {
        ASSERT_EQ(fields[f], it->second[f])
            << "bond (" << balls.first << ", " << balls.second << "), field " << f;
      }
    }
    ASSERT_EQ(a.x.size(), b.x.size());
    for (size_t i = 0; i < a.x.size(); ++i) {
      ASSERT_EQ(a.x[i].x, b.x[i].x) << i;
      ASSERT_EQ(a.x[i].y, b.x[i].y) << i;
      ASSERT_EQ(a.x[i].z, b.x[i].z) << i;
      ASSERT_EQ(a.w[i].x, b.w[i].x) << i;
    }
    EXPECT_EQ(a.en.kinetic, b.en.kinetic);
    // Bond strain summed in AddBond order: the same terms in another order (rounding only).
    EXPECT_NEAR(a.en.bond_strain, b.en.bond_strain, 1e-12 * std::abs(a.en.bond_strain));
    EXPECT_NEAR(a.en.bond_released, b.en.bond_released, 1e-12 * std::abs(a.en.bond_released));
    ++compared;
  }
  EXPECT_EQ(compared, 3);
}

TEST(EngineTest, TimingsCoverTheRunAndChangeNoResult) {
  // The pass timings are clock reads between passes: fractions of the Run time that sum to 1,
  // no wall time without walls, and the same motion as an engine whose timings are reset.
  Engine a = Cube(0.1);
  a.Initialize(1);
  a.Run(1500);
  const Timings& t = a.timings();
  EXPECT_EQ(t.steps, 1500);
  EXPECT_GT(t.total, 0.0);
  for (const char* pass : {"pair", "walls", "integrate", "neighbor", "check", "other"}) {
    EXPECT_GE(t.seconds(pass), 0.0) << pass;
  }
  EXPECT_GT(t.pair, 0.0);
  EXPECT_GT(t.walls, 0.0);  // two platens
  EXPECT_GT(t.neighbor, 0.0);
  EXPECT_GT(t.check, 0.0);  // check_interval 1000 < 1500 steps
  // `other` is the remainder, so the sum is total up to rounding of the additions.
  const double sum = t.pair + t.walls + t.integrate + t.neighbor + t.check + t.other;
  EXPECT_NEAR(sum / t.total, 1.0, 1e-9);
  EXPECT_THROW(t.seconds("bonds"), InvalidArgument);
  const std::string table = t.Table();
  for (const char* row : {"pair", "walls", "integrate", "neighbor", "check", "other", "total"}) {
    EXPECT_NE(table.find(row), std::string::npos) << table;
  }
  EXPECT_EQ(t.ToJson().Find("steps")->as_int(), 1500);
  Engine b = Cube(0.1);
  b.Initialize(1);
  b.Run(700);
  b.ResetTimings();
  EXPECT_EQ(b.timings().steps, 0);
  EXPECT_EQ(b.timings().total, 0.0);
  b.Run(800);
  EXPECT_EQ(b.timings().steps, 800);
  for (size_t i = 0; i < a.num_balls(); ++i) {
    ASSERT_EQ(a.positions()[i].x, b.positions()[i].x);
    ASSERT_EQ(a.positions()[i].z, b.positions()[i].z);
  }

  // No walls: the wall pass never runs, so its time is exactly 0.
  Engine free(Contact(ContactModel::kLinear), BondParams{}, Quiet());
  for (int k = 0; k < 8; ++k) free.AddBall({2.5 * kR * k, 0, 0}, kR, kRho);
  free.Initialize(1);
  free.mutable_velocities()[0] = {0.1, 0, 0};
  free.Run(200);
  EXPECT_EQ(free.timings().walls, 0.0);
  EXPECT_EQ(free.timings().steps, 200);
  EXPECT_NEAR((free.timings().pair + free.timings().integrate + free.timings().neighbor +
               free.timings().check + free.timings().other) /
                  free.timings().total,
              1.0, 1e-9);
}

TEST(EngineTest, NumericalErrorLeavesTheLastGoodStateWithFiniteForces) {
  // 20× the critical step diverges to NaN within a few dozen steps (the kinetic blow-up test is
  // switched off, so the NaN check stops it). After the NumericalError every
  // array a writer reads (positions, velocities, ω, forces, torques, wall forces, bond forces and
  // states) holds the last good step's values: finite, and the same bits as a twin engine run to
  // that step.
  double dt = 0;
  {
    Engine probe = Cube(0.1);
    probe.Initialize(1);
    dt = 20 * probe.critical_time_step();
  }
  constexpr int kCheck = 5;
  Engine e = Cube(0.1, ContactModel::kLinear, 2e6, false, dt, kCheck, 1e300);
  e.Initialize(1);
  try {
    e.Run(20000);
    ADD_FAILURE() << "no NumericalError";
  } catch (const NumericalError& err) {
    // Diverged to NaN (not only the kinetic blow-up test): the live arrays held NaN.
    EXPECT_NE(std::string(err.what()).find("is not finite"), std::string::npos) << err.what();
  }
  const int64_t good = e.step();
  EXPECT_GT(good, 0);  // a step after Initialize's state was checked good
  auto finite = [](const Vec3& v) {
    return std::isfinite(v.x) && std::isfinite(v.y) && std::isfinite(v.z);
  };
  for (size_t i = 0; i < e.num_balls(); ++i) {
    ASSERT_TRUE(finite(e.positions()[i]) && finite(e.velocities()[i]) &&
                finite(e.angular_velocities()[i]))
        << "ball " << i;
    ASSERT_TRUE(finite(e.forces()[i]) && finite(e.torques()[i])) << "ball " << i;
  }
  for (size_t b = 0; b < e.num_bonds(); ++b) {
    ASSERT_TRUE(std::isfinite(e.bond_normal_force(b)) && finite(e.bond_shear_force(b)) &&
                std::isfinite(e.bond_twist_moment(b)) && finite(e.bond_bending_moment(b)))
        << "bond " << b;
  }
  for (size_t k = 0; k < e.num_planes(); ++k) EXPECT_TRUE(finite(e.plane_force(k)));
  EXPECT_TRUE(std::isfinite(e.ComputeEnergy().contact_strain));
  Engine twin = Cube(0.1, ContactModel::kLinear, 2e6, false, dt, kCheck, 1e300);
  twin.Initialize(1);
  twin.Run(good);
  for (size_t i = 0; i < e.num_balls(); ++i) {
    for (int c = 0; c < 3; ++c) {
      ASSERT_EQ(e.positions()[i][c], twin.positions()[i][c]) << "ball " << i;
      ASSERT_EQ(e.forces()[i][c], twin.forces()[i][c]) << "ball " << i;
      ASSERT_EQ(e.torques()[i][c], twin.torques()[i][c]) << "ball " << i;
    }
  }
  for (size_t b = 0; b < e.num_bonds(); ++b) {
    ASSERT_EQ(e.bond_normal_force(b), twin.bond_normal_force(b)) << "bond " << b;
    ASSERT_EQ(e.bond_status(b), twin.bond_status(b)) << "bond " << b;
  }
  EXPECT_EQ(e.broken_tension() + e.broken_shear(), twin.broken_tension() + twin.broken_shear());
  // Stepping on rebuilds the lists for the restored positions first (the step still diverges).
  const int64_t rebuilds = e.rebuilds();
  EXPECT_THROW(e.Run(20000), NumericalError);
  EXPECT_GT(e.rebuilds(), rebuilds);
}

TEST(EngineTest, ContactHistorySurvivesListRebuilds) {
  // A tiny skin rebuilds the lists often, a huge one never: the shear springs and bond forces
  // carried over by stable ids must give the same motion (up to summation order: 1e-9).
  Engine many = Cube(0.002), none = Cube(3.0);
  many.Initialize(1);
  none.Initialize(1);
  many.Run(3000);
  none.Run(3000);
  EXPECT_GT(many.rebuilds(), 20);
  EXPECT_EQ(none.rebuilds(), 1);
  for (size_t i = 0; i < many.num_balls(); ++i) {
    EXPECT_NEAR(Norm(many.positions()[i] - none.positions()[i]), 0.0, 1e-9 * kR);
  }
  EXPECT_GT(Norm(many.plane_force(0)), 0.0);
}

TEST(EngineTest, FastWallMeetsEveryBallInItsPath) {
  // A wall's list holds the balls within r + skin of it at the last rebuild, and a rebuild
  // comes as soon as the largest ball displacement plus the wall's own since then exceeds the
  // skin: an unlisted ball was ≥ r + skin away, so the wall can reach it (distance < r) only
  // after moves that add up to more than the skin. Here the wall moves 0.4 of the skin per
  // step, so lists age quickly; against a skin so large that every ball stays listed with no
  // rebuild, the first wall contact must come at the same step and the motion agree (to the
  // summation order of the longer pair list: 1e-9 r).
  auto make = [](double skin) {
    EngineOptions o = Quiet(0.25);
    o.skin = skin;
    Engine e(Contact(ContactModel::kLinear, 0.5), BondParams{}, o);
    for (int z = 0; z < 3; ++z) {
      for (int y = 0; y < 5; ++y) {
        for (int x = 0; x < 5; ++x) e.AddBall(Vec3{2.2 * x, 2.2 * y, 2.2 * z} * kR, kR, kRho);
      }
    }
    PlaneWall bottom;
    bottom.point = {0, 0, -kR - 1e-6};
    e.AddPlane(bottom);
    PlaneWall top;
    top.normal = {0, 0, -1};
    top.point = {0, 0, (4.4 + 7) * kR};  // 6 r above the top layer's surfaces
    e.AddPlane(top);
    e.Initialize(1);
    e.plane(1).velocity = {0, 0, -0.04 * kR / e.time_step()};  // 0.04 r a step
    return e;
  };
  Engine tight = make(0.1), loose = make(30);
  int64_t first_tight = -1, first_loose = -1;
  for (int s = 0; s < 200; ++s) {
    tight.Run(1);
    loose.Run(1);
    if (first_tight < 0 && Norm(tight.plane_force(1)) > 0) first_tight = tight.step();
    if (first_loose < 0 && Norm(loose.plane_force(1)) > 0) first_loose = loose.step();
  }
  EXPECT_GT(tight.rebuilds(), 20);  // rebuilt by the wall's motion
  EXPECT_EQ(loose.rebuilds(), 1);
  ASSERT_GT(first_loose, 0);
  EXPECT_EQ(first_tight, first_loose);
  EXPECT_NEAR(tight.plane_force(1).z, loose.plane_force(1).z,
              1e-9 * std::abs(loose.plane_force(1).z));
  for (size_t i = 0; i < loose.num_balls(); ++i) {
    EXPECT_NEAR(Norm(tight.positions()[i] - loose.positions()[i]), 0.0, 1e-9 * kR) << i;
  }
}

TEST(EngineTest, WallStartingInsideABallIsRefused) {
  Engine e(Contact(ContactModel::kLinear), BondParams{}, EngineOptions{});
  e.AddBall({0, 0, 0}, kR, kRho);
  PlaneWall w;
  w.point = {0, 0, -0.5 * kR};
  e.AddPlane(w);
  EXPECT_THROW(e.Initialize(1), InvalidArgument);
}

TEST(EngineTest, BadParametersAreRefusedNamingTheKey) {
  ContactParams c;
  c.friction = -0.1;
  try {
    Engine e(c, BondParams{}, EngineOptions{});
    FAIL();
  } catch (const InvalidArgument& err) {
    EXPECT_NE(std::string(err.what()).find("contact.friction = -0.1"), std::string::npos)
        << err.what();
  }
  Engine e(Contact(ContactModel::kLinear), BondParams{}, EngineOptions{});
  EXPECT_THROW(e.AddBall({0, 0, 0}, -1, kRho), InvalidArgument);
  EXPECT_THROW(e.AddBall({0, 0, 0}, kR, 0), InvalidArgument);
}

TEST(EngineTest, GravityFreeFallIsExact) {
  EngineOptions o = Quiet(0.25);
  o.gravity = {0, 0, -9.81};
  Engine e(Contact(ContactModel::kLinear), BondParams{}, o);
  e.AddBall({0, 0, 0}, kR, kRho);
  e.Initialize(1);
  e.Run(1000);
  const double t = e.time();
  // Velocity Verlet integrates constant acceleration exactly (to rounding).
  EXPECT_NEAR(e.positions()[0].z, -0.5 * 9.81 * t * t, 1e-12);
  EXPECT_NEAR(e.velocities()[0].z, -9.81 * t, 1e-12);
}

TEST(EngineTest, GravityWorkIsAccumulatedEveryStep) {
  // Between checks too: after 137 steps (check_interval 1000) the gravity work equals the kinetic
  // energy of the free fall. Velocity Verlet is exact for constant g, so only rounding remains.
  EngineOptions o = Quiet(0.25);
  o.gravity = {0, 0, -9.81};
  Engine e(Contact(ContactModel::kLinear), BondParams{}, o);
  e.AddBall({0, 0, 0}, kR, kRho);
  e.AddBall({1, 0, 0}, 2 * kR, kRho);
  e.Initialize(1);
  for (int64_t steps : {137, 1, 500}) {
    e.Run(steps);
    const Energy en = e.ComputeEnergy();
    ASSERT_GT(en.kinetic, 0);
    EXPECT_NEAR(en.gravity_work / en.kinetic, 1.0, 1e-9) << "after step " << e.step();
  }
}

TEST_P(ContactModelTest, EnergyBudgetWithGravityClosesAtAnyStep) {
  // A ball bouncing on a floor, no damping: kinetic + strain − gravity work is constant at every
  // step, not only at check intervals. Tolerance 1e-3 of the energy put in: the velocity-Verlet
  // energy error at 1/50 of the critical step is of order (ω dt)² ≈ 1e-3 inside a contact.
  EngineOptions o = Quiet(0.02);
  o.gravity = {0, 0, -9.81};
  Engine e(Contact(GetParam()), BondParams{}, o);
  e.AddBall({0, 0, 1.002 * kR}, kR, kRho);  // 40 µs before impact
  PlaneWall floor;
  e.AddPlane(floor);
  e.Initialize(1);
  e.mutable_velocities()[0] = {0, 0, -0.05};
  const Energy e0 = e.ComputeEnergy();
  const double total0 = e0.kinetic + e0.contact_strain;
  double worst = 0;
  bool touched = false;
  for (int k = 0; k < 20000 && e.time() < 2e-4; ++k) {
    e.Run(7);  // not a divisor of check_interval
    const Energy en = e.ComputeEnergy();
    touched = touched || en.contact_strain > 0;
    worst = std::max(worst, std::abs(en.kinetic + en.contact_strain - en.gravity_work - total0));
  }
  EXPECT_TRUE(touched);
  EXPECT_LT(worst / total0, 1e-3);
}

// Speed of a ball sliding on a floor after `time` s, starting at 0.1 m/s without spin.
double SlidingSpeed(Engine& e, double time) {
  e.Run(static_cast<int64_t>(time / e.time_step()));
  return e.velocities()[0].x;
}

TEST(EngineTest, FrictionSettersApplyAfterConstruction) {
  // While it slides, a ball on a floor decelerates at μ g (Coulomb). The ball starts at its
  // equilibrium overlap so the normal force is m g. Tolerance 2 %: the shear spring needs a few
  // steps to reach the Coulomb limit, and the normal force oscillates slightly about m g.
  auto make = [](double mu_contact) {
    EngineOptions o = Quiet(0.25);
    o.gravity = {0, 0, -9.81};
    o.allow_wall_overlap = true;
    auto e =
        std::make_unique<Engine>(Contact(ContactModel::kLinear, 1.0, mu_contact), BondParams{}, o);
    const double delta = MassOf(kR) * 9.81 / (kLinearE * M_PI * kR);
    e->AddBall({0, 0, kR - delta}, kR, kRho);
    e->AddPlane(PlaneWall{});
    return e;
  };
  const double t = 5e-3, v0 = 0.1;
  auto decel = [&](Engine& e) {
    e.mutable_velocities()[0] = {v0, 0, 0};
    return (v0 - SlidingSpeed(e, t)) / (9.81 * t);
  };
  {
    auto e = make(0.5);
    e->SetFriction(0.3);  // the wall follows the ball–ball value
    e->Initialize(1);
    EXPECT_NEAR(decel(*e), 0.3, 0.3 * 0.02);
  }
  {
    auto e = make(0.5);
    e->Initialize(1);
    e->SetWallFriction(0.1);  // after Initialize
    EXPECT_NEAR(decel(*e), 0.1, 0.1 * 0.02);
    e->SetWallFriction(-1);  // back to following the ball–ball μ
    e->SetFriction(0.2);
    EXPECT_NEAR(decel(*e), 0.2, 0.2 * 0.02);
  }
  auto e = make(0.5);
  EXPECT_THROW(e->SetFriction(-0.1), InvalidArgument);
  EXPECT_THROW(e->SetFriction(std::nan("")), InvalidArgument);
  EXPECT_THROW(e->SetWallFriction(std::nan("")), InvalidArgument);
}

TEST(EngineTest, ServoWallReachesTargetStress) {
  // One ball on a floor pressed by a servo lid: the lid force settles at target × area.
  EngineOptions o;
  o.local_damping = 0.7;
  Engine e(Contact(ContactModel::kLinear, 0.3), BondParams{}, o);
  e.AddBall({0, 0, 0}, kR, kRho);
  PlaneWall floor;
  floor.point = {0, 0, -kR};
  e.AddPlane(floor);
  PlaneWall lid;
  lid.normal = {0, 0, -1};
  lid.point = {0, 0, kR + 1e-5};
  lid.servo = {true, 1e5, 1e-6, 1e-8, 0.1};  // 1e5 Pa on 1 mm² = 0.1 N
  e.AddPlane(lid);
  e.Initialize(1);
  e.Run(50000);
  // Settled to 1 %: the servo (time constant A/(k·gain) ≈ 3e-4 s ≈ 3000 steps) is a proportional
  // controller on a damped system; 50000 steps leave it well converged.
  EXPECT_NEAR(e.plane_force(1).z, 0.1, 1e-3);
}

}  // namespace
}  // namespace ct2dem::dem
