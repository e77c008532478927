#include "pipeline/config.h"

#include <fmt/format.h>
#include <toml++/toml.h>

#include <algorithm>
#include <charconv>
#include <functional>
#include <set>
#include <sstream>

#include "core/error.h"

namespace ct2dem::pipeline {

namespace fs = std::filesystem;

bool IsPerGrainStage(const std::string& stage) { return stage == "shape" || stage == "packing"; }

GrainSet ParseGrainSet(const std::string& text, const std::string& what) {
  // At most this many ids in one selection, counted before anything is stored, so that a few
  // wide ranges cannot exhaust memory.
  constexpr uint64_t kMaxIds = 10'000'000;
  GrainSet ids;
  uint64_t total = 0;
  auto bad = [&](const std::string& part) {
    return InvalidArgument(
        fmt::format("{}: '{}' in grain selection '{}' is not an id or a range "
                    "like 40-45",
                    what, part, text));
  };
  auto number = [&](std::string_view s, const std::string& part) {
    uint32_t v = 0;
    auto r = std::from_chars(s.data(), s.data() + s.size(), v);
    if (s.empty() || r.ec != std::errc() || r.ptr != s.data() + s.size()) throw bad(part);
    return v;
  };
  auto count = [&](uint64_t n) {
    total += n;
    if (total > kMaxIds) {
      throw InvalidArgument(fmt::format("{}: grain selection '{}' has more than {} ids", what,
                                        text.substr(0, 80), kMaxIds));
    }
  };
  std::stringstream in(text);
  std::string part;
  while (std::getline(in, part, ',')) {
    part.erase(std::remove(part.begin(), part.end(), ' '), part.end());
    if (part.empty()) continue;
    size_t dash = part.find('-');
    if (dash == std::string::npos) {
      count(1);
      ids.push_back(number(part, part));
    } else {
      uint32_t a = number(std::string_view(part).substr(0, dash), part);
      uint32_t b = number(std::string_view(part).substr(dash + 1), part);
      if (b < a) throw bad(part);
      count(uint64_t{b} - a + 1);
      // A 64-bit counter: a range ending at 4294967295 must not wrap around to 0.
      for (uint64_t i = a; i <= b; ++i) ids.push_back(static_cast<uint32_t>(i));
    }
  }
  if (ids.empty()) throw InvalidArgument(fmt::format("{}: empty grain selection", what));
  std::sort(ids.begin(), ids.end());
  ids.erase(std::unique(ids.begin(), ids.end()), ids.end());
  return ids;
}

std::string FormatGrainSet(const GrainSet& grains) {
  std::string out;
  for (uint32_t id : grains) {
    if (!out.empty()) out += ',';
    out += std::to_string(id);
  }
  return out;
}

std::string FormatGrainRanges(const GrainSet& grains) {
  std::string out;
  for (size_t i = 0; i < grains.size();) {
    size_t j = i;
    while (j + 1 < grains.size() && grains[j + 1] == grains[j] + 1) ++j;
    if (!out.empty()) out += ',';
    out += j > i ? fmt::format("{}-{}", grains[i], grains[j]) : std::to_string(grains[i]);
    i = j + 1;
  }
  return out;
}

int Pipeline::Find(const std::string& name) const {
  for (size_t i = 0; i < jobs.size(); ++i) {
    if (jobs[i].name == name) return static_cast<int>(i);
  }
  return -1;
}

std::string Pipeline::Where(int line) const {
  return line > 0 ? fmt::format("{}:{}", file.string(), line) : file.string();
}

bool HasDirectoryOutput(const Job& job) { return job.stage == "phantom"; }

fs::path ProvenanceFile(const Job& job) {
  return HasDirectoryOutput(job) ? job.output / "truth.h5" : job.output;
}

std::string ExpectedSchema(const Job& job) {
  if (job.stage == "phantom") return "ct2dem/truth";
  if (job.stage == "imaging") return "ct2dem/labels";
  if (job.stage == "shape") return "ct2dem/shapes";
  if (job.stage == "packing") return "ct2dem/agglomerates";
  if (job.stage == "dem") return "ct2dem/results";
  return "";
}

fs::path InputPath(const Pipeline& pipeline, const InputSpec& input) {
  if (input.job.empty()) return input.path;
  const Job& producer = pipeline.jobs[pipeline.Find(input.job)];
  if (!input.subpath.empty()) return producer.output / input.subpath;
  if (HasDirectoryOutput(producer)) return producer.output / "slices";
  return producer.output;
}

namespace {

std::string JsonScalarArg(const Json& v) {
  if (v.is_string()) return v.as_string();
  if (v.is_bool()) return v.as_bool() ? "true" : "false";
  if (v.is_int()) return std::to_string(v.as_int());
  if (v.is_number()) return fmt::format("{}", v.as_double());
  return v.Dump();
}

}  // namespace

std::vector<std::string> OptionArgs(const Json& options) {
  std::vector<std::string> args;
  for (const auto& [key, value] : options.as_object()) {
    if (value.is_bool()) {
      if (value.as_bool()) args.push_back(fmt::format("--{}", key));
      continue;
    }
    args.push_back(fmt::format("--{}", key));
    if (value.is_array()) {
      std::string joined;
      for (const Json& e : value.as_array()) {
        if (!joined.empty()) joined += ',';
        joined += JsonScalarArg(e);
      }
      args.push_back(joined);
    } else {
      args.push_back(JsonScalarArg(value));
    }
  }
  return args;
}

namespace {

int LineOf(const toml::node& node) { return static_cast<int>(node.source().begin.line); }

class Loader {
 public:
  explicit Loader(Pipeline& p) : p_(p) {}

  [[noreturn]] void Fail(int line, const std::string& message) const {
    throw InvalidArgument(fmt::format("ct2dem: {}: {}", p_.Where(line), message));
  }

  fs::path Resolve(const std::string& text) const {
    fs::path path(text);
    if (path.is_relative()) path = p_.dir / path;
    return path.lexically_normal();
  }

  std::string String(const toml::node& node, const std::string& what) const {
    if (auto s = node.value<std::string>()) return *s;
    Fail(LineOf(node), fmt::format("{} must be a string", what));
  }

  Json ToJson(const toml::node& node, const std::string& what) const {
    switch (node.type()) {
      case toml::node_type::string:
        return Json(*node.value<std::string>());
      case toml::node_type::integer:
        return Json(*node.value<int64_t>());
      case toml::node_type::floating_point:
        return Json(*node.value<double>());
      case toml::node_type::boolean:
        return Json(*node.value<bool>());
      case toml::node_type::array: {
        Json a = Json::MakeArray();
        for (const toml::node& e : *node.as_array()) {
          if (e.is_array() || e.is_table()) {
            Fail(LineOf(e), fmt::format("{}: nested arrays and tables cannot be passed as an "
                                        "option",
                                        what));
          }
          a.push_back(ToJson(e, what));
        }
        return a;
      }
      case toml::node_type::table:
        Fail(LineOf(node), fmt::format("{}: a table cannot be passed as an option", what));
      default:
        Fail(LineOf(node), fmt::format("{}: dates and times cannot be passed as an option; "
                                       "write them as a string",
                                       what));
    }
  }

  void LoadPipelineTable(const toml::table& t) {
    for (auto&& [key, node] : t) {
      int line = static_cast<int>(key.source().begin.line);
      if (key.str() == "report") {
        p_.report = Resolve(String(node, "pipeline.report"));
      } else if (key.str() == "state") {
        fs::path report_default = p_.state_dir / "report.md";
        p_.state_dir = Resolve(String(node, "pipeline.state"));
        if (p_.report == report_default) p_.report = p_.state_dir / "report.md";
      } else {
        Fail(line, fmt::format("unknown key 'pipeline.{}' (known: report, state)", key.str()));
      }
    }
  }

  InputSpec MakeInput(const toml::node& node, const std::string& option, const std::string& what) {
    InputSpec in;
    in.option = option;
    in.text = String(node, what);
    in.line = LineOf(node);
    if (in.text.empty()) Fail(in.line, fmt::format("{} is empty", what));
    return in;
  }

  void LoadJob(const std::string& name, const toml::table& t, int header_line) {
    Job job;
    job.name = name;
    job.line = header_line;
    bool has_output = false;
    for (auto&& [key, node] : t) {
      int line = static_cast<int>(key.source().begin.line);
      std::string k(key.str());
      std::string what = fmt::format("jobs.{}.{}", name, k);
      if (k == "stage") {
        job.stage = String(node, what);
        job.stage_line = LineOf(node);
        if (std::find_if(std::begin(kStages), std::end(kStages),
                         [&](const char* s) { return job.stage == s; }) == std::end(kStages)) {
          Fail(LineOf(node), fmt::format("{}: unknown stage '{}' (known: phantom, imaging, "
                                         "shape, packing, dem)",
                                         what, job.stage));
        }
      } else if (k == "command") {
        job.command = String(node, what);
      } else if (k == "input") {
        job.inputs.push_back(MakeInput(node, "", what));
      } else if (k == "inputs") {
        const toml::array* a = node.as_array();
        if (!a) Fail(LineOf(node), fmt::format("{} must be an array of strings", what));
        for (const toml::node& e : *a) job.inputs.push_back(MakeInput(e, "", what));
      } else if (k == "files") {
        const toml::table* ft = node.as_table();
        if (!ft) Fail(LineOf(node), fmt::format("{} must be a table option = \"path\"", what));
        for (auto&& [fk, fn] : *ft) {
          job.inputs.push_back(
              MakeInput(fn, std::string(fk.str()), fmt::format("{}.{}", what, fk.str())));
        }
      } else if (k == "output") {
        job.output = Resolve(String(node, what));
        job.output_line = LineOf(node);
        has_output = true;
      } else if (k == "options") {
        const toml::table* ot = node.as_table();
        if (!ot) Fail(LineOf(node), fmt::format("{} must be a table", what));
        for (auto&& [ok, on] : *ot) {
          std::string ok_str(ok.str());
          if (ok_str == "o" || ok_str == "output" || ok_str == "fingerprint" || ok_str == "shard") {
            Fail(static_cast<int>(ok.source().begin.line),
                 fmt::format("{}.{}: set by the driver; use the job's own key instead", what,
                             ok_str));
          }
          if (ok_str == "scene") {
            Fail(static_cast<int>(ok.source().begin.line),
                 fmt::format("{}.scene names an input file: write files = {{ scene = \"...\" }} "
                             "so that its content is tracked",
                             what));
          }
          job.options[ok_str] = ToJson(on, fmt::format("{}.{}", what, ok_str));
        }
      } else if (k == "grains") {
        std::string text;
        if (const toml::array* a = node.as_array()) {
          for (const toml::node& e : *a) {
            auto v = e.value<int64_t>();
            if (!v || *v < 0) Fail(LineOf(e), fmt::format("{}: grain ids are integers ≥ 0", what));
            text += std::to_string(*v) + ",";
          }
        } else if (auto v = node.value<int64_t>()) {
          text = std::to_string(*v);
        } else {
          text = String(node, what);
        }
        try {
          job.grains = ParseGrainSet(text, what);
        } catch (const InvalidArgument& e) {
          Fail(LineOf(node), e.what());
        }
      } else if (k == "shards") {
        auto v = node.value<int64_t>();
        if (!v || *v < 1 || *v > 10000) Fail(LineOf(node), what + " must be an integer 1..10000");
        job.shards = static_cast<int>(*v);
      } else {
        Fail(line, fmt::format("unknown key '{}' (known: stage, command, input, inputs, files, "
                               "output, options, grains, shards)",
                               what));
      }
    }
    if (job.stage.empty()) Fail(header_line, fmt::format("job '{}' has no 'stage'", name));
    if (!has_output) Fail(header_line, fmt::format("job '{}' has no 'output'", name));
    if (job.stage == "dem" && job.command != "crush" && job.command != "oedometer") {
      Fail(header_line, fmt::format("job '{}': a dem job needs command = \"crush\" or "
                                    "\"oedometer\" (got '{}')",
                                    name, job.command));
    }
    if (job.stage != "dem" && !job.command.empty()) {
      Fail(header_line, fmt::format("job '{}': 'command' is only for dem jobs", name));
    }
    if (job.stage == "phantom" && job.grains) {
      Fail(header_line, fmt::format("job '{}': a phantom has no grain selection; set the grain "
                                    "count with options.grains",
                                    name));
    }
    bool positional = std::any_of(job.inputs.begin(), job.inputs.end(),
                                  [](const InputSpec& in) { return in.option.empty(); });
    if (job.stage != "phantom" && !positional) {
      Fail(header_line, fmt::format("job '{}' has no 'input'", name));
    }
    if (job.stage != "phantom" && job.options.Find("grains")) {
      Fail(header_line, fmt::format("job '{}': options.grains is set by the driver; put the "
                                    "selection in the job's own 'grains' key",
                                    name));
    }
    jobs_.push_back(std::move(job));
  }

  void Load() {
    toml::table root;
    try {
      root = toml::parse_file(p_.file.string());
    } catch (const toml::parse_error& e) {
      Fail(static_cast<int>(e.source().begin.line), std::string(e.description()));
    }
    for (auto&& [key, node] : root) {
      int line = static_cast<int>(key.source().begin.line);
      if (key.str() == "pipeline") {
        if (!node.is_table()) Fail(line, "'pipeline' must be a table");
        LoadPipelineTable(*node.as_table());
      } else if (key.str() == "jobs") {
        const toml::table* jobs = node.as_table();
        if (!jobs) Fail(line, "'jobs' must be a table of jobs ([jobs.NAME])");
        for (auto&& [jk, jn] : *jobs) {
          std::string name(jk.str());
          int jline = static_cast<int>(jk.source().begin.line);
          bool ok_name = !name.empty() && std::all_of(name.begin(), name.end(), [](char c) {
            return std::isalnum(static_cast<unsigned char>(c)) || c == '_' || c == '-';
          });
          if (!ok_name) {
            Fail(jline, fmt::format("job name '{}': use letters, digits, '_' and '-'", name));
          }
          if (!jn.is_table()) Fail(jline, fmt::format("jobs.{} must be a table", name));
          LoadJob(name, *jn.as_table(), jline);
        }
      } else {
        Fail(line, fmt::format("unknown key '{}' (known: pipeline, jobs)", key.str()));
      }
    }
    if (jobs_.empty()) Fail(0, "no jobs (add [jobs.NAME] tables)");
    Link();
    Sort();
  }

  // Turns input strings into job references or resolved paths, and checks the references.
  void Link() {
    std::map<std::string, size_t> by_name;
    for (size_t i = 0; i < jobs_.size(); ++i) by_name[jobs_[i].name] = i;
    std::map<fs::path, size_t> outputs;
    for (size_t i = 0; i < jobs_.size(); ++i) {
      Job& job = jobs_[i];
      auto [it, fresh] = outputs.emplace(job.output, i);
      if (!fresh) {
        Fail(job.output_line, fmt::format("jobs '{}' and '{}' write the same output {}",
                                          jobs_[it->second].name, job.name, job.output.string()));
      }
      for (InputSpec& in : job.inputs) {
        std::string head = in.text;
        std::string sub;
        size_t colon = in.text.find(':');
        if (colon != std::string::npos) {
          head = in.text.substr(0, colon);
          sub = in.text.substr(colon + 1);
        }
        auto found = by_name.find(head);
        if (found != by_name.end()) {
          if (found->second == i)
            Fail(in.line, fmt::format("job '{}' reads its own output", job.name));
          if (!sub.empty() && !HasDirectoryOutput(jobs_[found->second])) {
            Fail(in.line,
                 fmt::format("'{}': job '{}' writes a file, not a directory", in.text, head));
          }
          in.job = head;
          in.subpath = sub;
          job.deps.push_back(found->second);
        } else if (colon != std::string::npos && colon > 1 && in.text.find('/') > colon) {
          Fail(in.line, fmt::format("'{}': there is no job '{}'", in.text, head));
        } else {
          in.path = Resolve(in.text);
          // A path that is another job's output is the same as naming that job.
          for (size_t k = 0; k < jobs_.size(); ++k) {
            if (jobs_[k].output == in.path && k != i) {
              in.job = jobs_[k].name;
              job.deps.push_back(k);
            }
          }
        }
      }
      std::sort(job.deps.begin(), job.deps.end());
      job.deps.erase(std::unique(job.deps.begin(), job.deps.end()), job.deps.end());
    }
  }

  // Orders the jobs producers first (stable by file order) and rejects cycles, naming the jobs
  // and their lines.
  void Sort() {
    size_t n = jobs_.size();
    std::vector<int> state(n, 0);  // 0 new, 1 on stack, 2 done
    std::vector<size_t> order;
    std::vector<size_t> stack;
    std::function<void(size_t)> visit = [&](size_t i) {
      if (state[i] == 2) return;
      if (state[i] == 1) {
        auto from = std::find(stack.begin(), stack.end(), i);
        std::string cycle;
        for (auto it = from; it != stack.end(); ++it) {
          cycle += fmt::format("'{}' ({}) -> ", jobs_[*it].name, p_.Where(jobs_[*it].line));
        }
        cycle += fmt::format("'{}'", jobs_[i].name);
        Fail(jobs_[i].line, "cycle in the job graph: " + cycle);
      }
      state[i] = 1;
      stack.push_back(i);
      for (size_t d : jobs_[i].deps) visit(d);
      stack.pop_back();
      state[i] = 2;
      order.push_back(i);
    };
    for (size_t i = 0; i < n; ++i) visit(i);
    std::vector<size_t> new_index(n);
    for (size_t k = 0; k < n; ++k) new_index[order[k]] = k;
    for (size_t k = 0; k < n; ++k) {
      Job job = std::move(jobs_[order[k]]);
      for (size_t& d : job.deps) d = new_index[d];
      std::sort(job.deps.begin(), job.deps.end());
      p_.jobs.push_back(std::move(job));
    }
  }

 private:
  Pipeline& p_;
  std::vector<Job> jobs_;
};

}  // namespace

Pipeline LoadPipeline(const fs::path& file) {
  Pipeline p;
  std::error_code ec;
  if (!fs::is_regular_file(file, ec)) {
    throw InvalidArgument(fmt::format("ct2dem: {}: no such file", file.string()));
  }
  p.file = fs::absolute(file).lexically_normal();
  p.dir = p.file.parent_path();
  p.state_dir = p.dir / ".ct2dem";
  p.report = p.state_dir / "report.md";
  Loader(p).Load();
  return p;
}

}  // namespace ct2dem::pipeline
