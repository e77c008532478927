#pragma once
/// @file The ct2dem-shape command: labels.h5 (or a closed mesh file) → shapes.h5 (+ .vtp, STL).

#include <cstdint>
#include <filesystem>
#include <string>
#include <string_view>
#include <utility>
#include <vector>

#include "core/json.h"
#include "shape/grain_fit.h"

namespace ct2dem::shape {

/// Options of one run (besides the common flags).
struct ShapeOptions {
  std::filesystem::path input;   ///< labels.h5, or a .stl/.obj/.ply mesh (least-squares path)
  std::filesystem::path output;  ///< shapes.h5 (-o)
  FitOptions fit;
  std::string grains;         ///< "3,17,40-45"; "" = all (--grains)
  std::string shard;          ///< "i/n": the i-th (0-based) of n interleaved parts (--shard)
  bool keep_border = false;   ///< also fit grains that touch the border (--keep-border)
  bool skip_bad = false;      ///< report and skip bad grains instead of failing (--skip-bad)
  std::filesystem::path vtp;  ///< .vtp of all meshes in world coordinates (--vtp)
  int64_t stl_grain = -1;     ///< grain to export as STL, -1 = none (--stl-grain)
  std::filesystem::path stl;  ///< STL path (--stl)
  bool stl_ascii = false;     ///< ASCII instead of binary STL (--stl-ascii)
  double lambda = 1e-7;       ///< regularisation of the mesh least-squares path (--lambda)
  /// Voxels of the volume read per slab (a batch of grains; at least one grain per batch).
  /// 32 Mi voxels = 256 MB of labels + grey (--read-budget-mb 256). Does not change the output.
  uint64_t read_budget_voxels = 32u << 20;
  /// Throws InvalidArgument naming the option.
  void Validate() const;
  /// Options that affect the output, as JSON.
  Json ToJson() const;
};

/// Parses "3,17,40-45" into sorted unique ids; throws InvalidArgument naming --grains.
std::vector<uint32_t> ParseGrainList(std::string_view text);
/// Parses "i/n" (0 ≤ i < n); throws InvalidArgument naming --shard.
std::pair<int, int> ParseShard(std::string_view text);

/// Runs the command; returns the exit code, throws ct2dem errors (RunMain maps them).
int RunShape(int argc, char** argv);

}  // namespace ct2dem::shape
