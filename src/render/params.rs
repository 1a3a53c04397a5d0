//! Host mirrors of `shaders/common.glsl`: the uniform block, binding numbers, specialization
//! constant ids. Change both sides together.

use glam::DVec3;

use crate::error::Result;
use crate::scene::{Camera, RenderSettings, TransferFunction, Volume};

/// `WORKGROUP_SIZE_X` / `_Y` of common.glsl.
pub const WORKGROUP_SIZE: [u32; 2] = [8, 8];

/// The most workgroup rows a dispatch may have: common.glsl's `spread_tile_row` permutes them
/// over the tile rows in 13 unrolled levels (65536 pixels, beyond any device's largest image,
/// which the target's creation checks first).
pub const MAX_WORKGROUP_ROWS: u32 = 1 << 13;

/// Binding numbers of descriptor set 0 (common.glsl `BINDING_*`).
pub mod binding {
    /// `sampler3D volume_texture`.
    pub const VOLUME: u32 = 0;
    /// `transfer_function`: an `image1D` in the ray caster, a `sampler1D` in the slices
    /// (common.glsl `TRANSFER_FUNCTION_SAMPLED`), the same image in GENERAL.
    pub const TRANSFER_FUNCTION: u32 = 1;
    /// `image2D result_image`.
    pub const RESULT: u32 = 2;
    /// `uniform ParamsBlock`.
    pub const PARAMS: u32 = 3;
    /// `buffer SampleCounts`.
    pub const SAMPLE_COUNTS: u32 = 4;
    /// The slice path's accumulation image.
    pub const ACCUMULATOR: u32 = 5;
    /// The slice path's Kahan compensation of the optical depth (RGBA32F accumulator only).
    pub const ACCUMULATOR_DEPTH: u32 = 8;
    /// `iimage3D page_table` of a bricked volume (render/bricks.rs), a storage image.
    pub const PAGE_TABLE: u32 = 10;
    /// `buffer RayStates`: a streamed ray caster's rays between its dispatches (raycast.comp).
    pub const RAY_STATE: u32 = 11;
    /// `buffer SlabRanges`: the slabs each pixel composites, with empty-space skipping
    /// (slice.glsl).
    pub const SLAB_RANGES: u32 = 12;
}

/// The bindings both paths' shaders have (common.glsl), with the optional pre-integration
/// table and page table; each path adds its own (the occupancy grid; the accumulators).
/// `storage_volume`: the volume is the packed copy as a storage image (the `_storage` builds);
/// `sampled_transfer_function`: the table is read through a sampler (the slices) instead of as a
/// storage image (the ray caster).
pub fn shared_bindings(
    preintegrated: bool,
    bricked: bool,
    storage_volume: bool,
    sampled_transfer_function: bool,
) -> Vec<(u32, crate::vk::BindingKind)> {
    use crate::vk::BindingKind;
    let volume = if storage_volume { BindingKind::StorageImage } else { BindingKind::SampledImage };
    let table = if sampled_transfer_function { BindingKind::SampledImage } else { BindingKind::StorageImage };
    let mut b = vec![
        (binding::VOLUME, volume),
        (binding::TRANSFER_FUNCTION, table),
        (binding::RESULT, BindingKind::StorageImage),
        (binding::PARAMS, BindingKind::UniformBuffer),
        (binding::SAMPLE_COUNTS, BindingKind::StorageBuffer),
        (feature_binding::FEATURE_PARAMS, BindingKind::UniformBuffer),
    ];
    if preintegrated {
        b.push((feature_binding::PREINTEGRATION_TABLE, BindingKind::SampledImage));
    }
    if bricked {
        b.push((binding::PAGE_TABLE, BindingKind::StorageImage));
    }
    b
}

/// Specialization constant ids (common.glsl `SPEC_*`).
pub mod spec {
    /// `PERSPECTIVE`.
    pub const PERSPECTIVE: u32 = 0;
    /// `MANUAL_TRILINEAR`.
    pub const MANUAL_TRILINEAR: u32 = 1;
    /// `MANUAL_TF_FILTER` (slices only: the ray caster always lerps in f32).
    pub const MANUAL_TF_FILTER: u32 = 2;
    /// `EARLY_TERMINATION`.
    pub const EARLY_TERMINATION: u32 = 3;
    /// `JITTER`.
    pub const JITTER: u32 = 4;
    /// `TRANSMITTANCE_UPDATE`.
    pub const TRANSMITTANCE_UPDATE: u32 = 5;
    /// `RAY_UNROLL` (raycast.comp): segments per iteration of the ray loop.
    pub const RAY_UNROLL: u32 = 13;
    /// `PACKED_VOLUME`: the volume binding holds the neighbour-packed copy.
    pub const PACKED_VOLUME: u32 = 15;
    /// `BOUNDED_DEPTH` (raycast.comp): `σ · len` cannot overflow at this step.
    pub const BOUNDED_DEPTH: u32 = 16;
    /// `BRICK_SIZE` (raycast.comp): voxels per side of a skipping brick.
    pub const BRICK_SIZE: u32 = 14;
    /// `VOLUME_BRICK` (common.glsl): voxels per side of a bricked volume's bricks.
    pub const VOLUME_BRICK: u32 = 17;
    /// `BACK_TO_FRONT` (slice path).
    pub const BACK_TO_FRONT: u32 = 12;
}

/// How transmittance is updated after each segment (common.glsl `TRANSMITTANCE_*`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub enum TransmittanceUpdate {
    /// `T = exp(−τ)` with τ summed by Kahan compensation: about 7 digits at any sample count.
    #[default]
    Compensated = 0,
    /// `T ← T (1 − α)`: loses digits with many small steps (NUMERICS.md). Only for showing
    /// the bad case.
    Product = 1,
}

/// The `RenderParams` uniform block (std140; every member a 16-byte vector, so `#[repr(C)]`
/// has the same layout).
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct RenderParams {
    /// xyz: eye; w: near distance.
    pub eye: [f32; 4],
    /// xyz: unit view direction.
    pub forward: [f32; 4],
    /// xyz: right × half image width.
    pub right: [f32; 4],
    /// xyz: up × half image height.
    pub up: [f32; 4],
    /// xyz: box min; w: world step.
    pub box_min: [f32; 4],
    /// xyz: box max; w: early-termination threshold.
    pub box_max: [f32; 4],
    /// xyz: 1 / box extent.
    pub inv_extent: [f32; 4],
    /// rgb: background.
    pub background: [f32; 4],
    /// data = texel · x + y; LUT coordinate = (data − z) · w.
    pub value_map: [f32; 4],
    /// width, height, jitter seed, LUT entries.
    pub image: [u32; 4],
    /// Voxels per axis.
    pub volume_dims: [i32; 4],
    /// The ray caster's dispatched pixels: x0, y0 (the first), x1, y1 (one past the last). The
    /// pixels outside are cleared to what a ray that misses gives ([`crate::render::plan`]'s
    /// `ray_cast_rect`); the whole image by default.
    pub pixel_rect: [u32; 4],
}

const _: () = assert!(std::mem::size_of::<RenderParams>() == 12 * 16);
const _: () = assert!(std::mem::align_of::<RenderParams>() == 4);

impl RenderParams {
    /// The bytes of the block.
    pub fn as_bytes(&self) -> &[u8] {
        // SAFETY: RenderParams is repr(C), made only of 4-byte scalars with no padding (the
        // size assert above), so every byte is initialised.
        unsafe { std::slice::from_raw_parts(self as *const Self as *const u8, std::mem::size_of::<Self>()) }
    }
}

fn v4(v: DVec3, w: f64) -> [f32; 4] {
    [v.x as f32, v.y as f32, v.z as f32, w as f32]
}

/// Checks that the GPU can map data values to the table in f32: `(value − lo) · scale` needs
/// `lo` finite and `scale = 1 / (hi − lo)` a normal f32. A domain narrower than ~3e-39 (1/width
/// overflows) or wider than ~3e38 (1/width is denormal, which devices may flush to 0) cannot be
/// mapped, and would render every sample at one table entry or as NaN.
fn check_table_mapping(lo: f64, hi: f64, scale: f64) -> Result<()> {
    let scale32 = scale as f32;
    let normal = scale == 0.0 || (scale32.is_finite() && scale32 >= f32::MIN_POSITIVE);
    if !((lo as f32).is_finite() && (hi as f32).is_finite() && normal) {
        return Err(crate::error::Error::InvalidTransferFunction(format!(
            "the domain [{lo:e}, {hi:e}] cannot be mapped to the lookup table in f32 on the GPU (1 / width = {scale:e} \
             is not a normal f32, or an end is not finite in f32); rescale the data"
        )));
    }
    Ok(())
}

/// Builds the uniform block for one render.
pub fn render_params(
    volume: &Volume,
    tf: &TransferFunction,
    lut_resolution: u32,
    camera: &Camera,
    settings: &RenderSettings,
    width: u32,
    height: u32,
) -> Result<RenderParams> {
    let frame = camera.frame()?;
    let (half_w, half_h) = camera.half_extents(width, height);
    let (box_min, box_max) = volume.world_box();
    let mapping = volume.voxel_type().texel_mapping();
    let (lut_lo, lut_hi) = tf.domain();
    let lut_scale = if lut_hi > lut_lo { 1.0 / (lut_hi - lut_lo) } else { 0.0 };
    check_table_mapping(lut_lo, lut_hi, lut_scale)?;
    let dims = volume.dims();
    let bg = settings.background;
    Ok(RenderParams {
        eye: v4(camera.eye, camera.near),
        forward: v4(frame.forward, 0.0),
        right: v4(frame.right * half_w, 0.0),
        up: v4(frame.up * half_h, 0.0),
        box_min: v4(box_min, settings.world_step(volume)),
        box_max: v4(box_max, settings.early_termination.unwrap_or(0.0)),
        inv_extent: v4(DVec3::ONE / volume.extent(), 0.0),
        background: [bg[0] as f32, bg[1] as f32, bg[2] as f32, 1.0],
        value_map: [mapping.scale as f32, mapping.offset as f32, lut_lo as f32, lut_scale as f32],
        image: [width, height, settings.jitter_seed.unwrap_or(0), lut_resolution],
        volume_dims: [dims[0] as i32, dims[1] as i32, dims[2] as i32, 0],
        pixel_rect: [0, 0, width, height],
    })
}

/// Binding numbers of shaders/features.glsl.
pub mod feature_binding {
    /// `uniform FeatureBlock`.
    pub const FEATURE_PARAMS: u32 = 6;
    /// `sampler2D preintegration_table` (PREINTEGRATED builds only).
    pub const PREINTEGRATION_TABLE: u32 = 7;
    /// `usampler3D occupancy_grid` (EMPTY_SPACE_SKIPPING builds only).
    pub const OCCUPANCY: u32 = 9;
}

/// Specialization constant ids of shaders/features.glsl.
pub mod feature_spec {
    /// `MODE`.
    pub const MODE: u32 = 6;
    /// `SHADING`.
    pub const SHADING: u32 = 7;
    /// `GRADIENT_OPACITY`.
    pub const GRADIENT_OPACITY: u32 = 8;
    /// `CLIP_PLANE_COUNT`.
    pub const CLIP_PLANE_COUNT: u32 = 9;
    /// `CROP`.
    pub const CROP: u32 = 10;
    /// `UBER`.
    pub const UBER: u32 = 11;
}

/// `FLAG_*` bits of `FeatureParams::flags[0]` (read only by the UBER pipeline).
pub mod feature_flag {
    /// Shading on.
    pub const SHADING: u32 = 1;
    /// Gradient-opacity modulation on.
    pub const GRADIENT_OPACITY: u32 = 2;
    /// Crop box on.
    pub const CROP: u32 = 4;
    /// Pre-integration on.
    pub const PREINTEGRATED: u32 = 8;
    /// Early termination on.
    pub const EARLY_TERMINATION: u32 = 16;
    /// Jitter on.
    pub const JITTER: u32 = 32;
    /// Empty-space skipping on.
    pub const EMPTY_SPACE_SKIPPING: u32 = 64;
}

/// The `FeatureParams` uniform block of shaders/features.glsl (std140, all 16-byte vectors).
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct FeatureParams {
    /// xyz: normal, w: offset; kept where `n · p <= w`.
    pub clip_planes: [[f32; 4]; 6],
    /// Crop box min.
    pub crop_min: [f32; 4],
    /// Crop box max.
    pub crop_max: [f32; 4],
    /// xyz: direction towards the light; w: 1 for a headlight.
    pub light: [f32; 4],
    /// ambient, diffuse, specular, shininess.
    pub shading: [f32; 4],
    /// xyz: central-difference step per axis; w: gradient-opacity reference.
    pub gradient: [f32; 4],
    /// x: iso value; y: pre-integration entries; z: table value min; w: 1 / range.
    pub iso: [f32; 4],
    /// UBER only: x: flags, y: clip-plane count, z: mode.
    pub flags: [u32; 4],
    /// Skipping: the world box of the occupied bricks (xyz), where both paths' walks start.
    pub occupied_min: [f32; 4],
    /// Its max corner; below `occupied_min` on some axis when no brick is occupied.
    pub occupied_max: [f32; 4],
}

const _: () = assert!(std::mem::size_of::<FeatureParams>() == 15 * 16);

impl FeatureParams {
    /// The bytes of the block.
    pub fn as_bytes(&self) -> &[u8] {
        // SAFETY: repr(C), 4-byte scalars only, no padding (size assert above).
        unsafe { std::slice::from_raw_parts(self as *const Self as *const u8, std::mem::size_of::<Self>()) }
    }
}
