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
  std::vector<uint8_t> reach, outside, boundary;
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

EnvelopeMetrics MeasureEnvelope(const std::vector<Eigen::Vector3d>& x, const std::vector<double>& r,
                                double probe, double voxel, double depth, const TriangleMesh& mesh,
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

}  // namespace ct2dem::packing::internal
