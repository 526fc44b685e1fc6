//! The body raster pass (glsl/body.vert, glsl/body.frag): draws a posed frame
//! straight from the skinning pass's vertex and normal buffers (no host
//! round-trip), with MSAA and reversed-Z depth, into an sRGB colour image.

use super::camera::Camera;
use crate::body::lbs_gpu::PosedBatch;
use crate::gpu::{shaders, Buffer, Context, Image};
use crate::{Error, Result};
use ash::vk;
use gpu_allocator::MemoryLocation;

/// Push constants shared by every body and rink shader (glsl/body_common.glsl;
/// std430 layout: 128 bytes, the most Vulkan guarantees).
#[repr(C)]
#[derive(Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
pub struct BodyPush {
    /// Clip from positions relative to `origin` (column-major).
    pub view_proj: [f32; 16],
    /// xyz: the local origin (camera centre).
    pub origin: [f32; 4],
    /// xyz: direction towards the light.
    pub light_dir: [f32; 4],
    /// xyz: the shadow box's centre relative to `origin`; w: its half size
    /// (m), 0 for no shadow map.
    pub shadow: [f32; 4],
    /// Suit colour index.
    pub outfit: u32,
    /// Up to the struct's alignment.
    pub _pad: [u32; 3],
}

impl BodyPush {
    /// The push block for `camera` (positions relative to its centre) and a
    /// suit colour; the light comes from above and a little to the side.
    pub fn new(camera: &Camera, outfit: u32) -> BodyPush {
        let o = camera.centre();
        BodyPush {
            view_proj: camera.view_proj_relative(NEAR),
            origin: [o.x as f32, o.y as f32, o.z as f32, 0.0],
            light_dir: [0.3, 0.9, 0.4, 0.0],
            shadow: [0.0; 4],
            outfit,
            _pad: [0; 3],
        }
    }

    /// With the skater's shadow map over `shadow`.
    fn with_shadow(mut self, shadow: Option<ShadowBox>) -> BodyPush {
        if let Some(b) = shadow {
            let c = b.centre - glam::DVec3::new(self.origin[0] as f64, self.origin[1] as f64, self.origin[2] as f64);
            self.shadow = [c.x as f32, c.y as f32, c.z as f32, b.half_size as f32];
        }
        self
    }
}

/// Where the skater is in a frame, for the shadow map: an orthographic box
/// seen from the light, centred on the skater's bounds and just large enough
/// for them, so its 1024² texels stay about 2.4 mm, under a 1080p pixel at
/// the side cameras' 5 m.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ShadowBox {
    /// Centre (world, m).
    pub centre: glam::DVec3,
    /// Half size (m).
    pub half_size: f64,
}

impl ShadowBox {
    /// The box around a set of points (the skater's bounds corners).
    pub fn around(points: &[glam::DVec3]) -> Option<ShadowBox> {
        let (lo, hi) = points.iter().fold(
            (glam::DVec3::splat(f64::INFINITY), glam::DVec3::splat(f64::NEG_INFINITY)),
            |(lo, hi), p| (lo.min(*p), hi.max(*p)),
        );
        (lo.is_finite() && hi.is_finite()).then(|| ShadowBox {
            centre: 0.5 * (lo + hi),
            half_size: 0.5 * (hi - lo).length() + 0.05,
        })
    }
}

/// Texels along each side of the shadow map (glsl/body_common.glsl's SHADOW_TEXELS).
pub const SHADOW_MAP_SIZE: u32 = 1024;

/// A colour attachment cleared to `clear` (or loaded).
fn color_attachment(view: vk::ImageView, load: bool, clear: [f32; 4]) -> vk::RenderingAttachmentInfo<'static> {
    vk::RenderingAttachmentInfo::default()
        .image_view(view)
        .image_layout(vk::ImageLayout::COLOR_ATTACHMENT_OPTIMAL)
        .load_op(if load {
            vk::AttachmentLoadOp::LOAD
        } else {
            vk::AttachmentLoadOp::CLEAR
        })
        .store_op(vk::AttachmentStoreOp::STORE)
        .clear_value(vk::ClearValue {
            color: vk::ClearColorValue { float32: clear },
        })
}

/// A reversed-Z depth attachment cleared to 0 (far) or loaded; stored only
/// when `store`.
fn depth_attachment(view: vk::ImageView, load: bool, store: bool) -> vk::RenderingAttachmentInfo<'static> {
    vk::RenderingAttachmentInfo::default()
        .image_view(view)
        .image_layout(vk::ImageLayout::DEPTH_ATTACHMENT_OPTIMAL)
        .load_op(if load {
            vk::AttachmentLoadOp::LOAD
        } else {
            vk::AttachmentLoadOp::CLEAR
        })
        .store_op(if store {
            vk::AttachmentStoreOp::STORE
        } else {
            vk::AttachmentStoreOp::DONT_CARE
        })
        .clear_value(vk::ClearValue {
            depth_stencil: vk::ClearDepthStencilValue { depth: 0.0, stencil: 0 },
        })
}

/// The clear colour of the images (linear; the attachment is sRGB).
const CLEAR: [f32; 4] = [0.8, 0.82, 0.85, 1.0];

/// Colour format: 8-bit sRGB, so shaders write linear colour and PNGs get sRGB.
pub const COLOR_FORMAT: vk::Format = vk::Format::R8G8B8A8_SRGB;
/// Depth format: 32-bit float for reversed Z.
pub const DEPTH_FORMAT: vk::Format = vk::Format::D32_SFLOAT;
/// Near plane, metres.
pub const NEAR: f64 = 0.05;

/// Mesh topology and labels for drawing a body model.
pub struct BodyMesh {
    index: Buffer,
    index_count: u32,
    parts: Buffer,
    num_verts: usize,
}

impl BodyMesh {
    /// Uploads the faces and per-vertex part labels (0 = head when absent).
    pub fn new(ctx: &Context, faces: &[u32], part_labels: Option<&[u8]>, num_verts: usize) -> Result<BodyMesh> {
        let index = Buffer::new(
            ctx,
            "body_index",
            std::mem::size_of_val(faces) as u64,
            vk::BufferUsageFlags::INDEX_BUFFER,
            MemoryLocation::GpuOnly,
        )?;
        index.write(ctx, faces)?;
        let labels: Vec<u32> = match part_labels {
            Some(l) => l.iter().map(|&x| x as u32).collect(),
            None => vec![1; num_verts],
        };
        let parts = Buffer::new(
            ctx,
            "body_parts",
            (num_verts * 4) as u64,
            vk::BufferUsageFlags::VERTEX_BUFFER,
            MemoryLocation::GpuOnly,
        )?;
        parts.write(ctx, &labels)?;
        Ok(BodyMesh {
            index,
            index_count: faces.len() as u32,
            parts,
            num_verts,
        })
    }
}

/// Static scene geometry (the rink) drawn in the same pass as the body:
/// world positions and normals with a part label per vertex (7 and up, see
/// glsl/body.frag), uploaded once and reused for every frame and camera.
pub struct SceneMesh {
    index: Buffer,
    index_count: u32,
    verts: Buffer,
    normals: Buffer,
    parts: Buffer,
}

impl SceneMesh {
    /// Uploads a scene: positions and normals `[N*3]`, parts `[N]`, triangles.
    pub fn new(ctx: &Context, positions: &[f32], normals: &[f32], parts: &[u32], faces: &[u32]) -> Result<SceneMesh> {
        let n = parts.len();
        if positions.len() != 3 * n || normals.len() != 3 * n || faces.iter().any(|&i| i as usize >= n) {
            return Err(Error::Invalid(
                "scene mesh: arrays disagree in length or an index is out of range".into(),
            ));
        }
        let vb = vk::BufferUsageFlags::VERTEX_BUFFER;
        let up = |name: &str, bytes: u64, usage| Buffer::new(ctx, name, bytes, usage, MemoryLocation::GpuOnly);
        let verts = up("scene_positions", (positions.len() * 4) as u64, vb)?;
        verts.write(ctx, positions)?;
        let nb = up("scene_normals", (normals.len() * 4) as u64, vb)?;
        nb.write(ctx, normals)?;
        let pb = up("scene_parts", (parts.len() * 4) as u64, vb)?;
        pb.write(ctx, parts)?;
        let index = up(
            "scene_index",
            (faces.len() * 4) as u64,
            vk::BufferUsageFlags::INDEX_BUFFER,
        )?;
        index.write(ctx, faces)?;
        Ok(SceneMesh {
            index,
            index_count: faces.len() as u32,
            verts,
            normals: nb,
            parts: pb,
        })
    }
}

/// A graphics pipeline and the attachments for one image size.
pub struct BodyRenderer {
    pipeline: vk::Pipeline,
    shadow_map_pipeline: vk::Pipeline,
    receiver_pipeline: vk::Pipeline,
    seg_pipeline: vk::Pipeline,
    layout: vk::PipelineLayout,
    set_layout: vk::DescriptorSetLayout,
    pool: vk::DescriptorPool,
    set: vk::DescriptorSet,
    sampler: vk::Sampler,
    shadow_map: Image,
    color_ms: Option<Image>,
    color: Image,
    depth: Image,
    depth_resolve: Option<Image>,
    depth_readback: Buffer,
    readback: Buffer,
    extent: vk::Extent2D,
    samples: vk::SampleCountFlags,
    device: ash::Device,
}

/// The static scene as one camera sees it, rendered once (colour and depth,
/// at the renderer's samples) and copied under every frame of that camera.
pub struct Background {
    color: Image,
    depth: Image,
}

fn samples_flag(n: u32) -> Result<vk::SampleCountFlags> {
    Ok(match n {
        1 => vk::SampleCountFlags::TYPE_1,
        2 => vk::SampleCountFlags::TYPE_2,
        4 => vk::SampleCountFlags::TYPE_4,
        8 => vk::SampleCountFlags::TYPE_8,
        _ => return Err(Error::Invalid(format!("MSAA of {n} samples: expected 1, 2, 4 or 8"))),
    })
}

/// Begins the depth-only pass into the shadow map (cleared to 1, the far
/// side of the light's box), moving it from `from` to a depth attachment.
unsafe fn shadow_pass_begin(ctx: &Context, cb: vk::CommandBuffer, map: &Image, from: vk::ImageLayout) {
    use vk::{AccessFlags as A, ImageLayout as L, PipelineStageFlags as S};
    // The previous frame's reads finish before this frame's writes.
    map.transition(
        ctx,
        cb,
        from,
        L::DEPTH_ATTACHMENT_OPTIMAL,
        S::FRAGMENT_SHADER,
        A::empty(),
        S::EARLY_FRAGMENT_TESTS | S::LATE_FRAGMENT_TESTS,
        A::DEPTH_STENCIL_ATTACHMENT_WRITE | A::DEPTH_STENCIL_ATTACHMENT_READ,
    );
    let att = vk::RenderingAttachmentInfo::default()
        .image_view(map.view)
        .image_layout(L::DEPTH_ATTACHMENT_OPTIMAL)
        .load_op(vk::AttachmentLoadOp::CLEAR)
        .store_op(vk::AttachmentStoreOp::STORE)
        .clear_value(vk::ClearValue {
            depth_stencil: vk::ClearDepthStencilValue { depth: 1.0, stencil: 0 },
        });
    let info = vk::RenderingInfo::default()
        .render_area(vk::Rect2D {
            offset: vk::Offset2D { x: 0, y: 0 },
            extent: map.extent,
        })
        .layer_count(1)
        .depth_attachment(&att);
    ctx.device.cmd_begin_rendering(cb, &info);
}

/// After the shadow pass: the map becomes readable by the fragment shaders.
unsafe fn shadow_pass_end(ctx: &Context, cb: vk::CommandBuffer, map: &Image) {
    use vk::{AccessFlags as A, ImageLayout as L, PipelineStageFlags as S};
    map.transition(
        ctx,
        cb,
        L::DEPTH_ATTACHMENT_OPTIMAL,
        L::SHADER_READ_ONLY_OPTIMAL,
        S::LATE_FRAGMENT_TESTS,
        A::DEPTH_STENCIL_ATTACHMENT_WRITE,
        S::FRAGMENT_SHADER,
        A::SHADER_READ,
    );
}

impl BodyRenderer {
    /// A renderer for `width`×`height` images with `msaa` samples per pixel.
    pub fn new(ctx: &Context, width: u32, height: u32, msaa: u32) -> Result<BodyRenderer> {
        if !ctx.dynamic_rendering {
            return Err(Error::Gpu(
                "rendering needs Vulkan 1.3 dynamic rendering, which this device lacks".into(),
            ));
        }
        let samples = samples_flag(msaa)?;
        let lim = &ctx.properties.limits;
        if !lim.framebuffer_color_sample_counts.contains(samples)
            || !lim.framebuffer_depth_sample_counts.contains(samples)
        {
            return Err(Error::Gpu(format!("the device does not render with {msaa}× MSAA")));
        }
        let d = &ctx.device;
        let extent = vk::Extent2D { width, height };
        let module = |name: &str| -> Result<vk::ShaderModule> {
            let bytes = shaders::spirv(name)?;
            let words: Vec<u32> = bytes
                .chunks_exact(4)
                .map(|c| u32::from_le_bytes([c[0], c[1], c[2], c[3]]))
                .collect();
            unsafe { d.create_shader_module(&vk::ShaderModuleCreateInfo::default().code(&words), None) }
                .map_err(|e| Error::Gpu(format!("{name}: {e}")))
        };
        let ranges = [vk::PushConstantRange::default()
            .stage_flags(vk::ShaderStageFlags::VERTEX | vk::ShaderStageFlags::FRAGMENT)
            .size(std::mem::size_of::<BodyPush>() as u32)];
        // Set 0: the shadow map, read by the fragment shaders.
        let set_bindings = [
            vk::DescriptorSetLayoutBinding::default()
                .binding(0)
                .descriptor_type(vk::DescriptorType::SAMPLED_IMAGE)
                .descriptor_count(1)
                .stage_flags(vk::ShaderStageFlags::FRAGMENT),
            vk::DescriptorSetLayoutBinding::default()
                .binding(1)
                .descriptor_type(vk::DescriptorType::SAMPLER)
                .descriptor_count(1)
                .stage_flags(vk::ShaderStageFlags::FRAGMENT),
        ];
        let set_layout = unsafe {
            d.create_descriptor_set_layout(
                &vk::DescriptorSetLayoutCreateInfo::default().bindings(&set_bindings),
                None,
            )
        }
        .map_err(|e| Error::Gpu(format!("body descriptor set layout: {e}")))?;
        let set_layouts = [set_layout];
        let layout = unsafe {
            d.create_pipeline_layout(
                &vk::PipelineLayoutCreateInfo::default()
                    .set_layouts(&set_layouts)
                    .push_constant_ranges(&ranges),
                None,
            )
        }
        .map_err(|e| Error::Gpu(format!("body pipeline layout: {e}")))?;
        /// What differs between the pass's pipelines.
        #[derive(Clone, Copy, PartialEq)]
        enum Kind {
            /// The body or rink into the camera's image.
            Main,
            /// Depth only, from the light, into the shadow map.
            ShadowMap,
            /// The ice under the skater, blended darker where shadowed.
            Receiver,
        }
        let make =
            |vs_name: &str, fs_name: Option<&str>, cull: vk::CullModeFlags, kind: Kind| -> Result<vk::Pipeline> {
                let vs = module(vs_name)?;
                let fs = fs_name.map(module).transpose()?;
                let mut stages = vec![vk::PipelineShaderStageCreateInfo::default()
                    .stage(vk::ShaderStageFlags::VERTEX)
                    .module(vs)
                    .name(c"main")];
                if let Some(fs) = fs {
                    stages.push(
                        vk::PipelineShaderStageCreateInfo::default()
                            .stage(vk::ShaderStageFlags::FRAGMENT)
                            .module(fs)
                            .name(c"main"),
                    );
                }
                let bindings = [
                    vk::VertexInputBindingDescription {
                        binding: 0,
                        stride: 12,
                        input_rate: vk::VertexInputRate::VERTEX,
                    },
                    vk::VertexInputBindingDescription {
                        binding: 1,
                        stride: 12,
                        input_rate: vk::VertexInputRate::VERTEX,
                    },
                    vk::VertexInputBindingDescription {
                        binding: 2,
                        stride: 4,
                        input_rate: vk::VertexInputRate::VERTEX,
                    },
                ];
                let attrs = [
                    vk::VertexInputAttributeDescription {
                        location: 0,
                        binding: 0,
                        format: vk::Format::R32G32B32_SFLOAT,
                        offset: 0,
                    },
                    vk::VertexInputAttributeDescription {
                        location: 1,
                        binding: 1,
                        format: vk::Format::R32G32B32_SFLOAT,
                        offset: 0,
                    },
                    vk::VertexInputAttributeDescription {
                        location: 2,
                        binding: 2,
                        format: vk::Format::R32_UINT,
                        offset: 0,
                    },
                ];
                // The receiver's square comes from gl_VertexIndex alone.
                let vi = if kind == Kind::Receiver {
                    vk::PipelineVertexInputStateCreateInfo::default()
                } else {
                    vk::PipelineVertexInputStateCreateInfo::default()
                        .vertex_binding_descriptions(&bindings)
                        .vertex_attribute_descriptions(&attrs)
                };
                let ia = vk::PipelineInputAssemblyStateCreateInfo::default().topology(if kind == Kind::Receiver {
                    vk::PrimitiveTopology::TRIANGLE_STRIP
                } else {
                    vk::PrimitiveTopology::TRIANGLE_LIST
                });
                let target = if kind == Kind::ShadowMap {
                    vk::Extent2D {
                        width: SHADOW_MAP_SIZE,
                        height: SHADOW_MAP_SIZE,
                    }
                } else {
                    extent
                };
                let viewport = [vk::Viewport {
                    x: 0.0,
                    y: 0.0,
                    width: target.width as f32,
                    height: target.height as f32,
                    min_depth: 0.0,
                    max_depth: 1.0,
                }];
                let scissor = [vk::Rect2D {
                    offset: vk::Offset2D { x: 0, y: 0 },
                    extent: target,
                }];
                let vp = vk::PipelineViewportStateCreateInfo::default()
                    .viewports(&viewport)
                    .scissors(&scissor);
                // Meshes are counter-clockwise seen from outside in a Y-up world; the
                // camera's y-down image mirrors that, so front faces are clockwise here.
                let rs = vk::PipelineRasterizationStateCreateInfo::default()
                    .polygon_mode(vk::PolygonMode::FILL)
                    .cull_mode(cull)
                    .front_face(vk::FrontFace::CLOCKWISE)
                    .line_width(1.0);
                let ms = vk::PipelineMultisampleStateCreateInfo::default().rasterization_samples(
                    if kind == Kind::ShadowMap {
                        vk::SampleCountFlags::TYPE_1
                    } else {
                        samples
                    },
                );
                // The camera's depth is reversed (near = 1); the light's is not.
                let ds = match kind {
                    Kind::Main => vk::PipelineDepthStencilStateCreateInfo::default()
                        .depth_test_enable(true)
                        .depth_write_enable(true)
                        .depth_compare_op(vk::CompareOp::GREATER),
                    Kind::ShadowMap => vk::PipelineDepthStencilStateCreateInfo::default()
                        .depth_test_enable(true)
                        .depth_write_enable(true)
                        .depth_compare_op(vk::CompareOp::LESS),
                    Kind::Receiver => vk::PipelineDepthStencilStateCreateInfo::default()
                        .depth_test_enable(true)
                        .depth_write_enable(false)
                        .depth_compare_op(vk::CompareOp::GREATER),
                };
                let blend = [if kind == Kind::Receiver {
                    // dst × (1 − a): the shader writes black with the shadow's strength.
                    vk::PipelineColorBlendAttachmentState::default()
                        .blend_enable(true)
                        .src_color_blend_factor(vk::BlendFactor::SRC_ALPHA)
                        .dst_color_blend_factor(vk::BlendFactor::ONE_MINUS_SRC_ALPHA)
                        .color_blend_op(vk::BlendOp::ADD)
                        .src_alpha_blend_factor(vk::BlendFactor::ZERO)
                        .dst_alpha_blend_factor(vk::BlendFactor::ONE)
                        .alpha_blend_op(vk::BlendOp::ADD)
                        .color_write_mask(vk::ColorComponentFlags::RGBA)
                } else {
                    vk::PipelineColorBlendAttachmentState::default().color_write_mask(vk::ColorComponentFlags::RGBA)
                }];
                let no_blend: [vk::PipelineColorBlendAttachmentState; 0] = [];
                let cb = vk::PipelineColorBlendStateCreateInfo::default().attachments(if kind == Kind::ShadowMap {
                    &no_blend
                } else {
                    &blend
                });
                let formats = [COLOR_FORMAT];
                let no_formats: [vk::Format; 0] = [];
                let mut rendering = vk::PipelineRenderingCreateInfo::default()
                    .color_attachment_formats(if kind == Kind::ShadowMap { &no_formats } else { &formats })
                    .depth_attachment_format(DEPTH_FORMAT);
                let info = [vk::GraphicsPipelineCreateInfo::default()
                    .stages(&stages)
                    .vertex_input_state(&vi)
                    .input_assembly_state(&ia)
                    .viewport_state(&vp)
                    .rasterization_state(&rs)
                    .multisample_state(&ms)
                    .depth_stencil_state(&ds)
                    .color_blend_state(&cb)
                    .layout(layout)
                    .push_next(&mut rendering)];
                let pipeline = unsafe { d.create_graphics_pipelines(vk::PipelineCache::null(), &info, None) }
                    .map_err(|(_, e)| Error::Gpu(format!("{vs_name} graphics pipeline: {e}")))?[0];
                unsafe {
                    d.destroy_shader_module(vs, None);
                    if let Some(fs) = fs {
                        d.destroy_shader_module(fs, None);
                    }
                }
                Ok(pipeline)
            };
        let pipeline = make("body.vert", Some("body.frag"), vk::CullModeFlags::BACK, Kind::Main)?;
        // Both faces go into the shadow map: the body's own bias keeps it from shadowing itself.
        let shadow_map_pipeline = make("shadow_map.vert", None, vk::CullModeFlags::NONE, Kind::ShadowMap)?;
        let receiver_pipeline = make(
            "shadow_receiver.vert",
            Some("shadow_receiver.frag"),
            vk::CullModeFlags::NONE,
            Kind::Receiver,
        )?;
        let seg_pipeline = make("body.vert", Some("body_seg.frag"), vk::CullModeFlags::BACK, Kind::Main)?;
        let shadow_map = Image::new(
            ctx,
            "shadow_map",
            DEPTH_FORMAT,
            vk::Extent2D {
                width: SHADOW_MAP_SIZE,
                height: SHADOW_MAP_SIZE,
            },
            vk::SampleCountFlags::TYPE_1,
            vk::ImageUsageFlags::SAMPLED,
        )?;
        // Nearest texels with the comparison in the sampler; the shader
        // filters 3×3 itself (no linear-filter support needed for depth).
        let sampler = unsafe {
            d.create_sampler(
                &vk::SamplerCreateInfo::default()
                    .mag_filter(vk::Filter::NEAREST)
                    .min_filter(vk::Filter::NEAREST)
                    .mipmap_mode(vk::SamplerMipmapMode::NEAREST)
                    .address_mode_u(vk::SamplerAddressMode::CLAMP_TO_EDGE)
                    .address_mode_v(vk::SamplerAddressMode::CLAMP_TO_EDGE)
                    .address_mode_w(vk::SamplerAddressMode::CLAMP_TO_EDGE)
                    .compare_enable(true)
                    .compare_op(vk::CompareOp::LESS_OR_EQUAL)
                    .max_lod(0.0),
                None,
            )
        }
        .map_err(|e| Error::Gpu(format!("shadow sampler: {e}")))?;
        let pool_sizes = [
            vk::DescriptorPoolSize {
                ty: vk::DescriptorType::SAMPLED_IMAGE,
                descriptor_count: 1,
            },
            vk::DescriptorPoolSize {
                ty: vk::DescriptorType::SAMPLER,
                descriptor_count: 1,
            },
        ];
        let pool = unsafe {
            d.create_descriptor_pool(
                &vk::DescriptorPoolCreateInfo::default()
                    .max_sets(1)
                    .pool_sizes(&pool_sizes),
                None,
            )
        }
        .map_err(|e| Error::Gpu(format!("body descriptor pool: {e}")))?;
        let set = unsafe {
            d.allocate_descriptor_sets(
                &vk::DescriptorSetAllocateInfo::default()
                    .descriptor_pool(pool)
                    .set_layouts(&set_layouts),
            )
        }
        .map_err(|e| Error::Gpu(format!("body descriptor set: {e}")))?[0];
        let image_info = [vk::DescriptorImageInfo {
            sampler: vk::Sampler::null(),
            image_view: shadow_map.view,
            image_layout: vk::ImageLayout::SHADER_READ_ONLY_OPTIMAL,
        }];
        let sampler_info = [vk::DescriptorImageInfo {
            sampler,
            image_view: vk::ImageView::null(),
            image_layout: vk::ImageLayout::UNDEFINED,
        }];
        unsafe {
            d.update_descriptor_sets(
                &[
                    vk::WriteDescriptorSet::default()
                        .dst_set(set)
                        .dst_binding(0)
                        .descriptor_type(vk::DescriptorType::SAMPLED_IMAGE)
                        .image_info(&image_info),
                    vk::WriteDescriptorSet::default()
                        .dst_set(set)
                        .dst_binding(1)
                        .descriptor_type(vk::DescriptorType::SAMPLER)
                        .image_info(&sampler_info),
                ],
                &[],
            )
        };
        // The map lives in SHADER_READ_ONLY_OPTIMAL between frames; it starts
        // cleared (all lit) so that a frame without a skater shadow reads
        // something defined.
        ctx.submit_and_wait(|cb| unsafe {
            shadow_pass_begin(ctx, cb, &shadow_map, vk::ImageLayout::UNDEFINED);
            d.cmd_end_rendering(cb);
            shadow_pass_end(ctx, cb, &shadow_map);
        })?;
        let one = vk::SampleCountFlags::TYPE_1;
        let color_ms = if samples != one {
            Some(Image::new(
                ctx,
                "color_ms",
                COLOR_FORMAT,
                extent,
                samples,
                // Not transient: a prepared background is copied into it.
                vk::ImageUsageFlags::TRANSFER_DST,
            )?)
        } else {
            None
        };
        let color = Image::new(
            ctx,
            "color",
            COLOR_FORMAT,
            extent,
            one,
            vk::ImageUsageFlags::TRANSFER_SRC | vk::ImageUsageFlags::TRANSFER_DST,
        )?;
        let depth = Image::new(
            ctx,
            "depth",
            DEPTH_FORMAT,
            extent,
            samples,
            if samples == one {
                vk::ImageUsageFlags::TRANSFER_SRC | vk::ImageUsageFlags::TRANSFER_DST
            } else {
                vk::ImageUsageFlags::TRANSFER_DST
            },
        )?;
        // With MSAA, sample 0 of each pixel's depth is resolved into a
        // single-sample image for readback (labels' visibility, depth output).
        let depth_resolve = if samples != one {
            Some(Image::new(
                ctx,
                "depth_resolve",
                DEPTH_FORMAT,
                extent,
                one,
                vk::ImageUsageFlags::TRANSFER_SRC,
            )?)
        } else {
            None
        };
        let depth_readback = Buffer::new(
            ctx,
            "depth_readback",
            (width * height * 4) as u64,
            vk::BufferUsageFlags::empty(),
            MemoryLocation::GpuToCpu,
        )?;
        let readback = Buffer::new(
            ctx,
            "color_readback",
            (width * height * 4) as u64,
            vk::BufferUsageFlags::empty(),
            MemoryLocation::GpuToCpu,
        )?;
        Ok(BodyRenderer {
            pipeline,
            shadow_map_pipeline,
            receiver_pipeline,
            set_layout,
            pool,
            set,
            sampler,
            shadow_map,
            layout,
            color_ms,
            color,
            depth,
            depth_resolve,
            depth_readback,
            readback,
            extent,
            seg_pipeline,
            samples,
            device: d.clone(),
        })
    }

    /// Renders frame `frame` of a posed batch (which must have normals) seen by
    /// `camera`; returns RGBA8 sRGB pixels, rows top to bottom.
    pub fn render(
        &self,
        ctx: &Context,
        mesh: &BodyMesh,
        posed: &PosedBatch,
        frame: usize,
        camera: &Camera,
        outfit: u32,
    ) -> Result<Vec<u8>> {
        self.render_in(ctx, None, mesh, posed, frame, camera, outfit, None)
    }

    /// [`BodyRenderer::render`] with a static scene drawn in the same pass
    /// and, given the skater's `shadow` box, the skater's shadow on the ice
    /// and on itself from a shadow map rendered first.
    #[allow(clippy::too_many_arguments)]
    pub fn render_in(
        &self,
        ctx: &Context,
        scene: Option<&SceneMesh>,
        mesh: &BodyMesh,
        posed: &PosedBatch,
        frame: usize,
        camera: &Camera,
        outfit: u32,
        shadow: Option<ShadowBox>,
    ) -> Result<Vec<u8>> {
        self.draw(ctx, scene, mesh, posed, frame, camera, outfit, shadow, true, false)
            .map(|(c, _)| c)
    }

    /// [`BodyRenderer::render_in`] that also reads the depth buffer back:
    /// per pixel (rows top to bottom) the reversed-Z depth `near / z`
    /// (0 where nothing was drawn); with MSAA, each pixel's sample 0.
    #[allow(clippy::too_many_arguments)]
    pub fn render_with_depth(
        &self,
        ctx: &Context,
        scene: Option<&SceneMesh>,
        mesh: &BodyMesh,
        posed: &PosedBatch,
        frame: usize,
        camera: &Camera,
        outfit: u32,
    ) -> Result<(Vec<u8>, Vec<f32>)> {
        self.draw(ctx, scene, mesh, posed, frame, camera, outfit, None, true, true)
    }

    /// The raster pass alone, without copying the image back (for `odah
    /// bench render`, which times raster and readback apart).
    #[allow(clippy::too_many_arguments)]
    pub fn raster_only(
        &self,
        ctx: &Context,
        scene: Option<&SceneMesh>,
        mesh: &BodyMesh,
        posed: &PosedBatch,
        frame: usize,
        camera: &Camera,
        outfit: u32,
        shadow: Option<ShadowBox>,
    ) -> Result<()> {
        self.draw(ctx, scene, mesh, posed, frame, camera, outfit, shadow, false, false)
            .map(|_| ())
    }

    #[allow(clippy::too_many_arguments)]
    fn draw(
        &self,
        ctx: &Context,
        scene: Option<&SceneMesh>,
        mesh: &BodyMesh,
        posed: &PosedBatch,
        frame: usize,
        camera: &Camera,
        outfit: u32,
        shadow: Option<ShadowBox>,
        readback: bool,
        want_depth: bool,
    ) -> Result<(Vec<u8>, Vec<f32>)> {
        self.draw_mode(
            ctx, scene, None, mesh, posed, frame, camera, outfit, shadow, readback, want_depth, false,
        )
    }

    /// Begins a pass into the camera's attachments with the shadow map's
    /// descriptor set bound (every body and rink shader declares it).
    unsafe fn begin_camera_pass(
        &self,
        cb: vk::CommandBuffer,
        color: &[vk::RenderingAttachmentInfo],
        depth: &vk::RenderingAttachmentInfo,
    ) {
        let info = vk::RenderingInfo::default()
            .render_area(vk::Rect2D {
                offset: vk::Offset2D { x: 0, y: 0 },
                extent: self.extent,
            })
            .layer_count(1)
            .color_attachments(color)
            .depth_attachment(depth);
        self.device.cmd_begin_rendering(cb, &info);
        self.device
            .cmd_bind_descriptor_sets(cb, vk::PipelineBindPoint::GRAPHICS, self.layout, 0, &[self.set], &[]);
    }

    /// Renders the static scene alone for `camera`, to be copied under every
    /// frame that camera sees ([`BodyRenderer::render_on`]) instead of
    /// drawing it again.
    pub fn background(&self, ctx: &Context, scene: &SceneMesh, camera: &Camera) -> Result<Background> {
        let color = Image::new(
            ctx,
            "background_color",
            COLOR_FORMAT,
            self.extent,
            self.samples,
            vk::ImageUsageFlags::TRANSFER_SRC,
        )?;
        let depth = Image::new(
            ctx,
            "background_depth",
            DEPTH_FORMAT,
            self.extent,
            self.samples,
            vk::ImageUsageFlags::TRANSFER_SRC,
        )?;
        let push = BodyPush::new(camera, 0);
        let d = &self.device;
        ctx.submit_and_wait(|cb| unsafe {
            use vk::{AccessFlags as A, ImageLayout as L, PipelineStageFlags as S};
            color.transition(
                ctx,
                cb,
                L::UNDEFINED,
                L::COLOR_ATTACHMENT_OPTIMAL,
                S::TOP_OF_PIPE,
                A::empty(),
                S::COLOR_ATTACHMENT_OUTPUT,
                A::COLOR_ATTACHMENT_WRITE,
            );
            depth.transition(
                ctx,
                cb,
                L::UNDEFINED,
                L::DEPTH_ATTACHMENT_OPTIMAL,
                S::TOP_OF_PIPE,
                A::empty(),
                S::EARLY_FRAGMENT_TESTS | S::LATE_FRAGMENT_TESTS,
                A::DEPTH_STENCIL_ATTACHMENT_WRITE | A::DEPTH_STENCIL_ATTACHMENT_READ,
            );
            let color_atts = [color_attachment(color.view, false, CLEAR)];
            self.begin_camera_pass(cb, &color_atts, &depth_attachment(depth.view, false, true));
            d.cmd_bind_pipeline(cb, vk::PipelineBindPoint::GRAPHICS, self.pipeline);
            d.cmd_push_constants(
                cb,
                self.layout,
                vk::ShaderStageFlags::VERTEX | vk::ShaderStageFlags::FRAGMENT,
                0,
                bytemuck::bytes_of(&push),
            );
            d.cmd_bind_vertex_buffers(
                cb,
                0,
                &[scene.verts.raw, scene.normals.raw, scene.parts.raw],
                &[0, 0, 0],
            );
            d.cmd_bind_index_buffer(cb, scene.index.raw, 0, vk::IndexType::UINT32);
            d.cmd_draw_indexed(cb, scene.index_count, 1, 0, 0, 0);
            d.cmd_end_rendering(cb);
            color.transition(
                ctx,
                cb,
                L::COLOR_ATTACHMENT_OPTIMAL,
                L::TRANSFER_SRC_OPTIMAL,
                S::COLOR_ATTACHMENT_OUTPUT,
                A::COLOR_ATTACHMENT_WRITE,
                S::TRANSFER,
                A::TRANSFER_READ,
            );
            depth.transition(
                ctx,
                cb,
                L::DEPTH_ATTACHMENT_OPTIMAL,
                L::TRANSFER_SRC_OPTIMAL,
                S::LATE_FRAGMENT_TESTS,
                A::DEPTH_STENCIL_ATTACHMENT_WRITE,
                S::TRANSFER,
                A::TRANSFER_READ,
            );
        })?;
        Ok(Background { color, depth })
    }

    /// [`BodyRenderer::render_with_depth`] over a prepared background: the
    /// scene is copied in, not drawn; the skater's shadow (given its box) and
    /// the body are drawn on it.
    #[allow(clippy::too_many_arguments)]
    pub fn render_on(
        &self,
        ctx: &Context,
        bg: &Background,
        mesh: &BodyMesh,
        posed: &PosedBatch,
        frame: usize,
        camera: &Camera,
        outfit: u32,
        shadow: Option<ShadowBox>,
        want_depth: bool,
    ) -> Result<(Vec<u8>, Vec<f32>)> {
        self.draw_mode(
            ctx,
            None,
            Some(bg),
            mesh,
            posed,
            frame,
            camera,
            outfit,
            shadow,
            true,
            want_depth,
            false,
        )
    }

    /// Part labels of every pixel (0: background or rink, 1 + the index in
    /// `PART_NAMES` for the body), for segmentation masks. Use a renderer
    /// with one sample per pixel: resolved edges would mix parts.
    #[allow(clippy::too_many_arguments)]
    pub fn render_parts(
        &self,
        ctx: &Context,
        scene: Option<&SceneMesh>,
        mesh: &BodyMesh,
        posed: &PosedBatch,
        frame: usize,
        camera: &Camera,
    ) -> Result<Vec<u8>> {
        let (rgba, _) = self.draw_mode(ctx, scene, None, mesh, posed, frame, camera, 0, None, true, false, true)?;
        Ok(rgba
            .chunks_exact(4)
            .map(|p| ((p[0] as f32 / 30.0).round() as u8).min(7))
            .collect())
    }

    #[allow(clippy::too_many_arguments)]
    fn draw_mode(
        &self,
        ctx: &Context,
        scene: Option<&SceneMesh>,
        bg: Option<&Background>,
        mesh: &BodyMesh,
        posed: &PosedBatch,
        frame: usize,
        camera: &Camera,
        outfit: u32,
        shadow: Option<ShadowBox>,
        readback: bool,
        want_depth: bool,
        seg: bool,
    ) -> Result<(Vec<u8>, Vec<f32>)> {
        if camera.width != self.extent.width || camera.height != self.extent.height {
            return Err(Error::Invalid(format!(
                "camera is {}×{}, the renderer {}×{}",
                camera.width, camera.height, self.extent.width, self.extent.height
            )));
        }
        let normals = posed
            .normals
            .as_ref()
            .ok_or_else(|| Error::Invalid("the posed batch has no normals".into()))?;
        if frame >= posed.num_frames {
            return Err(Error::Invalid(format!(
                "frame {frame} of a batch of {}",
                posed.num_frames
            )));
        }
        // Masks need no light; without a scene there is no ice to shadow, but
        // the body still shadows itself.
        let shadow = if seg { None } else { shadow };
        let push = BodyPush::new(camera, outfit).with_shadow(shadow);
        let offset = (frame * mesh.num_verts * 12) as u64;
        let d = &self.device;
        ctx.submit_and_wait(|cb| unsafe {
            use vk::{AccessFlags as A, ImageLayout as L, PipelineStageFlags as S};
            let target = self.color_ms.as_ref().unwrap_or(&self.color);
            let bind_vertices = |verts: vk::Buffer, normals: vk::Buffer, parts: vk::Buffer, at: u64| {
                d.cmd_bind_vertex_buffers(cb, 0, &[verts, normals, parts], &[at, at, 0]);
            };
            // The shadow map first: the skater seen from the light.
            if shadow.is_some() {
                shadow_pass_begin(ctx, cb, &self.shadow_map, L::SHADER_READ_ONLY_OPTIMAL);
                d.cmd_bind_pipeline(cb, vk::PipelineBindPoint::GRAPHICS, self.shadow_map_pipeline);
                d.cmd_push_constants(
                    cb,
                    self.layout,
                    vk::ShaderStageFlags::VERTEX | vk::ShaderStageFlags::FRAGMENT,
                    0,
                    bytemuck::bytes_of(&push),
                );
                bind_vertices(posed.verts.raw, normals.raw, mesh.parts.raw, offset);
                d.cmd_bind_index_buffer(cb, mesh.index.raw, 0, vk::IndexType::UINT32);
                d.cmd_draw_indexed(cb, mesh.index_count, 1, 0, 0, 0);
                d.cmd_end_rendering(cb);
                shadow_pass_end(ctx, cb, &self.shadow_map);
            }
            // Every attachment starts the frame fresh (its old content is cleared).
            let fresh_color = |img: &Image| {
                let (stage, access) = (S::COLOR_ATTACHMENT_OUTPUT, A::COLOR_ATTACHMENT_WRITE);
                img.transition(
                    ctx,
                    cb,
                    L::UNDEFINED,
                    L::COLOR_ATTACHMENT_OPTIMAL,
                    S::TOP_OF_PIPE,
                    A::empty(),
                    stage,
                    access,
                );
            };
            // With a background, the target and depth start as copies of it.
            let copy_in = |src: &Image, dst: &Image, layout: L, stage: S, access: A| {
                dst.transition(
                    ctx,
                    cb,
                    L::UNDEFINED,
                    L::TRANSFER_DST_OPTIMAL,
                    S::TOP_OF_PIPE,
                    A::empty(),
                    S::TRANSFER,
                    A::TRANSFER_WRITE,
                );
                let aspect = src.aspect();
                let sub = vk::ImageSubresourceLayers {
                    aspect_mask: aspect,
                    mip_level: 0,
                    base_array_layer: 0,
                    layer_count: 1,
                };
                let region = [vk::ImageCopy::default()
                    .src_subresource(sub)
                    .dst_subresource(sub)
                    .extent(vk::Extent3D {
                        width: self.extent.width,
                        height: self.extent.height,
                        depth: 1,
                    })];
                d.cmd_copy_image(
                    cb,
                    src.raw,
                    L::TRANSFER_SRC_OPTIMAL,
                    dst.raw,
                    L::TRANSFER_DST_OPTIMAL,
                    &region,
                );
                dst.transition(
                    ctx,
                    cb,
                    L::TRANSFER_DST_OPTIMAL,
                    layout,
                    S::TRANSFER,
                    A::TRANSFER_WRITE,
                    stage,
                    access,
                );
            };
            match bg {
                Some(b) => copy_in(
                    &b.color,
                    target,
                    L::COLOR_ATTACHMENT_OPTIMAL,
                    S::COLOR_ATTACHMENT_OUTPUT,
                    A::COLOR_ATTACHMENT_WRITE | A::COLOR_ATTACHMENT_READ,
                ),
                None => fresh_color(target),
            }
            if self.color_ms.is_some() {
                fresh_color(&self.color);
            }
            let fresh_depth = |img: &Image| {
                img.transition(
                    ctx,
                    cb,
                    L::UNDEFINED,
                    L::DEPTH_ATTACHMENT_OPTIMAL,
                    S::TOP_OF_PIPE,
                    A::empty(),
                    S::EARLY_FRAGMENT_TESTS | S::LATE_FRAGMENT_TESTS | S::COLOR_ATTACHMENT_OUTPUT,
                    A::DEPTH_STENCIL_ATTACHMENT_WRITE | A::DEPTH_STENCIL_ATTACHMENT_READ | A::COLOR_ATTACHMENT_WRITE,
                );
            };
            match bg {
                Some(b) => copy_in(
                    &b.depth,
                    &self.depth,
                    L::DEPTH_ATTACHMENT_OPTIMAL,
                    S::EARLY_FRAGMENT_TESTS | S::LATE_FRAGMENT_TESTS,
                    A::DEPTH_STENCIL_ATTACHMENT_WRITE | A::DEPTH_STENCIL_ATTACHMENT_READ,
                ),
                None => fresh_depth(&self.depth),
            }
            if let (true, Some(r)) = (want_depth, &self.depth_resolve) {
                fresh_depth(r);
            }
            let mut color_att = color_attachment(
                target.view,
                bg.is_some(),
                if seg { [0.0, 0.0, 0.0, 1.0] } else { CLEAR },
            );
            if self.color_ms.is_some() {
                color_att = color_att
                    .resolve_mode(vk::ResolveModeFlags::AVERAGE)
                    .resolve_image_view(self.color.view)
                    .resolve_image_layout(L::COLOR_ATTACHMENT_OPTIMAL)
                    .store_op(vk::AttachmentStoreOp::DONT_CARE);
            }
            let color_atts = [color_att];
            let mut depth_att = depth_attachment(self.depth.view, bg.is_some(), false);
            if want_depth {
                depth_att = match &self.depth_resolve {
                    Some(r) => depth_att
                        .resolve_mode(vk::ResolveModeFlags::SAMPLE_ZERO)
                        .resolve_image_view(r.view)
                        .resolve_image_layout(L::DEPTH_ATTACHMENT_OPTIMAL),
                    None => depth_att.store_op(vk::AttachmentStoreOp::STORE),
                };
            }
            self.begin_camera_pass(cb, &color_atts, &depth_att);
            let use_pipeline = |p: vk::Pipeline| {
                d.cmd_bind_pipeline(cb, vk::PipelineBindPoint::GRAPHICS, p);
                d.cmd_push_constants(
                    cb,
                    self.layout,
                    vk::ShaderStageFlags::VERTEX | vk::ShaderStageFlags::FRAGMENT,
                    0,
                    bytemuck::bytes_of(&push),
                );
            };
            let draw_body = || {
                bind_vertices(posed.verts.raw, normals.raw, mesh.parts.raw, offset);
                d.cmd_bind_index_buffer(cb, mesh.index.raw, 0, vk::IndexType::UINT32);
                d.cmd_draw_indexed(cb, mesh.index_count, 1, 0, 0, 0);
            };
            let main = if seg { self.seg_pipeline } else { self.pipeline };
            if let Some(sc) = scene {
                use_pipeline(main);
                d.cmd_bind_vertex_buffers(cb, 0, &[sc.verts.raw, sc.normals.raw, sc.parts.raw], &[0, 0, 0]);
                d.cmd_bind_index_buffer(cb, sc.index.raw, 0, vk::IndexType::UINT32);
                d.cmd_draw_indexed(cb, sc.index_count, 1, 0, 0, 0);
            }
            // The skater's shadow on the ice, before the skater.
            if (scene.is_some() || bg.is_some()) && shadow.is_some() {
                use_pipeline(self.receiver_pipeline);
                d.cmd_draw(cb, 4, 1, 0, 0);
            }
            use_pipeline(main);
            draw_body();
            d.cmd_end_rendering(cb);
            if want_depth {
                let src = self.depth_resolve.as_ref().unwrap_or(&self.depth);
                src.transition(
                    ctx,
                    cb,
                    L::DEPTH_ATTACHMENT_OPTIMAL,
                    L::TRANSFER_SRC_OPTIMAL,
                    S::LATE_FRAGMENT_TESTS | S::COLOR_ATTACHMENT_OUTPUT,
                    A::DEPTH_STENCIL_ATTACHMENT_WRITE | A::COLOR_ATTACHMENT_WRITE,
                    S::TRANSFER,
                    A::TRANSFER_READ,
                );
                src.copy_to_buffer(ctx, cb, &self.depth_readback);
            }
            if !readback {
                return;
            }
            self.color.transition(
                ctx,
                cb,
                L::COLOR_ATTACHMENT_OPTIMAL,
                L::TRANSFER_SRC_OPTIMAL,
                S::COLOR_ATTACHMENT_OUTPUT,
                A::COLOR_ATTACHMENT_WRITE,
                S::TRANSFER,
                A::TRANSFER_READ,
            );
            self.color.copy_to_buffer(ctx, cb, &self.readback);
            let mb = [vk::MemoryBarrier::default()
                .src_access_mask(A::TRANSFER_WRITE)
                .dst_access_mask(A::HOST_READ)];
            d.cmd_pipeline_barrier(cb, S::TRANSFER, S::HOST, vk::DependencyFlags::empty(), &mb, &[], &[]);
        })?;
        let n = (self.extent.width * self.extent.height) as usize;
        let depth = if want_depth {
            self.depth_readback.read::<f32>(ctx, n)?
        } else {
            Vec::new()
        };
        if !readback {
            return Ok((Vec::new(), depth));
        }
        Ok((self.readback.read::<u8>(ctx, n * 4)?, depth))
    }
}

impl Drop for BodyRenderer {
    fn drop(&mut self) {
        unsafe {
            self.device.destroy_pipeline(self.pipeline, None);
            self.device.destroy_pipeline(self.shadow_map_pipeline, None);
            self.device.destroy_pipeline(self.receiver_pipeline, None);
            self.device.destroy_pipeline(self.seg_pipeline, None);
            self.device.destroy_pipeline_layout(self.layout, None);
            self.device.destroy_descriptor_pool(self.pool, None);
            self.device.destroy_descriptor_set_layout(self.set_layout, None);
            self.device.destroy_sampler(self.sampler, None);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn push_block_and_shadow_map_match_the_shaders() {
        for name in [
            "body.vert",
            "body.frag",
            "shadow_map.vert",
            "shadow_receiver.vert",
            "shadow_receiver.frag",
            "body_seg.frag",
        ] {
            let r = shaders::reflect(name).unwrap();
            assert!(r.naga_checked, "{name}");
            assert_eq!(r.push_constant_size as usize, std::mem::size_of::<BodyPush>(), "{name}");
            // Only the shadow map, at set 0 binding 0, as the pipeline layout declares.
            assert!(
                r.bindings.len() <= 1,
                "{name} binds more than the shadow map: {:?}",
                r.bindings
            );
        }
        assert_eq!(std::mem::size_of::<BodyPush>(), 128);
    }

    #[test]
    fn shadow_box_holds_the_points() {
        let pts = [glam::DVec3::new(10.0, 0.0, 1.0), glam::DVec3::new(10.6, 1.7, 1.4)];
        let b = ShadowBox::around(&pts).unwrap();
        for p in pts {
            assert!((p - b.centre).length() < b.half_size);
        }
        assert!(ShadowBox::around(&[]).is_none());
    }
}
