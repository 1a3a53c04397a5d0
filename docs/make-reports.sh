#!/usr/bin/env bash
# Regenerates every study report under docs/study/<scene>/ (results.csv, results.json,
# summary.md, error_vs_time.png, error_vs_step.png, reference.png), both rendering paths:
#
#     docs/make-reports.sh            # synthetic and real-data scenes (~20 min on 2 busy lavapipe cores)
#     docs/make-reports.sh --quick    # the same scenes, tiny and fast (a smoke test)
#
# Extra arguments go to every `vkdvr study` call. Reference images are cached in
# target/study-cache (keyed by a hash of the scene). A scene that cannot be loaded is skipped,
# with the reason. Timings on lavapipe are noisy (±10–25 %, more while other jobs use the
# cores): the load average before and after each scene, and its wall time, go to
# docs/study/make-reports.log.
#
# To stay near 20 minutes: the middle members of the stiffness family (w = 0.02, 0.01, 0.005)
# run only the main step polylines of both paths (--steps-only), which is all the conclusions
# about stiffness use; 1024² pre-integration tables (~6 s each to build) only where the transfer
# function is stiff or a step (ml-step, w = 0.05, w = 0.002).
set -euo pipefail
cd "$(dirname "$0")/.."

cargo build --release
bin=target/release/vkdvr
out=docs/study
cache=target/study-cache
log=$out/make-reports.log
mkdir -p "$out"
extra=("$@")

# Before the log is truncated (it is tracked: truncating it first would mark the tree dirty).
rev=$(git describe --always --dirty 2>/dev/null || echo '?')
{
    echo "# docs/make-reports.sh $* — $(date -u +%Y-%m-%dT%H:%M:%SZ)"
    echo "# $rev, $(nproc) cores"
} >"$log"

start=$(date +%s)
study() {
    local scene=$1 name=$2
    shift 2
    if ! "$bin" render "scenes/study/$scene.toml" -o "$out/.probe.png" --width 1 --height 1 >/dev/null 2>"$out/.load-error"; then
        echo "== $name skipped: $(tail -n 1 "$out/.load-error")" | tee -a "$log"
        return
    fi
    echo "== $name ($scene)"
    local t0
    t0=$(date +%s)
    echo "$name: load before $(cut -d' ' -f1-3 /proc/loadavg)" >>"$log"
    "$bin" study "scenes/study/$scene.toml" -o "$out/$name" --cache "$cache" "$@" "${extra[@]}"
    echo "$name: load after  $(cut -d' ' -f1-3 /proc/loadavg), $(($(date +%s) - t0)) s" >>"$log"
}

study marschner-lobb marschner-lobb
study marschner-lobb marschner-lobb-u8 --quantize-u8
study ml-step ml-step --preintegration 256,1024
study thin thin
study stiff-w0.05 stiff-w0.05 --preintegration 256,1024
for w in 0.02 0.01 0.005; do
    study "stiff-w$w" "stiff-w$w" --steps-only
done
study stiff-w0.002 stiff-w0.002 --preintegration 256,1024

# Real data: long rays (up to ~330 voxels; lung1_ct's 0.57 mm in-plane spacing makes ~800
# steps of one voxel), so the main polylines stop at 1/16 voxel (lung1_ct: 1/8). lung1_ct's
# object-aligned slabs run along z, whose voxels are 8.8 in-plane voxels deep: 1 … 64 per voxel.
study stent stent --min-step 0.0625
study brainsmall brainsmall --min-step 0.0625
study lung1_ct lung1_ct --min-step 0.125 --max-slices-per-voxel 64
rm -f "$out/.load-error" "$out/.probe.png"
echo "total: $(($(date +%s) - start)) s" >>"$log"
echo "done: $out"
