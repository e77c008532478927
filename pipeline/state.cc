#include "pipeline/state.h"

#include <fstream>
#include <sstream>

#include "core/atomic_file.h"
#include "core/error.h"
#include "core/log.h"

namespace ct2dem::pipeline {

namespace fs = std::filesystem;

namespace {

Json StampJson(const FileStamp& s) {
  Json j = Json::MakeObject();
  j["size"] = s.size;
  j["mtime_ns"] = s.mtime_ns;
  j["hash"] = s.hash;
  return j;
}

FileStamp StampFrom(const Json& j) {
  FileStamp s;
  s.size = static_cast<uint64_t>(j.Find("size")->as_int());
  s.mtime_ns = j.Find("mtime_ns")->as_int();
  s.hash = j.Find("hash")->as_string();
  return s;
}

std::string Str(const Json& j, std::string_view key) {
  const Json* v = j.Find(key);
  return v && v->is_string() ? v->as_string() : std::string();
}

}  // namespace

State State::Load(const fs::path& path) {
  State state;
  state.path_ = path;
  std::ifstream in(path);
  if (!in) return state;
  std::stringstream text;
  text << in.rdbuf();
  try {
    Json root = Json::Parse(text.str());
    if (const Json* f = root.Find("files")) {
      for (const auto& [k, v] : f->as_object()) state.files[k] = StampFrom(v);
    }
    if (const Json* t = root.Find("tools")) {
      for (const auto& [k, v] : t->as_object()) state.tools[k] = StampFrom(v);
    }
    if (const Json* js = root.Find("jobs")) {
      for (const auto& [name, v] : js->as_object()) {
        JobRecord r;
        r.fingerprint = Str(v, "fingerprint");
        r.tool = Str(v, "tool");
        r.options = Str(v, "options");
        r.finished = Str(v, "finished");
        if (const Json* s = v.Find("seconds")) r.seconds = s->as_double();
        if (const Json* ins = v.Find("inputs")) {
          for (const auto& [label, hash] : ins->as_object()) r.inputs[label] = hash.as_string();
        }
        state.jobs[name] = std::move(r);
      }
    }
    if (const Json* sh = root.Find("shards")) {
      for (const auto& [name, v] : sh->as_object()) {
        auto& entry = state.shards[name];
        entry.first = Str(v, "base");
        for (const Json& s : v.Find("list")->as_array()) {
          ShardRecord r;
          r.file = Str(s, "file");
          for (const Json& id : s.Find("grains")->as_array()) {
            r.grains.push_back(static_cast<uint32_t>(id.as_int()));
          }
          entry.second.push_back(std::move(r));
        }
      }
    }
  } catch (const std::exception& e) {
    LogWarning(
        "{}: unreadable state ({}); starting afresh (outputs are still checked by their "
        "fingerprints)",
        path.string(), e.what());
    State empty;
    empty.path_ = path;
    return empty;
  }
  return state;
}

void State::Save() const {
  Json root = Json::MakeObject();
  root["version"] = 1;
  Json files_json = Json::MakeObject();
  for (const auto& [k, s] : files) files_json[k] = StampJson(s);
  root["files"] = std::move(files_json);
  Json tools_json = Json::MakeObject();
  for (const auto& [k, s] : tools) tools_json[k] = StampJson(s);
  root["tools"] = std::move(tools_json);
  Json jobs_json = Json::MakeObject();
  for (const auto& [name, r] : jobs) {
    Json j = Json::MakeObject();
    j["fingerprint"] = r.fingerprint;
    j["tool"] = r.tool;
    j["options"] = r.options;
    j["finished"] = r.finished;
    j["seconds"] = r.seconds;
    Json ins = Json::MakeObject();
    for (const auto& [label, hash] : r.inputs) ins[label] = hash;
    j["inputs"] = std::move(ins);
    jobs_json[name] = std::move(j);
  }
  root["jobs"] = std::move(jobs_json);
  Json shards_json = Json::MakeObject();
  for (const auto& [name, entry] : shards) {
    Json j = Json::MakeObject();
    j["base"] = entry.first;
    Json list = Json::MakeArray();
    for (const ShardRecord& r : entry.second) {
      Json s = Json::MakeObject();
      s["file"] = r.file;
      Json ids = Json::MakeArray();
      for (uint32_t id : r.grains) ids.push_back(Json(static_cast<int64_t>(id)));
      s["grains"] = std::move(ids);
      list.push_back(std::move(s));
    }
    j["list"] = std::move(list);
    shards_json[name] = std::move(j);
  }
  root["shards"] = std::move(shards_json);

  fs::create_directories(path_.parent_path());
  AtomicFile file(path_);
  {
    std::ofstream out(file.temp_path());
    out << root.Pretty() << '\n';
    out.flush();
    if (!out) throw IoError(fmt::format("ct2dem: cannot write {}", file.temp_path().string()));
  }
  file.Commit();
}

}  // namespace ct2dem::pipeline
