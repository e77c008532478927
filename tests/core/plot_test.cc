#include "core/plot.h"

#include <gtest/gtest.h>

#include <cmath>
#include <fstream>

#include "core/error.h"
#include "tests/support/test_support.h"

namespace ct2dem {
namespace {

TEST(Plot, WritesAPngWithLogAxes) {
  testing::TempDir dir;
  plot::Figure f;
  f.title = "e - log sigma";
  f.x_label = "vertical stress (Pa)";
  f.y_label = "void ratio";
  f.log_x = true;
  plot::Series s{"sample", {}, {}, plot::Style::kLineMarkers};
  for (int i = 0; i < 20; ++i) {
    s.x.push_back(1e4 * std::pow(10.0, i / 5.0));
    s.y.push_back(0.8 - 0.02 * i);
  }
  f.series.push_back(s);
  f.series.push_back({"with NaN", {1e4, NAN, 1e6}, {0.5, 0.6, 0.7}, plot::Style::kLine});
  plot::WritePng(dir / "e_logp.png", f);
  std::ifstream in(dir / "e_logp.png", std::ios::binary);
  char magic[8] = {};
  in.read(magic, 8);
  EXPECT_EQ(std::string(magic + 1, 3), "PNG");
  EXPECT_EQ(testing::ListFiles(dir.path()), std::vector<std::string>{"e_logp.png"});
}

TEST(Plot, RefusesMismatchedOrEmptySeries) {
  testing::TempDir dir;
  plot::Figure f;
  f.series.push_back({"bad", {1, 2}, {1}, plot::Style::kLine});
  EXPECT_THROW(plot::WritePng(dir / "a.png", f), InvalidArgument);
  f.series = {{"nothing positive", {-1, 0}, {1, 2}, plot::Style::kLine}};
  f.log_x = true;
  EXPECT_THROW(plot::WritePng(dir / "b.png", f), InvalidArgument);
  EXPECT_TRUE(testing::ListFiles(dir.path()).empty());
}

TEST(Plot, NiceTicksCoverTheRange) {
  auto t = plot::NiceTicks(0.13, 0.87, false, 6);
  ASSERT_GE(t.size(), 3u);
  EXPECT_GE(t.front(), 0.13 - 1e-12);
  EXPECT_LE(t.back(), 0.87 + 1e-12);
  auto l = plot::NiceTicks(3e3, 2e7, true, 6);
  EXPECT_EQ(l.front(), 1e4);
  EXPECT_EQ(l.back(), 1e7);
}

}  // namespace
}  // namespace ct2dem
