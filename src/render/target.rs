//! The per-size resources of a frame: result image, sample counters, uniform blocks.

use std::sync::Arc;

use crate::error::{Error, Result};
use crate::render::params::{FeatureParams, RenderParams};
use crate::vk::memory::MemoryLocation;
use crate::vk::raw as vk;
use crate::vk::transfer::{ReadbackBuffer, ReadbackImage};
use crate::vk::{Buffer, GpuContext, Image, ImageDesc};

/// Where a frame's result goes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ResultUse {
    /// Read back to the host after the renderer's own submission.
    Readback,
    /// Blitted into a host application's image inside the host's command buffer.
    Blit,
}

/// The RGBA32F image the shaders write.
pub enum ResultImage {
    /// Copied (or mapped) to the host.
    Readback(ReadbackImage),
    /// Device-local, the source of the blit into the host's image.
    Blit(Image),
}

impl ResultImage {
    /// The storage image the passes write.
    pub fn image(&self) -> &Image {
        match self {
            ResultImage::Readback(r) => r.image(),
            ResultImage::Blit(i) => i,
        }
    }
}

/// Result image (RGBA32F), per-pixel sample counts and the uniform blocks of one image size.
pub struct RenderTarget {
    /// Image width.
    pub width: u32,
    /// Image height.
    pub height: u32,
    /// The RGBA32F result.
    pub result: ResultImage,
    /// One u32 per pixel: samples taken.
    pub sample_counts: ReadbackBuffer,
    /// The `RenderParams` uniform block.
    pub params: Buffer,
    /// The `FeatureParams` uniform block.
    pub features: Buffer,
}

impl RenderTarget {
    /// Creates the target after checking the size. The result image and the sample counters
    /// can also be cleared by transfer commands (TRANSFER_DST usage), for the slice path, which
    /// writes only part of the image.
    pub fn new(ctx: &Arc<GpuContext>, width: u32, height: u32, usage: ResultUse) -> Result<Self> {
        if width == 0 || height == 0 {
            return Err(Error::InvalidSettings(format!("image size {width}x{height} has a zero side")));
        }
        let pixels = width as u64 * height as u64;
        let result = match usage {
            ResultUse::Readback => ResultImage::Readback(ReadbackImage::with_usage(
                ctx,
                width,
                height,
                vk::Format::R32G32B32A32_SFLOAT,
                vk::ImageUsageFlags::TRANSFER_DST,
                "result image",
            )?),
            ResultUse::Blit => ResultImage::Blit(Image::new(
                ctx,
                ImageDesc {
                    image_type: vk::ImageType::TYPE_2D,
                    format: vk::Format::R32G32B32A32_SFLOAT,
                    extent: vk::Extent3D { width, height, depth: 1 },
                    usage: vk::ImageUsageFlags::STORAGE
                        | vk::ImageUsageFlags::TRANSFER_SRC
                        | vk::ImageUsageFlags::TRANSFER_DST,
                    tiling: vk::ImageTiling::OPTIMAL,
                    location: MemoryLocation::Device,
                },
                "result image (blit source)",
            )?),
        };
        Ok(Self {
            width,
            height,
            result,
            sample_counts: ReadbackBuffer::with_usage(
                ctx,
                pixels * 4,
                vk::BufferUsageFlags::TRANSFER_DST,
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
                std::mem::size_of::<FeatureParams>() as u64,
                vk::BufferUsageFlags::UNIFORM_BUFFER,
                MemoryLocation::Host,
                "feature parameters",
            )?,
        })
    }

    /// What the result is for.
    pub fn result_use(&self) -> ResultUse {
        match self.result {
            ResultImage::Readback(_) => ResultUse::Readback,
            ResultImage::Blit(_) => ResultUse::Blit,
        }
    }

    /// Writes the uniform block (host-visible; visible to the next submission).
    pub fn write_params(&mut self, params: &RenderParams) -> Result<()> {
        self.params.write_bytes(params.as_bytes())
    }

    /// Writes the feature uniform block.
    pub fn write_features(&mut self, features: &FeatureParams) -> Result<()> {
        self.features.write_bytes(features.as_bytes())
    }

    /// The total sample count, after the frame completed.
    pub fn read_samples(&self) -> Result<u64> {
        let counts = self.sample_counts.read()?;
        Ok(counts.chunks_exact(4).map(|c| u32::from_ne_bytes([c[0], c[1], c[2], c[3]]) as u64).sum())
    }

    /// Reads pixels and the total sample count, after the fence.
    pub fn read(&self) -> Result<(Vec<[f32; 4]>, u64)> {
        let ResultImage::Readback(result) = &self.result else {
            return Err(Error::Unsupported("this frame's result was blitted, not read back".into()));
        };
        let bytes = result.read()?;
        let pixels = bytes
            .chunks_exact(16)
            .map(|c| {
                let f = |i: usize| f32::from_ne_bytes([c[i], c[i + 1], c[i + 2], c[i + 3]]);
                [f(0), f(4), f(8), f(12)]
            })
            .collect();
        Ok((pixels, self.read_samples()?))
    }
}
