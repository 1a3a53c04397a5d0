//! NIfTI-1: single files (`.nii`, magic `n+1`), gzip-compressed single files (`.nii.gz`), and
//! header/image pairs (`.hdr` + `.img`, magic `ni1`).
//!
//! The byte order is detected from `sizeof_hdr` (348). Supported datatypes: uint8, int8, int16,
//! uint16, int32, uint32, int64, uint64, float32, float64. Spacing comes from `pixdim[1..3]`;
//! data starts at `vox_offset`; `scl_slope`/`scl_inter` are applied (a slope of 0 means no
//! scaling, as the standard says; anything but the identity gives f32 voxels). The sform (when
//! its code is non-zero, else the qform) places the volume in the RAS world, flipped, permuted
//! or oblique (sheared affines are refused); with neither the voxels keep the default placement.
//! 4-D and higher data is accepted only when the extra
//! dimensions have size 1.

use std::io::Read;
use std::path::{Path, PathBuf};

use super::common::{
    check_spacing, decode, decode_scaled, expected_bytes, file_error, files_len, finish, open, place, read_region,
    ByteSkip, Encoding, Endian, ParseError, Region, ScalarType,
};
use super::{FileFormat, VolumeInfo};
use crate::error::Result;
use crate::scene::placement::{Placement, Space};
use crate::scene::volume::Volume;

/// Size of a NIfTI-1 header.
pub const HEADER_BYTES: usize = 348;

/// A parsed and validated NIfTI-1 header (the fields this loader uses).
#[derive(Debug, Clone, PartialEq)]
pub struct NiftiHeader {
    /// Byte order of the header and the voxels.
    pub endian: Endian,
    /// True for `n+1` (data in the same file), false for `ni1` (data in the `.img` file).
    pub single_file: bool,
    /// `dim[0..8]`.
    pub dim: [i16; 8],
    /// The datatype code.
    pub datatype: i16,
    /// The scalar type it stands for.
    pub scalar_type: ScalarType,
    /// `pixdim[0..8]`.
    pub pixdim: [f32; 8],
    /// Byte offset of the voxels.
    pub vox_offset: u64,
    /// `scl_slope` and `scl_inter` when they change values (`None` for no scaling).
    pub scaling: Option<(f64, f64)>,
    /// `qform_code` and `sform_code`.
    pub form_codes: (i16, i16),
    /// `descrip`, trimmed.
    pub description: String,
    /// Voxel counts along x, y, z.
    pub dims: [u32; 3],
    /// World units per voxel along x, y, z.
    pub spacing: [f64; 3],
    /// Where the grid lies in the RAS world (the sform, else the qform, else the default).
    pub placement: Placement,
    /// Remarks on orientation, units, scaling and defaults.
    pub notes: Vec<String>,
}

impl NiftiHeader {
    /// Bytes of voxel data the header describes, in the file's own type.
    pub fn data_bytes(&self) -> u64 {
        self.dims.iter().map(|&d| d as u64).product::<u64>() * self.scalar_type.size_bytes() as u64
    }
}

struct Reader<'a> {
    bytes: &'a [u8],
    endian: Endian,
}

impl Reader<'_> {
    fn array<const N: usize>(&self, at: usize) -> [u8; N] {
        let mut a = [0u8; N];
        a.copy_from_slice(&self.bytes[at..at + N]);
        if self.endian == Endian::Big {
            a.reverse();
        }
        a
    }
    fn i16(&self, at: usize) -> i16 {
        i16::from_le_bytes(self.array(at))
    }
    fn f32(&self, at: usize) -> f32 {
        f32::from_le_bytes(self.array(at))
    }
}

fn datatype(code: i16) -> std::result::Result<ScalarType, String> {
    Ok(match code {
        2 => ScalarType::UInt8,
        4 => ScalarType::Int16,
        8 => ScalarType::Int32,
        16 => ScalarType::Float32,
        64 => ScalarType::Float64,
        256 => ScalarType::Int8,
        512 => ScalarType::UInt16,
        768 => ScalarType::UInt32,
        1024 => ScalarType::Int64,
        1280 => ScalarType::UInt64,
        1 => return Err("datatype 1 (binary, 1 bit per voxel) is not supported".into()),
        32 => return Err("datatype 32 (complex64) is not supported".into()),
        128 => return Err("datatype 128 (RGB24) is not supported: only scalar voxels are".into()),
        1536 => return Err("datatype 1536 (float128) is not supported".into()),
        1792 => return Err("datatype 1792 (complex128) is not supported".into()),
        2048 => return Err("datatype 2048 (complex256) is not supported".into()),
        2304 => return Err("datatype 2304 (RGBA32) is not supported: only scalar voxels are".into()),
        0 => return Err("datatype 0 (unknown) gives no voxel type".into()),
        other => return Err(format!("unknown datatype {other}")),
    })
}

/// The rotation of a qform quaternion, columns scaled by pixdim (and `qfac` on the third).
fn qform_directions(b: f64, c: f64, d: f64, pixdim: [f64; 3], qfac: f64) -> [[f64; 3]; 3] {
    let a2 = 1.0 - (b * b + c * c + d * d);
    let (a, b, c, d) = if a2 < 1e-7 {
        // 180° rotation: normalise (b, c, d) and take a = 0, as the standard's code does.
        let n = (b * b + c * c + d * d).sqrt();
        if n > 0.0 {
            (0.0, b / n, c / n, d / n)
        } else {
            (1.0, 0.0, 0.0, 0.0)
        }
    } else {
        (a2.sqrt(), b, c, d)
    };
    let r = [
        [a * a + b * b - c * c - d * d, 2.0 * (b * c - a * d), 2.0 * (b * d + a * c)],
        [2.0 * (b * c + a * d), a * a + c * c - b * b - d * d, 2.0 * (c * d - a * b)],
        [2.0 * (b * d - a * c), 2.0 * (c * d + a * b), a * a + d * d - c * c - b * b],
    ];
    let scale = [pixdim[0], pixdim[1], pixdim[2] * qfac];
    // Column j of R is the direction of voxel axis j.
    let mut out = [[0.0; 3]; 3];
    for (j, column) in out.iter_mut().enumerate() {
        for (i, value) in column.iter_mut().enumerate() {
            *value = r[i][j] * scale[j];
        }
    }
    out
}

/// Parses and validates a NIfTI-1 header from the first bytes of a file (at least 348; for a
/// `.nii.gz` pass the decompressed bytes).
pub fn parse_nifti_header(bytes: &[u8]) -> std::result::Result<NiftiHeader, ParseError> {
    parse(bytes).map_err(ParseError)
}

fn parse(bytes: &[u8]) -> std::result::Result<NiftiHeader, String> {
    if bytes.len() < 4 {
        return Err(format!("not a NIfTI-1 file: {} bytes cannot hold a 348-byte header", bytes.len()));
    }
    let head = [bytes[0], bytes[1], bytes[2], bytes[3]];
    let endian = match (i32::from_le_bytes(head), i32::from_be_bytes(head)) {
        (348, _) => Endian::Little,
        (_, 348) => Endian::Big,
        (540, _) | (_, 540) => return Err("this is a NIfTI-2 file (sizeof_hdr 540); only NIfTI-1 is supported".into()),
        (le, _) => {
            return Err(format!(
                "not a NIfTI-1 file: wrong magic (sizeof_hdr is {le}, expected 348 in either byte order)"
            ))
        }
    };
    if bytes.len() < HEADER_BYTES {
        return Err(format!("truncated: the header needs {HEADER_BYTES} bytes, the file holds {}", bytes.len()));
    }
    let r = Reader { bytes, endian };
    let single_file = match &bytes[344..348] {
        b"n+1\0" => true,
        b"ni1\0" => false,
        magic => {
            return Err(format!(
                "wrong magic {:?} at byte 344 (expected \"n+1\" or \"ni1\"; a header without it is Analyze 7.5, \
                 which is not supported)",
                String::from_utf8_lossy(magic)
            ))
        }
    };
    let mut dim = [0i16; 8];
    for (i, d) in dim.iter_mut().enumerate() {
        *d = r.i16(40 + 2 * i);
    }
    let datatype_code = r.i16(70);
    let bitpix = r.i16(72);
    let mut pixdim = [0f32; 8];
    for (i, p) in pixdim.iter_mut().enumerate() {
        *p = r.f32(76 + 4 * i);
    }
    let vox_offset_f = r.f32(108);
    let scl_slope = r.f32(112) as f64;
    let scl_inter = r.f32(116) as f64;
    let xyzt_units = bytes[123];
    let qform_code = r.i16(252);
    let sform_code = r.i16(254);
    let description =
        String::from_utf8_lossy(&bytes[148..228]).trim_end_matches('\0').trim().chars().take(80).collect::<String>();

    let ndim = dim[0];
    if !(1..=7).contains(&ndim) {
        return Err(format!("dim[0] is {ndim}; it must be 1 to 7"));
    }
    let ndim = ndim as usize;
    if ndim == 1 {
        return Err(format!("1-D data (dim[0] = 1, {} values) is not a volume", dim[1]));
    }
    for (axis, &d) in dim.iter().enumerate().take(ndim + 1).skip(1) {
        if d < 1 {
            return Err(format!("dim[{axis}] is {d}; sizes must be positive"));
        }
    }
    if let Some(axis) = (4..=ndim).find(|&a| dim[a] > 1) {
        return Err(format!(
            "{ndim}-D data (dim[{axis}] = {}) is not supported: only 3-D volumes (extra dimensions of size 1)",
            dim[axis]
        ));
    }
    let scalar_type = datatype(datatype_code)?;
    if bitpix as i64 != 8 * scalar_type.size_bytes() as i64 {
        return Err(format!(
            "bitpix {bitpix} does not match datatype {datatype_code} ({scalar_type}, {} bits)",
            8 * scalar_type.size_bytes()
        ));
    }
    let mut notes = Vec::new();
    let mut dims = [1u32; 3];
    for axis in 0..ndim.min(3) {
        dims[axis] = dim[axis + 1] as u32;
    }
    expected_bytes(dims, scalar_type)?;
    if ndim == 2 {
        notes.push("2-D data: loaded as a single slice (nz = 1)".into());
    }

    let mut spacing = [1.0f64; 3];
    for axis in 0..ndim.min(3) {
        spacing[axis] = check_spacing(pixdim[axis + 1] as f64, axis, "pixdim")?;
    }
    if ndim == 2 && pixdim[3].is_finite() && pixdim[3] > 0.0 {
        spacing[2] = pixdim[3] as f64;
    }
    match xyzt_units & 0x07 {
        0 => notes.push("spatial units unknown (xyzt_units 0)".into()),
        1 => notes.push("spacing in meters".into()),
        2 => notes.push("spacing in millimetres".into()),
        3 => notes.push("spacing in micrometres".into()),
        _ => {}
    }

    if !(vox_offset_f.is_finite() && vox_offset_f >= 0.0 && vox_offset_f.fract() == 0.0 && vox_offset_f < 1.0e9) {
        return Err(format!("vox_offset {vox_offset_f} is not a non-negative whole byte offset"));
    }
    let vox_offset = vox_offset_f as u64;
    if single_file && vox_offset < HEADER_BYTES as u64 {
        return Err(format!("vox_offset {vox_offset} lies inside the 348-byte header"));
    }

    // Scaling: a zero (or NaN) slope means none, as the standard and common readers do.
    let scaling = if scl_slope == 0.0 || scl_slope.is_nan() {
        if scl_slope.is_nan() {
            notes.push("scl_slope is NaN: treated as no scaling".into());
        }
        None
    } else if !scl_slope.is_finite() || !scl_inter.is_finite() {
        return Err(format!("scl_slope {scl_slope} / scl_inter {scl_inter} are not finite"));
    } else if scl_slope == 1.0 && scl_inter == 0.0 {
        None
    } else {
        Some((scl_slope, scl_inter))
    };

    // The affine as nibabel and ITK choose it: the sform when its code is set, else the qform;
    // neither leaves the default placement (index order, centred).
    let qfac = if pixdim[0] < 0.0 { -1.0 } else { 1.0 };
    let mut placement = Placement::default();
    if sform_code > 0 {
        let mut rows = [[0f64; 4]; 3];
        for (i, row) in rows.iter_mut().enumerate() {
            for (j, v) in row.iter_mut().enumerate() {
                *v = r.f32(280 + 16 * i + 4 * j) as f64;
            }
        }
        let directions: Vec<[f64; 3]> = (0..ndim.min(3)).map(|j| [rows[0][j], rows[1][j], rows[2][j]]).collect();
        let origin = [rows[0][3], rows[1][3], rows[2][3]];
        let (lengths, placed, orientation) = place(&directions, Some(origin), Space::Ras, "sform")?;
        for (axis, len) in lengths.iter().enumerate().take(ndim.min(3)) {
            if (len - spacing[axis]).abs() > 1e-4 * spacing[axis].max(*len) {
                notes.push(format!(
                    "sform: axis {axis} has length {len} but pixdim gives {}; the sform's spacing is used",
                    spacing[axis]
                ));
            }
            spacing[axis] = *len;
        }
        if qform_code > 0 {
            notes.push("both sform and qform are set: the sform places the volume (as nibabel and ITK)".into());
        }
        placement = placed;
        notes.extend(orientation);
    } else if qform_code > 0 {
        let b = r.f32(256) as f64;
        let c = r.f32(260) as f64;
        let d = r.f32(264) as f64;
        let origin = [r.f32(268) as f64, r.f32(272) as f64, r.f32(276) as f64];
        if ![b, c, d].iter().all(|v| v.is_finite()) {
            return Err("qform: the quaternion is not finite".into());
        }
        let directions = qform_directions(b, c, d, [spacing[0], spacing[1], spacing[2]], qfac);
        let (_, placed, orientation) = place(&directions[..ndim.min(3)], Some(origin), Space::Ras, "qform")?;
        placement = placed;
        notes.extend(orientation);
    } else {
        notes.push("no orientation (qform_code and sform_code are 0): voxels used in index order, centred".into());
    }

    Ok(NiftiHeader {
        endian,
        single_file,
        dim,
        datatype: datatype_code,
        scalar_type,
        pixdim,
        vox_offset,
        scaling,
        form_codes: (qform_code, sform_code),
        description,
        dims,
        spacing,
        placement,
        notes,
    })
}

/// Decompresses a `.nii.gz`: the header first, then exactly the bytes it describes (never
/// more, however much the stream holds).
fn read_gzipped(path: &Path) -> std::result::Result<(NiftiHeader, Vec<u8>), String> {
    let (file, compressed_len) = open(path, "the file")?;
    let mut decoder = flate2::read::MultiGzDecoder::new(std::io::BufReader::new(file));
    let mut header_bytes = Vec::with_capacity(HEADER_BYTES);
    (&mut decoder)
        .take(HEADER_BYTES as u64)
        .read_to_end(&mut header_bytes)
        .map_err(|e| format!("gzip data is corrupt or truncated ({e}) within the header"))?;
    let header = parse(&header_bytes)?;
    if !header.single_file {
        return Err("magic `ni1` (a .hdr/.img pair) inside a .nii.gz; expected `n+1`".into());
    }
    let total = header.vox_offset.checked_add(header.data_bytes()).ok_or("vox_offset overflows")?;
    let ceiling = compressed_len.saturating_mul(1032).saturating_add(1024);
    if total > ceiling {
        return Err(format!(
            "header/size mismatch: expected {total} bytes after decompression, but {compressed_len} bytes of gzip \
             data cannot expand to more than about {ceiling}"
        ));
    }
    let rest = total - HEADER_BYTES as u64;
    let len = usize::try_from(rest).map_err(|_| format!("{rest} bytes do not fit in memory"))?;
    let mut body = Vec::new();
    body.try_reserve_exact(len.saturating_add(1)).map_err(|_| format!("cannot allocate {len} bytes"))?;
    if let Err(e) = decoder.take(rest + 1).read_to_end(&mut body) {
        return Err(format!(
            "gzip data is corrupt or truncated ({e}) after {} of the {total} expected bytes",
            HEADER_BYTES + body.len()
        ));
    }
    let got = HEADER_BYTES as u64 + body.len() as u64;
    if got < total {
        return Err(format!(
            "truncated: expected {total} bytes after decompression (vox_offset {} + {} of voxels), found {got}",
            header.vox_offset,
            header.data_bytes()
        ));
    }
    if got > total {
        return Err(format!(
            "header/size mismatch: the gzip stream holds more than the {total} bytes the header describes \
             (decompression stopped there)"
        ));
    }
    let skip = (header.vox_offset - HEADER_BYTES as u64) as usize;
    body.drain(..skip);
    Ok((header, body))
}

fn img_path(path: &Path) -> PathBuf {
    let upper = path.extension().is_some_and(|e| e == "HDR");
    path.with_extension(if upper { "IMG" } else { "img" })
}

/// Loads a NIfTI-1 file (`.nii`, `.nii.gz`, or the `.hdr` of a pair) and reports what it held.
pub fn load(path: &Path) -> Result<(Volume, VolumeInfo)> {
    let err = file_error(path);
    let head = super::common::read_prefix(path, HEADER_BYTES).map_err(&err)?;
    let gzipped = head.starts_with(&[0x1f, 0x8b]);
    let (header, bytes, data_path) = if gzipped {
        let (header, bytes) = read_gzipped(path).map_err(&err)?;
        (header, bytes, None)
    } else {
        let header = parse(&head).map_err(&err)?;
        let (data_path, role, start) = if header.single_file {
            (path.to_path_buf(), "the file".to_string(), header.vox_offset)
        } else {
            let img = img_path(path);
            let role = format!("image file {}", img.display());
            (img, role, 0)
        };
        let skip = if header.single_file { 0 } else { header.vox_offset };
        let region = Region {
            path: &data_path,
            role,
            start,
            line_skip: 0,
            byte_skip: ByteSkip::Bytes(skip),
            encoding: Encoding::Raw,
            compressed_len: None,
        };
        let voxels = header.dims.iter().map(|&d| d as u64).product::<u64>();
        let (bytes, _) = read_region(&region, voxels, header.scalar_type, header.endian).map_err(&err)?;
        let pair = (!header.single_file).then_some(data_path);
        (header, bytes, pair)
    };
    let (data, mut notes) = match header.scaling {
        Some((slope, inter)) => decode_scaled(&bytes, header.scalar_type, header.endian, header.dims, slope, inter),
        None => decode(bytes, header.scalar_type, header.endian, header.dims),
    }
    .map_err(&err)?;
    let volume = finish(path, header.dims, header.spacing, data, header.placement)?;
    notes.extend(header.notes.iter().cloned());
    if !header.description.is_empty() {
        notes.push(format!("description: {}", header.description));
    }
    let mut all_files: Vec<&Path> = vec![path];
    if let Some(p) = &data_path {
        all_files.push(p);
    }
    let info = VolumeInfo {
        path: path.to_path_buf(),
        format: FileFormat::Nifti { pair: !header.single_file, gzipped },
        encoding: if gzipped { Encoding::Gzip } else { Encoding::Raw },
        data_files: data_path.iter().cloned().collect(),
        original_type: header.scalar_type,
        stored_type: volume.voxel_type(),
        endian: Some(header.endian).filter(|_| header.scalar_type.size_bytes() > 1),
        dims: header.dims,
        spacing: header.spacing,
        placement: *volume.placement(),
        value_range: volume.value_range(),
        data_bytes: header.data_bytes(),
        file_bytes: files_len(&all_files),
        memory_bytes: volume.size_bytes(),
        notes,
    };
    Ok((volume, info))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A little header: 4x3x2 int16, spacing 0.5 1 2, vox_offset 352.
    fn header(endian: Endian) -> Vec<u8> {
        let mut h = vec![0u8; 352];
        let put = |h: &mut Vec<u8>, at: usize, b: &[u8]| h[at..at + b.len()].copy_from_slice(b);
        let i32b = |v: i32| if endian == Endian::Big { v.to_be_bytes() } else { v.to_le_bytes() };
        let i16b = |v: i16| if endian == Endian::Big { v.to_be_bytes() } else { v.to_le_bytes() };
        let f32b = |v: f32| if endian == Endian::Big { v.to_be_bytes() } else { v.to_le_bytes() };
        put(&mut h, 0, &i32b(348));
        for (i, d) in [3i16, 4, 3, 2, 1, 1, 1, 1].iter().enumerate() {
            put(&mut h, 40 + 2 * i, &i16b(*d));
        }
        put(&mut h, 70, &i16b(4));
        put(&mut h, 72, &i16b(16));
        for (i, p) in [1.0f32, 0.5, 1.0, 2.0].iter().enumerate() {
            put(&mut h, 76 + 4 * i, &f32b(*p));
        }
        put(&mut h, 108, &f32b(352.0));
        put(&mut h, 344, b"n+1\0");
        h
    }

    #[test]
    fn both_byte_orders() {
        for e in [Endian::Little, Endian::Big] {
            let h = parse(&header(e)).unwrap();
            assert_eq!(h.endian, e);
            assert_eq!(h.dims, [4, 3, 2]);
            assert_eq!(h.spacing, [0.5, 1.0, 2.0]);
            assert_eq!(h.scalar_type, ScalarType::Int16);
            assert_eq!(h.vox_offset, 352);
            assert_eq!(h.scaling, None);
        }
    }

    #[test]
    fn quaternion_orientations() {
        // Identity, a 180° turn about z (flips x and y), and 90° about z (a permutation).
        let d = qform_directions(0.0, 0.0, 0.0, [1.0, 2.0, 3.0], 1.0);
        assert_eq!(d, [[1.0, 0.0, 0.0], [0.0, 2.0, 0.0], [0.0, 0.0, 3.0]]);
        // 180° about z with qfac -1: x and y reversed, z too: left-handed.
        let d = qform_directions(0.0, 0.0, 1.0, [1.0, 1.0, 1.0], -1.0);
        assert_eq!(d, [[-1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]]);
        let (_, p, notes) = place(&d, None, Space::Ras, "qform").unwrap();
        assert!(!p.is_right_handed() && p.is_axis_aligned(), "{p:?}");
        assert!(notes.iter().any(|n| n.contains("left-handed")), "{notes:?}");
        // 90° about z: a permutation; 23° about z: an oblique placement, no longer refused.
        let s = std::f64::consts::FRAC_1_SQRT_2;
        let d = qform_directions(0.0, 0.0, s, [1.0, 1.0, 1.0], 1.0);
        let (_, p, _) = place(&d, None, Space::Ras, "qform").unwrap();
        assert_eq!(p.orientation_code().as_deref(), Some("ALS"));
        let d = qform_directions(0.0, 0.0, 0.2, [1.0, 1.0, 1.0], 1.0);
        let (_, p, _) = place(&d, None, Space::Ras, "qform").unwrap();
        assert!((p.obliquity_degrees() - 2.0 * 0.2f64.asin().to_degrees()).abs() < 1e-9, "{p:?}");
    }

    #[test]
    fn refuses_bad_headers() {
        let mut h = header(Endian::Little);
        h[344..348].copy_from_slice(b"abcd");
        assert!(parse(&h).unwrap_err().contains("wrong magic"));
        let mut h = header(Endian::Little);
        h[70..72].copy_from_slice(&128i16.to_le_bytes());
        assert!(parse(&h).unwrap_err().contains("RGB24"));
        let mut h = header(Endian::Little);
        h[72..74].copy_from_slice(&8i16.to_le_bytes());
        assert!(parse(&h).unwrap_err().contains("bitpix 8"));
        let mut h = header(Endian::Little);
        h[80..84].copy_from_slice(&(-0.5f32).to_le_bytes());
        assert!(parse(&h).unwrap_err().contains("spacing along axis 0 is -0.5"));
        let mut h = header(Endian::Little);
        h[48..50].copy_from_slice(&5i16.to_le_bytes());
        h[40..42].copy_from_slice(&4i16.to_le_bytes());
        assert!(parse(&h).unwrap_err().contains("not supported"));
        let mut h = header(Endian::Little);
        h[108..112].copy_from_slice(&100.0f32.to_le_bytes());
        assert!(parse(&h).unwrap_err().contains("inside the 348-byte header"));
        assert!(parse(&h[..200]).unwrap_err().contains("truncated"));
        assert!(parse(b"\x89PNG\r\n").unwrap_err().contains("wrong magic"));
    }
}
