//! MetaImage (ITK's MetaIO): `.mhd` headers with detached data and `.mha` files with the data
//! after the header (`ElementDataFile = LOCAL`).
//!
//! Supported: `NDims` 2 or 3 (or 4 with a last size of 1), `DimSize`, `ElementType`
//! `MET_UCHAR`/`CHAR`/`USHORT`/`SHORT`/`UINT`/`INT`/`ULONG`/`LONG`/`ULONG_LONG`/`LONG_LONG`/
//! `FLOAT`/`DOUBLE`, `ElementSpacing` (or `ElementSize`), `BinaryDataByteOrderMSB` (or
//! `ElementByteOrderMSB`), `CompressedData` (zlib, or gzip detected by its magic) with an
//! optional `CompressedDataSize`, `BinaryData = False` (text), `HeaderSize` (including `-1`),
//! `ElementDataFile` as `LOCAL`, one file, `LIST [subdim]` or a `%d` pattern, and
//! `TransformMatrix` (alias `Rotation`, `Orientation`) and `Offset` (alias `Origin`,
//! `Position`) as the volume's placement in ITK's LPS world (`AnatomicalOrientation` is ignored,
//! as ITK ignores it). Other keys, standard
//! or user-defined, are ignored as MetaIO does; a key given twice is an error.

use std::io::Read;
use std::path::{Path, PathBuf};

use super::common::{
    check_spacing, decode, dim_u32, expand_pattern, expected_bytes, file_error, files_len, finish, open, place,
    read_region, resolve, ByteSkip, Encoding, Endian, ParseError, Region, ScalarType, MAX_HEADER_BYTES,
};
use super::{FileFormat, VolumeInfo};
use crate::error::Result;
use crate::scene::placement::{Placement, Space};
use crate::scene::volume::Volume;

/// Where a MetaImage header says its data is.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum MetaDataFile {
    /// Right after the `ElementDataFile = LOCAL` line.
    Local,
    /// Separate file(s), relative to the header unless absolute, each holding an equal share.
    Files(Vec<String>),
}

/// A parsed and validated MetaImage header.
#[derive(Debug, Clone, PartialEq)]
pub struct MetaImageHeader {
    /// `NDims`.
    pub ndims: usize,
    /// `DimSize`, one per dimension.
    pub dim_size: Vec<u64>,
    /// `ElementType`.
    pub element_type: ScalarType,
    /// Byte order (`BinaryDataByteOrderMSB`; little-endian when absent).
    pub endian: Endian,
    /// The encoding (raw, zlib, or ascii for `BinaryData = False`).
    pub encoding: Encoding,
    /// `CompressedDataSize`, when given.
    pub compressed_size: Option<u64>,
    /// `HeaderSize` (`-1`: the data is the end of the file).
    pub header_size: i64,
    /// Where the data is.
    pub data_file: MetaDataFile,
    /// Byte offset just past the `ElementDataFile` line.
    pub data_offset: usize,
    /// Voxel counts along x, y, z.
    pub dims: [u32; 3],
    /// World units per voxel along x, y, z.
    pub spacing: [f64; 3],
    /// Where the grid lies in ITK's LPS world (`TransformMatrix`, `Offset`); the default
    /// placement when the header gives neither.
    pub placement: Placement,
    /// Remarks on orientation and defaults.
    pub notes: Vec<String>,
}

fn excerpt(s: &str) -> String {
    let mut out: String = s.chars().take(60).collect();
    if s.chars().count() > 60 {
        out.push('…');
    }
    out
}

fn element_type(value: &str) -> std::result::Result<ScalarType, String> {
    Ok(match value.to_ascii_uppercase().as_str() {
        "MET_CHAR" => ScalarType::Int8,
        "MET_UCHAR" => ScalarType::UInt8,
        "MET_SHORT" => ScalarType::Int16,
        "MET_USHORT" => ScalarType::UInt16,
        "MET_INT" | "MET_LONG" => ScalarType::Int32,
        "MET_UINT" | "MET_ULONG" => ScalarType::UInt32,
        "MET_LONG_LONG" => ScalarType::Int64,
        "MET_ULONG_LONG" => ScalarType::UInt64,
        "MET_FLOAT" => ScalarType::Float32,
        "MET_DOUBLE" => ScalarType::Float64,
        v if v.starts_with("MET_") && (v.ends_with("_ARRAY") || v.ends_with("_MATRIX") || v == "MET_STRING") => {
            return Err(format!("ElementType `{value}` is not supported (only scalar element types are)"))
        }
        _ => return Err(format!("unknown ElementType `{}`", excerpt(value))),
    })
}

fn boolean(value: &str, key: &str) -> std::result::Result<bool, String> {
    match value.to_ascii_lowercase().as_str() {
        "true" | "1" | "yes" => Ok(true),
        "false" | "0" | "no" => Ok(false),
        _ => Err(format!("{key}: `{}` is neither True nor False", excerpt(value))),
    }
}

fn numbers(value: &str, key: &str) -> std::result::Result<Vec<f64>, String> {
    value
        .split_whitespace()
        .map(|t| t.parse::<f64>().map_err(|_| format!("{key}: `{}` is not a number", excerpt(t))))
        .collect()
}

/// Parses and validates a MetaImage header from the first bytes of a file. The header ends
/// with the `ElementDataFile` line (for `LIST`, with the file names after it); attached data
/// starts right after it.
pub fn parse_metaimage_header(bytes: &[u8]) -> std::result::Result<MetaImageHeader, ParseError> {
    let mut seen: Vec<(String, usize, String)> = Vec::new();
    let mut offset = 0usize;
    let mut number = 0usize;
    let mut data_offset = None;
    let mut list: Option<Vec<String>> = None;
    while offset < bytes.len() {
        number += 1;
        let rest = &bytes[offset..];
        let (raw, next) = match rest.iter().position(|&b| b == b'\n') {
            Some(nl) => (&rest[..nl], offset + nl + 1),
            None => (rest, bytes.len()),
        };
        let line = std::str::from_utf8(raw).map_err(|e| {
            if number == 1 {
                ParseError("not a MetaImage header: line 1 is not text".to_string())
            } else {
                ParseError(format!(
                    "the header is not valid UTF-8 text (line {number}, invalid byte at offset {})",
                    offset + e.valid_up_to()
                ))
            }
        })?;
        let line = line.strip_suffix('\r').unwrap_or(line);
        offset = next;
        if let Some(files) = list.as_mut() {
            // After `ElementDataFile = LIST`, one file name per line up to the first blank
            // line or the end of the header.
            let name = line.trim();
            if name.is_empty() {
                data_offset = Some(offset);
                break;
            }
            files.push(name.to_string());
            data_offset = Some(offset);
            continue;
        }
        if line.trim().is_empty() {
            continue;
        }
        let eq = line.find('=').ok_or_else(|| {
            if seen.is_empty() {
                ParseError(format!("not a MetaImage header: line 1 (`{}`) is not `Key = Value`", excerpt(line)))
            } else {
                ParseError(format!("line {number} (`{}`) is not `Key = Value`", excerpt(line)))
            }
        })?;
        let key = line[..eq].trim().to_string();
        let value = line[eq + 1..].trim().to_string();
        if key.is_empty() {
            return Err(ParseError(format!("line {number}: empty key before `=`")));
        }
        let lower = key.to_ascii_lowercase();
        if let Some((_, earlier, _)) = seen.iter().find(|(k, _, _)| k.to_ascii_lowercase() == lower) {
            return Err(ParseError(format!("duplicate key: `{key}` appears twice (lines {earlier} and {number})")));
        }
        let is_data_file = lower == "elementdatafile";
        let is_list = is_data_file && value.split_whitespace().next().is_some_and(|t| t.eq_ignore_ascii_case("LIST"));
        seen.push((key, number, value));
        if is_list {
            list = Some(Vec::new());
            data_offset = Some(offset);
        } else if is_data_file {
            data_offset = Some(offset);
            break;
        }
    }
    let data_offset = data_offset.ok_or_else(|| {
        if seen.is_empty() {
            ParseError("not a MetaImage header: no `Key = Value` lines".into())
        } else {
            ParseError("missing required key `ElementDataFile` (it must be the header's last line)".into())
        }
    })?;
    validate(&seen, list, data_offset).map_err(ParseError)
}

fn validate(
    seen: &[(String, usize, String)],
    list: Option<Vec<String>>,
    data_offset: usize,
) -> std::result::Result<MetaImageHeader, String> {
    let get = |name: &str| seen.iter().find(|(k, _, _)| k.eq_ignore_ascii_case(name)).map(|(_, _, v)| v.as_str());
    let required = |name: &str| get(name).ok_or_else(|| format!("missing required key `{name}`"));
    if let Some(t) = get("ObjectType") {
        if !t.eq_ignore_ascii_case("Image") {
            return Err(format!("ObjectType is `{}`; only `Image` can be loaded", excerpt(t)));
        }
    }
    let ndims_value = required("NDims")?;
    let ndims: usize =
        ndims_value.parse().map_err(|_| format!("NDims: `{}` is not a positive integer", excerpt(ndims_value)))?;
    if !(1..=16).contains(&ndims) {
        return Err(format!("NDims {ndims} is outside 1..16"));
    }
    let dim_size = required("DimSize")?
        .split_whitespace()
        .map(|t| t.parse::<u64>().map_err(|_| format!("DimSize: `{}` is not a non-negative integer", excerpt(t))))
        .collect::<std::result::Result<Vec<u64>, String>>()?;
    if dim_size.len() != ndims {
        return Err(format!("DimSize has {} entries but NDims is {ndims}", dim_size.len()));
    }
    if let Some(axis) = dim_size.iter().position(|&s| s == 0) {
        return Err(format!("DimSize: axis {axis} has size 0"));
    }
    let element_type = element_type(required("ElementType")?)?;
    if let Some(c) = get("ElementNumberOfChannels") {
        if c.trim() != "1" {
            return Err(format!(
                "ElementNumberOfChannels is {}; only one channel (scalar voxels) is supported",
                excerpt(c)
            ));
        }
    }
    let kept = match ndims {
        2 | 3 => ndims,
        4 if dim_size[3] == 1 => 3,
        _ => {
            return Err(format!(
                "NDims {ndims} (DimSize {}) is not supported: only 2-D, 3-D, and 4-D with a last size of 1",
                dim_size.iter().map(|s| s.to_string()).collect::<Vec<_>>().join(" ")
            ))
        }
    };
    let mut notes = Vec::new();
    if ndims == 2 {
        notes.push("2-D data: loaded as a single slice (nz = 1)".into());
    }
    let mut dims = [1u32; 3];
    for axis in 0..kept {
        dims[axis] = dim_u32(dim_size[axis], axis)?;
    }
    expected_bytes(dims, element_type)?;

    let msb = match (get("BinaryDataByteOrderMSB"), get("ElementByteOrderMSB")) {
        (Some(a), Some(b)) => {
            let (a, b) = (boolean(a, "BinaryDataByteOrderMSB")?, boolean(b, "ElementByteOrderMSB")?);
            if a != b {
                return Err("BinaryDataByteOrderMSB and ElementByteOrderMSB disagree".into());
            }
            a
        }
        (Some(a), None) => boolean(a, "BinaryDataByteOrderMSB")?,
        (None, Some(b)) => boolean(b, "ElementByteOrderMSB")?,
        (None, None) => false,
    };
    let endian = if msb { Endian::Big } else { Endian::Little };
    let compressed = get("CompressedData").map(|v| boolean(v, "CompressedData")).transpose()?.unwrap_or(false);
    let binary = get("BinaryData").map(|v| boolean(v, "BinaryData")).transpose()?.unwrap_or(true);
    let encoding = match (binary, compressed) {
        (true, false) => Encoding::Raw,
        (true, true) => Encoding::Zlib,
        (false, false) => Encoding::Ascii,
        (false, true) => return Err("CompressedData = True with BinaryData = False is not supported".into()),
    };
    let compressed_size = match get("CompressedDataSize") {
        Some(v) if compressed => Some(
            v.parse::<u64>()
                .map_err(|_| format!("CompressedDataSize: `{}` is not a non-negative integer", excerpt(v)))?,
        ),
        _ => None,
    };
    let header_size: i64 = match get("HeaderSize") {
        Some(v) => v.parse().map_err(|_| format!("HeaderSize: `{}` is not an integer", excerpt(v)))?,
        None => 0,
    };
    if header_size < -1 {
        return Err(format!("HeaderSize {header_size} is negative (only -1, meaning \"data at the end\", is allowed)"));
    }
    if header_size == -1 && encoding != Encoding::Raw {
        return Err(format!("HeaderSize = -1 is only possible with uncompressed binary data, not {encoding}"));
    }

    let mut spacing = [1.0f64; 3];
    match get("ElementSpacing")
        .map(|v| ("ElementSpacing", v))
        .or_else(|| get("ElementSize").map(|v| ("ElementSize", v)))
    {
        Some((key, v)) => {
            let values = numbers(v, key)?;
            if values.len() != ndims {
                return Err(format!("{key} has {} entries but NDims is {ndims}", values.len()));
            }
            for axis in 0..kept {
                spacing[axis] = check_spacing(values[axis], axis, key)?;
            }
        }
        None => notes.push("the header gives no ElementSpacing; 1 per axis is assumed".into()),
    }
    let mut directions_from: Option<(&str, Vec<[f64; 3]>)> = None;
    let transform =
        ["TransformMatrix", "Rotation", "Orientation"].iter().filter_map(|k| get(k).map(|v| (*k, v))).next();
    if let Some((key, v)) = transform {
        let m = numbers(v, key)?;
        if m.len() != ndims * ndims {
            return Err(format!("{key} has {} entries; NDims {ndims} needs {}", m.len(), ndims * ndims));
        }
        // Row `i` of MetaIO's matrix is the direction of axis `i`.
        let directions: Vec<[f64; 3]> = (0..kept)
            .map(|axis| {
                let mut d = [0.0; 3];
                for (c, slot) in d.iter_mut().enumerate().take(ndims.min(3)) {
                    *slot = m[axis * ndims + c];
                }
                d
            })
            .collect();
        directions_from = Some((key, directions));
    }
    let origin_key = ["Offset", "Origin", "Position"].iter().filter_map(|k| get(k).map(|v| (*k, v))).next();
    let origin = match origin_key {
        None => None,
        Some((key, v)) => {
            let o = numbers(v, key)?;
            if o.len() != ndims {
                return Err(format!("{key} has {} entries but NDims is {ndims}", o.len()));
            }
            let mut padded = [0.0; 3];
            for (slot, value) in padded.iter_mut().zip(&o) {
                *slot = *value;
            }
            Some(padded)
        }
    };
    let placement = if directions_from.is_some() || origin.is_some() {
        let (key, rows) = directions_from.unwrap_or_else(|| {
            ("TransformMatrix", (0..kept).map(|a| std::array::from_fn(|c| if c == a { 1.0 } else { 0.0 })).collect())
        });
        // MetaIO's rows are unit directions: scale each by its spacing (after normalizing).
        let scaled: Vec<[f64; 3]> = rows
            .iter()
            .enumerate()
            .map(|(axis, r)| {
                let n = r.iter().map(|c| c * c).sum::<f64>().sqrt();
                let k = if n > 0.0 && n.is_finite() { spacing[axis] / n } else { 1.0 };
                r.map(|c| c * k)
            })
            .collect();
        let (_, placement, orientation) = place(&scaled, origin, Space::Lps, key)?;
        notes.extend(orientation);
        placement
    } else {
        Placement::default()
    };

    let data_value = required("ElementDataFile")?;
    let first = data_value.split_whitespace().next().unwrap_or("");
    let data_file = if first.eq_ignore_ascii_case("LOCAL") {
        MetaDataFile::Local
    } else {
        let tokens: Vec<&str> = data_value.split_whitespace().collect();
        let pieces = |subdim: Option<&&str>| -> std::result::Result<u64, String> {
            let sub = match subdim {
                Some(t) => t.parse::<usize>().map_err(|_| format!("ElementDataFile: `{t}` is not a subdimension"))?,
                None => ndims - 1,
            };
            if sub == 0 || sub > ndims {
                return Err(format!("ElementDataFile: subdimension {sub} is outside 1..{ndims}"));
            }
            Ok(dim_size[sub..].iter().product())
        };
        if first.eq_ignore_ascii_case("LIST") {
            let need = pieces(tokens.get(1))?;
            let files = list.unwrap_or_default();
            if files.len() as u64 != need {
                return Err(format!("ElementDataFile LIST names {} file(s) but DimSize needs {need}", files.len()));
            }
            MetaDataFile::Files(files)
        } else if tokens.len() >= 4 && first.contains('%') {
            let int = |t: &str| t.parse::<i64>().map_err(|_| format!("ElementDataFile: `{t}` is not an integer"));
            let need = pieces(tokens.get(4))?;
            let files = expand_pattern(first, int(tokens[1])?, int(tokens[2])?, int(tokens[3])?, need)?;
            if files.len() as u64 != need {
                return Err(format!("ElementDataFile pattern names {} file(s) but DimSize needs {need}", files.len()));
            }
            MetaDataFile::Files(files)
        } else if data_value.is_empty() {
            return Err("ElementDataFile is empty".into());
        } else {
            MetaDataFile::Files(vec![data_value.to_string()])
        }
    };
    Ok(MetaImageHeader {
        ndims,
        dim_size,
        element_type,
        endian,
        encoding,
        compressed_size,
        header_size,
        data_file,
        data_offset,
        dims,
        spacing,
        placement,
        notes,
    })
}

/// Loads a MetaImage file (`.mha` or `.mhd`) and reports what it held.
pub fn load(path: &Path) -> Result<(Volume, VolumeInfo)> {
    let err = file_error(path);
    let (file, _) = open(path, "the file").map_err(&err)?;
    let mut prefix = Vec::new();
    file.take(MAX_HEADER_BYTES as u64).read_to_end(&mut prefix).map_err(|e| err(format!("reading failed: {e}")))?;
    let header = parse_metaimage_header(&prefix).map_err(|e| err(e.0))?;
    let (files, detached): (Vec<(PathBuf, u64)>, bool) = match &header.data_file {
        MetaDataFile::Local => (vec![(path.to_path_buf(), header.data_offset as u64)], false),
        MetaDataFile::Files(names) => (names.iter().map(|n| (resolve(path, n), 0)).collect(), true),
    };
    if header.compressed_size.is_some() && files.len() > 1 {
        return Err(err("CompressedDataSize with several data files is not supported".into()));
    }
    let voxels = header.dims.iter().map(|&d| d as u64).product::<u64>();
    let per_file = voxels / files.len() as u64;
    let byte_skip =
        if header.header_size == -1 { ByteSkip::FromEnd } else { ByteSkip::Bytes(header.header_size as u64) };
    let mut bytes = Vec::new();
    let mut endian = header.endian;
    for (data_path, start) in &files {
        let role = if detached { format!("data file {}", data_path.display()) } else { "the file".to_string() };
        let mut encoding = header.encoding;
        if encoding == Encoding::Zlib {
            // MetaIO inflates with automatic zlib/gzip detection; do the same.
            let head = super::common::read_prefix(data_path, (*start as usize).saturating_add(2))
                .map_err(|e| err(format!("{role}: {e}")))?;
            if head.get(*start as usize..) == Some(&[0x1f, 0x8b][..]) {
                encoding = Encoding::Gzip;
            }
        }
        let region = Region {
            path: data_path,
            role,
            start: *start,
            line_skip: 0,
            byte_skip,
            encoding,
            compressed_len: header.compressed_size,
        };
        let (chunk, e) = read_region(&region, per_file, header.element_type, header.endian).map_err(&err)?;
        endian = e;
        if bytes.is_empty() {
            bytes = chunk;
        } else {
            bytes.extend_from_slice(&chunk);
        }
    }
    let (data, mut notes) = decode(bytes, header.element_type, endian, header.dims).map_err(&err)?;
    let volume = finish(path, header.dims, header.spacing, data, header.placement)?;
    notes.extend(header.notes.iter().cloned());
    let mut all_files: Vec<&Path> = vec![path];
    if detached {
        all_files.extend(files.iter().map(|(p, _)| p.as_path()));
    }
    let info = VolumeInfo {
        path: path.to_path_buf(),
        format: FileFormat::MetaImage { detached },
        encoding: header.encoding,
        data_files: if detached { files.iter().map(|(p, _)| p.clone()).collect() } else { Vec::new() },
        original_type: header.element_type,
        stored_type: volume.voxel_type(),
        endian: Some(header.endian)
            .filter(|_| header.element_type.size_bytes() > 1 && header.encoding != Encoding::Ascii),
        dims: header.dims,
        spacing: header.spacing,
        placement: *volume.placement(),
        value_range: volume.value_range(),
        data_bytes: voxels * header.element_type.size_bytes() as u64,
        file_bytes: files_len(&all_files),
        memory_bytes: volume.size_bytes(),
        notes,
    };
    Ok((volume, info))
}

#[cfg(test)]
mod tests {
    use super::*;

    const BASE: &str = "ObjectType = Image\nNDims = 3\nDimSize = 4 3 2\nElementType = MET_SHORT\n";

    fn parse(text: &str) -> std::result::Result<MetaImageHeader, String> {
        parse_metaimage_header(text.as_bytes()).map_err(|e| e.0)
    }

    #[test]
    fn parses_local_and_detached() {
        let text =
            format!("{BASE}ElementSpacing = 0.5 1 2\nBinaryDataByteOrderMSB = True\nElementDataFile = LOCAL\nXY");
        let h = parse(&text).unwrap();
        assert_eq!(h.dims, [4, 3, 2]);
        assert_eq!(h.spacing, [0.5, 1.0, 2.0]);
        assert_eq!(h.endian, Endian::Big);
        assert_eq!(h.data_file, MetaDataFile::Local);
        assert_eq!(&text.as_bytes()[h.data_offset..], b"XY");
        let h = parse(&format!("{BASE}CompressedData = True\nElementDataFile = v.zraw\n")).unwrap();
        assert_eq!(h.encoding, Encoding::Zlib);
        assert_eq!(h.data_file, MetaDataFile::Files(vec!["v.zraw".into()]));
        let h = parse(&format!("{BASE}ElementDataFile = LIST 2\na\nb\n")).unwrap();
        assert_eq!(h.data_file, MetaDataFile::Files(vec!["a".into(), "b".into()]));
    }

    #[test]
    fn transform_and_offset_place_the_grid() {
        let h = parse(&format!("{BASE}TransformMatrix = -1 0 0 0 1 0 0 0 1\nElementDataFile = LOCAL\n")).unwrap();
        assert_eq!(h.placement.axes.col(0), glam::DVec3::NEG_X);
        assert_eq!((h.placement.origin, h.placement.space), (None, Space::Lps));
        assert!(h.notes.iter().any(|n| n.contains("left-handed")), "{:?}", h.notes);
        // A rotation about z is an oblique placement; a shear is refused.
        let h = parse(&format!(
            "{BASE}TransformMatrix = 0.8 0.6 0 -0.6 0.8 0 0 0 1\nOffset = 1 2 3\nElementDataFile = LOCAL\n"
        ))
        .unwrap();
        assert_eq!(h.placement.axes.col(0), glam::DVec3::new(0.8, 0.6, 0.0));
        assert_eq!(h.placement.origin, Some(glam::DVec3::new(1.0, 2.0, 3.0)));
        assert!(h.notes.iter().any(|n| n.contains("oblique")), "{:?}", h.notes);
        let e = parse(&format!("{BASE}TransformMatrix = 0.8 0.6 0 -0.5 0.8 0 0 0 1\nElementDataFile = LOCAL\n"))
            .unwrap_err();
        assert!(e.contains("sheared"), "{e}");
        let e = parse(&format!("{BASE}Offset = 1 2\nElementDataFile = LOCAL\n")).unwrap_err();
        assert!(e.contains("Offset has 2 entries"), "{e}");
    }

    #[test]
    fn refuses_bad_headers() {
        let cases: &[(&str, &str)] = &[
            ("\u{1}\u{2}garbage", "not a MetaImage header"),
            (BASE, "missing required key `ElementDataFile`"),
            ("NDims = 3\nElementDataFile = LOCAL\n", "missing required key `DimSize`"),
            (&format!("{BASE}NDims = 3\nElementDataFile = LOCAL\n"), "duplicate key"),
            (&format!("{}ElementDataFile = LOCAL\n", BASE.replace("MET_SHORT", "MET_FLOAT_ARRAY")), "not supported"),
            (&format!("{}ElementDataFile = LOCAL\n", BASE.replace("MET_SHORT", "MET_HALF")), "unknown ElementType"),
            (&format!("{}ElementDataFile = LOCAL\n", BASE.replace("4 3 2", "100000 100000 100000")), "exceeds"),
            (&format!("{BASE}ElementSpacing = 1 0 1\nElementDataFile = LOCAL\n"), "spacing along axis 1 is 0"),
            (&format!("{BASE}ElementSpacing = 1 1\nElementDataFile = LOCAL\n"), "2 entries"),
            (&format!("{BASE}CompressedData = maybe\nElementDataFile = LOCAL\n"), "neither True nor False"),
            ("ObjectType = Tube\nElementDataFile = LOCAL\n", "only `Image`"),
        ];
        for (text, want) in cases {
            let e = parse(text).unwrap_err();
            assert!(e.contains(want), "{text:?}: `{e}` does not mention `{want}`");
        }
    }
}
