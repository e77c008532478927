#!/bin/sh
# Slab processing against in memory on an N³ 8-bit volume of touching balls (imaging_scaling's
# volume, grains ~20 voxels across): time and peak RSS of ct2dem-imaging without and with a
# --memory-limit that forces slabs, and how the two label volumes agree.
# Usage (from the repository root, after a build):
#   bench/imaging/run_slabs.sh BUILD_DIR [N] [MEMORY_LIMIT] [THREADS]     (defaults 512 512M 2)
set -eu
build=${1:?build dir}
n=${2:-512}
limit=${3:-512M}
threads=${4:-2}
scratch=$(mktemp -d)
trap 'rm -rf "$scratch"' EXIT
"$build/bin/imaging_scaling" --write-raw "$n" "$scratch/balls.raw"
common="$scratch/balls.raw --shape $n,$n,$n --fov none --threads $threads --progress none --json"
echo "load average before: $(cut -d' ' -f1-3 /proc/loadavg)"
echo "== in memory"
# shellcheck disable=SC2086
/usr/bin/time -v "$build/bin/ct2dem-imaging" $common -o "$scratch/mem.h5" 2>"$scratch/mem.time"
grep -E "Elapsed|Maximum resident|User time|System time" "$scratch/mem.time"
echo "== slabs, --memory-limit $limit"
# shellcheck disable=SC2086
/usr/bin/time -v "$build/bin/ct2dem-imaging" $common --memory-limit "$limit" \
  -o "$scratch/slab.h5" 2>"$scratch/slab.time"
grep -E "slab processing|Elapsed|Maximum resident|User time|System time" "$scratch/slab.time"
echo "load average after: $(cut -d' ' -f1-3 /proc/loadavg)"
echo "== agreement"
"$build/bin/imaging_compare_labels" "$scratch/mem.h5" "$scratch/slab.h5"
