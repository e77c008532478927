// Tests of the `ct2dem` driver against a fake stage executable (fake_stage.cc), so they need none
// of the real stages and run in seconds.

#include "pipeline/driver.h"

#include <fmt/format.h>
#include <gtest/gtest.h>
#include <sys/stat.h>

#include <fstream>
#include <map>
#include <set>
#include <sstream>

#include "core/agglomerates_schema.h"
#include "core/cli.h"
#include "core/error.h"
#include "core/h5.h"
#include "core/hash.h"
#include "core/provenance.h"
#include "core/shapes_schema.h"
#include "pipeline/cli.h"
#include "pipeline/config.h"
#include "tests/support/test_support.h"

namespace ct2dem::pipeline {
namespace {

namespace fs = std::filesystem;
using Start = std::pair<std::string, std::string>;

int Ct2dem(int argc, char** argv) { return RunMain("ct2dem", argc, argv, RunPipeline); }

std::string ReadText(const fs::path& path) {
  std::ifstream in(path, std::ios::binary);
  std::stringstream s;
  s << in.rdbuf();
  return s.str();
}

void WriteTextFile(const fs::path& path, const std::string& text) {
  fs::create_directories(path.parent_path());
  std::ofstream(path, std::ios::binary) << text;
}

int64_t MtimeNs(const fs::path& path) {
  struct stat st {};
  stat(path.c_str(), &st);
  return static_cast<int64_t>(st.st_mtim.tv_sec) * 1'000'000'000 + st.st_mtim.tv_nsec;
}

// Sets a file's mtime a few seconds later without changing its content.
void Touch(const fs::path& path) {
  fs::last_write_time(path, fs::last_write_time(path) + std::chrono::seconds(5));
}

struct Options {
  std::string packing_extra = "ratio = 10";
  std::string crush_grains = "[3, 17]";
  std::string shape_input = "\"imaging\"";
  std::string extra_jobs;
};

class DriverTest : public ::testing::Test {
 protected:
  void SetUp() override {
    bin_ = dir_ / "bin";
    fs::create_directories(bin_);
    for (const char* stage : {"phantom", "imaging", "shape", "packing", "dem"}) {
      fs::create_symlink(CT2DEM_FAKE_STAGE, bin_ / (std::string("ct2dem-") + stage));
    }
    log_ = dir_ / "fake.log";
    setenv("CT2DEM_FAKE_LOG", log_.c_str(), 1);
    WriteTextFile(dir_ / "scene.toml", "[crush]\nspeed = 0.01\n");
    toml_ = dir_ / "pipeline.toml";
  }
  void TearDown() override { unsetenv("CT2DEM_FAKE_LOG"); }

  void WritePipeline(const Options& o) {
    std::string die = (dir_ / "die.flag").string();
    std::string fail = (dir_ / "fail.flag").string();
    WriteTextFile(toml_, fmt::format(R"([pipeline]
report = "out/report.md"

[jobs.phantom]
stage = "phantom"
output = "out/phantom"
options = {{ grains = 30, seed = 3 }}

[jobs.imaging]
stage = "imaging"
input = "phantom"
output = "out/labels.h5"
options = {{ voxel-size = 1e-5 }}

[jobs.shape]
stage = "shape"
input = {}
output = "out/shapes.h5"
options = {{ degree = 4, fail-if = "{}" }}

[jobs.packing]
stage = "packing"
input = "shape"
output = "out/agglomerates.h5"
options = {{ {}, die-if = "{}", flag = true, off = false, list = [1, 2] }}

[jobs.crush]
stage = "dem"
command = "crush"
input = "packing"
files = {{ scene = "scene.toml" }}
grains = {}
output = "out/crush.h5"
{}
)",
                                     o.shape_input, fail, o.packing_extra, die, o.crush_grains,
                                     o.extra_jobs));
  }

  // Runs `ct2dem ARGS...` in-process; returns the exit code.
  int Run(std::vector<std::string> extra = {}) {
    std::vector<std::string> args{"ct2dem",    "run",         toml_.string(),
                                  "--bin-dir", bin_.string(), "-q"};
    args.insert(args.end(), extra.begin(), extra.end());
    return testing::CallWithArgs(Ct2dem, args);
  }

  // The driver's own report of the last run: job name → action.
  std::map<std::string, std::string> Actions() {
    Json j = Json::Parse(ReadText(dir_ / ".ct2dem" / "last_run.json"));
    std::map<std::string, std::string> out;
    for (const Json& job : j.Find("jobs")->as_array()) {
      out[job.Find("name")->as_string()] = job.Find("action")->as_string();
    }
    return out;
  }
  std::set<std::string> Ran() {
    std::set<std::string> out;
    for (const auto& [name, action] : Actions()) {
      if (action == "ran") out.insert(name);
    }
    return out;
  }

  // Stage starts recorded by the fake since `from` lines: (role, grains).
  std::vector<std::pair<std::string, std::string>> Starts(size_t from = 0) {
    std::vector<std::pair<std::string, std::string>> out;
    std::ifstream in(log_);
    std::string line;
    size_t k = 0;
    while (std::getline(in, line)) {
      Json j = Json::Parse(line);
      if (j.Find("event")->as_string() != "start") continue;
      if (k++ < from) continue;
      out.emplace_back(j.Find("role")->as_string(), j.Find("grains")->as_string());
    }
    return out;
  }

  fs::path Out(const std::string& name) const { return dir_ / "out" / name; }

  testing::TempDir tmp_;
  fs::path dir_ = tmp_.path();
  fs::path bin_, log_, toml_;
};

const std::set<std::string> kAll = {"phantom", "imaging", "shape", "packing", "crush"};

TEST_F(DriverTest, SecondRunWithNothingChangedRunsNoStage) {
  WritePipeline({});
  ASSERT_EQ(Run(), 0);
  EXPECT_EQ(Ran(), kAll);
  EXPECT_EQ(Starts().size(), 5u);
  std::map<fs::path, std::pair<int64_t, std::string>> before;
  for (const char* f : {"phantom/truth.h5", "phantom/slices/slice_0000.tif", "labels.h5",
                        "shapes.h5", "agglomerates.h5", "crush.h5"}) {
    before[Out(f)] = {MtimeNs(Out(f)), HashFile(Out(f))};
  }
  ASSERT_EQ(Run(), 0);
  EXPECT_TRUE(Ran().empty());
  for (const auto& [name, action] : Actions()) EXPECT_EQ(action, "up_to_date") << name;
  EXPECT_EQ(Starts().size(), 5u) << "no stage process may start";
  for (const auto& [path, stamp] : before) {
    EXPECT_EQ(MtimeNs(path), stamp.first) << path;
    EXPECT_EQ(HashFile(path), stamp.second) << path;
  }
  std::string report = ReadText(Out("report.md"));
  EXPECT_NE(report.find("| packing | packing | up_to_date | 0.0 |"), std::string::npos) << report;
  EXPECT_NE(report.find("| radius_sum |"), std::string::npos) << report;  // fake dem
  EXPECT_NE(report.find("- grains: 2"), std::string::npos) << report;     // shapes of grains 3, 17
  EXPECT_TRUE(fs::exists(dir_ / ".ct2dem" / "logs" / "packing.log"));
}

TEST_F(DriverTest, OptionChangeInPackingRerunsPackingAndDemOnly) {
  WritePipeline({});
  ASSERT_EQ(Run(), 0);
  Options changed;
  changed.packing_extra = "ratio = 12";
  WritePipeline(changed);
  // status explains why before anything runs.
  DriverOptions o;
  o.bin_dir = bin_;
  RunReport status = PipelineStatus(LoadPipeline(toml_), o);
  for (const JobOutcome& j : status.jobs) {
    if (j.name == "packing") {
      ASSERT_EQ(j.action, "stale");
      ASSERT_FALSE(j.reasons.empty());
      EXPECT_NE(j.reasons[0].find("option --ratio changed: 10 -> 12"), std::string::npos)
          << j.reasons[0];
    } else if (j.name == "crush") {
      EXPECT_EQ(j.action, "stale");
    } else {
      EXPECT_EQ(j.action, "up_to_date") << j.name;
    }
  }
  ASSERT_EQ(Run(), 0);
  EXPECT_EQ(Ran(), (std::set<std::string>{"packing", "crush"}));
}

TEST_F(DriverTest, TouchingWithoutChangingRerunsNothingButAnEditDoes) {
  WritePipeline({});
  ASSERT_EQ(Run(), 0);
  Touch(dir_ / "scene.toml");
  Touch(Out("labels.h5"));
  Touch(Out("phantom/slices/slice_0000.tif"));
  ASSERT_EQ(Run(), 0);
  EXPECT_TRUE(Ran().empty());
  WriteTextFile(dir_ / "scene.toml", "[crush]\nspeed = 0.02\n");
  ASSERT_EQ(Run(), 0);
  EXPECT_EQ(Ran(), (std::set<std::string>{"crush"}));
}

TEST_F(DriverTest, KilledStageLeavesNoOutputAndTheNextRunResumes) {
  WritePipeline({});
  WriteTextFile(dir_ / "die.flag", "");
  EXPECT_EQ(Run(), 1);
  std::map<std::string, std::string> a = Actions();
  EXPECT_EQ(a["packing"], "failed");
  EXPECT_EQ(a["crush"], "not_run");
  EXPECT_EQ(a["shape"], "ran");
  EXPECT_FALSE(fs::exists(Out("agglomerates.h5")));
  // Packing runs for grains 3 and 17 only, into a shard that is then merged.
  fs::path shards = dir_ / ".ct2dem" / "shards" / "packing";
  bool temp_left = false;
  for (const std::string& f : testing::ListFiles(shards)) temp_left |= f.find(".tmp-") != f.npos;
  EXPECT_TRUE(temp_left) << "the fake stage is killed while writing; its temporary file stays";
  fs::remove(dir_ / "die.flag");
  size_t starts = Starts().size();
  ASSERT_EQ(Run(), 0);
  EXPECT_EQ(Ran(), (std::set<std::string>{"packing", "crush"}));
  std::vector<std::pair<std::string, std::string>> now = Starts(starts);
  ASSERT_EQ(now.size(), 2u);
  EXPECT_EQ(now[0].first, "packing");
  for (const std::string& f : testing::ListFiles(shards)) {
    EXPECT_EQ(f.find(".tmp-"), f.npos) << "stale temporary file not removed: " << f;
  }
  // The merged output of the per-grain shard is the packing stage's data, merged by the driver.
  std::string producer = ReadProvenance(h5::File::Open(Out("agglomerates.h5"))).producer;
  EXPECT_EQ(producer.rfind("ct2dem-packing ", 0), 0u) << producer;
  EXPECT_NE(producer.find("; shards merged by ct2dem merge "), std::string::npos) << producer;
}

TEST_F(DriverTest, FailedStageExitsOneAndNamesTheLog) {
  WritePipeline({});
  WriteTextFile(dir_ / "fail.flag", "");
  EXPECT_EQ(Run(), 1);
  EXPECT_EQ(Actions()["shape"], "failed");
  std::string log = ReadText(dir_ / ".ct2dem" / "logs" / "shape.log");
  EXPECT_NE(log.find("told to fail"), std::string::npos) << log;
  EXPECT_NE(log.find("$ "), std::string::npos) << "the log starts with the command";
}

TEST_F(DriverTest, CorruptIntermediateIsDetectedAndRebuilt) {
  WritePipeline({});
  ASSERT_EQ(Run(), 0);
  WriteTextFile(Out("shapes.h5"), "this is not HDF5");
  DriverOptions o;
  o.bin_dir = bin_;
  RunReport status = PipelineStatus(LoadPipeline(toml_), o);
  for (const JobOutcome& j : status.jobs) {
    if (j.name != "shape") continue;
    EXPECT_EQ(j.action, "stale");
    ASSERT_FALSE(j.reasons.empty());
    EXPECT_NE(j.reasons[0].find("not a readable ct2dem file"), std::string::npos) << j.reasons[0];
  }
  ASSERT_EQ(Run(), 0);
  std::set<std::string> ran = Ran();
  EXPECT_TRUE(ran.count("shape"));
  EXPECT_FALSE(ran.count("imaging"));
  EXPECT_FALSE(ran.count("phantom"));
  // Wrong schema: a labels file copied over the shapes file.
  fs::copy_file(Out("labels.h5"), Out("shapes.h5"), fs::copy_options::overwrite_existing);
  ASSERT_EQ(Run(), 0);
  EXPECT_TRUE(Ran().count("shape"));
  h5::File shapes = OpenShapesFile(Out("shapes.h5"));  // throws if not rebuilt
}

TEST_F(DriverTest, CorruptSourceInputIsRefusedWithItsLine) {
  WriteTextFile(dir_ / "bad.h5", "garbage");
  Options bad;
  bad.shape_input = "\"bad.h5\"";
  WritePipeline(bad);
  DriverOptions o;
  o.bin_dir = bin_;
  Pipeline p = LoadPipeline(toml_);
  try {
    RunPipelineJobs(p, o);
    FAIL() << "expected a refusal";
  } catch (const SchemaError& e) {
    std::string m = e.what();
    EXPECT_NE(m.find("pipeline.toml:17:"), std::string::npos) << m;
    EXPECT_NE(m.find("cannot be rebuilt"), std::string::npos) << m;
  }
}

// Loads `text` as a pipeline and returns the error message ("" if it loads).
std::string LoadError(const fs::path& dir, const std::string& text) {
  fs::path file = dir / "bad.toml";
  WriteTextFile(file, text);
  try {
    LoadPipeline(file);
  } catch (const InvalidArgument& e) {
    return e.what();
  }
  return "";
}

TEST_F(DriverTest, BadPipelineFilesNameTheLine) {
  std::string m = LoadError(dir_, "[jobs.a]\nstage = \"phantom\"\noutput = \"x\"\ncolour = 3\n");
  EXPECT_NE(m.find("bad.toml:4:"), std::string::npos) << m;
  EXPECT_NE(m.find("unknown key 'jobs.a.colour'"), std::string::npos) << m;

  m = LoadError(dir_,
                "[jobs.a]\nstage = \"shape\"\ninput = \"b\"\noutput = \"a.h5\"\n\n"
                "[jobs.b]\nstage = \"packing\"\ninput = \"a\"\noutput = \"b.h5\"\n");
  EXPECT_NE(m.find("cycle in the job graph"), std::string::npos) << m;
  EXPECT_NE(m.find("bad.toml:1"), std::string::npos) << m;
  EXPECT_NE(m.find("bad.toml:6"), std::string::npos) << m;

  m = LoadError(dir_, "[jobs.a]\nstage = \"sculpt\"\noutput = \"x\"\n");
  EXPECT_NE(m.find("bad.toml:2:"), std::string::npos) << m;

  m = LoadError(dir_, "[jobs.a]\nstage = \"phantom\"\noutput = \"x\"\noptions = { seed = 1 \n");
  EXPECT_NE(m.find("bad.toml:4:"), std::string::npos) << m;

  m = LoadError(dir_, "[jobs.a]\nstage = \"dem\"\ninput = \"x.h5\"\noutput = \"y\"\n");
  EXPECT_NE(m.find("command"), std::string::npos) << m;

  // A missing executable names the line of its stage.
  WritePipeline({});
  fs::remove(bin_ / "ct2dem-dem");
  DriverOptions o;
  o.bin_dir = bin_;
  try {
    RunPipelineJobs(LoadPipeline(toml_), o);
    FAIL() << "expected an error";
  } catch (const InvalidArgument& e) {
    m = e.what();
  }
  EXPECT_NE(m.find("pipeline.toml:28:"), std::string::npos) << m;
  EXPECT_NE(m.find("ct2dem-dem"), std::string::npos) << m;
  EXPECT_EQ(Run(), 2);

  // A missing source input names the line of its `input`.
  fs::create_symlink(CT2DEM_FAKE_STAGE, bin_ / "ct2dem-dem");
  Options missing;
  missing.shape_input = "\"nothere.h5\"";
  WritePipeline(missing);
  try {
    RunPipelineJobs(LoadPipeline(toml_), o);
    FAIL() << "expected an error";
  } catch (const InvalidArgument& e) {
    m = e.what();
  }
  EXPECT_NE(m.find("pipeline.toml:17:"), std::string::npos) << m;
  EXPECT_NE(m.find("does not exist"), std::string::npos) << m;
  EXPECT_EQ(Run(), 2);
}

// What a user sees on stderr: one "ct2dem: " prefix, then FILE:LINE (no "ct2dem: pipeline:" or
// "ct2dem: ct2dem:"), exit 2, for an unknown key, a cycle and a missing executable.
TEST_F(DriverTest, ErrorsOnTheCommandLineHaveOnePrefixAndTheLine) {
  fs::path exe = testing::BinDir() / "ct2dem";
  ASSERT_TRUE(fs::exists(exe)) << exe;
  auto first_line = [&](const std::string& args) {
    testing::CommandResult r = testing::RunCommand(fmt::format("'{}' {} -q", exe.string(), args));
    EXPECT_EQ(r.exit_code, 2) << r.output;
    return r.output.substr(0, r.output.find('\n'));
  };
  auto check = [&](const std::string& line, const std::string& where) {
    EXPECT_EQ(line.rfind("ct2dem: ", 0), 0u) << line;
    EXPECT_EQ(line.find("ct2dem: ct2dem:"), std::string::npos) << line;
    EXPECT_EQ(line.find("pipeline: "), std::string::npos) << line;
    EXPECT_NE(line.find(where), std::string::npos) << line;
  };
  WriteTextFile(dir_ / "unknown.toml",
                "[jobs.a]\nstage = \"phantom\"\noutput = \"x\"\ncolour = 3\n");
  check(first_line(fmt::format("status '{}'", (dir_ / "unknown.toml").string())),
        "unknown.toml:4: unknown key");
  WriteTextFile(dir_ / "cycle.toml",
                "[jobs.a]\nstage = \"shape\"\ninput = \"b\"\noutput = \"a.h5\"\n\n"
                "[jobs.b]\nstage = \"packing\"\ninput = \"a\"\noutput = \"b.h5\"\n");
  check(first_line(fmt::format("run '{}'", (dir_ / "cycle.toml").string())), "cycle.toml:");
  WritePipeline({});
  fs::remove(bin_ / "ct2dem-dem");
  check(first_line(fmt::format("run '{}' --bin-dir '{}'", toml_.string(), bin_.string())),
        "pipeline.toml:28: job 'crush': stage executable");
  check(first_line(fmt::format("status '{}'", (dir_ / "absent.toml").string())), "absent.toml");
}

TEST_F(DriverTest, OptionsArePassedGenerically) {
  WritePipeline({});
  ASSERT_EQ(Run(), 0);
  std::string log = ReadText(dir_ / ".ct2dem" / "logs" / "packing.log");
  EXPECT_NE(log.find(" --flag "), std::string::npos) << log;
  EXPECT_EQ(log.find("--off"), std::string::npos) << log;
  EXPECT_NE(log.find(" --list 1,2 "), std::string::npos) << log;
  EXPECT_NE(log.find(" --ratio 10 "), std::string::npos) << log;
  EXPECT_NE(log.find(" --grains 3,17 "), std::string::npos) << log;
  std::string crush = ReadText(dir_ / ".ct2dem" / "logs" / "crush.log");
  EXPECT_NE(crush.find("ct2dem-dem crush "), std::string::npos) << crush;
  EXPECT_NE(crush.find(" --scene "), std::string::npos) << crush;
}

TEST_F(DriverTest, GrowingSelectionComputesOnlyTheMissingGrains) {
  WritePipeline({});
  ASSERT_EQ(Run(), 0);
  std::vector<std::pair<std::string, std::string>> s = Starts();
  std::map<std::string, std::string> grains(s.begin(), s.end());
  EXPECT_EQ(grains["shape"], "3,17");
  EXPECT_EQ(grains["packing"], "3,17");
  {
    h5::File f = OpenShapesFile(Out("shapes.h5"));
    EXPECT_EQ(f.Read<uint32_t>("grains/id"), (std::vector<uint32_t>{3, 17}));
  }
  size_t n = s.size();
  Options grown;
  grown.crush_grains = "\"3,5,17\"";
  WritePipeline(grown);
  ASSERT_EQ(Run(), 0);
  std::vector<std::pair<std::string, std::string>> now = Starts(n);
  ASSERT_EQ(now.size(), 3u);
  EXPECT_EQ(now[0], Start("shape", "5"));
  EXPECT_EQ(now[1], Start("packing", "5"));
  EXPECT_EQ(now[2], Start("dem", "3,5,17"));
  {
    h5::File f = OpenShapesFile(Out("shapes.h5"));
    std::vector<ShapeRecord> shapes = ReadShapes(f);
    ASSERT_EQ(shapes.size(), 3u);
    EXPECT_EQ(shapes[1].id, 5u);
    h5::File a = OpenAgglomeratesFile(Out("agglomerates.h5"));
    std::vector<Agglomerate> aggs = ReadAgglomerates(a);
    ASSERT_EQ(aggs.size(), 3u);
    EXPECT_EQ(aggs[2].id, 17u);
    EXPECT_EQ(aggs[2].bonds.size(), 1u);
  }
  // Back to the first selection: shards are reused, only the merge and the DEM run.
  n += now.size();
  WritePipeline({});
  ASSERT_EQ(Run(), 0);
  now = Starts(n);
  ASSERT_EQ(now.size(), 1u);
  EXPECT_EQ(now[0].first, "dem");
  // Without the state file (e.g. the driver was killed before saving it), shards on disk are
  // adopted by their fingerprints: growing the selection still computes only the new grain.
  n += now.size();
  fs::remove(dir_ / ".ct2dem" / "state.json");
  Options more;
  more.crush_grains = "[3, 9, 17]";
  WritePipeline(more);
  ASSERT_EQ(Run(), 0);
  now = Starts(n);
  ASSERT_EQ(now.size(), 3u);
  EXPECT_EQ(now[0], Start("shape", "9"));
  EXPECT_EQ(now[1], Start("packing", "9"));
  WritePipeline({});
  ASSERT_EQ(Run(), 0);
  n = Starts().size();
  // A grain that is not in the labels is dropped with a warning, not passed on: the effective
  // selection is the previous one, so nothing runs.
  Options extra;
  extra.crush_grains = "[3, 17, 99]";
  WritePipeline(extra);
  ASSERT_EQ(Run(), 0);
  EXPECT_TRUE(Starts(n).empty());
  EXPECT_EQ(Actions()["crush"], "up_to_date");
}

TEST_F(DriverTest, ParallelRunGivesTheSameOutputsAndOverlaps) {
  std::string more = R"(
[jobs.crush2]
stage = "dem"
command = "oedometer"
input = "packing"
files = { scene = "scene.toml" }
output = "out/oedometer.h5"
options = { sleep = 0.6 }
)";
  Options o;
  o.crush_grains = "[3, 17]\noptions = { sleep = 0.6 }";
  o.extra_jobs = more;
  WritePipeline(o);
  ASSERT_EQ(Run({"-j", "1"}), 0);
  auto read = [&] {
    std::map<std::string, std::vector<double>> data;
    h5::File a = OpenAgglomeratesFile(Out("agglomerates.h5"));
    for (const Agglomerate& g : ReadAgglomerates(a)) data["radii"].push_back(g.radii[0]);
    for (const char* f : {"crush.h5", "oedometer.h5"}) {
      h5::File r = h5::File::Open(Out(f));
      data[f].push_back(r.OpenGroup("summary").Get<double>("radius_sum"));
      data[std::string(f) + "fp"].push_back(static_cast<double>(r.GetString("fingerprint").size()));
    }
    return data;
  };
  auto serial = read();
  ASSERT_EQ(testing::CallWithArgs(Ct2dem, {"ct2dem", "clean", toml_.string(), "-q"}), 0);
  EXPECT_FALSE(fs::exists(Out("crush.h5")));
  fs::remove(log_);
  ASSERT_EQ(Run({"-j", "2"}), 0);
  EXPECT_EQ(Ran().size(), 6u);
  EXPECT_EQ(read(), serial);
  // The two DEM jobs (0.6 s each) ran at the same time.
  std::map<std::string, std::pair<double, double>> span;
  std::ifstream in(log_);
  std::string line;
  while (std::getline(in, line)) {
    Json j = Json::Parse(line);
    if (j.Find("role")->as_string() != "dem") continue;
    auto& s = span[j.Find("output")->as_string()];
    (j.Find("event")->as_string() == "start" ? s.first : s.second) = j.Find("t")->as_double();
  }
  ASSERT_EQ(span.size(), 2u);
  auto a = span.begin()->second, b = span.rbegin()->second;
  EXPECT_LT(std::max(a.first, b.first), std::min(a.second, b.second)) << "no overlap";
}

TEST_F(DriverTest, ForceDryRunGraphAndExport) {
  WritePipeline({});
  ASSERT_EQ(Run(), 0);
  size_t n = Starts().size();
  ASSERT_EQ(Run({"--force", "packing", "--dry-run"}), 0);
  EXPECT_EQ(Starts().size(), n) << "a dry run starts nothing";
  ASSERT_EQ(Run({"--force", "packing"}), 0);
  // The DEM reruns only if packing's new output differs (it may be byte-identical).
  std::set<std::string> ran = Ran();
  EXPECT_TRUE(ran.count("packing"));
  EXPECT_FALSE(ran.count("shape") || ran.count("imaging") || ran.count("phantom"));
  ASSERT_EQ(Run({"--force"}), 0);
  EXPECT_EQ(Ran(), kAll);
  fs::path dot = dir_ / "g.dot";
  ASSERT_EQ(testing::CallWithArgs(Ct2dem, {"ct2dem", "graph", toml_.string(), "-o", dot.string()}),
            0);
  std::string text = ReadText(dot);
  EXPECT_NE(text.find("\"shape\" -> \"packing\" [label=\"grains 3,17\"]"), std::string::npos)
      << text;
  fs::path mk = dir_ / "Makefile";
  ASSERT_EQ(testing::CallWithArgs(Ct2dem, {"ct2dem", "export", toml_.string(), "--bin-dir",
                                           bin_.string(), "-o", mk.string()}),
            0);
  text = ReadText(mk);
  EXPECT_NE(text.find("out/shapes.h5: out/labels.h5"), std::string::npos) << text;
  EXPECT_NE(text.find("--grains 3,17"), std::string::npos) << text;
}

TEST_F(DriverTest, MergeCommandJoinsShardFiles) {
  WritePipeline({});
  ASSERT_EQ(Run(), 0);
  std::vector<std::string> parts;
  for (int s = 0; s < 2; ++s) {
    fs::path part = dir_ / fmt::format("part{}.h5", s);
    testing::CommandResult r = testing::RunCommand(
        fmt::format("{} {} -o {} --shard {}/2", (bin_ / "ct2dem-shape").string(),
                    Out("labels.h5").string(), part.string(), s));
    ASSERT_EQ(r.exit_code, 0) << r.output;
    parts.push_back(part.string());
  }
  fs::path merged = dir_ / "merged.h5";
  ASSERT_EQ(testing::CallWithArgs(
                Ct2dem, {"ct2dem", "merge", "-o", merged.string(), parts[1], parts[0], "-q"}),
            0);
  h5::File f = OpenShapesFile(merged);
  std::vector<uint32_t> ids = f.Read<uint32_t>("grains/id");
  ASSERT_EQ(ids.size(), 30u);
  EXPECT_TRUE(std::is_sorted(ids.begin(), ids.end()));
  // The producer names the stage that computed the grains, then the merge step (not just
  // "ct2dem", which computed none of them).
  std::string producer = ReadProvenance(f).producer;
  EXPECT_EQ(producer.rfind("ct2dem-shape ", 0), 0u) << producer;
  EXPECT_NE(producer.find("; shards merged by ct2dem merge "), std::string::npos) << producer;
  // Snakefile export with shards: one rule per shard and a merge rule.
  Options o;
  o.extra_jobs = "";
  WritePipeline(o);
  std::string text = ReadText(toml_);
  text.replace(text.find("output = \"out/shapes.h5\""), 24,
               "output = \"out/shapes.h5\"\nshards = 2");
  WriteTextFile(toml_, text);
  fs::path snake = dir_ / "Snakefile";
  ASSERT_EQ(testing::CallWithArgs(Ct2dem, {"ct2dem", "export", toml_.string(), "--format",
                                           "snakemake", "-o", snake.string()}),
            0);
  text = ReadText(snake);
  EXPECT_NE(text.find("rule shape_shard1:"), std::string::npos) << text;
  EXPECT_NE(text.find("--shard 1/2"), std::string::npos) << text;
  EXPECT_NE(text.find(" merge -o "), std::string::npos) << text;
}

TEST(GrainSetTest, ParsesRangesAndFormats) {
  EXPECT_EQ(ParseGrainSet("3, 17,40-42,3", "x"), (GrainSet{3, 17, 40, 41, 42}));
  EXPECT_EQ(FormatGrainRanges({3, 17, 40, 41, 42}), "3,17,40-42");
  EXPECT_EQ(FormatGrainSet({3, 17}), "3,17");
  EXPECT_THROW(ParseGrainSet("5-2", "x"), InvalidArgument);
  EXPECT_THROW(ParseGrainSet("a", "x"), InvalidArgument);
}

}  // namespace
}  // namespace ct2dem::pipeline
