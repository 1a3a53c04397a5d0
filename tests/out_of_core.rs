//! Volumes left in their file and read brick by brick (issue 14 part 4): the same images as the
//! volume in memory (resident bricks, streamed bricks, a flipped NRRD read reversed), and a
//! sparse file of a few GiB rendered by the command line with a small device budget while the
//! host's peak resident memory stays a small fraction of the volume. Lavapipe, validation
//! required and silent.

mod common;

use std::io::{Seek, SeekFrom, Write};

use glam::DVec3;
use vkdvr::render::bricks::{BrickReason, VolumeStorage};
use vkdvr::render::{RenderOutput, RenderPath, Renderer, SceneResources, SliceGeometry, SliceOrder, SliceSettings};
use vkdvr::scene::loaders::{self, Endian, OutOfCore, RawLayout, ScalarType};
use vkdvr::scene::{
    Camera, CompositingMode, ControlPoint, Filtering, Projection, RenderSettings, Shading, TransferFunction,
};

/// 23 x 17 x 29 i16 voxels: a ball of varying values in a zero background (so some bricks are
/// constant), x fastest.
fn voxels() -> (Vec<i16>, [u32; 3]) {
    let dims = [23u32, 17, 29];
    let mut v = Vec::new();
    for z in 0..dims[2] {
        for y in 0..dims[1] {
            for x in 0..dims[0] {
                let p = DVec3::new(x as f64 - 9.0, y as f64 - 8.0, z as f64 - 15.0);
                let r = p.length();
                v.push(if r < 9.0 { (1000.0 - 90.0 * r + 40.0 * (0.7 * p.x).sin()) as i16 } else { -20 });
            }
        }
    }
    (v, dims)
}

fn tf() -> TransferFunction {
    TransferFunction::from_extinction(vec![
        ControlPoint { value: -20.0, color: [0.1, 0.2, 0.9], extinction: 0.0 },
        ControlPoint { value: 300.0, color: [0.1, 0.2, 0.9], extinction: 0.0 },
        ControlPoint { value: 600.0, color: [0.9, 0.5, 0.1], extinction: 0.3 },
        ControlPoint { value: 1000.0, color: [1.0, 1.0, 1.0], extinction: 0.8 },
    ])
    .unwrap()
}

fn max_difference(a: &RenderOutput, b: &RenderOutput) -> f64 {
    a.pixels
        .iter()
        .zip(&b.pixels)
        .flat_map(|(p, q)| (0..4).map(move |c| (p[c] as f64 - q[c] as f64).abs()))
        .fold(0.0, f64::max)
}

fn object_slices(order: SliceOrder) -> RenderPath {
    RenderPath::Slices(SliceSettings {
        geometry: SliceGeometry::ObjectAligned { slices_per_voxel: 2 },
        order,
        slices_per_dispatch: 8,
        ..SliceSettings::default()
    })
}

#[test]
fn out_of_core_volumes_render_the_images_of_the_same_volume_in_memory() {
    let ctx = common::context();
    let dir = common::TempDir::new("ooc-small");
    let (values, dims) = voxels();
    let bytes: Vec<u8> = values.iter().flat_map(|v| v.to_be_bytes()).collect();
    // A raw file behind a 7-byte header, big-endian.
    let raw = dir.write("ball.raw", &[&[1u8; 7][..], &bytes].concat());
    let layout =
        RawLayout { dims, scalar_type: ScalarType::Int16, spacing: [0.1; 3], endian: Endian::Big, header_bytes: 7 };
    let (in_file, info) = loaders::load_raw_with_options(&raw, &layout, OutOfCore::Always).unwrap();
    let (in_memory, _) = loaders::load_raw_with_options(&raw, &layout, OutOfCore::Never).unwrap();
    assert!(in_file.is_out_of_core() && !in_memory.is_out_of_core());
    assert_eq!(info.memory_bytes, 0);
    assert!(info.notes.iter().any(|n| n.contains("out of core")), "{:?}", info.notes);
    assert_eq!(in_file.value_range(), in_memory.value_range());
    assert!(in_file.data().unwrap_err().to_string().contains("out of core"));
    assert_eq!(in_file.in_memory().unwrap().data().unwrap(), in_memory.data().unwrap());

    // Out of core, the volume is bricked even where one image would fit.
    let tf = tf();
    let resident = SceneResources::new(&ctx, &in_file, &tf, 256).unwrap();
    let layout_of = |r: &SceneResources| r.bricks().expect("bricked").clone();
    assert_eq!(layout_of(&resident).reason, BrickReason::OutOfCore);
    assert!(!resident.streamed());
    let same_bricks = VolumeStorage { brick_size: Some(layout_of(&resident).brick_size), memory_budget: None };
    let memory_bricked = SceneResources::with_storage(&ctx, &in_memory, &tf, 256, &same_bricks).unwrap();
    // Streamed: bricks of 5, an atlas of 52 of the 59 slots needed.
    let slot = 6 * 6 * 6 * 2;
    let small = VolumeStorage { brick_size: Some(5), memory_budget: Some(52 * slot + 5 * 4 * 6 * 16) };
    let streamed_file = SceneResources::with_storage(&ctx, &in_file, &tf, 256, &small).unwrap();
    let streamed_memory = SceneResources::with_storage(&ctx, &in_memory, &tf, 256, &small).unwrap();
    assert!(streamed_file.streamed() && streamed_memory.streamed(), "{}", layout_of(&streamed_file).describe());
    assert_eq!(layout_of(&streamed_file).constant_bricks, layout_of(&streamed_memory).constant_bricks);
    assert!(layout_of(&streamed_file).constant_bricks > 0);

    let mut renderer = Renderer::new(&ctx).unwrap();
    let camera = Camera::orbit(DVec3::ZERO, 5.0, 30.0, 25.0, DVec3::Y, Projection::Perspective { fov_y_degrees: 35.0 });
    // Streamed atlases and out-of-core volumes have no neighbour-packed copy: every image here
    // weights in f32 (the manual filter), the in-memory references too.
    let base = RenderSettings { lut_resolution: 256, filtering: Filtering::Manual, ..RenderSettings::default() };
    let cases = [
        ("emission-absorption", base.clone()),
        ("shading", RenderSettings { shading: Some(Shading::default()), ..base.clone() }),
        ("maximum", RenderSettings { mode: CompositingMode::Maximum, ..base.clone() }),
    ];
    let mut compared = 0;
    for (name, settings) in &cases {
        for path in
            [RenderPath::RayCast, object_slices(SliceOrder::FrontToBack), object_slices(SliceOrder::BackToFront)]
        {
            let reference = renderer.render(&path, &memory_bricked, &camera, settings, 40, 32).unwrap();
            assert!(reference.pixels.iter().any(|p| p[0] > 0.01), "{name}: the reference image is empty");
            let out = renderer.render(&path, &resident, &camera, settings, 40, 32).unwrap();
            assert_eq!(max_difference(&reference, &out), 0.0, "{name}, {path:?}: resident out-of-core bricks differ");
            let a = renderer.render(&path, &streamed_memory, &camera, settings, 40, 32).unwrap();
            let b = renderer.render(&path, &streamed_file, &camera, settings, 40, 32).unwrap();
            assert_eq!(max_difference(&a, &b), 0.0, "{name}, {path:?}: streamed from the file differs");
            assert_eq!(max_difference(&reference, &b), 0.0, "{name}, {path:?}: streamed differs from resident");
            compared += 3;
        }
    }
    eprintln!("{compared} out-of-core renders equal to the volume in memory");
    common::assert_no_validation_messages(&ctx);
}

#[test]
fn a_flipped_nrrd_is_read_reversed_from_its_file_as_it_is_reversed_in_memory() {
    let ctx = common::context();
    let dir = common::TempDir::new("ooc-flip");
    let (values, dims) = voxels();
    let bytes: Vec<u8> = values.iter().flat_map(|v| v.to_le_bytes()).collect();
    // LPS with y and z pointing against their world axes: a left-handed grid (z flipped too
    // keeps it left-handed only with one axis; flip y alone).
    let header = format!(
        "NRRD0004\ntype: short\ndimension: 3\nsizes: {} {} {}\nspace: left-posterior-superior\n\
         space directions: (0.1,0,0) (0,-0.1,0) (0,0,0.2)\nspace origin: (1,2,3)\nendian: little\nencoding: raw\n\
         data file: ball.raw\n",
        dims[0], dims[1], dims[2]
    );
    dir.write("ball.raw", &bytes);
    let nhdr = dir.write("ball.nhdr", header.as_bytes());
    let (in_file, _) = loaders::load_with_options(&nhdr, OutOfCore::Always).unwrap();
    let (in_memory, _) = loaders::load_with_options(&nhdr, OutOfCore::Never).unwrap();
    let (in_file, axis_file) = in_file.right_handed();
    let (in_memory, axis_memory) = in_memory.right_handed();
    assert_eq!(axis_file, axis_memory);
    assert!(axis_file.is_some(), "the grid is left-handed");
    assert!(in_file.is_out_of_core());
    // Every box of the reversed file equals the reversed voxels in memory.
    for (origin, size) in [([0, 0, 0], dims), ([3, 5, 7], [9, 4, 11])] {
        assert_eq!(in_file.read_box(origin, size).unwrap(), in_memory.read_box(origin, size).unwrap(), "{origin:?}");
    }
    let tf = tf();
    let storage = VolumeStorage { brick_size: Some(8), memory_budget: None };
    let a = SceneResources::with_storage(&ctx, &in_memory, &tf, 256, &storage).unwrap();
    let b = SceneResources::with_storage(&ctx, &in_file, &tf, 256, &storage).unwrap();
    let mut renderer = Renderer::new(&ctx).unwrap();
    let camera =
        Camera::orbit(DVec3::ZERO, 6.0, -40.0, 15.0, DVec3::Y, Projection::Perspective { fov_y_degrees: 35.0 });
    let settings = RenderSettings { lut_resolution: 256, filtering: Filtering::Manual, ..RenderSettings::default() };
    let reference = renderer.render(&RenderPath::RayCast, &a, &camera, &settings, 32, 32).unwrap();
    let out = renderer.render(&RenderPath::RayCast, &b, &camera, &settings, 32, 32).unwrap();
    assert!(reference.pixels.iter().any(|p| p[0] > 0.01));
    assert_eq!(max_difference(&reference, &out), 0.0);

    // The scene file's key chooses it too, and names a bad value.
    let scene = |when: &str| {
        format!(
            "[volume]\nfile = \"ball.nhdr\"\nout_of_core = \"{when}\"\n[transfer_function]\n\
             opacity = [[0, 0, 0, 0, 0], [1000, 1, 1, 1, 0.5]]\n[camera]\norbit = {{ azimuth = 0.0, elevation = 0.0, \
             distance = 8.0 }}\n[image]\nwidth = 8\nheight = 8\n"
        )
    };
    let always = dir.write("always.toml", scene("always").as_bytes());
    assert!(vkdvr::scene::Scene::load(&always).unwrap().volume.is_out_of_core());
    let never = dir.write("never.toml", scene("never").as_bytes());
    assert!(!vkdvr::scene::Scene::load(&never).unwrap().volume.is_out_of_core());
    let bad = dir.write("bad.toml", scene("sometimes").as_bytes());
    let err = vkdvr::scene::Scene::load(&bad).unwrap_err().to_string();
    assert!(err.contains("out of core `sometimes`"), "{err}");

    // Encodings that cannot be read box by box are refused when out of core is demanded.
    let gz = dir.write(
        "ball-gz.nrrd",
        b"NRRD0004\ntype: short\ndimension: 3\nsizes: 2 2 2\nendian: little\nencoding: gzip\n\n",
    );
    let err = loaders::load_with_options(&gz, OutOfCore::Always).unwrap_err().to_string();
    assert!(err.contains("gzip") && err.contains("out of core"), "{err}");
    // A data file shorter than the header says is refused before any voxel is read.
    dir.write("short.raw", &bytes[..bytes.len() - 2]);
    let short = dir.write("short.nhdr", header.replace("ball.raw", "short.raw").as_bytes());
    let err = loaders::load_with_options(&short, OutOfCore::Always).unwrap_err().to_string();
    assert!(err.contains("truncated"), "{err}");
    common::assert_no_validation_messages(&ctx);
}

/// A sparse file of 1024 x 1024 x 1280 u16 voxels (2.5 GiB, almost all holes) with a ball of
/// varying values written into it: `vkdvr render` reads it out of core, bricks it, streams the
/// ball's bricks through a 24 MiB device budget, and the process's peak resident memory stays
/// far below the volume's size.
#[test]
fn a_sparse_volume_of_a_few_gib_renders_out_of_core_under_a_small_budget_with_little_host_memory() {
    let dir = common::TempDir::new("ooc-sparse");
    let dims = [1024u64, 1024, 1280];
    let volume_bytes = dims.iter().product::<u64>() * 2;
    let raw_path = dir.0.join("sparse.raw");
    {
        let mut file = std::fs::File::create(&raw_path).unwrap();
        file.set_len(volume_bytes).unwrap();
        // A ball of radius 90 voxels around (600, 500, 700), values falling off from the centre.
        let (c, r) = ([600i64, 500, 700], 90i64);
        let mut row = Vec::new();
        for z in c[2] - r..=c[2] + r {
            for y in c[1] - r..=c[1] + r {
                row.clear();
                for x in c[0] - r..=c[0] + r {
                    let d = (((x - c[0]).pow(2) + (y - c[1]).pow(2) + (z - c[2]).pow(2)) as f64).sqrt();
                    let v = if d < r as f64 { 4000.0 - 40.0 * d } else { 0.0 };
                    row.extend_from_slice(&(v as u16).to_le_bytes());
                }
                let at = 2 * ((c[0] - r) as u64 + dims[0] * (y as u64 + dims[1] * z as u64));
                file.seek(SeekFrom::Start(at)).unwrap();
                file.write_all(&row).unwrap();
            }
        }
    }
    let scene = format!(
        "[volume]\nfile = \"sparse.raw\"\ntype = \"u16\"\ndims = [{}, {}, {}]\nspacing = [1.0, 1.0, 1.0]\n\n\
         [transfer_function]\nopacity = [[0, 0.0, 0.0, 0.0, 0.0], [800, 0.2, 0.4, 0.9, 0.0], [2500, 1.0, 0.7, 0.3, 0.05], \
         [4000, 1.0, 1.0, 1.0, 0.2]]\n\n\
         [camera]\nprojection = \"perspective\"\nfov = 20.0\norbit = {{ azimuth = 30.0, elevation = 20.0, distance = 1200.0 }}\n\n\
         [image]\nwidth = 96\nheight = 96\n\n[slice]\ngeometry = \"object\"\n",
        dims[0], dims[1], dims[2]
    );
    let scene_path = dir.write("sparse.toml", scene.as_bytes());
    let png = dir.0.join("sparse.png");
    let run = |extra: &[&str]| -> (bool, String, String) {
        let mut args = vec!["--json", "render", scene_path.to_str().unwrap(), "-o", png.to_str().unwrap()];
        args.extend_from_slice(extra);
        let out = std::process::Command::new(env!("CARGO_BIN_EXE_vkdvr"))
            .args(&args)
            .env("VKDVR_VALIDATION", "required")
            .output()
            .unwrap();
        let stdout = String::from_utf8_lossy(&out.stdout).into_owned();
        let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
        (out.status.success(), stdout, stderr)
    };
    let (ok, stdout, stderr) = run(&["--out-of-core", "always", "--memory-budget", "24M", "--path", "slice"]);
    assert!(ok, "render failed: {stderr}");
    let summary: serde_json::Value = serde_json::from_str(&stdout).unwrap();
    assert_eq!(summary["out_of_core"], true, "{stdout}");
    assert_eq!(summary["bricks"]["streamed"], true, "{stdout}");
    assert!(summary["volume_bytes_resident"].as_u64().unwrap() <= 24 << 20, "{stdout}");
    let peak = summary["host_peak_bytes"].as_u64().expect("VmHWM on Linux");
    eprintln!("{volume_bytes} volume bytes, host peak {peak}, {}", summary["bricks"]);
    assert!(peak < volume_bytes / 5, "peak resident {peak} bytes for a volume of {volume_bytes}");
    let image = image::open(&png).unwrap().to_rgba8();
    let lit = image.pixels().filter(|p| p[0] > 20).count();
    assert!(lit > 100, "the ball is missing from the image ({lit} lit pixels)");
    assert!(stderr.contains("validation: 0 error(s), 0 warning(s)"), "{stderr}");
}
