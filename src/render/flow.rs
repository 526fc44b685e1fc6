//! Forward optical flow, exact from the geometry: for every pixel of frame
//! t, where the surface point it shows (the skater's skinned mesh, or the
//! rink and hall) appears in frame t + 1, minus the pixel's centre, and
//! whether that point is still seen there.
//!
//! Two passes in one submission (glsl/flow.vert, flow.frag,
//! flow_depth.vert): the depth of frame t + 1 through t + 1's camera; then
//! frame t drawn through t's camera, each fragment carrying its own surface
//! point projected through t + 1's camera (the vertex's position at t + 1,
//! interpolated perspective-correctly, so it is the same point of the
//! triangle). One sample per pixel, so no edge mixes two motions. The CPU
//! turns the projections into pixels in f64 and marks a point occluded
//! where it lies behind frame t + 1's surface at its new pixel (or leaves
//! the image). A tracking camera's turn between the frames moves the rink
//! too; a static camera's rink has zero flow.

use super::body_pass::{BodyMesh, SceneMesh, DEPTH_FORMAT, NEAR};
use super::Camera;
use crate::body::lbs_gpu::PosedBatch;
use crate::gpu::graphics::{Blend, DepthTest, GraphicsDesc, GraphicsPipeline};
use crate::gpu::{Buffer, Context, Image, PipelineLayout};
use crate::{Error, Result};
use ash::vk;
use gpu_allocator::MemoryLocation;

/// What the flow pass draws into: t + 1's NDC (xy), depth (z) and coverage (w).
const FLOW_FORMAT: vk::Format = vk::Format::R32G32B32A32_SFLOAT;

/// Two clip matrices (t's and t + 1's camera) acting on world positions:
/// 128 bytes, the push-constant size Vulkan guarantees.
#[repr(C)]
#[derive(Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
struct FlowPush {
    vp0: [f32; 16],
    vp1: [f32; 16],
}

/// A camera's clip matrix on world positions (column-major f32), the
/// camera centre folded in in f64: what [`Camera::view_proj_relative`] does
/// to positions relative to the centre.
fn clip_matrix(c: &Camera) -> [f32; 16] {
    let rel = c.view_proj_relative(NEAR);
    // rel as f64 rows: m[row][col] = rel[col * 4 + row]; world p → rel(p − centre).
    let centre = c.centre();
    let mut out = rel;
    for row in 0..4 {
        let m = |col: usize| rel[col * 4 + row] as f64;
        let shift = m(3) - (m(0) * centre.x + m(1) * centre.y + m(2) * centre.z);
        out[12 + row] = shift as f32;
    }
    out
}

/// One frame's flow for one camera, from the pass.
#[derive(Debug, Clone)]
pub struct Flow {
    /// Image size.
    pub width: u32,
    /// Image height.
    pub height: u32,
    /// Per pixel (rows top to bottom) the motion to frame t + 1 in pixels,
    /// (u, v); NaN where nothing is drawn.
    pub uv: Vec<[f32; 2]>,
    /// Per pixel: the point is hidden at t + 1 (behind t + 1's surface) or
    /// leaves the image.
    pub occluded: Vec<bool>,
}

/// The flow pass and its targets.
pub struct FlowRenderer {
    layout: PipelineLayout,
    flow: GraphicsPipeline,
    depth_only: GraphicsPipeline,
    color: Image,
    depth0: Image,
    depth1: Image,
    color_back: Buffer,
    depth_back: Buffer,
    extent: vk::Extent2D,
    device: ash::Device,
}

/// How far behind t + 1's drawn surface a point may be and still count as
/// seen (m), on top of 1 % of its distance: a pixel's depth varies across
/// it on a surface seen at a slant.
pub const OCCLUSION_M: f64 = 0.02;

impl FlowRenderer {
    /// A flow pass for `width`×`height` images.
    pub fn new(ctx: &Context, width: u32, height: u32) -> Result<FlowRenderer> {
        let extent = vk::Extent2D { width, height };
        let layout = PipelineLayout::new(
            ctx,
            "flow pass",
            &[],
            vk::ShaderStageFlags::VERTEX,
            std::mem::size_of::<FlowPush>() as u32,
        )?;
        let one = vk::SampleCountFlags::TYPE_1;
        let buffers = [(12, vk::Format::R32G32B32_SFLOAT), (12, vk::Format::R32G32B32_SFLOAT)];
        // Both faces: the flow is what is drawn, whichever way a triangle
        // winds (the body pass culls back faces of closed meshes; the
        // depth test leaves the same front surface).
        let desc = GraphicsDesc {
            vertex: "flow.vert",
            fragment: Some("flow.frag"),
            vertex_buffers: &buffers,
            topology: vk::PrimitiveTopology::TRIANGLE_LIST,
            extent,
            samples: one,
            cull: vk::CullModeFlags::BACK,
            front_face: vk::FrontFace::COUNTER_CLOCKWISE,
            depth: DepthTest {
                compare: vk::CompareOp::GREATER,
                write: true,
            },
            color: Some((FLOW_FORMAT, Blend::Replace)),
            depth_format: DEPTH_FORMAT,
            specialization: &[],
        };
        let flow = GraphicsPipeline::new(ctx, &layout, &desc)?;
        let depth_only = GraphicsPipeline::new(
            ctx,
            &layout,
            &GraphicsDesc {
                vertex: "flow_depth.vert",
                fragment: None,
                vertex_buffers: &buffers[..1],
                color: None,
                ..desc
            },
        )?;
        let img = |name: &str, format: vk::Format| {
            Image::new(ctx, name, format, extent, one, vk::ImageUsageFlags::TRANSFER_SRC)
        };
        let px = (width * height) as u64;
        let host = |name: &str, bytes: u64| {
            Buffer::new(
                ctx,
                name,
                bytes,
                vk::BufferUsageFlags::empty(),
                MemoryLocation::GpuToCpu,
            )
        };
        Ok(FlowRenderer {
            flow,
            depth_only,
            color: img("flow", FLOW_FORMAT)?,
            depth0: img("flow_depth0", DEPTH_FORMAT)?,
            depth1: img("flow_depth1", DEPTH_FORMAT)?,
            color_back: host("flow_readback", px * 16)?,
            depth_back: host("flow_depth1_readback", px * 4)?,
            layout,
            extent,
            device: ctx.device.clone(),
        })
    }

    /// The flow from `body0` (a posed batch and its frame, seen by `cam0`)
    /// to `body1` (seen by `cam1`), over the static `scene`.
    #[allow(clippy::too_many_arguments)]
    pub fn render(
        &self,
        ctx: &Context,
        scene: Option<&SceneMesh>,
        mesh: &BodyMesh,
        body0: (&PosedBatch, usize),
        body1: (&PosedBatch, usize),
        cam0: &Camera,
        cam1: &Camera,
    ) -> Result<Flow> {
        for (c, what) in [(cam0, "t"), (cam1, "t + 1")] {
            if c.width != self.extent.width || c.height != self.extent.height {
                return Err(Error::Invalid(format!(
                    "flow: the camera at {what} is {}×{}, the pass {}×{}",
                    c.width, c.height, self.extent.width, self.extent.height
                )));
            }
        }
        for (b, k) in [body0, body1] {
            if k >= b.num_frames {
                return Err(Error::Invalid(format!(
                    "flow: frame {k} of a batch of {}",
                    b.num_frames
                )));
            }
        }
        let push = FlowPush {
            vp0: clip_matrix(cam0),
            vp1: clip_matrix(cam1),
        };
        let stride = (mesh.num_verts * 12) as u64;
        let d = &self.device;
        let whole = vk::Rect2D {
            offset: vk::Offset2D { x: 0, y: 0 },
            extent: self.extent,
        };
        ctx.submit_and_wait(|cb| unsafe {
            use vk::{AccessFlags as A, ImageLayout as L, PipelineStageFlags as S};
            let depth_att = |img: &Image| {
                vk::RenderingAttachmentInfo::default()
                    .image_view(img.view)
                    .image_layout(L::DEPTH_ATTACHMENT_OPTIMAL)
                    .load_op(vk::AttachmentLoadOp::CLEAR)
                    .store_op(vk::AttachmentStoreOp::STORE)
                    .clear_value(vk::ClearValue {
                        depth_stencil: vk::ClearDepthStencilValue { depth: 0.0, stencil: 0 },
                    })
            };
            for img in [&self.depth0, &self.depth1] {
                img.fresh_depth_attachment(ctx, cb);
            }
            self.color.fresh_color_attachment(ctx, cb);
            let draw = |pipeline: &GraphicsPipeline, two: bool| {
                d.cmd_bind_pipeline(cb, vk::PipelineBindPoint::GRAPHICS, pipeline.raw);
                d.cmd_push_constants(
                    cb,
                    self.layout.raw,
                    vk::ShaderStageFlags::VERTEX,
                    0,
                    bytemuck::bytes_of(&push),
                );
                d.cmd_set_scissor(cb, 0, &[whole]);
                if let Some(s) = scene {
                    let bufs = [s.verts.raw, s.verts.raw];
                    d.cmd_bind_vertex_buffers(cb, 0, &bufs[..1 + two as usize], &[0, 0][..1 + two as usize]);
                    d.cmd_bind_index_buffer(cb, s.index.raw, 0, vk::IndexType::UINT32);
                    d.cmd_draw_indexed(cb, s.index_count, 1, 0, 0, 0);
                }
                let (b0, b1) = (
                    (body0.0.verts.raw, body0.1 as u64 * stride),
                    (body1.0.verts.raw, body1.1 as u64 * stride),
                );
                // The depth pass draws t + 1's body alone; the flow pass
                // both frames' positions.
                if two {
                    d.cmd_bind_vertex_buffers(cb, 0, &[b0.0, b1.0], &[b0.1, b1.1]);
                } else {
                    d.cmd_bind_vertex_buffers(cb, 0, &[b1.0], &[b1.1]);
                }
                d.cmd_bind_index_buffer(cb, mesh.index.raw, 0, vk::IndexType::UINT32);
                d.cmd_draw_indexed(cb, mesh.index_count, 1, 0, 0, 0);
            };
            // Frame t + 1's depth.
            let d1 = depth_att(&self.depth1);
            let info = vk::RenderingInfo::default()
                .render_area(whole)
                .layer_count(1)
                .depth_attachment(&d1);
            d.cmd_begin_rendering(cb, &info);
            draw(&self.depth_only, false);
            d.cmd_end_rendering(cb);
            // Frame t with the projections at t + 1.
            let color = [vk::RenderingAttachmentInfo::default()
                .image_view(self.color.view)
                .image_layout(L::COLOR_ATTACHMENT_OPTIMAL)
                .load_op(vk::AttachmentLoadOp::CLEAR)
                .store_op(vk::AttachmentStoreOp::STORE)
                .clear_value(vk::ClearValue {
                    color: vk::ClearColorValue { float32: [0.0; 4] },
                })];
            let d0 = depth_att(&self.depth0);
            let info = vk::RenderingInfo::default()
                .render_area(whole)
                .layer_count(1)
                .color_attachments(&color)
                .depth_attachment(&d0);
            d.cmd_begin_rendering(cb, &info);
            draw(&self.flow, true);
            d.cmd_end_rendering(cb);
            self.color.drawn_to_transfer_src(ctx, cb);
            self.color.copy_to_buffer(ctx, cb, &self.color_back);
            self.depth1.drawn_to_transfer_src(ctx, cb);
            self.depth1.copy_to_buffer(ctx, cb, &self.depth_back);
            let mb = [vk::MemoryBarrier::default()
                .src_access_mask(A::TRANSFER_WRITE)
                .dst_access_mask(A::HOST_READ)];
            d.cmd_pipeline_barrier(cb, S::TRANSFER, S::HOST, vk::DependencyFlags::empty(), &mb, &[], &[]);
        })?;
        let (w, h) = (self.extent.width as usize, self.extent.height as usize);
        let raw = self.color_back.read::<[f32; 4]>(ctx, w * h)?;
        let depth1 = self.depth_back.read::<f32>(ctx, w * h)?;
        let mut uv = Vec::with_capacity(w * h);
        let mut occluded = Vec::with_capacity(w * h);
        for (i, p) in raw.iter().enumerate() {
            if p[3] == 0.0 {
                uv.push([f32::NAN; 2]);
                occluded.push(true);
                continue;
            }
            let (x, y) = ((i % w) as f64 + 0.5, (i / w) as f64 + 0.5);
            let u1 = (p[0] as f64 + 1.0) * 0.5 * w as f64;
            let v1 = (p[1] as f64 + 1.0) * 0.5 * h as f64;
            uv.push([(u1 - x) as f32, (v1 - y) as f32]);
            let z1 = p[2] as f64;
            let inside = u1 >= 0.0 && v1 >= 0.0 && u1 < w as f64 && v1 < h as f64 && z1 > 0.0;
            let hidden = !inside || {
                let d = depth1[v1 as usize * w + u1 as usize] as f64;
                d > 0.0 && z1 > NEAR / d + OCCLUSION_M + 0.01 * z1
            };
            occluded.push(hidden);
        }
        Ok(Flow {
            width: self.extent.width,
            height: self.extent.height,
            uv,
            occluded,
        })
    }
}

/// A frame's flow as a two-channel float EXR (R: u, G: v, pixels; NaN where
/// nothing is drawn; ZIP-compressed) and its occlusion as an 8-bit PNG beside it (255 where
/// the point is hidden at t + 1 or leaves the image).
pub fn write_flow(exr_path: &std::path::Path, occ_path: &std::path::Path, flow: &Flow) -> Result<()> {
    use exr::prelude::*;
    let (w, h) = (flow.width as usize, flow.height as usize);
    let pixels = SpecificChannels::build()
        .with_channel("R")
        .with_channel("G")
        .with_pixel_fn(|p: Vec2<usize>| {
            let f = flow.uv[p.y() * w + p.x()];
            (f[0], f[1])
        });
    let image = Image::from_encoded_channels((w, h), Encoding::SMALL_LOSSLESS, pixels);
    crate::formats::atomic_write(exr_path, |out| {
        image
            .write()
            .non_parallel()
            .to_buffered(out)
            .map_err(|e| std::io::Error::other(e.to_string()))
    })?;
    use image::ImageEncoder;
    let occ: Vec<u8> = flow.occluded.iter().map(|&o| if o { 255 } else { 0 }).collect();
    crate::formats::atomic_write(occ_path, |out| {
        image::codecs::png::PngEncoder::new(out)
            .write_image(&occ, flow.width, flow.height, image::ExtendedColorType::L8)
            .map_err(|e| std::io::Error::other(e.to_string()))
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::DVec3;

    /// The folded matrix projects world points where the camera does.
    #[test]
    fn the_clip_matrix_projects_like_the_camera() {
        let cam = Camera::look_at(
            DVec3::new(20.0, 1.0, -5.0),
            DVec3::new(22.0, 0.8, 0.3),
            DVec3::Y,
            35.0,
            36.0,
            1920,
            1080,
        );
        let m = clip_matrix(&cam);
        for p in [DVec3::new(21.0, 0.5, 0.0), DVec3::new(24.0, 1.7, 1.0)] {
            let c: Vec<f64> = (0..4)
                .map(|r| (0..3).map(|k| m[k * 4 + r] as f64 * p[k]).sum::<f64>() + m[12 + r] as f64)
                .collect();
            let (u, v, z) = cam.project(p).unwrap();
            let (nu, nv) = ((c[0] / c[3] + 1.0) * 960.0, (c[1] / c[3] + 1.0) * 540.0);
            assert!(
                (nu - u).abs() < 1e-3 && (nv - v).abs() < 1e-3 && (c[3] - z).abs() < 1e-5,
                "{nu} {nv} vs {u} {v}"
            );
        }
    }
}
