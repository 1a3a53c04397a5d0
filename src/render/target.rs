//! The per-size resources of a render: result image, sample counters, uniform block.

use std::sync::Arc;

use crate::error::{Error, Result};
use crate::render::params::RenderParams;
use crate::vk::memory::MemoryLocation;
use crate::vk::raw as vk;
use crate::vk::transfer::{ReadbackBuffer, ReadbackImage};
use crate::vk::{Buffer, GpuContext};

/// Result image (RGBA32F), per-pixel sample counts and the uniform block of one image size.
pub struct RenderTarget {
    /// Image width.
    pub width: u32,
    /// Image height.
    pub height: u32,
    /// The RGBA32F result.
    pub result: ReadbackImage,
    /// One u32 per pixel: samples taken.
    pub sample_counts: ReadbackBuffer,
    /// The `RenderParams` uniform block.
    pub params: Buffer,
    /// The `FeatureParams` uniform block.
    pub features: Buffer,
}

impl RenderTarget {
    /// Creates the target after checking the size.
    pub fn new(ctx: &Arc<GpuContext>, width: u32, height: u32) -> Result<Self> {
        Self::create(ctx, width, height, false)
    }

    /// A target whose result image and sample counters can also be cleared by transfer
    /// commands (TRANSFER_DST usage), for passes that write only part of the image.
    pub fn new_clearable(ctx: &Arc<GpuContext>, width: u32, height: u32) -> Result<Self> {
        Self::create(ctx, width, height, true)
    }

    fn create(ctx: &Arc<GpuContext>, width: u32, height: u32, clearable: bool) -> Result<Self> {
        if width == 0 || height == 0 {
            return Err(Error::InvalidSettings(format!("image size {width}x{height} has a zero side")));
        }
        let pixels = width as u64 * height as u64;
        Ok(Self {
            width,
            height,
            result: ReadbackImage::with_usage(
                ctx,
                width,
                height,
                vk::Format::R32G32B32A32_SFLOAT,
                if clearable { vk::ImageUsageFlags::TRANSFER_DST } else { vk::ImageUsageFlags::empty() },
                "result image",
            )?,
            sample_counts: ReadbackBuffer::with_usage(
                ctx,
                pixels * 4,
                if clearable { vk::BufferUsageFlags::TRANSFER_DST } else { vk::BufferUsageFlags::empty() },
                "sample counters",
            )?,
            params: Buffer::new(
                ctx,
                std::mem::size_of::<RenderParams>() as u64,
                vk::BufferUsageFlags::UNIFORM_BUFFER,
                MemoryLocation::Host,
                "render parameters",
            )?,
            features: Buffer::new(
                ctx,
                std::mem::size_of::<crate::render::params::FeatureParams>() as u64,
                vk::BufferUsageFlags::UNIFORM_BUFFER,
                MemoryLocation::Host,
                "feature parameters",
            )?,
        })
    }

    /// Returns the cached target if it has this size, else replaces it.
    pub fn reuse_or_create<'a>(
        ctx: &Arc<GpuContext>,
        slot: &'a mut Option<RenderTarget>,
        width: u32,
        height: u32,
    ) -> Result<&'a mut RenderTarget> {
        if slot.as_ref().is_none_or(|t| t.width != width || t.height != height) {
            *slot = None;
            *slot = Some(RenderTarget::new(ctx, width, height)?);
        }
        slot.as_mut().ok_or_else(|| Error::Unsupported("render target".into()))
    }

    /// Writes the uniform block (host-visible; visible to the next submission).
    pub fn write_params(&mut self, params: &RenderParams) -> Result<()> {
        self.params.write_bytes(params.as_bytes())
    }

    /// Writes the feature uniform block.
    pub fn write_features(&mut self, features: &crate::render::params::FeatureParams) -> Result<()> {
        self.features.write_bytes(features.as_bytes())
    }

    /// Reads pixels and the total sample count, after the fence.
    pub fn read(&self) -> Result<(Vec<[f32; 4]>, u64)> {
        let bytes = self.result.read()?;
        let pixels = bytes
            .chunks_exact(16)
            .map(|c| {
                let f = |i: usize| f32::from_ne_bytes([c[i], c[i + 1], c[i + 2], c[i + 3]]);
                [f(0), f(4), f(8), f(12)]
            })
            .collect();
        let counts = self.sample_counts.read()?;
        let samples = counts.chunks_exact(4).map(|c| u32::from_ne_bytes([c[0], c[1], c[2], c[3]]) as u64).sum();
        Ok((pixels, samples))
    }
}
