//! Streaming a bricked volume whose bricks do not all fit the memory budget: each frame uploads
//! the bricks its dispatches need into the atlas just before the dispatch that samples them,
//! evicting the brick layers it has passed.
//!
//! - **Object-aligned slices.** A dispatch of slabs samples only within its slabs (plus the
//!   trilinear neighbour and the gradient taps, one voxel each way), so it needs the brick layers
//!   along the slicing axis that its slabs cross, with a margin.
//! - **The ray caster.** The frame is cut into chunks of brick layers along the axis nearest the
//!   view direction, one dispatch each. A ray is monotonic along every axis, so it crosses the
//!   chunks in order: outwards from the chunk that holds the eye, up one side and down the other.
//!   The dispatches follow that order (the eye's chunk, the chunks beyond it one way, then the
//!   other way); each marches the segments whose midpoints lie in its chunk and leaves the
//!   ray's state in a buffer for the next (raycast.comp, `RAY_STREAMED`). Each segment is
//!   marched once, in the order of one dispatch over the whole volume.
//! - **View-aligned slices**, whose slabs cross every layer, are chunked as the ray caster is:
//!   each chunk's dispatches, windows of K steps (those whose slabs meet the chunk's part of the
//!   box), composite the segments whose midpoints lie in the chunk (slice.glsl, `CHUNK_SLABS`),
//!   with the pixels' state in the accumulator between dispatches. A pixel's segments are then
//!   composited in its ray's order, each once, as in one traversal.
//!
//! Each change of the resident set gets its own version of the page table, stacked along z in
//! one image; a dispatch reads its version (its push constants name the layer). The samples
//! read the same texels as the single image, so the image is the same to the bit.
//!
//! The uploads are copies recorded between the dispatches on the compute queue, with barriers
//! (the previous dispatch's reads before a slot is overwritten; the copy before the next
//! dispatch's reads). The frame is submitted dispatch by dispatch, and the host reads the bricks
//! of the next dispatch into one of two staging buffers ([`StreamFrame::write_uploads`]) while
//! the GPU runs the previous one (`Renderer::record_streamed`); the GPU's copies themselves do
//! not overlap its dispatches, and a dedicated transfer queue is not used.

use std::collections::{BTreeMap, BTreeSet};

use crate::error::{Error, Result};
use crate::render::bricks::{page_entry, write_slot, BrickLayout, TexelBox, TexelSource};
use crate::render::resources::SceneResources;
use crate::render::slice::{check_dispatch_count, SliceOrder, SlicePlan};
use crate::scene::Camera;

/// Voxels of margin on each side of a dispatch's slabs, for the base voxels of its samples
/// (whose trilinear neighbours are in the same slot): the gradient taps (one voxel), the empty
/// segment a pixel's slab range may have at each end (one slab, at most a voxel), and the f32
/// rounding of sample positions against these f64 bounds (one).
const MARGIN_VOXELS: f64 = 3.0;

/// One copy of a slot's texels from the staging bytes into the atlas.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct SlotUpload {
    /// Offset in the staging bytes.
    pub(crate) staging_offset: u64,
    /// The slot's first texel in the atlas.
    pub(crate) atlas_texel: [u32; 3],
}

/// One dispatch of a streamed ray caster: the segments whose midpoints lie between two planes
/// across `axis`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct RayChunk {
    /// 0, 1 or 2: x, y or z.
    pub(crate) axis: u32,
    /// The low and high planes (world units along the axis).
    pub(crate) planes: [f32; 2],
    /// The low plane is the volume's low end (nothing lies before it), and the high one its
    /// high end.
    pub(crate) open: [bool; 2],
}

impl RayChunk {
    /// The `chunk_flags` of dispatch `i` of `count` at this chunk.
    pub(crate) fn flags(&self, i: usize, count: usize) -> u32 {
        use crate::render::raycast::chunk_flags;
        [
            (self.open[0], chunk_flags::LOW_OPEN),
            (self.open[1], chunk_flags::HIGH_OPEN),
            (i == 0, chunk_flags::FIRST),
            (i + 1 == count, chunk_flags::LAST),
        ]
        .iter()
        .filter(|(on, _)| *on)
        .fold(0, |f, (_, bit)| f | bit)
    }
}

/// What one frame streams.
#[derive(Debug, Clone)]
pub(crate) struct StreamFrame {
    /// Slabs per dispatch (the asked K, halved until one dispatch's bricks fit the atlas).
    pub(crate) slices_per_dispatch: u32,
    /// The ray caster's chunks, one per dispatch, in dispatch order (empty for object-aligned
    /// slices; view-aligned slices repeat a chunk for each of its windows).
    pub(crate) ray_chunks: Vec<RayChunk>,
    /// View-aligned slices: per dispatch, the window of steps it composites (first, count).
    pub(crate) slab_windows: Vec<(u32, u32)>,
    /// Per dispatch: the first page-table layer of its version, and the bricks uploaded before
    /// it (brick, slot).
    pub(crate) dispatches: Vec<(u32, Uploads)>,
    /// A slot for bricks left out as empty, and a brick of the values it holds (uploaded before
    /// the first dispatch).
    void: Option<(u32, [u32; 3])>,
    /// The page-table versions, each `grid` RGBA32I texels, stacked along z.
    pub(crate) page_versions: Vec<u8>,
    /// Versions in `page_versions`.
    pub(crate) versions: u32,
    /// The volume's bricks.
    layout: BrickLayout,
}

/// The slab indices (along the slicing axis, `u` in `[j, j + 1]`) that dispatch steps `[s0, s1)`
/// may touch, for rays going along the normal (`true`) or against it: ray order counts from the
/// near end of each ray, and dispatch order reverses it back to front.
fn slab_ranges(s0: u32, s1: u32, total: u32, back_to_front: bool, directions: &[bool]) -> Vec<(u32, u32)> {
    let mut ranges = Vec::new();
    for &along in directions {
        let range = if along != back_to_front { (s0, s1) } else { (total - s1, total - s0) };
        if !ranges.contains(&range) {
            ranges.push(range);
        }
    }
    ranges
}

/// The directions rays take along `normal`: along (`true`), against, or both, from the four
/// corner rays of the image (a linear function's sign over the frustum is that of its corners).
fn ray_directions(camera: &Camera, normal: glam::DVec3, width: u32, height: u32) -> Result<Vec<bool>> {
    let frame = camera.frame()?;
    let mut directions = Vec::new();
    for (px, py) in [(0.0, 0.0), (width as f64, 0.0), (0.0, height as f64), (width as f64, height as f64)] {
        let along = camera.ray(&frame, px, py, width, height).direction.dot(normal) >= 0.0;
        if !directions.contains(&along) {
            directions.push(along);
        }
    }
    Ok(directions)
}

/// A slot for the bricks left out as empty, and a brick of the values it holds.
type Void = Option<(u32, [u32; 3])>;

/// The slot of every constant brick, with the bricks that need not be uploaded sent to a "void"
/// slot where `leave_out_empty` (empty space adds exactly nothing to the frame: emission and
/// absorption or additive, without pre-integration). Such bricks are empty under the transfer
/// function with 26 empty neighbours: they read one slot holding a value of their own range,
/// whose extinction is zero. Samples there add zero either way, and no sample of a brick that
/// may absorb reaches them (its gradient taps stay within its neighbours). Returns the slots,
/// the void (its slot and a brick of the values it holds) and the slots it reserves.
fn leave_out_empty_bricks(
    resources: &SceneResources,
    layout: &BrickLayout,
    constant_slot: &[i32],
    leave_out_empty: bool,
) -> (Vec<i32>, Void, u32) {
    let mut constant_slot = constant_slot.to_vec();
    let mut void: Option<(u32, [u32; 3])> = None;
    if leave_out_empty && layout.slots > layout.constant_slots + 1 {
        if let Some(grid) = resources.stream_occupancy() {
            let void_slot = layout.slots - 1;
            let [gx, gy, _] = layout.grid;
            for (i, &code) in grid.codes.iter().enumerate() {
                if (2..crate::render::empty_space::OCCUPIED_BIT).contains(&code) && constant_slot[i] < 0 {
                    constant_slot[i] = void_slot as i32;
                    let i = i as u32;
                    void.get_or_insert((void_slot, [i % gx, (i / gx) % gy, i / (gx * gy)]));
                }
            }
        }
    }
    let reserved = void.is_some() as u32;
    (constant_slot, void, reserved)
}

/// A streamed volume's bricks and the slots of its constant bricks, with those left out as
/// empty ([`leave_out_empty_bricks`]).
fn streamed_bricks(resources: &SceneResources, leave_out_empty: bool) -> Result<(&BrickLayout, Vec<i32>, Void, u32)> {
    let (Some(layout), Some(source)) = (resources.bricks(), resources.stream_source()) else {
        return Err(Error::Unsupported("streaming a volume that is not streamed".into()));
    };
    let (constant_slot, void, reserved) =
        leave_out_empty_bricks(resources, layout, &source.constant_slot, leave_out_empty);
    Ok((layout, constant_slot, void, reserved))
}

/// The refusal of a residency that does not fit: too many page-table versions, or one
/// dispatch's layers beyond the atlas (`what`).
fn residency_error(resources: &SceneResources, layout: &BrickLayout, failure: Failure, what: &str, max: u32) -> Error {
    let volume = &resources.volume;
    match failure {
        Failure::Versions(n) => Error::TooLarge {
            what: format!("streamed volume `{}`", volume.name()),
            asked: format!("{n} page-table versions of {} bricks deep", layout.grid[2]),
            limit: format!("maxImageDimension3D = {max}; raise --memory-budget or use larger bricks"),
        },
        Failure::Capacity => Error::TooLarge {
            what: format!("streamed volume `{}`", volume.name()),
            asked: format!("the bricks of {what}"),
            limit: format!(
                "{} atlas slots ({} for constant bricks) within the memory budget of {} bytes; raise \
                 --memory-budget or use smaller bricks (--brick-size)",
                layout.slots,
                layout.constant_slots,
                resources.memory_budget()
            ),
        },
    }
}

/// Plans the uploads of one frame of `slabs` (object-aligned, in `order`, `k` slabs per
/// dispatch) for a streamed volume, halving K until every dispatch's bricks fit the atlas;
/// `leave_out_empty` where empty space adds exactly nothing to the frame.
pub(crate) fn plan_stream(
    resources: &SceneResources,
    slabs: &SlicePlan,
    camera: &Camera,
    (order, k): (SliceOrder, u32),
    (width, height): (u32, u32),
    max_dimension: u32,
    leave_out_empty: bool,
) -> Result<StreamFrame> {
    let (layout, constant_slot, void, reserved) = streamed_bricks(resources, leave_out_empty)?;
    let Some(axis) = slabs.axis else {
        // View-aligned slabs stream by chunks (`plan_view_stream`).
        return Err(Error::Unsupported("object-aligned streaming of view-aligned slabs".into()));
    };
    let directions = ray_directions(camera, slabs.plane_normal, width, height)?;
    let volume = &resources.volume;
    let spacing = volume.spacing()[axis];
    let box_min = volume.world_box().0[axis];
    let n_voxels = volume.dims()[axis] as f64;
    let b = layout.brick_size as f64;
    // The brick layers along the axis that slabs [j0, j1) need.
    let layers_of = |j0: u32, j1: u32| {
        let world = |j: u32| slabs.plane_origin[axis] + j as f64 * slabs.thickness;
        let cell = |w: f64| (w - box_min) / spacing;
        let lo = (cell(world(j0)) - 0.5).floor() - MARGIN_VOXELS;
        let hi = (cell(world(j1)) - 0.5).floor() + MARGIN_VOXELS;
        let lo = lo.clamp(0.0, n_voxels - 1.0);
        let hi = hi.clamp(0.0, n_voxels - 1.0);
        ((lo / b).floor() as u32, (hi / b).floor() as u32)
    };
    let back_to_front = order == SliceOrder::BackToFront;
    let total = slabs.slices;
    let scene_k = k.max(1);
    let mut k = scene_k;
    loop {
        let count = if slabs.dispatches == 0 { 0 } else { total.div_ceil(k) };
        // Halving K for the atlas's capacity multiplies the dispatches.
        check_dispatch_count(count as u64, total as u64, scene_k, (k != scene_k).then_some(k))?;
        let needs: Vec<BTreeSet<u32>> = (0..count)
            .map(|d| {
                let (s0, s1) = (d * k, ((d + 1) * k).min(total));
                let mut needed = BTreeSet::new();
                for (j0, j1) in slab_ranges(s0, s1, total, back_to_front, &directions) {
                    let (l0, l1) = layers_of(j0, j1);
                    needed.extend(l0..=l1);
                }
                needed
            })
            .collect();
        match simulate(layout, &constant_slot, reserved, &needs, axis, max_dimension) {
            Ok(plan) => {
                let mut frame = finish(plan, void, layout);
                frame.slices_per_dispatch = k;
                return Ok(frame);
            }
            Err(Failure::Capacity) if k > 1 => k /= 2,
            Err(failure) => {
                return Err(residency_error(resources, layout, failure, "one slab's layers", max_dimension))
            }
        }
    }
}

/// Plans one frame of view-aligned `slabs` for a streamed volume: the ray caster's chunks
/// ([`plan_ray_stream`]), with the longest segment a slab cuts from a ray as the step (its
/// samples reach that far beyond a chunk's planes), in reverse for back-to-front order. Each
/// chunk's dispatches are the windows of `k` steps that may hold one of its segments.
pub(crate) fn plan_view_stream(
    resources: &SceneResources,
    slabs: &SlicePlan,
    camera: &Camera,
    (order, k, (width, height)): (SliceOrder, u32, (u32, u32)),
    max_dimension: u32,
    leave_out_empty: bool,
) -> Result<StreamFrame> {
    let frame = camera.frame()?;
    // A slab's segment along a ray is thickness / |cos| of the ray's angle to the normal, longest
    // at a corner of the image (the normal is the view direction).
    let mut reach = slabs.thickness;
    for (px, py) in [(0.0, 0.0), (width as f64, 0.0), (0.0, height as f64), (width as f64, height as f64)] {
        let cos = camera.ray(&frame, px, py, width, height).direction.dot(slabs.plane_normal).abs();
        reach = reach.max(slabs.thickness / cos.max(1e-6));
    }
    // Back to front, each ray crosses the reversed chunks from its far end (the eye's chunk last).
    let back_to_front = order == SliceOrder::BackToFront;
    let mut stream = plan_chunks(resources, camera, reach, back_to_front, max_dimension, leave_out_empty)?;
    // Each chunk's dispatches: the windows of K steps that may hold one of its segments (each
    // pixel's slabs in a window are one loop, so K keeps it within a driver's loop budget, as
    // without streaming). A segment whose midpoint lies in the chunk is in a slab that meets the
    // chunk's part of the box.
    let k = k.max(1);
    let directions = ray_directions(camera, slabs.plane_normal, width, height)?;
    let (box_min, box_max) = resources.volume.world_box();
    let total = slabs.slices;
    let (mut chunks, mut dispatches, mut windows) = (Vec::new(), Vec::new(), Vec::new());
    for (chunk, (layer, uploads)) in stream.ray_chunks.iter().zip(std::mem::take(&mut stream.dispatches)) {
        let axis = chunk.axis as usize;
        let (mut lo, mut hi) = (box_min, box_max);
        if !chunk.open[0] {
            lo[axis] = chunk.planes[0] as f64;
        }
        if !chunk.open[1] {
            hi[axis] = chunk.planes[1] as f64;
        }
        let u = |p: glam::DVec3| (p - slabs.plane_origin).dot(slabs.plane_normal) / slabs.thickness;
        let corners = (0..8).map(|c| {
            glam::DVec3::new(
                if c & 1 == 0 { lo.x } else { hi.x },
                if c & 2 == 0 { lo.y } else { hi.y },
                if c & 4 == 0 { lo.z } else { hi.z },
            )
        });
        let (u_lo, u_hi) = corners.map(u).fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), x| (a.min(x), b.max(x)));
        // One slab more each side for rounding.
        let j0 = (u_lo.floor() - 1.0).clamp(0.0, total as f64) as u32;
        let j1 = (u_hi.ceil() + 1.0).clamp(0.0, total as f64) as u32;
        let steps = slab_ranges(j0, j1, total, back_to_front, &directions);
        let mut kept: Vec<(u32, u32)> = (0..total.div_ceil(k))
            .map(|w| (w * k, k.min(total - w * k)))
            .filter(|&(first, n)| steps.iter().any(|&(s0, s1)| first < s1 && s0 < first + n))
            .collect();
        if kept.is_empty() {
            // The chunk's uploads still come before its (empty) dispatch.
            kept.push((0, k.min(total)));
        }
        // Each chunk has its own windows: the frame's dispatches are their sum.
        check_dispatch_count((windows.len() + kept.len()) as u64, total as u64, k, None)?;
        for (i, window) in kept.into_iter().enumerate() {
            chunks.push(*chunk);
            dispatches.push((layer, if i == 0 { uploads.clone() } else { Vec::new() }));
            windows.push(window);
        }
    }
    stream.ray_chunks = chunks;
    stream.dispatches = dispatches;
    stream.slab_windows = windows;
    stream.slices_per_dispatch = k;
    Ok(stream)
}

/// Plans one frame of the ray caster for a streamed volume: chunks of brick layers along the
/// axis nearest the view direction (or the next nearest, where one chunk's layers across it do
/// not fit the atlas), in the order rays cross them, as thick as every chunk's bricks fit.
/// `step` is the world step; `leave_out_empty` as for slices.
pub(crate) fn plan_ray_stream(
    resources: &SceneResources,
    camera: &Camera,
    step: f64,
    max_dimension: u32,
    leave_out_empty: bool,
) -> Result<StreamFrame> {
    plan_chunks(resources, camera, step, false, max_dimension, leave_out_empty)
}

/// [`plan_ray_stream`] for samples that reach `step` beyond a chunk's planes, the chunks in
/// reverse (`reverse`: back to front) or in the order rays cross them.
fn plan_chunks(
    resources: &SceneResources,
    camera: &Camera,
    step: f64,
    reverse: bool,
    max_dimension: u32,
    leave_out_empty: bool,
) -> Result<StreamFrame> {
    let (layout, constant_slot, void, reserved) = streamed_bricks(resources, leave_out_empty)?;
    let frame = camera.frame()?;
    let forward = frame.forward;
    let mut axes = [0usize, 1, 2];
    axes.sort_by(|&a, &b| forward[b].abs().total_cmp(&forward[a].abs()));
    let eye = match camera.projection {
        crate::scene::Projection::Perspective { .. } => Some(camera.eye),
        // Parallel rays all cross the chunks one way.
        crate::scene::Projection::Orthographic { .. } => None,
    };
    let mut first_failure = None;
    for axis in axes {
        let chunking = RayChunking::new(resources, layout, axis, step);
        // The thickest chunks that fit: a bisection over the thickness (thicker chunks need
        // more slots), each try planned on the host only.
        let plan_for = |per_chunk: u32| {
            let mut order = chunking.order(per_chunk, eye.map(|e| e[axis]), forward[axis]);
            if reverse {
                order.reverse();
            }
            let needs: Vec<BTreeSet<u32>> = order.iter().map(|&c| chunking.needed_layers(c, per_chunk)).collect();
            simulate(layout, &constant_slot, reserved, &needs, axis, max_dimension).map(|plan| (plan, order))
        };
        let (mut per_chunk, mut planned) = (chunking.layers, plan_for(chunking.layers));
        if matches!(planned, Err(Failure::Capacity)) && chunking.layers > 1 {
            // Invariant: `fits` fits (or is 0), `fails` does not.
            let (mut fits, mut fails) = (0, chunking.layers);
            let mut best = plan_for(1);
            if best.is_ok() {
                fits = 1;
                while fails - fits > 1 {
                    let mid = fits + (fails - fits) / 2;
                    match plan_for(mid) {
                        Ok(p) => {
                            fits = mid;
                            best = Ok(p);
                        }
                        Err(_) => fails = mid,
                    }
                }
            }
            per_chunk = fits.max(1);
            planned = best;
        }
        match planned {
            Ok((plan, order)) => {
                let mut stream = finish(plan, void, layout);
                stream.ray_chunks = order.iter().map(|&c| chunking.chunk(c, per_chunk)).collect();
                return Ok(stream);
            }
            Err(failure) => {
                first_failure.get_or_insert(failure);
            }
        }
    }
    let failure = first_failure.unwrap_or(Failure::Capacity);
    Err(residency_error(resources, layout, failure, "one chunk of brick layers", max_dimension))
}

/// The brick layers along one axis, cut into chunks for the ray caster.
///
/// A chunk's samples reach `margin` voxels beyond its planes, and a sample's trilinear base
/// voxel half a voxel below it. Planes on brick boundaries would make a chunk of W layers need
/// W + 2 (a neighbour each side); planes `shift` voxels past the boundaries (margin + ½ +
/// rounding), where the margin is below half a brick, make it need W + 1: its samples start in
/// its first layer and end in the first layer of the next chunk.
struct RayChunking {
    axis: usize,
    /// Brick layers along the axis.
    layers: u32,
    brick: u32,
    spacing: f64,
    box_min: f64,
    /// How far a chunk's samples reach beyond its planes, in voxels.
    margin: f64,
    /// Voxels from a brick boundary to the chunk plane that follows it.
    shift: f64,
}

impl RayChunking {
    fn new(resources: &SceneResources, layout: &BrickLayout, axis: usize, step: f64) -> Self {
        let volume = &resources.volume;
        let spacing = volume.spacing()[axis];
        // A chunk's segments have their midpoints between its planes. Their samples reach a step
        // beyond (the isosurface's previous sample and its refinement; half a step for the back
        // value of pre-integration), the gradient taps one voxel more, plus f32 rounding.
        let margin = step / spacing + 1.0 + 0.01;
        let brick = layout.brick_size;
        let shift = if 2.0 * margin + 0.5 < brick as f64 { margin + 0.5 + 0.01 } else { 0.0 };
        Self { axis, layers: layout.grid[axis], brick, spacing, box_min: volume.world_box().0[axis], margin, shift }
    }

    /// The cell coordinate (voxel units from the box's low face) of the plane after layer l - 1.
    fn plane_cell(&self, l: u32) -> f64 {
        (l * self.brick) as f64 + self.shift
    }

    /// The layers chunk `c` (of `per_chunk` layers) samples: the bricks of the trilinear base
    /// voxels of every tap within the margin of its planes (an open end reaches nothing beyond
    /// the volume).
    fn needed_layers(&self, c: u32, per_chunk: u32) -> BTreeSet<u32> {
        let (l0, l1) = (c * per_chunk, ((c + 1) * per_chunk).min(self.layers));
        let b = self.brick as f64;
        let layer_of_tap = |cell: f64| ((cell - 0.5).floor() / b).floor().clamp(0.0, (self.layers - 1) as f64) as u32;
        let low = if l0 == 0 { 0.0 } else { self.plane_cell(l0) - self.margin };
        let high =
            if l1 == self.layers { (self.layers * self.brick) as f64 } else { self.plane_cell(l1) + self.margin };
        (layer_of_tap(low)..=layer_of_tap(high)).collect()
    }

    /// The dispatch order of the chunks: the eye's chunk (clamped to the volume; for parallel
    /// rays the first along `forward`), the chunks beyond it, then those before it backwards.
    fn order(&self, per_chunk: u32, eye: Option<f64>, forward: f64) -> Vec<u32> {
        let count = self.layers.div_ceil(per_chunk);
        let first = match eye {
            // The chunk whose f32 planes, the ones the shader compares with, hold the eye.
            Some(e) => {
                let e = e as f32;
                let holds = |c: &u32| {
                    let chunk = self.chunk(*c, per_chunk);
                    (chunk.open[0] || chunk.planes[0] <= e) && (chunk.open[1] || e < chunk.planes[1])
                };
                (0..count).find(holds).unwrap_or(0)
            }
            None if forward >= 0.0 => 0,
            None => count - 1,
        };
        (first..count).chain((0..first).rev()).collect()
    }

    /// Chunk `c`'s planes: the plane after layer l - 1 is the same f32 in both chunks that
    /// share it.
    fn chunk(&self, c: u32, per_chunk: u32) -> RayChunk {
        let (l0, l1) = (c * per_chunk, ((c + 1) * per_chunk).min(self.layers));
        let plane = |l: u32| (self.box_min + self.plane_cell(l) * self.spacing) as f32;
        RayChunk { axis: self.axis as u32, planes: [plane(l0), plane(l1)], open: [l0 == 0, l1 == self.layers] }
    }
}

/// Bricks uploaded before a dispatch: (brick, slot).
type Uploads = Vec<([u32; 3], u32)>;

/// Why a frame's residency could not be planned.
enum Failure {
    /// One dispatch's layers need more slots than the atlas has.
    Capacity,
    /// The page-table versions (this many) would stack beyond `maxImageDimension3D`.
    Versions(usize),
}

/// A frame's residency, before the texels are copied.
struct Simulated {
    /// Per dispatch: version index and uploads.
    dispatches: Vec<(u32, Uploads)>,
    /// Per version: the slot of every brick (−1: not resident).
    versions: Vec<Vec<i32>>,
}

/// The residency of a frame whose dispatches need the brick layers `needs` (along `axis`), in
/// order: each dispatch evicts the layers it does not need and uploads those it lacks.
fn simulate(
    layout: &BrickLayout,
    constant_slot: &[i32],
    reserved: u32,
    needs: &[BTreeSet<u32>],
    axis: usize,
    max_dimension: u32,
) -> std::result::Result<Simulated, Failure> {
    let [gx, gy, gz] = layout.grid;
    let brick_index = |b: [u32; 3]| (b[0] + gx * (b[1] + gy * b[2])) as usize;
    // The bricks of each layer along the axis that are not constant (one pass over the grid).
    let mut layer_bricks: Vec<Vec<[u32; 3]>> = vec![Vec::new(); layout.grid[axis] as usize];
    for z in 0..gz {
        for y in 0..gy {
            for x in 0..gx {
                let b = [x, y, z];
                if constant_slot[brick_index(b)] < 0 {
                    layer_bricks[b[axis] as usize].push(b);
                }
            }
        }
    }
    let mut free: Vec<u32> = (layout.constant_slots..layout.slots - reserved).rev().collect();
    let mut resident: BTreeMap<u32, Vec<([u32; 3], u32)>> = BTreeMap::new();
    let mut slot_of: Vec<i32> = constant_slot.to_vec();
    let mut versions: Vec<Vec<i32>> = Vec::new();
    let mut dispatches = Vec::new();
    for needed in needs {
        let evicted: Vec<u32> = resident.keys().copied().filter(|l| !needed.contains(l)).collect();
        let mut changed = versions.is_empty();
        for l in evicted {
            for (b, slot) in resident.remove(&l).unwrap_or_default() {
                free.push(slot);
                slot_of[brick_index(b)] = -1;
                changed = true;
            }
        }
        let mut uploads = Vec::new();
        for &l in needed {
            if resident.contains_key(&l) {
                continue;
            }
            let mut here = Vec::new();
            for &b in layer_bricks.get(l as usize).map_or(&[][..], |v| &v[..]) {
                let slot = free.pop().ok_or(Failure::Capacity)?;
                slot_of[brick_index(b)] = slot as i32;
                here.push((b, slot));
                uploads.push((b, slot));
            }
            resident.insert(l, here);
            changed = true;
        }
        if changed {
            versions.push(slot_of.clone());
        }
        dispatches.push(((versions.len() - 1) as u32, uploads));
    }
    if versions.len() as u64 * gz as u64 > max_dimension as u64 {
        return Err(Failure::Versions(versions.len()));
    }
    Ok(Simulated { dispatches, versions })
}

/// Writes the page-table versions of a planned residency; the texels are read dispatch by
/// dispatch ([`StreamFrame::write_uploads`]), while the GPU renders the dispatches before.
fn finish(plan: Simulated, void: Option<(u32, [u32; 3])>, layout: &BrickLayout) -> StreamFrame {
    let [gx, gy, gz] = layout.grid;
    let mut page_versions = Vec::with_capacity(plan.versions.len() * layout.page_table_bytes() as usize);
    for slots in &plan.versions {
        for z in 0..gz {
            for y in 0..gy {
                for x in 0..gx {
                    let slot = slots[(x + gx * (y + gy * z)) as usize];
                    // A brick that is not resident is never sampled by this version's dispatches;
                    // its entry points at slot 0 so that a fetch stays inside the atlas.
                    let mut entry = page_entry([x, y, z], slot.max(0) as u32, layout);
                    if slot < 0 {
                        entry[12..].copy_from_slice(&(-1i32).to_ne_bytes());
                    }
                    page_versions.extend_from_slice(&entry);
                }
            }
        }
    }
    StreamFrame {
        slices_per_dispatch: 0,
        ray_chunks: Vec::new(),
        slab_windows: Vec::new(),
        dispatches: plan.dispatches.into_iter().map(|(version, uploads)| (version * gz, uploads)).collect(),
        void,
        page_versions,
        versions: plan.versions.len() as u32,
        layout: layout.clone(),
    }
}

impl StreamFrame {
    /// Bytes of one slot's texels.
    fn slot_bytes(&self) -> u64 {
        (self.layout.slot_side() as u64).pow(3) * self.layout.texel_bytes
    }

    /// Slots dispatch `d` uploads (the void slot with the first).
    fn upload_count(&self, d: usize) -> u64 {
        self.dispatches.get(d).map_or(0, |(_, u)| u.len() as u64) + (d == 0 && self.void.is_some()) as u64
    }

    /// Staging bytes of dispatch `d`'s uploads.
    pub(crate) fn staging_bytes(&self, d: usize) -> u64 {
        self.upload_count(d) * self.slot_bytes()
    }

    /// Staging bytes of the dispatch that uploads the most.
    pub(crate) fn max_staging_bytes(&self) -> u64 {
        (0..self.dispatches.len()).map(|d| self.staging_bytes(d)).max().unwrap_or(0)
    }

    /// Reads dispatch `d`'s bricks from `source` into `staging` (at least
    /// [`StreamFrame::staging_bytes`] long), slot after slot, and returns their copies into the
    /// atlas. The void slot, before the first dispatch, gets the first voxel of an empty brick
    /// in every texel.
    pub(crate) fn write_uploads(
        &self,
        d: usize,
        source: &dyn TexelSource,
        staging: &mut [u8],
    ) -> Result<Vec<SlotUpload>> {
        let layout = &self.layout;
        let side = layout.slot_side() as usize;
        let texel_bytes = layout.texel_bytes as usize;
        let slot_bytes = self.slot_bytes();
        if (staging.len() as u64) < self.staging_bytes(d) {
            return Err(Error::Unsupported("stream staging smaller than a dispatch's uploads".into()));
        }
        let [sx, sy, _] = layout.atlas_slots;
        let atlas_texel = |slot: u32| [slot % sx, (slot / sx) % sy, slot / (sx * sy)].map(|c| c * side as u32);
        let mut copies = Vec::with_capacity(self.upload_count(d) as usize);
        let mut offset = 0u64;
        if let (0, Some((slot, brick))) = (d, self.void) {
            let value = source.texel_box(brick.map(|c| c * layout.brick_size), [1; 3])?;
            for t in staging[..slot_bytes as usize].chunks_exact_mut(texel_bytes) {
                t.copy_from_slice(&value);
            }
            copies.push(SlotUpload { staging_offset: 0, atlas_texel: atlas_texel(slot) });
            offset = slot_bytes;
        }
        for &(brick, slot) in self.dispatches.get(d).map_or(&[][..], |(_, u)| &u[..]) {
            let dst = &mut staging[offset as usize..(offset + slot_bytes) as usize];
            let texels = TexelBox::read(source, brick.map(|c| c * layout.brick_size), [side as u32; 3])?;
            write_slot(&texels, layout.brick_size, brick, dst, 0, (side, side * side));
            copies.push(SlotUpload { staging_offset: offset, atlas_texel: atlas_texel(slot) });
            offset += slot_bytes;
        }
        Ok(copies)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ray_chunks_need_one_layer_more_than_they_hold_and_start_at_the_eye() {
        // 8 layers of 16 voxels from -64; samples reach 1.51 voxels past a plane (half a voxel
        // step), so the planes sit 2.02 voxels past the brick boundaries.
        let chunking =
            RayChunking { axis: 0, layers: 8, brick: 16, spacing: 1.0, box_min: -64.0, margin: 1.51, shift: 2.02 };
        let layers = |c, w| chunking.needed_layers(c, w).into_iter().collect::<Vec<_>>();
        assert_eq!(layers(0, 1), vec![0, 1]);
        assert_eq!(layers(2, 1), vec![2, 3]);
        assert_eq!(layers(7, 1), vec![7]);
        assert_eq!(layers(1, 3), vec![3, 4, 5, 6]);
        // Without the shift (a margin beyond half a brick), a neighbour each side.
        let wide = RayChunking { margin: 9.0, shift: 0.0, ..chunking };
        assert_eq!(wide.needed_layers(2, 1).into_iter().collect::<Vec<_>>(), vec![1, 2, 3]);
        // Chunks of two layers: planes at -64 (open), -29.98, 2.02, 34.02, 64 (open).
        assert_eq!(chunking.chunk(1, 2).planes, [-29.98, 2.02]);
        assert_eq!(chunking.chunk(0, 2).open, [true, false]);
        assert_eq!(chunking.order(2, Some(-100.0), 0.0), vec![0, 1, 2, 3]);
        assert_eq!(chunking.order(2, Some(100.0), 0.0), vec![3, 2, 1, 0]);
        assert_eq!(chunking.order(2, Some(0.0), 0.0), vec![1, 2, 3, 0]);
        assert_eq!(chunking.order(2, Some(2.02), 0.0), vec![2, 3, 1, 0]);
        assert_eq!(chunking.order(2, None, 0.5), vec![0, 1, 2, 3]);
        assert_eq!(chunking.order(2, None, -0.5), vec![3, 2, 1, 0]);
    }

    #[test]
    fn dispatch_steps_map_to_slabs_by_order_and_ray_direction() {
        // Front to back along the normal: step = slab.
        assert_eq!(slab_ranges(2, 5, 10, false, &[true]), vec![(2, 5)]);
        // Against the normal, or back to front: counted from the other end.
        assert_eq!(slab_ranges(2, 5, 10, false, &[false]), vec![(5, 8)]);
        assert_eq!(slab_ranges(2, 5, 10, true, &[true]), vec![(5, 8)]);
        assert_eq!(slab_ranges(2, 5, 10, true, &[false]), vec![(2, 5)]);
        // Rays both ways: both.
        assert_eq!(slab_ranges(2, 5, 10, false, &[true, false]), vec![(2, 5), (5, 8)]);
    }
}
