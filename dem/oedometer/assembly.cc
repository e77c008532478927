#include "dem/oedometer/assembly.h"

#include <fmt/format.h>

#include <algorithm>
#include <cmath>
#include <limits>
#include <numbers>
#include <numeric>
#include <unordered_map>

#include "core/error.h"
#include "core/log.h"
#include "dem/oedometer/analysis.h"

namespace ct2dem::oedometer {
namespace {

constexpr double kPi = std::numbers::pi;

[[noreturn]] void Bad(const std::string& message) {
  throw InvalidArgument("oedometer: " + message);
}

using V3 = std::array<double, 3>;

V3 Rotate(const std::array<double, 9>& q, const V3& p) {
  return {q[0] * p[0] + q[1] * p[1] + q[2] * p[2], q[3] * p[0] + q[4] * p[1] + q[5] * p[2],
          q[6] * p[0] + q[7] * p[1] + q[8] * p[2]};
}

// Standard normal quantile by bisection on erfc: only a handful of calls per sample, so exactness
// matters more than speed.
double NormalQuantile(double p) {
  double lo = -10, hi = 10;
  for (int i = 0; i < 200 && hi - lo > 1e-13; ++i) {
    const double mid = 0.5 * (lo + hi);
    (0.5 * std::erfc(-mid / std::sqrt(2.0)) < p ? lo : hi) = mid;
  }
  return 0.5 * (lo + hi);
}

// Grain size and mass weight of a library agglomerate: the SH-surface values when the packing
// stage recorded them, the balls' otherwise.
double GrainDiameter(const Agglomerate& a) {
  if (a.equivalent_diameter > 0) return a.equivalent_diameter;
  if (a.grain_volume > 0) return EquivalentDiameter(a.grain_volume);
  return EquivalentDiameter(BallsVolume(a.radii));
}
double GrainVolume(const Agglomerate& a) {
  return a.grain_volume > 0 ? a.grain_volume : BallsVolume(a.radii);
}

// Uniform grid over bounding-sphere centres for the overlap test of random sequential placement.
class SphereGrid {
 public:
  explicit SphereGrid(double cell) : cell_(cell) {}
  void Insert(const V3& c, uint32_t index) { cells_[Key(Cell(c))].push_back(index); }
  template <typename Fn>
  bool AnyNear(const V3& c, Fn&& overlaps) const {
    const auto k = Cell(c);
    for (int dx = -1; dx <= 1; ++dx)
      for (int dy = -1; dy <= 1; ++dy)
        for (int dz = -1; dz <= 1; ++dz) {
          auto it = cells_.find(Key({k[0] + dx, k[1] + dy, k[2] + dz}));
          if (it == cells_.end()) continue;
          for (uint32_t j : it->second)
            if (overlaps(j)) return true;
        }
    return false;
  }

 private:
  std::array<int64_t, 3> Cell(const V3& c) const {
    return {static_cast<int64_t>(std::floor(c[0] / cell_)),
            static_cast<int64_t>(std::floor(c[1] / cell_)),
            static_cast<int64_t>(std::floor(c[2] / cell_))};
  }
  static uint64_t Key(const std::array<int64_t, 3>& k) { return GridCellKey(k[0], k[1], k[2]); }
  double cell_;
  std::unordered_map<uint64_t, std::vector<uint32_t>> cells_;
};

}  // namespace

Placement ParsePlacement(const std::string& text) {
  if (text == "rsa") return Placement::kRsa;
  if (text == "drop") return Placement::kDrop;
  Bad(fmt::format("sample.placement = \"{}\": expected rsa or drop", text));
}

Pick ParsePick(const std::string& text, const std::string& key) {
  if (text == "all") return Pick::kAll;
  if (text == "list") return Pick::kList;
  if (text == "random") return Pick::kRandom;
  Bad(fmt::format("{} = \"{}\": expected all, list or random", key, text));
}

void AssemblyOptions::Validate() const {
  if (pick == Pick::kList && grains.empty()) Bad("sample.grains: empty list with pick = \"list\"");
  if (pick == Pick::kRandom && count <= 0) {
    Bad(fmt::format("sample.count = {}: must be > 0 with pick = \"random\"", count));
  }
  if (!(target_d50 >= 0)) Bad(fmt::format("sample.target_d50 = {} m: must be >= 0", target_d50));
  if (!(target_cu == 0 || target_cu > 1)) {
    Bad(fmt::format("sample.target_cu = {}: must be 0 (keep) or > 1", target_cu));
  }
  if (target_cu > 0 && target_d50 <= 0) Bad("sample.target_cu needs sample.target_d50");
  if (!(cylinder_diameter >= 0)) {
    Bad(fmt::format("sample.cylinder_diameter = {} m: must be >= 0", cylinder_diameter));
  }
  if (!(diameter_ratio >= 1)) {
    Bad(fmt::format("sample.diameter_ratio = {}: must be >= 1", diameter_ratio));
  }
  if (!(initial_fraction > 0 && initial_fraction < 0.6)) {
    Bad(fmt::format("sample.initial_fraction = {}: must be in (0, 0.6)", initial_fraction));
  }
  if (drop_candidates <= 0) {
    Bad(fmt::format("sample.drop_candidates = {}: must be > 0", drop_candidates));
  }
  if (max_attempts <= 0) Bad(fmt::format("sample.max_attempts = {}: must be > 0", max_attempts));
  if (!(growth > 0)) Bad(fmt::format("sample.growth = {}: must be > 0", growth));
  if (!(clearance >= 0)) Bad(fmt::format("sample.clearance = {}: must be >= 0", clearance));
}

Json AssemblyOptions::ToJson() const {
  Json j = Json::MakeObject();
  j["pick"] = pick == Pick::kAll ? "all" : pick == Pick::kList ? "list" : "random";
  Json ids = Json::MakeArray();
  for (uint32_t g : grains) ids.push_back(Json(g));
  j["grains"] = ids;
  j["count"] = count;
  j["controls"] = controls;
  j["rotate"] = rotate;
  j["target_d50"] = target_d50;
  j["target_cu"] = target_cu;
  j["cylinder_diameter"] = cylinder_diameter;
  j["diameter_ratio"] = diameter_ratio;
  j["placement"] = placement == Placement::kDrop ? "drop" : "rsa";
  j["drop_candidates"] = drop_candidates;
  j["initial_fraction"] = initial_fraction;
  j["max_attempts"] = max_attempts;
  j["growth"] = growth;
  j["clearance"] = clearance;
  return j;
}

double Sample::SurfaceVolume() const {
  double v = 0;
  for (const auto& g : grains) v += g.surface_volume;
  return v;
}
double Sample::BallVolume() const { return BallsVolume(radii); }
double Sample::MaxGrainDiameter() const {
  double d = 0;
  for (const auto& g : grains) d = std::max(d, g.equivalent_diameter);
  return d;
}

std::vector<Agglomerate> ReadLibrary(const std::filesystem::path& path) {
  h5::File file = OpenAgglomeratesFile(path);
  std::vector<Agglomerate> library = ReadAgglomerates(file);
  if (library.empty()) Bad(fmt::format("{} holds no agglomerates", path.string()));
  return library;
}

double Uniform01(std::mt19937_64& rng) {
  return (static_cast<double>(rng() >> 11) + 0.5) * 0x1p-53;
}

std::array<double, 9> RandomRotation(std::mt19937_64& rng) {
  // Shoemake (1992), "Uniform random rotations", Graphics Gems III: a unit quaternion from three
  // uniforms is uniform on S³, so its rotation is uniform on SO(3).
  const double u1 = Uniform01(rng), u2 = Uniform01(rng), u3 = Uniform01(rng);
  const double a = std::sqrt(1 - u1), b = std::sqrt(u1);
  const double x = a * std::sin(2 * kPi * u2), y = a * std::cos(2 * kPi * u2);
  const double z = b * std::sin(2 * kPi * u3), w = b * std::cos(2 * kPi * u3);
  return {1 - 2 * (y * y + z * z), 2 * (x * y - z * w),     2 * (x * z + y * w),
          2 * (x * y + z * w),     1 - 2 * (x * x + z * z), 2 * (y * z - x * w),
          2 * (x * z - y * w),     2 * (y * z + x * w),     1 - 2 * (x * x + y * y)};
}

// Placement::kDrop. Grains in random order; each is tried at `drop_candidates` random horizontal
// positions, lowered until one of its balls meets the floor or a ball of a grain already placed
// (keeping a gap of clearance × the smaller radius), and left at the lowest candidate. Placed
// balls are kept in a 2-D grid of columns (cell = the largest ball diameter with its gap), so a
// ball's possible supports are in the 3×3 columns around it. Returns the top of the balls.
template <typename LocalOf>
double DropGrains(const std::vector<Agglomerate>& library, const std::vector<uint32_t>& picks,
                  const std::vector<double>& scale, const AssemblyOptions& options,
                  double cylinder_radius, std::mt19937_64& rng, LocalOf&& local_of,
                  std::vector<V3>& centers, std::vector<std::array<double, 9>>& rotation) {
  const size_t n = picks.size();
  double r_ball_max = 0;
  for (size_t k = 0; k < n; ++k)
    for (double r : library[picks[k]].radii) r_ball_max = std::max(r_ball_max, r * scale[k]);
  const double cell = 2 * r_ball_max * (1 + options.clearance);
  const int nc = static_cast<int>(std::ceil(2 * cylinder_radius / cell)) + 1;
  auto cell_of = [&](double v) {
    return std::clamp(static_cast<int>(std::floor((v + cylinder_radius) / cell)), 0, nc - 1);
  };
  std::vector<std::vector<uint32_t>> columns(static_cast<size_t>(nc) * nc);
  std::vector<V3> placed;  // ball centres of the grains placed so far
  std::vector<double> placed_r;

  std::vector<size_t> order(n);
  std::iota(order.begin(), order.end(), 0);
  for (size_t k = n; k > 1; --k) {  // Fisher-Yates with our portable uniform
    const size_t j = std::min(k - 1, static_cast<size_t>(Uniform01(rng) * static_cast<double>(k)));
    std::swap(order[k - 1], order[j]);
  }
  double top = 0;
  std::vector<V3> rel;
  std::vector<double> rad;
  for (size_t k : order) {
    if (options.rotate) rotation[k] = RandomRotation(rng);
    const Agglomerate& a = library[picks[k]];
    const V3& c0 = local_of(k).center;
    rel.resize(a.radii.size());
    rad.resize(a.radii.size());
    double rho = 0, z_floor = 0;
    for (size_t b = 0; b < a.radii.size(); ++b) {
      const V3 p{a.positions[b][0] * scale[k] - c0[0], a.positions[b][1] * scale[k] - c0[1],
                 a.positions[b][2] * scale[k] - c0[2]};
      rel[b] = Rotate(rotation[k], p);
      rad[b] = a.radii[b] * scale[k];
      rho = std::max(rho, std::hypot(rel[b][0], rel[b][1]) + rad[b]);
      z_floor = std::max(z_floor, rad[b] * (1 + options.clearance) - rel[b][2]);
    }
    const double reach = cylinder_radius - rho * (1 + 1e-9) - 1e-12;
    if (reach < 0) {
      Bad(
          fmt::format("sample.cylinder_diameter = {:.6g} m is too small for grain {} ({:.6g} m "
                      "across in its rotation)",
                      2 * cylinder_radius, a.id, 2 * rho));
    }
    double best_z = std::numeric_limits<double>::infinity();
    V3 best{};
    for (int cand = 0; cand < options.drop_candidates; ++cand) {
      double cx, cy;
      do {
        cx = (2 * Uniform01(rng) - 1) * reach;
        cy = (2 * Uniform01(rng) - 1) * reach;
      } while (cx * cx + cy * cy > reach * reach);
      double z = z_floor;
      for (size_t b = 0; b < rel.size() && z < best_z; ++b) {
        const double bx = cx + rel[b][0], by = cy + rel[b][1];
        const int ix = cell_of(bx), iy = cell_of(by);
        for (int gx = std::max(0, ix - 1); gx <= std::min(nc - 1, ix + 1); ++gx)
          for (int gy = std::max(0, iy - 1); gy <= std::min(nc - 1, iy + 1); ++gy)
            for (uint32_t j : columns[static_cast<size_t>(gx) * nc + gy]) {
              const double dx = bx - placed[j][0], dy = by - placed[j][1];
              const double lim =
                  rad[b] + placed_r[j] + options.clearance * std::min(rad[b], placed_r[j]);
              const double d2 = dx * dx + dy * dy;
              if (d2 >= lim * lim) continue;
              z = std::max(z, placed[j][2] + std::sqrt(lim * lim - d2) - rel[b][2]);
            }
      }
      if (z < best_z) {
        best_z = z;
        best = {cx, cy, z};
      }
    }
    centers[k] = best;
    for (size_t b = 0; b < rel.size(); ++b) {
      const V3 w{best[0] + rel[b][0], best[1] + rel[b][1], best[2] + rel[b][2]};
      columns[static_cast<size_t>(cell_of(w[0])) * nc + cell_of(w[1])].push_back(
          static_cast<uint32_t>(placed.size()));
      placed.push_back(w);
      placed_r.push_back(rad[b]);
      top = std::max(top, w[2] + rad[b]);
    }
  }
  return top;
}

Sample AssembleSample(const std::vector<Agglomerate>& library, const AssemblyOptions& options,
                      uint64_t seed) {
  options.Validate();
  if (library.empty()) Bad("the agglomerate library is empty: nothing to assemble");
  std::mt19937_64 rng(seed);

  // --- pick
  std::vector<uint32_t> kind;  // library rows of the requested kind
  for (uint32_t i = 0; i < library.size(); ++i) {
    if ((library[i].control_of != 0) == options.controls) kind.push_back(i);
  }
  if (kind.empty()) {
    Bad(options.controls ? "sample.controls = true but the file has no control agglomerates "
                           "(run ct2dem-packing with its control option)"
                         : "the file holds only control agglomerates");
  }
  std::vector<uint32_t> picks;
  if (options.pick == Pick::kAll) {
    picks = kind;
  } else if (options.pick == Pick::kRandom) {
    for (int k = 0; k < options.count; ++k) {
      picks.push_back(kind[std::min<size_t>(kind.size() - 1,
                                            static_cast<size_t>(Uniform01(rng) * kind.size()))]);
    }
  } else {
    std::unordered_map<uint32_t, uint32_t> by_grain;  // grain id → row (control: controlled id)
    for (uint32_t i : kind) {
      by_grain.emplace(options.controls ? library[i].control_of : library[i].id, i);
    }
    for (uint32_t id : options.grains) {
      auto it = by_grain.find(id);
      if (it == by_grain.end()) {
        Bad(fmt::format("sample.grains: grain {} has no {}agglomerate in the file", id,
                        options.controls ? "control " : ""));
      }
      picks.push_back(it->second);
    }
  }

  // --- scale to the target grading
  const size_t n = picks.size();
  std::vector<double> diam(n), mass(n), scale(n, 1.0);
  for (size_t k = 0; k < n; ++k) {
    const Agglomerate& a = library[picks[k]];
    if (a.radii.empty()) Bad(fmt::format("grain {} has no balls", a.id));
    diam[k] = GrainDiameter(a);
    mass[k] = GrainVolume(a);
  }
  if (options.target_d50 > 0) {
    if (options.target_cu == 0) {
      const double d50 = GradingFromParticles(diam, mass).SizeAt(0.5);
      std::fill(scale.begin(), scale.end(), options.target_d50 / d50);
    } else {
      // Each grain keeps its rank: its mass-weighted mid-quantile q is mapped onto the log-normal
      // grading ln d = ln D50 + s·z(q), with s chosen so that D60/D10 = Cu. Rescaling changes the
      // masses (∝ scale³) and so the quantiles: iterate to the fixed point (ranks never change,
      // and a few tens of sweeps settle it to well below the grading's discreteness).
      const double s = std::log(options.target_cu) / (NormalQuantile(0.6) - NormalQuantile(0.1));
      std::vector<size_t> order(n);
      std::iota(order.begin(), order.end(), 0);
      std::stable_sort(order.begin(), order.end(),
                       [&](size_t a, size_t b) { return diam[a] < diam[b]; });
      std::vector<double> target(n);
      for (size_t k = 0; k < n; ++k) target[k] = diam[k];
      for (int sweep = 0; sweep < 100; ++sweep) {
        double total = 0;
        for (size_t k = 0; k < n; ++k) total += mass[k] * std::pow(target[k] / diam[k], 3);
        double before = 0, change = 0;
        for (size_t k : order) {
          const double mk = mass[k] * std::pow(target[k] / diam[k], 3);
          const double q = (before + 0.5 * mk) / total;
          before += mk;
          const double t = options.target_d50 * std::exp(s * NormalQuantile(q));
          change = std::max(change, std::abs(t / target[k] - 1));
          target[k] = t;
        }
        if (change < 1e-10) break;
      }
      for (size_t k = 0; k < n; ++k) scale[k] = target[k] / diam[k];
    }
  }

  // --- bounding spheres (local frame, scaled): centre of the balls' box, radius to the farthest
  // ball surface.
  struct Local {
    V3 center;
    double radius;
  };
  std::vector<Local> local(n);
  double r_max = 0, d_max = 0, bs_volume = 0;
  for (size_t k = 0; k < n; ++k) {
    const Agglomerate& a = library[picks[k]];
    V3 lo{1e300, 1e300, 1e300}, hi{-1e300, -1e300, -1e300};
    for (size_t b = 0; b < a.radii.size(); ++b)
      for (int c = 0; c < 3; ++c) {
        lo[c] = std::min(lo[c], a.positions[b][c] - a.radii[b]);
        hi[c] = std::max(hi[c], a.positions[b][c] + a.radii[b]);
      }
    V3 center{};
    for (int c = 0; c < 3; ++c) center[c] = 0.5 * (lo[c] + hi[c]);
    double rad = 0;
    for (size_t b = 0; b < a.radii.size(); ++b) {
      const double dx = a.positions[b][0] - center[0], dy = a.positions[b][1] - center[1],
                   dz = a.positions[b][2] - center[2];
      rad = std::max(rad, std::sqrt(dx * dx + dy * dy + dz * dz) + a.radii[b]);
    }
    for (int c = 0; c < 3; ++c) center[c] *= scale[k];
    local[k] = {center, rad * scale[k]};
    r_max = std::max(r_max, local[k].radius);
    d_max = std::max(d_max, diam[k] * scale[k]);
    bs_volume += SphereVolume(local[k].radius);
  }

  Sample sample;
  const double diameter =
      options.cylinder_diameter > 0 ? options.cylinder_diameter : options.diameter_ratio * d_max;
  sample.cylinder_radius = 0.5 * diameter;
  if (2 * r_max * (1 + options.clearance) >= diameter) {
    Bad(
        fmt::format("sample.cylinder_diameter = {:.6g} m is too small: the largest grain's "
                    "bounding sphere is {:.6g} m across (largest grain {:.6g} m; the diameter "
                    "should be at least {} times that)",
                    diameter, 2 * r_max, d_max, options.diameter_ratio));
  }
  if (diameter < options.diameter_ratio * d_max * (1 - 1e-12)) {
    sample.warnings.push_back(
        fmt::format("cylinder diameter {:.6g} m is only {:.3g} times the largest grain ({:.6g} "
                    "m); below {} wall effects bias the void ratio and K0",
                    diameter, diameter / d_max, d_max, options.diameter_ratio));
    LogWarning("{}", sample.warnings.back());
  }

  std::vector<V3> centers(n);
  std::vector<std::array<double, 9>> rotation(n, {1, 0, 0, 0, 1, 0, 0, 0, 1});
  if (options.placement == Placement::kDrop) {
    sample.height = DropGrains(
        library, picks, scale, options, sample.cylinder_radius, rng,
        [&](size_t k) -> const Local& { return local[k]; }, centers, rotation);
  } else {
    // --- random sequential placement, largest first (small grains fill the gaps later)
    std::vector<size_t> order(n);
    std::iota(order.begin(), order.end(), 0);
    std::stable_sort(order.begin(), order.end(),
                     [&](size_t a, size_t b) { return local[a].radius > local[b].radius; });
    const double area = kPi * sample.cylinder_radius * sample.cylinder_radius;
    double height = std::max(2 * r_max * (1 + options.clearance),
                             bs_volume / (options.initial_fraction * area));
    SphereGrid grid(2 * r_max * (1 + options.clearance));
    int growths = 0;
    for (size_t k : order) {
      if (options.rotate) rotation[k] = RandomRotation(rng);
      const double rk = local[k].radius;
      const double reach = sample.cylinder_radius - rk * (1 + options.clearance);
      for (int attempt = 0;; ++attempt) {
        if (attempt == options.max_attempts) {
          height *= 1 + options.growth;
          attempt = 0;
          if (++growths > 1000) Bad("sample placement failed: the column kept growing");
        }
        const double px = (2 * Uniform01(rng) - 1) * reach, py = (2 * Uniform01(rng) - 1) * reach;
        if (px * px + py * py > reach * reach) continue;
        const double pz = rk + Uniform01(rng) * std::max(0.0, height - 2 * rk);
        const V3 c{px, py, pz};
        const bool hit = grid.AnyNear(c, [&](uint32_t j) {
          const double gap = options.clearance * std::min(rk, local[j].radius);
          const double dx = c[0] - centers[j][0], dy = c[1] - centers[j][1],
                       dz = c[2] - centers[j][2];
          const double lim = rk + local[j].radius + gap;
          return dx * dx + dy * dy + dz * dz < lim * lim;
        });
        if (hit) continue;
        centers[k] = c;
        grid.Insert(c, static_cast<uint32_t>(k));
        break;
      }
    }
    double top = 0;
    for (size_t k = 0; k < n; ++k) top = std::max(top, centers[k][2] + local[k].radius);
    sample.height = std::max(height, top);
    if (growths > 0) LogInfo("sample column grew {} times to {:.6g} m", growths, sample.height);
  }

  // --- balls and bonds in world coordinates, in pick order
  for (size_t k = 0; k < n; ++k) {
    const Agglomerate& a = library[picks[k]];
    PlacedGrain g;
    g.source_id = a.id;
    g.source_index = picks[k];
    g.control = a.control_of != 0;
    g.scale = scale[k];
    g.rotation = rotation[k];
    g.sphere_center = centers[k];
    g.sphere_radius = local[k].radius;
    const V3 rc = Rotate(rotation[k], local[k].center);
    for (int c = 0; c < 3; ++c) g.origin[c] = centers[k][c] - rc[c];
    g.ball_begin = static_cast<uint32_t>(sample.radii.size());
    g.bond_begin = static_cast<uint32_t>(sample.bonds.size());
    for (size_t b = 0; b < a.radii.size(); ++b) {
      const V3 p{a.positions[b][0] * scale[k], a.positions[b][1] * scale[k],
                 a.positions[b][2] * scale[k]};
      const V3 q = Rotate(rotation[k], p);
      sample.positions.push_back({g.origin[0] + q[0], g.origin[1] + q[1], g.origin[2] + q[2]});
      sample.radii.push_back(a.radii[b] * scale[k]);
      sample.ball_grain.push_back(static_cast<uint32_t>(k));
    }
    for (size_t p = 0; p < a.bonds.size(); ++p) {
      sample.bonds.push_back({g.ball_begin + a.bonds[p][0], g.ball_begin + a.bonds[p][1]});
      sample.bond_radii.push_back(a.bond_radii[p] * scale[k]);
    }
    g.ball_end = static_cast<uint32_t>(sample.radii.size());
    g.bond_end = static_cast<uint32_t>(sample.bonds.size());
    g.surface_volume = GrainVolume(a) * scale[k] * scale[k] * scale[k];
    g.ball_volume = BallsVolume(
        std::span<const double>(sample.radii).subspan(g.ball_begin, g.ball_end - g.ball_begin));
    g.equivalent_diameter = diam[k] * scale[k];
    sample.grains.push_back(g);
  }
  if (sample.radii.size() > UINT32_MAX) Bad("sample has more than 2^32 balls");
  return sample;
}

}  // namespace ct2dem::oedometer
