#include "core/mesh_io.h"

#include <fmt/format.h>

#include <algorithm>
#include <array>
#include <bit>
#include <cctype>
#include <charconv>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <fstream>
#include <functional>
#include <map>
#include <sstream>
#include <string>
#include <vector>

#include "core/error.h"

namespace ct2dem {
namespace {

namespace fs = std::filesystem;
using Vec3 = std::array<double, 3>;

// A hard cap on element counts announced by headers, so that a corrupt count cannot make us
// allocate or loop without bound before the data runs out (and face indices are int32).
constexpr uint64_t kMaxElements = 200'000'000;

std::string Lower(std::string_view s) {
  std::string out(s);
  for (char& c : out) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  return out;
}

// At most 40 printable characters of `s`, for quoting garbage in a message.
std::string Clip(std::string_view s) {
  std::string out(s.substr(0, 40));
  for (char& c : out) {
    if (static_cast<unsigned char>(c) < 32 || static_cast<unsigned char>(c) > 126) c = '?';
  }
  return out;
}

std::string ReadAll(const fs::path& path, std::string_view stage) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw IoError(fmt::format("{}: {}: cannot open the mesh file", stage, path.string()));
  std::ostringstream ss;
  ss << in.rdbuf();
  if (in.bad()) throw IoError(fmt::format("{}: {}: read error", stage, path.string()));
  return ss.str();
}

// The text of a file, line by line, with the line number for messages.
class Parser {
 public:
  Parser(std::string prefix, std::string_view text, size_t pos = 0, int64_t line = 0)
      : prefix_(std::move(prefix)), text_(text), pos_(pos), line_(line) {}

  [[noreturn]] void Fail(const std::string& why) const {
    throw InvalidArgument(fmt::format("{}: line {}: {}", prefix_, line_, why));
  }
  // Next line without its end of line; false at the end of the text.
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
  size_t pos() const { return pos_; }
  int64_t line() const { return line_; }

 private:
  std::string prefix_;
  std::string_view text_;
  size_t pos_ = 0;
  int64_t line_ = 0;
};

// Merges exactly equal STL corners so that the triangles share vertices.
class VertexMerger {
 public:
  int32_t Add(const Vec3& p, TriangleMesh& mesh) {
    auto [it, inserted] = index_.try_emplace(p, static_cast<int32_t>(mesh.vertices.size()));
    if (inserted) mesh.vertices.push_back(p);
    return it->second;
  }

 private:
  std::map<Vec3, int32_t> index_;
};

// Appends a polygon fanned into triangles; `poly` holds valid vertex indices.
void AddPolygon(const std::vector<int32_t>& poly, TriangleMesh& mesh) {
  for (size_t k = 1; k + 1 < poly.size(); ++k)
    mesh.faces.push_back({poly[0], poly[k], poly[k + 1]});
}

TriangleMesh ReadBinaryStl(const std::string& prefix, std::string_view data) {
  auto fail = [&](const std::string& why) {
    return InvalidArgument(fmt::format("{}: binary STL: {}", prefix, why));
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
      const Vec3 p{xyz[0], xyz[1], xyz[2]};
      for (double c : p) {
        if (!std::isfinite(c)) throw fail(fmt::format("triangle {} has a non-finite vertex", t));
      }
      face[static_cast<size_t>(k)] = merger.Add(p, mesh);
    }
    mesh.faces.push_back(face);
  }
  return mesh;
}

// ASCII STL; keywords in any case (some CAD exporters write them in capitals).
TriangleMesh ReadAsciiStl(Parser& parser) {
  TriangleMesh mesh;
  VertexMerger merger;
  std::string_view line;
  std::vector<int32_t> loop;
  bool in_loop = false, saw_solid = false, saw_end = false;
  while (parser.NextLine(&line)) {
    auto tok = Parser::Split(line);
    if (tok.empty()) continue;
    const std::string key = Lower(tok[0]);
    if (key == "solid") {
      saw_solid = true;
    } else if (key == "facet" || key == "endfacet") {
      continue;
    } else if (key == "outer") {
      if (in_loop) parser.Fail("'outer loop' inside a loop");
      in_loop = true;
      loop.clear();
    } else if (key == "vertex") {
      if (!in_loop) parser.Fail("'vertex' outside 'outer loop'");
      if (tok.size() != 4) parser.Fail("'vertex' needs 3 coordinates");
      if (loop.size() >= 3) parser.Fail("a facet loop must have exactly 3 vertices");
      loop.push_back(
          merger.Add({parser.Number(tok[1]), parser.Number(tok[2]), parser.Number(tok[3])}, mesh));
    } else if (key == "endloop") {
      if (!in_loop || loop.size() != 3) parser.Fail("a facet loop must have exactly 3 vertices");
      mesh.faces.push_back({loop[0], loop[1], loop[2]});
      in_loop = false;
    } else if (key == "endsolid") {
      saw_end = true;
      break;
    } else {
      parser.Fail(fmt::format("unexpected '{}' in ASCII STL", Clip(tok[0])));
    }
  }
  if (!saw_solid || !saw_end || in_loop) parser.Fail("incomplete ASCII STL (no 'endsolid')");
  return mesh;
}

TriangleMesh ReadStl(const std::string& prefix, const std::string& data) {
  // Binary files may also start with "solid"; the size check decides.
  if (data.size() >= 84) {
    uint32_t n = 0;
    std::memcpy(&n, data.data() + 80, 4);
    if (data.size() == 84 + 50ull * n) return ReadBinaryStl(prefix, data);
  }
  if (Lower(std::string_view(data).substr(0, 5)) == "solid") {
    Parser parser(prefix, data);
    return ReadAsciiStl(parser);
  }
  return ReadBinaryStl(prefix, data);
}

TriangleMesh ReadObj(const std::string& prefix, const std::string& data) {
  Parser parser(prefix, data);
  TriangleMesh mesh;
  std::string_view line;
  std::vector<int32_t> poly;
  while (parser.NextLine(&line)) {
    auto tok = Parser::Split(line);
    if (tok.empty() || tok[0][0] == '#') continue;
    if (tok[0] == "v") {
      // x y z, optionally w or (a common extension) r g b colours after them.
      if (tok.size() != 4 && tok.size() != 5 && tok.size() != 7) {
        parser.Fail("'v' needs 3 coordinates");
      }
      if (mesh.vertices.size() >= kMaxElements) parser.Fail("too many vertices");
      mesh.vertices.push_back(
          {parser.Number(tok[1]), parser.Number(tok[2]), parser.Number(tok[3])});
    } else if (tok[0] == "f") {
      if (tok.size() < 4) parser.Fail("a face needs at least 3 vertices");
      poly.clear();
      for (size_t k = 1; k < tok.size(); ++k) {
        const std::string_view t = tok[k].substr(0, tok[k].find('/'));  // "7/3/2" → 7
        const int64_t idx = parser.Integer(t);
        const auto nv = static_cast<int64_t>(mesh.vertices.size());
        // OBJ indices are 1-based; negative ones count back from the last vertex read.
        const int64_t v = idx > 0 ? idx - 1 : nv + idx;
        if (idx == 0 || v < 0 || v >= nv) {
          parser.Fail(fmt::format("face refers to vertex {} but {} are defined", idx, nv));
        }
        poly.push_back(static_cast<int32_t>(v));
      }
      if (mesh.faces.size() + poly.size() >= kMaxElements) parser.Fail("too many faces");
      AddPolygon(poly, mesh);
    }
    // Other statements (vn, vt, g, o, s, usemtl, mtllib, l, ...) do not change the surface.
  }
  return mesh;
}

// --- PLY ---------------------------------------------------------------------------------

enum class PlyType { kNone, kInt8, kUInt8, kInt16, kUInt16, kInt32, kUInt32, kFloat32, kFloat64 };

PlyType ParsePlyType(std::string_view t) {
  if (t == "char" || t == "int8") return PlyType::kInt8;
  if (t == "uchar" || t == "uint8") return PlyType::kUInt8;
  if (t == "short" || t == "int16") return PlyType::kInt16;
  if (t == "ushort" || t == "uint16") return PlyType::kUInt16;
  if (t == "int" || t == "int32") return PlyType::kInt32;
  if (t == "uint" || t == "uint32") return PlyType::kUInt32;
  if (t == "float" || t == "float32") return PlyType::kFloat32;
  if (t == "double" || t == "float64") return PlyType::kFloat64;
  return PlyType::kNone;
}

size_t PlySize(PlyType t) {
  switch (t) {
    case PlyType::kInt8:
    case PlyType::kUInt8:
      return 1;
    case PlyType::kInt16:
    case PlyType::kUInt16:
      return 2;
    case PlyType::kInt32:
    case PlyType::kUInt32:
    case PlyType::kFloat32:
      return 4;
    case PlyType::kFloat64:
      return 8;
    case PlyType::kNone:
      break;
  }
  return 0;
}

bool PlyIsInteger(PlyType t) { return t != PlyType::kFloat32 && t != PlyType::kFloat64; }

template <typename T>
double As(const unsigned char* b) {
  T v;
  std::memcpy(&v, b, sizeof v);
  return static_cast<double>(v);
}

// One value of type `t` at `p`, byte-swapped when the file's order is not this machine's.
double PlyValue(PlyType t, const char* p, bool swap) {
  unsigned char b[8];
  const size_t n = PlySize(t);
  std::memcpy(b, p, n);
  if (swap) std::reverse(b, b + n);
  switch (t) {
    case PlyType::kInt8:
      return As<int8_t>(b);
    case PlyType::kUInt8:
      return As<uint8_t>(b);
    case PlyType::kInt16:
      return As<int16_t>(b);
    case PlyType::kUInt16:
      return As<uint16_t>(b);
    case PlyType::kInt32:
      return As<int32_t>(b);
    case PlyType::kUInt32:
      return As<uint32_t>(b);
    case PlyType::kFloat32:
      return As<float>(b);
    case PlyType::kFloat64:
      return As<double>(b);
    case PlyType::kNone:
      break;
  }
  return 0;
}

struct PlyProperty {
  std::string name;
  PlyType type = PlyType::kNone;        // the value's type, or a list's item type
  PlyType count_type = PlyType::kNone;  // a list's count type; kNone for a scalar
  bool list() const { return count_type != PlyType::kNone; }
};
struct PlyElement {
  std::string name;
  uint64_t count = 0;
  std::vector<PlyProperty> properties;
  int ix = -1, iy = -1, iz = -1, ilist = -1;  // x, y, z; the face's vertex_indices list
};

enum class PlyFormat { kAscii, kBinaryLittle, kBinaryBig };

// The elements of a PLY file, read the same way whatever its format, into `mesh`.
class PlyReader {
 public:
  PlyReader(std::string prefix, const std::string& data)
      : prefix_(std::move(prefix)), data_(data) {}

  TriangleMesh Read() {
    Parser header(prefix_, data_);
    ReadHeader(header);
    line_ = header.line();
    pos_ = header.pos();
    TriangleMesh mesh;
    bool have_vertices = false, have_faces = false;
    Parser text(prefix_, data_, pos_, line_);
    for (const PlyElement& e : elements_) {
      if (e.properties.empty() && format_ != PlyFormat::kAscii) continue;  // nothing to read
      const bool is_vertex = e.name == "vertex", is_face = e.name == "face";
      if (is_vertex && (e.ix < 0 || e.iy < 0 || e.iz < 0)) Fail("vertex element lacks x, y, z");
      if (is_face && e.ilist < 0) Fail("face element lacks a vertex_indices list");
      if (is_vertex) have_vertices = true;
      if (is_face) {
        if (!have_vertices) Fail("face element before the vertex element");
        have_faces = true;
      }
      for (uint64_t r = 0; r < e.count; ++r) {
        if (format_ == PlyFormat::kAscii) {
          AsciiRow(text, e, is_vertex, is_face, mesh);
        } else {
          BinaryRow(e, is_vertex, is_face, r, mesh);
        }
      }
    }
    if (!have_vertices || !have_faces) Fail("PLY file needs 'vertex' and 'face' elements");
    return mesh;
  }

 private:
  [[noreturn]] void Fail(const std::string& why) const {
    if (format_ == PlyFormat::kAscii) {
      throw InvalidArgument(fmt::format("{}: {}", prefix_, why));
    }
    throw InvalidArgument(fmt::format("{}: binary PLY: {}", prefix_, why));
  }

  void ReadHeader(Parser& parser) {
    std::string_view line;
    if (!parser.NextLine(&line) || line != "ply") parser.Fail("not a PLY file (no 'ply' magic)");
    bool have_format = false, header_done = false;
    while (parser.NextLine(&line)) {
      auto tok = Parser::Split(line);
      if (tok.empty()) continue;
      if (tok[0] == "format") {
        if (tok.size() != 3) parser.Fail("bad 'format' line");
        if (tok[1] == "ascii") {
          format_ = PlyFormat::kAscii;
        } else if (tok[1] == "binary_little_endian") {
          format_ = PlyFormat::kBinaryLittle;
        } else if (tok[1] == "binary_big_endian") {
          format_ = PlyFormat::kBinaryBig;
        } else {
          parser.Fail(
              fmt::format("PLY format '{}' is not ascii, binary_little_endian or "
                          "binary_big_endian",
                          Clip(tok[1])));
        }
        have_format = true;
      } else if (tok[0] == "comment" || tok[0] == "obj_info") {
        continue;
      } else if (tok[0] == "element") {
        if (tok.size() != 3) parser.Fail("bad 'element' line");
        const int64_t n = parser.Integer(tok[2]);
        if (n < 0 || static_cast<uint64_t>(n) > kMaxElements) {
          parser.Fail(fmt::format("bad element count {} (at most {})", n, kMaxElements));
        }
        elements_.push_back({std::string(tok[1]), static_cast<uint64_t>(n), {}});
      } else if (tok[0] == "property") {
        if (elements_.empty()) parser.Fail("'property' before any 'element'");
        PlyElement& e = elements_.back();
        PlyProperty p;
        if (tok.size() == 5 && tok[1] == "list") {
          p.count_type = ParsePlyType(tok[2]);
          p.type = ParsePlyType(tok[3]);
          p.name = std::string(tok[4]);
          if (p.count_type == PlyType::kNone || p.type == PlyType::kNone) {
            parser.Fail(
                fmt::format("unknown type in 'property list {} {}'", Clip(tok[2]), Clip(tok[3])));
          }
          if (!PlyIsInteger(p.count_type)) parser.Fail("a list's count must be of an integer type");
          if ((p.name == "vertex_indices" || p.name == "vertex_index") && e.ilist < 0) {
            if (!PlyIsInteger(p.type)) parser.Fail("vertex indices must be of an integer type");
            e.ilist = static_cast<int>(e.properties.size());
          }
        } else if (tok.size() == 3) {
          p.type = ParsePlyType(tok[1]);
          p.name = std::string(tok[2]);
          if (p.type == PlyType::kNone) {
            parser.Fail(fmt::format("unknown property type '{}'", Clip(tok[1])));
          }
          const int k = static_cast<int>(e.properties.size());
          if (p.name == "x") e.ix = k;
          if (p.name == "y") e.iy = k;
          if (p.name == "z") e.iz = k;
        } else {
          parser.Fail("bad 'property' line");
        }
        e.properties.push_back(p);
      } else if (tok[0] == "end_header") {
        header_done = true;
        break;
      } else {
        parser.Fail(fmt::format("unexpected '{}' in the PLY header", Clip(tok[0])));
      }
    }
    if (!header_done) parser.Fail("PLY header has no 'end_header'");
    if (!have_format) parser.Fail("PLY header has no 'format' line");
  }

  // Checks and appends one vertex or face read from a row.
  void Commit(bool is_vertex, bool is_face, const Vec3& xyz, const std::vector<int64_t>& poly,
              TriangleMesh& mesh, const std::function<void(const std::string&)>& fail) {
    if (is_vertex) {
      for (double c : xyz) {
        if (!std::isfinite(c)) fail("a vertex coordinate is not finite");
      }
      mesh.vertices.push_back(xyz);
    }
    if (is_face) {
      if (poly.size() < 3) fail("a face needs at least 3 vertices");
      if (mesh.faces.size() + poly.size() >= kMaxElements) fail("too many faces");
      face_.clear();
      for (int64_t v : poly) {
        if (v < 0 || v >= static_cast<int64_t>(mesh.vertices.size())) {
          fail(fmt::format("face refers to vertex {} of {}", v, mesh.vertices.size()));
        }
        face_.push_back(static_cast<int32_t>(v));
      }
      AddPolygon(face_, mesh);
    }
  }

  void AsciiRow(Parser& text, const PlyElement& e, bool is_vertex, bool is_face,
                TriangleMesh& mesh) {
    std::string_view line;
    if (!text.NextLine(&line)) {
      text.Fail(fmt::format("file ends inside element '{}'", Clip(e.name)));
    }
    auto tok = Parser::Split(line);
    size_t t = 0;
    Vec3 xyz{};
    poly_.clear();
    for (size_t k = 0; k < e.properties.size(); ++k) {
      const PlyProperty& p = e.properties[k];
      if (p.list()) {
        if (t >= tok.size()) text.Fail("missing list count");
        const int64_t n = text.Integer(tok[t++]);
        if (n < 0 || t + static_cast<size_t>(n) > tok.size()) text.Fail("list runs past the line");
        for (int64_t q = 0; q < n; ++q, ++t) {
          if (is_face && static_cast<int>(k) == e.ilist) poly_.push_back(text.Integer(tok[t]));
        }
      } else {
        if (t >= tok.size()) text.Fail("missing property value");
        const double v = text.Number(tok[t++]);
        if (static_cast<int>(k) == e.ix) xyz[0] = v;
        if (static_cast<int>(k) == e.iy) xyz[1] = v;
        if (static_cast<int>(k) == e.iz) xyz[2] = v;
      }
    }
    if (t != tok.size()) text.Fail("extra values on the line");
    Commit(is_vertex, is_face, xyz, poly_, mesh, [&](const std::string& why) { text.Fail(why); });
  }

  void BinaryRow(const PlyElement& e, bool is_vertex, bool is_face, uint64_t row,
                 TriangleMesh& mesh) {
    constexpr bool kLittleHost = std::endian::native == std::endian::little;
    const bool swap = (format_ == PlyFormat::kBinaryLittle) != kLittleHost;
    auto fail = [&](const std::string& why) {
      Fail(fmt::format("element '{}' {}: {}", Clip(e.name), row, why));
    };
    auto take = [&](PlyType t) {
      const size_t n = PlySize(t);
      if (data_.size() - pos_ < n) fail("the file ends inside it (truncated)");
      const double v = PlyValue(t, data_.data() + pos_, swap);
      pos_ += n;
      return v;
    };
    Vec3 xyz{};
    poly_.clear();
    for (size_t k = 0; k < e.properties.size(); ++k) {
      const PlyProperty& p = e.properties[k];
      if (p.list()) {
        const double count = take(p.count_type);  // an integer type: exact in a double
        if (count < 0) fail(fmt::format("a list of {} items", count));
        const auto n = static_cast<uint64_t>(count);
        const size_t item = PlySize(p.type);
        if ((data_.size() - pos_) / item < n) fail("the file ends inside it (truncated)");
        if (is_face && static_cast<int>(k) == e.ilist) {
          for (uint64_t q = 0; q < n; ++q) poly_.push_back(static_cast<int64_t>(take(p.type)));
        } else {
          pos_ += n * item;
        }
      } else {
        const double v = take(p.type);
        if (static_cast<int>(k) == e.ix) xyz[0] = v;
        if (static_cast<int>(k) == e.iy) xyz[1] = v;
        if (static_cast<int>(k) == e.iz) xyz[2] = v;
      }
    }
    Commit(is_vertex, is_face, xyz, poly_, mesh, fail);
  }

  std::string prefix_;
  const std::string& data_;
  PlyFormat format_ = PlyFormat::kAscii;
  std::vector<PlyElement> elements_;
  size_t pos_ = 0;
  int64_t line_ = 0;
  std::vector<int64_t> poly_;
  std::vector<int32_t> face_;
};

}  // namespace

bool IsMeshFileName(const fs::path& path) {
  const std::string ext = Lower(path.extension().string());
  return ext == ".stl" || ext == ".obj" || ext == ".ply";
}

TriangleMesh ReadMeshFile(const fs::path& path, std::string_view stage) {
  const std::string prefix = fmt::format("{}: {}", stage, path.string());
  const std::string ext = Lower(path.extension().string());
  if (!IsMeshFileName(path)) {
    throw InvalidArgument(
        fmt::format("{}: unknown mesh file type '{}' (expected .stl, .obj or .ply)", prefix, ext));
  }
  std::error_code ec;
  if (!fs::is_regular_file(path, ec)) throw IoError(fmt::format("{}: no such file", prefix));
  const std::string data = ReadAll(path, stage);
  TriangleMesh mesh;
  if (ext == ".stl") mesh = ReadStl(prefix, data);
  if (ext == ".obj") mesh = ReadObj(prefix, data);
  if (ext == ".ply") mesh = PlyReader(prefix, data).Read();
  if (mesh.faces.empty()) throw InvalidArgument(fmt::format("{}: the file has no faces", prefix));
  return mesh;
}

}  // namespace ct2dem
