#!/usr/bin/env bash
# Real-grain resolution study of the packing stage (issue 5): segments a real µCT crop with
# ct2dem-imaging, fits the grains with ct2dem-shape, then packs a handful of them (star-shaped,
# largest first) at resolution ratios 4…20 with the random and HCP methods (packing_bench
# --only-real). Writes OUT/labels.h5, OUT/shapes.h5 (not to be committed: derived from
# ../shared/data), OUT/resolution.csv and OUT/real_*.png.
#   bench/packing/real_grains.sh BIN_DIR OUT_DIR [STACK] [GRAINS]
# BIN_DIR holds ct2dem-imaging, ct2dem-shape and packing_bench (a build with
# -DCT2DEM_STAGES="imaging;shape;packing"). STACK defaults to the binary carbonate crop
# (carbonate-sand-kong-fonseca, 300³; its voxel size is not stated, 1e-5 m is assumed: every
# packing result here is relative to D_eq, so the value does not matter). GRAINS defaults to 5.
set -euo pipefail
bin="$(cd "${1:?usage: $0 BIN_DIR OUT_DIR [STACK] [GRAINS]}" && pwd)"
out="${2:?usage: $0 BIN_DIR OUT_DIR [STACK] [GRAINS]}"
stack="${3:-/work/shared/data/carbonate-sand-kong-fonseca/small_zyx_uint8.tif}"
grains="${4:-5}"
mkdir -p "$out"
"$bin/ct2dem-imaging" "$stack" -o "$out/labels.h5" --voxel-size 1e-5 --progress none
# Interior grains only: 9 in this crop, 8 of them not star-shaped (shelly fragments), so the
# grains cut by the crop border are kept too (closed meshes of a real, partly flat-cut shape), at
# degree 12 as in bench/shape/RESULTS.md section 4.
"$bin/ct2dem-shape" "$out/labels.h5" -o "$out/shapes.h5" --skip-bad --keep-border --degree 12 \
  --progress none
"$bin/packing_bench" --out "$out" --shapes "$out/shapes.h5" --only-real --real "$grains" \
  --skip-throughput --repeats 1
