//! The one error type of the library.
//!
//! Every fallible call returns [`Error`]. Vulkan failures keep the name of the call and the
//! `vk::Result`, so a failure on a user's machine can be matched against the specification.

use std::fmt;
use std::path::PathBuf;

use ash::vk;

/// Why one physical device was not chosen.
#[derive(Debug, Clone)]
pub struct DeviceRefusal {
    /// Index in `vkEnumeratePhysicalDevices` order.
    pub index: usize,
    /// `deviceName` as the driver reports it.
    pub name: String,
    /// Every reason the device is unusable (empty when it was only passed over by a selector).
    pub reasons: Vec<String>,
}

impl fmt::Display for DeviceRefusal {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "[{}] {}: {}", self.index, self.name, self.reasons.join("; "))
    }
}

/// The library's error type.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// The Vulkan loader (`libvulkan.so.1`) could not be loaded.
    #[error(
        "the Vulkan loader could not be loaded ({0}); install it, e.g. `apt-get install libvulkan1 mesa-vulkan-drivers` \
         (mesa-vulkan-drivers provides lavapipe, a CPU driver)"
    )]
    VulkanLoader(String),

    /// The loader works but no driver (ICD) reported a physical device.
    #[error(
        "no Vulkan driver found: the loader reported no physical device; install a driver, e.g. \
         `apt-get install mesa-vulkan-drivers` for lavapipe (CPU), or your GPU vendor's driver"
    )]
    NoVulkanDriver,

    /// Devices exist but none is usable (or none matched the selector).
    #[error("no suitable Vulkan device{}: {}", selector.as_ref().map(|s| format!(" matching `{s}`")).unwrap_or_default(),
        refusals.iter().map(|r| r.to_string()).collect::<Vec<_>>().join(" | "))]
    NoSuitableDevice {
        /// The device selector that was in force, if any.
        selector: Option<String>,
        /// Why each device was refused.
        refusals: Vec<DeviceRefusal>,
    },

    /// Validation was required but the Khronos validation layer is not installed.
    #[error(
        "the Khronos validation layer (VK_LAYER_KHRONOS_validation) is not installed; \
         install it, e.g. `apt-get install vulkan-validationlayers`, or turn validation off"
    )]
    ValidationLayerMissing,

    /// A Vulkan call failed.
    #[error("{call} failed: {result}")]
    Vulkan {
        /// The Vulkan entry point that failed.
        call: &'static str,
        /// What it returned.
        result: vk::Result,
    },

    /// The device lacks a format feature, limit or memory type the renderer needs.
    #[error("unsupported by the device: {0}")]
    Unsupported(String),

    /// A resource would exceed a device limit; nothing was allocated.
    #[error("{what} is too large for the device: asked for {asked}, the limit is {limit}")]
    TooLarge {
        /// What was being created.
        what: String,
        /// The size asked for, in words.
        asked: String,
        /// The limit, with its name.
        limit: String,
    },

    /// A volume is malformed (dimensions, spacing, voxel count, non-finite values).
    #[error("invalid volume: {0}")]
    InvalidVolume(String),

    /// A transfer function is malformed.
    #[error("invalid transfer function: {0}")]
    InvalidTransferFunction(String),

    /// A camera is degenerate (eye on the target, up parallel to the view, bad field of view).
    #[error("invalid camera: {0}")]
    InvalidCamera(String),

    /// Render settings are out of range.
    #[error("invalid render settings: {0}")]
    InvalidSettings(String),

    /// An environment variable the library reads holds a value it does not know.
    #[error("environment variable {name} = `{value}`: use {expected}")]
    InvalidEnvironment {
        /// The variable.
        name: &'static str,
        /// Its value.
        value: String,
        /// The values it may have.
        expected: &'static str,
    },

    /// A scene file could not be understood.
    #[error("scene file {}: {problem}", path.display())]
    SceneFile {
        /// The file.
        path: PathBuf,
        /// What is wrong with it.
        problem: String,
    },

    /// A volume file could not be read or understood.
    #[error("volume file {}: {problem}", path.display())]
    VolumeFile {
        /// The file.
        path: PathBuf,
        /// What is wrong with it.
        problem: String,
    },

    /// A transfer-function file could not be read or understood.
    #[error("transfer-function file {}: {problem}", path.display())]
    TransferFunctionFile {
        /// The file.
        path: PathBuf,
        /// What is wrong with it.
        problem: String,
    },

    /// Reading or writing a file failed.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The operating system's error.
        source: std::io::Error,
    },

    /// Encoding an output image failed.
    #[error("writing image {}: {problem}", path.display())]
    ImageOutput {
        /// The file.
        path: PathBuf,
        /// What the encoder said.
        problem: String,
    },

    /// A host application's Vulkan objects lack what the renderer needs
    /// ([`crate::vk::GpuContext::adopt`]).
    #[error("the host's Vulkan device cannot run vkdvr: {}", reasons.join("; "))]
    HostDeviceRefused {
        /// Every reason, in words.
        reasons: Vec<String>,
    },

    /// A frame cannot be recorded as asked: the target image or command buffer is not one the
    /// renderer can use.
    #[error("cannot record the frame: {0}")]
    InvalidFrameTarget(String),

    /// No step of the ladder [`crate::render::choose_step`] may try has an estimated error
    /// within the budget. The estimate includes early termination's bias (its pilot does not
    /// terminate), which no step removes.
    #[error(
        "the step error budget {budget:.3e} is not reached: at {finest_multiple}x the scene's step, the finest \
         tried, the estimated RMSE is {estimate:.3e} (early termination's bias, which no step removes, may be above \
         the budget: a lower [render] early_termination, or a larger budget, may reach it)"
    )]
    StepErrorNotReached {
        /// The budget asked for.
        budget: f64,
        /// The finest multiple of the scene's step tried.
        finest_multiple: f64,
        /// Its estimated error.
        estimate: f64,
    },

    /// The pipeline-cache file could not be read or written.
    #[error("pipeline cache {}: {problem}", path.display())]
    PipelineCache {
        /// The file.
        path: PathBuf,
        /// What went wrong.
        problem: String,
    },

    /// A shader module embedded at build time is not valid SPIR-V.
    #[error("embedded shader {name} is not valid SPIR-V: {problem}")]
    Shader {
        /// The shader's file name.
        name: &'static str,
        /// What is wrong.
        problem: String,
    },
}

/// The library's result type.
pub type Result<T, E = Error> = std::result::Result<T, E>;

/// Adds the name of the failing Vulkan call to a `vk::Result`.
pub(crate) trait VkContext<T> {
    fn vk(self, call: &'static str) -> Result<T>;
}

impl<T> VkContext<T> for std::result::Result<T, vk::Result> {
    fn vk(self, call: &'static str) -> Result<T> {
        self.map_err(|result| Error::Vulkan { call, result })
    }
}
