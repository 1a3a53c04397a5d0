#!/usr/bin/env bash
# What empty-space skipping and early termination each buy the ray caster: every scene with both
# on (the default), each off, and both off, interleaved in rounds (one `vkdvr bench` process per
# variant per round, GPU timestamps, median of RUNS warm renders). Prints a Markdown table: the
# median over rounds of each variant's time, its samples, and the median and min-max over rounds
# of its time relative to both-on in the same round (> 1: slower than the default).
#
# Usage: bash bench/techniques.sh [SCENE...]   (ROUNDS, RUNS; default: the peer scenes and demo;
#        STEP_SCALE=X multiplies each scene's `step` or `step_world`, or the default step of half a
#        voxel where it has neither: skipping at coarse steps, docs/performance.md "At equal error").
# The variants' settings are appended to the scene, so its [render] section must come last.
set -euo pipefail
rounds=${ROUNDS:-5}
runs=${RUNS:-3}
step_scale=${STEP_SCALE:-1}
source "$(dirname "$0")/common.sh"
variants=(default no-skipping no-early-termination neither)

[ "$step_scale" = 1 ] || echo "Steps ×$step_scale of each scene's."
echo "| scene | variant | GPU ms (median of rounds) | samples | time / default (median, min-max) |"
echo "|---|---|---|---|---|"
for scene in "${scenes[@]}"; do
    name=$(basename "$scene" .toml)
    dir=$(cd "$(dirname "$scene")" && pwd)
    for v in "${variants[@]}"; do
        # Relative paths in a scene are relative to its file: keep the copies beside it in spirit
        # by making them absolute.
        sed -e "s|file = \"\\([^/\"][^\"]*\\)\"|file = \"$dir/\\1\"|" \
            -e '/^early_termination *=/d' -e '/^empty_space_skipping *=/d' "$scene" > "$work/$name-$v.toml"
        # The default's own settings, for the variants that keep them.
        grep -E '^(early_termination|empty_space_skipping) *=' "$scene" > "$work/keep" || true
        [ "$step_scale" = 1 ] || python3 - "$work/$name-$v.toml" "$step_scale" <<'EOF'
import re, sys
path, scale = sys.argv[1], float(sys.argv[2])
text, n = re.subn(r"^(step(?:_world)?) *= *([0-9.eE+-]+)", lambda m: f"{m[1]} = {float(m[2]) * scale!r}",
                  open(path).read(), flags=re.M)
if n == 0:
    text = text.rstrip("\n") + f"\nstep = {0.5 * scale!r}\n"
open(path, "w").write(text)
EOF
        case $v in
            default) cat "$work/keep" >> "$work/$name-$v.toml" ;;
            no-skipping)
                { grep '^early_termination' "$work/keep" || true; printf 'empty_space_skipping = false\n'; } \
                    >> "$work/$name-$v.toml" ;;
            no-early-termination)
                { grep '^empty_space_skipping' "$work/keep" || true; printf 'early_termination = 0.0\n'; } \
                    >> "$work/$name-$v.toml" ;;
            neither) printf 'empty_space_skipping = false\nearly_termination = 0.0\n' >> "$work/$name-$v.toml" ;;
        esac
    done
    for r in $(seq "$rounds"); do
        for v in "${variants[@]}"; do
            "$vkdvr" --json bench "$work/$name-$v.toml" --runs "$runs" --warmup 1 2>/dev/null \
                | python3 -c 'import json,sys; t=sys.stdin.read(); d=json.loads(t[:t.rindex("}")+1]); print(d["gpu_ms_median"], d["samples"])' \
                > "$work/$name-$v.$r"
        done
    done
    python3 - "$work" "$name" "$rounds" "${variants[@]}" <<'EOF'
import statistics, sys
work, name, rounds, variants = sys.argv[1], sys.argv[2], int(sys.argv[3]), sys.argv[4:]
def read(v, r):
    ms, samples = open(f"{work}/{name}-{v}.{r}").read().split()
    return float(ms), int(samples)
for v in variants:
    times = [read(v, r)[0] for r in range(1, rounds + 1)]
    ratios = [read(v, r)[0] / read("default", r)[0] for r in range(1, rounds + 1)]
    samples = read(v, 1)[1]
    print(f"| {name} | {v} | {statistics.median(times):.0f} | {samples / 1e6:.1f} M | "
          f"{statistics.median(ratios):.2f} ({min(ratios):.2f}–{max(ratios):.2f}) |")
EOF
done
