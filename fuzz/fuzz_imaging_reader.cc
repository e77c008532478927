// Fuzz target: the µCT volume readers of imaging (imaging/reader.h): a single or multipage TIFF,
// a PNG, a directory of two slices, raw binary with --shape/--dtype/--endian, and an HDF5
// dataset, each optionally with a --roi crop. Every input must be read or rejected with a
// ct2dem::Error; anything else (crash, other exception, sanitizer report) is a finding.
//
// Input layout (little-endian), then the file's bytes:
//   [0] mode % 5: 0 .tif, 1 .png, 2 raw, 3 slice directory, 4 HDF5 "file.h5:/volume"
//   [1] raw dtype % 3 (uint8, uint16, float32); mode 3: slice extension (even .png, odd .tif)
//   [2] raw endian % 2 (little, big)
//   [3] bit 0: apply the ROI below
//   [4, 28) raw shape z, y, x as uint64; mode 3: shape z % (payload + 1) = split of the payload
//   [28, 76) ROI x, y, z, nx, ny, nz as uint64
// OpenCV caps a decoded image at OPENCV_IO_MAX_IMAGE_PIXELS (2^30 by default, ~1 GB); the
// fuzz runs set it to 2^22 so that a legitimately large header does not count as a leak.
#include <cstdint>
#include <cstdlib>
#include <cstring>
#include <string>

#include "core/error.h"
#include "fuzz/temp_input.h"
#include "imaging/reader.h"

namespace {
constexpr size_t kHeader = 76;

uint64_t U64(const uint8_t* p) {
  uint64_t v = 0;
  std::memcpy(&v, p, 8);
  return v;
}
}  // namespace

extern "C" int LLVMFuzzerInitialize(int*, char***) {
  setenv("OPENCV_IO_MAX_IMAGE_PIXELS", "4194304", 0);
  setenv("OPENCV_LOG_LEVEL", "SILENT", 0);
  return 0;
}

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  if (size < kHeader) return 0;
  const int mode = data[0] % 5;
  const uint8_t* payload = data + kHeader;
  const size_t n = size - kHeader;
  ct2dem::imaging::ReadOptions o;
  static const char* const kDtypes[] = {"uint8", "uint16", "float32"};
  if (data[3] & 1) {
    o.roi.offset = {U64(data + 28), U64(data + 36), U64(data + 44)};
    o.roi.extent = {U64(data + 52), U64(data + 60), U64(data + 68)};
    if (o.roi.extent[0] == 0 || o.roi.extent[1] == 0 || o.roi.extent[2] == 0) {
      return 0;  // Roi::Parse rejects zero extents; ReadVolume never sees them
    }
  }
  ct2dem::fuzz::TempInput tmp("imaging", "volume");
  try {
    switch (mode) {
      case 0:
        o.input = tmp.Write("volume.tif", payload, n).string();
        break;
      case 1:
        o.input = tmp.Write("volume.png", payload, n).string();
        break;
      case 2:
        o.input = tmp.Write("volume.raw", payload, n).string();
        o.shape = {U64(data + 4), U64(data + 12), U64(data + 20)};
        o.dtype = kDtypes[data[1] % 3];
        o.endian = data[2] % 2 ? "big" : "little";
        if (o.shape[0] == 0 && o.shape[1] == 0 && o.shape[2] == 0) o.shape = {1, 1, 1};
        break;
      case 3: {
        const size_t split = U64(data + 4) % (n + 1);
        const std::string ext = data[1] % 2 ? ".tif" : ".png";
        tmp.Write("slice_0" + ext, payload, split);
        tmp.Write("slice_1" + ext, payload + split, n - split);
        o.input = tmp.dir().string();
        break;
      }
      default:
        o.input = tmp.Write("volume.h5", payload, n).string() + ":/volume";
        break;
    }
    ct2dem::imaging::InputVolume v = ct2dem::imaging::ReadVolume(o);
    // The result must be self-consistent: exactly the announced number of voxels.
    const uint64_t held = v.u8.size() + v.u16.size() + v.f32.size();
    if (held != v.size()) std::abort();
  } catch (const ct2dem::Error&) {
  }
  return 0;
}
