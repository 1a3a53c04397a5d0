//! Loaders against known voxel values: every format, type, byte order and encoding written
//! here to a temporary folder and read back; the shared real datasets; the transfer-function
//! files.

mod common;

use std::io::Write;
use std::path::{Path, PathBuf};

use common::TempDir;
use vkdvr::glam::{DMat3, DVec3};
use vkdvr::scene::loaders::{self, Encoding, Endian, FileFormat, RawLayout, ScalarType};
use vkdvr::scene::presets;
use vkdvr::scene::{Interpolation, Space, VoxelData, VoxelType};
use vkdvr::Error;

const SHARED: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../shared/data");

const DIMS: [u32; 3] = [3, 2, 2];

/// Twelve values of each type (extremes included), as little-endian bytes per value, and what
/// they must become in memory.
fn samples(ty: ScalarType) -> (Vec<Vec<u8>>, VoxelData) {
    macro_rules! case {
        ($t:ty, [$($v:expr),*], $conv:expr) => {{
            let v: Vec<$t> = vec![$($v),*];
            (v.iter().map(|x| x.to_le_bytes().to_vec()).collect(), $conv(&v))
        }};
    }
    match ty {
        ScalarType::Int8 => case!(i8, [-128, -100, -1, 0, 1, 2, 3, 50, 100, 126, 127, -50], |v: &[i8]| VoxelData::I16(
            v.iter().map(|&x| x as i16).collect()
        )),
        ScalarType::UInt8 => {
            case!(u8, [0, 1, 2, 3, 100, 127, 128, 200, 254, 255, 7, 9], |v: &[u8]| VoxelData::U8(v.to_vec()))
        }
        ScalarType::Int16 => {
            case!(i16, [-32768, -1024, -1, 0, 1, 2, 255, 256, 3071, 32767, -300, 1000], |v: &[i16]| VoxelData::I16(
                v.to_vec()
            ))
        }
        ScalarType::UInt16 => {
            case!(u16, [0, 1, 2, 255, 256, 4095, 32768, 65534, 65535, 1000, 7, 9], |v: &[u16]| VoxelData::U16(
                v.to_vec()
            ))
        }
        ScalarType::Int32 => case!(
            i32,
            [i32::MIN, -16777216, -1, 0, 1, 16777216, 16777217, i32::MAX, 65536, -70000, 3, 4],
            |v: &[i32]| VoxelData::F32(v.iter().map(|&x| x as f32).collect())
        ),
        ScalarType::UInt32 => {
            case!(u32, [0, 1, 2, 16777216, 16777217, u32::MAX, 65536, 70000, 3, 4, 5, 6], |v: &[u32]| VoxelData::F32(
                v.iter().map(|&x| x as f32).collect()
            ))
        }
        ScalarType::Int64 => {
            case!(i64, [i64::MIN, -1, 0, 1, 1 << 24, (1 << 24) + 1, 1 << 40, i64::MAX, -5, 6, 7, 8], |v: &[i64]| {
                VoxelData::F32(v.iter().map(|&x| x as f32).collect())
            })
        }
        ScalarType::UInt64 => case!(
            u64,
            [0, 1, 1 << 24, (1 << 24) + 1, 1 << 40, u64::MAX, 5, 6, 7, 8, 9, 10],
            |v: &[u64]| VoxelData::F32(v.iter().map(|&x| x as f32).collect())
        ),
        ScalarType::Float32 => case!(
            f32,
            [-1.5, 0.0, -0.0, 3.25, f32::MAX, f32::MIN, f32::MIN_POSITIVE, 1e-40, 1.0, 2.0, 1e10, -7.0],
            |v: &[f32]| VoxelData::F32(v.to_vec())
        ),
        ScalarType::Float64 => {
            case!(f64, [0.1, -2.5, 0.0, 1e30, -1e-30, 3.0, 1e38, 16777217.0, 0.5, 1.0, -1.0, 2.0], |v: &[f64]| {
                VoxelData::F32(v.iter().map(|&x| x as f32).collect())
            })
        }
    }
}

fn encode(values: &[Vec<u8>], endian: Endian) -> Vec<u8> {
    values
        .iter()
        .flat_map(|v| {
            let mut v = v.clone();
            if endian == Endian::Big {
                v.reverse();
            }
            v
        })
        .collect()
}

fn gzip(bytes: &[u8]) -> Vec<u8> {
    let mut e = flate2::write::GzEncoder::new(Vec::new(), flate2::Compression::default());
    e.write_all(bytes).expect("gzip");
    e.finish().expect("gzip")
}

fn zlib(bytes: &[u8]) -> Vec<u8> {
    let mut e = flate2::write::ZlibEncoder::new(Vec::new(), flate2::Compression::default());
    e.write_all(bytes).expect("zlib");
    e.finish().expect("zlib")
}

/// NRRD spellings, several per type; `k` picks one.
fn nrrd_type(ty: ScalarType, k: usize) -> &'static str {
    let names: &[&str] = match ty {
        ScalarType::Int8 => &["int8", "signed char", "int8_t"],
        ScalarType::UInt8 => &["uchar", "unsigned char", "uint8", "uint8_t"],
        ScalarType::Int16 => &["short", "short int", "signed short", "signed short int", "int16", "int16_t"],
        ScalarType::UInt16 => &["ushort", "unsigned short", "unsigned short int", "uint16", "uint16_t"],
        ScalarType::Int32 => &["int", "signed int", "int32", "int32_t"],
        ScalarType::UInt32 => &["uint", "unsigned int", "uint32", "uint32_t"],
        ScalarType::Int64 => &["longlong", "long long", "long long int", "signed long long", "int64", "int64_t"],
        ScalarType::UInt64 => &["ulonglong", "unsigned long long", "unsigned long long int", "uint64", "uint64_t"],
        ScalarType::Float32 => &["float"],
        ScalarType::Float64 => &["double"],
    };
    names[k % names.len()]
}

fn met_type(ty: ScalarType) -> &'static str {
    match ty {
        ScalarType::Int8 => "MET_CHAR",
        ScalarType::UInt8 => "MET_UCHAR",
        ScalarType::Int16 => "MET_SHORT",
        ScalarType::UInt16 => "MET_USHORT",
        ScalarType::Int32 => "MET_INT",
        ScalarType::UInt32 => "MET_UINT",
        ScalarType::Int64 => "MET_LONG_LONG",
        ScalarType::UInt64 => "MET_ULONG_LONG",
        ScalarType::Float32 => "MET_FLOAT",
        ScalarType::Float64 => "MET_DOUBLE",
    }
}

fn nifti_code(ty: ScalarType) -> i16 {
    match ty {
        ScalarType::UInt8 => 2,
        ScalarType::Int16 => 4,
        ScalarType::Int32 => 8,
        ScalarType::Float32 => 16,
        ScalarType::Float64 => 64,
        ScalarType::Int8 => 256,
        ScalarType::UInt16 => 512,
        ScalarType::UInt32 => 768,
        ScalarType::Int64 => 1024,
        ScalarType::UInt64 => 1280,
    }
}

fn endian_word(e: Endian) -> &'static str {
    match e {
        Endian::Little => "little",
        Endian::Big => "big",
    }
}

/// A NIfTI-1 header (352 bytes with the extension flag).
#[derive(Clone)]
struct Nifti {
    endian: Endian,
    dim: [i16; 8],
    datatype: i16,
    bitpix: i16,
    pixdim: [f32; 8],
    vox_offset: f32,
    slope: f32,
    inter: f32,
    qform: i16,
    sform: i16,
    quatern: [f32; 3],
    srow: [f32; 12],
    magic: [u8; 4],
}

impl Nifti {
    fn new(ty: ScalarType, endian: Endian) -> Self {
        Nifti {
            endian,
            dim: [3, DIMS[0] as i16, DIMS[1] as i16, DIMS[2] as i16, 1, 1, 1, 1],
            datatype: nifti_code(ty),
            bitpix: 8 * ty.size_bytes() as i16,
            pixdim: [1.0, 0.5, 1.5, 2.0, 0.0, 0.0, 0.0, 0.0],
            vox_offset: 352.0,
            slope: 0.0,
            inter: 0.0,
            qform: 0,
            sform: 0,
            quatern: [0.0; 3],
            srow: [0.0; 12],
            magic: *b"n+1\0",
        }
    }

    fn bytes(&self) -> Vec<u8> {
        let big = self.endian == Endian::Big;
        let mut h = vec![0u8; 352];
        let mut put = |at: usize, b: Vec<u8>| h[at..at + b.len()].copy_from_slice(&b);
        let i32b = |v: i32| if big { v.to_be_bytes().to_vec() } else { v.to_le_bytes().to_vec() };
        let i16b = |v: i16| if big { v.to_be_bytes().to_vec() } else { v.to_le_bytes().to_vec() };
        let f32b = |v: f32| if big { v.to_be_bytes().to_vec() } else { v.to_le_bytes().to_vec() };
        put(0, i32b(348));
        for (i, d) in self.dim.iter().enumerate() {
            put(40 + 2 * i, i16b(*d));
        }
        put(70, i16b(self.datatype));
        put(72, i16b(self.bitpix));
        for (i, p) in self.pixdim.iter().enumerate() {
            put(76 + 4 * i, f32b(*p));
        }
        put(108, f32b(self.vox_offset));
        put(112, f32b(self.slope));
        put(116, f32b(self.inter));
        put(123, vec![2]);
        put(148, b"test volume".to_vec());
        put(252, i16b(self.qform));
        put(254, i16b(self.sform));
        for (i, q) in self.quatern.iter().enumerate() {
            put(256 + 4 * i, f32b(*q));
        }
        for (i, s) in self.srow.iter().enumerate() {
            put(280 + 4 * i, f32b(*s));
        }
        put(344, self.magic.to_vec());
        h
    }
}

fn check(what: &str, path: &Path, ty: ScalarType, expected: &VoxelData, spacing: [f64; 3]) -> loaders::VolumeInfo {
    let (volume, info) = loaders::load_with_info(path).unwrap_or_else(|e| panic!("{what}: {e}"));
    assert_eq!(volume.data().unwrap(), expected, "{what}");
    assert_eq!(volume.dims(), DIMS, "{what}");
    assert_eq!(volume.spacing(), spacing, "{what}");
    assert_eq!(info.original_type, ty, "{what}");
    assert_eq!(info.stored_type, ty.stored_type(), "{what}");
    assert_eq!(info.dims, DIMS, "{what}");
    assert_eq!(info.value_range, volume.value_range(), "{what}");
    assert_eq!(info.data_bytes, 12 * ty.size_bytes() as u64, "{what}");
    if !ty.is_exact_in_memory() {
        assert!(info.notes.iter().any(|n| n.contains("converted to f32")), "{what}: {:?}", info.notes);
    }
    info
}

#[test]
fn every_type_round_trips_in_every_format() {
    let dir = TempDir::new("roundtrip");
    let mut files = 0;
    for (k, ty) in ScalarType::ALL.into_iter().enumerate() {
        let (values, expected) = samples(ty);
        assert_eq!(expected.voxel_type(), ty.stored_type());
        for endian in [Endian::Little, Endian::Big] {
            let payload = encode(&values, endian);
            let tag = format!("{}_{}", ty.name(), endian_word(endian));

            // NRRD: attached raw/gzip, detached raw/gzip.
            for (encoding, data) in [("raw", payload.clone()), ("gzip", gzip(&payload)), ("gz", gzip(&payload))] {
                let header = format!(
                    "NRRD0004\n# comment\ntype: {}\ndimension: 3\nsizes: 3 2 2\nspacings: 0.5 1.5 2\n\
                     endian: {}\nencoding: {encoding}\n",
                    nrrd_type(ty, k + files),
                    endian_word(endian)
                );
                let mut attached = format!("{header}\n").into_bytes();
                attached.extend_from_slice(&data);
                let p = dir.write(&format!("{tag}_{encoding}.nrrd"), &attached);
                let info = check(&format!("nrrd {tag} {encoding}"), &p, ty, &expected, [0.5, 1.5, 2.0]);
                assert_eq!(info.format, FileFormat::Nrrd { detached: false });
                let data_name = format!("{tag}_{encoding}.data");
                dir.write(&data_name, &data);
                let p = dir
                    .write(&format!("{tag}_{encoding}.nhdr"), format!("{header}data file: {data_name}\n").as_bytes());
                let info = check(&format!("nhdr {tag} {encoding}"), &p, ty, &expected, [0.5, 1.5, 2.0]);
                assert_eq!(info.format, FileFormat::Nrrd { detached: true });
                assert_eq!(info.data_files, vec![dir.0.join(&data_name)]);
                files += 2;
            }

            // MetaImage: .mha raw and zlib, .mhd detached.
            let msb = if endian == Endian::Big { "True" } else { "False" };
            let header = format!(
                "ObjectType = Image\nNDims = 3\nBinaryData = True\nBinaryDataByteOrderMSB = {msb}\n\
                 ElementSpacing = 0.5 1.5 2\nDimSize = 3 2 2\nElementType = {}\n",
                met_type(ty)
            );
            let mut mha = format!("{header}ElementDataFile = LOCAL\n").into_bytes();
            mha.extend_from_slice(&payload);
            let p = dir.write(&format!("{tag}.mha"), &mha);
            let info = check(&format!("mha {tag}"), &p, ty, &expected, [0.5, 1.5, 2.0]);
            assert_eq!(info.format, FileFormat::MetaImage { detached: false });
            let compressed = zlib(&payload);
            let mut mha = format!(
                "{header}CompressedData = True\nCompressedDataSize = {}\nElementDataFile = LOCAL\n",
                compressed.len()
            )
            .into_bytes();
            mha.extend_from_slice(&compressed);
            let p = dir.write(&format!("{tag}_z.mha"), &mha);
            let info = check(&format!("mha zlib {tag}"), &p, ty, &expected, [0.5, 1.5, 2.0]);
            assert_eq!(info.encoding, Encoding::Zlib);
            dir.write(&format!("{tag}.raw"), &payload);
            let p = dir.write(&format!("{tag}.mhd"), format!("{header}ElementDataFile = {tag}.raw\n").as_bytes());
            let info = check(&format!("mhd {tag}"), &p, ty, &expected, [0.5, 1.5, 2.0]);
            assert_eq!(info.format, FileFormat::MetaImage { detached: true });
            files += 3;

            // NIfTI-1: .nii and .nii.gz.
            let mut nii = Nifti::new(ty, endian).bytes();
            nii.extend_from_slice(&payload);
            let p = dir.write(&format!("{tag}.nii"), &nii);
            let info = check(&format!("nii {tag}"), &p, ty, &expected, [0.5, 1.5, 2.0]);
            assert_eq!(info.format, FileFormat::Nifti { pair: false, gzipped: false });
            let p = dir.write(&format!("{tag}.nii.gz"), &gzip(&nii));
            let info = check(&format!("nii.gz {tag}"), &p, ty, &expected, [0.5, 1.5, 2.0]);
            assert_eq!(info.format, FileFormat::Nifti { pair: false, gzipped: true });
            files += 2;

            // Raw.
            let p = dir.write(&format!("{tag}.bin"), &payload);
            let volume = loaders::load_raw(&p, DIMS, ty, [0.5, 1.5, 2.0], endian).expect("raw");
            assert_eq!(volume.data().unwrap(), &expected, "raw {tag}");
            files += 1;
        }
    }
    assert_eq!(files, 10 * 2 * 12);
}

#[test]
fn precision_notes_say_what_was_lost() {
    let dir = TempDir::new("precision");
    let exact: Vec<u8> = [1i32, -5, 1 << 24, 7].iter().flat_map(|v| v.to_le_bytes()).collect();
    let p = dir.write("exact.i32", &exact);
    let layout = RawLayout {
        dims: [4, 1, 1],
        scalar_type: ScalarType::Int32,
        spacing: [1.0; 3],
        endian: Endian::Little,
        header_bytes: 0,
    };
    let (_, info) = loaders::load_raw_with_info(&p, &layout).unwrap();
    assert!(info.lossy());
    let note = info.notes.join(" ");
    assert!(note.contains("int32 values above 2^24") && note.contains("lose precision in f32"), "{note}");
    assert!(note.contains("every voxel of this file converted exactly"), "{note}");
    let rounded: Vec<u8> = [1i32, (1 << 24) + 1, i32::MAX, 7].iter().flat_map(|v| v.to_le_bytes()).collect();
    let p = dir.write("rounded.i32", &rounded);
    let (_, info) = loaders::load_raw_with_info(&p, &layout).unwrap();
    assert!(info.notes.join(" ").contains("2 of 4 voxels were rounded"), "{:?}", info.notes);
    let doubles: Vec<u8> = [0.5f64, 0.1, 0.25, 1.0 / 3.0].iter().flat_map(|v| v.to_le_bytes()).collect();
    let p = dir.write("d.f64", &doubles);
    let (_, info) = loaders::load_raw_with_info(&p, &RawLayout { scalar_type: ScalarType::Float64, ..layout }).unwrap();
    assert!(info.notes.join(" ").contains("2 of 4 voxels were rounded"), "{:?}", info.notes);
    let p = dir.write("i8.raw", &[0x80, 0xff, 0, 0x7f]);
    let (v, info) = loaders::load_raw_with_info(&p, &RawLayout { scalar_type: ScalarType::Int8, ..layout }).unwrap();
    assert_eq!(v.data().unwrap(), &VoxelData::I16(vec![-128, -1, 0, 127]));
    assert!(!info.lossy() && info.notes[0].contains("widened to i16"));
}

#[test]
fn raw_sizes_are_checked() {
    let dir = TempDir::new("raw");
    let p = dir.write("v.raw", &[0u8; 100]);
    let e = loaders::load_raw(&p, [4, 4, 4], ScalarType::UInt16, [1.0; 3], Endian::Little).unwrap_err().to_string();
    assert!(e.contains("v.raw") && e.contains("expected 128 bytes") && e.contains("found 100"), "{e}");
    let e = loaders::load_raw(&p, [4, 4, 4], ScalarType::UInt8, [1.0; 3], Endian::Little).unwrap_err().to_string();
    assert!(e.contains("header/size mismatch") && e.contains("found 100"), "{e}");
    let e = loaders::load_raw(&p, [100_000; 3], ScalarType::UInt8, [1.0; 3], Endian::Little).unwrap_err().to_string();
    assert!(e.contains("exceeds the largest accepted"), "{e}");
    let e = loaders::load_raw(&p, [10, 10, 1], ScalarType::UInt8, [1.0, f64::NAN, 1.0], Endian::Little)
        .unwrap_err()
        .to_string();
    assert!(e.contains("spacing along axis 1 is NaN"), "{e}");
    let e = loaders::load_raw(dir.0.join("absent.raw"), [1, 1, 1], ScalarType::UInt8, [1.0; 3], Endian::Little)
        .unwrap_err()
        .to_string();
    assert!(e.contains("absent.raw") && e.contains("cannot be opened"), "{e}");
    let layout = RawLayout {
        dims: [10, 9, 1],
        scalar_type: ScalarType::UInt8,
        spacing: [1.0; 3],
        endian: Endian::Big,
        header_bytes: 10,
    };
    let (v, info) = loaders::load_raw_with_info(&p, &layout).unwrap();
    assert_eq!(v.dims(), [10, 9, 1]);
    assert_eq!(info.format, FileFormat::Raw);
    assert_eq!(info.endian, None);
}

#[test]
fn nrrd_features() {
    let dir = TempDir::new("nrrd");
    let base = "NRRD0005\r\ntype: int16\r\ndimension: 3\r\nsizes: 2 2 1\r\nendian: big\r\n";
    let be: Vec<u8> = [-3i16, 0, 7, 300].iter().flat_map(|v| v.to_be_bytes()).collect();
    let want = VoxelData::I16(vec![-3, 0, 7, 300]);
    let load =
        |name: &str, bytes: &[u8]| loaders::load_with_info(dir.write(name, bytes)).unwrap_or_else(|e| panic!("{e}"));

    // CRLF, key/value pairs, ascii and hex.
    let (v, info) = load("a.nrrd", format!("{base}encoding: ascii\r\nunit:=HU\r\n\r\n-3 0\n7 300\n").as_bytes());
    assert_eq!(v.data().unwrap(), &want);
    assert_eq!(info.encoding, Encoding::Ascii);
    let hex: String = be.iter().map(|b| format!("{b:02X}")).collect::<Vec<_>>().join(" ");
    let (v, _) = load("h.nrrd", format!("{base}encoding: hex\r\n\r\n{hex}\n").as_bytes());
    assert_eq!(v.data().unwrap(), &want);

    // Byte skip, line skip, byte skip -1, gzip with byte skip (counted after decompression).
    let mut data = b"junk line\nmore\n1234".to_vec();
    data.extend_from_slice(&be);
    dir.write("skip.data", &data);
    let (v, _) = load(
        "s.nhdr",
        format!("{base}encoding: raw\r\nline skip: 2\r\nbyte skip: 4\r\ndata file: skip.data\r\n").as_bytes(),
    );
    assert_eq!(v.data().unwrap(), &want);
    let (v, _) = load("e.nhdr", format!("{base}encoding: raw\r\nbyte skip: -1\r\ndata file: skip.data\r\n").as_bytes());
    assert_eq!(v.data().unwrap(), &want);
    let mut skipped = vec![9u8; 5];
    skipped.extend_from_slice(&be);
    dir.write("skip.gz", &gzip(&skipped));
    let (v, _) = load("g.nhdr", format!("{base}encoding: gzip\r\nbyte skip: 5\r\ndata file: skip.gz\r\n").as_bytes());
    assert_eq!(v.data().unwrap(), &want);

    // LIST and pattern forms: one file per slice.
    let two = "NRRD0004\ntype: uint8\ndimension: 3\nsizes: 2 1 3\nencoding: raw\n";
    for (i, s) in [[1u8, 2], [3, 4], [5, 6]].iter().enumerate() {
        dir.write(&format!("slice{:03}.raw", i + 1), s);
    }
    let want3 = VoxelData::U8(vec![1, 2, 3, 4, 5, 6]);
    let (v, info) =
        load("l.nhdr", format!("{two}data file: LIST\nslice001.raw\nslice002.raw\nslice003.raw\n").as_bytes());
    assert_eq!(v.data().unwrap(), &want3);
    assert_eq!(info.data_files.len(), 3);
    let (v, _) = load("p.nhdr", format!("{two}data file: slice%03d.raw 1 3 1\n").as_bytes());
    assert_eq!(v.data().unwrap(), &want3);
    let (v, _) = load("p2.nhdr", format!("{two}data file: slice%03d.raw 3 1 -1 2\n").as_bytes());
    assert_eq!(v.data().unwrap(), &VoxelData::U8(vec![5, 6, 3, 4, 1, 2]));

    // Placement: a flipped axis keeps its direction and the origin, the spacing is |d|.
    let mut flipped = String::from(
        "NRRD0004\ntype: uint8\ndimension: 3\nsizes: 2 2 1\nencoding: raw\nspace: left-posterior-superior\n\
         space directions: (-0.5,0,0) (0,0.75,0) (0,0,3)\nspace origin: (1,2,3)\nkinds: domain domain domain\n\n",
    )
    .into_bytes();
    flipped.extend_from_slice(&[1, 2, 3, 4]);
    let (v, info) = load("f.nrrd", &flipped);
    assert_eq!(v.spacing(), [0.5, 0.75, 3.0]);
    let p = v.placement();
    assert_eq!(p.axes, DMat3::from_diagonal(DVec3::new(-1.0, 1.0, 1.0)));
    assert_eq!((p.origin, p.space), (Some(DVec3::new(1.0, 2.0, 3.0)), Space::Lps));
    assert_eq!(p.orientation_code().as_deref(), Some("RPS"));
    assert_eq!(&info.placement, p);
    assert!(info.notes.iter().any(|n| n.contains("left-handed")), "{:?}", info.notes);
    // Rendered in the world, the voxels are reversed along x and the axis turned: the same field.
    let (r, axis) = v.clone().right_handed();
    assert_eq!(axis, Some(0));
    assert_eq!(r.data().unwrap(), &VoxelData::U8(vec![2, 1, 4, 3]));
    assert_eq!(r.placement().axes, DMat3::IDENTITY);
    for (i, j, k) in [(0.0, 0.0, 0.0), (1.0, 1.0, 0.0), (0.3, 0.6, 0.2)] {
        // Index coordinates -> volume frame -> world, in both volumes.
        let q = |vol: &vkdvr::scene::Volume, i: f64, j: f64, k: f64| {
            let s = DVec3::from(vol.spacing());
            vol.volume_to_world().transform_point3(DVec3::new(i, j, k) * s + s * 0.5 - vol.extent() * 0.5)
        };
        let world = q(&v, i, j, k);
        let back = q(&r, 1.0 - i, j, k);
        assert!((world - back).length() < 1e-12, "{world} {back}");
    }
    // LAS is left-handed: its x is negated into RAS.
    let las = String::from_utf8(flipped.clone()).unwrap().replace("left-posterior-superior", "LAS");
    let (v, info) = load("las.nrrd", las.as_bytes());
    assert_eq!((v.placement().space, v.placement().axes), (Space::Ras, DMat3::IDENTITY));
    assert_eq!(v.placement().origin, Some(DVec3::new(-1.0, 2.0, 3.0)));
    assert!(info.notes.iter().any(|n| n.contains("left-handed")), "{:?}", info.notes);
    // Oblique directions are a rotated placement; sheared ones are refused with the angle.
    let (c, s30) = (30f64.to_radians().cos(), 30f64.to_radians().sin());
    let oblique = String::from_utf8(flipped.clone())
        .unwrap()
        .replace("(-0.5,0,0) (0,0.75,0)", &format!("({},{},0) ({},{},0)", 0.5 * c, 0.5 * s30, -0.75 * s30, 0.75 * c));
    let (v, info) = load("oblique.nrrd", oblique.as_bytes());
    assert!((v.spacing()[0] - 0.5).abs() < 1e-12 && (v.spacing()[1] - 0.75).abs() < 1e-12);
    assert!((v.placement().obliquity_degrees() - 30.0).abs() < 1e-6);
    assert!(info.notes.iter().any(|n| n.contains("oblique")), "{:?}", info.notes);
    let sheared = String::from_utf8(flipped.clone()).unwrap().replace("(0,0.75,0)", "(0.01,0.75,0)");
    let err = loaders::load_with_info(dir.write("sheared.nrrd", sheared.as_bytes())).unwrap_err().to_string();
    assert!(err.contains("sheared") && err.contains("sheared.nrrd"), "{err}");

    // 4-D with a leading axis of size 1; 2-D.
    let mut four = b"NRRD0004\ntype: float\ndimension: 4\nsizes: 1 2 1 1\nendian: little\nencoding: raw\n\
                     spacings: nan 2 3 4\n\n"
        .to_vec();
    four.extend_from_slice(&[1.5f32.to_le_bytes(), 2.5f32.to_le_bytes()].concat());
    let (v, info) = load("4d.nrrd", &four);
    assert_eq!((v.dims(), v.spacing()), ([2, 1, 1], [2.0, 3.0, 4.0]));
    assert_eq!(v.data().unwrap(), &VoxelData::F32(vec![1.5, 2.5]));
    assert!(info.notes.iter().any(|n| n.contains("dropped")));
    let mut flat = b"NRRD0004\ntype: uint8\ndimension: 2\nsizes: 2 2\nencoding: raw\n\n".to_vec();
    flat.extend_from_slice(&[1, 2, 3, 4]);
    let (v, info) = load("2d.nrrd", &flat);
    assert_eq!((v.dims(), v.spacing()), ([2, 2, 1], [1.0, 1.0, 1.0]));
    assert!(info.notes.iter().any(|n| n.contains("no spacing")));

    // A header that never ends is refused after 1 MiB, not read forever.
    let mut endless = b"NRRD0004\n".to_vec();
    while endless.len() < (1 << 20) + 100 {
        endless.extend_from_slice(b"# a comment line that goes on and on\n");
    }
    let e = loaders::load(dir.write("endless.nrrd", &endless)).unwrap_err().to_string();
    assert!(e.contains("does not end"), "{e}");

    // Format detection from the content when the name says nothing.
    let (v, _) = load("content.dat", &flat);
    assert_eq!(v.dims(), [2, 2, 1]);
}

#[test]
fn metaimage_features() {
    let dir = TempDir::new("meta");
    let load =
        |name: &str, bytes: &[u8]| loaders::load_with_info(dir.write(name, bytes)).unwrap_or_else(|e| panic!("{e}"));
    let base = "NDims = 3\nDimSize = 2 2 1\nElementType = MET_USHORT\nElementSize = 2 2 5\n";
    let le: Vec<u8> = [1u16, 2, 65535, 4].iter().flat_map(|v| v.to_le_bytes()).collect();
    let want = VoxelData::U16(vec![1, 2, 65535, 4]);

    // ElementSize stands in for ElementSpacing; HeaderSize skips bytes; -1 takes the end.
    let mut padded = vec![0xaa; 7];
    padded.extend_from_slice(&le);
    dir.write("pad.raw", &padded);
    let (v, _) = load("hs.mhd", format!("{base}HeaderSize = 7\nElementDataFile = pad.raw\n").as_bytes());
    assert_eq!((v.data().unwrap(), v.spacing()), (&want, [2.0, 2.0, 5.0]));
    let (v, _) = load("end.mhd", format!("{base}HeaderSize = -1\nElementDataFile = pad.raw\n").as_bytes());
    assert_eq!(v.data().unwrap(), &want);

    // gzip instead of zlib is detected; text data; a flipped TransformMatrix is noted.
    let mut gz = format!("{base}CompressedData = True\nElementDataFile = LOCAL\n").into_bytes();
    gz.extend_from_slice(&gzip(&le));
    assert_eq!(load("gz.mha", &gz).0.data().unwrap(), &want);
    let (v, info) =
        load("t.mha", format!("{base}BinaryData = False\nElementDataFile = LOCAL\n1 2\n65535 4\n").as_bytes());
    assert_eq!((v.data().unwrap(), info.encoding), (&want, Encoding::Ascii));
    let mut t = format!("{base}TransformMatrix = 1 0 0 0 -1 0 0 0 1\nOffset = 0 0 0\nAnatomicalOrientation = RAI\nElementDataFile = LOCAL\n")
        .into_bytes();
    t.extend_from_slice(&le);
    let (v, _) = load("flip.mha", &t);
    let p = v.placement();
    assert_eq!(p.axes, DMat3::from_diagonal(DVec3::new(1.0, -1.0, 1.0)));
    assert_eq!((p.origin, p.space), (Some(DVec3::ZERO), Space::Lps));
    // Rows of TransformMatrix are the axes' directions; Offset is the first voxel's centre.
    let mut t = format!(
        "{base}TransformMatrix = 0 1 0 -1 0 0 0 0 1
Offset = 5 6 7
ElementDataFile = LOCAL
"
    )
    .into_bytes();
    t.extend_from_slice(&le);
    let (v, _) = load("turn.mha", &t);
    assert_eq!(v.placement().axes, DMat3::from_cols(DVec3::Y, DVec3::NEG_X, DVec3::Z));
    assert_eq!(v.placement().origin, Some(DVec3::new(5.0, 6.0, 7.0)));

    // LIST of slices, 2-D.
    dir.write("s0.raw", &le[..4]);
    dir.write("s1.raw", &le[4..]);
    let (v, _) = load(
        "list.mhd",
        "NDims = 3\nDimSize = 2 1 2\nElementType = MET_USHORT\nElementDataFile = LIST\ns0.raw\ns1.raw\n".as_bytes(),
    );
    assert_eq!(v.data().unwrap(), &want);
    let mut flat =
        b"NDims = 2\nDimSize = 2 2\nElementSpacing = 0.5 0.25\nElementType = MET_USHORT\nElementDataFile = LOCAL\n"
            .to_vec();
    flat.extend_from_slice(&le);
    let (v, _) = load("flat.mha", &flat);
    assert_eq!((v.dims(), v.spacing()), ([2, 2, 1], [0.5, 0.25, 1.0]));
}

#[test]
fn nifti_features() {
    let dir = TempDir::new("nifti");
    let load =
        |name: &str, bytes: &[u8]| loaders::load_with_info(dir.write(name, bytes)).unwrap_or_else(|e| panic!("{e}"));
    let values: Vec<u8> = (0..12i16).flat_map(|v| v.to_le_bytes()).collect();

    // Scaling other than the identity gives f32; the identity keeps the type.
    let mut h = Nifti::new(ScalarType::Int16, Endian::Little);
    h.slope = 2.0;
    h.inter = -1024.0;
    let (v, info) = load("scaled.nii", &[h.bytes(), values.clone()].concat());
    assert_eq!(v.voxel_type(), VoxelType::F32);
    assert_eq!(v.value_range(), (-1024.0, -1002.0));
    assert!(info.notes.iter().any(|n| n.contains("scl_slope")), "{:?}", info.notes);
    h.slope = 1.0;
    h.inter = 0.0;
    let (v, _) = load("identity.nii", &[h.bytes(), values.clone()].concat());
    assert_eq!(v.voxel_type(), VoxelType::I16);

    // Header/image pair; extensions before a larger vox_offset.
    let mut pair = Nifti::new(ScalarType::Int16, Endian::Big);
    pair.magic = *b"ni1\0";
    pair.vox_offset = 0.0;
    let be: Vec<u8> = (0..12i16).flat_map(|v| v.to_be_bytes()).collect();
    dir.write("pair.img", &be);
    let (v, info) = load("pair.hdr", &pair.bytes()[..348]);
    assert_eq!(v.data().unwrap(), &VoxelData::I16((0..12).collect()));
    assert_eq!(info.format, FileFormat::Nifti { pair: true, gzipped: false });
    let mut ext = Nifti::new(ScalarType::Int16, Endian::Little);
    ext.vox_offset = 400.0;
    let mut bytes = ext.bytes();
    bytes.resize(400, 7);
    bytes.extend_from_slice(&values);
    assert_eq!(load("ext.nii", &bytes).0.data().unwrap(), &VoxelData::I16((0..12).collect()));
    assert_eq!(load("ext.nii.gz", &gzip(&bytes)).0.data().unwrap(), &VoxelData::I16((0..12).collect()));

    // qform: a 180° turn about z flips x and y; sform: a permutation; both noted, spacing from pixdim.
    let mut q = Nifti::new(ScalarType::Int16, Endian::Little);
    q.qform = 1;
    q.quatern = [0.0, 0.0, 1.0];
    let (v, _) = load("q.nii", &[q.bytes(), values.clone()].concat());
    assert_eq!(v.spacing(), [0.5, 1.5, 2.0]);
    let p = v.placement();
    assert!((p.axes.col(0) - DVec3::NEG_X).length() < 1e-12 && (p.axes.col(1) - DVec3::NEG_Y).length() < 1e-12);
    assert_eq!((p.space, p.orientation_code().as_deref()), (Space::Ras, Some("LPS")));
    let mut s = Nifti::new(ScalarType::Int16, Endian::Little);
    s.sform = 2;
    s.srow = [0.0, 1.5, 0.0, 10.0, 0.5, 0.0, 0.0, 20.0, 0.0, 0.0, 2.0, 30.0];
    let (v, _) = load("s.nii", &[s.bytes(), values.clone()].concat());
    assert_eq!(v.placement().axes, DMat3::from_cols(DVec3::Y, DVec3::X, DVec3::Z));
    assert_eq!(v.placement().origin, Some(DVec3::new(10.0, 20.0, 30.0)));
    assert!(!v.placement().is_right_handed());

    // 2-D and 4-D with one volume.
    let mut flat = Nifti::new(ScalarType::Int16, Endian::Little);
    flat.dim = [2, 4, 3, 1, 1, 1, 1, 1];
    flat.pixdim[3] = 0.0;
    let (v, _) = load("flat.nii", &[flat.bytes(), values.clone()].concat());
    assert_eq!((v.dims(), v.spacing()), ([4, 3, 1], [0.5, 1.5, 1.0]));
    let mut four = Nifti::new(ScalarType::Int16, Endian::Little);
    four.dim = [4, 3, 2, 2, 1, 1, 1, 1];
    assert_eq!(load("4d.nii", &[four.bytes(), values].concat()).0.dims(), DIMS);
}

fn shared(name: &str) -> PathBuf {
    let p = Path::new(SHARED).join(name);
    assert!(p.exists(), "{} is missing: the shared datasets must sit beside the checkout", p.display());
    p
}

#[test]
fn shared_datasets_load_as_volumes_json_says() {
    type Case = (&'static str, [u32; 3], VoxelType, (f64, f64), [f64; 3]);
    let cases: [Case; 3] = [
        ("stent_128x128x256_uint8.nhdr", [128, 128, 256], VoxelType::U8, (0.0, 32.0), [1.0; 3]),
        ("brainsmall_128x128x84_uint8.nhdr", [128, 128, 84], VoxelType::U8, (0.0, 202.0), [1.0; 3]),
        (
            "lung1_ct_512x512x48_int16.nhdr",
            [512, 512, 48],
            VoxelType::I16,
            (-1024.0, 3071.0),
            [0.5703125, 0.5703125, 5.0],
        ),
    ];
    for (name, dims, ty, range, spacing) in cases {
        let (v, info) = loaders::load_with_info(shared(name)).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(v.dims(), dims, "{name}");
        assert_eq!(v.voxel_type(), ty, "{name}");
        assert_eq!(v.value_range(), range, "{name}");
        assert_eq!(v.spacing(), spacing, "{name}");
        assert_eq!(info.format, FileFormat::Nrrd { detached: true });
        assert_eq!(info.data_bytes, v.size_bytes());
        let text = info.to_string();
        assert!(text.contains(&format!("{} x {} x {}", dims[0], dims[1], dims[2])), "{text}");
        assert!(text.contains(&format!("{} .. {}", range.0, range.1)), "{text}");
        if name.starts_with("lung") {
            assert!(text.contains("int16 in the file, i16 in memory (exact)"), "{text}");
            assert!(text.contains("25 165 824"), "{text}");
            println!("{text}");
        }
    }
    // The JSON's recorded spacing is what the headers say.
    let json = std::fs::read_to_string(shared("volumes.json")).expect("volumes.json");
    assert!(json.contains("0.5703125"));
}

#[test]
fn shared_transfer_functions_load_and_evaluate() {
    for (name, top) in [("stent.json", 32.0), ("brainsmall.json", 255.0), ("lung1_ct.json", 3071.0)] {
        let tf = loaders::load_transfer_function(shared(&format!("tf/{name}"))).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(tf.interpolation(), Interpolation::Opacity { unit_distance: 1.0 });
        assert_eq!(tf.domain().1, top, "{name}");
        let (lo, hi) = tf.domain();
        for i in 0..=1000 {
            let (c, s) = tf.evaluate(lo + (hi - lo) * i as f64 / 1000.0);
            assert!(!s.is_nan() && s >= 0.0 && c.iter().all(|x| x.is_finite()), "{name}");
        }
        assert!(tf.lookup_table(256).unwrap().iter().all(|e| e.iter().all(|x| x.is_finite())));
    }
    // stent.json ends with a = 1: an opaque point, σ = ∞ exactly there, finite just below.
    let stent = loaders::load_transfer_function(shared("tf/stent.json")).unwrap();
    assert_eq!(stent.extinction_at(32.0), f64::INFINITY);
    assert!(stent.extinction_at(31.9).is_finite());
    assert_eq!(stent.extinction_at(0.0), 0.0);
    // a = 0.5 per unit at 140 in brainsmall.json: σ = ln 2.
    let brain = loaders::load_transfer_function(shared("tf/brainsmall.json")).unwrap();
    assert!((brain.extinction_at(140.0) - std::f64::consts::LN_2).abs() < 1e-12);
}

#[test]
fn transfer_function_file_errors_name_the_file() {
    let dir = TempDir::new("tf");
    let p = dir.write("bad.json", b"[[0, 0,0,0, 0], [10, 1,1,1]]");
    match loaders::load_transfer_function(&p) {
        Err(Error::TransferFunctionFile { path, problem }) => {
            assert_eq!(path, p);
            assert!(problem.contains("point 1 has 4 numbers"), "{problem}");
        }
        other => panic!("{other:?}"),
    }
    let p = dir.write("obj.json", br#"{"unit_distance": 0.5, "points": [[0, 1,1,1, 0.5]]}"#);
    let tf = loaders::load_transfer_function(&p).unwrap();
    assert!((tf.extinction_at(0.0) - 2.0 * std::f64::consts::LN_2).abs() < 1e-12);
    let e = loaders::load_transfer_function(dir.0.join("none.json")).unwrap_err().to_string();
    assert!(e.contains("none.json") && e.contains("cannot be opened"), "{e}");
    let p = dir.write("bin.json", b"\xff\xfe[]");
    assert!(loaders::load_transfer_function(&p).unwrap_err().to_string().contains("not UTF-8"));
    // A device reports no length and never ends: refused before a byte is read.
    let e = loaders::load_transfer_function("/dev/zero").unwrap_err().to_string();
    assert!(e.contains("/dev/zero") && e.contains("is not a regular file"), "{e}");
    let p = dir.write("big.json", b"");
    std::fs::File::options().write(true).open(&p).unwrap().set_len((1 << 20) + 1).unwrap();
    let e = loaders::load_transfer_function(&p).unwrap_err().to_string();
    assert!(e.contains("big.json") && e.contains("larger than 1048576 bytes"), "{e}");
}

#[test]
fn presets_fit_the_shared_volumes() {
    let tf = presets::preset("ct-bone").unwrap();
    assert_eq!(tf.extinction_at(-1000.0), 0.0);
    assert!(tf.extinction_at(1500.0) > 1.0);
    let mri = presets::preset_for_range("mri-head", (0.0, 202.0)).unwrap();
    assert_eq!(mri.domain(), (0.0, 202.0));
    let e = presets::preset("bone").unwrap_err().to_string();
    assert!(e.contains("valid names: ct-bone, ct-soft-tissue, mri-head"), "{e}");
}

#[test]
fn non_finite_floats_are_refused_naming_the_file() {
    let dir = TempDir::new("nan");
    let mut f = b"NRRD0004\ntype: double\ndimension: 3\nsizes: 3 1 1\nendian: big\nencoding: raw\n\n".to_vec();
    for v in [1.0f64, f64::INFINITY, f64::NAN] {
        f.extend_from_slice(&v.to_be_bytes());
    }
    let e = loaders::load(dir.write("nan.nrrd", &f)).unwrap_err();
    match e {
        Error::VolumeFile { path, problem } => {
            assert!(path.ends_with("nan.nrrd"));
            assert!(problem.contains("2 non-finite") && problem.contains("(1, 0, 0)"), "{problem}");
        }
        other => panic!("{other}"),
    }
}

#[test]
fn committed_fixtures_load() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/valid");
    let n = 24;
    let u8s = VoxelData::U8((0..n).map(|i| 10 * i as u8).collect());
    let i16s = VoxelData::I16((0..n).map(|i| 100 * i as i16 - 1000).collect());
    let u16s = VoxelData::U16((0..n).map(|i| 1000 * i as u16).collect());
    let f32s = VoxelData::F32((0..n).map(|i| 0.25 * i as f32 - 2.0).collect());
    let f64s = VoxelData::F32((0..n).map(|i| (i as f64 / 3.0) as f32).collect());
    let scaled = VoxelData::F32((0..n).map(|i| 5.0 * i as f32 - 3.0).collect());
    for (name, want) in [
        ("tiny_u8.nrrd", &u8s),
        ("tiny_i16_gzip.nrrd", &i16s),
        ("tiny_f32.nhdr", &f32s),
        ("tiny_u16.mha", &u16s),
        ("tiny_i16_zlib.mha", &i16s),
        ("tiny_f64.mhd", &f64s),
        ("tiny_i16.nii", &i16s),
        ("tiny_u16_be.nii.gz", &u16s),
        ("tiny_u8_scaled.nii", &scaled),
    ] {
        let (v, info) = loaders::load_with_info(dir.join(name)).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(v.data().unwrap(), want, "{name}");
        assert_eq!((v.dims(), v.spacing()), ([4, 3, 2], [0.5, 1.0, 2.0]), "{name}");
        assert!(!info.to_string().is_empty());
    }
    let tf = loaders::load_transfer_function(dir.join("tf_object.json")).unwrap();
    assert_eq!(tf.interpolation(), Interpolation::Opacity { unit_distance: 2.0 });
    assert_eq!(tf.extinction_at(240.0), f64::INFINITY);
    let tf = loaders::load_transfer_function(dir.join("tf_extinction.json")).unwrap();
    assert_eq!(tf.interpolation(), Interpolation::Extinction);
    assert_eq!(tf.extinction_at(-500.0), 1.5);
}

#[test]
fn paraview_preset_fixture_loads() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/valid");
    let tf = loaders::load_transfer_function(dir.join("tf_paraview.json")).unwrap();
    assert_eq!(tf.interpolation(), Interpolation::Opacity { unit_distance: 1.0 });
    assert_eq!(tf.knots().collect::<Vec<_>>(), [-1000.0, 150.0, 400.0, 1500.0]);
    // Colour linear between RGBPoints: at 400, 250/1350 of the way from 150 to 1500.
    let w = 250.0 / 1350.0;
    let c = tf.color_at(400.0);
    for (k, (a, b)) in [(0.9, 1.0), (0.6, 1.0), (0.4, 0.9)].into_iter().enumerate() {
        assert!((c[k] - (a + (b - a) * w)).abs() < 1e-12, "{c:?}");
    }
    assert_eq!(tf.extinction_at(150.0), 0.0);
    assert!((tf.extinction_at(400.0) + (0.7f64).ln()).abs() < 1e-12);
    let p = dir.join("tf_paraview.json");
    let text = std::fs::read_to_string(&p).unwrap().replace("\"RGB\"", "\"Diverging\"");
    let tmp = TempDir::new("pv");
    let bad = tmp.write("diverging.json", text.as_bytes());
    match loaders::load_transfer_function(&bad) {
        Err(Error::TransferFunctionFile { path, problem }) => {
            assert_eq!(path, bad);
            assert!(problem.contains("ColorSpace `Diverging` is not supported"), "{problem}");
        }
        other => panic!("{other:?}"),
    }
}
