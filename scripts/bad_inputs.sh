#!/usr/bin/env bash
# Runs every bad input we know of against the real executables and checks the contract of
# DESIGN.md: a non-zero exit code, a message on stderr that names the stage, and no output file
# left behind. Prints a Markdown table (the one in docs/bad-inputs.md) and exits 1 if any case
# breaks the contract.
#   scripts/bad_inputs.sh BIN_DIR [WORK_DIR]
set -uo pipefail
bin="${1:?usage: $0 BIN_DIR [WORK_DIR]}"
bin="$(cd "$bin" && pwd)"
src="$(cd "$(dirname "$0")/.." && pwd)"
work="${2:-$(mktemp -d)}"
mkdir -p "$work"
work="$(cd "$work" && pwd)"
cd "$work"
rm -rf fx
failures=0
cases=0
known_breaks=0
known=""  # set by `known_break REASON` for the next row only
known_break() { known="$1"; }

row() {  # row EXPECTED_CODE "description" OUTPUT_PATH cmd...
  local expect="$1" what="$2" out="$3"
  shift 3
  rm -rf "$out"
  # Every file in the working directory and the fixture folder, before the run: anything new
  # afterwards (a temporary file, a half-written output next to the named one) breaks the contract.
  local before after
  before="$(find . -path ./fx/phantom -prune -o -path ./fx/small -prune -o -path ./fx/rings -prune -o -print | sort)"
  local err code
  err="$("$@" 2>&1 >/dev/null)"
  code=$?
  after="$(find . -path ./fx/phantom -prune -o -path ./fx/small -prune -o -path ./fx/rings -prune -o -print | sort)"
  local first
  # The working directory's absolute path (the driver prints absolute config paths) is shown as
  # relative, so the table in docs/bad-inputs.md does not depend on where it was generated.
  first="$(printf '%s\n' "$err" | grep -v '^\s*$' | head -n 1 | sed "s|$work/||g" | cut -c1-160 | sed 's/|/\\|/g')"
  # The message names the stage: "stage: ..." (the driver's "ct2dem: ...").
  local stage="${what%%:*}"
  [ "$stage" = pipeline ] && stage=ct2dem
  [ "$stage" = oedometer ] && stage="\(oedometer\|dem\)"
  local verdict="ok"
  if [ "$code" -eq 0 ]; then verdict="FAIL: exit 0"; fi
  if [ "$expect" != "-" ] && [ "$code" -ne "$expect" ]; then verdict="FAIL: exit $code, expected $expect"; fi
  if [ -e "$out" ] && [ -n "$(ls -A "$out" 2>/dev/null || echo file)" ]; then verdict="FAIL: output left"; fi
  if [ "$before" != "$after" ]; then
    verdict="FAIL: left $(comm -13 <(printf '%s\n' "$before") <(printf '%s\n' "$after") | head -n 3 | tr '\n' ' ')"
  fi
  if [ -z "$first" ]; then
    verdict="FAIL: no message"
  elif ! printf '%s\n' "$first" | grep -q "^$stage:"; then
    verdict="FAIL: message does not name the stage"
  fi
  # A case that left something: clean up so the next case starts from the same tree.
  comm -13 <(printf '%s\n' "$before") <(printf '%s\n' "$after") | xargs -r rm -rf
  cases=$((cases + 1))
  if [ "$verdict" != ok ] && [ -n "$known" ]; then
    # A break that is known and reported, not fixed yet: shown, counted apart, not a failure.
    verdict="known break ($known): $verdict"
    known_breaks=$((known_breaks + 1))
  elif [ "$verdict" != ok ]; then
    failures=$((failures + 1))
  fi
  known=""
  printf '| %s | %s | `%s` | %s |\n' "$what" "$code" "$first" "$verdict"
}

# Fixtures: a small valid chain, made with the tools themselves.
"$bin/ct2dem-phantom" -o fx/phantom --size 64 --grains 12 --d50 16 --min-solid-fraction 0.3 \
  --seed 3 -q --progress none >/dev/null 2>&1 || { echo "bad_inputs: cannot make the phantom fixture" >&2; exit 1; }
"$bin/ct2dem-imaging" fx/phantom/slices -o fx/labels.h5 --voxel-size 1e-5 -q --progress none >/dev/null 2>&1 || { echo "bad_inputs: imaging fixture failed" >&2; exit 1; }
"$bin/ct2dem-shape" fx/labels.h5 -o fx/shapes.h5 --degree 8 --keep-border --skip-bad -q --progress none >/dev/null 2>&1 || { echo "bad_inputs: shape fixture failed" >&2; exit 1; }
"$bin/ct2dem-packing" fx/shapes.h5 -o fx/agg.h5 --ratio 4 -q --progress none >/dev/null 2>&1 || { echo "bad_inputs: packing fixture failed" >&2; exit 1; }
mkdir -p fx/empty fx/mixed fx/garbage
cp fx/phantom/slices/$(ls fx/phantom/slices | head -1) fx/mixed/a.tif
# The same small chain with the phantom's strongest ring artefacts (seed 4 measures 0.22, above
# the 0.115 at which --rings off stops).
"$bin/ct2dem-phantom" -o fx/rings --size 64 --grains 12 --d50 16 --min-solid-fraction 0.3 \
  --ring-artifacts 1.0 --seed 4 -q --progress none >/dev/null 2>&1 || { echo "bad_inputs: ringed phantom fixture failed" >&2; exit 1; }
"$bin/ct2dem-phantom" -o fx/small --size 48 --grains 20 --d50 10 --min-solid-fraction 0.2 -q --progress none >/dev/null 2>&1 || { echo "bad_inputs: small phantom fixture failed" >&2; exit 1; }
cp fx/small/slices/$(ls fx/small/slices | head -1) fx/mixed/b.tif
printf 'this is not a TIFF' > fx/garbage/slice_0000.tif
printf 'not hdf5' > fx/text.h5
head -c 1000 /dev/zero > fx/raw.bin
head -c 64000 /dev/zero > fx/zeros.raw
head -c 64000 /dev/zero | tr '\0' '\377' > fx/ones.raw
printf 'solid cube\nfacet normal 0 0 1\nouter loop\nvertex 0 0 0\nvertex 1 0 0\nvertex 0 1 0\nendloop\nendfacet\nendsolid cube\n' > fx/open.stl
# A tetrahedron with inward faces (inverted orientation).
printf 'solid t\n' > fx/inverted.stl
for f in "0 0 0 1 0 0 0 1 0" "0 0 0 0 0 1 1 0 0" "0 0 0 0 1 0 0 0 1" "1 0 0 0 0 1 0 1 0"; do
  set -- $f
  printf 'facet normal 0 0 0\nouter loop\nvertex %s %s %s\nvertex %s %s %s\nvertex %s %s %s\nendloop\nendfacet\n' "$@" >> fx/inverted.stl
done
printf 'endsolid t\n' >> fx/inverted.stl
scene="$src/samples/crush_scene.toml"
sed 's/^friction = 0.5/frictoin = 0.5/' "$scene" > fx/typo.toml
sed 's/^friction = 0.5/friction = -0.2/' "$scene" > fx/negfriction.toml
sed '0,/^modulus = 1e9/s//modulus = -1e9/' "$scene" > fx/negmodulus.toml
sed 's/^density = 2650.0/density = 0.0/' "$scene" > fx/zerodensity.toml
sed 's/^step = 0.0 /step = 1.0 /' "$scene" > fx/bigstep.toml
printf '[jobs.a]\nstage = "shape"\ninput = "b"\noutput = "a.h5"\n[jobs.b]\nstage = "packing"\ninput = "a"\noutput = "b.h5"\n' > fx/cycle.toml
printf '[jobs.a]\nstage = "phantom"\noutput = "p"\nfrobnicate = 3\n' > fx/unknown.toml
printf '[jobs.a]\nstage = "teleport"\noutput = "p"\n' > fx/noexe.toml
printf '[jobs.a]\nstage = "shape"\ninput = "fx/labels.h5"\noutput = "fx/s.h5"\ngrains = "0-10000000"\n' > fx/hugegrains.toml
sed 's/^check_interval = 1000/check_interval = 4294967297/' "$scene" > fx/int33.toml
oscene="$src/samples/oedometer_scene.toml"
sed 's/^inertial_number = /inertial_numbr = /' "$oscene" > fx/o_typo.toml
sed 's/^target_stress = /target_stress = -/' "$oscene" > fx/o_negstress.toml
sed 's/^placement = "drop"/placement = "heap"/' "$oscene" > fx/o_placement.toml
sed 's/^check_interval = 1000/check_interval = 4294967297/' "$oscene" > fx/o_int33.toml
sed 's/^step = 0.0 /step = 1.0 /' "$oscene" > fx/o_bigstep.toml
sed 's/^restitution = 1.0 /restitution = 0.0 /' "$oscene" > fx/o_restitution.toml
# Binary STL whose triangle count (2^32 - 1) claims far more data than the file holds.
{ head -c 80 /dev/zero; printf '\377\377\377\377'; head -c 50 /dev/zero; } > fx/count.stl
# ASCII STL with a NaN vertex (the fuzzer's finding in the shape reader; packing's reader here).
sed '0,/vertex 0 0 0/s//vertex nan 0 0/' fx/inverted.stl > fx/nan.stl

echo "| bad input | exit | message (first line) | contract |"
echo "| --- | --- | --- | --- |"
P="-q --progress none"
row 2 "phantom: negative --size" o1 "$bin/ct2dem-phantom" -o o1 --size -5 $P
row 2 "phantom: --bits 12" o1 "$bin/ct2dem-phantom" -o o1 --bits 12 $P
row 2 "phantom: solid fraction that cannot be reached" o1 "$bin/ct2dem-phantom" -o o1 --size 48 --grains 10 --min-solid-fraction 0.95 $P
row 2 "phantom: grains too big for the container" o1 "$bin/ct2dem-phantom" -o o1 --size 32 --d50 200 $P
row 2 "phantom: negative --snr spread / roughness out of range" o1 "$bin/ct2dem-phantom" -o o1 --roughness 0.9 $P
row - "imaging: input path does not exist" o.h5 "$bin/ct2dem-imaging" nowhere -o o.h5 --voxel-size 1e-5 $P
row 2 "imaging: empty slice directory" o.h5 "$bin/ct2dem-imaging" fx/empty -o o.h5 --voxel-size 1e-5 $P
row 2 "imaging: slices of different sizes" o.h5 "$bin/ct2dem-imaging" fx/mixed -o o.h5 --voxel-size 1e-5 $P
row - "imaging: unreadable slice (garbage .tif)" o.h5 "$bin/ct2dem-imaging" fx/garbage -o o.h5 --voxel-size 1e-5 $P
row 2 "imaging: raw size not matching --shape" o.h5 "$bin/ct2dem-imaging" fx/raw.bin --shape 10,10,11 -o o.h5 --voxel-size 1e-5 $P
row 2 "imaging: unsupported --dtype" o.h5 "$bin/ct2dem-imaging" fx/raw.bin --shape 10,10,10 --dtype int7 -o o.h5 --voxel-size 1e-5 $P
row 2 "imaging: --voxel-size 0" o.h5 "$bin/ct2dem-imaging" fx/phantom/slices -o o.h5 --voxel-size 0 $P
row 2 "imaging: negative voxel size" o.h5 "$bin/ct2dem-imaging" fx/phantom/slices -o o.h5 --voxel-size=-1e-5 $P
row 2 "imaging: ROI outside the volume" o.h5 "$bin/ct2dem-imaging" fx/phantom/slices -o o.h5 --voxel-size 1e-5 --roi 60,60,60,10,10,10 $P
row 2 "imaging: all-background volume" o.h5 "$bin/ct2dem-imaging" fx/zeros.raw --shape 40,40,40 -o o.h5 --voxel-size 1e-5 $P
row 2 "imaging: all-solid volume" o.h5 "$bin/ct2dem-imaging" fx/ones.raw --shape 40,40,40 -o o.h5 --voxel-size 1e-5 --fov none $P
row 1 "imaging: strong ring artefacts with the default --rings off (64³ phantom, --ring-artifacts 1.0)" o.h5 "$bin/ct2dem-imaging" fx/rings/slices -o o.h5 --voxel-size 1e-5 $P
row 2 "imaging: threshold that leaves no grains" o.h5 "$bin/ct2dem-imaging" fx/phantom/slices -o o.h5 --voxel-size 1e-5 --threshold 300 $P
row - "shape: labels file missing" o.h5 "$bin/ct2dem-shape" fx/none.h5 -o o.h5 $P
row 3 "shape: input is not HDF5" o.h5 "$bin/ct2dem-shape" fx/text.h5 -o o.h5 $P
row 3 "shape: wrong schema (agglomerates.h5 given)" o.h5 "$bin/ct2dem-shape" fx/agg.h5 -o o.h5 $P
row 2 "shape: grain id that does not exist" o.h5 "$bin/ct2dem-shape" fx/labels.h5 -o o.h5 --grains 99999 --keep-border $P
row 2 "shape: negative degree" o.h5 "$bin/ct2dem-shape" fx/labels.h5 -o o.h5 --degree -1 $P
row 2 "shape: degree too high for the grains" o.h5 "$bin/ct2dem-shape" fx/labels.h5 -o o.h5 --degree 150 --keep-border $P
row 2 "packing: shapes file missing" o.h5 "$bin/ct2dem-packing" fx/none.h5 -o o.h5 $P
row 3 "packing: wrong schema (labels.h5 given)" o.h5 "$bin/ct2dem-packing" fx/labels.h5 -o o.h5 $P
row 2 "packing: open mesh (one triangle)" o.h5 "$bin/ct2dem-packing" fx/open.stl -o o.h5 --ball-radius 0.05 $P
row 2 "packing: inverted orientation" o.h5 "$bin/ct2dem-packing" fx/inverted.stl -o o.h5 --ball-radius 0.02 $P
row 2 "packing: r_min > r_max" o.h5 "$bin/ct2dem-packing" fx/shapes.h5 -o o.h5 --r-min 2e-5 --r-max 1e-5 $P
row 2 "packing: grain smaller than one ball" o.h5 "$bin/ct2dem-packing" fx/shapes.h5 -o o.h5 --ball-radius 1e-2 $P
row 2 "packing: empty selection (unknown grain)" o.h5 "$bin/ct2dem-packing" fx/shapes.h5 -o o.h5 --grains 99999 $P
row 2 "packing: solid fraction that cannot be reached" o.h5 "$bin/ct2dem-packing" fx/shapes.h5 -o o.h5 --solid-fraction 0.95 $P
row 2 "packing: size distribution with a (mono-sized) lattice" o.h5 "$bin/ct2dem-packing" fx/shapes.h5 -o o.h5 --method hcp --radius-ratio 2 $P
row 2 "dem: agglomerates file missing" o.h5 "$bin/ct2dem-dem" crush fx/none.h5 --scene "$scene" -o o.h5 --grain 1 $P
row - "dem: wrong schema (shapes.h5 given)" o.h5 "$bin/ct2dem-dem" crush fx/shapes.h5 --scene "$scene" -o o.h5 --grain 1 $P
row 2 "dem: unknown grain" o.h5 "$bin/ct2dem-dem" crush fx/agg.h5 --scene "$scene" -o o.h5 --grain 99999 $P
row 2 "dem: scene key with a typo" o.h5 "$bin/ct2dem-dem" crush fx/agg.h5 --scene fx/typo.toml -o o.h5 --all $P
row 2 "dem: friction < 0" o.h5 "$bin/ct2dem-dem" crush fx/agg.h5 --scene fx/negfriction.toml -o o.h5 --all $P
row 2 "dem: negative stiffness (modulus)" o.h5 "$bin/ct2dem-dem" crush fx/agg.h5 --scene fx/negmodulus.toml -o o.h5 --all $P
row 2 "dem: zero density" o.h5 "$bin/ct2dem-dem" crush fx/agg.h5 --scene fx/zerodensity.toml -o o.h5 --all $P
row 2 "dem: time step above critical" o.h5 "$bin/ct2dem-dem" crush fx/agg.h5 --scene fx/bigstep.toml -o o.h5 --all $P
row 2 "dem: scene file missing" o.h5 "$bin/ct2dem-dem" crush fx/agg.h5 --scene fx/none.toml -o o.h5 --all $P
row 2 "imaging: --roi offset + extent wrapping past 2^64" o.h5 "$bin/ct2dem-imaging" fx/phantom/slices -o o.h5 --voxel-size 1e-5 --roi 18446744073709551615,0,0,2,10,10 $P
row 2 "imaging: raw --shape whose byte count wraps past 2^64" o.h5 "$bin/ct2dem-imaging" fx/raw.bin --shape 4294967296,4294967296,2 -o o.h5 --voxel-size 1e-5 $P
row - "packing: binary STL whose triangle count exceeds the file" o.h5 "$bin/ct2dem-packing" fx/count.stl -o o.h5 --ball-radius 0.05 $P
row - "packing: NaN vertex in an STL" o.h5 "$bin/ct2dem-packing" fx/nan.stl -o o.h5 --ball-radius 0.02 $P
row 2 "dem: scene integer beyond 32 bits" o.h5 "$bin/ct2dem-dem" crush fx/agg.h5 --scene fx/int33.toml -o o.h5 --all $P
row 2 "oedometer: agglomerates file missing" o.h5 "$bin/ct2dem-dem" oedometer fx/none.h5 --scene "$oscene" -o o.h5 $P
row - "oedometer: wrong schema (labels.h5 given)" o.h5 "$bin/ct2dem-dem" oedometer fx/labels.h5 --scene "$oscene" -o o.h5 $P
row 2 "oedometer: scene key with a typo" o.h5 "$bin/ct2dem-dem" oedometer fx/agg.h5 --scene fx/o_typo.toml -o o.h5 $P
row 2 "oedometer: negative target stress" o.h5 "$bin/ct2dem-dem" oedometer fx/agg.h5 --scene fx/o_negstress.toml -o o.h5 $P
row 2 "oedometer: unknown placement" o.h5 "$bin/ct2dem-dem" oedometer fx/agg.h5 --scene fx/o_placement.toml -o o.h5 $P
row 2 "oedometer: scene integer beyond 32 bits" o.h5 "$bin/ct2dem-dem" oedometer fx/agg.h5 --scene fx/o_int33.toml -o o.h5 $P
row 2 "oedometer: restitution 0" o.h5 "$bin/ct2dem-dem" oedometer fx/agg.h5 --scene fx/o_restitution.toml -o o.h5 $P
row 2 "oedometer: time step above critical" o.h5 "$bin/ct2dem-dem" oedometer fx/agg.h5 --scene fx/o_bigstep.toml -o o.h5 $P
row 2 "pipeline: grain range of more than 10 million ids" fx/s.h5 "$bin/ct2dem" run fx/hugegrains.toml $P
row 2 "pipeline: unknown key in the TOML" fx/p "$bin/ct2dem" run fx/unknown.toml $P
row 2 "pipeline: a cycle" fx/a.h5 "$bin/ct2dem" run fx/cycle.toml $P
row 2 "pipeline: unknown stage / missing executable" fx/p "$bin/ct2dem" run fx/noexe.toml $P
echo
echo "$cases cases, $failures breaking the contract, $known_breaks known break(s) not fixed yet (marked)."
[ "$failures" -eq 0 ]
