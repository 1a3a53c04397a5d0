//! Images with their views and memory, and samplers.

use std::sync::Arc;

use ash::vk;

use crate::error::{Error, Result, VkContext};
use crate::vk::context::GpuContext;
use crate::vk::memory::{Allocation, MemoryLocation};

/// What an image is created for.
#[derive(Debug, Clone, Copy)]
pub struct ImageDesc {
    /// 1D, 2D or 3D.
    pub image_type: vk::ImageType,
    /// Texel format.
    pub format: vk::Format,
    /// Size (unused dimensions 1).
    pub extent: vk::Extent3D,
    /// Usage flags.
    pub usage: vk::ImageUsageFlags,
    /// OPTIMAL (the default) or LINEAR (for direct host access).
    pub tiling: vk::ImageTiling,
    /// Memory placement; LINEAR images for host access use [`MemoryLocation::Host`].
    pub location: MemoryLocation,
}

/// An image, a view of all of it, and its dedicated memory. Destroyed view first, then
/// image, then memory (field `allocation` drops last).
pub struct Image {
    ctx: Arc<GpuContext>,
    pub(crate) image: vk::Image,
    pub(crate) view: vk::ImageView,
    pub(crate) desc: ImageDesc,
    pub(crate) allocation: Allocation,
}

fn view_type(t: vk::ImageType) -> vk::ImageViewType {
    match t {
        vk::ImageType::TYPE_1D => vk::ImageViewType::TYPE_1D,
        vk::ImageType::TYPE_2D => vk::ImageViewType::TYPE_2D,
        _ => vk::ImageViewType::TYPE_3D,
    }
}

/// The limit on one dimension of an image of this type.
pub fn max_dimension(limits: &vk::PhysicalDeviceLimits, t: vk::ImageType) -> (u32, &'static str) {
    match t {
        vk::ImageType::TYPE_1D => (limits.max_image_dimension1_d, "maxImageDimension1D"),
        vk::ImageType::TYPE_2D => (limits.max_image_dimension2_d, "maxImageDimension2D"),
        _ => (limits.max_image_dimension3_d, "maxImageDimension3D"),
    }
}

impl Image {
    /// Checks the device can create `desc` (format features for the tiling, dimension limits,
    /// `vkGetPhysicalDeviceImageFormatProperties`), without creating anything.
    pub fn check_supported(ctx: &GpuContext, desc: &ImageDesc, what: &str) -> Result<()> {
        let (limit, limit_name) = max_dimension(&ctx.info.limits, desc.image_type);
        let e = desc.extent;
        if e.width.max(e.height).max(e.depth) > limit {
            return Err(Error::TooLarge {
                what: what.to_string(),
                asked: format!("{}x{}x{}", e.width, e.height, e.depth),
                limit: format!("{limit_name} = {limit}"),
            });
        }
        // SAFETY: valid physical device from this instance.
        let props = unsafe {
            ctx.instance().get_physical_device_image_format_properties(
                ctx.physical,
                desc.format,
                desc.image_type,
                desc.tiling,
                desc.usage,
                vk::ImageCreateFlags::empty(),
            )
        };
        match props {
            Ok(p) => {
                let m = p.max_extent;
                if e.width > m.width || e.height > m.height || e.depth > m.depth {
                    return Err(Error::TooLarge {
                        what: what.to_string(),
                        asked: format!("{}x{}x{}", e.width, e.height, e.depth),
                        limit: format!(
                            "{}x{}x{} for {:?} {:?} images",
                            m.width, m.height, m.depth, desc.format, desc.tiling
                        ),
                    });
                }
                Ok(())
            }
            Err(vk::Result::ERROR_FORMAT_NOT_SUPPORTED) => Err(Error::Unsupported(format!(
                "{what}: {:?} {:?} {:?} images with usage {:?}",
                desc.format, desc.image_type, desc.tiling, desc.usage
            ))),
            Err(result) => Err(Error::Vulkan { call: "vkGetPhysicalDeviceImageFormatProperties", result }),
        }
    }

    /// Creates the image, its memory and a view of the whole image. Initial layout is
    /// PREINITIALIZED for linear images (so host writes survive the first transition) and
    /// UNDEFINED otherwise.
    pub fn new(ctx: &Arc<GpuContext>, desc: ImageDesc, what: &str) -> Result<Self> {
        Self::check_supported(ctx, &desc, what)?;
        let initial_layout = if desc.tiling == vk::ImageTiling::LINEAR {
            vk::ImageLayout::PREINITIALIZED
        } else {
            vk::ImageLayout::UNDEFINED
        };
        let info = vk::ImageCreateInfo::default()
            .image_type(desc.image_type)
            .format(desc.format)
            .extent(desc.extent)
            .mip_levels(1)
            .array_layers(1)
            .samples(vk::SampleCountFlags::TYPE_1)
            .tiling(desc.tiling)
            .usage(desc.usage)
            .sharing_mode(vk::SharingMode::EXCLUSIVE)
            .initial_layout(initial_layout);
        // SAFETY: support was checked above; the create info is valid.
        let image = unsafe { ctx.device.create_image(&info, None) }.vk("vkCreateImage")?;
        // SAFETY: image was just created from this device.
        let requirements = unsafe { ctx.device.get_image_memory_requirements(image) };
        let allocation = match Allocation::new(ctx, requirements, desc.location, what).and_then(|a| {
            // SAFETY: fresh memory of the required size and type.
            unsafe { ctx.device.bind_image_memory(image, a.memory, 0) }.vk("vkBindImageMemory")?;
            Ok(a)
        }) {
            Ok(a) => a,
            Err(e) => {
                // SAFETY: unused image; clean up the half-built object.
                unsafe { ctx.device.destroy_image(image, None) };
                return Err(e);
            }
        };
        let view_info = vk::ImageViewCreateInfo::default()
            .image(image)
            .view_type(view_type(desc.image_type))
            .format(desc.format)
            .subresource_range(color_range());
        // SAFETY: image is bound to memory; the view covers its one level and layer.
        let view = match unsafe { ctx.device.create_image_view(&view_info, None) } {
            Ok(v) => v,
            Err(result) => {
                // SAFETY: unused image.
                unsafe { ctx.device.destroy_image(image, None) };
                return Err(Error::Vulkan { call: "vkCreateImageView", result });
            }
        };
        ctx.name_object(image, what);
        ctx.name_object(view, what);
        Ok(Self { ctx: ctx.clone(), image, view, desc, allocation })
    }

    /// The Vulkan handle.
    pub fn handle(&self) -> vk::Image {
        self.image
    }

    /// The view of the whole image.
    pub fn view(&self) -> vk::ImageView {
        self.view
    }

    /// What the image was created as.
    pub fn desc(&self) -> &ImageDesc {
        &self.desc
    }

    /// Row and depth pitch of a linear image, from `vkGetImageSubresourceLayout`.
    pub fn linear_layout(&self) -> vk::SubresourceLayout {
        let sub = vk::ImageSubresource { aspect_mask: vk::ImageAspectFlags::COLOR, mip_level: 0, array_layer: 0 };
        // SAFETY: called only for LINEAR images (callers check); valid subresource.
        unsafe { self.ctx.device.get_image_subresource_layout(self.image, sub) }
    }

    /// The mapped memory of a host-visible linear image.
    pub(crate) fn allocation(&self) -> &Allocation {
        &self.allocation
    }

    /// Mutable mapped memory of a host-visible linear image.
    pub(crate) fn allocation_mut(&mut self) -> &mut Allocation {
        &mut self.allocation
    }
}

impl Drop for Image {
    fn drop(&mut self) {
        // SAFETY: no submission using the image is pending; view before image, memory after.
        unsafe {
            self.ctx.device.destroy_image_view(self.view, None);
            self.ctx.device.destroy_image(self.image, None);
        }
        self.ctx.forget_object(vk::Handle::as_raw(self.view));
        self.ctx.forget_object(vk::Handle::as_raw(self.image));
    }
}

/// The colour aspect, mip 0, layer 0.
pub fn color_range() -> vk::ImageSubresourceRange {
    vk::ImageSubresourceRange {
        aspect_mask: vk::ImageAspectFlags::COLOR,
        base_mip_level: 0,
        level_count: 1,
        base_array_layer: 0,
        layer_count: 1,
    }
}

/// A sampler.
pub struct Sampler {
    ctx: Arc<GpuContext>,
    pub(crate) sampler: vk::Sampler,
}

impl Sampler {
    /// A clamp-to-edge sampler with `filter` for both magnification and minification and
    /// normalized coordinates (texelFetch ignores the filter).
    pub fn clamped(ctx: &Arc<GpuContext>, filter: vk::Filter) -> Result<Self> {
        let info = vk::SamplerCreateInfo::default()
            .mag_filter(filter)
            .min_filter(filter)
            .mipmap_mode(vk::SamplerMipmapMode::NEAREST)
            .address_mode_u(vk::SamplerAddressMode::CLAMP_TO_EDGE)
            .address_mode_v(vk::SamplerAddressMode::CLAMP_TO_EDGE)
            .address_mode_w(vk::SamplerAddressMode::CLAMP_TO_EDGE)
            .max_lod(0.0);
        // SAFETY: valid device and create info.
        let sampler = unsafe { ctx.device.create_sampler(&info, None) }.vk("vkCreateSampler")?;
        ctx.name_object(sampler, &format!("{filter:?} clamp-to-edge sampler").to_lowercase());
        Ok(Self { ctx: ctx.clone(), sampler })
    }

    /// The Vulkan handle.
    pub fn handle(&self) -> vk::Sampler {
        self.sampler
    }
}

impl Drop for Sampler {
    fn drop(&mut self) {
        // SAFETY: no pending submission uses it.
        unsafe { self.ctx.device.destroy_sampler(self.sampler, None) };
        self.ctx.forget_object(vk::Handle::as_raw(self.sampler));
    }
}

/// Bytes per texel of the formats the renderer uses.
pub fn texel_size(format: vk::Format) -> Result<usize> {
    Ok(match format {
        vk::Format::R8_UNORM | vk::Format::R8_UINT => 1,
        vk::Format::R16_UNORM | vk::Format::R16_SFLOAT => 2,
        vk::Format::R32_SFLOAT => 4,
        vk::Format::R8G8B8A8_UNORM => 4,
        vk::Format::R16G16B16A16_SFLOAT | vk::Format::R16G16B16A16_UNORM => 8,
        vk::Format::R32G32B32A32_SFLOAT | vk::Format::R32G32B32A32_SINT => 16,
        other => return Err(Error::Unsupported(format!("texel size of {other:?}"))),
    })
}

/// Format features of `format` for `tiling`.
pub fn format_features(ctx: &GpuContext, format: vk::Format, tiling: vk::ImageTiling) -> vk::FormatFeatureFlags {
    // SAFETY: valid physical device.
    let p = unsafe { ctx.instance().get_physical_device_format_properties(ctx.physical, format) };
    match tiling {
        vk::ImageTiling::LINEAR => p.linear_tiling_features,
        _ => p.optimal_tiling_features,
    }
}
