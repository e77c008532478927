// accuracy_table [SIZE] [THREADS] [FIRST_CASE]: issue 3's phantom table. For a SIZE³ phantom
// (default 256, ~200 grains at d50 = 20) it varies noise (SNR 10, 5, 3), grain size (12, 20, 40
// voxels across) and elongation, segments with the default options and prints a Markdown table:
// matched fraction at IoU >= 0.8, over-/under-segmentation, median volume error, run time.
#include <fmt/format.h>
#include <omp.h>

#include <chrono>
#include <cmath>
#include <iostream>
#include <string>

#include "core/cli.h"
#include "imaging/evaluate.h"
#include "imaging/phantom/phantom.h"
#include "imaging/segment.h"

namespace {

struct Case {
  double snr, d50, elongation;
};

int Table(int argc, char** argv) {
  const int size = argc > 1 ? std::stoi(argv[1]) : 256;
  if (argc > 2) omp_set_num_threads(std::stoi(argv[2]));
  const std::vector<Case> cases{{10, 20, 0.8}, {5, 20, 0.8}, {3, 20, 0.8}, {5, 12, 0.8},
                                {5, 40, 0.8},  {5, 20, 0.5}, {5, 20, 1.0}};
  std::cout << fmt::format(
      "| SNR | d50 (vox) | b/a | grains | found | matched @0.8 | over | under | median |ΔV|/V | "
      "segment (s) |\n|---|---|---|---|---|---|---|---|---|---|\n");
  const size_t first = argc > 3 ? std::stoul(argv[3]) : 0;
  for (size_t k = first; k < cases.size(); ++k) {
    const Case& c = cases[k];
    ct2dem::phantom::PhantomOptions po;
    po.size = size;
    po.snr = c.snr;
    po.d50 = c.d50;
    po.elongation = c.elongation;
    po.blur = 1;
    // ~200 grains at d50 = 20 in 256³; the count scales with (size / d50)³ at fixed fill.
    po.grains = std::max(8, static_cast<int>(std::lround(200.0 * std::pow(size / 256.0, 3) *
                                                         std::pow(20.0 / c.d50, 3))));
    po.seed = 11;
    // A floor, not a target: few large grains, or elongated ones, jam below the default 45 %.
    po.min_solid_fraction = 0.35;
    const ct2dem::phantom::Phantom ph = ct2dem::phantom::GeneratePhantom(po);
    ct2dem::imaging::InputVolume in;
    in.shape = ph.geometry.shape;
    in.dtype = ct2dem::imaging::Dtype::kUInt8;
    in.u8.assign(ph.grey.begin(), ph.grey.end());
    ct2dem::imaging::SegmentOptions o;
    o.voxel_size = ph.geometry.voxel_size;
    const auto t0 = std::chrono::steady_clock::now();
    const ct2dem::imaging::SegmentResult r =
        ct2dem::imaging::Segment(std::move(in), o, ct2dem::ProgressMode::kNone);
    const double seconds =
        std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    const ct2dem::imaging::MatchStats m = ct2dem::imaging::MatchLabels(ph.labels, r.labels, 0.8);
    std::cout
        << fmt::format(
               "| {} | {} | {} | {} | {} | {:.1f} % | {:.1f} % | {:.1f} % | {:.3f} | {:.2f} |",
               c.snr, c.d50, c.elongation, m.truth_grains, m.found_grains,
               100 * m.matched_fraction(), 100 * m.over_fraction(), 100 * m.under_fraction(),
               m.median_volume_error, seconds)
        << std::endl;
  }
  return 0;
}

}  // namespace

int main(int argc, char** argv) { return ct2dem::RunMain("accuracy_table", argc, argv, Table); }
