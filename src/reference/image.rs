//! Whole images of the ground truth, in parallel.

use glam::DVec3;
use rayon::prelude::*;

use crate::error::{Error, Result};
use crate::reference::field::ScalarField;
use crate::reference::integrate::{check_inputs, integrate_checked, Knots};
use crate::scene::camera::{intersect_box, Camera, Ray};
use crate::scene::transfer_function::TransferFunction;
use crate::scene::volume::Volume;

/// Images with more pixels than this show a progress bar on stderr (`cli` feature).
pub const PROGRESS_BAR_PIXELS: usize = 1 << 16;

/// Checks the image size and returns the pixel count.
pub(crate) fn check_size(width: u32, height: u32) -> Result<usize> {
    if width == 0 || height == 0 {
        return Err(Error::InvalidSettings(format!("image size {width}x{height} has a zero side")));
    }
    (width as usize)
        .checked_mul(height as usize)
        .ok_or_else(|| Error::InvalidSettings(format!("image size {width}x{height} is too large")))
}

/// A progress bar over `rows`, drawn only for images above [`PROGRESS_BAR_PIXELS`] and only
/// with the `cli` feature (a library without it draws nothing on the terminal).
#[cfg(feature = "cli")]
pub(crate) fn progress(pixels: usize, rows: u32, message: &'static str) -> indicatif::ProgressBar {
    if pixels <= PROGRESS_BAR_PIXELS {
        return indicatif::ProgressBar::hidden();
    }
    let bar = indicatif::ProgressBar::new(rows as u64);
    let style =
        indicatif::ProgressStyle::with_template("{msg} [{elapsed_precise}] {wide_bar} {pos}/{len} rows (eta {eta})")
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar());
    bar.set_style(style);
    bar.set_message(message);
    bar
}

/// Without the `cli` feature: no bar.
#[cfg(not(feature = "cli"))]
pub(crate) fn progress(_pixels: usize, _rows: u32, _message: &'static str) -> NoProgress {
    NoProgress
}

/// The bar of a build without the `cli` feature.
#[cfg(not(feature = "cli"))]
pub(crate) struct NoProgress;

#[cfg(not(feature = "cli"))]
impl NoProgress {
    pub(crate) fn inc(&self, _rows: u64) {}
    pub(crate) fn finish_and_clear(&self) {}
}

/// Renders every pixel with `shade(ray, x, y)` → RGBA, rows in parallel; row 0 is the top.
pub(crate) fn render_rows(
    camera: &Camera,
    width: u32,
    height: u32,
    message: &'static str,
    shade: impl Fn(&Ray, u32, u32) -> [f64; 4] + Sync,
) -> Result<Vec<[f64; 4]>> {
    let pixels = check_size(width, height)?;
    let frame = camera.frame()?;
    let bar = progress(pixels, height, message);
    let mut image = vec![[0.0; 4]; pixels];
    image.par_chunks_mut(width as usize).enumerate().for_each(|(y, row)| {
        for (x, px) in row.iter_mut().enumerate() {
            let ray = camera.pixel_ray(&frame, x as u32, y as u32, width, height);
            *px = shade(&ray, x as u32, y as u32);
        }
        bar.inc(1);
    });
    bar.finish_and_clear();
    Ok(image)
}

/// The ground-truth image of `volume` (its trilinear reconstruction) seen by `camera`:
/// premultiplied linear RGBA per pixel, row 0 at the top, `A = 1 − T`, background composited
/// behind (`rgb = emission + T · background`). Each pixel is [`crate::reference::integrate_ray`]
/// over the ray's stretch inside [`Volume::world_box`] (from [`intersect_box`], which honours
/// the camera's near distance); rays that miss are the background with `A = 0`.
///
/// Multi-threaded with rayon; images above [`PROGRESS_BAR_PIXELS`] show a progress bar.
pub fn render_image(
    volume: &Volume,
    tf: &TransferFunction,
    camera: &Camera,
    width: u32,
    height: u32,
    background: [f64; 3],
    tolerance: f64,
) -> Result<Vec<[f64; 4]>> {
    // The walk reads voxels one by one: an out-of-core volume is read into memory first.
    let volume = volume.in_memory()?;
    let (box_min, box_max) = volume.world_box();
    render_field(&*volume, box_min, box_max, tf, camera, width, height, background, tolerance)
}

/// [`render_image`] for any [`ScalarField`] inside the box `[box_min, box_max]` (for example an
/// analytic field, to separate reconstruction error from everything else).
#[allow(clippy::too_many_arguments)]
pub fn render_field<F: ScalarField + Sync + ?Sized>(
    field: &F,
    box_min: DVec3,
    box_max: DVec3,
    tf: &TransferFunction,
    camera: &Camera,
    width: u32,
    height: u32,
    background: [f64; 3],
    tolerance: f64,
) -> Result<Vec<[f64; 4]>> {
    check_inputs(background, tolerance)?;
    check_box(box_min, box_max)?;
    let knots = Knots::new(tf);
    render_rows(camera, width, height, "reference", |ray, _, _| match intersect_box(ray, box_min, box_max) {
        Some((t0, t1)) => integrate_checked(field, tf, &knots, ray, t0, t1, background, tolerance).rgba(),
        None => [background[0], background[1], background[2], 0.0],
    })
}

/// Checks that a box is finite and not inverted.
pub(crate) fn check_box(box_min: DVec3, box_max: DVec3) -> Result<()> {
    if !(box_min.is_finite() && box_max.is_finite() && box_min.cmple(box_max).all()) {
        return Err(Error::InvalidSettings(format!("box [{box_min}, {box_max}] is not a finite box")));
    }
    Ok(())
}
