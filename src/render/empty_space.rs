//! Empty-space skipping: a coarse grid of bricks, each marked empty when the transfer function
//! gives zero extinction for every value the trilinear field can take inside it. Rays jump
//! over empty bricks without sampling; because those samples would add exactly nothing, the
//! image is the same as without skipping (to the last bit of the colour; the Kahan state of
//! the optical depth may differ by one rounding).

use crate::scene::{TransferFunction, Volume};

/// Voxels per brick side.
pub const BRICK_SIZE: u32 = 8;

/// The plan turns skipping on only when at least this fraction of bricks is empty. Measured on
/// lavapipe (512² renders of the shared volumes, medians of 6 interleaved runs): stent, 22 %
/// empty, was 10 % slower with skipping (the per-brick bookkeeping costs more than the samples
/// it saves); lung1, 42 % empty, 31 % faster; brainsmall, 67 % empty, 51 % faster.
pub const MIN_EMPTY_FRACTION: f64 = 0.3;

/// Per-brick value ranges and the occupancy the transfer function gives them.
#[derive(Debug, Clone)]
pub struct BrickGrid {
    /// Bricks per axis: `ceil(dims / BRICK_SIZE)`.
    pub dims: [u32; 3],
    /// 1 for bricks that may contribute, 0 for empty ones, x fastest.
    pub occupancy: Vec<u8>,
    /// Fraction of bricks that are empty.
    pub empty_fraction: f64,
}

impl BrickGrid {
    /// Builds the grid. A sample whose unnormalized coordinate `u·dims` lies in brick `b`
    /// interpolates voxels `b·B − 1 ..= (b + 1)·B` (the sampler's clamp included), so each
    /// brick's range includes a one-voxel apron on both sides.
    pub fn new(volume: &Volume, tf: &TransferFunction, lut_resolution: u32) -> Self {
        let d = volume.dims();
        let g = [d[0].div_ceil(BRICK_SIZE), d[1].div_ceil(BRICK_SIZE), d[2].div_ceil(BRICK_SIZE)];
        let lut = tf.lookup_table(lut_resolution).unwrap_or_default();
        let (lo, hi) = tf.domain();
        let mut occupancy = Vec::with_capacity((g[0] * g[1] * g[2]) as usize);
        let range = |b: u32, n: u32| {
            let start = (b * BRICK_SIZE).saturating_sub(1);
            let end = ((b + 1) * BRICK_SIZE).min(n - 1);
            start..=end
        };
        let mut empty = 0usize;
        for bz in 0..g[2] {
            for by in 0..g[1] {
                for bx in 0..g[0] {
                    let (mut vmin, mut vmax) = (f64::INFINITY, f64::NEG_INFINITY);
                    for z in range(bz, d[2]) {
                        for y in range(by, d[1]) {
                            for x in range(bx, d[0]) {
                                let v = volume.voxel(x as i64, y as i64, z as i64);
                                vmin = vmin.min(v);
                                vmax = vmax.max(v);
                            }
                        }
                    }
                    let occupied = may_absorb(tf, &lut, (lo, hi), vmin, vmax);
                    empty += (!occupied) as usize;
                    occupancy.push(occupied as u8);
                }
            }
        }
        let total = occupancy.len().max(1);
        Self { dims: g, occupancy, empty_fraction: empty as f64 / total as f64 }
    }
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
        let grid = BrickGrid::new(&volume, &tf, 1024);
        assert_eq!(grid.dims, [4, 1, 1]);
        // Bricks 0 and 1 hold values below 0.55; brick 2 (voxels 15..=24, up to 0.77) touches
        // the ramp above 0.75 through its apron; brick 3 is occupied.
        assert_eq!(grid.occupancy, vec![0, 0, 1, 1]);
        assert_eq!(grid.empty_fraction, 0.5);
        let everywhere = TransferFunction::constant([1.0; 3], 1.0).unwrap();
        assert!(BrickGrid::new(&volume, &everywhere, 16).occupancy.iter().all(|&o| o == 1));
    }
}
