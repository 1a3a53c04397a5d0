//! The one command recorder: every command the renderer records goes through a [`Recorder`],
//! which records it and, when a trace is asked for, describes it — the same call, so the trace
//! cannot drift from what was recorded. It also brackets passes with debug-utils labels (when
//! the instance has `VK_EXT_debug_utils`), so validation messages and capture tools name them.

use ash::vk;
use serde::Serialize;

use crate::vk::command::Access;
use crate::vk::context::GpuContext;
use crate::vk::image::color_range;

/// One side of a barrier, in words.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct AccessTrace {
    /// Stage mask, e.g. `COMPUTE_SHADER`.
    pub stage: String,
    /// Access mask, e.g. `SHADER_STORAGE_WRITE`.
    pub access: String,
}

impl From<Access> for AccessTrace {
    fn from(a: Access) -> Self {
        Self { stage: flags_name(format!("{:?}", a.stage)), access: flags_name(format!("{:?}", a.access)) }
    }
}

/// The purpose named by `VKDVR_DROP_BARRIER`, read once.
fn dropped_barrier() -> Option<&'static str> {
    static DROP: std::sync::OnceLock<Option<String>> = std::sync::OnceLock::new();
    DROP.get_or_init(|| std::env::var("VKDVR_DROP_BARRIER").ok().filter(|s| !s.is_empty())).as_deref()
}

/// A stage mask in words (`NONE` when empty).
pub fn stage_name(stage: vk::PipelineStageFlags2) -> String {
    flags_name(format!("{stage:?}"))
}

/// `NONE` for empty masks, `A | B` otherwise (ash's Debug output, tidied).
fn flags_name(debug: String) -> String {
    if debug.is_empty() || debug == "0" {
        "NONE".into()
    } else {
        debug
    }
}

/// One image memory barrier.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct ImageBarrierTrace {
    /// The image's name.
    pub image: String,
    /// Layout before.
    pub old_layout: String,
    /// Layout after.
    pub new_layout: String,
    /// What must finish (and be made available) first.
    pub src: AccessTrace,
    /// What waits (and sees it).
    pub dst: AccessTrace,
}

/// One buffer memory barrier (whole buffer).
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct BufferBarrierTrace {
    /// The buffer's name.
    pub buffer: String,
    /// What must finish first.
    pub src: AccessTrace,
    /// What waits.
    pub dst: AccessTrace,
}

/// One descriptor of a bound set.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct BindingTrace {
    /// Binding number in set 0.
    pub binding: u32,
    /// Descriptor type.
    pub kind: &'static str,
    /// The resource's name.
    pub resource: String,
}

/// One recorded command, with its arguments in readable form.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(tag = "command")]
pub enum TraceCommand {
    /// `vkCmdBeginDebugUtilsLabelEXT` (or just the label in the trace when the extension is
    /// missing): a pass begins.
    BeginPass {
        /// Pass name.
        name: String,
    },
    /// The pass ends.
    EndPass,
    /// `vkCmdPipelineBarrier2`.
    PipelineBarrier2 {
        /// Why this barrier exists (a key of `docs/one-frame.md`'s annotations).
        purpose: &'static str,
        /// Left out by `VKDVR_DROP_BARRIER` (the experiment of `docs/one-frame.md`).
        #[serde(skip_serializing_if = "std::ops::Not::not")]
        dropped: bool,
        /// Image barriers.
        images: Vec<ImageBarrierTrace>,
        /// Buffer barriers.
        buffers: Vec<BufferBarrierTrace>,
    },
    /// `vkCmdBindPipeline` (compute).
    BindPipeline {
        /// The shader build.
        pipeline: String,
        /// `(constant id, value)` specialization constants.
        specialization: Vec<(u32, u32)>,
    },
    /// `vkCmdBindDescriptorSets`: set 0 with what each binding points at.
    BindDescriptorSet {
        /// The bindings.
        bindings: Vec<BindingTrace>,
    },
    /// `vkCmdPushConstants`.
    PushConstants {
        /// Bytes pushed.
        bytes: usize,
    },
    /// `vkCmdDispatch`.
    Dispatch {
        /// Work groups per axis.
        groups: [u32; 3],
        /// Invocations (groups × local size).
        invocations: u64,
    },
    /// `vkCmdClearColorImage`.
    ClearColorImage {
        /// The image.
        image: String,
        /// The colour.
        color: [f32; 4],
    },
    /// `vkCmdFillBuffer`.
    FillBuffer {
        /// The buffer.
        buffer: String,
        /// Bytes filled.
        bytes: u64,
        /// The 32-bit word.
        value: u32,
    },
    /// `vkCmdCopyBufferToImage`.
    CopyBufferToImage {
        /// Source.
        buffer: String,
        /// Destination.
        image: String,
        /// Bytes moved.
        bytes: u64,
    },
    /// `vkCmdCopyImageToBuffer`.
    CopyImageToBuffer {
        /// Source.
        image: String,
        /// Destination.
        buffer: String,
        /// Bytes moved.
        bytes: u64,
    },
    /// `vkCmdCopyBuffer`.
    CopyBuffer {
        /// Source.
        src: String,
        /// Destination.
        dst: String,
        /// Bytes moved.
        bytes: u64,
    },
    /// `vkCmdBlitImage2`.
    BlitImage2 {
        /// Source image.
        src: String,
        /// Destination image.
        dst: String,
        /// Source size.
        src_extent: [u32; 2],
        /// Destination size.
        dst_extent: [u32; 2],
        /// NEAREST or LINEAR.
        filter: String,
    },
    /// `vkCmdResetQueryPool`.
    ResetQueryPool {
        /// Queries reset.
        count: u32,
    },
    /// `vkCmdWriteTimestamp2`.
    WriteTimestamp2 {
        /// Query index.
        query: u32,
        /// The stage it waits for.
        stage: String,
    },
}

/// A submission made outside a frame's command buffer while preparing it (an upload, a table
/// build), for the frame's trace.
#[derive(Debug, Clone, Serialize)]
pub struct SetupWork {
    /// What it made.
    pub what: String,
    /// Its commands.
    pub commands: Vec<TraceCommand>,
    /// Its GPU time (timestamps around it).
    pub gpu_ns: Option<u64>,
    /// Host time from recording to the fence, including host-side copies into mapped memory.
    pub wall_ns: u64,
}

/// Records commands into one command buffer and, when tracing, describes each.
pub struct Recorder<'a> {
    ctx: &'a GpuContext,
    cmd: vk::CommandBuffer,
    trace: Option<Vec<TraceCommand>>,
}

impl<'a> Recorder<'a> {
    /// A recorder for `cmd` (recording), tracing when `trace`.
    pub(crate) fn new(ctx: &'a GpuContext, cmd: vk::CommandBuffer, trace: bool) -> Self {
        Self { ctx, cmd, trace: trace.then(Vec::new) }
    }

    /// The command buffer.
    pub fn command_buffer(&self) -> vk::CommandBuffer {
        self.cmd
    }

    pub(crate) fn device(&self) -> &ash::Device {
        &self.ctx.device
    }

    /// True when commands are being described.
    pub fn tracing(&self) -> bool {
        self.trace.is_some()
    }

    /// The commands described so far (empty when not tracing).
    pub fn take_trace(&mut self) -> Vec<TraceCommand> {
        self.trace.as_mut().map(std::mem::take).unwrap_or_default()
    }

    /// Adds a description (only when tracing; `describe` is not called otherwise).
    pub(crate) fn describe(&mut self, describe: impl FnOnce(&GpuContext) -> TraceCommand) {
        if let Some(trace) = &mut self.trace {
            trace.push(describe(self.ctx));
        }
    }

    /// The name an object was created with.
    pub(crate) fn name_of(&self, handle: impl vk::Handle) -> String {
        self.ctx.object_name(handle.as_raw())
    }

    /// Begins a labelled pass.
    pub fn begin_pass(&mut self, name: &str) {
        if let Some(debug) = self.ctx.debug_utils() {
            let label = std::ffi::CString::new(name).unwrap_or_default();
            let info = vk::DebugUtilsLabelEXT::default().label_name(&label);
            // SAFETY: cmd is recording; the label lives until the call returns.
            unsafe { debug.cmd_begin_debug_utils_label(self.cmd, &info) };
        }
        self.describe(|_| TraceCommand::BeginPass { name: name.into() });
    }

    /// Ends the pass begun last.
    pub fn end_pass(&mut self) {
        if let Some(debug) = self.ctx.debug_utils() {
            // SAFETY: cmd is recording, inside a label begun by `begin_pass`.
            unsafe { debug.cmd_end_debug_utils_label(self.cmd) };
        }
        self.describe(|_| TraceCommand::EndPass);
    }

    /// Records one `vkCmdPipelineBarrier2` with these image barriers (whole colour images:
    /// `(image, old layout, new layout, src, dst)`) and whole-buffer barriers.
    ///
    /// `VKDVR_DROP_BARRIER=<purpose>` leaves the barriers of that purpose out (they are still
    /// traced, marked dropped): an experiment for `docs/one-frame.md`, to see what validation
    /// and synchronization validation say without them. Never set it otherwise.
    pub fn barrier(
        &mut self,
        purpose: &'static str,
        images: &[(vk::Image, vk::ImageLayout, vk::ImageLayout, Access, Access)],
        buffers: &[(vk::Buffer, Access, Access)],
    ) {
        let image_barriers: Vec<_> = images
            .iter()
            .map(|&(image, old, new, src, dst)| {
                vk::ImageMemoryBarrier2::default()
                    .src_stage_mask(src.stage)
                    .src_access_mask(src.access)
                    .dst_stage_mask(dst.stage)
                    .dst_access_mask(dst.access)
                    .old_layout(old)
                    .new_layout(new)
                    .src_queue_family_index(vk::QUEUE_FAMILY_IGNORED)
                    .dst_queue_family_index(vk::QUEUE_FAMILY_IGNORED)
                    .image(image)
                    .subresource_range(color_range())
            })
            .collect();
        let buffer_barriers: Vec<_> = buffers
            .iter()
            .map(|&(buffer, src, dst)| {
                vk::BufferMemoryBarrier2::default()
                    .src_stage_mask(src.stage)
                    .src_access_mask(src.access)
                    .dst_stage_mask(dst.stage)
                    .dst_access_mask(dst.access)
                    .src_queue_family_index(vk::QUEUE_FAMILY_IGNORED)
                    .dst_queue_family_index(vk::QUEUE_FAMILY_IGNORED)
                    .buffer(buffer)
                    .offset(0)
                    .size(vk::WHOLE_SIZE)
            })
            .collect();
        let dependency = vk::DependencyInfo::default()
            .image_memory_barriers(&image_barriers)
            .buffer_memory_barriers(&buffer_barriers);
        let dropped = dropped_barrier().is_some_and(|d| d == purpose);
        if dropped {
            log::warn!("VKDVR_DROP_BARRIER: left out the barrier `{purpose}`");
        } else {
            // SAFETY: cmd is recording; the images and buffers are valid on this device.
            unsafe { self.ctx.device.cmd_pipeline_barrier2(self.cmd, &dependency) };
        }
        self.describe(|ctx| TraceCommand::PipelineBarrier2 {
            dropped,
            purpose,
            images: images
                .iter()
                .map(|&(image, old, new, src, dst)| ImageBarrierTrace {
                    image: ctx.object_name(vk::Handle::as_raw(image)),
                    old_layout: format!("{old:?}"),
                    new_layout: format!("{new:?}"),
                    src: src.into(),
                    dst: dst.into(),
                })
                .collect(),
            buffers: buffers
                .iter()
                .map(|&(buffer, src, dst)| BufferBarrierTrace {
                    buffer: ctx.object_name(vk::Handle::as_raw(buffer)),
                    src: src.into(),
                    dst: dst.into(),
                })
                .collect(),
        });
    }

    /// `vkCmdCopyBufferToImage` of a whole colour image (in TRANSFER_DST_OPTIMAL) from the start
    /// of `buffer`.
    pub fn copy_buffer_to_image(&mut self, buffer: vk::Buffer, image: vk::Image, extent: vk::Extent3D, bytes: u64) {
        self.copy_buffer_to_image_regions(buffer, image, &[whole_image_region(extent)], bytes);
    }

    /// `vkCmdCopyBufferToImage` of `regions` (mip 0, layer 0 of a colour image in
    /// TRANSFER_DST_OPTIMAL), `bytes` in all: a streamed volume's bricks into their atlas slots.
    pub fn copy_buffer_to_image_regions(
        &mut self,
        buffer: vk::Buffer,
        image: vk::Image,
        regions: &[vk::BufferImageCopy],
        bytes: u64,
    ) {
        // SAFETY: cmd is recording; the caller sized the buffer and the regions to both.
        unsafe {
            self.ctx.device.cmd_copy_buffer_to_image(
                self.cmd,
                buffer,
                image,
                vk::ImageLayout::TRANSFER_DST_OPTIMAL,
                regions,
            )
        };
        self.describe(|ctx| TraceCommand::CopyBufferToImage {
            buffer: ctx.object_name(vk::Handle::as_raw(buffer)),
            image: ctx.object_name(vk::Handle::as_raw(image)),
            bytes,
        });
    }

    /// `vkCmdCopyImageToBuffer` of a whole colour image (in TRANSFER_SRC_OPTIMAL) to the start
    /// of `buffer`.
    pub fn copy_image_to_buffer(&mut self, image: vk::Image, buffer: vk::Buffer, extent: vk::Extent3D, bytes: u64) {
        let region = whole_image_region(extent);
        // SAFETY: cmd is recording; the region fits both (the caller sized the buffer).
        unsafe {
            self.ctx.device.cmd_copy_image_to_buffer(
                self.cmd,
                image,
                vk::ImageLayout::TRANSFER_SRC_OPTIMAL,
                buffer,
                &[region],
            )
        };
        self.describe(|ctx| TraceCommand::CopyImageToBuffer {
            image: ctx.object_name(vk::Handle::as_raw(image)),
            buffer: ctx.object_name(vk::Handle::as_raw(buffer)),
            bytes,
        });
    }

    /// `vkCmdCopyBuffer` of the first `bytes` bytes.
    pub fn copy_buffer(&mut self, src: vk::Buffer, dst: vk::Buffer, bytes: u64) {
        let region = vk::BufferCopy { src_offset: 0, dst_offset: 0, size: bytes };
        // SAFETY: cmd is recording; both buffers hold `bytes` bytes (the caller's contract).
        unsafe { self.ctx.device.cmd_copy_buffer(self.cmd, src, dst, &[region]) };
        self.describe(|ctx| TraceCommand::CopyBuffer {
            src: ctx.object_name(vk::Handle::as_raw(src)),
            dst: ctx.object_name(vk::Handle::as_raw(dst)),
            bytes,
        });
    }
}

/// The region of a whole colour image (mip 0, layer 0) for buffer copies.
fn whole_image_region(extent: vk::Extent3D) -> vk::BufferImageCopy {
    vk::BufferImageCopy::default()
        .image_subresource(vk::ImageSubresourceLayers {
            aspect_mask: vk::ImageAspectFlags::COLOR,
            mip_level: 0,
            base_array_layer: 0,
            layer_count: 1,
        })
        .image_extent(extent)
}
