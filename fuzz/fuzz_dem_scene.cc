// Fuzz target: the crush scene TOML (dem/scene.h, ParseCrushScene). Any text must parse into a
// validated scene, which then serialises for provenance, or throw a ct2dem::Error.
#include <cstdint>
#include <string_view>

#include "core/error.h"
#include "dem/scene.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const std::string_view text(reinterpret_cast<const char*>(data), size);
  try {
    const ct2dem::dem::CrushScene scene = ct2dem::dem::ParseCrushScene(text, "fuzz.toml");
    (void)scene.ToJson().Dump();
  } catch (const ct2dem::Error&) {
  }
  return 0;
}
