//! Graphics pipelines for dynamic rendering, described by what differs
//! between odah's raster passes and built through the same shader-module and
//! layout helpers as the compute pipelines.

use super::pipeline::{PipelineLayout, ShaderModule};
use super::Context;
use crate::{Error, Result};
use ash::vk;

/// How a pipeline tests and writes depth.
#[derive(Debug, Clone, Copy)]
pub struct DepthTest {
    /// The comparison that lets a fragment through.
    pub compare: vk::CompareOp,
    /// Whether passing fragments write their depth.
    pub write: bool,
}

/// How a pipeline's colour output meets what is already in the image.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Blend {
    /// The fragment replaces the pixel.
    Replace,
    /// `dst × (1 − a) + src × a`, alpha kept: a shader that writes black with
    /// a strength in alpha darkens what is there (a shadow on the ice).
    Over,
}

/// What one graphics pipeline draws with: shaders, vertex layout, target.
#[derive(Debug, Clone, Copy)]
pub struct GraphicsDesc<'a> {
    /// Vertex shader, by file name in glsl/.
    pub vertex: &'a str,
    /// Fragment shader; none for a depth-only pass.
    pub fragment: Option<&'a str>,
    /// One vertex buffer per entry, at the binding and location of its index:
    /// (stride in bytes, attribute format). Empty when the vertex shader
    /// builds its geometry from `gl_VertexIndex`.
    pub vertex_buffers: &'a [(u32, vk::Format)],
    /// Primitive topology.
    pub topology: vk::PrimitiveTopology,
    /// Viewport and scissor, the whole target.
    pub extent: vk::Extent2D,
    /// Samples per pixel of the target.
    pub samples: vk::SampleCountFlags,
    /// Which faces are dropped.
    pub cull: vk::CullModeFlags,
    /// Which winding is the front.
    pub front_face: vk::FrontFace,
    /// The depth test.
    pub depth: DepthTest,
    /// The colour attachment's format and blending; none for depth only.
    pub color: Option<(vk::Format, Blend)>,
    /// The depth attachment's format.
    pub depth_format: vk::Format,
    /// The fragment shader's specialization constants, `constant_id` i
    /// set to entry i (32-bit each); empty leaves the shader's defaults.
    pub specialization: &'a [u32],
}

/// A built graphics pipeline.
pub struct GraphicsPipeline {
    /// The Vulkan handle.
    pub raw: vk::Pipeline,
    device: ash::Device,
}

impl GraphicsPipeline {
    /// Builds `desc` against `layout`.
    pub fn new(ctx: &Context, layout: &PipelineLayout, desc: &GraphicsDesc) -> Result<GraphicsPipeline> {
        let vs = ShaderModule::load(ctx, desc.vertex)?;
        let fs = desc.fragment.map(|f| ShaderModule::load(ctx, f)).transpose()?;
        let mut stages = vec![vk::PipelineShaderStageCreateInfo::default()
            .stage(vk::ShaderStageFlags::VERTEX)
            .module(vs.raw)
            .name(c"main")];
        let entries: Vec<vk::SpecializationMapEntry> = (0u32..)
            .zip(desc.specialization)
            .map(|(i, _)| vk::SpecializationMapEntry {
                constant_id: i,
                offset: 4 * i,
                size: 4,
            })
            .collect();
        let spec = vk::SpecializationInfo::default()
            .map_entries(&entries)
            .data(bytemuck::cast_slice(desc.specialization));
        if let Some(fs) = &fs {
            let mut stage = vk::PipelineShaderStageCreateInfo::default()
                .stage(vk::ShaderStageFlags::FRAGMENT)
                .module(fs.raw)
                .name(c"main");
            if !desc.specialization.is_empty() {
                stage = stage.specialization_info(&spec);
            }
            stages.push(stage);
        }
        let bindings: Vec<vk::VertexInputBindingDescription> = (0u32..)
            .zip(desc.vertex_buffers)
            .map(|(i, &(stride, _))| vk::VertexInputBindingDescription {
                binding: i,
                stride,
                input_rate: vk::VertexInputRate::VERTEX,
            })
            .collect();
        let attrs: Vec<vk::VertexInputAttributeDescription> = (0u32..)
            .zip(desc.vertex_buffers)
            .map(|(i, &(_, format))| vk::VertexInputAttributeDescription {
                location: i,
                binding: i,
                format,
                offset: 0,
            })
            .collect();
        let vi = vk::PipelineVertexInputStateCreateInfo::default()
            .vertex_binding_descriptions(&bindings)
            .vertex_attribute_descriptions(&attrs);
        let ia = vk::PipelineInputAssemblyStateCreateInfo::default().topology(desc.topology);
        let viewport = [vk::Viewport {
            x: 0.0,
            y: 0.0,
            width: desc.extent.width as f32,
            height: desc.extent.height as f32,
            min_depth: 0.0,
            max_depth: 1.0,
        }];
        let scissor = [vk::Rect2D {
            offset: vk::Offset2D { x: 0, y: 0 },
            extent: desc.extent,
        }];
        // The scissor is set per pass (a frame may draw only the skater's
        // rectangle); the static one is ignored.
        let vp = vk::PipelineViewportStateCreateInfo::default()
            .viewports(&viewport)
            .scissors(&scissor);
        let dynamic = [vk::DynamicState::SCISSOR];
        let dyn_state = vk::PipelineDynamicStateCreateInfo::default().dynamic_states(&dynamic);
        let rs = vk::PipelineRasterizationStateCreateInfo::default()
            .polygon_mode(vk::PolygonMode::FILL)
            .cull_mode(desc.cull)
            .front_face(desc.front_face)
            .line_width(1.0);
        let ms = vk::PipelineMultisampleStateCreateInfo::default().rasterization_samples(desc.samples);
        let ds = vk::PipelineDepthStencilStateCreateInfo::default()
            .depth_test_enable(true)
            .depth_write_enable(desc.depth.write)
            .depth_compare_op(desc.depth.compare);
        let blend: Vec<vk::PipelineColorBlendAttachmentState> = desc
            .color
            .iter()
            .map(|&(_, blend)| {
                let replace =
                    vk::PipelineColorBlendAttachmentState::default().color_write_mask(vk::ColorComponentFlags::RGBA);
                match blend {
                    Blend::Replace => replace,
                    Blend::Over => replace
                        .blend_enable(true)
                        .src_color_blend_factor(vk::BlendFactor::SRC_ALPHA)
                        .dst_color_blend_factor(vk::BlendFactor::ONE_MINUS_SRC_ALPHA)
                        .color_blend_op(vk::BlendOp::ADD)
                        .src_alpha_blend_factor(vk::BlendFactor::ZERO)
                        .dst_alpha_blend_factor(vk::BlendFactor::ONE)
                        .alpha_blend_op(vk::BlendOp::ADD),
                }
            })
            .collect();
        let cb = vk::PipelineColorBlendStateCreateInfo::default().attachments(&blend);
        let formats: Vec<vk::Format> = desc.color.iter().map(|&(f, _)| f).collect();
        let mut rendering = vk::PipelineRenderingCreateInfo::default()
            .color_attachment_formats(&formats)
            .depth_attachment_format(desc.depth_format);
        let info = [vk::GraphicsPipelineCreateInfo::default()
            .stages(&stages)
            .vertex_input_state(&vi)
            .input_assembly_state(&ia)
            .viewport_state(&vp)
            .rasterization_state(&rs)
            .multisample_state(&ms)
            .depth_stencil_state(&ds)
            .color_blend_state(&cb)
            .dynamic_state(&dyn_state)
            .layout(layout.raw)
            .push_next(&mut rendering)];
        let raw = unsafe {
            ctx.device
                .create_graphics_pipelines(vk::PipelineCache::null(), &info, None)
        }
        .map_err(|(_, e)| Error::Gpu(format!("{} graphics pipeline: {e}", desc.vertex)))?[0];
        Ok(GraphicsPipeline {
            raw,
            device: ctx.device.clone(),
        })
    }
}

impl Drop for GraphicsPipeline {
    fn drop(&mut self) {
        unsafe { self.device.destroy_pipeline(self.raw, None) };
    }
}
