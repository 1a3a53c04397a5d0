//! Headerless voxel files, described by the caller (a scene file or the command line).

use std::path::Path;

use super::common::{
    check_spacing, decode, expected_bytes, file_error, files_len, finish, finish_out_of_core, raw_region_start,
    read_region, ByteSkip, Encoding, Endian, Region, ScalarType,
};
use super::out_of_core::{OutOfCore, VoxelFile};
use super::{FileFormat, VolumeInfo};
use crate::error::Result;
use crate::scene::volume::Volume;

/// How a headerless file is laid out: x fastest, then y, then z.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RawLayout {
    /// Voxel counts along x, y, z.
    pub dims: [u32; 3],
    /// The scalar type of the values.
    pub scalar_type: ScalarType,
    /// World units per voxel along x, y, z.
    pub spacing: [f64; 3],
    /// Byte order of multi-byte values.
    pub endian: Endian,
    /// Bytes to skip at the start of the file (a header this loader does not read).
    pub header_bytes: u64,
}

/// Loads a headerless file of exactly `dims` voxels of `scalar_type` (x fastest), refusing a
/// file whose length does not match.
pub fn load_raw(
    path: impl AsRef<Path>,
    dims: [u32; 3],
    scalar_type: ScalarType,
    spacing: [f64; 3],
    endian: Endian,
) -> Result<Volume> {
    let layout = RawLayout { dims, scalar_type, spacing, endian, header_bytes: 0 };
    load_raw_with_info(path, &layout).map(|(volume, _)| volume)
}

/// Loads a headerless file described by `layout`, and reports what it held; out of core where
/// the host could not hold it ([`OutOfCore::Auto`]).
pub fn load_raw_with_info(path: impl AsRef<Path>, layout: &RawLayout) -> Result<(Volume, VolumeInfo)> {
    load_raw_with_options(path, layout, OutOfCore::Auto)
}

/// [`load_raw_with_info`] with the voxels left in the file as `out_of_core` says.
pub fn load_raw_with_options(
    path: impl AsRef<Path>,
    layout: &RawLayout,
    out_of_core: OutOfCore,
) -> Result<(Volume, VolumeInfo)> {
    let path = path.as_ref();
    let err = file_error(path);
    let data_bytes = expected_bytes(layout.dims, layout.scalar_type).map_err(&err)?;
    for (axis, &s) in layout.spacing.iter().enumerate() {
        check_spacing(s, axis, "spacing").map_err(&err)?;
    }
    let region = Region {
        path,
        role: "the file".into(),
        start: 0,
        line_skip: 0,
        byte_skip: ByteSkip::Bytes(layout.header_bytes),
        encoding: Encoding::Raw,
        compressed_len: None,
    };
    let voxels = layout.dims.iter().map(|&d| d as u64).product::<u64>();
    let memory_bytes = voxels * layout.scalar_type.stored_type().size_bytes() as u64;
    let (volume, notes) = if out_of_core.reads_from_file(memory_bytes) {
        let start = raw_region_start(&region, voxels, layout.scalar_type).map_err(&err)?;
        let file = VoxelFile::open(&[(path.to_path_buf(), start)], layout.dims, layout.scalar_type, layout.endian)
            .map_err(&err)?;
        finish_out_of_core(path, layout.dims, layout.spacing, file, Default::default())?
    } else {
        let (bytes, endian) = read_region(&region, voxels, layout.scalar_type, layout.endian).map_err(&err)?;
        let (data, notes) = decode(bytes, layout.scalar_type, endian, layout.dims).map_err(&err)?;
        (finish(path, layout.dims, layout.spacing, data, Default::default())?, notes)
    };
    let info = VolumeInfo {
        path: path.to_path_buf(),
        format: FileFormat::Raw,
        encoding: Encoding::Raw,
        data_files: Vec::new(),
        original_type: layout.scalar_type,
        stored_type: volume.voxel_type(),
        endian: Some(layout.endian).filter(|_| layout.scalar_type.size_bytes() > 1),
        dims: layout.dims,
        spacing: layout.spacing,
        placement: *volume.placement(),
        value_range: volume.value_range(),
        data_bytes,
        file_bytes: files_len(&[path]),
        memory_bytes: if volume.is_out_of_core() { 0 } else { volume.size_bytes() },
        notes,
    };
    Ok((volume, info))
}
