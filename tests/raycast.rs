//! Ray caster against closed forms, on the default device with validation on.

mod common;

use glam::DVec3;
use vkdvr::render::{RenderPath, Renderer, SceneResources};
use vkdvr::scene::{builtin, Camera, Projection, RenderSettings, StepSize, TransferFunction};
use vkdvr::vk::TransferMode;

fn slab_settings(step: f64) -> RenderSettings {
    RenderSettings {
        step: StepSize::World(step),
        early_termination: None,
        background: [0.2, 0.3, 0.4],
        ..RenderSettings::default()
    }
}

/// Orthographic view along −z of a 1×1×L slab, image covering only the slab's face.
fn slab_camera() -> Camera {
    Camera::look_at(DVec3::new(0.0, 0.0, 5.0), DVec3::ZERO, DVec3::Y, Projection::Orthographic { height: 0.7 })
}

#[test]
fn constant_slab_matches_closed_form_for_every_extinction_and_step() {
    for transfer in [TransferMode::Staged, TransferMode::Direct] {
        let ctx = common::context_with(transfer);
        let volume = builtin::constant([4, 4, 8], [0.25, 0.25, 0.25], 0.5).unwrap();
        let length = 2.0; // 8 voxels of 0.25 along z
        let color = [0.8, 0.5, 0.1];
        let mut caster = Renderer::new(&ctx).unwrap();
        for sigma in [1e-6, 1e-4, 1e-2, 0.1, 1.0, 3.0, 10.0, 100.0, 1e4] {
            let tf = TransferFunction::constant(color, sigma).unwrap();
            let resources = SceneResources::new(&ctx, &volume, &tf, 16).unwrap();
            for step in [0.013, 0.1, 0.3333, 0.7, 5.0] {
                let settings = slab_settings(step);
                let out = caster.render(&RenderPath::RayCast, &resources, &slab_camera(), &settings, 9, 7).unwrap();
                let t = (-sigma * length).exp();
                for (i, p) in out.pixels.iter().enumerate() {
                    for c in 0..3 {
                        let exact = color[c] * (1.0 - t) + t * settings.background[c];
                        assert!(
                            (p[c] as f64 - exact).abs() < 1e-5,
                            "{transfer:?} sigma {sigma} step {step} pixel {i} channel {c}: {} vs {exact}",
                            p[c]
                        );
                    }
                    assert!((p[3] as f64 - (1.0 - t)).abs() < 1e-5);
                }
            }
        }
        common::assert_no_validation_messages(&ctx);
    }
}

use vkdvr::scene::{intersect_box, ControlPoint, Filtering, Volume, VoxelData};
use vkdvr::vk::transfer::download_uploaded_image;

fn volumes_of_every_type() -> Vec<Volume> {
    let dims = [5, 3, 2];
    let n = 30;
    vec![
        Volume::new("u8", dims, [1.0; 3], VoxelData::U8((0..n).map(|i| (i * 8 + 1) as u8).collect())).unwrap(),
        Volume::new("u16", dims, [1.0; 3], VoxelData::U16((0..n).map(|i| (i * 2000 + 7) as u16).collect())).unwrap(),
        Volume::new("i16", dims, [1.0; 3], VoxelData::I16((0..n).map(|i| (i as i16 - 15) * 1000).collect())).unwrap(),
        Volume::new("f32", dims, [1.0; 3], VoxelData::F32((0..n).map(|i| i as f32 * -1.5e3 + 0.125).collect()))
            .unwrap(),
    ]
}

#[test]
fn upload_round_trips_every_voxel_type_staged_and_direct() {
    for transfer in [TransferMode::Staged, TransferMode::Direct] {
        let ctx = common::context_with(transfer);
        let tf = TransferFunction::constant([1.0; 3], 1.0).unwrap();
        for volume in volumes_of_every_type() {
            let resources = SceneResources::new(&ctx, &volume, &tf, 8).unwrap();
            let expected_path = match transfer {
                TransferMode::Staged => vkdvr::vk::transfer::TransferPath::Staged,
                _ => vkdvr::vk::transfer::TransferPath::Direct,
            };
            assert_eq!(resources.volume_path, expected_path);
            let back = download_uploaded_image(&ctx, &resources.volume_image).unwrap();
            assert_eq!(
                back,
                vkdvr::render::resources::volume_bytes(volume.data().unwrap()),
                "{} {transfer:?}",
                volume.name()
            );
            let table = download_uploaded_image(&ctx, &resources.transfer_function_image).unwrap();
            let expected: Vec<u8> =
                tf.lookup_table(8).unwrap().iter().flatten().flat_map(|x| x.to_ne_bytes()).collect();
            assert_eq!(table, expected);
        }
        common::assert_no_validation_messages(&ctx);
    }
}

/// The red channel of one ray cast pixel looking down z through the centre column of a volume
/// two voxels deep: segments of length 1 with their midpoints on the two voxel centres, manual
/// trilinear filtering (so the voxel values exactly), no termination, black background.
fn centre_column_pixel(
    ctx: &std::sync::Arc<vkdvr::vk::GpuContext>,
    volume: &Volume,
    tf: &TransferFunction,
    lut: u32,
) -> f64 {
    let resources = SceneResources::new(ctx, volume, tf, lut).unwrap();
    let mut caster = Renderer::new(ctx).unwrap();
    let camera =
        Camera::look_at(DVec3::new(0.0, 0.0, 5.0), DVec3::ZERO, DVec3::Y, Projection::Orthographic { height: 0.5 });
    let settings = RenderSettings {
        step: StepSize::World(1.0),
        early_termination: None,
        filtering: Filtering::Manual,
        background: [0.0; 3],
        ..RenderSettings::default()
    };
    let out = caster.render(&RenderPath::RayCast, &resources, &camera, &settings, 1, 1).unwrap();
    out.pixel(0, 0)[0] as f64
}

/// Each voxel type maps back to data units on the GPU: an orthographic ray through a row of
/// voxel centres with manual trilinear filtering samples exactly the voxel values, so a TF
/// with σ = value · k gives the closed form of the voxels' sum.
#[test]
fn voxel_types_map_to_data_units() {
    let ctx = common::context();
    for volume in volumes_of_every_type() {
        let (lo, hi) = volume.value_range();
        // Colour 1 and extinction linear in the value, scaled so the total depth is about 1.
        let k = 1.0 / (hi - lo) / 3.0;
        let tf = TransferFunction::from_extinction(vec![
            ControlPoint { value: lo, color: [1.0; 3], extinction: 0.0 },
            ControlPoint { value: hi, color: [1.0; 3], extinction: (hi - lo) * k },
        ])
        .unwrap();
        // Lookup table entries on every distinct value are not needed: σ is linear in v.
        let got = centre_column_pixel(&ctx, &volume, &tf, 4096);
        // Segments of length 1 with midpoints on the two voxel centres of column (2, 1).
        let tau: f64 = (0..2).map(|z| (volume.voxel(2, 1, z) - lo) * k).sum();
        let exact = 1.0 - (-tau).exp();
        assert!((got - exact).abs() < 2e-5, "{}: {got} vs {exact}", volume.name());
    }
    common::assert_no_validation_messages(&ctx);
}

/// The ray caster interpolates the transfer-function table with f32 weights (two storage loads
/// and a mix): with a two-entry table (σ = k·v between them) and values between the entries,
/// the pixel is the closed form to f32 accuracy. A sampler with `subTexelPrecisionBits` = 8
/// weights would move σ by up to k/512 per sample, ~6e-4 in the pixel here; llvmpipe's sampler
/// weights RGBA32F in f32 (the slices read within 3e-8 as well), so on lavapipe this checks the
/// lerp's arithmetic, and on a device with fixed-point filter weights it tells the reads apart.
#[test]
fn ray_caster_lerps_the_table_in_f32() {
    let ctx = common::context();
    let values = [0.3f32, 0.71];
    let volume = Volume::new("two voxels", [1, 1, 2], [1.0; 3], VoxelData::F32(values.to_vec())).unwrap();
    let k = 1.0;
    let tf = TransferFunction::from_extinction(vec![
        ControlPoint { value: 0.0, color: [1.0; 3], extinction: 0.0 },
        ControlPoint { value: 1.0, color: [1.0; 3], extinction: k },
    ])
    .unwrap();
    let got = centre_column_pixel(&ctx, &volume, &tf, 2);
    // Two segments of length 1 with their midpoints on the two voxel centres.
    let tau: f64 = values.iter().map(|&v| v as f64 * k).sum();
    let exact = 1.0 - (-tau).exp();
    assert!((got - exact).abs() < 1e-6, "{got} vs {exact}: the table's weights are not f32");
    common::assert_no_validation_messages(&ctx);
}

/// σ piecewise linear along the ray: a ramp along z (value 0 → 1 between the first and last
/// voxel centres, clamped in the half voxel at each face) under σ = k·max(v − 0.3, 0). Then
/// τ = k [0.7² / 2 · (L − 2h) + 0.7 h] exactly, and I = c (1 − e^(−τ)) + e^(−τ) bg. Midpoint
/// sampling is exact on the linear pieces and O(Δ²) in the two segments holding a kink
/// (v = 0.3, and the clamp at v = 1), so the error must shrink as the step shrinks.
#[test]
fn linear_ramp_error_shrinks_with_step() {
    let ctx = common::context();
    let volume = vkdvr::scene::builtin::linear_ramp([4, 4, 16], [0.5, 0.5, 0.125], 2).unwrap();
    let k = 2.0;
    let c = [0.9, 0.6, 0.3];
    let tf = TransferFunction::from_extinction(vec![
        ControlPoint { value: 0.0, color: c, extinction: 0.0 },
        ControlPoint { value: 0.3, color: c, extinction: 0.0 },
        ControlPoint { value: 1.0, color: c, extinction: k * 0.7 },
    ])
    .unwrap();
    // 11 entries put every control point on an entry, so the table is exact.
    let resources = SceneResources::new(&ctx, &volume, &tf, 11).unwrap();
    let mut caster = Renderer::new(&ctx).unwrap();
    let camera =
        Camera::look_at(DVec3::new(0.0, 0.0, 4.0), DVec3::ZERO, DVec3::Y, Projection::Orthographic { height: 1.0 });
    let (length, half_voxel) = (2.0, 0.0625);
    let tau = k * (0.7 * 0.7 / 2.0 * (length - 2.0 * half_voxel) + 0.7 * half_voxel);
    let bg = [0.1, 0.2, 0.3];
    for filtering in [Filtering::Hardware, Filtering::Manual] {
        let mut errors = Vec::new();
        for step in [0.3, 0.1, 0.03, 0.01] {
            let settings = RenderSettings {
                step: StepSize::World(step),
                early_termination: None,
                background: bg,
                filtering,
                ..RenderSettings::default()
            };
            let out = caster.render(&RenderPath::RayCast, &resources, &camera, &settings, 5, 5).unwrap();
            let mut max_error = 0.0f64;
            for p in &out.pixels {
                for ch in 0..3 {
                    let exact = c[ch] * (1.0 - (-tau).exp()) + (-tau).exp() * bg[ch];
                    max_error = max_error.max((p[ch] as f64 - exact).abs());
                }
            }
            errors.push((step, max_error));
        }
        // The two kinks each cost O(Δ²); the floor is f32 (manual) or the 8 sub-texel bits of
        // the hardware filter.
        let floor = if filtering == Filtering::Manual { 1e-5 } else { 2e-4 };
        for &(step, e) in &errors {
            assert!(e <= 0.5 * step * step + floor, "{filtering:?} step {step}: error {e} ({errors:?})");
        }
        assert!(errors[0].1 > 10.0 * errors[3].1, "{filtering:?}: error does not shrink: {errors:?}");
    }
    common::assert_no_validation_messages(&ctx);
}

/// Per-pixel closed form for a constant medium: I = c (1 − e^(−σL)) + e^(−σL) bg with L the
/// f64 length of the pixel's ray inside the box.
fn assert_constant_medium_closed_form(camera: &Camera, width: u32, height: u32, tolerance: f64) {
    let ctx = common::context();
    let volume = vkdvr::scene::builtin::constant([6, 5, 4], [0.3, 0.4, 0.5], 1.0).unwrap();
    let (sigma, c, bg) = (1.7, [0.8, 0.4, 0.2], [0.05, 0.1, 0.15]);
    let tf = TransferFunction::constant(c, sigma).unwrap();
    let resources = SceneResources::new(&ctx, &volume, &tf, 4).unwrap();
    let mut caster = Renderer::new(&ctx).unwrap();
    let settings = RenderSettings {
        step: StepSize::World(0.07),
        early_termination: None,
        jitter_seed: Some(3),
        background: bg,
        ..RenderSettings::default()
    };
    let out = caster.render(&RenderPath::RayCast, &resources, camera, &settings, width, height).unwrap();
    assert_eq!(out.pixels.len(), (width * height) as usize);
    let frame = camera.frame().unwrap();
    let (bmin, bmax) = volume.world_box();
    let mut hits = 0;
    for y in 0..height {
        for x in 0..width {
            let ray = camera.pixel_ray(&frame, x, y, width, height);
            let length = intersect_box(&ray, bmin, bmax).map_or(0.0, |(a, b)| b - a);
            hits += (length > 0.0) as u32;
            let t = (-sigma * length).exp();
            let p = out.pixel(x, y);
            for ch in 0..3 {
                let exact = c[ch] * (1.0 - t) + t * bg[ch];
                assert!((p[ch] as f64 - exact).abs() < tolerance, "pixel ({x}, {y}) ch {ch}: {} vs {exact}", p[ch]);
            }
        }
    }
    assert!(hits > 0, "no pixel hit the volume");
    common::assert_no_validation_messages(&ctx);
}

#[test]
fn camera_inside_the_volume() {
    // Eye inside the box, looking obliquely: every ray starts inside.
    let camera = Camera::look_at(
        DVec3::new(0.2, -0.1, 0.3),
        DVec3::new(-1.0, 0.5, -2.0),
        DVec3::Y,
        Projection::Perspective { fov_y_degrees: 70.0 },
    );
    assert_constant_medium_closed_form(&camera, 16, 12, 2e-5);
}

#[test]
fn oblique_perspective_view_and_odd_image_sizes() {
    let camera = Camera::orbit(DVec3::ZERO, 3.5, 37.0, 28.0, DVec3::Y, Projection::Perspective { fov_y_degrees: 40.0 });
    // Tall images too: the workgroup rows are permuted over the tile rows (common.glsl
    // spread_tile_row), so 3, 5, 6, 9, 13, 17 and 33 rows of tiles check that every pixel is
    // still its own ray (odd counts above 4 are where a wrong split of the halves shows).
    for (w, h) in [(17, 9), (1, 1), (8, 8), (33, 1), (3, 23), (3, 40), (2, 41), (2, 72), (5, 100), (1, 136), (1, 257)] {
        assert_constant_medium_closed_form(&camera, w, h, 2e-5);
    }
    let ortho = Camera::orbit(DVec3::ZERO, 3.5, -61.0, -33.0, DVec3::Y, Projection::Orthographic { height: 3.0 });
    assert_constant_medium_closed_form(&ortho, 17, 9, 2e-5);
}

#[test]
fn jitter_is_deterministic_and_early_termination_bias_is_bounded() {
    let ctx = common::context();
    let volume = vkdvr::scene::builtin::marschner_lobb(24).unwrap();
    let tf =
        TransferFunction::from_opacity(&[(0.0, [0.2, 0.4, 0.9], 0.0), (1.0, [1.0, 0.9, 0.7], 0.999)], 0.1).unwrap();
    let resources = SceneResources::new(&ctx, &volume, &tf, 256).unwrap();
    let mut caster = Renderer::new(&ctx).unwrap();
    let camera = Camera::orbit(DVec3::ZERO, 4.0, 20.0, 30.0, DVec3::Y, Projection::Perspective { fov_y_degrees: 35.0 });
    let base = RenderSettings { step: StepSize::Voxels(0.5), early_termination: None, ..RenderSettings::default() };
    let jittered = |seed| RenderSettings { jitter_seed: Some(seed), ..base.clone() };
    let a = caster.render(&RenderPath::RayCast, &resources, &camera, &jittered(1), 24, 24).unwrap();
    let b = caster.render(&RenderPath::RayCast, &resources, &camera, &jittered(1), 24, 24).unwrap();
    let c = caster.render(&RenderPath::RayCast, &resources, &camera, &jittered(2), 24, 24).unwrap();
    assert_eq!(a.pixels, b.pixels, "same seed must give the same image");
    assert_ne!(a.pixels, c.pixels, "different seeds must differ");
    let full = caster.render(&RenderPath::RayCast, &resources, &camera, &base, 24, 24).unwrap();
    for eps in [0.1, 0.02, 1.0 / 510.0] {
        let settings = RenderSettings { early_termination: Some(eps), ..base.clone() };
        let cut = caster.render(&RenderPath::RayCast, &resources, &camera, &settings, 24, 24).unwrap();
        assert!(cut.samples < full.samples, "early termination at {eps} saved no samples");
        let bound = eps * (tf.max_color() + 0.0) + 1e-6;
        let (_, max) = vkdvr::render::image_difference(&cut.pixels, &full.pixels);
        assert!(max <= bound, "eps {eps}: bias {max} above bound {bound}");
    }
    common::assert_no_validation_messages(&ctx);
}

#[test]
fn too_large_and_bad_inputs_are_clear_errors() {
    let ctx = common::context();
    let max = ctx.device_info().limits.max_image_dimension3_d;
    let long = Volume::new("long", [max + 1, 1, 1], [1.0; 3], VoxelData::U8(vec![0; max as usize + 1])).unwrap();
    let tf = TransferFunction::constant([1.0; 3], 1.0).unwrap();
    // Beyond maxImageDimension3D a volume is bricked (tests/bricks.rs); with no room for its
    // bricks it is refused, naming the budget.
    let storage = vkdvr::render::bricks::VolumeStorage { memory_budget: Some(64), brick_size: None };
    let err = SceneResources::with_storage(&ctx, &long, &tf, 16, &storage).err().expect("must be refused").to_string();
    assert!(err.contains("memory budget of 64 bytes") && err.contains("`long`"), "{err}");
    let small = vkdvr::scene::builtin::constant([2, 2, 2], [1.0; 3], 0.0).unwrap();
    let resources = SceneResources::new(&ctx, &small, &tf, 16).unwrap();
    let mut caster = Renderer::new(&ctx).unwrap();
    let camera = slab_camera();
    let zero = caster
        .render(&RenderPath::RayCast, &resources, &camera, &slab_settings(0.1), 0, 4)
        .expect_err("zero width")
        .to_string();
    assert!(zero.contains("zero"), "{zero}");
    let step = caster
        .render(&RenderPath::RayCast, &resources, &camera, &slab_settings(-1.0), 4, 4)
        .expect_err("bad step")
        .to_string();
    assert!(step.contains("step"), "{step}");
    common::assert_no_validation_messages(&ctx);
}

#[test]
fn no_suitable_device_is_a_clear_error() {
    let options =
        vkdvr::vk::ContextOptions { device_selector: Some("no-such-device-anywhere".into()), ..Default::default() };
    let err = vkdvr::vk::GpuContext::new(&options).expect_err("no device should match").to_string();
    assert!(err.contains("no suitable Vulkan device") && err.contains("no-such-device-anywhere"), "{err}");
    assert!(err.contains("does not match the selector"), "each device's reason is listed: {err}");
    let missing = std::process::Command::new(env!("CARGO_BIN_EXE_vkdvr"))
        .arg("devices")
        .env("VKDVR_VULKAN_LOADER", "/nonexistent/libvulkan.so.1")
        .output()
        .unwrap();
    assert!(!missing.status.success());
    let stderr = String::from_utf8_lossy(&missing.stderr);
    assert!(stderr.contains("Vulkan loader could not be loaded") && stderr.contains("apt-get install"), "{stderr}");
    let no_driver = std::process::Command::new(env!("CARGO_BIN_EXE_vkdvr"))
        .args(["render", "scenes/demo.toml", "-o", "/tmp/vkdvr-no-driver.png"])
        .env("VK_ICD_FILENAMES", "/nonexistent/icd.json")
        .env("VK_DRIVER_FILES", "/nonexistent/icd.json")
        .output()
        .unwrap();
    assert!(!no_driver.status.success());
    let stderr = String::from_utf8_lossy(&no_driver.stderr);
    assert!(stderr.contains("no Vulkan driver found") || stderr.contains("vkEnumeratePhysicalDevices"), "{stderr}");
    assert!(!stderr.contains("panicked"), "{stderr}");
}

/// The dispatched invocations of a traced frame.
fn dispatched_invocations(out: &vkdvr::render::RenderOutput) -> u64 {
    let trace = out.trace.as_ref().expect("tracing was on");
    trace
        .commands
        .iter()
        .map(|c| match c {
            vkdvr::vk::record::TraceCommand::Dispatch { invocations, .. } => *invocations,
            _ => 0,
        })
        .sum()
}

/// The ray caster dispatches only the pixels whose rays can meet the part of the volume that
/// adds to the image (the projected box, or its occupied bricks where skipping is on); every
/// other pixel is exactly the background, transparent, with no samples, and the image is the
/// same whatever the rectangle (skipping on and off give different ones).
#[test]
fn only_pixels_whose_rays_meet_the_volume_are_dispatched() {
    let ctx = common::context();
    let mut caster = Renderer::new(&ctx).unwrap();
    caster.set_tracing(true);
    let background = [0.2, 0.3, 0.4];
    // A 1 × 1 × 2 slab looked at down z in a 4-unit-wide image: its face is a quarter of it.
    let volume = builtin::constant([4, 4, 8], [0.25, 0.25, 0.25], 0.5).unwrap();
    let tf = TransferFunction::constant([0.8, 0.5, 0.1], 1.0).unwrap();
    let resources = SceneResources::new(&ctx, &volume, &tf, 16).unwrap();
    let camera =
        Camera::look_at(DVec3::new(0.0, 0.0, 5.0), DVec3::ZERO, DVec3::Y, Projection::Orthographic { height: 4.0 });
    let settings = RenderSettings { background, early_termination: None, ..RenderSettings::default() };
    let out = caster.render(&RenderPath::RayCast, &resources, &camera, &settings, 32, 32).unwrap();
    // Pixels [12, 20)² are the face; one pixel of margin each side: [11, 21)², two 8x8 tiles
    // a side, 256 invocations of the full image's 1024.
    assert_eq!(dispatched_invocations(&out), 256);
    assert!(out.passes.iter().any(|p| p.name == "ray march, pixels [11, 21) x [11, 21)"), "{:?}", out.passes);
    let frame = vkdvr::render::Frame {
        path: &RenderPath::RayCast,
        camera: &camera,
        settings: &settings,
        width: 32,
        height: 32,
    };
    let rect = caster.dispatched_pixels(&resources, &frame).unwrap();
    assert_eq!((rect.x0, rect.y0, rect.x1, rect.y1), (11, 11, 21, 21));
    let bg = [background[0] as f32, background[1] as f32, background[2] as f32, 0.0];
    let mut covered = 0;
    for y in 0..32 {
        for x in 0..32 {
            let p = out.pixel(x, y);
            if (12..20).contains(&x) && (12..20).contains(&y) {
                covered += 1;
                assert!(p[3] > 0.5, "({x}, {y}) {p:?}");
            } else {
                assert_eq!(p, bg, "({x}, {y})");
            }
        }
    }
    // 2 world units at the default half-voxel step (0.125): 16 samples per covered ray.
    assert_eq!(out.samples, covered * 16);
    // Additive mode's missing rays have alpha 1: so does the clear.
    let additive = RenderSettings { mode: vkdvr::scene::CompositingMode::Additive, ..settings.clone() };
    let out = caster.render(&RenderPath::RayCast, &resources, &camera, &additive, 32, 32).unwrap();
    assert_eq!(dispatched_invocations(&out), 256);
    assert_eq!(out.pixel(0, 0), [bg[0], bg[1], bg[2], 1.0]);
    assert!(out.pixel(15, 15)[0] > bg[0] + 0.1, "{:?}", out.pixel(15, 15));
    // The pixels outside the rectangle are copied from the target's background rows (in strips
    // of 8 rows): each frame's own background, on the same target, however it changes.
    for background in [[0.9, 0.1, 0.0], background, background] {
        let at = RenderSettings { background, ..settings.clone() };
        let out = caster.render(&RenderPath::RayCast, &resources, &camera, &at, 32, 32).unwrap();
        assert_eq!(out.trace.as_ref().unwrap().count("CopyBufferToImage"), 1, "one copy, its regions the strips");
        let bg = [background[0] as f32, background[1] as f32, background[2] as f32, 0.0];
        for y in 0..32 {
            for x in 0..32 {
                if !rect.contains(x, y) {
                    assert_eq!(out.pixel(x, y), bg, "({x}, {y})");
                }
            }
        }
    }
    // A face that fills more than 3/4 of the image: its clear would cost about what its few
    // missing rays do, so the whole image is dispatched, and nothing cleared.
    let close =
        Camera::look_at(DVec3::new(0.0, 0.0, 5.0), DVec3::ZERO, DVec3::Y, Projection::Orthographic { height: 1.1 });
    let out = caster.render(&RenderPath::RayCast, &resources, &close, &settings, 32, 32).unwrap();
    assert_eq!(dispatched_invocations(&out), 32 * 32);
    let trace = out.trace.as_ref().unwrap();
    assert_eq!((trace.count("ClearColorImage"), trace.count("CopyBufferToImage")), (0, 0), "nothing cleared");
    let frame = vkdvr::render::Frame { camera: &close, ..frame };
    assert_eq!(caster.dispatched_pixels(&resources, &frame).unwrap().pixel_count(), 32 * 32);
    assert_eq!(out.pixel(0, 0), bg, "a corner outside the face still misses");

    // Looking away: nothing dispatched, the background everywhere, no samples.
    let away = Camera::look_at(DVec3::new(0.0, 0.0, 5.0), DVec3::new(0.0, 0.0, 9.0), DVec3::Y, camera.projection);
    let out = caster.render(&RenderPath::RayCast, &resources, &away, &settings, 8, 8).unwrap();
    assert_eq!((dispatched_invocations(&out), out.samples), (0, 0));
    assert!(out.pixels.iter().all(|&p| p == bg));

    // Beside the box, its far half in view and its near half behind the eye plane (near = 0):
    // the rectangle is the box cut by the frustum. Every pixel whose ray meets the box is in it
    // and sampled; the others are the background.
    let beside = Camera::look_at(
        DVec3::new(0.8, 0.1, 0.0),
        DVec3::new(0.8, 0.1, -5.0),
        DVec3::Y,
        Projection::Perspective { fov_y_degrees: 60.0 },
    );
    let (w, h) = (40, 30);
    let out = caster.render(&RenderPath::RayCast, &resources, &beside, &settings, w, h).unwrap();
    let frame = vkdvr::render::Frame { camera: &beside, width: w, height: h, ..frame };
    let rect = caster.dispatched_pixels(&resources, &frame).unwrap();
    assert!(rect.pixel_count() > 0 && rect.pixel_count() * 2 < (w * h) as u64, "{rect:?}");
    // The frame dispatched that rectangle, in whole 8x8 tiles.
    let tiles = rect.width().div_ceil(8) as u64 * rect.height().div_ceil(8) as u64;
    assert_eq!(dispatched_invocations(&out), tiles * 64, "{rect:?}");
    let camera_frame = beside.frame().unwrap();
    let (lo, hi) = volume.world_box();
    let mut hit_pixels = 0;
    for y in 0..h {
        for x in 0..w {
            let ray = beside.ray(&camera_frame, x as f64 + 0.5, y as f64 + 0.5, w, h);
            let p = out.pixel(x, y);
            match intersect_box(&ray, lo, hi) {
                Some((t0, t1)) if t1 - t0 > 0.05 => {
                    hit_pixels += 1;
                    assert!(p[3] > 0.01, "({x}, {y}) meets the box but is {p:?}");
                }
                Some(_) => {}
                None => assert_eq!(p, bg, "({x}, {y}) misses the box"),
            }
        }
    }
    assert!(hit_pixels > 20, "{hit_pixels} pixels see the box");

    // The camera inside the box: every pixel is dispatched, and there is no clear.
    let inside = Camera::look_at(
        DVec3::new(0.1, 0.1, 0.5),
        DVec3::new(0.1, 0.1, -1.0),
        DVec3::Y,
        Projection::Perspective { fov_y_degrees: 60.0 },
    );
    let out = caster.render(&RenderPath::RayCast, &resources, &inside, &settings, 24, 16).unwrap();
    assert_eq!(dispatched_invocations(&out), 3 * 2 * 64);
    let trace = out.trace.as_ref().unwrap();
    assert_eq!((trace.count("ClearColorImage"), trace.count("CopyBufferToImage")), (0, 0), "nothing cleared");

    // One occupied corner (a blob the transfer function sees only near its centre): with
    // skipping on the rectangle is the occupied bricks', smaller than the box's; the image is
    // bit for bit the image with skipping off, whose rectangle is the whole box's.
    let blob = builtin::GaussianBlob { centre: DVec3::new(0.55, 0.5, 0.5), sigma: 0.12, amplitude: 1.0 };
    let volume = builtin::gaussian_blobs([32; 3], &[blob]).unwrap();
    let tf = TransferFunction::from_extinction(vec![
        ControlPoint { value: 0.0, color: [1.0; 3], extinction: 0.0 },
        ControlPoint { value: 0.3, color: [1.0; 3], extinction: 0.0 },
        ControlPoint { value: 1.0, color: [1.0, 0.6, 0.2], extinction: 8.0 },
    ])
    .unwrap();
    let resources = SceneResources::new(&ctx, &volume, &tf, 256).unwrap();
    let camera = Camera::orbit(DVec3::ZERO, 7.0, 30.0, 20.0, DVec3::Y, Projection::Perspective { fov_y_degrees: 40.0 });
    let on = caster.render(&RenderPath::RayCast, &resources, &camera, &settings, 64, 48).unwrap();
    let off_settings = RenderSettings { empty_space_skipping: false, ..settings.clone() };
    let off = caster.render(&RenderPath::RayCast, &resources, &camera, &off_settings, 64, 48).unwrap();
    assert!(on.pixels.iter().any(|p| p[3] > 0.1), "the blob should show");
    assert_eq!(on.pixels, off.pixels, "the rectangle changed the image");
    let (on_n, off_n) = (dispatched_invocations(&on), dispatched_invocations(&off));
    assert!(on_n < off_n && off_n < 64 * 48, "invocations: skipping {on_n}, without {off_n}");
    common::assert_no_validation_messages(&ctx);
}
