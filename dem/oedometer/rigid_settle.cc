#include "dem/oedometer/rigid_settle.h"

#include <fmt/format.h>

#include <algorithm>
#include <cmath>
#include <numbers>

#include "core/error.h"
#include "dem/oedometer/grid.h"
#include "dem/vec3.h"

namespace ct2dem::oedometer {
namespace {

using dem::Vec3;
constexpr double kPi = std::numbers::pi;
// Below these sizes a step is a few microseconds of work, less than an OpenMP fork/join (and far
// less than a barrier on a machine with more runnable threads than cores): run serially.
constexpr int64_t kParallelPairs = 8192;
constexpr size_t kParallelBalls = 8192;

struct Quat {
  double w = 1, x = 0, y = 0, z = 0;
};

// Row-major rotation matrix of a unit quaternion.
std::array<double, 9> Matrix(const Quat& q) {
  const double w = q.w, x = q.x, y = q.y, z = q.z;
  return {1 - 2 * (y * y + z * z), 2 * (x * y - w * z),     2 * (x * z + w * y),
          2 * (x * y + w * z),     1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
          2 * (x * z - w * y),     2 * (y * z + w * x),     1 - 2 * (x * x + y * y)};
}
Vec3 Mul(const std::array<double, 9>& m, const Vec3& v) {
  return {m[0] * v.x + m[1] * v.y + m[2] * v.z, m[3] * v.x + m[4] * v.y + m[5] * v.z,
          m[6] * v.x + m[7] * v.y + m[8] * v.z};
}
// Inverse of a symmetric positive definite 3×3 (row-major) by cofactors.
std::array<double, 9> Inverse(const std::array<double, 9>& a) {
  const double c00 = a[4] * a[8] - a[5] * a[7], c01 = a[5] * a[6] - a[3] * a[8],
               c02 = a[3] * a[7] - a[4] * a[6];
  const double det = a[0] * c00 + a[1] * c01 + a[2] * c02;
  const double s = 1 / det;
  return {c00 * s, (a[2] * a[7] - a[1] * a[8]) * s, (a[1] * a[5] - a[2] * a[4]) * s,
          c01 * s, (a[0] * a[8] - a[2] * a[6]) * s, (a[2] * a[3] - a[0] * a[5]) * s,
          c02 * s, (a[1] * a[6] - a[0] * a[7]) * s, (a[0] * a[4] - a[1] * a[3]) * s};
}
// R A Rᵀ for row-major 3×3 matrices.
std::array<double, 9> Conjugate(const std::array<double, 9>& r, const std::array<double, 9>& a) {
  std::array<double, 9> ra{}, out{};
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j)
      for (int k = 0; k < 3; ++k) ra[i * 3 + j] += r[i * 3 + k] * a[k * 3 + j];
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j)
      for (int k = 0; k < 3; ++k) out[i * 3 + j] += ra[i * 3 + k] * r[j * 3 + k];
  return out;
}
// Smallest eigenvalue of a symmetric 3×3 (trigonometric method).
double MinEigen(const std::array<double, 9>& a) {
  const double p1 = a[1] * a[1] + a[2] * a[2] + a[5] * a[5];
  const double q = (a[0] + a[4] + a[8]) / 3;
  if (p1 <= 1e-30 * q * q) return std::min({a[0], a[4], a[8]});
  const double p2 =
      (a[0] - q) * (a[0] - q) + (a[4] - q) * (a[4] - q) + (a[8] - q) * (a[8] - q) + 2 * p1;
  const double p = std::sqrt(p2 / 6);
  std::array<double, 9> b = a;
  b[0] -= q;
  b[4] -= q;
  b[8] -= q;
  for (double& v : b) v /= p;
  const double det = b[0] * (b[4] * b[8] - b[5] * b[7]) - b[1] * (b[3] * b[8] - b[5] * b[6]) +
                     b[2] * (b[3] * b[7] - b[4] * b[6]);
  const double phi = std::acos(std::clamp(det / 2, -1.0, 1.0)) / 3;
  return q + 2 * p * std::cos(phi + 2 * kPi / 3);
}

struct Pair {
  uint32_t i, j;  // balls, i < j, of different grains
  double k_n;
};

class RigidSystem {
 public:
  RigidSystem(const Sample& s, bool box, const RigidSettleOptions& o)
      : s_(s), box_(box), o_(o), ng_(s.grains.size()), nb_(s.radii.size()) {
    mass_.assign(ng_, 0);
    com_.assign(ng_, {});
    inertia0_.assign(ng_, {});
    rho_.assign(ng_, 0);
    offset_.resize(nb_);
    ball_mass_.resize(nb_);
    floor_shear_.assign(nb_, {});
    r_mean_ = 0;
    r_max_ = 0;
    for (size_t b = 0; b < nb_; ++b) {
      const double r = s.radii[b];
      ball_mass_[b] = o.density * 4.0 / 3.0 * kPi * r * r * r;
      r_mean_ += r / static_cast<double>(nb_);
      r_max_ = std::max(r_max_, r);
    }
    for (size_t g = 0; g < ng_; ++g) {
      const PlacedGrain& pg = s.grains[g];
      Vec3 c{};
      for (uint32_t b = pg.ball_begin; b < pg.ball_end; ++b) {
        mass_[g] += ball_mass_[b];
        c += ball_mass_[b] * Pos(b);
      }
      com_[g] = (1 / mass_[g]) * c;
      std::array<double, 9>& in = inertia0_[g];
      for (uint32_t b = pg.ball_begin; b < pg.ball_end; ++b) {
        const Vec3 d = Pos(b) - com_[g];
        offset_[b] = d;
        const double m = ball_mass_[b], r = s.radii[b];
        const double d2 = dem::Dot(d, d);
        const double e = m * d2 + 0.4 * m * r * r;
        in[0] += e - m * d.x * d.x;
        in[4] += e - m * d.y * d.y;
        in[8] += e - m * d.z * d.z;
        in[1] -= m * d.x * d.y;
        in[2] -= m * d.x * d.z;
        in[5] -= m * d.y * d.z;
        rho_[g] = std::max(rho_[g], std::sqrt(d2) + r);
      }
      in[3] = in[1];
      in[6] = in[2];
      in[7] = in[5];
      min_inertia_.push_back(MinEigen(in));
    }
    for (size_t g = 0; g < ng_; ++g) {
      for (uint32_t b = s.grains[g].ball_begin; b < s.grains[g].ball_end; ++b)
        grain_of_.push_back(g);
    }
    q_.assign(ng_, Quat{});
    v_.assign(ng_, {});
    w_.assign(ng_, {});
    x_.resize(nb_);
    for (size_t b = 0; b < nb_; ++b) x_[b] = Pos(b);
    skin_ = o.skin * r_mean_;
    list_skin_ = skin_ + o.list_skin * r_mean_;
    area_ = box_ ? 4 * s.cylinder_radius * s.cylinder_radius
                 : kPi * s.cylinder_radius * s.cylinder_radius;
    if (o.seat_stress > 0) {
      double top = 0;
      for (size_t b = 0; b < nb_; ++b) top = std::max(top, x_[b].z + s.radii[b]);
      std::vector<double> d;
      for (const PlacedGrain& g : s.grains) d.push_back(g.equivalent_diameter);
      std::sort(d.begin(), d.end());
      const double d50 = d.empty() ? 2 * r_mean_ : d[d.size() / 2];
      platen_z_ = top + 0.5 * r_mean_;
      platen_on_ = true;
      platen_vmax_ = o.seat_inertial_number * top / d50 *
                     std::sqrt(o.seat_stress / (o.density * o.density_scale));
    }
  }

  RigidSettleResult Run(const RigidCheckCallback& on_check) {
    RigidSettleResult res;
    RebuildList();
    UpdateTimeStep();
    res.time_step = dt_;
    double kinetic_scale = 0;
    for (size_t b = 0; b < nb_; ++b) kinetic_scale += ball_mass_[b] * o_.gravity * s_.radii[b];
    // Without gravity the seating load sets the scale: its work over a mean ball radius.
    if (platen_on_) kinetic_scale += o_.seat_stress * area_ * r_mean_;
    std::vector<Vec3> f(ng_), t(ng_);
    for (int64_t step = 1;; ++step) {
      Forces(f, t);
      if (step % o_.check_every == 0 || step >= o_.max_steps) {
        const double ratio = UnbalancedRatio(f);
        res.unbalanced_ratio = ratio;
        res.steps = step;
        const bool held = !platen_on_ || std::abs(platen_stress_ - o_.seat_stress) <=
                                             o_.seat_tolerance * o_.seat_stress;
        const double kinetic = Kinetic() / kinetic_scale;
        const bool at_rest = ratio <= o_.equilibrium_ratio && kinetic <= o_.kinetic_ratio && held;
        if (at_rest) {
          res.settled = true;
          break;
        }
        if ((on_check && !on_check({step, ratio, kinetic, platen_stress_})) ||
            step >= o_.max_steps) {
          break;
        }
      }
      Integrate(f, t);
      res.time_step = std::min(res.time_step, dt_);
    }
    res.rebuilds = rebuilds_;
    res.platen_z = platen_z_;
    res.platen_stress = platen_stress_;
    res.positions.resize(nb_);
    for (size_t b = 0; b < nb_; ++b) res.positions[b] = {x_[b].x, x_[b].y, x_[b].z};
    return res;
  }

 private:
  Vec3 Pos(size_t b) const { return {s_.positions[b][0], s_.positions[b][1], s_.positions[b][2]}; }

  // Verlet list of ball pairs of different grains within the list skin.
  void RebuildList() {
    // Every pair of balls of different grains within r_i + r_j + list skin, found on a grid of
    // cells of that largest reach; per ball i its partners j > i in increasing j, in ball order.
    ++rebuilds_;
    const double reach_max = 2 * r_max_ + list_skin_;
    const BallGrid grid(x_, reach_max);
    std::vector<Pair> pairs = CollectByBall<Pair>(
        static_cast<uint32_t>(nb_), kParallelBalls, [&](uint32_t i, std::vector<Pair>& out) {
          const Vec3 xi = x_[i];
          const double ri = s_.radii[i], pre = ri + r_max_ + list_skin_;
          const uint32_t gi = grain_of_[i];
          const size_t first = out.size();
          grid.ForEachNear(i, [&](uint32_t j, const Vec3& xj) {
            if (j <= i) return;
            // The bound with r_max first (it reads only the contiguous copy), then the pair's.
            const double d2 = dem::Norm2(xj - xi);
            if (d2 >= pre * pre || grain_of_[j] == gi) return;
            const double lim = ri + s_.radii[j] + list_skin_;
            if (d2 < lim * lim) out.push_back({i, j, 0});
          });
          std::sort(out.begin() + static_cast<std::ptrdiff_t>(first), out.end(),
                    [](const Pair& p, const Pair& q) { return p.j < q.j; });
          for (size_t k = first; k < out.size(); ++k) {
            const double rj = s_.radii[out[k].j], rmin = std::min(ri, rj);
            out[k].k_n = o_.modulus * kPi * rmin * rmin / (ri + rj);
          }
        });
    std::vector<Vec3> shear;
    // Carry the shear history over (both lists are sorted by (i, j)).
    shear.assign(pairs.size(), Vec3{});
    for (size_t a = 0, b = 0; a < pairs.size() && b < pairs_.size();) {
      const uint64_t ka = (uint64_t{pairs[a].i} << 32) | pairs[a].j;
      const uint64_t kb = (uint64_t{pairs_[b].i} << 32) | pairs_[b].j;
      if (ka == kb) {
        shear[a++] = shear_[b++];
      } else if (ka < kb) {
        ++a;
      } else {
        ++b;
      }
    }
    pairs_ = std::move(pairs);
    shear_ = std::move(shear);
    pf_.assign(pairs_.size(), {});
    pti_.assign(pairs_.size(), {});
    ptj_.assign(pairs_.size(), {});
    // Per grain: its pair slots (slot << 1 | side j), for a deterministic parallel gather.
    std::vector<uint32_t> count(ng_ + 1, 0);
    for (const Pair& p : pairs_) {
      ++count[grain_of_[p.i] + 1];
      ++count[grain_of_[p.j] + 1];
    }
    for (size_t g = 0; g < ng_; ++g) count[g + 1] += count[g];
    gather_off_ = count;
    gather_.assign(count[ng_], 0);
    for (uint32_t p = 0; p < pairs_.size(); ++p) {
      gather_[count[grain_of_[pairs_[p].i]]++] = p << 1;
      gather_[count[grain_of_[pairs_[p].j]]++] = (p << 1) | 1;
    }
    x_build_ = x_;
  }

  // The time step from the stiffness within the skin of each grain (the pairs and walls that it
  // may touch before it has moved half the skin, when this is called again). The pairs are those
  // of the list within r_i + r_j + skin, in list order.
  void UpdateTimeStep() {
    x_step_ = x_;
    std::vector<double> k_sum(ng_, 0);
    for (const Pair& p : pairs_) {
      const double lim = s_.radii[p.i] + s_.radii[p.j] + skin_;
      if (dem::Norm2(x_[p.j] - x_[p.i]) >= lim * lim) continue;
      k_sum[grain_of_[p.i]] += p.k_n;
      k_sum[grain_of_[p.j]] += p.k_n;
    }
    for (uint32_t b = 0; b < nb_; ++b) {
      const double r = s_.radii[b], k_wall = o_.modulus * kPi * r;
      const double reach = r + skin_;
      int walls = (x_[b].z < reach) + (platen_on_ && platen_z_ - x_[b].z < reach + skin_);
      const double R = s_.cylinder_radius;
      if (box_) {
        walls += (R - std::abs(x_[b].x) < reach) + (R - std::abs(x_[b].y) < reach);
      } else {
        walls += R - std::hypot(x_[b].x, x_[b].y) < reach;
      }
      k_sum[grain_of_[b]] += walls * k_wall;
    }
    double dt = 1e300;
    for (size_t g = 0; g < ng_; ++g) {
      if (k_sum[g] <= 0) continue;
      const double ms = mass_[g] * o_.density_scale;
      const double is = min_inertia_[g] * o_.density_scale;
      dt = std::min({dt, std::sqrt(ms / k_sum[g]), std::sqrt(is / (k_sum[g] * rho_[g] * rho_[g]))});
    }
    if (dt == 1e300) {
      // Nothing within reach: a free fall until the next rebuild; the step only has to keep
      // the fastest ball from crossing half the skin between rebuild checks.
      dt = 0;
      for (size_t g = 0; g < ng_; ++g) {
        const double ms = mass_[g] * o_.density_scale;
        const double k = o_.modulus * kPi * r_mean_;
        dt = std::max(dt, std::sqrt(ms / k));
      }
    }
    dt_ = o_.safety_factor * dt;
  }

  void Forces(std::vector<Vec3>& f, std::vector<Vec3>& t) {
    const double ratio = o_.stiffness_ratio, mu = o_.friction, dt = dt_;
    const int64_t np = static_cast<int64_t>(pairs_.size());
#pragma omp parallel for schedule(static) if (np > kParallelPairs)
    for (int64_t p = 0; p < np; ++p) {
      const Pair& c = pairs_[p];
      const Vec3 d = x_[c.j] - x_[c.i];
      const double dist = dem::Norm(d);
      const double delta = s_.radii[c.i] + s_.radii[c.j] - dist;
      if (delta <= 0 || dist <= 0) {
        shear_[p] = {};
        pf_[p] = {};
        pti_[p] = {};
        ptj_[p] = {};
        continue;
      }
      const Vec3 n = (1 / dist) * d;  // from i to j
      const Vec3 cp = x_[c.i] + (s_.radii[c.i] - 0.5 * delta) * n;
      const uint32_t gi = grain_of_[c.i], gj = grain_of_[c.j];
      const Vec3 ai = cp - com_[gi], aj = cp - com_[gj];
      const Vec3 vrel = (v_[gj] + dem::Cross(w_[gj], aj)) - (v_[gi] + dem::Cross(w_[gi], ai));
      const Vec3 vt = vrel - dem::Dot(vrel, n) * n;
      // Shear force on j: rotated onto the current tangent plane, incremented, capped.
      Vec3 fs = shear_[p];
      fs -= dem::Dot(fs, n) * n;
      fs -= (c.k_n / ratio * dt) * vt;
      const double fn = c.k_n * delta;
      const double fs2 = dem::Norm2(fs), cap = mu * fn;
      if (fs2 > cap * cap) fs *= cap / std::sqrt(fs2);
      shear_[p] = fs;
      const Vec3 fj = fn * n + fs;
      pf_[p] = fj;
      ptj_[p] = dem::Cross(aj, fj);
      pti_[p] = dem::Cross(ai, -fj);
    }
    // Walls (frictionless) and gravity, per grain; then the pair gather in a fixed order.
    const double R = s_.cylinder_radius;
    const int64_t ng = static_cast<int64_t>(ng_);
    std::vector<double>& platen_force = platen_force_;
    platen_force.assign(ng_, 0);
    std::vector<double>& platen_k = platen_k_;
    platen_k.assign(ng_, 0);
    wall_force_.assign(ng_, 0);
    wall_contacts_.assign(ng_, 0);
    const double mu_floor = o_.floor_friction, ks_floor = dt / ratio;
#pragma omp parallel for schedule(dynamic, 4) if (nb_ > kParallelBalls)
    for (int64_t g = 0; g < ng; ++g) {
      Vec3 fg{0, 0, -mass_[g] * o_.gravity}, tg{};
      const PlacedGrain& pg = s_.grains[g];
      double wall_force = 0;
      int64_t wall_contacts = 0;
      for (uint32_t b = pg.ball_begin; b < pg.ball_end; ++b) {
        const double r = s_.radii[b], k = o_.modulus * kPi * r;
        const Vec3& x = x_[b];
        Vec3 fb{};
        if (x.z < r) {
          const double fn = k * (r - x.z);
          fb.z += fn;
          if (mu_floor > 0) {
            // Coulomb friction of the floor: incremental shear spring of the ball's floor contact
            // (contact point below the centre), capped at mu F_n. Without it a grain that lands
            // alone on the floor keeps sliding (no net force, so local damping cannot stop it).
            const Vec3 a{x.x - com_[g].x, x.y - com_[g].y, -com_[g].z};
            const Vec3 vc = v_[g] + dem::Cross(w_[g], a);
            Vec3& fs = floor_shear_[b];
            fs.x -= k * ks_floor * vc.x;
            fs.y -= k * ks_floor * vc.y;
            const double fs2 = fs.x * fs.x + fs.y * fs.y, cap = mu_floor * fn;
            if (fs2 > cap * cap) fs *= cap / std::sqrt(fs2);
            const Vec3 ff{fs.x, fs.y, 0};
            fg += ff;
            tg += dem::Cross(a, ff);
          }
        } else {
          floor_shear_[b] = {};
        }
        if (platen_on_ && x.z + r > platen_z_) {
          const double fp = k * (x.z + r - platen_z_);
          fb.z -= fp;
          platen_force[g] += fp;
          platen_k[g] += k;
        }
        if (box_) {
          if (x.x + r > R) fb.x -= k * (x.x + r - R);
          if (x.x - r < -R) fb.x += k * (-R - (x.x - r));
          if (x.y + r > R) fb.y -= k * (x.y + r - R);
          if (x.y - r < -R) fb.y += k * (-R - (x.y - r));
        } else {
          const double rho = std::hypot(x.x, x.y);
          if (rho + r > R && rho > 0) {
            const double s = k * (rho + r - R) / rho;
            fb.x -= s * x.x;
            fb.y -= s * x.y;
          }
        }
        if (fb.x != 0 || fb.y != 0 || fb.z != 0) {
          fg += fb;
          tg += dem::Cross(x - com_[g], fb);
          wall_force += dem::Norm(fb);
          ++wall_contacts;
        }
      }
      wall_force_[g] = wall_force;
      wall_contacts_[g] = wall_contacts;
      for (uint32_t q = gather_off_[g]; q < gather_off_[g + 1]; ++q) {
        const uint32_t p = gather_[q] >> 1;
        if (gather_[q] & 1) {
          fg += pf_[p];
          tg += ptj_[p];
        } else {
          fg -= pf_[p];
          tg += pti_[p];
        }
      }
      f[g] = fg;
      t[g] = tg;
    }
    if (platen_on_) {
      double fp = 0;
      for (double v : platen_force) fp += v;
      platen_stress_ = fp / area_;
      platen_k_sum_ = 0;
      for (double v : platen_k) platen_k_sum_ += v;
    }
  }

  // Mean |unbalanced force| over grains / mean contact force over the contacts, ball-wall ones
  // included (as PFC's ratio; without them a sample whose grains touch only the walls would
  // never count as settled). A ball touching two walls counts as one contact of their
  // resultant (its normal part, the floor's friction aside).
  double UnbalancedRatio(const std::vector<Vec3>& f) const {
    double fsum = 0, csum = 0;
    int64_t count = 0;
    for (size_t g = 0; g < ng_; ++g) {
      fsum += dem::Norm(f[g]);
      csum += wall_force_[g];
      count += wall_contacts_[g];
    }
    for (const Vec3& c : pf_) {
      const double v = dem::Norm(c);
      if (v > 0) {
        csum += v;
        ++count;
      }
    }
    if (count == 0 || !(csum > 0)) return std::numeric_limits<double>::infinity();
    return (fsum / static_cast<double>(ng_)) / (csum / static_cast<double>(count));
  }

  // Translational only, as the bonded settling's criterion (scene.cc KineticSettled): a grain
  // resting on one point may spin about the contact normal with nothing to resist it.
  double Kinetic() const {
    double e = 0;
    for (size_t g = 0; g < ng_; ++g) e += 0.5 * o_.density_scale * mass_[g] * dem::Norm2(v_[g]);
    return e;
  }

  void Integrate(const std::vector<Vec3>& f, const std::vector<Vec3>& t) {
    const double dt = dt_, alpha = o_.local_damping;
    auto damp = [alpha](double force, double vel) {
      return force - alpha * std::abs(force) * (vel > 0 ? 1.0 : vel < 0 ? -1.0 : 0.0);
    };
    const int64_t ng = static_cast<int64_t>(ng_);
    bool bad = false;
#pragma omp parallel for schedule(dynamic, 4) reduction(|| : bad) if (nb_ > kParallelBalls)
    for (int64_t g = 0; g < ng; ++g) {
      const double ms = mass_[g] * o_.density_scale;
      Vec3 fd{damp(f[g].x, v_[g].x), damp(f[g].y, v_[g].y), damp(f[g].z, v_[g].z)};
      Vec3 td{damp(t[g].x, w_[g].x), damp(t[g].y, w_[g].y), damp(t[g].z, w_[g].z)};
      v_[g] += (dt / ms) * fd;
      const auto r = Matrix(q_[g]);
      const auto inv = Inverse(Conjugate(r, inertia0_[g]));
      w_[g] += (dt / o_.density_scale) * Mul(inv, td);
      com_[g] += dt * v_[g];
      // q ← q + dt/2 · (0, ω) ⊗ q, normalised.
      const Vec3& w = w_[g];
      Quat& q = q_[g];
      const Quat dq{-w.x * q.x - w.y * q.y - w.z * q.z, w.x * q.w + w.y * q.z - w.z * q.y,
                    -w.x * q.z + w.y * q.w + w.z * q.x, w.x * q.y - w.y * q.x + w.z * q.w};
      q.w += 0.5 * dt * dq.w;
      q.x += 0.5 * dt * dq.x;
      q.y += 0.5 * dt * dq.y;
      q.z += 0.5 * dt * dq.z;
      const double norm = std::sqrt(q.w * q.w + q.x * q.x + q.y * q.y + q.z * q.z);
      q.w /= norm;
      q.x /= norm;
      q.y /= norm;
      q.z /= norm;
      const auto rn = Matrix(q);
      const PlacedGrain& pg = s_.grains[g];
      for (uint32_t b = pg.ball_begin; b < pg.ball_end; ++b) x_[b] = com_[g] + Mul(rn, offset_[b]);
      bad = bad || !std::isfinite(com_[g].x + com_[g].y + com_[g].z + norm);
    }
    if (bad) {
      throw NumericalError(
          "oedometer: rigid settling produced a non-finite grain position (time step too large "
          "for the contact stiffness?)");
    }
    if (platen_on_) {
      // Proportional servo, PFC style: G = 0.5·A/(k_c·Δt) with k_c the normal stiffness of the
      // balls touching the platen now (at least one ball's), so that one step closes at most half
      // the stress error; speed capped at the approach speed.
      const double k_one = o_.modulus * kPi * r_mean_;
      const double gain = 0.5 * area_ / (std::max(platen_k_sum_, k_one) * dt);
      // Until it first touches the column it approaches at full speed; after that the servo
      // alone moves it, so that a platen that lifts off for an instant while grains rearrange
      // does not hammer back at the approach speed.
      platen_touched_ = platen_touched_ || platen_stress_ > 0;
      const double v = platen_touched_ ? std::clamp(gain * (o_.seat_stress - platen_stress_),
                                                    -platen_vmax_, platen_vmax_)
                                       : platen_vmax_;
      platen_z_ -= v * dt;
    }
    // The list holds every pair within r_i + r_j + skin while no ball has moved more than half
    // the list's extra skin since it was built; the time step holds until a ball has moved
    // half the skin.
    double moved_list = 0, moved_step = 0;
    const int64_t nb = static_cast<int64_t>(nb_);
#pragma omp parallel for schedule(static) \
    reduction(max                         \
              : moved_list, moved_step) if (nb_ > kParallelBalls)
    for (int64_t b = 0; b < nb; ++b) {
      moved_list = std::max(moved_list, dem::Norm2(x_[b] - x_build_[b]));
      moved_step = std::max(moved_step, dem::Norm2(x_[b] - x_step_[b]));
    }
    if (std::sqrt(moved_list) > 0.5 * (list_skin_ - skin_)) RebuildList();
    if (std::sqrt(moved_step) > 0.5 * skin_) UpdateTimeStep();
  }

  const Sample& s_;
  bool box_;
  RigidSettleOptions o_;
  size_t ng_, nb_;
  std::vector<double> mass_, rho_, min_inertia_, ball_mass_;
  std::vector<Vec3> com_, v_, w_, x_, x_build_, x_step_, offset_;
  std::vector<std::array<double, 9>> inertia0_;
  std::vector<Quat> q_;
  std::vector<uint32_t> grain_of_;
  std::vector<Pair> pairs_;
  std::vector<Vec3> shear_, pf_, pti_, ptj_;
  std::vector<uint32_t> gather_off_, gather_;
  double r_mean_ = 0, r_max_ = 0, skin_ = 0, list_skin_ = 0, dt_ = 0, area_ = 0;
  int64_t rebuilds_ = 0;
  bool platen_on_ = false, platen_touched_ = false;
  double platen_z_ = 0, platen_vmax_ = 0, platen_stress_ = 0, platen_k_sum_ = 0;
  std::vector<double> platen_force_, platen_k_;
  std::vector<Vec3> floor_shear_;       // per ball: shear force of its floor contact
  std::vector<double> wall_force_;      // per grain: sum of |ball-wall force| (last Forces)
  std::vector<int64_t> wall_contacts_;  // per grain: balls touching a wall
};

}  // namespace

RigidSettleResult SettleRigid(const Sample& sample, bool box, const RigidSettleOptions& o,
                              const RigidCheckCallback& on_check) {
  auto bad = [](const std::string& m) { throw InvalidArgument("oedometer: " + m); };
  if (sample.grains.empty()) bad("rigid settling: the sample has no grains");
  if (!(o.modulus > 0)) bad(fmt::format("rigid settling: contact modulus {} Pa", o.modulus));
  if (!(o.local_damping >= 0 && o.local_damping < 1)) {
    bad(fmt::format("rigid settling: local damping {} outside [0, 1)", o.local_damping));
  }
  if (!(o.safety_factor > 0 && o.safety_factor <= 1)) {
    bad(fmt::format("rigid settling: safety factor {} outside (0, 1]", o.safety_factor));
  }
  if (!(o.density_scale >= 1))
    bad(fmt::format("rigid settling: density scale {}", o.density_scale));
  if (!(o.skin > 0)) bad(fmt::format("rigid settling: skin {}", o.skin));
  if (!(o.list_skin > 0)) bad(fmt::format("rigid settling: list skin {}", o.list_skin));
  if (!(o.friction >= 0)) bad(fmt::format("rigid settling: friction {}", o.friction));
  if (!(o.floor_friction >= 0)) {
    bad(fmt::format("rigid settling: floor friction {}", o.floor_friction));
  }
  if (!(o.seat_stress >= 0)) bad(fmt::format("rigid settling: seat stress {} Pa", o.seat_stress));
  if (o.seat_stress > 0 && !(o.seat_inertial_number > 0 && o.seat_tolerance > 0)) {
    bad("rigid settling: seat_inertial_number and seat_tolerance must be > 0");
  }
  if (o.check_every <= 0 || o.max_steps <= 0) bad("rigid settling: check_every and max_steps > 0");
  RigidSystem system(sample, box, o);
  return system.Run(on_check);
}

}  // namespace ct2dem::oedometer
