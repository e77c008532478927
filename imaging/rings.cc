#include "imaging/rings.h"

#include <fmt/format.h>

#include <algorithm>
#include <cmath>
#include <limits>
#include <numbers>
#include <sstream>

#include "core/error.h"

namespace ct2dem::imaging {
namespace {

constexpr uint32_t kInvalid = std::numeric_limits<uint32_t>::max();
// Radii under this many pixels are not corrected: a circle of radius 2 has ~12 pixels, too few
// for the angular median to tell a ring from the structure.
constexpr size_t kMinRadius = 2;
// Smallest half-width of the shrunken radial window near the edge of the valid region (5
// samples: a median of 5 removes a ring of up to 2 samples).
constexpr int64_t kMinEdgeHalfWindow = 2;
// Fewest valid angular samples for a radius to get a profile value.
constexpr size_t kMinAngularSamples = 8;

// Median of v (reordered); v not empty. The upper middle for an even count (as the sliding
// window's).
float Median(std::vector<float>& v) {
  const auto mid = v.begin() + static_cast<std::ptrdiff_t>(v.size() / 2);
  std::nth_element(v.begin(), mid, v.end());
  return *mid;
}

bool ParsePair(const std::string& text, double& a, double& b) {
  const size_t comma = text.find(',');
  if (comma == std::string::npos || text.find(',', comma + 1) != std::string::npos) return false;
  try {
    size_t used = 0;
    const std::string sa = text.substr(0, comma), sb = text.substr(comma + 1);
    a = std::stod(sa, &used);
    if (used != sa.size()) return false;
    b = std::stod(sb, &used);
    if (used != sb.size()) return false;
  } catch (const std::exception&) {
    return false;
  }
  return std::isfinite(a) && std::isfinite(b);
}

}  // namespace

double RingWindowFor(double option, double strength) {
  if (option > 0) return option;
  return strength >= kRingResidualWarning ? kStrongRingWindow : kDefaultRingWindow;
}

void RingEstimator::SetWindow(double window) {
  half_ = std::max(1, static_cast<int>(std::lround(0.5 * (window - 1))));
}

void ValidateRingCentre(const std::string& text) {
  double a = 0, b = 0;
  if (text == "slice" || text == "fov" || ParsePair(text, a, b)) return;
  throw InvalidArgument(fmt::format(
      "imaging: --ring-centre '{}': expected slice, fov or cx,cy (pixels of the original slices)",
      text));
}

std::array<double, 2> RingCentre(const std::string& text, uint64_t nx, uint64_t ny,
                                 const std::array<uint64_t, 3>& offset, const FieldOfView& fov) {
  ValidateRingCentre(text);
  if (text == "fov" && fov.active()) return {fov.cx, fov.cy};
  if (text == "slice" || text == "fov") {
    return {0.5 * (static_cast<double>(nx) - 1), 0.5 * (static_cast<double>(ny) - 1)};
  }
  double a = 0, b = 0;
  ParsePair(text, a, b);
  return {a - static_cast<double>(offset[0]), b - static_cast<double>(offset[1])};
}

RingEstimator::RingEstimator(uint64_t nx, uint64_t ny, std::array<double, 2> centre,
                             std::span<const uint8_t> column_valid, double window)
    : nx_(nx), ny_(ny), centre_(centre) {
  if (nx < 2 || ny < 2 || nx * ny >= kInvalid) {
    throw InvalidArgument(fmt::format(
        "imaging: --rings: slices of {} x {} pixels are outside what the ring correction "
        "handles (2 x 2 to 2^32 pixels)",
        nx, ny));
  }
  valid_.assign(nx * ny, 1);
  if (!column_valid.empty()) valid_.assign(column_valid.begin(), column_valid.end());
  SetWindow(window);
  detection_half_ = static_cast<int>(std::lround(0.5 * (kRingDetectionWindow - 1)));
  // Farthest valid pixel from the centre.
  double r_max = 0;
  for (uint64_t y = 0; y < ny; ++y) {
    for (uint64_t x = 0; x < nx; ++x) {
      if (!valid_[y * nx + x]) continue;
      r_max = std::max(r_max, std::hypot(static_cast<double>(x) - centre[0],
                                         static_cast<double>(y) - centre[1]));
    }
  }
  radii_ = static_cast<size_t>(std::ceil(r_max)) + 2;
  // An even number of angles (the opposite direction is a whole row away), one pixel apart at
  // the largest radius.
  angles_ = 2 * static_cast<size_t>(std::ceil(std::numbers::pi * r_max));
  angles_ = std::max<size_t>(angles_, 16);
  base_.assign(angles_ * radii_, kInvalid);
  fx_.assign(angles_ * radii_, 0.0f);
  fy_.assign(angles_ * radii_, 0.0f);
  for (size_t a = 0; a < angles_; ++a) {
    const double th = 2 * std::numbers::pi * static_cast<double>(a) / static_cast<double>(angles_);
    const double c = std::cos(th), s = std::sin(th);
    for (size_t r = 0; r < radii_; ++r) {
      const double px = centre[0] + static_cast<double>(r) * c;
      const double py = centre[1] + static_cast<double>(r) * s;
      // Bilinear from the 2 × 2 pixels around (px, py); on the last row or column the cell
      // before it (weight 1 on its far side).
      if (!(px >= 0 && py >= 0 && px <= static_cast<double>(nx - 1) &&
            py <= static_cast<double>(ny - 1))) {
        continue;
      }
      const auto ix = std::min(static_cast<uint64_t>(px), nx - 2);
      const auto iy = std::min(static_cast<uint64_t>(py), ny - 2);
      const uint64_t i = iy * nx + ix;
      if (!valid_[i] || !valid_[i + 1] || !valid_[i + nx] || !valid_[i + nx + 1]) continue;
      const size_t k = a * radii_ + r;
      base_[k] = static_cast<uint32_t>(i);
      fx_[k] = static_cast<float>(px - static_cast<double>(ix));
      fy_[k] = static_cast<float>(py - static_cast<double>(iy));
    }
  }
}

std::vector<float> RingEstimator::Profile(const float* slice) const {
  return Estimate(slice, half_, true);
}

std::vector<float> RingEstimator::DetectionProfile(const float* slice) const {
  return Estimate(slice, detection_half_, false);
}

std::vector<float> RingEstimator::Estimate(const float* slice, int half, bool edge_windows) const {
  const float nan = std::numeric_limits<float>::quiet_NaN();
  // Polar image P[a][r].
  std::vector<float> polar(angles_ * radii_, nan);
  for (size_t k = 0; k < polar.size(); ++k) {
    const uint32_t b = base_[k];
    if (b == kInvalid) continue;
    const float fx = fx_[k], fy = fy_[k];
    const float* p = slice + b;
    const float v00 = p[0], v01 = p[1], v10 = p[nx_], v11 = p[nx_ + 1];
    polar[k] = (1 - fy) * ((1 - fx) * v00 + fx * v01) + fy * ((1 - fx) * v10 + fx * v11);
  }
  // Difference to the radial median, D[a][r]; the radius runs through the centre into the
  // opposite direction (negative r), so small radii have a full window. The median slides
  // along each line in a sorted window (at most 2·half + 1 values).
  std::vector<float> diff(angles_ * radii_, nan);
  const size_t opposite = angles_ / 2;
  const auto h = static_cast<int64_t>(half);
  const auto sr = static_cast<int64_t>(radii_);
  std::vector<float> line(radii_ + static_cast<size_t>(h));  // radius q at line[q + h]
  std::vector<float> sorted, edge;
  sorted.reserve(2 * static_cast<size_t>(h) + 2);
  edge.reserve(2 * static_cast<size_t>(h) + 1);
  // Near the edge of the valid region (the field of view) a one-sided window is biased by any
  // radial trend, and the packing's own wall layer (grains cannot fill the last voxels before a
  // container wall) is such a trend: a ring-free phantom measured −0.2 × contrast there. So the
  // correction shrinks the window there to the largest complete window centred on the radius
  // (symmetric, so unbiased by a linear trend), down to kMinEdgeHalfWindow; the detection
  // counts complete windows only (as calibrated).
  int64_t missing = 0;  // invalid samples in the window
  auto insert = [&](float v) {
    if (std::isnan(v)) {
      ++missing;
    } else {
      sorted.insert(std::upper_bound(sorted.begin(), sorted.end(), v), v);
    }
  };
  auto erase = [&](float v) {
    if (std::isnan(v)) {
      --missing;
    } else {
      sorted.erase(std::lower_bound(sorted.begin(), sorted.end(), v));
    }
  };
  for (size_t a = 0; a < angles_; ++a) {
    const float* row = polar.data() + a * radii_;
    const float* back = polar.data() + ((a + opposite) % angles_) * radii_;
    for (int64_t q = -h; q < sr; ++q) line[static_cast<size_t>(q + h)] = q >= 0 ? row[q] : back[-q];
    auto at = [&](int64_t q) { return q < sr ? line[static_cast<size_t>(q + h)] : nan; };
    sorted.clear();
    missing = 0;
    const auto r0 = static_cast<int64_t>(kMinRadius);
    for (int64_t q = r0 - h; q <= r0 + h; ++q) insert(at(q));
    for (int64_t r = r0; r < sr; ++r) {
      if (r > r0) {
        erase(at(r - h - 1));
        insert(at(r + h));
      }
      const float centre = row[r];
      if (std::isnan(centre)) continue;
      if (missing > 0) {
        if (!edge_windows) continue;
        // Within half a window of the edge: the largest complete window centred on r.
        int64_t w = 0;
        while (w < h && !std::isnan(at(r - w - 1)) && !std::isnan(at(r + w + 1))) ++w;
        if (w < kMinEdgeHalfWindow) continue;
        edge.clear();
        for (int64_t q = r - w; q <= r + w; ++q) edge.push_back(at(q));
        diff[a * radii_ + static_cast<size_t>(r)] = centre - Median(edge);
        continue;
      }
      diff[a * radii_ + static_cast<size_t>(r)] = centre - sorted[sorted.size() / 2];
    }
  }
  // Angular median of D per radius.
  std::vector<float> profile(radii_, 0.0f);
  std::vector<float> column;
  column.reserve(angles_);
  for (size_t r = kMinRadius; r < radii_; ++r) {
    column.clear();
    for (size_t a = 0; a < angles_; ++a) {
      const float v = diff[a * radii_ + r];
      if (!std::isnan(v)) column.push_back(v);
    }
    if (column.size() >= kMinAngularSamples) profile[r] = Median(column);
  }
  return profile;
}

void RingEstimator::Subtract(float* slice, std::span<const float> profile) const {
  for (uint64_t y = 0; y < ny_; ++y) {
    const double dy = static_cast<double>(y) - centre_[1];
    for (uint64_t x = 0; x < nx_; ++x) {
      const uint64_t i = y * nx_ + x;
      if (!valid_[i]) continue;
      const double rho = std::hypot(static_cast<double>(x) - centre_[0], dy);
      const auto k = static_cast<size_t>(rho);
      if (k + 1 >= profile.size()) continue;
      const auto t = static_cast<float>(rho - static_cast<double>(k));
      slice[i] -= (1 - t) * profile[k] + t * profile[k + 1];
    }
  }
}

std::pair<double, uint64_t> RingEstimator::SumSquares(std::span<const float> profile) const {
  double sum = 0;
  uint64_t count = 0;
  for (uint64_t y = 0; y < ny_; ++y) {
    const double dy = static_cast<double>(y) - centre_[1];
    for (uint64_t x = 0; x < nx_; ++x) {
      if (!valid_[y * nx_ + x]) continue;
      const double rho = std::hypot(static_cast<double>(x) - centre_[0], dy);
      const auto k = static_cast<size_t>(rho);
      ++count;
      if (k + 1 >= profile.size()) continue;
      const double t = rho - static_cast<double>(k);
      const double p = (1 - t) * profile[k] + t * profile[k + 1];
      sum += p * p;
    }
  }
  return {sum, count};
}

void CorrectRings(std::span<float> volume, const Grid& grid, uint64_t z0, uint64_t z1,
                  const RingEstimator& estimator, Progress* progress) {
  const uint64_t plane = grid.nx() * grid.ny();
  if (progress) progress->Start("ring correction", z1 > z0 ? z1 - z0 : 0);
  const auto s0 = static_cast<int64_t>(z0), s1 = static_cast<int64_t>(z1);
  bool cancelled = false;
#pragma omp parallel for schedule(dynamic, 1)
  for (int64_t z = s0; z < s1; ++z) {
    float* slice = volume.data() + static_cast<uint64_t>(z) * plane;
    const std::vector<float> p = estimator.Profile(slice);
    estimator.Subtract(slice, p);
    if (progress) {
#pragma omp critical(ct2dem_rings_progress)
      if (!progress->Advance()) cancelled = true;
    }
  }
  if (progress) progress->End();
  if (cancelled) throw Cancelled("imaging: cancelled");
}

std::vector<uint64_t> RingSampleSlices(uint64_t nz) {
  const uint64_t k = std::min<uint64_t>(nz, 8);
  std::vector<uint64_t> out;
  for (uint64_t i = 0; i < k; ++i) out.push_back((2 * i + 1) * nz / (2 * k));
  return out;
}

RingMeasure MeasureRings(const std::vector<std::vector<float>>& slices,
                         const RingEstimator& estimator) {
  RingMeasure m;
  if (slices.empty()) return m;
  std::vector<std::vector<float>> profiles(slices.size());
  const auto n = static_cast<int64_t>(slices.size());
#pragma omp parallel for schedule(dynamic, 1)
  for (int64_t k = 0; k < n; ++k) profiles[k] = estimator.DetectionProfile(slices[k].data());
  double sum = 0;
  uint64_t count = 0;
  for (const std::vector<float>& p : profiles) {
    const auto [s, c] = estimator.SumSquares(p);
    sum += s;
    count += c;
  }
  if (count == 0) return m;
  m.rms = std::sqrt(sum / static_cast<double>(count));
  // Contrast: the two Otsu classes of the valid pixels of the same slices.
  float lo = std::numeric_limits<float>::infinity(), hi = -lo;
  std::vector<float> values;
  for (const std::vector<float>& s : slices) {
    for (size_t i = 0; i < s.size(); ++i) {
      if (!estimator.ValidPixel(i)) continue;
      values.push_back(s[i]);
      lo = std::min(lo, s[i]);
      hi = std::max(hi, s[i]);
    }
  }
  if (!(hi > lo)) return m;
  constexpr int kBins = 1024;
  const double width = (static_cast<double>(hi) - lo) / kBins;
  std::vector<uint64_t> hist(kBins, 0);
  for (float v : values) {
    ++hist[std::clamp<int64_t>(static_cast<int64_t>((v - lo) / width), 0, kBins - 1)];
  }
  const int t = OtsuBin(hist);
  if (t < 0) return m;
  const double thr = lo + (t + 1) * width;
  double s0 = 0, s1 = 0;
  uint64_t n0 = 0, n1 = 0;
  for (float v : values) {
    if (v < thr) {
      s0 += v;
      ++n0;
    } else {
      s1 += v;
      ++n1;
    }
  }
  if (n0 == 0 || n1 == 0) return m;
  m.contrast = s1 / static_cast<double>(n1) - s0 / static_cast<double>(n0);
  if (m.contrast > 0) m.strength = m.rms / m.contrast;
  return m;
}

}  // namespace ct2dem::imaging
