#!/usr/bin/env bash
# Simulation-based calibration of the surrogate sampler on the reduced swimmer E1
# (examples/surrogate/e1_reduced.toml: T = 2, α and s = σ/β from their priors), 200
# replicates; docs/results.md (d). The correction runs the model at 64 final samples (not
# 500) so that a replicate costs ~75 exact runs; the truth is ranked among L = 63 draws.
# Resumable: rerun to continue (finished replicates are kept, an interrupted one continues).
#   bash results/sbc/run.sh            (from the repository root)
#   PISCES=path/to/pisces bash results/sbc/run.sh
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/../.."
if [ -z "${PISCES:-}" ]; then
  cargo build --release --quiet
  PISCES=target/release/pisces
fi
"$PISCES" sbc examples/surrogate/e1_reduced.toml --replicates 200 --draws 63 \
  --set sampler.surrogate.correction_samples=64 --out results/sbc/e1_reduced --resume "$@"
