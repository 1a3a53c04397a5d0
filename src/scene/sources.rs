//! Where scene files get volumes and transfer functions from files and presets.
//! (Thin adapter over the loaders.)

use std::path::Path;

use crate::error::{Error, Result};
use crate::scene::{TransferFunction, Volume};

/// Loads a volume file, format by extension.
pub fn load_volume(path: &Path) -> Result<Volume> {
    Err(Error::VolumeFile { path: path.to_path_buf(), problem: "volume files are not supported yet".into() })
}

/// Loads a headerless raw file described in a scene.
pub fn load_raw_described(
    path: &Path,
    _dims: [u32; 3],
    _voxel_type: &str,
    _spacing: Option<[f64; 3]>,
    _endian: Option<&str>,
) -> Result<Volume> {
    Err(Error::VolumeFile { path: path.to_path_buf(), problem: "raw files are not supported yet".into() })
}

/// Loads a transfer-function file.
pub fn load_transfer_function(path: &Path) -> Result<TransferFunction> {
    Err(Error::TransferFunctionFile { path: path.to_path_buf(), problem: "not supported yet".into() })
}

/// A named preset.
pub fn preset(name: &str) -> Result<TransferFunction> {
    Err(Error::InvalidTransferFunction(format!("unknown preset `{name}`")))
}
