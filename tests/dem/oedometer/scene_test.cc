#include "dem/oedometer/scene.h"

#include <gtest/gtest.h>

#include <cmath>
#include <fstream>

#include "core/cli.h"
#include "core/error.h"
#include "core/h5.h"
#include "core/provenance.h"
#include "dem/oedometer/cli.h"
#include "tests/dem/oedometer/test_agglomerates.h"
#include "tests/support/test_support.h"

namespace ct2dem::oedometer {
namespace {

using testing::LatticeEllipsoid;

// Agglomerates of ~19 balls (lattices clipped to 0.3 mm ellipsoids); 6 of them make a sample of
// ~110 balls that compresses to 0.3 MPa in a few seconds.
std::vector<Agglomerate> SmallLibrary() {
  return {LatticeEllipsoid(1, 0.3e-3, 0.3e-3, 0.3e-3, 0.1e-3),
          LatticeEllipsoid(2, 0.35e-3, 0.3e-3, 0.25e-3, 0.1e-3)};
}

SceneOptions SmallScene() {
  SceneOptions o;
  o.contact.modulus = 1e8;
  o.contact.friction = 0.5;
  o.bond.modulus = 1e8;
  o.bond.tensile.mean = 2e6;
  o.bond.shear.mean = 2e6;
  o.sample.pick = Pick::kRandom;
  o.sample.count = 6;
  o.sample.initial_fraction = 0.3;
  // 2.5 × the grain size (the scene warns): a column of a few grains rather than one layer.
  o.sample.cylinder_diameter = 1.5e-3;
  o.gravity = 0;
  o.compression_gravity = 0;
  o.target_stress = 0.3e6;
  o.strain_rate = 40;
  o.engine.density_scale = 100;  // quasi-static runs only; recorded in the options
  o.output_strain = 0.02;
  o.plots = false;
  return o;
}

// SmallScene with an accelerated deposition under gravity (see the settling tests below).
SceneOptions DepositionScene() {
  SceneOptions o = SmallScene();
  o.gravity = 1e5;
  o.deposition_friction = 0.1;
  o.check_every = 200;
  o.max_settle_steps = 400000;
  o.target_stress = 0.05e6;
  return o;
}

const OedometerResult& BaseRun() {
  static const OedometerResult r = RunOedometerScene(SmallLibrary(), SmallScene(), 3);
  return r;
}

TEST(SceneTest, ReachesTheTargetAndReports) {
  const OedometerResult& r = BaseRun();
  ASSERT_FALSE(r.failed) << r.failure;
  ASSERT_GE(r.rows.size(), 5u);
  EXPECT_GE(std::min(r.rows.back().stress_top, r.rows.back().stress_bottom), 0.3e6);
  EXPECT_LT(r.rows.back().void_ratio, r.rows.front().void_ratio);
  for (const OutputRow& row : r.rows) {
    // With V_s from the surfaces, e_surface < e_balls (balls fill only part of each surface).
    EXPECT_LT(row.void_ratio_surface, row.void_ratio_balls);
    EXPECT_GE(row.k0, 0);
    EXPECT_GE(row.coordination_ball, 0);
  }
  EXPECT_GT(r.rows.back().coordination_grain, 0);
  EXPECT_NE(r.summary.Find("peak_stress"), nullptr);
  // The compression engine's timing breakdown covers exactly the compression's steps and fits in
  // its wall time (the rest is the scene's outputs and control).
  const Json* t = r.summary.Find("compression_engine_timings");
  ASSERT_NE(t, nullptr);
  EXPECT_EQ(t->Find("steps")->as_int(), r.summary.Find("compression_steps")->as_int());
  EXPECT_GT(t->Find("pair")->as_double(), 0);
  EXPECT_LE(t->Find("total")->as_double(), r.summary.Find("compression_wall_s")->as_double());
  EXPECT_GT(r.summary.Find("compression_ball_steps_per_s")->as_double(), 0);
  EXPECT_NE(r.summary.Find("settle_engine_timings"), nullptr);
}

TEST(SceneTest, LateralStressAndK0) {
  // In a cylinder only 2.5 grains wide the compressed column pushes on the wall; K0 of a granular
  // column lies between 0 and 1 (measured 0.05-0.36 here, low because the sample is tiny and
  // loose and the last row is taken as the platen stress peaks).
  const OedometerResult& r = BaseRun();
  EXPECT_GT(r.rows.back().stress_lateral, 0);
  EXPECT_GT(r.rows.back().k0, 0);
  EXPECT_LT(r.rows.back().k0, 2);
}

TEST(SceneTest, FragmentVolumesSumToTheBallVolume) {
  // Nothing is lost by breakage: the fragments partition the balls (rounding only).
  const OedometerResult& r = BaseRun();
  double v = 0;
  for (double f : r.fragment_volume) v += f;
  EXPECT_NEAR(v / r.sample.BallVolume(), 1, 1e-12);
  EXPECT_EQ(r.fragment_of_ball.size(), r.sample.radii.size());
  EXPECT_GE(static_cast<int64_t>(r.fragment_volume.size()), r.rows.back().fragments);
  // Broken bonds never re-form, so fragments only split: their number and the mass in
  // single-ball fragments never decrease from row to row.
  for (size_t k = 1; k < r.rows.size(); ++k) {
    EXPECT_GE(r.rows[k].fragments, r.rows[k - 1].fragments) << k;
    EXPECT_GE(r.rows[k].single_ball_fraction, r.rows[k - 1].single_ball_fraction) << k;
    EXPECT_LE(r.rows[k].single_ball_fraction, 1) << k;
  }
}

TEST(SceneTest, EnergyBudgetCloses) {
  // Input (platen work) = Δ(kinetic + strain) + friction + dashpots + local damping + bond
  // failure. Since session 6 the engine takes friction, local damping and platen work as
  // velocity Verlet does them (second order in Δt; dem/engine.cc), and the bond-failure energy
  // at the breaking step, so the budget closes to 8.7e-5 on this sample (2.4e-3 with the old
  // first-order estimates). 1e-3 leaves 10x for the step and the breaking-step term and still
  // catches a missing or first-order term: local damping alone is ~90 % of the dissipation.
  const OedometerResult& r = BaseRun();
  const Json* e = r.summary.Find("max_energy_balance_error");
  ASSERT_NE(e, nullptr);
  EXPECT_LT(e->as_double(), 1e-3);
  EXPECT_GT(r.rows.back().local_damping, 0.1 * r.rows.back().work_boundary);
}

TEST(SceneTest, UnbreakableBondsGiveNoBreakageAndAreDeterministic) {
  SceneOptions o = SmallScene();
  o.bond.unbreakable = true;
  const OedometerResult a = RunOedometerScene(SmallLibrary(), o, 5);
  ASSERT_FALSE(a.failed) << a.failure;
  for (const OutputRow& row : a.rows) {
    EXPECT_EQ(row.broken_tension + row.broken_shear, 0);
    EXPECT_EQ(row.fragments, 6);
    EXPECT_EQ(row.single_ball_fraction, 0);
    EXPECT_EQ(row.breakage_hardin, 0);
    EXPECT_EQ(row.breakage_einav, 0);
  }
  // Same seed and thread count: identical results, bit for bit.
  const OedometerResult b = RunOedometerScene(SmallLibrary(), o, 5);
  ASSERT_EQ(a.rows.size(), b.rows.size());
  for (size_t k = 0; k < a.rows.size(); ++k) {
    EXPECT_EQ(a.rows[k].stress_top, b.rows[k].stress_top) << k;
    EXPECT_EQ(a.rows[k].void_ratio, b.rows[k].void_ratio) << k;
    EXPECT_EQ(a.rows[k].work_boundary, b.rows[k].work_boundary) << k;
  }
}

TEST(SceneTest, ServoPlatenStressesAgreeAtEquilibrium) {
  // Held at a servo level until the unbalanced force ratio is below 1e-2 and the platen stress
  // within 1 % of the level, without gravity the two platens carry the same load up to the
  // remaining imbalance: within 3 % (a few percent of out-of-balance force on ~100 balls).
  SceneOptions o = SmallScene();
  o.control = SceneOptions::Control::kServo;
  o.stress_levels = {0.1e6, 0.2e6};
  o.target_stress = 0.2e6;
  const OedometerResult r = RunOedometerScene(SmallLibrary(), o, 3);
  ASSERT_FALSE(r.failed) << r.failure;
  int levels = 0;
  for (const OutputRow& row : r.rows) {
    if (row.phase != 3) continue;
    ++levels;
    EXPECT_NEAR(row.stress_bottom / row.stress_top, 1, 0.03) << row.stress_top;
  }
  EXPECT_EQ(levels, 2);
}

TEST(SceneTest, UnreachableTargetFailsWithExit2AndKeepsTheState) {
  SceneOptions o = SmallScene();
  o.target_stress = 1e12;
  o.max_strain = 0.6;
  const OedometerResult r = RunOedometerScene(SmallLibrary(), o, 3);
  ASSERT_TRUE(r.failed);
  EXPECT_EQ(r.failure_exit, 2);
  EXPECT_NE(r.failure.find("cannot be reached"), std::string::npos) << r.failure;
  EXPECT_FALSE(r.rows.empty());
  EXPECT_EQ(r.positions.size(), r.sample.radii.size());
}

// The outputs are read at the ends of the control chunks (compression.control_strain): rows by
// strain or stress, kept gradings and plots never change the run. Before, the chunk was a tenth of
// output.strain_step, so reducing the outputs changed the platen speed updates, the trajectory
// and the step at which the target was reached.
TEST(SceneTest, OutputSettingsDoNotChangeTheRun) {
  const OedometerResult& a = BaseRun();
  SceneOptions o = SmallScene();
  o.output_strain = 0.1;
  o.output_stress_step = 0;
  o.grading_at = {};
  const OedometerResult b = RunOedometerScene(SmallLibrary(), o, 3);
  ASSERT_FALSE(a.failed);
  ASSERT_FALSE(b.failed) << b.failure;
  EXPECT_LT(b.rows.size(), a.rows.size());
  EXPECT_EQ(b.rows.back().step, a.rows.back().step);
  ASSERT_EQ(a.positions.size(), b.positions.size());
  for (size_t i = 0; i < a.positions.size(); ++i) {
    ASSERT_EQ(a.positions[i].x, b.positions[i].x) << i;
    ASSERT_EQ(a.positions[i].y, b.positions[i].y) << i;
    ASSERT_EQ(a.positions[i].z, b.positions[i].z) << i;
  }
  EXPECT_EQ(b.rows.back().stress_top, a.rows.back().stress_top);
}

TEST(SceneTest, UnstableTimeStepFailsWithExit2) {
  SceneOptions o = SmallScene();
  o.engine.density_scale = 1;
  o.engine.time_step = 2e-6;  // ~17 × the critical step of these balls
  // Refused before any work (InvalidArgument: exit 2, nothing to keep), with both steps named.
  try {
    RunOedometerScene(SmallLibrary(), o, 3);
    ADD_FAILURE() << "a supercritical time.step was accepted";
  } catch (const InvalidArgument& e) {
    EXPECT_NE(std::string(e.what()).find("critical"), std::string::npos) << e.what();
  }
  // Forced: the run blows up and stops with the last good state.
  o.engine.allow_supercritical = true;
  const OedometerResult r = RunOedometerScene(SmallLibrary(), o, 3);
  ASSERT_TRUE(r.failed);
  EXPECT_EQ(r.failure_exit, 2);
  EXPECT_NE(r.failure.find("forced above the critical"), std::string::npos) << r.failure;
}

TEST(SceneTest, SettlesUnderGravityToEquilibrium) {
  // Accelerated deposition: with density scaling 100 the inertial mass is 100 × the real one,
  // so g = 1e5 m/s² accelerates the balls at 1e3 m/s²; the weights stay 4 orders of magnitude
  // below the bond strength. The criterion of scene.h must hold when settling ends, and the
  // settled sample is denser than the placed one.
  SceneOptions o = DepositionScene();
  const OedometerResult r = RunOedometerScene(SmallLibrary(), o, 3);
  ASSERT_FALSE(r.failed) << r.failure;
  EXPECT_GT(r.settle_steps, 0);
  const double placed = CylinderVolume(r.sample.cylinder_radius, r.sample.height);
  EXPECT_LT(r.rows.front().void_ratio_surface, VoidRatio(placed, r.sample.SurfaceVolume()));
  const Json* ratio = r.summary.Find("settle_unbalanced_ratio");
  ASSERT_NE(ratio, nullptr);
  EXPECT_LE(ratio->as_double(), 1e-3);
}

TEST(SceneTest, RigidSettlingHandsARestingSampleToTheBondedEngine) {
  // The same deposition as above, with the grains dropped onto the column and settled as rigid
  // clumps first: the bonded engine then starts at rest and meets the same criterion within a
  // few checks (its own settling only takes up the bonds' elastic give under the weights).
  SceneOptions o = DepositionScene();
  o.sample.placement = Placement::kDrop;
  o.rigid_settling = true;
  const OedometerResult r = RunOedometerScene(SmallLibrary(), o, 3);
  ASSERT_FALSE(r.failed) << r.failure;
  const Json* rigid = r.summary.Find("rigid_settle_steps");
  ASSERT_NE(rigid, nullptr);
  EXPECT_GT(rigid->as_int(), 0);
  EXPECT_LE(r.settle_steps, 20 * o.check_every);
  const Json* ratio = r.summary.Find("settle_unbalanced_ratio");
  ASSERT_NE(ratio, nullptr);
  EXPECT_LE(ratio->as_double(), 1e-3);
  EXPECT_LE(r.summary.Find("rigid_settle_unbalanced_ratio")->as_double(), 1e-3);
}

TEST(SceneFileTest, ParsesAndRefusesTypos) {
  const SceneOptions o = ParseScene(R"(
[contact]
model = "linear"
modulus = 2e8
[bond]
tensile_strength = { distribution = "weibull", mean = 5e6, modulus = 3 }
[sample]
pick = "random"
count = 12
[compression]
target_stress = 5e6
[output]
grading_at = [1e6, 2e6]
)");
  EXPECT_EQ(o.contact.modulus, 2e8);
  EXPECT_EQ(o.bond.tensile.kind, dem::Strength::Kind::kWeibull);
  EXPECT_EQ(o.sample.count, 12);
  EXPECT_EQ(o.grading_at.size(), 2u);
  EXPECT_THROW(ParseScene("[compression]\ntargt_stress = 1e6\n"), InvalidArgument);
  try {
    ParseScene("[compression]\ntarget_stress = 1e6\ntargt = 2\n");
    ADD_FAILURE();
  } catch (const InvalidArgument& e) {
    EXPECT_NE(std::string(e.what()).find("compression.targt"), std::string::npos) << e.what();
  }
  EXPECT_THROW(ParseScene("[compresion]\n"), InvalidArgument);
  EXPECT_THROW(ParseScene("[compression]\ntarget_stress = \"big\"\n"), InvalidArgument);
  EXPECT_THROW(ParseScene("[compression]\ntarget_stress = -1\n"), InvalidArgument);
}

TEST(SceneFileTest, ParsesContainerRateAndOutputKeys) {
  const SceneOptions o = ParseScene(R"(
[sample]
container = "box"
[deposition]
local_damping = 0.2
[compression]
rate_follows_stress = true
[output]
stress_step = 0.1
)");
  EXPECT_TRUE(o.box);
  EXPECT_EQ(o.deposition_damping, 0.2);
  EXPECT_TRUE(o.rate_follows_stress);
  EXPECT_EQ(o.output_stress_step, 0.1);
  EXPECT_THROW(ParseScene("[sample]\ncontainer = \"tube\"\n"), InvalidArgument);
  EXPECT_THROW(ParseScene("[deposition]\nlocal_damping = 1.0\n"), InvalidArgument);
  EXPECT_THROW(ParseScene("[output]\nstress_step = -0.1\n"), InvalidArgument);
}

TEST(SceneTest, BoxContainerReachesTheTargetWithLateralStress) {
  // Four plane side walls instead of the cylinder: same sample, stresses over the square's area.
  SceneOptions o = SmallScene();
  o.box = true;
  const OedometerResult r = RunOedometerScene(SmallLibrary(), o, 3);
  ASSERT_FALSE(r.failed) << r.failure;
  EXPECT_GE(std::min(r.rows.back().stress_top, r.rows.back().stress_bottom), 0.3e6);
  EXPECT_GT(r.rows.back().stress_lateral, 0);
  EXPECT_LT(r.rows.back().void_ratio, r.rows.front().void_ratio);
}

TEST(SceneTest, PlatenSpeedFollowsTheStress) {
  // strain_rate = 0 and rate_follows_stress: the speed keeps I at the stress carried, from
  // sigma_ref = target/100 up to the target (the stress used is clamped there), so it grows by at
  // most sqrt(100) = 10, and by at least 3: the platen reaches the target from well below it.
  SceneOptions o = SmallScene();
  o.strain_rate = 0;
  o.inertial_number = 0.05;
  o.rate_follows_stress = true;
  o.approach_factor = 1;
  o.output_stress_step = 0.2;
  const OedometerResult r = RunOedometerScene(SmallLibrary(), o, 3);
  ASSERT_FALSE(r.failed) << r.failure;
  const double d50 = r.initial_grading.SizeAt(0.5);
  const double sigma_ref = 0.3e6 / 100;
  const double v0 = 0.05 * std::sqrt(sigma_ref / (2650 * 100.0)) / d50 * r.rows.front().gap;
  const double ratio = r.summary.Find("max_platen_speed")->as_double() / v0;
  EXPECT_GT(ratio, 3);
  EXPECT_LE(ratio, 10 * (1 + 1e-9));
  // Rows by stress as well: at least one per 0.2 decade over the two decades loaded.
  EXPECT_GE(r.rows.size(), 10u);
}

TEST(AnalyseCurveTest, LogLogSlopeFromBothVoidRatiosAndNoneWhereEReachesZero) {
  // The balls' void ratio follows a bilinear curve in log e - log sigma: slope 0.02 before the
  // knee at 3 MPa, 0.25 after it (McDowell & de Bono's NCL with b = 2). The surface void ratio
  // of the same cell volume is e_s = phi (1 + e_b) - 1 with phi = V_balls / V_surface; phi = 0.54
  // makes it reach 0 (clamped, as the scene does) at the highest stresses, as it does once the
  // grains are pulverised. Both curves then have their knee at the same stress; the surface one
  // has zeros on its NCL and must not be fitted in log.
  constexpr double kPhi = 0.54;
  std::vector<OutputRow> rows;
  for (int i = 0; i <= 40; ++i) {
    OutputRow r;
    r.phase = 1;
    r.stress_top = 1e5 * std::pow(10.0, i * 2.5 / 40);  // 0.1 to 31.6 MPa
    const double x = std::log10(r.stress_top / 3e6);
    r.void_ratio_balls = 1.5 * std::pow(10.0, (x < 0 ? -0.02 : -0.25) * x);
    r.void_ratio_surface = std::max(0.0, kPhi * (1 + r.void_ratio_balls) - 1);
    r.void_ratio = r.void_ratio_surface;
    rows.push_back(r);
  }
  ASSERT_EQ(rows.back().void_ratio_surface, 0.0);
  const Json j = AnalyseCurve(rows);
  ASSERT_NE(j.Find("yield_stress_max_curvature"), nullptr);
  EXPECT_EQ(j.Find("loglog_slope"), nullptr);  // surface e reaches 0 on the NCL
  const Json* balls = j.Find("loglog_slope_balls");
  ASSERT_NE(balls, nullptr);
  // The NCL starts at the knee the yield analysis finds on the chosen (surface) curve; a start
  // up to one 0.0625-decade point off the knee mixes in at most one point of the other branch
  // among the ~16 fitted: 5 % of the slope.
  EXPECT_NEAR(balls->as_double(), 0.25, 0.0125);
  EXPECT_NEAR(j.Find("size_effect_b_from_slope_balls")->as_double(), 2.0, 0.1);
}

TEST(OedometerCliTest, SelectGrainsKeepsTheListedOnes) {
  const std::vector<Agglomerate> lib = SmallLibrary();
  const std::vector<Agglomerate> two = SelectGrains(lib, "2", "lib.h5");
  ASSERT_EQ(two.size(), 1u);
  EXPECT_EQ(two[0].id, 2u);
  // An id the shape stage dropped (the driver passes ranges) is logged, not an error.
  EXPECT_EQ(SelectGrains(lib, "2,9", "lib.h5").size(), 1u);
  EXPECT_THROW(SelectGrains(lib, "9", "lib.h5"), InvalidArgument);
  EXPECT_THROW(SelectGrains(lib, "2,x", "lib.h5"), InvalidArgument);
}

TEST(SceneFileTest, BundledSampleSceneIsValid) {
  std::filesystem::path src = ct2dem::testing::SourceDir();
#ifdef CT2DEM_OEDOMETER_SOURCE_DIR
  if (src.empty()) src = CT2DEM_OEDOMETER_SOURCE_DIR;
#endif
  if (src.empty()) GTEST_SKIP() << "CT2DEM_SOURCE_DIR is not set";
  const SceneOptions o = ReadScene(src / "samples" / "oedometer_scene.toml");
  EXPECT_EQ(o.target_stress, 20e6);
  EXPECT_EQ(o.bond.tensile.kind, dem::Strength::Kind::kWeibull);
  EXPECT_EQ(o.grading_at.size(), 4u);
}

int Main(int argc, char** argv) { return RunMain("dem", argc, argv, RunOedometer); }

void WriteLibrary(const std::filesystem::path& path, const std::vector<Agglomerate>& lib) {
  h5::File f = h5::File::Create(path);
  WriteProvenance(f,
                  {std::string(kAgglomeratesSchema), kAgglomeratesVersion, "test", Json(), {}, ""});
  WriteAgglomerates(f, lib, 1.0);
  f.Commit();
}

TEST(OedometerCliTest, WritesResultsAndPlots) {
  ct2dem::testing::TempDir dir;
  WriteLibrary(dir / "agg.h5", SmallLibrary());
  // `ct2dem-dem oedometer INPUT --scene SCENE -o OUTPUT -q`; returns the exit code.
  const auto oedometer = [](const std::filesystem::path& input, const std::filesystem::path& scene,
                            const std::filesystem::path& output) {
    return ct2dem::testing::CallWithArgs(Main, {"oedometer", input.string(), "--scene",
                                                scene.string(), "-o", output.string(), "-q"});
  };
  {
    std::ofstream s(dir / "scene.toml");
    s << "[contact]\nmodulus = 1e8\n[bond]\nmodulus = 1e8\n"
         "tensile_strength = { mean = 2e6 }\nshear_strength = { mean = 2e6 }\n"
         "[time]\ndensity_scale = 100\n[sample]\npick = \"random\"\ncount = 6\n"
         "initial_fraction = 0.3\n[deposition]\ngravity = 0\n[compression]\ngravity = 0\n"
         "target_stress = 0.2e6\nstrain_rate = 40\n[output]\nstrain_step = 0.05\n"
         "grading_at = [0.1e6]\n";
  }
  const auto out = dir / "res.h5";
  EXPECT_EQ(oedometer(dir / "agg.h5", dir / "scene.toml", out), 0);
  ASSERT_TRUE(std::filesystem::exists(out));
  EXPECT_TRUE(std::filesystem::exists(dir / "res_e_log_sigma.png"));
  EXPECT_TRUE(std::filesystem::exists(dir / "res_grading.png"));
  EXPECT_TRUE(std::filesystem::exists(dir / "res_breakage.png"));
  EXPECT_TRUE(std::filesystem::exists(dir / "res.pvd"));
  EXPECT_TRUE(std::filesystem::exists(dir / "res_000.vtu"));
  h5::File f = h5::File::Open(out);
  EXPECT_EQ(ReadProvenance(f).schema, "ct2dem/results");
  EXPECT_GT(f.Read<double>("series/void_ratio").size(), 2u);
  EXPECT_TRUE(f.Exists("gradings/0/passing"));
  EXPECT_TRUE(f.Exists("fragments/volume"));
  EXPECT_GE(f.OpenGroup("snapshots").List().size(), 2u);

  // An unreachable target: exit 2, no results.h5, the state reached in res2.failed.h5.
  {
    std::ofstream s(dir / "scene.toml", std::ios::app);
    s << "[ball]\ndensity = 2650\n";
  }
  {
    std::ofstream s(dir / "bad.toml");
    s << "[time]\ndensity_scale = 100\n[contact]\nmodulus = 1e8\n[sample]\npick = \"random\"\n"
         "count = 6\ninitial_fraction = 0.3\n[deposition]\ngravity = 0\n[compression]\n"
         "gravity = 0\ntarget_stress = 1e12\nmax_strain = 0.6\nstrain_rate = 40\n";
  }
  const auto out2 = dir / "res2.h5";
  EXPECT_EQ(oedometer(dir / "agg.h5", dir / "bad.toml", out2), 2);
  EXPECT_FALSE(std::filesystem::exists(out2));
  EXPECT_TRUE(std::filesystem::exists(dir / "res2.failed.h5"));
  // A typo in the scene: exit 2 before anything runs.
  {
    std::ofstream s(dir / "typo.toml");
    s << "[compression]\ntarget_stres = 1e6\n";
  }
  EXPECT_EQ(oedometer(dir / "agg.h5", dir / "typo.toml", dir / "x.h5"), 2);
  // Missing input or scene file: exit 2 (DESIGN.md: a missing input is a usage error), nothing
  // written.
  EXPECT_EQ(oedometer(dir / "none.h5", dir / "scene.toml", dir / "y.h5"), 2);
  EXPECT_EQ(oedometer(dir / "agg.h5", dir / "none.toml", dir / "y.h5"), 2);
  EXPECT_FALSE(std::filesystem::exists(dir / "y.h5"));
  EXPECT_FALSE(std::filesystem::exists(dir / "y.failed.h5"));
  // A supercritical time.step: exit 2 before settling, no state file.
  {
    std::ofstream s(dir / "step.toml");
    s << "[time]\nstep = 1e-3\n";
  }
  EXPECT_EQ(oedometer(dir / "agg.h5", dir / "step.toml", dir / "z.h5"), 2);
  EXPECT_FALSE(std::filesystem::exists(dir / "z.h5"));
  EXPECT_FALSE(std::filesystem::exists(dir / "z.failed.h5"));
}

}  // namespace
}  // namespace ct2dem::oedometer
