//! Writing a study: `results.csv`, `results.json`, `summary.md` (tables, fronts, generated
//! observations) and the two plots.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use crate::error::{Error, Result};
use crate::study::metrics::HALF_LEVEL;
use crate::study::plan::step_label;
use crate::study::plot::{plot_error_against_step, plot_error_against_time};
use crate::study::runner::{StudyPoint, StudyReport};

/// The files [`write_report`] produces, relative to its folder.
pub const REPORT_FILES: [&str; 6] =
    ["results.csv", "results.json", "summary.md", "error_vs_time.png", "error_vs_step.png", "reference.png"];

fn io(path: &Path) -> impl Fn(std::io::Error) -> Error + '_ {
    move |source| Error::Io { path: path.to_path_buf(), source }
}

/// Writes every report file into `dir` (created if missing) and returns their paths.
pub fn write_report(report: &StudyReport, dir: &Path) -> Result<Vec<PathBuf>> {
    std::fs::create_dir_all(dir).map_err(io(dir))?;
    let paths: Vec<PathBuf> = REPORT_FILES.iter().map(|f| dir.join(f)).collect();
    std::fs::write(&paths[0], csv(report)).map_err(io(&paths[0]))?;
    let json = serde_json::to_string_pretty(report).map_err(|e| io(&paths[1])(std::io::Error::other(e)))?;
    std::fs::write(&paths[1], json + "\n").map_err(io(&paths[1]))?;
    std::fs::write(&paths[2], summary(report)).map_err(io(&paths[2]))?;
    plot_error_against_time(report, &paths[3])?;
    plot_error_against_step(report, &paths[4])?;
    write_reference_png(report, &paths[5])?;
    Ok(paths)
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
        "method,setting,step_voxels,step_world,lut_resolution,filtering,early_termination,\
         slice_geometry,slices_per_voxel,slices_per_dispatch,accumulator,order,\
         runs,warmup,gpu_ms_median,gpu_ms_min,gpu_ms_max,wall_ms_median,samples,\
         rmse,max_abs,p99_abs,psnr_db,frac_over_half_level,transmittance_rel,observed_order,\
         replay_rmse,replay_max_abs,replay_order,exact_tf_replay_rmse,gpu_vs_replay_rmse,gpu_vs_replay_max_abs\n",
    );
    for p in &report.points {
        let r = p.replay.as_ref();
        let gpu = p.timing.gpu_ms;
        let cols = [
            text(&p.method),
            text(&p.setting),
            field(Some(p.step_voxels)),
            field(Some(p.step_world)),
            p.lut_resolution.to_string(),
            p.filtering.clone(),
            field(p.early_termination),
            p.path.slice_geometry.clone().unwrap_or_default(),
            field(p.path.slices_per_voxel),
            p.path.slices_per_dispatch.map(|k| k.to_string()).unwrap_or_default(),
            p.path.accumulator.clone().unwrap_or_default(),
            p.path.order.clone().unwrap_or_default(),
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

fn point_name(p: &StudyPoint) -> String {
    format!("{} at Δ = {}", p.series(), step_label(p.step_voxels))
}

/// The fastest point whose RMSE is at most `target`.
fn fastest_below(report: &StudyReport, target: f64) -> Option<&StudyPoint> {
    report
        .points
        .iter()
        .filter(|p| p.error.rmse <= target)
        .min_by(|a, b| a.timing.time_ms().total_cmp(&b.timing.time_ms()))
}

/// Short observations generated from the numbers (they state what was measured, nothing more).
pub fn observations(report: &StudyReport) -> Vec<String> {
    let mut out = Vec::new();
    for (target, name) in [(HALF_LEVEL, "1/510"), (1e-4, "1e-4")] {
        out.push(match fastest_below(report, target) {
            Some(p) => format!(
                "RMSE ≤ {name} is reached fastest by {} ({:.3} ms, RMSE {:.2e}).",
                point_name(p),
                p.timing.time_ms(),
                p.error.rmse
            ),
            None => format!("No point reaches RMSE ≤ {name}."),
        });
    }
    for s in report.series() {
        let pts = report.series_points(&s);
        if pts.len() < 3 {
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
    // Hardware against manual trilinear on the main polylines, step by step.
    let hw: Vec<&StudyPoint> =
        report.points.iter().filter(|p| p.filtering == "hardware" && p.early_termination.is_none()).collect();
    let main_lut = hw.first().map(|p| p.lut_resolution);
    let manual: Vec<&StudyPoint> =
        report.points.iter().filter(|p| p.filtering == "manual" && Some(p.lut_resolution) == main_lut).collect();
    let pairs: Vec<(&StudyPoint, &StudyPoint)> = hw
        .iter()
        .filter_map(|h| {
            manual.iter().find(|m| m.step_voxels == h.step_voxels && m.method == h.method).map(|m| (*h, *m))
        })
        .collect();
    if !pairs.is_empty() {
        let ratios: Vec<f64> = pairs.iter().map(|(h, m)| m.timing.time_ms() / h.timing.time_ms()).collect();
        let (lo, hi) = ratios.iter().fold((f64::INFINITY, 0.0f64), |(a, b), &r| (a.min(r), b.max(r)));
        let best = |v: &[(&StudyPoint, &StudyPoint)], hw: bool| {
            v.iter().map(|(h, m)| if hw { h.error.rmse } else { m.error.rmse }).fold(f64::INFINITY, f64::min)
        };
        out.push(format!(
            "Manual trilinear takes {lo:.2}–{hi:.2}× the time of hardware trilinear at the same step; the smallest RMSE \
             is {:.2e} with hardware filtering (subTexelPrecisionBits = {}) and {:.2e} with manual.",
            best(&pairs, true),
            report.device.sub_texel_precision_bits,
            best(&pairs, false)
        ));
    }
    // Lookup tables: each resolution against the base table at the finest common step.
    let tables: Vec<&StudyPoint> =
        report.points.iter().filter(|p| p.filtering == "manual" && Some(p.lut_resolution) != main_lut).collect();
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
    let mut thresholds: Vec<f64> = report.points.iter().filter_map(|p| p.early_termination).collect();
    thresholds.sort_by(f64::total_cmp);
    thresholds.dedup();
    for eps in thresholds {
        let with: Vec<&StudyPoint> = report.points.iter().filter(|p| p.early_termination == Some(eps)).collect();
        let mut parts = Vec::new();
        for p in with {
            if let Some(off) =
                hw.iter().find(|h| h.step_voxels == p.step_voxels && h.lut_resolution == p.lut_resolution)
            {
                parts.push(format!(
                    "Δ = {}: {:.0} % of the time, max abs {:.2e} (off: {:.2e})",
                    step_label(p.step_voxels),
                    100.0 * p.timing.time_ms() / off.timing.time_ms(),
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
    out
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
        "Columns: step Δ (voxels); GPU ms median (min–max); samples per frame; RMSE, max, p99 of |error|; PSNR; \
         fraction of pixel-channels off by more than 1/510; mean relative error in T; observed order p of the RMSE \
         against the previous row; the f64 replay of the same scheme against the reference (discretization: step and \
         table) with its order; the replay with the exact TF (step alone); GPU against replay (f32 and sampler).\n"
    );
    for series in report.series() {
        let _ = writeln!(md, "### {series}\n");
        let _ = writeln!(
            md,
            "| Δ | GPU ms | samples | RMSE | max | p99 | PSNR dB | >1/510 | rel. T | p | replay RMSE | replay p | exact-TF RMSE | GPU−replay RMSE |"
        );
        let _ = writeln!(md, "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|");
        for p in report.series_points(&series) {
            let time = match p.timing.gpu_ms {
                Some(g) => format!("{:.3} ({:.3}–{:.3})", g.median, g.min, g.max),
                None => format!("{:.3} (wall)", p.timing.wall_ms.median),
            };
            let rp = p.replay.as_ref();
            let _ = writeln!(
                md,
                "| {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} |",
                step_label(p.step_voxels),
                time,
                p.samples,
                sci(Some(p.error.rmse)),
                sci(Some(p.error.max_abs)),
                sci(Some(p.error.p99_abs)),
                fixed(Some(p.error.psnr_db), 1),
                sci(Some(p.error.frac_over_half_level)),
                sci(p.error.transmittance_rel),
                fixed(p.order, 2),
                sci(rp.map(|r| r.discretization.rmse)),
                fixed(rp.and_then(|r| r.discretization_order), 2),
                sci(rp.map(|r| r.exact_tf.rmse)),
                sci(rp.map(|r| r.gpu_vs_replay.rmse)),
            );
        }
        let _ = writeln!(md);
    }
    let _ = writeln!(md, "## Non-dominated fronts (time against error, all points)\n");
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
