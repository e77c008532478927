#pragma once
// CPU time of the whole process for bench/dem's executables.

#include <ctime>

namespace ct2dem::bench {

/// CPU seconds (user + system, all threads) used by this process since it started, including
/// the dynamic loader's work before main.
inline double CpuSeconds() {
  timespec t{};
  clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &t);
  return static_cast<double>(t.tv_sec) + 1e-9 * static_cast<double>(t.tv_nsec);
}

}  // namespace ct2dem::bench
