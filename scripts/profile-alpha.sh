#!/usr/bin/env bash
# Profile log-likelihood in α of a swimmer configuration with one relative noise level s
# (σ = s·β for every output), maximised over s: −(m/2)·ln Σ(D − g(α))², relative to its
# maximum over the grid — the exact likelihood's shape, independent of any sampler or
# emulator. Runs `pisces simulate` once per α (two at a time) and compares its noise-free
# outputs with the configuration's data set (an α already simulated in OUT_DIR is reused).
# Needs python3 for the arithmetic.
#
#   scripts/profile-alpha.sh CONFIG.toml "0.5 0.75 1.0 1.25" [OUT_DIR]
#
# Prints one line per α: α, profile log-likelihood relative to the maximum, and the rms
# residual (the maximum-likelihood σ at that α).
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
cfg=$1
grid=$2
out=${3:-runs/profile}
bin=${PISCES:-target/release/pisces}
data=$(dirname "$cfg")/$(sed -n 's/^file *= *"\(.*\)".*/\1/p' "$cfg" | head -1)
[ -f "$data" ] || { echo "data file $data (from $cfg) not found" >&2; exit 2; }
mkdir -p "$out"
for a in $grid; do [ -f "$out/alpha_$a/observations.csv" ] || echo "$a"; done |
  xargs -r -P2 -I{} "$bin" simulate "$cfg" --out "$out/alpha_{}" --no-plots -q -j 1 \
    --set model.fluid.alpha={}
python3 - "$data" "$out" $grid <<'PY'
import csv, json, math, sys
data = json.load(open(sys.argv[1]))["values"]
rows = []
for a in sys.argv[3:]:
    with open(f"{sys.argv[2]}/alpha_{a}/observations.csv") as f:
        g = [float(r["value"]) for r in csv.DictReader(l for l in f if not l.startswith("#"))]
    rss = sum((d - x) ** 2 for d, x in zip(data, g))
    rows.append((float(a), -len(data) / 2 * math.log(rss), math.sqrt(rss / len(data))))
top = max(r[1] for r in rows)
print("alpha\tprofile_loglik\trms_residual")
for a, l, s in rows:
    print(f"{a:g}\t{l - top:.3f}\t{s:.5f}")
PY
