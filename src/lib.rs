//! vkdvr: a Vulkan-native direct volume renderer.
//!
//! Two rendering paths on compute pipelines share one 3D volume image, one 1D
//! transfer-function image and one optical model (emission–absorption, front to back, with
//! exponential opacity corrected for the actual sample spacing):
//!
//! - image order: [`render::RayCaster`], one invocation per pixel marching its ray;
//! - object order: [`render::SliceCompositor`], slabs of slices composited into an accumulation
//!   image dispatch after dispatch.
//!
//! # Unsafe policy
//!
//! Raw Vulkan lives only in [`vk`]. Vulkan calls are `unsafe`; each `unsafe` block upholds the
//! valid-usage rules of the calls in it (handles alive and from the same device, structures
//! fully initialised, host access after the fence that guards it), and the test suite runs
//! every path with the Khronos validation layer, failing on any message.

#![warn(missing_docs)]

pub mod error;
pub mod reference;
pub mod render;
pub mod scene;
pub mod stress;
pub mod study;
pub mod vk;

pub use error::{Error, Result};
pub use render::{Frame, RenderPath, Renderer, SceneResources};

/// The ash the renderer was built against: hosts that embed it use the same Vulkan bindings.
pub use ash;
/// The glam the renderer's cameras and boxes are written in.
pub use glam;
