#!/usr/bin/env python3
"""Writes the compressed test files here from pydicom's MR_small.dcm and CT_small.dcm (see
README.md): deflate and RLE with pydicom's own encoders, JPEG lossless, JPEG baseline,
JPEG-LS and lossless JPEG 2000 with GDCM's, the other JPEG 2000 files with pylibjpeg-openjpeg. Run once; the files are committed and the Rust tests need no Python.

Needs pydicom, numpy, python-gdcm and pylibjpeg with pylibjpeg-openjpeg, e.g.
    python3 -m venv /tmp/dcm && /tmp/dcm/bin/pip install pydicom numpy python-gdcm pylibjpeg pylibjpeg-openjpeg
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


def gdcm_transcode(src, dst, syntax, near=None):
    import gdcm

    syntax = getattr(gdcm.TransferSyntax, syntax)
    reader = gdcm.ImageReader()
    reader.SetFileName(path(src))
    if not reader.Read():
        raise SystemExit(f"gdcm cannot read {src}")
    change = gdcm.ImageChangeTransferSyntax()
    change.SetTransferSyntax(gdcm.TransferSyntax(syntax))
    if near is not None:
        # JPEG-LS near-lossless: every value within `near` of the original.
        codec = gdcm.JPEGLSCodec()
        codec.SetLossless(False)
        codec.SetLossyError(near)
        change.SetUserCodec(codec)
    change.SetInput(reader.GetImage())
    if not change.Change():
        raise SystemExit(f"gdcm cannot transcode {src}")
    writer = gdcm.ImageWriter()
    writer.SetFileName(path(dst))
    writer.SetFile(reader.GetFile())
    writer.SetImage(change.GetOutput())
    if not writer.Write():
        raise SystemExit(f"gdcm cannot write {dst}")


def synthetic(name, values, signed=False, bits_stored=None):
    """An explicit VR little endian copy of MR_small holding `values` (rows x columns)."""
    ds = pydicom.dcmread(path("MR_small.dcm"))
    bits = values.dtype.itemsize * 8
    ds.Rows, ds.Columns = values.shape
    ds.BitsAllocated, ds.BitsStored, ds.HighBit = bits, bits_stored or bits, (bits_stored or bits) - 1
    ds.PixelRepresentation = int(signed)
    for keyword in ["SmallestImagePixelValue", "LargestImagePixelValue", "WindowCenter", "WindowWidth"]:
        if keyword in ds:
            delattr(ds, keyword)
    ds.PixelData = values.tobytes()
    ds.file_meta.TransferSyntaxUID = ExplicitVRLittleEndian
    ds.save_as(path(name), enforce_file_format=True)


if sys.argv[1:] == ["--jpeg-ls"]:
    # JPEG-LS (T.87) through GDCM's CharLS: lossless and near-lossless copies of the real images,
    # and synthetic images that reach the decoder's corners: 12-bit noise (regular mode, the
    # escape code), long constant runs across lines of odd width (run mode, run indices up to
    # the end of the J table), a one-column image, and near-lossless on each.
    gdcm_transcode("CT_small.dcm", "CT_small_jpeg_ls_lossless.dcm", "JPEGLSLossless")
    gdcm_transcode("MR_small_8bit.dcm", "MR_small_8bit_jpeg_ls_lossless.dcm", "JPEGLSLossless")
    gdcm_transcode("CT_small.dcm", "CT_small_jpeg_ls_near3.dcm", "JPEGLSNearLossless", near=3)
    rng = np.random.default_rng(14495)
    noise = rng.integers(0, 4096, size=(37, 53), dtype=np.uint16)
    noise[10:20, 5:45] = 1000  # a flat patch inside the noise: runs interrupted by noise
    synthetic("jls_noise12_src.dcm", noise, bits_stored=12)
    flat = np.full((9, 1000), 77, dtype=np.uint8)
    flat[4, 600] = 200  # one run interruption deep into a long run
    flat[7, :] = np.arange(1000) % 256
    synthetic("jls_runs8_src.dcm", flat)
    column = (np.arange(300, dtype=np.int16).reshape(300, 1) * 37 % 2000 - 1000).astype(np.int16)
    synthetic("jls_column16_src.dcm", column, signed=True)
    # Lines long enough for the run index to reach the end of the J table (runs of 2^15); the
    # test writes the same image in Rust and compares.
    # Zero, like the line above the first, so run mode starts at once; interruptions deep in a
    # run, at a line's last sample, and a step.
    wide = np.zeros((4, 40000), dtype=np.uint8)
    wide[1, 35000] = 5
    wide[2, 39999] = 9
    wide[3, 39990:] = 3
    synthetic("jls_wide8_src.dcm", wide)
    gdcm_transcode("jls_wide8_src.dcm", "jls_wide8.dcm", "JPEGLSLossless")
    os.remove(path("jls_wide8_src.dcm"))
    # 12 bits stored in 16 (GDCM's CharLS codes P = 16): near-lossless values may lie up to NEAR
    # beyond BitsStored's range, unsigned and signed.
    edge = (np.arange(50 * 99).reshape(50, 99) * 811 % 4096).astype(np.uint16)
    edge[::7] = 4095
    synthetic("jls_bs12_src.dcm", edge, bits_stored=12)
    gdcm_transcode("jls_bs12_src.dcm", "jls_bs12_near6.dcm", "JPEGLSNearLossless", near=6)
    os.remove(path("jls_bs12_src.dcm"))
    signed = (edge.astype(np.int32) - 2048).astype(np.int16)
    signed[1::7] = -2048
    synthetic("jls_bs12s_src.dcm", signed, signed=True, bits_stored=12)
    gdcm_transcode("jls_bs12s_src.dcm", "jls_bs12_signed_near5.dcm", "JPEGLSNearLossless", near=5)
    os.remove(path("jls_bs12s_src.dcm"))
    for src in ["jls_noise12", "jls_runs8", "jls_column16"]:
        gdcm_transcode(f"{src}_src.dcm", f"{src}.dcm", "JPEGLSLossless")
        gdcm_transcode(f"{src}_src.dcm", f"{src}_near2.dcm", "JPEGLSNearLossless", near=2)
        os.remove(path(f"{src}_src.dcm"))
    sys.exit(0)

if sys.argv[1:] == ["--jpeg-2000"]:
    # JPEG 2000: a lossless copy by GDCM (its OpenJPEG), and through pylibjpeg-openjpeg (also
    # OpenJPEG) a lossy one (9/7 wavelet, 10:1) and a reversible one under the syntax that
    # allows either (.4.91).
    from pydicom.uid import JPEG2000

    gdcm_transcode("CT_small.dcm", "CT_small_j2k_lossless.dcm", "JPEG2000Lossless")
    ds = pydicom.dcmread(path("CT_small.dcm"))
    ds.compress(JPEG2000, encoding_plugin="pylibjpeg", j2k_cr=[10])
    ds.save_as(path("CT_small_j2k_lossy.dcm"), enforce_file_format=True)
    ds = pydicom.dcmread(path("MR_small_8bit.dcm"))
    ds.compress(JPEG2000, encoding_plugin="pylibjpeg", j2k_cr=[1])
    ds.save_as(path("MR_small_8bit_j2k_reversible.dcm"), enforce_file_format=True)
    # Signed 13-bit data coded as an unsigned 13-bit codestream, PixelRepresentation 1 (like
    # pydicom's J2K_pixelrep_mismatch.dcm, at a tenth of its size): the codestream's sign
    # disagrees with the file's, and the 13 bits read as DICOM says.
    import openjpeg
    from pydicom.encaps import encapsulate
    from pydicom.uid import JPEG2000Lossless

    ds = pydicom.dcmread(path("CT_small.dcm"))
    values = ds.pixel_array.astype(np.int32) - 1500  # -1372 .. 691
    code = openjpeg.encode(
        (values & 0x1FFF).astype(np.uint16), bits_stored=13, photometric_interpretation=2, use_mct=False
    )
    ds.BitsStored, ds.HighBit = 13, 12
    ds.PixelData = encapsulate([bytes(code)])
    ds["PixelData"].VR = "OB"
    ds["PixelData"].is_undefined_length = True
    ds.file_meta.TransferSyntaxUID = JPEG2000Lossless
    ds.save_as(path("CT_small_j2k_sign_mismatch.dcm"), enforce_file_format=True)
    sys.exit(0)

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
subprocess.run([sys.executable, os.path.abspath(__file__), "--jpeg-ls"], check=True)
subprocess.run([sys.executable, os.path.abspath(__file__), "--jpeg-2000"], check=True)

for name in sorted(os.listdir(HERE)):
    if name.endswith(".dcm"):
        d = pydicom.dcmread(path(name))
        print(f"{name}: {d.file_meta.TransferSyntaxUID.name}, {os.path.getsize(path(name))} bytes")
