#include "core/progress.h"

#include <gtest/gtest.h>

#include <thread>

#include "core/json.h"

namespace ct2dem {
namespace {

TEST(Progress, JsonLinesAreParseable) {
  std::vector<std::string> lines;
  {
    Progress p(ProgressMode::kJson, [&](std::string_view s) { lines.emplace_back(s); });
    p.Start("watershed", 10);
    for (int i = 0; i < 10; ++i) EXPECT_TRUE(p.Advance());
    p.End();
  }
  ASSERT_GE(lines.size(), 2u);
  Json first = Json::Parse(lines.front());
  Json last = Json::Parse(lines.back());
  EXPECT_EQ(first.Find("event")->as_string(), "start");
  EXPECT_EQ(last.Find("event")->as_string(), "end");
  EXPECT_EQ(last.Find("done")->as_int(), 10);
  EXPECT_EQ(last.Find("task")->as_string(), "watershed");
}

TEST(Progress, BarShowsPercentAndFinalTime) {
  std::string out;
  Progress p(ProgressMode::kBar, [&](std::string_view s) { out += s; });
  p.Start("fit", 4);
  std::this_thread::sleep_for(std::chrono::milliseconds(120));
  p.Advance(2);
  p.End();
  EXPECT_NE(out.find("50.0%"), std::string::npos) << out;
  EXPECT_NE(out.find("100.0%"), std::string::npos) << out;
  EXPECT_NE(out.find("in 00:00"), std::string::npos) << out;
}

TEST(Progress, PlainModeIsQuietBetweenIntervalsAndEndsWithDone) {
  std::string out;
  Progress p(ProgressMode::kPlain, [&](std::string_view s) { out += s; });
  p.Start("pack", 1000);
  for (int i = 0; i < 1000; ++i) p.Advance();
  p.End();
  EXPECT_EQ(out.find('\r'), std::string::npos);
  EXPECT_NE(out.find("pack: done 1000"), std::string::npos) << out;
}

TEST(Progress, CancelMakesAdvanceReturnFalse) {
  Progress p(ProgressMode::kNone);
  p.Start("long", 0);
  EXPECT_TRUE(p.Advance());
  RequestCancel();
  EXPECT_FALSE(p.Advance());
  EXPECT_FALSE(p.Update(0.5));
  ResetCancel();
  EXPECT_TRUE(p.Advance());
  p.End();
}

TEST(Progress, AdvanceIsThreadSafe) {
  std::string out;
  Progress p(ProgressMode::kJson, [&](std::string_view s) { out = s; });
  p.Start("parallel", 40000);
#pragma omp parallel for
  for (int i = 0; i < 40000; ++i) p.Advance();
  p.End();
  EXPECT_EQ(Json::Parse(out).Find("done")->as_int(), 40000);
}

}  // namespace
}  // namespace ct2dem
