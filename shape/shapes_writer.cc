#include "shape/shapes_writer.h"

#include <fmt/format.h>
#include <omp.h>
#include <zlib.h>

#include <algorithm>
#include <atomic>
#include <cstring>
#include <exception>
#include <functional>
#include <mutex>

#include "core/error.h"
#include "core/sh_basis.h"
#include "core/table.h"

namespace ct2dem::shape {
namespace {

// HDF5's predefined filter ids (H5Zpublic.h), as core/h5.h reports them.
constexpr int kDeflate = 1;
constexpr int kShuffle = 2;

// A [rows][width] column whose chunks this writer filters itself: chunked over rows only, the
// pipeline {shuffle, deflate} (what core's DatasetOptions with deflate > 0 and shuffle makes),
// elements stored as in memory.
struct RawColumn {
  h5::Dataset* ds = nullptr;
  uint64_t rows = 0, width = 0, chunk_rows = 0;
  size_t element_size = 0;
  int level = 0;
  // Writes rows [first, first + count) (count · width elements) to `out`.
  std::function<void(uint64_t first, uint64_t count, uint8_t* out)> gather;
  std::vector<std::vector<uint8_t>> stored;  // deflated bytes of each chunk that is its own
  std::vector<size_t> same_as;               // chunk whose stored bytes chunk c uses
  uint64_t Chunks() const { return chunk_rows ? (rows + chunk_rows - 1) / chunk_rows : 0; }
  size_t ChunkBytes() const { return chunk_rows * width * element_size; }
};

// True if `ds` (made with `options`) can be written by chunks here: see RawColumn.
bool RawWritable(const h5::Dataset& ds, const h5::DatasetOptions& options, uint64_t width) {
  if (options.deflate <= 0 || !options.shuffle) return false;
  const h5::ChunkLayout layout = ds.Layout();
  return layout.native && layout.chunk.size() == 2 && layout.chunk[1] == width &&
         layout.filters == std::vector<int>{kShuffle, kDeflate};
}

// Chunks [c0, c1) of `col`: gathered, compared with the chunk before (in this range), and
// otherwise shuffled (byte j of element e to j·n + e, H5Z's shuffle) and deflated
// (compress2 at the dataset's level, H5Z's deflate filter).
void FilterChunks(RawColumn& col, uint64_t c0, uint64_t c1) {
  const size_t bytes = col.ChunkBytes();
  const size_t es = col.element_size;
  const size_t n = bytes / es;
  std::vector<uint8_t> raw(bytes), prev(bytes), shuffled(bytes);
  for (uint64_t c = c0; c < c1; ++c) {
    const uint64_t first = c * col.chunk_rows;
    const uint64_t count = std::min(col.chunk_rows, col.rows - first);
    col.gather(first, count, raw.data());
    // The rows past the dataset's edge: HDF5 fills an edge chunk with the fill value (0).
    const size_t used = count * col.width * es;
    std::memset(raw.data() + used, 0, bytes - used);
    if (c > c0 && raw == prev) {
      col.same_as[c] = col.same_as[c - 1];
      continue;
    }
    col.same_as[c] = c;
    for (size_t e = 0; e < n; ++e) {
      for (size_t j = 0; j < es; ++j) shuffled[j * n + e] = raw[e * es + j];
    }
    std::vector<uint8_t>& out = col.stored[c];
    uLongf len = compressBound(static_cast<uLong>(bytes));
    out.resize(len);
    const int rc =
        compress2(out.data(), &len, shuffled.data(), static_cast<uLong>(bytes), col.level);
    if (rc != Z_OK) {
      throw Error(
          fmt::format("{}: deflating chunk {} failed (zlib error {})", col.ds->Where(), c, rc));
    }
    out.resize(len);
    std::swap(raw, prev);
  }
}

}  // namespace

void WriteShapesParallel(h5::Group& root, const std::vector<ShapeRecord>& grains,
                         const MeshViews& meshes, int threads) {
  using Vertex = std::array<double, 3>;
  using Face = std::array<int32_t, 3>;
  const size_t n = grains.size();
  auto vertices_of = [&](size_t i) -> std::span<const Vertex> {
    return meshes.vertices.empty() ? std::span<const Vertex>(grains[i].mesh.vertices)
                                   : meshes.vertices[i];
  };
  auto faces_of = [&](size_t i) -> std::span<const Face> {
    return meshes.faces.empty() ? std::span<const Face>(grains[i].mesh.faces) : meshes.faces[i];
  };
  int max_degree = 0;
  for (const ShapeRecord& g : grains) max_degree = std::max(max_degree, g.degree);
  const size_t ncoef = static_cast<size_t>(sh::CoefficientCount(max_degree));
  WriteShapeGrainTable(root, grains);  // /grains as WriteShapes writes it
  std::vector<uint64_t> voff(n + 1, 0), foff(n + 1, 0);
  auto written = [&](size_t i) -> uint64_t {
    return meshes.written_vertices.empty() ? 0 : meshes.written_vertices[i];
  };
  for (size_t i = 0; i < n; ++i) {
    voff[i + 1] = voff[i] + (written(i) ? written(i) : vertices_of(i).size());
    foff[i + 1] = foff[i] + faces_of(i).size();
  }

  // The large columns: created with WriteShapes's options, filled below.
  h5::Group s = root.RequireGroup("sh");
  const h5::DatasetOptions coef_options = table::ColumnOptions(n * ncoef);
  h5::Dataset cds = s.CreateDataset<double>("coefficients", {n, ncoef}, coef_options);
  h5::Group m = root.RequireGroup("meshes");
  h5::Dataset vds = meshes.written_vertices.empty()
                        ? m.CreateDataset<double>("vertices", {voff[n], 3}, h5::DatasetOptions{})
                        : m.OpenDataset("vertices");
  if (vds.dims() != h5::Dims{voff[n], 3}) {
    throw Error(fmt::format("shape: /meshes/vertices has {} rows written, the meshes have {}",
                            vds.dims().empty() ? 0 : vds.dims()[0], voff[n]));
  }
  const h5::DatasetOptions face_options = table::ColumnOptions(foff[n]);
  h5::Dataset fds = m.CreateDataset<int32_t>("faces", {foff[n], 3}, face_options);

  auto gather_coef = [&](uint64_t first, uint64_t count, uint8_t* out) {
    auto* d = reinterpret_cast<double*>(out);
    for (uint64_t i = first; i < first + count; ++i, d += ncoef) {
      const std::vector<double>& c = grains[i].coefficients;
      std::copy(c.begin(), c.end(), d);
      std::fill(d + c.size(), d + ncoef, 0.0);
    }
  };
  auto gather_faces = [&](uint64_t first, uint64_t count, uint8_t* out) {
    // The grain holding row `first`, then grain by grain.
    size_t i =
        static_cast<size_t>(std::upper_bound(foff.begin(), foff.end(), first) - foff.begin()) - 1;
    uint64_t row = first;
    const uint64_t end = first + count;
    while (row < end) {
      const std::span<const Face> f = faces_of(i);
      const uint64_t a = row - foff[i], b = std::min<uint64_t>(f.size(), end - foff[i]);
      if (b > a) {
        std::memcpy(out, f.data() + a, (b - a) * sizeof(Face));
        out += (b - a) * sizeof(Face);
        row += b - a;
      }
      ++i;
    }
  };
  std::vector<RawColumn> columns;
  auto add_column = [&](h5::Dataset& ds, const h5::DatasetOptions& options, uint64_t rows,
                        uint64_t width, size_t element_size, auto gather) {
    if (!RawWritable(ds, options, width)) return false;
    RawColumn c;
    c.ds = &ds;
    c.rows = rows;
    c.width = width;
    c.chunk_rows = ds.Layout().chunk[0];
    c.element_size = element_size;
    c.level = std::min(options.deflate, 9);
    c.gather = gather;
    c.stored.resize(c.Chunks());
    c.same_as.resize(c.Chunks());
    columns.push_back(std::move(c));
    return true;
  };
  if (!add_column(cds, coef_options, n, ncoef, sizeof(double), gather_coef)) {
    std::vector<double> coef(n * ncoef);
    if (n) gather_coef(0, n, reinterpret_cast<uint8_t*>(coef.data()));
    cds.Write<double>(coef);
  }
  if (!add_column(fds, face_options, foff[n], 3, sizeof(int32_t), gather_faces)) {
    std::vector<Face> faces(foff[n]);
    if (n) gather_faces(0, foff[n], reinterpret_cast<uint8_t*>(faces.data()));
    fds.Write<int32_t>(
        std::span<const int32_t>(faces.empty() ? nullptr : faces[0].data(), faces.size() * 3));
  }
  // Jobs: every coefficient chunk alone; the faces' chunks in one contiguous range per thread
  // (a range compares each chunk with the one before it, so equal chunks are deflated once per
  // range). Thread 0 first writes the vertices through HDF5 (the only HDF5 calls in the region).
  const int nt = std::max(1, threads);
  struct Job {
    size_t column;
    uint64_t c0, c1;
  };
  std::vector<Job> jobs;
  for (size_t k = 0; k < columns.size(); ++k) {
    const uint64_t nc = columns[k].Chunks();
    const uint64_t parts = columns[k].ds == &fds ? std::min<uint64_t>(nc, nt) : nc;
    for (uint64_t p = 0; p < parts; ++p) jobs.push_back({k, nc * p / parts, nc * (p + 1) / parts});
  }
  std::atomic<size_t> next{0};
  std::exception_ptr error;
  std::mutex error_mutex;
#pragma omp parallel num_threads(nt)
  {
    try {
      if (omp_get_thread_num() == 0) {
        // Runs of grains whose vertices are contiguous in memory go out in one H5Dwrite.
        for (size_t i = 0; i < n;) {
          if (written(i)) {
            ++i;
            continue;
          }
          const std::span<const Vertex> first = vertices_of(i);
          const Vertex* start = first.data();
          size_t count = first.size(), j = i + 1;
          for (; j < n; ++j) {
            const std::span<const Vertex> v = vertices_of(j);
            if (written(j) || (!v.empty() && v.data() != start + count)) break;
            count += v.size();
          }
          if (count) {
            vds.WriteSlab<double>({voff[i], 0}, {count, 3},
                                  std::span<const double>(start->data(), count * 3));
          }
          i = j;
        }
      }
      for (size_t q; (q = next.fetch_add(1)) < jobs.size();) {
        FilterChunks(columns[jobs[q].column], jobs[q].c0, jobs[q].c1);
      }
    } catch (...) {
      std::lock_guard lock(error_mutex);
      if (!error) error = std::current_exception();
    }
  }
  if (error) std::rethrow_exception(error);
  for (RawColumn& c : columns) {
    for (uint64_t k = 0; k < c.Chunks(); ++k) {
      c.ds->WriteRawChunk({k * c.chunk_rows, 0}, c.stored[c.same_as[k]], 0);
    }
  }
  cds.SetAttribute("degree", static_cast<int32_t>(max_degree));
  table::Write(m, "vertex_offset", voff);
  table::Write(m, "face_offset", foff);
}

}  // namespace ct2dem::shape
