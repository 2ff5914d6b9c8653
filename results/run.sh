#!/usr/bin/env bash
# The full-scale runs of docs/results.md (the paper's twelve configurations at T = 20,
# Δt = 1e-4, N = 2000 on the committed data), in the order they were made. Resumable: run it
# again to continue; finished runs are only re-summarised. A run stopped in the middle of a
# step keeps that step's finished exact runs in its checkpoint.runs (commit it with the
# checkpoint): resumed, the step makes only the rest.
#   bash results/run.sh                 (from the repository root)
#   PISCES=path/to/pisces bash results/run.sh
#
#   results/adaptive/<exp>      surrogate sampler, the default adaptive kernel
#   results/paper_kernel/<exp>  surrogate sampler, the paper's kernel (kernel = "paper")
#   results/plain/e1_01         cross-check: plain TMCMC (no surrogate), paper kernel, N = 500
#   results/lookahead_check/<exp>  E1 and E2 again with the look-ahead kernel (the adaptive
#                                  E1/E2 runs were made before it)
#   results/sized/<exp>         the twelve with the sized exact correction (the default since
#                               2026-12-24) and every other setting at that morning's defaults
#   results/sized_t05/<exp>     the twelve with today's defaults (the sized correction's
#                               coefficient β, training tolerance 0.5)
#   results/table.md            all of them in one table
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
R=examples/paper/run_all.sh
# Made before the adaptive kernel's independent proposals lost their 1.21 widening and
# before its look-ahead proposals (docs/evidence.md, "Funnels"); resuming or
# re-summarising them needs the old values.
OLD=(--set sampler.independent_inflation=1.21 --set sampler.lookahead_acceptance=0)
# Finished (their checkpoints are format 1, which the current binary no longer reads, so
# they are not re-summarised; their results are committed):
#   bash $R --surrogate --out results/adaptive --only e1_01,e1_10,e1_20,e2_01,e2_10,e2_20 "${OLD[@]}"
#   bash $R --surrogate --kernel paper --out results/paper_kernel --only e1_01 "${OLD[@]}"
# From here on the look-ahead kernel. Every run below was started with `decorrelation = 0.2`,
# the default until 2026-12-22 (0.25 since: docs/evidence.md); it is pinned so that they
# resume and re-summarise with their fingerprint, and so that all of them share one setting.
# With the surrogate the sweeps run on the emulator: the setting costs no exact runs.
D=(--set sampler.decorrelation=0.2)
# And every surrogate run below (up to results/sized) corrected exactly 500 final samples, the
# only mode until 2026-12-24 (`correction = "sized"` has been the default since: docs/surrogate.md).
F=(--set 'sampler.surrogate.correction="fixed"')
# And every surrogate run below (up to results/sized) trained to `tolerance = 0.1`, the
# default until 2026-12-24 afternoon (0.5 since, with the sized correction's coefficient β:
# docs/surrogate.md), which examples/surrogate/ stated until then.
T=(--set sampler.surrogate.tolerance=0.1)
# First E2 1 % again, to measure
# what the look-ahead proposals change at full scale (reduced E2: ln Z +1.5), and E1 1 %.
bash $R --surrogate --out results/lookahead_check --only e2_01,e1_01 "${D[@]}" "${F[@]}" "${T[@]}"
bash $R --surrogate --out results/adaptive --only e3_01,e4_01,e5_01 "${D[@]}" "${F[@]}" "${T[@]}"
bash $R --surrogate --kernel paper --out results/paper_kernel --only e1_10,e1_20 "${D[@]}" "${F[@]}" "${T[@]}"
# The default kernel's last three of the twelve (moved ahead of the cross-check on 2026-12-22).
bash $R --surrogate --out results/adaptive --only e3_10,e4_10,e5_10 "${D[@]}" "${F[@]}" "${T[@]}"
# The cross-check without the surrogate: E1 1 % with plain TMCMC (every likelihood an exact run),
# the paper's kernel at N = 500 (4 500 runs; the default kernel would need about 55 000 here).
bash $R --out results/plain --only e1_01 --samples 500 --kernel paper "${D[@]}"
bash $R --surrogate --kernel paper --out results/paper_kernel --only e2_01,e2_10,e2_20 "${D[@]}" "${F[@]}" "${T[@]}"
# E1/E2 at 10 and 20 % again with the current default (the adaptive/ runs predate the look-ahead).
bash $R --surrogate --out results/lookahead_check --only e1_10,e1_20,e2_10,e2_20 "${D[@]}" "${F[@]}" "${T[@]}"
bash $R --surrogate --kernel paper --out results/paper_kernel --only e3_01,e3_10,e4_01,e4_10,e5_01,e5_10 "${D[@]}" "${F[@]}" "${T[@]}"
# The twelve again with the sized exact correction, the default since 2026-12-24 (issue 26), and
# every other setting at that day's defaults (decorrelation 0.25, tolerance 0.1).
bash $R --surrogate --out results/sized "${T[@]}"
# The twelve with today's defaults: the sized correction with its coefficient β and the
# training tolerance 0.5 (2026-12-24 afternoon, issue 26).
bash $R --surrogate --out results/sized_t05
# Both tables in one.
"${PISCES:-target/release/pisces}" plot --table --markdown --reference examples/paper/paper_results.toml \
  results/adaptive/e* results/paper_kernel/e* results/plain/e* results/lookahead_check/e* results/sized/e[0-9]_[0-9][0-9] \
  results/sized_t05/e[0-9]_[0-9][0-9] > results/table.md
