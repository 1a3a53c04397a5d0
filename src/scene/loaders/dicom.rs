//! DICOM: a series of single-frame slices in one folder, or one slice file.
//!
//! Parsing is dicom-rs's (`dicom-object`); pixel data is decoded here, by hand, for the native
//! (uncompressed) transfer syntaxes only: implicit VR little endian, explicit VR little endian
//! and explicit VR big endian. Compressed syntaxes (JPEG, JPEG-LS, JPEG 2000, RLE, deflate, …)
//! are refused with their name; decompress the series first (e.g. `gdcmconv --raw`, `dcmdjpeg`).
//!
//! # A folder
//!
//! Every regular file in the folder (not in subfolders) that carries the `DICM` magic is read;
//! other files and DICOM files without an image (DICOMDIR, reports) are skipped, and the report
//! says how many. Slices are grouped by SeriesInstanceUID: with several series, the one with the
//! most slices is taken (the others are listed in the notes), a tie is refused with the list, and
//! a scene names one with `series = "UID"`. Within the series:
//!
//! - slices are ordered by the distance of ImagePositionPatient along the slice normal, the cross
//!   product of ImageOrientationPatient's row and column cosines (not by file name or
//!   InstanceNumber);
//! - rows, columns, pixel spacing, orientation and the pixel format must agree in every slice;
//!   two slices at one position, positions off the normal line (gantry tilt) and gaps that differ
//!   by more than [`SPACING_TOLERANCE`] of the mean (a missing slice, say) are refused with the
//!   numbers;
//! - the slice spacing is the mean gap; x spacing is PixelSpacing's column spacing, y its row
//!   spacing;
//! - the volume is placed in patient coordinates (LPS): index x along the row cosine, y along
//!   the column cosine, z along the normal, voxel (0, 0, 0) at the first slice's
//!   ImagePositionPatient; oblique series render through that placement (see
//!   [`crate::scene::placement`]).
//!
//! # Values
//!
//! RescaleSlope and RescaleIntercept (per slice) are applied: Hounsfield units for CT. The
//! result is `i16` when every slope and intercept is an integer and the values fit (CT's usual
//! slope 1, intercept −1024), `u16`/`u8` for unsigned data that needs no rescale, else `f32`.
//! BitsStored below BitsAllocated is masked (and sign-extended for PixelRepresentation 1);
//! 8 and 16 bits allocated, one sample per pixel (MONOCHROME1/2) and one frame per file are
//! supported.
//!
//! # Safety against hostile files
//!
//! Each file is at most [`MAX_FILE_BYTES`]; before the parser sees a file, every element
//! length in it is checked against the bytes that remain (the parser would otherwise allocate
//! what a forged length claims); image sizes go through the usual dimension checks before any
//! voxel is allocated, and the pixel data's length must match Rows × Columns × BitsAllocated.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use dicom_core::dictionary::{DataDictionary, DataDictionaryEntry};
use dicom_core::header::HasLength;
use dicom_core::value::{DicomValueType, PrimitiveValue, Value};
use dicom_core::{Tag, VR};
use dicom_dictionary_std::{tags, StandardDataDictionary};
use dicom_object::file::ReadPreamble;
use dicom_object::{DefaultDicomObject, OpenFileOptions};

use super::common::{
    expected_bytes, file_error, invalid_message, place, short, Encoding, Endian, ParseError, ScalarType,
};
use super::{FileFormat, VolumeInfo};
use crate::error::{Error, Result};
use crate::scene::placement::Space;
use crate::scene::volume::{Volume, VoxelData, MAX_DIMENSION};

/// The largest slice file read (256 MiB: a 16-bit 8192² slice is 128 MiB).
pub const MAX_FILE_BYTES: u64 = 1 << 28;

/// Gaps between consecutive slices may differ from their mean by this fraction of it.
pub const SPACING_TOLERANCE: f64 = 0.01;

/// Positions may stray from the line along the normal by this much (mm), plus
/// [`LATERAL_TOLERANCE_PER_MM`] per mm of distance from the first slice.
const LATERAL_TOLERANCE: f64 = 1e-3;
const LATERAL_TOLERANCE_PER_MM: f64 = 1e-4;

/// ImageOrientationPatient's cosines must be unit length and orthogonal within this.
const COSINE_TOLERANCE: f64 = 1e-3;

const IMPLICIT_LE: &str = "1.2.840.10008.1.2";
const EXPLICIT_LE: &str = "1.2.840.10008.1.2.1";
const EXPLICIT_BE: &str = "1.2.840.10008.1.2.2";

const DEFLATED_LE: &str = "1.2.840.10008.1.2.1.99";

fn unsupported_syntax(uid: &str) -> String {
    format!(
        "transfer syntax {uid} ({}) is not supported: only native (uncompressed) pixel data is read (implicit VR \
         little endian, explicit VR little or big endian); decompress the series first, e.g. with `gdcmconv --raw` \
         or `dcmdjpeg`",
        transfer_syntax_name(uid)
    )
}

/// What a transfer syntax UID is, for the refusal of compressed ones.
fn transfer_syntax_name(uid: &str) -> &'static str {
    match uid {
        DEFLATED_LE => "deflated explicit VR little endian",
        "1.2.840.10008.1.2.4.50" => "JPEG baseline",
        "1.2.840.10008.1.2.4.51" => "JPEG extended",
        "1.2.840.10008.1.2.4.57" | "1.2.840.10008.1.2.4.70" => "JPEG lossless",
        "1.2.840.10008.1.2.4.80" => "JPEG-LS lossless",
        "1.2.840.10008.1.2.4.81" => "JPEG-LS near-lossless",
        "1.2.840.10008.1.2.4.90" => "JPEG 2000 lossless",
        "1.2.840.10008.1.2.4.91" => "JPEG 2000",
        "1.2.840.10008.1.2.4.201" | "1.2.840.10008.1.2.4.202" | "1.2.840.10008.1.2.4.203" => "HTJ2K",
        "1.2.840.10008.1.2.5" => "RLE lossless",
        "1.2.840.10008.1.2.4.100" | "1.2.840.10008.1.2.4.101" | "1.2.840.10008.1.2.4.102" => "MPEG",
        _ => "unknown",
    }
}

/// The header of one slice: what grouping, ordering and decoding need.
#[derive(Debug, Clone)]
struct Slice {
    path: PathBuf,
    series: String,
    transfer_syntax: String,
    rows: u32,
    columns: u32,
    position: Option<[f64; 3]>,
    orientation: Option<[f64; 6]>,
    pixel_spacing: Option<[f64; 2]>,
    slope: f64,
    intercept: f64,
    bits_allocated: u16,
    bits_stored: u16,
    high_bit: u16,
    signed: bool,
    samples: u16,
    photometric: String,
    frames: u32,
    description: Option<String>,
    modality: Option<String>,
    thickness: Option<f64>,
    spacing_between: Option<f64>,
}

impl Slice {
    fn name(&self) -> String {
        self.path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default()
    }

    fn scalar_type(&self) -> ScalarType {
        match (self.bits_allocated, self.signed) {
            (8, false) => ScalarType::UInt8,
            (8, true) => ScalarType::Int8,
            (_, false) => ScalarType::UInt16,
            (_, true) => ScalarType::Int16,
        }
    }
}

/// Whether the first bytes are a DICOM file's (128-byte preamble, then `DICM`).
pub(crate) fn has_dicom_magic(head: &[u8]) -> bool {
    head.len() >= 132 && &head[128..132] == b"DICM"
}

fn read_u16(b: &[u8], at: usize, big: bool) -> Option<u16> {
    let s: [u8; 2] = b.get(at..at + 2)?.try_into().ok()?;
    Some(if big { u16::from_be_bytes(s) } else { u16::from_le_bytes(s) })
}

fn read_u32(b: &[u8], at: usize, big: bool) -> Option<u32> {
    let s: [u8; 4] = b.get(at..at + 4)?.try_into().ok()?;
    Some(if big { u32::from_be_bytes(s) } else { u32::from_le_bytes(s) })
}

/// VRs whose explicit header has two reserved bytes and a 32-bit length.
fn long_vr(vr: &[u8]) -> bool {
    matches!(vr, b"OB" | b"OD" | b"OF" | b"OL" | b"OV" | b"OW" | b"SQ" | b"UC" | b"UN" | b"UR" | b"UT" | b"SV" | b"UV")
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Nest {
    /// Items holding data sets, encoded implicitly or not.
    Sequence { implicit: bool },
    /// Items holding encapsulated pixel-data fragments (bytes).
    Fragments,
}

/// Walks every element header of a file (from `DICM` on) and checks that no defined length
/// exceeds the bytes that remain, so that the parser never allocates what a forged length
/// claims. Returns the transfer syntax UID of the meta group.
fn check_lengths(bytes: &[u8]) -> std::result::Result<String, String> {
    let end = bytes.len();
    let mut pos = 4; // after "DICM"
    let mut transfer_syntax = String::new();
    // The file meta group: explicit VR little endian.
    while read_u16(bytes, pos, false) == Some(0x0002) {
        let element = read_u16(bytes, pos + 2, false).unwrap_or(0);
        let vr = bytes.get(pos + 4..pos + 6).ok_or("the file meta group is truncated")?;
        let (len, header) = if long_vr(vr) {
            (read_u32(bytes, pos + 8, false).ok_or("the file meta group is truncated")?, 12)
        } else {
            (read_u16(bytes, pos + 6, false).ok_or("the file meta group is truncated")? as u32, 8)
        };
        let start = pos + header;
        if len == u32::MAX || len as usize > end.saturating_sub(start) {
            return Err(format!(
                "meta element (0002,{element:04X}) at byte {} claims {len} bytes but only {} remain",
                pos + 128,
                end.saturating_sub(start)
            ));
        }
        if element == 0x0010 {
            transfer_syntax =
                String::from_utf8_lossy(&bytes[start..start + len as usize]).trim_end_matches(['\0', ' ']).to_string();
        }
        pos = start + len as usize;
    }
    let implicit = transfer_syntax == IMPLICIT_LE;
    let big = transfer_syntax == EXPLICIT_BE;
    if transfer_syntax == DEFLATED_LE {
        // The data set is a deflate stream: nothing to walk (and it is refused later).
        return Ok(transfer_syntax);
    }
    let dictionary = StandardDataDictionary;
    let mut stack: Vec<Nest> = Vec::new();
    while pos < end {
        let at = pos + 128;
        let truncated = || format!("the data set is truncated at byte {at}");
        let top = stack.last().copied();
        let here_implicit = match top {
            Some(Nest::Sequence { implicit: i }) => i,
            _ => implicit,
        };
        // Implicit VR (also inside an undefined-length UN) is always little endian.
        let big = big && !here_implicit;
        let group = read_u16(bytes, pos, big).ok_or_else(truncated)?;
        let element = read_u16(bytes, pos + 2, big).ok_or_else(truncated)?;
        let tag = Tag(group, element);
        // Item and delimiter headers have no VR in either encoding.
        let (vr, len, header): (Option<[u8; 2]>, u32, usize) = if group == 0xFFFE || here_implicit {
            (None, read_u32(bytes, pos + 4, big).ok_or_else(truncated)?, 8)
        } else {
            let vr: [u8; 2] = bytes.get(pos + 4..pos + 6).ok_or_else(truncated)?.try_into().map_err(|_| truncated())?;
            if long_vr(&vr) {
                (Some(vr), read_u32(bytes, pos + 8, big).ok_or_else(truncated)?, 12)
            } else {
                (Some(vr), read_u16(bytes, pos + 6, big).ok_or_else(truncated)? as u32, 8)
            }
        };
        let start = pos + header;
        let remaining = end.saturating_sub(start);
        if start > end {
            return Err(truncated());
        }
        match (group, element) {
            (0xFFFE, 0xE0DD) => {
                stack.pop();
                pos = start;
                continue;
            }
            (0xFFFE, 0xE00D) => {
                pos = start;
                continue;
            }
            (0xFFFE, 0xE000) => {
                if len != u32::MAX && len as usize > remaining {
                    return Err(format!("item at byte {at} claims {len} bytes but only {remaining} remain"));
                }
                // A fragment is bytes; an item of a sequence holds elements, walked in turn.
                pos = if top == Some(Nest::Fragments) { start + len as usize } else { start };
                continue;
            }
            _ => {}
        }
        if len == u32::MAX {
            // Undefined length: a sequence, or encapsulated pixel data.
            let nest = match vr {
                Some(vr) if &vr == b"SQ" => Nest::Sequence { implicit: here_implicit },
                // An undefined-length UN is a sequence encoded in implicit VR little endian.
                Some(vr) if &vr == b"UN" => Nest::Sequence { implicit: true },
                Some(_) => Nest::Fragments,
                None if tag == tags::PIXEL_DATA => Nest::Fragments,
                None => Nest::Sequence { implicit: here_implicit },
            };
            stack.push(nest);
            pos = start;
            continue;
        }
        if len as usize > remaining {
            return Err(format!(
                "element ({group:04X},{element:04X}) at byte {at} claims {len} bytes but only {remaining} remain"
            ));
        }
        let is_sequence = match vr {
            Some(vr) => &vr == b"SQ",
            None => dictionary.by_tag(tag).is_some_and(|e| e.vr().relaxed() == VR::SQ),
        };
        // A defined-length sequence's items follow in place; anything else is skipped.
        pos = if is_sequence { start } else { start + len as usize };
    }
    Ok(transfer_syntax)
}

/// Reads one file (size-checked) and parses it, up to the pixel data unless `pixels`.
fn open(path: &Path, pixels: bool) -> std::result::Result<DefaultDicomObject, String> {
    let (_, len) = super::common::open(path, "the file")?;
    if len > MAX_FILE_BYTES {
        return Err(format!("{len} bytes is larger than the {MAX_FILE_BYTES} bytes accepted for one slice"));
    }
    let bytes = std::fs::read(path).map_err(|e| format!("reading failed: {e}"))?;
    parse(&bytes, pixels)
}

/// Parses a whole file's bytes (preamble included), every element length checked first.
fn parse(bytes: &[u8], pixels: bool) -> std::result::Result<DefaultDicomObject, String> {
    if !has_dicom_magic(bytes) {
        return Err("not a DICOM file: no `DICM` after the 128-byte preamble".into());
    }
    let transfer_syntax = check_lengths(&bytes[128..])?;
    if transfer_syntax == DEFLATED_LE {
        // dicom-object is built without its inflater: refuse by name, as the other compressed ones.
        return Err(unsupported_syntax(&transfer_syntax));
    }
    let options = OpenFileOptions::new().read_preamble(ReadPreamble::Never);
    let options = if pixels { options } else { options.read_until(tags::PIXEL_DATA) };
    options.from_reader(&bytes[128..]).map_err(|e| format!("not a readable DICOM file: {e}"))
}

/// What [`parse_dicom_header`] found in one slice file.
#[derive(Debug, Clone, PartialEq)]
pub struct DicomHeader {
    /// SeriesInstanceUID.
    pub series: String,
    /// The transfer syntax UID (only native ones are accepted).
    pub transfer_syntax: String,
    /// Columns (x) and Rows (y).
    pub columns: u32,
    /// Rows (y).
    pub rows: u32,
    /// BitsAllocated (8 or 16).
    pub bits_allocated: u16,
    /// ImagePositionPatient, if present.
    pub position: Option<[f64; 3]>,
}

/// Parses the header of one DICOM slice file from its bytes (preamble included) and checks
/// that its pixel format is one this loader decodes. Public so fuzzers and tools can drive it
/// without files; `Ok(None)` is a DICOM file without an image.
pub fn parse_dicom_header(bytes: &[u8]) -> std::result::Result<Option<DicomHeader>, ParseError> {
    let obj = parse(bytes, false).map_err(ParseError)?;
    let Some(slice) = slice_of(&obj, Path::new("")).map_err(ParseError)? else { return Ok(None) };
    check_format(&slice).map_err(ParseError)?;
    Ok(Some(DicomHeader {
        series: slice.series,
        transfer_syntax: slice.transfer_syntax,
        columns: slice.columns,
        rows: slice.rows,
        bits_allocated: slice.bits_allocated,
        position: slice.position,
    }))
}

fn text(obj: &DefaultDicomObject, tag: Tag) -> Option<String> {
    let s = obj.get(tag)?.to_str().ok()?;
    let s = s.trim_matches(|c: char| c == '\0' || c.is_whitespace());
    (!s.is_empty()).then(|| s.to_string())
}

fn numbers(obj: &DefaultDicomObject, tag: Tag, name: &str) -> std::result::Result<Option<Vec<f64>>, String> {
    let Some(e) = obj.get(tag) else { return Ok(None) };
    if e.value().primitive().is_some_and(|p| p.is_empty()) {
        return Ok(None);
    }
    let v = e.to_multi_float64().map_err(|_| format!("{name} `{}` is not a list of numbers", lossy(obj, tag)))?;
    if let Some(bad) = v.iter().find(|x| !x.is_finite()) {
        return Err(format!("{name} holds {bad}"));
    }
    Ok(Some(v))
}

fn lossy(obj: &DefaultDicomObject, tag: Tag) -> String {
    obj.get(tag).and_then(|e| e.to_str().ok().map(|s| s.into_owned())).unwrap_or_default()
}

fn fixed<const N: usize>(
    obj: &DefaultDicomObject,
    tag: Tag,
    name: &str,
) -> std::result::Result<Option<[f64; N]>, String> {
    match numbers(obj, tag, name)? {
        None => Ok(None),
        Some(v) => {
            <[f64; N]>::try_from(v.as_slice()).map(Some).map_err(|_| format!("{name} has {} values, not {N}", v.len()))
        }
    }
}

fn single(obj: &DefaultDicomObject, tag: Tag, name: &str) -> std::result::Result<Option<f64>, String> {
    match numbers(obj, tag, name)? {
        None => Ok(None),
        Some(v) => v.first().copied().map(Some).ok_or_else(|| format!("{name} is empty")),
    }
}

fn integer(obj: &DefaultDicomObject, tag: Tag, name: &str) -> std::result::Result<Option<u32>, String> {
    match single(obj, tag, name)? {
        None => Ok(None),
        Some(v) if v >= 0.0 && v.fract() == 0.0 && v <= u32::MAX as f64 => Ok(Some(v as u32)),
        Some(v) => Err(format!("{name} is {v}, not a non-negative integer")),
    }
}

fn required(obj: &DefaultDicomObject, tag: Tag, name: &str) -> std::result::Result<u32, String> {
    integer(obj, tag, name)?.ok_or_else(|| format!("no {name}"))
}

fn small(obj: &DefaultDicomObject, tag: Tag, name: &str) -> std::result::Result<Option<u16>, String> {
    match integer(obj, tag, name)? {
        None => Ok(None),
        Some(v) => u16::try_from(v).map(Some).map_err(|_| format!("{name} is {v}")),
    }
}

/// The header of one file, or `None` when it is DICOM but holds no image (DICOMDIR, reports).
fn read_slice(path: &Path) -> std::result::Result<Option<Slice>, String> {
    slice_of(&open(path, false)?, path)
}

fn slice_of(obj: &DefaultDicomObject, path: &Path) -> std::result::Result<Option<Slice>, String> {
    if obj.meta().media_storage_sop_class_uid().trim_end_matches('\0') == "1.2.840.10008.1.3.10" {
        return Ok(None); // DICOMDIR
    }
    if obj.get(tags::ROWS).is_none() && obj.get(tags::COLUMNS).is_none() {
        return Ok(None);
    }
    let transfer_syntax = obj.meta().transfer_syntax().trim_end_matches(['\0', ' ']).to_string();
    let rows = required(obj, tags::ROWS, "Rows")?;
    let columns = required(obj, tags::COLUMNS, "Columns")?;
    let bits_allocated = small(obj, tags::BITS_ALLOCATED, "BitsAllocated")?.ok_or("no BitsAllocated")?;
    let bits_stored = small(obj, tags::BITS_STORED, "BitsStored")?.unwrap_or(bits_allocated);
    let high_bit = small(obj, tags::HIGH_BIT, "HighBit")?.unwrap_or(bits_stored.saturating_sub(1));
    let signed = match small(obj, tags::PIXEL_REPRESENTATION, "PixelRepresentation")? {
        None | Some(0) => false,
        Some(1) => true,
        Some(other) => return Err(format!("PixelRepresentation is {other}; expected 0 (unsigned) or 1 (signed)")),
    };
    let slope = single(obj, tags::RESCALE_SLOPE, "RescaleSlope")?.unwrap_or(1.0);
    let intercept = single(obj, tags::RESCALE_INTERCEPT, "RescaleIntercept")?.unwrap_or(0.0);
    if slope == 0.0 {
        return Err("RescaleSlope is 0".into());
    }
    let series = text(obj, tags::SERIES_INSTANCE_UID).ok_or("no SeriesInstanceUID")?;
    Ok(Some(Slice {
        path: path.to_path_buf(),
        series,
        transfer_syntax,
        rows,
        columns,
        position: fixed::<3>(obj, tags::IMAGE_POSITION_PATIENT, "ImagePositionPatient")?,
        orientation: fixed::<6>(obj, tags::IMAGE_ORIENTATION_PATIENT, "ImageOrientationPatient")?,
        pixel_spacing: fixed::<2>(obj, tags::PIXEL_SPACING, "PixelSpacing")?,
        slope,
        intercept,
        bits_allocated,
        bits_stored,
        high_bit,
        signed,
        samples: small(obj, tags::SAMPLES_PER_PIXEL, "SamplesPerPixel")?.unwrap_or(1),
        photometric: text(obj, tags::PHOTOMETRIC_INTERPRETATION).unwrap_or_else(|| "MONOCHROME2".into()),
        frames: integer(obj, tags::NUMBER_OF_FRAMES, "NumberOfFrames")?.unwrap_or(1),
        description: text(obj, tags::SERIES_DESCRIPTION),
        modality: text(obj, tags::MODALITY),
        thickness: single(obj, tags::SLICE_THICKNESS, "SliceThickness")?,
        spacing_between: single(obj, tags::SPACING_BETWEEN_SLICES, "SpacingBetweenSlices")?,
    }))
}

/// Checks what decoding supports, for one slice.
fn check_format(s: &Slice) -> std::result::Result<(), String> {
    if ![IMPLICIT_LE, EXPLICIT_LE, EXPLICIT_BE].contains(&s.transfer_syntax.as_str()) {
        return Err(unsupported_syntax(&s.transfer_syntax));
    }
    if s.samples != 1 || !matches!(s.photometric.as_str(), "MONOCHROME1" | "MONOCHROME2") {
        return Err(format!(
            "{} with {} sample(s) per pixel is not a scalar image (MONOCHROME1 or MONOCHROME2 with 1 sample)",
            s.photometric, s.samples
        ));
    }
    if s.frames != 1 {
        return Err(format!(
            "NumberOfFrames is {}: multi-frame images are not supported (one slice per file)",
            s.frames
        ));
    }
    if !matches!(s.bits_allocated, 8 | 16) {
        return Err(format!("BitsAllocated {} is not supported (8 or 16)", s.bits_allocated));
    }
    if s.bits_stored == 0 || s.bits_stored > s.bits_allocated || s.high_bit + 1 != s.bits_stored {
        return Err(format!(
            "BitsStored {} with HighBit {} in {} bits allocated is not supported (HighBit must be BitsStored - 1)",
            s.bits_stored, s.high_bit, s.bits_allocated
        ));
    }
    for (name, v) in [("Rows", s.rows), ("Columns", s.columns)] {
        if v == 0 || v > MAX_DIMENSION {
            return Err(format!("{name} is {v}; it must be in 1..={MAX_DIMENSION}"));
        }
    }
    Ok(())
}

/// Decodes one slice's stored values (masked and sign-extended as BitsStored says).
fn decode_pixels(s: &Slice, out: &mut Vec<i32>) -> std::result::Result<(), String> {
    let obj = open(&s.path, true)?;
    let count = s.rows as usize * s.columns as usize;
    let element = obj.get(tags::PIXEL_DATA).ok_or("no PixelData")?;
    let primitive = match element.value() {
        Value::Primitive(p) => p,
        Value::PixelSequence(_) => {
            return Err("PixelData is encapsulated (compressed fragments) under a native transfer syntax".into())
        }
        Value::Sequence(_) => return Err("PixelData is a sequence".into()),
    };
    let bits = s.bits_stored as u32;
    let mask: u32 = if bits >= 32 { u32::MAX } else { (1u32 << bits) - 1 };
    let finish = |raw: u32| -> i32 {
        let v = raw & mask;
        if s.signed && v & (1 << (bits - 1)) != 0 {
            v as i32 - (1i32 << bits)
        } else {
            v as i32
        }
    };
    let big = s.transfer_syntax == EXPLICIT_BE;
    let bytes_per = s.bits_allocated as usize / 8;
    let wrong = |found: usize| {
        format!(
            "PixelData holds {found} bytes; Rows x Columns x BitsAllocated/8 = {} x {} x {bytes_per} = {}",
            s.rows,
            s.columns,
            count * bytes_per
        )
    };
    out.try_reserve(count).map_err(|_| format!("cannot allocate {count} voxels"))?;
    match primitive {
        PrimitiveValue::U8(b) => {
            let need = count * bytes_per;
            // An odd byte count is padded to even.
            if !(b.len() == need || (need % 2 == 1 && b.len() == need + 1)) {
                return Err(wrong(b.len()));
            }
            if bytes_per == 1 {
                out.extend(b[..need].iter().map(|&v| finish(v as u32)));
            } else {
                out.extend(b[..need].chunks_exact(2).map(|w| {
                    let v = if big { u16::from_be_bytes([w[0], w[1]]) } else { u16::from_le_bytes([w[0], w[1]]) };
                    finish(v as u32)
                }));
            }
        }
        PrimitiveValue::U16(w) => {
            if w.len() != count || bytes_per != 2 {
                return Err(wrong(w.len() * 2));
            }
            out.extend(w.iter().map(|&v| finish(v as u32)));
        }
        PrimitiveValue::I16(w) => {
            if w.len() != count || bytes_per != 2 {
                return Err(wrong(w.len() * 2));
            }
            out.extend(w.iter().map(|&v| finish(v as u16 as u32)));
        }
        other => return Err(format!("PixelData has an unexpected value type ({:?})", other.value_type())),
    }
    Ok(())
}

fn name_of(p: &Path) -> String {
    p.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default()
}

fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
}

fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

fn sub(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

/// A distance in millimetres, to a tenth of a micrometre (positions come as decimal text).
fn mm(v: f64) -> String {
    let s = format!("{v:.4}");
    let s = s.trim_end_matches('0').trim_end_matches('.');
    if s == "-0" {
        "0".into()
    } else {
        s.to_string()
    }
}

fn fmt3(v: [f64; 3]) -> String {
    format!("({}, {}, {})", short(v[0]), short(v[1]), short(v[2]))
}

/// The row and column cosines, checked to be orthogonal unit vectors.
fn cosines(o: [f64; 6]) -> std::result::Result<([f64; 3], [f64; 3]), String> {
    let row = [o[0], o[1], o[2]];
    let col = [o[3], o[4], o[5]];
    let (lr, lc) = (dot(row, row).sqrt(), dot(col, col).sqrt());
    if (lr - 1.0).abs() > COSINE_TOLERANCE
        || (lc - 1.0).abs() > COSINE_TOLERANCE
        || dot(row, col).abs() > COSINE_TOLERANCE
    {
        return Err(format!("ImageOrientationPatient {} {} is not two orthogonal unit vectors", fmt3(row), fmt3(col)));
    }
    Ok((row.map(|c| c / lr), col.map(|c| c / lc)))
}

/// Lists the series found, for errors and notes.
fn describe_series(groups: &BTreeMap<String, Vec<Slice>>) -> String {
    groups
        .iter()
        .map(|(uid, slices)| {
            let first = &slices[0];
            let what = [first.modality.clone(), first.description.clone()].into_iter().flatten().collect::<Vec<_>>();
            let what = if what.is_empty() { String::new() } else { format!(", {}", what.join(" ")) };
            format!(
                "{uid} ({} slice{}, {}x{}{what})",
                slices.len(),
                if slices.len() == 1 { "" } else { "s" },
                first.columns,
                first.rows
            )
        })
        .collect::<Vec<_>>()
        .join("; ")
}

/// Loads a DICOM series from a folder (see the module documentation); `series` picks one by
/// SeriesInstanceUID.
pub fn load_series(dir: &Path, series: Option<&str>) -> Result<(Volume, VolumeInfo)> {
    let err = file_error(dir);
    let entries = std::fs::read_dir(dir).map_err(|e| err(format!("the folder cannot be read: {e}")))?;
    let mut files = Vec::new();
    for entry in entries {
        let entry = entry.map_err(|e| err(format!("the folder cannot be read: {e}")))?;
        let path = entry.path();
        if entry.file_type().map(|t| t.is_file()).unwrap_or(false) {
            files.push(path);
            if files.len() > MAX_DIMENSION as usize * 4 {
                return Err(err(format!("more than {} files in the folder", MAX_DIMENSION as usize * 4)));
            }
        }
    }
    files.sort();
    let mut not_dicom = 0usize;
    let mut no_image = 0usize;
    let mut groups: BTreeMap<String, Vec<Slice>> = BTreeMap::new();
    for path in &files {
        let head = super::common::read_prefix(path, 132).map_err(|e| err(format!("{}: {e}", name_of(path))))?;
        if !has_dicom_magic(&head) {
            not_dicom += 1;
            continue;
        }
        match read_slice(path).map_err(|e| err(format!("{}: {e}", name_of(path))))? {
            Some(slice) => groups.entry(slice.series.clone()).or_default().push(slice),
            None => no_image += 1,
        }
    }
    if groups.is_empty() {
        return Err(err(format!(
            "no DICOM image in the folder ({} file(s): {not_dicom} without the DICM magic, {no_image} DICOM without \
             an image)",
            files.len()
        )));
    }
    let mut notes = Vec::new();
    if not_dicom + no_image > 0 {
        notes.push(format!(
            "skipped {not_dicom} file(s) that are not DICOM and {no_image} DICOM file(s) without an image"
        ));
    }
    let listing = describe_series(&groups);
    let chosen = match series {
        Some(uid) => groups
            .remove(uid)
            .ok_or_else(|| err(format!("no series with SeriesInstanceUID {uid} in the folder; it holds {listing}")))?,
        None if groups.len() == 1 => groups.into_values().next().unwrap_or_default(),
        None => {
            let most = groups.values().map(Vec::len).max().unwrap_or(0);
            if groups.values().filter(|s| s.len() == most).count() > 1 {
                return Err(err(format!(
                    "the folder holds {} series and more than one has the most slices ({most}): name one with \
                     `series = \"UID\"`; they are {listing}",
                    groups.len()
                )));
            }
            notes.push(format!(
                "the folder holds {} series; the largest was taken (name another with `series = \"UID\"`): {listing}",
                groups.len()
            ));
            let uid = groups.iter().find(|(_, s)| s.len() == most).map(|(u, _)| u.clone()).unwrap_or_default();
            groups.remove(&uid).unwrap_or_default()
        }
    };
    let files_read: Vec<PathBuf> = chosen.iter().map(|s| s.path.clone()).collect();
    build(dir, chosen, notes, files_read, true)
}

/// Loads one DICOM slice file as a volume one voxel deep.
pub fn load_file(path: &Path) -> Result<(Volume, VolumeInfo)> {
    let err = file_error(path);
    let slice = read_slice(path)
        .map_err(&err)?
        .ok_or_else(|| err("a DICOM file without an image (no Rows or Columns)".into()))?;
    build(path, vec![slice], Vec::new(), Vec::new(), false)
}

/// Orders, checks and decodes the slices of one series; `origin` names the folder (or file)
/// in errors.
fn build(
    origin: &Path,
    mut slices: Vec<Slice>,
    mut notes: Vec<String>,
    data_files: Vec<PathBuf>,
    folder: bool,
) -> Result<(Volume, VolumeInfo)> {
    let err = file_error(origin);
    let prefix = |s: &Slice| if folder { format!("{}: ", s.name()) } else { String::new() };
    for s in &slices {
        check_format(s).map_err(|e| err(format!("{}{e}", prefix(s))))?;
    }
    let first = slices[0].clone();
    // Everything but the position and the rescale must agree across the series.
    for s in &slices[1..] {
        let differs = |what: &str, a: String, b: String| {
            err(format!("mixed {what} in the series: {} has {a}, {} has {b}", first.name(), s.name()))
        };
        if (s.rows, s.columns) != (first.rows, first.columns) {
            return Err(differs(
                "sizes",
                format!("{}x{}", first.columns, first.rows),
                format!("{}x{}", s.columns, s.rows),
            ));
        }
        let format = |x: &Slice| {
            format!(
                "{} bits allocated, {} stored, {}, {}, transfer syntax {}",
                x.bits_allocated,
                x.bits_stored,
                if x.signed { "signed" } else { "unsigned" },
                x.photometric,
                x.transfer_syntax
            )
        };
        if (s.bits_allocated, s.bits_stored, s.signed, &s.photometric)
            != (first.bits_allocated, first.bits_stored, first.signed, &first.photometric)
        {
            return Err(differs("pixel formats", format(&first), format(s)));
        }
        let close = |a: &[f64], b: &[f64], tol: f64| a.iter().zip(b).all(|(x, y)| (x - y).abs() <= tol);
        match (first.pixel_spacing, s.pixel_spacing) {
            (Some(a), Some(b)) if close(&a, &b, 1e-4 * a[0].abs().max(a[1].abs())) => {}
            (None, None) => {}
            (a, b) => return Err(differs("PixelSpacing", format!("{a:?}"), format!("{b:?}"))),
        }
        match (first.orientation, s.orientation) {
            (Some(a), Some(b)) if close(&a, &b, 1e-4) => {}
            (None, None) => {}
            (a, b) => return Err(differs("ImageOrientationPatient", format!("{a:?}"), format!("{b:?}"))),
        }
    }
    let (sy, sx) = match first.pixel_spacing {
        Some([r, c]) => {
            if !(r.is_finite() && r > 0.0 && c.is_finite() && c > 0.0) {
                return Err(err(format!("PixelSpacing {r}\\{c} must be positive")));
            }
            (r, c)
        }
        None => {
            notes.push("no PixelSpacing: 1 x 1 assumed in the slice plane".into());
            (1.0, 1.0)
        }
    };
    let (row, col) = match first.orientation {
        Some(o) => cosines(o).map_err(&err)?,
        None => {
            if slices.len() > 1 {
                return Err(err(format!(
                    "{} has no ImageOrientationPatient: the slices cannot be ordered",
                    first.name()
                )));
            }
            notes
                .push("no ImageOrientationPatient: the slice is taken as axial (rows along x, columns along y)".into());
            ([1.0, 0.0, 0.0], [0.0, 1.0, 0.0])
        }
    };
    let normal = cross(row, col);
    let sz = if slices.len() == 1 {
        match first.spacing_between.or(first.thickness).filter(|t| t.is_finite() && *t > 0.0) {
            Some(t) => {
                notes.push(format!("one slice: its depth is {} (SpacingBetweenSlices or SliceThickness)", short(t)));
                t
            }
            None => {
                notes.push("one slice without SliceThickness: its depth is taken as 1".into());
                1.0
            }
        }
    } else {
        let mut keyed = Vec::with_capacity(slices.len());
        for s in slices.drain(..) {
            let p = s.position.ok_or_else(|| {
                err(format!("{} has no ImagePositionPatient: the slices cannot be ordered", s.name()))
            })?;
            keyed.push((dot(normal, p), p, s));
        }
        keyed.sort_by(|a, b| a.0.total_cmp(&b.0));
        for w in keyed.windows(2) {
            if (w[1].0 - w[0].0).abs() <= LATERAL_TOLERANCE {
                return Err(err(format!(
                    "{} and {} are at the same position {} along the slice normal: duplicate or inconsistent slices",
                    w[0].2.name(),
                    w[1].2.name(),
                    short(w[0].0)
                )));
            }
        }
        let (d0, p0) = (keyed[0].0, keyed[0].1);
        for (d, p, s) in &keyed[1..] {
            let along = d - d0;
            let offset = sub(*p, p0);
            let lateral = sub(offset, normal.map(|c| c * along));
            let off = dot(lateral, lateral).sqrt();
            if off > LATERAL_TOLERANCE + LATERAL_TOLERANCE_PER_MM * along.abs() {
                return Err(err(format!(
                    "{} is {} mm off the line through {} along the slice normal {} ({:.2} degrees: gantry tilt?); \
                     sheared stacks are not supported",
                    s.name(),
                    mm(off),
                    keyed[0].2.name(),
                    fmt3(normal),
                    off.atan2(along.abs()).to_degrees()
                )));
            }
        }
        let n = keyed.len();
        let gaps: Vec<f64> = keyed.windows(2).map(|w| w[1].0 - w[0].0).collect();
        let mean = (keyed[n - 1].0 - d0) / (n - 1) as f64;
        let mut sorted = gaps.clone();
        sorted.sort_by(f64::total_cmp);
        let median = sorted[sorted.len() / 2];
        let (worst, dev) = gaps.iter().enumerate().map(|(i, g)| (i, (g - mean).abs())).fold((0, 0.0), |best, x| {
            if x.1 > best.1 {
                x
            } else {
                best
            }
        });
        if dev > SPACING_TOLERANCE * mean {
            let g = gaps[worst];
            let ratio = g / median;
            let hint =
                if ratio > 1.5 { format!("; about {:.0} slice(s) missing there?", ratio - 1.0) } else { String::new() };
            return Err(err(format!(
                "uneven slice spacing: gaps range from {} to {} mm (mean {}); the gap of {} mm between {} and {} is \
                 {:.1} % off the mean, beyond the {} % tolerance{hint}",
                mm(sorted[0]),
                mm(sorted[sorted.len() - 1]),
                mm(mean),
                mm(g),
                keyed[worst].2.name(),
                keyed[worst + 1].2.name(),
                100.0 * dev / mean,
                100.0 * SPACING_TOLERANCE
            )));
        }
        if let Some(t) = first.spacing_between.filter(|t| (t - mean).abs() > SPACING_TOLERANCE * mean) {
            notes.push(format!(
                "SpacingBetweenSlices says {} but the positions are {} apart: the positions were used",
                short(t),
                short(mean)
            ));
        }
        notes.push(format!(
            "{n} slices ordered by ImagePositionPatient along the normal {}; spacing {} (gaps {} to {})",
            fmt3(normal),
            short(mean),
            short(sorted[0]),
            short(sorted[sorted.len() - 1])
        ));
        slices = keyed.into_iter().map(|(_, _, s)| s).collect();
        mean
    };
    // Placed in patient space (LPS): rows of the image run along the row cosine, columns along
    // the column cosine, slices along the normal in the order they were sorted.
    let directions = [row.map(|c| c * sx), col.map(|c| c * sy), normal.map(|c| c * sz)];
    let (_, placement, orientation_notes) =
        place(&directions, slices[0].position, Space::Lps, "ImageOrientationPatient").map_err(&err)?;
    notes.extend(orientation_notes);
    if slices[0].position.is_none() {
        notes.push("no ImagePositionPatient: the volume is centred on the origin of patient space".into());
    }
    if first.photometric == "MONOCHROME1" {
        notes.push("MONOCHROME1 (dark means high on display): the values are used as stored, not inverted".into());
    }
    let dims = [first.columns, first.rows, super::common::dim_u32(slices.len() as u64, 2).map_err(&err)?];
    let original = first.scalar_type();
    expected_bytes(dims, ScalarType::Float32).map_err(&err)?;
    let data_bytes = expected_bytes(dims, original).map_err(&err)?;
    // The slices' files must at least hold the voxels before room is made for them.
    let on_disk = super::common::files_len(&slices.iter().map(|s| s.path.as_path()).collect::<Vec<_>>());
    if on_disk < data_bytes {
        return Err(err(format!(
            "the slice file(s) hold {on_disk} bytes, fewer than the {data_bytes} bytes of {}x{}x{} {original} voxels",
            dims[0], dims[1], dims[2]
        )));
    }
    let mut raw = Vec::new();
    let voxels = dims.iter().map(|&d| d as usize).product::<usize>();
    raw.try_reserve_exact(voxels).map_err(|_| err(format!("cannot allocate {voxels} voxels")))?;
    for s in &slices {
        decode_pixels(s, &mut raw).map_err(|e| err(format!("{}{e}", prefix(s))))?;
    }
    let per_slice = first.rows as usize * first.columns as usize;
    let (data, value_notes) = rescale(&raw, &slices, per_slice, original);
    notes.extend(value_notes);
    let name = origin
        .file_name()
        .map(|n| {
            let n = n.to_string_lossy();
            n.strip_suffix(".dcm").map(str::to_string).unwrap_or_else(|| n.to_string())
        })
        .unwrap_or_default();
    let spacing = [sx, sy, sz];
    let volume = Volume::new(name, dims, spacing, data)
        .and_then(|v| v.with_placement(placement))
        .map_err(|e| Error::VolumeFile { path: origin.to_path_buf(), problem: invalid_message(&e) })?;
    let file_bytes = super::common::files_len(&slices.iter().map(|s| s.path.as_path()).collect::<Vec<_>>());
    let info = VolumeInfo {
        path: origin.to_path_buf(),
        format: FileFormat::Dicom { slices: dims[2] },
        encoding: Encoding::Raw,
        data_files,
        original_type: original,
        stored_type: volume.voxel_type(),
        endian: (first.bits_allocated > 8).then_some(if first.transfer_syntax == EXPLICIT_BE {
            Endian::Big
        } else {
            Endian::Little
        }),
        dims,
        spacing,
        placement: *volume.placement(),
        value_range: volume.value_range(),
        data_bytes,
        file_bytes,
        memory_bytes: volume.size_bytes(),
        notes,
    };
    Ok((volume, info))
}

/// Applies each slice's RescaleSlope/Intercept and picks the voxel type: integers in range
/// stay integers (i16 first), anything else is f32.
fn rescale(raw: &[i32], slices: &[Slice], per_slice: usize, original: ScalarType) -> (VoxelData, Vec<String>) {
    let identity = slices.iter().all(|s| s.slope == 1.0 && s.intercept == 0.0);
    let integral = slices.iter().all(|s| {
        s.slope.fract() == 0.0 && s.intercept.fract() == 0.0 && s.slope.abs() < 65536.0 && s.intercept.abs() < 1e9
    });
    let slope_of = |i: usize| (slices[i / per_slice].slope, slices[i / per_slice].intercept);
    let first = &slices[0];
    let uniform = slices.iter().all(|s| s.slope == first.slope && s.intercept == first.intercept);
    let how = if identity {
        String::new()
    } else if uniform {
        format!(
            "RescaleSlope {} and RescaleIntercept {} applied{}",
            short(first.slope),
            short(first.intercept),
            if first.modality.as_deref() == Some("CT") { " (Hounsfield units)" } else { "" }
        )
    } else {
        "RescaleSlope and RescaleIntercept (differing between slices) applied".to_string()
    };
    if integral {
        let value = |i: usize| {
            let (s, b) = slope_of(i);
            raw[i] as i64 * s as i64 + b as i64
        };
        let (lo, hi) = (0..raw.len()).map(value).fold((i64::MAX, i64::MIN), |(lo, hi), v| (lo.min(v), hi.max(v)));
        let mut notes = Vec::new();
        let data = if identity && original == ScalarType::UInt8 {
            VoxelData::U8(raw.iter().map(|&v| v as u8).collect())
        } else if lo >= i16::MIN as i64 && hi <= i16::MAX as i64 {
            VoxelData::I16((0..raw.len()).map(|i| value(i) as i16).collect())
        } else if lo >= 0 && hi <= u16::MAX as i64 {
            VoxelData::U16((0..raw.len()).map(|i| value(i) as u16).collect())
        } else {
            let rounded = (0..raw.len()).filter(|&i| (value(i) as f32) as i64 != value(i)).count();
            notes.push(format!(
                "values {lo}..{hi} fit no 16-bit type: stored as f32 ({rounded} of {} rounded)",
                raw.len()
            ));
            VoxelData::F32((0..raw.len()).map(|i| value(i) as f32).collect())
        };
        if !how.is_empty() {
            notes.insert(0, format!("{how}: integers, exact in {}", data.voxel_type().name()));
        }
        return (data, notes);
    }
    let mut rounded = 0usize;
    let values: Vec<f32> = (0..raw.len())
        .map(|i| {
            let (s, b) = slope_of(i);
            let y = raw[i] as f64 * s + b;
            let f = y as f32;
            if f as f64 != y {
                rounded += 1;
            }
            f
        })
        .collect();
    let notes = vec![format!(
        "{how}: not integral, stored as f32 ({})",
        if rounded == 0 {
            "every voxel exact".to_string()
        } else {
            format!("{rounded} of {} voxels rounded", raw.len())
        }
    )];
    (VoxelData::F32(values), notes)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lengths_beyond_the_file_are_refused() {
        // DICM, a meta group with the transfer syntax, then one element claiming 4 GB.
        let mut b = b"DICM".to_vec();
        let ts = b"1.2.840.10008.1.2.1\0";
        b.extend_from_slice(&[0x02, 0x00, 0x10, 0x00, b'U', b'I']);
        b.extend_from_slice(&(ts.len() as u16).to_le_bytes());
        b.extend_from_slice(ts);
        assert_eq!(check_lengths(&b).unwrap(), "1.2.840.10008.1.2.1");
        let mut forged = b.clone();
        forged.extend_from_slice(&[0xe0, 0x7f, 0x10, 0x00, b'O', b'W', 0, 0]);
        forged.extend_from_slice(&0xfff0_0000u32.to_le_bytes());
        forged.extend_from_slice(&[0; 16]);
        let e = check_lengths(&forged).unwrap_err();
        assert!(e.contains("(7FE0,0010)") && e.contains("claims 4293918720 bytes") && e.contains("16 remain"), "{e}");
        // Inside a sequence item too.
        let mut nested = b.clone();
        nested.extend_from_slice(&[0x08, 0x00, 0x15, 0x11, b'S', b'Q', 0, 0, 0xff, 0xff, 0xff, 0xff]);
        nested.extend_from_slice(&[0xfe, 0xff, 0x00, 0xe0, 0xff, 0xff, 0xff, 0xff]);
        nested.extend_from_slice(&[0x08, 0x00, 0x50, 0x11, b'U', b'T', 0, 0]);
        nested.extend_from_slice(&1_000_000u32.to_le_bytes());
        let e = check_lengths(&nested).unwrap_err();
        assert!(e.contains("(0008,1150)") && e.contains("claims 1000000"), "{e}");
    }

    #[test]
    fn cosines_must_be_orthonormal() {
        assert!(cosines([1.0, 0.0, 0.0, 0.0, 1.0, 0.0]).is_ok());
        assert!(cosines([1.0, 0.0, 0.0, 0.5, 1.0, 0.0]).unwrap_err().contains("orthogonal unit"));
        assert_eq!(cross([1.0, 0.0, 0.0], [0.0, 0.0, -1.0]), [0.0, 1.0, 0.0]);
    }
}
