// The only file of the project that includes hdf5.h (STYLE.md). Every HDF5 call goes through
// Check(), which turns a negative return into an IoError naming the file and the object, with the
// innermost message of HDF5's error stack.
#include "core/h5.h"

#include <fmt/format.h>
#include <hdf5.h>

#include <algorithm>
#include <cstring>
#include <mutex>

#include "core/error.h"

namespace ct2dem::h5 {

namespace internal {
struct FileState {
  Id id;
  std::string path;
  // Opened read-only by File::Open: OpenDataset checks each dataset's declared size against its
  // storage (CheckStorage). Files being written (Create, or Open writable) are not checked: their
  // datasets may be created before they are filled.
  bool check_storage = false;
};
}  // namespace internal

namespace {

enum Kind {
  kKindNone = 0,
  kKindGroup,
  kKindDataset,
  kKindAttribute,
  kKindSpace,
  kKindType,
  kKindPlist,
  kKindFile
};

void SilenceHdf5() {
  static std::once_flag once;
  std::call_once(once, [] { H5Eset_auto2(H5E_DEFAULT, nullptr, nullptr); });
}

herr_t CollectError(unsigned n, const H5E_error2_t* err, void* data) {
  auto* out = static_cast<std::string*>(data);
  if (n == 0 && err->desc) *out = err->desc;  // innermost: the most specific message
  return 0;
}

std::string Hdf5ErrorText() {
  std::string text;
  H5Ewalk2(H5E_DEFAULT, H5E_WALK_DOWNWARD, CollectError, &text);
  H5Eclear2(H5E_DEFAULT);
  return text.empty() ? "HDF5 error" : text;
}

template <typename R>
R Check(R result, std::string_view where, std::string_view what) {
  if (result < 0) {
    throw IoError(fmt::format("{}: {} failed: {}", where, what, Hdf5ErrorText()));
  }
  return result;
}

hid_t MemoryType(Type type) {
  switch (type) {
    case Type::kInt8:
      return H5T_NATIVE_INT8;
    case Type::kUInt8:
      return H5T_NATIVE_UINT8;
    case Type::kInt16:
      return H5T_NATIVE_INT16;
    case Type::kUInt16:
      return H5T_NATIVE_UINT16;
    case Type::kInt32:
      return H5T_NATIVE_INT32;
    case Type::kUInt32:
      return H5T_NATIVE_UINT32;
    case Type::kInt64:
      return H5T_NATIVE_INT64;
    case Type::kUInt64:
      return H5T_NATIVE_UINT64;
    case Type::kFloat:
      return H5T_NATIVE_FLOAT;
    case Type::kDouble:
      return H5T_NATIVE_DOUBLE;
  }
  return -1;
}

// Files store little-endian standard types so they read the same on any machine.
hid_t FileType(Type type) {
  switch (type) {
    case Type::kInt8:
      return H5T_STD_I8LE;
    case Type::kUInt8:
      return H5T_STD_U8LE;
    case Type::kInt16:
      return H5T_STD_I16LE;
    case Type::kUInt16:
      return H5T_STD_U16LE;
    case Type::kInt32:
      return H5T_STD_I32LE;
    case Type::kUInt32:
      return H5T_STD_U32LE;
    case Type::kInt64:
      return H5T_STD_I64LE;
    case Type::kUInt64:
      return H5T_STD_U64LE;
    case Type::kFloat:
      return H5T_IEEE_F32LE;
    case Type::kDouble:
      return H5T_IEEE_F64LE;
  }
  return -1;
}

std::string JoinPath(const std::string& base, std::string_view name) {
  if (!name.empty() && name.front() == '/') return std::string(name);
  if (base == "/") return "/" + std::string(name);
  return base + "/" + std::string(name);
}

std::string ShapeText(const Dims& dims) { return fmt::format("[{}]", fmt::join(dims, "][")); }

// a × b, saturating at UINT64_MAX (a corrupt header can declare extents whose product overflows).
uint64_t SaturatingMul(uint64_t a, uint64_t b) {
  uint64_t r = 0;
  return __builtin_mul_overflow(a, b, &r) ? UINT64_MAX : r;
}

// Reads that declare at most this many bytes are never refused by CheckStorage: allocating them
// is harmless whatever the file holds, and it keeps readable a small dataset that a writer
// created and left unwritten (its elements are the fill value, with no storage).
constexpr uint64_t kUncheckedBytes = uint64_t{16} << 20;
// Deflate cannot pack more than ~1032:1 (the longest match, 258 bytes, costs at least 2 bits:
// 1 for its length code and 1 for its distance code), whatever the encoder; CheckStorage allows
// twice that. Our own worst case, an all-zero 64³ uint32 chunk at level 4 with shuffle, packs
// 1,009:1 (H5.ChunkedAllZeroLabelVolumeStillReads measures it).
constexpr uint64_t kMaxDeflateRatio = 2 * 1032;

}  // namespace

namespace internal {

Id::~Id() { Close(); }

Id& Id::operator=(Id&& o) noexcept {
  if (this != &o) {
    Close();
    id_ = o.id_;
    kind_ = o.kind_;
    o.id_ = -1;
  }
  return *this;
}

void Id::Close() {
  if (id_ < 0) return;
  // Errors on close are ignored: an id may already be closed by a strong file close.
  switch (kind_) {
    case kKindGroup:
      H5Gclose(id_);
      break;
    case kKindDataset:
      H5Dclose(id_);
      break;
    case kKindAttribute:
      H5Aclose(id_);
      break;
    case kKindSpace:
      H5Sclose(id_);
      break;
    case kKindType:
      H5Tclose(id_);
      break;
    case kKindPlist:
      H5Pclose(id_);
      break;
    case kKindFile:
      H5Fclose(id_);
      break;
    default:
      break;
  }
  H5Eclear2(H5E_DEFAULT);
  id_ = -1;
}

}  // namespace internal

using internal::Id;

std::string_view TypeName(Type type) {
  switch (type) {
    case Type::kInt8:
      return "int8";
    case Type::kUInt8:
      return "uint8";
    case Type::kInt16:
      return "int16";
    case Type::kUInt16:
      return "uint16";
    case Type::kInt32:
      return "int32";
    case Type::kUInt32:
      return "uint32";
    case Type::kInt64:
      return "int64";
    case Type::kUInt64:
      return "uint64";
    case Type::kFloat:
      return "float";
    case Type::kDouble:
      return "double";
  }
  return "?";
}

uint64_t ElementCount(const Dims& dims) {
  uint64_t n = 1;
  for (uint64_t d : dims) n *= d;
  return n;
}

// ---------------------------------------------------------------------------------------------
// Object: attributes

Object::Object(std::shared_ptr<internal::FileState> file, Id id, std::string path)
    : file_(std::move(file)), id_(std::move(id)), path_(std::move(path)) {}

const std::string& Object::file_path() const { return file_->path; }

std::string Object::Where() const { return fmt::format("{}:{}", file_->path, path_); }

bool Object::HasAttribute(std::string_view name) const {
  std::string n(name);
  return Check(H5Aexists(id(), n.c_str()), Where(), fmt::format("checking attribute '{}'", n)) > 0;
}

void Object::SetAttribute(std::string_view name, std::string_view value) {
  std::string n(name);
  const std::string where = Where();
  if (HasAttribute(name)) Check(H5Adelete(id(), n.c_str()), where, "deleting attribute " + n);
  Id type(Check(H5Tcopy(H5T_C_S1), where, "H5Tcopy"), kKindType);
  Check(H5Tset_size(type.get(), std::max<size_t>(value.size(), 1)), where, "H5Tset_size");
  Check(H5Tset_strpad(type.get(), H5T_STR_NULLPAD), where, "H5Tset_strpad");
  Check(H5Tset_cset(type.get(), H5T_CSET_UTF8), where, "H5Tset_cset");
  Id space(Check(H5Screate(H5S_SCALAR), where, "H5Screate"), kKindSpace);
  Id attr(Check(H5Acreate2(id(), n.c_str(), type.get(), space.get(), H5P_DEFAULT, H5P_DEFAULT),
                where, "creating attribute " + n),
          kKindAttribute);
  std::string buffer(value);
  if (buffer.empty()) buffer.push_back('\0');
  Check(H5Awrite(attr.get(), type.get(), buffer.data()), where, "writing attribute " + n);
}

void Object::SetAttributeRaw(std::string_view name, Type type, const void* data, size_t count,
                             bool scalar) {
  std::string n(name);
  const std::string where = Where();
  if (HasAttribute(name)) Check(H5Adelete(id(), n.c_str()), where, "deleting attribute " + n);
  hsize_t dim = count;
  Id space(Check(scalar ? H5Screate(H5S_SCALAR) : H5Screate_simple(1, &dim, nullptr), where,
                 "H5Screate"),
           kKindSpace);
  Id attr(Check(H5Acreate2(id(), n.c_str(), FileType(type), space.get(), H5P_DEFAULT, H5P_DEFAULT),
                where, "creating attribute " + n),
          kKindAttribute);
  Check(H5Awrite(attr.get(), MemoryType(type), data), where, "writing attribute " + n);
}

size_t Object::AttributeSize(std::string_view name) const {
  std::string n(name);
  if (!HasAttribute(name)) {
    throw SchemaError(fmt::format("{}: attribute '{}' not found", Where(), n));
  }
  Id attr(Check(H5Aopen(id(), n.c_str(), H5P_DEFAULT), Where(), "opening attribute " + n),
          kKindAttribute);
  Id space(Check(H5Aget_space(attr.get()), Where(), "H5Aget_space"), kKindSpace);
  return static_cast<size_t>(
      Check(H5Sget_simple_extent_npoints(space.get()), Where(), "H5Sget_simple_extent_npoints"));
}

void Object::GetAttributeRaw(std::string_view name, Type type, void* data, size_t count) const {
  std::string n(name);
  const std::string where = Where();
  if (AttributeSize(name) != count) {
    throw SchemaError(fmt::format("{}: attribute '{}' has {} values, expected {}", where, n,
                                  AttributeSize(name), count));
  }
  Id attr(Check(H5Aopen(id(), n.c_str(), H5P_DEFAULT), where, "opening attribute " + n),
          kKindAttribute);
  Id file_type(Check(H5Aget_type(attr.get()), where, "H5Aget_type"), kKindType);
  H5T_class_t cls = H5Tget_class(file_type.get());
  if (cls != H5T_INTEGER && cls != H5T_FLOAT) {
    throw SchemaError(fmt::format("{}: attribute '{}' is not numeric", where, n));
  }
  Check(H5Aread(attr.get(), MemoryType(type), data), where, "reading attribute " + n);
}

std::string Object::GetString(std::string_view name) const {
  std::string n(name);
  const std::string where = Where();
  if (!HasAttribute(name)) {
    throw SchemaError(fmt::format("{}: attribute '{}' not found", where, n));
  }
  Id attr(Check(H5Aopen(id(), n.c_str(), H5P_DEFAULT), where, "opening attribute " + n),
          kKindAttribute);
  Id file_type(Check(H5Aget_type(attr.get()), where, "H5Aget_type"), kKindType);
  if (H5Tget_class(file_type.get()) != H5T_STRING) {
    throw SchemaError(fmt::format("{}: attribute '{}' is not a string", where, n));
  }
  Id space(Check(H5Aget_space(attr.get()), where, "H5Aget_space"), kKindSpace);
  if (H5Sget_simple_extent_npoints(space.get()) != 1) {
    throw SchemaError(fmt::format("{}: attribute '{}' is not a single string", where, n));
  }
  if (Check(H5Tis_variable_str(file_type.get()), where, "H5Tis_variable_str") > 0) {
    Id mem(Check(H5Tcopy(H5T_C_S1), where, "H5Tcopy"), kKindType);
    Check(H5Tset_size(mem.get(), H5T_VARIABLE), where, "H5Tset_size");
    Check(H5Tset_cset(mem.get(), H5Tget_cset(file_type.get())), where, "H5Tset_cset");
    char* text = nullptr;
    Check(H5Aread(attr.get(), mem.get(), &text), where, "reading attribute " + n);
    std::string out = text ? text : "";
    H5free_memory(text);
    return out;
  }
  size_t size = H5Tget_size(file_type.get());
  std::string buffer(size, '\0');
  Id mem(Check(H5Tcopy(H5T_C_S1), where, "H5Tcopy"), kKindType);
  Check(H5Tset_size(mem.get(), size), where, "H5Tset_size");
  Check(H5Tset_strpad(mem.get(), H5T_STR_NULLPAD), where, "H5Tset_strpad");
  Check(H5Tset_cset(mem.get(), H5Tget_cset(file_type.get())), where, "H5Tset_cset");
  Check(H5Aread(attr.get(), mem.get(), buffer.data()), where, "reading attribute " + n);
  buffer.resize(std::strlen(buffer.c_str()));
  return buffer;
}

std::vector<std::string> Object::AttributeNames() const {
  std::vector<std::string> names;
  H5O_info_t info;
  Check(H5Oget_info(id(), &info), Where(), "H5Oget_info");
  for (hsize_t i = 0; i < info.num_attrs; ++i) {
    ssize_t len =
        Check(H5Aget_name_by_idx(id(), ".", H5_INDEX_NAME, H5_ITER_INC, i, nullptr, 0, H5P_DEFAULT),
              Where(), "H5Aget_name_by_idx");
    std::string name(static_cast<size_t>(len) + 1, '\0');
    H5Aget_name_by_idx(id(), ".", H5_INDEX_NAME, H5_ITER_INC, i, name.data(), name.size(),
                       H5P_DEFAULT);
    name.resize(static_cast<size_t>(len));
    names.push_back(std::move(name));
  }
  return names;
}

// ---------------------------------------------------------------------------------------------
// Dataset

Dims Dataset::dims() const {
  Id space(Check(H5Dget_space(id()), Where(), "H5Dget_space"), kKindSpace);
  int rank = Check(H5Sget_simple_extent_ndims(space.get()), Where(), "H5Sget_simple_extent_ndims");
  std::vector<hsize_t> d(static_cast<size_t>(rank));
  if (rank > 0) H5Sget_simple_extent_dims(space.get(), d.data(), nullptr);
  return Dims(d.begin(), d.end());
}

Type Dataset::type() const {
  Id t(Check(H5Dget_type(id()), Where(), "H5Dget_type"), kKindType);
  H5T_class_t cls = H5Tget_class(t.get());
  size_t size = H5Tget_size(t.get());
  if (cls == H5T_FLOAT) return size == 4 ? Type::kFloat : Type::kDouble;
  if (cls == H5T_INTEGER) {
    bool is_signed = H5Tget_sign(t.get()) == H5T_SGN_2;
    switch (size) {
      case 1:
        return is_signed ? Type::kInt8 : Type::kUInt8;
      case 2:
        return is_signed ? Type::kInt16 : Type::kUInt16;
      case 4:
        return is_signed ? Type::kInt32 : Type::kUInt32;
      case 8:
        return is_signed ? Type::kInt64 : Type::kUInt64;
      default:
        break;
    }
  }
  throw SchemaError(fmt::format("{}: dataset has an unsupported element type", Where()));
}

namespace {
// The filter ids of a chunked dataset's creation property list, in pipeline order.
std::vector<int> FilterPipeline(hid_t dcpl, const std::string& where) {
  std::vector<int> ids;
  const int n = Check(H5Pget_nfilters(dcpl), where, "H5Pget_nfilters");
  for (int i = 0; i < n; ++i) {
    unsigned flags = 0;
    size_t nvalues = 0;
    unsigned config = 0;
    const H5Z_filter_t f = H5Pget_filter2(dcpl, static_cast<unsigned>(i), &flags, &nvalues, nullptr,
                                          0, nullptr, &config);
    ids.push_back(Check(static_cast<int>(f), where, "H5Pget_filter2"));
  }
  return ids;
}
}  // namespace

size_t Dataset::ChunkCacheBytes() const {
  Id dapl(Check(H5Dget_access_plist(id()), Where(), "H5Dget_access_plist"), kKindPlist);
  size_t slots = 0, bytes = 0;
  double w0 = 0;
  Check(H5Pget_chunk_cache(dapl.get(), &slots, &bytes, &w0), Where(), "H5Pget_chunk_cache");
  return bytes;
}

ChunkLayout Dataset::Layout() const {
  const std::string where = Where();
  ChunkLayout layout;
  Id dcpl(Check(H5Dget_create_plist(id()), where, "H5Dget_create_plist"), kKindPlist);
  if (H5Pget_layout(dcpl.get()) == H5D_CHUNKED) {
    const int rank = Check(H5Pget_chunk(dcpl.get(), 0, nullptr), where, "H5Pget_chunk");
    std::vector<hsize_t> c(static_cast<size_t>(rank));
    Check(H5Pget_chunk(dcpl.get(), rank, c.data()), where, "H5Pget_chunk");
    layout.chunk.assign(c.begin(), c.end());
    layout.filters = FilterPipeline(dcpl.get(), where);
  }
  const Type t = type();
  Id stored(Check(H5Dget_type(id()), where, "H5Dget_type"), kKindType);
  layout.native = Check(H5Tequal(stored.get(), MemoryType(t)), where, "H5Tequal") > 0;
  return layout;
}

uint64_t Dataset::StorageSize() const { return H5Dget_storage_size(id()); }

void Dataset::CheckStorage() const {
  const std::string where = Where();
  Id stored(Check(H5Dget_type(id()), where, "H5Dget_type"), kKindType);
  const size_t element_bytes = H5Tget_size(stored.get());
  const Dims d = dims();
  uint64_t declared = element_bytes;
  for (uint64_t n : d) declared = SaturatingMul(declared, n);
  if (declared <= kUncheckedBytes) return;

  // How many bytes of elements the stored bytes can hold: as many for a contiguous or compact
  // dataset (never written = no storage) or for chunks without filters (unwritten chunks hold
  // no storage, so a dataset whose declared extent is far beyond its chunks is refused), the
  // storage times the largest ratio of the filter pipeline otherwise.
  Id dcpl(Check(H5Dget_create_plist(id()), where, "H5Dget_create_plist"), kKindPlist);
  const H5D_layout_t layout = H5Pget_layout(dcpl.get());
  if (layout == H5D_VIRTUAL) return;  // stored in other files; nothing to compare here
  uint64_t ratio = 1;
  std::string filters;
  if (layout == H5D_CHUNKED) {
    for (const int f : FilterPipeline(dcpl.get(), where)) {
      if (f == H5Z_FILTER_DEFLATE) {
        ratio = SaturatingMul(ratio, kMaxDeflateRatio);
        filters = " (deflate packs at most ~1032:1; allowed 2064:1)";
      } else if (f != H5Z_FILTER_SHUFFLE && f != H5Z_FILTER_FLETCHER32) {
        // szip, nbit, scale-offset or a plugin: no bound on the ratio is known (scale-offset
        // stores a constant chunk in a few bytes), so the storage says nothing.
        return;
      }
    }
  }
  const uint64_t storage = StorageSize();
  if (declared <= SaturatingMul(storage, ratio)) return;
  throw SchemaError(fmt::format(
      "{}: dataset declares shape {} of {}-byte elements ({} bytes) but the file stores {} bytes "
      "for it{}: the header is corrupt (or the data were never written)",
      where, ShapeText(d), element_bytes, declared, storage, filters));
}

bool Dataset::ReadRawChunk(const Dims& offset, std::vector<uint8_t>& raw,
                           uint32_t& filter_mask) const {
  const std::string where = Where();
  std::vector<hsize_t> off(offset.begin(), offset.end());
  unsigned mask = 0;
  haddr_t addr = 0;
  hsize_t bytes = 0;
  Check(H5Dget_chunk_info_by_coord(id(), off.data(), &mask, &addr, &bytes), where,
        fmt::format("H5Dget_chunk_info_by_coord at {}", ShapeText(offset)));
  raw.resize(static_cast<size_t>(bytes));
  if (bytes == 0) return false;
  uint32_t filters = 0;
  Check(H5Dread_chunk(id(), H5P_DEFAULT, off.data(), &filters, raw.data()), where,
        fmt::format("H5Dread_chunk at {}", ShapeText(offset)));
  filter_mask = filters;
  return true;
}

void Dataset::WriteRawChunk(const Dims& offset, std::span<const uint8_t> raw,
                            uint32_t filter_mask) {
  std::vector<hsize_t> off(offset.begin(), offset.end());
  Check(H5Dwrite_chunk(id(), H5P_DEFAULT, filter_mask, off.data(), raw.size(), raw.data()), Where(),
        fmt::format("H5Dwrite_chunk at {}", ShapeText(offset)));
}

void Dataset::SlabRaw(bool write, const Dims& offset, const Dims& count, Type type, void* data,
                      size_t size) {
  const std::string where = Where();
  Dims d = dims();
  if (offset.size() != d.size() || count.size() != d.size()) {
    throw Error(
        fmt::format("{}: slab of rank {} on a dataset of rank {}", where, count.size(), d.size()));
  }
  for (size_t i = 0; i < d.size(); ++i) {
    if (offset[i] + count[i] > d[i]) {
      throw Error(fmt::format("{}: slab offset {} count {} outside shape {}", where,
                              ShapeText(offset), ShapeText(count), ShapeText(d)));
    }
  }
  if (ElementCount(count) != size) {
    throw Error(fmt::format("{}: slab of shape {} needs {} elements, buffer has {}", where,
                            ShapeText(count), ElementCount(count), size));
  }
  if (size == 0) return;
  Id file_space(Check(H5Dget_space(id()), where, "H5Dget_space"), kKindSpace);
  Id mem_space;
  if (d.empty()) {
    mem_space = Id(Check(H5Screate(H5S_SCALAR), where, "H5Screate"), kKindSpace);
  } else {
    std::vector<hsize_t> off(offset.begin(), offset.end());
    std::vector<hsize_t> cnt(count.begin(), count.end());
    Check(H5Sselect_hyperslab(file_space.get(), H5S_SELECT_SET, off.data(), nullptr, cnt.data(),
                              nullptr),
          where, "H5Sselect_hyperslab");
    mem_space = Id(Check(H5Screate_simple(static_cast<int>(cnt.size()), cnt.data(), nullptr), where,
                         "H5Screate_simple"),
                   kKindSpace);
  }
  if (write) {
    Check(H5Dwrite(id(), MemoryType(type), mem_space.get(), file_space.get(), H5P_DEFAULT, data),
          where, "writing");
  } else {
    Check(H5Dread(id(), MemoryType(type), mem_space.get(), file_space.get(), H5P_DEFAULT, data),
          where, "reading");
  }
}

// ---------------------------------------------------------------------------------------------
// Group

namespace {
herr_t CollectName(hid_t, const char* name, const H5L_info_t*, void* data) {
  static_cast<std::vector<std::string>*>(data)->emplace_back(name);
  return 0;
}
}  // namespace

bool Group::Exists(std::string_view path) const {
  std::string full = JoinPath(path_, path);
  // H5Lexists fails on a missing intermediate group, so walk the components.
  size_t pos = 1;
  while (pos <= full.size()) {
    size_t next = full.find('/', pos);
    if (next == std::string::npos) next = full.size();
    std::string prefix = full.substr(0, next);
    if (prefix.size() > 1) {
      htri_t e = H5Lexists(file_->id.get(), prefix.c_str(), H5P_DEFAULT);
      if (e <= 0) {
        H5Eclear2(H5E_DEFAULT);
        return false;
      }
    }
    pos = next + 1;
  }
  return true;
}

Group Group::CreateGroup(std::string_view path) {
  std::string full = JoinPath(path_, path);
  Id lcpl(Check(H5Pcreate(H5P_LINK_CREATE), Where(), "H5Pcreate"), kKindPlist);
  Check(H5Pset_create_intermediate_group(lcpl.get(), 1), Where(), "intermediate groups");
  Id g(Check(H5Gcreate2(file_->id.get(), full.c_str(), lcpl.get(), H5P_DEFAULT, H5P_DEFAULT),
             fmt::format("{}:{}", file_->path, full), "creating group"),
       kKindGroup);
  return Group(file_, std::move(g), full);
}

Group Group::OpenGroup(std::string_view path) const {
  std::string full = JoinPath(path_, path);
  if (!Exists(path)) {
    throw SchemaError(fmt::format("{}: group '{}' not found", file_->path, full));
  }
  Id g(Check(H5Gopen2(file_->id.get(), full.c_str(), H5P_DEFAULT),
             fmt::format("{}:{}", file_->path, full), "opening group"),
       kKindGroup);
  return Group(file_, std::move(g), full);
}

Group Group::RequireGroup(std::string_view path) {
  return Exists(path) ? OpenGroup(path) : CreateGroup(path);
}

std::vector<std::string> Group::List() const {
  std::vector<std::string> names;
  hsize_t idx = 0;
  Check(H5Literate(id(), H5_INDEX_NAME, H5_ITER_INC, &idx, CollectName, &names), Where(),
        "listing");
  std::sort(names.begin(), names.end());
  return names;
}

Dataset Group::CreateDatasetRaw(std::string_view path, Type type, const Dims& dims,
                                const DatasetOptions& options) {
  std::string full = JoinPath(path_, path);
  const std::string where = fmt::format("{}:{}", file_->path, full);
  Id space;
  if (dims.empty()) {
    space = Id(Check(H5Screate(H5S_SCALAR), where, "H5Screate"), kKindSpace);
  } else {
    std::vector<hsize_t> d(dims.begin(), dims.end());
    space = Id(Check(H5Screate_simple(static_cast<int>(d.size()), d.data(), nullptr), where,
                     "H5Screate_simple"),
               kKindSpace);
  }
  Id dcpl(Check(H5Pcreate(H5P_DATASET_CREATE), where, "H5Pcreate"), kKindPlist);
  const bool empty = ElementCount(dims) == 0 || dims.empty();
  if (!empty && (options.deflate > 0 || !options.chunk.empty())) {
    Dims chunk = options.chunk;
    if (chunk.empty()) {
      // Automatic chunks of at most 2^18 elements: halve the largest axis until small enough.
      chunk = dims;
      while (ElementCount(chunk) > (1u << 18)) {
        auto it = std::max_element(chunk.begin(), chunk.end());
        *it = (*it + 1) / 2;
      }
    }
    if (chunk.size() != dims.size()) {
      throw Error(
          fmt::format("{}: chunk rank {} differs from rank {}", where, chunk.size(), dims.size()));
    }
    std::vector<hsize_t> c(chunk.size());
    for (size_t i = 0; i < chunk.size(); ++i) c[i] = std::clamp<uint64_t>(chunk[i], 1, dims[i]);
    Check(H5Pset_chunk(dcpl.get(), static_cast<int>(c.size()), c.data()), where, "H5Pset_chunk");
    if (options.deflate > 0) {
      if (options.shuffle) Check(H5Pset_shuffle(dcpl.get()), where, "H5Pset_shuffle");
      Check(H5Pset_deflate(dcpl.get(), static_cast<unsigned>(std::min(options.deflate, 9))), where,
            "H5Pset_deflate");
    }
  }
  Id lcpl(Check(H5Pcreate(H5P_LINK_CREATE), where, "H5Pcreate"), kKindPlist);
  Check(H5Pset_create_intermediate_group(lcpl.get(), 1), where, "intermediate groups");
  Id ds(Check(H5Dcreate2(file_->id.get(), full.c_str(), FileType(type), space.get(), lcpl.get(),
                         dcpl.get(), H5P_DEFAULT),
              where, "creating dataset"),
        kKindDataset);
  return Dataset(file_, std::move(ds), full);
}

Dataset Group::OpenDataset(std::string_view path) const {
  std::string full = JoinPath(path_, path);
  if (!Exists(path)) {
    throw SchemaError(fmt::format("{}: dataset '{}' not found", file_->path, full));
  }
  Id ds(Check(H5Dopen2(file_->id.get(), full.c_str(), H5P_DEFAULT),
              fmt::format("{}:{}", file_->path, full), "opening dataset"),
        kKindDataset);
  Dataset dataset(file_, std::move(ds), full);
  // Every reader sizes its buffers from dims(): refuse here, before any allocation, a header
  // that declares more than the file can hold (fuzz_results: 1.1e9 rows in a 13 kB file).
  if (file_->check_storage) dataset.CheckStorage();
  return dataset;
}

void Group::CheckShape(const Dataset& ds, const Dims& expected) {
  Dims d = ds.dims();
  bool ok = d.size() == expected.size();
  for (size_t i = 0; ok && i < d.size(); ++i) ok = expected[i] == 0 || expected[i] == d[i];
  if (!ok) {
    std::vector<std::string> e;
    for (uint64_t x : expected) e.push_back(x ? std::to_string(x) : std::string("*"));
    throw SchemaError(fmt::format("{}: dataset has shape {}, expected [{}]", ds.Where(),
                                  ShapeText(d), fmt::join(e, "][")));
  }
}

// ---------------------------------------------------------------------------------------------
// File

File::File(std::shared_ptr<internal::FileState> file, Id id)
    : Group(std::move(file), std::move(id), "/") {}

File::File(File&&) noexcept = default;
File& File::operator=(File&&) noexcept = default;

File::~File() {
  if (atomic_) {
    // Not committed: close and remove the temporary file.
    id_.Close();
    if (file_) file_->id.Close();
    atomic_->Discard();
  }
}

namespace {
// Each open chunked dataset keeps its recently used chunks, inflated, in a cache of this many
// bytes (HDF5's default is 1 MiB). A chunk larger than the cache is not kept at all, so a
// reader that takes one row at a time inflates the whole chunk again for every row: ReadShapes
// on 1,019 grains took 27 s because /sh/coefficients' chunks are 1.8 MB. Only chunks actually
// read take memory; 32 MiB holds a few chunks of every dataset the stages write.
constexpr size_t kChunkCacheBytes = size_t{32} << 20;
constexpr size_t kChunkCacheSlots = 1021;  // prime, ~30x the chunks the cache can hold

void SetChunkCache(hid_t fapl, const std::string& where) {
  Check(H5Pset_cache(fapl, 0, kChunkCacheSlots, kChunkCacheBytes, 0.75), where, "H5Pset_cache");
}
}  // namespace

File File::Open(const std::filesystem::path& path, bool writable) {
  SilenceHdf5();
  std::error_code ec;
  if (!std::filesystem::exists(path, ec)) {
    throw IoError(fmt::format("{}: no such file", path.string()));
  }
  if (H5Fis_hdf5(path.c_str()) <= 0) {
    H5Eclear2(H5E_DEFAULT);
    throw IoError(fmt::format("{}: not an HDF5 file (or unreadable)", path.string()));
  }
  Id fapl(Check(H5Pcreate(H5P_FILE_ACCESS), path.string(), "H5Pcreate"), kKindPlist);
  SetChunkCache(fapl.get(), path.string());
  hid_t f = H5Fopen(path.c_str(), writable ? H5F_ACC_RDWR : H5F_ACC_RDONLY, fapl.get());
  if (f < 0) {
    throw IoError(fmt::format("{}: cannot open HDF5 file: {}", path.string(), Hdf5ErrorText()));
  }
  auto state = std::make_shared<internal::FileState>();
  state->id = Id(f, kKindFile);
  state->path = path.string();
  state->check_storage = !writable;
  Id root(Check(H5Gopen2(f, "/", H5P_DEFAULT), path.string(), "opening root group"), kKindGroup);
  return File(std::move(state), std::move(root));
}

File File::Create(const std::filesystem::path& path) {
  SilenceHdf5();
  auto atomic = std::make_unique<AtomicFile>(path);
  // Strong close: closing the file closes every object still open in it, so Commit() really
  // flushes and releases the file before the rename.
  Id fapl(Check(H5Pcreate(H5P_FILE_ACCESS), path.string(), "H5Pcreate"), kKindPlist);
  Check(H5Pset_fclose_degree(fapl.get(), H5F_CLOSE_STRONG), path.string(), "fclose degree");
  SetChunkCache(fapl.get(), path.string());
  hid_t f = H5Fcreate(atomic->temp_path().c_str(), H5F_ACC_TRUNC, H5P_DEFAULT, fapl.get());
  if (f < 0) {
    throw IoError(fmt::format("{}: cannot create HDF5 file: {}", path.string(), Hdf5ErrorText()));
  }
  auto state = std::make_shared<internal::FileState>();
  state->id = Id(f, kKindFile);
  state->path = path.string();
  Id root(Check(H5Gopen2(f, "/", H5P_DEFAULT), path.string(), "opening root group"), kKindGroup);
  File file(std::move(state), std::move(root));
  file.atomic_ = std::move(atomic);
  return file;
}

void File::Commit() {
  if (!atomic_)
    throw IoError(fmt::format("{}: Commit on a file not opened by Create", file_->path));
  Check(H5Fflush(file_->id.get(), H5F_SCOPE_GLOBAL), file_->path, "flushing");
  id_.Close();
  hid_t f = file_->id.release();
  if (f >= 0) Check(H5Fclose(f), file_->path, "closing");
  atomic_->Commit();
  atomic_.reset();
}

void File::Close() {
  id_.Close();
  if (file_) file_->id.Close();
}

}  // namespace ct2dem::h5
