//! GPU timestamps.

use std::sync::Arc;

use ash::vk;

use crate::error::{Result, VkContext};
use crate::vk::context::GpuContext;

/// A pool of timestamp queries measuring intervals on the compute queue.
pub struct TimestampQueries {
    ctx: Arc<GpuContext>,
    pool: vk::QueryPool,
    count: u32,
}

impl TimestampQueries {
    /// A pool of `count` timestamps, or `None` when the queue has no timestamps
    /// (`timestampValidBits == 0`).
    pub fn new(ctx: &Arc<GpuContext>, count: u32) -> Result<Option<Self>> {
        if ctx.info.timestamp_valid_bits == 0 || ctx.info.limits.timestamp_period <= 0.0 {
            return Ok(None);
        }
        let info = vk::QueryPoolCreateInfo::default().query_type(vk::QueryType::TIMESTAMP).query_count(count);
        // SAFETY: valid device and create info.
        let pool = unsafe { ctx.device.create_query_pool(&info, None) }.vk("vkCreateQueryPool")?;
        Ok(Some(Self { ctx: ctx.clone(), pool, count }))
    }

    /// Records the reset of every query (before the first write in a command buffer).
    pub fn reset(&self, device: &ash::Device, cmd: vk::CommandBuffer) {
        // SAFETY: cmd is recording outside a render pass.
        unsafe { device.cmd_reset_query_pool(cmd, self.pool, 0, self.count) };
    }

    /// Records timestamp `index` once all prior work has passed `stage`.
    pub fn write(&self, device: &ash::Device, cmd: vk::CommandBuffer, stage: vk::PipelineStageFlags2, index: u32) {
        // SAFETY: index < count; the query was reset in this command buffer.
        unsafe { device.cmd_write_timestamp2(cmd, stage, self.pool, index) };
    }

    /// Nanoseconds between timestamps `from` and `to`: raw ticks masked to
    /// `timestampValidBits`, scaled by `timestampPeriod` (ns per tick). `wait`: after the
    /// submission's fence, waiting for the results; without it, a frame that has not
    /// completed (a host's, whose submission the renderer cannot see) is an error.
    pub fn elapsed_ns(&self, from: u32, to: u32, wait: bool) -> Result<u64> {
        let mut ticks = vec![0u64; self.count as usize];
        let flags = if wait {
            vk::QueryResultFlags::TYPE_64 | vk::QueryResultFlags::WAIT
        } else {
            vk::QueryResultFlags::TYPE_64
        };
        // SAFETY: with WAIT, the submission that wrote the queries has completed (fence
        // waited); without it the call only reads what is available.
        match unsafe { self.ctx.device.get_query_pool_results(self.pool, 0, &mut ticks, flags) } {
            Ok(()) => {}
            Err(vk::Result::NOT_READY) => {
                return Err(crate::error::Error::InvalidFrameTarget(
                    "the frame has not completed yet (or was never submitted): wait for its submission first".into(),
                ))
            }
            Err(result) => return Err(crate::error::Error::Vulkan { call: "vkGetQueryPoolResults", result }),
        }
        let bits = self.ctx.info.timestamp_valid_bits;
        let mask = if bits >= 64 { u64::MAX } else { (1u64 << bits) - 1 };
        let (a, b) = (ticks[from as usize] & mask, ticks[to as usize] & mask);
        // A counter narrower than 64 bits may wrap once within the interval.
        let delta = b.wrapping_sub(a) & mask;
        Ok((delta as f64 * self.ctx.info.limits.timestamp_period as f64).round() as u64)
    }
}

impl Drop for TimestampQueries {
    fn drop(&mut self) {
        // SAFETY: no pending submission uses the pool.
        unsafe { self.ctx.device.destroy_query_pool(self.pool, None) };
    }
}
