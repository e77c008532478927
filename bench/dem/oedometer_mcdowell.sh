#!/bin/sh
# McDowell & de Bono (2013) check for the oedometer: the normal compression line of a crushable
# sand is linear in log e - log sigma with slope 1/(2b), b the size effect of particle strength
# (sigma_av ~ d^-b; b = 3/m for Weibull statistics of modulus m). This script
#   1. packs the same grains at several resolutions (packing --ratio k): agglomerates made of
#      balls of one size are then of sizes d ~ k (strengths are scale-free in this DEM: linear
#      deformability contacts and bond strengths given as stresses, so sigma_f depends only on
#      the number of balls across a grain, i.e. on k),
#   2. crushes each batch between platens with the bonds of samples/oedometer_scene.toml,
#   3. fits ln(mean sigma_f) against ln k  -> b_size, and reads the Weibull m of each batch
#      -> b_weibull = 3/m,
#   4. reads the log e - log sigma slope of an oedometer run (its results.h5 /summary) and prints
#      the three side by side, with 1/(2 slope), the b the slope implies.
#
#   bench/dem/oedometer_mcdowell.sh BIN_DIR SHAPES_H5 OEDOMETER_RESULTS_H5 [GRAINS] [RATIOS] [THREADS]
#
# e.g. bench/dem/oedometer_mcdowell.sh build-oedo-full/bin out/oedometer/shapes.h5 \
#        out/oedometer/oedometer.h5 3,5,6,7,8,10,12,13,14,15,17,19 "5 7 9.3" 2
# Prints a Markdown table (and writes it to oedometer_mcdowell.md in the current directory).
# PACKING_OPTIONS (environment) adds options to every packing run, e.g. "--solid-fraction 0.4":
# coarse resolutions cannot reach the default solid-fraction floor.
set -eu
bin=$1
shapes=$2
oed=$3
grains=${4:-3,5,6,7,8,10,12,13,14,15,17,19}
ratios=${5:-5 7 9.3}
threads=${6:-2}
here=$(cd "$(dirname "$0")/../.." && pwd)
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT

# The crush scene with the oedometer's contact and bond laws (Weibull bonds, 50 MPa, m = 5).
# (Both strength tables: the shear one has no trailing comments, so no pattern may need one.)
sed -e 's/^distribution = "constant"/distribution = "weibull"/' \
    -e 's/^mean = 1e7/mean = 5e7/' -e 's/^modulus = 0\.0/modulus = 5.0/' \
    -e 's/^vtk = .*/vtk = false/' -e 's/^plots = .*/plots = false/' \
    "$here/samples/crush_scene.toml" > "$work/crush.toml"

for k in $ratios; do
  # shellcheck disable=SC2086 # PACKING_OPTIONS is a list of options
  "$bin/ct2dem-packing" "$shapes" -o "$work/agg_$k.h5" --ratio "$k" --seed 11 \
    --grains "$grains" --threads "$threads" -q --progress none ${PACKING_OPTIONS:-}
  "$bin/ct2dem-dem" crush "$work/agg_$k.h5" --scene "$work/crush.toml" --all \
    -o "$work/crush_$k.h5" --threads "$threads" -q --progress none --json > "$work/crush_$k.json"
done

slope=$(h5dump -a /summary/loglog_slope "$oed" 2>/dev/null | sed -n 's/^ *(0): *//p' | head -1)
python3 - "$work" "$slope" $ratios <<'EOF' | tee oedometer_mcdowell.md
import json, math, sys
work, slope, ratios = sys.argv[1], sys.argv[2], sys.argv[3:]
rows = []
for k in ratios:
    s = json.load(open(f"{work}/crush_{k}.json"))
    real = s.get("real", s)
    rows.append((float(k), real.get("mean_strength"), (real.get("weibull") or {}).get("m"),
                 real.get("crushed")))
print("| packing ratio k (d ~ k) | grains crushed | mean strength (MPa) | Weibull m | 3/m |")
print("| ---: | ---: | ---: | ---: | ---: |")
for k, s, m, n in rows:
    print(f"| {k:g} | {n} | {s / 1e6:.3f} | {m:.2f} | {3 / m:.3f} |" if m else f"| {k:g} | {n} | {s / 1e6:.3f} | - | - |")
xs = [math.log(k) for k, s, m, n in rows if s]
ys = [math.log(s) for k, s, m, n in rows if s]
b_size = float("nan")
if len(xs) >= 2:
    mx, my = sum(xs) / len(xs), sum(ys) / len(ys)
    b_size = -sum((x - mx) * (y - my) for x, y in zip(xs, ys)) / sum((x - mx) ** 2 for x in xs)
ms = [m for k, s, m, n in rows if m]
b_weibull = 3 / (sum(ms) / len(ms)) if ms else float("nan")
print()
print("| quantity | value |")
print("| --- | ---: |")
print(f"| b from sizes (sigma_av ~ d^-b, fit over k) | {b_size:.3f} |")
print(f"| b = 3/m (mean Weibull m of the batches) | {b_weibull:.3f} |")
if slope:
    sl = float(slope)
    print(f"| simulated NCL slope, log e - log sigma | {sl:.3f} |")
    print(f"| b implied by the slope, 1/(2 slope) | {1 / (2 * sl):.3f} |")
    for name, b in (("sizes", b_size), ("3/m", b_weibull)):
        if b == b and b > 0:
            print(f"| predicted slope 1/(2b), b from {name} | {1 / (2 * b):.3f} |")
else:
    print("| simulated NCL slope | not in the results file (too few post-yield points) |")
EOF
