//! Error metrics of an image against the ground truth, observed orders and timing statistics.
//! Pure functions on pixel arrays: no GPU here.

use serde::Serialize;

/// Half an 8-bit level: a pixel-channel off by more than this can change its 8-bit value.
pub const HALF_LEVEL: f64 = 1.0 / 510.0;

/// Pixels with a reference transmittance at or below this are left out of the relative
/// transmittance error (`|ΔT| / T` means nothing where almost no light gets through).
pub const TRANSMITTANCE_FLOOR: f64 = 1e-3;

/// Errors of a test image against a reference image, on linear premultiplied RGB in [0, 1]
/// (before any 8-bit conversion), over all pixel-channels of the image; transmittance is
/// `T = 1 − A`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ErrorMetrics {
    /// Root mean square of the RGB differences.
    pub rmse: f64,
    /// Largest absolute RGB difference.
    pub max_abs: f64,
    /// 99th percentile of the absolute RGB differences (nearest rank).
    pub p99_abs: f64,
    /// `20 log10(1 / RMSE)` in dB (`+∞`, written as `null` in JSON, for identical images).
    pub psnr_db: f64,
    /// Fraction of pixel-channels off by more than [`HALF_LEVEL`].
    pub frac_over_half_level: f64,
    /// Mean of `|T − T_ref| / T_ref` over pixels with `T_ref >` [`TRANSMITTANCE_FLOOR`]
    /// (`None` when no pixel qualifies).
    pub transmittance_rel: Option<f64>,
    /// Pixels that entered [`ErrorMetrics::transmittance_rel`].
    pub transmittance_pixels: usize,
}

impl ErrorMetrics {
    /// Compares `test` with `reference` (same length, RGBA per pixel, A = 1 − T). Lengths that
    /// differ compare the common prefix; an empty image gives all zeros.
    pub fn compare<P: Pixel>(test: &[P], reference: &[[f64; 4]]) -> Self {
        let mut diffs: Vec<f64> = Vec::with_capacity(3 * reference.len());
        let (mut t_sum, mut t_count) = (0.0f64, 0usize);
        for (p, r) in test.iter().zip(reference) {
            let p = p.rgba();
            for c in 0..3 {
                diffs.push((p[c] - r[c]).abs());
            }
            let t_ref = 1.0 - r[3];
            if t_ref > TRANSMITTANCE_FLOOR {
                t_sum += ((1.0 - p[3]) - t_ref).abs() / t_ref;
                t_count += 1;
            }
        }
        let n = diffs.len().max(1) as f64;
        let rmse = (diffs.iter().map(|d| d * d).sum::<f64>() / n).sqrt();
        let max_abs = diffs.iter().copied().fold(0.0, f64::max);
        let over = diffs.iter().filter(|&&d| d > HALF_LEVEL).count() as f64 / n;
        let p99_abs = percentile(&mut diffs, 0.99);
        Self {
            rmse,
            max_abs,
            p99_abs,
            psnr_db: psnr(rmse),
            frac_over_half_level: over,
            transmittance_rel: (t_count > 0).then(|| t_sum / t_count as f64),
            transmittance_pixels: t_count,
        }
    }

    /// The value of `metric`.
    pub fn get(&self, metric: Metric) -> Option<f64> {
        match metric {
            Metric::Rmse => Some(self.rmse),
            Metric::MaxAbs => Some(self.max_abs),
            Metric::P99Abs => Some(self.p99_abs),
            Metric::FracOverHalfLevel => Some(self.frac_over_half_level),
            Metric::TransmittanceRel => self.transmittance_rel,
        }
    }
}

/// The error metrics a non-dominated front can be taken over.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Metric {
    /// [`ErrorMetrics::rmse`].
    Rmse,
    /// [`ErrorMetrics::max_abs`].
    MaxAbs,
    /// [`ErrorMetrics::p99_abs`].
    P99Abs,
    /// [`ErrorMetrics::frac_over_half_level`].
    FracOverHalfLevel,
    /// [`ErrorMetrics::transmittance_rel`].
    TransmittanceRel,
}

impl Metric {
    /// Every metric, in report order.
    pub const ALL: [Metric; 5] =
        [Metric::Rmse, Metric::MaxAbs, Metric::P99Abs, Metric::FracOverHalfLevel, Metric::TransmittanceRel];

    /// A short human-readable name.
    pub fn label(self) -> &'static str {
        match self {
            Metric::Rmse => "RMSE",
            Metric::MaxAbs => "max abs",
            Metric::P99Abs => "p99 abs",
            Metric::FracOverHalfLevel => "fraction > 1/510",
            Metric::TransmittanceRel => "rel. error in T",
        }
    }
}

/// A pixel as linear RGBA in f64.
pub trait Pixel {
    /// The pixel's RGBA.
    fn rgba(&self) -> [f64; 4];
}

impl Pixel for [f32; 4] {
    fn rgba(&self) -> [f64; 4] {
        self.map(f64::from)
    }
}

impl Pixel for [f64; 4] {
    fn rgba(&self) -> [f64; 4] {
        *self
    }
}

/// `20 log10(1 / rmse)` (`+∞` for 0).
pub fn psnr(rmse: f64) -> f64 {
    if rmse > 0.0 {
        -20.0 * rmse.log10()
    } else {
        f64::INFINITY
    }
}

/// The nearest-rank `q`-quantile (`q ∈ [0, 1]`) of `values` (reordered in place); 0 when empty.
pub fn percentile(values: &mut [f64], q: f64) -> f64 {
    if values.is_empty() {
        return 0.0;
    }
    let rank = ((q.clamp(0.0, 1.0) * values.len() as f64).ceil() as usize).clamp(1, values.len());
    let (_, v, _) = values.select_nth_unstable_by(rank - 1, f64::total_cmp);
    *v
}

/// The observed order of convergence between two steps: `log(e1 / e2) / log(Δ1 / Δ2)`, which is
/// `log2(e(Δ) / e(Δ/2))` for a halving. `None` unless both errors and both steps are positive
/// and finite and the steps differ.
pub fn observed_order(step1: f64, error1: f64, step2: f64, error2: f64) -> Option<f64> {
    let ok = |x: f64| x.is_finite() && x > 0.0;
    if !(ok(step1) && ok(step2) && ok(error1) && ok(error2)) || step1 == step2 {
        return None;
    }
    Some((error1 / error2).ln() / (step1 / step2).ln())
}

/// Median, minimum and maximum of timed runs.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Spread {
    /// Median (mean of the middle two for an even count).
    pub median: f64,
    /// Smallest.
    pub min: f64,
    /// Largest.
    pub max: f64,
}

impl Spread {
    /// The spread of `values`, `None` when empty.
    pub fn of(values: &[f64]) -> Option<Self> {
        if values.is_empty() {
            return None;
        }
        let mut v = values.to_vec();
        v.sort_by(f64::total_cmp);
        let n = v.len();
        let median = if n % 2 == 1 { v[n / 2] } else { 0.5 * (v[n / 2 - 1] + v[n / 2]) };
        Some(Self { median, min: v[0], max: v[n - 1] })
    }
}

/// Indices of the points not dominated in `(time, error)`: no other point is at least as fast
/// and at least as accurate and strictly better in one of them. Points with a missing or
/// non-finite coordinate are ignored. Sorted by time.
pub fn non_dominated(points: &[(usize, f64, f64)]) -> Vec<usize> {
    let mut valid: Vec<(usize, f64, f64)> =
        points.iter().copied().filter(|&(_, t, e)| t.is_finite() && e.is_finite()).collect();
    valid.sort_by(|a, b| a.1.total_cmp(&b.1).then(a.2.total_cmp(&b.2)));
    let mut front = Vec::new();
    let mut best = f64::INFINITY;
    for (i, _, e) in valid {
        if e < best {
            front.push(i);
            best = e;
        }
    }
    front
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn metrics_of_a_known_difference() {
        let reference = vec![[0.5, 0.5, 0.5, 0.5]; 4];
        let mut test = reference.clone();
        test[0] = [0.5 + 0.01, 0.5, 0.5, 0.5];
        // T: 0.5 → 0.4 in pixel 1 (alpha 0.6).
        test[1][3] = 0.6;
        let m = ErrorMetrics::compare(&test, &reference);
        assert!((m.rmse - (1e-4f64 / 12.0).sqrt()).abs() < 1e-15);
        assert!((m.max_abs - 0.01).abs() < 1e-15);
        assert!((m.frac_over_half_level - 1.0 / 12.0).abs() < 1e-15);
        assert_eq!(m.transmittance_pixels, 4);
        assert!((m.transmittance_rel.unwrap() - 0.2 / 4.0).abs() < 1e-12);
        assert!((m.psnr_db - 20.0 * (1.0 / m.rmse).log10()).abs() < 1e-12);
        // 11 of 12 channel differences are 0: the 99th percentile (rank 12) is the one error.
        assert!((m.p99_abs - 0.01).abs() < 1e-15);
        let same = ErrorMetrics::compare(&reference, &reference);
        assert_eq!(same.rmse, 0.0);
        assert_eq!(same.psnr_db, f64::INFINITY);
        let opaque = vec![[1.0, 1.0, 1.0, 1.0]];
        assert_eq!(ErrorMetrics::compare(&opaque, &opaque).transmittance_rel, None);
    }

    #[test]
    fn f32_and_f64_pixels_compare_alike() {
        let reference = vec![[0.25, 0.125, 1.0, 0.0]];
        let test32 = vec![[0.25f32, 0.25, 1.0, 0.0]];
        let test64 = vec![[0.25f64, 0.25, 1.0, 0.0]];
        assert_eq!(ErrorMetrics::compare(&test32, &reference), ErrorMetrics::compare(&test64, &reference));
    }

    #[test]
    fn percentile_and_spread() {
        let mut v: Vec<f64> = (1..=100).map(f64::from).collect();
        assert_eq!(percentile(&mut v, 0.99), 99.0);
        assert_eq!(percentile(&mut v, 1.0), 100.0);
        assert_eq!(percentile(&mut v, 0.0), 1.0);
        assert_eq!(percentile(&mut [], 0.5), 0.0);
        let s = Spread::of(&[3.0, 1.0, 2.0, 10.0]).unwrap();
        assert_eq!((s.median, s.min, s.max), (2.5, 1.0, 10.0));
        assert!(Spread::of(&[]).is_none());
    }

    #[test]
    fn orders() {
        assert!((observed_order(1.0, 4e-3, 0.5, 1e-3).unwrap() - 2.0).abs() < 1e-12);
        assert!((observed_order(1.0, 1e-3, 0.25, 2.5e-4).unwrap() - 1.0).abs() < 1e-12);
        assert_eq!(observed_order(1.0, 0.0, 0.5, 1e-3), None);
        assert_eq!(observed_order(1.0, 1e-3, 1.0, 1e-4), None);
    }

    #[test]
    fn front() {
        // (index, time, error)
        let pts = [(0, 1.0, 1.0), (1, 2.0, 0.5), (2, 2.5, 0.7), (3, 3.0, 0.1), (4, 0.5, 2.0), (5, 1.0, 1.5)];
        assert_eq!(non_dominated(&pts), vec![4, 0, 1, 3]);
        assert_eq!(non_dominated(&[(0, f64::NAN, 1.0)]), Vec::<usize>::new());
    }
}
