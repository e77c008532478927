#include "pipeline/driver.h"

#include <fcntl.h>
#include <fmt/format.h>
#include <signal.h>
#include <sys/file.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <fstream>
#include <map>
#include <set>

#include "core/error.h"
#include "core/hash.h"
#include "core/log.h"
#include "core/provenance.h"
#include "pipeline/fingerprint.h"
#include "pipeline/internal/spawn.h"
#include "pipeline/merge.h"
#include "pipeline/state.h"

namespace ct2dem::pipeline {

namespace fs = std::filesystem;
using Clock = std::chrono::steady_clock;

fs::path DefaultBinDir() {
  std::error_code ec;
  fs::path self = fs::read_symlink("/proc/self/exe", ec);
  return ec ? fs::path() : self.parent_path();
}

std::vector<std::string> StageCommand(const Pipeline& pipeline, const Job& job,
                                      const fs::path& bin_dir,
                                      const std::optional<GrainSet>& grains,
                                      const fs::path& output) {
  std::vector<std::string> cmd{(bin_dir / ("ct2dem-" + job.stage)).string()};
  if (!job.command.empty()) cmd.push_back(job.command);
  for (const InputSpec& in : job.inputs) {
    if (in.option.empty()) cmd.push_back(InputPath(pipeline, in).string());
  }
  cmd.push_back("-o");
  cmd.push_back(output.string());
  for (std::string& a : OptionArgs(job.options)) cmd.push_back(std::move(a));
  for (const InputSpec& in : job.inputs) {
    if (in.option.empty()) continue;
    cmd.push_back(fmt::format("--{}", in.option));
    cmd.push_back(InputPath(pipeline, in).string());
  }
  if (grains && job.stage != "phantom" && job.stage != "imaging") {
    cmd.push_back("--grains");
    cmd.push_back(FormatGrainSet(*grains));
  }
  return cmd;
}

std::vector<std::optional<GrainSet>> DemandedGrains(const Pipeline& p) {
  size_t n = p.jobs.size();
  std::vector<std::optional<GrainSet>> demand(n);
  std::vector<std::vector<size_t>> consumers(n);
  for (size_t i = 0; i < n; ++i) {
    for (size_t d : p.jobs[i].deps) consumers[d].push_back(i);
  }
  // Jobs are in topological order, so consumers come later: walk backwards.
  for (size_t k = n; k-- > 0;) {
    const Job& job = p.jobs[k];
    if (job.grains) {
      demand[k] = job.grains;
      continue;
    }
    if (!IsPerGrainStage(job.stage) || consumers[k].empty()) continue;
    std::set<uint32_t> ids;
    bool all = false;
    for (size_t c : consumers[k]) {
      const Job& consumer = p.jobs[c];
      bool pulls = IsPerGrainStage(consumer.stage) || consumer.stage == "dem";
      if (!pulls || !demand[c]) {
        all = true;
        break;
      }
      ids.insert(demand[c]->begin(), demand[c]->end());
    }
    if (!all) demand[k] = GrainSet(ids.begin(), ids.end());
  }
  return demand;
}

Json RunReport::ToJson() const {
  Json j = Json::MakeObject();
  j["ok"] = ok;
  j["seconds"] = seconds;
  Json list = Json::MakeArray();
  for (const JobOutcome& o : jobs) {
    Json e = Json::MakeObject();
    e["name"] = o.name;
    e["stage"] = o.stage;
    e["action"] = o.action;
    e["reasons"] = Json(o.reasons);
    e["fingerprint"] = o.fingerprint;
    e["command"] = o.command;
    e["grains"] = o.grains;
    e["stage_runs"] = o.stage_runs;
    e["merged"] = o.merged;
    e["seconds"] = o.seconds;
    e["last_seconds"] = o.last_seconds;
    if (!o.error.empty()) e["error"] = o.error;
    if (!o.log.empty()) e["log"] = o.log.string();
    list.push_back(std::move(e));
  }
  j["jobs"] = std::move(list);
  return j;
}

std::string RunReport::ToText(bool with_commands) const {
  std::string out;
  for (const JobOutcome& o : jobs) {
    std::string what = o.action;
    if (o.action == "ran") {
      what = fmt::format("ran ({:.1f} s{})", o.seconds,
                         o.merged ? fmt::format(", {} stage run(s) + merge", o.stage_runs) : "");
    }
    out += fmt::format("{:<16} {:<10} {}\n", o.name, o.stage, what);
    for (const std::string& r : o.reasons) out += fmt::format("{:>28}{}\n", "- ", r);
    if (!o.error.empty()) out += fmt::format("{:>28}{}\n", "! ", o.error);
    if (with_commands && !o.command.empty() && o.action == "stale") {
      out += fmt::format("{:>28}{}\n", "$ ", o.command);
    }
  }
  int ran = 0, fresh = 0, failed = 0, stale = 0;
  for (const JobOutcome& o : jobs) {
    ran += o.action == "ran";
    fresh += o.action == "up_to_date";
    failed += o.action == "failed";
    stale += o.action == "stale";
  }
  out += fmt::format("{} ran, {} up to date, {} stale, {} failed ({:.1f} s)\n", ran, fresh, stale,
                     failed, seconds);
  return out;
}

namespace {

std::string Shell(const std::vector<std::string>& cmd) {
  std::string s;
  for (const std::string& w : cmd)
    s += fmt::format("{}{}", s.empty() ? "" : " ", internal::ShellQuote(w));
  return s;
}

std::string Short(const std::string& hash) {
  size_t colon = hash.rfind(':');
  std::string hex = colon == std::string::npos ? hash : hash.substr(colon + 1);
  return hex.substr(0, 10);
}

std::string Combine(const std::string& base, const std::optional<GrainSet>& grains) {
  Hasher h;
  h.Update(base);
  h.Update("\ngrains=");
  h.Update(grains ? FormatGrainSet(*grains) : std::string("all"));
  return h.Digest();
}

// Removes ".NAME.tmp-PID-N" files of `output` left by killed writers (whose PID is gone).
void RemoveStaleTemps(const fs::path& output) {
  std::error_code ec;
  fs::path dir = output.parent_path();
  if (!fs::is_directory(dir, ec)) return;
  std::string prefix = fmt::format(".{}.tmp-", output.filename().string());
  for (const auto& e : fs::directory_iterator(dir, ec)) {
    std::string name = e.path().filename().string();
    if (!name.starts_with(prefix)) continue;
    long pid = std::strtol(name.c_str() + prefix.size(), nullptr, 10);
    if (pid > 0 && (kill(static_cast<pid_t>(pid), 0) == 0 || errno != ESRCH)) continue;
    fs::remove_all(e.path(), ec);
  }
}

std::string Tail(const fs::path& log, size_t lines) {
  std::ifstream in(log);
  std::vector<std::string> all;
  std::string line;
  while (std::getline(in, line)) all.push_back(line);
  std::string out;
  for (size_t i = all.size() > lines ? all.size() - lines : 0; i < all.size(); ++i) {
    out += "    " + all[i] + "\n";
  }
  return out;
}

// Holds the driver's lock on a pipeline, so two drivers never write the same outputs.
class PipelineLock {
 public:
  explicit PipelineLock(const fs::path& state_dir) {
    fs::create_directories(state_dir);
    fs::path path = state_dir / "lock";
    fd_ = open(path.c_str(), O_RDWR | O_CREAT | O_CLOEXEC, 0644);
    if (fd_ < 0) throw IoError(fmt::format("ct2dem: cannot open {}", path.string()));
    if (flock(fd_, LOCK_EX | LOCK_NB) != 0) {
      close(fd_);
      throw IoError(
          fmt::format("ct2dem: another ct2dem is running on this pipeline ({} is "
                      "locked)",
                      path.string()));
    }
  }
  ~PipelineLock() { close(fd_); }
  PipelineLock(const PipelineLock&) = delete;
  PipelineLock& operator=(const PipelineLock&) = delete;

 private:
  int fd_ = -1;
};

// What the driver computes for a job before deciding.
struct Prepared {
  std::string tool;
  Json canonical;                                           ///< {"command", "grains", "options"}
  std::vector<std::pair<std::string, std::string>> inputs;  ///< label → hash
  std::map<std::string, std::string> input_paths;           ///< label → path
  std::string base;
  std::optional<GrainSet> selection;
  std::string fingerprint;
  bool stale = false;
  std::vector<std::string> reasons;
  std::string note;  ///< e.g. grains of the selection the input does not have
};

struct Running {
  size_t job = 0;
  Prepared prepared;
  Clock::time_point start;
  fs::path partial_dir;  ///< directory outputs are built here then renamed
  std::optional<ShardRecord> shard;
  fs::path log;
};

std::string InputLabel(const InputSpec& in, size_t k) {
  if (!in.option.empty()) return fmt::format("--{}", in.option);
  return k == 0 ? "input" : fmt::format("input{}", k + 1);
}

class Runner {
 public:
  Runner(const Pipeline& p, const DriverOptions& o, bool status_only)
      : p_(p), o_(o), demand_(DemandedGrains(p)), state_(State::Load(p.state_dir / "state.json")) {
    bin_dir_ = o.bin_dir.empty() ? DefaultBinDir() : fs::absolute(o.bin_dir);
    SelectJobs();
    if (!status_only) Validate();
  }

  RunReport Execute(bool status_only) {
    auto t0 = Clock::now();
    size_t n = p_.jobs.size();
    std::vector<std::string> done(n);  // "", "ok", "stale", "failed"
    std::map<pid_t, Running> running;
    std::vector<JobOutcome> outcomes(n);
    bool failed = false;
    bool dry = status_only || o_.dry_run;
    for (;;) {
      bool progress = false;
      for (size_t i = 0; i < n && !failed; ++i) {
        if (!selected_[i] || !done[i].empty() || IsRunning(running, i)) continue;
        if (static_cast<int>(running.size()) >= std::max(1, o_.jobs)) break;
        bool ready = true;
        std::string upstream_stale;
        for (size_t d : p_.jobs[i].deps) {
          if (!selected_[d]) continue;
          if (done[d].empty() || done[d] == "failed") ready = false;
          if (done[d] == "stale") upstream_stale = p_.jobs[d].name;
        }
        if (!ready) continue;
        progress = true;
        JobOutcome& out = outcomes[i];
        out.name = p_.jobs[i].name;
        out.stage = p_.jobs[i].stage;
        out.log = p_.state_dir / "logs" / (out.name + ".log");
        Prepared prep;
        try {
          prep = Prepare(i, upstream_stale);
        } catch (const Error& e) {
          if (dry) {  // status goes on: the job cannot be up to date
            out.action = "stale";
            out.reasons.push_back(e.what());
            done[i] = "stale";
            continue;
          }
          out.action = "failed";
          out.error = e.what();
          done[i] = "failed";
          failed = true;
          continue;
        }
        out.fingerprint = prep.fingerprint;
        out.reasons = prep.reasons;
        out.grains = prep.selection ? FormatGrainRanges(*prep.selection) : "";
        out.command =
            Shell(StageCommand(p_, p_.jobs[i], bin_dir_, prep.selection, p_.jobs[i].output));
        if (auto rec = state_.jobs.find(out.name); rec != state_.jobs.end()) {
          out.last_seconds = rec->second.seconds;
        }
        if (!prep.stale) {
          out.action = "up_to_date";
          done[i] = "ok";
          continue;
        }
        if (dry) {
          out.action = "stale";
          done[i] = "stale";
          continue;
        }
        try {
          std::optional<Running> r = Start(i, std::move(prep), out);
          if (r) {
            running.emplace(pid_, std::move(*r));
          } else {
            done[i] = "ok";  // assembled from existing shards without running the stage
          }
        } catch (const Error& e) {
          out.action = "failed";
          out.error = e.what();
          done[i] = "failed";
          failed = true;
        }
      }
      if (running.empty()) {
        if (!progress) break;
        continue;
      }
      internal::ExitStatus status = internal::WaitAny();
      auto it = running.find(status.pid);
      if (it == running.end()) continue;  // not ours
      Running r = std::move(it->second);
      running.erase(it);
      JobOutcome& out = outcomes[r.job];
      out.seconds = std::chrono::duration<double>(Clock::now() - r.start).count();
      if (status.code == 0) {
        try {
          Finish(r, out);
          done[r.job] = "ok";
        } catch (const Error& e) {
          out.action = "failed";
          out.error = e.what();
          done[r.job] = "failed";
          failed = true;
        }
      } else {
        out.action = "failed";
        out.error = status.signal ? fmt::format("killed by signal {}", status.signal)
                                  : fmt::format("exit code {}", status.code);
        std::error_code ec;
        if (!r.partial_dir.empty()) fs::remove_all(r.partial_dir, ec);
        done[r.job] = "failed";
        failed = true;
        LogError("{}: {} failed ({}); last lines of {}:\n{}", out.name, out.stage, out.error,
                 r.log.string(), Tail(r.log, 15));
      }
      SaveState();
    }
    RunReport report;
    for (size_t i = 0; i < n; ++i) {
      if (!selected_[i]) continue;
      JobOutcome& out = outcomes[i];
      if (out.action.empty()) {
        out.name = p_.jobs[i].name;
        out.stage = p_.jobs[i].stage;
        out.action = "not_run";
        out.reasons.push_back("not run: an earlier job failed");
      }
      if (out.action == "failed") report.ok = false;
      report.jobs.push_back(out);
    }
    report.seconds = std::chrono::duration<double>(Clock::now() - t0).count();
    if (!dry) SaveState();
    return report;
  }

 private:
  static bool IsRunning(const std::map<pid_t, Running>& running, size_t i) {
    return std::any_of(running.begin(), running.end(),
                       [&](const auto& kv) { return kv.second.job == i; });
  }

  void SelectJobs() {
    size_t n = p_.jobs.size();
    selected_.assign(n, o_.targets.empty());
    std::vector<size_t> stack;
    for (const std::string& t : o_.targets) {
      int k = p_.Find(t);
      if (k < 0) {
        std::string names;
        for (const Job& j : p_.jobs)
          names += fmt::format("{}{}", names.empty() ? "" : ", ", j.name);
        throw InvalidArgument(
            fmt::format("ct2dem: {}: no job named '{}' (jobs: {})", p_.file.string(), t, names));
      }
      stack.push_back(static_cast<size_t>(k));
    }
    while (!stack.empty()) {
      size_t k = stack.back();
      stack.pop_back();
      if (selected_[k]) continue;
      selected_[k] = true;
      for (size_t d : p_.jobs[k].deps) stack.push_back(d);
    }
    for (const std::string& f : o_.force) {
      bool known = p_.Find(f) >= 0 || std::any_of(p_.jobs.begin(), p_.jobs.end(),
                                                  [&](const Job& j) { return j.stage == f; });
      if (!known) {
        throw InvalidArgument(
            fmt::format("ct2dem: --force {}: no job or stage of that name in "
                        "{}",
                        f, p_.file.string()));
      }
    }
  }

  fs::path Executable(const Job& job) const { return bin_dir_ / ("ct2dem-" + job.stage); }

  // Everything that can be checked before running anything: executables and source inputs.
  void Validate() {
    for (size_t i = 0; i < p_.jobs.size(); ++i) {
      if (!selected_[i]) continue;
      const Job& job = p_.jobs[i];
      fs::path exe = Executable(job);
      if (access(exe.c_str(), X_OK) != 0) {
        throw InvalidArgument(fmt::format(
            "ct2dem: {}: job '{}': stage executable {} not found (or not executable); build "
            "it, or pass --bin-dir",
            p_.Where(job.stage_line ? job.stage_line : job.line), job.name, exe.string()));
      }
      for (const InputSpec& in : job.inputs) {
        if (!in.job.empty()) continue;
        std::error_code ec;
        if (!fs::exists(in.path, ec)) {
          throw InvalidArgument(
              fmt::format("ct2dem: {}: job '{}': input '{}' does not exist "
                          "({}) and no job makes it",
                          p_.Where(in.line), job.name, in.text, in.path.string()));
        }
        if (in.path.extension() == ".h5" && fs::is_regular_file(in.path, ec)) {
          try {
            h5::File f = h5::File::Open(in.path);
          } catch (const Error& e) {
            throw SchemaError(fmt::format(
                "ct2dem: {}: job '{}': input '{}' is not a readable HDF5 file, and no job of "
                "this pipeline makes it, so it cannot be rebuilt: {}",
                p_.Where(in.line), job.name, in.text, e.what()));
          }
        }
      }
    }
  }

  bool Forced(const Job& job) const {
    return o_.force_all ||
           std::find(o_.force.begin(), o_.force.end(), job.name) != o_.force.end() ||
           std::find(o_.force.begin(), o_.force.end(), job.stage) != o_.force.end();
  }

  Prepared Prepare(size_t i, const std::string& upstream_stale) {
    const Job& job = p_.jobs[i];
    Prepared p;
    p.tool = ToolVersion(state_, Executable(job));
    bool missing_input = false;
    for (size_t k = 0; k < job.inputs.size(); ++k) {
      const InputSpec& in = job.inputs[k];
      std::string label = InputLabel(in, k);
      fs::path path = InputPath(p_, in);
      p.input_paths[label] = path.string();
      std::error_code ec;
      if (!fs::exists(path, ec)) {
        if (in.job.empty() || upstream_stale.empty()) {
          throw IoError(fmt::format("ct2dem: {}: job '{}': input {} is missing", p_.Where(in.line),
                                    job.name, path.string()));
        }
        p.inputs.emplace_back(label, "(not made yet)");
        missing_input = true;
        continue;
      }
      // A per-grain job reading a per-grain job's merged output depends on each grain's
      // result, not on which grains the merged file holds: its identity is the producer's
      // selection-free fingerprint, so that a growing selection keeps the shards valid.
      int producer = in.job.empty() ? -1 : p_.Find(in.job);
      if (producer >= 0 && IsPerGrainStage(job.stage) && IsPerGrainStage(p_.jobs[producer].stage) &&
          demand_[producer] && bases_.count(static_cast<size_t>(producer))) {
        p.inputs.emplace_back(
            label, fmt::format("per-grain:{}", bases_.at(static_cast<size_t>(producer))));
        continue;
      }
      p.inputs.emplace_back(label, HashPath(state_, path));
    }
    p.selection = demand_[i];
    if (p.selection && !missing_input && job.stage != "phantom" && job.stage != "imaging") {
      // Keep only the grains the input has: an upstream stage may skip some (border grains).
      fs::path first;
      for (const InputSpec& in : job.inputs) {
        if (in.option.empty()) {
          first = InputPath(p_, in);
          break;
        }
      }
      if (std::optional<GrainSet> have = ReadGrainIds(first)) {
        GrainSet kept, dropped;
        for (uint32_t id : *p.selection) {
          (std::binary_search(have->begin(), have->end(), id) ? kept : dropped).push_back(id);
        }
        if (!dropped.empty()) {
          p.note = fmt::format("{} of the {} selected grains are not in {} (skipped upstream)",
                               dropped.size(), p.selection->size(), first.filename().string());
          if (dropped.size() <= 8) p.note += fmt::format(": {}", FormatGrainRanges(dropped));
        }
        if (kept.empty()) {
          throw InvalidArgument(fmt::format(
              "ct2dem: {}: job '{}': none of the selected grains {} is in {}", p_.Where(job.line),
              job.name, FormatGrainRanges(*p.selection), first.string()));
        }
        p.selection = kept;
      }
    }
    p.canonical = Json::MakeObject();
    p.canonical["command"] = job.command;
    p.canonical["options"] = job.options;
    Hasher h;
    h.Update("ct2dem-fingerprint-v1\nstage=" + job.stage + "\ntool=" + p.tool +
             "\noptions=" + p.canonical.Dump() + "\n");
    for (const auto& [label, hash] : p.inputs) h.Update(label + "=" + hash + "\n");
    p.base = h.Digest();
    p.fingerprint = Combine(p.base, p.selection);
    bases_[i] = p.base;
    p.canonical["grains"] = p.selection ? FormatGrainRanges(*p.selection) : "all";

    if (Forced(job)) {
      p.stale = true;
      p.reasons.push_back("forced (--force)");
    }
    if (!upstream_stale.empty()) {
      p.stale = true;
      p.reasons.push_back(fmt::format("upstream job '{}' is stale and will rerun", upstream_stale));
    }
    if (p.stale) return p;
    OutputCheck check = CheckOutput(ProvenanceFile(job), ExpectedSchema(job));
    if (!check.readable) {
      p.stale = true;
      p.reasons.push_back(check.problem);
    } else if (check.fingerprint != p.fingerprint) {
      p.stale = true;
      p.reasons = Explain(job, p);
    }
    return p;
  }

  std::vector<std::string> Explain(const Job& job, const Prepared& p) const {
    std::vector<std::string> why;
    auto rec = state_.jobs.find(job.name);
    if (rec == state_.jobs.end()) {
      why.push_back("no record of an earlier run, and the output's fingerprint differs");
      return why;
    }
    const JobRecord& r = rec->second;
    if (r.tool != p.tool)
      why.push_back(fmt::format("tool version changed: '{}' -> '{}'", r.tool, p.tool));
    Json before;
    try {
      before = Json::Parse(r.options);
    } catch (const Error&) {
      before = Json::MakeObject();
    }
    auto field = [](const Json& j, std::string_view k) {
      const Json* v = j.Find(k);
      return v ? *v : Json();
    };
    Json ob = field(before, "options"), oa = field(p.canonical, "options");
    std::set<std::string> keys;
    if (ob.is_object())
      for (const auto& kv : ob.as_object()) keys.insert(kv.first);
    if (oa.is_object())
      for (const auto& kv : oa.as_object()) keys.insert(kv.first);
    for (const std::string& k : keys) {
      Json a = field(ob, k), b = field(oa, k);
      if (!(a == b)) {
        why.push_back(fmt::format("option --{} changed: {} -> {}", k,
                                  a.is_null() ? "(unset)" : a.Dump(),
                                  b.is_null() ? "(unset)" : b.Dump()));
      }
    }
    for (const char* k : {"command", "grains"}) {
      Json a = field(before, k), b = field(p.canonical, k);
      if (!(a == b)) {
        why.push_back(fmt::format("{} changed: {} -> {}",
                                  k == std::string("grains") ? "grain selection" : "command",
                                  a.is_null() ? "(unset)" : a.Dump(), b.Dump()));
      }
    }
    for (const auto& [label, hash] : p.inputs) {
      auto old = r.inputs.find(label);
      std::string path = p.input_paths.at(label);
      if (old == r.inputs.end()) {
        why.push_back(fmt::format("new input {} ({})", label, path));
      } else if (old->second != hash) {
        why.push_back(fmt::format("{} changed: {} ({} -> {})",
                                  label == "input" ? label : fmt::format("input {}", label), path,
                                  Short(old->second), Short(hash)));
      }
    }
    if (why.empty()) {
      why.push_back(
          "the output's fingerprint differs from the last run's (replaced or made "
          "outside the driver?)");
    }
    return why;
  }

  std::optional<Running> Start(size_t i, Prepared prep, JobOutcome& out) {
    const Job& job = p_.jobs[i];
    if (!prep.note.empty()) out.reasons.push_back(prep.note);
    fs::create_directories(out.log.parent_path());
    { std::ofstream truncate(out.log, std::ios::trunc); }
    std::error_code ec;
    fs::create_directories(job.output.parent_path(), ec);
    RemoveStaleTemps(job.output);
    Running r;
    r.job = i;
    r.start = Clock::now();
    r.log = out.log;
    fs::path target = job.output;
    std::optional<GrainSet> grains = prep.selection;
    std::string fingerprint = prep.fingerprint;
    if (IsPerGrainStage(job.stage) && prep.selection) {
      auto& entry = state_.shards[job.name];
      if (entry.first != prep.base || Forced(job)) {
        for (const ShardRecord& s : entry.second) fs::remove(s.file, ec);
        entry = {prep.base, {}};
      }
      std::vector<ShardRecord> valid;
      std::set<uint32_t> covered;
      for (const ShardRecord& s : entry.second) {
        OutputCheck c = CheckOutput(s.file, ExpectedSchema(job));
        if (c.readable && c.fingerprint == Combine(prep.base, s.grains)) {
          valid.push_back(s);
          covered.insert(s.grains.begin(), s.grains.end());
        }
      }
      // Shards finished after the driver itself was killed are on disk but not in the state:
      // adopt those whose fingerprint matches the grains they hold.
      fs::path shard_dir = p_.state_dir / "shards" / job.name;
      if (!Forced(job) && fs::is_directory(shard_dir, ec)) {
        for (const auto& e : fs::directory_iterator(shard_dir, ec)) {
          std::string file = e.path().string();
          if (e.path().extension() != ".h5" || e.path().filename().string().starts_with(".") ||
              std::any_of(valid.begin(), valid.end(),
                          [&](const ShardRecord& v) { return v.file == file; })) {
            continue;
          }
          std::optional<GrainSet> ids = ReadGrainIds(e.path());
          if (!ids) continue;
          OutputCheck c = CheckOutput(e.path(), ExpectedSchema(job));
          if (c.readable && c.fingerprint == Combine(prep.base, *ids)) {
            valid.push_back(ShardRecord{file, *ids});
            covered.insert(ids->begin(), ids->end());
          }
        }
      }
      entry.second = valid;
      GrainSet missing;
      for (uint32_t id : *prep.selection) {
        if (!covered.count(id)) missing.push_back(id);
      }
      if (missing.empty()) {
        r.prepared = std::move(prep);
        Finish(r, out);
        return std::nullopt;
      }
      fs::path dir = p_.state_dir / "shards" / job.name;
      fs::create_directories(dir);
      target = dir / fmt::format("{}-{}.h5", job.name, Short(HashText(FormatGrainSet(missing))));
      RemoveStaleTemps(target);
      grains = missing;
      fingerprint = Combine(prep.base, missing);
      r.shard = ShardRecord{target.string(), missing};
      out.reasons.push_back(
          fmt::format("computing grains {} ({} of {} already computed)", FormatGrainRanges(missing),
                      prep.selection->size() - missing.size(), prep.selection->size()));
    } else if (HasDirectoryOutput(job)) {
      r.partial_dir =
          job.output.parent_path() / fmt::format(".{}.partial", job.output.filename().string());
      fs::remove_all(r.partial_dir, ec);
      target = r.partial_dir;
    }
    std::vector<std::string> cmd = StageCommand(p_, job, bin_dir_, grains, target);
    cmd.push_back("--fingerprint");
    cmd.push_back(fingerprint);
    out.command = Shell(cmd);
    {
      std::ofstream log(out.log, std::ios::app);
      log << "$ " << out.command << "\n";
    }
    LogInfo("{}: running {}{}", job.name, job.stage,
            grains ? fmt::format(" for grains {}", FormatGrainRanges(*grains)) : "");
    pid_ = internal::Spawn(cmd, out.log);
    ++out.stage_runs;
    r.prepared = std::move(prep);
    return r;
  }

  void Finish(Running& r, JobOutcome& out) {
    const Job& job = p_.jobs[r.job];
    const Prepared& prep = r.prepared;
    std::error_code ec;
    if (IsPerGrainStage(job.stage) && prep.selection) {
      auto& entry = state_.shards[job.name];
      if (r.shard) entry.second.push_back(*r.shard);
      std::vector<fs::path> files;
      for (const ShardRecord& s : entry.second) files.push_back(s.file);
      Provenance prov;
      prov.tool = "ct2dem";
      prov.options = prep.canonical;
      for (const auto& [label, hash] : prep.inputs) {
        InputRef ref;
        ref.path = prep.input_paths.at(label);
        ref.hash = hash;
        prov.inputs.push_back(ref);
      }
      prov.fingerprint = prep.fingerprint;
      size_t count = MergeShards(files, *prep.selection, job.output, prov);
      out.merged = true;
      LogInfo("{}: merged {} grains from {} shard(s) into {}", job.name, count, files.size(),
              job.output.string());
    } else if (!r.partial_dir.empty()) {
      fs::remove_all(job.output, ec);
      fs::rename(r.partial_dir, job.output, ec);
      if (ec) {
        throw IoError(fmt::format("ct2dem: cannot rename {} to {}: {}", r.partial_dir.string(),
                                  job.output.string(), ec.message()));
      }
    }
    out.action = "ran";
    OutputCheck check = CheckOutput(ProvenanceFile(job), ExpectedSchema(job));
    if (!check.readable) {
      throw IoError(
          fmt::format("ct2dem: job '{}': {} succeeded but {}", job.name, job.stage, check.problem));
    }
    if (check.fingerprint != prep.fingerprint) {
      LogWarning("{}: {} did not store --fingerprint in {}; it will look stale next time", job.name,
                 job.stage, ProvenanceFile(job).string());
    }
    JobRecord rec;
    rec.fingerprint = prep.fingerprint;
    rec.tool = prep.tool;
    rec.options = prep.canonical.Dump();
    for (const auto& [label, hash] : prep.inputs) rec.inputs[label] = hash;
    rec.seconds = std::chrono::duration<double>(Clock::now() - r.start).count();
    rec.finished = UtcNow();
    out.seconds = rec.seconds;
    out.last_seconds = rec.seconds;
    state_.jobs[job.name] = rec;
  }

  void SaveState() {
    try {
      state_.Save();
    } catch (const Error& e) {
      LogWarning("cannot save the state: {}", e.what());
    }
  }

  const Pipeline& p_;
  const DriverOptions& o_;
  std::vector<std::optional<GrainSet>> demand_;
  State state_;
  fs::path bin_dir_;
  std::vector<bool> selected_;
  std::map<size_t, std::string> bases_;  ///< selection-free fingerprints of prepared jobs
  pid_t pid_ = -1;
};

}  // namespace

RunReport RunPipelineJobs(const Pipeline& pipeline, const DriverOptions& options) {
  PipelineLock lock(pipeline.state_dir);
  Runner runner(pipeline, options, false);
  return runner.Execute(false);
}

RunReport PipelineStatus(const Pipeline& pipeline, const DriverOptions& options) {
  Runner runner(pipeline, options, true);
  return runner.Execute(true);
}

std::vector<fs::path> CleanPipeline(const Pipeline& pipeline, const DriverOptions& options) {
  PipelineLock lock(pipeline.state_dir);
  std::vector<fs::path> removed;
  std::set<std::string> targets(options.targets.begin(), options.targets.end());
  for (const std::string& t : targets) {
    if (pipeline.Find(t) < 0) {
      throw InvalidArgument(
          fmt::format("ct2dem: {}: no job named '{}'", pipeline.file.string(), t));
    }
  }
  std::error_code ec;
  for (const Job& job : pipeline.jobs) {
    if (!targets.empty() && !targets.count(job.name)) continue;
    if (fs::exists(job.output, ec)) {
      fs::remove_all(job.output, ec);
      removed.push_back(job.output);
    }
    fs::remove_all(pipeline.state_dir / "shards" / job.name, ec);
  }
  if (targets.empty()) {
    for (const char* name : {"state.json", "shards", "logs", "last_run.json"}) {
      fs::path p = pipeline.state_dir / name;
      if (fs::exists(p, ec)) {
        fs::remove_all(p, ec);
        removed.push_back(p);
      }
    }
    if (fs::exists(pipeline.report, ec)) {
      fs::remove(pipeline.report, ec);
      removed.push_back(pipeline.report);
    }
  }
  return removed;
}

}  // namespace ct2dem::pipeline
