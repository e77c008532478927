#!/usr/bin/env bash
# The oedometer's entry in bench/REPORT.md (called by bench/report.sh): makes a small sample of
# agglomerates with the real stages, then runs bench/dem/oedometer_tradeoff.sh on it, which
# writes the run-time-against-error CSV of bench/TRADEOFF.md (knob: compression.inertial_number).
#
#   bench/report/oedometer_quick.sh BIN_DIR WORK_DIR --tradeoff-csv FILE [--quick] [--threads N]
#
# The sample: a 112³ phantom with 60 grains (d50 = 16 voxels; solid fraction ≥ 0.3, truth degree 8,
# 2 sub-samples per axis), imaging, SH degree 8 (the ~40 border grains skipped: ~19 left), packed
# at 6 balls per diameter (~70 balls per agglomerate: coarse, so the time step is large and
# settling short; the report measures the knob's cost and error, not the physics of a fine
# sample). Making it takes ~15 s of CPU. oedometer_tradeoff.sh takes the first 10 agglomerates (--quick) or 20. Set
# REPORT_OEDOMETER_AGGLOMERATES to an agglomerates.h5 to use that file instead (e.g.
# out/oedometer/agglomerates.h5 of samples/oedometer.toml: ~350 balls per grain, much slower).
set -euo pipefail
bin="$(cd "${1:?usage: $0 BIN_DIR WORK_DIR --tradeoff-csv FILE [--quick] [--threads N]}" && pwd)"
work="$(mkdir -p "${2:?WORK_DIR}" && cd "$2" && pwd)"
shift 2
csv="" quick="" threads=2
while [ $# -gt 0 ]; do
  case "$1" in
    --tradeoff-csv) csv="$2"; shift ;;
    --quick) quick=--quick ;;
    --threads) threads="$2"; shift ;;
    *) echo "oedometer_quick: unknown argument '$1'" >&2; exit 2 ;;
  esac
  shift
done
[ -n "$csv" ] || { echo "oedometer_quick: --tradeoff-csv FILE is required" >&2; exit 2; }
src="$(cd "$(dirname "$0")/../.." && pwd)"

agg="${REPORT_OEDOMETER_AGGLOMERATES:-}"
if [ -z "$agg" ]; then
  agg="$work/agglomerates.h5"
  common=(--threads "$threads" --progress none -q)
  step() {  # name command...: one stage, timed (stderr kept in WORK/<name>.log)
    local name=$1
    shift
    local t0=$SECONDS
    "$@" "${common[@]}" > "$work/$name.out" 2> "$work/$name.log" ||
      { echo "oedometer_quick: $name failed: $(tail -n 1 "$work/$name.log")" >&2; exit 1; }
    echo "oedometer_quick: $name $((SECONDS - t0)) s" >&2
  }
  step phantom "$bin/ct2dem-phantom" -o "$work/phantom" --size 112 --grains 60 --d50 16 --seed 7 \
    --min-solid-fraction 0.3 --truth-degree 8 --supersampling 2
  step imaging "$bin/ct2dem-imaging" "$work/phantom/slices" -o "$work/labels.h5" --voxel-size 1e-5
  step shape "$bin/ct2dem-shape" "$work/labels.h5" -o "$work/shapes.h5" --degree 8 --skip-bad
  step packing "$bin/ct2dem-packing" "$work/shapes.h5" -o "$agg" --ratio 6 --seed 7 \
    --solid-fraction 0.5
fi
t0=$SECONDS
# shellcheck disable=SC2086  # $quick is empty or one word
"$src/bench/dem/oedometer_tradeoff.sh" $quick --tradeoff-csv "$csv" "$bin/ct2dem-dem" "$agg" \
  "$threads"
echo "oedometer_quick: oedometer_tradeoff.sh $quick $((SECONDS - t0)) s" >&2
