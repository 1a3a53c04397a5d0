//! Render settings shared by both paths.

use crate::error::{Error, Result};
use crate::scene::fits_f32;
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
    /// f32 weights like [`Filtering::Manual`], from a copy of the volume whose texel (x, y, z)
    /// holds the four voxels (x..=x+1, y..=y+1) of slice z: two fetches per sample instead of
    /// eight, at four times the volume's memory. The default: on lavapipe it is faster than the
    /// sampler's filter and as exact as manual filtering (docs/performance.md). Where the copy
    /// does not fit ([`crate::render::SceneResources::packed_volume_fits`]) renders fall back
    /// to [`Filtering::Manual`], the same image.
    Packed,
}

impl Filtering {
    /// The scene file's name: "hardware", "manual" or "packed".
    pub fn name(self) -> &'static str {
        match self {
            Filtering::Hardware => "hardware",
            Filtering::Manual => "manual",
            Filtering::Packed => "packed",
        }
    }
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
    /// How samples along a ray are combined.
    pub mode: CompositingMode,
    /// Gradient (Blinn–Phong) shading; `None`: unshaded.
    pub shading: Option<Shading>,
    /// Gradient-magnitude opacity modulation: σ is scaled by `min(1, |∇v| / reference)`, with
    /// the reference in data units per world unit; `None`: off.
    pub gradient_opacity: Option<f64>,
    /// Pre-integrated transfer function (emission–absorption only).
    pub preintegration: Option<Preintegration>,
    /// Up to [`MAX_CLIP_PLANES`] half-spaces; a point is kept where `normal · p <= offset`.
    pub clip_planes: Vec<ClipPlane>,
    /// An axis-aligned world box outside which nothing is integrated.
    pub crop_box: Option<CropBox>,
    /// Jump over bricks the transfer function makes fully transparent (emission–absorption
    /// and additive only; the image is unchanged). Used where some brick is empty.
    pub empty_space_skipping: bool,
    /// Which box the volume fills: the voxels' cells (the default) or the box spanned by the
    /// voxel centres (VTK's, ParaView's and 3D Slicer's).
    pub box_convention: BoxConvention,
    /// Bytes the volume's device images may take (`None`: 3/4 of the largest device-local
    /// heap); a volume beyond it is bricked ([`crate::render::bricks`]).
    pub memory_budget: Option<u64>,
    /// Brick the volume, with bricks of this many voxels per side (`None`: only where one
    /// image exceeds the device's limits or the budget).
    pub brick_size: Option<u32>,
}

/// The box a volume of `n` voxels of spacing `s` fills along an axis.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum BoxConvention {
    /// `n · s`: each voxel's cell, the physical extent the spacing implies (a CT slab of 48
    /// slices 5 mm apart covers 240 mm), the edge voxels contributing their whole cell with
    /// clamped values. The default.
    #[default]
    Cells,
    /// `(n − 1) · s`, from the first voxel centre to the last: what VTK, ParaView and Slicer
    /// integrate over, half a voxel less on each face. Renders as a crop box of that box
    /// (intersected with any crop box given).
    VoxelCentres,
}

/// How samples along a ray are combined.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub enum CompositingMode {
    /// Emission–absorption, front to back (the default).
    #[default]
    EmissionAbsorption,
    /// Maximum intensity projection: the largest value along the ray.
    Maximum,
    /// Minimum intensity projection.
    Minimum,
    /// Length-weighted average value along the ray inside the volume.
    Average,
    /// Emission only: `Σ σ c ℓ`, no absorption.
    Additive,
    /// The first crossing of `value`, refined between samples and shaded.
    Isosurface {
        /// The iso value, in data units.
        value: f64,
    },
}

impl CompositingMode {
    /// A short name for reports and scene files.
    pub fn name(&self) -> &'static str {
        match self {
            CompositingMode::EmissionAbsorption => "emission-absorption",
            CompositingMode::Maximum => "maximum",
            CompositingMode::Minimum => "minimum",
            CompositingMode::Average => "average",
            CompositingMode::Additive => "additive",
            CompositingMode::Isosurface { .. } => "isosurface",
        }
    }

    /// True for the projections (max, min, average), whose output alpha holds the projected
    /// value in data units rather than `1 − T`.
    pub fn is_projection(&self) -> bool {
        matches!(self, CompositingMode::Maximum | CompositingMode::Minimum | CompositingMode::Average)
    }
}

/// Where the light comes from.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Light {
    /// At the eye: the direction towards the light is the reverse view direction.
    Headlight,
    /// A directional light; `towards` points from the scene towards the light.
    Directional {
        /// Direction towards the light (normalized on use).
        towards: glam::DVec3,
    },
}

/// Blinn–Phong shading on the normalized gradient (two-sided).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Shading {
    /// The light.
    pub light: Light,
    /// Ambient coefficient.
    pub ambient: f64,
    /// Diffuse coefficient.
    pub diffuse: f64,
    /// Specular coefficient.
    pub specular: f64,
    /// Specular exponent.
    pub shininess: f64,
}

impl Default for Shading {
    fn default() -> Self {
        Self { light: Light::Headlight, ambient: 0.25, diffuse: 0.7, specular: 0.3, shininess: 32.0 }
    }
}

/// Pre-integration table settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Preintegration {
    /// Entries per axis of the (front value, back value) table.
    pub resolution: u32,
}

impl Default for Preintegration {
    fn default() -> Self {
        Self { resolution: 256 }
    }
}

/// A clipping half-space: points with `normal · p <= offset` are kept.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ClipPlane {
    /// Plane normal (need not be unit).
    pub normal: glam::DVec3,
    /// Offset along the normal.
    pub offset: f64,
}

impl ClipPlane {
    /// The same half-space with a unit normal, computed in f64: the shaders read the plane in
    /// f32, where a normal like [1e-50, 0, 0] rounds to zero and [1e39, 0, 0] to infinity.
    /// `None` where the normal is zero or not finite or the offset not finite.
    pub fn unit(&self) -> Option<ClipPlane> {
        let normal = crate::scene::unit_vector(self.normal)?;
        let offset = self.unit_offset();
        offset.is_finite().then_some(ClipPlane { normal, offset })
    }

    /// The plane's distance from the origin along its unit normal: offset / |n|, formed without
    /// |n| itself (which may overflow or underflow): n / m, m its largest component, has length
    /// in [1, √3].
    fn unit_offset(&self) -> f64 {
        let m = self.normal.abs().max_element();
        self.offset / m / (self.normal / m).length()
    }
}

/// An axis-aligned world-space crop box.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CropBox {
    /// Minimum corner.
    pub min: glam::DVec3,
    /// Maximum corner.
    pub max: glam::DVec3,
}

/// Most clip planes a render may use.
pub const MAX_CLIP_PLANES: usize = 6;

impl Default for RenderSettings {
    fn default() -> Self {
        Self {
            step: StepSize::Voxels(0.5),
            early_termination: Some(1.0 / 510.0),
            jitter_seed: None,
            background: [0.0; 3],
            lut_resolution: 1024,
            filtering: Filtering::Packed,
            mode: CompositingMode::EmissionAbsorption,
            shading: None,
            gradient_opacity: None,
            preintegration: None,
            clip_planes: Vec::new(),
            crop_box: None,
            empty_space_skipping: true,
            box_convention: BoxConvention::Cells,
            memory_budget: None,
            brick_size: None,
        }
    }
}

/// Largest lookup-table resolution accepted (devices also limit `maxImageDimension1D`).
pub const MAX_LUT_RESOLUTION: u32 = 1 << 16;

impl RenderSettings {
    /// How the volume is kept on the device: the budget and the brick size.
    pub fn storage(&self) -> crate::render::bricks::VolumeStorage {
        crate::render::bricks::VolumeStorage { memory_budget: self.memory_budget, brick_size: self.brick_size }
    }

    /// The same settings with their world-space geometry (clip planes, crop box, directional
    /// light) carried into the volume frame by the inverse of `volume_to_world` (a rigid map:
    /// see [`crate::scene::placement`]). A crop box stays a box where the map is axis-aligned;
    /// under an oblique placement it becomes six clip planes (refused when, with the scene's
    /// own planes, that passes [`MAX_CLIP_PLANES`]).
    pub fn in_volume_frame(&self, volume_to_world: &glam::DAffine3) -> Result<Self> {
        let a = volume_to_world.matrix3;
        let t = volume_to_world.translation;
        let to_volume = volume_to_world.inverse();
        let mut out = self.clone();
        // n·p <= d with p = A q + t  <=>  (Aᵀ n)·q <= d - n·t.
        let plane = |normal: glam::DVec3, offset: f64| ClipPlane {
            normal: a.transpose() * normal,
            offset: offset - normal.dot(t),
        };
        out.clip_planes = self.clip_planes.iter().map(|p| plane(p.normal, p.offset)).collect();
        if let Some(b) = self.crop_box {
            if crate::scene::placement::is_signed_permutation(&a) {
                let p = to_volume.transform_point3(b.min);
                let q = to_volume.transform_point3(b.max);
                out.crop_box = Some(CropBox { min: p.min(q), max: p.max(q) });
            } else {
                let total = self.clip_planes.len() + 6;
                if total > MAX_CLIP_PLANES {
                    return Err(Error::InvalidSettings(format!(
                        "the crop box is axis-aligned in world coordinates and this volume's grid is oblique, so it \
                         becomes six clip planes; with the scene's {} clip plane(s) that is {total}, more than the \
                         {MAX_CLIP_PLANES} supported",
                        self.clip_planes.len()
                    )));
                }
                out.crop_box = None;
                for axis in 0..3 {
                    let mut n = glam::DVec3::ZERO;
                    n[axis] = 1.0;
                    out.clip_planes.push(plane(n, b.max[axis]));
                    out.clip_planes.push(plane(-n, -b.min[axis]));
                }
            }
        }
        if let Some(shading) = &mut out.shading {
            if let Light::Directional { towards } = shading.light {
                shading.light = Light::Directional { towards: a.transpose() * towards };
            }
        }
        Ok(out)
    }

    /// The box outside which nothing is integrated: the crop box, and under
    /// [`BoxConvention::VoxelCentres`] the voxel-centre box (intersected with the crop box).
    /// `None`: the volume's whole cell box.
    pub fn integration_crop(&self, volume: &crate::scene::Volume) -> Option<CropBox> {
        match self.box_convention {
            BoxConvention::Cells => self.crop_box,
            BoxConvention::VoxelCentres => {
                let (lo, hi) = volume.world_box();
                let half = glam::DVec3::from(volume.spacing()) * 0.5;
                let centres = CropBox { min: lo + half, max: hi - half };
                Some(match self.crop_box {
                    Some(c) => CropBox { min: c.min.max(centres.min), max: c.max.min(centres.max) },
                    None => centres,
                })
            }
        }
    }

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
        if self.background.iter().any(|&c| !(fits_f32(c) && c >= 0.0)) {
            return Err(Error::InvalidSettings(format!(
                "background {:?} must be finite in f32 (at most 3.4e38) and non-negative",
                self.background
            )));
        }
        if self.clip_planes.len() > MAX_CLIP_PLANES {
            return Err(Error::InvalidSettings(format!(
                "{} clip planes; at most {MAX_CLIP_PLANES} are supported",
                self.clip_planes.len()
            )));
        }
        for (i, p) in self.clip_planes.iter().enumerate() {
            if !p.normal.is_finite() || p.normal == glam::DVec3::ZERO || !p.offset.is_finite() {
                return Err(Error::InvalidSettings(format!(
                    "clip plane {i} ({:?}, {}) is degenerate",
                    p.normal, p.offset
                )));
            }
            // The shaders get the unit normal and the offset along it, in f32.
            match p.unit() {
                Some(u) if fits_f32(u.offset) => {}
                _ => {
                    return Err(Error::InvalidSettings(format!(
                        "clip plane {i} ({:?}, {}) lies {:e} from the origin along its unit normal, beyond f32 \
                         (at most 3.4e38)",
                        p.normal,
                        p.offset,
                        p.unit_offset()
                    )));
                }
            }
        }
        if let Some(b) = &self.crop_box {
            let fits = b.min.to_array().into_iter().chain(b.max.to_array()).all(fits_f32);
            if !(fits && b.min.cmplt(b.max).all()) {
                return Err(Error::InvalidSettings(format!(
                    "crop box {:?}..{:?} is empty or not finite in f32 (at most 3.4e38)",
                    b.min, b.max
                )));
            }
        }
        if let Some(shading) = &self.shading {
            let k = [shading.ambient, shading.diffuse, shading.specular, shading.shininess];
            if k.iter().any(|&x| !(fits_f32(x) && x >= 0.0)) {
                return Err(Error::InvalidSettings(format!(
                    "shading coefficients (ambient, diffuse, specular, shininess) {k:?} must be finite in f32 (at \
                     most 3.4e38) and >= 0"
                )));
            }
            if let Light::Directional { towards } = shading.light {
                if crate::scene::unit_vector(towards).is_none() {
                    return Err(Error::InvalidSettings(format!("light direction {towards} is degenerate")));
                }
            }
        }
        if let Some(g) = self.gradient_opacity {
            // The shaders divide by it in f32: it must stay positive there.
            if !(fits_f32(g) && g as f32 > 0.0) {
                return Err(Error::InvalidSettings(format!(
                    "gradient-opacity reference {g} must be positive and finite in f32"
                )));
            }
        }
        if let CompositingMode::Isosurface { value } = self.mode {
            if !fits_f32(value) {
                return Err(Error::InvalidSettings(format!("iso value {value} is not finite in f32 (at most 3.4e38)")));
            }
        }
        if let Some(p) = &self.preintegration {
            if !(2..=4096).contains(&p.resolution) {
                return Err(Error::InvalidSettings(format!(
                    "pre-integration resolution {} is not in [2, 4096]",
                    p.resolution
                )));
            }
            if self.mode != CompositingMode::EmissionAbsorption {
                return Err(Error::InvalidSettings(format!(
                    "pre-integration applies to emission-absorption only, not {}",
                    self.mode.name()
                )));
            }
        }
        if self.memory_budget == Some(0) {
            return Err(Error::InvalidSettings("memory budget 0 bytes: the volume needs some memory".into()));
        }
        if let Some(b) = self.brick_size {
            let min = crate::render::bricks::MIN_BRICK_SIZE;
            if b < min {
                return Err(Error::InvalidSettings(format!("brick size {b}: at least {min} voxels per side")));
            }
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

#[cfg(test)]
mod tests {
    use super::*;
    use glam::DVec3;

    /// Normalised in f64, a normal whose components would round to 0 or to infinity in f32
    /// gives the plane it means.
    #[test]
    fn clip_planes_are_normalised_in_f64() {
        for (normal, offset) in [
            (DVec3::new(1e39, 0.0, 0.0), 5e38),
            (DVec3::new(1e-50, 0.0, 0.0), 5e-51),
            (DVec3::new(1e-320, 0.0, 0.0), 5e-321),
            (DVec3::new(1e308, 0.0, 0.0), 5e307),
        ] {
            let unit = ClipPlane { normal, offset }.unit().unwrap();
            assert_eq!(unit.normal, DVec3::X, "{normal}");
            assert!((unit.offset - 0.5).abs() < 1e-12, "{normal}: {}", unit.offset);
        }
        let u = ClipPlane { normal: DVec3::splat(1e300), offset: 3f64.sqrt() * 1e300 }.unit().unwrap();
        assert!((u.normal - DVec3::splat(1.0 / 3f64.sqrt())).length() < 1e-15 && (u.offset - 1.0).abs() < 1e-12);
        assert_eq!(ClipPlane { normal: DVec3::ZERO, offset: 0.0 }.unit(), None);
        let volume = crate::scene::builtin::constant([4, 4, 4], [0.5; 3], 1.0).unwrap();
        let settings = RenderSettings {
            clip_planes: vec![ClipPlane { normal: DVec3::new(1e39, 0.0, 0.0), offset: 0.0 }],
            ..Default::default()
        };
        settings.validate(&volume).unwrap();
    }

    /// Values finite in f64 that the shaders would read as infinities in f32 are refused,
    /// naming the setting.
    #[test]
    fn values_beyond_f32_are_refused() {
        let volume = crate::scene::builtin::constant([4, 4, 4], [0.5; 3], 1.0).unwrap();
        let base = RenderSettings::default();
        let shading = |f: fn(&mut Shading)| {
            let mut s = Shading::default();
            f(&mut s);
            RenderSettings { shading: Some(s), ..base.clone() }
        };
        let cases = [
            (RenderSettings { background: [1e39, 0.0, 0.0], ..base.clone() }, "background"),
            (
                RenderSettings {
                    clip_planes: vec![ClipPlane { normal: DVec3::new(1e-50, 0.0, 0.0), offset: 0.2 }],
                    ..base.clone()
                },
                "clip plane 0",
            ),
            (
                RenderSettings {
                    crop_box: Some(CropBox { min: DVec3::splat(-1e39), max: DVec3::ONE }),
                    ..base.clone()
                },
                "crop box",
            ),
            (shading(|s| s.specular = 1e39), "shading coefficients"),
            (shading(|s| s.shininess = 1e39), "shading coefficients"),
            (RenderSettings { mode: CompositingMode::Isosurface { value: 1e39 }, ..base.clone() }, "iso value"),
            (RenderSettings { gradient_opacity: Some(1e-50), ..base.clone() }, "gradient-opacity reference"),
        ];
        for (settings, key) in cases {
            let err = settings.validate(&volume).unwrap_err().to_string();
            assert!(err.contains(key) && err.contains("f32"), "{key}: {err}");
        }
    }
}
