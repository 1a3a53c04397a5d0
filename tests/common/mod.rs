//! Shared helpers for the GPU tests: a headless context on the default device with the
//! Khronos validation layer required, and the assertion that it stayed silent.
#![allow(dead_code)]

use std::sync::Arc;

use vkdvr::vk::{ContextOptions, GpuContext, TransferMode, Validation};

/// A context with validation required, honouring `VKDVR_DEVICE`.
pub fn context_with(transfer: TransferMode) -> Arc<GpuContext> {
    let options = ContextOptions {
        validation: Validation::Required,
        device_selector: std::env::var("VKDVR_DEVICE").ok().filter(|s| !s.is_empty()),
        transfer,
        ..ContextOptions::default()
    };
    match GpuContext::new(&options) {
        Ok(ctx) => ctx,
        Err(e) => panic!("cannot create a Vulkan context for the tests: {e}"),
    }
}

/// A context with the default transfer policy.
pub fn context() -> Arc<GpuContext> {
    context_with(TransferMode::Auto)
}

/// Fails the test if the validation layer reported any error or warning.
pub fn assert_no_validation_messages(ctx: &GpuContext) {
    let report = ctx.validation_report();
    assert!(ctx.validation_enabled(), "validation layer not loaded");
    assert!(
        report.errors() == 0 && report.warnings() == 0,
        "validation reported {} error(s) and {} warning(s):\n{}",
        report.errors(),
        report.warnings(),
        report.messages().join("\n")
    );
}

/// Checks an orthographic render of the isosurface `|p| = r` shaded by a diffuse headlight:
/// pixels with impact parameter b < 0.9 r must hit, those beyond 1.1 r must miss. Returns the
/// worst error of the intensity against the analytic n·v = sqrt(1 − (b/r)²) and the radius
/// implied by the covered area (`view_height`: the camera's orthographic image height).
pub fn sphere_isosurface_errors(
    out: &vkdvr::render::RenderOutput,
    camera: &vkdvr::scene::Camera,
    r: f64,
    view_height: f64,
    what: &str,
) -> (f64, f64) {
    let (w, h) = (out.width, out.height);
    let frame = camera.frame().unwrap();
    let (mut worst, mut covered) = (0.0f64, 0.0);
    for y in 0..h {
        for x in 0..w {
            let ray = camera.pixel_ray(&frame, x, y, w, h);
            let b = (ray.origin - ray.direction * ray.origin.dot(ray.direction)).length();
            let p = out.pixel(x, y);
            covered += p[3] as f64;
            if b < 0.9 * r {
                assert_eq!(p[3], 1.0, "{what}: pixel ({x}, {y}) at b = {b} must hit");
                let exact = (1.0 - (b / r).powi(2)).sqrt();
                worst = worst.max((p[0] as f64 - exact).abs());
            } else if b > 1.1 * r {
                assert_eq!(p[3], 0.0, "{what}: pixel ({x}, {y}) at b = {b} must miss");
            }
        }
    }
    // Covered area ≈ π r² in pixels.
    let pixel = view_height / h as f64;
    (worst, (covered * pixel * pixel / std::f64::consts::PI).sqrt())
}

/// The study's smooth order-2 scene: a Gaussian blob, σ and colour linear in the value (an
/// exact two-entry table), uploaded, and a perspective camera on it.
pub fn smooth_blob(
    ctx: &Arc<GpuContext>,
) -> (vkdvr::scene::Volume, vkdvr::scene::TransferFunction, vkdvr::render::SceneResources, vkdvr::scene::Camera) {
    use glam::DVec3;
    use vkdvr::scene::{builtin, Camera, ControlPoint, Projection, TransferFunction};
    let blob = builtin::GaussianBlob { centre: DVec3::new(0.1, -0.05, 0.05), sigma: 0.35, amplitude: 1.0 };
    let volume = builtin::gaussian_blobs([24; 3], &[blob]).unwrap();
    let tf = TransferFunction::from_extinction(vec![
        ControlPoint { value: 0.0, color: [0.2, 0.4, 1.0], extinction: 0.0 },
        ControlPoint { value: 1.0, color: [1.0, 0.5, 0.1], extinction: 8.0 },
    ])
    .unwrap();
    let resources = vkdvr::render::SceneResources::new(ctx, &volume, &tf, 2).unwrap();
    let camera = Camera::orbit(DVec3::ZERO, 4.0, 35.0, 20.0, DVec3::Y, Projection::Perspective { fov_y_degrees: 30.0 });
    (volume, tf, resources, camera)
}

/// The MRI head of `../shared/data` with its transfer function (two thirds of its bricks are
/// empty), uploaded, and a perspective camera that sees all of it at a slant.
pub fn brainsmall(ctx: &Arc<GpuContext>) -> (vkdvr::render::SceneResources, vkdvr::scene::Camera) {
    let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/../shared/data/");
    let volume = vkdvr::scene::loaders::load(format!("{dir}brainsmall_128x128x84_uint8.nhdr")).unwrap();
    let tf = vkdvr::scene::loaders::load_transfer_function(format!("{dir}tf/brainsmall.json")).unwrap();
    let resources = vkdvr::render::SceneResources::new(ctx, &volume, &tf, 1024).unwrap();
    let camera = vkdvr::scene::Camera::look_at(
        glam::DVec3::new(-110.0, -90.0, 250.0),
        glam::DVec3::ZERO,
        -glam::DVec3::Y,
        vkdvr::scene::Projection::Perspective { fov_y_degrees: 40.0 },
    );
    (resources, camera)
}

/// A folder under the system's temporary directory (named for the test binary's process and a
/// tag), removed on drop.
pub struct TempDir(pub std::path::PathBuf);

impl TempDir {
    pub fn new(tag: &str) -> Self {
        let dir = std::env::temp_dir().join(format!("vkdvr-test-{}-{tag}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).expect("temp dir");
        TempDir(dir)
    }

    /// Writes a file in the folder and returns its path.
    pub fn write(&self, name: &str, bytes: &[u8]) -> std::path::PathBuf {
        let p = self.0.join(name);
        std::fs::write(&p, bytes).expect("write");
        p
    }

    /// Makes a subfolder and returns its path.
    pub fn sub(&self, name: &str) -> std::path::PathBuf {
        let p = self.0.join(name);
        std::fs::create_dir_all(&p).expect("sub dir");
        p
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}
