//! What a study measures: the list of points, grouped into polylines by setting.

use std::path::PathBuf;

use crate::error::{Error, Result};
use crate::scene::{Filtering, RenderSettings, StepSize};
use crate::study::method::Method;

/// One configuration to measure.
#[derive(Debug, Clone, PartialEq)]
pub struct PlannedPoint {
    /// The rendering path.
    pub method: Method,
    /// The polyline this point belongs to (every parameter but the step), e.g.
    /// "hardware, LUT 4096".
    pub setting: String,
    /// The settings of the render (the step is `StepSize::Voxels`).
    pub settings: RenderSettings,
}

impl PlannedPoint {
    /// The step in voxels (fractions of the smallest spacing).
    pub fn step_voxels(&self) -> f64 {
        match self.settings.step {
            StepSize::Voxels(v) => v,
            StepSize::World(w) => w,
        }
    }
}

/// The sweeps of a study.
#[derive(Debug, Clone, PartialEq)]
pub struct SweepOptions {
    /// Steps in voxels of the two main polylines (hardware and manual trilinear, base table,
    /// no early termination), coarse to fine; halvings give the observed order.
    pub steps: Vec<f64>,
    /// Steps of the lookup-table and early-termination polylines.
    pub short_steps: Vec<f64>,
    /// Lookup-table resolution of the main polylines.
    pub base_lut: u32,
    /// Other lookup-table resolutions (manual trilinear, so the table's error is not hidden
    /// under the sampler's).
    pub lut_resolutions: Vec<u32>,
    /// Early-termination thresholds (hardware trilinear, base table).
    pub early_terminations: Vec<f64>,
}

/// `start, start/2, …` down to `min` (inclusive, within rounding).
pub fn halvings(start: f64, min: f64) -> Vec<f64> {
    let mut steps = Vec::new();
    let mut s = start;
    while s >= min * (1.0 - 1e-9) && steps.len() < 64 {
        steps.push(s);
        s *= 0.5;
    }
    steps
}

impl SweepOptions {
    /// The report sweeps: steps 2 … `min_step` voxels for the main polylines, 1 … 1/16 for
    /// the others, tables of 64, 256 and 1024 entries besides 4096, ε = 1/510 and 0.01.
    pub fn full(min_step: f64) -> Self {
        Self {
            steps: halvings(2.0, min_step),
            short_steps: halvings(1.0, 1.0 / 16.0),
            base_lut: 4096,
            lut_resolutions: vec![64, 256, 1024],
            early_terminations: vec![1.0 / 510.0, 0.01],
        }
    }

    /// A few points, for tests: steps 1 … 1/8, one other table (64) and one threshold (0.01)
    /// at two steps each.
    pub fn quick() -> Self {
        Self {
            steps: halvings(1.0, 0.125),
            short_steps: vec![0.5, 0.25],
            base_lut: 4096,
            lut_resolutions: vec![64],
            early_terminations: vec![0.01],
        }
    }
}

/// Everything a study needs besides the scene.
#[derive(Debug, Clone, PartialEq)]
pub struct StudyOptions {
    /// Image width (overrides the scene's).
    pub width: u32,
    /// Image height.
    pub height: u32,
    /// Timed warm runs per point (the median is reported; at least 10 for a report).
    pub runs: usize,
    /// Untimed warm-up runs before them (the first includes pipeline creation and JIT).
    pub warmup: usize,
    /// Relative tolerance of the f64 reference.
    pub tolerance: f64,
    /// Also replay every point in f64 (the discretization/f32 split).
    pub replay: bool,
    /// Where reference images are cached (`None`: always recompute).
    pub cache_dir: Option<PathBuf>,
    /// The sweeps.
    pub sweep: SweepOptions,
}

impl StudyOptions {
    /// Report settings: 128×128, 10 runs after 1 warm-up, tolerance 1e-9, replays on, steps
    /// down to 1/128 voxel.
    pub fn full() -> Self {
        Self {
            width: 128,
            height: 128,
            runs: 10,
            warmup: 1,
            tolerance: 1e-9,
            replay: true,
            cache_dir: None,
            sweep: SweepOptions::full(1.0 / 128.0),
        }
    }

    /// Test settings: 24×24, 3 runs after 1 warm-up, [`SweepOptions::quick`].
    pub fn quick() -> Self {
        Self { width: 24, height: 24, runs: 3, sweep: SweepOptions::quick(), ..Self::full() }
    }

    /// Checks the options.
    pub fn validate(&self) -> Result<()> {
        let bad = |m: String| Err(Error::InvalidSettings(m));
        if self.runs == 0 {
            return bad("a study needs at least one timed run per point".into());
        }
        if self.width == 0 || self.height == 0 {
            return bad(format!("image size {}x{} has a zero side", self.width, self.height));
        }
        if !(self.tolerance.is_finite() && self.tolerance > 0.0) {
            return bad(format!("reference tolerance {} must be positive", self.tolerance));
        }
        let steps = self.sweep.steps.iter().chain(&self.sweep.short_steps);
        if let Some(s) = steps.clone().find(|s| !(s.is_finite() && **s > 0.0)) {
            return bad(format!("step {s} voxels must be positive"));
        }
        if self.sweep.steps.is_empty() {
            return bad("the main step sweep is empty".into());
        }
        Ok(())
    }
}

/// "hardware" or "manual".
pub fn filtering_name(f: Filtering) -> &'static str {
    match f {
        Filtering::Hardware => "hardware",
        Filtering::Manual => "manual",
    }
}

/// A threshold as a short label: `1/510` for half an 8-bit level, else the number.
pub fn threshold_label(eps: f64) -> String {
    if (eps * 510.0 - 1.0).abs() < 1e-9 {
        "1/510".into()
    } else {
        format!("{eps}")
    }
}

/// A step in voxels as a short label: `2`, `1`, `1/4`, or a decimal when not `1/2^k`.
pub fn step_label(step: f64) -> String {
    if step >= 1.0 && step.fract() == 0.0 {
        return format!("{step}");
    }
    let inv = 1.0 / step;
    if (inv - inv.round()).abs() < 1e-9 * inv {
        return format!("1/{}", inv.round());
    }
    format!("{step}")
}

/// The ray caster's sweeps on top of `base` (background and jitter are kept; step, table,
/// filtering and early termination are set per point).
pub fn raycast_sweeps(base: &RenderSettings, sweep: &SweepOptions) -> Vec<PlannedPoint> {
    let point = |setting: &str, step: f64, lut: u32, filtering: Filtering, eps: Option<f64>| PlannedPoint {
        method: Method::Raycast,
        setting: setting.to_string(),
        settings: RenderSettings {
            step: StepSize::Voxels(step),
            lut_resolution: lut,
            filtering,
            early_termination: eps,
            ..base.clone()
        },
    };
    let mut points = Vec::new();
    let lut = sweep.base_lut;
    for filtering in [Filtering::Hardware, Filtering::Manual] {
        let setting = format!("{}, LUT {lut}", filtering_name(filtering));
        points.extend(sweep.steps.iter().map(|&s| point(&setting, s, lut, filtering, None)));
    }
    for &n in sweep.lut_resolutions.iter().filter(|&&n| n != lut) {
        let setting = format!("manual, LUT {n}");
        points.extend(sweep.short_steps.iter().map(|&s| point(&setting, s, n, Filtering::Manual, None)));
    }
    for &eps in &sweep.early_terminations {
        let setting = format!("hardware, LUT {lut}, ε = {}", threshold_label(eps));
        points.extend(sweep.short_steps.iter().map(|&s| point(&setting, s, lut, Filtering::Hardware, Some(eps))));
    }
    points
}

/// The slice path's sweeps: empty on this branch.
///
/// SLICE PATH (5 of 5): object-aligned slices per voxel 1, 2, 4, 8, … (the slab spacing plays
/// the step's role, so each accumulator format is one polyline), accumulator RGBA32F / RGBA16F /
/// RGBA8 at K = 64, and K = 1, 8, 64, whole volume at RGBA32F (time only: K must not change the
/// image), each a `PlannedPoint { method: Method::Slice(settings), .. }` with
/// `settings.step = StepSize::Voxels(1 / slices_per_voxel)` so the step axis is shared.
pub fn slice_sweeps(_base: &RenderSettings, _sweep: &SweepOptions) -> Vec<PlannedPoint> {
    Vec::new()
}

/// Every point of a study: the ray caster's sweeps, then the slice path's.
pub fn plan(base: &RenderSettings, sweep: &SweepOptions) -> Vec<PlannedPoint> {
    let mut points = raycast_sweeps(base, sweep);
    points.extend(slice_sweeps(base, sweep));
    points
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn labels() {
        assert_eq!(step_label(2.0), "2");
        assert_eq!(step_label(1.0), "1");
        assert_eq!(step_label(0.125), "1/8");
        assert_eq!(step_label(0.3), "0.3");
        assert_eq!(threshold_label(1.0 / 510.0), "1/510");
        assert_eq!(threshold_label(0.01), "0.01");
    }

    #[test]
    fn sweeps() {
        assert_eq!(halvings(2.0, 0.25), vec![2.0, 1.0, 0.5, 0.25]);
        let quick = plan(&RenderSettings::default(), &SweepOptions::quick());
        // 2 × 4 main points, 2 table points, 2 threshold points.
        assert_eq!(quick.len(), 12);
        assert!(quick.iter().all(|p| p.method == Method::Raycast));
        let series: std::collections::BTreeSet<_> = quick.iter().map(|p| p.setting.clone()).collect();
        assert_eq!(series.len(), 4, "{series:?}");
        let full = plan(&RenderSettings::default(), &SweepOptions::full(1.0 / 128.0));
        assert_eq!(full.iter().filter(|p| p.setting == "manual, LUT 4096").count(), 9);
        assert!(StudyOptions::quick().validate().is_ok());
        let bad = StudyOptions { runs: 0, ..StudyOptions::quick() };
        assert!(bad.validate().is_err());
    }
}
