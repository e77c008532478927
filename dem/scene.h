#pragma once
/// @file The crush scene file (TOML). Every key, its default and unit are listed below and in
/// samples/crush_scene.toml; an unknown key is an error naming the key and its line, so typos
/// never pass silently.
///
///   [contact]  model = "linear" | "hertz_mindlin"  ("linear")
///              modulus (Pa, 1e9): linear E* (k_n = E* π r̄²/(r_i + r_j)) or Hertz Young's E
///              stiffness_ratio (1.0) k_n/k_s, linear;  poisson (0.25), Hertz
///              friction (0.5) ball–ball μ;  restitution (0.5) of the dashpots, (0, 1]
///   [ball]     density (kg/m³, 2650)
///   [bond]     modulus (Pa, 1e9) Ē;  stiffness_ratio (1.0) k̄_n/k̄_s
///              radius_multiplier (1.0) λ, only for bonds without a radius in the file
///              unbreakable (false)
///   [bond.tensile_strength], [bond.shear_strength]
///              distribution = "constant" | "normal" | "weibull" ("constant")
///              mean (Pa, 1e7; Weibull: scale σ₀), sd (Pa, 0; normal), modulus (Weibull m)
///   [time]     step (s, 0 = safety_factor × critical), safety_factor (0.25),
///              local_damping (0.7), density_scale (1.0), skin (0.1 × largest radius),
///              check_interval (1000 steps), blowup_factor (100),
///              hertz_reference_overlap (0.01 of R*)
///   [gravity]  acceleration ([0, 0, 0] m/s²)
///   [crush]    axis = "c" (grain axis loaded: "a", "b", "c" with a ≥ b ≥ c; or "x", "y", "z"
///              of the grain frame, the same axes), platen_speed (m/s, 0.05: closing speed,
///              each platen moves at half), platen_friction (−1 = contact.friction),
///              clearance (0.01 × mean radius: start gap between platen and ball),
///              drop_fraction (0.5: failure when the force falls below (1 − drop) × peak),
///              post_failure_strain (0.05: run on after failure), max_strain (0.5),
///              max_steps (0 = no limit), max_inertial_number (1e-3: warn above)
///   [output]   series_interval (100 steps), snapshot_interval (0 = first and last only),
///              vtk (true), plots (true)

#include <cstdint>
#include <filesystem>
#include <string>
#include <string_view>

#include "core/json.h"
#include "dem/engine.h"

namespace ct2dem::dem {

/// Everything a crush scene file sets.
struct CrushScene {
  ContactParams contact{ContactModel::kLinear, 1e9, 1.0, 0.25, 0.5, 0.5};
  BondParams bond;
  EngineOptions engine;
  double density = 2650;              ///< kg/m³
  std::string axis = "c";             ///< a|b|c|x|y|z
  double platen_speed = 0.05;         ///< m/s closing speed
  double platen_friction = -1;        ///< < 0: contact.friction
  double clearance = 0.01;            ///< × mean ball radius
  double drop_fraction = 0.5;         ///< of the peak
  double post_failure_strain = 0.05;  ///< run-on after failure
  double max_strain = 0.5;            ///< stop at this platen strain
  int64_t max_steps = 0;              ///< 0 = no limit
  double max_inertial_number = 1e-3;  ///< warn above
  int64_t series_interval = 100;      ///< steps
  int64_t snapshot_interval = 0;      ///< steps; 0 = first and last
  bool vtk = true;
  bool plots = true;

  /// Throws InvalidArgument naming the scene key and value.
  void Validate() const;
  Json ToJson() const;
};

/// Parses scene text (`source` names it in messages). Throws InvalidArgument for a syntax
/// error, an unknown key (with its line), a wrong type or a bad value.
CrushScene ParseCrushScene(std::string_view text, std::string_view source = "scene");
/// Reads and parses a scene file; IoError when it cannot be read.
CrushScene LoadCrushScene(const std::filesystem::path& path);

}  // namespace ct2dem::dem
