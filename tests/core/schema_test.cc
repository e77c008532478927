#include <gtest/gtest.h>

#include "core/agglomerates_schema.h"
#include "core/error.h"
#include "core/labels_schema.h"
#include "core/shapes_schema.h"
#include "core/truth_schema.h"
#include "tests/support/test_support.h"

namespace ct2dem {
namespace {

using ::ct2dem::testing::TempDir;

TEST(LabelsSchema, GrainTableAndGeometryRoundTrip) {
  TempDir dir;
  VolumeGeometry g;
  g.shape = {4, 5, 6};
  g.voxel_size = {1e-5, 2e-5, 3e-5};
  g.origin = {0.1, 0.2, 0.3};
  std::vector<GrainRecord> grains = {{1, 10, {0, 0, 0}, {2, 2, 2}, {1, 2, 3}, 4e-5, false},
                                     {7, 99, {1, 2, 3}, {4, 4, 3}, {4, 5, 6}, 9e-5, true}};
  {
    h5::File f = h5::File::Create(dir / "labels.h5");
    h5::Dataset ds = CreateLabelVolume(f, g);
    std::vector<uint32_t> zero(g.voxel_count(), 0);
    ds.Write<uint32_t>(zero);
    WriteGrainTable(f, grains);
    f.Commit();
  }
  h5::File f = h5::File::Open(dir / "labels.h5");
  VolumeGeometry r = ReadVolumeGeometry(f);
  EXPECT_EQ(r.shape, g.shape);
  EXPECT_EQ(r.voxel_size, g.voxel_size);
  EXPECT_EQ(r.origin, g.origin);
  std::vector<GrainRecord> back = ReadGrainTable(f);
  ASSERT_EQ(back.size(), 2u);
  EXPECT_EQ(back[1].id, 7u);
  EXPECT_EQ(back[1].bbox_max, (std::array<int64_t, 3>{4, 4, 3}));
  EXPECT_TRUE(back[1].touches_border);
  EXPECT_THROW(OpenLabelsFile(dir / "labels.h5"), SchemaError);  // no provenance written
}

TEST(ShapesSchema, SelectedGrainsAndMeshesRoundTrip) {
  TempDir dir;
  std::vector<ShapeRecord> shapes(3);
  for (int i = 0; i < 3; ++i) {
    ShapeRecord& s = shapes[static_cast<size_t>(i)];
    s.id = static_cast<uint32_t>(10 + i);
    s.degree = i + 1;
    s.coefficients.assign(static_cast<size_t>((i + 2) * (i + 2)), 0.5 * i);
    s.mesh.vertices = {{0, 0, 0}, {1, 0, 0}, {0, 1, 0}, {0, 0, static_cast<double>(i)}};
    s.mesh.faces = {{0, 2, 1}, {0, 1, 3}, {0, 3, 2}, {1, 2, 3}};
    s.sphericity = 0.9 - 0.1 * i;
  }
  {
    h5::File f = h5::File::Create(dir / "shapes.h5");
    WriteShapes(f, shapes);
    f.Commit();
  }
  h5::File f = h5::File::Open(dir / "shapes.h5");
  auto back = ReadShapes(f, {12, 10});
  ASSERT_EQ(back.size(), 2u);
  EXPECT_EQ(back[0].id, 12u);
  EXPECT_EQ(back[0].coefficients.size(), 16u);
  EXPECT_DOUBLE_EQ(back[0].mesh.vertices[3][2], 2.0);
  EXPECT_DOUBLE_EQ(back[1].sphericity, 0.9);
  EXPECT_THROW(ReadShapes(f, {11, 99}), InvalidArgument);
}

TEST(AgglomeratesSchema, CsrOffsetsAndLocalBonds) {
  TempDir dir;
  std::vector<Agglomerate> aggs(2);
  aggs[0].id = 3;
  aggs[0].positions = {{0, 0, 0}, {1, 0, 0}};
  aggs[0].radii = {0.5, 0.5};
  aggs[0].bonds = {{0, 1}};
  aggs[0].bond_radii = {0.5};
  aggs[1].id = 3;
  aggs[1].control_of = 3;
  aggs[1].positions = {{0, 0, 0}, {1, 0, 0}, {2, 0, 0}};
  aggs[1].radii = {0.5, 0.5, 0.5};
  aggs[1].bonds = {{0, 1}, {1, 2}};
  aggs[1].bond_radii = {0.5, 0.5};
  {
    h5::File f = h5::File::Create(dir / "a.h5");
    WriteAgglomerates(f, aggs, 1.0);
    f.Commit();
  }
  h5::File f = h5::File::Open(dir / "a.h5");
  EXPECT_EQ(f.Read<uint32_t>("bonds/pairs"), (std::vector<uint32_t>{0, 1, 2, 3, 3, 4}));
  double lambda = 0;
  auto back = ReadAgglomerates(f, {3}, true, &lambda);
  ASSERT_EQ(back.size(), 2u);
  EXPECT_EQ(back[1].bonds[1], (std::array<uint32_t, 2>{1, 2}));
  EXPECT_EQ(lambda, 1.0);
  EXPECT_EQ(ReadAgglomerates(f, {3}, false).size(), 1u);
  EXPECT_THROW(ReadAgglomerates(f, {4}), InvalidArgument);
}

TEST(TruthSchema, PadsCoefficientsToLargestDegree) {
  TempDir dir;
  std::vector<TruthGrain> grains(2);
  grains[0].id = 1;
  grains[0].coefficients = {1.0};
  grains[1].id = 2;
  grains[1].coefficients = std::vector<double>(9, 2.0);
  {
    h5::File f = h5::File::Create(dir / "t.h5");
    WriteTruthGrains(f, grains);
    f.Commit();
  }
  int degree = -1;
  auto back = ReadTruthGrains(h5::File::Open(dir / "t.h5"), &degree);
  EXPECT_EQ(degree, 2);
  EXPECT_EQ(back[0].coefficients.size(), 9u);
  EXPECT_EQ(back[0].coefficients[1], 0.0);
}

}  // namespace
}  // namespace ct2dem
