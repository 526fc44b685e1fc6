//! The body raster pass (glsl/body.vert, glsl/body.frag): draws a posed frame
//! straight from the skinning pass's vertex and normal buffers (no host
//! round-trip), with MSAA and reversed-Z depth, into an sRGB colour image.

use super::appearance::{surface_coords, Features, Look};
use super::camera::Camera;
use super::camera_setups::bounds_corners;
use super::texture::Texture;
use crate::body::lbs_gpu::PosedBatch;
use crate::body::BodyModel;
use crate::gpu::{
    Blend, Buffer, Context, DepthTest, Descriptor, DescriptorSet, GraphicsDesc, GraphicsPipeline, Image,
    PipelineLayout, Sampler, SetLayout, Timer,
};
use crate::{Error, Result};
use ash::vk;
use gpu_allocator::MemoryLocation;
use std::collections::HashMap;
use std::sync::{Arc, Mutex};

/// Push constants shared by every body and rink shader (glsl/body_common.glsl;
/// std430 layout: 128 bytes, the most Vulkan guarantees).
#[repr(C)]
#[derive(Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
pub struct BodyPush {
    /// Clip from positions relative to `origin` (column-major).
    pub view_proj: [f32; 16],
    /// xyz: the local origin (camera centre); w: the shadow receiver's
    /// least x (relative to the origin).
    pub origin: [f32; 4],
    /// xyz: direction towards the light; w: the receiver's least z.
    pub light_dir: [f32; 4],
    /// xyz: the shadow box's centre relative to `origin`; w: its half size
    /// (m), 0 for no shadow map.
    pub shadow: [f32; 4],
    /// The skater's appearance ([`super::appearance::Appearance::packed`]).
    pub appearance: u32,
    /// The features drawn ([`super::appearance::Features`]).
    pub look: u32,
    /// The receiver's greatest x and z: with the two above, the rectangle
    /// on the ice where the skater's shadow can fall (none when empty).
    pub receiver_hi: [f32; 2],
}

/// Direction towards the light (world, not normalised; the shaders normalise
/// it): from above and a little to the side. Tests that check the shading
/// and the shadows read it from here.
pub const LIGHT_DIR: [f32; 3] = [0.3, 0.9, 0.4];

impl BodyPush {
    /// The push block for `camera` (positions relative to its centre) and a
    /// look, lit from [`LIGHT_DIR`].
    pub fn new(camera: &Camera, look: Look) -> BodyPush {
        let o = camera.centre();
        BodyPush {
            view_proj: camera.view_proj_relative(NEAR),
            origin: [o.x as f32, o.y as f32, o.z as f32, 0.0],
            light_dir: [LIGHT_DIR[0], LIGHT_DIR[1], LIGHT_DIR[2], 0.0],
            shadow: [0.0; 4],
            appearance: look.appearance.packed(),
            look: look.features.0,
            receiver_hi: [0.0; 2],
        }
    }

    /// With the skater's shadow map over `shadow`.
    fn with_shadow(mut self, shadow: Option<ShadowBox>) -> BodyPush {
        if let Some(b) = shadow {
            let o = glam::DVec3::new(self.origin[0] as f64, self.origin[1] as f64, self.origin[2] as f64);
            let c = b.centre - o;
            self.shadow = [c.x as f32, c.y as f32, c.z as f32, b.half_size as f32];
            let (lo, hi) = b.receiver();
            self.origin[3] = (lo.x - o.x) as f32;
            self.light_dir[3] = (lo.y - o.z) as f32;
            self.receiver_hi = [(hi.x - o.x) as f32, (hi.y - o.z) as f32];
        }
        self
    }

    /// The push block of the shadow map's pass: positions relative to the
    /// shadow box's centre, so the map is the same whichever camera the
    /// frame is for, and a rig's cameras share it.
    fn light_view(b: &ShadowBox, look: Look) -> BodyPush {
        let c = b.centre;
        BodyPush {
            view_proj: [0.0; 16],
            origin: [c.x as f32, c.y as f32, c.z as f32, 0.0],
            light_dir: [LIGHT_DIR[0], LIGHT_DIR[1], LIGHT_DIR[2], 0.0],
            shadow: [0.0, 0.0, 0.0, b.half_size as f32],
            appearance: look.appearance.packed(),
            look: look.features.0,
            receiver_hi: [0.0; 2],
        }
    }
}

/// Height of the shadow receiver above the ice (glsl/shadow_receiver.vert:
/// above the lines at 2 mm and the blocks at 4 mm of src/render/rink.rs).
pub const RECEIVER_Y: f64 = 0.005;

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
    /// The skater's bounds it was made from (world, m): where its shadow
    /// can come from and, unless `body` is known, what a frame over a
    /// background must redraw.
    pub lo: glam::DVec3,
    /// See `lo`.
    pub hi: glam::DVec3,
    /// The skater's own surface's bounds (lo, hi) when known
    /// ([`ShadowBox::fitted`]): what a frame redraws, its shadow's reach.
    pub body: Option<(glam::DVec3, glam::DVec3)>,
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
            lo,
            hi,
            body: None,
        })
    }

    /// The box with the bounds of the skater's own surface (skinned
    /// vertices, `[V*3]` world metres) as what a frame redraws: the
    /// skater's rectangle and the pixels the shadow receiver shades shrink
    /// from the markers' box with its margin to the body's extent, while
    /// the shadow map's box and the receiver's geometry stay, so the bytes
    /// are the same. No vertices: the box as it is.
    pub fn fitted(self, verts: &[f32]) -> ShadowBox {
        let (lo, hi) = verts.chunks_exact(3).fold(
            (glam::DVec3::splat(f64::INFINITY), glam::DVec3::splat(f64::NEG_INFINITY)),
            |(lo, hi), p| {
                let p = glam::DVec3::new(p[0] as f64, p[1] as f64, p[2] as f64);
                (lo.min(p), hi.max(p))
            },
        );
        if !(lo.is_finite() && hi.is_finite()) {
            return self;
        }
        // f32 positions: a millimetre more than their rounding either way.
        ShadowBox {
            body: Some((lo - 1e-3, hi + 1e-3)),
            ..self
        }
    }

    /// What a frame redraws: the body's bounds, else the markers'.
    fn drawn(&self) -> (glam::DVec3, glam::DVec3) {
        self.body.unwrap_or((self.lo, self.hi))
    }

    /// The rectangle (x, z) on the ice where the shadow of the bounds can
    /// fall along [`LIGHT_DIR`]: their corners' shadows, grown by the widest
    /// soft penumbra (a tenth of the box's size; glsl/body_common.glsl's
    /// LIGHT_TAN over the box's depth) and 5 cm.
    pub fn receiver(&self) -> (glam::DVec2, glam::DVec2) {
        self.shadow_of(self.lo, self.hi)
    }

    /// [`ShadowBox::receiver`] for the body's own bounds when known: where
    /// its shadow falls, inside the receiver.
    pub fn reach(&self) -> (glam::DVec2, glam::DVec2) {
        let (lo, hi) = self.drawn();
        self.shadow_of(lo, hi)
    }

    fn shadow_of(&self, blo: glam::DVec3, bhi: glam::DVec3) -> (glam::DVec2, glam::DVec2) {
        let l = glam::DVec3::from(LIGHT_DIR.map(f64::from)).normalize();
        let (mut lo, mut hi) = (glam::DVec2::splat(f64::INFINITY), glam::DVec2::splat(f64::NEG_INFINITY));
        for p in bounds_corners(&[blo, bhi], 0.0) {
            let q = p - l * (p.y - RECEIVER_Y) / l.y.max(0.1);
            lo = lo.min(glam::DVec2::new(q.x, q.z));
            hi = hi.max(glam::DVec2::new(q.x, q.z));
        }
        let grow = 0.1 * self.half_size + 0.05;
        (lo - grow, hi + grow)
    }
}

/// The corners of an (x, z) rectangle on the ice, where the receiver lies.
fn ice_corners((lo, hi): (glam::DVec2, glam::DVec2)) -> [glam::DVec3; 4] {
    [(lo.x, lo.y), (hi.x, lo.y), (lo.x, hi.y), (hi.x, hi.y)].map(|(x, z)| glam::DVec3::new(x, RECEIVER_Y, z))
}

/// Pixels in a rectangle.
fn area_of(r: vk::Rect2D) -> f64 {
    r.extent.width as f64 * r.extent.height as f64
}

/// Texels along each side of the shadow map by default
/// ([`BodyRenderer::with_shadow_map`] sets another; the shaders read it).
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

/// Mesh topology, labels and paint coordinates for drawing a body model,
/// and its own texture when it brings one.
pub struct BodyMesh {
    pub(crate) index: Buffer,
    pub(crate) index_count: u32,
    /// The triangles part by part (the index buffer sorted so), each run
    /// drawn with its part's pipeline.
    ranges: Vec<PartRange>,
    parts: Buffer,
    surface: Buffer,
    pub(crate) num_verts: usize,
    material: Option<Material>,
}

impl BodyMesh {
    /// Uploads the faces, per-vertex part labels (1 = torso for every
    /// vertex when absent) and surface coordinates
    /// ([`super::appearance::surface_coords`]).
    pub fn new(ctx: &Context, model: &BodyModel) -> Result<BodyMesh> {
        BodyMesh::with_surface(ctx, model, &surface_coords(model)?)
    }

    /// [`BodyMesh::new`] with the surface coordinates already made.
    fn with_surface(ctx: &Context, model: &BodyModel, surf: &[f32]) -> Result<BodyMesh> {
        let (index_usage, vertex) = (vk::BufferUsageFlags::INDEX_BUFFER, vk::BufferUsageFlags::VERTEX_BUFFER);
        let labels: Vec<u32> = match &model.part_labels {
            Some(l) => l.iter().map(|&x| x as u32).collect(),
            None => vec![1; model.num_verts],
        };
        let (faces, ranges) = by_part(&model.faces, &labels);
        Ok(BodyMesh {
            index: Buffer::with_data(ctx, "body_index", index_usage, &faces)?,
            index_count: model.faces.len() as u32,
            ranges,
            parts: Buffer::with_data(ctx, "body_parts", vertex, &labels)?,
            surface: Buffer::with_data(ctx, "body_surface", vertex, surf)?,
            num_verts: model.num_verts,
            material: None,
        })
    }

    /// [`BodyMesh::new`] painted with `texture` at the model's own texture
    /// coordinates (`vt`, `ft`) instead of the procedural suit and face;
    /// lighting, shadow and reflection are the look's as before.
    pub fn textured(ctx: &Context, model: &BodyModel, texture: &Texture) -> Result<BodyMesh> {
        let uv = model.uv.as_ref().ok_or_else(|| {
            Error::Invalid(format!(
                "the texture {} needs the body's texture coordinates, and the body model has none: \
                 store 'vt' [T,2] and 'ft' [F,3] in its .npz (as SMPL-X files do), or leave the \
                 texture out for the procedural paint",
                texture.file.display()
            ))
        })?;
        if !ctx.primitive_id {
            return Err(Error::Gpu(format!(
                "{} lacks the geometryShader feature (gl_PrimitiveID in fragment shaders), which \
                 a body's own texture needs; leave the texture out for the procedural paint",
                ctx.device_name()
            )));
        }
        let surf = surface_coords(model)?;
        let mut mesh = BodyMesh::with_surface(ctx, model, &surf)?;
        // The corner table follows the model's own triangle order, which
        // gl_PrimitiveID counts in one draw; the texture replaces the
        // per-part paint anyway.
        mesh.index = Buffer::with_data(ctx, "body_index", vk::BufferUsageFlags::INDEX_BUFFER, &model.faces)?;
        mesh.ranges = vec![PartRange {
            class: ANY_CLASS,
            first: 0,
            count: mesh.index_count,
        }];
        let mut corners = Vec::with_capacity(model.faces.len() / 3 * 16);
        for (f, t) in model.faces.chunks_exact(3).zip(uv.faces.chunks_exact(3)) {
            for k in 0..3 {
                let (v, c) = (f[k] as usize, t[k] as usize);
                corners.extend_from_slice(&surf[3 * v..3 * v + 3]);
                corners.push(uv.coords[2 * c] as f32);
            }
            // v counts up from the image's bottom row, t down from its top.
            corners.extend(t.iter().map(|&c| (1.0 - uv.coords[2 * c as usize + 1]) as f32));
            corners.push(0.0);
        }
        mesh.material = Some(Material::new(ctx, texture, &corners)?);
        Ok(mesh)
    }

    /// [`BodyMesh::textured`] with `texture`, else [`BodyMesh::new`].
    pub fn painted(ctx: &Context, model: &BodyModel, texture: Option<&Texture>) -> Result<BodyMesh> {
        match texture {
            Some(t) => BodyMesh::textured(ctx, model, t),
            None => BodyMesh::new(ctx, model),
        }
    }

    /// Whether the body is painted from its own texture.
    pub fn is_textured(&self) -> bool {
        self.material.is_some()
    }
}

/// The pipelines a camera pass shades with, one per part class: the body's
/// parts (0–6, `PART_NAMES`), the rink's, and any part read per fragment.
const PART_CLASSES: usize = 9;
/// The rink's class (every part from 7).
const SCENE_CLASS: usize = 7;
/// The class for labels outside the body's parts, and a textured body.
const ANY_CLASS: usize = 8;

/// glsl/body_shade.glsl's PART constant for a class.
fn part_constant(class: usize) -> u32 {
    match class {
        SCENE_CLASS => 254,
        ANY_CLASS => 255,
        c => c as u32,
    }
}

/// A run of triangles of one part class in a mesh's index buffer.
#[derive(Debug, Clone, Copy, PartialEq)]
struct PartRange {
    class: usize,
    first: u32,
    count: u32,
}

/// The faces reordered part by part (a triangle's part is its first
/// vertex's, the provoking vertex of its flat label), keeping their order
/// within a part, and the runs.
fn by_part(faces: &[u32], labels: &[u32]) -> (Vec<u32>, Vec<PartRange>) {
    let class = |t: &[u32]| match labels[t[0] as usize] as usize {
        c if c < SCENE_CLASS => c,
        _ => ANY_CLASS,
    };
    let mut tris: Vec<&[u32]> = faces.chunks_exact(3).collect();
    tris.sort_by_key(|t| class(t));
    let mut ranges: Vec<PartRange> = Vec::new();
    for (i, t) in tris.iter().enumerate() {
        match ranges.last_mut() {
            Some(r) if r.class == class(t) => r.count += 3,
            _ => ranges.push(PartRange {
                class: class(t),
                first: 3 * i as u32,
                count: 3,
            }),
        }
    }
    (tris.concat(), ranges)
}

/// The bindings of set 1, a textured body's material: its image, its
/// sampler and the per-triangle corner table (glsl/body_shade.glsl).
fn material_bindings() -> [vk::DescriptorSetLayoutBinding<'static>; 3] {
    let b = |binding: u32, ty: vk::DescriptorType| {
        vk::DescriptorSetLayoutBinding::default()
            .binding(binding)
            .descriptor_type(ty)
            .descriptor_count(1)
            .stage_flags(vk::ShaderStageFlags::FRAGMENT)
    };
    [
        b(0, vk::DescriptorType::SAMPLED_IMAGE),
        b(1, vk::DescriptorType::SAMPLER),
        b(2, vk::DescriptorType::STORAGE_BUFFER),
    ]
}

/// A body's texture on the device, with its descriptor set (set 1).
struct Material {
    // The set first: dropped before what it points at.
    set: DescriptorSet,
    _set_layout: SetLayout,
    _sampler: Sampler,
    _image: Image,
    _corners: Buffer,
}

impl Material {
    fn new(ctx: &Context, texture: &Texture, corners: &[f32]) -> Result<Material> {
        let d = &ctx.device;
        let (w, h) = texture.size();
        let max = ctx.properties.limits.max_image_dimension2_d;
        if w > max || h > max {
            return Err(Error::Invalid(format!(
                "the texture {} is {w}×{h}; {} samples at most {max}×{max}",
                texture.file.display(),
                ctx.device_name()
            )));
        }
        let levels = texture.levels.len() as u32;
        let image = Image::texture(
            ctx,
            "body_texture",
            COLOR_FORMAT,
            vk::Extent2D { width: w, height: h },
            levels,
        )?;
        // Every level in one staging buffer, copied in one submission.
        let mut bytes = Vec::new();
        let mut regions = Vec::with_capacity(texture.levels.len());
        for (i, (lw, lh, texels)) in texture.levels.iter().enumerate() {
            regions.push(
                vk::BufferImageCopy::default()
                    .buffer_offset(bytes.len() as u64)
                    .image_subresource(vk::ImageSubresourceLayers {
                        aspect_mask: vk::ImageAspectFlags::COLOR,
                        mip_level: i as u32,
                        base_array_layer: 0,
                        layer_count: 1,
                    })
                    .image_extent(vk::Extent3D {
                        width: *lw,
                        height: *lh,
                        depth: 1,
                    }),
            );
            bytes.extend_from_slice(texels);
        }
        let staging = Buffer::with_data(ctx, "body_texture_upload", vk::BufferUsageFlags::TRANSFER_SRC, &bytes)?;
        ctx.submit_and_wait(|cb| unsafe {
            use vk::{AccessFlags as A, ImageLayout as L, PipelineStageFlags as S};
            image.transition(
                ctx,
                cb,
                L::UNDEFINED,
                L::TRANSFER_DST_OPTIMAL,
                S::TOP_OF_PIPE,
                A::empty(),
                S::TRANSFER,
                A::TRANSFER_WRITE,
            );
            d.cmd_copy_buffer_to_image(cb, staging.raw, image.raw, L::TRANSFER_DST_OPTIMAL, &regions);
            image.transition(
                ctx,
                cb,
                L::TRANSFER_DST_OPTIMAL,
                L::SHADER_READ_ONLY_OPTIMAL,
                S::TRANSFER,
                A::TRANSFER_WRITE,
                S::FRAGMENT_SHADER,
                A::SHADER_READ,
            );
        })?;
        let corners = Buffer::from_slice(ctx, "body_corners", corners)?;
        // Trilinear: the mip level from the texture coordinates' screen
        // derivatives; clamped at the border, as body textures are atlases.
        let sampler = Sampler::new(ctx, "body texture", vk::Filter::LINEAR, None)?;
        let set_layout = SetLayout::new(ctx, "body material", &material_bindings())?;
        let set = DescriptorSet::new(
            ctx,
            "body material",
            set_layout.raw,
            &[
                Descriptor::Image(image.view),
                Descriptor::Sampler(sampler.raw),
                Descriptor::Storage(corners.raw),
            ],
        )?;
        Ok(Material {
            set,
            _set_layout: set_layout,
            _sampler: sampler,
            _image: image,
            _corners: corners,
        })
    }
}

/// Static scene geometry (the rink) drawn in the same pass as the body:
/// world positions and normals with a part label per vertex (7 and up, see
/// glsl/body.frag), uploaded once and reused for every frame and camera.
pub struct SceneMesh {
    pub(crate) index: Buffer,
    pub(crate) index_count: u32,
    pub(crate) verts: Buffer,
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
        let index = Buffer::with_data(ctx, "scene_index", vk::BufferUsageFlags::INDEX_BUFFER, faces)?;
        let verts = Buffer::with_data(ctx, "scene_positions", vb, positions)?;
        let nb = Buffer::with_data(ctx, "scene_normals", vb, normals)?;
        let pb = Buffer::with_data(ctx, "scene_parts", vb, parts)?;
        Ok(SceneMesh {
            index,
            index_count: faces.len() as u32,
            verts,
            normals: nb,
            parts: pb,
        })
    }
}

/// The body and rink pass at one image size: its pipelines, the skater's
/// shadow map, and the attachments it draws into and reads back from.
pub struct BodyRenderer {
    pipelines: Pipelines,
    shadow_map: ShadowMap,
    targets: Targets,
    extent: vk::Extent2D,
    samples: vk::SampleCountFlags,
    /// Over a background, draw, resolve and read back the whole frame
    /// rather than the skater's rectangle (the bytes are the same).
    full_frame: bool,
    /// Shade each part and look with pipelines specialised for them (else
    /// one that reads both per fragment).
    specialized: bool,
    /// Timestamps around each part of a frame, and the last frame's times
    /// ([`BodyRenderer::with_part_times`]).
    parts: Option<Mutex<PartTimes>>,
    device: ash::Device,
}

/// A frame's timestamps and the last frame's parts, ms.
type PartTimes = (Timer, Vec<(String, f64)>);

/// What a rig's frame is drawn over.
#[derive(Clone, Copy)]
pub enum Under<'a> {
    /// A static camera's prepared background, copied in (only the skater's
    /// rectangle is drawn).
    Background(&'a Background),
    /// The scene drawn in the frame's own pass: for a camera that moves,
    /// which no prepared background fits.
    Scene(&'a SceneMesh),
}

/// The static scene as one camera sees it, rendered once (colour and depth,
/// at the renderer's samples) and copied under every frame of that camera.
pub struct Background {
    color: Image,
    depth: Image,
    /// The background as a frame without the skater reads back (resolved
    /// colour, depth sample 0): what a frame drawn only in the skater's
    /// rectangle is composited into.
    host_color: Vec<u8>,
    host_depth: Vec<f32>,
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
    ctx.device.cmd_set_scissor(
        cb,
        0,
        &[vk::Rect2D {
            offset: vk::Offset2D { x: 0, y: 0 },
            extent: map.extent,
        }],
    );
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

/// Every body and rink shader sees the push block in both stages.
const PUSH_STAGES: vk::ShaderStageFlags =
    vk::ShaderStageFlags::from_raw(vk::ShaderStageFlags::VERTEX.as_raw() | vk::ShaderStageFlags::FRAGMENT.as_raw());

/// Positions and normals (vec3), a part label (uint) and surface
/// coordinates (vec3) per vertex.
const VERTEX_BUFFERS: [(u32, vk::Format); 4] = [
    (12, vk::Format::R32G32B32_SFLOAT),
    (12, vk::Format::R32G32B32_SFLOAT),
    (4, vk::Format::R32_UINT),
    (12, vk::Format::R32G32B32_SFLOAT),
];

/// glsl/body_common.glsl's LOOK constant that reads the push block's.
const ANY_LOOK: u32 = u32::MAX;

/// The pass's pipelines over their one layout (set 0: the shadow map).
struct Pipelines {
    /// The same geometry writing part labels instead of colour.
    seg: GraphicsPipeline,
    /// Depth only, from the light, into the shadow map.
    shadow_map: GraphicsPipeline,
    /// The shaded pipelines per look (its features, or ANY_LOOK), built
    /// when a look is first drawn: most jobs draw one.
    looks: Mutex<HashMap<u32, Arc<LookPipelines>>>,
    extent: vk::Extent2D,
    samples: vk::SampleCountFlags,
    // Last, so that it is destroyed after the pipelines.
    layout: PipelineLayout,
}

/// The pipelines that shade one look.
struct LookPipelines {
    /// The body or rink into the camera's image, per part class.
    main: Vec<GraphicsPipeline>,
    /// The body or the hall mirrored in the ice, blended over it, per part
    /// class.
    mirror: Vec<GraphicsPipeline>,
    /// The ice under the skater, darkened where shadowed.
    receiver: GraphicsPipeline,
    /// `main` and `mirror` for a body with its own texture (set 1), where
    /// the device has gl_PrimitiveID in fragment shaders.
    textured: Option<(GraphicsPipeline, GraphicsPipeline)>,
}

/// The camera pass's pipeline descriptions: the body or rink, the shadow
/// receiver, the mirror image.
fn camera_descs(extent: vk::Extent2D, samples: vk::SampleCountFlags) -> [GraphicsDesc<'static>; 3] {
    // Meshes are counter-clockwise seen from outside. The camera does not
    // mirror (its image is what it sees; y-down framebuffer coordinates
    // are only a labelling, which Vulkan's signed area accounts for), so
    // front faces stay counter-clockwise. Culling the other winding
    // draws the inside of the far side of the body: the same silhouette,
    // seen from behind. The camera's depth is reversed (near = 1).
    let camera = GraphicsDesc {
        vertex: "body.vert",
        fragment: Some("body.frag"),
        vertex_buffers: &VERTEX_BUFFERS,
        topology: vk::PrimitiveTopology::TRIANGLE_LIST,
        extent,
        samples,
        cull: vk::CullModeFlags::BACK,
        front_face: vk::FrontFace::COUNTER_CLOCKWISE,
        depth: DepthTest {
            compare: vk::CompareOp::GREATER,
            write: true,
        },
        color: Some((COLOR_FORMAT, Blend::Replace)),
        depth_format: DEPTH_FORMAT,
        specialization: &[],
    };
    // The receiver's square comes from gl_VertexIndex alone; it blends
    // black with the shadow's strength over the ice already drawn.
    let receiver = GraphicsDesc {
        vertex: "shadow_receiver.vert",
        fragment: Some("shadow_receiver.frag"),
        vertex_buffers: &[],
        topology: vk::PrimitiveTopology::TRIANGLE_STRIP,
        cull: vk::CullModeFlags::NONE,
        depth: DepthTest {
            compare: vk::CompareOp::GREATER,
            write: false,
        },
        color: Some((COLOR_FORMAT, Blend::Over)),
        ..camera
    };
    // The mirror image is wound the other way. It lies below the ice, so
    // it shows where it is farther than what is drawn (reversed Z:
    // LESS) — the ice between the camera and the skater — and writes no
    // depth: the labels' depth stays the real surfaces'.
    let mirror = GraphicsDesc {
        vertex: "body_mirror.vert",
        fragment: Some("body_mirror.frag"),
        front_face: vk::FrontFace::CLOCKWISE,
        depth: DepthTest {
            compare: vk::CompareOp::LESS,
            write: false,
        },
        color: Some((COLOR_FORMAT, Blend::Over)),
        ..camera
    };
    [camera, receiver, mirror]
}

impl Pipelines {
    fn new(ctx: &Context, extent: vk::Extent2D, samples: vk::SampleCountFlags, shadow_size: u32) -> Result<Pipelines> {
        let frag = |binding: u32, ty: vk::DescriptorType| {
            vk::DescriptorSetLayoutBinding::default()
                .binding(binding)
                .descriptor_type(ty)
                .descriptor_count(1)
                .stage_flags(vk::ShaderStageFlags::FRAGMENT)
        };
        let layout = PipelineLayout::with_sets(
            ctx,
            "body pass",
            &[
                &[
                    frag(0, vk::DescriptorType::SAMPLED_IMAGE),
                    frag(1, vk::DescriptorType::SAMPLER),
                    frag(2, vk::DescriptorType::SAMPLER),
                ],
                &material_bindings(),
            ],
            PUSH_STAGES,
            std::mem::size_of::<BodyPush>() as u32,
        )?;
        let [camera, ..] = camera_descs(extent, samples);
        // Both faces go into the shadow map: the body's own bias keeps it
        // from shadowing itself. The light's depth is not reversed.
        let shadow_map = GraphicsPipeline::new(
            ctx,
            &layout,
            &GraphicsDesc {
                vertex: "shadow_map.vert",
                fragment: None,
                // Positions, normals and parts: the light needs no paint.
                vertex_buffers: &VERTEX_BUFFERS[..3],
                extent: vk::Extent2D {
                    width: shadow_size,
                    height: shadow_size,
                },
                samples: vk::SampleCountFlags::TYPE_1,
                cull: vk::CullModeFlags::NONE,
                depth: DepthTest {
                    compare: vk::CompareOp::LESS,
                    write: true,
                },
                color: None,
                ..camera
            },
        )?;
        let seg = GraphicsPipeline::new(
            ctx,
            &layout,
            &GraphicsDesc {
                fragment: Some("body_seg.frag"),
                ..camera
            },
        )?;
        Ok(Pipelines {
            seg,
            shadow_map,
            looks: Mutex::new(HashMap::new()),
            extent,
            samples,
            layout,
        })
    }

    /// The pipelines of the look `key` (features, or ANY_LOOK), built on
    /// first use.
    fn look(&self, ctx: &Context, key: u32) -> Result<Arc<LookPipelines>> {
        let mut looks = self
            .looks
            .lock()
            .map_err(|_| Error::Gpu("a thread panicked while building the body pass's pipelines".into()))?;
        if let Some(p) = looks.get(&key) {
            return Ok(Arc::clone(p));
        }
        let [camera, receiver, mirror] = camera_descs(self.extent, self.samples);
        let build = |desc: &GraphicsDesc, class: usize| {
            let k = [part_constant(class), key];
            GraphicsPipeline::new(
                ctx,
                &self.layout,
                &GraphicsDesc {
                    specialization: &k,
                    ..*desc
                },
            )
        };
        let per_class = |desc: &GraphicsDesc| -> Result<Vec<GraphicsPipeline>> {
            (0..PART_CLASSES).map(|c| build(desc, c)).collect()
        };
        let textured = if ctx.primitive_id {
            let main = GraphicsDesc {
                fragment: Some("body_textured.frag"),
                ..camera
            };
            let mirror = GraphicsDesc {
                fragment: Some("body_mirror_textured.frag"),
                ..mirror
            };
            Some((build(&main, ANY_CLASS)?, build(&mirror, ANY_CLASS)?))
        } else {
            None
        };
        let p = Arc::new(LookPipelines {
            main: per_class(&camera)?,
            mirror: per_class(&mirror)?,
            receiver: build(&receiver, ANY_CLASS)?,
            textured,
        });
        looks.insert(key, Arc::clone(&p));
        Ok(p)
    }
}

/// The skater seen from the light, and the descriptor set that hands it to
/// the fragment shaders with a comparison sampler (and a plain one for the
/// occluders' depth).
struct ShadowMap {
    // The set first: dropped before what it points at.
    set: DescriptorSet,
    _sampler: Sampler,
    _depth_sampler: Sampler,
    image: Image,
}

impl ShadowMap {
    fn new(ctx: &Context, layout: &PipelineLayout, size: u32) -> Result<ShadowMap> {
        let d = &ctx.device;
        let image = Image::new(
            ctx,
            "shadow_map",
            DEPTH_FORMAT,
            vk::Extent2D {
                width: size,
                height: size,
            },
            vk::SampleCountFlags::TYPE_1,
            vk::ImageUsageFlags::SAMPLED,
        )?;
        // Nearest texels with the comparison in the sampler; the shader
        // filters itself (no linear-filter support needed for depth).
        let sampler = Sampler::new(ctx, "shadow", vk::Filter::NEAREST, Some(vk::CompareOp::LESS_OR_EQUAL))?;
        let depth_sampler = Sampler::new(ctx, "shadow depth", vk::Filter::NEAREST, None)?;
        let set = DescriptorSet::new(
            ctx,
            "body pass",
            layout.set_layout(),
            &[
                Descriptor::Image(image.view),
                Descriptor::Sampler(sampler.raw),
                Descriptor::Sampler(depth_sampler.raw),
            ],
        )?;
        let map = ShadowMap {
            set,
            _sampler: sampler,
            _depth_sampler: depth_sampler,
            image,
        };
        // The map lives in SHADER_READ_ONLY_OPTIMAL between frames; it starts
        // cleared (all lit) so that a frame without a skater shadow reads
        // something defined.
        ctx.submit_and_wait(|cb| unsafe {
            shadow_pass_begin(ctx, cb, &map.image, vk::ImageLayout::UNDEFINED);
            d.cmd_end_rendering(cb);
            shadow_pass_end(ctx, cb, &map.image);
        })?;
        Ok(map)
    }
}

/// The camera pass's attachments and the host buffers its images come back in.
struct Targets {
    /// The multisampled colour image, resolved into `color`; none at 1×.
    color_ms: Option<Image>,
    color: Image,
    depth: Image,
    /// Sample 0 of each pixel's depth, for readback; none at 1×.
    depth_resolve: Option<Image>,
    depth_readback: Buffer,
    readback: Buffer,
}

impl Targets {
    fn new(ctx: &Context, extent: vk::Extent2D, samples: vk::SampleCountFlags) -> Result<Targets> {
        let one = vk::SampleCountFlags::TYPE_1;
        let multi = samples != one;
        let color_ms = multi
            .then(|| {
                // Not transient: a prepared background is copied into it.
                Image::new(
                    ctx,
                    "color_ms",
                    COLOR_FORMAT,
                    extent,
                    samples,
                    vk::ImageUsageFlags::TRANSFER_DST,
                )
            })
            .transpose()?;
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
            if multi {
                vk::ImageUsageFlags::TRANSFER_DST
            } else {
                vk::ImageUsageFlags::TRANSFER_SRC | vk::ImageUsageFlags::TRANSFER_DST
            },
        )?;
        // With MSAA, sample 0 of each pixel's depth is resolved into a
        // single-sample image for readback (labels' visibility, depth output).
        let depth_resolve = multi
            .then(|| {
                Image::new(
                    ctx,
                    "depth_resolve",
                    DEPTH_FORMAT,
                    extent,
                    one,
                    vk::ImageUsageFlags::TRANSFER_SRC,
                )
            })
            .transpose()?;
        let bytes = (extent.width * extent.height * 4) as u64;
        let host = |name: &str| {
            Buffer::new(
                ctx,
                name,
                bytes,
                vk::BufferUsageFlags::empty(),
                MemoryLocation::GpuToCpu,
            )
        };
        Ok(Targets {
            color_ms,
            color,
            depth,
            depth_resolve,
            depth_readback: host("depth_readback")?,
            readback: host("color_readback")?,
        })
    }

    /// The image the pass draws into: the multisampled one when there is one.
    fn draw_target(&self) -> &Image {
        self.color_ms.as_ref().unwrap_or(&self.color)
    }
}

/// One indexed draw of a mesh, its vertex streams starting at `offset`
/// bytes (a frame's slice of a batch; part labels and surface coordinates
/// are per mesh).
struct MeshDraw<'a> {
    verts: vk::Buffer,
    normals: vk::Buffer,
    parts: vk::Buffer,
    surface: vk::Buffer,
    offset: u64,
    index: vk::Buffer,
    count: u32,
    ranges: &'a [PartRange],
}

/// The rink's triangles are one run of the rink's class.
const SCENE_RANGE: [PartRange; 1] = [PartRange {
    class: SCENE_CLASS,
    first: 0,
    count: u32::MAX,
}];

impl<'a> MeshDraw<'a> {
    fn body(mesh: &'a BodyMesh, posed: &PosedBatch, normals: &Buffer, frame: usize) -> MeshDraw<'a> {
        MeshDraw {
            verts: posed.verts.raw,
            normals: normals.raw,
            parts: mesh.parts.raw,
            surface: mesh.surface.raw,
            offset: (frame * mesh.num_verts * 12) as u64,
            index: mesh.index.raw,
            count: mesh.index_count,
            ranges: &mesh.ranges,
        }
    }

    fn scene(scene: &SceneMesh) -> MeshDraw<'static> {
        MeshDraw {
            verts: scene.verts.raw,
            normals: scene.normals.raw,
            parts: scene.parts.raw,
            // The rink is painted in world coordinates.
            surface: scene.verts.raw,
            offset: 0,
            index: scene.index.raw,
            count: scene.index_count,
            ranges: &SCENE_RANGE,
        }
    }

    /// Binds the mesh's buffers.
    unsafe fn bind(&self, d: &ash::Device, cb: vk::CommandBuffer) {
        let at = self.offset;
        d.cmd_bind_vertex_buffers(
            cb,
            0,
            &[self.verts, self.normals, self.parts, self.surface],
            &[at, at, 0, 0],
        );
        d.cmd_bind_index_buffer(cb, self.index, 0, vk::IndexType::UINT32);
    }

    /// Draws every triangle with the pipeline bound.
    unsafe fn record(&self, d: &ash::Device, cb: vk::CommandBuffer) {
        self.bind(d, cb);
        d.cmd_draw_indexed(cb, self.count, 1, 0, 0, 0);
    }

    /// Draws each run of one part with `pipeline(class)`, given the frame's
    /// push block.
    unsafe fn record_by_part<'p>(
        &self,
        r: &'p BodyRenderer,
        cb: vk::CommandBuffer,
        pipeline: impl Fn(usize) -> &'p GraphicsPipeline,
        push: &BodyPush,
    ) {
        self.bind(&r.device, cb);
        if !r.specialized {
            r.use_pipeline(cb, pipeline(ANY_CLASS), push);
            r.device.cmd_draw_indexed(cb, self.count, 1, 0, 0, 0);
            return;
        }
        for range in self.ranges {
            r.use_pipeline(cb, pipeline(range.class), push);
            let count = range.count.min(self.count - range.first);
            r.device.cmd_draw_indexed(cb, count, 1, range.first, 0, 0);
        }
    }
}

/// What one camera frame draws and what comes back from it.
#[derive(Clone, Copy)]
struct FrameDraw<'a> {
    /// Rink geometry drawn in the pass.
    scene: Option<&'a SceneMesh>,
    /// Or a prepared background copied in.
    background: Option<&'a Background>,
    mesh: &'a BodyMesh,
    posed: &'a PosedBatch,
    frame: usize,
    camera: &'a Camera,
    look: Look,
    shadow: Option<ShadowBox>,
    /// Copy the colour image back.
    color_back: bool,
    /// Copy the depth image back.
    depth_back: bool,
    /// Part labels instead of shaded colour.
    seg: bool,
    /// The pixels drawn, resolved and read back; the rest of the image is
    /// the background's (only over a background).
    area: Option<vk::Rect2D>,
    /// The shadow map already holds this frame's skater (an earlier camera
    /// of the rig drew it).
    shadow_ready: bool,
}

impl<'a> FrameDraw<'a> {
    fn body(mesh: &'a BodyMesh, posed: &'a PosedBatch, frame: usize, camera: &'a Camera, look: Look) -> Self {
        FrameDraw {
            scene: None,
            background: None,
            mesh,
            posed,
            frame,
            camera,
            look,
            shadow: None,
            color_back: true,
            depth_back: false,
            seg: false,
            area: None,
            shadow_ready: false,
        }
    }
}

impl BodyRenderer {
    /// A renderer for `width`×`height` images with `msaa` samples per pixel
    /// and the default shadow map.
    pub fn new(ctx: &Context, width: u32, height: u32, msaa: u32) -> Result<BodyRenderer> {
        BodyRenderer::with_shadow_map(ctx, width, height, msaa, SHADOW_MAP_SIZE)
    }

    /// [`BodyRenderer::new`] with a shadow map of `shadow_size`² texels
    /// (`odah bench render` weighs sizes against a supersampled reference).
    pub fn with_shadow_map(
        ctx: &Context,
        width: u32,
        height: u32,
        msaa: u32,
        shadow_size: u32,
    ) -> Result<BodyRenderer> {
        if !ctx.dynamic_rendering {
            return Err(Error::Gpu(
                "rendering needs Vulkan 1.3 dynamic rendering, which this device lacks".into(),
            ));
        }
        if let Some(why) = ctx.raster_defect() {
            if !crate::gpu::context::trying_lavapipe_anyway() {
                return Err(Error::Gpu(why));
            }
        }
        let samples = samples_flag(msaa)?;
        let lim = &ctx.properties.limits;
        if !lim.framebuffer_color_sample_counts.contains(samples)
            || !lim.framebuffer_depth_sample_counts.contains(samples)
        {
            return Err(Error::Gpu(format!("the device does not render with {msaa}× MSAA")));
        }
        let extent = vk::Extent2D { width, height };
        if !(64..=8192).contains(&shadow_size) {
            return Err(Error::Invalid(format!(
                "shadow map of {shadow_size}² texels: expected 64 to 8192"
            )));
        }
        let pipelines = Pipelines::new(ctx, extent, samples, shadow_size)?;
        let shadow_map = ShadowMap::new(ctx, &pipelines.layout, shadow_size)?;
        let targets = Targets::new(ctx, extent, samples)?;
        Ok(BodyRenderer {
            pipelines,
            shadow_map,
            targets,
            extent,
            samples,
            full_frame: false,
            specialized: true,
            parts: None,
            device: ctx.device.clone(),
        })
    }

    /// Frames over a background drawn whole instead of in the skater's
    /// rectangle (`odah bench render` times both; the bytes are the same).
    pub fn with_full_frame(mut self, on: bool) -> BodyRenderer {
        self.full_frame = on;
        self
    }

    /// Shade the body part by part with pipelines specialised for each
    /// part and for the look's features (the default), or everything in
    /// one draw whose shader reads each fragment's part and the look at run
    /// time: the same image. Specialised pays on drivers that run every
    /// side of a branch (lavapipe: most of the shading's time); one draw
    /// saves draw calls and pipelines where branches are cheap.
    pub fn with_specialized_shaders(mut self, on: bool) -> BodyRenderer {
        self.specialized = on;
        self
    }

    /// Time each part of every frame drawn (timestamp queries; the host's
    /// share on the CPU clock), for benchmarks: [`BodyRenderer::part_times`].
    /// A device without timestamps times the host's share only.
    pub fn with_part_times(mut self, ctx: &Context) -> Result<BodyRenderer> {
        self.parts = Some(Mutex::new((Timer::new(ctx, 8)?, Vec::new())));
        Ok(self)
    }

    /// The last frame's parts and their milliseconds, in order: the shadow
    /// map, the attachments made fresh or copied in from the background,
    /// the camera pass (rink when drawn, shadow receiver, reflection,
    /// body, MSAA resolve), the copies back, and the host's share (read
    /// back and composited into the background's copy).
    pub fn part_times(&self) -> Vec<(String, f64)> {
        self.parts
            .as_ref()
            .and_then(|p| p.lock().ok().map(|p| p.1.clone()))
            .unwrap_or_default()
    }

    /// The pipelines for `look`.
    fn look_pipelines(&self, ctx: &Context, look: Look) -> Result<Arc<LookPipelines>> {
        let key = if self.specialized { look.features.0 } else { ANY_LOOK };
        self.pipelines.look(ctx, key)
    }

    /// The rectangle (x, y, width, height) that [`BodyRenderer::render_on`]
    /// draws, resolves and reads back for this camera, shadow box and look;
    /// the rest of its frame is the background's.
    pub fn drawn_area(&self, camera: &Camera, shadow: Option<ShadowBox>, look: Look) -> (u32, u32, u32, u32) {
        let r = if self.full_frame {
            self.whole()
        } else {
            self.skater_area(camera, shadow, look)
        };
        (r.offset.x as u32, r.offset.y as u32, r.extent.width, r.extent.height)
    }

    /// The whole image.
    fn whole(&self) -> vk::Rect2D {
        vk::Rect2D {
            offset: vk::Offset2D { x: 0, y: 0 },
            extent: self.extent,
        }
    }

    /// The pixels a frame over a background can change: the projection of
    /// the skater's bounds (grown by 5 cm), of their mirror image in the ice
    /// and of the shadow receiver's rectangle, grown by 2 pixels; the whole image when there is no box, a point is
    /// behind the camera, or the rectangle is most of the image anyway.
    fn skater_area(&self, camera: &Camera, shadow: Option<ShadowBox>, look: Look) -> vk::Rect2D {
        let Some(b) = shadow else { return self.whole() };
        let mut pts = Vec::with_capacity(20);
        let (lo, hi) = b.drawn();
        for c in bounds_corners(&[lo, hi], 0.05) {
            pts.push(c);
            if look.features.contains(Features::REFLECTION) {
                pts.push(glam::DVec3::new(c.x, -c.y, c.z));
            }
        }
        pts.extend(ice_corners(b.reach()));
        let whole = self.whole();
        match self.screen_rect(camera, &pts) {
            Some(r) if area_of(r) <= 0.6 * area_of(whole) => r,
            _ => whole,
        }
    }

    /// The pixels the shadow receiver shades within `area`: where the
    /// body's shadow can fall ([`ShadowBox::reach`]); the receiver's quad
    /// itself stays the markers' box's, so each pixel it shades gets the
    /// same interpolated point, and the same bytes, either way.
    fn receiver_scissor(&self, camera: &Camera, b: &ShadowBox, area: vk::Rect2D) -> vk::Rect2D {
        let Some(r) = self.screen_rect(camera, &ice_corners(b.reach())) else {
            return area;
        };
        let x0 = r.offset.x.max(area.offset.x);
        let y0 = r.offset.y.max(area.offset.y);
        let x1 = (r.offset.x + r.extent.width as i32).min(area.offset.x + area.extent.width as i32);
        let y1 = (r.offset.y + r.extent.height as i32).min(area.offset.y + area.extent.height as i32);
        vk::Rect2D {
            offset: vk::Offset2D { x: x0, y: y0 },
            extent: vk::Extent2D {
                width: (x1 - x0).max(0) as u32,
                height: (y1 - y0).max(0) as u32,
            },
        }
    }

    /// The pixels around the projections of `pts`, grown by 2 pixels and
    /// clamped to the image; none when a point is behind the camera or the
    /// rectangle is empty.
    fn screen_rect(&self, camera: &Camera, pts: &[glam::DVec3]) -> Option<vk::Rect2D> {
        let (mut lo, mut hi) = (glam::DVec2::splat(f64::INFINITY), glam::DVec2::splat(f64::NEG_INFINITY));
        for &p in pts {
            let (u, v, z) = camera.project(p)?;
            if z <= NEAR {
                return None;
            }
            lo = lo.min(glam::DVec2::new(u, v));
            hi = hi.max(glam::DVec2::new(u, v));
        }
        let (w, hgt) = (self.extent.width as f64, self.extent.height as f64);
        let x0 = (lo.x.floor() - 2.0).clamp(0.0, w);
        let y0 = (lo.y.floor() - 2.0).clamp(0.0, hgt);
        let x1 = (hi.x.ceil() + 2.0).clamp(0.0, w);
        let y1 = (hi.y.ceil() + 2.0).clamp(0.0, hgt);
        (x1 > x0 && y1 > y0).then_some(vk::Rect2D {
            offset: vk::Offset2D {
                x: x0 as i32,
                y: y0 as i32,
            },
            extent: vk::Extent2D {
                width: (x1 - x0) as u32,
                height: (y1 - y0) as u32,
            },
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
        look: Look,
    ) -> Result<Vec<u8>> {
        self.draw(ctx, &FrameDraw::body(mesh, posed, frame, camera, look))
            .map(|(c, _)| c)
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
        look: Look,
        shadow: Option<ShadowBox>,
    ) -> Result<Vec<u8>> {
        let job = FrameDraw {
            scene,
            shadow,
            ..FrameDraw::body(mesh, posed, frame, camera, look)
        };
        self.draw(ctx, &job).map(|(c, _)| c)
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
        look: Look,
        shadow: Option<ShadowBox>,
    ) -> Result<()> {
        let job = FrameDraw {
            scene,
            shadow,
            color_back: false,
            ..FrameDraw::body(mesh, posed, frame, camera, look)
        };
        self.draw(ctx, &job).map(|_| ())
    }

    /// Renders the static scene alone for `camera`, to be copied under every
    /// frame that camera sees ([`BodyRenderer::render_on`]) instead of
    /// drawing it again.
    pub fn background(&self, ctx: &Context, scene: &SceneMesh, camera: &Camera, look: Look) -> Result<Background> {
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
        let push = BodyPush::new(camera, look);
        let lp = self.look_pipelines(ctx, look)?;
        let d = &self.device;
        ctx.submit_and_wait(|cb| unsafe {
            color.fresh_color_attachment(ctx, cb);
            depth.fresh_depth_attachment(ctx, cb);
            let color_atts = [color_attachment(color.view, false, CLEAR)];
            self.begin_camera_pass(
                cb,
                &color_atts,
                &depth_attachment(depth.view, false, true),
                self.whole(),
            );
            MeshDraw::scene(scene).record_by_part(self, cb, |c| &lp.main[c], &push);
            if look.features.contains(Features::REFLECTION) {
                MeshDraw::scene(scene).record_by_part(self, cb, |c| &lp.mirror[c], &push);
            }
            d.cmd_end_rendering(cb);
            color.drawn_to_transfer_src(ctx, cb);
            depth.drawn_to_transfer_src(ctx, cb);
        })?;
        let mut bg = Background {
            color,
            depth,
            host_color: Vec::new(),
            host_depth: Vec::new(),
        };
        // A frame with nothing drawn over it, resolved and read back as a
        // frame is: outside the skater's rectangle every frame is this.
        let whole = self.whole();
        ctx.submit_and_wait(|cb| unsafe {
            self.record_fresh_targets(ctx, cb, Some(&bg), true, whole);
            let (color_att, depth_att) = self.camera_attachments(true, false, true);
            self.begin_camera_pass(cb, &[color_att], &depth_att, whole);
            d.cmd_end_rendering(cb);
            self.record_copies_back(ctx, cb, true, true, whole);
        })?;
        let (c, z) = self.read_back(ctx, None, true, true, whole)?;
        (bg.host_color, bg.host_depth) = (c, z);
        Ok(bg)
    }

    /// Renders a frame over a prepared background: the scene is copied in,
    /// not drawn; the skater's shadow (given its box) and the body are drawn
    /// on it. Returns the colour and, when `want_depth`, per pixel (rows top
    /// to bottom) the reversed-Z depth `near / z` (0 where nothing was drawn;
    /// with MSAA, each pixel's sample 0).
    #[allow(clippy::too_many_arguments)]
    pub fn render_on(
        &self,
        ctx: &Context,
        bg: &Background,
        mesh: &BodyMesh,
        posed: &PosedBatch,
        frame: usize,
        camera: &Camera,
        look: Look,
        shadow: Option<ShadowBox>,
        want_depth: bool,
    ) -> Result<(Vec<u8>, Vec<f32>)> {
        self.render_rig_frame(
            ctx,
            &[(Under::Background(bg), camera)],
            mesh,
            posed,
            frame,
            look,
            shadow,
            want_depth,
        )
        .map(|mut v| v.remove(0))
    }

    /// [`BodyRenderer::render_on`] for every camera of a rig at one frame,
    /// `views` pairing each camera with what it is drawn over: the skater's
    /// shadow map is drawn once, for the first, and read by all (the bytes
    /// are each camera's own frame's).
    #[allow(clippy::too_many_arguments)]
    pub fn render_rig_frame(
        &self,
        ctx: &Context,
        views: &[(Under, &Camera)],
        mesh: &BodyMesh,
        posed: &PosedBatch,
        frame: usize,
        look: Look,
        shadow: Option<ShadowBox>,
        want_depth: bool,
    ) -> Result<Vec<(Vec<u8>, Vec<f32>)>> {
        views
            .iter()
            .enumerate()
            .map(|(i, &(under, camera))| {
                let (background, scene, area) = match under {
                    Under::Background(bg) => (
                        Some(bg),
                        None,
                        (!self.full_frame).then(|| self.skater_area(camera, shadow, look)),
                    ),
                    Under::Scene(s) => (None, Some(s), None),
                };
                let job = FrameDraw {
                    background,
                    scene,
                    shadow,
                    depth_back: want_depth,
                    area,
                    shadow_ready: i > 0,
                    ..FrameDraw::body(mesh, posed, frame, camera, look)
                };
                self.draw(ctx, &job)
            })
            .collect()
    }

    /// Part labels of every pixel (0: background or rink, 1 + the index in
    /// `PART_NAMES` for the body), for segmentation masks. Use a renderer
    /// with one sample per pixel: resolved edges would mix parts.
    pub fn render_parts(
        &self,
        ctx: &Context,
        scene: Option<&SceneMesh>,
        mesh: &BodyMesh,
        posed: &PosedBatch,
        frame: usize,
        camera: &Camera,
    ) -> Result<Vec<u8>> {
        let job = FrameDraw {
            scene,
            seg: true,
            ..FrameDraw::body(mesh, posed, frame, camera, Look::default())
        };
        let (rgba, _) = self.draw(ctx, &job)?;
        Ok(rgba
            .chunks_exact(4)
            .map(|p| ((p[0] as f32 / 30.0).round() as u8).min(7))
            .collect())
    }

    /// Draws one camera frame in one submission: the shadow map (when the
    /// frame has a shadow), the attachments made fresh or copied from the
    /// background, the camera pass, and the copies back to the host.
    fn draw(&self, ctx: &Context, job: &FrameDraw) -> Result<(Vec<u8>, Vec<f32>)> {
        let camera = job.camera;
        if camera.width != self.extent.width || camera.height != self.extent.height {
            return Err(Error::Invalid(format!(
                "camera is {}×{}, the renderer {}×{}",
                camera.width, camera.height, self.extent.width, self.extent.height
            )));
        }
        let normals = job
            .posed
            .normals
            .as_ref()
            .ok_or_else(|| Error::Invalid("the posed batch has no normals".into()))?;
        if job.frame >= job.posed.num_frames {
            return Err(Error::Invalid(format!(
                "frame {} of a batch of {}",
                job.frame, job.posed.num_frames
            )));
        }
        // Masks need no light; without a scene there is no ice to shadow, but
        // the body still shadows itself.
        let shadow = if job.seg { None } else { job.shadow };
        let push = BodyPush::new(camera, job.look).with_shadow(shadow);
        let body = MeshDraw::body(job.mesh, job.posed, normals, job.frame);
        let area = match (job.background, job.area) {
            (Some(_), Some(a)) => a,
            _ => self.whole(),
        };
        // Masks draw with the seg pipeline alone.
        let lp = (!job.seg).then(|| self.look_pipelines(ctx, job.look)).transpose()?;
        let mut parts = match &self.parts {
            Some(p) => Some(
                p.lock()
                    .map_err(|_| Error::Gpu("a thread panicked while timing the body pass".into()))?,
            ),
            None => None,
        };
        ctx.submit_and_wait(|cb| unsafe {
            if let Some(p) = parts.as_mut() {
                p.0.begin(cb);
            }
            let mut mark = |label: &str| {
                if let Some(p) = parts.as_mut() {
                    p.0.mark(cb, label);
                }
            };
            if let (Some(b), false) = (shadow, job.shadow_ready) {
                self.record_shadow_map(ctx, cb, &BodyPush::light_view(&b, job.look), &body);
            }
            mark("shadow map");
            self.record_fresh_targets(ctx, cb, job.background, job.depth_back, area);
            mark("targets fresh or copied in");
            match &lp {
                Some(lp) => self.record_camera_pass(cb, job, lp, &push, &body, shadow.is_some(), area),
                None => self.record_seg_pass(cb, job, &push, &body, area),
            }
            mark("camera pass (shading, resolve)");
            self.record_copies_back(ctx, cb, job.color_back, job.depth_back, area);
            mark("copies back");
        })?;
        let t = std::time::Instant::now();
        let frame = self.read_back(
            ctx,
            job.background.filter(|_| area != self.whole()),
            job.color_back,
            job.depth_back,
            area,
        )?;
        if let Some(p) = parts.as_mut() {
            let mut times = p.0.results()?;
            times.push(("host read-back and composite".into(), t.elapsed().as_secs_f64() * 1e3));
            p.1 = times;
        }
        Ok(frame)
    }

    /// The frame's colour and depth from the host buffers: the whole image,
    /// or `area` of it composited into the background's copies.
    fn read_back(
        &self,
        ctx: &Context,
        bg: Option<&Background>,
        color_back: bool,
        depth_back: bool,
        area: vk::Rect2D,
    ) -> Result<(Vec<u8>, Vec<f32>)> {
        let (x0, y0) = (area.offset.x as usize, area.offset.y as usize);
        let (rw, rh) = (area.extent.width as usize, area.extent.height as usize);
        let w = self.extent.width as usize;
        let n = rw * rh;
        // Rows of the rectangle (packed) into the whole image's copy.
        fn paste<T: Copy>(whole: &mut [T], rect: &[T], w: usize, x0: usize, y0: usize, rw: usize, k: usize) {
            for (r, row) in rect.chunks_exact(rw * k).enumerate() {
                let at = ((y0 + r) * w + x0) * k;
                whole[at..at + rw * k].copy_from_slice(row);
            }
        }
        let depth = if depth_back {
            let d = self.targets.depth_readback.read::<f32>(ctx, n)?;
            match bg {
                Some(b) => {
                    let mut whole = b.host_depth.clone();
                    paste(&mut whole, &d, w, x0, y0, rw, 1);
                    whole
                }
                None => d,
            }
        } else {
            Vec::new()
        };
        let color = if color_back {
            let c = self.targets.readback.read::<u8>(ctx, n * 4)?;
            match bg {
                Some(b) => {
                    let mut whole = b.host_color.clone();
                    paste(&mut whole, &c, w, x0, y0, rw, 4);
                    whole
                }
                None => c,
            }
        } else {
            Vec::new()
        };
        Ok((color, depth))
    }

    /// Binds `pipeline` with the frame's push block.
    unsafe fn use_pipeline(&self, cb: vk::CommandBuffer, pipeline: &GraphicsPipeline, push: &BodyPush) {
        let d = &self.device;
        d.cmd_bind_pipeline(cb, vk::PipelineBindPoint::GRAPHICS, pipeline.raw);
        d.cmd_push_constants(cb, self.pipelines.layout.raw, PUSH_STAGES, 0, bytemuck::bytes_of(push));
    }

    /// The skater seen from the light, into the shadow map.
    unsafe fn record_shadow_map(&self, ctx: &Context, cb: vk::CommandBuffer, push: &BodyPush, body: &MeshDraw) {
        let map = &self.shadow_map.image;
        shadow_pass_begin(ctx, cb, map, vk::ImageLayout::SHADER_READ_ONLY_OPTIMAL);
        self.use_pipeline(cb, &self.pipelines.shadow_map, push);
        body.record(&self.device, cb);
        self.device.cmd_end_rendering(cb);
        shadow_pass_end(ctx, cb, map);
    }

    /// Every attachment starts the frame fresh (its old content is cleared),
    /// or, over a background, as a copy of it.
    unsafe fn record_fresh_targets(
        &self,
        ctx: &Context,
        cb: vk::CommandBuffer,
        bg: Option<&Background>,
        depth_back: bool,
        area: vk::Rect2D,
    ) {
        use vk::{AccessFlags as A, ImageLayout as L, PipelineStageFlags as S};
        let t = &self.targets;
        let fresh_color = |img: &Image| img.fresh_color_attachment(ctx, cb);
        let fresh_depth = |img: &Image| img.fresh_depth_attachment(ctx, cb);
        match bg {
            Some(b) => self.record_copy_in(
                ctx,
                cb,
                &b.color,
                t.draw_target(),
                area,
                L::COLOR_ATTACHMENT_OPTIMAL,
                S::COLOR_ATTACHMENT_OUTPUT,
                A::COLOR_ATTACHMENT_WRITE | A::COLOR_ATTACHMENT_READ,
            ),
            None => fresh_color(t.draw_target()),
        }
        if t.color_ms.is_some() {
            fresh_color(&t.color);
        }
        match bg {
            Some(b) => self.record_copy_in(
                ctx,
                cb,
                &b.depth,
                &t.depth,
                area,
                L::DEPTH_ATTACHMENT_OPTIMAL,
                S::EARLY_FRAGMENT_TESTS | S::LATE_FRAGMENT_TESTS,
                A::DEPTH_STENCIL_ATTACHMENT_WRITE | A::DEPTH_STENCIL_ATTACHMENT_READ,
            ),
            None => fresh_depth(&t.depth),
        }
        if let (true, Some(r)) = (depth_back, &t.depth_resolve) {
            fresh_depth(r);
        }
    }

    /// Copies `area` of a background image into `dst` and leaves it in
    /// `layout`, ready for `stage` and `access`.
    #[allow(clippy::too_many_arguments)]
    unsafe fn record_copy_in(
        &self,
        ctx: &Context,
        cb: vk::CommandBuffer,
        src: &Image,
        dst: &Image,
        area: vk::Rect2D,
        layout: vk::ImageLayout,
        stage: vk::PipelineStageFlags,
        access: vk::AccessFlags,
    ) {
        use vk::{AccessFlags as A, ImageLayout as L, PipelineStageFlags as S};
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
        let sub = vk::ImageSubresourceLayers {
            aspect_mask: src.aspect(),
            mip_level: 0,
            base_array_layer: 0,
            layer_count: 1,
        };
        let at = vk::Offset3D {
            x: area.offset.x,
            y: area.offset.y,
            z: 0,
        };
        let region = [vk::ImageCopy::default()
            .src_subresource(sub)
            .src_offset(at)
            .dst_subresource(sub)
            .dst_offset(at)
            .extent(vk::Extent3D {
                width: area.extent.width,
                height: area.extent.height,
                depth: 1,
            })];
        self.device.cmd_copy_image(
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
    }

    /// The camera pass's colour attachment (resolved into the single-sample
    /// image when multisampled) and depth (its sample 0 kept when wanted
    /// back), cleared or, over a background, loaded.
    fn camera_attachments(
        &self,
        loaded: bool,
        seg: bool,
        depth_back: bool,
    ) -> (
        vk::RenderingAttachmentInfo<'static>,
        vk::RenderingAttachmentInfo<'static>,
    ) {
        let t = &self.targets;
        let clear = if seg { [0.0, 0.0, 0.0, 1.0] } else { CLEAR };
        let mut color_att = color_attachment(t.draw_target().view, loaded, clear);
        if t.color_ms.is_some() {
            color_att = color_att
                .resolve_mode(vk::ResolveModeFlags::AVERAGE)
                .resolve_image_view(t.color.view)
                .resolve_image_layout(vk::ImageLayout::COLOR_ATTACHMENT_OPTIMAL)
                .store_op(vk::AttachmentStoreOp::DONT_CARE);
        }
        let mut depth_att = depth_attachment(t.depth.view, loaded, false);
        if depth_back {
            depth_att = match &t.depth_resolve {
                Some(r) => depth_att
                    .resolve_mode(vk::ResolveModeFlags::SAMPLE_ZERO)
                    .resolve_image_view(r.view)
                    .resolve_image_layout(vk::ImageLayout::DEPTH_ATTACHMENT_OPTIMAL),
                None => depth_att.store_op(vk::AttachmentStoreOp::STORE),
            };
        }
        (color_att, depth_att)
    }

    /// Begins a pass into the camera's attachments with the shadow map's
    /// descriptor set bound (every body and rink shader declares it).
    unsafe fn begin_camera_pass(
        &self,
        cb: vk::CommandBuffer,
        color: &[vk::RenderingAttachmentInfo],
        depth: &vk::RenderingAttachmentInfo,
        area: vk::Rect2D,
    ) {
        let info = vk::RenderingInfo::default()
            .render_area(area)
            .layer_count(1)
            .color_attachments(color)
            .depth_attachment(depth);
        self.device.cmd_begin_rendering(cb, &info);
        self.device.cmd_set_scissor(cb, 0, &[area]);
        self.device.cmd_bind_descriptor_sets(
            cb,
            vk::PipelineBindPoint::GRAPHICS,
            self.pipelines.layout.raw,
            0,
            &[self.shadow_map.set.raw],
            &[],
        );
    }

    /// The camera pass: the rink (when drawn, not copied), the skater's
    /// shadow on the ice, then the skater; MSAA resolved at its end.
    /// `shadowed`: the frame has a shadow map.
    #[allow(clippy::too_many_arguments)]
    unsafe fn record_camera_pass(
        &self,
        cb: vk::CommandBuffer,
        job: &FrameDraw,
        lp: &LookPipelines,
        push: &BodyPush,
        body: &MeshDraw,
        shadowed: bool,
        area: vk::Rect2D,
    ) {
        let loaded = job.background.is_some();
        let (color_att, depth_att) = self.camera_attachments(loaded, false, job.depth_back);
        self.begin_camera_pass(cb, &[color_att], &depth_att, area);
        let reflect = job.look.features.contains(Features::REFLECTION);
        if let Some(scene) = job.scene {
            MeshDraw::scene(scene).record_by_part(self, cb, |c| &lp.main[c], push);
            if reflect {
                MeshDraw::scene(scene).record_by_part(self, cb, |c| &lp.mirror[c], push);
            }
        }
        // The skater's shadow on the ice, then its reflection, before the
        // skater.
        if let (true, Some(b)) = (job.scene.is_some() || loaded, job.shadow.filter(|_| shadowed)) {
            let cut = self.receiver_scissor(job.camera, &b, area);
            if cut.extent.width > 0 && cut.extent.height > 0 {
                self.device.cmd_set_scissor(cb, 0, &[cut]);
                self.use_pipeline(cb, &lp.receiver, push);
                self.device.cmd_draw(cb, 4, 1, 0, 0);
                self.device.cmd_set_scissor(cb, 0, &[area]);
            }
        }
        // A body with its own texture: its pipelines and its material.
        let textured = match (&job.mesh.material, &lp.textured) {
            (Some(m), Some((tm, tr))) => {
                self.device.cmd_bind_descriptor_sets(
                    cb,
                    vk::PipelineBindPoint::GRAPHICS,
                    self.pipelines.layout.raw,
                    1,
                    &[m.set.raw],
                    &[],
                );
                Some((tm, tr))
            }
            _ => None,
        };
        if (job.scene.is_some() || loaded) && reflect {
            body.record_by_part(self, cb, |c| textured.map_or(&lp.mirror[c], |t| t.1), push);
        }
        body.record_by_part(self, cb, |c| textured.map_or(&lp.main[c], |t| t.0), push);
        self.device.cmd_end_rendering(cb);
    }

    /// The masks' pass: the rink (when drawn) and the body with part labels
    /// for colour, at one sample.
    unsafe fn record_seg_pass(
        &self,
        cb: vk::CommandBuffer,
        job: &FrameDraw,
        push: &BodyPush,
        body: &MeshDraw,
        area: vk::Rect2D,
    ) {
        let (color_att, depth_att) = self.camera_attachments(job.background.is_some(), true, job.depth_back);
        self.begin_camera_pass(cb, &[color_att], &depth_att, area);
        self.use_pipeline(cb, &self.pipelines.seg, push);
        if let Some(scene) = job.scene {
            MeshDraw::scene(scene).record(&self.device, cb);
        }
        body.record(&self.device, cb);
        self.device.cmd_end_rendering(cb);
    }

    /// Copies the depth (sample 0) and colour images into the host buffers.
    unsafe fn record_copies_back(
        &self,
        ctx: &Context,
        cb: vk::CommandBuffer,
        color_back: bool,
        depth_back: bool,
        area: vk::Rect2D,
    ) {
        use vk::{AccessFlags as A, PipelineStageFlags as S};
        let t = &self.targets;
        if depth_back {
            let src = t.depth_resolve.as_ref().unwrap_or(&t.depth);
            src.drawn_to_transfer_src(ctx, cb);
            src.copy_rect_to_buffer(ctx, cb, &t.depth_readback, area);
        }
        if !color_back {
            return;
        }
        t.color.drawn_to_transfer_src(ctx, cb);
        t.color.copy_rect_to_buffer(ctx, cb, &t.readback, area);
        let mb = [vk::MemoryBarrier::default()
            .src_access_mask(A::TRANSFER_WRITE)
            .dst_access_mask(A::HOST_READ)];
        self.device
            .cmd_pipeline_barrier(cb, S::TRANSFER, S::HOST, vk::DependencyFlags::empty(), &mb, &[], &[]);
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
            let r = crate::gpu::shaders::reflect(name).unwrap();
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
        // The textured variants add the material's corner table (set 1,
        // binding 2, read only) and nothing else beyond the images.
        for name in ["body_textured.frag", "body_mirror_textured.frag"] {
            let r = crate::gpu::shaders::reflect(name).unwrap();
            assert!(r.naga_checked, "{name}");
            assert_eq!(r.push_constant_size as usize, std::mem::size_of::<BodyPush>(), "{name}");
            assert_eq!(
                r.bindings,
                [crate::gpu::shaders::BindingDecl {
                    set: 1,
                    ..crate::gpu::shaders::ro(2)
                }],
                "{name}"
            );
        }
    }

    #[test]
    fn faces_by_part_keep_every_triangle_in_runs_of_its_first_vertex_part() {
        // Labels 0–6 are the body's parts; 9 is outside them (one class).
        let labels = [4, 0, 9, 1, 1, 6];
        let faces = [0, 1, 2, 1, 0, 3, 2, 3, 4, 3, 4, 5, 5, 0, 1, 0, 5, 4, 4, 3, 2];
        let (sorted, ranges) = by_part(&faces, &labels);
        let tris = |f: &[u32]| {
            let mut t: Vec<Vec<u32>> = f.chunks(3).map(|c| c.to_vec()).collect();
            t.sort();
            t
        };
        assert_eq!(tris(&sorted), tris(&faces));
        let classes: Vec<usize> = ranges.iter().map(|r| r.class).collect();
        assert_eq!(classes, [0, 1, 4, 6, ANY_CLASS]);
        let mut at = 0;
        for r in &ranges {
            assert_eq!(r.first, at);
            for t in sorted[r.first as usize..(r.first + r.count) as usize].chunks(3) {
                let c = labels[t[0] as usize] as usize;
                assert_eq!(if c < SCENE_CLASS { c } else { ANY_CLASS }, r.class);
            }
            at += r.count;
        }
        assert_eq!(at as usize, faces.len());
        // Within a part, the model's order: the two torso triangles.
        assert_eq!(&sorted[3..9], &[3, 4, 5, 4, 3, 2]);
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
