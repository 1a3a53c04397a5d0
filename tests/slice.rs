//! Slice compositor against closed forms and against the ray caster, on the default device
//! with the validation layer required and silent.

mod common;

use std::sync::Arc;

use glam::DVec3;
use vkdvr::render::{
    image_difference, AccumulatorFormat, RenderOutput, RenderPath, Renderer, SceneResources, SliceGeometry, SliceOrder,
    SliceSettings,
};
use vkdvr::scene::{
    builtin, intersect_box, Camera, Filtering, Projection, RenderSettings, StepSize, TransferFunction, Volume,
    VoxelData,
};
use vkdvr::vk::{ContextOptions, GpuContext, TransferMode, Validation};

const BACKGROUND: [f64; 3] = [0.2, 0.3, 0.4];

fn exact_settings(step: f64) -> RenderSettings {
    RenderSettings {
        step: StepSize::World(step),
        early_termination: None,
        background: BACKGROUND,
        ..RenderSettings::default()
    }
}

fn slicing(geometry: SliceGeometry, order: SliceOrder, k: u32) -> SliceSettings {
    SliceSettings { geometry, order, slices_per_dispatch: k, accumulator: AccumulatorFormat::Rgba32F }
}

/// Largest error against `I = c (1 − e^(−σL)) + e^(−σL) bg`, `a = 1 − e^(−σL)`, with L the f64
/// length of each pixel's ray inside the box (after the near plane).
fn closed_form_error(out: &RenderOutput, volume: &Volume, camera: &Camera, color: [f64; 3], sigma: f64) -> f64 {
    let frame = camera.frame().unwrap();
    let (bmin, bmax) = volume.world_box();
    let mut worst = 0.0f64;
    for y in 0..out.height {
        for x in 0..out.width {
            let ray = camera.pixel_ray(&frame, x, y, out.width, out.height);
            let length = intersect_box(&ray, bmin, bmax).map_or(0.0, |(t0, t1)| t1 - t0);
            let t = if sigma.is_infinite() {
                if length > 0.0 {
                    0.0
                } else {
                    1.0
                }
            } else {
                (-sigma * length).exp()
            };
            let p = out.pixel(x, y);
            for c in 0..3 {
                worst = worst.max((p[c] as f64 - (color[c] * (1.0 - t) + t * BACKGROUND[c])).abs());
            }
            worst = worst.max((p[3] as f64 - (1.0 - t)).abs());
        }
    }
    worst
}

fn look(eye: DVec3, projection: Projection) -> Camera {
    let up = if eye.normalize().y.abs() > 0.99 { DVec3::Z } else { DVec3::Y };
    Camera::look_at(eye, DVec3::ZERO, up, projection)
}

/// The views of the closed-form sweep: exactly on axes, exactly on 45° face and body diagonals
/// (axis ties), near those, and near grazing (rays almost parallel to box faces), for both
/// projections; plus perspective cameras close to and inside the box.
fn sweep_cameras() -> Vec<(String, Camera)> {
    let d = 4.0;
    let eyes: Vec<(&str, DVec3)> = vec![
        ("+z", DVec3::new(0.0, 0.0, d)),
        ("-x", DVec3::new(-d, 0.0, 0.0)),
        ("+y", DVec3::new(0.0, d, 0.0)),
        ("45 xz", DVec3::new(d, 0.0, d)),
        ("45 yz", DVec3::new(0.0, -d, d)),
        ("diagonal", DVec3::new(d, d, d)),
        ("near 45", DVec3::new(d, 0.0, d * (1.0 + 1e-4))),
        ("grazing z", DVec3::new(d * 1e-3, d * 2e-4, d)),
        ("grazing x", DVec3::new(d, -d * 5e-4, d * 1e-3)),
    ];
    let mut cameras = Vec::new();
    for (name, eye) in &eyes {
        cameras.push((format!("ortho {name}"), look(*eye, Projection::Orthographic { height: 2.6 })));
        cameras.push((format!("persp {name}"), look(*eye, Projection::Perspective { fov_y_degrees: 45.0 })));
    }
    cameras.push((
        "persp wide close".into(),
        look(DVec3::new(0.5, 0.4, 1.9), Projection::Perspective { fov_y_degrees: 120.0 }),
    ));
    cameras.push((
        "persp inside".into(),
        Camera::look_at(
            DVec3::new(0.1, -0.2, 0.15),
            DVec3::new(0.5, 0.1, -1.0),
            DVec3::Y,
            Projection::Perspective { fov_y_degrees: 150.0 },
        ),
    ));
    cameras.push((
        "persp inside near".into(),
        Camera {
            near: 0.3,
            ..Camera::look_at(
                DVec3::new(-0.3, 0.2, 0.0),
                DVec3::new(1.0, 0.0, 0.2),
                DVec3::Y,
                Projection::Perspective { fov_y_degrees: 90.0 },
            )
        },
    ));
    cameras
}

#[test]
fn constant_slab_matches_closed_form_at_every_angle() {
    let ctx = common::context();
    // An anisotropic box, 1.8 × 1.25 × 1.4.
    let volume = builtin::constant([6, 5, 4], [0.3, 0.25, 0.35], 0.5).unwrap();
    let color = [0.8, 0.5, 0.1];
    let mut compositor = Renderer::new(&ctx).unwrap();
    let geometries = [
        SliceGeometry::ObjectAligned { slices_per_voxel: 1 },
        SliceGeometry::ObjectAligned { slices_per_voxel: 2 },
        SliceGeometry::ObjectAlignedAtStep,
        SliceGeometry::ViewAligned,
    ];
    let mut worst = 0.0f64;
    let mut renders = 0;
    for (sigma, cameras) in [(1.7, sweep_cameras()), (1e-3, sweep_cameras()), (f64::INFINITY, sweep_cameras())] {
        let tf = TransferFunction::constant(color, sigma).unwrap();
        let resources = SceneResources::new(&ctx, &volume, &tf, 16).unwrap();
        for (i, (name, camera)) in cameras.iter().enumerate() {
            // Opaque slabs only where no pixel centre can sit on a silhouette edge.
            if sigma.is_infinite() && !name.starts_with("ortho") {
                continue;
            }
            for (g, geometry) in geometries.iter().enumerate() {
                for order in [SliceOrder::FrontToBack, SliceOrder::BackToFront] {
                    let k = [1, 3, SliceSettings::WHOLE_VOLUME][(i + g) % 3];
                    let out = compositor
                        .render(
                            &RenderPath::Slices(slicing(*geometry, order, k)),
                            &resources,
                            camera,
                            &exact_settings(0.07),
                            13,
                            11,
                        )
                        .unwrap();
                    let err = closed_form_error(&out, &volume, camera, color, sigma);
                    assert!(err < 1e-5, "{name}, {geometry:?}, {order:?}, K={k}, sigma {sigma}: error {err:.3e}");
                    worst = worst.max(err);
                    renders += 1;
                }
            }
        }
    }
    println!("closed form: {renders} renders, worst error {worst:.2e}");
    common::assert_no_validation_messages(&ctx);
}

#[test]
fn tall_images_composite_every_pixel_once() {
    // The workgroup rows of a dispatch are permuted over its rectangle's tile rows (common.glsl
    // spread_tile_row). The eye is inside the box, so every pixel's ray meets the volume and the
    // rectangle is the whole image: 3, 5, 9, 17 and 33 rows of tiles, several dispatches a frame
    // (K = 3), every geometry; each pixel must still be its own ray's closed form.
    let ctx = common::context();
    let volume = builtin::constant([6, 5, 4], [0.3, 0.25, 0.35], 0.5).unwrap();
    let (color, sigma) = ([0.8, 0.5, 0.1], 1.7);
    let tf = TransferFunction::constant(color, sigma).unwrap();
    let resources = SceneResources::new(&ctx, &volume, &tf, 16).unwrap();
    let mut compositor = Renderer::new(&ctx).unwrap();
    let camera = Camera::look_at(
        DVec3::new(0.2, -0.1, 0.3),
        DVec3::new(-1.0, 0.5, -2.0),
        DVec3::Y,
        Projection::Perspective { fov_y_degrees: 70.0 },
    );
    for geometry in [
        SliceGeometry::ObjectAligned { slices_per_voxel: 1 },
        SliceGeometry::ObjectAlignedAtStep,
        SliceGeometry::ViewAligned,
    ] {
        for (w, h) in [(3, 23), (2, 40), (5, 72), (1, 136), (2, 257)] {
            let path = RenderPath::Slices(slicing(geometry, SliceOrder::FrontToBack, 3));
            let out = compositor.render(&path, &resources, &camera, &exact_settings(0.07), w, h).unwrap();
            let err = closed_form_error(&out, &volume, &camera, color, sigma);
            assert!(err < 1e-5, "{geometry:?} at {w}x{h}: error {err:.3e}");
        }
    }
    common::assert_no_validation_messages(&ctx);
}

/// A smooth transfer function over Marschner–Lobb's [0, 1] values.
fn marschner_lobb_tf() -> TransferFunction {
    use vkdvr::scene::ControlPoint;
    TransferFunction::from_extinction(vec![
        ControlPoint { value: 0.0, color: [0.1, 0.2, 0.9], extinction: 0.0 },
        ControlPoint { value: 0.5, color: [0.9, 0.5, 0.1], extinction: 1.5 },
        ControlPoint { value: 1.0, color: [1.0, 1.0, 1.0], extinction: 3.0 },
    ])
    .unwrap()
}

fn marschner_lobb_cameras() -> [Camera; 2] {
    [
        Camera::orbit(DVec3::ZERO, 4.0, 30.0, 20.0, DVec3::Y, Projection::Orthographic { height: 3.6 }),
        Camera::orbit(DVec3::ZERO, 4.0, 60.0, -25.0, DVec3::Y, Projection::Perspective { fov_y_degrees: 45.0 }),
    ]
}

#[test]
fn orders_and_slab_sizes_agree() {
    let ctx = common::context();
    let volume = builtin::marschner_lobb(40).unwrap();
    let resources = SceneResources::new(&ctx, &volume, &marschner_lobb_tf(), 1024).unwrap();
    let mut compositor = Renderer::new(&ctx).unwrap();
    let settings = exact_settings(0.04);
    let mut worst_order = 0.0f64;
    for camera in marschner_lobb_cameras() {
        for geometry in [SliceGeometry::ObjectAligned { slices_per_voxel: 1 }, SliceGeometry::ViewAligned] {
            let reference = compositor
                .render(
                    &RenderPath::Slices(slicing(geometry, SliceOrder::FrontToBack, 1)),
                    &resources,
                    &camera,
                    &settings,
                    24,
                    20,
                )
                .unwrap();
            // The RGBA32F state (colour, tau, compensation) is stored exactly between dispatches,
            // so the slab size K does not change a single bit.
            for k in [5, SliceSettings::WHOLE_VOLUME] {
                let out = compositor
                    .render(
                        &RenderPath::Slices(slicing(geometry, SliceOrder::FrontToBack, k)),
                        &resources,
                        &camera,
                        &settings,
                        24,
                        20,
                    )
                    .unwrap();
                assert_eq!(out.pixels, reference.pixels, "{geometry:?} K={k}");
                assert_eq!(out.samples, reference.samples);
            }
            // Back to front composites the same segments in the other order: equal to rounding.
            for k in [1, 7, SliceSettings::WHOLE_VOLUME] {
                let out = compositor
                    .render(
                        &RenderPath::Slices(slicing(geometry, SliceOrder::BackToFront, k)),
                        &resources,
                        &camera,
                        &settings,
                        24,
                        20,
                    )
                    .unwrap();
                assert_eq!(out.samples, reference.samples);
                let (_, max) = image_difference(&out.pixels, &reference.pixels);
                let alpha =
                    out.pixels.iter().zip(&reference.pixels).map(|(a, b)| (a[3] - b[3]).abs()).fold(0.0, f32::max);
                assert!(
                    max < 2e-6 && alpha < 2e-6,
                    "{geometry:?} K={k}: back to front differs by {max:.2e} (alpha {alpha:.2e})"
                );
                worst_order = worst_order.max(max);
            }
        }
    }
    println!("front to back vs back to front: max difference {worst_order:.2e}");
    common::assert_no_validation_messages(&ctx);
}

/// Differences (RMSE, max) between slice compositing and ray casting at three refinement levels
/// of each geometry: view-aligned spacing Δ against ray step Δ, and r slices per voxel against
/// ray step `spacing / r`.
fn refinement_differences(
    ctx: &Arc<GpuContext>,
    resources: &SceneResources,
    camera: &Camera,
    base: &RenderSettings,
    voxel: f64,
    size: (u32, u32),
) -> [Vec<(f64, f64)>; 2] {
    let mut caster = Renderer::new(ctx).unwrap();
    let mut compositor = Renderer::new(ctx).unwrap();
    let mut view_aligned = Vec::new();
    let mut object_aligned = Vec::new();
    for level in 0..3 {
        let r = 1u32 << level;
        let step = 2.0 * voxel / r as f64;
        let settings = RenderSettings { step: StepSize::World(step), ..base.clone() };
        let ray = caster.render(&RenderPath::RayCast, resources, camera, &settings, size.0, size.1).unwrap();
        let va = compositor
            .render(
                &RenderPath::Slices(SliceSettings { geometry: SliceGeometry::ViewAligned, ..SliceSettings::default() }),
                resources,
                camera,
                &settings,
                size.0,
                size.1,
            )
            .unwrap();
        view_aligned.push(image_difference(&va.pixels, &ray.pixels));
        let settings = RenderSettings { step: StepSize::World(voxel / r as f64), ..base.clone() };
        let ray = caster.render(&RenderPath::RayCast, resources, camera, &settings, size.0, size.1).unwrap();
        let oa = compositor
            .render(
                &RenderPath::Slices(SliceSettings {
                    geometry: SliceGeometry::ObjectAligned { slices_per_voxel: r },
                    ..SliceSettings::default()
                }),
                resources,
                camera,
                &settings,
                size.0,
                size.1,
            )
            .unwrap();
        object_aligned.push(image_difference(&oa.pixels, &ray.pixels));
    }
    [view_aligned, object_aligned]
}

/// Both paths are midpoint rules on different sample grids, so their difference is O(Δ²): each
/// halving must cut the RMSE by at least 2.5× (4× in theory), down to `final_rmse` / `final_max`.
fn assert_tightens(what: &str, levels: &[(f64, f64)], final_rmse: f64, final_max: f64) {
    println!(
        "{what}: {}",
        levels.iter().map(|(r, m)| format!("rmse {r:.2e} max {m:.2e}")).collect::<Vec<_>>().join(" | ")
    );
    for pair in levels.windows(2) {
        assert!(pair[1].0 < pair[0].0 / 2.5, "{what}: RMSE {:.3e} -> {:.3e} does not tighten", pair[0].0, pair[1].0);
    }
    let (rmse, max) = levels[levels.len() - 1];
    assert!(rmse < final_rmse && max < final_max, "{what}: finest level rmse {rmse:.3e}, max {max:.3e}");
}

#[test]
fn agrees_with_ray_caster_on_marschner_lobb() {
    let ctx = common::context();
    let volume = builtin::marschner_lobb(40).unwrap();
    let resources = SceneResources::new(&ctx, &volume, &marschner_lobb_tf(), 1024).unwrap();
    // Manual trilinear in both paths: the comparison then has an f32 floor. With the sampler's
    // filter (lavapipe: 8 sub-texel bits) the two paths sample different positions of a
    // quantized reconstruction, and on brainsmall the difference stalls near RMSE 3e-4.
    let base = RenderSettings { filtering: Filtering::Manual, ..exact_settings(0.1) };
    for (camera, name) in marschner_lobb_cameras().iter().zip(["ortho", "persp"]) {
        let [va, oa] = refinement_differences(&ctx, &resources, camera, &base, 0.05, (32, 32));
        assert_tightens(&format!("ML {name} view-aligned Δ = 0.1, 0.05, 0.025"), &va, 5e-4, 4e-3);
        assert_tightens(&format!("ML {name} object-aligned r = 1, 2, 4"), &oa, 3e-4, 2.5e-3);
    }
    common::assert_no_validation_messages(&ctx);
}

fn brainsmall() -> Volume {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../shared/data/brainsmall_128x128x84_uint8.raw");
    let bytes = std::fs::read(path).unwrap_or_else(|e| panic!("{path}: {e}"));
    Volume::new("brainsmall", [128, 128, 84], [1.0; 3], VoxelData::U8(bytes)).unwrap()
}

fn brainsmall_tf() -> TransferFunction {
    TransferFunction::from_opacity(
        &[(0.0, [0.0; 3], 0.0), (40.0, [0.9, 0.6, 0.5], 0.02), (202.0, [1.0, 1.0, 1.0], 0.2)],
        1.0,
    )
    .unwrap()
}

#[test]
fn agrees_with_ray_caster_on_a_real_volume() {
    let ctx = common::context();
    let volume = brainsmall();
    let resources = SceneResources::new(&ctx, &volume, &brainsmall_tf(), 1024).unwrap();
    let base = RenderSettings { background: [0.0; 3], filtering: Filtering::Manual, ..exact_settings(1.0) };
    let cameras = [
        Camera::orbit(DVec3::ZERO, 300.0, 35.0, 25.0, -DVec3::Y, Projection::Orthographic { height: 190.0 }),
        Camera::orbit(DVec3::ZERO, 300.0, -70.0, 10.0, -DVec3::Y, Projection::Perspective { fov_y_degrees: 38.0 }),
    ];
    for (camera, name) in cameras.iter().zip(["ortho", "persp"]) {
        let [va, oa] = refinement_differences(&ctx, &resources, camera, &base, 1.0, (40, 40));
        assert_tightens(&format!("brainsmall {name} view-aligned Δ = 2, 1, 0.5"), &va, 4e-4, 5e-3);
        assert_tightens(&format!("brainsmall {name} object-aligned r = 1, 2, 4"), &oa, 2e-4, 2e-3);
    }
    common::assert_no_validation_messages(&ctx);
}

// ---- Accumulator precision ----------------------------------------------------------------

/// How a device may round a float to a storage format (Vulkan allows either for these
/// conversions: "one of the two closest values").
#[derive(Debug, Clone, Copy, PartialEq)]
enum Rounding {
    Nearest,
    TowardZero,
}

/// Rounds a non-negative `x` to UNORM8 (clamped) or to a normal half-precision float.
fn round_to(format: AccumulatorFormat, rounding: Rounding, x: f32) -> f32 {
    let x = x.max(0.0) as f64;
    let r = |v: f64| if rounding == Rounding::Nearest { v.round_ties_even() } else { v.trunc() };
    match format {
        AccumulatorFormat::Rgba8 => (r(x.min(1.0) * 255.0) / 255.0) as f32,
        AccumulatorFormat::Rgba16F => {
            if x == 0.0 {
                return 0.0;
            }
            // 11 significant bits for normal halves; every value here is above 2^-14.
            let exponent = ((x.to_bits() >> 52) & 0x7ff) as i32 - 1023;
            let ulp = 2f64.powi(exponent - 10);
            (r(x / ulp) * ulp) as f32
        }
        AccumulatorFormat::Rgba32F => x as f32,
    }
}

/// Host replay of the shader's recurrence with K = 1 for N equal segments of a slab of colour
/// `c`, total optical depth `tau`, black background: f32 arithmetic, the state rounded to the
/// accumulator after every slice but the last (whose result goes to the RGBA32F result image).
fn replay(format: AccumulatorFormat, rounding: Rounding, order: SliceOrder, n: u32, c: f32, tau: f32) -> f32 {
    let x = tau / n as f32;
    let alpha = 1.0 - (-x).exp();
    let (mut color, mut transmittance) = (0.0f32, 1.0f32);
    for i in 0..n {
        match order {
            SliceOrder::BackToFront => color += alpha * (c - color),
            SliceOrder::FrontToBack => color += transmittance * alpha * c,
        }
        transmittance *= (-x).exp();
        if i + 1 < n {
            color = round_to(format, rounding, color);
            transmittance = round_to(format, rounding, transmittance);
        }
    }
    color
}

/// NUMERICS.md's table (back to front, round to nearest, c = 0.8, τ = 3) at 64, 256, 1024 slices.
const NUMERICS_TABLE: [(AccumulatorFormat, [f64; 3]); 2] =
    [(AccumulatorFormat::Rgba8, [6e-4, -0.125, -0.627]), (AccumulatorFormat::Rgba16F, [8e-5, -2.8e-3, -4.3e-2])];

#[test]
fn accumulator_precision_follows_the_numerics_table() {
    let ctx = common::context();
    // A 1-unit slab along z, 16 voxel layers; r slices per voxel give N = 16 r slices.
    let volume = builtin::constant([2, 2, 16], [0.25, 0.25, 1.0 / 16.0], 0.5).unwrap();
    let (c, tau) = (0.8f32, 3.0f32);
    let tf = TransferFunction::constant([c as f64; 3], tau as f64).unwrap();
    let resources = SceneResources::new(&ctx, &volume, &tf, 16).unwrap();
    let camera =
        Camera::look_at(DVec3::new(0.0, 0.0, 3.0), DVec3::ZERO, DVec3::Y, Projection::Orthographic { height: 0.4 });
    let settings = RenderSettings { early_termination: None, background: [0.0; 3], ..RenderSettings::default() };
    let exact = c as f64 * (1.0 - (-(tau as f64)).exp());
    let mut compositor = Renderer::new(&ctx).unwrap();
    let mut report = Vec::new();
    for order in [SliceOrder::BackToFront, SliceOrder::FrontToBack] {
        for format in [AccumulatorFormat::Rgba32F, AccumulatorFormat::Rgba16F, AccumulatorFormat::Rgba8] {
            let mut errors = [0.0f64; 3];
            let mut roundings = vec![Rounding::Nearest, Rounding::TowardZero];
            for (i, n) in [64u32, 256, 1024].into_iter().enumerate() {
                let geometry = SliceGeometry::ObjectAligned { slices_per_voxel: n / 16 };
                let slices = SliceSettings { geometry, order, slices_per_dispatch: 1, accumulator: format };
                let out = compositor.render(&RenderPath::Slices(slices), &resources, &camera, &settings, 4, 4).unwrap();
                assert_eq!(out.samples, 16 * n as u64);
                let value = out.pixel(1, 2)[0];
                assert!(out.pixels.iter().all(|p| p[0] == value), "{format:?} {order:?} N={n}: pixels differ");
                errors[i] = value as f64 - exact;
                if format == AccumulatorFormat::Rgba32F {
                    assert!(errors[i].abs() < 1e-5, "RGBA32F {order:?} N={n}: error {:.3e}", errors[i]);
                    continue;
                }
                // The GPU must follow the replay under one rounding at every N, within two steps
                // of the format (f32 rounding of segment lengths can flip a rounding decision).
                let step = if format == AccumulatorFormat::Rgba8 { 2.0 / 255.0 } else { 2.0 * exact / 2048.0 };
                roundings.retain(|&r| (replay(format, r, order, n, c, tau) as f64 - value as f64).abs() < step);
            }
            report.push(format!(
                "{format:?} {order:?}: N = 64, 256, 1024 -> {:+.3e} {:+.3e} {:+.3e}{}",
                errors[0],
                errors[1],
                errors[2],
                if format == AccumulatorFormat::Rgba32F {
                    String::new()
                } else {
                    format!(" (device rounding {roundings:?})")
                }
            ));
            if format == AccumulatorFormat::Rgba32F {
                continue;
            }
            assert!(!roundings.is_empty(), "{format:?} {order:?}: {errors:?} matches no replay");
            // More slices make a low-precision accumulator worse, not better.
            assert!(errors[2] < errors[1] && errors[1] < 0.0 && errors[2] > -exact, "{format:?} {order:?}: {errors:?}");
            let table = NUMERICS_TABLE.iter().find(|(f, _)| *f == format).map(|(_, t)| t);
            if let (SliceOrder::BackToFront, Some(table)) = (order, table) {
                for (e, t) in errors.iter().zip(table) {
                    if roundings.contains(&Rounding::Nearest) {
                        // The table's own scheme and rounding: its sign and size, within half
                        // its value or two steps of the format.
                        let slack =
                            (0.5 * t.abs()).max(if format == AccumulatorFormat::Rgba8 { 2.0 / 255.0 } else { 2e-4 });
                        assert!((e - t).abs() < slack, "{format:?} back to front: {e:.3e} vs table {t:.3e}");
                    } else {
                        // Rounding toward zero biases every store downwards: worse than the table.
                        assert!(*e < 0.0 && *e <= t + 1e-4, "{format:?} back to front: {e:.3e} vs table {t:.3e}");
                    }
                }
            }
        }
    }
    println!("{}", report.join("\n"));
    common::assert_no_validation_messages(&ctx);
}

// ---- Screen rectangle, sample counts, early termination, synchronization ------------------

#[test]
fn only_the_projected_box_is_dispatched_and_samples_are_counted() {
    let ctx = common::context();
    let volume = builtin::constant([4, 4, 8], [0.25, 0.25, 0.25], 0.5).unwrap();
    let tf = TransferFunction::constant([0.8, 0.5, 0.1], 1.0).unwrap();
    let resources = SceneResources::new(&ctx, &volume, &tf, 16).unwrap();
    let mut compositor = Renderer::new(&ctx).unwrap();
    // Looking down z at a 1 × 1 face in a 4-unit-wide image: the face covers a quarter.
    let camera = look(DVec3::new(0.0, 0.0, 5.0), Projection::Orthographic { height: 4.0 });
    for geometry in [SliceGeometry::ObjectAligned { slices_per_voxel: 3 }, SliceGeometry::ViewAligned] {
        let out = compositor
            .render(
                &RenderPath::Slices(slicing(geometry, SliceOrder::FrontToBack, 4)),
                &resources,
                &camera,
                &exact_settings(0.1),
                32,
                32,
            )
            .unwrap();
        let plan = *out.plan.slabs().unwrap();
        assert_eq!(plan.slices, if geometry == SliceGeometry::ViewAligned { 20 } else { 24 });
        assert_eq!(plan.rect.pixel_count(), 10 * 10, "{:?}", plan.rect);
        // Outside the box: exactly the background, transparent, no samples; inside: every slice.
        let mut covered = 0;
        for y in 0..32 {
            for x in 0..32 {
                let p = out.pixel(x, y);
                let inside = (12..20).contains(&x) && (12..20).contains(&y);
                if inside {
                    covered += 1;
                    assert!(p[3] > 0.5, "({x}, {y}) {p:?}");
                } else {
                    let bg = [BACKGROUND[0] as f32, BACKGROUND[1] as f32, BACKGROUND[2] as f32, 0.0];
                    assert_eq!(p, bg, "({x}, {y})");
                }
            }
        }
        assert_eq!(out.samples, covered * plan.slices as u64);
    }
    // Looking away from the volume: nothing is dispatched, the image is the background.
    let away = Camera::look_at(DVec3::new(0.0, 0.0, 5.0), DVec3::new(0.0, 0.0, 9.0), DVec3::Y, camera.projection);
    let out = compositor
        .render(&RenderPath::Slices(SliceSettings::default()), &resources, &away, &exact_settings(0.1), 8, 8)
        .unwrap();
    assert_eq!((out.plan.slabs().unwrap().dispatches, out.samples), (0, 0));
    assert!(out.pixels.iter().all(|p| p[3] == 0.0 && (p[0] - 0.2).abs() < 1e-7));
    // Jitter is refused rather than ignored.
    let jittered = RenderSettings { jitter_seed: Some(1), ..exact_settings(0.1) };
    assert!(compositor
        .render(&RenderPath::Slices(SliceSettings::default()), &resources, &camera, &jittered, 8, 8)
        .is_err());
    common::assert_no_validation_messages(&ctx);
}

#[test]
fn early_termination_skips_finished_pixels_within_its_bound() {
    let ctx = common::context();
    let volume = builtin::marschner_lobb(40).unwrap();
    let tf = {
        use vkdvr::scene::ControlPoint;
        TransferFunction::from_extinction(vec![
            ControlPoint { value: 0.0, color: [0.2, 0.3, 0.9], extinction: 2.0 },
            ControlPoint { value: 1.0, color: [1.0, 0.9, 0.8], extinction: 30.0 },
        ])
        .unwrap()
    };
    let resources = SceneResources::new(&ctx, &volume, &tf, 1024).unwrap();
    let mut compositor = Renderer::new(&ctx).unwrap();
    let camera = marschner_lobb_cameras()[0];
    let epsilon = 1.0 / 510.0;
    for k in [1, 16] {
        let slices = slicing(SliceGeometry::ObjectAligned { slices_per_voxel: 1 }, SliceOrder::FrontToBack, k);
        let full =
            compositor.render(&RenderPath::Slices(slices), &resources, &camera, &exact_settings(0.05), 24, 24).unwrap();
        let settings = RenderSettings { early_termination: Some(epsilon), ..exact_settings(0.05) };
        let early = compositor.render(&RenderPath::Slices(slices), &resources, &camera, &settings, 24, 24).unwrap();
        let (_, max) = image_difference(&early.pixels, &full.pixels);
        // The bias is at most ε (max colour + background).
        assert!(max <= epsilon * (1.0 + 0.4) + 1e-6, "K={k}: {max:.3e}");
        assert!(early.samples * 2 < full.samples, "K={k}: {} of {} samples", early.samples, full.samples);
        println!("early termination K={k}: {} of {} samples, max difference {max:.2e}", early.samples, full.samples);
    }
    // Back to front has no early termination: the setting changes nothing.
    let btf = slicing(SliceGeometry::ViewAligned, SliceOrder::BackToFront, 8);
    let settings = RenderSettings { early_termination: Some(epsilon), ..exact_settings(0.05) };
    let a = compositor.render(&RenderPath::Slices(btf), &resources, &camera, &settings, 16, 16).unwrap();
    let b = compositor.render(&RenderPath::Slices(btf), &resources, &camera, &exact_settings(0.05), 16, 16).unwrap();
    assert_eq!((a.pixels, a.samples), (b.pixels, b.samples));
    common::assert_no_validation_messages(&ctx);
}

#[test]
fn synchronization_validation_is_clean() {
    // Staged transfers too, so the copy-out path (image → buffer copies) is checked as well.
    let options = ContextOptions {
        validation: Validation::Required,
        device_selector: std::env::var("VKDVR_DEVICE").ok().filter(|s| !s.is_empty()),
        transfer: TransferMode::Staged,
        sync_validation: true,
        pipeline_cache: None,
    };
    let ctx = GpuContext::new(&options).unwrap();
    let volume = builtin::marschner_lobb(12).unwrap();
    let resources = SceneResources::new(&ctx, &volume, &marschner_lobb_tf(), 64).unwrap();
    let mut compositor = Renderer::new(&ctx).unwrap();
    let settings = RenderSettings { early_termination: Some(1.0 / 510.0), ..exact_settings(0.3) };
    let [ortho, persp] = marschner_lobb_cameras();
    let inside = Camera::look_at(DVec3::new(0.1, 0.0, 0.2), DVec3::new(0.0, 0.0, -1.0), DVec3::Y, persp.projection);
    for camera in [ortho, persp, inside] {
        for (format, order, k) in [
            (AccumulatorFormat::Rgba32F, SliceOrder::FrontToBack, 1),
            (AccumulatorFormat::Rgba32F, SliceOrder::BackToFront, 3),
            (AccumulatorFormat::Rgba8, SliceOrder::FrontToBack, 2),
            (AccumulatorFormat::Rgba16F, SliceOrder::BackToFront, SliceSettings::WHOLE_VOLUME),
        ] {
            let slices = SliceSettings {
                geometry: SliceGeometry::ViewAligned,
                order,
                slices_per_dispatch: k,
                accumulator: format,
            };
            // Twice: the second render reuses the target and accumulators.
            for _ in 0..2 {
                let out =
                    compositor.render(&RenderPath::Slices(slices), &resources, &camera, &settings, 12, 10).unwrap();
                assert!(out.all_finite());
            }
        }
    }
    assert!(compositor.pipeline_count() >= 4);
    // The skipping build (per-pixel slab ranges written by the first dispatch, read by the
    // others): the MRI head, whose transfer function leaves most bricks empty.
    let (head, camera) = common::brainsmall(&ctx);
    let settings = RenderSettings::default();
    for geometry in [SliceGeometry::ObjectAligned { slices_per_voxel: 1 }, SliceGeometry::ViewAligned] {
        let slices = SliceSettings { geometry, slices_per_dispatch: 16, ..SliceSettings::default() };
        for _ in 0..2 {
            let out = compositor.render(&RenderPath::Slices(slices), &head, &camera, &settings, 12, 10).unwrap();
            assert!(out.plan.render_plan().empty_space_skipping, "{geometry:?}");
            assert!(out.all_finite());
        }
    }
    common::assert_no_validation_messages(&ctx);
}

// ---- Timing (not a test: run with `cargo test --test slice -- --ignored --nocapture`) ------

fn load_u8(name: &str, dims: [u32; 3]) -> Volume {
    let path = format!("{}/../shared/data/{name}", env!("CARGO_MANIFEST_DIR"));
    let bytes = std::fs::read(&path).unwrap_or_else(|e| panic!("{path}: {e}"));
    Volume::new(name, dims, [1.0; 3], VoxelData::U8(bytes)).unwrap()
}

/// `[[value, r, g, b, opacity per unit], ...]` as in `shared/data/tf/*.json`.
fn tf_from_rows(rows: &[[f64; 5]]) -> TransferFunction {
    let points: Vec<_> = rows.iter().map(|r| (r[0], [r[1], r[2], r[3]], r[4])).collect();
    TransferFunction::from_opacity(&points, 1.0).unwrap()
}

/// GPU time of slab sizes K, accumulator formats and early termination at 512×512, next to the
/// ray caster, on the stent (shared/data/tf/stent.json: mostly transparent) and on brainsmall
/// with an opaque transfer function (so early termination has work to skip). GPU time is from
/// timestamps, so it measures lavapipe, not this crate's build profile. Configurations are
/// interleaved over rounds and the minimum is reported with the median, because other work on
/// the machine's two cores slows single runs by up to 2×.
#[test]
#[ignore]
fn timing_table() {
    let options = ContextOptions { validation: Validation::Off, ..ContextOptions::default() };
    let ctx = GpuContext::new(&options).unwrap();
    let stent = load_u8("stent_128x128x256_uint8.raw", [128, 128, 256]);
    let stent_tf = tf_from_rows(&[
        [0.0, 0.0, 0.0, 0.0, 0.0],
        [2.0, 0.0, 0.0, 0.0, 0.0],
        [4.0, 0.85, 0.35, 0.25, 0.02],
        [8.0, 1.0, 0.85, 0.7, 0.15],
        [18.0, 1.0, 1.0, 1.0, 0.7],
        [32.0, 1.0, 1.0, 1.0, 1.0],
    ]);
    let brain = load_u8("brainsmall_128x128x84_uint8.raw", [128, 128, 84]);
    let opaque_tf = tf_from_rows(&[
        [0.0, 0.0, 0.0, 0.0, 0.0],
        [25.0, 0.0, 0.0, 0.0, 0.0],
        [35.0, 0.85, 0.55, 0.45, 0.9],
        [255.0, 1.0, 1.0, 1.0, 0.95],
    ]);
    let scenes = [
        (
            "stent",
            SceneResources::new(&ctx, &stent, &stent_tf, 1024).unwrap(),
            // Mostly along z (256 object-aligned slices), slightly oblique, filling the image.
            Camera::orbit(DVec3::ZERO, 600.0, 15.0, 10.0, DVec3::Y, Projection::Orthographic { height: 160.0 }),
        ),
        (
            "brainsmall opaque",
            SceneResources::new(&ctx, &brain, &opaque_tf, 1024).unwrap(),
            // Mostly along x (128 slices), the face towards the camera.
            Camera::orbit(DVec3::ZERO, 600.0, -80.0, 10.0, -DVec3::Y, Projection::Orthographic { height: 140.0 }),
        ),
    ];
    let settings = |early: bool| RenderSettings {
        step: StepSize::Voxels(1.0),
        early_termination: early.then_some(1.0 / 510.0),
        background: [0.0; 3],
        ..RenderSettings::default()
    };
    let object = SliceGeometry::ObjectAligned { slices_per_voxel: 1 };
    // (scene, early termination, None = ray caster or the slice settings)
    let mut configs: Vec<(usize, bool, Option<SliceSettings>)> = Vec::new();
    for geometry in [object, SliceGeometry::ViewAligned] {
        for k in [1, 4, 16, 64, SliceSettings::WHOLE_VOLUME] {
            configs.push((0, false, Some(slicing(geometry, SliceOrder::FrontToBack, k))));
        }
    }
    for accumulator in [AccumulatorFormat::Rgba16F, AccumulatorFormat::Rgba8] {
        for k in [1, 16] {
            configs.push((
                0,
                false,
                Some(SliceSettings { accumulator, ..slicing(object, SliceOrder::FrontToBack, k) }),
            ));
        }
    }
    for scene in [0, 1] {
        for early in [false, true] {
            configs.push((scene, early, None));
            for k in [1, 16, SliceSettings::WHOLE_VOLUME] {
                if scene == 1 || k != 16 {
                    configs.push((scene, early, Some(slicing(object, SliceOrder::FrontToBack, k))));
                }
            }
        }
    }
    configs.dedup();
    let (w, h) = (512, 512);
    let mut caster = Renderer::new(&ctx).unwrap();
    let mut compositor = Renderer::new(&ctx).unwrap();
    let rounds = 5;
    let mut times = vec![Vec::new(); configs.len()];
    let mut rows = vec![String::new(); configs.len()];
    for round in 0..=rounds {
        for (i, (scene, early, slices)) in configs.iter().enumerate() {
            let (name, resources, camera) = &scenes[*scene];
            let settings = settings(*early);
            let out = match slices {
                None => caster.render(&RenderPath::RayCast, resources, camera, &settings, w, h).unwrap(),
                Some(s) => compositor.render(&RenderPath::Slices(*s), resources, camera, &settings, w, h).unwrap(),
            };
            if round == 0 {
                // Warm-up; describe the row.
                let et = if *early { "on" } else { "off" };
                let m = out.samples as f64 * 1e-6;
                rows[i] = match slices {
                    None => format!("| {name} | ray caster, step 1 voxel | - | - | {et} | 1 | {m:.1} |"),
                    Some(s) => {
                        let plan = out.plan.slabs().unwrap();
                        let k = if s.slices_per_dispatch == SliceSettings::WHOLE_VOLUME {
                            "all".to_string()
                        } else {
                            s.slices_per_dispatch.to_string()
                        };
                        let path = if plan.axis.is_some() { "object-aligned r=1" } else { "view-aligned, 1 voxel" };
                        format!(
                            "| {name} | {path} ({} slices) | {k} | {:?} | {et} | {} | {m:.1} |",
                            plan.slices, s.accumulator, plan.dispatches
                        )
                    }
                };
                continue;
            }
            times[i].push(out.gpu_ns.map_or(f64::NAN, |ns| ns as f64 * 1e-6));
        }
    }
    println!("| scene | path | K | accumulator | early termination | dispatches | M samples | GPU ms min | median |");
    println!("|---|---|---|---|---|---|---|---|---|");
    for (row, t) in rows.iter().zip(&mut times) {
        t.sort_by(f64::total_cmp);
        println!("{row} {:.0} | {:.0} |", t[0], t[t.len() / 2]);
    }
}
