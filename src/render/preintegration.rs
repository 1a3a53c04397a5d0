//! The pre-integrated transfer function: a (front value, back value) table for one step
//! length, built on the GPU by `shaders/preintegrate.comp` and rebuilt only when the transfer
//! function, the step or the resolution changes.

use std::sync::Arc;

use crate::error::Result;
use crate::render::resources::SceneResources;
use crate::vk::memory::MemoryLocation;
use crate::vk::raw as vk;
use crate::vk::{
    group_count, image_barrier, shaders, Access, BindingKind, ComputePipeline, Descriptor, GpuContext, Image, ImageDesc,
};

/// Sub-steps per table entry: midpoint rule with exponential opacity, exact for constant
/// media and O(M⁻²) on linear pieces (relative error about 4e-6 at M = 512).
pub const SUBSTEPS: u32 = 512;

/// Push constants of preintegrate.comp (`Push`).
#[repr(C)]
#[derive(Debug, Clone, Copy)]
struct PreintegrationPush {
    step: f32,
    value_min: f32,
    value_max: f32,
    lut_min: f32,
    lut_scale: f32,
    entries: u32,
    lut_entries: u32,
    substeps: u32,
}

const _: () = assert!(std::mem::size_of::<PreintegrationPush>() == 32);

/// What a table was built for.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TableKey {
    /// `SceneResources::id` of the transfer function's owner.
    pub resources_id: u64,
    /// Step length in world units.
    pub step: f64,
    /// Entries per axis.
    pub resolution: u32,
}

/// A built table.
pub struct PreintegrationTable {
    /// The RGBA32F table: rgb emitted colour entering with T = 1, a optical depth.
    pub image: Image,
    /// What it was built for.
    pub key: TableKey,
}

/// Tables kept by a renderer for both paths, keyed by what they were built for (transfer
/// function upload, step, resolution). A few are kept, least recently used first out: a study
/// that interleaves pre-integrated points at several steps, or a frame loop alternating the two
/// paths (whose segment lengths differ), then builds each table once instead of before every
/// frame — a 1024² table takes seconds on lavapipe.
pub struct TableCache {
    builder: Option<PreintegrationBuilder>,
    /// Most recently used last.
    tables: Vec<PreintegrationTable>,
}

/// Tables a [`TableCache`] keeps (at most 4 × 16 MiB for 1024² entries).
pub const CACHED_TABLES: usize = 4;

impl TableCache {
    /// An empty cache; the builder's pipeline is made for the first table.
    pub fn new() -> Self {
        Self { builder: None, tables: Vec::new() }
    }

    /// Tables built so far.
    pub fn builds(&self) -> u64 {
        self.builder.as_ref().map_or(0, |b| b.builds)
    }

    /// The table for `key`, built (and submitted, waiting for it) if not cached.
    pub fn table(
        &mut self,
        ctx: &Arc<GpuContext>,
        resources: &SceneResources,
        key: TableKey,
    ) -> Result<&PreintegrationTable> {
        match self.tables.iter().position(|t| t.key == key) {
            Some(i) => {
                let table = self.tables.remove(i);
                self.tables.push(table);
            }
            None => {
                let builder = match &mut self.builder {
                    Some(b) => b,
                    slot => slot.insert(PreintegrationBuilder::new(ctx)?),
                };
                let table = builder.build(resources, key)?;
                if self.tables.len() >= CACHED_TABLES {
                    self.tables.remove(0);
                }
                self.tables.push(table);
            }
        }
        self.tables.last().ok_or_else(|| crate::error::Error::Unsupported("pre-integration table".into()))
    }
}

impl Default for TableCache {
    fn default() -> Self {
        Self::new()
    }
}

/// Builds tables; holds the pipeline.
pub struct PreintegrationBuilder {
    ctx: Arc<GpuContext>,
    pipeline: ComputePipeline,
    /// Tables built so far (for tests of the rebuild policy).
    pub builds: u64,
}

impl PreintegrationBuilder {
    /// Creates the builder's pipeline.
    pub fn new(ctx: &Arc<GpuContext>) -> Result<Self> {
        let pipeline = ComputePipeline::new(
            ctx,
            shaders::PREINTEGRATE_COMP,
            &[(0, BindingKind::StorageImage), (1, BindingKind::StorageImage)],
            &[],
            std::mem::size_of::<PreintegrationPush>() as u32,
        )?;
        Ok(Self { ctx: ctx.clone(), pipeline, builds: 0 })
    }

    fn build(&mut self, resources: &SceneResources, key: TableKey) -> Result<PreintegrationTable> {
        let n = key.resolution;
        let desc = ImageDesc {
            image_type: vk::ImageType::TYPE_2D,
            format: vk::Format::R32G32B32A32_SFLOAT,
            extent: vk::Extent3D { width: n, height: n, depth: 1 },
            usage: vk::ImageUsageFlags::STORAGE | vk::ImageUsageFlags::SAMPLED,
            tiling: vk::ImageTiling::OPTIMAL,
            location: MemoryLocation::Device,
        };
        let image = Image::new(&self.ctx, desc, "pre-integration table")?;
        let (lo, hi) = resources.transfer_function.domain();
        let push = PreintegrationPush {
            step: key.step as f32,
            value_min: lo as f32,
            value_max: hi as f32,
            lut_min: lo as f32,
            lut_scale: if hi > lo { (1.0 / (hi - lo)) as f32 } else { 0.0 },
            entries: n,
            lut_entries: resources.lut_resolution,
            substeps: SUBSTEPS,
        };
        self.pipeline.write_descriptors(&[
            Descriptor::StorageImage { binding: 0, view: resources.transfer_function_image.view() },
            Descriptor::StorageImage { binding: 1, view: image.view() },
        ]);
        // SAFETY: PreintegrationPush is repr(C) of 4-byte scalars without padding (size assert).
        let bytes = unsafe {
            std::slice::from_raw_parts(&push as *const PreintegrationPush as *const u8, std::mem::size_of_val(&push))
        };
        let pipeline = &self.pipeline;
        self.ctx.submit_setup(
            || format!("pre-integration table {n}x{n}"),
            |rec| {
                rec.begin_pass("pre-integration table");
                image_barrier(
                    rec,
                    "table: discard, then compute writes",
                    image.handle(),
                    vk::ImageLayout::UNDEFINED,
                    vk::ImageLayout::GENERAL,
                    Access::NONE,
                    Access::COMPUTE_STORAGE_WRITE,
                );
                pipeline.dispatch(rec, true, [group_count(n, 8), group_count(n, 8), 1], [8, 8, 1], bytes);
                image_barrier(
                    rec,
                    "table: compute writes to sampled reads",
                    image.handle(),
                    vk::ImageLayout::GENERAL,
                    vk::ImageLayout::SHADER_READ_ONLY_OPTIMAL,
                    Access::COMPUTE_STORAGE_WRITE,
                    Access::COMPUTE_SAMPLED_READ,
                );
                rec.end_pass();
                Ok(())
            },
        )?;
        self.builds += 1;
        Ok(PreintegrationTable { image, key })
    }
}
