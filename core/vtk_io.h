#pragma once
/// @file Writers of ParaView files (VTK XML): triangle meshes (.vtp), ball clouds with bonds
/// (.vtu) and time-series collections (.pvd). Every file is written under a temporary name and
/// renamed when complete. Library `ct2dem_vtkio` (links VTK privately).

#include <array>
#include <cstdint>
#include <filesystem>
#include <span>
#include <string>
#include <utility>
#include <vector>

namespace ct2dem::vtkio {

/// A named data array: `components` values per point (or per cell), row-major.
struct Field {
  std::string name;
  int components = 1;
  std::vector<double> values;
};

/// Writes triangles (vertex indices into `vertices`) as .vtp. `point_fields` have one tuple
/// per vertex, `cell_fields` one per face. Throws InvalidArgument on sizes that do not match,
/// IoError when the file cannot be written.
void WriteTriangleMesh(const std::filesystem::path& path,
                       const std::vector<std::array<double, 3>>& vertices,
                       const std::vector<std::array<int32_t, 3>>& faces,
                       const std::vector<Field>& point_fields = {},
                       const std::vector<Field>& cell_fields = {});

/// Writes balls as .vtu: one point and one VTK_VERTEX cell per ball (point array "radius" plus
/// `ball_fields`, one tuple per ball), and one VTK_LINE cell per entry of `lines` (bonds), whose
/// `line_fields` have one tuple per line (vertex cells get -1 in those arrays). In ParaView, use
/// the Point Gaussian representation with "radius" as the scale array.
void WriteBalls(const std::filesystem::path& path,
                const std::vector<std::array<double, 3>>& positions, std::span<const double> radii,
                const std::vector<Field>& ball_fields = {},
                const std::vector<std::array<uint32_t, 2>>& lines = {},
                const std::vector<Field>& line_fields = {});

/// Writes a .pvd collection: (time, file name relative to the .pvd's directory) pairs.
void WritePvd(const std::filesystem::path& path,
              const std::vector<std::pair<double, std::string>>& entries);

}  // namespace ct2dem::vtkio
