//! What a render returns, and writing it to PNG or EXR.

use std::path::Path;
use std::time::Duration;

use crate::error::{Error, Result};
use crate::vk::transfer::TransferPath;

/// A rendered image with its measurements.
#[derive(Debug, Clone)]
pub struct RenderOutput {
    /// Image width.
    pub width: u32,
    /// Image height.
    pub height: u32,
    /// Linear RGBA per pixel, row 0 at the top: rgb = colour composited over the background,
    /// a = 1 − transmittance.
    pub pixels: Vec<[f32; 4]>,
    /// Samples taken (TF lookups), summed over all pixels.
    pub samples: u64,
    /// GPU time of the rendering passes from timestamps, if the queue has them: from the
    /// frame's first timestamp to the end of its last dispatch, less a streamed frame's waits
    /// for the host between its submissions (the `idle` passes of [`RenderOutput::passes`]).
    pub gpu_ns: Option<u64>,
    /// Host time from recording to the readback's end.
    pub wall: Duration,
    /// How the result came back to the host.
    pub readback: TransferPath,
    /// What the frame compiled in and dispatched (for slices, the slab plan).
    pub plan: crate::render::FramePlan,
    /// GPU time per pass (clear, each dispatch, output), from timestamps.
    pub passes: Vec<crate::render::trace::PassTiming>,
    /// Every command the frame recorded, when the renderer was tracing
    /// ([`crate::render::Renderer::set_tracing`]).
    pub trace: Option<crate::render::trace::FrameTrace>,
}

impl RenderOutput {
    /// Pixel `(x, y)`.
    pub fn pixel(&self, x: u32, y: u32) -> [f32; 4] {
        self.pixels[(y * self.width + x) as usize]
    }

    /// True when every channel of every pixel is finite.
    pub fn all_finite(&self) -> bool {
        self.pixels.iter().flatten().all(|c| c.is_finite())
    }

    /// Writes `.png` (8-bit RGB composited over the background, values clamped to [0, 1], no
    /// gamma: transfer-function colours are taken as display values) or `.exr` (linear f32
    /// RGBA with A = 1 − transmittance), by extension.
    pub fn save(&self, path: &Path) -> Result<()> {
        let ext = path.extension().and_then(|e| e.to_str()).map(str::to_lowercase);
        let fail = |problem: String| Error::ImageOutput { path: path.to_path_buf(), problem };
        match ext.as_deref() {
            Some("png") => {
                let bytes: Vec<u8> = self
                    .pixels
                    .iter()
                    .flat_map(|p| p[..3].iter().map(|&c| (c.clamp(0.0, 1.0) * 255.0).round() as u8))
                    .collect();
                let img = image::RgbImage::from_raw(self.width, self.height, bytes)
                    .ok_or_else(|| fail("pixel buffer does not match the size".into()))?;
                img.save(path).map_err(|e| fail(e.to_string()))
            }
            Some("exr") => {
                let floats: Vec<f32> = self.pixels.iter().flatten().copied().collect();
                let img = image::Rgba32FImage::from_raw(self.width, self.height, floats)
                    .ok_or_else(|| fail("pixel buffer does not match the size".into()))?;
                image::DynamicImage::ImageRgba32F(img).save(path).map_err(|e| fail(e.to_string()))
            }
            _ => Err(fail("unknown extension: use .png or .exr".into())),
        }
    }

    /// Samples per second of GPU time, if timed.
    pub fn samples_per_second(&self) -> Option<f64> {
        self.gpu_ns.filter(|&ns| ns > 0).map(|ns| self.samples as f64 / (ns as f64 * 1e-9))
    }
}

/// RMSE and max absolute difference over the RGB channels of two images of one size.
pub fn image_difference(a: &[[f32; 4]], b: &[[f32; 4]]) -> (f64, f64) {
    let mut sum = 0.0f64;
    let mut max = 0.0f64;
    let mut n = 0usize;
    for (p, q) in a.iter().zip(b) {
        for c in 0..3 {
            let d = (p[c] as f64 - q[c] as f64).abs();
            sum += d * d;
            max = max.max(d);
            n += 1;
        }
    }
    ((sum / n.max(1) as f64).sqrt(), max)
}
