// labels_report LABELS.h5 OUT.png [Z]: writes a PNG of slice Z (default: the middle) of a
// labels file, each grain in a pseudo-random colour (pores black), and prints one JSON line with
// the grain count and the size distribution (equivalent diameters in voxels: d10, d50, d90).
#include <fmt/format.h>

#include <algorithm>
#include <cmath>
#include <iostream>
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>
#include <vector>

#include "core/cli.h"
#include "core/error.h"
#include "core/json.h"
#include "core/labels_schema.h"

namespace {

double Percentile(std::vector<double> v, double p) {
  if (v.empty()) return 0;
  std::sort(v.begin(), v.end());
  const double pos = p * static_cast<double>(v.size() - 1);
  const size_t i = static_cast<size_t>(pos);
  const double f = pos - static_cast<double>(i);
  return i + 1 < v.size() ? v[i] * (1 - f) + v[i + 1] * f : v[i];
}

int Report(int argc, char** argv) {
  if (argc < 3) throw ct2dem::InvalidArgument("usage: labels_report LABELS.h5 OUT.png [Z]");
  ct2dem::h5::File file = ct2dem::OpenLabelsFile(argv[1]);
  const ct2dem::VolumeGeometry g = ct2dem::ReadVolumeGeometry(file);
  const uint64_t z = argc > 3 ? std::stoull(argv[3]) : g.nz() / 2;
  std::vector<uint32_t> slice(g.nx() * g.ny());
  file.OpenDataset("labels").ReadSlab<uint32_t>({z, 0, 0}, {1, g.ny(), g.nx()},
                                                std::span<uint32_t>(slice));
  cv::Mat img(static_cast<int>(g.ny()), static_cast<int>(g.nx()), CV_8UC3);
  for (uint64_t i = 0; i < slice.size(); ++i) {
    const uint32_t l = slice[i];
    uint32_t h = l * 2654435761u;  // Knuth's multiplicative hash: neighbours get distinct colours
    cv::Vec3b c(0, 0, 0);
    if (l)
      c = cv::Vec3b(static_cast<uint8_t>(64 + (h & 0xBF)),
                    static_cast<uint8_t>(64 + ((h >> 8) & 0xBF)),
                    static_cast<uint8_t>(64 + ((h >> 16) & 0xBF)));
    img.at<cv::Vec3b>(static_cast<int>(i / g.nx()), static_cast<int>(i % g.nx())) = c;
  }
  if (!cv::imwrite(argv[2], img)) throw ct2dem::IoError(fmt::format("cannot write {}", argv[2]));
  const std::vector<ct2dem::GrainRecord> grains = ct2dem::ReadGrainTable(file);
  std::vector<double> d, d_inner;
  int border = 0;
  for (const auto& r : grains) {
    const double dv = std::cbrt(6.0 * static_cast<double>(r.voxel_count) / M_PI);
    d.push_back(dv);
    if (r.touches_border) {
      ++border;
    } else {
      d_inner.push_back(dv);
    }
  }
  ct2dem::Json j = ct2dem::Json::MakeObject();
  j["file"] = std::string(argv[1]);
  j["grains"] = static_cast<uint64_t>(grains.size());
  j["on_border"] = border;
  j["d10_voxels"] = Percentile(d, 0.1);
  j["d50_voxels"] = Percentile(d, 0.5);
  j["d90_voxels"] = Percentile(d, 0.9);
  j["d50_inner_voxels"] = Percentile(d_inner, 0.5);
  j["png"] = std::string(argv[2]);
  std::cout << j.Dump() << "\n";
  return 0;
}

}  // namespace

int main(int argc, char** argv) { return ct2dem::RunMain("labels_report", argc, argv, Report); }
