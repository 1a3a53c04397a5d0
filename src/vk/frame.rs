//! Frames recorded into a host application's command buffer and written into its image.
//!
//! The renderer renders into its own RGBA32F storage image and ends the frame with one
//! `vkCmdBlitImage` into the host's image, which converts to the host's format (UNORM, sRGB
//! with its encoding, half or full float) and, where asked, scales. The host's image is
//! described by a [`TargetImage`]: its layout and last access before the frame, and the layout
//! and next access after it, which become the first and last barriers of the frame.

use std::sync::Arc;

use ash::vk;

use crate::error::{Error, Result, VkContext};
use crate::vk::context::GpuContext;
use crate::vk::image::format_features;
use crate::vk::record::{Recorder, TraceCommand};
use crate::vk::Access;

/// A command buffer a frame is recorded into, with whether it is recording: Vulkan cannot be
/// asked, so the wrapper keeps track, and a frame recorded into a buffer that is not
/// recording is refused with [`Error::InvalidFrameTarget`] instead of being undefined
/// behaviour.
#[derive(Debug)]
pub struct FrameCommands {
    cmd: vk::CommandBuffer,
    recording: bool,
}

impl FrameCommands {
    /// Begins `cmd` (one-time submit) for a frame. `cmd` must come from a pool of the
    /// context's queue family and be in the initial state (new, or reset).
    pub fn begin(ctx: &Arc<GpuContext>, cmd: vk::CommandBuffer) -> Result<Self> {
        if cmd == vk::CommandBuffer::null() {
            return Err(Error::InvalidFrameTarget("the command buffer handle is null".into()));
        }
        let begin = vk::CommandBufferBeginInfo::default().flags(vk::CommandBufferUsageFlags::ONE_TIME_SUBMIT);
        // SAFETY: the caller hands over a command buffer in the initial state from this device.
        unsafe { ctx.device.begin_command_buffer(cmd, &begin) }.vk("vkBeginCommandBuffer")?;
        Ok(Self { cmd, recording: true })
    }

    /// Wraps a command buffer the host has begun itself.
    ///
    /// # Safety
    ///
    /// `cmd` is in the recording state, outside a render pass, on the context's device, from a
    /// pool of its queue family, and stays recording until [`FrameCommands::end`] or until
    /// the host ends it after the last frame recorded through this wrapper.
    pub unsafe fn recording(cmd: vk::CommandBuffer) -> Self {
        Self { cmd, recording: cmd != vk::CommandBuffer::null() }
    }

    /// Ends the command buffer; it is then executable and the host submits it.
    pub fn end(&mut self, ctx: &Arc<GpuContext>) -> Result<()> {
        self.check_recording()?;
        self.recording = false;
        // SAFETY: the buffer is recording (checked above) and outside a render pass.
        unsafe { ctx.device.end_command_buffer(self.cmd) }.vk("vkEndCommandBuffer")
    }

    /// The handle.
    pub fn handle(&self) -> vk::CommandBuffer {
        self.cmd
    }

    /// True until [`FrameCommands::end`].
    pub fn is_recording(&self) -> bool {
        self.recording
    }

    pub(crate) fn check_recording(&self) -> Result<()> {
        if self.recording {
            Ok(())
        } else {
            Err(Error::InvalidFrameTarget(
                "the command buffer is not recording (it was ended, or never begun): begin it with \
                 FrameCommands::begin before recording a frame"
                    .into(),
            ))
        }
    }
}

/// A layout with the pipeline stages and accesses of the neighbouring use: one side of the
/// frame's synchronization with the host.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ImageState {
    /// The layout.
    pub layout: vk::ImageLayout,
    /// Before the frame: the stages of the host's last use (or the stage its acquire semaphore
    /// waits in); after it: the stages of the next use.
    pub stage: vk::PipelineStageFlags2,
    /// The accesses of that use (writes before the frame need making available; reads after
    /// it need the blit's write made visible).
    pub access: vk::AccessFlags2,
}

impl ImageState {
    /// Contents discarded, nothing to wait for (a fresh image).
    pub const UNDEFINED: Self = Self {
        layout: vk::ImageLayout::UNDEFINED,
        stage: vk::PipelineStageFlags2::NONE,
        access: vk::AccessFlags2::NONE,
    };

    /// Ready to be copied from (e.g. to read the frame back).
    pub const TRANSFER_SRC: Self = Self {
        layout: vk::ImageLayout::TRANSFER_SRC_OPTIMAL,
        stage: vk::PipelineStageFlags2::COPY,
        access: vk::AccessFlags2::TRANSFER_READ,
    };

    /// Ready to be sampled by fragment shaders.
    pub const FRAGMENT_SAMPLED: Self = Self {
        layout: vk::ImageLayout::SHADER_READ_ONLY_OPTIMAL,
        stage: vk::PipelineStageFlags2::FRAGMENT_SHADER,
        access: vk::AccessFlags2::SHADER_SAMPLED_READ,
    };

    /// A swapchain image after the frame: presented (the present waits on a semaphore, so no
    /// stage or access follows).
    pub const PRESENT: Self = Self {
        layout: vk::ImageLayout::PRESENT_SRC_KHR,
        stage: vk::PipelineStageFlags2::NONE,
        access: vk::AccessFlags2::NONE,
    };
}

/// How the frame fills the target when their sizes differ.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum ImageFit {
    /// The target must have the frame's size (anything else is refused).
    #[default]
    Exact,
    /// The frame is stretched over the whole target with linear filtering (a viewer rendering
    /// at a reduced resolution while the mouse drags).
    Stretch,
}

/// The host's image a frame is written into. The renderer never destroys it.
#[derive(Debug, Clone, Copy)]
pub struct TargetImage {
    /// The image: 2D, one mip level, one layer, optimal tiling, on the context's device.
    pub image: vk::Image,
    /// Its format: any colour format the device can blit into (BLIT_DST with optimal tiling)
    /// that is not an integer format (UNORM, SNORM, SRGB, SFLOAT, UFLOAT).
    pub format: vk::Format,
    /// Its size.
    pub extent: vk::Extent2D,
    /// The usage it was created with; it needs TRANSFER_DST.
    pub usage: vk::ImageUsageFlags,
    /// Where it is before the frame.
    pub before: ImageState,
    /// Where the frame leaves it.
    pub after: ImageState,
    /// What to do when its size differs from the frame's.
    pub fit: ImageFit,
}

fn is_integer_format(format: vk::Format) -> bool {
    let name = format!("{format:?}");
    name.contains("UINT") || name.contains("SINT") || name.contains("USCALED") || name.contains("SSCALED")
}

/// Checks that the renderer can write a `width × height` frame into `target`, naming what is
/// wrong otherwise.
pub fn check_target(ctx: &GpuContext, target: &TargetImage, width: u32, height: u32) -> Result<()> {
    let bad = |problem: String| Err(Error::InvalidFrameTarget(problem));
    if target.image == vk::Image::null() {
        return bad("the target image handle is null".into());
    }
    if !target.usage.contains(vk::ImageUsageFlags::TRANSFER_DST) {
        return bad(format!(
            "the target image's usage {:?} lacks TRANSFER_DST (the frame is blitted into it)",
            target.usage
        ));
    }
    if is_integer_format(target.format) {
        return bad(format!(
            "the target format {:?} is an integer format; blits cannot convert float to it",
            target.format
        ));
    }
    let features = format_features(ctx, target.format, vk::ImageTiling::OPTIMAL);
    if !features.contains(vk::FormatFeatureFlags::BLIT_DST) {
        return bad(format!("the device cannot blit into {:?} (no BLIT_DST with optimal tiling)", target.format));
    }
    let source = format_features(ctx, vk::Format::R32G32B32A32_SFLOAT, vk::ImageTiling::OPTIMAL);
    if !source.contains(vk::FormatFeatureFlags::BLIT_SRC) {
        return Err(Error::Unsupported(
            "R32G32B32A32_SFLOAT has no BLIT_SRC: frames cannot be written to host images".into(),
        ));
    }
    let e = target.extent;
    let max = ctx.info.limits.max_image_dimension2_d;
    if e.width == 0 || e.height == 0 || e.width > max || e.height > max {
        return bad(format!("the target size {}x{} is not in 1 ..= maxImageDimension2D = {max}", e.width, e.height));
    }
    if target.fit == ImageFit::Exact && (e.width != width || e.height != height) {
        return bad(format!(
            "the target is {}x{} but the frame is {width}x{height} (render at the target's size, or use ImageFit::Stretch)",
            e.width, e.height
        ));
    }
    if target.fit == ImageFit::Stretch && !source.contains(vk::FormatFeatureFlags::SAMPLED_IMAGE_FILTER_LINEAR) {
        return Err(Error::Unsupported("R32G32B32A32_SFLOAT cannot be blitted with linear filtering".into()));
    }
    if matches!(target.after.layout, vk::ImageLayout::UNDEFINED | vk::ImageLayout::PREINITIALIZED) {
        return bad(format!("the layout after the frame cannot be {:?}", target.after.layout));
    }
    if target.before.layout == vk::ImageLayout::PREINITIALIZED {
        return bad("the target cannot be PREINITIALIZED (optimal tiling only)".into());
    }
    Ok(())
}

/// Records the end of a frame: `source` (the renderer's `width × height` RGBA32F result, in
/// GENERAL, last written as `written`) blitted into the host's `target` between the host's
/// barriers. `source` must have TRANSFER_SRC usage; it is left in TRANSFER_SRC_OPTIMAL.
pub(crate) fn record_blit_to_target(
    rec: &mut Recorder,
    source: vk::Image,
    (width, height): (u32, u32),
    written: Access,
    target: &TargetImage,
) {
    let blit_read = Access { stage: vk::PipelineStageFlags2::BLIT, access: vk::AccessFlags2::TRANSFER_READ };
    let blit_write = Access { stage: vk::PipelineStageFlags2::BLIT, access: vk::AccessFlags2::TRANSFER_WRITE };
    let before = Access { stage: target.before.stage, access: target.before.access };
    let after = Access { stage: target.after.stage, access: target.after.access };
    // The result's writes before the blit reads them; the host's last use of its image (or its
    // acquire semaphore's stage) before the blit writes it. The host image's contents are
    // discarded (UNDEFINED): the blit covers all of it.
    rec.barrier(
        "output: result to blit source, host image to blit destination",
        &[
            (source, vk::ImageLayout::GENERAL, vk::ImageLayout::TRANSFER_SRC_OPTIMAL, written, blit_read),
            (target.image, vk::ImageLayout::UNDEFINED, vk::ImageLayout::TRANSFER_DST_OPTIMAL, before, blit_write),
        ],
        &[],
    );
    let layers = vk::ImageSubresourceLayers {
        aspect_mask: vk::ImageAspectFlags::COLOR,
        mip_level: 0,
        base_array_layer: 0,
        layer_count: 1,
    };
    let corner = |w: u32, h: u32| [vk::Offset3D::default(), vk::Offset3D { x: w as i32, y: h as i32, z: 1 }];
    let regions = [vk::ImageBlit2::default()
        .src_subresource(layers)
        .src_offsets(corner(width, height))
        .dst_subresource(layers)
        .dst_offsets(corner(target.extent.width, target.extent.height))];
    let filter = if (target.extent.width, target.extent.height) == (width, height) {
        vk::Filter::NEAREST
    } else {
        vk::Filter::LINEAR
    };
    let blit = vk::BlitImageInfo2::default()
        .src_image(source)
        .src_image_layout(vk::ImageLayout::TRANSFER_SRC_OPTIMAL)
        .dst_image(target.image)
        .dst_image_layout(vk::ImageLayout::TRANSFER_DST_OPTIMAL)
        .regions(&regions)
        .filter(filter);
    // SAFETY: cmd is recording (checked by the caller through FrameCommands); both images are
    // valid on this device, the target was checked by `check_target` (usage, format, size).
    unsafe { rec.device().cmd_blit_image2(rec.command_buffer(), &blit) };
    let (src_name, dst_name) = (rec.name_of(source), rec.name_of(target.image));
    rec.describe(|_| TraceCommand::BlitImage2 {
        src: src_name,
        dst: dst_name,
        src_extent: [width, height],
        dst_extent: [target.extent.width, target.extent.height],
        filter: format!("{filter:?}"),
    });
    rec.barrier(
        "output: blit destination to the host's next use",
        &[(target.image, vk::ImageLayout::TRANSFER_DST_OPTIMAL, target.after.layout, blit_write, after)],
        &[],
    );
}
