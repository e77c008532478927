#pragma once
/// @file Version of the ct2dem tools.

#include <string>

namespace ct2dem {

/// Semantic version of the project, e.g. "0.1.0".
std::string Version();
/// Short git SHA of the build, with "-dirty" when built from a modified tree; "unknown" outside
/// git.
std::string GitSha();
/// "tool version (git SHA)", as printed by --version and stored as `producer`.
std::string ProducerString(std::string_view tool);

}  // namespace ct2dem
