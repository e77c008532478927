#!/bin/sh
# Oedometer benchmark: "a scene pays only for what it uses". Runs the same sample with the full
# scene and with one feature removed at a time (bonds unbreakable, no gravity, reduced outputs),
# and prints wall time and ball-steps per second for each. Not run by ctest.
#
#   bench/dem/oedometer_bench.sh BUILD/bin/ct2dem-dem out/oedometer/agglomerates.h5 [SCENE] [THREADS]
#
# SCENE defaults to samples/oedometer_scene.toml; every variant is made from it by replacing one
# line (each key sits on its own line there). Results go to a temporary directory.
set -eu
bin=$1
agg=$2
here=$(cd "$(dirname "$0")/../.." && pwd)
scene=${3:-$here/samples/oedometer_scene.toml}
threads=${4:-2}
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT

variant() {  # name sed-expression
  sed -e "$2" "$scene" > "$work/$1.toml"
}
variant full 's/^plots = .*/plots = true/'
variant unbreakable 's/^unbreakable = .*/unbreakable = true/'
variant no_gravity 's/^gravity = 9.81 .*/gravity = 0.0/'
variant reduced_outputs 's/^strain_step = .*/strain_step = 0.05/; s/^plots = .*/plots = false/; s/^vtk = .*/vtk = false/; s/^grading_at = .*/grading_at = []/'

printf '%-16s %10s %12s %8s %s\n' variant seconds ball_steps/s exit summary
for v in full unbreakable no_gravity reduced_outputs; do
  start=$(date +%s.%N)
  set +e
  "$bin" oedometer "$agg" --scene "$work/$v.toml" -o "$work/$v.h5" --threads "$threads" \
    --progress none -q --json > "$work/$v.json" 2> "$work/$v.err"
  rc=$?
  set -e
  end=$(date +%s.%N)
  secs=$(echo "$end - $start" | bc)
  rate=$(python3 -c "
import json
try:
    s = json.load(open('$work/$v.json'))
    print(f\"{s['ball_steps'] / $secs:.3g}\")
except Exception:
    print('n/a')
")
  printf '%-16s %10.1f %12s %8s %s\n' "$v" "$secs" "$rate" "$rc" "$(head -c 200 "$work/$v.json")"
done
