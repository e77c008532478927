#!/bin/sh
# Side-by-side run of ct2dem-imaging and the scikit-image + SciPy peer on one volume, with the
# same steps and parameters (Gaussian sigma 1 on grey input, Otsu, 3-D hole filling, exact EDT,
# h-maxima markers with h = 2, 6-connected watershed, regions under 50 voxels dropped).
# Peak memory from /usr/bin/time -v. Usage (from the repository root, after a build):
#   bench/imaging/run_peer.sh BUILD_DIR [VOLUME] [THREADS]
# Needs: apt-get install -y --no-install-recommends python3-skimage python3-scipy python3-tifffile time
set -eu
build=${1:?build dir}
volume=${2:-../shared/data/carbonate-sand-kong-fonseca/small_zyx_uint8.tif}
threads=${3:-2}
scratch=$(mktemp -d)
trap 'rm -rf "$scratch"' EXIT
cp /work/shared/peers/skimage_segment.py "$scratch/"  # the peer is not part of the repository
echo "== scikit-image peer"
OMP_NUM_THREADS=$threads /usr/bin/time -v /usr/bin/python3 "$scratch/skimage_segment.py" \
  "$volume" --fill-holes --h 2 --min-size 50 >"$scratch/peer.json" 2>"$scratch/peer.time"
cat "$scratch/peer.json"
grep -E "Elapsed|Maximum resident|User time|System time" "$scratch/peer.time"
echo "== ct2dem-imaging"
/usr/bin/time -v "$build/bin/ct2dem-imaging" "$volume" -o "$scratch/labels.h5" --threads "$threads" \
  --h 2 --min-voxels 50 --min-speck 0 --connectivity 6 --progress none --json \
  2>"$scratch/ours.time"
grep -E "Elapsed|Maximum resident|User time|System time" "$scratch/ours.time"
