//! Buffers with their own memory.

use std::sync::Arc;

use ash::vk;

use crate::error::{Error, Result, VkContext};
use crate::vk::context::GpuContext;
use crate::vk::memory::{Allocation, MemoryLocation};

/// A buffer and its dedicated memory. Field order matters: the buffer is destroyed (in
/// `Drop`) before `allocation` frees the memory it is bound to.
pub struct Buffer {
    ctx: Arc<GpuContext>,
    pub(crate) buffer: vk::Buffer,
    pub(crate) size: u64,
    pub(crate) allocation: Allocation,
}

impl Buffer {
    /// Creates a buffer of `size` bytes.
    pub fn new(
        ctx: &Arc<GpuContext>,
        size: u64,
        usage: vk::BufferUsageFlags,
        location: MemoryLocation,
        what: &str,
    ) -> Result<Self> {
        if size == 0 {
            return Err(Error::InvalidSettings(format!("{what}: zero-sized buffer")));
        }
        let info = vk::BufferCreateInfo::default().size(size).usage(usage).sharing_mode(vk::SharingMode::EXCLUSIVE);
        // SAFETY: valid device and create info.
        let buffer = unsafe { ctx.device.create_buffer(&info, None) }.vk("vkCreateBuffer")?;
        // SAFETY: buffer was just created from this device.
        let requirements = unsafe { ctx.device.get_buffer_memory_requirements(buffer) };
        let bind = Allocation::new(ctx, requirements, location, what).and_then(|allocation| {
            // SAFETY: fresh memory of the required size and type, offset 0.
            unsafe { ctx.device.bind_buffer_memory(buffer, allocation.memory, 0) }.vk("vkBindBufferMemory")?;
            Ok(allocation)
        });
        match bind {
            Ok(allocation) => {
                ctx.name_object(buffer, what);
                Ok(Self { ctx: ctx.clone(), buffer, size, allocation })
            }
            Err(e) => {
                // SAFETY: the buffer is unused; destroy the half-built object.
                unsafe { ctx.device.destroy_buffer(buffer, None) };
                Err(e)
            }
        }
    }

    /// The Vulkan handle.
    pub fn handle(&self) -> vk::Buffer {
        self.buffer
    }

    /// Size in bytes, as asked for.
    pub fn size(&self) -> u64 {
        self.size
    }

    /// True when the host can map this buffer.
    pub fn is_host_visible(&self) -> bool {
        self.allocation.is_mapped()
    }

    /// Copies `bytes` to the start of a host-visible buffer and flushes.
    pub fn write_bytes(&mut self, bytes: &[u8]) -> Result<()> {
        self.write_with(|mapped| {
            if bytes.len() > mapped.len() {
                return Err(Error::InvalidSettings(format!(
                    "{} bytes do not fit a {}-byte buffer",
                    bytes.len(),
                    mapped.len()
                )));
            }
            mapped[..bytes.len()].copy_from_slice(bytes);
            Ok(())
        })
    }

    /// Lets `write` fill the mapping of a host-visible buffer in place (no intermediate copy),
    /// then flushes. Call only when no pending submission reads the buffer.
    pub fn write_with<T>(&mut self, write: impl FnOnce(&mut [u8]) -> Result<T>) -> Result<T> {
        let size = self.size as usize;
        let mapped = self
            .allocation
            .mapped_mut()
            .ok_or_else(|| Error::Unsupported("write to a buffer that is not host-visible".into()))?;
        let value = write(&mut mapped[..size])?;
        self.allocation.flush()?;
        Ok(value)
    }

    /// Invalidates and returns the first `size` bytes of a host-visible buffer. Call only
    /// after the fence of the submission that wrote it.
    pub fn read_bytes(&self) -> Result<&[u8]> {
        self.allocation.invalidate()?;
        let mapped = self
            .allocation
            .mapped()
            .ok_or_else(|| Error::Unsupported("read of a buffer that is not host-visible".into()))?;
        Ok(&mapped[..self.size as usize])
    }
}

impl Drop for Buffer {
    fn drop(&mut self) {
        // SAFETY: every submission using the buffer has been waited on; the memory is freed
        // after this, when `allocation` drops.
        unsafe { self.ctx.device.destroy_buffer(self.buffer, None) };
        self.ctx.forget_object(vk::Handle::as_raw(self.buffer));
    }
}
