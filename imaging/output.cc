#include "imaging/output.h"

#include <fmt/format.h>

#include <algorithm>
#include <fstream>

#include "core/atomic_file.h"
#include "core/error.h"

namespace ct2dem::imaging {
namespace fs = std::filesystem;

void WriteLabels(h5::Group& file, const SegmentResult& result) {
  const VolumeGeometry& g = result.geometry;
  h5::Dataset ds = CreateLabelVolume(file, g);
  const uint64_t plane = g.nx() * g.ny();
  for (uint64_t z = 0; z < g.nz(); z += 64) {
    const uint64_t dz = std::min<uint64_t>(64, g.nz() - z);
    ds.WriteSlab<uint32_t>({z, 0, 0}, {dz, g.ny(), g.nx()},
                           std::span<const uint32_t>(result.labels.data() + z * plane, dz * plane));
  }
  WriteRingAttributes(ds, result);
  WriteGrainTable(file, result.grains);
}

void WriteRingAttributes(h5::Object& labels, const SegmentResult& result) {
  labels.SetAttribute("ring_strength", result.ring_strength);
  labels.SetAttribute("ring_corrected", static_cast<uint8_t>(result.rings_corrected ? 1 : 0));
  labels.SetAttribute("rings_allowed", static_cast<uint8_t>(result.rings_allowed ? 1 : 0));
}

void WriteGray(h5::Group& file, const VolumeGeometry& g, const std::vector<float>& gray,
               float threshold, bool solid_is_bright) {
  h5::DatasetOptions options;
  options.chunk = {std::min<uint64_t>(64, g.nz()), std::min<uint64_t>(64, g.ny()),
                   std::min<uint64_t>(64, g.nx())};
  options.deflate = 1;
  h5::Dataset ds = file.CreateDataset<float>("gray", {g.nz(), g.ny(), g.nx()}, options);
  const uint64_t plane = g.nx() * g.ny();
  for (uint64_t z = 0; z < g.nz(); z += 64) {
    const uint64_t dz = std::min<uint64_t>(64, g.nz() - z);
    ds.WriteSlab<float>({z, 0, 0}, {dz, g.ny(), g.nx()},
                        std::span<const float>(gray.data() + z * plane, dz * plane));
  }
  WriteVolumeGeometry(ds, g);
  ds.SetAttribute("threshold", static_cast<double>(threshold));
  ds.SetAttribute("solid_is_bright", static_cast<uint8_t>(solid_is_bright ? 1 : 0));
}

void WriteXdmf(const fs::path& xdmf_path, const fs::path& h5_path, const VolumeGeometry& g,
               bool has_gray) {
  AtomicFile out(xdmf_path);
  {
    std::ofstream f(out.temp_path());
    if (!f) throw IoError(fmt::format("imaging: {}: cannot write", out.temp_path().string()));
    const std::string name = h5_path.filename().string();
    // Cells are voxels: the point grid has one more node per axis, its origin is the corner of
    // voxel 0 (half a voxel before its centre). XDMF orders ORIGIN_DXDYDZ as z, y, x.
    const std::string dims = fmt::format("{} {} {}", g.nz() + 1, g.ny() + 1, g.nx() + 1);
    const std::string cells = fmt::format("{} {} {}", g.nz(), g.ny(), g.nx());
    f << "<?xml version=\"1.0\" ?>\n"
      << "<Xdmf Version=\"3.0\">\n  <Domain>\n    <Grid Name=\"labels\" GridType=\"Uniform\">\n"
      << "      <Topology TopologyType=\"3DCoRectMesh\" Dimensions=\"" << dims << "\"/>\n"
      << "      <Geometry GeometryType=\"ORIGIN_DXDYDZ\">\n"
      << "        <DataItem Format=\"XML\" Dimensions=\"3\">"
      << fmt::format("{:.17g} {:.17g} {:.17g}", g.origin[2] - 0.5 * g.voxel_size[2],
                     g.origin[1] - 0.5 * g.voxel_size[1], g.origin[0] - 0.5 * g.voxel_size[0])
      << "</DataItem>\n"
      << "        <DataItem Format=\"XML\" Dimensions=\"3\">"
      << fmt::format("{:.17g} {:.17g} {:.17g}", g.voxel_size[2], g.voxel_size[1], g.voxel_size[0])
      << "</DataItem>\n      </Geometry>\n"
      << "      <Attribute Name=\"labels\" AttributeType=\"Scalar\" Center=\"Cell\">\n"
      << "        <DataItem Format=\"HDF\" NumberType=\"UInt\" Precision=\"4\" Dimensions=\""
      << cells << "\">" << name << ":/labels</DataItem>\n      </Attribute>\n";
    if (has_gray) {
      f << "      <Attribute Name=\"gray\" AttributeType=\"Scalar\" Center=\"Cell\">\n"
        << "        <DataItem Format=\"HDF\" NumberType=\"Float\" Precision=\"4\" Dimensions=\""
        << cells << "\">" << name << ":/gray</DataItem>\n      </Attribute>\n";
    }
    f << "    </Grid>\n  </Domain>\n</Xdmf>\n";
    if (!f) throw IoError(fmt::format("imaging: {}: write failed", out.temp_path().string()));
  }
  out.Commit();
}

}  // namespace ct2dem::imaging
