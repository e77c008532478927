#include "shape/cli.h"

#include <fmt/format.h>
#include <omp.h>
#include <sys/mman.h>

#include <algorithm>
#include <atomic>
#include <charconv>
#include <chrono>
#include <condition_variable>
#include <cstring>
#include <exception>
#include <future>
#include <limits>
#include <memory>
#include <mutex>
#include <optional>
#include <set>
#include <unordered_map>
#include <utility>

#include "core/cli.h"
#include "core/error.h"
#include "core/hash.h"
#include "core/labels_schema.h"
#include "core/log.h"
#include "core/mesh_io.h"
#include "core/progress.h"
#include "core/provenance.h"
#include "core/shapes_schema.h"
#include "core/table.h"
#include "core/vtk_io.h"
#include "shape/chunk_reader.h"
#include "shape/mesh.h"
#include "shape/mesh_io.h"
#include "shape/shapes_writer.h"

namespace ct2dem::shape {
namespace {

int64_t ParseInt(std::string_view s, std::string_view option, std::string_view whole) {
  int64_t v = 0;
  auto [p, ec] = std::from_chars(s.data(), s.data() + s.size(), v);
  if (ec != std::errc() || p != s.data() + s.size() || s.empty()) {
    throw InvalidArgument(fmt::format("shape: {} '{}': '{}' is not a number", option, whole, s));
  }
  return v;
}

// Where each grain's result goes and how its box is cut.
struct Job {
  size_t slot = 0;  // index in the output
  GrainRecord grain;
};

}  // namespace

std::vector<uint32_t> ParseGrainList(std::string_view text) {
  std::set<uint32_t> ids;
  size_t start = 0;
  while (start <= text.size()) {
    size_t end = text.find(',', start);
    if (end == std::string_view::npos) end = text.size();
    std::string_view item = text.substr(start, end - start);
    const size_t dash = item.find('-');
    int64_t lo, hi;
    if (dash == std::string_view::npos) {
      lo = hi = ParseInt(item, "--grains", text);
    } else {
      lo = ParseInt(item.substr(0, dash), "--grains", text);
      hi = ParseInt(item.substr(dash + 1), "--grains", text);
    }
    if (lo < 1 || hi < lo || hi > 0xffffffffLL || hi - lo > 10000000) {
      throw InvalidArgument(
          fmt::format("shape: --grains '{}': bad range '{}' (ids are ≥ 1)", text, item));
    }
    for (int64_t i = lo; i <= hi; ++i) ids.insert(static_cast<uint32_t>(i));
    start = end + 1;
  }
  return {ids.begin(), ids.end()};
}

std::pair<int, int> ParseShard(std::string_view text) {
  const size_t slash = text.find('/');
  if (slash == std::string_view::npos) {
    throw InvalidArgument(fmt::format("shape: --shard '{}' must be i/n", text));
  }
  const int64_t i = ParseInt(text.substr(0, slash), "--shard", text);
  const int64_t n = ParseInt(text.substr(slash + 1), "--shard", text);
  if (n < 1 || i < 0 || i >= n || n > 1000000) {
    throw InvalidArgument(fmt::format("shape: --shard '{}' needs 0 ≤ i < n", text));
  }
  return {static_cast<int>(i), static_cast<int>(n)};
}

void ShapeOptions::Validate() const {
  fit.Validate();
  if (output.empty()) throw InvalidArgument("shape: -o OUTPUT is required");
  if (!grains.empty()) ParseGrainList(grains);
  if (!shard.empty()) ParseShard(shard);
  if ((stl_grain >= 0) != !stl.empty()) {
    throw InvalidArgument("shape: --stl-grain and --stl go together");
  }
  if (!(lambda >= 0) || !std::isfinite(lambda)) {
    throw InvalidArgument(fmt::format("shape: --lambda {} must be ≥ 0", lambda));
  }
}

Json ShapeOptions::ToJson() const {
  Json j = fit.ToJson();
  j["grains"] = grains;
  j["shard"] = shard;
  j["keep_border"] = keep_border;
  j["skip_bad"] = skip_bad;
  if (IsMeshFileName(input)) j["lambda"] = lambda;
  return j;
}

namespace {

// Anonymous memory for a slab buffer, asking the kernel for transparent huge pages. A slab is up
// to read_budget_voxels × 8 bytes (268 MB) written once by HDF5: with 4 kB pages that is one
// page fault per 4 kB, and a fault costs ~10 µs on this kind of VM (paravirtualised interrupt
// masking): 12 % of the whole command's CPU (bench/shape/RESULTS.md, session 4). With huge pages
// (THP in "madvise" mode is Debian's default) it is one fault per 2 MB. If the kernel refuses,
// the buffer still works with small pages.
template <typename T>
class PageBuffer {
 public:
  PageBuffer() = default;
  explicit PageBuffer(size_t count) : count_(count) {
    if (count == 0) return;
    constexpr size_t kHuge = size_t{2} << 20;
    bytes_ = ((count * sizeof(T) + kHuge - 1) / kHuge + 1) * kHuge;  // + 1 for the alignment
    base_ = mmap(nullptr, bytes_, PROT_READ | PROT_WRITE, MAP_PRIVATE | MAP_ANONYMOUS, -1, 0);
    if (base_ == MAP_FAILED) {
      base_ = nullptr;
      throw IoError(fmt::format("shape: cannot map {} MB for a slab of the volume", bytes_ >> 20));
    }
    const auto a = (reinterpret_cast<uintptr_t>(base_) + kHuge - 1) & ~(kHuge - 1);
    data_ = reinterpret_cast<T*>(a);
    madvise(data_, bytes_ - kHuge, MADV_HUGEPAGE);  // advice only: failure is harmless
  }
  PageBuffer(PageBuffer&& o) noexcept
      : base_(std::exchange(o.base_, nullptr)),
        bytes_(std::exchange(o.bytes_, 0)),
        count_(std::exchange(o.count_, 0)),
        data_(std::exchange(o.data_, nullptr)) {}
  PageBuffer& operator=(PageBuffer&& o) noexcept {
    if (this != &o) {
      Release();
      base_ = std::exchange(o.base_, nullptr);
      bytes_ = std::exchange(o.bytes_, 0);
      count_ = std::exchange(o.count_, 0);
      data_ = std::exchange(o.data_, nullptr);
    }
    return *this;
  }
  PageBuffer(const PageBuffer&) = delete;
  PageBuffer& operator=(const PageBuffer&) = delete;
  ~PageBuffer() { Release(); }
  T* get() const { return data_; }
  size_t size() const { return count_; }
  explicit operator bool() const { return data_ != nullptr; }

 private:
  void Release() {
    if (base_) munmap(base_, bytes_);
    base_ = nullptr;
    data_ = nullptr;
    count_ = 0;
  }
  void* base_ = nullptr;
  size_t bytes_ = 0;
  size_t count_ = 0;
  T* data_ = nullptr;
};

// One slab of the volume: the union of a batch's grain boxes (each its bbox plus the margin),
// stored z-y-x in buffers that are written element by element by the reads (zero-filling a slab
// of up to read_budget_voxels values cost ~15 % of the whole command, bench/shape/RESULTS.md)
// and reused from batch to batch (fresh pages cost a fault each on first touch).
struct Slab {
  std::array<int64_t, 3> lo{}, hi{};  // voxel index (x, y, z), inclusive
  std::array<int64_t, 3> n{};         // voxels (x, y, z)
  uint32_t* labels = nullptr;
  uint16_t* labels16 = nullptr;  // instead of `labels`: min(label, 65535), ids all below that
  float* gray = nullptr;
  size_t size() const { return static_cast<size_t>(n[0] * n[1] * n[2]); }
  VoxelBox Box() const {
    VoxelBox b;
    for (size_t k = 0; k < 3; ++k) {
      b.lo[2 - k] = static_cast<uint64_t>(lo[k]);
      b.hi[2 - k] = static_cast<uint64_t>(hi[k]);
    }
    return b;
  }
};

// The box of grain `g` (bbox plus margin, clamped to the volume), voxel indices x, y, z.
void BoxBounds(const GrainRecord& g, const VolumeGeometry& geo, int margin,
               std::array<int64_t, 3>& a, std::array<int64_t, 3>& b) {
  const std::array<int64_t, 3> dims{static_cast<int64_t>(geo.nx()), static_cast<int64_t>(geo.ny()),
                                    static_cast<int64_t>(geo.nz())};
  for (size_t k = 0; k < 3; ++k) {
    a[k] = std::clamp<int64_t>(g.bbox_min[k] - margin, 0, dims[k] - 1);
    b[k] = std::clamp<int64_t>(g.bbox_max[k] + margin, 0, dims[k] - 1);
  }
}

// Bounds of the slab of a batch (no buffers yet).
Slab SlabBounds(const VolumeGeometry& geo, const std::vector<Job>& jobs, int margin) {
  Slab slab;
  slab.lo = {INT64_MAX, INT64_MAX, INT64_MAX};
  slab.hi = {INT64_MIN, INT64_MIN, INT64_MIN};
  for (const Job& j : jobs) {
    std::array<int64_t, 3> a, b;
    BoxBounds(j.grain, geo, margin, a, b);
    for (size_t k = 0; k < 3; ++k) {
      slab.lo[k] = std::min(slab.lo[k], a[k]);
      slab.hi[k] = std::max(slab.hi[k], b[k]);
    }
  }
  for (size_t k = 0; k < 3; ++k) slab.n[k] = slab.hi[k] - slab.lo[k] + 1;
  return slab;
}

// Reads z planes [z0, z1] of one volume into the slab buffer `buf` (contiguous in its z-y-x
// layout), through H5Dread: for datasets ChunkReader does not decode.
template <typename T>
void ReadSlabPlanes(const h5::Dataset& ds, const Slab& slab, T* buf, int64_t z0, int64_t z1) {
  const h5::Dims off{static_cast<uint64_t>(z0), static_cast<uint64_t>(slab.lo[1]),
                     static_cast<uint64_t>(slab.lo[0])};
  const h5::Dims cnt{static_cast<uint64_t>(z1 - z0 + 1), static_cast<uint64_t>(slab.n[1]),
                     static_cast<uint64_t>(slab.n[0])};
  const auto first = static_cast<size_t>((z0 - slab.lo[2]) * slab.n[1] * slab.n[0]);
  const auto count = static_cast<size_t>((z1 - z0 + 1) * slab.n[1] * slab.n[0]);
  ds.ReadSlab<T>(off, cnt, std::span<T>(buf + first, count));
}

// One piece of reading a slab: a chunk decoded by a ChunkReader, or (for a dataset it does not
// support) a run of z planes read by H5Dread.
struct ReadTask {
  int64_t z_first = 0;  // first z plane it writes (tasks run in this order)
  bool gray = false;    // /gray, else /labels
  bool chunk = false;   // ChunkReader::Decode at `origin`, else ReadSlabPlanes [z_first, z_last]
  std::array<uint64_t, 3> origin{};
  int64_t z_last = 0;
};

// Cuts grain `g`'s box out of the slab into `box`, reusing its buffers (a thread keeps one box
// for all its grains, so the buffers are not zero-filled and faulted in again per grain).
void CutBox(const Slab& slab, const GrainRecord& g, const VolumeGeometry& geo, double threshold,
            bool bright, int margin, GrainBox& box) {
  std::array<int64_t, 3> a, b;
  BoxBounds(g, geo, margin, a, b);
  box.id = g.id;
  box.offset = a;
  for (size_t k = 0; k < 3; ++k) box.size[k] = b[k] - a[k] + 1;
  box.voxel_size = geo.voxel_size;
  box.origin = geo.origin;
  box.threshold = threshold;
  box.solid_is_bright = bright;
  const auto bn = static_cast<size_t>(box.size[0] * box.size[1] * box.size[2]);
  box.labels.resize(bn);
  if (slab.gray) {
    box.gray.resize(bn);
  } else {
    box.gray.clear();
  }
  size_t k = 0;
  for (int64_t z = a[2]; z <= b[2]; ++z) {
    for (int64_t y = a[1]; y <= b[1]; ++y) {
      const auto row = static_cast<size_t>(
          ((z - slab.lo[2]) * slab.n[1] + (y - slab.lo[1])) * slab.n[0] + (a[0] - slab.lo[0]));
      if (slab.labels16) {
        std::copy_n(slab.labels16 + row, box.size[0],
                    box.labels.begin() + static_cast<std::ptrdiff_t>(k));
      } else {
        std::copy_n(slab.labels + row, box.size[0],
                    box.labels.begin() + static_cast<std::ptrdiff_t>(k));
      }
      if (slab.gray) {
        std::copy_n(slab.gray + row, box.size[0],
                    box.gray.begin() + static_cast<std::ptrdiff_t>(k));
      }
      k += static_cast<size_t>(box.size[0]);
    }
  }
}

// z planes read per piece of a slab: the labels schema's chunk edge, so pieces start on chunk
// boundaries and each compressed chunk is decoded once.
constexpr int64_t kSlabPiece = 64;

}  // namespace

int RunShape(int argc, char** argv) {
  CLI::App app(
      "Fits spherical harmonics to every grain of labels.h5 (or a closed mesh file), "
      "rebuilds closed surface meshes and computes shape descriptors → shapes.h5");
  CommonOptions common;
  ShapeOptions o;
  std::string input, output, vtp, stl;
  app.add_option("input", input, "labels.h5, or a closed mesh (.stl, .obj, .ply)")->required();
  app.add_option("-o,--output", output, "Output shapes.h5")->required();
  app.add_option("--degree", o.fit.degree, "SH degree L")->capture_default_str();
  app.add_option("--target-error", o.fit.target_error,
                 "Pick per grain the smallest degree whose RMS radial error is below this many "
                 "voxels (0 = use --degree)")
      ->capture_default_str();
  app.add_option("--max-degree", o.fit.max_degree, "Largest degree with --target-error")
      ->capture_default_str();
  app.add_option("--rings", o.fit.rings, "θ rings of the ray grid (0 = auto, 1.5 (L+1))")
      ->capture_default_str();
  app.add_option("--mesh-level", o.fit.mesh_level, "Icosphere subdivision level of the meshes")
      ->capture_default_str();
  app.add_option("--hull-level", o.fit.hull_level,
                 "Icosphere level of the convex hull behind the convexity (≤ --mesh-level)")
      ->capture_default_str();
  app.add_option("--smoothing", o.fit.smoothing,
                 "Gaussian σ (voxels) applied to the label mask or the grey values")
      ->capture_default_str();
  app.add_option("--gray-blur", o.fit.gray_blur,
                 "Known Gaussian blur (voxels) already in /gray, for the curvature correction")
      ->capture_default_str();
  app.add_option("--grains", o.grains, "Only these grains, e.g. 3,17,40-45");
  app.add_option("--shard", o.shard, "Only the i-th of n interleaved parts of the grains, i/n");
  app.add_flag("--keep-border", o.keep_border, "Also fit grains that touch the volume border");
  app.add_flag("--skip-bad", o.skip_bad, "Report and skip bad grains instead of failing");
  app.add_option("--vtp", vtp, "Also write all meshes (world coordinates) as .vtp");
  app.add_option("--stl-grain", o.stl_grain, "Grain id to export as STL (with --stl)");
  app.add_option("--stl", stl, "STL file for --stl-grain (world coordinates, metres)");
  app.add_flag("--stl-ascii", o.stl_ascii, "Write ASCII STL instead of binary");
  app.add_option("--lambda", o.lambda,
                 "Regularisation of the least-squares fit of mesh input (penalty λ l²(l+1)²)")
      ->capture_default_str();
  app.add_flag("--check-self-intersection", o.fit.check_self_intersection,
               "Also test every mesh with CGAL's self-intersection test (slow; the always-on "
               "radial-graph test already rules self-intersection out, see shape/mesh.h)");
  uint64_t read_budget_mb = o.read_budget_voxels * 8 >> 20;
  app.add_option("--read-budget-mb", read_budget_mb,
                 "Memory for the slab of the input volume read at a time, MB (8 bytes per voxel: "
                 "labels + grey); grains are fitted in batches of z slabs within it. The output "
                 "does not depend on it")
      ->capture_default_str()
      ->check(CLI::Range(uint64_t{1}, uint64_t{1} << 30));
  AddCommonOptions(app, common, "ct2dem-shape");
  ParseCommandLine(app, argc, argv, common);
  o.input = input;
  o.output = output;
  o.vtp = vtp;
  o.stl = stl;
  o.read_budget_voxels = (read_budget_mb << 20) / 8;
  o.Validate();
  if (!std::filesystem::exists(o.input)) {
    throw InvalidArgument(fmt::format("shape: input {} does not exist", o.input.string()));
  }
  KeepFreedMemoryForReuse();
  const auto t0 = std::chrono::steady_clock::now();
  // Wall-clock phases for `-vv` (start-up and the serial write against the parallel fits).
  std::vector<std::pair<const char*, std::chrono::steady_clock::time_point>> phases;
  auto mark = [&](const char* name) {
    phases.emplace_back(name, std::chrono::steady_clock::now());
  };
  TransformCache transforms;
  std::vector<ShapeRecord> records;
  std::vector<FitInfo> infos;
  // The grains' meshes, when kept apart from the records (labels input): every grain's vertices
  // in one column of huge pages (slot · V), the faces the level's icosphere's, shared. A record
  // holds its own mesh only when it is not that (never for BuildShMesh meshes). Freed right
  // after each fit, the records' mesh vectors are reused by the next grain instead of 120 kB of
  // fresh heap per grain (1,152 grains: 34,000 page faults of ~10 µs on this kind of VM).
  using Vertex = std::array<double, 3>;
  using Face = std::array<int32_t, 3>;
  TriangleMesh sphere;
  PageBuffer<Vertex> vertex_column;
  std::vector<size_t> record_slot;            // slot of each record
  std::vector<char> in_column, shared_faces;  // per slot
  // Without --skip-bad, --vtp and --stl (which need the vertices again after the fits, or may
  // drop grains and so move rows), each grain's vertices go to shapes.h5 as soon as it is
  // fitted, at rows slot · V of /meshes/vertices (created at the start, the file committed at
  // the end as before): no column of 70 MB of fresh pages for the 1,152 grains of the bench
  // (the kernel zeroes fresh pages at ~0.6 GB/s on this kind of VM: ~3 % of the whole
  // command's CPU, bench/shape/RESULTS.md, session 8), and no copy into it and out of it.
  std::optional<h5::File> early_out;
  std::optional<h5::Dataset> early_vertices;
  std::vector<char> in_file;  // per slot: its vertices are in early_vertices
  bool vertices_streamed = false;
  // The input's hash for the provenance, computed beside the fits (labels input; it was ~2 % of
  // the wall time in the serial tail) instead of after them.
  std::future<std::string> input_hash;
  std::string input_schema;
  int failed = 0, skipped_border = 0, selected = 0;

  if (IsMeshFileName(o.input)) {
    // One grain, id 1 (or the --grains id if one is given).
    uint32_t id = 1;
    if (!o.grains.empty()) {
      auto ids = ParseGrainList(o.grains);
      if (ids.size() != 1) throw InvalidArgument("shape: --grains must name one id for mesh input");
      id = ids[0];
    }
    if (o.stl_grain >= 0 && static_cast<uint32_t>(o.stl_grain) != id) {
      throw InvalidArgument(
          fmt::format("shape: --stl-grain {} is not grain {} of the mesh input", o.stl_grain, id));
    }
    TriangleMesh mesh = ReadMeshFile(o.input, "shape");
    try {
      GrainFit f = FitMesh(mesh, id, o.fit, o.lambda, transforms);
      records.push_back(std::move(f.record));
      infos.push_back(f.info);
    } catch (const InvalidArgument& e) {
      throw InvalidArgument(fmt::format("{} (in {})", e.what(), o.input.string()));
    }
    selected = 1;
  } else {
    h5::File in = OpenLabelsFile(o.input);
    input_schema = in.GetString("schema");
    input_hash = std::async(std::launch::async, [path = o.input] { return HashFile(path); });
    const VolumeGeometry geo = ReadVolumeGeometry(in);
    const std::vector<GrainRecord> table = ReadGrainTable(in);
    h5::Dataset labels = in.OpenDataset("labels");
    std::unique_ptr<h5::Dataset> gray;
    double threshold = 0;
    bool bright = true;
    if (in.Exists("gray")) {
      gray = std::make_unique<h5::Dataset>(in.OpenDataset("gray"));
      if (gray->dims() != labels.dims()) {
        throw SchemaError(
            fmt::format("shape: {}: /gray has another shape than /labels", o.input.string()));
      }
      threshold = gray->Get<double>("threshold");
      if (gray->HasAttribute("solid_is_bright")) bright = gray->Get<int>("solid_is_bright") != 0;
      if (!std::isfinite(threshold)) {
        throw InvalidArgument(
            fmt::format("shape: {}: /gray threshold is {}", o.input.string(), threshold));
      }
    }
    // Selection → border filter → shard, in the order of the grain table.
    std::vector<GrainRecord> chosen;
    if (!o.grains.empty()) {
      std::unordered_map<uint32_t, size_t> row;
      for (size_t i = 0; i < table.size(); ++i) row[table[i].id] = i;
      std::vector<size_t> rows;
      for (uint32_t id : ParseGrainList(o.grains)) {
        auto it = row.find(id);
        if (it == row.end()) {
          throw InvalidArgument(fmt::format("shape: --grains: grain {} is not in {} ({} grains)",
                                            id, o.input.string(), table.size()));
        }
        rows.push_back(it->second);
      }
      std::sort(rows.begin(), rows.end());
      for (size_t r : rows) chosen.push_back(table[r]);
    } else {
      chosen = table;
    }
    std::vector<GrainRecord> kept;
    for (const GrainRecord& g : chosen) {
      if (g.touches_border && !o.keep_border) {
        ++skipped_border;
        continue;
      }
      kept.push_back(g);
    }
    if (!o.shard.empty()) {
      auto [si, sn] = ParseShard(o.shard);
      std::vector<GrainRecord> part;
      for (size_t i = static_cast<size_t>(si); i < kept.size(); i += static_cast<size_t>(sn)) {
        part.push_back(kept[i]);
      }
      kept = std::move(part);
    }
    if (o.stl_grain >= 0 && std::none_of(kept.begin(), kept.end(), [&](const GrainRecord& g) {
          return g.id == static_cast<uint32_t>(o.stl_grain);
        })) {
      throw InvalidArgument(fmt::format(
          "shape: --stl-grain {} is not among the grains to fit (unknown, on the border without "
          "--keep-border, or outside --grains/--shard)",
          o.stl_grain));
    }
    selected = static_cast<int>(kept.size());
    if (kept.empty()) {
      // An empty part is normal for the pipeline's shards and demanded grain sets; the output
      // is a valid shapes file with no rows.
      LogWarning("no grains to fit in {} ({} in the table, {} on the border skipped)",
                 o.input.string(), table.size(), skipped_border);
    }
    LogInfo("fitting {} of {} grains ({} on the border skipped), degree {}", kept.size(),
            table.size(), skipped_border,
            o.fit.target_error > 0
                ? fmt::format("≤ {} for {} voxel RMS", o.fit.max_degree, o.fit.target_error)
                : std::to_string(o.fit.degree));
    // Batches in z order, each read as one slab bounded by the memory budget.
    std::vector<size_t> order(kept.size());
    for (size_t i = 0; i < order.size(); ++i) order[i] = i;
    std::stable_sort(order.begin(), order.end(),
                     [&](size_t a, size_t b) { return kept[a].bbox_min[2] < kept[b].bbox_min[2]; });
    const int margin = BoxMargin(o.fit);
    const uint64_t plane = geo.nx() * geo.ny();
    std::vector<GrainFit> fits(kept.size());
    sphere = Icosphere(o.fit.mesh_level);
    const size_t nv = sphere.vertices.size();
    if (!kept.empty() && !o.skip_bad && o.vtp.empty() && o.stl_grain < 0) {
      early_out.emplace(h5::File::Create(o.output));
      h5::Group m = early_out->RequireGroup("meshes");
      early_vertices.emplace(
          m.CreateDataset<double>("vertices", {kept.size() * nv, 3}, h5::DatasetOptions{}));
      vertices_streamed = true;
    } else {
      vertex_column = PageBuffer<Vertex>(kept.size() * nv);
    }
    in_column.assign(kept.size(), 0);
    in_file.assign(kept.size(), 0);
    shared_faces.assign(kept.size(), 0);
    std::vector<std::exception_ptr> errors(kept.size());
    std::atomic<bool> stop{false};
    // Without --skip-bad the run fails on the bad grain of the lowest slot, whatever the thread
    // count and timing: after a failure only grains of lower slots are still fitted (a later
    // one cannot change which error is reported), so the message is the same on every run.
    // Before, the first failure stopped every thread and the reported grain depended on which
    // grains happened to be fitted by then (docs/bad-inputs.md's "degree too high" row
    // alternated between grains 3 and 4 on 2 threads).
    constexpr size_t kNoBad = std::numeric_limits<size_t>::max();
    std::atomic<size_t> first_bad{kNoBad};
    // Chunks are inflated outside HDF5 on every thread (ChunkReader) when the layout allows it
    // (imaging's and core's: chunked, shuffle + deflate); otherwise H5Dread by runs of z planes.
    // With every grain id below 65,535 the labels slab holds uint16 min(label, 65535): a box
    // needs only "this grain", "pore" (0) and "neither", which that keeps; half the labels'
    // memory, 48 of the 193 MB of fresh pages of the bench's 1,152 grains (page zeroing was ~7 %
    // of the command's CPU, bench/shape/RESULTS.md, session 8).
    uint32_t max_id = 0;
    for (const GrainRecord& g : table) max_id = std::max(max_id, g.id);
    std::optional<ChunkReader> label_chunks, gray_chunks;
    if (ChunkReader::Supports(labels, h5::Type::kUInt32))
      label_chunks.emplace(labels, h5::Type::kUInt32, max_id < 0xffff);
    const bool labels16 = label_chunks && max_id < 0xffff;
    if (gray && ChunkReader::Supports(*gray, h5::Type::kFloat))
      gray_chunks.emplace(*gray, h5::Type::kFloat);
    // The last plane that comes with plane z: the end of its chunk row in each volume read by
    // chunks (a chunk is inflated whole). A slab that has a next batch reads to there, and the
    // next batch starts from the planes they share instead of inflating those chunks again (the
    // 288 planes of the bench's 1,152 grains in 2 batches inflated 1.2x their chunks). Only when
    // the budget holds two chunk rows: batches are cut one chunk row short of it.
    const auto nz = static_cast<int64_t>(geo.nz());
    int64_t chunk_z = 1;
    for (const std::optional<ChunkReader>* c : {&label_chunks, &gray_chunks}) {
      if (*c) chunk_z = std::max(chunk_z, static_cast<int64_t>((*c)->chunk()[0]));
    }
    const bool carry =
        chunk_z > 1 && o.read_budget_voxels / plane >= 2 * static_cast<uint64_t>(chunk_z);
    const int64_t reserve = carry ? chunk_z - 1 : 0;
    auto decoded_end = [&](int64_t z) {
      z = std::clamp<int64_t>(z, 0, nz - 1);
      int64_t e = z;
      for (const std::optional<ChunkReader>* c : {&label_chunks, &gray_chunks}) {
        if (!carry || !*c) continue;
        const auto cz = static_cast<int64_t>((*c)->chunk()[0]);
        e = std::max(e, std::min(nz - 1, (z / cz + 1) * cz - 1));
      }
      return e;
    };
    // Batches first, so the slab buffers are mapped once, at the largest batch's size.
    std::vector<std::vector<Job>> batches;
    std::vector<Slab> slabs;
    size_t slab_voxels = 0;
    for (size_t b = 0; b < order.size();) {
      std::vector<Job> jobs;
      int64_t z0 = kept[order[b]].bbox_min[2] - margin, z1 = z0;
      while (b < order.size()) {
        const GrainRecord& g = kept[order[b]];
        const int64_t nz1 = std::max(z1, g.bbox_max[2] + margin);
        if (!jobs.empty() &&
            static_cast<uint64_t>(nz1 + reserve - z0 + 1) * plane > o.read_budget_voxels)
          break;
        z1 = nz1;
        jobs.push_back({order[b], g});
        ++b;
      }
      slabs.push_back(SlabBounds(geo, jobs, margin));
      batches.push_back(std::move(jobs));
    }
    // With the carry, every slab spans the x-y extent of them all, so that the planes two slabs
    // share have one layout (the budget counts whole planes anyway).
    std::array<int64_t, 2> xy_lo{INT64_MAX, INT64_MAX}, xy_hi{INT64_MIN, INT64_MIN};
    for (const Slab& sl : slabs) {
      for (size_t k = 0; k < 2; ++k) {
        xy_lo[k] = std::min(xy_lo[k], sl.lo[k]);
        xy_hi[k] = std::max(xy_hi[k], sl.hi[k]);
      }
    }
    for (size_t bi = 0; bi < slabs.size(); ++bi) {
      Slab& sl = slabs[bi];
      if (carry && slabs.size() > 1) {
        for (size_t k = 0; k < 2; ++k) {
          sl.lo[k] = xy_lo[k];
          sl.hi[k] = xy_hi[k];
          sl.n[k] = sl.hi[k] - sl.lo[k] + 1;
        }
      }
      if (bi + 1 < slabs.size()) {
        sl.hi[2] = decoded_end(sl.hi[2]);
        sl.n[2] = sl.hi[2] - sl.lo[2] + 1;
      }
      slab_voxels = std::max(slab_voxels, sl.size());
    }
    PageBuffer<uint32_t> label_buffer(labels16 ? 0 : slab_voxels);
    PageBuffer<uint16_t> label16_buffer(labels16 ? slab_voxels : 0);
    PageBuffer<float> gray_buffer(gray ? slab_voxels : 0);
    const int threads = std::max(1, omp_get_max_threads());
    std::vector<ChunkScratch> scratch(static_cast<size_t>(threads));
    std::vector<GrainBox> boxes(static_cast<size_t>(threads));  // reused for each grain
    std::mutex io_mutex;                                        // every HDF5 call on the input file
    Progress progress(common.progress_mode());
    mark("set-up");
    progress.Start("fitting grains", kept.size());
    bool prev_read = false;  // the previous batch's slab is in the buffers
    for (size_t bi = 0; bi < batches.size() && !stop; ++bi) {
      const std::vector<Job>& jobs = batches[bi];
      Slab& slab = slabs[bi];
      // A batch whose grains all come after a failed one is not read at all.
      if (first_bad.load() != kNoBad && std::all_of(jobs.begin(), jobs.end(), [&](const Job& job) {
            return job.slot > first_bad.load();
          })) {
        prev_read = false;
        continue;
      }
      slab.labels = label_buffer.get();
      slab.labels16 = label16_buffer.get();
      slab.gray = gray ? gray_buffer.get() : nullptr;
      // Planes [slab.lo[2], carried] are those the previous slab ends with: moved to the front of
      // the buffers (same x-y extent), not read again.
      int64_t carried = slab.lo[2] - 1;
      if (bi > 0 && prev_read) {
        const Slab& prev = slabs[bi - 1];
        if (prev.lo[0] == slab.lo[0] && prev.lo[1] == slab.lo[1] && prev.n[0] == slab.n[0] &&
            prev.n[1] == slab.n[1] && slab.lo[2] >= prev.lo[2] && slab.lo[2] <= prev.hi[2]) {
          carried = std::min(prev.hi[2], slab.hi[2]);
          const auto pl = static_cast<size_t>(slab.n[0] * slab.n[1]);
          const auto shift = static_cast<size_t>(slab.lo[2] - prev.lo[2]) * pl;
          const auto count = static_cast<size_t>(carried - slab.lo[2] + 1) * pl;
          if (slab.labels16) {
            std::memmove(slab.labels16, slab.labels16 + shift, count * sizeof(uint16_t));
          } else {
            std::memmove(slab.labels, slab.labels + shift, count * sizeof(uint32_t));
          }
          if (slab.gray) std::memmove(slab.gray, slab.gray + shift, count * sizeof(float));
        }
      }
      // The read as tasks in the order of their first z plane: every thread takes the next task,
      // then the next grain (in the order of its box's last z plane) once the planes it needs
      // are in. With one thread this is read-all-then-fit.
      std::vector<ReadTask> tasks;
      const VoxelBox vbox = slab.Box();
      auto add_volume = [&](const std::optional<ChunkReader>& chunks, bool is_gray) {
        if (chunks) {
          const auto cz = static_cast<int64_t>(chunks->chunk()[0]);
          for (const auto& c : chunks->ChunksMeeting(vbox)) {
            if (std::min(static_cast<int64_t>(c[0]) + cz - 1, slab.hi[2]) <= carried) continue;
            ReadTask t;
            t.z_first = std::max(slab.lo[2], static_cast<int64_t>(c[0]));
            t.gray = is_gray;
            t.chunk = true;
            t.origin = c;
            tasks.push_back(t);
          }
          return;
        }
        for (int64_t za = carried + 1; za <= slab.hi[2];) {
          const int64_t zb = std::min(slab.hi[2], (za / kSlabPiece + 1) * kSlabPiece - 1);
          ReadTask t;
          t.z_first = za;
          t.z_last = zb;
          t.gray = is_gray;
          tasks.push_back(t);
          za = zb + 1;
        }
      };
      add_volume(label_chunks, false);
      if (gray) add_volume(gray_chunks, true);
      LogDebug(
          "batch {}: {} grains, planes {}-{} ({} carried from the batch before), {} read tasks", bi,
          jobs.size(), slab.lo[2], slab.hi[2], carried - slab.lo[2] + 1, tasks.size());
      std::stable_sort(tasks.begin(), tasks.end(),
                       [](const ReadTask& x, const ReadTask& y) { return x.z_first < y.z_first; });
      std::vector<std::pair<int64_t, size_t>> by_top(jobs.size());
      for (size_t j = 0; j < jobs.size(); ++j) {
        std::array<int64_t, 3> a, bb;
        BoxBounds(jobs[j].grain, geo, margin, a, bb);
        by_top[j] = {bb[2], j};
      }
      std::sort(by_top.begin(), by_top.end());
      // Planes ≤ ready_z are complete: every task before the first unfinished one is done, and
      // tasks are ordered by their first plane.
      std::vector<char> task_done(tasks.size(), 0);
      size_t done_prefix = 0;
      std::atomic<int64_t> ready_z{tasks.empty() ? slab.hi[2] : tasks.front().z_first - 1};
      std::atomic<size_t> next{0};
      std::exception_ptr read_error;
      std::mutex ready_mutex;
      std::condition_variable ready_cv;
      const size_t items = tasks.size() + jobs.size();
#pragma omp parallel num_threads(threads)
      {
        const auto tid = static_cast<size_t>(omp_get_thread_num());
        for (;;) {
          const size_t q = next.fetch_add(1, std::memory_order_relaxed);
          if (q >= items || stop.load(std::memory_order_relaxed)) break;
          if (q < tasks.size()) {
            const ReadTask& t = tasks[q];
            try {
              if (t.chunk) {
                const ChunkReader& r = t.gray ? *gray_chunks : *label_chunks;
                void* out = t.gray          ? static_cast<void*>(slab.gray)
                            : slab.labels16 ? static_cast<void*>(slab.labels16)
                                            : static_cast<void*>(slab.labels);
                r.Decode(t.origin, vbox, out, scratch[tid], io_mutex);
              } else {
                std::lock_guard lock(io_mutex);
                if (t.gray) {
                  ReadSlabPlanes<float>(*gray, slab, slab.gray, t.z_first, t.z_last);
                } else {
                  ReadSlabPlanes<uint32_t>(labels, slab, slab.labels, t.z_first, t.z_last);
                }
              }
            } catch (...) {
              std::lock_guard lock(ready_mutex);
              if (!read_error) read_error = std::current_exception();
              stop = true;
            }
            {
              std::lock_guard lock(ready_mutex);
              task_done[q] = 1;
              while (done_prefix < tasks.size() && task_done[done_prefix]) ++done_prefix;
              ready_z.store(
                  done_prefix < tasks.size() ? tasks[done_prefix].z_first - 1 : slab.hi[2],
                  std::memory_order_release);
            }
            ready_cv.notify_all();
            continue;
          }
          const auto [top, j] = by_top[q - tasks.size()];
          if (ready_z.load(std::memory_order_acquire) < top) {
            std::unique_lock lock(ready_mutex);
            ready_cv.wait(lock, [&] {
              return ready_z.load(std::memory_order_acquire) >= top || stop.load();
            });
          }
          if (ready_z.load(std::memory_order_acquire) < top) break;  // read failed or cancelled
          const size_t slot = jobs[j].slot;
          if (slot > first_bad.load()) continue;  // cannot change the error reported
          try {
            CutBox(slab, jobs[j].grain, geo, threshold, bright, margin, boxes[tid]);
            fits[slot] = FitGrain(boxes[tid], o.fit, transforms);
            TriangleMesh& mesh = fits[slot].record.mesh;
            if (mesh.vertices.size() == nv &&
                std::all_of(mesh.vertices.begin(), mesh.vertices.end(), [](const Vertex& v) {
                  return std::isfinite(v[0]) && std::isfinite(v[1]) && std::isfinite(v[2]);
                })) {  // (a non-finite one stays for RequireFinite below to report)
              if (early_vertices) {
                std::lock_guard lock(io_mutex);
                early_vertices->WriteSlab<double>(
                    {slot * nv, 0}, {nv, 3},
                    std::span<const double>(mesh.vertices[0].data(), nv * 3));
                in_file[slot] = 1;
              } else {
                std::copy(mesh.vertices.begin(), mesh.vertices.end(),
                          vertex_column.get() + slot * nv);
                in_column[slot] = 1;
              }
              std::vector<Vertex>().swap(mesh.vertices);
            }
            // FitGrain's meshes are BuildShMesh's, whose faces are the level's icosphere's by
            // construction (FinishRecord relies on it too, IsRadialShMeshOnIcosphere): the
            // count is checked, not the 61 kB of faces again for every grain (~0.5 % of the CPU).
            if (mesh.faces.size() == sphere.faces.size()) {
              std::vector<Face>().swap(mesh.faces);
              shared_faces[slot] = 1;
            }
          } catch (...) {
            errors[slot] = std::current_exception();
            if (!o.skip_bad) {
              size_t seen = first_bad.load();
              while (slot < seen && !first_bad.compare_exchange_weak(seen, slot)) {
              }
            }
          }
          if (!progress.Advance()) stop = true;
        }
      }
      if (read_error) std::rethrow_exception(read_error);
      prev_read = true;
    }
    progress.End();
    early_vertices.reset();  // closed before the writer opens it again
    mark("read and fit");
    if (CancelRequested()) throw Cancelled("shape: cancelled");
    for (size_t i = 0; i < kept.size(); ++i) {
      if (errors[i]) {
        if (!o.skip_bad) std::rethrow_exception(errors[i]);
        try {
          std::rethrow_exception(errors[i]);
        } catch (const Error& e) {
          LogWarning("skipped: {}", e.what());
        }
        ++failed;
        continue;
      }
      records.push_back(std::move(fits[i].record));
      record_slot.push_back(i);
      infos.push_back(fits[i].info);
    }
    if (records.empty() && !kept.empty()) {
      LogWarning("every one of the {} grains was bad; writing an empty shapes file", kept.size());
    }
  }

  // Never a NaN in an output (each grain was checked when fitted; this guards the writer).
  for (const ShapeRecord& r : records) RequireFinite(r);
  MeshViews views;
  if (!record_slot.empty()) {
    const size_t nv = sphere.vertices.size();
    for (size_t k = 0; k < records.size(); ++k) {
      const size_t slot = record_slot[k];
      views.vertices.push_back(in_column[slot]
                                   ? std::span<const Vertex>(vertex_column.get() + slot * nv, nv)
                                   : std::span<const Vertex>(records[k].mesh.vertices));
      if (vertices_streamed) {
        // Row slot · V is row k · V: without --skip-bad every kept grain is a record, in order.
        if (slot != k) throw Error("shape: a grain's vertices were written to the wrong rows");
        views.written_vertices.push_back(in_file[slot] ? nv : 0);
      }
      views.faces.push_back(shared_faces[slot] ? std::span<const Face>(sphere.faces)
                                               : std::span<const Face>(records[k].mesh.faces));
    }
  }
  auto vertices_of = [&](size_t k) {
    return views.vertices.empty() ? std::span<const Vertex>(records[k].mesh.vertices)
                                  : views.vertices[k];
  };
  auto faces_of = [&](size_t k) {
    return views.faces.empty() ? std::span<const Face>(records[k].mesh.faces) : views.faces[k];
  };
  // Side files first: if one fails, shapes.h5 is not committed.
  if (!o.vtp.empty()) {
    std::vector<std::array<double, 3>> vertices;
    std::vector<std::array<int32_t, 3>> faces;
    vtkio::Field grain{"grain", 1, {}};
    for (size_t k = 0; k < records.size(); ++k) {
      const ShapeRecord& r = records[k];
      const auto base = static_cast<int32_t>(vertices.size());
      for (const auto& v : vertices_of(k)) {
        std::array<double, 3> w = r.centroid;
        for (size_t a = 0; a < 3; ++a) {
          w[a] += r.rotation[a * 3] * v[0] + r.rotation[a * 3 + 1] * v[1] +
                  r.rotation[a * 3 + 2] * v[2];
        }
        vertices.push_back(w);
      }
      for (const auto& f : faces_of(k)) {
        faces.push_back({f[0] + base, f[1] + base, f[2] + base});
        grain.values.push_back(r.id);
      }
    }
    vtkio::WriteTriangleMesh(o.vtp, vertices, faces, {}, {grain});
  }
  if (o.stl_grain >= 0) {
    auto it = std::find_if(records.begin(), records.end(), [&](const ShapeRecord& r) {
      return r.id == static_cast<uint32_t>(o.stl_grain);
    });
    if (it == records.end()) {
      throw InvalidArgument(fmt::format("shape: --stl-grain {} was skipped as bad", o.stl_grain));
    }
    const auto k = static_cast<size_t>(it - records.begin());
    TriangleMesh world;
    world.vertices.assign(vertices_of(k).begin(), vertices_of(k).end());
    world.faces.assign(faces_of(k).begin(), faces_of(k).end());
    for (auto& v : world.vertices) {
      std::array<double, 3> w = it->centroid;
      for (size_t a = 0; a < 3; ++a) {
        w[a] += it->rotation[a * 3] * v[0] + it->rotation[a * 3 + 1] * v[1] +
                it->rotation[a * 3 + 2] * v[2];
      }
      v = w;
    }
    WriteStl(o.stl, world, !o.stl_ascii);
  }
  mark("collect");
  h5::File out = early_out ? std::move(*early_out) : h5::File::Create(o.output);
  Provenance prov;
  prov.schema = std::string(kShapesSchema);
  prov.version = kShapesVersion;
  prov.tool = "ct2dem-shape";
  prov.options = o.ToJson();
  prov.options["common"] = common.ToJson();
  if (input_hash.valid()) {
    InputRef ref;  // as DescribeInput makes it
    ref.path = o.input.string();
    ref.hash = input_hash.get();
    ref.schema = input_schema;
    prov.inputs.push_back(ref);
  } else {
    prov.inputs.push_back(DescribeInput(o.input));
  }
  prov.fingerprint = common.fingerprint;
  WriteProvenance(out, prov);
  mark("provenance");
  WriteShapesParallel(out, records, views, std::max(1, omp_get_max_threads()));
  mark("shapes");
  // Diagnostics beyond the schema (additive columns; readers of ct2dem/shapes 1.x ignore them).
  {
    h5::Group g = out.OpenGroup("grains");
    std::vector<int64_t> voxels;
    std::vector<double> vol_err;
    std::vector<int32_t> multi, moved;
    std::vector<std::array<double, 3>> voxel_centroid;
    for (size_t i = 0; i < infos.size(); ++i) {
      const FitInfo& f = infos[i];
      voxels.push_back(f.voxel_count);
      vol_err.push_back(f.volume_vs_voxels);
      multi.push_back(f.multi_crossing_rays);
      moved.push_back(f.origin_moved ? 1 : 0);
      // Mesh input has no voxels: its frame origin is the solid's centroid.
      voxel_centroid.push_back(f.voxel_count > 0 ? f.voxel_centroid : records[i].centroid);
    }
    table::Write(g, "voxel_centroid", voxel_centroid);
    table::Write(g, "origin_moved", moved);
    table::Write(g, "voxel_count", voxels);
    table::Write(g, "volume_vs_voxels", vol_err);
    table::Write(g, "multi_crossing_rays", multi);
  }
  out.Commit();
  mark("write");

  const double seconds =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  {
    std::string text;
    auto prev = t0;
    for (const auto& [name, t] : phases) {
      text += fmt::format("{}{} {:.3f} s", text.empty() ? "" : ", ", name,
                          std::chrono::duration<double>(t - prev).count());
      prev = t;
    }
    LogDebug("phases (wall): {}", text);
  }
  int non_star = 0;
  for (const ShapeRecord& r : records) non_star += r.star_shaped ? 0 : 1;
  Json j = Json::MakeObject();
  j["output"] = o.output.string();
  j["selected"] = selected;
  j["fitted"] = static_cast<int64_t>(records.size());
  j["non_star"] = non_star;
  j["failed"] = failed;
  j["skipped_border"] = skipped_border;
  j["seconds"] = seconds;
  j["grains_per_second"] = seconds > 0 ? static_cast<double>(records.size()) / seconds : 0.0;
  PrintSummary(common, j,
               fmt::format("shape: {} grains fitted ({} not star-shaped, {} bad skipped, {} on the "
                           "border skipped) in {:.2f} s ({:.0f} grains/s) → {}",
                           records.size(), non_star, failed, skipped_border, seconds,
                           seconds > 0 ? static_cast<double>(records.size()) / seconds : 0.0,
                           o.output.string()));
  return 0;
}

}  // namespace ct2dem::shape
