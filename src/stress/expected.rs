//! Expected images: closed forms per pixel with their geometric spread, or the f64 reference.

use glam::DVec3;

use crate::error::{Error, Result};
use crate::reference::render_image;
use crate::scene::{intersect_box, Ray};
use crate::stress::{Expected, RenderCase};

/// Relative f32 resolution the geometric spread allows: 4 ulps (2^-22).
pub(crate) const SPREAD_ULPS: f64 = 4.0 / (1u64 << 24) as f64;

/// The expected RGBA of every pixel and the geometric spread added to its bound.
pub(crate) struct ExpectedImage {
    /// Premultiplied RGBA, `A = 1 − T`.
    pub rgba: Vec<[f64; 4]>,
    /// Per pixel: the largest change of any channel over the rays an f32 renderer cannot tell
    /// apart from the pixel's ray (0 unless the case's bound is geometric).
    pub spread: Vec<f64>,
}

/// The box integration is limited to: the volume's box, intersected with the crop box.
pub(crate) fn integration_box(case: &RenderCase) -> (DVec3, DVec3) {
    let (mut lo, mut hi) = case.volume.world_box();
    if let Some(crop) = &case.settings.crop_box {
        lo = lo.max(crop.min);
        hi = hi.min(crop.max);
    }
    (lo, hi)
}

/// The length of `ray` inside `[lo, hi]` after its near plane (0 when it misses).
pub(crate) fn length_inside(ray: &Ray, lo: DVec3, hi: DVec3) -> f64 {
    if !lo.cmplt(hi).all() {
        return 0.0;
    }
    intersect_box(ray, lo, hi).map_or(0.0, |(t0, t1)| (t1 - t0).max(0.0))
}

/// The closed form of a constant medium over length `length`:
/// `I = c (1 − e^(−σL)) + e^(−σL) bg`, `A = 1 − e^(−σL)`; σ = +∞ is opaque for any `L > 0`.
pub(crate) fn constant_medium(color: [f64; 3], extinction: f64, background: [f64; 3], length: f64) -> [f64; 4] {
    let t = if length <= 0.0 || extinction == 0.0 {
        1.0
    } else if extinction == f64::INFINITY {
        0.0
    } else {
        (-extinction * length).exp()
    };
    let a = if length <= 0.0 || extinction == 0.0 {
        0.0
    } else if extinction == f64::INFINITY {
        1.0
    } else {
        -(-extinction * length).exp_m1()
    };
    let ch = |k: usize| color[k] * a + t * background[k];
    [ch(0), ch(1), ch(2), a]
}

/// The lengths inside the box of the rays an f32 renderer cannot tell apart from `ray`: its
/// origin moved by [`SPREAD_ULPS`] of the scene's scale along each axis, its direction turned by
/// as much, and the result widened by [`SPREAD_ULPS`] of the box's size. Returns `(min, max)`.
pub(crate) fn length_range(ray: &Ray, lo: DVec3, hi: DVec3) -> (f64, f64) {
    let box_scale = lo.abs().max(hi.abs()).max_element();
    let scale = ray.origin.abs().max_element().max(box_scale);
    let (dp, dd) = (SPREAD_ULPS * scale, SPREAD_ULPS);
    let mut range = (f64::INFINITY, f64::NEG_INFINITY);
    let mut add = |r: Ray| {
        let l = length_inside(&r, lo, hi);
        range = (range.0.min(l), range.1.max(l));
    };
    add(*ray);
    for axis in 0..3 {
        for sign in [-1.0, 1.0] {
            let mut e = DVec3::ZERO;
            e[axis] = sign;
            add(Ray { origin: ray.origin + e * dp, ..*ray });
            let turned = (ray.direction + e * dd).normalize();
            add(Ray { direction: turned, ..*ray });
        }
    }
    let widen = SPREAD_ULPS * box_scale;
    ((range.0 - widen).max(0.0), range.1 + widen)
}

/// The expected image of a case (closed form or reference), or an error for [`Expected::Refused`].
pub(crate) fn expected_image(case: &RenderCase) -> Result<ExpectedImage> {
    let (w, h) = (case.width, case.height);
    let bg = case.settings.background;
    match &case.expected {
        Expected::ConstantMedium { color, extinction } => {
            let frame = case.camera.frame()?;
            let (lo, hi) = integration_box(case);
            let n = w as usize * h as usize;
            let mut rgba = Vec::with_capacity(n);
            let mut spread = Vec::with_capacity(n);
            for y in 0..h {
                for x in 0..w {
                    let ray = case.camera.pixel_ray(&frame, x, y, w, h);
                    let length = length_inside(&ray, lo, hi);
                    let exact = constant_medium(*color, *extinction, bg, length);
                    let mut s = 0.0f64;
                    if case.bound.geometric {
                        let (l0, l1) = length_range(&ray, lo, hi);
                        for l in [l0, l1] {
                            let other = constant_medium(*color, *extinction, bg, l);
                            for k in 0..4 {
                                s = s.max((other[k] - exact[k]).abs());
                            }
                        }
                    }
                    rgba.push(exact);
                    spread.push(s);
                }
            }
            Ok(ExpectedImage { rgba, spread })
        }
        Expected::Reference { tolerance } => {
            let rgba = render_image(&case.volume, &case.transfer_function, &case.camera, w, h, bg, *tolerance)?;
            let spread = vec![0.0; rgba.len()];
            Ok(ExpectedImage { rgba, spread })
        }
        Expected::Refused { .. } => Err(Error::InvalidSettings("a refusal case has no expected image".into())),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn closed_form_limits() {
        let c = [0.8, 0.5, 0.1];
        let bg = [0.2, 0.3, 0.4];
        assert_eq!(constant_medium(c, 1.0, bg, 0.0), [0.2, 0.3, 0.4, 0.0]);
        assert_eq!(constant_medium(c, f64::INFINITY, bg, 1e-300), [0.8, 0.5, 0.1, 1.0]);
        assert_eq!(constant_medium(c, f64::INFINITY, bg, 0.0), [0.2, 0.3, 0.4, 0.0]);
        let i = constant_medium(c, 3.0 / 2.0, bg, 2.0);
        // NUMERICS.md: slab c = 0.8, τ = 3 on black gives 0.7602.
        assert!((constant_medium([0.8; 3], 1.5, [0.0; 3], 2.0)[0] - 0.7602).abs() < 1e-4);
        assert!((i[3] - (1.0 - (-3.0f64).exp())).abs() < 1e-15);
    }

    #[test]
    fn spread_is_zero_face_on_and_large_on_an_edge() {
        let (lo, hi) = (DVec3::splat(-1.0), DVec3::splat(1.0));
        let centre = Ray { origin: DVec3::new(0.1, 0.2, 5.0), direction: DVec3::NEG_Z, t_min: 0.0 };
        let (a, b) = length_range(&centre, lo, hi);
        assert!((a - 2.0).abs() < 1e-5 && (b - 2.0).abs() < 1e-5, "{a} {b}");
        let edge = Ray { origin: DVec3::new(1.0, 0.2, 5.0), direction: DVec3::NEG_Z, t_min: 0.0 };
        let (a, b) = length_range(&edge, lo, hi);
        assert_eq!(a, 0.0);
        assert!((b - 2.0).abs() < 1e-5);
    }

    #[test]
    fn rays_are_unrolled_only_beyond_the_loop_budget() {
        use crate::render::plan::{ray_unroll, LOOP_ITERATION_BUDGET, MAX_RAY_UNROLL};
        assert_eq!(ray_unroll(0, 0), 1);
        assert_eq!(ray_unroll(LOOP_ITERATION_BUDGET, 0), 1);
        assert_eq!(ray_unroll(LOOP_ITERATION_BUDGET + 1, 0), 2);
        assert_eq!(ray_unroll(1_000_002, 0), 16);
        assert_eq!(ray_unroll(u64::MAX, 0), MAX_RAY_UNROLL);
        // The bounded optical-depth product only where sigma_max * step stays far from overflow.
        use crate::render::plan::bounded_optical_depth;
        assert!(bounded_optical_depth(1e-6) && bounded_optical_depth(1e6));
        assert!(
            !bounded_optical_depth(1e8) && !bounded_optical_depth(f64::INFINITY) && !bounded_optical_depth(f64::NAN)
        );
        // Slabs: bounded by the volume's diagonal, not the step (2³ voxels: diagonal 2√3 spacings).
        use crate::render::plan::bounded_slab_depth;
        let volume_at = |spacing: f64| crate::scene::builtin::constant([2, 2, 2], [spacing; 3], 1.0).unwrap();
        assert!(bounded_slab_depth(&volume_at(1.0)) && bounded_slab_depth(&volume_at(2.8e6)));
        assert!(!bounded_slab_depth(&volume_at(3.0e6)) && !bounded_slab_depth(&volume_at(1.0e8)));
        // Leaps over empty space share the budget.
        assert_eq!(ray_unroll(LOOP_ITERATION_BUDGET - 100, 100), 1);
        assert_eq!(ray_unroll(LOOP_ITERATION_BUDGET - 100, 101), 2);
    }
}
