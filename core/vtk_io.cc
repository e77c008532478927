#include "core/vtk_io.h"

#include <fmt/format.h>
#include <vtkCellArray.h>
#include <vtkCellData.h>
#include <vtkDoubleArray.h>
#include <vtkIdTypeArray.h>
#include <vtkNew.h>
#include <vtkPointData.h>
#include <vtkPoints.h>
#include <vtkPolyData.h>
#include <vtkUnsignedCharArray.h>
#include <vtkUnstructuredGrid.h>
#include <vtkXMLPolyDataWriter.h>
#include <vtkXMLUnstructuredGridWriter.h>

#include <fstream>

#include "core/atomic_file.h"
#include "core/error.h"

namespace ct2dem::vtkio {
namespace {

vtkNew<vtkDoubleArray> MakeArray(const Field& f, size_t tuples, size_t first = 0,
                                 size_t total = 0) {
  if (f.components < 1 || f.values.size() != tuples * static_cast<size_t>(f.components)) {
    throw InvalidArgument(fmt::format("vtk: field '{}' has {} values, expected {} × {}", f.name,
                                      f.values.size(), tuples, f.components));
  }
  if (total == 0) total = tuples;
  vtkNew<vtkDoubleArray> a;
  a->SetName(f.name.c_str());
  a->SetNumberOfComponents(f.components);
  a->SetNumberOfTuples(static_cast<vtkIdType>(total));
  for (size_t t = 0; t < total; ++t) {
    for (int c = 0; c < f.components; ++c) {
      const bool inside = t >= first && t < first + tuples;
      a->SetComponent(
          static_cast<vtkIdType>(t), c,
          inside
              ? f.values[(t - first) * static_cast<size_t>(f.components) + static_cast<size_t>(c)]
              : -1.0);
    }
  }
  return a;
}

template <typename Writer>
void WriteWith(Writer* writer, const std::filesystem::path& path) {
  AtomicFile out(path);
  writer->SetFileName(out.temp_path().c_str());
  writer->SetDataModeToAppended();
  writer->SetCompressorTypeToZLib();
  if (writer->Write() != 1) {
    throw IoError(fmt::format("{}: VTK writer failed", path.string()));
  }
  out.Commit();
}

}  // namespace

void WriteTriangleMesh(const std::filesystem::path& path,
                       const std::vector<std::array<double, 3>>& vertices,
                       const std::vector<std::array<int32_t, 3>>& faces,
                       const std::vector<Field>& point_fields,
                       const std::vector<Field>& cell_fields) {
  vtkNew<vtkPoints> points;
  points->SetDataTypeToDouble();
  points->SetNumberOfPoints(static_cast<vtkIdType>(vertices.size()));
  for (size_t i = 0; i < vertices.size(); ++i) {
    points->SetPoint(static_cast<vtkIdType>(i), vertices[i].data());
  }
  vtkNew<vtkCellArray> polys;
  for (const auto& f : faces) {
    for (int32_t v : f) {
      if (v < 0 || static_cast<size_t>(v) >= vertices.size()) {
        throw InvalidArgument(fmt::format("vtk: {}: face refers to vertex {} of {}", path.string(),
                                          v, vertices.size()));
      }
    }
    vtkIdType ids[3] = {f[0], f[1], f[2]};
    polys->InsertNextCell(3, ids);
  }
  vtkNew<vtkPolyData> poly;
  poly->SetPoints(points);
  poly->SetPolys(polys);
  for (const Field& f : point_fields) poly->GetPointData()->AddArray(MakeArray(f, vertices.size()));
  for (const Field& f : cell_fields) poly->GetCellData()->AddArray(MakeArray(f, faces.size()));
  vtkNew<vtkXMLPolyDataWriter> writer;
  writer->SetInputData(poly);
  WriteWith(writer.Get(), path);
}

void WriteBalls(const std::filesystem::path& path,
                const std::vector<std::array<double, 3>>& positions, std::span<const double> radii,
                const std::vector<Field>& ball_fields,
                const std::vector<std::array<uint32_t, 2>>& lines,
                const std::vector<Field>& line_fields) {
  const size_t n = positions.size();
  if (radii.size() != n) {
    throw InvalidArgument(
        fmt::format("vtk: {}: {} radii for {} balls", path.string(), radii.size(), n));
  }
  vtkNew<vtkPoints> points;
  points->SetDataTypeToDouble();
  points->SetNumberOfPoints(static_cast<vtkIdType>(n));
  for (size_t i = 0; i < n; ++i) points->SetPoint(static_cast<vtkIdType>(i), positions[i].data());
  vtkNew<vtkUnstructuredGrid> grid;
  grid->SetPoints(points);
  grid->Allocate(static_cast<vtkIdType>(n + lines.size()));
  for (size_t i = 0; i < n; ++i) {
    vtkIdType id = static_cast<vtkIdType>(i);
    grid->InsertNextCell(VTK_VERTEX, 1, &id);
  }
  for (const auto& l : lines) {
    if (l[0] >= n || l[1] >= n) {
      throw InvalidArgument(fmt::format("vtk: {}: line refers to ball {} of {}", path.string(),
                                        std::max(l[0], l[1]), n));
    }
    vtkIdType ids[2] = {l[0], l[1]};
    grid->InsertNextCell(VTK_LINE, 2, ids);
  }
  Field radius{"radius", 1, std::vector<double>(radii.begin(), radii.end())};
  grid->GetPointData()->AddArray(MakeArray(radius, n));
  grid->GetPointData()->SetActiveScalars("radius");
  for (const Field& f : ball_fields) grid->GetPointData()->AddArray(MakeArray(f, n));
  for (const Field& f : line_fields) {
    grid->GetCellData()->AddArray(MakeArray(f, lines.size(), n, n + lines.size()));
  }
  vtkNew<vtkXMLUnstructuredGridWriter> writer;
  writer->SetInputData(grid);
  WriteWith(writer.Get(), path);
}

void WritePvd(const std::filesystem::path& path,
              const std::vector<std::pair<double, std::string>>& entries) {
  AtomicFile out(path);
  {
    std::ofstream f(out.temp_path());
    if (!f) throw IoError(fmt::format("{}: cannot write", path.string()));
    f << "<?xml version=\"1.0\"?>\n"
      << "<VTKFile type=\"Collection\" version=\"0.1\" byte_order=\"LittleEndian\">\n"
      << "  <Collection>\n";
    for (const auto& [time, file] : entries) {
      f << fmt::format("    <DataSet timestep=\"{:.17g}\" group=\"\" part=\"0\" file=\"{}\"/>\n",
                       time, file);
    }
    f << "  </Collection>\n</VTKFile>\n";
    if (!f) throw IoError(fmt::format("{}: write failed", path.string()));
  }
  out.Commit();
}

}  // namespace ct2dem::vtkio
