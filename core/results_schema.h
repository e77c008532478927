#pragma once
/// @file Schema `ct2dem/results` (results.h5), written by ct2dem-dem (crush and oedometer).
///
/// A *run* group holds one simulation; a single-grain crush writes its run at the root, a batch
/// writes one run per agglomerate under /runs/<label>/ plus a root /summary and /grains table.
///   <run>/series/<name>            double [rows] one row per output step (time, gap, forces, …);
///                                  attribute `unit` on each dataset
///   <run>/snapshots/<step>/position   double [B][3] m
///   <run>/snapshots/<step>/velocity   double [B][3] m/s
///   <run>/snapshots/<step>/radius     double [B] m
///   <run>/snapshots/<step>/fragment   uint32 [B] fragment index of each ball
///   <run>/snapshots/<step>/bond_pairs uint32 [P][2] ball indices
///   <run>/snapshots/<step>/bond_state uint8 [P] 0 intact, 1 broken in tension, 2 in shear
///                                  (attributes `step`, `time` on the group)
///   <run>/fragments/ball_fragment  uint32 [B] final fragment of each ball
///   <run>/fragments/balls          uint64 [F] balls per fragment
///   <run>/fragments/volume         double [F] m³ (ball volume)
///   <run>/fragments/equivalent_diameter double [F] m
///   <run>/summary                  group whose attributes are the run's scalar results (numbers
///                                  as double, booleans as uint8, strings as strings)

#include <array>
#include <cstdint>
#include <filesystem>
#include <string>
#include <string_view>
#include <vector>

#include "core/h5.h"
#include "core/json.h"
#include "core/provenance.h"

namespace ct2dem {

inline constexpr std::string_view kResultsSchema = "ct2dem/results";
inline constexpr SchemaVersion kResultsVersion{1, 0};

/// Named columns of equal length, one row per output step.
struct SeriesTable {
  std::vector<std::string> names;
  std::vector<std::string> units;
  std::vector<std::vector<double>> columns;

  /// Adds a column (before the first row); returns its index.
  size_t AddColumn(std::string name, std::string unit);
  /// Appends one row; `values` has one value per column (throws std::logic_error otherwise).
  void AddRow(const std::vector<double>& values);
  size_t rows() const { return columns.empty() ? 0 : columns[0].size(); }
  /// The column called `name`; throws InvalidArgument when absent.
  const std::vector<double>& column(std::string_view name) const;
};

/// One saved state of the balls and bonds.
struct BallSnapshot {
  int64_t step = 0;
  double time = 0;  ///< s
  std::vector<std::array<double, 3>> position, velocity;
  std::vector<double> radius;
  std::vector<uint32_t> fragment;
  std::vector<std::array<uint32_t, 2>> bond_pairs;
  std::vector<uint8_t> bond_state;
};

/// Final fragments.
struct FragmentTable {
  std::vector<uint32_t> ball_fragment;
  std::vector<uint64_t> balls;
  std::vector<double> volume, equivalent_diameter;
};

/// Writes `run`/series/<name> for every column.
void WriteSeries(h5::Group& run, const SeriesTable& series);
/// Reads every column of `run`/series (sorted by name). Throws SchemaError naming the dataset
/// when a column is not 1-D or not as long as the others.
SeriesTable ReadSeries(const h5::Group& run);
/// Writes `run`/snapshots/<step>/…
void WriteSnapshot(h5::Group& run, const BallSnapshot& snapshot);
/// Writes `run`/fragments/…
void WriteFragments(h5::Group& run, const FragmentTable& fragments);
/// Writes the members of a JSON object as attributes of `run`/summary (nested values as JSON
/// text).
void WriteSummary(h5::Group& run, const Json& summary);
/// Opens a results file and checks its schema.
h5::File OpenResultsFile(const std::filesystem::path& path);

}  // namespace ct2dem
