//! Render settings shared by both paths.

use crate::error::{Error, Result};
use crate::scene::volume::Volume;

/// The distance between samples along a ray.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum StepSize {
    /// A fraction of the smallest voxel spacing (`0.5` is two samples per voxel).
    Voxels(f64),
    /// World units.
    World(f64),
}

/// How the volume is reconstructed between voxels.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Filtering {
    /// The sampler's linear filter (fixed-point weights: `subTexelPrecisionBits`).
    Hardware,
    /// Eight texel fetches with f32 weights (exact to f32, slower).
    Manual,
}

/// Settings of one render.
#[derive(Debug, Clone, PartialEq)]
pub struct RenderSettings {
    /// Sample spacing along rays.
    pub step: StepSize,
    /// Stop a ray once its transmittance falls below this (`None`: never). The pixel's bias is
    /// at most `threshold · (max colour + background)`; `1/510` is half an 8-bit level.
    pub early_termination: Option<f64>,
    /// Seed of the per-pixel random start offset (`None`: no jitter).
    pub jitter_seed: Option<u32>,
    /// Linear RGB background composited behind the volume.
    pub background: [f64; 3],
    /// Entries in the transfer-function lookup table.
    pub lut_resolution: u32,
    /// Volume reconstruction.
    pub filtering: Filtering,
}

impl Default for RenderSettings {
    fn default() -> Self {
        Self {
            step: StepSize::Voxels(0.5),
            early_termination: Some(1.0 / 510.0),
            jitter_seed: None,
            background: [0.0; 3],
            lut_resolution: 1024,
            filtering: Filtering::Hardware,
        }
    }
}

/// Largest lookup-table resolution accepted (devices also limit `maxImageDimension1D`).
pub const MAX_LUT_RESOLUTION: u32 = 1 << 16;

impl RenderSettings {
    /// The step in world units for `volume`.
    pub fn world_step(&self, volume: &Volume) -> f64 {
        match self.step {
            StepSize::Voxels(f) => f * volume.min_spacing(),
            StepSize::World(d) => d,
        }
    }

    /// Checks every field, and that the step is representable for `volume`.
    pub fn validate(&self, volume: &Volume) -> Result<()> {
        let step = self.world_step(volume);
        if !(step.is_finite() && step > 0.0) {
            return Err(Error::InvalidSettings(format!(
                "step {:?} gives {step} world units; it must be positive",
                self.step
            )));
        }
        // Above ~2^24 samples per ray f32 sample positions stop being distinct.
        let diagonal = volume.extent().length();
        let samples = diagonal / step;
        if samples > (1u64 << 24) as f64 {
            return Err(Error::InvalidSettings(format!(
                "step {step} gives {samples:.3e} samples along the volume's diagonal; at most 2^24 are supported"
            )));
        }
        if let Some(eps) = self.early_termination {
            if !(0.0..1.0).contains(&eps) {
                return Err(Error::InvalidSettings(format!("early-termination threshold {eps} is not in [0, 1)")));
            }
        }
        if self.background.iter().any(|c| !(c.is_finite() && *c >= 0.0)) {
            return Err(Error::InvalidSettings(format!(
                "background {:?} must be finite and non-negative",
                self.background
            )));
        }
        if !(2..=MAX_LUT_RESOLUTION).contains(&self.lut_resolution) {
            return Err(Error::InvalidSettings(format!(
                "lookup-table resolution {} is not in [2, {MAX_LUT_RESOLUTION}]",
                self.lut_resolution
            )));
        }
        Ok(())
    }
}

/// PCG hash (O'Neill; "Hash Functions for GPU Rendering", Jarzynski & Olano, JCGT 2020).
/// `shaders/common.glsl` has the same function, so jitter is reproducible on the CPU.
pub fn pcg_hash(v: u32) -> u32 {
    let state = v.wrapping_mul(747_796_405).wrapping_add(2_891_336_453);
    let word = ((state >> ((state >> 28) + 4)) ^ state).wrapping_mul(277_803_737);
    (word >> 22) ^ word
}

/// The jitter offset in `[0, 1)` of pixel `(x, y)` for `seed`: 24 random bits, exact in f32.
pub fn jitter_offset(x: u32, y: u32, seed: u32) -> f64 {
    let h = pcg_hash(x.wrapping_add(pcg_hash(y.wrapping_add(pcg_hash(seed)))));
    (h >> 8) as f64 / (1u32 << 24) as f64
}
