#include "core/sh_basis.h"

#include <algorithm>
#include <cmath>
#include <memory>
#include <numbers>

namespace ct2dem::sh {

namespace {

// Factors of the fully normalised recurrences, per LegendreIndex(l, m):
//   ŷ_mm = diag_m sin θ ŷ_{m-1,m-1},   diag_m = sqrt((2m+1)/(2m));
//   ŷ_lm = a_lm (cos θ ŷ_{l-1,m} − b_lm ŷ_{l-2,m}) for l > m, with a_{m+1,m} = sqrt(2m+3),
//          b_{m+1,m} = 0, and for l ≥ m+2 a = sqrt((4l²−1)/(l²−m²)),
//          b = sqrt(((l−1)²−m²)/(4(l−1)²−1));
//   dŷ_lm/dθ = (l cos θ ŷ_lm − e_lm ŷ_{l-1,m}) / sin θ, e_lm = sqrt((2l+1)/(2l−1)(l−m)(l+m)).
struct Recurrence {
  explicit Recurrence(int degree)
      : a(static_cast<size_t>(LegendreCount(degree))),
        b(a.size()),
        e(a.size()),
        diag(static_cast<size_t>(degree) + 1) {
    diag[0] = 1.0;
    for (int m = 1; m <= degree; ++m) {
      diag[static_cast<size_t>(m)] = std::sqrt((2.0 * m + 1.0) / (2.0 * m));
    }
    for (int m = 0; m <= degree; ++m) {
      for (int l = m + 1; l <= degree; ++l) {
        const size_t k = static_cast<size_t>(LegendreIndex(l, m));
        if (l == m + 1) {
          a[k] = std::sqrt(2.0 * m + 3.0);
          b[k] = 0.0;
        } else {
          a[k] = std::sqrt((4.0 * l * l - 1.0) / (static_cast<double>(l) * l - m * m));
          b[k] = std::sqrt(((l - 1.0) * (l - 1.0) - m * m) / (4.0 * (l - 1.0) * (l - 1.0) - 1.0));
        }
        e[k] = std::sqrt((2.0 * l + 1.0) / (2.0 * l - 1.0) * (l - m) * (l + m));
      }
    }
  }
  std::vector<double> a, b, e, diag;
};

// Immutable after its thread-safe initialisation; degrees above it get a table of their own.
const Recurrence& Tabulated() {
  static const Recurrence table(kTabulatedDegree);
  return table;
}

constexpr double kY00 = 0.28209479177387814;  // 1/sqrt(4π)

// Runs the recurrence for every m and l ≤ L at (cos θ, sin θ), calling visit(l, m, ŷ_lm,
// ŷ_{l-1,m}) in the order m = 0..L, l = m..L (ŷ_{m-1,m} = 0), with (cos mφ, sin mφ) passed to
// begin_m(m, cos, sin) before each m. Stops early once ŷ_mm underflows to 0 (all further
// values are 0).
template <class BeginM, class Visit>
void RunRecurrence(int degree, const Direction& d, const Recurrence& rc, BeginM&& begin_m,
                   Visit&& visit) {
  const double x = d.cos_theta, s = d.sin_theta;
  double diag = kY00;
  double cm = 1.0, sm = 0.0;
  for (int m = 0; m <= degree; ++m) {
    if (m > 0) {
      diag *= rc.diag[static_cast<size_t>(m)] * s;
      if (diag == 0.0) break;
      const double c_next = cm * d.cos_phi - sm * d.sin_phi;
      sm = sm * d.cos_phi + cm * d.sin_phi;
      cm = c_next;
    }
    begin_m(m, cm, sm);
    double p2 = 0.0, p1 = diag;
    visit(m, m, p1, 0.0);
    for (int l = m + 1; l <= degree; ++l) {
      const size_t k = static_cast<size_t>(LegendreIndex(l, m));
      const double p = rc.a[k] * (x * p1 - rc.b[k] * p2);
      visit(l, m, p, p1);
      p2 = p1;
      p1 = p;
    }
  }
}

template <bool kGradient>
RadialSample Sum(int degree, std::span<const double> c, const Direction& d) {
  const Recurrence* rc = &Tabulated();
  std::unique_ptr<Recurrence> own;
  if (degree > kTabulatedDegree) {
    own = std::make_unique<Recurrence>(degree);
    rc = own.get();
  }
  const bool at_pole = !(d.sin_theta >= 1e-300);
  const double inv_s = at_pole ? 0.0 : 1.0 / d.sin_theta;
  const double x = d.cos_theta;
  RadialSample out;
  double am = 0, bm = 0, dam = 0, dbm = 0, cos_m = 1, sin_m = 0;
  int cur_m = -1;
  auto flush = [&]() {
    if (cur_m < 0) return;
    const double f = cur_m == 0 ? 1.0 : std::numbers::sqrt2;
    out.r += f * (am * cos_m + bm * sin_m);
    if constexpr (kGradient) {
      out.dr_dtheta += f * (dam * cos_m + dbm * sin_m);
      out.dr_dphi += f * cur_m * (-am * sin_m + bm * cos_m);
    }
  };
  RunRecurrence(
      degree, d, *rc,
      [&](int m, double cm, double sm) {
        flush();
        cur_m = m;
        cos_m = cm;
        sin_m = sm;
        am = bm = dam = dbm = 0;
      },
      [&](int l, int m, double p, double p_prev) {
        const double ca = c[static_cast<size_t>(Index(l, m))];
        const double cb = m > 0 ? c[static_cast<size_t>(Index(l, -m))] : 0.0;
        am += ca * p;
        bm += cb * p;
        if constexpr (kGradient) {
          double dp = l * x * p;
          if (l > m) dp -= rc->e[static_cast<size_t>(LegendreIndex(l, m))] * p_prev;
          dp *= inv_s;
          dam += ca * dp;
          dbm += cb * dp;
        }
      });
  flush();
  if (at_pole) out.dr_dtheta = out.dr_dphi = 0;
  return out;
}

}  // namespace

Direction Direction::FromAngles(double theta, double phi) {
  return {std::cos(theta), std::sin(theta), std::cos(phi), std::sin(phi)};
}

Direction Direction::FromVector(double x, double y, double z) {
  const double rxy = std::hypot(x, y);
  const double rho = std::hypot(rxy, z);
  Direction d;
  d.cos_theta = z / rho;
  d.sin_theta = rxy / rho;
  if (rxy > 0) {
    d.cos_phi = x / rxy;
    d.sin_phi = y / rxy;
  }
  return d;
}

void NormalizedLegendre(int degree, double theta, std::span<double> out, std::span<double> dtheta) {
  const Recurrence* rc = &Tabulated();
  std::unique_ptr<Recurrence> own;
  if (degree > kTabulatedDegree) {
    own = std::make_unique<Recurrence>(degree);
    rc = own.get();
  }
  const double x = std::cos(theta);
  const double s = std::sin(theta);
  const int L = degree;
  std::fill(out.begin(), out.begin() + LegendreCount(L), 0.0);
  const Direction d{x, s, 1.0, 0.0};
  RunRecurrence(
      L, d, *rc, [](int, double, double) {},
      [&](int l, int m, double p, double) { out[static_cast<size_t>(LegendreIndex(l, m))] = p; });
  if (dtheta.empty()) return;
  const double inv_s = 1.0 / s;
  for (int m = 0; m <= L; ++m) {
    for (int l = m; l <= L; ++l) {
      const size_t k = static_cast<size_t>(LegendreIndex(l, m));
      double value = l * x * out[k];
      if (l > m) value -= rc->e[k] * out[static_cast<size_t>(LegendreIndex(l - 1, m))];
      dtheta[k] = value * inv_s;
    }
  }
}

void EvaluateBasis(int degree, double theta, double phi, std::span<double> out) {
  const Recurrence* rc = &Tabulated();
  std::unique_ptr<Recurrence> own;
  if (degree > kTabulatedDegree) {
    own = std::make_unique<Recurrence>(degree);
    rc = own.get();
  }
  std::fill(out.begin(), out.begin() + CoefficientCount(degree), 0.0);
  double cm = 1, sm = 0;
  RunRecurrence(
      degree, Direction::FromAngles(theta, phi), *rc,
      [&](int, double c, double s) {
        cm = std::numbers::sqrt2 * c;
        sm = std::numbers::sqrt2 * s;
      },
      [&](int l, int m, double p, double) {
        if (m == 0) {
          out[static_cast<size_t>(Index(l, 0))] = p;
        } else {
          out[static_cast<size_t>(Index(l, m))] = p * cm;
          out[static_cast<size_t>(Index(l, -m))] = p * sm;
        }
      });
}

double Evaluate(int degree, std::span<const double> c, double theta, double phi) {
  return Sum<false>(degree, c, Direction::FromAngles(theta, phi)).r;
}

double Evaluate(int degree, std::span<const double> c, const Direction& direction) {
  return Sum<false>(degree, c, direction).r;
}

RadialSample EvaluateWithGradient(int degree, std::span<const double> c, double theta, double phi) {
  return Sum<true>(degree, c, Direction::FromAngles(theta, phi));
}

RadialSample EvaluateWithGradient(int degree, std::span<const double> c,
                                  const Direction& direction) {
  return Sum<true>(degree, c, direction);
}

void GaussLegendre(int n, std::vector<double>& nodes, std::vector<double>& weights) {
  nodes.assign(static_cast<size_t>(n), 0.0);
  weights.assign(static_cast<size_t>(n), 0.0);
  for (int i = 0; i < (n + 1) / 2; ++i) {
    // Tricomi's initial guess, then Newton on P_n.
    double x = std::cos(std::numbers::pi * (i + 0.75) / (n + 0.5));
    double dp = 1.0;
    for (int iter = 0; iter < 100; ++iter) {
      double p0 = 1.0, p1 = x;
      for (int k = 2; k <= n; ++k) {
        const double p2 = ((2.0 * k - 1.0) * x * p1 - (k - 1.0) * p0) / k;
        p0 = p1;
        p1 = p2;
      }
      if (n == 1) {
        p1 = x;
        p0 = 1.0;
      }
      dp = n * (x * p1 - p0) / (x * x - 1.0);
      const double dx = p1 / dp;
      x -= dx;
      if (std::abs(dx) < 1e-16) break;
    }
    // Recompute the derivative at the converged node for the weight.
    double p0 = 1.0, p1 = x;
    for (int k = 2; k <= n; ++k) {
      const double p2 = ((2.0 * k - 1.0) * x * p1 - (k - 1.0) * p0) / k;
      p0 = p1;
      p1 = p2;
    }
    if (n == 1) p0 = 1.0;
    dp = n * (x * p1 - p0) / (x * x - 1.0);
    const double w = 2.0 / ((1.0 - x * x) * dp * dp);
    nodes[static_cast<size_t>(i)] = -x;
    nodes[static_cast<size_t>(n - 1 - i)] = x;
    weights[static_cast<size_t>(i)] = w;
    weights[static_cast<size_t>(n - 1 - i)] = w;
  }
}

SurfaceMeasures MeasureSurface(int degree, std::span<const double> c, int n_theta) {
  if (n_theta <= 0) n_theta = 4 * degree + 8;
  const int n_phi = 2 * n_theta;
  std::vector<double> x, w;
  GaussLegendre(n_theta, x, w);
  const size_t n = static_cast<size_t>(LegendreCount(degree));
  std::vector<double> p(n), dp(n);
  // Per ring: a_m(θ) = Σ_l c_lm ŷ_lm, so r(θ,φ) = Σ_m a_m cos mφ + b_m sin mφ.
  std::vector<double> a(static_cast<size_t>(degree) + 1), b(a.size()), da(a.size()), db(a.size());
  SurfaceMeasures out;
  out.min_radius = INFINITY;
  const double dphi = 2.0 * std::numbers::pi / n_phi;
  for (int i = 0; i < n_theta; ++i) {
    const double theta = std::acos(x[static_cast<size_t>(i)]);
    const double s = std::sin(theta);
    NormalizedLegendre(degree, theta, p, dp);
    for (int m = 0; m <= degree; ++m) {
      double am = 0, bm = 0, dam = 0, dbm = 0;
      for (int l = m; l <= degree; ++l) {
        const double y = p[LegendreIndex(l, m)], dy = dp[LegendreIndex(l, m)];
        const double f = m == 0 ? 1.0 : std::numbers::sqrt2;
        am += f * c[Index(l, m)] * y;
        dam += f * c[Index(l, m)] * dy;
        if (m > 0) {
          bm += f * c[Index(l, -m)] * y;
          dbm += f * c[Index(l, -m)] * dy;
        }
      }
      a[static_cast<size_t>(m)] = am;
      b[static_cast<size_t>(m)] = bm;
      da[static_cast<size_t>(m)] = dam;
      db[static_cast<size_t>(m)] = dbm;
    }
    double ring_v = 0, ring_a = 0;
    for (int j = 0; j < n_phi; ++j) {
      const double phi = j * dphi;
      double r = 0, rt = 0, rp = 0;
      for (int m = 0; m <= degree; ++m) {
        const double cm = std::cos(m * phi), sm = std::sin(m * phi);
        const size_t k = static_cast<size_t>(m);
        r += a[k] * cm + b[k] * sm;
        rt += da[k] * cm + db[k] * sm;
        rp += m * (-a[k] * sm + b[k] * cm);
      }
      out.min_radius = std::min(out.min_radius, r);
      ring_v += r * r * r / 3.0;
      // dA = r sqrt((r² + r_θ²) sin²θ + r_φ²) dθ dφ; with dθ = dx / sin θ:
      ring_a += r * std::sqrt((r * r + rt * rt) * s * s + rp * rp) / s;
    }
    out.volume += w[static_cast<size_t>(i)] * ring_v * dphi;
    out.area += w[static_cast<size_t>(i)] * ring_a * dphi;
  }
  return out;
}

}  // namespace ct2dem::sh
