#!/usr/bin/env bash
# Regenerates every study report under docs/study/<scene>/ (results.csv, results.json,
# summary.md, error_vs_time.png, error_vs_step.png, reference.png):
#
#     docs/make-reports.sh            # all synthetic scenes (~15 min on 2 lavapipe cores)
#     docs/make-reports.sh --quick    # the same scenes, tiny and fast (a smoke test)
#
# Extra arguments go to every `vkdvr study` call. Reference images are cached in
# target/study-cache (keyed by a hash of the scene). The real-data scenes (stent, brainsmall,
# lung1_ct) need the NRRD and transfer-function loaders; they are skipped, with the reason,
# while `vkdvr study` cannot load them. Timings on lavapipe are noisy (±10–25 %, more while
# other jobs use the cores): the load average before and after each scene goes to
# docs/study/make-reports.log.
set -euo pipefail
cd "$(dirname "$0")/.."

cargo build --release
bin=target/release/vkdvr
out=docs/study
cache=target/study-cache
log=$out/make-reports.log
mkdir -p "$out"
extra=("$@")

{
    echo "# docs/make-reports.sh $* — $(date -u +%Y-%m-%dT%H:%M:%SZ)"
    echo "# $(git describe --always --dirty 2>/dev/null || echo '?'), $(nproc) cores"
} >"$log"

study() {
    local scene=$1 name=$2
    shift 2
    echo "== $name ($scene)"
    echo "$name: load before $(cut -d' ' -f1-3 /proc/loadavg)" >>"$log"
    "$bin" study "scenes/study/$scene.toml" -o "$out/$name" --cache "$cache" "$@" "${extra[@]}"
    echo "$name: load after  $(cut -d' ' -f1-3 /proc/loadavg)" >>"$log"
}

study marschner-lobb marschner-lobb
study marschner-lobb marschner-lobb-u8 --quantize-u8
study ml-step ml-step
study thin thin
for w in 0.05 0.02 0.01 0.005 0.002; do
    study "stiff-w$w" "stiff-w$w"
done

# Real data: long rays (up to ~330 voxels), so the main polylines stop at 1/16 voxel.
for s in stent brainsmall lung1_ct; do
    if ! "$bin" render "scenes/study/$s.toml" -o /dev/null --width 1 --height 1 >/dev/null 2>"$out/.load-error"; then
        echo "== $s skipped: $(tail -n 1 "$out/.load-error")" | tee -a "$log"
        continue
    fi
    study "$s" "$s" --min-step 0.0625
done
rm -f "$out/.load-error"
echo "done: $out"
