#!/usr/bin/env bash
# Runs the main job on the bundled sample. As stages land this grows into the full pipeline:
# it runs `ct2dem run samples/crush.toml` once the driver exists, and until then the stages
# that exist, one after the other.
set -euo pipefail
build_dir="${1:-build}"
bin="$build_dir/bin"
out="${CT2DEM_DEMO_DIR:-out/demo}"
mkdir -p "$out"
if [ -x "$bin/ct2dem" ] && [ -f samples/crush.toml ]; then
  exec "$bin/ct2dem" run samples/crush.toml
fi
echo "demo: generating the phantom into $out/phantom" >&2
"$bin/ct2dem-phantom" -o "$out/phantom" --size 128 --grains 60 --seed 1
if [ -x "$bin/ct2dem-imaging" ]; then
  "$bin/ct2dem-imaging" "$out/phantom/slices" -o "$out/labels.h5" --voxel-size 1e-5
fi
if [ -x "$bin/ct2dem-shape" ]; then
  "$bin/ct2dem-shape" "$out/labels.h5" -o "$out/shapes.h5"
fi
if [ -x "$bin/ct2dem-packing" ]; then
  "$bin/ct2dem-packing" "$out/shapes.h5" -o "$out/agglomerates.h5"
fi
echo "demo: outputs in $out" >&2
