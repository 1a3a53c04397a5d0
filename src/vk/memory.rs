//! Memory-type selection and dedicated allocations.
//!
//! Every buffer and image gets its own `VkDeviceMemory` (a dedicated allocation). A renderer
//! with a handful of large resources gains nothing from sub-allocation, and one allocation per
//! resource keeps ownership obvious.

use std::sync::Arc;

use ash::vk;

use crate::error::{Error, Result, VkContext};
use crate::vk::context::GpuContext;

/// Where a resource's memory should live.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MemoryLocation {
    /// Device-local; the host cannot map it (unless the device is unified).
    Device,
    /// Host-visible, for staging, readback and uniforms; device-local too if available.
    Host,
}

/// Picks a memory type allowed by `type_bits` that has `required`, preferring `preferred`.
pub fn find_memory_type(
    memory: &vk::PhysicalDeviceMemoryProperties,
    type_bits: u32,
    required: vk::MemoryPropertyFlags,
    preferred: vk::MemoryPropertyFlags,
) -> Option<u32> {
    let types = &memory.memory_types[..memory.memory_type_count as usize];
    let allowed = |i: usize, flags: vk::MemoryPropertyFlags| type_bits & (1 << i) != 0 && flags.contains(required);
    types
        .iter()
        .enumerate()
        .find(|(i, t)| allowed(*i, t.property_flags) && t.property_flags.contains(preferred))
        .or_else(|| types.iter().enumerate().find(|(i, t)| allowed(*i, t.property_flags)))
        .map(|(i, _)| i as u32)
}

/// A dedicated allocation, mapped for its lifetime when host-visible.
pub struct Allocation {
    ctx: Arc<GpuContext>,
    pub(crate) memory: vk::DeviceMemory,
    pub(crate) size: u64,
    mapped: Option<std::ptr::NonNull<u8>>,
    coherent: bool,
}

// SAFETY: the mapped pointer is only dereferenced through &self/&mut self methods, and device
// memory may be accessed from any thread.
unsafe impl Send for Allocation {}
unsafe impl Sync for Allocation {}

impl Allocation {
    /// Allocates memory for `requirements` at `location`, refusing sizes beyond the heap.
    pub fn new(
        ctx: &Arc<GpuContext>,
        requirements: vk::MemoryRequirements,
        location: MemoryLocation,
        what: &str,
    ) -> Result<Self> {
        let (required, preferred) = match location {
            MemoryLocation::Device => (vk::MemoryPropertyFlags::DEVICE_LOCAL, vk::MemoryPropertyFlags::empty()),
            MemoryLocation::Host => (
                vk::MemoryPropertyFlags::HOST_VISIBLE,
                vk::MemoryPropertyFlags::HOST_COHERENT | vk::MemoryPropertyFlags::HOST_CACHED,
            ),
        };
        let memory_props = &ctx.info.memory;
        let index = find_memory_type(memory_props, requirements.memory_type_bits, required, preferred)
            .or_else(|| {
                // Device-local is a preference for device resources, not a requirement.
                (location == MemoryLocation::Device).then(|| {
                    find_memory_type(
                        memory_props,
                        requirements.memory_type_bits,
                        vk::MemoryPropertyFlags::empty(),
                        vk::MemoryPropertyFlags::empty(),
                    )
                })?
            })
            .ok_or_else(|| Error::Unsupported(format!("no memory type for {what} ({location:?})")))?;
        let memory_type = memory_props.memory_types[index as usize];
        let heap = memory_props.memory_heaps[memory_type.heap_index as usize];
        if requirements.size > heap.size {
            return Err(Error::TooLarge {
                what: what.to_string(),
                asked: format!("{} bytes", requirements.size),
                limit: format!("{} bytes (memory heap {})", heap.size, memory_type.heap_index),
            });
        }
        let info = vk::MemoryAllocateInfo::default().allocation_size(requirements.size).memory_type_index(index);
        // SAFETY: valid device; type index and size come from the device's own properties.
        let memory = unsafe { ctx.device.allocate_memory(&info, None) }.map_err(|result| match result {
            vk::Result::ERROR_OUT_OF_DEVICE_MEMORY | vk::Result::ERROR_OUT_OF_HOST_MEMORY => Error::TooLarge {
                what: what.to_string(),
                asked: format!("{} bytes", requirements.size),
                limit: format!("what vkAllocateMemory could provide ({result})"),
            },
            result => Error::Vulkan { call: "vkAllocateMemory", result },
        })?;
        let flags = memory_type.property_flags;
        let mut allocation = Self {
            ctx: ctx.clone(),
            memory,
            size: requirements.size,
            mapped: None,
            coherent: flags.contains(vk::MemoryPropertyFlags::HOST_COHERENT),
        };
        if flags.contains(vk::MemoryPropertyFlags::HOST_VISIBLE) {
            // SAFETY: host-visible memory, not yet mapped, whole range.
            let ptr = unsafe { ctx.device.map_memory(memory, 0, vk::WHOLE_SIZE, vk::MemoryMapFlags::empty()) }
                .vk("vkMapMemory")?;
            allocation.mapped = std::ptr::NonNull::new(ptr as *mut u8);
        }
        Ok(allocation)
    }

    /// The mapped bytes, if host-visible. Call [`Allocation::invalidate`] first when reading
    /// what the device wrote and [`Allocation::flush`] after writing.
    pub fn mapped_mut(&mut self) -> Option<&mut [u8]> {
        // SAFETY: the mapping covers `size` bytes and lives as long as self; &mut self makes
        // this the only host view.
        self.mapped.map(|p| unsafe { std::slice::from_raw_parts_mut(p.as_ptr(), self.size as usize) })
    }

    /// Read-only view of the mapping.
    pub fn mapped(&self) -> Option<&[u8]> {
        // SAFETY: as above, shared.
        self.mapped.map(|p| unsafe { std::slice::from_raw_parts(p.as_ptr(), self.size as usize) })
    }

    /// True when host writes and device writes need no flush/invalidate.
    pub fn is_coherent(&self) -> bool {
        self.coherent
    }

    /// True when the memory is mapped.
    pub fn is_mapped(&self) -> bool {
        self.mapped.is_some()
    }

    /// Makes device writes visible to the host (no-op for coherent memory). Call after the
    /// fence of the submission that wrote.
    pub fn invalidate(&self) -> Result<()> {
        if self.coherent || self.mapped.is_none() {
            return Ok(());
        }
        let range = vk::MappedMemoryRange::default().memory(self.memory).offset(0).size(vk::WHOLE_SIZE);
        // SAFETY: the memory is mapped; WHOLE_SIZE from offset 0 satisfies the atom alignment.
        unsafe { self.ctx.device.invalidate_mapped_memory_ranges(&[range]) }.vk("vkInvalidateMappedMemoryRanges")
    }

    /// Makes host writes visible to the device (no-op for coherent memory).
    pub fn flush(&self) -> Result<()> {
        if self.coherent || self.mapped.is_none() {
            return Ok(());
        }
        let range = vk::MappedMemoryRange::default().memory(self.memory).offset(0).size(vk::WHOLE_SIZE);
        // SAFETY: as for invalidate.
        unsafe { self.ctx.device.flush_mapped_memory_ranges(&[range]) }.vk("vkFlushMappedMemoryRanges")
    }
}

impl Drop for Allocation {
    fn drop(&mut self) {
        // SAFETY: the owner destroyed the buffer or image bound to this memory first (field
        // order), and the device is idle for it (every submission is waited on).
        unsafe {
            if self.mapped.is_some() {
                self.ctx.device.unmap_memory(self.memory);
            }
            self.ctx.device.free_memory(self.memory, None);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn memory_type_preference_and_fallback() {
        let mut props = vk::PhysicalDeviceMemoryProperties { memory_type_count: 3, ..Default::default() };
        props.memory_types[0].property_flags = vk::MemoryPropertyFlags::DEVICE_LOCAL;
        props.memory_types[1].property_flags = vk::MemoryPropertyFlags::HOST_VISIBLE;
        props.memory_types[2].property_flags =
            vk::MemoryPropertyFlags::HOST_VISIBLE | vk::MemoryPropertyFlags::HOST_COHERENT;
        let host = vk::MemoryPropertyFlags::HOST_VISIBLE;
        let coherent = vk::MemoryPropertyFlags::HOST_COHERENT;
        assert_eq!(find_memory_type(&props, 0b111, host, coherent), Some(2));
        assert_eq!(find_memory_type(&props, 0b011, host, coherent), Some(1));
        assert_eq!(find_memory_type(&props, 0b001, host, coherent), None);
        assert_eq!(find_memory_type(&props, 0b111, vk::MemoryPropertyFlags::DEVICE_LOCAL, host), Some(0));
    }
}
