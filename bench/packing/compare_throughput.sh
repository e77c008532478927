#!/usr/bin/env bash
# Before/after throughput of ct2dem-packing on the bench's 100-agglomerate case: runs each given
# executable REPEATS times, interleaved (so both see the same machine load), on THREADS threads,
# and prints one CSV row per run: binary,threads,run,wall_s,cpu_s,load1 (load average before).
#   bench/packing/compare_throughput.sh SHAPES_H5 THREADS REPEATS BIN [BIN...]
# SHAPES_H5 is the throughput_shapes.h5 that packing_bench writes into its --out directory.
set -euo pipefail
shapes="${1:?usage: $0 SHAPES_H5 THREADS REPEATS BIN [BIN...]}"
threads="${2:?}"
repeats="${3:?}"
shift 3
work="$(mktemp -d)"
trap 'rm -rf "$work"' EXIT
echo "binary,threads,run,wall_s,cpu_s,load1"
for run in $(seq 1 "$repeats"); do
  for bin in "$@"; do
    load="$(cut -d' ' -f1 /proc/loadavg)"
    /usr/bin/time -f "%e %U %S" -o "$work/time" "$bin" "$shapes" -o "$work/agg.h5" --ratio 12.5 \
      --threads "$threads" --progress none -q >/dev/null
    read -r wall user sys <"$work/time"
    cpu="$(echo "$user + $sys" | bc)"
    echo "$(basename "$bin"),$threads,$run,$wall,$cpu,$load"
  done
done
