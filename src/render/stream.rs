//! Streaming a bricked volume whose bricks do not all fit the memory budget: each frame of
//! object-aligned slices uploads the bricks its slabs need into the atlas just before the
//! dispatch that samples them, in the slabs' order, evicting the brick layers it has passed.
//!
//! A dispatch of object-aligned slabs samples only within its slabs (plus the trilinear
//! neighbour and the gradient taps, one voxel each way), so it needs the brick layers along the
//! slicing axis that its slabs cross, with a margin. Each change of the resident set gets its own
//! version of the page table, stacked along z in one image; a dispatch reads its version
//! (slice.glsl sets the layer from its push constants). The samples read the same texels as the
//! single image, so the image is the same to the bit.
//!
//! The uploads are copies recorded between the dispatches on the compute queue, with barriers
//! (the previous dispatch's reads before a slot is overwritten; the copy before the next
//! dispatch's reads): they do not overlap the rendering, and a dedicated transfer queue is not
//! used. The ray caster and view-aligned slices, whose samples are not ordered by layer, are
//! refused for streamed volumes.

use std::collections::BTreeMap;

use crate::error::{Error, Result};
use crate::render::bricks::{page_entry, write_slot, BrickLayout, TexelBox, TexelSource};
use crate::render::resources::SceneResources;
use crate::render::slice::{SliceOrder, SlicePlan};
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

/// What one frame streams.
#[derive(Debug, Clone, Default)]
pub(crate) struct StreamFrame {
    /// Slabs per dispatch (the asked K, halved until one dispatch's bricks fit the atlas).
    pub(crate) slices_per_dispatch: u32,
    /// Per dispatch: the first page-table layer of its version, and the uploads before it.
    pub(crate) dispatches: Vec<(u32, Vec<SlotUpload>)>,
    /// The page-table versions, each `grid` RGBA32I texels, stacked along z.
    pub(crate) page_versions: Vec<u8>,
    /// Versions in `page_versions`.
    pub(crate) versions: u32,
    /// The texels of every upload, one slot after another.
    pub(crate) staging: Vec<u8>,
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
    let (Some(layout), Some(source)) = (resources.bricks(), resources.stream_source()) else {
        return Err(Error::Unsupported("streaming a volume that is not streamed".into()));
    };
    // Where empty space adds exactly nothing (emission-absorption and additive without
    // pre-integration), bricks that the transfer function leaves empty and whose 26 neighbours
    // are empty too are not uploaded: they read one "void" slot holding a value of their own
    // range, whose extinction is zero. Samples there add zero either way, and no sample of a
    // brick that may absorb reaches them (its gradient taps stay within its neighbours).
    let mut constant_slot = source.constant_slot.clone();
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
    let Some(axis) = slabs.axis else {
        return Err(streaming_refusal(resources, "view-aligned slices"));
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
    let mut k = k.max(1);
    loop {
        let simulated =
            simulate(layout, &constant_slot, reserved, slabs, order, k, &directions, axis, &layers_of, max_dimension);
        match simulated {
            Ok(plan) => return fill(plan, void, layout, &crate::render::resources::VolumeTexels(volume)),
            Err(Failure::Versions(n)) => {
                return Err(Error::TooLarge {
                    what: format!("streamed volume `{}`", volume.name()),
                    asked: format!("{n} page-table versions of {} bricks deep", layout.grid[2]),
                    limit: format!("maxImageDimension3D = {max_dimension}; raise --memory-budget or use larger bricks"),
                })
            }
            Err(Failure::Capacity) if k > 1 => k /= 2,
            Err(Failure::Capacity) => {
                return Err(Error::TooLarge {
                    what: format!("streamed volume `{}`", volume.name()),
                    asked: "the bricks of one slab's layers".into(),
                    limit: format!(
                        "{} atlas slots ({} for constant bricks) within the memory budget of {} bytes; raise \
                         --memory-budget or use smaller bricks (--brick-size)",
                        layout.slots,
                        layout.constant_slots,
                        resources.memory_budget()
                    ),
                })
            }
        }
    }
}

/// The refusal of a path that cannot stream.
pub(crate) fn streaming_refusal(resources: &SceneResources, what: &str) -> Error {
    let layout = resources.bricks();
    Error::InvalidSettings(format!(
        "volume `{}` is streamed ({}): {what} need every brick resident; render it with object-aligned slices \
         (--path slice, [slice] geometry = \"object\") or raise the memory budget (--memory-budget)",
        resources.volume.name(),
        layout.map(|l| l.describe()).unwrap_or_default()
    ))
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
    k: u32,
    /// Per dispatch: version index and uploads.
    dispatches: Vec<(u32, Uploads)>,
    /// Per version: the slot of every brick (−1: not resident).
    versions: Vec<Vec<i32>>,
}

#[allow(clippy::too_many_arguments)]
fn simulate(
    layout: &BrickLayout,
    constant_slot: &[i32],
    reserved: u32,
    slabs: &SlicePlan,
    order: SliceOrder,
    k: u32,
    directions: &[bool],
    axis: usize,
    layers_of: &dyn Fn(u32, u32) -> (u32, u32),
    max_dimension: u32,
) -> std::result::Result<Simulated, Failure> {
    let [gx, gy, gz] = layout.grid;
    let back_to_front = order == SliceOrder::BackToFront;
    let brick_index = |b: [u32; 3]| (b[0] + gx * (b[1] + gy * b[2])) as usize;
    // The bricks of layer l along the axis that are not constant.
    let layer_bricks = |l: u32| {
        let mut out = Vec::new();
        for z in 0..gz {
            for y in 0..gy {
                for x in 0..gx {
                    let b = [x, y, z];
                    if b[axis] == l && constant_slot[brick_index(b)] < 0 {
                        out.push(b);
                    }
                }
            }
        }
        out
    };
    let mut free: Vec<u32> = (layout.constant_slots..layout.slots - reserved).rev().collect();
    let mut resident: BTreeMap<u32, Vec<([u32; 3], u32)>> = BTreeMap::new();
    let mut slot_of: Vec<i32> = constant_slot.to_vec();
    let mut versions: Vec<Vec<i32>> = Vec::new();
    let mut dispatches = Vec::new();
    let total = slabs.slices;
    let count = if slabs.dispatches == 0 { 0 } else { total.div_ceil(k) };
    for d in 0..count {
        let s0 = d * k;
        let s1 = ((d + 1) * k).min(total);
        let mut needed = std::collections::BTreeSet::new();
        for (j0, j1) in slab_ranges(s0, s1, total, back_to_front, directions) {
            let (l0, l1) = layers_of(j0, j1);
            needed.extend(l0..=l1);
        }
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
        for &l in &needed {
            if resident.contains_key(&l) {
                continue;
            }
            let mut here = Vec::new();
            for b in layer_bricks(l) {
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
    Ok(Simulated { k, dispatches, versions })
}

/// Copies the texels of every upload and writes the page-table versions. `void` (a slot and a
/// brick of the values it holds) is filled before the first dispatch with that brick's first
/// value.
fn fill(
    plan: Simulated,
    void: Option<(u32, [u32; 3])>,
    layout: &BrickLayout,
    source: &dyn TexelSource,
) -> Result<StreamFrame> {
    let side = layout.slot_side() as usize;
    let texel_bytes = layout.texel_bytes as usize;
    let slot_bytes = (side * side * side * texel_bytes) as u64;
    let uploads: usize = plan.dispatches.iter().map(|(_, u)| u.len()).sum::<usize>() + void.is_some() as usize;
    let mut staging = vec![0u8; uploads * slot_bytes as usize];
    // The void slot first: every texel the first voxel of an empty brick.
    let mut void_upload = None;
    if let Some((slot, brick)) = void {
        let value = source.texel_box(brick.map(|c| c * layout.brick_size), [1; 3])?;
        for t in staging[..slot_bytes as usize].chunks_exact_mut(texel_bytes) {
            t.copy_from_slice(&value);
        }
        let [sx, sy, _] = layout.atlas_slots;
        let cell = [slot % sx, (slot / sx) % sy, slot / (sx * sy)];
        void_upload = Some(SlotUpload { staging_offset: 0, atlas_texel: cell.map(|c| c * side as u32) });
    }
    let [sx, sy, _] = layout.atlas_slots;
    let mut offset = if void.is_some() { slot_bytes } else { 0 };
    let mut dispatches = Vec::with_capacity(plan.dispatches.len());
    for (version, list) in &plan.dispatches {
        let mut copies: Vec<SlotUpload> = void_upload.take().into_iter().collect();
        for &(brick, slot) in list {
            let dst = &mut staging[offset as usize..(offset + slot_bytes) as usize];
            let texels = TexelBox::read(source, brick.map(|c| c * layout.brick_size), [side as u32; 3])?;
            write_slot(&texels, layout.brick_size, brick, dst, 0, (side, side * side));
            let cell = [slot % sx, (slot / sx) % sy, slot / (sx * sy)];
            copies.push(SlotUpload { staging_offset: offset, atlas_texel: cell.map(|c| c * side as u32) });
            offset += slot_bytes;
        }
        dispatches.push((version * layout.grid[2], copies));
    }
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
    Ok(StreamFrame {
        slices_per_dispatch: plan.k,
        dispatches,
        page_versions,
        versions: plan.versions.len() as u32,
        staging,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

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
