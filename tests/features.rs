//! Rendering features of the ray caster against exact answers, and the render plan.

mod common;

use glam::DVec3;
use vkdvr::render::{RenderPath, RenderPlan, Renderer, SceneResources};
use vkdvr::scene::{
    builtin, intersect_box, ClipPlane, CompositingMode, ControlPoint, CropBox, Filtering, Light, Preintegration,
    Projection, RenderSettings, Shading, StepSize, TransferFunction,
};
use vkdvr::scene::{Camera, Volume};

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

/// Max, min and average of the trilinear field along a ray, by dense sampling in f64.
fn exact_projections(volume: &Volume, camera: &Camera, x: u32, y: u32, w: u32, h: u32) -> Option<(f64, f64, f64)> {
    let frame = camera.frame().unwrap();
    let ray = camera.pixel_ray(&frame, x, y, w, h);
    let (bmin, bmax) = volume.world_box();
    let (t0, t1) = intersect_box(&ray, bmin, bmax)?;
    let n = 20_000;
    let (mut max, mut min, mut sum) = (f64::NEG_INFINITY, f64::INFINITY, 0.0);
    for i in 0..n {
        let t = t0 + (t1 - t0) * (i as f64 + 0.5) / n as f64;
        let v = volume.sample(ray.origin + ray.direction * t);
        max = max.max(v);
        min = min.min(v);
        sum += v;
    }
    Some((max, min, sum / n as f64))
}

#[test]
fn projections_equal_the_exact_values_along_each_ray() {
    let ctx = common::context();
    let volume = builtin::marschner_lobb(12).unwrap();
    let tf = grey_ramp_tf(0.0, 1.0);
    let resources = SceneResources::new(&ctx, &volume, &tf, 256).unwrap();
    let mut caster = Renderer::new(&ctx).unwrap();
    let camera = Camera::orbit(DVec3::ZERO, 4.0, 25.0, 15.0, DVec3::Y, Projection::Orthographic { height: 2.4 });
    let (w, h) = (12, 12);
    for (mode, index) in [(CompositingMode::Maximum, 0), (CompositingMode::Minimum, 1), (CompositingMode::Average, 2)] {
        let mut errors = Vec::new();
        for step in [0.5, 0.1, 0.02] {
            let settings = RenderSettings {
                step: StepSize::Voxels(step),
                mode,
                filtering: Filtering::Manual,
                early_termination: None,
                ..RenderSettings::default()
            };
            let out = caster.render(&RenderPath::RayCast, &resources, &camera, &settings, w, h).unwrap();
            let mut worst = 0.0f64;
            for y in 0..h {
                for x in 0..w {
                    let got = out.pixel(x, y)[3] as f64;
                    match exact_projections(&volume, &camera, x, y, w, h) {
                        Some(p) => worst = worst.max((got - [p.0, p.1, p.2][index]).abs()),
                        None => assert_eq!(got, 0.0),
                    }
                }
            }
            errors.push(worst);
        }
        // Sampling misses the true extremum by O(Δ) at worst (O(Δ²) near a smooth extremum).
        assert!(errors[2] < 2e-3, "{mode:?}: {errors:?}");
        assert!(errors[2] < errors[0], "{mode:?} error does not shrink with the step: {errors:?}");
    }
    common::assert_no_validation_messages(&ctx);
}

/// A sphere: the volume holds |p| and the iso value is r. Seen orthographically with a
/// headlight and diffuse-only shading, pixel intensity is n·v = sqrt(1 − (b/r)²) for impact
/// parameter b, which checks both the radius and the shading normal.
#[test]
fn isosurface_of_a_sphere_has_the_right_radius_and_normal() {
    let ctx = common::context();
    let r = 0.6;
    let volume = builtin::sample_field("radius", [40, 40, 40], |p| p.length()).unwrap();
    let tf = TransferFunction::constant([1.0; 3], 1.0).unwrap();
    let resources = SceneResources::new(&ctx, &volume, &tf, 16).unwrap();
    let mut caster = Renderer::new(&ctx).unwrap();
    let camera = ortho_z(1.6);
    let (w, h) = (41, 41);
    let mut worst_by_step = Vec::new();
    for step in [1.0, 0.25] {
        let settings = RenderSettings {
            step: StepSize::Voxels(step),
            mode: CompositingMode::Isosurface { value: r },
            shading: Some(Shading {
                light: Light::Headlight,
                ambient: 0.0,
                diffuse: 1.0,
                specular: 0.0,
                shininess: 1.0,
            }),
            filtering: Filtering::Manual,
            ..RenderSettings::default()
        };
        let out = caster.render(&RenderPath::RayCast, &resources, &camera, &settings, w, h).unwrap();
        let (worst, radius) = common::sphere_isosurface_errors(&out, &camera, r, 1.6, &format!("step {step}"));
        assert!((radius - r).abs() < 0.02, "step {step}: radius {radius}");
        worst_by_step.push(worst);
    }
    // The normal comes from central differences of a trilinear |p|: a few percent at 40³.
    assert!(worst_by_step.iter().all(|&e| e < 0.05), "{worst_by_step:?}");
    common::assert_no_validation_messages(&ctx);
}

#[test]
fn preintegration_matches_a_slab_and_lowers_step_tf_error() {
    let ctx = common::context();
    let mut caster = Renderer::new(&ctx).unwrap();
    // A slab: the table is exact for constant media.
    let slab = builtin::constant([4, 4, 8], [0.25, 0.25, 0.25], 0.5).unwrap();
    let (sigma, c) = (2.5, [0.8, 0.5, 0.2]);
    let tf = TransferFunction::constant(c, sigma).unwrap();
    let resources = SceneResources::new(&ctx, &slab, &tf, 16).unwrap();
    for step in [0.1, 0.37] {
        let settings = RenderSettings {
            step: StepSize::World(step),
            early_termination: None,
            preintegration: Some(Preintegration { resolution: 16 }),
            ..RenderSettings::default()
        };
        let out = caster.render(&RenderPath::RayCast, &resources, &ortho_z(0.7), &settings, 6, 6).unwrap();
        let t = (-sigma * 2.0f64).exp();
        for p in &out.pixels {
            for ch in 0..3 {
                assert!((p[ch] as f64 - c[ch] * (1.0 - t)).abs() < 1e-5, "step {step}: {p:?}");
            }
        }
    }
    // A step TF on Marschner–Lobb: pre-integration must be closer to the f64 reference at the
    // same (coarse) step.
    let volume = builtin::marschner_lobb(16).unwrap();
    let step_tf = TransferFunction::from_extinction(vec![
        ControlPoint { value: 0.0, color: [0.2, 0.3, 0.8], extinction: 0.0 },
        ControlPoint { value: 0.5, color: [0.2, 0.3, 0.8], extinction: 0.0 },
        ControlPoint { value: 0.5, color: [1.0, 0.8, 0.4], extinction: 8.0 },
        ControlPoint { value: 1.0, color: [1.0, 0.8, 0.4], extinction: 8.0 },
    ])
    .unwrap();
    let resources = SceneResources::new(&ctx, &volume, &step_tf, 1024).unwrap();
    let camera = Camera::orbit(DVec3::ZERO, 4.0, 30.0, 20.0, DVec3::Y, Projection::Perspective { fov_y_degrees: 40.0 });
    let (w, h) = (16, 16);
    let reference = vkdvr::reference::render_image(&volume, &step_tf, &camera, w, h, [0.0; 3], 1e-8).unwrap();
    let error = |pre: bool, step: f64, caster: &mut Renderer| {
        let settings = RenderSettings {
            step: StepSize::Voxels(step),
            early_termination: None,
            preintegration: pre.then_some(Preintegration { resolution: 512 }),
            ..RenderSettings::default()
        };
        let out = caster.render(&RenderPath::RayCast, &resources, &camera, &settings, w, h).unwrap();
        let sum: f64 = out
            .pixels
            .iter()
            .zip(&reference)
            .flat_map(|(p, r)| (0..3).map(move |c| (p[c] as f64 - r[c]).powi(2)))
            .sum();
        (sum / (3 * w * h) as f64).sqrt()
    };
    // The trilinear scalar is not linear between samples, so on Marschner–Lobb
    // pre-integration removes the TF's aliasing but not the rest; at 2 voxels per step it
    // measured worse than plain sampling (linear interpolation misplaces the crossings), at
    // finer steps better. Asserted where it wins; the study reports the whole curve.
    for step in [1.0, 0.5] {
        let plain = error(false, step, &mut caster);
        let pre = error(true, step, &mut caster);
        eprintln!("step {step} voxels: RMSE plain {plain:.3e}, pre-integrated {pre:.3e}");
        assert!(pre < plain, "step {step}: pre-integrated RMSE {pre} vs plain {plain}");
    }
    // A step TF on a ramp (linear between samples, as pre-integration assumes): against the
    // f64 reference, pre-integration is exact up to table resolution while the midpoint rule
    // errs by O(Δ) at the step.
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
    for step in [0.3, 0.1, 0.03] {
        let mut errors = [0.0f64; 2];
        for (k, pre) in [false, true].into_iter().enumerate() {
            let settings = RenderSettings {
                step: StepSize::World(step),
                early_termination: None,
                filtering: Filtering::Manual,
                preintegration: pre.then_some(Preintegration { resolution: 512 }),
                ..RenderSettings::default()
            };
            let out = caster.render(&RenderPath::RayCast, &ramp_resources, &camera, &settings, 3, 3).unwrap();
            errors[k] = out.pixels.iter().zip(&reference).map(|(p, r)| (p[0] as f64 - r[0]).abs()).fold(0.0, f64::max);
        }
        eprintln!("ramp step {step}: max error plain {:.3e}, pre-integrated {:.3e}", errors[0], errors[1]);
        assert!(errors[1] < 3e-5, "step {step}: pre-integrated error {}", errors[1]);
        assert!(errors[1] < 0.1 * errors[0], "step {step}: {errors:?}");
    }
    // The table is rebuilt only when the TF or the step changes.
    let pre_at = |step: f64| RenderSettings {
        step: StepSize::World(step),
        preintegration: Some(Preintegration { resolution: 512 }),
        ..RenderSettings::default()
    };
    let builds = caster.preintegration_builds();
    caster.render(&RenderPath::RayCast, &ramp_resources, &camera, &pre_at(0.03), 3, 3).unwrap();
    caster.render(&RenderPath::RayCast, &ramp_resources, &camera, &pre_at(0.03), 5, 5).unwrap();
    assert_eq!(caster.preintegration_builds(), builds, "same TF and step: no rebuild");
    caster.render(&RenderPath::RayCast, &ramp_resources, &camera, &pre_at(0.05), 3, 3).unwrap();
    assert_eq!(caster.preintegration_builds(), builds + 1, "new step: one rebuild");
    common::assert_no_validation_messages(&ctx);
}

#[test]
fn clip_plane_and_crop_box_shorten_the_slab_exactly() {
    let ctx = common::context();
    let slab = builtin::constant([4, 4, 8], [0.25, 0.25, 0.25], 0.5).unwrap();
    let (sigma, c) = (1.3, [0.9, 0.6, 0.3]);
    let tf = TransferFunction::constant(c, sigma).unwrap();
    let resources = SceneResources::new(&ctx, &slab, &tf, 16).unwrap();
    let mut caster = Renderer::new(&ctx).unwrap();
    // Keep z <= 0.3: the path runs from z = 0.3 down to z = −1, length 1.3.
    let plane = RenderSettings {
        step: StepSize::World(0.11),
        early_termination: None,
        clip_planes: vec![ClipPlane { normal: DVec3::Z, offset: 0.3 }],
        ..RenderSettings::default()
    };
    let crop = RenderSettings {
        clip_planes: vec![],
        crop_box: Some(CropBox { min: DVec3::new(-2.0, -2.0, -0.45), max: DVec3::new(2.0, 2.0, 2.0) }),
        ..plane.clone()
    };
    for (settings, length) in [(plane, 1.3), (crop, 1.45)] {
        let out = caster.render(&RenderPath::RayCast, &resources, &ortho_z(0.7), &settings, 5, 5).unwrap();
        let t = (-sigma * length).exp();
        for p in &out.pixels {
            for ch in 0..3 {
                assert!((p[ch] as f64 - c[ch] * (1.0 - t)).abs() < 1e-5, "{p:?} vs length {length}");
            }
        }
    }
    // The camera inside, looking out through a plane that cuts everything: background only.
    let all_clipped = RenderSettings {
        clip_planes: vec![ClipPlane { normal: DVec3::Z, offset: -5.0 }],
        early_termination: None,
        ..RenderSettings::default()
    };
    let inside = Camera::look_at(
        DVec3::ZERO,
        DVec3::new(0.0, 0.0, -1.0),
        DVec3::Y,
        Projection::Perspective { fov_y_degrees: 60.0 },
    );
    let out = caster.render(&RenderPath::RayCast, &resources, &inside, &all_clipped, 4, 4).unwrap();
    assert!(out.pixels.iter().all(|p| p[3] == 0.0));
    common::assert_no_validation_messages(&ctx);
}

#[test]
fn zero_gradients_never_give_nan_and_gradient_opacity_hides_flat_regions() {
    let ctx = common::context();
    let flat = builtin::constant([6, 6, 6], [0.3, 0.3, 0.3], 0.5).unwrap();
    let tf = TransferFunction::constant([0.8, 0.6, 0.4], 2.0).unwrap();
    let resources = SceneResources::new(&ctx, &flat, &tf, 16).unwrap();
    let mut caster = Renderer::new(&ctx).unwrap();
    let shaded =
        RenderSettings { shading: Some(Shading::default()), early_termination: None, ..RenderSettings::default() };
    let unshaded = RenderSettings { shading: None, ..shaded.clone() };
    let a = caster.render(&RenderPath::RayCast, &resources, &ortho_z(1.0), &shaded, 6, 6).unwrap();
    let b = caster.render(&RenderPath::RayCast, &resources, &ortho_z(1.0), &unshaded, 6, 6).unwrap();
    assert!(a.all_finite());
    assert_eq!(a.pixels, b.pixels, "zero gradient leaves the colour unshaded");
    let gradient_opacity = RenderSettings { gradient_opacity: Some(1.0), ..unshaded };
    let c = caster.render(&RenderPath::RayCast, &resources, &ortho_z(1.0), &gradient_opacity, 6, 6).unwrap();
    assert!(c.pixels.iter().all(|p| p[3] == 0.0), "a flat volume is fully transparent under gradient opacity");
    common::assert_no_validation_messages(&ctx);
}

#[test]
fn specialized_and_unspecialized_pipelines_agree() {
    let ctx = common::context();
    let volume = builtin::marschner_lobb(14).unwrap();
    let tf = TransferFunction::from_opacity(&[(0.0, [0.1, 0.2, 0.6], 0.0), (1.0, [1.0, 0.9, 0.7], 0.95)], 0.2).unwrap();
    let resources = SceneResources::new(&ctx, &volume, &tf, 256).unwrap();
    let mut caster = Renderer::new(&ctx).unwrap();
    let camera = Camera::orbit(DVec3::ZERO, 3.5, 40.0, 25.0, DVec3::Y, Projection::Perspective { fov_y_degrees: 45.0 });
    let base = RenderSettings { step: StepSize::Voxels(0.5), ..RenderSettings::default() };
    let combos = vec![
        base.clone(),
        RenderSettings { shading: Some(Shading::default()), jitter_seed: Some(5), ..base.clone() },
        RenderSettings { gradient_opacity: Some(2.0), early_termination: None, ..base.clone() },
        RenderSettings { preintegration: Some(Preintegration { resolution: 64 }), ..base.clone() },
        RenderSettings {
            clip_planes: vec![ClipPlane { normal: DVec3::new(1.0, 1.0, 0.0), offset: 0.2 }],
            crop_box: Some(CropBox { min: DVec3::splat(-0.8), max: DVec3::splat(0.9) }),
            ..base.clone()
        },
        RenderSettings { mode: CompositingMode::Maximum, ..base.clone() },
        RenderSettings { mode: CompositingMode::Minimum, ..base.clone() },
        RenderSettings { mode: CompositingMode::Average, ..base.clone() },
        RenderSettings { mode: CompositingMode::Additive, shading: Some(Shading::default()), ..base.clone() },
        RenderSettings { mode: CompositingMode::Isosurface { value: 0.5 }, ..base.clone() },
    ];
    for settings in &combos {
        caster.set_unspecialized(false);
        let specialized = caster.render(&RenderPath::RayCast, &resources, &camera, settings, 20, 16).unwrap();
        caster.set_unspecialized(true);
        let generic = caster.render(&RenderPath::RayCast, &resources, &camera, settings, 20, 16).unwrap();
        let (_, max) = vkdvr::render::image_difference(&specialized.pixels, &generic.pixels);
        assert!(max < 1e-5, "{:?}: specialized and unspecialized differ by {max}", settings.mode);
        assert_eq!(specialized.samples, generic.samples);
    }
    common::assert_no_validation_messages(&ctx);
}

#[test]
fn the_plan_lists_exactly_the_features_a_scene_uses() {
    let ctx = common::context();
    let volume = builtin::constant([2, 2, 2], [1.0; 3], 0.5).unwrap();
    let tf = TransferFunction::constant([1.0; 3], 1.0).unwrap();
    let resources = SceneResources::new(&ctx, &volume, &tf, 16).unwrap();
    let camera = ortho_z(1.0);
    let plain = RenderSettings { early_termination: None, ..RenderSettings::default() };
    let plan = RenderPlan::new(&resources, &camera, &plain);
    assert_eq!(plan.features_on(), vec!["emission-absorption", "exponentials", "packed-volume"]);
    let mip = RenderSettings { mode: CompositingMode::Maximum, shading: Some(Shading::default()), ..plain.clone() };
    let plan = RenderPlan::new(&resources, &camera, &mip);
    // Shading is meaningless for a projection and early termination for anything but EA.
    assert_eq!(plan.features_on(), vec!["maximum-intensity", "packed-volume"]);
    let rich = RenderSettings {
        shading: Some(Shading::default()),
        preintegration: Some(Preintegration::default()),
        clip_planes: vec![ClipPlane { normal: DVec3::X, offset: 0.0 }],
        jitter_seed: Some(1),
        early_termination: Some(0.01),
        filtering: Filtering::Manual,
        ..plain.clone()
    };
    let plan = RenderPlan::new(&resources, &camera, &rich);
    assert_eq!(
        plan.features_on(),
        vec![
            "emission-absorption",
            "shading",
            "gradients",
            "pre-integration",
            "clip-planes",
            "jitter",
            "early-termination",
            "exponentials",
            "manual-trilinear"
        ]
    );
    let resources_listed = plan.resources(&volume, 16, 8, 8);
    assert!(resources_listed.iter().any(|(n, b)| n.contains("pre-integration") && *b == 256 * 256 * 16));
    let plain_resources = RenderPlan::new(&resources, &camera, &plain).resources(&volume, 16, 8, 8);
    assert!(!plain_resources.iter().any(|(n, _)| n.contains("pre-integration")));
    // The caster creates no table for a scene that does not pre-integrate.
    let mut caster = Renderer::new(&ctx).unwrap();
    caster.render(&RenderPath::RayCast, &resources, &camera, &plain, 4, 4).unwrap();
    assert_eq!(caster.preintegration_builds(), 0);
    caster.render(&RenderPath::RayCast, &resources, &camera, &rich, 4, 4).unwrap();
    assert_eq!(caster.preintegration_builds(), 1);
    common::assert_no_validation_messages(&ctx);
}

/// Packed filtering (two fetches of the neighbour-packed copy) reconstructs the same field as
/// manual filtering (eight fetches, f32 weights), up to the order of the f32 lerps, for every
/// voxel type, in both paths.
#[test]
fn packed_filtering_equals_manual_filtering() {
    use vkdvr::render::SliceSettings;
    use vkdvr::scene::{VoxelData, VoxelType};
    let ctx = common::context();
    let noise = builtin::value_noise(24, 3, 11).unwrap();
    let VoxelData::U8(bytes) = noise.data() else { panic!("value noise is u8") };
    let as_type = |t: VoxelType| {
        let data = match t {
            VoxelType::U8 => VoxelData::U8(bytes.clone()),
            VoxelType::U16 => VoxelData::U16(bytes.iter().map(|&b| b as u16 * 257).collect()),
            VoxelType::I16 => VoxelData::I16(bytes.iter().map(|&b| b as i16 * 100 - 12000).collect()),
            VoxelType::F32 => VoxelData::F32(bytes.iter().map(|&b| b as f32 / 255.0).collect()),
        };
        Volume::new("noise", noise.dims(), [1.0, 0.8, 1.3], data).unwrap()
    };
    let camera = Camera::look_at(
        DVec3::new(30.0, 22.0, 40.0),
        DVec3::ZERO,
        DVec3::Y,
        Projection::Perspective { fov_y_degrees: 35.0 },
    );
    let mut caster = Renderer::new(&ctx).unwrap();
    let mut compositor = Renderer::new(&ctx).unwrap();
    for t in [VoxelType::U8, VoxelType::U16, VoxelType::I16, VoxelType::F32] {
        let volume = as_type(t);
        let (lo, hi) = volume.value_range();
        let tf = grey_ramp_tf(lo + 0.3 * (hi - lo), hi);
        let resources = SceneResources::new(&ctx, &volume, &tf, 512).unwrap();
        let settings =
            |filtering| RenderSettings { filtering, step: StepSize::Voxels(0.4), ..RenderSettings::default() };
        let packed_settings = settings(Filtering::Packed);
        assert!(RenderPlan::new(&resources, &camera, &packed_settings).packed_volume, "{t:?}");
        let packed = caster.render(&RenderPath::RayCast, &resources, &camera, &packed_settings, 24, 20).unwrap();
        let manual =
            caster.render(&RenderPath::RayCast, &resources, &camera, &settings(Filtering::Manual), 24, 20).unwrap();
        let hardware =
            caster.render(&RenderPath::RayCast, &resources, &camera, &settings(Filtering::Hardware), 24, 20).unwrap();
        let (_, packed_vs_manual) = vkdvr::render::image_difference(&packed.pixels, &manual.pixels);
        let (_, hardware_vs_manual) = vkdvr::render::image_difference(&hardware.pixels, &manual.pixels);
        eprintln!("{t:?}: packed - manual {packed_vs_manual:.1e}, hardware - manual {hardware_vs_manual:.1e}");
        assert!(packed_vs_manual < 2e-6, "{t:?}: ray caster, packed differs from manual by {packed_vs_manual}");
        assert!(packed.samples == manual.samples);
        let slicing = SliceSettings::default();
        let packed =
            compositor.render(&RenderPath::Slices(slicing), &resources, &camera, &packed_settings, 24, 20).unwrap();
        let manual = compositor
            .render(&RenderPath::Slices(slicing), &resources, &camera, &settings(Filtering::Manual), 24, 20)
            .unwrap();
        let (_, slices) = vkdvr::render::image_difference(&packed.pixels, &manual.pixels);
        assert!(slices < 2e-6, "{t:?}: slices, packed differs from manual by {slices}");
    }
    common::assert_no_validation_messages(&ctx);
}

/// Rays that leap over empty space share lavapipe's loop budget (65535 iterations in all) with
/// their samples: a ray of ~70 000 segments whose occupied half lies at its far end is sampled to
/// the end, and equals the render without skipping.
#[test]
fn skipping_rays_near_the_loop_budget_are_sampled_to_the_end() {
    let ctx = common::context();
    // A ramp along x; only values above 0.6 (the far part seen from -x) absorb.
    let volume = builtin::linear_ramp([64, 4, 4], [1.0; 3], 0).unwrap();
    let tf = TransferFunction::from_extinction(vec![
        ControlPoint { value: 0.0, color: [0.2, 0.5, 1.0], extinction: 0.0 },
        ControlPoint { value: 0.6, color: [0.2, 0.5, 1.0], extinction: 0.0 },
        ControlPoint { value: 1.0, color: [1.0, 0.8, 0.4], extinction: 0.05 },
    ])
    .unwrap();
    let resources = SceneResources::new(&ctx, &volume, &tf, 256).unwrap();
    let camera =
        Camera::look_at(DVec3::new(-100.0, 0.0, 0.0), DVec3::ZERO, DVec3::Y, Projection::Orthographic { height: 2.0 });
    let settings =
        RenderSettings { step: StepSize::World(64.0 / 70_000.0), early_termination: None, ..RenderSettings::default() };
    let mut caster = Renderer::new(&ctx).unwrap();
    let plan = RenderPlan::new(&resources, &camera, &settings);
    assert!(plan.empty_space_skipping && plan.unroll >= 2, "{plan:?}");
    let skip = caster.render(&RenderPath::RayCast, &resources, &camera, &settings, 4, 4).unwrap();
    let full = caster
        .render(
            &RenderPath::RayCast,
            &resources,
            &camera,
            &RenderSettings { empty_space_skipping: false, ..settings.clone() },
            4,
            4,
        )
        .unwrap();
    let (_, max) = vkdvr::render::image_difference(&skip.pixels, &full.pixels);
    assert!(max < 2e-6, "skipping changed the image by {max}");
    // Every pixel took all ~70 000 segments without skipping, and at most the occupied ~45 %
    // (plus a brick of margin) with it.
    assert!(full.samples >= 16 * 69_990, "{}", full.samples);
    assert!(skip.samples * 2 < full.samples, "{} vs {}", skip.samples, full.samples);
    // The colour is there: the far, absorbing part was reached.
    assert!(skip.pixels.iter().all(|p| p[0] > 0.05), "{:?}", skip.pixels[0]);
    common::assert_no_validation_messages(&ctx);
}

/// Empty-space skipping leaves the image unchanged and takes fewer samples, on real data
/// (the MRI head with its transfer function: two thirds of the bricks are empty) and with every
/// EA option that interacts with it (jitter, pre-integration, early termination, additive).
#[test]
fn empty_space_skipping_changes_nothing_but_the_sample_count() {
    let ctx = common::context();
    let (resources, camera) = common::brainsmall(&ctx);
    assert!(resources.brick_grid().empty_fraction > 0.5, "{}", resources.brick_grid().empty_fraction);
    let mut caster = Renderer::new(&ctx).unwrap();
    let base = RenderSettings { step: StepSize::Voxels(0.7), ..RenderSettings::default() };
    let variants = [
        base.clone(),
        RenderSettings { jitter_seed: Some(9), early_termination: None, ..base.clone() },
        RenderSettings { preintegration: Some(Preintegration { resolution: 128 }), ..base.clone() },
        RenderSettings { mode: CompositingMode::Additive, ..base.clone() },
    ];
    for settings in variants {
        let skip = caster.render(&RenderPath::RayCast, &resources, &camera, &settings, 40, 48).unwrap();
        assert!(RenderPlan::new(&resources, &camera, &settings).empty_space_skipping);
        let no_skip_settings = RenderSettings { empty_space_skipping: false, ..settings.clone() };
        let full = caster.render(&RenderPath::RayCast, &resources, &camera, &no_skip_settings, 40, 48).unwrap();
        let (_, max) = vkdvr::render::image_difference(&skip.pixels, &full.pixels);
        eprintln!("{:?}: samples {} -> {}, max difference {max:.2e}", settings.mode, full.samples, skip.samples);
        assert!(max < 2e-6, "skipping changed the image by {max}");
        assert!(skip.samples * 3 < full.samples * 2, "skipping saved too little: {} vs {}", skip.samples, full.samples);
    }
    common::assert_no_validation_messages(&ctx);
}
