#pragma once
/// @file Schema `ct2dem/shapes` (shapes.h5), written by ct2dem-shape, read by ct2dem-packing.
///
/// Layout (one row per fitted grain):
///   /grains/id                   uint32 [N]   grain id of labels.h5
///   /grains/degree               int32  [N]   SH degree used for this grain
///   /grains/centroid             double [N][3] m, world: origin of the grain frame
///   /grains/rotation             double [N][3][3] world_from_grain, row-major; columns are the
///                                principal axes, longest first: p_world = centroid + R · p_grain
///   /grains/fit_rms              double [N] m, RMS radial error of the SH fit at the samples
///   /grains/star_shaped          uint8  [N] 0 if some ray crossed the surface more than once
///   /grains/volume, area         double [N] m³, m² (quadrature of the SH surface)
///   /grains/equivalent_diameter  double [N] m
///   /grains/principal_lengths    double [N][3] m, a ≥ b ≥ c (extents along the principal axes)
///   /grains/sphericity, elongation (b/a), flatness (c/b), convexity (V/V_hull), roundness
///                                double [N] dimensionless
///   /sh/coefficients             double [N][(Lmax+1)²] r(θ,φ) in the grain frame (m), zero-padded
///                                beyond each grain's degree; attribute `degree` = Lmax
///   /meshes/vertices             double [V][3] m, in the GRAIN frame (add centroid, rotate by R
///                                for world positions)
///   /meshes/faces                int32  [F][3] vertex indices local to the grain, counter-
///                                clockwise seen from outside (outward normals)
///   /meshes/vertex_offset        uint64 [N+1] CSR: grain i owns vertices [off[i], off[i+1])
///   /meshes/face_offset          uint64 [N+1] CSR over faces

#include <array>
#include <cstdint>
#include <filesystem>
#include <string_view>
#include <vector>

#include "core/h5.h"
#include "core/provenance.h"

namespace ct2dem {

inline constexpr std::string_view kShapesSchema = "ct2dem/shapes";
inline constexpr SchemaVersion kShapesVersion{1, 0};

/// A closed triangle mesh (one grain).
struct TriangleMesh {
  std::vector<std::array<double, 3>> vertices;  ///< m
  std::vector<std::array<int32_t, 3>> faces;    ///< counter-clockwise from outside
};

/// One fitted grain.
struct ShapeRecord {
  uint32_t id = 0;
  int32_t degree = 0;
  std::array<double, 3> centroid{};
  std::array<double, 9> rotation{1, 0, 0, 0, 1, 0, 0, 0, 1};  ///< world_from_grain, row-major
  double fit_rms = 0;
  bool star_shaped = true;
  double volume = 0, area = 0, equivalent_diameter = 0;
  std::array<double, 3> principal_lengths{};  ///< a ≥ b ≥ c, m
  double sphericity = 0, elongation = 0, flatness = 0, convexity = 0, roundness = 0;
  std::vector<double> coefficients;  ///< (degree+1)² values
  TriangleMesh mesh;                 ///< grain frame
};

/// Writes /grains, /sh, /meshes for `grains` (in order).
void WriteShapes(h5::Group& root, const std::vector<ShapeRecord>& grains);
/// Writes only the /grains table of `grains` (every per-grain descriptor column, in
/// WriteShapes's order); throws Error if a grain's coefficient count does not match its
/// degree. WriteShapes and shape's parallel writer (shape/shapes_writer.h) both call it.
void WriteShapeGrainTable(h5::Group& root, const std::vector<ShapeRecord>& grains);
/// Reads every grain, or only those whose id is in `ids` (empty = all); throws InvalidArgument
/// naming the first id that is not in the file.
std::vector<ShapeRecord> ReadShapes(const h5::Group& root, const std::vector<uint32_t>& ids = {});
/// Opens a shapes file and checks its schema.
h5::File OpenShapesFile(const std::filesystem::path& path);

}  // namespace ct2dem
