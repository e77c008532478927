#pragma once
/// @file Steps of Segment() shared by the in-memory pipeline and the slab pipeline (slab.cc).

#include <chrono>
#include <cstdint>
#include <span>
#include <string>
#include <vector>

#include "core/progress.h"
#include "imaging/passes.h"
#include "imaging/reader.h"
#include "imaging/rings.h"
#include "imaging/segment.h"

namespace ct2dem::imaging::internal {

/// Appends the wall time of its scope to a list of pass times.
class PassTimer {
 public:
  PassTimer(std::vector<PassTime>& out, std::string name)
      : out_(out), name_(std::move(name)), start_(std::chrono::steady_clock::now()) {}
  ~PassTimer() {
    const double s =
        std::chrono::duration<double>(std::chrono::steady_clock::now() - start_).count();
    out_.push_back({name_, s});
  }
  PassTimer(const PassTimer&) = delete;
  PassTimer& operator=(const PassTimer&) = delete;

 private:
  std::vector<PassTime>& out_;
  std::string name_;
  std::chrono::steady_clock::time_point start_;
};

/// Calls f with the voxel data of `v` as a span of its own type.
template <typename F>
decltype(auto) Visit(const InputVolume& v, F&& f) {
  switch (v.dtype) {
    case Dtype::kUInt8:
      return f(std::span<const uint8_t>(v.u8));
    case Dtype::kUInt16:
      return f(std::span<const uint16_t>(v.u16));
    case Dtype::kFloat32:
      break;
  }
  return f(std::span<const float>(v.f32));
}

/// The denoise step of `o` on `input` (on `grid`) into float.
std::vector<float> Denoise(const InputVolume& input, const Grid& grid, const SegmentOptions& o,
                           Progress* progress);

/// Records the ring measurement `m` in `result` (ring_centre already set), logs it, warns when
/// rings are strong and --rings is off; returns whether to correct.
bool DecideRings(const RingMeasure& m, const SegmentOptions& o, SegmentResult& result);

/// Throws NumericalError ("not bimodal", exit 1) when Otsu's separability is below
/// kMinSeparability.
void CheckSeparability(double separability, float threshold);

/// Slices along z that the denoise step of `o` reads on each side of a voxel (0 for none).
uint64_t DenoiseReachZ(const SegmentOptions& o);

/// 2-D column mask [ny][nx] of the field of view (empty when there is none).
std::vector<uint8_t> ColumnMask(const Grid& grid, const FieldOfView& fov);

/// The field of view given by --fov (cx,cy,r in pixels of the original slices) shifted to the
/// crop at `offset` (x, y, z); none for "none" or "auto".
FieldOfView ParseFieldOfView(const std::string& fov, const std::array<uint64_t, 3>& offset);

/// The circle fit of DetectFieldOfView() from the per-column maximum `hi` and minimum `lo` over
/// z of an nx × ny stack.
FieldOfView FitFieldOfView(const std::vector<float>& hi, const std::vector<float>& lo, uint64_t nx,
                           uint64_t ny);

/// Fill holes, remove specks, distance map, watershed and merge on the phase volume `labels`
/// (0 / kSolid); adds the counts and pass times to `result`.
void SegmentSolid(std::vector<uint32_t>& labels, const Grid& grid, const SegmentOptions& o,
                  SegmentResult& result, Progress* progress);

}  // namespace ct2dem::imaging::internal
