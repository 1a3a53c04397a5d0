//! A device that presents to a window: an instance with the platform's surface extensions, the
//! window's surface, and a device with `VK_KHR_swapchain` whose queue family both computes and
//! presents to that surface.
//!
//! [`GpuContext::new`](crate::vk::GpuContext::new) makes a headless instance and device; a viewer needs the surface before
//! it can choose a device (a device that cannot present to it is no use), so it creates its own
//! here and hands it to [`GpuContext::adopt`](crate::vk::GpuContext::adopt) — the renderer then runs on it like on any host's.

use ash::{khr, vk};
use raw_window_handle::{RawDisplayHandle, RawWindowHandle};

use crate::error::{Result, VkContext};
use crate::vk::context::{
    choose, inspect_device, Candidate, ContextOptions, DeviceInfo, HostVulkan, InstanceGuard, ValidationReport,
};

/// Instance, surface and device of a window. Destroys them in reverse order on drop, after
/// waiting for the device to go idle; everything made from the device (the adopted
/// [`GpuContext`](crate::vk::GpuContext), swapchains, frame synchronization) must be dropped
/// first, and the window must outlive it.
pub struct PresentDevice {
    /// Surface functions (`VK_KHR_surface`).
    surface_fns: khr::surface::Instance,
    /// The window's surface.
    surface: vk::SurfaceKHR,
    /// The chosen physical device.
    physical: vk::PhysicalDevice,
    /// The logical device, with `VK_KHR_swapchain` and synchronization2.
    device: ash::Device,
    /// A family with compute that can present to the surface.
    queue_family: u32,
    /// Its queue: the renderer's setup work, the frames and the presents all go here.
    queue: vk::Queue,
    /// What the renderer's device inspection found.
    info: DeviceInfo,
    /// Instance, messenger and validation report; dropped last.
    instance: InstanceGuard,
}

/// Destroys the surface if the device cannot be made (the guard drops the instance).
struct SurfaceGuard<'a> {
    fns: &'a khr::surface::Instance,
    surface: vk::SurfaceKHR,
}

impl Drop for SurfaceGuard<'_> {
    fn drop(&mut self) {
        // SAFETY: nothing was created from the surface.
        unsafe { self.fns.destroy_surface(self.surface, None) };
    }
}

impl PresentDevice {
    /// Creates the instance (validation as `options` say), the window's surface and the best
    /// device that can present to it and run the renderer. A device that cannot present is
    /// refused with the reason ([`crate::Error::NoSuitableDevice`]).
    ///
    /// # Safety
    ///
    /// `display` and `window` are valid handles of a window that outlives the returned device.
    pub unsafe fn new(options: &ContextOptions, display: RawDisplayHandle, window: RawWindowHandle) -> Result<Self> {
        let extensions = ash_window::enumerate_required_extensions(display)
            .vk("vkEnumerateInstanceExtensionProperties (surface)")?;
        let instance = InstanceGuard::new(options.validation, options.sync_validation, extensions)?;
        let surface_fns = khr::surface::Instance::new(&instance.entry, &instance.instance);
        // SAFETY: the caller guarantees the handles; the instance has the surface extensions
        // ash-window asked for.
        let surface = unsafe { ash_window::create_surface(&instance.entry, &instance.instance, display, window, None) }
            .vk("vkCreateSurfaceKHR")?;
        let guard = SurfaceGuard { fns: &surface_fns, surface };
        let candidates = present_candidates(&instance.instance, &surface_fns, surface)?;
        let chosen = choose(&candidates, options.device_selector.as_deref())?;
        let Candidate { physical, info, .. } = &candidates[chosen];
        let (physical, info) = (*physical, info.clone());

        let priorities = [1.0f32];
        let queue_infos =
            [vk::DeviceQueueCreateInfo::default().queue_family_index(info.queue_family).queue_priorities(&priorities)];
        let device_extensions = [khr::swapchain::NAME.as_ptr()];
        let mut features13 = vk::PhysicalDeviceVulkan13Features::default().synchronization2(true);
        let features = crate::vk::context::optional_features(&info);
        let create_info = vk::DeviceCreateInfo::default()
            .queue_create_infos(&queue_infos)
            .enabled_extension_names(&device_extensions)
            .enabled_features(&features)
            .push_next(&mut features13);
        // SAFETY: physical belongs to this instance and has the extension and the feature
        // (checked by `present_candidates`); the create info is live.
        let device = unsafe { instance.instance.create_device(physical, &create_info, None) }.vk("vkCreateDevice")?;
        std::mem::forget(guard);
        // SAFETY: the family and index were requested above.
        let queue = unsafe { device.get_device_queue(info.queue_family, 0) };
        log::info!("presenting on device [{}] {} ({}, {})", info.index, info.name, info.type_name(), info.driver);
        Ok(Self { surface_fns, surface, physical, device, queue_family: info.queue_family, queue, info, instance })
    }

    /// What [`GpuContext::adopt`](crate::vk::GpuContext::adopt) needs; the renderer never
    /// destroys these.
    pub fn handover(&self) -> HostVulkan {
        HostVulkan {
            instance: self.instance.instance.clone(),
            physical_device: self.physical,
            device: self.device.clone(),
            queue_family_index: self.queue_family,
            queue: self.queue,
            api_version: vk::API_VERSION_1_3,
            synchronization2_enabled: true,
            debug_utils_enabled: self.instance.debug_utils_enabled,
        }
    }

    /// The chosen device.
    pub fn device_info(&self) -> &DeviceInfo {
        &self.info
    }

    /// Validation messages counted on this instance, shared so that what the layer reports
    /// while the device and the instance are destroyed (objects left alive) is counted too.
    pub fn validation_report(&self) -> std::sync::Arc<ValidationReport> {
        self.instance.report.clone()
    }

    /// True when the validation layer is loaded.
    pub fn validation_enabled(&self) -> bool {
        self.instance.debug.is_some()
    }

    /// Waits until the device is idle (before resizing or tearing down).
    pub fn wait_idle(&self) -> Result<()> {
        // SAFETY: valid device; the queue is only used from this thread.
        unsafe { self.device.device_wait_idle() }.vk("vkDeviceWaitIdle")
    }

    pub(crate) fn device(&self) -> &ash::Device {
        &self.device
    }

    pub(crate) fn instance(&self) -> &ash::Instance {
        &self.instance.instance
    }

    pub(crate) fn physical(&self) -> vk::PhysicalDevice {
        self.physical
    }

    pub(crate) fn queue(&self) -> vk::Queue {
        self.queue
    }

    pub(crate) fn surface(&self) -> vk::SurfaceKHR {
        self.surface
    }

    pub(crate) fn surface_fns(&self) -> &khr::surface::Instance {
        &self.surface_fns
    }
}

impl Drop for PresentDevice {
    fn drop(&mut self) {
        // SAFETY: everything made from the device was dropped before (the owner's field
        // order); the device is idled, then destroyed before the surface, and the instance
        // (the guard) goes last.
        unsafe {
            let _ = self.device.device_wait_idle();
            self.device.destroy_device(None);
            self.surface_fns.destroy_surface(self.surface, None);
        }
    }
}

/// Every device, inspected as the renderer does, with the reasons it cannot present to
/// `surface` added: no `VK_KHR_swapchain`, or no family with compute that can present.
fn present_candidates(
    instance: &ash::Instance,
    surface_fns: &khr::surface::Instance,
    surface: vk::SurfaceKHR,
) -> Result<Vec<Candidate>> {
    // SAFETY: valid instance.
    let physicals = unsafe { instance.enumerate_physical_devices() }.vk("vkEnumeratePhysicalDevices")?;
    let mut candidates = Vec::new();
    for (index, &physical) in physicals.iter().enumerate() {
        // SAFETY: physical comes from this instance.
        let families = unsafe { instance.get_physical_device_queue_family_properties(physical) };
        let mut present_problems = Vec::new();
        let mut family = None;
        for (f, props) in families.iter().enumerate() {
            if !props.queue_flags.contains(vk::QueueFlags::COMPUTE) {
                continue;
            }
            // SAFETY: the family index is in range; surface belongs to this instance.
            let supported = unsafe { surface_fns.get_physical_device_surface_support(physical, f as u32, surface) }
                .vk("vkGetPhysicalDeviceSurfaceSupportKHR")?;
            if supported {
                family = Some(f as u32);
                break;
            }
        }
        if family.is_none() {
            present_problems.push("no queue family with compute can present to the window's surface".to_string());
        }
        // SAFETY: valid physical device.
        let extensions = unsafe { instance.enumerate_device_extension_properties(physical) }
            .vk("vkEnumerateDeviceExtensionProperties")?;
        let has_swapchain =
            extensions.iter().any(|e| e.extension_name_as_c_str().is_ok_and(|n| n == khr::swapchain::NAME));
        if !has_swapchain {
            present_problems.push(format!("no {}", khr::swapchain::NAME.to_string_lossy()));
        }
        let mut candidate = inspect_device(instance, index, physical, family);
        candidate.problems.extend(present_problems);
        candidates.push(candidate);
    }
    Ok(candidates)
}

impl std::fmt::Debug for PresentDevice {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("PresentDevice").field("device", &self.info.name).finish_non_exhaustive()
    }
}
