#include "core/shapes_schema.h"

#include <fmt/format.h>

#include <algorithm>
#include <cmath>
#include <unordered_map>

#include "core/error.h"
#include "core/sh_basis.h"
#include "core/table.h"

namespace ct2dem {

void WriteShapeGrainTable(h5::Group& root, const std::vector<ShapeRecord>& grains) {
  const size_t n = grains.size();
  std::vector<uint32_t> id(n);
  std::vector<int32_t> degree(n);
  std::vector<std::array<double, 3>> centroid(n), lengths(n);
  std::vector<double> rotation(n * 9), fit(n), volume(n), area(n), eqd(n), sph(n), elong(n),
      flat(n), conv(n), round(n);
  std::vector<uint8_t> star(n);
  for (size_t i = 0; i < n; ++i) {
    const ShapeRecord& g = grains[i];
    if (g.coefficients.size() != static_cast<size_t>(sh::CoefficientCount(g.degree))) {
      throw Error(fmt::format("shapes: grain {} has {} coefficients for degree {}", g.id,
                              g.coefficients.size(), g.degree));
    }
    id[i] = g.id;
    degree[i] = g.degree;
    centroid[i] = g.centroid;
    lengths[i] = g.principal_lengths;
    std::copy(g.rotation.begin(), g.rotation.end(),
              rotation.begin() + static_cast<std::ptrdiff_t>(i * 9));
    fit[i] = g.fit_rms;
    star[i] = g.star_shaped ? 1 : 0;
    volume[i] = g.volume;
    area[i] = g.area;
    eqd[i] = g.equivalent_diameter;
    sph[i] = g.sphericity;
    elong[i] = g.elongation;
    flat[i] = g.flatness;
    conv[i] = g.convexity;
    round[i] = g.roundness;
  }
  h5::Group t = root.RequireGroup("grains");
  table::Write(t, "id", id);
  table::Write(t, "degree", degree);
  table::Write(t, "centroid", centroid);
  t.Write<double>("rotation", rotation, {n, 3, 3});
  table::Write(t, "fit_rms", fit);
  table::Write(t, "star_shaped", star);
  table::Write(t, "volume", volume);
  table::Write(t, "area", area);
  table::Write(t, "equivalent_diameter", eqd);
  table::Write(t, "principal_lengths", lengths);
  table::Write(t, "sphericity", sph);
  table::Write(t, "elongation", elong);
  table::Write(t, "flatness", flat);
  table::Write(t, "convexity", conv);
  table::Write(t, "roundness", round);
}

void WriteShapes(h5::Group& root, const std::vector<ShapeRecord>& grains) {
  const size_t n = grains.size();
  int max_degree = 0;
  for (const ShapeRecord& g : grains) max_degree = std::max(max_degree, g.degree);
  const size_t ncoef = static_cast<size_t>(sh::CoefficientCount(max_degree));
  WriteShapeGrainTable(root, grains);  // also checks every grain's coefficient count
  std::vector<double> coef(n * ncoef, 0.0);
  std::vector<uint64_t> voff(n + 1, 0), foff(n + 1, 0);
  for (size_t i = 0; i < n; ++i) {
    const ShapeRecord& g = grains[i];
    std::copy(g.coefficients.begin(), g.coefficients.end(),
              coef.begin() + static_cast<std::ptrdiff_t>(i * ncoef));
    voff[i + 1] = voff[i] + g.mesh.vertices.size();
    foff[i + 1] = foff[i] + g.mesh.faces.size();
  }
  std::vector<std::array<double, 3>> vertices;
  std::vector<std::array<int32_t, 3>> faces;
  vertices.reserve(voff[n]);
  faces.reserve(foff[n]);
  for (const ShapeRecord& g : grains) {
    vertices.insert(vertices.end(), g.mesh.vertices.begin(), g.mesh.vertices.end());
    faces.insert(faces.end(), g.mesh.faces.begin(), g.mesh.faces.end());
  }
  h5::Group s = root.RequireGroup("sh");
  h5::Dataset cds =
      s.Write<double>("coefficients", coef, {n, ncoef}, table::ColumnOptions(n * ncoef));
  cds.SetAttribute("degree", static_cast<int32_t>(max_degree));
  h5::Group m = root.RequireGroup("meshes");
  table::Write(m, "vertices", vertices, /*compress=*/false);
  table::Write(m, "faces", faces);
  table::Write(m, "vertex_offset", voff);
  table::Write(m, "face_offset", foff);
}

std::vector<ShapeRecord> ReadShapes(const h5::Group& root, const std::vector<uint32_t>& ids) {
  h5::Group t = root.OpenGroup("grains");
  const uint64_t n = table::Rows(t, "id");
  auto id = table::Read<uint32_t>(t, "id", n);
  std::vector<size_t> rows;
  if (ids.empty()) {
    for (size_t i = 0; i < n; ++i) rows.push_back(i);
  } else {
    std::unordered_map<uint32_t, size_t> row_of;
    for (size_t i = 0; i < n; ++i) row_of[id[i]] = i;
    for (uint32_t want : ids) {
      auto it = row_of.find(want);
      if (it == row_of.end()) {
        throw InvalidArgument(
            fmt::format("{}: grain {} is not in the file ({} grains)", root.file_path(), want, n));
      }
      rows.push_back(it->second);
    }
  }
  auto degree = table::Read<int32_t>(t, "degree", n);
  auto centroid = table::ReadArray<double, 3>(t, "centroid", n);
  auto rotation = t.ReadChecked<double>("rotation", {n, 3, 3});
  auto fit = table::Read<double>(t, "fit_rms", n);
  auto star = table::Read<uint8_t>(t, "star_shaped", n);
  auto volume = table::Read<double>(t, "volume", n);
  auto area = table::Read<double>(t, "area", n);
  auto eqd = table::Read<double>(t, "equivalent_diameter", n);
  auto lengths = table::ReadArray<double, 3>(t, "principal_lengths", n);
  auto sph = table::Read<double>(t, "sphericity", n);
  auto elong = table::Read<double>(t, "elongation", n);
  auto flat = table::Read<double>(t, "flatness", n);
  auto conv = table::Read<double>(t, "convexity", n);
  auto round = table::Read<double>(t, "roundness", n);
  h5::Dataset cds = root.OpenDataset("sh/coefficients");
  const int max_degree = cds.Get<int32_t>("degree");
  const uint64_t ncoef = static_cast<uint64_t>(sh::CoefficientCount(max_degree));
  h5::Group::CheckShape(cds, {n, ncoef});
  h5::Group m = root.OpenGroup("meshes");
  auto voff = table::Read<uint64_t>(m, "vertex_offset", n + 1);
  auto foff = table::Read<uint64_t>(m, "face_offset", n + 1);
  h5::Dataset vds = m.OpenDataset("vertices");
  h5::Dataset fds = m.OpenDataset("faces");
  h5::Group::CheckShape(vds, {voff[n], 3});
  h5::Group::CheckShape(fds, {foff[n], 3});
  std::vector<ShapeRecord> out;
  out.reserve(rows.size());
  for (size_t i : rows) {
    ShapeRecord g;
    g.id = id[i];
    g.degree = degree[i];
    if (g.degree < 0 || g.degree > max_degree) {
      throw SchemaError(fmt::format("{}: grain {} has degree {} outside 0..{}", root.file_path(),
                                    g.id, g.degree, max_degree));
    }
    g.centroid = centroid[i];
    std::copy_n(rotation.begin() + static_cast<std::ptrdiff_t>(i * 9), 9, g.rotation.begin());
    g.fit_rms = fit[i];
    g.star_shaped = star[i] != 0;
    g.volume = volume[i];
    g.area = area[i];
    g.equivalent_diameter = eqd[i];
    g.principal_lengths = lengths[i];
    g.sphericity = sph[i];
    g.elongation = elong[i];
    g.flatness = flat[i];
    g.convexity = conv[i];
    g.roundness = round[i];
    const uint64_t nc = static_cast<uint64_t>(sh::CoefficientCount(g.degree));
    g.coefficients.resize(nc);
    cds.ReadSlab<double>({i, 0}, {1, nc}, std::span<double>(g.coefficients));
    if (voff[i + 1] < voff[i] || foff[i + 1] < foff[i]) {
      throw SchemaError(
          fmt::format("{}: mesh offsets decrease at grain {}", root.file_path(), g.id));
    }
    const uint64_t nv = voff[i + 1] - voff[i], nf = foff[i + 1] - foff[i];
    g.mesh.vertices.resize(nv);
    g.mesh.faces.resize(nf);
    if (nv)
      vds.ReadSlab<double>({voff[i], 0}, {nv, 3},
                           std::span<double>(g.mesh.vertices[0].data(), nv * 3));
    if (nf)
      fds.ReadSlab<int32_t>({foff[i], 0}, {nf, 3},
                            std::span<int32_t>(g.mesh.faces[0].data(), nf * 3));
    for (const auto& f : g.mesh.faces) {
      for (int32_t v : f) {
        if (v < 0 || static_cast<uint64_t>(v) >= nv) {
          throw SchemaError(fmt::format("{}: grain {} face refers to vertex {} of {}",
                                        root.file_path(), g.id, v, nv));
        }
      }
    }
    out.push_back(std::move(g));
  }
  return out;
}

h5::File OpenShapesFile(const std::filesystem::path& path) {
  h5::File file = h5::File::Open(path);
  CheckSchema(file, kShapesSchema, kShapesVersion);
  return file;
}

}  // namespace ct2dem
