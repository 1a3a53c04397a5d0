//! One ray of the ground truth: split at cells and transfer-function knots, integrate each
//! smooth piece adaptively, compose front to back.

use glam::DVec3;

use crate::error::{Error, Result};
use crate::reference::field::{eval_cubic, trilinear_cells, CellSpan, Cubic, ScalarField};
use crate::reference::quadrature::{integrate_piece, Accumulator, PieceEnd};
use crate::scene::camera::Ray;
use crate::scene::transfer_function::TransferFunction;

/// The default relative tolerance of the reference integrator.
pub const DEFAULT_TOLERANCE: f64 = 1e-10;

/// Uniform samples per ray used to bracket knot crossings of an analytic field.
pub const ANALYTIC_BRACKETS: usize = 64;

/// The integrated light of one ray.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RayResult {
    /// Linear RGB reaching the eye: emission plus `transmittance · background`.
    pub color: [f64; 3],
    /// Transmittance `T(D) = exp(−τ)` through the whole integrated range, in `[0, 1]`.
    pub transmittance: f64,
    /// Sum over accepted intervals of the Kronrod–Gauss difference of the emission, weighted by
    /// the transmittance in front of each: a pessimistic estimate of the absolute error.
    pub error_estimate: f64,
    /// False if some interval hit the bisection limit before meeting the tolerance.
    pub converged: bool,
}

impl RayResult {
    /// Premultiplied RGBA with `A = 1 − T`.
    pub fn rgba(&self) -> [f64; 4] {
        [self.color[0], self.color[1], self.color[2], 1.0 - self.transmittance]
    }
}

/// The sorted, de-duplicated knot values of a transfer function.
#[derive(Debug, Clone)]
pub(crate) struct Knots(Vec<f64>);

impl Knots {
    pub fn new(tf: &TransferFunction) -> Self {
        let mut k: Vec<f64> = tf.knots().collect();
        k.sort_by(f64::total_cmp);
        k.dedup();
        Self(k)
    }

    /// Knots strictly between `a` and `b` (in either order).
    fn strictly_between(&self, a: f64, b: f64) -> &[f64] {
        let (lo, hi) = (a.min(b), a.max(b));
        let start = self.0.partition_point(|&k| k <= lo);
        let end = self.0.partition_point(|&k| k < hi);
        if start < end {
            &self.0[start..end]
        } else {
            &[]
        }
    }
}

/// How the transfer function is evaluated on one piece.
///
/// On a piece of a trilinear ray the scalar stays between two consecutive knots (crossings are
/// exact roots), so values are clamped into that knot interval. That keeps rounding at the
/// piece ends from reading the far side of a step, and the upper end is taken just below its
/// knot, where a step's left-hand value lives (`TransferFunction::evaluate` gives the right-hand
/// side *at* a knot). An opacity-interpolated point with `a = 1` gives σ = +∞ only at the knot
/// itself (an integrable log singularity); a sample that rounds onto it is moved towards the
/// piece's midpoint value until σ is finite.
#[derive(Debug, Clone, Copy)]
pub(crate) struct PieceTf<'a> {
    tf: &'a TransferFunction,
    /// `Some((lo, hi))`: clamp into `[lo, hi]`; `None`: evaluate as is.
    clamp: Option<(f64, f64)>,
    s_mid: f64,
    sigma_mid: f64,
}

impl<'a> PieceTf<'a> {
    /// Evaluation for a piece whose scalar stays between the knots around `s_mid`.
    pub fn strict(tf: &'a TransferFunction, knots: &Knots, s_mid: f64) -> Self {
        let k = &knots.0;
        let idx = k.partition_point(|&x| x <= s_mid);
        let lo = if idx > 0 { k[idx - 1] } else { f64::NEG_INFINITY };
        let hi = if idx < k.len() { k[idx].next_down() } else { f64::INFINITY };
        // A piece sitting exactly on a knot (a constant scalar equal to it) is evaluated there.
        let clamp = if s_mid == lo || hi < lo { None } else { Some((lo, hi)) };
        let sigma_mid = tf.extinction_at(s_mid);
        Self { tf, clamp, s_mid, sigma_mid }
    }

    /// Evaluation as is, for analytic fields, whose crossings are only bracketed.
    pub fn raw(tf: &'a TransferFunction) -> Self {
        Self { tf, clamp: None, s_mid: 0.0, sigma_mid: f64::INFINITY }
    }

    /// σ at the piece's midpoint (`+∞` means the whole piece is opaque, for strict pieces).
    pub fn sigma_mid(&self) -> f64 {
        self.sigma_mid
    }

    /// `(σ, colour)` at scalar `s`.
    #[inline]
    pub fn eval(&self, s: f64) -> (f64, [f64; 3]) {
        let Some((lo, hi)) = self.clamp else {
            let (c, sigma) = self.tf.evaluate(s);
            return (sigma, c);
        };
        let s = s.clamp(lo, hi);
        let (c, sigma) = self.tf.evaluate(s);
        if sigma.is_finite() || !self.sigma_mid.is_finite() {
            return (sigma, c);
        }
        // Rounded onto an isolated a = 1 point: step towards the midpoint, doubling the step.
        let mut step = (self.s_mid - s) * f64::EPSILON;
        for _ in 0..60 {
            let moved = s + step;
            let (c, sigma) = self.tf.evaluate(moved);
            if sigma.is_finite() {
                return (sigma, c);
            }
            step *= 2.0;
        }
        let (c, sigma) = self.tf.evaluate(self.s_mid);
        (sigma, c)
    }
}

/// A root of `f` in `[a, b]` where `f(a)` and `f(b)` have opposite signs (`fa = f(a)`), by
/// bisection to the last bit: robust, and cheap next to the quadrature.
fn bisect_root(f: impl Fn(f64) -> f64, mut a: f64, mut b: f64, fa: f64) -> f64 {
    let positive = fa > 0.0;
    for _ in 0..2100 {
        let m = 0.5 * (a + b);
        if !(m > a && m < b) {
            break;
        }
        let fm = f(m);
        if fm == 0.0 {
            return m;
        }
        if (fm > 0.0) == positive {
            a = m;
        } else {
            b = m;
        }
    }
    0.5 * (a + b)
}

/// Real roots of the cubic's derivative `c1 + 2 c2 τ + 3 c3 τ²` strictly inside `(0, h)`
/// (the stable quadratic formula: Press et al., *Numerical Recipes*, §5.6).
fn derivative_roots(c: &Cubic, h: f64, out: &mut Vec<f64>) {
    let (qa, qb, qc) = (3.0 * c[3], 2.0 * c[2], c[1]);
    let mut push = |r: f64| {
        if r > 0.0 && r < h {
            out.push(r);
        }
    };
    if qa == 0.0 {
        if qb != 0.0 {
            push(-qc / qb);
        }
        return;
    }
    let disc = qb * qb - 4.0 * qa * qc;
    if disc < 0.0 {
        return;
    }
    let q = -0.5 * (qb + qb.signum() * disc.sqrt());
    if q != 0.0 {
        push(q / qa);
        push(qc / q);
    } else {
        // qb = 0 and qc = 0: a double root at 0.
        push(0.0);
    }
}

/// Split points (local τ in `[0, h]`, sorted) of one cell: its ends, the extrema of its
/// cubic, and the roots of `s(τ) = knot` on each monotone stretch.
fn cell_split_points(cell: &CellSpan, knots: &Knots, out: &mut Vec<f64>) {
    let h = cell.t1 - cell.t0;
    out.clear();
    out.push(0.0);
    derivative_roots(&cell.cubic, h, out);
    out.push(h);
    out[1..].sort_by(f64::total_cmp);
    let monotone_ends = out.len();
    for i in 0..monotone_ends - 1 {
        let (a, b) = (out[i], out[i + 1]);
        let (sa, sb) = (eval_cubic(&cell.cubic, a), eval_cubic(&cell.cubic, b));
        for &k in knots.strictly_between(sa, sb) {
            let root = bisect_root(|t| eval_cubic(&cell.cubic, t) - k, a, b, sa - k);
            out.push(root);
        }
    }
    out.sort_by(f64::total_cmp);
}

/// Integration along a trilinear volume: cell walk, exact knot crossings, strict TF pieces.
#[allow(clippy::too_many_arguments)]
fn integrate_trilinear(
    volume: &crate::scene::volume::Volume,
    tf: &TransferFunction,
    knots: &Knots,
    ray: &Ray,
    t_enter: f64,
    t_exit: f64,
    tolerance: f64,
    acc: &mut Accumulator,
) {
    let (mut breaks, mut cells, mut splits) = (Vec::new(), Vec::new(), Vec::new());
    trilinear_cells(volume, ray, t_enter, t_exit, &mut breaks, &mut cells);
    for cell in &cells {
        cell_split_points(cell, knots, &mut splits);
        for pair in splits.windows(2) {
            let (a, b) = (pair[0], pair[1]);
            if b <= a {
                continue;
            }
            let mid = 0.5 * (a + b);
            let piece = PieceTf::strict(tf, knots, eval_cubic(&cell.cubic, mid));
            let f = |tau: f64| piece.eval(eval_cubic(&cell.cubic, tau));
            if piece.sigma_mid() == f64::INFINITY {
                // σ = +∞ on the whole open piece: opaque from its front on.
                acc.add_opaque(f(a).1);
                return;
            }
            if integrate_piece(&f, a, b, tolerance, acc) == PieceEnd::Hidden {
                return;
            }
        }
    }
}

/// Integration along an analytic field: knot crossings bracketed on a uniform grid of
/// [`ANALYTIC_BRACKETS`] intervals and refined by bisection; crossings the grid misses (two
/// within one interval) are kinks the adaptive quadrature resolves by bisection.
#[allow(clippy::too_many_arguments)]
fn integrate_analytic<F: ScalarField + ?Sized>(
    field: &F,
    tf: &TransferFunction,
    knots: &Knots,
    ray: &Ray,
    t_enter: f64,
    t_exit: f64,
    tolerance: f64,
    acc: &mut Accumulator,
) {
    let s = |t: f64| field.value(point(ray, t));
    let n = ANALYTIC_BRACKETS;
    let len = t_exit - t_enter;
    let grid: Vec<f64> = (0..=n).map(|i| if i == n { t_exit } else { t_enter + len * (i as f64 / n as f64) }).collect();
    let values: Vec<f64> = grid.iter().map(|&t| s(t)).collect();
    let mut splits = grid.clone();
    for i in 0..n {
        let (a, b, sa, sb) = (grid[i], grid[i + 1], values[i], values[i + 1]);
        for &k in knots.strictly_between(sa, sb) {
            splits.push(bisect_root(|t| s(t) - k, a, b, sa - k));
        }
    }
    splits.sort_by(f64::total_cmp);
    let piece = PieceTf::raw(tf);
    let f = |t: f64| piece.eval(s(t));
    for pair in splits.windows(2) {
        if integrate_piece(&f, pair[0], pair[1], tolerance, acc) == PieceEnd::Hidden {
            return;
        }
    }
}

/// Checks the arguments of [`integrate_ray`] and friends.
pub(crate) fn check_inputs(background: [f64; 3], tolerance: f64) -> Result<()> {
    if !(tolerance.is_finite() && tolerance > 0.0 && tolerance < 1.0) {
        return Err(Error::InvalidSettings(format!("reference tolerance {tolerance} is not in (0, 1)")));
    }
    check_background(background)
}

/// Checks that a background colour is finite.
pub(crate) fn check_background(background: [f64; 3]) -> Result<()> {
    if background.iter().any(|c| !c.is_finite()) {
        return Err(Error::InvalidSettings(format!("background {background:?} is not finite")));
    }
    Ok(())
}

/// Checks a ray and its parameter range.
pub(crate) fn check_ray(ray: &Ray, t_enter: f64, t_exit: f64) -> Result<()> {
    if !(ray.origin.is_finite() && ray.direction.is_finite()) {
        return Err(Error::InvalidSettings(format!("ray {ray:?} is not finite")));
    }
    if (ray.direction.length() - 1.0).abs() > 1e-9 {
        return Err(Error::InvalidSettings(format!(
            "ray direction {} must have unit length (t is measured in world units)",
            ray.direction
        )));
    }
    if !(t_enter.is_finite() && t_exit.is_finite()) {
        return Err(Error::InvalidSettings(format!("ray range [{t_enter}, {t_exit}] is not finite")));
    }
    Ok(())
}

/// Integrates the emission–absorption model with associated colour (Max, "Optical models for
/// direct volume rendering", IEEE TVCG 1995) along `ray` from `t_enter` to `t_exit`:
///
/// `I = ∫ σ(s(t)) c(s(t)) T(t) dt + T(t_exit) · background`, `T(t) = exp(−∫_{t_enter}^t σ)`,
///
/// with `s` the `field` and `(c, σ) = tf.evaluate(s)` exactly (no lookup table). `tolerance` is
/// relative (per colour channel, and for the optical depth); [`DEFAULT_TOLERANCE`] is 1e-10,
/// and below about 1e-13 rounding dominates. σ = +∞ over a positive length hides everything
/// behind it (T = 0 exactly); nothing is ever NaN. There is no early termination: the whole
/// range is integrated unless T is exactly 0 in f64.
///
/// The ray's direction must be of unit length. A range with `t_exit ≤ t_enter` is empty.
pub fn integrate_ray<F: ScalarField + ?Sized>(
    field: &F,
    tf: &TransferFunction,
    ray: &Ray,
    t_enter: f64,
    t_exit: f64,
    background: [f64; 3],
    tolerance: f64,
) -> Result<RayResult> {
    check_inputs(background, tolerance)?;
    check_ray(ray, t_enter, t_exit)?;
    Ok(integrate_checked(field, tf, &Knots::new(tf), ray, t_enter, t_exit, background, tolerance))
}

/// [`integrate_ray`] after validation, with the knots prepared once per image.
#[allow(clippy::too_many_arguments)]
pub(crate) fn integrate_checked<F: ScalarField + ?Sized>(
    field: &F,
    tf: &TransferFunction,
    knots: &Knots,
    ray: &Ray,
    t_enter: f64,
    t_exit: f64,
    background: [f64; 3],
    tolerance: f64,
) -> RayResult {
    let mut acc = Accumulator::new();
    if t_exit > t_enter {
        match field.trilinear_volume() {
            Some(volume) => integrate_trilinear(volume, tf, knots, ray, t_enter, t_exit, tolerance, &mut acc),
            None => integrate_analytic(field, tf, knots, ray, t_enter, t_exit, tolerance, &mut acc),
        }
    }
    let t = acc.transmittance();
    let color = [acc.color[0] + t * background[0], acc.color[1] + t * background[1], acc.color[2] + t * background[2]];
    RayResult { color, transmittance: t, error_estimate: acc.error, converged: acc.converged }
}

/// The world point at parameter `t` of `ray`.
#[inline]
pub(crate) fn point(ray: &Ray, t: f64) -> DVec3 {
    ray.origin + ray.direction * t
}
