//! The scalar fields the reference integrates: the volume's trilinear reconstruction, walked
//! cell by cell as exact cubics, and analytic fields given as functions.

use glam::DVec3;

use crate::scene::builtin::GaussianBlob;
use crate::scene::camera::Ray;
use crate::scene::volume::Volume;

/// A scalar field in world space.
///
/// Implemented for [`Volume`] (its trilinear reconstruction [`Volume::sample`], which the
/// reference walks cell by cell), for [`GaussianBlob`], and for every closure
/// `Fn(DVec3) -> f64`, so closed forms can be checked without reconstruction error.
pub trait ScalarField {
    /// The field's value at world point `p`.
    fn value(&self, p: DVec3) -> f64;

    /// The volume, if this field is exactly a volume's trilinear reconstruction. The
    /// integrator then splits rays at cell boundaries and finds transfer-function knot
    /// crossings as roots of the cell's cubic; otherwise it brackets them by sampling.
    fn trilinear_volume(&self) -> Option<&Volume> {
        None
    }
}

impl ScalarField for Volume {
    fn value(&self, p: DVec3) -> f64 {
        self.sample(p)
    }

    fn trilinear_volume(&self) -> Option<&Volume> {
        Some(self)
    }
}

impl ScalarField for GaussianBlob {
    fn value(&self, p: DVec3) -> f64 {
        GaussianBlob::value(self, p)
    }
}

impl<F: Fn(DVec3) -> f64> ScalarField for F {
    fn value(&self, p: DVec3) -> f64 {
        self(p)
    }
}

/// A cubic `c0 + c1 τ + c2 τ² + c3 τ³`.
pub(crate) type Cubic = [f64; 4];

/// Horner evaluation of a cubic.
#[inline]
pub(crate) fn eval_cubic(c: &Cubic, tau: f64) -> f64 {
    ((c[3] * tau + c[2]) * tau + c[1]) * tau + c[0]
}

/// One trilinear cell along a ray: `[t0, t1]` and the scalar on it, a cubic in the local
/// parameter `τ = t − t0`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct CellSpan {
    /// Ray parameter where the cell is entered.
    pub t0: f64,
    /// Ray parameter where it is left.
    pub t1: f64,
    /// The scalar as a cubic in `t − t0`.
    pub cubic: Cubic,
}

/// `(a0 + a1 τ) · (b0 + b1 τ + …)`: multiplies a polynomial of degree < 3 by a linear one.
fn mul_linear(p: Cubic, a0: f64, a1: f64) -> Cubic {
    [p[0] * a0, p[1] * a0 + p[0] * a1, p[2] * a0 + p[1] * a1, p[3] * a0 + p[2] * a1]
}

/// `p + (q − p) · w` for polynomials `p, q` and a linear weight `w = w0 + w1 τ`.
fn lerp_poly(p: Cubic, q: Cubic, w0: f64, w1: f64) -> Cubic {
    let d = [q[0] - p[0], q[1] - p[1], q[2] - p[2], q[3] - p[3]];
    let dw = mul_linear(d, w0, w1);
    [p[0] + dw[0], p[1] + dw[1], p[2] + dw[2], p[3] + dw[3]]
}

/// Splits `[t_enter, t_exit]` of `ray` into the trilinear cells of `volume` and writes each
/// cell's cubic into `out` (cleared first).
///
/// In grid coordinates `g(t) = A + t B` (voxel centres at integers, see `volume.rs`) the
/// trilinear weights are linear in `t` between the integer crossings of each axis; the
/// breakpoints are the integers `0 ..= n − 1`. Beyond the outermost centres `Volume::voxel`
/// clamps the index, so the half voxel at each face is constant along that axis with no extra
/// breakpoint. The cubic reproduces [`Volume::sample`] up to rounding (a unit test checks it).
pub(crate) fn trilinear_cells(
    volume: &Volume,
    ray: &Ray,
    t_enter: f64,
    t_exit: f64,
    breaks: &mut Vec<f64>,
    out: &mut Vec<CellSpan>,
) {
    out.clear();
    breaks.clear();
    // NaN-safe: an empty or invalid range has no cells.
    if t_exit.partial_cmp(&t_enter) != Some(std::cmp::Ordering::Greater) {
        return;
    }
    let dims = volume.dims();
    let spacing = volume.spacing();
    let origin = volume.grid_coordinates(ray.origin);
    let slope = DVec3::new(ray.direction.x / spacing[0], ray.direction.y / spacing[1], ray.direction.z / spacing[2]);
    breaks.push(t_enter);
    for axis in 0..3 {
        let (a, b) = (origin[axis], slope[axis]);
        if b == 0.0 {
            continue;
        }
        let g0 = a + b * t_enter;
        let g1 = a + b * t_exit;
        let (lo, hi) = (g0.min(g1), g0.max(g1));
        let first = lo.ceil().max(0.0);
        let last = hi.floor().min(dims[axis] as f64 - 1.0);
        let mut k = first;
        while k <= last {
            let t = (k - a) / b;
            if t > t_enter && t < t_exit {
                breaks.push(t);
            }
            k += 1.0;
        }
    }
    breaks.push(t_exit);
    breaks.sort_by(f64::total_cmp);
    breaks.dedup();
    for pair in breaks.windows(2) {
        let (t0, t1) = (pair[0], pair[1]);
        if t1 <= t0 {
            continue;
        }
        let tm = 0.5 * (t0 + t1);
        let mut base = [0i64; 3];
        let mut w0 = [0.0; 3];
        for axis in 0..3 {
            let gm = origin[axis] + slope[axis] * tm;
            let cell = gm.floor();
            base[axis] = cell as i64;
            // Weight of the upper corner at t0, as `sample` computes it: g − floor(g).
            w0[axis] = origin[axis] + slope[axis] * t0 - cell;
        }
        let [x, y, z] = base;
        let corner = |dx: i64, dy: i64, dz: i64| -> Cubic { [volume.voxel(x + dx, y + dy, z + dz), 0.0, 0.0, 0.0] };
        // Same order as `Volume::sample`: along x, then y, then z.
        let c00 = lerp_poly(corner(0, 0, 0), corner(1, 0, 0), w0[0], slope[0]);
        let c10 = lerp_poly(corner(0, 1, 0), corner(1, 1, 0), w0[0], slope[0]);
        let c01 = lerp_poly(corner(0, 0, 1), corner(1, 0, 1), w0[0], slope[0]);
        let c11 = lerp_poly(corner(0, 1, 1), corner(1, 1, 1), w0[0], slope[0]);
        let c0 = lerp_poly(c00, c10, w0[1], slope[1]);
        let c1 = lerp_poly(c01, c11, w0[1], slope[1]);
        let cubic = lerp_poly(c0, c1, w0[2], slope[2]);
        out.push(CellSpan { t0, t1, cubic });
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::builtin;

    /// A small deterministic generator for test rays (xorshift64*).
    pub(crate) struct Rng(pub u64);
    impl Rng {
        pub fn next(&mut self) -> f64 {
            self.0 ^= self.0 >> 12;
            self.0 ^= self.0 << 25;
            self.0 ^= self.0 >> 27;
            (self.0.wrapping_mul(0x2545_f491_4f6c_dd1d) >> 11) as f64 / (1u64 << 53) as f64
        }
    }

    #[test]
    fn cell_cubics_reproduce_volume_sample() {
        let volume = builtin::marschner_lobb(12).unwrap();
        let (bmin, bmax) = volume.world_box();
        let mut rng = Rng(0x9e37_79b9_7f4a_7c15);
        let (mut breaks, mut cells) = (Vec::new(), Vec::new());
        let mut worst = 0.0f64;
        let mut count = 0;
        for _ in 0..50 {
            let origin = DVec3::new(rng.next(), rng.next(), rng.next()) * 6.0 - DVec3::splat(3.0);
            let target = DVec3::new(rng.next(), rng.next(), rng.next()) - DVec3::splat(0.5);
            let ray = Ray { origin, direction: (target - origin).normalize(), t_min: 0.0 };
            let Some((t0, t1)) = crate::scene::intersect_box(&ray, bmin, bmax) else { continue };
            trilinear_cells(&volume, &ray, t0, t1, &mut breaks, &mut cells);
            assert!(cells.len() > 3);
            assert_eq!(cells[0].t0, t0);
            assert_eq!(cells[cells.len() - 1].t1, t1);
            for cell in &cells {
                for f in [0.0, 0.1, 0.5, 0.93, 1.0] {
                    let t = cell.t0 + f * (cell.t1 - cell.t0);
                    let exact = volume.sample(ray.origin + ray.direction * t);
                    worst = worst.max((eval_cubic(&cell.cubic, t - cell.t0) - exact).abs());
                    count += 1;
                }
            }
        }
        assert!(count > 1000);
        assert!(worst < 1e-13, "largest difference {worst}");
    }

    #[test]
    fn axis_parallel_ray_has_one_cell_per_voxel_gap() {
        // 5 voxels along x: breakpoints at the 5 centres, so 4 interior cells and 2 border halves.
        let volume = builtin::linear_ramp([5, 1, 1], [0.4, 2.0, 2.0], 0).unwrap();
        let ray = Ray { origin: DVec3::new(-3.0, 0.1, -0.2), direction: DVec3::X, t_min: 0.0 };
        let (mut breaks, mut cells) = (Vec::new(), Vec::new());
        trilinear_cells(&volume, &ray, 2.0, 4.0, &mut breaks, &mut cells);
        assert_eq!(cells.len(), 6);
        // First and last halves are constant (clamped), the rest linear with slope 1/(4·0.4).
        for c in [&cells[0], &cells[5]] {
            assert!(c.cubic[1].abs() < 1e-15 && (c.t1 - c.t0 - 0.2).abs() < 1e-12);
        }
        for c in &cells[1..5] {
            assert!((c.cubic[1] - 1.0 / 1.6).abs() < 1e-12 && c.cubic[2].abs() < 1e-15);
        }
    }
}
