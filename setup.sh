#!/usr/bin/env bash
# Installs what ct2dem needs (Debian 12 packages, only when missing), configures and builds.
# Then, by verb:
#   ./setup.sh          set up and build only
#   ./setup.sh demo     set up, build and run the full pipeline on the bundled sample
#   ./setup.sh test     set up, build and run the test suite (what CI runs)
# Safe to rerun: installed packages are skipped, the build is incremental.
# Environment: BUILD_DIR (default build), CT2DEM_SANITIZE=1 for an ASan+UBSan build,
# CT2DEM_JOBS (default: all cores), CT2DEM_STAGES (default: all; e.g. "shape;packing").
set -euo pipefail
cd "$(dirname "$0")"

verb="${1:-build}"
case "$verb" in build|demo|test) ;; *) echo "usage: $0 [build|demo|test]" >&2; exit 2 ;; esac

packages=(
  build-essential cmake pkg-config git ca-certificates
  libopencv-core-dev libopencv-imgproc-dev libopencv-imgcodecs-dev libopencv-photo-dev
  libcgal-dev libeigen3-dev libfftw3-dev libhdf5-dev hdf5-tools libvtk9-dev
  libcli11-dev libtomlplusplus-dev libfmt-dev libgtest-dev libxxhash-dev libtiff-dev
)
missing=()
for p in "${packages[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if [ ${#missing[@]} -gt 0 ]; then
  echo "setup: installing ${#missing[@]} Debian packages: ${missing[*]}" >&2
  sudo_cmd=()
  [ "$(id -u)" -eq 0 ] || sudo_cmd=(sudo)
  export DEBIAN_FRONTEND=noninteractive
  "${sudo_cmd[@]}" apt-get update -qq
  "${sudo_cmd[@]}" apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
fi

build_dir="${BUILD_DIR:-build}"
jobs="${CT2DEM_JOBS:-$(nproc)}"
cmake_args=(-S . -B "$build_dir" -DCMAKE_BUILD_TYPE=Release)
[ "${CT2DEM_SANITIZE:-0}" = 1 ] && cmake_args+=(-DCT2DEM_SANITIZE=ON -DCMAKE_BUILD_TYPE=RelWithDebInfo -DCT2DEM_BUILD_BENCH=OFF)
[ -n "${CT2DEM_STAGES+x}" ] && cmake_args+=("-DCT2DEM_STAGES=${CT2DEM_STAGES}")
if [ ! -f "$build_dir/CMakeCache.txt" ] || [ "${CT2DEM_SANITIZE:-0}" = 1 ] || [ -n "${CT2DEM_STAGES+x}" ]; then
  cmake "${cmake_args[@]}" >/dev/null
fi
cmake --build "$build_dir" -j "$jobs"

case "$verb" in
  demo)
    exec scripts/demo.sh "$build_dir"
    ;;
  test)
    cd "$build_dir"
    # Tests run -j "$jobs" at once, most with OpenMP: spinning waits (libgomp's default) burn
    # a core each while another test needs it. Results do not depend on the wait policy.
    export OMP_WAIT_POLICY="${OMP_WAIT_POLICY:-passive}"
    exec ctest --output-on-failure -j "$jobs" --timeout 900
    ;;
esac
