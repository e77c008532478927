#pragma once
/// @file The ct2dem-dem command, callable in-process (tests) and from main.cc.

namespace ct2dem::dem {

/// `ct2dem-dem crush agglomerates.h5 --scene scene.toml -o results.h5 [--grain ID | --grains L |
/// --all] [--with-controls] [--allow-supercritical]` plus the common flags. `oedometer` is
/// not implemented in this executable yet (InvalidArgument, exit 2). Returns the exit code;
/// throws ct2dem errors (RunMain maps them).
int RunDem(int argc, char** argv);

}  // namespace ct2dem::dem
