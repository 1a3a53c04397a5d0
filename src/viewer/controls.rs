//! What the mouse and keys change, without a window or a GPU: the orbiting camera, the render
//! settings the keys toggle, the transfer function's window, and the interactive resolution.

use std::time::Duration;

use vkdvr::glam::DVec3;
use vkdvr::render::RenderPath;
use vkdvr::scene::{Camera, ControlPoint, Projection, RenderSettings, Scene, StepSize, TransferFunction};

/// Radians of orbit per pixel of drag.
const ORBIT_PER_PIXEL: f64 = 0.01;
/// Elevation is kept short of the poles, where the view direction would meet `up`.
const MAX_ELEVATION: f64 = 1.55;
/// Distance factor per wheel line.
const ZOOM_PER_LINE: f64 = 0.9;

/// A camera orbiting the scene camera's target: azimuth about `up`, elevation towards it, a
/// distance factor and a pan of the target in the view plane. At rest (nothing changed) it is
/// the scene's camera exactly, so a still viewer renders what `vkdvr render` does.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OrbitCamera {
    base: Camera,
    /// Added azimuth, radians.
    pub yaw: f64,
    /// Added elevation, radians.
    pub pitch: f64,
    /// Distance (perspective) or view height (orthographic) factor.
    pub zoom: f64,
    /// Target offset along the view's right and up, world units.
    pub pan: [f64; 2],
}

impl OrbitCamera {
    /// At the scene's camera.
    pub fn new(base: Camera) -> Self {
        Self { base, yaw: 0.0, pitch: 0.0, zoom: 1.0, pan: [0.0, 0.0] }
    }

    /// Back to the scene's camera.
    pub fn reset(&mut self) {
        *self = Self::new(self.base);
    }

    /// True when nothing was changed.
    pub fn at_rest(&self) -> bool {
        self.yaw == 0.0 && self.pitch == 0.0 && self.zoom == 1.0 && self.pan == [0.0, 0.0]
    }

    /// Orbits by a drag of `(dx, dy)` pixels (right: the camera moves left around the target;
    /// down: it moves up).
    pub fn orbit(&mut self, dx: f64, dy: f64) {
        self.yaw -= dx * ORBIT_PER_PIXEL;
        self.pitch += dy * ORBIT_PER_PIXEL;
    }

    /// Turns by `degrees` of azimuth (`--orbit`).
    pub fn turn_degrees(&mut self, degrees: f64) {
        self.yaw += degrees.to_radians();
    }

    /// Zooms by `lines` wheel lines (positive: closer).
    pub fn zoom_lines(&mut self, lines: f64) {
        self.zoom = (self.zoom * ZOOM_PER_LINE.powf(lines)).clamp(0.02, 50.0);
    }

    /// Pans by a drag of `(dx, dy)` pixels in a window `height` pixels high: the point under
    /// the cursor at the target's depth follows it.
    pub fn pan_pixels(&mut self, dx: f64, dy: f64, height: u32) {
        let per_pixel = self.view_height() / height.max(1) as f64;
        self.pan[0] -= dx * per_pixel;
        self.pan[1] += dy * per_pixel;
    }

    /// World height of the view at the target's depth.
    fn view_height(&self) -> f64 {
        match self.base.projection {
            Projection::Perspective { fov_y_degrees } => {
                2.0 * (self.base.eye - self.base.target).length() * self.zoom * (fov_y_degrees.to_radians() * 0.5).tan()
            }
            Projection::Orthographic { height } => height * self.zoom,
        }
    }

    /// The camera.
    pub fn camera(&self) -> Camera {
        if self.at_rest() {
            return self.base;
        }
        let base = self.base;
        let up = base.up.normalize_or_zero();
        let offset = base.eye - base.target;
        let distance = offset.length();
        let dir = offset / distance;
        let elevation = dir.dot(up).clamp(-1.0, 1.0).asin();
        let mut horizontal = (dir - up * dir.dot(up)).normalize_or_zero();
        if horizontal == DVec3::ZERO {
            // Looking along up: any horizontal direction will do.
            horizontal = up.any_orthonormal_vector();
        }
        let (s, c) = self.yaw.sin_cos();
        let horizontal = horizontal * c + up.cross(horizontal) * s;
        let el = (elevation + self.pitch).clamp(-MAX_ELEVATION, MAX_ELEVATION);
        let dir = horizontal * el.cos() + up * el.sin();
        let forward = -dir;
        let right = forward.cross(up).normalize_or_zero();
        let view_up = right.cross(forward);
        let target = base.target + right * self.pan[0] + view_up * self.pan[1];
        let (eye, projection) = match base.projection {
            Projection::Perspective { .. } => (target + dir * distance * self.zoom, base.projection),
            Projection::Orthographic { height } => {
                (target + dir * distance, Projection::Orthographic { height: height * self.zoom })
            }
        };
        Camera { eye, target, projection, ..base }
    }
}

/// The render settings the keys change, over the scene's.
#[derive(Debug, Clone, PartialEq)]
pub struct ViewSettings {
    base: RenderSettings,
    slice_path: RenderPath,
    /// Slice compositing instead of ray casting.
    pub slices: bool,
    /// Step factor (below 1: finer).
    pub step_scale: f64,
    /// Early termination on.
    pub early_termination: bool,
    /// Empty-space skipping on.
    pub skipping: bool,
    /// Transfer-function window: shift in data units, width factor.
    pub tf_shift: f64,
    /// Width factor of the window (above 1: wider, the features spread over more values).
    pub tf_width: f64,
}

/// The early-termination threshold the `e` key turns on when the scene has none.
const DEFAULT_EARLY_TERMINATION: f64 = 1.0 / 510.0;

impl ViewSettings {
    /// The scene's settings.
    pub fn new(scene: &Scene) -> Self {
        Self {
            base: scene.settings.clone(),
            slice_path: RenderPath::Slices(scene.slice),
            slices: false,
            step_scale: 1.0,
            early_termination: scene.settings.early_termination.is_some(),
            skipping: scene.settings.empty_space_skipping,
            tf_shift: 0.0,
            tf_width: 1.0,
        }
    }

    /// The path.
    pub fn path(&self) -> RenderPath {
        if self.slices {
            self.slice_path
        } else {
            RenderPath::RayCast
        }
    }

    /// A step `factor` times the current one (below 1: finer), within 1/64 to 16 of the
    /// scene's.
    pub fn scale_step(&mut self, factor: f64) {
        self.step_scale = (self.step_scale * factor).clamp(1.0 / 64.0, 16.0);
    }

    /// The settings to render with.
    pub fn settings(&self) -> RenderSettings {
        let mut s = self.base.clone();
        if self.step_scale != 1.0 {
            s.step = match s.step {
                StepSize::Voxels(v) => StepSize::Voxels(v * self.step_scale),
                StepSize::World(w) => StepSize::World(w * self.step_scale),
            };
        }
        s.early_termination = match (self.early_termination, self.base.early_termination) {
            (false, _) => None,
            (true, Some(e)) => Some(e),
            (true, None) => Some(DEFAULT_EARLY_TERMINATION),
        };
        s.empty_space_skipping = self.skipping;
        s
    }

    /// Shifts the window by `fraction` of the transfer function's domain.
    pub fn shift_window(&mut self, tf: &TransferFunction, fraction: f64) {
        let (lo, hi) = tf.domain();
        self.tf_shift += fraction * (hi - lo).max(f64::MIN_POSITIVE);
    }

    /// Widens (factor above 1) or narrows the window.
    pub fn widen_window(&mut self, factor: f64) {
        self.tf_width = (self.tf_width * factor).clamp(1.0 / 32.0, 32.0);
    }

    /// One line for the title: path, step, switches, window.
    pub fn describe(&self) -> String {
        let step = match self.settings().step {
            StepSize::Voxels(v) => format!("step {v:.3} vx"),
            StepSize::World(w) => format!("step {w:.4}"),
        };
        let mut text = format!(
            "{} | {step} | ET {} | skip {}",
            if self.slices { "slices" } else { "ray cast" },
            if self.early_termination { "on" } else { "off" },
            if self.skipping { "on" } else { "off" }
        );
        if self.tf_shift != 0.0 || self.tf_width != 1.0 {
            text.push_str(&format!(" | TF shift {:+.3} width x{:.2}", self.tf_shift, self.tf_width));
        }
        text
    }
}

/// The scene's transfer function with its control points moved: `v' = c + (v − c)·width +
/// shift`, `c` the middle of its domain. Colour and extinction stay with their points.
pub fn windowed(tf: &TransferFunction, shift: f64, width: f64) -> vkdvr::Result<TransferFunction> {
    let (lo, hi) = tf.domain();
    let c = 0.5 * (lo + hi);
    let points = tf.points().iter().map(|p| ControlPoint { value: c + (p.value - c) * width + shift, ..*p }).collect();
    TransferFunction::new(points, tf.interpolation())
}

/// VTK's desired update rate while interacting: 15 frames a second.
pub const INTERACTIVE_FRAME_TIME: Duration = Duration::from_micros(66_667);

/// How long after the last wheel event the view refines to full resolution.
pub const REFINE_AFTER: Duration = Duration::from_millis(200);

/// The divisor of each side while interacting, from the last full-resolution frame's time: the
/// pixel count falls by its square, so `ceil(sqrt(t / target))` brings the frame near the
/// target (1 to 8).
pub fn interactive_divisor(full_frame: Option<Duration>) -> u32 {
    let Some(t) = full_frame else { return 2 };
    let ratio = t.as_secs_f64() / INTERACTIVE_FRAME_TIME.as_secs_f64();
    (ratio.sqrt().ceil() as u32).clamp(1, 8)
}

/// The next interactive frame's divisor after one at `divisor` took `frame`: coarser while
/// above the target, finer when well below it (the gap stops it alternating; a frame's time
/// is not quite proportional to its pixels on lavapipe, which has a fixed cost per dispatch).
pub fn adapt_divisor(divisor: u32, frame: Duration) -> u32 {
    let target = INTERACTIVE_FRAME_TIME.as_secs_f64();
    let t = frame.as_secs_f64();
    if t > 1.1 * target {
        (divisor + 1).min(8)
    } else if t * ((divisor as f64) / (divisor as f64 - 1.0).max(1.0)).powi(2) < 0.8 * target {
        // One step finer would still be within the target (pixels grow by (d / (d − 1))²).
        divisor.saturating_sub(1).max(1)
    } else {
        divisor
    }
}

/// `size` divided by `divisor`, at least one pixel.
pub fn reduced(size: (u32, u32), divisor: u32) -> (u32, u32) {
    let d = divisor.max(1);
    (size.0.div_ceil(d).max(1), size.1.div_ceil(d).max(1))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scene() -> Scene {
        Scene::demo().unwrap()
    }

    #[test]
    fn camera_at_rest_is_the_scene_camera() {
        let s = scene();
        let mut orbit = OrbitCamera::new(s.camera);
        assert_eq!(orbit.camera(), s.camera);
        orbit.orbit(10.0, -5.0);
        orbit.zoom_lines(2.0);
        assert_ne!(orbit.camera(), s.camera);
        orbit.reset();
        assert_eq!(orbit.camera(), s.camera);
    }

    #[test]
    fn orbit_keeps_distance_and_a_full_turn_returns() {
        let s = scene();
        let mut orbit = OrbitCamera::new(s.camera);
        let d0 = (s.camera.eye - s.camera.target).length();
        orbit.turn_degrees(90.0);
        let c = orbit.camera();
        assert!(((c.eye - c.target).length() - d0).abs() < 1e-12);
        assert!(c.frame().is_ok());
        orbit.turn_degrees(270.0);
        assert!((orbit.camera().eye - s.camera.eye).length() < 1e-9);
    }

    #[test]
    fn elevation_stops_short_of_the_pole() {
        let s = scene();
        let mut orbit = OrbitCamera::new(s.camera);
        orbit.orbit(0.0, 1e6);
        let c = orbit.camera();
        assert!(c.frame().is_ok(), "the camera stays valid at the pole");
        let up = c.up.normalize();
        assert!((c.eye - c.target).normalize().dot(up) < 1.0 - 1e-6);
    }

    #[test]
    fn zoom_and_pan_move_the_eye_and_target() {
        let s = scene();
        let mut orbit = OrbitCamera::new(s.camera);
        orbit.zoom_lines(1.0);
        let c = orbit.camera();
        let d0 = (s.camera.eye - s.camera.target).length();
        assert!(((c.eye - c.target).length() - d0 * 0.9).abs() < 1e-9);
        orbit.zoom_lines(-1.0);
        orbit.pan_pixels(100.0, 0.0, 512);
        let c = orbit.camera();
        let frame = s.camera.frame().unwrap();
        // Dragging right moves the target left: the scene follows the cursor.
        assert!((c.target - s.camera.target).dot(frame.right) < 0.0);
        assert!(((c.eye - c.target) - (s.camera.eye - s.camera.target)).length() < 1e-9);
    }

    #[test]
    fn settings_follow_the_keys() {
        let s = scene();
        let mut v = ViewSettings::new(&s);
        assert_eq!(v.settings(), s.settings);
        assert_eq!(v.path(), RenderPath::RayCast);
        v.slices = true;
        assert!(matches!(v.path(), RenderPath::Slices(_)));
        v.scale_step(0.5);
        assert_eq!(v.settings().step, StepSize::Voxels(0.25));
        v.early_termination = false;
        assert_eq!(v.settings().early_termination, None);
        v.skipping = false;
        assert!(!v.settings().empty_space_skipping);
        v.scale_step(1e-9);
        assert_eq!(v.step_scale, 1.0 / 64.0);
    }

    #[test]
    fn the_window_moves_and_scales_control_points() {
        let tf = scene().transfer_function;
        let same = windowed(&tf, 0.0, 1.0).unwrap();
        assert_eq!(same.points(), tf.points());
        let (lo, hi) = tf.domain();
        let moved = windowed(&tf, 0.1, 2.0).unwrap();
        let (mlo, mhi) = moved.domain();
        assert!(((mhi - mlo) - 2.0 * (hi - lo)).abs() < 1e-12);
        assert!((0.5 * (mlo + mhi) - (0.5 * (lo + hi) + 0.1)).abs() < 1e-12);
    }

    #[test]
    fn interactive_resolution_targets_the_update_rate() {
        assert_eq!(interactive_divisor(None), 2);
        assert_eq!(interactive_divisor(Some(Duration::from_millis(10))), 1);
        // 150 ms: sqrt(2.25) = 1.5 -> 2, a quarter of the pixels.
        assert_eq!(interactive_divisor(Some(Duration::from_millis(150))), 2);
        assert_eq!(interactive_divisor(Some(Duration::from_secs(100))), 8);
        assert_eq!(reduced((512, 300), 2), (256, 150));
        // 80 ms at 1/2 is above the target: 1/3; 10 ms at 1/3 would be 22.5 ms at 1/2: finer.
        assert_eq!(adapt_divisor(2, Duration::from_millis(80)), 3);
        assert_eq!(adapt_divisor(3, Duration::from_millis(10)), 2);
        assert_eq!(adapt_divisor(3, Duration::from_millis(45)), 3);
        assert_eq!(adapt_divisor(8, Duration::from_secs(1)), 8);
        assert_eq!(adapt_divisor(2, Duration::from_millis(1)), 1);
        assert_eq!(reduced((3, 1), 4), (1, 1));
    }
}
