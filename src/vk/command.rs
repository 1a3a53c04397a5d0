//! One-shot command submission and synchronization2 barrier helpers.

use std::time::Duration;

use ash::vk;

use crate::error::{Error, Result, VkContext};
use crate::vk::context::GpuContext;
use crate::vk::image::color_range;
use crate::vk::record::{Recorder, SetupWork, TraceCommand};

/// How long a submission may run before the wait gives up with an error rather than hang.
/// Lavapipe renders big scenes slowly, so this is generous.
pub const FENCE_TIMEOUT: Duration = Duration::from_secs(600);

/// A pipeline stage with the accesses made in it: one side of a barrier.
#[derive(Debug, Clone, Copy)]
pub struct Access {
    /// Stage mask.
    pub stage: vk::PipelineStageFlags2,
    /// Access mask.
    pub access: vk::AccessFlags2,
}

impl Access {
    /// Nothing before (first use of a resource).
    pub const NONE: Self = Self { stage: vk::PipelineStageFlags2::NONE, access: vk::AccessFlags2::NONE };
    /// Host writes before submission.
    pub const HOST_WRITE: Self = Self { stage: vk::PipelineStageFlags2::HOST, access: vk::AccessFlags2::HOST_WRITE };
    /// Host reads after the fence.
    pub const HOST_READ: Self = Self { stage: vk::PipelineStageFlags2::HOST, access: vk::AccessFlags2::HOST_READ };
    /// A copy writing the resource.
    pub const TRANSFER_WRITE: Self =
        Self { stage: vk::PipelineStageFlags2::COPY, access: vk::AccessFlags2::TRANSFER_WRITE };
    /// A copy reading the resource.
    pub const TRANSFER_READ: Self =
        Self { stage: vk::PipelineStageFlags2::COPY, access: vk::AccessFlags2::TRANSFER_READ };
    /// A clear writing the resource.
    pub const CLEAR_WRITE: Self =
        Self { stage: vk::PipelineStageFlags2::CLEAR, access: vk::AccessFlags2::TRANSFER_WRITE };
    /// A `vkCmdFillBuffer` writing the buffer. The specification puts fills among the clear
    /// commands (CLEAR stage), while validation layers before 1.3.280 track them in the COPY
    /// stage (KhronosGroup/Vulkan-ValidationLayers#7406); naming both stages is exact under
    /// either reading.
    pub const FILL_WRITE: Self = Self {
        stage: vk::PipelineStageFlags2::from_raw(
            vk::PipelineStageFlags2::CLEAR.as_raw() | vk::PipelineStageFlags2::COPY.as_raw(),
        ),
        access: vk::AccessFlags2::TRANSFER_WRITE,
    };
    /// Compute shaders sampling the resource.
    pub const COMPUTE_SAMPLED_READ: Self =
        Self { stage: vk::PipelineStageFlags2::COMPUTE_SHADER, access: vk::AccessFlags2::SHADER_SAMPLED_READ };
    /// Compute shaders reading a storage image or buffer.
    pub const COMPUTE_STORAGE_READ: Self =
        Self { stage: vk::PipelineStageFlags2::COMPUTE_SHADER, access: vk::AccessFlags2::SHADER_STORAGE_READ };
    /// Compute shaders sampling the resource or loading it as a storage image.
    pub const COMPUTE_SAMPLED_OR_STORAGE_READ: Self = Self {
        stage: vk::PipelineStageFlags2::COMPUTE_SHADER,
        access: vk::AccessFlags2::from_raw(
            vk::AccessFlags2::SHADER_SAMPLED_READ.as_raw() | vk::AccessFlags2::SHADER_STORAGE_READ.as_raw(),
        ),
    };
    /// Compute shaders writing a storage image or buffer.
    pub const COMPUTE_STORAGE_WRITE: Self =
        Self { stage: vk::PipelineStageFlags2::COMPUTE_SHADER, access: vk::AccessFlags2::SHADER_STORAGE_WRITE };
    /// Compute shaders reading and writing a storage image (read-modify-write passes).
    pub const COMPUTE_STORAGE_READ_WRITE: Self = Self {
        stage: vk::PipelineStageFlags2::COMPUTE_SHADER,
        access: vk::AccessFlags2::from_raw(
            vk::AccessFlags2::SHADER_STORAGE_READ.as_raw() | vk::AccessFlags2::SHADER_STORAGE_WRITE.as_raw(),
        ),
    };
    /// Compute shaders reading a uniform buffer.
    pub const COMPUTE_UNIFORM_READ: Self =
        Self { stage: vk::PipelineStageFlags2::COMPUTE_SHADER, access: vk::AccessFlags2::UNIFORM_READ };
}

/// Records a layout transition and/or memory dependency on a whole colour image.
pub fn image_barrier(
    rec: &mut Recorder,
    purpose: &'static str,
    image: vk::Image,
    old_layout: vk::ImageLayout,
    new_layout: vk::ImageLayout,
    src: Access,
    dst: Access,
) {
    rec.barrier(purpose, &[(image, old_layout, new_layout, src, dst)], &[]);
}

/// Records a memory dependency on a whole buffer.
pub fn buffer_barrier(rec: &mut Recorder, purpose: &'static str, buffer: vk::Buffer, src: Access, dst: Access) {
    rec.barrier(purpose, &[], &[(buffer, src, dst)]);
}

/// Records one memory dependency covering several whole colour images (kept in GENERAL) and
/// whole buffers, as a single `vkCmdPipelineBarrier2`: what a read-modify-write pass over
/// storage resources needs between dispatches.
pub fn storage_barrier(
    rec: &mut Recorder,
    purpose: &'static str,
    images: &[vk::Image],
    buffers: &[vk::Buffer],
    src: Access,
    dst: Access,
) {
    let images: Vec<_> =
        images.iter().map(|&i| (i, vk::ImageLayout::GENERAL, vk::ImageLayout::GENERAL, src, dst)).collect();
    let buffers: Vec<_> = buffers.iter().map(|&b| (b, src, dst)).collect();
    rec.barrier(purpose, &images, &buffers);
}

/// Records a clear of a whole colour image to `color` (float formats). The image must be in
/// `layout` (GENERAL or TRANSFER_DST_OPTIMAL) and created with TRANSFER_DST usage; the clear is
/// an [`Access::CLEAR_WRITE`].
pub fn clear_color_image(rec: &mut Recorder, image: vk::Image, layout: vk::ImageLayout, color: [f32; 4]) {
    let value = vk::ClearColorValue { float32: color };
    // SAFETY: cmd is recording outside a render pass; the image is valid, in `layout`, with
    // TRANSFER_DST usage (the caller's contract).
    unsafe { rec.device().cmd_clear_color_image(rec.command_buffer(), image, layout, &value, &[color_range()]) };
    let name = rec.name_of(image);
    rec.describe(|_| TraceCommand::ClearColorImage { image: name, color });
}

/// Records a fill of a whole buffer of `bytes` bytes with the 32-bit word `value`. The buffer
/// needs TRANSFER_DST usage; the fill is an [`Access::FILL_WRITE`].
pub fn fill_buffer(rec: &mut Recorder, buffer: vk::Buffer, bytes: u64, value: u32) {
    // SAFETY: cmd is recording outside a render pass; WHOLE_SIZE rounds down to a multiple of 4.
    unsafe { rec.device().cmd_fill_buffer(rec.command_buffer(), buffer, 0, vk::WHOLE_SIZE, value) };
    let name = rec.name_of(buffer);
    rec.describe(|_| TraceCommand::FillBuffer { buffer: name, bytes, value });
}

/// Work groups needed to cover `n` items with groups of `group` (a ceiling divide; `n / group`
/// would drop the last partial group).
pub fn group_count(n: u32, group: u32) -> u32 {
    n.div_ceil(group)
}

impl GpuContext {
    /// Records commands with `record`, submits them, and waits for the fence. Everything the
    /// renderer does is synchronous: after this returns, the GPU is done with the commands and
    /// the host may read what they wrote (after invalidating non-coherent memory).
    pub fn submit_and_wait<T>(&self, record: impl FnOnce(&mut Recorder) -> Result<T>) -> Result<T> {
        self.submit_and_wait_traced(false, record).map(|(value, _)| value)
    }

    /// Starts collecting the setup submissions ([`GpuContext::submit_setup`]) made from now on,
    /// traced and timed, for a frame's trace.
    pub fn begin_setup_capture(&self) {
        if let Ok(mut c) = self.setup_capture.lock() {
            *c = Some(Vec::new());
        }
    }

    /// The setup submissions since [`GpuContext::begin_setup_capture`]; stops collecting.
    pub fn end_setup_capture(&self) -> Vec<SetupWork> {
        self.setup_capture.lock().ok().and_then(|mut c| c.take()).unwrap_or_default()
    }

    /// Submits setup work (`what`: an upload, a table build) and waits, like
    /// [`GpuContext::submit_and_wait`]; while a frame captures setup work, also traced and timed
    /// with timestamps around it.
    pub fn submit_setup<T>(
        self: &std::sync::Arc<Self>,
        what: impl FnOnce() -> String,
        record: impl FnOnce(&mut Recorder) -> Result<T>,
    ) -> Result<T> {
        let capturing = self.setup_capture.lock().is_ok_and(|c| c.is_some());
        if !capturing {
            return self.submit_and_wait(record);
        }
        let start = std::time::Instant::now();
        let timestamps = crate::vk::TimestampQueries::new(self, 2)?;
        let (value, commands) = self.submit_and_wait_traced(true, |rec| {
            if let Some(ts) = &timestamps {
                ts.reset(rec);
                ts.write(rec, vk::PipelineStageFlags2::NONE, 0);
            }
            let value = record(rec)?;
            if let Some(ts) = &timestamps {
                ts.write(rec, vk::PipelineStageFlags2::ALL_COMMANDS, 1);
            }
            Ok(value)
        })?;
        let gpu_ns = timestamps.as_ref().map(|ts| ts.elapsed_ns(0, 1, true)).transpose()?;
        let work = SetupWork { what: what(), commands, gpu_ns, wall_ns: start.elapsed().as_nanos() as u64 };
        if let Ok(mut c) = self.setup_capture.lock() {
            if let Some(list) = c.as_mut() {
                list.push(work);
            }
        }
        Ok(value)
    }

    /// [`GpuContext::submit_and_wait`], also returning the description of every command
    /// recorded when `trace`.
    pub fn submit_and_wait_traced<T>(
        &self,
        trace: bool,
        record: impl FnOnce(&mut Recorder) -> Result<T>,
    ) -> Result<(T, Vec<TraceCommand>)> {
        let submission =
            self.submission.lock().map_err(|_| Error::Unsupported("a previous submission panicked".into()))?;
        let device = &self.device;
        let alloc_info = vk::CommandBufferAllocateInfo::default()
            .command_pool(submission.command_pool)
            .level(vk::CommandBufferLevel::PRIMARY)
            .command_buffer_count(1);
        // SAFETY: the pool belongs to this device and is externally synchronized by the lock.
        let cmd = unsafe { device.allocate_command_buffers(&alloc_info) }.vk("vkAllocateCommandBuffers")?[0];
        let free = || {
            // SAFETY: cmd is not pending (never submitted, or its fence was waited on).
            unsafe { device.free_command_buffers(submission.command_pool, &[cmd]) }
        };
        let result = (|| {
            let begin = vk::CommandBufferBeginInfo::default().flags(vk::CommandBufferUsageFlags::ONE_TIME_SUBMIT);
            // SAFETY: freshly allocated command buffer.
            unsafe { device.begin_command_buffer(cmd, &begin) }.vk("vkBeginCommandBuffer")?;
            let mut recorder = Recorder::new(self, cmd, trace);
            let value = record(&mut recorder)?;
            let commands = recorder.take_trace();
            // SAFETY: recording.
            unsafe { device.end_command_buffer(cmd) }.vk("vkEndCommandBuffer")?;
            // SAFETY: valid device.
            let fence = unsafe { device.create_fence(&vk::FenceCreateInfo::default(), None) }.vk("vkCreateFence")?;
            let cmd_infos = [vk::CommandBufferSubmitInfo::default().command_buffer(cmd)];
            let submit = [vk::SubmitInfo2::default().command_buffer_infos(&cmd_infos)];
            // SAFETY: the queue is externally synchronized by the lock; cmd is executable.
            let outcome =
                unsafe { device.queue_submit2(submission.queue, &submit, fence) }.vk("vkQueueSubmit2").and_then(|_| {
                    // SAFETY: the fence was submitted above.
                    unsafe { device.wait_for_fences(&[fence], true, FENCE_TIMEOUT.as_nanos() as u64) }
                        .vk("vkWaitForFences")
                });
            if outcome.is_err() {
                // Do not free anything the GPU may still use; wait for idle first.
                // SAFETY: valid device.
                let _ = unsafe { device.device_wait_idle() };
            }
            // SAFETY: the fence is signalled or the device idle.
            unsafe { device.destroy_fence(fence, None) };
            outcome.map(|_| (value, commands))
        })();
        free();
        result
    }
}

/// Command buffers submitted one after another to the context's queue without waiting, each
/// with its own fence, so that the host works (fills staging for the next) while the GPU runs
/// the earlier ones. Submission order on one queue orders them, and barriers recorded in a later
/// command buffer synchronize with the commands of earlier ones, as within one. Holds the queue
/// for its whole life; [`SubmissionChain::finish`] waits for everything, and dropping it
/// unfinished waits for the device to be idle before freeing.
pub struct SubmissionChain<'a> {
    ctx: &'a GpuContext,
    submission: std::sync::MutexGuard<'a, crate::vk::context::Submission>,
    trace: bool,
    submitted: Vec<(vk::CommandBuffer, vk::Fence)>,
    commands: Vec<TraceCommand>,
}

impl GpuContext {
    /// A chain of submissions ([`SubmissionChain`]), traced when `trace`.
    pub fn submission_chain(&self, trace: bool) -> Result<SubmissionChain<'_>> {
        let submission =
            self.submission.lock().map_err(|_| Error::Unsupported("a previous submission panicked".into()))?;
        Ok(SubmissionChain { ctx: self, submission, trace, submitted: Vec::new(), commands: Vec::new() })
    }
}

impl SubmissionChain<'_> {
    /// Records one command buffer with `record` and submits it; returns its index (for
    /// [`SubmissionChain::wait`]) and what `record` returned.
    pub fn submit<T>(&mut self, record: impl FnOnce(&mut Recorder) -> Result<T>) -> Result<(usize, T)> {
        let device = &self.ctx.device;
        let alloc_info = vk::CommandBufferAllocateInfo::default()
            .command_pool(self.submission.command_pool)
            .level(vk::CommandBufferLevel::PRIMARY)
            .command_buffer_count(1);
        // SAFETY: the pool belongs to this device and is externally synchronized by the lock.
        let cmd = unsafe { device.allocate_command_buffers(&alloc_info) }.vk("vkAllocateCommandBuffers")?[0];
        let recorded = (|| {
            let begin = vk::CommandBufferBeginInfo::default().flags(vk::CommandBufferUsageFlags::ONE_TIME_SUBMIT);
            // SAFETY: freshly allocated command buffer.
            unsafe { device.begin_command_buffer(cmd, &begin) }.vk("vkBeginCommandBuffer")?;
            let mut recorder = Recorder::new(self.ctx, cmd, self.trace);
            let value = record(&mut recorder)?;
            self.commands.extend(recorder.take_trace());
            // SAFETY: recording.
            unsafe { device.end_command_buffer(cmd) }.vk("vkEndCommandBuffer")?;
            // SAFETY: valid device.
            let fence = unsafe { device.create_fence(&vk::FenceCreateInfo::default(), None) }.vk("vkCreateFence")?;
            Ok((value, fence))
        })();
        let (value, fence) = match recorded {
            Ok(v) => v,
            Err(e) => {
                // SAFETY: cmd was never submitted.
                unsafe { device.free_command_buffers(self.submission.command_pool, &[cmd]) };
                return Err(e);
            }
        };
        let cmd_infos = [vk::CommandBufferSubmitInfo::default().command_buffer(cmd)];
        let submit = [vk::SubmitInfo2::default().command_buffer_infos(&cmd_infos)];
        // SAFETY: the queue is externally synchronized by the lock; cmd is executable.
        let outcome = unsafe { device.queue_submit2(self.submission.queue, &submit, fence) }.vk("vkQueueSubmit2");
        if let Err(e) = outcome {
            // SAFETY: nothing was submitted with them.
            unsafe {
                device.destroy_fence(fence, None);
                device.free_command_buffers(self.submission.command_pool, &[cmd]);
            }
            return Err(e);
        }
        self.submitted.push((cmd, fence));
        Ok((self.submitted.len() - 1, value))
    }

    /// Waits until submission `index` (and so every earlier one) has completed.
    pub fn wait(&self, index: usize) -> Result<()> {
        let Some(&(_, fence)) = self.submitted.get(index) else { return Ok(()) };
        // SAFETY: the fence was submitted.
        unsafe { self.ctx.device.wait_for_fences(&[fence], true, FENCE_TIMEOUT.as_nanos() as u64) }
            .vk("vkWaitForFences")
    }

    /// Waits for every submission, frees them, and returns the trace of their commands.
    pub fn finish(mut self) -> Result<Vec<TraceCommand>> {
        if let Some(last) = self.submitted.len().checked_sub(1) {
            self.wait(last)?;
        }
        self.release();
        Ok(std::mem::take(&mut self.commands))
    }

    /// Frees the command buffers and fences of completed submissions.
    fn release(&mut self) {
        let device = &self.ctx.device;
        for (cmd, fence) in self.submitted.drain(..) {
            // SAFETY: every submission has completed (the last fence, or the device idle).
            unsafe {
                device.destroy_fence(fence, None);
                device.free_command_buffers(self.submission.command_pool, &[cmd]);
            }
        }
    }
}

impl Drop for SubmissionChain<'_> {
    fn drop(&mut self) {
        if !self.submitted.is_empty() {
            // Unfinished (an error part-way): nothing may be freed while the GPU could use it.
            // SAFETY: valid device.
            let _ = unsafe { self.ctx.device.device_wait_idle() };
            self.release();
        }
    }
}

#[cfg(test)]
mod tests {
    #[test]
    fn group_count_rounds_up() {
        assert_eq!(super::group_count(1, 8), 1);
        assert_eq!(super::group_count(8, 8), 1);
        assert_eq!(super::group_count(17, 8), 3);
        assert_eq!(super::group_count(0, 8), 0);
    }
}
