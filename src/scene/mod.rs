//! The scene model: volumes, transfer functions, cameras and settings. No Vulkan here.

pub mod builtin;
pub mod camera;
pub mod loaders;
pub mod presets;
pub mod settings;
pub mod transfer_function;
pub mod volume;

pub use camera::{intersect_box, Camera, CameraFrame, Projection, Ray};
pub use settings::{Filtering, RenderSettings, StepSize};
pub use transfer_function::{ControlPoint, Interpolation, TransferFunction};
pub use volume::{Volume, VoxelData, VoxelType};
