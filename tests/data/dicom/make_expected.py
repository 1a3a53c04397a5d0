#!/usr/bin/env python3
"""Writes expected.json: for each DICOM test file here, the transfer syntax, dimensions,
in-plane spacing and every voxel value as pydicom reads it (pixel_array, then
RescaleSlope/Intercept), x fastest. tests/loaders_dicom.rs compares vkdvr's DICOM loader with
these numbers.

A compressed file whose decoded values equal an earlier file's (all the lossless ones) says
`"values_of": "that file"` instead of repeating them; the equality is checked here, on
pydicom's decoding of the compressed file. A lossy file gives `"tolerance"`: how far a
conforming decoder may differ (JPEG baseline: 1, see README.md).

Run with pydicom, numpy and decoders for the compressed files installed (pylibjpeg with
pylibjpeg-libjpeg for JPEG lossless and JPEG-LS, pylibjpeg-openjpeg for JPEG 2000, pillow for
JPEG baseline):
    python3 -m venv /tmp/dcm && /tmp/dcm/bin/pip install pydicom numpy pylibjpeg pylibjpeg-libjpeg pylibjpeg-openjpeg pillow
    /tmp/dcm/bin/python tests/data/dicom/make_expected.py"""

import json
import os

import numpy as np
import pydicom
from pydicom.pixels import apply_modality_lut, pixel_array

HERE = os.path.dirname(os.path.abspath(__file__))
# (file, decoding plugin or None for pydicom's choice, tolerance for lossy files)
FILES = [
    ("CT_small.dcm", None, 0),
    ("MR_small.dcm", None, 0),
    ("MR_small_implicit.dcm", None, 0),
    ("MR_small_bigendian.dcm", None, 0),
    ("MR_small_8bit.dcm", None, 0),
    ("MR_small_deflate.dcm", None, 0),
    ("MR_small_RLE.dcm", "pydicom", 0),
    ("CT_small_RLE.dcm", "pydicom", 0),
    ("MR_small_8bit_RLE.dcm", "pydicom", 0),
    ("MR_small_jpeg_lossless.dcm", "pylibjpeg", 0),
    ("CT_small_jpeg_lossless.dcm", "pylibjpeg", 0),
    # libjpeg-turbo's decoder (Pillow); GDCM's libjpeg decodes the same values here.
    ("MR_small_8bit_jpeg_baseline.dcm", "pillow", 1),
    # JPEG-LS through Thomas Richter's libjpeg (pylibjpeg); GDCM's CharLS wrote the copies.
    # Near-lossless decoding is exact too: T.87 defines the decoder's output to the bit.
    ("MR_small_jpeg_ls_lossless.dcm", "pylibjpeg", 0),
    ("CT_small_jpeg_ls_lossless.dcm", "pylibjpeg", 0),
    ("MR_small_8bit_jpeg_ls_lossless.dcm", "pylibjpeg", 0),
    ("CT_small_jpeg_ls_near3.dcm", "pylibjpeg", 0),
    ("JPEGLSNearLossless_08.dcm", "pylibjpeg", 0),
    ("JPEGLSNearLossless_16.dcm", "pylibjpeg", 0),
    ("jls_noise12.dcm", "pylibjpeg", 0),
    ("jls_noise12_near2.dcm", "pylibjpeg", 0),
    ("jls_runs8.dcm", "pylibjpeg", 0),
    ("jls_runs8_near2.dcm", "pylibjpeg", 0),
    ("jls_column16.dcm", "pylibjpeg", 0),
    ("jls_column16_near2.dcm", "pylibjpeg", 0),
    ("jls_bs12_near6.dcm", "pylibjpeg", 0),
    ("jls_bs12_signed_near5.dcm", "pylibjpeg", 0),
    # JPEG 2000 through OpenJPEG (pylibjpeg-openjpeg). The lossy file's 9/7 wavelet is
    # computed in floating point, so two builds of one decoder may round a value apart: 1.
    ("MR_small_jp2klossless.dcm", "pylibjpeg", 0),
    ("CT_small_j2k_lossless.dcm", "pylibjpeg", 0),
    ("MR_small_8bit_j2k_reversible.dcm", "pylibjpeg", 0),
    ("CT_small_j2k_lossy.dcm", "pylibjpeg", 1),
    ("CT_small_j2k_sign_mismatch.dcm", "pylibjpeg", 0),
]
# Near-lossless copies and the lossless file they were made from, with the NEAR they were
# written with: every value lies within NEAR of the source (checked here and by the test).
NEAR = {
    "CT_small_jpeg_ls_near3.dcm": ("CT_small.dcm", 3),
    "jls_noise12_near2.dcm": ("jls_noise12.dcm", 2),
    "jls_runs8_near2.dcm": ("jls_runs8.dcm", 2),
    "jls_column16_near2.dcm": ("jls_column16.dcm", 2),
}

out = {}
decoded = {}


def decoded_or_same(name):
    return decoded[out[name].get("values_of", name)]


for name, plugin, tolerance in FILES:
    ds = pydicom.dcmread(os.path.join(HERE, name))
    array = pixel_array(ds, decoding_plugin=plugin) if plugin else ds.pixel_array
    values = apply_modality_lut(array, ds).astype(float)
    rows, cols = values.shape
    entry = {
        "transfer_syntax": str(ds.file_meta.TransferSyntaxUID),
        "dims": [cols, rows, 1],
        # vkdvr's x spacing is PixelSpacing's column spacing (its second value).
        # vkdvr assumes 1 x 1 without PixelSpacing, and a depth of 1 without either below.
        "spacing": [float(ds.PixelSpacing[1]), float(ds.PixelSpacing[0])] if "PixelSpacing" in ds else [1.0, 1.0],
        # One slice: its depth is SpacingBetweenSlices, else SliceThickness (GDCM's JPEG copies
        # carry a SpacingBetweenSlices of 1 that GDCM adds).
        "depth": float(ds.get("SpacingBetweenSlices") or ds.get("SliceThickness") or 1),
    }
    same = next((k for k, v in decoded.items() if v.shape == values.shape and np.array_equal(v, values)), None)
    if same is not None and tolerance == 0:
        entry["values_of"] = same
    else:
        entry["values"] = [v if v != int(v) else int(v) for v in values.reshape(-1).tolist()]
        decoded[name] = values
    if tolerance:
        entry["tolerance"] = tolerance
    if name in NEAR:
        source, near = NEAR[name]
        difference = np.abs(values - decoded_or_same(source)).max()
        assert 0 < difference <= near, (name, difference)
        entry["within"] = {"of": source, "near": near}
    out[name] = entry
with open(os.path.join(HERE, "expected.json"), "w") as f:
    json.dump(out, f, separators=(",", ":"))
    f.write("\n")
for k, v in out.items():
    print(k, v["transfer_syntax"], v["dims"], v.get("values_of", ""), v.get("tolerance", ""))
