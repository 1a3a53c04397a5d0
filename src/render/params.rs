//! Host mirrors of `shaders/common.glsl`: the uniform block, binding numbers, specialization
//! constant ids. Change both sides together.

use glam::DVec3;

use crate::error::Result;
use crate::scene::{Camera, RenderSettings, TransferFunction, Volume};

/// `WORKGROUP_SIZE_X` / `_Y` of common.glsl.
pub const WORKGROUP_SIZE: [u32; 2] = [8, 8];

/// Binding numbers of descriptor set 0 (common.glsl `BINDING_*`).
pub mod binding {
    /// `sampler3D volume_texture`.
    pub const VOLUME: u32 = 0;
    /// `sampler1D transfer_function`.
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
    pub const ACCUMULATOR_DEPTH: u32 = 6;
}

/// Specialization constant ids (common.glsl `SPEC_*`).
pub mod spec {
    /// `PERSPECTIVE`.
    pub const PERSPECTIVE: u32 = 0;
    /// `MANUAL_TRILINEAR`.
    pub const MANUAL_TRILINEAR: u32 = 1;
    /// `MANUAL_TF_FILTER`.
    pub const MANUAL_TF_FILTER: u32 = 2;
    /// `EARLY_TERMINATION`.
    pub const EARLY_TERMINATION: u32 = 3;
    /// `JITTER`.
    pub const JITTER: u32 = 4;
    /// `BACK_TO_FRONT` (slice path).
    pub const BACK_TO_FRONT: u32 = 5;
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
}

const _: () = assert!(std::mem::size_of::<RenderParams>() == 11 * 16);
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
    })
}
