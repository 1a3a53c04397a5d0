//! Image-order ray casting: one compute invocation per pixel marches its ray.

use std::collections::HashMap;
use std::sync::Arc;
use std::time::Instant;

use crate::error::{Error, Result};
use crate::render::output::RenderOutput;
use crate::render::params::{binding, render_params, spec, TransmittanceUpdate, WORKGROUP_SIZE};
use crate::render::resources::SceneResources;
use crate::render::target::RenderTarget;
use crate::scene::{Camera, Filtering, Projection, RenderSettings};
use crate::vk::raw as vk;
use crate::vk::{group_count, shaders, Access, BindingKind, ComputePipeline, Descriptor, GpuContext, TimestampQueries};

/// The specialization of the ray-casting pipeline: what a scene needs compiled in.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct RaycastVariant {
    /// Perspective (true) or orthographic rays.
    pub perspective: bool,
    /// Eight texelFetches with f32 weights instead of the sampler's filter.
    pub manual_trilinear: bool,
    /// Manual lerp of the transfer-function table (devices without RGBA32F filtering).
    pub manual_tf_filter: bool,
    /// Early ray termination.
    pub early_termination: bool,
    /// Per-pixel random start offset.
    pub jitter: bool,
    /// Transmittance update scheme.
    pub transmittance: TransmittanceUpdate,
}

impl RaycastVariant {
    /// The variant a render needs.
    pub fn for_render(resources: &SceneResources, camera: &Camera, settings: &RenderSettings) -> Self {
        Self {
            perspective: matches!(camera.projection, Projection::Perspective { .. }),
            manual_trilinear: settings.filtering == Filtering::Manual || !resources.volume_linear_filter,
            manual_tf_filter: !resources.transfer_function_linear_filter,
            early_termination: settings.early_termination.is_some_and(|e| e > 0.0),
            jitter: settings.jitter_seed.is_some(),
            transmittance: TransmittanceUpdate::Compensated,
        }
    }

    fn constants(&self) -> Vec<(u32, u32)> {
        vec![
            (spec::PERSPECTIVE, self.perspective as u32),
            (spec::MANUAL_TRILINEAR, self.manual_trilinear as u32),
            (spec::MANUAL_TF_FILTER, self.manual_tf_filter as u32),
            (spec::EARLY_TERMINATION, self.early_termination as u32),
            (spec::JITTER, self.jitter as u32),
            (spec::TRANSMITTANCE_UPDATE, self.transmittance as u32),
        ]
    }
}

const BINDINGS: &[(u32, BindingKind)] = &[
    (binding::VOLUME, BindingKind::SampledImage),
    (binding::TRANSFER_FUNCTION, BindingKind::SampledImage),
    (binding::RESULT, BindingKind::StorageImage),
    (binding::PARAMS, BindingKind::UniformBuffer),
    (binding::SAMPLE_COUNTS, BindingKind::StorageBuffer),
];

/// The ray caster: pipelines cached per variant, and a render target reused while the image
/// size stays the same.
pub struct RayCaster {
    ctx: Arc<GpuContext>,
    pipelines: HashMap<RaycastVariant, ComputePipeline>,
    target: Option<RenderTarget>,
    timestamps: Option<TimestampQueries>,
    transmittance: TransmittanceUpdate,
}

impl RayCaster {
    /// Creates a ray caster; pipelines are built on first use of each variant.
    pub fn new(ctx: &Arc<GpuContext>) -> Result<Self> {
        Ok(Self {
            ctx: ctx.clone(),
            pipelines: HashMap::new(),
            target: None,
            timestamps: TimestampQueries::new(ctx, 2)?,
            transmittance: TransmittanceUpdate::Compensated,
        })
    }

    /// Chooses the transmittance update (the default, compensated, is the only one to render
    /// with; the product is for demonstrating its error).
    pub fn set_transmittance_update(&mut self, update: TransmittanceUpdate) {
        self.transmittance = update;
    }

    /// Number of pipelines built so far.
    pub fn pipeline_count(&self) -> usize {
        self.pipelines.len()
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
        let mut variant = RaycastVariant::for_render(resources, camera, settings);
        variant.transmittance = self.transmittance;
        if !self.pipelines.contains_key(&variant) {
            let pipeline = ComputePipeline::new(&self.ctx, shaders::RAYCAST_COMP, BINDINGS, &variant.constants(), 0)?;
            self.pipelines.insert(variant, pipeline);
        }
        let target = RenderTarget::reuse_or_create(&self.ctx, &mut self.target, width, height)?;
        target.write_params(&params)?;
        let pipeline = self.pipelines.get(&variant).ok_or_else(|| Error::Unsupported("pipeline cache".into()))?;
        let volume_sampler = if variant.manual_trilinear {
            resources.nearest_sampler.handle()
        } else {
            resources.linear_sampler.handle()
        };
        let tf_sampler = if variant.manual_tf_filter {
            resources.nearest_sampler.handle()
        } else {
            resources.linear_sampler.handle()
        };
        pipeline.write_descriptors(&[
            Descriptor::Sampled {
                binding: binding::VOLUME,
                view: resources.volume_image.view(),
                sampler: volume_sampler,
            },
            Descriptor::Sampled {
                binding: binding::TRANSFER_FUNCTION,
                view: resources.transfer_function_image.view(),
                sampler: tf_sampler,
            },
            Descriptor::StorageImage { binding: binding::RESULT, view: target.result.image().view() },
            Descriptor::Uniform { binding: binding::PARAMS, buffer: target.params.handle() },
            Descriptor::Storage { binding: binding::SAMPLE_COUNTS, buffer: target.sample_counts.buffer().handle() },
        ]);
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
