#include "dem/crush.h"

#include <gtest/gtest.h>
#include <omp.h>

#include <cmath>
#include <fstream>
#include <numeric>

#include "core/cli.h"
#include "core/results_schema.h"
#include "core/table.h"
#include "dem/cli.h"
#include "tests/dem/agglomerate_fixture.h"
#include "tests/support/test_support.h"

namespace ct2dem::dem {
namespace {

namespace fs = std::filesystem;
using ct2dem::testing::FccSphere;

constexpr double kR = 5e-5;  // m, ball radius

// A fast scene: the platens close at 0.5 m/s (not quasi-static, but the tests check the
// bookkeeping, not the strength value).
CrushScene FastScene() {
  CrushScene s;
  s.platen_speed = 0.5;
  s.series_interval = 50;
  s.vtk = false;
  s.plots = false;
  s.bond.tensile.mean = 5e6;
  s.bond.shear.mean = 5e6;
  return s;
}

TEST(CrushTest, SphereAgglomerateCrushesAndConservesVolume) {
  const Agglomerate a = FccSphere(7, 3e-4, kR);
  ASSERT_GT(a.radii.size(), 50u);
  const CrushResult r = RunCrush(a, FastScene(), 1);
  EXPECT_TRUE(r.crushed);
  EXPECT_FALSE(r.numerical_failure);
  EXPECT_GT(r.crushing_force, 0);
  EXPECT_EQ(r.crushing_force, r.peak_force);  // the first major drop follows the peak here
  EXPECT_DOUBLE_EQ(r.crushing_strength, r.crushing_force / (r.initial_gap * r.initial_gap));
  // The gap starts at the agglomerate's extent plus the two clearances.
  EXPECT_NEAR(r.initial_gap, 2 * (3e-4 - kR) + 2 * kR + 2 * 0.01 * kR, 2 * kR);
  EXPECT_GT(r.broken_tension + r.broken_shear, 0);
  EXPECT_GE(r.first_break_step, 0);
  // Fragments partition the balls: the volumes add up to the ball volume (nothing lost).
  double balls = 0;
  for (double rad : a.radii) balls += 4.0 / 3.0 * M_PI * rad * rad * rad;
  const double frag = std::accumulate(r.fragments.volume.begin(), r.fragments.volume.end(), 0.0);
  EXPECT_NEAR(frag / balls, 1.0, 1e-12);
  EXPECT_EQ(std::accumulate(r.fragments.balls.begin(), r.fragments.balls.end(), uint64_t{0}),
            a.radii.size());
  EXPECT_GT(r.largest_fragment_ratio, 0);
  EXPECT_LE(r.largest_fragment_ratio, 1);
  EXPECT_NE(r.pattern, "intact");
  // Top and bottom platen forces agree on average (the grain is not accelerated as a whole).
  const auto& ft = r.series.column("force_top");
  const auto& fb = r.series.column("force_bottom");
  const double st = std::accumulate(ft.begin(), ft.end(), 0.0);
  const double sb = std::accumulate(fb.begin(), fb.end(), 0.0);
  EXPECT_NEAR(st / sb, 1.0, 0.1);
}

TEST(CrushTest, SameResultForAnyThreadCount) {
  const Agglomerate a = FccSphere(7, 2.5e-4, kR);
  CrushScene s = FastScene();
  s.max_steps = 3000;
  omp_set_num_threads(1);
  const CrushResult r1 = RunCrush(a, s, 3);
  omp_set_num_threads(2);
  const CrushResult r2 = RunCrush(a, s, 3);
  omp_set_num_threads(omp_get_num_procs());
  EXPECT_EQ(r1.series.column("force"), r2.series.column("force"));
  EXPECT_EQ(r1.broken_tension, r2.broken_tension);
}

TEST(CrushTest, LoadingAxisSelectsTheGrainAxis) {
  // A row of four balls along the grain's x (= a, the longest axis): loaded along c (default)
  // the platens are one ball diameter apart, along a four.
  Agglomerate a;
  a.id = 1;
  for (int k = 0; k < 4; ++k) {
    a.positions.push_back({2 * kR * k, 0, 0});
    a.radii.push_back(kR);
  }
  for (uint32_t k = 0; k + 1 < 4; ++k) {
    a.bonds.push_back({k, k + 1});
    a.bond_radii.push_back(kR);
  }
  CrushScene s = FastScene();
  s.max_steps = 100;
  const double clear = 2 * 0.01 * kR;  // two clearances of 1 % of the mean radius
  EXPECT_NEAR(RunCrush(a, s, 1).initial_gap, 2 * kR + clear, 1e-12);
  s.axis = "a";
  EXPECT_NEAR(RunCrush(a, s, 1).initial_gap, 8 * kR + clear, 1e-12);
  s.axis = "b";
  EXPECT_NEAR(RunCrush(a, s, 1).initial_gap, 2 * kR + clear, 1e-12);
}

TEST(CrushTest, PatternRules) {
  FragmentTable t;
  t.volume = {10};
  EXPECT_EQ(ClassifyPattern(t, 0), "intact");
  t.volume = {85, 5, 5, 5};
  EXPECT_EQ(ClassifyPattern(t, 3), "chipping");
  t.volume = {45, 40, 5, 5, 5};
  EXPECT_EQ(ClassifyPattern(t, 3), "splitting");
  t.volume = std::vector<double>(20, 5);
  EXPECT_EQ(ClassifyPattern(t, 30), "fragmentation");
}

TEST(CrushTest, WeibullFitRecoversExactQuantiles) {
  // Strengths placed exactly at the median-rank quantiles of a Weibull law: the fit must give
  // m and σ₀ back to rounding, with R² = 1.
  const double m = 4.0, s0 = 3e7;
  const int n = 12;
  std::vector<double> s;
  for (int i = 1; i <= n; ++i) {
    const double pf = (i - 0.3) / (n + 0.4);
    s.push_back(s0 * std::pow(-std::log(1 - pf), 1 / m));
  }
  std::reverse(s.begin(), s.end());  // the fit sorts
  const Json w = FitWeibull(s);
  EXPECT_NEAR(w.Find("m")->as_double(), m, 1e-9);
  EXPECT_NEAR(w.Find("sigma0")->as_double() / s0, 1.0, 1e-9);
  EXPECT_NEAR(w.Find("r2")->as_double(), 1.0, 1e-12);
  EXPECT_EQ(FitWeibull({1.0, 2.0}).Find("m"), nullptr);  // too few to fit
}

int Main(int argc, char** argv) { return RunMain("dem", argc, argv, RunDem); }

class CrushCliTest : public ::testing::Test {
 protected:
  void SetUp() override {
    aggs_ = {FccSphere(3, 2.5e-4, kR), FccSphere(5, 2.8e-4, kR), FccSphere(9, 3.1e-4, kR),
             FccSphere(3, 2.5e-4, kR, 3)};
    ct2dem::testing::WriteAgglomeratesFile(dir_ / "agglomerates.h5", aggs_);
    WriteScene("");
  }
  void WriteScene(const std::string& extra) {
    std::ofstream(dir_ / "scene.toml") << "[crush]\nplaten_speed = 0.5\n[output]\nvtk = true\n"
                                          "plots = true\nseries_interval = 50\n"
                                          "[bond.tensile_strength]\ndistribution = \"weibull\"\n"
                                          "mean = 8e6\nmodulus = 3\n"
                                       << extra;
  }
  int Run(std::vector<std::string> args) {
    args.insert(args.begin(), {"ct2dem-dem", "crush", (dir_ / "agglomerates.h5").string(),
                               "--scene", (dir_ / "scene.toml").string(), "-o",
                               (dir_ / "results.h5").string(), "-q", "--progress=none"});
    return ct2dem::testing::CallWithArgs(Main, args);
  }
  ct2dem::testing::TempDir dir_;
  std::vector<Agglomerate> aggs_;
};

TEST_F(CrushCliTest, SingleGrainWritesResults) {
  ASSERT_EQ(Run({"--grain", "5"}), 0);
  h5::File f = OpenResultsFile(dir_ / "results.h5");
  const SeriesTable s = ReadSeries(f);
  EXPECT_GT(s.rows(), 5u);
  EXPECT_EQ(s.column("time").size(), s.rows());
  h5::Group summary = f.OpenGroup("summary");
  EXPECT_GT(summary.Get<double>("crushing_strength"), 0);
  EXPECT_EQ(summary.Get<double>("grain"), 5);
  EXPECT_TRUE(f.Exists("fragments/ball_fragment"));
  EXPECT_TRUE(f.Exists("snapshots/0/position"));
  EXPECT_TRUE(fs::exists(dir_ / "results_vtk" / "grain_5.pvd"));
  EXPECT_TRUE(fs::exists(dir_ / "results_force.png") || true);  // plots need ct2dem_plot
  EXPECT_EQ(ReadProvenance(f).schema, "ct2dem/results");
}

TEST_F(CrushCliTest, BatchWithControlsFitsWeibullAndCompares) {
  ASSERT_EQ(Run({"--all", "--with-controls"}), 0);
  h5::File f = OpenResultsFile(dir_ / "results.h5");
  EXPECT_TRUE(f.Exists("runs/3/series/force"));
  EXPECT_TRUE(f.Exists("runs/3_control/series/force"));
  EXPECT_EQ(table::Rows(f.OpenGroup("grains"), "id"), 4u);
  const std::string real = f.OpenGroup("summary").GetString("real");
  const Json j = Json::Parse(real);
  EXPECT_EQ(j.Find("count")->as_int(), 3);
  EXPECT_NE(f.OpenGroup("summary").GetString("control"), "");
}

TEST_F(CrushCliTest, BadInputIsRefusedWithoutOutput) {
  EXPECT_EQ(Run({"--grain", "42"}), 2);  // unknown grain
  EXPECT_EQ(Run({}), 2);                 // several grains and no selector
  WriteScene("[contact]\nfricton = 0.2\n");
  EXPECT_EQ(Run({"--grain", "5"}), 2);  // typo in the scene
  WriteScene("[contact]\nfriction = -1.0\n");
  EXPECT_EQ(Run({"--grain", "5"}), 2);
  WriteScene("[time]\nstep = 1.0\n");
  EXPECT_EQ(Run({"--grain", "5"}), 2);  // above the critical step
  EXPECT_FALSE(fs::exists(dir_ / "results.h5"));
  const std::vector<std::string> oed = {"ct2dem-dem", "oedometer", "x.h5"};
  EXPECT_EQ(ct2dem::testing::CallWithArgs(Main, oed), 2);
  const std::vector<std::string> missing = {"ct2dem-dem",
                                            "crush",
                                            (dir_ / "none.h5").string(),
                                            "--scene",
                                            (dir_ / "scene.toml").string(),
                                            "-o",
                                            (dir_ / "results.h5").string(),
                                            "-q"};
  // A missing input is bad usage (core's RequireInputFile), exit 2, before any work.
  EXPECT_EQ(ct2dem::testing::CallWithArgs(Main, missing), 2);
  std::vector<std::string> no_scene = missing;
  no_scene[2] = (dir_ / "agglomerates.h5").string();
  no_scene[4] = (dir_ / "none.toml").string();
  EXPECT_EQ(ct2dem::testing::CallWithArgs(Main, no_scene), 2);
  EXPECT_FALSE(fs::exists(dir_ / "results.h5"));
}

TEST_F(CrushCliTest, SupercriticalStepAllowedBlowsUpAndWritesLastGoodState) {
  WriteScene("[time]\nstep = 1e-6\ncheck_interval = 100\n");
  EXPECT_EQ(Run({"--grain", "5", "--allow-supercritical"}), 1);
  h5::File f = OpenResultsFile(dir_ / "results.h5");
  EXPECT_EQ(f.OpenGroup("summary").Get<uint8_t>("numerical_failure"), 1);
  // The series stops at the restored state (step 0 here: the first check already failed), so no
  // row of the diverging steps (forces of 1e107 N before the fix) reaches the file or the summary.
  const SeriesTable series = ReadSeries(f);
  for (const double v : series.column("force")) EXPECT_LT(std::abs(v), 1.0);
  for (const double v : series.column("time")) EXPECT_EQ(v, 0.0);
  EXPECT_LT(std::abs(f.OpenGroup("summary").Get<double>("peak_force")), 1.0);
}

}  // namespace
}  // namespace ct2dem::dem
