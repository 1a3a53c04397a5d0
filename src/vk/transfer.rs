//! Moving data between host and device: a staged path that works everywhere, and a direct
//! path (mapping the resource itself) where memory and tiling allow.
//!
//! Lavapipe has one memory type, device-local, host-visible and coherent, so it forgives a
//! missing copy or invalidate: the tests run both paths on it.

use std::sync::Arc;

use ash::vk;

use crate::error::{Error, Result};
use crate::vk::buffer::Buffer;
use crate::vk::command::{buffer_barrier, image_barrier, Access};
use crate::vk::context::{GpuContext, TransferMode};
use crate::vk::image::{format_features, texel_size, Image, ImageDesc};
use crate::vk::memory::MemoryLocation;
use crate::vk::record::Recorder;

/// Which path a transfer took.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum TransferPath {
    /// Through a staging buffer and a copy command.
    Staged,
    /// By mapping the resource itself.
    Direct,
}

/// Decides the path for an image: direct needs a LINEAR image of this kind in host-visible
/// memory with `features`; `Auto` also wants unified memory, since on a discrete GPU a linear
/// image in host memory is slow to sample.
fn image_path(
    ctx: &GpuContext,
    desc: &ImageDesc,
    features: vk::FormatFeatureFlags,
    what: &str,
) -> Result<TransferPath> {
    let linear = ImageDesc { tiling: vk::ImageTiling::LINEAR, location: MemoryLocation::Host, ..*desc };
    let direct_possible = format_features(ctx, desc.format, vk::ImageTiling::LINEAR).contains(features)
        && Image::check_supported(ctx, &linear, what).is_ok();
    match ctx.transfer_mode() {
        TransferMode::Staged => Ok(TransferPath::Staged),
        TransferMode::Direct if direct_possible => Ok(TransferPath::Direct),
        TransferMode::Direct => Err(Error::Unsupported(format!(
            "direct transfer of {what}: no linear-tiled {:?} {:?} images with {features:?}",
            desc.format, desc.image_type
        ))),
        TransferMode::Auto if direct_possible && ctx.device_info().has_unified_memory() => Ok(TransferPath::Direct),
        TransferMode::Auto => Ok(TransferPath::Staged),
    }
}

/// Decides the path for a buffer the host reads back.
fn buffer_path(ctx: &GpuContext) -> TransferPath {
    match ctx.transfer_mode() {
        TransferMode::Staged => TransferPath::Staged,
        TransferMode::Direct => TransferPath::Direct,
        TransferMode::Auto if ctx.device_info().has_unified_memory() => TransferPath::Direct,
        TransferMode::Auto => TransferPath::Staged,
    }
}

/// Records a copy of a whole image in TRANSFER_SRC_OPTIMAL to the start of `buffer`.
fn record_image_to_buffer(rec: &mut Recorder, image: &Image, buffer: &Buffer) {
    rec.copy_image_to_buffer(image.handle(), buffer.handle(), image.desc().extent, buffer.size());
}

/// Reads a host-visible linear image's texels, tightly packed, honouring its row and depth
/// pitch. Call after the fence of the submission that wrote it.
fn read_linear(image: &Image) -> Result<Vec<u8>> {
    let desc = image.desc();
    let row_bytes = desc.extent.width as usize * texel_size(desc.format)?;
    let layout = image.linear_layout();
    let allocation = image.allocation();
    allocation.invalidate()?;
    let mapped =
        allocation.mapped().ok_or_else(|| Error::Unsupported("linear image memory is not host-visible".into()))?;
    let mut out = Vec::with_capacity(row_bytes * desc.extent.height as usize * desc.extent.depth as usize);
    for z in 0..desc.extent.depth as usize {
        for y in 0..desc.extent.height as usize {
            let start = layout.offset as usize + z * layout.depth_pitch as usize + y * layout.row_pitch as usize;
            out.extend_from_slice(&mapped[start..start + row_bytes]);
        }
    }
    Ok(out)
}

/// Copies tightly packed texel rows into a mapped linear image, honouring its row and depth
/// pitch.
fn write_linear(image: &mut Image, bytes: &[u8]) -> Result<()> {
    let layout = image.linear_layout();
    let desc = *image.desc();
    let row_bytes = desc.extent.width as usize * texel_size(desc.format)?;
    let mapped = image
        .allocation_mut()
        .mapped_mut()
        .ok_or_else(|| Error::Unsupported("linear image memory is not host-visible".into()))?;
    for z in 0..desc.extent.depth as usize {
        for y in 0..desc.extent.height as usize {
            let src = (z * desc.extent.height as usize + y) * row_bytes;
            let dst = layout.offset as usize + z * layout.depth_pitch as usize + y * layout.row_pitch as usize;
            mapped[dst..dst + row_bytes].copy_from_slice(&bytes[src..src + row_bytes]);
        }
    }
    image.allocation().flush()
}

/// Creates an image for sampling in compute shaders, filled with `bytes` (tightly packed,
/// x fastest), and leaves it in SHADER_READ_ONLY_OPTIMAL.
pub fn create_sampled_image(
    ctx: &Arc<GpuContext>,
    image_type: vk::ImageType,
    format: vk::Format,
    extent: vk::Extent3D,
    features: vk::FormatFeatureFlags,
    bytes: &[u8],
    what: &str,
) -> Result<(Image, TransferPath)> {
    create_sampled_image_on(ctx, (image_type, format, extent), features, bytes, what, None, ImageRead::Sampled)
}

/// How shaders read an uploaded image.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ImageRead {
    /// Through a sampler: SAMPLED usage, left in SHADER_READ_ONLY_OPTIMAL.
    Sampled,
    /// As a storage image (`imageLoad`): STORAGE usage, left in GENERAL.
    Storage,
    /// Both ways (one pipeline samples it, another loads it): SAMPLED and STORAGE usage, left
    /// in GENERAL, which both descriptor types accept.
    SampledAndStorage,
}

/// [`create_sampled_image`] for an image shaders read with `imageLoad` (see [`ImageRead::Storage`]).
pub fn create_storage_read_image(
    ctx: &Arc<GpuContext>,
    (image_type, format, extent): (vk::ImageType, vk::Format, vk::Extent3D),
    bytes: &[u8],
    what: &str,
) -> Result<Image> {
    let features = vk::FormatFeatureFlags::STORAGE_IMAGE;
    let (image, _) =
        create_sampled_image_on(ctx, (image_type, format, extent), features, bytes, what, None, ImageRead::Storage)?;
    Ok(image)
}

/// [`create_sampled_image`] for an image shaders read both through a sampler and with
/// `imageLoad` (see [`ImageRead::SampledAndStorage`]); `features`: what the sampling needs
/// besides (a linear filter).
pub fn create_sampled_storage_image(
    ctx: &Arc<GpuContext>,
    (image_type, format, extent): (vk::ImageType, vk::Format, vk::Extent3D),
    features: vk::FormatFeatureFlags,
    bytes: &[u8],
    what: &str,
) -> Result<Image> {
    let features = features | vk::FormatFeatureFlags::STORAGE_IMAGE;
    let (image, _) = create_sampled_image_on(
        ctx,
        (image_type, format, extent),
        features,
        bytes,
        what,
        None,
        ImageRead::SampledAndStorage,
    )?;
    Ok(image)
}

/// [`create_sampled_image`]: `path` forces a transfer path, else the context's choice for the format.
fn create_sampled_image_on(
    ctx: &Arc<GpuContext>,
    (image_type, format, extent): (vk::ImageType, vk::Format, vk::Extent3D),
    features: vk::FormatFeatureFlags,
    bytes: &[u8],
    what: &str,
    path: Option<TransferPath>,
    read: ImageRead,
) -> Result<(Image, TransferPath)> {
    let expected = extent.width as usize * extent.height as usize * extent.depth as usize * texel_size(format)?;
    if bytes.len() != expected {
        return Err(Error::InvalidVolume(format!("{what}: {} bytes given, {expected} expected", bytes.len())));
    }
    let (read_usage, final_layout, read_access) = match read {
        ImageRead::Sampled => {
            (vk::ImageUsageFlags::SAMPLED, vk::ImageLayout::SHADER_READ_ONLY_OPTIMAL, Access::COMPUTE_SAMPLED_READ)
        }
        ImageRead::Storage => (vk::ImageUsageFlags::STORAGE, vk::ImageLayout::GENERAL, Access::COMPUTE_STORAGE_READ),
        ImageRead::SampledAndStorage => (
            vk::ImageUsageFlags::SAMPLED | vk::ImageUsageFlags::STORAGE,
            vk::ImageLayout::GENERAL,
            Access::COMPUTE_SAMPLED_OR_STORAGE_READ,
        ),
    };
    let base = ImageDesc {
        image_type,
        format,
        extent,
        usage: read_usage,
        tiling: vk::ImageTiling::OPTIMAL,
        location: MemoryLocation::Device,
    };
    let path = match path {
        Some(p) => {
            let optimal = crate::vk::image::format_features(ctx, format, vk::ImageTiling::OPTIMAL);
            let needed = features | vk::FormatFeatureFlags::SAMPLED_IMAGE;
            if !optimal.contains(needed) {
                return Err(Error::Unsupported(format!("{what}: {format:?} with optimal tiling lacks {needed:?}")));
            }
            p
        }
        None => image_path(ctx, &base, features | vk::FormatFeatureFlags::SAMPLED_IMAGE, what)?,
    };
    match path {
        TransferPath::Direct => {
            let desc = ImageDesc { tiling: vk::ImageTiling::LINEAR, location: MemoryLocation::Host, ..base };
            let mut image = Image::new(ctx, desc, what)?;
            write_linear(&mut image, bytes)?;
            ctx.submit_setup(
                || format!("upload of {what} (direct)"),
                |rec| {
                    // PREINITIALIZED keeps the host-written texels through the transition.
                    image_barrier(
                        rec,
                        "upload: host-written linear image to sampled",
                        image.handle(),
                        vk::ImageLayout::PREINITIALIZED,
                        final_layout,
                        Access::HOST_WRITE,
                        read_access,
                    );
                    Ok(())
                },
            )?;
            Ok((image, TransferPath::Direct))
        }
        TransferPath::Staged => {
            // TRANSFER_SRC too, so the upload can be verified by reading it back.
            let desc = ImageDesc {
                usage: read_usage | vk::ImageUsageFlags::TRANSFER_DST | vk::ImageUsageFlags::TRANSFER_SRC,
                ..base
            };
            let image = Image::new(ctx, desc, what)?;
            let mut staging = Buffer::new(
                ctx,
                bytes.len() as u64,
                vk::BufferUsageFlags::TRANSFER_SRC,
                MemoryLocation::Host,
                &format!("staging buffer for {what}"),
            )?;
            staging.write_bytes(bytes)?;
            ctx.submit_setup(
                || format!("upload of {what} (staged)"),
                |rec| {
                    image_barrier(
                        rec,
                        "upload: discard, then copy into",
                        image.handle(),
                        vk::ImageLayout::UNDEFINED,
                        vk::ImageLayout::TRANSFER_DST_OPTIMAL,
                        Access::NONE,
                        Access::TRANSFER_WRITE,
                    );
                    rec.copy_buffer_to_image(staging.handle(), image.handle(), extent, bytes.len() as u64);
                    image_barrier(
                        rec,
                        "upload: copied image to sampled",
                        image.handle(),
                        vk::ImageLayout::TRANSFER_DST_OPTIMAL,
                        final_layout,
                        Access::TRANSFER_WRITE,
                        read_access,
                    );
                    Ok(())
                },
            )?;
            Ok((image, TransferPath::Staged))
        }
    }
}

/// Staging bytes an upload by regions gathers before it submits their copies.
const REGION_STAGING_BYTES: usize = 32 << 20;

/// An optimal-tiling sampled image (a copy target for later copies too) filled region by
/// region: `fill` hands its sink each region's first texel, extent and texels (x fastest), and
/// the copies go out through a staging buffer of about [`REGION_STAGING_BYTES`], so the host
/// never holds the whole image. Texels no region covers are undefined. Ends in
/// SHADER_READ_ONLY_OPTIMAL.
pub fn create_image_by_regions(
    ctx: &Arc<GpuContext>,
    (image_type, format, extent): (vk::ImageType, vk::Format, vk::Extent3D),
    what: &str,
    fill: impl FnOnce(&mut dyn FnMut([u32; 3], [u32; 3], &[u8]) -> Result<()>) -> Result<()>,
) -> Result<Image> {
    let needed = vk::FormatFeatureFlags::SAMPLED_IMAGE | vk::FormatFeatureFlags::TRANSFER_DST;
    if !crate::vk::image::format_features(ctx, format, vk::ImageTiling::OPTIMAL).contains(needed) {
        return Err(Error::Unsupported(format!("{what}: {format:?} with optimal tiling lacks {needed:?}")));
    }
    let texel = texel_size(format)?;
    let desc = ImageDesc {
        image_type,
        format,
        extent,
        usage: vk::ImageUsageFlags::SAMPLED | vk::ImageUsageFlags::TRANSFER_DST | vk::ImageUsageFlags::TRANSFER_SRC,
        tiling: vk::ImageTiling::OPTIMAL,
        location: MemoryLocation::Device,
    };
    let image = Image::new(ctx, desc, what)?;
    ctx.submit_setup(
        || format!("upload of {what} by regions: layout"),
        |rec| {
            image_barrier(
                rec,
                "upload by regions: discard, then copy into",
                image.handle(),
                vk::ImageLayout::UNDEFINED,
                vk::ImageLayout::TRANSFER_DST_OPTIMAL,
                Access::NONE,
                Access::TRANSFER_WRITE,
            );
            Ok(())
        },
    )?;
    let mut uploader =
        RegionUploader { ctx, image: image.handle(), what, staging: None, bytes: Vec::new(), regions: Vec::new() };
    fill(&mut |origin, size, texels| {
        let count = size.iter().map(|&s| s as usize).product::<usize>() * texel;
        let inside = (0..3).all(|a| {
            let limit = [extent.width, extent.height, extent.depth][a] as u64;
            origin[a] as u64 + size[a] as u64 <= limit
        });
        if texels.len() != count || !inside {
            return Err(Error::InvalidSettings(format!(
                "{what}: region {origin:?} + {size:?} with {} bytes does not fit the image",
                texels.len()
            )));
        }
        uploader.add(origin, size, texels)
    })?;
    uploader.flush()?;
    ctx.submit_setup(
        || format!("upload of {what} by regions: to sampled"),
        |rec| {
            // Every copy before it on the queue is in this barrier's first scope.
            image_barrier(
                rec,
                "upload by regions: copied image to sampled",
                image.handle(),
                vk::ImageLayout::TRANSFER_DST_OPTIMAL,
                vk::ImageLayout::SHADER_READ_ONLY_OPTIMAL,
                Access::TRANSFER_WRITE,
                Access::COMPUTE_SAMPLED_READ,
            );
            Ok(())
        },
    )?;
    Ok(image)
}

/// The copy of a box of `size` texels at `origin` of a colour image from tightly packed texels
/// (x fastest) at `buffer_offset`.
pub fn box_copy(buffer_offset: u64, origin: [u32; 3], size: [u32; 3]) -> vk::BufferImageCopy {
    let [x, y, z] = origin.map(|c| c as i32);
    vk::BufferImageCopy::default()
        .buffer_offset(buffer_offset)
        .buffer_row_length(size[0])
        .buffer_image_height(size[1])
        .image_subresource(vk::ImageSubresourceLayers {
            aspect_mask: vk::ImageAspectFlags::COLOR,
            mip_level: 0,
            base_array_layer: 0,
            layer_count: 1,
        })
        .image_offset(vk::Offset3D { x, y, z })
        .image_extent(vk::Extent3D { width: size[0], height: size[1], depth: size[2] })
}

/// The regions of [`create_image_by_regions`] gathered until their bytes reach the staging size.
struct RegionUploader<'a> {
    ctx: &'a Arc<GpuContext>,
    image: vk::Image,
    what: &'a str,
    staging: Option<Buffer>,
    bytes: Vec<u8>,
    regions: Vec<vk::BufferImageCopy>,
}

impl RegionUploader<'_> {
    fn add(&mut self, origin: [u32; 3], size: [u32; 3], texels: &[u8]) -> Result<()> {
        // Copy offsets a multiple of 4 (and so of every texel size used) on any queue.
        self.bytes.resize(self.bytes.len().next_multiple_of(4), 0);
        self.regions.push(box_copy(self.bytes.len() as u64, origin, size));
        self.bytes.extend_from_slice(texels);
        if self.bytes.len() >= REGION_STAGING_BYTES {
            self.flush()?;
        }
        Ok(())
    }

    /// Copies the gathered regions and waits for them, reusing the staging buffer.
    fn flush(&mut self) -> Result<()> {
        if self.regions.is_empty() {
            return Ok(());
        }
        let len = self.bytes.len() as u64;
        if self.staging.as_ref().is_none_or(|b| b.size() < len) {
            self.staging = None;
            let name = format!("staging buffer for {}", self.what);
            self.staging =
                Some(Buffer::new(self.ctx, len, vk::BufferUsageFlags::TRANSFER_SRC, MemoryLocation::Host, &name)?);
        }
        let staging = self.staging.as_mut().ok_or_else(|| Error::Unsupported("region staging".into()))?;
        staging.write_bytes(&self.bytes)?;
        let (buffer, image, regions) = (staging.handle(), self.image, &self.regions);
        self.ctx.submit_setup(
            || format!("upload of {} by regions: {} copies", self.what, regions.len()),
            |rec| {
                rec.copy_buffer_to_image_regions(buffer, image, regions, len);
                Ok(())
            },
        )?;
        self.bytes.clear();
        self.regions.clear();
        Ok(())
    }
}

/// A 2D storage image that compute shaders write and the host reads back after the fence.
pub struct ReadbackImage {
    image: Image,
    staging: Option<Buffer>,
    path: TransferPath,
}

impl ReadbackImage {
    /// Creates the image (and its staging buffer on the staged path).
    pub fn new(ctx: &Arc<GpuContext>, width: u32, height: u32, format: vk::Format, what: &str) -> Result<Self> {
        Self::with_usage(ctx, width, height, format, vk::ImageUsageFlags::empty(), what)
    }

    /// Like [`ReadbackImage::new`], with `extra_usage` on top of STORAGE (e.g. TRANSFER_DST for
    /// a pass that clears the image first). The direct path is taken only where linear images
    /// support the extra usage too.
    pub fn with_usage(
        ctx: &Arc<GpuContext>,
        width: u32,
        height: u32,
        format: vk::Format,
        extra_usage: vk::ImageUsageFlags,
        what: &str,
    ) -> Result<Self> {
        let base = ImageDesc {
            image_type: vk::ImageType::TYPE_2D,
            format,
            extent: vk::Extent3D { width, height, depth: 1 },
            usage: vk::ImageUsageFlags::STORAGE | extra_usage,
            tiling: vk::ImageTiling::OPTIMAL,
            location: MemoryLocation::Device,
        };
        let mut features = vk::FormatFeatureFlags::STORAGE_IMAGE;
        if extra_usage.contains(vk::ImageUsageFlags::TRANSFER_DST) {
            features |= vk::FormatFeatureFlags::TRANSFER_DST;
        }
        let path = image_path(ctx, &base, features, what)?;
        Ok(match path {
            TransferPath::Direct => {
                let desc = ImageDesc { tiling: vk::ImageTiling::LINEAR, location: MemoryLocation::Host, ..base };
                Self { image: Image::new(ctx, desc, what)?, staging: None, path }
            }
            TransferPath::Staged => {
                let desc = ImageDesc { usage: base.usage | vk::ImageUsageFlags::TRANSFER_SRC, ..base };
                let bytes = width as u64 * height as u64 * texel_size(format)? as u64;
                let staging = Buffer::new(
                    ctx,
                    bytes,
                    vk::BufferUsageFlags::TRANSFER_DST,
                    MemoryLocation::Host,
                    &format!("readback buffer for {what}"),
                )?;
                Self { image: Image::new(ctx, desc, what)?, staging: Some(staging), path }
            }
        })
    }

    /// The storage image.
    pub fn image(&self) -> &Image {
        &self.image
    }

    /// Which path the readback takes.
    pub fn path(&self) -> TransferPath {
        self.path
    }

    /// Records what makes the shader's writes (made as `src`) readable by the host.
    pub fn record_copy_out(&self, rec: &mut Recorder, src: Access) {
        match &self.staging {
            None => image_barrier(
                rec,
                "readback: written linear image to host read",
                self.image.handle(),
                vk::ImageLayout::GENERAL,
                vk::ImageLayout::GENERAL,
                src,
                Access::HOST_READ,
            ),
            Some(staging) => {
                image_barrier(
                    rec,
                    "readback: written image to copy source",
                    self.image.handle(),
                    vk::ImageLayout::GENERAL,
                    vk::ImageLayout::TRANSFER_SRC_OPTIMAL,
                    src,
                    Access::TRANSFER_READ,
                );
                record_image_to_buffer(rec, &self.image, staging);
                buffer_barrier(
                    rec,
                    "readback: copied buffer to host read",
                    staging.handle(),
                    Access::TRANSFER_WRITE,
                    Access::HOST_READ,
                );
            }
        }
    }

    /// The texels, tightly packed, row 0 first. Call after the fence of the submission that
    /// recorded [`ReadbackImage::record_copy_out`].
    pub fn read(&self) -> Result<Vec<u8>> {
        let desc = self.image.desc();
        let row_bytes = desc.extent.width as usize * texel_size(desc.format)?;
        let rows = desc.extent.height as usize;
        match &self.staging {
            Some(staging) => Ok(staging.read_bytes()?[..row_bytes * rows].to_vec()),
            None => read_linear(&self.image),
        }
    }
}

/// A storage buffer that shaders write and the host reads after the fence.
pub struct ReadbackBuffer {
    buffer: Buffer,
    staging: Option<Buffer>,
}

impl ReadbackBuffer {
    /// Creates a storage buffer of `size` bytes (and a staging buffer on the staged path).
    pub fn new(ctx: &Arc<GpuContext>, size: u64, what: &str) -> Result<Self> {
        Self::with_usage(ctx, size, vk::BufferUsageFlags::empty(), what)
    }

    /// Like [`ReadbackBuffer::new`], with `extra_usage` on top of STORAGE_BUFFER (e.g.
    /// TRANSFER_DST for a pass that fills the buffer first).
    pub fn with_usage(ctx: &Arc<GpuContext>, size: u64, extra_usage: vk::BufferUsageFlags, what: &str) -> Result<Self> {
        let usage = vk::BufferUsageFlags::STORAGE_BUFFER | extra_usage;
        Ok(match buffer_path(ctx) {
            TransferPath::Direct => {
                Self { buffer: Buffer::new(ctx, size, usage, MemoryLocation::Host, what)?, staging: None }
            }
            TransferPath::Staged => Self {
                buffer: Buffer::new(
                    ctx,
                    size,
                    usage | vk::BufferUsageFlags::TRANSFER_SRC,
                    MemoryLocation::Device,
                    what,
                )?,
                staging: Some(Buffer::new(
                    ctx,
                    size,
                    vk::BufferUsageFlags::TRANSFER_DST,
                    MemoryLocation::Host,
                    &format!("readback buffer for {what}"),
                )?),
            },
        })
    }

    /// The storage buffer.
    pub fn buffer(&self) -> &Buffer {
        &self.buffer
    }

    /// Records what makes the shader's writes (made as `src`) readable by the host.
    pub fn record_copy_out(&self, rec: &mut Recorder, src: Access) {
        match &self.staging {
            None => buffer_barrier(
                rec,
                "readback: written buffer to host read",
                self.buffer.handle(),
                src,
                Access::HOST_READ,
            ),
            Some(staging) => {
                buffer_barrier(
                    rec,
                    "readback: written buffer to copy source",
                    self.buffer.handle(),
                    src,
                    Access::TRANSFER_READ,
                );
                rec.copy_buffer(self.buffer.handle(), staging.handle(), self.buffer.size());
                buffer_barrier(
                    rec,
                    "readback: copied buffer to host read",
                    staging.handle(),
                    Access::TRANSFER_WRITE,
                    Access::HOST_READ,
                );
            }
        }
    }

    /// The bytes, after the fence.
    pub fn read(&self) -> Result<&[u8]> {
        match &self.staging {
            Some(staging) => staging.read_bytes(),
            None => self.buffer.read_bytes(),
        }
    }
}

/// Reads back an image made by [`create_sampled_image`] (in SHADER_READ_ONLY_OPTIMAL),
/// [`create_storage_read_image`] or [`create_sampled_storage_image`] (in GENERAL), left in its layout, tightly packed: by mapping for
/// linear images, by a copy otherwise. Used to verify uploads.
pub fn download_uploaded_image(ctx: &Arc<GpuContext>, image: &Image) -> Result<Vec<u8>> {
    let desc = *image.desc();
    let both = vk::ImageUsageFlags::SAMPLED | vk::ImageUsageFlags::STORAGE;
    let (layout, read) = if desc.usage.contains(both) {
        (vk::ImageLayout::GENERAL, Access::COMPUTE_SAMPLED_OR_STORAGE_READ)
    } else if desc.usage.contains(vk::ImageUsageFlags::STORAGE) {
        (vk::ImageLayout::GENERAL, Access::COMPUTE_STORAGE_READ)
    } else {
        (vk::ImageLayout::SHADER_READ_ONLY_OPTIMAL, Access::COMPUTE_SAMPLED_READ)
    };
    let row_bytes = desc.extent.width as usize * texel_size(desc.format)?;
    let rows = desc.extent.height as usize * desc.extent.depth as usize;
    if desc.tiling == vk::ImageTiling::LINEAR {
        return read_linear(image);
    }
    let staging = Buffer::new(
        ctx,
        (row_bytes * rows) as u64,
        vk::BufferUsageFlags::TRANSFER_DST,
        MemoryLocation::Host,
        "image download buffer",
    )?;
    ctx.submit_and_wait(|rec| {
        image_barrier(
            rec,
            "download: shader-read image to copy source",
            image.handle(),
            layout,
            vk::ImageLayout::TRANSFER_SRC_OPTIMAL,
            read,
            Access::TRANSFER_READ,
        );
        record_image_to_buffer(rec, image, &staging);
        image_barrier(
            rec,
            "download: copy source back to shader reads",
            image.handle(),
            vk::ImageLayout::TRANSFER_SRC_OPTIMAL,
            layout,
            Access::TRANSFER_READ,
            read,
        );
        buffer_barrier(
            rec,
            "readback: copied buffer to host read",
            staging.handle(),
            Access::TRANSFER_WRITE,
            Access::HOST_READ,
        );
        Ok(())
    })?;
    Ok(staging.read_bytes()?.to_vec())
}
