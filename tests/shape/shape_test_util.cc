#include "tests/shape/shape_test_util.h"

#include <algorithm>
#include <cmath>
#include <map>
#include <numbers>
#include <random>

#include "core/h5.h"
#include "core/provenance.h"
#include "core/sh_basis.h"

namespace ct2dem::shape::testing {

std::vector<double> RandomGrainCoefficients(int degree, double radius, double amplitude,
                                            uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::normal_distribution<double> n(0, 1);
  std::vector<double> c(static_cast<size_t>(sh::CoefficientCount(degree)), 0.0);
  c[0] = radius * 2 * std::sqrt(std::numbers::pi);
  // No l = 1 terms: they translate the surface, moving the solid's centroid off the centre.
  for (int l = 2; l <= degree; ++l) {
    for (int m = -l; m <= l; ++m) {
      c[static_cast<size_t>(sh::Index(l, m))] = c[0] * amplitude * n(rng) / (l * l);
    }
  }
  return c;
}

std::vector<uint32_t> Rasterize(const std::array<uint64_t, 3>& shape,
                                const std::vector<SyntheticGrain>& grains,
                                std::vector<float>* gray) {
  const int64_t nz = static_cast<int64_t>(shape[0]), ny = static_cast<int64_t>(shape[1]),
                nx = static_cast<int64_t>(shape[2]);
  std::vector<uint32_t> labels(shape[0] * shape[1] * shape[2], 0);
  if (gray) gray->assign(labels.size(), 0.0f);
  for (const SyntheticGrain& g : grains) {
    const int degree = static_cast<int>(std::lround(std::sqrt(g.coefficients.size()))) - 1;
    // Bounds of r from a fine grid, widened by 1.5 voxels, so only a shell is evaluated exactly.
    double rmin = INFINITY, rmax = 0;
    for (int i = 0; i <= 64; ++i) {
      for (int j = 0; j < 128; ++j) {
        const double r = sh::Evaluate(degree, g.coefficients, std::numbers::pi * (i + 0.5) / 65,
                                      2 * std::numbers::pi * j / 128);
        rmin = std::min(rmin, r);
        rmax = std::max(rmax, r);
      }
    }
    rmin -= 1.5;
    rmax += 1.5;
    const auto& R = g.rotation;
    for (int64_t z = std::max<int64_t>(0, static_cast<int64_t>(g.centre[2] - rmax));
         z <= std::min<int64_t>(nz - 1, static_cast<int64_t>(g.centre[2] + rmax) + 1); ++z) {
      for (int64_t y = std::max<int64_t>(0, static_cast<int64_t>(g.centre[1] - rmax));
           y <= std::min<int64_t>(ny - 1, static_cast<int64_t>(g.centre[1] + rmax) + 1); ++y) {
        for (int64_t x = std::max<int64_t>(0, static_cast<int64_t>(g.centre[0] - rmax));
             x <= std::min<int64_t>(nx - 1, static_cast<int64_t>(g.centre[0] + rmax) + 1); ++x) {
          const double p[3] = {x - g.centre[0], y - g.centre[1], z - g.centre[2]};
          double q[3];
          for (int a = 0; a < 3; ++a) {
            q[a] = R[static_cast<size_t>(a)] * p[0] + R[static_cast<size_t>(3 + a)] * p[1] +
                   R[static_cast<size_t>(6 + a)] * p[2];
          }
          const double r = std::sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2]);
          if (r > rmax) continue;
          double rs;
          if (r < rmin) {
            rs = rmax + 10;  // deep inside
          } else {
            const double theta = r > 0 ? std::acos(std::clamp(q[2] / r, -1.0, 1.0)) : 0.0;
            const double phi = std::atan2(q[1], q[0]);
            rs = sh::Evaluate(degree, g.coefficients, theta, phi);
          }
          const size_t k = static_cast<size_t>((z * ny + y) * nx + x);
          if (r <= rs) labels[k] = g.id;
          // A linear ramp one voxel wide across the surface along the ray: like partial volume,
          // with its 0.5 level exactly on the surface.
          if (gray)
            (*gray)[k] =
                std::max((*gray)[k], static_cast<float>(std::clamp(0.5 + rs - r, 0.0, 1.0)));
        }
      }
    }
  }
  return labels;
}

void WriteLabels(const std::filesystem::path& path, const std::array<uint64_t, 3>& shape,
                 const std::vector<uint32_t>& labels, double voxel, const std::vector<float>* gray,
                 bool contiguous_gray) {
  VolumeGeometry geo;
  geo.shape = shape;
  geo.voxel_size = {voxel, voxel, voxel};
  h5::File f = h5::File::Create(path);
  Provenance prov;
  prov.schema = std::string(kLabelsSchema);
  prov.version = kLabelsVersion;
  prov.tool = "shape-tests";
  prov.options = Json::MakeObject();
  WriteProvenance(f, prov);
  h5::Dataset ds = CreateLabelVolume(f, geo);
  ds.Write<uint32_t>(labels);
  if (gray) {
    h5::DatasetOptions options;  // imaging's (imaging/output.cc WriteGray, imaging/slab.cc)
    if (!contiguous_gray) {
      options.chunk = {std::min<uint64_t>(64, shape[0]), std::min<uint64_t>(64, shape[1]),
                       std::min<uint64_t>(64, shape[2])};
      options.deflate = 1;
    }
    h5::Dataset g = f.Write<float>("gray", *gray, {shape[0], shape[1], shape[2]}, options);
    WriteVolumeGeometry(g, geo);
    g.SetAttribute("threshold", 0.5);
    g.SetAttribute("solid_is_bright", static_cast<uint8_t>(1));
  }
  std::map<uint32_t, GrainRecord> table;
  std::map<uint32_t, std::array<double, 3>> sum;
  for (uint64_t z = 0; z < shape[0]; ++z) {
    for (uint64_t y = 0; y < shape[1]; ++y) {
      for (uint64_t x = 0; x < shape[2]; ++x) {
        const uint32_t id = labels[(z * shape[1] + y) * shape[2] + x];
        if (!id) continue;
        auto [it, fresh] = table.try_emplace(id);
        GrainRecord& g = it->second;
        const std::array<int64_t, 3> p{static_cast<int64_t>(x), static_cast<int64_t>(y),
                                       static_cast<int64_t>(z)};
        if (fresh) {
          g.id = id;
          g.bbox_min = g.bbox_max = p;
        }
        for (size_t a = 0; a < 3; ++a) {
          g.bbox_min[a] = std::min(g.bbox_min[a], p[a]);
          g.bbox_max[a] = std::max(g.bbox_max[a], p[a]);
          sum[id][a] += static_cast<double>(p[a]);
        }
        ++g.voxel_count;
        if (x == 0 || y == 0 || z == 0 || x + 1 == shape[2] || y + 1 == shape[1] ||
            z + 1 == shape[0]) {
          g.touches_border = true;
        }
      }
    }
  }
  std::vector<GrainRecord> rows;
  for (auto& [id, g] : table) {
    for (size_t a = 0; a < 3; ++a)
      g.centroid[a] = sum[id][a] / static_cast<double>(g.voxel_count) * voxel;
    g.equivalent_diameter = std::cbrt(6.0 * static_cast<double>(g.voxel_count) * voxel * voxel *
                                      voxel / std::numbers::pi);
    rows.push_back(g);
  }
  WriteGrainTable(f, rows);
  f.Commit();
}

}  // namespace ct2dem::shape::testing
