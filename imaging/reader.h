#pragma once
/// @file Readers of µCT volumes: a directory of 2-D slices (TIFF/PNG, 8/16-bit, natural sort
/// order), a multipage TIFF, raw binary with a given shape and type, or an HDF5 dataset
/// ("file.h5:/path"). Every bad input throws InvalidArgument naming the file or option and the
/// value (exit 2).

#include <array>
#include <cstdint>
#include <filesystem>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include "core/progress.h"

namespace ct2dem::imaging {

/// Voxel type of an input volume.
enum class Dtype { kUInt8, kUInt16, kFloat32 };

/// Name of a dtype ("uint8", "uint16", "float32").
std::string_view DtypeName(Dtype dtype);
/// Parses "uint8|uint16|float32"; throws InvalidArgument naming --dtype otherwise.
Dtype ParseDtype(std::string_view text);

/// A crop (voxel indices, x, y, z of the first voxel and extents). Empty extent = no crop.
struct Roi {
  std::array<uint64_t, 3> offset{0, 0, 0};  ///< (x, y, z)
  std::array<uint64_t, 3> extent{0, 0, 0};  ///< (x, y, z); all 0 = whole volume
  bool active() const { return extent[0] > 0; }
  /// Parses "x,y,z,nx,ny,nz"; throws InvalidArgument naming --roi.
  static Roi Parse(std::string_view text);
};

/// How to read the input.
struct ReadOptions {
  std::string input;                ///< directory, .tif/.tiff/.png file, raw file, or file.h5:/path
  std::array<uint64_t, 3> shape{};  ///< raw only: (z, y, x); all 0 = not raw
  std::string dtype = "uint8";      ///< raw only: uint8|uint16|float32
  std::string endian = "little";    ///< raw only: little|big
  Roi roi;                          ///< crop applied while reading
  bool probe = false;  ///< only shape, offset, dtype, kind and files; no voxel data (slab plans)
};

/// A volume as read, in its own type; exactly one of u8/u16/f32 is filled (z, y, x).
struct InputVolume {
  std::array<uint64_t, 3> shape{0, 0, 0};   ///< (z, y, x) after the crop
  std::array<uint64_t, 3> offset{0, 0, 0};  ///< (x, y, z) of voxel 0 in the uncropped volume
  Dtype dtype = Dtype::kUInt8;
  std::vector<uint8_t> u8;
  std::vector<uint16_t> u16;
  std::vector<float> f32;
  std::vector<std::filesystem::path> files;  ///< files read (for provenance)
  std::string kind;                          ///< "slices", "multipage-tiff", "raw", "hdf5"

  uint64_t size() const { return shape[0] * shape[1] * shape[2]; }
  /// Bytes held by the voxel data.
  uint64_t bytes() const { return u8.size() + 2 * u16.size() + 4 * f32.size(); }
};

/// Reads the input described by `options`. Throws InvalidArgument for every bad input
/// (missing path, unreadable or missing slice, slices of different sizes or bit depths,
/// unsupported type, raw size not matching --shape, ROI outside the volume), IoError when a
/// readable file cannot be read.
InputVolume ReadVolume(const ReadOptions& options, Progress* progress = nullptr);

/// Natural ("human") order: digit runs compare by value, so slice_2 < slice_10.
bool NaturalLess(std::string_view a, std::string_view b);

}  // namespace ct2dem::imaging
