// Fuzz target: the reader of results.h5's series (`ReadSeries`, core/results_schema.h), the way
// its users call it: the file opened with its schema check (`OpenResultsFile`) and without, the
// run at the root (single-grain crush, oedometer) and every run under /runs (a crush batch).
// ReadSeries must either return a table that keeps its documented contract (one name and one
// unit per column, every column of the same length, each column found by its name) or throw a
// ct2dem::Error; a table that breaks the contract aborts, as its users index columns by rows().
// Like fuzz_h5_schemas, crashes inside libhdf5 itself are reported upstream, not patched here.
#include <cstdint>
#include <cstdlib>
#include <string>

#include "core/error.h"
#include "core/h5.h"
#include "core/results_schema.h"
#include "fuzz/temp_input.h"

namespace {

void CheckTable(const ct2dem::SeriesTable& t) {
  if (t.units.size() != t.names.size() || t.columns.size() != t.names.size()) std::abort();
  double sum = 0;
  for (size_t c = 0; c < t.columns.size(); ++c) {
    if (t.columns[c].size() != t.rows()) std::abort();
    if (t.column(t.names[c]).size() != t.rows()) std::abort();
    // Row-wise access, as the plots and tests do: out of bounds if the lengths differ.
    for (size_t r = 0; r < t.rows(); ++r) sum += t.columns[c][r];
  }
  if (sum == 1.2345e-300) std::abort();  // keeps the loop from being optimised away
}

void ReadEveryRun(const ct2dem::h5::File& file) {
  auto attempt = [](auto&& read) {
    try {
      read();
    } catch (const ct2dem::Error&) {
    }
  };
  attempt([&] { CheckTable(ct2dem::ReadSeries(file)); });
  attempt([&] {
    const ct2dem::h5::Group runs = file.OpenGroup("runs");
    for (const std::string& name : runs.List()) {
      attempt([&] { CheckTable(ct2dem::ReadSeries(runs.OpenGroup(name))); });
    }
  });
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const ct2dem::fuzz::TempInput input("results", "results.h5");
  const auto path = input.Write(data, size);
  try {
    ReadEveryRun(ct2dem::OpenResultsFile(path));
  } catch (const ct2dem::Error&) {
  }
  try {
    ReadEveryRun(ct2dem::h5::File::Open(path));
  } catch (const ct2dem::Error&) {
  }
  return 0;
}
