//! NRRD (teem's "nearly raw raster data", versions `NRRD0001`–`NRRD0005`).
//!
//! Supported: attached (`.nrrd`) and detached (`.nhdr`) headers, `data file:` with a single
//! name (relative to the header), `LIST [subdim]` or a printf-style pattern
//! (`slice%03d.raw 1 48 1 [subdim]`); encodings `raw`, `gzip`/`gz`, `ascii`/`text`/`txt` and
//! `hex`; both byte orders; every scalar type and its NRRD spellings; `spacings`, or `space
//! directions` (any orthogonal grid: flipped, permuted or oblique) with `space origin` and `space`
//! giving the volume's placement ([`crate::scene::placement`]); `byte skip` (including `-1` for raw data) and `line skip`; dimension 2
//! (one slice), 3, or 4 when the first or last axis has size 1.
//!
//! Every field of the NRRD0005 specification is recognised; fields this loader does not use
//! (`kinds`, `labels`, `units`, …) are checked for their axis count where they have one,
//! then ignored. An unknown field is an error (a misspelt `endain:` must not be ignored
//! silently); `key:=value` pairs are kept in [`NrrdHeader::key_values`].

use std::io::Read;
use std::path::{Path, PathBuf};

use super::common::{
    check_spacing, decode, dim_u32, expand_pattern, expected_bytes, file_error, files_len, finish, finish_out_of_core,
    open, place, raw_region_start, read_region, resolve, ByteSkip, Encoding, Endian, ParseError, Region, ScalarType,
    MAX_HEADER_BYTES,
};
use super::out_of_core::{OutOfCore, VoxelFile};
use super::{FileFormat, VolumeInfo};
use crate::error::Result;
use crate::scene::placement::{Placement, Space};
use crate::scene::volume::Volume;

/// Where a NRRD header says its data is.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum NrrdDataFile {
    /// After the header's blank line, in the same file.
    Attached,
    /// One file, relative to the header's directory unless absolute.
    Single(String),
    /// Several files, each holding an equal share of the voxels in order.
    List {
        /// The files, in order.
        files: Vec<String>,
        /// Axes per file (the header's value, if any; default `dimension - 1`).
        subdim: Option<usize>,
    },
}

/// A parsed and validated NRRD header.
#[derive(Debug, Clone, PartialEq)]
pub struct NrrdHeader {
    /// The format version (`NRRD000N`).
    pub version: u32,
    /// The scalar type of the values.
    pub scalar_type: ScalarType,
    /// The header's `dimension`.
    pub dimension: usize,
    /// The header's `sizes`, one per axis.
    pub sizes: Vec<u64>,
    /// The encoding.
    pub encoding: Encoding,
    /// The byte order (`None` when the header gives none; then the type has one byte or the
    /// encoding is text).
    pub endian: Option<Endian>,
    /// Where the data is.
    pub data_file: NrrdDataFile,
    /// Bytes skipped before the data (`-1`: the data is the end of the file).
    pub byte_skip: i64,
    /// Lines skipped before the data.
    pub line_skip: u64,
    /// Byte offset just past the blank line ending the header, when one was found.
    pub data_offset: Option<usize>,
    /// `key:=value` pairs, in order.
    pub key_values: Vec<(String, String)>,
    /// Voxel counts along x, y, z after dropping a size-1 axis (and `nz = 1` for 2-D data).
    pub dims: [u32; 3],
    /// World units per voxel along x, y, z.
    pub spacing: [f64; 3],
    /// Where the grid lies in the header's space (`space directions`, `space origin`); the
    /// default placement with `spacings` or no spacing at all.
    pub placement: Placement,
    /// Remarks on orientation, defaults and dropped axes.
    pub notes: Vec<String>,
}

impl NrrdHeader {
    /// Bytes of voxel data the header describes, in the file's own type, uncompressed.
    pub fn data_bytes(&self) -> u64 {
        self.dims.iter().map(|&d| d as u64).product::<u64>() * self.scalar_type.size_bytes() as u64
    }
}

fn excerpt(s: &str) -> String {
    let mut out: String = s.chars().take(60).collect();
    if s.chars().count() > 60 {
        out.push('…');
    }
    out
}

fn hex_prefix(bytes: &[u8]) -> String {
    bytes.iter().take(8).map(|b| format!("{b:02x}")).collect::<Vec<_>>().join(" ")
}

/// The canonical name of a NRRD field, or `None` when it is not one.
fn canonical_field(name: &str) -> Option<&'static str> {
    const FIELDS: [(&str, &str); 41] = [
        ("type", "type"),
        ("dimension", "dimension"),
        ("sizes", "sizes"),
        ("encoding", "encoding"),
        ("endian", "endian"),
        ("spacings", "spacings"),
        ("space directions", "space directions"),
        ("space", "space"),
        ("space dimension", "space dimension"),
        ("data file", "data file"),
        ("datafile", "data file"),
        ("byte skip", "byte skip"),
        ("byteskip", "byte skip"),
        ("line skip", "line skip"),
        ("lineskip", "line skip"),
        ("content", "content"),
        ("number", "number"),
        ("block size", "block size"),
        ("blocksize", "block size"),
        ("min", "min"),
        ("max", "max"),
        ("old min", "old min"),
        ("oldmin", "old min"),
        ("old max", "old max"),
        ("oldmax", "old max"),
        ("thicknesses", "thicknesses"),
        ("axis mins", "axis mins"),
        ("axismins", "axis mins"),
        ("axis maxs", "axis maxs"),
        ("axismaxs", "axis maxs"),
        ("centers", "centers"),
        ("centerings", "centers"),
        ("labels", "labels"),
        ("units", "units"),
        ("kinds", "kinds"),
        ("space units", "space units"),
        ("space origin", "space origin"),
        ("measurement frame", "measurement frame"),
        ("sample units", "sample units"),
        ("sampleunits", "sample units"),
        ("sample unit", "sample units"),
    ];
    FIELDS.iter().find(|(k, _)| *k == name).map(|(_, v)| *v)
}

/// Splits `(1,0,0) none (0, 2, 0)` into vectors (`None` for `none`).
fn parse_vectors(value: &str, field: &str) -> std::result::Result<Vec<Option<Vec<f64>>>, String> {
    let mut out = Vec::new();
    let mut rest = value.trim();
    while !rest.is_empty() {
        if let Some(after) = rest.strip_prefix("none") {
            out.push(None);
            rest = after.trim_start();
            continue;
        }
        let inner = rest
            .strip_prefix('(')
            .ok_or_else(|| format!("{field}: expected `(x,y,z)` or `none`, found `{}`", excerpt(rest)))?;
        let close = inner.find(')').ok_or_else(|| format!("{field}: `(` without a closing `)`"))?;
        let numbers = inner[..close]
            .split(',')
            .map(|t| t.trim().parse::<f64>().map_err(|_| format!("{field}: `{}` is not a number", excerpt(t.trim()))))
            .collect::<std::result::Result<Vec<f64>, String>>()?;
        out.push(Some(numbers));
        rest = inner[close + 1..].trim_start();
        if out.len() > 16 {
            return Err(format!("{field}: more than 16 vectors"));
        }
    }
    Ok(out)
}

/// A NRRD space: its world, the world axis to negate for a left-handed space (LAS becomes RAS,
/// `3D-left-handed` a right-handed set), and its dimension.
struct NrrdSpace {
    world: Space,
    negate: Option<usize>,
    dimension: usize,
}

fn nrrd_space(space: &str) -> std::result::Result<NrrdSpace, String> {
    let named = |world, negate| NrrdSpace { world, negate, dimension: 3 };
    Ok(match space.to_ascii_lowercase().as_str() {
        "right-anterior-superior" | "ras" => named(Space::Ras, None),
        "left-anterior-superior" | "las" => named(Space::Ras, Some(0)),
        "left-posterior-superior" | "lps" => named(Space::Lps, None),
        "scanner-xyz" | "3d-right-handed" => named(Space::Unnamed, None),
        "3d-left-handed" => named(Space::Unnamed, Some(2)),
        "right-anterior-superior-time"
        | "rast"
        | "left-anterior-superior-time"
        | "last"
        | "left-posterior-superior-time"
        | "lpst"
        | "scanner-xyz-time"
        | "3d-right-handed-time"
        | "3d-left-handed-time" => {
            return Err(format!("space `{space}` has a time axis; only 3-D spaces are supported"))
        }
        _ => return Err(format!("unknown space `{}`", excerpt(space))),
    })
}

#[derive(Default)]
struct Fields<'a> {
    seen: Vec<(&'static str, usize, &'a str)>,
}

impl<'a> Fields<'a> {
    fn get(&self, name: &str) -> Option<&'a str> {
        self.seen.iter().find(|(n, _, _)| *n == name).map(|(_, _, v)| *v)
    }
}

fn parse_int<T: std::str::FromStr>(value: &str, field: &str, what: &str) -> std::result::Result<T, String> {
    value.trim().parse::<T>().map_err(|_| format!("{field}: `{}` is not {what}", excerpt(value.trim())))
}

/// Parses and validates a NRRD header from the first bytes of a file (the whole file, or a
/// prefix long enough to hold the header). The header ends at the first blank line, or at the
/// end of `bytes` (a detached header need not end with one).
///
/// Validation covers everything that can be checked without the data: required and duplicate
/// fields, types, encodings, axis counts, dimensions (no absurd sizes), spacing and
/// orientation.
pub fn parse_nrrd_header(bytes: &[u8]) -> std::result::Result<NrrdHeader, ParseError> {
    if !bytes.starts_with(b"NRRD") {
        return Err(ParseError(format!(
            "not a NRRD file: wrong magic (expected `NRRD000N`, the file starts with bytes {})",
            hex_prefix(bytes)
        )));
    }
    // The header ends at the first empty line.
    let mut end = bytes.len();
    let mut data_offset = None;
    let mut i = 0;
    while let Some(nl) = bytes[i..].iter().position(|&b| b == b'\n') {
        let at = i + nl;
        let next = &bytes[at + 1..];
        if next.starts_with(b"\n") {
            end = at;
            data_offset = Some(at + 2);
            break;
        }
        if next.starts_with(b"\r\n") {
            end = at;
            data_offset = Some(at + 3);
            break;
        }
        i = at + 1;
    }
    let header = &bytes[..end];
    let text = std::str::from_utf8(header).map_err(|e| {
        ParseError(format!("the header is not valid UTF-8 text (invalid byte at offset {})", e.valid_up_to()))
    })?;
    let mut lines = text.split('\n').map(|l| l.strip_suffix('\r').unwrap_or(l));
    let first = lines.next().unwrap_or("").trim();
    let version = first
        .strip_prefix("NRRD")
        .filter(|v| v.len() == 4 && v.bytes().all(|b| b.is_ascii_digit()))
        .and_then(|v| v.parse::<u32>().ok())
        .ok_or_else(|| ParseError(format!("not a NRRD file: the first line `{}` is not `NRRD000N`", excerpt(first))))?;
    if !(1..=5).contains(&version) {
        return Err(ParseError(format!("unsupported NRRD version {version} (`{first}`); versions 1 to 5 are known")));
    }

    let mut fields = Fields::default();
    let mut key_values = Vec::new();
    let mut list_files: Option<Vec<String>> = None;
    for (index, line) in lines.enumerate() {
        let number = index + 2;
        if let Some(files) = list_files.as_mut() {
            let name = line.trim();
            if !name.is_empty() && !name.starts_with('#') {
                files.push(name.to_string());
            }
            continue;
        }
        if line.starts_with('#') {
            continue;
        }
        if line.trim().is_empty() {
            continue;
        }
        let colon = line.find(':').ok_or_else(|| {
            ParseError(format!("line {number} (`{}`) is not `field: value` or a `# comment`", excerpt(line)))
        })?;
        let (name, rest) = (&line[..colon], &line[colon + 1..]);
        if let Some(value) = rest.strip_prefix('=') {
            key_values.push((name.to_string(), value.to_string()));
            continue;
        }
        let lowered = name.trim().to_ascii_lowercase();
        let normalized = lowered.split_whitespace().collect::<Vec<_>>().join(" ");
        let canonical = canonical_field(&normalized)
            .ok_or_else(|| ParseError(format!("unknown NRRD field `{}` on line {number}", excerpt(name.trim()))))?;
        if let Some((_, earlier, _)) = fields.seen.iter().find(|(n, _, _)| *n == canonical) {
            return Err(ParseError(format!(
                "duplicate field: `{canonical}` appears twice (lines {earlier} and {number})"
            )));
        }
        let value = rest.trim();
        fields.seen.push((canonical, number, value));
        if canonical == "data file" && value.split_whitespace().next() == Some("LIST") {
            list_files = Some(Vec::new());
        }
    }
    validate(version, &fields, key_values, list_files, data_offset).map_err(ParseError)
}

fn validate(
    version: u32,
    fields: &Fields<'_>,
    key_values: Vec<(String, String)>,
    list_files: Option<Vec<String>>,
    data_offset: Option<usize>,
) -> std::result::Result<NrrdHeader, String> {
    let required = |name: &str| fields.get(name).ok_or_else(|| format!("missing required field `{name}`"));

    let type_value = required("type")?;
    let scalar_type = if type_value.eq_ignore_ascii_case("block") {
        return Err("type `block` is not supported (only scalar types are)".into());
    } else {
        type_value.parse::<ScalarType>().map_err(|_| format!("unknown type `{}`", excerpt(type_value)))?
    };
    let dimension: usize = parse_int(required("dimension")?, "dimension", "a positive integer")?;
    if !(1..=16).contains(&dimension) {
        return Err(format!("dimension {dimension} is outside 1..16"));
    }
    let per_axis = |name: &str, count: usize| -> std::result::Result<(), String> {
        if count != dimension {
            Err(format!("`{name}` has {count} entries but the dimension is {dimension}"))
        } else {
            Ok(())
        }
    };
    let sizes = required("sizes")?
        .split_whitespace()
        .map(|t| parse_int::<u64>(t, "sizes", "a non-negative integer"))
        .collect::<std::result::Result<Vec<u64>, String>>()?;
    per_axis("sizes", sizes.len())?;
    if let Some(axis) = sizes.iter().position(|&s| s == 0) {
        return Err(format!("sizes: axis {axis} has size 0"));
    }
    for name in ["kinds", "labels", "units", "centers", "thicknesses", "axis mins", "axis maxs"] {
        if let Some(v) = fields.get(name) {
            let count = if name == "labels" || name == "units" {
                v.matches('"').count() / 2
            } else {
                v.split_whitespace().count()
            };
            per_axis(name, count)?;
        }
    }

    let encoding_value = required("encoding")?;
    let encoding = match encoding_value.to_ascii_lowercase().as_str() {
        "raw" => Encoding::Raw,
        "gzip" | "gz" => Encoding::Gzip,
        "ascii" | "text" | "txt" => Encoding::Ascii,
        "hex" => Encoding::Hex,
        "bzip2" | "bz2" | "zrl" => {
            return Err(format!("encoding `{encoding_value}` is not supported (supported: raw, gzip, ascii, hex)"))
        }
        _ => return Err(format!("unknown encoding `{}`", excerpt(encoding_value))),
    };
    let endian = match fields.get("endian") {
        None => None,
        Some(v) => Some(match v.to_ascii_lowercase().as_str() {
            "little" => Endian::Little,
            "big" => Endian::Big,
            _ => return Err(format!("endian: `{}` is neither `little` nor `big`", excerpt(v))),
        }),
    };
    if endian.is_none() && scalar_type.size_bytes() > 1 && encoding != Encoding::Ascii {
        return Err(format!(
            "missing required field `endian` ({} data of {} bytes per value needs a byte order)",
            scalar_type,
            scalar_type.size_bytes()
        ));
    }
    let byte_skip: i64 = match fields.get("byte skip") {
        Some(v) => parse_int(v, "byte skip", "an integer")?,
        None => 0,
    };
    if byte_skip < -1 {
        return Err(format!("byte skip {byte_skip} is negative (only -1, meaning \"data at the end\", is allowed)"));
    }
    if byte_skip == -1 && encoding != Encoding::Raw {
        return Err(format!("byte skip -1 is only allowed with raw encoding, not {encoding}"));
    }
    let line_skip: u64 = match fields.get("line skip") {
        Some(v) => parse_int(v, "line skip", "a non-negative integer")?,
        None => 0,
    };

    // Which axes are kept.
    let kept: Vec<usize> = match dimension {
        1 => return Err(format!("dimension 1 (a line of {} values) is not a volume", sizes[0])),
        2 | 3 => (0..dimension).collect(),
        4 if sizes[0] == 1 => vec![1, 2, 3],
        4 if sizes[3] == 1 => vec![0, 1, 2],
        _ => {
            return Err(format!(
                "dimension {dimension} (sizes {}) is not supported: only 2-D, 3-D, and 4-D with a first or last axis \
                 of size 1",
                sizes.iter().map(|s| s.to_string()).collect::<Vec<_>>().join(" ")
            ))
        }
    };
    let mut notes = Vec::new();
    if dimension == 4 {
        let dropped = if kept[0] == 1 { 0 } else { 3 };
        notes.push(format!("axis {dropped} of size 1 was dropped (4-D header, one value per voxel)"));
    }
    if dimension == 2 {
        notes.push("2-D data: loaded as a single slice (nz = 1)".into());
    }
    let mut dims = [1u32; 3];
    for (k, &axis) in kept.iter().enumerate() {
        dims[k] = dim_u32(sizes[axis], axis)?;
    }
    expected_bytes(dims, scalar_type)?;

    // Spacing and orientation.
    let space = match fields.get("space") {
        Some(s) => {
            if fields.get("space dimension").is_some() {
                return Err("both `space` and `space dimension` are given; NRRD allows only one".into());
            }
            Some(nrrd_space(s)?)
        }
        None => match fields.get("space dimension") {
            Some(v) => {
                let n: usize = parse_int(v, "space dimension", "a positive integer")?;
                if !(1..=3).contains(&n) {
                    return Err(format!("space dimension {n} is not supported (1 to 3)"));
                }
                Some(NrrdSpace { world: Space::Unnamed, negate: None, dimension: n })
            }
            None => None,
        },
    };
    let origin = match fields.get("space origin") {
        None => None,
        Some(v) => {
            let space = space.as_ref().ok_or("`space origin` needs a `space` or `space dimension` field")?;
            let vectors = parse_vectors(v, "space origin")?;
            match vectors.as_slice() {
                [Some(o)] if o.len() == space.dimension => {
                    let mut padded = [0.0; 3];
                    padded[..o.len()].copy_from_slice(o);
                    Some(padded)
                }
                _ => {
                    return Err(format!(
                        "space origin: expected one vector of {} components, got `{}`",
                        space.dimension,
                        excerpt(v)
                    ))
                }
            }
        }
    };
    let mut spacing = [1.0f64; 3];
    let mut placement = Placement::default();
    match (fields.get("spacings"), fields.get("space directions")) {
        (Some(_), Some(_)) => {
            return Err("both `spacings` and `space directions` are given; NRRD allows only one".into());
        }
        (Some(v), None) => {
            let values = v
                .split_whitespace()
                .map(|t| t.parse::<f64>().map_err(|_| format!("spacings: `{}` is not a number", excerpt(t))))
                .collect::<std::result::Result<Vec<f64>, String>>()?;
            per_axis("spacings", values.len())?;
            for (k, &axis) in kept.iter().enumerate() {
                spacing[k] = check_spacing(values[axis], axis, "spacings")?;
            }
        }
        (None, Some(v)) => {
            let space = space.as_ref().ok_or("`space directions` needs a `space` or `space dimension` field")?;
            let space_dim = space.dimension;
            let vectors = parse_vectors(v, "space directions")?;
            per_axis("space directions", vectors.len())?;
            let mut directions = Vec::new();
            for &axis in &kept {
                let d = vectors[axis].as_ref().ok_or_else(|| {
                    format!("space directions: axis {axis} is `none` but it is one of the volume's spatial axes")
                })?;
                if d.len() != space_dim {
                    return Err(format!(
                        "space directions: axis {axis} has {} components but the space dimension is {space_dim}",
                        d.len()
                    ));
                }
                let mut padded = [0.0; 3];
                padded[..d.len()].copy_from_slice(d);
                directions.push(padded);
            }
            let mut origin = origin;
            if let Some(axis) = space.negate {
                // A left-handed space: its mirror image along one axis is right-handed.
                for d in &mut directions {
                    d[axis] = -d[axis];
                }
                if let Some(o) = &mut origin {
                    o[axis] = -o[axis];
                }
                notes.push(format!(
                    "the space is left-handed: its axis {axis} is negated (LAS becomes RAS), so that the grid keeps its place \
                     (LAS becomes RAS)"
                ));
            }
            let (lengths, placed, orientation) = place(&directions, origin, space.world, "space directions")?;
            spacing = lengths;
            placement = placed;
            notes.extend(orientation);
        }
        (None, None) => notes.push("the header gives no spacing; 1 per axis is assumed".into()),
    }
    if placement.origin.is_none() && origin.is_some() {
        notes.push("`space origin` without `space directions` is ignored: the box is centred on the origin".into());
    }

    let data_file = match fields.get("data file") {
        None => NrrdDataFile::Attached,
        Some(v) => {
            let tokens: Vec<&str> = v.split_whitespace().collect();
            let total_files = |subdim: Option<usize>| -> std::result::Result<u64, String> {
                let sub = subdim.unwrap_or(dimension - 1);
                if sub == 0 || sub > dimension {
                    return Err(format!("data file: subdimension {sub} is outside 1..{dimension}"));
                }
                Ok(sizes[sub..].iter().product())
            };
            let parse_subdim = |t: Option<&&str>| -> std::result::Result<Option<usize>, String> {
                t.map(|t| parse_int::<usize>(t, "data file", "a subdimension")).transpose()
            };
            if tokens.first() == Some(&"LIST") {
                if tokens.len() > 2 {
                    return Err("data file: `LIST` takes at most one subdimension".into());
                }
                let subdim = parse_subdim(tokens.get(1))?;
                let files = list_files.unwrap_or_default();
                let need = total_files(subdim)?;
                if files.len() as u64 != need {
                    return Err(format!(
                        "data file LIST names {} file(s) but the sizes need {need} (one per {}-D piece)",
                        files.len(),
                        subdim.unwrap_or(dimension - 1)
                    ));
                }
                NrrdDataFile::List { files, subdim }
            } else if tokens.len() >= 4 && tokens[0].contains('%') {
                let number = |t: &str| parse_int::<i64>(t, "data file", "an integer");
                let subdim = parse_subdim(tokens.get(4))?;
                if tokens.len() > 5 {
                    return Err("data file: a pattern takes `format min max step [subdim]`".into());
                }
                let need = total_files(subdim)?;
                let files =
                    expand_pattern(tokens[0], number(tokens[1])?, number(tokens[2])?, number(tokens[3])?, need)?;
                if files.len() as u64 != need {
                    return Err(format!("data file pattern names {} file(s) but the sizes need {need}", files.len()));
                }
                NrrdDataFile::List { files, subdim }
            } else if v.is_empty() {
                return Err("data file: empty file name".into());
            } else {
                NrrdDataFile::Single(v.to_string())
            }
        }
    };

    Ok(NrrdHeader {
        version,
        scalar_type,
        dimension,
        sizes,
        encoding,
        endian,
        data_file,
        byte_skip,
        line_skip,
        data_offset,
        key_values,
        dims,
        spacing,
        placement,
        notes,
    })
}

/// Loads a NRRD file (`.nrrd` or `.nhdr`) and reports what it held; out of core where the host
/// could not hold it ([`OutOfCore::Auto`]).
pub fn load(path: &Path) -> Result<(Volume, VolumeInfo)> {
    load_with_options(path, OutOfCore::Auto)
}

/// [`load`] with raw-encoded voxels left in their file(s) as `out_of_core` says; other
/// encodings cannot be read box by box and are refused with [`OutOfCore::Always`].
pub fn load_with_options(path: &Path, out_of_core: OutOfCore) -> Result<(Volume, VolumeInfo)> {
    let err = file_error(path);
    let (file, file_len) = open(path, "the file").map_err(&err)?;
    let mut prefix = Vec::new();
    file.take(MAX_HEADER_BYTES as u64).read_to_end(&mut prefix).map_err(|e| err(format!("reading failed: {e}")))?;
    let blank_line = prefix.windows(2).any(|w| w == b"\n\n") || prefix.windows(3).any(|w| w == b"\n\r\n");
    if !blank_line && file_len > prefix.len() as u64 && prefix.starts_with(b"NRRD") {
        return Err(err(format!("the header does not end (no blank line) within its first {MAX_HEADER_BYTES} bytes")));
    }
    let header = parse_nrrd_header(&prefix).map_err(|e| err(e.0))?;
    let (files, detached): (Vec<(PathBuf, u64)>, bool) = match &header.data_file {
        NrrdDataFile::Attached => {
            let offset = header.data_offset.ok_or_else(|| {
                err("the header has no `data file` field and no data follows it (attached data begins after a \
                     blank line)"
                    .into())
            })?;
            (vec![(path.to_path_buf(), offset as u64)], false)
        }
        NrrdDataFile::Single(name) => (vec![(resolve(path, name), 0)], true),
        NrrdDataFile::List { files, .. } => (files.iter().map(|f| (resolve(path, f), 0)).collect(), true),
    };
    let voxels = header.dims.iter().map(|&d| d as u64).product::<u64>();
    let per_file = voxels / files.len() as u64;
    let endian = header.endian.unwrap_or(Endian::Little);
    let byte_skip = if header.byte_skip == -1 { ByteSkip::FromEnd } else { ByteSkip::Bytes(header.byte_skip as u64) };
    fn region_of<'a>(
        data_path: &'a Path,
        start: u64,
        detached: bool,
        header: &NrrdHeader,
        byte_skip: ByteSkip,
    ) -> Region<'a> {
        Region {
            path: data_path,
            role: if detached { format!("data file {}", data_path.display()) } else { "the file".to_string() },
            start,
            line_skip: header.line_skip,
            byte_skip,
            encoding: header.encoding,
            compressed_len: None,
        }
    }
    let memory_bytes = voxels * header.scalar_type.stored_type().size_bytes() as u64;
    let from_file = out_of_core.reads_from_file(memory_bytes);
    if from_file && header.encoding != Encoding::Raw && out_of_core == OutOfCore::Always {
        return Err(err(format!(
            "{} data cannot be read brick by brick (out of core needs raw encoding); use --out-of-core auto or never",
            header.encoding
        )));
    }
    let (volume, mut notes) = if from_file && header.encoding == Encoding::Raw {
        let mut starts = Vec::with_capacity(files.len());
        for (data_path, start) in &files {
            let first = raw_region_start(
                &region_of(data_path, *start, detached, &header, byte_skip),
                per_file,
                header.scalar_type,
            )
            .map_err(&err)?;
            starts.push((data_path.clone(), first));
        }
        let file = VoxelFile::open(&starts, header.dims, header.scalar_type, endian).map_err(&err)?;
        finish_out_of_core(path, header.dims, header.spacing, file, header.placement)?
    } else {
        let mut bytes = Vec::new();
        let mut endian_out = endian;
        for (data_path, start) in &files {
            let (chunk, e) = read_region(
                &region_of(data_path, *start, detached, &header, byte_skip),
                per_file,
                header.scalar_type,
                endian,
            )
            .map_err(&err)?;
            endian_out = e;
            if bytes.is_empty() {
                bytes = chunk;
            } else {
                bytes.extend_from_slice(&chunk);
            }
        }
        let (data, notes) = decode(bytes, header.scalar_type, endian_out, header.dims).map_err(&err)?;
        (finish(path, header.dims, header.spacing, data, header.placement)?, notes)
    };
    notes.extend(header.notes.iter().cloned());
    let mut all_files: Vec<&Path> = vec![path];
    if detached {
        all_files.extend(files.iter().map(|(p, _)| p.as_path()));
    }
    let info = VolumeInfo {
        path: path.to_path_buf(),
        format: FileFormat::Nrrd { detached },
        encoding: header.encoding,
        data_files: if detached { files.iter().map(|(p, _)| p.clone()).collect() } else { Vec::new() },
        original_type: header.scalar_type,
        stored_type: volume.voxel_type(),
        endian: header.endian.filter(|_| header.scalar_type.size_bytes() > 1 && header.encoding != Encoding::Ascii),
        dims: header.dims,
        spacing: header.spacing,
        placement: *volume.placement(),
        value_range: volume.value_range(),
        data_bytes: header.data_bytes(),
        file_bytes: files_len(&all_files),
        memory_bytes: if volume.is_out_of_core() { 0 } else { volume.size_bytes() },
        notes,
    };
    Ok((volume, info))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(text: &str) -> std::result::Result<NrrdHeader, String> {
        parse_nrrd_header(text.as_bytes()).map_err(|e| e.0)
    }

    const BASE: &str = "NRRD0004\ntype: short\ndimension: 3\nsizes: 4 3 2\nendian: big\nencoding: raw\n";

    #[test]
    fn parses_a_minimal_header() {
        let h = parse(&format!("{BASE}spacings: 0.5 1 2\n\nDATA")).unwrap();
        assert_eq!(h.scalar_type, ScalarType::Int16);
        assert_eq!(h.dims, [4, 3, 2]);
        assert_eq!(h.spacing, [0.5, 1.0, 2.0]);
        assert_eq!(h.endian, Some(Endian::Big));
        assert_eq!(h.data_offset, Some(BASE.len() + "spacings: 0.5 1 2\n\n".len()));
        assert_eq!(h.data_file, NrrdDataFile::Attached);
    }

    #[test]
    fn directions_give_spacing_and_flips() {
        let h =
            parse(&format!("{BASE}space: left-posterior-superior\nspace directions: (0.5,0,0) (0,-0.5,0) (0,0,3)\n"))
                .unwrap();
        assert_eq!(h.spacing, [0.5, 0.5, 3.0]);
        assert_eq!(h.placement.axes, glam::DMat3::from_diagonal(glam::DVec3::new(1.0, -1.0, 1.0)));
        assert_eq!((h.placement.origin, h.placement.space), (None, Space::Lps));
        assert!(h.notes.iter().any(|n| n.contains("left-handed")), "{:?}", h.notes);
        let e = parse(&format!("{BASE}space: RAS\nspace directions: (0.5,0.1,0) (0,0.5,0) (0,0,3)\n")).unwrap_err();
        assert!(e.contains("sheared grids are not supported"), "{e}");
        let h = parse(&format!(
            "{BASE}space: RAS\nspace directions: (0.3,0.4,0) (-0.4,0.3,0) (0,0,3)\nspace origin: (1,2,3)\n"
        ))
        .unwrap();
        assert_eq!(h.spacing, [0.5, 0.5, 3.0]);
        assert_eq!(h.placement.origin, Some(glam::DVec3::new(1.0, 2.0, 3.0)));
        assert!(h.notes.iter().any(|n| n.contains("oblique")), "{:?}", h.notes);
        let e = parse(&format!("{BASE}space: RAS\nspace origin: (1,2)\n")).unwrap_err();
        assert!(e.contains("space origin: expected one vector of 3"), "{e}");
    }

    #[test]
    fn four_d_and_two_d() {
        let h = parse(
            "NRRD0005\ntype: float\ndimension: 4\nsizes: 1 5 6 7\nendian: little\nencoding: raw\n\
             space dimension: 3\nspace directions: none (1,0,0) (0,1,0) (0,0,2)\n",
        )
        .unwrap();
        assert_eq!(h.dims, [5, 6, 7]);
        assert_eq!(h.spacing, [1.0, 1.0, 2.0]);
        let h = parse("NRRD0004\ntype: uchar\ndimension: 2\nsizes: 5 6\nencoding: raw\nspacings: 2 3\n").unwrap();
        assert_eq!(h.dims, [5, 6, 1]);
        assert_eq!(h.spacing, [2.0, 3.0, 1.0]);
        assert!(parse("NRRD0004\ntype: uchar\ndimension: 4\nsizes: 2 5 6 3\nencoding: raw\n")
            .unwrap_err()
            .contains("dimension 4"));
    }

    #[test]
    fn data_file_forms() {
        let h = parse(&format!("{BASE}data file: LIST\na.raw\nb.raw\n")).unwrap();
        assert_eq!(h.data_file, NrrdDataFile::List { files: vec!["a.raw".into(), "b.raw".into()], subdim: None });
        let h = parse(&format!("{BASE}data file: s%02d.raw 0 5 1 1\n")).unwrap();
        match h.data_file {
            NrrdDataFile::List { files, subdim } => {
                assert_eq!(files.len(), 6);
                assert_eq!(files[5], "s05.raw");
                assert_eq!(subdim, Some(1));
            }
            other => panic!("{other:?}"),
        }
        assert!(parse(&format!("{BASE}data file: LIST\na.raw\n")).unwrap_err().contains("need 2"));
        let h = parse(&format!("{BASE}datafile: my volume.raw\n")).unwrap();
        assert_eq!(h.data_file, NrrdDataFile::Single("my volume.raw".into()));
    }

    #[test]
    fn refuses_bad_headers() {
        let cases: &[(&str, &str)] = &[
            ("PNG", "wrong magic"),
            ("NRRD0009\n", "unsupported NRRD version 9"),
            ("NRRD0004\ntype: short\n", "missing required field `dimension`"),
            (&format!("{BASE}sizes: 1 1 1\n"), "duplicate field"),
            (&BASE.replace("raw", "zip"), "unknown encoding `zip`"),
            (&BASE.replace("raw", "bzip2"), "not supported"),
            (&BASE.replace("short", "quaternion"), "unknown type `quaternion`"),
            (&BASE.replace("endian: big\n", ""), "missing required field `endian`"),
            (&BASE.replace("4 3 2", "100000 100000 100000"), "exceeds the largest accepted"),
            (&BASE.replace("4 3 2", "4 3"), "`sizes` has 2 entries"),
            (&BASE.replace("4 3 2", "4 -3 2"), "not a non-negative integer"),
            (&format!("{BASE}spacings: 1 0 1\n"), "spacing along axis 1 is 0"),
            (&format!("{BASE}spacings: 1 -1 1\n"), "spacing along axis 1 is -1"),
            (&format!("{BASE}spacings: 1 nan 1\n"), "spacing along axis 1 is NaN"),
            (&format!("{BASE}endain: little\n"), "unknown NRRD field `endain`"),
            (
                &format!("{BASE}spacings: 1 1 1\nspace dimension: 3\nspace directions: (1,0,0) (0,1,0) (0,0,1)\n"),
                "only one",
            ),
            (&format!("{BASE}this line has no colon\n"), "is not `field: value`"),
            (&format!("{BASE}byte skip: -2\n"), "byte skip -2"),
        ];
        for (text, want) in cases {
            let e = parse(text).unwrap_err();
            assert!(e.contains(want), "{text:?}: `{e}` does not mention `{want}`");
        }
        let e = parse_nrrd_header(b"NRRD0004\ntype: \xff\xfe\n").unwrap_err().0;
        assert!(e.contains("not valid UTF-8"), "{e}");
    }
}
