#!/usr/bin/env bash
# Run the paper's parameter-estimation experiments (E1–E5, every noise level) one after
# the other, resumably, draw their pictures and print the paper-style table beside the
# paper's values.
#
#   examples/paper/run_all.sh [--reduced] [--surrogate] [--kernel adaptive|paper]
#                             [--out DIR] [--only e1_01,e3_01,...]
#                             [--samples N] [--T T] [--threads N] [--set KEY=VALUE]...
#
#   (default)   full scale: the configurations as shipped (2000 samples per stage, T = 20,
#               Δt = 1e-4) on the committed data in examples/paper/data/; runs go to
#               runs/paper/<experiment>.
#   --reduced   a quick look at every experiment: T = 4 (10 observation times, 20 outputs),
#               300 samples per stage, data made afresh at T = 4 with the same seeds into
#               DIR/data/; runs go to runs/paper-reduced/<experiment>.
#   --samples N override the samples per stage (on the committed data).
#   --T T       override the final time; the data are made afresh at that T (same seeds)
#               into DIR/data-T<T>/.
#   --surrogate the configurations of examples/surrogate/ instead: the same problems and
#               data with the surrogate sampler ([sampler.surrogate], docs/surrogate.md) and
#               the default adaptive kernel (about 500 exact model runs per experiment
#               instead of 20 000–30 000). The committed full-scale results were made with
#                 run_all.sh --surrogate --out results/adaptive
#                 run_all.sh --surrogate --kernel paper --out results/paper_kernel
#   --kernel K  the TMCMC mutation kernel: `paper` (Ching & Chen's chains, b = 0.2, as the
#               paper ran them; what examples/paper/ uses) or `adaptive` (the default
#               kernel, docs/evidence.md; what examples/surrogate/ uses). Default: as the
#               configuration says.
#   --only LIST comma-separated experiments (default: all twelve).
#   --threads N worker threads of each run (RAYON_NUM_THREADS).
#   --set K=V   further overrides passed to every `pisces run`.
#
# Resumable: every experiment is run with `pisces run --resume`, which continues an
# interrupted run from its checkpoint (same result as an uninterrupted run), rewrites a
# finished one's files unchanged, and refuses, with exit code 2, a run directory made
# with other options or data. Kill the script at any time and start it again with the same
# options. The table of every finished experiment in DIR (those of earlier invocations
# with other --only lists too) is written to DIR/table.txt and DIR/table.md and printed;
# it can be printed again at any time with
#
#   pisces plot --table --reference examples/paper/paper_results.toml DIR/e*_*
#
# Environment: PISCES (the binary; default: built with cargo in release mode).
set -euo pipefail
HERE=$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)
ROOT=$(cd "$HERE/../.." && pwd)

ALL="e1_01 e1_10 e1_20 e2_01 e2_10 e2_20 e3_01 e3_10 e4_01 e4_10 e5_01 e5_10"
REDUCED=0
SURROGATE=0
KERNEL=""
OUT=""
ONLY=""
SAMPLES=""
TFINAL=""
THREADS=""
SETS=()
while [ $# -gt 0 ]; do
    case "$1" in
        --reduced) REDUCED=1; shift ;;
        --surrogate) SURROGATE=1; shift ;;
        --kernel)
            case "$2" in adaptive|paper) KERNEL=$2 ;; *) echo "run_all.sh: --kernel takes adaptive or paper, not '$2'" >&2; exit 2 ;; esac
            shift 2 ;;
        --out) OUT=$2; shift 2 ;;
        --only) ONLY=$2; shift 2 ;;
        --samples) SAMPLES=$2; shift 2 ;;
        --T) TFINAL=$2; shift 2 ;;
        --threads) THREADS=$2; shift 2 ;;
        --set) SETS+=(--set "$2"); shift 2 ;;
        -h|--help) sed -n '2,43p' "$0"; exit 0 ;;
        *) echo "run_all.sh: unknown option $1 (see --help)" >&2; exit 2 ;;
    esac
done
if [ "$REDUCED" = 1 ]; then
    SAMPLES=${SAMPLES:-300}
    TFINAL=${TFINAL:-4}
fi
if [ -z "$OUT" ]; then
    if [ "$REDUCED" = 1 ] || [ -n "$SAMPLES$TFINAL" ]; then OUT="$ROOT/runs/paper-reduced"; else OUT="$ROOT/runs/paper"; fi
fi
mkdir -p "$OUT"
OUT=$(cd "$OUT" && pwd)
LIST=${ONLY//,/ }
LIST=${LIST:-$ALL}
[ -n "$THREADS" ] && export RAYON_NUM_THREADS=$THREADS

if [ -z "${PISCES:-}" ]; then
    (cd "$ROOT" && cargo build --release --quiet)
    PISCES="${CARGO_TARGET_DIR:-$ROOT/target}/release/pisces"
fi
export PISCES

CONF_DIR="$HERE"
[ "$SURROGATE" = 1 ] && CONF_DIR="$(cd "$HERE/../surrogate" && pwd)"

RUN_SETS=()
[ -n "$KERNEL" ] && RUN_SETS+=(--set "sampler.kernel=\"$KERNEL\"")
[ -n "$SAMPLES" ] && RUN_SETS+=(--set "sampler.samples=$SAMPLES")
SYNTH_SETS=()
if [ -n "$TFINAL" ]; then
    RUN_SETS+=(--set "model.T=$TFINAL")
    SYNTH_SETS+=(--set "model.T=$TFINAL")
fi
RUN_SETS+=(${SETS[@]+"${SETS[@]}"})

# Data: at a changed T the observations differ, so make them afresh (same seeds).
if [ -n "$TFINAL" ]; then
    "$HERE/make_data.sh" --out-dir "$OUT/data-T$TFINAL" -- "${SYNTH_SETS[@]}"
else
    "$HERE/make_data.sh"
fi

data_file() { sed -n 's/^file *= *"\(.*\)".*/\1/p' "$1" | head -n 1; }
log() { echo "$(date -u +%Y-%m-%dT%H:%M:%SZ) $*" | tee -a "$OUT/log.txt"; }

log "start: out=$OUT configs=${CONF_DIR#$ROOT/} kernel=${KERNEL:-config} samples=${SAMPLES:-config} T=${TFINAL:-config} experiments: $LIST"
for name in $LIST; do
    conf="$CONF_DIR/$name.toml"
    [ -f "$conf" ] || { echo "run_all.sh: no configuration $conf" >&2; exit 2; }
    dir="$OUT/$name"
    extra=()
    if [ -n "$TFINAL" ]; then
        extra+=(--set "data.file=\"$OUT/data-T$TFINAL/$(basename "$(data_file "$conf")")\"")
    fi
    log "$name: pisces run ${conf#$ROOT/} --out $dir --resume ${RUN_SETS[*]:-} ${extra[*]:-}"
    start=$(date +%s)
    "$PISCES" run "$conf" --out "$dir" --resume ${RUN_SETS[@]+"${RUN_SETS[@]}"} ${extra[@]+"${extra[@]}"}
    log "$name: finished in $(( $(date +%s) - start )) s (this invocation)"
    "$PISCES" plot "$dir" > /dev/null
done

# The table: every finished experiment in DIR, not only this invocation's.
dirs=()
for name in $ALL; do [ -f "$OUT/$name/summary.json" ] && dirs+=("$OUT/$name"); done
"$PISCES" plot --table --reference "$HERE/paper_results.toml" "${dirs[@]}" | tee "$OUT/table.txt"
"$PISCES" plot --table --markdown --reference "$HERE/paper_results.toml" "${dirs[@]}" > "$OUT/table.md"
log "table: $OUT/table.txt, $OUT/table.md; pictures: $OUT/<experiment>/plots/"
