#include "shape/mesh_io.h"

#include <fmt/format.h>

#include <algorithm>
#include <cctype>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <fstream>
#include <map>
#include <sstream>
#include <string>

#include "core/atomic_file.h"
#include "core/error.h"

namespace ct2dem::shape {
namespace {

using Vec3 = std::array<double, 3>;

Vec3 FaceNormal(const Vec3& a, const Vec3& b, const Vec3& c) {
  const Vec3 u{b[0] - a[0], b[1] - a[1], b[2] - a[2]}, v{c[0] - a[0], c[1] - a[1], c[2] - a[2]};
  Vec3 n{u[1] * v[2] - u[2] * v[1], u[2] * v[0] - u[0] * v[2], u[0] * v[1] - u[1] * v[0]};
  const double len = std::sqrt(n[0] * n[0] + n[1] * n[1] + n[2] * n[2]);
  if (len > 0) {
    for (double& x : n) x /= len;
  }
  return n;
}

std::string Lower(std::string s) {
  for (char& ch : s) ch = static_cast<char>(std::tolower(static_cast<unsigned char>(ch)));
  return s;
}

[[noreturn]] void Malformed(const std::filesystem::path& path, const std::string& what) {
  throw InvalidArgument(fmt::format("shape: {}: {}", path.string(), what));
}

std::string ReadAll(const std::filesystem::path& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw IoError(fmt::format("shape: {}: cannot open mesh file", path.string()));
  std::ostringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

// Merges identical vertices of a triangle soup (STL stores every triangle's corners).
TriangleMesh FromSoup(const std::vector<Vec3>& corners) {
  TriangleMesh m;
  std::map<Vec3, int32_t> index;
  for (size_t i = 0; i + 2 < corners.size(); i += 3) {
    std::array<int32_t, 3> f{};
    for (size_t k = 0; k < 3; ++k) {
      auto [it, inserted] = index.emplace(corners[i + k], static_cast<int32_t>(m.vertices.size()));
      if (inserted) m.vertices.push_back(corners[i + k]);
      f[k] = it->second;
    }
    m.faces.push_back(f);
  }
  return m;
}

TriangleMesh ReadStl(const std::filesystem::path& path, const std::string& data) {
  std::vector<Vec3> corners;
  // Binary when the size matches the triangle count (ASCII files can also start "solid").
  if (data.size() >= 84) {
    uint32_t count = 0;
    std::memcpy(&count, data.data() + 80, 4);
    if (data.size() == 84 + 50 * static_cast<size_t>(count)) {
      for (uint32_t t = 0; t < count; ++t) {
        const char* p = data.data() + 84 + 50 * static_cast<size_t>(t) + 12;
        for (int k = 0; k < 3; ++k) {
          float xyz[3];
          std::memcpy(xyz, p + 12 * k, 12);
          if (!std::isfinite(xyz[0]) || !std::isfinite(xyz[1]) || !std::isfinite(xyz[2])) {
            Malformed(path, fmt::format("binary STL triangle {} has a non-finite vertex", t));
          }
          corners.push_back({xyz[0], xyz[1], xyz[2]});
        }
      }
      return FromSoup(corners);
    }
  }
  std::istringstream in(data);
  std::string word;
  while (in >> word) {
    if (Lower(word) == "vertex") {
      Vec3 v{};
      if (!(in >> v[0] >> v[1] >> v[2])) Malformed(path, "bad STL vertex line");
      corners.push_back(v);
    }
  }
  if (corners.empty() || corners.size() % 3 != 0) {
    Malformed(path, fmt::format("STL has {} vertices, not a multiple of 3", corners.size()));
  }
  return FromSoup(corners);
}

TriangleMesh ReadObj(const std::filesystem::path& path, const std::string& data) {
  TriangleMesh m;
  std::istringstream in(data);
  std::string line;
  int line_no = 0;
  while (std::getline(in, line)) {
    ++line_no;
    std::istringstream ls(line);
    std::string tag;
    ls >> tag;
    if (tag == "v") {
      Vec3 v{};
      if (!(ls >> v[0] >> v[1] >> v[2]))
        Malformed(path, fmt::format("line {}: bad vertex", line_no));
      m.vertices.push_back(v);
    } else if (tag == "f") {
      std::vector<int32_t> idx;
      std::string tok;
      while (ls >> tok) {
        const long k = std::strtol(tok.c_str(), nullptr, 10);  // "7/3/2" → 7
        const long nv = static_cast<long>(m.vertices.size());
        const long i = k < 0 ? nv + k : k - 1;
        if (k == 0 || i < 0 || i >= nv) {
          Malformed(path, fmt::format("line {}: face refers to vertex {}", line_no, tok));
        }
        idx.push_back(static_cast<int32_t>(i));
      }
      if (idx.size() < 3) Malformed(path, fmt::format("line {}: face with < 3 vertices", line_no));
      for (size_t k = 1; k + 1 < idx.size(); ++k) m.faces.push_back({idx[0], idx[k], idx[k + 1]});
    }
  }
  return m;
}

TriangleMesh ReadPly(const std::filesystem::path& path, const std::string& data) {
  const size_t end = data.find("end_header");
  if (data.rfind("ply", 0) != 0 || end == std::string::npos) Malformed(path, "not a PLY file");
  std::istringstream header(data.substr(0, end));
  std::string line, format;
  size_t n_vertex = 0, n_face = 0;
  std::string element;
  std::vector<std::string> vertex_types, vertex_names;
  std::string count_type, index_type;
  while (std::getline(header, line)) {
    std::istringstream ls(line);
    std::string w;
    ls >> w;
    if (w == "format") {
      ls >> format;
    } else if (w == "element") {
      size_t count = 0;
      ls >> element >> count;
      if (element == "vertex") n_vertex = count;
      if (element == "face") n_face = count;
    } else if (w == "property") {
      std::string type;
      ls >> type;
      if (element == "vertex") {
        std::string name;
        ls >> name;
        vertex_types.push_back(type);
        vertex_names.push_back(name);
      } else if (element == "face" && type == "list") {
        ls >> count_type >> index_type;
      }
    }
  }
  size_t pos = data.find('\n', end);
  if (pos == std::string::npos) Malformed(path, "PLY header has no end");
  ++pos;
  TriangleMesh m;
  auto size_of = [&](const std::string& t) -> size_t {
    if (t == "char" || t == "uchar" || t == "int8" || t == "uint8") return 1;
    if (t == "short" || t == "ushort" || t == "int16" || t == "uint16") return 2;
    if (t == "int" || t == "uint" || t == "float" || t == "int32" || t == "uint32" ||
        t == "float32")
      return 4;
    if (t == "double" || t == "float64") return 8;
    Malformed(path, fmt::format("unsupported PLY type '{}'", t));
  };
  auto read_value = [&](const std::string& t, const char* p) -> double {
    if (t == "float" || t == "float32") {
      float v;
      std::memcpy(&v, p, 4);
      return v;
    }
    if (t == "double" || t == "float64") {
      double v;
      std::memcpy(&v, p, 8);
      return v;
    }
    if (t == "uchar" || t == "uint8") return static_cast<unsigned char>(*p);
    if (t == "char" || t == "int8") return static_cast<signed char>(*p);
    if (t == "int" || t == "int32") {
      int32_t v;
      std::memcpy(&v, p, 4);
      return v;
    }
    if (t == "uint" || t == "uint32") {
      uint32_t v;
      std::memcpy(&v, p, 4);
      return v;
    }
    if (t == "short" || t == "int16") {
      int16_t v;
      std::memcpy(&v, p, 2);
      return v;
    }
    uint16_t v;
    std::memcpy(&v, p, 2);
    return v;
  };
  auto find = [&](const char* name) {
    auto it = std::find(vertex_names.begin(), vertex_names.end(), name);
    if (it == vertex_names.end()) Malformed(path, fmt::format("PLY vertex has no '{}'", name));
    return static_cast<size_t>(it - vertex_names.begin());
  };
  const size_t ix = find("x"), iy = find("y"), iz = find("z");
  // Face indices are stored as int32; larger counts cannot be addressed (nor held in memory).
  if (n_vertex > static_cast<size_t>(INT32_MAX) || n_face > static_cast<size_t>(INT32_MAX)) {
    Malformed(path, fmt::format("PLY header announces {} vertices and {} faces (at most {})",
                                n_vertex, n_face, INT32_MAX));
  }
  auto add_face = [&](const std::vector<int64_t>& idx) {
    for (int64_t i : idx) {
      if (i < 0 || i >= static_cast<int64_t>(n_vertex)) {
        Malformed(path, fmt::format("PLY face refers to vertex {} of {}", i, n_vertex));
      }
    }
    if (idx.size() < 3) Malformed(path, "PLY face with < 3 vertices");
    for (size_t k = 1; k + 1 < idx.size(); ++k) {
      m.faces.push_back({static_cast<int32_t>(idx[0]), static_cast<int32_t>(idx[k]),
                         static_cast<int32_t>(idx[k + 1])});
    }
  };
  if (format == "ascii") {
    std::istringstream in(data.substr(pos));
    for (size_t v = 0; v < n_vertex; ++v) {
      std::vector<double> vals(vertex_names.size());
      for (double& x : vals) {
        if (!(in >> x)) Malformed(path, "PLY vertex list ends early");
      }
      m.vertices.push_back({vals[ix], vals[iy], vals[iz]});
    }
    for (size_t f = 0; f < n_face; ++f) {
      size_t k = 0;
      if (!(in >> k)) Malformed(path, "PLY face list ends early");
      // Every index takes at least two characters, so a longer list cannot be in the file.
      if (k > data.size() / 2) Malformed(path, fmt::format("PLY face of {} vertices", k));
      std::vector<int64_t> idx(k);
      for (int64_t& i : idx) {
        if (!(in >> i)) Malformed(path, "PLY face list ends early");
      }
      add_face(idx);
    }
  } else if (format == "binary_little_endian") {
    const char* p = data.data() + pos;
    const char* e = data.data() + data.size();
    std::vector<size_t> offs;
    size_t stride = 0;
    for (const auto& t : vertex_types) {
      offs.push_back(stride);
      stride += size_of(t);
    }
    // stride >= 3 (x, y, z); divide rather than multiply so a huge count cannot wrap around.
    if (static_cast<size_t>(e - p) / stride < n_vertex) Malformed(path, "PLY file is truncated");
    for (size_t v = 0; v < n_vertex; ++v, p += stride) {
      const Vec3 xyz{read_value(vertex_types[ix], p + offs[ix]),
                     read_value(vertex_types[iy], p + offs[iy]),
                     read_value(vertex_types[iz], p + offs[iz])};
      if (!std::isfinite(xyz[0]) || !std::isfinite(xyz[1]) || !std::isfinite(xyz[2])) {
        Malformed(path, fmt::format("PLY vertex {} is not finite", v));
      }
      m.vertices.push_back(xyz);
    }
    // List counts and indices are integers (a float count would convert with undefined
    // behaviour); the defaults are the common uchar count and int index.
    if (count_type.empty()) count_type = "uchar";
    if (index_type.empty()) index_type = "int";
    for (const std::string& t : {count_type, index_type}) {
      if (t == "float" || t == "float32" || t == "double" || t == "float64") {
        Malformed(path, fmt::format("PLY face list of type '{}': expected an integer type", t));
      }
    }
    const size_t cs = size_of(count_type);
    const size_t is = size_of(index_type);
    for (size_t f = 0; f < n_face; ++f) {
      if (static_cast<size_t>(e - p) < cs) Malformed(path, "PLY file is truncated");
      const double count = read_value(count_type, p);
      if (count < 0) Malformed(path, fmt::format("PLY face {} has {} vertices", f, count));
      const auto k = static_cast<size_t>(count);  // integer type: at most 2^32 - 1
      p += cs;
      if (static_cast<size_t>(e - p) < k * is) Malformed(path, "PLY file is truncated");
      std::vector<int64_t> idx(k);
      for (size_t j = 0; j < k; ++j, p += is)
        idx[j] = static_cast<int64_t>(read_value(index_type, p));
      add_face(idx);
    }
  } else {
    Malformed(path, fmt::format("unsupported PLY format '{}'", format));
  }
  return m;
}

}  // namespace

void WriteStl(const std::filesystem::path& path, const TriangleMesh& mesh, bool binary) {
  AtomicFile file(path);
  {
    std::ofstream out(file.temp_path(), std::ios::binary);
    if (!out) throw IoError(fmt::format("shape: {}: cannot write", path.string()));
    auto vtx = [&](int32_t i) -> const Vec3& { return mesh.vertices[static_cast<size_t>(i)]; };
    if (binary) {
      char header[80] = {};
      std::snprintf(header, sizeof(header), "ct2dem-shape binary STL");
      out.write(header, 80);
      const auto count = static_cast<uint32_t>(mesh.faces.size());
      out.write(reinterpret_cast<const char*>(&count), 4);
      for (const auto& f : mesh.faces) {
        const Vec3 n = FaceNormal(vtx(f[0]), vtx(f[1]), vtx(f[2]));
        float buf[12];
        for (int k = 0; k < 3; ++k) buf[k] = static_cast<float>(n[static_cast<size_t>(k)]);
        for (int c = 0; c < 3; ++c) {
          for (int k = 0; k < 3; ++k) {
            buf[3 + 3 * c + k] =
                static_cast<float>(vtx(f[static_cast<size_t>(c)])[static_cast<size_t>(k)]);
          }
        }
        out.write(reinterpret_cast<const char*>(buf), 48);
        const uint16_t attr = 0;
        out.write(reinterpret_cast<const char*>(&attr), 2);
      }
    } else {
      out << "solid ct2dem\n";
      for (const auto& f : mesh.faces) {
        const Vec3 n = FaceNormal(vtx(f[0]), vtx(f[1]), vtx(f[2]));
        out << fmt::format("facet normal {:.9g} {:.9g} {:.9g}\n outer loop\n", n[0], n[1], n[2]);
        for (int c = 0; c < 3; ++c) {
          const Vec3& v = vtx(f[static_cast<size_t>(c)]);
          out << fmt::format("  vertex {:.9g} {:.9g} {:.9g}\n", v[0], v[1], v[2]);
        }
        out << " endloop\nendfacet\n";
      }
      out << "endsolid ct2dem\n";
    }
    out.flush();
    if (!out) throw IoError(fmt::format("shape: {}: write failed", path.string()));
  }
  file.Commit();
}

TriangleMesh ReadMeshFile(const std::filesystem::path& path) {
  const std::string ext = Lower(path.extension().string());
  if (ext != ".stl" && ext != ".obj" && ext != ".ply") {
    throw InvalidArgument(
        fmt::format("shape: {}: unknown mesh extension '{}' (expected .stl, .obj or .ply)",
                    path.string(), ext));
  }
  const std::string data = ReadAll(path);
  TriangleMesh m = ext == ".stl"   ? ReadStl(path, data)
                   : ext == ".obj" ? ReadObj(path, data)
                                   : ReadPly(path, data);
  if (m.faces.empty()) Malformed(path, "mesh has no faces");
  return m;
}

}  // namespace ct2dem::shape
