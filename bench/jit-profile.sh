#!/usr/bin/env bash
# Where lavapipe's JIT code spends a frame: runs `vkdvr compare SCENE` (both paths, interleaved),
# samples it with perf while it runs, copies the executable anonymous mappings (llvmpipe's
# compiled shaders) out of /proc/PID/mem before it exits, disassembles them with objdump and
# prints, for each mapping, its share of the samples and its hottest loops (instructions an
# iteration, their share, and how they split between divisions, per-lane extracts and inserts
# of the gathers, stack spills and other vector work). docs/performance.md, technique 6, used it
# to compare the slab loop with the ray loop; technique 5 describes the method.
#
# Usage: bash bench/jit-profile.sh SCENE [OUT_DIR]
#        (RUNS: compare's runs, default 60; SETTLE_S, SAMPLE_S: seconds before and of sampling)
# Needs perf (Debian: linux-perf), objdump, and the right to read another process's memory and
# to sample it (root, or ptrace and perf_event_paranoid allowing it). The mapping of a shader to
# a path is by size and order of compilation; `annotated_*.txt` holds each instruction with its
# samples for reading by hand. The mappings are listed once, after SETTLE_S: a pipeline compiled
# later (a scene whose frames switch pipelines) is missing.
set -euo pipefail
repo=$(cd "$(dirname "$0")/.." && pwd)
scene=${1:?usage: bench/jit-profile.sh SCENE [OUT_DIR]}
out=${2:-$repo/target/jit-profile}
command -v perf >/dev/null || { echo "perf not found (Debian: apt-get install linux-perf)" >&2; exit 1; }
command -v objdump >/dev/null || { echo "objdump not found (binutils)" >&2; exit 1; }
cargo build --release --manifest-path "$repo/Cargo.toml" >&2
mkdir -p "$out"
rm -f "$out"/region_*.bin "$out"/annotated_*.txt
"$repo/target/release/vkdvr" compare "$scene" --runs "${RUNS:-60}" --warmup 1 > "$out/compare.txt" 2>&1 &
pid=$!
# Whatever fails below, the compare does not outlive the script.
trap 'kill "$pid" 2>/dev/null || true' EXIT
# Past the pipelines' compilation (inside the first dispatches): copy the compiled code, then
# sample the warm frames.
sleep "${SETTLE_S:-4}"
kill -0 "$pid" 2>/dev/null || { echo "vkdvr compare ended before it could be sampled: raise RUNS" >&2; exit 1; }
python3 - "$pid" "$out" <<'EOF'
import sys
pid, out = sys.argv[1], sys.argv[2]
regions = []
for line in open(f"/proc/{pid}/maps"):
    fields = line.split()
    if "x" in fields[1] and len(fields) < 6:  # executable and anonymous: JIT code
        lo, hi = (int(x, 16) for x in fields[0].split("-"))
        regions.append((lo, hi))
with open(f"/proc/{pid}/mem", "rb", 0) as mem, open(f"{out}/regions.txt", "w") as listing:
    for lo, hi in regions:
        mem.seek(lo)
        open(f"{out}/region_{lo:x}.bin", "wb").write(mem.read(hi - lo))
        listing.write(f"{lo:x} {hi:x}\n")
EOF
perf record -q -e cpu-clock -p "$pid" -o "$out/perf.data" -- sleep "${SAMPLE_S:-8}"
wait "$pid" || { echo "vkdvr compare failed:" >&2; cat "$out/compare.txt" >&2; exit 1; }
perf script -i "$out/perf.data" -F ip 2>/dev/null > "$out/ips.txt"
cat "$out/compare.txt"
python3 - "$out" <<'EOF'
import bisect, collections, re, subprocess, sys
out = sys.argv[1]
regions = [tuple(int(x, 16) for x in line.split()) for line in open(f"{out}/regions.txt")]
hits = collections.Counter(int(line.split()[0], 16) for line in open(f"{out}/ips.txt") if line.strip())
total = sum(hits.values())

def kind(op, text):
    if "div" in op: return "divisions"
    if op.startswith("call"): return "calls"
    # Moves to and from the stack first: llvmpipe spills whole vectors there around calls.
    if op.startswith(("mov", "vmov")) and re.search(r"\((%rsp|%rbp)", text): return "stack spills/reloads"
    # The per-lane pieces of a gather: lane extracts and inserts, one lane's scalar loads.
    if re.match(r"v?(pextr[bwdq]|pinsr[bwdq]|extractps|insertps|vextract\w*|vinsert\w*|movzb\w*|movzw\w*|movs[lb]\w*|vmovd|vmovq|vmovss|vmovsd)$", op):
        return "per-lane loads, extracts, inserts"
    if op.startswith("v"): return "other vector"
    return "scalar"

for lo, hi in regions:
    # -w: one line an instruction (long AVX encodings otherwise wrap onto lines of bytes alone).
    listing = subprocess.run(["objdump", "-D", "-w", "-b", "binary", "-m", "i386:x86-64", f"--adjust-vma={lo:#x}",
                              f"{out}/region_{lo:x}.bin"], capture_output=True, text=True, check=True).stdout
    code = []
    for line in listing.splitlines():
        m = re.match(r"\s*([0-9a-f]+):\s+(?:[0-9a-f]{2} )+\s*(\S.*)", line)
        if m: code.append((int(m.group(1), 16), m.group(2).strip()))
    addresses = [a for a, _ in code]
    inside = sum(v for ip, v in hits.items() if lo <= ip < hi)
    if not inside: continue
    print(f"\nJIT mapping {lo:#x}: {len(code)} instructions, {inside} samples ({100 * inside / total:.0f} % of all)")
    loops = []
    for address, text in code:
        m = re.match(r"(j\w+)\s+0x([0-9a-f]+)", text)
        if m and int(m.group(2), 16) <= address:  # a backward jump closes a loop
            start = int(m.group(2), 16)
            body = code[bisect.bisect_left(addresses, start):bisect.bisect_right(addresses, address)]
            loops.append((sum(hits.get(a, 0) for a, _ in body), start, address, body))
    for samples, start, end, body in sorted(loops, reverse=True)[:3]:
        print(f"  loop {start:#x}-{end:#x}: {len(body)} instructions, {samples} samples "
              f"({100 * samples / inside:.0f} % of the mapping)")
        split = collections.Counter(); count = collections.Counter()
        for a, t in body:
            k = kind(t.split()[0] if t else "?", t)
            split[k] += hits.get(a, 0); count[k] += 1
        for k, v in split.most_common():
            print(f"    {k:34s} {count[k]:4d} instructions, {100 * v / max(samples, 1):3.0f} % of the loop's samples")
    with open(f"{out}/annotated_{lo:x}.txt", "w") as f:
        f.writelines(f"{hits.get(a, 0):7d}  {a:x}: {t}\n" for a, t in code)
EOF
