// scaling N [N ...]: time per pass and peak memory of the imaging pipeline on synthetic N³ 8-bit
// volumes of touching balls (radius ~9.5 voxels on a jittered lattice, pore 60, solid 190, noise
// sigma 26 = SNR 5), segmented with the default options. Prints one Markdown row per size.
// scaling --write-raw N FILE: writes that N³ volume as raw uint8 (for the slab benchmark of
// ct2dem-imaging --memory-limit, bench/imaging/run_slabs.sh).
#include <fmt/format.h>
#include <omp.h>
#include <sys/resource.h>

#include <chrono>
#include <cmath>
#include <fstream>
#include <iostream>
#include <random>
#include <string>

#include "core/cli.h"
#include "imaging/segment.h"

namespace {

ct2dem::imaging::InputVolume Balls(uint64_t n, uint64_t seed) {
  ct2dem::imaging::InputVolume in;
  in.shape = {n, n, n};
  in.dtype = ct2dem::imaging::Dtype::kUInt8;
  std::vector<uint8_t>& v = in.u8;
  v.assign(n * n * n, 0);  // 0 = pore, 1 = solid for now
  const double step = 20.0, r = 10.2;
  const int64_t cells = static_cast<int64_t>(std::ceil(static_cast<double>(n) / step));
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> jitter(-1.5, 1.5);
  for (int64_t cz = 0; cz < cells; ++cz) {
    for (int64_t cy = 0; cy < cells; ++cy) {
      for (int64_t cx = 0; cx < cells; ++cx) {
        const double x0 = (cx + 0.5) * step + jitter(rng), y0 = (cy + 0.5) * step + jitter(rng);
        const double z0 = (cz + 0.5) * step + jitter(rng);
        const double rr = r + 0.5 * jitter(rng);
        for (int64_t z = std::max<int64_t>(0, static_cast<int64_t>(z0 - rr));
             z <= std::min<int64_t>(n - 1, static_cast<int64_t>(z0 + rr) + 1); ++z) {
          for (int64_t y = std::max<int64_t>(0, static_cast<int64_t>(y0 - rr));
               y <= std::min<int64_t>(n - 1, static_cast<int64_t>(y0 + rr) + 1); ++y) {
            for (int64_t x = std::max<int64_t>(0, static_cast<int64_t>(x0 - rr));
                 x <= std::min<int64_t>(n - 1, static_cast<int64_t>(x0 + rr) + 1); ++x) {
              const double d2 = (x - x0) * (x - x0) + (y - y0) * (y - y0) + (z - z0) * (z - z0);
              if (d2 <= rr * rr) v[(z * n + y) * n + x] = 1;
            }
          }
        }
      }
    }
  }
#pragma omp parallel
  {
    std::mt19937_64 local(seed + 1 + static_cast<uint64_t>(omp_get_thread_num()));
    std::normal_distribution<double> noise(0.0, 26.0);
#pragma omp for schedule(static)
    for (int64_t i = 0; i < static_cast<int64_t>(v.size()); ++i) {
      const double g = (v[i] ? 190.0 : 60.0) + noise(local);
      v[i] = static_cast<uint8_t>(std::clamp(std::lround(g), 0L, 255L));
    }
  }
  return in;
}

int Scaling(int argc, char** argv) {
  if (argc == 4 && std::string(argv[1]) == "--write-raw") {
    const ct2dem::imaging::InputVolume in = Balls(std::stoull(argv[2]), 5);
    std::ofstream out(argv[3], std::ios::binary);
    out.write(reinterpret_cast<const char*>(in.u8.data()),
              static_cast<std::streamsize>(in.u8.size()));
    if (!out) throw std::runtime_error(fmt::format("scaling: {}: write failed", argv[3]));
    return 0;
  }
  std::cout << "| N³ | voxels | grains | denoise | threshold | fill | specks | EDT | watershed | "
               "relabel+table | total (s) | peak RSS (GB) |\n|---|---|---|---|---|---|---|---|---|"
               "---|---|---|\n";
  for (int a = 1; a < argc; ++a) {
    const uint64_t n = std::stoull(argv[a]);
    ct2dem::imaging::InputVolume in = Balls(n, 5);
    ct2dem::imaging::SegmentOptions o;
    o.fov = "none";
    const ct2dem::imaging::SegmentResult r =
        ct2dem::imaging::Segment(std::move(in), o, ct2dem::ProgressMode::kNone);
    std::map<std::string, double> t;
    double total = 0;
    for (const auto& p : r.timings) {
      t[p.name] += p.seconds;
      total += p.seconds;
    }
    rusage usage{};
    getrusage(RUSAGE_SELF, &usage);
    std::cout << fmt::format(
                     "| {} | {:.3g} | {} | {:.2f} | {:.2f} | {:.2f} | {:.2f} | {:.2f} | {:.2f} | "
                     "{:.2f} | {:.2f} | {:.2f} |",
                     n, static_cast<double>(n * n * n), r.grains.size(), t["denoise"],
                     t["threshold"], t["fill_holes"], t["remove_specks"], t["distance_map"],
                     t["watershed"], t["relabel"] + t["grain_table"], total,
                     static_cast<double>(usage.ru_maxrss) / (1024.0 * 1024.0))
              << std::endl;
  }
  return 0;
}

}  // namespace

int main(int argc, char** argv) { return ct2dem::RunMain("scaling", argc, argv, Scaling); }
