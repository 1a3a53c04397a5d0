#!/usr/bin/env python3
"""Writes docs/one-frame.md from a real frame trace (`vkdvr render --trace-json`) and the
barrier-dropping experiments of docs/make-one-frame.sh.

Usage: one_frame.py TRACE.json EXPERIMENTS.json > docs/one-frame.md

Every barrier purpose the renderer records must have an annotation here (tests/trace.rs checks
that), and the script refuses a trace with a purpose it does not know, so the document cannot
fall behind the code.
"""

import json
import sys

# purpose -> (why the masks are what they are, what the barrier protects)
ANNOTATIONS = {
    "frame: discard the previous frame's images": (
        "UNDEFINED → GENERAL (or TRANSFER_DST_OPTIMAL for the background's copy) with src NONE: the "
        "previous frame's contents are not needed (every pixel is written or given the background "
        "again, and each slab dispatch starts a pixel's accumulator state without reading it), so "
        "nothing is waited for and nothing is made available; dst is the first access of this "
        "frame: the copy of the background rows around the dispatched rectangle (COPY / "
        "TRANSFER_WRITE) when part of the image is not dispatched, the clear (CLEAR / "
        "TRANSFER_WRITE) when none of it is, else the compute shader's storage writes.",
        "the layout: storage images are written in GENERAL, copies best in TRANSFER_DST_OPTIMAL, "
        "and a fresh image starts UNDEFINED (and is left in TRANSFER_SRC_OPTIMAL by a staged "
        "readback).",
    ),
    "clear: cleared result and counters to compute writes": (
        "The background's copy (COPY stage, TRANSFER_DST_OPTIMAL → GENERAL here) and the counters' "
        "fill (CLEAR stage; also COPY for older layers, see `Access::FILL_WRITE`) are "
        "transfer-class commands that write; the dispatches then write the result in GENERAL and "
        "read-modify-write the sample counters in the compute stage.",
        "write-after-write on the result image and read-after-write on the counters.",
    ),
    "slabs: accumulator, counters and slab ranges between dispatches": (
        "Compute read|write → compute read|write on the accumulators (GENERAL → GENERAL), the "
        "counters and, with empty-space skipping, the per-pixel slab ranges: dispatch d + 1 reads "
        "the state dispatch d stored and overwrites it (the ranges: written by the first dispatch, "
        "read by the others). Execution order alone does not make the stores visible; a GPU "
        "overlaps consecutive dispatches.",
        "read-after-write (and write-after-read) on the accumulators between slab dispatches.",
    ),
    "skipping: the previous frame's slab ranges before the first dispatch writes them": (
        "Compute read|write of the previous frame → compute storage writes: the first slab "
        "dispatch writes every pixel's range without reading it.",
        "write-after-read (and write-after-write) on the slab ranges across frames.",
    ),
    "readback: written linear image to host read": (
        "Direct path (a host-visible linear image): the compute writes are made available to the "
        "HOST stage for HOST_READ; the fence then orders the host's read after the submission.",
        "the host reading pixels the device has not made available (invisible on coherent "
        "lavapipe memory, wrong on a discrete GPU).",
    ),
    "readback: written image to copy source": (
        "Staged path: GENERAL → TRANSFER_SRC_OPTIMAL, compute (or clear) writes → the copy's "
        "TRANSFER_READ.",
        "the copy reading the image in the wrong layout and before the shader's writes land.",
    ),
    "readback: written buffer to host read": (
        "Direct path for the sample counters: compute storage writes → HOST / HOST_READ.",
        "the host summing counters the device has not made available.",
    ),
    "readback: written buffer to copy source": (
        "Staged path for the sample counters: compute storage writes → COPY / TRANSFER_READ.",
        "the copy reading counters before the shader's writes land.",
    ),
    "readback: copied buffer to host read": (
        "The copy's TRANSFER_WRITE into the host-visible staging buffer → HOST / HOST_READ.",
        "the host reading the staging buffer before the copy's writes are available.",
    ),
    "output: result to blit source, host image to blit destination": (
        "Host frames only ([`Renderer::record`]): the result image GENERAL → TRANSFER_SRC_OPTIMAL "
        "(compute writes → BLIT / TRANSFER_READ) and, in the same barrier, the host's image "
        "UNDEFINED → TRANSFER_DST_OPTIMAL from the host's stated last use (`TargetImage::before`: "
        "its stage and access, e.g. the stage its acquire semaphore waits in) to BLIT / "
        "TRANSFER_WRITE; its contents are discarded since the blit covers it.",
        "the blit reading unfinished pixels, and writing the host's image while the host (or the "
        "presentation engine) still uses it.",
    ),
    "output: blit destination to the host's next use": (
        "BLIT / TRANSFER_WRITE → the host's stated next use (`TargetImage::after`), into the layout "
        "it asked for (PRESENT_SRC_KHR for a swapchain image).",
        "the host sampling, copying or presenting the image before the blit's writes are visible, "
        "or in the wrong layout.",
    ),
    "table: discard, then compute writes": (
        "Setup submission: the fresh pre-integration table UNDEFINED → GENERAL for the builder's "
        "storage writes; nothing to wait for.",
        "the builder writing an image in UNDEFINED layout.",
    ),
    "table: compute writes to sampled reads": (
        "The builder's storage writes → the renderers' sampled reads, GENERAL → "
        "SHADER_READ_ONLY_OPTIMAL (the layout the descriptors name).",
        "frames sampling a table that is not written yet, or in the wrong layout.",
    ),
    "upload: host-written linear image to sampled": (
        "Direct upload: PREINITIALIZED (keeps the texels the host wrote) → "
        "SHADER_READ_ONLY_OPTIMAL, HOST_WRITE → compute sampled reads.",
        "sampling texels the host's writes have not reached (or losing them to an UNDEFINED "
        "transition).",
    ),
    "upload: discard, then copy into": (
        "Staged upload: UNDEFINED → TRANSFER_DST_OPTIMAL for the copy's TRANSFER_WRITE.",
        "the copy writing an image in the wrong layout.",
    ),
    "upload: copied image to sampled": (
        "The copy's TRANSFER_WRITE → compute sampled reads, TRANSFER_DST_OPTIMAL → "
        "SHADER_READ_ONLY_OPTIMAL.",
        "frames sampling the volume before the copy lands, in the wrong layout.",
    ),
    "download: sampled image to copy source": (
        "Verification downloads (tests): SHADER_READ_ONLY_OPTIMAL → TRANSFER_SRC_OPTIMAL after the "
        "shaders' sampled reads.",
        "copying an image in the wrong layout.",
    ),
    "download: copy source back to sampled": (
        "And back: TRANSFER_READ → compute sampled reads.",
        "later frames sampling an image left in TRANSFER_SRC_OPTIMAL.",
    ),
}


def side(a):
    return f"`{a['stage']}` / `{a['access']}`"


def describe(c):
    kind = c["command"]
    if kind == "PipelineBarrier2":
        lines = [f"**vkCmdPipelineBarrier2** — *{c['purpose']}*"]
        for b in c["images"]:
            lines.append(
                f"   - image **{b['image']}**: `{b['old_layout']}` → `{b['new_layout']}`; "
                f"src {side(b['src'])} → dst {side(b['dst'])}"
            )
        for b in c["buffers"]:
            lines.append(f"   - buffer **{b['buffer']}**: src {side(b['src'])} → dst {side(b['dst'])}")
        return "\n".join(lines)
    if kind == "BindPipeline":
        spec = " ".join(f"{i}={v}" for i, v in c["specialization"])
        return f"**vkCmdBindPipeline** `{c['pipeline']}`, specialization constants `{spec}`"
    if kind == "BindDescriptorSet":
        rows = ", ".join(f"{b['binding']}: {b['resource']} ({b['kind'].lower()})" for b in c["bindings"])
        return f"**vkCmdBindDescriptorSets** set 0 — {rows}"
    if kind == "Dispatch":
        g = c["groups"]
        return f"**vkCmdDispatch** {g[0]} × {g[1]} × {g[2]} groups ({c['invocations']} invocations)"
    if kind == "BeginPass":
        return f"*pass* **{c['name']}** (debug-utils label)"
    if kind == "EndPass":
        return "*end of pass*"
    if kind == "WriteTimestamp2":
        return f"**vkCmdWriteTimestamp2** #{c['query']} after `{c['stage']}`"
    if kind == "ResetQueryPool":
        return f"**vkCmdResetQueryPool** ({c['count']} timestamps)"
    if kind == "PushConstants":
        return f"**vkCmdPushConstants** {c['bytes']} bytes (this slab's range)"
    if kind == "ClearColorImage":
        return f"**vkCmdClearColorImage** {c['image']} to {c['color']}"
    if kind == "FillBuffer":
        return f"**vkCmdFillBuffer** {c['buffer']}, {c['bytes']} bytes of 0x{c['value']:08x}"
    if kind in ("CopyImageToBuffer", "CopyBufferToImage", "CopyBuffer"):
        src = c.get("image") if kind == "CopyImageToBuffer" else c.get("buffer", c.get("src"))
        dst = c.get("buffer") if kind == "CopyImageToBuffer" else c.get("image", c.get("dst"))
        return f"**vkCmd{kind}** {src} → {dst}, {c['bytes']} bytes"
    if kind == "BlitImage2":
        return f"**vkCmdBlitImage2** {c['src']} → {c['dst']} ({c['filter']})"
    return f"**{kind}** {json.dumps(c)}"


def main():
    traces = json.load(open(sys.argv[1]))
    experiments = json.load(open(sys.argv[2]))
    meta = experiments.get("meta", {})
    out = []
    w = out.append
    w("# One frame, command by command")
    w("")
    w(
        "Generated by `docs/make-one-frame.sh` from the real trace of the built-in demo scene "
        f"({meta.get('size', '?')}², `vkdvr render --trace-json`, staged transfers so the copies show) "
        f"on {meta.get('device', '?')}, and from one experiment per barrier: the same frame "
        "rendered with that barrier left out (`VKDVR_DROP_BARRIER`), the Khronos validation layer "
        "and its synchronization validation on, and the messages it printed. The trace is "
        "recorded by the same calls that record the commands (`src/vk/record.rs`), so it cannot "
        "differ from them; this page is regenerated, not edited."
    )
    w("")
    seen = set()
    for t in traces:
        w(f"## {'Ray casting' if t['path'] == 'raycast' else 'Slice compositing'}")
        w("")
        w(f"Features compiled in: {', '.join(t['features'])}.")
        w("")
        w(f"Left out by specialization constants (`BindPipeline` below lists their values; the compiler "
          f"removes the code they guard): {', '.join(t['left_out'])}. Optional bindings (pre-integration "
          "table, occupancy grid, slab ranges, a brick atlas's page table) exist only in the shader "
          "builds that use them, so the descriptor set "
          "below has only what this plan binds.")
        w("")
        if t.get("setup"):
            w("Before the frame, the setup submissions its preparation made (first use of a resource):")
            w("")
            for setup in t["setup"]:
                gpu = f"{setup['gpu_ns'] * 1e-6:.3f} ms GPU, " if setup.get("gpu_ns") is not None else ""
                w(f"- **{setup['what']}** ({gpu}{setup['wall_ns'] * 1e-6:.3f} ms wall): "
                  + "; ".join(describe(c).split("\n")[0] for c in setup["commands"]
                              if c["command"] not in ("BeginPass", "EndPass", "ResetQueryPool", "WriteTimestamp2")))
                for c in setup["commands"]:
                    if c["command"] == "PipelineBarrier2" and c["purpose"] not in ANNOTATIONS:
                        sys.exit(f"no annotation for the barrier purpose `{c['purpose']}`")
            w("")
        dispatches = sum(1 for c in t["commands"] if c["command"] == "Dispatch")
        barriers = sum(1 for c in t["commands"] if c["command"] == "PipelineBarrier2")
        w(f"{len(t['commands'])} commands: {dispatches} dispatch(es), {barriers} barrier(s).")
        w("")
        for i, c in enumerate(t["commands"], 1):
            w(f"{i}. {describe(c)}")
            if c["command"] == "PipelineBarrier2":
                purpose = c["purpose"]
                if purpose not in ANNOTATIONS:
                    sys.exit(f"no annotation for the barrier purpose `{purpose}`: add it to docs/one_frame.py")
                why, protects = ANNOTATIONS[purpose]
                w(f"   - *Why these masks:* {why}")
                w(f"   - *It protects against:* {protects}")
                result = experiments.get("dropped", {}).get(purpose)
                if result is not None and purpose not in seen:
                    if result["messages"]:
                        ids = ", ".join(f"`{m}` ×{n}" for m, n in sorted(result["messages"].items()))
                        w(f"   - *Left out, the layer said:* {ids}.")
                    elif "host read" in purpose:
                        w("   - *Left out, the layer said nothing*: synchronization validation does not "
                          "track host accesses, so a missing device-to-host dependency never shows there. "
                          "Lavapipe's coherent memory hides it too; a discrete GPU with non-coherent or "
                          "cached host memory would return stale bytes.")
                    else:
                        w("   - *Left out, the layer said nothing* on this device: the hazard is real "
                          "(a GPU overlaps the commands) but this layer version did not flag it here; "
                          "the barrier stays because the specification requires it, not because a "
                          "test would notice.")
                seen.add(purpose)
        if t.get("passes"):
            w("")
            w("GPU time per pass (timestamps, this run):")
            w("")
            w("| pass | ms |")
            w("|---|---|")
            for p in t["passes"]:
                w(f"| {p['name']} | {p['gpu_ns'] * 1e-6:.3f} |")
        w("")
    missing = sorted(set(ANNOTATIONS) - seen)
    w("## Barriers not in these frames")
    w("")
    w("Recorded elsewhere (uploads, table builds, host frames, tests); each has the same annotation:")
    w("")
    for purpose in missing:
        why, protects = ANNOTATIONS[purpose]
        w(f"- *{purpose}* — {why} Protects against {protects}")
    w("")
    print("\n".join(out))


if __name__ == "__main__":
    main()
