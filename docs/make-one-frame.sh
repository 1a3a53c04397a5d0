#!/usr/bin/env bash
# Regenerates docs/one-frame.md: traces one frame of the demo scene on each path, then renders it
# again once per barrier with that barrier left out (VKDVR_DROP_BARRIER), with the validation
# layer and synchronization validation on, and records what the layer said.
set -euo pipefail
cd "$(dirname "$0")/.."
size=${SIZE:-64}
cargo build --release --quiet
bin=target/release/vkdvr
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
export VKDVR_VALIDATION=required VKDVR_SYNC_VALIDATION=1
run() {
    "$bin" --transfer staged render scenes/demo.toml --width "$size" --height "$size" --path both \
        -o "$work/frame.png" "$@"
}
run --trace-json "$work/trace.json" >/dev/null 2>"$work/clean.log"
grep -q "validation: 0 error(s), 0 warning(s)" "$work/clean.log" || { cat "$work/clean.log"; exit 1; }
python3 - "$work" "$bin" "$size" <<'EOF'
import collections, json, os, re, subprocess, sys
work, binary, size = sys.argv[1], sys.argv[2], sys.argv[3]
traces = json.load(open(f"{work}/trace.json"))
purposes = []
for t in traces:
    for c in t["commands"]:
        if c["command"] == "PipelineBarrier2" and c["purpose"] not in purposes:
            purposes.append(c["purpose"])
dropped = {}
for p in purposes:
    env = dict(os.environ, VKDVR_DROP_BARRIER=p)
    r = subprocess.run([binary, "--transfer", "staged", "render", "scenes/demo.toml", "--width", size, "--height", size,
                        "--path", "both", "-o", f"{work}/dropped.png"], env=env, capture_output=True, text=True)
    ids = collections.Counter(re.findall(r"\[ ?((?:VUID|SYNC|UNASSIGNED)[^\] ]*)", r.stderr))
    dropped[p] = {"exit": r.returncode, "messages": dict(ids)}
    print(f"{p}: {dict(ids) or 'no messages'}", file=sys.stderr)
device = subprocess.run([binary, "--json", "devices"], capture_output=True, text=True).stdout
chosen = next((d for d in json.loads(device) if d.get("chosen")), {})
json.dump({"meta": {"size": size, "device": f"{chosen.get('name', '?')} ({chosen.get('driver', '?')})"},
           "dropped": dropped}, open(f"{work}/experiments.json", "w"), indent=1)
EOF
python3 docs/one_frame.py "$work/trace.json" "$work/experiments.json" > docs/one-frame.md
echo "wrote docs/one-frame.md"
