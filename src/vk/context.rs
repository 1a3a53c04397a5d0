//! Entry, instance, debug messenger, physical-device choice, logical device and queue.

use std::ffi::{c_char, c_void, CStr, CString};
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
    /// A file the pipeline cache is loaded from (when it exists and was saved by this device
    /// and driver) and saved to when the context is dropped, so the next run skips the shader
    /// compilation of every pipeline it has seen (`VKDVR_PIPELINE_CACHE`).
    pub pipeline_cache: Option<std::path::PathBuf>,
}

impl Default for ContextOptions {
    fn default() -> Self {
        Self {
            validation: Validation::Off,
            device_selector: None,
            transfer: TransferMode::Auto,
            sync_validation: false,
            pipeline_cache: None,
        }
    }
}

impl ContextOptions {
    /// Options from the environment: `VKDVR_VALIDATION=1` (validation if installed;
    /// `=required` to insist), `VKDVR_DEVICE` (index or name substring), `VKDVR_TRANSFER`
    /// (`auto`, `staged`, `direct`), `VKDVR_SYNC_VALIDATION=1` (synchronization validation),
    /// `VKDVR_PIPELINE_CACHE` (a pipeline-cache file). A value of `VKDVR_VALIDATION`,
    /// `VKDVR_TRANSFER` or `VKDVR_SYNC_VALIDATION` it does not know (one that is not UTF-8
    /// included) is an error, as the flags' are: ignoring a typo would run without the
    /// validation or the transfer mode asked for.
    pub fn from_env() -> Result<Self> {
        let mut options = Self::from_vars(env_value)?;
        options.sync_validation = sync_validation_from_env()?;
        options.pipeline_cache = std::env::var_os("VKDVR_PIPELINE_CACHE").filter(|s| !s.is_empty()).map(Into::into);
        Ok(options)
    }

    /// The validation, device and transfer options of the variables `var` gives.
    fn from_vars(var: impl Fn(&str) -> Option<String>) -> Result<Self> {
        let mut options = Self::default();
        let bad = |name, value: &str, expected| Error::InvalidEnvironment { name, value: value.into(), expected };
        if let Some(v) = var("VKDVR_VALIDATION") {
            options.validation = match v.as_str() {
                "" | "0" | "off" | "false" => Validation::Off,
                "1" | "on" | "true" => Validation::IfAvailable,
                "required" | "2" => Validation::Required,
                other => return Err(bad("VKDVR_VALIDATION", other, "1 (on, true), required (2) or 0 (off, false)")),
            };
        }
        options.device_selector = var("VKDVR_DEVICE").filter(|s| !s.is_empty());
        if let Some(v) = var("VKDVR_TRANSFER") {
            options.transfer = match v.as_str() {
                "" | "auto" => TransferMode::Auto,
                "staged" => TransferMode::Staged,
                "direct" => TransferMode::Direct,
                other => return Err(bad("VKDVR_TRANSFER", other, "auto, staged or direct")),
            };
        }
        Ok(options)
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
    // the Arc<ValidationReport> held by the instance guard (and a host), which outlives the
    // messenger and the instance.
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
    /// `vendorID`, for the pipeline-cache header.
    pub vendor_id: u32,
    /// `deviceID`, for the pipeline-cache header.
    pub device_id: u32,
    /// `pipelineCacheUUID`: a cache saved by another driver build is not loaded.
    pub pipeline_cache_uuid: [u8; 16],
    /// `shaderStorageImageExtendedFormats`, supported and enabled on the device: shaders may
    /// declare storage images of formats such as `rgba16` (the `_storage16` builds read the
    /// neighbour-packed copy of a 16-bit volume so, render/plan.rs: `storage_volume`).
    pub storage_extended_formats: bool,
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

pub(crate) struct Candidate {
    pub(crate) physical: vk::PhysicalDevice,
    pub(crate) info: DeviceInfo,
    pub(crate) problems: Vec<String>,
}

pub(crate) fn version_string(v: u32) -> String {
    format!("{}.{}.{}", vk::api_version_major(v), vk::api_version_minor(v), vk::api_version_patch(v))
}

/// Inspects every physical device: its properties and every reason it is unusable.
fn inspect_devices(instance: &ash::Instance) -> Result<Vec<Candidate>> {
    // SAFETY: instance is valid; the returned handles live as long as it does.
    let physicals = unsafe { instance.enumerate_physical_devices() }.vk("vkEnumeratePhysicalDevices")?;
    Ok(physicals.iter().enumerate().map(|(index, &physical)| inspect_device(instance, index, physical, None)).collect())
}

/// One physical device's properties and every reason it is unusable. `queue_family`: the
/// family to use (a host's), or `None` to pick the first with compute.
pub(crate) fn inspect_device(
    instance: &ash::Instance,
    index: usize,
    physical: vk::PhysicalDevice,
    queue_family: Option<u32>,
) -> Candidate {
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
    let storage_extended_formats = features2.features.shader_storage_image_extended_formats == vk::TRUE;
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
    let family = match queue_family {
        Some(f) => match families.get(f as usize) {
            Some(p) if p.queue_flags.contains(vk::QueueFlags::COMPUTE) => Some(f as usize),
            Some(p) => {
                problems.push(format!("queue family {f} has no compute ({:?})", p.queue_flags));
                None
            }
            None => {
                problems.push(format!("queue family {f} does not exist ({} families)", families.len()));
                None
            }
        },
        // Prefer a compute queue without graphics (an async compute family) only if nothing
        // else; a universal queue is the common, best-tested path.
        None => {
            let f = families.iter().position(|f| f.queue_flags.contains(vk::QueueFlags::COMPUTE));
            if f.is_none() {
                problems.push("no compute queue".into());
            }
            f
        }
    };
    for &(format, feature, what) in REQUIRED_FORMATS {
        // SAFETY: valid physical device.
        let fp = unsafe { instance.get_physical_device_format_properties(physical, format) };
        if !fp.optimal_tiling_features.contains(feature) {
            problems.push(format!("{format:?} lacks {feature:?} (needed for {what})"));
        }
    }
    let queue_family = family.unwrap_or(0) as u32;
    let timestamp_valid_bits = families.get(queue_family as usize).map(|f| f.timestamp_valid_bits).unwrap_or(0);
    Candidate {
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
            vendor_id: props.vendor_id,
            device_id: props.device_id,
            pipeline_cache_uuid: props.pipeline_cache_uuid,
            storage_extended_formats,
        },
        problems,
    }
}

/// The core features the renderer enables where the device has them (each one's user falls
/// back without it): storage images of the extended formats.
pub(crate) fn optional_features(info: &DeviceInfo) -> vk::PhysicalDeviceFeatures {
    vk::PhysicalDeviceFeatures::default().shader_storage_image_extended_formats(info.storage_extended_formats)
}

fn matches_selector(info: &DeviceInfo, selector: &str) -> bool {
    match selector.trim().parse::<usize>() {
        Ok(index) => info.index == index,
        Err(_) => info.name.to_lowercase().contains(&selector.trim().to_lowercase()),
    }
}

/// Picks a device: usable, matching the selector, best type first (discrete > integrated >
/// virtual > CPU), then enumeration order.
pub(crate) fn choose(candidates: &[Candidate], selector: Option<&str>) -> Result<usize> {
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

/// A variable's value; one that is not UTF-8 comes back lossily converted (with U+FFFD), so it
/// is refused as a value no option knows instead of being taken for an unset variable.
fn env_value(name: &str) -> Option<String> {
    std::env::var_os(name).map(|v| v.to_string_lossy().into_owned())
}

/// `VKDVR_SYNC_VALIDATION`, read as `VKDVR_VALIDATION`'s on/off values are.
fn sync_validation_from_env() -> Result<bool> {
    sync_validation_from(env_value("VKDVR_SYNC_VALIDATION"))
}

fn sync_validation_from(value: Option<String>) -> Result<bool> {
    match value.as_deref() {
        None | Some("" | "0" | "off" | "false") => Ok(false),
        Some("1" | "on" | "true") => Ok(true),
        Some(other) => Err(Error::InvalidEnvironment {
            name: "VKDVR_SYNC_VALIDATION",
            value: other.into(),
            expected: "1 (on, true) or 0 (off, false)",
        }),
    }
}

/// An instance with its optional debug messenger; destroys both on drop. Used while a device
/// is chosen and then owned by [`GpuContext`].
pub(crate) struct InstanceGuard {
    pub(crate) entry: ash::Entry,
    pub(crate) instance: ash::Instance,
    /// `VK_EXT_debug_utils` is enabled (with the layer, or on its own where the loader has it).
    pub(crate) debug_utils_enabled: bool,
    pub(crate) debug: Option<(debug_utils::Instance, vk::DebugUtilsMessengerEXT)>,
    /// Shared, so a host can read it after the instance is gone (messages at destruction).
    pub(crate) report: std::sync::Arc<ValidationReport>,
}

impl InstanceGuard {
    /// `extensions`: instance extensions on top of debug utils (a presenting host's surface
    /// extensions); the loader refuses the instance if one is missing.
    pub(crate) fn new(validation: Validation, sync_validation: bool, extensions: &[*const c_char]) -> Result<Self> {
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
        let mut extensions = extensions.to_vec();
        if use_layer {
            extensions.push(debug_utils::NAME.as_ptr());
        }
        let report = std::sync::Arc::<ValidationReport>::default();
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
        // Debug utils for object names and pass labels, even without the layer, where the loader
        // offers it.
        // SAFETY: entry is a loaded Vulkan loader.
        let instance_extensions = unsafe { entry.enumerate_instance_extension_properties(None) }.unwrap_or_default();
        let debug_utils_available =
            instance_extensions.iter().any(|e| e.extension_name_as_c_str().is_ok_and(|n| n == debug_utils::NAME));
        let debug_utils_enabled = use_layer || debug_utils_available;
        if debug_utils_enabled && !use_layer {
            extensions.push(debug_utils::NAME.as_ptr());
        }
        let mut create_info =
            vk::InstanceCreateInfo::default().application_info(&app_info).enabled_extension_names(&extensions);
        if use_layer {
            create_info = create_info.enabled_layer_names(&layers).push_next(&mut messenger_info);
            if sync_validation || sync_validation_from_env()? {
                create_info = create_info.push_next(&mut validation_features);
            }
        }
        // SAFETY: create_info and everything it points to live until the call returns.
        let instance = unsafe { entry.create_instance(&create_info, None) }.map_err(|result| match result {
            // The loader reports a missing ICD this way.
            vk::Result::ERROR_INCOMPATIBLE_DRIVER => Error::NoVulkanDriver,
            result => Error::Vulkan { call: "vkCreateInstance", result },
        })?;
        let mut guard = Self { entry, instance, debug_utils_enabled, debug: None, report };
        if use_layer {
            let loader = debug_utils::Instance::new(&guard.entry, &guard.instance);
            let info = vk::DebugUtilsMessengerCreateInfoEXT::default()
                .message_severity(severity)
                .message_type(message_types)
                .pfn_user_callback(Some(debug_callback))
                .user_data(&*guard.report as *const ValidationReport as *mut c_void);
            // SAFETY: the report the callback writes to is shared (Arc) and outlives the messenger.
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
    let guard = InstanceGuard::new(Validation::Off, false, &[])?;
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

/// The Vulkan objects of a host application that embeds the renderer
/// ([`GpuContext::adopt`]). The renderer uses them and never destroys them.
#[derive(Clone)]
pub struct HostVulkan {
    /// The host's instance (its function table; the renderer queries device properties with it).
    pub instance: ash::Instance,
    /// The physical device the host's device was created on.
    pub physical_device: vk::PhysicalDevice,
    /// The host's logical device.
    pub device: ash::Device,
    /// The family of `queue`; it must support compute.
    pub queue_family_index: u32,
    /// The queue the renderer submits its setup work to (uploads, table builds). Submission to
    /// a queue must be externally synchronized: the host must not submit to it from another
    /// thread while a renderer call runs.
    pub queue: vk::Queue,
    /// The `apiVersion` the host's instance was created with (the renderer needs 1.3).
    pub api_version: u32,
    /// Whether the host enabled `synchronization2` (`VkPhysicalDeviceVulkan13Features`) when it
    /// created the device: the renderer records only synchronization2 barriers. Vulkan cannot be
    /// asked which features a device was created with, so the host states it.
    pub synchronization2_enabled: bool,
    /// Whether the instance was created with `VK_EXT_debug_utils`: the renderer then names its
    /// objects and labels its passes for the host's validation messages and capture tools.
    pub debug_utils_enabled: bool,
}

/// Who owns the instance and the device.
enum Owner {
    /// The renderer created them ([`GpuContext::new`]) and destroys them.
    Renderer(InstanceGuard),
    /// A host application did ([`GpuContext::adopt`]); only its instance table is kept.
    Host(ash::Instance),
}

/// The Vulkan context: instance, device, one compute queue, a command pool and a pipeline
/// cache.
///
/// Every GPU resource holds an `Arc<GpuContext>`, so the device outlives everything created
/// from it. An owned context's `Drop` waits for the device to go idle before destroying it; an
/// adopted one destroys only what the renderer created (its pool and pipeline cache).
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
    /// Every pipeline is created through it, so a variant built once (or loaded from the file)
    /// skips the driver's shader compilation.
    pub(crate) pipeline_cache: vk::PipelineCache,
    /// Where the pipeline cache is saved on drop, if anywhere.
    pipeline_cache_path: Option<std::path::PathBuf>,
    /// Object names by raw handle, for traces; set as debug-utils names too when available.
    names: Mutex<std::collections::HashMap<u64, String>>,
    /// Debug-utils device functions (object names, command labels), when the instance has
    /// `VK_EXT_debug_utils`.
    debug_utils: Option<debug_utils::Device>,
    /// Setup submissions collected for a frame's trace, while a renderer asks.
    pub(crate) setup_capture: Mutex<Option<Vec<crate::vk::record::SetupWork>>>,
    /// Instance, messenger and the validation report (owned), or the host's instance; dropped
    /// after the device.
    instance: Owner,
}

/// The queue and the pool its command buffers come from.
pub(crate) struct Submission {
    pub(crate) queue: vk::Queue,
    pub(crate) command_pool: vk::CommandPool,
}

/// The largest pipeline-cache file read (1 GiB): lavapipe's cache of every variant this
/// renderer builds is a few MB, and a GPU driver's not far more.
const MAX_PIPELINE_CACHE_FILE_BYTES: u64 = 1 << 30;

/// The cache file's bytes, or None (logged) when there is none to load: missing, not a regular
/// file (a FIFO would block the read, a device such as `/dev/zero` grow it without bound),
/// larger than [`MAX_PIPELINE_CACHE_FILE_BYTES`], or unreadable. A cache is an optimisation, so
/// each of these starts empty rather than failing.
fn read_pipeline_cache_file(path: &std::path::Path) -> Option<Vec<u8>> {
    crate::cache_file::read_cache_file(path, MAX_PIPELINE_CACHE_FILE_BYTES).unwrap_or_else(|why| {
        log::warn!("pipeline cache {}: {why}; starting empty", path.display());
        None
    })
}

/// Bytes of `VkPipelineCacheHeaderVersionOne`.
const PIPELINE_CACHE_HEADER_BYTES: usize = 32;

/// The initial data of the pipeline cache: the file's contents when its header names this
/// device and driver build (vendor, device, `pipelineCacheUUID`), else nothing — a stale or
/// foreign cache is ignored with a log line, as drivers may not check it themselves.
fn pipeline_cache_data(path: &std::path::Path, info: &DeviceInfo) -> Vec<u8> {
    let Some(data) = read_pipeline_cache_file(path) else {
        return Vec::new();
    };
    let word = |i: usize| data.get(4 * i..4 * i + 4).map(|b| u32::from_le_bytes([b[0], b[1], b[2], b[3]]));
    let header_ok = data.len() >= PIPELINE_CACHE_HEADER_BYTES
        && word(0) == Some(PIPELINE_CACHE_HEADER_BYTES as u32)
        && word(1) == Some(vk::PipelineCacheHeaderVersion::ONE.as_raw() as u32)
        && word(2) == Some(info.vendor_id)
        && word(3) == Some(info.device_id)
        && data[16..32] == info.pipeline_cache_uuid;
    if header_ok {
        data
    } else {
        log::info!("pipeline cache {} is for another device or driver; starting empty", path.display());
        Vec::new()
    }
}

fn create_pipeline_cache(device: &ash::Device, initial: &[u8]) -> Result<vk::PipelineCache> {
    let info = vk::PipelineCacheCreateInfo::default().initial_data(initial);
    // SAFETY: valid device; the initial data's header was checked against this device.
    unsafe { device.create_pipeline_cache(&info, None) }.vk("vkCreatePipelineCache")
}

impl GpuContext {
    /// Creates the context: its own instance (with the validation layer as `options` say),
    /// the best usable device, one compute queue.
    pub fn new(options: &ContextOptions) -> Result<std::sync::Arc<Self>> {
        let instance = InstanceGuard::new(options.validation, options.sync_validation, &[])?;
        let candidates = inspect_devices(&instance.instance)?;
        let chosen = choose(&candidates, options.device_selector.as_deref())?;
        let Candidate { physical, info, .. } = &candidates[chosen];
        let (physical, info) = (*physical, info.clone());

        let priorities = [1.0f32];
        let queue_infos =
            [vk::DeviceQueueCreateInfo::default().queue_family_index(info.queue_family).queue_priorities(&priorities)];
        let mut features13 = vk::PhysicalDeviceVulkan13Features::default().synchronization2(true);
        let mut features12 = vk::PhysicalDeviceVulkan12Features::default();
        let features = optional_features(&info);
        let create_info = vk::DeviceCreateInfo::default()
            .queue_create_infos(&queue_infos)
            .enabled_features(&features)
            .push_next(&mut features13)
            .push_next(&mut features12);
        // SAFETY: physical belongs to this instance; the create info is valid and live.
        let device = unsafe { instance.instance.create_device(physical, &create_info, None) }.vk("vkCreateDevice")?;
        // SAFETY: the family and index were requested above.
        let queue = unsafe { device.get_device_queue(info.queue_family, 0) };
        let cache_path = options.pipeline_cache.clone();
        let parts = Self::create_parts(&device, &info, cache_path.as_deref());
        let (command_pool, pipeline_cache) = match parts {
            Ok(p) => p,
            Err(e) => {
                // SAFETY: nothing else was created from the device.
                unsafe { device.destroy_device(None) };
                return Err(e);
            }
        };
        log::info!("using device [{}] {} ({}, {})", info.index, info.name, info.type_name(), info.driver);
        let debug_utils = instance.debug_utils_enabled.then(|| debug_utils::Device::new(&instance.instance, &device));
        let ctx = std::sync::Arc::new(Self {
            device,
            submission: Mutex::new(Submission { queue, command_pool }),
            physical,
            info,
            transfer: options.transfer,
            pipeline_cache,
            pipeline_cache_path: cache_path,
            names: Mutex::new(std::collections::HashMap::new()),
            debug_utils,
            setup_capture: Mutex::new(None),
            instance: Owner::Renderer(instance),
        });
        ctx.name_own_objects(queue, command_pool, pipeline_cache);
        Ok(ctx)
    }

    /// Adopts a host application's instance, device and queue: checks that they can run the
    /// renderer (Vulkan 1.3 on the instance and the device, synchronization2 enabled, a
    /// compute queue family, the formats the renderer samples and writes) and refuses with every
    /// reason otherwise ([`Error::HostDeviceRefused`]). The renderer creates its own command
    /// pool and pipeline cache on the device and destroys only those; the host's objects must
    /// outlive the context (and every resource and renderer made from it).
    ///
    /// There is no validation report: the host's debug messenger, if any, gets the messages.
    pub fn adopt(host: HostVulkan, options: &ContextOptions) -> Result<std::sync::Arc<Self>> {
        let Candidate { mut info, mut problems, .. } =
            inspect_device(&host.instance, 0, host.physical_device, Some(host.queue_family_index));
        // What the host enabled is not known: only what every device has is used.
        info.storage_extended_formats = false;
        if host.api_version < vk::API_VERSION_1_3 {
            problems.push(format!("the instance was created for Vulkan {} < 1.3", version_string(host.api_version)));
        }
        if !host.synchronization2_enabled {
            problems.push("synchronization2 was not enabled on the device".into());
        }
        if host.queue == vk::Queue::null() {
            problems.push("the queue handle is null".into());
        }
        if !problems.is_empty() {
            return Err(Error::HostDeviceRefused { reasons: problems });
        }
        let cache_path = options.pipeline_cache.clone();
        let (command_pool, pipeline_cache) = Self::create_parts(&host.device, &info, cache_path.as_deref())?;
        log::info!("adopted the host's device {} ({}, {})", info.name, info.type_name(), info.driver);
        let debug_utils = host.debug_utils_enabled.then(|| debug_utils::Device::new(&host.instance, &host.device));
        let ctx = std::sync::Arc::new(Self {
            names: Mutex::new(std::collections::HashMap::new()),
            debug_utils,
            setup_capture: Mutex::new(None),
            device: host.device,
            submission: Mutex::new(Submission { queue: host.queue, command_pool }),
            physical: host.physical_device,
            info,
            transfer: options.transfer,
            pipeline_cache,
            pipeline_cache_path: cache_path,
            instance: Owner::Host(host.instance),
        });
        // The host's queue keeps the host's name; the renderer names only its own objects.
        ctx.name_own_objects(vk::Queue::null(), command_pool, pipeline_cache);
        Ok(ctx)
    }

    /// The command pool for the queue's family and the pipeline cache (from the file, if any).
    fn create_parts(
        device: &ash::Device,
        info: &DeviceInfo,
        cache_path: Option<&std::path::Path>,
    ) -> Result<(vk::CommandPool, vk::PipelineCache)> {
        let pool_info = vk::CommandPoolCreateInfo::default()
            .queue_family_index(info.queue_family)
            .flags(vk::CommandPoolCreateFlags::TRANSIENT | vk::CommandPoolCreateFlags::RESET_COMMAND_BUFFER);
        // SAFETY: valid device and create info.
        let command_pool = unsafe { device.create_command_pool(&pool_info, None) }.vk("vkCreateCommandPool")?;
        let initial = cache_path.map(|p| pipeline_cache_data(p, info)).unwrap_or_default();
        match create_pipeline_cache(device, &initial).or_else(|e| {
            // A driver may still reject data whose header matched; start empty then.
            if initial.is_empty() {
                Err(e)
            } else {
                log::warn!("the driver rejected the saved pipeline cache ({e}); starting empty");
                create_pipeline_cache(device, &[])
            }
        }) {
            Ok(cache) => Ok((command_pool, cache)),
            Err(e) => {
                // SAFETY: the pool is unused.
                unsafe { device.destroy_command_pool(command_pool, None) };
                Err(e)
            }
        }
    }

    /// The chosen device.
    pub fn device_info(&self) -> &DeviceInfo {
        &self.info
    }

    /// The logical device (the host's, for an adopted context), for recording the host's own
    /// commands around the renderer's. Do not destroy it or objects the renderer made.
    pub fn device(&self) -> &ash::Device {
        &self.device
    }

    /// Names `handle` (for traces, and as its debug-utils object name when available).
    pub(crate) fn name_object<H: vk::Handle + Copy>(&self, handle: H, name: &str) {
        if let Some(debug) = &self.debug_utils {
            if let Ok(c_name) = CString::new(name) {
                let info = vk::DebugUtilsObjectNameInfoEXT::default().object_handle(handle).object_name(&c_name);
                // SAFETY: the handle is a live object of this device; the name lives until the
                // call returns. A failure only loses the name.
                let _ = unsafe { debug.set_debug_utils_object_name(&info) };
            }
        }
        if let Ok(mut names) = self.names.lock() {
            names.insert(handle.as_raw(), name.to_string());
        }
    }

    /// Debug names of the context's own objects (a null queue is left alone).
    fn name_own_objects(&self, queue: vk::Queue, pool: vk::CommandPool, cache: vk::PipelineCache) {
        if queue != vk::Queue::null() {
            self.name_object(queue, "vkdvr compute queue");
        }
        self.name_object(pool, "vkdvr command pool");
        self.name_object(cache, "vkdvr pipeline cache");
    }

    /// Forgets the name of a destroyed object.
    pub(crate) fn forget_object(&self, raw: u64) {
        if let Ok(mut names) = self.names.lock() {
            names.remove(&raw);
        }
    }

    /// The name an object was given, or its handle in hex.
    pub fn object_name(&self, raw: u64) -> String {
        self.names.lock().ok().and_then(|n| n.get(&raw).cloned()).unwrap_or_else(|| format!("0x{raw:x}"))
    }

    /// Debug-utils device functions, when the instance has the extension.
    pub(crate) fn debug_utils(&self) -> Option<&debug_utils::Device> {
        self.debug_utils.as_ref()
    }

    /// The queue family the renderer submits to; command buffers that frames are recorded into
    /// must come from a pool of this family.
    pub fn queue_family_index(&self) -> u32 {
        self.info.queue_family
    }

    /// Validation messages counted so far (all zero when validation is off or the context is
    /// adopted).
    pub fn validation_report(&self) -> &ValidationReport {
        static EMPTY: std::sync::OnceLock<ValidationReport> = std::sync::OnceLock::new();
        match &self.instance {
            Owner::Renderer(guard) => &guard.report,
            Owner::Host(_) => EMPTY.get_or_init(ValidationReport::default),
        }
    }

    /// True when the renderer loaded the validation layer itself.
    pub fn validation_enabled(&self) -> bool {
        matches!(&self.instance, Owner::Renderer(guard) if guard.debug.is_some())
    }

    /// True for a context made by [`GpuContext::adopt`].
    pub fn is_adopted(&self) -> bool {
        matches!(self.instance, Owner::Host(_))
    }

    /// The transfer policy in force.
    pub fn transfer_mode(&self) -> TransferMode {
        self.transfer
    }

    pub(crate) fn instance(&self) -> &ash::Instance {
        match &self.instance {
            Owner::Renderer(guard) => &guard.instance,
            Owner::Host(instance) => instance,
        }
    }

    /// The pipeline cache's contents (`vkGetPipelineCacheData`), to save.
    pub fn pipeline_cache_data(&self) -> Result<Vec<u8>> {
        // SAFETY: the cache belongs to this device; pipeline creation is not concurrent with
        // this call (pipelines are made through `&mut` renderers on this thread, and the
        // cache is internally synchronized by the driver for reads).
        unsafe { self.device.get_pipeline_cache_data(self.pipeline_cache) }.vk("vkGetPipelineCacheData")
    }

    /// Writes the pipeline cache to `path` (through a temporary file, so a concurrent reader
    /// never sees half a cache).
    pub fn save_pipeline_cache(&self, path: &std::path::Path) -> Result<()> {
        let fail = |problem: String| Error::PipelineCache { path: path.to_path_buf(), problem };
        let data = self.pipeline_cache_data()?;
        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir).map_err(|e| fail(e.to_string()))?;
        }
        let tmp = path.with_extension(format!("tmp{}", std::process::id()));
        std::fs::write(&tmp, &data).map_err(|e| fail(e.to_string()))?;
        std::fs::rename(&tmp, path).map_err(|e| fail(e.to_string()))
    }
}

impl Drop for GpuContext {
    fn drop(&mut self) {
        if let Some(path) = self.pipeline_cache_path.take() {
            if let Err(e) = self.save_pipeline_cache(&path) {
                log::warn!("{e}");
            }
        }
        // SAFETY: resources hold Arc<GpuContext>, so none is alive now. An owned device is
        // idled and destroyed after its pool and cache; on an adopted device the host keeps
        // its work in flight and its device, and only the renderer's own objects go (the host
        // waits for the frames it submitted before dropping the renderer: the contract of
        // `GpuContext::adopt`).
        unsafe {
            let owned = matches!(self.instance, Owner::Renderer(_));
            if owned {
                let _ = self.device.device_wait_idle();
            }
            if let Ok(submission) = self.submission.get_mut() {
                self.device.destroy_command_pool(submission.command_pool, None);
            }
            self.device.destroy_pipeline_cache(self.pipeline_cache, None);
            if owned {
                self.device.destroy_device(None);
            }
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

    /// A FIFO or a directory given as the cache starts an empty cache instead of blocking or
    /// failing; a missing file is simply no cache; a regular file is read whole.
    #[test]
    fn pipeline_cache_files_are_read_only_when_regular() {
        let dir = std::env::temp_dir().join(format!("vkdvr-cache-test-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let fifo = dir.join("fifo");
        let _ = std::fs::remove_file(&fifo);
        let made = std::process::Command::new("mkfifo").arg(&fifo).status().map(|s| s.success()).unwrap_or(false);
        if made {
            assert_eq!(read_pipeline_cache_file(&fifo), None);
        }
        assert_eq!(read_pipeline_cache_file(&dir), None);
        assert_eq!(read_pipeline_cache_file(&dir.join("missing")), None);
        let file = dir.join("cache.bin");
        std::fs::write(&file, [1u8, 2, 3]).unwrap();
        assert_eq!(read_pipeline_cache_file(&file), Some(vec![1, 2, 3]));
        std::fs::remove_dir_all(&dir).unwrap();
    }

    /// Known values set the options; an unknown one is an error naming the variable, its value
    /// and the accepted values (the flags refuse theirs too).
    #[test]
    fn sync_validation_values_are_checked() {
        assert!(!sync_validation_from(None).unwrap());
        assert!(!sync_validation_from(Some("0".into())).unwrap());
        assert!(sync_validation_from(Some("1".into())).unwrap());
        assert!(sync_validation_from(Some("true".into())).unwrap());
        let err = sync_validation_from(Some("yes please".into())).unwrap_err().to_string();
        assert!(err.contains("VKDVR_SYNC_VALIDATION") && err.contains("yes please"), "{err}");
        // A value that is not UTF-8 arrives lossily converted, and no option knows U+FFFD.
        assert!(sync_validation_from(Some("\u{fffd}".into())).is_err());
    }

    #[test]
    fn environment_values_are_checked() {
        let vars = |pairs: &'static [(&'static str, &'static str)]| {
            move |name: &str| pairs.iter().find(|(n, _)| *n == name).map(|(_, v)| v.to_string())
        };
        let o =
            ContextOptions::from_vars(vars(&[("VKDVR_VALIDATION", "required"), ("VKDVR_TRANSFER", "staged")])).unwrap();
        assert_eq!((o.validation, o.transfer), (Validation::Required, TransferMode::Staged));
        let o = ContextOptions::from_vars(vars(&[("VKDVR_VALIDATION", "0"), ("VKDVR_TRANSFER", "")])).unwrap();
        assert_eq!((o.validation, o.transfer), (Validation::Off, TransferMode::Auto));
        let o = ContextOptions::from_vars(vars(&[("VKDVR_VALIDATION", "1"), ("VKDVR_TRANSFER", "direct")])).unwrap();
        assert_eq!((o.validation, o.transfer), (Validation::IfAvailable, TransferMode::Direct));
        for (pairs, needle) in [
            (&[("VKDVR_TRANSFER", "bogus")][..], "VKDVR_TRANSFER = `bogus`: use auto, staged or direct"),
            (&[("VKDVR_VALIDATION", "maybe")][..], "VKDVR_VALIDATION = `maybe`: use 1"),
        ] {
            let err = ContextOptions::from_vars(vars(pairs)).unwrap_err().to_string();
            assert!(err.contains(needle), "{err}");
        }
    }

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
                vendor_id: 0,
                device_id: 0,
                pipeline_cache_uuid: [0; 16],
                storage_extended_formats: false,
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
