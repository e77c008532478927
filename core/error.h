#pragma once
/// @file Exception hierarchy of ct2dem. Libraries throw; only RunMain catches (see DESIGN.md).

#include <stdexcept>
#include <string>

namespace ct2dem {

/// Process exit codes, as in DESIGN.md.
enum class ExitCode : int {
  kOk = 0,
  kRuntime = 1,  ///< runtime or numerical failure
  kUsage = 2,    ///< bad usage or bad input
  kIo = 3,       ///< I/O or schema error
};

/// Base class of every error ct2dem throws. The message should name the stage, the file or
/// option, and the offending value, e.g. "shape: grain 17: ray leaves the grain 3 times".
class Error : public std::runtime_error {
 public:
  explicit Error(const std::string& message) : std::runtime_error(message) {}
  /// Exit code RunMain returns for this error.
  virtual ExitCode exit_code() const noexcept { return ExitCode::kRuntime; }
};

/// A bad option value, a bad command line, or bad input data (exit 2).
class InvalidArgument : public Error {
 public:
  using Error::Error;
  ExitCode exit_code() const noexcept override { return ExitCode::kUsage; }
};

/// A file that cannot be opened, read, written or renamed (exit 3).
class IoError : public Error {
 public:
  using Error::Error;
  ExitCode exit_code() const noexcept override { return ExitCode::kIo; }
};

/// A file of the wrong schema, a newer major version, or a missing/misshaped dataset (exit 3).
class SchemaError : public Error {
 public:
  using Error::Error;
  ExitCode exit_code() const noexcept override { return ExitCode::kIo; }
};

/// A numerical failure: NaN, divergence, blow-up, a solver that did not converge (exit 1).
class NumericalError : public Error {
 public:
  using Error::Error;
  ExitCode exit_code() const noexcept override { return ExitCode::kRuntime; }
};

/// The user cancelled a long operation (Ctrl-C, or a Progress that returned false) (exit 1).
class Cancelled : public Error {
 public:
  using Error::Error;
  ExitCode exit_code() const noexcept override { return ExitCode::kRuntime; }
};

}  // namespace ct2dem
