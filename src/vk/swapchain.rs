//! The swapchain of a window, the synchronization of the frame in flight, and reading a
//! presented image back for a screenshot.
//!
//! One frame is in flight: the renderer's per-frame state is single-buffered, so a frame is
//! recorded only after the previous one's fence. The acquire semaphore is then free again (the
//! submission that waited on it is complete); the semaphore a present waits on is one per
//! swapchain image, because a present's wait is known to be over only when that image is
//! acquired again.

use std::sync::Arc;

use ash::{khr, vk};

use crate::error::{Error, Result, VkContext};
use crate::vk::command::FENCE_TIMEOUT;
use crate::vk::frame::{ImageFit, ImageState, TargetImage};
use crate::vk::image::color_range;
use crate::vk::memory::MemoryLocation;
use crate::vk::surface::PresentDevice;
use crate::vk::{Buffer, FrameCommands, GpuContext};

/// A swapchain image just acquired: its contents are discarded and the acquire semaphore is
/// waited on in the blit stage, where the frame's first write to it happens.
pub const ACQUIRED: ImageState = ImageState {
    layout: vk::ImageLayout::UNDEFINED,
    stage: vk::PipelineStageFlags2::BLIT,
    access: vk::AccessFlags2::NONE,
};

/// The stages the frame's semaphore signal waits for: the blit into the swapchain image and
/// the screenshot's copy from it.
const SIGNAL_STAGES: vk::PipelineStageFlags2 =
    vk::PipelineStageFlags2::from_raw(vk::PipelineStageFlags2::BLIT.as_raw() | vk::PipelineStageFlags2::COPY.as_raw());

/// A swapchain image after its frame, ready to present. The last barrier's second scope is
/// the semaphore signal's stages, so the layout transition is in the chain the present waits on
/// (a barrier to NONE would leave it outside).
pub const READY_TO_PRESENT: ImageState =
    ImageState { layout: vk::ImageLayout::PRESENT_SRC_KHR, stage: SIGNAL_STAGES, access: vk::AccessFlags2::NONE };

/// How the bytes of a swapchain image map to RGB.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PixelLayout {
    /// Blue first (B8G8R8A8) rather than red first (R8G8B8A8).
    pub bgra: bool,
    /// The image holds sRGB-encoded values (an `_SRGB` format): the blit encoded the linear
    /// frame, and a screenshot decodes it back.
    pub srgb: bool,
}

impl PixelLayout {
    /// Tightly packed 8-bit RGB from the image's 4-byte texels, linear values as `vkdvr render`
    /// writes them (an sRGB image is decoded, which costs up to half a step of 8-bit
    /// precision near black).
    pub fn to_rgb8(&self, texels: &[u8]) -> Vec<u8> {
        let decode = |c: u8| -> u8 {
            if !self.srgb {
                return c;
            }
            // IEC 61966-2-1 decoding.
            let s = c as f64 / 255.0;
            let l = if s <= 0.04045 { s / 12.92 } else { ((s + 0.055) / 1.055).powf(2.4) };
            (l * 255.0).round() as u8
        };
        texels
            .chunks_exact(4)
            .flat_map(|t| {
                let (r, g, b) = if self.bgra { (t[2], t[1], t[0]) } else { (t[0], t[1], t[2]) };
                [decode(r), decode(g), decode(b)]
            })
            .collect()
    }
}

/// Formats in order of preference: UNORM first, so a screenshot holds exactly the 8-bit values
/// `vkdvr render` writes (linear, clamped); sRGB only where nothing else is offered.
const FORMAT_PREFERENCE: &[vk::Format] =
    &[vk::Format::B8G8R8A8_UNORM, vk::Format::R8G8B8A8_UNORM, vk::Format::B8G8R8A8_SRGB, vk::Format::R8G8B8A8_SRGB];

/// A swapchain with its images and the semaphores their presents wait on.
pub struct Swapchain {
    device: ash::Device,
    fns: khr::swapchain::Device,
    handle: vk::SwapchainKHR,
    /// The presentation engine's images; not ours to destroy.
    images: Vec<vk::Image>,
    /// Signalled by the frame that writes image `i`, waited on by its present.
    rendered: Vec<vk::Semaphore>,
    format: vk::Format,
    extent: vk::Extent2D,
    usage: vk::ImageUsageFlags,
}

/// What acquiring an image gave.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Acquired {
    /// Image `index`, acquired; `suboptimal`: present it, then recreate the swapchain.
    Image {
        /// The swapchain image's index.
        index: u32,
        /// The swapchain no longer matches the surface exactly.
        suboptimal: bool,
    },
    /// The swapchain no longer matches the surface: recreate it; nothing was acquired.
    OutOfDate,
}

impl Swapchain {
    /// Creates a swapchain for the surface at `window` size (the surface's current extent
    /// where it has one), replacing `old` if given. `None` when the surface has no area (a
    /// minimised window): nothing can be presented.
    ///
    /// Refused with [`Error::Unsupported`] where the images cannot be blitted into
    /// (supportedUsageFlags without TRANSFER_DST, no format with BLIT_DST).
    pub fn new(present: &PresentDevice, window: (u32, u32), old: Option<&Swapchain>) -> Result<Option<Self>> {
        let (fns_surface, surface, physical) = (present.surface_fns(), present.surface(), present.physical());
        // SAFETY: the surface and the physical device belong to the present device's instance.
        let (caps, formats) = unsafe {
            (
                fns_surface
                    .get_physical_device_surface_capabilities(physical, surface)
                    .vk("vkGetPhysicalDeviceSurfaceCapabilitiesKHR")?,
                fns_surface
                    .get_physical_device_surface_formats(physical, surface)
                    .vk("vkGetPhysicalDeviceSurfaceFormatsKHR")?,
            )
        };
        let extent = if caps.current_extent.width == u32::MAX {
            vk::Extent2D {
                width: window.0.clamp(caps.min_image_extent.width, caps.max_image_extent.width),
                height: window.1.clamp(caps.min_image_extent.height, caps.max_image_extent.height),
            }
        } else {
            caps.current_extent
        };
        if extent.width == 0 || extent.height == 0 {
            return Ok(None);
        }
        if !caps.supported_usage_flags.contains(vk::ImageUsageFlags::TRANSFER_DST) {
            return Err(Error::Unsupported(format!(
                "the surface's swapchain images support {:?}, without TRANSFER_DST: frames are blitted into them",
                caps.supported_usage_flags
            )));
        }
        // Screenshots copy from the presented image where the surface allows it.
        let usage =
            vk::ImageUsageFlags::TRANSFER_DST | (caps.supported_usage_flags & vk::ImageUsageFlags::TRANSFER_SRC);
        let instance = present.instance();
        let blittable = |format: vk::Format| {
            // SAFETY: valid physical device.
            let p = unsafe { instance.get_physical_device_format_properties(physical, format) };
            p.optimal_tiling_features.contains(vk::FormatFeatureFlags::BLIT_DST)
        };
        let chosen = FORMAT_PREFERENCE
            .iter()
            .find_map(|&want| {
                formats
                    .iter()
                    .find(|f| f.format == want && f.color_space == vk::ColorSpaceKHR::SRGB_NONLINEAR && blittable(want))
            })
            .copied()
            .ok_or_else(|| {
                Error::Unsupported(format!(
                    "the surface offers no 8-bit RGBA/BGRA format the device can blit into (offered: {:?})",
                    formats.iter().map(|f| f.format).collect::<Vec<_>>()
                ))
            })?;
        if matches!(chosen.format, vk::Format::B8G8R8A8_SRGB | vk::Format::R8G8B8A8_SRGB) {
            log::warn!(
                "the surface offers only sRGB formats: the window shows the frame sRGB-encoded and screenshots are \
                 decoded back to linear"
            );
        }
        let mut image_count = caps.min_image_count + 1;
        if caps.max_image_count > 0 {
            image_count = image_count.min(caps.max_image_count);
        }
        let composite_alpha = [
            vk::CompositeAlphaFlagsKHR::OPAQUE,
            vk::CompositeAlphaFlagsKHR::INHERIT,
            vk::CompositeAlphaFlagsKHR::PRE_MULTIPLIED,
            vk::CompositeAlphaFlagsKHR::POST_MULTIPLIED,
        ]
        .into_iter()
        .find(|&a| caps.supported_composite_alpha.contains(a))
        .unwrap_or(vk::CompositeAlphaFlagsKHR::OPAQUE);
        let fns = khr::swapchain::Device::new(instance, present.device());
        let info = vk::SwapchainCreateInfoKHR::default()
            .surface(surface)
            .min_image_count(image_count)
            .image_format(chosen.format)
            .image_color_space(chosen.color_space)
            .image_extent(extent)
            .image_array_layers(1)
            .image_usage(usage)
            .image_sharing_mode(vk::SharingMode::EXCLUSIVE)
            .pre_transform(caps.current_transform)
            .composite_alpha(composite_alpha)
            // FIFO is the one mode every surface supports; a frame takes longer than a
            // refresh on lavapipe anyway.
            .present_mode(vk::PresentModeKHR::FIFO)
            .clipped(true)
            .old_swapchain(old.map_or(vk::SwapchainKHR::null(), |o| o.handle));
        // SAFETY: the surface belongs to this device's instance and can be presented to from
        // its queue family (checked at device choice); format, usage and extent are in the
        // surface's capabilities.
        let handle = unsafe { fns.create_swapchain(&info, None) }.vk("vkCreateSwapchainKHR")?;
        let mut swapchain = Self {
            device: present.device().clone(),
            fns,
            handle,
            images: Vec::new(),
            rendered: Vec::new(),
            format: chosen.format,
            extent,
            usage,
        };
        // SAFETY: a valid swapchain; on error `swapchain`'s Drop destroys what was made.
        swapchain.images = unsafe { swapchain.fns.get_swapchain_images(handle) }.vk("vkGetSwapchainImagesKHR")?;
        for _ in 0..swapchain.images.len() {
            // SAFETY: valid device.
            let semaphore = unsafe { swapchain.device.create_semaphore(&vk::SemaphoreCreateInfo::default(), None) }
                .vk("vkCreateSemaphore")?;
            swapchain.rendered.push(semaphore);
        }
        log::info!("swapchain {}x{} {:?}, {} images", extent.width, extent.height, chosen.format, image_count);
        Ok(Some(swapchain))
    }

    /// The images' size.
    pub fn extent(&self) -> (u32, u32) {
        (self.extent.width, self.extent.height)
    }

    /// Byte order and encoding of the images.
    pub fn pixel_layout(&self) -> PixelLayout {
        PixelLayout {
            bgra: matches!(self.format, vk::Format::B8G8R8A8_UNORM | vk::Format::B8G8R8A8_SRGB),
            srgb: matches!(self.format, vk::Format::B8G8R8A8_SRGB | vk::Format::R8G8B8A8_SRGB),
        }
    }

    /// True when presented images can be copied for a screenshot (TRANSFER_SRC usage).
    pub fn can_read_back(&self) -> bool {
        self.usage.contains(vk::ImageUsageFlags::TRANSFER_SRC)
    }

    /// Acquires the next image, signalling `sync`'s acquire semaphore.
    pub fn acquire(&self, sync: &FrameSync) -> Result<Acquired> {
        // SAFETY: the semaphore is unsignalled with no pending wait (the previous frame's fence
        // was waited on); the swapchain is valid.
        match unsafe {
            self.fns.acquire_next_image(self.handle, FENCE_TIMEOUT.as_nanos() as u64, sync.acquired, vk::Fence::null())
        } {
            Ok((index, suboptimal)) => Ok(Acquired::Image { index, suboptimal }),
            Err(vk::Result::ERROR_OUT_OF_DATE_KHR) => Ok(Acquired::OutOfDate),
            Err(result) => Err(Error::Vulkan { call: "vkAcquireNextImageKHR", result }),
        }
    }

    /// The frame's target: image `index`, discarded and waited for in the blit stage before,
    /// left as `after` (ready to present, or to be copied for a screenshot first).
    pub fn target(&self, index: u32, after: ImageState, fit: ImageFit) -> Result<TargetImage> {
        let image = *self
            .images
            .get(index as usize)
            .ok_or_else(|| Error::InvalidFrameTarget(format!("swapchain image {index} does not exist")))?;
        Ok(TargetImage {
            image,
            format: self.format,
            extent: self.extent,
            usage: self.usage,
            before: ACQUIRED,
            after,
            fit,
        })
    }

    /// Records the copy of image `index` (left by the frame in TRANSFER_SRC_OPTIMAL) into
    /// `buffer` for the host, then its transition to PRESENT_SRC.
    pub fn record_screenshot(&self, commands: &FrameCommands, index: u32, buffer: &Buffer) -> Result<()> {
        commands.check_recording()?;
        let image = *self
            .images
            .get(index as usize)
            .ok_or_else(|| Error::InvalidFrameTarget(format!("swapchain image {index} does not exist")))?;
        let bytes = self.extent.width as u64 * self.extent.height as u64 * 4;
        if buffer.size() < bytes {
            return Err(Error::InvalidFrameTarget(format!("screenshot buffer of {} bytes < {bytes}", buffer.size())));
        }
        let cmd = commands.handle();
        let region = vk::BufferImageCopy::default()
            .image_subresource(vk::ImageSubresourceLayers {
                aspect_mask: vk::ImageAspectFlags::COLOR,
                mip_level: 0,
                base_array_layer: 0,
                layer_count: 1,
            })
            .image_extent(vk::Extent3D { width: self.extent.width, height: self.extent.height, depth: 1 });
        let to_host = [vk::BufferMemoryBarrier2::default()
            .src_stage_mask(vk::PipelineStageFlags2::COPY)
            .src_access_mask(vk::AccessFlags2::TRANSFER_WRITE)
            .dst_stage_mask(vk::PipelineStageFlags2::HOST)
            .dst_access_mask(vk::AccessFlags2::HOST_READ)
            .src_queue_family_index(vk::QUEUE_FAMILY_IGNORED)
            .dst_queue_family_index(vk::QUEUE_FAMILY_IGNORED)
            .buffer(buffer.handle())
            .size(vk::WHOLE_SIZE)];
        // The copy's read is done before the layout changes (a read needs no availability);
        // the transition reaches the semaphore signal through its stages.
        let to_present = [vk::ImageMemoryBarrier2::default()
            .src_stage_mask(vk::PipelineStageFlags2::COPY)
            .src_access_mask(vk::AccessFlags2::NONE)
            .dst_stage_mask(READY_TO_PRESENT.stage)
            .dst_access_mask(READY_TO_PRESENT.access)
            .old_layout(vk::ImageLayout::TRANSFER_SRC_OPTIMAL)
            .new_layout(vk::ImageLayout::PRESENT_SRC_KHR)
            .src_queue_family_index(vk::QUEUE_FAMILY_IGNORED)
            .dst_queue_family_index(vk::QUEUE_FAMILY_IGNORED)
            .image(image)
            .subresource_range(color_range())];
        // SAFETY: recording (checked); the image was left in TRANSFER_SRC_OPTIMAL with the
        // blit's write made visible to copies (the frame's `after` = TRANSFER_SRC); the buffer
        // holds the image.
        unsafe {
            self.device.cmd_copy_image_to_buffer(
                cmd,
                image,
                vk::ImageLayout::TRANSFER_SRC_OPTIMAL,
                buffer.handle(),
                &[region],
            );
            self.device.cmd_pipeline_barrier2(
                cmd,
                &vk::DependencyInfo::default().buffer_memory_barriers(&to_host).image_memory_barriers(&to_present),
            );
        }
        Ok(())
    }

    /// Submits the frame's commands: waits for the acquire in the blit stage, signals image
    /// `index`'s semaphore after the blit (and the screenshot copy) and `sync`'s fence.
    pub fn submit(&self, present: &PresentDevice, sync: &FrameSync, index: u32) -> Result<()> {
        let waits =
            [vk::SemaphoreSubmitInfo::default().semaphore(sync.acquired).stage_mask(vk::PipelineStageFlags2::BLIT)];
        let signals =
            [vk::SemaphoreSubmitInfo::default().semaphore(self.rendered_semaphore(index)?).stage_mask(SIGNAL_STAGES)];
        let cmds = [vk::CommandBufferSubmitInfo::default().command_buffer(sync.cmd)];
        let submit = [vk::SubmitInfo2::default()
            .wait_semaphore_infos(&waits)
            .command_buffer_infos(&cmds)
            .signal_semaphore_infos(&signals)];
        // SAFETY: the fence is not in use (waited on); the command buffer was ended; the queue
        // is used from this thread only.
        unsafe {
            self.device.reset_fences(&[sync.fence]).vk("vkResetFences")?;
            self.device.queue_submit2(present.queue(), &submit, sync.fence).vk("vkQueueSubmit2")
        }
    }

    fn rendered_semaphore(&self, index: u32) -> Result<vk::Semaphore> {
        self.rendered
            .get(index as usize)
            .copied()
            .ok_or_else(|| Error::InvalidFrameTarget(format!("swapchain image {index} does not exist")))
    }

    /// Presents image `index` after its frame. `false`: the swapchain is out of date or
    /// suboptimal and must be recreated.
    pub fn present(&self, present: &PresentDevice, index: u32) -> Result<bool> {
        let waits = [self.rendered_semaphore(index)?];
        let swapchains = [self.handle];
        let indices = [index];
        let info =
            vk::PresentInfoKHR::default().wait_semaphores(&waits).swapchains(&swapchains).image_indices(&indices);
        // SAFETY: the image was acquired and its frame submitted, signalling `waits`.
        match unsafe { self.fns.queue_present(present.queue(), &info) } {
            Ok(suboptimal) => Ok(!suboptimal),
            Err(vk::Result::ERROR_OUT_OF_DATE_KHR) => Ok(false),
            Err(result) => Err(Error::Vulkan { call: "vkQueuePresentKHR", result }),
        }
    }
}

impl Drop for Swapchain {
    fn drop(&mut self) {
        // SAFETY: the owner idles the device before dropping a swapchain (resize, exit), so no
        // submission or present uses the semaphores or images.
        unsafe {
            for &s in &self.rendered {
                self.device.destroy_semaphore(s, None);
            }
            self.fns.destroy_swapchain(self.handle, None);
        }
    }
}

/// The frame in flight: its command buffer (from the viewer's own pool), the acquire
/// semaphore and the fence of its submission.
pub struct FrameSync {
    device: ash::Device,
    pool: vk::CommandPool,
    cmd: vk::CommandBuffer,
    acquired: vk::Semaphore,
    fence: vk::Fence,
}

impl FrameSync {
    /// Creates them on `ctx`'s device and queue family; the fence starts signalled (no frame
    /// to wait for).
    pub fn new(ctx: &Arc<GpuContext>) -> Result<Self> {
        let device = ctx.device().clone();
        let mut sync = Self {
            device,
            pool: vk::CommandPool::null(),
            cmd: vk::CommandBuffer::null(),
            acquired: vk::Semaphore::null(),
            fence: vk::Fence::null(),
        };
        let d = &sync.device;
        let pool_info = vk::CommandPoolCreateInfo::default()
            .queue_family_index(ctx.queue_family_index())
            .flags(vk::CommandPoolCreateFlags::RESET_COMMAND_BUFFER);
        // SAFETY: valid device; on error Drop destroys what was made (null handles are ignored).
        unsafe {
            sync.pool = d.create_command_pool(&pool_info, None).vk("vkCreateCommandPool")?;
            let alloc = vk::CommandBufferAllocateInfo::default()
                .command_pool(sync.pool)
                .level(vk::CommandBufferLevel::PRIMARY)
                .command_buffer_count(1);
            sync.cmd = d.allocate_command_buffers(&alloc).vk("vkAllocateCommandBuffers")?[0];
            sync.acquired = d.create_semaphore(&vk::SemaphoreCreateInfo::default(), None).vk("vkCreateSemaphore")?;
            sync.fence = d
                .create_fence(&vk::FenceCreateInfo::default().flags(vk::FenceCreateFlags::SIGNALED), None)
                .vk("vkCreateFence")?;
        }
        Ok(sync)
    }

    /// Waits for the last submitted frame to complete.
    pub fn wait(&self) -> Result<()> {
        // SAFETY: valid fence.
        unsafe { self.device.wait_for_fences(&[self.fence], true, FENCE_TIMEOUT.as_nanos() as u64) }
            .vk("vkWaitForFences")
    }

    /// True when the last submitted frame has completed (does not wait).
    pub fn is_complete(&self) -> Result<bool> {
        // SAFETY: valid fence.
        unsafe { self.device.get_fence_status(self.fence) }.vk("vkGetFenceStatus")
    }

    /// Resets the command buffer and begins it for the next frame. Call after [`FrameSync::wait`].
    pub fn begin(&self, ctx: &Arc<GpuContext>) -> Result<FrameCommands> {
        // SAFETY: the buffer is not pending (its fence was waited on).
        unsafe { self.device.reset_command_buffer(self.cmd, vk::CommandBufferResetFlags::empty()) }
            .vk("vkResetCommandBuffer")?;
        FrameCommands::begin(ctx, self.cmd)
    }
}

impl Drop for FrameSync {
    fn drop(&mut self) {
        // SAFETY: the owner idles the device first; destroying null handles is a no-op.
        unsafe {
            self.device.destroy_fence(self.fence, None);
            self.device.destroy_semaphore(self.acquired, None);
            self.device.destroy_command_pool(self.pool, None);
        }
    }
}

/// A host-visible buffer a screenshot is copied into.
pub fn screenshot_buffer(ctx: &Arc<GpuContext>, (width, height): (u32, u32)) -> Result<Buffer> {
    Buffer::new(
        ctx,
        width as u64 * height as u64 * 4,
        vk::BufferUsageFlags::TRANSFER_DST,
        MemoryLocation::Host,
        "screenshot readback",
    )
}

#[cfg(test)]
mod tests {
    use super::PixelLayout;

    #[test]
    fn pixel_layouts_convert_to_rgb() {
        let texel = [10u8, 20, 30, 255];
        assert_eq!(PixelLayout { bgra: false, srgb: false }.to_rgb8(&texel), vec![10, 20, 30]);
        assert_eq!(PixelLayout { bgra: true, srgb: false }.to_rgb8(&texel), vec![30, 20, 10]);
        // sRGB 188 is linear 0.5 (0.503); black and white are fixed points.
        assert_eq!(PixelLayout { bgra: false, srgb: true }.to_rgb8(&[188, 0, 255, 255]), vec![128, 0, 255]);
    }
}
