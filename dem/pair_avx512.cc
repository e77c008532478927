/// @file The linear model's pair pass in AVX-512 (Engine::PairSlabAvx512), eight pairs per
/// instruction. Chosen at run time (dem/engine.cc: __builtin_cpu_supports, no -march flag: the
/// binary runs on any x86-64); the same structure and the same IEEE operations per pair, in the
/// same order, as PairPass and PairSlabAvx2 in dem/engine.cc, so the three give bit-identical
/// results (see the rules there: no FMA, ct2dem_dem is compiled with -ffp-contract=off; a
/// select picks the value the scalar branch computes and never adds a zero the scalar code
/// does not add). What AVX-512 changes against the AVX2 pass: eight lanes, 32 registers (the
/// four-lane pass spills), mask registers for the branches (no blend masks in vector
/// registers), masked loads and stores of the 24-byte Vec3 records, and the bond fields
/// (structure of arrays in the list's order, engine.h) as plain vector loads and stores.

#include "dem/engine.h"

#if defined(__x86_64__) && defined(__GNUC__)
#include <immintrin.h>

#include <algorithm>
#include <cstdint>

#pragma GCC push_options
#pragma GCC target("avx512f,avx512dq,avx512vl,avx512bw,popcnt")
// GCC 12 warns about the undefined first operand some AVX-512 intrinsics pass to their
// builtins (a header false positive, not this file's code).
#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wmaybe-uninitialized"
#pragma GCC diagnostic ignored "-Wuninitialized"

#include "dem/avx512_ops.h"

namespace ct2dem::dem {
namespace {

// Index vectors of vpermt2pd: the even / odd pairs of 128-bit halves of two sources.
inline __m512i PermLo() { return _mm512_setr_epi64(0, 1, 8, 9, 4, 5, 12, 13); }
inline __m512i PermHi() { return _mm512_setr_epi64(2, 3, 10, 11, 6, 7, 14, 15); }

// Eight records of four doubles (lane l at rec[l]) to four vectors of one field each. Records
// of three doubles (kFour false): the fourth double read only when `plain` (the caller knows
// that it lies inside the array: the next record's first), otherwise masked off. Plain loads
// where possible: a masked load waits for the older stores (these were the hottest samples of
// the pass; bench/dem/RESULTS.md, session 8).
template <bool kFour>
inline void LoadRecords4(const double* const rec[8], bool plain, D8& a, D8& b, D8& c, D8& d) {
  D8 z[4];
  if (kFour || plain) {
    for (int l = 0; l < 4; ++l) {
      z[l] = _mm512_insertf64x4(_mm512_castpd256_pd512(_mm256_loadu_pd(rec[l])),
                                _mm256_loadu_pd(rec[l + 4]), 1);
    }
  } else {
    for (int l = 0; l < 4; ++l) {
      z[l] = _mm512_insertf64x4(_mm512_castpd256_pd512(_mm256_maskz_loadu_pd(0x7, rec[l])),
                                _mm256_maskz_loadu_pd(0x7, rec[l + 4]), 1);
    }
  }
  // t0 = [r0.0 r1.0 r0.2 r1.2 | r4.0 r5.0 r4.2 r5.2], t1 the same with fields 1 and 3, t2/t3
  // for records 2, 3, 6, 7.
  const D8 t0 = _mm512_unpacklo_pd(z[0], z[1]), t1 = _mm512_unpackhi_pd(z[0], z[1]);
  const D8 t2 = _mm512_unpacklo_pd(z[2], z[3]), t3 = _mm512_unpackhi_pd(z[2], z[3]);
  a = _mm512_permutex2var_pd(t0, PermLo(), t2);
  b = _mm512_permutex2var_pd(t1, PermLo(), t3);
  c = _mm512_permutex2var_pd(t0, PermHi(), t2);
  if constexpr (kFour) d = _mm512_permutex2var_pd(t1, PermHi(), t3);
}
// The Vec3 records base[idx3[l] .. + 2] of eight lanes; `plain`: every record has another
// after it in the array (4-double loads stay inside it).
inline V8 LoadV8(const double* base, const int32_t idx3[8], bool plain) {
  const double* rec[8];
  for (int l = 0; l < 8; ++l) rec[l] = base + idx3[l];
  V8 v;
  D8 unused;
  LoadRecords4<false>(rec, plain, v.x, v.y, v.z, unused);
  return v;
}
// The inverse of LoadRecords4<false>: lane l's (x, y, z) to rec[l] for the lanes in `m`
// (masked stores of three doubles; the other lanes write nothing).
inline void StoreV8(double* const rec[8], const V8& v, M8 m) {
  __m256d r[8];
  ToRecords4(v, r);
  for (int l = 0; l < 8; ++l) {
    _mm256_mask_storeu_pd(rec[l], static_cast<__mmask8>((m >> l) & 1 ? 0x7 : 0), r[l]);
  }
}

}  // namespace

namespace {

// Zeros to the Vec3 records of the lanes in `m` of eight consecutive pairs at rec (lane l's
// doubles 3l .. 3l + 2; the other lanes' records are not written).
inline void ZeroContiguousV8(double* rec, M8 m) {
  uint32_t m3 = 0;
  for (uint32_t l = 0; l < 8; ++l) m3 |= ((m >> l) & 1u) * (7u << (3 * l));
  _mm512_mask_storeu_pd(rec, static_cast<M8>(m3), Zero());
  _mm512_mask_storeu_pd(rec + 8, static_cast<M8>(m3 >> 8), Zero());
  _mm512_mask_storeu_pd(rec + 16, static_cast<M8>(m3 >> 16), Zero());
}

// Lane l's (x, y, z) of v to the 32 bytes at base + 12 l (the fourth double a copy of z, not
// used): the outputs of a group as records that the ordered additions read with one load each.
inline void StoreAos8(double* base, const V8& v) {
  __m256d r[8];
  ToRecords4(v, r);
  for (int l = 0; l < 8; ++l) _mm256_store_pd(base + 12 * l, r[l]);
}
// A Vec3 to the first three doubles of its 32 bytes (masked: the next record not touched).
inline void Store3(Vec3& v, __m256d a) { _mm256_mask_storeu_pd(&v.x, 0x7, a); }
// Eight consecutive pair indices: a plain load for a full group (a masked load waits for older
// stores, bench/dem/RESULTS.md session 8), masked otherwise (nothing read past the list).
inline __m256i LoadIndices8(const uint32_t* p, bool full, M8 mvalid) {
  return full ? _mm256_loadu_si256(reinterpret_cast<const __m256i*>(p))
              : _mm256_maskz_loadu_epi32(mvalid, p);
}
// The lanes in `mvalid` whose flag byte (eight consecutive pairs' pcross_, padded: the load
// stays inside the array) is set.
inline uint32_t CrossLanes(const uint8_t* flags, M8 mvalid) {
  const __m128i f = _mm_loadl_epi64(reinterpret_cast<const __m128i*>(flags));
  return static_cast<uint32_t>(_mm_test_epi8_mask(f, f) & mvalid);
}
// An accumulator (Engine::Vec3A: x, y, z padded to 32 bytes, aligned) as one 256-bit vector, and
// back; the fourth double is padding, whatever it holds is never read as a force. A template
// so that only a padded record compiles (a Vec3 would be read 8 bytes past its end).
template <typename Padded>
inline __m256d Acc(const Padded& a) {
  static_assert(sizeof(Padded) == 4 * sizeof(double) && alignof(Padded) == 32);
  return _mm256_load_pd(&a.x);
}
template <typename Padded>
inline void AccStore(Padded& a, __m256d v) {
  static_assert(sizeof(Padded) == 4 * sizeof(double) && alignof(Padded) == 32);
  _mm256_store_pd(&a.x, v);
}

}  // namespace

// The pair pass of one slab. A group is eight pairs, each lane one pair, computed by `group`
// below (every pair law on all lanes, the branches as masks, the outputs of the lanes to a
// buffer); a pair that does nothing (not touching, no intact bond) is a lane whose outputs are
// not added, as PairPass's `continue`.
//
// Contact-only (session 10): chunks of kChunk consecutive pairs; the distance test on groups
// of eight consecutive pairs, the touching ones compacted (with their d, |d|², r_i, r_j), the
// contact law on groups of eight touching pairs (the bed: 52 % touch, so about half the groups
// of the law that eight consecutive pairs took), the history back to the pairs' contiguous
// records, the outputs added in list order (details at the code below).
//
// Bonded: chunks of kChunk consecutive pairs in three steps. (1) Which pairs do anything: an
// intact bond makes a pair active without a look at its geometry (a group of bonded pairs, all of
// the agglomerate's, costs only this), otherwise the distance test; the others get their history
// cleared, and the active pairs' indices are compacted in list order (vpcompressd). (2) Groups
// of eight active pairs: when they are consecutive in the list (the agglomerate) the pair
// records are contiguous loads and stores as above, otherwise a record load per lane. (3) The
// outputs added in list order over the active pairs, ball i's sums in registers over its row.
// The oedometer's lists mix bonded pairs with contact candidates between grains that do not
// touch, and with pairs whose bond broke: without the compaction 18 % of the lanes idled there
// over settling and the first 10 % of strain (counted), more as its bonds break (64 % of them by
// the end); bench/dem/RESULTS.md, session 7.
template <bool kBonds, bool kEnergy>
int64_t Engine::PairSlabAvx512(size_t sl, double dt, double mu, bool breakable) {
  // Per output column (a pair): force, torque on i, torque on j as three records of four
  // doubles (kAos apart), and with kEnergy friction and dashpot work (rows of `ework`).
  constexpr uint32_t kChunk = 64;  // pairs per chunk (a multiple of 8; masks of 64 bits)
  constexpr uint32_t kCols = kChunk;
  constexpr uint32_t kAos = 12;
  alignas(64) double out[kCols * kAos];
  alignas(64) double ework[kEnergy ? 2 : 1][kCols];
  double e_fric = 0, e_visc = 0;
  int64_t newly_broken = 0;
  uint32_t slot = slab_cross_[sl];
  const uint32_t first = row_[slab_row_[sl]], last = row_[slab_row_[sl + 1]];
  const double* X = &x_.data()->x;
  const double* V = &v_.data()->x;
  const double* W = &w_.data()->x;
  const double* R = r_.data();
  double* SH = pshear_.empty() ? nullptr : &pshear_.data()->x;
  double* FN = pfn_.data();
  const uint8_t* PX = pcross_.data();  // per pair: ball j in another slab (+ 8 bytes padding)
  const double* PC = pc_.empty() ? nullptr : &pc_.data()->a;
  double* BF = bsoa_.data();  // bond fields (structure of arrays, slot order; engine.h)
  const size_t bstride = bstride_;
  static_assert(sizeof(PairConst) == 4 * sizeof(double) && sizeof(Vec3) == 3 * sizeof(double));
  const D8 vdt = Splat(dt), vmu = Splat(mu), half = Splat(0.5);
  const __m256i three = _mm256_set1_epi32(3);
  // Indices from which a 4-double load of a 3-double record would leave the array.
  // (The shortest of the three ball arrays the group reads that way.)
  const size_t nball = std::min({x_.size(), v_.size(), w_.size()});
  const __m256i last_ball = _mm256_set1_epi32(static_cast<int32_t>(nball) - 1);
  const __m256i last_pair = _mm256_set1_epi32(static_cast<int32_t>(pshear_.size()) - 1);
  // Accumulators (Vec3A: 32 bytes, aligned) as one 256-bit vector each (Acc, AccStore).
  static_assert(sizeof(Vec3A) == 4 * sizeof(double) && alignof(Vec3A) == 32);

  // One group: lanes l < `lanes` (mvalid) hold pair p0 + l (kContig) or q[l], balls vi1, vj1,
  // bond bond[l] (kNoBond: none or broken; mbonded the lanes with an intact one). Outputs to
  // columns col .. col + 7 of `out`; returns the lanes that touch (0 and nothing stored but the
  // cleared history when no lane does anything).
  auto group = [&]<bool kContig>(uint32_t p0, const int32_t* q, uint32_t lanes, M8 mvalid,
                                 __m256i vi1, __m256i vj1, M8 mbonded, const uint32_t* bond,
                                 uint32_t col) -> M8 {
    alignas(32) int32_t i3[8], j3[8];
    _mm256_store_si256(reinterpret_cast<__m256i*>(i3), _mm256_mullo_epi32(vi1, three));
    _mm256_store_si256(reinterpret_cast<__m256i*>(j3), _mm256_mullo_epi32(vj1, three));
    // Plain 4-double loads of the ball records unless a lane holds the last ball.
    const bool plain =
        (_mm256_cmpge_epu32_mask(vi1, last_ball) | _mm256_cmpge_epu32_mask(vj1, last_ball)) == 0;
    // Ball i's records: a group spans a few rows (the list is ordered by i), so when the lanes'
    // balls i lie within five of the first one's, their records are inside the 16 doubles
    // from its own: two loads and a permute per component instead of a load per lane and a
    // transpose.
    const uint32_t i0 = static_cast<uint32_t>(_mm256_cvtsi256_si32(vi1));
    const __m256i di = _mm256_sub_epi32(vi1, _mm256_set1_epi32(static_cast<int32_t>(i0)));
    const bool window = _mm256_mask_cmpgt_epu32_mask(mvalid, di, _mm256_set1_epi32(4)) == 0 &&
                        size_t{i0} + 6 <= nball;
    const __m512i d64 = _mm512_cvtepu32_epi64(_mm256_maskz_mov_epi32(mvalid, di));
    const __m512i ix = _mm512_add_epi64(_mm512_slli_epi64(d64, 1), d64);
    const __m512i iy = _mm512_add_epi64(ix, _mm512_set1_epi64(1));
    const __m512i iz = _mm512_add_epi64(ix, _mm512_set1_epi64(2));
    auto load_i = [&](const double* base) -> V8 {
      if (!window) return LoadV8(base, i3, plain);
      const double* b = base + 3 * static_cast<size_t>(i0);
      const D8 lo = _mm512_loadu_pd(b), hi = _mm512_loadu_pd(b + 8);
      return {_mm512_permutex2var_pd(lo, ix, hi), _mm512_permutex2var_pd(lo, iy, hi),
              _mm512_permutex2var_pd(lo, iz, hi)};
    };
    const V8 xi = load_i(X), xj = LoadV8(X, j3, plain);
    const D8 ri = _mm512_i32gather_pd(vi1, R, 8), rj = _mm512_i32gather_pd(vj1, R, 8);
    const V8 d = Sub8(xj, xi);
    const D8 rs = ri + rj;
    const D8 dist2 = Dot8(d, d);
    const M8 touching = mvalid & Lt(dist2, rs * rs);
    if ((touching | mbonded) == 0) {
      // Nothing to do in the group: its history cleared.
      if constexpr (kContig) {
        StoreContiguousV8(SH + 3 * static_cast<size_t>(p0), 3 * lanes, V8{Zero(), Zero(), Zero()});
        _mm512_mask_storeu_pd(FN + p0, mvalid, Zero());
      }
      return 0;
    }
    // The pair records of the lanes (per-lane pointers when not consecutive).
    double* sh_rec[8];
    const double* pc_rec[8];
    if constexpr (!kContig) {
      for (int l = 0; l < 8; ++l) {
        sh_rec[l] = SH + 3 * static_cast<size_t>(q[l]);
        pc_rec[l] = PC + 4 * static_cast<size_t>(q[l]);
      }
    }
    const D8 dist = _mm512_sqrt_pd(dist2);
    const V8 n = Mul8(d, Splat(1.0) / dist);
    const D8 delta = rs - dist;
    const D8 li = ri - half * delta, lj = rj - half * delta;
    const V8 vi = load_i(V), vj = LoadV8(V, j3, plain);
    const V8 wi = load_i(W), wj = LoadV8(W, j3, plain);
    const V8 vrel = Sub8(Sub8(vj, Cross8(wj, Mul8(n, lj))), Add8(vi, Cross8(wi, Mul8(n, li))));
    const D8 vn = Dot8(vrel, n);
    const V8 vs = Sub8(vrel, Mul8(n, vn));
    // Contact law (linear): k_n, k_s, c_n, c_s of the pair.
    D8 kn, ks, cnv, csv;
    V8 shear;
    if constexpr (kContig) {
      LoadContiguous4(PC + 4 * static_cast<size_t>(p0), 4 * lanes, kn, ks, cnv, csv);
      shear = LoadContiguousV8(SH + 3 * static_cast<size_t>(p0), 3 * lanes);
    } else {
      LoadRecords4<true>(pc_rec, true, kn, ks, cnv, csv);
      D8 unused;
      const bool plain_sh =
          _mm256_cmpge_epu32_mask(_mm256_loadu_si256(reinterpret_cast<const __m256i*>(q)),
                                  last_pair) == 0;
      LoadRecords4<false>(sh_rec, plain_sh, shear.x, shear.y, shear.z, unused);
    }
    const D8 fne = kn * delta;
    V8 fs = Sub8(ToPlane8(shear, n, touching), Mul8(vs, ks * vdt));
    const D8 lim = vmu * fne;
    const D8 fs2 = Dot8(fs, fs);
    const M8 sliding = Gt(fs2, lim * lim);
    // The return to the friction cone (a square root and a divide) only when a touching lane
    // slides (rare in quasi-static runs); the other lanes' fs is not used.
    const M8 slide_t = touching & sliding;
    if (slide_t != 0) {
      const D8 fs_mag = _mm512_sqrt_pd(fs2);
      if constexpr (kEnergy) {
        // As PairSlabAvx2's energy lanes: (|T| − lim)(|T| + lim + k_s dt v_s·T/|T|)/(2 k_s)
        // when sliding (T = fs, the trial force); a lane that adds nothing in PairPass stores +0.
        const D8 fric =
            (fs_mag - lim) * (fs_mag + lim + ks * vdt * Dot8(vs, fs) / fs_mag) / (Splat(2) * ks);
        _mm512_store_pd(&ework[0][col], SelZ(slide_t, fric));
      }
      fs = Sel8(sliding, Mul8(fs, lim / fs_mag), fs);
    } else if constexpr (kEnergy) {
      _mm512_store_pd(&ework[0][col], Zero());
    }
    if constexpr (kEnergy) {
      // (c_n vn² + c_s |vs|² when sticking) dt when touching.
      const D8 visc = (cnv * vn * vn + SelZ(static_cast<M8>(~sliding), csv * Dot8(vs, vs))) * vdt;
      _mm512_store_pd(&ework[1][col], SelZ(touching, visc));
    }
    const V8 fs_total = Sel8(sliding, fs, Sub8(fs, Mul8(vs, csv)));
    const D8 fn_total = fne - cnv * vn;
    const V8 nxf = Cross8(n, fs_total);
    V8 force = SelZ8(touching, Add8(Mul8(n, fn_total), fs_total));
    V8 ti = SelZ8(touching, Mul8(nxf, -li));
    V8 tj = SelZ8(touching, Mul8(nxf, -lj));
    // History: the shear spring and elastic normal force, zero when not touching (also the
    // clearing of the pairs that do nothing).
    if constexpr (kContig) {
      StoreContiguousV8(SH + 3 * static_cast<size_t>(p0), 3 * lanes, SelZ8(touching, fs));
      _mm512_mask_storeu_pd(FN + p0, mvalid, SelZ(touching, fne));
    } else {
      StoreV8(sh_rec, SelZ8(touching, fs), mvalid);
      alignas(64) double fn_out[8];
      _mm512_store_pd(fn_out, SelZ(touching, fne));
      for (uint32_t l = 0; l < lanes; ++l) FN[q[l]] = fn_out[l];
    }
    if constexpr (kBonds) {
      if (mbonded != 0) {
        // The bond fields of the bonded lanes (slots bond[l]), one vector per field. Slots
        // follow the list (engine.h), so usually every lane is bonded and the slots are
        // consecutive (the agglomerate: a plain load per field), or the bonded lanes' slots
        // are consecutive (a list with unbonded pairs: a load per field spread over those
        // lanes); otherwise (a bond broken or outside the list in between) one gather each.
        const __m256i vb = _mm256_load_si256(reinterpret_cast<const __m256i*>(bond));
        const __m256i iota8 = _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7);
        const __m256i vbc = _mm256_maskz_compress_epi32(mbonded, vb);
        const uint32_t s0 = static_cast<uint32_t>(_mm_cvtsi128_si32(_mm256_castsi256_si128(vbc)));
        const uint32_t nbonded = static_cast<uint32_t>(__builtin_popcount(mbonded));
        const M8 first_n = static_cast<M8>((1u << nbonded) - 1);
        const bool consecutive =
            _mm256_mask_cmpneq_epi32_mask(
                first_n, vbc,
                _mm256_add_epi32(_mm256_set1_epi32(static_cast<int32_t>(s0)), iota8)) == 0;
        const bool all = mbonded == mvalid;
        auto load = [&](int k) -> D8 {
          const double* base = BF + static_cast<size_t>(k) * bstride;
          if (consecutive) {
            // Slots s0 .. s0 + 7 lie inside the field's array (bstride_ ≥ bonds + 8).
            const D8 a = _mm512_loadu_pd(base + s0);
            return all ? a : _mm512_maskz_expand_pd(mbonded, a);
          }
          return _mm512_mask_i32gather_pd(Zero(), mbonded, vb, base, 8);
        };
        auto store = [&](int k, D8 a) {
          double* base = BF + static_cast<size_t>(k) * bstride;
          if (consecutive) {
            if (all && lanes == 8) {
              _mm512_storeu_pd(base + s0, a);
            } else {
              _mm512_mask_storeu_pd(base + s0, first_n,
                                    all ? a : _mm512_maskz_compress_pd(mbonded, a));
            }
          } else {
            _mm512_mask_i32scatter_pd(base, mbonded, vb, a, 8);
          }
        };
        const D8 kn_a = load(kKnA), ks_a = load(kKsA), kn_i = load(kKnI), ks_j = load(kKsJ);
        const D8 sfn = load(kFn), smt = load(kMt);
        const V8 sfs{load(kFsX), load(kFsY), load(kFsZ)}, smb{load(kMbX), load(kMbY), load(kMbZ)};
        const V8 dth = Mul8(Sub8(wj, wi), vdt);
        const D8 bfn = sfn + kn_a * vn * vdt;
        const V8 bfs = Sub8(ToPlane8(sfs, n, mbonded), Mul8(vs, ks_a * vdt));
        const D8 dtt = Dot8(dth, n);
        const V8 dtb = Sub8(dth, Mul8(n, dtt));
        const D8 bmt = smt - ks_j * dtt;
        const V8 bmb = Sub8(ToPlane8(smb, n, mbonded), Mul8(dtb, kn_i));
        M8 tension = 0, shear_fail = 0;
        if (breakable) {
          const D8 inv_area = load(kInvArea), r_over_i = load(kROverI), r_over_j = load(kROverJ),
                   sigma_c = load(kSigmaC), tau_c = load(kTauC);
          const D8 rsg = sigma_c - bfn * inv_area;
          tension = Le(rsg, Zero()) | Ge(Dot8(bmb, bmb) * (r_over_i * r_over_i), rsg * rsg);
          const D8 rt = tau_c - Abs(bmt) * r_over_j;
          shear_fail = Le(rt, Zero()) | Ge(Dot8(bfs, bfs) * (inv_area * inv_area), rt * rt);
        }
        const M8 intact = mbonded & static_cast<M8>(~(tension | shear_fail));
        const V8 moment = Add8(Mul8(n, bmt), bmb);
        const V8 bnxf = Cross8(n, bfs);
        const V8 bforce = Add8(Mul8(n, -bfn), bfs);
        force = Sel8(intact, Add8(force, bforce), force);
        ti = Sel8(intact, Add8(ti, Sub8(Mul8(bnxf, -li), moment)), ti);
        tj = Sel8(intact, Add8(tj, Add8(Mul8(bnxf, -lj), moment)), tj);
        // The new bond state (stored even when the bond broke: FinishBreaks reads it).
        store(kFn, bfn);
        store(kMt, bmt);
        store(kFsX, bfs.x);
        store(kFsY, bfs.y);
        store(kFsZ, bfs.z);
        store(kMbX, bmb.x);
        store(kMbY, bmb.y);
        store(kMbZ, bmb.z);
        const M8 broke = mbonded & (tension | shear_fail);
        if (broke != 0) {
          for (uint32_t l = 0; l < lanes; ++l) {
            if (!((broke >> l) & 1)) continue;
            const uint32_t b = bond[l];
            bstate_[b] = static_cast<uint8_t>((tension >> l) & 1 ? 1 : 2);
            bbreak_[b] = step_;
            pbond_[kContig ? p0 + l : static_cast<uint32_t>(q[l])] = kNoBond;
            ++newly_broken;
          }
        }
      }
    }
    StoreAos8(out + kAos * col, force);
    StoreAos8(out + kAos * col + 4, ti);
    StoreAos8(out + kAos * col + 8, tj);
    return touching;
  };

  // Both paths compact a chunk's active pairs (balls i, j, pair index in ai, aj, ap, list
  // order; zero-initialised: a lane past the active ones reads a valid index and is masked off)
  // and add their outputs (columns 0 .. na − 1 of `out`) by step (3), ball i's sums in
  // registers over its row (fi, ti_sum of ball row_ball).
  constexpr uint32_t kNone = 0xffffffffu;
  uint32_t row_ball = kNone;
  __m256d fi = _mm256_setzero_pd(), ti_sum = _mm256_setzero_pd();
  alignas(64) int32_t ai[kChunk + 8] = {}, aj[kChunk + 8] = {}, ap[kChunk + 8] = {};
  // cross, act: per pair of the chunk from c0, ball j in another slab; active.
  auto add_in_order = [&](uint32_t c0, uint32_t na, uint64_t cross, uint64_t act) {
    // (3) Additions in list order, as PairPass: ball i's sums, then ball j's (or j's slot:
    // slots in list order, slot + the chunk's cross-slab pairs before it; zeros when the pair
    // does nothing).
    for (uint32_t k = 0; k < na; ++k) {
      const uint32_t pos = static_cast<uint32_t>(ap[k]) - c0;
      const uint32_t i = static_cast<uint32_t>(ai[k]), j = static_cast<uint32_t>(aj[k]);
      if (i != row_ball) {
        // A new row: ball i's sums stay in registers over it (no other pair of the row
        // touches ball i), as in PairPass.
        if (row_ball != kNone) {
          AccStore(acc_f_[row_ball], fi);
          AccStore(acc_t_[row_ball], ti_sum);
        }
        row_ball = i;
        fi = Acc(acc_f_[i]);
        ti_sum = Acc(acc_t_[i]);
      }
      // Componentwise vector adds: the same additions as the Vec3 ones.
      const double* o = out + kAos * k;
      const __m256d force = _mm256_load_pd(o), tj = _mm256_load_pd(o + 8);
      if constexpr (kEnergy) {
        e_fric += ework[0][k];
        e_visc += ework[1][k];
      }
      fi = _mm256_sub_pd(fi, force);
      ti_sum = _mm256_add_pd(ti_sum, _mm256_load_pd(o + 4));
      if ((cross >> pos) & 1) {
        OutJ& oj = cross_out_[slot + __builtin_popcountll(cross & ((uint64_t{1} << pos) - 1))];
        Store3(oj.f, force);
        Store3(oj.t, tj);
      } else {
        AccStore(acc_f_[j], _mm256_add_pd(Acc(acc_f_[j]), force));
        AccStore(acc_t_[j], _mm256_add_pd(Acc(acc_t_[j]), tj));
      }
    }
    for (uint64_t m = cross & ~act; m != 0; m &= m - 1) {
      const uint32_t pos = static_cast<uint32_t>(__builtin_ctzll(m));
      cross_out_[slot + __builtin_popcountll(cross & ((uint64_t{1} << pos) - 1))] = {};
    }
    slot += static_cast<uint32_t>(__builtin_popcountll(cross));
  };
  auto flush_row = [&]() {
    if (row_ball != kNone) {
      AccStore(acc_f_[row_ball], fi);
      AccStore(acc_t_[row_ball], ti_sum);
    }
  };

  if constexpr (kBonds) {
    // The active pairs' bonds (kNoBond: none), beside ai, aj, ap.
    alignas(64) uint32_t ab[kChunk + 8] = {};
    const __m256i iota = _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7);
    for (uint32_t c0 = first; c0 < last; c0 += kChunk) {
      const uint32_t cn = std::min(kChunk, last - c0);
      uint64_t cross = 0, act = 0;  // per pair of the chunk: ball j in another slab; active
      uint32_t na = 0;
      // (1) The active pairs.
      for (uint32_t g = 0; g < cn; g += 8) {
        const uint32_t p0 = c0 + g;
        const uint32_t lanes = std::min(8u, cn - g);
        const M8 mvalid = static_cast<M8>((1u << lanes) - 1);
        // Lanes past the list read pair 0's balls (index 0): harmless, masked off.
        const bool full = lanes == 8;
        const __m256i vi1 = LoadIndices8(pi_.data() + p0, full, mvalid);
        const __m256i vj1 = LoadIndices8(pj_.data() + p0, full, mvalid);
        // The pairs' intact bonds (pbond_ links only those) and cross-slab flags.
        const __m256i vb =
            _mm256_mask_mov_epi32(_mm256_set1_epi32(static_cast<int32_t>(kNoBond)), mvalid,
                                  LoadIndices8(pbond_.data() + p0, full, mvalid));
        alignas(32) uint32_t bond[8];
        _mm256_store_si256(reinterpret_cast<__m256i*>(bond), vb);
        const M8 mbonded =
            _mm256_cmpneq_epi32_mask(vb, _mm256_set1_epi32(static_cast<int32_t>(kNoBond)));
        const uint32_t cross_lanes = CrossLanes(PX + p0, mvalid);
        if (mbonded != 0) {
          // The bond fields of these slots are read in step (2), a chunk later at most: 17
          // streams, more than the hardware prefetcher follows (measured: without this the
          // loads stalled, 10-20 % slower). The line of the group's last slot: with slots
          // consecutive along the list, the group before fetched the line of the first.
          const uint32_t b1 = bond[31 - __builtin_clz(mbonded)];
          for (int k = 0; k < kBondFields; ++k) {
            _mm_prefetch(reinterpret_cast<const char*>(BF + k * bstride + b1), _MM_HINT_T0);
          }
        }
        M8 active = mbonded;
        if (mbonded != mvalid) {
          // The same distance test as `group`'s (the same operations: the same answer).
          alignas(32) int32_t i3[8], j3[8];
          _mm256_store_si256(reinterpret_cast<__m256i*>(i3), _mm256_mullo_epi32(vi1, three));
          _mm256_store_si256(reinterpret_cast<__m256i*>(j3), _mm256_mullo_epi32(vj1, three));
          const bool plain = (_mm256_cmpge_epu32_mask(vi1, last_ball) |
                              _mm256_cmpge_epu32_mask(vj1, last_ball)) == 0;
          const V8 d = Sub8(LoadV8(X, j3, plain), LoadV8(X, i3, plain));
          const D8 rs = _mm512_i32gather_pd(vi1, R, 8) + _mm512_i32gather_pd(vj1, R, 8);
          active |= static_cast<M8>(mvalid & Lt(Dot8(d, d), rs * rs));
          const M8 idle = mvalid & static_cast<M8>(~active);
          if (idle != 0) {
            // Pairs that do nothing: history cleared.
            ZeroContiguousV8(SH + 3 * static_cast<size_t>(p0), idle);
            _mm512_mask_storeu_pd(FN + p0, idle, Zero());
          }
        }
        const __m256i vp = _mm256_add_epi32(_mm256_set1_epi32(static_cast<int32_t>(p0)), iota);
        _mm256_storeu_si256(reinterpret_cast<__m256i*>(ai + na),
                            _mm256_maskz_compress_epi32(active, vi1));
        _mm256_storeu_si256(reinterpret_cast<__m256i*>(aj + na),
                            _mm256_maskz_compress_epi32(active, vj1));
        _mm256_storeu_si256(reinterpret_cast<__m256i*>(ap + na),
                            _mm256_maskz_compress_epi32(active, vp));
        _mm256_storeu_si256(reinterpret_cast<__m256i*>(ab + na),
                            _mm256_maskz_compress_epi32(active, vb));
        na += static_cast<uint32_t>(__builtin_popcount(active));
        act |= uint64_t{active} << g;
        cross |= uint64_t{cross_lanes} << g;
      }
      // (2) Groups of eight active pairs.
      for (uint32_t k = 0; k < na; k += 8) {
        const uint32_t lanes = std::min(8u, na - k);
        const M8 mvalid = static_cast<M8>((1u << lanes) - 1);
        const __m256i vi1 = _mm256_load_si256(reinterpret_cast<const __m256i*>(ai + k));
        const __m256i vj1 = _mm256_load_si256(reinterpret_cast<const __m256i*>(aj + k));
        const __m256i vb = _mm256_load_si256(reinterpret_cast<const __m256i*>(ab + k));
        const M8 mbonded =
            mvalid & _mm256_cmpneq_epi32_mask(vb, _mm256_set1_epi32(static_cast<int32_t>(kNoBond)));
        const uint32_t p0 = static_cast<uint32_t>(ap[k]);
        if (static_cast<uint32_t>(ap[k + lanes - 1]) - p0 == lanes - 1) {
          group.template operator()<true>(p0, nullptr, lanes, mvalid, vi1, vj1, mbonded, ab + k, k);
        } else {
          group.template operator()<false>(0, ap + k, lanes, mvalid, vi1, vj1, mbonded, ab + k, k);
        }
      }
      add_in_order(c0, na, cross, act);
    }
    flush_row();
  } else {
    // Contact-only, chunks of kChunk consecutive pairs in three steps (the bonded pass's
    // outline, without its bond fields, and without recomputing the geometry). (1) Per group of
    // eight consecutive pairs the distance test (the same operations as `group`'s); the
    // touching pairs' balls, pair index, d, |d|², r_i, r_j compacted in list order into the
    // chunk's buffers (vcompress into a register, then a plain store). (2) Groups of eight
    // touching pairs: the contact law from the buffers (the operations of `group` after the
    // test, on every lane), the new history and the outputs to dense buffers. Then per group of
    // (1) the history of its eight pairs by contiguous stores, expanded from the dense buffers
    // (zeros where a pair does not touch: the clearing). (3) The outputs added in list order
    // over the touching pairs, ball i's sums in registers over its row.
    // Per touching pair: d, |d|², r_i, r_j (step 1), the new shear spring and elastic normal
    // force (step 2).
    alignas(64) double dense[10][kChunk + 8] = {};
    double *const adx = dense[0], *const ady = dense[1], *const adz = dense[2],
                  *const ad2 = dense[3], *const ari = dense[4], *const arj = dense[5];
    double *const hx = dense[6], *const hy = dense[7], *const hz = dense[8], *const hn = dense[9];
    uint32_t gstart[kChunk / 8];  // per group of step 1: its first touching pair
    const __m256i iota = _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7);
    // Ball i's records of eight lanes (balls vi1, i3 = 3 vi1): as `group`'s load_i, the 16
    // doubles from the first lane's record when the lanes' balls lie within four of it.
    struct BallI {
      bool window;
      size_t off;  // 3 i0
      __m512i ix, iy, iz;
    };
    auto ball_i = [&](__m256i vi1, M8 mvalid) -> BallI {
      const uint32_t i0 = static_cast<uint32_t>(_mm256_cvtsi256_si32(vi1));
      const __m256i di = _mm256_sub_epi32(vi1, _mm256_set1_epi32(static_cast<int32_t>(i0)));
      BallI b;
      b.window = _mm256_mask_cmpgt_epu32_mask(mvalid, di, _mm256_set1_epi32(4)) == 0 &&
                 size_t{i0} + 6 <= nball;
      b.off = 3 * static_cast<size_t>(i0);
      const __m512i d64 = _mm512_cvtepu32_epi64(_mm256_maskz_mov_epi32(mvalid, di));
      b.ix = _mm512_add_epi64(_mm512_slli_epi64(d64, 1), d64);
      b.iy = _mm512_add_epi64(b.ix, _mm512_set1_epi64(1));
      b.iz = _mm512_add_epi64(b.ix, _mm512_set1_epi64(2));
      return b;
    };
    auto load_i = [&](const BallI& b, const double* base, const int32_t i3[8], bool plain) -> V8 {
      if (!b.window) return LoadV8(base, i3, plain);
      const double* w = base + b.off;
      const D8 lo = _mm512_loadu_pd(w), hi = _mm512_loadu_pd(w + 8);
      return {_mm512_permutex2var_pd(lo, b.ix, hi), _mm512_permutex2var_pd(lo, b.iy, hi),
              _mm512_permutex2var_pd(lo, b.iz, hi)};
    };
    for (uint32_t c0 = first; c0 < last; c0 += kChunk) {
      const uint32_t cn = std::min(kChunk, last - c0);
      uint64_t cross = 0, act = 0;  // per pair of the chunk: ball j in another slab; touching
      uint32_t na = 0;
      // (1) The touching pairs.
      for (uint32_t g = 0; g < cn; g += 8) {
        const uint32_t p0 = c0 + g;
        const uint32_t lanes = std::min(8u, cn - g);
        const M8 mvalid = static_cast<M8>((1u << lanes) - 1);
        // Lanes past the list read pair 0's balls (index 0): harmless, masked off.
        const bool full = lanes == 8;
        const __m256i vi1 = LoadIndices8(pi_.data() + p0, full, mvalid);
        const __m256i vj1 = LoadIndices8(pj_.data() + p0, full, mvalid);
        const uint32_t cross_lanes = CrossLanes(PX + p0, mvalid);
        // The group's pair constants and shear springs are read in step (2) by a load per
        // touching pair (misses that stalled step 2 without these).
        for (int c = 0; c < 4; ++c) {
          _mm_prefetch(reinterpret_cast<const char*>(PC + 4 * static_cast<size_t>(p0) + 8 * c),
                       _MM_HINT_T0);
        }
        for (int c = 0; c < 3; ++c) {
          _mm_prefetch(reinterpret_cast<const char*>(SH + 3 * static_cast<size_t>(p0) + 8 * c),
                       _MM_HINT_T0);
        }
        alignas(32) int32_t i3[8], j3[8];
        _mm256_store_si256(reinterpret_cast<__m256i*>(i3), _mm256_mullo_epi32(vi1, three));
        _mm256_store_si256(reinterpret_cast<__m256i*>(j3), _mm256_mullo_epi32(vj1, three));
        const bool plain = (_mm256_cmpge_epu32_mask(vi1, last_ball) |
                            _mm256_cmpge_epu32_mask(vj1, last_ball)) == 0;
        const BallI bi = ball_i(vi1, mvalid);
        const V8 xi = load_i(bi, X, i3, plain), xj = LoadV8(X, j3, plain);
        const D8 ri = _mm512_i32gather_pd(vi1, R, 8), rj = _mm512_i32gather_pd(vj1, R, 8);
        const V8 d = Sub8(xj, xi);
        const D8 rs = ri + rj;
        const D8 dist2 = Dot8(d, d);
        const M8 touching = mvalid & Lt(dist2, rs * rs);
        const __m256i vp = _mm256_add_epi32(_mm256_set1_epi32(static_cast<int32_t>(p0)), iota);
        const uint32_t nt = static_cast<uint32_t>(__builtin_popcount(touching));
        _mm256_storeu_si256(reinterpret_cast<__m256i*>(ai + na),
                            _mm256_maskz_compress_epi32(touching, vi1));
        _mm256_storeu_si256(reinterpret_cast<__m256i*>(aj + na),
                            _mm256_maskz_compress_epi32(touching, vj1));
        _mm256_storeu_si256(reinterpret_cast<__m256i*>(ap + na),
                            _mm256_maskz_compress_epi32(touching, vp));
        _mm512_storeu_pd(adx + na, _mm512_maskz_compress_pd(touching, d.x));
        _mm512_storeu_pd(ady + na, _mm512_maskz_compress_pd(touching, d.y));
        _mm512_storeu_pd(adz + na, _mm512_maskz_compress_pd(touching, d.z));
        _mm512_storeu_pd(ad2 + na, _mm512_maskz_compress_pd(touching, dist2));
        _mm512_storeu_pd(ari + na, _mm512_maskz_compress_pd(touching, ri));
        _mm512_storeu_pd(arj + na, _mm512_maskz_compress_pd(touching, rj));
        gstart[g / 8] = na;
        na += nt;
        act |= uint64_t{touching} << g;
        cross |= uint64_t{cross_lanes} << g;
      }
      // (2) Groups of eight touching pairs: the contact law, as `group` after its test.
      for (uint32_t k = 0; k < na; k += 8) {
        const uint32_t lanes = std::min(8u, na - k);
        const M8 mvalid = static_cast<M8>((1u << lanes) - 1);
        const __m256i vi1 = _mm256_load_si256(reinterpret_cast<const __m256i*>(ai + k));
        const __m256i vj1 = _mm256_load_si256(reinterpret_cast<const __m256i*>(aj + k));
        const __m256i vq = _mm256_load_si256(reinterpret_cast<const __m256i*>(ap + k));
        alignas(32) int32_t i3[8], j3[8];
        _mm256_store_si256(reinterpret_cast<__m256i*>(i3), _mm256_mullo_epi32(vi1, three));
        _mm256_store_si256(reinterpret_cast<__m256i*>(j3), _mm256_mullo_epi32(vj1, three));
        const bool plain = (_mm256_cmpge_epu32_mask(vi1, last_ball) |
                            _mm256_cmpge_epu32_mask(vj1, last_ball)) == 0;
        const BallI bi = ball_i(vi1, mvalid);
        const V8 d{_mm512_load_pd(adx + k), _mm512_load_pd(ady + k), _mm512_load_pd(adz + k)};
        const D8 dist2 = _mm512_load_pd(ad2 + k);
        const D8 ri = _mm512_load_pd(ari + k), rj = _mm512_load_pd(arj + k);
        const D8 rs = ri + rj;
        const D8 dist = _mm512_sqrt_pd(dist2);
        const V8 n = Mul8(d, Splat(1.0) / dist);
        const D8 delta = rs - dist;
        const D8 li = ri - half * delta, lj = rj - half * delta;
        const V8 vi = load_i(bi, V, i3, plain), vj = LoadV8(V, j3, plain);
        const V8 wi = load_i(bi, W, i3, plain), wj = LoadV8(W, j3, plain);
        const V8 vrel = Sub8(Sub8(vj, Cross8(wj, Mul8(n, lj))), Add8(vi, Cross8(wi, Mul8(n, li))));
        const D8 vn = Dot8(vrel, n);
        const V8 vs = Sub8(vrel, Mul8(n, vn));
        // k_n, k_s, c_n, c_s and the shear spring of the lanes' pairs (a record load each).
        // (The lanes' pair indices from the vector: scalar loads of the buffer just stored by
        // vector stores would wait for those to retire.)
        alignas(32) int32_t q[8];
        _mm256_store_si256(reinterpret_cast<__m256i*>(q), vq);
        const double* pc_rec[8];
        const double* sh_rec[8];
        for (int l = 0; l < 8; ++l) {
          pc_rec[l] = PC + 4 * static_cast<size_t>(q[l]);
          sh_rec[l] = SH + 3 * static_cast<size_t>(q[l]);
        }
        D8 kn, ks, cnv, csv;
        LoadRecords4<true>(pc_rec, true, kn, ks, cnv, csv);
        V8 shear;
        D8 unused;
        LoadRecords4<false>(sh_rec, _mm256_cmpge_epu32_mask(vq, last_pair) == 0, shear.x, shear.y,
                            shear.z, unused);
        const D8 fne = kn * delta;
        V8 fs = Sub8(ToPlane8(shear, n, mvalid), Mul8(vs, ks * vdt));
        const D8 lim = vmu * fne;
        const D8 fs2 = Dot8(fs, fs);
        const M8 sliding = Gt(fs2, lim * lim);
        const M8 slide_t = mvalid & sliding;
        if (slide_t != 0) {
          const D8 fs_mag = _mm512_sqrt_pd(fs2);
          if constexpr (kEnergy) {
            const D8 fric = (fs_mag - lim) * (fs_mag + lim + ks * vdt * Dot8(vs, fs) / fs_mag) /
                            (Splat(2) * ks);
            _mm512_store_pd(&ework[0][k], SelZ(slide_t, fric));
          }
          fs = Sel8(sliding, Mul8(fs, lim / fs_mag), fs);
        } else if constexpr (kEnergy) {
          _mm512_store_pd(&ework[0][k], Zero());
        }
        if constexpr (kEnergy) {
          const D8 visc =
              (cnv * vn * vn + SelZ(static_cast<M8>(~sliding), csv * Dot8(vs, vs))) * vdt;
          _mm512_store_pd(&ework[1][k], visc);
        }
        const V8 fs_total = Sel8(sliding, fs, Sub8(fs, Mul8(vs, csv)));
        const D8 fn_total = fne - cnv * vn;
        const V8 nxf = Cross8(n, fs_total);
        StoreAos8(out + kAos * k, Add8(Mul8(n, fn_total), fs_total));
        StoreAos8(out + kAos * k + 4, Mul8(nxf, -li));
        StoreAos8(out + kAos * k + 8, Mul8(nxf, -lj));
        _mm512_store_pd(hx + k, fs.x);
        _mm512_store_pd(hy + k, fs.y);
        _mm512_store_pd(hz + k, fs.z);
        _mm512_store_pd(hn + k, fne);
      }
      // The history of the chunk's pairs, group by group of (1).
      for (uint32_t g = 0; g < cn; g += 8) {
        const uint32_t p0 = c0 + g;
        const uint32_t lanes = std::min(8u, cn - g);
        const M8 touching = static_cast<M8>(act >> g);
        const uint32_t o = gstart[g / 8];
        // Dense pairs o .. o + 7 from the two aligned vectors that hold them (a load of each as
        // it was stored: forwarded), expanded to the group's touching lanes.
        const uint32_t ob = o & ~7u;
        const __m512i sh =
            _mm512_add_epi64(_mm512_setr_epi64(0, 1, 2, 3, 4, 5, 6, 7), _mm512_set1_epi64(o & 7));
        auto take = [&](const double* buf) -> D8 {
          return _mm512_maskz_expand_pd(
              touching,
              _mm512_permutex2var_pd(_mm512_load_pd(buf + ob), sh, _mm512_load_pd(buf + ob + 8)));
        };
        StoreContiguousV8(SH + 3 * static_cast<size_t>(p0), 3 * lanes,
                          V8{take(hx), take(hy), take(hz)});
        _mm512_mask_storeu_pd(FN + p0, static_cast<M8>((1u << lanes) - 1), take(hn));
      }
      add_in_order(c0, na, cross, act);
    }
    flush_row();
  }
  if constexpr (kEnergy) {
    block_sums_[2 * sl] = e_fric;
    block_sums_[2 * sl + 1] = e_visc;
  }
  return newly_broken;
}
template int64_t Engine::PairSlabAvx512<true, false>(size_t, double, double, bool);
template int64_t Engine::PairSlabAvx512<true, true>(size_t, double, double, bool);
template int64_t Engine::PairSlabAvx512<false, false>(size_t, double, double, bool);
template int64_t Engine::PairSlabAvx512<false, true>(size_t, double, double, bool);

}  // namespace ct2dem::dem

#pragma GCC diagnostic pop
#pragma GCC pop_options
#endif  // x86-64 with GCC
