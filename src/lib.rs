//! vkdvr: a Vulkan-native direct volume renderer.
//!
//! Two rendering paths on compute pipelines share one 3D volume image, one 1D
//! transfer-function image and one optical model (emission–absorption, front to back, with
//! exponential opacity corrected for the actual sample spacing):
//!
//! - image order: [`RenderPath::RayCast`], one invocation per pixel marching its ray;
//! - object order: [`RenderPath::Slices`], slabs of slices composited into an accumulation
//!   image dispatch after dispatch.
//!
//! One [`Renderer`] runs both. It renders headless on its own device and reads the image back
//! ([`Renderer::render`]), or records a frame into a host application's command buffer and
//! image on the host's own device ([`Renderer::record`], [`vk::GpuContext::adopt`]; the README's
//! "Embedding" section states the synchronization contract).
//!
//! ```no_run
//! use vkdvr::render::{RenderPath, Renderer, SceneResources};
//! use vkdvr::scene::Scene;
//! use vkdvr::vk::{ContextOptions, GpuContext};
//!
//! # fn main() -> vkdvr::Result<()> {
//! let ctx = GpuContext::new(&ContextOptions::default())?;
//! let scene = Scene::demo()?;
//! let resources = SceneResources::new(&ctx, &scene.volume, &scene.transfer_function, 4096)?;
//! let mut renderer = Renderer::new(&ctx)?;
//! for path in [RenderPath::RayCast, RenderPath::slices()] {
//!     let out = renderer.render(&path, &resources, &scene.camera, &scene.settings, 256, 256)?;
//!     println!("{}: {:?} ns, {} samples", path.name(), out.gpu_ns, out.samples);
//!     out.save(std::path::Path::new(&format!("demo-{}.png", path.name())))?;
//! }
//! # Ok(())
//! # }
//! ```
//!
//! # Features
//!
//! `cli` (default): the command line's crates (clap, indicatif, env_logger, anyhow) and `plots`
//! (plotters, for the study's two PNG plots). `cargo build --lib --no-default-features` builds
//! the renderer alone.
//!
//! # Unsafe policy
//!
//! Raw Vulkan lives only in [`vk`]. Vulkan calls are `unsafe`; each `unsafe` block upholds the
//! valid-usage rules of the calls in it (handles alive and from the same device, structures
//! fully initialised, host access after the fence that guards it), and the test suite runs
//! every path with the Khronos validation layer, failing on any message.

#![warn(missing_docs)]

mod cache_file;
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
