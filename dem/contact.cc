#include "dem/contact.h"

#include <cmath>

namespace ct2dem::dem {

double HertzRestitution(double alpha) {
  // Dimensionless Tsuji impact: x'' = −x^{3/2} − α x^{1/4} x', x(0) = 0, x'(0) = 1 (length and
  // time scaled so that the impact speed is 1); restitution = |x'| when x returns to 0. The
  // contact lasts about 3.2 time units for α = 0; 20000 RK4 steps per unit resolve it to 1e-9.
  auto accel = [alpha](double x, double v) {
    const double xp = x > 0 ? x : 0;
    return -xp * std::sqrt(xp) - alpha * std::sqrt(std::sqrt(xp)) * v;
  };
  double x = 0, v = 1;
  const double h = 5e-5;
  for (int it = 0; it < 2000000; ++it) {
    const double k1x = v, k1v = accel(x, v);
    const double k2x = v + 0.5 * h * k1v, k2v = accel(x + 0.5 * h * k1x, v + 0.5 * h * k1v);
    const double k3x = v + 0.5 * h * k2v, k3v = accel(x + 0.5 * h * k2x, v + 0.5 * h * k2v);
    const double k4x = v + h * k3v, k4v = accel(x + h * k3x, v + h * k3v);
    const double xn = x + h / 6 * (k1x + 2 * k2x + 2 * k3x + k4x);
    const double vn = v + h / 6 * (k1v + 2 * k2v + 2 * k3v + k4v);
    if (xn <= 0 && it > 0) {
      // Linear interpolation of v at the crossing (error O(h²) on a smooth v).
      const double s = x / (x - xn);
      return -(v + s * (vn - v));
    }
    x = xn;
    v = vn;
    if (v >= 0 && x <= 1e-12 && it > 10) return 0;  // stuck: fully damped
  }
  return 0;
}

double HertzDampingAlpha(double restitution) {
  if (restitution >= 1) return 0;
  // e(α) decreases monotonically; bracket then bisect.
  double lo = 0, hi = 1;
  while (HertzRestitution(hi) > restitution && hi < 1e3) hi *= 2;
  for (int it = 0; it < 40; ++it) {
    const double mid = 0.5 * (lo + hi);
    if (HertzRestitution(mid) > restitution) {
      lo = mid;
    } else {
      hi = mid;
    }
  }
  return 0.5 * (lo + hi);
}

}  // namespace ct2dem::dem
