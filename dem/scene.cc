#include "dem/scene.h"

#include <fmt/format.h>
#include <toml++/toml.h>

#include <fstream>
#include <limits>
#include <set>
#include <sstream>

#include "core/error.h"

namespace ct2dem::dem {
namespace {

// Reads the keys of one table, refusing any key not read (typos must not pass).
class TableReader {
 public:
  TableReader(const toml::table* table, std::string path, std::string_view source)
      : table_(table), path_(std::move(path)), source_(source) {}

  double Number(std::string_view key, double def) {
    const toml::node* n = Get(key);
    if (!n) return def;
    if (auto v = n->value<double>()) return *v;
    Bad(key, *n, "a number");
  }
  int64_t Integer(std::string_view key, int64_t def) {
    const toml::node* n = Get(key);
    if (!n) return def;
    if (n->is_integer()) return n->as_integer()->get();
    Bad(key, *n, "an integer");
  }
  /// An integer held in an `int`; a larger value is an error, not silently truncated.
  int Int(std::string_view key, int def) {
    const int64_t v = Integer(key, def);
    if (v < std::numeric_limits<int>::min() || v > std::numeric_limits<int>::max()) {
      Bad(key, *Get(key), "an integer of at most 2147483647");
    }
    return static_cast<int>(v);
  }
  bool Bool(std::string_view key, bool def) {
    const toml::node* n = Get(key);
    if (!n) return def;
    if (auto v = n->value<bool>()) return *v;
    Bad(key, *n, "true or false");
  }
  std::string String(std::string_view key, std::string def) {
    const toml::node* n = Get(key);
    if (!n) return def;
    if (auto v = n->value<std::string>()) return *v;
    Bad(key, *n, "a string");
  }
  Vec3 Vector(std::string_view key, Vec3 def) {
    const toml::node* n = Get(key);
    if (!n) return def;
    const toml::array* a = n->as_array();
    if (!a || a->size() != 3) Bad(key, *n, "an array of 3 numbers");
    Vec3 out;
    for (int k = 0; k < 3; ++k) {
      auto v = (*a)[static_cast<size_t>(k)].value<double>();
      if (!v) Bad(key, *n, "an array of 3 numbers");
      out[k] = *v;
    }
    return out;
  }
  const toml::table* Sub(std::string_view key) {
    const toml::node* n = Get(key);
    if (!n) return nullptr;
    if (!n->is_table()) Bad(key, *n, "a table");
    return n->as_table();
  }
  /// Throws for every key of the table that was not read.
  void Finish() const {
    if (!table_) return;
    for (const auto& [k, node] : *table_) {
      if (!read_.count(std::string(k.str()))) {
        throw InvalidArgument(fmt::format("dem: {}:{}: unknown key '{}{}'", source_,
                                          node.source().begin.line, Prefix(), k.str()));
      }
    }
  }
  std::string Key(std::string_view key) const { return Prefix() + std::string(key); }

 private:
  std::string Prefix() const { return path_.empty() ? std::string() : path_ + "."; }
  const toml::node* Get(std::string_view key) {
    read_.insert(std::string(key));
    if (!table_) return nullptr;
    return table_->get(key);
  }
  [[noreturn]] void Bad(std::string_view key, const toml::node& n, std::string_view want) const {
    std::ostringstream text;
    n.visit([&](auto&& value) { text << value; });
    throw InvalidArgument(fmt::format("dem: {}:{}: {} = {}: must be {}", source_,
                                      n.source().begin.line, Key(key), text.str(), want));
  }

  const toml::table* table_;
  std::string path_;
  std::string_view source_;
  std::set<std::string> read_;
};

Strength ReadStrength(const toml::table* t, const std::string& path, std::string_view source,
                      Strength def) {
  TableReader r(t, path, source);
  Strength s = def;
  const std::string kind = r.String("distribution", "constant");
  if (kind == "constant") {
    s.kind = Strength::Kind::kConstant;
  } else if (kind == "normal") {
    s.kind = Strength::Kind::kNormal;
  } else if (kind == "weibull") {
    s.kind = Strength::Kind::kWeibull;
  } else {
    throw InvalidArgument(
        fmt::format("dem: {}: {}.distribution = \"{}\": must be constant, normal or weibull",
                    source, path, kind));
  }
  s.mean = r.Number("mean", s.mean);
  s.sd = r.Number("sd", s.sd);
  s.modulus = r.Number("modulus", s.modulus);
  r.Finish();
  return s;
}

}  // namespace

void CrushScene::Validate() const {
  contact.Validate("contact");
  bond.Validate("bond");
  engine.Validate();
  auto bad = [](std::string_view key, double v, std::string_view why) {
    throw InvalidArgument(fmt::format("dem: {} = {}: {}", key, v, why));
  };
  if (!(density > 0)) bad("ball.density", density, "must be > 0 (kg/m³)");
  if (axis != "a" && axis != "b" && axis != "c" && axis != "x" && axis != "y" && axis != "z") {
    throw InvalidArgument(
        fmt::format("dem: crush.axis = \"{}\": must be a, b, c (or x, y, z)", axis));
  }
  if (!(platen_speed > 0)) bad("crush.platen_speed", platen_speed, "must be > 0 (m/s)");
  if (!(clearance >= 0)) bad("crush.clearance", clearance, "must be >= 0");
  if (!(drop_fraction > 0 && drop_fraction < 1)) {
    bad("crush.drop_fraction", drop_fraction, "must be in (0, 1)");
  }
  if (!(post_failure_strain >= 0)) bad("crush.post_failure_strain", post_failure_strain, ">= 0");
  if (!(max_strain > 0 && max_strain < 1)) bad("crush.max_strain", max_strain, "must be in (0, 1)");
  if (max_steps < 0) bad("crush.max_steps", static_cast<double>(max_steps), "must be >= 0");
  if (!(max_inertial_number > 0)) bad("crush.max_inertial_number", max_inertial_number, "> 0");
  if (series_interval <= 0) {
    bad("output.series_interval", static_cast<double>(series_interval), "must be > 0 (steps)");
  }
  if (snapshot_interval < 0) {
    bad("output.snapshot_interval", static_cast<double>(snapshot_interval), "must be >= 0");
  }
}

Json CrushScene::ToJson() const {
  Json j = Json::MakeObject();
  j["contact"] = contact.ToJson();
  j["bond"] = bond.ToJson();
  j["time"] = engine.ToJson();
  j["density"] = density;
  j["axis"] = axis;
  j["platen_speed"] = platen_speed;
  j["platen_friction"] = platen_friction;
  j["clearance"] = clearance;
  j["drop_fraction"] = drop_fraction;
  j["post_failure_strain"] = post_failure_strain;
  j["max_strain"] = max_strain;
  j["max_steps"] = max_steps;
  j["max_inertial_number"] = max_inertial_number;
  j["series_interval"] = series_interval;
  j["snapshot_interval"] = snapshot_interval;
  j["vtk"] = vtk;
  j["plots"] = plots;
  return j;
}

CrushScene ParseCrushScene(std::string_view text, std::string_view source) {
  toml::table root;
  try {
    root = toml::parse(text, source);
  } catch (const toml::parse_error& e) {
    throw InvalidArgument(
        fmt::format("dem: {}:{}: {}", source, e.source().begin.line, e.description()));
  }
  CrushScene s;
  TableReader top(&root, "", source);

  {
    TableReader r(top.Sub("contact"), "contact", source);
    const std::string model = r.String("model", "linear");
    if (model == "linear") {
      s.contact.model = ContactModel::kLinear;
    } else if (model == "hertz_mindlin") {
      s.contact.model = ContactModel::kHertzMindlin;
    } else {
      throw InvalidArgument(fmt::format(
          "dem: {}: contact.model = \"{}\": must be linear or hertz_mindlin", source, model));
    }
    s.contact.modulus = r.Number("modulus", s.contact.modulus);
    s.contact.stiffness_ratio = r.Number("stiffness_ratio", s.contact.stiffness_ratio);
    s.contact.poisson = r.Number("poisson", s.contact.poisson);
    s.contact.friction = r.Number("friction", s.contact.friction);
    s.contact.restitution = r.Number("restitution", s.contact.restitution);
    r.Finish();
  }
  {
    TableReader r(top.Sub("ball"), "ball", source);
    s.density = r.Number("density", s.density);
    r.Finish();
  }
  {
    TableReader r(top.Sub("bond"), "bond", source);
    s.bond.modulus = r.Number("modulus", s.bond.modulus);
    s.bond.stiffness_ratio = r.Number("stiffness_ratio", s.bond.stiffness_ratio);
    s.bond.radius_multiplier = r.Number("radius_multiplier", s.bond.radius_multiplier);
    s.bond.unbreakable = r.Bool("unbreakable", s.bond.unbreakable);
    s.bond.tensile =
        ReadStrength(r.Sub("tensile_strength"), "bond.tensile_strength", source, s.bond.tensile);
    s.bond.shear =
        ReadStrength(r.Sub("shear_strength"), "bond.shear_strength", source, s.bond.shear);
    r.Finish();
  }
  {
    TableReader r(top.Sub("time"), "time", source);
    EngineOptions& e = s.engine;
    e.time_step = r.Number("step", e.time_step);
    e.safety_factor = r.Number("safety_factor", e.safety_factor);
    e.local_damping = r.Number("local_damping", e.local_damping);
    e.density_scale = r.Number("density_scale", e.density_scale);
    e.skin = r.Number("skin", e.skin);
    e.check_interval = r.Int("check_interval", e.check_interval);
    e.blowup_factor = r.Number("blowup_factor", e.blowup_factor);
    e.hertz_reference_overlap = r.Number("hertz_reference_overlap", e.hertz_reference_overlap);
    r.Finish();
  }
  {
    TableReader r(top.Sub("gravity"), "gravity", source);
    s.engine.gravity = r.Vector("acceleration", s.engine.gravity);
    r.Finish();
  }
  {
    TableReader r(top.Sub("crush"), "crush", source);
    s.axis = r.String("axis", s.axis);
    s.platen_speed = r.Number("platen_speed", s.platen_speed);
    s.platen_friction = r.Number("platen_friction", s.platen_friction);
    s.clearance = r.Number("clearance", s.clearance);
    s.drop_fraction = r.Number("drop_fraction", s.drop_fraction);
    s.post_failure_strain = r.Number("post_failure_strain", s.post_failure_strain);
    s.max_strain = r.Number("max_strain", s.max_strain);
    s.max_steps = r.Integer("max_steps", s.max_steps);
    s.max_inertial_number = r.Number("max_inertial_number", s.max_inertial_number);
    r.Finish();
  }
  {
    TableReader r(top.Sub("output"), "output", source);
    s.series_interval = r.Integer("series_interval", s.series_interval);
    s.snapshot_interval = r.Integer("snapshot_interval", s.snapshot_interval);
    s.vtk = r.Bool("vtk", s.vtk);
    s.plots = r.Bool("plots", s.plots);
    r.Finish();
  }
  top.Finish();
  try {
    s.Validate();
  } catch (const InvalidArgument& e) {
    // Name the file too: "dem: scene.toml: contact.friction = -1: must be >= 0".
    std::string msg = e.what();
    if (msg.rfind("dem: ", 0) == 0) msg = msg.substr(5);
    throw InvalidArgument(fmt::format("dem: {}: {}", source, msg));
  }
  return s;
}

CrushScene LoadCrushScene(const std::filesystem::path& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw IoError(fmt::format("dem: cannot read scene file {}", path.string()));
  std::ostringstream text;
  text << in.rdbuf();
  return ParseCrushScene(text.str(), path.string());
}

}  // namespace ct2dem::dem
