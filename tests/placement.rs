//! Volumes placed by their files: a flipped grid renders exactly as the same field stored
//! unflipped, and an oblique grid as the same field sampled on an axis-aligned grid (within the
//! resampling error, which falls with the grid spacing), on both paths, with the scene's camera,
//! clip plane, light and crop box in world coordinates.

mod common;

use common::TempDir;
use vkdvr::glam::{DMat3, DVec3};
use vkdvr::render::{RenderPath, Renderer, SceneResources};
use vkdvr::scene::Scene;

/// A NRRD file of f32 voxels placed by `space directions` (columns of `axes` times `spacing`)
/// and `space origin` (voxel (0, 0, 0)'s centre).
fn write_nrrd(dir: &TempDir, name: &str, dims: [u32; 3], spacing: f64, axes: DMat3, origin: DVec3, values: &[f32]) {
    let d = |c: usize| {
        let v = axes.col(c) * spacing;
        format!("({},{},{})", v.x, v.y, v.z)
    };
    let mut bytes = format!(
        "NRRD0004\ntype: float\ndimension: 3\nsizes: {} {} {}\nendian: little\nencoding: raw\nspace: {}\n\
         space directions: {} {} {}\nspace origin: ({},{},{})\n\n",
        dims[0],
        dims[1],
        dims[2],
        if name.contains("lps") { "left-posterior-superior" } else { "3D-right-handed" },
        d(0),
        d(1),
        d(2),
        origin.x,
        origin.y,
        origin.z
    )
    .into_bytes();
    bytes.extend(values.iter().flat_map(|v| v.to_le_bytes()));
    dir.write(name, &bytes);
}

/// Samples `field` at the world position of every voxel centre, x fastest.
fn sample(dims: [u32; 3], spacing: f64, axes: DMat3, origin: DVec3, field: impl Fn(DVec3) -> f64) -> Vec<f32> {
    let mut out = Vec::with_capacity((dims[0] * dims[1] * dims[2]) as usize);
    for k in 0..dims[2] {
        for j in 0..dims[1] {
            for i in 0..dims[0] {
                out.push(field(origin + axes * (DVec3::new(i as f64, j as f64, k as f64) * spacing)) as f32);
            }
        }
    }
    out
}

/// Gaussian blobs around `c`, negligible (below e^-10) on the faces of any box of side `side`
/// centred on `c`, whatever its orientation.
fn blobs(c: DVec3, side: f64) -> impl Fn(DVec3) -> f64 {
    move |p: DVec3| {
        let g = |centre: DVec3, sigma: f64, a: f64| a * (-(p - centre).length_squared() / (2.0 * sigma * sigma)).exp();
        // A rod along x (its turn under a rotation is plain to see) and a round blob.
        let r = p - (c + DVec3::new(-0.04, -0.12, 0.06) * side);
        let rod = 0.9
            * (-(r.x * r.x / (2.0 * (0.1 * side).powi(2)) + (r.y * r.y + r.z * r.z) / (2.0 * (0.035 * side).powi(2))))
                .exp();
        g(c + DVec3::new(0.18, 0.08, -0.12) * side, 0.06 * side, 1.0) + rod
    }
}

fn scene(dir: &TempDir, volume: &str, camera: &str, render: &str) -> Scene {
    let text = format!(
        "[volume]\nfile = \"{volume}\"\n{}\n[transfer_function]\nextinction = [[0.0, 1, 0.6, 0.3, 0.0], [1.0, 1, 0.6, 0.3, 6.0]]\n\
         [camera]\n{camera}\n[image]\nwidth = 48\nheight = 40\n[render]\nstep = 0.5\n{render}\n",
        if volume.starts_with("index:") { "frame = \"index\"" } else { "" }
    )
    .replace("index:", "");
    let path = dir.0.join("scene.toml");
    std::fs::write(&path, text).unwrap();
    Scene::load(&path).unwrap_or_else(|e| panic!("{e}"))
}

fn paths(scene: &Scene) -> [(&'static str, RenderPath); 2] {
    [("ray caster", RenderPath::RayCast), ("slices", RenderPath::Slices(scene.slice))]
}

fn render_all(
    renderer: &mut Renderer,
    ctx: &std::sync::Arc<vkdvr::vk::GpuContext>,
    scene: &Scene,
) -> Vec<Vec<[f32; 4]>> {
    let resources = SceneResources::new(ctx, &scene.volume, &scene.transfer_function, 1024).unwrap();
    paths(scene)
        .iter()
        .map(|(what, path)| {
            renderer
                .render(path, &resources, &scene.camera, &scene.settings, scene.width, scene.height)
                .unwrap_or_else(|e| panic!("{what}: {e}"))
                .pixels
        })
        .collect()
}

fn rmse(a: &[[f32; 4]], b: &[[f32; 4]]) -> f64 {
    let sum: f64 = a.iter().zip(b).flat_map(|(p, q)| (0..4).map(move |c| (p[c] as f64 - q[c] as f64).powi(2))).sum();
    (sum / (4 * a.len()) as f64).sqrt()
}

fn max_difference(a: &[[f32; 4]], b: &[[f32; 4]]) -> f32 {
    a.iter().zip(b).flat_map(|(p, q)| (0..4).map(move |c| (p[c] - q[c]).abs())).fold(0.0, f32::max)
}

#[test]
fn a_flipped_axis_renders_as_the_same_field_stored_unflipped() {
    let ctx = common::context();
    let mut renderer = Renderer::new(&ctx).unwrap();
    let dir = TempDir::new("flip");
    let dims = [20u32, 16, 12];
    let h = 0.5;
    // Dyadic spacing and integer origins: every map is exact, so the images must be identical.
    let origin = DVec3::new(-3.0, 12.0, 40.0);
    let flip_y = DMat3::from_diagonal(DVec3::new(1.0, -1.0, 1.0));
    let centre = origin + flip_y * (DVec3::new(19.0, 15.0, 11.0) * h * 0.5);
    let field = blobs(centre, 8.0);
    write_nrrd(&dir, "flipped-lps.nrrd", dims, h, flip_y, origin, &sample(dims, h, flip_y, origin, &field));
    // The same field on a grid whose y runs the other way, starting at the far end.
    let straight_origin = origin + flip_y * DVec3::new(0.0, 15.0 * h, 0.0);
    let straight = sample(dims, h, DMat3::IDENTITY, straight_origin, &field);
    write_nrrd(&dir, "straight-lps.nrrd", dims, h, DMat3::IDENTITY, straight_origin, &straight);

    let camera = format!(
        "eye = [{}, {}, {}]\ntarget = [{}, {}, {}]\nup = [0, 0, 1]\nfov = 40",
        centre.x + 9.0,
        centre.y - 14.0,
        centre.z + 6.0,
        centre.x,
        centre.y,
        centre.z
    );
    let render = format!(
        "clip_planes = [[1, 0.3, 0, {}]]\nshading = {{ light = [0.3, -1, 0.5] }}",
        DVec3::new(1.0, 0.3, 0.0).dot(centre) + 1.0
    );
    let flipped = scene(&dir, "flipped-lps.nrrd", &camera, &render);
    let reference = scene(&dir, "straight-lps.nrrd", &camera, &render);
    let a = render_all(&mut renderer, &ctx, &flipped);
    let b = render_all(&mut renderer, &ctx, &reference);
    for ((what, _), (a, b)) in paths(&flipped).iter().zip(a.iter().zip(&b)) {
        assert!(a.iter().any(|p| p[3] > 0.2), "{what}: the blobs must be in view");
        assert_eq!(max_difference(a, b), 0.0, "{what}: a flipped axis must render as the unflipped field");
    }
    // In the index frame the flip is ignored: the image is mirrored, which the test would see.
    let camera_index = "eye = [9, -14, 6]\ntarget = [0, 0, 0]\nup = [0, 0, 1]\nfov = 40";
    let index = scene(&dir, "index:flipped-lps.nrrd", camera_index, "shading = { light = [0.3, -1, 0.5] }");
    let reference_index = scene(&dir, "straight-lps.nrrd", &camera, "shading = { light = [0.3, -1, 0.5] }");
    let c = render_all(&mut renderer, &ctx, &index);
    let d = render_all(&mut renderer, &ctx, &reference_index);
    assert!(max_difference(&c[0], &d[0]) > 0.05, "the index frame must mirror the flipped file");
    common::assert_no_validation_messages(&ctx);
}

/// Renders the blob field on an oblique grid and on an axis-aligned one, `n` voxels a side over
/// the same box side, with the camera and `render` settings in world coordinates; returns the
/// RMSE per path between the two, and against the oblique grid rendered as if axis-aligned
/// (its rotation ignored).
fn oblique_against_aligned(
    renderer: &mut Renderer,
    ctx: &std::sync::Arc<vkdvr::vk::GpuContext>,
    n: u32,
    render: &str,
) -> (Vec<f64>, Vec<f64>) {
    let dir = TempDir::new(&format!("oblique-{n}-{}", render.len()));
    let side = 4.0;
    let h = side / n as f64;
    let centre = DVec3::new(5.0, -3.0, 8.0);
    let field = blobs(centre, side);
    let rotation = DMat3::from_axis_angle(DVec3::new(1.0, 2.0, 3.0).normalize(), 25f64.to_radians());
    let half = DVec3::splat((n - 1) as f64 * h * 0.5);
    let dims = [n; 3];
    let oblique_origin = centre - rotation * half;
    let aligned_origin = centre - half;
    let oblique = sample(dims, h, rotation, oblique_origin, &field);
    write_nrrd(&dir, "oblique.nrrd", dims, h, rotation, oblique_origin, &oblique);
    write_nrrd(
        &dir,
        "aligned.nrrd",
        dims,
        h,
        DMat3::IDENTITY,
        aligned_origin,
        &sample(dims, h, DMat3::IDENTITY, aligned_origin, &field),
    );
    let eye = DVec3::new(6.0, -9.0, 4.0) * 0.45;
    let camera = |target: DVec3| {
        let e = target + eye;
        format!(
            "eye = [{}, {}, {}]\ntarget = [{}, {}, {}]\nup = [0, 0, 1]\nfov = 40",
            e.x, e.y, e.z, target.x, target.y, target.z
        )
    };
    let a = render_all(renderer, ctx, &scene(&dir, "oblique.nrrd", &camera(centre), render));
    let b = render_all(renderer, ctx, &scene(&dir, "aligned.nrrd", &camera(centre), render));
    // The oblique grid in its index frame, seen from the same offset: the rotation ignored.
    let c = render_all(renderer, ctx, &scene(&dir, "index:oblique.nrrd", &camera(DVec3::ZERO), ""));
    let d = render_all(renderer, ctx, &scene(&dir, "aligned.nrrd", &camera(centre), ""));
    for img in a.iter().chain(&b) {
        assert!(img.iter().any(|p| p[3] > 0.2), "n = {n}: the blobs must be in view");
    }
    let errors = a.iter().zip(&b).map(|(a, b)| rmse(a, b)).collect();
    let ignored = c.iter().zip(&d).map(|(c, d)| rmse(c, d)).collect();
    (errors, ignored)
}

const N_COARSE: u32 = 16;

#[test]
fn an_oblique_grid_renders_as_the_field_resampled_axis_aligned() {
    let ctx = common::context();
    let mut renderer = Renderer::new(&ctx).unwrap();
    let centre = DVec3::new(5.0, -3.0, 8.0);
    let normal = DVec3::new(1.0, 0.4, -0.2);
    // A world clip plane through the blobs and a directional light: both carried into the
    // volume frame.
    let render =
        format!("clip_planes = [[1, 0.4, -0.2, {}]]\nshading = {{ light = [0.2, -1, 0.6] }}", normal.dot(centre) + 0.1);
    let levels: Vec<(u32, Vec<f64>, Vec<f64>)> = [N_COARSE, 2 * N_COARSE, 4 * N_COARSE]
        .into_iter()
        .map(|n| {
            let (errors, ignored) = oblique_against_aligned(&mut renderer, &ctx, n, &render);
            (n, errors, ignored)
        })
        .collect();
    for (i, what) in ["ray caster", "slices"].iter().enumerate() {
        let line: Vec<String> = levels.iter().map(|(n, e, _)| format!("{:.2e} at {n}³", e[i])).collect();
        let (n, fine, ignored) = levels.last().map(|(n, e, g)| (*n, e[i], g[i])).unwrap();
        eprintln!(
            "{what}: oblique against axis-aligned RMSE {}; rotation ignored {ignored:.2e} at {n}³",
            line.join(", ")
        );
        // Both images converge to one with the grid spacing, at second order (each halving of
        // the spacing divides a pure h² error by 4); a wrong placement would not converge.
        for pair in levels.windows(2) {
            let (coarse, fine) = (pair[0].1[i], pair[1].1[i]);
            assert!(fine < coarse / 2.2, "{what}: {fine} at {}³ against {coarse} at {}³", pair[1].0, pair[0].0);
        }
        // Ignoring the rotation is far beyond that error.
        assert!(ignored > 10.0 * fine, "{what}: ignoring the rotation gives only {ignored} against {fine}");
    }
    // A crop box in world coordinates: a box of the aligned grid, six clip planes of the oblique.
    let crop = format!(
        "crop_box = {{ min = [{}, {}, {}], max = [{}, {}, {}] }}",
        centre.x - 2.0,
        centre.y - 2.0,
        centre.z - 2.0,
        centre.x + 0.1,
        centre.y + 2.0,
        centre.z + 0.2
    );
    let (coarse, _) = oblique_against_aligned(&mut renderer, &ctx, N_COARSE, &crop);
    let (fine, _) = oblique_against_aligned(&mut renderer, &ctx, 2 * N_COARSE, &crop);
    for (i, what) in ["ray caster", "slices"].iter().enumerate() {
        eprintln!("{what}, crop box: RMSE {:.2e} then {:.2e} at twice the resolution", coarse[i], fine[i]);
        assert!(fine[i] < coarse[i] / 2.5 && fine[i] < 4e-3, "{what}, crop box: {} then {}", coarse[i], fine[i]);
    }
    common::assert_no_validation_messages(&ctx);
}

/// Anatomical data in the world frame: the default camera targets the volume's centre, up is
/// superior and azimuth 0 looks at the patient's face; the scene holds it in the volume frame.
#[test]
fn anatomical_defaults_face_the_patient() {
    let dir = TempDir::new("defaults");
    let dims = [8u32, 6, 4];
    let origin = DVec3::new(100.0, -50.0, 20.0);
    let values = vec![1.0f32; 8 * 6 * 4];
    write_nrrd(&dir, "head-lps.nrrd", dims, 2.0, DMat3::IDENTITY, origin, &values);
    let text = "[volume]\nfile = \"head-lps.nrrd\"\n[transfer_function]\npreset = \"grayscale\"\n\
                [camera]\norbit = { azimuth = 0.0, elevation = 0.0, distance = 50.0 }\n";
    let path = dir.0.join("scene.toml");
    std::fs::write(&path, text).unwrap();
    let scene = Scene::load(&path).unwrap();
    let world = scene.camera.transformed(&scene.volume_to_scene);
    let centre = origin + DVec3::new(7.0, 5.0, 3.0);
    assert!((world.target - centre).length() < 1e-9, "{:?}", world.target);
    // LPS: anterior is -y, superior +z.
    assert!((world.eye - (centre - DVec3::Y * 50.0)).length() < 1e-9, "{:?}", world.eye);
    assert!((world.up - DVec3::Z).length() < 1e-12);
    // In the volume frame the box is centred on the origin.
    assert!(scene.camera.target.length() < 1e-9);
}
