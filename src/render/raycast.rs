//! Image-order ray casting: one compute invocation per pixel marches its ray.
//!
//! What is particular to this path: the build of raycast.comp a plan needs, its bindings, and
//! the refusal of rays longer than the driver's loop budget. Everything else (pipelines by plan,
//! tables, descriptors, timestamps, output) is the shared skeleton of
//! [`crate::render::Renderer`].

use crate::error::{Error, Result};
use crate::render::params::{binding, feature_binding, shared_bindings};
use crate::render::plan::{leap_iterations, max_ray_segments, RenderPlan, LOOP_ITERATION_BUDGET, MAX_RAY_UNROLL};
use crate::render::resources::SceneResources;
use crate::scene::RenderSettings;
use crate::vk::{shaders, BindingKind, GpuContext};

/// The build of raycast.comp a plan needs: optional resources change the shader's interface,
/// so they are build-time variants (the unspecialized pipeline has them all).
pub fn shader_for(plan: &RenderPlan) -> (&'static str, &'static [u8]) {
    let (table, skipping) = optional_bindings(plan);
    let name = format!(
        "raycast{}{}{}{}{}.comp",
        if table { "_preintegrated" } else { "" },
        if skipping { "_skipping" } else { "" },
        if plan.bricked() { "_bricked" } else { "" },
        if plan.bricked() && plan.streamed { "_streamed" } else { "" },
        plan.storage_volume.map_or("", |s| s.build_suffix())
    );
    // build.rs builds every combination (raycast.comp's variant lines; a unit test checks).
    shaders::by_name(&name).unwrap_or(shaders::RAYCAST_COMP)
}

/// Whether the pipeline binds the pre-integration table and the occupancy grid.
pub(crate) fn optional_bindings(plan: &RenderPlan) -> (bool, bool) {
    (plan.preintegration.is_some() || plan.uber, plan.empty_space_skipping || plan.uber)
}

/// Bindings of raycast.comp with the optional ones the build has.
pub(crate) fn bindings(plan: &RenderPlan, preintegrated: bool, skipping: bool) -> Vec<(u32, BindingKind)> {
    let (bricked, streamed) = (plan.bricked(), plan.streamed);
    let mut b = shared_bindings(preintegrated, bricked, plan.storage_volume.is_some(), false);
    if skipping {
        b.push((feature_binding::OCCUPANCY, BindingKind::SampledImage));
    }
    if bricked && streamed {
        b.push((binding::RAY_STATE, BindingKind::StorageBuffer));
    }
    b
}

/// Push constants of one dispatch of a streamed ray caster: one chunk of brick layers
/// (render/stream.rs). Mirrored by `RayChunkPushConstants` in raycast.comp; change both together.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RayChunkPushConstants {
    /// x, y: the chunk's low and high planes along its axis (world units).
    pub planes: [f32; 4],
    /// x: the axis; y: [`chunk_flags`]; z: the page-table layer of the chunk's residency.
    pub chunk: [u32; 4],
}

const _: () = assert!(std::mem::size_of::<RayChunkPushConstants>() == 32);
const _: () = assert!(std::mem::align_of::<RayChunkPushConstants>() == 4);

/// `RayChunkPushConstants::chunk[1]` and `SlicePushConstants::chunk[1]` (common.glsl `CHUNK_*`).
pub mod chunk_flags {
    /// The low plane is the volume's end: no segment lies before it.
    pub const LOW_OPEN: u32 = 1;
    /// The high plane is the volume's other end.
    pub const HIGH_OPEN: u32 = 2;
    /// The frame's first dispatch: every ray starts here.
    pub const FIRST: u32 = 4;
    /// The frame's last dispatch: every ray that is not done ends here.
    pub const LAST: u32 = 8;
    /// A slice dispatch that is a chunk (streamed view-aligned slabs; slice.glsl).
    pub const SLABS: u32 = 16;
}

impl RayChunkPushConstants {
    /// The bytes of the block.
    pub fn as_bytes(&self) -> &[u8] {
        // SAFETY: repr(C), only 4-byte scalars and no padding (the size assert above), so every
        // byte is initialised.
        unsafe { std::slice::from_raw_parts(self as *const Self as *const u8, std::mem::size_of::<Self>()) }
    }
}

/// Bytes per pixel of a streamed ray caster's state between dispatches (raycast.comp
/// `StoredRay`: four vec4 and a uvec4).
pub(crate) const STORED_RAY_BYTES: u64 = 80;

/// Refuses rays the device would cut short: on a driver with a loop-iteration limit
/// (lavapipe), a ray of more than `unroll ·` [`LOOP_ITERATION_BUDGET`] segments would stop
/// part-way without a word.
pub(crate) fn check_loop_budget(
    ctx: &GpuContext,
    resources: &SceneResources,
    settings: &RenderSettings,
    plan: &RenderPlan,
) -> Result<()> {
    let Some(limit) = ctx.device_info().loop_iteration_limit() else { return Ok(()) };
    let volume = &resources.volume;
    let segments = max_ray_segments(volume, settings);
    let leaps = leap_iterations(resources, plan.empty_space_skipping);
    let capacity = plan.unroll as u64 * LOOP_ITERATION_BUDGET.min(limit).saturating_sub(leaps);
    if segments > capacity {
        return Err(Error::TooLarge {
            what: "ray".into(),
            asked: format!("up to {segments} segments (step {:e})", settings.world_step(volume)),
            limit: format!(
                "{capacity} segments: this driver ends a shader's loops after {limit} iterations, and rays are \
                 unrolled at most {MAX_RAY_UNROLL} segments per iteration"
            ),
        });
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use crate::vk::shaders;

    #[test]
    fn every_interface_combination_of_the_compute_shaders_is_built() {
        // The names shader_for and SliceVariant::shader ask for.
        for table in ["", "_preintegrated"] {
            for skipping in ["", "_skipping"] {
                for bricked in ["", "_bricked", "_bricked_streamed"] {
                    for storage in ["", "_storage16", "_storage32f"] {
                        let name = format!("raycast{table}{skipping}{bricked}{storage}.comp");
                        assert!(shaders::by_name(&name).is_some(), "{name} is not built");
                    }
                }
                // Streaming is an axis of the bricked builds only.
                assert!(shaders::by_name(&format!("raycast{table}{skipping}_streamed.comp")).is_none());
            }
        }
        for (stem, interfaces) in [
            ("slice", &["", "_preintegrated", "_uncompensated"][..]),
            ("slice_rgba16f", &["", "_preintegrated"][..]),
            ("slice_rgba8", &["", "_preintegrated"][..]),
        ] {
            for interface in interfaces {
                for bricked in ["", "_bricked"] {
                    for skipping in ["", "_skipping"] {
                        for storage in ["", "_storage16", "_storage32f"] {
                            let name = format!("{stem}{interface}{bricked}{skipping}{storage}.comp");
                            assert!(shaders::by_name(&name).is_some(), "{name} is not built");
                        }
                    }
                }
            }
        }
    }
}
