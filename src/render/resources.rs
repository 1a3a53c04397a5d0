//! GPU copies of the volume and the transfer function, shared by both rendering paths.

use std::sync::Arc;

use crate::error::{Error, Result};
use crate::render::bricks::{
    brick_plan, brick_source, default_brick_size, write_atlas, BrickLayout, BrickReason, BrickedTexels, VolumeStorage,
    DEFAULT_BUDGET_FRACTION,
};
use crate::render::empty_space::{BrickGrid, BrickRanges};
use crate::render::plan::StorageVolume;
use crate::scene::{TransferFunction, Volume, VoxelData, VoxelType};
use crate::vk::raw as vk;
use crate::vk::transfer::{
    create_image_by_regions, create_sampled_image, create_sampled_storage_image, create_storage_read_image,
    TransferPath,
};
use crate::vk::{GpuContext, Image, Sampler};

/// The Vulkan format a voxel type is stored in (each keeps its full precision).
pub fn volume_format(t: VoxelType) -> vk::Format {
    match t {
        VoxelType::U8 => vk::Format::R8_UNORM,
        VoxelType::U16 | VoxelType::I16 => vk::Format::R16_UNORM,
        VoxelType::F32 => vk::Format::R32_SFLOAT,
    }
}

/// The format of the neighbour-packed copy ([`crate::scene::Filtering::Packed`]): four channels
/// of the single-channel format.
pub fn packed_volume_format(t: VoxelType) -> vk::Format {
    match t {
        VoxelType::U8 => vk::Format::R8G8B8A8_UNORM,
        VoxelType::U16 | VoxelType::I16 => vk::Format::R16G16B16A16_UNORM,
        VoxelType::F32 => vk::Format::R32G32B32A32_SFLOAT,
    }
}

/// Texels of the neighbour-packed copy: texel (x, y, z) holds voxels (x, y), (x + 1, y),
/// (x, y + 1), (x + 1, y + 1) of slice z, clamped to the volume (the sampler's CLAMP_TO_EDGE),
/// each in [`volume_bytes`]' encoding.
pub fn packed_volume_bytes(volume: &Volume) -> Result<Vec<u8>> {
    Ok(packed_texels(&volume_bytes(volume.data()?), volume.dims()))
}

/// The neighbour-packed texels of single-channel texels `single` of `dims` (see
/// [`packed_volume_bytes`]); also of a brick atlas, whose slots' aprons make the pairs that
/// reach into the next slot unused.
pub fn packed_texels(single: &[u8], dims: [u32; 3]) -> Vec<u8> {
    let [nx, ny, nz] = dims.map(|d| d as usize);
    let size = single.len() / (nx * ny * nz).max(1);
    let mut packed = Vec::with_capacity(single.len() * 4);
    for z in 0..nz {
        for y in 0..ny {
            let (y0, y1) = (y, (y + 1).min(ny - 1));
            for x in 0..nx {
                let (x0, x1) = (x, (x + 1).min(nx - 1));
                for (xi, yi) in [(x0, y0), (x1, y0), (x0, y1), (x1, y1)] {
                    let at = (xi + nx * (yi + ny * z)) * size;
                    packed.extend_from_slice(&single[at..at + size]);
                }
            }
        }
    }
    packed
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

/// Checks a volume fits the device as one image before anything is allocated:
/// `maxImageDimension3D`, and the bytes against the largest device-local heap. (Volumes that do
/// not are bricked by [`SceneResources::with_storage`].)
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
    /// The 1D transfer-function table (RGBA32F: colour, extinction), in GENERAL: the ray caster
    /// loads it as a storage image, the slices sample it.
    pub transfer_function_image: Image,
    /// Linear, clamp-to-edge sampler.
    pub linear_sampler: Sampler,
    /// Nearest, clamp-to-edge sampler (for texelFetch-based manual filtering).
    pub nearest_sampler: Sampler,
    /// True when the device filters the volume's format linearly.
    pub volume_linear_filter: bool,
    /// True when the device filters RGBA32F linearly (the slices' sampler; else they lerp two
    /// texel fetches).
    pub transfer_function_linear_filter: bool,
    /// Entries in the transfer-function table.
    pub lut_resolution: u32,
    /// How the volume reached the device.
    pub volume_path: TransferPath,
    /// The volume on the host (the GPU image is a copy).
    pub volume: Volume,
    /// The transfer function on the host.
    pub transfer_function: TransferFunction,
    /// Unique per upload of the volume or the transfer function, so caches keyed on it
    /// (pre-integration tables, occupancy grids) never go stale.
    pub id: u64,
    /// Per-brick value ranges at the skipping grid's brick size, read from the volume once (they
    /// do not depend on the transfer function).
    brick_ranges: std::sync::OnceLock<crate::render::empty_space::BrickRanges>,
    /// Per-brick occupancy for empty-space skipping, computed on first use.
    brick_grid: std::sync::OnceLock<BrickGrid>,
    /// A streamed volume's occupancy per brick of its own bricks, computed on first use.
    stream_occupancy: std::sync::OnceLock<BrickGrid>,
    /// The neighbour-packed copy of the volume, uploaded when a plan first uses it.
    packed_volume: std::sync::OnceLock<Image>,
    /// Whether the packed copy fits (see [`SceneResources::packed_volume_fits`]).
    packed_fits: bool,
    /// How shaders read the packed copy (see [`SceneResources::packed_volume_storage`]).
    packed_storage: Option<StorageVolume>,
    /// The bricks, when the volume is bricked (`volume_image` is then their atlas).
    bricks: Option<BrickLayout>,
    /// The bricks' page table (RGBA32I per brick).
    page_table: Option<Image>,
    /// The memory budget the volume's images were fitted to, in bytes.
    memory_budget: u64,
    /// A streamed volume's source on the host.
    stream: Option<StreamSource>,
}

/// The host side of a streamed volume: per brick, the slot of its constant value (−1 for
/// bricks streamed in). Frames read the others from [`SceneResources::volume`] (memory or file).
pub(crate) struct StreamSource {
    /// Per brick (x fastest), its constant slot or −1.
    pub(crate) constant_slot: Vec<i32>,
}

/// A volume's texels in upload encoding ([`volume_bytes`]), read box by box from memory or from
/// its file.
pub(crate) struct VolumeTexels<'a>(pub(crate) &'a Volume);

impl crate::render::bricks::TexelSource for VolumeTexels<'_> {
    fn dims(&self) -> [u32; 3] {
        self.0.dims()
    }
    fn texel_bytes(&self) -> usize {
        self.0.voxel_type().size_bytes()
    }
    fn texel_box(&self, origin: [u32; 3], size: [u32; 3]) -> Result<Vec<u8>> {
        Ok(volume_bytes(&self.0.read_box(origin, size)?))
    }
}

/// Whether the neighbour-packed copy of an image of `single_bytes` can be made: its format is
/// sampled, it takes at most a quarter of the largest device-local heap, and with the
/// single-channel image beside it (`resident_bytes`, page table included) it fits the budget.
fn packed_fits(ctx: &GpuContext, volume: &Volume, single_bytes: u64, resident_bytes: u64, budget: u64) -> bool {
    let format = packed_volume_format(volume.voxel_type());
    let sampled = crate::vk::image::format_features(ctx, format, vk::ImageTiling::OPTIMAL)
        .contains(vk::FormatFeatureFlags::SAMPLED_IMAGE);
    let packed = single_bytes.saturating_mul(4);
    sampled
        && packed <= ctx.device_info().device_local_heap_size() / 4
        && resident_bytes.saturating_add(packed) <= budget
}

/// How shaders read the packed copy of a volume of these voxels: as a storage image for 16-bit
/// (with the device's extended storage formats) and f32 voxels, where the format allows;
/// `None`: by `texelFetch`. 8-bit copies stay fetched: llvmpipe inlines RGBA8 fetches, and their
/// storage read measured the same (docs/performance.md).
///
/// `VKDVR_PACKED_READ=fetch` (an A/B switch for docs/performance.md and the tests) keeps every
/// copy fetched.
fn packed_storage_read(ctx: &GpuContext, volume: &Volume) -> Option<StorageVolume> {
    if std::env::var("VKDVR_PACKED_READ").is_ok_and(|v| v == "fetch") {
        return None;
    }
    let (storage, needs_extended) = match volume.voxel_type() {
        VoxelType::U8 => return None,
        VoxelType::U16 | VoxelType::I16 => (StorageVolume::Rgba16, true),
        VoxelType::F32 => (StorageVolume::Rgba32F, false),
    };
    let format = packed_volume_format(volume.voxel_type());
    let usable = (!needs_extended || ctx.device_info().storage_extended_formats)
        && crate::vk::image::format_features(ctx, format, vk::ImageTiling::OPTIMAL)
            .contains(vk::FormatFeatureFlags::STORAGE_IMAGE);
    usable.then_some(storage)
}

/// The memory budget of `storage` on this device: the one asked for (at most the largest
/// device-local heap), else [`DEFAULT_BUDGET_FRACTION`] of that heap.
pub fn memory_budget(ctx: &GpuContext, storage: &VolumeStorage) -> u64 {
    let heap = ctx.device_info().device_local_heap_size();
    let (num, den) = DEFAULT_BUDGET_FRACTION;
    storage.memory_budget.map_or(heap / den * num, |b| b.min(heap))
}

/// Whether a volume is bricked under `storage` on this device, with the brick size and why.
pub fn bricking_for(ctx: &GpuContext, volume: &Volume, storage: &VolumeStorage) -> Option<(u32, BrickReason)> {
    let max_dimension = ctx.device_info().limits.max_image_dimension3_d;
    let budget = memory_budget(ctx, storage);
    if let Some(b) = storage.brick_size {
        Some((b, BrickReason::Requested))
    } else if volume.dims().iter().any(|&d| d > max_dimension) {
        Some((default_brick_size(volume.dims(), max_dimension), BrickReason::ImageLimit { max_dimension }))
    } else if volume.size_bytes() > budget {
        Some((default_brick_size(volume.dims(), max_dimension), BrickReason::Budget { budget }))
    } else if volume.is_out_of_core() {
        Some((default_brick_size(volume.dims(), max_dimension), BrickReason::OutOfCore))
    } else {
        None
    }
}

/// The transfer function's `resolution`-entry table (RGBA32F: colour, extinction) as a 1D image
/// read both ways (common.glsl: `sample_transfer_function`): the ray caster and the
/// pre-integration pass lerp two `imageLoad`s in f32, the slices sample it (with the linear
/// filter where `linear_filter`, else two texel fetches).
fn upload_table(ctx: &Arc<GpuContext>, tf: &TransferFunction, resolution: u32, linear_filter: bool) -> Result<Image> {
    let table: Vec<u8> = tf.lookup_table(resolution)?.iter().flatten().flat_map(|x| x.to_ne_bytes()).collect();
    let filter = if linear_filter {
        vk::FormatFeatureFlags::SAMPLED_IMAGE_FILTER_LINEAR
    } else {
        vk::FormatFeatureFlags::empty()
    };
    create_sampled_storage_image(
        ctx,
        (
            vk::ImageType::TYPE_1D,
            vk::Format::R32G32B32A32_SFLOAT,
            vk::Extent3D { width: resolution, height: 1, depth: 1 },
        ),
        filter,
        &table,
        "transfer-function table",
    )
}

static NEXT_RESOURCES_ID: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(1);

fn filter_supported(ctx: &GpuContext, format: vk::Format) -> bool {
    crate::vk::image::format_features(ctx, format, vk::ImageTiling::OPTIMAL)
        .contains(vk::FormatFeatureFlags::SAMPLED_IMAGE_FILTER_LINEAR)
}

impl SceneResources {
    /// Uploads `volume` and a `lut_resolution`-entry table of `tf`, with the default storage:
    /// one image where it fits the device and the default budget, else bricks.
    pub fn new(ctx: &Arc<GpuContext>, volume: &Volume, tf: &TransferFunction, lut_resolution: u32) -> Result<Self> {
        Self::with_storage(ctx, volume, tf, lut_resolution, &VolumeStorage::default())
    }

    /// Uploads a scene's volume and transfer function as its settings ask (table resolution,
    /// memory budget, brick size).
    pub fn for_scene(ctx: &Arc<GpuContext>, scene: &crate::scene::Scene) -> Result<Self> {
        let s = &scene.settings;
        Self::with_storage(ctx, &scene.volume, &scene.transfer_function, s.lut_resolution, &s.storage())
    }

    /// Uploads `volume` as `storage` asks (the budget, bricks or not: [`bricking_for`]) and a
    /// `lut_resolution`-entry table of `tf`.
    pub fn with_storage(
        ctx: &Arc<GpuContext>,
        volume: &Volume,
        tf: &TransferFunction,
        lut_resolution: u32,
        storage: &VolumeStorage,
    ) -> Result<Self> {
        let budget = memory_budget(ctx, storage);
        let bricking = bricking_for(ctx, volume, storage);
        if bricking.is_none() {
            check_volume_fits(ctx, volume)?;
        }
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
        let mut stream = None;
        let (volume_image, volume_path, bricks, page_table, single_bytes, resident_bytes) = match bricking {
            None => {
                let (image, path) = create_sampled_image(
                    ctx,
                    vk::ImageType::TYPE_3D,
                    format,
                    vk::Extent3D { width: dims[0], height: dims[1], depth: dims[2] },
                    filter_feature(volume_linear_filter),
                    &volume_bytes(volume.data()?),
                    &format!("volume `{}`", volume.name()),
                )?;
                (image, path, None, None, volume.size_bytes(), volume.size_bytes())
            }
            Some((brick_size, reason)) => {
                let max_dimension = ctx.device_info().limits.max_image_dimension3_d;
                let source = VolumeTexels(volume);
                let bricked =
                    brick_plan(&source, brick_size, max_dimension, budget, reason).map_err(|e| named(e, volume))?;
                let layout = bricked.layout.clone();
                let [ax, ay, az] = layout.atlas_dims();
                let extent = vk::Extent3D { width: ax, height: ay, depth: az };
                let name = format!("brick atlas of `{}`", volume.name());
                let (atlas, path) = if layout.streamed || volume.is_out_of_core() {
                    // Written slot row by slot row through bounded staging: the host never holds
                    // the atlas (nor, out of core, the volume). Optimal tiling, a copy target for
                    // the bricks frames stream in.
                    let image =
                        create_image_by_regions(ctx, (vk::ImageType::TYPE_3D, format, extent), &name, |sink| {
                            write_atlas(&source, &bricked, sink)
                        })?;
                    (image, TransferPath::Staged)
                } else {
                    let atlas = atlas_texels(&source, &bricked)?;
                    let empty = vk::FormatFeatureFlags::empty();
                    create_sampled_image(ctx, vk::ImageType::TYPE_3D, format, extent, empty, &atlas, &name)?
                };
                let [gx, gy, gz] = layout.grid;
                // A streamed volume's page table changes within each frame: the renderer writes it.
                let pages = if layout.streamed {
                    stream = Some(StreamSource { constant_slot: bricked.constant_slot.clone() });
                    None
                } else {
                    // Read as a storage image (common.glsl: page_table).
                    let pages = create_storage_read_image(
                        ctx,
                        (
                            vk::ImageType::TYPE_3D,
                            vk::Format::R32G32B32A32_SINT,
                            vk::Extent3D { width: gx, height: gy, depth: gz },
                        ),
                        &bricked.page_table,
                        &format!("brick page table of `{}`", volume.name()),
                    )?;
                    Some(pages)
                };
                let resident = layout.atlas_bytes() + layout.page_table_bytes();
                (atlas, path, Some(layout.clone()), pages, layout.atlas_bytes(), resident)
            }
        };
        let transfer_function_image = upload_table(ctx, tf, lut_resolution, transfer_function_linear_filter)?;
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
            brick_ranges: std::sync::OnceLock::new(),
            brick_grid: std::sync::OnceLock::new(),
            stream_occupancy: std::sync::OnceLock::new(),
            packed_volume: std::sync::OnceLock::new(),
            // No neighbour-packed copy of a streamed atlas (its slots change every frame), nor of
            // an out-of-core volume's (it would be built whole on the host, four times the atlas).
            packed_fits: stream.is_none()
                && !volume.is_out_of_core()
                && packed_fits(ctx, volume, single_bytes, resident_bytes, budget),
            packed_storage: packed_storage_read(ctx, volume),
            bricks,
            page_table,
            memory_budget: budget,
            stream,
        })
    }

    /// What a streamed volume's frames upload from: its texels and which bricks are constant.
    pub(crate) fn stream_source(&self) -> Option<&StreamSource> {
        self.stream.as_ref()
    }

    /// True when the volume's bricks are streamed into the atlas each frame.
    pub fn streamed(&self) -> bool {
        self.stream.is_some()
    }

    /// The bricks, when the volume is bricked; `volume_image` is then their atlas.
    pub fn bricks(&self) -> Option<&BrickLayout> {
        self.bricks.as_ref()
    }

    /// The page table of a bricked volume.
    pub fn page_table(&self) -> Option<&Image> {
        self.page_table.as_ref()
    }

    /// The memory budget the volume's images were fitted to, in bytes.
    pub fn memory_budget(&self) -> u64 {
        self.memory_budget
    }

    /// Bytes of the volume's images on the device now: the image or the atlas and page table,
    /// and the neighbour-packed copy once made.
    pub fn resident_volume_bytes(&self) -> u64 {
        let (single, pages) = match &self.bricks {
            None => (self.volume.size_bytes(), 0),
            Some(b) => (b.atlas_bytes(), b.page_table_bytes()),
        };
        single + pages + if self.packed_volume.get().is_some() { 4 * single } else { 0 }
    }

    /// Replaces the transfer function: only its table is uploaded (the volume stays), at the
    /// same resolution. The `id` changes, so renderers rebuild what depends on the transfer
    /// function (pre-integration tables, the occupancy grid) on their next frame.
    ///
    /// A host recording frames itself must have waited for the frames that use the old table.
    pub fn set_transfer_function(&mut self, ctx: &Arc<GpuContext>, tf: &TransferFunction) -> Result<()> {
        self.transfer_function_image =
            upload_table(ctx, tf, self.lut_resolution, self.transfer_function_linear_filter)?;
        self.transfer_function = tf.clone();
        self.id = NEXT_RESOURCES_ID.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        self.brick_grid = std::sync::OnceLock::new();
        self.stream_occupancy = std::sync::OnceLock::new();
        Ok(())
    }

    /// True when the neighbour-packed copy (four times the volume's bytes) can be made: its
    /// format is sampled on this device and it takes at most a quarter of the largest
    /// device-local heap, beside the single-channel image every render keeps.
    pub fn packed_volume_fits(&self) -> bool {
        self.packed_fits
    }

    /// The storage-image format shaders read the packed copy as (`imageLoad`, the `_storage16`
    /// and `_storage32f` builds), or `None` for `texelFetch`. On lavapipe the two differ in
    /// cost: llvmpipe inlines a texel fetch only from RGBA8 formats and calls a sampling function
    /// for the others (the 16-bit copy read by `imageLoad`: 0.77-0.85x the ray caster's time on
    /// lung1_ct, the image the same to the bit).
    pub fn packed_volume_storage(&self) -> Option<StorageVolume> {
        self.packed_storage
    }

    /// The image view and sampler a render under `plan` binds as its volume (both paths): the
    /// packed copy or the single-channel image, nearest for f32-weighted filtering.
    pub fn volume_binding(
        &self,
        ctx: &Arc<GpuContext>,
        plan: &crate::render::RenderPlan,
    ) -> Result<(vk::ImageView, vk::Sampler)> {
        if plan.packed_volume {
            // A storage-read copy (plan.storage_volume) is bound without the sampler.
            return Ok((self.packed_volume(ctx)?.view(), self.nearest_sampler.handle()));
        }
        let sampler = if plan.manual_trilinear { &self.nearest_sampler } else { &self.linear_sampler };
        Ok((self.volume_image.view(), sampler.handle()))
    }

    /// The neighbour-packed copy, uploaded on first use.
    pub fn packed_volume(&self, ctx: &Arc<GpuContext>) -> Result<&Image> {
        if let Some(image) = self.packed_volume.get() {
            return Ok(image);
        }
        let (dims, texels, what) = match &self.bricks {
            None => (self.volume.dims(), packed_volume_bytes(&self.volume)?, "volume"),
            Some(b) => {
                // The atlas again (the host keeps the volume, not its atlas).
                let bricked = brick_volume(ctx, &self.volume, b.brick_size, u64::MAX, b.reason.clone())?;
                (b.atlas_dims(), packed_texels(&bricked.atlas, b.atlas_dims()), "brick atlas")
            }
        };
        let format = packed_volume_format(self.volume.voxel_type());
        let extent = vk::Extent3D { width: dims[0], height: dims[1], depth: dims[2] };
        let name = format!("neighbour-packed {what} `{}`", self.volume.name());
        let image = if self.packed_storage.is_some() {
            create_storage_read_image(ctx, (vk::ImageType::TYPE_3D, format, extent), &texels, &name)?
        } else {
            create_sampled_image(
                ctx,
                vk::ImageType::TYPE_3D,
                format,
                extent,
                vk::FormatFeatureFlags::empty(),
                &texels,
                &name,
            )?
            .0
        };
        Ok(self.packed_volume.get_or_init(|| image))
    }

    /// A bricked volume's occupancy per brick of its own bricks under this transfer function:
    /// which bricks a streamed frame need not upload (computed once, on the host, from the
    /// skipping grid's ranges where its bricks divide these).
    pub(crate) fn stream_occupancy(&self) -> Option<&BrickGrid> {
        let b = self.bricks.as_ref()?.brick_size;
        Some(self.stream_occupancy.get_or_init(|| {
            let ranges = match self.brick_ranges() {
                Some(fine) if b % fine.brick_size == 0 => Some(fine.coarsened(b / fine.brick_size)),
                _ => BrickRanges::new(&self.volume, b).map_err(|e| self.warn_unread(&e)).ok(),
            };
            match ranges {
                Some(r) => BrickGrid::from_ranges(&r, &self.transfer_function, self.lut_resolution),
                None => BrickGrid::all_occupied(self.volume.dims(), b),
            }
        }))
    }

    /// The brick occupancy of this volume under this transfer function (computed once, on the
    /// host, when a plan first asks). Where the volume cannot be read (an out-of-core file), no
    /// brick is empty: skipping is an optimisation, and the frames that read the same file
    /// report the failure themselves.
    pub fn brick_grid(&self) -> &BrickGrid {
        self.brick_grid.get_or_init(|| match self.brick_ranges() {
            Some(r) => BrickGrid::from_ranges(r, &self.transfer_function, self.lut_resolution),
            None => {
                BrickGrid::all_occupied(self.volume.dims(), crate::render::plan::brick_size_for(self.volume.dims()))
            }
        })
    }

    /// The value ranges of the skipping grid's bricks, read once; `None` (with a warning) where
    /// the volume cannot be read.
    fn brick_ranges(&self) -> Option<&BrickRanges> {
        if let Some(r) = self.brick_ranges.get() {
            return Some(r);
        }
        let b = crate::render::plan::brick_size_for(self.volume.dims());
        match BrickRanges::new(&self.volume, b) {
            Ok(r) => Some(self.brick_ranges.get_or_init(|| r)),
            Err(e) => {
                self.warn_unread(&e);
                None
            }
        }
    }

    fn warn_unread(&self, e: &Error) {
        log::warn!("the brick value ranges of `{}` were not read, nothing is skipped: {e}", self.volume.name());
    }
}

/// The bricks of `volume` for this device: [`brick_texels`] on its upload encoding.
fn brick_volume(
    ctx: &GpuContext,
    volume: &Volume,
    brick_size: u32,
    budget: u64,
    reason: BrickReason,
) -> Result<BrickedTexels> {
    let max_dimension = ctx.device_info().limits.max_image_dimension3_d;
    brick_source(&VolumeTexels(volume), brick_size, max_dimension, budget, reason).map_err(|e| named(e, volume))
}

/// The atlas of `plan` in memory.
fn atlas_texels(source: &VolumeTexels<'_>, plan: &crate::render::bricks::BrickPlan) -> Result<Vec<u8>> {
    let [ax, ay, _] = plan.layout.atlas_dims().map(|d| d as usize);
    let texel_bytes = plan.layout.texel_bytes as usize;
    let mut atlas = vec![0u8; plan.layout.atlas_bytes() as usize];
    write_atlas(source, plan, &mut |origin, size, texels| {
        crate::render::bricks::copy_rows_into(&mut atlas, (ax, ay, texel_bytes), origin, size, texels);
        Ok(())
    })?;
    Ok(atlas)
}

/// A bricking error naming the volume.
fn named(e: Error, volume: &Volume) -> Error {
    match e {
        Error::TooLarge { what, asked, limit } => {
            Error::TooLarge { what: format!("{what} of `{}`", volume.name()), asked, limit }
        }
        other => other,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn packed_texels_hold_the_four_neighbours_in_their_slice_clamped_at_the_edges() {
        // 3 x 2 x 2 voxels, value = x + 10 y + 100 z.
        let data: Vec<u8> =
            (0..2).flat_map(|z| (0..2).flat_map(move |y| (0..3).map(move |x| x + 10 * y + 100 * z))).collect();
        let volume = Volume::new("grid", [3, 2, 2], [1.0; 3], VoxelData::U8(data)).unwrap();
        let packed = packed_volume_bytes(&volume).unwrap();
        assert_eq!(packed.len(), 3 * 2 * 2 * 4);
        let texel = |x: usize, y: usize, z: usize| &packed[4 * (x + 3 * (y + 2 * z))..][..4];
        assert_eq!(texel(0, 0, 0), [0, 1, 10, 11]);
        assert_eq!(texel(1, 0, 1), [101, 102, 111, 112]);
        // The last column and row repeat the edge (CLAMP_TO_EDGE).
        assert_eq!(texel(2, 0, 0), [2, 2, 12, 12]);
        assert_eq!(texel(2, 1, 1), [112, 112, 112, 112]);
        // Wider voxels keep their encoding: i16 as offset binary, two bytes each.
        let wide = Volume::new("i16", [2, 1, 1], [1.0; 3], VoxelData::I16(vec![-32768, 5])).unwrap();
        let bytes = packed_volume_bytes(&wide).unwrap();
        let values: Vec<u16> = bytes.chunks(2).map(|c| u16::from_ne_bytes([c[0], c[1]])).collect();
        assert_eq!(values, [0, 32773, 0, 32773, 32773, 32773, 32773, 32773]);
    }
}
