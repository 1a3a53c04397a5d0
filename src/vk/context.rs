//! Entry, instance, debug messenger, physical-device choice, logical device and queue.

use std::ffi::{c_void, CStr, CString};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Mutex;

use ash::{ext::debug_utils, vk};

use crate::error::{DeviceRefusal, Error, Result, VkContext};

/// Whether to load the Khronos validation layer.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Validation {
    /// No layer.
    Off,
    /// Load it when installed, otherwise carry on without (with a warning in the log).
    IfAvailable,
    /// Load it or fail with [`Error::ValidationLayerMissing`] (the tests use this).
    Required,
}

/// How data moves between host and device.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TransferMode {
    /// Direct mapping where the device has host-visible device-local memory and supports
    /// linear-tiled images for the use; staged otherwise.
    Auto,
    /// Always through staging buffers and copy commands (works on every device).
    Staged,
    /// Always by mapping the resource itself; an error where the device cannot.
    Direct,
}

/// Options for creating a [`GpuContext`].
#[derive(Debug, Clone)]
pub struct ContextOptions {
    /// Validation layer policy.
    pub validation: Validation,
    /// Device index or case-insensitive name substring; `None` picks the best.
    pub device_selector: Option<String>,
    /// Upload/readback policy.
    pub transfer: TransferMode,
    /// Also enable the layer's synchronization validation (hazards between commands), when the
    /// layer is loaded. The environment variable `VKDVR_SYNC_VALIDATION=1` turns it on too.
    pub sync_validation: bool,
}

impl Default for ContextOptions {
    fn default() -> Self {
        Self {
            validation: Validation::Off,
            device_selector: None,
            transfer: TransferMode::Auto,
            sync_validation: false,
        }
    }
}

impl ContextOptions {
    /// Options from the environment: `VKDVR_VALIDATION=1` (validation if installed;
    /// `=required` to insist), `VKDVR_DEVICE` (index or name substring), `VKDVR_TRANSFER`
    /// (`auto`, `staged`, `direct`), `VKDVR_SYNC_VALIDATION=1` (synchronization validation).
    pub fn from_env() -> Self {
        let mut options = Self::default();
        match std::env::var("VKDVR_VALIDATION").ok().as_deref() {
            Some("1") | Some("on") | Some("true") => options.validation = Validation::IfAvailable,
            Some("required") | Some("2") => options.validation = Validation::Required,
            _ => {}
        }
        options.device_selector = std::env::var("VKDVR_DEVICE").ok().filter(|s| !s.is_empty());
        options.sync_validation = sync_validation_from_env();
        match std::env::var("VKDVR_TRANSFER").ok().as_deref() {
            Some("staged") => options.transfer = TransferMode::Staged,
            Some("direct") => options.transfer = TransferMode::Direct,
            _ => {}
        }
        options
    }
}

/// Validation messages seen so far, counted by severity.
#[derive(Debug, Default)]
pub struct ValidationReport {
    errors: AtomicU64,
    warnings: AtomicU64,
    first_messages: Mutex<Vec<String>>,
}

impl ValidationReport {
    /// Number of error messages.
    pub fn errors(&self) -> u64 {
        self.errors.load(Ordering::Relaxed)
    }

    /// Number of warning messages.
    pub fn warnings(&self) -> u64 {
        self.warnings.load(Ordering::Relaxed)
    }

    /// The first few error and warning messages, for test failure output.
    pub fn messages(&self) -> Vec<String> {
        self.first_messages.lock().map(|m| m.clone()).unwrap_or_default()
    }

    fn record(&self, severity: vk::DebugUtilsMessageSeverityFlagsEXT, message: String) {
        if severity.contains(vk::DebugUtilsMessageSeverityFlagsEXT::ERROR) {
            self.errors.fetch_add(1, Ordering::Relaxed);
        } else if severity.contains(vk::DebugUtilsMessageSeverityFlagsEXT::WARNING) {
            self.warnings.fetch_add(1, Ordering::Relaxed);
        } else {
            return;
        }
        if let Ok(mut m) = self.first_messages.lock() {
            if m.len() < 16 {
                m.push(message);
            }
        }
    }
}

unsafe extern "system" fn debug_callback(
    severity: vk::DebugUtilsMessageSeverityFlagsEXT,
    kind: vk::DebugUtilsMessageTypeFlagsEXT,
    data: *const vk::DebugUtilsMessengerCallbackDataEXT<'_>,
    user_data: *mut c_void,
) -> vk::Bool32 {
    // SAFETY: the layer passes valid callback data for the duration of the call; user_data is
    // the Box<ValidationReport> owned by the GpuContext, which outlives the messenger.
    let message = unsafe {
        if data.is_null() || (*data).p_message.is_null() {
            String::from("(no message)")
        } else {
            CStr::from_ptr((*data).p_message).to_string_lossy().into_owned()
        }
    };
    let text = format!("[{kind:?}] {message}");
    if severity.contains(vk::DebugUtilsMessageSeverityFlagsEXT::ERROR) {
        log::error!("vulkan: {text}");
    } else if severity.contains(vk::DebugUtilsMessageSeverityFlagsEXT::WARNING) {
        log::warn!("vulkan: {text}");
    } else {
        log::debug!("vulkan: {text}");
    }
    if !user_data.is_null() {
        // SAFETY: see above.
        let report = unsafe { &*(user_data as *const ValidationReport) };
        report.record(severity, text);
    }
    vk::FALSE
}

/// What the renderer needs to know about the chosen device.
#[derive(Debug, Clone)]
pub struct DeviceInfo {
    /// Index in enumeration order.
    pub index: usize,
    /// The driver's device name.
    pub name: String,
    /// Discrete, integrated, virtual, CPU or other.
    pub device_type: vk::PhysicalDeviceType,
    /// Vulkan version the device supports.
    pub api_version: u32,
    /// Driver name and info (`VkPhysicalDeviceDriverProperties`).
    pub driver: String,
    /// Device limits.
    pub limits: vk::PhysicalDeviceLimits,
    /// Memory types and heaps.
    pub memory: vk::PhysicalDeviceMemoryProperties,
    /// The queue family used for compute and transfer.
    pub queue_family: u32,
    /// `timestampValidBits` of that family (0: no timestamps).
    pub timestamp_valid_bits: u32,
}

impl DeviceInfo {
    /// "discrete GPU", "CPU", ...
    pub fn type_name(&self) -> &'static str {
        device_type_name(self.device_type)
    }

    /// Loop iterations one shader invocation may run before the driver ends its loops, if the
    /// driver has such a limit: lavapipe (llvmpipe) stops every loop of an invocation after
    /// 65535 iterations in total, silently (`LP_MAX_TGSI_LOOP_ITERATIONS` in Mesa's gallivm).
    pub fn loop_iteration_limit(&self) -> Option<u64> {
        self.driver.starts_with("llvmpipe").then_some(65_535)
    }

    /// True when some memory type is both device-local and host-visible (unified memory).
    pub fn has_unified_memory(&self) -> bool {
        self.memory_types().any(|t| {
            t.property_flags.contains(vk::MemoryPropertyFlags::DEVICE_LOCAL | vk::MemoryPropertyFlags::HOST_VISIBLE)
        })
    }

    /// The memory types.
    pub fn memory_types(&self) -> impl Iterator<Item = &vk::MemoryType> {
        self.memory.memory_types[..self.memory.memory_type_count as usize].iter()
    }

    /// Size of the largest device-local heap.
    pub fn device_local_heap_size(&self) -> u64 {
        self.memory.memory_heaps[..self.memory.memory_heap_count as usize]
            .iter()
            .filter(|h| h.flags.contains(vk::MemoryHeapFlags::DEVICE_LOCAL))
            .map(|h| h.size)
            .max()
            .unwrap_or(0)
    }
}

fn device_type_name(t: vk::PhysicalDeviceType) -> &'static str {
    match t {
        vk::PhysicalDeviceType::DISCRETE_GPU => "discrete GPU",
        vk::PhysicalDeviceType::INTEGRATED_GPU => "integrated GPU",
        vk::PhysicalDeviceType::VIRTUAL_GPU => "virtual GPU",
        vk::PhysicalDeviceType::CPU => "CPU",
        _ => "other",
    }
}

fn device_type_rank(t: vk::PhysicalDeviceType) -> u32 {
    match t {
        vk::PhysicalDeviceType::DISCRETE_GPU => 0,
        vk::PhysicalDeviceType::INTEGRATED_GPU => 1,
        vk::PhysicalDeviceType::VIRTUAL_GPU => 2,
        vk::PhysicalDeviceType::CPU => 3,
        _ => 4,
    }
}

/// One row of `vkdvr devices`.
#[derive(Debug, Clone, serde::Serialize)]
pub struct DeviceReport {
    /// Index in enumeration order.
    pub index: usize,
    /// Device name.
    pub name: String,
    /// Type in words.
    pub device_type: String,
    /// Vulkan version, `major.minor.patch`.
    pub api_version: String,
    /// Driver name and info.
    pub driver: String,
    /// Why the device cannot be used (empty: usable).
    pub problems: Vec<String>,
    /// True for the device that would be chosen.
    pub chosen: bool,
}

/// Format features the renderer requires (format, features, what for).
const REQUIRED_FORMATS: &[(vk::Format, vk::FormatFeatureFlags, &str)] = &[
    (vk::Format::R8_UNORM, vk::FormatFeatureFlags::SAMPLED_IMAGE, "u8 volumes"),
    (vk::Format::R16_UNORM, vk::FormatFeatureFlags::SAMPLED_IMAGE, "u16 and i16 volumes"),
    (vk::Format::R32_SFLOAT, vk::FormatFeatureFlags::SAMPLED_IMAGE, "f32 volumes"),
    (vk::Format::R32G32B32A32_SFLOAT, vk::FormatFeatureFlags::SAMPLED_IMAGE, "the transfer-function table"),
    (vk::Format::R32G32B32A32_SFLOAT, vk::FormatFeatureFlags::STORAGE_IMAGE, "the result image"),
];

struct Candidate {
    physical: vk::PhysicalDevice,
    info: DeviceInfo,
    problems: Vec<String>,
}

fn version_string(v: u32) -> String {
    format!("{}.{}.{}", vk::api_version_major(v), vk::api_version_minor(v), vk::api_version_patch(v))
}

/// Inspects every physical device: its properties and every reason it is unusable.
fn inspect_devices(instance: &ash::Instance) -> Result<Vec<Candidate>> {
    // SAFETY: instance is valid; the returned handles live as long as it does.
    let physicals = unsafe { instance.enumerate_physical_devices() }.vk("vkEnumeratePhysicalDevices")?;
    let mut out = Vec::new();
    for (index, &physical) in physicals.iter().enumerate() {
        let mut driver_props = vk::PhysicalDeviceDriverProperties::default();
        let mut props2 = vk::PhysicalDeviceProperties2::default().push_next(&mut driver_props);
        let mut features13 = vk::PhysicalDeviceVulkan13Features::default();
        let mut features2 = vk::PhysicalDeviceFeatures2::default().push_next(&mut features13);
        // SAFETY: physical comes from this instance; the chained structs are valid and live.
        let (memory, families) = unsafe {
            instance.get_physical_device_properties2(physical, &mut props2);
            instance.get_physical_device_features2(physical, &mut features2);
            (
                instance.get_physical_device_memory_properties(physical),
                instance.get_physical_device_queue_family_properties(physical),
            )
        };
        let props = props2.properties;
        let synchronization2 = features13.synchronization2 == vk::TRUE;
        let name = props.device_name_as_c_str().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
        let driver = format!(
            "{} {}",
            driver_props.driver_name_as_c_str().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default(),
            driver_props.driver_info_as_c_str().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default()
        );
        let mut problems = Vec::new();
        if props.api_version < vk::API_VERSION_1_3 {
            problems.push(format!("Vulkan {} < 1.3", version_string(props.api_version)));
        }
        if !synchronization2 {
            problems.push("no synchronization2".into());
        }
        // Prefer a compute queue without graphics (an async compute family) only if nothing
        // else; a universal queue is the common, best-tested path.
        let family = families.iter().position(|f| f.queue_flags.contains(vk::QueueFlags::COMPUTE));
        if family.is_none() {
            problems.push("no compute queue".into());
        }
        for &(format, feature, what) in REQUIRED_FORMATS {
            // SAFETY: valid physical device.
            let fp = unsafe { instance.get_physical_device_format_properties(physical, format) };
            if !fp.optimal_tiling_features.contains(feature) {
                problems.push(format!("{format:?} lacks {feature:?} (needed for {what})"));
            }
        }
        let queue_family = family.unwrap_or(0) as u32;
        let timestamp_valid_bits = families.get(queue_family as usize).map(|f| f.timestamp_valid_bits).unwrap_or(0);
        out.push(Candidate {
            physical,
            info: DeviceInfo {
                index,
                name,
                device_type: props.device_type,
                api_version: props.api_version,
                driver: driver.trim().to_string(),
                limits: props.limits,
                memory,
                queue_family,
                timestamp_valid_bits,
            },
            problems,
        });
    }
    Ok(out)
}

fn matches_selector(info: &DeviceInfo, selector: &str) -> bool {
    match selector.trim().parse::<usize>() {
        Ok(index) => info.index == index,
        Err(_) => info.name.to_lowercase().contains(&selector.trim().to_lowercase()),
    }
}

/// Picks a device: usable, matching the selector, best type first (discrete > integrated >
/// virtual > CPU), then enumeration order.
fn choose(candidates: &[Candidate], selector: Option<&str>) -> Result<usize> {
    if candidates.is_empty() {
        return Err(Error::NoVulkanDriver);
    }
    let best = candidates
        .iter()
        .enumerate()
        .filter(|(_, c)| c.problems.is_empty())
        .filter(|(_, c)| selector.is_none_or(|s| matches_selector(&c.info, s)))
        .min_by_key(|(i, c)| (device_type_rank(c.info.device_type), *i))
        .map(|(i, _)| i);
    best.ok_or_else(|| Error::NoSuitableDevice {
        selector: selector.map(str::to_string),
        refusals: candidates
            .iter()
            .map(|c| DeviceRefusal {
                index: c.info.index,
                name: c.info.name.clone(),
                reasons: if c.problems.is_empty() {
                    vec!["usable, but does not match the selector".into()]
                } else {
                    c.problems.clone()
                },
            })
            .collect(),
    })
}

/// Loads the Vulkan loader: `VKDVR_VULKAN_LOADER` (a path to the library) if set, else the
/// system's `libvulkan.so.1`.
fn load_entry() -> Result<ash::Entry> {
    match std::env::var_os("VKDVR_VULKAN_LOADER") {
        // SAFETY: loading a Vulkan loader library; its initialisation has no preconditions.
        Some(path) => unsafe { ash::Entry::load_from(&path) }
            .map_err(|e| Error::VulkanLoader(format!("{}: {e}", std::path::Path::new(&path).display()))),
        // SAFETY: as above, the system loader.
        None => unsafe { ash::Entry::load() }.map_err(|e| Error::VulkanLoader(e.to_string())),
    }
}

fn validation_layer_available(entry: &ash::Entry) -> Result<bool> {
    // SAFETY: entry is a loaded Vulkan loader.
    let layers = unsafe { entry.enumerate_instance_layer_properties() }.vk("vkEnumerateInstanceLayerProperties")?;
    Ok(layers.iter().any(|l| l.layer_name_as_c_str().is_ok_and(|n| n == VALIDATION_LAYER)))
}

const VALIDATION_LAYER: &CStr = c"VK_LAYER_KHRONOS_validation";

fn sync_validation_from_env() -> bool {
    std::env::var("VKDVR_SYNC_VALIDATION").is_ok_and(|v| v == "1")
}

/// An instance with its optional debug messenger; destroys both on drop. Used while a device
/// is chosen and then owned by [`GpuContext`].
struct InstanceGuard {
    entry: ash::Entry,
    instance: ash::Instance,
    debug: Option<(debug_utils::Instance, vk::DebugUtilsMessengerEXT)>,
    report: Box<ValidationReport>,
}

impl InstanceGuard {
    fn new(validation: Validation, sync_validation: bool) -> Result<Self> {
        let entry = load_entry()?;
        let use_layer = match validation {
            Validation::Off => false,
            Validation::IfAvailable => {
                let available = validation_layer_available(&entry)?;
                if !available {
                    log::warn!("validation requested but VK_LAYER_KHRONOS_validation is not installed");
                }
                available
            }
            Validation::Required => {
                if !validation_layer_available(&entry)? {
                    return Err(Error::ValidationLayerMissing);
                }
                true
            }
        };
        let app_name = CString::from(c"vkdvr");
        let app_info = vk::ApplicationInfo::default()
            .application_name(&app_name)
            .application_version(vk::make_api_version(0, 0, 1, 0))
            .engine_name(&app_name)
            .api_version(vk::API_VERSION_1_3);
        let layers = [VALIDATION_LAYER.as_ptr()];
        let extensions = [debug_utils::NAME.as_ptr()];
        let report = Box::<ValidationReport>::default();
        let severity = vk::DebugUtilsMessageSeverityFlagsEXT::ERROR
            | vk::DebugUtilsMessageSeverityFlagsEXT::WARNING
            | vk::DebugUtilsMessageSeverityFlagsEXT::INFO;
        let message_types = vk::DebugUtilsMessageTypeFlagsEXT::GENERAL
            | vk::DebugUtilsMessageTypeFlagsEXT::VALIDATION
            | vk::DebugUtilsMessageTypeFlagsEXT::PERFORMANCE;
        let mut messenger_info = vk::DebugUtilsMessengerCreateInfoEXT::default()
            .message_severity(severity)
            .message_type(message_types)
            .pfn_user_callback(Some(debug_callback))
            .user_data(&*report as *const ValidationReport as *mut c_void);
        // Synchronization validation on top of the core checks (the tests want both).
        let enables = [vk::ValidationFeatureEnableEXT::SYNCHRONIZATION_VALIDATION];
        let mut validation_features = vk::ValidationFeaturesEXT::default().enabled_validation_features(&enables);
        let mut create_info = vk::InstanceCreateInfo::default().application_info(&app_info);
        if use_layer {
            create_info = create_info
                .enabled_layer_names(&layers)
                .enabled_extension_names(&extensions)
                .push_next(&mut messenger_info);
            if sync_validation || sync_validation_from_env() {
                create_info = create_info.push_next(&mut validation_features);
            }
        }
        // SAFETY: create_info and everything it points to live until the call returns.
        let instance = unsafe { entry.create_instance(&create_info, None) }.map_err(|result| match result {
            // The loader reports a missing ICD this way.
            vk::Result::ERROR_INCOMPATIBLE_DRIVER => Error::NoVulkanDriver,
            result => Error::Vulkan { call: "vkCreateInstance", result },
        })?;
        let mut guard = Self { entry, instance, debug: None, report };
        if use_layer {
            let loader = debug_utils::Instance::new(&guard.entry, &guard.instance);
            let info = vk::DebugUtilsMessengerCreateInfoEXT::default()
                .message_severity(severity)
                .message_type(message_types)
                .pfn_user_callback(Some(debug_callback))
                .user_data(&*guard.report as *const ValidationReport as *mut c_void);
            // SAFETY: the report the callback writes to is boxed and outlives the messenger.
            let messenger =
                unsafe { loader.create_debug_utils_messenger(&info, None) }.vk("vkCreateDebugUtilsMessengerEXT")?;
            guard.debug = Some((loader, messenger));
        }
        Ok(guard)
    }
}

impl Drop for InstanceGuard {
    fn drop(&mut self) {
        // SAFETY: every object created from the instance (the device) is destroyed before this
        // runs: GpuContext destroys its device first.
        unsafe {
            if let Some((loader, messenger)) = self.debug.take() {
                loader.destroy_debug_utils_messenger(messenger, None);
            }
            self.instance.destroy_instance(None);
        }
    }
}

/// Lists every device, why each is or is not usable, and which would be chosen.
pub fn list_devices(options: &ContextOptions) -> Result<Vec<DeviceReport>> {
    let guard = InstanceGuard::new(Validation::Off, false)?;
    let candidates = inspect_devices(&guard.instance)?;
    let chosen = choose(&candidates, options.device_selector.as_deref()).ok();
    Ok(candidates
        .iter()
        .enumerate()
        .map(|(i, c)| DeviceReport {
            index: c.info.index,
            name: c.info.name.clone(),
            device_type: c.info.type_name().into(),
            api_version: version_string(c.info.api_version),
            driver: c.info.driver.clone(),
            problems: c.problems.clone(),
            chosen: chosen == Some(i),
        })
        .collect())
}

/// The Vulkan context: instance, device, one compute queue and a command pool.
///
/// Every GPU resource holds an `Arc<GpuContext>`, so the device outlives everything created
/// from it; `Drop` waits for the device to go idle before destroying it.
pub struct GpuContext {
    /// The logical device.
    pub(crate) device: ash::Device,
    /// The compute (and transfer) queue, with the command pool; a mutex because submission
    /// to a queue must be externally synchronized.
    pub(crate) submission: Mutex<Submission>,
    /// The chosen physical device.
    pub(crate) physical: vk::PhysicalDevice,
    /// What the renderer knows about it.
    pub(crate) info: DeviceInfo,
    /// The upload/readback policy.
    pub(crate) transfer: TransferMode,
    /// Instance, messenger and the validation report; dropped after the device.
    instance: InstanceGuard,
}

/// The queue and the pool its command buffers come from.
pub(crate) struct Submission {
    pub(crate) queue: vk::Queue,
    pub(crate) command_pool: vk::CommandPool,
}

impl GpuContext {
    /// Creates the context.
    pub fn new(options: &ContextOptions) -> Result<std::sync::Arc<Self>> {
        let instance = InstanceGuard::new(options.validation, options.sync_validation)?;
        let candidates = inspect_devices(&instance.instance)?;
        let chosen = choose(&candidates, options.device_selector.as_deref())?;
        let Candidate { physical, info, .. } = &candidates[chosen];
        let (physical, info) = (*physical, info.clone());

        let priorities = [1.0f32];
        let queue_infos =
            [vk::DeviceQueueCreateInfo::default().queue_family_index(info.queue_family).queue_priorities(&priorities)];
        let mut features13 = vk::PhysicalDeviceVulkan13Features::default().synchronization2(true);
        let mut features12 = vk::PhysicalDeviceVulkan12Features::default();
        let create_info = vk::DeviceCreateInfo::default()
            .queue_create_infos(&queue_infos)
            .push_next(&mut features13)
            .push_next(&mut features12);
        // SAFETY: physical belongs to this instance; the create info is valid and live.
        let device = unsafe { instance.instance.create_device(physical, &create_info, None) }.vk("vkCreateDevice")?;
        // SAFETY: the family and index were requested above.
        let queue = unsafe { device.get_device_queue(info.queue_family, 0) };
        let pool_info = vk::CommandPoolCreateInfo::default()
            .queue_family_index(info.queue_family)
            .flags(vk::CommandPoolCreateFlags::TRANSIENT | vk::CommandPoolCreateFlags::RESET_COMMAND_BUFFER);
        // SAFETY: valid device and create info.
        let command_pool = match unsafe { device.create_command_pool(&pool_info, None) } {
            Ok(pool) => pool,
            Err(result) => {
                // SAFETY: nothing was created from the device yet.
                unsafe { device.destroy_device(None) };
                return Err(Error::Vulkan { call: "vkCreateCommandPool", result });
            }
        };
        log::info!("using device [{}] {} ({}, {})", info.index, info.name, info.type_name(), info.driver);
        Ok(std::sync::Arc::new(Self {
            device,
            submission: Mutex::new(Submission { queue, command_pool }),
            physical,
            info,
            transfer: options.transfer,
            instance,
        }))
    }

    /// The chosen device.
    pub fn device_info(&self) -> &DeviceInfo {
        &self.info
    }

    /// Validation messages counted so far (all zero when validation is off).
    pub fn validation_report(&self) -> &ValidationReport {
        &self.instance.report
    }

    /// True when the validation layer is loaded.
    pub fn validation_enabled(&self) -> bool {
        self.instance.debug.is_some()
    }

    /// The transfer policy in force.
    pub fn transfer_mode(&self) -> TransferMode {
        self.transfer
    }

    pub(crate) fn instance(&self) -> &ash::Instance {
        &self.instance.instance
    }
}

impl Drop for GpuContext {
    fn drop(&mut self) {
        // SAFETY: resources hold Arc<GpuContext>, so none is alive now; after idle nothing is
        // executing, and the pool and device are destroyed in reverse creation order.
        unsafe {
            let _ = self.device.device_wait_idle();
            if let Ok(submission) = self.submission.get_mut() {
                self.device.destroy_command_pool(submission.command_pool, None);
            }
            self.device.destroy_device(None);
        }
    }
}

impl std::fmt::Debug for GpuContext {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("GpuContext").field("device", &self.info.name).finish_non_exhaustive()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn candidate(index: usize, t: vk::PhysicalDeviceType, problems: Vec<String>) -> Candidate {
        Candidate {
            physical: vk::PhysicalDevice::null(),
            info: DeviceInfo {
                index,
                name: format!("dev{index} {}", device_type_name(t)),
                device_type: t,
                api_version: vk::API_VERSION_1_3,
                driver: String::new(),
                limits: vk::PhysicalDeviceLimits::default(),
                memory: vk::PhysicalDeviceMemoryProperties::default(),
                queue_family: 0,
                timestamp_valid_bits: 64,
            },
            problems,
        }
    }

    #[test]
    fn choice_prefers_discrete_and_honours_selectors() {
        let c = vec![
            candidate(0, vk::PhysicalDeviceType::CPU, vec![]),
            candidate(1, vk::PhysicalDeviceType::DISCRETE_GPU, vec!["no synchronization2".into()]),
            candidate(2, vk::PhysicalDeviceType::INTEGRATED_GPU, vec![]),
            candidate(3, vk::PhysicalDeviceType::DISCRETE_GPU, vec![]),
        ];
        assert_eq!(choose(&c, None).unwrap(), 3);
        assert_eq!(choose(&c, Some("0")).unwrap(), 0);
        assert_eq!(choose(&c, Some("INTEGRATED")).unwrap(), 2);
        let err = choose(&c, Some("1")).unwrap_err().to_string();
        assert!(err.contains("no synchronization2") && err.contains("matching `1`"), "{err}");
        assert!(matches!(choose(&[], None), Err(Error::NoVulkanDriver)));
    }
}
