#include "imaging/passes.h"

#include <fmt/format.h>
#include <omp.h>

#include <algorithm>
#include <cmath>
#include <limits>
#include <map>
#include <numeric>
#include <queue>
#include <unordered_map>

#include "core/error.h"
#include "imaging/internal/neighbours.h"

namespace ct2dem::imaging {
namespace {

using internal::Neighbourhood;

// Pass-internal marks, above every grain label.
constexpr uint32_t kMarkA = 0xFFFFFFFEu;
constexpr uint32_t kMarkB = 0xFFFFFFFDu;
constexpr uint32_t kMarkC = 0xFFFFFFFCu;
// Distance quantisation of the watershed's bucket queue (levels per voxel).
constexpr double kLevelsPerVoxel = 16.0;

void CheckCancel(Progress* progress, uint64_t units = 1) {
  if (progress && !progress->Advance(units)) throw Cancelled("imaging: cancelled");
}

// scipy's "reflect" boundary (d c b a | a b c d | d c b a), repeated for kernels wider than
// the line.
int64_t Mirror(int64_t i, int64_t n) {
  while (i < 0 || i >= n) {
    if (i < 0) i = -i - 1;
    if (i >= n) i = 2 * n - i - 1;
  }
  return i;
}

std::vector<float> GaussianKernel(double sigma) {
  if (sigma <= 0) return {1.0f};
  const int radius = std::max(1, static_cast<int>(std::ceil(3.0 * sigma)));
  std::vector<double> w(2 * radius + 1);
  double sum = 0;
  for (int i = -radius; i <= radius; ++i) {
    w[i + radius] = std::exp(-0.5 * i * i / (sigma * sigma));
    sum += w[i + radius];
  }
  std::vector<float> out(w.size());
  for (size_t i = 0; i < w.size(); ++i) out[i] = static_cast<float>(w[i] / sum);
  return out;
}

// One 1-D lower envelope of parabolas (Felzenszwalb & Huttenlocher 2012, Alg. 1) with weight
// w = spacing²: d[q] = min_p w (q − p)² + f[p]. Infinite samples are left out of the envelope,
// so a line with no finite sample stays infinite.
void LowerEnvelope(const float* f, int64_t n, double w, float* d, int64_t* v, double* z) {
  constexpr double kInf = std::numeric_limits<double>::infinity();
  int64_t k = -1;
  for (int64_t q = 0; q < n; ++q) {
    if (!std::isfinite(f[q])) continue;
    const double fq = f[q] + w * static_cast<double>(q) * q;
    while (k >= 0) {
      const int64_t p = v[k];
      const double s = (fq - (f[p] + w * static_cast<double>(p) * p)) / (2.0 * w * (q - p));
      if (s <= z[k]) {
        --k;
      } else {
        ++k;
        v[k] = q;
        z[k] = s;
        z[k + 1] = kInf;
        break;
      }
    }
    if (k < 0) {
      k = 0;
      v[0] = q;
      z[0] = -kInf;
      z[1] = kInf;
    }
  }
  if (k < 0) {
    std::fill(d, d + n, std::numeric_limits<float>::infinity());
    return;
  }
  k = 0;
  for (int64_t q = 0; q < n; ++q) {
    while (z[k + 1] < static_cast<double>(q)) ++k;
    const double dq = static_cast<double>(q - v[k]);
    d[q] = static_cast<float>(w * dq * dq + f[v[k]]);
  }
}

struct UnionFind {
  std::vector<uint32_t> parent;
  explicit UnionFind(size_t n) : parent(n) { std::iota(parent.begin(), parent.end(), 0u); }
  uint32_t Find(uint32_t a) {
    while (parent[a] != a) {
      parent[a] = parent[parent[a]];
      a = parent[a];
    }
    return a;
  }
};

}  // namespace

template <typename T>
std::vector<float> ToFloat(std::span<const T> in) {
  std::vector<float> out(in.size());
  const int64_t n = static_cast<int64_t>(in.size());
#pragma omp parallel for schedule(static)
  for (int64_t i = 0; i < n; ++i) out[i] = static_cast<float>(in[i]);
  return out;
}

template <typename T>
std::vector<float> GaussianFilter(std::span<const T> in, const Grid& g, double sigma,
                                  Progress* progress) {
  const int64_t nx = g.nx(), ny = g.ny(), nz = g.nz();
  if (sigma <= 0) return ToFloat(in);
  const double min_spacing = std::min({g.spacing[0], g.spacing[1], g.spacing[2]});
  std::array<std::vector<float>, 3> kernel;
  for (int a = 0; a < 3; ++a) kernel[a] = GaussianKernel(sigma * min_spacing / g.spacing[a]);
  std::vector<float> out(g.size());
  if (progress) progress->Start("gaussian", 3 * nz);

  // x: contiguous lines.
  {
    const std::vector<float>& w = kernel[0];
    const int64_t r = static_cast<int64_t>(w.size() / 2);
#pragma omp parallel
    {
      std::vector<float> line(nx + 2 * r);
#pragma omp for schedule(dynamic)
      for (int64_t z = 0; z < nz; ++z) {
        for (int64_t y = 0; y < ny; ++y) {
          const T* src = in.data() + (z * ny + y) * nx;
          for (int64_t i = -r; i < nx + r; ++i)
            line[i + r] = static_cast<float>(src[Mirror(i, nx)]);
          float* dst = out.data() + (z * ny + y) * nx;
          for (int64_t x = 0; x < nx; ++x) {
            float s = 0;
            for (int64_t k = 0; k <= 2 * r; ++k) s += w[k] * line[x + k];
            dst[x] = s;
          }
        }
        CheckCancel(progress);
      }
    }
  }
  // y, then z: gather whole rows into a padded buffer so the inner loop runs along x.
  for (int axis = 1; axis <= 2; ++axis) {
    const std::vector<float>& w = kernel[axis];
    const int64_t r = static_cast<int64_t>(w.size() / 2);
    const int64_t n = axis == 1 ? ny : nz;
    const int64_t outer = axis == 1 ? nz : ny;
    const int64_t stride = axis == 1 ? nx : nx * ny;
#pragma omp parallel
    {
      std::vector<float> buf((n + 2 * r) * nx);
      std::vector<float> acc(nx);
#pragma omp for schedule(dynamic)
      for (int64_t o = 0; o < outer; ++o) {
        float* base = out.data() + (axis == 1 ? o * ny * nx : o * nx);
        for (int64_t i = -r; i < n + r; ++i) {
          const float* row = base + Mirror(i, n) * stride;
          std::copy(row, row + nx, buf.data() + (i + r) * nx);
        }
        for (int64_t i = 0; i < n; ++i) {
          std::fill(acc.begin(), acc.end(), 0.0f);
          for (int64_t k = 0; k <= 2 * r; ++k) {
            const float wk = w[k];
            const float* row = buf.data() + (i + k) * nx;
            for (int64_t x = 0; x < nx; ++x) acc[x] += wk * row[x];
          }
          std::copy(acc.begin(), acc.end(), base + i * stride);
        }
        CheckCancel(progress, static_cast<uint64_t>(axis == 1 ? 1 : 0));
      }
    }
    if (axis == 2 && progress) progress->Advance(nz);
  }
  if (progress) progress->End();
  return out;
}

template <typename T>
std::vector<float> MedianFilter3(std::span<const T> in, const Grid& g, Progress* progress) {
  const int64_t nx = g.nx(), ny = g.ny(), nz = g.nz();
  std::vector<float> out(g.size());
  if (progress) progress->Start("median", nz);
#pragma omp parallel
  {
    std::array<float, 27> v;
#pragma omp for schedule(dynamic)
    for (int64_t z = 0; z < nz; ++z) {
      for (int64_t y = 0; y < ny; ++y) {
        for (int64_t x = 0; x < nx; ++x) {
          int n = 0;
          for (int64_t zz = std::max<int64_t>(0, z - 1); zz <= std::min(nz - 1, z + 1); ++zz) {
            for (int64_t yy = std::max<int64_t>(0, y - 1); yy <= std::min(ny - 1, y + 1); ++yy) {
              const T* row = in.data() + (zz * ny + yy) * nx;
              for (int64_t xx = std::max<int64_t>(0, x - 1); xx <= std::min(nx - 1, x + 1); ++xx) {
                v[n++] = static_cast<float>(row[xx]);
              }
            }
          }
          std::nth_element(v.begin(), v.begin() + n / 2, v.begin() + n);
          float m = v[n / 2];
          if (n % 2 == 0) {  // clipped neighbourhoods at the faces may be even
            m = 0.5f * (m + *std::max_element(v.begin(), v.begin() + n / 2));
          }
          out[(z * ny + y) * nx + x] = m;
        }
      }
      CheckCancel(progress);
    }
  }
  if (progress) progress->End();
  return out;
}

int OtsuBin(std::span<const uint64_t> histogram) {
  const int n = static_cast<int>(histogram.size());
  double total = 0, sum = 0;
  int populated = 0;
  for (int i = 0; i < n; ++i) {
    total += static_cast<double>(histogram[i]);
    sum += static_cast<double>(i) * static_cast<double>(histogram[i]);
    if (histogram[i] > 0) ++populated;
  }
  if (populated < 2) return -1;
  double w0 = 0, sum0 = 0, best = -1;
  int best_bin = -1, last_bin = -1;
  for (int t = 0; t < n - 1; ++t) {
    w0 += static_cast<double>(histogram[t]);
    sum0 += static_cast<double>(t) * static_cast<double>(histogram[t]);
    const double w1 = total - w0;
    if (w0 <= 0 || w1 <= 0) continue;
    const double m0 = sum0 / w0, m1 = (sum - sum0) / w1;
    const double between = w0 * w1 * (m0 - m1) * (m0 - m1);
    if (between > best) {
      best = between;
      best_bin = last_bin = t;
    } else if (between == best && last_bin == t - 1) {
      last_bin = t;  // empty bins after the best split give the same partition
    }
  }
  // The middle of a run of empty bins, i.e. of the gap between well separated modes.
  return best_bin + (last_bin - best_bin) / 2;
}

double OtsuSeparability(std::span<const uint64_t> histogram, int t) {
  double total = 0, sum = 0, sum2 = 0;
  for (size_t i = 0; i < histogram.size(); ++i) {
    const double h = static_cast<double>(histogram[i]), x = static_cast<double>(i);
    total += h;
    sum += x * h;
    sum2 += x * x * h;
  }
  if (total <= 0 || t < 0) return 0;
  const double mean = sum / total, var = sum2 / total - mean * mean;
  if (!(var > 0)) return 0;
  double w0 = 0, s0 = 0;
  for (int i = 0; i <= t && i < static_cast<int>(histogram.size()); ++i) {
    w0 += static_cast<double>(histogram[i]);
    s0 += static_cast<double>(i) * static_cast<double>(histogram[i]);
  }
  const double w1 = total - w0;
  if (w0 <= 0 || w1 <= 0) return 0;
  const double m0 = s0 / w0, m1 = (sum - s0) / w1;
  return (w0 / total) * (w1 / total) * (m0 - m1) * (m0 - m1) / var;
}

float OtsuThreshold(std::span<const float> values, const Grid& g,
                    std::span<const uint8_t> valid_column, int bins, double* separability) {
  const int64_t n = static_cast<int64_t>(values.size());
  const bool all = valid_column.empty();
  const uint64_t plane = g.nx() * g.ny();
  auto valid = [&](int64_t i) { return all || valid_column[static_cast<uint64_t>(i) % plane]; };
  float lo = std::numeric_limits<float>::infinity(), hi = -lo;
#pragma omp parallel for reduction(min : lo) reduction(max : hi) schedule(static)
  for (int64_t i = 0; i < n; ++i) {
    if (valid(i)) {
      lo = std::min(lo, values[i]);
      hi = std::max(hi, values[i]);
    }
  }
  if (!(hi > lo)) {
    throw InvalidArgument(
        fmt::format("imaging: the volume is uniform (every voxel {}): nothing to threshold", lo));
  }
  const double width = (static_cast<double>(hi) - lo) / bins;
  std::vector<uint64_t> hist(bins, 0);
#pragma omp parallel
  {
    std::vector<uint64_t> local(bins, 0);
#pragma omp for schedule(static)
    for (int64_t i = 0; i < n; ++i) {
      if (valid(i)) {
        int b = static_cast<int>((values[i] - lo) / width);
        local[std::min(b, bins - 1)]++;
      }
    }
#pragma omp critical
    for (int b = 0; b < bins; ++b) hist[b] += local[b];
  }
  const int t = OtsuBin(hist);
  if (separability) *separability = OtsuSeparability(hist, t);
  return static_cast<float>(lo + (t + 1) * width);
}

uint64_t FillHoles(std::vector<uint32_t>& labels, const Grid& g, int solid_connectivity,
                   Progress* progress) {
  // 6-connected background, as scipy.ndimage.binary_fill_holes by default.
  (void)solid_connectivity;
  const Neighbourhood nb(g, 6);
  const uint64_t nx = g.nx(), ny = g.ny(), nz = g.nz();
  std::vector<uint64_t> frontier, next;
  auto seed = [&](uint64_t i) {
    if (labels[i] == 0) {
      labels[i] = kMarkA;
      frontier.push_back(i);
    }
  };
  for (uint64_t z = 0; z < nz; ++z) {
    for (uint64_t y = 0; y < ny; ++y) {
      if (z == 0 || z + 1 == nz || y == 0 || y + 1 == ny) {
        for (uint64_t x = 0; x < nx; ++x) seed(g.Index(x, y, z));
      } else {
        seed(g.Index(0, y, z));
        seed(g.Index(nx - 1, y, z));
      }
    }
  }
  if (progress) progress->Start("fill holes", 0);
  // Level-synchronous breadth-first search: memory is the wave front, not the volume.
  while (!frontier.empty()) {
    next.clear();
    for (uint64_t p : frontier) {
      nb.ForEach(p, [&](uint64_t q) {
        if (labels[q] == 0) {
          labels[q] = kMarkA;
          next.push_back(q);
        }
      });
    }
    CheckCancel(progress, frontier.size());
    frontier.swap(next);
  }
  uint64_t filled = 0;
  const int64_t n = static_cast<int64_t>(labels.size());
#pragma omp parallel for reduction(+ : filled) schedule(static)
  for (int64_t i = 0; i < n; ++i) {
    if (labels[i] == 0) {
      labels[i] = kSolid;
      ++filled;
    } else if (labels[i] == kMarkA) {
      labels[i] = 0;
    }
  }
  if (progress) progress->End();
  return filled;
}

uint64_t RemoveSpecks(std::vector<uint32_t>& labels, const Grid& g, uint64_t min_voxels,
                      int connectivity, Progress* progress) {
  if (min_voxels <= 1) return 0;
  const Neighbourhood nb(g, connectivity);
  const uint64_t n = labels.size();
  std::vector<uint64_t> component;
  uint64_t removed = 0;
  if (progress) progress->Start("remove specks", n);
  // Each search stops as soon as its component is known to be large (min_voxels reached, or a
  // voxel already known to be in a large component met), so the pass is linear and its memory
  // is bounded by min_voxels.
  for (uint64_t i = 0; i < n; ++i) {
    if ((i & 0xFFFFF) == 0) CheckCancel(progress, std::min<uint64_t>(0x100000, n - i));
    if (labels[i] != kSolid) continue;
    component.assign(1, i);
    labels[i] = kMarkA;
    bool large = false;
    for (size_t head = 0; head < component.size() && !large; ++head) {
      nb.ForEach(component[head], [&](uint64_t q) {
        if (labels[q] == kSolid) {
          labels[q] = kMarkA;
          component.push_back(q);
        } else if (labels[q] == kMarkB) {
          large = true;
        }
      });
      if (component.size() >= min_voxels) large = true;
    }
    const uint32_t mark = large ? kMarkB : 0;
    for (uint64_t p : component) labels[p] = mark;
    if (!large) ++removed;
  }
  const int64_t sn = static_cast<int64_t>(n);
#pragma omp parallel for schedule(static)
  for (int64_t i = 0; i < sn; ++i) {
    if (labels[i] == kMarkB) labels[i] = kSolid;
  }
  if (progress) progress->End();
  return removed;
}

std::vector<float> DistanceTransform(std::span<const uint32_t> labels, const Grid& g,
                                     Progress* progress) {
  const int64_t nx = g.nx(), ny = g.ny(), nz = g.nz();
  constexpr float kInf = std::numeric_limits<float>::infinity();
  std::vector<float> d(g.size());
  const std::array<double, 3> w{g.spacing[0] * g.spacing[0], g.spacing[1] * g.spacing[1],
                                g.spacing[2] * g.spacing[2]};
  const int64_t longest = std::max({nx, ny, nz});
  if (progress) progress->Start("distance map", 3 * nz);
#pragma omp parallel
  {
    std::vector<float> f(longest), out(longest);
    std::vector<int64_t> v(longest);
    std::vector<double> zb(longest + 1);
    // x lines (contiguous).
#pragma omp for schedule(dynamic)
    for (int64_t z = 0; z < nz; ++z) {
      for (int64_t y = 0; y < ny; ++y) {
        const int64_t base = (z * ny + y) * nx;
        // On a binary line the envelope reduces to two scans for the nearest background voxel.
        float* out_line = d.data() + base;
        int64_t last = -1;
        for (int64_t x = 0; x < nx; ++x) {
          if (labels[base + x] == 0) last = x;
          out_line[x] = last < 0 ? kInf : static_cast<float>(w[0] * (x - last) * (x - last));
        }
        last = -1;
        for (int64_t x = nx - 1; x >= 0; --x) {
          if (labels[base + x] == 0) last = x;
          if (last >= 0) {
            out_line[x] = std::min(out_line[x], static_cast<float>(w[0] * (last - x) * (last - x)));
          }
        }
      }
      CheckCancel(progress);
    }
    // y and z lines, gathered kBlock columns at a time: one cache line serves kBlock lines, so
    // the strided passes cost a cache miss (and a TLB miss for z) per kBlock samples, not per
    // sample.
    constexpr int64_t kBlock = 16;
    std::vector<float> block(kBlock * longest);
    auto strided = [&](float* base, int64_t count, int64_t stride, int64_t n, double weight,
                       bool root) {
      for (int64_t x0 = 0; x0 < count; x0 += kBlock) {
        const int64_t m = std::min(kBlock, count - x0);
        for (int64_t i = 0; i < n; ++i) {
          const float* row = base + i * stride + x0;
          for (int64_t k = 0; k < m; ++k) block[k * n + i] = row[k];
        }
        for (int64_t k = 0; k < m; ++k) {
          LowerEnvelope(block.data() + k * n, n, weight, out.data(), v.data(), zb.data());
          std::copy(out.begin(), out.begin() + n, block.begin() + k * n);
        }
        for (int64_t i = 0; i < n; ++i) {
          float* row = base + i * stride + x0;
          for (int64_t k = 0; k < m; ++k) {
            row[k] = root ? std::sqrt(block[k * n + i]) : block[k * n + i];
          }
        }
      }
    };
#pragma omp for schedule(dynamic)
    for (int64_t z = 0; z < nz; ++z) {
      strided(d.data() + z * ny * nx, nx, nx, ny, w[1], false);
      CheckCancel(progress);
    }
    // z lines, finished with the square root.
#pragma omp for schedule(dynamic)
    for (int64_t y = 0; y < ny; ++y) strided(d.data() + y * nx, nx, nx * ny, nz, w[2], true);
  }
  if (progress) {
    progress->Advance(nz);
    progress->End();
  }
  return d;
}

WatershedStats Watershed(std::vector<uint32_t>& labels, std::span<const float> dist, const Grid& g,
                         double h, int connectivity, Progress* progress) {
  const Neighbourhood nb(g, connectivity);
  const uint64_t n = labels.size();
  WatershedStats stats;
  if (progress) progress->Start("watershed", 2 * n);

  // 1. Regional maxima: plateaus of equal distance with no higher neighbour. kMarkB marks
  // voxels known not to be on a maximum, kMarkA the plateau being explored.
  std::vector<float> peak{0.0f};  // per basin; basin 0 unused
  std::vector<uint64_t> plateau;
  uint32_t basins = 0;
  for (uint64_t i = 0; i < n; ++i) {
    if ((i & 0xFFFFF) == 0) CheckCancel(progress, std::min<uint64_t>(0x100000, n - i));
    if (labels[i] != kSolid) continue;
    const float di = dist[i];
    bool higher = false;
    nb.ForEach(i, [&](uint64_t q) { higher = higher || (labels[q] != 0 && dist[q] > di); });
    if (higher) {
      labels[i] = kMarkB;
      continue;
    }
    plateau.assign(1, i);
    labels[i] = kMarkA;
    bool is_max = true;
    for (size_t head = 0; head < plateau.size(); ++head) {
      nb.ForEach(plateau[head], [&](uint64_t q) {
        const uint32_t lq = labels[q];
        if (lq == 0) return;
        if (dist[q] > di) {
          is_max = false;
        } else if (dist[q] == di) {
          if (lq == kSolid) {
            labels[q] = kMarkA;
            plateau.push_back(q);
          } else if (lq == kMarkB) {
            is_max = false;
          }
        }
      });
    }
    uint32_t mark = kMarkB;
    if (is_max) {
      if (basins + 1 >= kMaxLabel) throw Error("imaging: more than 4e9 distance maxima");
      mark = ++basins;
      peak.push_back(di);
    }
    for (uint64_t p : plateau) labels[p] = mark;
  }
  stats.maxima = basins;
#pragma omp parallel for schedule(static)
  for (int64_t i = 0; i < static_cast<int64_t>(n); ++i) {
    if (labels[i] == kMarkB) labels[i] = kSolid;
  }

  // 2. Flooding from every maximum in decreasing distance, first in first out among equals. A
  // bucket queue on the distance quantised to 1/scale voxel: pops are monotone (every voxel
  // above the current level is reachable from a maximum through voxels above it, so it is
  // flooded first), and within a bucket the order is FIFO.
  float max_d = 0;
  for (uint64_t i = 0; i < n; ++i) {
    if (labels[i] != 0 && std::isfinite(dist[i])) max_d = std::max(max_d, dist[i]);
  }
  double scale = kLevelsPerVoxel;
  while (max_d * scale > static_cast<double>(1u << 22)) scale /= 2;
  const int64_t top = static_cast<int64_t>(max_d * scale) + 1;
  std::vector<std::vector<uint64_t>> bucket(static_cast<size_t>(top) + 1);
  auto key = [&](float d) {
    return std::isfinite(d) ? std::min<int64_t>(top, static_cast<int64_t>(d * scale)) : top;
  };
  int64_t level = top;
  auto push = [&](uint64_t q) {
    labels[q] = kMarkC;
    bucket[std::min(level, key(dist[q]))].push_back(q);
  };
  for (uint64_t i = 0; i < n; ++i) {
    const uint32_t li = labels[i];
    if (li == 0 || li > kMaxLabel) continue;
    nb.ForEach(i, [&](uint64_t q) {
      if (labels[q] == kSolid) push(q);
    });
  }
  UnionFind sets(basins + 1);
  auto meet = [&](uint32_t a, uint32_t b, float at) {
    // a, b are roots. The lower peak (ties: the later maximum) is the one that may vanish.
    const bool a_lower = peak[a] < peak[b] || (peak[a] == peak[b] && a > b);
    const uint32_t lo = a_lower ? a : b, hi = a_lower ? b : a;
    if (static_cast<double>(peak[lo]) - at < h) sets.parent[lo] = hi;
  };
  uint64_t popped = 0;
  std::array<uint32_t, 26> seen_labels;
  for (; level >= 0; --level) {
    std::vector<uint64_t>& b = bucket[level];
    size_t head = 0;
    while (head < b.size()) {
      // One breadth-first layer of this level at a time, in memory order: the layering keeps
      // plateaus split by geodesic distance, the sort keeps the neighbour loads cache-friendly.
      const size_t end = b.size();
      std::sort(b.begin() + static_cast<int64_t>(head), b.begin() + static_cast<int64_t>(end));
      for (; head < end; ++head) {
        if ((++popped & 0xFFFFF) == 0) CheckCancel(progress, 0x100000);
        const uint64_t p = b[head];
        // Steepest ascent: the label of the highest labelled neighbour (first in order on ties).
        uint32_t best = 0;
        float best_d = -1;
        int seen = 0;
        nb.ForEach(p, [&](uint64_t q) {
          const uint32_t lq = labels[q];
          if (lq == kSolid) {
            push(q);
          } else if (lq != 0 && lq <= kMaxLabel) {
            seen_labels[seen++] = lq;
            if (dist[q] > best_d) {
              best = lq;
              best_d = dist[q];
            }
          }
        });
        labels[p] = best;
        const float dp = dist[p];
        for (int k = 0; k < seen; ++k) {
          if (seen_labels[k] == best) continue;
          const uint32_t ra = sets.Find(best), rb = sets.Find(seen_labels[k]);
          if (ra != rb) meet(ra, rb, dp);
        }
      }
    }
    std::vector<uint64_t>().swap(b);
  }

  // 3. Number the kept basins in order of their maximum.
  std::vector<uint32_t> final_id(basins + 1, 0);
  uint32_t kept = 0;
  for (uint32_t b = 1; b <= basins; ++b) {
    if (sets.Find(b) == b) final_id[b] = ++kept;
  }
  for (uint32_t b = 1; b <= basins; ++b) final_id[b] = final_id[sets.Find(b)];
  stats.markers = kept;
#pragma omp parallel for schedule(static)
  for (int64_t i = 0; i < static_cast<int64_t>(n); ++i) {
    const uint32_t li = labels[i];
    if (li != 0) labels[i] = li <= kMaxLabel ? final_id[li] : 0;
  }
  if (progress) progress->End();
  return stats;
}

uint64_t MergeOverSegmented(std::vector<uint32_t>& labels, const Grid& g, double ratio) {
  const uint64_t nx = g.nx(), ny = g.ny(), nz = g.nz();
  const std::array<double, 3> face{g.spacing[1] * g.spacing[2], g.spacing[0] * g.spacing[2],
                                   g.spacing[0] * g.spacing[1]};
  uint32_t max_label = 0;
  for (uint32_t l : labels) max_label = std::max(max_label, l);
  std::vector<double> surface(max_label + 1, 0.0);
  std::unordered_map<uint64_t, double> contact;
  auto add = [&](uint32_t a, uint32_t b, double area) {
    if (a == b) return;
    if (a) surface[a] += area;
    if (b) surface[b] += area;
    if (a && b) {
      const uint64_t key = (static_cast<uint64_t>(std::min(a, b)) << 32) | std::max(a, b);
      contact[key] += area;
    }
  };
  for (uint64_t z = 0; z < nz; ++z) {
    for (uint64_t y = 0; y < ny; ++y) {
      for (uint64_t x = 0; x < nx; ++x) {
        const uint64_t i = g.Index(x, y, z);
        if (x + 1 < nx) add(labels[i], labels[i + 1], face[0]);
        if (y + 1 < ny) add(labels[i], labels[i + nx], face[1]);
        if (z + 1 < nz) add(labels[i], labels[i + nx * ny], face[2]);
      }
    }
  }
  struct Pair {
    double r;
    uint64_t key;
  };
  std::vector<Pair> pairs;
  for (const auto& [key, area] : contact) {
    const uint32_t a = static_cast<uint32_t>(key >> 32), b = static_cast<uint32_t>(key);
    const double r = area / std::min(surface[a], surface[b]);
    if (r > ratio) pairs.push_back({r, key});
  }
  std::sort(pairs.begin(), pairs.end(), [](const Pair& a, const Pair& b) {
    return a.r > b.r || (a.r == b.r && a.key < b.key);
  });
  UnionFind sets(max_label + 1);
  uint64_t merges = 0;
  for (const Pair& p : pairs) {
    const uint32_t ra = sets.Find(static_cast<uint32_t>(p.key >> 32));
    const uint32_t rb = sets.Find(static_cast<uint32_t>(p.key));
    if (ra == rb) continue;
    sets.parent[std::max(ra, rb)] = std::min(ra, rb);
    ++merges;
  }
  if (merges > 0) {
    for (uint32_t& l : labels) l = sets.Find(l);
  }
  return merges;
}

std::array<uint64_t, 2> DropSmallAndRelabel(std::vector<uint32_t>& labels, const Grid& g,
                                            uint64_t min_voxels) {
  uint32_t max_label = 0;
  for (uint32_t l : labels) max_label = std::max(max_label, l);
  std::vector<uint64_t> count(static_cast<size_t>(max_label) + 1, 0);
  for (uint32_t l : labels) ++count[l];
  std::vector<uint32_t> id(static_cast<size_t>(max_label) + 1, 0);
  std::vector<bool> seen(static_cast<size_t>(max_label) + 1, false);
  uint64_t dropped = 0;
  for (uint32_t l = 1; l <= max_label; ++l) {
    if (count[l] > 0 && count[l] < min_voxels) ++dropped;
  }
  uint32_t next = 0;
  for (uint32_t& l : labels) {
    if (l == 0) continue;
    if (count[l] < min_voxels) {
      l = 0;
      continue;
    }
    if (!seen[l]) {
      seen[l] = true;
      id[l] = ++next;
    }
    l = id[l];
  }
  return {next, dropped};
}

std::vector<GrainStats> ComputeGrainStats(std::span<const uint32_t> labels, const Grid& g,
                                          uint32_t count, const FieldOfView& fov) {
  const uint64_t nx = g.nx(), ny = g.ny(), nz = g.nz();
  std::vector<GrainStats> out(count);
  std::vector<std::array<int64_t, 3>> sum(count, {0, 0, 0});
  constexpr int64_t kBig = std::numeric_limits<int64_t>::max();
  for (auto& s : out) {
    s.bbox_min = {kBig, kBig, kBig};
    s.bbox_max = {-1, -1, -1};
  }
  const double r_in = fov.r - 1.5;
  for (uint64_t z = 0; z < nz; ++z) {
    for (uint64_t y = 0; y < ny; ++y) {
      const uint32_t* row = labels.data() + g.Index(0, y, z);
      for (uint64_t x = 0; x < nx; ++x) {
        const uint32_t l = row[x];
        if (l == 0 || l > count) continue;
        GrainStats& s = out[l - 1];
        const std::array<int64_t, 3> c{static_cast<int64_t>(x), static_cast<int64_t>(y),
                                       static_cast<int64_t>(z)};
        ++s.voxel_count;
        for (int a = 0; a < 3; ++a) {
          sum[l - 1][a] += c[a];
          s.bbox_min[a] = std::min(s.bbox_min[a], c[a]);
          s.bbox_max[a] = std::max(s.bbox_max[a], c[a]);
        }
        if (x == 0 || y == 0 || z == 0 || x + 1 == nx || y + 1 == ny || z + 1 == nz) {
          s.touches_border = true;
        } else if (fov.active()) {
          const double dx = x - fov.cx, dy = y - fov.cy;
          if (dx * dx + dy * dy >= r_in * r_in) s.touches_border = true;
        }
      }
    }
  }
  for (uint32_t k = 0; k < count; ++k) {
    if (out[k].voxel_count == 0) continue;
    for (int a = 0; a < 3; ++a) {
      out[k].centroid[a] = static_cast<double>(sum[k][a]) / static_cast<double>(out[k].voxel_count);
    }
  }
  return out;
}

#define CT2DEM_INSTANTIATE(T)                                                               \
  template std::vector<float> GaussianFilter<T>(std::span<const T>, const Grid&, double,    \
                                                Progress*);                                 \
  template std::vector<float> MedianFilter3<T>(std::span<const T>, const Grid&, Progress*); \
  template std::vector<float> ToFloat<T>(std::span<const T>);
CT2DEM_INSTANTIATE(uint8_t)
CT2DEM_INSTANTIATE(uint16_t)
CT2DEM_INSTANTIATE(float)
#undef CT2DEM_INSTANTIATE

}  // namespace ct2dem::imaging
