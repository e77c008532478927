#include "shape/descriptors.h"

#include <algorithm>
#include <cmath>
#include <numbers>

namespace ct2dem::shape {

int DescriptorRings(int degree) { return std::max(2 * degree + 8, 24); }

CurvatureFields Curvatures(const GridFields& f, const ShTransform& grid) {
  const int nt = grid.n_theta(), np = grid.n_phi();
  const double dphi = 2.0 * std::numbers::pi / np;
  CurvatureFields out;
  out.mean.resize(grid.size());
  out.max.resize(grid.size());
  out.cos_radial.resize(grid.size());
  out.area.resize(grid.size());
  for (int i = 0; i < nt; ++i) {
    const double th = grid.theta(i), s = std::sin(th), c = std::cos(th);
    const double w = grid.weight(i) * dphi;
    for (int j = 0; j < np; ++j) {
      const size_t k = static_cast<size_t>(i) * static_cast<size_t>(np) + static_cast<size_t>(j);
      const double r = f.r[k], rt = f.r_t[k], rp = f.r_p[k];
      const double rtt = f.r_tt[k], rtp = f.r_tp[k], rpp = f.r_pp[k];
      // Components in the orthonormal frame (e_r, e_θ, e_φ):
      //   X_θ = (r_θ, r, 0), X_φ = (r_φ, 0, r s), X_θθ = (r_θθ − r, 2 r_θ, 0),
      //   X_θφ = (r_θφ, r_φ, r_θ s + r c), X_φφ = (r_φφ − r s², −r s c, 2 r_φ s).
      const double nx = r * r * s, ny = -rt * r * s, nz = -r * rp;  // X_θ × X_φ, outward
      const double nn = std::sqrt(nx * nx + ny * ny + nz * nz);
      const double e = rt * rt + r * r, ff = rt * rp, g = rp * rp + r * r * s * s;
      const double l2 = ((rtt - r) * nx + 2 * rt * ny) / nn;
      const double m2 = (rtp * nx + rp * ny + (rt * s + r * c) * nz) / nn;
      const double n2 = ((rpp - r * s * s) * nx - r * s * c * ny + 2 * rp * s * nz) / nn;
      const double det = e * g - ff * ff;
      // With the outward normal a convex surface has negative normal curvature; flip so that
      // a sphere of radius R has κ = +1/R.
      const double h = -(e * n2 - 2 * ff * m2 + g * l2) / (2 * det);
      const double kg = (l2 * n2 - m2 * m2) / det;
      out.mean[k] = h;
      out.max[k] = h + std::sqrt(std::max(h * h - kg, 0.0));
      out.cos_radial[k] = nx / nn;
      // dA = |X_θ × X_φ| dθ dφ and dθ = d(cos θ)/sin θ on the Gauss–Legendre grid.
      out.area[k] = nn / s * w;
    }
  }
  return out;
}

SurfaceDescriptors DescribeSurface(std::span<const double> coefficients, const ShTransform& grid) {
  const GridFields f = grid.SynthesizeFields(coefficients);
  const CurvatureFields cf = Curvatures(f, grid);
  const int nt = grid.n_theta(), np = grid.n_phi();
  const double dphi = 2.0 * std::numbers::pi / np;
  SurfaceDescriptors out;
  out.min_radius = INFINITY;
  out.max_radius = -INFINITY;
  for (int i = 0; i < nt; ++i) {
    double ring_v = 0;
    for (int j = 0; j < np; ++j) {
      const size_t k = static_cast<size_t>(i) * static_cast<size_t>(np) + static_cast<size_t>(j);
      const double r = f.r[k];
      out.min_radius = std::min(out.min_radius, r);
      out.max_radius = std::max(out.max_radius, r);
      ring_v += r * r * r / 3.0;
      out.area += cf.area[k];
    }
    out.volume += grid.weight(i) * dphi * ring_v;
  }
  const double r_in = out.min_radius;
  double round = 0;
  for (size_t k = 0; k < cf.max.size(); ++k) {
    const double km = cf.max[k];
    const double ratio = km <= 0 || r_in <= 0 ? 1.0 : std::min(1.0, 1.0 / (km * r_in));
    round += ratio * cf.area[k];
  }
  out.roundness = out.area > 0 ? round / out.area : 0.0;
  out.sphericity =
      out.area > 0 ? std::cbrt(36.0 * std::numbers::pi * out.volume * out.volume) / out.area : 0.0;
  return out;
}

}  // namespace ct2dem::shape
