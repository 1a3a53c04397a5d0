//! Bricked volumes (src/render/bricks.rs) against the same volume in one image: both paths,
//! every mode and feature, both f32-weighted filterings, bricks that do not divide the volume,
//! the camera inside a brick; then bricking chosen by itself (beyond maxImageDimension3D,
//! beyond the memory budget) and the refusals. Lavapipe, validation required and silent.

mod common;

use glam::DVec3;
use vkdvr::render::bricks::{BrickReason, VolumeStorage};
use vkdvr::render::{
    Frame, RenderOutput, RenderPath, Renderer, SceneResources, SliceGeometry, SliceOrder, SliceSettings,
};
use vkdvr::scene::{
    builtin, Camera, ClipPlane, CompositingMode, ControlPoint, CropBox, Filtering, Preintegration, Projection,
    RenderSettings, Shading, TransferFunction, Volume, VoxelData,
};

/// 23 x 17 x 29 u8 voxels (bricks of 5 or 8 divide none of the sides): the Marschner–Lobb
/// signal for x < 0.35, zero beyond it, so some bricks are constant and share a slot.
fn field() -> Volume {
    let ml =
        builtin::sample_field("ml", [23, 17, 29], |p| if p.x < 0.35 { builtin::marschner_lobb_value(p) } else { 0.0 })
            .unwrap();
    let VoxelData::F32(values) = ml.data().unwrap() else { unreachable!("sample_field gives f32") };
    let bytes = values.iter().map(|&v| (v * 255.0).round() as u8).collect();
    Volume::new("ml-u8", ml.dims(), ml.spacing(), VoxelData::U8(bytes)).unwrap()
}

fn tf() -> TransferFunction {
    TransferFunction::from_extinction(vec![
        ControlPoint { value: 0.0, color: [0.1, 0.2, 0.9], extinction: 0.0 },
        ControlPoint { value: 60.0, color: [0.1, 0.2, 0.9], extinction: 0.0 },
        ControlPoint { value: 128.0, color: [0.9, 0.5, 0.1], extinction: 2.0 },
        ControlPoint { value: 255.0, color: [1.0, 1.0, 1.0], extinction: 5.0 },
    ])
    .unwrap()
}

fn orbit(azimuth: f64, elevation: f64) -> Camera {
    Camera::orbit(DVec3::ZERO, 4.0, azimuth, elevation, DVec3::Y, Projection::Perspective { fov_y_degrees: 40.0 })
}

/// The settings cases: every mode, and emission–absorption with each feature.
fn cases() -> Vec<(&'static str, RenderSettings)> {
    let base = RenderSettings { lut_resolution: 256, ..RenderSettings::default() };
    let clip = vec![ClipPlane { normal: DVec3::new(1.0, 1.0, 0.0), offset: 0.3 }];
    let crop = Some(CropBox { min: DVec3::new(-0.9, -0.7, -0.8), max: DVec3::new(0.6, 0.8, 0.5) });
    vec![
        ("emission-absorption", base.clone()),
        (
            "no skipping, no termination",
            RenderSettings { empty_space_skipping: false, early_termination: None, ..base.clone() },
        ),
        ("shading", RenderSettings { shading: Some(Shading::default()), ..base.clone() }),
        ("gradient opacity", RenderSettings { gradient_opacity: Some(200.0), ..base.clone() }),
        ("pre-integration", RenderSettings { preintegration: Some(Preintegration { resolution: 64 }), ..base.clone() }),
        ("clip plane and crop box", RenderSettings { clip_planes: clip, crop_box: crop, ..base.clone() }),
        ("maximum", RenderSettings { mode: CompositingMode::Maximum, ..base.clone() }),
        ("minimum", RenderSettings { mode: CompositingMode::Minimum, ..base.clone() }),
        ("average", RenderSettings { mode: CompositingMode::Average, ..base.clone() }),
        ("additive", RenderSettings { mode: CompositingMode::Additive, ..base.clone() }),
        (
            "shaded isosurface",
            RenderSettings {
                mode: CompositingMode::Isosurface { value: 120.0 },
                shading: Some(Shading::default()),
                ..base
            },
        ),
    ]
}

fn paths(settings: &RenderSettings) -> Vec<RenderPath> {
    let slices = |geometry, order| {
        RenderPath::Slices(SliceSettings { geometry, order, slices_per_dispatch: 7, ..SliceSettings::default() })
    };
    let mut list = vec![
        RenderPath::RayCast,
        slices(SliceGeometry::ObjectAligned { slices_per_voxel: 2 }, SliceOrder::FrontToBack),
    ];
    if !matches!(settings.mode, CompositingMode::Isosurface { .. }) {
        list.push(slices(SliceGeometry::ViewAligned, SliceOrder::BackToFront));
    }
    list
}

fn render(
    renderer: &mut Renderer,
    path: &RenderPath,
    resources: &SceneResources,
    camera: &Camera,
    settings: &RenderSettings,
) -> RenderOutput {
    renderer.render(path, resources, camera, settings, 40, 32).unwrap()
}

/// Largest difference in any channel, alpha included (alpha holds 1 − T or the projected value).
fn max_difference(a: &RenderOutput, b: &RenderOutput) -> f64 {
    a.pixels
        .iter()
        .zip(&b.pixels)
        .flat_map(|(p, q)| (0..4).map(move |c| (p[c] as f64 - q[c] as f64).abs()))
        .fold(0.0, f64::max)
}

fn bricked(
    ctx: &std::sync::Arc<vkdvr::vk::GpuContext>,
    volume: &Volume,
    tf: &TransferFunction,
    lut: u32,
    brick: u32,
) -> SceneResources {
    let storage = VolumeStorage { brick_size: Some(brick), ..VolumeStorage::default() };
    SceneResources::with_storage(ctx, volume, tf, lut, &storage).unwrap()
}

#[test]
fn bricked_renders_equal_the_single_image_in_both_paths_every_mode_and_feature() {
    let ctx = common::context();
    let (volume, tf) = (field(), tf());
    let single = SceneResources::new(&ctx, &volume, &tf, 256).unwrap();
    assert!(single.bricks().is_none());
    let five = bricked(&ctx, &volume, &tf, 256, 5);
    let layout = five.bricks().expect("bricked").clone();
    assert_eq!(layout.grid, [5, 4, 6]);
    assert_eq!(layout.reason, BrickReason::Requested);
    assert!(layout.constant_bricks > 0 && layout.slots < 5 * 4 * 6, "{}", layout.describe());
    let eight = bricked(&ctx, &volume, &tf, 256, 8);
    let mut renderer = Renderer::new(&ctx).unwrap();
    let camera = orbit(35.0, 20.0);
    let mut worst = 0.0f64;
    let mut compared = 0;
    // Every case on every path with bricks of 5 (packed filtering, the default); bricks of 8 and
    // the manual filter on the ray caster, and the manual filter on the slices for a few cases.
    for (name, settings) in cases() {
        let manual = RenderSettings { filtering: Filtering::Manual, ..settings.clone() };
        let few = matches!(name, "emission-absorption" | "shading" | "shaded isosurface");
        for path in paths(&settings) {
            let ray = path == RenderPath::RayCast;
            let mut runs = vec![(&settings, &five)];
            if ray {
                runs.extend([(&settings, &eight), (&manual, &five)]);
            } else if few {
                runs.push((&manual, &eight));
            }
            let mut references: Vec<(Filtering, RenderOutput)> = Vec::new();
            for (settings, resources) in runs {
                let reference = match references.iter().position(|(f, _)| *f == settings.filtering) {
                    Some(i) => &references[i].1,
                    None => {
                        let out = render(&mut renderer, &path, &single, &camera, settings);
                        assert!(out.pixels.iter().any(|p| p[0] > 0.01), "{name}: the reference image is empty");
                        references.push((settings.filtering, out));
                        &references[references.len() - 1].1
                    }
                };
                let frame = Frame { path: &path, camera: &camera, settings, width: 40, height: 32 };
                let plan = renderer.plan(resources, &frame).unwrap();
                assert!(plan.features_on().contains(&"bricked-volume"), "{name}: {:?}", plan.features_on());
                let out = render(&mut renderer, &path, resources, &camera, settings);
                let d = max_difference(reference, &out);
                let (brick, filtering) = (resources.bricks().map_or(0, |b| b.brick_size), settings.filtering);
                assert!(d <= 1e-6, "{name}, {filtering:?}, {path:?}, bricks of {brick}: differs by {d}");
                assert_eq!(out.samples, reference.samples, "{name}, {path:?}: samples differ");
                worst = worst.max(d);
                compared += 1;
            }
        }
    }
    eprintln!("{compared} bricked renders, largest difference from the single image {worst:e}");
    common::assert_no_validation_messages(&ctx);
}

#[test]
fn the_hardware_filter_is_replaced_by_f32_weights_when_bricked_and_the_camera_may_sit_inside_a_brick() {
    let ctx = common::context();
    let (volume, tf) = (field(), tf());
    let single = SceneResources::new(&ctx, &volume, &tf, 256).unwrap();
    let five = bricked(&ctx, &volume, &tf, 256, 5);
    let mut renderer = Renderer::new(&ctx).unwrap();
    // The sampler's filter would blend neighbouring slots: bricked plans weight in f32, which is
    // the manual filter's image.
    let hardware = RenderSettings { filtering: Filtering::Hardware, lut_resolution: 256, ..RenderSettings::default() };
    let manual = RenderSettings { filtering: Filtering::Manual, ..hardware.clone() };
    let camera = orbit(-20.0, 10.0);
    let frame = Frame { path: &RenderPath::RayCast, camera: &camera, settings: &hardware, width: 40, height: 32 };
    assert!(renderer.plan(&five, &frame).unwrap().features_on().contains(&"manual-trilinear"));
    let reference = render(&mut renderer, &RenderPath::RayCast, &single, &camera, &manual);
    let out = render(&mut renderer, &RenderPath::RayCast, &five, &camera, &hardware);
    assert!(max_difference(&reference, &out) <= 1e-6);

    // The eye inside the volume, in brick (2, 1, 3) of the 5-voxel bricks, looking across
    // brick boundaries in every direction.
    let eye = DVec3::new(-0.05, -0.1, 0.1);
    for target in [DVec3::new(-1.0, 0.0, 0.0), DVec3::new(0.3, 0.8, -1.0)] {
        let inside = Camera::look_at(eye, target, DVec3::Y, Projection::Perspective { fov_y_degrees: 70.0 });
        for path in paths(&manual) {
            let reference = render(&mut renderer, &path, &single, &inside, &manual);
            assert!(reference.pixels.iter().any(|p| p[0] > 0.01), "{path:?}: nothing seen from inside");
            let out = render(&mut renderer, &path, &five, &inside, &manual);
            let d = max_difference(&reference, &out);
            assert!(d <= 1e-6, "{path:?} from inside a brick, towards {target}: differs by {d}");
        }
    }
    common::assert_no_validation_messages(&ctx);
}

#[test]
fn a_volume_beyond_max_image_dimension_3d_is_bricked_and_renders_the_exact_slab() {
    let ctx = common::context();
    let max = ctx.device_info().limits.max_image_dimension3_d;
    let n = max + 3;
    // Varying values (so few bricks are constant) under a constant transfer function: a ray
    // along x through the whole length L = 2 has T = exp(-sigma L) exactly.
    let data: Vec<u8> = (0..4 * n).map(|i| (i % 251) as u8).collect();
    let long = Volume::new("long", [n, 2, 2], [2.0 / n as f64, 1.0, 1.0], VoxelData::U8(data)).unwrap();
    let (color, sigma) = ([0.8, 0.6, 0.4], 0.7);
    let tf = TransferFunction::constant(color, sigma).unwrap();
    let resources = SceneResources::new(&ctx, &long, &tf, 16).unwrap();
    let layout = resources.bricks().expect("a volume beyond maxImageDimension3D is bricked");
    assert_eq!(layout.reason, BrickReason::ImageLimit { max_dimension: max });
    assert!(layout.atlas_dims().iter().all(|&d| d <= max), "{}", layout.describe());
    let camera =
        Camera::look_at(DVec3::new(-3.0, 0.0, 0.0), DVec3::ZERO, DVec3::Y, Projection::Orthographic { height: 1.0 });
    let settings = RenderSettings { early_termination: None, ..RenderSettings::default() };
    let mut renderer = Renderer::new(&ctx).unwrap();
    for path in [RenderPath::RayCast, RenderPath::Slices(SliceSettings::default())] {
        let out = renderer.render(&path, &resources, &camera, &settings, 4, 4).unwrap();
        let t = (-sigma * 2.0f64).exp();
        for p in &out.pixels {
            for c in 0..3 {
                let expected = color[c] * (1.0 - t);
                assert!((p[c] as f64 - expected).abs() < 1e-4, "{path:?}: {} against {expected}", p[c]);
            }
        }
    }
    common::assert_no_validation_messages(&ctx);
}

#[test]
fn a_volume_beyond_the_budget_is_bricked_and_a_budget_below_one_brick_is_a_clear_error() {
    let ctx = common::context();
    // 150^3 u8 of zeros (3.4 MB) with a ball in one corner: the default bricks (32: their atlas
    // is the smallest for 150 voxels a side) leave 118 of 125 constant, so the atlas (eight slots)
    // fits a 1 MiB budget the single image does not.
    let n = 150u32;
    let mut data = vec![0u8; (n * n * n) as usize];
    for z in 0..40usize {
        for y in 0..40usize {
            for x in 0..40usize {
                let r2 = (x as f64 - 20.0).powi(2) + (y as f64 - 20.0).powi(2) + (z as f64 - 20.0).powi(2);
                data[x + 150 * (y + 150 * z)] = (255.0 * (1.0 - r2 / 400.0).max(0.0)) as u8;
            }
        }
    }
    let volume = Volume::new("corner-ball", [n; 3], [2.0 / n as f64; 3], VoxelData::U8(data)).unwrap();
    let tf = tf();
    let budget = VolumeStorage { memory_budget: Some(1 << 20), brick_size: None };
    let resources = SceneResources::with_storage(&ctx, &volume, &tf, 256, &budget).unwrap();
    let layout = resources.bricks().expect("over budget: bricked");
    assert_eq!(layout.reason, BrickReason::Budget { budget: 1 << 20 });
    assert_eq!((layout.brick_size, layout.bricks(), layout.constant_bricks, layout.slots), (32, 125, 118, 8));
    assert!(resources.resident_volume_bytes() <= 1 << 20);
    let single = SceneResources::new(&ctx, &volume, &tf, 256).unwrap();
    let mut renderer = Renderer::new(&ctx).unwrap();
    let camera = orbit(200.0, -30.0);
    // The budget leaves no room for the packed copy: the manual filter's image (the same one).
    let settings = RenderSettings { lut_resolution: 256, ..RenderSettings::default() };
    let manual = RenderSettings { filtering: Filtering::Manual, ..settings.clone() };
    let reference = render(&mut renderer, &RenderPath::RayCast, &single, &camera, &manual);
    assert!(reference.pixels.iter().any(|p| p[0] > 0.01));
    let out = render(&mut renderer, &RenderPath::RayCast, &resources, &camera, &settings);
    assert!(max_difference(&reference, &out) <= 1e-6);

    // A budget smaller than one brick's slot.
    let tiny = VolumeStorage { memory_budget: Some(500), brick_size: Some(8) };
    let err = SceneResources::with_storage(&ctx, &field(), &tf, 256, &tiny).err().expect("refused").to_string();
    assert!(err.contains("memory budget of 500 bytes") && err.contains("ml-u8"), "{err}");
    // Bricks larger than the device's images.
    let max = ctx.device_info().limits.max_image_dimension3_d;
    let huge = VolumeStorage { memory_budget: None, brick_size: Some(max) };
    let err = SceneResources::with_storage(&ctx, &field(), &tf, 256, &huge).err().expect("refused").to_string();
    assert!(err.contains("maxImageDimension3D"), "{err}");
    common::assert_no_validation_messages(&ctx);
}

/// Views along x, y and z each way (the slicing or chunk axis), one from inside the volume, one
/// orthographic.
fn streaming_cameras() -> Vec<Camera> {
    vec![
        orbit(80.0, 10.0),
        orbit(-100.0, -15.0),
        orbit(20.0, 75.0),
        orbit(200.0, -70.0),
        orbit(10.0, 5.0),
        orbit(170.0, 20.0),
        Camera::look_at(
            DVec3::new(-0.05, -0.1, 0.1),
            DVec3::new(0.3, 0.8, -1.0),
            DVec3::Y,
            Projection::Perspective { fov_y_degrees: 70.0 },
        ),
        Camera { projection: Projection::Orthographic { height: 2.5 }, ..orbit(-30.0, 25.0) },
    ]
}

/// The test field in bricks of 5 (5 x 4 x 6 of them) with a memory budget of about `slots`
/// atlas slots of 6^3 texels (and the page table): streamed where that is below the 97 it needs.
fn field_streamed(
    ctx: &std::sync::Arc<vkdvr::vk::GpuContext>,
    volume: &Volume,
    tf: &TransferFunction,
    slots: u64,
) -> SceneResources {
    let storage = VolumeStorage { memory_budget: Some(slots * 6 * 6 * 6 + 5 * 4 * 6 * 16), brick_size: Some(5) };
    SceneResources::with_storage(ctx, volume, tf, 256, &storage).unwrap()
}

/// The chunks a streamed view-aligned frame went through (its dispatches are windows of K steps
/// within each chunk, named after both).
fn view_chunks(out: &RenderOutput) -> usize {
    let chunks: std::collections::BTreeSet<&str> = out
        .passes
        .iter()
        .filter(|p| p.name.starts_with("slabs "))
        .filter_map(|p| p.name.split_once(", "))
        .map(|(_, c)| c)
        .collect();
    chunks.len()
}

/// Object-aligned slices in the given order, K slabs per dispatch.
fn object_slices(order: SliceOrder, k: u32) -> RenderPath {
    RenderPath::Slices(SliceSettings {
        geometry: SliceGeometry::ObjectAligned { slices_per_voxel: 1 },
        order,
        slices_per_dispatch: k,
        ..SliceSettings::default()
    })
}

#[test]
fn a_volume_beyond_the_budget_streams_its_bricks_through_object_aligned_slices_to_the_same_image() {
    let ctx = common::context();
    let (volume, tf) = (field(), tf());
    // Bricks of 5 (5 x 4 x 6, a layer holds at most 30) in an atlas of about 80 slots.
    let streamed = field_streamed(&ctx, &volume, &tf, 80);
    let layout = streamed.bricks().expect("bricked").clone();
    assert!(layout.streamed && streamed.streamed(), "{}", layout.describe());
    assert!(layout.slots < 5 * 4 * 6, "{}", layout.describe());
    let single = SceneResources::new(&ctx, &volume, &tf, 256).unwrap();
    let mut renderer = Renderer::new(&ctx).unwrap();
    // Streamed atlases are not neighbour-packed: the manual filter's image is the reference.
    let base = RenderSettings { filtering: Filtering::Manual, lut_resolution: 256, ..RenderSettings::default() };
    let cases = [
        ("emission-absorption", base.clone()),
        ("shading", RenderSettings { shading: Some(Shading::default()), ..base.clone() }),
        ("pre-integration", RenderSettings { preintegration: Some(Preintegration { resolution: 64 }), ..base.clone() }),
        (
            "clip plane and crop box",
            RenderSettings {
                clip_planes: vec![ClipPlane { normal: DVec3::new(1.0, 1.0, 0.0), offset: 0.3 }],
                crop_box: Some(CropBox { min: DVec3::new(-0.9, -0.7, -0.8), max: DVec3::new(0.6, 0.8, 0.5) }),
                ..base.clone()
            },
        ),
        ("maximum", RenderSettings { mode: CompositingMode::Maximum, ..base.clone() }),
        ("average", RenderSettings { mode: CompositingMode::Average, ..base.clone() }),
        ("additive", RenderSettings { mode: CompositingMode::Additive, ..base.clone() }),
        ("isosurface", RenderSettings { mode: CompositingMode::Isosurface { value: 120.0 }, ..base.clone() }),
    ];
    let cameras = streaming_cameras();
    let mut compared = 0;
    for (name, settings) in &cases {
        for (c, camera) in cameras.iter().enumerate() {
            if c > 1 && *name != "emission-absorption" && *name != "isosurface" {
                continue;
            }
            for order in [SliceOrder::FrontToBack, SliceOrder::BackToFront] {
                if order == SliceOrder::BackToFront && name.starts_with("isosurface") {
                    continue;
                }
                let path = object_slices(order, 64);
                let reference = render(&mut renderer, &path, &single, camera, settings);
                let out = render(&mut renderer, &path, &streamed, camera, settings);
                let d = max_difference(&reference, &out);
                assert!(d <= 1e-6, "{name}, camera {c}, {order:?}: streamed differs by {d}");
                assert_eq!(out.samples, reference.samples, "{name}, camera {c}, {order:?}");
                if let vkdvr::render::FramePlan::Slices { slabs, .. } = &out.plan {
                    // K was lowered so that one dispatch's layers fit the atlas.
                    assert!(slabs.dispatches > 1, "{name}, camera {c}: {} dispatch(es)", slabs.dispatches);
                }
                compared += 1;
            }
        }
    }
    eprintln!("{compared} streamed renders equal to the single image");

    // An atlas too small for the layers of one slab.
    let camera = orbit(35.0, 20.0);
    let small = field_streamed(&ctx, &volume, &tf, 12);
    let err = renderer.render(&object_slices(SliceOrder::FrontToBack, 64), &small, &camera, &base, 8, 8);
    let err = err.unwrap_err().to_string();
    assert!(err.contains("one slab's layers") && err.contains("--memory-budget"), "{err}");
    common::assert_no_validation_messages(&ctx);
}

#[test]
fn a_streamed_volume_renders_view_aligned_slices_chunk_by_chunk_to_the_same_image() {
    let ctx = common::context();
    let (volume, tf) = (field(), tf());
    // Bricks of 5 (5 x 4 x 6) in an atlas of about 80 slots: a few layers at a time.
    let streamed = field_streamed(&ctx, &volume, &tf, 80);
    assert!(streamed.streamed(), "{}", streamed.bricks().unwrap().describe());
    let single = SceneResources::new(&ctx, &volume, &tf, 256).unwrap();
    let mut renderer = Renderer::new(&ctx).unwrap();
    let view = |order, accumulator| {
        RenderPath::Slices(SliceSettings {
            geometry: SliceGeometry::ViewAligned,
            order,
            slices_per_dispatch: 16,
            accumulator,
        })
    };
    // Streamed atlases are not neighbour-packed: the manual filter's image is the reference.
    let cases: Vec<(&str, RenderSettings)> = cases()
        .into_iter()
        .map(|(name, settings)| (name, RenderSettings { filtering: Filtering::Manual, ..settings }))
        .collect();
    let cameras = streaming_cameras();
    let (mut compared, mut most_chunks) = (0, 0);
    // Windows of K = 16 steps: more dispatches than chunks, fewer than chunks x windows (a chunk
    // leaves out the windows whose slabs miss its part of the box).
    let (mut windowed, mut culled) = (false, false);
    for (name, settings) in &cases {
        for (c, camera) in cameras.iter().enumerate() {
            if c > 1 && c < 6 && !matches!(*name, "emission-absorption" | "shaded isosurface" | "pre-integration") {
                continue;
            }
            // Back to front where the mode has it (all but the isosurface).
            let orders: &[SliceOrder] = if matches!(settings.mode, CompositingMode::Isosurface { .. }) {
                &[SliceOrder::FrontToBack]
            } else {
                &[SliceOrder::FrontToBack, SliceOrder::BackToFront]
            };
            for &order in orders {
                let path = view(order, vkdvr::render::AccumulatorFormat::Rgba32F);
                let reference = render(&mut renderer, &path, &single, camera, settings);
                let out = render(&mut renderer, &path, &streamed, camera, settings);
                let d = max_difference(&reference, &out);
                assert!(d == 0.0, "{name}, camera {c}, {order:?}: streamed view-aligned slices differ by {d}");
                assert_eq!(out.samples, reference.samples, "{name}, camera {c}, {order:?}: samples differ");
                let chunks = view_chunks(&out);
                assert!(chunks > 1, "{name}, camera {c}, {order:?}: {chunks} chunk(s)");
                let dispatches = out.passes.iter().filter(|p| p.name.starts_with("slabs ")).count();
                let slices = out.plan.slabs().map_or(0, |s| s.slices);
                windowed |= dispatches > chunks;
                culled |= dispatches < chunks * slices.div_ceil(16) as usize;
                if matches!(*name, "emission-absorption" | "additive" | "shading") {
                    // Skipping (on in both) leaves the image as it is without: per pixel, the
                    // slabs before the first occupied one and after the last add nothing.
                    let off = RenderSettings { empty_space_skipping: false, ..settings.clone() };
                    let full = render(&mut renderer, &path, &single, camera, &off);
                    let d = max_difference(&full, &out);
                    assert!(d == 0.0, "{name}, camera {c}, {order:?}: streamed with skipping differs by {d}");
                    assert!(out.samples < full.samples, "{name}, camera {c}, {order:?}: skipping skipped nothing");
                }
                most_chunks = most_chunks.max(chunks);
                compared += 1;
            }
        }
    }
    assert!(windowed && culled, "windows: {windowed}, culled: {culled}");
    eprintln!("{compared} streamed view-aligned renders identical to the single image, up to {most_chunks} chunks");

    // A tighter atlas: chunks of one layer, on whichever axis their layers fit.
    let narrow = field_streamed(&ctx, &volume, &tf, 40);
    let mut fewest = usize::MAX;
    for (name, settings) in
        cases.iter().filter(|(n, _)| matches!(*n, "pre-integration" | "shaded isosurface" | "average"))
    {
        let order = if *name == "average" { SliceOrder::BackToFront } else { SliceOrder::FrontToBack };
        let path = view(order, vkdvr::render::AccumulatorFormat::Rgba32F);
        for (c, camera) in cameras.iter().enumerate() {
            let reference = render(&mut renderer, &path, &single, camera, settings);
            let out = render(&mut renderer, &path, &narrow, camera, settings);
            let d = max_difference(&reference, &out);
            assert!(d == 0.0, "{name}, camera {c}, narrow atlas: differs by {d}");
            assert_eq!(out.samples, reference.samples, "{name}, camera {c}, narrow atlas");
            fewest = fewest.min(view_chunks(&out));
        }
    }
    assert!(fewest >= 4, "the narrow atlas streamed in {fewest} chunks");

    // A half-float accumulator rounds the pixels' state where a dispatch ends: at every chunk's
    // end as well as every K slabs here, every K slabs in one image. The images differ by that
    // rounding only (8 half-float ulps at 1).
    let settings = &cases[0].1;
    let half = view(SliceOrder::FrontToBack, vkdvr::render::AccumulatorFormat::Rgba16F);
    for (c, camera) in cameras.iter().enumerate().take(3) {
        let reference = render(&mut renderer, &half, &single, camera, settings);
        let out = render(&mut renderer, &half, &streamed, camera, settings);
        let d = max_difference(&reference, &out);
        assert!(d <= 4e-3, "rgba16f, camera {c}: streamed differs by {d}");
        eprintln!("rgba16f, camera {c}: streamed differs by {d:e}");
        assert_eq!(out.samples, reference.samples, "rgba16f, camera {c}");
    }

    // An atlas too small for one chunk's layers says so.
    let small = field_streamed(&ctx, &volume, &tf, 12);
    let path = view(SliceOrder::FrontToBack, vkdvr::render::AccumulatorFormat::Rgba32F);
    let err = renderer.render(&path, &small, &orbit(35.0, 20.0), settings, 8, 8).unwrap_err().to_string();
    assert!(err.contains("one chunk of brick layers") && err.contains("--memory-budget"), "{err}");
    common::assert_no_validation_messages(&ctx);
}

/// Streamed frames (a submission per dispatch, uploads between them, state and slab ranges
/// carried across) under synchronization validation: the ray caster and both slice geometries,
/// with skipping (the default), twice each so that a frame follows a frame.
#[test]
fn streamed_frames_are_clean_under_synchronization_validation() {
    let options = vkdvr::vk::ContextOptions {
        validation: vkdvr::vk::Validation::Required,
        device_selector: std::env::var("VKDVR_DEVICE").ok().filter(|s| !s.is_empty()),
        sync_validation: true,
        ..vkdvr::vk::ContextOptions::default()
    };
    let ctx = vkdvr::vk::GpuContext::new(&options).unwrap();
    let (volume, tf) = (field(), tf());
    let streamed = field_streamed(&ctx, &volume, &tf, 80);
    assert!(streamed.streamed());
    let mut renderer = Renderer::new(&ctx).unwrap();
    let settings = RenderSettings { filtering: Filtering::Manual, lut_resolution: 256, ..RenderSettings::default() };
    let additive = RenderSettings { mode: CompositingMode::Additive, ..settings.clone() };
    let view = |order| {
        RenderPath::Slices(SliceSettings {
            geometry: SliceGeometry::ViewAligned,
            order,
            slices_per_dispatch: 16,
            ..SliceSettings::default()
        })
    };
    let runs = [
        (RenderPath::RayCast, &settings),
        (object_slices(SliceOrder::FrontToBack, 8), &settings),
        (view(SliceOrder::FrontToBack), &settings),
        (view(SliceOrder::BackToFront), &additive),
    ];
    for (path, settings) in &runs {
        for _ in 0..2 {
            let out = renderer.render(path, &streamed, &orbit(80.0, 10.0), settings, 12, 10).unwrap();
            assert!(out.all_finite());
            assert!(out.passes.iter().any(|p| p.name.starts_with("idle")), "{:?}", out.passes);
        }
    }
    common::assert_no_validation_messages(&ctx);
}

#[test]
fn a_streamed_volume_renders_through_the_ray_caster_chunk_by_chunk_to_the_same_image() {
    let ctx = common::context();
    let (volume, tf) = (field(), tf());
    // Bricks of 5 (5 x 4 x 6) in an atlas of about 80 slots: a few layers at a time.
    let streamed = field_streamed(&ctx, &volume, &tf, 80);
    assert!(streamed.streamed(), "{}", streamed.bricks().unwrap().describe());
    let single = SceneResources::new(&ctx, &volume, &tf, 256).unwrap();
    let mut renderer = Renderer::new(&ctx).unwrap();
    // Streamed atlases are not neighbour-packed: the manual filter's image is the reference.
    let mut cases: Vec<(&str, RenderSettings)> = cases()
        .into_iter()
        .map(|(name, settings)| (name, RenderSettings { filtering: Filtering::Manual, ..settings }))
        .collect();
    let base = cases[0].1.clone();
    cases.push(("jitter", RenderSettings { jitter_seed: Some(7), ..base.clone() }));
    // A step of three voxels: a chunk's samples then reach further than its planes' shift past
    // the brick boundaries, and its residency takes a layer on each side.
    cases.push(("long step", RenderSettings { step: vkdvr::scene::StepSize::Voxels(3.0), ..base.clone() }));
    let cameras = streaming_cameras();
    let (mut compared, mut worst, mut most_chunks) = (0, 0.0f64, 0);
    for (name, settings) in &cases {
        for (c, camera) in cameras.iter().enumerate() {
            if c > 1 && c < 6 && !matches!(*name, "emission-absorption" | "shaded isosurface" | "jitter") {
                continue;
            }
            let reference = render(&mut renderer, &RenderPath::RayCast, &single, camera, settings);
            let out = render(&mut renderer, &RenderPath::RayCast, &streamed, camera, settings);
            let d = max_difference(&reference, &out);
            assert!(d <= 1e-6, "{name}, camera {c}: the streamed ray caster differs by {d}");
            assert_eq!(out.samples, reference.samples, "{name}, camera {c}: samples differ");
            assert!(out.plan.features_on().contains(&"streamed-volume"), "{name}");
            let chunks = out.passes.iter().filter(|p| p.name.starts_with("ray march")).count();
            assert!(chunks > 1, "{name}, camera {c}: {chunks} dispatch(es)");
            // One submission per chunk: the GPU's waits for the host between them are passes of
            // their own, left out of the frame's GPU time.
            let idle: Vec<u64> = out.passes.iter().filter(|p| p.name.starts_with("idle")).map(|p| p.gpu_ns).collect();
            assert_eq!(idle.len(), chunks - 1, "{name}, camera {c}: {:?}", out.passes);
            let rendering: u64 = out
                .passes
                .iter()
                .filter(|p| !p.name.starts_with("idle") && !p.name.starts_with("output"))
                .map(|p| p.gpu_ns)
                .sum();
            assert_eq!(out.gpu_ns, Some(rendering), "{name}, camera {c}: {:?}", out.passes);
            worst = worst.max(d);
            most_chunks = most_chunks.max(chunks);
            compared += 1;
        }
    }
    eprintln!("{compared} streamed ray-cast renders, largest difference {worst:e}, up to {most_chunks} chunks");

    // A tighter atlas: chunks of one layer, on whichever axis their layers fit.
    let narrow = field_streamed(&ctx, &volume, &tf, 40);
    let mut fewest = usize::MAX;
    for (name, settings) in
        cases.iter().filter(|(n, _)| matches!(*n, "pre-integration" | "shaded isosurface" | "jitter"))
    {
        for (c, camera) in cameras.iter().enumerate() {
            let reference = render(&mut renderer, &RenderPath::RayCast, &single, camera, settings);
            let out = render(&mut renderer, &RenderPath::RayCast, &narrow, camera, settings);
            let d = max_difference(&reference, &out);
            assert!(d <= 1e-6, "{name}, camera {c}, narrow atlas: differs by {d}");
            assert_eq!(out.samples, reference.samples, "{name}, camera {c}, narrow atlas");
            fewest = fewest.min(out.passes.iter().filter(|p| p.name.starts_with("ray march")).count());
        }
    }
    assert!(fewest >= 4, "the narrow atlas streamed in {fewest} chunks");

    // An atlas too small for one chunk's layers says so.
    let small = field_streamed(&ctx, &volume, &tf, 12);
    let camera = orbit(35.0, 20.0);
    let err = renderer.render(&RenderPath::RayCast, &small, &camera, &base, 8, 8).unwrap_err().to_string();
    assert!(err.contains("one chunk of brick layers") && err.contains("--memory-budget"), "{err}");
    common::assert_no_validation_messages(&ctx);
}

#[test]
fn streamed_frames_leave_out_bricks_the_transfer_function_leaves_empty_where_they_add_nothing() {
    let ctx = common::context();
    // 40^3 u8 of faint noise (0..50: the transfer function is empty below 60) with a bright
    // ball: most bricks vary, are empty, and have only empty neighbours.
    let n = 40usize;
    let mut data = Vec::with_capacity(n * n * n);
    for z in 0..n {
        for y in 0..n {
            for x in 0..n {
                let r2 = (x as f64 - 12.0).powi(2) + (y as f64 - 14.0).powi(2) + (z as f64 - 11.0).powi(2);
                let noise = ((x * 7 + y * 13 + z * 29) % 51) as f64;
                data.push(if r2 < 64.0 { 255.0 * (1.0 - r2 / 128.0) } else { noise } as u8);
            }
        }
    }
    let volume = Volume::new("noisy-ball", [n as u32; 3], [0.05; 3], VoxelData::U8(data)).unwrap();
    let tf = tf();
    let slot = 6u64 * 6 * 6;
    let storage = VolumeStorage { memory_budget: Some(250 * slot + 512 * 16), brick_size: Some(5) };
    let streamed = SceneResources::with_storage(&ctx, &volume, &tf, 256, &storage).unwrap();
    assert!(streamed.streamed(), "{}", streamed.bricks().unwrap().describe());
    let single = SceneResources::new(&ctx, &volume, &tf, 256).unwrap();
    let mut renderer = Renderer::new(&ctx).unwrap();
    renderer.set_tracing(true);
    let uploaded = |out: &RenderOutput| -> u64 {
        let trace = out.trace.as_ref().expect("traced");
        trace
            .commands
            .iter()
            .map(|c| match c {
                vkdvr::vk::record::TraceCommand::CopyBufferToImage { bytes, .. } => *bytes,
                _ => 0,
            })
            .sum()
    };
    let base = RenderSettings { filtering: Filtering::Manual, lut_resolution: 256, ..RenderSettings::default() };
    let shaded = RenderSettings { shading: Some(Shading::default()), ..base.clone() };
    let maximum = RenderSettings { mode: CompositingMode::Maximum, ..base.clone() };
    let path = object_slices(SliceOrder::FrontToBack, 64);
    let camera = orbit(30.0, 25.0);
    let mut bytes = Vec::new();
    for settings in [&base, &shaded, &maximum] {
        let reference = render(&mut renderer, &path, &single, &camera, settings);
        let out = render(&mut renderer, &path, &streamed, &camera, settings);
        let d = max_difference(&reference, &out);
        assert!(d <= 1e-6, "{:?}: streamed differs by {d}", settings.mode);
        bytes.push(uploaded(&out));
    }
    // Emission-absorption (shaded or not) uploads less than the maximum projection, which needs
    // every brick.
    assert!(bytes[0] < bytes[2] && bytes[1] < bytes[2], "uploaded bytes {bytes:?}");
    eprintln!("uploaded bytes: emission-absorption {}, shaded {}, maximum {}", bytes[0], bytes[1], bytes[2]);
    common::assert_no_validation_messages(&ctx);
}
