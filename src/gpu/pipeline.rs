//! Compute pipelines: one per pass, built from a [`PassDecl`], with storage
//! buffers in set 0 and one push-constant block.

use super::descriptor::SetLayout;
use super::shaders::{spirv, BindingKind, PassDecl};
use super::{Buffer, Context};
use crate::{Error, Result};
use ash::vk;

/// A compiled compute pipeline and the layout its descriptor sets use.
pub struct ComputePipeline {
    /// What the pass binds.
    pub decl: PassDecl,
    pipeline: vk::Pipeline,
    pool: vk::DescriptorPool,
    // After the pipeline and pool, so that it is destroyed after them.
    layout: PipelineLayout,
    device: ash::Device,
}

/// What one binding of a descriptor set points at.
pub enum Bind<'a> {
    /// A whole buffer.
    Whole(&'a Buffer),
    /// A texel view of a buffer.
    Texel(&'a TexelView),
}

/// A typed view of a buffer for `samplerBuffer` access.
pub struct TexelView {
    /// The Vulkan handle.
    pub raw: vk::BufferView,
    device: ash::Device,
}

impl TexelView {
    /// A view of the whole of `buffer` as elements of `format`
    /// (e.g. R32G32B32A32_SFLOAT for vec4, R32_UINT for uint).
    pub fn new(ctx: &Context, buffer: &Buffer, format: vk::Format) -> Result<TexelView> {
        let raw = unsafe {
            ctx.device.create_buffer_view(
                &vk::BufferViewCreateInfo::default()
                    .buffer(buffer.raw)
                    .format(format)
                    .offset(0)
                    .range(vk::WHOLE_SIZE),
                None,
            )
        }
        .map_err(|e| Error::Gpu(format!("buffer view: {e}")))?;
        Ok(TexelView {
            raw,
            device: ctx.device.clone(),
        })
    }
}

impl Drop for TexelView {
    fn drop(&mut self) {
        unsafe { self.device.destroy_buffer_view(self.raw, None) };
    }
}

/// A SPIR-V module from glsl/, alive while the pipelines that use it are built.
pub struct ShaderModule {
    /// The Vulkan handle.
    pub raw: vk::ShaderModule,
    device: ash::Device,
}

impl ShaderModule {
    /// The module compiled from `name` (e.g. `"body.vert"`).
    pub fn load(ctx: &Context, name: &str) -> Result<ShaderModule> {
        let words: Vec<u32> = spirv(name)?
            .chunks_exact(4)
            .map(|c| u32::from_le_bytes([c[0], c[1], c[2], c[3]]))
            .collect();
        let raw = unsafe {
            ctx.device
                .create_shader_module(&vk::ShaderModuleCreateInfo::default().code(&words), None)
        }
        .map_err(|e| Error::Gpu(format!("{name}: shader module: {e}")))?;
        Ok(ShaderModule {
            raw,
            device: ctx.device.clone(),
        })
    }
}

impl Drop for ShaderModule {
    fn drop(&mut self) {
        unsafe { self.device.destroy_shader_module(self.raw, None) };
    }
}

/// One descriptor set layout (set 0) and one push-constant block: the
/// interface every pipeline in odah has, compute or graphics.
pub struct PipelineLayout {
    /// The pipeline layout.
    pub raw: vk::PipelineLayout,
    /// The layouts of its sets, set 0 first (released after the layout).
    pub sets: Vec<SetLayout>,
    device: ash::Device,
}

impl PipelineLayout {
    /// A layout with `bindings` in set 0 and `push_size` bytes of push
    /// constants seen by `push_stages` (none when 0); `what` names it in errors.
    pub fn new(
        ctx: &Context,
        what: &str,
        bindings: &[vk::DescriptorSetLayoutBinding],
        push_stages: vk::ShaderStageFlags,
        push_size: u32,
    ) -> Result<PipelineLayout> {
        PipelineLayout::with_sets(ctx, what, &[bindings], push_stages, push_size)
    }

    /// A layout with one set per entry of `sets` (set 0 first).
    pub fn with_sets(
        ctx: &Context,
        what: &str,
        sets: &[&[vk::DescriptorSetLayoutBinding]],
        push_stages: vk::ShaderStageFlags,
        push_size: u32,
    ) -> Result<PipelineLayout> {
        let sets = sets
            .iter()
            .map(|bindings| SetLayout::new(ctx, what, bindings))
            .collect::<Result<Vec<_>>>()?;
        let sls: Vec<vk::DescriptorSetLayout> = sets.iter().map(|l| l.raw).collect();
        let ranges = [vk::PushConstantRange::default()
            .stage_flags(push_stages)
            .offset(0)
            .size(push_size)];
        let mut li = vk::PipelineLayoutCreateInfo::default().set_layouts(&sls);
        if push_size > 0 {
            li = li.push_constant_ranges(&ranges);
        }
        let raw = unsafe { ctx.device.create_pipeline_layout(&li, None) }
            .map_err(|e| Error::Gpu(format!("{what}: pipeline layout: {e}")))?;
        Ok(PipelineLayout {
            raw,
            sets,
            device: ctx.device.clone(),
        })
    }

    /// The layout of set 0.
    pub fn set_layout(&self) -> vk::DescriptorSetLayout {
        self.sets[0].raw
    }
}

impl Drop for PipelineLayout {
    fn drop(&mut self) {
        unsafe {
            self.device.destroy_pipeline_layout(self.raw, None);
        }
    }
}

/// Descriptor sets a pipeline's pool can hold at once; a batch binds a handful.
const MAX_SETS: u32 = 256;

impl ComputePipeline {
    /// Builds the pipeline for `decl`'s shader.
    pub fn new(ctx: &Context, decl: PassDecl) -> Result<ComputePipeline> {
        Self::specialized(ctx, decl, &[])
    }

    /// Builds the pipeline with `constant_id = i` specialisation constants set
    /// to `spec[i]` (u32), for sizes a pass fixes per model.
    pub fn specialized(ctx: &Context, decl: PassDecl, spec: &[u32]) -> Result<ComputePipeline> {
        let d = &ctx.device;
        let gpu = |what: &str, e: vk::Result| Error::Gpu(format!("{}: {what}: {e}", decl.shader));
        let module = ShaderModule::load(ctx, decl.shader)?;
        let lb: Vec<vk::DescriptorSetLayoutBinding> = decl
            .bindings
            .iter()
            .map(|b| {
                vk::DescriptorSetLayoutBinding::default()
                    .binding(b.binding)
                    .descriptor_type(descriptor_type(b))
                    .descriptor_count(1)
                    .stage_flags(vk::ShaderStageFlags::COMPUTE)
            })
            .collect();
        let layout = PipelineLayout::new(
            ctx,
            decl.shader,
            &lb,
            vk::ShaderStageFlags::COMPUTE,
            decl.push_constant_size,
        )?;
        let entries: Vec<vk::SpecializationMapEntry> = (0..spec.len())
            .map(|i| {
                vk::SpecializationMapEntry::default()
                    .constant_id(i as u32)
                    .offset(4 * i as u32)
                    .size(4)
            })
            .collect();
        let spec_info = vk::SpecializationInfo::default()
            .map_entries(&entries)
            .data(bytemuck::cast_slice(spec));
        let mut stage = vk::PipelineShaderStageCreateInfo::default()
            .stage(vk::ShaderStageFlags::COMPUTE)
            .module(module.raw)
            .name(c"main");
        if !spec.is_empty() {
            stage = stage.specialization_info(&spec_info);
        }
        let pi = [vk::ComputePipelineCreateInfo::default().stage(stage).layout(layout.raw)];
        let pipeline = unsafe { d.create_compute_pipelines(vk::PipelineCache::null(), &pi, None) }
            .map_err(|(_, e)| gpu("compute pipeline", e))?[0];
        let n = decl.bindings.len().max(1) as u32;
        let sizes = [
            vk::DescriptorPoolSize::default()
                .ty(vk::DescriptorType::STORAGE_BUFFER)
                .descriptor_count(MAX_SETS * n),
            vk::DescriptorPoolSize::default()
                .ty(vk::DescriptorType::UNIFORM_BUFFER)
                .descriptor_count(MAX_SETS * n),
            vk::DescriptorPoolSize::default()
                .ty(vk::DescriptorType::UNIFORM_TEXEL_BUFFER)
                .descriptor_count(MAX_SETS * n),
            vk::DescriptorPoolSize::default()
                .ty(vk::DescriptorType::STORAGE_TEXEL_BUFFER)
                .descriptor_count(MAX_SETS * n),
        ];
        let pool = unsafe {
            d.create_descriptor_pool(
                &vk::DescriptorPoolCreateInfo::default()
                    .max_sets(MAX_SETS)
                    .pool_sizes(&sizes)
                    .flags(vk::DescriptorPoolCreateFlags::FREE_DESCRIPTOR_SET),
                None,
            )
        }
        .map_err(|e| gpu("descriptor pool", e))?;
        Ok(ComputePipeline {
            decl,
            layout,
            pipeline,
            pool,
            device: d.clone(),
        })
    }

    /// A descriptor set binding whole `buffers` in declaration order. Free it
    /// with [`ComputePipeline::free`] once the batch that used it has completed.
    pub fn bind(&self, buffers: &[&Buffer]) -> Result<vk::DescriptorSet> {
        let items: Vec<Bind> = buffers.iter().map(|b| Bind::Whole(b)).collect();
        self.bind_items(&items)
    }

    /// Like [`ComputePipeline::bind`] with a window or a texel view per binding.
    pub fn bind_items(&self, items: &[Bind]) -> Result<vk::DescriptorSet> {
        if items.len() != self.decl.bindings.len() {
            return Err(Error::Gpu(format!(
                "{}: {} buffers bound, pass declares {}",
                self.decl.shader,
                items.len(),
                self.decl.bindings.len()
            )));
        }
        for (i, (item, decl)) in items.iter().zip(self.decl.bindings).enumerate() {
            let texel = matches!(decl.kind, BindingKind::Texel | BindingKind::StorageTexel);
            if matches!(item, Bind::Texel(_)) != texel {
                return Err(Error::Gpu(format!(
                    "{}: binding {i} given the wrong kind of resource",
                    self.decl.shader
                )));
            }
        }
        let sls = [self.layout.set_layout()];
        let set = unsafe {
            self.device.allocate_descriptor_sets(
                &vk::DescriptorSetAllocateInfo::default()
                    .descriptor_pool(self.pool)
                    .set_layouts(&sls),
            )
        }
        .map_err(|e| Error::Gpu(format!("{}: descriptor set: {e}", self.decl.shader)))?[0];
        let infos: Vec<[vk::DescriptorBufferInfo; 1]> = items
            .iter()
            .map(|it| {
                let (b, range) = match it {
                    Bind::Whole(b) => (b.raw, vk::WHOLE_SIZE),
                    Bind::Texel(_) => (vk::Buffer::null(), 0),
                };
                [vk::DescriptorBufferInfo::default().buffer(b).offset(0).range(range)]
            })
            .collect();
        let views: Vec<[vk::BufferView; 1]> = items
            .iter()
            .map(|it| {
                [if let Bind::Texel(v) = it {
                    v.raw
                } else {
                    vk::BufferView::null()
                }]
            })
            .collect();
        let writes: Vec<vk::WriteDescriptorSet> = self
            .decl
            .bindings
            .iter()
            .enumerate()
            .map(|(i, b)| {
                let w = vk::WriteDescriptorSet::default()
                    .dst_set(set)
                    .dst_binding(b.binding)
                    .descriptor_type(descriptor_type(b));
                if matches!(b.kind, BindingKind::Texel | BindingKind::StorageTexel) {
                    w.texel_buffer_view(&views[i])
                } else {
                    w.buffer_info(&infos[i])
                }
            })
            .collect();
        unsafe { self.device.update_descriptor_sets(&writes, &[]) };
        Ok(set)
    }

    /// Returns descriptor sets to the pool.
    pub fn free(&self, sets: &[vk::DescriptorSet]) {
        if !sets.is_empty() {
            let _ = unsafe { self.device.free_descriptor_sets(self.pool, sets) };
        }
    }

    /// Records bind + push constants + dispatch of `groups` workgroups.
    pub fn dispatch<P: bytemuck::Pod>(
        &self,
        cb: vk::CommandBuffer,
        set: vk::DescriptorSet,
        push: &P,
        groups: [u32; 3],
    ) {
        debug_assert_eq!(std::mem::size_of::<P>() as u32, self.decl.push_constant_size);
        let d = &self.device;
        unsafe {
            d.cmd_bind_pipeline(cb, vk::PipelineBindPoint::COMPUTE, self.pipeline);
            d.cmd_bind_descriptor_sets(cb, vk::PipelineBindPoint::COMPUTE, self.layout.raw, 0, &[set], &[]);
            if self.decl.push_constant_size > 0 {
                d.cmd_push_constants(
                    cb,
                    self.layout.raw,
                    vk::ShaderStageFlags::COMPUTE,
                    0,
                    bytemuck::bytes_of(push),
                );
            }
            d.cmd_dispatch(cb, groups[0], groups[1], groups[2]);
        }
    }

    /// Workgroups needed to cover `n` invocations along x.
    pub fn groups_for(&self, n: u32) -> u32 {
        n.div_ceil(self.decl.local_size_x)
    }
}

impl Drop for ComputePipeline {
    fn drop(&mut self) {
        unsafe {
            self.device.destroy_descriptor_pool(self.pool, None);
            self.device.destroy_pipeline(self.pipeline, None);
        }
    }
}

fn descriptor_type(b: &super::shaders::BindingDecl) -> vk::DescriptorType {
    match b.kind {
        BindingKind::Storage => vk::DescriptorType::STORAGE_BUFFER,
        BindingKind::Uniform => vk::DescriptorType::UNIFORM_BUFFER,
        BindingKind::Texel => vk::DescriptorType::UNIFORM_TEXEL_BUFFER,
        BindingKind::StorageTexel => vk::DescriptorType::STORAGE_TEXEL_BUFFER,
    }
}

/// Makes every shader write before this point visible to every shader read and
/// transfer after it. Passes in a batch are separated by this explicit barrier.
pub fn compute_barrier(ctx: &Context, cb: vk::CommandBuffer) {
    let mb = [vk::MemoryBarrier::default()
        .src_access_mask(vk::AccessFlags::SHADER_WRITE | vk::AccessFlags::TRANSFER_WRITE)
        .dst_access_mask(
            vk::AccessFlags::SHADER_READ | vk::AccessFlags::SHADER_WRITE | vk::AccessFlags::TRANSFER_READ,
        )];
    unsafe {
        ctx.device.cmd_pipeline_barrier(
            cb,
            vk::PipelineStageFlags::COMPUTE_SHADER | vk::PipelineStageFlags::TRANSFER,
            vk::PipelineStageFlags::COMPUTE_SHADER
                | vk::PipelineStageFlags::TRANSFER
                | vk::PipelineStageFlags::VERTEX_INPUT,
            vk::DependencyFlags::empty(),
            &mb,
            &[],
            &[],
        )
    };
}

/// Makes the compute and transfer writes recorded so far visible to host
/// reads after the submit's fence: waiting on a fence alone does not
/// (Vulkan's memory model), though lavapipe forgives it. Every
/// [`Context::submit_and_wait`] batch ends with it.
pub(crate) fn host_read_barrier(ctx: &Context, cb: vk::CommandBuffer) {
    let mb = [vk::MemoryBarrier::default()
        .src_access_mask(vk::AccessFlags::SHADER_WRITE | vk::AccessFlags::TRANSFER_WRITE)
        .dst_access_mask(vk::AccessFlags::HOST_READ)];
    unsafe {
        ctx.device.cmd_pipeline_barrier(
            cb,
            vk::PipelineStageFlags::COMPUTE_SHADER | vk::PipelineStageFlags::TRANSFER,
            vk::PipelineStageFlags::HOST,
            vk::DependencyFlags::empty(),
            &mb,
            &[],
            &[],
        );
    }
}
