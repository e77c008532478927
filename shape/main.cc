#include <unistd.h>

#include <cstdlib>
#include <string>

#include "core/cli.h"
#include "shape/cli.h"

int main(int argc, char** argv) {
#if defined(__GLIBC__) && defined(__linux__)
  // malloc's heap in transparent huge pages (glibc ≥ 2.35 tunable; Debian's THP mode "madvise"
  // needs the request). The records and the concatenated output columns of a large run are
  // hundreds of MB of fresh heap, first touched 4 kB at a time: 80,000 page faults for 1,152
  // grains, ~10 µs each on this kind of VM; with the tunable 21,000 and 1.24x less CPU for the
  // whole command (bench/shape/RESULTS.md, session 5). glibc reads tunables only at start-up,
  // so the process re-executes itself once with the tunable added; if that fails it just runs.
  // The output does not depend on it. CT2DEM_NO_REEXEC=1 turns it off.
  const char* env = std::getenv("GLIBC_TUNABLES");
  const std::string tunables = env ? env : "";
  if (!std::getenv("CT2DEM_NO_REEXEC") &&
      tunables.find("glibc.malloc.hugetlb") == std::string::npos) {
    const std::string value = (tunables.empty() ? "" : tunables + ":") + "glibc.malloc.hugetlb=1";
    if (setenv("GLIBC_TUNABLES", value.c_str(), 1) == 0) {
      execv("/proc/self/exe", argv);
      // exec failed: carry on as started
      if (env) {
        setenv("GLIBC_TUNABLES", tunables.c_str(), 1);
      } else {
        unsetenv("GLIBC_TUNABLES");
      }
    }
  }
#endif
  return ct2dem::RunMain("shape", argc, argv, ct2dem::shape::RunShape);
}
