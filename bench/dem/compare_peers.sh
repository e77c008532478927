#!/usr/bin/env bash
# ct2dem against LAMMPS, LIGGGHTS and YADE on the peers' scenes, in ONE run, back to back, on
# N threads / N MPI ranks (default 1), timed in CPU seconds (user + sys of the whole process,
# /usr/bin/time; with mpirun, of all ranks), as the machine is shared and wall time measures the
# other users; the wall time is recorded too. Writes the peers CSV of bench/TRADEOFF.md and the
# raw logs.
#
#   bench/dem/compare_peers.sh PEERS_COPY BENCH_DEM OUT_DIR [--quick] [--threads N] [--no-yade]
#                              [--peers-csv FILE]
#
# PEERS_COPY: a scratch copy of /work/shared/peers (never committed) in which gen_scenes.py and
# the dense bed start have been made (run_peers.sh's first lines; see RESULTS.md).
# BENCH_DEM: the bench_dem executable. OUT_DIR gets runs/*.log|*.time, peers.csv, load.txt.
# --quick: agglomerate 500 steps, bed 500 steps, no YADE (about 2 minutes).
# --threads N: ct2dem with N OpenMP threads, LAMMPS/LIGGGHTS with mpirun -np N, YADE -jN. Tags
# and the CSV's threads column carry N; run once per N into the same OUT_DIR to compare.
# --report-only: no runs, rebuild OUT_DIR/peers.csv from the logs already in OUT_DIR/runs.
# --no-yade: the full scenes without YADE (it is 10-15x slower than the others: most of the
# script's time).
set -euo pipefail
peers="$(cd "${1:?usage: $0 PEERS_COPY BENCH_DEM OUT_DIR [--quick]}" && pwd)"
bench="$(readlink -f "${2:?bench_dem}")"
out="$(mkdir -p "${3:?OUT_DIR}" && cd "$3" && pwd)"
shift 3
quick="" peers_csv="" nt=1 report_only=0 no_yade=0
while [ $# -gt 0 ]; do
  case "$1" in
    --quick) quick=--quick ;;
    --threads) nt="${2:?--threads N}"; shift ;;
    --report-only) report_only=1 ;;
    --no-yade) no_yade=1 ;;
    --peers-csv) peers_csv="$(readlink -f "${2:?--peers-csv FILE}")"; shift ;;
    *) echo "compare_peers: unknown argument '$1'" >&2; exit 2 ;;
  esac
  shift
done
case "$nt" in 1|2|3|4|5|6|7|8) ;; *) echo "compare_peers: --threads '$nt': must be 1..8" >&2; exit 2 ;; esac
export OMP_NUM_THREADS=$nt OMP_WAIT_POLICY=passive
if [ "$(id -u)" = 0 ]; then export OMPI_ALLOW_RUN_AS_ROOT=1 OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1; fi
mpi=()
if [ "$nt" -gt 1 ]; then mpi=(mpirun --bind-to none -np "$nt" -x OMP_NUM_THREADS=1); fi
AS=2000 BS=2500 YADE=1
if [ "$quick" = "--quick" ]; then AS=500 BS=500 YADE=0; fi
if [ "$no_yade" = 1 ]; then YADE=0; fi
mkdir -p "$out/runs"
cd "$peers"
[ -f data/bed_dense.lmp ] || { echo "compare_peers: $peers/data/bed_dense.lmp missing (run the peers' prep)" >&2; exit 2; }
# LIGGGHTS's bed reads a copy with a second atom type (the lid); the peers' run_peers.sh makes it
# the same way. Without it a peer copy made by hand or passed in from elsewhere fails in LIGGGHTS.
[ -f data/bed_dense_2t.lmp ] || sed 's/^1 atom types/2 atom types/' data/bed_dense.lmp > data/bed_dense_2t.lmp

one() {  # one TAG cmd...
  local tag=$1
  shift
  echo "$(date -u +%T) $tag load $(cut -d' ' -f1-3 /proc/loadavg)" | tee -a "$out/load.txt" >&2
  rm -f "$out/runs/$tag.failed"
  /usr/bin/time -v -o "$out/runs/$tag.time" "$@" > "$out/runs/$tag.log" 2>&1 ||
    { echo "$tag failed" >&2; touch "$out/runs/$tag.failed"; }
}
T=_t$nt
if [ "$report_only" = 0 ]; then
one ct2dem_agg10000$T "$bench" agg 10000 "$AS" "$nt"
one lammps_agg10000$T "${mpi[@]}" lmp -in lammps/in.agg -var N 10000 -var vpl 0.2 -var steps "$AS" -var data data -log none
if [ "$YADE" = 1 ] && command -v yade > /dev/null; then
  one yade_agg10000$T env PEER_N=10000 PEER_STEPS="$AS" PEER_DATA=data PEER_OUT="$out/runs/yade_agg$T.hist" yade -j"$nt" -n -x yade/agg.py
fi
one ct2dem_bed$T "$bench" bedfile data/bed_dense.lmp data/bed_dense.lid "$BS" "$nt"
one lammps_bed$T "${mpi[@]}" lmp -in lammps/in.bed -var steps "$BS" -var data data -log none
one liggghts_bed$T "${mpi[@]}" liggghts -in liggghts/in.bed -var steps "$BS" -var data data -log none
if [ "$YADE" = 1 ] && command -v yade > /dev/null; then
  one yade_bed$T env PEER_STEPS="$BS" PEER_DATA=data yade -j"$nt" -n -x yade/bed.py
fi
echo "$(date -u +%T) end load $(cut -d' ' -f1-3 /proc/loadavg)" >> "$out/load.txt"
fi

python3 - "$out" "$AS" "$BS" <<'EOF'
import json, os, re, sys
out, AS, BS = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
def tv(path, key):
    for line in open(path, errors="replace"):
        if key in line:
            return line.split(":")[-1].strip()
    return None
rows = []
for f in sorted(os.listdir(os.path.join(out, "runs"))):
    if not f.endswith(".log"):
        continue
    tag = f[:-4]
    code, scene = tag.split("_")[0], ("agg10000" if "agg" in tag else "bed20k")
    threads = int(tag.rsplit("_t", 1)[1]) if "_t" in tag else 1
    t = os.path.join(out, "runs", tag + ".time")
    if not os.path.exists(t):
        continue
    if os.path.exists(os.path.join(out, "runs", tag + ".failed")):
        rows.append(f"dem,{scene},{code},{threads},failed,1,1")  # no figures from a failed run
        continue
    cpu = float(tv(t, "User time")) + float(tv(t, "System time"))
    el = [l for l in open(t, errors="replace") if "Elapsed (wall clock)" in l][0]
    hms = [float(x) for x in el.rsplit(" ", 1)[1].strip().split(":")]  # [h:]m:ss
    wall = sum(v * 60 ** (len(hms) - 1 - k) for k, v in enumerate(hms))
    rss = float(tv(t, "Maximum resident set size")) / 1024
    txt = open(os.path.join(out, "runs", f), errors="replace").read()
    n, steps = (10005, AS) if scene == "agg10000" else (20000, BS)
    m = {"cpu_s_whole_run": (cpu, "s"), "ball_steps_per_cpu_s": (n * steps / cpu, "1/s"),
         "wall_s_whole_run": (wall, "s"), "ball_steps_per_wall_s": (n * steps / wall, "1/s"),
         "peak_rss": (rss, "MB")}
    if code == "ct2dem":
        j = json.loads([l for l in txt.splitlines() if l.startswith("{")][-1])
        m["ball_steps_per_cpu_s_loop"] = (j["ball_steps_per_cpu_s"], "1/s")
        m["ball_steps_per_wall_s_loop"] = (j["ball_steps_per_s"], "1/s")
        m["contacts"] = (j["contacts"], "1")
        if scene == "agg10000":
            m["peak_platen_force"] = (j["peak_force_top"], "N")
            m["first_bond_failure_step"] = (j["first_break_step"], "step")
        else:
            m["lid_force"] = (j["lid_force"], "N")
    elif code == "yade":
        r = [l for l in txt.splitlines() if l.startswith("RESULT")]
        if r:
            kv = dict(x.split("=", 1) for x in r[-1].split()[1:])
            if scene == "agg10000":
                m["peak_platen_force"] = (float(kv["peak_force"]), "N")
                m["first_bond_failure_step"] = (int(kv["first_break_step_le"]), "step")
                m["contacts"] = (int(kv["contacts_unbonded"]), "1")
            else:
                m["lid_force"] = (float(kv["lid_force"]), "N")
                m["contacts"] = (int(kv["contacts"]), "1")
    else:
        nums = [[float(x) for x in l.split()] for l in txt.splitlines()
                if l.split() and l.split()[0].isdigit() and all(re.match(r"^-?[\d.eE+-]+$", x) for x in l.split())]
        if scene == "agg10000":
            th = [r for r in nums if len(r) == 6]
            fin = [r for r in nums if len(r) == 4]  # step contacts bonds broken
            if fin:
                m["contacts"] = (int(fin[-1][1]), "1")
            if th:
                pk = max(th, key=lambda r: abs(r[2]))
                m["peak_platen_force"] = (abs(pk[2]), "N")
                fb = [int(r[0]) for r in th if r[4] > 0]
                m["first_bond_failure_step"] = (fb[0] if fb else -1, "step")
        else:
            th = [r for r in nums if len(r) == 5]
            lig = [r for r in nums if len(r) == 4]
            fin = [r for r in nums if len(r) == 3]  # lammps: step contacts zlid
            if code == "lammps" and th:
                m["lid_force"] = (abs(th[-1][3]), "N")
            if code == "lammps" and fin:
                m["contacts"] = (int(fin[-1][1]), "1")
            if code == "liggghts" and len(lig) >= 2:  # ... step atoms ke flid, then step atoms nct flid
                m["lid_force"] = (abs(lig[-2][3]), "N")
                m["contacts"] = (int(lig[-1][2]), "1")
    for k, (v, u) in m.items():
        rows.append(f"dem,{scene},{code},{threads},{k},{v:.6g},{u}")
with open(os.path.join(out, "peers.csv"), "w") as fh:
    fh.write("stage,scene,code,threads,metric,value,unit\n" + "\n".join(rows) + "\n")
print("\n".join(rows))
EOF
[ -z "$peers_csv" ] || cp "$out/peers.csv" "$peers_csv"
