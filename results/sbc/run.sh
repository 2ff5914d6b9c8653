#!/usr/bin/env bash
# Simulation-based calibration of the surrogate sampler on the reduced swimmer E1
# (examples/surrogate/e1_reduced.toml: T = 2, α and s = σ/β from their priors), 200
# replicates; docs/results.md (d). The truth is ranked among L = 47 draws: a sized correction
# (the default since 2026-12-24) can end with as few as `correction_min` = 48 distinct samples.
# Resumable: rerun to continue (finished replicates are kept, an interrupted one continues).
#   bash results/sbc/run.sh            (from the repository root)
#   PISCES=path/to/pisces bash results/sbc/run.sh
#
# results/sbc/e1_reduced (finished, committed) is the same calibration with the fixed
# correction at 64 final samples, L = 63, made before the sized correction and before the
# `decorrelation` default went from 0.2 to 0.25; it was made with
#   pisces sbc examples/surrogate/e1_reduced.toml --replicates 200 --draws 63 \
#     --set sampler.surrogate.correction_samples=64 --out results/sbc/e1_reduced --resume
# and today needs --set 'sampler.surrogate.correction="fixed"' as well (its files are checked
# by tests/committed_sbc.rs).
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/../.."
if [ -z "${PISCES:-}" ]; then
  cargo build --release --quiet
  PISCES=target/release/pisces
fi
# results/sbc/e1_reduced_sized (finished, committed): the sized correction before its
# coefficient β, at the training tolerance of 0.1 that examples/surrogate/ stated then.
"$PISCES" sbc examples/surrogate/e1_reduced.toml --replicates 200 --draws 47 \
  --set sampler.surrogate.tolerance=0.1 --out results/sbc/e1_reduced_sized --resume "$@"
# Today's defaults (2026-12-24 afternoon): the coefficient β, tolerance 0.5.
"$PISCES" sbc examples/surrogate/e1_reduced.toml --replicates 200 --draws 47 \
  --out results/sbc/e1_reduced_t05 --resume "$@"
