//! A host application written in plain ash that embeds vkdvr.
//!
//! The host creates its own instance (with the Khronos validation layer and synchronization
//! validation when installed, or when `EMBED_VALIDATION=required`), its own device and queue,
//! its own RGBA32F image and readback buffer. It hands its Vulkan objects to
//! `GpuContext::adopt`, then renders three frames of the demo scene through vkdvr into its own
//! image — the camera orbits, and the second frame changes the transfer function — recording
//! each frame into its own command buffer, submitting it itself, reading the image back and
//! writing `embed-frame-N.png`.
//!
//! ```text
//! cargo run --release --example embed [OUT_DIR]
//! ```
//!
//! The test suite runs this code (`tests/embed.rs`) with validation required and checks every
//! frame against the renderer's own headless render of the same settings.
#![allow(dead_code)]

use std::ffi::{c_void, CStr};
use std::path::Path;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;

use vkdvr::ash::{self, ext::debug_utils, vk};
use vkdvr::render::{Frame, RenderPath, Renderer, SceneResources};
use vkdvr::scene::{Camera, ControlPoint, RenderSettings, Scene, TransferFunction};
use vkdvr::vk::{ContextOptions, FrameCommands, GpuContext, HostVulkan, ImageFit, ImageState, TargetImage};

type Result<T> = std::result::Result<T, Box<dyn std::error::Error>>;

/// Validation messages the host's messenger saw.
static ERRORS: AtomicU64 = AtomicU64::new(0);
static WARNINGS: AtomicU64 = AtomicU64::new(0);

unsafe extern "system" fn on_message(
    severity: vk::DebugUtilsMessageSeverityFlagsEXT,
    _kind: vk::DebugUtilsMessageTypeFlagsEXT,
    data: *const vk::DebugUtilsMessengerCallbackDataEXT<'_>,
    _user: *mut c_void,
) -> vk::Bool32 {
    let counter = if severity.contains(vk::DebugUtilsMessageSeverityFlagsEXT::ERROR) {
        &ERRORS
    } else if severity.contains(vk::DebugUtilsMessageSeverityFlagsEXT::WARNING) {
        &WARNINGS
    } else {
        return vk::FALSE;
    };
    counter.fetch_add(1, Ordering::Relaxed);
    // SAFETY: the layer passes a valid message for the duration of the call.
    let text = unsafe {
        if data.is_null() || (*data).p_message.is_null() {
            "(no message)".into()
        } else {
            CStr::from_ptr((*data).p_message).to_string_lossy()
        }
    };
    eprintln!("host validation: {text}");
    vk::FALSE
}

/// (errors, warnings) the host's messenger has seen so far.
pub fn validation_messages() -> (u64, u64) {
    (ERRORS.load(Ordering::Relaxed), WARNINGS.load(Ordering::Relaxed))
}

/// The host's own Vulkan objects. It destroys them itself, after vkdvr is gone.
pub struct Host {
    entry: ash::Entry,
    pub instance: ash::Instance,
    messenger: Option<(debug_utils::Instance, vk::DebugUtilsMessengerEXT)>,
    pub physical: vk::PhysicalDevice,
    pub device: ash::Device,
    pub queue_family: u32,
    pub queue: vk::Queue,
    pub pool: vk::CommandPool,
    /// True when the validation layer is loaded.
    pub validated: bool,
}

impl Host {
    /// Instance (validation if `validation` or installed), the first device with Vulkan 1.3
    /// and a compute queue (or the one `VKDVR_DEVICE` names by index), its device with
    /// synchronization2, a queue and a command pool.
    pub fn new(require_validation: bool) -> Result<Self> {
        // SAFETY: loading the system's Vulkan loader.
        let entry = unsafe { ash::Entry::load()? };
        let layer = c"VK_LAYER_KHRONOS_validation";
        // SAFETY: entry is loaded.
        let layers = unsafe { entry.enumerate_instance_layer_properties()? };
        let available = layers.iter().any(|l| l.layer_name_as_c_str() == Ok(layer));
        if require_validation && !available {
            return Err("the validation layer is required but not installed".into());
        }
        let app = vk::ApplicationInfo::default().application_name(c"embed").api_version(vk::API_VERSION_1_3);
        let layer_names = [layer.as_ptr()];
        let extensions = [debug_utils::NAME.as_ptr()];
        let enables = [vk::ValidationFeatureEnableEXT::SYNCHRONIZATION_VALIDATION];
        let mut features = vk::ValidationFeaturesEXT::default().enabled_validation_features(&enables);
        let mut info = vk::InstanceCreateInfo::default().application_info(&app);
        if available {
            info = info.enabled_layer_names(&layer_names).enabled_extension_names(&extensions).push_next(&mut features);
        }
        // SAFETY: the create info and what it points to live until the call returns.
        let instance = unsafe { entry.create_instance(&info, None)? };
        let messenger = if available {
            let loader = debug_utils::Instance::new(&entry, &instance);
            let info = vk::DebugUtilsMessengerCreateInfoEXT::default()
                .message_severity(
                    vk::DebugUtilsMessageSeverityFlagsEXT::ERROR | vk::DebugUtilsMessageSeverityFlagsEXT::WARNING,
                )
                .message_type(
                    vk::DebugUtilsMessageTypeFlagsEXT::GENERAL
                        | vk::DebugUtilsMessageTypeFlagsEXT::VALIDATION
                        | vk::DebugUtilsMessageTypeFlagsEXT::PERFORMANCE,
                )
                .pfn_user_callback(Some(on_message));
            // SAFETY: the callback only touches statics.
            let messenger = unsafe { loader.create_debug_utils_messenger(&info, None)? };
            Some((loader, messenger))
        } else {
            None
        };
        // SAFETY: instance is valid.
        let physicals = unsafe { instance.enumerate_physical_devices()? };
        let wanted = std::env::var("VKDVR_DEVICE").ok().and_then(|s| s.parse::<usize>().ok());
        let mut chosen = None;
        for (i, &p) in physicals.iter().enumerate() {
            // SAFETY: p comes from this instance.
            let (props, families) = unsafe {
                (instance.get_physical_device_properties(p), instance.get_physical_device_queue_family_properties(p))
            };
            let family = families.iter().position(|f| f.queue_flags.contains(vk::QueueFlags::COMPUTE));
            if let (true, Some(f)) = (props.api_version >= vk::API_VERSION_1_3 && wanted.is_none_or(|w| w == i), family)
            {
                chosen = Some((p, f as u32));
                break;
            }
        }
        let Some((physical, queue_family)) = chosen else {
            return Err("no Vulkan 1.3 device with a compute queue".into());
        };
        let priorities = [1.0];
        let queues =
            [vk::DeviceQueueCreateInfo::default().queue_family_index(queue_family).queue_priorities(&priorities)];
        let mut vulkan13 = vk::PhysicalDeviceVulkan13Features::default().synchronization2(true);
        let info = vk::DeviceCreateInfo::default().queue_create_infos(&queues).push_next(&mut vulkan13);
        // SAFETY: physical belongs to the instance; the create info is live.
        let device = unsafe { instance.create_device(physical, &info, None)? };
        // SAFETY: the family and index were requested above.
        let queue = unsafe { device.get_device_queue(queue_family, 0) };
        let pool_info = vk::CommandPoolCreateInfo::default()
            .queue_family_index(queue_family)
            .flags(vk::CommandPoolCreateFlags::RESET_COMMAND_BUFFER);
        // SAFETY: valid device.
        let pool = unsafe { device.create_command_pool(&pool_info, None)? };
        Ok(Self { entry, instance, messenger, physical, device, queue_family, queue, pool, validated: available })
    }

    /// What vkdvr needs to adopt this host's Vulkan.
    pub fn handover(&self) -> HostVulkan {
        HostVulkan {
            instance: self.instance.clone(),
            physical_device: self.physical,
            device: self.device.clone(),
            queue_family_index: self.queue_family,
            queue: self.queue,
            api_version: vk::API_VERSION_1_3,
            synchronization2_enabled: true,
            debug_utils_enabled: self.validated,
        }
    }

    fn memory_type(&self, bits: u32, flags: vk::MemoryPropertyFlags) -> Result<u32> {
        // SAFETY: valid physical device.
        let props = unsafe { self.instance.get_physical_device_memory_properties(self.physical) };
        (0..props.memory_type_count)
            .find(|&i| bits & (1 << i) != 0 && props.memory_types[i as usize].property_flags.contains(flags))
            .ok_or_else(|| "no suitable memory type".into())
    }
}

impl Drop for Host {
    fn drop(&mut self) {
        // SAFETY: everything made from the device (vkdvr's objects included) is gone or idle;
        // reverse creation order.
        unsafe {
            let _ = self.device.device_wait_idle();
            self.device.destroy_command_pool(self.pool, None);
            self.device.destroy_device(None);
            if let Some((loader, messenger)) = self.messenger.take() {
                loader.destroy_debug_utils_messenger(messenger, None);
            }
            self.instance.destroy_instance(None);
        }
    }
}

/// The host's RGBA32F image the frames land in, and a host-visible buffer to read it back.
pub struct HostImage {
    device: ash::Device,
    pub image: vk::Image,
    image_memory: vk::DeviceMemory,
    buffer: vk::Buffer,
    buffer_memory: vk::DeviceMemory,
    pub width: u32,
    pub height: u32,
}

impl HostImage {
    pub const FORMAT: vk::Format = vk::Format::R32G32B32A32_SFLOAT;
    pub const USAGE: vk::ImageUsageFlags = vk::ImageUsageFlags::from_raw(
        vk::ImageUsageFlags::TRANSFER_DST.as_raw() | vk::ImageUsageFlags::TRANSFER_SRC.as_raw(),
    );

    pub fn new(host: &Host, width: u32, height: u32) -> Result<Self> {
        let d = &host.device;
        let info = vk::ImageCreateInfo::default()
            .image_type(vk::ImageType::TYPE_2D)
            .format(Self::FORMAT)
            .extent(vk::Extent3D { width, height, depth: 1 })
            .mip_levels(1)
            .array_layers(1)
            .samples(vk::SampleCountFlags::TYPE_1)
            .tiling(vk::ImageTiling::OPTIMAL)
            .usage(Self::USAGE)
            .initial_layout(vk::ImageLayout::UNDEFINED);
        // SAFETY: valid device and create info (format and usage are core for RGBA32F).
        let image = unsafe { d.create_image(&info, None)? };
        // SAFETY: image from this device.
        let req = unsafe { d.get_image_memory_requirements(image) };
        let alloc = vk::MemoryAllocateInfo::default()
            .allocation_size(req.size)
            .memory_type_index(host.memory_type(req.memory_type_bits, vk::MemoryPropertyFlags::DEVICE_LOCAL)?);
        // SAFETY: valid allocation info; bound once.
        let image_memory = unsafe { d.allocate_memory(&alloc, None)? };
        unsafe { d.bind_image_memory(image, image_memory, 0)? };
        let bytes = width as u64 * height as u64 * 16;
        let info = vk::BufferCreateInfo::default().size(bytes).usage(vk::BufferUsageFlags::TRANSFER_DST);
        // SAFETY: valid device and create info.
        let buffer = unsafe { d.create_buffer(&info, None)? };
        let req = unsafe { d.get_buffer_memory_requirements(buffer) };
        let host_visible = vk::MemoryPropertyFlags::HOST_VISIBLE | vk::MemoryPropertyFlags::HOST_COHERENT;
        let alloc = vk::MemoryAllocateInfo::default()
            .allocation_size(req.size)
            .memory_type_index(host.memory_type(req.memory_type_bits, host_visible)?);
        // SAFETY: as above.
        let buffer_memory = unsafe { d.allocate_memory(&alloc, None)? };
        unsafe { d.bind_buffer_memory(buffer, buffer_memory, 0)? };
        Ok(Self { device: d.clone(), image, image_memory, buffer, buffer_memory, width, height })
    }

    /// Records the copy of the image (left by the frame in TRANSFER_SRC_OPTIMAL) into the
    /// readback buffer, made visible to the host.
    fn record_readback(&self, cmd: vk::CommandBuffer) {
        let region = vk::BufferImageCopy::default()
            .image_subresource(vk::ImageSubresourceLayers {
                aspect_mask: vk::ImageAspectFlags::COLOR,
                mip_level: 0,
                base_array_layer: 0,
                layer_count: 1,
            })
            .image_extent(vk::Extent3D { width: self.width, height: self.height, depth: 1 });
        let to_host = [vk::BufferMemoryBarrier2::default()
            .src_stage_mask(vk::PipelineStageFlags2::COPY)
            .src_access_mask(vk::AccessFlags2::TRANSFER_WRITE)
            .dst_stage_mask(vk::PipelineStageFlags2::HOST)
            .dst_access_mask(vk::AccessFlags2::HOST_READ)
            .buffer(self.buffer)
            .size(vk::WHOLE_SIZE)];
        // SAFETY: cmd is recording; the image is in TRANSFER_SRC_OPTIMAL, made visible to
        // copies by the frame's last barrier (ImageState::TRANSFER_SRC).
        unsafe {
            self.device.cmd_copy_image_to_buffer(
                cmd,
                self.image,
                vk::ImageLayout::TRANSFER_SRC_OPTIMAL,
                self.buffer,
                &[region],
            );
            self.device.cmd_pipeline_barrier2(cmd, &vk::DependencyInfo::default().buffer_memory_barriers(&to_host));
        }
    }

    /// The pixels, after the fence.
    fn read(&self) -> Result<Vec<[f32; 4]>> {
        let n = (self.width * self.height) as usize;
        // SAFETY: coherent host-visible memory, the copy's fence was waited on.
        let floats = unsafe {
            let ptr = self.device.map_memory(self.buffer_memory, 0, vk::WHOLE_SIZE, vk::MemoryMapFlags::empty())?;
            let pixels = std::slice::from_raw_parts(ptr as *const [f32; 4], n).to_vec();
            self.device.unmap_memory(self.buffer_memory);
            pixels
        };
        Ok(floats)
    }
}

impl Drop for HostImage {
    fn drop(&mut self) {
        // SAFETY: no submission using them is pending (the host waits for every frame).
        unsafe {
            self.device.destroy_buffer(self.buffer, None);
            self.device.free_memory(self.buffer_memory, None);
            self.device.destroy_image(self.image, None);
            self.device.free_memory(self.image_memory, None);
        }
    }
}

/// One frame as rendered by the host, with what it was rendered with.
pub struct EmbeddedFrame {
    pub camera: Camera,
    pub transfer_function: TransferFunction,
    pub pixels: Vec<[f32; 4]>,
    pub gpu_ns: Option<u64>,
    pub samples: u64,
}

/// The demo's transfer function with red and blue swapped: the second frame's change.
pub fn recoloured(tf: &TransferFunction) -> vkdvr::Result<TransferFunction> {
    let points =
        tf.points().iter().map(|p| ControlPoint { color: [p.color[2], p.color[1], p.color[0]], ..*p }).collect();
    TransferFunction::new(points, tf.interpolation())
}

/// The three frames' cameras: the demo's orbit, turned 30° per frame.
pub fn orbit_cameras(scene: &Scene) -> Vec<Camera> {
    let target = scene.camera.target;
    let offset = scene.camera.eye - target;
    (0..3)
        .map(|i| {
            let (s, c) = (30f64 * i as f64).to_radians().sin_cos();
            let eye =
                target + vkdvr::glam::DVec3::new(offset.x * c + offset.z * s, offset.y, -offset.x * s + offset.z * c);
            Camera { eye, ..scene.camera }
        })
        .collect()
}

/// Renders the three frames at `size × size` into the host's image; writes PNGs into
/// `out_dir` when given.
pub fn run(host: &Host, scene: &Scene, size: u32, out_dir: Option<&Path>) -> Result<Vec<EmbeddedFrame>> {
    let ctx: Arc<GpuContext> = GpuContext::adopt(host.handover(), &ContextOptions::default())?;
    let mut resources = SceneResources::for_scene(&ctx, scene)?;
    let mut renderer = Renderer::new(&ctx)?;
    let image = HostImage::new(host, size, size)?;
    let settings = RenderSettings { ..scene.settings.clone() };
    let d = &host.device;
    let alloc = vk::CommandBufferAllocateInfo::default()
        .command_pool(host.pool)
        .level(vk::CommandBufferLevel::PRIMARY)
        .command_buffer_count(1);
    // SAFETY: the host's pool on its device.
    let cmd = unsafe { d.allocate_command_buffers(&alloc)? }[0];
    // SAFETY: valid device.
    let fence = unsafe { d.create_fence(&vk::FenceCreateInfo::default(), None)? };
    let mut frames = Vec::new();
    for (i, camera) in orbit_cameras(scene).into_iter().enumerate() {
        if i == 1 {
            // A new transfer function: only its table is uploaded. The previous frame was
            // waited for below, as the contract asks.
            resources.set_transfer_function(&ctx, &recoloured(&scene.transfer_function)?)?;
        }
        // SAFETY: the buffer is not pending (its fence was waited on) and was reset.
        unsafe {
            d.reset_command_buffer(cmd, vk::CommandBufferResetFlags::empty())?;
            d.begin_command_buffer(cmd, &vk::CommandBufferBeginInfo::default())?;
        }
        // SAFETY: begun just above, on the adopted device, from a pool of its queue family.
        let mut commands = unsafe { FrameCommands::recording(cmd) };
        let target = TargetImage {
            image: image.image,
            format: HostImage::FORMAT,
            extent: vk::Extent2D { width: size, height: size },
            usage: HostImage::USAGE,
            // The first frame finds a fresh image; later ones find it where the last readback
            // copied from.
            before: if i == 0 { ImageState::UNDEFINED } else { ImageState::TRANSFER_SRC },
            after: ImageState::TRANSFER_SRC,
            fit: ImageFit::Exact,
        };
        let path = RenderPath::RayCast;
        let frame = Frame { path: &path, camera: &camera, settings: &settings, width: size, height: size };
        renderer.record(&mut commands, &resources, &frame, &target)?;
        image.record_readback(cmd);
        let cmds = [cmd];
        let submit = [vk::SubmitInfo::default().command_buffers(&cmds)];
        // SAFETY: the host's own queue and fence; the buffer is executable after end.
        unsafe {
            d.end_command_buffer(cmd)?;
            d.queue_submit(host.queue, &submit, fence)?;
            d.wait_for_fences(&[fence], true, u64::MAX)?;
            d.reset_fences(&[fence])?;
        }
        let stats = renderer.frame_stats()?;
        let pixels = image.read()?;
        if let Some(dir) = out_dir {
            let bytes: Vec<u8> =
                pixels.iter().flat_map(|p| p[..3].iter().map(|&c| (c.clamp(0.0, 1.0) * 255.0).round() as u8)).collect();
            let png = dir.join(format!("embed-frame-{i}.png"));
            image::RgbImage::from_raw(size, size, bytes).ok_or("pixel buffer size")?.save(&png)?;
            println!("frame {i}: {:?} GPU ns, {} samples -> {}", stats.gpu_ns, stats.samples, png.display());
        }
        frames.push(EmbeddedFrame {
            camera,
            transfer_function: resources.transfer_function.clone(),
            pixels,
            gpu_ns: stats.gpu_ns,
            samples: stats.samples,
        });
    }
    // SAFETY: nothing is pending (every frame was waited on).
    unsafe {
        d.destroy_fence(fence, None);
        d.free_command_buffers(host.pool, &[cmd]);
    }
    // vkdvr's objects go first (renderer, resources, context), the host's after.
    drop(renderer);
    drop(resources);
    drop(ctx);
    Ok(frames)
}

fn main() -> Result<()> {
    let out_dir = std::env::args().nth(1).unwrap_or_else(|| ".".into());
    let required = std::env::var("EMBED_VALIDATION").is_ok_and(|v| v == "required");
    let host = Host::new(required)?;
    let scene = Scene::demo()?;
    let frames = run(&host, &scene, 256, Some(Path::new(&out_dir)))?;
    let (errors, warnings) = validation_messages();
    println!(
        "{} frames; validation {}: {errors} error(s), {warnings} warning(s)",
        frames.len(),
        if host.validated { "on" } else { "not installed" }
    );
    if errors + warnings > 0 {
        return Err("validation messages".into());
    }
    Ok(())
}
