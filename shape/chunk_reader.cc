#include "shape/chunk_reader.h"

#include <fmt/format.h>
#include <zlib.h>
#if defined(__SSE2__)
#include <emmintrin.h>
#endif

#include <algorithm>
#include <cstring>
#include <mutex>

#include "core/error.h"

namespace ct2dem::shape {
namespace {

// HDF5's predefined filter ids (H5Zpublic.h); core/h5.h reports them as plain ints.
constexpr int kDeflate = 1;
constexpr int kShuffle = 2;

size_t ElementSize(h5::Type t) {
  switch (t) {
    case h5::Type::kInt8:
    case h5::Type::kUInt8:
      return 1;
    case h5::Type::kInt16:
    case h5::Type::kUInt16:
      return 2;
    case h5::Type::kInt32:
    case h5::Type::kUInt32:
    case h5::Type::kFloat:
      return 4;
    case h5::Type::kInt64:
    case h5::Type::kUInt64:
    case h5::Type::kDouble:
      return 8;
  }
  return 0;
}

// Inflates the zlib stream (RFC 1950) `in` into exactly `out_size` bytes at `out`, checking
// its header and its Adler-32 as zlib's uncompress does, but with the checksum computed by
// Adler32 above (the stream is inflated raw, as deflate data without zlib's wrapper). Returns
// a zlib code: Z_OK, or Z_DATA_ERROR (bad header, bad data, wrong checksum), Z_BUF_ERROR (the
// data end before or after `out_size` bytes), Z_MEM_ERROR.
int InflateChecked(const uint8_t* in, size_t in_size, uint8_t* out, size_t out_size) {
  // Header: CM = 8 (deflate), CINFO ≤ 7 (window ≤ 32 kB), FCHECK, no preset dictionary.
  if (in_size < 2 + 4) return Z_BUF_ERROR;
  const unsigned cmf = in[0], flg = in[1];
  if ((cmf & 0x0f) != 8 || (cmf >> 4) > 7 || (cmf * 256 + flg) % 31 != 0 || (flg & 0x20)) {
    return Z_DATA_ERROR;
  }
  z_stream zs{};
  if (inflateInit2(&zs, -MAX_WBITS) != Z_OK) return Z_MEM_ERROR;
  zs.next_in = const_cast<Bytef*>(in + 2);
  zs.avail_in = static_cast<uInt>(in_size - 2);
  zs.next_out = out;
  zs.avail_out = static_cast<uInt>(out_size);
  int rc = inflate(&zs, Z_FINISH);
  const size_t produced = zs.total_out, rest = zs.avail_in;
  const uint8_t* trailer = zs.next_in;
  inflateEnd(&zs);
  if (rc == Z_NEED_DICT || (rc == Z_BUF_ERROR && zs.avail_out > 0)) return Z_DATA_ERROR;
  if (rc != Z_STREAM_END) return rc == Z_OK ? Z_BUF_ERROR : rc;  // out of room or input
  if (produced != out_size || rest < 4) return Z_BUF_ERROR;
  const uint32_t stored =
      static_cast<uint32_t>(trailer[0]) << 24 | static_cast<uint32_t>(trailer[1]) << 16 |
      static_cast<uint32_t>(trailer[2]) << 8 | static_cast<uint32_t>(trailer[3]);
  return Adler32(out, out_size) == stored ? Z_OK : Z_DATA_ERROR;
}

}  // namespace

uint32_t Adler32(const uint8_t* data, size_t size) {
  constexpr uint32_t kBase = 65521;
  uint64_t a = 1, b = 0;
  // Blocks short enough that no 32-bit lane overflows (zlib's NMAX, 5552, rounded down to 16).
  constexpr size_t kBlock = 5536;
  while (size > 0) {
    size_t n = std::min(size, kBlock);
    size -= n;
#if defined(__SSE2__)
    // Over the block's 16-byte pieces j = 0..J-1 with byte sums S_j: a grows by Σ S_j and b by
    // n·a + Σ_i (n − i) d_i = 16 Σ_j P_j + Σ_j Σ_k (16 − k) d_16j+k, P_j = S_0 + … + S_j−1.
    const size_t vec = n / 16 * 16;
    if (vec > 0) {
      const __m128i zero = _mm_setzero_si128();
      const __m128i w_lo = _mm_setr_epi16(16, 15, 14, 13, 12, 11, 10, 9);
      const __m128i w_hi = _mm_setr_epi16(8, 7, 6, 5, 4, 3, 2, 1);
      __m128i s1 = zero, prefix = zero, s2 = zero;
      for (size_t i = 0; i < vec; i += 16) {
        const __m128i d = _mm_loadu_si128(reinterpret_cast<const __m128i*>(data + i));
        prefix = _mm_add_epi32(prefix, s1);
        s1 = _mm_add_epi32(s1, _mm_sad_epu8(d, zero));
        s2 = _mm_add_epi32(s2, _mm_madd_epi16(_mm_unpacklo_epi8(d, zero), w_lo));
        s2 = _mm_add_epi32(s2, _mm_madd_epi16(_mm_unpackhi_epi8(d, zero), w_hi));
      }
      alignas(16) uint32_t l1[4], lp[4], l2[4];
      _mm_store_si128(reinterpret_cast<__m128i*>(l1), s1);
      _mm_store_si128(reinterpret_cast<__m128i*>(lp), prefix);
      _mm_store_si128(reinterpret_cast<__m128i*>(l2), s2);
      const uint64_t sum1 = uint64_t{l1[0]} + l1[1] + l1[2] + l1[3];
      const uint64_t sump = uint64_t{lp[0]} + lp[1] + lp[2] + lp[3];
      const uint64_t sum2 = uint64_t{l2[0]} + l2[1] + l2[2] + l2[3];
      b += vec * a + 16 * sump + sum2;
      a += sum1;
      data += vec;
      n -= vec;
    }
#endif
    for (; n > 0; --n) {
      a += *data++;
      b += a;
    }
    a %= kBase;
    b %= kBase;
  }
  return static_cast<uint32_t>(b << 16 | a);
}

bool ChunkReader::Supports(const h5::Dataset& ds, h5::Type want) {
  if (ds.dims().size() != 3 || ds.type() != want) return false;
  const h5::ChunkLayout layout = ds.Layout();
  if (layout.chunk.size() != 3 || !layout.native) return false;
  // The pipelines core and imaging write; anything else (fletcher32, szip, a shuffle after the
  // deflate, …) is left to H5Dread.
  const std::vector<int>& f = layout.filters;
  return f.empty() || f == std::vector<int>{kDeflate} || f == std::vector<int>{kShuffle} ||
         f == std::vector<int>{kShuffle, kDeflate};
}

ChunkReader::ChunkReader(const h5::Dataset& ds, h5::Type want, bool saturate16)
    : ds_(&ds), type_(want), element_size_(ElementSize(want)), saturate16_(saturate16) {
  if (saturate16 && want != h5::Type::kUInt32) {
    throw Error(fmt::format("{}: ChunkReader saturates only uint32 to uint16", ds.Where()));
  }
  const h5::Dims d = ds.dims();
  const h5::ChunkLayout layout = ds.Layout();
  for (size_t a = 0; a < 3; ++a) {
    dims_[a] = d[a];
    chunk_[a] = layout.chunk[a];
  }
  filters_ = layout.filters;
}

std::vector<std::array<uint64_t, 3>> ChunkReader::ChunksMeeting(const VoxelBox& box) const {
  std::vector<std::array<uint64_t, 3>> out;
  for (uint64_t z = box.lo[0] / chunk_[0] * chunk_[0]; z <= box.hi[0]; z += chunk_[0]) {
    for (uint64_t y = box.lo[1] / chunk_[1] * chunk_[1]; y <= box.hi[1]; y += chunk_[1]) {
      for (uint64_t x = box.lo[2] / chunk_[2] * chunk_[2]; x <= box.hi[2]; x += chunk_[2]) {
        out.push_back({z, y, x});
      }
    }
  }
  return out;
}

void ChunkReader::Decode(const std::array<uint64_t, 3>& origin, const VoxelBox& box, void* out,
                         ChunkScratch& scratch, std::mutex& io) const {
  // The part of the chunk inside the box (and the dataset: edge chunks are stored whole).
  std::array<uint64_t, 3> a{}, b{};
  for (size_t k = 0; k < 3; ++k) {
    a[k] = std::max(origin[k], box.lo[k]);
    b[k] = std::min({origin[k] + chunk_[k] - 1, box.hi[k], dims_[k] - 1});
    if (a[k] > b[k]) return;
  }
  const uint64_t run = b[2] - a[2] + 1;  // elements per row
  const size_t es = element_size_;
  const size_t os = saturate16_ ? 2 : es;  // bytes per element written
  auto* dst = static_cast<uint8_t*>(out);
  // A row of `run` uint32 values (any alignment) as uint16 min(v, 65535).
  auto saturate_row = [run](const uint8_t* src, uint8_t* d) {
    for (uint64_t k = 0; k < run; ++k) {
      uint32_t v;
      std::memcpy(&v, src + 4 * k, 4);
      const auto w = static_cast<uint16_t>(std::min<uint32_t>(v, 0xffff));
      std::memcpy(d + 2 * k, &w, 2);
    }
  };
  auto dst_index = [&](uint64_t z, uint64_t y) {
    return ((z - box.lo[0]) * box.Extent(1) + (y - box.lo[1])) * box.Extent(2) + (a[2] - box.lo[2]);
  };
  uint32_t mask = 0;
  bool stored;
  {
    std::lock_guard lock(io);
    stored = ds_->ReadRawChunk({origin[0], origin[1], origin[2]}, scratch.raw, mask);
    if (!stored) {
      // Never written: the fill value, which only HDF5 knows.
      const h5::Dims off{a[0], a[1], a[2]}, cnt{b[0] - a[0] + 1, b[1] - a[1] + 1, run};
      scratch.slab.resize(h5::ElementCount(cnt) * es);
      switch (type_) {
        case h5::Type::kUInt32:
          ds_->ReadSlab<uint32_t>(
              off, cnt,
              std::span<uint32_t>(reinterpret_cast<uint32_t*>(scratch.slab.data()),
                                  h5::ElementCount(cnt)));
          break;
        case h5::Type::kFloat:
          ds_->ReadSlab<float>(off, cnt,
                               std::span<float>(reinterpret_cast<float*>(scratch.slab.data()),
                                                h5::ElementCount(cnt)));
          break;
        default:
          throw Error(
              fmt::format("{}: unwritten chunk of an element type ChunkReader does not "
                          "fill",
                          ds_->Where()));
      }
    }
  }
  if (!stored) {
    const uint8_t* src = scratch.slab.data();
    for (uint64_t z = a[0]; z <= b[0]; ++z) {
      for (uint64_t y = a[1]; y <= b[1]; ++y, src += run * es) {
        if (saturate16_) {
          saturate_row(src, dst + dst_index(z, y) * os);
        } else {
          std::memcpy(dst + dst_index(z, y) * es, src, run * es);
        }
      }
    }
    return;
  }
  const uint64_t n = chunk_[0] * chunk_[1] * chunk_[2];
  const size_t bytes = n * es;
  const uint8_t* cur = scratch.raw.data();
  size_t cur_size = scratch.raw.size();
  bool shuffled = false;
  // Undo the filters in reverse order; bit i of the mask marks filter i as skipped.
  for (size_t i = filters_.size(); i-- > 0;) {
    if (mask & (1u << i)) continue;
    if (filters_[i] == kDeflate) {
      // HDF5's deflate filter writes zlib streams (compress2); InflateChecked checks the
      // Adler-32 as uncompress does, and leaves no other length than `bytes`.
      scratch.inflated.resize(bytes);
      const size_t len = bytes;
      const int rc = InflateChecked(cur, cur_size, scratch.inflated.data(), bytes);
      if (rc != Z_OK) {
        throw IoError(
            fmt::format("{}: chunk at [{}][{}][{}] does not inflate to {} bytes (error {})",
                        ds_->Where(), origin[0], origin[1], origin[2], bytes, rc));
      }
      cur = scratch.inflated.data();
      cur_size = len;
    } else if (filters_[i] == kShuffle) {
      shuffled = es > 1;  // the last filter undone (Supports allows it only first in line)
    }
  }
  if (cur_size != bytes) {
    throw IoError(fmt::format("{}: chunk at [{}][{}][{}] holds {} bytes, expected {}", ds_->Where(),
                              origin[0], origin[1], origin[2], cur_size, bytes));
  }
  for (uint64_t z = a[0]; z <= b[0]; ++z) {
    for (uint64_t y = a[1]; y <= b[1]; ++y) {
      const uint64_t e = ((z - origin[0]) * chunk_[1] + (y - origin[1])) * chunk_[2] +
                         (a[2] - origin[2]);  // element in the chunk
      uint8_t* d = dst + dst_index(z, y) * os;
      if (!shuffled) {
        if (saturate16_) {
          saturate_row(cur + e * es, d);
        } else {
          std::memcpy(d, cur + e * es, run * es);
        }
      } else if (saturate16_) {
        // Bytes 0 and 1 of each element from their planes; a non-zero byte 2 or 3 saturates.
        const uint8_t *p0 = cur + e, *p1 = cur + n + e, *p2 = cur + 2 * n + e,
                      *p3 = cur + 3 * n + e;
        uint64_t k = 0;
#if defined(__SSE2__)
        const __m128i zero = _mm_setzero_si128(), ones = _mm_set1_epi8(-1);
        for (; k + 16 <= run; k += 16) {
          const __m128i b0 = _mm_loadu_si128(reinterpret_cast<const __m128i*>(p0 + k));
          const __m128i b1 = _mm_loadu_si128(reinterpret_cast<const __m128i*>(p1 + k));
          const __m128i high =
              _mm_or_si128(_mm_loadu_si128(reinterpret_cast<const __m128i*>(p2 + k)),
                           _mm_loadu_si128(reinterpret_cast<const __m128i*>(p3 + k)));
          const __m128i big = _mm_xor_si128(_mm_cmpeq_epi8(high, zero), ones);  // 0xff: ≥ 65536
          auto* q = reinterpret_cast<__m128i*>(d + 2 * k);
          _mm_storeu_si128(q, _mm_or_si128(_mm_unpacklo_epi8(b0, b1), _mm_unpacklo_epi8(big, big)));
          _mm_storeu_si128(q + 1,
                           _mm_or_si128(_mm_unpackhi_epi8(b0, b1), _mm_unpackhi_epi8(big, big)));
        }
#endif
        for (; k < run; ++k) {
          const auto w = static_cast<uint16_t>((p2[k] | p3[k]) != 0 ? 0xffff : p0[k] | p1[k] << 8);
          std::memcpy(d + 2 * k, &w, 2);
        }
      } else if (es == 4) {
        // Byte plane j holds byte j of every element; reassemble little-endian (the stored type
        // is the native one, so the host is little-endian).
        const uint8_t *p0 = cur + e, *p1 = cur + n + e, *p2 = cur + 2 * n + e,
                      *p3 = cur + 3 * n + e;
        uint64_t k = 0;
#if defined(__SSE2__)
        // 16 elements at a time: interleave the planes' bytes pairwise (0 with 1, 2 with 3),
        // then the pairs.
        for (; k + 16 <= run; k += 16) {
          const __m128i b0 = _mm_loadu_si128(reinterpret_cast<const __m128i*>(p0 + k));
          const __m128i b1 = _mm_loadu_si128(reinterpret_cast<const __m128i*>(p1 + k));
          const __m128i b2 = _mm_loadu_si128(reinterpret_cast<const __m128i*>(p2 + k));
          const __m128i b3 = _mm_loadu_si128(reinterpret_cast<const __m128i*>(p3 + k));
          const __m128i lo01 = _mm_unpacklo_epi8(b0, b1), hi01 = _mm_unpackhi_epi8(b0, b1);
          const __m128i lo23 = _mm_unpacklo_epi8(b2, b3), hi23 = _mm_unpackhi_epi8(b2, b3);
          auto* q = reinterpret_cast<__m128i*>(d + 4 * k);
          _mm_storeu_si128(q, _mm_unpacklo_epi16(lo01, lo23));
          _mm_storeu_si128(q + 1, _mm_unpackhi_epi16(lo01, lo23));
          _mm_storeu_si128(q + 2, _mm_unpacklo_epi16(hi01, hi23));
          _mm_storeu_si128(q + 3, _mm_unpackhi_epi16(hi01, hi23));
        }
#endif
        for (; k < run; ++k) {
          const uint32_t v = static_cast<uint32_t>(p0[k]) | static_cast<uint32_t>(p1[k]) << 8 |
                             static_cast<uint32_t>(p2[k]) << 16 |
                             static_cast<uint32_t>(p3[k]) << 24;
          std::memcpy(d + 4 * k, &v, 4);
        }
      } else {
        for (uint64_t k = 0; k < run; ++k) {
          for (size_t j = 0; j < es; ++j) d[k * es + j] = cur[j * n + e + k];
        }
      }
    }
  }
}

}  // namespace ct2dem::shape
