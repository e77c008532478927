#include "imaging/phantom/internal/grain.h"

#include <algorithm>
#include <cmath>
#include <numbers>

#include "core/sh_basis.h"

namespace ct2dem::phantom::internal {
namespace {

constexpr double kPi = std::numbers::pi;

Vec3 GrainFromWorld(const Mat3& r, const Vec3& u) {
  return {r[0] * u[0] + r[3] * u[1] + r[6] * u[2], r[1] * u[0] + r[4] * u[1] + r[7] * u[2],
          r[2] * u[0] + r[5] * u[1] + r[8] * u[2]};
}

// Unit direction of cube-map node (face, u, v): face = 2·axis + (negative ? 1 : 0).
Vec3 CubeDirection(int face, double u, double v) {
  const int axis = face / 2;
  const double sign = face % 2 ? -1.0 : 1.0;
  Vec3 d{};
  const int b = axis == 0 ? 1 : 0;
  const int c = axis == 2 ? 1 : 2;
  d[axis] = sign;
  d[b] = u;
  d[c] = v;
  const double inv = 1.0 / std::sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2]);
  return {d[0] * inv, d[1] * inv, d[2] * inv};
}

}  // namespace

ShEvaluator::ShEvaluator(int degree) : degree_(degree) {
  const int L = degree;
  diag_.assign(static_cast<size_t>(L) + 1, 0.0);
  sub_.assign(static_cast<size_t>(L) + 1, 0.0);
  a_.assign(static_cast<size_t>(sh::LegendreCount(L)), 0.0);
  b_.assign(a_.size(), 0.0);
  for (int m = 0; m <= L; ++m) {
    if (m > 0) diag_[static_cast<size_t>(m)] = std::sqrt((2.0 * m + 1.0) / (2.0 * m));
    sub_[static_cast<size_t>(m)] = std::sqrt(2.0 * m + 3.0);
    for (int l = m + 2; l <= L; ++l) {
      const size_t k = static_cast<size_t>(sh::LegendreIndex(l, m));
      a_[k] = std::sqrt((4.0 * l * l - 1.0) / (static_cast<double>(l) * l - m * m));
      b_[k] = std::sqrt(((l - 1.0) * (l - 1.0) - m * m) / (4.0 * (l - 1.0) * (l - 1.0) - 1.0));
    }
  }
  for (int m = 0; m <= L; ++m) {
    for (int l = m; l <= L; ++l) {
      const size_t k = static_cast<size_t>(sh::LegendreIndex(l, m));
      am_.push_back(l >= m + 2 ? a_[k] : 0.0);
      bm_.push_back(l >= m + 2 ? b_[k] : 0.0);
    }
  }
}

std::vector<double> ShEvaluator::Pack(const std::vector<double>& c) const {
  std::vector<double> packed;
  packed.reserve(static_cast<size_t>((degree_ + 1) * (degree_ + 2)));
  for (int m = 0; m <= degree_; ++m) {
    for (int l = m; l <= degree_; ++l) {
      packed.push_back(c[static_cast<size_t>(sh::Index(l, m))]);
      packed.push_back(m > 0 ? c[static_cast<size_t>(sh::Index(l, -m))] : 0.0);
    }
  }
  return packed;
}

double ShEvaluator::EvalPacked(const double* q, double x, double y, double z) const {
  const int L = degree_;
  const double ct = z;
  const double st = std::sqrt(x * x + y * y);
  double cp = 1.0, sp = 0.0;
  if (st > 1e-300) {
    cp = x / st;
    sp = y / st;
  }
  double pmm = 0.5 / std::sqrt(kPi);
  double cm = 1.0, sm = 0.0;
  double r = 0.0;
  const double* a = am_.data();
  const double* b = bm_.data();
  for (int m = 0; m <= L; ++m) {
    if (m > 0) {
      pmm *= diag_[static_cast<size_t>(m)] * st;
      const double cn = cm * cp - sm * sp;
      sm = sm * cp + cm * sp;
      cm = cn;
    }
    const int count = L - m + 1;
    double sa = q[0] * pmm, sb = q[1] * pmm;
    if (count > 1) {
      double p0 = pmm;
      double p1 = sub_[static_cast<size_t>(m)] * ct * pmm;
      sa += q[2] * p1;
      sb += q[3] * p1;
      for (int j = 2; j < count; ++j) {
        const double p2 = a[j] * (ct * p1 - b[j] * p0);
        sa += q[2 * j] * p2;
        sb += q[2 * j + 1] * p2;
        p0 = p1;
        p1 = p2;
      }
    }
    r += m == 0 ? sa : std::numbers::sqrt2 * (sa * cm + sb * sm);
    q += 2 * count;
    a += count;
    b += count;
  }
  return r;
}

double ShEvaluator::Eval(const double* c, double x, double y, double z) const {
  const int L = degree_;
  const double ct = z;
  const double st = std::sqrt(x * x + y * y);
  double cp = 1.0, sp = 0.0;
  if (st > 1e-300) {
    cp = x / st;
    sp = y / st;
  }
  double pmm = 0.5 / std::sqrt(kPi);
  double cm = 1.0, sm = 0.0;
  double r = 0.0;
  for (int m = 0; m <= L; ++m) {
    if (m > 0) {
      pmm *= diag_[static_cast<size_t>(m)] * st;
      const double cn = cm * cp - sm * sp;
      sm = sm * cp + cm * sp;
      cm = cn;
    }
    double sa = c[sh::Index(m, m)] * pmm;
    double sb = m > 0 ? c[sh::Index(m, -m)] * pmm : 0.0;
    if (m < L) {
      double p0 = pmm;
      double p1 = sub_[static_cast<size_t>(m)] * ct * pmm;
      sa += c[sh::Index(m + 1, m)] * p1;
      if (m > 0) sb += c[sh::Index(m + 1, -m)] * p1;
      for (int l = m + 2; l <= L; ++l) {
        const size_t k = static_cast<size_t>(sh::LegendreIndex(l, m));
        const double p2 = a_[k] * (ct * p1 - b_[k] * p0);
        sa += c[sh::Index(l, m)] * p2;
        if (m > 0) sb += c[sh::Index(l, -m)] * p2;
        p0 = p1;
        p1 = p2;
      }
    }
    r += m == 0 ? sa : std::numbers::sqrt2 * (sa * cm + sb * sm);
  }
  return r;
}

double AnalyticShape::Radius(const ShEvaluator& eval, const Vec3& u) const {
  const double q = u[0] * u[0] / (semi_axes[0] * semi_axes[0]) +
                   u[1] * u[1] / (semi_axes[1] * semi_axes[1]) +
                   u[2] * u[2] / (semi_axes[2] * semi_axes[2]);
  double r = 1.0 / std::sqrt(q);
  if (roughness > 0 && !perturbation.empty()) {
    r *= 1.0 + roughness * eval.Eval(perturbation.data(), u[0], u[1], u[2]);
  }
  return r;
}

AnalyticShape DrawShape(double diameter, double elongation, double flatness, double roughness,
                        int perturbation_degree, Rng& rng) {
  // Axis ratios scatter by ~10 % (lognormal) around the means: sands vary grain to grain.
  const double q1 = std::clamp(elongation * std::exp(0.1 * rng.Normal()), 0.35, 1.0);
  const double q2 = std::clamp(flatness * std::exp(0.1 * rng.Normal()), 0.35, 1.0);
  AnalyticShape s;
  const double a = 0.5 * diameter / std::cbrt(q1 * q1 * q2);
  s.semi_axes = {a, q1 * a, q1 * q2 * a};
  s.roughness = roughness;
  s.perturbation_degree = perturbation_degree;
  if (roughness > 0 && perturbation_degree >= 2) {
    // Coefficient variance ∝ l^-3, so the power per degree falls as ~l^-2 (a rough, not noisy,
    // surface); degrees 0 and 1 (size and shift) are left out. Scaled to unit RMS on the sphere:
    // ∫ P² dΩ = Σ g² = 4π.
    s.perturbation.assign(static_cast<size_t>(sh::CoefficientCount(perturbation_degree)), 0.0);
    double sum = 0;
    for (int l = 2; l <= perturbation_degree; ++l) {
      const double sigma = std::pow(static_cast<double>(l), -1.5);
      for (int m = -l; m <= l; ++m) {
        const double g = sigma * rng.Normal();
        s.perturbation[static_cast<size_t>(sh::Index(l, m))] = g;
        sum += g * g;
      }
    }
    const double f = std::sqrt(4.0 * kPi / sum);
    for (double& g : s.perturbation) g *= f;
  }
  return s;
}

std::vector<double> FitSh(const AnalyticShape& shape, int degree) {
  const int L = degree;
  const int n_theta = 3 * L;
  const int n_phi = 6 * L;
  std::vector<double> x, w;
  sh::GaussLegendre(n_theta, x, w);
  const ShEvaluator pert(std::max(shape.perturbation_degree, 0));
  std::vector<double> cos_t(static_cast<size_t>((L + 1) * n_phi)), sin_t(cos_t.size());
  for (int m = 0; m <= L; ++m) {
    for (int j = 0; j < n_phi; ++j) {
      const double phi = 2.0 * kPi * j / n_phi;
      cos_t[static_cast<size_t>(m * n_phi + j)] = std::cos(m * phi);
      sin_t[static_cast<size_t>(m * n_phi + j)] = std::sin(m * phi);
    }
  }
  std::vector<double> c(static_cast<size_t>(sh::CoefficientCount(L)), 0.0);
  std::vector<double> p(static_cast<size_t>(sh::LegendreCount(L)));
  std::vector<double> f(static_cast<size_t>(n_phi));
  const double dphi = 2.0 * kPi / n_phi;
  for (int i = 0; i < n_theta; ++i) {
    const double ct = x[static_cast<size_t>(i)];
    const double st = std::sqrt(1.0 - ct * ct);
    for (int j = 0; j < n_phi; ++j) {
      const double phi = 2.0 * kPi * j / n_phi;
      f[static_cast<size_t>(j)] = shape.Radius(pert, {st * std::cos(phi), st * std::sin(phi), ct});
    }
    sh::NormalizedLegendre(L, std::acos(ct), p);
    const double wi = w[static_cast<size_t>(i)] * dphi;
    for (int m = 0; m <= L; ++m) {
      double am = 0, bm = 0;
      for (int j = 0; j < n_phi; ++j) {
        am += f[static_cast<size_t>(j)] * cos_t[static_cast<size_t>(m * n_phi + j)];
        bm += f[static_cast<size_t>(j)] * sin_t[static_cast<size_t>(m * n_phi + j)];
      }
      const double scale = m == 0 ? 1.0 : std::numbers::sqrt2;
      for (int l = m; l <= L; ++l) {
        const double y = p[static_cast<size_t>(sh::LegendreIndex(l, m))] * wi * scale;
        c[static_cast<size_t>(sh::Index(l, m))] += y * am;
        if (m > 0) c[static_cast<size_t>(sh::Index(l, -m))] += y * bm;
      }
    }
  }
  return c;
}

double FitError(const AnalyticShape& shape, const std::vector<double>& coefficients, int degree,
                int samples) {
  const ShEvaluator eval(degree);
  const ShEvaluator pert(std::max(shape.perturbation_degree, 0));
  double worst = 0;
  for (const Vec3& u : FibonacciSphere(samples)) {
    const double fit = eval.Eval(coefficients.data(), u[0], u[1], u[2]);
    worst = std::max(worst, std::abs(fit - shape.Radius(pert, u)));
  }
  return worst;
}

Vec3 VolumeCentroid(const ShEvaluator& eval, const std::vector<double>& c) {
  const std::vector<double> packed = eval.Pack(c);
  const int L = eval.degree();
  const int n_theta = 2 * L + 2;
  const int n_phi = 4 * L + 4;
  std::vector<double> x, w;
  sh::GaussLegendre(n_theta, x, w);
  double volume = 0;
  Vec3 moment{};
  for (int i = 0; i < n_theta; ++i) {
    const double ct = x[static_cast<size_t>(i)];
    const double st = std::sqrt(1.0 - ct * ct);
    for (int j = 0; j < n_phi; ++j) {
      const double phi = 2.0 * kPi * j / n_phi;
      const Vec3 u{st * std::cos(phi), st * std::sin(phi), ct};
      const double r = eval.EvalPacked(packed.data(), u[0], u[1], u[2]);
      const double wr = w[static_cast<size_t>(i)] * r * r * r;
      volume += wr / 3.0;
      for (int k = 0; k < 3; ++k) moment[k] += wr * r / 4.0 * u[k];
    }
  }
  return {moment[0] / volume, moment[1] / volume, moment[2] / volume};
}

Mat3 RandomRotation(Rng& rng) {
  const double u1 = rng.Uniform(), u2 = rng.Uniform(), u3 = rng.Uniform();
  const double a = std::sqrt(1.0 - u1), b = std::sqrt(u1);
  const double qx = a * std::sin(2 * kPi * u2), qy = a * std::cos(2 * kPi * u2);
  const double qz = b * std::sin(2 * kPi * u3), qw = b * std::cos(2 * kPi * u3);
  return {1 - 2 * (qy * qy + qz * qz), 2 * (qx * qy - qz * qw),     2 * (qx * qz + qy * qw),
          2 * (qx * qy + qz * qw),     1 - 2 * (qx * qx + qz * qz), 2 * (qy * qz - qx * qw),
          2 * (qx * qz - qy * qw),     2 * (qy * qz + qx * qw),     1 - 2 * (qx * qx + qy * qy)};
}

std::vector<Vec3> FibonacciSphere(int n) {
  std::vector<Vec3> out(static_cast<size_t>(n));
  const double golden = kPi * (3.0 - std::sqrt(5.0));
  for (int k = 0; k < n; ++k) {
    const double z = 1.0 - (2.0 * k + 1.0) / n;
    const double rho = std::sqrt(std::max(0.0, 1.0 - z * z));
    const double phi = golden * k;
    out[static_cast<size_t>(k)] = {rho * std::cos(phi), rho * std::sin(phi), z};
  }
  return out;
}

void RadialTable::Build(const ShEvaluator& eval, const std::vector<double>& c,
                        const Mat3& world_from_grain, int n) {
  const std::vector<double> packed = eval.Pack(c);
  n_ = n;
  half_ = 0.5 * (n - 1);
  std::vector<double> v(static_cast<size_t>(6 * n * n));
  std::vector<Vec3> dirs(v.size());
  for (int face = 0; face < 6; ++face) {
    for (int i = 0; i < n; ++i) {
      for (int j = 0; j < n; ++j) {
        const size_t k = (static_cast<size_t>(face) * n + i) * n + j;
        dirs[k] = CubeDirection(face, -1.0 + 2.0 * i / (n - 1), -1.0 + 2.0 * j / (n - 1));
        const Vec3 g = GrainFromWorld(world_from_grain, dirs[k]);
        v[k] = eval.EvalPacked(packed.data(), g[0], g[1], g[2]);
      }
    }
  }
  double d2u = 0, d2v = 0, slope = 0;
  double rmax = -INFINITY, rmin = INFINITY;
  for (int face = 0; face < 6; ++face) {
    for (int i = 0; i < n; ++i) {
      for (int j = 0; j < n; ++j) {
        const size_t k = (static_cast<size_t>(face) * n + i) * n + j;
        rmax = std::max(rmax, v[k]);
        rmin = std::min(rmin, v[k]);
        if (i > 0 && i < n - 1) d2u = std::max(d2u, std::abs(v[k + n] - 2 * v[k] + v[k - n]));
        if (j > 0 && j < n - 1) d2v = std::max(d2v, std::abs(v[k + 1] - 2 * v[k] + v[k - 1]));
        for (size_t other : {k + static_cast<size_t>(n), k + 1}) {
          if ((other == k + 1 && j == n - 1) || (other != k + 1 && i == n - 1)) continue;
          const Vec3& a = dirs[k];
          const Vec3& b = dirs[other];
          const double dot = std::clamp(a[0] * b[0] + a[1] * b[1] + a[2] * b[2], -1.0, 1.0);
          slope = std::max(slope, std::abs(v[other] - v[k]) / std::acos(dot));
        }
      }
    }
  }
  values_.assign(v.begin(), v.end());
  // Bilinear error ≤ h²/8 (|f_uu| + |f_vv|); the second differences estimate h² f''; doubled
  // because the differences are taken at nodes, not at the worst point. Plus float rounding.
  tolerance_ = 2.0 * (d2u + d2v) / 8.0 + 1e-6 * rmax;
  max_radius_ = rmax + tolerance_;
  min_radius_ = rmin - tolerance_;
  // The tangential slope |∇r| at a node is at most the two one-sided slopes combined; the
  // factor 2 covers the non-orthogonal u, v directions near the face corners.
  max_tan_ = 2.0 * slope / std::max(min_radius_, 1e-12);
}

double Grain::ExactRadius(const ShEvaluator& eval, const Vec3& u) const {
  const Vec3 g = GrainFromWorld(rotation, u);
  return scale * eval.EvalPacked(packed.data(), g[0], g[1], g[2]);
}

void Grain::MakeFineSamples(const ShEvaluator& eval, int count) {
  fine.resize(static_cast<size_t>(count));
  const std::vector<Vec3> dirs = FibonacciSphere(count);
  for (size_t k = 0; k < dirs.size(); ++k) {
    const Vec3 g = GrainFromWorld(rotation, dirs[k]);
    const double r = eval.EvalPacked(packed.data(), g[0], g[1], g[2]);
    fine[k] = {r * dirs[k][0], r * dirs[k][1], r * dirs[k][2]};
  }
}

}  // namespace ct2dem::phantom::internal
