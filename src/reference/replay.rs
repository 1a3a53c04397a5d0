//! A discrete f64 replay of the GPU ray caster's scheme: same sample positions, same opacity
//! formula, same lookup table, without f32 arithmetic or sampler fixed-point weights. The
//! difference replay − reference is the discretization error (and, with
//! [`TfMode::LookupTable`] against [`TfMode::Exact`], the lookup table's); GPU − replay is
//! what f32 and the sampler add.

use crate::error::{Error, Result};
use crate::reference::field::ScalarField;
use crate::reference::image::{check_box, render_rows};
use crate::reference::integrate::{check_background, check_ray, point, RayResult};
use crate::scene::camera::{intersect_box, Camera, Ray};
use crate::scene::settings::{jitter_offset, RenderSettings};
use crate::scene::transfer_function::TransferFunction;
use crate::scene::volume::Volume;

/// Where the replay reads the transfer function.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TfMode {
    /// The lookup table the GPU reads ([`TransferFunction::lookup_table`] at the settings'
    /// resolution, f32 entries, linear interpolation, σ clamped to `SIGMA_MAX`).
    LookupTable,
    /// The transfer function itself ([`TransferFunction::evaluate`]), σ possibly `+∞`.
    Exact,
}

/// A transfer function as the replay samples it.
#[derive(Debug, Clone)]
pub enum TfSampler<'a> {
    /// Exact evaluation.
    Exact(&'a TransferFunction),
    /// A lookup table: entry `i` stands for `lookup_table_value(i, len)`, i.e. the domain
    /// `[lo, hi]` split into `len − 1` equal intervals.
    LookupTable {
        /// The entries, RGB colour and σ.
        table: Vec<[f32; 4]>,
        /// The first and last control-point value.
        domain: (f64, f64),
    },
}

impl<'a> TfSampler<'a> {
    /// Exact evaluation of `tf`.
    pub fn exact(tf: &'a TransferFunction) -> Self {
        TfSampler::Exact(tf)
    }

    /// `tf`'s lookup table of `resolution` entries.
    pub fn lookup_table(tf: &TransferFunction, resolution: u32) -> Result<Self> {
        Ok(TfSampler::LookupTable { table: tf.lookup_table(resolution)?, domain: tf.domain() })
    }

    /// The sampler `mode` asks for.
    pub fn new(tf: &'a TransferFunction, mode: TfMode, resolution: u32) -> Result<Self> {
        match mode {
            TfMode::Exact => Ok(Self::exact(tf)),
            TfMode::LookupTable => Self::lookup_table(tf, resolution),
        }
    }

    /// `(colour, σ)` at scalar `v`. For the table: the continuous index
    /// `x = (v − lo) / (hi − lo) · (len − 1)`, clamped to `[0, len − 1]`, then linear
    /// interpolation between entries `⌊x⌋` and `⌊x⌋ + 1` with f64 weights (a degenerate domain
    /// `lo = hi` reads entry 0).
    pub fn sample(&self, v: f64) -> ([f64; 3], f64) {
        match self {
            TfSampler::Exact(tf) => tf.evaluate(v),
            TfSampler::LookupTable { table, domain: (lo, hi) } => {
                let n = table.len();
                let entry = |i: usize| -> [f64; 4] { table[i].map(f64::from) };
                if n < 2 || hi <= lo {
                    let e = entry(0);
                    return ([e[0], e[1], e[2]], e[3]);
                }
                let last = (n - 1) as f64;
                let x = ((v - lo) / (hi - lo) * last).clamp(0.0, last);
                let x = if x.is_nan() { 0.0 } else { x };
                let i = (x.floor() as usize).min(n - 2);
                let w = x - i as f64;
                let (a, b) = (entry(i), entry(i + 1));
                let l = |k: usize| a[k] + (b[k] - a[k]) * w;
                ([l(0), l(1), l(2)], l(3))
            }
        }
    }
}

/// The discretization of one replayed ray.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ReplayScheme {
    /// World step Δ between segment boundaries.
    pub step: f64,
    /// Jitter offset `u ∈ [0, 1)` (0: none).
    pub jitter: f64,
    /// Stop once `T < ε` (`None`: never).
    pub early_termination: Option<f64>,
    /// Linear RGB background composited behind.
    pub background: [f64; 3],
}

/// Replays the GPU ray caster on one ray.
///
/// Segment boundaries are `b_i = t_enter + (i − u) Δ` for `i = 0 ..= N`, clamped to
/// `[t_enter, t_exit]`, with `N = ⌈(t_exit − t_enter)/Δ + u⌉`; each non-empty segment of length
/// `ℓ` is sampled once at its midpoint, `x = σ ℓ`, `α = −expm1(−x)` (the exponential opacity,
/// exact for a piecewise-constant medium: Max 1995), `C += T α c`, `τ += x`, `T = exp(−τ)`,
/// and the ray stops once `T < ε` if early termination is on. The result is
/// `C + T · background`. Positions are `t_enter + (i − u) Δ`, never a running sum. A segment with
/// σ = +∞ (exact mode) gives α = 1 and T = 0, never NaN.
pub fn replay_ray<F: ScalarField + ?Sized>(
    field: &F,
    tf: &TfSampler<'_>,
    ray: &Ray,
    t_enter: f64,
    t_exit: f64,
    scheme: &ReplayScheme,
) -> Result<RayResult> {
    check_ray(ray, t_enter, t_exit)?;
    check_scheme(scheme)?;
    Ok(replay_checked(field, tf, ray, t_enter, t_exit, scheme))
}

fn check_scheme(scheme: &ReplayScheme) -> Result<()> {
    check_background(scheme.background)?;
    if !(scheme.step.is_finite() && scheme.step > 0.0) {
        return Err(Error::InvalidSettings(format!("replay step {} must be finite and positive", scheme.step)));
    }
    if !(0.0..1.0).contains(&scheme.jitter) {
        return Err(Error::InvalidSettings(format!("jitter offset {} is not in [0, 1)", scheme.jitter)));
    }
    if let Some(eps) = scheme.early_termination {
        if !(0.0..1.0).contains(&eps) {
            return Err(Error::InvalidSettings(format!("early-termination threshold {eps} is not in [0, 1)")));
        }
    }
    Ok(())
}

fn replay_checked<F: ScalarField + ?Sized>(
    field: &F,
    tf: &TfSampler<'_>,
    ray: &Ray,
    t_enter: f64,
    t_exit: f64,
    scheme: &ReplayScheme,
) -> RayResult {
    let (step, u) = (scheme.step, scheme.jitter);
    let mut color = [0.0; 3];
    let mut tau = 0.0f64;
    let mut t = 1.0f64;
    if t_exit > t_enter {
        let n = ((t_exit - t_enter) / step + u).ceil().max(0.0) as u64;
        let boundary = |i: u64| (t_enter + (i as f64 - u) * step).clamp(t_enter, t_exit);
        let mut b0 = boundary(0);
        for i in 0..n {
            let b1 = boundary(i + 1);
            let len = b1 - b0;
            if len > 0.0 {
                let v = field.value(point(ray, 0.5 * (b0 + b1)));
                let (c, sigma) = tf.sample(v);
                let x = sigma * len;
                let alpha = -(-x).exp_m1();
                for ch in 0..3 {
                    color[ch] += t * alpha * c[ch];
                }
                tau += x;
                t = (-tau).exp();
                if scheme.early_termination.is_some_and(|eps| t < eps) {
                    break;
                }
            }
            b0 = b1;
        }
    }
    let bg = scheme.background;
    RayResult {
        color: [color[0] + t * bg[0], color[1] + t * bg[1], color[2] + t * bg[2]],
        transmittance: t,
        error_estimate: 0.0,
        converged: true,
    }
}

/// The image the GPU ray caster computes for `volume`, `tf`, `camera` and `settings`, replayed
/// in f64 ([`replay_ray`] per pixel): premultiplied RGBA, row 0 at the top, `A = 1 − T`.
///
/// Uses `settings.world_step(volume)`, `settings.jitter_seed` (offset
/// [`jitter_offset`]`(x, y, seed)`), `settings.early_termination`, `settings.background`, and
/// `settings.lut_resolution` when `tf_mode` is [`TfMode::LookupTable`]. The field is the f64
/// trilinear reconstruction [`Volume::sample`] (`settings.filtering` is the GPU's business:
/// the replay has no sampler error by design). Settings are validated first.
pub fn replay_raycast(
    volume: &Volume,
    tf: &TransferFunction,
    camera: &Camera,
    width: u32,
    height: u32,
    settings: &RenderSettings,
    tf_mode: TfMode,
) -> Result<Vec<[f64; 4]>> {
    settings.validate(volume)?;
    let (box_min, box_max) = volume.world_box();
    replay_field(volume, box_min, box_max, tf, camera, width, height, settings.world_step(volume), settings, tf_mode)
}

/// [`replay_raycast`] for any [`ScalarField`] inside `[box_min, box_max]`, with the world step
/// given explicitly (`settings.step` is ignored).
#[allow(clippy::too_many_arguments)]
pub fn replay_field<F: ScalarField + Sync + ?Sized>(
    field: &F,
    box_min: glam::DVec3,
    box_max: glam::DVec3,
    tf: &TransferFunction,
    camera: &Camera,
    width: u32,
    height: u32,
    step: f64,
    settings: &RenderSettings,
    tf_mode: TfMode,
) -> Result<Vec<[f64; 4]>> {
    check_box(box_min, box_max)?;
    let sampler = TfSampler::new(tf, tf_mode, settings.lut_resolution)?;
    let scheme = ReplayScheme {
        step,
        jitter: 0.0,
        early_termination: settings.early_termination,
        background: settings.background,
    };
    check_scheme(&scheme)?;
    let bg = settings.background;
    render_rows(camera, width, height, "replay", |ray, x, y| match intersect_box(ray, box_min, box_max) {
        Some((t0, t1)) => {
            let jitter = settings.jitter_seed.map_or(0.0, |seed| jitter_offset(x, y, seed));
            replay_checked(field, &sampler, ray, t0, t1, &ReplayScheme { jitter, ..scheme }).rgba()
        }
        None => [bg[0], bg[1], bg[2], 0.0],
    })
}
