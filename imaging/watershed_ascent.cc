// The raster-order watershed (WatershedAscent in passes.h): steepest-ascent basins, plateaus
// split by breadth-first distance to their exits, and h-maxima merging on the region adjacency
// graph in decreasing order of the pass values.
#include <fmt/format.h>

#include <algorithm>
#include <cmath>
#include <limits>
#include <numeric>
#include <unordered_map>

#include "core/error.h"
#include "imaging/internal/neighbours.h"
#include "imaging/passes.h"

namespace ct2dem::imaging {
namespace {

using internal::Neighbourhood;

constexpr uint32_t kPending = 0xFFFFFFFEu;  // solid voxel with no strictly higher neighbour
constexpr uint32_t kInPlateau = 0xFFFFFFFDu;

void Check(Progress* progress, uint64_t units) {
  if (progress && !progress->Advance(units)) throw Cancelled("imaging: cancelled");
}

}  // namespace

WatershedStats WatershedAscent(std::vector<uint32_t>& labels, std::span<const float> dist,
                               const Grid& g, double h, int connectivity, Progress* progress) {
  const uint64_t n = labels.size();
  if (n >= static_cast<uint64_t>(kMaxLabel) - 1) {
    // Pointers are stored as index + 1 in the label array.
    return Watershed(labels, dist, g, h, connectivity, progress);
  }
  const Neighbourhood nb(g, connectivity);
  const int64_t nx = static_cast<int64_t>(g.nx()), ny = static_cast<int64_t>(g.ny());
  const int64_t nz = static_cast<int64_t>(g.nz());
  WatershedStats stats;
  if (progress) progress->Start("watershed", 4 * static_cast<uint64_t>(nz));

    // 1. Each solid voxel points to its highest neighbour when that is strictly higher (first in
    // neighbour order on ties). Only `dist` is read (solid <=> dist > 0), so the slices are
    // independent.
#pragma omp parallel for schedule(dynamic)
  for (int64_t z = 0; z < nz; ++z) {
    for (int64_t i = z * nx * ny; i < (z + 1) * nx * ny; ++i) {
      if (labels[i] == 0) continue;
      const float di = dist[i];
      float best = di;
      uint64_t parent = 0;
      bool up = false;
      nb.ForEach(static_cast<uint64_t>(i), [&](uint64_t q) {
        if (dist[q] > best) {
          best = dist[q];
          parent = q;
          up = true;
        }
      });
      labels[i] = up ? static_cast<uint32_t>(parent + 1) : kPending;
    }
    Check(progress, 1);
  }

  // 2. Voxels without a higher neighbour, by connected groups of equal distance: a group that
  // touches no equal-distance voxel with a way up is a regional maximum (all point to its first
  // voxel, the root, which points to itself); otherwise it drains through its exits, each voxel
  // pointing to its breadth-first predecessor from the nearest exit.
  std::vector<uint64_t> group, order;
  std::vector<std::pair<uint64_t, uint64_t>> seeds;
  uint64_t maxima = 0;
  for (uint64_t i = 0; i < n; ++i) {
    if (labels[i] != kPending) continue;
    const float di = dist[i];
    group.assign(1, i);
    labels[i] = kInPlateau;
    for (size_t head = 0; head < group.size(); ++head) {
      nb.ForEach(group[head], [&](uint64_t q) {
        if (labels[q] == kPending && dist[q] == di) {
          labels[q] = kInPlateau;
          group.push_back(q);
        }
      });
    }
    // Seeds: group voxels next to an exit (an equal-distance voxel that points up).
    order.clear();
    seeds.clear();
    for (uint64_t p : group) {
      uint64_t exit = 0;
      bool found = false;
      nb.ForEach(p, [&](uint64_t q) {
        const uint32_t lq = labels[q];
        if (!found && dist[q] == di && lq != 0 && lq != kInPlateau && lq != kPending) {
          exit = q;
          found = true;
        }
      });
      if (found) seeds.push_back({p, exit});
    }
    // Written only after the search, so that a seed is never taken for an exit.
    for (const auto& [p, exit] : seeds) {
      labels[p] = static_cast<uint32_t>(exit + 1);
      order.push_back(p);
    }
    if (order.empty()) {
      ++maxima;
      for (uint64_t p : group) labels[p] = static_cast<uint32_t>(i + 1);
      continue;
    }
    for (size_t head = 0; head < order.size(); ++head) {
      const uint64_t p = order[head];
      nb.ForEach(p, [&](uint64_t q) {
        if (labels[q] == kInPlateau) {
          labels[q] = static_cast<uint32_t>(p + 1);
          order.push_back(q);
        }
      });
    }
  }
  Check(progress, static_cast<uint64_t>(nz));
  stats.maxima = maxima;
  if (maxima + 1 >= kMaxLabel) throw Error("imaging: too many distance maxima");

  // 3. Follow the pointers to the roots (with path compression), then number the roots.
  std::vector<uint64_t> path;
  std::vector<uint64_t> roots;
  roots.reserve(maxima);
  for (uint64_t i = 0; i < n; ++i) {
    if (labels[i] == 0) continue;
    uint64_t r = labels[i] - 1;
    if (r == i) {
      roots.push_back(i);
      continue;
    }
    path.clear();
    path.push_back(i);
    while (labels[r] - 1 != r) {
      path.push_back(r);
      r = labels[r] - 1;
    }
    for (uint64_t p : path) labels[p] = static_cast<uint32_t>(r + 1);
  }
  // Roots are in raster order, so basin b (1-based) is roots[b - 1].
  const int64_t sn = static_cast<int64_t>(n);
#pragma omp parallel for schedule(static)
  for (int64_t i = 0; i < sn; ++i) {
    if (labels[i] == 0) continue;
    const uint64_t r = labels[i] - 1;
    labels[i] =
        static_cast<uint32_t>(std::lower_bound(roots.begin(), roots.end(), r) - roots.begin() + 1);
  }
  Check(progress, static_cast<uint64_t>(nz));
  std::vector<float> peak(roots.size() + 1, 0.0f);
  for (size_t b = 0; b < roots.size(); ++b) peak[b + 1] = dist[roots[b]];

  // 4. Pass value of every pair of adjacent basins: the highest min(d(p), d(q)) over adjacent
  // voxels p, q of the two. Per-thread maps of maxima, merged (max is order-free).
  std::vector<std::array<int, 3>> forward;
  for (int dz = -1; dz <= 1; ++dz) {
    for (int dy = -1; dy <= 1; ++dy) {
      for (int dx = -1; dx <= 1; ++dx) {
        const int m = std::abs(dx) + std::abs(dy) + std::abs(dz);
        if (m == 0 || (connectivity == 6 && m > 1)) continue;
        if (dz > 0 || (dz == 0 && dy > 0) || (dz == 0 && dy == 0 && dx > 0)) {
          forward.push_back({dx, dy, dz});
        }
      }
    }
  }
  std::unordered_map<uint64_t, float> pass;
#pragma omp parallel
  {
    std::unordered_map<uint64_t, float> local;
#pragma omp for schedule(dynamic)
    for (int64_t z = 0; z < nz; ++z) {
      for (int64_t y = 0; y < ny; ++y) {
        for (int64_t x = 0; x < nx; ++x) {
          const int64_t i = (z * ny + y) * nx + x;
          const uint32_t a = labels[i];
          if (a == 0) continue;
          for (const auto& s : forward) {
            const int64_t xx = x + s[0], yy = y + s[1], zz = z + s[2];
            if (xx < 0 || xx >= nx || yy < 0 || yy >= ny || zz >= nz) continue;
            const int64_t j = (zz * ny + yy) * nx + xx;
            const uint32_t b = labels[j];
            if (b == 0 || b == a) continue;
            const uint64_t key = (static_cast<uint64_t>(std::min(a, b)) << 32) | std::max(a, b);
            const float v = std::min(dist[i], dist[j]);
            auto [it, inserted] = local.try_emplace(key, v);
            if (!inserted && v > it->second) it->second = v;
          }
        }
      }
    }
#pragma omp critical
    for (const auto& [key, v] : local) {
      auto [it, inserted] = pass.try_emplace(key, v);
      if (!inserted && v > it->second) it->second = v;
    }
  }
  Check(progress, static_cast<uint64_t>(nz));

  // 5. Merge in decreasing pass value: at a pass v the components of a and b meet for the first
  // time (every higher pass was seen), exactly as flooding would meet them; the one with the
  // lower peak P vanishes if P − v < h (its dynamic is below h).
  struct Edge {
    float v;
    uint64_t key;
  };
  std::vector<Edge> edges;
  edges.reserve(pass.size());
  for (const auto& [key, v] : pass) edges.push_back({v, key});
  std::sort(edges.begin(), edges.end(), [](const Edge& a, const Edge& b) {
    return a.v > b.v || (a.v == b.v && a.key < b.key);
  });
  std::vector<uint32_t> parent(roots.size() + 1);
  std::iota(parent.begin(), parent.end(), 0u);
  auto find = [&](uint32_t a) {
    while (parent[a] != a) {
      parent[a] = parent[parent[a]];
      a = parent[a];
    }
    return a;
  };
  for (const Edge& e : edges) {
    const uint32_t ra = find(static_cast<uint32_t>(e.key >> 32));
    const uint32_t rb = find(static_cast<uint32_t>(e.key & 0xFFFFFFFFu));
    if (ra == rb) continue;
    const bool a_lower = peak[ra] < peak[rb] || (peak[ra] == peak[rb] && ra > rb);
    const uint32_t lo = a_lower ? ra : rb, hi = a_lower ? rb : ra;
    if (static_cast<double>(peak[lo]) - e.v < h) parent[lo] = hi;
  }
  std::vector<uint32_t> final_id(roots.size() + 1, 0);
  uint32_t kept = 0;
  for (uint32_t b = 1; b <= roots.size(); ++b) {
    if (find(b) == b) final_id[b] = ++kept;
  }
  for (uint32_t b = 1; b <= roots.size(); ++b) final_id[b] = final_id[find(b)];
  stats.markers = kept;
#pragma omp parallel for schedule(static)
  for (int64_t i = 0; i < sn; ++i) {
    if (labels[i] != 0) labels[i] = final_id[labels[i]];
  }
  if (progress) {
    Check(progress, static_cast<uint64_t>(nz));
    progress->End();
  }
  return stats;
}

}  // namespace ct2dem::imaging
