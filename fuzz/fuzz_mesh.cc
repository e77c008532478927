// Fuzz target: the surface-mesh reader of shape and packing (core/mesh_io.h: STL ASCII/binary,
// OBJ, PLY ASCII and binary of either byte order). Byte 0 % 3 picks the extension (.stl, .obj,
// .ply), the rest is the file. The reader must return a mesh of finite vertices whose faces index
// them, or throw a ct2dem::Error.
#include <cmath>
#include <cstdint>
#include <cstdlib>

#include "core/error.h"
#include "core/mesh_io.h"
#include "fuzz/temp_input.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  if (size < 1) return 0;
  static const char* const kNames[] = {"mesh.stl", "mesh.obj", "mesh.ply"};
  ct2dem::fuzz::TempInput tmp("mesh", kNames[data[0] % 3]);
  const auto path = tmp.Write(data + 1, size - 1);
  try {
    const ct2dem::TriangleMesh mesh = ct2dem::ReadMeshFile(path, "fuzz");
    for (const auto& p : mesh.vertices) {
      for (double c : p) {
        if (!std::isfinite(c)) std::abort();  // a NaN vertex would reach every later stage
      }
    }
    for (const auto& f : mesh.faces) {
      for (int32_t v : f) {
        if (v < 0 || static_cast<size_t>(v) >= mesh.vertices.size()) std::abort();
      }
    }
  } catch (const ct2dem::Error&) {
  }
  return 0;
}
