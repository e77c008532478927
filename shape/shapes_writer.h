#pragma once
/// @file Writing shapes.h5's tables with the large columns' chunks deflated on every thread.
///
/// core's WriteShapes (core/shapes_schema.cc) concatenates every grain's mesh into two columns
/// and lets HDF5 deflate them, on one core, after all fitting: for 1,152 grains at mesh level 4
/// that is 70 MB of faces deflated 128 chunks at a time and 140 MB of fresh memory for the
/// copies, ~15 % of the whole command's CPU in its serial tail (bench/shape/RESULTS.md,
/// session 6). WriteShapesParallel writes the same file content — the same datasets, element
/// types, shapes, chunk shapes, filters and values, in the same order — but:
///  - /meshes/faces and /sh/coefficients (the columns WriteShapes deflates) are cut into the
///    chunks HDF5 chose for them, each chunk gathered straight from the grains, shuffled and
///    deflated (zlib's compress2 at the dataset's level, as HDF5's deflate filter does: the
///    stored bytes are the same too) on `threads` threads, then stored by
///    Dataset::WriteRawChunk. A chunk whose bytes equal the chunk before it reuses its
///    compressed bytes: every grain of one mesh level has the icosphere's faces, so all whole
///    chunks of /meshes/faces are usually one and the same.
///  - /meshes/vertices (stored uncompressed) is written from each grain's vertices in place,
///    while the other threads deflate; no concatenated copy.
/// Any other layout (a column too small to be compressed, a pipeline this writer does not
/// produce) is written through HDF5 as WriteShapes does. tests/shape/shapes_writer_test.cc
/// checks the file against WriteShapes's, chunk by stored chunk.

#include <array>
#include <cstdint>
#include <span>
#include <vector>

#include "core/h5.h"
#include "core/shapes_schema.h"

namespace ct2dem::shape {

/// Where the mesh of grain i is, when it is not (only) in ShapeRecord::mesh: `vertices[i]`,
/// `faces[i]` (empty vectors here = use the records' meshes).
struct MeshViews {
  std::vector<std::span<const std::array<double, 3>>> vertices;
  std::vector<std::span<const std::array<int32_t, 3>>> faces;
  /// Not empty: /meshes/vertices already exists under the root (contiguous, with the rows of
  /// every grain), and written_vertices[i] > 0 rows of grain i, at its offset, are already in
  /// it (ct2dem-shape writes them while fitting); grain i's `vertices[i]` are written only
  /// where written_vertices[i] is 0.
  std::vector<uint64_t> written_vertices;
};

/// Writes /grains, /sh and /meshes for `grains` (in order) with the content of
/// WriteShapes(root, grains) (with each grain's mesh taken from `meshes` when given), using up
/// to `threads` threads for the deflating.
void WriteShapesParallel(h5::Group& root, const std::vector<ShapeRecord>& grains,
                         const MeshViews& meshes, int threads);

}  // namespace ct2dem::shape
