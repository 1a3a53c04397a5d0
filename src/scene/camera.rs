//! Cameras: perspective and orthographic, look-at and orbit, and the per-pixel rays both GPU
//! paths and the reference use.
//!
//! Image conventions: pixel `(x, y)` has its centre at `(x + 0.5, y + 0.5)`; row 0 is the top
//! of the image. The camera looks along `forward = normalize(target − eye)`; `right` and `up`
//! complete a right-handed frame with `up` as close to the given up vector as possible.

use glam::DVec3;

use crate::error::{Error, Result};

/// How rays leave the camera.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Projection {
    /// Rays through the eye, `fov_y_degrees` between the top and bottom image edges.
    Perspective {
        /// Vertical field of view in degrees, in (0, 180).
        fov_y_degrees: f64,
    },
    /// Parallel rays along `forward`, from the plane through the eye.
    Orthographic {
        /// World height of the image.
        height: f64,
    },
}

/// A camera.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Camera {
    /// Eye position (for orthographic: the centre of the plane rays start on).
    pub eye: DVec3,
    /// Point looked at.
    pub target: DVec3,
    /// Approximate up direction.
    pub up: DVec3,
    /// Projection.
    pub projection: Projection,
    /// Distance from the eye plane before which nothing is integrated (0: start at the eye).
    pub near: f64,
}

/// An orthonormal camera frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CameraFrame {
    /// Unit view direction.
    pub forward: DVec3,
    /// Unit right direction (image +x).
    pub right: DVec3,
    /// Unit up direction (image −y).
    pub up: DVec3,
}

/// A ray: `origin + t · direction`, `direction` of unit length, valid for `t ≥ t_min`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Ray {
    /// Where `t = 0` is.
    pub origin: DVec3,
    /// Unit direction.
    pub direction: DVec3,
    /// Where integration may start (the near plane).
    pub t_min: f64,
}

impl Camera {
    /// A camera at `eye` looking at `target`.
    pub fn look_at(eye: DVec3, target: DVec3, up: DVec3, projection: Projection) -> Self {
        Self { eye, target, up, projection, near: 0.0 }
    }

    /// A camera on a sphere of `distance` around `target`: azimuth about the up axis from +z
    /// towards +x, elevation towards up, both in degrees.
    pub fn orbit(
        target: DVec3,
        distance: f64,
        azimuth_degrees: f64,
        elevation_degrees: f64,
        up: DVec3,
        projection: Projection,
    ) -> Self {
        let up_n = up.normalize_or_zero();
        // A reference direction orthogonal to up for azimuth 0.
        let seed = if up_n.z.abs() < 0.9 { DVec3::Z } else { DVec3::X };
        Self::orbit_from(target, distance, azimuth_degrees, elevation_degrees, up, seed, projection)
    }

    /// [`Camera::orbit`] with azimuth 0 on the side of `front` (its part orthogonal to up),
    /// positive azimuth turning towards `up × front`: for anatomical data, `front` anterior and
    /// up superior put azimuth 0 in front of the patient's face.
    pub fn orbit_from(
        target: DVec3,
        distance: f64,
        azimuth_degrees: f64,
        elevation_degrees: f64,
        up: DVec3,
        front: DVec3,
        projection: Projection,
    ) -> Self {
        let (az, el) = (azimuth_degrees.to_radians(), elevation_degrees.to_radians());
        let up_n = up.normalize_or_zero();
        let front = (front - up_n * front.dot(up_n)).normalize_or_zero();
        let side = up_n.cross(front);
        let dir = (front * az.cos() + side * az.sin()) * el.cos() + up_n * el.sin();
        Self::look_at(target + dir * distance, target, up, projection)
    }

    /// The same camera seen through a rigid map (a rotation and a translation): eye and target
    /// as points, up as a direction. Carries a world-space camera into the volume frame.
    pub fn transformed(&self, map: &glam::DAffine3) -> Self {
        Self {
            eye: map.transform_point3(self.eye),
            target: map.transform_point3(self.target),
            up: map.transform_vector3(self.up),
            ..*self
        }
    }

    /// The camera frame, or an error if the camera is degenerate.
    pub fn frame(&self) -> Result<CameraFrame> {
        for (what, v) in [("eye", self.eye), ("target", self.target), ("up", self.up)] {
            if !v.is_finite() {
                return Err(Error::InvalidCamera(format!("{what} {v} is not finite")));
            }
        }
        // The shaders get the eye (and the target's distance) in f32; up is only a direction.
        for (what, v) in [("eye", self.eye), ("target", self.target)] {
            if !v.to_array().into_iter().all(crate::scene::fits_f32) {
                return Err(Error::InvalidCamera(format!("{what} {v} is not finite in f32 (at most 3.4e38)")));
            }
        }
        let view = self.target - self.eye;
        let length = view.length();
        if length.is_nan() || length <= 0.0 || !length.is_finite() {
            return Err(Error::InvalidCamera("eye and target coincide".into()));
        }
        let forward = view / length;
        let right = forward.cross(self.up);
        let right_length = right.length();
        if right_length.is_nan() || right_length <= 1e-12 * self.up.length() || self.up.length() == 0.0 {
            return Err(Error::InvalidCamera(format!(
                "up {} is zero or parallel to the view direction {forward}",
                self.up
            )));
        }
        let right = right / right_length;
        let up = right.cross(forward);
        match self.projection {
            Projection::Perspective { fov_y_degrees } if !(fov_y_degrees > 0.0 && fov_y_degrees < 180.0) => {
                return Err(Error::InvalidCamera(format!("field of view {fov_y_degrees}° is not in (0°, 180°)")))
            }
            Projection::Orthographic { height } if !(crate::scene::fits_f32(height) && height as f32 > 0.0) => {
                return Err(Error::InvalidCamera(format!(
                    "orthographic height {height} must be finite and positive in f32"
                )))
            }
            _ => {}
        }
        if !(self.near.is_finite() && self.near >= 0.0) {
            return Err(Error::InvalidCamera(format!("near distance {} must be finite and >= 0", self.near)));
        }
        // The shaders get it in f32 beside the eye (RenderParams::eye.w).
        if !crate::scene::fits_f32(self.near) {
            return Err(Error::InvalidCamera(format!(
                "near distance {:e} is not finite in f32 (at most 3.4e38)",
                self.near
            )));
        }
        Ok(CameraFrame { forward, right, up })
    }

    /// Half extents of the image plane at unit distance (perspective) or in world units
    /// (orthographic): `(half_width, half_height)`.
    pub fn half_extents(&self, width: u32, height: u32) -> (f64, f64) {
        let aspect = width as f64 / height as f64;
        let half_h = match self.projection {
            Projection::Perspective { fov_y_degrees } => (fov_y_degrees.to_radians() * 0.5).tan(),
            Projection::Orthographic { height } => height * 0.5,
        };
        (half_h * aspect, half_h)
    }

    /// The ray through image point `(px, py)` (pixel units, `(x + 0.5, y + 0.5)` is the centre of
    /// pixel `(x, y)`) of a `width × height` image.
    pub fn ray(&self, frame: &CameraFrame, px: f64, py: f64, width: u32, height: u32) -> Ray {
        let (hw, hh) = self.half_extents(width, height);
        let ndc_x = 2.0 * px / width as f64 - 1.0;
        let ndc_y = 1.0 - 2.0 * py / height as f64;
        match self.projection {
            Projection::Perspective { .. } => {
                let d = frame.forward + frame.right * (ndc_x * hw) + frame.up * (ndc_y * hh);
                let length = d.length();
                // The near plane is at distance `near` along forward: t = near · |d| / (d · f).
                Ray { origin: self.eye, direction: d / length, t_min: self.near * length }
            }
            Projection::Orthographic { .. } => Ray {
                origin: self.eye + frame.right * (ndc_x * hw) + frame.up * (ndc_y * hh),
                direction: frame.forward,
                t_min: self.near,
            },
        }
    }

    /// The ray through the centre of pixel `(x, y)`.
    pub fn pixel_ray(&self, frame: &CameraFrame, x: u32, y: u32, width: u32, height: u32) -> Ray {
        self.ray(frame, x as f64 + 0.5, y as f64 + 0.5, width, height)
    }
}

/// Entry and exit distances of a ray through an axis-aligned box, clipped to `t ≥ t_min`;
/// `None` if it misses. Rays parallel to a slab are handled without dividing by zero: they
/// are inside the slab for all t or for none.
pub fn intersect_box(ray: &Ray, box_min: DVec3, box_max: DVec3) -> Option<(f64, f64)> {
    let mut t0 = ray.t_min;
    let mut t1 = f64::INFINITY;
    for axis in 0..3 {
        let (o, d) = (ray.origin[axis], ray.direction[axis]);
        let (lo, hi) = (box_min[axis], box_max[axis]);
        if d == 0.0 {
            if o < lo || o > hi {
                return None;
            }
            continue;
        }
        let (mut a, mut b) = ((lo - o) / d, (hi - o) / d);
        if a > b {
            std::mem::swap(&mut a, &mut b);
        }
        t0 = t0.max(a);
        t1 = t1.min(b);
    }
    (t1 > t0).then_some((t0, t1))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The shaders read the eye, the orthographic height and the near distance in f32: a value
    /// finite in f64 but not in f32 is refused.
    #[test]
    fn cameras_beyond_f32_are_refused() {
        let far = Camera::look_at(
            DVec3::new(1e39, 0.0, 0.0),
            DVec3::ZERO,
            DVec3::Y,
            Projection::Orthographic { height: 1.0 },
        );
        let err = far.frame().unwrap_err().to_string();
        assert!(err.contains("eye") && err.contains("f32"), "{err}");
        let tall = Camera::look_at(DVec3::Z, DVec3::ZERO, DVec3::Y, Projection::Orthographic { height: 1e39 });
        let err = tall.frame().unwrap_err().to_string();
        assert!(err.contains("orthographic height") && err.contains("f32"), "{err}");
        for projection in [Projection::Orthographic { height: 1.0 }, Projection::Perspective { fov_y_degrees: 40.0 }] {
            let near = Camera { near: 1e39, ..Camera::look_at(DVec3::Z, DVec3::ZERO, DVec3::Y, projection) };
            let err = near.frame().unwrap_err().to_string();
            assert!(err.contains("near distance 1e39") && err.contains("f32"), "{err}");
            assert!(Camera { near: 3e38, ..near }.frame().is_ok());
        }
    }

    #[test]
    fn frame_is_orthonormal_and_degenerate_cameras_fail() {
        let cam = Camera::look_at(
            DVec3::new(1.0, 2.0, 3.0),
            DVec3::ZERO,
            DVec3::Y,
            Projection::Perspective { fov_y_degrees: 40.0 },
        );
        let f = cam.frame().unwrap();
        assert!((f.forward.length() - 1.0).abs() < 1e-12);
        assert!(f.forward.dot(f.right).abs() < 1e-12 && f.right.dot(f.up).abs() < 1e-12);
        assert!(f.up.y > 0.0);
        let same = Camera::look_at(DVec3::ONE, DVec3::ONE, DVec3::Y, Projection::Orthographic { height: 1.0 });
        assert!(same.frame().is_err());
        let parallel =
            Camera::look_at(DVec3::new(0.0, 5.0, 0.0), DVec3::ZERO, DVec3::Y, Projection::Orthographic { height: 1.0 });
        assert!(parallel.frame().is_err());
        let fov = Camera::look_at(DVec3::Z, DVec3::ZERO, DVec3::Y, Projection::Perspective { fov_y_degrees: 180.0 });
        assert!(fov.frame().is_err());
    }

    #[test]
    fn orbit_and_rays() {
        let cam = Camera::orbit(DVec3::ZERO, 5.0, 90.0, 0.0, DVec3::Y, Projection::Perspective { fov_y_degrees: 90.0 });
        assert!((cam.eye - DVec3::new(5.0, 0.0, 0.0)).length() < 1e-12);
        let f = cam.frame().unwrap();
        // The centre pixel of an odd image looks straight at the target.
        let r = cam.pixel_ray(&f, 1, 1, 3, 3);
        assert!((r.direction - DVec3::new(-1.0, 0.0, 0.0)).length() < 1e-12);
        // Top-left pixel looks up.
        let tl = cam.pixel_ray(&f, 0, 0, 3, 3);
        assert!(tl.direction.y > 0.0);
        let ortho =
            Camera::look_at(DVec3::new(0.0, 0.0, 5.0), DVec3::ZERO, DVec3::Y, Projection::Orthographic { height: 2.0 });
        let of = ortho.frame().unwrap();
        let r = ortho.pixel_ray(&of, 0, 0, 2, 2);
        assert!((r.origin - DVec3::new(-0.5, 0.5, 5.0)).length() < 1e-12);
        assert_eq!(r.direction, DVec3::new(0.0, 0.0, -1.0));
    }

    #[test]
    fn box_intersection_handles_parallel_and_inside() {
        let r = Ray { origin: DVec3::new(0.0, 0.0, 5.0), direction: DVec3::new(0.0, 0.0, -1.0), t_min: 0.0 };
        assert_eq!(intersect_box(&r, DVec3::splat(-1.0), DVec3::splat(1.0)), Some((4.0, 6.0)));
        let outside = Ray { origin: DVec3::new(2.0, 0.0, 5.0), ..r };
        assert_eq!(intersect_box(&outside, DVec3::splat(-1.0), DVec3::splat(1.0)), None);
        let inside = Ray { origin: DVec3::ZERO, ..r };
        assert_eq!(intersect_box(&inside, DVec3::splat(-1.0), DVec3::splat(1.0)), Some((0.0, 1.0)));
    }
}
