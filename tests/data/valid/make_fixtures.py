#!/usr/bin/env python3
"""Writes tiny valid volumes (4x3x2 voxels, spacing 0.5 1 2) in every format next to this script,
for tests/loaders.rs (`committed_fixtures_load`) and as fuzzing seeds. Voxel i (x fastest) holds:
  uint8 10*i, int16 100*i - 1000, uint16 1000*i, float32 0.25*i - 2, float64 i/3.
Deterministic (gzip mtime 0). Run: python3 tests/data/valid/make_fixtures.py"""

import gzip
import os
import struct
import zlib

HERE = os.path.dirname(os.path.abspath(__file__))
N = 24
VALUES = {
    "B": [10 * i for i in range(N)],
    "h": [100 * i - 1000 for i in range(N)],
    "H": [1000 * i for i in range(N)],
    "f": [0.25 * i - 2 for i in range(N)],
    "d": [i / 3 for i in range(N)],
}


def pack(code, order):
    return struct.pack(order + str(N) + code, *VALUES[code])


def write(name, data):
    with open(os.path.join(HERE, name), "wb") as f:
        f.write(data.encode() if isinstance(data, str) else data)


def nrrd(type_, endian, encoding, extra=""):
    return (f"NRRD0004\n# tiny fixture\ntype: {type_}\ndimension: 3\nsizes: 4 3 2\nspacings: 0.5 1 2\n"
            f"endian: {endian}\nencoding: {encoding}\n{extra}")


write("tiny_u8.nrrd", nrrd("uchar", "little", "raw").encode() + b"\n" + pack("B", "<"))
write("tiny_i16_gzip.nrrd", nrrd("short", "big", "gzip").encode() + b"\n" + gzip.compress(pack("h", ">"), mtime=0))
write("tiny_f32.raw", pack("f", "<"))
write("tiny_f32.nhdr", nrrd("float", "little", "raw", "data file: tiny_f32.raw\n"))


def meta(element, msb, extra=""):
    return (f"ObjectType = Image\nNDims = 3\nDimSize = 4 3 2\nElementSpacing = 0.5 1 2\nElementType = {element}\n"
            f"BinaryData = True\nBinaryDataByteOrderMSB = {msb}\n{extra}")


write("tiny_u16.mha", meta("MET_USHORT", "True", "ElementDataFile = LOCAL\n").encode() + pack("H", ">"))
z = zlib.compress(pack("h", "<"))
write("tiny_i16_zlib.mha",
      meta("MET_SHORT", "False", f"CompressedData = True\nCompressedDataSize = {len(z)}\nElementDataFile = LOCAL\n")
      .encode() + z)
write("tiny_f64.raw", pack("d", "<"))
write("tiny_f64.mhd", meta("MET_DOUBLE", "False", "ElementDataFile = tiny_f64.raw\n"))


def nifti(datatype, bitpix, order, slope=0.0, inter=0.0):
    h = bytearray(352)
    struct.pack_into(order + "i", h, 0, 348)
    struct.pack_into(order + "8h", h, 40, 3, 4, 3, 2, 1, 1, 1, 1)
    struct.pack_into(order + "hh", h, 70, datatype, bitpix)
    struct.pack_into(order + "8f", h, 76, 1, 0.5, 1, 2, 0, 0, 0, 0)
    struct.pack_into(order + "fff", h, 108, 352, slope, inter)
    h[123] = 2
    struct.pack_into(order + "hh", h, 252, 1, 1)
    struct.pack_into(order + "12f", h, 280, 0.5, 0, 0, 0, 0, 1, 0, 0, 0, 0, 2, 0)
    h[344:348] = b"n+1\0"
    return bytes(h)


write("tiny_i16.nii", nifti(4, 16, "<") + pack("h", "<"))
write("tiny_u16_be.nii.gz", gzip.compress(nifti(512, 16, ">") + pack("H", ">"), mtime=0))
# uint8 10*i stored, scaled by 0.5 and -3: values 5*i - 3 as f32.
write("tiny_u8_scaled.nii", nifti(2, 8, "<", slope=0.5, inter=-3.0) + pack("B", "<"))

write("tf_object.json", '{"name": "fixture", "unit_distance": 2.0,\n "points": [[0, 0,0,0, 0], [100, 1,0.5,0.25, 0.5], [240, 1,1,1, 1]]}\n')
write("tf_extinction.json", '{"extinction": [[-1000, 0,0,0, 0], [0, 1,1,1, 3], [1300, 1,1,1, "inf"]]}\n')
write("tf_paraview.json", '''[
  {
    "ColorSpace" : "RGB",
    "Creator" : "vkdvr test fixture, in the form ParaView's Export Presets writes",
    "Name" : "ct-bone-paraview",
    "NanColor" : [ 1, 1, 0 ],
    "RGBPoints" : [ -1000, 0, 0, 0, 150, 0.9, 0.6, 0.4, 1500, 1, 1, 0.9 ],
    "Points" : [ -1000, 0, 0.5, 0, 150, 0, 0.5, 0, 400, 0.3, 0.5, 0, 1500, 0.9, 0.5, 0 ]
  }
]
''')
print("written")
