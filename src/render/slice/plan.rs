//! Where the slabs of a slice render lie and which pixels are dispatched: f64 geometry on the
//! host (see the module docs of [`crate::render::slice`]).

use glam::DVec3;

use crate::error::{Error, Result};
use crate::render::resources::SceneResources;
use crate::render::slice::{check_dispatch_count, PixelRect, SliceGeometry, SlicePlan, SliceSettings, MAX_SLICES};
use crate::scene::{Camera, CameraFrame, CompositingMode, Projection, RenderSettings, Volume};

/// The slicing axis for a view direction: the largest `|forward|` component, ties (within a
/// relative 1e-9) to the lowest index.
pub fn slice_axis(forward: DVec3) -> usize {
    let a = forward.abs();
    let max = a.max_element();
    (0..3).find(|&i| a[i] >= max * (1.0 - 1e-9)).unwrap_or(0)
}

/// Vertices of the part of the box in front of the near plane (`depth ≥ near` along forward):
/// the corners there and the crossings of the box edges with the plane. Empty when none.
fn visible_vertices(box_min: DVec3, box_max: DVec3, eye: DVec3, forward: DVec3, near: f64) -> Vec<DVec3> {
    let corner = |i: usize| {
        DVec3::new(
            if i & 1 == 0 { box_min.x } else { box_max.x },
            if i & 2 == 0 { box_min.y } else { box_max.y },
            if i & 4 == 0 { box_min.z } else { box_max.z },
        )
    };
    let signed = |p: DVec3| (p - eye).dot(forward) - near;
    let mut out: Vec<DVec3> = (0..8).map(corner).filter(|&p| signed(p) >= 0.0).collect();
    for i in 0..8 {
        for bit in [1, 2, 4] {
            let j = i | bit;
            if j == i {
                continue;
            }
            let (a, b) = (corner(i), corner(j));
            let (da, db) = (signed(a), signed(b));
            if (da < 0.0) != (db < 0.0) && da != db {
                out.push(a + (b - a) * (da / (da - db)));
            }
        }
    }
    out
}

/// Rounds to the nearest integer when within 1e-6 of it (so a slab boundary computed on a box
/// face does not add a sliver slab), else floors (`up = false`) or ceils.
fn snap(x: f64, up: bool) -> f64 {
    if (x - x.round()).abs() < 1e-6 {
        x.round()
    } else if up {
        x.ceil()
    } else {
        x.floor()
    }
}

/// The vertices of the box `[lo, hi]` cut by a perspective camera's frustum (its near plane at
/// `max(near, 0)` and the four planes through the eye and the image's edges): every point where
/// three of the eleven planes meet that lies on the right side of all of them. A convex
/// polyhedron's vertices are such points, and C(11, 3) = 165 3×3 solves cost nothing beside a
/// frame.
fn frustum_vertices(lo: DVec3, hi: DVec3, camera: &Camera, frame: &CameraFrame, half: (f64, f64)) -> Vec<DVec3> {
    let (forward, right, up) = (frame.forward, frame.right, frame.up);
    let eye = camera.eye;
    // Half-spaces n · p <= d.
    let mut planes: Vec<(DVec3, f64)> = Vec::with_capacity(11);
    for axis in [DVec3::X, DVec3::Y, DVec3::Z] {
        planes.push((-axis, -lo.dot(axis)));
        planes.push((axis, hi.dot(axis)));
    }
    planes.push((-forward, -(eye.dot(forward) + camera.near.max(0.0))));
    for n in [right - forward * half.0, -right - forward * half.0, up - forward * half.1, -up - forward * half.1] {
        planes.push((n, n.dot(eye)));
    }
    let scale = (hi - lo).length() + (eye - 0.5 * (lo + hi)).length();
    let mut out = Vec::new();
    for i in 0..planes.len() {
        for j in i + 1..planes.len() {
            for k in j + 1..planes.len() {
                let (a, b, c) = (planes[i], planes[j], planes[k]);
                let det = a.0.dot(b.0.cross(c.0));
                if det.abs() < 1e-12 {
                    continue;
                }
                let p = (b.0.cross(c.0) * a.1 + c.0.cross(a.0) * b.1 + a.0.cross(b.0) * c.1) / det;
                if p.is_finite() && planes.iter().all(|&(n, d)| n.dot(p) <= d + 1e-9 * scale * n.length()) {
                    out.push(p);
                }
            }
        }
    }
    out
}

/// The pixels whose rays may hit the convex hull of `vertices` (the visible part of the box
/// `bounds`), with a one-pixel margin for the shader's f32 rays. When a vertex is at or behind
/// the eye of a perspective camera (the box spans the eye plane with `near = 0`, or holds the
/// eye), the box is cut by the frustum instead, whose vertices all project into the image; the
/// whole image when one of those is at the eye itself (the eye in or on the box).
fn screen_rect(
    vertices: &[DVec3],
    bounds: (DVec3, DVec3),
    camera: &Camera,
    frame: &CameraFrame,
    w: u32,
    h: u32,
) -> PixelRect {
    let (forward, right, up) = (frame.forward, frame.right, frame.up);
    if vertices.is_empty() {
        return PixelRect::default();
    }
    let (half_w, half_h) = camera.half_extents(w, h);
    let scale = vertices.iter().map(|v| (*v - camera.eye).length()).fold(0.0, f64::max);
    let perspective = matches!(camera.projection, Projection::Perspective { .. });
    let behind = |v: &DVec3| (*v - camera.eye).dot(forward) <= 1e-9 * scale;
    if perspective && vertices.iter().any(behind) {
        let mut cut = frustum_vertices(bounds.0, bounds.1, camera, frame, (half_w, half_h));
        // The visible vertices inside the frustum are vertices of the cut too: kept in case a
        // nearly degenerate triple dropped one.
        let inside = |v: &DVec3| {
            let d = *v - camera.eye;
            let depth = d.dot(forward);
            depth > 1e-9 * scale && d.dot(right).abs() <= half_w * depth && d.dot(up).abs() <= half_h * depth
        };
        cut.extend(vertices.iter().copied().filter(inside));
        if cut.iter().any(behind) {
            return PixelRect::whole(w, h);
        }
        // (An empty cut, nothing of the box inside the frustum, is an empty rectangle.)
        return project_rect(&cut, camera, frame, w, h);
    }
    project_rect(vertices, camera, frame, w, h)
}

/// The pixels whose rays may hit the hull of `vertices`, all in front of the eye.
fn project_rect(vertices: &[DVec3], camera: &Camera, frame: &CameraFrame, w: u32, h: u32) -> PixelRect {
    let (forward, right, up) = (frame.forward, frame.right, frame.up);
    let full = PixelRect::whole(w, h);
    if vertices.is_empty() {
        return PixelRect::default();
    }
    let (half_w, half_h) = camera.half_extents(w, h);
    let (mut x_lo, mut x_hi, mut y_lo, mut y_hi) = (f64::INFINITY, f64::NEG_INFINITY, f64::INFINITY, f64::NEG_INFINITY);
    for &v in vertices {
        let d = v - camera.eye;
        let (nx, ny) = match camera.projection {
            Projection::Perspective { .. } => {
                let depth = d.dot(forward);
                (d.dot(right) / (depth * half_w), d.dot(up) / (depth * half_h))
            }
            Projection::Orthographic { .. } => (d.dot(right) / half_w, d.dot(up) / half_h),
        };
        let px = (nx + 1.0) * 0.5 * w as f64;
        let py = (1.0 - ny) * 0.5 * h as f64;
        if !(px.is_finite() && py.is_finite()) {
            return full;
        }
        x_lo = x_lo.min(px);
        x_hi = x_hi.max(px);
        y_lo = y_lo.min(py);
        y_hi = y_hi.max(py);
    }
    // Pixel x is covered when its centre x + 0.5 is in [x_lo, x_hi]; one more pixel each side.
    let clamp = |v: f64, n: u32| v.clamp(0.0, n as f64) as u32;
    let rect = PixelRect {
        x0: clamp((x_lo - 0.5).ceil() - 1.0, w),
        y0: clamp((y_lo - 0.5).ceil() - 1.0, h),
        x1: clamp((x_hi - 0.5).floor() + 2.0, w),
        y1: clamp((y_hi - 0.5).floor() + 2.0, h),
    };
    if rect.is_empty() {
        PixelRect::default()
    } else {
        rect
    }
}

/// The part of the volume's box that can contribute, in front of the near plane, as vertices of
/// its hull: the box inside the crop box (clip planes are left to the shaders), and of that the
/// part inside `contributing` (the same where `None`), with that part's box.
fn visible_parts(
    volume: &Volume,
    camera: &Camera,
    forward: DVec3,
    settings: &RenderSettings,
    contributing: Option<(DVec3, DVec3)>,
) -> (Vec<DVec3>, Vec<DVec3>, (DVec3, DVec3)) {
    let (box_min, box_max) = volume.world_box();
    let (visible_min, visible_max) = match &settings.integration_crop(volume) {
        Some(crop) => (box_min.max(crop.min), box_max.min(crop.max)),
        None => (box_min, box_max),
    };
    let vertices_of = |lo: DVec3, hi: DVec3| {
        if lo.cmplt(hi).all() {
            visible_vertices(lo, hi, camera.eye, forward, camera.near)
        } else {
            Vec::new()
        }
    };
    let whole = vertices_of(visible_min, visible_max);
    let bounds = match contributing {
        Some((lo, hi)) => (visible_min.max(lo), visible_max.min(hi)),
        None => (visible_min, visible_max),
    };
    let part = if contributing.is_some() { vertices_of(bounds.0, bounds.1) } else { whole.clone() };
    (whole, part, bounds)
}

/// The pixels a ray caster must dispatch: those whose rays may meet the part of the box that
/// can contribute (inside `contributing`, where given: the occupied bricks where empty space
/// adds nothing), with the one-pixel margin of the slices' rectangle. Every other pixel's ray
/// misses it and gives what a missing ray gives. Empty when nothing is visible.
pub fn ray_cast_rect(
    volume: &Volume,
    camera: &Camera,
    settings: &RenderSettings,
    width: u32,
    height: u32,
    contributing: Option<(DVec3, DVec3)>,
) -> Result<PixelRect> {
    let frame = camera.frame()?;
    let (_, vertices, bounds) = visible_parts(volume, camera, frame.forward, settings, contributing);
    Ok(screen_rect(&vertices, bounds, camera, &frame, width, height))
}

/// Plans one render: slab planes, slab range, dispatches and screen rectangle.
///
/// `contributing`, where given, is a world box outside which nothing adds to the image (the
/// occupied bricks of the empty-space grid): pixels whose rays miss it are not dispatched. The
/// slabs stay those of the whole visible box: moving the planes' origin would move every
/// sample by its f32 rounding (2e-4 in a pixel on the MRI head, view-aligned), so each pixel
/// still steps through the empty slabs its ray crosses.
pub fn plan_slices(
    volume: &Volume,
    camera: &Camera,
    settings: &RenderSettings,
    slicing: &SliceSettings,
    width: u32,
    height: u32,
    contributing: Option<(DVec3, DVec3)>,
) -> Result<SlicePlan> {
    slicing.validate()?;
    if width == 0 || height == 0 {
        return Err(Error::InvalidSettings(format!("image size {width}x{height} has a zero side")));
    }
    let frame = camera.frame()?;
    let (box_min, box_max) = volume.world_box();
    // Object-aligned planes stay anchored at the volume's own voxel layers.
    let (whole, vertices, bounds) = visible_parts(volume, camera, frame.forward, settings, contributing);
    let diagonal = (box_max - box_min).length();
    let (axis, normal, thickness, origin, slices) = match slicing.geometry {
        SliceGeometry::ObjectAligned { .. } | SliceGeometry::ObjectAlignedAtStep => {
            let axis = slice_axis(frame.forward);
            let extent = box_max[axis] - box_min[axis];
            let (h, layers) = match slicing.geometry {
                SliceGeometry::ObjectAligned { slices_per_voxel } => (
                    volume.spacing()[axis] / slices_per_voxel as f64,
                    volume.dims()[axis] as u64 * slices_per_voxel as u64,
                ),
                _ => {
                    // |forward[axis]| >= 1/sqrt(3): the axis is forward's largest component.
                    let h = settings.world_step(volume) * frame.forward[axis].abs();
                    if !(h.is_finite() && h > 0.0) {
                        return Err(Error::InvalidSettings(format!("slice spacing {h} must be positive")));
                    }
                    let layers = (extent / h).ceil();
                    if layers > MAX_SLICES as f64 {
                        return Err(Error::InvalidSettings(format!(
                            "{layers} object-aligned slices of {h} along axis {axis}; at most {MAX_SLICES} are supported"
                        )));
                    }
                    (h, layers as u64)
                }
            };
            if layers > MAX_SLICES {
                return Err(Error::InvalidSettings(format!(
                    "{layers} object-aligned slices along axis {axis}; at most {MAX_SLICES} are supported"
                )));
            }
            let u = |p: DVec3| (p[axis] - box_min[axis]) / h;
            let u_lo = whole.iter().map(|&p| u(p)).fold(f64::INFINITY, f64::min);
            let u_hi = whole.iter().map(|&p| u(p)).fold(f64::NEG_INFINITY, f64::max);
            let (j_lo, j_hi) = if whole.is_empty() {
                (0.0, 0.0)
            } else {
                (snap(u_lo, false).clamp(0.0, layers as f64), snap(u_hi, true).clamp(0.0, layers as f64))
            };
            let mut n = DVec3::ZERO;
            n[axis] = 1.0;
            let slices = (j_hi - j_lo).max(0.0) as u64;
            (Some(axis), n, h, box_min + n * (j_lo * h), slices)
        }
        SliceGeometry::ViewAligned => {
            let h = settings.world_step(volume);
            if !(h.is_finite() && h > 0.0) {
                return Err(Error::InvalidSettings(format!("slice spacing {h} must be positive")));
            }
            let depth = |p: DVec3| (p - camera.eye).dot(frame.forward);
            let z_lo = whole.iter().map(|&p| depth(p)).fold(f64::INFINITY, f64::min);
            let z_hi = whole.iter().map(|&p| depth(p)).fold(f64::NEG_INFINITY, f64::max);
            let span = z_hi - z_lo;
            let count = if whole.is_empty() || span <= 1e-12 * diagonal { 0.0 } else { snap(span / h, true).max(1.0) };
            if count > MAX_SLICES as f64 {
                return Err(Error::InvalidSettings(format!(
                    "{count} view-aligned slices of {h}; at most {MAX_SLICES} are supported"
                )));
            }
            let origin = camera.eye + frame.forward * if z_lo.is_finite() { z_lo } else { 0.0 };
            (None, frame.forward, h, origin, count as u64)
        }
    };
    let slices = slices as u32;
    let rect = if slices == 0 || vertices.is_empty() {
        PixelRect::default()
    } else {
        screen_rect(&vertices, bounds, camera, &frame, width, height)
    };
    let dispatches = if rect.is_empty() { 0 } else { slices.div_ceil(slicing.slices_per_dispatch) };
    check_dispatch_count(dispatches as u64, slices as u64, slicing.slices_per_dispatch, None)?;
    // |normal · forward| >= 1/√3: the object-aligned axis is forward's largest component.
    let segment_length = thickness / normal.dot(frame.forward).abs();
    Ok(SlicePlan {
        axis,
        plane_origin: origin,
        plane_normal: normal,
        thickness,
        slices,
        dispatches,
        rect,
        segment_length,
    })
}

/// [`plan_slices`] for a render of `resources`: with empty-space skipping on, pixels whose rays
/// miss the occupied bricks are left out (emission–absorption and additive, where empty space
/// adds exactly nothing; not with pre-integration, whose segments may cross values their ends
/// do not hold).
pub fn plan_slices_for(
    resources: &SceneResources,
    camera: &Camera,
    settings: &RenderSettings,
    slicing: &SliceSettings,
    width: u32,
    height: u32,
) -> Result<SlicePlan> {
    let skipping = settings.empty_space_skipping
        && matches!(settings.mode, CompositingMode::EmissionAbsorption | CompositingMode::Additive)
        && settings.preintegration.is_none();
    let contributing = skipping.then(|| resources.brick_grid().occupied_world_box(&resources.volume));
    plan_slices(&resources.volume, camera, settings, slicing, width, height, contributing)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::render::slice::MAX_SLAB_DISPATCHES;
    use crate::scene::builtin;

    fn ortho(eye: DVec3) -> Camera {
        let up = if eye.normalize().y.abs() > 0.99 { DVec3::Z } else { DVec3::Y };
        Camera::look_at(eye, DVec3::ZERO, up, Projection::Orthographic { height: 3.0 })
    }

    #[test]
    fn axis_ties_go_to_the_lowest_index() {
        assert_eq!(slice_axis(DVec3::new(0.0, 0.0, -1.0)), 2);
        assert_eq!(slice_axis(DVec3::new(-0.6, 0.8, 0.0)), 1);
        assert_eq!(slice_axis(DVec3::new(1.0, 0.0, 1.0).normalize()), 0);
        assert_eq!(slice_axis(DVec3::new(0.0, -1.0, 1.0 + 1e-12).normalize()), 1);
        assert_eq!(slice_axis(DVec3::ONE.normalize()), 0);
        assert_eq!(slice_axis(DVec3::new(0.5, 0.5 + 1e-6, 0.0)), 1);
    }

    #[test]
    fn object_step_slabs_follow_the_ray_step_along_forward() {
        // Anisotropic voxels (z is 8x thicker) and an oblique view: whole slices per voxel would
        // make each slab's segment 1/|cos| times the layer, far from the ray caster's step.
        let volume = builtin::constant([16, 12, 6], [0.25, 0.25, 2.0], 1.0).unwrap();
        let eye = DVec3::new(1.0, -2.0, 9.0);
        let camera = ortho(eye);
        let forward = -eye.normalize();
        let settings = RenderSettings::default();
        let step = settings.world_step(&volume);
        let slicing = SliceSettings { geometry: SliceGeometry::ObjectAlignedAtStep, ..SliceSettings::default() };
        let plan = plan_slices(&volume, &camera, &settings, &slicing, 40, 40, None).unwrap();
        let object = SliceSettings { geometry: SliceGeometry::ObjectAligned { slices_per_voxel: 1 }, ..slicing };
        assert_eq!(plan.axis, plan_slices(&volume, &camera, &settings, &object, 40, 40, None).unwrap().axis);
        assert_eq!(plan.axis, Some(2));
        assert!((plan.thickness - step * forward.z.abs()).abs() < 1e-12, "{}", plan.thickness);
        // The forward ray's segment is one ray step; the slabs cover the whole 12-unit box.
        assert!((plan.segment_length - step).abs() < 1e-12, "{} against {step}", plan.segment_length);
        assert_eq!(plan.slices as f64, (12.0 / plan.thickness).ceil());
        assert!((plan.plane_origin.z + 6.0).abs() < 1e-12);
    }

    #[test]
    fn axis_aligned_plan_covers_every_layer_and_the_projected_face() {
        let volume = builtin::constant([4, 6, 8], [0.25, 0.25, 0.25], 1.0).unwrap();
        let camera = ortho(DVec3::new(0.0, 0.0, 5.0));
        let settings = RenderSettings::default();
        for r in [1, 3] {
            let slicing = SliceSettings {
                geometry: SliceGeometry::ObjectAligned { slices_per_voxel: r },
                slices_per_dispatch: 5,
                ..SliceSettings::default()
            };
            let plan = plan_slices(&volume, &camera, &settings, &slicing, 30, 30, None).unwrap();
            assert_eq!(plan.axis, Some(2));
            assert_eq!(plan.slices, 8 * r);
            assert_eq!(plan.dispatches, (8 * r).div_ceil(5));
            assert!((plan.thickness - 0.25 / r as f64).abs() < 1e-15);
            assert!((plan.plane_origin.z + 1.0).abs() < 1e-15);
            // The 1 × 1.5 face is 10 × 15 pixels of a 3-unit-high, 30-pixel image, centred.
            assert_eq!(plan.rect, PixelRect { x0: 9, y0: 6, x1: 21, y1: 24 });
        }
    }

    #[test]
    fn view_aligned_plan_spans_the_depth_range() {
        let volume = builtin::constant([4, 4, 4], [0.5, 0.5, 0.5], 1.0).unwrap();
        let camera = ortho(DVec3::new(3.0, 0.0, 3.0));
        let settings = RenderSettings { step: crate::scene::StepSize::World(0.1), ..RenderSettings::default() };
        let slicing = SliceSettings { geometry: SliceGeometry::ViewAligned, ..SliceSettings::default() };
        let plan = plan_slices(&volume, &camera, &settings, &slicing, 16, 16, None).unwrap();
        // Depth range of a 2-unit cube seen along a face diagonal: 2√2.
        assert_eq!(plan.slices, (2.0 * 2f64.sqrt() / 0.1).ceil() as u32);
        assert_eq!(plan.axis, None);
        let nearest = (plan.plane_origin - camera.eye).length();
        assert!((nearest - (18f64.sqrt() - 2f64.sqrt())).abs() < 1e-12);
    }

    /// Every pixel outside the ray caster's rectangle has a ray (through any point of the pixel)
    /// that misses the contributing box, over views from every side, both projections, a crop box
    /// and a contributing sub-box; and the rectangle is tight: within the one-pixel margin of the
    /// pixels whose centre rays hit.
    #[test]
    fn ray_cast_rect_holds_every_pixel_whose_ray_meets_the_box() {
        use crate::scene::intersect_box;
        let volume = builtin::constant([4, 6, 8], [0.25, 0.25, 0.25], 1.0).unwrap();
        let cropped = RenderSettings {
            crop_box: Some(crate::scene::CropBox { min: DVec3::splat(-0.4), max: DVec3::splat(0.3) }),
            ..RenderSettings::default()
        };
        let sub = (DVec3::new(-0.5, 0.0, -1.0), DVec3::new(0.0, 0.75, 0.25));
        let (w, h) = (40, 30);
        let mut rects = 0;
        for (az, el) in [(0.0, 0.0), (30.0, 20.0), (100.0, -35.0), (200.0, 60.0), (290.0, 5.0)] {
            for projection in
                [Projection::Perspective { fov_y_degrees: 35.0 }, Projection::Orthographic { height: 2.5 }]
            {
                let camera = Camera::orbit(DVec3::ZERO, 4.0, az, el, DVec3::Y, projection);
                let frame = camera.frame().unwrap();
                for (settings, contributing) in
                    [(RenderSettings::default(), None), (cropped.clone(), None), (RenderSettings::default(), Some(sub))]
                {
                    let (lo, hi) = match (&settings.crop_box, contributing) {
                        (Some(c), _) => (c.min, c.max),
                        (None, Some(b)) => b,
                        (None, None) => volume.world_box(),
                    };
                    let rect = ray_cast_rect(&volume, &camera, &settings, w, h, contributing).unwrap();
                    assert!(rect.pixel_count() < (w * h) as u64, "{az} {el} {projection:?}: {rect:?}");
                    rects += 1;
                    let (mut x0, mut y0, mut x1, mut y1) = (w, h, 0, 0);
                    for y in 0..h {
                        for x in 0..w {
                            let inside = (rect.x0..rect.x1).contains(&x) && (rect.y0..rect.y1).contains(&y);
                            let hits =
                                |px: f64, py: f64| intersect_box(&camera.ray(&frame, px, py, w, h), lo, hi).is_some();
                            if hits(x as f64 + 0.5, y as f64 + 0.5) {
                                (x0, y0, x1, y1) = (x0.min(x), y0.min(y), x1.max(x + 1), y1.max(y + 1));
                            }
                            if !inside {
                                for (fx, fy) in [(0.0, 0.0), (1.0, 0.0), (0.0, 1.0), (1.0, 1.0), (0.5, 0.5)] {
                                    let p = (x as f64 + fx, y as f64 + fy);
                                    assert!(!hits(p.0, p.1), "{az} {el} {projection:?}: ({x}, {y}) outside {rect:?}");
                                }
                            }
                        }
                    }
                    // At most the margin (one pixel, and one for a corner's rounding) beyond the
                    // pixels hit.
                    assert!(rect.x0 + 2 >= x0 && rect.y0 + 2 >= y0, "{rect:?} against [{x0}, {x1}) x [{y0}, {y1})");
                    assert!(rect.x1 <= x1 + 2 && rect.y1 <= y1 + 2, "{rect:?} against [{x0}, {x1}) x [{y0}, {y1})");
                }
            }
        }
        assert_eq!(rects, 30);

        // Perspective cameras beside the box, whose eye plane cuts it (near = 0): the part in
        // front is cut by the frustum, and the rectangle is that part's, not the whole image.
        let settings = RenderSettings::default();
        let (lo, hi) = volume.world_box();
        for (eye, target) in [
            (DVec3::new(0.7, 0.1, 0.0), DVec3::new(0.7, 0.1, -5.0)),
            (DVec3::new(0.9, 0.0, 0.2), DVec3::new(-0.5, 0.2, -3.0)),
            (DVec3::new(-0.2, 1.2, -0.3), DVec3::new(0.3, 0.9, 4.0)),
            (DVec3::new(0.55, 0.8, 0.9), DVec3::new(0.6, 0.0, -2.0)),
        ] {
            let camera = Camera::look_at(eye, target, DVec3::Y, Projection::Perspective { fov_y_degrees: 50.0 });
            let frame = camera.frame().unwrap();
            let rect = ray_cast_rect(&volume, &camera, &settings, w, h, None).unwrap();
            let hits = |px: f64, py: f64| intersect_box(&camera.ray(&frame, px, py, w, h), lo, hi).is_some();
            let (mut x0, mut y0, mut x1, mut y1) = (w, h, 0, 0);
            for y in 0..h {
                for x in 0..w {
                    let inside = (rect.x0..rect.x1).contains(&x) && (rect.y0..rect.y1).contains(&y);
                    for (fx, fy) in [(0.0, 0.0), (1.0, 0.0), (0.0, 1.0), (1.0, 1.0), (0.5, 0.5)] {
                        let hit = hits(x as f64 + fx, y as f64 + fy);
                        if hit && (fx, fy) == (0.5, 0.5) {
                            (x0, y0, x1, y1) = (x0.min(x), y0.min(y), x1.max(x + 1), y1.max(y + 1));
                        }
                        assert!(inside || !hit, "eye {eye}: ({x}, {y}) outside {rect:?}");
                    }
                }
            }
            assert!(x1 > x0, "eye {eye}: the box should be in view");
            // Tight, as in front of the eye: within the margin of the pixels hit.
            assert!(rect.x0 + 2 >= x0 && rect.y0 + 2 >= y0, "eye {eye}: {rect:?} against [{x0}, {x1}) x [{y0}, {y1})");
            assert!(rect.x1 <= x1 + 2 && rect.y1 <= y1 + 2, "eye {eye}: {rect:?} against [{x0}, {x1}) x [{y0}, {y1})");
            // The slices' rectangle is the same cut.
            let slicing = SliceSettings::default();
            assert_eq!(plan_slices(&volume, &camera, &settings, &slicing, w, h, None).unwrap().rect, rect, "eye {eye}");
        }
    }

    #[test]
    fn camera_inside_and_behind_cases() {
        let volume = builtin::constant([4, 4, 4], [0.5, 0.5, 0.5], 1.0).unwrap();
        let settings = RenderSettings::default();
        let slicing = SliceSettings::default();
        let inside = Camera::look_at(
            DVec3::new(0.1, 0.2, 0.3),
            DVec3::new(0.1, 0.2, -1.0),
            DVec3::Y,
            Projection::Perspective { fov_y_degrees: 60.0 },
        );
        let plan = plan_slices(&volume, &inside, &settings, &slicing, 20, 10, None).unwrap();
        assert_eq!(plan.rect, PixelRect { x0: 0, y0: 0, x1: 20, y1: 10 });
        // Looking down z from z = 0.3, inside layer 2 of 4 ([0, 0.5]): layers 0, 1, 2 are visible.
        assert_eq!(plan.slices, 3);
        // With a near plane past the eye, the layers behind it are skipped.
        let near = Camera { near: 0.35, ..inside };
        let plan = plan_slices(&volume, &near, &settings, &slicing, 20, 10, None).unwrap();
        assert_eq!(plan.slices, 2);
        // Looking away from the box: nothing to dispatch.
        let away = Camera::look_at(
            DVec3::new(0.0, 0.0, 3.0),
            DVec3::new(0.0, 0.0, 6.0),
            DVec3::Y,
            Projection::Perspective { fov_y_degrees: 60.0 },
        );
        let plan = plan_slices(&volume, &away, &settings, &slicing, 20, 10, None).unwrap();
        assert_eq!((plan.slices, plan.dispatches), (0, 0));
        assert!(plan.rect.is_empty());
    }

    #[test]
    fn crop_box_narrows_the_slabs_and_segment_length_follows_the_angle() {
        use crate::scene::CropBox;
        let volume = builtin::constant([4, 4, 8], [0.25, 0.25, 0.25], 0.5).unwrap();
        let camera = ortho(DVec3::new(0.0, 0.0, 5.0));
        let crop = |lo: f64, hi: f64| RenderSettings {
            crop_box: Some(CropBox { min: DVec3::new(-2.0, -2.0, lo), max: DVec3::new(2.0, 2.0, hi) }),
            ..RenderSettings::default()
        };
        let slicing = SliceSettings::default();
        // z in [-0.45, 0.05] overlaps layers 2, 3, 4 of [-1, 1] in quarters; planes stay on them.
        let plan = plan_slices(&volume, &camera, &crop(-0.45, 0.05), &slicing, 20, 20, None).unwrap();
        assert_eq!(plan.slices, 3);
        assert!((plan.plane_origin.z + 0.5).abs() < 1e-15);
        assert!((plan.segment_length - 0.25).abs() < 1e-15);
        // A crop box beside the volume leaves nothing to dispatch.
        let plan = plan_slices(&volume, &camera, &crop(1.5, 2.0), &slicing, 20, 20, None).unwrap();
        assert_eq!((plan.slices, plan.dispatches), (0, 0));
        // Seen 30° off the z axis, a full object-aligned segment is h / cos 30°.
        let tilted = ortho(DVec3::new(5.0 * 0.5, 0.0, 5.0 * 0.75f64.sqrt()));
        let plan = plan_slices(&volume, &tilted, &RenderSettings::default(), &slicing, 20, 20, None).unwrap();
        assert_eq!(plan.axis, Some(2));
        assert!((plan.segment_length - 0.25 / 0.75f64.sqrt()).abs() < 1e-12);
    }

    /// A tiny step at K = 1 plans millions of dispatches, each recorded: refused from the plan,
    /// before any dispatch is built, for every geometry; a larger K makes the same slices fine.
    #[test]
    fn plans_of_too_many_dispatches_are_refused() {
        let volume = builtin::constant([16, 16, 16], [0.125, 0.125, 0.125], 1.0).unwrap();
        let camera = ortho(DVec3::new(3.0, 1.0, 4.0));
        let settings = RenderSettings { step: crate::scene::StepSize::World(3e-7), ..RenderSettings::default() };
        for geometry in [SliceGeometry::ViewAligned, SliceGeometry::ObjectAlignedAtStep] {
            let slicing = SliceSettings { geometry, slices_per_dispatch: 1, ..SliceSettings::default() };
            let err = plan_slices(&volume, &camera, &settings, &slicing, 8, 8, None).unwrap_err().to_string();
            assert!(
                err.contains("slab dispatches")
                    && err.contains("slices_per_dispatch 1; raise it")
                    && err.contains("at most 262144"),
                "{geometry:?}: {err}"
            );
            let slicing = SliceSettings { slices_per_dispatch: 1024, ..slicing };
            let plan = plan_slices(&volume, &camera, &settings, &slicing, 8, 8, None).unwrap();
            assert!(plan.slices > 1 << 22 && plan.dispatches as u64 <= MAX_SLAB_DISPATCHES, "{geometry:?}");
        }
        // 300 voxels at 1024 slices per voxel: 307 200 slices, one dispatch each.
        let long = builtin::constant([300, 4, 4], [0.01, 0.5, 0.5], 1.0).unwrap();
        let slicing = SliceSettings {
            geometry: SliceGeometry::ObjectAligned { slices_per_voxel: 1024 },
            slices_per_dispatch: 1,
            ..SliceSettings::default()
        };
        let err =
            plan_slices(&long, &ortho(DVec3::new(5.0, 0.0, 0.0)), &RenderSettings::default(), &slicing, 8, 8, None)
                .unwrap_err()
                .to_string();
        assert!(
            err.contains("307200 slab dispatches (307200 slices") && err.contains("fewer slices_per_voxel"),
            "{err}"
        );
    }

    #[test]
    fn a_streamed_frame_names_the_k_it_halved() {
        let err = check_dispatch_count(MAX_SLAB_DISPATCHES + 1, 1 << 24, 64, Some(1)).unwrap_err().to_string();
        assert!(err.contains("slices_per_dispatch 64, halved to 1") && err.contains("memory budget"), "{err}");
        assert!(check_dispatch_count(MAX_SLAB_DISPATCHES, 1 << 24, 64, Some(1)).is_ok());
    }

    #[test]
    fn settings_are_checked() {
        let bad = SliceSettings { slices_per_dispatch: 0, ..SliceSettings::default() };
        assert!(bad.validate().is_err());
        let bad = SliceSettings { geometry: SliceGeometry::ObjectAligned { slices_per_voxel: 0 }, ..bad };
        assert!(bad.validate().is_err());
        assert!(SliceSettings::default().validate().is_ok());
    }
}
