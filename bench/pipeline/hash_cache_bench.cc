// What the driver pays to decide that nothing changed: content hashing of the inputs the first
// time (cold: every byte read), then the size + mtime cache of .ct2dem/state.json (warm: one
// stat per file). Usage: pipeline_hash_bench [MiB per file = 256] [files = 4] [repeats = 5]

#include <fmt/format.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <random>
#include <vector>

#include "pipeline/fingerprint.h"
#include "pipeline/state.h"

namespace fs = std::filesystem;
using Clock = std::chrono::steady_clock;

int main(int argc, char** argv) {
  const int mib = argc > 1 ? std::atoi(argv[1]) : 256;
  const int files = argc > 2 ? std::atoi(argv[2]) : 4;
  const int repeats = argc > 3 ? std::atoi(argv[3]) : 5;
  fs::path dir = fs::temp_directory_path() / fmt::format("ct2dem-hash-bench-{}", getpid());
  fs::create_directories(dir / "slices");
  std::mt19937_64 rng(1);
  std::vector<char> block(1 << 20);
  for (int f = 0; f < files; ++f) {
    std::ofstream out(dir / "slices" / fmt::format("slice_{:04d}.tif", f), std::ios::binary);
    for (int m = 0; m < mib; ++m) {
      for (size_t i = 0; i < block.size(); i += 8) {
        uint64_t v = rng();
        std::copy_n(reinterpret_cast<const char*>(&v), 8, block.data() + i);
      }
      out.write(block.data(), static_cast<std::streamsize>(block.size()));
    }
  }
  auto median = [](std::vector<double> v) {
    std::sort(v.begin(), v.end());
    return v[v.size() / 2];
  };
  std::vector<double> cold, warm;
  for (int r = 0; r < repeats; ++r) {
    ct2dem::pipeline::State state = ct2dem::pipeline::State::Load(dir / "state.json");
    auto t0 = Clock::now();
    std::string a = ct2dem::pipeline::HashPath(state, dir / "slices");
    auto t1 = Clock::now();
    std::string b = ct2dem::pipeline::HashPath(state, dir / "slices");
    auto t2 = Clock::now();
    if (a != b) return 1;
    cold.push_back(std::chrono::duration<double>(t1 - t0).count());
    warm.push_back(std::chrono::duration<double>(t2 - t1).count());
  }
  double total_mib = static_cast<double>(mib) * files;
  fmt::print(
      "{} files x {} MiB: cold hash median {:.3f} s ({:.0f} MiB/s, page cache warm), "
      "cached decision median {:.1f} us\n",
      files, mib, median(cold), total_mib / median(cold), median(warm) * 1e6);
  fs::remove_all(dir);
  return 0;
}
