#!/bin/sh
# Oedometer run time against error (CSV contract: bench/TRADEOFF.md). Sweeps the scene's main
# cost knob, compression.inertial_number (the platen speed that keeps I at the stress carried,
# hence the number of steps), on one small sample, and compares each compression curve with the
# one of the finest (smallest) I:
#   void_ratio_at_target   |e(target) - e_finest(target)| / e_finest(target)
#   yield_stress           |sigma_y - sigma_y,finest| / sigma_y,finest (maximum curvature)
#   platen_mismatch        |sigma_top - sigma_bottom| / sigma_top at the target (not relative to
#                          the finest: the quasi-static check itself)
# time_s is the CPU time of the whole run (settling + compression, all threads; the machine is
# shared, so CPU is the meaningful figure), time_kind = cpu, repeats = 1.
#
#   bench/dem/oedometer_tradeoff.sh [--quick] --tradeoff-csv FILE BIN/ct2dem-dem AGGLOMERATES_H5
#                                   [THREADS]
#
# Sample: the first 20 agglomerates of the file (--quick: 10), cylinder 3 x the largest grain
# (the scene warns: a bench sample, not a test of wall effects), scene
# samples/oedometer_scene.toml with no unloading, gradings, plots or VTK, and the void ratio from
# the balls' volume (output.void_ratio_solid = "balls").
# Knob values: 0.04 0.02 0.01 0.005 (--quick: 0.04 0.02 0.01).
set -eu
quick=0
csv=
while [ $# -gt 0 ]; do
  case $1 in
    --quick) quick=1; shift ;;
    --tradeoff-csv) csv=$2; shift 2 ;;
    *) break ;;
  esac
done
if [ -z "$csv" ] || [ $# -lt 2 ]; then
  echo "usage: $0 [--quick] --tradeoff-csv FILE BIN/ct2dem-dem AGGLOMERATES_H5 [THREADS]" >&2
  exit 2
fi
bin=$1
agg=$2
threads=${3:-2}
[ -f "$agg" ] || { echo "oedometer_tradeoff: $agg: no such agglomerates file" >&2; exit 2; }
here=$(cd "$(dirname "$0")/../.." && pwd)
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
if [ $quick = 1 ]; then count=10; knobs="0.04 0.02 0.01"; else count=20; knobs="0.04 0.02 0.01 0.005"; fi
ids=$(h5dump -d /grains/id -y -w 0 "$agg" | sed -n '/DATA {/,/}/p' | tr -d ' \n{}DATA' |
  tr ',' '\n' | head -n "$count" | paste -sd, -)

for k in $knobs; do
  sed -e "s/^inertial_number = .*/inertial_number = $k/" -e 's/^unload_to = .*/unload_to = 0.0/' \
      -e 's/^diameter_ratio = .*/diameter_ratio = 3.0/' -e 's/^plots = .*/plots = false/' \
      -e 's/^vtk = .*/vtk = false/' -e 's/^grading_at = .*/grading_at = []/' \
      -e 's/^void_ratio_solid = .*/void_ratio_solid = "balls"/' \
      "$here/samples/oedometer_scene.toml" > "$work/s_$k.toml"
  "$bin" oedometer "$agg" --scene "$work/s_$k.toml" --grains "$ids" -o "$work/r_$k.h5" \
    --threads "$threads" --progress none -q --json > "$work/r_$k.json"
  h5dump -d /series/stress_top -d /series/stress_bottom -d /series/void_ratio -d /series/phase \
    -y -w 0 "$work/r_$k.h5" > "$work/r_$k.txt"
done

python3 - "$work" "$csv" "$threads" "$count" $knobs <<'EOF'
import json, math, re, sys
work, csv, threads, count, knobs = sys.argv[1], sys.argv[2], sys.argv[3], sys.argv[4], sys.argv[5:]

def series(k):
    text = open(f"{work}/r_{k}.txt").read()
    out = {}
    for name in ("stress_top", "stress_bottom", "void_ratio", "phase"):
        m = re.search(r'DATASET "/series/%s".*?DATA \{(.*?)\}' % name, text, re.S)
        out[name] = [float(v) for v in m.group(1).replace("\n", " ").split(",") if v.strip()]
    return out

runs = {}
for k in knobs:
    s = json.load(open(f"{work}/r_{k}.json"))
    runs[k] = (s, series(k))
finest = min(knobs, key=float)
s0, z0 = runs[finest]
rows = []
for k in knobs:
    s, z = runs[k]
    case = f"oedometer_{count}grains_20MPa"
    # Void ratio from the balls' volume: the SH-surface one tends to 0 once grains are
    # pulverised (their balls pack denser than they filled the grains), which made this a
    # division by zero (bench/dem/oedometer_RESULTS.md 3e).
    e_err = abs(s["final_void_ratio"] - s0["final_void_ratio"]) / max(abs(s0["final_void_ratio"]), 1e-12)
    t = s["run_cpu_s"]
    rows.append((case, k, "void_ratio_at_target", e_err, "1", t))
    y, y0 = s.get("yield_stress_max_curvature"), s0.get("yield_stress_max_curvature")
    if y and y0:
        rows.append((case, k, "yield_stress", abs(y - y0) / y0, "1", t))
    top, bot = z["stress_top"][-1], z["stress_bottom"][-1]
    rows.append((case, k, "platen_mismatch", abs(top - bot) / max(abs(top), 1e-300), "1", t))
with open(csv, "w") as f:
    f.write("stage,case,knob,knob_value,error_name,error,error_unit,time_s,time_kind,threads,repeats\n")
    for case, k, name, err, unit, t in rows:
        f.write(f"oedometer,{case},inertial_number,{k},{name},{err:.6g},{unit},{t:.4g},cpu,{threads},1\n")
print(open(csv).read(), end="")
EOF
