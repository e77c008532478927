#!/usr/bin/env bash
# One fuzz run of a stage-reader target, outside CI:
#   fuzz/run_fuzz.sh TARGET [SECONDS=600] [BUILD_DIR=build-fuzz]
# Seeds come from fuzz/make_seeds.py plus the committed corpus; the reproducer of a finding is
# saved under $WORK/artifacts. FORK=1 keeps going after a crash (fork mode; slower per input,
# as every job reloads its corpus), the default stops at the first one; NICE (default 10) is
# the nice level. Afterwards merge what is
# new into the committed corpus, keeping it minimal:
#   build-fuzz/bin/fuzz_TARGET -merge=1 fuzz/corpus/TARGET $WORK/corpus
set -euo pipefail
target=$1
seconds=${2:-600}
build=${3:-build-fuzz}
root=$(cd "$(dirname "$0")/.." && pwd)
work=${WORK:-/tmp/ct2dem-fuzz-work}/$target
mkdir -p "$work/corpus" "$work/artifacts" "$root/fuzz/corpus/$target"
python3 "$root/fuzz/make_seeds.py" "$work/seeds" > /dev/null
mkdir -p "$work/seeds/$target"  # json has no generated seeds, only its committed corpus
if [[ $target == results ]]; then
  "$root/$build/bin/make_results_seeds" "$work/seeds/results"
fi
export OPENCV_IO_MAX_IMAGE_PIXELS=4194304 OPENCV_LOG_LEVEL=SILENT
# Leaks and huge allocations inside libhdf5 are known and reported upstream (see RESULTS.md).
# A corrupt header can make libhdf5 allocate (and ASan clear) up to the 2 GB limit, which takes
# over 10 s on a loaded machine: a timeout inside libhdf5, not ours. Allocations above 256 MB
# fail instead (libhdf5 then reports an error), so the run goes on (no reader of ours reads
# that much from a fuzz-sized file).
if [[ $target == h5_schemas || $target == results ]]; then
  export ASAN_OPTIONS=allocator_may_return_null=1:detect_leaks=0:max_allocation_size_mb=256
fi
nice -n "${NICE:-10}" "$root/$build/bin/fuzz_$target" -fork="${FORK:-0}" -ignore_crashes=1 -max_total_time="$seconds" \
  -rss_limit_mb=2048 -malloc_limit_mb=2048 -timeout=10 -max_len="${MAX_LEN:-16384}" \
  -print_final_stats=1 -artifact_prefix="$work/artifacts/" \
  "$work/corpus" "$work/seeds/$target" "$root/fuzz/corpus/$target" 2>&1 | tee "$work/log.txt" |
  grep -E "^#[0-9]+|INFO: fuzzed|==ERROR|SUMMARY|crash-|leak-|timeout-|oom-" | tail -40
