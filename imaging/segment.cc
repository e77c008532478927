#include "imaging/segment.h"

#include <fmt/format.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <numbers>
#include <sstream>

#include "core/error.h"
#include "core/log.h"
#include "imaging/internal/steps.h"
#include "imaging/rings.h"

namespace ct2dem::imaging {
namespace {

using internal::PassTimer;
using internal::Visit;

std::vector<double> ParseDoubles(const std::string& text, const std::string& option) {
  std::vector<double> out;
  std::stringstream ss(text);
  std::string item;
  while (std::getline(ss, item, ',')) {
    try {
      size_t used = 0;
      out.push_back(std::stod(item, &used));
      if (used != item.size()) throw std::invalid_argument(item);
    } catch (const std::exception&) {
      throw InvalidArgument(
          fmt::format("imaging: {} '{}': '{}' is not a number", option, text, item));
    }
  }
  return out;
}

}  // namespace

void SegmentOptions::Validate() const {
  for (double v : voxel_size) {
    if (!(std::isfinite(v) && v > 0)) {
      throw InvalidArgument(
          fmt::format("imaging: --voxel-size {}: must be finite and > 0 (metres)", v));
    }
  }
  if (denoise != "gaussian" && denoise != "median" && denoise != "nlmeans" && denoise != "none") {
    throw InvalidArgument(fmt::format(
        "imaging: --denoise '{}': expected gaussian, median, nlmeans or none", denoise));
  }
  if (!(std::isfinite(nlm_h) && nlm_h >= 0)) {
    throw InvalidArgument(
        fmt::format("imaging: --nlm-h {}: must be >= 0 (grey levels; 0 = from the noise)", nlm_h));
  }
  if (rings != "off" && rings != "on" && rings != "auto") {
    throw InvalidArgument(fmt::format("imaging: --rings '{}': expected off, on or auto", rings));
  }
  ValidateRingCentre(ring_centre);
  if (!(std::isfinite(ring_window) &&
        (ring_window == 0 || (ring_window >= 3 && ring_window <= 201)))) {
    throw InvalidArgument(fmt::format(
        "imaging: --ring-window {}: must be 0 (by the ring strength) or in [3, 201] pixels",
        ring_window));
  }
  if (!(std::isfinite(sigma) && sigma >= 0 && sigma <= 20)) {
    throw InvalidArgument(fmt::format("imaging: --sigma {}: must be in [0, 20] voxels", sigma));
  }
  if (threshold && !std::isfinite(*threshold)) {
    throw InvalidArgument(fmt::format("imaging: --threshold {}: must be finite", *threshold));
  }
  if (solid != "bright" && solid != "dark") {
    throw InvalidArgument(fmt::format("imaging: --solid '{}': expected bright or dark", solid));
  }
  if (fov != "auto" && fov != "none") {
    const std::vector<double> v = ParseDoubles(fov, "--fov");
    if (v.size() != 3 || !(v[2] > 0)) {
      throw InvalidArgument(
          fmt::format("imaging: --fov '{}': expected auto, none or cx,cy,r with r > 0", fov));
    }
  }
  if (!(std::isfinite(h) && h >= 0)) {
    throw InvalidArgument(fmt::format("imaging: --h {}: must be >= 0 voxels", h));
  }
  if (connectivity != 6 && connectivity != 26) {
    throw InvalidArgument(
        fmt::format("imaging: --connectivity {}: expected 6 or 26", connectivity));
  }
  if (watershed != "ascent" && watershed != "flood") {
    throw InvalidArgument(
        fmt::format("imaging: --watershed '{}': expected ascent or flood", watershed));
  }
  if (!(std::isfinite(merge_ratio) && merge_ratio >= 0 && merge_ratio < 1)) {
    throw InvalidArgument(
        fmt::format("imaging: --merge-ratio {}: must be in [0, 1) (0 = off)", merge_ratio));
  }
}

Json SegmentOptions::ToJson() const {
  Json j = Json::MakeObject();
  j["voxel_size"] = std::vector<double>(voxel_size.begin(), voxel_size.end());
  j["denoise"] = denoise;
  j["sigma"] = sigma;
  j["nlm_h"] = nlm_h;
  j["rings"] = rings;
  j["ring_centre"] = ring_centre;
  j["ring_window"] = ring_window;
  j["allow_rings"] = allow_rings;
  j["threshold"] = threshold ? Json(*threshold) : Json("otsu");
  j["solid"] = solid;
  j["fill_holes"] = fill_holes;
  j["min_speck"] = min_speck;
  j["fov"] = fov;
  j["h"] = h;
  j["connectivity"] = connectivity;
  j["watershed"] = watershed;
  j["merge_ratio"] = merge_ratio;
  j["min_voxels"] = min_voxels;
  return j;
}

Json SegmentResult::Summary() const {
  Json j = Json::MakeObject();
  j["shape"] = std::vector<uint64_t>(geometry.shape.begin(), geometry.shape.end());
  j["binary_input"] = binary_input;
  j["threshold"] = static_cast<double>(threshold);
  j["solid_is_bright"] = solid_is_bright;
  j["otsu_separability"] = separability;
  j["ring_strength"] = ring_strength;
  j["ring_rms"] = ring_rms;
  j["ring_correction"] = rings_corrected;
  j["rings_allowed"] = rings_allowed;
  j["ring_window"] = ring_window;
  j["ring_centre"] = std::vector<double>{ring_centre[0], ring_centre[1]};
  j["solid_fraction"] = solid_fraction;
  if (fov.active()) {
    j["fov"] = std::vector<double>{fov.cx, fov.cy, fov.r};
  } else {
    j["fov"] = nullptr;
  }
  j["holes_filled_voxels"] = holes_filled;
  j["specks_removed"] = specks_removed;
  j["maxima"] = maxima;
  j["markers"] = markers;
  j["merged"] = merged;
  j["dropped_small"] = dropped;
  j["grains"] = static_cast<uint64_t>(grains.size());
  j["on_border"] = on_border;
  j["slabs"] = slabs;
  j["halo"] = halo;
  Json t = Json::MakeObject();
  double total = 0;
  for (const PassTime& p : timings) {
    t[p.name] = p.seconds;
    total += p.seconds;
  }
  t["total"] = total;
  j["seconds"] = t;
  return j;
}

bool IsBinary(const InputVolume& input) {
  return Visit(input, [](auto data) {
    bool ones = true, bytes = true;
    for (auto v : data) {
      const bool zero = v == 0;
      ones = ones && (zero || v == 1);
      bytes = bytes && (zero || v == 255);
      if (!ones && !bytes) return false;
    }
    return true;
  });
}

FieldOfView DetectFieldOfView(const InputVolume& input) {
  const uint64_t nx = input.shape[2], ny = input.shape[1], nz = input.shape[0];
  if (nx < 16 || ny < 16) return {};
  // Per-column maximum and minimum over z.
  std::vector<float> hi(nx * ny, -std::numeric_limits<float>::infinity());
  std::vector<float> lo(nx * ny, std::numeric_limits<float>::infinity());
  Visit(input, [&](auto data) {
    for (uint64_t z = 0; z < nz; ++z) {
      for (uint64_t i = 0; i < nx * ny; ++i) {
        const float v = static_cast<float>(data[z * nx * ny + i]);
        hi[i] = std::max(hi[i], v);
        lo[i] = std::min(lo[i], v);
      }
    }
  });
  return internal::FitFieldOfView(hi, lo, nx, ny);
}

namespace internal {

FieldOfView FitFieldOfView(const std::vector<float>& hi, const std::vector<float>& lo, uint64_t nx,
                           uint64_t ny) {
  if (nx < 16 || ny < 16) return {};
  std::vector<float> sorted = hi;
  std::nth_element(sorted.begin(), sorted.begin() + sorted.size() / 2, sorted.end());
  const float median = sorted[sorted.size() / 2];
  const auto [mn, mx] = std::minmax_element(hi.begin(), hi.end());
  const float range = *mx - *mn;
  if (!(range > 0)) return {};
  std::vector<float> corner;
  float corner_variation = 0;
  for (uint64_t cy : {uint64_t{0}, ny - 3}) {
    for (uint64_t cx : {uint64_t{0}, nx - 3}) {
      for (uint64_t y = cy; y < cy + 3; ++y) {
        for (uint64_t x = cx; x < cx + 3; ++x) {
          corner.push_back(hi[y * nx + x]);
          corner_variation = std::max(corner_variation, hi[y * nx + x] - lo[y * nx + x]);
        }
      }
    }
  }
  const auto [cmin, cmax] = std::minmax_element(corner.begin(), corner.end());
  const float fill = *cmax;
  // A fill value is constant in every corner and over all slices, and well below the content.
  if (*cmax - *cmin > 0.05f * range || corner_variation > 0.05f * range ||
      median - fill < 0.25f * range) {
    return {};
  }
  const float cut = fill + 0.25f * (median - fill);
  // Outside = the region at the fill value connected to the image edge (2-D, 4-connected).
  std::vector<uint8_t> outside(nx * ny, 0);
  std::vector<uint64_t> stack;
  auto seed = [&](uint64_t i) {
    if (!outside[i] && hi[i] <= cut) {
      outside[i] = 1;
      stack.push_back(i);
    }
  };
  for (uint64_t x = 0; x < nx; ++x) {
    seed(x);
    seed((ny - 1) * nx + x);
  }
  for (uint64_t y = 0; y < ny; ++y) {
    seed(y * nx);
    seed(y * nx + nx - 1);
  }
  while (!stack.empty()) {
    const uint64_t i = stack.back();
    stack.pop_back();
    const uint64_t x = i % nx, y = i / nx;
    if (x > 0) seed(i - 1);
    if (x + 1 < nx) seed(i + 1);
    if (y > 0) seed(i - nx);
    if (y + 1 < ny) seed(i + nx);
  }
  // Kåsa fit: minimise Σ (x² + y² + D x + E y + F)² over the inside boundary pixels.
  double s[3][3] = {{0}}, b[3] = {0};
  uint64_t count = 0;
  for (uint64_t y = 1; y + 1 < ny; ++y) {
    for (uint64_t x = 1; x + 1 < nx; ++x) {
      const uint64_t i = y * nx + x;
      if (outside[i]) continue;
      if (!(outside[i - 1] || outside[i + 1] || outside[i - nx] || outside[i + nx])) continue;
      const double px = static_cast<double>(x), py = static_cast<double>(y);
      const double row[3] = {px, py, 1.0};
      const double rhs = -(px * px + py * py);
      for (int a = 0; a < 3; ++a) {
        for (int c = 0; c < 3; ++c) s[a][c] += row[a] * row[c];
        b[a] += row[a] * rhs;
      }
      ++count;
    }
  }
  if (count < 16) return {};
  // Solve the 3×3 normal equations (Cramer's rule is fine at this size).
  auto det3 = [](double m[3][3]) {
    return m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1]) -
           m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0]) +
           m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0]);
  };
  const double det = det3(s);
  if (std::abs(det) < 1e-12) return {};
  double sol[3];
  for (int k = 0; k < 3; ++k) {
    double m[3][3];
    for (int a = 0; a < 3; ++a) {
      for (int c = 0; c < 3; ++c) m[a][c] = c == k ? b[a] : s[a][c];
    }
    sol[k] = det3(m) / det;
  }
  FieldOfView fov;
  fov.cx = -sol[0] / 2;
  fov.cy = -sol[1] / 2;
  const double r2 = fov.cx * fov.cx + fov.cy * fov.cy - sol[2];
  if (!(r2 > 0)) return {};
  fov.r = std::sqrt(r2) - 1.0;
  if (fov.r < 0.25 * static_cast<double>(std::min(nx, ny))) {
    LogWarning("field of view: fitted circle of radius {:.1f} px is implausibly small; ignored",
               fov.r);
    return {};
  }
  return fov;
}

std::vector<uint8_t> ColumnMask(const Grid& g, const FieldOfView& fov) {
  if (!fov.active()) return {};
  std::vector<uint8_t> m(g.nx() * g.ny());
  for (uint64_t y = 0; y < g.ny(); ++y) {
    for (uint64_t x = 0; x < g.nx(); ++x) {
      m[y * g.nx() + x] = fov.Inside(static_cast<double>(x), static_cast<double>(y)) ? 1 : 0;
    }
  }
  return m;
}

FieldOfView ParseFieldOfView(const std::string& fov, const std::array<uint64_t, 3>& offset) {
  if (fov == "auto" || fov == "none") return {};
  const std::vector<double> v = ParseDoubles(fov, "--fov");
  return {v[0] - static_cast<double>(offset[0]), v[1] - static_cast<double>(offset[1]), v[2]};
}

bool DecideRings(const RingMeasure& m, const SegmentOptions& o, SegmentResult& result) {
  result.ring_strength = m.strength;
  result.ring_rms = m.rms;
  const bool strong = m.strength >= kRingStrengthThreshold;
  const bool correct = o.rings == "on" || (o.rings == "auto" && strong);
  result.rings_corrected = correct;
  result.ring_window = correct ? RingWindowFor(o.ring_window, m.strength) : 0.0;
  LogInfo(
      "ring strength {:.3f} of the grain/pore contrast (RMS {:.3g} of {:.3g} grey levels; "
      "centre ({:.1f}, {:.1f}) px): {}",
      m.strength, m.rms, m.contrast, result.ring_centre[0], result.ring_centre[1],
      correct ? "correcting" : "not correcting");
  if (o.rings == "off" && m.strength >= kRingResidualWarning && !o.allow_rings) {
    throw NumericalError(fmt::format(
        "imaging: ring artefacts: ring strength {:.3f} of the grain/pore contrast is at or above "
        "{} with --rings off; rings this strong cut grains along them (48-74 % of the grains "
        "matched on the 256^3 phantom): use --rings auto (or on) to correct them, check "
        "--ring-centre (the rotation centre, now ({:.1f}, {:.1f}) px), or give --allow-rings to "
        "keep them uncorrected",
        m.strength, kRingResidualWarning, result.ring_centre[0], result.ring_centre[1]));
  }
  if (strong && o.rings == "off") {
    result.rings_allowed = m.strength >= kRingResidualWarning;
    if (result.rings_allowed) {
      LogWarning(
          "imaging: ring artefacts: ring strength {:.3f} of the grain/pore contrast (>= {}) kept "
          "by --rings off --allow-rings: no accuracy is stated for the result (48-74 % of the "
          "grains matched on the 256^3 phantom); use --rings auto or on (check --ring-centre)",
          m.strength, kRingResidualWarning);
    } else {
      LogWarning(
          "imaging: ring artefacts: ring strength {:.3f} of the grain/pore contrast (>= {}) with "
          "--rings off: rings this strong can cut grains along them (stated accuracy for "
          "uncorrected rings below {}: >= {:.0f} % of the grains matched, <= {:.0f} % cut, "
          "<= {:.0f} % merged, against 95 % / 5 % / 5 % when corrected): use --rings auto or on "
          "(check --ring-centre)",
          m.strength, kRingStrengthThreshold, kRingResidualWarning,
          100 * kUncorrectedRingMinMatched, 100 * kUncorrectedRingMaxOver,
          100 * kUncorrectedRingMaxUnder);
    }
  }
  if (correct && m.strength >= kRingResidualWarning) {
    LogWarning(
        "imaging: ring artefacts: ring strength {:.3f} of the grain/pore contrast (>= {}): "
        "corrected with a {} px radial median, but rings this strong may be only partly removed "
        "(wider clusters of adjacent rings, and rings within 2 px of the field of view's edge) "
        "and may still cut grains: check the result",
        m.strength, kRingResidualWarning, result.ring_window);
  }
  return correct;
}

void CheckSeparability(double separability, float threshold) {
  if (separability < kMinSeparability) {
    throw NumericalError(fmt::format(
        "imaging: the grey histogram is not bimodal (Otsu separability {:.3f} < {}; threshold "
        "{}): no clear solid/pore contrast after denoising (signal-to-noise too low, or no "
        "grains): denoise more (--sigma, --denoise nlmeans) or give --threshold",
        separability, kMinSeparability, threshold));
  }
}

uint64_t DenoiseReachZ(const SegmentOptions& o) {
  if (o.denoise == "median") return 1;
  if (o.denoise == "gaussian" && o.sigma > 0) {
    // GaussianFilter's radius on z: ceil(3 sigma_z), at least 1.
    const double min_spacing = std::min({o.voxel_size[0], o.voxel_size[1], o.voxel_size[2]});
    const double sigma_z = o.sigma * min_spacing / o.voxel_size[2];
    return static_cast<uint64_t>(std::max(1.0, std::ceil(3.0 * sigma_z)));
  }
  return 0;  // none, and nlmeans (per slice)
}

std::vector<float> Denoise(const InputVolume& input, const Grid& grid, const SegmentOptions& o,
                           Progress* progress) {
  return Visit(input, [&](auto data) {
    if (o.denoise == "gaussian") return GaussianFilter(data, grid, o.sigma, progress);
    if (o.denoise == "median") return MedianFilter3(data, grid, progress);
    if (o.denoise == "nlmeans") return NonLocalMeans(data, grid, o.nlm_h, progress);
    return ToFloat(data);
  });
}

void SegmentSolid(std::vector<uint32_t>& labels, const Grid& grid, const SegmentOptions& o,
                  SegmentResult& result, Progress* progress) {
  const double min_spacing = std::min({o.voxel_size[0], o.voxel_size[1], o.voxel_size[2]});
  if (o.fill_holes) {
    PassTimer t(result.timings, "fill_holes");
    const uint64_t filled = FillHoles(labels, grid, o.connectivity, progress);
    result.holes_filled += filled;
    LogDebug("filled {} voxels of enclosed pores", filled);
  }
  if (o.min_speck > 1) {
    PassTimer t(result.timings, "remove_specks");
    const uint64_t removed = RemoveSpecks(labels, grid, o.min_speck, o.connectivity, progress);
    result.specks_removed += removed;
    LogDebug("removed {} specks under {} voxels", removed, o.min_speck);
  }
  {
    std::vector<float> distance;
    {
      PassTimer t(result.timings, "distance_map");
      Grid scaled = grid;
      for (double& s : scaled.spacing) s /= min_spacing;  // distances in voxels
      distance = DistanceTransform(labels, scaled, progress);
    }
    PassTimer t(result.timings, "watershed");
    const WatershedStats ws =
        o.watershed == "flood"
            ? Watershed(labels, distance, grid, o.h, o.connectivity, progress)
            : WatershedAscent(labels, distance, grid, o.h, o.connectivity, progress);
    result.maxima += ws.maxima;
    result.markers += ws.markers;
    LogDebug("{} distance maxima, {} h-maxima markers (h = {} voxels)", ws.maxima, ws.markers, o.h);
  }
  if (o.merge_ratio > 0) {
    PassTimer t(result.timings, "merge");
    const uint64_t merged = MergeOverSegmented(labels, grid, o.merge_ratio);
    result.merged += merged;
    LogDebug("merged {} over-segmented pairs", merged);
  }
}

}  // namespace internal

double SolidFractionOrThrow(uint64_t solid, uint64_t valid, double threshold) {
  if (solid == 0) {
    throw InvalidArgument(fmt::format(
        "imaging: threshold {} leaves no solid voxel: the volume is all background", threshold));
  }
  if (solid == valid) {
    throw InvalidArgument(fmt::format(
        "imaging: threshold {} makes every voxel solid: the volume is all solid, no pore space "
        "to separate grains",
        threshold));
  }
  return static_cast<double>(solid) / static_cast<double>(valid);
}

SegmentResult Segment(InputVolume input, const SegmentOptions& o, ProgressMode mode,
                      const GrayCallback& gray_callback) {
  o.Validate();
  SegmentResult result;
  Progress progress(mode);
  Grid grid;
  grid.shape = input.shape;
  grid.spacing = o.voxel_size;
  VolumeGeometry& geometry = result.geometry;
  geometry.shape = input.shape;
  geometry.voxel_size = o.voxel_size;
  for (int a = 0; a < 3; ++a)
    geometry.origin[a] = static_cast<double>(input.offset[a]) * o.voxel_size[a];
  const uint64_t n = grid.size();

  result.binary_input = IsBinary(input);
  // Field of view, in voxels of the cropped volume.
  if (o.fov == "auto") {
    if (!result.binary_input) result.fov = DetectFieldOfView(input);
    if (result.fov.active()) {
      LogInfo("field of view: circle centre ({:.1f}, {:.1f}) px, radius {:.1f} px", result.fov.cx,
              result.fov.cy, result.fov.r);
    }
  } else {
    result.fov = internal::ParseFieldOfView(o.fov, input.offset);
  }
  const std::vector<uint8_t> column_mask = internal::ColumnMask(grid, result.fov);
  auto inside = [&](uint64_t i) {
    return column_mask.empty() || column_mask[i % (grid.nx() * grid.ny())] != 0;
  };

  // Ring artefacts: measured on sample slices of the input, corrected after the denoise step.
  std::optional<RingEstimator> rings;
  bool correct_rings = false;
  if (!result.binary_input) {
    PassTimer t(result.timings, "ring_detect");
    result.ring_centre = RingCentre(o.ring_centre, grid.nx(), grid.ny(), input.offset, result.fov);
    rings.emplace(grid.nx(), grid.ny(), result.ring_centre, column_mask,
                  RingWindowFor(o.ring_window, 0));
    const uint64_t plane = grid.nx() * grid.ny();
    std::vector<std::vector<float>> samples;
    for (uint64_t z : RingSampleSlices(grid.nz())) {
      Visit(input, [&](auto data) {
        samples.emplace_back(data.begin() + static_cast<std::ptrdiff_t>(z * plane),
                             data.begin() + static_cast<std::ptrdiff_t>((z + 1) * plane));
      });
    }
    correct_rings = internal::DecideRings(MeasureRings(samples, *rings), o, result);
    if (correct_rings) rings->SetWindow(result.ring_window);
  }

  std::vector<uint32_t> labels(n, 0);
  result.solid_is_bright = o.solid == "bright";
  if (result.binary_input) {
    LogInfo("input is binary: denoising and threshold skipped");
    PassTimer t(result.timings, "threshold");
    result.threshold = 0.5f;  // of the grey volume scaled to {0, 1}
    result.solid_is_bright = true;
    Visit(input, [&](auto data) {
      const int64_t sn = static_cast<int64_t>(n);
#pragma omp parallel for schedule(static)
      for (int64_t i = 0; i < sn; ++i) labels[i] = (data[i] != 0 && inside(i)) ? kSolid : 0;
    });
    if (gray_callback) {
      std::vector<float> gray = Visit(input, [](auto data) { return ToFloat(data); });
      const float scale = *std::max_element(gray.begin(), gray.end());
      if (scale > 1) {
        for (float& v : gray) v /= scale;
      }
      gray_callback(gray, 0.5f, true);
    }
    input = InputVolume();
  } else {
    std::vector<float> grey;
    {
      PassTimer t(result.timings, "denoise");
      grey = internal::Denoise(input, grid, o, &progress);
      input = InputVolume();
    }
    if (correct_rings) {
      PassTimer t(result.timings, "ring_correct");
      CorrectRings(grey, grid, 0, grid.nz(), *rings, &progress);
    }
    {
      PassTimer t(result.timings, "threshold");
      result.threshold = o.threshold
                             ? static_cast<float>(*o.threshold)
                             : OtsuThreshold(grey, grid, column_mask, 1024, &result.separability);
      if (!o.threshold) internal::CheckSeparability(result.separability, result.threshold);
      LogInfo("threshold {} ({})", result.threshold, o.threshold ? "given" : "Otsu");
      if (gray_callback) gray_callback(grey, result.threshold, result.solid_is_bright);
      const float thr = result.threshold;
      const bool bright = result.solid_is_bright;
      const int64_t sn = static_cast<int64_t>(n);
#pragma omp parallel for schedule(static)
      for (int64_t i = 0; i < sn; ++i) {
        const bool solid = bright ? grey[i] > thr : grey[i] < thr;
        labels[i] = (solid && inside(i)) ? kSolid : 0;
      }
    }
  }
  uint64_t solid = 0, valid = 0;
  {
    const int64_t sn = static_cast<int64_t>(n);
#pragma omp parallel for reduction(+ : solid, valid) schedule(static)
    for (int64_t i = 0; i < sn; ++i) {
      solid += labels[i] == kSolid;
      valid += inside(i);
    }
  }
  result.solid_fraction = SolidFractionOrThrow(solid, valid, result.threshold);
  LogInfo("solid fraction {:.3f}", result.solid_fraction);

  internal::SegmentSolid(labels, grid, o, result, &progress);
  LogInfo("filled {} voxels of enclosed pores, removed {} specks under {} voxels",
          result.holes_filled, result.specks_removed, o.min_speck);
  LogInfo("{} distance maxima, {} h-maxima markers (h = {} voxels)", result.maxima, result.markers,
          o.h);
  if (o.merge_ratio > 0) LogInfo("merged {} over-segmented pairs", result.merged);
  uint32_t count = 0;
  {
    PassTimer t(result.timings, "relabel");
    const auto [kept, dropped] = DropSmallAndRelabel(labels, grid, o.min_voxels);
    count = static_cast<uint32_t>(kept);
    result.dropped = dropped;
  }
  if (count == 0) {
    throw InvalidArgument(fmt::format(
        "imaging: no grain left (threshold {}, {} markers, all under --min-voxels {}): check "
        "--threshold, --solid and --min-voxels",
        result.threshold, result.markers, o.min_voxels));
  }
  {
    PassTimer t(result.timings, "grain_table");
    const std::vector<GrainStats> stats = ComputeGrainStats(labels, grid, count, result.fov);
    result.grains.resize(count);
    for (uint32_t k = 0; k < count; ++k) {
      const GrainStats& s = stats[k];
      GrainRecord& r = result.grains[k];
      r.id = k + 1;
      r.voxel_count = s.voxel_count;
      r.bbox_min = s.bbox_min;
      r.bbox_max = s.bbox_max;
      r.centroid = geometry.WorldFromVoxel(s.centroid[0], s.centroid[1], s.centroid[2]);
      r.equivalent_diameter = std::cbrt(6.0 * static_cast<double>(s.voxel_count) *
                                        geometry.voxel_volume() / std::numbers::pi);
      r.touches_border = s.touches_border;
      if (s.touches_border) ++result.on_border;
    }
  }
  result.labels = std::move(labels);
  return result;
}

}  // namespace ct2dem::imaging
