//! Images for the raster passes: colour and depth attachments (optionally
//! multisampled) and their readback.

use super::{Buffer, Context};
use crate::{Error, Result};
use ash::vk;
use gpu_allocator::vulkan::Allocation;
use gpu_allocator::MemoryLocation;

/// A 2D image with one view, its memory from the shared allocator.
pub struct Image {
    /// The Vulkan handle.
    pub raw: vk::Image,
    /// A view of the whole image.
    pub view: vk::ImageView,
    /// Pixel format.
    pub format: vk::Format,
    /// Size in pixels.
    pub extent: vk::Extent2D,
    /// Samples per pixel.
    pub samples: vk::SampleCountFlags,
    /// Mip levels (1 for attachments).
    pub levels: u32,
    allocation: Option<Allocation>,
    device: ash::Device,
    allocator: super::context::SharedAllocator,
}

impl Image {
    /// An image for rendering into (`usage` adds to the attachment usage).
    pub fn new(
        ctx: &Context,
        name: &str,
        format: vk::Format,
        extent: vk::Extent2D,
        samples: vk::SampleCountFlags,
        usage: vk::ImageUsageFlags,
    ) -> Result<Image> {
        let attach = if is_depth(format) {
            vk::ImageUsageFlags::DEPTH_STENCIL_ATTACHMENT
        } else {
            vk::ImageUsageFlags::COLOR_ATTACHMENT
        };
        Image::create(ctx, name, format, extent, samples, attach | usage, 1)
    }

    /// An image shaders sample, with `levels` mip levels, filled by copies.
    pub fn texture(ctx: &Context, name: &str, format: vk::Format, extent: vk::Extent2D, levels: u32) -> Result<Image> {
        let usage = vk::ImageUsageFlags::SAMPLED | vk::ImageUsageFlags::TRANSFER_DST;
        Image::create(ctx, name, format, extent, vk::SampleCountFlags::TYPE_1, usage, levels)
    }

    fn create(
        ctx: &Context,
        name: &str,
        format: vk::Format,
        extent: vk::Extent2D,
        samples: vk::SampleCountFlags,
        usage: vk::ImageUsageFlags,
        levels: u32,
    ) -> Result<Image> {
        let d = &ctx.device;
        let depth = is_depth(format);
        let info = vk::ImageCreateInfo::default()
            .image_type(vk::ImageType::TYPE_2D)
            .format(format)
            .extent(vk::Extent3D {
                width: extent.width,
                height: extent.height,
                depth: 1,
            })
            .mip_levels(levels)
            .array_layers(1)
            .samples(samples)
            .tiling(vk::ImageTiling::OPTIMAL)
            .usage(usage)
            .initial_layout(vk::ImageLayout::UNDEFINED);
        let raw =
            unsafe { d.create_image(&info, None) }.map_err(|e| Error::Gpu(format!("create image '{name}': {e}")))?;
        let req = unsafe { d.get_image_memory_requirements(raw) };
        let alloc = match ctx.allocate(name, req, MemoryLocation::GpuOnly, false) {
            Ok(a) => a,
            Err(e) => {
                unsafe { d.destroy_image(raw, None) };
                return Err(e);
            }
        };
        unsafe { d.bind_image_memory(raw, alloc.memory(), alloc.offset()) }
            .map_err(|e| Error::Gpu(format!("bind image memory '{name}': {e}")))?;
        let aspect = if depth {
            vk::ImageAspectFlags::DEPTH
        } else {
            vk::ImageAspectFlags::COLOR
        };
        let view = unsafe {
            d.create_image_view(
                &vk::ImageViewCreateInfo::default()
                    .image(raw)
                    .view_type(vk::ImageViewType::TYPE_2D)
                    .format(format)
                    .subresource_range(range(aspect, levels)),
                None,
            )
        }
        .map_err(|e| Error::Gpu(format!("image view '{name}': {e}")))?;
        Ok(Image {
            raw,
            view,
            format,
            extent,
            samples,
            levels,
            allocation: Some(alloc),
            device: d.clone(),
            allocator: ctx.allocator.clone(),
        })
    }

    /// The aspect of this image's format.
    pub fn aspect(&self) -> vk::ImageAspectFlags {
        if is_depth(self.format) {
            vk::ImageAspectFlags::DEPTH
        } else {
            vk::ImageAspectFlags::COLOR
        }
    }

    /// Makes the image a colour attachment whose old content is discarded,
    /// ready to be drawn into.
    pub fn fresh_color_attachment(&self, ctx: &Context, cb: vk::CommandBuffer) {
        use vk::{AccessFlags as A, ImageLayout as L, PipelineStageFlags as S};
        self.transition(
            ctx,
            cb,
            L::UNDEFINED,
            L::COLOR_ATTACHMENT_OPTIMAL,
            S::TOP_OF_PIPE,
            A::empty(),
            S::COLOR_ATTACHMENT_OUTPUT,
            A::COLOR_ATTACHMENT_WRITE,
        );
    }

    /// Makes the image a depth attachment whose old content is discarded,
    /// ready for the depth tests and as a pass's depth resolve target.
    pub fn fresh_depth_attachment(&self, ctx: &Context, cb: vk::CommandBuffer) {
        use vk::{AccessFlags as A, ImageLayout as L, PipelineStageFlags as S};
        self.transition(
            ctx,
            cb,
            L::UNDEFINED,
            L::DEPTH_ATTACHMENT_OPTIMAL,
            S::TOP_OF_PIPE,
            A::empty(),
            S::EARLY_FRAGMENT_TESTS | S::LATE_FRAGMENT_TESTS | S::COLOR_ATTACHMENT_OUTPUT,
            A::DEPTH_STENCIL_ATTACHMENT_WRITE | A::DEPTH_STENCIL_ATTACHMENT_READ | A::COLOR_ATTACHMENT_WRITE,
        );
    }

    /// After a pass drew into the image (colour or depth attachment, or
    /// a depth resolve target), makes it the source of copies.
    pub fn drawn_to_transfer_src(&self, ctx: &Context, cb: vk::CommandBuffer) {
        use vk::{AccessFlags as A, ImageLayout as L, PipelineStageFlags as S};
        let (from, stage, access) = if is_depth(self.format) {
            (
                L::DEPTH_ATTACHMENT_OPTIMAL,
                S::LATE_FRAGMENT_TESTS | S::COLOR_ATTACHMENT_OUTPUT,
                A::DEPTH_STENCIL_ATTACHMENT_WRITE | A::COLOR_ATTACHMENT_WRITE,
            )
        } else {
            (
                L::COLOR_ATTACHMENT_OPTIMAL,
                S::COLOR_ATTACHMENT_OUTPUT,
                A::COLOR_ATTACHMENT_WRITE,
            )
        };
        self.transition(
            ctx,
            cb,
            from,
            L::TRANSFER_SRC_OPTIMAL,
            stage,
            access,
            S::TRANSFER,
            A::TRANSFER_READ,
        );
    }

    /// Records a layout transition with the given access/stage scopes.
    #[allow(clippy::too_many_arguments)]
    pub fn transition(
        &self,
        ctx: &Context,
        cb: vk::CommandBuffer,
        from: vk::ImageLayout,
        to: vk::ImageLayout,
        src_stage: vk::PipelineStageFlags,
        src_access: vk::AccessFlags,
        dst_stage: vk::PipelineStageFlags,
        dst_access: vk::AccessFlags,
    ) {
        let b = [vk::ImageMemoryBarrier::default()
            .old_layout(from)
            .new_layout(to)
            .src_access_mask(src_access)
            .dst_access_mask(dst_access)
            .src_queue_family_index(vk::QUEUE_FAMILY_IGNORED)
            .dst_queue_family_index(vk::QUEUE_FAMILY_IGNORED)
            .image(self.raw)
            .subresource_range(range(self.aspect(), self.levels))];
        unsafe {
            ctx.device
                .cmd_pipeline_barrier(cb, src_stage, dst_stage, vk::DependencyFlags::empty(), &[], &[], &b)
        };
    }

    /// Records a copy of this (single-sample, TRANSFER_SRC_OPTIMAL) colour image
    /// into `dst`, tightly packed rows.
    pub fn copy_to_buffer(&self, ctx: &Context, cb: vk::CommandBuffer, dst: &Buffer) {
        let whole = vk::Rect2D {
            offset: vk::Offset2D { x: 0, y: 0 },
            extent: self.extent,
        };
        self.copy_rect_to_buffer(ctx, cb, dst, whole);
    }

    /// [`Image::copy_to_buffer`] of the pixels in `rect` only, its rows
    /// packed from the buffer's start.
    pub fn copy_rect_to_buffer(&self, ctx: &Context, cb: vk::CommandBuffer, dst: &Buffer, rect: vk::Rect2D) {
        let region = [vk::BufferImageCopy::default()
            .image_subresource(vk::ImageSubresourceLayers {
                aspect_mask: self.aspect(),
                mip_level: 0,
                base_array_layer: 0,
                layer_count: 1,
            })
            .image_offset(vk::Offset3D {
                x: rect.offset.x,
                y: rect.offset.y,
                z: 0,
            })
            .image_extent(vk::Extent3D {
                width: rect.extent.width,
                height: rect.extent.height,
                depth: 1,
            })];
        unsafe {
            ctx.device
                .cmd_copy_image_to_buffer(cb, self.raw, vk::ImageLayout::TRANSFER_SRC_OPTIMAL, dst.raw, &region)
        };
    }
}

fn is_depth(f: vk::Format) -> bool {
    matches!(
        f,
        vk::Format::D32_SFLOAT | vk::Format::D24_UNORM_S8_UINT | vk::Format::D16_UNORM
    )
}

fn range(aspect: vk::ImageAspectFlags, levels: u32) -> vk::ImageSubresourceRange {
    vk::ImageSubresourceRange {
        aspect_mask: aspect,
        base_mip_level: 0,
        level_count: levels,
        base_array_layer: 0,
        layer_count: 1,
    }
}

impl Drop for Image {
    fn drop(&mut self) {
        unsafe { self.device.destroy_image_view(self.view, None) };
        if let Some(a) = self.allocation.take() {
            super::context::free_allocation(&self.allocator, a);
        }
        unsafe { self.device.destroy_image(self.raw, None) };
    }
}
