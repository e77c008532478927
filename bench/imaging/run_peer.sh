#!/bin/sh
# Side-by-side run of ct2dem-imaging and the scikit-image + SciPy peer on one volume, with the
# same steps and parameters (Gaussian sigma 1 on grey input, Otsu, 3-D hole filling, exact EDT,
# h-maxima markers with h = 2, 6-connected watershed, regions under 50 voxels dropped).
# Peak memory from /usr/bin/time -v. Usage (from the repository root, after a build):
#   bench/imaging/run_peer.sh BUILD_DIR [VOLUME] [THREADS] [--peers-csv FILE] [--quick]
# --peers-csv appends nothing: it writes FILE with the header of bench/TRADEOFF.md and, for each
# code, rows wall_time (s), cpu_time (user + sys, s) and peak_rss (GiB). --quick changes nothing
# here (one run of each on the 300³ carbonate crop takes ~1 min) and is accepted for report.sh.
# Needs: apt-get install -y --no-install-recommends python3-skimage python3-scipy python3-tifffile time
set -eu
csv=""
build=""
volume=""
threads=""
while [ $# -gt 0 ]; do
  case "$1" in
    --peers-csv) csv=${2:?--peers-csv needs a file}; shift 2 ;;
    --quick) shift ;;
    *)
      if [ -z "$build" ]; then build=$1
      elif [ -z "$volume" ]; then volume=$1
      elif [ -z "$threads" ]; then threads=$1
      else echo "run_peer.sh: unexpected argument $1" >&2; exit 2
      fi
      shift ;;
  esac
done
: "${build:?usage: run_peer.sh BUILD_DIR [VOLUME] [THREADS] [--peers-csv FILE] [--quick]}"
data=${CT2DEM_DATA:-/work/shared/data}
volume=${volume:-$data/carbonate-sand-kong-fonseca/small_zyx_uint8.tif}
threads=${threads:-2}
if [ ! -e "$volume" ]; then
  echo "run_peer.sh: $volume not found (real data lives in $data); skipped" >&2
  exit 0
fi
if [ ! -f /work/shared/peers/skimage_segment.py ]; then
  echo "run_peer.sh: the peer /work/shared/peers/skimage_segment.py is missing; skipped" >&2
  exit 0
fi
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
echo "load average: $(cut -d' ' -f1-3 /proc/loadavg)"
if [ -n "$csv" ]; then
  scene=$(basename "$volume" | sed 's/\.[^.]*$//')
  # GNU time -v: "Elapsed (wall clock) time (h:mm:ss or m:ss): 0:36.12".
  rows() {
    awk -v code="$1" -v scene="$scene" -v threads="$threads" '
      /Elapsed \(wall clock\)/ { n = split($NF, p, ":"); w = 0; for (i = 1; i <= n; i++) w = w * 60 + p[i] }
      /User time/ { u = $NF } /System time/ { s = $NF }
      /Maximum resident set size/ { rss = $NF / 1048576 }
      END {
        printf "imaging,%s,%s,%s,wall_time,%.3f,s\n", scene, code, threads, w
        printf "imaging,%s,%s,%s,cpu_time,%.3f,s\n", scene, code, threads, u + s
        printf "imaging,%s,%s,%s,peak_rss,%.3f,GiB\n", scene, code, threads, rss
      }' "$2"
  }
  {
    echo "stage,scene,code,threads,metric,value,unit"
    rows scikit-image "$scratch/peer.time"
    rows ct2dem "$scratch/ours.time"
  } >"$csv"
  echo "wrote $csv"
fi
