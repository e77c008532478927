#pragma once
/// @file Reading boxes of a chunked, deflated z-y-x volume dataset with the inflating done
/// outside HDF5, so several threads decode chunks at once.
///
/// HDF5 applies a dataset's filters inside H5Dread, under its global lock: on two threads the
/// labels.h5 read of ct2dem-shape (labels deflate 4 + shuffle, /gray deflate 1 + shuffle, both
/// chunked 64³; core/labels_schema.cc, imaging/output.cc) ran on one core only. Here the stored
/// bytes of one chunk are fetched with H5Dread_chunk (Dataset::ReadRawChunk; a short call, a
/// `pread` of the compressed bytes) and inflated (zlib) and un-shuffled by the calling thread,
/// straight into the box. The values are bit for bit those H5Dread returns: the same filters
/// undone (deflate is lossless; shuffle is a byte transpose), the stored type being the memory
/// type (`ChunkLayout::native`). Chunks never written (fill value) are read with H5Dread.

#include <array>
#include <cstdint>
#include <mutex>
#include <vector>

#include "core/h5.h"

namespace ct2dem::shape {

/// A box of voxels inside a volume, z-y-x, inclusive bounds.
struct VoxelBox {
  std::array<uint64_t, 3> lo{};  ///< first voxel (z, y, x)
  std::array<uint64_t, 3> hi{};  ///< last voxel (z, y, x)
  uint64_t Extent(size_t axis) const { return hi[axis] - lo[axis] + 1; }
  uint64_t Count() const { return Extent(0) * Extent(1) * Extent(2); }
};

/// Per-thread buffers of ChunkReader::Decode (kept, so no allocation per chunk).
struct ChunkScratch {
  std::vector<uint8_t> raw, inflated, slab;
};

/// Adler-32 of `size` bytes (RFC 1950; zlib's adler32(1, data, size)), 16 bytes at a time with
/// SSE2: zlib's own loop, byte by byte, was ~3 % of ct2dem-shape's CPU, checking every inflated
/// chunk (bench/shape/RESULTS.md, session 7).
uint32_t Adler32(const uint8_t* data, size_t size);

/// Decodes the chunks of one 3-D dataset whose elements are `element_size` bytes.
class ChunkReader {
 public:
  /// True if `ds` is a chunked 3-D dataset whose stored elements are exactly `want` (no
  /// conversion) and whose filters are only shuffle and deflate: what this class decodes.
  static bool Supports(const h5::Dataset& ds, h5::Type want);

  /// `ds` must outlive the reader; precondition Supports(ds, want). With `saturate16` (only for
  /// want = kUInt32) Decode writes uint16 elements min(v, 65535) instead of the uint32 ones:
  /// labels of fewer than 65,535 grains in half the memory, every id and 0 kept and every other
  /// value still neither (bench/shape/RESULTS.md, session 8).
  ChunkReader(const h5::Dataset& ds, h5::Type want, bool saturate16 = false);

  /// Origins (z, y, x) of the chunks meeting `box`, z-major then y then x.
  std::vector<std::array<uint64_t, 3>> ChunksMeeting(const VoxelBox& box) const;

  /// Reads the chunk at `origin` and writes the part of it inside `box` into `out`, the box's
  /// voxels z-y-x (box.Count() elements of element_size bytes, or uint16 with saturate16).
  /// Thread-safe for distinct `scratch`es; the HDF5 calls are made holding `io` (one mutex for
  /// every reader of the file), the inflating without it. Throws IoError naming the file, dataset
  /// and chunk if the stored bytes do not inflate to one chunk.
  void Decode(const std::array<uint64_t, 3>& origin, const VoxelBox& box, void* out,
              ChunkScratch& scratch, std::mutex& io) const;

  const std::array<uint64_t, 3>& chunk() const { return chunk_; }

 private:
  const h5::Dataset* ds_;
  h5::Type type_;
  size_t element_size_;
  bool saturate16_ = false;
  std::array<uint64_t, 3> dims_{}, chunk_{};
  std::vector<int> filters_;
};

}  // namespace ct2dem::shape
