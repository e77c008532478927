#include "core/json.h"

#include <gtest/gtest.h>

#include <cmath>

#include "core/error.h"

namespace ct2dem {
namespace {

TEST(Json, DumpIsCanonicalWithSortedKeys) {
  Json a = Json::MakeObject();
  a["zeta"] = 1;
  a["alpha"] = Json(std::vector<double>{0.1, 2.0});
  a["mid"] = "text \"quoted\"\n";
  Json b = Json::MakeObject();
  b["mid"] = "text \"quoted\"\n";
  b["alpha"] = Json(std::vector<double>{0.1, 2.0});
  b["zeta"] = 1;
  EXPECT_EQ(a.Dump(), b.Dump());
  EXPECT_EQ(a.Dump(), R"({"alpha":[0.1,2.0],"mid":"text \"quoted\"\n","zeta":1})");
}

TEST(Json, RoundTripsThroughParse) {
  const std::string text =
      R"({"a":[1,-2,3.5e-7,true,false,null],"b":{"c":"µ\u00e9"},"d":-0.0,"e":1e300})";
  Json j = Json::Parse(text);
  EXPECT_EQ(j.Find("a")->as_array().size(), 6u);
  EXPECT_EQ(j.Find("b")->Find("c")->as_string(), "µé");
  EXPECT_DOUBLE_EQ(j.Find("e")->as_double(), 1e300);
  EXPECT_EQ(Json::Parse(j.Dump()), j);
  // Doubles are written in shortest round-trip form.
  EXPECT_EQ(Json(0.1 + 0.2).Dump(), "0.30000000000000004");
  EXPECT_EQ(Json(NAN).Dump(), "null");
}

TEST(Json, ParseErrorsGiveOffsets) {
  EXPECT_THROW(Json::Parse("{\"a\":}"), InvalidArgument);
  EXPECT_THROW(Json::Parse("[1,2"), InvalidArgument);
  EXPECT_THROW(Json::Parse("{} x"), InvalidArgument);
  try {
    Json::Parse("[1,,2]");
  } catch (const InvalidArgument& e) {
    EXPECT_NE(std::string(e.what()).find("offset 3"), std::string::npos) << e.what();
  }
}

}  // namespace
}  // namespace ct2dem
