#include "dem/engine.h"

#include <fmt/format.h>
#include <omp.h>
#if defined(__x86_64__) && defined(__GNUC__)
#define CT2DEM_DEM_X86 1
#include <immintrin.h>
#else
#define CT2DEM_DEM_X86 0
#endif

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdlib>
#include <cstring>
#include <ctime>
#include <limits>
#include <numeric>
#include <random>
#include <string_view>

#include "core/error.h"
#include "core/log.h"

namespace ct2dem::dem {
namespace {

// Fixed block size of every reduction: partial sums per block, then a serial sum over blocks,
// so energies and counts do not depend on the thread count.
constexpr size_t kBlock = 2048;

size_t NumBlocks(size_t n) { return (n + kBlock - 1) / kBlock; }

// Seconds on the monotonic clock (pass timings only: read a few times per step), or CPU
// seconds of the process when the environment variable CT2DEM_DEM_TIMINGS is "cpu" (read once):
// on a shared machine the wall-clock pass timings measure the other users too. A CPU-clock read
// may be a system call (3.5 µs each in a loop here), so the mode is for measurements only.
inline double Now() {
  static const bool cpu = [] {
    const char* env = std::getenv("CT2DEM_DEM_TIMINGS");
    return env != nullptr && std::string_view(env) == "cpu";
  }();
  if (cpu) {
    timespec ts{};
    clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &ts);
    return static_cast<double>(ts.tv_sec) + 1e-9 * static_cast<double>(ts.tv_nsec);
  }
  return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count();
}

bool Finite(const Vec3& a) {
  return std::isfinite(a.x) && std::isfinite(a.y) && std::isfinite(a.z);
}

std::string_view ModelName(ContactModel m) {
  return m == ContactModel::kLinear ? "linear" : "hertz_mindlin";
}

std::string_view KindName(Strength::Kind k) {
  switch (k) {
    case Strength::Kind::kConstant:
      return "constant";
    case Strength::Kind::kNormal:
      return "normal";
    case Strength::Kind::kWeibull:
      return "weibull";
  }
  return "?";
}

// Rotates an old shear vector into the plane normal to n, keeping its magnitude (the contact
// plane turned with the pair): p = s − (s·n) n, scaled by |s|/|p| = (1 − x)^(−1/2) with
// x = (s·n)²/|s|². The old vector lies in the old plane, so x is the square of the turn of the
// normal in one step (≈ 1e-8 in the benches); for x < 1e-6 the series 1 + x/2 + 3x²/8 is exact
// to rounding (the next term, 5x³/16 < 3.2e-19, is below half an ulp of 1), one division
// instead of a division and a square root on the critical path of every contact and bond.
inline Vec3 ToPlane(const Vec3& s, const Vec3& n) {
  const double s2 = Norm2(s);
  if (s2 == 0) return s;
  const double c = Dot(s, n);
  const Vec3 p = s - c * n;
  const double x = c * c / s2;
  if (x < 1e-6) return p * (1 + x * (0.5 + 0.375 * x));
  const double p2 = Norm2(p);
  if (p2 == 0) return Vec3{};
  return p * std::sqrt(s2 / p2);
}

// Number of slabs of the pair pass for n balls: a power of two with about kSlabBalls balls or
// more each, from n only (the result must not depend on the thread count).
constexpr size_t kSlabBalls = 2048;
size_t NumSlabs(size_t n) {
  size_t s = 1;
  while (2 * s * kSlabBalls <= n && s < 64) s *= 2;
  return s;
}

inline double Sign(double v) { return v > 0 ? 1.0 : (v < 0 ? -1.0 : 0.0); }

}  // namespace

// --- parameters ---

void ContactParams::Validate(std::string_view prefix) const {
  auto bad = [&](std::string_view key, double v, std::string_view why) {
    throw InvalidArgument(fmt::format("dem: {}.{} = {}: {}", prefix, key, v, why));
  };
  if (!(modulus > 0)) bad("modulus", modulus, "must be > 0 (Pa)");
  if (!(stiffness_ratio > 0)) bad("stiffness_ratio", stiffness_ratio, "must be > 0");
  if (!(poisson > -1 && poisson < 0.5)) bad("poisson", poisson, "must be in (-1, 0.5)");
  if (!(friction >= 0)) bad("friction", friction, "must be >= 0");
  if (!(restitution > 0 && restitution <= 1)) bad("restitution", restitution, "must be in (0, 1]");
}

Json ContactParams::ToJson() const {
  Json j = Json::MakeObject();
  j["model"] = ModelName(model);
  j["modulus"] = modulus;
  j["stiffness_ratio"] = stiffness_ratio;
  j["poisson"] = poisson;
  j["friction"] = friction;
  j["restitution"] = restitution;
  return j;
}

void Strength::Validate(std::string_view prefix) const {
  if (!(mean > 0)) {
    throw InvalidArgument(fmt::format("dem: {}.mean = {}: must be > 0 (Pa)", prefix, mean));
  }
  if (kind == Kind::kNormal && !(sd >= 0)) {
    throw InvalidArgument(fmt::format("dem: {}.sd = {}: must be >= 0 (Pa)", prefix, sd));
  }
  if (kind == Kind::kWeibull && !(modulus > 0)) {
    throw InvalidArgument(fmt::format("dem: {}.modulus = {}: must be > 0", prefix, modulus));
  }
}

Json Strength::ToJson() const {
  Json j = Json::MakeObject();
  j["distribution"] = KindName(kind);
  j["mean"] = mean;
  j["sd"] = sd;
  j["modulus"] = modulus;
  return j;
}

void BondParams::Validate(std::string_view prefix) const {
  auto bad = [&](std::string_view key, double v, std::string_view why) {
    throw InvalidArgument(fmt::format("dem: {}.{} = {}: {}", prefix, key, v, why));
  };
  if (!(modulus > 0)) bad("modulus", modulus, "must be > 0 (Pa)");
  if (!(stiffness_ratio > 0)) bad("stiffness_ratio", stiffness_ratio, "must be > 0");
  if (!(radius_multiplier > 0)) bad("radius_multiplier", radius_multiplier, "must be > 0");
  tensile.Validate(fmt::format("{}.tensile_strength", prefix));
  shear.Validate(fmt::format("{}.shear_strength", prefix));
}

Json BondParams::ToJson() const {
  Json j = Json::MakeObject();
  j["modulus"] = modulus;
  j["stiffness_ratio"] = stiffness_ratio;
  j["radius_multiplier"] = radius_multiplier;
  j["tensile_strength"] = tensile.ToJson();
  j["shear_strength"] = shear.ToJson();
  j["unbreakable"] = unbreakable;
  return j;
}

void EngineOptions::Validate() const {
  auto bad = [&](std::string_view key, double v, std::string_view why) {
    throw InvalidArgument(fmt::format("dem: time.{} = {}: {}", key, v, why));
  };
  if (!(time_step >= 0)) bad("step", time_step, "must be >= 0 (s; 0 = automatic)");
  if (!(safety_factor > 0 && safety_factor <= 1))
    bad("safety_factor", safety_factor, "must be in (0, 1]");
  if (!(local_damping >= 0 && local_damping < 1))
    bad("local_damping", local_damping, "must be in [0, 1)");
  if (!(density_scale >= 1)) bad("density_scale", density_scale, "must be >= 1");
  if (!(skin > 0)) bad("skin", skin, "must be > 0 (fraction of the largest radius)");
  if (check_interval <= 0) bad("check_interval", check_interval, "must be > 0 (steps)");
  if (!(blowup_factor > 1)) bad("blowup_factor", blowup_factor, "must be > 1");
  if (!(hertz_reference_overlap > 0))
    bad("hertz_reference_overlap", hertz_reference_overlap, "must be > 0");
}

Json EngineOptions::ToJson() const {
  Json j = Json::MakeObject();
  j["time_step"] = time_step;
  j["safety_factor"] = safety_factor;
  j["allow_supercritical"] = allow_supercritical;
  j["local_damping"] = local_damping;
  j["density_scale"] = density_scale;
  j["skin"] = skin;
  j["check_interval"] = check_interval;
  j["blowup_factor"] = blowup_factor;
  j["hertz_reference_overlap"] = hertz_reference_overlap;
  j["gravity"] = std::vector<double>{gravity.x, gravity.y, gravity.z};
  j["track_energy"] = track_energy;
  j["allow_wall_overlap"] = allow_wall_overlap;
  return j;
}

// --- set-up ---

Engine::Engine(const ContactParams& contact, const BondParams& bond, const EngineOptions& options)
    : contact_(contact), bond_(bond), options_(options) {
  contact_.Validate();
  bond_.Validate();
  options_.Validate();
#if CT2DEM_DEM_X86
  // The widest SIMD pair pass the CPU has (results are identical; CT2DEM_DEM_SIMD=0 forces the
  // scalar one and CT2DEM_DEM_SIMD=avx2 the AVX2 one, for comparing them).
  const char* env = std::getenv("CT2DEM_DEM_SIMD");
  const std::string_view want = env ? env : "";
  if (want != "0" && __builtin_cpu_supports("avx2")) simd_ = 1;
  if (simd_ == 1 && want != "avx2" && __builtin_cpu_supports("avx512f") &&
      __builtin_cpu_supports("avx512dq") && __builtin_cpu_supports("avx512vl") &&
      __builtin_cpu_supports("avx512bw") && __builtin_cpu_supports("popcnt")) {
    simd_ = 2;
  }
#endif
}

Engine::PairKernel Engine::ChoosePairKernel() const {
  if (contact_.model != ContactModel::kLinear) return PairKernel::kScalar;
  const bool bonds = !bi_.empty();
  // AVX-512: with or without bonds and energy; AVX2: only with bonds (a contact-only pair is
  // too little arithmetic for its four-lane transposes to pay: bench/dem/RESULTS.md session 4).
  if (simd_ >= 2) return PairKernel::kAvx512;
  if (simd_ >= 1 && bonds) return PairKernel::kAvx2;
  return PairKernel::kScalar;
}

std::string_view Engine::kernel() const {
  switch (ChoosePairKernel()) {
    case PairKernel::kAvx512:
      return "avx512";
    case PairKernel::kAvx2:
      return "avx2";
    default:
      return "scalar";
  }
}

uint32_t Engine::AddBall(const Vec3& position, double radius, double density) {
  if (!(radius > 0)) {
    throw InvalidArgument(
        fmt::format("dem: ball {}: radius = {}: must be > 0 (m)", x_.size(), radius));
  }
  if (!(density > 0)) {
    throw InvalidArgument(
        fmt::format("dem: ball {}: density = {}: must be > 0 (kg/m³)", x_.size(), density));
  }
  if (x_.size() >= std::numeric_limits<uint32_t>::max()) throw Error("dem: too many balls");
  const auto idx = static_cast<uint32_t>(x_.size());
  x_.push_back(position);
  v_.push_back({});
  w_.push_back({});
  r_.push_back(radius);
  density_.push_back(density);
  id_.push_back(idx);
  driven_.push_back(0);
  num_owned_ = x_.size();
  initialized_ = false;
  return idx;
}

void Engine::AddBond(uint32_t i, uint32_t j, double radius) {
  if (i >= x_.size() || j >= x_.size() || i == j) {
    throw InvalidArgument(fmt::format(
        "dem: bond ({}, {}): ball index out of range or equal ({} balls)", i, j, x_.size()));
  }
  if (i > j) std::swap(i, j);
  bi_.push_back(i);
  bj_.push_back(j);
  brad_.push_back(radius > 0 ? radius : bond_.radius_multiplier * std::min(r_[i], r_[j]));
  initialized_ = false;
}

size_t Engine::AddPlane(const PlaneWall& wall) {
  PlaneWall w = wall;
  const double n = Norm(w.normal);
  if (!(n > 0))
    throw InvalidArgument(fmt::format("dem: wall {}: normal has zero length", planes_.size()));
  w.normal *= 1.0 / n;
  if (!(w.stiffness_factor > 0)) {
    throw InvalidArgument(fmt::format("dem: wall {}: stiffness_factor = {}: must be > 0",
                                      planes_.size(), w.stiffness_factor));
  }
  if (w.servo.enabled && !(w.servo.area > 0 && w.servo.gain > 0 && w.servo.max_speed > 0)) {
    throw InvalidArgument(
        fmt::format("dem: wall {}: servo needs area, gain and max_speed > 0", planes_.size()));
  }
  planes_.push_back(w);
  initialized_ = false;
  return planes_.size() - 1;
}

size_t Engine::AddCylinder(const CylinderWall& wall) {
  CylinderWall w = wall;
  const double n = Norm(w.axis);
  if (!(n > 0))
    throw InvalidArgument(fmt::format("dem: cylinder {}: axis has zero length", cylinders_.size()));
  if (!(w.radius > 0)) {
    throw InvalidArgument(
        fmt::format("dem: cylinder {}: radius = {}: must be > 0 (m)", cylinders_.size(), w.radius));
  }
  if (!(w.stiffness_factor > 0)) {
    throw InvalidArgument(fmt::format("dem: cylinder {}: stiffness_factor = {}: must be > 0",
                                      cylinders_.size(), w.stiffness_factor));
  }
  w.axis *= 1.0 / n;
  cylinders_.push_back(w);
  initialized_ = false;
  return cylinders_.size() - 1;
}

void Engine::SetDriven(uint32_t i, bool driven) { driven_.at(i) = driven ? 1 : 0; }

void Engine::SetFriction(double ball_ball) {
  if (!(ball_ball >= 0)) {
    throw InvalidArgument(
        fmt::format("dem: contact.friction = {}: must be >= 0 (ball-ball)", ball_ball));
  }
  contact_.friction = ball_ball;
}

void Engine::SetWallFriction(double ball_wall) {
  if (std::isnan(ball_wall)) {
    throw InvalidArgument("dem: wall friction = nan: must be >= 0, or < 0 for the ball-ball value");
  }
  const double mu = ball_wall < 0 ? -1 : ball_wall;
  for (PlaneWall& w : planes_) w.friction = mu;
  for (CylinderWall& c : cylinders_) c.friction = mu;
}

void Engine::Initialize(uint64_t seed) {
  const size_t n = x_.size();
  num_owned_ = n;
  m_.resize(n);
  inv_m_.resize(n);
  inv_i_.resize(n);
  for (size_t i = 0; i < n; ++i) {
    const double mass = density_[i] * 4.0 / 3.0 * M_PI * r_[i] * r_[i] * r_[i];
    m_[i] = mass;
    const double mi = mass * options_.density_scale;
    inv_m_[i] = 1.0 / mi;
    inv_i_[i] = 1.0 / (0.4 * mi * r_[i] * r_[i]);
  }
  f_.assign(n, {});
  t_.assign(n, {});
  acc_f_.assign(n, {});
  acc_t_.assign(n, {});

  // Bonds: geometry, stiffness, strengths (one seeded generator, drawn in bond order).
  const size_t nb = bi_.size();
  // Slots: the bonds sorted by (i, j), ties in b order (see engine.h).
  bpub_.resize(nb);
  for (size_t b = 0; b < nb; ++b) bpub_[b] = static_cast<uint32_t>(b);
  std::stable_sort(bpub_.begin(), bpub_.end(), [&](uint32_t a, uint32_t b) {
    return bi_[a] != bi_[b] ? bi_[a] < bi_[b] : bj_[a] < bj_[b];
  });
  bslot_.resize(nb);
  for (size_t s = 0; s < nb; ++s) bslot_[bpub_[s]] = static_cast<uint32_t>(s);
  bstride_ = (nb + 8 + 7) / 8 * 8;
  bsoa_.assign(kBondFields * bstride_, 0.0);
  bout_.assign(nb, {});
  bstate_.assign(nb, 0);
  bbreak_.assign(nb, -1);
  broken_tension_ = broken_shear_ = 0;
  first_break_step_ = -1;
  std::mt19937_64 rng(seed);
  auto draw = [&](const Strength& s) {
    switch (s.kind) {
      case Strength::Kind::kConstant:
        return s.mean;
      case Strength::Kind::kNormal: {
        std::normal_distribution<double> d(s.mean, s.sd);
        for (int k = 0; k < 1000; ++k) {
          const double v = d(rng);
          if (v > 0) return v;
        }
        return s.mean;
      }
      case Strength::Kind::kWeibull: {
        std::weibull_distribution<double> d(s.modulus, s.mean);
        return d(rng);
      }
    }
    return s.mean;
  };
  for (size_t b = 0; b < nb; ++b) {
    const double rb = brad_[b];
    const double area = M_PI * rb * rb;
    const double inertia = M_PI * rb * rb * rb * rb / 4;
    const double polar = 2 * inertia;
    const double kn = bond_.modulus / (r_[bi_[b]] + r_[bj_[b]]);
    const double ks = kn / bond_.stiffness_ratio;
    const size_t s = bslot_[b];
    BondField(kKnA)[s] = kn * area;
    BondField(kKsA)[s] = ks * area;
    BondField(kKnI)[s] = kn * inertia;
    BondField(kKsJ)[s] = ks * polar;
    BondField(kInvArea)[s] = 1 / area;
    BondField(kROverI)[s] = rb / inertia;
    BondField(kROverJ)[s] = rb / polar;
    BondField(kSigmaC)[s] = draw(bond_.tensile);
    BondField(kTauC)[s] = draw(bond_.shear);
  }

  linear_beta_ = LinearDampingRatio(contact_.restitution);
  hertz_alpha_ =
      contact_.model == ContactModel::kHertzMindlin ? HertzDampingAlpha(contact_.restitution) : 0;

  double rmax = 0;
  for (double r : r_) rmax = std::max(rmax, r);
  skin_ = options_.skin * rmax;

  // Walls must not start inside balls: a ball overlapping a wall at set-up would be shot out.
  for (size_t k = 0; k < planes_.size(); ++k) {
    for (size_t i = 0; i < n; ++i) {
      const double d = Dot(x_[i] - planes_[k].point, planes_[k].normal);
      if (d < r_[i] && !options_.allow_wall_overlap) {
        throw InvalidArgument(
            fmt::format("dem: wall {} starts inside ball {} (distance {:.6g} m from the plane, "
                        "radius {:.6g} m)",
                        k, id_[i], d, r_[i]));
      }
    }
  }
  for (size_t k = 0; k < cylinders_.size(); ++k) {
    const CylinderWall& c = cylinders_[k];
    for (size_t i = 0; i < n; ++i) {
      const Vec3 rel = x_[i] - c.point;
      const Vec3 rho = rel - Dot(rel, c.axis) * c.axis;
      if (c.radius - Norm(rho) < r_[i] && !options_.allow_wall_overlap) {
        throw InvalidArgument(
            fmt::format("dem: cylinder {} (radius {:.6g} m) starts inside ball {} (axis distance "
                        "{:.6g} m, radius {:.6g} m)",
                        k, c.radius, id_[i], Norm(rho), r_[i]));
      }
    }
  }
  plane_force_.assign(planes_.size(), {});
  cyl_force_.assign(cylinders_.size(), {});
  cyl_normal_sum_.assign(cylinders_.size(), 0);
  plane_lists_.assign(planes_.size(), {});
  cyl_lists_.assign(cylinders_.size(), {});
  pi_.clear();
  pj_.clear();
  pkey_.clear();
  pshear_.clear();
  pfn_.clear();
  row_.clear();
  BuildNeighbors();

  dt_crit_ = ComputeCriticalTimeStep();
  if (options_.time_step > 0) {
    if (options_.time_step > dt_crit_ && !options_.allow_supercritical) {
      throw InvalidArgument(fmt::format(
          "dem: time.step = {:.6g} s is above the critical step {:.6g} s (√(m/k) over balls and "
          "bonds); use a smaller step or --allow-supercritical",
          options_.time_step, dt_crit_));
    }
    dt_ = options_.time_step;
  } else {
    dt_ = options_.safety_factor * dt_crit_;
  }
  if (!(dt_ > 0) || !std::isfinite(dt_)) {
    throw InvalidArgument(fmt::format("dem: no usable time step (critical step {} s)", dt_crit_));
  }

  // Forces at t = 0 with no increments (dt = 0), so the first half kick uses real forces.
  const double dt = dt_;
  dt_ = 0;
  const bool energy = options_.track_energy;
  options_.track_energy = false;
  WallPass();
  if (contact_.model == ContactModel::kLinear) {
    PairPass<ContactModel::kLinear, false>();
  } else {
    PairPass<ContactModel::kHertzMindlin, false>();
  }
  if (!bi_.empty()) BondPass<false>();
  GatherIntegrate<false>(false);
  options_.track_energy = energy;
  dt_ = dt;

  acc_energy_ = Energy{};
  const Energy e0 = ComputeEnergy();
  energy_in_ = e0.kinetic + e0.contact_strain + e0.bond_strain;
  initialized_ = true;
  SaveGood();
  LogDebug("{} balls, {} bonds, {} walls, critical step {:.4g} s, step {:.4g} s", n, nb,
           planes_.size() + cylinders_.size(), dt_crit_, dt_);
}

void Engine::BuildBondGather() {
  // Each bond goes to its pair in the Verlet list (ball i's row, sorted by j; bonds have
  // i < j), or, when its balls are too far apart to be listed, to the orphan list that the
  // bond pass and the bond gather cover.
  const size_t n = x_.size();
  const size_t np = pi_.size();
  // Per pair: its ball j lies in another slab (the pair passes read this instead of slab_of_[j]
  // per lane; 8 bytes of padding for vector loads).
  pcross_.assign(np + 8, 0);
  for (size_t sl = 0; sl + 1 < slab_row_.size(); ++sl) {
    for (uint32_t p = row_[slab_row_[sl]]; p < row_[slab_row_[sl + 1]]; ++p) {
      pcross_[p] = slab_of_[pj_[p]] != sl;
    }
  }
  // In b order (the first of duplicate bonds gets the pair; orphans in b order, so the bond
  // gather adds them in b order); pbond_ and orphan_ hold slots. A broken bond keeps its pair
  // (a duplicate after it stays an orphan, as before) but its pair's pbond_ is kNoBond: only
  // intact bonds are linked, so the passes take a pair's bond from pbond_ alone (and set it to
  // kNoBond when the bond breaks).
  constexpr uint32_t kBroken = kNoBond - 1;
  pbond_.assign(bi_.empty() ? 0 : np, kNoBond);
  orphan_.clear();
  for (size_t b = 0; b < bi_.size(); ++b) {
    const uint32_t i = bi_[b], j = bj_[b];
    // Row of ball i (its pairs, sorted by j).
    const size_t lo = row_[row_of_[i]], hi = row_[row_of_[i] + 1];
    const auto it = std::lower_bound(pj_.begin() + lo, pj_.begin() + hi, j);
    const size_t p = static_cast<size_t>(it - pj_.begin());
    if (p < hi && pj_[p] == j && pbond_[p] == kNoBond) {
      pbond_[p] = bstate_[bslot_[b]] == 0 ? bslot_[b] : kBroken;
    } else {
      orphan_.push_back(bslot_[b]);
    }
  }
  for (uint32_t& s : pbond_) s = s == kBroken ? kNoBond : s;
  bgather_off_.assign(n + 1, 0);
  for (uint32_t s : orphan_) {
    ++bgather_off_[bi_[bpub_[s]] + 1];
    ++bgather_off_[bj_[bpub_[s]] + 1];
  }
  for (size_t i = 0; i < n; ++i) bgather_off_[i + 1] += bgather_off_[i];
  bgather_idx_.resize(bgather_off_[n]);
  std::vector<uint32_t> cursor(bgather_off_.begin(), bgather_off_.end() - 1);
  for (uint32_t s : orphan_) {
    bgather_idx_[cursor[bi_[bpub_[s]]]++] = s << 1;
    bgather_idx_[cursor[bj_[bpub_[s]]]++] = (s << 1) | 1;
  }
}

// The candidate scan of BuildNeighbors over cell-ordered slots [s0, s1): writes to out, in slot
// order, each j = by_cell[s] with j > i and (x_s − x_i)² < (r_i + r_s + skin)², the same
// expressions as the scalar scan (Norm2 of the difference, left to right; no FMA), eight slots
// per instruction; returns how many. out must have room for the count plus eight (each
// store writes eight lanes). Masked loads read no slot outside [s0, s1).
#if CT2DEM_DEM_X86
#pragma GCC push_options
#pragma GCC target("avx512f,avx512dq,avx512vl,avx512bw,popcnt")
#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wmaybe-uninitialized"
#pragma GCC diagnostic ignored "-Wuninitialized"
namespace {
size_t ScanCandidatesAvx512(const uint32_t* by_cell, const double* xs, const double* ys,
                            const double* zs, const double* rc, uint32_t i, const Vec3& xi,
                            double ri, double skin, uint32_t s0, uint32_t s1, uint32_t* out) {
  const __m256i vi = _mm256_set1_epi32(static_cast<int>(i));
  const __m512d px = _mm512_set1_pd(xi.x), py = _mm512_set1_pd(xi.y), pz = _mm512_set1_pd(xi.z);
  const __m512d vr = _mm512_set1_pd(ri), vskin = _mm512_set1_pd(skin);
  size_t count = 0;
  for (uint32_t s = s0; s < s1; s += 8) {
    const __mmask8 in =
        s1 - s >= 8 ? static_cast<__mmask8>(0xff) : static_cast<__mmask8>((1u << (s1 - s)) - 1);
    const __m256i j = _mm256_maskz_loadu_epi32(in, by_cell + s);
    const __mmask8 after = _mm256_mask_cmpgt_epu32_mask(in, j, vi);
    if (after == 0) continue;
    const __m512d dx = _mm512_sub_pd(_mm512_maskz_loadu_pd(after, xs + s), px);
    const __m512d dy = _mm512_sub_pd(_mm512_maskz_loadu_pd(after, ys + s), py);
    const __m512d dz = _mm512_sub_pd(_mm512_maskz_loadu_pd(after, zs + s), pz);
    const __m512d d2 = _mm512_add_pd(_mm512_add_pd(_mm512_mul_pd(dx, dx), _mm512_mul_pd(dy, dy)),
                                     _mm512_mul_pd(dz, dz));
    const __m512d cut =
        _mm512_add_pd(_mm512_add_pd(vr, _mm512_maskz_loadu_pd(after, rc + s)), vskin);
    const __mmask8 near = _mm512_mask_cmp_pd_mask(after, d2, _mm512_mul_pd(cut, cut), _CMP_LT_OQ);
    // Register compress (the memory form is slow on this CPU), then a plain store.
    _mm256_storeu_si256(reinterpret_cast<__m256i*>(out + count),
                        _mm256_maskz_compress_epi32(near, j));
    count += static_cast<size_t>(__builtin_popcount(near));
  }
  return count;
}
}  // namespace
#pragma GCC diagnostic pop
#pragma GCC pop_options
#else
namespace {
size_t ScanCandidatesAvx512(const uint32_t*, const double*, const double*, const double*,
                            const double*, uint32_t, const Vec3&, double, double, uint32_t,
                            uint32_t, uint32_t*) {
  return 0;
}
}  // namespace
#endif

void Engine::BuildNeighbors() {
  const size_t n = x_.size();
  ++rebuilds_;
  // Shear history of the old list, for carrying over: the old rows (ball i's pairs, sorted by
  // j). Ball storage is never permuted between rebuilds, so (i, j) names the same pair of
  // stable ids (pkey_) in the old and the new list; a search in i's old row replaces a search
  // over all old pairs (a future re-ordering or migration would go through pkey_).
  // The old arrays are swapped into kept buffers (not freed): a rebuild then reuses the memory
  // of the one before and takes no page faults (which cost ~20 µs each in this VM).
  NeighborScratch& sc = scratch_;
  std::swap(sc.old_row, row_);
  std::swap(sc.old_row_of, row_of_);
  std::swap(sc.old_pj, pj_);
  std::swap(sc.old_shear, pshear_);
  std::swap(sc.old_pc, pc_);
  const std::vector<uint32_t>&old_row = sc.old_row, &old_row_of = sc.old_row_of,
        &old_pj = sc.old_pj;
  const std::vector<Vec3>& old_shear = sc.old_shear;
  const bool have_old = old_row.size() == n + 1 && old_row_of.size() == n &&
                        old_row[n] == old_pj.size() && old_shear.size() == old_pj.size() &&
                        !old_pj.empty();

  // pi_, pj_ and pshear_ are not cleared: every element is written below (no zero-fill pass).
  // One slab and one row per ball until the cell sort below (n ≤ 1).
  order_.resize(n);
  std::iota(order_.begin(), order_.end(), 0u);
  row_.assign(n + 1, 0);
  row_of_.resize(n);
  slab_of_.assign(n, 0);
  slab_row_ = {0, static_cast<uint32_t>(n)};
  if (n > 1) {
    Vec3 lo = x_[0], hi = x_[0];
    double rmax = 0;
    for (size_t i = 0; i < n; ++i) {
      for (int k = 0; k < 3; ++k) {
        lo[k] = std::min(lo[k], x_[i][k]);
        hi[k] = std::max(hi[k], x_[i][k]);
      }
      rmax = std::max(rmax, r_[i]);
    }
    if (!Finite(lo) || !Finite(hi)) {
      // A diverged run reaches the list rebuild before the periodic check.
      size_t bad = 0;
      while (bad < n && Finite(x_[bad])) ++bad;
      const int64_t bad_step = step_;
      RestoreGood();
      throw NumericalError(fmt::format(
          "dem: step {}: ball {}: position is not finite (time step {:.4g} s, critical {:.4g} s); "
          "state restored to step {}",
          bad_step, bad < n ? id_[bad] : 0, dt_, dt_crit_, step_));
    }
    double cell = 2 * rmax + skin_;
    std::array<int64_t, 3> dims{};
    for (;;) {
      double total = 1;
      for (int k = 0; k < 3; ++k) total *= std::floor((hi[k] - lo[k]) / cell) + 1;
      // Balls flung far away must not make the grid huge.
      if (total <= static_cast<double>(8 * n + 64)) break;
      cell *= 1.5;
    }
    for (int k = 0; k < 3; ++k) dims[k] = static_cast<int64_t>((hi[k] - lo[k]) / cell) + 1;
    // Cells are numbered with the longest axis slowest, so cell order is slab order.
    int ax[3] = {0, 1, 2};
    for (int k = 1; k < 3; ++k) {
      if (hi[k] - lo[k] > hi[ax[0]] - lo[ax[0]]) ax[0] = k;
    }
    ax[1] = ax[0] == 0 ? 1 : 0;
    ax[2] = ax[0] == 2 ? 1 : 2;
    const int64_t d0 = dims[ax[0]], d1 = dims[ax[1]], d2 = dims[ax[2]];
    const int64_t ncell = d0 * d1 * d2;
    std::vector<uint32_t>&cell_of = sc.cell_of, &start = sc.start, &by_cell = sc.by_cell;
    cell_of.resize(n);
    start.assign(ncell + 1, 0);
    by_cell.resize(n);
    for (size_t i = 0; i < n; ++i) {
      int64_t c[3];
      for (int k = 0; k < 3; ++k) {
        c[k] = std::clamp<int64_t>(static_cast<int64_t>((x_[i][k] - lo[k]) / cell), 0, dims[k] - 1);
      }
      cell_of[i] = static_cast<uint32_t>((c[ax[0]] * d1 + c[ax[1]]) * d2 + c[ax[2]]);
      ++start[cell_of[i] + 1];
    }
    for (int64_t c = 0; c < ncell; ++c) start[c + 1] += start[c];
    {
      std::vector<uint32_t> cur(start.begin(), start.end() - 1);
      for (size_t i = 0; i < n; ++i) by_cell[cur[cell_of[i]]++] = static_cast<uint32_t>(i);
    }
    // Slabs: contiguous ranges of ball indices (rows in index order, as the bond records): a
    // slab is a compact region when indices are spatially local (lattices, agglomerates added
    // one after the other; a space-filling-curve order of the balls would make it so for any
    // input), and any order stays correct, only with more pairs gathered.
    const size_t ns = NumSlabs(n);
    slab_row_.resize(ns + 1);
    for (size_t t = 0; t <= ns; ++t) slab_row_[t] = static_cast<uint32_t>(t * n / ns);
    for (size_t t = 0; t < ns; ++t) {
      for (uint32_t i = slab_row_[t]; i < slab_row_[t + 1]; ++i)
        slab_of_[i] = static_cast<uint16_t>(t);
    }
    // Cell-ordered copies of the positions (by component) and radii: a cell's candidates are
    // contiguous.
    std::vector<double>&xs = sc.xs, &ys = sc.ys, &zs = sc.zs, &rc = sc.rc;
    xs.resize(n);
    ys.resize(n);
    zs.resize(n);
    rc.resize(n);
    for (size_t s = 0; s < n; ++s) {
      const uint32_t i = by_cell[s];
      xs[s] = x_[i].x;
      ys[s] = x_[i].y;
      zs[s] = x_[i].z;
      rc[s] = r_[i];
    }
    const double skin = skin_;
    const bool avx512 = simd_ >= 2 && CT2DEM_DEM_X86;
    // Appends ball q's row: the j > i of the 27 cells around i's whose distance is below
    // r_i + r_j + skin, in cell order (sorted by the caller). The AVX-512 scan tests eight
    // candidates per instruction with the same operations (the same pairs are found).
    auto visit = [&](size_t q, std::vector<uint32_t>& out) {
      const uint32_t i = order_[q];
      const uint32_t c = cell_of[i];
      const Vec3 xi = x_[i];
      const double ri = r_[i];
      const int64_t c2 = c % d2, c1 = (c / d2) % d1, c0 = c / (d1 * d2);
      const int64_t x_lo = std::max<int64_t>(c2 - 1, 0), x_hi = std::min<int64_t>(c2 + 1, d2 - 1);
      // The cells x_lo..x_hi of one (z, y) line are consecutive: one range of by_cell.
      uint32_t lines[9][2];
      int nlines = 0;
      uint32_t candidates = 0;
      for (int64_t z = std::max<int64_t>(c0 - 1, 0); z <= std::min<int64_t>(c0 + 1, d0 - 1); ++z) {
        for (int64_t y = std::max<int64_t>(c1 - 1, 0); y <= std::min<int64_t>(c1 + 1, d1 - 1);
             ++y) {
          const int64_t line = (z * d1 + y) * d2;
          lines[nlines][0] = start[line + x_lo];
          lines[nlines][1] = start[line + x_hi + 1];
          candidates += lines[nlines][1] - lines[nlines][0];
          ++nlines;
        }
      }
      const size_t before = out.size();
      if (avx512) {
        out.resize(before + candidates + 8);  // the vector stores write eight lanes
        size_t found = before;
        for (int l = 0; l < nlines; ++l) {
          found +=
              ScanCandidatesAvx512(by_cell.data(), xs.data(), ys.data(), zs.data(), rc.data(), i,
                                   xi, ri, skin, lines[l][0], lines[l][1], out.data() + found);
        }
        out.resize(found);
        return;
      }
      for (int l = 0; l < nlines; ++l) {
        for (uint32_t s = lines[l][0]; s < lines[l][1]; ++s) {
          const uint32_t j = by_cell[s];
          if (j <= i) continue;
          const double cut = ri + rc[s] + skin;
          const Vec3 d{xs[s] - xi.x, ys[s] - xi.y, zs[s] - xi.z};
          if (Norm2(d) < cut * cut) out.push_back(j);
        }
      }
    };
    // One pass over rows in blocks, each block into its own buffer (rows sorted by j: the list
    // does not depend on the thread count or on the schedule), then the blocks are copied.
    constexpr size_t kRowBlock = 512;
    const size_t nrb = (n + kRowBlock - 1) / kRowBlock;
    std::vector<std::vector<uint32_t>>& found = sc.found;
    found.resize(nrb);
#pragma omp parallel for schedule(dynamic, 1) if (n > kBlock)
    for (size_t b = 0; b < nrb; ++b) {
      std::vector<uint32_t>& out = found[b];
      out.clear();
      out.reserve(16 * kRowBlock);
      for (size_t q = b * kRowBlock; q < std::min(n, (b + 1) * kRowBlock); ++q) {
        const size_t before = out.size();
        visit(q, out);
        std::sort(out.begin() + static_cast<std::ptrdiff_t>(before), out.end());
        row_[q + 1] = static_cast<uint32_t>(out.size() - before);
      }
    }
    for (size_t q = 0; q < n; ++q) row_[q + 1] += row_[q];
    pi_.resize(row_[n]);
    pj_.resize(row_[n]);
#pragma omp parallel for schedule(static) if (n > kBlock)
    for (size_t b = 0; b < nrb; ++b) {
      const size_t q0 = b * kRowBlock, q1 = std::min(n, (b + 1) * kRowBlock);
      std::copy(found[b].begin(), found[b].end(), pj_.begin() + row_[q0]);
      for (size_t q = q0; q < q1; ++q) {
        std::fill(pi_.begin() + row_[q], pi_.begin() + row_[q + 1], order_[q]);
      }
    }
  }
  if (n <= 1) {
    pi_.clear();
    pj_.clear();
  }
  for (size_t q = 0; q < n; ++q) row_of_[order_[q]] = static_cast<uint32_t>(q);
  const size_t np = pi_.size();
  pkey_.resize(np);
  pshear_.resize(np);  // each element set by the merge below (found: old history, else 0)
  pfn_.resize(np);
  pc_.resize(np);
  const double lin_mod = contact_.modulus * M_PI, inv_kappa = 1.0 / contact_.stiffness_ratio;
  const double beta = linear_beta_, alpha = hertz_alpha_;
  const double e_star = contact_.modulus / (2 * (1 - contact_.poisson * contact_.poisson));
  const bool linear = contact_.model == ContactModel::kLinear;
  // Per row: the new row and ball i's old row are both sorted by j, so one merge walk finds
  // each pair's old slot; a pair found there takes its shear history and its constants (which
  // depend only on radii and masses, fixed after Initialize: the same numbers as computed).
  const std::vector<PairConst>& old_pc = sc.old_pc;
  const bool have_old_pc = have_old && old_pc.size() == old_pj.size();
#pragma omp parallel for schedule(static) if (n > kBlock)
  for (size_t q = 0; q < n; ++q) {
    const uint32_t i = order_[q];
    uint32_t o = 0, oe = 0;
    if (have_old) {
      o = old_row[old_row_of[i]];
      oe = old_row[old_row_of[i] + 1];
    }
    for (uint32_t p = row_[q]; p < row_[q + 1]; ++p) {
      const uint32_t j = pj_[p];
      const uint64_t a = id_[i], b = id_[j];
      pkey_[p] = a < b ? (a << 32) | b : (b << 32) | a;
      while (o < oe && old_pj[o] < j) ++o;
      const bool found = o < oe && old_pj[o] == j;
      pshear_[p] = found ? old_shear[o] : Vec3{};
      pfn_[p] = 0;
      PairConst& k = pc_[p];
      if (found && have_old_pc) {
        k = old_pc[o];
        continue;
      }
      // The contact constants of the pair (the same expressions the pass used to evaluate).
      const double rs = r_[i] + r_[j];
      const double mstar = 1.0 / (inv_m_[i] + inv_m_[j]);
      if (linear) {
        const double rmin = std::min(r_[i], r_[j]);
        k.a = lin_mod * rmin * rmin / rs;
        k.b = k.a * inv_kappa;
        k.c = beta > 0 ? 2 * beta * std::sqrt(mstar * k.a) : 0;
        k.d = beta > 0 ? 2 * beta * std::sqrt(mstar * k.b) : 0;
      } else {
        const double rstar = r_[i] * r_[j] / rs;
        const double kh = 4.0 / 3.0 * e_star * std::sqrt(rstar);
        k.a = rstar;
        k.b = mstar;
        k.c = alpha > 0 ? alpha * std::sqrt(mstar * kh) : 0;
        k.d = 0;
      }
    }
  }
  // Cross-slab pairs: one output slot each, in list order; ball j gathers its slots.
  const size_t ns = slab_row_.size() - 1;
  slab_cross_.assign(ns + 1, 0);
  gather_off_.assign(n + 1, 0);
  uint32_t slots = 0;
  for (size_t s = 0; s < ns; ++s) {
    slab_cross_[s] = slots;
    for (uint32_t p = row_[slab_row_[s]]; p < row_[slab_row_[s + 1]]; ++p) {
      if (slab_of_[pj_[p]] != s) {
        ++slots;
        ++gather_off_[pj_[p] + 1];
      }
    }
  }
  slab_cross_[ns] = slots;
  for (size_t i = 0; i < n; ++i) gather_off_[i + 1] += gather_off_[i];
  gather_idx_.resize(slots);
  gather_ball_.resize(slots);
  cross_out_.resize(slots);
  {
    std::vector<uint32_t> cur(gather_off_.begin(), gather_off_.end() - 1);
    uint32_t slot = 0;
    for (size_t s = 0; s < ns; ++s) {
      for (uint32_t p = row_[slab_row_[s]]; p < row_[slab_row_[s + 1]]; ++p) {
        if (slab_of_[pj_[p]] != s) {
          const uint32_t k = cur[pj_[p]]++;
          gather_idx_[k] = slot++;
          gather_ball_[k] = pj_[p];
        }
      }
    }
  }

  // Wall candidate lists (balls within the skin), carrying shear history by ball id.
  auto rebuild_list = [&](WallList& list, auto&& distance) {
    std::vector<std::pair<uint32_t, Vec3>> hist;
    for (size_t k = 0; k < list.ball.size(); ++k) {
      if (Norm2(list.shear[k]) != 0) hist.emplace_back(id_[list.ball[k]], list.shear[k]);
    }
    std::sort(hist.begin(), hist.end(),
              [](const auto& a, const auto& b) { return a.first < b.first; });
    list.ball.clear();
    for (size_t i = 0; i < n; ++i) {
      if (distance(i) < r_[i] + skin_) list.ball.push_back(static_cast<uint32_t>(i));
    }
    list.shear.assign(list.ball.size(), {});
    list.force.assign(list.ball.size(), {});
    list.fn.assign(list.ball.size(), 0);
    list.fe.assign(list.ball.size(), 0);
    list.ks.assign(list.ball.size(), 0);
    list.linear.clear();  // the wall pass computes them for the new list
    for (size_t k = 0; k < list.ball.size(); ++k) {
      auto it = std::lower_bound(hist.begin(), hist.end(), id_[list.ball[k]],
                                 [](const auto& e, uint32_t key) { return e.first < key; });
      if (it != hist.end() && it->first == id_[list.ball[k]]) list.shear[k] = it->second;
    }
  };
  for (size_t k = 0; k < planes_.size(); ++k) {
    const PlaneWall& w = planes_[k];
    rebuild_list(plane_lists_[k], [&](size_t i) { return Dot(x_[i] - w.point, w.normal); });
  }
  for (size_t k = 0; k < cylinders_.size(); ++k) {
    const CylinderWall& c = cylinders_[k];
    rebuild_list(cyl_lists_[k], [&](size_t i) {
      const Vec3 rel = x_[i] - c.point;
      return c.radius - Norm(rel - Dot(rel, c.axis) * c.axis);
    });
  }
  if (bstate_.size() == bi_.size()) BuildBondGather();
  x_build_ = x_;
  plane_build_.resize(planes_.size());
  for (size_t k = 0; k < planes_.size(); ++k) plane_build_[k] = planes_[k].point;
}

// --- time step ---

double Engine::WallContactStiffness(double r, double m, double& ks, double factor) const {
  if (contact_.model == ContactModel::kLinear) {
    const double kn = factor * contact_.modulus * M_PI * r;  // A = π r², L = r
    ks = kn / contact_.stiffness_ratio;
    return kn;
  }
  const double e_star = contact_.modulus / (1 - contact_.poisson * contact_.poisson);
  const double g = contact_.modulus / (2 * (1 + contact_.poisson));
  const double g_star = g / (2 - contact_.poisson);
  const double delta = options_.hertz_reference_overlap * r;
  ks = factor * 8 * g_star * std::sqrt(r * delta);
  return factor * 2 * e_star * std::sqrt(r * delta);
}

double Engine::ComputeCriticalTimeStep() const {
  const size_t n = num_owned_;
  std::vector<double> kt(x_.size(), 0), kr(x_.size(), 0);
  const double nu = contact_.poisson;
  const double e_star = contact_.modulus / (2 * (1 - nu * nu));
  const double g_star = contact_.modulus / (2 * (1 + nu)) / (2 * (2 - nu));
  // Stiffness of a ball–ball contact at the larger of the current and the reference overlap.
  auto contact_k = [&](uint32_t i, uint32_t j, double delta, double& ks) {
    if (contact_.model == ContactModel::kLinear) {
      const double rmin = std::min(r_[i], r_[j]);
      const double kn = contact_.modulus * M_PI * rmin * rmin / (r_[i] + r_[j]);
      ks = kn / contact_.stiffness_ratio;
      return kn;
    }
    const double rs = r_[i] * r_[j] / (r_[i] + r_[j]);
    const double d = std::max(delta, options_.hertz_reference_overlap * rs);
    ks = 8 * g_star * std::sqrt(rs * d);
    return 2 * e_star * std::sqrt(rs * d);
  };
  auto add = [&](uint32_t i, double kn, double ks, double arm) {
    kt[i] += kn + ks;
    kr[i] += ks * arm * arm;
  };
  // Bonded neighbours also touch: their contact law is counted with the bond.
  for (size_t b = 0; b < bi_.size(); ++b) {
    if (bstate_[BondSlot(b)] != 0) continue;
    const uint32_t i = bi_[b], j = bj_[b];
    double ks = 0;
    const double kn = contact_k(i, j, 0, ks);
    const BondConst c = LoadBondConst(BondSlot(b));
    add(i, kn + c.kn_a, ks + c.ks_a, r_[i]);
    add(j, kn + c.kn_a, ks + c.ks_a, r_[j]);
    kr[i] += c.kn_i + c.ks_j;
    kr[j] += c.kn_i + c.ks_j;
  }
  for (size_t p = 0; p < pi_.size(); ++p) {
    const uint32_t i = pi_[p], j = pj_[p];
    const double delta = r_[i] + r_[j] - Norm(x_[j] - x_[i]);
    if (delta <= 0) continue;
    double ks = 0;
    const double kn = contact_k(i, j, delta, ks);
    add(i, kn, ks, r_[i]);
    add(j, kn, ks, r_[j]);
  }
  // Walls count for the balls touching them or about to (gap < r/10), independent of the skin.
  auto add_wall = [&](uint32_t i, double distance, double factor) {
    if (distance - r_[i] > 0.1 * r_[i]) return;
    double ks = 0;
    const double kn = WallContactStiffness(r_[i], m_[i], ks, factor);
    add(i, kn, ks, r_[i]);
  };
  for (size_t k = 0; k < planes_.size(); ++k) {
    for (uint32_t i : plane_lists_[k].ball) {
      add_wall(i, Dot(x_[i] - planes_[k].point, planes_[k].normal), planes_[k].stiffness_factor);
    }
  }
  for (size_t k = 0; k < cylinders_.size(); ++k) {
    const CylinderWall& c = cylinders_[k];
    for (uint32_t i : cyl_lists_[k].ball) {
      const Vec3 rel = x_[i] - c.point;
      add_wall(i, c.radius - Norm(rel - Dot(rel, c.axis) * c.axis), c.stiffness_factor);
    }
  }
  double dt = std::numeric_limits<double>::infinity();
  for (size_t i = 0; i < n; ++i) {
    if (kt[i] == 0) {
      // A free ball: use one contact with an equal ball, so a step exists.
      double ks = 0;
      const double kn = contact_k(static_cast<uint32_t>(i), static_cast<uint32_t>(i), 0, ks);
      add(static_cast<uint32_t>(i), kn, ks, r_[i]);
    }
    dt = std::min(dt, std::sqrt(1.0 / (inv_m_[i] * kt[i])));
    if (kr[i] > 0) dt = std::min(dt, std::sqrt(1.0 / (inv_i_[i] * kr[i])));
  }
  return dt;
}

// --- force passes ---

void Engine::WallPass() {
  const double dt = dt_;
  const double beta = linear_beta_, alpha = hertz_alpha_;
  const bool linear = contact_.model == ContactModel::kLinear;
  const double nu = contact_.poisson;
  const bool energy = options_.track_energy;
  // Plane walls of the linear model without energy accounting: eight entries at a time in
  // AVX-512 when the CPU has it (PlaneWallBlockAvx512, the same results).
  const bool plane_avx512 = linear && !energy && simd_ >= 2 && CT2DEM_DEM_X86;
  auto run = [&](WallList& list, double mu, double factor, const PlaneWall* plane, auto&& geometry,
                 Vec3& total, double& normal_sum) {
    const double modulus = factor * contact_.modulus;
    const double e_star = modulus / (1 - nu * nu);
    const double g_star = modulus / (2 * (1 + nu)) / (2 - nu);
    const size_t nl = list.ball.size();
    const size_t nbk = NumBlocks(nl);
    std::vector<double> fric(energy ? nbk : 0), visc(energy ? nbk : 0);
    if (linear && (list.linear.size() != nl || list.linear_factor != factor)) {
      list.linear.resize(nl);
      list.linear_factor = factor;
      for (size_t k = 0; k < nl; ++k) {
        const uint32_t i = list.ball[k];
        const double mass = 1.0 / inv_m_[i];
        const double kn = modulus * M_PI * r_[i];
        const double ks = kn / contact_.stiffness_ratio;
        list.linear[k] = {kn, ks, beta > 0 ? 2 * beta * std::sqrt(mass * kn) : 0,
                          beta > 0 ? 2 * beta * std::sqrt(mass * ks) : 0};
      }
    }
#pragma omp parallel for schedule(static) if (nbk > 1)
    for (size_t blk = 0; blk < nbk; ++blk) {
      double e_fric = 0, e_visc = 0;
      const size_t end = std::min(nl, (blk + 1) * kBlock);
      if (plane != nullptr && plane_avx512) {
        PlaneWallBlockAvx512(list, blk * kBlock, end, *plane, mu, dt);
        continue;
      }
      for (size_t k = blk * kBlock; k < end; ++k) {
        const uint32_t i = list.ball[k];
        Vec3 n, vw;
        const double d = geometry(i, n, vw);
        const double delta = r_[i] - d;
        if (delta <= 0) {
          list.shear[k] = {};
          list.force[k] = {};
          list.fn[k] = 0;
          list.fe[k] = 0;
          continue;
        }
        const Vec3 arm = -d * n;
        const Vec3 vrel = v_[i] + Cross(w_[i], arm) - vw;
        const double vn = Dot(vrel, n);
        const Vec3 vs = vrel - vn * n;
        double fne, kn, ks, cn, cs;
        if (linear) {
          kn = list.linear[k][0];
          ks = list.linear[k][1];
          cn = list.linear[k][2];
          cs = list.linear[k][3];
          fne = kn * delta;
        } else {
          const double mass = 1.0 / inv_m_[i];
          const double srd = std::sqrt(r_[i] * delta);
          const double kh = 4.0 / 3.0 * e_star * std::sqrt(r_[i]);
          fne = 4.0 / 3.0 * e_star * srd * delta;
          ks = 8 * g_star * srd;
          cn = alpha > 0 ? alpha * std::sqrt(mass * kh) * std::sqrt(std::sqrt(delta)) : 0;
          cs = alpha > 0 ? alpha * std::sqrt(2.0 / 3.0 * mass * ks) : 0;
        }
        Vec3 fs = ToPlane(list.shear[k], n) - ks * dt * vs;
        const double lim = mu * fne;
        const double fs_mag = Norm(fs);
        bool sliding = false;
        if (fs_mag > lim) {
          // Friction work as for ball–ball contacts (derivation in PairPass), T = fs the trial:
          // (|T| − lim)(|T| + lim + k_s dt v_s·T/|T|)/(2 k_s).
          if (energy && ks > 0) {
            e_fric += (fs_mag - lim) * (fs_mag + lim + ks * dt * Dot(vs, fs) / fs_mag) / (2 * ks);
          }
          fs = fs_mag > 0 ? fs * (lim / fs_mag) : Vec3{};
          sliding = true;
        }
        list.shear[k] = fs;
        const Vec3 fs_total = sliding ? fs : fs - cs * vs;
        const double fn_total = fne - cn * vn;
        if (energy) e_visc += (cn * vn * vn + (sliding ? 0 : cs * Norm2(vs))) * dt;
        const Vec3 force = fn_total * n + fs_total;
        list.force[k] = force;
        list.fn[k] = fn_total;
        list.fe[k] = fne;
        list.ks[k] = ks;
        acc_f_[i] += force;
        acc_t_[i] += Cross(arm, fs_total);
      }
      if (energy) {
        fric[blk] = e_fric;
        visc[blk] = e_visc;
      }
    }
    Vec3 sum;
    double nsum = 0;
    for (size_t k = 0; k < nl; ++k) {
      sum -= list.force[k];
      nsum += list.fn[k];
    }
    total = sum;
    normal_sum = nsum;
    if (energy) {
      for (size_t b = 0; b < nbk; ++b) {
        acc_energy_.friction += fric[b];
        acc_energy_.viscous += visc[b];
      }
    }
  };
  for (size_t k = 0; k < planes_.size(); ++k) {
    const PlaneWall& w = planes_[k];
    const double mu = w.friction >= 0 ? w.friction : contact_.friction;
    double nsum = 0;
    const Vec3 f_last = plane_force_[k];  // for the boundary work below
    run(
        plane_lists_[k], mu, w.stiffness_factor, &w,
        [&](uint32_t i, Vec3& n, Vec3& vw) {
          n = w.normal;
          vw = w.velocity;
          return Dot(x_[i] - w.point, w.normal);
        },
        plane_force_[k], nsum);
    // Boundary work: the trapezoid of the wall's force over its move dt·velocity this step,
    // from last step's force (at the old position) to this one's, as velocity Verlet does
    // for the balls (the stored contact energy changes by −½ (F_old + F_new)·(Δx − Δw) to
    // second order). The end-of-step force alone was off by ½ (F_new − F_old)·Δw a step.
    acc_energy_.boundary_work += -Dot(0.5 * (f_last + plane_force_[k]), w.velocity) * dt;
  }
  for (size_t k = 0; k < cylinders_.size(); ++k) {
    const CylinderWall& c = cylinders_[k];
    const double mu = c.friction >= 0 ? c.friction : contact_.friction;
    run(
        cyl_lists_[k], mu, c.stiffness_factor, nullptr,
        [&](uint32_t i, Vec3& n, Vec3& vw) {
          const Vec3 rel = x_[i] - c.point;
          const Vec3 rho = rel - Dot(rel, c.axis) * c.axis;
          const double rr = Norm(rho);
          n = rr > 0 ? rho * (-1.0 / rr) : Vec3{1, 0, 0};
          vw = {};
          return c.radius - rr;
        },
        cyl_force_[k], cyl_normal_sum_[k]);
  }
}

// Parallel-bond update of one step (P&C 2004 eqs. 4–11; see dem/contact.h), on the geometry
// the caller computed: unit normal n (i → j), relative velocity at the contact point split into
// vn and vs, relative rotation dth = (ω_j − ω_i) dt. Returns 0 (intact; st holds the new
// forces), 1 (broken in tension) or 2 (broken in shear). Shared by the fused pair pass and the
// pass over bonds whose balls are not in the Verlet list, so both give identical numbers.
Engine::BondConst Engine::LoadBondConst(size_t s) const {
  return {BondField(kKnA)[s],    BondField(kKsA)[s],     BondField(kKnI)[s],
          BondField(kKsJ)[s],    BondField(kInvArea)[s], BondField(kROverI)[s],
          BondField(kROverJ)[s], BondField(kSigmaC)[s],  BondField(kTauC)[s]};
}
Engine::BondForce Engine::LoadBondForce(size_t s) const {
  return {BondField(kFn)[s], BondField(kMt)[s], BondVec(kFsX, s), BondVec(kMbX, s)};
}
void Engine::StoreBondForce(size_t s, const BondForce& st) {
  BondField(kFn)[s] = st.fn;
  BondField(kMt)[s] = st.mt;
  BondField(kFsX)[s] = st.fs.x;
  BondField(kFsY)[s] = st.fs.y;
  BondField(kFsZ)[s] = st.fs.z;
  BondField(kMbX)[s] = st.mb.x;
  BondField(kMbY)[s] = st.mb.y;
  BondField(kMbZ)[s] = st.mb.z;
}

inline int Engine::UpdateBond(const BondConst& c, BondForce& st, const Vec3& n, double vn,
                              const Vec3& vs, const Vec3& dth, double dt, bool breakable) {
  const double fn = st.fn + c.kn_a * vn * dt;
  const Vec3 fs = ToPlane(st.fs, n) - c.ks_a * dt * vs;
  const double dtt = Dot(dth, n);
  const Vec3 dtb = dth - dtt * n;
  const double mt = st.mt - c.ks_j * dtt;
  const Vec3 mb = ToPlane(st.mb, n) - c.kn_i * dtb;
  st = {fn, mt, fs, mb};
  if (breakable) {
    // σ ≥ σ̄c ⇔ |M̄b| R̄/Ī ≥ σ̄c − F̄n/Ā, compared squared (no sqrt).
    const double rs = c.sigma_c - fn * c.inv_area;
    if (rs <= 0 || Norm2(mb) * (c.r_over_i * c.r_over_i) >= rs * rs) return 1;
    const double rt = c.tau_c - std::abs(mt) * c.r_over_j;
    if (rt <= 0 || Norm2(fs) * (c.inv_area * c.inv_area) >= rt * rt) return 2;
  }
  return 0;
}

template <ContactModel kModel, bool kEnergy>
void Engine::PairPass() {
  const double dt = dt_;
  const double alpha = hertz_alpha_;
  const double mu = contact_.friction;
  const double nu = contact_.poisson;
  const double e_star = contact_.modulus / (2 * (1 - nu * nu));
  const double g_star = contact_.modulus / (2 * (1 + nu)) / (2 * (2 - nu));
  const size_t ns = slab_row_.size() - 1;
  if constexpr (kEnergy) block_sums_.assign(2 * ns, 0);
  // Bonds whose balls are in the Verlet list are updated here, on the pair's geometry (one
  // sqrt, one normal, one relative velocity for both laws, and one output per pair).
  const bool bonds = !pbond_.empty();
  const bool breakable = !bond_.unbreakable;
  int64_t newly_broken = 0;
#if CT2DEM_DEM_X86
  if constexpr (kModel == ContactModel::kLinear) {
    // The SIMD passes (ChoosePairKernel: AVX-512 for every linear scene, AVX2 only with bonds).
    const PairKernel kernel = ChoosePairKernel();
    if (kernel != PairKernel::kScalar) {
#pragma omp parallel for schedule(static) reduction(+ : newly_broken) if (ns > 1)
      for (size_t sl = 0; sl < ns; ++sl) {
        if (kernel == PairKernel::kAvx512) {
          newly_broken += bonds ? PairSlabAvx512<true, kEnergy>(sl, dt, mu, breakable)
                                : PairSlabAvx512<false, kEnergy>(sl, dt, mu, breakable);
        } else {
          newly_broken += PairSlabAvx2<true, kEnergy>(sl, dt, mu, breakable);
        }
      }
      if constexpr (kEnergy) {
        for (size_t b = 0; b < ns; ++b) {
          acc_energy_.friction += block_sums_[2 * b];
          acc_energy_.viscous += block_sums_[2 * b + 1];
        }
      }
      if (newly_broken > 0) FinishBreaks();
      return;
    }
  }
#endif
  // One slab per iteration: its thread adds into the accumulators of the slab's balls only;
  // pairs reaching into another slab write the j side into their output slot.
#pragma omp parallel for schedule(static) reduction(+ : newly_broken) if (ns > 1)
  for (size_t sl = 0; sl < ns; ++sl) {
    double e_fric = 0, e_visc = 0;
    uint32_t slot = slab_cross_[sl];
    for (uint32_t q = slab_row_[sl]; q < slab_row_[sl + 1]; ++q) {
      const uint32_t pb = row_[q], pe = row_[q + 1];
      if (pb == pe) continue;
      const uint32_t i = order_[q];
      const Vec3 xi = x_[i], vi = v_[i], wi = w_[i];
      const double ri = r_[i];
      // Ball i's sums stay in registers over its row: the same additions, in the same order,
      // as adding each pair into acc_f_[i] (no other pair of the row touches ball i).
      Vec3 fi = acc_f_[i], ti_sum = acc_t_[i];
      for (uint32_t p = pb; p < pe; ++p) {
        const uint32_t j = pj_[p];
        const bool cross = slab_of_[j] != sl;
        const uint32_t b = bonds ? pbond_[p] : kNoBond;
        const bool bonded = b != kNoBond && bstate_[b] == 0;
        const Vec3 d = x_[j] - xi;
        const double rj = r_[j];
        const double rs = ri + rj;
        const double dist2 = Norm2(d);
        const bool touching = dist2 < rs * rs;
        if (!touching) {
          pfn_[p] = 0;
          pshear_[p] = {};
          if (!bonded) {
            if (cross) cross_out_[slot++] = {};
            continue;
          }
        }
        const double dist = std::sqrt(dist2);
        const Vec3 n = d * (1.0 / dist);
        const double delta = rs - dist;
        const double li = ri - 0.5 * delta, lj = rj - 0.5 * delta;
        const Vec3 vrel = (v_[j] - Cross(w_[j], lj * n)) - (vi + Cross(wi, li * n));
        const double vn = Dot(vrel, n);
        const Vec3 vs = vrel - vn * n;
        Vec3 force, ti, tj;
        if (touching) {
          const PairConst& k = pc_[p];
          double fne, ks, cn, cs;
          if constexpr (kModel == ContactModel::kLinear) {
            ks = k.b;
            fne = k.a * delta;
            cn = k.c;
            cs = k.d;
          } else {
            const double srd = std::sqrt(k.a * delta);
            fne = 4.0 / 3.0 * e_star * srd * delta;
            ks = 8 * g_star * srd;
            cn = 0;
            cs = 0;
            if (alpha > 0) {
              cn = k.c * std::sqrt(std::sqrt(delta));
              cs = alpha * std::sqrt(2.0 / 3.0 * k.b * ks);
            }
          }
          Vec3 fs = ToPlane(pshear_[p], n) - ks * dt * vs;
          const double lim = mu * fne;
          const double fs2 = Norm2(fs);
          bool sliding = false;
          if (fs2 > lim * lim) {
            const double fs_mag = std::sqrt(fs2);
            // Friction work of this step, consistent with the stored shear energy |s|²/(2 k_s)
            // (ComputeEnergy) and with the work velocity Verlet does. The spring goes from s0
            // (last step's, turned into this plane by ToPlane: same |s0|, same energy) by the
            // increment −k_s du, du = v_s dt, to the trial T = s0 − k_s du, returned to
            // s1 = lim T/|T|. The work the relative motion puts into the contact over the step,
            // by the trapezoid in du (velocity Verlet's: the kinetic energy changes by the mean
            // of the forces at both ends of the step times the displacement), is
            //   W = −½ (s0 + s1)·du,
            // and the dissipation is what is not stored, D = W − (|s1|² − |s0|²)/(2 k_s); with
            // s0 = T + k_s du and s1 = lim T/|T| this is
            //   D = (|T| − lim) (|T| + lim + k_s dt v_s·T/|T|) / (2 k_s),
            // exact for the spring (a stuck step, |T| ≤ lim, gives W = ΔE: D = 0), so the
            // energy budget closes to the integrator's own O(dt²). The estimate used until
            // session 6, (|T| − lim) lim / k_s (slip distance × the end-of-step limit), is D
            // only when s0 = lim T/|T| (steady sliding at a constant normal force); where lim
            // or the slip direction changes, or at the onset of sliding, it is off by
            // (|T| − lim)(s0·T/|T| − lim)/(2 k_s), O(dt²) a step, O(dt) over a run: 0.7 % of
            // the energy at 0.1× critical and 31 % at 1.0× on radius_10 (bench/dem/STRESS.md).
            // Nor is the energy the return mapping releases, (|T|² − lim²)/(2 k_s): it takes the
            // spring as loaded elastically all the way to T, counting the triangle
            // ½ (|T| − lim)(−v_s·T/|T| dt) of work the balls did not do (measured: 20× worse).
            if constexpr (kEnergy) {
              e_fric += (fs_mag - lim) * (fs_mag + lim + ks * dt * Dot(vs, fs) / fs_mag) / (2 * ks);
            }
            fs *= lim / fs_mag;
            sliding = true;
          }
          pshear_[p] = fs;
          pfn_[p] = fne;
          const Vec3 fs_total = sliding ? fs : fs - cs * vs;
          const double fn_total = fne - cn * vn;
          if constexpr (kEnergy) e_visc += (cn * vn * vn + (sliding ? 0 : cs * Norm2(vs))) * dt;
          const Vec3 nxf = Cross(n, fs_total);
          force = fn_total * n + fs_total;
          ti = -li * nxf;
          tj = -lj * nxf;
        }
        if (bonded) {
          BondForce st = LoadBondForce(b);
          const int broke =
              UpdateBond(LoadBondConst(b), st, n, vn, vs, (w_[j] - wi) * dt, dt, breakable);
          StoreBondForce(b, st);
          if (broke != 0) {
            bstate_[b] = static_cast<uint8_t>(broke);
            bbreak_[b] = step_;
            pbond_[p] = kNoBond;
            ++newly_broken;
          } else {
            const Vec3 moment = st.mt * n + st.mb;
            const Vec3 nxf = Cross(n, st.fs);
            force += -st.fn * n + st.fs;
            ti += -li * nxf - moment;
            tj += -lj * nxf + moment;
          }
        }
        // A broken bond without contact adds zeros (exact: x + 0 = x for the sums here).
        fi -= force;
        ti_sum += ti;
        if (cross) {
          cross_out_[slot++] = {force, tj};
        } else {
          acc_f_[j] += force;
          acc_t_[j] += tj;
        }
      }
      acc_f_[i] = fi;
      acc_t_[i] = ti_sum;
    }
    if constexpr (kEnergy) {
      block_sums_[2 * sl] = e_fric;
      block_sums_[2 * sl + 1] = e_visc;
    }
  }
  if constexpr (kEnergy) {
    for (size_t b = 0; b < ns; ++b) {
      acc_energy_.friction += block_sums_[2 * b];
      acc_energy_.viscous += block_sums_[2 * b + 1];
    }
  }
  if (newly_broken > 0) FinishBreaks();
}

// --- AVX2 pair pass (linear model, with or without energy accounting) ---
//
// Four pairs per instruction: per block of 32 pairs of a slab's list, a scalar pre-pass picks
// the active ones (touching, or an intact bond); their records are loaded per lane and
// transposed into vectors (gathers, tried first, were slower than the scalar pass on this
// machine's CPU), the contact and bond laws run on all four lanes with the branches as selects,
// and the outputs go to a small buffer that a scalar loop then adds in list order, exactly as
// PairPass does. Every lane performs the IEEE operations of PairPass in the
// same order (no FMA: ct2dem_dem is compiled with -ffp-contract=off; vector add, multiply,
// divide and sqrt round as the scalar ones), and a select picks the value the scalar branch
// would have computed (never adds a zero to a force the scalar code does not add), so the two
// kernels give bit-identical results; the AVX2 one is chosen once per engine when the CPU has
// AVX2. With energy tracking the per-pair friction and dashpot work are lanes too, added to the
// slab's sums in list order; a pair that adds nothing there in PairPass adds +0 (exact).
#if CT2DEM_DEM_X86
#pragma GCC push_options
#pragma GCC target("avx2,fma")
// GCC 12 warns about the undefined first operand of the gather intrinsics' builtins (a header
// false positive, as in dem/pair_avx512.cc).
#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wmaybe-uninitialized"
namespace {

using D4 = __m256d;
struct V4 {
  D4 x, y, z;
};

inline D4 Splat(double v) { return _mm256_set1_pd(v); }
inline V4 Add4(const V4& a, const V4& b) { return {a.x + b.x, a.y + b.y, a.z + b.z}; }
inline V4 Sub4(const V4& a, const V4& b) { return {a.x - b.x, a.y - b.y, a.z - b.z}; }
// a * s, componentwise (as Vec3 * double and double * Vec3: a.x * s).
inline V4 Mul4(const V4& a, D4 s) { return {a.x * s, a.y * s, a.z * s}; }
inline D4 Dot4(const V4& a, const V4& b) { return a.x * b.x + a.y * b.y + a.z * b.z; }
inline V4 Cross4(const V4& a, const V4& b) {
  return {a.y * b.z - a.z * b.y, a.z * b.x - a.x * b.z, a.x * b.y - a.y * b.x};
}
// m ? a : b per lane (m all ones or all zeros).
inline D4 Sel(D4 m, D4 a, D4 b) { return _mm256_blendv_pd(b, a, m); }
inline V4 Sel4(D4 m, const V4& a, const V4& b) {
  return {Sel(m, a.x, b.x), Sel(m, a.y, b.y), Sel(m, a.z, b.z)};
}
inline D4 Lt(D4 a, D4 b) { return _mm256_cmp_pd(a, b, _CMP_LT_OQ); }
inline D4 Le(D4 a, D4 b) { return _mm256_cmp_pd(a, b, _CMP_LE_OQ); }
inline D4 Gt(D4 a, D4 b) { return _mm256_cmp_pd(a, b, _CMP_GT_OQ); }
inline D4 Ge(D4 a, D4 b) { return _mm256_cmp_pd(a, b, _CMP_GE_OQ); }
inline D4 Eq(D4 a, D4 b) { return _mm256_cmp_pd(a, b, _CMP_EQ_OQ); }
inline D4 Or(D4 a, D4 b) { return _mm256_or_pd(a, b); }
inline D4 And(D4 a, D4 b) { return _mm256_and_pd(a, b); }
inline D4 AndNot(D4 a, D4 b) { return _mm256_andnot_pd(a, b); }  // ~a & b
inline D4 Abs(D4 a) { return _mm256_andnot_pd(Splat(-0.0), a); }
// Element k of records of `stride` doubles at base: base[idx[l] + k] per lane l (idx already
// multiplied by the stride).
inline D4 Gather(const double* base, __m128i idx) {
  // The masked form with a zero source (the unmasked one trips GCC 12's -Wmaybe-uninitialized).
  return _mm256_mask_i32gather_pd(_mm256_setzero_pd(), base, idx,
                                  _mm256_castsi256_pd(_mm256_set1_epi64x(-1)), 8);
}

// ToPlane (above) on four lanes: every branch computed, the scalar branch's result selected.
inline V4 ToPlane4(const V4& s, const V4& n) {
  const D4 zero = _mm256_setzero_pd();
  const D4 s2 = Dot4(s, s);
  const D4 c = Dot4(s, n);
  const V4 p = Sub4(s, Mul4(n, c));
  const D4 x = c * c / s2;
  const V4 series = Mul4(p, Splat(1) + x * (Splat(0.5) + Splat(0.375) * x));
  const D4 p2 = Dot4(p, p);
  const V4 exact = Mul4(p, _mm256_sqrt_pd(s2 / p2));
  V4 r = Sel4(Eq(p2, zero), V4{zero, zero, zero}, exact);
  r = Sel4(Lt(x, Splat(1e-6)), series, r);
  return Sel4(Eq(s2, zero), s, r);
}

inline void Store4(D4 v, double* out) { _mm256_storeu_pd(out, v); }

// 4×4 transpose: rows r[l] (lane l's four consecutive doubles of a record) to columns (one
// field of the four lanes), and back (it is its own inverse). Moves only, no arithmetic.
inline void Transpose4(D4& a, D4& b, D4& c, D4& d) {
  const D4 t0 = _mm256_unpacklo_pd(a, b), t1 = _mm256_unpackhi_pd(a, b);
  const D4 t2 = _mm256_unpacklo_pd(c, d), t3 = _mm256_unpackhi_pd(c, d);
  a = _mm256_permute2f128_pd(t0, t2, 0x20);
  b = _mm256_permute2f128_pd(t1, t3, 0x20);
  c = _mm256_permute2f128_pd(t0, t2, 0x31);
  d = _mm256_permute2f128_pd(t1, t3, 0x31);
}
// The Vec3 records base[idx[l]..idx[l] + 3) of the four lanes (idx already × 3): a masked load
// of each (the fourth double is not read: no access past the array) and a transpose.
inline V4 LoadV4(const double* base, const int32_t idx[4]) {
  const __m256i m = _mm256_setr_epi64x(-1, -1, -1, 0);
  D4 a = _mm256_maskload_pd(base + idx[0], m), b = _mm256_maskload_pd(base + idx[1], m);
  D4 c = _mm256_maskload_pd(base + idx[2], m), d = _mm256_maskload_pd(base + idx[3], m);
  Transpose4(a, b, c, d);
  return {a, b, c};
}
// The same record for all four lanes.
inline V4 BroadcastV4(const double* rec) {
  return {_mm256_broadcast_sd(rec), _mm256_broadcast_sd(rec + 1), _mm256_broadcast_sd(rec + 2)};
}
// Fields [k, k + 4) of the records at rec[0..3] (record l = lane l), as four vectors.
inline void LoadFields4(const double* const rec[4], int k, D4& a, D4& b, D4& c, D4& d) {
  a = _mm256_loadu_pd(rec[0] + k);
  b = _mm256_loadu_pd(rec[1] + k);
  c = _mm256_loadu_pd(rec[2] + k);
  d = _mm256_loadu_pd(rec[3] + k);
  Transpose4(a, b, c, d);
}

}  // namespace

template <bool kBonds, bool kEnergy>
int64_t Engine::PairSlabAvx2(size_t sl, double dt, double mu, bool breakable) {
  constexpr uint32_t kChunk = 32;  // pairs per buffer (a multiple of 4)
  // force, torque on i, torque on j; with kEnergy also the pair's friction and dashpot work.
  constexpr int kRows = kEnergy ? 11 : 9;
  alignas(32) double out[kRows][kChunk];
  double e_fric = 0, e_visc = 0;
  uint8_t skip[kChunk];
  int64_t newly_broken = 0;
  uint32_t slot = slab_cross_[sl];
  const uint32_t first = row_[slab_row_[sl]], last = row_[slab_row_[sl + 1]];
  const double* X = &x_.data()->x;
  const double* V = &v_.data()->x;
  const double* W = &w_.data()->x;
  const double* R = r_.data();
  const double* SH = pshear_.empty() ? nullptr : &pshear_.data()->x;
  const double* PC = pc_.empty() ? nullptr : &pc_.data()->a;
  double* BF = bsoa_.data();  // bond fields (structure of arrays, slot order; engine.h)
  const size_t bstride = bstride_;
  static_assert(sizeof(PairConst) == 4 * sizeof(double) && sizeof(Vec3) == 3 * sizeof(double));
  const D4 zero = _mm256_setzero_pd();
  const D4 vdt = Splat(dt), vmu = Splat(mu), half = Splat(0.5);
  Vec3 scratch_shear;
  double scratch_fn = 0;
  constexpr uint32_t kNone = 0xffffffffu;
  uint32_t row_ball = kNone;  // the ball whose sums are in fi, ti_sum
  Vec3 fi, ti_sum;
  for (uint32_t c0 = first; c0 < last; c0 += kChunk) {
    const uint32_t cn = std::min(kChunk, last - c0);
    // The pairs that do anything (touching, or an intact bond), by the same test as the
    // vector code below; the others get their history cleared and are skipped.
    uint32_t act[kChunk];
    uint32_t na = 0;
    for (uint32_t o = 0; o < cn; ++o) {
      const uint32_t p = c0 + o;
      const uint32_t i = pi_[p], j = pj_[p];
      bool on = false;
      if constexpr (kBonds) {
        const uint32_t b = pbond_[p];
        on = b != kNoBond && bstate_[b] == 0;
      }
      const double rs = r_[i] + r_[j];
      on = on | (Norm2(x_[j] - x_[i]) < rs * rs);
      // Branch-free (whether a pair touches is not predictable): an active pair's history is
      // read below, so its clearing goes to a scratch slot instead.
      skip[o] = !on;
      act[na] = o;
      na += on;
      Vec3* sh = on ? &scratch_shear : &pshear_[p];
      double* fn = on ? &scratch_fn : &pfn_[p];
      *fn = 0;
      *sh = {};
    }
    for (uint32_t o = 0; o < na; o += 4) {
      const uint32_t lanes = std::min(4u, na - o);
      alignas(16) int32_t i1[4], j1[4], i3[4], j3[4], q3[4], q4[4], b1[4];
      alignas(32) int64_t valid[4], bonded[4];
      uint32_t bond[4];
      for (uint32_t l = 0; l < 4; ++l) {
        const uint32_t q = c0 + act[o + std::min(l, lanes - 1)];  // padding: the last again
        const uint32_t i = pi_[q], j = pj_[q];
        i1[l] = static_cast<int32_t>(i);
        j1[l] = static_cast<int32_t>(j);
        i3[l] = static_cast<int32_t>(3 * i);
        j3[l] = static_cast<int32_t>(3 * j);
        q3[l] = static_cast<int32_t>(3 * q);
        q4[l] = static_cast<int32_t>(4 * q);
        valid[l] = l < lanes ? -1 : 0;
        bond[l] = kNoBond;
        bonded[l] = 0;
        if constexpr (kBonds) {
          const uint32_t b = pbond_[q];
          const bool on = l < lanes && b != kNoBond && bstate_[b] == 0;
          bond[l] = on ? b : kNoBond;
          bonded[l] = on ? -1 : 0;
          b1[l] = static_cast<int32_t>(on ? b : 0);
        }
      }
      const __m128i vi1 = _mm_load_si128(reinterpret_cast<const __m128i*>(i1));
      const __m128i vj1 = _mm_load_si128(reinterpret_cast<const __m128i*>(j1));
      const D4 mvalid =
          _mm256_castsi256_pd(_mm256_load_si256(reinterpret_cast<const __m256i*>(valid)));
      // Ball i is often the same in all four lanes (one row).
      const bool one_i = i1[0] == i1[3];
      const V4 xi = one_i ? BroadcastV4(X + i3[0]) : LoadV4(X, i3), xj = LoadV4(X, j3);
      const D4 ri = one_i ? _mm256_broadcast_sd(R + i1[0]) : Gather(R, vi1), rj = Gather(R, vj1);
      const V4 d = Sub4(xj, xi);
      const D4 rs = ri + rj;
      const D4 dist2 = Dot4(d, d);
      const D4 touching = And(mvalid, Lt(dist2, rs * rs));
      const D4 dist = _mm256_sqrt_pd(dist2);
      const V4 n = Mul4(d, Splat(1.0) / dist);
      const D4 delta = rs - dist;
      const D4 li = ri - half * delta, lj = rj - half * delta;
      const V4 vi = one_i ? BroadcastV4(V + i3[0]) : LoadV4(V, i3), vj = LoadV4(V, j3);
      const V4 wi = one_i ? BroadcastV4(W + i3[0]) : LoadV4(W, i3), wj = LoadV4(W, j3);
      const V4 vrel = Sub4(Sub4(vj, Cross4(wj, Mul4(n, lj))), Add4(vi, Cross4(wi, Mul4(n, li))));
      const D4 vn = Dot4(vrel, n);
      const V4 vs = Sub4(vrel, Mul4(n, vn));
      // Contact law (linear): k_n, k_s, c_n, c_s of the pair.
      D4 kn, ks, cnv, csv;
      {
        const double* rec[4];
        for (uint32_t l = 0; l < 4; ++l) rec[l] = PC + q4[l];
        LoadFields4(rec, 0, kn, ks, cnv, csv);
      }
      const D4 fne = kn * delta;
      V4 fs = Sub4(ToPlane4(LoadV4(SH, q3), n), Mul4(vs, ks * vdt));
      const D4 lim = vmu * fne;
      const D4 fs2 = Dot4(fs, fs);
      const D4 sliding = Gt(fs2, lim * lim);
      const D4 fs_mag = _mm256_sqrt_pd(fs2);
      if constexpr (kEnergy) {
        // As PairPass: (|T| − lim)(|T| + lim + k_s dt v_s·T/|T|)/(2 k_s) when sliding (T = fs,
        // the trial force), and (c_n vn² + c_s |vs|² when sticking) dt when touching; a lane
        // that adds nothing in PairPass stores +0 here, which leaves the sum exactly as it is.
        const D4 fric =
            (fs_mag - lim) * (fs_mag + lim + ks * vdt * Dot4(vs, fs) / fs_mag) / (Splat(2) * ks);
        Store4(Sel(And(touching, sliding), fric, zero), &out[9][o]);
        const D4 visc = (cnv * vn * vn + Sel(sliding, zero, csv * Dot4(vs, vs))) * vdt;
        Store4(Sel(touching, visc, zero), &out[10][o]);
      }
      fs = Sel4(sliding, Mul4(fs, lim / fs_mag), fs);
      const V4 fs_total = Sel4(sliding, fs, Sub4(fs, Mul4(vs, csv)));
      const D4 fn_total = fne - cnv * vn;
      const V4 nxf = Cross4(n, fs_total);
      const V4 z3{zero, zero, zero};
      V4 force = Sel4(touching, Add4(Mul4(n, fn_total), fs_total), z3);
      V4 ti = Sel4(touching, Mul4(nxf, -li), z3);
      V4 tj = Sel4(touching, Mul4(nxf, -lj), z3);
      // History: the shear spring and elastic normal force, zero when not touching.
      {
        alignas(32) double sx[4], sy[4], sz[4], sn[4];
        Store4(Sel(touching, fs.x, zero), sx);
        Store4(Sel(touching, fs.y, zero), sy);
        Store4(Sel(touching, fs.z, zero), sz);
        Store4(Sel(touching, fne, zero), sn);
        for (uint32_t l = 0; l < lanes; ++l) {
          const uint32_t q = c0 + act[o + l];
          pshear_[q] = {sx[l], sy[l], sz[l]};
          pfn_[q] = sn[l];
        }
      }
      D4 mbonded = zero;
      if constexpr (kBonds) {
        mbonded = _mm256_castsi256_pd(_mm256_load_si256(reinterpret_cast<const __m256i*>(bonded)));
        if (_mm256_movemask_pd(mbonded) != 0) {
          // The bond fields of the lanes (slot b1[l]; slot 0 for the lanes without a bond,
          // whose values are not used), one gather per field.
          const __m128i vb = _mm_load_si128(reinterpret_cast<const __m128i*>(b1));
          auto field = [&](int k) { return _mm256_i32gather_pd(BF + k * bstride, vb, 8); };
          const D4 kn_a = field(kKnA), ks_a = field(kKsA), kn_i = field(kKnI), ks_j = field(kKsJ);
          const D4 sfn = field(kFn), smt = field(kMt);
          const V4 sfs{field(kFsX), field(kFsY), field(kFsZ)};
          const V4 smb{field(kMbX), field(kMbY), field(kMbZ)};
          const V4 dth = Mul4(Sub4(wj, wi), vdt);
          const D4 bfn = sfn + kn_a * vn * vdt;
          const V4 bfs = Sub4(ToPlane4(sfs, n), Mul4(vs, ks_a * vdt));
          const D4 dtt = Dot4(dth, n);
          const V4 dtb = Sub4(dth, Mul4(n, dtt));
          const D4 bmt = smt - ks_j * dtt;
          const V4 bmb = Sub4(ToPlane4(smb, n), Mul4(dtb, kn_i));
          D4 tension = zero, shear = zero;
          if (breakable) {
            const D4 inv_area = field(kInvArea), r_over_i = field(kROverI),
                     r_over_j = field(kROverJ), sigma_c = field(kSigmaC), tau_c = field(kTauC);
            const D4 rsg = sigma_c - bfn * inv_area;
            tension = Or(Le(rsg, zero), Ge(Dot4(bmb, bmb) * (r_over_i * r_over_i), rsg * rsg));
            const D4 rt = tau_c - Abs(bmt) * r_over_j;
            shear = Or(Le(rt, zero), Ge(Dot4(bfs, bfs) * (inv_area * inv_area), rt * rt));
          }
          const D4 intact = AndNot(Or(tension, shear), mbonded);
          const V4 moment = Add4(Mul4(n, bmt), bmb);
          const V4 bnxf = Cross4(n, bfs);
          const V4 bforce = Add4(Mul4(n, -bfn), bfs);
          force = Sel4(intact, Add4(force, bforce), force);
          ti = Sel4(intact, Add4(ti, Sub4(Mul4(bnxf, -li), moment)), ti);
          tj = Sel4(intact, Add4(tj, Add4(Mul4(bnxf, -lj), moment)), tj);
          // The new bond state (stored even when the bond broke: FinishBreaks reads it).
          alignas(32) double st[kBondStateFields][4];
          Store4(bfn, st[0]);
          Store4(bmt, st[1]);
          Store4(bfs.x, st[2]);
          Store4(bfs.y, st[3]);
          Store4(bfs.z, st[4]);
          Store4(bmb.x, st[5]);
          Store4(bmb.y, st[6]);
          Store4(bmb.z, st[7]);
          const int tmask = _mm256_movemask_pd(tension), smask = _mm256_movemask_pd(shear);
          for (uint32_t l = 0; l < lanes; ++l) {
            const uint32_t b = bond[l];
            if (b == kNoBond) continue;
            for (int k = 0; k < kBondStateFields; ++k) BF[(kFn + k) * bstride + b] = st[k][l];
            const int broke = (tmask >> l) & 1 ? 1 : ((smask >> l) & 1 ? 2 : 0);
            if (broke != 0) {
              bstate_[b] = static_cast<uint8_t>(broke);
              bbreak_[b] = step_;
              pbond_[c0 + act[o + l]] = kNoBond;
              ++newly_broken;
            }
          }
        }
      }
      Store4(force.x, &out[0][o]);
      Store4(force.y, &out[1][o]);
      Store4(force.z, &out[2][o]);
      Store4(ti.x, &out[3][o]);
      Store4(ti.y, &out[4][o]);
      Store4(ti.z, &out[5][o]);
      Store4(tj.x, &out[6][o]);
      Store4(tj.y, &out[7][o]);
      Store4(tj.z, &out[8][o]);
    }
    // Additions in list order, as PairPass: ball i's sums, then ball j's (or j's slot).
    for (uint32_t o = 0, k = 0; o < cn; ++o) {
      const uint32_t p = c0 + o;
      const uint32_t j = pj_[p];
      const bool cross = slab_of_[j] != sl;
      if (skip[o]) {
        if (cross) cross_out_[slot++] = {};
        continue;
      }
      const uint32_t a = k++;  // its outputs (in the order of act)
      const uint32_t i = pi_[p];
      if (i != row_ball) {
        // A new row: ball i's sums stay in registers over it (no other pair of the row
        // touches ball i), as in PairPass.
        if (row_ball != kNone) {
          acc_f_[row_ball] = fi;
          acc_t_[row_ball] = ti_sum;
        }
        row_ball = i;
        fi = acc_f_[i];
        ti_sum = acc_t_[i];
      }
      const Vec3 force{out[0][a], out[1][a], out[2][a]};
      const Vec3 tj{out[6][a], out[7][a], out[8][a]};
      if constexpr (kEnergy) {
        e_fric += out[9][a];
        e_visc += out[10][a];
      }
      fi -= force;
      ti_sum += Vec3{out[3][a], out[4][a], out[5][a]};
      if (cross) {
        cross_out_[slot++] = {force, tj};
      } else {
        acc_f_[j] += force;
        acc_t_[j] += tj;
      }
    }
  }
  if (row_ball != kNone) {
    acc_f_[row_ball] = fi;
    acc_t_[row_ball] = ti_sum;
  }
  if constexpr (kEnergy) {
    block_sums_[2 * sl] = e_fric;
    block_sums_[2 * sl + 1] = e_visc;
  }
  return newly_broken;
}
template int64_t Engine::PairSlabAvx2<true, false>(size_t, double, double, bool);
template int64_t Engine::PairSlabAvx2<true, true>(size_t, double, double, bool);
#pragma GCC diagnostic pop
#pragma GCC pop_options
#endif  // CT2DEM_DEM_X86

void Engine::FinishBreaks() {
  // In b order: the released energies are added as before the slots existed.
  for (size_t b = 0; b < bi_.size(); ++b) {
    const size_t s = BondSlot(b);
    if (bbreak_[s] != step_ || bstate_[s] == 0) continue;
    if (bstate_[s] == 1) {
      ++broken_tension_;
    } else {
      ++broken_shear_;
    }
    if (first_break_step_ < 0) first_break_step_ = step_;
    acc_energy_.bond_released += BondEnergy(s);
    StoreBondForce(s, {});
  }
}

template <bool kEnergy>
void Engine::BondPass() {
  // Only the bonds whose balls are not in the Verlet list (far apart: stretched bonds, or a
  // bond gap above the skin); the others are updated in the pair pass.
  const size_t no = orphan_.size();
  const double dt = dt_;
  const bool breakable = !bond_.unbreakable;
  int64_t newly_broken = 0;
#pragma omp parallel for schedule(static) reduction(+ : newly_broken) if (no > kBlock)
  for (size_t k = 0; k < no; ++k) {
    const uint32_t b = orphan_[k];  // a slot
    if (bstate_[b] != 0) continue;
    const uint32_t i = bi_[bpub_[b]], j = bj_[bpub_[b]];
    BondForce st = LoadBondForce(b);
    const Vec3 d = x_[j] - x_[i];
    const double dist = Norm(d);
    const Vec3 n = d * (1.0 / dist);
    const double gap = dist - r_[i] - r_[j];
    const double li = r_[i] + 0.5 * gap, lj = r_[j] + 0.5 * gap;
    const Vec3 vrel = (v_[j] - Cross(w_[j], lj * n)) - (v_[i] + Cross(w_[i], li * n));
    const double vn = Dot(vrel, n);
    const Vec3 vs = vrel - vn * n;
    const int broke =
        UpdateBond(LoadBondConst(b), st, n, vn, vs, (w_[j] - w_[i]) * dt, dt, breakable);
    StoreBondForce(b, st);
    if (broke != 0) {
      bstate_[b] = static_cast<uint8_t>(broke);
      bbreak_[b] = step_;
      ++newly_broken;
      continue;
    }
    const Vec3 moment = st.mt * n + st.mb;
    const Vec3 nxf = Cross(n, st.fs);
    const Vec3 force = -st.fn * n + st.fs;
    bout_[b] = {force, -li * nxf - moment, -lj * nxf + moment};
  }
  if (newly_broken > 0) FinishBreaks();
}

double Engine::BondEnergy(size_t s) const {
  const BondConst c = LoadBondConst(s);
  const BondForce st = LoadBondForce(s);
  return 0.5 * (st.fn * st.fn / c.kn_a + Norm2(st.fs) / c.ks_a + st.mt * st.mt / c.ks_j +
                Norm2(st.mb) / c.kn_i);
}

// Adds to ball i's force f and moment t what the pair passes left outside its accumulators:
// the pairs of other slabs, in list order (slots are numbered in list order), then (bonds) its
// intact bonds outside the list. One order for the scalar and the AVX-512 integration (V: a
// Vec3 sum in registers or the padded accumulator itself), so both give the same bits.
template <typename V>
void Engine::AddOuterOutputs(size_t i, bool bonds, V& f, V& t) const {
  for (uint32_t k = gather_off_[i]; k < gather_off_[i + 1]; ++k) {
    const OutJ& o = cross_out_[gather_idx_[k]];
    f += o.f;
    t += o.t;
  }
  if (!bonds) return;
  for (uint32_t k = bgather_off_[i]; k < bgather_off_[i + 1]; ++k) {
    const uint32_t eb = bgather_idx_[k];
    const uint32_t bb = eb >> 1;
    if (bstate_[bb] != 0) continue;
    const Out& o = bout_[bb];
    if (eb & 1) {
      f += o.f;
      t += o.tj;
    } else {
      f -= o.f;
      t += o.ti;
    }
  }
}

// The integration of balls [b, e) of one block (see GatherIntegrate). Per ball: the force and
// moment are the pair passes' accumulators, then the cross-slab slots in list order, then the
// bonds outside the list, then gravity; local damping; the second half kick; with kDrift the
// next step's first half kick and drift, as Drift does them (the same operations on the same
// values, so results are those of the two separate passes).
template <bool kEnergy, bool kDrift>
void Engine::IntegrateBlock(size_t b, size_t e, double& e_damp, double& wsum, double& max_d2) {
  const double dt = dt_, h = 0.5 * dt_;
  const double alpha = options_.local_damping;
  const Vec3 g = options_.gravity;
  const bool gravity = Norm2(g) > 0;
  const bool bonds = !orphan_.empty();
  Vec3A* __restrict acc_f = acc_f_.data();  // padded records (Vec3A), not Vec3 arrays
  Vec3A* __restrict acc_t = acc_t_.data();
  Vec3* __restrict x = x_.data();
  Vec3* __restrict v = v_.data();
  Vec3* __restrict w = w_.data();
  const Vec3* __restrict xb = x_build_.data();
  const double* __restrict m = m_.data();
  const double* __restrict inv_m = inv_m_.data();
  const double* __restrict inv_i = inv_i_.data();
  const uint8_t* __restrict driven = driven_.data();
  for (size_t i = b; i < e; ++i) {
    Vec3 f = acc_f[i], t = acc_t[i];
    acc_f[i] = {};
    acc_t[i] = {};
    AddOuterOutputs(i, bonds, f, t);
    if (gravity) f += m[i] * g;
    if (!driven[i]) {
      if (alpha > 0) {
        // PFC local damping: −α|F| sign(v) per component, on forces and moments.
        Vec3 df, dm;
        for (int c = 0; c < 3; ++c) {
          df[c] = -alpha * std::abs(f[c]) * Sign(v[i][c]);
          dm[c] = -alpha * std::abs(t[c]) * Sign(w[i][c]);
        }
        // Its work at the velocity the step ends with (the second half kick below): velocity
        // Verlet changes the half-step kinetic energy by exactly dt F·v(t) a step, v(t) the
        // full-step velocity, for every part of the force F. The half-step v (the one the
        // sign uses) was off by α h dt |F| F/m a component and step, first order and not
        // cancelling: most of the oedometer's balance error (bench/dem/STRESS.md, session 6).
        if constexpr (kEnergy) {
          e_damp -= (Dot(df, v[i] + (h * inv_m[i]) * (f + df)) +
                     Dot(dm, w[i] + (h * inv_i[i]) * (t + dm))) *
                    dt_;
        }
        f += df;
        t += dm;
      }
      if constexpr (!kDrift) {
        f_[i] = f;
        t_[i] = t;
      }
      v[i] += (h * inv_m[i]) * f;
      w[i] += (h * inv_i[i]) * t;
      if constexpr (kDrift) {
        v[i] += (h * inv_m[i]) * f;
        w[i] += (h * inv_i[i]) * t;
      }
    } else if constexpr (!kDrift) {
      f_[i] = f;
      t_[i] = t;
    }
    if constexpr (kDrift) {
      const Vec3 dx = dt * v[i];
      x[i] += dx;
      if (gravity) wsum += m[i] * Dot(g, dx);
      max_d2 = std::max(max_d2, Norm2(x[i] - xb[i]));
    }
  }
}

#if CT2DEM_DEM_X86
#pragma GCC push_options
#pragma GCC target("avx512f,avx512dq,avx512vl,avx512bw")
// GCC 12 flags the intrinsics' own undefined-vector idiom (as in dem/pair_avx512.cc).
#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wmaybe-uninitialized"
#pragma GCC diagnostic ignored "-Wuninitialized"
namespace {
static_assert(sizeof(Vec3) == 3 * sizeof(double), "Vec3 arrays are read as plain doubles");
using D8 = __m512d;
// Eight consecutive Vec3 records are 24 doubles, three vectors: lane l of vector k holds
// component (8k + l) % 3 of record (8k + l) / 3. A per-record value (eight lanes) is spread
// over the three with one permutation each (no arithmetic).
inline void Spread(D8 s, D8 out[3]) {
  out[0] = _mm512_permutexvar_pd(_mm512_setr_epi64(0, 0, 0, 1, 1, 1, 2, 2), s);
  out[1] = _mm512_permutexvar_pd(_mm512_setr_epi64(2, 3, 3, 3, 4, 4, 4, 5), s);
  out[2] = _mm512_permutexvar_pd(_mm512_setr_epi64(5, 5, 6, 6, 6, 7, 7, 7), s);
}
// The three vectors of records as x, y and z of the eight records (moves only).
inline void Components(const D8 a[3], D8& x, D8& y, D8& z) {
  x = _mm512_permutex2var_pd(
      _mm512_permutex2var_pd(a[0], _mm512_setr_epi64(0, 3, 6, 9, 12, 15, 0, 0), a[1]),
      _mm512_setr_epi64(0, 1, 2, 3, 4, 5, 10, 13), a[2]);
  y = _mm512_permutex2var_pd(
      _mm512_permutex2var_pd(a[0], _mm512_setr_epi64(1, 4, 7, 10, 13, 0, 0, 0), a[1]),
      _mm512_setr_epi64(0, 1, 2, 3, 4, 8, 11, 14), a[2]);
  z = _mm512_permutex2var_pd(
      _mm512_permutex2var_pd(a[0], _mm512_setr_epi64(2, 5, 8, 11, 14, 0, 0, 0), a[1]),
      _mm512_setr_epi64(0, 1, 2, 3, 4, 9, 12, 15), a[2]);
}
inline void Load3(const Vec3* p, D8 a[3]) {
  const double* d = &p->x;
  a[0] = _mm512_loadu_pd(d);
  a[1] = _mm512_loadu_pd(d + 8);
  a[2] = _mm512_loadu_pd(d + 16);
}
inline void Store3(Vec3* p, const D8 a[3]) {
  double* d = &p->x;
  _mm512_storeu_pd(d, a[0]);
  _mm512_storeu_pd(d + 8, a[1]);
  _mm512_storeu_pd(d + 16, a[2]);
}
// Eight padded accumulator records (Vec3A: x, y, z, unused w; four vectors) as the three
// vectors of records above (moves only).
template <typename Padded>
inline void LoadPadded3(const Padded* p, D8 a[3]) {
  static_assert(sizeof(Padded) == 4 * sizeof(double), "padded records of four doubles");
  const double* d = &p->x;
  const D8 r0 = _mm512_loadu_pd(d), r1 = _mm512_loadu_pd(d + 8), r2 = _mm512_loadu_pd(d + 16),
           r3 = _mm512_loadu_pd(d + 24);
  a[0] = _mm512_permutex2var_pd(r0, _mm512_setr_epi64(0, 1, 2, 4, 5, 6, 8, 9), r1);
  a[1] = _mm512_permutex2var_pd(r1, _mm512_setr_epi64(2, 4, 5, 6, 8, 9, 10, 12), r2);
  a[2] = _mm512_permutex2var_pd(r2, _mm512_setr_epi64(5, 6, 8, 9, 10, 12, 13, 14), r3);
}
// Eight padded records set to zero (w too, as assigning Vec3{} does).
template <typename Padded>
inline void ZeroPadded8(Padded* p) {
  static_assert(sizeof(Padded) == 4 * sizeof(double), "padded records of four doubles");
  double* d = &p->x;
  for (int k = 0; k < 4; ++k) _mm512_storeu_pd(d + 8 * k, _mm512_setzero_pd());
}
// Sign(v) per lane: 1, −1 or +0 (also for NaN), as Sign.
inline D8 Sign8(D8 v) {
  const D8 zero = _mm512_setzero_pd();
  const __mmask8 gt = _mm512_cmp_pd_mask(v, zero, _CMP_GT_OQ);
  const __mmask8 lt = _mm512_cmp_pd_mask(v, zero, _CMP_LT_OQ);
  return _mm512_mask_mov_pd(_mm512_maskz_mov_pd(lt, _mm512_set1_pd(-1.0)), gt, _mm512_set1_pd(1.0));
}
}  // namespace

void Engine::IntegrateBlockAvx512(size_t b, size_t e, bool drift, double& wsum, double& max_d2) {
  const double dt = dt_, h = 0.5 * dt_;
  const double alpha = options_.local_damping;
  const Vec3 g = options_.gravity;
  const bool gravity = Norm2(g) > 0;
  const bool bonds = !orphan_.empty();
  const D8 vh = _mm512_set1_pd(h), vdt = _mm512_set1_pd(dt), vmalpha = _mm512_set1_pd(-alpha);
  const D8 sign_bit = _mm512_set1_pd(-0.0);
  // g over the three record vectors (lane l of vector k: component (8k + l) % 3).
  const D8 g3[3] = {_mm512_setr_pd(g.x, g.y, g.z, g.x, g.y, g.z, g.x, g.y),
                    _mm512_setr_pd(g.z, g.x, g.y, g.z, g.x, g.y, g.z, g.x),
                    _mm512_setr_pd(g.y, g.z, g.x, g.y, g.z, g.x, g.y, g.z)};
  const D8 gx = _mm512_set1_pd(g.x), gy = _mm512_set1_pd(g.y), gz = _mm512_set1_pd(g.z);
  D8 vmax = _mm512_setzero_pd();
  // The cross-slab slots and bonds of the balls of whole groups of eight, added into their
  // accumulators first (in place, per ball in the order of IntegrateBlock: the same sums), in
  // one pass before the groups (right before each group, its stores stalled the group's
  // vector loads).
  const size_t e8 = b + (e - b) / 8 * 8;
  if (bonds) {
    if (gather_off_[b] != gather_off_[e8] || bgather_off_[b] != bgather_off_[e8]) {
      for (size_t i = b; i < e8; ++i) AddOuterOutputs(i, bonds, acc_f_[i], acc_t_[i]);
    }
  } else {
    // Without bonds outside the list, AddOuterOutputs of each ball is its cross-slab slots in
    // gather order: one flat loop over the gather entries of the balls [b, e8) (ball by ball,
    // each ball's slots in order: the same additions in the same order), with no test per
    // ball (the per-ball loop took about a quarter of the integration's perf samples on the
    // bed, bench/dem/RESULTS_session10_B.md). A 256-bit addition per record: the fourth double
    // lands in the accumulator's padding (the force's from the torque's x, the torque's masked).
    static_assert(sizeof(OutJ) == 6 * sizeof(double), "an OutJ is f then t, no padding");
    const uint32_t k1 = gather_off_[e8];
    for (uint32_t k = gather_off_[b]; k < k1; ++k) {
      const OutJ& o = cross_out_[gather_idx_[k]];
      Vec3A& af = acc_f_[gather_ball_[k]];
      Vec3A& at = acc_t_[gather_ball_[k]];
      _mm256_store_pd(&af.x, _mm256_add_pd(_mm256_load_pd(&af.x), _mm256_loadu_pd(&o.f.x)));
      _mm256_store_pd(&at.x,
                      _mm256_add_pd(_mm256_load_pd(&at.x), _mm256_maskz_loadu_pd(0x7, &o.t.x)));
    }
  }
  size_t i0 = b;
  for (; i0 < e8; i0 += 8) {
    // Lanes of balls that are not driven, over the three record vectors.
    uint64_t drv;
    std::memcpy(&drv, driven_.data() + i0, 8);
    uint32_t live = 0xffffffu;
    if (drv != 0) {
      live = 0;
      for (int l = 0; l < 8; ++l) {
        if (driven_[i0 + l] == 0) live |= 7u << (3 * l);
      }
    }
    const __mmask8 lk[3] = {static_cast<__mmask8>(live), static_cast<__mmask8>(live >> 8),
                            static_cast<__mmask8>(live >> 16)};
    D8 f[3], t[3], v[3], w[3];
    LoadPadded3(&acc_f_[i0], f);
    LoadPadded3(&acc_t_[i0], t);
    ZeroPadded8(&acc_f_[i0]);
    ZeroPadded8(&acc_t_[i0]);
    Load3(&v_[i0], v);
    Load3(&w_[i0], w);
    const D8 m8 = _mm512_loadu_pd(&m_[i0]);
    if (gravity) {
      D8 m3[3];
      Spread(m8, m3);
      for (int k = 0; k < 3; ++k) f[k] = _mm512_add_pd(f[k], _mm512_mul_pd(g3[k], m3[k]));
    }
    if (alpha > 0) {
      for (int k = 0; k < 3; ++k) {
        const D8 df =
            _mm512_mul_pd(_mm512_mul_pd(vmalpha, _mm512_andnot_pd(sign_bit, f[k])), Sign8(v[k]));
        const D8 dm =
            _mm512_mul_pd(_mm512_mul_pd(vmalpha, _mm512_andnot_pd(sign_bit, t[k])), Sign8(w[k]));
        f[k] = _mm512_mask_add_pd(f[k], lk[k], f[k], df);
        t[k] = _mm512_mask_add_pd(t[k], lk[k], t[k], dm);
      }
    }
    if (!drift) {
      Store3(&f_[i0], f);
      Store3(&t_[i0], t);
    }
    D8 sm[3], si[3];
    Spread(_mm512_mul_pd(vh, _mm512_loadu_pd(&inv_m_[i0])), sm);
    Spread(_mm512_mul_pd(vh, _mm512_loadu_pd(&inv_i_[i0])), si);
    for (int k = 0; k < 3; ++k) {
      v[k] = _mm512_mask_add_pd(v[k], lk[k], v[k], _mm512_mul_pd(sm[k], f[k]));
      w[k] = _mm512_mask_add_pd(w[k], lk[k], w[k], _mm512_mul_pd(si[k], t[k]));
    }
    if (drift) {
      D8 x[3], dx[3], d[3];
      Load3(&x_[i0], x);
      Load3(&x_build_[i0], d);
      for (int k = 0; k < 3; ++k) {
        v[k] = _mm512_mask_add_pd(v[k], lk[k], v[k], _mm512_mul_pd(sm[k], f[k]));
        w[k] = _mm512_mask_add_pd(w[k], lk[k], w[k], _mm512_mul_pd(si[k], t[k]));
        dx[k] = _mm512_mul_pd(vdt, v[k]);
        x[k] = _mm512_add_pd(x[k], dx[k]);
        d[k] = _mm512_sub_pd(x[k], d[k]);
      }
      Store3(&x_[i0], x);
      if (gravity) {
        // m (g·Δx), added ball by ball in index order.
        D8 ax, ay, az;
        Components(dx, ax, ay, az);
        const D8 dot = _mm512_add_pd(_mm512_add_pd(_mm512_mul_pd(gx, ax), _mm512_mul_pd(gy, ay)),
                                     _mm512_mul_pd(gz, az));
        alignas(64) double work[8];
        _mm512_store_pd(work, _mm512_mul_pd(m8, dot));
        for (int l = 0; l < 8; ++l) wsum += work[l];
      }
      D8 ax, ay, az;
      Components(d, ax, ay, az);
      const D8 n2 = _mm512_add_pd(_mm512_add_pd(_mm512_mul_pd(ax, ax), _mm512_mul_pd(ay, ay)),
                                  _mm512_mul_pd(az, az));
      // max(n2, vmax): a NaN n2 keeps vmax, as std::max(max_d2, NaN) keeps max_d2.
      vmax = _mm512_max_pd(n2, vmax);
    }
    Store3(&v_[i0], v);
    Store3(&w_[i0], w);
  }
  alignas(64) double lanes[8];
  _mm512_store_pd(lanes, vmax);
  for (double l : lanes) max_d2 = std::max(max_d2, l);
  double e_damp = 0;
  if (i0 < e) {
    drift ? IntegrateBlock<false, true>(i0, e, e_damp, wsum, max_d2)
          : IntegrateBlock<false, false>(i0, e, e_damp, wsum, max_d2);
  }
}
#pragma GCC diagnostic pop
#pragma GCC pop_options
#else
void Engine::IntegrateBlockAvx512(size_t, size_t, bool, double&, double&) {}
#endif

template <bool kEnergy>
void Engine::GatherIntegrate(bool drift) {
  const size_t n = num_owned_;
  const bool gravity = Norm2(options_.gravity) > 0;
  const size_t nbk = NumBlocks(n);
  if constexpr (kEnergy) block_sums_.assign(nbk, 0);
  if (drift) {
    gravity_sums_.assign(nbk, 0);
    block_max_.assign(nbk, 0);
  }
  const bool avx512 = !kEnergy && simd_ >= 2 && CT2DEM_DEM_X86;
#pragma omp parallel for schedule(static) if (nbk > 1)
  for (size_t blk = 0; blk < nbk; ++blk) {
    double e_damp = 0, wsum = 0, max_d2 = 0;
    const size_t b = blk * kBlock, end = std::min(n, (blk + 1) * kBlock);
    if (avx512) {
      IntegrateBlockAvx512(b, end, drift, wsum, max_d2);
    } else if (drift) {
      IntegrateBlock<kEnergy, true>(b, end, e_damp, wsum, max_d2);
    } else {
      IntegrateBlock<kEnergy, false>(b, end, e_damp, wsum, max_d2);
    }
    if constexpr (kEnergy) block_sums_[blk] = e_damp;
    if (drift) {
      if (gravity) gravity_sums_[blk] = wsum;
      block_max_[blk] = max_d2;
    }
  }
  if constexpr (kEnergy) {
    for (size_t b = 0; b < nbk; ++b) acc_energy_.local_damping += block_sums_[b];
  }
  if (drift) {
    double max_d2 = 0;
    for (double d : block_max_) max_d2 = std::max(max_d2, d);
    drift_max_d2_ = max_d2;
    drifted_ = true;
  }
}

// --- stepping ---

double Engine::Drift() {
  const size_t n = num_owned_;
  const double dt = dt_, h = 0.5 * dt_;
  double max_d2 = 0;
  const Vec3 g = options_.gravity;
  if (Norm2(g) > 0) {
    // Gravity work of this step, Σ m g·Δx with Δx = dt v(t + dt/2), summed over fixed blocks
    // (thread-count independent), so the energy budget closes at every step.
    const size_t nbk = NumBlocks(n);
    std::vector<double>& work = gravity_sums_;
    work.assign(nbk, 0);
#pragma omp parallel for schedule(static) reduction(max : max_d2) if (nbk > 1)
    for (size_t blk = 0; blk < nbk; ++blk) {
      double wsum = 0;
      const size_t end = std::min(n, (blk + 1) * kBlock);
      for (size_t i = blk * kBlock; i < end; ++i) {
        if (!driven_[i]) {
          v_[i] += (h * inv_m_[i]) * f_[i];
          w_[i] += (h * inv_i_[i]) * t_[i];
        }
        const Vec3 dx = dt * v_[i];
        x_[i] += dx;
        wsum += m_[i] * Dot(g, dx);
        max_d2 = std::max(max_d2, Norm2(x_[i] - x_build_[i]));
      }
      work[blk] = wsum;
    }
    for (double w : work) acc_energy_.gravity_work += w;
  } else {
#pragma omp parallel for schedule(static) reduction(max : max_d2) if (n > kBlock)
    for (size_t i = 0; i < n; ++i) {
      if (!driven_[i]) {
        v_[i] += (h * inv_m_[i]) * f_[i];
        w_[i] += (h * inv_i_[i]) * t_[i];
      }
      x_[i] += dt * v_[i];
      max_d2 = std::max(max_d2, Norm2(x_[i] - x_build_[i]));
    }
  }
  return max_d2;
}

void Engine::Step(bool fuse_next) {
  const double dt = dt_;
  // Servo walls: velocity from the stress of the last step (PFC servo), then move every wall.
  for (size_t k = 0; k < planes_.size(); ++k) {
    PlaneWall& w = planes_[k];
    if (w.servo.enabled) {
      // plane_force_ is the force of the balls on the wall; compression pushes it along −n.
      const double s = -Dot(plane_force_[k], w.normal) / w.servo.area;
      const double speed = std::clamp(w.servo.gain * (w.servo.target_stress - s),
                                      -w.servo.max_speed, w.servo.max_speed);
      w.velocity = speed * w.normal;
    }
    w.point += dt * w.velocity;
  }
  const double t_drift = Now();
  double max_d2 = 0;
  if (drifted_) {
    // The last step's GatherIntegrate did this step's half kick and drift (nothing between
    // them reads the balls: the servo above uses the wall forces only).
    drifted_ = false;
    max_d2 = drift_max_d2_;
    if (Norm2(options_.gravity) > 0) {
      for (double w : gravity_sums_) acc_energy_.gravity_work += w;
    }
  } else {
    max_d2 = Drift();
  }
  double wall_d = 0;
  for (size_t k = 0; k < planes_.size(); ++k) {
    wall_d = std::max(wall_d, std::abs(Dot(planes_[k].point - plane_build_[k], planes_[k].normal)));
  }
  const double max_d = std::sqrt(max_d2);
  double t_last = Now();
  timings_.integrate += t_last - t_drift;
  if (rebuild_pending_ || 2 * max_d > skin_ || max_d + wall_d > skin_) {
    rebuild_pending_ = false;
    BuildNeighbors();
    const double t = Now();
    timings_.neighbor += t - t_last;
    t_last = t;
  }

  if (!planes_.empty() || !cylinders_.empty()) {
    WallPass();
    const double t = Now();
    timings_.walls += t - t_last;
    t_last = t;
  }
  const bool energy = options_.track_energy;
  if (contact_.model == ContactModel::kLinear) {
    energy ? PairPass<ContactModel::kLinear, true>() : PairPass<ContactModel::kLinear, false>();
  } else {
    energy ? PairPass<ContactModel::kHertzMindlin, true>()
           : PairPass<ContactModel::kHertzMindlin, false>();
  }
  if (!bi_.empty()) energy ? BondPass<true>() : BondPass<false>();
  const double t_pair = Now();
  timings_.pair += t_pair - t_last;
  energy ? GatherIntegrate<true>(fuse_next) : GatherIntegrate<false>(fuse_next);
  timings_.integrate += Now() - t_pair;
  time_ += dt;
  ++step_;
  ++timings_.steps;
}

void Engine::Run(int64_t steps) {
  if (!initialized_) throw Error("dem: Engine::Run before Initialize");
  if (rebaseline_) {
    // Velocities were set from outside: that energy is put in too.
    const Energy e = ComputeEnergy();
    energy_in_ = std::max(energy_in_, e.kinetic + e.contact_strain + e.bond_strain);
    rebaseline_ = false;
  }
  // The whole loop is timed (also when a check throws); `other` is what the passes leave.
  struct TotalTimer {
    Timings& t;
    double start = Now();
    ~TotalTimer() {
      t.total += Now() - start;
      t.other = std::max(0.0, t.total - (t.pair + t.walls + t.integrate + t.neighbor + t.check));
    }
  } total_timer{timings_};
  for (int64_t s = 0; s < steps; ++s) {
    // Fused with the next step's drift unless the Run ends or a check follows (both read the
    // full-step state: velocities, f_, t_).
    Step(s + 1 < steps && (step_ + 1) % options_.check_interval != 0);
    if (step_ % options_.check_interval == 0) {
      const double t = Now();
      struct CheckTimer {
        Timings& t;
        double start;
        ~CheckTimer() { t.check += Now() - start; }
      } check_timer{timings_, t};
      Check();
    }
  }
}

double Timings::seconds(std::string_view pass) const {
  if (pass == "pair") return pair;
  if (pass == "walls") return walls;
  if (pass == "integrate") return integrate;
  if (pass == "neighbor") return neighbor;
  if (pass == "check") return check;
  if (pass == "other") return other;
  throw InvalidArgument(fmt::format(
      "dem: Timings: unknown pass '{}' (pair, walls, integrate, neighbor, check, other)", pass));
}

std::string Timings::Table() const {
  std::string out = fmt::format("{:<10} {:>10} {:>7}\n", "pass", "time (s)", "%total");
  const std::pair<const char*, double> rows[] = {{"pair", pair},           {"walls", walls},
                                                 {"integrate", integrate}, {"neighbor", neighbor},
                                                 {"check", check},         {"other", other}};
  for (const auto& [name, sec] : rows) {
    out +=
        fmt::format("{:<10} {:>10.4f} {:>7.2f}\n", name, sec, total > 0 ? 100 * sec / total : 0.0);
  }
  out += fmt::format("{:<10} {:>10.4f} {:>7.2f}\n", "total", total, total > 0 ? 100.0 : 0.0);
  out += fmt::format("{} steps, {:.3f} us per step\n", steps,
                     steps > 0 ? 1e6 * total / static_cast<double>(steps) : 0.0);
  return out;
}

Json Timings::ToJson() const {
  Json j = Json::MakeObject();
  j["pair"] = pair;
  j["walls"] = walls;
  j["integrate"] = integrate;
  j["neighbor"] = neighbor;
  j["check"] = check;
  j["other"] = other;
  j["total"] = total;
  j["steps"] = steps;
  return j;
}

void Engine::SaveGood() {
  good_.step = step_;
  good_.time = time_;
  good_.x = x_;
  good_.v = v_;
  good_.w = w_;
  good_.planes = planes_;
  good_.energy = acc_energy_;
  good_.f = f_;
  good_.t = t_;
  good_.plane_force = plane_force_;
  good_.cyl_force = cyl_force_;
  good_.cyl_normal_sum = cyl_normal_sum_;
  good_.bs.assign(BondField(kFn), BondField(kFn) + kBondStateFields * bstride_);
  good_.bstate = bstate_;
  good_.bbreak = bbreak_;
  good_.broken_tension = broken_tension_;
  good_.broken_shear = broken_shear_;
  good_.first_break_step = first_break_step_;
  // The pair list with its contact history, and the wall lists (restored as a whole: the list
  // may be rebuilt between checks).
  good_.pi = pi_;
  good_.pj = pj_;
  good_.row = row_;
  good_.row_of = row_of_;
  good_.pshear = pshear_;
  good_.pfn = pfn_;
  good_.plane_lists = plane_lists_;
  good_.cyl_lists = cyl_lists_;
}

void Engine::RestoreGood() {
  if (good_.step < 0) return;
  step_ = good_.step;
  time_ = good_.time;
  x_ = good_.x;
  v_ = good_.v;
  w_ = good_.w;
  planes_ = good_.planes;
  acc_energy_ = good_.energy;
  // Forces, wall forces and the bond state of that step too, so that nothing written after a
  // NumericalError holds the diverged values.
  f_ = good_.f;
  t_ = good_.t;
  plane_force_ = good_.plane_force;
  cyl_force_ = good_.cyl_force;
  cyl_normal_sum_ = good_.cyl_normal_sum;
  std::copy(good_.bs.begin(), good_.bs.end(), BondField(kFn));
  bstate_ = good_.bstate;
  bbreak_ = good_.bbreak;
  broken_tension_ = good_.broken_tension;
  broken_shear_ = good_.broken_shear;
  first_break_step_ = good_.first_break_step;
  // The pair list and contact history of that step; the per-pair arrays derived from the list
  // (constants, bond links, output slots) are made again by the rebuild at the next step, and
  // nothing reads them before it.
  pi_ = good_.pi;
  pj_ = good_.pj;
  row_ = good_.row;
  row_of_ = good_.row_of;
  pshear_ = good_.pshear;
  pfn_ = good_.pfn;
  plane_lists_ = good_.plane_lists;
  cyl_lists_ = good_.cyl_lists;
  std::fill(acc_f_.begin(), acc_f_.end(), Vec3{});
  std::fill(acc_t_.begin(), acc_t_.end(), Vec3{});
  for (OutJ& o : cross_out_) o = {};
  for (Out& o : bout_) o = {};
  rebuild_pending_ = true;
  drifted_ = false;
}

void Engine::Check() {
  const size_t n = num_owned_;
  for (size_t i = 0; i < n; ++i) {
    const char* what = !Finite(x_[i])   ? "position"
                       : !Finite(v_[i]) ? "velocity"
                       : !Finite(w_[i]) ? "angular velocity"
                       : !Finite(f_[i]) ? "force"
                                        : nullptr;
    if (what) {
      const int64_t bad_step = step_;
      RestoreGood();
      throw NumericalError(fmt::format(
          "dem: step {}: ball {}: {} is not finite (time step {:.4g} s, critical {:.4g} s); "
          "state restored to step {}",
          bad_step, id_[i], what, dt_, dt_crit_, step_));
    }
  }
  // What a writer reads besides the balls: bond forces, wall forces and the energies (a state
  // can overflow to inf there while the balls are still finite).
  auto fail = [&](std::string_view what) {
    const int64_t bad_step = step_;
    RestoreGood();
    throw NumericalError(fmt::format(
        "dem: step {}: {} is not finite (time step {:.4g} s, critical {:.4g} s); state restored "
        "to step {}",
        bad_step, what, dt_, dt_crit_, step_));
  };
  for (size_t b = 0; b < bi_.size(); ++b) {
    const BondForce st = LoadBondForce(BondSlot(b));
    if (bstate_[BondSlot(b)] == 0 &&
        !(std::isfinite(st.fn) && std::isfinite(st.mt) && Finite(st.fs) && Finite(st.mb))) {
      fail(fmt::format("bond {} (balls {}, {}): force", b, id_[bi_[b]], id_[bj_[b]]));
    }
  }
  for (size_t k = 0; k < planes_.size(); ++k) {
    if (!Finite(plane_force_[k])) fail(fmt::format("plane wall {}: force", k));
  }
  for (size_t k = 0; k < cylinders_.size(); ++k) {
    if (!Finite(cyl_force_[k])) fail(fmt::format("cylinder wall {}: force", k));
  }
  const Energy e = ComputeEnergy();
  if (!std::isfinite(e.kinetic) || !std::isfinite(e.contact_strain) ||
      !std::isfinite(e.bond_strain)) {
    fail("energy (kinetic, contact or bond strain)");
  }
  const double put_in = energy_in_ + std::abs(acc_energy_.boundary_work) +
                        std::abs(acc_energy_.gravity_work) + 1e-300;
  if (e.kinetic > options_.blowup_factor * put_in) {
    size_t worst = 0;
    for (size_t i = 1; i < n; ++i) {
      if (Norm2(v_[i]) > Norm2(v_[worst])) worst = i;
    }
    const int64_t bad_step = step_;
    const double speed = Norm(v_[worst]);
    RestoreGood();
    throw NumericalError(fmt::format(
        "dem: step {}: ball {}: kinetic energy {:.4g} J exceeds {}× the energy put in ({:.4g} J); "
        "speed {:.4g} m/s (time step {:.4g} s, critical {:.4g} s); state restored to step {}",
        bad_step, id_[worst], e.kinetic, options_.blowup_factor, put_in, speed, dt_, dt_crit_,
        step_));
  }
  SaveGood();
}

// --- diagnostics ---

std::array<double, 2> Engine::BondStresses(size_t b) const {
  const BondConst c = LoadBondConst(BondSlot(b));
  const BondForce st = LoadBondForce(BondSlot(b));
  return {st.fn * c.inv_area + Norm(st.mb) * c.r_over_i,
          Norm(st.fs) * c.inv_area + std::abs(st.mt) * c.r_over_j};
}

int64_t Engine::CountContacts() const {
  int64_t c = 0;
  for (double fn : pfn_) c += fn != 0;
  return c;
}

Energy Engine::ComputeEnergy() const {
  Energy e = acc_energy_;
  const size_t n = num_owned_;
  double kin = 0;
  for (size_t i = 0; i < n; ++i) {
    if (driven_[i]) continue;  // imposed motion is not the balls' own energy
    kin += 0.5 * (Norm2(v_[i]) / inv_m_[i] + Norm2(w_[i]) / inv_i_[i]);
  }
  e.kinetic = kin;
  const double nu = contact_.poisson;
  const double g_star = contact_.modulus / (2 * (1 + nu)) / (2 * (2 - nu));
  double strain = 0;
  for (size_t p = 0; p < pi_.size(); ++p) {
    if (pfn_[p] == 0) continue;
    const uint32_t i = pi_[p], j = pj_[p];
    const double rs = r_[i] + r_[j];
    const double delta = rs - Norm(x_[j] - x_[i]);
    double ks;
    if (contact_.model == ContactModel::kLinear) {
      // ½ F²/k, with F the elastic force.
      const double rmin = std::min(r_[i], r_[j]);
      const double kn = contact_.modulus * M_PI * rmin * rmin / rs;
      ks = kn / contact_.stiffness_ratio;
      strain += 0.5 * pfn_[p] * pfn_[p] / kn;
    } else {
      // Hertz: ∫F dδ = (2/5) F δ.
      strain += 0.4 * pfn_[p] * std::max(delta, 0.0);
      ks = 8 * g_star * std::sqrt(r_[i] * r_[j] / rs * std::max(delta, 0.0));
    }
    if (ks > 0) strain += 0.5 * Norm2(pshear_[p]) / ks;
  }
  auto wall_strain = [&](const WallList& list, double factor) {
    for (size_t k = 0; k < list.ball.size(); ++k) {
      const double fe = list.fe[k];
      if (fe == 0) continue;
      const double r = r_[list.ball[k]];
      if (contact_.model == ContactModel::kLinear) {
        strain += 0.5 * fe * fe / (factor * contact_.modulus * M_PI * r);
      } else {
        // δ from F = (4/3) E* √r δ^{3/2}; energy (2/5) F δ.
        const double e_star = factor * contact_.modulus / (1 - nu * nu);
        const double delta = std::cbrt(std::pow(fe / (4.0 / 3.0 * e_star * std::sqrt(r)), 2));
        strain += 0.4 * fe * delta;
      }
      if (list.ks[k] > 0) strain += 0.5 * Norm2(list.shear[k]) / list.ks[k];
    }
  };
  for (size_t k = 0; k < plane_lists_.size(); ++k) {
    wall_strain(plane_lists_[k], planes_[k].stiffness_factor);
  }
  for (size_t k = 0; k < cyl_lists_.size(); ++k) {
    wall_strain(cyl_lists_[k], cylinders_[k].stiffness_factor);
  }
  e.contact_strain = strain;
  double bstrain = 0;
  for (size_t b = 0; b < bi_.size(); ++b) {
    const size_t s = BondSlot(b);
    if (bstate_[s] != 0) continue;
    bstrain += BondEnergy(s);
  }
  e.bond_strain = bstrain;
  return e;
}

}  // namespace ct2dem::dem
