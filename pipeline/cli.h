#pragma once
/// @file The `ct2dem` command: run | status | clean | graph | export | merge.

namespace ct2dem::pipeline {

/// `ct2dem run|status|clean|graph|export FILE.toml [TARGET…] [-j N] [--dry-run] [--force [STAGE]]
/// [--bin-dir DIR]` and `ct2dem merge -o OUT SHARD…` (joins per-grain shard files). Returns the
/// exit code: 0 ok, 1 a stage failed, 2 bad usage or pipeline file; throws ct2dem errors.
int RunPipeline(int argc, char** argv);

}  // namespace ct2dem::pipeline
