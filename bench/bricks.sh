#!/usr/bin/env bash
# What bricking costs: each scene in one image against bricks of each size (`vkdvr bench
# --bricks`: both paths, one process, configurations interleaved in rounds, GPU timestamps).
# Prints one Markdown table: GPU and wall medians, the per-round ratio bricked / one image (median
# and min-max), slots and constant bricks, resident bytes, and the host time to brick and upload.
#
# BUDGET (bytes, or with K/M/G) gives the bricked configurations a memory budget: below their
# atlas they stream (both paths; view-aligned slices' rows say "refused").
#
# Usage: bash bench/bricks.sh [SCENE...]   (RUNS, WARMUP, SIZES, BUDGET; default: the peer scenes)
set -euo pipefail
repo=$(cd "$(dirname "$0")/.." && pwd)
runs=${RUNS:-5}
warmup=${WARMUP:-1}
sizes=${SIZES:-16,32,64}
budget=()
[ -z "${BUDGET:-}" ] || budget=(--memory-budget "$BUDGET")
scenes=("$@")
[ ${#scenes[@]} -gt 0 ] || scenes=("$repo"/scenes/bench/peer-*.toml)
cargo build --release --manifest-path "$repo/Cargo.toml" >&2
vkdvr="$repo/target/release/vkdvr"
first=1
for scene in "${scenes[@]}"; do
    # One header for the whole table.
    if [ $first = 1 ]; then
        "$vkdvr" bench "$scene" --runs "$runs" --warmup "$warmup" --bricks "$sizes" "${budget[@]}"
        first=0
    else
        "$vkdvr" bench "$scene" --runs "$runs" --warmup "$warmup" --bricks "$sizes" "${budget[@]}" | tail -n +3
    fi
done
