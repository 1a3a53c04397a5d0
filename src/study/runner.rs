//! Measuring the points of a plan: warm timed runs, errors against the ground truth, and the
//! f64 replay that splits each error into discretization and f32/sampler parts.

use std::collections::HashMap;
use std::sync::Arc;
use std::time::Instant;

use serde::Serialize;

use crate::error::{Error, Result};
use crate::reference::TfMode;
use crate::render::Renderer;
use crate::render::{AccumulatorFormat, RenderOutput, SceneResources, SliceGeometry};
use crate::scene::{Projection, Scene};
use crate::study::ground_truth::{ground_truth, GroundTruth};
use crate::study::method::{replay, Method, MethodParameters, PathParameters};
use crate::study::metrics::{non_dominated, observed_order, ErrorMetrics, Metric, Spread};
use crate::study::plan::{step_label, PlannedPoint, StudyOptions};
use crate::vk::GpuContext;

/// Timings of one point.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Timing {
    /// Timed runs.
    pub runs: usize,
    /// Untimed warm-up runs before them.
    pub warmup: usize,
    /// GPU time from timestamps, ms (`None` when the queue has no timestamps).
    pub gpu_ms: Option<Spread>,
    /// Host time per render (record, submit, wait, read back), ms.
    pub wall_ms: Spread,
}

impl Timing {
    /// The time the study ranks by: median GPU time, or median wall time without timestamps.
    pub fn time_ms(&self) -> f64 {
        self.gpu_ms.map_or(self.wall_ms.median, |s| s.median)
    }
}

/// The f64 replay of a point's discrete scheme, splitting its error.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ReplaySplit {
    /// Replay (same table as the GPU) against the reference: the discretization error (step
    /// and lookup table), without f32 or sampler error.
    pub discretization: ErrorMetrics,
    /// Replay with the exact transfer function against the reference: the step's error alone.
    pub exact_tf: ErrorMetrics,
    /// GPU against the replay: what f32 arithmetic and the sampler's fixed-point weights add.
    pub gpu_vs_replay: ErrorMetrics,
    /// Observed order of the discretization RMSE against the previous (coarser) point of the
    /// polyline.
    pub discretization_order: Option<f64>,
    /// Seconds the two replays took on the CPU.
    pub seconds: f64,
}

/// One measured point.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct StudyPoint {
    /// The path ("raycast").
    pub method: String,
    /// The polyline: every parameter but the step.
    pub setting: String,
    /// The point's label in plots: its step, or what its polyline sweeps (`K=8`).
    pub label: String,
    /// Step Δ in voxels (fraction of the smallest spacing); for slices, the slab thickness (for
    /// object-step slices, the step they follow along the forward ray).
    pub step_voxels: f64,
    /// Step in world units; for slices, the slab thickness along the slab normal.
    pub step_world: f64,
    /// Transfer-function table entries.
    pub lut_resolution: u32,
    /// "hardware" or "manual" trilinear.
    pub filtering: String,
    /// Early-termination threshold on T (`None`: off).
    pub early_termination: Option<f64>,
    /// Path-specific parameters (slices, pre-integration).
    #[serde(flatten)]
    pub path: PathParameters,
    /// Timings.
    pub timing: Timing,
    /// Samples taken per frame.
    pub samples: u64,
    /// Errors of the GPU image against the f64 reference.
    pub error: ErrorMetrics,
    /// Observed order of the RMSE against the previous (coarser) point of the polyline.
    pub order: Option<f64>,
    /// The replay split, when replays were asked for and the path has one.
    pub replay: Option<ReplaySplit>,
    /// Slices with an RGBA16F or RGBA8 accumulator: the image against the RGBA32F image of the
    /// same slabs (same geometry, order, step, table and filtering, measured in the same study),
    /// i.e. the accumulator's rounding alone, separated from the discretization.
    pub accumulator_error: Option<ErrorMetrics>,
}

impl StudyPoint {
    /// `method: setting`, the key of the point's polyline.
    pub fn series(&self) -> String {
        format!("{}: {}", self.method, self.setting)
    }

    /// `setting at Δ = 1/4` (or `setting at Δ = 1, K=8`), without the method.
    pub fn setting_and_label(&self) -> String {
        if self.labelled_by_step() {
            format!("{} at Δ = {}", self.setting, self.label)
        } else {
            format!("{} at Δ = {}, {}", self.setting, step_label(self.step_voxels), self.label)
        }
    }

    /// True when the point's label is its step (not a swept parameter like K).
    pub fn labelled_by_step(&self) -> bool {
        self.label == step_label(self.step_voxels)
    }
}

/// What was rendered.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SceneSummary {
    /// Scene name.
    pub name: String,
    /// Voxels per axis.
    pub dims: [u32; 3],
    /// Voxel type.
    pub voxel_type: String,
    /// World spacing.
    pub spacing: [f64; 3],
    /// Image width.
    pub width: u32,
    /// Image height.
    pub height: u32,
    /// "perspective" or "orthographic".
    pub projection: String,
    /// Transfer-function control points.
    pub tf_points: usize,
    /// Background.
    pub background: [f64; 3],
    /// Fraction of pixels whose reference alpha exceeds 1e-6.
    pub coverage: f64,
    /// Mean reference alpha over all pixels.
    pub mean_alpha: f64,
    /// Largest reference RGB value.
    pub max_value: f64,
}

/// The device the points were timed on.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct DeviceSummary {
    /// `deviceName`.
    pub name: String,
    /// Driver name and version.
    pub driver: String,
    /// `subTexelPrecisionBits`: the fixed-point precision of hardware filter weights.
    pub sub_texel_precision_bits: u32,
}

/// The ground truth's provenance.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ReferenceSummary {
    /// Relative tolerance of the integrator.
    pub tolerance: f64,
    /// Cache key (hex).
    pub key: String,
    /// Read from the cache.
    pub cached: bool,
    /// Seconds to compute or read it.
    pub seconds: f64,
}

/// The non-dominated front of one metric: indices into [`StudyReport::points`], fastest first.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Front {
    /// The error metric.
    pub metric: Metric,
    /// Points on the front.
    pub points: Vec<usize>,
}

/// Everything a study measured.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct StudyReport {
    /// The scene.
    pub scene: SceneSummary,
    /// The device.
    pub device: DeviceSummary,
    /// The ground truth.
    pub reference: ReferenceSummary,
    /// Every point, in plan order (polylines coarse to fine).
    pub points: Vec<StudyPoint>,
    /// The non-dominated front (time against error) per metric, over all points.
    pub fronts: Vec<Front>,
    /// Short generated observations (also in `summary.md`).
    pub observations: Vec<String>,
    /// Wall seconds the whole study took.
    pub seconds: f64,
    /// The reference image itself (not serialized; `write_report` saves it as `reference.png`).
    #[serde(skip)]
    pub reference_pixels: Vec<[f64; 4]>,
}

impl StudyReport {
    /// The distinct polylines (`method: setting`), in plan order.
    pub fn series(&self) -> Vec<String> {
        let mut out: Vec<String> = Vec::new();
        for p in &self.points {
            let s = p.series();
            if !out.contains(&s) {
                out.push(s);
            }
        }
        out
    }

    /// The points of one polyline, in plan order.
    pub fn series_points(&self, series: &str) -> Vec<&StudyPoint> {
        self.points.iter().filter(|p| p.series() == series).collect()
    }
}

fn scene_summary(scene: &Scene, options: &StudyOptions, reference: &GroundTruth) -> SceneSummary {
    let n = reference.pixels.len().max(1) as f64;
    SceneSummary {
        name: scene.name.clone(),
        dims: scene.volume.dims(),
        voxel_type: scene.volume.voxel_type().name().into(),
        spacing: scene.volume.spacing(),
        width: options.width,
        height: options.height,
        projection: match scene.camera.projection {
            Projection::Perspective { .. } => "perspective".into(),
            Projection::Orthographic { .. } => "orthographic".into(),
        },
        tf_points: scene.transfer_function.points().len(),
        background: scene.settings.background,
        coverage: reference.pixels.iter().filter(|p| p[3] > 1e-6).count() as f64 / n,
        mean_alpha: reference.pixels.iter().map(|p| p[3]).sum::<f64>() / n,
        max_value: reference.pixels.iter().flat_map(|p| p[..3].iter().copied()).fold(0.0, f64::max),
    }
}

/// Where a study is: `done` of `total` steps (the reference, each point's warm-up, each timed
/// render, each point's error evaluation), and what it is doing.
#[derive(Debug, Clone)]
pub struct StudyProgress {
    /// Steps finished.
    pub done: u64,
    /// Steps in all.
    pub total: u64,
    /// What is running now.
    pub stage: String,
}

/// Counts the steps and reports each change to the caller's callback.
struct ProgressTracker<'a> {
    done: u64,
    total: u64,
    stage: String,
    report: &'a mut dyn FnMut(&StudyProgress),
}

impl ProgressTracker<'_> {
    fn notify(&mut self) {
        (self.report)(&StudyProgress { done: self.done, total: self.total, stage: self.stage.clone() });
    }

    fn set_message(&mut self, stage: String) {
        self.stage = stage;
        self.notify();
    }

    fn inc(&mut self, n: u64) {
        self.done += n;
        self.notify();
    }
}

/// Runs `plan` on `scene` at the options' image size: the reference once (or from the cache);
/// `warmup` untimed renders of every point; `runs` rounds of one timed render of every point
/// (interleaved, so background load spreads evenly); then per point the errors of its last
/// render against the reference and (if asked)  the replays. `progress` is called whenever a step
/// finishes or a stage begins ([`StudyProgress`]: the reference, each point's warm-up, each
/// timed render and each error evaluation are steps).
pub fn run_study(
    ctx: &Arc<GpuContext>,
    scene: &Scene,
    plan: &[PlannedPoint],
    options: &StudyOptions,
    progress: &mut dyn FnMut(&StudyProgress),
) -> Result<StudyReport> {
    options.validate()?;
    if plan.is_empty() {
        return Err(Error::InvalidSettings("the study plan has no points".into()));
    }
    let start = Instant::now();
    let (w, h) = (options.width, options.height);
    let (volume, tf, camera) = (&scene.volume, &scene.transfer_function, &scene.camera);
    let background = scene.settings.background;
    if scene.settings.box_convention != crate::scene::BoxConvention::Cells {
        return Err(Error::InvalidSettings(
            "the study's f64 reference integrates over the voxels' cell box: render with box = \"cells\"".into(),
        ));
    }
    for p in plan {
        p.settings.validate(volume)?;
        if p.settings.background != background {
            return Err(Error::InvalidSettings(format!(
                "point `{}` has another background than the reference",
                p.setting
            )));
        }
    }
    // Reference, warm-up per point, timed runs per point and round, errors and replays per point.
    let mut progress = ProgressTracker {
        done: 0,
        total: 1 + (plan.len() * (options.runs + 2)) as u64,
        stage: String::new(),
        report: progress,
    };
    progress.set_message(format!("{}: f64 reference {w}x{h}", scene.name));
    let reference =
        ground_truth(volume, tf, camera, w, h, background, options.tolerance, options.cache_dir.as_deref())?;
    progress.inc(1);

    // One renderer for every point: its pipelines (by plan) and pre-integration tables (by
    // step and resolution) are built once and kept across the interleaved rounds.
    let mut renderer = Renderer::new(ctx)?;
    let mut resources: HashMap<u32, SceneResources> = HashMap::new();
    for p in plan {
        if let std::collections::hash_map::Entry::Vacant(e) = resources.entry(p.settings.lut_resolution) {
            e.insert(SceneResources::with_storage(ctx, volume, tf, p.settings.lut_resolution, &p.settings.storage())?);
        }
    }
    let resources_of = |p: &PlannedPoint| {
        resources.get(&p.settings.lut_resolution).ok_or_else(|| Error::Unsupported("scene resources".into()))
    };
    // Warm-up: builds every pipeline variant and runs each point untimed.
    progress.set_message(format!("{}: warm-up", scene.name));
    for p in plan {
        for _ in 0..options.warmup {
            renderer.render(&p.method, resources_of(p)?, camera, &p.settings, w, h)?;
        }
        progress.inc(1);
    }
    // Timed runs in rounds over all points, so that load from other processes (bursty on a
    // shared machine) spreads over every point alike instead of landing on a few.
    let mut gpu = vec![Vec::with_capacity(options.runs); plan.len()];
    let mut wall = vec![Vec::with_capacity(options.runs); plan.len()];
    let mut last = Vec::with_capacity(plan.len());
    let mut slice_plans = Vec::with_capacity(plan.len());
    for round in 0..options.runs {
        progress.set_message(format!("{}: timed round {}/{}", scene.name, round + 1, options.runs));
        for (i, p) in plan.iter().enumerate() {
            let out = renderer.render(&p.method, resources_of(p)?, camera, &p.settings, w, h)?;
            if let Some(ns) = out.gpu_ns {
                gpu[i].push(ns as f64 * 1e-6);
            }
            wall[i].push(out.wall.as_secs_f64() * 1e3);
            if round + 1 == options.runs {
                slice_plans.push(out.plan.slabs().copied());
                last.push(out);
            }
            progress.inc(1);
        }
    }
    let mut points = Vec::with_capacity(plan.len());
    let mut replays = ReplayCache::default();
    for (i, (p, out)) in plan.iter().zip(&last).enumerate() {
        let label = p.label.clone().unwrap_or_else(|| step_label(p.step_voxels()));
        progress.set_message(format!(
            "{}: errors and replays, {} {} at {label}",
            scene.name,
            p.method.name(),
            p.setting
        ));
        if !out.all_finite() {
            return Err(Error::InvalidSettings(format!(
                "{} {} at step {} gave non-finite pixels",
                p.method.name(),
                p.setting,
                p.step_voxels()
            )));
        }
        let wall_ms = Spread::of(&wall[i]).ok_or_else(|| Error::InvalidSettings("no timed run".into()))?;
        let timing = Timing {
            runs: options.runs,
            warmup: options.warmup,
            gpu_ms: (gpu[i].len() == wall[i].len()).then(|| Spread::of(&gpu[i])).flatten(),
            wall_ms,
        };
        let error = ErrorMetrics::compare(&out.pixels, &reference.pixels);
        let split = if options.replay {
            let t0 = Instant::now();
            let table = replays.get(p, volume, tf, camera, w, h, TfMode::LookupTable)?;
            let exact = replays.get(p, volume, tf, camera, w, h, TfMode::Exact)?;
            match (table, exact) {
                (Some(table), Some(exact)) => Some(ReplaySplit {
                    discretization: ErrorMetrics::compare(&table, &reference.pixels),
                    exact_tf: ErrorMetrics::compare(&exact, &reference.pixels),
                    gpu_vs_replay: ErrorMetrics::compare(&out.pixels, &table),
                    discretization_order: None,
                    seconds: t0.elapsed().as_secs_f64(),
                }),
                _ => None,
            }
        } else {
            None
        };
        // Slices: the step is the plan's slab thickness (spacing / r along the slicing axis for
        // object-aligned slabs, which is not 1/r voxel of the smallest spacing when the volume is
        // anisotropic). Object-step slabs are spaced by the step along the forward ray (their
        // thickness along the normal is step · |cos θ|), so their step is the settings' step,
        // the same Δ as the ray caster's they are compared with.
        let slice_plan = slice_plans.get(i).copied().flatten();
        let at_step = matches!(&p.method, Method::Slices(s) if s.geometry == SliceGeometry::ObjectAlignedAtStep);
        let (step_voxels, step_world) = match &slice_plan {
            Some(sp) if !at_step => (sp.thickness / volume.min_spacing(), sp.thickness),
            _ => (p.step_voxels(), p.settings.world_step(volume)),
        };
        let mut path = p.method.parameters(&p.settings);
        if let Some(sp) = &slice_plan {
            path.slices = Some(sp.slices);
            path.dispatches = Some(sp.dispatches);
        }
        let label = p.label.clone().unwrap_or_else(|| step_label(step_voxels));
        points.push(StudyPoint {
            method: p.method.name().into(),
            setting: p.setting.clone(),
            label,
            step_voxels,
            step_world,
            lut_resolution: p.settings.lut_resolution,
            filtering: p.settings.filtering.name().into(),
            early_termination: p.settings.early_termination,
            path,
            timing,
            samples: out.samples,
            error,
            order: None,
            replay: split,
            accumulator_error: accumulator_error(plan, &last, i),
        });
        progress.inc(1);
    }
    fill_orders(&mut points);
    let fronts = Metric::ALL
        .iter()
        .map(|&metric| {
            let coords: Vec<(usize, f64, f64)> = points
                .iter()
                .enumerate()
                .filter_map(|(i, p)| p.error.get(metric).map(|e| (i, p.timing.time_ms(), e)))
                .collect();
            Front { metric, points: non_dominated(&coords) }
        })
        .collect();
    let info = ctx.device_info();
    let mut report = StudyReport {
        scene: scene_summary(scene, options, &reference),
        device: DeviceSummary {
            name: info.name.clone(),
            driver: info.driver.clone(),
            sub_texel_precision_bits: info.limits.sub_texel_precision_bits,
        },
        reference: ReferenceSummary {
            tolerance: options.tolerance,
            key: format!("{:016x}", reference.key),
            cached: reference.cached,
            seconds: reference.seconds,
        },
        points,
        fronts,
        observations: Vec::new(),
        seconds: 0.0,
        reference_pixels: reference.pixels,
    };
    report.observations = crate::study::report::observations(&report);
    report.seconds = start.elapsed().as_secs_f64();
    Ok(report)
}

/// The image of slice point `i` against the RGBA32F image of the same slabs, when `i` has a
/// low-precision accumulator and the plan has such a companion (K does not change an RGBA32F
/// image, so any K will do).
fn accumulator_error(plan: &[PlannedPoint], outputs: &[RenderOutput], i: usize) -> Option<ErrorMetrics> {
    let Method::Slices(s) = &plan[i].method else { return None };
    if s.accumulator == AccumulatorFormat::Rgba32F {
        return None;
    }
    let j = plan.iter().position(|q| match &q.method {
        Method::Slices(t) => {
            t.accumulator == AccumulatorFormat::Rgba32F
                && t.geometry == s.geometry
                && t.order == s.order
                && q.settings == plan[i].settings
        }
        Method::RayCast => false,
    })?;
    let reference: Vec<[f64; 4]> = outputs.get(j)?.pixels.iter().map(|p| p.map(f64::from)).collect();
    Some(ErrorMetrics::compare(&outputs.get(i)?.pixels, &reference))
}

/// What a replay depends on: the method with its own settings, world step, early termination, jitter,
/// pre-integration, and the table's resolution (`None` for the exact transfer function).
/// Hardware and manual trilinear share a replay (it has no sampler), and every table shares the
/// exact-TF one.
type ReplayKey = (String, u64, Option<u64>, Option<u32>, Option<u32>, Option<u32>);

/// Replays computed so far in one study, by [`ReplayKey`].
#[derive(Default)]
struct ReplayCache {
    images: HashMap<ReplayKey, Option<Arc<Vec<[f64; 4]>>>>,
}

impl ReplayCache {
    /// The replay of `p` in `tf_mode`, computed on first use.
    #[allow(clippy::too_many_arguments)]
    fn get(
        &mut self,
        p: &PlannedPoint,
        volume: &crate::scene::Volume,
        tf: &crate::scene::TransferFunction,
        camera: &crate::scene::Camera,
        w: u32,
        h: u32,
        tf_mode: TfMode,
    ) -> Result<Option<Arc<Vec<[f64; 4]>>>> {
        let s = &p.settings;
        let key = (
            format!("{:?}", p.method),
            s.world_step(volume).to_bits(),
            s.early_termination.map(f64::to_bits),
            s.jitter_seed,
            s.preintegration.map(|q| q.resolution),
            (tf_mode == TfMode::LookupTable).then_some(s.lut_resolution),
        );
        if let Some(hit) = self.images.get(&key) {
            return Ok(hit.clone());
        }
        let image = replay(&p.method, volume, tf, camera, s, w, h, tf_mode)?.map(Arc::new);
        self.images.insert(key, image.clone());
        Ok(image)
    }
}

/// Observed orders along each polyline: each point against the previous point of its polyline.
fn fill_orders(points: &mut [StudyPoint]) {
    let mut previous: HashMap<String, usize> = HashMap::new();
    for i in 0..points.len() {
        let key = points[i].series();
        if let Some(&j) = previous.get(&key) {
            let (a, b) = (&points[j], &points[i]);
            let order = observed_order(a.step_voxels, a.error.rmse, b.step_voxels, b.error.rmse);
            let d_order = match (&a.replay, &b.replay) {
                (Some(ra), Some(rb)) => {
                    observed_order(a.step_voxels, ra.discretization.rmse, b.step_voxels, rb.discretization.rmse)
                }
                _ => None,
            };
            points[i].order = order;
            if let Some(r) = &mut points[i].replay {
                r.discretization_order = d_order;
            }
        }
        previous.insert(key, i);
    }
}
