//! Running cases on the GPU paths and measuring them.

use std::sync::Arc;
use std::time::Instant;

use crate::error::Result;
use crate::render::{RenderOutput, Renderer, SceneResources};
use crate::stress::expected::{expected_image, ExpectedImage};
use crate::stress::{
    cases, Case, CaseKind, CaseResult, Expected, MatrixOptions, PathResult, PathSpec, RenderCase, RenderPath, Report,
};
use crate::vk::GpuContext;

/// Slack of the range check on colour, relative to `max colour + bg`: f32 rounding of the
/// colour sum (a few ulps).
const RANGE_SLACK: f64 = 1e-6;

/// The renderer of the matrix, created once (its pipelines serve every case).
struct Renderers {
    renderer: Renderer,
}

impl Renderers {
    fn new(ctx: &Arc<GpuContext>) -> Result<Self> {
        Ok(Self { renderer: Renderer::new(ctx)? })
    }

    fn render(&mut self, resources: &SceneResources, case: &RenderCase, path: &RenderPath) -> Result<RenderOutput> {
        let (update, path) = match path {
            RenderPath::RayCast(update) => (*update, crate::render::RenderPath::RayCast),
            RenderPath::Slice(slicing) => (Default::default(), crate::render::RenderPath::Slices(*slicing)),
        };
        self.renderer.set_transmittance_update(update);
        let out = self.renderer.render(&path, resources, &case.camera, &case.settings, case.width, case.height);
        self.renderer.set_transmittance_update(Default::default());
        out
    }
}

/// Runs the whole matrix on `ctx`. `progress(i, n, name)` is called before each case.
pub fn run_matrix(
    ctx: &Arc<GpuContext>,
    options: &MatrixOptions,
    mut progress: impl FnMut(usize, usize, &str),
) -> Result<Report> {
    let start = Instant::now();
    let list = cases(options)?;
    let mut renderers = Renderers::new(ctx)?;
    let mut results = Vec::with_capacity(list.len());
    for (i, case) in list.iter().enumerate() {
        progress(i, list.len(), &case.name);
        results.push(run_with(ctx, &mut renderers, case));
    }
    let info = ctx.device_info();
    Ok(Report {
        device: format!("{} ({})", info.name, info.type_name()),
        max_image_dimension_3d: options.max_image_dimension_3d,
        reduced: options.reduced,
        cases: results,
        seconds: start.elapsed().as_secs_f64(),
        validation: ctx
            .validation_enabled()
            .then(|| (ctx.validation_report().errors(), ctx.validation_report().warnings())),
    })
}

/// Runs one case on every path it lists.
pub fn run_case(ctx: &Arc<GpuContext>, case: &Case) -> Result<CaseResult> {
    let mut renderers = Renderers::new(ctx)?;
    Ok(run_with(ctx, &mut renderers, case))
}

fn empty_result(path: String, counted: bool, pass: bool, note: String) -> PathResult {
    PathResult {
        path,
        counted,
        max_error: None,
        mean_signed_error: None,
        max_relative_transmittance_error: None,
        bound_at_worst: None,
        worst_ratio: None,
        max_spread: None,
        finite: true,
        in_range: true,
        samples: 0,
        wall_ms: 0.0,
        pass,
        note,
    }
}

fn run_with(ctx: &Arc<GpuContext>, renderers: &mut Renderers, case: &Case) -> CaseResult {
    let mut result = CaseResult {
        name: case.name.clone(),
        group: case.group,
        description: case.description.clone(),
        expected: String::new(),
        bound: None,
        image: String::new(),
        paths: Vec::new(),
        scheme: Vec::new(),
    };
    match &case.kind {
        CaseKind::Refusal { outcome, contains } => {
            result.expected = "refusal at load".into();
            let (pass, note) = match outcome {
                Ok(name) => (false, format!("volume `{name}` was accepted")),
                Err(message) => (contains.iter().all(|s| message.contains(s.as_str())), message.clone()),
            };
            result.paths.push(empty_result("load".into(), true, pass, note));
        }
        CaseKind::Scheme(rows) => {
            result.expected = "exact slab (f64)".into();
            result.scheme = rows.clone();
            let exponential = rows.iter().map(|r| r.exponential_error()).fold(0.0, f64::max);
            let euler = rows.iter().map(|r| r.euler_error()).fold(0.0, f64::max);
            let unstable = rows.iter().filter(|r| r.euler_unstable()).count();
            let mut exp_result = empty_result(
                "exponential (CPU)".into(),
                true,
                exponential < 1e-12,
                "α = −expm1(−σΔ), T from the index".into(),
            );
            exp_result.max_error = Some(exponential);
            let mut euler_result = empty_result(
                "Euler (CPU)".into(),
                false,
                false,
                format!("α = σΔ: outside [0, 1] in {unstable} of {} rows", rows.len()),
            );
            euler_result.max_error = Some(euler);
            euler_result.in_range = unstable == 0;
            result.paths.push(exp_result);
            result.paths.push(euler_result);
        }
        CaseKind::Render(render) => {
            result.expected = render.expected.name().into();
            result.bound = Some(render.bound.clone());
            result.image = format!("{}x{}", render.width, render.height);
            let expected = match &render.expected {
                Expected::Refused { .. } => None,
                _ => Some(expected_image(render)),
            };
            let resources =
                SceneResources::new(ctx, &render.volume, &render.transfer_function, render.settings.lut_resolution);
            for spec in &render.paths {
                result.paths.push(run_path(renderers, render, spec, resources.as_ref(), expected.as_ref()));
            }
        }
    }
    result
}

fn run_path(
    renderers: &mut Renderers,
    case: &RenderCase,
    spec: &PathSpec,
    resources: std::result::Result<&SceneResources, &crate::Error>,
    expected: Option<&Result<ExpectedImage>>,
) -> PathResult {
    let label = spec.path.label();
    let start = Instant::now();
    let output = resources
        .map_err(|e| e.to_string())
        .and_then(|r| renderers.render(r, case, &spec.path).map_err(|e| e.to_string()));
    let wall_ms = start.elapsed().as_secs_f64() * 1e3;
    let refusal = match (&spec.refusal, &case.expected) {
        (Some(contains), _) | (None, Expected::Refused { contains }) => Some(contains),
        _ => None,
    };
    if let Some(contains) = refusal {
        return match output {
            Ok(_) => empty_result(label, spec.counted, false, "rendered instead of refusing".into()),
            Err(message) => {
                let pass = contains.iter().all(|s| message.contains(s.as_str()));
                empty_result(label, spec.counted, pass, format!("refused: {message}"))
            }
        };
    }
    let output = match output {
        Ok(o) => o,
        Err(message) => return empty_result(label, spec.counted, false, format!("render failed: {message}")),
    };
    let expected = match expected {
        Some(Ok(e)) => e,
        Some(Err(e)) => return empty_result(label, spec.counted, false, format!("no expected image: {e}")),
        None => return empty_result(label, spec.counted, false, "no expected image".into()),
    };
    let mut r = measure(case, expected, &output);
    r.path = label;
    r.counted = spec.counted;
    r.wall_ms = wall_ms;
    if !spec.note.is_empty() {
        r.note = if r.note.is_empty() { spec.note.clone() } else { format!("{}; {}", r.note, spec.note) };
    }
    r
}

/// Compares a rendered image with the expected one.
fn measure(case: &RenderCase, expected: &ExpectedImage, output: &RenderOutput) -> PathResult {
    let bg = case.settings.background;
    let max_color = case.transfer_function.max_color();
    let slack = RANGE_SLACK * (max_color + bg.iter().copied().fold(0.0, f64::max));
    let mut finite = true;
    let mut in_range = true;
    let mut max_error = 0.0f64;
    let mut worst_ratio = 0.0f64;
    let mut bound_at_worst = case.bound.absolute;
    let mut max_rel_t = 0.0f64;
    let mut max_spread = 0.0f64;
    let (mut signed, mut channels) = (0.0f64, 0usize);
    for ((g, e), spread) in output.pixels.iter().zip(&expected.rgba).zip(&expected.spread) {
        let bound = case.bound.absolute + spread;
        max_spread = max_spread.max(*spread);
        for k in 0..4 {
            let v = g[k] as f64;
            if !v.is_finite() {
                finite = false;
                max_error = f64::NAN;
                worst_ratio = f64::NAN;
                continue;
            }
            let ok = if k < 3 { v >= -slack && v <= max_color + bg[k] + slack } else { (0.0..=1.0).contains(&v) };
            in_range &= ok;
            if k < 3 {
                signed += v - e[k];
                channels += 1;
            }
            let err = (v - e[k]).abs();
            if !max_error.is_nan() {
                max_error = max_error.max(err);
            }
            let ratio = err / bound;
            if !worst_ratio.is_nan() && ratio > worst_ratio {
                worst_ratio = ratio;
                bound_at_worst = bound;
            }
        }
        let t_exact = 1.0 - e[3];
        if t_exact > 1e-3 && g[3].is_finite() {
            let t = 1.0 - g[3] as f64;
            max_rel_t = max_rel_t.max((t - t_exact).abs() / t_exact);
        }
    }
    let complete = output.pixels.len() == expected.rgba.len();
    let pass = finite && in_range && complete && worst_ratio <= 1.0;
    PathResult {
        path: String::new(),
        counted: true,
        max_error: Some(max_error),
        mean_signed_error: Some(if finite { signed / channels.max(1) as f64 } else { f64::NAN }),
        max_relative_transmittance_error: Some(max_rel_t),
        bound_at_worst: Some(bound_at_worst),
        worst_ratio: Some(worst_ratio),
        max_spread: Some(max_spread),
        finite,
        in_range,
        samples: output.samples,
        wall_ms: 0.0,
        pass,
        note: if complete { String::new() } else { "wrong pixel count".into() },
    }
}
