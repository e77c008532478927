#include "dem/crush.h"

#include <fmt/format.h>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <limits>
#include <map>
#include <numeric>

#include "core/error.h"
#include "core/log.h"
#include "core/progress.h"
#include "core/vtk_io.h"

namespace ct2dem::dem {
namespace {

// Grain frame → loading frame: the loaded grain axis becomes world z.
Vec3 Orient(const std::array<double, 3>& p, const std::string& axis) {
  if (axis == "a" || axis == "x") return {p[1], p[2], p[0]};
  if (axis == "b" || axis == "y") return {p[2], p[0], p[1]};
  return {p[0], p[1], p[2]};
}

uint32_t Find(std::vector<uint32_t>& parent, uint32_t a) {
  while (parent[a] != a) {
    parent[a] = parent[parent[a]];
    a = parent[a];
  }
  return a;
}

BallSnapshot Snap(const Engine& e, const FragmentTable& fragments) {
  BallSnapshot s;
  s.step = e.step();
  s.time = e.time();
  const size_t n = e.num_balls();
  s.position.resize(n);
  s.velocity.resize(n);
  for (size_t i = 0; i < n; ++i) {
    const Vec3& x = e.positions()[i];
    const Vec3& v = e.velocities()[i];
    s.position[i] = {x.x, x.y, x.z};
    s.velocity[i] = {v.x, v.y, v.z};
  }
  s.radius = e.radii();
  s.fragment = fragments.ball_fragment;
  s.bond_pairs.resize(e.num_bonds());
  s.bond_state.resize(e.num_bonds());
  for (size_t b = 0; b < e.num_bonds(); ++b) {
    s.bond_pairs[b] = e.bond_balls(b);
    s.bond_state[b] = static_cast<uint8_t>(e.bond_status(b));
  }
  return s;
}

void WriteVtu(const std::string& path, const BallSnapshot& s) {
  std::vector<vtkio::Field> ball_fields(2);
  ball_fields[0].name = "fragment";
  ball_fields[0].values.assign(s.fragment.begin(), s.fragment.end());
  ball_fields[1].name = "velocity";
  ball_fields[1].components = 3;
  for (const auto& v : s.velocity)
    ball_fields[1].values.insert(ball_fields[1].values.end(), v.begin(), v.end());
  std::vector<vtkio::Field> line_fields(1);
  line_fields[0].name = "bond_state";
  line_fields[0].values.assign(s.bond_state.begin(), s.bond_state.end());
  vtkio::WriteBalls(path, s.position, s.radius, ball_fields, s.bond_pairs, line_fields);
}

}  // namespace

FragmentTable FindFragments(const Engine& engine) {
  const size_t n = engine.num_balls();
  std::vector<uint32_t> parent(n);
  std::iota(parent.begin(), parent.end(), 0u);
  for (size_t b = 0; b < engine.num_bonds(); ++b) {
    if (engine.bond_status(b) != BondStatus::kIntact) continue;
    const auto [i, j] = engine.bond_balls(b);
    uint32_t a = Find(parent, i), c = Find(parent, j);
    if (a == c) continue;
    if (a > c) std::swap(a, c);
    parent[c] = a;  // the root is the smallest ball, so numbering follows the smallest ball
  }
  FragmentTable t;
  t.ball_fragment.assign(n, 0);
  std::vector<int64_t> index(n, -1);
  for (size_t i = 0; i < n; ++i) {
    const uint32_t root = Find(parent, static_cast<uint32_t>(i));
    if (index[root] < 0) {
      index[root] = static_cast<int64_t>(t.balls.size());
      t.balls.push_back(0);
      t.volume.push_back(0);
    }
    const auto f = static_cast<size_t>(index[root]);
    t.ball_fragment[i] = static_cast<uint32_t>(f);
    ++t.balls[f];
    const double r = engine.radii()[i];
    t.volume[f] += 4.0 / 3.0 * M_PI * r * r * r;
  }
  t.equivalent_diameter.resize(t.volume.size());
  for (size_t f = 0; f < t.volume.size(); ++f) {
    t.equivalent_diameter[f] = std::cbrt(6 * t.volume[f] / M_PI);
  }
  return t;
}

std::string ClassifyPattern(const FragmentTable& fragments, int64_t broken_bonds) {
  if (broken_bonds == 0 || fragments.volume.size() <= 1) return "intact";
  std::vector<double> v = fragments.volume;
  std::sort(v.begin(), v.end(), std::greater<>());
  const double total = std::accumulate(v.begin(), v.end(), 0.0);
  const double v1 = v[0] / total;
  const double v3 = (v[0] + (v.size() > 1 ? v[1] : 0) + (v.size() > 2 ? v[2] : 0)) / total;
  if (v1 >= 0.8) return "chipping";
  if (v3 >= 0.8) return "splitting";
  return "fragmentation";
}

Json CrushResult::Summary() const {
  Json j = Json::MakeObject();
  j["grain"] = grain_id;
  j["control_of"] = control_of;
  j["balls"] = static_cast<uint64_t>(balls);
  j["bonds"] = static_cast<uint64_t>(bonds);
  j["equivalent_diameter"] = equivalent_diameter;
  j["initial_gap"] = initial_gap;
  j["crushed"] = crushed;
  j["peak_force"] = peak_force;
  j["crushing_force"] = crushing_force;
  j["crushing_strength"] = crushing_strength;
  j["failure_strain"] = failure_strain;
  j["inertial_number"] = inertial_number;
  j["steps"] = steps;
  j["first_break_step"] = first_break_step;
  j["broken_tension"] = broken_tension;
  j["broken_shear"] = broken_shear;
  j["time_step"] = time_step;
  j["critical_time_step"] = critical_time_step;
  j["fragments"] = static_cast<uint64_t>(fragments.volume.size());
  j["largest_fragment_ratio"] = largest_fragment_ratio;
  j["pattern"] = pattern;
  j["numerical_failure"] = numerical_failure;
  if (numerical_failure) j["failure_message"] = failure_message;
  return j;
}

CrushResult RunCrush(const Agglomerate& agg, const CrushScene& scene, uint64_t seed,
                     const std::string& vtk_prefix) {
  if (agg.radii.empty()) {
    throw InvalidArgument(fmt::format("dem: grain {}: agglomerate has no balls", agg.id));
  }
  CrushResult res;
  res.grain_id = agg.id;
  res.control_of = agg.control_of;
  res.label = agg.control_of != 0 ? fmt::format("{}_control", agg.id) : fmt::format("{}", agg.id);
  res.balls = agg.radii.size();
  res.bonds = agg.bonds.size();
  res.equivalent_diameter = agg.equivalent_diameter;

  EngineOptions eo = scene.engine;
  eo.track_energy = true;
  Engine e(scene.contact, scene.bond, eo);
  double lo = std::numeric_limits<double>::infinity(), hi = -lo, rsum = 0;
  for (size_t i = 0; i < agg.radii.size(); ++i) {
    const Vec3 x = Orient(agg.positions[i], scene.axis);
    e.AddBall(x, agg.radii[i], scene.density);
    lo = std::min(lo, x.z - agg.radii[i]);
    hi = std::max(hi, x.z + agg.radii[i]);
    rsum += agg.radii[i];
  }
  for (size_t b = 0; b < agg.bonds.size(); ++b) {
    e.AddBond(agg.bonds[b][0], agg.bonds[b][1], agg.bond_radii[b]);
  }
  const double r_mean = rsum / static_cast<double>(agg.radii.size());
  const double clearance = scene.clearance * r_mean;
  const double d0 = hi - lo + 2 * clearance;
  res.initial_gap = d0;
  const double v = 0.5 * scene.platen_speed;
  PlaneWall bottom;
  bottom.point = {0, 0, lo - clearance};
  bottom.velocity = {0, 0, v};
  bottom.friction = scene.platen_friction;
  PlaneWall top;
  top.point = {0, 0, hi + clearance};
  top.normal = {0, 0, -1};
  top.velocity = {0, 0, -v};
  top.friction = scene.platen_friction;
  const size_t kb = e.AddPlane(bottom), kt = e.AddPlane(top);
  e.Initialize(seed);
  res.time_step = e.time_step();
  res.critical_time_step = e.critical_time_step();

  SeriesTable& s = res.series;
  for (const auto& [name, unit] :
       std::vector<std::pair<const char*, const char*>>{{"time", "s"},
                                                        {"gap", "m"},
                                                        {"displacement", "m"},
                                                        {"strain", "1"},
                                                        {"force_top", "N"},
                                                        {"force_bottom", "N"},
                                                        {"force", "N"},
                                                        {"stress", "Pa"},
                                                        {"intact_bonds", "1"},
                                                        {"broken_tension", "1"},
                                                        {"broken_shear", "1"},
                                                        {"contacts", "1"},
                                                        {"kinetic_energy", "J"},
                                                        {"contact_strain_energy", "J"},
                                                        {"bond_strain_energy", "J"},
                                                        {"boundary_work", "J"},
                                                        {"friction_dissipation", "J"},
                                                        {"viscous_dissipation", "J"},
                                                        {"local_damping_dissipation", "J"},
                                                        {"bond_energy_released", "J"}}) {
    s.AddColumn(name, unit);
  }
  auto sample = [&] {
    const double gap = e.plane(kt).point.z - e.plane(kb).point.z;
    const double f_top = e.plane_force(kt).z, f_bottom = -e.plane_force(kb).z;
    const double f = 0.5 * (f_top + f_bottom);
    const Energy en = e.ComputeEnergy();
    const double broken = static_cast<double>(e.broken_tension() + e.broken_shear());
    s.AddRow({e.time(),
              gap,
              d0 - gap,
              (d0 - gap) / d0,
              f_top,
              f_bottom,
              f,
              f / (d0 * d0),
              static_cast<double>(e.num_bonds()) - broken,
              static_cast<double>(e.broken_tension()),
              static_cast<double>(e.broken_shear()),
              static_cast<double>(e.CountContacts()),
              en.kinetic,
              en.contact_strain,
              en.bond_strain,
              en.boundary_work,
              en.friction,
              en.viscous,
              en.local_damping,
              en.bond_released});
    return f;
  };
  auto snapshot = [&] {
    const FragmentTable ft = FindFragments(e);
    res.snapshots.push_back(Snap(e, ft));
  };
  sample();
  snapshot();

  double peak = 0, peak_strain = 0, fail_strain = -1;
  int64_t last_snapshot = 0;
  for (;;) {
    try {
      e.Run(scene.series_interval);
    } catch (const NumericalError& err) {
      res.numerical_failure = true;
      res.failure_message = err.what();
      std::string_view msg = err.what();
      if (msg.starts_with("dem: ")) msg.remove_prefix(5);
      LogError("grain {}: {}", res.label, msg);
      // The engine went back to its last good state; rows and snapshots sampled after it hold
      // the diverging run (finite but meaningless forces, e.g. 1e107 N): drop them, and take
      // the peak and the crushing detection from what is left.
      const double t_good = e.time();
      size_t keep = 0;
      while (keep < s.rows() && s.columns[0][keep] <= t_good) ++keep;
      for (auto& c : s.columns) c.resize(keep);
      while (!res.snapshots.empty() && res.snapshots.back().time > t_good) res.snapshots.pop_back();
      peak = 0;
      peak_strain = 0;
      res.crushed = false;
      res.crushing_force = 0;
      res.failure_strain = 0;
      for (size_t k = 0; k < keep; ++k) {
        const double fk = s.columns[6][k], strain_k = s.columns[3][k];
        if (fk > peak) {
          peak = fk;
          peak_strain = strain_k;
        }
        const bool broken_k = s.columns[9][k] + s.columns[10][k] > 0;
        if (!res.crushed && broken_k && peak > 0 && fk < (1 - scene.drop_fraction) * peak) {
          res.crushed = true;
          res.crushing_force = peak;
          res.failure_strain = peak_strain;
        }
      }
      break;
    }
    const double f = sample();
    const double strain = s.columns[3].back();
    if (f > peak) {
      peak = f;
      peak_strain = strain;
    }
    const bool any_broken = e.broken_tension() + e.broken_shear() > 0;
    if (!res.crushed && any_broken && peak > 0 && f < (1 - scene.drop_fraction) * peak) {
      res.crushed = true;
      res.crushing_force = peak;
      res.failure_strain = peak_strain;
      fail_strain = strain;
    }
    if (scene.snapshot_interval > 0 && e.step() - last_snapshot >= scene.snapshot_interval) {
      snapshot();
      last_snapshot = e.step();
    }
    if (res.crushed && strain >= fail_strain + scene.post_failure_strain) break;
    if (strain >= scene.max_strain) break;
    if (scene.max_steps > 0 && e.step() >= scene.max_steps) break;
    if (CancelRequested()) throw Cancelled("dem: crush cancelled");
  }
  res.steps = e.step();
  res.peak_force = peak;
  res.crushing_strength = res.crushing_force / (d0 * d0);
  res.first_break_step = e.first_break_step();
  res.broken_tension = e.broken_tension();
  res.broken_shear = e.broken_shear();
  res.fragments = FindFragments(e);
  const double total =
      std::accumulate(res.fragments.volume.begin(), res.fragments.volume.end(), 0.0);
  res.largest_fragment_ratio =
      *std::max_element(res.fragments.volume.begin(), res.fragments.volume.end()) / total;
  res.pattern = ClassifyPattern(res.fragments, res.broken_tension + res.broken_shear);
  if (res.snapshots.empty() || res.snapshots.back().step != e.step()) snapshot();

  double d_ball = 2 * r_mean;
  const double sigma = res.crushed ? res.crushing_strength : std::max(peak / (d0 * d0), 1e-300);
  res.inertial_number = scene.platen_speed / d0 * d_ball * std::sqrt(scene.density / sigma);
  if (res.inertial_number > scene.max_inertial_number) {
    LogWarning(
        "grain {}: inertial number {:.3g} above crush.max_inertial_number {:.3g}: "
        "the test is not quasi-static; lower crush.platen_speed",
        res.label, res.inertial_number, scene.max_inertial_number);
  }
  if (!vtk_prefix.empty()) {
    std::vector<std::pair<double, std::string>> entries;
    for (const BallSnapshot& snap : res.snapshots) {
      const std::string file = fmt::format("{}_{}.vtu", vtk_prefix, snap.step);
      WriteVtu(file, snap);
      entries.emplace_back(snap.time, std::filesystem::path(file).filename().string());
    }
    vtkio::WritePvd(vtk_prefix + ".pvd", entries);
  }
  return res;
}

Json FitWeibull(const std::vector<double>& strengths) {
  std::vector<double> s;
  for (double v : strengths) {
    if (v > 0 && std::isfinite(v)) s.push_back(v);
  }
  if (s.size() < 3) return Json::MakeObject();
  std::sort(s.begin(), s.end());
  const double n = static_cast<double>(s.size());
  std::vector<double> x(s.size()), y(s.size());
  for (size_t i = 0; i < s.size(); ++i) {
    const double pf = (static_cast<double>(i + 1) - 0.3) / (n + 0.4);
    x[i] = std::log(s[i]);
    y[i] = std::log(-std::log(1 - pf));
  }
  const double mx = std::accumulate(x.begin(), x.end(), 0.0) / n;
  const double my = std::accumulate(y.begin(), y.end(), 0.0) / n;
  double sxy = 0, sxx = 0, syy = 0;
  for (size_t i = 0; i < x.size(); ++i) {
    sxy += (x[i] - mx) * (y[i] - my);
    sxx += (x[i] - mx) * (x[i] - mx);
    syy += (y[i] - my) * (y[i] - my);
  }
  Json j = Json::MakeObject();
  j["n"] = static_cast<uint64_t>(s.size());
  if (sxx <= 0) return j;
  const double m = sxy / sxx;
  const double c = my - m * mx;
  j["m"] = m;
  j["sigma0"] = std::exp(-c / m);
  j["r2"] = syy > 0 ? sxy * sxy / (sxx * syy) : 1.0;
  return j;
}

Json SummarizeBatch(const std::vector<CrushResult>& results) {
  Json j = Json::MakeObject();
  auto group = [&](bool control) {
    Json g = Json::MakeObject();
    std::vector<double> strength, diameter, lfr;
    std::map<std::string, int64_t> patterns;
    int64_t count = 0;
    for (const CrushResult& r : results) {
      if ((r.control_of != 0) != control) continue;
      ++count;
      ++patterns[r.pattern];
      if (!r.crushed) continue;
      strength.push_back(r.crushing_strength);
      diameter.push_back(r.equivalent_diameter > 0 ? r.equivalent_diameter : r.initial_gap);
      lfr.push_back(r.largest_fragment_ratio);
    }
    g["count"] = count;
    g["crushed"] = static_cast<uint64_t>(strength.size());
    if (!strength.empty()) {
      const double n = static_cast<double>(strength.size());
      g["mean_strength"] = std::accumulate(strength.begin(), strength.end(), 0.0) / n;
      g["mean_largest_fragment_ratio"] = std::accumulate(lfr.begin(), lfr.end(), 0.0) / n;
    }
    Json pj = Json::MakeObject();
    for (const auto& [k, v] : patterns) pj[k] = v;
    g["patterns"] = pj;
    Json w = FitWeibull(strength);
    g["weibull"] = w;
    // Size effect: ln σ_f against ln d.
    if (diameter.size() >= 3) {
      const auto [dmin, dmax] = std::minmax_element(diameter.begin(), diameter.end());
      if (*dmax > 1.05 * *dmin) {
        const double n = static_cast<double>(diameter.size());
        double mx = 0, my = 0;
        for (size_t i = 0; i < diameter.size(); ++i) {
          mx += std::log(diameter[i]) / n;
          my += std::log(strength[i]) / n;
        }
        double sxy = 0, sxx = 0;
        for (size_t i = 0; i < diameter.size(); ++i) {
          sxy += (std::log(diameter[i]) - mx) * (std::log(strength[i]) - my);
          sxx += (std::log(diameter[i]) - mx) * (std::log(diameter[i]) - mx);
        }
        g["size_effect_exponent"] = sxy / sxx;
        if (const Json* m = w.Find("m")) g["size_effect_weibull"] = -3.0 / m->as_double();
      }
    }
    return g;
  };
  j["real"] = group(false);
  bool any_control = false;
  for (const CrushResult& r : results) any_control |= r.control_of != 0;
  if (any_control) {
    j["control"] = group(true);
    const Json* a = j["real"].Find("mean_strength");
    const Json* b = j["control"].Find("mean_strength");
    if (a && b && b->as_double() > 0)
      j["strength_ratio_real_to_control"] = a->as_double() / b->as_double();
  }
  return j;
}

}  // namespace ct2dem::dem
