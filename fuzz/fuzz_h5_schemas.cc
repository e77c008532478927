// Fuzz target: every HDF5 schema reader of core (labels, truth, shapes, agglomerates). The bytes
// are written to a file and opened as HDF5; each reader must either read it or throw a
// ct2dem::Error. Note: the HDF5 C library itself is not hardened against malformed files (it has
// a history of CVEs on corrupt input); crashes inside libhdf5 are reported upstream, not patched
// here, so the corpus favours structurally valid files with wrong shapes, types and offsets.
#include <unistd.h>

#include <cstdint>
#include <cstdio>
#include <string>

#include "core/agglomerates_schema.h"
#include "core/error.h"
#include "core/labels_schema.h"
#include "core/shapes_schema.h"
#include "core/truth_schema.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const std::string path = "/tmp/ct2dem-fuzz-h5-" + std::to_string(getpid()) + ".h5";
  if (std::FILE* f = std::fopen(path.c_str(), "wb")) {
    std::fwrite(data, 1, size, f);
    std::fclose(f);
  } else {
    return 0;
  }
  auto attempt = [&](auto&& read) {
    try {
      ct2dem::h5::File file = ct2dem::h5::File::Open(path);
      read(file);
    } catch (const ct2dem::Error&) {
    }
  };
  attempt([](ct2dem::h5::File& f) {
    ct2dem::ReadVolumeGeometry(f);
    ct2dem::ReadGrainTable(f);
  });
  attempt([](ct2dem::h5::File& f) { ct2dem::ReadTruthGrains(f); });
  attempt([](ct2dem::h5::File& f) { ct2dem::ReadShapes(f); });
  attempt([](ct2dem::h5::File& f) { ct2dem::ReadAgglomerates(f); });
  attempt([](ct2dem::h5::File& f) { ct2dem::ReadProvenance(f); });
  std::remove(path.c_str());
  return 0;
}
