#include "shape/chunk_reader.h"

#include <gtest/gtest.h>
#include <omp.h>
#include <zlib.h>

#include <cstring>
#include <random>

#include "core/error.h"
#include "core/labels_schema.h"
#include "tests/support/test_support.h"

namespace ct2dem::shape {
namespace {

using ::ct2dem::testing::TempDir;

// A volume whose lower half is smooth (deflates well) and whose upper half is random bits (does
// not deflate).
template <typename T>
std::vector<T> TestVolume(const std::array<uint64_t, 3>& d, uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::vector<T> v(d[0] * d[1] * d[2]);
  for (uint64_t z = 0; z < d[0]; ++z) {
    for (uint64_t y = 0; y < d[1]; ++y) {
      for (uint64_t x = 0; x < d[2]; ++x) {
        const uint64_t i = (z * d[1] + y) * d[2] + x;
        if (z < d[0] / 2) {
          v[i] = static_cast<T>((x / 7 + y / 5 + z / 3) % 11);
        } else {
          const uint32_t bits = static_cast<uint32_t>(rng());
          if constexpr (std::is_same_v<T, float>) {
            v[i] = static_cast<float>(bits) * 1e-6f;
          } else {
            v[i] = static_cast<T>(bits);
          }
        }
      }
    }
  }
  return v;
}

// Decodes every chunk meeting `box` on two threads' worth of scratch and compares the result,
// byte for byte, with H5Dread of the same box.
template <typename T>
void ExpectSameAsH5Dread(const h5::Dataset& ds, const VoxelBox& box) {
  ASSERT_TRUE(ChunkReader::Supports(ds, h5::TypeOf<T>()));
  const ChunkReader reader(ds, h5::TypeOf<T>());
  std::vector<T> got(box.Count());
  std::memset(got.data(), 0xab, got.size() * sizeof(T));  // no element left unwritten
  std::mutex io;
  ChunkScratch scratch[2];
  const auto chunks = reader.ChunksMeeting(box);
  ASSERT_FALSE(chunks.empty());
#pragma omp parallel for num_threads(2) schedule(dynamic, 1)
  for (size_t i = 0; i < chunks.size(); ++i) {
    reader.Decode(chunks[i], box, got.data(), scratch[omp_get_thread_num()], io);
  }
  std::vector<T> want(box.Count());
  ds.ReadSlab<T>({box.lo[0], box.lo[1], box.lo[2]}, {box.Extent(0), box.Extent(1), box.Extent(2)},
                 std::span<T>(want));
  EXPECT_EQ(std::memcmp(got.data(), want.data(), got.size() * sizeof(T)), 0)
      << ds.path() << " box z " << box.lo[0] << "-" << box.hi[0] << " y " << box.lo[1] << "-"
      << box.hi[1] << " x " << box.lo[2] << "-" << box.hi[2];
}

std::vector<VoxelBox> TestBoxes(const std::array<uint64_t, 3>& d, uint64_t seed) {
  std::vector<VoxelBox> boxes;
  boxes.push_back({{0, 0, 0}, {d[0] - 1, d[1] - 1, d[2] - 1}});  // everything, edge chunks too
  boxes.push_back({{d[0] - 1, d[1] - 1, d[2] - 1}, {d[0] - 1, d[1] - 1, d[2] - 1}});  // 1 voxel
  std::mt19937_64 rng(seed);
  for (int k = 0; k < 8; ++k) {
    VoxelBox b;
    for (size_t a = 0; a < 3; ++a) {
      std::uniform_int_distribution<uint64_t> u(0, d[a] - 1);
      uint64_t p = u(rng), q = u(rng);
      b.lo[a] = std::min(p, q);
      b.hi[a] = std::max(p, q);
    }
    boxes.push_back(b);
  }
  return boxes;
}

// Every layout the shape stage meets: labels as core writes them (64³, shuffle + deflate 4),
// grey as imaging writes it (min(64, extent), shuffle + deflate 1), deflate without shuffle,
// shuffle alone, no filters, odd chunk shapes that do not divide the volume.
TEST(ChunkReader, DecodesLikeH5Dread) {
  TempDir dir;
  const std::array<uint64_t, 3> d{70, 131, 97};
  const auto labels = TestVolume<uint32_t>(d, 1);
  const auto gray = TestVolume<float>(d, 2);
  {
    h5::File f = h5::File::Create(dir / "v.h5");
    VolumeGeometry geo;
    geo.shape = d;
    CreateLabelVolume(f, geo).Write<uint32_t>(labels);
    h5::DatasetOptions imaging;
    imaging.chunk = {64, 64, 64};
    imaging.deflate = 1;
    f.Write<float>("gray", gray, {d[0], d[1], d[2]}, imaging);
    h5::DatasetOptions no_shuffle{{17, 33, 20}, 6, false};
    f.Write<uint32_t>("deflate_only", labels, {d[0], d[1], d[2]}, no_shuffle);
    h5::DatasetOptions plain{{9, 64, 50}, 0, false};
    f.Write<float>("plain", gray, {d[0], d[1], d[2]}, plain);
    f.Commit();
  }
  h5::File f = h5::File::Open(dir / "v.h5");
  const h5::Dataset l = f.OpenDataset("labels"), g = f.OpenDataset("gray"),
                    dn = f.OpenDataset("deflate_only"), p = f.OpenDataset("plain");
  EXPECT_EQ(l.Layout().filters, (std::vector<int>{2, 1}));
  EXPECT_EQ(dn.Layout().filters, (std::vector<int>{1}));
  EXPECT_TRUE(p.Layout().filters.empty());
  // The raw bytes: a smooth chunk deflates, a random one does not (HDF5 1.10 stores it deflated
  // all the same, a little larger; the filter-skipped mask bits Decode honours are not
  // produced here).
  std::vector<uint8_t> raw;
  uint32_t mask = 1;
  ASSERT_TRUE(dn.ReadRawChunk({0, 0, 0}, raw, mask));
  EXPECT_EQ(mask, 0u);
  EXPECT_LT(raw.size(), 17u * 33 * 20 * 4 / 4);
  ASSERT_TRUE(dn.ReadRawChunk({51, 33, 20}, raw, mask));
  EXPECT_GT(raw.size(), 17u * 33 * 20 * 4 * 9 / 10);
  for (const VoxelBox& b : TestBoxes(d, 3)) {
    ExpectSameAsH5Dread<uint32_t>(l, b);
    ExpectSameAsH5Dread<float>(g, b);
    ExpectSameAsH5Dread<uint32_t>(dn, b);
    ExpectSameAsH5Dread<float>(p, b);
  }
}

// Chunks never written hold the fill value; Decode reads them through H5Dread.
TEST(ChunkReader, UnwrittenChunksReadAsFillValue) {
  TempDir dir;
  const std::array<uint64_t, 3> d{80, 40, 30};
  const auto labels = TestVolume<uint32_t>(d, 4);
  {
    h5::File f = h5::File::Create(dir / "v.h5");
    VolumeGeometry geo;
    geo.shape = d;
    h5::Dataset ds = CreateLabelVolume(f, geo);
    // Only z 0-63 (the first row of chunks) is written.
    ds.WriteSlab<uint32_t>({0, 0, 0}, {64, d[1], d[2]},
                           std::span<const uint32_t>(labels.data(), 64 * d[1] * d[2]));
    f.Commit();
  }
  h5::File f = h5::File::Open(dir / "v.h5");
  const h5::Dataset l = f.OpenDataset("labels");
  ExpectSameAsH5Dread<uint32_t>(l, {{0, 0, 0}, {d[0] - 1, d[1] - 1, d[2] - 1}});
  ExpectSameAsH5Dread<uint32_t>(l, {{60, 5, 3}, {79, 20, 29}});
}

// With saturate16 every element comes out as uint16 min(v, 65535) — shuffled + deflated (the
// SSE2 path and its tail), deflated only, unfiltered, and never-written chunks — for values at
// the limit (65534, 65535, 65536), far above it and random (the random upper half of the
// volume), in boxes that cut chunks at odd places.
TEST(ChunkReader, Saturate16GivesTheValuesClampedTo65535) {
  TempDir dir;
  const std::array<uint64_t, 3> d{70, 131, 97};
  auto labels = TestVolume<uint32_t>(d, 5);
  const uint32_t special[] = {0, 1, 255, 256, 65534, 65535, 65536, 65537, 0x00ff0000u, 0xffffffffu};
  for (size_t i = 0; i < labels.size(); i += 3) labels[i] = special[(i / 3) % std::size(special)];
  {
    h5::File f = h5::File::Create(dir / "v.h5");
    VolumeGeometry geo;
    geo.shape = d;
    CreateLabelVolume(f, geo).Write<uint32_t>(labels);
    f.Write<uint32_t>("deflate_only", labels, {d[0], d[1], d[2]}, {{17, 33, 20}, 6, false});
    f.Write<uint32_t>("plain", labels, {d[0], d[1], d[2]}, {{9, 64, 50}, 0, false});
    // Only the first 64 planes written: the rest is the fill value.
    h5::Dataset part = f.CreateDataset<uint32_t>("part", {d[0], d[1], d[2]}, {{64, 64, 64}, 4});
    part.WriteSlab<uint32_t>({0, 0, 0}, {64, d[1], d[2]},
                             std::span<const uint32_t>(labels.data(), 64 * d[1] * d[2]));
    f.Commit();
  }
  h5::File f = h5::File::Open(dir / "v.h5");
  for (const char* name : {"labels", "deflate_only", "plain", "part"}) {
    const h5::Dataset ds = f.OpenDataset(name);
    ASSERT_TRUE(ChunkReader::Supports(ds, h5::Type::kUInt32)) << name;
    const ChunkReader reader(ds, h5::Type::kUInt32, true);
    for (const VoxelBox& box : TestBoxes(d, 6)) {
      std::vector<uint16_t> got(box.Count(), 0xabab);
      std::mutex io;
      ChunkScratch scratch;
      for (const auto& c : reader.ChunksMeeting(box))
        reader.Decode(c, box, got.data(), scratch, io);
      std::vector<uint32_t> want(box.Count());
      ds.ReadSlab<uint32_t>({box.lo[0], box.lo[1], box.lo[2]},
                            {box.Extent(0), box.Extent(1), box.Extent(2)},
                            std::span<uint32_t>(want));
      size_t bad = 0;
      for (size_t i = 0; i < want.size(); ++i) {
        bad += got[i] != std::min<uint32_t>(want[i], 65535) ? 1 : 0;
      }
      EXPECT_EQ(bad, 0u) << name << " box z " << box.lo[0] << "-" << box.hi[0] << " y " << box.lo[1]
                         << "-" << box.hi[1] << " x " << box.lo[2] << "-" << box.hi[2];
    }
  }
  EXPECT_THROW(ChunkReader(f.OpenDataset("labels"), h5::Type::kFloat, true), Error);
}

// What the class leaves to H5Dread: contiguous storage, a type that needs conversion, other
// filters.
TEST(ChunkReader, RefusesLayoutsItDoesNotDecode) {
  TempDir dir;
  const std::array<uint64_t, 3> d{8, 8, 8};
  const std::vector<uint32_t> v(512, 7);
  {
    h5::File f = h5::File::Create(dir / "v.h5");
    f.Write<uint32_t>("contiguous", v, {8, 8, 8});
    h5::DatasetOptions chunked{{4, 4, 4}, 1, true};
    f.Write<uint32_t>("chunked", v, {8, 8, 8}, chunked);
    f.Write<uint16_t>("u16", std::vector<uint16_t>(512, 7), {8, 8, 8}, chunked);
    f.Commit();
  }
  h5::File f = h5::File::Open(dir / "v.h5");
  EXPECT_FALSE(ChunkReader::Supports(f.OpenDataset("contiguous"), h5::Type::kUInt32));
  EXPECT_TRUE(ChunkReader::Supports(f.OpenDataset("chunked"), h5::Type::kUInt32));
  EXPECT_FALSE(ChunkReader::Supports(f.OpenDataset("chunked"), h5::Type::kFloat));
  EXPECT_FALSE(ChunkReader::Supports(f.OpenDataset("u16"), h5::Type::kUInt32));
  (void)d;
}

// The vectorised Adler-32 against zlib's, at lengths around its 16-byte pieces and 5,536-byte
// blocks, unaligned, and on all-0xff data (the largest sums, where a lane would overflow first).
TEST(ChunkReader, Adler32IsZlibs) {
  std::mt19937_64 rng(5);
  std::vector<uint8_t> buf(300000);
  for (uint8_t& b : buf) b = static_cast<uint8_t>(rng());
  for (size_t n : {0, 1, 15, 16, 17, 31, 33, 5535, 5536, 5537, 5552, 11072, 11090, 100003}) {
    for (size_t offset : {0, 1, 7}) {
      const uint8_t* p = buf.data() + offset;
      EXPECT_EQ(Adler32(p, n), adler32(1, p, static_cast<uInt>(n))) << n << " at +" << offset;
    }
  }
  const std::vector<uint8_t> ones(262144, 0xff);
  EXPECT_EQ(Adler32(ones.data(), ones.size()),
            adler32(1, ones.data(), static_cast<uInt>(ones.size())));
}

// A chunk whose stored checksum or data are damaged is refused with the dataset and chunk
// named, as uncompress refused it.
TEST(ChunkReader, DamagedChunkIsAnIoError) {
  TempDir dir;
  std::vector<uint32_t> v(8 * 8 * 8);
  for (size_t i = 0; i < v.size(); ++i) v[i] = static_cast<uint32_t>(i % 13);
  {
    h5::File f = h5::File::Create(dir / "v.h5");
    h5::DatasetOptions chunked{{4, 4, 4}, 4, true};
    f.Write<uint32_t>("labels", v, {8, 8, 8}, chunked);
    f.Commit();
  }
  std::vector<uint8_t> original;
  uint32_t mask = 0;
  {
    h5::File f = h5::File::Open(dir / "v.h5");
    ASSERT_TRUE(f.OpenDataset("labels").ReadRawChunk({4, 0, 4}, original, mask));
    ASSERT_GT(original.size(), 8u);
  }
  for (int damage = 0; damage < 3; ++damage) {
    {
      h5::File f = h5::File::Open(dir / "v.h5", /*writable=*/true);
      h5::Dataset ds = f.OpenDataset("labels");
      std::vector<uint8_t> raw = original;
      if (damage == 0) raw.back() ^= 0x01;           // the Adler-32
      if (damage == 1) raw[raw.size() / 2] ^= 0x10;  // the deflate data
      if (damage == 2) raw.resize(raw.size() - 5);   // cut short
      ds.WriteRawChunk({4, 0, 4}, raw, mask);
    }
    h5::File f = h5::File::Open(dir / "v.h5");
    const h5::Dataset ds = f.OpenDataset("labels");
    ASSERT_TRUE(ChunkReader::Supports(ds, h5::Type::kUInt32));
    ChunkReader reader(ds, h5::Type::kUInt32);
    ChunkScratch scratch;
    std::mutex io;
    std::vector<uint32_t> out(4 * 4 * 4);
    const VoxelBox box{{4, 0, 4}, {7, 3, 7}};
    try {
      reader.Decode({4, 0, 4}, box, out.data(), scratch, io);
      ADD_FAILURE() << "damage " << damage << " not detected";
    } catch (const IoError& e) {
      EXPECT_NE(std::string(e.what()).find("chunk at [4][0][4]"), std::string::npos) << e.what();
    }
    // The undamaged chunk next to it still decodes.
    std::vector<uint32_t> ok(4 * 4 * 4);
    reader.Decode({0, 0, 0}, VoxelBox{{0, 0, 0}, {3, 3, 3}}, ok.data(), scratch, io);
    for (size_t z = 0; z < 4; ++z) {
      for (size_t y = 0; y < 4; ++y) {
        for (size_t x = 0; x < 4; ++x) EXPECT_EQ(ok[(z * 4 + y) * 4 + x], v[(z * 8 + y) * 8 + x]);
      }
    }
  }
}

}  // namespace
}  // namespace ct2dem::shape
