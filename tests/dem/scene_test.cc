#include "dem/scene.h"

#include <gtest/gtest.h>

#include <string>

#include "core/error.h"

namespace ct2dem::dem {
namespace {

std::string ErrorOf(const std::string& text) {
  try {
    ParseCrushScene(text, "scene.toml");
  } catch (const InvalidArgument& e) {
    return e.what();
  }
  return "";
}

TEST(SceneTest, EmptySceneGivesTheDocumentedDefaults) {
  const CrushScene s = ParseCrushScene("", "scene.toml");
  EXPECT_EQ(s.contact.model, ContactModel::kLinear);
  EXPECT_EQ(s.contact.modulus, 1e9);
  EXPECT_EQ(s.contact.restitution, 0.5);
  EXPECT_EQ(s.density, 2650);
  EXPECT_EQ(s.engine.local_damping, 0.7);
  EXPECT_EQ(s.engine.safety_factor, 0.25);
  EXPECT_EQ(s.axis, "c");
  EXPECT_EQ(s.drop_fraction, 0.5);
  EXPECT_EQ(s.series_interval, 100);
}

TEST(SceneTest, SampleSceneParsesToTheDefaults) {
  // The sample documents every key with its default: it must parse, and to the defaults.
  const CrushScene s =
      LoadCrushScene(std::string(CT2DEM_TEST_SOURCE_DIR) + "/samples/crush_scene.toml");
  EXPECT_EQ(s.ToJson(), ParseCrushScene("").ToJson());
}

TEST(SceneTest, ValuesAreRead) {
  const CrushScene s = ParseCrushScene(R"(
[contact]
model = "hertz_mindlin"
modulus = 7e10
friction = 0.3
[bond.tensile_strength]
distribution = "weibull"
mean = 2e7
modulus = 5
[crush]
axis = "a"
platen_speed = 0.1
[gravity]
acceleration = [0, 0, -9.81]
)");
  EXPECT_EQ(s.contact.model, ContactModel::kHertzMindlin);
  EXPECT_EQ(s.contact.friction, 0.3);
  EXPECT_EQ(s.bond.tensile.kind, Strength::Kind::kWeibull);
  EXPECT_EQ(s.bond.tensile.modulus, 5);
  EXPECT_EQ(s.axis, "a");
  EXPECT_EQ(s.engine.gravity.z, -9.81);
}

TEST(SceneTest, UnknownKeyIsAnErrorNamingKeyAndLine) {
  const std::string msg = ErrorOf("[contact]\nfriction = 0.5\nfricton = 0.4\n");
  EXPECT_NE(msg.find("scene.toml:3"), std::string::npos) << msg;
  EXPECT_NE(msg.find("contact.fricton"), std::string::npos) << msg;
  EXPECT_NE(ErrorOf("[contakt]\nfriction = 0.5\n").find("contakt"), std::string::npos);
  EXPECT_NE(ErrorOf("[bond.tensile_strength]\nmaen = 1\n").find("bond.tensile_strength.maen"),
            std::string::npos);
}

TEST(SceneTest, BadValuesNameKeyAndValue) {
  EXPECT_NE(ErrorOf("[contact]\nfriction = -0.1\n").find("contact.friction = -0.1"),
            std::string::npos);
  EXPECT_NE(ErrorOf("[contact]\nmodulus = -5.0\n").find("contact.modulus = -5"), std::string::npos);
  EXPECT_NE(ErrorOf("[ball]\ndensity = 0.0\n").find("ball.density = 0"), std::string::npos);
  EXPECT_NE(ErrorOf("[bond]\nmodulus = 0.0\n").find("bond.modulus = 0"), std::string::npos);
  EXPECT_NE(ErrorOf("[contact]\nmodel = \"hooke\"\n").find("contact.model"), std::string::npos);
  EXPECT_NE(ErrorOf("[contact]\nfriction = \"high\"\n").find("must be a number"),
            std::string::npos);
  EXPECT_NE(ErrorOf("[crush]\naxis = \"q\"\n").find("crush.axis"), std::string::npos);
  EXPECT_NE(ErrorOf("[contact\n").find("scene.toml:1"), std::string::npos);
}

}  // namespace
}  // namespace ct2dem::dem
