//! The method axis of a study: which rendering path renders a point, with that path's own
//! parameters, and the f64 replay of its discrete scheme where one exists.
//!
//! Two paths, the renderer's [`RenderPath`]: ray casting (image order) and slices (object order,
//! with its [`SliceSettings`]: geometry, slices per dispatch K, accumulator format, order), both
//! rendered by one [`crate::render::Renderer`]. Nothing else in the study (timing, metrics, fronts, reports,
//! plots) knows about paths: points are grouped into polylines by `(method name, setting
//! label)`.
//!
//! Replays: the ray caster's scheme is replayed in f64 by [`replay_raycast`], except with
//! pre-integration, which the replay does not model; the slice path has no replay yet
//! ([`replay`] returns `None` for it, and its points carry no discretization/f32 split).

use serde::{Serialize, Serializer};

use crate::error::Result;
use crate::reference::{replay_raycast, TfMode};
use crate::render::{AccumulatorFormat, RenderPath, SliceGeometry, SliceOrder, SliceSettings};
use crate::scene::{Camera, RenderSettings, TransferFunction, Volume};

/// A study point's rendering path with its path-specific parameters: the renderer's own
/// [`RenderPath`] (the parameters both paths share live in [`RenderSettings`]).
///
/// - [`RenderPath::RayCast`]: midpoint samples of segments `Δ` long, exponential opacity,
///   compensated transmittance (or the pre-integrated table when
///   [`RenderSettings::preintegration`] is set).
/// - [`RenderPath::Slices`]: one midpoint sample per slab and pixel, slabs composited K per
///   dispatch into an accumulator of the given format.
pub type Method = RenderPath;

/// The path-specific columns of a study point; `None` where a path has no such parameter.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct PathParameters {
    /// Slice geometry ("object-aligned" or "view-aligned").
    pub slice_geometry: Option<String>,
    /// Object-aligned slices per voxel layer.
    pub slices_per_voxel: Option<f64>,
    /// Slices composited per dispatch (K); [`SliceSettings::WHOLE_VOLUME`] is written `"all"`.
    #[serde(serialize_with = "serialize_k")]
    pub slices_per_dispatch: Option<u32>,
    /// Accumulator format ("rgba32f", "rgba16f", "rgba8").
    pub accumulator: Option<String>,
    /// Compositing order ("front-to-back", "back-to-front").
    pub order: Option<String>,
    /// Slabs the render traversed (from its [`crate::render::SlicePlan`]).
    pub slices: Option<u32>,
    /// Dispatches the render recorded (`ceil(slices / K)`).
    pub dispatches: Option<u32>,
    /// Pre-integration table entries per axis (ray caster; `None`: off).
    pub preintegration: Option<u32>,
}

fn serialize_k<S: Serializer>(k: &Option<u32>, s: S) -> std::result::Result<S::Ok, S::Error> {
    match k {
        Some(SliceSettings::WHOLE_VOLUME) => s.serialize_str("all"),
        Some(k) => s.serialize_u32(*k),
        None => s.serialize_none(),
    }
}

/// K as text: the number, or "all" for [`SliceSettings::WHOLE_VOLUME`].
pub fn k_label(k: u32) -> String {
    if k == SliceSettings::WHOLE_VOLUME {
        "all".into()
    } else {
        k.to_string()
    }
}

/// "rgba32f", "rgba16f" or "rgba8" (the scene-file spelling).
pub fn accumulator_name(format: AccumulatorFormat) -> &'static str {
    match format {
        AccumulatorFormat::Rgba32F => "rgba32f",
        AccumulatorFormat::Rgba16F => "rgba16f",
        AccumulatorFormat::Rgba8 => "rgba8",
    }
}

/// "front-to-back" or "back-to-front".
pub fn order_name(order: SliceOrder) -> &'static str {
    match order {
        SliceOrder::FrontToBack => "front-to-back",
        SliceOrder::BackToFront => "back-to-front",
    }
}

/// "object-aligned", "object-step" (the scene file's name for it) or "view-aligned".
pub fn geometry_name(geometry: SliceGeometry) -> &'static str {
    match geometry {
        SliceGeometry::ObjectAligned { .. } => "object-aligned",
        SliceGeometry::ObjectAlignedAtStep => "object-step",
        SliceGeometry::ViewAligned => "view-aligned",
    }
}

/// The path-specific parameters of study points.
pub trait MethodParameters {
    /// The path-specific parameters, for the report's columns (the slab and dispatch counts
    /// are filled in after rendering, from the plan).
    fn parameters(&self, settings: &RenderSettings) -> PathParameters;
}

impl MethodParameters for RenderPath {
    fn parameters(&self, settings: &RenderSettings) -> PathParameters {
        match self {
            RenderPath::RayCast => {
                PathParameters { preintegration: settings.preintegration.map(|p| p.resolution), ..Default::default() }
            }
            RenderPath::Slices(s) => PathParameters {
                slice_geometry: Some(geometry_name(s.geometry).into()),
                slices_per_voxel: match s.geometry {
                    SliceGeometry::ObjectAligned { slices_per_voxel } => Some(slices_per_voxel as f64),
                    SliceGeometry::ObjectAlignedAtStep | SliceGeometry::ViewAligned => None,
                },
                slices_per_dispatch: Some(s.slices_per_dispatch),
                accumulator: Some(accumulator_name(s.accumulator).into()),
                order: Some(order_name(s.order).into()),
                ..Default::default()
            },
        }
    }
}

/// The f64 replay of `method`'s discrete scheme (same sample positions, same opacity formula,
/// the transfer function read as `tf_mode` says), premultiplied RGBA per pixel; `None` for a
/// scheme without a replay: the slice path, and the ray caster with pre-integration.
#[allow(clippy::too_many_arguments)]
pub fn replay(
    method: &Method,
    volume: &Volume,
    tf: &TransferFunction,
    camera: &Camera,
    settings: &RenderSettings,
    width: u32,
    height: u32,
    tf_mode: TfMode,
) -> Result<Option<Vec<[f64; 4]>>> {
    match method {
        RenderPath::RayCast if settings.preintegration.is_some() => Ok(None),
        RenderPath::RayCast => replay_raycast(volume, tf, camera, width, height, settings, tf_mode).map(Some),
        RenderPath::Slices(_) => Ok(None),
    }
}
