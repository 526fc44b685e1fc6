//! Samplers and the graphics passes' descriptor sets: each set in a pool of
//! its own, written once when it is made, released with its owner.

use super::Context;
use crate::{Error, Result};
use ash::vk;

/// A sampler, destroyed with this value.
pub struct Sampler {
    /// The Vulkan handle.
    pub raw: vk::Sampler,
    device: ash::Device,
}

impl Sampler {
    /// Clamped at the edges; `filter` for both magnification and mip levels
    /// (trilinear when LINEAR, all levels); with `compare`, a depth
    /// comparison sampler over level 0.
    pub fn new(ctx: &Context, what: &str, filter: vk::Filter, compare: Option<vk::CompareOp>) -> Result<Sampler> {
        let mip = if filter == vk::Filter::LINEAR {
            vk::SamplerMipmapMode::LINEAR
        } else {
            vk::SamplerMipmapMode::NEAREST
        };
        let clamp = vk::SamplerAddressMode::CLAMP_TO_EDGE;
        let mut info = vk::SamplerCreateInfo::default()
            .mag_filter(filter)
            .min_filter(filter)
            .mipmap_mode(mip)
            .address_mode_u(clamp)
            .address_mode_v(clamp)
            .address_mode_w(clamp)
            .max_lod(if mip == vk::SamplerMipmapMode::LINEAR {
                vk::LOD_CLAMP_NONE
            } else {
                0.0
            });
        if let Some(op) = compare {
            info = info.compare_enable(true).compare_op(op);
        }
        let raw = unsafe { ctx.device.create_sampler(&info, None) }
            .map_err(|e| Error::Gpu(format!("{what} sampler: {e}")))?;
        Ok(Sampler {
            raw,
            device: ctx.device.clone(),
        })
    }
}

impl Drop for Sampler {
    fn drop(&mut self) {
        unsafe { self.device.destroy_sampler(self.raw, None) };
    }
}

/// A descriptor set layout, destroyed with this value: for an object that
/// allocates its own set (a body's material) for a pipeline layout made
/// elsewhere (layouts of the same bindings are compatible).
pub struct SetLayout {
    /// The Vulkan handle.
    pub raw: vk::DescriptorSetLayout,
    device: ash::Device,
}

impl SetLayout {
    /// A layout of `bindings`; `what` names it in errors.
    pub fn new(ctx: &Context, what: &str, bindings: &[vk::DescriptorSetLayoutBinding]) -> Result<SetLayout> {
        let raw = unsafe {
            ctx.device
                .create_descriptor_set_layout(&vk::DescriptorSetLayoutCreateInfo::default().bindings(bindings), None)
        }
        .map_err(|e| Error::Gpu(format!("{what}: descriptor set layout: {e}")))?;
        Ok(SetLayout {
            raw,
            device: ctx.device.clone(),
        })
    }
}

impl Drop for SetLayout {
    fn drop(&mut self) {
        unsafe { self.device.destroy_descriptor_set_layout(self.raw, None) };
    }
}

/// What binding i of a set holds.
#[derive(Clone, Copy)]
pub enum Descriptor {
    /// A sampled image (SHADER_READ_ONLY_OPTIMAL), without its sampler.
    Image(vk::ImageView),
    /// A sampler on its own.
    Sampler(vk::Sampler),
    /// A whole storage buffer.
    Storage(vk::Buffer),
}

/// One descriptor set, its bindings 0, 1, … written once, in a pool of its
/// own that is destroyed with it.
pub struct DescriptorSet {
    /// The set, to bind.
    pub raw: vk::DescriptorSet,
    pool: vk::DescriptorPool,
    device: ash::Device,
}

impl DescriptorSet {
    /// A set of `layout` holding `bindings` in order; `what` names it in errors.
    pub fn new(
        ctx: &Context,
        what: &str,
        layout: vk::DescriptorSetLayout,
        bindings: &[Descriptor],
    ) -> Result<DescriptorSet> {
        let d = &ctx.device;
        let ty = |b: &Descriptor| match b {
            Descriptor::Image(_) => vk::DescriptorType::SAMPLED_IMAGE,
            Descriptor::Sampler(_) => vk::DescriptorType::SAMPLER,
            Descriptor::Storage(_) => vk::DescriptorType::STORAGE_BUFFER,
        };
        let sizes: Vec<vk::DescriptorPoolSize> = bindings
            .iter()
            .map(|b| vk::DescriptorPoolSize {
                ty: ty(b),
                descriptor_count: 1,
            })
            .collect();
        let pool = unsafe {
            d.create_descriptor_pool(
                &vk::DescriptorPoolCreateInfo::default().max_sets(1).pool_sizes(&sizes),
                None,
            )
        }
        .map_err(|e| Error::Gpu(format!("{what} descriptor pool: {e}")))?;
        // From here on Drop releases the pool (and the set with it).
        let mut set = DescriptorSet {
            raw: vk::DescriptorSet::null(),
            pool,
            device: d.clone(),
        };
        let layouts = [layout];
        set.raw = unsafe {
            d.allocate_descriptor_sets(
                &vk::DescriptorSetAllocateInfo::default()
                    .descriptor_pool(pool)
                    .set_layouts(&layouts),
            )
        }
        .map_err(|e| Error::Gpu(format!("{what} descriptor set: {e}")))?[0];
        let images: Vec<[vk::DescriptorImageInfo; 1]> = bindings
            .iter()
            .map(|b| {
                let (sampler, view, layout) = match *b {
                    Descriptor::Image(v) => (vk::Sampler::null(), v, vk::ImageLayout::SHADER_READ_ONLY_OPTIMAL),
                    Descriptor::Sampler(s) => (s, vk::ImageView::null(), vk::ImageLayout::UNDEFINED),
                    Descriptor::Storage(_) => (vk::Sampler::null(), vk::ImageView::null(), vk::ImageLayout::UNDEFINED),
                };
                [vk::DescriptorImageInfo {
                    sampler,
                    image_view: view,
                    image_layout: layout,
                }]
            })
            .collect();
        let buffers: Vec<[vk::DescriptorBufferInfo; 1]> = bindings
            .iter()
            .map(|b| {
                let buffer = match *b {
                    Descriptor::Storage(b) => b,
                    _ => vk::Buffer::null(),
                };
                [vk::DescriptorBufferInfo {
                    buffer,
                    offset: 0,
                    range: vk::WHOLE_SIZE,
                }]
            })
            .collect();
        let writes: Vec<vk::WriteDescriptorSet> = bindings
            .iter()
            .enumerate()
            .map(|(i, b)| {
                let w = vk::WriteDescriptorSet::default()
                    .dst_set(set.raw)
                    .dst_binding(i as u32)
                    .descriptor_type(ty(b));
                match b {
                    Descriptor::Storage(_) => w.buffer_info(&buffers[i]),
                    _ => w.image_info(&images[i]),
                }
            })
            .collect();
        unsafe { d.update_descriptor_sets(&writes, &[]) };
        Ok(set)
    }
}

impl Drop for DescriptorSet {
    fn drop(&mut self) {
        unsafe { self.device.destroy_descriptor_pool(self.pool, None) };
    }
}
