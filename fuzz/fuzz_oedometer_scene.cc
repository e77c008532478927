// Fuzz target: the oedometer scene TOML (dem/oedometer/scene.h, ParseScene in scene_file.cc).
// Any text must parse into a validated scene, which then serialises for provenance, or throw a
// ct2dem::Error.
#include <cstdint>
#include <string>

#include "core/error.h"
#include "dem/oedometer/scene.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const std::string text(reinterpret_cast<const char*>(data), size);
  try {
    const ct2dem::oedometer::SceneOptions scene = ct2dem::oedometer::ParseScene(text, "fuzz.toml");
    (void)scene.ToJson().Dump();
  } catch (const ct2dem::Error&) {
  }
  return 0;
}
