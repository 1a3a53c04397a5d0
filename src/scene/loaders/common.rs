//! What the format loaders share: scalar types and byte order, reading a (possibly compressed)
//! data region with every size checked before allocation, and decoding it to [`VoxelData`].

use std::fmt;
use std::fs::File;
use std::io::{BufRead, BufReader, Read, Seek, SeekFrom};
use std::path::{Path, PathBuf};
use std::str::FromStr;

use glam::DVec3;

use crate::error::{Error, Result};
use crate::scene::placement::{grid_axes, placement_notes, Placement, Space};
use crate::scene::volume::{check_dims, Volume, VoxelData, VoxelType};

/// The most header bytes read before giving up on finding the header's end (1 MiB).
pub const MAX_HEADER_BYTES: usize = 1 << 20;

/// Deflate cannot expand data by more than about 1032:1; a header promising more voxels than
/// that from the compressed bytes at hand is refused before anything is decompressed.
pub(crate) const MAX_DEFLATE_RATIO: u64 = 1032;

/// A header that could not be understood: the message says what and where.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ParseError(pub String);

impl ParseError {
    /// The message.
    pub fn message(&self) -> &str {
        &self.0
    }
}

impl fmt::Display for ParseError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for ParseError {}

impl From<String> for ParseError {
    fn from(s: String) -> Self {
        ParseError(s)
    }
}

/// A scalar type as written in a file (before the in-memory type policy applies).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum ScalarType {
    /// Signed 8-bit integer.
    Int8,
    /// Unsigned 8-bit integer.
    UInt8,
    /// Signed 16-bit integer.
    Int16,
    /// Unsigned 16-bit integer.
    UInt16,
    /// Signed 32-bit integer.
    Int32,
    /// Unsigned 32-bit integer.
    UInt32,
    /// Signed 64-bit integer.
    Int64,
    /// Unsigned 64-bit integer.
    UInt64,
    /// IEEE single precision.
    Float32,
    /// IEEE double precision.
    Float64,
}

impl ScalarType {
    /// Every scalar type, smallest first.
    pub const ALL: [ScalarType; 10] = [
        ScalarType::Int8,
        ScalarType::UInt8,
        ScalarType::Int16,
        ScalarType::UInt16,
        ScalarType::Int32,
        ScalarType::UInt32,
        ScalarType::Int64,
        ScalarType::UInt64,
        ScalarType::Float32,
        ScalarType::Float64,
    ];

    /// Bytes per value in the file.
    pub fn size_bytes(self) -> usize {
        match self {
            ScalarType::Int8 | ScalarType::UInt8 => 1,
            ScalarType::Int16 | ScalarType::UInt16 => 2,
            ScalarType::Int32 | ScalarType::UInt32 | ScalarType::Float32 => 4,
            ScalarType::Int64 | ScalarType::UInt64 | ScalarType::Float64 => 8,
        }
    }

    /// The canonical name (`int8` … `uint64`, `float32`, `float64`).
    pub fn name(self) -> &'static str {
        match self {
            ScalarType::Int8 => "int8",
            ScalarType::UInt8 => "uint8",
            ScalarType::Int16 => "int16",
            ScalarType::UInt16 => "uint16",
            ScalarType::Int32 => "int32",
            ScalarType::UInt32 => "uint32",
            ScalarType::Int64 => "int64",
            ScalarType::UInt64 => "uint64",
            ScalarType::Float32 => "float32",
            ScalarType::Float64 => "float64",
        }
    }

    /// The in-memory voxel type this scalar type becomes (see the module's type policy).
    pub fn stored_type(self) -> VoxelType {
        match self {
            ScalarType::UInt8 => VoxelType::U8,
            ScalarType::UInt16 => VoxelType::U16,
            ScalarType::Int8 | ScalarType::Int16 => VoxelType::I16,
            _ => VoxelType::F32,
        }
    }

    /// True when every value of this type is exactly representable in [`Self::stored_type`].
    pub fn is_exact_in_memory(self) -> bool {
        matches!(
            self,
            ScalarType::Int8 | ScalarType::UInt8 | ScalarType::Int16 | ScalarType::UInt16 | ScalarType::Float32
        )
    }

    fn is_integer(self) -> bool {
        !matches!(self, ScalarType::Float32 | ScalarType::Float64)
    }
}

impl fmt::Display for ScalarType {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for ScalarType {
    type Err = ParseError;

    /// Accepts the canonical names, the short Rust-like names (`u8`, `i16`, `f32`, …) and the
    /// NRRD spellings (`uchar`, `short`, `unsigned int`, `float`, `double`, …), ignoring case.
    fn from_str(s: &str) -> std::result::Result<Self, ParseError> {
        let key = s.trim().to_ascii_lowercase();
        let key = key.split_whitespace().collect::<Vec<_>>().join(" ");
        let t = match key.as_str() {
            "i8" | "int8" | "int8_t" | "signed char" => ScalarType::Int8,
            "u8" | "uint8" | "uint8_t" | "uchar" | "unsigned char" => ScalarType::UInt8,
            "i16" | "int16" | "int16_t" | "short" | "short int" | "signed short" | "signed short int" => {
                ScalarType::Int16
            }
            "u16" | "uint16" | "uint16_t" | "ushort" | "unsigned short" | "unsigned short int" => ScalarType::UInt16,
            "i32" | "int32" | "int32_t" | "int" | "signed int" => ScalarType::Int32,
            "u32" | "uint32" | "uint32_t" | "uint" | "unsigned int" => ScalarType::UInt32,
            "i64"
            | "int64"
            | "int64_t"
            | "longlong"
            | "long long"
            | "long long int"
            | "signed long long"
            | "signed long long int" => ScalarType::Int64,
            "u64" | "uint64" | "uint64_t" | "ulonglong" | "unsigned long long" | "unsigned long long int" => {
                ScalarType::UInt64
            }
            "f32" | "float32" | "float" => ScalarType::Float32,
            "f64" | "float64" | "double" => ScalarType::Float64,
            _ => {
                return Err(ParseError(format!(
                    "unknown scalar type `{}` (known: int8, uint8, int16, uint16, int32, uint32, int64, uint64, \
                     float32, float64, and their NRRD spellings)",
                    s.trim()
                )))
            }
        };
        Ok(t)
    }
}

/// Byte order of multi-byte values.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Endian {
    /// Least significant byte first (x86, ARM).
    Little,
    /// Most significant byte first.
    Big,
}

impl fmt::Display for Endian {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Endian::Little => "little-endian",
            Endian::Big => "big-endian",
        })
    }
}

impl FromStr for Endian {
    type Err = ParseError;

    /// Accepts `little`/`le`/`little-endian` and `big`/`be`/`big-endian`, ignoring case.
    fn from_str(s: &str) -> std::result::Result<Self, ParseError> {
        match s.trim().to_ascii_lowercase().as_str() {
            "little" | "le" | "little-endian" | "lsb" => Ok(Endian::Little),
            "big" | "be" | "big-endian" | "msb" => Ok(Endian::Big),
            other => Err(ParseError(format!("unknown byte order `{other}` (expected little or big)"))),
        }
    }
}

/// How voxel bytes are encoded in a file.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Encoding {
    /// The values' bytes, uncompressed.
    Raw,
    /// A gzip stream (RFC 1952).
    Gzip,
    /// A zlib stream (RFC 1950), as MetaImage's `CompressedData = True` writes.
    Zlib,
    /// Decimal text, whitespace separated.
    Ascii,
    /// Two hexadecimal digits per byte, whitespace ignored.
    Hex,
    /// A raw deflate stream (RFC 1951): DICOM's deflated explicit VR little endian.
    Deflate,
    /// DICOM's RLE lossless (PackBits segments, one per byte of a value).
    Rle,
    /// Lossless JPEG (ITU T.81 process 14), as DICOM encapsulates it.
    JpegLossless,
    /// DCT-based (lossy) JPEG, as DICOM encapsulates it.
    Jpeg,
    /// Lossless JPEG-LS (ITU T.87), as DICOM encapsulates it.
    JpegLs,
    /// Near-lossless JPEG-LS: each value within the stream's NEAR of the original.
    JpegLsNearLossless,
    /// JPEG 2000 under DICOM's lossless-only syntax (the reversible wavelet).
    Jpeg2000Lossless,
    /// JPEG 2000 under DICOM's syntax that allows either (lossless or lossy).
    Jpeg2000,
    /// Several of the above across a DICOM series' files (the notes list them).
    Mixed,
}

impl fmt::Display for Encoding {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Encoding::Raw => "raw",
            Encoding::Gzip => "gzip",
            Encoding::Zlib => "zlib",
            Encoding::Ascii => "ascii",
            Encoding::Hex => "hex",
            Encoding::Deflate => "deflate",
            Encoding::Rle => "rle",
            Encoding::JpegLossless => "jpeg-lossless",
            Encoding::Jpeg => "jpeg",
            Encoding::JpegLs => "jpeg-ls",
            Encoding::JpegLsNearLossless => "jpeg-ls-near-lossless",
            Encoding::Jpeg2000Lossless => "jpeg2000-lossless",
            Encoding::Jpeg2000 => "jpeg2000",
            Encoding::Mixed => "mixed",
        })
    }
}

/// Where the data begins after any line skip.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum ByteSkip {
    /// Skip this many bytes (of the decompressed stream, for compressed encodings).
    Bytes(u64),
    /// The data is the last bytes of the file (NRRD `byte skip: -1`, MetaImage `HeaderSize = -1`).
    FromEnd,
}

/// One region of one file holding (part of) the voxels.
#[derive(Debug, Clone)]
pub(crate) struct Region<'a> {
    /// The file.
    pub path: &'a Path,
    /// What the error messages call the file ("the file", "data file x.raw").
    pub role: String,
    /// Byte offset where the region starts (after an attached header).
    pub start: u64,
    /// Lines skipped first (in the file as stored).
    pub line_skip: u64,
    /// Bytes skipped next.
    pub byte_skip: ByteSkip,
    /// How the values are encoded.
    pub encoding: Encoding,
    /// Bytes of compressed data, when the header says (MetaImage `CompressedDataSize`).
    pub compressed_len: Option<u64>,
}

/// Opens a file, saying which file failed and why.
pub(crate) fn open(path: &Path, role: &str) -> std::result::Result<(File, u64), String> {
    // Checked before opening: opening a FIFO would block, and a device has no length.
    let meta = std::fs::metadata(path).map_err(|e| format!("{role} cannot be opened: {e}"))?;
    if !meta.is_file() {
        return Err(format!("{role} is not a regular file"));
    }
    let file = File::open(path).map_err(|e| format!("{role} cannot be opened: {e}"))?;
    let len = file.metadata().map_err(|e| format!("{role}: cannot read its size: {e}"))?.len();
    Ok((file, len))
}

/// The whole of a small text file (a scene, a transfer function), at most `limit` bytes of
/// UTF-8. Read through [`open`], so a FIFO or a device is refused before it can block or, like
/// `/dev/zero`, grow the buffer without bound; the limit is counted on the bytes read, not on the
/// length the file system reports (0 for a device), so nothing beyond it is ever held.
pub(crate) fn read_text(path: &Path, limit: u64) -> std::result::Result<String, String> {
    let (file, _) = open(path, "the file")?;
    let mut bytes = Vec::new();
    file.take(limit + 1).read_to_end(&mut bytes).map_err(|e| format!("reading failed: {e}"))?;
    if bytes.len() as u64 > limit {
        return Err(format!("the file is larger than {limit} bytes, the most this kind of file may have"));
    }
    String::from_utf8(bytes)
        .map_err(|e| format!("not UTF-8 text (invalid byte at offset {})", e.utf8_error().valid_up_to()))
}

/// The first `limit` bytes of a file (fewer when it is shorter).
pub(crate) fn read_prefix(path: &Path, limit: usize) -> std::result::Result<Vec<u8>, String> {
    let (file, _) = open(path, "the file")?;
    let mut buf = Vec::new();
    file.take(limit as u64).read_to_end(&mut buf).map_err(|e| format!("reading failed: {e}"))?;
    Ok(buf)
}

/// Checks dimensions before anything is allocated from them and returns the byte count of the
/// voxels in `ty`, computed without overflow.
pub(crate) fn expected_bytes(dims: [u32; 3], ty: ScalarType) -> std::result::Result<u64, String> {
    check_dims(dims).map_err(|e| invalid_message(&e))?;
    dims.iter()
        .try_fold(ty.size_bytes() as u64, |acc, &d| acc.checked_mul(d as u64))
        .ok_or_else(|| format!("{}x{}x{} {ty} voxels overflow a 64-bit byte count", dims[0], dims[1], dims[2]))
}

/// The text of an [`Error::InvalidVolume`] without its prefix, for wrapping into a file error.
pub(crate) fn invalid_message(e: &Error) -> String {
    match e {
        Error::InvalidVolume(m) => m.clone(),
        other => other.to_string(),
    }
}

/// Converts a header size (u64) to a `u32` dimension with a clear message.
pub(crate) fn dim_u32(size: u64, axis: usize) -> std::result::Result<u32, String> {
    u32::try_from(size).map_err(|_| format!("size {size} along axis {axis} is absurdly large"))
}

/// Checks an explicit spacing value.
pub(crate) fn check_spacing(value: f64, axis: usize, field: &str) -> std::result::Result<f64, String> {
    if value.is_finite() && value > 0.0 {
        Ok(value)
    } else {
        Err(format!("{field}: spacing along axis {axis} is {value}; it must be finite and positive"))
    }
}

fn alloc(len: usize) -> std::result::Result<Vec<u8>, String> {
    let mut buf = Vec::new();
    buf.try_reserve_exact(len).map_err(|_| format!("cannot allocate {len} bytes for the voxels"))?;
    Ok(buf)
}

/// Skips `lines` newline-terminated lines; returns the bytes consumed.
fn skip_lines(reader: &mut impl BufRead, lines: u64, role: &str) -> std::result::Result<u64, String> {
    let mut consumed = 0u64;
    for found in 0..lines {
        let mut sink = Vec::new();
        // Bounded: a "line" longer than the header limit is not a line to skip.
        let n = reader
            .by_ref()
            .take(MAX_HEADER_BYTES as u64)
            .read_until(b'\n', &mut sink)
            .map_err(|e| format!("{role}: reading failed: {e}"))?;
        if n == 0 || sink.last() != Some(&b'\n') {
            return Err(format!("line skip {lines}: {role} has only {found} complete lines to skip"));
        }
        consumed += n as u64;
    }
    Ok(consumed)
}

/// Where the raw voxels of a region begin (after its line skip, at `pos` with `remaining` bytes
/// left): its byte skip applied, and exactly `expected` bytes ( `count` values of `ty`) after.
fn raw_start(
    region: &Region<'_>,
    pos: u64,
    remaining: u64,
    expected: u64,
    count: u64,
    ty: ScalarType,
) -> std::result::Result<u64, String> {
    let role = region.role.as_str();
    let skip = match region.byte_skip {
        ByteSkip::Bytes(n) => n,
        ByteSkip::FromEnd => remaining.checked_sub(expected).ok_or_else(|| {
            format!("truncated: expected {expected} bytes of voxel data ({count} {ty}) at the end of {role}, found {remaining}")
        })?,
    };
    let available = remaining.saturating_sub(skip);
    if skip > remaining || available < expected {
        return Err(format!(
            "truncated: expected {expected} bytes of voxel data ({count} {ty}) after byte {}, found {available} in {role}",
            pos + skip
        ));
    }
    if available > expected {
        return Err(format!(
            "header/size mismatch: expected {expected} bytes of voxel data ({count} {ty}) after byte {}, found \
             {available} in {role}",
            pos + skip
        ));
    }
    Ok(pos + skip)
}

/// The first byte of a raw region's `count` values of `ty`, checked as [`read_region`] checks
/// it, without reading the values (for out-of-core volumes).
pub(crate) fn raw_region_start(region: &Region<'_>, count: u64, ty: ScalarType) -> std::result::Result<u64, String> {
    let (_, expected, pos, file_len) = open_region(region, count, ty)?;
    raw_start(region, pos, file_len - pos, expected, count, ty)
}

/// Opens a region's file positioned after its line skip: the reader, the bytes of `count`
/// values of `ty`, the position and the file's length.
fn open_region(
    region: &Region<'_>,
    count: u64,
    ty: ScalarType,
) -> std::result::Result<(BufReader<File>, u64, u64, u64), String> {
    let role = region.role.as_str();
    let expected = count
        .checked_mul(ty.size_bytes() as u64)
        .ok_or_else(|| format!("{count} values of {ty} overflow a byte count"))?;
    let (file, file_len) = open(region.path, role)?;
    if region.start > file_len {
        return Err(format!(
            "truncated: the header ends at byte {} but {role} holds only {file_len} bytes",
            region.start
        ));
    }
    let mut reader = BufReader::new(file);
    reader.seek(SeekFrom::Start(region.start)).map_err(|e| format!("{role}: seek failed: {e}"))?;
    let pos = region.start + skip_lines(&mut reader, region.line_skip, role)?;
    Ok((reader, expected, pos, file_len))
}

/// Reads one region holding exactly `count` values of `ty`, returning their bytes in the
/// returned byte order. Every size is checked against the file before anything is allocated,
/// and compressed streams are never decompressed past the expected size.
pub(crate) fn read_region(
    region: &Region<'_>,
    count: u64,
    ty: ScalarType,
    endian: Endian,
) -> std::result::Result<(Vec<u8>, Endian), String> {
    let role = region.role.as_str();
    let (mut reader, expected, pos, file_len) = open_region(region, count, ty)?;
    let remaining = file_len - pos;
    match region.encoding {
        Encoding::Raw => {
            let pos = raw_start(region, pos, remaining, expected, count, ty)?;
            reader.seek(SeekFrom::Start(pos)).map_err(|e| format!("{role}: seek failed: {e}"))?;
            let len = usize::try_from(expected).map_err(|_| format!("{expected} bytes do not fit in memory"))?;
            let mut buf = alloc(len)?;
            reader.take(expected).read_to_end(&mut buf).map_err(|e| format!("{role}: reading failed: {e}"))?;
            if buf.len() as u64 != expected {
                return Err(format!("truncated: expected {expected} bytes of voxel data, read {}", buf.len()));
            }
            Ok((buf, endian))
        }
        Encoding::Gzip | Encoding::Zlib => {
            let skip = match region.byte_skip {
                ByteSkip::Bytes(n) => n,
                ByteSkip::FromEnd => {
                    return Err(format!(
                        "a data offset counted from the end of the file (-1) is only possible with raw encoding, \
                         not {}",
                        region.encoding
                    ))
                }
            };
            let compressed = match region.compressed_len {
                Some(n) if n > remaining => {
                    return Err(format!(
                        "truncated: the header gives {n} bytes of compressed data but {role} holds {remaining} after \
                         byte {pos}"
                    ))
                }
                Some(n) => n,
                None => remaining,
            };
            let total = expected.checked_add(skip).ok_or_else(|| "byte skip overflows".to_string())?;
            let ceiling = compressed.saturating_mul(MAX_DEFLATE_RATIO).saturating_add(1024);
            if total > ceiling {
                return Err(format!(
                    "header/size mismatch: expected {total} bytes after decompression, but {compressed} bytes of \
                     {} data cannot expand to more than about {ceiling}",
                    region.encoding
                ));
            }
            let len = usize::try_from(total).map_err(|_| format!("{total} bytes do not fit in memory"))?;
            let mut buf = alloc(len.saturating_add(1))?;
            let source = reader.take(compressed);
            let limit = total + 1;
            let result = match region.encoding {
                Encoding::Gzip => flate2::bufread::MultiGzDecoder::new(source).take(limit).read_to_end(&mut buf),
                _ => flate2::bufread::ZlibDecoder::new(source).take(limit).read_to_end(&mut buf),
            };
            if let Err(e) = result {
                return Err(format!(
                    "{} data is corrupt or truncated ({e}) after {} of the {total} expected bytes",
                    region.encoding,
                    buf.len()
                ));
            }
            let got = buf.len() as u64;
            if got < total {
                return Err(format!(
                    "truncated: expected {total} bytes after decompression, found {got} in the {} stream",
                    region.encoding
                ));
            }
            if got > total {
                return Err(format!(
                    "header/size mismatch: the {} stream holds more than the {total} bytes the header describes \
                     (decompression stopped there)",
                    region.encoding
                ));
            }
            buf.drain(..skip as usize);
            Ok((buf, endian))
        }
        Encoding::Deflate
        | Encoding::Rle
        | Encoding::JpegLossless
        | Encoding::Jpeg
        | Encoding::JpegLs
        | Encoding::JpegLsNearLossless
        | Encoding::Jpeg2000Lossless
        | Encoding::Jpeg2000
        | Encoding::Mixed => {
            Err(format!("{role}: {} is only decoded by the DICOM loader, not as a data region", region.encoding))
        }
        Encoding::Ascii | Encoding::Hex => {
            let skip = match region.byte_skip {
                ByteSkip::Bytes(n) => n,
                ByteSkip::FromEnd => {
                    return Err(format!("byte skip -1 is only possible with raw encoding, not {}", region.encoding))
                }
            };
            if skip > remaining {
                return Err(format!("truncated: byte skip {skip} passes the end of {role}"));
            }
            reader.seek(SeekFrom::Start(pos + skip)).map_err(|e| format!("{role}: seek failed: {e}"))?;
            let text_len = remaining - skip;
            if region.encoding == Encoding::Ascii {
                read_ascii(reader, text_len, count, ty, role).map(|b| (b, Endian::Little))
            } else {
                read_hex(reader, text_len, expected, role).map(|b| (b, endian))
            }
        }
    }
}

/// Streams whitespace-separated tokens; each is at most 64 bytes.
struct Tokens<R> {
    reader: R,
    index: u64,
}

impl<R: BufRead> Tokens<R> {
    fn next_token(&mut self, role: &str) -> std::result::Result<Option<String>, String> {
        let mut token = Vec::new();
        loop {
            let buf = self.reader.fill_buf().map_err(|e| format!("{role}: reading failed: {e}"))?;
            if buf.is_empty() {
                break;
            }
            let mut used = 0;
            let mut done = false;
            for &b in buf {
                used += 1;
                if b.is_ascii_whitespace() {
                    if !token.is_empty() {
                        done = true;
                        break;
                    }
                } else {
                    if token.len() >= 64 {
                        return Err(format!("text data: value {} is longer than 64 characters", self.index));
                    }
                    token.push(b);
                }
            }
            self.reader.consume(used);
            if done {
                break;
            }
        }
        if token.is_empty() {
            return Ok(None);
        }
        self.index += 1;
        String::from_utf8(token).map(Some).map_err(|_| format!("text data: value {} is not text", self.index - 1))
    }
}

fn read_ascii(
    reader: impl BufRead,
    text_len: u64,
    count: u64,
    ty: ScalarType,
    role: &str,
) -> std::result::Result<Vec<u8>, String> {
    // Every value takes at least one character and one separator (the last may lack it).
    if count > text_len / 2 + 1 {
        return Err(format!(
            "truncated: expected {count} text values but {role} holds only {text_len} bytes after the header"
        ));
    }
    let len = usize::try_from(count * ty.size_bytes() as u64).map_err(|_| "too many values".to_string())?;
    let mut out = alloc(len)?;
    let mut tokens = Tokens { reader, index: 0 };
    for i in 0..count {
        let token = tokens
            .next_token(role)?
            .ok_or_else(|| format!("truncated: expected {count} text values, found {i} in {role}"))?;
        push_text_value(&mut out, &token, i, ty)?;
    }
    if tokens.next_token(role)?.is_some() {
        return Err(format!(
            "header/size mismatch: {role} holds more than the {count} text values the header describes"
        ));
    }
    Ok(out)
}

fn push_text_value(out: &mut Vec<u8>, token: &str, index: u64, ty: ScalarType) -> std::result::Result<(), String> {
    let bad = || format!("text data: value {index} `{token}` is not a valid {ty}");
    if ty.is_integer() {
        let v: i128 = match token.parse::<i128>() {
            Ok(v) => v,
            Err(_) => {
                let f: f64 = token.parse().map_err(|_| bad())?;
                if !(f.is_finite() && f.fract() == 0.0 && f.abs() < 1.9e19) {
                    return Err(bad());
                }
                f as i128
            }
        };
        let fits = |lo: i128, hi: i128| if (lo..=hi).contains(&v) { Ok(()) } else { Err(bad()) };
        match ty {
            ScalarType::Int8 => fits(i8::MIN.into(), i8::MAX.into()).map(|_| out.push(v as i8 as u8)),
            ScalarType::UInt8 => fits(0, u8::MAX.into()).map(|_| out.push(v as u8)),
            ScalarType::Int16 => fits(i16::MIN.into(), i16::MAX.into()).map(|_| out.extend((v as i16).to_le_bytes())),
            ScalarType::UInt16 => fits(0, u16::MAX.into()).map(|_| out.extend((v as u16).to_le_bytes())),
            ScalarType::Int32 => fits(i32::MIN.into(), i32::MAX.into()).map(|_| out.extend((v as i32).to_le_bytes())),
            ScalarType::UInt32 => fits(0, u32::MAX.into()).map(|_| out.extend((v as u32).to_le_bytes())),
            ScalarType::Int64 => fits(i64::MIN.into(), i64::MAX.into()).map(|_| out.extend((v as i64).to_le_bytes())),
            _ => fits(0, u64::MAX.into()).map(|_| out.extend((v as u64).to_le_bytes())),
        }
    } else {
        let f: f64 = token.parse().map_err(|_| bad())?;
        if ty == ScalarType::Float32 {
            out.extend((f as f32).to_le_bytes());
        } else {
            out.extend(f.to_le_bytes());
        }
        Ok(())
    }
}

fn read_hex(
    mut reader: impl BufRead,
    text_len: u64,
    expected: u64,
    role: &str,
) -> std::result::Result<Vec<u8>, String> {
    if expected > text_len / 2 {
        return Err(format!(
            "truncated: expected {expected} bytes as hex ({} digits) but {role} holds only {text_len} bytes",
            expected.saturating_mul(2)
        ));
    }
    let len = usize::try_from(expected).map_err(|_| "too many bytes".to_string())?;
    let mut out = alloc(len)?;
    let mut high: Option<u8> = None;
    loop {
        let buf = reader.fill_buf().map_err(|e| format!("{role}: reading failed: {e}"))?;
        if buf.is_empty() {
            break;
        }
        let n = buf.len();
        for &b in buf {
            if b.is_ascii_whitespace() {
                continue;
            }
            let digit = (b as char)
                .to_digit(16)
                .ok_or_else(|| format!("hex data: byte {:#04x} is not a hexadecimal digit", b))?
                as u8;
            match high.take() {
                None => high = Some(digit),
                Some(h) => {
                    if out.len() as u64 == expected {
                        return Err(format!(
                            "header/size mismatch: {role} holds more than the {expected} bytes the header describes"
                        ));
                    }
                    out.push(h << 4 | digit);
                }
            }
        }
        reader.consume(n);
    }
    if high.is_some() || (out.len() as u64) < expected {
        return Err(format!("truncated: expected {expected} bytes as hex, found {} in {role}", out.len()));
    }
    Ok(out)
}

fn words<const N: usize>(bytes: &[u8], endian: Endian) -> impl Iterator<Item = [u8; N]> + '_ {
    bytes.chunks_exact(N).map(move |c| {
        let mut a = [0u8; N];
        a.copy_from_slice(c);
        if endian == Endian::Big {
            a.reverse();
        }
        a
    })
}

/// Every value of the buffer as f64, in order (exact for all types except 64-bit integers
/// beyond 2^53, whose rounding the callers account for separately).
fn for_each_f64(bytes: &[u8], ty: ScalarType, endian: Endian, mut f: impl FnMut(f64)) {
    match ty {
        ScalarType::Int8 => bytes.iter().for_each(|&b| f(b as i8 as f64)),
        ScalarType::UInt8 => bytes.iter().for_each(|&b| f(b as f64)),
        ScalarType::Int16 => words::<2>(bytes, endian).for_each(|w| f(i16::from_le_bytes(w) as f64)),
        ScalarType::UInt16 => words::<2>(bytes, endian).for_each(|w| f(u16::from_le_bytes(w) as f64)),
        ScalarType::Int32 => words::<4>(bytes, endian).for_each(|w| f(i32::from_le_bytes(w) as f64)),
        ScalarType::UInt32 => words::<4>(bytes, endian).for_each(|w| f(u32::from_le_bytes(w) as f64)),
        ScalarType::Int64 => words::<8>(bytes, endian).for_each(|w| f(i64::from_le_bytes(w) as f64)),
        ScalarType::UInt64 => words::<8>(bytes, endian).for_each(|w| f(u64::from_le_bytes(w) as f64)),
        ScalarType::Float32 => words::<4>(bytes, endian).for_each(|w| f(f32::from_le_bytes(w) as f64)),
        ScalarType::Float64 => words::<8>(bytes, endian).for_each(|w| f(f64::from_le_bytes(w))),
    }
}

fn position(index: usize, dims: [u32; 3]) -> String {
    let nx = dims[0].max(1) as usize;
    let ny = dims[1].max(1) as usize;
    format!("({}, {}, {})", index % nx, (index / nx) % ny, index / (nx * ny))
}

/// Converts integers to f32, counting the voxels that rounding changed.
fn ints_to_f32<T: Copy>(
    values: impl Iterator<Item = T>,
    exact: impl Fn(T, f32) -> bool,
    to_f32: impl Fn(T) -> f32,
    n: usize,
) -> (Vec<f32>, usize) {
    let mut out = Vec::with_capacity(n);
    let mut rounded = 0;
    for v in values {
        let f = to_f32(v);
        if !exact(v, f) {
            rounded += 1;
        }
        out.push(f);
    }
    (out, rounded)
}

fn rounding_note(ty: ScalarType, rounded: usize, total: usize) -> String {
    let what = match ty {
        ScalarType::Float64 => "float64 converted to f32 (24-bit significand, about 7 significant digits)".to_string(),
        _ => format!("{ty} converted to f32: {ty} values above 2^24 (16777216) in magnitude lose precision in f32"),
    };
    if rounded == 0 {
        format!("{what}; every voxel of this file converted exactly")
    } else {
        format!("{what}; {rounded} of {total} voxels were rounded")
    }
}

/// Decodes voxel bytes (exactly `count` values) to the in-memory type, with notes on any
/// conversion.
pub(crate) fn decode(
    bytes: Vec<u8>,
    ty: ScalarType,
    endian: Endian,
    dims: [u32; 3],
) -> std::result::Result<(VoxelData, Vec<String>), String> {
    let n = bytes.len() / ty.size_bytes();
    let mut notes = Vec::new();
    let data = match ty {
        ScalarType::UInt8 => VoxelData::U8(bytes),
        ScalarType::Int8 => {
            notes.push("int8 widened to i16 (exact)".to_string());
            VoxelData::I16(bytes.iter().map(|&b| b as i8 as i16).collect())
        }
        ScalarType::UInt16 => VoxelData::U16(words::<2>(&bytes, endian).map(u16::from_le_bytes).collect()),
        ScalarType::Int16 => VoxelData::I16(words::<2>(&bytes, endian).map(i16::from_le_bytes).collect()),
        ScalarType::Float32 => VoxelData::F32(words::<4>(&bytes, endian).map(f32::from_le_bytes).collect()),
        ScalarType::Int32 => {
            let it = words::<4>(&bytes, endian).map(i32::from_le_bytes);
            let (v, r) = ints_to_f32(it, |v, f| f as f64 == v as f64, |v| v as f32, n);
            notes.push(rounding_note(ty, r, n));
            VoxelData::F32(v)
        }
        ScalarType::UInt32 => {
            let it = words::<4>(&bytes, endian).map(u32::from_le_bytes);
            let (v, r) = ints_to_f32(it, |v, f| f as f64 == v as f64, |v| v as f32, n);
            notes.push(rounding_note(ty, r, n));
            VoxelData::F32(v)
        }
        ScalarType::Int64 => {
            let it = words::<8>(&bytes, endian).map(i64::from_le_bytes);
            let (v, r) = ints_to_f32(it, |v, f| f as i128 == v as i128, |v| v as f32, n);
            notes.push(rounding_note(ty, r, n));
            VoxelData::F32(v)
        }
        ScalarType::UInt64 => {
            let it = words::<8>(&bytes, endian).map(u64::from_le_bytes);
            let (v, r) = ints_to_f32(it, |v, f| f as i128 == v as i128, |v| v as f32, n);
            notes.push(rounding_note(ty, r, n));
            VoxelData::F32(v)
        }
        ScalarType::Float64 => {
            let mut out = Vec::with_capacity(n);
            let mut rounded = 0;
            for (i, w) in words::<8>(&bytes, endian).enumerate() {
                let v = f64::from_le_bytes(w);
                let f = v as f32;
                if v.is_finite() && !f.is_finite() {
                    return Err(format!(
                        "float64 value {v:e} at voxel {} is outside the f32 range (±3.4e38)",
                        position(i, dims)
                    ));
                }
                if v.is_finite() && f as f64 != v {
                    rounded += 1;
                }
                out.push(f);
            }
            notes.push(rounding_note(ty, rounded, n));
            VoxelData::F32(out)
        }
    };
    Ok((data, notes))
}

/// Decodes and applies `value = stored * slope + inter` (NIfTI's `scl_slope`, `scl_inter`),
/// computed in f64 and stored as f32.
pub(crate) fn decode_scaled(
    bytes: &[u8],
    ty: ScalarType,
    endian: Endian,
    dims: [u32; 3],
    slope: f64,
    inter: f64,
) -> std::result::Result<(VoxelData, Vec<String>), String> {
    let n = bytes.len() / ty.size_bytes();
    let mut out = Vec::with_capacity(n);
    let mut rounded = 0usize;
    let mut overflow = None;
    for_each_f64(bytes, ty, endian, |v| {
        let y = v * slope + inter;
        let f = y as f32;
        if y.is_finite() && !f.is_finite() && overflow.is_none() {
            overflow = Some((out.len(), y));
        }
        if y.is_finite() && f as f64 != y {
            rounded += 1;
        }
        out.push(f);
    });
    if let Some((i, y)) = overflow {
        return Err(format!("scaled value {y:e} at voxel {} is outside the f32 range (±3.4e38)", position(i, dims)));
    }
    let mut notes =
        vec![format!("{ty} values scaled as value = stored * {slope} + {inter} (scl_slope, scl_inter), stored as f32")];
    if ty.size_bytes() == 8 && ty.is_integer() {
        notes.push(format!("{ty} values above 2^53 in magnitude were rounded before scaling"));
    }
    notes.push(if rounded == 0 {
        "every scaled voxel is exact in f32".to_string()
    } else {
        format!("{rounded} of {n} scaled voxels were rounded to f32")
    });
    Ok((VoxelData::F32(out), notes))
}

/// Builds the volume, turning the model's refusals (non-finite voxels, bad spacing) into an
/// error that names the file.
pub(crate) fn finish(
    path: &Path,
    dims: [u32; 3],
    spacing: [f64; 3],
    data: VoxelData,
    placement: Placement,
) -> Result<Volume> {
    Volume::new(volume_name(path), dims, spacing, data)
        .and_then(|v| v.with_placement(placement))
        .map_err(|e| Error::VolumeFile { path: path.to_path_buf(), problem: invalid_message(&e) })
}

/// [`finish`] for voxels left in their file (out of core), with the note that says so.
pub(crate) fn finish_out_of_core(
    path: &Path,
    dims: [u32; 3],
    spacing: [f64; 3],
    file: super::out_of_core::VoxelFile,
    placement: Placement,
) -> Result<(Volume, Vec<String>)> {
    let scalar = file.scalar_type();
    let volume = Volume::from_file(volume_name(path), dims, spacing, file)
        .and_then(|v| v.with_placement(placement))
        .map_err(|e| match e {
            e @ Error::VolumeFile { .. } => e,
            e => Error::VolumeFile { path: path.to_path_buf(), problem: invalid_message(&e) },
        })?;
    let mut notes =
        vec!["out of core: the voxels stay in the file and are read brick by brick as frames need them".to_string()];
    if scalar.stored_type().size_bytes() != scalar.size_bytes() || !scalar.is_exact_in_memory() {
        notes.push(format!("{scalar} voxels are converted to {} as they are read", scalar.stored_type().name()));
    }
    Ok((volume, notes))
}

/// A volume's name from its file: the file name without the volume extension.
fn volume_name(path: &Path) -> String {
    path.file_name()
        .map(|n| {
            let n = n.to_string_lossy();
            let lower = n.to_ascii_lowercase();
            [".nii.gz", ".nrrd", ".nhdr", ".mha", ".mhd", ".nii", ".hdr", ".raw", ".vti"]
                .iter()
                .find(|ext| lower.ends_with(*ext))
                .map(|ext| n[..n.len() - ext.len()].to_string())
                .unwrap_or_else(|| n.to_string())
        })
        .unwrap_or_default()
}

/// Wraps a problem into the crate's error for `path`.
pub(crate) fn file_error(path: &Path) -> impl Fn(String) -> Error + '_ {
    move |problem| Error::VolumeFile { path: path.to_path_buf(), problem }
}

/// A data file named in a header, relative to the header's directory unless absolute.
pub(crate) fn resolve(header: &Path, name: &str) -> PathBuf {
    let p = Path::new(name);
    if p.is_absolute() {
        p.to_path_buf()
    } else {
        header.parent().unwrap_or_else(|| Path::new("")).join(p)
    }
}

/// Total bytes of the given files (those that exist).
pub(crate) fn files_len(paths: &[&Path]) -> u64 {
    paths.iter().filter_map(|p| std::fs::metadata(p).ok()).map(|m| m.len()).sum()
}

/// Expands a printf-like file-name pattern (`slice%03d.raw`, one `%d`/`%i`/`%u` with optional
/// zero flag and width; `%%` is a literal `%`) over `min..=max` by `step`, at most `limit` names.
pub(crate) fn expand_pattern(
    pattern: &str,
    min: i64,
    max: i64,
    step: i64,
    limit: u64,
) -> std::result::Result<Vec<String>, String> {
    if step == 0 {
        return Err("file-name pattern: step 0".into());
    }
    let diff = max.checked_sub(min).ok_or("file-name pattern: range overflows")?;
    if diff.signum() * step.signum() < 0 {
        return Err(format!("file-name pattern: step {step} never gets from {min} to {max}"));
    }
    let count = diff.checked_div(step).ok_or("file-name pattern: range overflows")?.unsigned_abs() + 1;
    if count > limit {
        return Err(format!("file-name pattern names {count} files; the sizes allow at most {limit}"));
    }
    // Split into prefix, directive, suffix.
    let chars: Vec<char> = pattern.chars().collect();
    let mut prefix = String::new();
    let mut suffix = String::new();
    let mut spec: Option<(bool, usize)> = None;
    let mut i = 0;
    while i < chars.len() {
        let c = chars[i];
        let target = if spec.is_some() { &mut suffix } else { &mut prefix };
        if c != '%' {
            target.push(c);
            i += 1;
            continue;
        }
        if chars.get(i + 1) == Some(&'%') {
            target.push('%');
            i += 2;
            continue;
        }
        if spec.is_some() {
            return Err(format!("file-name pattern `{pattern}` has more than one % directive"));
        }
        let mut j = i + 1;
        let zero = chars.get(j) == Some(&'0');
        if zero {
            j += 1;
        }
        let mut width = 0usize;
        while let Some(d) = chars.get(j).and_then(|c| c.to_digit(10)) {
            width = width * 10 + d as usize;
            if width > 32 {
                return Err(format!("file-name pattern `{pattern}`: field width too large"));
            }
            j += 1;
        }
        match chars.get(j) {
            Some('d' | 'i' | 'u') => {}
            _ => return Err(format!("file-name pattern `{pattern}` needs one %d (or %0Nd) directive")),
        }
        spec = Some((zero, width));
        i = j + 1;
    }
    let (zero, width) = spec.ok_or_else(|| format!("file-name pattern `{pattern}` has no %d directive"))?;
    Ok((0..count)
        .map(|k| {
            let v = min + step * k as i64;
            let num = if zero { format!("{v:0width$}") } else { format!("{v:width$}") };
            format!("{prefix}{num}{suffix}")
        })
        .collect())
}

/// A number as it was most likely written: values that came from an f32 print as the f32.
pub(crate) fn short(v: f64) -> String {
    if (v as f32) as f64 == v {
        (v as f32).to_string()
    } else {
        v.to_string()
    }
}

/// A grid's placement from what its file says: index-axis vectors in world coordinates (each
/// as long as its spacing; fewer than three for 2-D data), the position of voxel `(0, 0, 0)`'s
/// centre, and the world. Returns the spacing, the placement and notes (oblique, left-handed,
/// rounding noise). Sheared and degenerate grids are refused.
pub(crate) fn place(
    directions: &[[f64; 3]],
    origin: Option<[f64; 3]>,
    space: Space,
    what: &str,
) -> std::result::Result<([f64; 3], Placement, Vec<String>), String> {
    let (lengths, axes, mut notes) = grid_axes(directions, what)?;
    if let Some(o) = origin {
        if o.iter().any(|c| !c.is_finite()) {
            return Err(format!("{what}: the origin {o:?} is not finite"));
        }
    }
    let placement = Placement { axes, origin: origin.map(DVec3::from), space };
    notes.extend(placement_notes(&placement, what));
    Ok(([lengths[0], lengths[1], lengths[2]], placement, notes))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn scalar_type_names_round_trip() {
        for t in ScalarType::ALL {
            assert_eq!(t.name().parse::<ScalarType>().unwrap(), t);
        }
        assert_eq!("unsigned  short".parse::<ScalarType>().unwrap(), ScalarType::UInt16);
        assert_eq!("f64".parse::<ScalarType>().unwrap(), ScalarType::Float64);
        assert!("complex".parse::<ScalarType>().unwrap_err().0.contains("unknown scalar type `complex`"));
        assert_eq!("BE".parse::<Endian>().unwrap(), Endian::Big);
    }

    #[test]
    fn patterns_expand() {
        assert_eq!(expand_pattern("s%03d.raw", 1, 3, 1, 10).unwrap(), ["s001.raw", "s002.raw", "s003.raw"]);
        assert_eq!(expand_pattern("%d%%.r", 4, 0, -2, 10).unwrap(), ["4%.r", "2%.r", "0%.r"]);
        assert!(expand_pattern("s.raw", 1, 3, 1, 10).unwrap_err().contains("no %d"));
        assert!(expand_pattern("s%d.raw", 1, 300, 1, 10).unwrap_err().contains("at most 10"));
        assert!(expand_pattern("s%d.raw", 1, 3, 0, 10).is_err());
        assert!(expand_pattern("s%d.raw", 3, 1, 1, 10).is_err());
    }

    #[test]
    fn conversions_note_precision() {
        let big = (1i32 << 24) + 1;
        let bytes: Vec<u8> = [1i32, big].iter().flat_map(|v| v.to_be_bytes()).collect();
        let (data, notes) = decode(bytes, ScalarType::Int32, Endian::Big, [2, 1, 1]).unwrap();
        assert_eq!(data, VoxelData::F32(vec![1.0, 16777216.0]));
        assert!(notes[0].contains("above 2^24") && notes[0].contains("1 of 2"), "{notes:?}");
        let bytes: Vec<u8> = [1e300f64].iter().flat_map(|v| v.to_le_bytes()).collect();
        assert!(decode(bytes, ScalarType::Float64, Endian::Little, [1, 1, 1]).unwrap_err().contains("f32 range"));
        let (data, _) = decode(vec![0xff, 0x7f], ScalarType::Int8, Endian::Little, [2, 1, 1]).unwrap();
        assert_eq!(data, VoxelData::I16(vec![-1, 127]));
        let (data, notes) =
            decode_scaled(&[1, 0, 2, 0], ScalarType::UInt16, Endian::Little, [2, 1, 1], 0.5, -1.0).unwrap();
        assert_eq!(data, VoxelData::F32(vec![-0.5, 0.0]));
        assert!(notes[0].contains("scl_slope"));
    }
}
