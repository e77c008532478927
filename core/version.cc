#include "core/version.h"

#include <fmt/format.h>

#include "ct2dem_git_sha.h"

namespace ct2dem {

std::string Version() { return CT2DEM_VERSION; }
std::string GitSha() { return CT2DEM_GIT_SHA; }
std::string ProducerString(std::string_view tool) {
  return fmt::format("{} {} ({})", tool, Version(), GitSha());
}

}  // namespace ct2dem
