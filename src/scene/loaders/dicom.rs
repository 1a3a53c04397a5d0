//! DICOM: a series of single-frame slices in one folder, or one slice file.
//!
//! Parsing is dicom-rs's (`dicom-object`); pixel data is decoded here. The transfer syntaxes read:
//!
//! - native: implicit VR little endian, explicit VR little endian, explicit VR big endian;
//! - deflated explicit VR little endian: the data set is inflated here (flate2), capped at
//!   [`MAX_FILE_BYTES`], its lengths checked, and parsed as explicit VR little endian;
//! - RLE lossless, decoded by hand (PS3.5 annex G): the segment table must list one segment per
//!   byte of a value, every segment decodes into exactly Rows × Columns bytes;
//! - JPEG lossless (process 14, `.4.57`, and its selection value 1, `.4.70`) and 8-bit JPEG
//!   baseline / extended (`.4.50`, `.4.51`), with `jpeg-decoder` (pure Rust): one component of
//!   Columns × Rows, checked from the frame header before decoding. Lossy JPEG is noted as such.
//! - JPEG-LS lossless and near-lossless (`.4.80`, `.4.81`) with this crate's own decoder
//!   ([`super::jpeg_ls`], safe Rust): one component, the same checks; near-lossless is noted.
//! - JPEG 2000 (`.4.90` lossless, `.4.91`) with OpenJPEG ([`super::jpeg2000`]): a codestream
//!   or a JP2 file of one component, the same checks; a 9/7 stream under the lossless UID is
//!   refused.
//!
//! Encapsulated pixel data must hold one frame: an offset table, if any, of one entry at 0, and
//! no later fragment starting a JPEG image of its own. HTJ2K, 12-bit DCT JPEG
//! (jpeg-decoder reads 8-bit DCT only), MPEG and unknown syntaxes are refused with their name;
//! decompress the series first (e.g. `gdcmconv --raw`, `dcmdjpls`). A folder may mix syntaxes:
//! each file is decoded by its own, and the notes name them.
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
//! voxel is allocated, and the files must hold the voxels at their syntax's largest compression
//! ratio (1 for native data). Native pixel data's length must match Rows × Columns ×
//! BitsAllocated; compressed frames decode into exactly that many values or are refused.

use std::collections::BTreeMap;
use std::io::Read;
use std::path::{Path, PathBuf};

use dicom_core::dictionary::{DataDictionary, DataDictionaryEntry};
use dicom_core::header::HasLength;
use dicom_core::value::{DicomValueType, PrimitiveValue, Value};
use dicom_core::{Tag, VR};
use dicom_dictionary_std::{tags, StandardDataDictionary};
use dicom_object::file::ReadPreamble;
use dicom_object::{DefaultDicomObject, FileMetaTable, InMemDicomObject, OpenFileOptions};
use dicom_transfer_syntax_registry::{TransferSyntaxIndex, TransferSyntaxRegistry};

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
const RLE_LOSSLESS: &str = "1.2.840.10008.1.2.5";
const JPEG_BASELINE: &str = "1.2.840.10008.1.2.4.50";
const JPEG_EXTENDED: &str = "1.2.840.10008.1.2.4.51";
const JPEG_LOSSLESS: &str = "1.2.840.10008.1.2.4.57";
const JPEG_LOSSLESS_SV1: &str = "1.2.840.10008.1.2.4.70";
const JPEG_LS_LOSSLESS: &str = "1.2.840.10008.1.2.4.80";
const JPEG_LS_NEAR_LOSSLESS: &str = "1.2.840.10008.1.2.4.81";
const JPEG_2000_LOSSLESS: &str = "1.2.840.10008.1.2.4.90";
const JPEG_2000: &str = "1.2.840.10008.1.2.4.91";

/// How a transfer syntax stores the pixel data, for those this loader decodes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Syntax {
    /// Native values: implicit or explicit VR little endian, explicit VR big endian.
    Native { big: bool },
    /// Native values in explicit VR little endian, the whole data set one deflate stream.
    Deflated,
    /// Encapsulated, one RLE lossless frame (PS3.5 annex G), decoded here.
    Rle,
    /// Encapsulated JPEG (jpeg-decoder): lossless process 14, or 8-bit DCT (baseline, extended).
    Jpeg { lossless: bool },
    /// Encapsulated JPEG-LS (T.87, [`super::jpeg_ls`]): lossless, or near-lossless.
    JpegLs { lossless: bool },
    /// Encapsulated JPEG 2000 (OpenJPEG, [`super::jpeg2000`]): lossless only, or either.
    Jpeg2000 { lossless: bool },
}

impl Syntax {
    fn of(uid: &str) -> Option<Syntax> {
        Some(match uid {
            IMPLICIT_LE | EXPLICIT_LE => Syntax::Native { big: false },
            EXPLICIT_BE => Syntax::Native { big: true },
            DEFLATED_LE => Syntax::Deflated,
            RLE_LOSSLESS => Syntax::Rle,
            JPEG_BASELINE | JPEG_EXTENDED => Syntax::Jpeg { lossless: false },
            JPEG_LOSSLESS | JPEG_LOSSLESS_SV1 => Syntax::Jpeg { lossless: true },
            JPEG_LS_LOSSLESS => Syntax::JpegLs { lossless: true },
            JPEG_LS_NEAR_LOSSLESS => Syntax::JpegLs { lossless: false },
            JPEG_2000_LOSSLESS => Syntax::Jpeg2000 { lossless: true },
            JPEG_2000 => Syntax::Jpeg2000 { lossless: false },
            _ => return None,
        })
    }

    fn encoding(self) -> Encoding {
        match self {
            Syntax::Native { .. } => Encoding::Raw,
            Syntax::Deflated => Encoding::Deflate,
            Syntax::Rle => Encoding::Rle,
            Syntax::Jpeg { lossless: true } => Encoding::JpegLossless,
            Syntax::Jpeg { lossless: false } => Encoding::Jpeg,
            Syntax::JpegLs { lossless: true } => Encoding::JpegLs,
            Syntax::JpegLs { lossless: false } => Encoding::JpegLsNearLossless,
            Syntax::Jpeg2000 { lossless: true } => Encoding::Jpeg2000Lossless,
            Syntax::Jpeg2000 { lossless: false } => Encoding::Jpeg2000,
        }
    }

    /// The largest ratio of decoded pixel bytes to file bytes that the coding allows, so that a
    /// small file cannot make the loader reserve room for a huge image: deflate at most 1032:1
    /// (a 258-byte match in 2 bits); RLE 64:1 (a 2-byte run of 128); lossless JPEG codes each
    /// sample in at least 1 bit; DCT JPEG each 8x8 block in at least 2 bits (DC and end of block);
    /// JPEG-LS's run mode codes a line of one value in as little as 1 bit (its runs grow to 2^15
    /// samples a bit, and a run that reaches the end of the line needs no terminating bit);
    /// JPEG 2000 has no useful bound (an image of one value is a header and empty packets, a
    /// few dozen bytes at any size), so only the dimension checks bound it.
    fn max_ratio(self, bits_allocated: u16, columns: u32) -> u64 {
        match self {
            Syntax::Native { .. } => 1,
            Syntax::Deflated => 1032,
            Syntax::Rle => 64,
            Syntax::Jpeg { lossless: true } => bits_allocated as u64,
            Syntax::Jpeg { lossless: false } => 32 * bits_allocated as u64,
            Syntax::JpegLs { .. } => columns.div_ceil(1 << 15) as u64 * (1 << 15) * bits_allocated as u64,
            Syntax::Jpeg2000 { .. } => u64::MAX,
        }
    }
}

const SUPPORTED: &str = "implicit VR little endian, explicit VR little or big endian, deflated explicit VR little \
                         endian, RLE lossless, JPEG lossless (process 14), 8-bit JPEG baseline or extended, JPEG-LS lossless or \
                         near-lossless, and JPEG 2000";

fn unsupported_syntax(uid: &str) -> String {
    format!(
        "transfer syntax {uid} ({}) is not supported: the pixel data read is {SUPPORTED}; decompress the series \
         first, e.g. with `gdcmconv --raw` or `dcmdjpls`",
        transfer_syntax_name(uid)
    )
}

/// What a transfer syntax UID is, for refusals and notes.
fn transfer_syntax_name(uid: &str) -> &'static str {
    match uid {
        IMPLICIT_LE => "implicit VR little endian",
        EXPLICIT_LE => "explicit VR little endian",
        EXPLICIT_BE => "explicit VR big endian",
        DEFLATED_LE => "deflated explicit VR little endian",
        JPEG_BASELINE => "JPEG baseline",
        JPEG_EXTENDED => "JPEG extended",
        JPEG_LOSSLESS => "JPEG lossless",
        JPEG_LOSSLESS_SV1 => "JPEG lossless, selection value 1",
        "1.2.840.10008.1.2.4.80" => "JPEG-LS lossless",
        "1.2.840.10008.1.2.4.81" => "JPEG-LS near-lossless",
        "1.2.840.10008.1.2.4.90" => "JPEG 2000 lossless",
        "1.2.840.10008.1.2.4.91" => "JPEG 2000",
        "1.2.840.10008.1.2.4.201" | "1.2.840.10008.1.2.4.202" | "1.2.840.10008.1.2.4.203" => "HTJ2K",
        RLE_LOSSLESS => "RLE lossless",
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
/// claims. Returns the transfer syntax UID of the meta group. A deflated data set is walked
/// by [`parse`] once inflated. ([`parse`] calls the two halves itself; this is the tests'.)
#[cfg(test)]
fn check_lengths(bytes: &[u8]) -> std::result::Result<String, String> {
    let (transfer_syntax, pos) = check_meta(bytes)?;
    if transfer_syntax != DEFLATED_LE {
        check_dataset(bytes, pos, false, transfer_syntax == IMPLICIT_LE, transfer_syntax == EXPLICIT_BE)?;
    }
    Ok(transfer_syntax)
}

/// Checks the file meta group's lengths (`bytes` from `DICM` on); returns the transfer syntax
/// UID and where the data set begins.
fn check_meta(bytes: &[u8]) -> std::result::Result<(String, usize), String> {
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
    Ok((transfer_syntax, pos))
}

/// Checks the data set's element lengths from `pos` on, in `bytes` from `DICM` on or, when
/// `inflated`, in a data set inflated from a deflate stream (positions are then its own).
fn check_dataset(
    bytes: &[u8],
    mut pos: usize,
    inflated: bool,
    implicit: bool,
    big: bool,
) -> std::result::Result<(), String> {
    let end = bytes.len();
    let dictionary = StandardDataDictionary;
    let mut stack: Vec<Nest> = Vec::new();
    while pos < end {
        let at = if inflated { format!("{pos} of the inflated data set") } else { (pos + 128).to_string() };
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
    Ok(())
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

/// Parses a whole file's bytes (preamble included), every element length checked first. A
/// deflated data set is inflated here (at most [`MAX_FILE_BYTES`]), its lengths checked, and
/// read as explicit VR little endian; the meta group keeps the deflated syntax's UID.
fn parse(bytes: &[u8], pixels: bool) -> std::result::Result<DefaultDicomObject, String> {
    if !has_dicom_magic(bytes) {
        return Err("not a DICOM file: no `DICM` after the 128-byte preamble".into());
    }
    let file = &bytes[128..];
    let (transfer_syntax, data_set) = check_meta(file)?;
    if transfer_syntax == DEFLATED_LE {
        let inflated = inflate(&file[data_set..])?;
        check_dataset(&inflated, 0, true, false, false)?;
        let meta = FileMetaTable::from_reader(&file[..data_set])
            .map_err(|e| format!("not a readable DICOM file meta group: {e}"))?;
        let explicit = TransferSyntaxRegistry
            .get(EXPLICIT_LE)
            .ok_or("explicit VR little endian is missing from the transfer syntax registry")?;
        let obj = InMemDicomObject::read_dataset_with_ts(inflated.as_slice(), explicit)
            .map_err(|e| format!("not a readable DICOM data set once inflated: {e}"))?;
        return Ok(obj.with_exact_meta(meta));
    }
    check_dataset(file, data_set, false, transfer_syntax == IMPLICIT_LE, transfer_syntax == EXPLICIT_BE)?;
    if TransferSyntaxRegistry.get(&transfer_syntax).is_none() {
        // The parser cannot even read the header of a syntax it does not know.
        return Err(unsupported_syntax(&transfer_syntax));
    }
    let options = OpenFileOptions::new().read_preamble(ReadPreamble::Never);
    let options = if pixels { options } else { options.read_until(tags::PIXEL_DATA) };
    options.from_reader(file).map_err(|e| format!("not a readable DICOM file: {e}"))
}

/// Inflates a deflated data set (raw deflate, RFC 1951), capped at [`MAX_FILE_BYTES`].
fn inflate(stream: &[u8]) -> std::result::Result<Vec<u8>, String> {
    let mut out = Vec::new();
    flate2::read::DeflateDecoder::new(stream).take(MAX_FILE_BYTES + 1).read_to_end(&mut out).map_err(|e| {
        format!("the deflated data set is corrupt or truncated ({e}) after {} bytes inflated", out.len())
    })?;
    if out.len() as u64 > MAX_FILE_BYTES {
        return Err(format!("the deflated data set inflates to more than the {MAX_FILE_BYTES} bytes accepted"));
    }
    if out.is_empty() {
        return Err("the deflated data set is empty".into());
    }
    Ok(out)
}

/// What [`parse_dicom_header`] found in one slice file.
#[derive(Debug, Clone, PartialEq)]
pub struct DicomHeader {
    /// SeriesInstanceUID.
    pub series: String,
    /// The transfer syntax UID (native, deflated, RLE lossless or JPEG; see the module docs).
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
    // Empty when missing: one file needs none; a folder's slices are refused without one.
    let series = text(obj, tags::SERIES_INSTANCE_UID).unwrap_or_default();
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
    let Some(syntax) = Syntax::of(&s.transfer_syntax) else { return Err(unsupported_syntax(&s.transfer_syntax)) };
    if syntax == (Syntax::Jpeg { lossless: false }) && s.bits_stored > 8 {
        return Err(format!(
            "{} with {} bits stored is not supported: the JPEG decoder (jpeg-decoder) reads 8-bit DCT JPEG only; \
             decompress the series first, e.g. with `gdcmconv --raw` or `dcmdjpeg`",
            transfer_syntax_name(&s.transfer_syntax),
            s.bits_stored
        ));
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
    let syntax = Syntax::of(&s.transfer_syntax).ok_or_else(|| unsupported_syntax(&s.transfer_syntax))?;
    let obj = open(&s.path, true)?;
    let count = s.rows as usize * s.columns as usize;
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
    let bytes_per = s.bits_allocated as usize / 8;
    out.try_reserve(count).map_err(|_| format!("cannot allocate {count} voxels"))?;
    let element = obj.get(tags::PIXEL_DATA).ok_or("no PixelData")?;
    let primitive = match (element.value(), syntax) {
        (Value::Primitive(p), Syntax::Native { .. } | Syntax::Deflated) => p,
        (Value::PixelSequence(_), Syntax::Native { .. } | Syntax::Deflated) => {
            return Err("PixelData is encapsulated (compressed fragments) under a native transfer syntax".into())
        }
        (
            Value::PixelSequence(seq),
            Syntax::Rle | Syntax::Jpeg { .. } | Syntax::JpegLs { .. } | Syntax::Jpeg2000 { .. },
        ) => {
            let frame = single_frame(seq.offset_table(), seq.fragments(), syntax)?;
            let words = match syntax {
                Syntax::Rle => decode_rle(&frame, count, bytes_per)?,
                Syntax::JpegLs { lossless } => {
                    // Not masked to BitsStored: JPEG-LS codes the values themselves (in P bits,
                    // often BitsAllocated), and a near-lossless one may lie up to NEAR beyond
                    // BitsStored's range; masking would wrap a near-white voxel to black.
                    let (samples, precision) = decode_jpeg_ls(&frame, s, lossless)?;
                    out.extend(samples.iter().map(|&v| jpeg_ls_value(v, precision, s.signed)));
                    return Ok(());
                }
                Syntax::Jpeg2000 { lossless } => {
                    out.extend(decode_jpeg_2000(&frame, s, lossless)?);
                    return Ok(());
                }
                _ => decode_jpeg(&frame, s, syntax == Syntax::Jpeg { lossless: true })?,
            };
            out.extend(words.iter().map(|&w| finish(w as u32)));
            return Ok(());
        }
        (Value::Primitive(_), _) => {
            return Err(format!(
                "PixelData is not encapsulated (no fragments) under the compressed transfer syntax {} ({})",
                s.transfer_syntax,
                transfer_syntax_name(&s.transfer_syntax)
            ))
        }
        (Value::Sequence(_), _) => return Err("PixelData is a sequence".into()),
    };
    let big = syntax == Syntax::Native { big: true };
    let wrong = |found: usize| {
        format!(
            "PixelData holds {found} bytes; Rows x Columns x BitsAllocated/8 = {} x {} x {bytes_per} = {}",
            s.rows,
            s.columns,
            count * bytes_per
        )
    };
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
        // 8-bit values in an OW element (as pydicom writes them): the words' bytes in file order.
        PrimitiveValue::U16(w) if bytes_per == 1 => {
            if !(w.len() * 2 == count || w.len() * 2 == count + 1) {
                return Err(wrong(w.len() * 2));
            }
            let bytes = w.iter().flat_map(|&v| if big { v.to_be_bytes() } else { v.to_le_bytes() });
            out.extend(bytes.take(count).map(|v| finish(v as u32)));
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

/// The one frame of encapsulated pixel data: its fragments joined (a frame may span several),
/// after checking that the basic offset table, if any, describes one frame at offset 0 and,
/// for JPEG, that no later fragment starts an image of its own.
fn single_frame(offsets: &[u32], fragments: &[Vec<u8>], syntax: Syntax) -> std::result::Result<Vec<u8>, String> {
    if fragments.is_empty() {
        return Err("the encapsulated PixelData holds no fragment".into());
    }
    match offsets {
        [] | [0] => {}
        [at] => {
            return Err(format!(
                "the basic offset table puts the only frame at byte {at} of the fragments, not at 0 (it does not add \
                 up for one frame per file)"
            ))
        }
        more => {
            return Err(format!(
                "the basic offset table lists {} frames: multi-frame images are not supported (one slice per file)",
                more.len()
            ))
        }
    }
    // The start of an image in each JPEG family: SOI, or JPEG 2000's SOC and SIZ.
    let image_start: &[u8] = match syntax {
        Syntax::Jpeg { .. } | Syntax::JpegLs { .. } => &[0xFF, 0xD8],
        Syntax::Jpeg2000 { .. } => &[0xFF, 0x4F, 0xFF, 0x51],
        _ => &[],
    };
    if !image_start.is_empty() {
        if let Some(k) = fragments.iter().skip(1).position(|f| f.starts_with(image_start)) {
            return Err(format!(
                "fragment {} of {} starts a JPEG image of its own: more than one frame in the PixelData (one slice \
                 per file)",
                k + 2,
                fragments.len()
            ));
        }
    }
    let total = fragments.iter().map(Vec::len).sum::<usize>();
    let mut frame = Vec::new();
    frame.try_reserve_exact(total).map_err(|_| format!("cannot allocate the {total} bytes of the fragments"))?;
    for f in fragments {
        frame.extend_from_slice(f);
    }
    Ok(frame)
}

/// Decodes one RLE lossless frame (DICOM PS3.5 annex G) of one sample per pixel into
/// `count` values of `bytes_per` bytes: a 64-byte header (the segment count, then 15 offsets),
/// one PackBits segment per byte of the value, most significant first. Every segment must
/// decode to exactly `count` bytes; nothing beyond that is ever written.
fn decode_rle(frame: &[u8], count: usize, bytes_per: usize) -> std::result::Result<Vec<u16>, String> {
    if frame.len() < 64 {
        return Err(format!("the RLE frame holds {} bytes, fewer than its 64-byte header", frame.len()));
    }
    let header = |i: usize| read_u32(frame, 4 * i, false).map_or(0, |v| v as usize);
    let segments = header(0);
    if segments != bytes_per {
        return Err(format!(
            "the RLE header lists {segments} segment(s); one sample of {} bits allocated needs {bytes_per}",
            8 * bytes_per
        ));
    }
    let mut offsets = Vec::with_capacity(segments + 1);
    for i in 0..segments {
        offsets.push(header(i + 1));
    }
    offsets.push(frame.len());
    if offsets[0] != 64 {
        return Err(format!("the first RLE segment starts at byte {}, not 64 (after the header)", offsets[0]));
    }
    for i in 0..segments {
        if offsets[i + 1] <= offsets[i] || offsets[i] >= frame.len() {
            return Err(format!(
                "RLE segment {} starts at byte {}, {}: the header claims more segments than the {} bytes of the \
                 frame hold",
                i + 1,
                offsets[i],
                if offsets[i] >= frame.len() { "beyond the frame" } else { "after the next one starts" },
                frame.len()
            ));
        }
    }
    let mut planes = vec![0u8; count * segments];
    for (i, plane) in planes.chunks_exact_mut(count).enumerate() {
        unpack_bits(&frame[offsets[i]..offsets[i + 1]], plane).map_err(|e| format!("RLE segment {}: {e}", i + 1))?;
    }
    Ok(if segments == 1 {
        planes.iter().map(|&b| b as u16).collect()
    } else {
        let (high, low) = planes.split_at(count);
        high.iter().zip(low).map(|(&h, &l)| u16::from_be_bytes([h, l])).collect()
    })
}

/// PackBits into `out`, which must come out exactly full; bytes after that (a segment's even
/// padding) are ignored if they are at most one byte or no-op headers (128).
fn unpack_bits(segment: &[u8], out: &mut [u8]) -> std::result::Result<(), String> {
    let size = out.len();
    let (mut i, mut o) = (0usize, 0usize);
    while o < out.len() {
        let Some(&n) = segment.get(i) else {
            return Err(format!("truncated: it decodes to {o} of the Rows x Columns = {size} bytes"));
        };
        i += 1;
        match n {
            0..=127 => {
                let run = n as usize + 1;
                let Some(src) = segment.get(i..i + run) else {
                    return Err(format!(
                        "truncated: a literal run of {run} bytes at byte {} has only {} left, after {o} of the Rows x \
                         Columns = {size} bytes",
                        i - 1,
                        segment.len() - i
                    ));
                };
                let dst = out.get_mut(o..o + run).ok_or_else(|| {
                    format!("it decodes to more than Rows x Columns = {} bytes (a literal run at byte {})", size, i - 1)
                })?;
                dst.copy_from_slice(src);
                (i, o) = (i + run, o + run);
            }
            128 => {}
            _ => {
                let run = 257 - n as usize;
                let Some(&v) = segment.get(i) else {
                    return Err(format!(
                        "truncated: a repeat run at byte {} has no value, after {o} of the Rows x Columns = {size} bytes",
                        i - 1
                    ));
                };
                let dst = out.get_mut(o..o + run).ok_or_else(|| {
                    format!("it decodes to more than Rows x Columns = {} bytes (a repeat run at byte {})", size, i - 1)
                })?;
                dst.fill(v);
                (i, o) = (i + 1, o + run);
            }
        }
    }
    let rest = &segment[i..];
    if rest.len() > 1 && rest.iter().any(|&b| b != 128) {
        return Err(format!(
            "it holds {} more bytes after the Rows x Columns = {} bytes it decodes to",
            rest.len(),
            out.len()
        ));
    }
    Ok(())
}

/// Decodes one JPEG frame with jpeg-decoder: one component of the slice's Columns x Rows,
/// checked from the frame header before anything is decoded; `lossless` (the transfer syntax
/// says so) refuses a DCT stream, whose values would not be exact.
fn decode_jpeg(frame: &[u8], s: &Slice, lossless: bool) -> std::result::Result<Vec<u16>, String> {
    use jpeg_decoder::{CodingProcess, Decoder, PixelFormat};
    let mut decoder = Decoder::new(frame);
    decoder.read_info().map_err(|e| format!("the JPEG stream cannot be read: {e}"))?;
    let info = decoder.info().ok_or("the JPEG stream has no frame header")?;
    if (info.width as u32, info.height as u32) != (s.columns, s.rows) {
        return Err(format!(
            "the JPEG image is {}x{} but Columns x Rows say {}x{}",
            info.width, info.height, s.columns, s.rows
        ));
    }
    let bytes_per = match info.pixel_format {
        PixelFormat::L8 => 1,
        PixelFormat::L16 if s.bits_allocated == 16 => 2,
        PixelFormat::L16 => {
            return Err(format!("the JPEG samples have more than 8 bits but BitsAllocated is {}", s.bits_allocated))
        }
        PixelFormat::RGB24 => return Err("the JPEG image has 3 components, not the 1 of a scalar image".into()),
        PixelFormat::CMYK32 => return Err("the JPEG image has 4 components, not the 1 of a scalar image".into()),
    };
    if lossless && info.coding_process != CodingProcess::Lossless {
        return Err(format!(
            "the transfer syntax says JPEG lossless but the stream is {:?} (lossy)",
            info.coding_process
        ));
    }
    let count = s.rows as usize * s.columns as usize;
    decoder.set_max_decoding_buffer_size(count);
    let data = decoder.decode().map_err(|e| format!("the JPEG stream cannot be decoded: {e}"))?;
    if data.len() != count * bytes_per {
        return Err(format!(
            "the JPEG stream decodes to {} bytes, not Rows x Columns x {bytes_per} = {}",
            data.len(),
            count * bytes_per
        ));
    }
    Ok(if bytes_per == 1 {
        data.iter().map(|&b| b as u16).collect()
    } else {
        // jpeg-decoder writes 16-bit samples in native byte order.
        data.chunks_exact(2).map(|w| u16::from_ne_bytes([w[0], w[1]])).collect()
    })
}

/// Decodes one JPEG-LS frame ([`super::jpeg_ls`]): one component of the slice's Columns x Rows
/// (checked from the frame header before anything is decoded) and at most BitsAllocated bits;
/// `lossless` (the transfer syntax says so) refuses a near-lossless stream (NEAR > 0).
fn decode_jpeg_ls(frame: &[u8], s: &Slice, lossless: bool) -> std::result::Result<(Vec<u16>, u8), String> {
    let image = super::jpeg_ls::decode(frame, (s.columns, s.rows)).map_err(|e| format!("JPEG-LS: {e}"))?;
    if image.precision as u16 > s.bits_allocated {
        return Err(format!(
            "the JPEG-LS samples have {} bits but BitsAllocated is {}",
            image.precision, s.bits_allocated
        ));
    }
    if lossless && image.near != 0 {
        return Err(format!(
            "the transfer syntax says JPEG-LS lossless but the stream is near-lossless (NEAR = {})",
            image.near
        ));
    }
    Ok((image.samples, image.precision))
}

/// A JPEG-LS sample as a value: signed data (PixelRepresentation 1) is the two's complement of
/// the stream's P bits, as pydicom reads it.
fn jpeg_ls_value(sample: u16, precision: u8, signed: bool) -> i32 {
    let v = sample as i32;
    if signed && precision < 32 && v >= 1 << (precision - 1) {
        v - (1 << precision)
    } else {
        v
    }
}

/// Decodes one JPEG 2000 frame ([`super::jpeg2000`]): one component of the slice's Columns x
/// Rows (checked from the header before anything is decoded) and at most BitsAllocated bits;
/// `lossless` (the transfer syntax says so) refuses a stream coded with the irreversible 9/7
/// wavelet. The values are kept as decoded (not masked to BitsStored: a lossy one may ring past
/// its range), except where the codestream's sign disagrees with PixelRepresentation: then its
/// `precision` bits are read as DICOM says, sign-extended or not, as pydicom does.
fn decode_jpeg_2000(frame: &[u8], s: &Slice, lossless: bool) -> std::result::Result<Vec<i32>, String> {
    let image = super::jpeg2000::decode(frame, (s.columns, s.rows))?;
    if image.precision > s.bits_allocated as u32 {
        return Err(format!(
            "the JPEG 2000 samples have {} bits but BitsAllocated is {}",
            image.precision, s.bits_allocated
        ));
    }
    if lossless && !image.reversible {
        return Err(
            "the transfer syntax says JPEG 2000 lossless but the stream uses the irreversible 9/7 wavelet (lossy)"
                .into(),
        );
    }
    if image.signed == s.signed {
        return Ok(image.samples);
    }
    let shift = 32 - image.precision;
    Ok(if s.signed {
        image.samples.iter().map(|&v| (v << shift) >> shift).collect()
    } else {
        image.samples.iter().map(|&v| ((v as u32) << shift >> shift) as i32).collect()
    })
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
            Some(slice) if slice.series.is_empty() => {
                return Err(err(format!(
                    "{}: no SeriesInstanceUID (the slices of a folder are grouped by it; load the file alone)",
                    name_of(path)
                )))
            }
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
    // The slices' files must at least hold the voxels (compressed as far as their transfer
    // syntax can) before room is made for them.
    let on_disk = super::common::files_len(&slices.iter().map(|s| s.path.as_path()).collect::<Vec<_>>());
    let slice_bytes = data_bytes / dims[2] as u64;
    let syntaxes: Vec<Syntax> = slices
        .iter()
        .map(|s| Syntax::of(&s.transfer_syntax).ok_or_else(|| err(unsupported_syntax(&s.transfer_syntax))))
        .collect::<Result<_>>()?;
    let least: u64 =
        syntaxes.iter().map(|x| slice_bytes.div_ceil(x.max_ratio(first.bits_allocated, first.columns))).sum();
    if on_disk < least {
        let voxels = format!("{}x{}x{} {original} voxels", dims[0], dims[1], dims[2]);
        return Err(err(if least < data_bytes {
            format!(
                "the slice file(s) hold {on_disk} bytes, fewer than the {least} bytes that {voxels} need even at the \
                 largest compression ratio of their transfer syntax"
            )
        } else {
            format!("the slice file(s) hold {on_disk} bytes, fewer than the {data_bytes} bytes of {voxels}")
        }));
    }
    let mut raw = Vec::new();
    let voxels = dims.iter().map(|&d| d as usize).product::<usize>();
    raw.try_reserve_exact(voxels).map_err(|_| err(format!("cannot allocate {voxels} voxels")))?;
    for s in &slices {
        decode_pixels(s, &mut raw).map_err(|e| err(format!("{}{e}", prefix(s))))?;
    }
    let (encoding, syntax_note) = syntax_notes(&slices, &syntaxes);
    notes.push(syntax_note);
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
        encoding,
        data_files,
        original_type: original,
        stored_type: volume.voxel_type(),
        // The byte order of native values; RLE and JPEG fix their own.
        endian: (first.bits_allocated > 8
            && syntaxes.iter().all(|x| matches!(x, Syntax::Native { .. } | Syntax::Deflated)))
        .then_some(if syntaxes[0] == (Syntax::Native { big: true }) { Endian::Big } else { Endian::Little }),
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

/// The series' encoding (one, or [`Encoding::Mixed`]) and a note naming its transfer
/// syntax(es), with how many slices each when they differ.
fn syntax_notes(slices: &[Slice], syntaxes: &[Syntax]) -> (Encoding, String) {
    let mut counts: BTreeMap<&str, usize> = BTreeMap::new();
    for s in slices {
        *counts.entry(s.transfer_syntax.as_str()).or_default() += 1;
    }
    let name = |uid: &str| format!("{} ({uid})", transfer_syntax_name(uid));
    let encoding = syntaxes[0].encoding();
    let encoding = if syntaxes.iter().all(|x| x.encoding() == encoding) { encoding } else { Encoding::Mixed };
    let mut note = if counts.len() == 1 {
        format!("transfer syntax: {}", name(&slices[0].transfer_syntax))
    } else {
        let list: Vec<String> = counts.iter().map(|(uid, n)| format!("{n} slice(s) {}", name(uid))).collect();
        format!("transfer syntaxes (each slice decoded by its own): {}", list.join(", "))
    };
    if syntaxes.contains(&Syntax::Jpeg { lossless: false }) {
        note.push_str(
            "; lossy JPEG: the values are this decoder's reconstruction, which conforming decoders may differ \
             from by 1",
        );
    }
    if syntaxes.contains(&Syntax::Jpeg2000 { lossless: false }) {
        note.push_str("; JPEG 2000 (lossless or lossy): the values are OpenJPEG's reconstruction");
    }
    if syntaxes.contains(&Syntax::JpegLs { lossless: false }) {
        note.push_str(
            "; near-lossless JPEG-LS: each value may differ from the original by up to the stream's NEAR (lossy)",
        );
    }
    (encoding, note)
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

    /// An RLE frame: the 64-byte header for `segments`, then the segments.
    fn rle_frame(segments: &[&[u8]]) -> Vec<u8> {
        let mut f = (segments.len() as u32).to_le_bytes().to_vec();
        let mut at = 64u32;
        for seg in segments {
            f.extend_from_slice(&at.to_le_bytes());
            at += seg.len() as u32;
        }
        f.resize(64, 0);
        for seg in segments {
            f.extend_from_slice(seg);
        }
        f
    }

    #[test]
    fn rle_segments_decode_exactly() {
        // 8-bit: a repeat run of 3 (257 - 254), a no-op, a literal run of 2, one pad byte.
        let f = rle_frame(&[&[254, 7, 128, 1, 8, 9, 0]]);
        assert_eq!(decode_rle(&f, 5, 1).unwrap(), vec![7, 7, 7, 8, 9]);
        // 16-bit: the high bytes' segment first.
        let f = rle_frame(&[&[1, 0x12, 0xFF], &[1, 0x34, 0x01]]);
        assert_eq!(decode_rle(&f, 2, 2).unwrap(), vec![0x1234, 0xFF01]);
        // Each way of not adding up to Rows x Columns.
        let e = decode_rle(&rle_frame(&[&[254, 7]]), 4, 1).unwrap_err();
        assert!(e.contains("segment 1: truncated: it decodes to 3 of the Rows x Columns = 4 bytes"), "{e}");
        let e = decode_rle(&rle_frame(&[&[254, 7]]), 2, 1).unwrap_err();
        assert!(e.contains("decodes to more than Rows x Columns = 2 bytes"), "{e}");
        let e = decode_rle(&rle_frame(&[&[1, 5, 6, 0, 9, 9]]), 2, 1).unwrap_err();
        assert!(e.contains("holds 3 more bytes after"), "{e}");
        let e = decode_rle(&rle_frame(&[&[3, 1, 2]]), 4, 1).unwrap_err();
        assert!(e.contains("a literal run of 4 bytes at byte 0 has only 2 left"), "{e}");
        let e = decode_rle(&rle_frame(&[&[254, 7]]), 3, 2).unwrap_err();
        assert!(e.contains("lists 1 segment(s); one sample of 16 bits allocated needs 2"), "{e}");
        let mut f = rle_frame(&[&[254, 7], &[254, 8]]);
        f[8..12].copy_from_slice(&1000u32.to_le_bytes());
        let e = decode_rle(&f, 3, 2).unwrap_err();
        assert!(e.contains("RLE segment 2 starts at byte 1000, beyond the frame"), "{e}");
        assert!(decode_rle(&[2, 0, 0, 0], 3, 2).unwrap_err().contains("fewer than its 64-byte header"));
    }

    #[test]
    fn one_frame_of_fragments() {
        let rle = Syntax::Rle;
        assert_eq!(single_frame(&[], &[vec![1, 2], vec![3]], rle).unwrap(), vec![1, 2, 3]);
        assert_eq!(single_frame(&[0], &[vec![1]], rle).unwrap(), vec![1]);
        assert!(single_frame(&[], &[], rle).unwrap_err().contains("no fragment"));
        assert!(single_frame(&[8], &[vec![1]], rle).unwrap_err().contains("at byte 8"));
        assert!(single_frame(&[0, 8], &[vec![1], vec![2]], rle).unwrap_err().contains("lists 2 frames"));
        let jpeg = Syntax::Jpeg { lossless: true };
        let two = [vec![0xFF, 0xD8, 1], vec![0xFF, 0xD8, 2]];
        assert!(single_frame(&[], &two, jpeg).unwrap_err().contains("fragment 2 of 2 starts a JPEG image"));
        assert_eq!(single_frame(&[], &two, rle).unwrap().len(), 6);
    }

    #[test]
    fn corrupt_deflate_is_refused() {
        assert!(inflate(&[0xFF; 16]).unwrap_err().contains("corrupt or truncated"));
        let mut z = flate2::write::DeflateEncoder::new(Vec::new(), flate2::Compression::default());
        std::io::Write::write_all(&mut z, &[5u8; 1000]).unwrap();
        let stream = z.finish().unwrap();
        assert_eq!(inflate(&stream).unwrap(), vec![5u8; 1000]);
        assert!(inflate(&stream[..stream.len() / 2]).unwrap_err().contains("corrupt or truncated"));
    }

    #[test]
    fn cosines_must_be_orthonormal() {
        assert!(cosines([1.0, 0.0, 0.0, 0.0, 1.0, 0.0]).is_ok());
        assert!(cosines([1.0, 0.0, 0.0, 0.5, 1.0, 0.0]).unwrap_err().contains("orthogonal unit"));
        assert_eq!(cross([1.0, 0.0, 0.0], [0.0, 0.0, -1.0]), [0.0, 1.0, 0.0]);
    }
}
