#pragma once
/// @file Entry of the ct2dem-dem executable: `oedometer` goes to ct2dem_oedometer when it is
/// built, everything else to RunDem.

namespace ct2dem::dem {

/// Dispatches on argv[1]; returns the exit code, throws ct2dem errors.
int RunDemCommand(int argc, char** argv);

}  // namespace ct2dem::dem
