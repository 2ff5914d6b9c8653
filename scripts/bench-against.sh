#!/usr/bin/env bash
# The swimmer bench of this tree and of an earlier revision, alternating in one run, so that
# both are measured under the same load (docs/performance.md):
#   bash scripts/bench-against.sh REV [ROUNDS] [-- PATH...]
# builds models/benches/swimmer.rs at REV (a git worktree under target/bench-against/, its own
# target directory) and at the working tree, then runs ROUNDS rounds (default 5), each one run
# of REV's bench (auto path: a revision before the bench's --path option has no other) and one
# of this tree's with every PATH given (default: auto). SWIMMER_BENCH_T and SWIMMER_BENCH_REPS
# are passed on (default here: T = 20, 1 run per case and round). Prints every run's lines
# and at the end each binary's one-swimmer and two-swimmer run times, best and median.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
rev=${1:?usage: bash scripts/bench-against.sh REV [ROUNDS] [-- PATH...]}
shift
rounds=5
if [[ $# -gt 0 && $1 != -- ]]; then rounds=$1; shift; fi
[[ $# -gt 0 && $1 == -- ]] && shift
paths=()
for p in "$@"; do paths+=(--path "$p"); done

work=target/bench-against
base=$work/$(git rev-parse --short "$rev")
if [[ ! -d $base ]]; then
    git worktree add --detach "$base" "$rev" >/dev/null
fi
bench_bin() { # dir target-dir -> path of the built bench binary
    (cd "$1" && CARGO_TARGET_DIR=$2 cargo bench -p pisces-models --bench swimmer --no-run --message-format=json 2>/dev/null) |
        python3 -c 'import json,sys
for l in sys.stdin:
    m = json.loads(l)
    if m.get("reason") == "compiler-artifact" and m["target"]["name"] == "swimmer" and m.get("executable"):
        print(m["executable"])'
}
old=$(bench_bin "$base" "$PWD/$work/target")
new=$(bench_bin . "$PWD/target")
cp "$old" "$work/old-bench"
cp "$new" "$work/new-bench"
export SWIMMER_BENCH_T=${SWIMMER_BENCH_T:-20} SWIMMER_BENCH_REPS=${SWIMMER_BENCH_REPS:-1}
log=$work/log.txt
: >"$log"
echo "baseline $rev ($(git rev-parse --short "$rev")) against the working tree ($(git rev-parse --short HEAD)$(git diff --quiet HEAD || echo ', with changes')); $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2-); T = $SWIMMER_BENCH_T, $rounds rounds" | tee -a "$log"
for r in $(seq 1 "$rounds"); do
    echo "== round $r, $(date -u +%H:%M:%S), load $(cut -d' ' -f1-3 /proc/loadavg)" | tee -a "$log"
    echo "-- old" | tee -a "$log"
    "$work/old-bench" --bench | tee -a "$log"
    echo "-- new" | tee -a "$log"
    "$work/new-bench" --bench "${paths[@]}" | tee -a "$log"
done
python3 - "$log" <<'EOF'
import re, sys, statistics
runs = {}
who = case = path = None
for line in open(sys.argv[1]):
    if line.startswith("-- "):
        who = line[3:].strip()
        path = "auto"
    m = re.match(r"(\d) swimmer", line)
    if m:
        case = m.group(1)
    m = re.match(r"\s+--path (\S+)", line)
    if m:
        path = m.group(1)
    # this bench: "run  best B s / median M s cpu (...)"; older ones: "run  W s wall / C s cpu"
    m = re.match(r"\s+run\s+best ([\d.]+) s / median", line) or re.match(r"\s+run\s+[\d.]+ s wall / ([\d.]+) s cpu", line)
    if m:
        runs.setdefault((who, path, case), []).append(float(m.group(1)))
print("\nrun times (cpu s, the best of each invocation): best / median over the rounds")
for (who, path, case), v in sorted(runs.items()):
    print(f"  {who:3} {path:10} {case} swimmer(s): {min(v):.3f} / {statistics.median(v):.3f}  ({len(v)} rounds)")
EOF
