#!/usr/bin/env python3
"""vkdvr against VTK's two volume ray casters on the same machine, in one run.

For each shared volume: writes vkdvr scenes with VTK's camera, transfer function and sample
distance; renders a fine reference with vkdvr (manual trilinear, 1/16 of the smallest spacing,
no early termination, cropped to the voxel-centre box VTK integrates over); then R rounds, each
one `vkdvr compare` (ray caster and slice compositor, interleaved inside, GPU timestamps), one
more for the slices at the fewest slices per voxel (2, 3, 4, 6, 8, 12, 16) whose error is no
worse than the ray caster's (both with early termination off: its own error floor would decide
otherwise), one for object-step slices, a `vkdvr bench` of the ray caster at the coarsest
multiple of the step (COARSE_STEPS) whose error (of its image rounded to 8 bits, as VTK's are)
is no worse than each VTK mapper's, or x1 when none is (an equal-error comparison beside the
defaults' one; the same choice is also made without the reference, by vkdvr's own
`--step-error` rule with `--step-filter fastest`, and timed alike), and warm renders by
vtkFixedPointVolumeRayCastMapper (CPU) and vtkGPUVolumeRayCastMapper (OpenGL, here on
llvmpipe), wall time of Render() + glFinish. Times are medians per round; ratios are
per round (one round = every renderer back to back), reported as median and min-max.

Writes OUT/performance.json and the Markdown tables of docs/performance.md to stdout.
Run through bench/peer.sh, which makes the Python environment.

Camera model (VTK): voxel i at i*s, focal point at the centre of the voxel-centre box, position
c + D*(cos el sin az, -cos el cos az, sin el), D = half-diagonal((n-1)*s) / sin(15 deg), view
angle 30 degrees. vkdvr centres its box on the origin with voxel i at (i + 0.5)*s - n*s/2, the
same point relative to the centre, so eye = D*d, target = origin, fov = 30.
"""
import argparse
import json
import math
import os
import statistics
import subprocess
import sys
import time

import numpy as np

from heldout_data import RAW_TYPES, nrrd_fields, read_volume, write_volume

# name, header, transfer function, azimuth, elevation, view up, sample distance (world units)
CASES = [
    ("stent", "stent_128x128x256_uint8.nhdr", "stent.json", 30, 15, (0, 0, 1), 0.5),
    ("brainsmall", "brainsmall_128x128x84_uint8.nhdr", "brainsmall.json", -60, 20, (0, -1, 0), 0.5),
    ("lung1_ct", "lung1_ct_512x512x48_int16.nhdr", "lung1_ct.json", 30, 15, (0, 0, 1), 0.28515625),
]
SIZE = 512
# Multiples of the peer's step tried for the ray caster at VTK's error (the table "At equal error").
COARSE_STEPS = (1.5, 2, 3, 4, 6, 8)


def header_fields(path):
    """The fields of a NRRD header (up to an attached NRRD's data), names in their spaced spelling."""
    lines = []
    with open(path, "rb") as f:
        for line in f:
            line = line.decode("latin-1").strip()
            if not line:
                break  # an attached NRRD's data follow
            lines.append(line)
    return nrrd_fields(lines[1:])


def read_nhdr(path):
    fields = header_fields(path)
    dims = [int(x) for x in fields["sizes"].split()]
    spacing = [float(x) for x in fields.get("spacings", "1 1 1").split()]
    raw = os.path.join(os.path.dirname(path), fields["data file"])
    return raw, dims, fields["type"], spacing


def peer_header(path, out, name):
    """A header both renderers read alike: the volume's own when it is a detached NRRD header of
    little-endian raw voxels with `spacings` only (the shared data's form), otherwise the volume
    (NRRD of any of those kinds, raw or gzip; NIfTI-1) converted to that form in OUT: VTK is fed
    the raw voxels with the spacing alone, and vkdvr must not place the grid otherwise."""
    fields = header_fields(path) if path.endswith(".nhdr") else {}
    if (fields.get("encoding") == "raw" and "data file" in fields and fields.get("endian", "little") == "little"
            and fields.get("dimension") == "3" and fields.get("type") in RAW_TYPES
            and "spacings" in fields and "space directions" not in fields
            and all(float(x) > 0 for x in fields["spacings"].split())
            and not {"byte skip", "line skip"} & set(fields)):
        dims = [int(x) for x in fields["sizes"].split()]
        raw = os.path.join(os.path.dirname(path), fields["data file"])
        if os.path.isfile(raw) and os.path.getsize(raw) == math.prod(dims) * np.dtype(RAW_TYPES[fields["type"]]).itemsize:
            return path
    voxels, dims, spacing, notes = read_volume(path)
    converted = write_volume(out, f"{name}-volume", voxels, dims, spacing,
                             [f"converted by bench/peer.py from {path}", "placement dropped: " + "; ".join(notes)])
    print(f"{name}: {path} converted to {converted}", file=sys.stderr)
    return converted


def read_cases_file(path):
    """Cases as CASES holds them (paths resolved against the file's folder; no sample distance:
    half the smallest spacing, found from the header)."""
    folder = os.path.dirname(os.path.abspath(path))
    cases = []
    for c in json.load(open(path)):
        missing = {"name", "header", "tf"} - set(c)
        if missing:
            sys.exit(f"{path}: a case without {', '.join(sorted(missing))}")
        cases.append((c["name"], os.path.join(folder, c["header"]), os.path.join(folder, c["tf"]),
                      c.get("azimuth", 30), c.get("elevation", 15), tuple(c.get("up", (0, 0, 1))),
                      c.get("sample_distance")))
    return cases


def camera(dims, spacing, az, el):
    extent = [(n - 1) * s for n, s in zip(dims, spacing)]
    half_diagonal = 0.5 * math.sqrt(sum(e * e for e in extent))
    distance = half_diagonal / math.sin(math.radians(15))
    a, e = math.radians(az), math.radians(el)
    direction = (math.cos(e) * math.sin(a), -math.cos(e) * math.cos(a), math.sin(e))
    return [0.5 * x for x in extent], [distance * d for d in direction]


def write_scene(path, header, tf, dims, spacing, eye, up, step_voxels, render_extra=""):
    with open(path, "w") as f:
        f.write(f"""[volume]
file = "{header}"

[transfer_function]
file = "{tf}"

[camera]
projection = "perspective"
fov = 30.0
eye = [{eye[0]:.6f}, {eye[1]:.6f}, {eye[2]:.6f}]
target = [0.0, 0.0, 0.0]
up = [{up[0]:.1f}, {up[1]:.1f}, {up[2]:.1f}]

[image]
width = {SIZE}
height = {SIZE}

[render]
step = {step_voxels!r}
{render_extra}""")


def voxel_centre_crop(dims, spacing):
    half = [0.5 * (n - 1) * s for n, s in zip(dims, spacing)]
    lo = ", ".join(f"{-h!r}" for h in half)
    hi = ", ".join(f"{h!r}" for h in half)
    return f"crop_box = {{ min = [{lo}], max = [{hi}] }}\n"


def run_json(cmd):
    out = subprocess.run(cmd, check=True, capture_output=True, text=True).stdout
    # The JSON summary is followed by the validation line.
    return json.loads(out[: out.rindex("}") + 1])


def read_image(path):
    if path.endswith(".exr"):
        import OpenEXR

        with OpenEXR.File(path) as f:
            channels = f.channels()
            if "RGBA" in channels:
                rgba = channels["RGBA"].pixels
            else:
                rgba = np.stack([channels[c].pixels for c in "RGBA"], axis=-1)
        return np.asarray(rgba, dtype=np.float64)[..., :3]
    from PIL import Image

    return np.asarray(Image.open(path).convert("RGB"), dtype=np.float64) / 255.0


def as_8_bit(rgb):
    """The image as an 8-bit framebuffer would hold it (round to nearest)."""
    return np.round(np.clip(rgb, 0.0, 1.0) * 255.0) / 255.0


def as_multiple(m):
    """A multiple of the step as the ladder keys it (2, not 2.0), from vkdvr's JSON."""
    return int(m) if float(m).is_integer() else m


def rmse(a, b):
    return float(np.sqrt(np.mean((a - b) ** 2)))


class VtkRenderer:
    """One VTK mapper with its window, kept alive so every timed render is warm."""

    def __init__(self, kind, raw, dims, dtype, spacing, tf_points, az, el, up, sample_distance):
        import vtk
        from vtk.util.numpy_support import numpy_to_vtk

        self.vtk = vtk
        types = RAW_TYPES
        voxels = np.fromfile(raw, dtype=np.dtype(types[dtype]).newbyteorder("<")).astype(types[dtype])
        image = vtk.vtkImageData()
        image.SetDimensions(*dims)
        image.SetSpacing(*spacing)
        image.SetOrigin(0, 0, 0)
        scalars = numpy_to_vtk(voxels, deep=True)
        image.GetPointData().SetScalars(scalars)
        colour = vtk.vtkColorTransferFunction()
        opacity = vtk.vtkPiecewiseFunction()
        for value, r, g, b, a in tf_points:
            colour.AddRGBPoint(value, r, g, b)
            opacity.AddPoint(value, a)
        prop = vtk.vtkVolumeProperty()
        prop.SetColor(colour)
        prop.SetScalarOpacity(opacity)
        prop.SetInterpolationTypeToLinear()
        prop.SetScalarOpacityUnitDistance(1.0)
        prop.ShadeOff()
        if kind == "cpu":
            mapper = vtk.vtkFixedPointVolumeRayCastMapper()
        else:
            mapper = vtk.vtkGPUVolumeRayCastMapper()
            mapper.SetUseJittering(0)
        mapper.SetLockSampleDistanceToInputSpacing(0)
        mapper.SetInputData(image)
        mapper.SetAutoAdjustSampleDistances(0)
        mapper.SetSampleDistance(sample_distance)
        mapper.SetImageSampleDistance(1.0)
        mapper.SetBlendModeToComposite()
        volume = vtk.vtkVolume()
        volume.SetMapper(mapper)
        volume.SetProperty(prop)
        renderer = vtk.vtkRenderer()
        renderer.SetBackground(0, 0, 0)
        renderer.AddVolume(volume)
        centre, offset = camera(dims, spacing, az, el)
        cam = renderer.GetActiveCamera()
        cam.SetFocalPoint(*centre)
        cam.SetPosition(*[c + o for c, o in zip(centre, offset)])
        cam.SetViewUp(*up)
        cam.SetViewAngle(30)
        cam.OrthogonalizeViewUp()
        renderer.ResetCameraClippingRange()
        window = vtk.vtkRenderWindow()
        window.SetOffScreenRendering(1)
        window.SetMultiSamples(0)
        window.SetSize(SIZE, SIZE)
        window.AddRenderer(renderer)
        self.keep = (image, scalars, colour, opacity, prop, mapper, volume, renderer)
        self.camera, self.window = cam, window
        self.render_once()  # warm-up: texture upload, shader compilation

    def render_once(self):
        self.camera.Modified()  # a fresh ray cast every frame
        start = time.perf_counter()
        self.window.Render()
        self.window.WaitForCompletion()
        return (time.perf_counter() - start) * 1e3

    def save(self, path):
        vtk = self.vtk
        grab = vtk.vtkWindowToImageFilter()
        grab.SetInput(self.window)
        grab.SetInputBufferTypeToRGB()
        grab.ReadFrontBufferOff()
        grab.Update()
        writer = vtk.vtkPNGWriter()
        writer.SetFileName(path)
        writer.SetInputConnection(grab.GetOutputPort())
        writer.Write()


def ratio_summary(ratios):
    return {"median": statistics.median(ratios), "min": min(ratios), "max": max(ratios)}


def ratio_cell(summary):
    """A ratio_summary as the tables print it: median (min–max)."""
    return f"{summary['median']:.2f} ({summary['min']:.2f}–{summary['max']:.2f})"


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--vkdvr", required=True, help="the vkdvr binary")
    ap.add_argument("--data", help="folder with the shared volumes and tf/ (not needed with --cases-file)")
    ap.add_argument("--out", required=True)
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--runs", type=int, default=3, help="renders per renderer per round")
    ap.add_argument("--cases", nargs="*", help="the cases to run, by name (default: all)")
    ap.add_argument("--cases-file", help="a JSON list of cases to run instead of the shared volumes: each "
                    "{name, header (a NRRD or NIfTI-1 file), tf ([value, r, g, b, a] points), and optionally "
                    "azimuth, elevation, up, sample_distance}, paths relative to the file (bench/heldout_data.py "
                    "writes one); defaults: azimuth 30, elevation 15, up +z, half the smallest spacing")
    a = ap.parse_args()
    if bool(a.cases_file) == bool(a.data):
        ap.error("one of --data (the shared volumes) and --cases-file is needed")
    cases = read_cases_file(a.cases_file) if a.cases_file else [
        (name, os.path.join(a.data, header), os.path.join(a.data, "tf", tf), az, el, up, d)
        for name, header, tf, az, el, up, d in CASES]
    names = [c[0] for c in cases]
    if len(set(names)) != len(names):
        sys.exit("two cases with one name (their files in OUT would overwrite each other)")
    unknown = set(a.cases or []) - set(names)
    if unknown:
        sys.exit(f"no case named {', '.join(sorted(unknown))}")
    os.makedirs(a.out, exist_ok=True)
    import vtk

    report = {"vtk": vtk.vtkVersion.GetVTKVersion(), "size": SIZE, "rounds": a.rounds, "runs": a.runs, "cases": []}
    for name, header, tf, az, el, up, sample_distance in cases:
        if a.cases and name not in a.cases:
            continue
        header = peer_header(os.path.abspath(header), a.out, name)
        tf = os.path.abspath(tf)
        raw, dims, dtype, spacing = read_nhdr(header)
        if sample_distance is None:
            sample_distance = 0.5 * min(spacing)
        _, eye = camera(dims, spacing, az, el)
        step = sample_distance / min(spacing)
        crop = voxel_centre_crop(dims, spacing)
        scenes = {
            "default": "",
            "cropped": crop,
            "reference": f'filtering = "manual"\nearly_termination = 0.0\n{crop}',
        }
        paths = {}
        for kind, extra in scenes.items():
            paths[kind] = os.path.join(a.out, f"{name}-{kind}.toml")
            s = step / 16 if kind == "reference" else step
            write_scene(paths[kind], header, tf, dims, spacing, eye, up, s, extra)
        vk = [a.vkdvr, "--json", "--validation"]
        print(f"{name}: fine reference", file=sys.stderr)
        reference_exr = os.path.join(a.out, f"{name}-reference.exr")
        ref = run_json(vk + ["render", paths["reference"], "-o", reference_exr])
        # Images for the error: vkdvr cropped alike (both paths), VTK as it renders.
        cropped = run_json(vk + ["compare", paths["cropped"], "--runs", "1", "--warmup", "0", "-o",
                                 os.path.join(a.out, f"{name}-vkdvr.exr")])
        reference = read_image(reference_exr)
        errors = {
            "raycast": rmse(read_image(cropped["raycast"]["output"]), reference),
            "slice": rmse(read_image(cropped["slice"]["output"]), reference),
        }
        # Slices per voxel for the ray caster's error. Early termination (1/510 by default, in
        # both paths) leaves an error floor of its own, about 4e-4 on lung1_ct: there the ray
        # caster's default image sits on it and no slice count reaches it exactly (16 per voxel
        # was picked as the fallback where 3 match). So the count is matched on the
        # discretization error, both paths with early termination off: the fewest r whose slices
        # are no worse than the ray caster (or 16). Both errors with the defaults are reported.
        no_termination = crop + "early_termination = 0.0\n"
        exact_scene = os.path.join(a.out, f"{name}-cropped-no-termination.toml")
        write_scene(exact_scene, header, tf, dims, spacing, eye, up, step, no_termination)
        exact_ray = os.path.join(a.out, f"{name}-raycast-no-termination.exr")
        run_json(vk + ["render", exact_scene, "-o", exact_ray])
        errors["raycast_no_termination"] = rmse(read_image(exact_ray), reference)
        matched = 16
        for r in (2, 3, 4, 6, 8, 12, 16):
            probe = os.path.join(a.out, f"{name}-slices{r}-no-termination.toml")
            write_scene(probe, header, tf, dims, spacing, eye, up, step,
                        no_termination + f"\n[slice]\nslices_per_voxel = {r}\n")
            out = os.path.join(a.out, f"{name}-slices{r}-no-termination.exr")
            run_json(vk + ["render", probe, "--path", "slice", "-o", out])
            errors[f"slice_{r}_no_termination"] = rmse(read_image(out), reference)
            if errors[f"slice_{r}_no_termination"] <= errors["raycast_no_termination"]:
                matched = r
                break
        errors["slice_matched_no_termination"] = errors[f"slice_{matched}_no_termination"]
        probe = os.path.join(a.out, f"{name}-slices{matched}.toml")
        write_scene(probe, header, tf, dims, spacing, eye, up, step, crop + f"\n[slice]\nslices_per_voxel = {matched}\n")
        out = os.path.join(a.out, f"{name}-slices{matched}.exr")
        run_json(vk + ["render", probe, "--path", "slice", "-o", out])
        errors[f"slice_{matched}"] = rmse(read_image(out), reference)
        errors["slice_matched"] = errors[f"slice_{matched}"]
        # Object-aligned slabs that follow the ray caster's step (geometry = "object-step"): the
        # forward ray crosses one per step, whatever its angle to the axis or the spacing.
        at_step = '\n[slice]\ngeometry = "object-step"\n'
        for kind, extra in (("slice_step", crop), ("slice_step_no_termination", no_termination)):
            probe = os.path.join(a.out, f"{name}-{kind}.toml")
            write_scene(probe, header, tf, dims, spacing, eye, up, step, extra + at_step)
            out = os.path.join(a.out, f"{name}-{kind}.exr")
            run_json(vk + ["render", probe, "--path", "slice", "-o", out])
            errors[kind] = rmse(read_image(out), reference)
        # The ray caster at VTK's error: the same scene at coarser steps (a stated setting, not a
        # default), each multiple's error against the fine reference; for each VTK mapper, the
        # coarsest multiple no worse than that mapper is timed in the rounds below. Chosen per
        # volume with the fine reference, so it says what the ray caster costs at equal error,
        # not what its defaults do on data nobody measured.
        print(f"{name}: VTK mappers", file=sys.stderr)
        peers = {kind: VtkRenderer(kind, raw, dims, dtype, spacing, json.load(open(tf)), az, el, up, sample_distance)
                 for kind in ("cpu", "gpu")}
        for kind, peer in peers.items():
            png = os.path.join(a.out, f"{name}-vtk-{kind}.png")
            peer.save(png)
            errors[f"vtk_{kind}"] = rmse(read_image(png), reference)
        # VTK's images are the 8-bit framebuffer, whose rounding is part of their error; the
        # ray caster's images are rounded alike for this match (not for the tables above).
        def render_at(m):
            probe = os.path.join(a.out, f"{name}-raycast-step{m}.toml")
            write_scene(probe, header, tf, dims, spacing, eye, up, step * m, crop)
            out = os.path.join(a.out, f"{name}-raycast-step{m}.exr")
            run_json(vk + ["render", probe, "-o", out])
            return read_image(out)

        images = {1: read_image(cropped["raycast"]["output"])}
        ladder = {1: rmse(as_8_bit(images[1]), reference)}
        # Coarser until past the larger of VTK's two errors (not at all if x1 is past it).
        for m in COARSE_STEPS:
            if ladder[max(ladder)] > max(errors["vtk_cpu"], errors["vtk_gpu"]):
                break
            images[m] = render_at(m)
            ladder[m] = rmse(as_8_bit(images[m]), reference)
        # The same choice without the reference, as a user makes it: the renderer's own rule
        # (`--step-error E`, vkdvr::render::choose_step) on the cropped scene, whose image the
        # error is measured on. It estimates the f32 image's RMSE from frames at a ladder of
        # steps, and bisections between the step it keeps and the next, against a pilot at a
        # quarter of the finest step tried, so the budget it gets is the mapper's RMSE less the
        # image's own 8-bit rounding, in quadrature.
        rounding = rmse(as_8_bit(images[1]), images[1])
        rule = {}
        for kind in ("cpu", "gpu"):
            vtk_error = errors[f"vtk_{kind}"]
            budget = math.sqrt(max(vtk_error ** 2 - rounding ** 2, (0.5 * vtk_error) ** 2))
            out = os.path.join(a.out, f"{name}-raycast-rule-{kind}.exr")
            # `--step-filter fastest`: at the chosen step the rule also tries the sampler's filter
            # and keeps it where it is within the budget and timed more than 10 % faster.
            summary = run_json(vk + ["--step-error", repr(budget), "--step-filter", "fastest", "render",
                                     paths["cropped"], "-o", out])
            image = read_image(out)
            rule[kind] = {"budget": budget, "choice": summary["step_choice"],
                          "rmse_8_bit": rmse(as_8_bit(image), reference), "rmse": rmse(image, reference)}
        # Every multiple either run measured (the same frames, so the same estimates), and the
        # estimate over the f32 image's RMSE where the ladder rendered that multiple.
        estimate = {as_multiple(r["multiple"]): r["estimate"]
                    for kind in ("cpu", "gpu") for r in rule[kind]["choice"]["rungs"]}
        estimate_over_error = {m: e / error if (error := rmse(images[m], reference)) else float("nan")
                               for m, e in estimate.items() if m in images}
        # The timed scenes are uncropped, like the defaults' rows (their errors are of the
        # cropped renders): one per multiple, so a multiple both mappers share is timed once.
        def timed_scene(m, filtering="packed"):
            tag = "" if filtering == "packed" else f"-{filtering}"
            path = os.path.join(a.out, f"{name}-raycast-step{m}{tag}-timed.toml")
            write_scene(path, header, tf, dims, spacing, eye, up, step * m,
                        "" if filtering == "packed" else f'filtering = "{filtering}"\n')
            return path

        at_error, at_error_held, by_rule = {}, {}, {}
        for kind in ("cpu", "gpu"):
            budget = errors[f"vtk_{kind}"]
            chosen = max([k for k, e in ladder.items() if e <= budget], default=1)
            at_error[kind], at_error_held[kind] = chosen, ladder[chosen] <= budget
            errors[f"raycast_at_vtk_{kind}"] = ladder[chosen]
            paths[f"at_{kind}"] = timed_scene(chosen)
            by_rule[kind] = as_multiple(rule[kind]["choice"]["multiple"])
            errors[f"raycast_by_rule_{kind}"] = rule[kind]["rmse_8_bit"]
            paths[f"rule_{kind}"] = timed_scene(by_rule[kind], rule[kind]["choice"]["filtering"])
        paths["step"] = os.path.join(a.out, f"{name}-step.toml")
        write_scene(paths["step"], header, tf, dims, spacing, eye, up, step, at_step)
        paths["matched"] = os.path.join(a.out, f"{name}-matched.toml")
        write_scene(paths["matched"], header, tf, dims, spacing, eye, up, step,
                    f"\n[slice]\nslices_per_voxel = {matched}\n")
        times = {k: [] for k in ("raycast", "slice", "slice_matched", "slice_step", "raycast_step_pair",
                                 "raycast_at_vtk_cpu", "raycast_at_vtk_gpu", "raycast_by_rule_cpu",
                                 "raycast_by_rule_gpu", "vtk_cpu", "vtk_gpu")}
        samples = {}
        for r in range(a.rounds):
            print(f"{name}: round {r + 1}/{a.rounds}", file=sys.stderr)
            c = run_json(vk + ["compare", paths["default"], "--runs", str(a.runs), "--warmup", "1"])
            times["raycast"].append(c["raycast"]["gpu_ms_median"])
            times["slice"].append(c["slice"]["gpu_ms_median"])
            mt = run_json(vk + ["compare", paths["matched"], "--runs", str(a.runs), "--warmup", "1"])
            times["slice_matched"].append(mt["slice"]["gpu_ms_median"])
            st = run_json(vk + ["compare", paths["step"], "--runs", str(a.runs), "--warmup", "1"])
            times["slice_step"].append(st["slice"]["gpu_ms_median"])
            times["raycast_step_pair"].append(st["raycast"]["gpu_ms_median"])
            coarse = {}
            for kind in ("cpu", "gpu"):
                for row, scene in ((f"raycast_at_vtk_{kind}", paths[f"at_{kind}"]),
                                   (f"raycast_by_rule_{kind}", paths[f"rule_{kind}"])):
                    if scene not in coarse:
                        coarse[scene] = run_json(vk + ["bench", scene, "--runs", str(a.runs), "--warmup", "1"])
                    times[row].append(coarse[scene]["gpu_ms_median"])
            samples = {"raycast": c["raycast"]["samples"], "slice": c["slice"]["samples"],
                       "slice_matched": mt["slice"]["samples"], "slice_step": st["slice"]["samples"],
                       "raycast_at_vtk_cpu": coarse[paths["at_cpu"]]["samples"],
                       "raycast_at_vtk_gpu": coarse[paths["at_gpu"]]["samples"],
                       "raycast_by_rule_cpu": coarse[paths["rule_cpu"]]["samples"],
                       "raycast_by_rule_gpu": coarse[paths["rule_gpu"]]["samples"]}
            for kind, peer in peers.items():
                times[f"vtk_{kind}"].append(statistics.median(peer.render_once() for _ in range(a.runs)))
        del peers
        ratios = {
            "vtk_cpu_over_raycast": ratio_summary([v / r for v, r in zip(times["vtk_cpu"], times["raycast"])]),
            "vtk_gpu_over_raycast": ratio_summary([v / r for v, r in zip(times["vtk_gpu"], times["raycast"])]),
            "slice_over_raycast": ratio_summary([s / r for s, r in zip(times["slice"], times["raycast"])]),
            "matched_slice_over_raycast": ratio_summary(
                [s / r for s, r in zip(times["slice_matched"], times["raycast"])]),
            "step_slice_over_raycast": ratio_summary(
                [s / r for s, r in zip(times["slice_step"], times["raycast_step_pair"])]),
            "vtk_cpu_over_slice": ratio_summary([v / s for v, s in zip(times["vtk_cpu"], times["slice"])]),
            "vtk_cpu_over_raycast_at_its_error": ratio_summary(
                [v / r for v, r in zip(times["vtk_cpu"], times["raycast_at_vtk_cpu"])]),
            "vtk_gpu_over_raycast_at_its_error": ratio_summary(
                [v / r for v, r in zip(times["vtk_gpu"], times["raycast_at_vtk_gpu"])]),
            "vtk_cpu_over_raycast_by_rule": ratio_summary(
                [v / r for v, r in zip(times["vtk_cpu"], times["raycast_by_rule_cpu"])]),
            "vtk_gpu_over_raycast_by_rule": ratio_summary(
                [v / r for v, r in zip(times["vtk_gpu"], times["raycast_by_rule_gpu"])]),
            # The issue measures every target "at RMSE no worse than VTK's CPU mapper": VTK's GPU
            # mapper against the ray caster at the step the rule chose for VTK CPU's error.
            "vtk_gpu_over_raycast_by_rule_cpu": ratio_summary(
                [v / r for v, r in zip(times["vtk_gpu"], times["raycast_by_rule_cpu"])]),
        }
        report["cases"].append({
            "name": name, "dims": dims, "type": dtype, "spacing": spacing, "sample_distance": sample_distance,
            "times_ms": times, "samples": samples, "rmse": errors, "ratios": ratios,
            "reference_samples": ref["samples"], "device": c["device"], "matched_slices_per_voxel": matched,
            "slices_per_dispatch": c["slice"]["slice"]["slices_per_dispatch"],
            "raycast_step_ladder": {str(k): v for k, v in ladder.items()}, "raycast_step_at_vtk_error": at_error,
            "raycast_step_at_vtk_error_held": at_error_held,
            "raycast_step_estimate": {str(k): v for k, v in estimate.items()},
            "raycast_step_estimate_over_error": {str(k): v for k, v in estimate_over_error.items()},
            "raycast_step_by_rule": by_rule, "raycast_rule": rule, "raycast_8_bit_rounding": rounding,
        })
        with open(os.path.join(a.out, "performance.json"), "w") as f:
            json.dump(report, f, indent=1)
    print(markdown(report))


def at_error_label(case, kind):
    """What the equal-error row is: at the mapper's error, or ×1 when even that is above it."""
    name = {"cpu": "VTK CPU", "gpu": "VTK GPU"}[kind]
    return f"{name}'s error" if case["raycast_step_at_vtk_error_held"][kind] else f"above {name}'s error even at ×1"


def rule_step(case, kind):
    """The rule's step for `kind`'s error, with its filter where the rule took another than the
    packed copy (`--step-filter fastest`)."""
    filtering = case["raycast_rule"][kind]["choice"].get("filtering", "packed")
    return f"×{case['raycast_step_by_rule'][kind]}" + ("" if filtering == "packed" else f", {filtering}")


def filter_trial_cell(case, kind):
    """What `--step-filter fastest` measured at the rule's step: the sampler's filter's fastest
    frame over the packed copy's (the rule's own interleaved frames), or why it was not timed."""
    trials = {t["filtering"]: t for t in case["raycast_rule"][kind]["choice"].get("filter_trials", [])}
    packed, hardware = trials.get("packed"), trials.get("hardware")
    if not (packed and hardware):
        return "–"
    if hardware["gpu_ms"] is None or packed["gpu_ms"] is None:
        return "not timed (over the budget)" if hardware["estimate"] > case["raycast_rule"][kind]["budget"] else "–"
    return f"{hardware['gpu_ms'] / packed['gpu_ms']:.2f}"


def step_table(report, intro, key, extra_headers, extra_cells, ratio_key=None):
    """Markdown lines: `intro`, then a table of one value per multiple of the step (case[key], keyed by
    the multiple as a string, with case[ratio_key] in brackets when given) and the columns
    `extra_cells(case)` under `extra_headers`."""
    steps = (1,) + COARSE_STEPS
    lines = ["", intro, "", "| volume | " + " | ".join([f"×{m}" for m in steps] + extra_headers) + " |",
             "|---|" + "---|" * (len(steps) + len(extra_headers))]
    for case in report["cases"]:
        values = case[key]
        cells = [f"{values[str(m)]:.4f}" if str(m) in values else "–" for m in steps]
        if ratio_key:
            cells = [c if c == "–" else f"{c} ({case[ratio_key][str(m)]:.2f})" for c, m in zip(cells, steps)]
        lines.append(f"| {case['name']} | " + " | ".join(cells + extra_cells(case)) + " |")
    return lines


def markdown(report):
    lines = [
        f"VTK {report['vtk']}, {report['size']}x{report['size']}, {report['rounds']} rounds of {report['runs']} "
        "warm renders per renderer; times are the median and min-max of the per-round medians, ratios per round.",
        "",
        "| volume | renderer | time ms (median, min-max) | RMSE vs fine reference | samples | M samples/s |",
        "|---|---|---|---|---|---|",
    ]
    for case in report["cases"]:
        names = {"raycast": "vkdvr ray caster", "slice": f"vkdvr slices (1/voxel, K={case['slices_per_dispatch']})",
                 "slice_matched": f"vkdvr slices ({case['matched_slices_per_voxel']}/voxel: the ray caster's error)",
                 "slice_step": "vkdvr slices (object-step: one slab per ray step)",
                 "raycast_at_vtk_cpu": f"vkdvr ray caster (step ×{case['raycast_step_at_vtk_error']['cpu']}: "
                                       f"{at_error_label(case, 'cpu')}; RMSE of its 8-bit image)",
                 "raycast_at_vtk_gpu": f"vkdvr ray caster (step ×{case['raycast_step_at_vtk_error']['gpu']}: "
                                       f"{at_error_label(case, 'gpu')}; RMSE of its 8-bit image)",
                 "raycast_by_rule_cpu": f"vkdvr ray caster (step {rule_step(case, 'cpu')}: its rule "
                                        "for VTK CPU's error; RMSE of its 8-bit image)",
                 "raycast_by_rule_gpu": f"vkdvr ray caster (step {rule_step(case, 'gpu')}: its rule "
                                        "for VTK GPU's error; RMSE of its 8-bit image)",
                 "vtk_cpu": "VTK CPU (FixedPoint)", "vtk_gpu": "VTK GPU on llvmpipe"}
        for key, label in names.items():
            t = case["times_ms"][key]
            n = case["samples"].get(key)
            rate = f"{n / statistics.median(t) / 1e3:.1f}" if n else "–"
            lines.append(f"| {case['name']} | {label} | {statistics.median(t):.0f} ({min(t):.0f}–{max(t):.0f}) | "
                         f"{case['rmse'][key]:.4f} | {f'{n / 1e6:.1f} M' if n else '–'} | {rate} |")
    lines += ["", "| volume | VTK CPU / ray caster | VTK GPU / ray caster | slices / ray caster | "
              "slices at its error (r/voxel) / ray caster | object-step slices / ray caster | VTK CPU / slices |",
              "|---|---|---|---|---|---|---|"]
    for case in report["cases"]:
        cells = []
        for key in ("vtk_cpu_over_raycast", "vtk_gpu_over_raycast", "slice_over_raycast",
                    "matched_slice_over_raycast", "step_slice_over_raycast", "vtk_cpu_over_slice"):
            cells.append(ratio_cell(case["ratios"][key]))
        lines.append(f"| {case['name']} | " + " | ".join(cells) + " |")
    lines += ["", "Slices per voxel are matched on the discretization error: RMSE against the fine reference with "
              "early termination off in both paths (the defaults' RMSE above includes termination's own error).", "",
              "| volume | slices per voxel | ray caster, no termination | slices, no termination | "
              "slices at 2/voxel, no termination | object-step slices, no termination |", "|---|---|---|---|---|---|"]
    for case in report["cases"]:
        e = case["rmse"]
        one = e["slice_2_no_termination"]
        lines.append(f"| {case['name']} | {case['matched_slices_per_voxel']} | {e['raycast_no_termination']:.5f} | "
                     f"{e['slice_matched_no_termination']:.5f} | {one:.5f} | {e['slice_step_no_termination']:.5f} |")
    lines += step_table(
        report, "At equal error (a stated setting, not the defaults): the ray caster at the coarsest multiple of "
        f"the peer's step ({', '.join(f'×{m}' for m in COARSE_STEPS)}) whose RMSE against the fine reference "
        "is no worse than each VTK mapper's, chosen per volume with that reference and timed in the same "
        "rounds (uncropped, like the defaults' rows). RMSE of the ray caster (cropped, default early termination, "
        "its image rounded to 8 bits as VTK's framebuffer is) at each multiple tried:",
        "raycast_step_ladder",
        ["VTK CPU", "VTK GPU", "VTK CPU / ray caster at its error", "VTK GPU / ray caster at its error"],
        lambda case: [f"{case['rmse']['vtk_cpu']:.4f}", f"{case['rmse']['vtk_gpu']:.4f}"] + [
            ratio_cell(case["ratios"][key])
            for key in ("vtk_cpu_over_raycast_at_its_error", "vtk_gpu_over_raycast_at_its_error")])
    lines += step_table(
        report, "The same choice without the reference, by the renderer's rule (`vkdvr --step-error E`, "
        "`render::choose_step`; E = the mapper's RMSE less the image's own 8-bit rounding at ×1, in quadrature, "
        "and at least half the mapper's RMSE): "
        "its estimate of each multiple's error (f32 image; the RMSE against a pilot frame at a quarter of the "
        "step without early termination, scaled for order 2). In brackets: the estimate over the f32 image's "
        "RMSE against the fine reference (how well it estimates the error). Then, per mapper: the reference's step "
        "and the rule's, the rule's image's RMSE (8-bit) and the mapper's time over the ray caster's at the rule's "
        "step, timed in the same rounds:",
        "raycast_step_estimate",
        ["VTK CPU's error: reference, rule (its RMSE; VTK CPU / ray caster)",
         "VTK GPU's error: reference, rule (its RMSE; VTK GPU / ray caster)", "rule's frames, GPU ms (CPU, GPU)"],
        lambda case: [f"×{case['raycast_step_at_vtk_error'][kind]}, {rule_step(case, kind)} "
                      f"({case['raycast_rule'][kind]['rmse_8_bit']:.4f}"
                      + ("" if case["raycast_rule"][kind]["rmse_8_bit"] <= case["rmse"][f"vtk_{kind}"]
                         else ", above the mapper's")
                      + "; "
                      + ratio_cell(case["ratios"][f"vtk_{kind}_over_raycast_by_rule"]) + ")"
                      for kind in ("cpu", "gpu")]
        + [", ".join(f"{c['frames']}, {c['gpu_ms']:.0f}" for c in
                     (case["raycast_rule"][kind]["choice"] for kind in ("cpu", "gpu")))],
        "raycast_step_estimate_over_error")
    lines += ["", "Both VTK mappers against the ray caster at the step its rule chose for VTK CPU's error (the "
              "condition the performance issue sets for every target: RMSE no worse than VTK's CPU mapper's), "
              "per round, from the rounds above:", "",
              "| volume | step (rule) | ray caster RMSE (8-bit) | VTK CPU RMSE | VTK CPU / ray caster | VTK GPU / ray caster "
              "| the rule's filter trial: sampler's filter / packed copy (fastest frames) |",
              "|---|---|---|---|---|---|---|"]
    for case in report["cases"]:
        cells = [ratio_cell(case["ratios"][key])
                 for key in ("vtk_cpu_over_raycast_by_rule", "vtk_gpu_over_raycast_by_rule_cpu")]
        rmse = case["raycast_rule"]["cpu"]["rmse_8_bit"]
        above = "" if rmse <= case["rmse"]["vtk_cpu"] else ", above VTK CPU's"
        lines.append(f"| {case['name']} | {rule_step(case, 'cpu')} | {rmse:.4f}{above} | "
                     f"{case['rmse']['vtk_cpu']:.4f} | " + " | ".join(cells) + f" | {filter_trial_cell(case, 'cpu')} |")
    return "\n".join(lines)


if __name__ == "__main__":
    main()
