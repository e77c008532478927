#include "packing/internal/envelope.h"

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <limits>
#include <vector>

#include "core/error.h"

namespace ct2dem::packing::internal {
namespace {

constexpr float kFar = 1e30f;

// One-dimensional squared distance transform of a sampled function (Felzenszwalb & Huttenlocher,
// "Distance transforms of sampled functions", Theory of Computing 8, 2012, Algorithm 1).
void Transform1d(const float* f, float* d, int64_t n, std::vector<int64_t>& v,
                 std::vector<double>& z) {
  v.resize(static_cast<size_t>(n));
  z.resize(static_cast<size_t>(n) + 1);
  const double inf = std::numeric_limits<double>::infinity();
  int64_t k = -1;
  for (int64_t q = 0; q < n; ++q) {
    if (f[q] >= kFar) continue;  // no site here
    const double fq = static_cast<double>(f[q]) + static_cast<double>(q * q);
    for (;;) {
      if (k < 0) {
        k = 0;
        v[0] = q;
        z[0] = -inf;
        z[1] = inf;
        break;
      }
      const int64_t p = v[static_cast<size_t>(k)];
      const double s = (fq - (static_cast<double>(f[p]) + static_cast<double>(p * p))) /
                       static_cast<double>(2 * (q - p));
      if (s <= z[static_cast<size_t>(k)]) {
        --k;
        continue;
      }
      ++k;
      v[static_cast<size_t>(k)] = q;
      z[static_cast<size_t>(k)] = s;
      z[static_cast<size_t>(k) + 1] = inf;
      break;
    }
  }
  if (k < 0) {
    std::fill(d, d + n, kFar);
    return;
  }
  k = 0;
  for (int64_t q = 0; q < n; ++q) {
    while (z[static_cast<size_t>(k) + 1] < static_cast<double>(q)) ++k;
    const int64_t p = v[static_cast<size_t>(k)];
    d[q] = static_cast<float>((q - p) * (q - p)) + f[p];
  }
}

}  // namespace

namespace {
// Voxel arrays reused across the agglomerates packed by one thread: fresh multi-megabyte
// allocations cost more in page faults than the transforms themselves.
struct Scratch {
  std::vector<float> clearance, d2_reach, d2_out, d2_boundary, line, out;
  std::vector<uint8_t> reach, outside, boundary, coarse, cls;
  std::vector<size_t> stack;
  std::vector<int64_t> v;
  std::vector<double> z;
};
Scratch& ThreadScratch() {
  thread_local Scratch scratch;
  return scratch;
}

void TransformInto(const std::vector<uint8_t>& seeds, int64_t nx, int64_t ny, int64_t nz,
                   std::vector<float>& g) {
  Scratch& sc = ThreadScratch();
  g.resize(seeds.size());
  for (size_t i = 0; i < seeds.size(); ++i) g[i] = seeds[i] ? 0.f : kFar;
  std::vector<float>& line = sc.line;
  std::vector<float>& out = sc.out;
  std::vector<int64_t>& v = sc.v;
  std::vector<double>& z = sc.z;
  auto pass = [&](int64_t n, int64_t count, auto index) {
    line.resize(static_cast<size_t>(n));
    out.resize(static_cast<size_t>(n));
    for (int64_t c = 0; c < count; ++c) {
      for (int64_t i = 0; i < n; ++i) line[static_cast<size_t>(i)] = g[index(c, i)];
      Transform1d(line.data(), out.data(), n, v, z);
      for (int64_t i = 0; i < n; ++i) g[index(c, i)] = out[static_cast<size_t>(i)];
    }
  };
  pass(nx, ny * nz, [&](int64_t c, int64_t i) { return static_cast<size_t>(c * nx + i); });
  pass(ny, nx * nz, [&](int64_t c, int64_t i) {
    const int64_t x = c % nx, zz = c / nx;
    return static_cast<size_t>((zz * ny + i) * nx + x);
  });
  pass(nz, nx * ny, [&](int64_t c, int64_t i) { return static_cast<size_t>(i * nx * ny + c); });
}
}  // namespace

std::vector<float> SquaredDistanceTransform(const std::vector<uint8_t>& seeds, int64_t nx,
                                            int64_t ny, int64_t nz) {
  std::vector<float> g;
  TransformInto(seeds, nx, ny, nz, g);
  return g;
}

// The first implementation (three full distance transforms), kept as the reference that
// tests/packing compares MeasureEnvelope with.
EnvelopeMetrics MeasureEnvelopeReference(const std::vector<Eigen::Vector3d>& x,
                                         const std::vector<double>& r, double probe, double voxel,
                                         double depth, const TriangleMesh& mesh,
                                         const MeshQuery* query, size_t max_voxels) {
  EnvelopeMetrics out;
  if (x.empty()) return out;
  Eigen::Vector3d lo = x[0], hi = x[0];
  double rmax = 0;
  for (size_t i = 0; i < x.size(); ++i) {
    lo = lo.cwiseMin(x[i] - Eigen::Vector3d::Constant(r[i]));
    hi = hi.cwiseMax(x[i] + Eigen::Vector3d::Constant(r[i]));
    rmax = std::max(rmax, r[i]);
  }
  double h = voxel;
  int64_t n[3];
  Eigen::Vector3d origin;
  for (;;) {
    // Margin: probe + 2 voxels, so every border voxel is a free probe position.
    const double margin = probe + 2 * h;
    // The odd sub-voxel shift keeps ball centres off voxel centres: lattice-aligned centres make
    // voxel counts of a ball biased (1.7 % low at 8 voxels per radius).
    origin = lo - Eigen::Vector3d::Constant(margin) - Eigen::Vector3d(0.377, 0.619, 0.233) * h;
    for (int a = 0; a < 3; ++a)
      n[a] = static_cast<int64_t>(std::ceil((hi[a] - lo[a] + 2 * margin) / h)) + 1;
    if (static_cast<double>(n[0]) * n[1] * n[2] <= static_cast<double>(max_voxels)) break;
    h *= 1.15;
  }
  out.voxel = h;
  const int64_t nx = n[0], ny = n[1], nz = n[2];
  const size_t total = static_cast<size_t>(nx * ny * nz);
  auto idx = [&](int64_t i, int64_t j, int64_t k) {
    return static_cast<size_t>((k * ny + j) * nx + i);
  };
  auto centre = [&](int64_t i, int64_t j, int64_t k) {
    return Eigen::Vector3d(origin.x() + h * i, origin.y() + h * j, origin.z() + h * k);
  };
  // Clearance = distance to the union of balls (≤ 0 inside a ball), only where it is < probe.
  Scratch& sc = ThreadScratch();
  std::vector<float>& clearance = sc.clearance;
  clearance.assign(total, kFar);
  for (size_t b = 0; b < x.size(); ++b) {
    const double reach = r[b] + probe + h;
    int64_t a0[3], a1[3];
    for (int a = 0; a < 3; ++a) {
      a0[a] =
          std::max<int64_t>(0, static_cast<int64_t>(std::floor((x[b][a] - reach - origin[a]) / h)));
      a1[a] = std::min<int64_t>(n[a] - 1,
                                static_cast<int64_t>(std::ceil((x[b][a] + reach - origin[a]) / h)));
    }
    for (int64_t k = a0[2]; k <= a1[2]; ++k) {
      for (int64_t j = a0[1]; j <= a1[1]; ++j) {
        for (int64_t i = a0[0]; i <= a1[0]; ++i) {
          const float c = static_cast<float>((centre(i, j, k) - x[b]).norm() - r[b]);
          float& cl = clearance[idx(i, j, k)];
          cl = std::min(cl, c);
        }
      }
    }
  }
  // Probe centres reachable from outside: flood fill through voxels of clearance ≥ probe.
  std::vector<uint8_t>& reach = sc.reach;
  reach.assign(total, 0);
  std::vector<size_t> stack;
  const float probe_f = static_cast<float>(probe);
  auto push = [&](int64_t i, int64_t j, int64_t k) {
    const size_t id = idx(i, j, k);
    if (!reach[id] && clearance[id] >= probe_f) {
      reach[id] = 1;
      stack.push_back(id);
    }
  };
  for (int64_t k = 0; k < nz; ++k) {
    for (int64_t j = 0; j < ny; ++j) {
      for (int64_t i = 0; i < nx; ++i) {
        if (i == 0 || j == 0 || k == 0 || i == nx - 1 || j == ny - 1 || k == nz - 1) push(i, j, k);
      }
    }
  }
  while (!stack.empty()) {
    const size_t id = stack.back();
    stack.pop_back();
    const int64_t i = static_cast<int64_t>(id % static_cast<size_t>(nx));
    const int64_t j =
        static_cast<int64_t>((id / static_cast<size_t>(nx)) % static_cast<size_t>(ny));
    const int64_t k = static_cast<int64_t>(id / static_cast<size_t>(nx * ny));
    if (i > 0) push(i - 1, j, k);
    if (i < nx - 1) push(i + 1, j, k);
    if (j > 0) push(i, j - 1, k);
    if (j < ny - 1) push(i, j + 1, k);
    if (k > 0) push(i, j, k - 1);
    if (k < nz - 1) push(i, j, k + 1);
  }
  // Outside the envelope: within `probe` of a reachable probe centre (and not in a ball).
  std::vector<float>& d2_reach = sc.d2_reach;
  TransformInto(reach, nx, ny, nz, d2_reach);
  // The reachable probe centres are voxel centres, up to half a voxel diagonal short of the true
  // boundary of the free region; the slack makes a single ball's envelope the ball (tests).
  const double reach_vox = probe / h + 0.5;
  const float probe_vox2 = static_cast<float>(reach_vox * reach_vox);
  std::vector<uint8_t>& outside = sc.outside;
  outside.assign(total, 0);
  size_t envelope_count = 0, union_count = 0;
  for (size_t id = 0; id < total; ++id) {
    outside[id] = (d2_reach[id] <= probe_vox2 && clearance[id] > 0) ? 1 : 0;
    if (!outside[id]) ++envelope_count;
    if (clearance[id] <= 0) ++union_count;
  }
  const double h3 = h * h * h;
  out.union_volume = static_cast<double>(union_count) * h3;
  // Binary counts: with ball centres at random sub-voxel positions they are unbiased, and the
  // noise of each ball cap averages out over the many balls of an agglomerate (tests/packing).
  out.envelope_volume = static_cast<double>(envelope_count) * h3;
  // Interior: envelope voxels deeper than `depth` below the envelope surface.
  std::vector<float>& d2_out = sc.d2_out;
  TransformInto(outside, nx, ny, nz, d2_out);
  const float depth_vox2 = static_cast<float>((depth / h) * (depth / h));
  size_t interior = 0, covered = 0;
  std::vector<uint8_t>& boundary = sc.boundary;
  boundary.assign(total, 0);
  std::vector<Eigen::Vector3d> boundary_points;
  for (int64_t k = 0; k < nz; ++k) {
    for (int64_t j = 0; j < ny; ++j) {
      for (int64_t i = 0; i < nx; ++i) {
        const size_t id = idx(i, j, k);
        if (outside[id]) continue;
        if (d2_out[id] >= depth_vox2) {
          ++interior;
          if (clearance[id] <= 0) ++covered;
        }
        // A boundary voxel has an outside 6-neighbour (the grid border is always outside).
        const bool b = (i > 0 && outside[id - 1]) || (i < nx - 1 && outside[id + 1]) ||
                       (j > 0 && outside[id - static_cast<size_t>(nx)]) ||
                       (j < ny - 1 && outside[id + static_cast<size_t>(nx)]) ||
                       (k > 0 && outside[id - static_cast<size_t>(nx * ny)]) ||
                       (k < nz - 1 && outside[id + static_cast<size_t>(nx * ny)]);
        if (b) {
          boundary[id] = 1;
          boundary_points.push_back(centre(i, j, k));
        }
      }
    }
  }
  out.interior_volume = static_cast<double>(interior) * h3;
  out.interior_solid_fraction =
      interior ? static_cast<double>(covered) / static_cast<double>(interior) : 0;
  if (!query) return out;
  // Distances: envelope boundary → surface exactly; surface samples → envelope boundary by the
  // distance transform of the boundary voxels. Both sample sets are thinned to ≤ kSamples.
  constexpr size_t kSamples = 2500;
  double max_d = 0, sum_d2 = 0;
  size_t count = 0;
  const size_t step_b = std::max<size_t>(1, boundary_points.size() / kSamples);
  for (size_t s = 0; s < boundary_points.size(); s += step_b) {
    const double d = query->Closest(boundary_points[s], nullptr);
    max_d = std::max(max_d, d);
    sum_d2 += d * d;
    ++count;
  }
  std::vector<float>& d2_boundary = sc.d2_boundary;
  TransformInto(boundary, nx, ny, nz, d2_boundary);
  std::vector<Eigen::Vector3d> samples;
  samples.reserve(mesh.vertices.size() + mesh.faces.size());
  for (const auto& v : mesh.vertices) samples.emplace_back(v[0], v[1], v[2]);
  for (const auto& f : mesh.faces) {
    Eigen::Vector3d c = Eigen::Vector3d::Zero();
    for (int32_t v : f) c += Eigen::Vector3d(mesh.vertices[static_cast<size_t>(v)].data());
    samples.push_back(c / 3.0);
  }
  const size_t step_s = std::max<size_t>(1, samples.size() / kSamples);
  for (size_t s = 0; s < samples.size(); s += step_s) {
    int64_t c[3];
    double off2 = 0;
    for (int a = 0; a < 3; ++a) {
      const double u = (samples[s][a] - origin[a]) / h;
      c[a] = std::clamp<int64_t>(std::llround(u), 0, n[a] - 1);
      off2 += (u - static_cast<double>(c[a])) * (u - static_cast<double>(c[a]));
    }
    const float dv = d2_boundary[idx(c[0], c[1], c[2])];
    // A sample outside the grid (impossible for a grain that contains its balls) is skipped.
    if (dv >= kFar) continue;
    const double d = h * std::sqrt(static_cast<double>(dv));
    (void)off2;
    max_d = std::max(max_d, d);
    sum_d2 += d * d;
    ++count;
  }
  out.hausdorff = max_d;
  out.rms_distance = count ? std::sqrt(sum_d2 / static_cast<double>(count)) : 0;
  return out;
}

namespace {

// Spans (dy, dz, half-width in x) of the digital ball {d : |d|² ≤ radius2} (voxel units).
struct Span {
  int dy, dz, half;
};
std::vector<Span> BallSpans(double radius2) {
  std::vector<Span> spans;
  const int reach = static_cast<int>(std::floor(std::sqrt(radius2)));
  for (int dz = -reach; dz <= reach; ++dz) {
    for (int dy = -reach; dy <= reach; ++dy) {
      const double rest = radius2 - dy * dy - dz * dz;
      if (rest < 0) continue;
      int half = static_cast<int>(std::floor(std::sqrt(rest)));
      // Guard the float rounding of the square root: the span must be exactly the integer
      // solutions of dx² ≤ rest, as the distance transform threshold it replaces.
      while (static_cast<double>((half + 1) * (half + 1)) <= rest) ++half;
      while (half > 0 && static_cast<double>(half * half) > rest) --half;
      spans.push_back({dy, dz, half});
    }
  }
  return spans;
}

// Nearest neighbour among fixed points by rings of cubic cells (exact).
class PointGrid {
 public:
  PointGrid(const std::vector<Eigen::Vector3d>& points, double cell) : points_(points) {
    lower_ = points[0];
    Eigen::Vector3d upper = points[0];
    for (const auto& p : points) {
      lower_ = lower_.cwiseMin(p);
      upper = upper.cwiseMax(p);
    }
    cell_ = cell;
    for (;;) {
      for (int a = 0; a < 3; ++a)
        dims_[a] = static_cast<int64_t>((upper[a] - lower_[a]) / cell_) + 1;
      if (static_cast<double>(dims_[0]) * dims_[1] * dims_[2] <=
          4.0 * static_cast<double>(points.size()) + 64)
        break;
      cell_ *= 1.3;
    }
    start_.assign(static_cast<size_t>(dims_[0] * dims_[1] * dims_[2]) + 1, 0);
    std::vector<size_t> cell_of(points.size());
    for (size_t i = 0; i < points.size(); ++i) {
      cell_of[i] = Cell(points[i]);
      ++start_[cell_of[i] + 1];
    }
    for (size_t c = 0; c + 1 < start_.size(); ++c) start_[c + 1] += start_[c];
    items_.resize(points.size());
    std::vector<uint32_t> fill(start_.begin(), start_.end() - 1);
    for (size_t i = 0; i < points.size(); ++i)
      items_[fill[cell_of[i]]++] = static_cast<uint32_t>(i);
  }

  // Distance from p to the nearest point.
  double Nearest(const Eigen::Vector3d& p) const {
    int64_t c[3];
    for (int a = 0; a < 3; ++a) c[a] = static_cast<int64_t>(std::floor((p[a] - lower_[a]) / cell_));
    double best2 = std::numeric_limits<double>::infinity();
    const int64_t max_ring = std::max({dims_[0], dims_[1], dims_[2]}) +
                             std::max<int64_t>({std::abs(c[0]), std::abs(c[1]), std::abs(c[2])});
    for (int64_t k = 0; k <= max_ring; ++k) {
      for (int64_t z = c[2] - k; z <= c[2] + k; ++z) {
        if (z < 0 || z >= dims_[2]) continue;
        for (int64_t y = c[1] - k; y <= c[1] + k; ++y) {
          if (y < 0 || y >= dims_[1]) continue;
          const bool face = std::abs(z - c[2]) == k || std::abs(y - c[1]) == k;
          for (int64_t x = c[0] - k; x <= c[0] + k; x += (face || k == 0) ? 1 : 2 * k) {
            if (x < 0 || x >= dims_[0]) continue;
            const size_t cell = static_cast<size_t>((z * dims_[1] + y) * dims_[0] + x);
            for (uint32_t i = start_[cell]; i < start_[cell + 1]; ++i)
              best2 = std::min(best2, (points_[items_[i]] - p).squaredNorm());
          }
        }
      }
      // Points in cells beyond ring k are farther than k cells from p.
      if (best2 <= (static_cast<double>(k) * cell_) * (static_cast<double>(k) * cell_)) break;
    }
    return std::sqrt(best2);
  }

 private:
  size_t Cell(const Eigen::Vector3d& p) const {
    int64_t c[3];
    for (int a = 0; a < 3; ++a)
      c[a] = std::clamp<int64_t>(static_cast<int64_t>((p[a] - lower_[a]) / cell_), 0, dims_[a] - 1);
    return static_cast<size_t>((c[2] * dims_[1] + c[1]) * dims_[0] + c[0]);
  }

  const std::vector<Eigen::Vector3d>& points_;
  Eigen::Vector3d lower_;
  double cell_ = 1;
  int64_t dims_[3] = {1, 1, 1};
  std::vector<uint32_t> start_, items_;
};

}  // namespace

EnvelopeMetrics MeasureEnvelope(const std::vector<Eigen::Vector3d>& x, const std::vector<double>& r,
                                double probe, double voxel, double depth, const TriangleMesh& mesh,
                                const MeshQuery* query, size_t max_voxels) {
  EnvelopeMetrics out;
  if (x.empty()) return out;
  Eigen::Vector3d lo = x[0], hi = x[0];
  for (size_t i = 0; i < x.size(); ++i) {
    lo = lo.cwiseMin(x[i] - Eigen::Vector3d::Constant(r[i]));
    hi = hi.cwiseMax(x[i] + Eigen::Vector3d::Constant(r[i]));
  }
  double h = voxel;
  int64_t n[3];
  Eigen::Vector3d origin;
  for (;;) {
    // Same grid as the reference: margin probe + 2 voxels, odd sub-voxel shift.
    const double margin = probe + 2 * h;
    origin = lo - Eigen::Vector3d::Constant(margin) - Eigen::Vector3d(0.377, 0.619, 0.233) * h;
    for (int a = 0; a < 3; ++a)
      n[a] = static_cast<int64_t>(std::ceil((hi[a] - lo[a] + 2 * margin) / h)) + 1;
    if (static_cast<double>(n[0]) * n[1] * n[2] <= static_cast<double>(max_voxels)) break;
    h *= 1.15;
  }
  out.voxel = h;
  const int64_t nx = n[0], ny = n[1], nz = n[2];
  const size_t total = static_cast<size_t>(nx * ny * nz);
  const auto sx = static_cast<size_t>(nx), sxy = static_cast<size_t>(nx * ny);
  auto idx = [&](int64_t i, int64_t j, int64_t k) {
    return static_cast<size_t>((k * ny + j) * nx + i);
  };
  Scratch& sc = ThreadScratch();
  // Voxel classes from the clearance c (distance to the union of balls) of the reference: 0 in a
  // ball (c ≤ 0), 1 near one (0 < c < probe), 2 free (c ≥ probe). Only these thresholds are used,
  // so each ball writes two x-spans per row of its sphere of influence, bounded by square roots
  // once per row instead of a distance per voxel.
  enum : uint8_t { kInBall = 0, kNear = 1, kFree = 2 };
  std::vector<uint8_t>& cls = sc.cls;
  cls.assign(total, kFree);
  for (size_t b = 0; b < x.size(); ++b) {
    const Eigen::Vector3d u = (x[b] - origin) / h;  // centre in voxel units
    const double r_in = r[b] / h, r_out = (r[b] + probe) / h;
    const int64_t k0 = std::max<int64_t>(0, static_cast<int64_t>(std::ceil(u.z() - r_out)));
    const int64_t k1 = std::min<int64_t>(nz - 1, static_cast<int64_t>(std::floor(u.z() + r_out)));
    for (int64_t k = k0; k <= k1; ++k) {
      const double dz = static_cast<double>(k) - u.z();
      const double rz2 = r_out * r_out - dz * dz;
      if (rz2 < 0) continue;
      const double ry = std::sqrt(rz2);
      const int64_t j0 = std::max<int64_t>(0, static_cast<int64_t>(std::ceil(u.y() - ry)));
      const int64_t j1 = std::min<int64_t>(ny - 1, static_cast<int64_t>(std::floor(u.y() + ry)));
      for (int64_t j = j0; j <= j1; ++j) {
        const double dy = static_cast<double>(j) - u.y();
        const double yz2 = dy * dy + dz * dz;
        uint8_t* row = cls.data() + idx(0, j, k);
        // Near span: |d| < r_out (strict, as c < probe).
        const double so2 = r_out * r_out - yz2;
        if (so2 <= 0) continue;
        const double so = std::sqrt(so2);
        int64_t i0 = static_cast<int64_t>(std::floor(u.x() - so)) + 1;
        int64_t i1 = static_cast<int64_t>(std::ceil(u.x() + so)) - 1;
        i0 = std::max<int64_t>(i0, 0);
        i1 = std::min<int64_t>(i1, nx - 1);
        for (int64_t i = i0; i <= i1; ++i) row[i] = std::min<uint8_t>(row[i], kNear);
        // Ball span: |d| ≤ r_in.
        const double si2 = r_in * r_in - yz2;
        if (si2 < 0) continue;
        const double si = std::sqrt(si2);
        const int64_t m0 = std::max<int64_t>(0, static_cast<int64_t>(std::ceil(u.x() - si)));
        const int64_t m1 = std::min<int64_t>(nx - 1, static_cast<int64_t>(std::floor(u.x() + si)));
        if (m1 >= m0) std::fill_n(row + m0, m1 - m0 + 1, uint8_t{kInBall});
      }
    }
  }
  // Probe centres reachable from outside: flood fill through free voxels from the grid border,
  // by x-runs (a scanline fill: one stack entry per run, not per voxel).
  std::vector<uint8_t>& reach = sc.reach;
  reach.assign(total, 0);
  std::vector<size_t>& stack = sc.stack;
  stack.clear();
  auto seed = [&](size_t id) {
    if (!reach[id] && cls[id] == kFree) stack.push_back(id);
  };
  for (int64_t k = 0; k < nz; ++k) {
    for (int64_t j = 0; j < ny; ++j) {
      if (j == 0 || k == 0 || j == ny - 1 || k == nz - 1) {
        for (int64_t i = 0; i < nx; ++i) seed(idx(i, j, k));
      } else {
        seed(idx(0, j, k));
        seed(idx(nx - 1, j, k));
      }
    }
  }
  while (!stack.empty()) {
    const size_t id = stack.back();
    stack.pop_back();
    if (reach[id]) continue;
    const size_t row0 = id - id % sx;
    const int64_t j = static_cast<int64_t>((id / sx) % static_cast<size_t>(ny));
    const int64_t k = static_cast<int64_t>(id / sxy);
    size_t a = id, e = id;  // the run [a, e]
    while (a > row0 && !reach[a - 1] && cls[a - 1] == kFree) --a;
    while (e + 1 < row0 + sx && !reach[e + 1] && cls[e + 1] == kFree) ++e;
    std::fill(reach.begin() + static_cast<std::ptrdiff_t>(a),
              reach.begin() + static_cast<std::ptrdiff_t>(e) + 1, uint8_t{1});
    auto scan = [&](size_t offset_row_a) {  // seeds one voxel per free run of a neighbour row
      bool in_run = false;
      for (size_t q = offset_row_a; q <= offset_row_a + (e - a); ++q) {
        const bool open = !reach[q] && cls[q] == kFree;
        if (open && !in_run) stack.push_back(q);
        in_run = open;
      }
    };
    if (j > 0) scan(a - sx);
    if (j < ny - 1) scan(a + sx);
    if (k > 0) scan(a - sxy);
    if (k < nz - 1) scan(a + sxy);
  }
  // Outside the envelope: within probe/h + 0.5 voxels of a reachable probe centre (as in the
  // reference) and not in a ball. The nearest reachable voxel of any voxel is a frontier voxel
  // (one with an unreachable 6-neighbour; a step from it towards the voxel gets closer), so
  // stamping the digital ball of that radius around the frontier voxels marks exactly the set
  // that the reference thresholds from a full distance transform.
  const double reach_vox = probe / h + 0.5;
  const std::vector<Span> probe_spans =
      BallSpans(static_cast<double>(static_cast<float>(reach_vox * reach_vox)));
  std::vector<uint8_t>& outside = sc.outside;
  outside.assign(total, 0);
  for (int64_t k = 0; k < nz; ++k) {
    for (int64_t j = 0; j < ny; ++j) {
      for (int64_t i = 0; i < nx; ++i) {
        const size_t id = idx(i, j, k);
        if (!reach[id]) continue;
        const bool frontier = (i > 0 && !reach[id - 1]) || (i < nx - 1 && !reach[id + 1]) ||
                              (j > 0 && !reach[id - sx]) || (j < ny - 1 && !reach[id + sx]) ||
                              (k > 0 && !reach[id - sxy]) || (k < nz - 1 && !reach[id + sxy]);
        if (!frontier) {
          outside[id] = 1;
          continue;
        }
        for (const Span& s : probe_spans) {
          const int64_t jj = j + s.dy, kk = k + s.dz;
          if (jj < 0 || jj >= ny || kk < 0 || kk >= nz) continue;
          const int64_t i0 = std::max<int64_t>(0, i - s.half);
          const int64_t i1 = std::min<int64_t>(nx - 1, i + s.half);
          std::fill_n(outside.data() + idx(i0, jj, kk), i1 - i0 + 1, uint8_t{1});
        }
      }
    }
  }
  size_t envelope_count = 0, union_count = 0;
  for (size_t id = 0; id < total; ++id) {
    const bool in_ball = cls[id] == kInBall;
    outside[id] = (outside[id] && !in_ball) ? 1 : 0;
    envelope_count += outside[id] ? 0 : 1;
    union_count += in_ball ? 1 : 0;
  }
  const double h3 = h * h * h;
  out.union_volume = static_cast<double>(union_count) * h3;
  out.envelope_volume = static_cast<double>(envelope_count) * h3;
  // Interior: the depth below the envelope surface comes from a distance transform on a grid of
  // spacing 2h (a coarse voxel is outside when any of its 8 fine voxels is), 1/8 of the work. A
  // fine voxel counts as interior when the coarse distance D of its coarse voxel is ≥ depth; the
  // true depth d then satisfies |d − D| ≤ √3 h (half a coarse and half a fine diagonal on either
  // side), i.e. the interior is "deeper than 2 r_max" to within ±0.58 r_mean at h = r_mean/3.
  const int64_t cx = (nx + 1) / 2, cy = (ny + 1) / 2, cz = (nz + 1) / 2;
  std::vector<uint8_t>& coarse = sc.coarse;
  coarse.assign(static_cast<size_t>(cx * cy * cz), 0);
  for (int64_t k = 0; k < nz; ++k) {
    for (int64_t j = 0; j < ny; ++j) {
      const uint8_t* row = outside.data() + idx(0, j, k);
      uint8_t* crow = coarse.data() + static_cast<size_t>(((k / 2) * cy + j / 2) * cx);
      for (int64_t i = 0; i < nx; ++i) crow[i / 2] |= row[i];
    }
  }
  std::vector<float>& d2c = sc.d2_out;
  TransformInto(coarse, cx, cy, cz, d2c);
  const float depth_c2 = static_cast<float>((depth / (2 * h)) * (depth / (2 * h)));
  size_t interior = 0, covered = 0;
  std::vector<Eigen::Vector3d>& boundary_points = out.boundary;
  boundary_points.clear();
  for (int64_t k = 0; k < nz; ++k) {
    for (int64_t j = 0; j < ny; ++j) {
      const float* crow = d2c.data() + static_cast<size_t>(((k / 2) * cy + j / 2) * cx);
      for (int64_t i = 0; i < nx; ++i) {
        const size_t id = idx(i, j, k);
        if (outside[id]) continue;
        if (crow[i / 2] >= depth_c2) {
          ++interior;
          if (cls[id] == kInBall) ++covered;
        }
        // A boundary voxel has an outside 6-neighbour (the grid border is always outside).
        const bool b = (i > 0 && outside[id - 1]) || (i < nx - 1 && outside[id + 1]) ||
                       (j > 0 && outside[id - sx]) || (j < ny - 1 && outside[id + sx]) ||
                       (k > 0 && outside[id - sxy]) || (k < nz - 1 && outside[id + sxy]);
        if (b) {
          boundary_points.emplace_back(origin.x() + h * static_cast<double>(i),
                                       origin.y() + h * static_cast<double>(j),
                                       origin.z() + h * static_cast<double>(k));
        }
      }
    }
  }
  out.interior_volume = static_cast<double>(interior) * h3;
  out.interior_solid_fraction =
      interior ? static_cast<double>(covered) / static_cast<double>(interior) : 0;
  if (query) EnvelopeDistances(mesh, *query, out);
  return out;
}

void EnvelopeDistances(const TriangleMesh& mesh, const MeshQuery& query, EnvelopeMetrics& m) {
  m.hausdorff = m.rms_distance = 0;
  if (m.boundary.empty()) return;
  // Envelope boundary → surface: exact distance to the mesh (AABB tree) from up to kSamples
  // boundary voxel centres; surface → envelope: exact distance from mesh samples (vertices and
  // face centroids, up to kSamples) to the nearest boundary voxel centre (all of them, by cells).
  constexpr size_t kSamples = 2500;
  double max_d = 0, sum_d2 = 0;
  size_t count = 0;
  const size_t step_b = std::max<size_t>(1, m.boundary.size() / kSamples);
  for (size_t s = 0; s < m.boundary.size(); s += step_b) {
    const double d = query.Closest(m.boundary[s], nullptr);
    max_d = std::max(max_d, d);
    sum_d2 += d * d;
    ++count;
  }
  const PointGrid grid(m.boundary, 3 * m.voxel);
  const size_t ns = mesh.vertices.size() + mesh.faces.size();
  const size_t step_s = std::max<size_t>(1, ns / kSamples);
  for (size_t s = 0; s < ns; s += step_s) {
    Eigen::Vector3d p;
    if (s < mesh.vertices.size()) {
      p = Eigen::Vector3d(mesh.vertices[s].data());
    } else {
      p = Eigen::Vector3d::Zero();
      for (int32_t v : mesh.faces[s - mesh.vertices.size()])
        p += Eigen::Vector3d(mesh.vertices[static_cast<size_t>(v)].data());
      p /= 3.0;
    }
    const double d = grid.Nearest(p);
    max_d = std::max(max_d, d);
    sum_d2 += d * d;
    ++count;
  }
  m.hausdorff = max_d;
  m.rms_distance = std::sqrt(sum_d2 / static_cast<double>(count));
}

}  // namespace ct2dem::packing::internal
