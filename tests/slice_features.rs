//! Rendering features of the slice compositor against exact answers, against the ray caster,
//! and against its own unspecialized pipeline; and the slice path's plan. Lavapipe, with the
//! validation layer required and silent.

mod common;

use glam::DVec3;
use vkdvr::render::{
    image_difference, AccumulatorFormat, RenderOutput, RenderPath, Renderer, SceneResources, SliceGeometry, SliceOrder,
    SliceSettings, SliceVariant,
};
use vkdvr::scene::{
    builtin, intersect_box, Camera, ClipPlane, CompositingMode, ControlPoint, CropBox, Filtering, Light,
    Preintegration, Projection, RenderSettings, Shading, StepSize, TransferFunction, Volume,
};

const FRONT_TO_BACK: SliceOrder = SliceOrder::FrontToBack;
const BACK_TO_FRONT: SliceOrder = SliceOrder::BackToFront;

fn slicing(geometry: SliceGeometry, order: SliceOrder, k: u32) -> SliceSettings {
    SliceSettings { geometry, order, slices_per_dispatch: k, accumulator: AccumulatorFormat::Rgba32F }
}

fn object_aligned(r: u32) -> SliceGeometry {
    SliceGeometry::ObjectAligned { slices_per_voxel: r }
}

fn ortho_z(height: f64) -> Camera {
    Camera::look_at(DVec3::new(0.0, 0.0, 4.0), DVec3::ZERO, DVec3::Y, Projection::Orthographic { height })
}

fn grey_ramp_tf(lo: f64, hi: f64) -> TransferFunction {
    TransferFunction::from_extinction(vec![
        ControlPoint { value: lo, color: [0.0; 3], extinction: 0.0 },
        ControlPoint { value: hi, color: [1.0; 3], extinction: 1.0 },
    ])
    .unwrap()
}

fn diffuse_headlight() -> Shading {
    Shading { light: Light::Headlight, ambient: 0.0, diffuse: 1.0, specular: 0.0, shininess: 1.0 }
}

/// The f64 interval of pixel (x, y)'s ray inside the box, the kept half-spaces and the crop box
/// (the same clipping as features.glsl `clip_interval`).
fn clipped_interval(
    volume: &Volume,
    camera: &Camera,
    settings: &RenderSettings,
    x: u32,
    y: u32,
    w: u32,
    h: u32,
) -> Option<(f64, f64)> {
    let frame = camera.frame().unwrap();
    let ray = camera.pixel_ray(&frame, x, y, w, h);
    let (bmin, bmax) = volume.world_box();
    let (mut t0, mut t1) = intersect_box(&ray, bmin, bmax)?;
    for plane in &settings.clip_planes {
        let nd = plane.normal.dot(ray.direction);
        let no = plane.normal.dot(ray.origin);
        if nd == 0.0 {
            if no > plane.offset {
                return None;
            }
            continue;
        }
        let t = (plane.offset - no) / nd;
        if nd > 0.0 {
            t1 = t1.min(t);
        } else {
            t0 = t0.max(t);
        }
    }
    if let Some(crop) = &settings.crop_box {
        let mut r = ray;
        r.t_min = t0;
        let (c0, c1) = intersect_box(&r, crop.min, crop.max)?;
        t0 = c0;
        t1 = t1.min(c1);
    }
    (t1 > t0).then_some((t0, t1))
}

/// Largest error against the homogeneous closed form `c (1 − e^(−σL)) + e^(−σL) bg`,
/// `a = 1 − e^(−σL)`, with L the f64 clipped path length of each pixel.
fn slab_error(
    out: &RenderOutput,
    volume: &Volume,
    camera: &Camera,
    settings: &RenderSettings,
    c: [f64; 3],
    sigma: f64,
) -> f64 {
    let bg = settings.background;
    let mut worst = 0.0f64;
    for y in 0..out.height {
        for x in 0..out.width {
            let length =
                clipped_interval(volume, camera, settings, x, y, out.width, out.height).map_or(0.0, |(t0, t1)| t1 - t0);
            let t = (-sigma * length).exp();
            let p = out.pixel(x, y);
            for ch in 0..3 {
                worst = worst.max((p[ch] as f64 - (c[ch] * (1.0 - t) + t * bg[ch])).abs());
            }
            worst = worst.max((p[3] as f64 - (1.0 - t)).abs());
        }
    }
    worst
}

// ---- Projections ---------------------------------------------------------------------------

/// Max, min and average of the trilinear field along a ray's f64 interval, by dense sampling.
fn exact_projections(volume: &Volume, origin: DVec3, direction: DVec3, t0: f64, t1: f64) -> [f64; 3] {
    let n = 20_000;
    let (mut max, mut min, mut sum) = (f64::NEG_INFINITY, f64::INFINITY, 0.0);
    for i in 0..n {
        let t = t0 + (t1 - t0) * (i as f64 + 0.5) / n as f64;
        let v = volume.sample(origin + direction * t);
        max = max.max(v);
        min = min.min(v);
        sum += v;
    }
    [max, min, sum / n as f64]
}

/// A bound on |d value / dt| of the trilinear field along any unit direction: the largest
/// neighbour difference per axis over its spacing, combined.
fn lipschitz(volume: &Volume) -> f64 {
    let d = volume.dims().map(|n| n as i64);
    let s = volume.spacing();
    let mut g = [0.0f64; 3];
    for z in 0..d[2] {
        for y in 0..d[1] {
            for x in 0..d[0] {
                let v = volume.voxel(x, y, z);
                let next = [(x + 1, y, z), (x, y + 1, z), (x, y, z + 1)];
                for (axis, (a, b, c)) in next.into_iter().enumerate() {
                    if [a, b, c][axis] < d[axis] {
                        g[axis] = g[axis].max((volume.voxel(a, b, c) - v).abs() / s[axis]);
                    }
                }
            }
        }
    }
    (g[0] * g[0] + g[1] * g[1] + g[2] * g[2]).sqrt()
}

/// Every segment is sampled at its midpoint, so a projection is off by at most
/// `L · len / 2` (L: the field's Lipschitz bound, len: the longest segment along the ray, which
/// is the slab spacing along it), and the dense reference by `L · D / 40000`. The tolerance
/// therefore shrinks with the slice spacing; the test asserts it pixel by pixel.
#[test]
fn projections_equal_the_exact_values_along_each_ray() {
    let ctx = common::context();
    let volume = builtin::marschner_lobb(12).unwrap();
    let lip = lipschitz(&volume);
    let tf = grey_ramp_tf(0.0, 1.0);
    let resources = SceneResources::new(&ctx, &volume, &tf, 256).unwrap();
    let mut compositor = Renderer::new(&ctx).unwrap();
    let cameras = [
        Camera::orbit(DVec3::ZERO, 4.0, 25.0, 15.0, DVec3::Y, Projection::Orthographic { height: 2.4 }),
        Camera::orbit(DVec3::ZERO, 4.0, -50.0, 30.0, DVec3::Y, Projection::Perspective { fov_y_degrees: 40.0 }),
    ];
    let (w, h) = (12, 12);
    let mut report = Vec::new();
    for (c, camera) in cameras.iter().enumerate() {
        let frame = camera.frame().unwrap();
        // Exact projections per pixel, once.
        let exact: Vec<Option<[f64; 3]>> = (0..h)
            .flat_map(|y| (0..w).map(move |x| (x, y)))
            .map(|(x, y)| {
                let ray = camera.pixel_ray(&frame, x, y, w, h);
                let (bmin, bmax) = volume.world_box();
                intersect_box(&ray, bmin, bmax)
                    .map(|(t0, t1)| exact_projections(&volume, ray.origin, ray.direction, t0, t1))
            })
            .collect();
        for (mode, index) in
            [(CompositingMode::Maximum, 0), (CompositingMode::Minimum, 1), (CompositingMode::Average, 2)]
        {
            for (g, levels) in [(0, [1u32, 5, 25]), (1, [2, 10, 50])] {
                let mut errors = Vec::new();
                for level in levels {
                    let (geometry, step) = if g == 0 {
                        (object_aligned(level), 0.5)
                    } else {
                        (SliceGeometry::ViewAligned, 1.0 / level as f64)
                    };
                    let settings = RenderSettings {
                        step: StepSize::Voxels(step),
                        mode,
                        filtering: Filtering::Manual,
                        early_termination: None,
                        ..RenderSettings::default()
                    };
                    let out = compositor
                        .render(
                            &RenderPath::Slices(slicing(geometry, FRONT_TO_BACK, 4)),
                            &resources,
                            camera,
                            &settings,
                            w,
                            h,
                        )
                        .unwrap();
                    let plan = *out.plan.slabs().unwrap();
                    let mut worst = 0.0f64;
                    let mut worst_ratio = 0.0f64;
                    for y in 0..h {
                        for x in 0..w {
                            let got = out.pixel(x, y)[3] as f64;
                            match exact[(y * w + x) as usize] {
                                Some(p) => {
                                    let ray = camera.pixel_ray(&frame, x, y, w, h);
                                    let spacing = plan.thickness / plan.plane_normal.dot(ray.direction).abs();
                                    let (bmin, bmax) = volume.world_box();
                                    let (t0, t1) = intersect_box(&ray, bmin, bmax).unwrap();
                                    let tolerance = lip * (spacing + (t1 - t0) / 20_000.0) / 2.0 + 1e-5;
                                    let error = (got - p[index]).abs();
                                    assert!(
                                        error <= tolerance,
                                        "camera {c} {mode:?} {geometry:?} pixel ({x}, {y}): error {error:.3e} > {tolerance:.3e}"
                                    );
                                    worst = worst.max(error);
                                    worst_ratio = worst_ratio.max(error / tolerance);
                                }
                                None => assert_eq!(got, 0.0),
                            }
                        }
                    }
                    errors.push((worst, worst_ratio));
                }
                let text: Vec<String> =
                    errors.iter().map(|(e, r)| format!("{e:.2e} ({:.0} % of tolerance)", 100.0 * r)).collect();
                report.push(format!(
                    "camera {c} {mode:?} {}: {}",
                    ["object-aligned", "view-aligned"][g],
                    text.join(", ")
                ));
                assert!(
                    errors.windows(2).all(|e| e[1].0 < e[0].0),
                    "{mode:?} error does not shrink with the spacing: {errors:?}"
                );
            }
        }
    }
    println!("{}", report.join("\n"));
    common::assert_no_validation_messages(&ctx);
}

// ---- Isosurface -----------------------------------------------------------------------------

/// A sphere: the volume holds |p| and the iso value is r. Seen orthographically with a
/// headlight and diffuse-only shading, pixel intensity is n·v = sqrt(1 − (b/r)²) for impact
/// parameter b, which checks both the radius and the shading normal. K = 3 puts slab boundaries
/// between the bracketing samples of many pixels, so the search state crosses dispatches.
#[test]
fn isosurface_of_a_sphere_has_the_right_radius_and_normal() {
    let ctx = common::context();
    let r = 0.6;
    let volume = builtin::sample_field("radius", [40, 40, 40], |p| p.length()).unwrap();
    let tf = TransferFunction::constant([1.0; 3], 1.0).unwrap();
    let resources = SceneResources::new(&ctx, &volume, &tf, 16).unwrap();
    let mut compositor = Renderer::new(&ctx).unwrap();
    let camera = ortho_z(1.6);
    let (w, h) = (41, 41);
    let mut report = Vec::new();
    for (geometry, step) in [
        (object_aligned(1), 1.0),
        (object_aligned(4), 1.0),
        (SliceGeometry::ViewAligned, 1.0),
        (SliceGeometry::ViewAligned, 0.25),
    ] {
        let settings = RenderSettings {
            step: StepSize::Voxels(step),
            mode: CompositingMode::Isosurface { value: r },
            shading: Some(diffuse_headlight()),
            filtering: Filtering::Manual,
            ..RenderSettings::default()
        };
        let out = compositor
            .render(&RenderPath::Slices(slicing(geometry, FRONT_TO_BACK, 3)), &resources, &camera, &settings, w, h)
            .unwrap();
        let (worst, radius) = common::sphere_isosurface_errors(&out, &camera, r, 1.6, &format!("{geometry:?}"));
        report.push(format!("{geometry:?} step {step}: radius {radius:.4}, normal error {worst:.2e}"));
        assert!((radius - r).abs() < 0.02, "{geometry:?}: radius {radius}");
        // The normal comes from central differences of a trilinear |p|: a few percent at 40³.
        assert!(worst < 0.05, "{geometry:?}: n·v error {worst}");
    }
    println!("{}", report.join("\n"));
    // The first hit needs the slabs in front: back to front refuses it.
    let settings = RenderSettings { mode: CompositingMode::Isosurface { value: r }, ..RenderSettings::default() };
    let refused = compositor.render(
        &RenderPath::Slices(slicing(object_aligned(1), BACK_TO_FRONT, 3)),
        &resources,
        &camera,
        &settings,
        w,
        h,
    );
    let message = refused.err().map(|e| e.to_string()).unwrap_or_default();
    assert!(message.contains("front-to-back"), "{message}");
    common::assert_no_validation_messages(&ctx);
}

// ---- Per-pixel state across dispatches ------------------------------------------------------

/// Every mode keeps its per-pixel state in RGBA32F between dispatches, stored exactly, so the
/// slab size K changes no bit of the image nor the sample count.
#[test]
fn every_mode_gives_the_same_image_for_every_slab_size() {
    let ctx = common::context();
    let volume = builtin::marschner_lobb(16).unwrap();
    let tf = TransferFunction::from_extinction(vec![
        ControlPoint { value: 0.0, color: [0.1, 0.2, 0.9], extinction: 0.0 },
        ControlPoint { value: 0.5, color: [0.9, 0.5, 0.1], extinction: 4.0 },
        ControlPoint { value: 1.0, color: [1.0, 1.0, 1.0], extinction: 8.0 },
    ])
    .unwrap();
    let resources = SceneResources::new(&ctx, &volume, &tf, 256).unwrap();
    let mut compositor = Renderer::new(&ctx).unwrap();
    let camera = Camera::orbit(DVec3::ZERO, 3.5, 35.0, 20.0, DVec3::Y, Projection::Perspective { fov_y_degrees: 45.0 });
    let base = RenderSettings { step: StepSize::Voxels(0.5), ..RenderSettings::default() };
    let scenes = [
        base.clone(),
        RenderSettings { shading: Some(Shading::default()), gradient_opacity: Some(1.5), ..base.clone() },
        RenderSettings { preintegration: Some(Preintegration { resolution: 64 }), ..base.clone() },
        RenderSettings { mode: CompositingMode::Additive, ..base.clone() },
        RenderSettings { mode: CompositingMode::Maximum, ..base.clone() },
        RenderSettings { mode: CompositingMode::Minimum, ..base.clone() },
        RenderSettings { mode: CompositingMode::Average, ..base.clone() },
        RenderSettings { mode: CompositingMode::Isosurface { value: 0.55 }, ..base.clone() },
    ];
    for settings in &scenes {
        for geometry in [object_aligned(1), SliceGeometry::ViewAligned] {
            let orders: &[SliceOrder] = if matches!(settings.mode, CompositingMode::Isosurface { .. }) {
                &[FRONT_TO_BACK]
            } else {
                &[FRONT_TO_BACK, BACK_TO_FRONT]
            };
            for &order in orders {
                let whole = compositor
                    .render(
                        &RenderPath::Slices(slicing(geometry, order, SliceSettings::WHOLE_VOLUME)),
                        &resources,
                        &camera,
                        settings,
                        14,
                        12,
                    )
                    .unwrap();
                for k in [1, 4] {
                    let out = compositor
                        .render(&RenderPath::Slices(slicing(geometry, order, k)), &resources, &camera, settings, 14, 12)
                        .unwrap();
                    assert_eq!(out.pixels, whole.pixels, "{:?} {geometry:?} {order:?} K={k}", settings.mode);
                    assert_eq!(out.samples, whole.samples);
                }
            }
        }
    }
    common::assert_no_validation_messages(&ctx);
}

// ---- Pre-integration ------------------------------------------------------------------------

#[test]
fn preintegration_matches_a_slab_and_lowers_step_tf_error() {
    let ctx = common::context();
    let mut compositor = Renderer::new(&ctx).unwrap();
    // A slab: the table is exact for constant media, and so is its rescaling to the full
    // segments of perspective rays.
    let slab = builtin::constant([4, 4, 8], [0.25, 0.25, 0.25], 0.5).unwrap();
    let (sigma, c) = (2.5, [0.8, 0.5, 0.2]);
    let tf = TransferFunction::constant(c, sigma).unwrap();
    let resources = SceneResources::new(&ctx, &slab, &tf, 16).unwrap();
    let cameras = [
        ortho_z(0.7),
        Camera::orbit(DVec3::ZERO, 4.0, 30.0, 25.0, DVec3::Y, Projection::Orthographic { height: 2.4 }),
        Camera::orbit(DVec3::ZERO, 3.0, -40.0, 15.0, DVec3::Y, Projection::Perspective { fov_y_degrees: 50.0 }),
    ];
    let mut worst = 0.0f64;
    for camera in &cameras {
        for (geometry, step) in [(object_aligned(1), 0.1), (object_aligned(3), 0.1), (SliceGeometry::ViewAligned, 0.37)]
        {
            for order in [FRONT_TO_BACK, BACK_TO_FRONT] {
                let settings = RenderSettings {
                    step: StepSize::World(step),
                    early_termination: None,
                    background: [0.1, 0.2, 0.3],
                    preintegration: Some(Preintegration { resolution: 16 }),
                    ..RenderSettings::default()
                };
                let out = compositor
                    .render(&RenderPath::Slices(slicing(geometry, order, 3)), &resources, camera, &settings, 9, 7)
                    .unwrap();
                let error = slab_error(&out, &slab, camera, &settings, c, sigma);
                assert!(error < 1e-5, "{geometry:?} {order:?}: slab error {error:.3e}");
                worst = worst.max(error);
            }
        }
    }
    println!("pre-integrated slab: worst error {worst:.2e}");
    // A step TF on a ramp (linear between plane crossings, as pre-integration assumes): against
    // the f64 reference, pre-integration is exact up to table resolution while the midpoint
    // rule errs by O(Δ) at the step. (The object-aligned plain error does not shrink with r: the
    // step sits 0.03 voxel before a voxel boundary, which is a plane for every r.)
    let ramp = builtin::linear_ramp([4, 4, 32], [0.5, 0.5, 2.0 / 32.0], 2).unwrap();
    let (s0, sigma0) = (0.37, 3.0);
    let ramp_tf = TransferFunction::from_extinction(vec![
        ControlPoint { value: 0.0, color: [0.9; 3], extinction: 0.0 },
        ControlPoint { value: s0, color: [0.9; 3], extinction: 0.0 },
        ControlPoint { value: s0, color: [0.9; 3], extinction: sigma0 },
        ControlPoint { value: 1.0, color: [0.9; 3], extinction: sigma0 },
    ])
    .unwrap();
    let ramp_resources = SceneResources::new(&ctx, &ramp, &ramp_tf, 4096).unwrap();
    let camera = ortho_z(0.5);
    let reference = vkdvr::reference::render_image(&ramp, &ramp_tf, &camera, 3, 3, [0.0; 3], 1e-10).unwrap();
    let voxel = 2.0 / 32.0;
    for (geometry, step) in [
        (SliceGeometry::ViewAligned, 0.3),
        (SliceGeometry::ViewAligned, 0.03),
        (object_aligned(1), voxel),
        (object_aligned(3), voxel),
    ] {
        let mut errors = [0.0f64; 2];
        for (k, pre) in [false, true].into_iter().enumerate() {
            let settings = RenderSettings {
                step: StepSize::World(step),
                early_termination: None,
                filtering: Filtering::Manual,
                preintegration: pre.then_some(Preintegration { resolution: 256 }),
                ..RenderSettings::default()
            };
            let out = compositor
                .render(
                    &RenderPath::Slices(slicing(geometry, FRONT_TO_BACK, 5)),
                    &ramp_resources,
                    &camera,
                    &settings,
                    3,
                    3,
                )
                .unwrap();
            errors[k] = out.pixels.iter().zip(&reference).map(|(p, r)| (p[0] as f64 - r[0]).abs()).fold(0.0, f64::max);
        }
        println!("ramp {geometry:?} step {step}: max error plain {:.3e}, pre-integrated {:.3e}", errors[0], errors[1]);
        assert!(errors[1] < 3e-5, "{geometry:?} step {step}: pre-integrated error {}", errors[1]);
        assert!(errors[1] < 0.2 * errors[0], "{geometry:?} step {step}: {errors:?}");
    }
    // The table is shared with the ray caster's builder and rebuilt only when the TF, the
    // full-segment length or the resolution changes.
    let pre_at = |step: f64| RenderSettings {
        step: StepSize::World(step),
        preintegration: Some(Preintegration { resolution: 16 }),
        ..RenderSettings::default()
    };
    let va = slicing(SliceGeometry::ViewAligned, FRONT_TO_BACK, 8);
    compositor.render(&RenderPath::Slices(va), &ramp_resources, &camera, &pre_at(0.03), 3, 3).unwrap();
    let builds = compositor.preintegration_builds();
    compositor.render(&RenderPath::Slices(va), &ramp_resources, &camera, &pre_at(0.03), 5, 5).unwrap();
    compositor
        .render(
            &RenderPath::Slices(slicing(SliceGeometry::ViewAligned, BACK_TO_FRONT, 2)),
            &ramp_resources,
            &camera,
            &pre_at(0.03),
            3,
            3,
        )
        .unwrap();
    assert_eq!(compositor.preintegration_builds(), builds, "same TF and segment length: no rebuild");
    compositor.render(&RenderPath::Slices(va), &ramp_resources, &camera, &pre_at(0.05), 3, 3).unwrap();
    assert_eq!(compositor.preintegration_builds(), builds + 1, "new spacing: one rebuild");
    // Object-aligned, the full segment is spacing / |cos θ|: a new view angle is a new table.
    let oa = slicing(object_aligned(1), FRONT_TO_BACK, 8);
    compositor.render(&RenderPath::Slices(oa), &ramp_resources, &camera, &pre_at(0.05), 3, 3).unwrap();
    let tilted = Camera::orbit(DVec3::ZERO, 4.0, 20.0, 0.0, DVec3::Y, Projection::Orthographic { height: 0.5 });
    compositor.render(&RenderPath::Slices(oa), &ramp_resources, &tilted, &pre_at(0.05), 3, 3).unwrap();
    compositor.render(&RenderPath::Slices(oa), &ramp_resources, &tilted, &pre_at(0.05), 3, 3).unwrap();
    assert_eq!(compositor.preintegration_builds(), builds + 3);
    common::assert_no_validation_messages(&ctx);
}

// ---- Clipping -------------------------------------------------------------------------------

#[test]
fn clip_plane_and_crop_box_shorten_the_slab_exactly() {
    let ctx = common::context();
    let slab = builtin::constant([4, 4, 8], [0.25, 0.25, 0.25], 0.5).unwrap();
    let (sigma, c) = (1.3, [0.9, 0.6, 0.3]);
    let tf = TransferFunction::constant(c, sigma).unwrap();
    let resources = SceneResources::new(&ctx, &slab, &tf, 16).unwrap();
    let mut compositor = Renderer::new(&ctx).unwrap();
    let base = RenderSettings {
        step: StepSize::World(0.11),
        early_termination: None,
        background: [0.2, 0.3, 0.4],
        ..RenderSettings::default()
    };
    // Keep z <= 0.3: the path runs from z = 0.3 down to z = −1, length 1.3; the crop box keeps
    // z >= −0.45, length 1.45.
    let plane = RenderSettings { clip_planes: vec![ClipPlane { normal: DVec3::Z, offset: 0.3 }], ..base.clone() };
    let crop = RenderSettings {
        crop_box: Some(CropBox { min: DVec3::new(-2.0, -2.0, -0.45), max: DVec3::new(2.0, 2.0, 2.0) }),
        ..base.clone()
    };
    // Oblique planes, a crop box and the camera inside the box, looking through the cut.
    let mixed = RenderSettings {
        clip_planes: vec![
            ClipPlane { normal: DVec3::new(1.0, 1.0, 0.0), offset: 0.1 },
            ClipPlane { normal: DVec3::new(0.0, -0.3, 1.0), offset: 0.6 },
        ],
        crop_box: Some(CropBox { min: DVec3::new(-0.35, -0.4, -0.8), max: DVec3::new(0.45, 0.3, 0.9) }),
        ..base.clone()
    };
    let inside = Camera::look_at(
        DVec3::new(0.1, -0.1, 0.7),
        DVec3::new(-0.2, 0.1, -1.0),
        DVec3::Y,
        Projection::Perspective { fov_y_degrees: 100.0 },
    );
    let oblique =
        Camera::orbit(DVec3::ZERO, 4.0, 40.0, 30.0, DVec3::Y, Projection::Perspective { fov_y_degrees: 35.0 });
    let cases: Vec<(&str, &RenderSettings, Camera)> = vec![
        ("plane", &plane, ortho_z(0.7)),
        ("crop", &crop, ortho_z(0.7)),
        ("mixed oblique", &mixed, oblique),
        ("mixed inside", &mixed, inside),
        ("crop inside", &crop, inside),
    ];
    let mut worst = 0.0f64;
    for (name, settings, camera) in &cases {
        for geometry in [object_aligned(1), object_aligned(2), SliceGeometry::ViewAligned] {
            for order in [FRONT_TO_BACK, BACK_TO_FRONT] {
                let out = compositor
                    .render(&RenderPath::Slices(slicing(geometry, order, 3)), &resources, camera, settings, 11, 9)
                    .unwrap();
                let error = slab_error(&out, &slab, camera, settings, c, sigma);
                assert!(error < 1e-5, "{name} {geometry:?} {order:?}: error {error:.3e}");
                worst = worst.max(error);
            }
        }
    }
    println!("clipped slab: worst error {worst:.2e}");
    // The crop box also narrows the slabs traversed: only the layers it overlaps.
    let narrow = RenderSettings {
        crop_box: Some(CropBox { min: DVec3::new(-2.0, -2.0, -0.45), max: DVec3::new(2.0, 2.0, 0.05) }),
        ..base.clone()
    };
    let out = compositor
        .render(
            &RenderPath::Slices(slicing(object_aligned(1), FRONT_TO_BACK, 3)),
            &resources,
            &ortho_z(0.7),
            &narrow,
            5,
            5,
        )
        .unwrap();
    assert_eq!(out.plan.slabs().unwrap().slices, 3, "layers [-0.5, 0.25] of 8");
    // The camera inside, looking out through a plane that cuts everything: background only.
    let all_clipped =
        RenderSettings { clip_planes: vec![ClipPlane { normal: DVec3::Z, offset: -5.0 }], ..base.clone() };
    let out = compositor
        .render(&RenderPath::Slices(SliceSettings::default()), &resources, &inside, &all_clipped, 4, 4)
        .unwrap();
    assert!(out.pixels.iter().all(|p| p[3] == 0.0 && (p[0] - 0.2).abs() < 1e-7));
    assert_eq!(out.samples, 0);
    common::assert_no_validation_messages(&ctx);
}

// ---- Both paths -----------------------------------------------------------------------------

/// A smooth transfer function over Marschner–Lobb's [0, 1] values.
fn marschner_lobb_tf() -> TransferFunction {
    TransferFunction::from_extinction(vec![
        ControlPoint { value: 0.0, color: [0.1, 0.2, 0.9], extinction: 0.0 },
        ControlPoint { value: 0.5, color: [0.9, 0.5, 0.1], extinction: 1.5 },
        ControlPoint { value: 1.0, color: [1.0, 1.0, 1.0], extinction: 3.0 },
    ])
    .unwrap()
}

/// RMSE and max difference over RGB and alpha (alpha holds the projected value or 1 − T).
fn rgba_difference(a: &[[f32; 4]], b: &[[f32; 4]]) -> (f64, f64) {
    let (rgb_rmse, rgb_max) = image_difference(a, b);
    let alpha: Vec<f64> = a.iter().zip(b).map(|(p, q)| (p[3] as f64 - q[3] as f64).abs()).collect();
    let alpha_max = alpha.iter().copied().fold(0.0, f64::max);
    let alpha_ms = alpha.iter().map(|d| d * d).sum::<f64>() / alpha.len().max(1) as f64;
    (((3.0 * rgb_rmse * rgb_rmse + alpha_ms) / 4.0).sqrt(), rgb_max.max(alpha_max))
}

/// The isosurface's difference: the fraction of pixels where the paths see different surfaces
/// (one hits and the other misses, or their colours differ by more than 0.1: rays grazing the
/// surface or a thin feature, where a crossing falls between the samples of one path only), and
/// the RMSE of the shaded colour over the pixels where both hit the same surface.
fn surface_difference(a: &[[f32; 4]], b: &[[f32; 4]]) -> (f64, f64) {
    let (mut different, mut same, mut sum) = (0usize, 0usize, 0.0f64);
    for (p, q) in a.iter().zip(b) {
        let d2: f64 = (0..3).map(|c| (p[c] as f64 - q[c] as f64).powi(2)).sum();
        if p[3] != q[3] || d2.sqrt() > 0.1 {
            different += 1;
        } else if p[3] == 1.0 {
            same += 1;
            sum += d2 / 3.0;
        }
    }
    (different as f64 / a.len() as f64, (sum / same.max(1) as f64).sqrt())
}

/// What "agree" means for one scene (measured on lavapipe, 20 × 20 pixels, Marschner–Lobb 20³,
/// manual trilinear in both paths; the margins are about 1.5× the measured values).
#[derive(Clone, Copy)]
enum Agreement {
    /// Each halving of the spacing divides the RMSE by at least `ratio`; the finest level is
    /// within `rmse` and `max`.
    Tightens { ratio: f64, rmse: f64, max: f64 },
    /// Isosurface: the fraction of pixels on different surfaces never grows with refinement
    /// (measured 6 % -> 1.75 % -> 0.25 % at worst, i.e. 1 to 3 of 400 pixels at the finest
    /// level), and it and the colour RMSE where both see the same surface (measured below 4e-3,
    /// down to 5e-6) end below these.
    Surface { mismatched: f64, rmse: f64 },
}

/// Ray caster against slice compositor for every mode and feature, at three refinement levels
/// of each geometry: ray step Δ against view-aligned spacing Δ, and ray step `spacing / r`
/// against r object-aligned slices per voxel. Both are midpoint rules (or, pre-integrated,
/// table lookups) on sample grids that differ by an offset per pixel, so their difference is
/// O(Δ²) for the integrating modes (measured ratios per halving 2.7 – 8), about O(Δ) for max /
/// min (each misses the extremum by up to half a step, in different places; measured 1.65 –
/// 2.1), and in between for shading and additive, whose colours follow the gradient of a
/// Marschner–Lobb field sampled near its Nyquist rate (measured 2.4 – 4.1). The isosurface is
/// judged by how many pixels see a different surface (see [`Agreement::Surface`]).
#[test]
fn both_paths_agree_for_every_mode_and_tighten_as_they_refine() {
    let ctx = common::context();
    let volume = builtin::marschner_lobb(20).unwrap();
    let voxel = volume.min_spacing();
    let resources = SceneResources::new(&ctx, &volume, &marschner_lobb_tf(), 1024).unwrap();
    let mut caster = Renderer::new(&ctx).unwrap();
    let mut compositor = Renderer::new(&ctx).unwrap();
    let cameras = [
        Camera::orbit(DVec3::ZERO, 4.0, 30.0, 20.0, DVec3::Y, Projection::Orthographic { height: 3.6 }),
        Camera::orbit(DVec3::ZERO, 4.0, 60.0, -25.0, DVec3::Y, Projection::Perspective { fov_y_degrees: 45.0 }),
    ];
    let base = RenderSettings { filtering: Filtering::Manual, early_termination: None, ..RenderSettings::default() };
    let smooth = Agreement::Tightens { ratio: 2.5, rmse: 1e-3, max: 1e-2 };
    let scenes: Vec<(&str, RenderSettings, Agreement)> = vec![
        ("emission-absorption", base.clone(), smooth),
        (
            "shaded",
            RenderSettings { shading: Some(Shading::default()), ..base.clone() },
            Agreement::Tightens { ratio: 2.0, rmse: 4e-3, max: 4e-2 },
        ),
        ("gradient opacity", RenderSettings { gradient_opacity: Some(3.0), ..base.clone() }, smooth),
        (
            "pre-integrated",
            RenderSettings { preintegration: Some(Preintegration { resolution: 128 }), ..base.clone() },
            smooth,
        ),
        (
            "clipped",
            RenderSettings {
                clip_planes: vec![ClipPlane { normal: DVec3::new(1.0, 0.5, 0.2), offset: 0.3 }],
                crop_box: Some(CropBox { min: DVec3::splat(-0.7), max: DVec3::new(0.8, 0.6, 0.9) }),
                ..base.clone()
            },
            smooth,
        ),
        (
            "additive",
            RenderSettings { mode: CompositingMode::Additive, shading: Some(Shading::default()), ..base.clone() },
            Agreement::Tightens { ratio: 2.0, rmse: 1.5e-2, max: 0.2 },
        ),
        (
            "maximum",
            RenderSettings { mode: CompositingMode::Maximum, ..base.clone() },
            Agreement::Tightens { ratio: 1.5, rmse: 1e-2, max: 0.1 },
        ),
        (
            "minimum",
            RenderSettings { mode: CompositingMode::Minimum, ..base.clone() },
            Agreement::Tightens { ratio: 1.5, rmse: 1.5e-2, max: 0.1 },
        ),
        ("average", RenderSettings { mode: CompositingMode::Average, ..base.clone() }, smooth),
        (
            "isosurface",
            RenderSettings { mode: CompositingMode::Isosurface { value: 0.5 }, ..base.clone() },
            Agreement::Surface { mismatched: 0.015, rmse: 6e-3 },
        ),
    ];
    let size = (20, 20);
    for (name, settings, agreement) in &scenes {
        for (c, camera) in cameras.iter().enumerate() {
            let mut levels = [Vec::new(), Vec::new()];
            for level in 0..3 {
                let r = 1u32 << level;
                for (g, (geometry, step)) in
                    [(SliceGeometry::ViewAligned, 2.0 * voxel / r as f64), (object_aligned(r), voxel / r as f64)]
                        .into_iter()
                        .enumerate()
                {
                    let settings = RenderSettings { step: StepSize::World(step), ..settings.clone() };
                    let ray =
                        caster.render(&RenderPath::RayCast, &resources, camera, &settings, size.0, size.1).unwrap();
                    let slices = compositor
                        .render(
                            &RenderPath::Slices(slicing(geometry, FRONT_TO_BACK, 16)),
                            &resources,
                            camera,
                            &settings,
                            size.0,
                            size.1,
                        )
                        .unwrap();
                    levels[g].push(match agreement {
                        Agreement::Tightens { .. } => rgba_difference(&slices.pixels, &ray.pixels),
                        Agreement::Surface { .. } => surface_difference(&slices.pixels, &ray.pixels),
                    });
                }
            }
            for (g, l) in levels.iter().enumerate() {
                let what = format!("{name} camera {c} {}", ["view-aligned", "object-aligned"][g]);
                let (first, second) = match agreement {
                    Agreement::Tightens { .. } => ("rmse", "max"),
                    Agreement::Surface { .. } => ("mismatched", "rmse on common hits"),
                };
                println!(
                    "{what}: {}",
                    l.iter().map(|(a, b)| format!("{first} {a:.2e} {second} {b:.2e}")).collect::<Vec<_>>().join(" | ")
                );
                let finest = l[l.len() - 1];
                match *agreement {
                    Agreement::Tightens { ratio, rmse, max } => {
                        for pair in l.windows(2) {
                            assert!(
                                pair[1].0 < pair[0].0 / ratio,
                                "{what}: RMSE {:.3e} -> {:.3e} does not tighten by {ratio}",
                                pair[0].0,
                                pair[1].0
                            );
                        }
                        assert!(finest.0 < rmse && finest.1 < max, "{what}: finest level {finest:?}");
                    }
                    Agreement::Surface { mismatched, rmse } => {
                        assert!(l.windows(2).all(|p| p[1].0 <= p[0].0), "{what}: mismatches grow: {l:?}");
                        assert!(finest.0 < mismatched && finest.1 < rmse, "{what}: finest level {finest:?}");
                    }
                }
            }
        }
    }
    common::assert_no_validation_messages(&ctx);
}

// ---- Specialization -------------------------------------------------------------------------

/// The unspecialized pipeline (every feature compiled in, switched at run time) renders the
/// same image as each specialized one, to f32 rounding, with the same samples.
#[test]
fn specialized_and_unspecialized_pipelines_agree() {
    let ctx = common::context();
    let volume = builtin::marschner_lobb(14).unwrap();
    let tf = TransferFunction::from_opacity(&[(0.0, [0.1, 0.2, 0.6], 0.0), (1.0, [1.0, 0.9, 0.7], 0.95)], 0.2).unwrap();
    let resources = SceneResources::new(&ctx, &volume, &tf, 256).unwrap();
    let mut compositor = Renderer::new(&ctx).unwrap();
    let camera = Camera::orbit(DVec3::ZERO, 3.5, 40.0, 25.0, DVec3::Y, Projection::Perspective { fov_y_degrees: 45.0 });
    let base = RenderSettings { step: StepSize::Voxels(0.5), ..RenderSettings::default() };
    let clipped = RenderSettings {
        clip_planes: vec![
            ClipPlane { normal: DVec3::new(1.0, 1.0, 0.0), offset: 0.2 },
            ClipPlane { normal: DVec3::new(0.0, -1.0, 0.3), offset: 0.5 },
        ],
        crop_box: Some(CropBox { min: DVec3::splat(-0.8), max: DVec3::splat(0.9) }),
        ..base.clone()
    };
    let combos = vec![
        base.clone(),
        RenderSettings { early_termination: None, ..base.clone() },
        RenderSettings { shading: Some(Shading::default()), ..base.clone() },
        RenderSettings { gradient_opacity: Some(2.0), early_termination: None, ..base.clone() },
        RenderSettings { preintegration: Some(Preintegration { resolution: 64 }), ..base.clone() },
        RenderSettings {
            preintegration: Some(Preintegration { resolution: 64 }),
            shading: Some(Shading::default()),
            gradient_opacity: Some(2.0),
            ..clipped.clone()
        },
        clipped.clone(),
        RenderSettings { crop_box: None, ..clipped.clone() },
        RenderSettings { clip_planes: vec![], ..clipped.clone() },
        RenderSettings { mode: CompositingMode::Maximum, ..clipped.clone() },
        RenderSettings { mode: CompositingMode::Minimum, ..base.clone() },
        RenderSettings { mode: CompositingMode::Average, ..base.clone() },
        RenderSettings { mode: CompositingMode::Additive, shading: Some(Shading::default()), ..base.clone() },
        RenderSettings { mode: CompositingMode::Additive, gradient_opacity: Some(2.0), ..clipped.clone() },
        RenderSettings { mode: CompositingMode::Isosurface { value: 0.5 }, ..base.clone() },
        RenderSettings { mode: CompositingMode::Isosurface { value: 0.5 }, ..clipped.clone() },
    ];
    let mut worst = 0.0f32;
    let mut runs = 0;
    for (i, settings) in combos.iter().enumerate() {
        // The geometry is not part of the pipeline: alternate it.
        let geometry = [object_aligned(1), SliceGeometry::ViewAligned][i % 2];
        for order in [FRONT_TO_BACK, BACK_TO_FRONT] {
            if order == BACK_TO_FRONT && matches!(settings.mode, CompositingMode::Isosurface { .. }) {
                continue;
            }
            let slices = slicing(geometry, order, 5);
            compositor.set_unspecialized(false);
            let specialized =
                compositor.render(&RenderPath::Slices(slices), &resources, &camera, settings, 16, 12).unwrap();
            assert!(!specialized.plan.render_plan().uber);
            compositor.set_unspecialized(true);
            let generic =
                compositor.render(&RenderPath::Slices(slices), &resources, &camera, settings, 16, 12).unwrap();
            assert!(generic.plan.render_plan().uber);
            let max = specialized
                .pixels
                .iter()
                .zip(&generic.pixels)
                .flat_map(|(a, b)| (0..4).map(move |c| (a[c] - b[c]).abs()))
                .fold(0.0, f32::max);
            assert!(
                max < 1e-5,
                "{:?} {geometry:?} {order:?}: specialized and unspecialized differ by {max}",
                settings.mode
            );
            assert_eq!(specialized.samples, generic.samples);
            worst = worst.max(max);
            runs += 1;
        }
    }
    // Emission-absorption with every feature in the low-precision accumulators: the same
    // arithmetic, so the same rounding at every store.
    for accumulator in [AccumulatorFormat::Rgba16F, AccumulatorFormat::Rgba8] {
        for order in [FRONT_TO_BACK, BACK_TO_FRONT] {
            let slices = SliceSettings { accumulator, ..slicing(SliceGeometry::ViewAligned, order, 3) };
            compositor.set_unspecialized(false);
            let specialized =
                compositor.render(&RenderPath::Slices(slices), &resources, &camera, &combos[5], 16, 12).unwrap();
            compositor.set_unspecialized(true);
            let generic =
                compositor.render(&RenderPath::Slices(slices), &resources, &camera, &combos[5], 16, 12).unwrap();
            assert_eq!(specialized.pixels, generic.pixels, "{accumulator:?} {order:?}");
            assert_eq!(specialized.samples, generic.samples);
            runs += 1;
        }
    }
    println!("specialized vs unspecialized: {runs} pairs, max difference {worst:.2e}");
    common::assert_no_validation_messages(&ctx);
}

// ---- The plan -------------------------------------------------------------------------------

#[test]
fn the_slice_plan_lists_exactly_the_features_a_scene_uses() {
    let ctx = common::context();
    let volume = builtin::constant([2, 2, 2], [1.0; 3], 0.5).unwrap();
    let tf = TransferFunction::constant([1.0; 3], 1.0).unwrap();
    let resources = SceneResources::new(&ctx, &volume, &tf, 16).unwrap();
    let camera = ortho_z(1.0);
    let ftb = SliceSettings::default();
    let btf = SliceSettings { order: BACK_TO_FRONT, ..ftb };
    let variant = |settings: &RenderSettings, slicing: &SliceSettings| {
        let v = SliceVariant::for_render(&resources, &camera, settings, slicing);
        v.check().map(|_| v)
    };
    let plain = RenderSettings { early_termination: None, ..RenderSettings::default() };
    let v = variant(&plain, &ftb).unwrap();
    assert_eq!(v.features_on(), vec!["emission-absorption", "exponentials", "packed-volume"]);
    // Back to front: the order is listed, and early termination cannot apply.
    let v = variant(&RenderSettings { early_termination: Some(0.01), ..plain.clone() }, &btf).unwrap();
    assert_eq!(v.features_on(), vec!["emission-absorption", "exponentials", "packed-volume", "back-to-front"]);
    // Shading is meaningless for a projection, early termination for anything but EA.
    let mip = RenderSettings {
        mode: CompositingMode::Maximum,
        shading: Some(Shading::default()),
        early_termination: Some(0.01),
        ..plain.clone()
    };
    let v = variant(&mip, &btf).unwrap();
    assert_eq!(v.features_on(), vec!["maximum-intensity", "packed-volume", "back-to-front"]);
    let rich = RenderSettings {
        shading: Some(Shading::default()),
        preintegration: Some(Preintegration::default()),
        clip_planes: vec![ClipPlane { normal: DVec3::X, offset: 0.0 }],
        crop_box: Some(CropBox { min: DVec3::splat(-0.5), max: DVec3::splat(0.5) }),
        early_termination: Some(0.01),
        filtering: Filtering::Manual,
        ..plain.clone()
    };
    let v = variant(&rich, &ftb).unwrap();
    assert_eq!(
        v.features_on(),
        vec![
            "emission-absorption",
            "shading",
            "gradients",
            "pre-integration",
            "clip-planes",
            "crop-box",
            "early-termination",
            "exponentials",
            "manual-trilinear"
        ]
    );
    // Resources: the table only when pre-integrating; the compensation image only for
    // emission-absorption in RGBA32F.
    let names = |v: &SliceVariant| v.resources(&volume, 16, 8, 8).into_iter().map(|(n, _)| n).collect::<Vec<_>>();
    let rich_resources = v.resources(&volume, 16, 8, 8);
    assert!(rich_resources.iter().any(|(n, b)| n.contains("pre-integration") && *b == 256 * 256 * 16));
    // RGBA32F: the colour and optical-depth compensations.
    assert!(rich_resources.iter().any(|(n, b)| n.contains("compensation") && *b == 8 * 8 * 16));
    assert!(rich_resources.iter().any(|(n, b)| n == "slice accumulator 8x8 RGBA32F" && *b == 8 * 8 * 16));
    let plain_variant = variant(&plain, &ftb).unwrap();
    assert!(!names(&plain_variant).iter().any(|n| n.contains("pre-integration")));
    let mip_variant = variant(&mip, &ftb).unwrap();
    assert!(!names(&mip_variant).iter().any(|n| n.contains("compensation") || n.contains("pre-integration")));
    let low = SliceSettings { accumulator: AccumulatorFormat::Rgba8, ..ftb };
    let low_variant = variant(&plain, &low).unwrap();
    assert!(names(&low_variant).contains(&"slice accumulator 8x8 RGBA8".to_string()));
    assert!(!names(&low_variant).iter().any(|n| n.contains("compensation")));
    // explain() names the entry point and build variant, the constants and the resources.
    let text = v.explain(&volume, 16, 8, 8);
    assert!(text.contains("plan (slice compositing):") && text.contains("slice_preintegrated.comp"), "{text}");
    assert!(text.contains("back-to-front        off") && text.contains("pre-integration      on"), "{text}");
    assert!(mip_variant.explain(&volume, 16, 8, 8).contains("slice_uncompensated.comp"));
    assert!(plain_variant.explain(&volume, 16, 8, 8).contains("pipeline: slice.comp"));
    assert!(low_variant.explain(&volume, 16, 8, 8).contains("slice_rgba8.comp"));
    // Refused with a reason: the isosurface back to front, other modes in low precision, jitter.
    let iso = RenderSettings { mode: CompositingMode::Isosurface { value: 0.5 }, ..plain.clone() };
    assert!(variant(&iso, &btf).is_err());
    assert!(variant(&iso, &ftb).is_ok());
    let message = variant(&mip, &low).err().map(|e| e.to_string()).unwrap_or_default();
    assert!(message.contains("RGBA32F"), "{message}");
    assert!(variant(&RenderSettings { jitter_seed: Some(1), ..plain.clone() }, &ftb).is_err());
    // The compositor builds no table for a scene that does not pre-integrate, one pipeline per
    // variant, and the compensation image only when a variant binds it.
    let mut compositor = Renderer::new(&ctx).unwrap();
    compositor.render(&RenderPath::Slices(ftb), &resources, &camera, &plain, 4, 4).unwrap();
    compositor.render(&RenderPath::Slices(ftb), &resources, &camera, &mip, 4, 4).unwrap();
    compositor.render(&RenderPath::Slices(ftb), &resources, &camera, &plain, 4, 4).unwrap();
    assert_eq!((compositor.preintegration_builds(), compositor.pipeline_count()), (0, 2));
    let out = compositor.render(&RenderPath::Slices(ftb), &resources, &camera, &rich, 4, 4).unwrap();
    assert_eq!((compositor.preintegration_builds(), compositor.pipeline_count()), (1, 3));
    assert_eq!(out.plan.features_on(), v.features_on());
    common::assert_no_validation_messages(&ctx);
}

/// Empty-space skipping in the slice path: pixels whose rays miss the occupied bricks are not
/// dispatched, and the image is the same (the MRI head, whose transfer function leaves two thirds of
/// the bricks empty), for both geometries and both orders.
#[test]
fn pixels_that_miss_the_occupied_bricks_are_not_dispatched_and_the_image_is_unchanged() {
    let ctx = common::context();
    let (resources, camera) = common::brainsmall(&ctx);
    let mut compositor = Renderer::new(&ctx).unwrap();
    let base = RenderSettings { step: StepSize::Voxels(0.7), ..RenderSettings::default() };
    for (geometry, order) in [
        (object_aligned(1), FRONT_TO_BACK),
        (SliceGeometry::ViewAligned, FRONT_TO_BACK),
        (object_aligned(2), BACK_TO_FRONT),
    ] {
        let slicing = slicing(geometry, order, 8);
        let skip = compositor.render(&RenderPath::Slices(slicing), &resources, &camera, &base, 40, 48).unwrap();
        let skip_plan = *skip.plan.slabs().unwrap();
        let off = RenderSettings { empty_space_skipping: false, ..base.clone() };
        let full = compositor.render(&RenderPath::Slices(slicing), &resources, &camera, &off, 40, 48).unwrap();
        let full_plan = *full.plan.slabs().unwrap();
        let (_, max) = image_difference(&skip.pixels, &full.pixels);
        eprintln!(
            "{geometry:?} {order:?}: slabs {} -> {}, pixels {} -> {}, samples {} -> {}, max difference {max:.2e}",
            full_plan.slices,
            skip_plan.slices,
            full_plan.rect.pixel_count(),
            skip_plan.rect.pixel_count(),
            full.samples,
            skip.samples
        );
        assert_eq!(max, 0.0, "{geometry:?} {order:?}: skipping changed the image");
        // The same slabs, over fewer pixels.
        assert_eq!(skip_plan.slices, full_plan.slices);
        assert!(skip_plan.rect.pixel_count() * 4 < full_plan.rect.pixel_count() * 3, "{skip_plan:?} vs {full_plan:?}");
        assert!(skip.samples < full.samples, "{geometry:?}: {} vs {} samples", skip.samples, full.samples);
    }
    common::assert_no_validation_messages(&ctx);
}
