//! A scene's render plan: which features it uses and which resources it needs. Pipelines are
//! specialized from the plan (and cached by it), so a scene executes only what it uses and the
//! renderer creates only the resources the plan lists.

use std::fmt::Write as _;

use crate::render::params::{feature_flag, FeatureParams, TransmittanceUpdate};
use crate::render::resources::SceneResources;
use crate::scene::{Camera, CompositingMode, Filtering, Light, Projection, RenderSettings, Volume};

/// The compositing mode without its parameters (hashable; common.glsl `MODE_*`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum ModeKind {
    /// Emission–absorption.
    EmissionAbsorption = 0,
    /// Maximum intensity projection.
    Maximum = 1,
    /// Minimum intensity projection.
    Minimum = 2,
    /// Average intensity projection.
    Average = 3,
    /// Emission only.
    Additive = 4,
    /// First-hit isosurface.
    Isosurface = 5,
}

impl From<&CompositingMode> for ModeKind {
    fn from(m: &CompositingMode) -> Self {
        match m {
            CompositingMode::EmissionAbsorption => ModeKind::EmissionAbsorption,
            CompositingMode::Maximum => ModeKind::Maximum,
            CompositingMode::Minimum => ModeKind::Minimum,
            CompositingMode::Average => ModeKind::Average,
            CompositingMode::Additive => ModeKind::Additive,
            CompositingMode::Isosurface { .. } => ModeKind::Isosurface,
        }
    }
}

/// The storage-image format a plan reads the neighbour-packed volume as.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum StorageVolume {
    /// `rgba16` (UNORM): 16-bit voxels.
    Rgba16,
    /// `rgba32f`: f32 voxels.
    Rgba32F,
}

impl StorageVolume {
    /// The suffix of the shader builds that read it.
    pub fn build_suffix(self) -> &'static str {
        match self {
            StorageVolume::Rgba16 => "_storage16",
            StorageVolume::Rgba32F => "_storage32f",
        }
    }
}

/// What one render needs compiled in. Equal plans share a pipeline.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct RenderPlan {
    /// Compositing mode.
    pub mode: ModeKind,
    /// Perspective (true) or orthographic rays.
    pub perspective: bool,
    /// Eight texel fetches with f32 weights instead of the sampler's filter.
    pub manual_trilinear: bool,
    /// Two fetches of the neighbour-packed copy with f32 weights ([`Filtering::Packed`]).
    pub packed_volume: bool,
    /// The packed copy is read as a storage image of this format (`imageLoad`, the `_storage16`
    /// and `_storage32f` builds) instead of by `texelFetch`
    /// ([`crate::render::SceneResources::packed_volume_storage`]).
    pub storage_volume: Option<StorageVolume>,
    /// The slices' lerp of two texel fetches of the transfer-function table (devices without
    /// RGBA32F filtering); the ray caster always lerps two storage loads.
    pub manual_tf_filter: bool,
    /// Early ray termination (emission–absorption only).
    pub early_termination: bool,
    /// Per-pixel random start offset.
    pub jitter: bool,
    /// Gradient shading (isosurfaces are always shaded).
    pub shading: bool,
    /// Gradient-magnitude opacity modulation.
    pub gradient_opacity: bool,
    /// Pre-integration table resolution, if used.
    pub preintegration: Option<u32>,
    /// Number of clip planes.
    pub clip_planes: u32,
    /// Crop box.
    pub crop: bool,
    /// Empty-space skipping (where some brick of the volume is empty).
    pub empty_space_skipping: bool,
    /// Voxels per side of the bricks of the skipping grid.
    pub brick_size: u32,
    /// No segment's `σ · len` can overflow f32: at this step for the ray caster
    /// ([`bounded_optical_depth`]), within the volume's diagonal for slices ([`bounded_slab_depth`]).
    pub bounded_depth: bool,
    /// Transmittance update scheme.
    pub transmittance: TransmittanceUpdate,
    /// Every feature compiled in and chosen at run time (the plan benchmark's baseline).
    pub uber: bool,
    /// Segments per iteration of the ray loop ([`ray_unroll`]): 1 unless a ray may have more
    /// segments than [`LOOP_ITERATION_BUDGET`]. The default emission-absorption loop takes that
    /// many batches of four (raycast.comp: `RAY_BATCH`), so there the factor is four times as
    /// cautious as the budget needs.
    pub unroll: u32,
    /// Voxels per side of the volume's bricks ([`crate::render::bricks`]); 0 for one image.
    pub volume_brick: u32,
    /// The bricks are streamed into the atlas during the frame ([`crate::render::stream`]): the
    /// ray caster marches one chunk of brick layers per dispatch, its rays' state kept between.
    pub streamed: bool,
}

/// Loop iterations a ray may use in one shader invocation. Lavapipe (llvmpipe) ends every loop
/// of an invocation once 65535 iterations have run in total, silently (its
/// `LP_MAX_TGSI_LOOP_ITERATIONS`): longer rays stopped part-way. 255 are left for the other,
/// short loops (box and clip planes, isosurface refinement).
pub const LOOP_ITERATION_BUDGET: u64 = 65_535 - 255;

/// Largest [`ray_unroll`] factor: rays of up to 64 · [`LOOP_ITERATION_BUDGET`] (4.2e6)
/// segments fit the budget; devices with the limit refuse longer ones.
pub const MAX_RAY_UNROLL: u32 = 64;

/// The most segments a ray through `volume` can have at `settings`' step: the box diagonal in
/// steps, plus one for the jitter offset and one for rounding.
pub fn max_ray_segments(volume: &Volume, settings: &RenderSettings) -> u64 {
    let steps = volume.extent().length() / settings.world_step(volume);
    if steps.is_finite() {
        steps.ceil() as u64 + 2
    } else {
        u64::MAX
    }
}

/// Segments per iteration of the ray loop for rays of up to `segments` segments, when the
/// shader's other loops may run `other_iterations` times: the smallest power of two that keeps
/// all of them within [`LOOP_ITERATION_BUDGET`] iterations (at most [`MAX_RAY_UNROLL`]). The
/// inner loop of that many segments is unrolled by the compiler, so only 1 (the common case)
/// costs nothing in code size.
pub fn ray_unroll(segments: u64, other_iterations: u64) -> u32 {
    let budget = LOOP_ITERATION_BUDGET.saturating_sub(other_iterations).max(1);
    let needed = segments.div_ceil(budget).max(1);
    needed.next_power_of_two().min(MAX_RAY_UNROLL as u64) as u32
}

/// True when a ray-casting segment (at most `world_step` long) of extinction up to
/// [`crate::scene::transfer_function::SIGMA_MAX`] has an optical depth that is finite in f32 with room to spare, so
/// the shader may cap the product itself instead of dividing to avoid forming it.
pub fn bounded_optical_depth(world_step: f64) -> bool {
    world_step.is_finite() && world_step * crate::scene::transfer_function::SIGMA_MAX as f64 <= 1e37
}

/// [`bounded_optical_depth`] for the slice path's segments: a slab's segment lies on a ray inside
/// the volume's box (clip planes and the crop box only shorten it), so the box's diagonal bounds
/// its length whatever the slab thickness or the angle between the ray and the planes.
pub fn bounded_slab_depth(volume: &Volume) -> bool {
    bounded_optical_depth(volume.extent().length())
}

/// Loop iterations the empty-space leaps of one ray may take (raycast.comp): none without
/// skipping; else at most one per brick the ray crosses, which is at most the sum of the grid's
/// sides, from each end.
pub fn leap_iterations(resources: &SceneResources, skipping: bool) -> u64 {
    if !skipping {
        return 0;
    }
    2 * resources.brick_grid().dims.iter().map(|&d| d as u64).sum::<u64>()
}

/// The most bricks a skipping grid gets by choice of brick size ([`brick_size_for`]); one byte each.
const MAX_SKIPPING_BRICKS: u64 = 1 << 20;

/// The skipping grid's brick size for a volume of `dims` voxels: the smallest of 2, 4, 8 and 16
/// whose grid has at most `MAX_SKIPPING_BRICKS` (2^20) bricks, else 16.
/// Measured on lavapipe (docs/performance.md): finer bricks bound rays more tightly and their
/// extra leaps cost little, until the grid grows past about a million bricks.
pub fn brick_size_for(dims: [u32; 3]) -> u32 {
    for b in [2u32, 4, 8] {
        let bricks: u64 = dims.iter().map(|&d| d.div_ceil(b) as u64).product();
        if bricks <= MAX_SKIPPING_BRICKS {
            return b;
        }
    }
    16
}

impl RenderPlan {
    /// The filter this plan reconstructs the volume with, whatever the settings asked: packed
    /// where its copy does not fit is manual filtering, and so is the sampler's filter on a
    /// brick atlas or on a format without linear filtering.
    pub fn applied_filtering(&self) -> Filtering {
        match (self.packed_volume, self.manual_trilinear) {
            (true, _) => Filtering::Packed,
            (false, true) => Filtering::Manual,
            (false, false) => Filtering::Hardware,
        }
    }

    /// The plan of a render: exactly the features the settings use.
    pub fn new(resources: &SceneResources, camera: &Camera, settings: &RenderSettings) -> Self {
        let mode = ModeKind::from(&settings.mode);
        let ea = mode == ModeKind::EmissionAbsorption;
        let uses_transfer_colour = !matches!(mode, ModeKind::Maximum | ModeKind::Minimum | ModeKind::Average);
        let packed_volume = settings.filtering == Filtering::Packed && resources.packed_volume_fits();
        let storage_volume = resources.packed_volume_storage().filter(|_| packed_volume);
        let volume_brick = resources.bricks().map_or(0, |b| b.brick_size);
        // Skipping costs two leaps from each end of a ray and pays wherever a brick is empty.
        let empty_space_skipping = matches!(mode, ModeKind::EmissionAbsorption | ModeKind::Additive)
            && settings.empty_space_skipping
            && resources.brick_grid().empty_fraction > 0.0;
        Self {
            mode,
            perspective: matches!(camera.projection, Projection::Perspective { .. }),
            manual_trilinear: match settings.filtering {
                Filtering::Manual => true,
                Filtering::Packed => !packed_volume,
                // The sampler's filter would blend neighbouring slots of a brick atlas.
                Filtering::Hardware => !resources.volume_linear_filter || volume_brick > 0,
            },
            packed_volume,
            storage_volume,
            manual_tf_filter: !resources.transfer_function_linear_filter,
            early_termination: ea && settings.early_termination.is_some_and(|e| e > 0.0),
            jitter: settings.jitter_seed.is_some(),
            shading: mode == ModeKind::Isosurface || (uses_transfer_colour && settings.shading.is_some()),
            gradient_opacity: (ea || mode == ModeKind::Additive) && settings.gradient_opacity.is_some(),
            preintegration: if ea { settings.preintegration.map(|p| p.resolution) } else { None },
            clip_planes: settings.clip_planes.len() as u32,
            crop: settings.integration_crop(&resources.volume).is_some(),
            empty_space_skipping,
            brick_size: resources.brick_grid().brick_size,
            bounded_depth: bounded_optical_depth(settings.world_step(&resources.volume)),
            transmittance: TransmittanceUpdate::Compensated,
            uber: false,
            unroll: ray_unroll(
                max_ray_segments(&resources.volume, settings),
                leap_iterations(resources, empty_space_skipping),
            ),
            volume_brick,
            streamed: resources.streamed(),
        }
    }

    /// True when the volume is bricked (an atlas and a page table instead of one image).
    pub fn bricked(&self) -> bool {
        self.volume_brick > 0
    }

    /// The same render with every feature compiled in but unused (run-time switches instead
    /// of specialization), for measuring what specialization saves.
    pub fn unspecialized(self) -> Self {
        Self { uber: true, ..self }
    }

    /// Features and whether each is on, in a fixed order.
    pub fn features(&self) -> Vec<(&'static str, bool)> {
        vec![
            ("emission-absorption", self.mode == ModeKind::EmissionAbsorption),
            ("maximum-intensity", self.mode == ModeKind::Maximum),
            ("minimum-intensity", self.mode == ModeKind::Minimum),
            ("average-intensity", self.mode == ModeKind::Average),
            ("additive", self.mode == ModeKind::Additive),
            ("isosurface", self.mode == ModeKind::Isosurface),
            ("shading", self.shading),
            ("gradients", self.needs_gradients()),
            ("gradient-opacity", self.gradient_opacity),
            ("pre-integration", self.preintegration.is_some()),
            ("clip-planes", self.clip_planes > 0),
            ("crop-box", self.crop),
            ("empty-space-skipping", self.empty_space_skipping),
            ("jitter", self.jitter),
            ("early-termination", self.early_termination),
            ("exponentials", self.mode == ModeKind::EmissionAbsorption),
            ("manual-trilinear", self.manual_trilinear),
            ("packed-volume", self.packed_volume),
            ("bricked-volume", self.bricked()),
            ("streamed-volume", self.streamed),
            ("perspective", self.perspective),
        ]
    }

    /// Names of the features that are on.
    pub fn features_on(&self) -> Vec<&'static str> {
        self.features().into_iter().filter(|(_, on)| *on).map(|(n, _)| n).collect()
    }

    /// True when samples where the transfer function gives zero extinction add exactly nothing
    /// (emission–absorption and additive, without pre-integration, whose segments straddle
    /// values): a streamed frame need not upload bricks that are empty with empty neighbours.
    pub fn empty_adds_nothing(&self) -> bool {
        matches!(self.mode, ModeKind::EmissionAbsorption | ModeKind::Additive) && self.preintegration.is_none()
    }

    /// True when gradient fetches run.
    pub fn needs_gradients(&self) -> bool {
        self.shading || self.gradient_opacity
    }

    /// The resources this plan needs and their bytes, for `--explain`.
    pub fn resources(&self, scene: &SceneResources, width: u32, height: u32) -> Vec<(String, u64)> {
        let (volume, lut_resolution) = (&scene.volume, scene.lut_resolution);
        let d = volume.dims();
        let voxel = volume.voxel_type().name();
        let mut list = match scene.bricks() {
            None => vec![(format!("volume image {}x{}x{} {voxel}", d[0], d[1], d[2]), volume.size_bytes())],
            Some(b) => {
                let [ax, ay, az] = b.atlas_dims();
                let [gx, gy, gz] = b.grid;
                vec![
                    (
                        format!("brick atlas {ax}x{ay}x{az} {voxel} ({} slots of {}^3)", b.slots, b.slot_side()),
                        b.atlas_bytes(),
                    ),
                    (format!("page table {gx}x{gy}x{gz} RGBA32I"), b.page_table_bytes()),
                ]
            }
        };
        if self.packed_volume {
            let (what, [x, y, z], bytes) = match scene.bricks() {
                None => ("volume", d, volume.size_bytes()),
                Some(b) => ("brick atlas", b.atlas_dims(), b.atlas_bytes()),
            };
            let read = if self.storage_volume.is_some() { ", storage image" } else { "" };
            list.push((format!("neighbour-packed {what} {x}x{y}x{z} {voxel} x4{read}"), bytes * 4));
        }
        list.extend([
            (format!("transfer-function table {lut_resolution} x RGBA32F"), lut_resolution as u64 * 16),
            (format!("result image {width}x{height} RGBA32F"), width as u64 * height as u64 * 16),
            (format!("sample counters {width}x{height} u32"), width as u64 * height as u64 * 4),
            ("render parameters (uniform)".into(), std::mem::size_of::<crate::render::params::RenderParams>() as u64),
            ("feature parameters (uniform)".into(), std::mem::size_of::<FeatureParams>() as u64),
        ]);
        if let Some(n) = self.preintegration {
            list.push((format!("pre-integration table {n}x{n} RGBA32F"), n as u64 * n as u64 * 16));
        }
        if self.streamed {
            // Outside the memory budget, which sizes the volume's images (the atlas).
            let per = crate::render::raycast::STORED_RAY_BYTES;
            list.push((
                format!("ray state {width}x{height} x {per} bytes (between chunks; not in the memory budget)"),
                width as u64 * height as u64 * per,
            ));
        }
        if self.empty_space_skipping {
            let b = self.brick_size;
            let g = [d[0].div_ceil(b), d[1].div_ceil(b), d[2].div_ceil(b)];
            list.push((
                format!("occupancy grid {}x{}x{} u8 ({b}^3-voxel bricks)", g[0], g[1], g[2]),
                g.iter().map(|&x| x as u64).product(),
            ));
        }
        list
    }

    /// A human-readable account of the plan (the ray caster's; the slice path has
    /// [`crate::render::SliceVariant::explain`]).
    pub fn explain(&self, scene: &SceneResources, width: u32, height: u32) -> String {
        let shader = crate::render::raycast::shader_for(self).0;
        format_explanation(
            "plan:",
            &self.features(),
            shader,
            &self.specialization(),
            &self.resources(scene, width, height),
            scene.bricks(),
        )
    }

    /// `(constant id, value)` pairs for the ray-casting pipeline.
    pub fn specialization(&self) -> Vec<(u32, u32)> {
        use crate::render::params::{feature_spec as f, spec as s};
        let generic = self.uber;
        vec![
            (s::PERSPECTIVE, self.perspective as u32),
            (s::MANUAL_TRILINEAR, self.manual_trilinear as u32),
            (s::PACKED_VOLUME, self.packed_volume as u32),
            (s::MANUAL_TF_FILTER, self.manual_tf_filter as u32),
            (s::EARLY_TERMINATION, (self.early_termination && !generic) as u32),
            (s::JITTER, (self.jitter && !generic) as u32),
            (s::TRANSMITTANCE_UPDATE, self.transmittance as u32),
            (f::MODE, self.mode as u32),
            (f::SHADING, (self.shading && !generic) as u32),
            (f::GRADIENT_OPACITY, (self.gradient_opacity && !generic) as u32),
            (f::CLIP_PLANE_COUNT, if generic { 0 } else { self.clip_planes }),
            (f::CROP, (self.crop && !generic) as u32),
            (f::UBER, generic as u32),
            (s::RAY_UNROLL, self.unroll),
            (s::BRICK_SIZE, self.brick_size),
            (s::BOUNDED_DEPTH, self.bounded_depth as u32),
            (s::VOLUME_BRICK, self.volume_brick.max(1)),
        ]
    }

    /// The feature block for a render under this plan.
    pub fn feature_params(
        &self,
        volume: &Volume,
        settings: &RenderSettings,
        table_range: (f64, f64),
        occupied_box: (glam::DVec3, glam::DVec3),
    ) -> FeatureParams {
        let mut p = FeatureParams::default();
        let (lo, hi) = occupied_box;
        p.occupied_min = [lo.x as f32, lo.y as f32, lo.z as f32, 0.0];
        p.occupied_max = [hi.x as f32, hi.y as f32, hi.z as f32, 0.0];
        // Normalised in f64: a normal's components may not survive the cast to f32 on their own
        // (validation has checked the normalised offset does). A plane validation would refuse
        // clips nothing rather than everything.
        for (slot, plane) in p.clip_planes.iter_mut().zip(&settings.clip_planes) {
            let unit = plane.unit().unwrap_or(crate::scene::ClipPlane { normal: glam::DVec3::X, offset: f64::MAX });
            let (n, d) = (unit.normal, unit.offset);
            *slot = [n.x as f32, n.y as f32, n.z as f32, d as f32];
        }
        if let Some(b) = &settings.integration_crop(volume) {
            p.crop_min = [b.min.x as f32, b.min.y as f32, b.min.z as f32, 0.0];
            p.crop_max = [b.max.x as f32, b.max.y as f32, b.max.z as f32, 0.0];
        }
        let shading = settings.shading.unwrap_or_default();
        p.light = match shading.light {
            Light::Headlight => [0.0, 0.0, 0.0, 1.0],
            Light::Directional { towards } => {
                // Normalised without overflow: validation refuses a direction this cannot scale.
                let t = crate::scene::unit_vector(towards).unwrap_or(glam::DVec3::Z);
                [t.x as f32, t.y as f32, t.z as f32, 0.0]
            }
        };
        p.shading = [shading.ambient as f32, shading.diffuse as f32, shading.specular as f32, shading.shininess as f32];
        let s = volume.spacing();
        p.gradient = [s[0] as f32, s[1] as f32, s[2] as f32, settings.gradient_opacity.unwrap_or(1.0) as f32];
        let iso = match settings.mode {
            CompositingMode::Isosurface { value } => value,
            _ => 0.0,
        };
        let (lo, hi) = table_range;
        let inv = if hi > lo { 1.0 / (hi - lo) } else { 0.0 };
        p.iso = [iso as f32, self.preintegration.unwrap_or(2) as f32, lo as f32, inv as f32];
        let mut flags = 0;
        for (on, bit) in [
            (self.shading, feature_flag::SHADING),
            (self.gradient_opacity, feature_flag::GRADIENT_OPACITY),
            (self.crop, feature_flag::CROP),
            (self.preintegration.is_some(), feature_flag::PREINTEGRATED),
            (self.early_termination, feature_flag::EARLY_TERMINATION),
            (self.jitter, feature_flag::JITTER),
            (self.empty_space_skipping, feature_flag::EMPTY_SPACE_SKIPPING),
        ] {
            if on {
                flags |= bit;
            }
        }
        p.flags = [flags, self.clip_planes, self.mode as u32, 0];
        p
    }
}

/// The text of an `explain`: features on and off, the pipeline with its specialization, and the
/// resources with their bytes. Shared by both paths so their accounts read alike.
pub(crate) fn format_explanation(
    title: &str,
    features: &[(&'static str, bool)],
    shader: &str,
    specialization: &[(u32, u32)],
    resources: &[(String, u64)],
    bricks: Option<&crate::render::bricks::BrickLayout>,
) -> String {
    let mut s = String::new();
    let _ = writeln!(s, "{title}");
    for (name, on) in features {
        let _ = writeln!(s, "  {:<20} {}", name, if *on { "on" } else { "off" });
    }
    let _ = writeln!(s, "pipeline: {shader} specialized as {specialization:?}");
    let _ = writeln!(s, "resources:");
    let mut total = 0;
    for (name, bytes) in resources {
        total += bytes;
        let _ = writeln!(s, "  {name:<44} {bytes:>12} bytes");
    }
    let _ = writeln!(s, "  {:<44} {total:>12} bytes", "total");
    if let Some(b) = bricks {
        let _ = writeln!(s, "bricks: {}", b.describe());
    }
    s
}
