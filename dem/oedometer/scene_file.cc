// The oedometer scene file (TOML): strict reading (unknown keys and wrong types are errors),
// validation and the options as JSON for provenance.

#include <fmt/format.h>
#include <toml++/toml.h>

#include <fstream>
#include <limits>
#include <set>
#include <sstream>

#include "core/error.h"
#include "dem/oedometer/scene.h"

namespace ct2dem::oedometer {
namespace {

[[noreturn]] void Bad(const std::string& message) {
  throw InvalidArgument("oedometer: " + message);
}

// Reads the keys of one table, remembering which were used, so that Done() can refuse the rest.
class TableReader {
 public:
  TableReader(const toml::table* t, std::string prefix, std::string origin)
      : t_(t), prefix_(std::move(prefix)), origin_(std::move(origin)) {}

  void Double(const char* key, double& out) {
    if (const toml::node* n = Get(key)) {
      if (auto v = n->value<double>(); v && (n->is_floating_point() || n->is_integer())) {
        out = *v;
      } else {
        Wrong(key, "a number");
      }
    }
  }
  void Int(const char* key, int64_t& out) {
    if (const toml::node* n = Get(key)) {
      if (!n->is_integer()) Wrong(key, "an integer");
      out = *n->value<int64_t>();
    }
  }
  void Int(const char* key, int& out) {
    int64_t v = out;
    Int(key, v);
    // No silent truncation (4294967297 must not read as 1; found by fuzz_oedometer_scene).
    if (v < std::numeric_limits<int>::min() || v > std::numeric_limits<int>::max()) {
      Wrong(key, "an integer that fits in 32 bits");
    }
    out = static_cast<int>(v);
  }
  void Bool(const char* key, bool& out) {
    if (const toml::node* n = Get(key)) {
      if (!n->is_boolean()) Wrong(key, "true or false");
      out = *n->value<bool>();
    }
  }
  bool String(const char* key, std::string& out) {
    if (const toml::node* n = Get(key)) {
      if (!n->is_string()) Wrong(key, "a string");
      out = *n->value<std::string>();
      return true;
    }
    return false;
  }
  void Doubles(const char* key, std::vector<double>& out) {
    if (const toml::node* n = Get(key)) {
      if (!n->is_array()) Wrong(key, "an array of numbers");
      out.clear();
      for (const toml::node& e : *n->as_array()) {
        if (!(e.is_floating_point() || e.is_integer())) Wrong(key, "an array of numbers");
        out.push_back(*e.value<double>());
      }
    }
  }
  void Ids(const char* key, std::vector<uint32_t>& out) {
    if (const toml::node* n = Get(key)) {
      if (!n->is_array()) Wrong(key, "an array of grain ids");
      out.clear();
      for (const toml::node& e : *n->as_array()) {
        if (!e.is_integer() || *e.value<int64_t>() < 0 ||
            *e.value<int64_t>() > std::numeric_limits<uint32_t>::max()) {
          Wrong(key, "an array of grain ids (0 to 4294967295)");
        }
        out.push_back(static_cast<uint32_t>(*e.value<int64_t>()));
      }
    }
  }
  // A strength table as in the crush scene: distribution = "constant" | "normal" | "weibull",
  // mean (Pa; Weibull: scale), sd (Pa, normal), modulus (Weibull m).
  void Strength(const char* key, dem::Strength& out) {
    if (const toml::node* n = Get(key)) {
      if (!n->is_table()) Wrong(key, "a table {distribution, mean, sd, modulus}");
      TableReader r(n->as_table(), prefix_ + key + ".", origin_);
      std::string kind = "constant";
      r.String("distribution", kind);
      if (kind == "constant") {
        out.kind = dem::Strength::Kind::kConstant;
      } else if (kind == "normal") {
        out.kind = dem::Strength::Kind::kNormal;
      } else if (kind == "weibull") {
        out.kind = dem::Strength::Kind::kWeibull;
      } else {
        Bad(fmt::format("{}: {}{}.distribution = \"{}\": expected constant, normal or weibull",
                        origin_, prefix_, key, kind));
      }
      r.Double("mean", out.mean);
      r.Double("sd", out.sd);
      r.Double("modulus", out.modulus);
      r.Done();
    }
  }
  // Refuses every key that was not read.
  void Done() const {
    if (!t_) return;
    for (auto&& [k, v] : *t_) {
      if (!used_.count(std::string(k.str()))) {
        Bad(fmt::format("{}: unknown scene key '{}{}' (line {})", origin_, prefix_, k.str(),
                        k.source().begin.line));
      }
    }
  }

 private:
  const toml::node* Get(const char* key) {
    if (!t_) return nullptr;
    used_.insert(key);
    return t_->get(key);
  }
  [[noreturn]] void Wrong(const char* key, const char* what) const {
    Bad(fmt::format("{}: scene key '{}{}' must be {}", origin_, prefix_, key, what));
  }
  const toml::table* t_;
  std::string prefix_, origin_;
  std::set<std::string> used_;
};

}  // namespace

void SceneOptions::Validate() const {
  contact.Validate("contact");
  bond.Validate("bond");
  engine.Validate();
  sample.Validate();
  auto check = [](bool ok, const char* key, double v, const char* why) {
    if (!ok) Bad(fmt::format("scene key {} = {}: {}", key, v, why));
  };
  check(density > 0, "ball.density", density, "must be > 0 (kg/m^3)");
  check(gravity >= 0, "deposition.gravity", gravity, "must be >= 0 (m/s^2)");
  check(deposition_damping < 1, "deposition.local_damping", deposition_damping,
        "must be < 1 (< 0: time.local_damping)");
  check(equilibrium_ratio > 0, "deposition.equilibrium_ratio", equilibrium_ratio, "must be > 0");
  check(seat_stress >= 0, "deposition.seat_stress", seat_stress, "must be >= 0 (Pa)");
  check(seat_stress == 0 || rigid_settling, "deposition.seat_stress", seat_stress,
        "needs deposition.rigid = true");
  check(kinetic_ratio > 0, "deposition.kinetic_ratio", kinetic_ratio, "must be > 0");
  check(max_settle_steps > 0, "deposition.max_steps", static_cast<double>(max_settle_steps),
        "must be > 0");
  check(check_every > 0, "deposition.check_every", static_cast<double>(check_every), "must be > 0");
  check(target_stress > 0, "compression.target_stress", target_stress, "must be > 0 (Pa)");
  check(strain_rate >= 0, "compression.strain_rate", strain_rate, "must be >= 0 (1/s)");
  check(inertial_number > 0, "compression.inertial_number", inertial_number, "must be > 0");
  check(unload_to >= 0 && unload_to < target_stress, "compression.unload_to", unload_to,
        "must be in [0, target_stress)");
  check(servo_tolerance > 0 && servo_tolerance < 1, "compression.servo_tolerance", servo_tolerance,
        "must be in (0, 1)");
  check(wall_friction >= 0, "compression.wall_friction", wall_friction, "must be >= 0");
  check(compression_gravity >= 0, "compression.gravity", compression_gravity,
        "must be >= 0 (m/s^2)");
  check(approach_factor >= 1, "compression.approach_factor", approach_factor, "must be >= 1");
  check(approach_fraction >= 0 && approach_fraction < 1, "compression.approach_fraction",
        approach_fraction, "must be in [0, 1)");
  check(max_strain > 0 && max_strain < 1, "compression.max_strain", max_strain,
        "must be in (0, 1)");
  check(control_strain > 0 && control_strain <= 0.05, "compression.control_strain", control_strain,
        "must be in (0, 0.05]");
  for (double s : stress_levels) {
    check(s > 0, "compression.stress_levels", s, "levels must be > 0 (Pa)");
  }
  check(output_strain > 0 && output_strain < 0.5, "output.strain_step", output_strain,
        "must be in (0, 0.5)");
  check(output_stress_step >= 0 && output_stress_step < 2, "output.stress_step", output_stress_step,
        "must be in [0, 2) (decades)");
  check(hardin_cutoff >= 0, "output.hardin_cutoff", hardin_cutoff, "must be >= 0 (m)");
  check(fractal_dimension < 3, "output.fractal_dimension", fractal_dimension, "must be < 3");
}

Json SceneOptions::ToJson() const {
  Json j = Json::MakeObject();
  j["contact"] = contact.ToJson();
  j["bond"] = bond.ToJson();
  j["engine"] = engine.ToJson();
  j["density"] = density;
  j["sample"] = sample.ToJson();
  j["sample"]["container"] = box ? "box" : "cylinder";
  Json d = Json::MakeObject();
  d["gravity"] = gravity;
  d["friction"] = deposition_friction;
  d["local_damping"] = deposition_damping;
  d["rigid"] = rigid_settling;
  d["seat_stress"] = seat_stress;
  d["equilibrium_ratio"] = equilibrium_ratio;
  d["kinetic_ratio"] = kinetic_ratio;
  d["max_steps"] = max_settle_steps;
  d["check_every"] = check_every;
  j["deposition"] = d;
  Json c = Json::MakeObject();
  c["control"] = control == Control::kStrain ? "strain" : "servo";
  c["target_stress"] = target_stress;
  c["strain_rate"] = strain_rate;
  c["inertial_number"] = inertial_number;
  c["rate_follows_stress"] = rate_follows_stress;
  c["unload_to"] = unload_to;
  c["stress_levels"] = Json(stress_levels);
  c["servo_tolerance"] = servo_tolerance;
  c["wall_friction"] = wall_friction;
  c["gravity"] = compression_gravity;
  c["approach_factor"] = approach_factor;
  c["approach_fraction"] = approach_fraction;
  c["max_strain"] = max_strain;
  c["control_strain"] = control_strain;
  j["compression"] = c;
  Json out = Json::MakeObject();
  out["strain_step"] = output_strain;
  out["stress_step"] = output_stress_step;
  out["grading_at"] = Json(grading_at);
  out["void_ratio_solid"] = solid_from_surface ? "surface" : "balls";
  out["hardin_cutoff"] = hardin_cutoff;
  out["fractal_dimension"] = fractal_dimension;
  out["plots"] = plots;
  out["vtk"] = vtk;
  j["output"] = out;
  return j;
}

SceneOptions ParseScene(std::string_view text, const std::string& origin) {
  toml::table root;
  try {
    root = toml::parse(text, origin);
  } catch (const toml::parse_error& e) {
    Bad(fmt::format("{}: line {}: {}", origin, e.source().begin.line, e.description()));
  }
  SceneOptions o;
  auto table = [&](const char* name) -> const toml::table* {
    const toml::node* n = root.get(name);
    if (!n) return nullptr;
    if (!n->is_table()) Bad(fmt::format("{}: scene key '{}' must be a table", origin, name));
    return n->as_table();
  };
  // Root: only the known tables.
  static const std::set<std::string> kTables = {"contact", "bond",       "time",        "ball",
                                                "sample",  "deposition", "compression", "output"};
  for (auto&& [k, v] : root) {
    if (!kTables.count(std::string(k.str()))) {
      Bad(
          fmt::format("{}: unknown scene key '{}' (line {}); known tables: contact, bond, time, "
                      "ball, sample, deposition, compression, output",
                      origin, k.str(), k.source().begin.line));
    }
  }
  {
    TableReader r(table("contact"), "contact.", origin);
    std::string model;
    if (r.String("model", model)) {
      if (model == "linear") {
        o.contact.model = dem::ContactModel::kLinear;
      } else if (model == "hertz" || model == "hertz_mindlin") {
        o.contact.model = dem::ContactModel::kHertzMindlin;
      } else {
        Bad(fmt::format("{}: contact.model = \"{}\": expected linear or hertz_mindlin", origin,
                        model));
      }
    }
    r.Double("modulus", o.contact.modulus);
    r.Double("stiffness_ratio", o.contact.stiffness_ratio);
    r.Double("poisson", o.contact.poisson);
    r.Double("friction", o.contact.friction);
    r.Double("restitution", o.contact.restitution);
    r.Done();
  }
  {
    TableReader r(table("bond"), "bond.", origin);
    r.Double("modulus", o.bond.modulus);
    r.Double("stiffness_ratio", o.bond.stiffness_ratio);
    r.Double("radius_multiplier", o.bond.radius_multiplier);
    r.Strength("tensile_strength", o.bond.tensile);
    r.Strength("shear_strength", o.bond.shear);
    r.Bool("unbreakable", o.bond.unbreakable);
    r.Done();
  }
  {
    TableReader r(table("time"), "time.", origin);
    r.Double("step", o.engine.time_step);
    r.Double("safety_factor", o.engine.safety_factor);
    r.Bool("allow_supercritical", o.engine.allow_supercritical);
    r.Double("local_damping", o.engine.local_damping);
    r.Double("density_scale", o.engine.density_scale);
    r.Double("skin", o.engine.skin);
    r.Int("check_interval", o.engine.check_interval);
    r.Double("blowup_factor", o.engine.blowup_factor);
    r.Double("hertz_reference_overlap", o.engine.hertz_reference_overlap);
    r.Done();
  }
  {
    TableReader r(table("ball"), "ball.", origin);
    r.Double("density", o.density);
    r.Done();
  }
  {
    TableReader r(table("sample"), "sample.", origin);
    std::string pick;
    if (r.String("pick", pick)) o.sample.pick = ParsePick(pick);
    r.Ids("grains", o.sample.grains);
    r.Int("count", o.sample.count);
    r.Bool("controls", o.sample.controls);
    r.Bool("rotate", o.sample.rotate);
    r.Double("target_d50", o.sample.target_d50);
    r.Double("target_cu", o.sample.target_cu);
    r.Double("cylinder_diameter", o.sample.cylinder_diameter);
    r.Double("diameter_ratio", o.sample.diameter_ratio);
    std::string placement;
    if (r.String("placement", placement)) o.sample.placement = ParsePlacement(placement);
    r.Int("drop_candidates", o.sample.drop_candidates);
    r.Double("initial_fraction", o.sample.initial_fraction);
    r.Int("max_attempts", o.sample.max_attempts);
    r.Double("growth", o.sample.growth);
    r.Double("clearance", o.sample.clearance);
    std::string container;
    if (r.String("container", container)) {
      if (container != "cylinder" && container != "box") {
        Bad(fmt::format("{}: sample.container = \"{}\": expected cylinder or box", origin,
                        container));
      }
      o.box = container == "box";
    }
    r.Done();
  }
  {
    TableReader r(table("deposition"), "deposition.", origin);
    r.Double("gravity", o.gravity);
    r.Double("friction", o.deposition_friction);
    r.Bool("rigid", o.rigid_settling);
    r.Double("seat_stress", o.seat_stress);
    r.Double("local_damping", o.deposition_damping);
    r.Double("equilibrium_ratio", o.equilibrium_ratio);
    r.Double("kinetic_ratio", o.kinetic_ratio);
    r.Int("max_steps", o.max_settle_steps);
    r.Int("check_every", o.check_every);
    r.Done();
  }
  {
    TableReader r(table("compression"), "compression.", origin);
    std::string control;
    if (r.String("control", control)) {
      if (control == "strain") {
        o.control = SceneOptions::Control::kStrain;
      } else if (control == "servo" || control == "stress") {
        o.control = SceneOptions::Control::kServo;
      } else {
        Bad(fmt::format("{}: compression.control = \"{}\": expected strain or servo", origin,
                        control));
      }
    }
    r.Double("target_stress", o.target_stress);
    r.Double("strain_rate", o.strain_rate);
    r.Double("inertial_number", o.inertial_number);
    r.Bool("rate_follows_stress", o.rate_follows_stress);
    r.Double("unload_to", o.unload_to);
    r.Doubles("stress_levels", o.stress_levels);
    r.Double("servo_tolerance", o.servo_tolerance);
    r.Double("wall_friction", o.wall_friction);
    r.Double("gravity", o.compression_gravity);
    r.Double("approach_factor", o.approach_factor);
    r.Double("approach_fraction", o.approach_fraction);
    r.Double("max_strain", o.max_strain);
    r.Double("control_strain", o.control_strain);
    r.Done();
  }
  {
    TableReader r(table("output"), "output.", origin);
    r.Double("strain_step", o.output_strain);
    r.Double("stress_step", o.output_stress_step);
    r.Doubles("grading_at", o.grading_at);
    std::string solid;
    if (r.String("void_ratio_solid", solid)) {
      if (solid != "surface" && solid != "balls") {
        Bad(fmt::format("{}: output.void_ratio_solid = \"{}\": expected surface or balls", origin,
                        solid));
      }
      o.solid_from_surface = solid == "surface";
    }
    r.Double("hardin_cutoff", o.hardin_cutoff);
    r.Double("fractal_dimension", o.fractal_dimension);
    r.Bool("plots", o.plots);
    r.Bool("vtk", o.vtk);
    r.Done();
  }
  o.Validate();
  return o;
}

SceneOptions ReadScene(const std::filesystem::path& path) {
  std::ifstream in(path);
  if (!in) throw IoError(fmt::format("oedometer: cannot read scene file {}", path.string()));
  std::stringstream ss;
  ss << in.rdbuf();
  return ParseScene(ss.str(), path.string());
}

}  // namespace ct2dem::oedometer
