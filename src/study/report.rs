//! Writing a study: `results.csv`, `results.json`, `summary.md` (tables, fronts, generated
//! observations) and the two plots.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use crate::error::{Error, Result};
use crate::study::method::k_label;
use crate::study::metrics::HALF_LEVEL;
use crate::study::plan::step_label;
#[cfg(feature = "plots")]
use crate::study::plot::{plot_error_against_step, plot_error_against_time};
use crate::study::runner::{StudyPoint, StudyReport};

/// The files [`write_report`] produces, relative to its folder.
pub const REPORT_FILES: [&str; 6] =
    ["results.csv", "results.json", "summary.md", "error_vs_time.png", "error_vs_step.png", "reference.png"];

fn io(path: &Path) -> impl Fn(std::io::Error) -> Error + '_ {
    move |source| Error::Io { path: path.to_path_buf(), source }
}

/// Writes the report files into `dir` (created if missing) and returns the paths written (the
/// two plots only with the `plots` feature).
pub fn write_report(report: &StudyReport, dir: &Path) -> Result<Vec<PathBuf>> {
    std::fs::create_dir_all(dir).map_err(io(dir))?;
    let paths: Vec<PathBuf> = REPORT_FILES.iter().map(|f| dir.join(f)).collect();
    std::fs::write(&paths[0], csv(report)).map_err(io(&paths[0]))?;
    let json = serde_json::to_string_pretty(report).map_err(|e| io(&paths[1])(std::io::Error::other(e)))?;
    std::fs::write(&paths[1], json + "\n").map_err(io(&paths[1]))?;
    std::fs::write(&paths[2], summary(report)).map_err(io(&paths[2]))?;
    let mut written = paths[..3].to_vec();
    // The plots need plotters (the `plots` feature, on by default through `cli`).
    #[cfg(feature = "plots")]
    {
        plot_error_against_time(report, &paths[3])?;
        plot_error_against_step(report, &paths[4])?;
        written.extend_from_slice(&paths[3..5]);
    }
    write_reference_png(report, &paths[5])?;
    written.push(paths[5].clone());
    Ok(written)
}

/// The reference image as 8-bit RGB (clamped, no gamma, like `RenderOutput::save`).
fn write_reference_png(report: &StudyReport, path: &Path) -> Result<()> {
    let fail = |problem: String| Error::ImageOutput { path: path.to_path_buf(), problem };
    let bytes: Vec<u8> = report
        .reference_pixels
        .iter()
        .flat_map(|p| p[..3].iter().map(|&c| (c.clamp(0.0, 1.0) * 255.0).round() as u8))
        .collect();
    let img = image::RgbImage::from_raw(report.scene.width, report.scene.height, bytes)
        .ok_or_else(|| fail("reference image does not match the size".into()))?;
    img.save(path).map_err(|e| fail(e.to_string()))
}

/// An optional number as a CSV field (empty when missing or not finite).
fn field(x: Option<f64>) -> String {
    match x {
        Some(v) if v.is_finite() => format!("{v:e}"),
        _ => String::new(),
    }
}

/// Quotes a CSV text field.
fn text(s: &str) -> String {
    format!("\"{}\"", s.replace('"', "\"\""))
}

/// The CSV table: one row per point.
pub fn csv(report: &StudyReport) -> String {
    let mut out = String::from(
        "method,setting,label,step_voxels,step_world,lut_resolution,filtering,early_termination,preintegration,\
         slice_geometry,slices_per_voxel,slices_per_dispatch,accumulator,order,slices,dispatches,\
         runs,warmup,gpu_ms_median,gpu_ms_min,gpu_ms_max,wall_ms_median,samples,\
         rmse,max_abs,p99_abs,psnr_db,frac_over_half_level,transmittance_rel,observed_order,\
         replay_rmse,replay_max_abs,replay_order,exact_tf_replay_rmse,gpu_vs_replay_rmse,gpu_vs_replay_max_abs,\
         vs_rgba32f_rmse,vs_rgba32f_max_abs\n",
    );
    let count = |n: Option<u32>| n.map(|v| v.to_string()).unwrap_or_default();
    for p in &report.points {
        let r = p.replay.as_ref();
        let gpu = p.timing.gpu_ms;
        let cols = [
            text(&p.method),
            text(&p.setting),
            text(&p.label),
            field(Some(p.step_voxels)),
            field(Some(p.step_world)),
            p.lut_resolution.to_string(),
            p.filtering.clone(),
            field(p.early_termination),
            count(p.path.preintegration),
            p.path.slice_geometry.clone().unwrap_or_default(),
            field(p.path.slices_per_voxel),
            p.path.slices_per_dispatch.map(k_label).unwrap_or_default(),
            p.path.accumulator.clone().unwrap_or_default(),
            p.path.order.clone().unwrap_or_default(),
            count(p.path.slices),
            count(p.path.dispatches),
            p.timing.runs.to_string(),
            p.timing.warmup.to_string(),
            field(gpu.map(|s| s.median)),
            field(gpu.map(|s| s.min)),
            field(gpu.map(|s| s.max)),
            field(Some(p.timing.wall_ms.median)),
            p.samples.to_string(),
            field(Some(p.error.rmse)),
            field(Some(p.error.max_abs)),
            field(Some(p.error.p99_abs)),
            field(Some(p.error.psnr_db)),
            field(Some(p.error.frac_over_half_level)),
            field(p.error.transmittance_rel),
            field(p.order),
            field(r.map(|r| r.discretization.rmse)),
            field(r.map(|r| r.discretization.max_abs)),
            field(r.and_then(|r| r.discretization_order)),
            field(r.map(|r| r.exact_tf.rmse)),
            field(r.map(|r| r.gpu_vs_replay.rmse)),
            field(r.map(|r| r.gpu_vs_replay.max_abs)),
            field(p.accumulator_error.map(|a| a.rmse)),
            field(p.accumulator_error.map(|a| a.max_abs)),
        ];
        out += &cols.join(",");
        out.push('\n');
    }
    out
}

/// A number in 3 significant digits, `—` when missing.
fn sci(x: Option<f64>) -> String {
    match x {
        Some(0.0) => "0".into(),
        Some(v) if v.is_finite() => format!("{v:.2e}"),
        Some(v) if v.is_infinite() => "∞".into(),
        _ => "—".into(),
    }
}

fn fixed(x: Option<f64>, digits: usize) -> String {
    match x {
        Some(v) if v.is_finite() => format!("{v:.digits$}"),
        Some(v) if v.is_infinite() => "∞".into(),
        _ => "—".into(),
    }
}

/// `method: setting at Δ = 1/4`, or `… at Δ = 1, K=8` for a point labelled by another parameter.
pub fn point_name(p: &StudyPoint) -> String {
    if p.labelled_by_step() {
        format!("{} at Δ = {}", p.series(), step_label(p.step_voxels))
    } else {
        format!("{} at Δ = {}, {}", p.series(), step_label(p.step_voxels), p.label)
    }
}

/// The fastest point of `points` whose RMSE is at most `target`.
fn fastest_below<'a>(points: impl Iterator<Item = &'a StudyPoint>, target: f64) -> Option<&'a StudyPoint> {
    points.filter(|p| p.error.rmse <= target).min_by(|a, b| a.timing.time_ms().total_cmp(&b.timing.time_ms()))
}

/// Same step to within rounding (slab thicknesses are computed, not given).
fn same_step(a: f64, b: f64) -> bool {
    (a - b).abs() <= 1e-9 * a.abs().max(b.abs())
}

/// A ray-caster point without pre-integration.
fn plain_raycast(p: &StudyPoint) -> bool {
    p.method == "raycast" && p.path.preintegration.is_none()
}

/// The ray caster's main hardware polyline: hardware trilinear, no early termination, no
/// pre-integration, at the table of `lut`.
fn hardware_main(p: &StudyPoint, lut: Option<u32>) -> bool {
    plain_raycast(p) && p.filtering == "hardware" && p.early_termination.is_none() && Some(p.lut_resolution) == lut
}

/// Slice points labelled by their step (not the K sweep) with this geometry, accumulator and
/// filtering, at the K of the main slice polylines.
fn slice_polyline<'a>(
    report: &'a StudyReport,
    geometry: &str,
    accumulator: &str,
    filtering: &str,
) -> Vec<&'a StudyPoint> {
    let k = report
        .points
        .iter()
        .filter(|p| p.method == "slice" && p.labelled_by_step())
        .filter_map(|p| p.path.slices_per_dispatch)
        .next();
    report
        .points
        .iter()
        .filter(|p| p.method == "slice" && p.labelled_by_step() && p.path.slices_per_dispatch == k)
        .filter(|p| p.filtering == filtering)
        .filter(|p| {
            p.path.slice_geometry.as_deref() == Some(geometry) && p.path.accumulator.as_deref() == Some(accumulator)
        })
        .collect()
}

/// `lo–hi` of the ratios, or the one value.
fn ratio_range(ratios: &[f64]) -> String {
    let (lo, hi) = ratios.iter().fold((f64::INFINITY, 0.0f64), |(a, b), &r| (a.min(r), b.max(r)));
    if (hi - lo).abs() < 0.005 {
        format!("{lo:.2}×")
    } else {
        format!("{lo:.2}–{hi:.2}×")
    }
}

/// Short observations generated from the numbers (they state what was measured, nothing more).
pub fn observations(report: &StudyReport) -> Vec<String> {
    let mut out = Vec::new();
    for (target, name) in [(HALF_LEVEL, "1/510"), (1e-4, "1e-4")] {
        let mut line = match fastest_below(report.points.iter(), target) {
            Some(p) => format!(
                "RMSE ≤ {name} is reached fastest by {} ({:.3} ms, RMSE {:.2e})",
                point_name(p),
                p.timing.time_ms(),
                p.error.rmse
            ),
            None => format!("No point reaches RMSE ≤ {name}"),
        };
        let methods: Vec<&str> = report.points.iter().map(|p| p.method.as_str()).fold(Vec::new(), |mut v, m| {
            if !v.contains(&m) {
                v.push(m);
            }
            v
        });
        if methods.len() > 1 {
            let parts: Vec<String> = methods
                .iter()
                .map(|&m| match fastest_below(report.points.iter().filter(|p| p.method == m), target) {
                    Some(p) => format!("{m}: {} ({:.3} ms)", p.setting_and_label(), p.timing.time_ms()),
                    None => format!("{m}: none"),
                })
                .collect();
            let _ = write!(line, "; fastest per path: {}", parts.join("; "));
        }
        line.push('.');
        out.push(line);
    }
    for s in report.series() {
        let pts = report.series_points(&s);
        if pts.len() < 3 || pts.iter().all(|p| same_step(p.step_voxels, pts[0].step_voxels)) {
            continue;
        }
        let orders: Vec<String> = pts.iter().skip(1).map(|p| fixed(p.order, 2)).collect();
        let best = pts.iter().min_by(|a, b| a.error.rmse.total_cmp(&b.error.rmse)).copied();
        let last = pts[pts.len() - 1];
        let mut line = format!("{s}: observed orders {}", orders.join(", "));
        if let Some(d) =
            pts.iter().skip(1).filter_map(|p| p.replay.as_ref().and_then(|r| r.discretization_order)).next_back()
        {
            let _ = write!(line, " (f64 replay at the finest halving: {d:.2})");
        }
        if let Some(b) = best {
            if last.error.rmse > 1.2 * b.error.rmse {
                let _ = write!(
                    line,
                    "; the error is smallest at Δ = {} ({:.2e}) and grows again to {:.2e} at Δ = {}: a floor",
                    step_label(b.step_voxels),
                    b.error.rmse,
                    last.error.rmse,
                    step_label(last.step_voxels)
                );
            } else if last.order.is_some_and(|o| o < 0.5) {
                let _ = write!(line, "; it flattens at {:.2e} (a floor)", last.error.rmse);
            } else {
                let _ = write!(line, "; still falling at the finest step ({:.2e})", last.error.rmse);
            }
        }
        // Where the f32/sampler part overtakes the discretization part.
        if let Some(p) =
            pts.iter().find(|p| p.replay.as_ref().is_some_and(|r| r.gpu_vs_replay.rmse > r.discretization.rmse))
        {
            if let Some(r) = &p.replay {
                let _ = write!(
                    line,
                    "; from Δ = {} on the GPU-vs-replay part ({:.2e}) exceeds the discretization part ({:.2e})",
                    step_label(p.step_voxels),
                    r.gpu_vs_replay.rmse,
                    r.discretization.rmse
                );
            }
        }
        line.push('.');
        out.push(line);
    }
    // Hardware against manual trilinear on the ray caster's main polylines, step by step.
    let main_lut =
        report.points.iter().find(|p| plain_raycast(p) && p.filtering == "hardware").map(|p| p.lut_resolution);
    let hw: Vec<&StudyPoint> = report.points.iter().filter(|p| hardware_main(p, main_lut)).collect();
    let manual: Vec<&StudyPoint> = report
        .points
        .iter()
        .filter(|p| plain_raycast(p) && p.filtering == "manual" && Some(p.lut_resolution) == main_lut)
        .collect();
    let pairs: Vec<(&StudyPoint, &StudyPoint)> =
        hw.iter().filter_map(|h| manual.iter().find(|m| m.step_voxels == h.step_voxels).map(|m| (*h, *m))).collect();
    if !pairs.is_empty() {
        let ratios: Vec<f64> = pairs.iter().map(|(h, m)| m.timing.time_ms() / h.timing.time_ms()).collect();
        let best = |v: &[(&StudyPoint, &StudyPoint)], hw: bool| {
            v.iter().map(|(h, m)| if hw { h.error.rmse } else { m.error.rmse }).fold(f64::INFINITY, f64::min)
        };
        out.push(format!(
            "Manual trilinear takes {} the time of hardware trilinear at the same step; the smallest RMSE \
             is {:.2e} with hardware filtering (subTexelPrecisionBits = {}) and {:.2e} with manual.",
            ratio_range(&ratios),
            best(&pairs, true),
            report.device.sub_texel_precision_bits,
            best(&pairs, false)
        ));
    }
    // Lookup tables: each resolution against the base table at the finest common step.
    let tables: Vec<&StudyPoint> = report
        .points
        .iter()
        .filter(|p| plain_raycast(p) && p.filtering == "manual" && Some(p.lut_resolution) != main_lut)
        .collect();
    let mut resolutions: Vec<u32> = tables.iter().map(|p| p.lut_resolution).collect();
    resolutions.sort_unstable();
    resolutions.dedup();
    for n in resolutions {
        let finest =
            tables.iter().filter(|p| p.lut_resolution == n).min_by(|a, b| a.step_voxels.total_cmp(&b.step_voxels));
        if let Some(p) = finest {
            if let Some(base) = manual.iter().find(|m| m.step_voxels == p.step_voxels) {
                out.push(format!(
                    "LUT {n}: RMSE {:.2e} at Δ = {} against {:.2e} with LUT {} (exact-TF replay: {}).",
                    p.error.rmse,
                    step_label(p.step_voxels),
                    base.error.rmse,
                    base.lut_resolution,
                    sci(p.replay.as_ref().map(|r| r.exact_tf.rmse))
                ));
            }
        }
    }
    // Early termination: time saved and error added against the same step without it.
    let mut thresholds: Vec<f64> =
        report.points.iter().filter(|p| plain_raycast(p)).filter_map(|p| p.early_termination).collect();
    thresholds.sort_by(f64::total_cmp);
    thresholds.dedup();
    for eps in thresholds {
        let with: Vec<&StudyPoint> =
            report.points.iter().filter(|p| plain_raycast(p) && p.early_termination == Some(eps)).collect();
        let mut parts = Vec::new();
        for p in with {
            if let Some(off) =
                hw.iter().find(|h| h.step_voxels == p.step_voxels && h.lut_resolution == p.lut_resolution)
            {
                parts.push(format!(
                    "Δ = {}: {:.0} % of the time, {:.0} % of the samples, max abs {:.2e} (off: {:.2e})",
                    step_label(p.step_voxels),
                    100.0 * p.timing.time_ms() / off.timing.time_ms(),
                    100.0 * p.samples as f64 / off.samples.max(1) as f64,
                    p.error.max_abs,
                    off.error.max_abs
                ));
            }
        }
        if !parts.is_empty() {
            out.push(format!(
                "Early termination at ε = {}: {}.",
                crate::study::plan::threshold_label(eps),
                parts.join("; ")
            ));
        }
    }
    // Pre-integration against the same step without it.
    let mut tables: Vec<u32> = report.points.iter().filter_map(|p| p.path.preintegration).collect();
    tables.sort_unstable();
    tables.dedup();
    for n in tables {
        let mut parts = Vec::new();
        for p in report.points.iter().filter(|p| p.method == "raycast" && p.path.preintegration == Some(n)) {
            if let Some(off) = hw.iter().find(|h| same_step(h.step_voxels, p.step_voxels)) {
                parts.push(format!(
                    "Δ = {}: RMSE {:.2e} (off: {:.2e}), {:.0} % of the time",
                    step_label(p.step_voxels),
                    p.error.rmse,
                    off.error.rmse,
                    100.0 * p.timing.time_ms() / off.timing.time_ms()
                ));
            }
        }
        if !parts.is_empty() {
            out.push(format!("Pre-integration {n}×{n} against hardware trilinear without it: {}.", parts.join("; ")));
        }
    }
    // Slices against the ray caster at the same step and filtering.
    let object = slice_polyline(report, "object-aligned", "rgba32f", "hardware");
    let object_manual = slice_polyline(report, "object-aligned", "rgba32f", "manual");
    let object_step = slice_polyline(report, "object-step", "rgba32f", "hardware");
    let object_step_manual = slice_polyline(report, "object-step", "rgba32f", "manual");
    for (geometry, slices, rays, filtering) in [
        ("Object-aligned", &object, &hw, "hardware"),
        ("Object-aligned", &object_manual, &manual, "manual"),
        ("Object-step", &object_step, &hw, "hardware"),
        ("Object-step", &object_step_manual, &manual, "manual"),
    ] {
        let pairs: Vec<(&StudyPoint, &StudyPoint)> = slices
            .iter()
            .filter_map(|s| rays.iter().find(|h| same_step(h.step_voxels, s.step_voxels)).map(|h| (*s, *h)))
            .collect();
        if !pairs.is_empty() {
            let time: Vec<f64> = pairs.iter().map(|(s, h)| s.timing.time_ms() / h.timing.time_ms()).collect();
            let error: Vec<f64> = pairs.iter().map(|(s, h)| s.error.rmse / h.error.rmse).collect();
            let parts: Vec<String> = pairs
                .iter()
                .map(|(s, h)| {
                    format!(
                        "Δ = {}: {:.3} ms / RMSE {:.2e} against {:.3} ms / {:.2e}",
                        step_label(s.step_voxels),
                        s.timing.time_ms(),
                        s.error.rmse,
                        h.timing.time_ms(),
                        h.error.rmse
                    )
                })
                .collect();
            out.push(format!(
                "{geometry} slices (RGBA32F, {filtering} trilinear) against the ray caster ({filtering}, no early \
                 termination) at the same step: {} the time, {} the RMSE ({}).",
                ratio_range(&time),
                ratio_range(&error),
                parts.join("; ")
            ));
        } else if !slices.is_empty() && !rays.is_empty() {
            out.push(format!(
                "{geometry} slab thicknesses ({filtering} trilinear) match no ray-caster step (anisotropic \
                 spacing along the slicing axis): compare them on the plots."
            ));
        }
    }
    // View-aligned against object-aligned slices at the same spacing.
    let view = slice_polyline(report, "view-aligned", "rgba32f", "hardware");
    let pairs: Vec<String> = view
        .iter()
        .filter_map(|v| {
            object.iter().find(|o| same_step(o.step_voxels, v.step_voxels)).map(|o| {
                format!(
                    "Δ = {}: RMSE {:.2e} against {:.2e}, {:.2}× the time",
                    step_label(v.step_voxels),
                    v.error.rmse,
                    o.error.rmse,
                    v.timing.time_ms() / o.timing.time_ms()
                )
            })
        })
        .collect();
    if !pairs.is_empty() {
        out.push(format!("View-aligned against object-aligned slices (RGBA32F): {}.", pairs.join("; ")));
    }
    // Low-precision accumulators against RGBA32F at the same slices per voxel.
    for series in report.series() {
        let low: Vec<&StudyPoint> = report
            .series_points(&series)
            .into_iter()
            .filter(|p| p.method == "slice" && p.labelled_by_step())
            .filter(|p| p.path.slice_geometry.as_deref() == Some("object-aligned"))
            .filter(|p| p.path.accumulator.as_deref().is_some_and(|a| a != "rgba32f"))
            .collect();
        let parts: Vec<String> = low
            .iter()
            .filter_map(|l| {
                object.iter().find(|o| o.path.slices_per_voxel == l.path.slices_per_voxel).map(|o| {
                    format!(
                        "{} per voxel ({} slabs, {} dispatches): {:.2e} (RGBA32F {:.2e}; against the RGBA32F image {})",
                        l.path.slices_per_voxel.map_or_else(|| "?".into(), |r| r.to_string()),
                        l.path.slices.map_or_else(|| "?".into(), |n| n.to_string()),
                        l.path.dispatches.map_or_else(|| "?".into(), |n| n.to_string()),
                        l.error.rmse,
                        o.error.rmse,
                        sci(l.accumulator_error.map(|a| a.rmse))
                    )
                })
            })
            .collect();
        if !parts.is_empty() {
            out.push(format!("{series}: RMSE at {}.", parts.join("; ")));
        }
    }
    // The K sweep: the same image at every K, in different times.
    let k_points: Vec<&StudyPoint> =
        report.points.iter().filter(|p| p.method == "slice" && !p.labelled_by_step()).collect();
    if k_points.len() >= 2 {
        let first = k_points[0];
        let spread = k_points.iter().map(|p| (p.error.rmse - first.error.rmse).abs()).fold(0.0, f64::max);
        let fastest = k_points.iter().map(|p| p.timing.time_ms()).fold(f64::INFINITY, f64::min);
        let parts: Vec<String> = k_points
            .iter()
            .map(|p| {
                format!(
                    "{} ({} dispatches): {:.3} ms = {:.2}×",
                    p.label,
                    p.path.dispatches.map_or_else(|| "?".into(), |d| d.to_string()),
                    p.timing.time_ms(),
                    p.timing.time_ms() / fastest
                )
            })
            .collect();
        out.push(format!(
            "Slices per dispatch at Δ = {} (RGBA32F): {}; the RMSE differs across K by at most {:.1e} (K must not \
             change the image).",
            step_label(first.step_voxels),
            parts.join("; "),
            spread
        ));
    }
    out
}

/// The table of one polyline: the ray caster's columns with the replay split, or the slice
/// path's with slab and dispatch counts.
fn series_table(md: &mut String, report: &StudyReport, series: &str) {
    let points = report.series_points(series);
    let slices = points.iter().any(|p| p.method == "slice");
    if slices {
        let _ = writeln!(
            md,
            "| point | Δ | slabs | dispatches | GPU ms | samples | RMSE | max | p99 | PSNR dB | >1/510 | rel. T | p | vs RGBA32F RMSE | vs RGBA32F max |"
        );
        let _ = writeln!(md, "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|");
    } else {
        let _ = writeln!(
            md,
            "| Δ | GPU ms | samples | RMSE | max | p99 | PSNR dB | >1/510 | rel. T | p | replay RMSE | replay p | exact-TF RMSE | GPU−replay RMSE |"
        );
        let _ = writeln!(md, "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|");
    }
    for p in points {
        let time = match p.timing.gpu_ms {
            Some(g) => format!("{:.3} ({:.3}–{:.3})", g.median, g.min, g.max),
            None => format!("{:.3} (wall)", p.timing.wall_ms.median),
        };
        let errors = format!(
            "{} | {} | {} | {} | {} | {} | {}",
            sci(Some(p.error.rmse)),
            sci(Some(p.error.max_abs)),
            sci(Some(p.error.p99_abs)),
            fixed(Some(p.error.psnr_db), 1),
            sci(Some(p.error.frac_over_half_level)),
            sci(p.error.transmittance_rel),
            fixed(p.order, 2),
        );
        let count = |n: Option<u32>| n.map_or_else(|| "—".into(), |v| v.to_string());
        if slices {
            let _ = writeln!(
                md,
                "| {} | {} | {} | {} | {time} | {} | {errors} | {} | {} |",
                p.label,
                step_label(p.step_voxels),
                count(p.path.slices),
                count(p.path.dispatches),
                p.samples,
                sci(p.accumulator_error.map(|a| a.rmse)),
                sci(p.accumulator_error.map(|a| a.max_abs)),
            );
        } else {
            let rp = p.replay.as_ref();
            let _ = writeln!(
                md,
                "| {} | {time} | {} | {errors} | {} | {} | {} | {} |",
                p.label,
                p.samples,
                sci(rp.map(|r| r.discretization.rmse)),
                fixed(rp.and_then(|r| r.discretization_order), 2),
                sci(rp.map(|r| r.exact_tf.rmse)),
                sci(rp.map(|r| r.gpu_vs_replay.rmse)),
            );
        }
    }
    let _ = writeln!(md);
}

/// The Markdown summary: scene and device, one table per polyline, the fronts, observations.
pub fn summary(report: &StudyReport) -> String {
    let s = &report.scene;
    let mut md = String::new();
    let _ = writeln!(md, "# Study: {}\n", s.name);
    let _ = writeln!(
        md,
        "Volume {}×{}×{} {} (spacing {:?}), {}×{} {} image, {} transfer-function points, background {:?}; \
         the volume covers {:.0} % of the pixels (mean alpha {:.3}, largest reference value {:.3}).\n",
        s.dims[0],
        s.dims[1],
        s.dims[2],
        s.voxel_type,
        s.spacing,
        s.width,
        s.height,
        s.projection,
        s.tf_points,
        s.background,
        100.0 * s.coverage,
        s.mean_alpha,
        s.max_value
    );
    let r = &report.reference;
    let _ = writeln!(
        md,
        "Device: {} ({}), subTexelPrecisionBits = {}. Ground truth: `reference::render_image` at relative tolerance \
         {:e} ({} in {:.1} s, key {}). Each point: {} warm-up and {} timed runs; times are medians (min–max). \
         Errors are over all pixel-channels of linear RGB before any 8-bit conversion; T = 1 − alpha. \
         The study took {:.0} s.\n",
        report.device.name,
        report.device.driver,
        report.device.sub_texel_precision_bits,
        r.tolerance,
        if r.cached { "read from the cache" } else { "computed" },
        r.seconds,
        r.key,
        report.points.first().map_or(0, |p| p.timing.warmup),
        report.points.first().map_or(0, |p| p.timing.runs),
        report.seconds
    );
    let _ = writeln!(
        md,
        "Timing noise: on lavapipe the same kernel varies by ±10–25 % between runs, more while other jobs \
         compile on the same cores; compare times within one report, as ratios.\n"
    );
    let _ = writeln!(
        md,
        "![The f64 reference image](reference.png)\n\n![RMSE against GPU time](error_vs_time.png)\n\n\
         ![RMSE against step](error_vs_step.png)\n"
    );
    let _ = writeln!(md, "## Observations\n");
    for o in &report.observations {
        let _ = writeln!(md, "- {o}");
    }
    let _ = writeln!(md, "\n## Points\n");
    let _ = writeln!(
        md,
        "Columns: step Δ (voxels of the smallest spacing; for slices the slab thickness, for object-step slices the \
         step they follow along the forward ray); GPU ms median (min–max); samples per frame; RMSE, max, p99 of \
         |error|; PSNR; fraction of pixel-channels off by more than 1/510; mean relative error in T; observed order p \
         of the RMSE against the previous row. Ray caster only: the f64 replay of the same scheme against the reference \
         (discretization: step and table) with its order; the replay with the exact TF (step alone); GPU against replay \
         (f32 and sampler); pre-integrated points have no replay. Slices only: slabs traversed and dispatches recorded; \
         for RGBA16F/RGBA8 accumulators the image against the RGBA32F image of the same slabs (the accumulator's \
         rounding alone).\n"
    );
    for series in report.series() {
        let _ = writeln!(md, "### {series}\n");
        series_table(&mut md, report, &series);
    }
    let _ = writeln!(md, "## Non-dominated fronts (time against error, all points of both paths)\n");
    for front in &report.fronts {
        let list: Vec<String> = front
            .points
            .iter()
            .map(|&i| {
                let p = &report.points[i];
                format!("{} ({:.3} ms, {})", point_name(p), p.timing.time_ms(), sci(p.error.get(front.metric)))
            })
            .collect();
        let _ = writeln!(
            md,
            "- **{}**: {}",
            front.metric.label(),
            if list.is_empty() { "—".into() } else { list.join("; ") }
        );
    }
    let _ = writeln!(md, "\nThe same numbers: `results.csv`, `results.json`.");
    md
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn csv_fields() {
        assert_eq!(field(None), "");
        assert_eq!(field(Some(f64::INFINITY)), "");
        assert_eq!(field(Some(0.5)), "5e-1");
        assert_eq!(text("a \"b\", c"), "\"a \"\"b\"\", c\"");
        assert_eq!(sci(Some(0.0)), "0");
        assert_eq!(sci(None), "—");
    }
}
