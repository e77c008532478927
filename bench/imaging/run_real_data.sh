#!/bin/sh
# Runs ct2dem-imaging on every volume of ../shared/data (read each folder's README.md for what
# the options below encode) and reports grain counts, size distributions and a labelled slice.
# Usage (from the repository root): bench/imaging/run_real_data.sh BUILD_DIR OUT_DIR
set -eu
build=${1:?build dir}
out=${2:?output dir}
data=${CT2DEM_DATA:-/work/shared/data}
mkdir -p "$out"
run() {
  name=$1
  shift
  /usr/bin/time -v "$build/bin/ct2dem-imaging" "$@" -o "$out/$name.h5" --threads 2 \
    --progress none --json >"$out/$name.json" 2>"$out/$name.err"
  "$build/bin/imaging_labels_report" "$out/$name.h5" "$out/$name.png" >"$out/$name.report"
  cat "$out/$name.json" "$out/$name.report"
  grep -E "Elapsed|Maximum resident|User time|System time" "$out/$name.err"
}
# 196 x 512 x 512 8-bit PNG, circular field of view (auto-detected), bright grains.
run casting "$data/casting-sand-ct-stack/images"
# 300³ binary multipage TIFF: threshold skipped, 3-D hole fill matters.
run carbonate "$data/carbonate-sand-kong-fonseca/small_zyx_uint8.tif"
# 10 x 1024 x 343 16-bit; the bright container wall is excluded by the sample circle
# (centre col 166, row 508, radius ~120 px per the README; 118 keeps off the wall).
run f50 "$data/f50-sand-ct-10slices" --voxel-size 13.15e-6 --fov 166,508,118
# 10 x 1004 x 924 16-bit, circular field of view (value 0 outside, auto-detected), strong noise.
run idox "$data/idox-crystals-binder-ct"
