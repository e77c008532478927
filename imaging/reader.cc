#include "imaging/reader.h"

#include <fmt/format.h>

#include <algorithm>
#include <bit>
#include <cctype>
#include <charconv>
#include <fstream>
#include <limits>
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "core/error.h"
#include "core/h5.h"
#include "core/log.h"

namespace ct2dem::imaging {
namespace fs = std::filesystem;
namespace {

std::string Lower(std::string s) {
  std::transform(s.begin(), s.end(), s.begin(),
                 [](unsigned char c) { return static_cast<char>(std::tolower(c)); });
  return s;
}

bool IsImageExtension(const fs::path& p) {
  const std::string e = Lower(p.extension().string());
  return e == ".tif" || e == ".tiff" || e == ".png";
}

std::vector<uint64_t> ParseList(std::string_view text, std::string_view option) {
  std::vector<uint64_t> out;
  size_t start = 0;
  while (start <= text.size()) {
    size_t end = text.find(',', start);
    if (end == std::string_view::npos) end = text.size();
    std::string_view item = text.substr(start, end - start);
    uint64_t v = 0;
    auto [ptr, ec] = std::from_chars(item.data(), item.data() + item.size(), v);
    if (item.empty() || ec != std::errc() || ptr != item.data() + item.size()) {
      throw InvalidArgument(
          fmt::format("imaging: {} '{}': '{}' is not a non-negative integer", option, text, item));
    }
    out.push_back(v);
    start = end + 1;
  }
  return out;
}

// The last run of digits of a file stem, or -1.
int64_t TrailingNumber(const std::string& stem, std::string* prefix) {
  size_t end = stem.size();
  while (end > 0 && !std::isdigit(static_cast<unsigned char>(stem[end - 1]))) --end;
  size_t begin = end;
  while (begin > 0 && std::isdigit(static_cast<unsigned char>(stem[begin - 1]))) --begin;
  if (begin == end || end - begin > 18) return -1;
  *prefix = stem.substr(0, begin) + "#" + stem.substr(end);
  return std::stoll(stem.substr(begin, end - begin));
}

// Crop bounds along one axis; throws when the ROI leaves the volume.
void CheckRoi(const Roi& roi, const std::array<uint64_t, 3>& shape_zyx) {
  if (!roi.active()) return;
  const std::array<uint64_t, 3> n{shape_zyx[2], shape_zyx[1], shape_zyx[0]};
  for (int a = 0; a < 3; ++a) {
    // Written so that offset + extent cannot wrap past 2^64 (found by fuzz_imaging_reader).
    if (roi.offset[a] > n[a] || roi.extent[a] > n[a] - roi.offset[a]) {
      throw InvalidArgument(fmt::format(
          "imaging: --roi {},{},{},{},{},{} lies outside the volume of {} x {} x {} voxels "
          "(x, y, z)",
          roi.offset[0], roi.offset[1], roi.offset[2], roi.extent[0], roi.extent[1], roi.extent[2],
          n[0], n[1], n[2]));
    }
  }
}

struct Box {
  std::array<uint64_t, 3> offset;  // x, y, z
  std::array<uint64_t, 3> extent;  // x, y, z
};

Box RoiBox(const Roi& roi, const std::array<uint64_t, 3>& shape_zyx) {
  CheckRoi(roi, shape_zyx);
  if (roi.active()) return {roi.offset, roi.extent};
  return {{0, 0, 0}, {shape_zyx[2], shape_zyx[1], shape_zyx[0]}};
}

void Allocate(InputVolume& v) {
  const uint64_t n = v.size();
  switch (v.dtype) {
    case Dtype::kUInt8:
      v.u8.resize(n);
      break;
    case Dtype::kUInt16:
      v.u16.resize(n);
      break;
    case Dtype::kFloat32:
      v.f32.resize(n);
      break;
  }
}

Dtype DtypeOfMat(const cv::Mat& m, const fs::path& file) {
  switch (m.depth()) {
    case CV_8U:
      return Dtype::kUInt8;
    case CV_16U:
      return Dtype::kUInt16;
    case CV_32F:
      return Dtype::kFloat32;
    default:
      throw InvalidArgument(fmt::format(
          "imaging: {}: unsupported pixel type (OpenCV depth {}); expected 8- or 16-bit unsigned "
          "or 32-bit float greyscale",
          file.string(), m.depth()));
  }
}

cv::Mat Greyscale(cv::Mat m, const fs::path& file) {
  if (m.channels() == 1) return m;
  if (m.channels() == 3 || m.channels() == 4) {
    LogWarning("{}: {} channels, converted to greyscale", file.string(), m.channels());
    cv::Mat grey;
    cv::cvtColor(m, grey, m.channels() == 3 ? cv::COLOR_BGR2GRAY : cv::COLOR_BGRA2GRAY);
    return grey;
  }
  throw InvalidArgument(fmt::format("imaging: {}: {} channels; expected a greyscale image",
                                    file.string(), m.channels()));
}

// Copies the ROI of one 2-D slice into slab z of the volume, checking size and type against
// the first slice.
void StoreSlice(InputVolume& v, const cv::Mat& m, const Box& box, uint64_t z_out,
                const fs::path& file) {
  const uint64_t nx = box.extent[0], ny = box.extent[1];
  for (uint64_t y = 0; y < ny; ++y) {
    const int row = static_cast<int>(box.offset[1] + y);
    const uint64_t base = (z_out * ny + y) * nx;
    switch (v.dtype) {
      case Dtype::kUInt8: {
        const uint8_t* src = m.ptr<uint8_t>(row) + box.offset[0];
        std::copy(src, src + nx, v.u8.begin() + base);
        break;
      }
      case Dtype::kUInt16: {
        const uint16_t* src = m.ptr<uint16_t>(row) + box.offset[0];
        std::copy(src, src + nx, v.u16.begin() + base);
        break;
      }
      case Dtype::kFloat32: {
        const float* src = m.ptr<float>(row) + box.offset[0];
        std::copy(src, src + nx, v.f32.begin() + base);
        break;
      }
    }
  }
  (void)file;
}

// True when `file` starts with the TIFF (II*\0 / MM\0*) or PNG signature. OpenCV would hand
// anything else to another decoder (Debian's GDCM aborts on some corrupt inputs: found by
// fuzz_imaging_reader), so only these two formats reach cv::imread.
bool HasImageMagic(const fs::path& file) {
  std::ifstream in(file, std::ios::binary);
  unsigned char b[8] = {0};
  in.read(reinterpret_cast<char*>(b), 8);
  if (in.gcount() < 4) return false;
  const bool tiff = (b[0] == 'I' && b[1] == 'I' && b[2] == 42 && b[3] == 0) ||
                    (b[0] == 'M' && b[1] == 'M' && b[2] == 0 && b[3] == 42);
  const bool png = in.gcount() == 8 && b[0] == 0x89 && b[1] == 'P' && b[2] == 'N' && b[3] == 'G' &&
                   b[4] == 0x0D && b[5] == 0x0A && b[6] == 0x1A && b[7] == 0x0A;
  return tiff || png;
}

// cv::imread restricted to TIFF/PNG, with OpenCV's exceptions (absurd sizes) turned into a
// message naming the slice; empty Mat when the file cannot be decoded.
cv::Mat ReadImage(const fs::path& file) {
  if (!HasImageMagic(file)) {
    throw InvalidArgument(
        fmt::format("imaging: slice {}: not a TIFF or PNG file (bad signature)", file.string()));
  }
  try {
    return cv::imread(file.string(), cv::IMREAD_UNCHANGED);
  } catch (const cv::Exception& e) {
    throw InvalidArgument(
        fmt::format("imaging: slice {}: cannot be read as an image ({})", file.string(), e.msg));
  }
}

InputVolume ReadSlices(const std::vector<fs::path>& files, const Roi& roi, const std::string& kind,
                       bool probe, Progress* progress) {
  InputVolume v;
  v.kind = kind;
  cv::Mat first = ReadImage(files.front());
  if (first.empty()) {
    throw InvalidArgument(
        fmt::format("imaging: slice {}: cannot be read as an image", files.front().string()));
  }
  first = Greyscale(first, files.front());
  const std::array<uint64_t, 3> full{files.size(), static_cast<uint64_t>(first.rows),
                                     static_cast<uint64_t>(first.cols)};
  const Box box = RoiBox(roi, full);
  v.dtype = DtypeOfMat(first, files.front());
  v.shape = {box.extent[2], box.extent[1], box.extent[0]};
  v.offset = box.offset;
  if (probe) {
    v.files.assign(files.begin() + static_cast<std::ptrdiff_t>(box.offset[2]),
                   files.begin() + static_cast<std::ptrdiff_t>(box.offset[2] + box.extent[2]));
    return v;
  }
  Allocate(v);
  if (progress) progress->Start("read slices", box.extent[2]);
  for (uint64_t z = 0; z < box.extent[2]; ++z) {
    const fs::path& file = files[box.offset[2] + z];
    cv::Mat m = (box.offset[2] + z == 0) ? first : ReadImage(file);
    if (m.empty()) {
      throw InvalidArgument(
          fmt::format("imaging: slice {}: cannot be read as an image", file.string()));
    }
    m = Greyscale(m, file);
    if (static_cast<uint64_t>(m.rows) != full[1] || static_cast<uint64_t>(m.cols) != full[2]) {
      throw InvalidArgument(fmt::format(
          "imaging: slice {} is {} x {} pixels but {} is {} x {}: all slices must have the same "
          "size",
          file.string(), m.cols, m.rows, files.front().string(), full[2], full[1]));
    }
    if (DtypeOfMat(m, file) != v.dtype) {
      throw InvalidArgument(fmt::format(
          "imaging: slice {} is {} but {} is {}: all slices must have the same bit depth",
          file.string(), DtypeName(DtypeOfMat(m, file)), files.front().string(),
          DtypeName(v.dtype)));
    }
    StoreSlice(v, m, box, z, file);
    v.files.push_back(file);
    if (progress && !progress->Advance()) throw Cancelled("imaging: cancelled");
  }
  if (progress) progress->End();
  return v;
}

InputVolume ReadSliceDirectory(const fs::path& dir, const Roi& roi, bool probe,
                               Progress* progress) {
  std::vector<fs::path> files;
  for (const auto& entry : fs::directory_iterator(dir)) {
    if (entry.is_regular_file() && IsImageExtension(entry.path())) files.push_back(entry.path());
  }
  if (files.empty()) {
    throw InvalidArgument(
        fmt::format("imaging: {}: no .tif, .tiff or .png slices in this directory", dir.string()));
  }
  std::sort(files.begin(), files.end(), [](const fs::path& a, const fs::path& b) {
    return NaturalLess(a.filename().string(), b.filename().string());
  });
  // A gap in the numbering of otherwise uniformly named slices is a missing slice.
  std::string prefix0, prefix;
  int64_t previous = TrailingNumber(files[0].stem().string(), &prefix0);
  bool numbered = previous >= 0;
  for (size_t i = 1; i < files.size() && numbered; ++i) {
    const int64_t k = TrailingNumber(files[i].stem().string(), &prefix);
    if (k < 0 || prefix != prefix0) {
      numbered = false;
      break;
    }
    if (k != previous + 1) {
      throw InvalidArgument(fmt::format(
          "imaging: {}: slice number {} is missing (between {} and {})", dir.string(), previous + 1,
          files[i - 1].filename().string(), files[i].filename().string()));
    }
    previous = k;
  }
  return ReadSlices(files, roi, "slices", probe, progress);
}

InputVolume ReadMultipage(const fs::path& file, const Roi& roi, bool probe, Progress* progress) {
  std::vector<cv::Mat> pages;
  bool ok = false;
  if (!HasImageMagic(file)) {
    throw InvalidArgument(
        fmt::format("imaging: {}: not a TIFF file (bad signature)", file.string()));
  }
  try {
    ok = cv::imreadmulti(file.string(), pages, cv::IMREAD_UNCHANGED);
  } catch (const cv::Exception& e) {
    ok = false;
  }
  if (!ok || pages.empty()) {
    throw InvalidArgument(fmt::format("imaging: {}: cannot be read as an image", file.string()));
  }
  InputVolume v;
  v.kind = pages.size() > 1 ? "multipage-tiff" : "image";
  for (cv::Mat& m : pages) m = Greyscale(m, file);
  const std::array<uint64_t, 3> full{pages.size(), static_cast<uint64_t>(pages[0].rows),
                                     static_cast<uint64_t>(pages[0].cols)};
  const Box box = RoiBox(roi, full);
  v.dtype = DtypeOfMat(pages[0], file);
  v.shape = {box.extent[2], box.extent[1], box.extent[0]};
  v.offset = box.offset;
  if (probe) {
    v.files = {file};
    return v;
  }
  Allocate(v);
  for (size_t k = 0; k < pages.size(); ++k) {
    if (pages[k].rows != pages[0].rows || pages[k].cols != pages[0].cols ||
        DtypeOfMat(pages[k], file) != v.dtype) {
      throw InvalidArgument(fmt::format(
          "imaging: {}: page {} differs in size or bit depth from page 0", file.string(), k));
    }
  }
  if (progress) progress->Start("read pages", box.extent[2]);
  for (uint64_t z = 0; z < box.extent[2]; ++z) {
    StoreSlice(v, pages[box.offset[2] + z], box, z, file);
    if (progress) progress->Advance();
  }
  if (progress) progress->End();
  v.files = {file};
  return v;
}

template <typename T>
void SwapBytes(std::vector<T>& data) {
  for (T& value : data) {
    if constexpr (sizeof(T) == 2) {
      uint16_t u = std::bit_cast<uint16_t>(value);
      value = std::bit_cast<T>(static_cast<uint16_t>((u >> 8) | (u << 8)));
    } else if constexpr (sizeof(T) == 4) {
      uint32_t u = std::bit_cast<uint32_t>(value);
      u = ((u & 0xFFu) << 24) | ((u & 0xFF00u) << 8) | ((u >> 8) & 0xFF00u) | (u >> 24);
      value = std::bit_cast<T>(u);
    }
  }
}

InputVolume ReadRaw(const ReadOptions& o, Progress* progress) {
  const fs::path file = o.input;
  InputVolume v;
  v.kind = "raw";
  v.dtype = ParseDtype(o.dtype);
  if (o.endian != "little" && o.endian != "big") {
    throw InvalidArgument(fmt::format("imaging: --endian '{}': expected little or big", o.endian));
  }
  const uint64_t elem = v.dtype == Dtype::kUInt8 ? 1 : v.dtype == Dtype::kUInt16 ? 2 : 4;
  uint64_t expected = elem;
  for (uint64_t d : o.shape) {
    if (d != 0 && expected > std::numeric_limits<uint64_t>::max() / d) {
      throw InvalidArgument(
          fmt::format("imaging: --shape {},{},{} of {}: the byte count overflows 64 bits",
                      o.shape[0], o.shape[1], o.shape[2], o.dtype));
    }
    expected *= d;
  }
  const uint64_t actual = fs::file_size(file);
  if (actual != expected) {
    throw InvalidArgument(
        fmt::format("imaging: {}: {} bytes, but --shape {},{},{} of {} needs {} bytes",
                    file.string(), actual, o.shape[0], o.shape[1], o.shape[2], o.dtype, expected));
  }
  const Box box = RoiBox(o.roi, o.shape);
  v.shape = {box.extent[2], box.extent[1], box.extent[0]};
  v.offset = box.offset;
  if (o.probe) {
    v.files = {file};
    return v;
  }
  Allocate(v);
  std::ifstream in(file, std::ios::binary);
  if (!in) throw IoError(fmt::format("imaging: {}: cannot open", file.string()));
  char* dst = v.dtype == Dtype::kUInt8    ? reinterpret_cast<char*>(v.u8.data())
              : v.dtype == Dtype::kUInt16 ? reinterpret_cast<char*>(v.u16.data())
                                          : reinterpret_cast<char*>(v.f32.data());
  const uint64_t row_bytes = box.extent[0] * elem;
  if (progress) progress->Start("read raw", box.extent[2]);
  for (uint64_t z = 0; z < box.extent[2]; ++z) {
    for (uint64_t y = 0; y < box.extent[1]; ++y) {
      const uint64_t src =
          (((box.offset[2] + z) * o.shape[1] + box.offset[1] + y) * o.shape[2] + box.offset[0]) *
          elem;
      in.seekg(static_cast<std::streamoff>(src));
      in.read(dst + (z * box.extent[1] + y) * row_bytes, static_cast<std::streamsize>(row_bytes));
      if (!in) throw IoError(fmt::format("imaging: {}: read failed", file.string()));
    }
    if (progress) progress->Advance();
  }
  if (progress) progress->End();
  const bool big_host = std::endian::native == std::endian::big;
  if ((o.endian == "big") != big_host) {
    if (v.dtype == Dtype::kUInt16) SwapBytes(v.u16);
    if (v.dtype == Dtype::kFloat32) SwapBytes(v.f32);
  }
  v.files = {file};
  return v;
}

InputVolume ReadHdf5(const fs::path& file, const std::string& dataset, const Roi& roi, bool probe) {
  h5::File f = h5::File::Open(file);
  h5::Dataset ds = f.OpenDataset(dataset);
  const h5::Dims d = ds.dims();
  if (d.size() != 3) {
    throw InvalidArgument(fmt::format("imaging: {}: expected a 3-D dataset [z][y][x], got rank {}",
                                      ds.Where(), d.size()));
  }
  InputVolume v;
  v.kind = "hdf5";
  switch (ds.type()) {
    case h5::Type::kUInt8:
      v.dtype = Dtype::kUInt8;
      break;
    case h5::Type::kUInt16:
      v.dtype = Dtype::kUInt16;
      break;
    case h5::Type::kFloat:
    case h5::Type::kDouble:
      v.dtype = Dtype::kFloat32;
      break;
    default:
      throw InvalidArgument(fmt::format(
          "imaging: {}: unsupported dtype {}; expected uint8, uint16, float32 or float64",
          ds.Where(), h5::TypeName(ds.type())));
  }
  const Box box = RoiBox(roi, {d[0], d[1], d[2]});
  v.shape = {box.extent[2], box.extent[1], box.extent[0]};
  v.offset = box.offset;
  if (probe) {
    v.files = {file};
    return v;
  }
  Allocate(v);
  const h5::Dims offset{box.offset[2], box.offset[1], box.offset[0]};
  const h5::Dims count{v.shape[0], v.shape[1], v.shape[2]};
  switch (v.dtype) {
    case Dtype::kUInt8:
      ds.ReadSlab(offset, count, std::span<uint8_t>(v.u8));
      break;
    case Dtype::kUInt16:
      ds.ReadSlab(offset, count, std::span<uint16_t>(v.u16));
      break;
    case Dtype::kFloat32:
      ds.ReadSlab(offset, count, std::span<float>(v.f32));
      break;
  }
  v.files = {file};
  return v;
}

}  // namespace

std::string_view DtypeName(Dtype dtype) {
  switch (dtype) {
    case Dtype::kUInt8:
      return "uint8";
    case Dtype::kUInt16:
      return "uint16";
    case Dtype::kFloat32:
      return "float32";
  }
  return "?";
}

Dtype ParseDtype(std::string_view text) {
  if (text == "uint8") return Dtype::kUInt8;
  if (text == "uint16") return Dtype::kUInt16;
  if (text == "float32") return Dtype::kFloat32;
  throw InvalidArgument(fmt::format(
      "imaging: --dtype '{}' is not supported; expected uint8, uint16 or float32", text));
}

Roi Roi::Parse(std::string_view text) {
  const std::vector<uint64_t> v = ParseList(text, "--roi");
  if (v.size() != 6) {
    throw InvalidArgument(
        fmt::format("imaging: --roi '{}': expected 6 values x,y,z,nx,ny,nz", text));
  }
  Roi roi;
  roi.offset = {v[0], v[1], v[2]};
  roi.extent = {v[3], v[4], v[5]};
  if (v[3] == 0 || v[4] == 0 || v[5] == 0) {
    throw InvalidArgument(fmt::format("imaging: --roi '{}': extents must be > 0", text));
  }
  return roi;
}

bool NaturalLess(std::string_view a, std::string_view b) {
  size_t i = 0, j = 0;
  while (i < a.size() && j < b.size()) {
    const bool da = std::isdigit(static_cast<unsigned char>(a[i]));
    const bool db = std::isdigit(static_cast<unsigned char>(b[j]));
    if (da && db) {
      size_t ie = i, je = j;
      while (ie < a.size() && std::isdigit(static_cast<unsigned char>(a[ie]))) ++ie;
      while (je < b.size() && std::isdigit(static_cast<unsigned char>(b[je]))) ++je;
      // Compare by value: strip leading zeros, then longer is larger, then lexicographic.
      size_t is = i, js = j;
      while (is + 1 < ie && a[is] == '0') ++is;
      while (js + 1 < je && b[js] == '0') ++js;
      if (ie - is != je - js) return ie - is < je - js;
      const int c = a.substr(is, ie - is).compare(b.substr(js, je - js));
      if (c != 0) return c < 0;
      if (ie - i != je - j) return ie - i < je - j;  // fewer leading zeros first
      i = ie;
      j = je;
    } else {
      if (a[i] != b[j]) return a[i] < b[j];
      ++i;
      ++j;
    }
  }
  return a.size() - i < b.size() - j;
}

InputVolume ReadVolume(const ReadOptions& o, Progress* progress) {
  const bool raw = o.shape[0] > 0 || o.shape[1] > 0 || o.shape[2] > 0;
  // file.h5:/dataset
  const size_t colon = o.input.rfind(":/");
  if (!raw && colon != std::string::npos && colon > 0) {
    const fs::path file = o.input.substr(0, colon);
    const std::string dataset = o.input.substr(colon + 1);
    if (!fs::is_regular_file(file)) {
      throw InvalidArgument(fmt::format("imaging: input {}: no such file", file.string()));
    }
    return ReadHdf5(file, dataset, o.roi, o.probe);
  }
  const fs::path path = o.input;
  if (!fs::exists(path)) {
    throw InvalidArgument(fmt::format("imaging: input {}: no such file or directory", o.input));
  }
  if (raw) {
    if (o.shape[0] == 0 || o.shape[1] == 0 || o.shape[2] == 0) {
      throw InvalidArgument(fmt::format("imaging: --shape {},{},{}: every extent must be > 0",
                                        o.shape[0], o.shape[1], o.shape[2]));
    }
    if (!fs::is_regular_file(path)) {
      throw InvalidArgument(fmt::format("imaging: raw input {} is not a file", o.input));
    }
    return ReadRaw(o, progress);
  }
  if (fs::is_directory(path)) return ReadSliceDirectory(path, o.roi, o.probe, progress);
  const std::string ext = Lower(path.extension().string());
  if (ext == ".h5" || ext == ".hdf5") {
    throw InvalidArgument(fmt::format(
        "imaging: input {}: name the dataset of an HDF5 file as {}:/path", o.input, o.input));
  }
  if (ext == ".raw" || ext == ".bin") {
    throw InvalidArgument(
        fmt::format("imaging: raw input {} needs --shape z,y,x and --dtype", o.input));
  }
  if (ext == ".tif" || ext == ".tiff") return ReadMultipage(path, o.roi, o.probe, progress);
  if (ext == ".png") return ReadSlices({path}, o.roi, "image", o.probe, progress);
  throw InvalidArgument(fmt::format(
      "imaging: input {}: unknown format (expected a slice directory, .tif/.tiff/.png, .h5:/path, "
      "or raw with --shape)",
      o.input));
}

}  // namespace ct2dem::imaging
