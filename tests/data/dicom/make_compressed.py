#!/usr/bin/env python3
"""Writes the compressed test files here from pydicom's MR_small.dcm and CT_small.dcm (see
README.md): deflate and RLE with pydicom's own encoders, JPEG lossless and JPEG baseline with
GDCM's. Run once; the files are committed and the Rust tests need no Python.

Needs pydicom, numpy and python-gdcm, e.g.
    python3 -m venv /tmp/dcm && /tmp/dcm/bin/pip install pydicom numpy python-gdcm
    /tmp/dcm/bin/python tests/data/dicom/make_compressed.py"""

import os
import subprocess
import sys

import numpy as np
import pydicom
from pydicom.uid import DeflatedExplicitVRLittleEndian, ExplicitVRLittleEndian, RLELossless

HERE = os.path.dirname(os.path.abspath(__file__))


def path(name):
    return os.path.join(HERE, name)


def gdcm_transcode(src, dst, syntax):
    import gdcm

    syntax = getattr(gdcm.TransferSyntax, syntax)
    reader = gdcm.ImageReader()
    reader.SetFileName(path(src))
    if not reader.Read():
        raise SystemExit(f"gdcm cannot read {src}")
    change = gdcm.ImageChangeTransferSyntax()
    change.SetTransferSyntax(gdcm.TransferSyntax(syntax))
    change.SetInput(reader.GetImage())
    if not change.Change():
        raise SystemExit(f"gdcm cannot transcode {src}")
    writer = gdcm.ImageWriter()
    writer.SetFileName(path(dst))
    writer.SetFile(reader.GetFile())
    writer.SetImage(change.GetOutput())
    if not writer.Write():
        raise SystemExit(f"gdcm cannot write {dst}")


if sys.argv[1:] == ["--gdcm"]:
    # JPEG lossless (process 14, selection value 1) and JPEG baseline (8-bit, lossy), GDCM's
    # encoder, in a process of its own: GDCM's bundled zlib and Python's do not share one.
    gdcm_transcode("MR_small.dcm", "MR_small_jpeg_lossless.dcm", "JPEGLosslessProcess14_1")
    gdcm_transcode("CT_small.dcm", "CT_small_jpeg_lossless.dcm", "JPEGLosslessProcess14_1")
    gdcm_transcode("MR_small_8bit.dcm", "MR_small_8bit_jpeg_baseline.dcm", "JPEGBaselineProcess1")
    sys.exit(0)

# Deflated explicit VR little endian: the data set after the meta group is one deflate stream.
ds = pydicom.dcmread(path("MR_small.dcm"))
ds.file_meta.TransferSyntaxUID = DeflatedExplicitVRLittleEndian
ds.save_as(path("MR_small_deflate.dcm"), enforce_file_format=True)

# RLE lossless, signed 16-bit (two segments), pydicom's encoder.
ds = pydicom.dcmread(path("CT_small.dcm"))
ds.compress(RLELossless, encoding_plugin="pydicom")
ds.save_as(path("CT_small_RLE.dcm"), enforce_file_format=True)

# An 8-bit unsigned copy of MR_small (values scaled to 0..255), the source of the 8-bit cases.
ds = pydicom.dcmread(path("MR_small.dcm"))
values = ds.pixel_array.astype(np.int64)
scaled = ((values - values.min()) * 255 // (values.max() - values.min())).astype(np.uint8)
ds.BitsAllocated, ds.BitsStored, ds.HighBit, ds.PixelRepresentation = 8, 8, 7, 0
for keyword in ["SmallestImagePixelValue", "LargestImagePixelValue", "WindowCenter", "WindowWidth"]:
    if keyword in ds:
        delattr(ds, keyword)
ds.PixelData = scaled.tobytes()
ds.file_meta.TransferSyntaxUID = ExplicitVRLittleEndian
ds.save_as(path("MR_small_8bit.dcm"), enforce_file_format=True)
ds.compress(RLELossless, encoding_plugin="pydicom")
ds.save_as(path("MR_small_8bit_RLE.dcm"), enforce_file_format=True)

subprocess.run([sys.executable, os.path.abspath(__file__), "--gdcm"], check=True)

for name in sorted(os.listdir(HERE)):
    if name.endswith(".dcm"):
        d = pydicom.dcmread(path(name))
        print(f"{name}: {d.file_meta.TransferSyntaxUID.name}, {os.path.getsize(path(name))} bytes")
