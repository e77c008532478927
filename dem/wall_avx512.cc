/// @file The linear model's plane-wall contacts in AVX-512 (Engine::PlaneWallBlockAvx512),
/// eight entries of a wall's list per instruction. Chosen at run time (WallPass in
/// dem/engine.cc: the CPU has AVX-512, CT2DEM_DEM_SIMD is not "0" or "avx2", the scene tracks
/// no energy; no -march flag: the binary runs on any x86-64). The entries of a list are
/// independent (one ball each, each ball at most once), so the scalar pass is a chain of
/// latency per entry (divides, square roots: bench/dem/RESULTS.md, session 9) that eight lanes
/// run side by side. The same IEEE operations per entry in the same order as WallPass's scalar
/// loop, so the two give bit-identical results (no FMA: ct2dem_dem is compiled with
/// -ffp-contract=off; a select picks the value the scalar branch computes and never adds a
/// zero the scalar code does not add; a ball's sums get the one addition per wall the scalar
/// loop makes, the wall's force sum stays WallPass's serial sum over the list afterwards).
/// The small vector helpers repeat those of dem/pair_avx512.cc (each file keeps its own in an
/// unnamed namespace).

#include "dem/engine.h"

#if defined(__x86_64__) && defined(__GNUC__)
#include <immintrin.h>

#include <algorithm>
#include <array>
#include <cstdint>

#pragma GCC push_options
#pragma GCC target("avx512f,avx512dq,avx512vl,avx512bw")
// GCC 12 warns about the undefined first operand some AVX-512 intrinsics pass to their
// builtins (a header false positive, not this file's code).
#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wmaybe-uninitialized"
#pragma GCC diagnostic ignored "-Wuninitialized"

#include "dem/avx512_ops.h"

namespace ct2dem::dem {
namespace {

// !(a <= b): true for NaN, as the scalar `if (delta <= 0) continue;` lets a NaN through.
inline M8 NotLe(D8 a, D8 b) { return _mm512_cmp_pd_mask(a, b, _CMP_NLE_UQ); }

// The Vec3 records base[3 idx[l] .. + 2] of eight lanes as x, y, z vectors: a 4-double load
// per lane (plain when every record has another after it in the array, `plain`; otherwise
// masked to three doubles) and a transpose.
inline V8 GatherV8(const double* base, const uint32_t idx[8], bool plain) {
  D8 z[4];
  for (int l = 0; l < 4; ++l) {
    const double* a = base + 3 * static_cast<size_t>(idx[l]);
    const double* b = base + 3 * static_cast<size_t>(idx[l + 4]);
    const __m256d lo = plain ? _mm256_loadu_pd(a) : _mm256_maskz_loadu_pd(0x7, a);
    const __m256d hi = plain ? _mm256_loadu_pd(b) : _mm256_maskz_loadu_pd(0x7, b);
    z[l] = _mm512_insertf64x4(_mm512_castpd256_pd512(lo), hi, 1);
  }
  // t0 = [r0.x r1.x r0.z r1.z | r4.x r5.x r4.z r5.z], t1 with y (and the unused fourth).
  const D8 t0 = _mm512_unpacklo_pd(z[0], z[1]), t1 = _mm512_unpackhi_pd(z[0], z[1]);
  const D8 t2 = _mm512_unpacklo_pd(z[2], z[3]), t3 = _mm512_unpackhi_pd(z[2], z[3]);
  const __m512i lo = Idx(0, 1, 8, 9, 4, 5, 12, 13), hi = Idx(2, 3, 10, 11, 6, 7, 14, 15);
  return {_mm512_permutex2var_pd(t0, lo, t2), _mm512_permutex2var_pd(t1, lo, t3),
          _mm512_permutex2var_pd(t0, hi, t2)};
}
// An accumulator (Engine::Vec3A: x, y, z padded to 32 bytes, aligned) plus one record of four
// doubles (the fourth lands in the padding, never read as a force). A template so that only a
// padded record compiles.
template <typename Padded>
inline void AccAdd(Padded& a, __m256d v) {
  static_assert(sizeof(Padded) == 4 * sizeof(double) && alignof(Padded) == 32);
  _mm256_store_pd(&a.x, _mm256_add_pd(_mm256_load_pd(&a.x), v));
}

}  // namespace

void Engine::PlaneWallBlockAvx512(WallList& list, size_t b, size_t e, const PlaneWall& wall,
                                  double mu, double dt) {
  static_assert(sizeof(Vec3) == 3 * sizeof(double) && sizeof(std::array<double, 4>) == 32);
  const double* X = &x_.data()->x;
  const double* V = &v_.data()->x;
  const double* W = &w_.data()->x;
  const double* R = r_.data();
  double* SH = &list.shear.data()->x;
  double* FO = &list.force.data()->x;
  const double* LC = list.linear.data()->data();
  const uint32_t* ball = list.ball.data();
  // A 4-double load of a ball's record stays inside its array below this index.
  const size_t nball = std::min({x_.size(), v_.size(), w_.size()});
  const V8 n{Splat(wall.normal.x), Splat(wall.normal.y), Splat(wall.normal.z)};
  const V8 pt{Splat(wall.point.x), Splat(wall.point.y), Splat(wall.point.z)};
  const V8 vw{Splat(wall.velocity.x), Splat(wall.velocity.y), Splat(wall.velocity.z)};
  const D8 vdt = Splat(dt), vmu = Splat(mu), sign_bit = Splat(-0.0);
  for (size_t k0 = b; k0 < e; k0 += 8) {
    const uint32_t lanes = static_cast<uint32_t>(std::min<size_t>(8, e - k0));
    const M8 valid = static_cast<M8>((1u << lanes) - 1);
    // The lanes' balls: one vector load (masked for the last group: nothing read past the
    // list), kept in memory for the per-lane records (the first version stored idx with scalar
    // stores and loaded it as a vector: the store forwarding failed, 11 % of its samples).
    const __m256i vi = lanes == 8 ? _mm256_loadu_si256(reinterpret_cast<const __m256i*>(ball + k0))
                                  : _mm256_maskz_loadu_epi32(valid, ball + k0);
    alignas(32) uint32_t idx[8];
    _mm256_store_si256(reinterpret_cast<__m256i*>(idx), vi);
    // The list is in ball order: its last valid lane holds the group's largest index.
    const bool plain = size_t{ball[k0 + lanes - 1]} + 1 < nball;
    const V8 x = GatherV8(X, idx, plain);
    const D8 r = _mm512_i32gather_pd(vi, R, 8);
    // d = Dot(x − point, normal), delta = r − d.
    const D8 d = Dot8(Sub8(x, pt), n);
    const D8 delta = r - d;
    const M8 touch = valid & NotLe(delta, Zero());
    const uint32_t n3 = 3 * lanes;
    if (touch == 0) {
      // No contact in the group: shear, force, fn, fe cleared (ks kept, as the scalar loop).
      const V8 zero{Zero(), Zero(), Zero()};
      StoreContiguousV8(SH + 3 * k0, n3, zero);
      StoreContiguousV8(FO + 3 * k0, n3, zero);
      _mm512_mask_storeu_pd(list.fn.data() + k0, valid, Zero());
      _mm512_mask_storeu_pd(list.fe.data() + k0, valid, Zero());
      continue;
    }
    // arm = −d n; vrel = v + ω × arm − v_wall; vn, vs.
    const V8 arm = Mul8(n, _mm512_xor_pd(d, sign_bit));
    const V8 vel = GatherV8(V, idx, plain), omega = GatherV8(W, idx, plain);
    const V8 vrel = Sub8(Add8(vel, Cross8(omega, arm)), vw);
    const D8 vn = Dot8(vrel, n);
    const V8 vs = Sub8(vrel, Mul8(n, vn));
    D8 kn, ks, cn, cs;
    LoadContiguous4(LC + 4 * k0, 4 * lanes, kn, ks, cn, cs);
    const D8 fne = kn * delta;
    const V8 shear = LoadContiguousV8(SH + 3 * k0, n3);
    V8 fs = Sub8(ToPlane8(shear, n, touch), Mul8(vs, ks * vdt));
    const D8 lim = vmu * fne;
    const D8 fs_mag = _mm512_sqrt_pd(Dot8(fs, fs));
    const M8 sliding = Gt(fs_mag, lim);
    if ((sliding & touch) != 0) {
      fs = Sel8(sliding, SelZ8(Gt(fs_mag, Zero()), Mul8(fs, lim / fs_mag)), fs);
    }
    const V8 fs_total = Sel8(sliding, fs, Sub8(fs, Mul8(vs, cs)));
    const D8 fn_total = fne - cn * vn;
    const V8 force = Add8(Mul8(n, fn_total), fs_total);
    const V8 torque = Cross8(arm, fs_total);
    // The lanes out of contact store zeros (the scalar `continue` branch), ks only in contact.
    StoreContiguousV8(SH + 3 * k0, n3, SelZ8(touch, fs));
    StoreContiguousV8(FO + 3 * k0, n3, SelZ8(touch, force));
    _mm512_mask_storeu_pd(list.fn.data() + k0, valid, SelZ(touch, fn_total));
    _mm512_mask_storeu_pd(list.fe.data() + k0, valid, SelZ(touch, fne));
    _mm512_mask_storeu_pd(list.ks.data() + k0, touch, ks);
    __m256d fr[8], tr[8];
    ToRecords4(force, fr);
    ToRecords4(torque, tr);
    for (uint32_t l = 0; l < lanes; ++l) {
      if (((touch >> l) & 1) == 0) continue;
      AccAdd(acc_f_[idx[l]], fr[l]);
      AccAdd(acc_t_[idx[l]], tr[l]);
    }
  }
}

}  // namespace ct2dem::dem

#pragma GCC diagnostic pop
#pragma GCC pop_options
#else
namespace ct2dem::dem {
void Engine::PlaneWallBlockAvx512(WallList&, size_t, size_t, const PlaneWall&, double, double) {}
}  // namespace ct2dem::dem
#endif
