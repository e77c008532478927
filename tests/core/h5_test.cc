#include "core/h5.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <filesystem>
#include <iostream>
#include <limits>
#include <numeric>

#include "core/error.h"
#include "core/labels_schema.h"
#include "tests/support/test_support.h"

namespace ct2dem {
namespace {

using ::ct2dem::testing::ListFiles;
using ::ct2dem::testing::TempDir;

template <typename T>
class H5RoundTrip : public ::testing::Test {};

using ElementTypes = ::testing::Types<int8_t, uint8_t, int16_t, uint16_t, int32_t, uint32_t,
                                      int64_t, uint64_t, float, double>;
TYPED_TEST_SUITE(H5RoundTrip, ElementTypes);

TYPED_TEST(H5RoundTrip, EveryShapeAndAttributeSurvives) {
  using T = TypeParam;
  TempDir dir;
  const auto path = dir / "types.h5";
  // Shapes from scalar to 4-D, including an empty extent; values cover the type's extremes.
  const std::vector<h5::Dims> shapes = {{}, {1}, {7}, {3, 5}, {2, 3, 4}, {2, 1, 3, 2}, {0}, {0, 3}};
  {
    h5::File f = h5::File::Create(path);
    for (size_t s = 0; s < shapes.size(); ++s) {
      std::vector<T> data(h5::ElementCount(shapes[s]));
      for (size_t i = 0; i < data.size(); ++i) data[i] = static_cast<T>(i * 3 + s);
      if (!data.empty()) data[0] = std::numeric_limits<T>::max();
      if (data.size() > 1) data[1] = std::numeric_limits<T>::lowest();
      h5::DatasetOptions opt;
      if (s % 2 == 1) opt.deflate = 6;
      f.CreateDataset<T>("g/d" + std::to_string(s), shapes[s], opt).Write(std::span<const T>(data));
    }
    f.SetAttribute("scalar", std::numeric_limits<T>::max());
    f.SetAttribute("array", std::vector<T>{T(1), T(2), std::numeric_limits<T>::lowest()});
    f.Commit();
  }
  h5::File f = h5::File::Open(path);
  for (size_t s = 0; s < shapes.size(); ++s) {
    h5::Dims dims;
    std::vector<T> data = f.Read<T>("g/d" + std::to_string(s), &dims);
    EXPECT_EQ(dims, shapes[s]);
    ASSERT_EQ(data.size(), h5::ElementCount(shapes[s]));
    for (size_t i = 2; i < data.size(); ++i) EXPECT_EQ(data[i], static_cast<T>(i * 3 + s));
    if (!data.empty()) {
      EXPECT_EQ(data[0], std::numeric_limits<T>::max());
    }
    if (data.size() > 1) {
      EXPECT_EQ(data[1], std::numeric_limits<T>::lowest());
    }
    EXPECT_EQ(f.OpenDataset("g/d" + std::to_string(s)).type(), h5::TypeOf<T>());
  }
  EXPECT_EQ(f.Get<T>("scalar"), std::numeric_limits<T>::max());
  EXPECT_EQ(f.GetArray<T>("array"), (std::vector<T>{T(1), T(2), std::numeric_limits<T>::lowest()}));
}

TEST(H5, HyperslabsWriteAndReadBlocks) {
  TempDir dir;
  const auto path = dir / "slab.h5";
  {
    h5::File f = h5::File::Create(path);
    h5::DatasetOptions opt;
    opt.chunk = {4, 4, 4};
    opt.deflate = 4;
    h5::Dataset ds = f.CreateDataset<uint32_t>("vol", {6, 5, 7}, opt);
    // Write slice by slice, as imaging does.
    for (uint64_t z = 0; z < 6; ++z) {
      std::vector<uint32_t> slice(5 * 7);
      std::iota(slice.begin(), slice.end(), static_cast<uint32_t>(z * 35));
      ds.WriteSlab<uint32_t>({z, 0, 0}, {1, 5, 7}, slice);
    }
    f.Commit();
  }
  h5::File f = h5::File::Open(path);
  h5::Dataset ds = f.OpenDataset("vol");
  std::vector<uint32_t> block(2 * 3 * 4);
  ds.ReadSlab<uint32_t>({1, 2, 3}, {2, 3, 4}, std::span<uint32_t>(block));
  for (uint64_t z = 0; z < 2; ++z)
    for (uint64_t y = 0; y < 3; ++y)
      for (uint64_t x = 0; x < 4; ++x)
        EXPECT_EQ(block[(z * 3 + y) * 4 + x], ((z + 1) * 5 + (y + 2)) * 7 + (x + 3));
  // Type conversion on read: uint32 read as double.
  std::vector<double> as_double = ds.Read<double>();
  EXPECT_DOUBLE_EQ(as_double.back(), 6 * 5 * 7 - 1);
  // A slab outside the dataset is refused with the shapes in the message.
  try {
    ds.ReadSlab<uint32_t>({5, 0, 0}, {2, 1, 1}, std::span<uint32_t>(block.data(), 2));
    FAIL() << "expected an error";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("outside shape [6][5][7]"), std::string::npos) << e.what();
  }
}

TEST(H5, StringAttributesAndListing) {
  TempDir dir;
  const auto path = dir / "attr.h5";
  {
    h5::File f = h5::File::Create(path);
    f.SetAttribute("schema", "ct2dem/test");
    f.SetAttribute("empty", "");
    f.SetAttribute("unicode", "µCT — grain");
    f.SetAttribute("schema", "ct2dem/replaced");  // replacing an attribute works
    f.CreateGroup("b");
    f.CreateGroup("a/deep/er");
    f.Write<double>("c", std::vector<double>{1, 2});
    f.Commit();
  }
  h5::File f = h5::File::Open(path);
  EXPECT_EQ(f.GetString("schema"), "ct2dem/replaced");
  EXPECT_EQ(f.GetString("empty"), "");
  EXPECT_EQ(f.GetString("unicode"), "µCT — grain");
  EXPECT_EQ(f.List(), (std::vector<std::string>{"a", "b", "c"}));
  EXPECT_TRUE(f.Exists("a/deep/er"));
  EXPECT_FALSE(f.Exists("a/nope/er"));
  EXPECT_THROW(f.GetString("missing"), SchemaError);
  EXPECT_THROW(f.Get<double>("schema"), SchemaError);
}

TEST(H5, ErrorsNameFileAndObject) {
  TempDir dir;
  try {
    h5::File::Open(dir / "missing.h5");
    FAIL();
  } catch (const IoError& e) {
    EXPECT_NE(std::string(e.what()).find("missing.h5: no such file"), std::string::npos);
  }
  {
    std::FILE* f = std::fopen((dir / "text.h5").c_str(), "w");
    std::fputs("not hdf5", f);
    std::fclose(f);
  }
  EXPECT_THROW(h5::File::Open(dir / "text.h5"), IoError);
  {
    h5::File f = h5::File::Create(dir / "x.h5");
    f.Write<int32_t>("grains/id", std::vector<int32_t>{1, 2, 3});
    f.Commit();
  }
  h5::File f = h5::File::Open(dir / "x.h5");
  try {
    f.OpenDataset("grains/volume");
    FAIL();
  } catch (const SchemaError& e) {
    EXPECT_NE(std::string(e.what()).find("x.h5: dataset '/grains/volume' not found"),
              std::string::npos)
        << e.what();
  }
  try {
    f.ReadChecked<int32_t>("grains/id", {4});
    FAIL();
  } catch (const SchemaError& e) {
    EXPECT_NE(std::string(e.what()).find("expected [4]"), std::string::npos) << e.what();
  }
}

TEST(H5, ExceptionDuringWriteLeavesNoFile) {
  TempDir dir;
  const auto path = dir / "out.h5";
  try {
    h5::File f = h5::File::Create(path);
    f.Write<double>("data", std::vector<double>(1000, 1.0));
    throw std::runtime_error("simulated failure mid-write");
  } catch (const std::runtime_error&) {
  }
  EXPECT_FALSE(std::filesystem::exists(path));
  EXPECT_TRUE(ListFiles(dir.path()).empty()) << "temporary file left behind";
}

TEST(H5, CommitReplacesExistingFileAtomically) {
  TempDir dir;
  const auto path = dir / "out.h5";
  for (int version = 1; version <= 2; ++version) {
    h5::File f = h5::File::Create(path);
    f.SetAttribute("version", version);
    f.Commit();
  }
  EXPECT_EQ(h5::File::Open(path).Get<int>("version"), 2);
  EXPECT_EQ(ListFiles(dir.path()), std::vector<std::string>{"out.h5"});
}

TEST(H5, CreateInMissingDirectoryIsAnIoError) {
  TempDir dir;
  EXPECT_THROW(h5::File::Create(dir / "no" / "such" / "dir.h5"), IoError);
}

// A corrupt header can declare any extent: found by fuzz_results, 1.1e9 rows in a 13 kB file made
// a reader allocate 8.9 GB. These files declare huge extents with (almost) nothing stored, as
// such a header does; reading them must be refused before anything is allocated.
TEST(H5, HugeDeclaredExtentWithTinyStorageIsRefused) {
  TempDir dir;
  const auto path = dir / "huge.h5";
  {
    h5::File f = h5::File::Create(path);
    // 2^30 doubles (8 GiB) in deflated chunks, of which one is written.
    h5::DatasetOptions deflated;
    deflated.chunk = {4096};
    deflated.deflate = 4;
    f.CreateDataset<double>("series/time", {uint64_t{1} << 30}, deflated)
        .WriteSlab<double>({0}, {4096}, std::vector<double>(4096, 1.5));
    // The same without filters, and a contiguous 2 GiB dataset never written (no storage).
    h5::DatasetOptions plain;
    plain.chunk = {4096};
    f.CreateDataset<double>("series/force", {uint64_t{1} << 30}, plain)
        .WriteSlab<double>({0}, {4096}, std::vector<double>(4096, 2.5));
    f.CreateDataset<double>("series/gap", {uint64_t{1} << 28});
    // Small datasets never written still read (fill values): at most 16 MiB is never refused.
    f.CreateDataset<float>("small/unwritten", {1000, 1000});
    f.Commit();
  }
  ASSERT_LT(std::filesystem::file_size(path), 1u << 20);
  h5::File f = h5::File::Open(path);
  auto refused = [&](const std::string& name, const std::string& declared) {
    try {
      (void)f.Read<double>(name);
      ADD_FAILURE() << name << " was read";
    } catch (const SchemaError& e) {
      const std::string what = e.what();
      EXPECT_NE(what.find("huge.h5:/" + name), std::string::npos) << what;
      EXPECT_NE(what.find(declared + " bytes"), std::string::npos) << what;
      EXPECT_NE(what.find("but the file stores "), std::string::npos) << what;
      return what;
    }
    return std::string();
  };
  const std::string deflated = refused("series/time", "8589934592");
  EXPECT_NE(deflated.find("deflate packs at most"), std::string::npos) << deflated;
  refused("series/force", "8589934592");
  EXPECT_NE(refused("series/gap", "2147483648").find("stores 0 bytes"), std::string::npos);
  const std::vector<float> fill = f.Read<float>("small/unwritten");
  EXPECT_EQ(fill.size(), 1000000u);
  EXPECT_EQ(fill[123456], 0.0f);
  // Opened for writing, datasets may be filled after they are created: not checked.
  f.Close();
  h5::File w = h5::File::Open(path, true);
  EXPECT_EQ(w.OpenDataset("series/time").dims(), h5::Dims{uint64_t{1} << 30});
}

// The most compressible file our own writers make: an all-zero label volume (imaging's labels.h5
// of a scan with no grains; mostly-empty volumes come close), chunked 64³ + shuffle + deflate 4
// as CreateLabelVolume makes it, written by slabs that do not follow the chunks (as imaging does).
// It must read, and its compression ratio must stay below CheckStorage's bound (2064:1) with room
// to spare.
TEST(H5, ChunkedAllZeroLabelVolumeStillReads) {
  TempDir dir;
  const auto path = dir / "labels.h5";
  constexpr uint64_t kN = 256;
  {
    h5::File f = h5::File::Create(path);
    VolumeGeometry g;
    g.shape = {kN, kN, kN};
    g.voxel_size = {1e-5, 1e-5, 1e-5};
    h5::Dataset ds = CreateLabelVolume(f, g);
    const std::vector<uint32_t> slab(40 * kN * kN, 0);
    for (uint64_t z = 0; z < kN; z += 40) {
      const uint64_t dz = std::min<uint64_t>(40, kN - z);
      ds.WriteSlab<uint32_t>({z, 0, 0}, {dz, kN, kN},
                             std::span<const uint32_t>(slab.data(), dz * kN * kN));
    }
    f.Commit();
  }
  h5::File f = h5::File::Open(path);
  const h5::Dataset ds = f.OpenDataset("labels");
  const double ratio =
      static_cast<double>(kN * kN * kN * 4) / static_cast<double>(ds.StorageSize());
  RecordProperty("compression_ratio", std::to_string(ratio));
  std::cout << "all-zero 256^3 uint32 labels: " << ds.StorageSize() << " bytes stored, ratio "
            << ratio << ":1\n";
  EXPECT_LT(ratio, 1032.0);  // deflate's own limit; CheckStorage allows twice it
  const std::vector<uint32_t> labels = ds.Read<uint32_t>();
  ASSERT_EQ(labels.size(), kN * kN * kN);
  EXPECT_EQ(std::count(labels.begin(), labels.end(), 0u), static_cast<ptrdiff_t>(labels.size()));
  EXPECT_EQ(ReadVolumeGeometry(f).shape, (std::array<uint64_t, 3>{kN, kN, kN}));
}

// WriteRawChunk stores filtered bytes as given: chunks read raw from a dataset HDF5 filtered
// (shuffle + deflate), written raw into a twin, read back as the same values; a chunk written with
// its deflate marked as skipped (mask bit 1) reads back from its plain shuffled bytes; an edge
// chunk is the whole chunk shape; an offset off the chunk grid is an IoError naming the dataset.
TEST(H5, RawChunksWrittenBackReadAsTheSameValues) {
  TempDir dir;
  const auto path = dir / "raw.h5";
  const h5::Dims dims{10, 3};  // chunks {4, 3}: two whole and one edge chunk
  std::vector<int32_t> values(30);
  for (size_t i = 0; i < values.size(); ++i) values[i] = static_cast<int32_t>(i * i) - 100;
  h5::DatasetOptions opt;
  opt.chunk = {4, 3};
  opt.deflate = 4;
  {
    h5::File f = h5::File::Create(path);
    h5::Dataset a = f.Write<int32_t>("a", values, dims, opt);
    h5::Dataset b = f.CreateDataset<int32_t>("b", dims, opt);
    h5::Dataset c = f.CreateDataset<int32_t>("c", dims, opt);
    for (uint64_t z = 0; z < 10; z += 4) {
      std::vector<uint8_t> raw;
      uint32_t mask = 0;
      ASSERT_TRUE(a.ReadRawChunk({z, 0}, raw, mask));
      b.WriteRawChunk({z, 0}, raw, mask);
      // The same chunk shuffled by hand (byte plane j holds byte j of each element; elements
      // past the edge are zero) and stored with deflate (filter 1 of {shuffle, deflate}) skipped.
      std::vector<uint8_t> shuffled(4 * 3 * 4, 0);
      for (size_t e = 0; e < 12; ++e) {
        const size_t i = z * 3 + e;
        const int32_t v = i < values.size() ? values[i] : 0;
        for (size_t j = 0; j < 4; ++j) {
          shuffled[j * 12 + e] = static_cast<uint8_t>(static_cast<uint32_t>(v) >> (8 * j));
        }
      }
      c.WriteRawChunk({z, 0}, shuffled, 1u << 1);
    }
    EXPECT_THROW(
        {
          try {
            c.WriteRawChunk({1, 0}, std::vector<uint8_t>(48, 0), 0);
          } catch (const IoError& e) {
            EXPECT_NE(std::string(e.what()).find("raw.h5"), std::string::npos) << e.what();
            EXPECT_NE(std::string(e.what()).find("/c"), std::string::npos) << e.what();
            throw;
          }
        },
        IoError);
    f.Commit();
  }
  h5::File f = h5::File::Open(path);
  EXPECT_EQ(f.Read<int32_t>("b"), values);
  EXPECT_EQ(f.Read<int32_t>("c"), values);
  std::vector<uint8_t> raw_a, raw_b;
  uint32_t mask_a = 9, mask_b = 9;
  ASSERT_TRUE(f.OpenDataset("a").ReadRawChunk({8, 0}, raw_a, mask_a));
  ASSERT_TRUE(f.OpenDataset("b").ReadRawChunk({8, 0}, raw_b, mask_b));
  EXPECT_EQ(raw_a, raw_b);
  EXPECT_EQ(mask_a, mask_b);
  uint32_t mask_c = 0;
  ASSERT_TRUE(f.OpenDataset("c").ReadRawChunk({0, 0}, raw_b, mask_c));
  EXPECT_EQ(mask_c, 1u << 1);
}

// Every file opens with a 32 MiB chunk cache per dataset (HDF5's default, 1 MiB, keeps no chunk
// larger than that, and a reader taking one row at a time then inflates the whole chunk again
// for every row: shapes.h5's 1.8 MB /sh/coefficients chunks made ReadShapes 20x slower). A
// dataset of 2 MB chunks, read back row by row, gives the values written, in a file opened for
// reading and in one being written.
TEST(H5, ChunkCacheHoldsChunksLargerThanHdf5sDefault) {
  TempDir dir;
  const auto path = dir / "cache.h5";
  constexpr uint64_t kRows = 1000, kCols = 500;  // chunks of 500 x 500 doubles: 2 MB
  std::vector<double> values(kRows * kCols);
  for (size_t i = 0; i < values.size(); ++i) values[i] = 0.5 * static_cast<double>(i % 977);
  h5::DatasetOptions opt;
  opt.chunk = {500, kCols};
  opt.deflate = 4;
  {
    h5::File f = h5::File::Create(path);
    h5::Dataset ds = f.Write<double>("c", values, {kRows, kCols}, opt);
    EXPECT_GE(ds.ChunkCacheBytes(), size_t{32} << 20);
    f.Commit();
  }
  h5::File f = h5::File::Open(path);
  const h5::Dataset ds = f.OpenDataset("c");
  EXPECT_GE(ds.ChunkCacheBytes(), 2 * 500 * kCols * sizeof(double));
  std::vector<double> row(kCols);
  for (uint64_t r = 0; r < kRows; r += 37) {
    ds.ReadSlab<double>({r, 0}, {1, kCols}, std::span<double>(row));
    ASSERT_TRUE(std::equal(row.begin(), row.end(), values.begin() + r * kCols)) << "row " << r;
  }
}

}  // namespace
}  // namespace ct2dem
