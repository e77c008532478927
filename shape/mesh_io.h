#pragma once
/// @file Triangle-mesh files: STL (ASCII or binary) writing, and reading STL (ASCII/binary), OBJ
/// (v / f lines, polygons fanned into triangles) and PLY (ASCII or binary little-endian, vertex
/// x y z as float or double, faces as lists). Files are written atomically.

#include <filesystem>

#include "core/shapes_schema.h"

namespace ct2dem::shape {

/// Writes `mesh` (any units; STL has none) as STL, binary or ASCII, under a temporary name
/// renamed when complete. Throws IoError.
void WriteStl(const std::filesystem::path& path, const TriangleMesh& mesh, bool binary = true);

/// Reads a mesh by extension (.stl, .obj, .ply; case-insensitive). STL's duplicated vertices
/// are merged exactly. Throws IoError when the file cannot be read, InvalidArgument when it is
/// malformed or of an unknown extension.
TriangleMesh ReadMeshFile(const std::filesystem::path& path);

}  // namespace ct2dem::shape
