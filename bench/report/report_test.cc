// bench_report's aggregation on synthetic CSVs: parsing (quotes, comments, bad rows named by
// line), grouping into curves, the Markdown (every stage listed, a missing one said so, machine,
// threads and load for every figure) and the PNGs.

#include "bench/report/report.h"

#include <gtest/gtest.h>

#include <fstream>

#include "core/error.h"
#include "tests/support/test_support.h"

namespace ct2dem::bench_report {
namespace {

namespace fs = std::filesystem;

void Write(const fs::path& path, const std::string& text) {
  fs::create_directories(path.parent_path());
  std::ofstream(path) << text;
}

const std::string kTradeoff =
    std::string(kTradeoffHeader) + "\n" +
    "shape,ellipsoid_3_1_1,degree,12,rms_radial_error,0.004,1,0.20,cpu,1,3\n"
    "shape,ellipsoid_3_1_1,degree,4,rms_radial_error,0.03,1,0.05,cpu,1,3\n"
    "# a comment line\n"
    "shape,\"sphere, noisy\",degree,8,rms_radial_error,0.01,1,0.1,cpu,1,3\n"
    "dem,crush_sphere,dt_factor,0.5,strength_rel_error,0.02,1,12,wall,2,1\n"
    "dem,crush_sphere,dt_factor,0.25,strength_rel_error,0.01,1,24,wall,2,1\n";

TEST(BenchReportTest, SplitsQuotedFields) {
  EXPECT_EQ(SplitCsvLine("a,\"b, c\",\"d\"\"e\",,"),
            (std::vector<std::string>{"a", "b, c", "d\"e", "", ""}));
}

TEST(BenchReportTest, ReadsAndGroupsTradeoffRows) {
  testing::TempDir tmp;
  Write(tmp / "t.csv", kTradeoff);
  std::vector<TradeoffRow> rows = ReadTradeoffCsv(tmp / "t.csv");
  ASSERT_EQ(rows.size(), 5u);
  EXPECT_EQ(rows[2].case_name, "sphere, noisy");
  EXPECT_DOUBLE_EQ(rows[0].knob_value, 12);
  EXPECT_EQ(rows[3].threads, 2);

  std::vector<Curve> curves = GroupCurves(rows, {"imaging", "shape", "packing", "dem"});
  ASSERT_EQ(curves.size(), 3u);
  EXPECT_EQ(curves[0].stage, "shape");
  EXPECT_EQ(curves[0].case_name, "ellipsoid_3_1_1");
  ASSERT_EQ(curves[0].points.size(), 2u);
  EXPECT_DOUBLE_EQ(curves[0].points[0].knob_value, 4);  // sorted by knob
  EXPECT_EQ(curves[2].stage, "dem");
  EXPECT_EQ(curves[2].threads, (std::vector<int>{2}));
  // A stage not in the list comes after the listed ones.
  rows.push_back(rows[0]);
  rows.back().stage = "aardvark";
  curves = GroupCurves(rows, {"shape", "dem"});
  EXPECT_EQ(curves.back().stage, "aardvark");
}

TEST(BenchReportTest, BadCsvNamesFileAndLine) {
  testing::TempDir tmp;
  Write(tmp / "h.csv", "stage,case\nshape,x\n");
  try {
    ReadTradeoffCsv(tmp / "h.csv");
    FAIL();
  } catch (const InvalidArgument& e) {
    EXPECT_NE(std::string(e.what()).find("h.csv:1: header"), std::string::npos) << e.what();
  }
  Write(tmp / "n.csv",
        std::string(kTradeoffHeader) + "\nshape,c,degree,four,rms,0.1,1,0.2,cpu,1,3\n");
  try {
    ReadTradeoffCsv(tmp / "n.csv");
    FAIL();
  } catch (const InvalidArgument& e) {
    EXPECT_NE(std::string(e.what()).find("n.csv:2: column knob_value: 'four'"), std::string::npos)
        << e.what();
  }
  Write(tmp / "f.csv", std::string(kPeersHeader) + "\ndem,bed,ct2dem,1,steps\n");
  EXPECT_THROW(ReadPeersCsv(tmp / "f.csv"), InvalidArgument);
  Write(tmp / "e.csv", "");
  EXPECT_THROW(ReadPeersCsv(tmp / "e.csv"), InvalidArgument);
  EXPECT_THROW(ReadPeersCsv(tmp / "absent.csv"), IoError);
}

TEST(BenchReportTest, ReportHasEveryStageFigureTableAndMachine) {
  testing::TempDir tmp;
  Write(tmp / "t.csv", kTradeoff);
  Write(tmp / "p.csv", std::string(kPeersHeader) +
                           "\ndem,bed20k,ct2dem,1,ball_steps_per_s,4.4e6,1/s\n"
                           "dem,bed20k,lammps,1,ball_steps_per_s,3.5e6,1/s\n"
                           "dem,bed20k,lammps,1,peak_rss,120,MB\n");
  Write(tmp / "runs.csv",
        "stage,status,seconds,threads,load_before,load_after,detail\n"
        "imaging,missing,0,2,1.0 2.0 3.0,1.0 2.0 3.0,\"imaging_accuracy_table: no --tradeoff-csv "
        "option (exit 2)\"\n"
        "shape,ok,30,2,4.5 4.0 3.9,5.1 4.2 4.0,shape_bench --quick\n"
        "dem,ok,300,2,8.0 7.0 6.0,9.0 8.0 7.0,bench_dem --quick\n");
  Write(tmp / "machine.txt", "cpu=AMD EPYC test\ncores=2\nram=24 GiB\nos=Debian 12\n");
  ReportInputs in;
  in.machine = ReadMachine(tmp / "machine.txt");
  in.runs = ReadRunsCsv(tmp / "runs.csv");
  in.tradeoff = ReadTradeoffCsv(tmp / "t.csv");
  in.peers = ReadPeersCsv(tmp / "p.csv");
  in.png_dir = tmp / "bench" / "REPORT_files";
  in.report_dir = tmp / "bench";
  std::string md = BuildReport(in);

  for (const char* stage : {"## imaging", "## shape", "## packing", "## dem", "## oedometer"}) {
    EXPECT_NE(md.find(stage), std::string::npos) << stage << "\n" << md;
  }
  EXPECT_NE(md.find("**missing**: imaging_accuracy_table: no --tradeoff-csv option"),
            std::string::npos)
      << md;
  EXPECT_NE(md.find("![shape rms_radial_error](REPORT_files/shape_rms_radial_error.png)"),
            std::string::npos)
      << md;
  EXPECT_TRUE(fs::exists(in.png_dir / "shape_rms_radial_error.png"));
  EXPECT_TRUE(fs::exists(in.png_dir / "dem_strength_rel_error.png"));
  EXPECT_GT(fs::file_size(in.png_dir / "dem_strength_rel_error.png"), 1000u);
  // Machine, threads and load next to every figure.
  size_t figures = 0, machines = 0;
  for (size_t at = md.find("![", 0); at != std::string::npos; at = md.find("![", at + 1)) {
    ++figures;
  }
  for (size_t at = md.find("Machine: AMD EPYC test, 2 cores, 24 GiB RAM", 0);
       at != std::string::npos; at = md.find("Machine: AMD EPYC test", at + 1)) {
    ++machines;
  }
  EXPECT_EQ(figures, 2u);
  EXPECT_EQ(machines, 3u) << "two figures and one peer table";
  EXPECT_NE(md.find("threads: 2; time: wall; load average 8.0 7.0 6.0 → 9.0 8.0 7.0"),
            std::string::npos)
      << md;
  // Peers side by side: one column per code, a dash where a code has no value.
  EXPECT_NE(md.find("| metric | unit | ct2dem (1 thread) | lammps (1 thread) |"), std::string::npos)
      << md;
  EXPECT_NE(md.find("| ball_steps_per_s | 1/s | 4.4e+06 | 3.5e+06 |"), std::string::npos) << md;
  EXPECT_NE(md.find("| peak_rss | MB | – | 120 |"), std::string::npos) << md;
  // Rows in the table, sorted by the knob.
  EXPECT_LT(md.find("| ellipsoid_3_1_1 | degree | 4 |"),
            md.find("| ellipsoid_3_1_1 | degree | 12 |"));
  // The packing stage has no run and no rows: said so.
  size_t packing = md.find("## packing");
  EXPECT_NE(md.find("No run-time-against-error rows", packing), std::string::npos);
  EXPECT_NE(md.find("No peer comparison rows", packing), std::string::npos);
  EXPECT_EQ(md.find("No peer comparison rows", md.find("## dem")),
            md.find("No peer", md.find("## oedometer")))
      << "dem has peer rows";
}

TEST(BenchReportTest, SlugIsFileNameSafe) {
  EXPECT_EQ(Slug("dem/strength rel"), "dem_strength_rel");
  EXPECT_EQ(Slug("a  b__"), "a_b");
  EXPECT_EQ(Slug("///"), "x");
}

}  // namespace
}  // namespace ct2dem::bench_report
