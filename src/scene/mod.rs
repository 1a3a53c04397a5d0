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

pub use camera::{intersect_box, Camera, CameraFrame, Projection, Ray};
pub use file::{Scene, SceneFrame};
pub use placement::{Placement, Space};
pub use settings::{
    BoxConvention, ClipPlane, CompositingMode, CropBox, Filtering, Light, Preintegration, RenderSettings, Shading,
    StepSize,
};
pub use transfer_function::{ControlPoint, Interpolation, TransferFunction};
pub use volume::{Volume, VoxelData, VoxelType};
