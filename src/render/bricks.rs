//! Bricked volumes: a volume beyond one 3D image (`maxImageDimension3D`) or beyond the memory
//! budget is stored as bricks packed in one atlas image, found through a page table.
//!
//! Each brick owns `B³` voxels of the volume (the last ones along an axis fewer) and is stored
//! in a slot of `(B + 1)³` texels: its voxels plus a one-voxel apron on the high side, with the
//! volume's edge repeated beyond it (the sampler's CLAMP_TO_EDGE). A sample's trilinear
//! neighbourhood starts at its clamped base voxel `i0` and reaches at most `i0 + 1`, so the brick
//! that owns `i0` holds all eight voxels: the field is continuous across bricks, and the shader
//! (common.glsl `sample_volume`) computes the weights in the volume's coordinates exactly as
//! unbricked, reading the same texel values from another place. Images are therefore bit-identical
//! to the single-image render with f32-weighted filtering (manual or packed), in both paths and
//! every mode: gradients and the isosurface refinement sample through the same function.
//!
//! Bricks whose slot would hold one value everywhere (background air, zero padding) share one
//! slot per value, so they cost no memory beyond it.
//!
//! One atlas and one page-table fetch per sample, in one pass, with no visibility sort: rays and
//! slabs keep their order. An atlas beyond the budget gets as many slots as the budget holds and
//! is streamed ([`crate::render::stream`]). The volume is read through a [`TexelSource`], one row
//! of bricks at a time, so a volume read from its file (out of core) is never whole in memory.

use std::collections::HashMap;

use crate::error::{Error, Result};

/// Brick sizes [`default_brick_size`] chooses from, preferred in this order on ties.
pub const BRICK_SIZE_CANDIDATES: [u32; 3] = [64, 32, 16];

/// Voxels per brick side when bricking is needed and the settings do not choose: of
/// [`BRICK_SIZE_CANDIDATES`], the one whose atlas takes the fewest bytes for `dims` (every brick
/// resident). Measured on lavapipe (docs/performance.md, "Bricked volumes"), the time per frame
/// does not depend on the size within the noise, so memory decides: the apron costs
/// (1 + 1/B)³ − 1 (4.7 % at 64, 20 % at 16), but a large brick wastes most of its slot where a
/// side is short (lung1_ct's 48 slices in 65-texel slots).
pub fn default_brick_size(dims: [u32; 3], max_dimension: u32) -> u32 {
    let atlas_texels = |b: u32| {
        let slots: u64 = dims.iter().map(|&d| d.div_ceil(b) as u64).product();
        let side = b + 1;
        let arrangement = u32::try_from(slots).ok().and_then(|n| atlas_arrangement(n, max_dimension / side))?;
        Some(arrangement.iter().map(|&s| (s * side) as u64).product::<u64>())
    };
    BRICK_SIZE_CANDIDATES
        .into_iter()
        .filter_map(|b| atlas_texels(b).map(|t| (t, b)))
        .min_by_key(|&(t, b)| (t, std::cmp::Reverse(b)))
        .map_or(BRICK_SIZE_CANDIDATES[0], |(_, b)| b)
}

/// The default memory budget for a volume's resident images: this fraction (numerator,
/// denominator) of the largest device-local heap, leaving the rest for render targets, tables
/// and the rest of the application.
pub const DEFAULT_BUDGET_FRACTION: (u64, u64) = (3, 4);

/// Smallest brick side accepted: a brick of 1 voxel would need a slot of 8 texels per voxel.
pub const MIN_BRICK_SIZE: u32 = 2;

/// How a volume is kept on the device: the budget it must fit and whether it is bricked.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub struct VolumeStorage {
    /// Bytes the volume's resident images may take; `None`: [`DEFAULT_BUDGET_FRACTION`] of the
    /// largest device-local heap.
    pub memory_budget: Option<u64>,
    /// Bricks of this many voxels per side, always; `None`: one image where it fits the device
    /// and the budget, else bricks of [`default_brick_size`].
    pub brick_size: Option<u32>,
}

/// Why a volume was bricked.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum BrickReason {
    /// The settings ask for bricks.
    Requested,
    /// A side exceeds `maxImageDimension3D`.
    ImageLimit {
        /// The device's limit.
        max_dimension: u32,
    },
    /// One image exceeds the memory budget.
    Budget {
        /// The budget in bytes.
        budget: u64,
    },
    /// The volume is read from its file as needed (out of core): bricks are what the host
    /// reads and holds at a time.
    OutOfCore,
}

impl std::fmt::Display for BrickReason {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            BrickReason::Requested => write!(f, "brick size set"),
            BrickReason::ImageLimit { max_dimension } => {
                write!(f, "a side exceeds maxImageDimension3D = {max_dimension}")
            }
            BrickReason::Budget { budget } => write!(f, "one image exceeds the memory budget of {budget} bytes"),
            BrickReason::OutOfCore => write!(f, "the volume is read from its file out of core"),
        }
    }
}

/// The bricks of a volume and where they live.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct BrickLayout {
    /// Voxels each brick owns per side.
    pub brick_size: u32,
    /// Bricks per axis: `ceil(dims / brick_size)`.
    pub grid: [u32; 3],
    /// Slots per axis of the atlas.
    pub atlas_slots: [u32; 3],
    /// Slots in use: one per brick with varying values, one per distinct constant value (when
    /// streamed: the slots the atlas has).
    pub slots: u32,
    /// Bricks holding one value, sharing a slot per value.
    pub constant_bricks: u64,
    /// Bytes per texel.
    pub texel_bytes: u64,
    /// Why the volume is bricked.
    pub reason: BrickReason,
    /// Slots holding the constant bricks' values (the first ones of the atlas).
    pub constant_slots: u32,
    /// True when not every brick fits the budget: `slots` is then the atlas's capacity, the
    /// constant slots stay and the others are streamed in each frame (render/stream.rs).
    pub streamed: bool,
}

impl BrickLayout {
    /// Texels per side of a slot: the brick and its one-voxel apron.
    pub fn slot_side(&self) -> u32 {
        self.brick_size + 1
    }

    /// Bricks in the grid.
    pub fn bricks(&self) -> u64 {
        self.grid.iter().map(|&g| g as u64).product()
    }

    /// Texels per axis of the atlas image.
    pub fn atlas_dims(&self) -> [u32; 3] {
        self.atlas_slots.map(|s| s * self.slot_side())
    }

    /// Bytes of the atlas image.
    pub fn atlas_bytes(&self) -> u64 {
        self.atlas_dims().iter().map(|&d| d as u64).product::<u64>() * self.texel_bytes
    }

    /// Bytes of the page table (RGBA32I per brick).
    pub fn page_table_bytes(&self) -> u64 {
        self.bricks() * 16
    }

    /// One line for `--explain` and logs.
    pub fn describe(&self) -> String {
        let [gx, gy, gz] = self.grid;
        let [ax, ay, az] = self.atlas_dims();
        let residency = if self.streamed {
            format!("{} slots, streamed each frame", self.slots)
        } else {
            format!("{} slots used", self.slots)
        };
        format!(
            "{} bricks ({gx}x{gy}x{gz}) of {b}^3 voxels in {s}^3-texel slots, {} constant in {} shared slot(s); \
             atlas {ax}x{ay}x{az} ({residency}); atlas and page table {} bytes; bricked because {}",
            self.bricks(),
            self.constant_bricks,
            self.constant_slots,
            self.atlas_bytes() + self.page_table_bytes(),
            self.reason,
            b = self.brick_size,
            s = self.slot_side(),
        )
    }
}

/// A bricked volume ready for upload: the layout, the atlas texels and the page table.
#[derive(Debug, Clone)]
pub struct BrickedTexels {
    /// Where everything is.
    pub layout: BrickLayout,
    /// The atlas texels, x fastest, in the volume's texel encoding.
    pub atlas: Vec<u8>,
    /// Per brick (x fastest), RGBA32I: xyz = the atlas texel of the brick's voxel 0 minus the
    /// brick's first voxel (so atlas texel = volume voxel + offset), w = the slot (−1: a
    /// streamed brick, not resident).
    pub page_table: Vec<u8>,
    /// Per brick, the slot of its constant value; −1 for bricks with varying values.
    pub constant_slot: Vec<i32>,
}

/// The page-table entry (RGBA32I bytes) of brick `brick` (grid coordinates) in slot `slot` of
/// an atlas of `atlas_slots` slots per axis.
pub fn page_entry(brick: [u32; 3], slot: u32, layout: &BrickLayout) -> [u8; 16] {
    let [sx, sy, _] = layout.atlas_slots;
    let side = layout.slot_side() as i64;
    let cell = [slot % sx, (slot / sx) % sy, slot / (sx * sy)];
    let mut entry = [0u8; 16];
    for i in 0..3 {
        let offset = cell[i] as i64 * side - brick[i] as i64 * layout.brick_size as i64;
        entry[4 * i..4 * i + 4].copy_from_slice(&(offset as i32).to_ne_bytes());
    }
    entry[12..].copy_from_slice(&(slot as i32).to_ne_bytes());
    entry
}

/// Where bricking reads the volume from: boxes of its texels in upload encoding, from memory or
/// from the volume's file.
pub trait TexelSource {
    /// Voxels along x, y, z.
    fn dims(&self) -> [u32; 3];
    /// Bytes per texel.
    fn texel_bytes(&self) -> usize;
    /// The texels of the box of `size` from `origin` (inside the grid), x fastest.
    fn texel_box(&self, origin: [u32; 3], size: [u32; 3]) -> Result<Vec<u8>>;
}

/// Texels in memory: all of a volume's, x fastest.
pub struct SliceTexels<'a> {
    /// The texels.
    pub texels: &'a [u8],
    /// Voxels along x, y, z.
    pub dims: [u32; 3],
    /// Bytes per texel.
    pub texel_bytes: usize,
}

impl TexelSource for SliceTexels<'_> {
    fn dims(&self) -> [u32; 3] {
        self.dims
    }
    fn texel_bytes(&self) -> usize {
        self.texel_bytes
    }
    fn texel_box(&self, origin: [u32; 3], size: [u32; 3]) -> Result<Vec<u8>> {
        let [nx, ny, _] = self.dims.map(|d| d as usize);
        let [x0, y0, z0] = origin.map(|c| c as usize);
        let [sx, sy, sz] = size.map(|c| c as usize);
        let t = self.texel_bytes;
        let mut out = Vec::with_capacity(sx * sy * sz * t);
        for z in z0..z0 + sz {
            for y in y0..y0 + sy {
                let at = (x0 + nx * (y + ny * z)) * t;
                out.extend_from_slice(&self.texels[at..at + sx * t]);
            }
        }
        Ok(out)
    }
}

/// A box of a volume's texels in memory, read so that every voxel a slot needs (clamped to
/// the volume) lies in it.
pub struct TexelBox {
    texels: Vec<u8>,
    origin: [usize; 3],
    size: [usize; 3],
    dims: [usize; 3],
    texel_bytes: usize,
}

impl TexelBox {
    /// The box from `origin` reaching `extent` voxels along each axis, cut at the volume's end.
    pub fn read(source: &dyn TexelSource, origin: [u32; 3], extent: [u32; 3]) -> Result<Self> {
        let dims = source.dims();
        let size: [u32; 3] = std::array::from_fn(|a| extent[a].min(dims[a] - origin[a]));
        let texels = source.texel_box(origin, size)?;
        Ok(Self {
            texels,
            origin: origin.map(|c| c as usize),
            size: size.map(|c| c as usize),
            dims: dims.map(|d| d as usize),
            texel_bytes: source.texel_bytes(),
        })
    }

    /// The byte offset of voxel (x, y, z), clamped to the volume (CLAMP_TO_EDGE), which must
    /// then lie in the box.
    fn offset(&self, x: usize, y: usize, z: usize) -> usize {
        let c = [x, y, z];
        let [lx, ly, lz]: [usize; 3] = std::array::from_fn(|a| c[a].min(self.dims[a] - 1) - self.origin[a]);
        (lx + self.size[0] * (ly + self.size[1] * lz)) * self.texel_bytes
    }

    /// The texel of voxel (x, y, z), clamped as [`TexelBox::offset`] says.
    fn texel(&self, x: usize, y: usize, z: usize) -> &[u8] {
        let at = self.offset(x, y, z);
        &self.texels[at..at + self.texel_bytes]
    }

    /// The texels of voxels x0..x1 of row (y, z) (x1 within the volume; y, z clamped).
    fn row(&self, x0: usize, x1: usize, y: usize, z: usize) -> &[u8] {
        let start = self.offset(x0, y, z);
        &self.texels[start..start + (x1 - x0) * self.texel_bytes]
    }
}

/// Writes the slot texels of brick `brick` (its voxels and the apron, the volume's edge repeated
/// past its end) from `source`, which holds them, into `dst`, whose texel (x, y, z) of the slot
/// is at `origin + x + row * y + slice * z` texels.
pub fn write_slot(
    source: &TexelBox,
    brick_size: u32,
    brick: [u32; 3],
    dst: &mut [u8],
    origin: usize,
    (row, slice): (usize, usize),
) {
    let [nx, _, _] = source.dims;
    let texel_bytes = source.texel_bytes;
    let b = brick_size as usize;
    let side = b + 1;
    let [x0, y0, z0] = brick.map(|c| c as usize * b);
    let inside = (nx - x0.min(nx)).min(side);
    for z in 0..side {
        for y in 0..side {
            let at = (origin + row * y + slice * z) * texel_bytes;
            dst[at..at + inside * texel_bytes].copy_from_slice(source.row(x0, x0 + inside, y0 + y, z0 + z));
            if inside == side {
                continue;
            }
            // Beyond the volume's last column the edge repeats.
            let edge = source.texel(nx - 1, y0 + y, z0 + z);
            for x in inside..side {
                let t = at + x * texel_bytes;
                dst[t..t + texel_bytes].copy_from_slice(edge);
            }
        }
    }
}

/// Fills the slot at texel `origin` of an atlas (rows of `row`, planes of `slice` texels) with
/// one texel value.
fn fill_slot(dst: &mut [u8], origin: usize, (row, slice): (usize, usize), side: usize, value: &[u8]) {
    let t = value.len();
    for z in 0..side {
        for y in 0..side {
            let at = (origin + row * y + slice * z) * t;
            for texel in dst[at..at + side * t].chunks_exact_mut(t) {
                texel.copy_from_slice(value);
            }
        }
    }
}

/// Slots per axis for `slots` slots when at most `per_axis` fit along each: the fewest slots in
/// all (so the atlas wastes few texels), then the most even sides. `None` when they do not fit.
fn atlas_arrangement(slots: u32, per_axis: u32) -> Option<[u32; 3]> {
    let n = slots.max(1) as u64;
    let p = per_axis as u64;
    if p == 0 || p * p * p < n {
        return None;
    }
    let mut best: Option<(u64, u64, [u64; 3])> = None;
    for ax in 1..=p.min(n) {
        let rest = n.div_ceil(ax);
        // ay from the smallest that leaves az within the limit.
        for ay in rest.div_ceil(p).max(1)..=p.min(rest) {
            let az = rest.div_ceil(ay).max(n.div_ceil(ax * ay));
            if az > p {
                continue;
            }
            let key = (ax * ay * az, ax.max(ay).max(az));
            if best.is_none_or(|(total, side, _)| key < (total, side)) {
                best = Some((key.0, key.1, [ax, ay, az]));
            }
        }
    }
    best.map(|(_, _, a)| a.map(|s| s as u32))
}

/// Splits a volume's texels (`dims`, `texel_bytes` each, x fastest) into bricks of `brick_size`
/// voxels (see [`brick_source`]).
pub fn brick_texels(
    texels: &[u8],
    dims: [u32; 3],
    texel_bytes: usize,
    brick_size: u32,
    max_dimension: u32,
    budget: u64,
    reason: BrickReason,
) -> Result<BrickedTexels> {
    let expected = dims.iter().map(|&d| d as usize).product::<usize>() * texel_bytes;
    if texels.len() != expected || dims.contains(&0) || texel_bytes == 0 {
        return Err(Error::InvalidSettings(format!(
            "bricking: {} texel bytes for {}x{}x{} voxels of {texel_bytes} bytes",
            texels.len(),
            dims[0],
            dims[1],
            dims[2]
        )));
    }
    brick_source(&SliceTexels { texels, dims, texel_bytes }, brick_size, max_dimension, budget, reason)
}

/// [`brick_plan`], then the atlas in memory ([`write_atlas`]).
pub fn brick_source(
    source: &dyn TexelSource,
    brick_size: u32,
    max_dimension: u32,
    budget: u64,
    reason: BrickReason,
) -> Result<BrickedTexels> {
    let plan = brick_plan(source, brick_size, max_dimension, budget, reason)?;
    let [ax, ay, _] = plan.layout.atlas_dims().map(|d| d as usize);
    let texel_bytes = plan.layout.texel_bytes as usize;
    let mut atlas = vec![0u8; plan.layout.atlas_bytes() as usize];
    write_atlas(source, &plan, &mut |origin, size, texels| {
        copy_rows_into(&mut atlas, (ax, ay, texel_bytes), origin, size, texels);
        Ok(())
    })?;
    Ok(BrickedTexels { layout: plan.layout, atlas, page_table: plan.page_table, constant_slot: plan.constant_slot })
}

/// Copies a region of whole atlas rows (first texel `origin`, extent `size`, x spanning the
/// atlas's `ax` texels) into the atlas bytes of `ax` x `ay` texels of `texel_bytes`: each plane
/// of the region is one contiguous run.
pub fn copy_rows_into(
    atlas: &mut [u8],
    (ax, ay, texel_bytes): (usize, usize, usize),
    origin: [u32; 3],
    size: [u32; 3],
    texels: &[u8],
) {
    let [_, y0, z0] = origin.map(|c| c as usize);
    let [_, sy, sz] = size.map(|c| c as usize);
    let run = ax * sy * texel_bytes;
    for z in 0..sz {
        let at = (ax * (y0 + ay * (z0 + z))) * texel_bytes;
        atlas[at..at + run].copy_from_slice(&texels[z * run..(z + 1) * run]);
    }
}

/// A bricked volume before its atlas is written: the layout, the page table, each brick's slot
/// and each constant slot's value.
#[derive(Debug, Clone)]
pub struct BrickPlan {
    /// Where everything is.
    pub layout: BrickLayout,
    /// Per brick (x fastest), RGBA32I (see [`BrickedTexels::page_table`]).
    pub page_table: Vec<u8>,
    /// Per brick, the slot of its constant value; −1 for bricks with varying values.
    pub constant_slot: Vec<i32>,
    /// Per brick, its slot in the atlas; −1 where it is streamed in.
    slot_of: Vec<i32>,
    /// Per constant slot, its texel value.
    constant_values: Vec<Vec<u8>>,
}

/// Splits the volume `source` reads into bricks of `brick_size` voxels: classifies each brick
/// (reading the source one row of bricks at a time), arranges the atlas within `max_dimension`
/// texels per side, checks it against `budget` bytes (the page table included) and assigns
/// the slots; [`write_atlas`] then writes the texels.
pub fn brick_plan(
    source: &dyn TexelSource,
    brick_size: u32,
    max_dimension: u32,
    budget: u64,
    reason: BrickReason,
) -> Result<BrickPlan> {
    let dims = source.dims();
    let texel_bytes = source.texel_bytes();
    if brick_size < MIN_BRICK_SIZE {
        return Err(Error::InvalidSettings(format!(
            "brick size {brick_size}: at least {MIN_BRICK_SIZE} voxels per side"
        )));
    }
    // In u64: u32::MAX voxels and the apron wrap to 0 in u32, and the check would pass.
    let side = brick_size as u64 + 1;
    if side > max_dimension as u64 {
        return Err(Error::TooLarge {
            what: "volume brick".into(),
            asked: format!("{side}^3 texels ({brick_size}^3 voxels and the apron)"),
            limit: format!("maxImageDimension3D = {max_dimension}"),
        });
    }
    let side = side as usize;
    let grid = dims.map(|d| d.div_ceil(brick_size));
    let [nx, _, _] = dims.map(|d| d as usize);
    let [gx, gy, gz] = grid.map(|g| g as usize);
    let b = brick_size as usize;
    // The box of brick row (by, bz): every column, and the rows and planes its slots reach.
    let row_box = |by: usize, bz: usize| {
        TexelBox::read(source, [0, (by * b) as u32, (bz * b) as u32], [dims[0], side as u32, side as u32])
    };

    // Pass 1: which bricks hold one value everywhere in their slot.
    let mut constant_value: Vec<Option<Vec<u8>>> = Vec::with_capacity(gx * gy * gz);
    for bz in 0..gz {
        for by in 0..gy {
            let texels = row_box(by, bz)?;
            let [_, sy, sz] = texels.size;
            for bx in 0..gx {
                let (x0, y0, z0) = (bx * b, by * b, bz * b);
                let first = texels.texel(x0, y0, z0);
                let x1 = (x0 + side).min(nx);
                // A row is constant when it starts with `first` and equals itself shifted by
                // one texel: two comparisons of whole slices.
                let constant = (z0..z0 + sz).all(|z| {
                    (y0..y0 + sy).all(|y| {
                        let row = texels.row(x0, x1, y, z);
                        row[..texel_bytes] == *first && row[texel_bytes..] == row[..row.len() - texel_bytes]
                    })
                });
                constant_value.push(constant.then(|| first.to_vec()));
            }
        }
    }
    // The constant slots first, one per value; then one per varying brick.
    let mut constant_slots: HashMap<&[u8], u32> = HashMap::new();
    let mut constant_slot = vec![-1i32; constant_value.len()];
    for (brick, value) in constant_value.iter().enumerate() {
        if let Some(v) = value {
            let next = constant_slots.len() as u32;
            constant_slot[brick] = *constant_slots.entry(v.as_slice()).or_insert(next) as i32;
        }
    }
    let n_constant = constant_slots.len() as u32;
    let constant_bricks = constant_value.iter().filter(|v| v.is_some()).count() as u64;
    let varying = (constant_value.len() as u64 - constant_bricks) as u32;
    let slots = n_constant + varying;

    let per_axis = max_dimension / side as u32;
    let slot_bytes = (side * side * side * texel_bytes) as u64;
    let page_table_bytes = constant_value.len() as u64 * 16;
    let layout_for = |slots: u32, atlas_slots: [u32; 3], streamed: bool| BrickLayout {
        brick_size,
        grid,
        atlas_slots,
        slots,
        constant_bricks,
        texel_bytes: texel_bytes as u64,
        reason: reason.clone(),
        constant_slots: n_constant,
        streamed,
    };
    let refuse = |what: String| Error::TooLarge {
        what: "bricked volume".into(),
        asked: what,
        limit: format!("the memory budget of {budget} bytes (--memory-budget, [render] memory_budget)"),
    };
    let whole = atlas_arrangement(slots, per_axis).map(|a| layout_for(slots, a, false));
    let layout = match whole {
        Some(l) if l.atlas_bytes() + l.page_table_bytes() <= budget => l,
        _ => {
            // Not every brick fits: an atlas of as many slots as the budget holds, streamed.
            let room = budget.saturating_sub(page_table_bytes) / slot_bytes;
            let mut capacity = room.min(slots as u64).min((per_axis as u64).pow(3)) as u32;
            let streamed = loop {
                if capacity <= n_constant {
                    let needed = whole.as_ref().map_or(0, |l| l.atlas_bytes() + l.page_table_bytes());
                    return Err(refuse(format!(
                        "{} bricks of {brick_size}^3 ({needed} bytes all resident; streamed, at least the {n_constant} \
                         constant slot(s) and one more of {slot_bytes} bytes, with the page table's {page_table_bytes})",
                        constant_value.len()
                    )));
                }
                if let Some(a) = atlas_arrangement(capacity, per_axis) {
                    let l = layout_for(capacity, a, true);
                    if l.atlas_bytes() + l.page_table_bytes() <= budget {
                        break l;
                    }
                }
                capacity -= 1;
            };
            streamed
        }
    };

    // The slots: the constant ones first, one per value; then one per varying brick, in brick
    // order (none when streamed: frames upload those).
    let mut constant_values = vec![Vec::new(); n_constant as usize];
    for (value, &slot) in &constant_slots {
        constant_values[slot as usize] = value.to_vec();
    }
    let mut slot_of = Vec::with_capacity(constant_slot.len());
    let mut page_table = Vec::with_capacity(layout.page_table_bytes() as usize);
    let mut next_varying = n_constant;
    let mut brick = 0usize;
    for bz in 0..grid[2] {
        for by in 0..grid[1] {
            for bx in 0..grid[0] {
                let slot = match constant_slot[brick] {
                    -1 if layout.streamed => None,
                    -1 => {
                        next_varying += 1;
                        Some(next_varying - 1)
                    }
                    c => Some(c as u32),
                };
                brick += 1;
                slot_of.push(slot.map_or(-1, |s| s as i32));
                let mut entry = page_entry([bx, by, bz], slot.unwrap_or(0), &layout);
                if slot.is_none() {
                    entry[12..].copy_from_slice(&(-1i32).to_ne_bytes());
                }
                page_table.extend_from_slice(&entry);
            }
        }
    }
    Ok(BrickPlan { layout, page_table, constant_slot, slot_of, constant_values })
}

/// The sink [`write_atlas`] writes to: a box of the atlas (first texel, extent) and its texels,
/// x fastest.
pub type AtlasSink<'a> = dyn FnMut([u32; 3], [u32; 3], &[u8]) -> Result<()> + 'a;

/// Writes the resident slots of `plan` one row of slots at a time (the whole atlas width, one
/// slot high and deep), reading `source` one row of bricks at a time: the host holds one row of
/// each, never the atlas or the volume. Rows without a resident slot are not written (a streamed
/// atlas's texels there are written by the frames before they are sampled).
pub fn write_atlas(source: &dyn TexelSource, plan: &BrickPlan, sink: &mut AtlasSink<'_>) -> Result<()> {
    let layout = &plan.layout;
    let side = layout.slot_side() as usize;
    let b = layout.brick_size as usize;
    let texel_bytes = layout.texel_bytes as usize;
    let [sx, sy, sz] = layout.atlas_slots.map(|s| s as usize);
    let [ax, _, _] = layout.atlas_dims().map(|d| d as usize);
    let [gx, gy, _] = layout.grid.map(|g| g as usize);
    let n_constant = layout.constant_slots as usize;
    // The brick in each varying slot.
    let mut brick_in = vec![usize::MAX; layout.slots as usize];
    for (brick, &slot) in plan.slot_of.iter().enumerate() {
        if slot >= n_constant as i32 {
            brick_in[slot as usize] = brick;
        }
    }
    let mut row_of_bricks: Option<((usize, usize), TexelBox)> = None;
    let mut texels = vec![0u8; ax * side * side * texel_bytes];
    for kz in 0..sz {
        for ky in 0..sy {
            let first = (ky + sy * kz) * sx;
            let slots = first..(first + sx).min(layout.slots as usize);
            if slots.clone().all(|s| s >= n_constant && brick_in[s] == usize::MAX) {
                continue;
            }
            texels.fill(0);
            for s in slots {
                let origin = (s - first) * side;
                if s < n_constant {
                    fill_slot(&mut texels, origin, (ax, ax * side), side, &plan.constant_values[s]);
                    continue;
                }
                let brick = brick_in[s];
                if brick == usize::MAX {
                    continue;
                }
                let at = [brick % gx, (brick / gx) % gy, brick / (gx * gy)];
                let key = (at[1], at[2]);
                if row_of_bricks.as_ref().is_none_or(|(k, _)| *k != key) {
                    let origin = [0, (at[1] * b) as u32, (at[2] * b) as u32];
                    let extent = [source.dims()[0], side as u32, side as u32];
                    row_of_bricks = Some((key, TexelBox::read(source, origin, extent)?));
                }
                if let Some((_, row)) = &row_of_bricks {
                    write_slot(row, layout.brick_size, at.map(|c| c as u32), &mut texels, origin, (ax, ax * side));
                }
            }
            let (y, z) = ((ky * side) as u32, (kz * side) as u32);
            sink([0, y, z], [ax as u32, side as u32, side as u32], &texels)?;
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Voxel `voxel` read back through the page table as the shader does: atlas texel = volume
    /// voxel + the offset of the brick that owns it.
    fn through_page_table(t: &BrickedTexels, voxel: [usize; 3]) -> u8 {
        let l = &t.layout;
        let b = l.brick_size as usize;
        let brick = voxel.map(|v| v / b);
        let g = l.grid.map(|g| g as usize);
        let entry = &t.page_table[16 * (brick[0] + g[0] * (brick[1] + g[1] * brick[2]))..][..16];
        let offset: Vec<i32> = entry.chunks(4).map(|c| i32::from_ne_bytes([c[0], c[1], c[2], c[3]])).collect();
        let [ax, ay, _] = l.atlas_dims().map(|d| d as usize);
        let at = |i: usize| (voxel[i] as i32 + offset[i]) as usize;
        t.atlas[at(0) + ax * (at(1) + ay * at(2))]
    }

    #[test]
    fn every_voxel_and_its_high_neighbours_are_in_the_brick_that_owns_it() {
        // 7 x 5 x 6 voxels (bricks of 3 do not divide 7 or 5), value = a hash of the position.
        let dims = [7usize, 5, 6];
        let value = |x: usize, y: usize, z: usize| ((x * 31 + y * 17 + z * 7) % 251) as u8;
        let texels: Vec<u8> = (0..dims[2])
            .flat_map(|z| (0..dims[1]).flat_map(move |y| (0..dims[0]).map(move |x| value(x, y, z))))
            .collect();
        let t = brick_texels(&texels, [7, 5, 6], 1, 3, 4096, u64::MAX, BrickReason::Requested).unwrap();
        assert_eq!(t.layout.grid, [3, 2, 2]);
        for z in 0..dims[2] {
            for y in 0..dims[1] {
                for x in 0..dims[0] {
                    let b = [x / 3, y / 3, z / 3];
                    // i0 and its clamped neighbour i0 + 1, read through i0's brick.
                    for (dx, dy, dz) in [(0, 0, 0), (1, 0, 0), (0, 1, 0), (0, 0, 1), (1, 1, 1)] {
                        let n = [(x + dx).min(6), (y + dy).min(4), (z + dz).min(5)];
                        let g = [t.layout.grid[0] as usize, t.layout.grid[1] as usize];
                        let entry = &t.page_table[16 * (b[0] + g[0] * (b[1] + g[1] * b[2]))..][..16];
                        let off: Vec<i32> =
                            entry.chunks(4).map(|c| i32::from_ne_bytes([c[0], c[1], c[2], c[3]])).collect();
                        let [ax, ay, _] = t.layout.atlas_dims().map(|d| d as usize);
                        let at = |i: usize| (n[i] as i32 + off[i]) as usize;
                        // Within the owning brick's slot.
                        for i in 0..3 {
                            let local = n[i] - b[i] * 3;
                            assert!(local <= 3, "voxel {n:?} is outside brick {b:?}'s slot");
                        }
                        assert_eq!(t.atlas[at(0) + ax * (at(1) + ay * at(2))], value(n[0], n[1], n[2]));
                    }
                    assert_eq!(through_page_table(&t, [x, y, z]), value(x, y, z));
                }
            }
        }
    }

    #[test]
    fn constant_bricks_share_one_slot_per_value_and_the_budget_is_enforced() {
        // 8 x 4 x 4 of zeros with one bright voxel in the last brick: bricks of 2.
        let mut texels = vec![0u8; 8 * 4 * 4];
        texels[7 + 8 * (3 + 4 * 3)] = 200;
        let t = brick_texels(&texels, [8, 4, 4], 1, 2, 4096, u64::MAX, BrickReason::Requested).unwrap();
        assert_eq!(t.layout.bricks(), 4 * 2 * 2);
        // The bright voxel (7, 3, 3) is only in the slot of brick (3, 1, 1), which owns it: the
        // apron of brick (2, 1, 1) ends at x = 6.
        assert_eq!(t.layout.constant_bricks, 15);
        assert_eq!(t.layout.slots, 2);
        let resident = t.layout.atlas_bytes() + t.layout.page_table_bytes();
        let err = brick_texels(&texels, [8, 4, 4], 1, 2, 4096, resident - 1, BrickReason::Requested).unwrap_err();
        let text = err.to_string();
        assert!(text.contains("memory budget") && text.contains(&resident.to_string()), "{text}");
        // A slot larger than the device's images.
        let err = brick_texels(&texels, [8, 4, 4], 1, 4, 4, u64::MAX, BrickReason::Requested).unwrap_err();
        assert!(err.to_string().contains("maxImageDimension3D"), "{err}");
        // The largest brick size, whose apron overflows a u32 side (u32::MAX - 1 does not wrap:
        // the check refused it before as well): too large, not a grid error.
        for b in [u32::MAX, u32::MAX - 1] {
            let err = brick_texels(&texels, [8, 4, 4], 1, b, 4096, u64::MAX, BrickReason::Requested).unwrap_err();
            let text = err.to_string();
            assert!(text.contains("volume brick") && text.contains("maxImageDimension3D = 4096"), "{b}: {text}");
        }
    }

    #[test]
    fn the_shaders_f32_brick_division_is_exact() {
        // common.glsl brick_of: (v + 0.5) * (1 / B) in f32, where GLSL lets the reciprocal be
        // off by 2.5 ulp; try it 3 ulp off both ways, every voxel index a device allows.
        for b in (MIN_BRICK_SIZE..=130).chain([255, 256, 1000, 4095]) {
            let inv = 1.0f32 / b as f32;
            for inv in [f32::from_bits(inv.to_bits() - 3), inv, f32::from_bits(inv.to_bits() + 3)] {
                for v in (0..20_000u32).chain((1 << 16) - 300..(1 << 16) + 300) {
                    assert_eq!(((v as f32 + 0.5) * inv) as u32, v / b, "voxel {v}, bricks of {b}");
                }
            }
        }
    }

    #[test]
    fn the_default_brick_size_takes_the_least_atlas_memory() {
        // Sides that 64 divides: the thinnest apron wins.
        assert_eq!(default_brick_size([512, 512, 2048], 4096), 64);
        // 48 slices: 16-voxel bricks fill 3 x 17 texels, 64-voxel ones waste 17 of 65.
        assert_eq!(default_brick_size([512, 512, 48], 4096), 16);
        // Slots of 65 or 33 texels do not fit a device limit of 64 texels in the numbers needed.
        assert_eq!(default_brick_size([40, 40, 40], 64), 16);
    }

    #[test]
    fn atlases_are_close_to_cubes_and_refused_when_the_device_cannot_hold_them() {
        assert_eq!(atlas_arrangement(1, 10), Some([1, 1, 1]));
        assert_eq!(atlas_arrangement(27, 10), Some([3, 3, 3]));
        // No slot wasted where the count factors within the limit, sides as even as it allows.
        for (n, p, side) in [(28, 10, 7), (2048, 64, 16), (64, 4, 4), (30, 30, 5)] {
            let a = atlas_arrangement(n, p).unwrap();
            assert_eq!((a.iter().product::<u32>(), *a.iter().max().unwrap()), (n, side), "{n} slots: {a:?}");
        }
        // A prime count beyond the limit wastes a few.
        let a = atlas_arrangement(1009, 64).unwrap();
        assert!((1009..=1024).contains(&a.iter().product::<u32>()), "{a:?}");
        assert_eq!(atlas_arrangement(1000, 10), Some([10, 10, 10]));
        assert_eq!(atlas_arrangement(1001, 10), None);
        assert_eq!(atlas_arrangement(50, 2), None);
        assert_eq!(atlas_arrangement(5, 0), None);
        for n in 1..300 {
            let [x, y, z] = atlas_arrangement(n, 8).unwrap_or([8, 8, 8]);
            assert!(x * y * z >= n.min(512));
        }
    }
}
