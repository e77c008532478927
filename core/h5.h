#pragma once
/// @file HDF5 wrapper over the C API. core/h5.cc is the only file of the project that includes
/// hdf5.h. Every call is checked; errors name the file and the object. Files for writing are
/// created under a temporary name and renamed by Commit() (DESIGN.md).
///
/// Supported element types: int8..int64, uint8..uint64, float, double (bool is stored as uint8).
/// Reading converts from the stored type to the requested one (HDF5 conversion), so a uint16
/// dataset can be read as float.

#include <cstdint>
#include <filesystem>
#include <memory>
#include <span>
#include <string>
#include <string_view>
#include <type_traits>
#include <vector>

#include "core/atomic_file.h"

namespace ct2dem::h5 {

/// Dataset shape, slowest axis first (volumes: z, y, x).
using Dims = std::vector<uint64_t>;

/// Element types the wrapper stores.
enum class Type {
  kInt8,
  kUInt8,
  kInt16,
  kUInt16,
  kInt32,
  kUInt32,
  kInt64,
  kUInt64,
  kFloat,
  kDouble
};

/// Name of a type ("uint16").
std::string_view TypeName(Type type);

/// The Type of a C++ arithmetic type.
template <typename T>
constexpr Type TypeOf() {
  static_assert(std::is_arithmetic_v<T>, "h5: only arithmetic element types");
  if constexpr (std::is_floating_point_v<T>) {
    static_assert(sizeof(T) == 4 || sizeof(T) == 8, "h5: float or double only");
    return sizeof(T) == 4 ? Type::kFloat : Type::kDouble;
  } else if constexpr (std::is_same_v<T, bool>) {
    return Type::kUInt8;
  } else if constexpr (std::is_signed_v<T>) {
    return sizeof(T) == 1   ? Type::kInt8
           : sizeof(T) == 2 ? Type::kInt16
           : sizeof(T) == 4 ? Type::kInt32
                            : Type::kInt64;
  } else {
    return sizeof(T) == 1   ? Type::kUInt8
           : sizeof(T) == 2 ? Type::kUInt16
           : sizeof(T) == 4 ? Type::kUInt32
                            : Type::kUInt64;
  }
}

/// Number of elements of a shape (1 for a scalar shape {}).
uint64_t ElementCount(const Dims& dims);

/// Storage options of a new dataset.
struct DatasetOptions {
  Dims chunk;           ///< chunk shape; empty = contiguous (or automatic when deflate > 0)
  int deflate = 0;      ///< gzip level 0..9; needs chunking (chosen automatically if unset)
  bool shuffle = true;  ///< byte shuffle before deflate (better compression of numbers)
};

class Group;

namespace internal {
/// Shared state of an open file: the HDF5 id and the path used in messages.
struct FileState;
/// Owns one HDF5 identifier (group, dataset, ...); closes it on destruction.
class Id {
 public:
  Id() = default;
  Id(int64_t id, int kind) : id_(id), kind_(kind) {}
  ~Id();
  Id(const Id&) = delete;
  Id& operator=(const Id&) = delete;
  Id(Id&& o) noexcept : id_(o.id_), kind_(o.kind_) { o.id_ = -1; }
  Id& operator=(Id&& o) noexcept;
  int64_t get() const { return id_; }
  /// Gives up ownership without closing.
  int64_t release() {
    int64_t id = id_;
    id_ = -1;
    return id;
  }
  bool valid() const { return id_ >= 0; }
  void Close();

 private:
  int64_t id_ = -1;
  int kind_ = 0;
};
}  // namespace internal

/// An object that carries attributes: a group (or file root) or a dataset.
class Object {
 public:
  /// Full path of the file this object lives in (the final name, not the temporary one).
  const std::string& file_path() const;
  /// Path of the object inside the file ("/grains/id").
  const std::string& path() const { return path_; }
  /// "file.h5:/grains/id", for messages.
  std::string Where() const;

  bool HasAttribute(std::string_view name) const;
  /// Writes (or replaces) a string attribute.
  void SetAttribute(std::string_view name, std::string_view value);
  void SetAttribute(std::string_view name, const char* value) {
    SetAttribute(name, std::string_view(value));
  }
  void SetAttribute(std::string_view name, const std::string& value) {
    SetAttribute(name, std::string_view(value));
  }
  /// Writes (or replaces) a numeric scalar attribute.
  template <typename T>
  requires std::is_arithmetic_v<T>
  void SetAttribute(std::string_view name, T value) {
    SetAttributeRaw(name, TypeOf<T>(), &value, 1, true);
  }
  /// Writes (or replaces) a 1-D numeric array attribute.
  template <typename T>
  void SetAttribute(std::string_view name, std::span<const T> values) {
    SetAttributeRaw(name, TypeOf<T>(), values.data(), values.size(), false);
  }
  template <typename T>
  void SetAttribute(std::string_view name, const std::vector<T>& values) {
    SetAttribute(name, std::span<const T>(values));
  }
  /// Reads a string attribute (fixed or variable length). Throws SchemaError if missing or not
  /// a string.
  std::string GetString(std::string_view name) const;
  /// Reads a numeric scalar attribute converted to T. Throws SchemaError if missing.
  template <typename T>
  T Get(std::string_view name) const {
    T value{};
    GetAttributeRaw(name, TypeOf<T>(), &value, 1);
    return value;
  }
  /// Reads a numeric array attribute converted to T.
  template <typename T>
  std::vector<T> GetArray(std::string_view name) const {
    std::vector<T> values(AttributeSize(name));
    GetAttributeRaw(name, TypeOf<T>(), values.data(), values.size());
    return values;
  }
  /// Names of all attributes.
  std::vector<std::string> AttributeNames() const;

 protected:
  Object(std::shared_ptr<internal::FileState> file, internal::Id id, std::string path);
  int64_t id() const { return id_.get(); }
  void SetAttributeRaw(std::string_view name, Type type, const void* data, size_t count,
                       bool scalar);
  void GetAttributeRaw(std::string_view name, Type type, void* data, size_t count) const;
  size_t AttributeSize(std::string_view name) const;

  std::shared_ptr<internal::FileState> file_;
  internal::Id id_;
  std::string path_;
  friend class Group;
};

/// Storage of a dataset as seen by a reader that decodes chunks itself (ReadRawChunk).
struct ChunkLayout {
  Dims chunk;                ///< chunk shape; empty when the dataset is not chunked
  std::vector<int> filters;  ///< filter pipeline in write order, HDF5 filter ids (1 deflate,
                             ///< 2 shuffle, 3 fletcher32, …)
  bool native = false;       ///< stored elements are bit for bit the in-memory type of type()
};

/// An N-d dataset. Reads and writes whole or by hyperslab (offset + count per axis).
class Dataset : public Object {
 public:
  Dims dims() const;
  Type type() const;
  uint64_t size() const { return ElementCount(dims()); }
  /// Chunk shape, filter pipeline and byte order of the stored elements.
  ChunkLayout Layout() const;
  /// Throws SchemaError naming file, dataset, shape, declared bytes and stored bytes if the
  /// dataset declares more bytes than its storage can hold: more than the storage of a
  /// contiguous dataset or of unfiltered chunks, more than 2064× (twice deflate's limit) the
  /// storage of deflated chunks. Declared sizes up to 16 MiB always pass, and so do virtual
  /// datasets and filters of unknown ratio (szip, n-bit, scale-offset, plugins). A chunked
  /// dataset above 16 MiB whose chunks were mostly never written (fill values) is refused too:
  /// every writer of ct2dem writes all of its chunks. OpenDataset calls
  /// it for every dataset of a file opened read-only, before any reader allocates from dims().
  void CheckStorage() const;
  /// Bytes the file stores for the elements (after filters; 0 if never written).
  uint64_t StorageSize() const;
  /// Bytes of inflated chunks this open dataset keeps for reuse (its chunk cache; every
  /// ct2dem file opens with 32 MiB, HDF5's default being 1 MiB). A chunk larger than this is
  /// inflated again for every slab read from it.
  size_t ChunkCacheBytes() const;
  /// Reads the stored bytes of the chunk whose first element is at `offset` (a multiple of the
  /// chunk shape) into `raw`, still filtered (H5Dread_chunk), and its filter mask into
  /// `filter_mask` (bit i set = filter i of the pipeline was skipped for this chunk). Returns
  /// false, with `raw` empty, if the chunk was never written (its elements are the fill value;
  /// read them with ReadSlab). Throws IoError naming file, dataset and chunk.
  bool ReadRawChunk(const Dims& offset, std::vector<uint8_t>& raw, uint32_t& filter_mask) const;
  /// The mirror of ReadRawChunk (H5Dwrite_chunk): stores `raw`, the chunk at `offset` already
  /// filtered by the caller (so filters can run on several threads), with `filter_mask` (bit i
  /// set = filter i was not applied). A chunk at the dataset's edge is the whole chunk shape
  /// before filtering, as HDF5 stores it. Throws IoError naming file, dataset and chunk.
  void WriteRawChunk(const Dims& offset, std::span<const uint8_t> raw, uint32_t filter_mask);

  /// Writes `data` (row-major, ElementCount(count) elements) into the block at `offset`.
  template <typename T>
  void WriteSlab(const Dims& offset, const Dims& count, std::span<const T> data) {
    SlabRaw(true, offset, count, TypeOf<T>(), const_cast<T*>(data.data()), data.size());
  }
  template <typename T>
  void WriteSlab(const Dims& offset, const Dims& count, const std::vector<T>& data) {
    WriteSlab(offset, count, std::span<const T>(data));
  }
  /// Reads the block at `offset` of shape `count` into `out` (converted to T).
  template <typename T>
  void ReadSlab(const Dims& offset, const Dims& count, std::span<T> out) const {
    const_cast<Dataset*>(this)->SlabRaw(false, offset, count, TypeOf<T>(), out.data(), out.size());
  }
  /// Writes the whole dataset.
  template <typename T>
  void Write(std::span<const T> data) {
    WriteSlab(Dims(dims().size(), 0), dims(), data);
  }
  /// Reads the whole dataset.
  template <typename T>
  std::vector<T> Read() const {
    Dims d = dims();
    std::vector<T> out(ElementCount(d));
    ReadSlab(Dims(d.size(), 0), d, std::span<T>(out));
    return out;
  }

 private:
  using Object::Object;
  void SlabRaw(bool write, const Dims& offset, const Dims& count, Type type, void* data,
               size_t size);
  friend class Group;
};

/// A group (the file root is one). Paths may be nested ("grains/id").
class Group : public Object {
 public:
  /// True if a link of that (relative or absolute) path exists.
  bool Exists(std::string_view path) const;
  /// Creates a subgroup (intermediate groups are created too). Throws if it exists.
  Group CreateGroup(std::string_view path);
  /// Opens a subgroup; throws SchemaError naming file and path when missing.
  Group OpenGroup(std::string_view path) const;
  /// Opens or creates a subgroup.
  Group RequireGroup(std::string_view path);
  /// Names of the members of this group, sorted.
  std::vector<std::string> List() const;

  /// Creates a dataset of element type T and shape `dims` (intermediate groups are created).
  template <typename T>
  Dataset CreateDataset(std::string_view path, const Dims& dims,
                        const DatasetOptions& options = {}) {
    return CreateDatasetRaw(path, TypeOf<T>(), dims, options);
  }
  Dataset CreateDataset(std::string_view path, Type type, const Dims& dims,
                        const DatasetOptions& options = {}) {
    return CreateDatasetRaw(path, type, dims, options);
  }
  /// Opens a dataset; throws SchemaError naming file and path when missing. In a file opened
  /// read-only, also when its header declares more than the file stores (Dataset::CheckStorage).
  Dataset OpenDataset(std::string_view path) const;

  /// Creates and writes a dataset in one call. `dims` defaults to {data.size()}.
  template <typename T>
  Dataset Write(std::string_view path, std::span<const T> data, Dims dims = {},
                const DatasetOptions& options = {}) {
    if (dims.empty()) dims = {data.size()};
    Dataset ds = CreateDataset<T>(path, dims, options);
    ds.Write(data);
    return ds;
  }
  template <typename T>
  Dataset Write(std::string_view path, const std::vector<T>& data, Dims dims = {},
                const DatasetOptions& options = {}) {
    return Write(path, std::span<const T>(data), std::move(dims), options);
  }
  /// Reads a whole dataset converted to T; `dims` receives its shape if not null.
  template <typename T>
  std::vector<T> Read(std::string_view path, Dims* dims = nullptr) const {
    Dataset ds = OpenDataset(path);
    if (dims) *dims = ds.dims();
    return ds.Read<T>();
  }
  /// Reads a dataset and checks its shape: `expected` entries of 0 match any extent.
  /// Throws SchemaError naming file, dataset, expected and actual shape.
  template <typename T>
  std::vector<T> ReadChecked(std::string_view path, const Dims& expected) const {
    Dataset ds = OpenDataset(path);
    CheckShape(ds, expected);
    return ds.Read<T>();
  }
  /// Throws SchemaError if `ds` does not have shape `expected` (0 = any extent).
  static void CheckShape(const Dataset& ds, const Dims& expected);

 protected:
  using Object::Object;
  Dataset CreateDatasetRaw(std::string_view path, Type type, const Dims& dims,
                           const DatasetOptions& options);
  friend class File;
};

/// An open HDF5 file.
class File : public Group {
 public:
  /// Opens an existing file read-only (or read-write). Throws IoError naming the path when it
  /// is missing or not HDF5. Read-only, every dataset opened is checked by CheckStorage.
  static File Open(const std::filesystem::path& path, bool writable = false);
  /// Creates a new file at a temporary name next to `path`; Commit() makes it `path`.
  /// Destroying an uncommitted File removes the temporary file.
  static File Create(const std::filesystem::path& path);

  File(File&&) noexcept;
  File& operator=(File&&) noexcept;
  ~File();

  /// Flushes, closes and renames the file to its final name (only for Create).
  void Commit();
  /// Closes the file (for Open); further use throws.
  void Close();

 private:
  File(std::shared_ptr<internal::FileState> file, internal::Id id);
  std::unique_ptr<AtomicFile> atomic_;
};

}  // namespace ct2dem::h5
