#include "packing/packing.h"

#include <fmt/format.h>

#include <Eigen/Eigenvalues>
#include <algorithm>
#include <chrono>
#include <cmath>
#include <map>
#include <numbers>
#include <numeric>
#include <random>

#include "core/error.h"
#include "core/log.h"
#include "packing/internal/cell_grid.h"
#include "packing/internal/envelope.h"
#include "packing/internal/mesh_query.h"

namespace ct2dem::packing {
namespace {

using Vec = Eigen::Vector3d;
using internal::CellGrid;
using internal::MeshQuery;

constexpr double kPi = std::numbers::pi;
// Relaxation schedule (tuned on spheres and ellipsoids at ratio 10, bench/packing): radii grow by
// 0.3 % per sweep while the largest overlap (or wall violation) is below 15 % of a radius, and
// overlaps are over-relaxed by ω = 1.3 (fewest sweeps among 1, 1.3 and 1.6).
constexpr double kGrowBelow = 0.15;
constexpr double kOmega = 1.3;
constexpr double kGrowth = 1.003;

std::string_view MethodName(Method m) {
  switch (m) {
    case Method::kRandom:
      return "random";
    case Method::kHcp:
      return "hcp";
    case Method::kFcc:
      return "fcc";
  }
  return "?";
}

uint64_t SplitMix(uint64_t x) {
  x += 0x9e3779b97f4a7c15ull;
  x = (x ^ (x >> 30)) * 0xbf58476d1ce4e5b9ull;
  x = (x ^ (x >> 27)) * 0x94d049bb133111ebull;
  return x ^ (x >> 31);
}

// Radii bounds and the generator of ball radii.
struct RadiusLaw {
  double r_min = 0, r_max = 0, r_mean = 0;
  SizeDistribution distribution = SizeDistribution::kUniform;

  double Draw(std::mt19937_64& rng) const {
    if (r_max <= r_min) return r_min;
    std::uniform_real_distribution<double> u(0.0, 1.0);
    if (distribution == SizeDistribution::kUniform) return r_min + (r_max - r_min) * u(rng);
    // Lognormal with median sqrt(r_min r_max) and σ = ln(r_max/r_min)/4 (the bounds at ±2σ),
    // truncated to [r_min, r_max] by rejection (95 % acceptance).
    const double mu = 0.5 * std::log(r_min * r_max), sigma = 0.25 * std::log(r_max / r_min);
    std::normal_distribution<double> g(mu, sigma);
    for (;;) {
      const double r = std::exp(g(rng));
      if (r >= r_min && r <= r_max) return r;
    }
  }
};

RadiusLaw ResolveRadii(const PackingOptions& o, double equivalent_diameter) {
  RadiusLaw law;
  law.distribution = o.size_distribution;
  if (o.r_min > 0 && o.r_max > 0) {
    law.r_min = o.r_min;
    law.r_max = o.r_max;
    law.r_mean = 0.5 * (o.r_min + o.r_max);
  } else {
    law.r_mean = o.ball_radius > 0 ? o.ball_radius : equivalent_diameter / (2 * o.ratio);
    const double k = o.method == Method::kRandom ? o.radius_ratio : 1.0;
    if (o.size_distribution == SizeDistribution::kUniform || o.method != Method::kRandom) {
      law.r_min = 2 * law.r_mean / (1 + k);
      law.r_max = k * law.r_min;
    } else {
      law.r_min = law.r_mean / std::sqrt(k);
      law.r_max = law.r_mean * std::sqrt(k);
    }
  }
  if (o.method != Method::kRandom) {
    law.r_min = law.r_max = law.r_mean;
  }
  return law;
}

struct Balls {
  std::vector<Vec> x;
  std::vector<double> r;
};

// Keeps a ball when its centre is inside and it protrudes by at most `protrusion` × r.
bool Keeps(double signed_distance, double r, double protrusion) {
  return signed_distance > 0 && signed_distance >= (1 - protrusion) * r;
}

Balls LatticeFill(const MeshQuery& query, const internal::MeshMeasures& m, double r, Method method,
                  double protrusion, std::mt19937_64& rng) {
  // Basis of the lattice with spheres of radius r in contact (nearest-neighbour distance 2r).
  std::vector<Vec> basis;
  Vec cell;
  if (method == Method::kFcc) {
    const double a = 2 * std::sqrt(2.0) * r;
    cell = Vec(a, a, a);
    basis = {Vec(0, 0, 0), Vec(a / 2, a / 2, 0), Vec(a / 2, 0, a / 2), Vec(0, a / 2, a / 2)};
  } else {
    // HCP: orthorhombic cell of 4 atoms (A layer: 2, B layer: 2), c/a = sqrt(8/3).
    const double a = 2 * r, b = std::sqrt(3.0) * a, c = 2 * std::sqrt(2.0 / 3.0) * a;
    cell = Vec(a, b, c);
    basis = {Vec(0, 0, 0), Vec(a / 2, b / 2, 0), Vec(a / 2, b / 6, c / 2),
             Vec(0, b / 2 + b / 6, c / 2)};
  }
  std::uniform_real_distribution<double> u(0.0, 1.0);
  const Vec offset(u(rng) * cell.x(), u(rng) * cell.y(), u(rng) * cell.z());
  Balls out;
  int64_t lo[3], hi[3];
  for (int a = 0; a < 3; ++a) {
    lo[a] = static_cast<int64_t>(std::floor((m.lower[a] - offset[a]) / cell[a])) - 1;
    hi[a] = static_cast<int64_t>(std::ceil((m.upper[a] - offset[a]) / cell[a])) + 1;
  }
  for (int64_t k = lo[2]; k <= hi[2]; ++k) {
    for (int64_t j = lo[1]; j <= hi[1]; ++j) {
      for (int64_t i = lo[0]; i <= hi[0]; ++i) {
        const Vec corner =
            offset + Vec(cell.x() * static_cast<double>(i), cell.y() * static_cast<double>(j),
                         cell.z() * static_cast<double>(k));
        for (const Vec& b : basis) {
          const Vec p = corner + b;
          if ((p.array() < m.lower.array()).any() || (p.array() > m.upper.array()).any()) continue;
          if (Keeps(query.SignedDistance(p), r, protrusion)) {
            out.x.push_back(p);
            out.r.push_back(r);
          }
        }
      }
    }
  }
  return out;
}

// Wall state of one ball: the signed distance and inward normal at an anchor position. The
// signed distance is 1-Lipschitz, so sd(x) ≥ sd(anchor) − |x − anchor| tells when a ball
// cannot touch the wall without a query; near the wall the surface is taken as the tangent plane
// at the anchor's closest point until the ball has moved by a fifth of its radius.
struct WallAnchor {
  Vec anchor;
  Vec inward;
  double sd = 0;
};

struct RelaxResult {
  int iterations = 0;
  int rebuilds = 0;  // of the Verlet pair list
  double max_overlap = 0;
};

class RandomPacker {
 public:
  RandomPacker(const MeshQuery& query, const internal::MeshMeasures& m, const RadiusLaw& law,
               const PackingOptions& o, std::mt19937_64& rng)
      : query_(query), m_(m), law_(law), o_(o), rng_(rng) {}

  // Packs balls whose total volume is `ball_volume` (m³). Throws InvalidArgument when no ball
  // centre can be placed.
  Balls Pack(double ball_volume, const std::string& what, int* iterations) {
    Balls b;
    double vol = 0;
    while (vol < ball_volume || b.r.empty()) {
      const double r = law_.Draw(rng_);
      b.r.push_back(r);
      vol += 4.0 / 3.0 * kPi * r * r * r;
      if (b.r.size() > 50'000'000) throw InvalidArgument("packing: too many balls");
    }
    // Largest first, so that big balls find room while the packing is still loose.
    std::sort(b.r.begin(), b.r.end(), std::greater<>());
    const double s0 = 0.55;
    std::uniform_real_distribution<double> u(0.0, 1.0);
    b.x.resize(b.r.size());
    anchors_.resize(b.r.size());
    for (size_t i = 0; i < b.r.size(); ++i) {
      bool placed = false;
      for (int attempt = 0; attempt < 2000 && !placed; ++attempt) {
        const Vec p(m_.lower.x() + u(rng_) * (m_.upper.x() - m_.lower.x()),
                    m_.lower.y() + u(rng_) * (m_.upper.y() - m_.lower.y()),
                    m_.lower.z() + u(rng_) * (m_.upper.z() - m_.lower.z()));
        // Keeps needs the centre inside: the cheaper inside test first rejects the candidates
        // outside without a closest-point query (the same decisions as SignedDistance).
        if (!query_.Inside(p)) continue;
        Vec c;
        const double sd = query_.Closest(p, &c);
        const Vec n = sd > 0 ? Vec((p - c) / sd) : Vec::Zero();
        if (Keeps(sd, s0 * b.r[i], o_.protrusion)) {
          b.x[i] = p;
          anchors_[i] = {p, n, sd};
          placed = true;
        }
      }
      if (!placed) {
        throw InvalidArgument(fmt::format(
            "packing: {}: grain is too small for a ball of radius {:.4g} m (no place for its "
            "centre at distance ≥ r from the surface)",
            what, b.r[i]));
      }
    }
    RelaxResult rr = Relax(b, s0);
    LogDebug("{}: {} sweeps, {} pair-list rebuilds", what, rr.iterations, rr.rebuilds);
    if (iterations) *iterations = rr.iterations;
    return b;
  }

 private:
  // Updates the wall anchor of ball i if the linear model may be wrong; returns the estimated
  // signed distance at x.
  double WallDistance(size_t i, const Vec& x, double rho) {
    WallAnchor& a = anchors_[i];
    const double moved = (x - a.anchor).norm();
    const double need = (1 - o_.protrusion) * rho;
    if (a.sd - moved >= need) return a.sd - moved;  // lower bound already clear of the wall
    if (moved > 0.2 * rho) {
      Vec n;
      const double sd = query_.SignedDistance(x, &n);
      a = {x, n, sd};
      return sd;
    }
    return a.sd + a.inward.dot(x - a.anchor);
  }

  // Overlap relaxation with radius growth: the radii are scaled by s, which grows from s0 to 1
  // whenever the largest overlap is small; then sweeps continue until the largest overlap is
  // below the tolerance. Each sweep moves every ball by (ω/2) of each overlap with a neighbour
  // (Jacobi; ω > 1 over-relaxes, which converges faster in a dense packing) and out of the wall;
  // balls that stay jammed are removed one by one. Neighbours come from a Verlet list with a skin,
  // rebuilt when balls have moved or grown by more than half of it.
  RelaxResult Relax(Balls& b, double s) {
    RelaxResult res;
    const double tol = o_.overlap_tolerance;
    const double grow_below = kGrowBelow;
    const double omega = kOmega;
    std::vector<Vec> disp, built_at;
    std::vector<double> overlap_sum;
    std::vector<std::array<uint32_t, 2>> pairs;
    CellGrid grid;
    double s_built = 0;
    const double skin = 0.6 * law_.r_min;
    int stuck = 0;
    const int max_sweeps = 20000;
    for (int sweep = 0; sweep < max_sweeps; ++sweep) {
      const size_t n = b.x.size();
      // Rebuild the pair list when a pair outside it could now overlap.
      double moved = 0;
      if (built_at.size() == n) {
        for (size_t i = 0; i < n; ++i) moved = std::max(moved, (b.x[i] - built_at[i]).norm());
      }
      if (built_at.size() != n || 2 * moved + 2 * (s - s_built) * law_.r_max >= skin) {
        pairs.clear();
        grid.Build(b.x, 2 * s * law_.r_max + skin);
        grid.ForPairs(b.x, [&](uint32_t i, uint32_t j) {
          if ((b.x[j] - b.x[i]).norm() < s * (b.r[i] + b.r[j]) + skin) pairs.push_back({i, j});
        });
        built_at = b.x;
        s_built = s;
        ++res.rebuilds;
      }
      disp.assign(n, Vec::Zero());
      overlap_sum.assign(n, 0.0);
      double max_ov = 0;
      for (const auto& [i, j] : pairs) {
        const Vec d = b.x[j] - b.x[i];
        const double dist2 = d.squaredNorm();
        const double ri = s * b.r[i], rj = s * b.r[j];
        if (dist2 >= (ri + rj) * (ri + rj)) continue;
        const double dist = std::sqrt(dist2);
        const double delta = ri + rj - dist;
        // Coincident centres: separate along a fixed axis (deterministic).
        const Vec nrm = dist > 1e-15 * ri ? Vec(d / dist) : Vec(1, 0, 0);
        disp[i] -= 0.5 * omega * delta * nrm;
        disp[j] += 0.5 * omega * delta * nrm;
        overlap_sum[i] += delta;
        overlap_sum[j] += delta;
        max_ov = std::max(max_ov, delta / std::min(ri, rj));
      }
      double max_wall = 0;
      for (size_t i = 0; i < n; ++i) {
        const double rho = s * b.r[i];
        const double need = (1 - o_.protrusion) * rho;
        const double sd = WallDistance(i, b.x[i], rho);
        if (sd < need) {
          disp[i] += (need - sd) * anchors_[i].inward;
          max_wall = std::max(max_wall, (need - sd) / rho);
        }
      }
      for (size_t i = 0; i < n; ++i) b.x[i] += disp[i];
      res.iterations = sweep + 1;
      res.max_overlap = max_ov;
      const double worst = std::max(max_ov, max_wall);
      if (s < 1) {
        if (worst < grow_below) s = std::min(1.0, s * kGrowth);
        continue;
      }
      if (worst < 0.5 * tol) break;
      if (++stuck > 3000) {
        // Jammed: remove the ball with the largest summed overlap and go on.
        const size_t worst_ball = static_cast<size_t>(
            std::max_element(overlap_sum.begin(), overlap_sum.end()) - overlap_sum.begin());
        b.x.erase(b.x.begin() + static_cast<std::ptrdiff_t>(worst_ball));
        b.r.erase(b.r.begin() + static_cast<std::ptrdiff_t>(worst_ball));
        anchors_.erase(anchors_.begin() + static_cast<std::ptrdiff_t>(worst_ball));
        built_at.clear();
        stuck = 2500;
      }
    }
    return res;
  }

  const MeshQuery& query_;
  const internal::MeshMeasures& m_;
  RadiusLaw law_;
  const PackingOptions& o_;
  std::mt19937_64& rng_;
  std::vector<WallAnchor> anchors_;
};

// Makes every ball satisfy the inside rule exactly: balls slightly outside are pushed in along
// the exact inward direction, and those that cannot be are dropped. Returns the number dropped.
int64_t EnforceInside(const MeshQuery& query, double protrusion, Balls& b, int64_t* moved) {
  int64_t dropped = 0;
  Balls kept;
  for (size_t i = 0; i < b.x.size(); ++i) {
    Vec x = b.x[i];
    const double r = b.r[i];
    bool ok = false;
    for (int attempt = 0; attempt < 4 && !ok; ++attempt) {
      Vec n;
      const double sd = query.SignedDistance(x, &n);
      if (Keeps(sd, r, protrusion)) {
        ok = true;
      } else if (n.squaredNorm() > 0) {
        x += ((1 - protrusion) * r - sd + 1e-9 * r) * n;
        ++*moved;
      }
    }
    if (ok) {
      kept.x.push_back(x);
      kept.r.push_back(r);
    } else {
      ++dropped;
    }
  }
  b = std::move(kept);
  return dropped;
}

double MaxOverlap(const Balls& b) {
  CellGrid grid;
  double rmax = 0;
  for (double r : b.r) rmax = std::max(rmax, r);
  grid.Build(b.x, 2 * rmax);
  double worst = 0;
  grid.ForPairs(b.x, [&](uint32_t i, uint32_t j) {
    const double delta = b.r[i] + b.r[j] - (b.x[j] - b.x[i]).norm();
    if (delta > 0) worst = std::max(worst, delta / std::min(b.r[i], b.r[j]));
  });
  return worst;
}

// Removes the ball with the most overlap until no overlap exceeds `tol` (a last resort after
// EnforceInside moved balls). Returns the number removed.
int64_t RemoveOverlaps(Balls& b, double tol) {
  int64_t removed = 0;
  for (;;) {
    CellGrid grid;
    double rmax = 0;
    for (double r : b.r) rmax = std::max(rmax, r);
    grid.Build(b.x, 2 * rmax);
    std::vector<double> excess(b.x.size(), 0.0);
    bool any = false;
    grid.ForPairs(b.x, [&](uint32_t i, uint32_t j) {
      const double rel = (b.r[i] + b.r[j] - (b.x[j] - b.x[i]).norm()) / std::min(b.r[i], b.r[j]);
      if (rel > tol) {
        excess[i] += rel;
        excess[j] += rel;
        any = true;
      }
    });
    if (!any) return removed;
    const size_t w =
        static_cast<size_t>(std::max_element(excess.begin(), excess.end()) - excess.begin());
    b.x.erase(b.x.begin() + static_cast<std::ptrdiff_t>(w));
    b.r.erase(b.r.begin() + static_cast<std::ptrdiff_t>(w));
    ++removed;
  }
}

std::vector<std::array<uint32_t, 2>> FindBonds(const Balls& b, double gap_tolerance) {
  CellGrid grid;
  double rmax = 0;
  for (double r : b.r) rmax = std::max(rmax, r);
  grid.Build(b.x, 2 * rmax * (1 + gap_tolerance));
  std::vector<std::array<uint32_t, 2>> bonds;
  grid.ForPairs(b.x, [&](uint32_t i, uint32_t j) {
    const double gap = (b.x[j] - b.x[i]).norm() - b.r[i] - b.r[j];
    if (gap <= gap_tolerance * std::min(b.r[i], b.r[j])) bonds.push_back({i, j});
  });
  std::sort(bonds.begin(), bonds.end());
  return bonds;
}

struct UnionFind {
  std::vector<uint32_t> parent;
  explicit UnionFind(size_t n) : parent(n) { std::iota(parent.begin(), parent.end(), 0u); }
  uint32_t Find(uint32_t a) {
    while (parent[a] != a) a = parent[a] = parent[parent[a]];
    return a;
  }
  void Join(uint32_t a, uint32_t b) {
    a = Find(a);
    b = Find(b);
    if (a != b) parent[std::max(a, b)] = std::min(a, b);
  }
};

// Keeps only balls with keep[i] and renumbers the bonds between kept balls.
void Compact(Balls& b, std::vector<std::array<uint32_t, 2>>& bonds,
             const std::vector<uint8_t>& keep) {
  std::vector<uint32_t> new_index(b.x.size(), UINT32_MAX);
  Balls out;
  for (size_t i = 0; i < b.x.size(); ++i) {
    if (!keep[i]) continue;
    new_index[i] = static_cast<uint32_t>(out.x.size());
    out.x.push_back(b.x[i]);
    out.r.push_back(b.r[i]);
  }
  std::vector<std::array<uint32_t, 2>> nb;
  for (const auto& p : bonds) {
    if (new_index[p[0]] != UINT32_MAX && new_index[p[1]] != UINT32_MAX) {
      nb.push_back({new_index[p[0]], new_index[p[1]]});
    }
  }
  b = std::move(out);
  bonds = std::move(nb);
}

// Makes the bond graph one cluster: the largest component is kept; the others are removed or,
// with LoosePolicy::kBond, joined by a bond between their closest pair of balls (repeatedly, the
// closest component first).
void Connect(Balls& b, std::vector<std::array<uint32_t, 2>>& bonds, LoosePolicy policy,
             PackStats& stats) {
  const size_t n = b.x.size();
  if (n == 0) return;
  for (;;) {
    UnionFind uf(n);
    for (const auto& p : bonds) uf.Join(p[0], p[1]);
    std::map<uint32_t, size_t> size;
    for (uint32_t i = 0; i < n; ++i) ++size[uf.Find(i)];
    if (size.size() == 1) return;
    uint32_t main = 0;
    size_t best = 0;
    for (const auto& [root, s] : size) {
      if (s > best) {
        best = s;
        main = root;
      }
    }
    if (policy == LoosePolicy::kRemove) {
      std::vector<uint8_t> keep(n);
      for (uint32_t i = 0; i < n; ++i) keep[i] = uf.Find(i) == main;
      stats.loose_removed += static_cast<int64_t>(n - best);
      Compact(b, bonds, keep);
      return;
    }
    // Closest pair (surface gap) between the main cluster and any other ball.
    double best_gap = std::numeric_limits<double>::infinity();
    std::array<uint32_t, 2> pair{0, 0};
    for (uint32_t i = 0; i < n; ++i) {
      if (uf.Find(i) == main) continue;
      for (uint32_t j = 0; j < n; ++j) {
        if (uf.Find(j) != main) continue;
        const double gap = (b.x[j] - b.x[i]).norm() - b.r[i] - b.r[j];
        if (gap < best_gap) {
          best_gap = gap;
          pair = {std::min(i, j), std::max(i, j)};
        }
      }
    }
    bonds.push_back(pair);
    std::sort(bonds.begin(), bonds.end());
    ++stats.loose_bonded;
  }
}

TriangleMesh ScaledSphere(double volume) {
  TriangleMesh s = Icosphere(1.0, 4);
  double v = 0;
  for (const auto& f : s.faces) {
    const Vec a(s.vertices[static_cast<size_t>(f[0])].data());
    const Vec b(s.vertices[static_cast<size_t>(f[1])].data());
    const Vec c(s.vertices[static_cast<size_t>(f[2])].data());
    v += a.dot(b.cross(c)) / 6.0;
  }
  // Scale so that the polyhedron (not the circumscribed sphere) has the grain's volume.
  const double k = std::cbrt(volume / v);
  for (auto& p : s.vertices) {
    for (double& c : p) c *= k;
  }
  return s;
}

}  // namespace

void PackingOptions::Validate() const {
  auto bad = [](const std::string& option, double value, std::string_view why) {
    return InvalidArgument(fmt::format("packing: {} {}: {}", option, value, why));
  };
  if (!(ratio >= 1 && ratio <= 1000)) throw bad("--ratio", ratio, "must be in [1, 1000]");
  if (!(ball_radius >= 0) || !std::isfinite(ball_radius)) {
    throw bad("--ball-radius", ball_radius, "must be a positive length in metres");
  }
  if (!(r_min >= 0) || !(r_max >= 0) || !std::isfinite(r_min) || !std::isfinite(r_max)) {
    throw bad("--r-min/--r-max", r_min, "must be positive lengths in metres");
  }
  if ((r_min > 0) != (r_max > 0)) {
    throw InvalidArgument("packing: --r-min and --r-max must be given together");
  }
  if (r_min > 0 && r_min > r_max) {
    throw InvalidArgument(
        fmt::format("packing: --r-min {} is larger than --r-max {}", r_min, r_max));
  }
  if (r_min > 0 && r_max > 3 * r_min * (1 + 1e-12)) {
    throw InvalidArgument(
        fmt::format("packing: --r-max {} / --r-min {} = {:.3g} exceeds the largest radius ratio 3",
                    r_max, r_min, r_max / r_min));
  }
  if (r_min > 0 && ball_radius > 0) {
    throw InvalidArgument("packing: give either --ball-radius or --r-min/--r-max, not both");
  }
  if (method != Method::kRandom && r_min > 0 && r_min != r_max) {
    throw InvalidArgument(fmt::format(
        "packing: --method {} fills a mono-sized lattice; --r-min and --r-max must be equal (use "
        "--method random for a size distribution)",
        MethodName(method)));
  }
  if (method != Method::kRandom && size_distribution == SizeDistribution::kLognormal) {
    throw InvalidArgument(fmt::format(
        "packing: --size-distribution lognormal with --method {}: a lattice is mono-sized (radii "
        "drawn on lattice sites overlap or leave gaps); use --method random for a distribution",
        MethodName(method)));
  }
  if (!(radius_ratio >= 1 && radius_ratio <= 3)) {
    throw bad("--radius-ratio", radius_ratio, "must be in [1, 3]");
  }
  if (!(solid_fraction > 0 && solid_fraction <= 0.66)) {
    throw bad("--solid-fraction", solid_fraction,
              "cannot be reached: a random packing stays below 0.66 (random close packing); use "
              "--method hcp or fcc for 0.74");
  }
  if (!(overlap_tolerance > 0 && overlap_tolerance <= 0.2)) {
    throw bad("--overlap-tolerance", overlap_tolerance, "must be in (0, 0.2]");
  }
  if (!(gap_tolerance >= 0 && gap_tolerance <= 1)) {
    throw bad("--gap-tolerance", gap_tolerance, "must be in [0, 1]");
  }
  if (!(bond_radius_multiplier > 0 && bond_radius_multiplier <= 1)) {
    throw bad("--bond-radius-multiplier", bond_radius_multiplier, "must be in (0, 1]");
  }
  if (!(protrusion >= 0 && protrusion < 1))
    throw bad("--protrusion", protrusion, "must be in [0, 1)");
  if (!(flaws >= 0 && flaws <= 0.5)) throw bad("--flaws", flaws, "must be in [0, 0.5]");
}

Json PackingOptions::ToJson() const {
  Json j = Json::MakeObject();
  j["method"] = MethodName(method);
  j["ratio"] = ratio;
  j["ball_radius"] = ball_radius;
  j["r_min"] = r_min;
  j["r_max"] = r_max;
  j["size_distribution"] =
      size_distribution == SizeDistribution::kUniform ? "uniform" : "lognormal";
  j["radius_ratio"] = radius_ratio;
  j["solid_fraction"] = solid_fraction;
  j["overlap_tolerance"] = overlap_tolerance;
  j["gap_tolerance"] = gap_tolerance;
  j["bond_radius_multiplier"] = bond_radius_multiplier;
  j["protrusion"] = protrusion;
  j["loose"] = loose == LoosePolicy::kRemove ? "remove" : "bond";
  j["flaws"] = flaws;
  j["control_spheres"] = control_spheres;
  return j;
}

TriangleMesh Icosphere(double radius, int level) {
  const double t = (1 + std::sqrt(5.0)) / 2;
  std::vector<Vec> v = {{-1, t, 0},  {1, t, 0},  {-1, -t, 0}, {1, -t, 0}, {0, -1, t},  {0, 1, t},
                        {0, -1, -t}, {0, 1, -t}, {t, 0, -1},  {t, 0, 1},  {-t, 0, -1}, {-t, 0, 1}};
  for (Vec& p : v) p.normalize();
  std::vector<std::array<int32_t, 3>> f = {
      {0, 11, 5},  {0, 5, 1},  {0, 1, 7},  {0, 7, 10}, {0, 10, 11}, {1, 5, 9}, {5, 11, 4},
      {11, 10, 2}, {10, 7, 6}, {7, 1, 8},  {3, 9, 4},  {3, 4, 2},   {3, 2, 6}, {3, 6, 8},
      {3, 8, 9},   {4, 9, 5},  {2, 4, 11}, {6, 2, 10}, {8, 6, 7},   {9, 8, 1}};
  for (int l = 0; l < level; ++l) {
    std::map<std::pair<int32_t, int32_t>, int32_t> mid;
    auto midpoint = [&](int32_t a, int32_t b) {
      auto key = std::minmax(a, b);
      auto it = mid.find(key);
      if (it != mid.end()) return it->second;
      v.push_back((v[static_cast<size_t>(a)] + v[static_cast<size_t>(b)]).normalized());
      const auto id = static_cast<int32_t>(v.size() - 1);
      mid[key] = id;
      return id;
    };
    std::vector<std::array<int32_t, 3>> next;
    next.reserve(f.size() * 4);
    for (const auto& tri : f) {
      const int32_t a = midpoint(tri[0], tri[1]), b = midpoint(tri[1], tri[2]),
                    c = midpoint(tri[2], tri[0]);
      next.push_back({tri[0], a, c});
      next.push_back({tri[1], b, a});
      next.push_back({tri[2], c, b});
      next.push_back({a, b, c});
    }
    f = std::move(next);
  }
  TriangleMesh mesh;
  for (const Vec& p : v) mesh.vertices.push_back({radius * p.x(), radius * p.y(), radius * p.z()});
  mesh.faces = std::move(f);
  return mesh;
}

uint64_t GrainSeed(uint64_t run_seed, uint32_t grain_id, bool control) {
  return SplitMix(SplitMix(run_seed) ^ (static_cast<uint64_t>(grain_id) << 1 | (control ? 1 : 0)));
}

Agglomerate PackGrain(const GrainInput& grain, const PackingOptions& o, uint64_t seed, bool control,
                      PackStats* stats_out) {
  PackStats stats;
  const std::string what = control ? fmt::format("{} (control sphere)", grain.name) : grain.name;
  internal::MeshMeasures gm = internal::CheckMesh(grain.mesh, grain.name);
  const double grain_volume = grain.volume > 0 ? grain.volume : gm.volume;
  const double eq_diameter =
      grain.equivalent_diameter > 0 ? grain.equivalent_diameter : std::cbrt(6 * grain_volume / kPi);
  TriangleMesh sphere;
  const TriangleMesh* mesh = &grain.mesh;
  internal::MeshMeasures m = gm;
  if (control) {
    sphere = ScaledSphere(grain_volume);
    mesh = &sphere;
    m = internal::CheckMesh(sphere, what);
  }
  const RadiusLaw law = ResolveRadii(o, eq_diameter);
  if (4.0 / 3.0 * kPi * std::pow(law.r_min, 3) > m.volume) {
    throw InvalidArgument(fmt::format(
        "packing: {}: grain volume {:.4g} m³ is smaller than one ball of radius {:.4g} m", what,
        m.volume, law.r_min));
  }
  MeshQuery query(*mesh);
  std::mt19937_64 rng(GrainSeed(seed, grain.id, control));
  Balls balls;
  internal::EnvelopeMetrics env;
  const double voxel = law.r_mean / 3;
  const double depth = 2 * law.r_max;
  const double probe = law.r_mean;
  const double min_interior = 200 * 4.0 / 3.0 * kPi * std::pow(law.r_mean, 3);
  // Volumes and the interior first; the distances to the surface only for the packing kept.
  auto measure = [&](const Balls& b, bool distances) {
    return internal::MeasureEnvelope(b.x, b.r, probe, voxel, depth, *mesh,
                                     distances ? &query : nullptr);
  };
  if (o.method == Method::kRandom) {
    // Volume available to the balls: the grain less a layer of about half a radius near the
    // wall where a random packing is loose; Steiner's formula V − A t + A² t²/(3V) − 4π t³/3 is
    // exact for a sphere and close for compact grains. The count is then corrected from the
    // measured interior solid fraction.
    const double t = 0.5 * law.r_mean;
    double avail = m.volume - m.area * t + m.area * m.area * t * t / (3 * m.volume) -
                   4.0 / 3.0 * kPi * t * t * t;
    avail = std::max(avail, 0.25 * m.volume);
    const double aim = o.solid_fraction + 0.03;
    double ball_volume = aim * avail;
    double best_fraction = -1;
    for (int pass = 0; pass < 3; ++pass) {
      RandomPacker packer(query, m, law, o, rng);
      int iterations = 0;
      auto t0 = std::chrono::steady_clock::now();
      Balls b = packer.Pack(ball_volume, what, &iterations);
      auto t1 = std::chrono::steady_clock::now();
      stats.iterations += iterations;
      internal::EnvelopeMetrics e = measure(b, false);
      auto t2 = std::chrono::steady_clock::now();
      LogDebug("pack {:.3f} s measure {:.3f} s", std::chrono::duration<double>(t1 - t0).count(),
               std::chrono::duration<double>(t2 - t1).count());
      const bool interior_ok = e.interior_volume >= min_interior;
      const double fraction =
          interior_ok ? e.interior_solid_fraction
                      : (e.envelope_volume > 0 ? e.union_volume / e.envelope_volume : 0);
      if (fraction > best_fraction) {
        best_fraction = fraction;
        balls = std::move(b);
        env = std::move(e);
      }
      if (!interior_ok || fraction >= o.solid_fraction) break;
      ball_volume *= std::min(1.15, aim / std::max(fraction, 0.3));
    }
  } else {
    balls = LatticeFill(query, m, law.r_mean, o.method, o.protrusion, rng);
  }
  int64_t moved = 0;
  stats.outside_removed += EnforceInside(query, o.protrusion, balls, &moved);
  stats.outside_removed += RemoveOverlaps(balls, o.overlap_tolerance);
  // The envelope measured during the random packing is still valid if nothing changed since.
  bool measured = o.method == Method::kRandom && moved == 0 && stats.outside_removed == 0;
  if (balls.x.empty()) {
    throw InvalidArgument(fmt::format(
        "packing: {}: no ball of radius {:.4g} m fits inside the surface (grain smaller than one "
        "ball)",
        what, law.r_max));
  }
  std::vector<std::array<uint32_t, 2>> bonds = FindBonds(balls, o.gap_tolerance);
  Connect(balls, bonds, o.loose, stats);
  if (stats.loose_removed > 0) measured = false;
  if (o.flaws > 0) {
    measured = false;
    const auto n = balls.x.size();
    const auto remove = static_cast<size_t>(std::llround(o.flaws * static_cast<double>(n)));
    std::vector<uint32_t> order(n);
    std::iota(order.begin(), order.end(), 0u);
    std::vector<uint8_t> keep(n, 1);
    for (size_t k = 0; k < remove && k < n; ++k) {
      std::uniform_int_distribution<size_t> pick(k, n - 1);
      std::swap(order[k], order[pick(rng)]);
      keep[order[k]] = 0;
    }
    stats.flaws_removed = static_cast<int64_t>(std::min(remove, n));
    Compact(balls, bonds, keep);
    Connect(balls, bonds, o.loose, stats);
  }
  if (balls.x.empty()) {
    throw InvalidArgument(fmt::format("packing: {}: no ball left after removing flaws", what));
  }
  if (measured) {
    internal::EnvelopeDistances(*mesh, query, env);
  } else {
    env = measure(balls, true);
  }
  const bool interior_ok = env.interior_volume >= min_interior;
  const double fraction =
      interior_ok ? env.interior_solid_fraction
                  : (env.envelope_volume > 0 ? env.union_volume / env.envelope_volume : 0);
  // A requested solid fraction is checked where it is measurable (a large enough interior) and
  // before flaws, which lower it on purpose.
  if (o.method == Method::kRandom && interior_ok && o.flaws == 0 &&
      fraction < o.solid_fraction - 0.005) {
    throw InvalidArgument(fmt::format(
        "packing: {}: interior solid fraction {:.3f} is below --solid-fraction {:.3f}: it cannot "
        "be reached with these ball sizes",
        what, fraction, o.solid_fraction));
  }

  Agglomerate a;
  a.id = grain.id;
  a.control_of = control ? grain.id : 0;
  a.centroid = grain.centroid;
  a.rotation = grain.rotation;
  a.grain_volume = grain_volume;
  a.equivalent_diameter = eq_diameter;
  a.positions.reserve(balls.x.size());
  for (const Vec& x : balls.x) a.positions.push_back({x.x(), x.y(), x.z()});
  a.radii = balls.r;
  a.bonds = bonds;
  a.bond_radii.reserve(bonds.size());
  Eigen::Matrix3d fabric = Eigen::Matrix3d::Zero();
  for (const auto& p : bonds) {
    a.bond_radii.push_back(o.bond_radius_multiplier * std::min(balls.r[p[0]], balls.r[p[1]]));
    const Vec d = (balls.x[p[1]] - balls.x[p[0]]).normalized();
    fabric += d * d.transpose();
  }
  if (!bonds.empty()) {
    fabric /= static_cast<double>(bonds.size());
    Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> es(fabric);
    const Vec ev = es.eigenvalues();  // ascending
    a.fabric = {ev[2], ev[1], ev[0]};
  }
  a.r_min = *std::min_element(balls.r.begin(), balls.r.end());
  a.r_max = *std::max_element(balls.r.begin(), balls.r.end());
  a.solid_fraction = fraction;
  a.coordination = 2.0 * static_cast<double>(bonds.size()) / static_cast<double>(balls.x.size());
  a.volume_error = (env.envelope_volume - grain_volume) / grain_volume;
  a.hausdorff = env.hausdorff;
  a.rms_distance = env.rms_distance;
  a.max_overlap = MaxOverlap(balls);
  a.removed_balls = stats.loose_removed + stats.flaws_removed;
  LogDebug("{}: {} balls, {} bonds, solid fraction {:.3f}, volume error {:+.3f}, {} sweeps", what,
           a.radii.size(), a.bonds.size(), a.solid_fraction, a.volume_error, stats.iterations);
  if (stats_out) *stats_out = stats;
  return a;
}

}  // namespace ct2dem::packing
