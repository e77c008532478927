#include "core/labels_schema.h"

#include <fmt/format.h>

#include <cmath>
#include <unordered_set>

#include "core/error.h"
#include "core/table.h"

namespace ct2dem {

void VolumeGeometry::Validate() const {
  for (int i = 0; i < 3; ++i) {
    if (!(std::isfinite(voxel_size[i]) && voxel_size[i] > 0)) {
      throw InvalidArgument(
          fmt::format("voxel size {} must be finite and > 0 (metres)", voxel_size[i]));
    }
    if (shape[i] == 0) throw InvalidArgument("volume has a zero dimension");
  }
}

void WriteVolumeGeometry(h5::Dataset& volume, const VolumeGeometry& g) {
  volume.SetAttribute("voxel_size", std::vector<double>(g.voxel_size.begin(), g.voxel_size.end()));
  volume.SetAttribute("origin", std::vector<double>(g.origin.begin(), g.origin.end()));
}

h5::Dataset CreateLabelVolume(h5::Group& root, const VolumeGeometry& g, std::string_view name) {
  g.Validate();
  h5::DatasetOptions options;
  options.chunk = {64, 64, 64};
  options.deflate = 4;
  h5::Dataset ds =
      root.CreateDataset<uint32_t>(name, {g.shape[0], g.shape[1], g.shape[2]}, options);
  WriteVolumeGeometry(ds, g);
  return ds;
}

VolumeGeometry ReadVolumeGeometry(const h5::Group& root, std::string_view name) {
  h5::Dataset ds = root.OpenDataset(name);
  h5::Dims d = ds.dims();
  if (d.size() != 3) {
    throw SchemaError(
        fmt::format("{}: expected a 3-D volume [z][y][x], got rank {}", ds.Where(), d.size()));
  }
  VolumeGeometry g;
  g.shape = {d[0], d[1], d[2]};
  std::vector<double> vs = ds.GetArray<double>("voxel_size");
  std::vector<double> origin = ds.GetArray<double>("origin");
  if (vs.size() != 3 || origin.size() != 3) {
    throw SchemaError(fmt::format("{}: voxel_size and origin must have 3 values", ds.Where()));
  }
  for (int i = 0; i < 3; ++i) {
    g.voxel_size[i] = vs[i];
    g.origin[i] = origin[i];
    if (!(std::isfinite(vs[i]) && vs[i] > 0)) {
      throw SchemaError(fmt::format("{}: voxel_size {} is not > 0", ds.Where(), vs[i]));
    }
  }
  return g;
}

void WriteGrainTable(h5::Group& root, const std::vector<GrainRecord>& grains) {
  const size_t n = grains.size();
  std::vector<uint32_t> id(n);
  std::vector<int64_t> count(n);
  std::vector<std::array<int64_t, 3>> bmin(n), bmax(n);
  std::vector<std::array<double, 3>> centroid(n);
  std::vector<double> eqd(n);
  std::vector<uint8_t> border(n);
  std::unordered_set<uint32_t> seen;
  for (size_t i = 0; i < n; ++i) {
    const GrainRecord& r = grains[i];
    if (!seen.insert(r.id).second) throw Error(fmt::format("grain id {} appears twice", r.id));
    id[i] = r.id;
    count[i] = r.voxel_count;
    bmin[i] = r.bbox_min;
    bmax[i] = r.bbox_max;
    centroid[i] = r.centroid;
    eqd[i] = r.equivalent_diameter;
    border[i] = r.touches_border ? 1 : 0;
  }
  h5::Group g = root.RequireGroup("grains");
  table::Write(g, "id", id);
  table::Write(g, "voxel_count", count);
  table::Write(g, "bbox_min", bmin);
  table::Write(g, "bbox_max", bmax);
  table::Write(g, "centroid", centroid);
  table::Write(g, "equivalent_diameter", eqd);
  table::Write(g, "touches_border", border);
}

std::vector<GrainRecord> ReadGrainTable(const h5::Group& root) {
  h5::Group g = root.OpenGroup("grains");
  const uint64_t n = table::Rows(g, "id");
  auto id = table::Read<uint32_t>(g, "id", n);
  auto count = table::Read<int64_t>(g, "voxel_count", n);
  auto bmin = table::ReadArray<int64_t, 3>(g, "bbox_min", n);
  auto bmax = table::ReadArray<int64_t, 3>(g, "bbox_max", n);
  auto centroid = table::ReadArray<double, 3>(g, "centroid", n);
  auto eqd = table::Read<double>(g, "equivalent_diameter", n);
  auto border = table::Read<uint8_t>(g, "touches_border", n);
  std::vector<GrainRecord> out(n);
  for (size_t i = 0; i < n; ++i) {
    out[i] = {id[i], count[i], bmin[i], bmax[i], centroid[i], eqd[i], border[i] != 0};
  }
  return out;
}

h5::File OpenLabelsFile(const std::filesystem::path& path) {
  h5::File file = h5::File::Open(path);
  CheckSchema(file, kLabelsSchema, kLabelsVersion);
  return file;
}

}  // namespace ct2dem
