#include "shape/grain_fit.h"

#include <fmt/format.h>

#include <Eigen/Dense>
#include <algorithm>
#include <ctime>
#if defined(__GLIBC__)
#include <malloc.h>
#endif
#include <cmath>
#include <cstdlib>
#include <memory>
#include <numbers>
#include <string_view>
#include <utility>
#if defined(__x86_64__)
#include <immintrin.h>
#define CT2DEM_SHAPE_X86 1
#else
#define CT2DEM_SHAPE_X86 0
#endif

#include "core/error.h"
#include "core/log.h"
#include "core/sh_basis.h"
#include "shape/descriptors.h"
#include "shape/mesh.h"

namespace ct2dem::shape {

void FitOptions::Validate() const {
  if (degree < 0 || degree > 150) {
    throw InvalidArgument(fmt::format("shape: --degree {} is outside 0..150", degree));
  }
  if (!(target_error >= 0) || !std::isfinite(target_error)) {
    throw InvalidArgument(fmt::format("shape: --target-error {} must be ≥ 0 voxels", target_error));
  }
  if (max_degree < 1 || max_degree > 150) {
    throw InvalidArgument(fmt::format("shape: --max-degree {} is outside 1..150", max_degree));
  }
  if (rings < 0 || rings > 1000) {
    throw InvalidArgument(fmt::format("shape: --rings {} is outside 0..1000", rings));
  }
  if (mesh_level < 0 || mesh_level > 7) {
    throw InvalidArgument(fmt::format("shape: --mesh-level {} is outside 0..7", mesh_level));
  }
  if (hull_level < 0 || hull_level > 7) {
    throw InvalidArgument(fmt::format("shape: --hull-level {} is outside 0..7", hull_level));
  }
  if (!(gray_blur >= 0 && gray_blur <= 5.0)) {
    throw InvalidArgument(fmt::format("shape: --gray-blur {} is outside 0..5 voxels", gray_blur));
  }
  if (!(smoothing >= 0.3 && smoothing <= 3.0)) {
    throw InvalidArgument(fmt::format("shape: --smoothing {} is outside 0.3..3 voxels", smoothing));
  }
}

Json FitOptions::ToJson() const {
  Json j = Json::MakeObject();
  j["degree"] = degree;
  j["target_error"] = target_error;
  j["max_degree"] = max_degree;
  j["rings"] = rings;
  j["mesh_level"] = mesh_level;
  j["hull_level"] = hull_level;
  j["smoothing"] = smoothing;
  j["gray_blur"] = gray_blur;
  j["check_self_intersection"] = check_self_intersection;
  return j;
}

int FitOptions::RingsFor(int l) const {
  // Oversampling by 1.5 keeps the aliasing of unresolved (voxel-scale) detail into the fitted
  // degrees small at a moderate ray count (see bench/shape/RESULTS.md).
  if (rings > 0) return std::max(rings, l + 1);
  return std::max(l + 1, (3 * (l + 1) + 1) / 2);
}

int BoxMargin(const FitOptions& options) {
  return static_cast<int>(std::ceil(3.0 * options.smoothing)) + 2;
}

void KeepFreedMemoryForReuse() {
#if defined(__GLIBC__)
  mallopt(M_MMAP_THRESHOLD, 256 << 20);
  mallopt(M_TRIM_THRESHOLD, 1 << 30);
#endif
}

const ShTransform& TransformCache::Get(int degree, int n_theta, bool second) {
  std::lock_guard lock(mutex_);
  auto& slot = cache_[{degree, n_theta, second ? 1 : 0}];
  if (!slot) slot = std::make_unique<ShTransform>(degree, n_theta, second);
  return *slot;
}

void PrincipalFrame(const std::vector<std::array<double, 3>>& points,
                    std::array<double, 3>& centroid, std::array<double, 9>& rotation,
                    std::array<double, 3>& variances) {
  Eigen::Vector3d mean = Eigen::Vector3d::Zero();
  for (const auto& p : points) mean += Eigen::Vector3d(p[0], p[1], p[2]);
  mean /= static_cast<double>(points.size());
  // The six distinct sums of d dᵀ (d_i d_j = d_j d_i exactly: the matrix is the one the full
  // outer product gave).
  double c00 = 0, c01 = 0, c02 = 0, c11 = 0, c12 = 0, c22 = 0;
  for (const auto& p : points) {
    const double d0 = p[0] - mean(0), d1 = p[1] - mean(1), d2 = p[2] - mean(2);
    c00 += d0 * d0;
    c01 += d0 * d1;
    c02 += d0 * d2;
    c11 += d1 * d1;
    c12 += d1 * d2;
    c22 += d2 * d2;
  }
  Eigen::Matrix3d cov;
  cov << c00, c01, c02, c01, c11, c12, c02, c12, c22;
  cov /= static_cast<double>(points.size());
  Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> eig(cov);
  Eigen::Matrix3d axes;
  for (int k = 0; k < 3; ++k) {
    axes.col(k) = eig.eigenvectors().col(2 - k);  // ascending → longest first
    variances[static_cast<size_t>(k)] = std::max(eig.eigenvalues()(2 - k), 0.0);
  }
  const double scale = std::sqrt(std::max(variances[0], 1e-300));
  // Third moments along the first two axes, in one pass over the points (each sum in the same
  // order as alone; flipping axis 0 below does not change axis 1's).
  double thirds[2] = {0, 0};
  for (const auto& p : points) {
    const Eigen::Vector3d q = Eigen::Vector3d(p[0], p[1], p[2]) - mean;
    const double d0 = q.dot(axes.col(0)), d1 = q.dot(axes.col(1));
    thirds[0] += d0 * d0 * d0;
    thirds[1] += d1 * d1 * d1;
  }
  for (int k = 0; k < 2; ++k) {
    double third = thirds[k];
    third /= static_cast<double>(points.size()) * scale * scale * scale;
    bool flip;
    if (std::abs(third) > 1e-9) {
      flip = third < 0;
    } else {
      Eigen::Index i_max;
      axes.col(k).cwiseAbs().maxCoeff(&i_max);
      flip = axes(i_max, k) < 0;
    }
    if (flip) axes.col(k) = -axes.col(k);
  }
  axes.col(2) = axes.col(0).cross(axes.col(1));
  for (int r = 0; r < 3; ++r) {
    centroid[static_cast<size_t>(r)] = mean(r);
    for (int c = 0; c < 3; ++c) rotation[static_cast<size_t>(r * 3 + c)] = axes(r, c);
  }
}

namespace {

constexpr float kOutside = -0.5f;

// The AVX2 loops of FitGrain (the same values as the scalar ones) when the CPU has AVX2, unless
// CT2DEM_SHAPE_SIMD=0 asks for the scalar ones (for comparing them; tests do).
bool UseSimd() {
#if CT2DEM_SHAPE_X86
  static const bool avx2 = __builtin_cpu_supports("avx2");
  const char* want = std::getenv("CT2DEM_SHAPE_SIMD");
  return avx2 && !(want && std::string_view(want) == "0");
#else
  return false;
#endif
}

// Leaves new elements uninitialised (vector::resize would zero them): the field and the blur's
// scratch are written whole before they are read, and zeroing them was ~1 % of the command.
template <typename T>
struct UninitialisedAllocator : std::allocator<T> {
  template <typename U>
  struct rebind {
    using other = UninitialisedAllocator<U>;
  };
  UninitialisedAllocator() = default;
  template <typename U>
  explicit UninitialisedAllocator(const UninitialisedAllocator<U>&) noexcept {}
  template <typename U>
  void construct(U* p) noexcept {
    ::new (static_cast<void*>(p)) U;
  }
  template <typename U, typename... A>
  void construct(U* p, A&&... a) {
    ::new (static_cast<void*>(p)) U(std::forward<A>(a)...);
  }
};
using FloatBuffer = std::vector<float, UninitialisedAllocator<float>>;

struct Field {
  int64_t nx, ny, nz;
  FloatBuffer v;
  float At(int64_t x, int64_t y, int64_t z) const {
    return v[static_cast<size_t>((z * ny + y) * nx + x)];
  }
  // Trilinear interpolation; kOutside beyond the box.
  float Sample(double x, double y, double z) const {
    if (!(x >= 0 && y >= 0 && z >= 0 && x <= nx - 1 && y <= ny - 1 && z <= nz - 1)) return kOutside;
    const int64_t x0 = std::min<int64_t>(static_cast<int64_t>(x), nx - 2 < 0 ? 0 : nx - 2);
    const int64_t y0 = std::min<int64_t>(static_cast<int64_t>(y), ny - 2 < 0 ? 0 : ny - 2);
    const int64_t z0 = std::min<int64_t>(static_cast<int64_t>(z), nz - 2 < 0 ? 0 : nz - 2);
    const float fx = static_cast<float>(x - x0), fy = static_cast<float>(y - y0),
                fz = static_cast<float>(z - z0);
    const size_t sx = nx > 1 ? 1 : 0, sy = ny > 1 ? static_cast<size_t>(nx) : 0,
                 sz = nz > 1 ? static_cast<size_t>(nx * ny) : 0;
    const float* p = v.data() + static_cast<size_t>((z0 * ny + y0) * nx + x0);
    const float c00 = p[0] + fx * (p[sx] - p[0]);
    const float c10 = p[sy] + fx * (p[sy + sx] - p[sy]);
    const float c01 = p[sz] + fx * (p[sz + sx] - p[sz]);
    const float c11 = p[sz + sy] + fx * (p[sz + sy + sx] - p[sz + sy]);
    const float c0 = c00 + fy * (c10 - c00), c1 = c01 + fy * (c11 - c01);
    return c0 + fz * (c1 - c0);
  }
};

#if CT2DEM_SHAPE_X86
#pragma GCC push_options
#pragma GCC target("avx2")
// Lanes 0–3: base[stride · ray[l] + off].
inline __m256d Gather4(const double* base, size_t stride, size_t off, const size_t ray[4]) {
  return _mm256_setr_pd(base[stride * ray[0] + off], base[stride * ray[1] + off],
                        base[stride * ray[2] + off], base[stride * ray[3] + off]);
}

// 32-bit lane masks to 64-bit ones.
inline __m256d To64(__m128i m) { return _mm256_castsi256_pd(_mm256_cvtepi32_epi64(m)); }

// Field::Sample at four points (x, y, z of lanes 0–3): the same float and double operations lane
// by lane (no FMA: the target is AVX2 without it, and -ffp-contract is off in ISO C++ anyway),
// so the same values; the eight corners are gathered. Lanes outside the box read voxel 0 and
// give kOutside.
__attribute__((always_inline)) inline __m128 SampleFour(const Field& f, __m256d x, __m256d y,
                                                        __m256d z) {
  const __m256d zero = _mm256_setzero_pd();
  __m256d in =
      _mm256_and_pd(_mm256_cmp_pd(x, zero, _CMP_GE_OQ), _mm256_cmp_pd(y, zero, _CMP_GE_OQ));
  in = _mm256_and_pd(in, _mm256_cmp_pd(z, zero, _CMP_GE_OQ));
  in = _mm256_and_pd(in,
                     _mm256_cmp_pd(x, _mm256_set1_pd(static_cast<double>(f.nx - 1)), _CMP_LE_OQ));
  in = _mm256_and_pd(in,
                     _mm256_cmp_pd(y, _mm256_set1_pd(static_cast<double>(f.ny - 1)), _CMP_LE_OQ));
  in = _mm256_and_pd(in,
                     _mm256_cmp_pd(z, _mm256_set1_pd(static_cast<double>(f.nz - 1)), _CMP_LE_OQ));
  x = _mm256_and_pd(x, in);  // 0 in the lanes outside (their result is replaced below)
  y = _mm256_and_pd(y, in);
  z = _mm256_and_pd(z, in);
  auto corner = [](__m256d c, int64_t n) {
    return _mm_min_epi32(_mm256_cvttpd_epi32(c),
                         _mm_set1_epi32(static_cast<int>(n - 2 < 0 ? 0 : n - 2)));
  };
  const __m128i x0 = corner(x, f.nx), y0 = corner(y, f.ny), z0 = corner(z, f.nz);
  const __m128 fx = _mm256_cvtpd_ps(_mm256_sub_pd(x, _mm256_cvtepi32_pd(x0)));
  const __m128 fy = _mm256_cvtpd_ps(_mm256_sub_pd(y, _mm256_cvtepi32_pd(y0)));
  const __m128 fz = _mm256_cvtpd_ps(_mm256_sub_pd(z, _mm256_cvtepi32_pd(z0)));
  const __m128i nx = _mm_set1_epi32(static_cast<int>(f.nx)),
                ny = _mm_set1_epi32(static_cast<int>(f.ny));
  const __m128i k =
      _mm_add_epi32(_mm_mullo_epi32(_mm_add_epi32(_mm_mullo_epi32(z0, ny), y0), nx), x0);
  const int sx = f.nx > 1 ? 1 : 0, sy = f.ny > 1 ? static_cast<int>(f.nx) : 0,
            sz = f.nz > 1 ? static_cast<int>(f.nx * f.ny) : 0;
  const float* v = f.v.data();
  auto at = [&](int off) { return _mm_i32gather_ps(v, _mm_add_epi32(k, _mm_set1_epi32(off)), 4); };
  auto lerp = [](__m128 a, __m128 b, __m128 t) {
    return _mm_add_ps(a, _mm_mul_ps(t, _mm_sub_ps(b, a)));  // a + t·(b − a), as Sample
  };
  const __m128 c00 = lerp(at(0), at(sx), fx), c10 = lerp(at(sy), at(sy + sx), fx);
  const __m128 c01 = lerp(at(sz), at(sz + sx), fx), c11 = lerp(at(sz + sy), at(sz + sy + sx), fx);
  const __m128 r = lerp(lerp(c00, c10, fy), lerp(c01, c11, fy), fz);
  const __m128 in4 = _mm_castsi128_ps(_mm256_castsi256_si128(_mm256_permutevar8x32_epi32(
      _mm256_castpd_si256(in), _mm256_setr_epi32(0, 2, 4, 6, 0, 0, 0, 0))));
  return _mm_blendv_ps(_mm_set1_ps(kOutside), r, in4);
}

// The Illinois refinement of FitGrain for four rays (see there), in AVX2: lane l does exactly
// the scalar loop's operations for ray[l], so `root` receives the same values.
void RefineFour(const Field& f, const double q0[3], const double* ray_dq, const double* t_in,
                const double* t_out, const size_t ray[4], double root[4]) {
  const __m256d dx = Gather4(ray_dq, 3, 0, ray), dy = Gather4(ray_dq, 3, 1, ray),
                dz = Gather4(ray_dq, 3, 2, ray);
  const __m256d ox = _mm256_set1_pd(q0[0]), oy = _mm256_set1_pd(q0[1]), oz = _mm256_set1_pd(q0[2]);
  auto f_at = [&](__m256d t) {
    return _mm256_cvtps_pd(SampleFour(f, _mm256_add_pd(ox, _mm256_mul_pd(t, dx)),
                                      _mm256_add_pd(oy, _mm256_mul_pd(t, dy)),
                                      _mm256_add_pd(oz, _mm256_mul_pd(t, dz))));
  };
  const __m256d zero = _mm256_setzero_pd(), half = _mm256_set1_pd(0.5);
  __m256d a = Gather4(t_in, 1, 0, ray), b = Gather4(t_out, 1, 0, ray);
  __m256d fa = f_at(a), fb = f_at(b);
  fa = _mm256_blendv_pd(_mm256_set1_pd(1e-30), fa, _mm256_cmp_pd(fa, zero, _CMP_GT_OQ));
  fb = _mm256_blendv_pd(fb, zero, _mm256_cmp_pd(fb, zero, _CMP_GT_OQ));
  __m256d last_pos = zero, last_neg = zero;  // side == −1, side == 1
  auto secant = [&] {
    return _mm256_div_pd(_mm256_sub_pd(_mm256_mul_pd(fa, b), _mm256_mul_pd(fb, a)),
                         _mm256_sub_pd(fa, fb));
  };
  for (int it = 0; it < 6; ++it) {
    const __m256d m = secant();
    const __m256d fm = f_at(m);
    const __m256d pos = _mm256_cmp_pd(fm, zero, _CMP_GT_OQ);
    const __m256d fa_halved = _mm256_blendv_pd(fa, _mm256_mul_pd(fa, half), last_neg);
    const __m256d fb_halved = _mm256_blendv_pd(fb, _mm256_mul_pd(fb, half), last_pos);
    a = _mm256_blendv_pd(a, m, pos);
    b = _mm256_blendv_pd(m, b, pos);
    fa = _mm256_blendv_pd(fa_halved, fm, pos);
    fb = _mm256_blendv_pd(fm, fb_halved, pos);
    last_pos = pos;
    last_neg = _mm256_xor_pd(pos, _mm256_castsi256_pd(_mm256_set1_epi64x(-1)));
  }
  _mm256_storeu_pd(root, secant());
}

// The march of FitGrain for four rays (see there) in AVX2: lane l takes ray[l]'s steps
// k = k_first … steps at t = k dt with the same positions, cell classes and interpolations as
// the scalar loop (SampleFour where a cell straddles the surface or the point is outside the
// box), so it finds the same crossings. `cls` needs 3 bytes of padding (4-byte gathers).
void MarchFour(const Field& f, const int8_t* cls, const double q0[3], const double* ray_dq,
               const double* ray_dt, const int* ray_k0, const int* ray_steps, const size_t ray[4],
               bool inside0, int crossings[4], double t_in[4], double t_out[4]) {
  const __m256d dx = Gather4(ray_dq, 3, 0, ray), dy = Gather4(ray_dq, 3, 1, ray),
                dz = Gather4(ray_dq, 3, 2, ray);
  const __m256d dt = Gather4(ray_dt, 1, 0, ray);
  const __m256d ox = _mm256_set1_pd(q0[0]), oy = _mm256_set1_pd(q0[1]), oz = _mm256_set1_pd(q0[2]);
  const __m256d zero = _mm256_setzero_pd();
  const __m256d ex = _mm256_set1_pd(static_cast<double>(f.nx - 1)),
                ey = _mm256_set1_pd(static_cast<double>(f.ny - 1)),
                ez = _mm256_set1_pd(static_cast<double>(f.nz - 1));
  const __m128i cx = _mm_set1_epi32(static_cast<int>(f.nx - 2)),
                cy = _mm_set1_epi32(static_cast<int>(f.ny - 2)),
                cz = _mm_set1_epi32(static_cast<int>(f.nz - 2));
  const __m128i nx = _mm_set1_epi32(static_cast<int>(f.nx)),
                ny = _mm_set1_epi32(static_cast<int>(f.ny));
  const __m128i ones = _mm_set1_epi32(-1), zero32 = _mm_setzero_si128();
  __m128i k = _mm_setr_epi32(ray_k0[ray[0]], ray_k0[ray[1]], ray_k0[ray[2]], ray_k0[ray[3]]);
  const __m128i last =
      _mm_setr_epi32(ray_steps[ray[0]], ray_steps[ray[1]], ray_steps[ray[2]], ray_steps[ray[3]]);
  __m256d inside = inside0 ? _mm256_castsi256_pd(_mm256_set1_epi64x(-1)) : zero;
  __m128i cross = zero32;
  __m256d tin = zero, tout = zero;
  for (;;) {
    const __m128i act32 = _mm_xor_si128(_mm_cmpgt_epi32(k, last), ones);  // k ≤ steps
    if (_mm_movemask_ps(_mm_castsi128_ps(act32)) == 0) break;
    const __m256d t = _mm256_mul_pd(_mm256_cvtepi32_pd(k), dt);
    const __m256d x = _mm256_add_pd(ox, _mm256_mul_pd(t, dx));
    const __m256d y = _mm256_add_pd(oy, _mm256_mul_pd(t, dy));
    const __m256d z = _mm256_add_pd(oz, _mm256_mul_pd(t, dz));
    __m256d in =
        _mm256_and_pd(_mm256_cmp_pd(x, zero, _CMP_GE_OQ), _mm256_cmp_pd(y, zero, _CMP_GE_OQ));
    in = _mm256_and_pd(in, _mm256_cmp_pd(z, zero, _CMP_GE_OQ));
    in = _mm256_and_pd(in, _mm256_cmp_pd(x, ex, _CMP_LE_OQ));
    in = _mm256_and_pd(in, _mm256_cmp_pd(y, ey, _CMP_LE_OQ));
    in = _mm256_and_pd(in, _mm256_cmp_pd(z, ez, _CMP_LE_OQ));
    const __m128i x0 = _mm_min_epi32(_mm256_cvttpd_epi32(_mm256_and_pd(x, in)), cx);
    const __m128i y0 = _mm_min_epi32(_mm256_cvttpd_epi32(_mm256_and_pd(y, in)), cy);
    const __m128i z0 = _mm_min_epi32(_mm256_cvttpd_epi32(_mm256_and_pd(z, in)), cz);
    const __m128i idx =
        _mm_add_epi32(_mm_mullo_epi32(_mm_add_epi32(_mm_mullo_epi32(z0, ny), y0), nx), x0);
    const __m128i word = _mm_i32gather_epi32(reinterpret_cast<const int*>(cls), idx, 1);
    const __m128i c = _mm_srai_epi32(_mm_slli_epi32(word, 24), 24);  // the cell's int8 class
    const __m128i in32 = _mm256_castsi256_si128(_mm256_permutevar8x32_epi32(
        _mm256_castpd_si256(in), _mm256_setr_epi32(0, 2, 4, 6, 0, 0, 0, 0)));
    const __m128i need =
        _mm_and_si128(act32, _mm_or_si128(_mm_xor_si128(in32, ones), _mm_cmpeq_epi32(c, zero32)));
    __m128i now = _mm_cmpgt_epi32(c, zero32);
    if (_mm_movemask_ps(_mm_castsi128_ps(need)) != 0) {
      const __m128i pos = _mm_castps_si128(_mm_cmpgt_ps(SampleFour(f, x, y, z), _mm_setzero_ps()));
      now = _mm_blendv_epi8(now, pos, need);
    }
    const __m256d now64 = To64(now), act64 = To64(act32);
    const __m256d trans64 = _mm256_and_pd(act64, _mm256_andnot_pd(now64, inside));
    const __m128i trans32 = _mm256_castsi256_si128(_mm256_permutevar8x32_epi32(
        _mm256_castpd_si256(trans64), _mm256_setr_epi32(0, 2, 4, 6, 0, 0, 0, 0)));
    cross = _mm_sub_epi32(cross, trans32);
    tin = _mm256_blendv_pd(tin, _mm256_sub_pd(t, dt), trans64);
    tout = _mm256_blendv_pd(tout, t, trans64);
    inside = _mm256_blendv_pd(inside, now64, act64);
    k = _mm_add_epi32(k, _mm_set1_epi32(1));
  }
  _mm_storeu_si128(reinterpret_cast<__m128i*>(crossings), cross);
  _mm256_storeu_pd(t_in, tin);
  _mm256_storeu_pd(t_out, tout);
}
#pragma GCC pop_options
#endif

// Sign classes of the cells of a field (cell (x0, y0, z0) has corners x0..x0+1, …; index
// (z0·ny + y0)·nx + x0 as the field's voxels): +1 when all eight corners exceed eps, −1 when all
// are below −eps, 0 otherwise. Trilinear interpolation is a convex combination of the corners,
// and with eps = 1e-5 · max|v| it cannot change sign by rounding in float either (each of its
// seven lerps errs by ≲ 2 ulp of max|v|, 1.2e-7 each), so for a class ±1 cell the sign of
// Field::Sample anywhere in it is known without interpolating: the ray march samples only cells
// that straddle the surface, and returns the same answers as sampling every step. Empty when a
// side of the box is shorter than two voxels.
void ClassifyCells(const Field& f, std::vector<int8_t>& cls) {
  cls.clear();
  const int64_t nx = f.nx, ny = f.ny, nz = f.nz;
  if (nx < 2 || ny < 2 || nz < 2) return;
  const size_t n = f.v.size();
  // Eight running maxima instead of one: a single one is a chain of dependent max operations
  // (the compiler may not reorder it), eight overlap; the maximum is the same.
  float acc[8] = {0, 0, 0, 0, 0, 0, 0, 0};
  size_t k8 = 0;
  for (; k8 + 8 <= n; k8 += 8) {
    for (size_t l = 0; l < 8; ++l) {
      const float a = acc[l], b = std::abs(f.v[k8 + l]);
      acc[l] = a < b ? b : a;  // std::max(a, b), on values (so that it vectorises)
    }
  }
  for (; k8 < n; ++k8) acc[0] = std::max(acc[0], std::abs(f.v[k8]));
  float max_abs = 0;
  for (float a : acc) max_abs = std::max(max_abs, a);
  const float eps = 1e-5f * max_abs + 1e-30f;
  // Plane by plane: the pairwise min/max along x, then y, of two neighbouring planes (kept in
  // two plane-sized buffers, which stay in cache), then the z step and the classes in one
  // branch-free pass that vectorises. The last plane, which holds no cell, is classed 0.
  const auto sy = static_cast<size_t>(nx), plane = static_cast<size_t>(nx * ny);
  std::unique_ptr<float[]> buf(new float[4 * plane]);  // uninitialised: written before read
  float *lo0 = buf.get(), *hi0 = lo0 + plane, *lo1 = hi0 + plane, *hi1 = lo1 + plane;
  const float* v = f.v.data();
  auto xy = [&](int64_t z, float* lo, float* hi) {
    const float* p = v + static_cast<size_t>(z) * plane;
    for (size_t k = 0; k + 1 < plane; ++k) {
      const float a = p[k], b = p[k + 1];
      lo[k] = b < a ? b : a;  // std::min(a, b) and std::max(a, b), on values
      hi[k] = a < b ? b : a;
    }
    lo[plane - 1] = hi[plane - 1] = p[plane - 1];
    for (size_t k = 0; k + sy < plane; ++k) {
      lo[k] = std::min(lo[k], lo[k + sy]);
      hi[k] = std::max(hi[k], hi[k + sy]);
    }
  };
  cls.assign(n + 4, 0);  // + 4: MarchFour gathers 4 bytes at a cell
  xy(0, lo0, hi0);
  for (int64_t z = 0; z + 1 < nz; ++z) {
    xy(z + 1, lo1, hi1);
    int8_t* c = cls.data() + static_cast<size_t>(z) * plane;
    for (size_t k = 0; k < plane; ++k) {
      const float l = std::min(lo0[k], lo1[k]), h = std::max(hi0[k], hi1[k]);
      c[k] = static_cast<int8_t>(static_cast<int>(l > eps) - static_cast<int>(h < -eps));
    }
    std::swap(lo0, lo1);
    std::swap(hi0, hi1);
  }
  // Cells of the last x column and y row do not exist either: the march never asks for them
  // (Sample's corner is clamped to n − 2), so their classes do not matter.
}

// Distances (voxels) from q to the nearest cell not of class +1 (every point closer than
// `safe` lies in a +1 cell, so Sample > 0 there) and to the farthest point of a cell not of
// class −1 (every point of the box farther than `far` is in a −1 cell, or outside the box, where
// Sample is kOutside: either way ≤ 0). The march skips the steps closer than `safe` and stops
// after the first step beyond `far`, with the same result as taking every step.
void SignBounds(const std::vector<int8_t>& cls, int64_t nx, int64_t ny, int64_t nz,
                const double q[3], double& safe, double& far) {
  // Per-column squared x distances, then per row: the nearest non-+1 cell (rows already farther
  // than the best are skipped) and the farthest non-−1 cell (rows that cannot beat it skipped).
  // Float suffices: the march adds a slack far above float rounding of these distances.
  const auto cx = static_cast<size_t>(nx - 1);
  std::vector<float> near_x(cx), far_x(cx);
  for (size_t x = 0; x < cx; ++x) {
    const double xd = static_cast<double>(x);
    const double dn = std::max({0.0, xd - q[0], q[0] - (xd + 1)});
    const double df = std::max(std::abs(xd - q[0]), std::abs(xd + 1 - q[0]));
    near_x[x] = static_cast<float>(dn * dn);
    far_x[x] = static_cast<float>(df * df);
  }
  const float far_x_max = std::max(far_x.front(), far_x.back());
  float safe2 = INFINITY, far2 = 0;
  for (int64_t z = 0; z + 1 < nz; ++z) {
    const double dz_near = std::max({0.0, z - q[2], q[2] - (z + 1)});
    const double dz_far = std::max(std::abs(z - q[2]), std::abs(z + 1 - q[2]));
    for (int64_t y = 0; y + 1 < ny; ++y) {
      const double dy_near = std::max({0.0, y - q[1], q[1] - (y + 1)});
      const double dy_far = std::max(std::abs(y - q[1]), std::abs(y + 1 - q[1]));
      const auto row_near = static_cast<float>(dy_near * dy_near + dz_near * dz_near);
      const auto row_far = static_cast<float>(dy_far * dy_far + dz_far * dz_far);
      const int8_t* row = cls.data() + static_cast<size_t>((z * ny + y) * nx);
      // Four running minima (maxima) per row: independent chains, the same extremum.
      if (row_near < safe2) {
        float m[4] = {INFINITY, INFINITY, INFINITY, INFINITY};
        size_t x = 0;
        for (; x + 4 <= cx; x += 4) {
          for (size_t l = 0; l < 4; ++l) {
            m[l] = std::min(m[l], row[x + l] != 1 ? near_x[x + l] : INFINITY);
          }
        }
        for (; x < cx; ++x) m[0] = std::min(m[0], row[x] != 1 ? near_x[x] : INFINITY);
        safe2 = std::min(safe2, row_near + std::min(std::min(m[0], m[1]), std::min(m[2], m[3])));
      }
      if (row_far + far_x_max > far2) {
        float m[4] = {-INFINITY, -INFINITY, -INFINITY, -INFINITY};
        size_t x = 0;
        for (; x + 4 <= cx; x += 4) {
          for (size_t l = 0; l < 4; ++l) {
            m[l] = std::max(m[l], row[x + l] != -1 ? far_x[x + l] : -INFINITY);
          }
        }
        for (; x < cx; ++x) m[0] = std::max(m[0], row[x] != -1 ? far_x[x] : -INFINITY);
        far2 = std::max(far2, row_far + std::max(std::max(m[0], m[1]), std::max(m[2], m[3])));
      }
    }
  }
  // Beyond the box Sample is kOutside, so `safe` must not reach past its faces either.
  safe = std::isfinite(safe2) ? std::sqrt(static_cast<double>(safe2)) : INFINITY;
  safe = std::min({safe, q[0], q[1], q[2], nx - 1 - q[0], ny - 1 - q[1], nz - 1 - q[2]});
  safe = std::max(safe, 0.0);
  far = std::sqrt(static_cast<double>(far2));
}

// out[x] = k[0]·a[0][x] + … + k[N−1]·a[N−1][x], summed in this order from +0: the float
// operations, and so the result, of accumulating `out[x] += k[j]·a[j][x]` into a zeroed `out`
// for j = 0 … N−1, without storing and reloading `out` N times (the blur's loops did that; 5 % of
// the whole command's CPU in session 9's profile). N is a template parameter so that the sum is
// unrolled and the loop over x vectorises. Always inlined: the AVX2 entry below compiles this
// one body for its target (the same operations per element).
template <int N>
[[gnu::always_inline]] inline void WeightedRowsBody(float* __restrict out, const float* const* a,
                                                    const float* k, int64_t width) {
  const float* r[N];
  float w[N];
  for (int j = 0; j < N; ++j) {
    r[j] = a[j];
    w[j] = k[j];
  }
  for (int64_t x = 0; x < width; ++x) {
    float s = 0.0f;
    for (int j = 0; j < N; ++j) s += w[j] * r[j][x];
    out[x] = s;
  }
}

using WeightedRowsFn = void (*)(float* __restrict, const float* const*, const float*, int64_t);
constexpr int kMaxTaps = 2 * 9 + 1;  // BoxMargin's radius ceil(3σ) ≤ 9 for σ ≤ 3 (Validate)

struct WeightedRowsPlain {
  template <int N>
  static void Run(float* __restrict out, const float* const* a, const float* k, int64_t width) {
    WeightedRowsBody<N>(out, a, k, width);
  }
};
#if CT2DEM_SHAPE_X86
#pragma GCC push_options
#pragma GCC target("avx2")
struct WeightedRowsAvx2 {
  template <int N>
  static void Run(float* __restrict out, const float* const* a, const float* k, int64_t width) {
    WeightedRowsBody<N>(out, a, k, width);
  }
};
#pragma GCC pop_options
#endif

// Run<1> … Run<kMaxTaps> of one of the two, by tap count − 1.
template <typename Kernel, size_t... I>
constexpr std::array<WeightedRowsFn, sizeof...(I)> WeightedRowsTable(std::index_sequence<I...>) {
  return {&Kernel::template Run<static_cast<int>(I) + 1>...};
}
constexpr auto kWeightedRows =
    WeightedRowsTable<WeightedRowsPlain>(std::make_index_sequence<kMaxTaps>{});
#if CT2DEM_SHAPE_X86
constexpr auto kWeightedRowsAvx2 =
    WeightedRowsTable<WeightedRowsAvx2>(std::make_index_sequence<kMaxTaps>{});
#endif

// Separable Gaussian blur along one axis, zero beyond the box (the margin keeps the grain away
// from the box edge, except at the volume border, where outside is background anyway). Every
// output value is Σ_j kernel[j]·in[i + j − radius] over the taps inside the box, summed from +0
// in ascending j (the same result as the scaled-and-added rows this replaced); x rows are summed
// along the row (the edges term by term), y and z as whole contiguous rows of neighbouring lines
// or planes, so the loops vectorise. `tmp` is scratch of v's size.
void BlurAxis(FloatBuffer& v, FloatBuffer& tmp, const std::array<int64_t, 3>& n, int axis,
              const std::vector<float>& kernel, bool simd) {
  const int64_t radius = static_cast<int64_t>(kernel.size() / 2);
#if CT2DEM_SHAPE_X86
  const auto& weighted_rows = simd ? kWeightedRowsAvx2 : kWeightedRows;
#else
  const auto& weighted_rows = kWeightedRows;
  (void)simd;
#endif
  if (2 * radius + 1 > kMaxTaps) {
    throw Error(fmt::format("shape: blur kernel of {} taps (at most {})", kernel.size(), kMaxTaps));
  }
  const int64_t nx = n[0], ny = n[1], nz = n[2];
  tmp.resize(v.size());  // every element is written below
  float* out = tmp.data();
  const float* in = v.data();
  const float* kern = kernel.data();
  const float* rows[kMaxTaps];
  if (axis == 0) {
    const int64_t lo_i = std::min(radius, nx), hi_i = std::max(lo_i, nx - radius);
    for (int64_t row = 0; row < ny * nz; ++row) {
      const float* a = in + row * nx;
      float* b = out + row * nx;
      auto edge = [&](int64_t i) {
        float s = 0.0f;
        for (int64_t j = -radius; j <= radius; ++j) {
          if (i + j >= 0 && i + j < nx) s += kern[j + radius] * a[i + j];
        }
        b[i] = s;
      };
      for (int64_t i = 0; i < lo_i; ++i) edge(i);
      if (hi_i > lo_i) {
        for (int64_t j = 0; j <= 2 * radius; ++j) rows[j] = a + j;
        weighted_rows[static_cast<size_t>(2 * radius)](b + radius, rows, kern, hi_i - lo_i);
      }
      for (int64_t i = hi_i; i < nx; ++i) edge(i);
    }
  } else {
    // Lines of `len` rows of `width` contiguous floats, `outer` times.
    const int64_t len = axis == 1 ? ny : nz;
    const int64_t width = axis == 1 ? nx : nx * ny;
    const int64_t outer = axis == 1 ? nz : 1;
    for (int64_t o = 0; o < outer; ++o) {
      for (int64_t i = 0; i < len; ++i) {
        float* b = out + (o * len + i) * width;
        const int64_t lo = std::max<int64_t>(-radius, -i),
                      hi = std::min<int64_t>(radius, len - 1 - i);
        for (int64_t j = lo; j <= hi; ++j) rows[j - lo] = in + (o * len + i + j) * width;
        weighted_rows[static_cast<size_t>(hi - lo)](b, rows, kern + (lo + radius), width);
      }
    }
  }
  v.swap(tmp);
}

// The voxel of grain `id` farthest from the grain's boundary (chamfer distance with the true
// neighbour distances of the voxel size, 26-neighbourhood, two passes), in box voxel indices;
// ties go to the first voxel in z-y-x order. Only run for grains whose centroid is not inside.
std::array<int64_t, 3> MostInteriorVoxel(const GrainBox& box) {
  const int64_t nx = box.size[0], ny = box.size[1], nz = box.size[2];
  const auto& s = box.voxel_size;
  std::vector<float> d(box.labels.size());
  for (size_t k = 0; k < d.size(); ++k) d[k] = box.labels[k] == box.id ? 1e30f : 0.0f;
  struct Step {
    int64_t dx, dy, dz;
    float w;
  };
  std::vector<Step> back;  // neighbours visited before a voxel in z-y-x order
  for (int64_t dz = -1; dz <= 0; ++dz) {
    for (int64_t dy = -1; dy <= 1; ++dy) {
      for (int64_t dx = -1; dx <= 1; ++dx) {
        if (dz == 0 && (dy > 0 || (dy == 0 && dx >= 0))) continue;
        back.push_back({dx, dy, dz,
                        static_cast<float>(std::sqrt(dx * dx * s[0] * s[0] + dy * dy * s[1] * s[1] +
                                                     dz * dz * s[2] * s[2]))});
      }
    }
  }
  auto pass = [&](int sign) {
    for (int64_t zi = 0; zi < nz; ++zi) {
      const int64_t z = sign > 0 ? zi : nz - 1 - zi;
      for (int64_t yi = 0; yi < ny; ++yi) {
        const int64_t y = sign > 0 ? yi : ny - 1 - yi;
        for (int64_t xi = 0; xi < nx; ++xi) {
          const int64_t x = sign > 0 ? xi : nx - 1 - xi;
          float& v = d[static_cast<size_t>((z * ny + y) * nx + x)];
          if (v == 0.0f) continue;
          for (const Step& st : back) {
            const int64_t qx = x + sign * st.dx, qy = y + sign * st.dy, qz = z + sign * st.dz;
            // Beyond the box counts as outside the grain.
            const float dq = (qx < 0 || qy < 0 || qz < 0 || qx >= nx || qy >= ny || qz >= nz)
                                 ? 0.0f
                                 : d[static_cast<size_t>((qz * ny + qy) * nx + qx)];
            v = std::min(v, dq + st.w);
          }
        }
      }
    }
  };
  pass(1);
  pass(-1);
  const auto best = std::max_element(d.begin(), d.end()) - d.begin();
  return {best % nx, (best / nx) % ny, best / (nx * ny)};
}

// CPU time of the calling thread: on a shared, loaded machine wall time mostly measures the
// other users, and one grain never leaves its thread.
double Seconds() {
  timespec ts{};
  clock_gettime(CLOCK_THREAD_CPUTIME_ID, &ts);
  return static_cast<double>(ts.tv_sec) + 1e-9 * static_cast<double>(ts.tv_nsec);
}

[[noreturn]] void Bad(uint32_t id, const std::string& what) {
  throw InvalidArgument(fmt::format("shape: grain {}: {}", id, what));
}

}  // namespace

void RequireFinite(const ShapeRecord& r) {
  auto check = [&](double v, std::string_view field) {
    if (!std::isfinite(v)) {
      throw NumericalError(
          fmt::format("shape: grain {}: {} is {}; refusing to write a non-finite value into "
                      "shapes.h5 (degree {})",
                      r.id, field, v, r.degree));
    }
  };
  for (size_t a = 0; a < 3; ++a) check(r.centroid[a], fmt::format("centroid[{}]", a));
  for (size_t a = 0; a < 9; ++a) check(r.rotation[a], fmt::format("rotation[{}]", a));
  check(r.fit_rms, "fit_rms");
  check(r.volume, "volume");
  check(r.area, "area");
  check(r.equivalent_diameter, "equivalent_diameter");
  for (size_t a = 0; a < 3; ++a) {
    check(r.principal_lengths[a], fmt::format("principal_lengths[{}]", a));
  }
  check(r.sphericity, "sphericity");
  check(r.elongation, "elongation");
  check(r.flatness, "flatness");
  check(r.convexity, "convexity");
  check(r.roundness, "roundness");
  for (size_t k = 0; k < r.coefficients.size(); ++k) {
    if (!std::isfinite(r.coefficients[k]))
      check(r.coefficients[k], fmt::format("coefficient {}", k));
  }
  for (size_t k = 0; k < r.mesh.vertices.size(); ++k) {
    for (size_t a = 0; a < 3; ++a) {
      if (!std::isfinite(r.mesh.vertices[k][a])) {
        check(r.mesh.vertices[k][a], fmt::format("mesh vertex {}[{}]", k, a));
      }
    }
  }
}

void FinishRecord(ShapeRecord& rec, const FitOptions& options, TransformCache& transforms,
                  FitInfo* timing) {
  double t0 = Seconds();
  const uint32_t id = rec.id;
  const int degree = rec.degree;
  const std::vector<double>& c = rec.coefficients;
  // Descriptors of the SH surface.
  const ShTransform& dgrid = transforms.Get(degree, DescriptorRings(degree), true);
  const SurfaceDescriptors d = DescribeSurface(c, dgrid);
  if (!(d.min_radius > 0)) {
    throw NumericalError(
        fmt::format("shape: grain {}: the SH surface of degree {} has r = {:.3g} m ≤ 0 somewhere",
                    id, degree, d.min_radius));
  }
  rec.volume = d.volume;
  rec.area = d.area;
  rec.sphericity = d.sphericity;
  rec.roundness = d.roundness;
  rec.equivalent_diameter = std::cbrt(6 * d.volume / std::numbers::pi);
  if (timing) timing->t_describe = Seconds() - t0;
  t0 = Seconds();

  // Mesh, checked before it can be written.
  rec.mesh = BuildShMesh(c, options.mesh_level);
  if (!IsRadialShMeshOnIcosphere(rec.mesh, options.mesh_level)) {  // BuildShMesh's faces
    throw NumericalError(fmt::format(
        "shape: grain {}: the mesh of the SH surface folds over (a face turns away from the "
        "centroid); try a lower --degree or a finer --mesh-level",
        id));
  }
  const MeshCheck check = CheckMesh(rec.mesh, options.check_self_intersection, false);
  if (!check.ok()) {
    throw NumericalError(fmt::format("shape: grain {}: mesh rejected: {}", id, check.problem));
  }
  std::array<double, 3> lo{INFINITY, INFINITY, INFINITY}, hi{-INFINITY, -INFINITY, -INFINITY};
  for (const auto& v : rec.mesh.vertices) {
    for (size_t a = 0; a < 3; ++a) {
      lo[a] = std::min(lo[a], v[a]);
      hi[a] = std::max(hi[a], v[a]);
    }
  }
  for (size_t a = 0; a < 3; ++a) rec.principal_lengths[a] = hi[a] - lo[a];
  std::sort(rec.principal_lengths.begin(), rec.principal_lengths.end(), std::greater<>());
  rec.elongation = rec.principal_lengths[1] / rec.principal_lengths[0];
  rec.flatness = rec.principal_lengths[2] / rec.principal_lengths[1];
  if (timing) timing->t_mesh = Seconds() - t0;
  t0 = Seconds();
  rec.convexity = ShMeshConvexity(rec.mesh, options.mesh_level,
                                  std::min(options.hull_level, options.mesh_level));
  if (timing) timing->t_hull = Seconds() - t0;
  RequireFinite(rec);
}

GrainFit FitGrain(const GrainBox& box, const FitOptions& options, TransformCache& transforms) {
  const uint32_t id = box.id;
  const bool simd = UseSimd();
  double t0 = Seconds();
  const int64_t nx = box.size[0], ny = box.size[1], nz = box.size[2];
  const size_t n = static_cast<size_t>(nx * ny * nz);
  if (box.labels.size() != n || (!box.gray.empty() && box.gray.size() != n)) {
    throw Error(fmt::format("shape: grain {}: box of {}x{}x{} has {} labels", id, nx, ny, nz,
                            box.labels.size()));
  }
  const auto& s = box.voxel_size;
  const double h = std::cbrt(s[0] * s[1] * s[2]);  // voxel scale for tolerances in voxels

  // Moments of the voxel centres, in metres relative to the box's first voxel.
  std::vector<std::array<double, 3>> pts;
  pts.reserve(n / 4);
  double gray_sum = 0;
  // Most of the box is not the grain: eight labels at a time are tested for it at once.
  const bool with_gray = !box.gray.empty();
  for (int64_t z = 0; z < nz; ++z) {
    const double zs = static_cast<double>(z) * s[2];
    for (int64_t y = 0; y < ny; ++y) {
      const double ys = static_cast<double>(y) * s[1];
      const size_t row = static_cast<size_t>((z * ny + y) * nx);
      const uint32_t* lab = box.labels.data() + row;
      int64_t x = 0;
      while (x < nx) {
        if (x + 8 <= nx) {
          bool any = false;
          for (int64_t l = 0; l < 8; ++l) any |= lab[x + l] == id;
          if (!any) {
            x += 8;
            continue;
          }
        }
        const int64_t end = std::min(nx, x + 8);
        for (; x < end; ++x) {
          if (lab[x] != id) continue;
          pts.push_back({static_cast<double>(x) * s[0], ys, zs});
          if (with_gray) gray_sum += box.gray[row + static_cast<size_t>(x)];
        }
      }
    }
  }
  GrainFit fit;
  fit.info.voxel_count = static_cast<int64_t>(pts.size());
  if (pts.empty()) Bad(id, "has no voxels in /labels");
  std::array<double, 3> c_rel{}, var{};
  ShapeRecord& rec = fit.record;
  rec.id = id;
  PrincipalFrame(pts, c_rel, rec.rotation, var);
  for (int a = 0; a < 3; ++a) {
    const size_t k = static_cast<size_t>(a);
    rec.centroid[k] = box.origin[k] + static_cast<double>(box.offset[k]) * s[k] + c_rel[k];
  }

  // Resolution checks. For a solid ellipsoid the variance along a semi-axis a is a²/5, so
  // 2√(5λ) estimates the full extent along that principal axis.
  const double len_a = 2 * std::sqrt(5 * var[0]) / h, len_b = 2 * std::sqrt(5 * var[1]) / h,
               len_c = 2 * std::sqrt(5 * var[2]) / h;
  if (len_c < 3.0 || len_c < len_a / 12.0) {
    Bad(id, fmt::format("is {} ({:.1f} x {:.1f} x {:.1f} voxels along its principal axes); a "
                        "radial function cannot represent it at this resolution",
                        len_b < 3.0 || len_b < len_a / 12.0 ? "needle-like" : "flat", len_a, len_b,
                        len_c));
  }
  // An SH fit of degree L has (L+1)² unknowns; the grain's surface offers about 4π R² voxel-sized
  // independent samples (R its equivalent radius in voxels), so L ≤ √(4π)·R − 1.
  const double r_eq = std::cbrt(3.0 * static_cast<double>(pts.size()) / (4 * std::numbers::pi));
  const int supported = static_cast<int>(std::floor(std::sqrt(4 * std::numbers::pi) * r_eq)) - 1;
  int analysis_degree;
  if (options.target_error > 0) {
    analysis_degree = std::min(options.max_degree, supported);
    if (analysis_degree < 1) {
      Bad(id, fmt::format("has {} voxels, too few for any SH fit", pts.size()));
    }
  } else {
    analysis_degree = options.degree;
    if (analysis_degree > supported) {
      const double need_r = (analysis_degree + 1) / std::sqrt(4 * std::numbers::pi);
      const double need = 4.0 / 3.0 * std::numbers::pi * need_r * need_r * need_r;
      Bad(id, fmt::format("has {} voxels, too few for SH degree {} (needs ≥ {:.0f}); use a lower "
                          "--degree or --target-error",
                          pts.size(), analysis_degree, std::ceil(need)));
    }
  }
  fit.info.analysis_degree = analysis_degree;

  // Scalar field, > 0 inside, < 0 outside, surface at 0.
  Field field{nx, ny, nz, FloatBuffer(n)};  // every value is written below
  if (!box.gray.empty()) {
    // NaN or infinity has all exponent bits set, and then (exponent bits + 1) carries into the
    // sign bit: tested on the bits of every value (a loop that vectorises); the offending voxel
    // is looked for only when there is one.
    uint32_t top = 0;
    for (size_t k = 0; k < n; ++k) {
      uint32_t bits;
      std::memcpy(&bits, &box.gray[k], 4);
      top |= (bits & 0x7f800000u) + 0x00800000u;
    }
    const bool non_finite = (top & 0x80000000u) != 0;
    for (size_t k = 0; k < n && non_finite; ++k) {
      if (!std::isfinite(box.gray[k])) {
        const int64_t x = static_cast<int64_t>(k) % nx, y = (static_cast<int64_t>(k) / nx) % ny,
                      z = static_cast<int64_t>(k) / (nx * ny);
        Bad(id, fmt::format("/gray is {} at voxel ({}, {}, {})", box.gray[k], x + box.offset[0],
                            y + box.offset[1], z + box.offset[2]));
      }
    }
    const double sign = box.solid_is_bright ? 1.0 : -1.0;
    const double mean = gray_sum / static_cast<double>(pts.size());
    const double contrast = sign * (mean - box.threshold);
    if (!(contrast > 0)) {
      Bad(id, fmt::format("mean grey value {:.4g} is on the pore side of the threshold {:.4g}",
                          mean, box.threshold));
    }
    // Shifted by −kOutside for the blur below (outside is then 0); the grey value's term is
    // computed for every voxel and selected after, so the loop vectorises.
    const double threshold = box.threshold;
    const float* gray = box.gray.data();
    const uint32_t* labels = box.labels.data();
    float* out = field.v.data();
    for (size_t k = 0; k < n; ++k) {
      const auto value = static_cast<float>(0.5 * sign * (gray[k] - threshold) / contrast);
      // (l == 0 || l == id) ? value : kOutside, as a bit select (no branch, so it vectorises)
      const uint32_t keep = 0u - static_cast<uint32_t>((labels[k] == 0) | (labels[k] == id));
      uint32_t bits, outside;
      std::memcpy(&bits, &value, 4);
      std::memcpy(&outside, &kOutside, 4);
      bits = (bits & keep) | (outside & ~keep);
      float chosen;
      std::memcpy(&chosen, &bits, 4);
      out[k] = chosen - kOutside;
    }
  } else {
    for (size_t k = 0; k < n; ++k) field.v[k] = (box.labels[k] == id ? 0.5f : -0.5f) - kOutside;
  }
  {
    // Gaussian smoothing of either field (the mask's staircase, the grey values' noise); the
    // ±0.5 plateaus keep their values, so the 0 level is the 0.5 level of the indicator.
    const double sigma = options.smoothing;
    const int radius = static_cast<int>(std::ceil(3 * sigma));
    std::vector<float> kernel(static_cast<size_t>(2 * radius + 1));
    double ksum = 0;
    for (int i = -radius; i <= radius; ++i) ksum += std::exp(-0.5 * i * i / (sigma * sigma));
    for (int i = -radius; i <= radius; ++i) {
      kernel[static_cast<size_t>(i + radius)] =
          static_cast<float>(std::exp(-0.5 * i * i / (sigma * sigma)) / ksum);
    }
    // Zero padding would pull the field towards 0 at the box edge: the field was shifted above
    // so that outside is 0.
    FloatBuffer scratch;
    for (int axis = 0; axis < 3; ++axis) {
      BlurAxis(field.v, scratch, box.size, axis, kernel, simd);
    }
    for (float& v : field.v) v += kOutside;
  }

  fit.info.t_setup = Seconds() - t0;
  t0 = Seconds();
  // Rays from the centroid along u(θ_i, φ_j) of the grain frame.
  const bool from_mask = box.gray.empty();
  const ShTransform& grid =
      transforms.Get(analysis_degree, options.RingsFor(analysis_degree), true);
  std::vector<double> samples(grid.size());
  double q0[3] = {c_rel[0] / s[0], c_rel[1] / s[1], c_rel[2] / s[2]};
  fit.info.voxel_centroid = rec.centroid;
  if (field.Sample(q0[0], q0[1], q0[2]) <= 0) {
    // The centroid is outside the grain (a shell fragment, a crescent): rays from it would
    // miss the solid. Cast them from the most interior voxel instead, which becomes the origin
    // of the grain frame (the stored centroid); the voxel centroid is kept in FitInfo.
    const auto v = MostInteriorVoxel(box);
    for (size_t a = 0; a < 3; ++a) {
      q0[a] = static_cast<double>(v[a]);
      rec.centroid[a] = box.origin[a] + static_cast<double>(box.offset[a] + v[a]) * s[a];
    }
    fit.info.origin_moved = true;
  }
  std::vector<int8_t> cls;
  ClassifyCells(field, cls);
  const auto& R = rec.rotation;
  int multi = 0;
  const bool centre_outside = field.Sample(q0[0], q0[1], q0[2]) <= 0;
  // Sign bounds about the ray origin (voxel units); without classes the march takes every step.
  double safe = 0, far = INFINITY;
  if (!cls.empty()) SignBounds(cls, nx, ny, nz, q0, safe, far);
  if (centre_outside) safe = 0;
  // Rays stop where no voxel of the grain is within the blur's reach (farthest voxel centre plus
  // the kernel's half-width across a voxel diagonal plus one voxel): beyond it the mask field is
  // exactly "outside", and with grey values only pore voxels remain, whose noise must not count
  // as a crossing. Saves a third of the marching against going to the box's edge.
  double reach = 0;
  for (const auto& p : pts) {
    const double dx = p[0] - q0[0] * s[0], dy = p[1] - q0[1] * s[1], dz = p[2] - q0[2] * s[2];
    reach = std::max(reach, dx * dx + dy * dy + dz * dz);
  }
  reach = std::sqrt(reach) +
          (std::ceil(3 * options.smoothing) * std::sqrt(3.0) + 1.0) * std::max({s[0], s[1], s[2]});
  // Per ray: its direction in voxel units per unit t and the bracket [t_in, t_out] of its last
  // crossing, found by marching every ray first; the brackets are then refined four rays at a
  // time (below), so that the refinements' chains of dependent samples overlap.
  const size_t n_rays = grid.size();
  const auto n_phi = static_cast<size_t>(grid.n_phi());
  std::vector<double> ray_dq(3 * n_rays), ray_in(n_rays), ray_out(n_rays), ray_dt(n_rays);
  std::vector<int> ray_k0(n_rays), ray_steps(n_rays);
#if CT2DEM_SHAPE_X86
#endif
  std::vector<double> cos_phi(n_phi), sin_phi(n_phi);
  for (size_t j = 0; j < n_phi; ++j) {
    cos_phi[j] = std::cos(grid.phi(static_cast<int>(j)));
    sin_phi[j] = std::sin(grid.phi(static_cast<int>(j)));
  }
  const double extent[3] = {static_cast<double>(nx - 1), static_cast<double>(ny - 1),
                            static_cast<double>(nz - 1)};
  for (int i = 0; i < grid.n_theta(); ++i) {
    const double st = std::sin(grid.theta(i)), ct = std::cos(grid.theta(i));
    for (size_t j = 0; j < n_phi; ++j) {
      const size_t ray = static_cast<size_t>(i) * n_phi + j;
      const double u[3] = {st * cos_phi[j], st * sin_phi[j], ct};
      double* dq = ray_dq.data() + 3 * ray;
      for (int a = 0; a < 3; ++a) {
        dq[a] = (R[static_cast<size_t>(a * 3)] * u[0] + R[static_cast<size_t>(a * 3 + 1)] * u[1] +
                 R[static_cast<size_t>(a * 3 + 2)] * u[2]) /
                s[static_cast<size_t>(a)];
      }
      const double len = std::sqrt(dq[0] * dq[0] + dq[1] * dq[1] + dq[2] * dq[2]);
      const double dt = 0.5 / len;  // ≤ half a voxel per step
      double t_max = reach;
      for (int a = 0; a < 3; ++a) {
        if (dq[a] > 0) t_max = std::min(t_max, (extent[a] - q0[a]) / dq[a]);
        if (dq[a] < 0) t_max = std::min(t_max, -q0[a] / dq[a]);
      }
      int steps = static_cast<int>(std::ceil(t_max / dt)) + 1;
      // Steps closer than `safe` are inside; after the first step beyond `far` all are outside
      // (SignBounds), so neither can add a crossing. The 1e-3-voxel slack covers rounding
      // (SignBounds works in float: ≲ 1e-5 voxel at these distances).
      const double step_len = dt * len;
      const int k_first = std::max(1, static_cast<int>(std::floor((safe - 1e-3) / step_len)));
      if (std::isfinite(far)) {
        steps = std::min(steps, static_cast<int>(std::floor((far + 1e-3) / step_len)) + 1);
      }
      ray_dt[ray] = dt;
      ray_k0[ray] = k_first;
      ray_steps[ray] = steps;
    }
  }
  // The march: every step k = k_first … steps at t = k dt, a crossing at each inside → outside
  // change; the last one's bracket is kept.
  std::vector<int> ray_crossings(n_rays);
  size_t marched = 0;
#if CT2DEM_SHAPE_X86
  // Four rays at a time in AVX2 where the CPU has it (MarchFour: the same crossings).
  if (simd && !cls.empty() && nx * ny * nz < (int64_t{1} << 31)) {
    for (; marched < n_rays; marched += 4) {
      size_t ray[4];
      int cr[4];
      double ti[4], to[4];
      for (size_t l = 0; l < 4; ++l) ray[l] = std::min(marched + l, n_rays - 1);
      MarchFour(field, cls.data(), q0, ray_dq.data(), ray_dt.data(), ray_k0.data(),
                ray_steps.data(), ray, !centre_outside, cr, ti, to);
      for (size_t l = 0; l < 4 && marched + l < n_rays; ++l) {
        ray_crossings[marched + l] = cr[l];
        ray_in[marched + l] = ti[l];
        ray_out[marched + l] = to[l];
      }
    }
  }
#endif
  for (size_t ray = marched; ray < n_rays; ++ray) {
    const double* dq = ray_dq.data() + 3 * ray;
    const double dt = ray_dt[ray];
    // f(t) > 0, looking at the cell's sign class first (ClassifyCells): the same answer,
    // but most steps lie in cells wholly inside or outside and need no interpolation.
    auto inside_at = [&](double t) {
      const double x = q0[0] + t * dq[0], y = q0[1] + t * dq[1], z = q0[2] + t * dq[2];
      if (!cls.empty() && x >= 0 && y >= 0 && z >= 0 && x <= nx - 1 && y <= ny - 1 && z <= nz - 1) {
        const int64_t x0 = std::min<int64_t>(static_cast<int64_t>(x), nx - 2);
        const int64_t y0 = std::min<int64_t>(static_cast<int64_t>(y), ny - 2);
        const int64_t z0 = std::min<int64_t>(static_cast<int64_t>(z), nz - 2);
        const int8_t c = cls[static_cast<size_t>((z0 * ny + y0) * nx + x0)];
        if (c != 0) return c > 0;
      }
      return field.Sample(x, y, z) > 0;
    };
    bool inside = !centre_outside;
    int crossings = 0;
    double t_in = 0, t_out = 0;
    for (int k = ray_k0[ray]; k <= ray_steps[ray]; ++k) {
      const double t = k * dt;
      const bool now_inside = inside_at(t);
      if (inside && !now_inside) {
        ++crossings;
        t_in = t - dt;
        t_out = t;
      }
      inside = now_inside;
    }
    ray_crossings[ray] = crossings;
    ray_in[ray] = t_in;
    ray_out[ray] = t_out;
  }
  for (size_t ray = 0; ray < n_rays; ++ray) {
    if (ray_crossings[ray] == 0) {
      throw NumericalError(fmt::format(
          "shape: grain {}: a ray from the centroid never leaves the grain's surface (the "
          "centroid lies outside the grain)",
          id));
    }
    if (ray_crossings[ray] > 1 || centre_outside) ++multi;
  }
  // Root in each half-voxel bracket by the Illinois variant of regula falsi (superlinear on the
  // smooth blurred field, never leaves the bracket, and fa > 0 ≥ fb keeps fa − fb > 0), then a
  // last secant step: 8 samples per ray to ~1e-5 voxel, where 10 bisections and a secant step
  // took 12 samples to ~1e-4 voxel. Four rays in lock step, the updates as selects: one ray's
  // samples depend on each other (and which side a sample falls on is a coin toss for the
  // branch predictor), four rays' do not; each ray's arithmetic is the same as alone.
  constexpr size_t kLanes = 4;
#if CT2DEM_SHAPE_X86
  // The same refinement in AVX2 where the CPU has it (the same values, see RefineFour): the
  // eight samples of four rays as vectors, ~2x faster.
  if (simd && nx * ny * nz < (int64_t{1} << 31)) {
    for (size_t r0 = 0; r0 < n_rays; r0 += kLanes) {
      size_t ray[kLanes];
      double root[kLanes];
      for (size_t l = 0; l < kLanes; ++l) ray[l] = std::min(r0 + l, n_rays - 1);
      RefineFour(field, q0, ray_dq.data(), ray_in.data(), ray_out.data(), ray, root);
      for (size_t l = 0; l < kLanes && r0 + l < n_rays; ++l) samples[r0 + l] = root[l];
    }
  }
  for (size_t r0 = simd && nx * ny * nz < (int64_t{1} << 31) ? n_rays : 0; r0 < n_rays;
       r0 += kLanes) {
#else
  for (size_t r0 = 0; r0 < n_rays; r0 += kLanes) {
#endif
    size_t ray[kLanes];
    double a[kLanes], b[kLanes], fa[kLanes], fb[kLanes];
    int side[kLanes];
    auto f_at = [&](size_t r, double t) {
      const double* dq = ray_dq.data() + 3 * r;
      return field.Sample(q0[0] + t * dq[0], q0[1] + t * dq[1], q0[2] + t * dq[2]);
    };
    for (size_t l = 0; l < kLanes; ++l) {
      ray[l] = std::min(r0 + l, n_rays - 1);  // the last group repeats its last ray
      a[l] = ray_in[ray[l]];
      b[l] = ray_out[ray[l]];
      fa[l] = f_at(ray[l], a[l]);
      fb[l] = f_at(ray[l], b[l]);
      if (!(fa[l] > 0)) fa[l] = 1e-30;  // the class test said inside; guard against fa ≤ 0
      if (fb[l] > 0) fb[l] = 0;
      side[l] = 0;
    }
    for (int it = 0; it < 6; ++it) {
      for (size_t l = 0; l < kLanes; ++l) {
        const double m = (fa[l] * b[l] - fb[l] * a[l]) / (fa[l] - fb[l]);
        const double fm = f_at(ray[l], m);
        const bool pos = fm > 0;
        const double fa_halved = side[l] == 1 ? fa[l] * 0.5 : fa[l];
        const double fb_halved = side[l] == -1 ? fb[l] * 0.5 : fb[l];
        a[l] = pos ? m : a[l];
        b[l] = pos ? b[l] : m;
        fa[l] = pos ? fm : fa_halved;
        fb[l] = pos ? fb_halved : fm;
        side[l] = pos ? -1 : 1;
      }
    }
    for (size_t l = 0; l < kLanes && r0 + l < n_rays; ++l) {
      samples[r0 + l] = (fa[l] * b[l] - fb[l] * a[l]) / (fa[l] - fb[l]);
    }
  }
  fit.info.multi_crossing_rays = multi;
  rec.star_shaped = multi == 0;
  fit.info.t_rays = Seconds() - t0;
  t0 = Seconds();

  // Analysis and degree choice. On the Gauss–Legendre grid the samples split discretely
  // orthogonally into the degree-L_a fit and a residual, so the weighted RMS error of the fit
  // truncated at L is sqrt(res² + Σ_{l>L} c_lm² / 4π), exactly, without re-synthesis.
  std::vector<double> c = grid.Analyze(samples);
  {
    // The 0.5 level of a Gaussian-smoothed indicator moves inwards by σ² H (H the mean
    // curvature; the blur is the heat equation run for t = σ²/2 and the level set of an erf
    // profile moves with normal speed 2H), i.e. −σ²/R for a ball: −0.85 % of volume at R = 15
    // voxels. Undo it to first order from the curvature of the first fit, along each ray. Grey
    // values carry the scanner's and imaging's blur too (--gray-blur), which adds in quadrature.
    const double sigma_vox =
        from_mask ? options.smoothing : std::hypot(options.smoothing, options.gray_blur);
    const double sigma = sigma_vox * h;
    const CurvatureFields cf = Curvatures(grid.SynthesizeFields(c), grid);
    for (size_t k = 0; k < samples.size(); ++k) {
      samples[k] += sigma * sigma * cf.mean[k] / std::max(cf.cos_radial[k], 0.2);
    }
    c = grid.Analyze(samples);
  }
  std::vector<double> synth = grid.Synthesize(c);
  for (size_t k = 0; k < samples.size(); ++k) synth[k] = samples[k] - synth[k];
  const double res = grid.WeightedRms(synth);
  int degree = analysis_degree;
  double rms = res;
  if (options.target_error > 0) {
    std::vector<double> tail(static_cast<size_t>(analysis_degree) + 2, 0.0);
    for (int l = analysis_degree; l >= 0; --l) {
      double e = 0;
      for (int m = -l; m <= l; ++m)
        e += c[static_cast<size_t>(sh::Index(l, m))] * c[static_cast<size_t>(sh::Index(l, m))];
      tail[static_cast<size_t>(l)] = tail[static_cast<size_t>(l) + 1] + e;
    }
    const double target = options.target_error * h;
    for (int l = 1; l <= analysis_degree; ++l) {
      const double e =
          std::sqrt(res * res + tail[static_cast<size_t>(l) + 1] / (4 * std::numbers::pi));
      if (e <= target || l == analysis_degree) {
        degree = l;
        rms = e;
        break;
      }
    }
    if (rms > target) {
      LogWarning(
          "grain {}: RMS error {:.3f} voxels at the largest allowed degree {} is above "
          "--target-error {}",
          id, rms / h, degree, options.target_error);
    }
  }
  c.resize(static_cast<size_t>(sh::CoefficientCount(degree)));
  rec.degree = degree;
  rec.coefficients = c;
  rec.fit_rms = rms;
  fit.info.t_transform = Seconds() - t0;

  FinishRecord(rec, options, transforms, &fit.info);

  const double v_vox = static_cast<double>(pts.size()) * s[0] * s[1] * s[2];
  fit.info.volume_vs_voxels = (rec.volume - v_vox) / v_vox;
  if (!rec.star_shaped) {
    LogWarning(
        "grain {}: not star-shaped ({} of {} rays cross the surface more than once); "
        "fitted to the outermost crossing, SH volume differs from the voxel volume by "
        "{:+.1f} %",
        id, multi, grid.size(), 100 * fit.info.volume_vs_voxels);
  }
  return fit;
}

GrainFit FitMesh(const TriangleMesh& mesh, uint32_t id, const FitOptions& options, double lambda,
                 TransformCache& transforms) {
  const MeshCheck check = CheckMesh(mesh, false);
  if (!check.ok()) Bad(id, check.problem);
  // Volume moments by tetrahedra from a reference point o: a tetrahedron (0, a, b, c) of
  // volume v has first moment v (a + b + c)/4 and second moment v/20 (Σ p pᵀ + s sᵀ),
  // s = a + b + c, summed over its corners.
  Eigen::Vector3d o = Eigen::Vector3d::Zero();
  for (const auto& v : mesh.vertices) o += Eigen::Vector3d(v[0], v[1], v[2]);
  o /= static_cast<double>(mesh.vertices.size());
  double vol = 0;
  Eigen::Vector3d m1 = Eigen::Vector3d::Zero();
  Eigen::Matrix3d m2 = Eigen::Matrix3d::Zero();
  for (const auto& f : mesh.faces) {
    Eigen::Vector3d p[3];
    for (int k = 0; k < 3; ++k) {
      const auto& v = mesh.vertices[static_cast<size_t>(f[static_cast<size_t>(k)])];
      p[k] = Eigen::Vector3d(v[0], v[1], v[2]) - o;
    }
    const double v = p[0].dot(p[1].cross(p[2])) / 6.0;
    const Eigen::Vector3d sum = p[0] + p[1] + p[2];
    vol += v;
    m1 += v * sum / 4.0;
    m2 += v / 20.0 *
          (p[0] * p[0].transpose() + p[1] * p[1].transpose() + p[2] * p[2].transpose() +
           sum * sum.transpose());
  }
  const Eigen::Vector3d c_rel = m1 / vol;
  const Eigen::Matrix3d cov = m2 / vol - c_rel * c_rel.transpose();
  Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> eig(cov);
  Eigen::Matrix3d axes;
  for (int k = 0; k < 3; ++k) axes.col(k) = eig.eigenvectors().col(2 - k);
  // Same sign convention as PrincipalFrame, with the vertices standing in for the voxels.
  for (int k = 0; k < 2; ++k) {
    double third = 0;
    for (const auto& v : mesh.vertices) {
      third += std::pow((Eigen::Vector3d(v[0], v[1], v[2]) - o - c_rel).dot(axes.col(k)), 3);
    }
    Eigen::Index i_max;
    axes.col(k).cwiseAbs().maxCoeff(&i_max);
    const bool flip = std::abs(third) > 1e-12 * std::pow(std::sqrt(eig.eigenvalues()(2)), 3) *
                                            static_cast<double>(mesh.vertices.size())
                          ? third < 0
                          : axes(i_max, k) < 0;
    if (flip) axes.col(k) = -axes.col(k);
  }
  axes.col(2) = axes.col(0).cross(axes.col(1));
  GrainFit fit;
  ShapeRecord& rec = fit.record;
  rec.id = id;
  for (int r = 0; r < 3; ++r) {
    rec.centroid[static_cast<size_t>(r)] = o(r) + c_rel(r);
    for (int k = 0; k < 3; ++k) rec.rotation[static_cast<size_t>(r * 3 + k)] = axes(r, k);
  }
  const size_t nv = mesh.vertices.size();
  std::vector<double> theta(nv), phi(nv), radius(nv);
  TriangleMesh local;
  local.faces = mesh.faces;
  local.vertices.resize(nv);
  for (size_t i = 0; i < nv; ++i) {
    const auto& v = mesh.vertices[i];
    const Eigen::Vector3d q = axes.transpose() * (Eigen::Vector3d(v[0], v[1], v[2]) - o - c_rel);
    local.vertices[i] = {q(0), q(1), q(2)};
    radius[i] = q.norm();
    theta[i] = std::acos(std::clamp(q(2) / radius[i], -1.0, 1.0));
    phi[i] = std::atan2(q(1), q(0));
  }
  rec.star_shaped = IsRadialGraph(local);
  const int degree = options.degree;
  if (lambda == 0 && nv < static_cast<size_t>(sh::CoefficientCount(degree))) {
    Bad(id,
        fmt::format("mesh has {} vertices, too few for SH degree {} without --lambda", nv, degree));
  }
  rec.degree = degree;
  rec.coefficients = FitLeastSquares(degree, theta, phi, radius, lambda);
  double sum = 0;
  for (size_t i = 0; i < nv; ++i) {
    const double e = sh::Evaluate(degree, rec.coefficients, theta[i], phi[i]) - radius[i];
    sum += e * e;
  }
  rec.fit_rms = std::sqrt(sum / static_cast<double>(nv));
  fit.info.voxel_count = 0;
  fit.info.analysis_degree = degree;
  FinishRecord(rec, options, transforms);
  fit.info.volume_vs_voxels = (rec.volume - vol) / vol;  // against the input mesh's volume
  fit.info.multi_crossing_rays = rec.star_shaped ? 0 : 1;
  return fit;
}

}  // namespace ct2dem::shape
