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
# paths and the stage's scratch directory), REPORT_OUT (default bench/REPORT.md),
# REPORT_DEM_PEERS_DIR (a prepared copy of the peers for dem; by default the script makes one,
# see prepare_dem_peers; REPORT_PEERS_PREP_TIMEOUT, default 3600 s), REPORT_OEDOMETER_AGGLOMERATES
# (see bench/report/oedometer_quick.sh).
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
    -h|--help) sed -n '2,15p' "$0"; exit 0 ;;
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
  # The binaries are built from this tree: say so when it differs from the commit named.
  dirty=""
  git -C "$src" diff --quiet HEAD -- 2>/dev/null || dirty=" plus uncommitted changes"
  echo "date=$(date -u '+%Y-%m-%d %H:%M UTC'), git $(git -C "$src" rev-parse --short HEAD 2>/dev/null)$dirty"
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
    # Makes its own small sample with the real stages, then bench/dem/oedometer_tradeoff.sh.
    oedometer) [ -x "$bin/ct2dem-dem" ] &&
      echo "$src/bench/report/oedometer_quick.sh $bin WORK --tradeoff-csv TRADEOFF $mode --threads $threads" ;;
  esac
}

# Peer side-by-side runs (--peers-csv; a peer needs its own install, see the stage's page). PEERS
# and WORK are substituted; empty = none. dem's runs in the prepared peer copy (DEMPEERS, made by
# prepare_dem_peers just before).
default_peer_command() {
  case "$1" in
    imaging) echo "$src/bench/imaging/run_peer.sh $build --peers-csv PEERS $mode" ;;
    dem) echo "$src/bench/dem/compare_peers.sh DEMPEERS $bin/bench_dem WORK $mode" ;;
  esac
}

# The scratch copy of the DEM peers that bench/dem/compare_peers.sh runs in (bench/dem/RESULTS.md,
# "How to run": the peers' scenes from gen_scenes.py and the dense bed start from a 27,000-step
# LAMMPS run, ~10 min of one core once). REPORT_DEM_PEERS_DIR is used as given; otherwise the copy
# is made from /work/shared/peers or ../shared/peers (next to the repository) in
# BUILD_DIR/bench_peers_dem (never committed) and kept for later reports, remade only when the
# peers' files change. Prints the directory; on failure prints why to stderr and returns 1.
prepare_dem_peers() {
  if [ -n "${REPORT_DEM_PEERS_DIR:-}" ]; then
    echo "$REPORT_DEM_PEERS_DIR"
    return 0
  fi
  local from="" d
  for d in /work/shared/peers "$src/../shared/peers"; do
    if [ -f "$d/gen_scenes.py" ] && [ -f "$d/lammps/in.bed" ]; then from="$(cd "$d" && pwd)"; break; fi
  done
  if [ -z "$from" ]; then
    echo "no peers folder (/work/shared/peers or ../shared/peers) and no REPORT_DEM_PEERS_DIR" >&2
    return 1
  fi
  command -v lmp > /dev/null || { echo "lmp (LAMMPS) is not installed (apt-get install lammps)" >&2; return 1; }
  local copy="$build/bench_peers_dem" stamp
  stamp="$(cd "$from" && find . -type f -print0 | sort -z | xargs -0 sha256sum | sha256sum | cut -c1-16)"
  # LIGGGHTS reads the dense start with a second atom type for its walls (liggghts/in.bed:
  # data/bed_dense_2t.lmp, made by the same sed as the peers' run_peers.sh). Without it LIGGGHTS
  # stops in read_data with MPI_ABORT, whose message Open MPI garbles ("ORTE_ERROR_LOG: Data
  # unpack would read past end of buffer"): the cause of the failed LIGGGHTS runs of session 4.
  two_types() { sed 's/^1 atom types/2 atom types/' "$copy/data/bed_dense.lmp" > "$copy/data/bed_dense_2t.lmp"; }
  if [ -s "$copy/data/bed_dense.lmp" ] && [ "$(cat "$copy/.prepared" 2> /dev/null)" = "$stamp" ]; then
    [ -s "$copy/data/bed_dense_2t.lmp" ] || two_types
    echo "$copy"
    return 0
  fi
  echo "report.sh: dem peers: preparing $copy from $from (LAMMPS dense-bed start, ~10 min)" >&2
  rm -rf "$copy"
  mkdir -p "$copy"
  cp -r "$from/." "$copy/"
  chmod -R u+w "$copy"
  mkdir -p "$copy/runs" "$copy/data"
  if ! (cd "$copy" && python3 gen_scenes.py data > runs/gen_scenes.log 2>&1 &&
    python3 -c "import json;print('variable zlid0 equal %.12g'%json.load(open('data/scenes.json'))['bed']['z_lid0'])" > data/bed.lid &&
    OMP_NUM_THREADS=1 timeout "${REPORT_PEERS_PREP_TIMEOUT:-3600}" lmp -in lammps/in.bed -var start bed -var steps 27000 \
      -var vlid 2.0 -var write bed_dense -var data data -log none -screen runs/prep.log > /dev/null 2>&1 &&
    [ -s data/bed_dense.lmp ]) || ! two_types; then
    echo "preparing the peer copy $copy failed (logs in $copy/runs)" >&2
    return 1
  fi
  echo "$stamp" > "$copy/.prepared"
  echo "$copy"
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
  if [[ $pcmd == *DEMPEERS* ]] && [ -z "${!var:-}" ]; then
    if peers_dir="$(prepare_dem_peers 2> "$dir/peers_prep.log")"; then
      pcmd="${pcmd//DEMPEERS/$peers_dir}"
    else
      detail="$detail; peers not run ($(tail -n 1 "$dir/peers_prep.log" | cut -c1-160))"
      pcmd=""
    fi
  fi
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
