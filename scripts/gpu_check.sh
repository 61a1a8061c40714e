#!/usr/bin/env bash
# The GPU check, ready to run on a machine with a GPU: both engines on the shared/bench
# instances (against their reference beliefs), the built-in scene, Shelf and a long synthetic
# clip (seconds per stage, frames/s), and `verify` (GPU against the CPU reference) on the
# scenes, written as one JSON object. The GPU engine is asked for by name (`--backend gpu`),
# so a machine without an adapter fails here instead of timing the CPU twice.
#
#   scripts/gpu_check.sh [--small] [--data ../shared] [--out gpu_check.json]
#
# --small runs a few frames of each at 16 hypotheses (CI runs it so on lavapipe, so that the
# script cannot rot; about a minute there on 2 cores).
# Exit status 1 when any verify fails (its JSON says which bound), 2 on bad arguments.
set -euo pipefail
cd "$(dirname "$0")/.."

small=0 data=../shared out=gpu_check.json
while [ $# -gt 0 ]; do
    case "$1" in
        --small) small=1 ;;
        --data) data=$2; shift ;;
        --out) out=$2; shift ;;
        *) echo "usage: scripts/gpu_check.sh [--small] [--data DIR] [--out FILE]" >&2; exit 2 ;;
    esac
    shift
done
if [ ! -d "$data/bench" ] || [ ! -d "$data/datasets/shelf" ]; then
    echo "scripts/gpu_check.sh: $data has no bench/ or datasets/shelf (pass --data)" >&2
    exit 2
fi

cargo build --release --quiet
bin=target/release/posefuse
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT

if [ $small = 1 ]; then
    instances=(T10) frames=6 shelf=(--frames-range 300..305) clip=6 repeat=1 method=(--hypotheses 16)
else
    instances=(T30 T300) frames=60 shelf=() clip=1500 repeat=3 method=()
fi
declare -A reference=([T10]=pgmax_T10 [T30]=pgmax_T30 [T100]=f64_T100 [T300]=f64_T300)

entries=() failed=0
add() { entries+=("\"$1\": $2"); echo "scripts/gpu_check.sh: $1 done at $(date +%T)" >&2; }
# `verify` exits 1 when the GPU misses a bound; its JSON is kept either way.
check() {
    local name=$1; shift
    local v
    if v=$("$bin" -q verify --json "$@"); then :; else failed=1; fi
    add "$name" "$v"
}

for t in "${instances[@]}"; do
    for b in cpu gpu; do
        add "instance_${t}_$b" "$("$bin" -q bench --json --backend $b --repeat $repeat --instance "$data/bench/instance_$t.npz" --reference "$data/bench/reference_beliefs_${reference[$t]}.npz")"
    done
done
scene() {
    local name=$1 r=$2; shift 2
    for b in cpu gpu; do
        add "${name}_$b" "$("$bin" -q bench --json --backend $b --repeat "$r" "${method[@]}" "$@")"
    done
    check "${name}_verify" "${method[@]}" "$@"
}
scene builtin $repeat --frames $frames
scene shelf $repeat --scene "$data/datasets/shelf" "${shelf[@]}"
"$bin" -q synth --frames $clip --out "$tmp/clip" >&2
scene "clip_${clip}_frames" 1 --scene "$tmp/clip"

nvidia=null
if command -v nvidia-smi >/dev/null 2>&1; then
    nvidia="\"$(nvidia-smi --query-gpu=name,driver_version,memory.total --format=csv,noheader | head -1 | tr -d '"\\')\""
fi
{
    printf '{"date": "%s", "small": %s, "nvidia_smi": %s, "commit": "%s"' "$(date -u +%Y-%m-%dT%H:%M:%SZ)" "$([ $small = 1 ] && echo true || echo false)" "$nvidia" "$(git rev-parse --short HEAD 2>/dev/null || echo unknown)"
    for e in "${entries[@]}"; do printf ', %s' "$e"; done
    printf ', "verify_passed": %s}\n' "$([ $failed = 0 ] && echo true || echo false)"
} > "$out"
echo "scripts/gpu_check.sh: wrote $out" >&2
exit $failed
