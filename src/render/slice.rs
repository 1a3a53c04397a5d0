//! Object-order slice compositing: the volume is cut into slabs between parallel planes, and
//! dispatch after dispatch composites a slab of K consecutive slices into a persistent
//! accumulation image, front to back (or back to front), with the same camera rays, sampling
//! and optical model as the ray caster (`shaders/common.glsl`).
//!
//! # Geometry
//!
//! Both geometries are one formula with different planes (see [`SlicePlan`]): slab `j` holds the
//! points whose slab coordinate `u(p) = (p − origin) · normal / h` lies in `[j, j + 1]`.
//!
//! - [`SliceGeometry::ObjectAligned`]: the normal is the volume axis most parallel to the camera's
//!   forward direction (ties, within a relative 1e-9, go to the lowest axis index: x before y
//!   before z, so views on a 45° diagonal choose deterministically whatever their last bits).
//!   With `r` slices per voxel, each voxel layer along the axis is split into `r` slabs of
//!   thickness `spacing / r`; the slab boundaries include the box faces, so an unclipped slab's
//!   centre plane is a voxel-centre plane for `r = 1` (and for every odd `r`), and intermediate
//!   planes are reconstructed by trilinear filtering.
//! - [`SliceGeometry::ViewAligned`]: the normal is the camera's forward axis (for perspective,
//!   planes of constant depth along forward), the thickness is [`RenderSettings::step`], and the
//!   first plane passes through the nearest visible point of the box.
//!
//! # Segments and samples
//!
//! Along each pixel's ray the planes cut `[t_enter, t_exit]` into segments; the first and last are
//! clipped at the box (and the near plane), so the segments tile the ray's path through the
//! volume exactly. Each segment is sampled once, at its midpoint, which is the slab's centre plane
//! unless the box clips the segment, and composited with `α = 1 − exp(−σ·len)` for its actual
//! length `len`: `spacing / |cos θ|` per pixel for object-aligned slabs, the depth spacing over
//! `cos` of the pixel's angle to forward for view-aligned ones under perspective. A homogeneous
//! slab therefore gives its closed form at any view.
//!
//! # Accumulation
//!
//! Step `q` of the traversal visits, for each pixel, the `q`-th slab along its own ray (front to
//! back) or the `(N − 1 − q)`-th (back to front). A dispatch runs K steps with the pixel's state in
//! registers, then stores it; a synchronization2 barrier (compute storage read|write → compute
//! storage read|write) separates dispatches. The last dispatch composites over the background
//! into the result image. The default RGBA32F accumulator holds colour and the optical depth τ,
//! with the Kahan compensations of the colour and of τ in a second (RGBA32F) image, so
//! splitting the traversal into dispatches loses nothing: the result does not depend on K.
//! RGBA16F and RGBA8 accumulators hold colour and transmittance and round them at every store,
//! for the precision study of `NUMERICS.md`.
//!
//! Only the screen rectangle covered by the projected visible part of the box is dispatched (the
//! rest of the image is cleared to the background), and only slabs that intersect the visible
//! part of the box (the box, cut to the crop box, in front of the near plane; the frustum's sides
//! and the clip planes are not culled) are traversed. Pixels whose ray misses the box, or crosses
//! none of a dispatch's slabs, return without touching the accumulator.
//!
//! # Features
//!
//! The features of [`RenderSettings`] are chosen by the ray caster's [`RenderPlan`] (wrapped in a
//! [`SliceVariant`] with the order and the accumulator format) and compiled in by the same
//! specialization constants of `shaders/features.glsl`; the unspecialized pipeline
//! ([`SliceCompositor::set_unspecialized`]) switches them at run time instead.
//!
//! - Compositing modes: emission–absorption, maximum, minimum, length-weighted average, additive
//!   and the first-hit isosurface, each keeping its per-pixel state in the accumulator between
//!   dispatches (see `shaders/slice.glsl`), so the image does not depend on K. The isosurface is
//!   searched slab by slab in ray order: a crossing between the midpoint samples of two
//!   consecutive segments is refined by bisection and shaded, as in the ray caster. Back to front
//!   supports emission–absorption, additive and the projections; the isosurface is refused, as
//!   are modes other than emission–absorption with the low-precision accumulators (they store
//!   data values and unbounded sums).
//! - Shading and gradient opacity classify each segment's midpoint sample.
//! - Clip planes and the crop box clip each pixel's `[t_enter, t_exit]` (camera inside
//!   included); the crop box also narrows the slabs traversed and the screen rectangle.
//! - Pre-integration: a full segment (between two consecutive planes) is looked up in the table
//!   with the scalars at its two plane crossings; partial segments (cut by the box, a clip plane
//!   or the crop box) use the midpoint rule. The table is built by the ray caster's
//!   [`PreintegrationBuilder`] for [`SlicePlan::segment_length`], the full-segment length of
//!   the central ray (of every ray, for orthographic views), so it is rebuilt when that length
//!   changes (object-aligned: with the view angle). Perspective rays have longer full segments
//!   off-centre; their entries are rescaled (optical depth exactly, colour by the ratio of
//!   opacities: exact for constant media, first order otherwise).

use std::collections::HashMap;
use std::sync::Arc;
use std::time::Instant;

use glam::DVec3;

use crate::error::{Error, Result};
use crate::render::output::RenderOutput;
use crate::render::params::{binding, feature_binding, render_params, spec, TransmittanceUpdate, WORKGROUP_SIZE};
use crate::render::plan::{ModeKind, RenderPlan};
use crate::render::preintegration::{PreintegrationBuilder, PreintegrationTable, TableKey};
use crate::render::resources::SceneResources;
use crate::render::target::RenderTarget;
use crate::scene::{Camera, CompositingMode, Projection, RenderSettings, Volume};
use crate::vk::image::format_features;
use crate::vk::raw as vk;
use crate::vk::{
    buffer_barrier, clear_color_image, fill_buffer, group_count, image_barrier, shaders, storage_barrier, Access,
    BindingKind, ComputePipeline, Descriptor, GpuContext, Image, ImageDesc, MemoryLocation, TimestampQueries,
};

/// How the volume is cut into slices.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum SliceGeometry {
    /// Planes perpendicular to the volume axis most parallel to the view direction, `r` per
    /// voxel layer (`r = 1`: the voxel-centre planes).
    ObjectAligned {
        /// Slices per voxel along the slicing axis, `1 ..=` [`MAX_SLICES_PER_VOXEL`].
        slices_per_voxel: u32,
    },
    /// Planes perpendicular to the camera's forward axis, [`RenderSettings::step`] apart.
    ViewAligned,
}

/// The order slices are composited in.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum SliceOrder {
    /// Nearest slice first (`C += T α c`); allows early termination.
    FrontToBack,
    /// Farthest slice first (`C ← α c + (1 − α) C`, the over operator with each new slice on top).
    BackToFront,
}

/// The format of the accumulation image.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum AccumulatorFormat {
    /// RGBA32F (colour, optical depth) plus an RGBA32F image for the Kahan compensations of the
    /// colour and of the optical depth: as precise as the ray caster.
    Rgba32F,
    /// RGBA16F (colour, transmittance), rounded to half precision at every slab write. Vulkan
    /// lets the device round these stores to nearest or toward zero; lavapipe truncates, which
    /// makes the drift several times worse than NUMERICS.md's round-to-nearest table.
    Rgba16F,
    /// RGBA8 UNORM (colour, transmittance), rounded to 8 bits at every slab write; colours are
    /// clamped to [0, 1].
    Rgba8,
}

impl AccumulatorFormat {
    /// The Vulkan format of the accumulation image.
    pub fn vk_format(self) -> vk::Format {
        match self {
            AccumulatorFormat::Rgba32F => vk::Format::R32G32B32A32_SFLOAT,
            AccumulatorFormat::Rgba16F => vk::Format::R16G16B16A16_SFLOAT,
            AccumulatorFormat::Rgba8 => vk::Format::R8G8B8A8_UNORM,
        }
    }
}

/// Largest accepted [`SliceGeometry::ObjectAligned`] refinement.
pub const MAX_SLICES_PER_VOXEL: u32 = 1024;

/// Most slices a traversal may have (as for ray steps: beyond ~2^24, f32 plane positions stop
/// being distinct).
pub const MAX_SLICES: u64 = 1 << 24;

/// Settings of the slice path, on top of [`RenderSettings`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct SliceSettings {
    /// Slice geometry.
    pub geometry: SliceGeometry,
    /// Compositing order.
    pub order: SliceOrder,
    /// Slices composited per dispatch (K): 1 is the literal per-slice algorithm, larger values
    /// keep each pixel's state in registers across K slices; [`SliceSettings::WHOLE_VOLUME`] (or
    /// any value at least the slice count) does the whole traversal in one dispatch.
    pub slices_per_dispatch: u32,
    /// Accumulation image format.
    pub accumulator: AccumulatorFormat,
}

impl SliceSettings {
    /// `slices_per_dispatch` for a single dispatch over all slices.
    pub const WHOLE_VOLUME: u32 = u32::MAX;

    /// Checks the fields.
    pub fn validate(&self) -> Result<()> {
        if self.slices_per_dispatch == 0 {
            return Err(Error::InvalidSettings("slices per dispatch must be at least 1".into()));
        }
        if let SliceGeometry::ObjectAligned { slices_per_voxel } = self.geometry {
            if !(1..=MAX_SLICES_PER_VOXEL).contains(&slices_per_voxel) {
                return Err(Error::InvalidSettings(format!(
                    "slices per voxel {slices_per_voxel} is not in [1, {MAX_SLICES_PER_VOXEL}]"
                )));
            }
        }
        Ok(())
    }
}

impl Default for SliceSettings {
    /// Object-aligned at the voxel-centre planes, front to back, 64 slices per dispatch (on
    /// lavapipe within ~10 % of a single dispatch, see LAVAPIPE.md), RGBA32F.
    fn default() -> Self {
        Self {
            geometry: SliceGeometry::ObjectAligned { slices_per_voxel: 1 },
            order: SliceOrder::FrontToBack,
            slices_per_dispatch: 64,
            accumulator: AccumulatorFormat::Rgba32F,
        }
    }
}

/// A half-open rectangle of pixels `[x0, x1) × [y0, y1)`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct PixelRect {
    /// First column.
    pub x0: u32,
    /// First row.
    pub y0: u32,
    /// One past the last column.
    pub x1: u32,
    /// One past the last row.
    pub y1: u32,
}

impl PixelRect {
    /// Width in pixels.
    pub fn width(&self) -> u32 {
        self.x1.saturating_sub(self.x0)
    }

    /// Height in pixels.
    pub fn height(&self) -> u32 {
        self.y1.saturating_sub(self.y0)
    }

    /// True when it holds no pixel.
    pub fn is_empty(&self) -> bool {
        self.width() == 0 || self.height() == 0
    }

    /// Number of pixels.
    pub fn pixel_count(&self) -> u64 {
        self.width() as u64 * self.height() as u64
    }

    /// True when `(x, y)` is inside.
    pub fn contains(&self, x: u32, y: u32) -> bool {
        (self.x0..self.x1).contains(&x) && (self.y0..self.y1).contains(&y)
    }
}

/// Where the slabs of one render are and what is dispatched: computed on the host, in f64.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SlicePlan {
    /// The slicing axis (0 = x) for object-aligned slices; `None` for view-aligned.
    pub axis: Option<usize>,
    /// A point on the first slab's near boundary plane (`u = 0`).
    pub plane_origin: DVec3,
    /// Unit normal of the planes.
    pub plane_normal: DVec3,
    /// Slab thickness along the normal, world units.
    pub thickness: f64,
    /// Slabs traversed (N): those that intersect the visible part of the box.
    pub slices: u32,
    /// Dispatches: `ceil(N / K)`.
    pub dispatches: u32,
    /// Length of a full segment (between two consecutive planes) along the central ray:
    /// `thickness / |normal · forward|`; along every ray for orthographic views. The
    /// pre-integration table is built for it.
    pub segment_length: f64,
    /// Pixels dispatched: the projected visible part of the box, clamped to the image.
    pub rect: PixelRect,
}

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

/// The pixels whose rays may hit the convex hull of `vertices`, with a one-pixel margin for the
/// shader's f32 rays. The whole image when a vertex is at (or behind) the eye of a perspective
/// camera, which happens only when the camera is inside the box or the box spans the eye plane
/// with `near = 0`.
fn screen_rect(
    vertices: &[DVec3],
    camera: &Camera,
    forward: DVec3,
    right: DVec3,
    up: DVec3,
    w: u32,
    h: u32,
) -> PixelRect {
    let full = PixelRect { x0: 0, y0: 0, x1: w, y1: h };
    if vertices.is_empty() {
        return PixelRect::default();
    }
    let (half_w, half_h) = camera.half_extents(w, h);
    let scale = vertices.iter().map(|v| (*v - camera.eye).length()).fold(0.0, f64::max);
    let (mut x_lo, mut x_hi, mut y_lo, mut y_hi) = (f64::INFINITY, f64::NEG_INFINITY, f64::INFINITY, f64::NEG_INFINITY);
    for &v in vertices {
        let d = v - camera.eye;
        let (nx, ny) = match camera.projection {
            Projection::Perspective { .. } => {
                let depth = d.dot(forward);
                if depth <= 1e-9 * scale {
                    return full;
                }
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
    // Only the part of the box inside the crop box can contribute (clip planes are left to the
    // shader). Object-aligned planes stay anchored at the volume's own voxel layers.
    let (visible_min, visible_max) = match &settings.crop_box {
        Some(crop) => (box_min.max(crop.min), box_max.min(crop.max)),
        None => (box_min, box_max),
    };
    let vertices_of = |lo: DVec3, hi: DVec3| {
        if lo.cmplt(hi).all() {
            visible_vertices(lo, hi, camera.eye, frame.forward, camera.near)
        } else {
            Vec::new()
        }
    };
    let whole = vertices_of(visible_min, visible_max);
    let vertices = match contributing {
        Some((lo, hi)) => vertices_of(visible_min.max(lo), visible_max.min(hi)),
        None => whole.clone(),
    };
    let diagonal = (box_max - box_min).length();
    let (axis, normal, thickness, origin, slices) = match slicing.geometry {
        SliceGeometry::ObjectAligned { slices_per_voxel } => {
            let axis = slice_axis(frame.forward);
            let layers = volume.dims()[axis] as u64 * slices_per_voxel as u64;
            if layers > MAX_SLICES {
                return Err(Error::InvalidSettings(format!(
                    "{layers} object-aligned slices along axis {axis}; at most {MAX_SLICES} are supported"
                )));
            }
            let h = volume.spacing()[axis] / slices_per_voxel as f64;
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
        screen_rect(&vertices, camera, frame.forward, frame.right, frame.up, width, height)
    };
    let dispatches = if rect.is_empty() { 0 } else { slices.div_ceil(slicing.slices_per_dispatch) };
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

/// The push constants of one dispatch (`SlicePushConstants` in `shaders/slice.glsl`; every member
/// a 16-byte vector, so `#[repr(C)]` matches std430).
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct SlicePushConstants {
    /// xyz: a point on slab boundary 0; w: slab thickness.
    pub plane_origin: [f32; 4],
    /// xyz: unit plane normal; w: the full-segment length the pre-integration table was built for.
    pub plane_normal: [f32; 4],
    /// First pixel (xy) and one past the last (zw) of the dispatched rectangle.
    pub rect: [u32; 4],
    /// x: first step of the dispatch; y: steps in it; z: steps in the traversal.
    pub steps: [u32; 4],
}

const _: () = assert!(std::mem::size_of::<SlicePushConstants>() == 64);
const _: () = assert!(std::mem::align_of::<SlicePushConstants>() == 4);

impl SlicePushConstants {
    /// The bytes of the block.
    pub fn as_bytes(&self) -> &[u8] {
        // SAFETY: repr(C), only 4-byte scalars and no padding (the size assert above), so every
        // byte is initialised.
        unsafe { std::slice::from_raw_parts(self as *const Self as *const u8, std::mem::size_of::<Self>()) }
    }
}

/// The slice path's render plan: the features a render uses, as a [`RenderPlan`] built by the
/// same rules as the ray caster's (so both paths compile in the same features), plus the
/// compositing order and the accumulator format. It chooses the entry point and its build
/// variant, the specialization constants and the resources; pipelines are cached by it. The
/// slice geometry is not part of it: both geometries run the same code with different planes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct SliceVariant {
    /// The features compiled in (jitter is refused; early termination is off back to front).
    pub plan: RenderPlan,
    /// Back-to-front compositing.
    pub back_to_front: bool,
    /// Accumulator format (selects the entry point).
    pub accumulator: AccumulatorFormat,
}

impl SliceVariant {
    /// The variant a render needs (not yet checked: see [`SliceVariant::check`]).
    pub fn for_render(
        resources: &SceneResources,
        camera: &Camera,
        settings: &RenderSettings,
        slicing: &SliceSettings,
    ) -> Self {
        let back_to_front = slicing.order == SliceOrder::BackToFront;
        let mut plan = RenderPlan::new(resources, camera, settings);
        // Back to front, the front of the ray is still unseen: nothing can terminate early.
        plan.early_termination &= !back_to_front;
        // Empty-space skipping is the ray caster's: slabs cover the whole box.
        plan.empty_space_skipping = false;
        plan.transmittance = TransmittanceUpdate::Compensated;
        Self { plan, back_to_front, accumulator: slicing.accumulator }
    }

    /// The same render with every feature compiled in and switched at run time.
    pub fn unspecialized(self) -> Self {
        Self { plan: self.plan.unspecialized(), ..self }
    }

    /// Refuses what the slice path cannot render, with the reason.
    pub fn check(&self) -> Result<()> {
        if self.plan.jitter {
            return Err(Error::InvalidSettings(
                "jitter is not supported by slice compositing (its planes are shared by all pixels)".into(),
            ));
        }
        let mode = self.plan.mode;
        if self.back_to_front && mode == ModeKind::Isosurface {
            return Err(Error::InvalidSettings(
                "the isosurface mode needs front-to-back slice compositing: its first hit is undefined \
                 while the slabs in front are unseen (back to front supports emission-absorption, \
                 additive, maximum, minimum and average)"
                    .into(),
            ));
        }
        if mode != ModeKind::EmissionAbsorption && self.accumulator != AccumulatorFormat::Rgba32F {
            return Err(Error::InvalidSettings(format!(
                "mode {mode:?} needs the RGBA32F slice accumulator (it stores data values and unbounded sums); \
                 {:?} is for the emission-absorption precision study",
                self.accumulator
            )));
        }
        Ok(())
    }

    /// True when the pipeline has the pre-integration table binding: pre-integrated plans and
    /// the unspecialized pipeline (which gets a 2 × 2 stand-in when the scene does not use it).
    pub fn table_binding(&self) -> bool {
        self.plan.preintegration.is_some() || self.plan.uber
    }

    /// True when the RGBA32F compensation image (colour and optical depth) is created and bound:
    /// the RGBA32F accumulator in emission-absorption (and the unspecialized pipeline, which has
    /// every mode); the other modes keep their whole state in the accumulator.
    pub fn compensation_image(&self) -> bool {
        self.accumulator == AccumulatorFormat::Rgba32F
            && (self.plan.mode == ModeKind::EmissionAbsorption || self.table_binding())
    }

    /// The entry point and build variant: the format qualifier of the accumulator, the table
    /// binding, the compensation image (all resource-interface changes).
    pub fn shader(&self) -> (&'static str, &'static [u8]) {
        match (self.accumulator, self.table_binding(), self.compensation_image()) {
            (AccumulatorFormat::Rgba32F, true, _) => shaders::SLICE_PREINTEGRATED_COMP,
            (AccumulatorFormat::Rgba32F, false, true) => shaders::SLICE_COMP,
            (AccumulatorFormat::Rgba32F, false, false) => shaders::SLICE_UNCOMPENSATED_COMP,
            (AccumulatorFormat::Rgba16F, true, _) => shaders::SLICE_RGBA16F_PREINTEGRATED_COMP,
            (AccumulatorFormat::Rgba16F, false, _) => shaders::SLICE_RGBA16F_COMP,
            (AccumulatorFormat::Rgba8, true, _) => shaders::SLICE_RGBA8_PREINTEGRATED_COMP,
            (AccumulatorFormat::Rgba8, false, _) => shaders::SLICE_RGBA8_COMP,
        }
    }

    /// `(constant id, value)` pairs: the ray caster's (the same features.glsl constants) and the
    /// order.
    pub fn specialization(&self) -> Vec<(u32, u32)> {
        let mut constants = self.plan.specialization();
        constants.push((spec::BACK_TO_FRONT, self.back_to_front as u32));
        constants
    }

    /// Features and whether each is on, in a fixed order: the render plan's, then the order.
    pub fn features(&self) -> Vec<(&'static str, bool)> {
        let mut features = self.plan.features();
        features.push(("back-to-front", self.back_to_front));
        features
    }

    /// Names of the features that are on.
    pub fn features_on(&self) -> Vec<&'static str> {
        self.features().into_iter().filter(|(_, on)| *on).map(|(n, _)| n).collect()
    }

    /// The resources this variant needs and their bytes: the render plan's, the accumulator and,
    /// where used, the compensation image.
    pub fn resources(&self, volume: &Volume, lut_resolution: u32, width: u32, height: u32) -> Vec<(String, u64)> {
        let pixels = width as u64 * height as u64;
        let mut list = self.plan.resources(volume, lut_resolution, width, height);
        let (name, bytes) = match self.accumulator {
            AccumulatorFormat::Rgba32F => ("RGBA32F", 16),
            AccumulatorFormat::Rgba16F => ("RGBA16F", 8),
            AccumulatorFormat::Rgba8 => ("RGBA8", 4),
        };
        list.push((format!("slice accumulator {width}x{height} {name}"), pixels * bytes));
        if self.compensation_image() {
            list.push((format!("colour and optical-depth compensation {width}x{height} RGBA32F"), pixels * 16));
        }
        list
    }

    /// A human-readable account of the variant, like [`RenderPlan::explain`] for the ray caster.
    pub fn explain(&self, volume: &Volume, lut_resolution: u32, width: u32, height: u32) -> String {
        super::plan::format_explanation(
            "plan (slice compositing):",
            &self.features(),
            self.shader().0,
            &self.specialization(),
            &self.resources(volume, lut_resolution, width, height),
        )
    }

    fn bindings(&self) -> Vec<(u32, BindingKind)> {
        let mut b = vec![
            (binding::VOLUME, BindingKind::SampledImage),
            (binding::TRANSFER_FUNCTION, BindingKind::SampledImage),
            (binding::RESULT, BindingKind::StorageImage),
            (binding::PARAMS, BindingKind::UniformBuffer),
            (binding::SAMPLE_COUNTS, BindingKind::StorageBuffer),
            (binding::ACCUMULATOR, BindingKind::StorageImage),
            (feature_binding::FEATURE_PARAMS, BindingKind::UniformBuffer),
        ];
        if self.table_binding() {
            b.push((feature_binding::PREINTEGRATION_TABLE, BindingKind::SampledImage));
        }
        if self.compensation_image() {
            b.push((binding::ACCUMULATOR_DEPTH, BindingKind::StorageImage));
        }
        b
    }
}

/// Checks that `format` can be a storage image (read and write) on this device.
pub fn check_accumulator_support(ctx: &GpuContext, format: AccumulatorFormat) -> Result<()> {
    let features = format_features(ctx, format.vk_format(), vk::ImageTiling::OPTIMAL);
    if !features.contains(vk::FormatFeatureFlags::STORAGE_IMAGE) {
        return Err(Error::Unsupported(format!(
            "slice accumulator {format:?} ({:?}): the device has no STORAGE_IMAGE support for this format \
             with optimal tiling; use AccumulatorFormat::Rgba32F",
            format.vk_format()
        )));
    }
    Ok(())
}

/// The accumulation image(s) of one image size and format.
struct Accumulators {
    width: u32,
    height: u32,
    format: AccumulatorFormat,
    color: Image,
    /// The colour and optical-depth compensation, created for the first variant that binds it.
    depth: Option<Image>,
}

impl Accumulators {
    /// Creates the images; the caller has checked [`check_accumulator_support`].
    fn new(ctx: &Arc<GpuContext>, width: u32, height: u32, format: AccumulatorFormat, depth: bool) -> Result<Self> {
        let desc = |format| ImageDesc {
            image_type: vk::ImageType::TYPE_2D,
            format,
            extent: vk::Extent3D { width, height, depth: 1 },
            usage: vk::ImageUsageFlags::STORAGE,
            tiling: vk::ImageTiling::OPTIMAL,
            location: MemoryLocation::Device,
        };
        let color = Image::new(ctx, desc(format.vk_format()), "slice accumulator")?;
        let depth = if depth {
            let format = vk::Format::R32G32B32A32_SFLOAT;
            Some(Image::new(ctx, desc(format), "slice colour and optical-depth compensation")?)
        } else {
            None
        };
        Ok(Self { width, height, format, color, depth })
    }

    /// True when these images serve a render of this size, format and need for compensation.
    fn fits(&self, width: u32, height: u32, format: AccumulatorFormat, depth: bool) -> bool {
        self.width == width && self.height == height && self.format == format && (self.depth.is_some() || !depth)
    }
}

/// The slice compositor: pipelines cached per [`SliceVariant`]; render target and accumulators
/// reused while the image size (and accumulator format) stays the same; the pre-integration
/// table built only for variants that use it, and rebuilt only when the transfer function, the
/// full-segment length or the resolution changes.
pub struct SliceCompositor {
    ctx: Arc<GpuContext>,
    pipelines: HashMap<SliceVariant, ComputePipeline>,
    target: Option<RenderTarget>,
    accumulators: Option<Accumulators>,
    timestamps: Option<TimestampQueries>,
    last_plan: Option<SlicePlan>,
    last_variant: Option<SliceVariant>,
    unspecialized: bool,
    preintegration: Option<PreintegrationBuilder>,
    table: Option<PreintegrationTable>,
}

impl SliceCompositor {
    /// Creates a compositor; pipelines are built on first use of each variant.
    pub fn new(ctx: &Arc<GpuContext>) -> Result<Self> {
        Ok(Self {
            ctx: ctx.clone(),
            pipelines: HashMap::new(),
            target: None,
            accumulators: None,
            timestamps: TimestampQueries::new(ctx, 2)?,
            last_plan: None,
            last_variant: None,
            unspecialized: false,
            preintegration: None,
            table: None,
        })
    }

    /// Renders with every feature compiled in and switched at run time (the plan benchmark's
    /// baseline) instead of a pipeline specialized to the variant. The order and the accumulator
    /// format stay compiled in: they are the algorithm, not features.
    pub fn set_unspecialized(&mut self, unspecialized: bool) {
        self.unspecialized = unspecialized;
    }

    /// Number of pipelines built so far.
    pub fn pipeline_count(&self) -> usize {
        self.pipelines.len()
    }

    /// Number of pre-integration tables built so far.
    pub fn preintegration_builds(&self) -> u64 {
        self.preintegration.as_ref().map_or(0, |b| b.builds)
    }

    /// The slab plan of the last successful render.
    pub fn last_plan(&self) -> Option<&SlicePlan> {
        self.last_plan.as_ref()
    }

    /// The variant (features) of the last successful render.
    pub fn last_variant(&self) -> Option<&SliceVariant> {
        self.last_variant.as_ref()
    }

    /// The variant this compositor would use for a render, checked.
    pub fn plan(
        &self,
        resources: &SceneResources,
        camera: &Camera,
        settings: &RenderSettings,
        slicing: &SliceSettings,
    ) -> Result<SliceVariant> {
        let mut variant = SliceVariant::for_render(resources, camera, settings, slicing);
        if self.unspecialized {
            variant = variant.unspecialized();
        }
        variant.check()?;
        Ok(variant)
    }

    /// Renders a `width × height` image by slice compositing.
    ///
    /// `settings.step` is the view-aligned slice spacing (object-aligned slices take theirs from
    /// the voxel spacing and `slicing`). Refused: jitter, since the planes are shared by all
    /// pixels; the isosurface back to front; modes other than emission-absorption with a
    /// low-precision accumulator (see [`SliceVariant::check`]).
    pub fn render(
        &mut self,
        resources: &SceneResources,
        camera: &Camera,
        settings: &RenderSettings,
        slicing: &SliceSettings,
        width: u32,
        height: u32,
    ) -> Result<RenderOutput> {
        let start = Instant::now();
        settings.validate(&resources.volume)?;
        let variant = self.plan(resources, camera, settings, slicing)?;
        let params = render_params(
            &resources.volume,
            &resources.transfer_function,
            resources.lut_resolution,
            camera,
            settings,
            width,
            height,
        )?;
        // Each dispatch runs one loop iteration per slice: on a driver that ends a shader's loops
        // after a number of iterations (lavapipe: 65535 in total), more slices per dispatch
        // would stop part-way, silently.
        let slicing = &match self.ctx.device_info().loop_iteration_limit() {
            Some(limit) => {
                SliceSettings { slices_per_dispatch: slicing.slices_per_dispatch.min((limit / 2) as u32), ..*slicing }
            }
            None => *slicing,
        };
        let plan = plan_slices_for(resources, camera, settings, slicing, width, height)?;
        check_accumulator_support(&self.ctx, slicing.accumulator)?;
        if !self.pipelines.contains_key(&variant) {
            let pipeline = ComputePipeline::new(
                &self.ctx,
                variant.shader(),
                &variant.bindings(),
                &variant.specialization(),
                std::mem::size_of::<SlicePushConstants>() as u32,
            )?;
            self.pipelines.insert(variant, pipeline);
        }
        if variant.table_binding() {
            let key = TableKey {
                resources_id: resources.id,
                step: plan.segment_length,
                resolution: variant.plan.preintegration.unwrap_or(2),
            };
            if self.preintegration.is_none() {
                self.preintegration = Some(PreintegrationBuilder::new(&self.ctx)?);
            }
            if let Some(builder) = self.preintegration.as_mut() {
                builder.table(&mut self.table, resources, key)?;
            }
        }
        if self.target.as_ref().is_none_or(|t| t.width != width || t.height != height) {
            self.target = None;
            self.target = Some(RenderTarget::new_clearable(&self.ctx, width, height)?);
        }
        let compensated = variant.compensation_image();
        if self.accumulators.as_ref().is_none_or(|a| !a.fits(width, height, slicing.accumulator, compensated)) {
            self.accumulators = None;
            self.accumulators = Some(Accumulators::new(&self.ctx, width, height, slicing.accumulator, compensated)?);
        }
        let missing = || Error::Unsupported("slice compositor resources".into());
        let target = self.target.as_mut().ok_or_else(missing)?;
        target.write_params(&params)?;
        target.write_features(&variant.plan.feature_params(
            &resources.volume,
            settings,
            resources.transfer_function.domain(),
        ))?;
        let target = &*target;
        let accumulators = self.accumulators.as_ref().ok_or_else(missing)?;
        let pipeline = self.pipelines.get(&variant).ok_or_else(missing)?;

        let sampler = |manual: bool| {
            if manual {
                resources.nearest_sampler.handle()
            } else {
                resources.linear_sampler.handle()
            }
        };
        let (volume_view, volume_sampler) = resources.volume_binding(&self.ctx, &variant.plan)?;
        let mut descriptors = vec![
            Descriptor::Sampled { binding: binding::VOLUME, view: volume_view, sampler: volume_sampler },
            Descriptor::Sampled {
                binding: binding::TRANSFER_FUNCTION,
                view: resources.transfer_function_image.view(),
                sampler: sampler(variant.plan.manual_tf_filter),
            },
            Descriptor::StorageImage { binding: binding::RESULT, view: target.result.image().view() },
            Descriptor::Uniform { binding: binding::PARAMS, buffer: target.params.handle() },
            Descriptor::Storage { binding: binding::SAMPLE_COUNTS, buffer: target.sample_counts.buffer().handle() },
            Descriptor::StorageImage { binding: binding::ACCUMULATOR, view: accumulators.color.view() },
            Descriptor::Uniform { binding: feature_binding::FEATURE_PARAMS, buffer: target.features.handle() },
        ];
        // The images the dispatches read and write (an unbound compensation image left from an
        // earlier render is not touched).
        let mut accumulator_images = vec![accumulators.color.handle()];
        if compensated {
            let depth = accumulators.depth.as_ref().ok_or_else(missing)?;
            descriptors.push(Descriptor::StorageImage { binding: binding::ACCUMULATOR_DEPTH, view: depth.view() });
            accumulator_images.push(depth.handle());
        }
        if variant.table_binding() {
            let table = self.table.as_ref().ok_or_else(|| Error::Unsupported("pre-integration table".into()))?;
            descriptors.push(Descriptor::Sampled {
                binding: feature_binding::PREINTEGRATION_TABLE,
                view: table.image.view(),
                sampler: resources.linear_sampler.handle(),
            });
        }
        pipeline.write_descriptors(&descriptors);

        let rect = plan.rect;
        let full = rect == PixelRect { x0: 0, y0: 0, x1: width, y1: height };
        // Pixels outside the rectangle are never dispatched: they get what a ray that misses
        // gives (the background; alpha 1 in additive mode, as in raycast.comp), 0 samples.
        let clear = !full || plan.dispatches == 0;
        let steps_per_dispatch = slicing.slices_per_dispatch.min(plan.slices.max(1));
        let origin = plan.plane_origin;
        let normal = plan.plane_normal;
        let mut push = SlicePushConstants {
            plane_origin: [origin.x as f32, origin.y as f32, origin.z as f32, plan.thickness as f32],
            plane_normal: [normal.x as f32, normal.y as f32, normal.z as f32, plan.segment_length as f32],
            rect: [rect.x0, rect.y0, rect.x1, rect.y1],
            steps: [0, 0, plan.slices, 0],
        };
        let groups = [group_count(rect.width(), WORKGROUP_SIZE[0]), group_count(rect.height(), WORKGROUP_SIZE[1]), 1];
        let background = settings.background;
        let miss_alpha = if variant.plan.mode == ModeKind::Additive { 1.0 } else { 0.0 };
        let counts = target.sample_counts.buffer().handle();
        let timestamps = self.timestamps.as_ref();
        self.ctx.submit_and_wait(|device, cmd| {
            target.result.record_prepare(
                device,
                cmd,
                if clear { Access::CLEAR_WRITE } else { Access::COMPUTE_STORAGE_WRITE },
            );
            for &image in &accumulator_images {
                // The previous contents are discarded: the first dispatch that reaches a pixel
                // starts its state without reading.
                image_barrier(
                    device,
                    cmd,
                    image,
                    vk::ImageLayout::UNDEFINED,
                    vk::ImageLayout::GENERAL,
                    Access::NONE,
                    Access::COMPUTE_STORAGE_READ_WRITE,
                );
            }
            if let Some(ts) = timestamps {
                ts.reset(device, cmd);
                ts.write(device, cmd, vk::PipelineStageFlags2::NONE, 0);
            }
            if clear {
                let bg = [background[0] as f32, background[1] as f32, background[2] as f32, miss_alpha];
                clear_color_image(device, cmd, target.result.image().handle(), vk::ImageLayout::GENERAL, bg);
                fill_buffer(device, cmd, counts, 0);
                if plan.dispatches > 0 {
                    image_barrier(
                        device,
                        cmd,
                        target.result.image().handle(),
                        vk::ImageLayout::GENERAL,
                        vk::ImageLayout::GENERAL,
                        Access::CLEAR_WRITE,
                        Access::COMPUTE_STORAGE_WRITE,
                    );
                    buffer_barrier(device, cmd, counts, Access::FILL_WRITE, Access::COMPUTE_STORAGE_READ_WRITE);
                }
            }
            for d in 0..plan.dispatches {
                if d > 0 {
                    // The next slab reads what this one wrote, and overwrites what it read.
                    storage_barrier(
                        device,
                        cmd,
                        &accumulator_images,
                        &[counts],
                        Access::COMPUTE_STORAGE_READ_WRITE,
                        Access::COMPUTE_STORAGE_READ_WRITE,
                    );
                }
                let first = d * steps_per_dispatch;
                push.steps[0] = first;
                push.steps[1] = steps_per_dispatch.min(plan.slices - first);
                pipeline.dispatch(device, cmd, groups, push.as_bytes());
            }
            if let Some(ts) = timestamps {
                ts.write(device, cmd, vk::PipelineStageFlags2::COMPUTE_SHADER, 1);
            }
            let dispatched = plan.dispatches > 0;
            target.result.record_copy_out(
                device,
                cmd,
                if dispatched { Access::COMPUTE_STORAGE_WRITE } else { Access::CLEAR_WRITE },
            );
            target.sample_counts.record_copy_out(
                device,
                cmd,
                if dispatched { Access::COMPUTE_STORAGE_WRITE } else { Access::FILL_WRITE },
            );
            Ok(())
        })?;
        let gpu_ns = timestamps.map(|ts| ts.elapsed_ns(0, 1)).transpose()?;
        let (pixels, samples) = target.read()?;
        self.last_plan = Some(plan);
        self.last_variant = Some(variant);
        Ok(RenderOutput {
            width,
            height,
            pixels,
            samples,
            gpu_ns,
            wall: start.elapsed(),
            readback: target.result.path(),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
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

    #[test]
    fn settings_are_checked() {
        let bad = SliceSettings { slices_per_dispatch: 0, ..SliceSettings::default() };
        assert!(bad.validate().is_err());
        let bad = SliceSettings { geometry: SliceGeometry::ObjectAligned { slices_per_voxel: 0 }, ..bad };
        assert!(bad.validate().is_err());
        assert!(SliceSettings::default().validate().is_ok());
    }
}
