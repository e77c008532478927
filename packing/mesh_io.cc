#include "packing/mesh_io.h"

#include <fmt/format.h>

#include <algorithm>
#include <cctype>
#include <charconv>
#include <cmath>
#include <cstring>
#include <fstream>
#include <map>
#include <sstream>
#include <string>
#include <string_view>
#include <vector>

#include "core/error.h"

namespace ct2dem::packing {
namespace {

namespace fs = std::filesystem;

// A hard cap on element counts announced by headers, so that a corrupt count cannot make us
// allocate without bound before the data runs out.
constexpr uint64_t kMaxElements = 200'000'000;

std::string ReadAll(const fs::path& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw IoError(fmt::format("packing: {}: cannot open the file", path.string()));
  std::ostringstream ss;
  ss << in.rdbuf();
  if (in.bad()) throw IoError(fmt::format("packing: {}: read error", path.string()));
  return ss.str();
}

class Parser {
 public:
  Parser(const fs::path& path, std::string_view text) : path_(path.string()), text_(text) {}

  [[noreturn]] void Fail(const std::string& why) const {
    throw InvalidArgument(fmt::format("packing: {}: line {}: {}", path_, line_, why));
  }
  // Next line without its end-of-line; false at the end of the text.
  bool NextLine(std::string_view* line) {
    if (pos_ >= text_.size()) return false;
    size_t end = text_.find('\n', pos_);
    if (end == std::string_view::npos) end = text_.size();
    std::string_view l = text_.substr(pos_, end - pos_);
    if (!l.empty() && l.back() == '\r') l.remove_suffix(1);
    pos_ = end + 1;
    ++line_;
    *line = l;
    return true;
  }
  static std::vector<std::string_view> Split(std::string_view line) {
    std::vector<std::string_view> out;
    size_t i = 0;
    while (i < line.size()) {
      while (i < line.size() && (line[i] == ' ' || line[i] == '\t')) ++i;
      size_t j = i;
      while (j < line.size() && line[j] != ' ' && line[j] != '\t') ++j;
      if (j > i) out.push_back(line.substr(i, j - i));
      i = j;
    }
    return out;
  }
  double Number(std::string_view token) const {
    double v = 0;
    auto [p, ec] = std::from_chars(token.data(), token.data() + token.size(), v);
    if (ec != std::errc() || p != token.data() + token.size() || !std::isfinite(v)) {
      Fail(fmt::format("'{}' is not a finite number", Clip(token)));
    }
    return v;
  }
  int64_t Integer(std::string_view token) const {
    int64_t v = 0;
    auto [p, ec] = std::from_chars(token.data(), token.data() + token.size(), v);
    if (ec != std::errc() || p != token.data() + token.size()) {
      Fail(fmt::format("'{}' is not an integer", Clip(token)));
    }
    return v;
  }
  static std::string Clip(std::string_view s) {
    std::string out(s.substr(0, 40));
    for (char& c : out) {
      if (static_cast<unsigned char>(c) < 32 || static_cast<unsigned char>(c) > 126) c = '?';
    }
    return out;
  }
  const std::string& path() const { return path_; }

 private:
  std::string path_;
  std::string_view text_;
  size_t pos_ = 0;
  int64_t line_ = 0;
};

// Merges exactly equal STL vertices so that the triangles share vertices.
class VertexMerger {
 public:
  int32_t Add(const std::array<double, 3>& p, TriangleMesh& mesh) {
    auto [it, inserted] = index_.try_emplace(p, static_cast<int32_t>(mesh.vertices.size()));
    if (inserted) mesh.vertices.push_back(p);
    return it->second;
  }

 private:
  std::map<std::array<double, 3>, int32_t> index_;
};

TriangleMesh ReadBinaryStl(const std::string& path, std::string_view data) {
  auto fail = [&](const std::string& why) {
    return InvalidArgument(fmt::format("packing: {}: binary STL: {}", path, why));
  };
  if (data.size() < 84) throw fail("shorter than the 84-byte header");
  uint32_t n = 0;
  std::memcpy(&n, data.data() + 80, 4);
  if (data.size() != 84 + 50ull * n) {
    throw fail(fmt::format("header announces {} triangles ({} bytes) but the file has {} bytes", n,
                           84 + 50ull * n, data.size()));
  }
  TriangleMesh mesh;
  VertexMerger merger;
  mesh.faces.reserve(n);
  for (uint64_t t = 0; t < n; ++t) {
    const char* rec = data.data() + 84 + 50 * t + 12;  // skip the normal
    std::array<int32_t, 3> face{};
    for (int k = 0; k < 3; ++k) {
      float xyz[3];
      std::memcpy(xyz, rec + 12 * k, 12);
      std::array<double, 3> p{xyz[0], xyz[1], xyz[2]};
      for (double c : p) {
        if (!std::isfinite(c)) throw fail(fmt::format("triangle {} has a non-finite vertex", t));
      }
      face[static_cast<size_t>(k)] = merger.Add(p, mesh);
    }
    mesh.faces.push_back(face);
  }
  return mesh;
}

TriangleMesh ReadAsciiStl(Parser& parser) {
  TriangleMesh mesh;
  VertexMerger merger;
  std::string_view line;
  std::vector<int32_t> loop;
  bool in_loop = false, saw_solid = false, saw_end = false;
  while (parser.NextLine(&line)) {
    auto tok = Parser::Split(line);
    if (tok.empty()) continue;
    if (tok[0] == "solid") {
      saw_solid = true;
    } else if (tok[0] == "facet" || tok[0] == "endfacet") {
      continue;
    } else if (tok[0] == "outer") {
      if (in_loop) parser.Fail("'outer loop' inside a loop");
      in_loop = true;
      loop.clear();
    } else if (tok[0] == "vertex") {
      if (!in_loop) parser.Fail("'vertex' outside 'outer loop'");
      if (tok.size() != 4) parser.Fail("'vertex' needs 3 coordinates");
      loop.push_back(
          merger.Add({parser.Number(tok[1]), parser.Number(tok[2]), parser.Number(tok[3])}, mesh));
    } else if (tok[0] == "endloop") {
      if (!in_loop || loop.size() != 3) parser.Fail("a facet loop must have exactly 3 vertices");
      mesh.faces.push_back({loop[0], loop[1], loop[2]});
      in_loop = false;
    } else if (tok[0] == "endsolid") {
      saw_end = true;
      break;
    } else {
      parser.Fail(fmt::format("unexpected '{}' in ASCII STL", Parser::Clip(tok[0])));
    }
  }
  if (!saw_solid || !saw_end || in_loop) parser.Fail("incomplete ASCII STL (no 'endsolid')");
  return mesh;
}

TriangleMesh ReadStl(const fs::path& path, const std::string& data) {
  // Binary files may also start with "solid"; the size check decides.
  if (data.size() >= 84) {
    uint32_t n = 0;
    std::memcpy(&n, data.data() + 80, 4);
    if (data.size() == 84 + 50ull * n) return ReadBinaryStl(path.string(), data);
  }
  if (data.compare(0, 5, "solid") == 0) {
    Parser parser(path, data);
    return ReadAsciiStl(parser);
  }
  return ReadBinaryStl(path.string(), data);
}

TriangleMesh ReadObj(const fs::path& path, const std::string& data) {
  Parser parser(path, data);
  TriangleMesh mesh;
  std::string_view line;
  std::vector<int32_t> poly;
  while (parser.NextLine(&line)) {
    auto tok = Parser::Split(line);
    if (tok.empty() || tok[0][0] == '#') continue;
    if (tok[0] == "v") {
      if (tok.size() < 4 || tok.size() > 5) parser.Fail("'v' needs 3 coordinates");
      if (mesh.vertices.size() >= kMaxElements) parser.Fail("too many vertices");
      mesh.vertices.push_back(
          {parser.Number(tok[1]), parser.Number(tok[2]), parser.Number(tok[3])});
    } else if (tok[0] == "f") {
      if (tok.size() < 4) parser.Fail("a face needs at least 3 vertices");
      poly.clear();
      for (size_t k = 1; k < tok.size(); ++k) {
        std::string_view t = tok[k].substr(0, tok[k].find('/'));
        int64_t idx = parser.Integer(t);
        const auto nv = static_cast<int64_t>(mesh.vertices.size());
        // OBJ indices are 1-based; negative ones count back from the last vertex read.
        int64_t v = idx > 0 ? idx - 1 : nv + idx;
        if (idx == 0 || v < 0 || v >= nv) {
          parser.Fail(fmt::format("face refers to vertex {} but {} are defined", idx, nv));
        }
        poly.push_back(static_cast<int32_t>(v));
      }
      if (mesh.faces.size() + poly.size() >= kMaxElements) parser.Fail("too many faces");
      for (size_t k = 1; k + 1 < poly.size(); ++k)
        mesh.faces.push_back({poly[0], poly[k], poly[k + 1]});
    }
    // Other statements (vn, vt, g, o, s, usemtl, mtllib, l, ...) do not change the surface.
  }
  return mesh;
}

struct PlyProperty {
  std::string name;
  bool list = false;
};
struct PlyElement {
  std::string name;
  uint64_t count = 0;
  std::vector<PlyProperty> properties;
};

TriangleMesh ReadPly(const fs::path& path, const std::string& data) {
  Parser parser(path, data);
  std::string_view line;
  if (!parser.NextLine(&line) || line != "ply") parser.Fail("not a PLY file (no 'ply' magic)");
  std::vector<PlyElement> elements;
  bool ascii = false, header_done = false;
  while (parser.NextLine(&line)) {
    auto tok = Parser::Split(line);
    if (tok.empty()) continue;
    if (tok[0] == "format") {
      if (tok.size() != 3) parser.Fail("bad 'format' line");
      if (tok[1] != "ascii")
        parser.Fail(
            fmt::format("PLY format '{}' is not supported (ASCII only)", Parser::Clip(tok[1])));
      ascii = true;
    } else if (tok[0] == "comment" || tok[0] == "obj_info") {
      continue;
    } else if (tok[0] == "element") {
      if (tok.size() != 3) parser.Fail("bad 'element' line");
      int64_t n = parser.Integer(tok[2]);
      if (n < 0 || static_cast<uint64_t>(n) > kMaxElements) parser.Fail("bad element count");
      elements.push_back({std::string(tok[1]), static_cast<uint64_t>(n), {}});
    } else if (tok[0] == "property") {
      if (elements.empty()) parser.Fail("'property' before any 'element'");
      if (tok.size() == 5 && tok[1] == "list") {
        elements.back().properties.push_back({std::string(tok[4]), true});
      } else if (tok.size() == 3) {
        elements.back().properties.push_back({std::string(tok[2]), false});
      } else {
        parser.Fail("bad 'property' line");
      }
    } else if (tok[0] == "end_header") {
      header_done = true;
      break;
    } else {
      parser.Fail(fmt::format("unexpected '{}' in the PLY header", Parser::Clip(tok[0])));
    }
  }
  if (!header_done) parser.Fail("PLY header has no 'end_header'");
  if (!ascii) parser.Fail("PLY header has no 'format ascii 1.0'");
  TriangleMesh mesh;
  bool have_vertices = false, have_faces = false;
  for (const PlyElement& e : elements) {
    int ix = -1, iy = -1, iz = -1, ilist = -1;
    for (size_t k = 0; k < e.properties.size(); ++k) {
      const PlyProperty& p = e.properties[k];
      if (!p.list && p.name == "x") ix = static_cast<int>(k);
      if (!p.list && p.name == "y") iy = static_cast<int>(k);
      if (!p.list && p.name == "z") iz = static_cast<int>(k);
      if (p.list && (p.name == "vertex_indices" || p.name == "vertex_index") && ilist < 0) {
        ilist = static_cast<int>(k);
      }
    }
    const bool is_vertex = e.name == "vertex", is_face = e.name == "face";
    if (is_vertex && (ix < 0 || iy < 0 || iz < 0)) parser.Fail("vertex element lacks x, y, z");
    if (is_face && ilist < 0) parser.Fail("face element lacks a vertex_indices list");
    if (is_vertex) have_vertices = true;
    if (is_face) {
      if (!have_vertices) parser.Fail("face element before the vertex element");
      have_faces = true;
    }
    for (uint64_t r = 0; r < e.count; ++r) {
      if (!parser.NextLine(&line))
        parser.Fail(fmt::format("file ends inside element '{}'", Parser::Clip(e.name)));
      auto tok = Parser::Split(line);
      size_t t = 0;
      std::array<double, 3> xyz{};
      std::vector<int32_t> poly;
      for (size_t k = 0; k < e.properties.size(); ++k) {
        if (e.properties[k].list) {
          if (t >= tok.size()) parser.Fail("missing list count");
          int64_t n = parser.Integer(tok[t++]);
          if (n < 0 || t + static_cast<size_t>(n) > tok.size())
            parser.Fail("list runs past the line");
          for (int64_t q = 0; q < n; ++q) {
            if (static_cast<int>(k) == ilist && is_face) {
              int64_t v = parser.Integer(tok[t]);
              if (v < 0 || v >= static_cast<int64_t>(mesh.vertices.size())) {
                parser.Fail(fmt::format("face refers to vertex {} of {}", v, mesh.vertices.size()));
              }
              poly.push_back(static_cast<int32_t>(v));
            }
            ++t;
          }
        } else {
          if (t >= tok.size()) parser.Fail("missing property value");
          double v = parser.Number(tok[t++]);
          if (static_cast<int>(k) == ix) xyz[0] = v;
          if (static_cast<int>(k) == iy) xyz[1] = v;
          if (static_cast<int>(k) == iz) xyz[2] = v;
        }
      }
      if (t != tok.size()) parser.Fail("extra values on the line");
      if (is_vertex) mesh.vertices.push_back(xyz);
      if (is_face) {
        if (poly.size() < 3) parser.Fail("a face needs at least 3 vertices");
        for (size_t k = 1; k + 1 < poly.size(); ++k)
          mesh.faces.push_back({poly[0], poly[k], poly[k + 1]});
      }
    }
  }
  if (!have_vertices || !have_faces) parser.Fail("PLY file needs 'vertex' and 'face' elements");
  return mesh;
}

}  // namespace

TriangleMesh ReadMeshFile(const fs::path& path) {
  std::string ext = path.extension().string();
  std::transform(ext.begin(), ext.end(), ext.begin(),
                 [](unsigned char c) { return std::tolower(c); });
  if (ext != ".stl" && ext != ".obj" && ext != ".ply") {
    throw InvalidArgument(
        fmt::format("packing: {}: unknown input type '{}' (expected shapes.h5, .stl, .obj or .ply)",
                    path.string(), ext));
  }
  std::error_code ec;
  if (!fs::is_regular_file(path, ec)) {
    throw IoError(fmt::format("packing: {}: no such file", path.string()));
  }
  const std::string data = ReadAll(path);
  TriangleMesh mesh;
  if (ext == ".stl") mesh = ReadStl(path, data);
  if (ext == ".obj") mesh = ReadObj(path, data);
  if (ext == ".ply") mesh = ReadPly(path, data);
  if (mesh.faces.empty()) {
    throw InvalidArgument(fmt::format("packing: {}: the file has no faces", path.string()));
  }
  return mesh;
}

}  // namespace ct2dem::packing
