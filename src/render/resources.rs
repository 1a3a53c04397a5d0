//! GPU copies of the volume and the transfer function, shared by both rendering paths.

use std::sync::Arc;

use crate::error::{Error, Result};
use crate::scene::{TransferFunction, Volume, VoxelData, VoxelType};
use crate::vk::raw as vk;
use crate::vk::transfer::{create_sampled_image, TransferPath};
use crate::vk::{GpuContext, Image, Sampler};

/// The Vulkan format a voxel type is stored in (each keeps its full precision).
pub fn volume_format(t: VoxelType) -> vk::Format {
    match t {
        VoxelType::U8 => vk::Format::R8_UNORM,
        VoxelType::U16 | VoxelType::I16 => vk::Format::R16_UNORM,
        VoxelType::F32 => vk::Format::R32_SFLOAT,
    }
}

/// Texel bytes for upload: u8 as is, u16 native, i16 offset binary (+32768, exact), f32.
pub fn volume_bytes(data: &VoxelData) -> Vec<u8> {
    match data {
        VoxelData::U8(v) => v.clone(),
        VoxelData::U16(v) => v.iter().flat_map(|x| x.to_ne_bytes()).collect(),
        VoxelData::I16(v) => v.iter().flat_map(|&x| ((x as i32 + 32768) as u16).to_ne_bytes()).collect(),
        VoxelData::F32(v) => v.iter().flat_map(|x| x.to_ne_bytes()).collect(),
    }
}

/// Checks a volume fits the device before anything is allocated: `maxImageDimension3D`, and
/// the bytes against the largest device-local heap.
pub fn check_volume_fits(ctx: &GpuContext, volume: &Volume) -> Result<()> {
    let limits = &ctx.device_info().limits;
    let dims = volume.dims();
    let max = limits.max_image_dimension3_d;
    if dims.iter().any(|&d| d > max) {
        return Err(Error::TooLarge {
            what: format!("volume `{}`", volume.name()),
            asked: format!("{}x{}x{} voxels", dims[0], dims[1], dims[2]),
            limit: format!("maxImageDimension3D = {max}"),
        });
    }
    let heap = ctx.device_info().device_local_heap_size();
    if volume.size_bytes() > heap {
        return Err(Error::TooLarge {
            what: format!("volume `{}`", volume.name()),
            asked: format!("{} bytes", volume.size_bytes()),
            limit: format!("{heap} bytes (largest device-local memory heap)"),
        });
    }
    Ok(())
}

/// The volume and transfer function on the GPU, with their samplers. Both paths bind these.
pub struct SceneResources {
    /// The 3D volume image.
    pub volume_image: Image,
    /// The 1D transfer-function table (RGBA32F: colour, extinction).
    pub transfer_function_image: Image,
    /// Linear, clamp-to-edge sampler.
    pub linear_sampler: Sampler,
    /// Nearest, clamp-to-edge sampler (for texelFetch-based manual filtering).
    pub nearest_sampler: Sampler,
    /// True when the device filters the volume's format linearly.
    pub volume_linear_filter: bool,
    /// True when the device filters RGBA32F linearly.
    pub transfer_function_linear_filter: bool,
    /// Entries in the transfer-function table.
    pub lut_resolution: u32,
    /// How the volume reached the device.
    pub volume_path: TransferPath,
    /// The volume on the host (the GPU image is a copy).
    pub volume: Volume,
    /// The transfer function on the host.
    pub transfer_function: TransferFunction,
    /// Unique per upload, so caches keyed on it (pre-integration tables) never go stale.
    pub id: u64,
    /// Per-brick occupancy for empty-space skipping, computed on first use.
    brick_grid: std::sync::OnceLock<crate::render::empty_space::BrickGrid>,
}

static NEXT_RESOURCES_ID: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(1);

fn filter_supported(ctx: &GpuContext, format: vk::Format) -> bool {
    crate::vk::image::format_features(ctx, format, vk::ImageTiling::OPTIMAL)
        .contains(vk::FormatFeatureFlags::SAMPLED_IMAGE_FILTER_LINEAR)
}

impl SceneResources {
    /// Uploads `volume` and a `lut_resolution`-entry table of `tf`.
    pub fn new(ctx: &Arc<GpuContext>, volume: &Volume, tf: &TransferFunction, lut_resolution: u32) -> Result<Self> {
        check_volume_fits(ctx, volume)?;
        let max_1d = ctx.device_info().limits.max_image_dimension1_d;
        if lut_resolution > max_1d || lut_resolution < 2 {
            return Err(Error::TooLarge {
                what: "transfer-function table".into(),
                asked: format!("{lut_resolution} entries"),
                limit: format!("2 ..= maxImageDimension1D = {max_1d}"),
            });
        }
        let format = volume_format(volume.voxel_type());
        let volume_linear_filter = filter_supported(ctx, format);
        let transfer_function_linear_filter = filter_supported(ctx, vk::Format::R32G32B32A32_SFLOAT);
        let filter_feature = |supported: bool| {
            if supported {
                vk::FormatFeatureFlags::SAMPLED_IMAGE_FILTER_LINEAR
            } else {
                vk::FormatFeatureFlags::empty()
            }
        };
        let dims = volume.dims();
        let (volume_image, volume_path) = create_sampled_image(
            ctx,
            vk::ImageType::TYPE_3D,
            format,
            vk::Extent3D { width: dims[0], height: dims[1], depth: dims[2] },
            filter_feature(volume_linear_filter),
            &volume_bytes(volume.data()),
            &format!("volume `{}`", volume.name()),
        )?;
        let table: Vec<u8> = tf.lookup_table(lut_resolution)?.iter().flatten().flat_map(|x| x.to_ne_bytes()).collect();
        let (transfer_function_image, _) = create_sampled_image(
            ctx,
            vk::ImageType::TYPE_1D,
            vk::Format::R32G32B32A32_SFLOAT,
            vk::Extent3D { width: lut_resolution, height: 1, depth: 1 },
            filter_feature(transfer_function_linear_filter),
            &table,
            "transfer-function table",
        )?;
        Ok(Self {
            volume_image,
            transfer_function_image,
            linear_sampler: Sampler::clamped(ctx, vk::Filter::LINEAR)?,
            nearest_sampler: Sampler::clamped(ctx, vk::Filter::NEAREST)?,
            volume_linear_filter,
            transfer_function_linear_filter,
            lut_resolution,
            volume_path,
            volume: volume.clone(),
            transfer_function: tf.clone(),
            id: NEXT_RESOURCES_ID.fetch_add(1, std::sync::atomic::Ordering::Relaxed),
            brick_grid: std::sync::OnceLock::new(),
        })
    }

    /// The brick occupancy of this volume under this transfer function (computed once, on the
    /// host, when a plan first asks).
    pub fn brick_grid(&self) -> &crate::render::empty_space::BrickGrid {
        self.brick_grid.get_or_init(|| {
            crate::render::empty_space::BrickGrid::new(
                &self.volume,
                &self.transfer_function,
                self.lut_resolution,
                crate::render::plan::brick_size_for(self.volume.dims()),
            )
        })
    }
}
