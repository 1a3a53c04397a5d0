#!/usr/bin/env python3
"""Writes the malformed-volume corpus next to this script, and cases.tsv listing, for each file,
the phrases its load error must contain. Deterministic (gzip mtime 0, fixed-seed noise).

Run: python3 tests/data/malformed/make_corpus.py  (then commit the files). tests/loaders_malformed.rs
loads every case and checks its error; no Python is needed to run the tests."""

import gzip
import os
import random
import struct
import zlib

HERE = os.path.dirname(os.path.abspath(__file__))
rng = random.Random(1234)
cases = []  # (file, [phrases]) ; phrases None = a helper data file


def write(name, data, *phrases):
    if isinstance(data, str):
        data = data.encode()
    with open(os.path.join(HERE, name), "wb") as f:
        f.write(data)
    cases.append((name, list(phrases) if phrases else None))


def noise(n):
    return bytes(rng.randrange(256) for _ in range(n))


# ---------------------------------------------------------------- NRRD
def nrrd(fields, extra="", magic="NRRD0004"):
    return f"{magic}\n" + "".join(f"{k}: {v}\n" for k, v in fields) + extra


U8 = [("type", "uint8"), ("dimension", "3"), ("sizes", "4 4 4"), ("encoding", "raw")]


def with_(base, **kw):
    out = []
    for k, v in base:
        key = k.replace(" ", "_")
        if key in kw:
            if kw[key] is not None:
                out.append((k, kw.pop(key)))
            else:
                kw.pop(key)
        else:
            out.append((k, v))
    out += [(k.replace("_", " "), v) for k, v in kw.items()]
    return out


write("nrrd_truncated.nrrd", nrrd(U8) + "\n" + "x" * 10, "truncated", "expected 64 bytes", "found 10")
write("nrrd_size_mismatch.nrrd", nrrd(U8) + "\n" + "x" * 100, "header/size mismatch", "expected 64 bytes", "found 100")
write("nrrd_unknown_encoding.nrrd", nrrd(with_(U8, encoding="zip")) + "\n" + "x" * 64, "unknown encoding `zip`")
write("nrrd_unsupported_encoding.nrrd", nrrd(with_(U8, encoding="bzip2")) + "\n", "encoding `bzip2` is not supported")
write("nrrd_unknown_type.nrrd", nrrd(with_(U8, type="complex")) + "\n", "unknown type `complex`")
write("nrrd_block_type.nrrd", nrrd(with_(U8, type="block")) + "\n", "type `block` is not supported")
write("nrrd_missing_data_file.nhdr", nrrd(with_(U8, data_file="nowhere.raw")), "nowhere.raw", "cannot be opened")
write("nrrd_garbage.nrrd", noise(300), "not a NRRD file", "wrong magic")
write("nrrd_wrong_magic.nrrd", nrrd(U8, magic="NRRX0004") + "\n", "wrong magic")
write("nrrd_bad_version.nrrd", nrrd(U8, magic="NRRD0009") + "\n", "unsupported NRRD version 9")
write("nrrd_absurd_dims.nhdr", nrrd(with_(U8, sizes="100000 100000 100000", data_file="x.raw")),
      "dimension 100000 exceeds the largest accepted")
write("nrrd_absurd_total.nhdr", nrrd(with_(U8, sizes="65536 65536 65536", data_file="x.raw")),
      "voxels exceed the largest accepted count")
write("nrrd_zero_spacing.nrrd", nrrd(U8 + [("spacings", "1 0 1")]) + "\n", "spacing along axis 1 is 0")
write("nrrd_negative_spacing.nrrd", nrrd(U8 + [("spacings", "1 1 -2")]) + "\n", "spacing along axis 2 is -2")
write("nrrd_nan_spacing.nrrd", nrrd(U8 + [("spacings", "nan 1 1")]) + "\n", "spacing along axis 0 is NaN")
write("nrrd_non_utf8.nrrd", nrrd(U8).encode() + b"content: caf\xe9\n\n" + bytes(64), "not valid UTF-8")
write("nrrd_duplicate_field.nrrd", nrrd(U8 + [("sizes", "4 4 4")]) + "\n", "duplicate field", "`sizes`")
write("nrrd_missing_sizes.nrrd", nrrd(with_(U8, sizes=None)) + "\n", "missing required field `sizes`")
write("nrrd_missing_endian.nrrd", nrrd(with_(U8, type="short")) + "\n", "missing required field `endian`")
write("nrrd_sheared.nhdr",
      nrrd(U8 + [("space", "left-posterior-superior"),
                 ("space directions", "(1,0,0) (0.1,1,0) (0,0,1)"),
                 ("data file", "x.raw")]),
      "sheared grids are not supported", "84.2894°")
write("nrrd_degenerate_directions.nhdr",
      nrrd(U8 + [("space dimension", "3"), ("space directions", "(1,0,0) (2,0,0) (0,0,1)"), ("data file", "x.raw")]),
      "degenerate")
payload = gzip.compress(bytes(range(64)), mtime=0)
write("nrrd_gzip_truncated.nrrd", nrrd(with_(U8, encoding="gzip")).encode() + b"\n" + payload[:-12],
      "gzip", "truncated")
write("nrrd_gzip_bomb.nrrd", nrrd(with_(U8, encoding="gzip")).encode() + b"\n" + gzip.compress(bytes(4 << 20), mtime=0),
      "holds more than the 64 bytes")
write("nrrd_gzip_ratio.nrrd", nrrd(with_(U8, encoding="gzip", sizes="2048 2048 1024")).encode() + b"\n" + payload,
      "header/size mismatch", "cannot expand")
write("nrrd_gzip_garbage.nrrd", nrrd(with_(U8, encoding="gzip")).encode() + b"\n" + noise(200),
      "gzip data is corrupt")
write("nrrd_zero_size.nrrd", nrrd(with_(U8, sizes="4 0 4")) + "\n", "axis 1 has size 0")
write("nrrd_dimension_5.nrrd", nrrd(with_(U8, dimension="5", sizes="2 2 2 2 2")) + "\n", "dimension 5")
write("nrrd_dimension_4.nrrd", nrrd(with_(U8, dimension="4", sizes="3 4 4 4")) + "\n", "dimension 4",
      "first or last axis of size 1")
write("nrrd_sizes_count.nrrd", nrrd(with_(U8, sizes="4 4")) + "\n", "`sizes` has 2 entries")
write("nrrd_negative_size.nrrd", nrrd(with_(U8, sizes="4 -4 4")) + "\n", "`-4` is not a non-negative integer")
write("nrrd_float_nan.nrrd",
      nrrd(with_(U8, type="float", sizes="2 1 1", endian="little")).encode() + b"\n" + struct.pack("<2f", 1.0,
                                                                                                   float("nan")),
      "non-finite", "NaN")
write("nrrd_unknown_field.nrrd", nrrd(U8 + [("endain", "little")]) + "\n", "unknown NRRD field `endain`")
write("nrrd_no_data.nhdr", nrrd(U8), "no `data file` field and no data follows")
write("nrrd_list_short.nhdr", nrrd(with_(U8, sizes="4 4 2")) + "data file: LIST\nnrrd_data_32.raw\n",
      "LIST names 1 file(s) but the sizes need 2")
write("nrrd_data_32.raw", bytes(32))
write("nrrd_directions_and_spacings.nrrd",
      nrrd(U8 + [("spacings", "1 1 1"), ("space dimension", "3"), ("space directions", "(1,0,0) (0,1,0) (0,0,1)")])
      + "\n", "both `spacings` and `space directions`")
write("nrrd_line_skip.nhdr", nrrd(U8 + [("line skip", "5"), ("data file", "nrrd_two_lines.txt")]),
      "line skip 5", "only 2 complete lines")
write("nrrd_two_lines.txt", "one\ntwo\n")
write("nrrd_ascii_bad_value.nrrd", nrrd(with_(U8, encoding="ascii", sizes="2 2 1")) + "\n1 2 300 4\n",
      "value 2 `300` is not a valid uint8")
write("nrrd_ascii_too_few.nrrd", nrrd(with_(U8, encoding="ascii", sizes="2 2 1")) + "\n1 2 3\n",
      "truncated", "found 3")
write("nrrd_ascii_too_many.nrrd", nrrd(with_(U8, encoding="ascii", sizes="2 2 1")) + "\n1 2 3 4 5\n",
      "more than the 4 text values")
write("nrrd_byte_skip_negative.nrrd", nrrd(U8 + [("byte skip", "-5")]) + "\n", "byte skip -5")
write("nrrd_byte_skip_gzip_end.nrrd", nrrd(with_(U8, encoding="gzip") + [("byte skip", "-1")]) + "\n",
      "byte skip -1 is only allowed with raw encoding")
write("nrrd_bad_line.nrrd", nrrd(U8) + "this is not a field\n\n", "line 6", "is not `field: value`")
write("nrrd_int32_truncated.nhdr",
      nrrd(with_(U8, type="int32", endian="big", data_file="nrrd_data_32.raw")), "truncated",
      "expected 256 bytes", "found 32")

# ---------------------------------------------------------------- MetaImage
def mha(pairs, data=b"", datafile="LOCAL"):
    text = "".join(f"{k} = {v}\n" for k, v in pairs) + f"ElementDataFile = {datafile}\n"
    return text.encode() + data


M8 = [("ObjectType", "Image"), ("NDims", "3"), ("DimSize", "4 4 4"), ("ElementType", "MET_UCHAR")]

write("mha_truncated.mha", mha(M8, bytes(20)), "truncated", "expected 64 bytes", "found 20")
write("mha_size_mismatch.mha", mha(M8, bytes(70)), "header/size mismatch", "expected 64 bytes", "found 70")
write("mha_unknown_type.mha", mha(with_(M8, ElementType="MET_HALF"), bytes(64)), "unknown ElementType `MET_HALF`")
write("mha_array_type.mha", mha(with_(M8, ElementType="MET_FLOAT_ARRAY"), bytes(64)), "is not supported")
write("mhd_missing_data.mhd", mha(M8, datafile="absent.raw"), "absent.raw", "cannot be opened")
write("mha_garbage.mha", b"\x00\x01\x02" + noise(200), "not a MetaImage header")
write("mha_absurd_dims.mha", mha(with_(M8, DimSize="100000 100000 100000")), "exceeds the largest accepted")
write("mha_negative_spacing.mha", mha(M8 + [("ElementSpacing", "1 -1 1")], bytes(64)), "spacing along axis 1 is -1")
write("mha_nan_spacing.mha", mha(M8 + [("ElementSpacing", "1 1 nan")], bytes(64)), "spacing along axis 2 is NaN")
write("mha_non_utf8.mha", b"ObjectType = Image\nComment = \xff\xfe\n" + mha(M8[1:], bytes(64)), "not valid UTF-8")
write("mha_duplicate.mha", mha(M8 + [("DimSize", "4 4 4")], bytes(64)), "duplicate key", "`DimSize`")
write("mha_missing_dimsize.mha", mha(with_(M8, DimSize=None), bytes(64)), "missing required key `DimSize`")
write("mha_no_datafile.mha", "".join(f"{k} = {v}\n" for k, v in M8), "missing required key `ElementDataFile`")
write("mha_sheared.mha", mha(M8 + [("TransformMatrix", "1 0 0 0.1 1 0 0 0 1")], bytes(64)),
      "sheared grids are not supported")
write("mha_zlib_garbage.mha", mha(M8 + [("CompressedData", "True")], noise(100)), "zlib data is corrupt")
write("mha_zlib_bomb.mha", mha(M8 + [("CompressedData", "True")], zlib.compress(bytes(1 << 20))),
      "holds more than the 64 bytes")
write("mha_channels.mha", mha(M8 + [("ElementNumberOfChannels", "3")], bytes(192)), "ElementNumberOfChannels is 3")
write("mha_object_type.mha", mha(with_(M8, ObjectType="Tube"), bytes(64)), "only `Image`")
write("mha_bad_bool.mha", mha(M8 + [("BinaryDataByteOrderMSB", "perhaps")], bytes(64)), "neither True nor False")
write("mha_ndims_mismatch.mha", mha(with_(M8, NDims="2"), bytes(64)), "DimSize has 3 entries but NDims is 2")
write("mha_compressed_size.mha",
      mha(M8 + [("CompressedData", "True"), ("CompressedDataSize", "9999")], zlib.compress(bytes(64))),
      "9999 bytes of compressed data")

# ---------------------------------------------------------------- NIfTI-1
def nifti(dims=(3, 4, 4, 4), datatype=2, bitpix=8, pixdim=(1.0, 1.0, 1.0, 1.0), vox_offset=352.0, magic=b"n+1\0",
          slope=0.0, inter=0.0, qform=0, sform=0, quatern=(0, 0, 0), srow=None, sizeof=348, endian="<"):
    h = bytearray(352)
    struct.pack_into(endian + "i", h, 0, sizeof)
    d = list(dims) + [1] * (8 - len(dims))
    struct.pack_into(endian + "8h", h, 40, *d)
    struct.pack_into(endian + "hh", h, 70, datatype, bitpix)
    p = list(pixdim) + [0.0] * (8 - len(pixdim))
    struct.pack_into(endian + "8f", h, 76, *p)
    struct.pack_into(endian + "fff", h, 108, vox_offset, slope, inter)
    h[123] = 2
    struct.pack_into(endian + "hh", h, 252, qform, sform)
    struct.pack_into(endian + "3f", h, 256, *quatern)
    if srow is not None:
        struct.pack_into(endian + "12f", h, 280, *srow)
    h[344:348] = magic
    return bytes(h)


write("nii_truncated.nii", nifti() + bytes(30), "truncated", "expected 64 bytes", "found 30")
write("nii_size_mismatch.nii", nifti() + bytes(80), "header/size mismatch", "expected 64 bytes", "found 80")
write("nii_wrong_magic.nii", nifti(magic=b"abc\0") + bytes(64), "wrong magic", "Analyze")
write("nii_bad_sizeof.nii", nifti(sizeof=123) + bytes(64), "wrong magic", "sizeof_hdr is 123")
write("nii_short_header.nii", nifti()[:100], "truncated", "needs 348 bytes")
write("nii_unknown_datatype.nii", nifti(datatype=99) + bytes(64), "unknown datatype 99")
write("nii_rgb.nii", nifti(datatype=128, bitpix=24) + bytes(192), "RGB24")
write("nii_bitpix.nii", nifti(datatype=4, bitpix=8) + bytes(128), "bitpix 8 does not match")
write("nii_absurd_dims.nii", nifti(dims=(3, 30000, 30000, 30000)) + bytes(64), "voxels exceed the largest accepted")
write("nii_zero_spacing.nii", nifti(pixdim=(1.0, 1.0, 0.0, 1.0)) + bytes(64), "spacing along axis 1 is 0")
write("nii_nan_spacing.nii", nifti(pixdim=(1.0, 1.0, 1.0, float("nan"))) + bytes(64), "spacing along axis 2 is NaN")
write("nii_4d.nii", nifti(dims=(4, 4, 4, 4, 5)) + bytes(320), "dim[4] = 5", "not supported")
write("nii_negative_dim.nii", nifti(dims=(3, 4, -4, 4)) + bytes(64), "dim[2] is -4")
write("nii_sheared_sform.nii",
      nifti(sform=1, srow=(1, 0.1, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0)) + bytes(64),
      "sform", "sheared grids are not supported")
write("nii_vox_offset.nii", nifti(vox_offset=100.0) + bytes(64), "inside the 348-byte header")
write("nii_vox_offset_fraction.nii", nifti(vox_offset=352.5) + bytes(64), "vox_offset 352.5")
write("nii_gz_truncated.nii.gz", gzip.compress(nifti() + bytes(64), mtime=0)[:-30], "truncated")
write("nii_gz_bomb.nii.gz", gzip.compress(nifti() + bytes(1 << 20), mtime=0), "holds more than the 416 bytes")
write("nii_gz_garbage.nii.gz", b"\x1f\x8b" + noise(100), "gzip data is corrupt")
write("nii_nifti2.nii", struct.pack("<i", 540) + bytes(600), "NIfTI-2")
write("nii_float_inf.nii",
      nifti(dims=(3, 2, 1, 1), datatype=16, bitpix=32) + struct.pack("<2f", 1.0, float("inf")), "non-finite")
write("nii_f64_overflow.nii",
      nifti(dims=(3, 2, 1, 1), datatype=64, bitpix=64) + struct.pack("<2d", 1.0, 1e300), "outside the f32 range")
write("nii_bad_slope.nii", nifti(slope=float("inf")) + bytes(64), "scl_slope inf")
write("nii_pair_missing_img.hdr", nifti(magic=b"ni1\0", vox_offset=0.0), "nii_pair_missing_img.img",
      "cannot be opened")

# ---------------------------------------------------------------- neither
write("unknown_format.dat", noise(100), "unrecognised volume format")
write("headerless.raw", bytes(64), "headerless file carries no dimensions")

# ---------------------------------------------------------------- DICOM
import shutil

DICOM_LONG_VRS = {"OB", "OD", "OF", "OL", "OV", "OW", "SQ", "UC", "UN", "UR", "UT", "SV", "UV"}
EXPLICIT_LE = "1.2.840.10008.1.2.1"


def dcm_el(tag, vr, value, length=None):
    """One explicit VR little endian element; `length` forges the length field."""
    if isinstance(value, str):
        value = value.encode()
    if len(value) % 2:
        value += b"\0" if vr in ("UI", "OB") else b" "
    n = len(value) if length is None else length
    group, elem = tag
    if vr in DICOM_LONG_VRS:
        return struct.pack("<HH2sHI", group, elem, vr.encode(), 0, n) + value
    return struct.pack("<HH2sH", group, elem, vr.encode(), n) + value


def dcm_file(elements, ts=EXPLICIT_LE):
    """Preamble, DICM, a file meta group, then the data set elements (a dict tag -> bytes)."""
    meta = (dcm_el((2, 1), "OB", b"\0\1") + dcm_el((2, 2), "UI", "1.2.840.10008.5.1.4.1.1.2")
            + dcm_el((2, 3), "UI", "2.25.1") + dcm_el((2, 0x10), "UI", ts))
    head = bytes(128) + b"DICM" + dcm_el((2, 0), "UL", struct.pack("<I", len(meta))) + meta
    return head + b"".join(elements[t] for t in sorted(elements))


def dcm_slice(series="1.2.826.0.1.3680043.2.1", z=0.0, rows=4, cols=4, position=None, orientation="1\\0\\0\\0\\1\\0",
              pixels=None):
    """A 16-bit CT slice, as a dict tag -> element bytes (edit it to break one thing)."""
    e = {
        (0x0008, 0x0016): dcm_el((0x0008, 0x0016), "UI", "1.2.840.10008.5.1.4.1.1.2"),
        (0x0008, 0x0060): dcm_el((0x0008, 0x0060), "CS", "CT"),
        (0x0020, 0x000E): dcm_el((0x0020, 0x000E), "UI", series),
        (0x0020, 0x0032): dcm_el((0x0020, 0x0032), "DS", position or f"0\\0\\{z}"),
        (0x0020, 0x0037): dcm_el((0x0020, 0x0037), "DS", orientation),
        (0x0028, 0x0002): dcm_el((0x0028, 0x0002), "US", struct.pack("<H", 1)),
        (0x0028, 0x0004): dcm_el((0x0028, 0x0004), "CS", "MONOCHROME2"),
        (0x0028, 0x0010): dcm_el((0x0028, 0x0010), "US", struct.pack("<H", rows)),
        (0x0028, 0x0011): dcm_el((0x0028, 0x0011), "US", struct.pack("<H", cols)),
        (0x0028, 0x0030): dcm_el((0x0028, 0x0030), "DS", "0.5\\0.5"),
        (0x0028, 0x0100): dcm_el((0x0028, 0x0100), "US", struct.pack("<H", 16)),
        (0x0028, 0x0101): dcm_el((0x0028, 0x0101), "US", struct.pack("<H", 12)),
        (0x0028, 0x0102): dcm_el((0x0028, 0x0102), "US", struct.pack("<H", 11)),
        (0x0028, 0x0103): dcm_el((0x0028, 0x0103), "US", struct.pack("<H", 0)),
        (0x0028, 0x1052): dcm_el((0x0028, 0x1052), "DS", "-1024"),
        (0x0028, 0x1053): dcm_el((0x0028, 0x1053), "DS", "1"),
        (0x7FE0, 0x0010): dcm_el((0x7FE0, 0x0010), "OW", pixels if pixels is not None else bytes(2 * rows * cols)),
    }
    return e


def write_dir(name, files, *phrases):
    """A folder case: the loader reads the whole folder as a DICOM series."""
    path = os.path.join(HERE, name)
    shutil.rmtree(path, ignore_errors=True)
    os.makedirs(path)
    for file, data in files.items():
        with open(os.path.join(path, file), "wb") as f:
            f.write(data if isinstance(data, bytes) else data.encode())
    cases.append((name, list(phrases)))


def us(tag, v):
    return dcm_el(tag, "US", struct.pack("<H", v))


def series_of(zs, **kw):
    return {f"s{i}.dcm": dcm_file(dcm_slice(z=z, **kw)) for i, z in enumerate(zs)}


write("dicom_garbage.dcm", noise(300), "not a DICOM file", "DICM")
write("dicom_truncated_meta.dcm", bytes(128) + b"DICM" + dcm_el((2, 0x10), "UI", EXPLICIT_LE)[:7],
      "the file meta group is truncated")
forged = dcm_slice()
forged[(0x7FE0, 0x0010)] = dcm_el((0x7FE0, 0x0010), "OW", bytes(32), length=0xFFF00000)
write("dicom_forged_length.dcm", dcm_file(forged), "element (7FE0,0010)", "claims 4293918720 bytes but only 32 remain")
nested = (struct.pack("<HH2sHI", 0x0008, 0x1115, b"SQ", 0, 0xFFFFFFFF) + struct.pack("<HHI", 0xFFFE, 0xE000, 0xFFFFFFFF)
          + struct.pack("<HH2sHI", 0x0008, 0x1150, b"UT", 0, 1000000) + bytes(16))
write("dicom_nested_forged_length.dcm", dcm_file({(0x0008, 0x1115): nested}), "(0008,1150)",
      "claims 1000000 bytes but only 16 remain")
# Native pixel data under compressed syntaxes' UIDs, and a "deflated" data set that is not.
write("dicom_rle.dcm", dcm_file(dcm_slice(), ts="1.2.840.10008.1.2.5"),
      "PixelData is not encapsulated (no fragments)", "1.2.840.10008.1.2.5 (RLE lossless)")
write("dicom_deflated.dcm", dcm_file(dcm_slice(), ts="1.2.840.10008.1.2.1.99"),
      "the deflated data set is corrupt or truncated")
write("dicom_jpeg_lossless.dcm", dcm_file(dcm_slice(), ts="1.2.840.10008.1.2.4.70"),
      "PixelData is not encapsulated (no fragments)", "JPEG lossless")
write("dicom_jpeg2000.dcm", dcm_file(dcm_slice(), ts="1.2.840.10008.1.2.4.90"),
      "PixelData is not encapsulated (no fragments)", "(JPEG 2000 lossless)")
write("dicom_htj2k.dcm", dcm_file(dcm_slice(), ts="1.2.840.10008.1.2.4.201"), "(HTJ2K)", "is not supported")
rgb = dcm_slice()
rgb[(0x0028, 0x0002)] = us((0x0028, 0x0002), 3)
rgb[(0x0028, 0x0004)] = dcm_el((0x0028, 0x0004), "CS", "RGB")
write("dicom_rgb.dcm", dcm_file(rgb), "RGB with 3 sample(s) per pixel is not a scalar image")
frames = dcm_slice(pixels=bytes(64))
frames[(0x0028, 0x0008)] = dcm_el((0x0028, 0x0008), "IS", "2")
write("dicom_multiframe.dcm", dcm_file(frames), "NumberOfFrames is 2: multi-frame images are not supported")
bits = dcm_slice()
bits[(0x0028, 0x0100)] = us((0x0028, 0x0100), 12)
write("dicom_bits_allocated.dcm", dcm_file(bits), "BitsAllocated 12 is not supported")
high = dcm_slice()
high[(0x0028, 0x0102)] = us((0x0028, 0x0102), 15)
write("dicom_high_bit.dcm", dcm_file(high), "HighBit 15", "HighBit must be BitsStored - 1")
write("dicom_pixel_length.dcm", dcm_file(dcm_slice(pixels=bytes(20))), "PixelData holds 20 bytes",
      "4 x 4 x 2 = 32")
write("dicom_absurd_rows.dcm", dcm_file(dcm_slice(rows=60000, cols=60000, pixels=bytes(32))),
      "fewer than the 7200000000 bytes")
write("dicom_zero_rows.dcm", dcm_file(dcm_slice(rows=0, pixels=b"")), "Rows is 0")
no_series = dcm_slice()
del no_series[(0x0020, 0x000E)]
# One file needs no SeriesInstanceUID; a folder's slices are grouped by it.
write_dir("dicom_no_series", {"a.dcm": dcm_file(no_series)}, "a.dcm: no SeriesInstanceUID")
write("dicom_bad_position.dcm", dcm_file(dcm_slice(position="a\\b\\c")),
      "ImagePositionPatient `a\\b\\c` is not a list of numbers")
write("dicom_bad_orientation.dcm", dcm_file(dcm_slice(orientation="1\\0\\0\\0.5\\1\\0")),
      "is not two orthogonal unit vectors")
write("dicom_no_image.dcm", dcm_file({(0x0008, 0x0060): dcm_el((0x0008, 0x0060), "CS", "SR")}),
      "a DICOM file without an image")
write_dir("dicom_missing_slice", series_of([0, 2, 4, 8]), "uneven slice spacing", "gaps range from 2 to 4 mm",
          "between s2.dcm and s3.dcm", "1 slice(s) missing")
write_dir("dicom_uneven", series_of([0, 2.5, 4, 6]), "uneven slice spacing", "beyond the 1 % tolerance")
write_dir("dicom_duplicate", series_of([0, 2, 2]), "s1.dcm and s2.dcm are at the same position 2")
write_dir("dicom_mixed_sizes",
          {"a.dcm": dcm_file(dcm_slice(z=0)), "b.dcm": dcm_file(dcm_slice(z=1, rows=2, cols=2))},
          "mixed sizes in the series", "a.dcm has 4x4", "b.dcm has 2x2")
write_dir("dicom_tilt", {f"s{i}.dcm": dcm_file(dcm_slice(position=f"0\\{i}\\{2 * i}")) for i in range(3)},
          "off the line through s0.dcm", "26.57 degrees: gantry tilt?")
write_dir("dicom_tie",
          series_of([0, 1]) | {f"t{i}.dcm": dcm_file(dcm_slice(series="1.2.3", z=i)) for i in range(2)},
          "more than one has the most slices (2)", "1.2.3 (2 slices, 4x4, CT)")
write_dir("dicom_no_images", {"notes.txt": "not a slice\n"}, "no DICOM image in the folder",
          "1 without the DICM magic")
write_dir("dicom_bad_slice",
          series_of([0, 1]) | {"s2.dcm": dcm_file(dcm_slice(z=2, pixels=bytes(32)))[:-10]},
          "s2.dcm: element (7FE0,0010)", "claims 32 bytes but only 22 remain")

# ---------------------------------------------------------------- VTK XML image data
def vti(array, appended=None, extent="0 1 0 1 0 1", file_attrs='byte_order="LittleEndian" header_type="UInt32"',
        image_attrs='Origin="0 0 0" Spacing="1 1 1"', piece=None, point_attrs="", cell=""):
    piece = piece or f'<Piece Extent="{extent}">'
    text = (f'<?xml version="1.0"?>\n<VTKFile type="ImageData" version="1.0" {file_attrs}>\n'
            f'  <ImageData WholeExtent="{extent}" {image_attrs}>\n  {piece}\n    <PointData {point_attrs}>\n'
            f'      {array}\n    </PointData>\n    <CellData>{cell}</CellData>\n  </Piece>\n  </ImageData>\n')
    data = text.encode()
    if appended is not None:
        data += b'  <AppendedData encoding="raw">\n   _' + appended + b"\n  </AppendedData>\n"
    return data + b"</VTKFile>\n"


def ascii_array(values, kind="UInt8", extra=""):
    return f'<DataArray type="{kind}" Name="v" format="ascii" {extra}>{values}</DataArray>'


def b64(data):
    import base64
    return base64.b64encode(data).decode()


EIGHT = "0 1 2 3 4 5 6 7"
APPENDED = '<DataArray type="UInt8" Name="v" format="appended" offset="0"/>'
ZLIB = 'byte_order="LittleEndian" header_type="UInt32" compressor="vtkZLibDataCompressor"'
write("vti_lz4.vti", vti(APPENDED, struct.pack("<I", 8) + bytes(8),
                         file_attrs='byte_order="LittleEndian" compressor="vtkLZ4DataCompressor"'),
      "compressor `vtkLZ4DataCompressor` is not supported")
write("vti_polydata.vti", vti(ascii_array(EIGHT)).replace(b'type="ImageData"', b'type="PolyData"'),
      "VTKFile type `PolyData` is not ImageData")
write("vti_components.vti", vti(ascii_array(EIGHT * 3, extra='NumberOfComponents="3"')), "NumberOfComponents 3",
      "only scalars")
write("vti_bad_type.vti", vti(ascii_array(EIGHT, kind="Bit")), "DataArray type `Bit` is not supported")
write("vti_ascii_short.vti", vti(ascii_array("0 1 2 3 4 5 6")), "truncated: expected 8 values, found 7")
write("vti_ascii_long.vti", vti(ascii_array(EIGHT + " 8")), "more than the 8 values")
write("vti_ascii_nan.vti", vti(ascii_array("0 1 nan 3 4 5 6 7", kind="Float32")), "non-finite", "NaN")
write("vti_header_mismatch.vti",
      vti(f'<DataArray type="UInt8" Name="v" format="binary">{b64(struct.pack("<I", 100) + bytes(8))}</DataArray>'),
      "the data header gives 100 bytes, the extent and type need 8")
write("vti_base64_garbage.vti", vti('<DataArray type="UInt8" Name="v" format="binary">CAAA*AAA</DataArray>'),
      "`*` at character 4 is not base64")
bomb = zlib.compress(bytes(4096))
write("vti_zlib_bomb.vti", vti(APPENDED, struct.pack("<4I", 1, 8, 8, len(bomb)) + bomb, file_attrs=ZLIB),
      "block 0 inflates to more than 8 bytes")
write("vti_zlib_ratio.vti",
      vti(APPENDED, struct.pack("<4I", 1, 100000000, 100000000, 10) + bytes(10), extent="0 999 0 999 0 99",
          file_attrs=ZLIB),
      "block 0's 10 compressed bytes cannot expand to 100000000")
write("vti_zlib_garbage.vti", vti(APPENDED, struct.pack("<4I", 1, 8, 8, 20) + noise(20), file_attrs=ZLIB),
      "zlib data is corrupt")
write("vti_zlib_blocks.vti", vti(APPENDED, struct.pack("<5I", 2, 8, 8, 5, 5) + bytes(10), file_attrs=ZLIB),
      "2 blocks of 8 bytes (the last 8) are not the 8 bytes")
write("vti_offset.vti", vti(APPENDED.replace('offset="0"', 'offset="9999"'), struct.pack("<I", 8) + bytes(8)),
      "offset 9999 is beyond the")
write("vti_no_appended.vti", vti(APPENDED), "is appended but the file has no <AppendedData>")
write("vti_truncated_raw.vti", vti(APPENDED, struct.pack("<I", 8) + bytes(3)),
      "truncated: expected 8 bytes of voxel data, found")
write("vti_absurd_extent.vti", vti(APPENDED, b"", extent="0 99999 0 0 0 0"), "dimension 100000 exceeds the largest")
write("vti_sheared.vti", vti(ascii_array(EIGHT), image_attrs='Direction="1 0.1 0 0 1 0 0 0 1"'),
      "sheared grids are not supported")
write("vti_zero_spacing.vti", vti(ascii_array(EIGHT), image_attrs='Spacing="1 0 1"'), "spacing along axis 1 is 0")
write("vti_two_pieces.vti",
      vti(ascii_array(EIGHT)).replace(b"</ImageData>", b'<Piece Extent="0 1 0 1 0 1"></Piece></ImageData>'),
      "2 pieces")
write("vti_partial_piece.vti", vti(ascii_array("0 1 2 3"), piece='<Piece Extent="0 1 0 1 0 0">'),
      "partial pieces are not supported")
write("vti_cell_data.vti",
      vti("", cell='<DataArray type="UInt8" Name="c" format="ascii">1</DataArray>'), "only CellData arrays")
write("vti_active_missing.vti", vti(ascii_array(EIGHT), point_attrs='Scalars="density"'),
      "the active Scalars `density` is not among the PointData arrays (v)")
write("vti_unclosed.vti", vti(ascii_array(EIGHT)).replace(b"</DataArray>", b"</DataArray"), "has more than a name")
write("vti_mismatched.vti", vti(ascii_array(EIGHT)).replace(b"</PointData>", b"</CellData>"),
      "</CellData> closes <PointData>")
write("vti_big_endian_header.vti",
      vti(APPENDED, struct.pack("<I", 8) + bytes(8), file_attrs='byte_order="BigEndian" header_type="UInt32"'),
      "the data header gives 134217728 bytes")

with open(os.path.join(HERE, "cases.tsv"), "w") as f:
    f.write("# file<TAB>phrases the load error must contain (tab separated); `(data)` marks a helper file\n")
    for name, phrases in cases:
        f.write(name + "\t" + ("\t".join(phrases) if phrases else "(data)") + "\n")
print(f"{len(cases)} files")
