#!/usr/bin/env bash
# Throughput of `pisces run` under 1, 2 and 3 MPI ranks (one thread each) on
# examples/cluster/throughput.toml, plus one process with 2 threads for comparison;
# REPS rounds (default 3), the rank counts alternating within each round. Prints one line
# per run (wall seconds, CPU seconds of all ranks, load average) and a table: model runs
# per second from the median and from the best wall time, parallel efficiency
# (throughput / (ranks x throughput of 1 rank)) of both, and CPU seconds per model run
# (all ranks; what MPI adds shows there, whatever the load). Needs a `--features mpi` build:
#
#   cargo build --release --features mpi && scripts/mpi-throughput.sh [REPS] [OUT_DIR]
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
reps=${1:-3}
out=${2:-runs/throughput}
bin=target/release/pisces
cfg=examples/cluster/throughput.toml
mpi=(mpirun --oversubscribe --mca btl self,vader,tcp --mca btl_tcp_if_include lo --mca oob_tcp_if_include lo)
export OMPI_ALLOW_RUN_AS_ROOT=1 OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1
mkdir -p "$out"
: > "$out/runs.tsv"
for r in $(seq 1 "$reps"); do
    for k in 1 2 3 threads2; do
        dir="$out/r${r}_$k"
        load=$(cut -d' ' -f1 /proc/loadavg)
        if [ "$k" = threads2 ]; then
            /usr/bin/time -f "%U %S" -o "$out/cpu" "$bin" run "$cfg" --out "$dir" --force -q -j 2 > /dev/null
        else
            /usr/bin/time -f "%U %S" -o "$out/cpu" "${mpi[@]}" -n "$k" "$bin" run "$cfg" --out "$dir" --force -q -j 1 > /dev/null
        fi
        python3 - "$dir" "$k" "$load $(cut -d' ' -f1 /proc/loadavg)" "$(cat "$out/cpu")" >> "$out/runs.tsv" <<'PY'
import json, sys
d, k, load, cpu = sys.argv[1:]
s = json.load(open(f"{d}/summary.json")); t = json.load(open(f"{d}/timing.json"))
n = s["evaluations"]["evaluations"]
cpu = sum(float(x) for x in cpu.split())
print(f"{k}\t{n}\t{t['total_seconds']:.3f}\t{cpu:.2f}\t{load}")
PY
        tail -n 1 "$out/runs.tsv"
    done
done
python3 - "$out/runs.tsv" <<'PY'
import statistics, sys
rows = [l.rstrip("\n").split("\t") for l in open(sys.argv[1])]
by = {}
for k, n, sec, cpu, load in rows:
    by.setdefault(k, []).append((int(n), float(sec), float(cpu)))
n1 = by["1"][0][0]
med1 = n1 / statistics.median(r[1] for r in by["1"])
best1 = n1 / min(r[1] for r in by["1"])
print("\n| ranks × threads | model runs | wall s: median (best) | runs/s: median (best) | efficiency: median (best) | CPU s per run |")
print("|---|---|---|---|---|---|")
for k in ["1", "2", "3", "threads2"]:
    v = by[k]
    n = v[0][0]
    med, best = statistics.median(r[1] for r in v), min(r[1] for r in v)
    procs = 2 if k == "threads2" else int(k)
    label = "1 × 2 (threads, no MPI)" if k == "threads2" else f"{k} × 1"
    cpu = statistics.median(r[2] / r[0] for r in v)
    print(f"| {label} | {n} | {med:.1f} ({best:.1f}) | {n / med:.2f} ({n / best:.2f}) | "
          f"{100 * n / med / (procs * med1):.0f} % ({100 * n / best / (procs * best1):.0f} %) | {cpu:.3f} |")
PY
