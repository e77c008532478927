#!/usr/bin/env bash
# One command for bench/REPORT.md (issue 9): runs every stage's benchmark in quick mode, each
# writing the CSVs of bench/TRADEOFF.md (--tradeoff-csv, --peers-csv), then builds REPORT.md and
# its PNGs (bench/REPORT_files/) with bench_report. A stage whose benchmark is not built, does not
# take --tradeoff-csv yet, fails or times out is listed in REPORT.md as missing / failed with the
# reason; the others are reported anyway.
#
#   bench/report.sh [BUILD_DIR=build] [--full] [--only STAGE,...] [--threads N]
#
# Environment: REPORT_TIMEOUT (s per stage, default 900 quick / 7200 full), REPORT_CMD_<STAGE>
# (replace a stage's command; the words TRADEOFF, PEERS and WORK in it are replaced by the CSV
# paths and the stage's scratch directory), REPORT_OUT (default bench/REPORT.md).
set -uo pipefail

src="$(cd "$(dirname "$0")/.." && pwd)"
build="build"
mode="--quick"
only=""
threads="$(nproc)"
while [ $# -gt 0 ]; do
  case "$1" in
    --full) mode="" ;;
    --only) only="$2"; shift ;;
    --threads) threads="$2"; shift ;;
    -h|--help) sed -n '2,12p' "$0"; exit 0 ;;
    -*) echo "report.sh: unknown option $1" >&2; exit 2 ;;
    *) build="$1" ;;
  esac
  shift
done
case "$build" in /*) ;; *) build="$src/$build" ;; esac
bin="$build/bin"
if [ ! -x "$bin/bench_report" ]; then
  echo "report.sh: $bin/bench_report not found; build it: cmake --build $build --target bench_report" >&2
  exit 2
fi
timeout_s="${REPORT_TIMEOUT:-$([ -n "$mode" ] && echo 900 || echo 7200)}"
out_md="${REPORT_OUT:-$src/bench/REPORT.md}"
png_dir="$(dirname "$out_md")/REPORT_files"
work="$build/bench_report_work"
rm -rf "$work"
mkdir -p "$work" "$png_dir"

# Machine, once for the whole report.
{
  echo "cpu=$(lscpu 2>/dev/null | sed -n 's/^Model name: *//p' | head -n 1)"
  echo "cores=$(nproc)"
  echo "ram=$(awk '/MemTotal/ {printf "%.0f GiB", $2 / 1048576}' /proc/meminfo)"
  echo "os=$(. /etc/os-release 2>/dev/null && echo "$PRETTY_NAME")"
  cxx="$(sed -n 's/^CMAKE_CXX_COMPILER:[A-Z]*=//p' "$build/CMakeCache.txt" 2>/dev/null)"
  echo "compiler=$("${cxx:-c++}" --version 2>/dev/null | head -n 1), $(sed -n 's/^CMAKE_BUILD_TYPE:[A-Z]*=//p' "$build/CMakeCache.txt" 2>/dev/null)"
  echo "date=$(date -u '+%Y-%m-%d %H:%M UTC'), git $(git -C "$src" rev-parse --short HEAD 2>/dev/null)"
} > "$work/machine.txt"

echo "stage,status,seconds,threads,load_before,load_after,detail" > "$work/runs.csv"
csv_field() { printf '"%s"' "$(printf '%s' "$1" | tr '\n' ' ' | sed 's/"/""/g')"; }
record() {  # stage status seconds load_before load_after detail
  printf '%s,%s,%s,%s,%s,%s,%s\n' "$1" "$2" "$3" "$threads" "$(csv_field "$4")" \
    "$(csv_field "$5")" "$(csv_field "$6")" >> "$work/runs.csv"
}
loadavg() { cut -d' ' -f1-3 /proc/loadavg; }
supports() { grep -aq -- "$2" "$1" 2>/dev/null; }  # does executable $1 know option $2?

# The default command of each stage's quick benchmark (documented in bench/<stage>/README.md or
# RESULTS.md). WORK, TRADEOFF and PEERS are substituted. Empty = no such benchmark.
default_command() {
  case "$1" in
    imaging) echo "$bin/imaging_accuracy_table --tradeoff-csv TRADEOFF $mode --threads $threads" ;;
    shape) echo "$bin/shape_bench WORK $mode --tradeoff-csv TRADEOFF" ;;
    packing) echo "$bin/packing_bench --out WORK $mode --tradeoff-csv TRADEOFF" ;;
    dem) echo "$bin/bench_dem tradeoff $mode --tradeoff-csv TRADEOFF" ;;
    oedometer) echo "" ;;
  esac
}

# Peer side-by-side runs (--peers-csv; a peer needs its own install, see the stage's page). PEERS
# and WORK are substituted; empty = none. dem's needs the prepared peer scratch directory of
# bench/dem/RESULTS.md, given as REPORT_DEM_PEERS_DIR.
default_peer_command() {
  case "$1" in
    imaging) echo "$src/bench/imaging/run_peer.sh $build --peers-csv PEERS $mode" ;;
    dem) [ -n "${REPORT_DEM_PEERS_DIR:-}" ] &&
      echo "$src/bench/dem/compare_peers.sh $REPORT_DEM_PEERS_DIR $bin/bench_dem WORK $mode" ;;
  esac
}

stages="imaging shape packing dem oedometer"
tradeoff_args=()
peer_args=()
for stage in $stages; do
  if [ -n "$only" ] && ! printf ',%s,' "$only" | grep -q ",$stage,"; then continue; fi
  dir="$work/$stage"
  mkdir -p "$dir/work"
  var="REPORT_CMD_$(printf '%s' "$stage" | tr '[:lower:]' '[:upper:]')"
  cmd="${!var:-$(default_command "$stage")}"
  if [ -z "$cmd" ]; then
    record "$stage" missing 0 "" "" "no quick benchmark command known for this stage (set $var)"
    continue
  fi
  exe="${cmd%% *}"
  if [ ! -x "$exe" ]; then
    record "$stage" missing 0 "" "" "$(basename "$exe") is not built in $build"
    continue
  fi
  if [ -z "${!var:-}" ] && ! supports "$exe" --tradeoff-csv; then
    record "$stage" missing 0 "" "" "$(basename "$exe") does not take --tradeoff-csv yet"
    continue
  fi
  # Peers only where the benchmark takes the option (a peer run needs the peer installed).
  if [ -z "${!var:-}" ] && supports "$exe" --peers-csv; then cmd="$cmd --peers-csv PEERS"; fi
  cmd="${cmd//TRADEOFF/$dir/tradeoff.csv}"
  cmd="${cmd//PEERS/$dir/peers.csv}"
  cmd="${cmd//WORK/$dir/work}"
  echo "report.sh: $stage: $cmd" >&2
  before="$(loadavg)"
  start=$(date +%s.%N)
  # shellcheck disable=SC2086  # the command is a word list on purpose
  OMP_NUM_THREADS="$threads" timeout "$timeout_s" $cmd > "$dir/log" 2>&1
  code=$?
  seconds=$(awk -v a="$start" -v b="$(date +%s.%N)" 'BEGIN {printf "%.1f", b - a}')
  after="$(loadavg)"
  shown="${cmd//$src\//}"
  if [ "$code" -eq 124 ]; then
    st=failed; detail="timed out after $timeout_s s: $shown"
  elif [ "$code" -ne 0 ]; then
    st=failed; detail="exit $code: $shown: $(grep -v '^\s*$' "$dir/log" | tail -n 1 | cut -c1-200)"
  elif [ ! -s "$dir/tradeoff.csv" ]; then
    st=missing; detail="ran (exit 0) but wrote no tradeoff CSV: $shown"
  else
    st=ok; detail="$shown"
  fi
  pcmd="$(default_peer_command "$stage")"
  if [ -n "$pcmd" ] && [ -z "${!var:-}" ]; then
    pcmd="${pcmd//PEERS/$dir/peers.csv}"
    pcmd="${pcmd//WORK/$dir/work}"
    echo "report.sh: $stage peers: $pcmd" >&2
    # shellcheck disable=SC2086
    OMP_NUM_THREADS="$threads" timeout "$timeout_s" $pcmd > "$dir/peers.log" 2>&1
    pcode=$?
    [ -s "$dir/work/peers.csv" ] && [ ! -s "$dir/peers.csv" ] && cp "$dir/work/peers.csv" "$dir/peers.csv"
    if [ -s "$dir/peers.csv" ]; then
      detail="$detail; peers: ${pcmd//$src\//}"
    else
      detail="$detail; peers not run (exit $pcode: $(grep -v '^\s*$' "$dir/peers.log" | tail -n 1 | cut -c1-160))"
    fi
  fi
  after="$(loadavg)"
  record "$stage" "$st" "$seconds" "$before" "$after" "$detail"
  # Whatever was written is used (a failed run may still have written some rows), and kept next
  # to the report so the figures can be redrawn.
  if [ -s "$dir/tradeoff.csv" ]; then
    cp "$dir/tradeoff.csv" "$png_dir/${stage}_tradeoff.csv"
    tradeoff_args+=(--tradeoff "$dir/tradeoff.csv")
  fi
  if [ -s "$dir/peers.csv" ]; then
    cp "$dir/peers.csv" "$png_dir/${stage}_peers.csv"
    peer_args+=(--peers "$dir/peers.csv")
  fi
done

"$bin/bench_report" --md "$out_md" --png-dir "$png_dir" --machine "$work/machine.txt" \
  --runs "$work/runs.csv" "${tradeoff_args[@]}" "${peer_args[@]}" \
  --command "bench/report.sh ${mode:---full} --threads $threads" -q
status=$?
cat "$work/runs.csv" >&2
exit $status
