//! The study end to end on lavapipe with validation: the quick sweep of both paths writes sane
//! files (slices: plans, K invariance, the 8-bit accumulator's drift), the GPU agrees with the
//! f64 replay of its own scheme to f32 precision, and the GPU's observed order on a smooth scene
//! is midpoint sampling's 2.

mod common;

use std::path::{Path, PathBuf};

use glam::DVec3;
use vkdvr::reference::{render_image, replay_raycast, TfMode};
use vkdvr::render::{RenderPath, Renderer, SceneResources};
use vkdvr::scene::TransferFunction;
use vkdvr::scene::{builtin, Camera, ControlPoint, Filtering, Projection, RenderSettings, Scene, StepSize};
use vkdvr::study::{self, ErrorMetrics, StudyOptions};

/// A small Marschner–Lobb scene: 12³ f32 voxels, smooth extinction, perspective.
const TINY_SCENE: &str = r#"
[volume]
builtin = "marschner-lobb"
size = 12
[transfer_function]
extinction = [[0.0, 0.1, 0.2, 0.9, 0.0], [0.5, 1.0, 0.8, 0.2, 4.0], [1.0, 1.0, 1.0, 1.0, 2.0]]
[camera]
orbit = { azimuth = 30.0, elevation = 25.0 }
[render]
early_termination = 0.0
"#;

fn temp_dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("vkdvr-study-{}-{name}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn tiny_scene() -> Scene {
    Scene::parse(TINY_SCENE, "tiny", Path::new("."), Path::new("tiny.toml")).unwrap()
}

fn finite_nonnegative(m: &ErrorMetrics) -> bool {
    [m.rmse, m.max_abs, m.p99_abs, m.frac_over_half_level].iter().all(|v| v.is_finite() && *v >= 0.0)
        && m.transmittance_rel.is_none_or(|t| t.is_finite() && t >= 0.0)
        && m.p99_abs <= m.max_abs
        && m.rmse <= m.max_abs
}

#[test]
fn quick_study_writes_sane_files() {
    let ctx = common::context();
    let scene = tiny_scene();
    let mut options = StudyOptions::quick();
    options.cache_dir = Some(temp_dir("cache"));
    let points = study::plan(&scene.settings, &options.sweep);
    let report = study::run_study(&ctx, &scene, &points, &options, &mut |_: &study::StudyProgress| {}).unwrap();
    let dir = temp_dir("quick");
    let files = study::write_report(&report, &dir).unwrap();
    assert_eq!(files.len(), study::REPORT_FILES.len());
    for f in &files {
        assert!(std::fs::metadata(f).unwrap().len() > 100, "{} is (nearly) empty", f.display());
    }
    assert_eq!(report.points.len(), points.len());
    for p in &report.points {
        assert!(finite_nonnegative(&p.error), "{p:?}");
        // The ray caster without pre-integration has a replay; the other schemes have none.
        if p.method == "raycast" && p.path.preintegration.is_none() {
            let r = p.replay.as_ref().expect("the ray caster has a replay");
            assert!(finite_nonnegative(&r.discretization) && finite_nonnegative(&r.gpu_vs_replay));
        } else {
            assert!(p.replay.is_none(), "{p:?}");
        }
        let t = p.timing.gpu_ms.expect("lavapipe has timestamps");
        assert!(t.min > 0.0 && t.min <= t.median && t.median <= t.max);
        assert!(p.samples > 0 && p.timing.wall_ms.median > 0.0);
    }
    // Both paths are there, each slice point with its slab plan.
    let slices: Vec<_> = report.points.iter().filter(|p| p.method == "slice").collect();
    assert_eq!(slices.len(), 9);
    for p in &slices {
        let (n, d) = (p.path.slices.unwrap(), p.path.dispatches.unwrap());
        assert!(n > 0 && d >= 1 && d <= n, "{p:?}");
        assert!(p.path.slice_geometry.is_some() && p.path.accumulator.is_some());
    }
    // Object-aligned RGBA32F: one slab per voxel layer of the 12³ volume at 1 per voxel, the
    // step is the slab thickness, and the error falls with the second slice per voxel.
    let object = report.series_points("slice: object-aligned, RGBA32F, K 1024");
    assert_eq!(object.len(), 2);
    assert_eq!(object[0].path.slices, Some(12));
    assert!((object[0].step_voxels - 1.0).abs() < 1e-12 && (object[1].step_voxels - 0.5).abs() < 1e-12);
    assert!(
        object[1].error.rmse < 0.6 * object[0].error.rmse,
        "{:?}",
        object.iter().map(|p| p.error.rmse).collect::<Vec<_>>()
    );
    // Object-step slabs are labelled by the ray caster's step (not their thickness along the
    // normal), converge as it halves, and the report compares them with the ray caster there.
    let object_step = report.series_points("slice: object-step, RGBA32F, K 1024");
    assert_eq!(object_step.iter().map(|p| p.label.as_str()).collect::<Vec<_>>(), ["1", "1/2"]);
    assert!((object_step[1].step_voxels - 0.5).abs() < 1e-12);
    assert!(
        object_step[1].error.rmse < 0.6 * object_step[0].error.rmse,
        "{:?}",
        object_step.iter().map(|p| p.error.rmse).collect::<Vec<_>>()
    );
    assert!(
        report.observations.iter().any(|o| o.starts_with("Object-step slices (RGBA32F, hardware trilinear) against")),
        "{:?}",
        report.observations
    );
    // K changes the dispatches, not the image.
    let k = report.series_points("slice: object-aligned, RGBA32F, K sweep at 1 per voxel");
    assert_eq!(k.iter().map(|p| p.label.as_str()).collect::<Vec<_>>(), ["K=1", "K=all"]);
    assert_eq!((k[0].path.dispatches, k[1].path.dispatches), (Some(12), Some(1)));
    assert_eq!(k[0].error, k[1].error);
    assert_eq!(k[1].error, object[0].error);
    // An 8-bit accumulator rounded after every slab (K = 1) is worse than RGBA32F, and more
    // slabs make it worse, not better (NUMERICS.md).
    let rgba8 = report.series_points("slice: object-aligned, RGBA8, K 1");
    assert_eq!(rgba8.len(), 2);
    assert!(rgba8[1].error.rmse > 2.0 * object[1].error.rmse, "{} vs {}", rgba8[1].error.rmse, object[1].error.rmse);
    let drift: Vec<f64> = rgba8.iter().map(|p| p.accumulator_error.expect("against the RGBA32F image").rmse).collect();
    assert!(drift[0] > 0.0 && drift[1] > drift[0], "{drift:?}");
    assert!(object.iter().all(|p| p.accumulator_error.is_none()));
    // Pre-integration renders and converges too (no replay).
    let pre = report.series_points("raycast: hardware, LUT 4096, pre-integrated 256×256");
    assert_eq!(pre.len(), 2);
    assert!(pre[1].error.rmse < pre[0].error.rmse);
    // The error falls as the step halves over the first octaves (manual trilinear, no LUT or
    // threshold floor in the way), with an order near 2 already at these coarse steps.
    let manual = report.series_points("raycast: manual, LUT 4096");
    assert_eq!(manual.len(), 4);
    for pair in manual.windows(2) {
        assert!(
            pair[1].error.rmse < 0.6 * pair[0].error.rmse,
            "{:?}",
            manual.iter().map(|p| p.error.rmse).collect::<Vec<_>>()
        );
    }
    assert!(report.fronts.iter().all(|f| !f.points.is_empty()));
    assert!(!report.observations.is_empty());
    // The files hold the same numbers.
    let csv = std::fs::read_to_string(dir.join("results.csv")).unwrap();
    assert_eq!(csv.lines().count(), report.points.len() + 1);
    assert!(csv.lines().next().unwrap().contains("slices_per_dispatch,accumulator,order,slices,dispatches"));
    assert!(csv.contains("\"K=all\",1e0,") && csv.contains(",all,rgba32f,front-to-back,12,1,"), "{csv}");
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("results.json")).unwrap()).unwrap();
    assert_eq!(json["points"].as_array().unwrap().len(), report.points.len());
    let rmse0 = json["points"][0]["error"]["rmse"].as_f64().unwrap();
    assert!((rmse0 / report.points[0].error.rmse - 1.0).abs() < 1e-12);
    assert_eq!(json["points"].as_array().unwrap().iter().filter(|p| p["method"] == "slice").count(), 9);
    let summary = std::fs::read_to_string(dir.join("summary.md")).unwrap();
    assert!(summary.contains("## Observations") && summary.contains("| Δ |") && summary.contains("error_vs_time.png"));
    assert!(summary.contains("### slice: object-aligned, RGBA8, K 1") && summary.contains("| K=1 |"), "{summary}");
    assert!(summary.contains("Slices per dispatch at Δ = 1"), "{summary}");
    for png in ["error_vs_time.png", "error_vs_step.png"] {
        let img = image::open(dir.join(png)).unwrap();
        assert_eq!((img.width(), img.height()), study::plot::SIZE);
    }
    // A second run reads the reference from the cache.
    let again = study::run_study(&ctx, &scene, &points[..1], &options, &mut |_: &study::StudyProgress| {}).unwrap();
    assert!(again.reference.cached);
    assert_eq!(again.points[0].error.rmse, report.points[0].error.rmse);
    common::assert_no_validation_messages(&ctx);
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn study_command_line_quick() {
    let dir = temp_dir("cli");
    let scene = dir.join("tiny.toml");
    std::fs::write(&scene, TINY_SCENE).unwrap();
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_vkdvr"))
        .args(["study", scene.to_str().unwrap(), "-o", dir.join("out").to_str().unwrap(), "--quick", "--steps-only"])
        .env("VKDVR_VALIDATION", "required")
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    assert!(stderr.contains("validation: 0 error(s), 0 warning(s)"), "{stderr}");
    let stdout = String::from_utf8_lossy(&out.stdout);
    // --steps-only: the ray caster's two main polylines (4 steps each) and the slice path's
    // main ones (1 and 2 slices per voxel, object-step at 1 and 1/2 voxel).
    assert!(stdout.contains("12 points"), "{stdout}");
    for f in study::REPORT_FILES {
        assert!(dir.join("out").join(f).is_file(), "{f} missing; {stdout}");
    }
    // --json: the same summary as JSON.
    let json = std::process::Command::new(env!("CARGO_BIN_EXE_vkdvr"))
        .args(["--json", "study", scene.to_str().unwrap(), "-o", dir.join("json").to_str().unwrap(), "--quick"])
        .args(["--steps-only", "--path", "slice", "--no-replay"])
        .output()
        .unwrap();
    assert!(json.status.success(), "{}", String::from_utf8_lossy(&json.stderr));
    let summary: serde_json::Value = serde_json::from_slice(&json.stdout).unwrap();
    assert_eq!(summary["points"], 4, "{summary}");
    assert_eq!(summary["files"].as_array().unwrap().len(), study::REPORT_FILES.len());
    let bad = std::process::Command::new(env!("CARGO_BIN_EXE_vkdvr"))
        .args(["study", scene.to_str().unwrap(), "-o", dir.join("bad").to_str().unwrap(), "--quick", "--runs", "0"])
        .output()
        .unwrap();
    assert!(!bad.status.success());
    assert!(String::from_utf8_lossy(&bad.stderr).contains("at least one timed run"));
    std::fs::remove_dir_all(&dir).ok();
}

fn cp(value: f64, color: [f64; 3], extinction: f64) -> ControlPoint {
    ControlPoint { value, color, extinction }
}

/// Largest |GPU − replay| over RGB and alpha.
fn max_difference(gpu: &[[f32; 4]], replay: &[[f64; 4]]) -> f64 {
    gpu.iter().zip(replay).flat_map(|(g, r)| (0..4).map(move |c| (g[c] as f64 - r[c]).abs())).fold(0.0, f64::max)
}

/// With manual trilinear and a table that reproduces the transfer function (σ and colour
/// linear between knots, every knot on an entry), the GPU computes the replay's scheme but in
/// f32, reading a hardware-filtered table: what is left is f32 rounding (ray set-up, sample
/// positions, weights, exp, the colour sum) and the table filter's fixed-point weights.
///
/// Measured on lavapipe (llvmpipe 15, 8 sub-texel bits), max |GPU − replay| over RGBA:
/// 3.3e-6 at 1 and 1/4 voxel, 3.8e-6 at 1/16, 4.5e-6 at 1/64 (~60–1600 samples per ray). The
/// same to two digits with a 4097-entry table, so the table's weights are not what dominates;
/// the part that does not change with the step is f32 ray geometry (positions ~4 world units
/// from the eye carry ~2.4e-7 error, times the field's gradient), the slow growth the f32
/// colour sum. The bound asserted is 1e-5.
#[test]
fn gpu_matches_its_discrete_replay_to_f32_precision() {
    let ctx = common::context();
    let volume = builtin::marschner_lobb(20).unwrap();
    let tf = TransferFunction::from_extinction(vec![
        cp(0.0, [0.1, 0.2, 0.9], 0.0),
        cp(0.25, [0.2, 0.5, 0.9], 0.5),
        cp(0.5, [1.0, 0.8, 0.2], 6.0),
        cp(0.75, [0.9, 0.3, 0.1], 3.0),
        cp(1.0, [1.0, 1.0, 1.0], 2.0),
    ])
    .unwrap();
    let lut = 1025; // entries i/1024: every knot is one
    let resources = SceneResources::new(&ctx, &volume, &tf, lut).unwrap();
    let camera = Camera::orbit(DVec3::ZERO, 4.2, 30.0, 25.0, DVec3::Y, Projection::Perspective { fov_y_degrees: 32.0 });
    let mut caster = Renderer::new(&ctx).unwrap();
    let (w, h) = (24, 24);
    let mut measured = Vec::new();
    for step in [1.0, 0.25, 1.0 / 16.0, 1.0 / 64.0] {
        let settings = RenderSettings {
            step: StepSize::Voxels(step),
            early_termination: None,
            filtering: Filtering::Manual,
            lut_resolution: lut,
            background: [0.05, 0.05, 0.1],
            ..RenderSettings::default()
        };
        let gpu = caster.render(&RenderPath::RayCast, &resources, &camera, &settings, w, h).unwrap();
        let table = replay_raycast(&volume, &tf, &camera, w, h, &settings, TfMode::LookupTable).unwrap();
        let exact = replay_raycast(&volume, &tf, &camera, w, h, &settings, TfMode::Exact).unwrap();
        // The table is the transfer function here: the two replays agree to f32 entries.
        let table_vs_exact =
            table.iter().zip(&exact).flat_map(|(a, b)| (0..4).map(move |c| (a[c] - b[c]).abs())).fold(0.0, f64::max);
        assert!(table_vs_exact < 1e-6, "step {step}: table and exact replays differ by {table_vs_exact:e}");
        let d = max_difference(&gpu.pixels, &table);
        measured.push((step, d));
        assert!(gpu.pixels.iter().any(|p| p[3] > 0.5), "the volume should cover part of the image");
    }
    eprintln!("gpu_matches_its_discrete_replay_to_f32_precision: max |GPU - replay| per step {measured:?}");
    for &(step, d) in &measured {
        assert!(d < 1e-5, "step {step}: GPU and replay differ by {d:e} ({measured:?})");
    }
    common::assert_no_validation_messages(&ctx);
}

/// On a smooth scene (a Gaussian blob, σ and colour linear in the value, manual trilinear, an
/// exact table) midpoint sampling is second order: the GPU's RMSE against the f64 reference
/// falls by 4 per halving while it stays well above the f32 floor (~1e-6).
#[test]
fn gpu_observed_order_on_a_smooth_scene_is_two() {
    let ctx = common::context();
    let (volume, tf, resources, camera) = common::smooth_blob(&ctx);
    let (w, h) = (24, 24);
    let background = [0.0; 3];
    let reference = render_image(&volume, &tf, &camera, w, h, background, 1e-10).unwrap();
    let mut caster = Renderer::new(&ctx).unwrap();
    let steps = [2.0, 1.0, 0.5, 0.25];
    let rmse: Vec<f64> = steps
        .iter()
        .map(|&step| {
            let settings = RenderSettings {
                step: StepSize::Voxels(step),
                early_termination: None,
                filtering: Filtering::Manual,
                lut_resolution: 2,
                background,
                ..RenderSettings::default()
            };
            let out = caster.render(&RenderPath::RayCast, &resources, &camera, &settings, w, h).unwrap();
            ErrorMetrics::compare(&out.pixels, &reference).rmse
        })
        .collect();
    let orders: Vec<f64> = (1..steps.len())
        .map(|i| study::observed_order(steps[i - 1], rmse[i - 1], steps[i], rmse[i]).unwrap())
        .collect();
    eprintln!("gpu_observed_order_on_a_smooth_scene_is_two: rmse {rmse:?}, orders {orders:?}");
    assert!(rmse[rmse.len() - 1] > 1e-5, "the finest step must stay above the f32 floor: {rmse:?}");
    for &p in &orders {
        assert!((p - 2.0).abs() < 0.25, "orders {orders:?}, rmse {rmse:?}");
    }
    common::assert_no_validation_messages(&ctx);
}
