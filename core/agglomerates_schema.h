#pragma once
/// @file Schema `ct2dem/agglomerates` (agglomerates.h5), written by ct2dem-packing, read by
/// ct2dem-dem.
///
/// Layout:
///   /balls/position   double [B][3] m, in the frame of the agglomerate's grain (principal axes,
///                     longest along x, centroid at the origin)
///   /balls/radius     double [B] m
///   /balls/grain      uint32 [B] row of /grains the ball belongs to
///   /bonds/pairs      uint32 [P][2] indices into /balls (i < j, both in the same agglomerate)
///   /bonds/radius     double [P] m, parallel-bond radius λ·min(r_i, r_j); attribute
///                     `radius_multiplier` λ on /bonds
///   /grains/id                 uint32 [N] grain id of shapes.h5
///   /grains/control_of         uint32 [N] 0 for a real-shape agglomerate; for a spherical control
///                              agglomerate, the id of the grain it controls (then id ==
///                              control_of)
///   /grains/ball_offset        uint64 [N+1] CSR: agglomerate i owns balls [off[i], off[i+1])
///   /grains/bond_offset        uint64 [N+1] CSR over bonds
///   /grains/centroid           double [N][3] m, world position of the grain frame origin
///   /grains/rotation           double [N][3][3] world_from_grain, row-major
///   /grains/grain_volume       double [N] m³, volume of the surface that was filled
///   /grains/equivalent_diameter double [N] m, of the grain
///   /grains/solid_fraction     double [N] ball volume / grain volume (interior estimate)
///   /grains/coordination       double [N] bonds per ball × 2 (mean bond coordination number)
///   /grains/volume_error       double [N] (envelope volume − grain volume) / grain volume
///   /grains/hausdorff          double [N] m, Hausdorff distance envelope ↔ grain surface
///   /grains/rms_distance       double [N] m
///   /grains/r_min, r_max       double [N] m
///   /grains/max_overlap        double [N] largest ball overlap / smaller radius
///   /grains/fabric             double [N][3] eigenvalues of ⟨n⊗n⟩ of the bond normals, descending
///   /grains/removed_balls      int64  [N] loose balls removed plus flaws

#include <array>
#include <cstdint>
#include <filesystem>
#include <string_view>
#include <vector>

#include "core/h5.h"
#include "core/provenance.h"

namespace ct2dem {

inline constexpr std::string_view kAgglomeratesSchema = "ct2dem/agglomerates";
inline constexpr SchemaVersion kAgglomeratesVersion{1, 0};

/// One agglomerate with its balls and bonds (bond pairs index into `radius`/`position`, local).
struct Agglomerate {
  uint32_t id = 0;
  uint32_t control_of = 0;
  std::array<double, 3> centroid{};
  std::array<double, 9> rotation{1, 0, 0, 0, 1, 0, 0, 0, 1};
  double grain_volume = 0, equivalent_diameter = 0;
  double solid_fraction = 0, coordination = 0, volume_error = 0, hausdorff = 0, rms_distance = 0;
  double r_min = 0, r_max = 0, max_overlap = 0;
  std::array<double, 3> fabric{};
  int64_t removed_balls = 0;
  std::vector<std::array<double, 3>> positions;  ///< m, grain frame
  std::vector<double> radii;                     ///< m
  std::vector<std::array<uint32_t, 2>> bonds;    ///< local ball indices, i < j
  std::vector<double> bond_radii;                ///< m
};

/// Writes every agglomerate; `radius_multiplier` is λ.
void WriteAgglomerates(h5::Group& root, const std::vector<Agglomerate>& agglomerates,
                       double radius_multiplier);
/// Reads agglomerates. `ids` empty = all; otherwise those grains (control agglomerates too when
/// `with_controls`). Throws InvalidArgument naming a missing id. Bond pairs become local.
std::vector<Agglomerate> ReadAgglomerates(const h5::Group& root,
                                          const std::vector<uint32_t>& ids = {},
                                          bool with_controls = true,
                                          double* radius_multiplier = nullptr);
/// Opens an agglomerates file and checks its schema.
h5::File OpenAgglomeratesFile(const std::filesystem::path& path);

}  // namespace ct2dem
