//! Image-order ray casting: one compute invocation per pixel marches its ray.

use std::collections::HashMap;
use std::sync::Arc;
use std::time::Instant;

use crate::error::{Error, Result};
use crate::render::output::RenderOutput;
use crate::render::params::{binding, feature_binding, render_params, TransmittanceUpdate, WORKGROUP_SIZE};
use crate::render::plan::{leap_iterations, max_ray_segments, RenderPlan, LOOP_ITERATION_BUDGET, MAX_RAY_UNROLL};
use crate::render::preintegration::{PreintegrationBuilder, PreintegrationTable, TableKey};
use crate::render::resources::SceneResources;
use crate::render::target::RenderTarget;
use crate::scene::{Camera, RenderSettings};
use crate::vk::raw as vk;
use crate::vk::{group_count, shaders, Access, BindingKind, ComputePipeline, Descriptor, GpuContext, TimestampQueries};

/// The build of raycast.comp a plan needs: optional resources change the shader's interface,
/// so they are build-time variants (the unspecialized pipeline has them all).
pub fn shader_for(plan: &RenderPlan) -> (&'static str, &'static [u8]) {
    let (table, skipping) = optional_bindings(plan);
    match (table, skipping) {
        (false, false) => shaders::RAYCAST_COMP,
        (true, false) => shaders::RAYCAST_PREINTEGRATED_COMP,
        (false, true) => shaders::RAYCAST_SKIPPING_COMP,
        (true, true) => shaders::RAYCAST_PREINTEGRATED_SKIPPING_COMP,
    }
}

/// Whether the pipeline binds the pre-integration table and the occupancy grid.
fn optional_bindings(plan: &RenderPlan) -> (bool, bool) {
    (plan.preintegration.is_some() || plan.uber, plan.empty_space_skipping || plan.uber)
}

/// Bindings of raycast.comp with the optional ones the build has.
fn bindings(preintegrated: bool, skipping: bool) -> Vec<(u32, BindingKind)> {
    let mut b = vec![
        (binding::VOLUME, BindingKind::SampledImage),
        (binding::TRANSFER_FUNCTION, BindingKind::SampledImage),
        (binding::RESULT, BindingKind::StorageImage),
        (binding::PARAMS, BindingKind::UniformBuffer),
        (binding::SAMPLE_COUNTS, BindingKind::StorageBuffer),
        (feature_binding::FEATURE_PARAMS, BindingKind::UniformBuffer),
    ];
    if preintegrated {
        b.push((feature_binding::PREINTEGRATION_TABLE, BindingKind::SampledImage));
    }
    if skipping {
        b.push((feature_binding::OCCUPANCY, BindingKind::SampledImage));
    }
    b
}

/// Refuses rays the device would cut short: on a driver with a loop-iteration limit
/// (lavapipe), a ray of more than `unroll ·` [`LOOP_ITERATION_BUDGET`] segments would stop
/// part-way without a word.
fn check_loop_budget(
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

/// The ray caster: pipelines cached per plan, a render target reused while the image size
/// stays the same, and the pre-integration table (built only for plans that use it).
pub struct RayCaster {
    ctx: Arc<GpuContext>,
    pipelines: HashMap<RenderPlan, ComputePipeline>,
    target: Option<RenderTarget>,
    timestamps: Option<TimestampQueries>,
    transmittance: TransmittanceUpdate,
    unspecialized: bool,
    preintegration: Option<PreintegrationBuilder>,
    table: Option<PreintegrationTable>,
    /// The occupancy grid on the GPU and the `SceneResources::id` it was made for.
    occupancy: Option<(u64, crate::vk::Image)>,
}

impl RayCaster {
    /// Creates a ray caster; pipelines are built on first use of each plan.
    pub fn new(ctx: &Arc<GpuContext>) -> Result<Self> {
        Ok(Self {
            ctx: ctx.clone(),
            pipelines: HashMap::new(),
            target: None,
            timestamps: TimestampQueries::new(ctx, 2)?,
            transmittance: TransmittanceUpdate::Compensated,
            unspecialized: false,
            preintegration: None,
            table: None,
            occupancy: None,
        })
    }

    /// Chooses the transmittance update (the default, compensated, is the only one to render
    /// with; the product is for demonstrating its error).
    pub fn set_transmittance_update(&mut self, update: TransmittanceUpdate) {
        self.transmittance = update;
    }

    /// Renders with every feature compiled in and switched at run time (the plan benchmark's
    /// baseline) instead of a pipeline specialized to the plan.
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

    /// The plan this caster would use for a render.
    pub fn plan(&self, resources: &SceneResources, camera: &Camera, settings: &RenderSettings) -> RenderPlan {
        let mut plan = RenderPlan::new(resources, camera, settings);
        plan.transmittance = self.transmittance;
        if self.unspecialized {
            plan = plan.unspecialized();
        }
        plan
    }

    /// Renders a `width × height` image.
    pub fn render(
        &mut self,
        resources: &SceneResources,
        camera: &Camera,
        settings: &RenderSettings,
        width: u32,
        height: u32,
    ) -> Result<RenderOutput> {
        let start = Instant::now();
        settings.validate(&resources.volume)?;
        let params = render_params(
            &resources.volume,
            &resources.transfer_function,
            resources.lut_resolution,
            camera,
            settings,
            width,
            height,
        )?;
        let plan = self.plan(resources, camera, settings);
        check_loop_budget(&self.ctx, resources, settings, &plan)?;
        // The unspecialized pipeline always has the optional bindings; it gets a 2×2 table
        // when the scene does not pre-integrate.
        let (table_binding, occupancy_binding) = optional_bindings(&plan);
        if !self.pipelines.contains_key(&plan) {
            let pipeline = ComputePipeline::new(
                &self.ctx,
                shader_for(&plan),
                &bindings(table_binding, occupancy_binding),
                &plan.specialization(),
                0,
            )?;
            self.pipelines.insert(plan, pipeline);
        }
        if occupancy_binding && self.occupancy.as_ref().is_none_or(|(id, _)| *id != resources.id) {
            self.occupancy = None;
            let grid = resources.brick_grid();
            let (image, _) = crate::vk::transfer::create_sampled_image(
                &self.ctx,
                vk::ImageType::TYPE_3D,
                vk::Format::R8_UINT,
                vk::Extent3D { width: grid.dims[0], height: grid.dims[1], depth: grid.dims[2] },
                vk::FormatFeatureFlags::empty(),
                &grid.codes,
                "brick distance map",
            )?;
            self.occupancy = Some((resources.id, image));
        }
        if table_binding {
            let key = TableKey {
                resources_id: resources.id,
                step: settings.world_step(&resources.volume),
                resolution: plan.preintegration.unwrap_or(2),
            };
            if self.preintegration.is_none() {
                self.preintegration = Some(PreintegrationBuilder::new(&self.ctx)?);
            }
            if let Some(builder) = self.preintegration.as_mut() {
                builder.table(&mut self.table, resources, key)?;
            }
        }
        let target = RenderTarget::reuse_or_create(&self.ctx, &mut self.target, width, height)?;
        target.write_params(&params)?;
        target.write_features(&plan.feature_params(
            &resources.volume,
            settings,
            resources.transfer_function.domain(),
        ))?;
        let pipeline = self.pipelines.get(&plan).ok_or_else(|| Error::Unsupported("pipeline cache".into()))?;
        let (volume_view, volume_sampler) = resources.volume_binding(&self.ctx, &plan)?;
        let tf_sampler =
            if plan.manual_tf_filter { resources.nearest_sampler.handle() } else { resources.linear_sampler.handle() };
        let mut descriptors = vec![
            Descriptor::Sampled { binding: binding::VOLUME, view: volume_view, sampler: volume_sampler },
            Descriptor::Sampled {
                binding: binding::TRANSFER_FUNCTION,
                view: resources.transfer_function_image.view(),
                sampler: tf_sampler,
            },
            Descriptor::StorageImage { binding: binding::RESULT, view: target.result.image().view() },
            Descriptor::Uniform { binding: binding::PARAMS, buffer: target.params.handle() },
            Descriptor::Storage { binding: binding::SAMPLE_COUNTS, buffer: target.sample_counts.buffer().handle() },
            Descriptor::Uniform { binding: feature_binding::FEATURE_PARAMS, buffer: target.features.handle() },
        ];
        if table_binding {
            let table = self.table.as_ref().ok_or_else(|| Error::Unsupported("pre-integration table".into()))?;
            descriptors.push(Descriptor::Sampled {
                binding: feature_binding::PREINTEGRATION_TABLE,
                view: table.image.view(),
                sampler: resources.linear_sampler.handle(),
            });
        }
        if occupancy_binding {
            let (_, grid) = self.occupancy.as_ref().ok_or_else(|| Error::Unsupported("occupancy grid".into()))?;
            descriptors.push(Descriptor::Sampled {
                binding: feature_binding::OCCUPANCY,
                view: grid.view(),
                sampler: resources.nearest_sampler.handle(),
            });
        }
        pipeline.write_descriptors(&descriptors);
        let timestamps = self.timestamps.as_ref();
        self.ctx.submit_and_wait(|device, cmd| {
            target.result.record_prepare(device, cmd, Access::COMPUTE_STORAGE_WRITE);
            if let Some(ts) = timestamps {
                ts.reset(device, cmd);
                ts.write(device, cmd, vk::PipelineStageFlags2::NONE, 0);
            }
            pipeline.dispatch(
                device,
                cmd,
                [group_count(width, WORKGROUP_SIZE[0]), group_count(height, WORKGROUP_SIZE[1]), 1],
                &[],
            );
            if let Some(ts) = timestamps {
                ts.write(device, cmd, vk::PipelineStageFlags2::COMPUTE_SHADER, 1);
            }
            target.result.record_copy_out(device, cmd, Access::COMPUTE_STORAGE_WRITE);
            target.sample_counts.record_copy_out(device, cmd, Access::COMPUTE_STORAGE_WRITE);
            Ok(())
        })?;
        let gpu_ns = timestamps.map(|ts| ts.elapsed_ns(0, 1)).transpose()?;
        let (pixels, samples) = target.read()?;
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
