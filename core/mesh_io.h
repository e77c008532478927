#pragma once
/// @file Reading the closed surface meshes users give, for every stage that takes them (shape
/// fits one, packing fills one): STL (ASCII and binary), OBJ (v / f lines) and PLY (ASCII,
/// binary little- and big-endian; any scalar type for the coordinates, any integer list for the
/// faces). Triangles only in the result (polygons are fanned from their first vertex); STL's
/// repeated triangle corners are merged by exact coordinates. Written to survive garbage input
/// (fuzz/fuzz_mesh.cc): every malformed file gives InvalidArgument naming the file and, in the
/// text formats, the line; a count announced by a header cannot make it allocate without bound.

#include <filesystem>
#include <string_view>

#include "core/shapes_schema.h"

namespace ct2dem {

/// True when `path` has one of the extensions ReadMeshFile reads (.stl, .obj, .ply; any case).
bool IsMeshFileName(const std::filesystem::path& path);

/// Reads the mesh in `path` by its extension. Coordinates are returned as stored (no units:
/// the caller says what they are). Messages start with "<stage>: <path>: ". Throws IoError when
/// the file does not exist or cannot be read; InvalidArgument for an unknown extension, a
/// malformed file, a coordinate that is not finite, a face that refers to a missing vertex or
/// has fewer than 3, and a file with no faces. Does not check that the surface is closed,
/// oriented or free of self-intersections (the stages do, with their own tolerances).
TriangleMesh ReadMeshFile(const std::filesystem::path& path, std::string_view stage);

}  // namespace ct2dem
