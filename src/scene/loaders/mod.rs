//! Reading volumes from files: NRRD, MetaImage, NIfTI-1, VTK XML image data, DICOM series and
//! headerless raw data.
//!
//! Every loader returns a [`Volume`] together with a [`VolumeInfo`] report (what the file held,
//! what it became in memory, and what was lost or ignored on the way). [`load`] and
//! [`describe`] pick the format from the file name, or from the first bytes when the name says
//! nothing.
//!
//! # Type policy
//!
//! | in the file | in memory | |
//! |---|---|---|
//! | uint8, uint16, int16 | `u8`, `u16`, `i16` | exact |
//! | int8 | `i16` | exact |
//! | float32 | `f32` | exact; NaN and ±Inf are refused |
//! | uint32, int32, uint64, int64 | `f32` | integers beyond ±2^24 are rounded, and the report says how many were |
//! | float64 | `f32` | rounded to 24 significant bits; values beyond the f32 range are refused |
//!
//! NIfTI's `scl_slope`/`scl_inter` are applied; any scaling other than the identity gives `f32`.
//!
//! # Safety against hostile headers
//!
//! Header numbers are validated before anything is allocated from them: dimensions go through
//! [`check_dims`](crate::scene::volume::check_dims), byte counts are computed with checked
//! arithmetic and compared with the file's length, and compressed streams are only decompressed
//! up to the size the header promises (plus one byte, to detect a mismatch), after a
//! plausibility check of that size against the compressed length (deflate expands at most about
//! 1032:1).
//!
//! Placement: NRRD `space directions`/`space origin`, MetaImage `TransformMatrix`/`Offset`,
//! NIfTI's sform or qform, VTK's `Direction`/`Origin` and DICOM's ImageOrientationPatient /
//! ImagePositionPatient give each volume its [`Placement`] (index-axis directions, the first
//! voxel's position, the world: LPS, RAS or unnamed); the spacing along each axis is the length
//! of its direction vector. Flipped, permuted and oblique grids are accepted (scenes render in
//! the file's world: [`crate::scene::SceneFrame`]); sheared grids (axes not orthogonal) are
//! refused with the angle, never resampled silently. The voxels stay in the file's index order.
//!
//! Header parsers that take bytes ([`parse_nrrd_header`], [`parse_metaimage_header`],
//! [`parse_nifti_header`]) are public so fuzzers and tools can drive them without files.

mod common;
pub mod dicom;
pub mod jpeg2000;
pub mod jpeg_ls;
pub mod metaimage;
pub mod nifti;
pub mod nrrd;
pub mod out_of_core;
pub mod raw;
pub mod transfer_function;
pub mod vti;

use std::fmt;
use std::path::{Path, PathBuf};

use crate::error::{Error, Result};
use crate::scene::placement::Placement;
use crate::scene::volume::{Volume, VoxelType};

pub(crate) use common::read_text;
pub use common::{Encoding, Endian, ParseError, ScalarType, MAX_HEADER_BYTES};
pub use dicom::{parse_dicom_header, DicomHeader};
pub use metaimage::{parse_metaimage_header, MetaImageHeader};
pub use nifti::{parse_nifti_header, NiftiHeader};
pub use nrrd::{parse_nrrd_header, NrrdHeader};
pub use out_of_core::{OutOfCore, VoxelFile};
pub use raw::{load_raw, load_raw_with_info, load_raw_with_options, RawLayout};
pub use transfer_function::{
    load_transfer_function, parse_paraview_preset, parse_transfer_function, parse_transfer_function_file,
    read_transfer_function_file, ParaViewPreset, TransferFunctionFile,
};
pub use vti::{parse_vti_header, VtiFormat, VtiHeader};

/// The container format a volume came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FileFormat {
    /// NRRD (`.nrrd` with attached data, `.nhdr` with detached data).
    Nrrd {
        /// True when the voxels live in separate data file(s).
        detached: bool,
    },
    /// MetaImage (`.mha` with attached data, `.mhd` with detached data).
    MetaImage {
        /// True when the voxels live in separate data file(s).
        detached: bool,
    },
    /// NIfTI-1 (`.nii`, `.nii.gz`, or a `.hdr`/`.img` pair).
    Nifti {
        /// True for the `.hdr`/`.img` pair (magic `ni1`).
        pair: bool,
        /// True when the whole file is gzip-compressed (`.nii.gz`).
        gzipped: bool,
    },
    /// Headerless voxels, described by the caller.
    Raw,
    /// VTK XML image data (`.vti`).
    VtkImageData {
        /// How the array's values are stored.
        format: VtiFormat,
    },
    /// DICOM: a series of slice files in a folder, or one slice file.
    Dicom {
        /// How many slices (files) the volume was built from.
        slices: u32,
    },
}

impl fmt::Display for FileFormat {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            FileFormat::Nrrd { detached: true } => write!(f, "NRRD, detached header"),
            FileFormat::Nrrd { detached: false } => write!(f, "NRRD, attached data"),
            FileFormat::MetaImage { detached: true } => write!(f, "MetaImage, detached header (.mhd)"),
            FileFormat::MetaImage { detached: false } => write!(f, "MetaImage, attached data (.mha)"),
            FileFormat::Nifti { pair, gzipped } => {
                write!(f, "NIfTI-1, {}", if pair { "header/image pair (.hdr/.img)" } else { "single file" })?;
                if gzipped {
                    write!(f, ", gzip-compressed")?;
                }
                Ok(())
            }
            FileFormat::Raw => write!(f, "raw (headerless)"),
            FileFormat::VtkImageData { format } => write!(f, "VTK XML image data (.vti), {format}"),
            FileFormat::Dicom { slices: 1 } => write!(f, "DICOM, one slice"),
            FileFormat::Dicom { slices } => write!(f, "DICOM series, {slices} slices"),
        }
    }
}

/// What a volume file held and what it became: the report behind `vkdvr info FILE`.
#[derive(Debug, Clone, PartialEq)]
pub struct VolumeInfo {
    /// The file that was opened (the header, for detached formats).
    pub path: PathBuf,
    /// The container format.
    pub format: FileFormat,
    /// How the voxel bytes were encoded.
    pub encoding: Encoding,
    /// Separate data files the voxels came from (empty when attached).
    pub data_files: Vec<PathBuf>,
    /// The scalar type written in the file.
    pub original_type: ScalarType,
    /// The voxel type in memory (see the type policy in the module documentation).
    pub stored_type: VoxelType,
    /// Byte order of the file's voxels (`None` for one-byte types and text encodings).
    pub endian: Option<Endian>,
    /// Voxel counts along x, y, z.
    pub dims: [u32; 3],
    /// World units per voxel along x, y, z.
    pub spacing: [f64; 3],
    /// Where the grid lies in the file's world (the default placement when the file gives none).
    pub placement: Placement,
    /// Smallest and largest voxel value in memory, in data units.
    pub value_range: (f64, f64),
    /// Bytes of voxel data in the file's own type, uncompressed.
    pub data_bytes: u64,
    /// Bytes on disk: the header file and every data file.
    pub file_bytes: u64,
    /// Bytes of voxel data in memory.
    pub memory_bytes: u64,
    /// Conversions, precision, orientation and other remarks, one sentence each.
    pub notes: Vec<String>,
}

impl VolumeInfo {
    /// Whether the conversion to the in-memory type can change values: a type that f32 cannot
    /// hold exactly, or a scaling (NIfTI `scl_slope`/`scl_inter`). The notes say whether it
    /// actually did.
    pub fn lossy(&self) -> bool {
        !(self.original_type.is_exact_in_memory() && self.stored_type == self.original_type.stored_type())
    }
}

fn group_digits(n: u64) -> String {
    let s = n.to_string();
    let mut out = String::with_capacity(s.len() + s.len() / 3);
    for (i, c) in s.chars().enumerate() {
        if i > 0 && (s.len() - i).is_multiple_of(3) {
            out.push(' ');
        }
        out.push(c);
    }
    out
}

impl fmt::Display for VolumeInfo {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let [nx, ny, nz] = self.dims;
        let [sx, sy, sz] = self.spacing;
        let voxels = nx as u64 * ny as u64 * nz as u64;
        writeln!(f, "file:      {}", self.path.display())?;
        writeln!(f, "format:    {}", self.format)?;
        // A DICOM series has a file per slice: the first few stand for the rest.
        let shown = if self.data_files.len() > 8 { 3 } else { self.data_files.len() };
        for data in &self.data_files[..shown] {
            writeln!(f, "data file: {}", data.display())?;
        }
        if shown < self.data_files.len() {
            writeln!(f, "data file: ... and {} more", self.data_files.len() - shown)?;
        }
        write!(f, "encoding:  {}", self.encoding)?;
        match self.endian {
            Some(e) => writeln!(f, ", {e}")?,
            None => writeln!(f)?,
        }
        writeln!(f, "dims:      {nx} x {ny} x {nz} ({} voxels)", group_digits(voxels))?;
        writeln!(
            f,
            "spacing:   {sx} x {sy} x {sz} (extent {} x {} x {})",
            nx as f64 * sx,
            ny as f64 * sy,
            nz as f64 * sz
        )?;
        write_placement(f, &self.placement, self.dims, self.spacing)?;
        writeln!(
            f,
            "type:      {} in the file, {} in memory ({})",
            self.original_type,
            self.stored_type.name(),
            if self.lossy() { "converted: see the notes" } else { "exact" }
        )?;
        writeln!(f, "values:    {} .. {}", self.value_range.0, self.value_range.1)?;
        writeln!(
            f,
            "bytes:     {} of voxels in the file ({} on disk), {} in memory",
            group_digits(self.data_bytes),
            group_digits(self.file_bytes),
            group_digits(self.memory_bytes)
        )?;
        if !self.notes.is_empty() {
            writeln!(f, "notes:")?;
            for note in &self.notes {
                writeln!(f, "  - {note}")?;
            }
        }
        Ok(())
    }
}

fn write_placement(f: &mut fmt::Formatter<'_>, p: &Placement, dims: [u32; 3], spacing: [f64; 3]) -> fmt::Result {
    let v = |v: glam::DVec3| format!("({}, {}, {})", round(v.x), round(v.y), round(v.z));
    if p.is_identity() {
        return writeln!(
            f,
            "placement: none in the file: the cell box is centred on the origin, index axes along x, y, z"
        );
    }
    writeln!(f, "space:     {}", p.space)?;
    let (lo, hi) = p.world_box(dims, spacing);
    writeln!(
        f,
        "world box: {} .. {} (the cells' box{})",
        v(lo),
        v(hi),
        if p.is_axis_aligned() { "" } else { "'s bounds" }
    )?;
    let origin = p.first_voxel(dims, spacing);
    writeln!(
        f,
        "origin:    {} (voxel (0, 0, 0)'s centre{})",
        v(origin),
        if p.origin.is_none() { ", centred: the file gives no origin" } else { "" }
    )?;
    write!(f, "axes:      i {}, j {}, k {}", v(p.axes.col(0)), v(p.axes.col(1)), v(p.axes.col(2)))?;
    if let Some(code) = p.orientation_code() {
        write!(f, "; orientation {code} (the directions i, j, k point to)")?;
    }
    if !p.is_axis_aligned() {
        write!(f, "; oblique, {:.2}° from the nearest axes", p.obliquity_degrees())?;
    }
    if !p.is_right_handed() {
        write!(f, "; left-handed (rendered with one axis reversed)")?;
    }
    writeln!(f)
}

/// A coordinate for printing: twelve significant digits, so 0.1 + 0.2 prints as 0.3.
fn round(x: f64) -> f64 {
    if x == 0.0 || !x.is_finite() {
        return x + 0.0;
    }
    let digits = 12 - x.abs().log10().ceil() as i32;
    let scale = 10f64.powi(digits.clamp(-300, 300));
    (x * scale).round() / scale + 0.0
}

/// Which loader a path goes to.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Kind {
    Nrrd,
    MetaImage,
    Nifti,
    /// A folder of slices.
    DicomSeries,
    /// One slice file.
    DicomFile,
    Vti,
}

fn kind_from_name(path: &Path) -> Option<Kind> {
    let name = path.file_name()?.to_string_lossy().to_ascii_lowercase();
    if name.ends_with(".nrrd") || name.ends_with(".nhdr") {
        Some(Kind::Nrrd)
    } else if name.ends_with(".mhd") || name.ends_with(".mha") {
        Some(Kind::MetaImage)
    } else if name.ends_with(".nii") || name.ends_with(".nii.gz") || name.ends_with(".hdr") {
        Some(Kind::Nifti)
    } else if name.ends_with(".vti") {
        Some(Kind::Vti)
    } else if name.ends_with(".dcm") || name.ends_with(".dicom") {
        Some(Kind::DicomFile)
    } else {
        None
    }
}

fn kind_from_bytes(head: &[u8]) -> Option<Kind> {
    if dicom::has_dicom_magic(head) {
        return Some(Kind::DicomFile);
    }
    if head.starts_with(b"NRRD") {
        return Some(Kind::Nrrd);
    }
    if head.starts_with(&[0x1f, 0x8b]) {
        return Some(Kind::Nifti);
    }
    if head.len() >= 4 {
        let le = i32::from_le_bytes([head[0], head[1], head[2], head[3]]);
        let be = i32::from_be_bytes([head[0], head[1], head[2], head[3]]);
        if le == 348 || be == 348 || le == 540 || be == 540 {
            return Some(Kind::Nifti);
        }
    }
    let text = String::from_utf8_lossy(&head[..head.len().min(256)]).to_ascii_lowercase();
    let first = text.trim_start();
    if (first.starts_with("<?xml") || first.starts_with("<vtkfile")) && text.contains("imagedata") {
        return Some(Kind::Vti);
    }
    if ["objecttype", "ndims", "dimsize", "comment"].iter().any(|k| first.starts_with(k)) {
        return Some(Kind::MetaImage);
    }
    None
}

fn detect(path: &Path) -> Result<Kind> {
    if path.is_dir() {
        return Ok(Kind::DicomSeries);
    }
    if let Some(kind) = kind_from_name(path) {
        return Ok(kind);
    }
    let name = path.file_name().map(|n| n.to_string_lossy().to_ascii_lowercase()).unwrap_or_default();
    if name.ends_with(".raw") || name.ends_with(".img") {
        let hint = if name.ends_with(".img") {
            "for a NIfTI/Analyze pair, open the .hdr file"
        } else {
            "give its dimensions, voxel type, spacing and byte order (load_raw)"
        };
        return Err(Error::VolumeFile {
            path: path.to_path_buf(),
            problem: format!("a headerless file carries no dimensions or type: {hint}"),
        });
    }
    let head =
        common::read_prefix(path, 512).map_err(|problem| Error::VolumeFile { path: path.to_path_buf(), problem })?;
    kind_from_bytes(&head).ok_or_else(|| Error::VolumeFile {
        path: path.to_path_buf(),
        problem: "unrecognised volume format: expected NRRD (.nrrd, .nhdr), MetaImage (.mha, .mhd), NIfTI-1 \
                  (.nii, .nii.gz, .hdr), VTK image data (.vti) or DICOM (.dcm, or a folder of slices), and the first bytes match none of \
                  them"
            .into(),
    })
}

/// Loads a volume and its report, choosing the format from the file name (`.nrrd`, `.nhdr`,
/// `.mha`, `.mhd`, `.nii`, `.nii.gz`, `.hdr`, `.vti`, `.dcm`) or, failing that, from the first bytes; a
/// folder is a DICOM series (the largest, when it holds several: see [`dicom`]).
pub fn load_with_info(path: impl AsRef<Path>) -> Result<(Volume, VolumeInfo)> {
    load_with_options(path, OutOfCore::Auto)
}

/// [`load_with_info`] with the voxels left in their file as `out_of_core` says: raw-encoded
/// NRRD reads out of core; the other formats are read into memory, and refused with
/// [`OutOfCore::Always`].
pub fn load_with_options(path: impl AsRef<Path>, out_of_core: OutOfCore) -> Result<(Volume, VolumeInfo)> {
    let path = path.as_ref();
    let kind = detect(path)?;
    if out_of_core == OutOfCore::Always && kind != Kind::Nrrd {
        return Err(Error::VolumeFile {
            path: path.to_path_buf(),
            problem: "out of core reads raw files and raw-encoded NRRD; this format is read into memory \
                      (--out-of-core auto or never)"
                .into(),
        });
    }
    match kind {
        Kind::Nrrd => nrrd::load_with_options(path, out_of_core),
        Kind::MetaImage => metaimage::load(path),
        Kind::Nifti => nifti::load(path),
        Kind::DicomSeries => dicom::load_series(path, None),
        Kind::DicomFile => dicom::load_file(path),
        Kind::Vti => vti::load(path),
    }
}

/// Loads the DICOM series with SeriesInstanceUID `series` from a folder.
pub fn load_dicom_series(dir: impl AsRef<Path>, series: &str) -> Result<(Volume, VolumeInfo)> {
    dicom::load_series(dir.as_ref(), Some(series))
}

/// Loads a volume (see [`load_with_info`]).
pub fn load(path: impl AsRef<Path>) -> Result<Volume> {
    load_with_info(path).map(|(volume, _)| volume)
}

/// Reads a volume file completely and reports what it holds (format, types, spacing,
/// dimensions, value range, sizes, and precision notes), as `vkdvr info FILE` prints it.
pub fn describe(path: impl AsRef<Path>) -> Result<VolumeInfo> {
    load_with_info(path).map(|(_, info)| info)
}
