// Part of the ct2dem-dem executable only (not of ct2dem_dem): `oedometer` lives in
// ct2dem_oedometer, which itself links ct2dem_dem, so the dispatch cannot be in the library.
#include "dem/dispatch.h"

#include <string_view>

#include "dem/cli.h"
#ifdef CT2DEM_DEM_WITH_OEDOMETER
#include "dem/oedometer/cli.h"
#endif

namespace ct2dem::dem {

int RunDemCommand(int argc, char** argv) {
#ifdef CT2DEM_DEM_WITH_OEDOMETER
  if (argc > 1 && std::string_view(argv[1]) == "oedometer") {
    return oedometer::RunOedometer(argc - 1, argv + 1);
  }
#endif
  return RunDem(argc, argv);
}

}  // namespace ct2dem::dem
