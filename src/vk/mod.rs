//! The only module tree with raw Vulkan (ash). Everything above speaks in images, buffers,
//! pipelines and barriers.
//!
//! Ownership: every object holds an `Arc<GpuContext>` and destroys its handles in `Drop`, so
//! the device outlives all of them; the context waits for idle before destroying the device.

pub mod buffer;
pub mod command;
pub mod context;
pub mod frame;
pub mod image;
pub mod memory;
pub mod pipeline;
pub mod query;
pub mod record;
#[cfg(feature = "present")]
pub mod surface;
#[cfg(feature = "present")]
pub mod swapchain;
pub mod transfer;

pub use ash::vk as raw;
pub use buffer::Buffer;
pub use command::{
    buffer_barrier, clear_color_image, fill_buffer, group_count, image_barrier, storage_barrier, Access,
};
pub use context::{
    list_devices, ContextOptions, DeviceInfo, DeviceReport, GpuContext, HostVulkan, TransferMode, Validation,
};
pub use frame::{FrameCommands, ImageFit, ImageState, TargetImage};
pub use image::{Image, ImageDesc, Sampler};
pub use memory::MemoryLocation;
pub use pipeline::{BindingKind, ComputePipeline, Descriptor};
pub use query::TimestampQueries;
pub use record::{Recorder, TraceCommand};

/// The SPIR-V of every shader, embedded at build time.
pub mod shaders {
    include!(concat!(env!("OUT_DIR"), "/shaders.rs"));
}
