#include "core/vtk_io.h"

#include <gtest/gtest.h>

#include <fstream>
#include <sstream>

#include "core/error.h"
#include "tests/support/test_support.h"

namespace ct2dem {
namespace {

std::string ReadText(const std::filesystem::path& p) {
  std::ifstream in(p);
  std::stringstream s;
  s << in.rdbuf();
  return s.str();
}

TEST(VtkIo, WritesMeshBallsAndCollection) {
  testing::TempDir dir;
  vtkio::WriteTriangleMesh(dir / "m.vtp", {{0, 0, 0}, {1, 0, 0}, {0, 1, 0}}, {{0, 1, 2}}, {},
                           {{"grain", 1, {7.0}}});
  EXPECT_NE(ReadText(dir / "m.vtp").find("PolyData"), std::string::npos);
  vtkio::WriteBalls(dir / "b.vtu", {{0, 0, 0}, {1, 0, 0}}, std::vector<double>{0.5, 0.5},
                    {{"fragment", 1, {1, 2}}}, {{0, 1}}, {{"broken", 1, {0}}});
  const std::string vtu = ReadText(dir / "b.vtu");
  EXPECT_NE(vtu.find("UnstructuredGrid"), std::string::npos);
  EXPECT_NE(vtu.find("radius"), std::string::npos);
  vtkio::WritePvd(dir / "s.pvd", {{0.0, "b.vtu"}, {1e-3, "b.vtu"}});
  EXPECT_NE(ReadText(dir / "s.pvd").find("timestep=\"0.001\""), std::string::npos);
  EXPECT_EQ(testing::ListFiles(dir.path()), (std::vector<std::string>{"b.vtu", "m.vtp", "s.pvd"}));
  EXPECT_THROW(vtkio::WriteTriangleMesh(dir / "bad.vtp", {{0, 0, 0}}, {{0, 1, 2}}),
               InvalidArgument);
  EXPECT_FALSE(std::filesystem::exists(dir / "bad.vtp"));
}

}  // namespace
}  // namespace ct2dem
