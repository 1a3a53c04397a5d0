//! Compute pipelines: shader module, descriptor set layout and one set, pipeline layout,
//! specialization constants.

use std::io::Cursor;
use std::sync::Arc;

use ash::vk;

use crate::error::{Error, Result, VkContext};
use crate::vk::context::GpuContext;
use crate::vk::record::{BindingTrace, Recorder, TraceCommand};

/// The kind of one descriptor binding.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BindingKind {
    /// `sampler1D/2D/3D`.
    SampledImage,
    /// `image2D` etc.
    StorageImage,
    /// `uniform` block.
    UniformBuffer,
    /// `buffer` block.
    StorageBuffer,
}

impl BindingKind {
    fn descriptor_type(self) -> vk::DescriptorType {
        match self {
            BindingKind::SampledImage => vk::DescriptorType::COMBINED_IMAGE_SAMPLER,
            BindingKind::StorageImage => vk::DescriptorType::STORAGE_IMAGE,
            BindingKind::UniformBuffer => vk::DescriptorType::UNIFORM_BUFFER,
            BindingKind::StorageBuffer => vk::DescriptorType::STORAGE_BUFFER,
        }
    }
}

/// One descriptor to write.
#[derive(Debug, Clone, Copy)]
pub enum Descriptor {
    /// A combined image sampler in SHADER_READ_ONLY_OPTIMAL.
    Sampled {
        /// Binding number.
        binding: u32,
        /// Image view.
        view: vk::ImageView,
        /// Sampler.
        sampler: vk::Sampler,
    },
    /// A combined image sampler of an image kept in GENERAL (also read as a storage image).
    SampledInGeneral {
        /// Binding number.
        binding: u32,
        /// Image view.
        view: vk::ImageView,
        /// Sampler.
        sampler: vk::Sampler,
    },
    /// A storage image in GENERAL layout.
    StorageImage {
        /// Binding number.
        binding: u32,
        /// Image view.
        view: vk::ImageView,
    },
    /// A whole uniform buffer.
    Uniform {
        /// Binding number.
        binding: u32,
        /// Buffer.
        buffer: vk::Buffer,
    },
    /// A whole storage buffer.
    Storage {
        /// Binding number.
        binding: u32,
        /// Buffer.
        buffer: vk::Buffer,
    },
}

/// Loads embedded SPIR-V as aligned `u32` words (never by casting a byte slice).
pub fn spirv_words(name: &'static str, bytes: &[u8]) -> Result<Vec<u32>> {
    ash::util::read_spv(&mut Cursor::new(bytes)).map_err(|e| Error::Shader { name, problem: e.to_string() })
}

/// A compute pipeline with its layouts and one descriptor set.
pub struct ComputePipeline {
    ctx: Arc<GpuContext>,
    pipeline: vk::Pipeline,
    layout: vk::PipelineLayout,
    set_layout: vk::DescriptorSetLayout,
    pool: vk::DescriptorPool,
    set: vk::DescriptorSet,
    push_constant_bytes: u32,
    /// The shader build, for traces and debug names.
    name: &'static str,
    /// Its specialization constants, for traces.
    specialization: Vec<(u32, u32)>,
    /// What the set's bindings point at (binding, type, handle), as last written.
    bound: std::sync::Mutex<Vec<(u32, &'static str, u64)>>,
}

/// Handles created so far, destroyed in reverse if construction fails part-way.
#[derive(Default)]
struct PipelineParts {
    module: vk::ShaderModule,
    set_layout: vk::DescriptorSetLayout,
    pool: vk::DescriptorPool,
    layout: vk::PipelineLayout,
}

impl PipelineParts {
    fn destroy(&self, device: &ash::Device) {
        // SAFETY: none of these is in use (construction failed or finished); null handles
        // are ignored by vkDestroy*.
        unsafe {
            device.destroy_pipeline_layout(self.layout, None);
            device.destroy_descriptor_pool(self.pool, None);
            device.destroy_descriptor_set_layout(self.set_layout, None);
            device.destroy_shader_module(self.module, None);
        }
    }
}

impl ComputePipeline {
    /// Builds a pipeline from embedded SPIR-V, its bindings (all in set 0, compute stage),
    /// boolean/u32 specialization constants `(id, value)`, and a push-constant range.
    pub fn new(
        ctx: &Arc<GpuContext>,
        shader: (&'static str, &'static [u8]),
        bindings: &[(u32, BindingKind)],
        specialization: &[(u32, u32)],
        push_constant_bytes: u32,
    ) -> Result<Self> {
        let device = &ctx.device;
        let mut parts = PipelineParts::default();
        let built = (|| {
            let words = spirv_words(shader.0, shader.1)?;
            // SAFETY: valid SPIR-V words compiled at build time.
            parts.module =
                unsafe { device.create_shader_module(&vk::ShaderModuleCreateInfo::default().code(&words), None) }
                    .vk("vkCreateShaderModule")?;
            let layout_bindings: Vec<_> = bindings
                .iter()
                .map(|&(binding, kind)| {
                    vk::DescriptorSetLayoutBinding::default()
                        .binding(binding)
                        .descriptor_type(kind.descriptor_type())
                        .descriptor_count(1)
                        .stage_flags(vk::ShaderStageFlags::COMPUTE)
                })
                .collect();
            // SAFETY: valid device and create info.
            parts.set_layout = unsafe {
                device.create_descriptor_set_layout(
                    &vk::DescriptorSetLayoutCreateInfo::default().bindings(&layout_bindings),
                    None,
                )
            }
            .vk("vkCreateDescriptorSetLayout")?;
            let pool_sizes: Vec<_> = bindings
                .iter()
                .map(|&(_, kind)| vk::DescriptorPoolSize { ty: kind.descriptor_type(), descriptor_count: 1 })
                .collect();
            // SAFETY: valid device and create info.
            parts.pool = unsafe {
                device.create_descriptor_pool(
                    &vk::DescriptorPoolCreateInfo::default().max_sets(1).pool_sizes(&pool_sizes),
                    None,
                )
            }
            .vk("vkCreateDescriptorPool")?;
            let set_layouts = [parts.set_layout];
            // SAFETY: the pool has room for exactly this set.
            let set = unsafe {
                device.allocate_descriptor_sets(
                    &vk::DescriptorSetAllocateInfo::default().descriptor_pool(parts.pool).set_layouts(&set_layouts),
                )
            }
            .vk("vkAllocateDescriptorSets")?[0];
            let ranges = [vk::PushConstantRange {
                stage_flags: vk::ShaderStageFlags::COMPUTE,
                offset: 0,
                size: push_constant_bytes,
            }];
            let mut layout_info = vk::PipelineLayoutCreateInfo::default().set_layouts(&set_layouts);
            if push_constant_bytes > 0 {
                layout_info = layout_info.push_constant_ranges(&ranges);
            }
            // SAFETY: valid device and create info.
            parts.layout = unsafe { device.create_pipeline_layout(&layout_info, None) }.vk("vkCreatePipelineLayout")?;
            // Specialization data: one 4-byte word per constant (VkBool32 and uint32 alike).
            let data: Vec<u8> = specialization.iter().flat_map(|&(_, v)| v.to_ne_bytes()).collect();
            let entries: Vec<_> = specialization
                .iter()
                .enumerate()
                .map(|(i, &(id, _))| vk::SpecializationMapEntry { constant_id: id, offset: 4 * i as u32, size: 4 })
                .collect();
            let spec_info = vk::SpecializationInfo::default().map_entries(&entries).data(&data);
            let stage = vk::PipelineShaderStageCreateInfo::default()
                .stage(vk::ShaderStageFlags::COMPUTE)
                .module(parts.module)
                .name(c"main")
                .specialization_info(&spec_info);
            let info = [vk::ComputePipelineCreateInfo::default().stage(stage).layout(parts.layout)];
            // SAFETY: module and layout are valid; the create info lives until the call returns.
            let pipeline = unsafe { device.create_compute_pipelines(ctx.pipeline_cache, &info, None) }
                .map_err(|(_, result)| Error::Vulkan { call: "vkCreateComputePipelines", result })?[0];
            Ok((set, pipeline))
        })();
        match built {
            Ok((set, pipeline)) => {
                // SAFETY: the module is only needed while the pipeline is created.
                unsafe { device.destroy_shader_module(parts.module, None) };
                ctx.name_object(pipeline, shader.0);
                ctx.name_object(parts.layout, shader.0);
                ctx.name_object(set, &format!("descriptor set of {}", shader.0));
                ctx.name_object(parts.pool, &format!("descriptor pool of {}", shader.0));
                ctx.name_object(parts.set_layout, &format!("set layout of {}", shader.0));
                Ok(Self {
                    ctx: ctx.clone(),
                    pipeline,
                    layout: parts.layout,
                    set_layout: parts.set_layout,
                    pool: parts.pool,
                    set,
                    push_constant_bytes,
                    name: shader.0,
                    specialization: specialization.to_vec(),
                    bound: std::sync::Mutex::new(Vec::new()),
                })
            }
            Err(e) => {
                parts.destroy(device);
                Err(e)
            }
        }
    }

    /// Writes descriptors into the pipeline's set. Only call while no submission using the
    /// set is pending (the renderer waits for every submission).
    pub fn write_descriptors(&self, descriptors: &[Descriptor]) {
        let mut image_infos = Vec::with_capacity(descriptors.len());
        let mut buffer_infos = Vec::with_capacity(descriptors.len());
        for d in descriptors {
            match *d {
                Descriptor::Sampled { view, sampler, .. } => image_infos.push([vk::DescriptorImageInfo {
                    sampler,
                    image_view: view,
                    image_layout: vk::ImageLayout::SHADER_READ_ONLY_OPTIMAL,
                }]),
                Descriptor::SampledInGeneral { view, sampler, .. } => image_infos.push([vk::DescriptorImageInfo {
                    sampler,
                    image_view: view,
                    image_layout: vk::ImageLayout::GENERAL,
                }]),
                Descriptor::StorageImage { view, .. } => image_infos.push([vk::DescriptorImageInfo {
                    sampler: vk::Sampler::null(),
                    image_view: view,
                    image_layout: vk::ImageLayout::GENERAL,
                }]),
                Descriptor::Uniform { buffer, .. } | Descriptor::Storage { buffer, .. } => {
                    buffer_infos.push([vk::DescriptorBufferInfo { buffer, offset: 0, range: vk::WHOLE_SIZE }])
                }
            }
        }
        let (mut next_image, mut next_buffer) = (0, 0);
        let writes: Vec<_> = descriptors
            .iter()
            .map(|d| {
                let base = vk::WriteDescriptorSet::default().dst_set(self.set);
                match *d {
                    Descriptor::Sampled { binding, .. }
                    | Descriptor::SampledInGeneral { binding, .. }
                    | Descriptor::StorageImage { binding, .. } => {
                        let kind = if matches!(d, Descriptor::Sampled { .. } | Descriptor::SampledInGeneral { .. }) {
                            vk::DescriptorType::COMBINED_IMAGE_SAMPLER
                        } else {
                            vk::DescriptorType::STORAGE_IMAGE
                        };
                        next_image += 1;
                        base.dst_binding(binding).descriptor_type(kind).image_info(&image_infos[next_image - 1])
                    }
                    Descriptor::Uniform { binding, .. } | Descriptor::Storage { binding, .. } => {
                        let kind = if matches!(d, Descriptor::Uniform { .. }) {
                            vk::DescriptorType::UNIFORM_BUFFER
                        } else {
                            vk::DescriptorType::STORAGE_BUFFER
                        };
                        next_buffer += 1;
                        base.dst_binding(binding).descriptor_type(kind).buffer_info(&buffer_infos[next_buffer - 1])
                    }
                }
            })
            .collect();
        // SAFETY: the set is not in use by a pending submission; infos outlive the call.
        unsafe { self.ctx.device.update_descriptor_sets(&writes, &[]) };
        if let Ok(mut bound) = self.bound.lock() {
            *bound = descriptors
                .iter()
                .map(|d| match *d {
                    Descriptor::Sampled { binding, view, .. } | Descriptor::SampledInGeneral { binding, view, .. } => {
                        (binding, "COMBINED_IMAGE_SAMPLER", vk::Handle::as_raw(view))
                    }
                    Descriptor::StorageImage { binding, view } => (binding, "STORAGE_IMAGE", vk::Handle::as_raw(view)),
                    Descriptor::Uniform { binding, buffer } => (binding, "UNIFORM_BUFFER", vk::Handle::as_raw(buffer)),
                    Descriptor::Storage { binding, buffer } => (binding, "STORAGE_BUFFER", vk::Handle::as_raw(buffer)),
                })
                .collect();
            bound.sort_by_key(|b| b.0);
        }
    }

    /// The shader build the pipeline was made from.
    pub fn name(&self) -> &'static str {
        self.name
    }

    /// Binds the pipeline and its set (`bind`: false when this pipeline and set are bound
    /// already, as between the slab dispatches of one frame), pushes `push_constants` (if any),
    /// and dispatches `groups` of `local_size` invocations.
    pub fn dispatch(
        &self,
        rec: &mut Recorder,
        bind: bool,
        groups: [u32; 3],
        local_size: [u32; 3],
        push_constants: &[u8],
    ) {
        let (device, cmd) = (rec.device().clone(), rec.command_buffer());
        // SAFETY: cmd is recording; pipeline, layout and set are valid and compatible.
        unsafe {
            if bind {
                device.cmd_bind_pipeline(cmd, vk::PipelineBindPoint::COMPUTE, self.pipeline);
                device.cmd_bind_descriptor_sets(cmd, vk::PipelineBindPoint::COMPUTE, self.layout, 0, &[self.set], &[]);
            }
            if self.push_constant_bytes > 0 && !push_constants.is_empty() {
                device.cmd_push_constants(cmd, self.layout, vk::ShaderStageFlags::COMPUTE, 0, push_constants);
            }
            device.cmd_dispatch(cmd, groups[0], groups[1], groups[2]);
        }
        if bind {
            rec.describe(|_| TraceCommand::BindPipeline {
                pipeline: self.name.into(),
                specialization: self.specialization.clone(),
            });
            let bound = self.bound.lock().map(|b| b.clone()).unwrap_or_default();
            rec.describe(|ctx| TraceCommand::BindDescriptorSet {
                bindings: bound
                    .iter()
                    .map(|&(binding, kind, raw)| BindingTrace { binding, kind, resource: ctx.object_name(raw) })
                    .collect(),
            });
        }
        if self.push_constant_bytes > 0 && !push_constants.is_empty() {
            rec.describe(|_| TraceCommand::PushConstants { bytes: push_constants.len() });
        }
        let invocations = groups.iter().chain(&local_size).map(|&n| n as u64).product();
        rec.describe(|_| TraceCommand::Dispatch { groups, invocations });
    }
}

impl Drop for ComputePipeline {
    fn drop(&mut self) {
        // SAFETY: no pending submission uses the pipeline; reverse creation order.
        for raw in [
            vk::Handle::as_raw(self.pipeline),
            vk::Handle::as_raw(self.layout),
            vk::Handle::as_raw(self.set),
            vk::Handle::as_raw(self.pool),
            vk::Handle::as_raw(self.set_layout),
        ] {
            self.ctx.forget_object(raw);
        }
        unsafe {
            let d = &self.ctx.device;
            d.destroy_pipeline(self.pipeline, None);
            d.destroy_pipeline_layout(self.layout, None);
            d.destroy_descriptor_pool(self.pool, None);
            d.destroy_descriptor_set_layout(self.set_layout, None);
        }
    }
}
