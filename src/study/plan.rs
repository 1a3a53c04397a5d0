//! What a study measures: the list of points, grouped into polylines by setting.

use std::path::PathBuf;

use crate::error::{Error, Result};
use crate::render::slice::MAX_SLICES_PER_VOXEL;
use crate::render::{AccumulatorFormat, SliceGeometry, SliceOrder, SliceSettings};
use crate::scene::{Filtering, Preintegration, RenderSettings, StepSize};
use crate::study::method::{accumulator_name, k_label, Method};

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
    /// The point's label in plots and tables when it is not its step (the K sweep labels its
    /// points `K = 8`); `None`: the step.
    pub label: Option<String>,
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
    /// Pre-integrated ray casting (hardware trilinear, base table): one polyline per entry.
    pub preintegration: Vec<PreintegrationSweep>,
    /// Object-aligned slices per voxel of the slice path's main polyline (RGBA32F, K =
    /// `slice_k`) and of the accumulator polylines, coarse to fine.
    pub slices_per_voxel: Vec<u32>,
    /// Steps Δ in voxels of the object-step polylines (RGBA32F, K = `slice_k`, hardware
    /// trilinear, and manual down to 1/`slice_manual`): object-aligned slabs spaced so that the
    /// forward ray crosses one per Δ, the slice path's counterpart of the ray caster at the same Δ.
    pub object_steps: Vec<f64>,
    /// Slices per dispatch of every slice polyline but the K sweep and the accumulators'.
    pub slice_k: u32,
    /// The main slice polyline also with manual trilinear, up to this many slices per voxel,
    /// and the object-step one at steps down to 1/this (on integer volumes the hardware
    /// filter's fixed-point weights floor the error of both paths); `None`: no manual polylines.
    pub slice_manual: Option<u32>,
    /// Low-precision accumulators with their K, each a polyline over the `slices_per_voxel` up
    /// to `accumulator_max_slices_per_voxel` (RGBA32F at `slice_k` is the main polyline). An
    /// accumulator is rounded only when a dispatch stores it, so K = 1 is the classical
    /// per-slice rounding of NUMERICS.md, and at K ≥ the slab count the format does not matter.
    pub accumulators: Vec<(AccumulatorFormat, u32)>,
    /// Largest slices per voxel of the accumulator polylines (K = 1 costs a dispatch per slab).
    pub accumulator_max_slices_per_voxel: u32,
    /// Slab spacings in voxels of the view-aligned polyline (RGBA32F, K = `slice_k`).
    pub view_steps: Vec<f64>,
    /// Slices per dispatch of the K sweep (object-aligned, RGBA32F): K must not change the image,
    /// only the time.
    pub dispatch_sizes: Vec<u32>,
    /// Slices per voxel of the K sweep.
    pub k_sweep_slices_per_voxel: u32,
}

/// One pre-integrated polyline: a table resolution and its steps.
#[derive(Debug, Clone, PartialEq)]
pub struct PreintegrationSweep {
    /// Table entries per axis.
    pub resolution: u32,
    /// Steps in voxels (one table per step: 1024² entries take seconds to build on lavapipe).
    pub steps: Vec<f64>,
}

impl PreintegrationSweep {
    /// Table resolutions up to 256 at steps 2 … 1/16 voxel; larger ones, whose tables take
    /// seconds each to build on lavapipe (1024²: ~6 s), at steps 1 and 1/4 only.
    pub fn for_resolutions(resolutions: &[u32]) -> Vec<Self> {
        resolutions
            .iter()
            .map(|&resolution| Self {
                resolution,
                steps: if resolution <= 256 { halvings(2.0, 1.0 / 16.0) } else { vec![1.0, 0.25] },
            })
            .collect()
    }
}

/// `1, 2, 4, …` up to `max` (at least `[1]`).
pub fn doublings(max: u32) -> Vec<u32> {
    let mut out = vec![1u32];
    while let Some(&last) = out.last() {
        match last.checked_mul(2) {
            Some(next) if next <= max => out.push(next),
            _ => break,
        }
    }
    out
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
    /// The report sweeps. Ray caster: steps 2 … `min_step` voxels for the main polylines, 1 …
    /// 1/16 for the others, tables of 64, 256 and 1024 entries besides 4096, ε = 1/510 and 0.01,
    /// pre-integration with 256² entries at steps 2 … 1/16. Slices: object-aligned 1, 2, 4, …
    /// `1/min_step` slices per voxel with RGBA32F at the default K (1024; manual trilinear up to
    /// 16), object-step slabs at the main steps 2 … `min_step` (manual trilinear down to 1/16),
    /// RGBA16F and RGBA8 at K = 1 and RGBA8 at K = 64 up to 4 per voxel, view-aligned at 1 …
    /// 1/16 voxel, and K = 1, 8, 64, all at one slice per voxel.
    pub fn full(min_step: f64) -> Self {
        Self {
            steps: halvings(2.0, min_step),
            short_steps: halvings(1.0, 1.0 / 16.0),
            base_lut: 4096,
            lut_resolutions: vec![64, 256, 1024],
            early_terminations: vec![1.0 / 510.0, 0.01],
            preintegration: PreintegrationSweep::for_resolutions(&[256]),
            slices_per_voxel: doublings((1.0 / min_step).round().clamp(1.0, MAX_SLICES_PER_VOXEL as f64) as u32),
            object_steps: halvings(2.0, min_step),
            slice_k: SliceSettings::DEFAULT_SLICES_PER_DISPATCH,
            slice_manual: Some(16),
            accumulators: vec![
                (AccumulatorFormat::Rgba16F, 1),
                (AccumulatorFormat::Rgba8, 1),
                (AccumulatorFormat::Rgba8, 64),
            ],
            accumulator_max_slices_per_voxel: 4,
            view_steps: halvings(1.0, 1.0 / 16.0),
            dispatch_sizes: vec![1, 8, 64, SliceSettings::WHOLE_VOLUME],
            k_sweep_slices_per_voxel: 1,
        }
    }

    /// A few points, for tests: steps 1 … 1/8, one other table (64) and one threshold (0.01)
    /// at two steps each, pre-integration (256²) at two steps; slices: 1 and 2 per voxel with
    /// RGBA32F (the default K) and RGBA8 (K = 1), object-step at 1 and 1/2 voxel, view-aligned at
    /// 1/2 voxel, K = 1 and all.
    pub fn quick() -> Self {
        Self {
            steps: halvings(1.0, 0.125),
            short_steps: vec![0.5, 0.25],
            base_lut: 4096,
            lut_resolutions: vec![64],
            early_terminations: vec![0.01],
            preintegration: vec![PreintegrationSweep { resolution: 256, steps: vec![1.0, 0.5] }],
            slices_per_voxel: vec![1, 2],
            object_steps: vec![1.0, 0.5],
            slice_k: SliceSettings::DEFAULT_SLICES_PER_DISPATCH,
            slice_manual: None,
            accumulators: vec![(AccumulatorFormat::Rgba8, 1)],
            accumulator_max_slices_per_voxel: 2,
            view_steps: vec![0.5],
            dispatch_sizes: vec![1, SliceSettings::WHOLE_VOLUME],
            k_sweep_slices_per_voxel: 1,
        }
    }

    /// Drops every polyline but the main ones (ray caster: hardware and manual trilinear at the
    /// base table; slices: object-aligned RGBA32F, hardware and (`slice_manual`) manual
    /// trilinear, and object-step).
    pub fn main_only(&mut self) {
        self.lut_resolutions.clear();
        self.early_terminations.clear();
        self.preintegration.clear();
        self.accumulators.clear();
        self.view_steps.clear();
        self.dispatch_sizes.clear();
    }

    /// Drops the steps finer than `min_step` from the secondary polylines (tables, thresholds,
    /// pre-integration, view-aligned slices), so none goes below the main ones.
    pub fn limit_to(&mut self, min_step: f64) {
        let keep = |s: &f64| *s >= min_step * (1.0 - 1e-9);
        self.short_steps.retain(keep);
        self.object_steps.retain(keep);
        self.view_steps.retain(keep);
        for p in &mut self.preintegration {
            p.steps.retain(keep);
        }
        self.preintegration.retain(|p| !p.steps.is_empty());
    }

    /// Drops every slice polyline.
    pub fn without_slices(&mut self) {
        self.slices_per_voxel.clear();
        self.object_steps.clear();
        self.accumulators.clear();
        self.view_steps.clear();
        self.dispatch_sizes.clear();
    }

    /// Drops every ray-caster polyline.
    pub fn without_raycast(&mut self) {
        self.steps.clear();
        self.lut_resolutions.clear();
        self.early_terminations.clear();
        self.preintegration.clear();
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
        let sweep = &self.sweep;
        let mut steps = sweep
            .steps
            .iter()
            .chain(&sweep.short_steps)
            .chain(&sweep.object_steps)
            .chain(&sweep.view_steps)
            .chain(sweep.preintegration.iter().flat_map(|p| &p.steps));
        if let Some(s) = steps.find(|s| !(s.is_finite() && **s > 0.0)) {
            return bad(format!("step {s} voxels must be positive"));
        }
        if sweep.steps.is_empty()
            && sweep.slices_per_voxel.is_empty()
            && sweep.object_steps.is_empty()
            && sweep.view_steps.is_empty()
        {
            return bad("both main sweeps (ray-caster steps, slices per voxel or object steps) are empty".into());
        }
        let k_values = std::iter::once(&sweep.slice_k).chain(&sweep.dispatch_sizes);
        let r_values = sweep.slices_per_voxel.iter().chain(std::iter::once(&sweep.k_sweep_slices_per_voxel));
        if k_values.chain(r_values).any(|&n| n == 0) {
            return bad("slices per dispatch and slices per voxel must be at least 1".into());
        }
        if let Some(p) = sweep.preintegration.iter().find(|p| !(2..=4096).contains(&p.resolution)) {
            return bad(format!("pre-integration resolution {} is not in [2, 4096]", p.resolution));
        }
        Ok(())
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
    // Three significant digits at most (slab thicknesses of anisotropic volumes are not
    // dyadic), trailing zeros dropped.
    let digits = (2 - step.abs().log10().floor() as i32).clamp(0, 12) as usize;
    let text = format!("{step:.digits$}");
    if text.contains('.') {
        text.trim_end_matches('0').trim_end_matches('.').to_string()
    } else {
        text
    }
}

/// The ray caster's sweeps on top of `base` (background and jitter are kept; step, table,
/// filtering and early termination are set per point).
pub fn raycast_sweeps(base: &RenderSettings, sweep: &SweepOptions) -> Vec<PlannedPoint> {
    let point = |setting: &str, step: f64, lut: u32, filtering: Filtering, eps: Option<f64>| PlannedPoint {
        method: Method::RayCast,
        setting: setting.to_string(),
        settings: RenderSettings {
            step: StepSize::Voxels(step),
            lut_resolution: lut,
            filtering,
            early_termination: eps,
            preintegration: None,
            ..base.clone()
        },
        label: None,
    };
    let mut points = Vec::new();
    let lut = sweep.base_lut;
    for filtering in [Filtering::Hardware, Filtering::Manual] {
        let setting = format!("{}, LUT {lut}", filtering.name());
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
    for p in &sweep.preintegration {
        let setting = format!("hardware, LUT {lut}, pre-integrated {0}×{0}", p.resolution);
        points.extend(p.steps.iter().map(|&s| {
            let mut point = point(&setting, s, lut, Filtering::Hardware, None);
            point.settings.preintegration = Some(Preintegration { resolution: p.resolution });
            point
        }));
    }
    points
}

/// The accumulator format as the reports spell it: "RGBA32F", "RGBA16F", "RGBA8".
pub fn accumulator_label(format: AccumulatorFormat) -> String {
    accumulator_name(format).to_uppercase()
}

/// The slice path's sweeps on top of `base` (hardware trilinear unless said otherwise, the base
/// table, front to back, no early termination, background kept):
///
/// - object-aligned, `slices_per_voxel` r = 1, 2, 4, … with RGBA32F at K = `slice_k`, then each
///   low-precision accumulator at its K (up to `accumulator_max_slices_per_voxel`): the slab
///   spacing plays the step's role, `settings.step = Voxels(1 / r)` (the runner replaces it by
///   the plan's slab thickness, which differs for anisotropic volumes);
/// - the same RGBA32F polyline with manual trilinear, up to `slice_manual` slices per voxel;
/// - object-step at `object_steps`, RGBA32F: the slab spacing along the forward ray is
///   `settings.step`, as the ray caster's step (the report labels these points by it); also
///   with manual trilinear at the steps of at least 1/`slice_manual` voxel;
/// - view-aligned at `view_steps` (the slab spacing is `settings.step`), RGBA32F;
/// - K = `dispatch_sizes` at `k_sweep_slices_per_voxel`, RGBA32F: one polyline at one step whose
///   points are labelled by K (time only: K must not change the image).
pub fn slice_sweeps(base: &RenderSettings, sweep: &SweepOptions) -> Vec<PlannedPoint> {
    let filtered = |step: f64, filtering: Filtering| RenderSettings {
        step: StepSize::Voxels(step),
        lut_resolution: sweep.base_lut,
        filtering,
        early_termination: None,
        preintegration: None,
        ..base.clone()
    };
    let settings = |step: f64| filtered(step, Filtering::Hardware);
    let slicing = |geometry: SliceGeometry, accumulator: AccumulatorFormat, k: u32| SliceSettings {
        geometry,
        order: SliceOrder::FrontToBack,
        slices_per_dispatch: k,
        accumulator,
    };
    let object = |r: u32| SliceGeometry::ObjectAligned { slices_per_voxel: r };
    let k = sweep.slice_k;
    let mut points = Vec::new();
    let main = std::iter::once((AccumulatorFormat::Rgba32F, k, u32::MAX));
    let low = sweep.accumulators.iter().map(|&(format, k)| (format, k, sweep.accumulator_max_slices_per_voxel));
    for (format, k, max_r) in main.chain(low) {
        let setting = format!("object-aligned, {}, K {}", accumulator_label(format), k_label(k));
        points.extend(sweep.slices_per_voxel.iter().filter(|&&r| r <= max_r).map(|&r| PlannedPoint {
            method: Method::Slices(slicing(object(r), format, k)),
            setting: setting.clone(),
            settings: settings(1.0 / r as f64),
            label: None,
        }));
    }
    if let Some(max_r) = sweep.slice_manual {
        let setting = format!("object-aligned, RGBA32F, K {}, manual", k_label(k));
        points.extend(sweep.slices_per_voxel.iter().filter(|&&r| r <= max_r).map(|&r| PlannedPoint {
            method: Method::Slices(slicing(object(r), AccumulatorFormat::Rgba32F, k)),
            setting: setting.clone(),
            settings: filtered(1.0 / r as f64, Filtering::Manual),
            label: None,
        }));
    }
    // RGBA32F polylines whose points are steps Δ (object-step slabs spaced Δ along the forward
    // ray, view-aligned slabs Δ apart).
    let at_steps = |geometry: SliceGeometry, name: &str, steps: Vec<f64>, filtering: Filtering| {
        let manual = if filtering == Filtering::Manual { ", manual" } else { "" };
        let setting = format!("{name}, RGBA32F, K {}{manual}", k_label(k));
        steps.into_iter().map(move |s| PlannedPoint {
            method: Method::Slices(slicing(geometry, AccumulatorFormat::Rgba32F, k)),
            setting: setting.clone(),
            settings: filtered(s, filtering),
            label: None,
        })
    };
    let object_step = SliceGeometry::ObjectAlignedAtStep;
    points.extend(at_steps(object_step, "object-step", sweep.object_steps.clone(), Filtering::Hardware));
    if let Some(max_r) = sweep.slice_manual {
        let coarse_enough: Vec<f64> =
            sweep.object_steps.iter().copied().filter(|s| s * max_r as f64 >= 1.0 - 1e-9).collect();
        points.extend(at_steps(object_step, "object-step", coarse_enough, Filtering::Manual));
    }
    points.extend(at_steps(SliceGeometry::ViewAligned, "view-aligned", sweep.view_steps.clone(), Filtering::Hardware));
    let r = sweep.k_sweep_slices_per_voxel;
    let setting = format!("object-aligned, RGBA32F, K sweep at {r} per voxel");
    points.extend(sweep.dispatch_sizes.iter().map(|&k| PlannedPoint {
        method: Method::Slices(slicing(object(r), AccumulatorFormat::Rgba32F, k)),
        setting: setting.clone(),
        settings: settings(1.0 / r as f64),
        label: Some(format!("K={}", k_label(k))),
    }));
    points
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
        assert_eq!(step_label(5.0 / 0.5703125), "8.77");
        assert_eq!(step_label(5.0 / 0.5703125 / 16.0), "0.548");
        assert_eq!(threshold_label(1.0 / 510.0), "1/510");
        assert_eq!(threshold_label(0.01), "0.01");
    }

    #[test]
    fn sweeps() {
        assert_eq!(halvings(2.0, 0.25), vec![2.0, 1.0, 0.5, 0.25]);
        assert_eq!(doublings(16), vec![1, 2, 4, 8, 16]);
        assert_eq!(doublings(0), vec![1]);
        let quick = plan(&RenderSettings::default(), &SweepOptions::quick());
        // Ray caster: 2 × 4 main points, 2 table, 2 threshold, 2 pre-integrated points.
        // Slices: 2 RGBA32F, 2 RGBA8, 2 object-step, 1 view-aligned, 2 K points.
        assert_eq!(quick.len(), 23);
        assert_eq!(quick.iter().filter(|p| p.method == Method::RayCast).count(), 14);
        let series: std::collections::BTreeSet<_> =
            quick.iter().map(|p| format!("{}: {}", p.method.name(), p.setting)).collect();
        assert_eq!(series.len(), 10, "{series:?}");
        assert!(series.contains("slice: object-aligned, RGBA32F, K 1024"), "{series:?}");
        assert!(series.contains("slice: object-step, RGBA32F, K 1024"), "{series:?}");
        let k_sweep: Vec<_> = quick.iter().filter(|p| p.label.is_some()).collect();
        assert_eq!(k_sweep.len(), 2);
        assert_eq!(k_sweep[1].label.as_deref(), Some("K=all"));
        assert!(quick.iter().filter(|p| p.method != Method::RayCast).all(|p| p.settings.early_termination.is_none()));
        let full = plan(&RenderSettings::default(), &SweepOptions::full(1.0 / 128.0));
        assert_eq!(full.iter().filter(|p| p.setting == "manual, LUT 4096").count(), 9);
        // Slices follow the ray caster's finest step: 1 … 128 per voxel, manual up to 16.
        assert_eq!(full.iter().filter(|p| p.setting == "object-aligned, RGBA32F, K 1024").count(), 8);
        let manual = full.iter().filter(|p| p.setting == "object-aligned, RGBA32F, K 1024, manual");
        assert!(manual.clone().count() == 5 && manual.clone().all(|p| p.settings.filtering == Filtering::Manual));
        assert_eq!(full.iter().filter(|p| p.setting == "object-aligned, RGBA8, K 1").count(), 3);
        // Object-step slabs at the ray caster's main steps, labelled by them.
        let object_step: Vec<f64> =
            full.iter().filter(|p| p.setting == "object-step, RGBA32F, K 1024").map(|p| p.step_voxels()).collect();
        assert_eq!(object_step, halvings(2.0, 1.0 / 128.0));
        let manual_step = full.iter().filter(|p| p.setting == "object-step, RGBA32F, K 1024, manual");
        assert!(manual_step.clone().all(|p| p.settings.filtering == Filtering::Manual));
        assert_eq!(manual_step.map(|p| p.step_voxels()).collect::<Vec<_>>(), halvings(2.0, 1.0 / 16.0));
        assert_eq!(full.iter().filter(|p| p.settings.preintegration.is_some()).count(), 6);
        assert_eq!(PreintegrationSweep::for_resolutions(&[256, 1024])[1].steps, vec![1.0, 0.25]);
        let mut limited = SweepOptions::full(0.125);
        limited.limit_to(0.125);
        assert_eq!(limited.short_steps, vec![1.0, 0.5, 0.25, 0.125]);
        assert_eq!(limited.slices_per_voxel, vec![1, 2, 4, 8]);
        assert_eq!(limited.preintegration[0].steps.last(), Some(&0.125));
        let mut main = SweepOptions::quick();
        main.main_only();
        assert_eq!(plan(&RenderSettings::default(), &main).len(), 12);
        main.without_slices();
        assert_eq!(plan(&RenderSettings::default(), &main).len(), 8);
        assert!(StudyOptions::quick().validate().is_ok());
        let bad = StudyOptions { runs: 0, ..StudyOptions::quick() };
        assert!(bad.validate().is_err());
        let mut empty = StudyOptions::quick();
        empty.sweep.without_raycast();
        empty.sweep.without_slices();
        assert!(empty.validate().is_err());
    }
}
