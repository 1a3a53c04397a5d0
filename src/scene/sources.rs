//! Where scene files get volumes and transfer functions from: files (through the loaders)
//! and named presets.

use std::path::Path;

use crate::error::{Error, Result};
use crate::scene::loaders::{self, Endian, ScalarType};
use crate::scene::{presets, TransferFunction, Volume};

/// Loads a volume file, format by extension (or by its first bytes); a folder is a DICOM series.
pub fn load_volume(path: &Path) -> Result<Volume> {
    loaders::load(path)
}

/// Loads the DICOM series with SeriesInstanceUID `series` from a folder of slices.
pub fn load_dicom_series(dir: &Path, series: &str) -> Result<Volume> {
    if !dir.is_dir() {
        return Err(Error::VolumeFile {
            path: dir.to_path_buf(),
            problem: "`series` names a DICOM series in a folder, and this is not a folder".into(),
        });
    }
    loaders::load_dicom_series(dir, series).map(|(volume, _)| volume)
}

/// Loads a headerless raw file described in a scene: dims, voxel type (`u8`, `i16`, `float`,
/// … any NRRD spelling), spacing (default 1) and endianness (default little), in memory or
/// left in the file as `out_of_core` says.
pub fn load_raw_described(
    path: &Path,
    dims: [u32; 3],
    voxel_type: &str,
    spacing: Option<[f64; 3]>,
    endian: Option<&str>,
    out_of_core: loaders::OutOfCore,
) -> Result<Volume> {
    let bad = |problem: String| Error::VolumeFile { path: path.to_path_buf(), problem };
    let scalar: ScalarType = voxel_type.parse().map_err(|e: loaders::ParseError| bad(e.message().to_string()))?;
    let endian: Endian = match endian {
        None => Endian::Little,
        Some(e) => e.parse().map_err(|e: loaders::ParseError| bad(e.message().to_string()))?,
    };
    let layout =
        loaders::RawLayout { dims, scalar_type: scalar, spacing: spacing.unwrap_or([1.0; 3]), endian, header_bytes: 0 };
    loaders::load_raw_with_options(path, &layout, out_of_core).map(|(volume, _)| volume)
}

/// Loads a transfer-function file (the JSON control-point lists of `shared/data/tf`).
pub fn load_transfer_function(path: &Path) -> Result<TransferFunction> {
    loaders::load_transfer_function(path)
}

/// Reads a transfer-function file that may be a ParaView preset needing an opacity from the
/// scene.
pub fn read_transfer_function_file(path: &Path) -> Result<loaders::TransferFunctionFile> {
    loaders::read_transfer_function_file(path)
}

/// A named preset; presets relative to the value range are stretched onto `range`.
pub fn preset(name: &str, range: (f64, f64)) -> Result<TransferFunction> {
    presets::preset_for_range(name, range)
}
