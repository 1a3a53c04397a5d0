#!/usr/bin/env python3
"""Writes the small .vti files next to this script with VTK's own vtkXMLImageDataWriter, and
expected.json with what each holds (extent, origin, spacing, type, and every value, x fastest),
so tests/loaders_vti.rs can check vkdvr's reader against VTK's writer in every format.

Run with VTK and numpy installed, e.g.:
    python3 -m venv /tmp/vtkvenv && /tmp/vtkvenv/bin/pip install vtk numpy
    /tmp/vtkvenv/bin/python tests/data/vti/make_vti.py
(the files are committed; the tests need no Python)."""

import json
import os

import numpy as np
import vtk
from vtk.util import numpy_support

HERE = os.path.dirname(os.path.abspath(__file__))
EXTENT = (2, 5, 0, 2, 1, 2)  # 4 x 3 x 2 points, not starting at 0
DIMS = (4, 3, 2)
ORIGIN = (1.5, -2.0, 0.25)
SPACING = (0.5, 0.75, 2.0)
N = DIMS[0] * DIMS[1] * DIMS[2]

VTK_TYPES = {
    "Int8": (np.int8, vtk.VTK_SIGNED_CHAR),
    "UInt8": (np.uint8, vtk.VTK_UNSIGNED_CHAR),
    "Int16": (np.int16, vtk.VTK_SHORT),
    "UInt16": (np.uint16, vtk.VTK_UNSIGNED_SHORT),
    "Int32": (np.int32, vtk.VTK_INT),
    "UInt32": (np.uint32, vtk.VTK_UNSIGNED_INT),
    "Float32": (np.float32, vtk.VTK_FLOAT),
    "Float64": (np.float64, vtk.VTK_DOUBLE),
}


def values(kind, seed):
    """N values spanning the type (extremes included for the integers)."""
    dtype = VTK_TYPES[kind][0]
    rng = np.random.default_rng(seed)
    if np.issubdtype(dtype, np.integer):
        info = np.iinfo(dtype)
        v = rng.integers(info.min, info.max, size=N, endpoint=True, dtype=np.int64)
        v[0], v[1] = info.min, info.max
        return v.astype(dtype)
    v = rng.normal(0.0, 1000.0, size=N).astype(dtype)
    v[0] = -0.0
    return v


def image(arrays, active=None):
    img = vtk.vtkImageData()
    img.SetExtent(*EXTENT)
    img.SetOrigin(*ORIGIN)
    img.SetSpacing(*SPACING)
    for name, kind, v in arrays:
        a = numpy_support.numpy_to_vtk(v, deep=True, array_type=VTK_TYPES[kind][1])
        a.SetName(name)
        img.GetPointData().AddArray(a)
    if active:
        img.GetPointData().SetActiveScalars(active)
    return img


expected = {}


def write(name, arrays, mode, active=None, compress=False, header64=False, big=False, block=None):
    w = vtk.vtkXMLImageDataWriter()
    w.SetFileName(os.path.join(HERE, name))
    w.SetInputData(image(arrays, active))
    {"ascii": w.SetDataModeToAscii, "binary": w.SetDataModeToBinary, "appended": w.SetDataModeToAppended}[mode]()
    if compress:
        w.SetCompressorTypeToZLib()
    else:
        w.SetCompressorTypeToNone()
    if header64:
        w.SetHeaderTypeToUInt64()
    else:
        w.SetHeaderTypeToUInt32()
    if big:
        w.SetByteOrderToBigEndian()
    if block:
        w.SetBlockSize(block)
    return w


def finish(w, name, arrays, used):
    assert w.Write() == 1, name
    chosen = [a for a in arrays if a[0] == used][0]
    expected[name] = {
        "dims": list(DIMS),
        "origin": list(ORIGIN),
        "spacing": list(SPACING),
        "type": chosen[1],
        "array": used,
        "values": [float(x) for x in chosen[2].tolist()],
    }


def case(name, kind, mode, seed, raw=True, **kw):
    arrays = [("values", kind, values(kind, seed))]
    w = write(name, arrays, mode, **kw)
    if mode == "appended":
        if raw:
            w.EncodeAppendedDataOff()
        else:
            w.EncodeAppendedDataOn()
    finish(w, name, arrays, "values")


case("ascii_uint8.vti", "UInt8", "ascii", 1)
case("ascii_float32.vti", "Float32", "ascii", 2)
case("binary_int16.vti", "Int16", "binary", 3)
case("binary_uint16_header64.vti", "UInt16", "binary", 4, header64=True)
case("binary_zlib_float32.vti", "Float32", "binary", 5, compress=True)
case("appended_raw_uint16.vti", "UInt16", "appended", 6)
case("appended_raw_int16_bigendian.vti", "Int16", "appended", 7, big=True)
case("appended_base64_float32.vti", "Float32", "appended", 8, raw=False)
case("appended_zlib_int16.vti", "Int16", "appended", 9, compress=True)
case("appended_zlib_blocks_uint16.vti", "UInt16", "appended", 10, compress=True, header64=True, block=16)
case("appended_base64_zlib_uint8.vti", "UInt8", "appended", 11, raw=False, compress=True, block=8)
case("binary_int8.vti", "Int8", "binary", 12)
case("binary_int32.vti", "Int32", "binary", 13)
case("appended_raw_float64.vti", "Float64", "appended", 14)

# Two arrays: the active scalars are the second one.
arrays = [("first", "UInt8", values("UInt8", 20)), ("density", "Float32", values("Float32", 21))]
w = write("two_arrays_active_second.vti", arrays, "appended", active="density")
w.EncodeAppendedDataOff()
finish(w, "two_arrays_active_second.vti", arrays, "density")

with open(os.path.join(HERE, "expected.json"), "w") as f:
    json.dump(expected, f, indent=1)
    f.write("\n")
print(f"{len(expected)} files, VTK {vtk.vtkVersion.GetVTKVersion()}")
