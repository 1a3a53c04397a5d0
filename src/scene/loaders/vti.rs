//! VTK XML image data (`.vti`): a small XML scan and the data decoding by hand.
//!
//! - `<VTKFile type="ImageData">` with `byte_order` (`LittleEndian`/`BigEndian`, honoured for
//!   the values and the block headers), `header_type` (`UInt32`, the default of version 0.1
//!   files, or `UInt64`) and `compressor` (none, or `vtkZLibDataCompressor`; LZ4 and LZMA are
//!   refused);
//! - `<ImageData WholeExtent Origin Spacing Direction>` with one `<Piece>` covering the whole
//!   extent; the dimensions are the extent's, the spacing `Spacing`; `Direction`, `Origin` and
//!   the extent's start place the volume in VTK's (unnamed) world, flipped, permuted or oblique
//!   (sheared directions refused, as for the other formats);
//! - the `<PointData>` array named by its `Scalars` attribute, or else the first; one
//!   component. Formats `ascii`, `binary` (base64 of the header and the data) and `appended`
//!   (`<AppendedData encoding="raw">` or `"base64"`, at the array's `offset`), each optionally
//!   zlib-compressed in VTK's blocks (`[blocks, block size, last block size, compressed
//!   sizes…]`);
//! - types `Int8` … `UInt64`, `Float32`, `Float64` under the loaders' type policy (UInt8,
//!   Int16, UInt16, Float32 exact; the others converted with notes).
//!
//! Every size is checked before allocation: the header's byte counts against the extent and
//! type, the compressed sizes against the bytes in the file, and each block is inflated to at
//! most the size its header gives (after the deflate-ratio plausibility check).

use std::io::Read;
use std::path::Path;

use super::common::{
    decode, expected_bytes, file_error, files_len, finish, place, Encoding, Endian, ParseError, ScalarType,
    MAX_DEFLATE_RATIO,
};
use super::{FileFormat, VolumeInfo};
use crate::error::Result;
use crate::scene::placement::{Placement, Space};
use crate::scene::volume::Volume;

/// How a `.vti` array's values are stored.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum VtiFormat {
    /// Decimal text inside the `DataArray` element.
    Ascii,
    /// Base64 inside the `DataArray` element.
    Binary,
    /// Raw bytes in `<AppendedData encoding="raw">`.
    AppendedRaw,
    /// Base64 in `<AppendedData encoding="base64">`.
    AppendedBase64,
}

impl std::fmt::Display for VtiFormat {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            VtiFormat::Ascii => "ascii",
            VtiFormat::Binary => "inline base64",
            VtiFormat::AppendedRaw => "appended raw",
            VtiFormat::AppendedBase64 => "appended base64",
        })
    }
}

/// One XML start tag: its name, attributes, and where its content begins.
#[derive(Debug, Clone)]
struct Element {
    name: String,
    attrs: Vec<(String, String)>,
    /// Byte offset just after the tag's `>`.
    content: usize,
    self_closing: bool,
}

impl Element {
    fn get(&self, key: &str) -> Option<&str> {
        self.attrs.iter().find(|(k, _)| k == key).map(|(_, v)| v.as_str())
    }
}

fn unescape(s: &str) -> String {
    s.replace("&lt;", "<").replace("&gt;", ">").replace("&quot;", "\"").replace("&apos;", "'").replace("&amp;", "&")
}

/// The start and end tags of an XML text, in order (`Err` for a tag that never closes).
/// Comments, processing instructions and declarations are skipped.
#[derive(Debug)]
enum Token {
    Start(Element),
    End(String),
}

fn tokens(xml: &str) -> std::result::Result<Vec<Token>, String> {
    let b = xml.as_bytes();
    let mut out = Vec::new();
    let mut i = 0;
    let find = |from: usize, pat: &str| xml[from..].find(pat).map(|k| from + k);
    while let Some(lt) = find(i, "<") {
        let rest = &xml[lt..];
        let skip_to = |pat: &str| find(lt, pat).map(|k| k + pat.len()).ok_or_else(|| format!("`{pat}` missing"));
        if rest.starts_with("<!--") {
            i = skip_to("-->").map_err(|_| format!("a comment at byte {lt} never ends"))?;
            continue;
        }
        if rest.starts_with("<?") {
            i = skip_to("?>").map_err(|_| format!("a processing instruction at byte {lt} never ends"))?;
            continue;
        }
        if rest.starts_with("<!") {
            i = skip_to(">").map_err(|_| format!("a declaration at byte {lt} never ends"))?;
            continue;
        }
        let close = rest.starts_with("</");
        let mut j = lt + if close { 2 } else { 1 };
        let name_start = j;
        while j < b.len() && (b[j].is_ascii_alphanumeric() || matches!(b[j], b'_' | b'-' | b':' | b'.')) {
            j += 1;
        }
        let name = xml[name_start..j].to_string();
        if name.is_empty() {
            return Err(format!("a `<` at byte {lt} does not start a tag"));
        }
        let mut attrs = Vec::new();
        loop {
            while j < b.len() && b[j].is_ascii_whitespace() {
                j += 1;
            }
            match b.get(j) {
                None => return Err(format!("the tag <{name}> at byte {lt} never ends")),
                Some(b'>') => {
                    j += 1;
                    break;
                }
                Some(b'/') if b.get(j + 1) == Some(&b'>') => {
                    j += 2;
                    break;
                }
                _ => {}
            }
            if close {
                return Err(format!("the end tag </{name}> at byte {lt} has more than a name"));
            }
            let key_start = j;
            while j < b.len() && !b[j].is_ascii_whitespace() && !matches!(b[j], b'=' | b'>' | b'/') {
                j += 1;
            }
            let key = xml[key_start..j].to_string();
            while j < b.len() && b[j].is_ascii_whitespace() {
                j += 1;
            }
            if b.get(j) != Some(&b'=') {
                return Err(format!("attribute `{key}` of <{name}> at byte {lt} has no value"));
            }
            j += 1;
            while j < b.len() && b[j].is_ascii_whitespace() {
                j += 1;
            }
            let quote = match b.get(j) {
                Some(&q @ (b'"' | b'\'')) => q,
                _ => return Err(format!("attribute `{key}` of <{name}> at byte {lt} is not quoted")),
            };
            let value_start = j + 1;
            let value_end = xml[value_start..]
                .find(quote as char)
                .map(|k| value_start + k)
                .ok_or_else(|| format!("attribute `{key}` of <{name}> at byte {lt} never ends"))?;
            attrs.push((key, unescape(&xml[value_start..value_end])));
            j = value_end + 1;
        }
        let self_closing = xml[..j].ends_with("/>");
        if close {
            out.push(Token::End(name));
        } else {
            out.push(Token::Start(Element { name, attrs, content: j, self_closing }));
        }
        i = j;
    }
    Ok(out)
}

/// What the XML part of a `.vti` file says.
#[derive(Debug, Clone, PartialEq)]
pub struct VtiHeader {
    /// Points along x, y, z (from `WholeExtent`).
    pub dims: [u32; 3],
    /// `WholeExtent`'s first index along each axis.
    pub extent_start: [i64; 3],
    /// `Origin`.
    pub origin: [f64; 3],
    /// Spacing along each axis (the length of each direction times `Spacing`).
    pub spacing: [f64; 3],
    /// Where the grid lies in VTK's world (`Direction`, `Origin`, the extent's start).
    pub placement: Placement,
    /// The chosen array's name.
    pub array: String,
    /// The chosen array's type.
    pub scalar_type: ScalarType,
    /// The file's byte order.
    pub endian: Endian,
    /// 8 for `header_type="UInt64"`, else 4.
    pub header_bytes: usize,
    /// Whether the data are zlib-compressed.
    pub compressed: bool,
    /// How the chosen array is stored.
    pub format: VtiFormat,
    /// Byte range of an inline array's text, or the array's offset into the appended data.
    location: Location,
    /// Orientation and other remarks.
    pub notes: Vec<String>,
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Location {
    Inline { start: usize, end: usize },
    Appended { offset: u64, data_start: usize, data_end: usize },
}

fn numbers<const N: usize>(e: &Element, key: &str, default: Option<[f64; N]>) -> std::result::Result<[f64; N], String> {
    let Some(text) = e.get(key) else {
        return default.ok_or_else(|| format!("<{}> has no `{key}`", e.name));
    };
    let v: Vec<f64> = text
        .split_whitespace()
        .map(|t| t.parse::<f64>().map_err(|_| format!("{key} `{text}`: `{t}` is not a number")))
        .collect::<std::result::Result<_, _>>()?;
    <[f64; N]>::try_from(v.as_slice()).map_err(|_| format!("{key} `{text}` has {} values, not {N}", v.len()))
}

fn extent(e: &Element, key: &str) -> std::result::Result<[i64; 6], String> {
    let text = e.get(key).ok_or_else(|| format!("<{}> has no `{key}`", e.name))?;
    let v: Vec<i64> = text
        .split_whitespace()
        .map(|t| t.parse::<i64>().map_err(|_| format!("{key} `{text}`: `{t}` is not an integer")))
        .collect::<std::result::Result<_, _>>()?;
    <[i64; 6]>::try_from(v.as_slice()).map_err(|_| format!("{key} `{text}` has {} values, not 6", v.len()))
}

fn vtk_type(name: &str) -> std::result::Result<ScalarType, String> {
    Ok(match name {
        "Int8" | "Char" => ScalarType::Int8,
        "UInt8" | "UnsignedChar" => ScalarType::UInt8,
        "Int16" | "Short" => ScalarType::Int16,
        "UInt16" | "UnsignedShort" => ScalarType::UInt16,
        "Int32" | "Int" => ScalarType::Int32,
        "UInt32" | "UnsignedInt" => ScalarType::UInt32,
        "Int64" | "Long" | "LongLong" => ScalarType::Int64,
        "UInt64" | "UnsignedLong" | "UnsignedLongLong" => ScalarType::UInt64,
        "Float32" | "Float" => ScalarType::Float32,
        "Float64" | "Double" => ScalarType::Float64,
        other => {
            return Err(format!(
                "DataArray type `{other}` is not supported (Int8, UInt8, Int16, UInt16, Int32, UInt32, Int64, UInt64, \
                 Float32, Float64)"
            ))
        }
    })
}

/// The appended data: where its bytes begin (just after the `_`) and end (at the closing tag),
/// and its encoding.
#[derive(Debug, Clone)]
struct Appended {
    start: usize,
    end: usize,
    encoding: String,
}

/// The XML text before the appended data, and the appended data if the file has them.
fn split_appended(bytes: &[u8]) -> std::result::Result<(&str, Option<Appended>), String> {
    let tag = b"<AppendedData";
    let at = bytes.windows(tag.len()).position(|w| w == tag);
    let xml_end = at.unwrap_or(bytes.len());
    let xml = std::str::from_utf8(&bytes[..xml_end])
        .map_err(|e| format!("the XML is not valid UTF-8 (byte {})", e.valid_up_to()))?;
    let Some(at) = at else { return Ok((xml, None)) };
    let gt = bytes[at..].iter().position(|&c| c == b'>').map(|k| at + k).ok_or("<AppendedData> never ends")?;
    let open = std::str::from_utf8(&bytes[at..=gt]).map_err(|_| "the <AppendedData> tag is not valid UTF-8")?;
    let encoding = match tokens(open)?.into_iter().next() {
        Some(Token::Start(e)) => e.get("encoding").unwrap_or("raw").to_string(),
        _ => return Err("the <AppendedData> tag cannot be read".into()),
    };
    let underscore = bytes[gt + 1..]
        .iter()
        .position(|&c| !c.is_ascii_whitespace())
        .map(|k| gt + 1 + k)
        .filter(|&k| bytes[k] == b'_')
        .ok_or("<AppendedData> must start with `_` before its data")?;
    let close = b"</AppendedData>";
    let end = bytes[underscore..]
        .windows(close.len())
        .rposition(|w| w == close)
        .map(|k| underscore + k)
        .ok_or("<AppendedData> is never closed: truncated?")?;
    Ok((xml, Some(Appended { start: underscore + 1, end, encoding })))
}

/// Parses the XML part of a `.vti` file (see the module documentation). Public so fuzzers and
/// tools can drive it without files.
pub fn parse_vti_header(bytes: &[u8]) -> std::result::Result<VtiHeader, ParseError> {
    header(bytes).map_err(ParseError)
}

fn header(bytes: &[u8]) -> std::result::Result<VtiHeader, String> {
    let (xml, appended) = split_appended(bytes)?;
    let toks = tokens(xml)?;
    let mut stack: Vec<String> = Vec::new();
    let (mut file, mut image, mut piece) = (None, None, None);
    let mut pieces = 0;
    let mut point_data: Option<Element> = None;
    let mut arrays: Vec<(Element, Option<usize>)> = Vec::new();
    let mut cell_arrays = 0;
    for (k, t) in toks.iter().enumerate() {
        match t {
            Token::Start(e) => {
                let parent = stack.last().map(String::as_str);
                match (parent, e.name.as_str()) {
                    (None, "VTKFile") => file = Some(e.clone()),
                    (None, other) => return Err(format!("the root element is <{other}>, not <VTKFile>")),
                    (Some("VTKFile"), "ImageData") => image = Some(e.clone()),
                    (Some("ImageData"), "Piece") => {
                        pieces += 1;
                        if piece.is_none() {
                            piece = Some(e.clone());
                        }
                    }
                    (Some("Piece"), "PointData") if pieces == 1 => point_data = Some(e.clone()),
                    (Some("PointData"), "DataArray") if pieces == 1 => {
                        // Inline content ends at the next tag.
                        let end = match toks.get(k + 1) {
                            Some(Token::End(n)) if n == "DataArray" => {
                                xml[e.content..].find("</DataArray").map(|i| e.content + i)
                            }
                            _ => None,
                        };
                        arrays.push((e.clone(), if e.self_closing { None } else { end }));
                    }
                    (Some("CellData"), "DataArray") => cell_arrays += 1,
                    _ => {}
                }
                if !e.self_closing {
                    stack.push(e.name.clone());
                }
            }
            Token::End(name) => match stack.pop() {
                Some(open) if &open == name => {}
                Some(open) => return Err(format!("</{name}> closes <{open}>")),
                None => return Err(format!("</{name}> closes nothing")),
            },
        }
    }
    let file = file.ok_or("not a VTK XML file: no <VTKFile> element")?;
    match file.get("type") {
        Some("ImageData") => {}
        Some(other) => return Err(format!("VTKFile type `{other}` is not ImageData (.vti)")),
        None => return Err("<VTKFile> has no `type`".into()),
    }
    let endian = match file.get("byte_order") {
        None | Some("LittleEndian") => Endian::Little,
        Some("BigEndian") => Endian::Big,
        Some(other) => return Err(format!("byte_order `{other}`: expected LittleEndian or BigEndian")),
    };
    let header_bytes = match file.get("header_type") {
        None | Some("UInt32") => 4,
        Some("UInt64") => 8,
        Some(other) => return Err(format!("header_type `{other}`: expected UInt32 or UInt64")),
    };
    let compressed = match file.get("compressor") {
        None | Some("") => false,
        Some("vtkZLibDataCompressor") => true,
        Some(other) => {
            return Err(format!("compressor `{other}` is not supported (only vtkZLibDataCompressor, or none)"))
        }
    };
    let image = image.ok_or("no <ImageData> element")?;
    let whole = extent(&image, "WholeExtent")?;
    let piece = piece.ok_or("<ImageData> has no <Piece>")?;
    if pieces > 1 {
        return Err(format!("{pieces} pieces: only files with one <Piece> covering the WholeExtent are supported"));
    }
    let piece_extent = extent(&piece, "Extent")?;
    if piece_extent != whole {
        return Err(format!(
            "the piece's Extent {piece_extent:?} differs from the WholeExtent {whole:?}: partial pieces are not supported"
        ));
    }
    let mut dims = [0u32; 3];
    for axis in 0..3 {
        let (a, b) = (whole[2 * axis], whole[2 * axis + 1]);
        let n =
            b.checked_sub(a).and_then(|d| d.checked_add(1)).filter(|&n| n >= 1).ok_or_else(|| {
                format!("WholeExtent {whole:?}: axis {axis} runs from {a} to {b}, which holds no points")
            })?;
        dims[axis] = u32::try_from(n).map_err(|_| format!("WholeExtent {whole:?}: {n} points along axis {axis}"))?;
    }
    expected_bytes(dims, ScalarType::UInt8)?;
    let origin = numbers::<3>(&image, "Origin", Some([0.0; 3]))?;
    let spacing = numbers::<3>(&image, "Spacing", Some([1.0; 3]))?;
    for (axis, s) in spacing.iter().enumerate() {
        if !(s.is_finite() && *s != 0.0) {
            return Err(format!("Spacing: spacing along axis {axis} is {s}; it must be finite and non-zero"));
        }
    }
    let m = numbers::<9>(&image, "Direction", Some([1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]))?;
    // Direction is row-major; axis i runs along its column i.
    let directions: Vec<[f64; 3]> =
        (0..3).map(|i| [m[i] * spacing[i], m[3 + i] * spacing[i], m[6 + i] * spacing[i]]).collect();
    // The first point (the extent's start) lies at Origin + Direction · (start · Spacing).
    let start = [whole[0] as f64, whole[2] as f64, whole[4] as f64];
    let first: [f64; 3] = std::array::from_fn(|c| origin[c] + (0..3).map(|a| directions[a][c] * start[a]).sum::<f64>());
    let (spacing, placement, mut notes) = place(&directions, Some(first), Space::Unnamed, "Direction")?;
    if arrays.is_empty() {
        return Err(if cell_arrays > 0 {
            "only CellData arrays: vkdvr reads point data (values at the grid points)".into()
        } else {
            "the piece has no PointData DataArray".into()
        });
    }
    let names: Vec<String> = arrays.iter().map(|(e, _)| e.get("Name").unwrap_or("").to_string()).collect();
    let chosen = match point_data.as_ref().and_then(|p| p.get("Scalars")) {
        Some(active) => names.iter().position(|n| n == active).ok_or_else(|| {
            format!("the active Scalars `{active}` is not among the PointData arrays ({})", names.join(", "))
        })?,
        None => 0,
    };
    if arrays.len() > 1 {
        notes.push(format!(
            "{} PointData arrays ({}); `{}` was read ({})",
            arrays.len(),
            names.join(", "),
            names[chosen],
            if point_data.as_ref().and_then(|p| p.get("Scalars")).is_some() {
                "the active Scalars"
            } else {
                "the first"
            }
        ));
    }
    let (array, inline_end) = &arrays[chosen];
    let what = format!("DataArray `{}`", names[chosen]);
    let scalar_type = vtk_type(array.get("type").ok_or_else(|| format!("{what} has no `type`"))?)?;
    match array.get("NumberOfComponents") {
        None | Some("1") => {}
        Some(n) => return Err(format!("{what} has NumberOfComponents {n}: only scalars (1 component) are supported")),
    }
    let (format, location) = match array.get("format").unwrap_or("ascii") {
        f @ ("ascii" | "binary") => {
            let end = inline_end.ok_or_else(|| format!("{what} ({f}) has no content"))?;
            let format = if f == "ascii" { VtiFormat::Ascii } else { VtiFormat::Binary };
            (format, Location::Inline { start: array.content, end })
        }
        "appended" => {
            let Appended { start: data_start, end: data_end, encoding } =
                appended.clone().ok_or_else(|| format!("{what} is appended but the file has no <AppendedData>"))?;
            let offset = array
                .get("offset")
                .ok_or_else(|| format!("{what} is appended but has no `offset`"))?
                .trim()
                .parse::<u64>()
                .map_err(|_| {
                    format!("{what}: offset `{}` is not a non-negative integer", array.get("offset").unwrap_or(""))
                })?;
            let format = match encoding.as_str() {
                "raw" => VtiFormat::AppendedRaw,
                "base64" => VtiFormat::AppendedBase64,
                other => return Err(format!("AppendedData encoding `{other}`: expected raw or base64")),
            };
            (format, Location::Appended { offset, data_start, data_end })
        }
        other => return Err(format!("{what}: format `{other}` (expected ascii, binary or appended)")),
    };
    Ok(VtiHeader {
        dims,
        extent_start: [whole[0], whole[2], whole[4]],
        origin,
        spacing,
        placement,
        array: names[chosen].clone(),
        scalar_type,
        endian,
        header_bytes,
        compressed,
        format,
        location,
        notes,
    })
}

/// Decodes concatenated base64 streams (VTK encodes a header and its data separately, each with
/// its own padding), ignoring whitespace.
fn base64(text: &[u8]) -> std::result::Result<Vec<u8>, String> {
    fn value(c: u8) -> Option<u32> {
        Some(match c {
            b'A'..=b'Z' => c - b'A',
            b'a'..=b'z' => c - b'a' + 26,
            b'0'..=b'9' => c - b'0' + 52,
            b'+' => 62,
            b'/' => 63,
            _ => return None,
        } as u32)
    }
    let mut out = Vec::new();
    out.try_reserve(text.len() / 4 * 3).map_err(|_| "cannot allocate the decoded data".to_string())?;
    let mut group = [0u8; 4];
    let mut n = 0;
    for (i, &c) in text.iter().enumerate() {
        if c.is_ascii_whitespace() {
            continue;
        }
        if c != b'=' && value(c).is_none() {
            return Err(format!("base64 data: `{}` at character {i} is not base64", c as char));
        }
        group[n] = c;
        n += 1;
        if n == 4 {
            let pad = group.iter().rev().take_while(|&&c| c == b'=').count();
            if pad > 2 || group[..4 - pad].contains(&b'=') {
                return Err(format!("base64 data: misplaced `=` before character {i}"));
            }
            let mut word = 0u32;
            for &c in &group[..4 - pad] {
                word = (word << 6) | value(c).unwrap_or(0);
            }
            word <<= 6 * pad as u32;
            let bytes = word.to_be_bytes();
            out.extend_from_slice(&bytes[1..4 - pad]);
            n = 0;
        }
    }
    if n != 0 {
        return Err(format!("base64 data: {n} characters left over (not a multiple of 4)"));
    }
    Ok(out)
}

fn header_word(b: &[u8], at: usize, size: usize, endian: Endian) -> Option<u64> {
    let s = b.get(at..at + size)?;
    let mut w = [0u8; 8];
    match endian {
        Endian::Little => w[..size].copy_from_slice(s),
        Endian::Big => {
            w[..size].copy_from_slice(s);
            w[..size].reverse();
        }
    }
    Some(u64::from_le_bytes(w))
}

/// The array's bytes from its binary form (header and data, after any base64 decoding).
fn binary_values(stream: &[u8], h: &VtiHeader, expected: u64) -> std::result::Result<Vec<u8>, String> {
    let hs = h.header_bytes;
    let word = |i: usize| {
        header_word(stream, i * hs, hs, h.endian)
            .ok_or_else(|| format!("truncated: the data header ends after {} bytes", stream.len()))
    };
    if !h.compressed {
        let count = word(0)?;
        if count != expected {
            return Err(format!(
                "header/size mismatch: the data header gives {count} bytes, the extent and type need {expected}"
            ));
        }
        let data = &stream[hs..];
        if (data.len() as u64) < expected {
            return Err(format!("truncated: expected {expected} bytes of voxel data, found {}", data.len()));
        }
        return Ok(data[..expected as usize].to_vec());
    }
    let blocks = word(0)?;
    let block_size = word(1)?;
    let last = word(2)?;
    if blocks == 0 || block_size == 0 {
        return Err(format!("the compression header gives {blocks} blocks of {block_size} bytes"));
    }
    let header_len =
        blocks.checked_add(3).and_then(|n| n.checked_mul(hs as u64)).filter(|&n| n <= stream.len() as u64).ok_or_else(
            || format!("truncated: the compression header gives {blocks} blocks, more than the data can describe"),
        )? as usize;
    let last_size = if last == 0 { block_size } else { last };
    let total = (blocks - 1).checked_mul(block_size).and_then(|n| n.checked_add(last_size));
    if total != Some(expected) || last_size > block_size {
        return Err(format!(
            "header/size mismatch: {blocks} blocks of {block_size} bytes (the last {last_size}) are not the {expected} \
             bytes the extent and type need"
        ));
    }
    // Every block's sizes are checked before anything is allocated or inflated.
    let mut at = header_len;
    let mut spans = Vec::with_capacity(blocks as usize);
    for i in 0..blocks as usize {
        let size = if i + 1 == blocks as usize { last_size } else { block_size };
        let compressed = word(3 + i)?;
        let available = (stream.len() - at) as u64;
        if compressed > available {
            return Err(format!("truncated: block {i} has {compressed} compressed bytes but only {available} remain"));
        }
        if compressed.saturating_mul(MAX_DEFLATE_RATIO).saturating_add(1024) < size {
            return Err(format!(
                "header/size mismatch: block {i}'s {compressed} compressed bytes cannot expand to {size}"
            ));
        }
        spans.push((at, compressed as usize, size));
        at += compressed as usize;
    }
    let mut out = Vec::new();
    out.try_reserve_exact(expected as usize).map_err(|_| format!("cannot allocate {expected} bytes for the voxels"))?;
    for (i, (at, compressed, size)) in spans.into_iter().enumerate() {
        let before = out.len();
        let result = flate2::read::ZlibDecoder::new(&stream[at..at + compressed]).take(size + 1).read_to_end(&mut out);
        if let Err(e) = result {
            return Err(format!("zlib data is corrupt or truncated in block {i} ({e})"));
        }
        let got = (out.len() - before) as u64;
        if got != size {
            return Err(format!(
                "{}: block {i} inflates to {} bytes, its header says {size}",
                if got < size { "truncated" } else { "header/size mismatch" },
                if got > size { format!("more than {size}") } else { got.to_string() }
            ));
        }
    }
    Ok(out)
}

/// Parses decimal text into little-endian bytes of `ty`.
fn ascii_values(text: &str, ty: ScalarType, count: u64) -> std::result::Result<Vec<u8>, String> {
    let mut out = Vec::new();
    out.try_reserve(count as usize * ty.size_bytes()).map_err(|_| "cannot allocate the voxels".to_string())?;
    let mut found = 0u64;
    for token in text.split_ascii_whitespace() {
        if found == count {
            return Err(format!("header/size mismatch: more than the {count} values the extent needs"));
        }
        let bad = || format!("value {found} `{token}` is not a valid {ty}");
        macro_rules! int {
            ($t:ty) => {
                out.extend_from_slice(&token.parse::<$t>().map_err(|_| bad())?.to_le_bytes())
            };
        }
        match ty {
            ScalarType::Int8 => int!(i8),
            ScalarType::UInt8 => int!(u8),
            ScalarType::Int16 => int!(i16),
            ScalarType::UInt16 => int!(u16),
            ScalarType::Int32 => int!(i32),
            ScalarType::UInt32 => int!(u32),
            ScalarType::Int64 => int!(i64),
            ScalarType::UInt64 => int!(u64),
            ScalarType::Float32 => int!(f32),
            ScalarType::Float64 => int!(f64),
        }
        found += 1;
    }
    if found < count {
        return Err(format!("truncated: expected {count} values, found {found}"));
    }
    Ok(out)
}

/// Loads a `.vti` file.
pub fn load(path: &Path) -> Result<(Volume, VolumeInfo)> {
    let err = file_error(path);
    let (_, len) = super::common::open(path, "the file").map_err(&err)?;
    let mut bytes = Vec::new();
    bytes.try_reserve_exact(len as usize).map_err(|_| err(format!("cannot allocate {len} bytes to read the file")))?;
    std::fs::File::open(path)
        .and_then(|f| f.take(len).read_to_end(&mut bytes))
        .map_err(|e| err(format!("reading failed: {e}")))?;
    let h = header(&bytes).map_err(&err)?;
    let ty = h.scalar_type;
    let data_bytes = expected_bytes(h.dims, ty).map_err(&err)?;
    let count = h.dims.iter().map(|&d| d as u64).product::<u64>();
    let raw = match (h.format, h.location) {
        (VtiFormat::Ascii, Location::Inline { start, end }) => {
            let text = std::str::from_utf8(&bytes[start..end]).map_err(|_| err("ascii data is not text".into()))?;
            ascii_values(text, ty, count).map_err(&err)?
        }
        (VtiFormat::Binary, Location::Inline { start, end }) => {
            let stream = base64(&bytes[start..end]).map_err(&err)?;
            binary_values(&stream, &h, data_bytes).map_err(&err)?
        }
        (format, Location::Appended { offset, data_start, data_end }) => {
            let appended = &bytes[data_start..data_end];
            let at = usize::try_from(offset).ok().filter(|&o| o <= appended.len()).ok_or_else(|| {
                err(format!("offset {offset} is beyond the {} bytes of appended data", appended.len()))
            })?;
            if format == VtiFormat::AppendedBase64 {
                // The base64 runs until the closing tag.
                let text = &appended[at..];
                let end = text.iter().position(|&c| c == b'<').unwrap_or(text.len());
                let stream = base64(&text[..end]).map_err(&err)?;
                binary_values(&stream, &h, data_bytes).map_err(&err)?
            } else {
                binary_values(&appended[at..], &h, data_bytes).map_err(&err)?
            }
        }
        (format, location) => return Err(err(format!("{format} data at {location:?}: inconsistent header"))),
    };
    let endian = if h.format == VtiFormat::Ascii { Endian::Little } else { h.endian };
    let (data, notes) = decode(raw, ty, endian, h.dims).map_err(&err)?;
    let mut all = h.notes.clone();
    all.extend(notes);
    let volume = finish(path, h.dims, h.spacing, data, h.placement)?;
    let info = VolumeInfo {
        path: path.to_path_buf(),
        format: FileFormat::VtkImageData { format: h.format },
        encoding: if h.format == VtiFormat::Ascii {
            Encoding::Ascii
        } else if h.compressed {
            Encoding::Zlib
        } else {
            Encoding::Raw
        },
        data_files: Vec::new(),
        original_type: ty,
        stored_type: volume.voxel_type(),
        endian: (h.format != VtiFormat::Ascii && ty.size_bytes() > 1).then_some(h.endian),
        dims: h.dims,
        spacing: h.spacing,
        placement: *volume.placement(),
        value_range: volume.value_range(),
        data_bytes,
        file_bytes: files_len(&[path]),
        memory_bytes: volume.size_bytes(),
        notes: all,
    };
    Ok((volume, info))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn base64_streams_concatenate() {
        assert_eq!(base64(b"TWFu").unwrap(), b"Man");
        assert_eq!(base64(b"TWE=\n TQ==").unwrap(), b"MaM");
        assert!(base64(b"TWF").unwrap_err().contains("left over"));
        assert!(base64(b"T=Fu").unwrap_err().contains("misplaced"));
        assert!(base64(b"TW*u").unwrap_err().contains("`*`"));
    }

    #[test]
    fn xml_scan() {
        let t = tokens("<?xml version=\"1.0\"?><!-- c --><A x='1' y = \"a &amp; b\"><B/></A>").unwrap();
        assert_eq!(t.len(), 3);
        match &t[0] {
            Token::Start(e) => assert_eq!((e.get("x"), e.get("y")), (Some("1"), Some("a & b"))),
            Token::End(_) => panic!(),
        }
        assert!(matches!(&t[1], Token::Start(e) if e.self_closing));
        assert!(tokens("<A x=1>").unwrap_err().contains("not quoted"));
        assert!(tokens("<A x='1'").unwrap_err().contains("never ends"));
    }
}
