#include "core/sh_basis.h"

#include <cmath>
#include <numbers>

namespace ct2dem::sh {

void NormalizedLegendre(int degree, double theta, std::span<double> out, std::span<double> dtheta) {
  const double x = std::cos(theta);
  const double s = std::sin(theta);
  const int L = degree;
  // Diagonal: ŷ_mm = ŷ_{m-1,m-1} sqrt((2m+1)/(2m)) sin θ.
  double diag = 1.0 / std::sqrt(4.0 * std::numbers::pi);
  for (int m = 0; m <= L; ++m) {
    if (m > 0) diag *= std::sqrt((2.0 * m + 1.0) / (2.0 * m)) * s;
    out[LegendreIndex(m, m)] = diag;
    if (m + 1 <= L) out[LegendreIndex(m + 1, m)] = std::sqrt(2.0 * m + 3.0) * x * diag;
    for (int l = m + 2; l <= L; ++l) {
      const double a = std::sqrt((4.0 * l * l - 1.0) / (static_cast<double>(l) * l - m * m));
      const double b =
          std::sqrt(((l - 1.0) * (l - 1.0) - m * m) / (4.0 * (l - 1.0) * (l - 1.0) - 1.0));
      out[LegendreIndex(l, m)] =
          a * (x * out[LegendreIndex(l - 1, m)] - b * out[LegendreIndex(l - 2, m)]);
    }
  }
  if (dtheta.empty()) return;
  // (1-x²) dP_l^m/dx = -l x P_l^m + (l+m) P_{l-1}^m, and d/dθ = -sin θ d/dx, normalised:
  // dŷ_lm/dθ = (l cos θ ŷ_lm - sqrt((2l+1)/(2l-1) (l-m)(l+m)) ŷ_{l-1,m}) / sin θ.
  const double inv_s = 1.0 / s;
  for (int m = 0; m <= L; ++m) {
    for (int l = m; l <= L; ++l) {
      double value = l * x * out[LegendreIndex(l, m)];
      if (l > m) {
        value -= std::sqrt((2.0 * l + 1.0) / (2.0 * l - 1.0) * (l - m) * (l + m)) *
                 out[LegendreIndex(l - 1, m)];
      }
      dtheta[LegendreIndex(l, m)] = value * inv_s;
    }
  }
}

void EvaluateBasis(int degree, double theta, double phi, std::span<double> out) {
  std::vector<double> p(static_cast<size_t>(LegendreCount(degree)));
  NormalizedLegendre(degree, theta, p);
  for (int l = 0; l <= degree; ++l) {
    out[Index(l, 0)] = p[LegendreIndex(l, 0)];
    for (int m = 1; m <= l; ++m) {
      const double v = std::numbers::sqrt2 * p[LegendreIndex(l, m)];
      out[Index(l, m)] = v * std::cos(m * phi);
      out[Index(l, -m)] = v * std::sin(m * phi);
    }
  }
}

double Evaluate(int degree, std::span<const double> c, double theta, double phi) {
  return EvaluateWithGradient(degree, c, theta, phi).r;
}

RadialSample EvaluateWithGradient(int degree, std::span<const double> c, double theta, double phi) {
  const size_t n = static_cast<size_t>(LegendreCount(degree));
  std::vector<double> p(n), dp(n);
  const bool at_pole = std::sin(theta) < 1e-300;
  if (at_pole) {
    NormalizedLegendre(degree, theta, p);
  } else {
    NormalizedLegendre(degree, theta, p, dp);
  }
  RadialSample out;
  for (int m = 0; m <= degree; ++m) {
    const double cm = std::cos(m * phi), sm = std::sin(m * phi);
    for (int l = m; l <= degree; ++l) {
      const double y = p[LegendreIndex(l, m)];
      const double dy = at_pole ? 0.0 : dp[LegendreIndex(l, m)];
      if (m == 0) {
        const double a = c[Index(l, 0)];
        out.r += a * y;
        out.dr_dtheta += a * dy;
      } else {
        const double a = std::numbers::sqrt2 * c[Index(l, m)];
        const double b = std::numbers::sqrt2 * c[Index(l, -m)];
        out.r += y * (a * cm + b * sm);
        out.dr_dtheta += dy * (a * cm + b * sm);
        out.dr_dphi += y * m * (-a * sm + b * cm);
      }
    }
  }
  return out;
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
