//! The rendering paths, above the Vulkan layer: they speak in images, buffers, pipelines and
//! barriers, and share the uploaded volume and transfer function ([`SceneResources`]).

pub mod empty_space;
pub mod output;
pub mod params;
pub mod plan;
pub mod preintegration;
pub mod raycast;
pub mod resources;
pub mod slice;
pub mod target;

pub use output::{image_difference, RenderOutput};
pub use plan::RenderPlan;
pub use raycast::RayCaster;
pub use resources::SceneResources;
pub use slice::{
    AccumulatorFormat, SliceCompositor, SliceGeometry, SliceOrder, SlicePlan, SliceSettings, SliceVariant,
};
