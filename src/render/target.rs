//! The per-size resources of a frame: result image, sample counters, uniform blocks.

use std::sync::Arc;

use crate::error::{Error, Result};
use crate::render::params::{FeatureParams, RenderParams};
use crate::vk::memory::MemoryLocation;
use crate::vk::raw as vk;
use crate::vk::transfer::{box_copy, ReadbackBuffer, ReadbackImage};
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

/// Rows of background texels [`RenderTarget::background`] holds: the pixels outside a frame's
/// dispatched rectangle are copied from it in strips of at most this many rows.
pub const BACKGROUND_ROWS: u32 = 8;

/// Bytes of one RGBA32F texel.
const TEXEL_BYTES: u64 = 16;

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
    /// `width × min(height, BACKGROUND_ROWS)` RGBA32F texels of one colour, host-written: the
    /// source of the copy that gives the pixels outside a frame's dispatched rectangle what a
    /// missing ray gives. On lavapipe a copy of those rows costs about half a clear of the whole
    /// image per pixel (docs/performance.md, technique 13), and it writes only them.
    pub background: Buffer,
    /// The colour [`Self::background`] holds, once written.
    background_color: Option<[f32; 4]>,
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
            background: Buffer::new(
                ctx,
                width as u64 * height.min(BACKGROUND_ROWS) as u64 * TEXEL_BYTES,
                vk::BufferUsageFlags::TRANSFER_SRC,
                MemoryLocation::Host,
                "background rows",
            )?,
            background_color: None,
        })
    }

    /// Writes `color` into [`Self::background`] unless it holds it already (host-coherent: the
    /// next submission sees it). Like the uniform blocks, it must not be rewritten while a frame
    /// that reads it is in flight.
    pub fn write_background(&mut self, color: [f32; 4]) -> Result<()> {
        if self.background_color == Some(color) {
            return Ok(());
        }
        let texel: Vec<u8> = color.iter().flat_map(|c| c.to_ne_bytes()).collect();
        let bytes = texel.repeat((self.background.size() / TEXEL_BYTES) as usize);
        self.background.write_bytes(&bytes)?;
        self.background_color = Some(color);
        Ok(())
    }

    /// The copies from [`Self::background`] that fill `outside` (rectangles inside the image):
    /// each in strips of at most [`BACKGROUND_ROWS`] rows, read tightly packed from the buffer's
    /// start. Returns the regions and the bytes they copy.
    pub fn background_regions(&self, outside: &[crate::render::slice::PixelRect]) -> (Vec<vk::BufferImageCopy>, u64) {
        let mut regions = Vec::new();
        let mut bytes = 0;
        for r in outside {
            let mut y = r.y0;
            while y < r.y1 {
                let rows = (r.y1 - y).min(BACKGROUND_ROWS);
                regions.push(box_copy(0, [r.x0, y, 0], [r.width(), rows, 1]));
                bytes += r.width() as u64 * rows as u64 * TEXEL_BYTES;
                y += rows;
            }
        }
        (regions, bytes)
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
