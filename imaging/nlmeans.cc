// Non-local means per slice through OpenCV's photo module.
#include <fmt/format.h>

#include <algorithm>
#include <cmath>
#include <opencv2/core.hpp>
#include <opencv2/photo.hpp>

#include "core/error.h"
#include "imaging/passes.h"

namespace ct2dem::imaging {

template <typename T>
double EstimateNoiseSigma(std::span<const T> in, const Grid& g) {
  const uint64_t nx = g.nx(), rows = g.ny() * g.nz();
  if (nx < 2 || rows == 0) return 0;
  // At most ~4 million differences, from evenly spaced rows (deterministic).
  const uint64_t step = std::max<uint64_t>(1, rows * (nx - 1) / (uint64_t{1} << 22));
  std::vector<float> d;
  d.reserve(rows * (nx - 1) / step + 1);
  for (uint64_t r = 0; r < rows; r += step) {
    const T* row = in.data() + r * nx;
    for (uint64_t x = 0; x + 1 < nx; ++x) {
      d.push_back(std::abs(static_cast<float>(row[x + 1]) - static_cast<float>(row[x])));
    }
  }
  if (d.empty()) return 0;
  std::nth_element(d.begin(), d.begin() + d.size() / 2, d.end());
  return 1.4826 * d[d.size() / 2] / std::sqrt(2.0);
}

template <typename T>
std::vector<float> NonLocalMeans(std::span<const T> in, const Grid& g, double h,
                                 Progress* progress) {
  const int nx = static_cast<int>(g.nx()), ny = static_cast<int>(g.ny());
  const uint64_t plane = g.nx() * g.ny();
  std::vector<float> out(in.size());
  if (in.empty()) return out;
  if (!(h > 0)) h = EstimateNoiseSigma(in, g);
  // Float input: linear map of [lo, hi] onto the 16-bit range.
  double lo = 0, scale = 1;
  if constexpr (std::is_same_v<T, float>) {
    const auto [mn, mx] = std::minmax_element(in.begin(), in.end());
    lo = *mn;
    scale = *mx > *mn ? 65535.0 / (static_cast<double>(*mx) - *mn) : 1.0;
  }
  if (!(h > 0)) {
    // A noise-free (or constant-rows) volume: nothing to remove.
    std::transform(in.begin(), in.end(), out.begin(), [](T v) { return static_cast<float>(v); });
    return out;
  }
  const float h_cv = static_cast<float>(h * scale);
  if (progress) progress->Start("nlmeans", g.nz());
  for (uint64_t z = 0; z < g.nz(); ++z) {
    const T* src = in.data() + z * plane;
    float* dst = out.data() + z * plane;
    if constexpr (std::is_same_v<T, uint8_t>) {
      const cv::Mat a(ny, nx, CV_8U, const_cast<uint8_t*>(src));
      cv::Mat b;
      cv::fastNlMeansDenoising(a, b, h_cv, 7, 21);
      for (uint64_t i = 0; i < plane; ++i) dst[i] = b.data[i];
    } else {
      cv::Mat a(ny, nx, CV_16U);
      auto* a16 = reinterpret_cast<uint16_t*>(a.data);
      for (uint64_t i = 0; i < plane; ++i) {
        if constexpr (std::is_same_v<T, float>) {
          a16[i] = static_cast<uint16_t>(
              std::clamp(std::lround((static_cast<double>(src[i]) - lo) * scale), 0L, 65535L));
        } else {
          a16[i] = src[i];
        }
      }
      cv::Mat b;
      cv::fastNlMeansDenoising(a, b, std::vector<float>{h_cv}, 7, 21, cv::NORM_L1);
      const auto* b16 = reinterpret_cast<const uint16_t*>(b.data);
      for (uint64_t i = 0; i < plane; ++i) {
        dst[i] = static_cast<float>(lo + static_cast<double>(b16[i]) / scale);
      }
    }
    if (progress && !progress->Advance()) throw Cancelled("imaging: cancelled");
  }
  if (progress) progress->End();
  return out;
}

#define CT2DEM_INSTANTIATE(T)                                                           \
  template std::vector<float> NonLocalMeans<T>(std::span<const T>, const Grid&, double, \
                                               Progress*);                              \
  template double EstimateNoiseSigma<T>(std::span<const T>, const Grid&);
CT2DEM_INSTANTIATE(uint8_t)
CT2DEM_INSTANTIATE(uint16_t)
CT2DEM_INSTANTIATE(float)
#undef CT2DEM_INSTANTIATE

}  // namespace ct2dem::imaging
