#include "core/results_schema.h"

#include <fmt/format.h>

#include <filesystem>
#include <stdexcept>
#include <system_error>

#include "core/error.h"
#include "core/table.h"

namespace ct2dem {

size_t SeriesTable::AddColumn(std::string name, std::string unit) {
  if (rows() != 0) throw std::logic_error("SeriesTable: column added after rows");
  names.push_back(std::move(name));
  units.push_back(std::move(unit));
  columns.emplace_back();
  return names.size() - 1;
}

void SeriesTable::AddRow(const std::vector<double>& values) {
  if (values.size() != columns.size()) {
    throw std::logic_error(
        fmt::format("SeriesTable: row of {} values for {} columns", values.size(), columns.size()));
  }
  for (size_t c = 0; c < values.size(); ++c) columns[c].push_back(values[c]);
}

const std::vector<double>& SeriesTable::column(std::string_view name) const {
  for (size_t c = 0; c < names.size(); ++c) {
    if (names[c] == name) return columns[c];
  }
  throw InvalidArgument(fmt::format("results: no series column '{}'", name));
}

void WriteSeries(h5::Group& run, const SeriesTable& series) {
  h5::Group g = run.RequireGroup("series");
  for (size_t c = 0; c < series.names.size(); ++c) {
    table::Write(g, series.names[c], series.columns[c]);
    h5::Dataset ds = g.OpenDataset(series.names[c]);
    ds.SetAttribute("unit", c < series.units.size() ? series.units[c] : std::string());
  }
}

SeriesTable ReadSeries(const h5::Group& run) {
  SeriesTable t;
  h5::Group g = run.OpenGroup("series");
  for (const std::string& name : g.List()) {
    h5::Dataset ds = g.OpenDataset(name);
    // One row per output step: users index every column by rows(), so a 2-D column or one of
    // another length is a malformed file, not a table (found by fuzz_results).
    h5::Group::CheckShape(ds, {0});
    // A column cannot hold more values than the file can store (deflate packs at most ~1032:1,
    // and every value takes at least a byte): beyond that the header is corrupt, and reading it
    // would allocate what it claims (fuzz_results: 1.1e9 rows, 8.9 GB, in a 13 kB file).
    std::error_code ec;
    const uint64_t file_bytes = std::filesystem::file_size(ds.file_path(), ec);
    if (!ec && ds.size() / 1032 > file_bytes) {
      throw SchemaError(fmt::format("{}: {} rows cannot be stored in a file of {} bytes",
                                    ds.Where(), ds.size(), file_bytes));
    }
    if (!t.columns.empty() && ds.size() != t.rows()) {
      throw SchemaError(fmt::format("{}: {} rows, but series column '{}' has {}", ds.Where(),
                                    ds.size(), t.names.front(), t.rows()));
    }
    t.names.push_back(name);
    t.units.push_back(ds.HasAttribute("unit") ? ds.GetString("unit") : std::string());
    t.columns.push_back(ds.Read<double>());
  }
  return t;
}

void WriteSnapshot(h5::Group& run, const BallSnapshot& s) {
  h5::Group g = run.RequireGroup(fmt::format("snapshots/{}", s.step));
  g.SetAttribute("step", s.step);
  g.SetAttribute("time", s.time);
  table::Write(g, "position", s.position);
  table::Write(g, "velocity", s.velocity);
  table::Write(g, "radius", s.radius);
  table::Write(g, "fragment", s.fragment);
  table::Write(g, "bond_pairs", s.bond_pairs);
  table::Write(g, "bond_state", s.bond_state);
}

void WriteFragments(h5::Group& run, const FragmentTable& f) {
  h5::Group g = run.RequireGroup("fragments");
  table::Write(g, "ball_fragment", f.ball_fragment);
  table::Write(g, "balls", f.balls);
  table::Write(g, "volume", f.volume);
  table::Write(g, "equivalent_diameter", f.equivalent_diameter);
}

void WriteSummary(h5::Group& run, const Json& summary) {
  h5::Group g = run.RequireGroup("summary");
  if (!summary.is_object()) return;
  for (const auto& [key, value] : summary.as_object()) {
    if (value.is_bool()) {
      g.SetAttribute(key, static_cast<uint8_t>(value.as_bool() ? 1 : 0));
    } else if (value.is_number()) {
      g.SetAttribute(key, value.as_double());
    } else if (value.is_string()) {
      g.SetAttribute(key, value.as_string());
    } else if (!value.is_null()) {
      g.SetAttribute(key, value.Dump());
    }
  }
}

h5::File OpenResultsFile(const std::filesystem::path& path) {
  h5::File file = h5::File::Open(path);
  CheckSchema(file, kResultsSchema, kResultsVersion);
  return file;
}

}  // namespace ct2dem
