//! The rendering paths, above the Vulkan layer: they speak in images, buffers, pipelines and
//! barriers, and share the uploaded volume and transfer function ([`SceneResources`]). One
//! [`Renderer`] runs both, with the path ([`RenderPath`]) as a value.

pub mod bricks;
pub mod empty_space;
pub mod output;
pub mod params;
pub mod plan;
pub mod preintegration;
pub mod raycast;
pub mod renderer;
pub mod resources;
pub mod slice;
pub mod step_rule;
pub(crate) mod stream;
pub mod target;
pub mod trace;

pub use output::{image_difference, RenderOutput};
pub use plan::{RenderPlan, StorageVolume};
pub use renderer::{Frame, FramePlan, FrameStats, RenderPath, Renderer};
pub use resources::SceneResources;
pub use slice::{AccumulatorFormat, SliceGeometry, SliceOrder, SlicePlan, SliceSettings, SliceVariant};
pub use step_rule::{
    choose_step, FilterChoice, FilterTrial, StepChoice, StepRule, StepRung, FILTER_MARGIN, FILTER_TIMING_ROUNDS,
    MAX_REFINEMENTS, REFINEMENTS,
};
pub use trace::{FrameTrace, PassTiming};
