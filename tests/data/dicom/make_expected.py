#!/usr/bin/env python3
"""Writes expected.json: for each pydicom test file here, the dimensions, in-plane spacing and
every voxel value as pydicom reads it (pixel_array, then RescaleSlope/Intercept), x fastest.
tests/loaders_dicom.rs compares vkdvr's DICOM loader with these numbers.

Run with pydicom and numpy installed (e.g. in the VTK venv of tests/data/vti/make_vti.py):
    python3 tests/data/dicom/make_expected.py"""

import json
import os

import pydicom
from pydicom.pixels import apply_modality_lut

HERE = os.path.dirname(os.path.abspath(__file__))
out = {}
for name in ["CT_small.dcm", "MR_small.dcm", "MR_small_implicit.dcm", "MR_small_bigendian.dcm"]:
    ds = pydicom.dcmread(os.path.join(HERE, name))
    values = apply_modality_lut(ds.pixel_array, ds).astype(float)
    rows, cols = values.shape
    out[name] = {
        "dims": [cols, rows, 1],
        # vkdvr's x spacing is PixelSpacing's column spacing (its second value).
        "spacing": [float(ds.PixelSpacing[1]), float(ds.PixelSpacing[0])],
        # One slice: its depth is SliceThickness.
        "depth": float(ds.SliceThickness),
        "values": [v if v != int(v) else int(v) for v in values.reshape(-1).tolist()],
    }
with open(os.path.join(HERE, "expected.json"), "w") as f:
    json.dump(out, f, separators=(",", ":"))
    f.write("\n")
print({k: (v["dims"], v["spacing"], min(v["values"]), max(v["values"])) for k, v in out.items()})
