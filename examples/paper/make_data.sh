#!/usr/bin/env bash
# Make the synthetic data sets of the paper's experiments with `pisces synth`.
#
#   examples/paper/make_data.sh [--out-dir DIR] [--force] [-- EXTRA SYNTH OPTIONS...]
#
# Without --out-dir the files go where the configurations' [data] file says
# (examples/paper/data/, committed); with it, into DIR under the same names (the runner's
# reduced scale does this with `-- --set model.T=4`). Existing files are kept unless
# --force. E1/E2 share one data set per noise level (one swimmer, same observations), and
# so do E3/E4 (two swimmers at d = 2); each is made from the configuration that infers
# both α and K_C, so that it records both nominal values. The seed is 100/200/300 (the
# swimmer set-up) plus the noise level in %.
#
# Environment: PISCES (the binary; default: built with cargo in release mode).
set -euo pipefail
HERE=$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)
ROOT=$(cd "$HERE/../.." && pwd)

OUT_DIR=""
FORCE=0
EXTRA=()
while [ $# -gt 0 ]; do
    case "$1" in
        --out-dir) OUT_DIR=$2; shift 2 ;;
        --force) FORCE=1; shift ;;
        --) shift; EXTRA=("$@"); break ;;
        -h|--help) sed -n '2,16p' "$0"; exit 0 ;;
        *) echo "make_data.sh: unknown option $1" >&2; exit 2 ;;
    esac
done

if [ -z "${PISCES:-}" ]; then
    (cd "$ROOT" && cargo build --release --quiet)
    PISCES="${CARGO_TARGET_DIR:-$ROOT/target}/release/pisces"
fi

# config           noise  seed
SETS="e2_01 0.01 101
e2_10 0.1 110
e2_20 0.2 120
e4_01 0.01 201
e4_10 0.1 210
e5_01 0.01 301
e5_10 0.1 310"

# The [data] file named in a configuration.
data_file() { sed -n 's/^file *= *"\(.*\)".*/\1/p' "$1" | head -n 1; }

while read -r cfg noise seed; do
    conf="$HERE/$cfg.toml"
    rel=$(data_file "$conf")
    if [ -n "$OUT_DIR" ]; then
        mkdir -p "$OUT_DIR"
        out="$OUT_DIR/$(basename "$rel")"
    else
        out="$HERE/$rel"
    fi
    if [ -f "$out" ] && [ "$FORCE" = 0 ]; then
        echo "keep  $out"
        continue
    fi
    echo "synth $out  (pisces synth examples/paper/$cfg.toml --noise $noise --seed $seed ${EXTRA[*]:-})"
    # Here the file is new or --force was given (an existing file is kept above).
    "$PISCES" synth "$conf" --noise "$noise" --seed "$seed" --out "$out" --force \
        --description "pisces synth examples/paper/$cfg.toml --noise $noise --seed $seed${EXTRA[*]:+ ${EXTRA[*]}}" \
        "${EXTRA[@]}"
done <<< "$SETS"
