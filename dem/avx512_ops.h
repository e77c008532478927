/// @file Eight-lane AVX-512 vector helpers shared by the engine's AVX-512 kernels
/// (dem/pair_avx512.cc, dem/wall_avx512.cc): three-component vectors of eight lanes, selects by
/// mask, ToPlane on eight lanes, and the loads and stores of consecutive 3- and 4-double records.
/// Each is the same IEEE operations as its scalar counterpart in dem/engine.cc and dem/vec3.h
/// (no FMA: ct2dem_dem is compiled with -ffp-contract=off), so kernels built from them give
/// results bit-identical to the scalar passes.
///
/// Private to those files: include it only after their `#pragma GCC target("avx512f,...")`
/// (the intrinsics need the target); the helpers have internal linkage, one copy per kernel
/// file, as when each file defined its own.
#pragma once

#include <immintrin.h>

#include <cstdint>

namespace ct2dem::dem {
namespace {  // NOLINT(google-build-namespaces, cert-dcl59-cpp): see the file comment

using D8 = __m512d;
using M8 = __mmask8;
struct V8 {
  D8 x, y, z;
};

inline D8 Splat(double v) { return _mm512_set1_pd(v); }
inline D8 Zero() { return _mm512_setzero_pd(); }
inline V8 Add8(const V8& a, const V8& b) { return {a.x + b.x, a.y + b.y, a.z + b.z}; }
inline V8 Sub8(const V8& a, const V8& b) { return {a.x - b.x, a.y - b.y, a.z - b.z}; }
// a * s, componentwise (as Vec3 * double and double * Vec3: a.x * s).
inline V8 Mul8(const V8& a, D8 s) { return {a.x * s, a.y * s, a.z * s}; }
inline D8 Dot8(const V8& a, const V8& b) { return a.x * b.x + a.y * b.y + a.z * b.z; }
inline V8 Cross8(const V8& a, const V8& b) {
  return {a.y * b.z - a.z * b.y, a.z * b.x - a.x * b.z, a.x * b.y - a.y * b.x};
}
// m ? a : b per lane.
inline D8 Sel(M8 m, D8 a, D8 b) { return _mm512_mask_blend_pd(m, b, a); }
inline V8 Sel8(M8 m, const V8& a, const V8& b) {
  return {Sel(m, a.x, b.x), Sel(m, a.y, b.y), Sel(m, a.z, b.z)};
}
// m ? a : 0 per lane.
inline D8 SelZ(M8 m, D8 a) { return _mm512_maskz_mov_pd(m, a); }
inline V8 SelZ8(M8 m, const V8& a) { return {SelZ(m, a.x), SelZ(m, a.y), SelZ(m, a.z)}; }
inline M8 Lt(D8 a, D8 b) { return _mm512_cmp_pd_mask(a, b, _CMP_LT_OQ); }
inline M8 Le(D8 a, D8 b) { return _mm512_cmp_pd_mask(a, b, _CMP_LE_OQ); }
inline M8 Gt(D8 a, D8 b) { return _mm512_cmp_pd_mask(a, b, _CMP_GT_OQ); }
inline M8 Ge(D8 a, D8 b) { return _mm512_cmp_pd_mask(a, b, _CMP_GE_OQ); }
inline M8 Eq(D8 a, D8 b) { return _mm512_cmp_pd_mask(a, b, _CMP_EQ_OQ); }
inline D8 Abs(D8 a) {
  return _mm512_castsi512_pd(
      _mm512_andnot_si512(_mm512_castpd_si512(Splat(-0.0)), _mm512_castpd_si512(a)));
}
// ToPlane (dem/engine.cc) on eight lanes: every branch the lanes in `use` need computed, the
// scalar branch's result selected. The exact branch (a divide and a square root) only when a
// lane of `use` takes it (x ≥ 1e-6: a turn of the normal above 1e-3 rad in one step, rare in
// quasi-static runs; the series branch is the same operations as before either way); the other
// lanes' results are not used by the caller.
inline V8 ToPlane8(const V8& s, const V8& n, M8 use) {
  const D8 s2 = Dot8(s, s);
  const D8 c = Dot8(s, n);
  const V8 p = Sub8(s, Mul8(n, c));
  const D8 x = c * c / s2;
  const M8 series_lanes = Lt(x, Splat(1e-6));
  const M8 zero_lanes = Eq(s2, Zero());
  const V8 series = Mul8(p, Splat(1) + x * (Splat(0.5) + Splat(0.375) * x));
  V8 r = series;
  if ((use & static_cast<M8>(~(series_lanes | zero_lanes))) != 0) {
    const D8 p2 = Dot8(p, p);
    const V8 exact = Mul8(p, _mm512_sqrt_pd(s2 / p2));
    r = Sel8(series_lanes, series, SelZ8(static_cast<M8>(~Eq(p2, Zero())), exact));
  }
  return Sel8(zero_lanes, s, r);
}
inline __m512i Idx(int a, int b, int c, int d, int e, int f, int g, int h) {
  return _mm512_setr_epi64(a, b, c, d, e, f, g, h);
}
// Doubles 8k .. 8k + 7 of consecutive pair records at rec, of which bits 8k.. of m are read:
// full groups (the common case) by a plain load (a masked load waits for older stores), the
// last group masked (nothing read past the array).
inline D8 LoadPart8(const double* rec, bool full, uint64_t m, int k) {
  return full ? _mm512_loadu_pd(rec + 8 * k)
              : _mm512_maskz_loadu_pd(static_cast<M8>(m >> (8 * k)), rec + 8 * k);
}
// The Vec3 records of eight consecutive pairs (24 doubles at rec; the first `n` doubles read,
// n = 3 × valid pairs: nothing past the array) as x, y, z vectors.
inline V8 LoadContiguousV8(const double* rec, uint32_t n) {
  const uint64_t m = (uint64_t{1} << n) - 1;
  const bool full = n == 24;
  const D8 a0 = LoadPart8(rec, full, m, 0), a1 = LoadPart8(rec, full, m, 1),
           a2 = LoadPart8(rec, full, m, 2);
  // a0 = [x0 y0 z0 x1 y1 z1 x2 y2], a1 = [z2 x3 y3 z3 x4 y4 z4 x5], a2 = [y5 z5 x6 y6 z6 x7 y7 z7].
  const D8 tx = _mm512_permutex2var_pd(a0, Idx(0, 3, 6, 9, 12, 15, 0, 0), a1);
  const D8 ty = _mm512_permutex2var_pd(a0, Idx(1, 4, 7, 10, 13, 0, 0, 0), a1);
  const D8 tz = _mm512_permutex2var_pd(a0, Idx(2, 5, 8, 11, 14, 0, 0, 0), a1);
  return {_mm512_permutex2var_pd(tx, Idx(0, 1, 2, 3, 4, 5, 10, 13), a2),
          _mm512_permutex2var_pd(ty, Idx(0, 1, 2, 3, 4, 8, 11, 14), a2),
          _mm512_permutex2var_pd(tz, Idx(0, 1, 2, 3, 4, 9, 12, 15), a2)};
}
// The inverse: x, y, z of eight consecutive pairs to their 24 doubles at rec (the first n).
inline void StoreContiguousV8(double* rec, uint32_t n, const V8& v) {
  const uint32_t m = static_cast<uint32_t>((uint64_t{1} << n) - 1);
  const D8 t0 = _mm512_permutex2var_pd(v.x, Idx(0, 8, 0, 1, 9, 0, 2, 10), v.y);
  const D8 t1 = _mm512_permutex2var_pd(v.x, Idx(0, 3, 11, 0, 4, 12, 0, 5), v.y);
  const D8 t2 = _mm512_permutex2var_pd(v.x, Idx(13, 0, 6, 14, 0, 7, 15, 0), v.y);
  _mm512_mask_storeu_pd(rec, static_cast<M8>(m),
                        _mm512_permutex2var_pd(t0, Idx(0, 1, 8, 3, 4, 9, 6, 7), v.z));
  _mm512_mask_storeu_pd(rec + 8, static_cast<M8>(m >> 8),
                        _mm512_permutex2var_pd(t1, Idx(10, 1, 2, 11, 4, 5, 12, 7), v.z));
  _mm512_mask_storeu_pd(rec + 16, static_cast<M8>(m >> 16),
                        _mm512_permutex2var_pd(t2, Idx(0, 13, 2, 3, 14, 5, 6, 15), v.z));
}
// Records of four doubles of eight consecutive pairs (32 doubles at rec, the first n read) as
// four vectors of one field each.
inline void LoadContiguous4(const double* rec, uint32_t n, D8& a, D8& b, D8& c, D8& d) {
  const uint64_t m = (uint64_t{1} << n) - 1;
  const bool full = n == 32;
  const D8 z0 = LoadPart8(rec, full, m, 0), z1 = LoadPart8(rec, full, m, 1),
           z2 = LoadPart8(rec, full, m, 2), z3 = LoadPart8(rec, full, m, 3);
  // t0 = [p0a p2a p0c p2c p1a p3a p1c p3c], t1 the same with b, d; t2, t3 for pairs 4..7.
  const D8 t0 = _mm512_unpacklo_pd(z0, z1), t1 = _mm512_unpackhi_pd(z0, z1);
  const D8 t2 = _mm512_unpacklo_pd(z2, z3), t3 = _mm512_unpackhi_pd(z2, z3);
  const __m512i lo = Idx(0, 4, 1, 5, 8, 12, 9, 13), hi = Idx(2, 6, 3, 7, 10, 14, 11, 15);
  a = _mm512_permutex2var_pd(t0, lo, t2);
  b = _mm512_permutex2var_pd(t1, lo, t3);
  c = _mm512_permutex2var_pd(t0, hi, t2);
  d = _mm512_permutex2var_pd(t1, hi, t3);
}

// Lane l's (x, y, z) of v as r[l], four doubles (the fourth a copy of z, not used).
inline void ToRecords4(const V8& v, __m256d r[8]) {
  const D8 t0 = _mm512_unpacklo_pd(v.x, v.y), t1 = _mm512_unpackhi_pd(v.x, v.y);
  const D8 t2 = _mm512_unpacklo_pd(v.z, v.z), t3 = _mm512_unpackhi_pd(v.z, v.z);
  // r02 = [x0 y0 z0 z0 | x2 y2 z2 z2], and so on.
  const __m512i lo = _mm512_setr_epi64(0, 1, 8, 9, 2, 3, 10, 11);
  const __m512i hi = _mm512_setr_epi64(4, 5, 12, 13, 6, 7, 14, 15);
  const D8 r02 = _mm512_permutex2var_pd(t0, lo, t2), r46 = _mm512_permutex2var_pd(t0, hi, t2);
  const D8 r13 = _mm512_permutex2var_pd(t1, lo, t3), r57 = _mm512_permutex2var_pd(t1, hi, t3);
  r[0] = _mm512_castpd512_pd256(r02);
  r[1] = _mm512_castpd512_pd256(r13);
  r[2] = _mm512_extractf64x4_pd(r02, 1);
  r[3] = _mm512_extractf64x4_pd(r13, 1);
  r[4] = _mm512_castpd512_pd256(r46);
  r[5] = _mm512_castpd512_pd256(r57);
  r[6] = _mm512_extractf64x4_pd(r46, 1);
  r[7] = _mm512_extractf64x4_pd(r57, 1);
}

}  // namespace
}  // namespace ct2dem::dem
