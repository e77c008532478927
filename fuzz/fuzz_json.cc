// Fuzz target: the JSON parser (provenance `options`/`inputs`, pipeline state). Any input must
// either parse — and then survive a dump/parse round trip unchanged — or throw InvalidArgument.
#include <cstdint>
#include <cstdlib>
#include <string_view>

#include "core/error.h"
#include "core/json.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  std::string_view text(reinterpret_cast<const char*>(data), size);
  try {
    ct2dem::Json j = ct2dem::Json::Parse(text);
    const std::string once = j.Dump();
    const std::string twice = ct2dem::Json::Parse(once).Dump();
    if (once != twice) std::abort();  // canonical form must be a fixed point
  } catch (const ct2dem::InvalidArgument&) {
  }
  return 0;
}
