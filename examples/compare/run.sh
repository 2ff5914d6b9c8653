#!/usr/bin/env bash
# Model classes compared by evidence, end to end (docs/plugins.md, "Model classes compared
# by evidence"). From any directory:
#   bash examples/compare/run.sh [OUT]        (default: runs/compare under the repository root)
# The committed results/compare/ was made with `bash examples/compare/run.sh results/compare`.
# Resumable: rerun to continue; a finished run is only re-summarised.
#
# 1. The swimmer: data from the Brinkman swimmer (α = 1, K_C = 8, 2 % noise), then three
#    model classes, each with the surrogate sampler (N = 500, 200 exact correction runs):
#    Stokes fluid, Brinkman with α inferred (the true class), Brinkman with the
#    strain-stiffening flagellum.
# 2. A plug-in against an in-tree model: the C oscillator plug-in and the in-tree cubic on
#    the oscillator's data, and (negative control) on data made from the cubic; the
#    cubic's exact evidence from examples/compare/exact_cubic.py (python3).
# 3. Noise classes: swimmer data made with AR(1) errors (φ = 0.7 per velocity component),
#    fitted with independent errors (noise_iid.toml) and with AR(1) errors (noise_ar1.toml,
#    the true class), each with the surrogate sampler (docs/likelihoods.md).
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/../.."
out=${1:-runs/compare}
mkdir -p "$out" target/plugins
cargo build --release --quiet
cc -O2 -shared -fPIC -I include examples/plugins/oscillator.c -o target/plugins/liboscillator.so -lm
pisces=./target/release/pisces
ex=examples/compare

# The data sets are committed; remaking them must give the same bytes.
"$pisces" synth "$ex/brinkman.toml" --noise 0.02 --seed 11 --out "$out/swimmer.json" --force -q
cmp "$out/swimmer.json" "$ex/data/swimmer.json"
"$pisces" synth "$ex/oscillator_polynomial.toml" --noise 0.02 --seed 4 --out "$out/cubic.json" --force -q
cmp "$out/cubic.json" "$ex/data/cubic.json"
"$pisces" synth "$ex/noise_ar1.toml" --noise 0.02 --noise-param phi_vx=0.7 --noise-param phi_vy=0.7 --seed 12 \
  --out "$out/swimmer_ar1.json" --force -q
cmp "$out/swimmer_ar1.json" "$ex/data/swimmer_ar1.json"

# results/compare/{stokes,brinkman,stiffening} were made before the look-ahead kernel
# (docs/evidence.md, "Funnels") and when `decorrelation` was 0.2 (0.25 since 2026-12-22); to
# continue or re-summarise them there, add `--set sampler.lookahead_acceptance=0 --set
# sampler.decorrelation=0.2` to these three runs (and the decorrelation one to the two below).
# All five were made with the surrogate's fixed correction and its training tolerance of 0.1
# (the defaults until 2026-12-24: docs/surrogate.md); add `--set
# 'sampler.surrogate.correction="fixed"' --set sampler.surrogate.tolerance=0.1` to all five too.
for class in stokes brinkman stiffening; do
  "$pisces" run "$ex/$class.toml" --out "$out/$class" --resume
done
"$pisces" compare "$out/stokes" "$out/brinkman" "$out/stiffening" --json "$out/swimmer_compare.json" \
  | tee "$out/swimmer_compare.txt"

# Noise classes on the AR(1) data.
for class in iid ar1; do
  "$pisces" run "$ex/noise_$class.toml" --out "$out/noise_$class" --resume
done
"$pisces" compare "$out/noise_iid" "$out/noise_ar1" --names iid,ar1 --json "$out/noise_compare.json" \
  | tee "$out/noise_compare.txt"

# Plain TMCMC, with bridge sampling as a second estimate (cheap here), both compared.
for class in plugin polynomial; do
  "$pisces" run "$ex/oscillator_$class.toml" --out "$out/oscillator_$class" --resume -q --bridge
  "$pisces" run "$ex/oscillator_$class.toml" --out "$out/cubic_$class" --resume -q --bridge \
    --set 'data.file="data/cubic.json"'
done
for data in oscillator cubic; do
  for evidence in tmcmc bridge; do
    "$pisces" compare "$out/${data}_plugin" "$out/${data}_polynomial" --names plugin,cubic --evidence $evidence \
      --json "$out/${data}_compare_$evidence.json" | tee "$out/${data}_compare_$evidence.txt"
  done
done
# The cubic class's exact ln Z on both data sets (closed form in the coefficients,
# quadrature in s), against which both estimates can be read.
python3 "$ex/exact_cubic.py" | tee "$out/cubic_exact.txt"
