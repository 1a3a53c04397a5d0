//! Empty-space skipping: a coarse grid of bricks, each marked empty when the transfer function
//! gives zero extinction for every value the trilinear field can take inside it. Rays leap
//! over empty bricks without sampling; because those samples would add exactly nothing, the
//! image is the same as without skipping (to the last bit of the colour; the Kahan state of
//! the optical depth may differ by one rounding).
//!
//! The grid the shader reads is a distance map (space leaping with proximity clouds, Cohen &
//! Sheffer 1994): each empty brick holds the Chebyshev distance d, in bricks, to the nearest
//! occupied one, so a ray at an empty brick leaps to the exit of the cube of (2d − 1)³ bricks
//! around it, all empty. raycast.comp leaps so from both ends of each ray to its first and last
//! occupied brick.

use crate::error::Result;
use crate::scene::{TransferFunction, Volume, VoxelData};

/// Per-brick value ranges and the occupancy the transfer function gives them.
#[derive(Debug, Clone)]
pub struct BrickGrid {
    /// Voxels per brick side.
    pub brick_size: u32,
    /// Bricks per axis: `ceil(dims / brick_size)`.
    pub dims: [u32; 3],
    /// 1 for bricks that may contribute, 0 for empty ones, x fastest.
    pub occupancy: Vec<u8>,
    /// What the shader reads per brick (raycast.comp `classify_bricks`): [`OCCUPIED_BIT`] for
    /// occupied bricks; for empty ones the Chebyshev distance in bricks (1..=127, capped) to the
    /// nearest occupied brick.
    pub codes: Vec<u8>,
    /// Fraction of bricks that are empty.
    pub empty_fraction: f64,
    /// The occupied bricks' bounds in bricks, `[lo, hi)` per axis (`None`: every brick empty),
    /// found once: the box is asked for every frame.
    occupied_bricks: Option<([u32; 3], [u32; 3])>,
}

/// The bounds `[lo, hi)` in bricks of the occupied bricks of a grid of `dims`; `None` when there
/// are none.
fn occupied_brick_bounds(dims: [u32; 3], occupancy: &[u8]) -> Option<([u32; 3], [u32; 3])> {
    let [gx, gy, _] = dims.map(|d| d as usize);
    let (mut lo, mut hi) = ([u32::MAX; 3], [0u32; 3]);
    for (i, _) in occupancy.iter().enumerate().filter(|(_, &o)| o == 1) {
        let b = [(i % gx) as u32, ((i / gx) % gy) as u32, (i / (gx * gy)) as u32];
        for axis in 0..3 {
            lo[axis] = lo[axis].min(b[axis]);
            hi[axis] = hi[axis].max(b[axis] + 1);
        }
    }
    (lo[0] != u32::MAX).then_some((lo, hi))
}

/// Per-brick value ranges of a volume (they do not depend on the transfer function): for brick
/// `b` of `B` voxels, voxels `b·B − 1 ..= (b + 1)·B` clamped to the volume, because a sample whose
/// unnormalized coordinate `u·dims` lies in brick `b` interpolates those (the sampler's clamp
/// included). The apron also keeps every brick boundary half a voxel from the places where a
/// sample's footprint changes (integer `u·dims − ½`): the walk's positions round differently
/// from the sample's, the sampler quantizes to 8 subtexel bits, and pre-integration reads values
/// half a step from the midpoint. A grid between voxel centres, `(B + 1)³` voxels a brick, has
/// its boundaries exactly there; tried, it changed images with skipping (docs/performance.md,
/// technique 2).
#[derive(Debug, Clone)]
pub struct BrickRanges {
    /// Voxels per brick side.
    pub brick_size: u32,
    /// Bricks per axis.
    pub grid: [u32; 3],
    /// Smallest and largest value per brick, x fastest.
    pub min: Vec<f64>,
    /// Largest value per brick.
    pub max: Vec<f64>,
}

impl BrickRanges {
    /// Reads the volume once, plane by plane (an out-of-core volume from its file: a failed
    /// read is the error).
    pub fn new(volume: &Volume, brick_size: u32) -> Result<Self> {
        let (min, max) = brick_value_ranges(volume, brick_size)?;
        Ok(Self { brick_size, grid: volume.dims().map(|n| n.div_ceil(brick_size)), min, max })
    }

    /// The ranges of bricks `factor` times larger, without reading the volume: brick `K`'s
    /// voxels `K·fB − 1 ..= (K + 1)·fB` are exactly the union of its fine bricks' ranges, since
    /// the aprons line up.
    pub fn coarsened(&self, factor: u32) -> Self {
        let f = factor.max(1) as usize;
        let [gx, gy, gz] = self.grid.map(|g| g as usize);
        let coarse = [gx, gy, gz].map(|g| g.div_ceil(f));
        let mut min = vec![f64::INFINITY; coarse.iter().product()];
        let mut max = vec![f64::NEG_INFINITY; min.len()];
        for z in 0..gz {
            for y in 0..gy {
                for x in 0..gx {
                    let fine = x + gx * (y + gy * z);
                    let c = x / f + coarse[0] * (y / f + coarse[1] * (z / f));
                    min[c] = min[c].min(self.min[fine]);
                    max[c] = max[c].max(self.max[fine]);
                }
            }
        }
        Self { brick_size: self.brick_size * factor, grid: coarse.map(|g| g as u32), min, max }
    }
}

impl BrickGrid {
    /// Builds the grid (see [`BrickRanges`]). An out-of-core volume is read from its file
    /// here, plane by plane; that read's failure is the error.
    pub fn new(volume: &Volume, tf: &TransferFunction, lut_resolution: u32, brick_size: u32) -> Result<Self> {
        Ok(Self::from_ranges(&BrickRanges::new(volume, brick_size)?, tf, lut_resolution))
    }

    /// The grid of `ranges` under `tf`.
    pub fn from_ranges(ranges: &BrickRanges, tf: &TransferFunction, lut_resolution: u32) -> Self {
        let lut = tf.lookup_table(lut_resolution).unwrap_or_default();
        let (lo, hi) = tf.domain();
        let occupancy: Vec<u8> = ranges
            .min
            .iter()
            .zip(&ranges.max)
            .map(|(&lo_v, &hi_v)| may_absorb(tf, &lut, (lo, hi), lo_v, hi_v) as u8)
            .collect();
        let empty = occupancy.iter().filter(|&&o| o == 0).count();
        let total = occupancy.len().max(1);
        let to_occupied = chebyshev_distance(ranges.grid, &occupancy, 1);
        let codes = occupancy
            .iter()
            .zip(&to_occupied)
            .map(|(&o, &distance)| if o == 1 { OCCUPIED_BIT | 1 } else { distance })
            .collect();
        Self {
            brick_size: ranges.brick_size,
            dims: ranges.grid,
            occupied_bricks: occupied_brick_bounds(ranges.grid, &occupancy),
            occupancy,
            codes,
            empty_fraction: empty as f64 / total as f64,
        }
    }
}

impl BrickGrid {
    /// Every brick occupied: nothing skipped (the image is the same, only slower).
    pub fn all_occupied(volume_dims: [u32; 3], brick_size: u32) -> Self {
        let dims = volume_dims.map(|n| n.div_ceil(brick_size));
        let n = dims.iter().map(|&d| d as usize).product();
        Self {
            brick_size,
            dims,
            occupancy: vec![1; n],
            codes: vec![OCCUPIED_BIT | 1; n],
            empty_fraction: 0.0,
            occupied_bricks: (n > 0).then_some(([0; 3], dims)),
        }
    }

    /// The world box of the occupied bricks (where a sample may absorb); an empty box
    /// (min > max) when every brick is empty.
    pub fn occupied_world_box(&self, volume: &Volume) -> (glam::DVec3, glam::DVec3) {
        let Some((lo, hi)) = self.occupied_bricks else {
            return (glam::DVec3::ONE, -glam::DVec3::ONE);
        };
        let (box_min, _) = volume.world_box();
        let dims = volume.dims();
        let spacing = glam::DVec3::from(volume.spacing());
        let voxel = |b: [u32; 3]| {
            glam::DVec3::new(
                (b[0] * self.brick_size).min(dims[0]) as f64,
                (b[1] * self.brick_size).min(dims[1]) as f64,
                (b[2] * self.brick_size).min(dims[2]) as f64,
            )
        };
        (box_min + voxel(lo) * spacing, box_min + voxel(hi) * spacing)
    }
}

/// Minimum and maximum value over each brick's voxels `b·B − 1 ..= (b + 1)·B` (clamped to the
/// volume), x fastest. Separable: each z plane is reduced along x, then y, and folded into the
/// (at most two) brick layers whose range holds it, so every voxel is read once, and only one
/// plane is in memory at a time beyond the volume's own storage.
fn brick_value_ranges(volume: &Volume, brick_size: u32) -> Result<(Vec<f64>, Vec<f64>)> {
    let [nx, ny, nz] = volume.dims().map(|n| n as usize);
    let b = brick_size as usize;
    let [gx, gy, gz] = [nx, ny, nz].map(|n| n.div_ceil(b));
    // Bricks along an axis of n voxels whose range holds voxel v.
    let bricks_holding = move |v: usize, n: usize| {
        let g = n.div_ceil(b);
        (v.saturating_sub(b) / b..=(v + 1) / b)
            .filter(move |&k| k < g && (k * b).saturating_sub(1) <= v && v <= ((k + 1) * b).min(n - 1))
    };
    let mut vmin = vec![f64::INFINITY; gx * gy * gz];
    let mut vmax = vec![f64::NEG_INFINITY; gx * gy * gz];
    let mut row_min = vec![f64::INFINITY; gx * ny];
    let mut row_max = vec![f64::NEG_INFINITY; gx * ny];
    let mut plane_min = vec![f64::INFINITY; gx * gy];
    let mut plane_max = vec![f64::NEG_INFINITY; gx * gy];
    for z in 0..nz {
        row_min.fill(f64::INFINITY);
        row_max.fill(f64::NEG_INFINITY);
        let plane = volume.read_box([0, 0, z as u32], [nx as u32, ny as u32, 1])?;
        let ranges = |row: usize, bx: usize| {
            let lo = (bx * b).saturating_sub(1);
            let hi = ((bx + 1) * b).min(nx - 1);
            (row * nx + lo, row * nx + hi + 1)
        };
        // Per row and brick column, in the voxels' own type (one conversion per brick).
        match &plane {
            VoxelData::U8(v) => fold_rows(v, ny, gx, &ranges, &mut row_min, &mut row_max),
            VoxelData::U16(v) => fold_rows(v, ny, gx, &ranges, &mut row_min, &mut row_max),
            VoxelData::I16(v) => fold_rows(v, ny, gx, &ranges, &mut row_min, &mut row_max),
            VoxelData::F32(v) => fold_rows(v, ny, gx, &ranges, &mut row_min, &mut row_max),
        }
        plane_min.fill(f64::INFINITY);
        plane_max.fill(f64::NEG_INFINITY);
        for y in 0..ny {
            for by in bricks_holding(y, ny) {
                for bx in 0..gx {
                    let (p, r) = (by * gx + bx, y * gx + bx);
                    plane_min[p] = plane_min[p].min(row_min[r]);
                    plane_max[p] = plane_max[p].max(row_max[r]);
                }
            }
        }
        for bz in bricks_holding(z, nz) {
            let layer = bz * gx * gy;
            for p in 0..gx * gy {
                vmin[layer + p] = vmin[layer + p].min(plane_min[p]);
                vmax[layer + p] = vmax[layer + p].max(plane_max[p]);
            }
        }
    }
    Ok((vmin, vmax))
}

/// Minimum and maximum of `values` over each row's brick columns (`ranges(row, bx)`: the voxel
/// index range), into `row_min`/`row_max` at `row * gx + bx`.
fn fold_rows<T: Copy + PartialOrd + Into<f64>>(
    values: &[T],
    ny: usize,
    gx: usize,
    ranges: &dyn Fn(usize, usize) -> (usize, usize),
    row_min: &mut [f64],
    row_max: &mut [f64],
) {
    for y in 0..ny {
        for bx in 0..gx {
            let (start, end) = ranges(y, bx);
            let run = &values[start..end];
            let (mut lo, mut hi) = (run[0], run[0]);
            for &v in &run[1..] {
                if v < lo {
                    lo = v;
                }
                if v > hi {
                    hi = v;
                }
            }
            row_min[y * gx + bx] = lo.into();
            row_max[y * gx + bx] = hi.into();
        }
    }
}

/// Bit 7 of a brick's code: the brick may absorb.
pub const OCCUPIED_BIT: u8 = 0x80;

/// Largest distance a code holds.
const MAX_DISTANCE: u8 = 127;

/// Chebyshev (chessboard) distance, in bricks, from every brick to the nearest brick whose
/// occupancy is `seed`, capped at [`MAX_DISTANCE`] (also where there is none). Two raster
/// passes over the 26-neighbourhood with unit weights, which is exact for this metric
/// (Rosenfeld & Pfaltz 1966).
fn chebyshev_distance(dims: [u32; 3], occupancy: &[u8], seed: u8) -> Vec<u8> {
    let [nx, ny, nz] = dims.map(|d| d as i64);
    let index = |x: i64, y: i64, z: i64| ((z * ny + y) * nx + x) as usize;
    let mut d: Vec<u8> = occupancy.iter().map(|&o| if o == seed { 0 } else { MAX_DISTANCE }).collect();
    // The 13 neighbours that come before a brick in raster order (x fastest), and their mirrors.
    let mut before = Vec::new();
    for dz in -1..=0i64 {
        for dy in -1..=1i64 {
            for dx in -1..=1i64 {
                if (dz, dy, dx) < (0, 0, 0) {
                    before.push((dx, dy, dz));
                }
            }
        }
    }
    let mut pass = |order: &mut dyn Iterator<Item = (i64, i64, i64)>, sign: i64| {
        for (x, y, z) in order {
            let here = index(x, y, z);
            let mut best = d[here];
            for &(dx, dy, dz) in &before {
                let (qx, qy, qz) = (x + sign * dx, y + sign * dy, z + sign * dz);
                if (0..nx).contains(&qx) && (0..ny).contains(&qy) && (0..nz).contains(&qz) {
                    best = best.min(d[index(qx, qy, qz)].saturating_add(1));
                }
            }
            d[here] = best.min(MAX_DISTANCE);
        }
    };
    let forward = (0..nz).flat_map(|z| (0..ny).flat_map(move |y| (0..nx).map(move |x| (x, y, z))));
    pass(&mut forward.collect::<Vec<_>>().into_iter(), 1);
    let backward = (0..nz).rev().flat_map(|z| (0..ny).rev().flat_map(move |y| (0..nx).rev().map(move |x| (x, y, z))));
    pass(&mut backward.collect::<Vec<_>>().into_iter(), -1);
    d
}

/// True when some value in `[vmin, vmax]` may get a positive extinction, from the exact
/// transfer function (its knots inside the range and the range's ends) or from the lookup
/// table the GPU filters (every entry a filtered lookup in the range can touch, with one
/// entry of margin for the filter's fixed-point weights).
fn may_absorb(tf: &TransferFunction, lut: &[[f32; 4]], (lo, hi): (f64, f64), vmin: f64, vmax: f64) -> bool {
    if tf.extinction_at(vmin) > 0.0 || tf.extinction_at(vmax) > 0.0 {
        return true;
    }
    if tf.knots().any(|k| k >= vmin && k <= vmax && tf.extinction_at(k) > 0.0) {
        return true;
    }
    // Steps: the value just left of a knot.
    if tf.points().iter().any(|p| p.value >= vmin && p.value <= vmax && p.extinction > 0.0) {
        return true;
    }
    let n = lut.len();
    if n < 2 {
        return true;
    }
    let index = |v: f64| {
        if hi > lo {
            ((v - lo) / (hi - lo)).clamp(0.0, 1.0) * (n - 1) as f64
        } else {
            0.0
        }
    };
    let first = (index(vmin).floor() as usize).saturating_sub(1);
    let last = ((index(vmax).floor() as usize) + 2).min(n - 1);
    lut[first..=last].iter().any(|e| e[3] > 0.0)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::{builtin, ControlPoint};

    #[test]
    fn empty_bricks_are_where_the_tf_gives_nothing() {
        // A ramp along x from 0 to 1 over 32 voxels; σ > 0 only above 0.75.
        let volume = builtin::linear_ramp([32, 8, 8], [1.0; 3], 0).unwrap();
        let tf = TransferFunction::from_extinction(vec![
            ControlPoint { value: 0.0, color: [1.0; 3], extinction: 0.0 },
            ControlPoint { value: 0.75, color: [1.0; 3], extinction: 0.0 },
            ControlPoint { value: 1.0, color: [1.0; 3], extinction: 5.0 },
        ])
        .unwrap();
        let grid = BrickGrid::new(&volume, &tf, 1024, 8).unwrap();
        assert_eq!(grid.dims, [4, 1, 1]);
        // Bricks 0 and 1 hold values below 0.55; brick 2 (voxels 15..=24, up to 0.77) touches
        // the ramp above 0.75 through its apron; brick 3 is occupied.
        assert_eq!(grid.occupancy, vec![0, 0, 1, 1]);
        assert_eq!(grid.empty_fraction, 0.5);
        let everywhere = TransferFunction::constant([1.0; 3], 1.0).unwrap();
        assert!(BrickGrid::new(&volume, &everywhere, 16, 8).unwrap().occupancy.iter().all(|&o| o == 1));
    }

    #[test]
    fn brick_ranges_equal_the_brute_force_ranges() {
        // Odd sizes, so the last bricks are partial; value noise, so every range differs.
        let volume = builtin::value_noise(13, 3, 5).unwrap();
        let d = volume.dims();
        for b in [1u32, 2, 3, 4, 8, 16] {
            let (vmin, vmax) = brick_value_ranges(&volume, b).unwrap();
            let g = d.map(|n| n.div_ceil(b));
            let mut k = 0;
            for bz in 0..g[2] {
                for by in 0..g[1] {
                    for bx in 0..g[0] {
                        let range = |c: u32, n: u32| (c * b).saturating_sub(1)..=((c + 1) * b).min(n - 1);
                        let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
                        for z in range(bz, d[2]) {
                            for y in range(by, d[1]) {
                                for x in range(bx, d[0]) {
                                    let v = volume.voxel(x as i64, y as i64, z as i64);
                                    lo = lo.min(v);
                                    hi = hi.max(v);
                                }
                            }
                        }
                        assert_eq!((vmin[k], vmax[k]), (lo, hi), "brick size {b}, brick {bx} {by} {bz}");
                        k += 1;
                    }
                }
            }
        }
    }

    #[test]
    fn coarsened_ranges_equal_the_ranges_of_the_larger_bricks() {
        let volume = builtin::value_noise(37, 3, 7).unwrap();
        for (b, f) in [(2u32, 2u32), (2, 8), (4, 4), (8, 2), (4, 16)] {
            let fine = BrickRanges::new(&volume, b).unwrap();
            let coarse = BrickRanges::new(&volume, b * f).unwrap();
            let derived = fine.coarsened(f);
            assert_eq!((derived.grid, derived.brick_size), (coarse.grid, coarse.brick_size), "{b} x {f}");
            assert_eq!((derived.min, derived.max), (coarse.min, coarse.max), "{b} x {f}");
        }
    }

    #[test]
    fn distances_are_chebyshev_distances_to_the_nearest_occupied_brick() {
        let dims = [7u32, 5, 6];
        let n = (dims[0] * dims[1] * dims[2]) as usize;
        // A few scattered occupied bricks.
        let mut occupancy = vec![0u8; n];
        for &i in &[3usize, 40, 111, 200] {
            occupancy[i] = 1;
        }
        let d = chebyshev_distance(dims, &occupancy, 1);
        let at = |i: usize| {
            let i = i as i64;
            let (nx, ny) = (dims[0] as i64, dims[1] as i64);
            (i % nx, (i / nx) % ny, i / (nx * ny))
        };
        for (i, &distance) in d.iter().enumerate() {
            let (x, y, z) = at(i);
            let expected = (0..n)
                .filter(|&j| occupancy[j] == 1)
                .map(|j| {
                    let (a, b, c) = at(j);
                    (x - a).abs().max((y - b).abs()).max((z - c).abs())
                })
                .min()
                .unwrap();
            assert_eq!(distance as i64, expected.min(MAX_DISTANCE as i64), "brick {x} {y} {z}");
        }
        // No occupied brick at all: the cap everywhere.
        assert!(chebyshev_distance(dims, &vec![0; n], 1).iter().all(|&v| v == MAX_DISTANCE));
    }
}
