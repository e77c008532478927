// The `ct2dem` driver running the REAL stage executables (phantom, imaging, shape, packing,
// dem crush) on a tiny phantom: 64³ voxels, 12 grains, SH degree 4, ~4 balls per diameter, three
// short crushes. The fake-stage tests (tests/pipeline) check the driver's logic; these check that
// the real stages honour the contract it relies on (fingerprints in provenance, --grains,
// --shard, temporary outputs, schemas) and that `ct2dem export` gives a Makefile that really runs.
//
// The tests share one working directory (the phantom is the slowest step and is made once) and
// run in order in one process: ctest registers the binary as one test, not test by test.

#include <fmt/format.h>
#include <gtest/gtest.h>
#include <signal.h>
#include <sys/stat.h>
#include <unistd.h>

#include <chrono>
#include <fstream>
#include <future>
#include <map>
#include <set>
#include <sstream>
#include <thread>

#include "core/agglomerates_schema.h"
#include "core/error.h"
#include "core/h5.h"
#include "core/hash.h"
#include "core/labels_schema.h"
#include "core/provenance.h"
#include "core/results_schema.h"
#include "core/shapes_schema.h"
#include "pipeline/config.h"
#include "pipeline/driver.h"
#include "pipeline/graph.h"
#include "pipeline/report.h"
#include "tests/support/test_support.h"

namespace ct2dem::pipeline {
namespace {

namespace fs = std::filesystem;

fs::path WorkDir() { return testing::BinDir().parent_path() / "pipeline_integration_work"; }

void WriteTextFile(const fs::path& path, const std::string& text) {
  fs::create_directories(path.parent_path());
  std::ofstream(path, std::ios::binary) << text;
}

std::string ReadText(const fs::path& path) {
  std::ifstream in(path, std::ios::binary);
  std::stringstream s;
  s << in.rdbuf();
  return s.str();
}

int64_t MtimeNs(const fs::path& path) {
  struct stat st {};
  stat(path.c_str(), &st);
  return static_cast<int64_t>(st.st_mtim.tv_sec) * 1'000'000'000 + st.st_mtim.tv_nsec;
}

// Every regular file under `dir`: path → (mtime, content hash).
std::map<fs::path, std::pair<int64_t, std::string>> Snapshot(const fs::path& dir) {
  std::map<fs::path, std::pair<int64_t, std::string>> out;
  for (const auto& e : fs::recursive_directory_iterator(dir)) {
    if (e.is_regular_file()) out[e.path()] = {MtimeNs(e.path()), HashFile(e.path())};
  }
  return out;
}

// The crush scene: fast platens and a short stroke, so one crush is ~1 s of CPU.
std::string Scene(double max_strain) {
  return fmt::format(R"([crush]
platen_speed = 0.5
max_strain = {}
post_failure_strain = 0.02

[output]
series_interval = 50
vtk = false
plots = true
)",
                     max_strain);
}

// The pipeline. `imaging_input` lets the sharded copy read the main phantom's slices.
std::string PipelineText(int ratio, const std::string& imaging_input, int shards,
                         bool with_phantom) {
  std::string shard_line = shards > 0 ? fmt::format("shards = {}\n", shards) : std::string();
  std::string phantom = with_phantom ? R"([jobs.phantom]
stage = "phantom"
output = "out/phantom"
options = { size = 64, grains = 12, d50 = 16, min-solid-fraction = 0.3, truth-degree = 8, supersampling = 2, seed = 3 }

)"
                                     : "";
  return fmt::format(R"([pipeline]
report = "out/report.md"

{}[jobs.imaging]
stage = "imaging"
input = "{}"
output = "out/labels.h5"
options = {{ voxel-size = 1e-5 }}

[jobs.shape]
stage = "shape"
input = "imaging"
output = "out/shapes.h5"
options = {{ degree = 4, skip-bad = true, keep-border = true, mesh-level = 3 }}
{}
[jobs.packing]
stage = "packing"
input = "shape"
output = "out/agglomerates.h5"
options = {{ ratio = {}, seed = 3 }}
{}
[jobs.crush]
stage = "dem"
command = "crush"
input = "packing"
files = {{ scene = "scene.toml" }}
grains = "2,5,9"
output = "out/crush.h5"
options = {{ threads = 1 }}
)",
                     phantom, imaging_input, shard_line, ratio, shard_line);
}

std::map<std::string, std::string> Actions(const RunReport& r) {
  std::map<std::string, std::string> out;
  for (const JobOutcome& j : r.jobs) out[j.name] = j.action;
  return out;
}

std::set<std::string> Ran(const RunReport& r) {
  std::set<std::string> out;
  for (const JobOutcome& j : r.jobs) {
    if (j.action == "ran") out.insert(j.name);
  }
  return out;
}

int StageRuns(const RunReport& r) {
  int n = 0;
  for (const JobOutcome& j : r.jobs) n += j.stage_runs;
  return n;
}

std::string Describe(const RunReport& r) { return r.ToText(true); }

const std::set<std::string> kAll = {"phantom", "imaging", "shape", "packing", "crush"};

class PipelineRealTest : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    fs::remove_all(WorkDir());
    fs::create_directories(Main());
    WriteTextFile(Main() / "scene.toml", Scene(0.15));
    WriteTextFile(Main() / "pipeline.toml", PipelineText(4, "phantom", 0, true));
  }

  static fs::path Main() { return WorkDir() / "main"; }
  static fs::path Toml() { return Main() / "pipeline.toml"; }
  static fs::path Out(const std::string& name) { return Main() / "out" / name; }

  static DriverOptions Options() {
    DriverOptions o;
    o.bin_dir = testing::BinDir();
    return o;
  }

  // `ct2dem run` as the command does it: run, then write the report and last_run.json.
  static RunReport Run(const fs::path& toml, DriverOptions o = Options()) {
    Pipeline p = LoadPipeline(toml);
    RunReport r = RunPipelineJobs(p, o);
    WriteRunReport(p, r);
    return r;
  }

  static RunReport Status(const fs::path& toml) {
    return PipelineStatus(LoadPipeline(toml), Options());
  }

  // Brings the main pipeline up to date (each test starts from there, whatever ran before).
  static void UpToDate() {
    RunReport r = Run(Toml());
    ASSERT_TRUE(r.ok) << Describe(r);
  }
};

TEST_F(PipelineRealTest, FullRunThenSecondRunRunsNoStageAndTouchesNoOutput) {
  RunReport first = Run(Toml());
  ASSERT_TRUE(first.ok) << Describe(first);
  EXPECT_EQ(Ran(first), kAll);
  for (const char* f :
       {"phantom/truth.h5", "labels.h5", "shapes.h5", "agglomerates.h5", "crush.h5"}) {
    EXPECT_TRUE(fs::exists(Out(f))) << f;
  }
  // The crush pulled its three grains upstream: shape and packing computed those only.
  h5::File agg = OpenAgglomeratesFile(Out("agglomerates.h5"));
  std::vector<uint32_t> ids = agg.Read<uint32_t>("grains/id");
  EXPECT_EQ(ids, (std::vector<uint32_t>{2, 5, 9}));
  agg.Close();

  auto before = Snapshot(Main() / "out");
  RunReport second = Run(Toml());
  ASSERT_TRUE(second.ok) << Describe(second);
  for (const auto& [name, action] : Actions(second)) EXPECT_EQ(action, "up_to_date") << name;
  EXPECT_EQ(StageRuns(second), 0) << "no stage process may start";
  auto after = Snapshot(Main() / "out");
  for (const auto& [path, stamp] : before) {
    if (path.filename() == "report.md") continue;  // the report is rewritten by every run
    ASSERT_TRUE(after.count(path)) << path;
    EXPECT_EQ(after[path].first, stamp.first) << "mtime changed: " << path;
    EXPECT_EQ(after[path].second, stamp.second) << "content changed: " << path;
  }
  // The run report shows the stages' plots and the shape descriptors.
  std::string report = ReadText(Out("report.md"));
  EXPECT_NE(report.find("crush_weibull.png"), std::string::npos) << report;
  EXPECT_NE(report.find("crush_force.png"), std::string::npos) << report;
  EXPECT_NE(report.find("descriptors.png"), std::string::npos) << report;
}

TEST_F(PipelineRealTest, OptionChangeInPackingRerunsPackingAndDemOnly) {
  UpToDate();
  WriteTextFile(Toml(), PipelineText(5, "phantom", 0, true));
  RunReport status = Status(Toml());
  for (const JobOutcome& j : status.jobs) {
    bool stale = j.name == "packing" || j.name == "crush";
    EXPECT_EQ(j.action, stale ? "stale" : "up_to_date") << j.name;
    if (j.name == "packing") {
      ASSERT_FALSE(j.reasons.empty());
      EXPECT_NE(j.reasons[0].find("option --ratio changed: 4 -> 5"), std::string::npos)
          << j.reasons[0];
    }
  }
  RunReport r = Run(Toml());
  ASSERT_TRUE(r.ok) << Describe(r);
  EXPECT_EQ(Ran(r), (std::set<std::string>{"packing", "crush"})) << Describe(r);
  // Restore ratio 4 for the following tests (packing and dem run again).
  WriteTextFile(Toml(), PipelineText(4, "phantom", 0, true));
  r = Run(Toml());
  ASSERT_TRUE(r.ok) << Describe(r);
  EXPECT_EQ(Ran(r), (std::set<std::string>{"packing", "crush"})) << Describe(r);
}

TEST_F(PipelineRealTest, TouchingInputsWithoutChangingThemRerunsNothing) {
  UpToDate();
  auto touch = [](const fs::path& path) {
    fs::last_write_time(path, fs::last_write_time(path) + std::chrono::seconds(5));
  };
  touch(Main() / "scene.toml");
  touch(Out("phantom/slices/slice_0000.tif"));
  touch(Out("labels.h5"));
  touch(Out("agglomerates.h5"));
  RunReport r = Run(Toml());
  ASSERT_TRUE(r.ok) << Describe(r);
  EXPECT_TRUE(Ran(r).empty()) << Describe(r);
  EXPECT_EQ(StageRuns(r), 0);
}

// Finds a child of this process running `name` (the driver spawns stages directly), or 0.
pid_t FindChild(const std::string& name) {
  for (const auto& e : fs::directory_iterator("/proc")) {
    std::string pid_text = e.path().filename().string();
    if (pid_text.find_first_not_of("0123456789") != std::string::npos) continue;
    std::string stat = ReadText(e.path() / "stat");
    size_t open = stat.find('('), close = stat.rfind(')');
    if (open == std::string::npos || close == std::string::npos) continue;
    std::string comm = stat.substr(open + 1, close - open - 1);
    std::istringstream rest(stat.substr(close + 1));
    char state = 0;
    pid_t ppid = 0;
    rest >> state >> ppid;
    if (comm == name && ppid == getpid()) return static_cast<pid_t>(std::stoi(pid_text));
  }
  return 0;
}

TEST_F(PipelineRealTest, RealStageKilledMidwayIsRecoveredByTheNextRun) {
  UpToDate();
  WriteTextFile(Main() / "scene.toml", Scene(0.14));  // crush stale, nothing else
  auto running = std::async(std::launch::async, [] { return Run(Toml()); });
  pid_t dem = 0;
  auto deadline = std::chrono::steady_clock::now() + std::chrono::minutes(5);
  while (dem == 0 && std::chrono::steady_clock::now() < deadline &&
         running.wait_for(std::chrono::milliseconds(0)) != std::future_status::ready) {
    dem = FindChild("ct2dem-dem");
    if (dem == 0) std::this_thread::sleep_for(std::chrono::milliseconds(5));
  }
  ASSERT_NE(dem, 0) << "ct2dem-dem never seen running";
  std::this_thread::sleep_for(std::chrono::milliseconds(200));  // let it start stepping
  kill(dem, SIGKILL);
  RunReport killed = running.get();
  EXPECT_FALSE(killed.ok) << Describe(killed);
  EXPECT_EQ(Actions(killed)["crush"], "failed") << Describe(killed);

  // Nothing that looks valid for the new scene: crush is still stale, the rest up to date.
  RunReport status = Status(Toml());
  for (const JobOutcome& j : status.jobs) {
    EXPECT_EQ(j.action, j.name == "crush" ? "stale" : "up_to_date") << j.name;
  }
  RunReport resumed = Run(Toml());
  ASSERT_TRUE(resumed.ok) << Describe(resumed);
  EXPECT_EQ(Ran(resumed), (std::set<std::string>{"crush"})) << Describe(resumed);
  h5::File results = OpenResultsFile(Out("crush.h5"));  // a complete, readable file
  EXPECT_EQ(results.Read<uint32_t>("grains/id").size(), 3u);
  results.Close();
  for (const auto& e : fs::recursive_directory_iterator(Main() / "out")) {
    EXPECT_EQ(e.path().filename().string().find(".tmp"), std::string::npos)
        << "temporary file left: " << e.path();
  }
}

TEST_F(PipelineRealTest, CorruptIntermediateIsDetectedAndRebuilt) {
  UpToDate();
  // Truncate agglomerates.h5 to half its size: what a full disk or a copy cut short leaves.
  fs::path agg = Out("agglomerates.h5");
  fs::resize_file(agg, fs::file_size(agg) / 2);
  RunReport status = Status(Toml());
  for (const JobOutcome& j : status.jobs) {
    if (j.name == "packing") {
      EXPECT_EQ(j.action, "stale");
      ASSERT_FALSE(j.reasons.empty());
      EXPECT_NE(j.reasons[0].find("not a readable ct2dem file"), std::string::npos) << j.reasons[0];
    } else if (j.name != "crush") {
      EXPECT_EQ(j.action, "up_to_date") << j.name;
    }
  }
  RunReport r = Run(Toml());
  ASSERT_TRUE(r.ok) << Describe(r);
  std::set<std::string> ran = Ran(r);
  EXPECT_TRUE(ran.count("packing")) << Describe(r);
  EXPECT_FALSE(ran.count("shape") || ran.count("imaging") || ran.count("phantom")) << Describe(r);
  h5::File rebuilt = OpenAgglomeratesFile(agg);  // throws unless rebuilt
  EXPECT_EQ(rebuilt.Read<uint32_t>("grains/id").size(), 3u);
}

// Reads the agglomerates and crush results that must agree between two runs.
struct Outcome {
  std::vector<Agglomerate> agglomerates;
  std::vector<uint32_t> crushed_ids;
  std::vector<double> peak_force;
};

Outcome ReadOutcome(const fs::path& out) {
  Outcome o;
  h5::File agg = OpenAgglomeratesFile(out / "agglomerates.h5");
  o.agglomerates = ReadAgglomerates(agg);
  h5::File res = OpenResultsFile(out / "crush.h5");
  o.crushed_ids = res.Read<uint32_t>("grains/id");
  o.peak_force = res.Read<double>("grains/peak_force");
  return o;
}

TEST_F(PipelineRealTest, ExportedShardedMakefileGivesTheUnshardedResult) {
  UpToDate();
  // Unsharded reference and the sharded copy read the same slices (the main phantom's), so only
  // imaging, shape, packing and dem run again.
  std::string slices = (Out("phantom") / "slices").string();
  fs::path ref = WorkDir() / "unsharded", shard = WorkDir() / "sharded";
  for (const fs::path& d : {ref, shard}) {
    fs::remove_all(d);
    WriteTextFile(d / "scene.toml", Scene(0.14));
  }
  WriteTextFile(ref / "pipeline.toml", PipelineText(4, slices, 0, false));
  WriteTextFile(shard / "pipeline.toml", PipelineText(4, slices, 2, false));
  RunReport r = Run(ref / "pipeline.toml");
  ASSERT_TRUE(r.ok) << Describe(r);

  std::string makefile =
      ExportWorkflow(LoadPipeline(shard / "pipeline.toml"), ExportFormat::kMake, testing::BinDir());
  WriteTextFile(shard / "Makefile", makefile);
  EXPECT_NE(makefile.find("--shard 1/2"), std::string::npos) << makefile;
  EXPECT_NE(makefile.find(" merge "), std::string::npos) << makefile;
  testing::CommandResult make =
      testing::RunCommand(fmt::format("make -C '{}' -j2 2>&1", shard.string()));
  ASSERT_EQ(make.exit_code, 0) << make.output << "\n" << makefile;
  for (const char* part : {"shapes.shard-0-of-2.h5", "shapes.shard-1-of-2.h5",
                           "agglomerates.shard-0-of-2.h5", "agglomerates.shard-1-of-2.h5"}) {
    EXPECT_TRUE(fs::exists(shard / "out" / part)) << part;
  }
  Outcome a = ReadOutcome(ref / "out"), b = ReadOutcome(shard / "out");
  ASSERT_EQ(a.agglomerates.size(), 3u);
  ASSERT_EQ(b.agglomerates.size(), a.agglomerates.size());
  for (size_t g = 0; g < a.agglomerates.size(); ++g) {
    const Agglomerate &x = a.agglomerates[g], &y = b.agglomerates[g];
    EXPECT_EQ(x.id, y.id);
    // Exact: the same grain with the same seed and options must give the same balls whichever
    // shard packs it (per-grain seeding), or shards would change results.
    EXPECT_EQ(x.radii, y.radii) << "grain " << x.id;
    EXPECT_EQ(x.positions, y.positions) << "grain " << x.id;
    EXPECT_EQ(x.bonds, y.bonds) << "grain " << x.id;
  }
  EXPECT_EQ(a.crushed_ids, b.crushed_ids);
  // Same agglomerates, same scene, one thread: the same crush, bit for bit.
  EXPECT_EQ(a.peak_force, b.peak_force);

  // A driver run of the same sharded file (the driver itself ignores `shards`, which is for
  // export) succeeds on top of the make-built outputs and gives the same crush.
  RunReport again = Run(shard / "pipeline.toml");
  ASSERT_TRUE(again.ok) << Describe(again);
  Outcome c = ReadOutcome(shard / "out");
  EXPECT_EQ(c.peak_force, a.peak_force);
}

TEST_F(PipelineRealTest, ExportCommandMakefileRunsWithMakeFAndMatchesTheDriver) {
  UpToDate();
  // The main pipeline, unsharded, reading the main phantom's slices, exported by the `ct2dem
  // export` command itself (not the library call) into a file outside the pipeline's folder and
  // run by `make -f FILE -C DIR`: the real stages run as make runs them (imaging, shape and
  // packing for the crushed grains only, then the crush), with no driver and no fingerprints.
  fs::path dir = WorkDir() / "make_f";
  fs::path mk = WorkDir() / "make_f.mk";
  fs::remove_all(dir);
  WriteTextFile(dir / "scene.toml", Scene(0.15));
  WriteTextFile(dir / "pipeline.toml",
                PipelineText(4, (Out("phantom") / "slices").string(), 0, false));
  testing::CommandResult exported = testing::RunCommand(fmt::format(
      "'{}' export '{}' --bin-dir '{}' -o '{}' 2>&1", (testing::BinDir() / "ct2dem").string(),
      (dir / "pipeline.toml").string(), testing::BinDir().string(), mk.string()));
  ASSERT_EQ(exported.exit_code, 0) << exported.output;
  const std::string makefile = ReadText(mk);
  testing::CommandResult make =
      testing::RunCommand(fmt::format("make -f '{}' -C '{}' -j2 2>&1", mk.string(), dir.string()));
  ASSERT_EQ(make.exit_code, 0) << make.output << "\n" << makefile;
  // Every output exists and opens with its schema reader (which checks schema and version).
  EXPECT_NO_THROW(OpenLabelsFile(dir / "out" / "labels.h5"));
  EXPECT_NO_THROW(OpenShapesFile(dir / "out" / "shapes.h5"));
  EXPECT_NO_THROW(OpenAgglomeratesFile(dir / "out" / "agglomerates.h5"));
  EXPECT_NO_THROW(OpenResultsFile(dir / "out" / "crush.h5"));
  EXPECT_EQ(
      ReadProvenance(h5::File::Open(dir / "out" / "crush.h5")).producer.rfind("ct2dem-dem ", 0),
      0u);
  // make itself sees everything up to date: `make -q` exits 0 and `make -n` would run nothing.
  testing::CommandResult q =
      testing::RunCommand(fmt::format("make -q -f '{}' -C '{}' 2>&1", mk.string(), dir.string()));
  EXPECT_EQ(q.exit_code, 0) << "make -q: still out of date\n" << q.output;
  testing::CommandResult n =
      testing::RunCommand(fmt::format("make -n -f '{}' -C '{}' 2>&1", mk.string(), dir.string()));
  EXPECT_EQ(n.output.find("ct2dem-"), std::string::npos) << n.output;
  // Same stages, options, seeds and thread counts as the driver's run of the main pipeline: the
  // same agglomerates and the same crush, bit for bit.
  Outcome a = ReadOutcome(Main() / "out"), b = ReadOutcome(dir / "out");
  ASSERT_EQ(a.agglomerates.size(), 3u);
  ASSERT_EQ(b.agglomerates.size(), a.agglomerates.size());
  for (size_t g = 0; g < a.agglomerates.size(); ++g) {
    EXPECT_EQ(a.agglomerates[g].id, b.agglomerates[g].id);
    EXPECT_EQ(a.agglomerates[g].radii, b.agglomerates[g].radii) << "grain " << a.agglomerates[g].id;
    EXPECT_EQ(a.agglomerates[g].positions, b.agglomerates[g].positions);
    EXPECT_EQ(a.agglomerates[g].bonds, b.agglomerates[g].bonds);
  }
  EXPECT_EQ(a.crushed_ids, b.crushed_ids);
  EXPECT_EQ(a.peak_force, b.peak_force);
}

}  // namespace
}  // namespace ct2dem::pipeline
