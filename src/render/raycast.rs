//! Image-order ray casting: one compute invocation per pixel marches its ray.
//!
//! What is particular to this path: the build of raycast.comp a plan needs, its bindings, and
//! the refusal of rays longer than the driver's loop budget. Everything else (pipelines by plan,
//! tables, descriptors, timestamps, output) is the shared skeleton of
//! [`crate::render::Renderer`].

use crate::error::{Error, Result};
use crate::render::params::{feature_binding, shared_bindings};
use crate::render::plan::{leap_iterations, max_ray_segments, RenderPlan, LOOP_ITERATION_BUDGET, MAX_RAY_UNROLL};
use crate::render::resources::SceneResources;
use crate::scene::RenderSettings;
use crate::vk::{shaders, BindingKind, GpuContext};

/// The build of raycast.comp a plan needs: optional resources change the shader's interface,
/// so they are build-time variants (the unspecialized pipeline has them all).
pub fn shader_for(plan: &RenderPlan) -> (&'static str, &'static [u8]) {
    let (table, skipping) = optional_bindings(plan);
    let name = format!(
        "raycast{}{}{}.comp",
        if table { "_preintegrated" } else { "" },
        if skipping { "_skipping" } else { "" },
        if plan.bricked() { "_bricked" } else { "" }
    );
    // build.rs builds every combination (raycast.comp's variant lines; a unit test checks).
    shaders::by_name(&name).unwrap_or(shaders::RAYCAST_COMP)
}

/// Whether the pipeline binds the pre-integration table and the occupancy grid.
pub(crate) fn optional_bindings(plan: &RenderPlan) -> (bool, bool) {
    (plan.preintegration.is_some() || plan.uber, plan.empty_space_skipping || plan.uber)
}

/// Bindings of raycast.comp with the optional ones the build has.
pub(crate) fn bindings(preintegrated: bool, skipping: bool, bricked: bool) -> Vec<(u32, BindingKind)> {
    let mut b = shared_bindings(preintegrated, bricked);
    if skipping {
        b.push((feature_binding::OCCUPANCY, BindingKind::SampledImage));
    }
    b
}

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
                for bricked in ["", "_bricked"] {
                    let name = format!("raycast{table}{skipping}{bricked}.comp");
                    assert!(shaders::by_name(&name).is_some(), "{name} is not built");
                }
            }
        }
        for (stem, interfaces) in [
            ("slice", &["", "_preintegrated", "_uncompensated"][..]),
            ("slice_rgba16f", &["", "_preintegrated"][..]),
            ("slice_rgba8", &["", "_preintegrated"][..]),
        ] {
            for interface in interfaces {
                for bricked in ["", "_bricked"] {
                    let name = format!("{stem}{interface}{bricked}.comp");
                    assert!(shaders::by_name(&name).is_some(), "{name} is not built");
                }
            }
        }
    }
}
