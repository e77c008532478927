#!/bin/sh
# Oedometer benchmark: "a scene pays only for what it uses". Runs the same sample with the full
# scene and with one feature removed at a time, and prints for each the compression phase's CPU
# seconds (all threads, from the run's own clock: the machine is shared, so wall time means
# little), compression ball-steps per CPU second, and the ratio to the full scene. Settling is
# the same in every variant (same deposition keys) and is reported apart. Not run by ctest.
#
#   bench/dem/oedometer_bench.sh BUILD/bin/ct2dem-dem agglomerates.h5 [SCENE] [THREADS] [GRAINS]
#
# Variants (each from SCENE by replacing one line; every key sits on its own line there):
#   full             the scene as given
#   unbreakable      bond.unbreakable = true (no failure test in the bond pass)
#   no_gravity       compression.gravity = 0 (no gravity term after deposition)
#   box              sample.container = "box" (four planes instead of the cylinder wall)
#   reduced_outputs  output rows every 0.05 strain, no stress rows, no gradings, plots or VTK
# SCENE defaults to samples/oedometer_scene.toml; GRAINS (comma-separated ids) selects the
# agglomerates (default: all). Results go to a temporary directory. The last four columns are
# the compression engine's timing breakdown (Engine::timings, as % of the compression's wall
# time): what each variant's removed feature cost, e.g. the cylinder's share of "walls".
set -eu
bin=$1
agg=$2
here=$(cd "$(dirname "$0")/../.." && pwd)
scene=${3:-$here/samples/oedometer_scene.toml}
threads=${4:-2}
grains=${5:-}
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT

variant() {  # name sed-expression
  sed -e "$2" "$scene" > "$work/$1.toml"
}
variant full 's/^plots = .*/plots = true/'
variant unbreakable 's/^unbreakable = .*/unbreakable = true/'
variant no_gravity 's/^gravity = 9.81 .*/gravity = 0.0/'
variant box 's/^container = .*/container = "box"/'
variant reduced_outputs 's/^strain_step = .*/strain_step = 0.05/; s/^stress_step = .*/stress_step = 0.0/; s/^plots = .*/plots = false/; s/^vtk = .*/vtk = false/; s/^grading_at = .*/grading_at = []/'

echo "uptime: $(uptime)"
echo "threads: $threads"
printf '| variant | exit | settle CPU s | compression CPU s | compression steps | ball-steps per CPU s | CPU per ball-step vs full | pair %% | walls %% | integrate %% | outputs and control %% |\n'
printf '| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |\n'
full_rate=
for v in full unbreakable no_gravity box reduced_outputs; do
  set +e
  if [ -n "$grains" ]; then
    "$bin" oedometer "$agg" --scene "$work/$v.toml" -o "$work/$v.h5" --threads "$threads" \
      --grains "$grains" --progress none -q --json > "$work/$v.json" 2> "$work/$v.err"
  else
    "$bin" oedometer "$agg" --scene "$work/$v.toml" -o "$work/$v.h5" --threads "$threads" \
      --progress none -q --json > "$work/$v.json" 2> "$work/$v.err"
  fi
  rc=$?
  set -e
  line=$(python3 - "$work/$v.json" "$v" "$rc" "${full_rate:-0}" <<'EOF'
import json, sys
path, name, rc, full = sys.argv[1], sys.argv[2], sys.argv[3], float(sys.argv[4])
try:
    s = json.load(open(path))
except Exception:
    print(f"| {name} | {rc} | n/a | n/a | n/a | n/a | n/a | n/a | n/a | n/a | n/a | 0")
    sys.exit()
comp = s["run_cpu_s"] - s["settle_cpu_s"]
steps = s["compression_steps"]
rate = s["balls"] * steps / comp if comp > 0 else float("nan")
ratio = f"{full / rate:.3f}" if full > 0 else "1"
t = s.get("compression_engine_timings")
wall = s.get("compression_wall_s", 0)
if isinstance(t, str):
    t = json.loads(t)
if t and wall > 0:
    pct = lambda v: f"{100 * v / wall:.1f}"
    parts = f"{pct(t['pair'])} | {pct(t['walls'])} | {pct(t['integrate'])} | {pct(max(0.0, wall - t['total']))}"
else:
    parts = "n/a | n/a | n/a | n/a"
print(f"| {name} | {rc} | {s['settle_cpu_s']:.1f} | {comp:.1f} | {steps} | {rate:.3g} | {ratio} |"
      f" {parts} | {rate}")
EOF
)
  rate=${line##* }
  [ "$v" = full ] && full_rate=$rate
  echo "${line% *}"
done
