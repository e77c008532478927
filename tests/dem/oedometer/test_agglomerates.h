#pragma once
// Synthetic agglomerates for the oedometer tests: a simple cubic lattice of touching balls
// clipped to an ellipsoid, bonded to its six neighbours.

#include <cmath>
#include <cstdint>
#include <numbers>

#include "core/agglomerates_schema.h"

namespace ct2dem::oedometer::testing {

inline Agglomerate LatticeEllipsoid(uint32_t id, double a, double b, double c, double r) {
  Agglomerate g;
  g.id = id;
  const int na = static_cast<int>(std::ceil(a / (2 * r))),
            nb = static_cast<int>(std::ceil(b / (2 * r))),
            nc = static_cast<int>(std::ceil(c / (2 * r)));
  std::vector<std::array<int, 3>> cells;
  for (int i = -na; i <= na; ++i)
    for (int j = -nb; j <= nb; ++j)
      for (int k = -nc; k <= nc; ++k) {
        const double x = 2 * r * i, y = 2 * r * j, z = 2 * r * k;
        if ((x * x) / (a * a) + (y * y) / (b * b) + (z * z) / (c * c) > 1) continue;
        cells.push_back({i, j, k});
        g.positions.push_back({x, y, z});
        g.radii.push_back(r);
      }
  for (uint32_t p = 0; p < cells.size(); ++p)
    for (uint32_t q = p + 1; q < cells.size(); ++q) {
      const int d = std::abs(cells[p][0] - cells[q][0]) + std::abs(cells[p][1] - cells[q][1]) +
                    std::abs(cells[p][2] - cells[q][2]);
      if (d == 1) {
        g.bonds.push_back({p, q});
        g.bond_radii.push_back(r);
      }
    }
  g.grain_volume = 4.0 / 3.0 * std::numbers::pi * a * b * c;
  g.equivalent_diameter = 2 * std::cbrt(a * b * c);
  g.r_min = g.r_max = r;
  return g;
}

}  // namespace ct2dem::oedometer::testing
