//! The stability report: Markdown, CSV and JSON.

use std::fmt::Write as _;

use serde::Serialize;

use crate::error::{Error, Result};
use crate::stress::{Group, Report, SchemeRow};

/// One fix the matrix found a need for.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct Fix {
    /// What went wrong.
    pub problem: &'static str,
    /// What was changed, and where.
    pub change: &'static str,
    /// The case(s) of the matrix and the test that failed before the change.
    pub evidence: &'static str,
}

/// Every fix made for the matrix, in the order they were made.
pub const FIXES: &[Fix] = &[
    Fix {
    problem: "NaN pixels from f32 overflow of the optical depth.",
    change: "An opaque TF point is σ = SIGMA_MAX = 1e30 in the table; σ·len overflowed f32 for segments longer than \
             3.4e8, and τ summed over a few hundred opaque segments at world scale 1e6 overflowed too; inf − inf in the \
             Kahan sum is NaN, and the next exp(−τ) made the pixel NaN on both paths. `optical_depth(σ, len)` \
             (shaders/optics.glsl) now forms min(σ, 1e4 / len) · len, and every accumulate function caps x at \
             OPTICAL_DEPTH_MAX = 1e4 (exp(−x) and 1 − α are already exact 0 and 1 in f32 above ~104, so no result \
             changes); used in raycast.comp, slice.glsl and preintegrate.comp.",
    evidence: "cases `σ = +∞ at world scale 1e6, Δ = 5e5` and `Δ = 4e8`; test \
               `opaque_media_at_world_scale_1e6_stay_finite`",
    },
    Fix {
        problem: "Lengths inside the box lost ulp(distance) for distant cameras.",
        change: "Ray parameters were measured from the eye (orthographic: the eye plane), so t_enter and t_exit carried \
                 the camera's distance and their f32 difference lost its spacing: 9e-4 error in a pixel seen from 1e5 \
                 away. `camera_ray` (shaders/common.glsl, both paths) now re-bases the origin at the ray's closest \
                 approach to the volume centre (the world origin) and moves the near plane with it, so t has the size \
                 of the box.",
        evidence: "case `distant orthographic camera` (error 9.2e-4 → 5.6e-8, bound 1.2e-5); test \
                   `distant_cameras_keep_the_length_inside_the_box`",
    },
    Fix {
        problem: "Transfer functions over a domain f32 cannot map were rendered as garbage.",
        change: "The shader maps data to the table by (value − lo) · 1/(hi − lo) in f32; for a domain of denormal \
                 width (e.g. [0, 1e-39]) the reciprocal is +inf in f32 (and for widths above ~3e38 it is denormal, \
                 which devices may flush to 0). `render_params` (src/render/params.rs, both paths) now refuses such a \
                 domain with InvalidTransferFunction, saying why.",
        evidence: "case `TF domain of denormal width`; test `transfer_functions_the_gpu_cannot_map_are_refused`",
    },
    Fix {
        problem: "The slice path silently ignored settings it did not implement.",
        change: "A crop box (and clip planes, shading, gradient opacity, pre-integration, modes other than \
                 emission-absorption) was ignored and the uncropped volume rendered. This branch first refused them \
                 (InvalidSettings); main has since implemented every one of them in the slice path, so the refusal \
                 was dropped in the merge and the case now checks the slice path's crop box against the closed form.",
        evidence: "case `cropped slab` (slice paths); test `both_paths_honour_the_crop_box`",
    },
    Fix {
        problem: "Rays of more than 65535 segments stopped part-way on lavapipe, silently.",
        change: "llvmpipe ends every loop of a shader invocation once 65535 iterations have run in total \
                 (LP_MAX_TGSI_LOOP_ITERATIONS); a τ = 1 slab in 1e5 steps came out with T = 0.52 instead of 0.37 on \
                 the ray caster and on a single-dispatch slice traversal. The ray loop in raycast.comp now takes \
                 RAY_UNROLL segments per iteration (a specialization constant; the inner loop is unrolled), with \
                 `RenderPlan::unroll` = the smallest power of two that fits `LOOP_ITERATION_BUDGET` (1 for every \
                 ray under 65280 segments, so ordinary plans are unchanged; at most 64, i.e. 4.2e6 segments); on a \
                 driver with the limit (`DeviceInfo::loop_iteration_limit`) the ray caster refuses longer rays \
                 (TooLarge) and the slice compositor caps slices per dispatch at 32767.",
        evidence: "cases `τ = 1 slab, N = 1e5` and `N = 1e6` (ray caster, slice K = all); test \
                   `rays_longer_than_the_loop_budget_are_complete`",
    },
    Fix {
        problem: "The colour sum lost 3.6e-4 over 1e6 segments.",
        change: "T was already exp(−τ) with a compensated τ (relative error 1.9e-7 at every N), but the colour was a \
                 plain f32 sum of ~1e-6-sized terms. `Accumulation` (shaders/common.glsl) now carries a Kahan \
                 compensation of the colour (`add_color`, used by accumulate_segment and accumulate_precomputed), \
                 folded in by composite_over_background; the RGBA32F slice path keeps it between dispatches \
                 in its compensation image (now RGBA32F: colour and τ; slice.glsl, src/render/slice.rs), so its result \
                 still does not depend on K, and the low-precision accumulators fold it in before each store.",
        evidence: "case `τ = 1 slab, N = 1e6` (error 3.6e-4 → 1.1e-7 on the ray caster, 2.6e-4 → 1.5e-7 on \
                   slices); test `a_million_segments_keep_the_colour_to_f32`",
    },
];

/// What the matrix shows but does not count as a defect, with the reason.
pub const KNOWN_LIMITS: &[&str] = &[
    "**Grazing rays, edges and distant perspective cameras are ill-conditioned.** An f32 ray cannot be \
     placed better than a few ulps of the scene's scale; where the length inside the box changes quickly with the \
     ray (faces, edges, rays 1e-4 rad off a face, a perspective eye 2e4 away whose f32 direction moves the ray by \
     ~2e-3 at the box), the closed form itself spreads by up to |c − bg|, and the bound includes that spread \
     (column *spread*). Re-basing the ray fixed the part that was the renderer's own error (the lengths), not this.",
    "**The naive update T ← T(1 − α) loses digits with many steps** (relative error in T 3e-5, 7e-4, 6e-3 at \
     N = 1e4, 1e5, 1e6 here); it is kept only as the demonstrated bad case, never used by default.",
    "**Euler opacity α = σΔ is unstable for σΔ > 1** (α > 1, T < 0, colour outside [0, 1]); the renderer never \
     uses it. The table above is the CPU demonstration.",
    "**Low-precision slice accumulators drift with the number of slices** (RGBA8, RGBA16F: the accumulator table); \
     they exist for that study. RGBA32F is exact to f32 at every N.",
    "**Narrow TF peaks need fine steps, large tables and f32 filtering.** With the sampler's 8-bit weights a peak \
     0.002 of the range wide has a reconstruction bound of ~0.12 in τ (the hardware-filter case), and a table whose \
     entries miss the peak's knots adds ~0.03; both are stated in the bounds and met, but they are large.",
    "**Lavapipe's loop budget caps a ray at 4.2e6 segments** (64 unrolled segments per iteration of 65280); longer \
     rays are refused there (TooLarge), not truncated. Other drivers have no such limit (up to 2^24 samples per ray, \
     RenderSettings::validate).",
    "**Additive mode is unbounded by design**: σ·c·len with σ = SIGMA_MAX is not capped (only emission–absorption \
     composites are in the matrix).",
];

/// Formats a signed number for the tables.
fn fmt_signed(x: Option<f64>) -> String {
    match x {
        None => "–".into(),
        Some(v) if v.is_nan() => "NaN".into(),
        Some(v) => format!("{v:+.2e}"),
    }
}

/// Formats an optional number for the tables.
pub(crate) fn fmt_opt(x: Option<f64>) -> String {
    match x {
        None => "–".into(),
        Some(v) if v.is_nan() => "NaN".into(),
        Some(0.0) => "0".into(),
        Some(v) => format!("{v:.2e}"),
    }
}

fn verdict(counted: bool, pass: bool) -> &'static str {
    match (counted, pass) {
        (false, _) => "reported",
        (true, true) => "pass",
        (true, false) => "**FAIL**",
    }
}

fn escape(s: &str) -> String {
    s.replace('|', "\\|").replace('\n', " ")
}

impl Report {
    /// The report as Markdown (`stability.md`).
    pub fn to_markdown(&self) -> String {
        let mut md = String::new();
        let counted: Vec<_> = self.cases.iter().flat_map(|c| &c.paths).filter(|p| p.counted).collect();
        let failed = counted.iter().filter(|p| !p.pass).count();
        let _ = writeln!(md, "# Numerical stability on stiff and extreme cases\n");
        let _ = writeln!(
            md,
            "Generated by `vkdvr stress` on {} (maxImageDimension3D = {}){}, in {:.1} s, {}. {} cases; {} counted \
             path results, **{} failed**; every counted pixel finite: **{}**.\n",
            self.device,
            self.max_image_dimension_3d,
            if self.reduced { ", reduced matrix" } else { "" },
            self.seconds,
            match self.validation {
                Some((e, w)) => format!("validation layer on: {e} error(s), {w} warning(s)"),
                None => "validation layer off".to_string(),
            },
            self.cases.len(),
            counted.len(),
            failed,
            if self.all_finite() { "yes" } else { "no" }
        );
        md.push_str(
            "Each case renders a scene with every path and checks every pixel: finite, in range (colour in \
             [0, max colour + bg] up to 1e-6 of it, alpha in [0, 1]) and within the case's bound of the exact \
             answer on every channel (RGB and alpha = 1 − T). The exact answer is the closed form of a constant \
             medium over the f64 length of the pixel's ray inside the box (and crop box), or the f64 reference \
             integrator. Closed-form bounds add each pixel's *geometric spread*: how much the exact answer moves \
             over the rays an f32 renderer cannot tell from the pixel's ray (origin ±4 ulps of the scene scale, \
             direction ±4 ulps, length ±4 ulps of the box size); it is ~0 for well-conditioned pixels and large on \
             grazing rays and edges. \"max error\" is the largest absolute error over all channels and pixels; \
             \"bound\" is the bound at the pixel with the largest error/bound ratio; a path passes when that ratio is \
             ≤ 1. Rows marked *reported* (the naive `T ← T(1 − α)` update, Euler opacity, low-precision slice \
             accumulators) are measurements, never failures of the renderer.\n\n",
        );
        if failed > 0 {
            md.push_str("## Failing\n\n");
            for f in self.failures() {
                let _ = writeln!(md, "- {}", escape(&f));
            }
            md.push('\n');
        }
        let mut groups: Vec<Group> = self.cases.iter().map(|c| c.group).collect();
        groups.sort();
        groups.dedup();
        for group in groups {
            let _ = writeln!(md, "## {}\n", group.title());
            md.push_str(
                "| case | expected | image | path | max error | rel. error in T | bound | error/bound | spread | finite \
                 | in range | result |\n|---|---|---|---|---|---|---|---|---|---|---|---|\n",
            );
            for c in self.cases.iter().filter(|c| c.group == group) {
                for p in &c.paths {
                    let _ = writeln!(
                        md,
                        "| {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} |",
                        escape(&c.name),
                        c.expected,
                        c.image,
                        escape(&p.path),
                        fmt_opt(p.max_error),
                        fmt_opt(p.max_relative_transmittance_error),
                        fmt_opt(p.bound_at_worst),
                        fmt_opt(p.worst_ratio),
                        fmt_opt(p.max_spread),
                        if p.finite { "yes" } else { "**no**" },
                        if p.in_range { "yes" } else { "**no**" },
                        verdict(p.counted, p.pass)
                    );
                }
            }
            md.push_str("\nCases and their bounds:\n\n");
            for c in self.cases.iter().filter(|c| c.group == group) {
                let bound = c.bound.as_ref().map(|b| format!(" Bound: {}.", b.why)).unwrap_or_default();
                let notes: Vec<String> =
                    c.paths.iter().filter(|p| !p.note.is_empty()).map(|p| format!("{}: {}", p.path, p.note)).collect();
                let notes = if notes.is_empty() { String::new() } else { format!(" Notes: {}.", notes.join("; ")) };
                let _ = writeln!(
                    md,
                    "- **{}**: {}.{}{}",
                    escape(&c.name),
                    escape(&c.description),
                    escape(&bound),
                    escape(&notes)
                );
            }
            md.push('\n');
            if group == Group::Samples {
                md.push_str(&self.samples_table());
            }
            if group == Group::Euler {
                if let Some(c) = self.cases.iter().find(|c| !c.scheme.is_empty()) {
                    md.push_str(&euler_markdown(&c.scheme));
                }
            }
            if group == Group::Accumulator {
                md.push_str(&self.accumulator_table());
            }
        }
        md.push_str("## What was fixed\n\n");
        if FIXES.is_empty() {
            md.push_str("Nothing: the matrix found no defect.\n");
        }
        for f in FIXES {
            let _ = writeln!(md, "- **{}** {} ({})", f.problem, f.change, f.evidence);
        }
        md.push_str("\n## Known limits (not failures, not fixed)\n\n");
        for l in KNOWN_LIMITS {
            let _ = writeln!(md, "- {l}");
        }
        md
    }

    /// Mean signed colour error of each accumulator against the number of slices.
    fn accumulator_table(&self) -> String {
        let mut md = String::from(
            "Mean signed colour error (GPU − exact) of each accumulator, back to front with K = 1, beside \
             NUMERICS.md's values (round to nearest; lavapipe rounds RGBA16F stores toward zero, which makes them \
             worse):\n\n| slices | RGBA32F | RGBA16F | NUMERICS FP16 | RGBA8 | NUMERICS UNORM8 |\n\
             |---|---|---|---|---|---|\n",
        );
        for c in self.cases.iter().filter(|c| c.group == Group::Accumulator) {
            let find = |tag: &str| c.paths.iter().find(|p| p.path.starts_with("slice") && p.path.ends_with(tag));
            let signed = |tag: &str| fmt_signed(find(tag).and_then(|p| p.mean_signed_error));
            let table =
                |tag: &str| find(tag).and_then(|p| p.note.rsplit(": ").next().map(str::to_string)).unwrap_or_default();
            let slices = c.name.rsplit("N = ").next().unwrap_or("").trim_end_matches(" slices");
            let _ = writeln!(
                md,
                "| {slices} | {} | {} | {} | {} | {} |",
                signed("RGBA32F"),
                signed("RGBA16F"),
                table("RGBA16F"),
                signed("RGBA8"),
                table("RGBA8")
            );
        }
        md.push('\n');
        md
    }

    /// Relative transmittance error against N for the compensated and the naive update.
    fn samples_table(&self) -> String {
        let mut md = String::from(
            "Relative error in T against the number of steps (τ = 1; NUMERICS.md measured 2e-4, 1.4e-3, 1.4e-2 \
             for the naive product at 1e4, 1e5, 1e6):\n\n| case | compensated | naive T(1 − α) |\n|---|---|---|\n",
        );
        for c in self.cases.iter().filter(|c| c.group == Group::Samples) {
            let find = |counted: bool| {
                c.paths.iter().find(|p| p.counted == counted).and_then(|p| p.max_relative_transmittance_error)
            };
            let _ = writeln!(md, "| {} | {} | {} |", escape(&c.name), fmt_opt(find(true)), fmt_opt(find(false)));
        }
        md.push('\n');
        md
    }

    /// One CSV line per case and path.
    pub fn to_csv(&self) -> String {
        let mut csv = String::from(
            "group,case,expected,image,path,counted,max_error,rel_transmittance_error,bound_at_worst,worst_ratio,\
             max_spread,finite,in_range,samples,wall_ms,pass,note\n",
        );
        let q = |s: &str| format!("\"{}\"", s.replace('"', "\"\""));
        let n = |x: Option<f64>| x.map(|v| format!("{v:e}")).unwrap_or_default();
        for c in &self.cases {
            for p in &c.paths {
                let _ = writeln!(
                    csv,
                    "{},{},{},{},{},{},{},{},{},{},{},{},{},{},{:.3},{},{}",
                    q(c.group.title()),
                    q(&c.name),
                    q(&c.expected),
                    q(&c.image),
                    q(&p.path),
                    p.counted,
                    n(p.max_error),
                    n(p.max_relative_transmittance_error),
                    n(p.bound_at_worst),
                    n(p.worst_ratio),
                    n(p.max_spread),
                    p.finite,
                    p.in_range,
                    p.samples,
                    p.wall_ms,
                    p.pass,
                    q(&p.note)
                );
            }
        }
        csv
    }

    /// The report as JSON, with the fixes.
    pub fn to_json(&self) -> Result<String> {
        #[derive(Serialize)]
        struct WithFixes<'a> {
            #[serde(flatten)]
            report: &'a Report,
            fixes: &'static [Fix],
        }
        serde_json::to_string_pretty(&WithFixes { report: self, fixes: FIXES })
            .map_err(|e| Error::InvalidSettings(format!("stability report as JSON: {e}")))
    }
}

fn euler_markdown(rows: &[SchemeRow]) -> String {
    let mut md = format!(
        "Euler against the exponential opacity on a homogeneous slab of {} steps (c = 1, black background, f64):\n\n\
         | σΔ | α Euler | α exp | T Euler | T exp | T exact | I Euler | I exp | I exact | Euler |\n\
         |---|---|---|---|---|---|---|---|---|---|\n",
        crate::stress::schemes::EULER_STEPS
    );
    for r in rows {
        let _ = writeln!(
            md,
            "| {} | {:.4} | {:.4} | {:.4e} | {:.4e} | {:.4e} | {:.4e} | {:.4} | {:.4} | {} |",
            r.optical_depth,
            r.euler_alpha,
            r.exponential_alpha,
            r.euler_transmittance,
            r.exponential_transmittance,
            r.exact_transmittance,
            r.euler_color,
            r.exponential_color,
            r.exact_color,
            if r.euler_unstable() { "**unstable**" } else { "in range" }
        );
    }
    md.push('\n');
    md
}
