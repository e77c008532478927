#pragma once
/// @file Single-particle crushing: one agglomerate between two rigid platens, loaded along one
/// of its principal axes (default the shortest, c, so it rests on its largest face), and the
/// analysis of a batch (Weibull statistics, shape effect against spherical controls).
///
/// Definitions:
///   - d = initial platen gap (the agglomerate's extent along the loading axis plus the two
///     clearances); displacement = d − gap; strain = displacement/d.
///   - F = mean of the normal forces on the top and bottom platens (N), sampled every
///     `series_interval` steps.
///   - Failure: the first sample after a bond has broken where F < (1 − drop_fraction) × (peak
///     so far). The crushing force F_f is that peak; σ_f = F_f/d² (Pa).
///   - Inertial number at failure: I = ε̇ d_ball √(ρ/σ_f), ε̇ = platen_speed/d, d_ball the mean
///     ball diameter; a warning is logged above `max_inertial_number`.
///   - Fragments: clusters of balls joined by intact bonds (union-find); equivalent diameter of
///     a fragment (6V/π)^{1/3} of its ball volume V; largest-fragment ratio V_1/V_total.
///   - Pattern, with V_1 ≥ V_2 ≥ V_3 the largest fragment volumes over V_total:
///       "intact"        no bond broken, or V_1 = 1 (a single fragment)
///       "chipping"      V_1 ≥ 0.8: the body survives, small pieces broke off
///       "splitting"     V_1 < 0.8 and V_1 + V_2 + V_3 ≥ 0.8: a few large pieces
///       "fragmentation" otherwise: many small pieces
///   - Weibull (batch): survival P_s = exp(−(σ/σ₀)^m); strengths sorted ascending get failure
///     probability by median ranks P_f,i = (i − 0.3)/(n + 0.4); least squares of
///     ln(−ln(1 − P_f)) on ln σ gives m (slope), σ₀ = exp(−intercept/m) and R². Size effect when
///     the equivalent diameters vary by more than 5 %: least squares of ln σ_f on ln d gives the
///     exponent, compared with −3/m (Weibull size effect σ₀ ∝ d^{−3/m}; McDowell & Amon 2000).

#include <cstdint>
#include <string>
#include <vector>

#include "core/agglomerates_schema.h"
#include "core/json.h"
#include "core/results_schema.h"
#include "dem/scene.h"

namespace ct2dem::dem {

/// The outcome of crushing one agglomerate.
struct CrushResult {
  uint32_t grain_id = 0;
  uint32_t control_of = 0;
  std::string label;  ///< "17" or "17_control"
  size_t balls = 0, bonds = 0;
  double equivalent_diameter = 0;  ///< m, of the grain (from the file)
  double initial_gap = 0;          ///< m, d
  bool crushed = false;            ///< failure detected
  double peak_force = 0;           ///< N, largest F of the run
  double crushing_force = 0;       ///< N, F_f
  double crushing_strength = 0;    ///< Pa, σ_f = F_f/d²
  double failure_strain = 0;       ///< strain at F_f
  double inertial_number = 0;
  int64_t steps = 0, first_break_step = -1, broken_tension = 0, broken_shear = 0;
  double time_step = 0, critical_time_step = 0;
  double largest_fragment_ratio = 1;
  std::string pattern = "intact";
  bool numerical_failure = false;
  std::string failure_message;
  SeriesTable series;
  FragmentTable fragments;
  std::vector<BallSnapshot> snapshots;
  Json Summary() const;
};

/// Crushes `agglomerate` as the scene says. `vtk_prefix` non-empty: writes .vtu snapshots
/// `<prefix>_<step>.vtu` and `<prefix>.pvd`. A numerical failure does not throw: the result has
/// numerical_failure set and the last good state as its final snapshot. Throws InvalidArgument
/// for an agglomerate without balls or a bad time step.
CrushResult RunCrush(const Agglomerate& agglomerate, const CrushScene& scene, uint64_t seed,
                     const std::string& vtk_prefix = "");

/// Union-find over the intact bonds of `engine`: fragment index per ball (fragments numbered by
/// their smallest ball) and the fragment table.
FragmentTable FindFragments(const Engine& engine);

/// Pattern class of a fragment table (see the file comment).
std::string ClassifyPattern(const FragmentTable& fragments, int64_t broken_bonds);

/// Weibull fit of strengths (Pa); needs ≥ 3 positive values, else an empty object.
/// Returns {"n", "m", "sigma0", "r2"}.
Json FitWeibull(const std::vector<double>& strengths);

/// Batch summary: Weibull fit of the real-shape grains (and of the controls), size effect, and
/// the comparison of real shape against controls.
Json SummarizeBatch(const std::vector<CrushResult>& results);

}  // namespace ct2dem::dem
