#pragma once
/// @file Schema `ct2dem/labels` (labels.h5), written by ct2dem-imaging, read by ct2dem-shape.
///
/// Layout:
///   /labels          uint32 [z][y][x], chunked 64³ + deflate; 0 = background (pores, outside the
///                    field of view), 1..N = grains; attributes `voxel_size` [3] and `origin` [3]
///   /gray (optional) float32 [z][y][x], the filtered grey volume, attributes `threshold` (grey
///                    value of the solid/pore boundary) and `solid_is_bright` (1/0)
///   /grains/id                  uint32 [N]
///   /grains/voxel_count         int64  [N]
///   /grains/bbox_min, bbox_max  int64  [N][3] voxel indices, (x, y, z) order, inclusive
///   /grains/centroid            double [N][3] metres, world (x, y, z)
///   /grains/equivalent_diameter double [N] metres, (6 V / π)^(1/3) with V = voxel_count · voxel
///   volume /grains/touches_border      uint8  [N] 1 if the grain touches the volume (or
///   field-of-view) border
///
/// Conventions: arrays are stored slowest axis first (z, y, x); every 3-vector of physical or
/// index coordinates is (x, y, z). Voxel (i_x, i_y, i_z) has its centre at
/// world_from_voxel = origin + (i_x·s_x, i_y·s_y, i_z·s_z).

#include <array>
#include <cstdint>
#include <string_view>
#include <vector>

#include "core/h5.h"
#include "core/provenance.h"

namespace ct2dem {

inline constexpr std::string_view kLabelsSchema = "ct2dem/labels";
inline constexpr SchemaVersion kLabelsVersion{1, 0};

/// Shape and placement of a voxel volume.
struct VolumeGeometry {
  std::array<uint64_t, 3> shape{0, 0, 0};           ///< voxels (z, y, x)
  std::array<double, 3> voxel_size{1.0, 1.0, 1.0};  ///< metres (x, y, z)
  std::array<double, 3> origin{0.0, 0.0, 0.0};      ///< metres (x, y, z), centre of voxel 0

  uint64_t nx() const { return shape[2]; }
  uint64_t ny() const { return shape[1]; }
  uint64_t nz() const { return shape[0]; }
  uint64_t voxel_count() const { return shape[0] * shape[1] * shape[2]; }
  double voxel_volume() const { return voxel_size[0] * voxel_size[1] * voxel_size[2]; }
  /// Linear index of voxel (x, y, z) in a z-y-x array.
  uint64_t Index(uint64_t x, uint64_t y, uint64_t z) const {
    return (z * shape[1] + y) * shape[2] + x;
  }
  /// World position (m) of the centre of voxel (x, y, z); fractional indices allowed.
  std::array<double, 3> WorldFromVoxel(double x, double y, double z) const {
    return {origin[0] + x * voxel_size[0], origin[1] + y * voxel_size[1],
            origin[2] + z * voxel_size[2]};
  }
  /// Throws InvalidArgument if a voxel size is not finite and > 0 or a dimension is 0.
  void Validate() const;
};

/// One row of /grains.
struct GrainRecord {
  uint32_t id = 0;
  int64_t voxel_count = 0;
  std::array<int64_t, 3> bbox_min{};  ///< (x, y, z) inclusive
  std::array<int64_t, 3> bbox_max{};  ///< (x, y, z) inclusive
  std::array<double, 3> centroid{};   ///< m, world
  double equivalent_diameter = 0;     ///< m
  bool touches_border = false;
};

/// Creates the uint32 label volume `name` [z][y][x] (chunked 64³, deflate) with the geometry
/// attributes; write it by slabs.
h5::Dataset CreateLabelVolume(h5::Group& root, const VolumeGeometry& geometry,
                              std::string_view name = "labels");
/// Writes the geometry attributes on an existing volume dataset (for /gray).
void WriteVolumeGeometry(h5::Dataset& volume, const VolumeGeometry& geometry);
/// Reads shape and the geometry attributes of a volume dataset; checks it is 3-D and the
/// voxel sizes are positive (SchemaError otherwise).
VolumeGeometry ReadVolumeGeometry(const h5::Group& root, std::string_view name = "labels");

/// Writes /grains (the table above). Ids must be unique.
void WriteGrainTable(h5::Group& root, const std::vector<GrainRecord>& grains);
/// Reads /grains, checking every column has the same number of rows.
std::vector<GrainRecord> ReadGrainTable(const h5::Group& root);

/// Opens a labels file for reading and checks its schema (SchemaError otherwise).
h5::File OpenLabelsFile(const std::filesystem::path& path);

}  // namespace ct2dem
