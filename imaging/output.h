#pragma once
/// @file Writing labels.h5 (schema ct2dem/labels, see core/labels_schema.h) and its XDMF sidecar.

#include <filesystem>
#include <vector>

#include "core/h5.h"
#include "core/labels_schema.h"
#include "imaging/segment.h"

namespace ct2dem::imaging {

/// Writes /labels in z-slabs of 64 slices (the chunk height) and /grains into `file`.
void WriteLabels(h5::Group& file, const SegmentResult& result);

/// Writes the ring measurement of `result` as attributes of the /labels dataset:
/// `ring_strength` (double, RMS ring image / grain–pore contrast; imaging/rings.h) and
/// `ring_corrected` (uint8 1/0). Additive to the ct2dem/labels schema; readers may ignore them.
void WriteRingAttributes(h5::Object& labels, const SegmentResult& result);

/// Writes /gray (float32 [z][y][x], chunked 64³ + deflate) with the geometry attributes and the
/// attributes `threshold` (grey value of the solid/pore boundary) and `solid_is_bright` (1/0).
void WriteGray(h5::Group& file, const VolumeGeometry& geometry, const std::vector<float>& gray,
               float threshold, bool solid_is_bright);

/// Writes an XDMF 3 sidecar `xdmf_path` (atomically) describing /labels (and /gray) of
/// `h5_path` as cell data on a regular grid, so ParaView opens the labels. The HDF5 file is
/// referenced by its file name relative to the sidecar's directory.
void WriteXdmf(const std::filesystem::path& xdmf_path, const std::filesystem::path& h5_path,
               const VolumeGeometry& geometry, bool has_gray);

}  // namespace ct2dem::imaging
