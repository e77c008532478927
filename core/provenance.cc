#include "core/provenance.h"

#include <fmt/format.h>

#include <charconv>
#include <ctime>

#include "core/error.h"
#include "core/hash.h"
#include "core/version.h"

namespace ct2dem {

std::string SchemaVersion::ToString() const { return fmt::format("{}.{}", major, minor); }

SchemaVersion SchemaVersion::Parse(std::string_view text) {
  SchemaVersion v;
  size_t dot = text.find('.');
  auto bad = [&] {
    return SchemaError(fmt::format("schema_version '{}' is not MAJOR.MINOR", text));
  };
  if (dot == std::string_view::npos) throw bad();
  auto r1 = std::from_chars(text.data(), text.data() + dot, v.major);
  auto r2 = std::from_chars(text.data() + dot + 1, text.data() + text.size(), v.minor);
  if (r1.ec != std::errc() || r1.ptr != text.data() + dot || r2.ec != std::errc() ||
      r2.ptr != text.data() + text.size()) {
    throw bad();
  }
  return v;
}

Json InputRef::ToJson() const {
  Json j = Json::MakeObject();
  j["path"] = path;
  j["hash"] = hash;
  j["schema"] = schema;
  return j;
}

InputRef DescribeInput(const std::filesystem::path& path) {
  InputRef ref;
  ref.path = path.string();
  ref.hash = HashFile(path);
  try {
    if (std::filesystem::is_regular_file(path)) {
      h5::File file = h5::File::Open(path);
      if (file.HasAttribute("schema")) ref.schema = file.GetString("schema");
    }
  } catch (const Error&) {
    // Not HDF5 (a TIFF, a mesh): no schema.
  }
  return ref;
}

std::string UtcNow() {
  std::time_t now = std::time(nullptr);
  std::tm tm{};
  gmtime_r(&now, &tm);
  char buf[32];
  std::strftime(buf, sizeof buf, "%Y-%m-%dT%H:%M:%SZ", &tm);
  return buf;
}

void WriteProvenance(h5::Group& root, const Provenance& p) {
  root.SetAttribute("schema", p.schema);
  root.SetAttribute("schema_version", p.version.ToString());
  root.SetAttribute("producer", ProducerString(p.tool));
  root.SetAttribute("options", p.options.Dump());
  Json inputs = Json::MakeArray();
  for (const InputRef& in : p.inputs) inputs.push_back(in.ToJson());
  root.SetAttribute("inputs", inputs.Dump());
  root.SetAttribute("created", UtcNow());
  root.SetAttribute("fingerprint", p.fingerprint);
}

ProvenanceInfo ReadProvenance(const h5::Group& root) {
  ProvenanceInfo info;
  if (!root.HasAttribute("schema") || !root.HasAttribute("schema_version")) {
    throw SchemaError(
        fmt::format("{}: no 'schema'/'schema_version' attributes; not a file written by ct2dem",
                    root.file_path()));
  }
  info.schema = root.GetString("schema");
  try {
    info.version = SchemaVersion::Parse(root.GetString("schema_version"));
  } catch (const SchemaError& e) {
    throw SchemaError(fmt::format("{}: {}", root.file_path(), e.what()));
  }
  auto opt = [&](const char* name) {
    return root.HasAttribute(name) ? root.GetString(name) : std::string();
  };
  info.producer = opt("producer");
  info.options = opt("options");
  info.inputs = opt("inputs");
  info.created = opt("created");
  info.fingerprint = opt("fingerprint");
  return info;
}

SchemaVersion CheckSchema(const h5::File& file, std::string_view expected,
                          SchemaVersion supported) {
  ProvenanceInfo info = ReadProvenance(file);
  if (info.schema != expected) {
    throw SchemaError(
        fmt::format("{}: schema is '{}', expected '{}'", file.file_path(), info.schema, expected));
  }
  if (info.version.major > supported.major) {
    throw SchemaError(fmt::format(
        "{}: schema '{}' version {} is newer than this reader supports ({}.x); update ct2dem",
        file.file_path(), info.schema, info.version.ToString(), supported.major));
  }
  return info.version;
}

}  // namespace ct2dem
