//! The scene model: volumes, transfer functions, cameras and settings. No Vulkan here.

pub mod builtin;
pub mod camera;
pub mod file;
pub mod loaders;
pub mod placement;
pub mod presets;
pub mod settings;
pub mod sources;
pub mod transfer_function;
pub mod volume;

/// Whether `x` is still finite as the f32 the shaders read: a value finite in f64 but beyond
/// `f32::MAX` (3.4e38) becomes an infinity on the GPU and a silently wrong image.
pub(crate) fn fits_f32(x: f64) -> bool {
    (x as f32).is_finite()
}

/// `v` scaled to unit length in f64, without overflow or underflow in the squared length
/// (scaled by its largest component first); `None` for a zero or non-finite vector.
pub(crate) fn unit_vector(v: glam::DVec3) -> Option<glam::DVec3> {
    let m = v.abs().max_element();
    if !(m.is_finite() && m > 0.0) {
        return None;
    }
    let n = v / m;
    Some(n / n.length())
}

pub use camera::{intersect_box, Camera, CameraFrame, Projection, Ray};
pub use file::{Scene, SceneFrame};
pub use placement::{Placement, Space};
pub use settings::{
    BoxConvention, ClipPlane, CompositingMode, CropBox, Filtering, Light, Preintegration, RenderSettings, Shading,
    StepSize,
};
pub use transfer_function::{ControlPoint, Interpolation, TransferFunction};
pub use volume::{Volume, VoxelData, VoxelType};
