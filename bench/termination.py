#!/usr/bin/env python3
"""The ray caster at VTK's early-termination threshold against its default, on a peer run's scenes.

vtkFixedPointVolumeRayCastMapper leaves a ray when its remaining opacity falls below 0xff of
0x7fff (VTKKWRCHelper_CompositeColorAndCheckEarlyTermination, vtkFixedPointVolumeRayCastHelper.h):
a transmittance of 1/128.5, where vkdvr's default is 1/510. For each case of a bench/peer.py
output folder (its NAME-default.toml, NAME-cropped.toml and NAME-reference.exr) this renders the
ray caster with `early_termination = 255/32767` (a stated setting) and with the default: the
RMSE of each (cropped) image against the fine reference, f32 and rounded to 8 bits, the samples,
and the time, in ROUNDS interleaved rounds of `vkdvr bench --runs RUNS` (ratio per round, median
and min-max). Prints a Markdown table.

Usage: python bench/termination.py --vkdvr BIN PEER_OUT NAME...   [--rounds 3] [--runs 3]
"""
import argparse
import os
import statistics
import sys

from peer import as_8_bit, read_image, rmse, run_json

VTK_THRESHOLD = 255 / 32767


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--vkdvr", required=True)
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("folder", help="a bench/peer.py output folder")
    ap.add_argument("names", nargs="+")
    a = ap.parse_args()
    vk = [a.vkdvr, "--json"]
    work = os.path.join(a.folder, "termination")
    os.makedirs(work, exist_ok=True)
    print("| volume | samples, default → VTK's threshold | time, VTK's threshold / default (median, min–max) | "
          "RMSE (f32), default → VTK's threshold | RMSE (8-bit) |")
    print("|---|---|---|---|---|")
    for name in a.names:
        reference = read_image(os.path.join(a.folder, f"{name}-reference.exr"))
        variants = {}
        for tag, extra in (("default", ""), ("vtk", f"early_termination = {VTK_THRESHOLD!r}\n")):
            v = {}
            for kind in ("cropped", "default"):
                # The scenes end in their [render] section, so the setting lands there.
                scene = os.path.join(work, f"{name}-{tag}-{kind}.toml")
                with open(scene, "w") as f:
                    f.write(open(os.path.join(a.folder, f"{name}-{kind}.toml")).read() + extra)
                v[kind] = scene
            image = os.path.join(work, f"{name}-{tag}.exr")
            run_json(vk + ["render", v["cropped"], "-o", image])
            img = read_image(image)
            v["rmse"], v["rmse8"], v["times"] = rmse(img, reference), rmse(as_8_bit(img), reference), []
            variants[tag] = v
        for r in range(a.rounds):
            print(f"{name}: round {r + 1}/{a.rounds}", file=sys.stderr)
            for v in variants.values():
                b = run_json(vk + ["bench", v["default"], "--runs", str(a.runs), "--warmup", "1"])
                v["times"].append(b["gpu_ms_median"])
                v["samples"] = b["samples"]
        d, t = variants["default"], variants["vtk"]
        ratios = [x / y for x, y in zip(t["times"], d["times"])]
        print(f"| {name} | {d['samples'] / 1e6:.2f} → {t['samples'] / 1e6:.2f} M | {statistics.median(ratios):.2f} "
              f"({min(ratios):.2f}–{max(ratios):.2f}) | {d['rmse']:.5f} → {t['rmse']:.5f} | "
              f"{d['rmse8']:.5f} → {t['rmse8']:.5f} |", flush=True)


if __name__ == "__main__":
    main()
