//! The body raster pass (glsl/body.vert, glsl/body.frag): draws a posed frame
//! straight from the skinning pass's vertex and normal buffers (no host
//! round-trip), with MSAA and reversed-Z depth, into an sRGB colour image.

use super::camera::Camera;
use crate::gpu::lbs::PosedBatch;
use crate::gpu::{shaders, Buffer, Context, Image};
use crate::{Error, Result};
use ash::vk;
use gpu_allocator::MemoryLocation;

/// Push constants shared by both body shaders (std430 layout: 112 bytes, the
/// struct rounded up to its 16-byte alignment).
#[repr(C)]
#[derive(Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
pub struct BodyPush {
    /// Clip from positions relative to `origin` (column-major).
    pub view_proj: [f32; 16],
    /// xyz: the local origin (camera centre).
    pub origin: [f32; 4],
    /// xyz: direction towards the light.
    pub light_dir: [f32; 4],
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
            outfit,
            _pad: [0; 3],
        }
    }
}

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
    shadow_pipeline: vk::Pipeline,
    seg_pipeline: vk::Pipeline,
    layout: vk::PipelineLayout,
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
        let layout = unsafe {
            d.create_pipeline_layout(
                &vk::PipelineLayoutCreateInfo::default().push_constant_ranges(&ranges),
                None,
            )
        }
        .map_err(|e| Error::Gpu(format!("body pipeline layout: {e}")))?;
        let make = |vs_name: &str, fs_name: &str, cull: vk::CullModeFlags| -> Result<vk::Pipeline> {
            let vs = module(vs_name)?;
            let fs = module(fs_name)?;
            let stages = [
                vk::PipelineShaderStageCreateInfo::default()
                    .stage(vk::ShaderStageFlags::VERTEX)
                    .module(vs)
                    .name(c"main"),
                vk::PipelineShaderStageCreateInfo::default()
                    .stage(vk::ShaderStageFlags::FRAGMENT)
                    .module(fs)
                    .name(c"main"),
            ];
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
            let vi = vk::PipelineVertexInputStateCreateInfo::default()
                .vertex_binding_descriptions(&bindings)
                .vertex_attribute_descriptions(&attrs);
            let ia = vk::PipelineInputAssemblyStateCreateInfo::default().topology(vk::PrimitiveTopology::TRIANGLE_LIST);
            let viewport = [vk::Viewport {
                x: 0.0,
                y: 0.0,
                width: width as f32,
                height: height as f32,
                min_depth: 0.0,
                max_depth: 1.0,
            }];
            let scissor = [vk::Rect2D {
                offset: vk::Offset2D { x: 0, y: 0 },
                extent,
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
            let ms = vk::PipelineMultisampleStateCreateInfo::default().rasterization_samples(samples);
            let ds = vk::PipelineDepthStencilStateCreateInfo::default()
                .depth_test_enable(true)
                .depth_write_enable(true)
                .depth_compare_op(vk::CompareOp::GREATER);
            let blend =
                [vk::PipelineColorBlendAttachmentState::default().color_write_mask(vk::ColorComponentFlags::RGBA)];
            let cb = vk::PipelineColorBlendStateCreateInfo::default().attachments(&blend);
            let formats = [COLOR_FORMAT];
            let mut rendering = vk::PipelineRenderingCreateInfo::default()
                .color_attachment_formats(&formats)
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
                d.destroy_shader_module(fs, None);
            }
            Ok(pipeline)
        };
        let pipeline = make("body.vert", "body.frag", vk::CullModeFlags::BACK)?;
        // The flattened shadow's triangles can face either way.
        let shadow_pipeline = make("body_shadow.vert", "body_shadow.frag", vk::CullModeFlags::NONE)?;
        let seg_pipeline = make("body.vert", "body_seg.frag", vk::CullModeFlags::BACK)?;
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
            layout,
            color_ms,
            color,
            depth,
            depth_resolve,
            depth_readback,
            readback,
            extent,
            shadow_pipeline,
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
        self.render_in(ctx, None, mesh, posed, frame, camera, outfit)
    }

    /// [`BodyRenderer::render`] with a static scene drawn in the same pass.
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
    ) -> Result<Vec<u8>> {
        self.draw(ctx, scene, mesh, posed, frame, camera, outfit, true, false)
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
        self.draw(ctx, scene, mesh, posed, frame, camera, outfit, true, true)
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
    ) -> Result<()> {
        self.draw(ctx, scene, mesh, posed, frame, camera, outfit, false, false)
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
        readback: bool,
        want_depth: bool,
    ) -> Result<(Vec<u8>, Vec<f32>)> {
        self.draw_mode(
            ctx, scene, None, mesh, posed, frame, camera, outfit, readback, want_depth, false,
        )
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
            let depth_att = depth_attachment(depth.view, false, true);
            let info = vk::RenderingInfo::default()
                .render_area(vk::Rect2D {
                    offset: vk::Offset2D { x: 0, y: 0 },
                    extent: self.extent,
                })
                .layer_count(1)
                .color_attachments(&color_atts)
                .depth_attachment(&depth_att);
            d.cmd_begin_rendering(cb, &info);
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
    /// scene is copied in, not drawn; the shadow and the body are drawn on it.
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
        let (rgba, _) = self.draw_mode(ctx, scene, None, mesh, posed, frame, camera, 0, true, false, true)?;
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
        let push = BodyPush::new(camera, outfit);
        let offset = (frame * mesh.num_verts * 12) as u64;
        let d = &self.device;
        ctx.submit_and_wait(|cb| unsafe {
            use vk::{AccessFlags as A, ImageLayout as L, PipelineStageFlags as S};
            let target = self.color_ms.as_ref().unwrap_or(&self.color);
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
            let info = vk::RenderingInfo::default()
                .render_area(vk::Rect2D {
                    offset: vk::Offset2D { x: 0, y: 0 },
                    extent: self.extent,
                })
                .layer_count(1)
                .color_attachments(&color_atts)
                .depth_attachment(&depth_att);
            d.cmd_begin_rendering(cb, &info);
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
                d.cmd_bind_vertex_buffers(
                    cb,
                    0,
                    &[posed.verts.raw, normals.raw, mesh.parts.raw],
                    &[offset, offset, 0],
                );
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
            if (scene.is_some() || bg.is_some()) && !seg {
                use_pipeline(self.shadow_pipeline);
                draw_body();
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
            self.device.destroy_pipeline(self.shadow_pipeline, None);
            self.device.destroy_pipeline(self.seg_pipeline, None);
            self.device.destroy_pipeline_layout(self.layout, None);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn push_block_matches_both_shaders() {
        for name in [
            "body.vert",
            "body.frag",
            "body_shadow.vert",
            "body_shadow.frag",
            "body_seg.frag",
        ] {
            let r = shaders::reflect(name).unwrap();
            assert!(r.naga_checked, "{name}");
            assert_eq!(r.push_constant_size as usize, std::mem::size_of::<BodyPush>(), "{name}");
            assert!(
                r.bindings.is_empty(),
                "{name} binds buffers the pipeline layout does not declare"
            );
        }
    }
}
