//! Device buffers, all through gpu-allocator.
//!
//! Uploads and readbacks map the buffer directly when its memory is host-visible
//! (lavapipe and integrated GPUs: staging would only add a copy) and go through a
//! staging buffer and `vkCmdCopyBuffer` when it is not (discrete GPUs).

use super::context::{free_allocation, SharedAllocator};
use super::Context;
use crate::{Error, Result};
use ash::vk;
use gpu_allocator::vulkan::Allocation;
use gpu_allocator::MemoryLocation;

/// A storage buffer and its memory.
pub struct Buffer {
    /// The Vulkan handle, for descriptor writes and copies.
    pub raw: vk::Buffer,
    /// Size in bytes.
    pub size: u64,
    allocation: Option<Allocation>,
    device: ash::Device,
    allocator: SharedAllocator,
}

impl Buffer {
    /// A device buffer of `size` bytes (at least 16: Vulkan forbids empty buffers,
    /// and passes bind a placeholder where an input is absent).
    pub fn new(
        ctx: &Context,
        name: &str,
        size: u64,
        usage: vk::BufferUsageFlags,
        location: MemoryLocation,
    ) -> Result<Buffer> {
        let size = size.max(16);
        let usage = usage
            | vk::BufferUsageFlags::TRANSFER_SRC
            | vk::BufferUsageFlags::TRANSFER_DST
            | vk::BufferUsageFlags::UNIFORM_TEXEL_BUFFER;
        let d = &ctx.device;
        let raw = unsafe {
            d.create_buffer(
                &vk::BufferCreateInfo::default()
                    .size(size)
                    .usage(usage)
                    .sharing_mode(vk::SharingMode::EXCLUSIVE),
                None,
            )
        }
        .map_err(|e| Error::Gpu(format!("create buffer '{name}' ({size} bytes): {e}")))?;
        let req = unsafe { d.get_buffer_memory_requirements(raw) };
        let alloc = match ctx.allocate(name, req, location, true) {
            Ok(a) => a,
            Err(e) => {
                unsafe { d.destroy_buffer(raw, None) };
                return Err(e);
            }
        };
        unsafe { d.bind_buffer_memory(raw, alloc.memory(), alloc.offset()) }
            .map_err(|e| Error::Gpu(format!("bind memory of '{name}': {e}")))?;
        Ok(Buffer {
            raw,
            size,
            allocation: Some(alloc),
            device: d.clone(),
            allocator: ctx.allocator.clone(),
        })
    }

    /// A device-local storage buffer.
    pub fn storage(ctx: &Context, name: &str, size: u64) -> Result<Buffer> {
        Buffer::new(
            ctx,
            name,
            size,
            vk::BufferUsageFlags::STORAGE_BUFFER,
            MemoryLocation::GpuOnly,
        )
    }

    /// A device-local storage buffer filled with `data`.
    pub fn from_slice<T: bytemuck::Pod>(ctx: &Context, name: &str, data: &[T]) -> Result<Buffer> {
        Buffer::with_data(ctx, name, vk::BufferUsageFlags::STORAGE_BUFFER, data)
    }

    /// A device-local buffer for `usage` (vertex, index, …) filled with `data`.
    pub fn with_data<T: bytemuck::Pod>(
        ctx: &Context,
        name: &str,
        usage: vk::BufferUsageFlags,
        data: &[T],
    ) -> Result<Buffer> {
        let b = Buffer::new(
            ctx,
            name,
            std::mem::size_of_val(data) as u64,
            usage,
            MemoryLocation::GpuOnly,
        )?;
        b.write(ctx, data)?;
        Ok(b)
    }

    fn mapped(&self) -> Option<std::ptr::NonNull<std::ffi::c_void>> {
        self.allocation.as_ref().and_then(|a| a.mapped_ptr())
    }

    /// Copies `data` to the start of the buffer.
    pub fn write<T: bytemuck::Pod>(&self, ctx: &Context, data: &[T]) -> Result<()> {
        let bytes: &[u8] = bytemuck::cast_slice(data);
        if bytes.len() as u64 > self.size {
            return Err(Error::Gpu(format!(
                "upload of {} bytes into a {}-byte buffer",
                bytes.len(),
                self.size
            )));
        }
        if let Some(p) = self.mapped() {
            unsafe { std::ptr::copy_nonoverlapping(bytes.as_ptr(), p.as_ptr() as *mut u8, bytes.len()) };
            return Ok(());
        }
        let staging = Buffer::new(
            ctx,
            "staging-up",
            bytes.len() as u64,
            vk::BufferUsageFlags::empty(),
            MemoryLocation::CpuToGpu,
        )?;
        let p = staging
            .mapped()
            .ok_or_else(|| Error::Gpu("staging buffer is not host-visible".into()))?;
        unsafe { std::ptr::copy_nonoverlapping(bytes.as_ptr(), p.as_ptr() as *mut u8, bytes.len()) };
        ctx.submit_and_wait(|cb| unsafe {
            ctx.device.cmd_copy_buffer(
                cb,
                staging.raw,
                self.raw,
                &[vk::BufferCopy::default().size(bytes.len() as u64)],
            );
        })
    }

    /// Reads `count` elements from the start of the buffer. The caller has waited
    /// for the work that wrote it (every submit in odah waits on its fence).
    pub fn read<T: bytemuck::Pod + Default>(&self, ctx: &Context, count: usize) -> Result<Vec<T>> {
        let mut out = Vec::new();
        self.read_into(ctx, count, &mut out)?;
        Ok(out)
    }

    /// As [`Buffer::read`], into `out` (resized to `count`, its allocation
    /// kept). A caller that reads every batch should keep one: a fresh vector
    /// of a few hundred kB is fresh pages from the kernel, and their faults
    /// cost more than the copy (measured: 0.1–0.4 ms of `odah bench fk`'s
    /// 0.6 MB readback).
    pub fn read_into<T: bytemuck::Pod + Default>(&self, ctx: &Context, count: usize, out: &mut Vec<T>) -> Result<()> {
        let nbytes = (count * std::mem::size_of::<T>()) as u64;
        if nbytes > self.size {
            return Err(Error::Gpu(format!(
                "readback of {nbytes} bytes from a {}-byte buffer",
                self.size
            )));
        }
        out.resize(count, T::default());
        if nbytes == 0 {
            // Vulkan forbids a copy of zero bytes.
            return Ok(());
        }
        let dst: &mut [u8] = bytemuck::cast_slice_mut(&mut out[..count]);
        if let Some(p) = self.mapped() {
            unsafe { std::ptr::copy_nonoverlapping(p.as_ptr() as *const u8, dst.as_mut_ptr(), dst.len()) };
            return Ok(());
        }
        let staging = Buffer::new(
            ctx,
            "staging-down",
            nbytes,
            vk::BufferUsageFlags::empty(),
            MemoryLocation::GpuToCpu,
        )?;
        ctx.submit_and_wait(|cb| unsafe {
            ctx.device
                .cmd_copy_buffer(cb, self.raw, staging.raw, &[vk::BufferCopy::default().size(nbytes)]);
        })?;
        let p = staging
            .mapped()
            .ok_or_else(|| Error::Gpu("staging buffer is not host-visible".into()))?;
        unsafe { std::ptr::copy_nonoverlapping(p.as_ptr() as *const u8, dst.as_mut_ptr(), dst.len()) };
        Ok(())
    }
}

impl Drop for Buffer {
    fn drop(&mut self) {
        if let Some(a) = self.allocation.take() {
            free_allocation(&self.allocator, a);
            unsafe { self.device.destroy_buffer(self.raw, None) };
        }
    }
}
