#!/usr/bin/env bash
# How each rendering path scales from one of lavapipe's worker threads to several: every scene
# rendered by `vkdvr compare` (both paths, interleaved pairs) with LP_NUM_THREADS=1 and with
# LP_NUM_THREADS=N, the two alternating in rounds. A profile counts what threads run, not the time
# one waits for another; a speed-up well below N says a dispatch's work is split unevenly between
# them (docs/performance.md, technique 7: lavapipe gives each thread one contiguous range of a
# dispatch's workgroups). Prints a Markdown table: per path, the median over rounds of the GPU
# time at 1 and at N threads and the median and min-max over rounds of their ratio.
#
# Usage: bash bench/threads.sh [SCENE...]   (ROUNDS, default 3; RUNS, compare's runs, default 3;
# THREADS, default the number of CPUs; default scenes: the peer scenes and the demo). Lavapipe only:
# other drivers ignore LP_NUM_THREADS, and their ratio reads 1.
set -euo pipefail
rounds=${ROUNDS:-3}
runs=${RUNS:-3}
threads=${THREADS:-$(nproc)}
source "$(dirname "$0")/common.sh"

echo "| scene | path | GPU ms, 1 thread | GPU ms, $threads threads | speed-up (median, min-max) |"
echo "|---|---|---|---|---|"
for scene in "${scenes[@]}"; do
    name=$(basename "$scene" .toml)
    for r in $(seq "$rounds"); do
        for n in 1 "$threads"; do
            LP_NUM_THREADS=$n "$vkdvr" --json compare "$scene" --runs "$runs" --warmup 1 2>/dev/null \
                | python3 -c 'import json,sys; d=json.load(sys.stdin); print(d["raycast"]["gpu_ms_median"], d["slice"]["gpu_ms_median"])' \
                > "$work/$name-$n.$r"
        done
    done
    python3 - "$work" "$name" "$rounds" "$threads" <<'EOF'
import statistics, sys
work, name, rounds, threads = sys.argv[1], sys.argv[2], int(sys.argv[3]), sys.argv[4]
def read(n, r):
    return [float(x) for x in open(f"{work}/{name}-{n}.{r}").read().split()]
for column, path in enumerate(["ray caster", "slices"]):
    one = [read(1, r)[column] for r in range(1, rounds + 1)]
    many = [read(threads, r)[column] for r in range(1, rounds + 1)]
    speedups = [a / b for a, b in zip(one, many)]
    print(f"| {name} | {path} | {statistics.median(one):.1f} | {statistics.median(many):.1f} | "
          f"{statistics.median(speedups):.2f} ({min(speedups):.2f}–{max(speedups):.2f}) |")
EOF
done
