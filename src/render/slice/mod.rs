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
//! - [`SliceGeometry::ObjectAlignedAtStep`]: the same normal, the thickness `step · |cos θ|` for
//!   the angle θ between forward and the axis, so the forward ray crosses one slab per ray step.
//! - [`SliceGeometry::ViewAligned`]: the normal is the camera's forward axis (for perspective,
//!   planes of constant depth along forward), the thickness is [`crate::scene::RenderSettings::step`], and the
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
//! The features of [`crate::scene::RenderSettings`] are chosen by the ray caster's [`crate::render::RenderPlan`] (wrapped in a
//! [`SliceVariant`] with the order and the accumulator format) and compiled in by the same
//! specialization constants of `shaders/features.glsl`; the unspecialized pipeline
//! ([`crate::render::Renderer::set_unspecialized`]) switches them at run time instead.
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
//!   [`crate::render::preintegration::PreintegrationBuilder`] for [`SlicePlan::segment_length`], the full-segment length of
//!   the central ray (of every ray, for orthographic views), so it is rebuilt when that length
//!   changes (object-aligned: with the view angle). Perspective rays have longer full segments
//!   off-centre; their entries are rescaled (optical depth exactly, colour by the ratio of
//!   opacities: exact for constant media, first order otherwise).

//!
//! # Modules
//!
//! [`plan`] places the slabs and the screen rectangle (pure f64 geometry, unit-tested without a
//! GPU); [`variant`] chooses the pipeline (features, order, accumulator) and its resources;
//! the recording of the K-slab dispatches is the slice pass of [`crate::render::Renderer`].

pub mod plan;
pub mod variant;

use glam::DVec3;

use crate::error::{Error, Result};
use crate::vk::raw as vk;

pub use plan::{plan_slices, plan_slices_for, slice_axis};
pub use variant::{check_accumulator_support, SlicePushConstants, SliceVariant};

/// How the volume is cut into slices.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum SliceGeometry {
    /// Planes perpendicular to the volume axis most parallel to the view direction, `r` per
    /// voxel layer (`r = 1`: the voxel-centre planes).
    ObjectAligned {
        /// Slices per voxel along the slicing axis, `1 ..=` [`MAX_SLICES_PER_VOXEL`].
        slices_per_voxel: u32,
    },
    /// Planes perpendicular to the same volume axis as [`SliceGeometry::ObjectAligned`], spaced so
    /// that the camera's forward ray crosses one slab per [`crate::scene::RenderSettings::step`]:
    /// thickness `step · |forward · axis|`. The segments along the rays then have the ray caster's
    /// length (exactly on the forward ray, within the field of view's spread elsewhere), whatever
    /// the view's angle to the axis and the voxels' spacing along it; whole slices per voxel give
    /// segments `1 / |cos θ|` times the layer's thickness, so anisotropic or oblique cases need
    /// more of them for the same error.
    ObjectAlignedAtStep,
    /// Planes perpendicular to the camera's forward axis, [`crate::scene::RenderSettings::step`] apart.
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

/// Most slab dispatches one frame may record. A frame holds every dispatch on the host until it
/// is recorded (its pass name and push constants, about 650 B each) and records each as push
/// constants, a dispatch and a barrier in one command buffer (a few hundred bytes more in the
/// driver's command stream), so 11 M dispatches abort out of memory. The largest plan at the
/// default K is [`MAX_SLICES`] / [`SliceSettings::DEFAULT_SLICES_PER_DISPATCH`] = 16 384
/// dispatches; 2^18, 16 times that, is still a few hundred MB of host memory at most, and with
/// a barrier draining the GPU between consecutive dispatches already seconds per frame. Beyond
/// it the fix is a larger K, not more memory.
pub const MAX_SLAB_DISPATCHES: u64 = 1 << 18;

/// Refuses a plan of more than [`MAX_SLAB_DISPATCHES`] dispatches, before any is built.
/// `streamed_k`: the K a streamed frame uses after halving the scene's for the atlas's
/// capacity, where that is what the count follows (the scene's own K is then not the cause).
pub(crate) fn check_dispatch_count(
    dispatches: u64,
    slices: u64,
    slices_per_dispatch: u32,
    streamed_k: Option<u32>,
) -> Result<()> {
    if dispatches <= MAX_SLAB_DISPATCHES {
        return Ok(());
    }
    let k = match streamed_k {
        Some(k) => format!(
            "slices_per_dispatch {slices_per_dispatch}, halved to {k} so that a dispatch's bricks fit the \
             streaming atlas; a larger memory budget or larger bricks keep more of it"
        ),
        None => format!("slices_per_dispatch {slices_per_dispatch}; raise it (or \"all\")"),
    };
    Err(Error::InvalidSettings(format!(
        "{dispatches} slab dispatches ({slices} slices, {k}); at most {MAX_SLAB_DISPATCHES} are supported, \
         or take fewer slices (a larger step, or fewer slices_per_voxel)"
    )))
}

/// Settings of the slice path, on top of [`crate::scene::RenderSettings`].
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

    /// The default K. Every dispatch re-runs each pixel's set-up (its ray, the box, its slab
    /// range) and moves its state through the accumulator images, and on lavapipe ends in a wait
    /// for the slower of its two threads. On the shared peer volumes at 512², K = 1024 took
    /// 0.67–1.01 (median 0.80) of the time of K = 64 (the earlier default) at 1 and 4 slices per
    /// voxel in two rounds, K = 256 0.72–1.02, one dispatch for everything about the same as 1024
    /// (docs/performance.md, technique 6). The image does not depend on K.
    pub const DEFAULT_SLICES_PER_DISPATCH: u32 = 1024;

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
    /// Object-aligned at the voxel-centre planes, front to back, [`Self::DEFAULT_SLICES_PER_DISPATCH`]
    /// slices per dispatch, RGBA32F.
    fn default() -> Self {
        Self {
            geometry: SliceGeometry::ObjectAligned { slices_per_voxel: 1 },
            order: SliceOrder::FrontToBack,
            slices_per_dispatch: Self::DEFAULT_SLICES_PER_DISPATCH,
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
    /// Every pixel of a `width × height` image.
    pub fn whole(width: u32, height: u32) -> Self {
        Self { x0: 0, y0: 0, x1: width, y1: height }
    }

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

    /// The pixels of a `width × height` image outside this rectangle, as up to four disjoint
    /// rectangles: the rows above and below it at full width, and the columns left and right of
    /// it in its rows. With this rectangle (clamped to the image) they cover the image once.
    pub fn outside(&self, width: u32, height: u32) -> Vec<PixelRect> {
        let (x0, y0) = (self.x0.min(width), self.y0.min(height));
        let (x1, y1) = (self.x1.clamp(x0, width), self.y1.clamp(y0, height));
        let (x0, x1, y0, y1) = if x0 == x1 || y0 == y1 { (0, 0, 0, 0) } else { (x0, x1, y0, y1) };
        [
            PixelRect { x0: 0, y0: 0, x1: width, y1: y0 },
            PixelRect { x0: 0, y0: y1, x1: width, y1: height },
            PixelRect { x0: 0, y0, x1: x0, y1 },
            PixelRect { x0: x1, y0, x1: width, y1 },
        ]
        .into_iter()
        .filter(|r| !r.is_empty())
        .collect()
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

#[cfg(test)]
mod tests {
    use super::PixelRect;

    /// The rectangle and the pixels outside it cover every pixel of the image exactly once,
    /// for rectangles inside, touching the edges, reaching past them, empty and whole.
    #[test]
    fn a_rectangle_and_its_outside_cover_the_image_once() {
        let (w, h) = (13, 9);
        let rects = [
            PixelRect { x0: 3, y0: 2, x1: 8, y1: 6 },
            PixelRect { x0: 0, y0: 0, x1: 5, y1: 9 },
            PixelRect { x0: 10, y0: 4, x1: 20, y1: 30 },
            PixelRect { x0: 4, y0: 4, x1: 4, y1: 8 },
            PixelRect { x0: 20, y0: 0, x1: 30, y1: 9 },
            PixelRect::whole(w, h),
        ];
        for rect in rects {
            let outside = rect.outside(w, h);
            assert!(outside.len() <= 4, "{rect:?}: {outside:?}");
            for y in 0..h {
                for x in 0..w {
                    let covers = outside.iter().filter(|r| r.contains(x, y)).count() + rect.contains(x, y) as usize;
                    assert_eq!(covers, 1, "{rect:?}: pixel ({x}, {y}) covered {covers} times by {outside:?}");
                }
            }
            assert!(outside.iter().all(|r| r.x1 <= w && r.y1 <= h && !r.is_empty()), "{outside:?}");
        }
        assert!(PixelRect::whole(w, h).outside(w, h).is_empty());
    }
}
