#pragma once
/// @file Readers of single closed surface meshes given by users: STL (ASCII and binary), OBJ and
/// ASCII PLY. Triangles only in the result (polygons are fanned); STL vertices are merged by exact
/// coordinates. Written to survive garbage input: every malformed file gives InvalidArgument.

#include <filesystem>

#include "core/shapes_schema.h"

namespace ct2dem::packing {

/// Reads `path` by its extension (.stl, .obj, .ply, case-insensitive). Coordinates are taken as
/// metres. Throws IoError when the file cannot be read, InvalidArgument ("packing: FILE: line N:
/// ...") for an unknown extension or a malformed file. Does not check closedness (CheckMesh does).
TriangleMesh ReadMeshFile(const std::filesystem::path& path);

}  // namespace ct2dem::packing
