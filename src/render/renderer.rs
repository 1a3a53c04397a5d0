//! The renderer: one type over both paths, with the path as a value.
//!
//! A frame is prepared on the host (plan, pipeline by plan, tables, uniform blocks,
//! descriptors) and recorded as one command sequence: the result image made writable, the
//! timestamps, the path's dispatches (one for the ray caster, ⌈N/K⌉ slab dispatches with a
//! barrier between each for slices), then the output — a copy for the host to read
//! ([`Renderer::render`], which submits and waits) or a blit into a host application's image
//! ([`Renderer::record`], which only records). What differs between the paths is the pipeline
//! variant, a few bindings and the dispatch list; everything else here is shared.

use std::collections::HashMap;
use std::sync::Arc;
use std::time::Instant;

use crate::error::{Error, Result};
use crate::render::output::RenderOutput;
use crate::render::params::{
    binding, feature_binding, render_params, TransmittanceUpdate, MAX_WORKGROUP_ROWS, WORKGROUP_SIZE,
};
use crate::render::plan::{ModeKind, RenderPlan};
use crate::render::preintegration::{TableCache, TableKey};
use crate::render::raycast::{self, chunk_flags, RayChunkPushConstants, STORED_RAY_BYTES};
use crate::render::resources::SceneResources;
use crate::render::slice::variant::Accumulators;
use crate::render::slice::{
    check_accumulator_support, plan::ray_cast_rect, plan_slices_for, PixelRect, SlicePlan, SlicePushConstants,
    SliceSettings, SliceVariant,
};
use crate::render::stream::{plan_ray_stream, plan_stream, plan_view_stream, SlotUpload, StreamFrame};
use crate::render::target::{RenderTarget, ResultImage, ResultUse};
use crate::render::trace::{FrameTrace, PassTiming};
use crate::scene::{Camera, RenderSettings};
use crate::vk::frame::{check_target, record_blit_to_target};
use crate::vk::raw as vk;
use crate::vk::record::{SetupWork, TraceCommand};
use crate::vk::{
    clear_color_image, fill_buffer, group_count, storage_barrier, Access, Buffer, ComputePipeline, Descriptor,
    FrameCommands, GpuContext, Image, MemoryLocation, Recorder, TargetImage, TimestampQueries,
};

/// The pixels a ray cast dispatches; `None` for the whole image. Those whose rays can meet what
/// adds to the image: the visible box, or its occupied bricks where empty space adds nothing (the
/// image is the same: a ray through empty bricks alone gives what a missing ray gives). On the
/// peer views that is 40-53 % of a 512² image, and every dispatched ray costs its set-up and
/// output on lavapipe even when it samples nothing (docs/performance.md, technique 8). The
/// pixels outside then get the background, which cost lavapipe 1-2 ms at 512² as a clear of the
/// whole image (about as much as 15 % of the image's missing rays), so a rectangle of more than
/// 3/4 of the image was not worth it and the whole image is dispatched. Since the background is
/// copied around the rectangle instead (technique 13: 0.2-0.5 ms at 512²) the break-even lies
/// higher; the threshold was not re-measured. A streamed frame dispatches every pixel (its rays'
/// state is kept per pixel between chunks).
fn ray_cast_pixels(resources: &SceneResources, frame: &Frame, plan: &RenderPlan) -> Result<Option<PixelRect>> {
    if resources.streamed() {
        return Ok(None);
    }
    let (width, height) = (frame.width, frame.height);
    let contributing = plan.empty_space_skipping.then(|| resources.brick_grid().occupied_world_box(&resources.volume));
    let rect = ray_cast_rect(&resources.volume, frame.camera, frame.settings, width, height, contributing)?;
    let worth_its_clear = rect.pixel_count() * 4 <= width as u64 * height as u64 * 3;
    Ok(worth_its_clear.then_some(rect))
}

/// What a ray that misses writes in raycast.comp (and so what the pixels outside a dispatched
/// rectangle are cleared to): the background, alpha 0 (1 in additive mode); its count is 0.
fn missing_ray_result(settings: &RenderSettings, plan: &RenderPlan) -> [f32; 4] {
    let bg = settings.background;
    let alpha = if plan.mode == ModeKind::Additive { 1.0 } else { 0.0 };
    [bg[0] as f32, bg[1] as f32, bg[2] as f32, alpha]
}

/// The rendering path of a frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum RenderPath {
    /// Image order: one invocation per pixel marches its ray.
    RayCast,
    /// Object order: slabs of slices composited into an accumulation image, with these
    /// settings.
    Slices(SliceSettings),
}

impl RenderPath {
    /// Slice compositing with the default settings (object-aligned, one slice per voxel,
    /// K = [`SliceSettings::DEFAULT_SLICES_PER_DISPATCH`], front to back, RGBA32F).
    pub fn slices() -> Self {
        RenderPath::Slices(SliceSettings::default())
    }

    /// "raycast" or "slice".
    pub fn name(&self) -> &'static str {
        match self {
            RenderPath::RayCast => "raycast",
            RenderPath::Slices(_) => "slice",
        }
    }
}

/// One frame: the path, the camera, the settings and the image size. Everything here may
/// change from frame to frame without re-uploading the volume; a change of the features
/// compiled in (the [`RenderPlan`]) makes a new pipeline the first time only.
#[derive(Debug, Clone, Copy)]
pub struct Frame<'a> {
    /// The path.
    pub path: &'a RenderPath,
    /// The camera.
    pub camera: &'a Camera,
    /// Step, mode, features, background, clip planes...
    pub settings: &'a RenderSettings,
    /// Image width in pixels.
    pub width: u32,
    /// Image height in pixels.
    pub height: u32,
}

/// What a frame compiled in and dispatched.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum FramePlan {
    /// A ray cast: one dispatch of this plan.
    RayCast(RenderPlan),
    /// Slice compositing: the variant, the slab plan, and the settings in force (K limited by
    /// the driver's loop budget).
    Slices {
        /// Pipeline variant (features, order, accumulator).
        variant: SliceVariant,
        /// Slabs and dispatched pixels.
        slabs: SlicePlan,
        /// The settings the slabs were planned with.
        settings: SliceSettings,
    },
}

impl FramePlan {
    /// The features compiled in.
    pub fn render_plan(&self) -> &RenderPlan {
        match self {
            FramePlan::RayCast(plan) => plan,
            FramePlan::Slices { variant, .. } => &variant.plan,
        }
    }

    /// The slab plan of a slice frame.
    pub fn slabs(&self) -> Option<&SlicePlan> {
        match self {
            FramePlan::RayCast(_) => None,
            FramePlan::Slices { slabs, .. } => Some(slabs),
        }
    }

    /// Names of the features that are on.
    pub fn features_on(&self) -> Vec<&'static str> {
        match self {
            FramePlan::RayCast(plan) => plan.features_on(),
            FramePlan::Slices { variant, .. } => variant.features_on(),
        }
    }

    /// Names of the features compiled out (the specialization leaves them out of the shader).
    pub fn features_off(&self) -> Vec<&'static str> {
        let all = match self {
            FramePlan::RayCast(plan) => plan.features(),
            FramePlan::Slices { variant, .. } => variant.features(),
        };
        all.into_iter().filter(|(_, on)| !on).map(|(name, _)| name).collect()
    }

    /// Compute dispatches the frame records (for a streamed ray caster, one per chunk of brick
    /// layers, decided when the frame is prepared: see [`RenderOutput::passes`]; this says 1).
    pub fn dispatches(&self) -> u32 {
        match self {
            FramePlan::RayCast(_) => 1,
            FramePlan::Slices { slabs, .. } => slabs.dispatches,
        }
    }

    /// A human-readable account: features, build, specialization, resources and bytes.
    pub fn explain(&self, resources: &SceneResources, width: u32, height: u32) -> String {
        match self {
            FramePlan::RayCast(plan) => plan.explain(resources, width, height),
            FramePlan::Slices { variant, .. } => variant.explain(resources, width, height),
        }
    }
}

/// Measurements of a frame recorded with [`Renderer::record`], read after it completed.
#[derive(Debug, Clone, PartialEq)]
pub struct FrameStats {
    /// GPU time of the passes (timestamps), where the queue has timestamps; as
    /// [`RenderOutput::gpu_ns`], without a streamed frame's waits for the host.
    pub gpu_ns: Option<u64>,
    /// Samples taken, summed over all pixels.
    pub samples: u64,
    /// GPU time per pass.
    pub passes: Vec<PassTiming>,
}

/// Staging buffers a streamed frame cycles through: the host fills the next dispatch's bricks
/// while the GPU runs the previous one.
const STAGING_RING: usize = 2;

/// Frame targets (and slice accumulators) a renderer keeps, by size.
const CACHED_TARGETS: usize = 2;

/// Pipelines are cached by this: the path's plan.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
enum PipelineKey {
    RayCast(RenderPlan),
    Slices(SliceVariant),
}

/// How a frame's result image starts: the pixels no dispatch reaches get `color`, what a ray
/// that misses gives.
#[derive(Debug, Clone, Copy)]
struct Clear {
    color: [f32; 4],
    /// The rectangle the dispatches write: the pixels outside it are copied from the target's
    /// background rows (they alone, at about half a clear's cost per pixel on lavapipe). `None`:
    /// no dispatch writes any pixel, and the whole image is cleared.
    dispatched: Option<PixelRect>,
}

/// What the recording of a prepared frame needs.
struct Prepared {
    plan: FramePlan,
    key: PipelineKey,
    /// How the image starts, where dispatches do not write every pixel.
    clear: Option<Clear>,
    /// The dispatches, in order.
    dispatches: Vec<Dispatch>,
    /// Storage images the dispatches read and write between each other (slice accumulators).
    accumulators: Vec<vk::Image>,
    /// A streamed volume's frame: the bricks uploaded before each dispatch.
    stream: Option<StreamFrame>,
    /// A streamed volume's atlas, the texels per side of its slots and the bytes per texel.
    stream_atlas: Option<(vk::Image, u32, u64)>,
}

impl Prepared {
    /// Timestamps the frame writes: the start, after the clear, after each dispatch, after the
    /// output; a streamed frame also one at the start of each submission after the first.
    fn timestamps(&self) -> u32 {
        let submissions = if self.stream.is_some() { self.dispatches.len().saturating_sub(1) as u32 } else { 0 };
        2 + self.clear.is_some() as u32 + self.dispatches.len() as u32 + submissions
    }
}

/// The passes of a streamed frame that time the GPU waiting for the host's next submission
/// (from the previous dispatch's end to the next command buffer's start): not rendering, so left
/// out of the frame's GPU time.
const IDLE_PASS: &str = "idle: waiting for the next submission";

/// One dispatch of a frame.
struct Dispatch {
    /// Its pass name (traces and timings).
    name: String,
    groups: [u32; 3],
    /// Its push constants (none for an unstreamed ray caster).
    push: Vec<u8>,
}

/// The timestamps of a frame being recorded, and the names of the passes they end.
struct FrameStamps<'a> {
    timestamps: Option<&'a TimestampQueries>,
    passes: Vec<String>,
}

impl FrameStamps<'_> {
    /// Ends pass `name` with a timestamp after `stage`.
    fn stamp(&mut self, rec: &mut Recorder, name: String, stage: vk::PipelineStageFlags2) {
        if let Some(ts) = self.timestamps {
            self.passes.push(name);
            ts.write(rec, stage, self.passes.len() as u32);
        }
    }
}

/// The per-pixel storage buffer in `slot`, made (or remade larger) to hold `bytes`: its handle.
/// One storage buffer of the whole frame: beyond the device's range its far pixels would be
/// dropped, a silently wrong image, so that is refused with `too_large(range)`.
fn per_pixel_buffer(
    ctx: &Arc<GpuContext>,
    slot: &mut Option<Buffer>,
    bytes: u64,
    name: &str,
    too_large: impl FnOnce(u64) -> Error,
) -> Result<vk::Buffer> {
    let range = ctx.device_info().limits.max_storage_buffer_range as u64;
    if bytes > range {
        return Err(too_large(range));
    }
    if slot.as_ref().is_none_or(|b| b.size() < bytes) {
        *slot = None;
        *slot = Some(Buffer::new(ctx, bytes, vk::BufferUsageFlags::STORAGE_BUFFER, MemoryLocation::Device, name)?);
    }
    slot.as_ref().map(|b| b.handle()).ok_or_else(|| Error::Unsupported(format!("{name} buffer")))
}

/// The debug label around a frame's commands.
fn frame_label(prepared: &Prepared) -> &'static str {
    match prepared.plan {
        FramePlan::RayCast(_) => "vkdvr frame (ray casting)",
        FramePlan::Slices { .. } => "vkdvr frame (slice compositing)",
    }
}

/// How the frame leaves the renderer.
enum Output<'a> {
    Readback,
    Blit(&'a TargetImage),
}

/// The renderer. One per thread of rendering: it keeps pipelines by plan, pre-integration
/// tables, the occupancy grid, the frame's target and its descriptor sets, all reused across
/// frames, so a frame that changes only the camera, the step or the background records
/// without creating anything.
///
/// Frames are single-buffered: the uniform blocks, descriptor sets and result image of a frame
/// are rewritten by the next one, so a host using [`Renderer::record`] waits for a frame to
/// complete before recording the next (or before dropping the renderer).
pub struct Renderer {
    ctx: Arc<GpuContext>,
    pipelines: HashMap<PipelineKey, ComputePipeline>,
    tables: TableCache,
    /// The occupancy grid on the GPU and the `SceneResources::id` it was made for.
    occupancy: Option<(u64, Image)>,
    /// Frame targets by size and use, most recently used last: a viewer alternating a reduced
    /// and the full resolution (or a study alternating sizes) reuses both instead of
    /// re-creating one every frame.
    targets: Vec<RenderTarget>,
    /// Slice accumulators, kept alike.
    accumulators: Vec<Accumulators>,
    timestamps: Option<TimestampQueries>,
    transmittance: TransmittanceUpdate,
    unspecialized: bool,
    tracing: bool,
    /// Pass names of the last frame recorded with `record`, for `frame_stats`.
    last_passes: Vec<String>,
    last_trace: Option<FrameTrace>,
    /// A streamed volume's frame: its page-table versions (with their texels, so that a frame
    /// with the same residency reuses the image instead of uploading it again) and the staging
    /// buffer of its bricks (render/stream.rs), replaced by the next streamed frame.
    stream_pages: Option<(Vec<u8>, vk::Extent3D, Image)>,
    stream_staging: Vec<Buffer>,
    /// A streamed ray caster's rays between its dispatches, made on first use.
    ray_states: Option<Buffer>,
    /// The slabs each pixel composites (slices with empty-space skipping), made on first use.
    slab_ranges: Option<Buffer>,
}

impl Renderer {
    /// A renderer on `ctx`; pipelines are built on first use of each plan.
    pub fn new(ctx: &Arc<GpuContext>) -> Result<Self> {
        Ok(Self {
            ctx: ctx.clone(),
            pipelines: HashMap::new(),
            tables: TableCache::new(),
            occupancy: None,
            targets: Vec::new(),
            accumulators: Vec::new(),
            timestamps: TimestampQueries::new(ctx, 2)?,
            transmittance: TransmittanceUpdate::Compensated,
            unspecialized: false,
            tracing: false,
            last_passes: Vec::new(),
            last_trace: None,
            stream_pages: None,
            stream_staging: Vec::new(),
            ray_states: None,
            slab_ranges: None,
        })
    }

    /// The context.
    pub fn context(&self) -> &Arc<GpuContext> {
        &self.ctx
    }

    /// Chooses the ray caster's transmittance update (the default, compensated, is the only
    /// one to render with; the product is for demonstrating its error). Slices always
    /// compensate.
    pub fn set_transmittance_update(&mut self, update: TransmittanceUpdate) {
        self.transmittance = update;
    }

    /// Renders with every feature compiled in and switched at run time (the plan benchmark's
    /// baseline) instead of pipelines specialized to the plan. For slices, the order and the
    /// accumulator format stay compiled in: they are the algorithm, not features.
    pub fn set_unspecialized(&mut self, unspecialized: bool) {
        self.unspecialized = unspecialized;
    }

    /// Number of pipelines built so far (both paths).
    pub fn pipeline_count(&self) -> usize {
        self.pipelines.len()
    }

    /// Number of pre-integration tables built so far (both paths share them).
    pub fn preintegration_builds(&self) -> u64 {
        self.tables.builds()
    }

    /// The plan of a frame, checked, without rendering it.
    pub fn plan(&self, resources: &SceneResources, frame: &Frame) -> Result<FramePlan> {
        frame.settings.validate(&resources.volume)?;
        match frame.path {
            RenderPath::RayCast => {
                let mut plan = RenderPlan::new(resources, frame.camera, frame.settings);
                plan.transmittance = self.transmittance;
                if self.unspecialized {
                    plan = plan.unspecialized();
                }
                Ok(FramePlan::RayCast(plan))
            }
            RenderPath::Slices(slicing) => {
                slicing.validate()?;
                let mut variant = SliceVariant::for_render(resources, frame.camera, frame.settings, slicing);
                if self.unspecialized {
                    variant = variant.unspecialized();
                }
                variant.check()?;
                // Each dispatch runs one loop iteration per slice: on a driver that ends a
                // shader's loops after a number of iterations (lavapipe: 65535 in total), more
                // slices per dispatch would stop part-way, silently.
                let settings = match self.ctx.device_info().loop_iteration_limit() {
                    Some(limit) => SliceSettings {
                        slices_per_dispatch: slicing.slices_per_dispatch.min((limit / 2) as u32),
                        ..*slicing
                    },
                    None => *slicing,
                };
                let slabs =
                    plan_slices_for(resources, frame.camera, frame.settings, &settings, frame.width, frame.height)?;
                Ok(FramePlan::Slices { variant, slabs, settings })
            }
        }
    }

    /// Renders a frame on the renderer's queue, waits for it and reads it back: the thin
    /// layer over [`Renderer::record`]'s commands that the CLI, the study and the tests use.
    pub fn render(
        &mut self,
        path: &RenderPath,
        resources: &SceneResources,
        camera: &Camera,
        settings: &RenderSettings,
        width: u32,
        height: u32,
    ) -> Result<RenderOutput> {
        let start = Instant::now();
        let frame = Frame { path, camera, settings, width, height };
        let (prepared, setup) = self.prepare_traced(resources, &frame, ResultUse::Readback)?;
        let ctx = self.ctx.clone();
        let (names, commands) = if prepared.stream.is_some() {
            // The staging buffers leave the renderer while the frame fills them.
            let mut staging = std::mem::take(&mut self.stream_staging);
            let source = crate::render::resources::VolumeTexels(&resources.volume);
            let mut stamps = self.frame_stamps(&prepared);
            let streamed = self.record_streamed(&prepared, &mut staging, &source, &mut stamps, true);
            let names = stamps.passes;
            self.stream_staging = staging;
            (names, streamed?)
        } else {
            ctx.submit_and_wait_traced(self.tracing, |rec| self.record_prepared(rec, &prepared, &Output::Readback))?
        };
        let (passes, gpu_ns) = self.read_timings(&names, true)?;
        let trace = self.tracing.then(|| FrameTrace {
            path: path.name(),
            features: prepared.plan.features_on(),
            left_out: prepared.plan.features_off(),
            setup: setup.clone(),
            commands,
            passes: passes.clone(),
        });
        let target = self.targets.last().ok_or_else(|| Error::Unsupported("render target".into()))?;
        let (pixels, samples) = target.read()?;
        let readback = match &target.result {
            ResultImage::Readback(r) => r.path(),
            ResultImage::Blit(_) => return Err(Error::Unsupported("render target".into())),
        };
        Ok(RenderOutput {
            width,
            height,
            pixels,
            samples,
            gpu_ns,
            wall: start.elapsed(),
            readback,
            plan: prepared.plan,
            passes,
            trace,
        })
    }

    /// Records a frame into the host's command buffer, ending with a blit into `target`; does
    /// not submit or wait, except for a streamed volume (bricks beyond the memory budget): its
    /// frame cannot be one command buffer (the host fills each dispatch's bricks while the GPU
    /// renders the one before), so its dispatches are submitted to the context's queue and
    /// waited for here, and the host's command buffer gets the blit alone. Submit that one to
    /// the context's queue too.
    ///
    /// # Synchronization contract
    ///
    /// - Before: the frame's first command on `target` is a barrier from `target.before`'s
    ///   stages and accesses (the host's last use of the image, or the stage its acquire
    ///   semaphore waits in) to the blit's transfer write; the image's contents are
    ///   discarded. The renderer's own resources need nothing from the host: the volume and
    ///   tables were uploaded (and waited for) on the context's queue before this returns.
    /// - After: the last command is a barrier from the blit's write (BLIT stage,
    ///   TRANSFER_WRITE) to `target.after`'s stages and accesses, in `target.after.layout`.
    /// - The command buffer must be submitted to the context's queue family. The renderer's
    ///   per-frame state is single-buffered: wait for this frame to complete before recording
    ///   the next one, changing the resources' transfer function, reading
    ///   [`Renderer::frame_stats`], or dropping the renderer.
    ///
    /// Refused with [`Error::InvalidFrameTarget`]: a command buffer that is not recording, a
    /// target image whose format, usage or size the blit cannot use.
    pub fn record(
        &mut self,
        commands: &mut FrameCommands,
        resources: &SceneResources,
        frame: &Frame,
        target: &TargetImage,
    ) -> Result<FramePlan> {
        commands.check_recording()?;
        check_target(&self.ctx, target, frame.width, frame.height)?;
        let (prepared, setup) = self.prepare_traced(resources, frame, ResultUse::Blit)?;
        let ctx = self.ctx.clone();
        let mut rec = Recorder::new(&ctx, commands.handle(), self.tracing);
        let mut chain_commands = Vec::new();
        let names = if prepared.stream.is_some() {
            // A streamed frame cannot be one command buffer: the host fills each dispatch's
            // bricks into a staging buffer while the GPU renders the one before. So it is
            // submitted here, dispatch by dispatch, and waited for (the contract already has
            // the host wait for its previous frame, the only other user of the staging buffers
            // and page tables); the host's command buffer gets the blit. Its barrier from the
            // dispatches' compute writes orders it after them: they came earlier on the queue.
            let mut staging = std::mem::take(&mut self.stream_staging);
            let source = crate::render::resources::VolumeTexels(&resources.volume);
            let mut stamps = self.frame_stamps(&prepared);
            let streamed = self.record_streamed(&prepared, &mut staging, &source, &mut stamps, false).and_then(|c| {
                chain_commands = c;
                rec.begin_pass(frame_label(&prepared));
                self.record_output(&mut rec, &prepared, &Output::Blit(target), &mut stamps)?;
                rec.end_pass();
                Ok(())
            });
            let names = stamps.passes;
            self.stream_staging = staging;
            streamed?;
            names
        } else {
            self.record_prepared(&mut rec, &prepared, &Output::Blit(target))?
        };
        self.last_trace = self.tracing.then(|| FrameTrace {
            path: frame.path.name(),
            features: prepared.plan.features_on(),
            left_out: prepared.plan.features_off(),
            setup,
            // A streamed frame's submitted dispatches, then what the host's buffer holds.
            commands: chain_commands.into_iter().chain(rec.take_trace()).collect(),
            passes: Vec::new(),
        });
        self.last_passes = names;
        Ok(prepared.plan)
    }

    /// Describe every command of the following frames ([`RenderOutput::trace`], and
    /// [`Renderer::last_trace`] for frames recorded with [`Renderer::record`]).
    pub fn set_tracing(&mut self, tracing: bool) {
        self.tracing = tracing;
    }

    /// The trace of the last frame recorded with [`Renderer::record`] while tracing (its
    /// per-pass timings are in [`Renderer::frame_stats`]).
    pub fn last_trace(&self) -> Option<&FrameTrace> {
        self.last_trace.as_ref()
    }

    /// GPU time and samples of the last frame recorded with [`Renderer::record`]. Call it only
    /// after the host has waited for that frame: the renderer cannot see the host's
    /// submission (a frame whose timestamps are not yet written is an error rather than a
    /// wait, but the sample counters of an unfinished frame would be read as they are).
    pub fn frame_stats(&self) -> Result<FrameStats> {
        let (passes, gpu_ns) = self.read_timings(&self.last_passes, false)?;
        let target = self.targets.last().ok_or_else(|| Error::Unsupported("no frame was recorded".into()))?;
        Ok(FrameStats { gpu_ns, samples: target.read_samples()?, passes })
    }

    /// [`Renderer::prepare`], collecting the setup submissions it makes (uploads of the
    /// occupancy grid or the packed volume, table builds) when tracing.
    fn prepare_traced(
        &mut self,
        resources: &SceneResources,
        frame: &Frame,
        usage: ResultUse,
    ) -> Result<(Prepared, Vec<SetupWork>)> {
        if !self.tracing {
            return Ok((self.prepare(resources, frame, usage)?, Vec::new()));
        }
        self.ctx.begin_setup_capture();
        let prepared = self.prepare(resources, frame, usage);
        let setup = self.ctx.end_setup_capture();
        Ok((prepared?, setup))
    }

    /// The pixels `frame` dispatches: the ray caster's rectangle (only the pixels whose rays can
    /// meet what adds to the image) or the slices' (docs/performance.md, techniques 8 and 6);
    /// the whole image where every pixel is dispatched, empty where none is. The others get what
    /// a missing ray gives.
    pub fn dispatched_pixels(&self, resources: &SceneResources, frame: &Frame) -> Result<PixelRect> {
        Ok(match self.plan(resources, frame)? {
            FramePlan::RayCast(p) => {
                ray_cast_pixels(resources, frame, &p)?.unwrap_or(PixelRect::whole(frame.width, frame.height))
            }
            FramePlan::Slices { slabs, .. } => slabs.rect,
        })
    }

    /// Everything on the host before recording: plan, pipeline, tables, occupancy, target,
    /// uniform blocks and descriptors.
    fn prepare(&mut self, resources: &SceneResources, frame: &Frame, usage: ResultUse) -> Result<Prepared> {
        let (width, height) = (frame.width, frame.height);
        let mut plan = self.plan(resources, frame)?;
        // A streamed volume: which bricks each dispatch uploads (render/stream.rs).
        let stream = match &mut plan {
            FramePlan::RayCast(p) if resources.streamed() => {
                let max = self.ctx.device_info().limits.max_image_dimension3_d;
                let step = frame.settings.world_step(&resources.volume);
                Some(plan_ray_stream(resources, frame.camera, step, max, p.empty_adds_nothing())?)
            }
            FramePlan::Slices { slabs, settings, variant } if resources.streamed() => {
                let k = settings.slices_per_dispatch.min(slabs.slices.max(1));
                let max = self.ctx.device_info().limits.max_image_dimension3_d;
                // Where empty space adds exactly nothing, empty bricks need not be uploaded.
                let empty = variant.plan.empty_adds_nothing();
                let size = (width, height);
                let s = if slabs.axis.is_some() {
                    plan_stream(resources, slabs, frame.camera, (settings.order, k), size, max, empty)?
                } else {
                    plan_view_stream(resources, slabs, frame.camera, (settings.order, k, size), max, empty)?
                };
                if slabs.dispatches > 0 {
                    slabs.dispatches = match s.ray_chunks.len() {
                        0 => slabs.slices.div_ceil(s.slices_per_dispatch),
                        chunks => chunks as u32,
                    };
                }
                Some(s)
            }
            _ => None,
        };
        let mut params = render_params(
            &resources.volume,
            &resources.transfer_function,
            resources.lut_resolution,
            frame.camera,
            frame.settings,
            width,
            height,
        )?;
        let render_plan = *plan.render_plan();
        let ray_rect = match &plan {
            FramePlan::RayCast(p) => ray_cast_pixels(resources, frame, p)?,
            FramePlan::Slices { .. } => None,
        };
        if let Some(r) = ray_rect {
            params.pixel_rect = [r.x0, r.y0, r.x1, r.y1];
        }
        let (key, table_binding, occupancy_binding, table_step) = match &plan {
            FramePlan::RayCast(p) => {
                raycast::check_loop_budget(&self.ctx, resources, frame.settings, p)?;
                let (table, occupancy) = raycast::optional_bindings(p);
                (PipelineKey::RayCast(*p), table, occupancy, frame.settings.world_step(&resources.volume))
            }
            FramePlan::Slices { variant, slabs, settings } => {
                check_accumulator_support(&self.ctx, settings.accumulator)?;
                let occupancy = variant.skipping_binding();
                (PipelineKey::Slices(*variant), variant.table_binding(), occupancy, slabs.segment_length)
            }
        };
        if !self.pipelines.contains_key(&key) {
            let pipeline = match &key {
                PipelineKey::RayCast(p) => ComputePipeline::new(
                    &self.ctx,
                    raycast::shader_for(p),
                    &raycast::bindings(p, table_binding, occupancy_binding),
                    &p.specialization(),
                    if p.bricked() && p.streamed { std::mem::size_of::<RayChunkPushConstants>() as u32 } else { 0 },
                )?,
                PipelineKey::Slices(v) => ComputePipeline::new(
                    &self.ctx,
                    v.shader(),
                    &v.bindings(),
                    &v.specialization(),
                    std::mem::size_of::<SlicePushConstants>() as u32,
                )?,
            };
            self.pipelines.insert(key, pipeline);
        }
        if occupancy_binding && self.occupancy.as_ref().is_none_or(|(id, _)| *id != resources.id) {
            self.occupancy = None;
            let grid = resources.brick_grid();
            let (image, _) = crate::vk::transfer::create_sampled_image(
                &self.ctx,
                vk::ImageType::TYPE_3D,
                vk::Format::R8_UINT,
                vk::Extent3D { width: grid.dims[0], height: grid.dims[1], depth: grid.dims[2] },
                vk::FormatFeatureFlags::empty(),
                &grid.codes,
                "brick distance map",
            )?;
            self.occupancy = Some((resources.id, image));
        }
        // The unspecialized pipeline always has the table binding; it gets a 2×2 table when
        // the scene does not pre-integrate.
        let table_view = if table_binding {
            let key = TableKey {
                resources_id: resources.id,
                step: table_step,
                resolution: render_plan.preintegration.unwrap_or(2),
            };
            Some(self.tables.table(&self.ctx, resources, key)?.image.view())
        } else {
            None
        };
        match self.targets.iter().position(|t| t.width == width && t.height == height && t.result_use() == usage) {
            Some(i) => {
                let t = self.targets.remove(i);
                self.targets.push(t);
            }
            None => {
                if self.targets.len() >= CACHED_TARGETS {
                    self.targets.remove(0);
                }
                self.targets.push(RenderTarget::new(&self.ctx, width, height, usage)?);
            }
        }
        let target = self.targets.last_mut().ok_or_else(|| Error::Unsupported("render target".into()))?;
        target.write_params(&params)?;
        // The occupied bricks' box where the plan skips, either path (the grid is built on first use).
        let occupied_box = if render_plan.empty_space_skipping {
            resources.brick_grid().occupied_world_box(&resources.volume)
        } else {
            resources.volume.world_box()
        };
        target.write_features(&render_plan.feature_params(
            &resources.volume,
            frame.settings,
            resources.transfer_function.domain(),
            occupied_box,
        ))?;
        let target = &*target;

        let (volume_view, volume_sampler) = resources.volume_binding(&self.ctx, &render_plan)?;
        let volume_descriptor = if render_plan.storage_volume.is_some() {
            Descriptor::StorageImage { binding: binding::VOLUME, view: volume_view }
        } else {
            Descriptor::Sampled { binding: binding::VOLUME, view: volume_view, sampler: volume_sampler }
        };
        // One table image, read two ways (common.glsl: TRANSFER_FUNCTION_SAMPLED).
        let tf_view = resources.transfer_function_image.view();
        let table_descriptor = if matches!(plan, FramePlan::Slices { .. }) {
            let sampler =
                if render_plan.manual_tf_filter { &resources.nearest_sampler } else { &resources.linear_sampler };
            Descriptor::SampledInGeneral {
                binding: binding::TRANSFER_FUNCTION,
                view: tf_view,
                sampler: sampler.handle(),
            }
        } else {
            Descriptor::StorageImage { binding: binding::TRANSFER_FUNCTION, view: tf_view }
        };
        let mut descriptors = vec![
            volume_descriptor,
            table_descriptor,
            Descriptor::StorageImage { binding: binding::RESULT, view: target.result.image().view() },
            Descriptor::Uniform { binding: binding::PARAMS, buffer: target.params.handle() },
            Descriptor::Storage { binding: binding::SAMPLE_COUNTS, buffer: target.sample_counts.buffer().handle() },
            Descriptor::Uniform { binding: feature_binding::FEATURE_PARAMS, buffer: target.features.handle() },
        ];
        if let Some(s) = &stream {
            // This frame's page-table versions (the last frame's image where they are the same:
            // a still camera), and its bricks' texels for the uploads.
            let [gx, gy, gz] = resources.bricks().map_or([1; 3], |b| b.grid);
            let extent = vk::Extent3D { width: gx, height: gy, depth: gz * s.versions };
            let same =
                self.stream_pages.as_ref().is_some_and(|(bytes, e, _)| *e == extent && *bytes == s.page_versions);
            if !same {
                self.stream_pages = None;
                let pages = crate::vk::transfer::create_storage_read_image(
                    &self.ctx,
                    (vk::ImageType::TYPE_3D, vk::Format::R32G32B32A32_SINT, extent),
                    &s.page_versions,
                    "streamed page-table versions",
                )?;
                self.stream_pages = Some((s.page_versions.clone(), extent, pages));
            }
            // Two staging buffers of the largest dispatch's uploads: the host fills one while
            // the GPU copies from the other (Renderer::record_streamed).
            let bytes = s.max_staging_bytes();
            // VKDVR_STAGING_BUFFERS=1 (an experiment for docs/performance.md): one buffer, so the
            // host waits for each dispatch before reading the next one's bricks.
            let ring = std::env::var("VKDVR_STAGING_BUFFERS")
                .ok()
                .and_then(|v| v.parse::<usize>().ok())
                .filter(|n| (1..=4).contains(n))
                .unwrap_or(STAGING_RING);
            if bytes > 0 && (self.stream_staging.len() != ring || self.stream_staging[0].size() < bytes) {
                self.stream_staging.clear();
                for i in 0..ring {
                    self.stream_staging.push(Buffer::new(
                        &self.ctx,
                        bytes,
                        vk::BufferUsageFlags::TRANSFER_SRC,
                        MemoryLocation::Host,
                        &format!("streamed bricks (staging {i})"),
                    )?);
                }
            }
        }
        if render_plan.bricked() {
            let page_table = match &stream {
                Some(_) => self.stream_pages.as_ref().map(|(_, _, image)| image),
                None => resources.page_table(),
            };
            let page_table = page_table.ok_or_else(|| Error::Unsupported("brick page table".into()))?;
            descriptors.push(Descriptor::StorageImage { binding: binding::PAGE_TABLE, view: page_table.view() });
        }
        if let Some(view) = table_view {
            descriptors.push(Descriptor::Sampled {
                binding: feature_binding::PREINTEGRATION_TABLE,
                view,
                sampler: resources.linear_sampler.handle(),
            });
        }
        if occupancy_binding {
            let (_, grid) = self.occupancy.as_ref().ok_or_else(|| Error::Unsupported("occupancy grid".into()))?;
            descriptors.push(Descriptor::Sampled {
                binding: feature_binding::OCCUPANCY,
                view: grid.view(),
                sampler: resources.nearest_sampler.handle(),
            });
        }

        let full_groups = [group_count(width, WORKGROUP_SIZE[0]), group_count(height, WORKGROUP_SIZE[1]), 1];
        debug_assert!(full_groups[1] <= MAX_WORKGROUP_ROWS, "{height} rows: beyond spread_tile_row");
        let (clear, dispatches, accumulators) = match &plan {
            FramePlan::RayCast(p) => match &stream {
                None => {
                    let rect = ray_rect.unwrap_or(PixelRect::whole(width, height));
                    let full = rect == PixelRect::whole(width, height);
                    let clear =
                        (!full).then(|| Clear { color: missing_ray_result(frame.settings, p), dispatched: Some(rect) });
                    let groups = [
                        group_count(rect.width(), WORKGROUP_SIZE[0]),
                        group_count(rect.height(), WORKGROUP_SIZE[1]),
                        1,
                    ];
                    let name = if full {
                        "ray march".to_string()
                    } else {
                        format!("ray march, pixels [{}, {}) x [{}, {})", rect.x0, rect.x1, rect.y0, rect.y1)
                    };
                    (clear, vec![Dispatch { name, groups, push: Vec::new() }], Vec::new())
                }
                Some(s) => {
                    // One dispatch per chunk, the rays' state in a buffer between them.
                    let bytes = width as u64 * height as u64 * STORED_RAY_BYTES;
                    let states =
                        per_pixel_buffer(&self.ctx, &mut self.ray_states, bytes, "streamed rays' state", |range| {
                            Error::TooLarge {
                                what: format!("streamed ray casting at {width}x{height}"),
                                asked: format!("{bytes} bytes of ray state ({STORED_RAY_BYTES} per pixel)"),
                                limit: format!(
                                    "maxStorageBufferRange = {range}; render a smaller image, raise --memory-budget \
                                     so the volume is not streamed, or use object-aligned slices (--path slice)"
                                ),
                            }
                        })?;
                    descriptors.push(Descriptor::Storage { binding: binding::RAY_STATE, buffer: states });
                    let count = s.ray_chunks.len();
                    let dispatches = s
                        .ray_chunks
                        .iter()
                        .zip(&s.dispatches)
                        .enumerate()
                        .map(|(i, (chunk, (page_layer, _)))| {
                            let push = RayChunkPushConstants {
                                planes: [chunk.planes[0], chunk.planes[1], 0.0, 0.0],
                                chunk: [chunk.axis, chunk.flags(i, count), *page_layer, 0],
                            };
                            let axis = ["x", "y", "z"][chunk.axis as usize];
                            Dispatch {
                                name: format!("ray march, {axis} in [{}, {}]", chunk.planes[0], chunk.planes[1]),
                                groups: full_groups,
                                push: push.as_bytes().to_vec(),
                            }
                        })
                        .collect();
                    (None, dispatches, Vec::new())
                }
            },
            FramePlan::Slices { variant, slabs, settings } => {
                let compensated = variant.compensation_image();
                match self.accumulators.iter().position(|a| a.fits(width, height, settings.accumulator, compensated)) {
                    Some(i) => {
                        let a = self.accumulators.remove(i);
                        self.accumulators.push(a);
                    }
                    None => {
                        if self.accumulators.len() >= CACHED_TARGETS {
                            self.accumulators.remove(0);
                        }
                        let a = Accumulators::new(&self.ctx, width, height, settings.accumulator, compensated)?;
                        self.accumulators.push(a);
                    }
                }
                let acc = self.accumulators.last().ok_or_else(|| Error::Unsupported("slice accumulators".into()))?;
                descriptors.push(Descriptor::StorageImage { binding: binding::ACCUMULATOR, view: acc.color.view() });
                // The images the dispatches read and write (an unbound compensation image left
                // from an earlier render is not touched).
                let mut images = vec![acc.color.handle()];
                if compensated {
                    let depth = acc.depth.as_ref().ok_or_else(|| Error::Unsupported("slice accumulators".into()))?;
                    descriptors
                        .push(Descriptor::StorageImage { binding: binding::ACCUMULATOR_DEPTH, view: depth.view() });
                    images.push(depth.handle());
                }
                if variant.skipping_binding() {
                    // One uvec2 per pixel: the first dispatch writes, the others read.
                    let bytes = width as u64 * height as u64 * 8;
                    let name = "slab ranges (empty-space skipping)";
                    let ranges =
                        per_pixel_buffer(&self.ctx, &mut self.slab_ranges, bytes, name, |range| Error::TooLarge {
                            what: format!("slices with empty-space skipping at {width}x{height}"),
                            asked: format!("{bytes} bytes of slab ranges (8 per pixel)"),
                            limit: format!(
                                "maxStorageBufferRange = {range}; render a smaller image or turn skipping off \
                                 ([render] empty_space_skipping = false)"
                            ),
                        })?;
                    descriptors.push(Descriptor::Storage { binding: binding::SLAB_RANGES, buffer: ranges });
                }
                let rect = slabs.rect;
                let full = rect == PixelRect::whole(width, height);
                // Pixels outside the rectangle are never dispatched: they get what a ray that
                // misses gives.
                let clear = (!full || slabs.dispatches == 0).then(|| Clear {
                    color: missing_ray_result(frame.settings, &variant.plan),
                    dispatched: (slabs.dispatches > 0).then_some(rect),
                });
                let k = match &stream {
                    Some(s) => s.slices_per_dispatch,
                    None => settings.slices_per_dispatch.min(slabs.slices.max(1)),
                };
                let page_layer = |d: u32| stream.as_ref().and_then(|s| s.dispatches.get(d as usize)).map_or(0, |p| p.0);
                let (o, n) = (slabs.plane_origin, slabs.plane_normal);
                let groups =
                    [group_count(rect.width(), WORKGROUP_SIZE[0]), group_count(rect.height(), WORKGROUP_SIZE[1]), 1];
                let planes = SlicePushConstants {
                    plane_origin: [o.x as f32, o.y as f32, o.z as f32, slabs.thickness as f32],
                    plane_normal: [n.x as f32, n.y as f32, n.z as f32, slabs.segment_length as f32],
                    rect: [rect.x0, rect.y0, rect.x1, rect.y1],
                    ..SlicePushConstants::default()
                };
                let (chunks, windows) =
                    stream.as_ref().map_or((&[][..], &[][..]), |s| (&s.ray_chunks[..], &s.slab_windows[..]));
                let dispatches = (0..slabs.dispatches)
                    .map(|d| {
                        let (push, name) = match (chunks.get(d as usize), windows.get(d as usize)) {
                            // A streamed view-aligned frame: a window of steps within one chunk.
                            (Some(chunk), Some(&(first, steps))) => {
                                let flags = chunk.flags(d as usize, chunks.len()) | chunk_flags::SLABS;
                                let push = SlicePushConstants {
                                    steps: [first, steps, slabs.slices, page_layer(d)],
                                    chunk_planes: [chunk.planes[0], chunk.planes[1], 0.0, 0.0],
                                    chunk: [chunk.axis, flags, 0, 0],
                                    ..planes
                                };
                                let axis = ["x", "y", "z"][chunk.axis as usize];
                                let end = first + steps;
                                (
                                    push,
                                    format!(
                                        "slabs {first}..{end}, {axis} in [{}, {}]",
                                        chunk.planes[0], chunk.planes[1]
                                    ),
                                )
                            }
                            _ => {
                                let first = d * k;
                                let steps = k.min(slabs.slices - first);
                                let push =
                                    SlicePushConstants { steps: [first, steps, slabs.slices, page_layer(d)], ..planes };
                                (push, format!("slabs {}..{}", first, first + steps))
                            }
                        };
                        Dispatch { name, groups, push: push.as_bytes().to_vec() }
                    })
                    .collect();
                (clear, dispatches, images)
            }
        };
        let pipeline = self.pipelines.get(&key).ok_or_else(|| Error::Unsupported("pipeline cache".into()))?;
        pipeline.write_descriptors(&descriptors);

        let stream_atlas = resources
            .streamed()
            .then(|| resources.bricks().map(|b| (resources.volume_image.handle(), b.slot_side(), b.texel_bytes)))
            .flatten();
        if let Some(Clear { color, dispatched: Some(_) }) = clear {
            let target = self.targets.last_mut().ok_or_else(|| Error::Unsupported("render target".into()))?;
            target.write_background(color)?;
        }
        let prepared = Prepared { plan, key, clear, dispatches, accumulators, stream, stream_atlas };
        if self.timestamps.as_ref().is_some_and(|ts| ts.count() < prepared.timestamps()) {
            self.timestamps = None;
            self.timestamps = TimestampQueries::new(&self.ctx, prepared.timestamps().next_power_of_two())?;
        }
        Ok(prepared)
    }

    /// Records a prepared frame in one command buffer: result and accumulators made writable,
    /// timestamps, optional clear, the dispatches with a barrier between consecutive ones, the
    /// output. Returns the names of the passes between consecutive timestamps (timestamp `i + 1`
    /// ends pass `i`). Streamed frames are recorded by [`Renderer::record_streamed`].
    fn record_prepared(&self, rec: &mut Recorder, prepared: &Prepared, output: &Output) -> Result<Vec<String>> {
        if prepared.stream.is_some() {
            return Err(Error::Unsupported("a streamed frame recorded in one command buffer".into()));
        }
        let mut stamps = self.frame_stamps(prepared);
        rec.begin_pass(frame_label(prepared));
        self.record_head(rec, prepared, &mut stamps)?;
        for i in 0..prepared.dispatches.len() {
            self.record_dispatch(rec, prepared, i, i == 0, None, &mut stamps)?;
        }
        self.record_output(rec, prepared, output, &mut stamps)?;
        rec.end_pass();
        Ok(stamps.passes)
    }

    /// Submits a streamed frame as one command buffer per dispatch, each with the bricks it
    /// uploads: the host reads dispatch i + 1's bricks into one staging buffer while the GPU
    /// copies dispatch i's from the other and renders (two buffers of the largest dispatch's
    /// uploads, so the host never holds a frame's bricks). Returns the pass names and the
    /// commands' trace.
    fn record_streamed(
        &self,
        prepared: &Prepared,
        staging: &mut [Buffer],
        source: &dyn crate::render::bricks::TexelSource,
        stamps: &mut FrameStamps,
        readback: bool,
    ) -> Result<Vec<TraceCommand>> {
        let stream = prepared.stream.as_ref().ok_or_else(|| Error::Unsupported("streamed frame".into()))?;
        let mut chain = self.ctx.submission_chain(self.tracing)?;
        let label = frame_label(prepared);
        let count = prepared.dispatches.len();
        if count == 0 {
            chain.submit(|rec| {
                rec.begin_pass(label);
                self.record_head(rec, prepared, stamps)?;
                if readback {
                    self.record_output(rec, prepared, &Output::Readback, stamps)?;
                }
                rec.end_pass();
                Ok(())
            })?;
        }
        let ring = staging.len();
        for i in 0..count {
            let uploads = if stream.staging_bytes(i) > 0 {
                let buffer = i % ring.max(1);
                if i >= ring {
                    // Dispatch i - ring copied from this buffer last (one submission each).
                    chain.wait(i - ring)?;
                }
                let b = staging.get_mut(buffer).ok_or_else(|| Error::Unsupported("stream staging".into()))?;
                let copies = b.write_with(|bytes| stream.write_uploads(i, source, bytes))?;
                Some((buffer, copies))
            } else {
                None
            };
            chain.submit(|rec| {
                rec.begin_pass(&format!("{label}, dispatch {} of {count}", i + 1));
                if i == 0 {
                    self.record_head(rec, prepared, stamps)?;
                } else {
                    // Written once the commands before have finished their compute work and this
                    // command buffer has started: the time in between is the GPU's wait for the
                    // host (its reads of this dispatch's bricks, the submission).
                    stamps.stamp(rec, IDLE_PASS.into(), vk::PipelineStageFlags2::COMPUTE_SHADER);
                }
                let uploads = uploads.as_ref().map(|(b, copies)| (&staging[*b], &copies[..]));
                // Each command buffer binds the pipeline anew.
                self.record_dispatch(rec, prepared, i, true, uploads, stamps)?;
                if readback && i + 1 == count {
                    self.record_output(rec, prepared, &Output::Readback, stamps)?;
                }
                rec.end_pass();
                Ok(())
            })?;
        }
        chain.finish()
    }

    /// The timestamps a frame writes, if the pool is large enough.
    fn frame_stamps(&self, prepared: &Prepared) -> FrameStamps<'_> {
        FrameStamps {
            timestamps: self.timestamps.as_ref().filter(|ts| ts.count() >= prepared.timestamps()),
            passes: Vec::new(),
        }
    }

    /// The start of a frame: timestamps reset, the previous frame's images discarded, the clear.
    fn record_head(&self, rec: &mut Recorder, prepared: &Prepared, stamps: &mut FrameStamps) -> Result<()> {
        let missing = || Error::Unsupported("renderer resources".into());
        let target = self.targets.last().ok_or_else(missing)?;
        let result = target.result.image().handle();
        let counts = target.sample_counts.buffer().handle();
        if let Some(ts) = stamps.timestamps {
            ts.reset(rec);
            ts.write(rec, vk::PipelineStageFlags2::NONE, 0);
        }
        // The previous contents are discarded: every pixel is written (or cleared) again, and
        // the first dispatch that reaches a pixel starts its accumulator state without reading.
        // The background's copy writes in TRANSFER_DST_OPTIMAL (GENERAL would do, but costs an
        // optimally tiled image its layout's speed: validation's performance warning).
        let (first_layout, first_access) = match prepared.clear {
            Some(Clear { dispatched: Some(_), .. }) => (vk::ImageLayout::TRANSFER_DST_OPTIMAL, Access::TRANSFER_WRITE),
            Some(Clear { dispatched: None, .. }) => (vk::ImageLayout::GENERAL, Access::CLEAR_WRITE),
            None => (vk::ImageLayout::GENERAL, Access::COMPUTE_STORAGE_WRITE),
        };
        let mut images = vec![(result, vk::ImageLayout::UNDEFINED, first_layout, Access::NONE, first_access)];
        images.extend(prepared.accumulators.iter().map(|&image| {
            (
                image,
                vk::ImageLayout::UNDEFINED,
                vk::ImageLayout::GENERAL,
                Access::NONE,
                Access::COMPUTE_STORAGE_READ_WRITE,
            )
        }));
        rec.barrier("frame: discard the previous frame's images", &images, &[]);
        let dispatched = !prepared.dispatches.is_empty();
        if let Some(clear) = prepared.clear {
            rec.begin_pass("clear to the background");
            match clear.dispatched {
                Some(rect) => {
                    let (regions, bytes) = target.background_regions(&rect.outside(target.width, target.height));
                    rec.copy_buffer_to_image_regions(target.background.handle(), result, &regions, bytes);
                }
                None => clear_color_image(rec, result, vk::ImageLayout::GENERAL, clear.color),
            }
            fill_buffer(rec, counts, target.sample_counts.buffer().size(), 0);
            // A copied background always has its dispatches (the rectangle they write), which
            // take the image in GENERAL.
            if dispatched {
                rec.barrier(
                    "clear: cleared result and counters to compute writes",
                    &[(result, first_layout, vk::ImageLayout::GENERAL, first_access, Access::COMPUTE_STORAGE_WRITE)],
                    &[(counts, Access::FILL_WRITE, Access::COMPUTE_STORAGE_READ_WRITE)],
                );
            }
            rec.end_pass();
            // After the copy or the clear, and the counters' fill (a clear command that older
            // validation layers track as a copy: Access::FILL_WRITE); one stage bit covers all.
            stamps.stamp(rec, "clear".into(), vk::PipelineStageFlags2::ALL_TRANSFER);
        }
        if let Some(states) = self.ray_states_of(prepared) {
            // The first chunk writes every ray's state over the previous frame's.
            rec.barrier(
                "stream: the previous frame's ray states before the first chunk writes them",
                &[],
                &[(states, Access::COMPUTE_STORAGE_READ_WRITE, Access::COMPUTE_STORAGE_WRITE)],
            );
        }
        if let Some(ranges) = self.slab_ranges_of(prepared) {
            // The first dispatch writes every pixel's range over the previous frame's.
            rec.barrier(
                "skipping: the previous frame's slab ranges before the first dispatch writes them",
                &[],
                &[(ranges, Access::COMPUTE_STORAGE_READ_WRITE, Access::COMPUTE_STORAGE_WRITE)],
            );
        }
        Ok(())
    }

    /// The slab ranges of a slice frame with empty-space skipping.
    fn slab_ranges_of(&self, prepared: &Prepared) -> Option<vk::Buffer> {
        match &prepared.plan {
            FramePlan::Slices { variant, .. } if variant.skipping_binding() => {
                self.slab_ranges.as_ref().map(|b| b.handle())
            }
            _ => None,
        }
    }

    /// A streamed ray caster's state buffer.
    fn ray_states_of(&self, prepared: &Prepared) -> Option<vk::Buffer> {
        match prepared.plan {
            FramePlan::RayCast(p) if p.streamed => self.ray_states.as_ref().map(|b| b.handle()),
            _ => None,
        }
    }

    /// Dispatch `i`: the barrier after the one before, a streamed volume's uploads (from
    /// `uploads`' staging buffer), the dispatch (`bind`: binding the pipeline and its set first).
    #[allow(clippy::too_many_arguments)]
    fn record_dispatch(
        &self,
        rec: &mut Recorder,
        prepared: &Prepared,
        i: usize,
        bind: bool,
        uploads: Option<(&Buffer, &[SlotUpload])>,
        stamps: &mut FrameStamps,
    ) -> Result<()> {
        let missing = || Error::Unsupported("renderer resources".into());
        let target = self.targets.last().ok_or_else(missing)?;
        let pipeline = self.pipelines.get(&prepared.key).ok_or_else(missing)?;
        let result = target.result.image().handle();
        let counts = target.sample_counts.buffer().handle();
        let dispatch = prepared.dispatches.get(i).ok_or_else(missing)?;
        rec.begin_pass(&dispatch.name);
        match (self.ray_states_of(prepared), i > 0) {
            (Some(states), true) => {
                // The next chunk reads the rays' state this one wrote; rays done here wrote
                // their pixel and count, which a later chunk must not overtake.
                storage_barrier(
                    rec,
                    "stream: ray states, result and counters between chunks",
                    &[result],
                    &[states, counts],
                    Access::COMPUTE_STORAGE_READ_WRITE,
                    Access::COMPUTE_STORAGE_READ_WRITE,
                );
            }
            (None, true) => {
                // The next slab reads what this one wrote, and overwrites what it read (the slab
                // ranges: written by the first dispatch, read by the others).
                let mut buffers = vec![counts];
                buffers.extend(self.slab_ranges_of(prepared));
                storage_barrier(
                    rec,
                    "slabs: accumulator, counters and slab ranges between dispatches",
                    &prepared.accumulators,
                    &buffers,
                    Access::COMPUTE_STORAGE_READ_WRITE,
                    Access::COMPUTE_STORAGE_READ_WRITE,
                );
            }
            _ => {}
        }
        if let Some((staging, copies)) = uploads.filter(|(_, c)| !c.is_empty()) {
            self.record_uploads(rec, prepared.stream_atlas.ok_or_else(missing)?, staging, copies);
        }
        let local_size = [WORKGROUP_SIZE[0], WORKGROUP_SIZE[1], 1];
        pipeline.dispatch(rec, bind, dispatch.groups, local_size, &dispatch.push);
        rec.end_pass();
        stamps.stamp(rec, dispatch.name.clone(), vk::PipelineStageFlags2::COMPUTE_SHADER);
        Ok(())
    }

    /// The result image and the sample counts to the host (readback) or the host's image.
    fn record_output(
        &self,
        rec: &mut Recorder,
        prepared: &Prepared,
        output: &Output,
        stamps: &mut FrameStamps,
    ) -> Result<()> {
        let missing = || Error::Unsupported("renderer resources".into());
        let target = self.targets.last().ok_or_else(missing)?;
        let (image_written, counts_written) = if !prepared.dispatches.is_empty() {
            (Access::COMPUTE_STORAGE_WRITE, Access::COMPUTE_STORAGE_WRITE)
        } else {
            (Access::CLEAR_WRITE, Access::FILL_WRITE)
        };
        rec.begin_pass("output");
        match (&target.result, output) {
            (ResultImage::Readback(readback), Output::Readback) => readback.record_copy_out(rec, image_written),
            (ResultImage::Blit(image), Output::Blit(host)) => {
                record_blit_to_target(rec, image.handle(), (target.width, target.height), image_written, host)
            }
            _ => return Err(missing()),
        }
        target.sample_counts.record_copy_out(rec, counts_written);
        rec.end_pass();
        // One stage per timestamp: ALL_TRANSFER covers the copies and the blit.
        stamps.stamp(rec, "output (readback or blit)".into(), vk::PipelineStageFlags2::ALL_TRANSFER);
        Ok(())
    }

    /// A streamed volume's uploads before a dispatch: the previous dispatches' samples of the
    /// atlas before its slots are overwritten, the copies from the staging buffer (written by
    /// the host before submission), then the copies before the next samples.
    fn record_uploads(
        &self,
        rec: &mut Recorder,
        (atlas, side, texel_bytes): (vk::Image, u32, u64),
        staging: &Buffer,
        uploads: &[SlotUpload],
    ) {
        let sampled = vk::ImageLayout::SHADER_READ_ONLY_OPTIMAL;
        let copy = vk::ImageLayout::TRANSFER_DST_OPTIMAL;
        rec.barrier(
            "stream: samples of the atlas before brick uploads overwrite slots",
            &[(atlas, sampled, copy, Access::COMPUTE_SAMPLED_READ, Access::TRANSFER_WRITE)],
            &[],
        );
        let regions: Vec<vk::BufferImageCopy> =
            uploads.iter().map(|u| crate::vk::transfer::box_copy(u.staging_offset, u.atlas_texel, [side; 3])).collect();
        let bytes: u64 = uploads.len() as u64 * (side as u64).pow(3) * texel_bytes;
        rec.copy_buffer_to_image_regions(staging.handle(), atlas, &regions, bytes);
        rec.barrier(
            "stream: uploaded bricks before the dispatch samples them",
            &[(atlas, copy, sampled, Access::TRANSFER_WRITE, Access::COMPUTE_SAMPLED_READ)],
            &[],
        );
    }

    /// Per-pass timings of the last frame and its GPU time (start to the end of the last
    /// dispatch, as before passes were timed), from its timestamps.
    fn read_timings(&self, names: &[String], wait: bool) -> Result<(Vec<PassTiming>, Option<u64>)> {
        let Some(ts) = self.timestamps.as_ref().filter(|_| !names.is_empty()) else { return Ok((Vec::new(), None)) };
        let ends = ts.all_ns(names.len() as u32, wait)?;
        let mut passes = Vec::with_capacity(names.len());
        let mut previous = 0;
        for (name, &end) in names.iter().zip(&ends) {
            passes.push(PassTiming { name: name.clone(), gpu_ns: end.saturating_sub(previous) });
            previous = end;
        }
        // The frame's GPU time ends with its last compute pass (or the clear when nothing was
        // dispatched): the output copy is not rendering; nor is a streamed frame's waiting.
        let last_render = names.len().saturating_sub(2);
        let idle: u64 = passes.iter().take(last_render + 1).filter(|p| p.name == IDLE_PASS).map(|p| p.gpu_ns).sum();
        Ok((passes, ends.get(last_render).map(|&end| end.saturating_sub(idle))))
    }
}
