#pragma once
/// @file The `oedometer` command of ct2dem-dem:
///
///   ct2dem-dem oedometer agglomerates.h5 --scene scene.toml -o results.h5 [--allow-supercritical]
///                        [--grains 3,5,8] [common flags]
///
/// Writes results.h5 (schema ct2dem/results: /series, /gradings, /sample, /snapshots, /fragments,
/// /summary; see dem/oedometer/scene.h for the definitions) and, unless output.plots = false,
/// <stem>_e_log_sigma.png, <stem>_grading.png and <stem>_breakage.png beside it, and unless
/// output.vtk = false the ParaView snapshots <stem>_NNN.vtu + <stem>.pvd (one per kept grading).
/// When the run stops early (target stress unreachable, unstable time step, cancel) the state
/// reached is written to <stem>.failed.h5 instead, never to the requested output (so that the
/// pipeline never takes a failed run for a finished one), and the error is thrown: exit 2 for bad
/// input (including a time step forced above the critical one), 1 for a numerical failure.

#include <filesystem>
#include <string>
#include <vector>

#include "core/cli.h"
#include "dem/oedometer/scene.h"

namespace ct2dem::oedometer {

/// Runs the command; argv[0] is the subcommand name ("oedometer"). Returns the exit code; throws
/// ct2dem errors (RunMain maps them).
int RunOedometer(int argc, char** argv);

/// The agglomerates of `library` whose grain id (or, for a control, `control_of`) is in the
/// comma-separated `list` (what the pipeline driver passes as --grains). Throws InvalidArgument
/// naming --grains for a malformed list or when no listed grain is in `input` (ids missing from
/// it are logged: the shape stage may have dropped them).
std::vector<Agglomerate> SelectGrains(const std::vector<Agglomerate>& library,
                                      const std::string& list, const std::string& input);

/// Writes a finished (or failed) run to `path` (atomically) with provenance.
void WriteResults(const std::filesystem::path& path, const OedometerResult& result,
                  const SceneOptions& options, const CommonOptions& common,
                  const std::filesystem::path& input);

/// Writes a .vtu per kept grading (balls coloured by fragment and grain, bonds by state) and a
/// .pvd indexing them by stress, next to `path` (<stem>_NNN.vtu, <stem>.pvd).
void WriteVtk(const std::filesystem::path& path, const OedometerResult& result);

/// Writes the PNG plots next to `path` (e–log σ, gradings, breakage against stress).
void WritePlots(const std::filesystem::path& path, const OedometerResult& result);

}  // namespace ct2dem::oedometer
