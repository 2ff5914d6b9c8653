#!/usr/bin/env bash
# The full-scale surrogate runs of docs/surrogate.md and docs/results.md: E1 at 1, 10 and 20 %
# noise and E2 at 1 %, T = 20, N = 2000, on the paper's data. Resumable: rerun to continue
# (a finished run is only re-summarised; its timing.json is rewritten).
#   bash results/surrogate/run.sh            (from the repository root)
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/../.."
cargo build --release --quiet
for e in e1_01 e2_01 e1_10 e1_20; do
  ./target/release/pisces run "examples/surrogate/$e.toml" --out "results/surrogate/$e" --resume
done
