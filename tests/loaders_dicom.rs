//! DICOM series written here with dicom-object into temporary folders and read back: ordering,
//! spacing, rescale, several series, every refusal; and real files from pydicom's test data.

mod common;

use std::path::{Path, PathBuf};

use common::TempDir;
use dicom_core::value::PrimitiveValue;
use dicom_core::{DataElement, VR};
use dicom_dictionary_std::{tags, uids};
use dicom_object::{FileMetaTableBuilder, InMemDicomObject};
use vkdvr::glam::{DMat3, DVec3};
use vkdvr::scene::loaders::{self, Encoding, FileFormat, ScalarType};
use vkdvr::scene::{Scene, Space, VoxelData, VoxelType};
use vkdvr::Error;

/// One slice to write.
#[derive(Clone)]
struct Slice {
    series: String,
    transfer_syntax: &'static str,
    rows: u16,
    columns: u16,
    position: Option<[f64; 3]>,
    orientation: [f64; 6],
    pixel_spacing: [f64; 2],
    slope: f64,
    intercept: f64,
    bits_stored: u16,
    signed: bool,
    /// Stored words (bit patterns), rows x columns, x fastest.
    words: Vec<u16>,
    instance: i32,
    modality: &'static str,
}

impl Slice {
    fn new(series: &str, z: f64, words: Vec<u16>) -> Self {
        Slice {
            series: series.into(),
            transfer_syntax: uids::EXPLICIT_VR_LITTLE_ENDIAN,
            rows: 3,
            columns: 4,
            position: Some([-10.0, 20.0, z]),
            orientation: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0],
            pixel_spacing: [0.7, 0.5],
            slope: 1.0,
            intercept: -1024.0,
            bits_stored: 12,
            signed: false,
            words,
            instance: 1,
            modality: "CT",
        }
    }
}

fn ds(values: &[f64]) -> PrimitiveValue {
    PrimitiveValue::Strs(values.iter().map(|v| v.to_string()).collect())
}

/// Explicit VR big endian (retired, so dicom-dictionary-std marks its constant deprecated; files
/// in it still exist and are read).
const EXPLICIT_VR_BIG_ENDIAN: &str = "1.2.840.10008.1.2.2";

static COUNTER: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(1);

fn write(path: &Path, s: &Slice) {
    let uid = format!("2.25.{}{}", std::process::id(), COUNTER.fetch_add(1, std::sync::atomic::Ordering::Relaxed));
    let mut obj = InMemDicomObject::from_element_iter([
        DataElement::new(tags::SOP_CLASS_UID, VR::UI, PrimitiveValue::from(uids::CT_IMAGE_STORAGE)),
        DataElement::new(tags::SOP_INSTANCE_UID, VR::UI, PrimitiveValue::from(uid.as_str())),
        DataElement::new(tags::MODALITY, VR::CS, PrimitiveValue::from(s.modality)),
        DataElement::new(tags::SERIES_INSTANCE_UID, VR::UI, PrimitiveValue::from(s.series.as_str())),
        DataElement::new(tags::INSTANCE_NUMBER, VR::IS, PrimitiveValue::from(s.instance.to_string())),
        DataElement::new(tags::IMAGE_ORIENTATION_PATIENT, VR::DS, ds(&s.orientation)),
        DataElement::new(tags::SAMPLES_PER_PIXEL, VR::US, PrimitiveValue::from(1u16)),
        DataElement::new(tags::PHOTOMETRIC_INTERPRETATION, VR::CS, PrimitiveValue::from("MONOCHROME2")),
        DataElement::new(tags::ROWS, VR::US, PrimitiveValue::from(s.rows)),
        DataElement::new(tags::COLUMNS, VR::US, PrimitiveValue::from(s.columns)),
        DataElement::new(tags::PIXEL_SPACING, VR::DS, ds(&s.pixel_spacing)),
        DataElement::new(tags::BITS_ALLOCATED, VR::US, PrimitiveValue::from(16u16)),
        DataElement::new(tags::BITS_STORED, VR::US, PrimitiveValue::from(s.bits_stored)),
        DataElement::new(tags::HIGH_BIT, VR::US, PrimitiveValue::from(s.bits_stored - 1)),
        DataElement::new(tags::PIXEL_REPRESENTATION, VR::US, PrimitiveValue::from(s.signed as u16)),
        DataElement::new(tags::RESCALE_INTERCEPT, VR::DS, ds(&[s.intercept])),
        DataElement::new(tags::RESCALE_SLOPE, VR::DS, ds(&[s.slope])),
        DataElement::new(tags::PIXEL_DATA, VR::OW, PrimitiveValue::U16(s.words.iter().copied().collect())),
    ]);
    if let Some(p) = s.position {
        obj.put(DataElement::new(tags::IMAGE_POSITION_PATIENT, VR::DS, ds(&p)));
    }
    let file = obj.with_meta(FileMetaTableBuilder::new().transfer_syntax(s.transfer_syntax)).expect("meta");
    file.write_to_file(path).expect("write dicom");
}

/// Twelve words per slice: slice k holds 100 k + i (raw, before the rescale).
fn words(k: u16) -> Vec<u16> {
    (0..12).map(|i| 100 * k + i).collect()
}

fn volume_error(r: vkdvr::Result<(vkdvr::scene::Volume, loaders::VolumeInfo)>, dir: &Path) -> String {
    match r {
        Err(Error::VolumeFile { path, problem }) => {
            assert_eq!(path, dir, "the error names {} for `{problem}`", path.display());
            problem
        }
        Err(other) => panic!("not a VolumeFile error: {other}"),
        Ok((v, _)) => panic!("loaded {:?} instead of failing", v.dims()),
    }
}

#[test]
fn shuffled_files_are_ordered_by_position() {
    let tmp = TempDir::new("order");
    let dir = tmp.sub("series");
    // Positions 10, 12.5, ... written under names and instance numbers that disagree with them.
    let order = [3u16, 0, 4, 1, 2];
    for (n, &k) in order.iter().enumerate() {
        let mut s = Slice::new("1.2.3.4", 10.0 + 2.5 * k as f64, words(k));
        s.instance = 10 - n as i32;
        write(&dir.join(format!("IM{n:04}")), &s);
    }
    std::fs::write(dir.join("README.txt"), "not a slice").unwrap();
    let (v, info) = loaders::load_with_info(&dir).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(v.dims(), [4, 3, 5]);
    // x: PixelSpacing's column spacing (second value), y: its row spacing.
    assert_eq!(v.spacing(), [0.5, 0.7, 2.5]);
    let want: Vec<i16> = (0..5).flat_map(|k| words(k).into_iter().map(|w| w as i16 - 1024)).collect();
    assert_eq!(v.data().unwrap(), &VoxelData::I16(want));
    assert_eq!(info.format, FileFormat::Dicom { slices: 5 });
    assert_eq!(info.original_type, ScalarType::UInt16);
    assert_eq!(info.data_files.len(), 5);
    let notes = info.notes.join("\n");
    assert!(notes.contains("RescaleIntercept -1024 applied (Hounsfield units): integers, exact in i16"), "{notes}");
    assert!(notes.contains("skipped 1 file(s) that are not DICOM"), "{notes}");
    // Placed in patient space: the first slice's position, rows along +x, columns along +y.
    let p = v.placement();
    assert_eq!((p.origin, p.space), (Some(DVec3::new(-10.0, 20.0, 10.0)), Space::Lps));
    assert_eq!(p.axes, DMat3::IDENTITY);
    let text = info.to_string();
    assert!(text.contains("DICOM series, 5 slices") && text.contains("4 x 3 x 5"), "{text}");

    // The same series written descending along a flipped normal: rows along x, columns along -z
    // (coronal), so the normal is +y and positions step along y.
    let coronal = tmp.sub("coronal");
    for k in 0..3u16 {
        let mut s = Slice::new("1.2.3.5", 0.0, words(k));
        s.orientation = [1.0, 0.0, 0.0, 0.0, 0.0, -1.0];
        s.position = Some([0.0, 5.0 - 2.0 * k as f64, 0.0]);
        write(&coronal.join(format!("c{k}.dcm")), &s);
    }
    let (v, _) = loaders::load_with_info(&coronal).unwrap();
    assert_eq!(v.spacing(), [0.5, 0.7, 2.0]);
    // Ascending along +y: the last-written slice (lowest y) comes first.
    assert_eq!(v.data().unwrap().get(0), (words(2)[0] as i16 - 1024) as f64);
    // Rows run left, columns inferior, slices posterior (LPS space): orientation LIP.
    let p = v.placement();
    assert_eq!(p.axes.col(1), DVec3::NEG_Z);
    assert!((p.axes.col(2) - DVec3::Y).length() < 1e-12);
    assert_eq!(p.orientation_code().as_deref(), Some("LIP"));
    assert_eq!(p.origin, Some(DVec3::new(0.0, 1.0, 0.0)));
}

#[test]
fn transfer_syntaxes_and_rescales() {
    let tmp = TempDir::new("rescale");
    let cases: [(&str, f64, f64, u16, bool, VoxelType); 5] = [
        // Signed 12-bit stored in 16: 0xFFF is -1; the high bits are masked off.
        ("signed", 1.0, 0.0, 12, true, VoxelType::I16),
        ("fraction", 0.5, -10.25, 12, false, VoxelType::F32),
        ("wide", 1.0, -1024.0, 16, false, VoxelType::F32),
        ("unsigned", 1.0, 0.0, 16, false, VoxelType::U16),
        ("scaled", 3.0, 100.0, 12, false, VoxelType::I16),
    ];
    for ts in [uids::EXPLICIT_VR_LITTLE_ENDIAN, uids::IMPLICIT_VR_LITTLE_ENDIAN, EXPLICIT_VR_BIG_ENDIAN] {
        for (name, slope, intercept, bits, signed, ty) in cases {
            let dir = tmp.sub(&format!("{name}-{ts}"));
            let pattern: Vec<u16> = vec![0, 1, 0x0FFF, 0xF7FF, 0x0800, 0xFFFF, 2, 3, 4, 5, 6, 7];
            let mask = if bits == 16 { 0xFFFF } else { (1u32 << bits) - 1 };
            for k in 0..2 {
                let mut s = Slice::new("9.9", k as f64, pattern.clone());
                (s.slope, s.intercept, s.bits_stored, s.signed, s.transfer_syntax) =
                    (slope, intercept, bits, signed, ts);
                write(&dir.join(format!("s{k}")), &s);
            }
            let (v, info) = loaders::load_with_info(&dir).unwrap_or_else(|e| panic!("{name} {ts}: {e}"));
            assert_eq!(v.voxel_type(), ty, "{name} {ts}");
            for (i, &w) in pattern.iter().chain(&pattern).enumerate() {
                let m = w as u32 & mask;
                let stored = if signed && m & (1 << (bits - 1)) != 0 { m as i64 - (1 << bits) } else { m as i64 };
                let want = stored as f64 * slope + intercept;
                assert_eq!(v.data().unwrap().get(i), want as f32 as f64, "{name} {ts} voxel {i}");
            }
            if ty == VoxelType::F32 && slope.fract() != 0.0 {
                assert!(info.notes.iter().any(|n| n.contains("not integral")), "{:?}", info.notes);
            }
            if name == "wide" {
                assert!(info.notes.iter().any(|n| n.contains("fit no 16-bit type")), "{:?}", info.notes);
            }
            let big = ts == EXPLICIT_VR_BIG_ENDIAN;
            assert_eq!(info.endian, Some(if big { loaders::Endian::Big } else { loaders::Endian::Little }));
        }
    }
}

#[test]
fn several_series_in_one_folder() {
    let tmp = TempDir::new("series");
    let dir = tmp.sub("mixed");
    for k in 0..3u16 {
        write(&dir.join(format!("a{k}")), &Slice::new("1.1", k as f64, words(k)));
    }
    for k in 0..2u16 {
        let mut s = Slice::new("2.2", 3.0 * k as f64, words(k + 5));
        s.intercept = 0.0;
        write(&dir.join(format!("b{k}")), &s);
    }
    let (v, info) = loaders::load_with_info(&dir).unwrap();
    assert_eq!(v.dims()[2], 3);
    let notes = info.notes.join("\n");
    assert!(notes.contains("holds 2 series; the largest was taken") && notes.contains("2.2 (2 slices"), "{notes}");
    let (v, _) = loaders::load_dicom_series(&dir, "2.2").unwrap();
    assert_eq!((v.dims()[2], v.spacing()[2]), (2, 3.0));
    assert_eq!(v.data().unwrap().get(0), 500.0);
    let e = volume_error(loaders::load_dicom_series(&dir, "7.7"), &dir);
    assert!(e.contains("no series with SeriesInstanceUID 7.7") && e.contains("1.1 (3 slices, 4x3, CT)"), "{e}");
    // A tie is refused with the list.
    write(&dir.join("b2"), &{
        let mut s = Slice::new("2.2", 6.0, words(7));
        s.intercept = 0.0;
        s
    });
    let e = volume_error(loaders::load_with_info(&dir), &dir);
    assert!(e.contains("more than one has the most slices (3)") && e.contains("series = \"UID\""), "{e}");

    // The scene file names a series.
    let scene = format!(
        "[volume]\nfile = \"{}\"\nseries = \"2.2\"\n[transfer_function]\nopacity = [[0, 1,1,1, 0.5]]\n",
        dir.display()
    );
    let s = Scene::parse(&scene, "t", Path::new("."), Path::new("t.toml")).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(s.volume.dims(), [4, 3, 3]);
    let scene = scene.replace("2.2", "3.3");
    let e = Scene::parse(&scene, "t", Path::new("."), Path::new("t.toml")).unwrap_err().to_string();
    assert!(e.contains("no series with SeriesInstanceUID 3.3"), "{e}");
}

/// Writes a four-slice series after `edit` changes slice k, and returns the load error.
fn refusal(tmp: &TempDir, name: &str, edit: impl Fn(usize, &mut Slice)) -> String {
    let dir = tmp.sub(name);
    for k in 0..4usize {
        let mut s = Slice::new("5.5", 2.0 * k as f64, words(k as u16));
        edit(k, &mut s);
        write(&dir.join(format!("s{k}.dcm")), &s);
    }
    volume_error(loaders::load_with_info(&dir), &dir)
}

#[test]
fn inconsistent_series_are_refused_with_the_numbers() {
    let tmp = TempDir::new("refuse");
    type Edit = Box<dyn Fn(usize, &mut Slice)>;
    let cases: Vec<(&str, Edit, &[&str])> = vec![
        (
            "sizes",
            Box::new(|k, s| {
                if k == 2 {
                    (s.rows, s.columns, s.words) = (2, 2, vec![0; 4]);
                }
            }),
            &["mixed sizes in the series", "s0.dcm has 4x3", "s2.dcm has 2x2"],
        ),
        (
            "missing",
            Box::new(|k, s| {
                if k == 3 {
                    s.position = Some([-10.0, 20.0, 8.0]);
                }
            }),
            &["uneven slice spacing: gaps range from 2 to 4 mm", "between s2.dcm and s3.dcm", "1 slice(s) missing"],
        ),
        (
            "uneven",
            Box::new(|k, s| {
                if k == 1 {
                    s.position = Some([-10.0, 20.0, 2.1]);
                }
            }),
            &["uneven slice spacing", "gaps range from 1.9 to 2.1 mm (mean 2)", "5.0 % off the mean", "1 % tolerance"],
        ),
        (
            "duplicate",
            Box::new(|k, s| {
                if k == 3 {
                    s.position = Some([-10.0, 20.0, 4.0]);
                }
            }),
            &["at the same position 4 along the slice normal"],
        ),
        (
            "tilt",
            Box::new(|k, s| s.position = Some([-10.0, 20.0 + 0.5 * k as f64, 2.0 * k as f64])),
            &["mm off the line through s0.dcm", "14.04 degrees: gantry tilt?"],
        ),
        (
            "sheared",
            Box::new(|_, s| s.orientation = [1.0, 0.0, 0.0, 0.1, 0.99498744, 0.0]),
            &["is not two orthogonal unit vectors"],
        ),
        (
            "no-position",
            Box::new(|k, s| {
                if k == 1 {
                    s.position = None;
                }
            }),
            &["s1.dcm has no ImagePositionPatient"],
        ),
        (
            "orientation",
            Box::new(|k, s| {
                if k == 1 {
                    s.orientation = [1.0, 0.0, 0.0, 0.0, 0.0, 1.0];
                }
            }),
            &["mixed ImageOrientationPatient"],
        ),
        (
            "pixel-format",
            Box::new(|k, s| {
                if k == 1 {
                    s.signed = true;
                }
            }),
            &["mixed pixel formats", "s1.dcm has 16 bits allocated, 12 stored, signed"],
        ),
        (
            "spacing",
            Box::new(|k, s| {
                if k == 1 {
                    s.pixel_spacing = [0.7, 0.6];
                }
            }),
            &["mixed PixelSpacing"],
        ),
    ];
    for (name, edit, phrases) in cases {
        let e = refusal(&tmp, name, edit);
        for p in phrases {
            assert!(e.contains(p), "{name}: `{e}` does not mention `{p}`");
        }
    }
}

#[test]
fn broken_files_are_refused_naming_the_slice() {
    let tmp = TempDir::new("broken");
    // A compressed transfer syntax over native pixel data: the UID patched in place (same length).
    let dir = tmp.sub("rle");
    write(&dir.join("s0"), &Slice::new("6.6", 0.0, words(0)));
    let p = dir.join("s0");
    let bytes = std::fs::read(&p).unwrap();
    let at = bytes.windows(20).position(|w| w == b"1.2.840.10008.1.2.1\0").expect("transfer syntax");
    let mut patched = bytes.clone();
    patched[at..at + 20].copy_from_slice(b"1.2.840.10008.1.2.5\0");
    std::fs::write(&p, &patched).unwrap();
    let e = volume_error(loaders::load_with_info(&dir), &dir);
    assert!(
        e.contains("s0: PixelData is not encapsulated (no fragments) under the compressed transfer syntax 1.2.840.10008.1.2.5 (RLE lossless)"),
        "{e}"
    );
    // An unknown syntax is refused by name, with what is read.
    let unknown = patch(&bytes, b"1.2.840.10008.1.2.1\0", b"1.2.840.10008.1.2.9\0");
    std::fs::write(&p, &unknown).unwrap();
    let e = volume_error(loaders::load_with_info(&dir), &dir);
    assert!(e.contains("s0: transfer syntax 1.2.840.10008.1.2.9 (unknown) is not supported"), "{e}");
    assert!(e.contains("8-bit JPEG baseline or extended, JPEG-LS lossless or near-lossless, and JPEG 2000"), "{e}");

    // Truncated: the pixel data's length claims more than the file holds.
    let dir = tmp.sub("truncated");
    write(&dir.join("t.dcm"), &Slice::new("6.7", 0.0, words(0)));
    let p = dir.join("t.dcm");
    std::fs::write(&p, &bytes[..bytes.len() - 10]).unwrap();
    let e = volume_error(loaders::load_with_info(&dir), &dir);
    assert!(e.contains("t.dcm: element (7FE0,0010)") && e.contains("claims 24 bytes but only 14 remain"), "{e}");
    // The same file alone names itself.
    let e = volume_error(loaders::load_with_info(&p), &p);
    assert!(e.starts_with("element (7FE0,0010)"), "{e}");

    // No DICOM at all.
    let dir = tmp.sub("empty");
    std::fs::write(dir.join("notes.txt"), "hello").unwrap();
    let e = volume_error(loaders::load_with_info(&dir), &dir);
    assert!(e.contains("no DICOM image in the folder (1 file(s): 1 without the DICM magic"), "{e}");

    // `series` on something that is not a folder.
    let scene = format!(
        "[volume]\nfile = \"{}\"\nseries = \"1\"\n[transfer_function]\nopacity = [[0, 1,1,1, 0.5]]\n",
        p.display()
    );
    let e = Scene::parse(&scene, "t", Path::new("."), Path::new("t.toml")).unwrap_err().to_string();
    assert!(e.contains("this is not a folder"), "{e}");
}

/// Small files from pydicom's test data and compressed copies of them (tests/data/dicom/README.md),
/// against values pydicom itself decoded from each (expected.json, written by make_expected.py):
/// exact for the native and lossless syntaxes, within the stated tolerance for lossy JPEG.
#[test]
fn pydicom_test_files() {
    let dir = data_dir();
    let expected: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("expected.json")).expect("expected.json"))
            .expect("json");
    let object = expected.as_object().expect("object");
    assert!(object.len() >= 28);
    let values_of = |name: &str| -> Vec<f64> {
        let want = &object[name];
        let values = match want.get("values_of") {
            Some(other) => &object[other.as_str().unwrap()]["values"],
            None => &want["values"],
        };
        values.as_array().unwrap().iter().map(|d| d.as_f64().unwrap()).collect()
    };
    let mut syntaxes = std::collections::BTreeSet::new();
    for (name, want) in object {
        let (v, info) = loaders::load_with_info(dir.join(name)).unwrap_or_else(|e| panic!("{name}: {e}"));
        let dims: Vec<u64> = want["dims"].as_array().unwrap().iter().map(|d| d.as_u64().unwrap()).collect();
        assert_eq!(v.dims().map(|d| d as u64).to_vec(), dims, "{name}");
        let spacing: Vec<f64> = want["spacing"].as_array().unwrap().iter().map(|d| d.as_f64().unwrap()).collect();
        assert_eq!(v.spacing()[..2], spacing[..], "{name}");
        assert_eq!(v.spacing()[2], want["depth"].as_f64().unwrap(), "{name}");
        let values = values_of(name);
        assert_eq!(values.len() as u64, v.voxel_count(), "{name}");
        let tolerance = want.get("tolerance").map_or(0.0, |t| t.as_f64().unwrap());
        let mut exact = 0usize;
        for (i, &w) in values.iter().enumerate() {
            let got = v.data().unwrap().get(i);
            assert!((got - w).abs() <= tolerance, "{name} voxel {i}: {got}, pydicom {w} (tolerance {tolerance})");
            exact += (got == w) as usize;
        }
        if tolerance > 0.0 {
            // Decoders differ by a rounding step now and then, not everywhere.
            assert!(exact * 10 > values.len() * 9, "{name}: only {exact} of {} voxels exact", values.len());
        }
        assert_eq!(info.format, FileFormat::Dicom { slices: 1 });
        let uid = want["transfer_syntax"].as_str().unwrap();
        syntaxes.insert(uid.to_string());
        let notes = info.notes.join("\n");
        assert!(notes.contains("transfer syntax: ") && notes.contains(&format!("({uid})")), "{name}: {notes}");
        let encoding = match uid {
            "1.2.840.10008.1.2.1.99" => Encoding::Deflate,
            "1.2.840.10008.1.2.5" => Encoding::Rle,
            "1.2.840.10008.1.2.4.70" => Encoding::JpegLossless,
            "1.2.840.10008.1.2.4.50" => Encoding::Jpeg,
            "1.2.840.10008.1.2.4.80" => Encoding::JpegLs,
            "1.2.840.10008.1.2.4.81" => Encoding::JpegLsNearLossless,
            "1.2.840.10008.1.2.4.90" => Encoding::Jpeg2000Lossless,
            "1.2.840.10008.1.2.4.91" => Encoding::Jpeg2000,
            _ => Encoding::Raw,
        };
        assert_eq!(info.encoding, encoding, "{name}");
        assert_eq!(notes.contains("lossy JPEG"), encoding == Encoding::Jpeg, "{name}: {notes}");
        assert_eq!(
            notes.contains("near-lossless JPEG-LS"),
            encoding == Encoding::JpegLsNearLossless,
            "{name}: {notes}"
        );
        // A near-lossless copy stays within its NEAR of the file it was made from, and is not
        // that file (the test would not notice a decoder that ignored NEAR otherwise).
        if let Some(within) = want.get("within") {
            let source = values_of(within["of"].as_str().unwrap());
            let near = within["near"].as_f64().unwrap();
            let largest = values.iter().zip(&source).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
            assert!(
                largest > 0.0 && largest <= near,
                "{name}: differs from its source by up to {largest}, NEAR {near}"
            );
        }
        // Native and deflated values have a byte order; RLE and JPEG fix their own.
        let native = matches!(encoding, Encoding::Raw | Encoding::Deflate);
        assert_eq!(info.endian.is_some(), native && v.voxel_type() != VoxelType::U8, "{name}");
    }
    for uid in [
        "1.2.840.10008.1.2.1.99",
        "1.2.840.10008.1.2.5",
        "1.2.840.10008.1.2.4.70",
        "1.2.840.10008.1.2.4.50",
        "1.2.840.10008.1.2.4.80",
        "1.2.840.10008.1.2.4.81",
        "1.2.840.10008.1.2.4.90",
        "1.2.840.10008.1.2.4.91",
    ] {
        assert!(syntaxes.contains(uid), "no test file in {uid}");
    }
    // 12-bit DCT JPEG is refused by name (jpeg-decoder reads 8-bit DCT only).
    let phrase = "JPEG extended with 12 bits stored is not supported";
    let p = dir.join("refused").join("JPGExtended.dcm");
    let e = volume_error(loaders::load_with_info(&p), &p);
    assert!(e.contains(phrase), "{e}");
    let e = loaders::parse_dicom_header(&std::fs::read(&p).unwrap()).unwrap_err().to_string();
    assert!(e.contains(phrase), "{e}");
}

fn data_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/dicom")
}

fn read_data(name: &str) -> Vec<u8> {
    std::fs::read(data_dir().join(name)).unwrap_or_else(|e| panic!("{name}: {e}"))
}

/// Replaces the one occurrence of `from` in `bytes` by `to`.
fn patch(bytes: &[u8], from: &[u8], to: &[u8]) -> Vec<u8> {
    let at: Vec<usize> = bytes.windows(from.len()).enumerate().filter(|(_, w)| *w == from).map(|(i, _)| i).collect();
    assert_eq!(at.len(), 1, "{from:02x?} occurs {} times", at.len());
    let mut out = bytes[..at[0]].to_vec();
    out.extend_from_slice(to);
    out.extend_from_slice(&bytes[at[0] + from.len()..]);
    out
}

/// The (0028,0010) Rows element of an explicit VR little endian file, with its value.
fn rows_element(rows: u16) -> Vec<u8> {
    let mut e = vec![0x28, 0x00, 0x10, 0x00, b'U', b'S', 2, 0];
    e.extend_from_slice(&rows.to_le_bytes());
    e
}

/// A folder series mixing transfer syntaxes: each file decoded by its own.
#[test]
fn a_series_may_mix_transfer_syntaxes() {
    let tmp = TempDir::new("mixed-syntax");
    let dir = tmp.sub("series");
    // Four copies of MR_small's slice, moved along z by its 0.8 mm thickness.
    for (file, z) in [
        ("MR_small.dcm", "6.6406"),
        ("MR_small_RLE.dcm", "7.4406"),
        ("MR_small_jpeg_lossless.dcm", "8.2406"),
        ("MR_small_jpeg_ls_lossless.dcm", "9.0406"),
    ] {
        let bytes = patch(&read_data(file), b"\\6.6406", format!("\\{z}").as_bytes());
        std::fs::write(dir.join(file), bytes).unwrap();
    }
    let (v, info) = loaders::load_with_info(&dir).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(v.dims(), [64, 64, 4]);
    let (one, _) = loaders::load_with_info(data_dir().join("MR_small.dcm")).unwrap();
    for k in 0..4 {
        for i in 0..64 * 64 {
            assert_eq!(v.data().unwrap().get(k * 64 * 64 + i), one.data().unwrap().get(i), "slice {k} voxel {i}");
        }
    }
    assert_eq!(info.encoding, Encoding::Mixed);
    assert_eq!(info.endian, None);
    let notes = info.notes.join("\n");
    assert!(
        notes.contains(
            "transfer syntaxes (each slice decoded by its own): 1 slice(s) explicit VR little endian \
             (1.2.840.10008.1.2.1), 1 slice(s) JPEG lossless, selection value 1 (1.2.840.10008.1.2.4.70), 1 slice(s) \
             JPEG-LS lossless (1.2.840.10008.1.2.4.80), 1 slice(s) RLE lossless (1.2.840.10008.1.2.5)"
        ),
        "{notes}"
    );
}

/// Compressed files broken in the ways a hostile or damaged file can be: each refused with the
/// file and the problem named, never a panic or an allocation the file cannot back.
#[test]
fn broken_compressed_files_are_refused() {
    let tmp = TempDir::new("broken-compressed");
    let rle = read_data("MR_small_RLE.dcm");
    let jpeg = read_data("MR_small_jpeg_lossless.dcm");
    let deflate = read_data("MR_small_deflate.dcm");
    // MR_small_RLE's RLE header: 2 segments, the first at byte 64; its offset table is [0].
    let header = [2u8, 0, 0, 0, 64, 0, 0, 0];
    let second = |at: u32| {
        let mut h = header.to_vec();
        h.extend_from_slice(&at.to_le_bytes());
        h
    };
    let second_at =
        u32::from_le_bytes(rle[rle.windows(8).position(|w| w == header).unwrap() + 8..][..4].try_into().unwrap());
    let table = [0xFE, 0xFF, 0x00, 0xE0, 4, 0, 0, 0, 0, 0, 0, 0];
    let jpeg_table = [0xFE, 0xFF, 0x00, 0xE0, 0, 0, 0, 0];
    // The JPEG file's one fragment item, whole.
    let fragment = {
        let at = jpeg.windows(8).position(|w| w == jpeg_table).unwrap() + 8;
        let len = u32::from_le_bytes(jpeg[at + 4..at + 8].try_into().unwrap()) as usize;
        jpeg[at..at + 8 + len].to_vec()
    };
    let mut two_images = jpeg_table.to_vec();
    two_images.extend_from_slice(&fragment);
    let mut huge = rows_element(8192);
    huge.extend_from_slice(&[0x28, 0x00, 0x11, 0x00, b'U', b'S', 2, 0, 0x00, 0x20]);
    let cases: Vec<(&str, Vec<u8>, Vec<&str>)> = vec![
        (
            "rle-segments.dcm",
            patch(&rle, &header, &[3, 0, 0, 0, 64, 0, 0, 0]),
            vec!["the RLE header lists 3 segment(s); one sample of 16 bits allocated needs 2"],
        ),
        (
            "rle-missing-segment.dcm",
            patch(&rle, &second(second_at), &second(0x00FF_FFF0)),
            vec!["RLE segment 2 starts at byte 16777200, beyond the frame", "claims more segments than"],
        ),
        ("rle-truncated.dcm", patch(&rle, &second(second_at), &second(100)), vec!["RLE segment 1: truncated"]),
        (
            "rle-rows.dcm",
            patch(&rle, &rows_element(64), &rows_element(32)),
            vec!["RLE segment 1: it holds", "more bytes after the Rows x Columns = 2048 bytes"],
        ),
        (
            "rle-more-rows.dcm",
            patch(&rle, &rows_element(64), &rows_element(65)),
            vec!["RLE segment 1: truncated", "of the Rows x Columns = 4160 bytes"],
        ),
        (
            "rle-table.dcm",
            patch(&rle, &table, &[0xFE, 0xFF, 0x00, 0xE0, 4, 0, 0, 0, 12, 0, 0, 0]),
            vec!["the basic offset table puts the only frame at byte 12"],
        ),
        (
            "rle-frames.dcm",
            patch(&rle, &table, &[0xFE, 0xFF, 0x00, 0xE0, 8, 0, 0, 0, 0, 0, 0, 0, 0xDC, 0x17, 0, 0]),
            vec!["the basic offset table lists 2 frames"],
        ),
        (
            "rle-huge.dcm",
            patch(
                &patch(&rle, &rows_element(64), &huge[..10]),
                &[0x28, 0x00, 0x11, 0x00, b'U', b'S', 2, 0, 64, 0],
                &huge[10..],
            ),
            vec!["fewer than the 2097152 bytes that 8192x8192x1", "need even at the largest compression ratio"],
        ),
        (
            "jpeg-rows.dcm",
            patch(&jpeg, &rows_element(64), &rows_element(32)),
            vec!["the JPEG image is 64x64 but Columns x Rows say 64x32"],
        ),
        (
            "jpeg-two-images.dcm",
            patch(&jpeg, &jpeg_table, &two_images),
            vec!["fragment 2 of 2 starts a JPEG image of its own"],
        ),
        (
            "deflate-truncated.dcm",
            deflate[..deflate.len() - 2000].to_vec(),
            vec!["the deflated data set is corrupt or truncated"],
        ),
    ];
    for (file, bytes, phrases) in cases {
        let dir = tmp.sub(file.trim_end_matches(".dcm"));
        let p = dir.join(file);
        std::fs::write(&p, &bytes).unwrap();
        let e = volume_error(loaders::load_with_info(&dir), &dir);
        // The size check is on the series' files together, the rest on one file.
        if file != "rle-huge.dcm" {
            assert!(e.starts_with(&format!("{file}: ")), "{file}: `{e}` does not name the file");
        }
        for phrase in phrases {
            assert!(e.contains(phrase), "{file}: `{e}` does not mention `{phrase}`");
        }
    }
}

/// An oblique series (rows and columns turned 36.87° about the normal) is placed, not refused.
#[test]
fn an_oblique_series_is_placed() {
    let tmp = TempDir::new("oblique");
    let dir = tmp.sub("series");
    for k in 0..3u16 {
        let mut s = Slice::new("1.2.3.9", 4.0 * k as f64, words(k));
        s.orientation = [0.8, 0.6, 0.0, -0.6, 0.8, 0.0];
        write(&dir.join(format!("s{k}.dcm")), &s);
    }
    let (v, info) = loaders::load_with_info(&dir).unwrap_or_else(|e| panic!("{e}"));
    let p = v.placement();
    assert!((p.axes.col(0) - DVec3::new(0.8, 0.6, 0.0)).length() < 1e-12, "{p:?}");
    assert!((p.axes.col(1) - DVec3::new(-0.6, 0.8, 0.0)).length() < 1e-12, "{p:?}");
    assert!((p.obliquity_degrees() - 36.8699).abs() < 1e-3);
    assert_eq!(v.spacing()[2], 4.0);
    assert!(info.notes.iter().any(|n| n.contains("oblique")), "{:?}", info.notes);
}

/// The JPEG-LS codestream in a DICOM file here: from its SOI to its EOI.
fn jpeg_ls_stream(name: &str) -> Vec<u8> {
    let file = read_data(name);
    let start = file.windows(3).position(|w| w == [0xFF, 0xD8, 0xFF]).expect("SOI");
    let end = file.windows(2).rposition(|w| w == [0xFF, 0xD9]).expect("EOI") + 2;
    file[start..end].to_vec()
}

/// JPEG-LS streams broken one field at a time, and what the decoder does not read: each a
/// clear error naming the field, none a panic. MR_small's stream has a frame header, an LSE
/// preset (MAXVAL 65535, T1 18, T2 67, T3 276, RESET 64) and the scan.
#[test]
fn jpeg_ls_streams_broken_field_by_field_are_refused() {
    use vkdvr::scene::loaders::jpeg_ls::decode;
    let mr = jpeg_ls_stream("MR_small_jpeg_ls_lossless.dcm");
    let frame = [0xFF, 0xF7, 0x00, 0x0B, 0x10, 0x00, 0x40, 0x00, 0x40, 0x01, 0x01, 0x11, 0x00];
    let preset = [0xFF, 0xF8, 0x00, 0x0D, 0x01, 0xFF, 0xFF, 0x00, 0x12, 0x00, 0x43, 0x01, 0x14, 0x00, 0x40];
    let scan = [0xFF, 0xDA, 0x00, 0x08, 0x01, 0x01, 0x00, 0x00, 0x00, 0x00];
    let good = decode(&mr, (64, 64)).expect("MR_small's stream");
    assert_eq!((good.precision, good.near, good.samples.len()), (16, 0, 4096));
    let with_frame = |f: &[u8]| patch(&mr, &frame, f);
    let with_scan = |s: &[u8]| patch(&mr, &scan, s);
    let with_preset = |p: &[u8]| patch(&mr, &preset, p);
    let mut restart = frame.to_vec();
    restart.extend_from_slice(&[0xFF, 0xDD, 0x00, 0x04, 0x00, 0x08]);
    let cut = mr.len() / 2;
    let mut near_200 = jpeg_ls_stream("MR_small_8bit_jpeg_ls_lossless.dcm");
    let sos = near_200.windows(2).position(|w| w == [0xFF, 0xDA]).expect("SOS");
    near_200[sos + 7] = 200;
    type Case<'a> = (&'a str, Vec<u8>, (u32, u32), &'a str);
    let cases: Vec<Case> = vec![
        ("no SOI", mr[2..].to_vec(), (64, 64), "does not start with a JPEG SOI marker"),
        ("size", mr.clone(), (64, 32), "the JPEG-LS image is 64x64 but Columns x Rows say 64x32"),
        (
            "colour",
            with_frame(&[0xFF, 0xF7, 0x00, 0x0B, 0x10, 0x00, 0x40, 0x00, 0x40, 0x03, 1, 0x11, 0]),
            (64, 64),
            "3 components",
        ),
        (
            "precision",
            with_frame(&[0xFF, 0xF7, 0x00, 0x0B, 0x11, 0x00, 0x40, 0x00, 0x40, 0x01, 1, 0x11, 0]),
            (64, 64),
            "17 bits",
        ),
        (
            "DNL height",
            with_frame(&[0xFF, 0xF7, 0x00, 0x0B, 0x10, 0x00, 0x00, 0x00, 0x40, 0x01, 1, 0x11, 0]),
            (64, 0),
            "DNL",
        ),
        ("restart", with_frame(&restart), (64, 64), "restart intervals (DRI)"),
        (
            "palette",
            with_preset(&[0xFF, 0xF8, 0x00, 0x0D, 0x02, 0xFF, 0xFF, 0, 0x12, 0, 0x43, 1, 0x14, 0, 0x40]),
            (64, 64),
            "mapping table",
        ),
        (
            "thresholds",
            with_preset(&[0xFF, 0xF8, 0x00, 0x0D, 0x01, 0xFF, 0xFF, 0x01, 0x2C, 0, 0x43, 1, 0x14, 0, 0x40]),
            (64, 64),
            "threshold T2 = 67 is outside 300..=65535",
        ),
        (
            "RESET",
            with_preset(&[0xFF, 0xF8, 0x00, 0x0D, 0x01, 0xFF, 0xFF, 0, 0x12, 0, 0x43, 1, 0x14, 0, 0x02]),
            (64, 64),
            "RESET is 2",
        ),
        (
            "MAXVAL",
            with_frame(&[0xFF, 0xF7, 0x00, 0x0B, 0x08, 0x00, 0x40, 0x00, 0x40, 0x01, 1, 0x11, 0]),
            (64, 64),
            "MAXVAL 65535 is outside 1..=255",
        ),
        (
            "NEAR against T1",
            with_scan(&[0xFF, 0xDA, 0x00, 0x08, 0x01, 0x01, 0x00, 0xFF, 0x00, 0x00]),
            (64, 64),
            "threshold T1 = 18 is outside 256..=65535",
        ),
        ("NEAR", near_200, (64, 64), "NEAR is 200, above the largest allowed for MAXVAL 255 (127)"),
        (
            "point transform",
            with_scan(&[0xFF, 0xDA, 0x00, 0x08, 0x01, 0x01, 0x00, 0x00, 0x00, 0x02]),
            (64, 64),
            "point transform",
        ),
        (
            "two components in the scan",
            with_scan(&[0xFF, 0xDA, 0x00, 0x08, 0x02, 0x01, 0x00, 0x00, 0x00, 0x00]),
            (64, 64),
            "2 components",
        ),
        ("segment past the end", mr[..frame_at(&mr) + 6].to_vec(), (64, 64), "runs past the end of the stream"),
        ("scan cut short", mr[..cut].to_vec(), (64, 64), "the scan ends before the image does"),
        ("EOI inside the scan", [&mr[..cut], &[0xFF, 0xD9][..]].concat(), (64, 64), "a marker (0xFFD9) ends the scan"),
    ];
    for (what, stream, size, phrase) in cases {
        let e = decode(&stream, size).expect_err(what);
        assert!(e.contains(phrase), "{what}: `{e}` does not say `{phrase}`");
    }

    // In a DICOM file: a lossless syntax over a near-lossless stream, and Rows that disagree.
    let tmp = TempDir::new("broken-jpeg-ls");
    let near = read_data("CT_small_jpeg_ls_near3.dcm");
    let lossless = read_data("MR_small_jpeg_ls_lossless.dcm");
    for (file, bytes, phrase) in [
        (
            "near-as-lossless.dcm",
            patch(&near, b"1.2.840.10008.1.2.4.81", b"1.2.840.10008.1.2.4.80"),
            "the transfer syntax says JPEG-LS lossless but the stream is near-lossless (NEAR = 3)",
        ),
        (
            "rows.dcm",
            patch(&lossless, &rows_element(64), &rows_element(32)),
            "the JPEG-LS image is 64x64 but Columns x Rows say 64x32",
        ),
    ] {
        let dir = tmp.sub(file.trim_end_matches(".dcm"));
        std::fs::write(dir.join(file), &bytes).unwrap();
        let e = volume_error(loaders::load_with_info(&dir), &dir);
        assert!(e.starts_with(&format!("{file}: ")) && e.contains(phrase), "{file}: `{e}`");
    }
}

fn frame_at(stream: &[u8]) -> usize {
    stream.windows(2).position(|w| w == [0xFF, 0xF7]).expect("SOF55")
}

/// The JPEG 2000 codestream in a DICOM file here: its one fragment, from SOC on.
fn jpeg_2000_stream(name: &str) -> Vec<u8> {
    let file = read_data(name);
    let start = file.windows(4).position(|w| w == [0xFF, 0x4F, 0xFF, 0x51]).expect("SOC, SIZ");
    let end = file.windows(2).rposition(|w| w == [0xFF, 0xD9]).expect("EOC") + 2;
    file[start..end].to_vec()
}

/// JPEG 2000 refused where it is broken or not what the file says: a lossy stream under the
/// lossless UID, a size that disagrees with Rows (pydicom's file with four bytes of the stream
/// overwritten forges the width), forged frame headers that would make OpenJPEG allocate, a
/// truncated stream (strict mode: no partial image), and bytes that are no JPEG 2000 at all;
/// a JP2 wrapper is unwrapped to the same image.
#[test]
fn broken_jpeg_2000_is_refused() {
    use vkdvr::scene::loaders::jpeg2000::decode;
    let stream = jpeg_2000_stream("CT_small_j2k_lossless.dcm");
    let image = decode(&stream, (128, 128)).expect("CT_small's stream");
    assert!(image.reversible && image.signed && image.precision == 16, "{image:?}");
    assert!(!decode(&jpeg_2000_stream("CT_small_j2k_lossy.dcm"), (128, 128)).unwrap().reversible);
    // A JP2 wrapper (signature box, then the codestream box) gives the same image.
    let mut jp2 = vec![0, 0, 0, 0x0C, b'j', b'P', b' ', b' ', 0x0D, 0x0A, 0x87, 0x0A];
    jp2.extend_from_slice(&(stream.len() as u32 + 8).to_be_bytes());
    jp2.extend_from_slice(b"jp2c");
    jp2.extend_from_slice(&stream);
    assert_eq!(decode(&jp2, (128, 128)).expect("JP2"), image);
    // Forged frame headers, refused before OpenJPEG allocates for them: 2048 components, and
    // tiles of one sample (16384 of them: OpenJPEG would take ~100 MB).
    let mut components = stream.clone();
    components[40..42].copy_from_slice(&2048u16.to_be_bytes());
    let mut tiles = stream.clone();
    tiles[24..32].copy_from_slice(&[0, 0, 0, 1, 0, 0, 0, 1]);
    for (what, bytes, size, phrase) in [
        ("not JPEG 2000", b"\xFF\xD8\xFF\xF7 not a codestream".to_vec(), (128, 128), "neither a JPEG 2000 codestream"),
        ("size", stream.clone(), (128, 64), "the JPEG 2000 image is 128x128 but Columns x Rows say 128x64"),
        ("truncated", stream[..stream.len() / 2].to_vec(), (128, 128), "decoding the JPEG 2000 stream failed"),
        ("header only", stream[..40].to_vec(), (128, 128), "the JPEG 2000 frame header (SIZ) is cut short"),
        ("SIZ only", stream[..45].to_vec(), (128, 128), "reading the JPEG 2000 header failed"),
        ("components", components, (128, 128), "the JPEG 2000 image has 2048 components"),
        ("tiles", tiles, (128, 128), "has 16384 tiles of 1x1, more than the 64 allowed"),
        ("JP2 without a codestream", jp2[..12].to_vec(), (128, 128), "the JP2 file has no codestream (jp2c) box"),
    ] {
        let e = decode(&bytes, size).expect_err(what);
        assert!(e.contains(phrase), "{what}: `{e}` does not say `{phrase}`");
    }

    let tmp = TempDir::new("broken-jpeg-2000");
    for (file, bytes, phrase) in [
        (
            "lossy-as-lossless.dcm",
            patch(&read_data("CT_small_j2k_lossy.dcm"), b"1.2.840.10008.1.2.4.91", b"1.2.840.10008.1.2.4.90"),
            "the transfer syntax says JPEG 2000 lossless but the stream uses the irreversible 9/7 wavelet",
        ),
        (
            "rows.dcm",
            patch(&read_data("CT_small_j2k_lossless.dcm"), &rows_element(128), &rows_element(64)),
            "the JPEG 2000 image is 128x128 but Columns x Rows say 128x64",
        ),
        (
            "JPEG2000-embedded-sequence-delimiter.dcm",
            std::fs::read(data_dir().join("refused/JPEG2000-embedded-sequence-delimiter.dcm")).unwrap(),
            "the JPEG 2000 image is 3722445056x1024 but Columns x Rows say 256x1024",
        ),
    ] {
        let dir = tmp.sub(file.trim_end_matches(".dcm"));
        std::fs::write(dir.join(file), &bytes).unwrap();
        let e = volume_error(loaders::load_with_info(&dir), &dir);
        assert!(e.starts_with(&format!("{file}: ")) && e.contains(phrase), "{file}: `{e}`");
    }
}

/// JPEG-LS lines of 40000 samples (tests/data/dicom/jls_wide8.dcm, written by GDCM's CharLS):
/// zero, like the line above the first, so the runs grow through the whole J table to 2^15
/// samples a bit; interrupted deep in a run, at a line's last sample, and ending in a step. The
/// same image is written here, sample for sample.
#[test]
fn jpeg_ls_runs_reach_the_end_of_the_j_table() {
    let (v, info) = loaders::load_with_info(data_dir().join("jls_wide8.dcm")).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(info.encoding, Encoding::JpegLs);
    assert_eq!(v.dims(), [40000, 4, 1]);
    let mut want = vec![0.0; 4 * 40000];
    want[40000 + 35000] = 5.0;
    want[2 * 40000 + 39999] = 9.0;
    want[3 * 40000 + 39990..].fill(3.0);
    for (i, w) in want.iter().enumerate() {
        assert_eq!(v.data().unwrap().get(i), *w, "sample {} of line {}", i % 40000, i / 40000);
    }
}
