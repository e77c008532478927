// Descriptor distributions of a shapes.h5 next to Sand Atlas CSVs (bench/shape/RESULTS.md).
// Usage: shape_descriptor_report shapes.h5 [atlas.csv ...]
// Prints the 10th/50th/90th percentiles of sphericity, convexity, elongation (b/a), flatness
// (c/b) and, for shapes.h5, roundness and the fraction of non-star-shaped grains.

#include <fmt/format.h>

#include <algorithm>
#include <fstream>
#include <sstream>
#include <string>
#include <vector>

#include "core/shapes_schema.h"

namespace {

std::string Quantiles(std::vector<double> v) {
  if (v.empty()) return "-";
  std::sort(v.begin(), v.end());
  auto q = [&](double p) { return v[static_cast<size_t>(p * static_cast<double>(v.size() - 1))]; };
  return fmt::format("{:.2f} / {:.2f} / {:.2f}", q(0.1), q(0.5), q(0.9));
}

}  // namespace

int main(int argc, char** argv) {
  if (argc < 2) {
    fmt::print(stderr, "usage: shape_descriptor_report shapes.h5 [atlas.csv ...]\n");
    return 2;
  }
  fmt::print(
      "| source | grains | sphericity | convexity | elongation b/a | flatness c/b | roundness |\n");
  fmt::print("| --- | --- | --- | --- | --- | --- | --- |\n");
  {
    ct2dem::h5::File f = ct2dem::OpenShapesFile(argv[1]);
    const auto shapes = ct2dem::ReadShapes(f);
    std::vector<double> s, c, e, fl, r;
    int non_star = 0;
    for (const auto& g : shapes) {
      s.push_back(g.sphericity);
      c.push_back(g.convexity);
      e.push_back(g.elongation);
      fl.push_back(g.flatness);
      r.push_back(g.roundness);
      non_star += g.star_shaped ? 0 : 1;
    }
    fmt::print("| {} ({} not star-shaped) | {} | {} | {} | {} | {} | {} |\n", argv[1], non_star,
               shapes.size(), Quantiles(s), Quantiles(c), Quantiles(e), Quantiles(fl),
               Quantiles(r));
  }
  for (int i = 2; i < argc; ++i) {
    std::ifstream in(argv[i]);
    std::string line;
    std::getline(in, line);  // header: ..., True Sphericity, Convexity, Flatness, Elongation, ...
    std::vector<double> s, c, e, fl;
    while (std::getline(in, line)) {
      std::stringstream ss(line);
      std::vector<double> col;
      std::string cell;
      while (std::getline(ss, cell, ',')) col.push_back(std::atof(cell.c_str()));
      if (col.size() < 10) continue;
      s.push_back(col[6]);
      c.push_back(col[7]);
      fl.push_back(col[8]);
      e.push_back(col[9]);
    }
    fmt::print("| {} | {} | {} | {} | {} | {} | - |\n", argv[i], s.size(), Quantiles(s),
               Quantiles(c), Quantiles(e), Quantiles(fl));
  }
  return 0;
}
