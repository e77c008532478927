#pragma once
// Agglomerates built directly for the dem tests (until the packing stage provides them): an FCC
// lattice of equal balls clipped to a sphere, bonded to its nearest neighbours.

#include <cmath>
#include <filesystem>
#include <vector>

#include "core/agglomerates_schema.h"
#include "core/h5.h"
#include "core/provenance.h"

namespace ct2dem::testing {

/// FCC balls of radius r (touching neighbours) whose centres lie within `radius` − r of the
/// origin; bonds between touching pairs with radius r.
inline Agglomerate FccSphere(uint32_t id, double radius, double r, uint32_t control_of = 0) {
  Agglomerate a;
  a.id = id;
  a.control_of = control_of;
  const double lattice = 2 * std::sqrt(2.0) * r;
  const int n = static_cast<int>(radius / lattice) + 2;
  const double basis[4][3] = {{0, 0, 0}, {0.5, 0.5, 0}, {0.5, 0, 0.5}, {0, 0.5, 0.5}};
  for (int i = -n; i <= n; ++i) {
    for (int j = -n; j <= n; ++j) {
      for (int k = -n; k <= n; ++k) {
        for (const auto& b : basis) {
          const std::array<double, 3> p{(i + b[0]) * lattice, (j + b[1]) * lattice,
                                        (k + b[2]) * lattice};
          if (std::sqrt(p[0] * p[0] + p[1] * p[1] + p[2] * p[2]) <= radius - r) {
            a.positions.push_back(p);
            a.radii.push_back(r);
          }
        }
      }
    }
  }
  for (uint32_t i = 0; i < a.positions.size(); ++i) {
    for (uint32_t j = i + 1; j < a.positions.size(); ++j) {
      double d2 = 0;
      for (int c = 0; c < 3; ++c) d2 += std::pow(a.positions[i][c] - a.positions[j][c], 2);
      if (std::abs(std::sqrt(d2) - 2 * r) < 1e-6 * r) {
        a.bonds.push_back({i, j});
        a.bond_radii.push_back(r);
      }
    }
  }
  a.grain_volume = 4.0 / 3.0 * M_PI * radius * radius * radius;
  a.equivalent_diameter = 2 * radius;
  a.r_min = a.r_max = r;
  a.solid_fraction = static_cast<double>(a.radii.size()) * std::pow(r / radius, 3);
  return a;
}

/// Writes agglomerates.h5 with provenance, as the packing stage would.
inline void WriteAgglomeratesFile(const std::filesystem::path& path,
                                  const std::vector<Agglomerate>& aggs) {
  h5::File f = h5::File::Create(path);
  Provenance p;
  p.schema = std::string(kAgglomeratesSchema);
  p.version = kAgglomeratesVersion;
  p.tool = "dem-tests";
  p.options = Json::MakeObject();
  WriteProvenance(f, p);
  WriteAgglomerates(f, aggs, 1.0);
  f.Commit();
}

}  // namespace ct2dem::testing
