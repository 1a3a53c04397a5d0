//! The stability matrix on the default device, validation required: the reduced matrix (every
//! case kind at tiny sizes) must pass, and each fix the matrix led to has its own test, which
//! runs the cases that failed before it.

mod common;

use vkdvr::stress::{cases, run_case, run_matrix, CaseResult, MatrixOptions};

fn options(ctx: &vkdvr::vk::GpuContext) -> MatrixOptions {
    let limits = &ctx.device_info().limits;
    MatrixOptions::reduced(limits.max_image_dimension3_d, limits.sub_texel_precision_bits)
}

/// Runs the reduced matrix's cases whose names start with `prefix` (at least one), and fails
/// on any counted path that does not pass.
fn run_cases(prefix: &str) -> Vec<CaseResult> {
    run_cases_of(prefix, false)
}

/// [`run_cases`] on the full matrix (`full`) or the reduced one.
fn run_cases_of(prefix: &str, full: bool) -> Vec<CaseResult> {
    let ctx = common::context();
    let mut options = options(&ctx);
    options.reduced = !full;
    let list = cases(&options).unwrap();
    let selected: Vec<_> = list.iter().filter(|c| c.name.starts_with(prefix)).collect();
    assert!(!selected.is_empty(), "no case named {prefix}…");
    let results: Vec<CaseResult> = selected.iter().map(|c| run_case(&ctx, c).unwrap()).collect();
    let failures: Vec<String> = results
        .iter()
        .flat_map(|r| {
            r.paths.iter().filter(|p| p.counted && !p.pass).map(move |p| {
                format!(
                    "{} / {}: error {:?} ratio {:?} finite {} ({})",
                    r.name, p.path, p.max_error, p.worst_ratio, p.finite, p.note
                )
            })
        })
        .collect();
    assert!(failures.is_empty(), "{}", failures.join("\n"));
    common::assert_no_validation_messages(&ctx);
    results
}

#[test]
fn reduced_stability_matrix_passes() {
    let ctx = common::context();
    let report = run_matrix(&ctx, &options(&ctx), |_, _, _| {}).unwrap();
    // VKDVR_STRESS_REPORT=path writes the Markdown report there (for looking at a failure).
    if let Some(path) = std::env::var_os("VKDVR_STRESS_REPORT") {
        std::fs::write(&path, report.to_markdown()).unwrap();
    }
    assert!(report.all_finite(), "non-finite pixels:\n{}", report.failures().join("\n"));
    assert!(report.failures().is_empty(), "failures:\n{}", report.failures().join("\n"));
    common::assert_no_validation_messages(&ctx);
}

/// σ = +∞ (SIGMA_MAX in the table) over long segments or many of them: σ·len and the summed τ
/// overflowed f32, and inf − inf in the compensated sum gave NaN pixels on both paths.
#[test]
fn opaque_media_at_world_scale_1e6_stay_finite() {
    let results = run_cases("σ = +∞ at world scale 1e6");
    assert!(results.iter().all(|r| r.paths.iter().all(|p| p.finite)));
}

/// Lavapipe ends all loops of a shader invocation after 65535 iterations in total, silently:
/// rays of 1e5 segments (and slice dispatches of more than 65535 slices) stopped part-way.
#[test]
fn rays_longer_than_the_loop_budget_are_complete() {
    for r in run_cases("τ = 1 slab, N = 1e5") {
        for p in r.paths.iter().filter(|p| p.counted) {
            // Every pixel took every one of its 1e5 segments.
            assert_eq!(p.samples, 4 * 100_000, "{} / {}", r.name, p.path);
        }
    }
}

/// Beyond what unrolling fits in lavapipe's loop budget, a ray is refused rather than cut short
/// (before the fix it rendered, with the ray stopped after 65535 segments).
#[test]
fn rays_beyond_the_unrolled_budget_are_refused_where_the_driver_limits_loops() {
    use glam::DVec3;
    use vkdvr::render::{RenderPath, Renderer, SceneResources};
    use vkdvr::scene::{builtin, Camera, Projection, RenderSettings, StepSize, TransferFunction};
    let ctx = common::context();
    if ctx.device_info().loop_iteration_limit().is_none() {
        return;
    }
    let volume = builtin::constant([2, 2, 2], [1.0; 3], 0.5).unwrap();
    let tf = TransferFunction::constant([0.8; 3], 0.5).unwrap();
    let resources = SceneResources::new(&ctx, &volume, &tf, 16).unwrap();
    let camera = Camera::look_at(DVec3::Z * 5.0, DVec3::ZERO, DVec3::Y, Projection::Orthographic { height: 1.0 });
    let settings = RenderSettings { step: StepSize::World(2.0 / 8e6), early_termination: None, ..Default::default() };
    let err =
        Renderer::new(&ctx).unwrap().render(&RenderPath::RayCast, &resources, &camera, &settings, 2, 2).unwrap_err();
    assert!(matches!(err, vkdvr::Error::TooLarge { .. }), "{err}");
    common::assert_no_validation_messages(&ctx);
}

/// With 1e6 segments each colour term is ~1e-6 of the sum: plain f32 addition lost 3.6e-4 of
/// the pixel (with T itself exact to 2e-7 by the compensated optical depth).
#[test]
fn a_million_segments_keep_the_colour_to_f32() {
    for r in run_cases_of("τ = 1 slab, N = 1e6", true) {
        let p = r.paths.iter().find(|p| p.path == "raycast").unwrap();
        assert!(p.max_error.unwrap() < 1e-6, "{:?}", p.max_error);
    }
}

/// Ray parameters measured from a distant eye carried its distance: f32 lengths inside the box
/// lost ~1e-3 (and the pixel ~1e-3 of its value).
#[test]
fn distant_cameras_keep_the_length_inside_the_box() {
    run_cases("distant");
}

/// A transfer function whose domain width's reciprocal is not a normal f32 cannot be mapped to
/// the table on the GPU: it must be refused, not rendered as garbage.
#[test]
fn transfer_functions_the_gpu_cannot_map_are_refused() {
    run_cases("TF domain of denormal width");
}

/// The slice path ignored the crop box (found by the matrix on the branch; the slice path now
/// implements it): both paths must give the closed form over the box ∩ crop box.
#[test]
fn both_paths_honour_the_crop_box() {
    for r in run_cases("cropped slab") {
        assert!(r.paths.iter().any(|p| p.path.starts_with("slice")) && r.paths.iter().all(|p| p.pass));
    }
}
