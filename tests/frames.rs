//! Frames without rebuilds: what may change per frame changes only uniforms (or, for the
//! transfer function, its table), both paths share one renderer, and the pipeline cache can be
//! saved and loaded.

mod common;

use glam::DVec3;
use vkdvr::render::{RenderPath, Renderer, SceneResources};
use vkdvr::scene::{builtin, Camera, ClipPlane, ControlPoint, Projection, RenderSettings, StepSize, TransferFunction};
use vkdvr::vk::{ContextOptions, GpuContext, Validation};

fn tf(red: f64) -> TransferFunction {
    TransferFunction::from_opacity(
        &[(0.0, [red, 0.2, 0.1], 0.0), (0.5, [0.9, red, 0.3], 0.4), (1.0, [0.2, 0.5, red], 0.9)],
        0.1,
    )
    .unwrap()
}

fn camera(azimuth: f64) -> Camera {
    Camera::orbit(DVec3::ZERO, 4.0, azimuth, 20.0, DVec3::Y, Projection::Perspective { fov_y_degrees: 35.0 })
}

/// Camera, background, step and clip-plane offsets change per frame through the uniforms: no
/// pipeline is added after the first frame of each path. A new transfer function uploads its
/// table only — the volume image is the same object — and renders exactly what fresh resources
/// with that transfer function render.
#[test]
fn per_frame_changes_make_no_new_pipelines_and_a_new_transfer_function_uploads_only_its_table() {
    let ctx = common::context();
    let volume = builtin::marschner_lobb(20).unwrap();
    let mut resources = SceneResources::new(&ctx, &volume, &tf(1.0), 128).unwrap();
    let mut renderer = Renderer::new(&ctx).unwrap();
    let base = RenderSettings {
        clip_planes: vec![ClipPlane { normal: DVec3::X, offset: 0.5 }],
        early_termination: None,
        ..RenderSettings::default()
    };
    let paths = [RenderPath::RayCast, RenderPath::slices()];
    let mut last = Vec::new();
    for path in &paths {
        last.push(renderer.render(path, &resources, &camera(0.0), &base, 24, 20).unwrap().pixels);
    }
    let pipelines = renderer.pipeline_count();
    assert_eq!(pipelines, 2, "one pipeline per path");
    for frame in 1..4 {
        let settings = RenderSettings {
            background: [0.1 * frame as f64, 0.0, 0.2],
            clip_planes: vec![ClipPlane { normal: DVec3::X, offset: 0.5 - 0.2 * frame as f64 }],
            step: StepSize::Voxels(0.5 + 0.1 * frame as f64),
            ..base.clone()
        };
        for (i, path) in paths.iter().enumerate() {
            let out = renderer.render(path, &resources, &camera(20.0 * frame as f64), &settings, 24, 20).unwrap();
            assert_ne!(out.pixels, last[i], "frame {frame} on {} did not change", path.name());
            last[i] = out.pixels;
        }
        assert_eq!(renderer.pipeline_count(), pipelines, "frame {frame} built a pipeline");
    }

    let volume_image = resources.volume_image.handle();
    let before = renderer.render(&RenderPath::RayCast, &resources, &camera(0.0), &base, 24, 20).unwrap();
    resources.set_transfer_function(&ctx, &tf(0.3)).unwrap();
    assert_eq!(resources.volume_image.handle(), volume_image, "the volume was uploaded again");
    let fresh = SceneResources::new(&ctx, &volume, &tf(0.3), 128).unwrap();
    for path in &paths {
        let changed = renderer.render(path, &resources, &camera(0.0), &base, 24, 20).unwrap();
        let expected = renderer.render(path, &fresh, &camera(0.0), &base, 24, 20).unwrap();
        assert_eq!(changed.pixels, expected.pixels, "{}", path.name());
        if *path == RenderPath::RayCast {
            assert_ne!(changed.pixels, before.pixels, "the new transfer function changed nothing");
        }
    }
    assert_eq!(renderer.pipeline_count(), pipelines);
    common::assert_no_validation_messages(&ctx);
}

/// Pre-integration tables are shared by both paths and kept per step: alternating two steps
/// (or the two paths) builds each table once.
#[test]
fn preintegration_tables_are_cached_across_steps_and_paths() {
    let ctx = common::context();
    let volume = builtin::marschner_lobb(12).unwrap();
    let points = vec![
        ControlPoint { value: 0.0, color: [0.2, 0.4, 0.9], extinction: 0.0 },
        ControlPoint { value: 1.0, color: [1.0, 0.8, 0.3], extinction: 30.0 },
    ];
    let resources =
        SceneResources::new(&ctx, &volume, &TransferFunction::from_extinction(points).unwrap(), 64).unwrap();
    let mut renderer = Renderer::new(&ctx).unwrap();
    let settings = |voxels: f64| RenderSettings {
        step: StepSize::Voxels(voxels),
        preintegration: Some(vkdvr::scene::Preintegration { resolution: 32 }),
        early_termination: None,
        ..RenderSettings::default()
    };
    for _ in 0..3 {
        for step in [0.5, 1.0] {
            renderer.render(&RenderPath::RayCast, &resources, &camera(10.0), &settings(step), 8, 8).unwrap();
        }
        // The slices' full segment (one voxel layer along the view) is a third length.
        renderer.render(&RenderPath::slices(), &resources, &camera(10.0), &settings(0.5), 8, 8).unwrap();
    }
    assert_eq!(renderer.preintegration_builds(), 3, "one table per step and path");
    common::assert_no_validation_messages(&ctx);
}

/// The pipeline cache is saved when the context drops, with a header naming this device; a
/// second context loads it and renders the same image.
#[test]
fn the_pipeline_cache_is_saved_and_loaded() {
    let dir = std::env::temp_dir().join(format!("vkdvr-pipeline-cache-{}", std::process::id()));
    let file = dir.join("pipelines.bin");
    let _ = std::fs::remove_dir_all(&dir);
    let options = ContextOptions {
        validation: Validation::Required,
        device_selector: std::env::var("VKDVR_DEVICE").ok().filter(|s| !s.is_empty()),
        pipeline_cache: Some(file.clone()),
        ..ContextOptions::default()
    };
    let volume = builtin::marschner_lobb(10).unwrap();
    let render = |ctx: &std::sync::Arc<GpuContext>| {
        let resources = SceneResources::new(ctx, &volume, &tf(0.7), 64).unwrap();
        let mut renderer = Renderer::new(ctx).unwrap();
        renderer.render(&RenderPath::RayCast, &resources, &camera(30.0), &RenderSettings::default(), 12, 12).unwrap()
    };
    let first = {
        let ctx = GpuContext::new(&options).unwrap();
        let out = render(&ctx);
        common::assert_no_validation_messages(&ctx);
        out
    };
    let data = std::fs::read(&file).expect("the cache was not saved");
    assert!(data.len() >= 32, "{} bytes", data.len());
    assert_eq!(u32::from_le_bytes([data[0], data[1], data[2], data[3]]), 32, "header length");
    let ctx = GpuContext::new(&options).unwrap();
    let info = ctx.device_info();
    assert_eq!(u32::from_le_bytes([data[8], data[9], data[10], data[11]]), info.vendor_id);
    assert_eq!(data[16..32], info.pipeline_cache_uuid);
    let second = render(&ctx);
    assert_eq!(first.pixels, second.pixels);
    common::assert_no_validation_messages(&ctx);
    drop(ctx);
    // A file from another device or driver (here: a corrupted UUID) is ignored, not loaded.
    let mut foreign = data.clone();
    foreign[20] ^= 0xff;
    std::fs::write(&file, &foreign).unwrap();
    let ctx = GpuContext::new(&options).unwrap();
    assert_eq!(render(&ctx).pixels, first.pixels);
    common::assert_no_validation_messages(&ctx);
    drop(ctx);
    let _ = std::fs::remove_dir_all(&dir);
}

/// The box convention: a constant 4 × 4 × 8 slab seen along −z is `8 · 0.25` deep in cells and
/// `7 · 0.25` between the voxel centres; both paths give the closed form of each, and the
/// voxel-centre render is the cell render cropped to the centre box, bit for bit.
#[test]
fn the_box_convention_sets_the_depth_integrated() {
    use vkdvr::scene::{BoxConvention, CropBox};
    let ctx = common::context();
    let volume = builtin::constant([4, 4, 8], [0.25, 0.25, 0.25], 0.5).unwrap();
    let color = [0.8, 0.5, 0.1];
    let sigma = 0.9;
    let resources = SceneResources::new(&ctx, &volume, &TransferFunction::constant(color, sigma).unwrap(), 16).unwrap();
    // The image covers only the centre box's face (0.75 of the 1-unit-wide slab), so every
    // pixel's ray crosses the whole depth under both conventions.
    let camera =
        Camera::look_at(DVec3::new(0.0, 0.0, 5.0), DVec3::ZERO, DVec3::Y, Projection::Orthographic { height: 0.6 });
    let base = RenderSettings {
        step: StepSize::World(0.01),
        early_termination: None,
        background: [0.2, 0.3, 0.4],
        ..RenderSettings::default()
    };
    let mut renderer = Renderer::new(&ctx).unwrap();
    for path in [RenderPath::RayCast, RenderPath::slices()] {
        for (convention, depth) in [(BoxConvention::Cells, 2.0), (BoxConvention::VoxelCentres, 1.75)] {
            let settings = RenderSettings { box_convention: convention, ..base.clone() };
            let out = renderer.render(&path, &resources, &camera, &settings, 8, 8).unwrap();
            let t = (-sigma * depth).exp();
            for p in &out.pixels {
                for c in 0..3 {
                    let exact = color[c] * (1.0 - t) + t * settings.background[c];
                    assert!((p[c] as f64 - exact).abs() < 1e-5, "{} {convention:?}: {} vs {exact}", path.name(), p[c]);
                }
            }
            if convention == BoxConvention::VoxelCentres {
                assert!(out.plan.features_on().contains(&"crop-box"));
                let cropped = RenderSettings {
                    crop_box: Some(CropBox {
                        min: DVec3::new(-0.375, -0.375, -0.875),
                        max: DVec3::new(0.375, 0.375, 0.875),
                    }),
                    ..base.clone()
                };
                let same = renderer.render(&path, &resources, &camera, &cropped, 8, 8).unwrap();
                assert_eq!(same.pixels, out.pixels, "{}", path.name());
            }
        }
    }
    common::assert_no_validation_messages(&ctx);
}
