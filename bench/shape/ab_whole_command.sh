#!/bin/bash
# A/B of whole ct2dem-shape commands on one labels file, alternated, for a shared machine where
# wall time means little: CPU seconds and page faults per run (/usr/bin/time), with the load.
#
#   bench/shape/ab_whole_command.sh LABELS.h5 THREADS REPEATS TAG=EXE[:VAR=VALUE] ...
#
# Each round runs every TAG once (fresh process, OMP_WAIT_POLICY=passive, --keep-border
# --progress=none -q, output to $TMPDIR/ab_TAG.h5); REPEATS rounds. Prints CSV rows
#   tag,threads,wall_s,user_s,sys_s,minor_faults,load1
# e.g. (session 6, bench/shape/RESULTS.md; the labels file is shape_bench --throughput-large's):
#   bench/shape/ab_whole_command.sh /tmp/shape-large/throughput_large_labels.h5 2 3 \
#       old=/tmp/old/ct2dem-shape new=build/bin/ct2dem-shape
set -euo pipefail
labels=$1
threads=$2
repeats=$3
shift 3
out=${TMPDIR:-/tmp}
echo "tag,threads,wall_s,user_s,sys_s,minor_faults,load1"
for ((r = 1; r <= repeats; ++r)); do
  for spec in "$@"; do
    tag=${spec%%=*}
    rest=${spec#*=}
    exe=${rest%%:*}
    vars=()
    [[ $rest == *:* ]] && vars=("${rest#*:}")
    load=$(cut -d' ' -f1 /proc/loadavg)
    times=$(env OMP_WAIT_POLICY=passive "${vars[@]}" /usr/bin/time -f "%e,%U,%S,%R" "$exe" \
      "$labels" -o "$out/ab_$tag.h5" --threads "$threads" --keep-border --progress=none -q \
      2>&1 >/dev/null | tail -1)
    echo "$tag,$threads,$times,$load"
  done
done
