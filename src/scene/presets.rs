//! Named transfer-function presets.
//!
//! Every preset is a list of `(scalar, [r, g, b], opacity)` control points with opacity linear
//! between points (the VTK convention), opacity per **1.0 world unit** — per millimetre for a
//! CT with spacing in millimetres.
//!
//! Scalars are either in data units ([`PresetUnits::DataUnits`]: the CT presets, in Hounsfield
//! units) or relative to the volume's value range ([`PresetUnits::RelativeToRange`]: `0` is
//! the smallest voxel value and `1` the largest). MRI intensities have no absolute scale, so
//! `mri-head` and the generic presets are relative: [`preset`] returns them on `[0, 1]`, and
//! [`preset_for_range`] maps them linearly onto a volume's range, e.g.
//! `preset_for_range("mri-head", volume.value_range())`. For data-unit presets the range is
//! ignored.

use crate::error::{Error, Result};
use crate::scene::transfer_function::TransferFunction;

/// What a preset's scalars mean.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PresetUnits {
    /// The data's own units (Hounsfield for the CT presets).
    DataUnits,
    /// `0` = the volume's smallest value, `1` = its largest.
    RelativeToRange,
}

/// A named transfer function.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Preset {
    /// The name `preset` takes.
    pub name: &'static str,
    /// One line saying what it shows.
    pub description: &'static str,
    /// What the scalars mean.
    pub units: PresetUnits,
    /// `(scalar, colour, opacity per world unit)` control points.
    pub points: &'static [(f64, [f64; 3], f64)],
}

impl Preset {
    /// The transfer function with the scalars as written (on `[0, 1]` for relative presets).
    pub fn transfer_function(&self) -> Result<TransferFunction> {
        TransferFunction::from_opacity(self.points, 1.0)
    }

    /// The transfer function for a volume whose values span `range` (relative presets are
    /// stretched onto it; data-unit presets are returned unchanged). An empty range (a
    /// constant volume) is widened to one unit so the points stay ordered.
    pub fn for_range(&self, range: (f64, f64)) -> Result<TransferFunction> {
        match self.units {
            PresetUnits::DataUnits => self.transfer_function(),
            PresetUnits::RelativeToRange => {
                let (lo, hi) = range;
                if !(lo.is_finite() && hi.is_finite() && lo <= hi) {
                    return Err(Error::InvalidTransferFunction(format!(
                        "preset {}: value range {lo}..{hi} is not a finite interval",
                        self.name
                    )));
                }
                let width = if hi > lo { hi - lo } else { 1.0 };
                let points: Vec<_> = self.points.iter().map(|&(t, c, a)| (lo + t * width, c, a)).collect();
                TransferFunction::from_opacity(&points, 1.0)
            }
        }
    }
}

/// Every preset, in the order they are listed.
pub const PRESETS: &[Preset] = &[
    Preset {
        name: "ct-bone",
        description: "CT, Hounsfield units: bone in ivory, soft tissue and air transparent",
        units: PresetUnits::DataUnits,
        points: &[
            (-1024.0, [0.0, 0.0, 0.0], 0.0),
            (180.0, [0.75, 0.55, 0.4], 0.0),
            (300.0, [0.9, 0.75, 0.6], 0.1),
            (600.0, [1.0, 0.93, 0.85], 0.5),
            (1200.0, [1.0, 1.0, 0.97], 0.85),
            (3071.0, [1.0, 1.0, 1.0], 0.95),
        ],
    },
    Preset {
        name: "ct-soft-tissue",
        description:
            "CT, Hounsfield units: faint yellow fat, red muscle and organs, pale bone; air and lung transparent",
        units: PresetUnits::DataUnits,
        points: &[
            (-1024.0, [0.0, 0.0, 0.0], 0.0),
            (-600.0, [0.0, 0.0, 0.0], 0.0),
            (-150.0, [0.75, 0.6, 0.35], 0.0),
            (-60.0, [0.9, 0.75, 0.45], 0.004),
            (20.0, [0.7, 0.25, 0.2], 0.004),
            (60.0, [0.85, 0.35, 0.3], 0.03),
            (150.0, [0.95, 0.6, 0.5], 0.06),
            (300.0, [1.0, 0.9, 0.8], 0.3),
            (3071.0, [1.0, 1.0, 1.0], 0.6),
        ],
    },
    Preset {
        name: "mri-head",
        description: "MRI head, relative to the value range: background clear, skin and tissue warm, bright \
                      structures white",
        units: PresetUnits::RelativeToRange,
        points: &[
            (0.0, [0.0, 0.0, 0.0], 0.0),
            (0.1, [0.0, 0.0, 0.0], 0.0),
            (0.2, [0.85, 0.55, 0.45], 0.02),
            (0.35, [1.0, 0.8, 0.7], 0.1),
            (0.6, [1.0, 0.95, 0.9], 0.4),
            (1.0, [1.0, 1.0, 1.0], 0.8),
        ],
    },
    Preset {
        name: "grayscale",
        description: "generic, relative to the value range: black and clear at the minimum to white at the maximum",
        units: PresetUnits::RelativeToRange,
        points: &[(0.0, [0.0, 0.0, 0.0], 0.0), (1.0, [1.0, 1.0, 1.0], 0.3)],
    },
    Preset {
        name: "viridis",
        description: "generic, relative to the value range: the viridis colour map with opacity rising with value",
        units: PresetUnits::RelativeToRange,
        points: &[
            (0.0, [0.267, 0.005, 0.329], 0.0),
            (0.25, [0.229, 0.322, 0.546], 0.02),
            (0.5, [0.128, 0.567, 0.551], 0.06),
            (0.75, [0.369, 0.789, 0.383], 0.15),
            (1.0, [0.993, 0.906, 0.144], 0.3),
        ],
    },
];

/// The names of every preset.
pub fn preset_names() -> Vec<&'static str> {
    PRESETS.iter().map(|p| p.name).collect()
}

/// The preset called `name`; the error lists the valid names.
pub fn find_preset(name: &str) -> Result<&'static Preset> {
    PRESETS.iter().find(|p| p.name == name).ok_or_else(|| {
        Error::InvalidTransferFunction(format!(
            "unknown transfer-function preset `{name}`; valid names: {}",
            preset_names().join(", ")
        ))
    })
}

/// The preset called `name`, with its scalars as written: Hounsfield units for the CT presets,
/// `[0, 1]` for the relative ones (use [`preset_for_range`] to fit those to a volume).
pub fn preset(name: &str) -> Result<TransferFunction> {
    find_preset(name)?.transfer_function()
}

/// The preset called `name`, fitted to a volume whose values span `range` (see
/// [`Preset::for_range`]).
pub fn preset_for_range(name: &str, range: (f64, f64)) -> Result<TransferFunction> {
    find_preset(name)?.for_range(range)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_preset_builds() {
        for p in PRESETS {
            let tf = preset(p.name).unwrap();
            assert!(tf.lookup_table(256).unwrap().iter().all(|e| e.iter().all(|x| x.is_finite())), "{}", p.name);
            preset_for_range(p.name, (0.0, 0.0)).unwrap();
        }
        assert!(preset_names().len() >= 4);
    }

    #[test]
    fn relative_presets_follow_the_range() {
        let tf = preset_for_range("mri-head", (0.0, 200.0)).unwrap();
        assert_eq!(tf.domain(), (0.0, 200.0));
        assert_eq!(tf.extinction_at(10.0), 0.0);
        assert!(tf.extinction_at(150.0) > 0.0);
        let bone = preset_for_range("ct-bone", (0.0, 1.0)).unwrap();
        assert_eq!(bone.domain(), (-1024.0, 3071.0));
        assert!(bone.extinction_at(0.0) == 0.0 && bone.extinction_at(1000.0) > 0.5);
    }

    #[test]
    fn unknown_names_list_the_valid_ones() {
        let e = preset("ct-bones").unwrap_err().to_string();
        assert!(e.contains("`ct-bones`") && e.contains("ct-bone, ct-soft-tissue, mri-head"), "{e}");
    }
}
