//! GPU timestamps.

use std::sync::Arc;

use ash::vk;

use crate::error::{Result, VkContext};
use crate::vk::context::GpuContext;
use crate::vk::record::{Recorder, TraceCommand};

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
        ctx.name_object(pool, &format!("{count} timestamps"));
        Ok(Some(Self { ctx: ctx.clone(), pool, count }))
    }

    /// Records the reset of every query (before the first write in a command buffer).
    pub fn reset(&self, rec: &mut Recorder) {
        // SAFETY: cmd is recording outside a render pass.
        unsafe { rec.device().cmd_reset_query_pool(rec.command_buffer(), self.pool, 0, self.count) };
        let count = self.count;
        rec.describe(|_| TraceCommand::ResetQueryPool { count });
    }

    /// Queries in the pool.
    pub fn count(&self) -> u32 {
        self.count
    }

    /// Records timestamp `index` once all prior work has passed `stage`.
    pub fn write(&self, rec: &mut Recorder, stage: vk::PipelineStageFlags2, index: u32) {
        // SAFETY: index < count; the query was reset in this command buffer.
        unsafe { rec.device().cmd_write_timestamp2(rec.command_buffer(), stage, self.pool, index) };
        rec.describe(|_| TraceCommand::WriteTimestamp2 { query: index, stage: crate::vk::record::stage_name(stage) });
    }

    /// Nanoseconds between timestamps `from` and `to`: raw ticks masked to
    /// `timestampValidBits`, scaled by `timestampPeriod` (ns per tick). `wait`: after the
    /// submission's fence, waiting for the results; without it, a frame that has not
    /// completed (a host's, whose submission the renderer cannot see) is an error.
    pub fn elapsed_ns(&self, from: u32, to: u32, wait: bool) -> Result<u64> {
        let ticks = self.ticks(from.max(to), wait)?;
        Ok(self.ns_between(ticks[from as usize], ticks[to as usize]))
    }

    /// Nanoseconds from timestamp 0 to each of `1..=last`, after the frame: the per-pass
    /// timings.
    pub fn all_ns(&self, last: u32, wait: bool) -> Result<Vec<u64>> {
        let last = last.min(self.count.saturating_sub(1));
        let ticks = self.ticks(last, wait)?;
        Ok((1..=last as usize).map(|i| self.ns_between(ticks[0], ticks[i])).collect())
    }

    /// Raw results of queries `0..=last` (only those: the pool may be larger than a frame
    /// wrote, and unwritten queries are never available).
    fn ticks(&self, last: u32, wait: bool) -> Result<Vec<u64>> {
        let mut ticks = vec![0u64; (last + 1).min(self.count) as usize];
        let flags = if wait {
            vk::QueryResultFlags::TYPE_64 | vk::QueryResultFlags::WAIT
        } else {
            vk::QueryResultFlags::TYPE_64
        };
        // SAFETY: with WAIT, the submission that wrote the queries has completed (fence
        // waited); without it the call only reads what is available. The queries were reset
        // and written by that submission.
        match unsafe { self.ctx.device.get_query_pool_results(self.pool, 0, &mut ticks, flags) } {
            Ok(()) => Ok(ticks),
            Err(vk::Result::NOT_READY) => Err(crate::error::Error::InvalidFrameTarget(
                "the frame has not completed yet (or was never submitted): wait for its submission first".into(),
            )),
            Err(result) => Err(crate::error::Error::Vulkan { call: "vkGetQueryPoolResults", result }),
        }
    }

    /// `b − a` in ns; a counter narrower than 64 bits may wrap once within the interval.
    fn ns_between(&self, a: u64, b: u64) -> u64 {
        let bits = self.ctx.info.timestamp_valid_bits;
        let mask = if bits >= 64 { u64::MAX } else { (1u64 << bits) - 1 };
        let delta = (b & mask).wrapping_sub(a & mask) & mask;
        (delta as f64 * self.ctx.info.limits.timestamp_period as f64).round() as u64
    }
}

impl Drop for TimestampQueries {
    fn drop(&mut self) {
        // SAFETY: no pending submission uses the pool.
        unsafe { self.ctx.device.destroy_query_pool(self.pool, None) };
        self.ctx.forget_object(vk::Handle::as_raw(self.pool));
    }
}
