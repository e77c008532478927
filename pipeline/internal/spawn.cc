#include "pipeline/internal/spawn.h"

#include <fcntl.h>
#include <fmt/format.h>
#include <spawn.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>

#include "core/error.h"

extern char** environ;

namespace ct2dem::pipeline::internal {

namespace {

std::vector<char*> Argv(const std::vector<std::string>& argv) {
  std::vector<char*> out;
  for (const std::string& a : argv) out.push_back(const_cast<char*>(a.c_str()));
  out.push_back(nullptr);
  return out;
}

// RAII for posix_spawn_file_actions_t.
struct FileActions {
  posix_spawn_file_actions_t actions;
  FileActions() { posix_spawn_file_actions_init(&actions); }
  ~FileActions() { posix_spawn_file_actions_destroy(&actions); }
};

}  // namespace

pid_t Spawn(const std::vector<std::string>& argv, const std::filesystem::path& log) {
  // O_CLOEXEC so that jobs started in parallel do not inherit each other's logs; dup2 onto
  // 1 and 2 clears the flag in the child.
  int fd = open(log.c_str(), O_WRONLY | O_CREAT | O_APPEND | O_CLOEXEC, 0644);
  if (fd < 0) {
    throw IoError(fmt::format("ct2dem: cannot open log {}: {}", log.string(), strerror(errno)));
  }
  FileActions fa;
  posix_spawn_file_actions_addopen(&fa.actions, 0, "/dev/null", O_RDONLY, 0);
  posix_spawn_file_actions_adddup2(&fa.actions, fd, 1);
  posix_spawn_file_actions_adddup2(&fa.actions, fd, 2);
  pid_t pid = -1;
  std::vector<char*> args = Argv(argv);
  int rc = posix_spawn(&pid, argv[0].c_str(), &fa.actions, nullptr, args.data(), environ);
  close(fd);
  if (rc != 0) {
    throw IoError(fmt::format("ct2dem: cannot start {}: {}", argv[0], strerror(rc)));
  }
  return pid;
}

std::string Capture(const std::vector<std::string>& argv, int* exit_code) {
  int fds[2];
  if (pipe2(fds, O_CLOEXEC) != 0) {
    throw IoError(fmt::format("ct2dem: pipe: {}", strerror(errno)));
  }
  FileActions fa;
  posix_spawn_file_actions_addopen(&fa.actions, 0, "/dev/null", O_RDONLY, 0);
  posix_spawn_file_actions_adddup2(&fa.actions, fds[1], 1);
  posix_spawn_file_actions_addopen(&fa.actions, 2, "/dev/null", O_WRONLY, 0);
  pid_t pid = -1;
  std::vector<char*> args = Argv(argv);
  int rc = posix_spawn(&pid, argv[0].c_str(), &fa.actions, nullptr, args.data(), environ);
  close(fds[1]);
  if (rc != 0) {
    close(fds[0]);
    throw IoError(fmt::format("ct2dem: cannot start {}: {}", argv[0], strerror(rc)));
  }
  std::string out;
  char buf[4096];
  for (;;) {
    ssize_t n = read(fds[0], buf, sizeof buf);
    if (n < 0 && errno == EINTR) continue;
    if (n <= 0) break;
    out.append(buf, static_cast<size_t>(n));
  }
  close(fds[0]);
  int status = 0;
  while (waitpid(pid, &status, 0) < 0 && errno == EINTR) {
  }
  if (exit_code) *exit_code = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
  return out;
}

ExitStatus WaitAny() {
  ExitStatus s;
  int status = 0;
  pid_t pid;
  while ((pid = waitpid(-1, &status, 0)) < 0 && errno == EINTR) {
  }
  if (pid < 0) throw IoError(fmt::format("ct2dem: waitpid: {}", strerror(errno)));
  s.pid = pid;
  if (WIFEXITED(status)) {
    s.code = WEXITSTATUS(status);
  } else if (WIFSIGNALED(status)) {
    s.signal = WTERMSIG(status);
  }
  return s;
}

std::string ShellQuote(const std::string& word) {
  bool plain = !word.empty() && word.find_first_not_of(
                                    "abcdefghijklmnopqrstuvwxyz"
                                    "ABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789"
                                    "_-+=./:,@%") == std::string::npos;
  if (plain) return word;
  std::string out = "'";
  for (char c : word) {
    if (c == '\'') {
      out += "'\\''";
    } else {
      out += c;
    }
  }
  return out + "'";
}

}  // namespace ct2dem::pipeline::internal
