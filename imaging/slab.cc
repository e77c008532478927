#include "imaging/slab.h"

#include <fmt/format.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <fstream>
#include <limits>
#include <map>
#include <numbers>
#include <optional>
#include <unordered_map>

#include "core/error.h"
#include "core/labels_schema.h"
#include "core/log.h"
#include "imaging/internal/steps.h"
#include "imaging/output.h"
#include "imaging/passes.h"
#include "imaging/rings.h"

namespace ct2dem::imaging {
namespace {

using internal::PassTimer;
using internal::Visit;

// Per provisional grain (one per label of one slab), over the voxels of that slab's core.
struct Accumulator {
  int64_t count = 0;
  std::array<int64_t, 3> lo{std::numeric_limits<int64_t>::max(),
                            std::numeric_limits<int64_t>::max(),
                            std::numeric_limits<int64_t>::max()};  // (x, y, z)
  std::array<int64_t, 3> hi{-1, -1, -1};
  std::array<int64_t, 3> sum{0, 0, 0};
  uint64_t first = std::numeric_limits<uint64_t>::max();  // smallest global linear index
  bool border = false;

  void Absorb(const Accumulator& o) {
    count += o.count;
    for (int a = 0; a < 3; ++a) {
      lo[a] = std::min(lo[a], o.lo[a]);
      hi[a] = std::max(hi[a], o.hi[a]);
      sum[a] += o.sum[a];
    }
    first = std::min(first, o.first);
    border = border || o.border;
  }
};

// Union-find whose root is always the smallest member, so the result does not depend on the
// order of the unions.
class UnionFind {
 public:
  void Resize(size_t n) {
    const size_t old = parent_.size();
    parent_.resize(n);
    for (size_t i = old; i < n; ++i) parent_[i] = static_cast<uint32_t>(i);
  }
  uint32_t Find(uint32_t a) {
    while (parent_[a] != a) {
      parent_[a] = parent_[parent_[a]];
      a = parent_[a];
    }
    return a;
  }
  void Union(uint32_t a, uint32_t b) {
    a = Find(a);
    b = Find(b);
    if (a == b) return;
    if (a < b) {
      parent_[b] = a;
    } else {
      parent_[a] = b;
    }
  }

 private:
  std::vector<uint32_t> parent_;
};

uint64_t ElementBytes(Dtype d) { return d == Dtype::kUInt8 ? 1 : d == Dtype::kUInt16 ? 2 : 4; }

InputVolume ReadSlab(const ReadOptions& read, const InputVolume& probe, uint64_t z0, uint64_t dz) {
  ReadOptions r = read;
  r.probe = false;
  r.roi.offset = {probe.offset[0], probe.offset[1], probe.offset[2] + z0};
  r.roi.extent = {probe.shape[2], probe.shape[1], dz};
  InputVolume v = ReadVolume(r, nullptr);
  if (v.dtype != probe.dtype) {
    throw InvalidArgument(fmt::format(
        "imaging: {}: slices {}..{} are {} but slice 0 is {}", read.input, probe.offset[2] + z0,
        probe.offset[2] + z0 + dz - 1, DtypeName(v.dtype), DtypeName(probe.dtype)));
  }
  return v;
}

// Sums the pass times of all slabs by name, in first-seen order.
std::vector<PassTime> SumTimings(const std::vector<PassTime>& in) {
  std::vector<PassTime> out;
  for (const PassTime& p : in) {
    auto it =
        std::find_if(out.begin(), out.end(), [&](const PassTime& q) { return q.name == p.name; });
    if (it == out.end()) {
      out.push_back(p);
    } else {
      it->seconds += p.seconds;
    }
  }
  return out;
}

}  // namespace

uint64_t ProcessResidentBytes() {
  std::ifstream statm("/proc/self/statm");
  uint64_t size = 0, resident = 0;
  if (!(statm >> size >> resident)) return 0;
  return resident * static_cast<uint64_t>(sysconf(_SC_PAGESIZE));
}

uint64_t InMemoryBytes(const std::array<uint64_t, 3>& shape, uint64_t input_bytes) {
  return shape[0] * shape[1] * shape[2] * (input_bytes + 8);
}

SlabPlan PlanSlabs(const std::array<uint64_t, 3>& shape, uint64_t input_bytes,
                   const SlabOptions& o) {
  const uint64_t nz = shape[0], plane = shape[1] * shape[2];
  SlabPlan plan;
  plan.halo = o.halo;
  // Besides the slab: the previous slab's last 2·halo slices of labels, the per-column range of
  // the field-of-view pass, the Otsu histogram, and the per-grain sums and relabel map (taken
  // as 96 bytes per 1000 voxels: grains of a few thousand voxels, each counted in up to two
  // slabs).
  // The ring detector and correction add its sample slices (8 floats per pixel), its polar
  // tables (12 bytes per polar sample, at most ~π/2 · (the slice's diagonal)² samples ≈ 3.2 per
  // pixel) and per-thread polar scratch (2 floats per sample, 2 threads): 128 bytes per pixel
  // bounds them.
  const uint64_t fixed =
      plane * (8 * o.halo + 8 + 128) + (uint64_t{8} << 20) + shape[0] * plane / 1000 * 96;
  const uint64_t per_slice = plane * (input_bytes + 8);
  if (o.core_slices > 0) {
    plan.core = std::min(o.core_slices, nz);
  } else if (o.memory_limit == 0) {
    plan.core = nz;
  } else {
    const uint64_t slices =
        o.memory_limit > fixed + o.baseline ? (o.memory_limit - fixed - o.baseline) / per_slice : 0;
    if (slices < 2 * o.halo + 1) {
      throw InvalidArgument(fmt::format(
          "imaging: --memory-limit of {} bytes ({:.3f} GB) is too small for slabs of {} slices "
          "(--halo {} on each side of one slice) of {} x {} voxels, which need {:.3f} GB: raise "
          "--memory-limit or lower --halo",
          o.memory_limit, static_cast<double>(o.memory_limit) / (1 << 30), 2 * o.halo + 1, o.halo,
          shape[2], shape[1],
          static_cast<double>(fixed + (2 * o.halo + 1) * per_slice) / (1 << 30)));
    }
    plan.core = std::min(nz, slices - 2 * o.halo);
  }
  plan.count = (nz + plan.core - 1) / plan.core;
  plan.core = (nz + plan.count - 1) / plan.count;  // balanced
  const uint64_t slab = std::min(nz, plan.core + 2 * o.halo);
  plan.peak_bytes = o.baseline + fixed + slab * per_slice;
  return plan;
}

SegmentResult SegmentInSlabs(const ReadOptions& read, const SegmentOptions& options,
                             const SlabOptions& so, h5::Group& file, bool keep_gray,
                             ProgressMode mode, std::vector<std::filesystem::path>* files) {
  options.Validate();
  SegmentOptions o = options;
  ReadOptions probe_options = read;
  probe_options.probe = true;
  const InputVolume probe = ReadVolume(probe_options, nullptr);
  const uint64_t nz = probe.shape[0], ny = probe.shape[1], nx = probe.shape[2];
  const uint64_t plane = nx * ny;
  const SlabPlan plan = PlanSlabs(probe.shape, ElementBytes(probe.dtype), so);
  const uint64_t halo = plan.halo;
  LogInfo(
      "slab processing: {} slabs of {} core slices with a halo of {} slices (estimated peak "
      "{:.2f} GB)",
      plan.count, plan.core, halo, static_cast<double>(plan.peak_bytes) / (1 << 30));
  if (files) *files = probe.files;

  SegmentResult result;
  result.slabs = plan.count;
  result.halo = halo;
  VolumeGeometry& geometry = result.geometry;
  geometry.shape = probe.shape;
  geometry.voxel_size = o.voxel_size;
  for (int a = 0; a < 3; ++a) {
    geometry.origin[a] = static_cast<double>(probe.offset[a]) * o.voxel_size[a];
  }
  std::vector<PassTime> timings;
  auto core_of = [&](uint64_t k) {
    const uint64_t c0 = k * plan.core;
    return std::array<uint64_t, 2>{c0, std::min(nz, c0 + plan.core)};
  };
  Progress progress(mode);

  // Pass 1: binary?, value range, per-column range for the field of view, noise level.
  bool ones = true, bytes = true;
  double vmin = std::numeric_limits<double>::infinity(), vmax = -vmin;
  const bool detect_fov = o.fov == "auto";
  std::vector<float> col_hi, col_lo;
  if (detect_fov) {
    col_hi.assign(plane, -std::numeric_limits<float>::infinity());
    col_lo.assign(plane, std::numeric_limits<float>::infinity());
  }
  std::vector<double> noise;
  // The ring detector's sample slices (global z), copied as float while scanning.
  const std::vector<uint64_t> ring_z = RingSampleSlices(nz);
  std::vector<std::vector<float>> ring_samples;
  {
    PassTimer t(timings, "scan");
    progress.Start("scan slabs", plan.count);
    for (uint64_t k = 0; k < plan.count; ++k) {
      const auto [c0, c1] = core_of(k);
      const InputVolume in = ReadSlab(read, probe, c0, c1 - c0);
      Visit(in, [&](auto data) {
        for (uint64_t i = 0; i < data.size(); ++i) {
          const auto v = data[i];
          const bool zero = v == 0;
          ones = ones && (zero || v == 1);
          bytes = bytes && (zero || v == 255);
          const double dv = static_cast<double>(v);
          vmin = std::min(vmin, dv);
          vmax = std::max(vmax, dv);
          if (detect_fov) {
            const uint64_t c = i % plane;
            col_hi[c] = std::max(col_hi[c], static_cast<float>(v));
            col_lo[c] = std::min(col_lo[c], static_cast<float>(v));
          }
        }
        for (uint64_t z : ring_z) {
          if (z < c0 || z >= c1) continue;
          ring_samples.emplace_back(
              data.begin() + static_cast<std::ptrdiff_t>((z - c0) * plane),
              data.begin() + static_cast<std::ptrdiff_t>((z - c0 + 1) * plane));
        }
        if (o.denoise == "nlmeans" && o.nlm_h <= 0) {
          Grid gs;
          gs.shape = in.shape;
          noise.push_back(EstimateNoiseSigma(data, gs));
        }
      });
      if (!progress.Advance()) throw Cancelled("imaging: cancelled");
    }
    progress.End();
  }
  result.binary_input = ones || bytes;
  if (!noise.empty()) {
    std::nth_element(noise.begin(), noise.begin() + noise.size() / 2, noise.end());
    o.nlm_h = noise[noise.size() / 2];
    LogInfo("nlmeans: h = {:.4g} grey levels (median of the slabs' noise estimates)", o.nlm_h);
  }
  if (detect_fov) {
    if (!result.binary_input) result.fov = internal::FitFieldOfView(col_hi, col_lo, nx, ny);
    if (result.fov.active()) {
      LogInfo("field of view: circle centre ({:.1f}, {:.1f}) px, radius {:.1f} px", result.fov.cx,
              result.fov.cy, result.fov.r);
    }
  } else {
    result.fov = internal::ParseFieldOfView(o.fov, probe.offset);
  }
  col_hi = {};
  col_lo = {};
  Grid column_grid;
  column_grid.shape = {1, ny, nx};
  const std::vector<uint8_t> column_mask = internal::ColumnMask(column_grid, result.fov);
  auto inside = [&](uint64_t i) { return column_mask.empty() || column_mask[i % plane] != 0; };

  // Ring artefacts: the same sample slices, centre and decision as Segment().
  std::optional<RingEstimator> rings;
  bool correct_rings = false;
  if (!result.binary_input) {
    PassTimer t(timings, "ring_detect");
    result.ring_centre = RingCentre(o.ring_centre, nx, ny, probe.offset, result.fov);
    rings.emplace(nx, ny, result.ring_centre, column_mask, RingWindowFor(o.ring_window, 0));
    correct_rings = internal::DecideRings(MeasureRings(ring_samples, *rings), o, result);
    if (correct_rings) rings->SetWindow(result.ring_window);
  }
  ring_samples = {};

  // Pass 2: Otsu threshold of the denoised volume. A fine histogram (2^20 bins over the input
  // range, which contains every denoised value) is rebinned onto Otsu's 1024 bins over the
  // denoised range, as OtsuThreshold() bins the whole volume.
  result.solid_is_bright = o.solid == "bright";
  if (result.binary_input) {
    LogInfo("input is binary: denoising and threshold skipped");
    result.threshold = 0.5f;
    result.solid_is_bright = true;
  } else if (o.threshold) {
    result.threshold = static_cast<float>(*o.threshold);
  } else {
    PassTimer t(timings, "threshold");
    const uint64_t reach = internal::DenoiseReachZ(o);
    constexpr int kFine = 1 << 20;
    std::vector<uint64_t> fine(kFine, 0);
    const double fine_width = vmax > vmin ? (vmax - vmin) / kFine : 1.0;
    float glo = std::numeric_limits<float>::infinity(), ghi = -glo;
    progress.Start("threshold slabs", plan.count);
    for (uint64_t k = 0; k < plan.count; ++k) {
      const auto [c0, c1] = core_of(k);
      const uint64_t d0 = c0 - std::min(reach, c0), d1 = std::min(nz, c1 + reach);
      InputVolume in = ReadSlab(read, probe, d0, d1 - d0);
      Grid gs;
      gs.shape = in.shape;
      gs.spacing = o.voxel_size;
      std::vector<float> grey = internal::Denoise(in, gs, o, nullptr);
      in = InputVolume();
      // Slices are corrected independently, so the core alone is what pass 3 will see there.
      if (correct_rings) CorrectRings(grey, gs, c0 - d0, c1 - d0, *rings);
      for (uint64_t i = (c0 - d0) * plane; i < (c1 - d0) * plane; ++i) {
        if (!inside(i)) continue;
        const float v = grey[i];
        glo = std::min(glo, v);
        ghi = std::max(ghi, v);
        const auto b = static_cast<int64_t>((static_cast<double>(v) - vmin) / fine_width);
        ++fine[std::clamp<int64_t>(b, 0, kFine - 1)];
      }
      if (!progress.Advance()) throw Cancelled("imaging: cancelled");
    }
    progress.End();
    if (!(ghi > glo)) {
      throw InvalidArgument(fmt::format(
          "imaging: the volume is uniform (every voxel {}): nothing to threshold", glo));
    }
    constexpr int kBins = 1024;
    const double width = (static_cast<double>(ghi) - glo) / kBins;
    std::vector<uint64_t> hist(kBins, 0);
    for (int b = 0; b < kFine; ++b) {
      if (fine[b] == 0) continue;
      const double centre = vmin + (b + 0.5) * fine_width;
      const auto c = static_cast<int64_t>((centre - glo) / width);
      hist[std::clamp<int64_t>(c, 0, kBins - 1)] += fine[b];
    }
    const int t_bin = OtsuBin(hist);
    result.threshold = static_cast<float>(glo + (t_bin + 1) * width);
    result.separability = OtsuSeparability(hist, t_bin);
    internal::CheckSeparability(result.separability, result.threshold);
  }
  LogInfo("threshold {} ({})", result.threshold,
          result.binary_input ? "binary"
          : o.threshold       ? "given"
                              : "Otsu");

  // Pass 3: segment every slab with its halo, write its core with provisional ids.
  h5::Dataset labels_ds = CreateLabelVolume(file, geometry);
  WriteRingAttributes(labels_ds, result);
  std::optional<h5::Dataset> gray_ds;
  if (keep_gray) {
    h5::DatasetOptions gopt;
    gopt.chunk = {std::min<uint64_t>(64, nz), std::min<uint64_t>(64, ny),
                  std::min<uint64_t>(64, nx)};
    gopt.deflate = 1;
    gray_ds = file.CreateDataset<float>("gray", {nz, ny, nx}, gopt);
  }
  std::vector<Accumulator> acc(1);  // provisional id 0 = background
  UnionFind uf;
  uf.Resize(1);
  std::vector<uint32_t> prev;  // labels of the previous slab from z = prev_z0 to its end
  uint64_t prev_z0 = 0;
  uint64_t solid = 0, valid = 0;
  const double r_in = result.fov.r - 1.5;
  const float thr = result.threshold;
  const bool bright = result.solid_is_bright;
  progress.Start("segment slabs", plan.count);
  for (uint64_t k = 0; k < plan.count; ++k) {
    const auto [c0, c1] = core_of(k);
    const uint64_t d0 = c0 - std::min(halo, c0), d1 = std::min(nz, c1 + halo);
    Grid gs;
    gs.shape = {d1 - d0, ny, nx};
    gs.spacing = o.voxel_size;
    const uint64_t n = gs.size();
    const uint64_t core_begin = (c0 - d0) * plane, core_end = (c1 - d0) * plane;
    std::vector<uint32_t> labels;
    {
      InputVolume in;
      {
        PassTimer t(timings, "read");
        in = ReadSlab(read, probe, d0, d1 - d0);
      }
      if (result.binary_input) {
        PassTimer t(timings, "threshold");
        labels.assign(n, 0);
        Visit(in, [&, c0 = c0, c1 = c1](auto data) {  // clang 14: no capture of bindings
          for (uint64_t i = 0; i < n; ++i) labels[i] = (data[i] != 0 && inside(i)) ? kSolid : 0;
          if (gray_ds) {
            std::vector<float> g(data.begin() + static_cast<std::ptrdiff_t>(core_begin),
                                 data.begin() + static_cast<std::ptrdiff_t>(core_end));
            if (vmax > 1) {
              for (float& v : g) v = static_cast<float>(v / vmax);
            }
            gray_ds->WriteSlab<float>({c0, 0, 0}, {c1 - c0, ny, nx}, g);
          }
        });
      } else {
        std::vector<float> grey;
        {
          PassTimer t(timings, "denoise");
          grey = internal::Denoise(in, gs, o, nullptr);
          in = InputVolume();
        }
        if (correct_rings) {
          PassTimer t(timings, "ring_correct");
          CorrectRings(grey, gs, 0, gs.nz(), *rings);
        }
        PassTimer t(timings, "threshold");
        if (gray_ds) {
          gray_ds->WriteSlab<float>(
              {c0, 0, 0}, {c1 - c0, ny, nx},
              std::span<const float>(grey.data() + core_begin, core_end - core_begin));
        }
        labels.assign(n, 0);
        const int64_t sn = static_cast<int64_t>(n);
#pragma omp parallel for schedule(static)
        for (int64_t i = 0; i < sn; ++i) {
          const bool s = bright ? grey[i] > thr : grey[i] < thr;
          labels[i] = (s && inside(static_cast<uint64_t>(i))) ? kSolid : 0;
        }
      }
    }
    bool any_solid = false;
    for (uint64_t i = 0; i < n; ++i) {
      if (labels[i] == kSolid) {
        any_solid = true;
        if (i >= core_begin && i < core_end) ++solid;
      }
    }
    for (uint64_t i = core_begin; i < core_end; ++i) valid += inside(i);
    uint64_t local = 0;
    if (any_solid) {
      internal::SegmentSolid(labels, gs, o, result, nullptr);
      PassTimer t(timings, "relabel");
      local = DropSmallAndRelabel(labels, gs, 0)[0];
    }
    const uint64_t base = acc.size() - 1;
    if (base + local >= kMaxLabel) {
      throw InvalidArgument(fmt::format(
          "imaging: more than {} grains over the slabs: too many for 32-bit labels", kMaxLabel));
    }
    acc.resize(base + local + 1);
    uf.Resize(acc.size());
    {
      PassTimer t(timings, "stitch");
      const auto b32 = static_cast<uint32_t>(base);
      for (uint32_t& l : labels) {
        if (l != 0) l += b32;
      }
      // Statistics over the core, in global voxel coordinates.
      for (uint64_t zl = c0 - d0; zl < c1 - d0; ++zl) {
        const auto z = static_cast<int64_t>(d0 + zl);
        for (uint64_t y = 0; y < ny; ++y) {
          const uint32_t* row = labels.data() + (zl * ny + y) * nx;
          for (uint64_t x = 0; x < nx; ++x) {
            const uint32_t l = row[x];
            if (l == 0) continue;
            Accumulator& a = acc[l];
            const std::array<int64_t, 3> c{static_cast<int64_t>(x), static_cast<int64_t>(y), z};
            ++a.count;
            for (int ax = 0; ax < 3; ++ax) {
              a.sum[ax] += c[ax];
              a.lo[ax] = std::min(a.lo[ax], c[ax]);
              a.hi[ax] = std::max(a.hi[ax], c[ax]);
            }
            a.first = std::min(a.first, (static_cast<uint64_t>(z) * ny + y) * nx + x);
            if (x == 0 || y == 0 || z == 0 || x + 1 == nx || y + 1 == ny ||
                static_cast<uint64_t>(z) + 1 == nz) {
              a.border = true;
            } else if (result.fov.active()) {
              const double dx = static_cast<double>(x) - result.fov.cx;
              const double dy = static_cast<double>(y) - result.fov.cy;
              if (dx * dx + dy * dy >= r_in * r_in) a.border = true;
            }
          }
        }
      }
      // Join with the previous slab by overlap in the slices both segmented.
      if (k > 0) {
        const uint64_t r0 = std::max(d0, prev_z0);
        const uint64_t r1 = std::min(d1, prev_z0 + prev.size() / plane);
        std::unordered_map<uint64_t, uint64_t> pairs;
        std::unordered_map<uint32_t, uint64_t> size_a, size_b;
        for (uint64_t z = r0; z < r1; ++z) {
          const uint32_t* pa = prev.data() + (z - prev_z0) * plane;
          const uint32_t* pb = labels.data() + (z - d0) * plane;
          for (uint64_t i = 0; i < plane; ++i) {
            const uint32_t a = pa[i], b = pb[i];
            if (a) ++size_a[a];
            if (b) ++size_b[b];
            if (a && b) ++pairs[(static_cast<uint64_t>(a) << 32) | b];
          }
        }
        // Best partner of each side (largest overlap, then smallest id).
        std::unordered_map<uint32_t, std::pair<uint64_t, uint32_t>> best_a, best_b;
        auto better = [](std::pair<uint64_t, uint32_t>& cur, uint64_t count, uint32_t id) {
          if (count > cur.first || (count == cur.first && id < cur.second)) cur = {count, id};
        };
        for (const auto& [key, count] : pairs) {
          const auto a = static_cast<uint32_t>(key >> 32), b = static_cast<uint32_t>(key);
          better(best_a.try_emplace(a, 0, 0xFFFFFFFFu).first->second, count, b);
          better(best_b.try_emplace(b, 0, 0xFFFFFFFFu).first->second, count, a);
        }
        for (const auto& [key, count] : pairs) {
          const auto a = static_cast<uint32_t>(key >> 32), b = static_cast<uint32_t>(key);
          if (best_a[a].second == b && best_b[b].second == a &&
              2 * count >= std::min(size_a[a], size_b[b])) {
            uf.Union(a, b);
          }
        }
      }
    }
    {
      PassTimer t(timings, "write");
      labels_ds.WriteSlab<uint32_t>(
          {c0, 0, 0}, {c1 - c0, ny, nx},
          std::span<const uint32_t>(labels.data() + core_begin, core_end - core_begin));
    }
    if (k + 1 < plan.count) {
      prev_z0 = std::max(d0, c1 - std::min(halo, c1));
      prev.assign(labels.begin() + static_cast<std::ptrdiff_t>((prev_z0 - d0) * plane),
                  labels.end());
    }
    if (!progress.Advance()) throw Cancelled("imaging: cancelled");
  }
  progress.End();
  prev = {};

  result.solid_fraction = SolidFractionOrThrow(solid, valid, result.threshold);

  // Unify, drop small grains, renumber in raster order of the first voxel.
  std::vector<uint32_t> final_id(acc.size(), 0);
  {
    PassTimer t(timings, "relabel");
    for (uint32_t p = 1; p < acc.size(); ++p) {
      const uint32_t r = uf.Find(p);
      if (r != p) {
        acc[r].Absorb(acc[p]);
        acc[p].count = 0;
      }
    }
    std::vector<uint32_t> kept;
    uint64_t grains = 0;
    for (uint32_t p = 1; p < acc.size(); ++p) {
      if (uf.Find(p) != p || acc[p].count == 0) continue;
      ++grains;
      if (static_cast<uint64_t>(acc[p].count) < o.min_voxels) {
        ++result.dropped;
      } else {
        kept.push_back(p);
      }
    }
    result.markers = grains;
    // Every slab that writes part of a grain no longer than the halo has seen all of it; a
    // longer one may have been cut or joined inconsistently.
    uint64_t longest = 0, longest_id = 0;
    for (const uint32_t p : kept) {
      const auto e = static_cast<uint64_t>(acc[p].hi[2] - acc[p].lo[2] + 1);
      if (e > longest) {
        longest = e;
        longest_id = p;
      }
    }
    if (longest > halo) {
      throw InvalidArgument(fmt::format(
          "imaging: --halo {}: a grain spans {} slices (z = {}..{}), more than the halo, so the "
          "slabs may have cut it or joined it inconsistently; raise --halo above the longest "
          "grain or raise --memory-limit",
          halo, longest, acc[longest_id].lo[2], acc[longest_id].hi[2]));
    }
    std::sort(kept.begin(), kept.end(),
              [&](uint32_t a, uint32_t b) { return acc[a].first < acc[b].first; });
    if (kept.empty()) {
      throw InvalidArgument(fmt::format(
          "imaging: no grain left (threshold {}, {} markers, all under --min-voxels {}): check "
          "--threshold, --solid and --min-voxels",
          result.threshold, result.markers, o.min_voxels));
    }
    std::vector<uint32_t> id_of_root(acc.size(), 0);
    for (size_t k = 0; k < kept.size(); ++k) id_of_root[kept[k]] = static_cast<uint32_t>(k + 1);
    for (uint32_t p = 1; p < acc.size(); ++p) final_id[p] = id_of_root[uf.Find(p)];
    result.grains.resize(kept.size());
    for (size_t k = 0; k < kept.size(); ++k) {
      const Accumulator& a = acc[kept[k]];
      GrainRecord& r = result.grains[k];
      r.id = static_cast<uint32_t>(k + 1);
      r.voxel_count = a.count;
      r.bbox_min = a.lo;
      r.bbox_max = a.hi;
      const double cnt = static_cast<double>(a.count);
      r.centroid = geometry.WorldFromVoxel(static_cast<double>(a.sum[0]) / cnt,
                                           static_cast<double>(a.sum[1]) / cnt,
                                           static_cast<double>(a.sum[2]) / cnt);
      r.equivalent_diameter = std::cbrt(6.0 * cnt * geometry.voxel_volume() / std::numbers::pi);
      r.touches_border = a.border;
      if (a.border) ++result.on_border;
    }
  }
  {
    PassTimer t(timings, "write");
    std::vector<uint32_t> buffer;
    for (uint64_t z = 0; z < nz; z += 64) {
      const uint64_t dz = std::min<uint64_t>(64, nz - z);
      buffer.resize(dz * plane);
      labels_ds.ReadSlab<uint32_t>({z, 0, 0}, {dz, ny, nx}, std::span<uint32_t>(buffer));
      for (uint32_t& l : buffer) l = final_id[l];
      labels_ds.WriteSlab<uint32_t>({z, 0, 0}, {dz, ny, nx}, buffer);
    }
    WriteGrainTable(file, result.grains);
    if (gray_ds) {
      WriteVolumeGeometry(*gray_ds, geometry);
      gray_ds->SetAttribute("threshold", static_cast<double>(result.threshold));
      gray_ds->SetAttribute("solid_is_bright",
                            static_cast<uint8_t>(result.solid_is_bright ? 1 : 0));
    }
  }
  // Per-slab pass times of SegmentSolid went to result.timings; merge with ours.
  timings.insert(timings.end(), result.timings.begin(), result.timings.end());
  result.timings = SumTimings(timings);
  return result;
}

}  // namespace ct2dem::imaging
