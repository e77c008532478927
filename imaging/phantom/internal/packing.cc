#include "imaging/phantom/internal/packing.h"

#include <fmt/format.h>

#include <algorithm>
#include <cmath>
#include <numbers>

#include "core/error.h"
#include "core/log.h"

namespace ct2dem::phantom::internal {
namespace {

constexpr double kNone = -1e300;

// Centres in a uniform grid of cells (counting sort, so the order is deterministic).
class CellGrid {
 public:
  CellGrid(const std::vector<Grain>& grains, const Vec3& lo, const Vec3& hi, double cell) {
    cell_ = cell;
    lo_ = lo;
    for (int k = 0; k < 3; ++k) {
      dims_[k] = std::max(1, static_cast<int>(std::ceil((hi[k] - lo[k]) / cell)));
    }
    const size_t n_cells = static_cast<size_t>(dims_[0]) * dims_[1] * dims_[2];
    start_.assign(n_cells + 1, 0);
    std::vector<size_t> cell_of(grains.size());
    for (size_t i = 0; i < grains.size(); ++i) {
      cell_of[i] = CellIndex(grains[i].centre);
      ++start_[cell_of[i] + 1];
    }
    for (size_t c = 0; c < n_cells; ++c) start_[c + 1] += start_[c];
    members_.resize(grains.size());
    std::vector<size_t> fill(start_.begin(), start_.end() - 1);
    for (size_t i = 0; i < grains.size(); ++i) members_[fill[cell_of[i]]++] = i;
  }

  // Calls fn(j) for every grain in the 27 cells around point p.
  template <typename Fn>
  void ForNear(const Vec3& p, Fn&& fn) const {
    int c[3];
    for (int k = 0; k < 3; ++k) c[k] = Coord(p, k);
    for (int z = std::max(0, c[2] - 1); z <= std::min(dims_[2] - 1, c[2] + 1); ++z) {
      for (int y = std::max(0, c[1] - 1); y <= std::min(dims_[1] - 1, c[1] + 1); ++y) {
        for (int x = std::max(0, c[0] - 1); x <= std::min(dims_[0] - 1, c[0] + 1); ++x) {
          const size_t cell = (static_cast<size_t>(z) * dims_[1] + y) * dims_[0] + x;
          for (size_t m = start_[cell]; m < start_[cell + 1]; ++m) fn(members_[m]);
        }
      }
    }
  }

 private:
  int Coord(const Vec3& p, int k) const {
    return std::clamp(static_cast<int>(std::floor((p[k] - lo_[k]) / cell_)), 0, dims_[k] - 1);
  }
  size_t CellIndex(const Vec3& p) const {
    return (static_cast<size_t>(Coord(p, 2)) * dims_[1] + Coord(p, 1)) * dims_[0] + Coord(p, 0);
  }

  double cell_ = 1;
  Vec3 lo_{};
  int dims_[3] = {1, 1, 1};
  std::vector<size_t> start_, members_;
};

// Radial penetration of the sample points of a into b (table of b): max of r_b(dir) − |p − c_b|
// over the points of `a` within b's bounding sphere grown by `reach`.
double TablePenetration(const Grain& a, const std::vector<Vec3>& samples, const Grain& b,
                        double reach, Vec3* normal = nullptr) {
  const double r_reach = b.scale * b.table.max_radius() + reach;
  const double r2 = r_reach * r_reach;
  double best = kNone;
  Vec3 best_d{0, 0, 0};
  for (const Vec3& q : samples) {
    const double dx = a.centre[0] + a.scale * q[0] - b.centre[0];
    const double dy = a.centre[1] + a.scale * q[1] - b.centre[1];
    const double dz = a.centre[2] + a.scale * q[2] - b.centre[2];
    const double dd = dx * dx + dy * dy + dz * dz;
    if (dd >= r2) continue;
    const double rr = std::sqrt(dd);
    if (rr < 1e-9) return b.scale * b.table.max_radius();
    const double pen = b.scale * b.table.Lookup(dx, dy, dz) - rr;
    if (pen > best) {
      best = pen;
      best_d = {dx / rr, dy / rr, dz / rr};
    }
  }
  if (normal) *normal = best_d;
  return best;
}

// Violations (> 0 outside) of the container constraints by the sample points, and the inward
// normal of each constraint. Up to 6 constraints.
struct WallState {
  int count = 0;
  double violation[6];
  Vec3 inward[6];
};

WallState WallViolations(const Grain& g, const std::vector<Vec3>& samples, const Container& c) {
  WallState w;
  if (c.cylinder) {
    double vr = kNone, vlo = kNone, vhi = kNone;
    Vec3 worst{1, 0, 0};
    for (const Vec3& q : samples) {
      const double px = g.centre[0] + g.scale * q[0] - c.cx;
      const double py = g.centre[1] + g.scale * q[1] - c.cy;
      const double pz = g.centre[2] + g.scale * q[2];
      const double rho = std::sqrt(px * px + py * py);
      if (rho - c.radius > vr) {
        vr = rho - c.radius;
        worst = {px, py, 0};
      }
      vlo = std::max(vlo, c.lo[2] - pz);
      vhi = std::max(vhi, pz - c.hi[2]);
    }
    // Push towards the axis along the centre's radial line (the worst point's when on axis).
    Vec3 radial{g.centre[0] - c.cx, g.centre[1] - c.cy, 0};
    double len = std::hypot(radial[0], radial[1]);
    if (len < 1e-9) {
      radial = worst;
      len = std::max(std::hypot(radial[0], radial[1]), 1e-12);
    }
    w.violation[0] = vr;
    w.inward[0] = {-radial[0] / len, -radial[1] / len, 0};
    w.violation[1] = vlo;
    w.inward[1] = {0, 0, 1};
    w.violation[2] = vhi;
    w.inward[2] = {0, 0, -1};
    w.count = 3;
    return w;
  }
  for (int k = 0; k < 3; ++k) {
    double vlo = kNone, vhi = kNone;
    for (const Vec3& q : samples) {
      const double p = g.centre[static_cast<size_t>(k)] + g.scale * q[static_cast<size_t>(k)];
      vlo = std::max(vlo, c.lo[static_cast<size_t>(k)] - p);
      vhi = std::max(vhi, p - c.hi[static_cast<size_t>(k)]);
    }
    Vec3 n{0, 0, 0};
    n[static_cast<size_t>(k)] = 1;
    w.violation[w.count] = vlo;
    w.inward[w.count++] = n;
    n[static_cast<size_t>(k)] = -1;
    w.violation[w.count] = vhi;
    w.inward[w.count++] = n;
  }
  return w;
}

// Bounding box of the container, grown by `pad`.
void ContainerBounds(const Container& c, double pad, Vec3& lo, Vec3& hi) {
  lo = c.lo;
  hi = c.hi;
  if (c.cylinder) {
    lo = {c.cx - c.radius, c.cy - c.radius, c.lo[2]};
    hi = {c.cx + c.radius, c.cy + c.radius, c.hi[2]};
  }
  for (size_t k = 0; k < 3; ++k) {
    lo[k] -= pad;
    hi[k] += pad;
  }
}

double MaxReach(const std::vector<Grain>& grains) {
  double r = 0;
  for (const Grain& g : grains) r = std::max(r, g.scale * g.table.max_radius());
  return r;
}

// One Jacobi sweep: every grain moves by the sum of its pushes (computed from the old
// positions, so the result does not depend on the thread schedule). Returns true when no pair
// is closer than push_gap / 2 and no grain is closer than that to a wall.
bool RelaxSweep(std::vector<Grain>& grains, const Container& c, const PackingOptions& o,
                double* worst_out = nullptr) {
  const double g0 = o.push_gap;
  const double reach = MaxReach(grains);
  Vec3 lo, hi;
  ContainerBounds(c, reach, lo, hi);
  const CellGrid grid(grains, lo, hi, 2.0 * reach + g0);
  const int n = static_cast<int>(grains.size());
  std::vector<Vec3> moved(grains.size());
  std::vector<char> bad(grains.size(), 0);
  std::vector<double> worst(grains.size(), kNone);
#pragma omp parallel for schedule(dynamic, 4)
  for (int i = 0; i < n; ++i) {
    const Grain& a = grains[static_cast<size_t>(i)];
    Vec3 disp{0, 0, 0};
    bool overlap = false;
    grid.ForNear(a.centre, [&](size_t j) {
      if (j == static_cast<size_t>(i)) return;
      const Grain& b = grains[j];
      const double dx = a.centre[0] - b.centre[0], dy = a.centre[1] - b.centre[1],
                   dz = a.centre[2] - b.centre[2];
      const double dist = std::sqrt(dx * dx + dy * dy + dz * dz);
      if (dist >= a.scale * a.table.max_radius() + b.scale * b.table.max_radius() + g0) return;
      // Push along the mean of the centre line and the radial direction (of the grain entered)
      // at the deepest sample: for elongated grains side by side the latter is much closer to
      // the contact normal.
      Vec3 n_ab, n_ba;
      const double pen_ab = TablePenetration(a, a.coarse, b, g0, &n_ab);
      const double pen_ba = TablePenetration(b, b.coarse, a, g0, &n_ba);
      const double pen = std::max(pen_ab, pen_ba);
      if (pen <= -g0) return;
      Vec3 contact = n_ab;
      if (pen_ba > pen_ab) contact = {-n_ba[0], -n_ba[1], -n_ba[2]};
      worst[static_cast<size_t>(i)] = std::max(worst[static_cast<size_t>(i)], pen);
      if (pen > -0.5 * g0) overlap = true;
      Vec3 nrm{1, 0, 0};
      if (dist > 1e-9) {
        nrm = {dx / dist, dy / dist, dz / dist};
      } else if (static_cast<size_t>(i) < j) {
        nrm = {-1, 0, 0};
      }
      if (o.contact_normal_weight > 0) {
        const double w = o.contact_normal_weight;
        Vec3 m{(1 - w) * nrm[0] + w * contact[0], (1 - w) * nrm[1] + w * contact[1],
               (1 - w) * nrm[2] + w * contact[2]};
        const double len = std::sqrt(m[0] * m[0] + m[1] * m[1] + m[2] * m[2]);
        if (len > 1e-6) nrm = {m[0] / len, m[1] / len, m[2] / len};
      }
      const double push = o.push_factor * (pen + g0);
      for (int k = 0; k < 3; ++k)
        disp[static_cast<size_t>(k)] += push * nrm[static_cast<size_t>(k)];
    });
    const WallState w = WallViolations(a, a.coarse, c);
    for (int k = 0; k < w.count; ++k) {
      if (w.violation[k] <= -g0) continue;
      worst[static_cast<size_t>(i)] = std::max(worst[static_cast<size_t>(i)], w.violation[k]);
      if (w.violation[k] > -0.5 * g0) overlap = true;
      for (int d = 0; d < 3; ++d) {
        disp[static_cast<size_t>(d)] += (w.violation[k] + g0) * w.inward[k][static_cast<size_t>(d)];
      }
    }
    for (int d = 0; d < 3; ++d) {
      moved[static_cast<size_t>(i)][static_cast<size_t>(d)] =
          a.centre[static_cast<size_t>(d)] + disp[static_cast<size_t>(d)];
    }
    bad[static_cast<size_t>(i)] = overlap ? 1 : 0;
  }
  bool any = false;
  for (size_t i = 0; i < grains.size(); ++i) {
    grains[i].centre = moved[i];
    any = any || bad[i];
  }
  if (worst_out) {
    // Mean over the grains that overlap something: a robust measure of how far the packing is
    // from overlap-free (the single worst contact fluctuates from sweep to sweep).
    double sum = 0;
    int count = 0;
    for (double w : worst) {
      if (w > 0) {
        sum += w;
        ++count;
      }
    }
    *worst_out = count ? sum / count : 0.0;
  }
  return !any;
}

bool Relax(std::vector<Grain>& grains, const Container& c, const PackingOptions& o, int max_sweeps,
           int& sweeps) {
  for (int it = 0; it < max_sweeps; ++it) {
    ++sweeps;
    if (RelaxSweep(grains, c, o)) return true;
  }
  return false;
}

void SetScale(std::vector<Grain>& grains, double scale) {
  for (Grain& g : grains) g.scale = scale;
}

void CheckCancel(Progress* progress, double fraction) {
  if (progress && !progress->Update(fraction)) throw Cancelled("phantom: cancelled");
}

}  // namespace

double Container::Volume() const {
  if (cylinder) return std::numbers::pi * radius * radius * (hi[2] - lo[2]);
  return (hi[0] - lo[0]) * (hi[1] - lo[1]) * (hi[2] - lo[2]);
}

double ExactPenetration(const Grain& a, const Grain& b, const ShEvaluator& eval, double margin) {
  const double tol = b.scale * b.table.tolerance();
  const double r_reach = b.scale * b.table.max_radius() + margin;
  const double r2 = r_reach * r_reach;
  double best = kNone;
  for (const Vec3& q : a.fine) {
    const double dx = a.centre[0] + a.scale * q[0] - b.centre[0];
    const double dy = a.centre[1] + a.scale * q[1] - b.centre[1];
    const double dz = a.centre[2] + a.scale * q[2] - b.centre[2];
    const double dd = dx * dx + dy * dy + dz * dz;
    if (dd >= r2) continue;
    const double rr = std::sqrt(dd);
    if (rr < 1e-9) return b.scale * b.table.max_radius();
    const double gap_table = rr - b.scale * b.table.Lookup(dx, dy, dz);
    if (gap_table > tol + margin) {
      best = std::max(best, -gap_table);
      continue;
    }
    const double pen = b.ExactRadius(eval, {dx / rr, dy / rr, dz / rr}) - rr;
    best = std::max(best, pen);
    if (best > -margin) return best;
  }
  return best;
}

PackingResult PackGrains(std::vector<Grain>& grains, const Container& c, const ShEvaluator& eval,
                         uint64_t seed, const PackingOptions& o, Progress* progress) {
  PackingResult result;
  if (grains.empty()) return result;
  double unit_volume = 0, unit_reach = 0;
  for (const Grain& g : grains) {
    unit_volume += g.volume;
    unit_reach = std::max(unit_reach, g.table.max_radius());
  }
  const double half_extent =
      c.cylinder ? std::min(c.radius, 0.5 * (c.hi[2] - c.lo[2]))
                 : 0.5 * std::min({c.hi[0] - c.lo[0], c.hi[1] - c.lo[1], c.hi[2] - c.lo[2]});
  double scale = std::cbrt(o.initial_fraction * c.Volume() / unit_volume);
  scale = std::min(scale, 0.5 * half_extent / unit_reach);
  SetScale(grains, scale);

  // Random start: centres uniform in the container shrunk by each grain's bounding radius.
  Rng rng(StreamSeed(seed, Stream::kPlacement, 0));
  for (Grain& g : grains) {
    const double m = g.scale * g.table.max_radius() + o.push_gap;
    if (c.cylinder) {
      const double r = std::max(c.radius - m, 0.0);
      double x, y;
      do {
        x = rng.Uniform(-1, 1);
        y = rng.Uniform(-1, 1);
      } while (x * x + y * y > 1);
      g.centre = {c.cx + r * x, c.cy + r * y,
                  rng.Uniform(c.lo[2] + m, std::max(c.lo[2] + m, c.hi[2] - m))};
    } else {
      for (size_t k = 0; k < 3; ++k)
        g.centre[k] = rng.Uniform(c.lo[k] + m, std::max(c.lo[k] + m, c.hi[k] - m));
    }
  }
  int sweeps = 0;
  while (!Relax(grains, c, o, 400, sweeps)) {
    // Too crowded to untangle at this size: start smaller.
    scale *= 0.9;
    SetScale(grains, scale);
    if (sweeps > o.max_iterations) break;
  }

  // Inflate (a barostat on the overlap): every sweep pushes overlapping grains apart, and the
  // common scale grows while the worst overlap is below `allowed` and shrinks a little when it
  // is far above. The growth rate halves whenever the packing stops making progress, and the
  // packing is jammed when the rate is tiny or the sweep budget is spent. Then the scale steps
  // back until a strict relaxation leaves no overlap at all.
  const double fraction0 = scale * scale * scale * unit_volume / c.Volume();
  double rate = 0.01;
  int stalled = 0;
  const double mean_unit_radius =
      std::cbrt(3.0 * unit_volume / (4.0 * std::numbers::pi * grains.size()));
  while (rate >= 2e-4 && sweeps < o.max_iterations) {
    double worst = 0;
    RelaxSweep(grains, c, o, &worst);
    ++sweeps;
    const double allowed = o.allowed_overlap * scale * mean_unit_radius;
    if (worst < allowed) {
      scale *= 1.0 + rate;
      stalled = 0;
    } else if (++stalled >= o.patience) {
      scale *= 1.0 - 0.5 * rate;
      rate *= 0.5;
      stalled = 0;
    }
    SetScale(grains, scale);
    if (sweeps % 100 == 0) {
      LogDebug("sweep {} scale {:.4f} fraction {:.3f} worst {:.3f} allowed {:.3f} rate {:.5f}",
               sweeps, scale, scale * scale * scale * unit_volume / c.Volume(), worst, allowed,
               rate);
    }
    if (sweeps % 16 == 0) {
      CheckCancel(progress,
                  0.1 + 0.5 * std::min(1.0, static_cast<double>(sweeps) / o.max_iterations));
    }
  }
  while (!Relax(grains, c, o, 60, sweeps)) {
    scale *= 0.997;
    SetScale(grains, scale);
  }
  LogDebug("packing: scale {:.4f} after {} sweeps (solid fraction {:.3f} -> {:.3f})", scale, sweeps,
           fraction0, scale * scale * scale * unit_volume / c.Volume());
  result.scale = scale;
  result.iterations = sweeps;

  LogDebug("inflation done");
  // Exact check: dense samples of the exact surfaces, the exact SH near the other surface. The
  // coarse samples miss tips between them; relaxing with the dense samples instead was tried
  // and does not converge in a few sweeps, so offenders are shrunk by 0.3 % steps.
  for (Grain& g : grains) {
    const int count =
        std::clamp(static_cast<int>(o.fine_density * g.area * scale * scale), 1000, 40000);
    g.MakeFineSamples(eval, count);
  }
  std::vector<int> shrinks(grains.size(), 0);
  for (int pass = 0; pass < 100; ++pass) {
    const double reach = MaxReach(grains);
    Vec3 lo, hi;
    ContainerBounds(c, reach, lo, hi);
    const CellGrid grid(grains, lo, hi, 2.0 * reach + o.safety_gap);
    const int n = static_cast<int>(grains.size());
    std::vector<char> offender(grains.size(), 0);
#pragma omp parallel for schedule(dynamic, 2)
    for (int i = 0; i < n; ++i) {
      const Grain& a = grains[static_cast<size_t>(i)];
      bool bad = false;
      grid.ForNear(a.centre, [&](size_t j) {
        if (bad || j == static_cast<size_t>(i)) return;
        const Grain& b = grains[j];
        // The smaller grain of an offending pair (the later one on a tie) gives way.
        const bool a_yields =
            a.volume * a.scale * a.scale * a.scale < b.volume * b.scale * b.scale * b.scale ||
            (a.volume * a.scale * a.scale * a.scale == b.volume * b.scale * b.scale * b.scale &&
             static_cast<size_t>(i) > j);
        if (!a_yields) return;
        const double dx = a.centre[0] - b.centre[0], dy = a.centre[1] - b.centre[1],
                     dz = a.centre[2] - b.centre[2];
        const double dist = std::sqrt(dx * dx + dy * dy + dz * dz);
        if (dist >=
            a.scale * a.table.max_radius() + b.scale * b.table.max_radius() + o.safety_gap) {
          return;
        }
        if (ExactPenetration(a, b, eval, o.safety_gap) > -o.safety_gap ||
            ExactPenetration(b, a, eval, o.safety_gap) > -o.safety_gap) {
          bad = true;
        }
      });
      const WallState w = WallViolations(a, a.fine, c);
      for (int k = 0; k < w.count; ++k) bad = bad || w.violation[k] > -o.safety_gap;
      offender[static_cast<size_t>(i)] = bad ? 1 : 0;
    }
    bool any = false;
    std::vector<Grain> kept;
    std::vector<int> kept_shrinks;
    for (size_t i = 0; i < grains.size(); ++i) {
      if (offender[i]) {
        any = true;
        if (shrinks[i] == 0) ++result.shrunk;
        grains[i].scale *= 0.997;
        if (++shrinks[i] > 100) {
          ++result.rejected;
          --result.shrunk;
          continue;
        }
      }
      kept.push_back(std::move(grains[i]));
      kept_shrinks.push_back(shrinks[i]);
    }
    grains = std::move(kept);
    shrinks = std::move(kept_shrinks);
    if (!any) break;
    if (pass == 99) throw NumericalError("phantom: exact non-overlap check did not converge");
  }
  CheckCancel(progress, 0.65);
  LogDebug("exact check done");

  // Neighbours within contact_gap. The radial gap |p − c_b| − r_b bounds the Euclidean gap from
  // above, so this count never overstates contacts.
  const double reach = MaxReach(grains);
  Vec3 lo, hi;
  ContainerBounds(c, reach, lo, hi);
  const CellGrid grid(grains, lo, hi, 2.0 * reach + o.contact_gap);
  const int n = static_cast<int>(grains.size());
  result.neighbours.assign(grains.size(), 0);
  std::vector<double> min_gap(grains.size(), 1e300);
#pragma omp parallel for schedule(dynamic, 2)
  for (int i = 0; i < n; ++i) {
    const Grain& a = grains[static_cast<size_t>(i)];
    grid.ForNear(a.centre, [&](size_t j) {
      if (j == static_cast<size_t>(i)) return;
      const Grain& b = grains[j];
      const double pen = std::max(TablePenetration(a, a.fine, b, o.contact_gap),
                                  TablePenetration(b, b.fine, a, o.contact_gap));
      if (pen == kNone) return;
      min_gap[static_cast<size_t>(i)] = std::min(min_gap[static_cast<size_t>(i)], -pen);
      if (-pen <= o.contact_gap) ++result.neighbours[static_cast<size_t>(i)];
    });
  }
  result.min_gap = *std::min_element(min_gap.begin(), min_gap.end());
  return result;
}

}  // namespace ct2dem::phantom::internal
