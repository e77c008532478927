#pragma once
/// @file Writing one grain's mesh as STL (`--stl`); files are written atomically. Mesh files
/// are read by core/mesh_io.h, the reader packing uses too.

#include <filesystem>

#include "core/shapes_schema.h"

namespace ct2dem::shape {

/// Writes `mesh` (any units; STL has none) as STL, binary or ASCII, under a temporary name
/// renamed when complete. Throws IoError.
void WriteStl(const std::filesystem::path& path, const TriangleMesh& mesh, bool binary = true);

}  // namespace ct2dem::shape
