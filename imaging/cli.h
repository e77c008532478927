#pragma once
/// @file The ct2dem-imaging command, callable in-process (tests) and from main.cc.

namespace ct2dem {

/// Runs `ct2dem-imaging INPUT -o labels.h5 ...` (see --help). Returns the exit code; throws
/// ct2dem errors (RunMain maps them to exit codes). Bad input leaves no output file.
int RunImaging(int argc, char** argv);

}  // namespace ct2dem
