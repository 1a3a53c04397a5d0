//! The method axis of a study: which rendering path renders a point, with that path's own
//! parameters, and the f64 replay of its discrete scheme where one exists.
//!
//! # Adding the slice path
//!
//! The object-order path (`render::slice::SliceCompositor`, with its `SliceSettings`: geometry,
//! slices per dispatch K, accumulator format, order) plugs in at the five places marked
//! `SLICE PATH`, four in this module and one in `plan.rs`:
//!
//! 1. a variant `Method::Slice(SliceSettings)`; the compiler then lists every `match` that
//!    needs an arm ([`Method::name`], [`Method::parameters`], [`Renderers::render`], [`replay`]);
//!    `parameters` fills the slice columns of [`PathParameters`] from the settings;
//! 2. a lazily created `SliceCompositor` in [`Renderers`];
//! 3. its arm in [`Renderers::render`];
//! 4. its arm in [`replay`] (`Ok(None)` until the reference has a slice replay);
//! 5. its sweeps in `plan::slice_sweeps` (slices per voxel, K, accumulator format).
//!
//! Nothing else in the study (timing, metrics, fronts, reports, plots) knows about paths:
//! points are grouped into polylines by `(method name, setting label)`.

use std::sync::Arc;

use serde::Serialize;

use crate::error::Result;
use crate::reference::{replay_raycast, TfMode};
use crate::render::{RayCaster, RenderOutput, SceneResources};
use crate::scene::{Camera, RenderSettings, TransferFunction, Volume};
use crate::vk::GpuContext;

/// A rendering path and its path-specific parameters (the parameters both paths share live in
/// [`RenderSettings`]).
#[derive(Debug, Clone, PartialEq)]
pub enum Method {
    /// Image-order ray casting ([`RayCaster`]): midpoint samples of segments `Δ` long,
    /// exponential opacity, compensated transmittance.
    Raycast,
    // SLICE PATH (1 of 5): `Slice(crate::render::slice::SliceSettings)`.
}

/// The path-specific columns of a study point; `None` where a path has no such parameter.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct PathParameters {
    /// Slice geometry ("object-aligned" or "view-aligned").
    pub slice_geometry: Option<String>,
    /// Object-aligned slices per voxel layer.
    pub slices_per_voxel: Option<f64>,
    /// Slices composited per dispatch (K).
    pub slices_per_dispatch: Option<u32>,
    /// Accumulator format ("rgba32f", "rgba16f", "rgba8").
    pub accumulator: Option<String>,
    /// Compositing order ("front-to-back", "back-to-front").
    pub order: Option<String>,
}

impl Method {
    /// The path's short name in reports: "raycast" (later "slice").
    pub fn name(&self) -> &'static str {
        match self {
            Method::Raycast => "raycast",
        }
    }

    /// The path-specific parameters, for the report's columns.
    pub fn parameters(&self) -> PathParameters {
        match self {
            Method::Raycast => PathParameters::default(),
        }
    }
}

/// The GPU renderers of every path, created on first use and kept across points (their
/// pipeline caches make warm runs warm).
pub struct Renderers {
    ctx: Arc<GpuContext>,
    raycaster: Option<RayCaster>,
    // SLICE PATH (2 of 5): `slice: Option<crate::render::slice::SliceCompositor>`.
}

impl Renderers {
    /// Renderers on `ctx`; nothing is created yet.
    pub fn new(ctx: &Arc<GpuContext>) -> Self {
        Self { ctx: ctx.clone(), raycaster: None }
    }

    /// Renders one `width × height` image of `resources` with `method`.
    pub fn render(
        &mut self,
        method: &Method,
        resources: &SceneResources,
        camera: &Camera,
        settings: &RenderSettings,
        width: u32,
        height: u32,
    ) -> Result<RenderOutput> {
        // SLICE PATH (3 of 5): `Method::Slice(slice) => compositor.render(resources, camera,
        // settings, slice, width, height)`, the compositor created like the ray caster.
        match method {
            Method::Raycast => {
                let caster = match &mut self.raycaster {
                    Some(c) => c,
                    slot => slot.insert(RayCaster::new(&self.ctx)?),
                };
                caster.render(resources, camera, settings, width, height)
            }
        }
    }
}

/// The f64 replay of `method`'s discrete scheme (same sample positions, same opacity formula,
/// the transfer function read as `tf_mode` says), premultiplied RGBA per pixel; `None` for a
/// path without a replay.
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
    // SLICE PATH (4 of 5): `Method::Slice(_) => Ok(None)` until the reference has a slice
    // replay (the slab positions of `plan_slices`, the same opacity formula).
    match method {
        Method::Raycast => replay_raycast(volume, tf, camera, width, height, settings, tf_mode).map(Some),
    }
}
