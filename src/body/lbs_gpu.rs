//! Batched linear blend skinning on the device: the passes of glsl/lbs_*.comp.
//!
//! Per subject (once, cached): shape blend → joint regression.
//! Per batch of frames (one command buffer): FK → skinning (+ correctives) → normals.
//! The posed vertices stay in a device buffer that later passes bind directly.

use crate::body::{BodyModel, PoseParams};
use crate::gpu::shaders::{ro, rw, tex, PassDecl};
use crate::gpu::{compute_barrier, Bind, Buffer, ComputePipeline, Context, TexelView, Timer};
use crate::{Error, Result};
use ash::vk;
use gpu_allocator::MemoryLocation;

/// The interface of each skinning pass, checked against the SPIR-V by a test.
pub mod decls {
    use super::*;
    /// glsl/lbs_shape.comp
    pub const SHAPE: PassDecl = PassDecl {
        shader: "lbs_shape.comp",
        bindings: &[ro(0), ro(1), ro(2), rw(3)],
        push_constant_size: 8,
        local_size_x: 64,
    };
    /// glsl/lbs_regress.comp
    pub const REGRESS: PassDecl = PassDecl {
        shader: "lbs_regress.comp",
        bindings: &[ro(0), ro(1), rw(2)],
        push_constant_size: 8,
        local_size_x: 256,
    };
    /// glsl/lbs_fk.comp
    pub const FK: PassDecl = PassDecl {
        shader: "lbs_fk.comp",
        bindings: &[ro(0), ro(1), ro(2), ro(3), rw(4), rw(5), rw(6)],
        push_constant_size: 16,
        local_size_x: 32,
    };
    /// glsl/lbs_skin.comp
    pub const SKIN: PassDecl = PassDecl {
        shader: "lbs_skin.comp",
        bindings: &[tex(0), tex(1), tex(2), tex(3), tex(4), tex(5), rw(6)],
        push_constant_size: 20,
        local_size_x: 64,
    };
    /// glsl/lbs_normals.comp
    pub const NORMALS: PassDecl = PassDecl {
        shader: "lbs_normals.comp",
        bindings: &[tex(0), tex(1), tex(2), rw(3)],
        push_constant_size: 8,
        local_size_x: 64,
    };
    /// glsl/copy.comp
    pub const COPY: PassDecl = PassDecl {
        shader: "copy.comp",
        bindings: &[ro(0), rw(1)],
        push_constant_size: 4,
        local_size_x: 64,
    };
    /// glsl/copy_texel.comp
    pub const COPY_TEXEL: PassDecl = PassDecl {
        shader: "copy_texel.comp",
        bindings: &[tex(0), rw(1)],
        push_constant_size: 4,
        local_size_x: 64,
    };
    /// Every pass of this module.
    pub const ALL: [PassDecl; 7] = [SHAPE, REGRESS, FK, SKIN, NORMALS, COPY, COPY_TEXEL];
}

#[repr(C)]
#[derive(Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
struct Push2 {
    a: u32,
    b: u32,
}

#[repr(C)]
#[derive(Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
struct FkPush {
    num_frames: u32,
    num_joints: u32,
    write_feat: u32,
    feat_stride: u32,
}

#[repr(C)]
#[derive(Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
struct SkinPush {
    num_verts: u32,
    num_joints: u32,
    num_frames: u32,
    feat_stride: u32,
    frames_per_invocation: u32,
}

/// The skinning pass fetches posedirs four features at a time (one RGBA
/// texel per coordinate).
const FEAT_GROUP: usize = 4;

/// Its corrective loop takes eight features a step, so the features are
/// padded to a multiple of eight with zeros.
const FEAT_STEP: usize = 8;

/// The most vertices one corrective invocation holds (the shader's slots).
pub const MAX_VERTS_PER_INVOCATION: u32 = 8;

/// Vertices per chunk of the frame-major skinning layout: a workgroup's
/// vertices, all with one joint set. 64 measured fastest (default body, 256
/// frames, skin pass, three alternated rounds: 11.2–14.7, 9.8–10.6, 10.0–10.7
/// and 10.7–12.3 ms with 32, 64, 128 and 256).
pub const FRAME_MAJOR_CHUNK: usize = 64;

/// Frames per invocation of the normals pass (NF in glsl/lbs_normals.comp).
const NORMALS_FRAMES: u32 = 4;

/// The most influences per vertex the skinning pass accepts: K is a
/// specialisation constant, and more than this is no longer skinning a body.
pub const MAX_K: usize = 32;

/// How to skin.
#[derive(Debug, Clone)]
pub struct SkinOptions {
    /// Influences per vertex. `None`: the most any vertex has, which is exact.
    /// A smaller K keeps the K largest weights, renormalised to sum to one.
    pub k: Option<usize>,
    /// Apply pose correctives when the model has posedirs (smplx always does).
    pub correctives: bool,
    /// Compute vertex normals (rendering needs them; fitting does not).
    pub normals: bool,
    /// Frames each skinning invocation processes (work per invocation).
    /// `None`: [`auto_frames_per_invocation`].
    pub frames_per_invocation: Option<u32>,
    /// Vertices each skinning invocation holds when correctives run (1 to
    /// [`MAX_VERTS_PER_INVOCATION`]). `None`: [`auto_verts_per_invocation`].
    pub verts_per_invocation: Option<u32>,
    /// Lanes of a subgroup that fetch the pose features the others take by
    /// shuffle: a power of two up to 8 and the subgroup size. `None`: the
    /// most the device allows. Fewer run the narrow-subgroup path (a CPU
    /// without AVX has 4 lanes) on any device, which is what tests use it for.
    /// The frame-major layout shares vertices among as many lanes.
    pub feature_lanes: Option<u32>,
    /// Skin frame-major (one frame per invocation, chunks of vertices that
    /// share a joint set) instead of vertex-major; only without correctives.
    /// `None`: [`auto_frame_major`].
    pub frame_major: Option<bool>,
    /// The normals pass reads posed vertices as RGB32F texels, one fetch a
    /// vertex. `None`: where the device supports that format for texel
    /// buffers (it is optional in Vulkan); `Some(false)`: three R32F fetches,
    /// the path every device has, which tests run on any device.
    pub rgb_texels: Option<bool>,
}

/// The default layout without correctives: frame-major on a CPU device,
/// vertex-major on a GPU. On lavapipe every texel fetch is a gather call, and
/// frame-major fetches a chunk's skinning rows once per frame for all its
/// vertices instead of 3K + 1 texels per vertex-frame (`odah bench lbs
/// --frame-major true|false` compares the two; docs/lavapipe.md). A GPU
/// caches those rows and wants a vertex per invocation.
pub fn auto_frame_major(ctx: &Context, correctives: bool) -> bool {
    !correctives && ctx.properties.device_type == vk::PhysicalDeviceType::CPU
}

/// The default work per skinning invocation: 16 frames, or 256 with pose
/// correctives on a CPU device (lavapipe). There an invocation's vertices keep
/// their posedirs rows in cache across all its frames, which measured faster
/// (`odah bench lbs` on the SMPL fixture, 256 frames: skin pass 140–199 ms
/// against 207–226 ms at 16); a GPU needs the parallelism of short runs.
pub fn auto_frames_per_invocation(ctx: &Context, correctives: bool) -> u32 {
    if correctives && ctx.properties.device_type == vk::PhysicalDeviceType::CPU {
        256
    } else {
        16
    }
}

/// The default vertices per corrective invocation: 3 on a CPU device, 1 on a
/// GPU. On lavapipe every fetch is a call that clobbers the vector registers,
/// so several vertices share each feature fetch (`odah bench lbs` on the SMPL
/// fixture, 256 frames, skin pass, medians of 5 alternated runs: 58.5, 55.3
/// and 56.2 ms with 2, 3 and 4 vertices); a GPU wants the parallelism of one
/// vertex per invocation.
pub fn auto_verts_per_invocation(ctx: &Context, correctives: bool) -> u32 {
    if correctives && ctx.properties.device_type == vk::PhysicalDeviceType::CPU {
        3
    } else {
        1
    }
}

/// Frames per tile of the corrective path: each posedirs texel is fetched
/// once per tile, so longer tiles fetch less but hold more accumulators.
/// 32 on a CPU device (against 16 there, SMPL fixture: skin pass 64.5 against
/// 66.2 ms with 4 vertices, 7 % fewer JIT instructions with 8), 16 on a GPU;
/// never longer than an invocation's run of frames.
fn corrective_tile(ctx: &Context, frames_per_invocation: u32) -> u32 {
    let tile = if ctx.properties.device_type == vk::PhysicalDeviceType::CPU {
        32
    } else {
        16
    };
    // Even: the frames pair up as the feature texels do.
    tile.min(frames_per_invocation).max(2) & !1
}

impl Default for SkinOptions {
    fn default() -> Self {
        SkinOptions {
            k: None,
            correctives: true,
            normals: true,
            frames_per_invocation: None,
            verts_per_invocation: None,
            feature_lanes: None,
            frame_major: None,
            rgb_texels: None,
        }
    }
}

/// A buffer with the texel view a pass reads it through.
struct Viewed {
    view: TexelView,
    /// Held so the memory outlives the view that passes read it through
    /// (declared after it: fields drop in order).
    _buf: Buffer,
}

impl Viewed {
    fn new<T: bytemuck::Pod>(ctx: &Context, name: &str, data: &[T], format: vk::Format) -> Result<Viewed> {
        let buf = Buffer::from_slice(ctx, name, data)?;
        let view = TexelView::new(ctx, &buf, format)?;
        Ok(Viewed { _buf: buf, view })
    }
}

/// A model resident on the device with its skinning pipelines.
pub struct Skinner {
    /// Vertex count.
    pub num_verts: usize,
    /// Joint count.
    pub num_joints: usize,
    /// Shape directions.
    pub num_betas: usize,
    /// Influences per vertex in use.
    pub k: usize,
    num_feat: usize,
    opts: SkinOptions,
    shape_p: ComputePipeline,
    regress_p: ComputePipeline,
    fk_p: ComputePipeline,
    skin_p: ComputePipeline,
    normals_p: ComputePipeline,
    template: Buffer,
    shapedirs: Buffer,
    j_regressor: Buffer,
    parents: Buffer,
    skin_idx: Viewed,
    skin_w: Viewed,
    posedirs: Viewed,
    ring_offsets: Viewed,
    ring: Viewed,
    /// The normals pass reads vertices as R32G32B32_SFLOAT texels (else R32_SFLOAT).
    rgb_verts: bool,
    max_frames: usize,
    /// Floats per frame in the pose-feature buffer.
    feat_stride: usize,
    /// Work per skinning invocation, resolved for this device: frames, and
    /// vertices (1 vertex-major without correctives; frame-major, 1 frame and
    /// up to [`FRAME_MAJOR_CHUNK`] vertices).
    pub frames_per_invocation: u32,
    /// See `frames_per_invocation`.
    pub verts_per_invocation: u32,
    /// Whether the skinning pass runs frame-major ([`SkinOptions::frame_major`]).
    pub frame_major: bool,
    /// Chunks of the frame-major layout (0 vertex-major).
    chunks: u32,
}

/// A subject's shaped template and rest joints, cached on the device.
pub struct Subject {
    v_shaped_view: TexelView,
    /// v_shaped `[V]` as f32 vec4 (xyz, padding).
    pub v_shaped: Buffer,
    /// Rest joints `[J*3]` f32.
    pub joints_rest: Buffer,
}

/// One posed batch, resident on the device.
pub struct PosedBatch {
    /// Frames in the batch.
    pub num_frames: usize,
    /// Vertices `[F, V, 3]` f32 — bindable as a vertex buffer.
    pub verts: Buffer,
    /// Normals `[F, V, 3]` f32, when requested.
    pub normals: Option<Buffer>,
    /// Posed joints `[F, J, 3]` f32 (translation included).
    pub joints: Buffer,
    /// Per-pass GPU milliseconds, when timestamps are available.
    pub timings: Vec<(String, f64)>,
}

/// The same rotation with its angle reduced to [0, 2π), in f64. The pass
/// evaluates sin and cos in f32, where a huge angle (1e30 rad) gives NaN and
/// even 1e4 rad loses digits; the f64 reference has neither problem.
pub fn wrapped_axis_angle(r: [f64; 3]) -> [f64; 3] {
    let angle = (r[0] * r[0] + r[1] * r[1] + r[2] * r[2]).sqrt();
    let tau = std::f64::consts::TAU;
    if angle < tau || !angle.is_finite() {
        return r;
    }
    let s = angle.rem_euclid(tau) / angle;
    [r[0] * s, r[1] * s, r[2] * s]
}

/// Each vertex's top-K influences: joint indices and weights, each `[V*K]`,
/// zero-padded. With K ≥ the model's most influences they are the model's own
/// weights; a smaller K renormalises the kept weights to sum to one (the usual
/// choice; its error is reported by `odah bench lbs`).
pub fn top_k(model: &BodyModel, k: usize) -> (Vec<u32>, Vec<f32>) {
    let nj = model.num_joints;
    let exact = k >= model.max_influences();
    let mut idx = vec![0u32; model.num_verts * k];
    let mut wts = vec![0f32; model.num_verts * k];
    for (v, row) in model.weights.chunks(nj).enumerate() {
        let mut order: Vec<usize> = (0..nj).filter(|&j| row[j] != 0.0).collect();
        // Largest weight first; ties by joint index so the choice is deterministic.
        order.sort_by(|&a, &b| row[b].abs().total_cmp(&row[a].abs()).then(a.cmp(&b)));
        order.truncate(k);
        let sum: f64 = order.iter().map(|&j| row[j]).sum();
        let scale = if exact || sum == 0.0 { 1.0 } else { 1.0 / sum };
        for (q, j) in order.into_iter().enumerate() {
            idx[v * k + q] = j as u32;
            wts[v * k + q] = (row[j] * scale) as f32;
        }
    }
    (idx, wts)
}

/// The frame-major layout's tables, from [`top_k`]'s lists.
#[derive(Debug, Clone, PartialEq)]
pub struct FrameMajorTables {
    /// The vertex order `[V]` (chunk by chunk), then per chunk its first and
    /// end position in that order and the skinning rows (1 + 3j) of its K
    /// joints, padded with row 1: what the pass reads as `skin_idx`.
    pub index: Vec<u32>,
    /// Each ordered vertex's K weights in its chunk's joint order `[V*K]`
    /// (zero in the padding): the pass's `skin_w`.
    pub weights: Vec<f32>,
    /// Chunks.
    pub chunks: usize,
}

/// Groups the vertices by the set of joints with non-zero weight and cuts each
/// group into chunks of at most `chunk`, so that a workgroup fetches its
/// chunk's K skinning rows once per frame for all its vertices. Groups come in
/// joint-set order and vertices by index within one: the same model gives the
/// same tables. Few groups in practice: 53 on the default body (1.67 joints a
/// vertex), 82 on the SMPL fixture.
pub fn frame_major_tables(num_verts: usize, k: usize, idx: &[u32], wts: &[f32], chunk: usize) -> FrameMajorTables {
    let mut groups: std::collections::BTreeMap<Vec<u32>, Vec<usize>> = Default::default();
    for v in 0..num_verts {
        let mut set: Vec<u32> = (0..k)
            .filter(|&q| wts[v * k + q] != 0.0)
            .map(|q| idx[v * k + q])
            .collect();
        set.sort_unstable();
        groups.entry(set).or_default().push(v);
    }
    let mut order = Vec::with_capacity(num_verts);
    let mut weights = vec![0f32; num_verts * k];
    let mut heads = Vec::new();
    for (set, verts) in &groups {
        for part in verts.chunks(chunk.max(1)) {
            heads.push(order.len() as u32);
            for &v in part {
                let at = order.len();
                for q in (0..k).filter(|&q| wts[v * k + q] != 0.0) {
                    // The set holds every joint of the vertex's non-zero weights.
                    let s = set.iter().position(|&j| j == idx[v * k + q]).unwrap_or(0);
                    weights[at * k + s] = wts[v * k + q];
                }
                order.push(v as u32);
            }
            heads.push(order.len() as u32);
            heads.extend((0..k).map(|s| 1 + 3 * set.get(s).copied().unwrap_or(0)));
        }
    }
    let chunks = heads.len() / (2 + k);
    order.extend(heads);
    FrameMajorTables {
        index: order,
        weights,
        chunks,
    }
}

/// For every vertex, the other two corners (a, b) of each adjacent face in the
/// face's winding order starting at the vertex, as CSR (offsets `[V+1]`, pairs).
/// The face normal is then cross(a − v, b − v) for whichever corner v is.
pub fn vertex_rings(num_verts: usize, faces: &[u32]) -> (Vec<u32>, Vec<[u32; 2]>) {
    let mut off = vec![0u32; num_verts + 1];
    for &i in faces {
        off[i as usize + 1] += 1;
    }
    for i in 0..num_verts {
        off[i + 1] += off[i];
    }
    let mut fill = off.clone();
    let mut ring = vec![[0u32; 2]; faces.len()];
    for t in faces.chunks_exact(3) {
        for c in 0..3 {
            let v = t[c] as usize;
            ring[fill[v] as usize] = [t[(c + 1) % 3], t[(c + 2) % 3]];
            fill[v] += 1;
        }
    }
    (off, ring)
}

/// Marks the first corner of a fan segment in [`vertex_fans`]: it closes no face.
pub const FAN_START: u32 = 1 << 31;

/// Each vertex's adjacent faces as fans, so that the normals pass fetches each
/// neighbour once per frame instead of once per face it shares (twice, on a
/// closed surface). The faces (v, a, b) of [`vertex_rings`] are chained where
/// one's b is the next one's a. A segment lists corners c0 | FAN_START, c1, …,
/// cn and stands for the faces (v, c(i−1), ci); around an inner vertex of a
/// closed surface it is one cycle, n faces in n + 1 entries (c0 again at the
/// end). Boundaries and non-manifold vertices give several segments; every face
/// is in exactly one. CSR: offsets `[V+1]`, entries.
pub fn vertex_fans(num_verts: usize, faces: &[u32]) -> Result<(Vec<u32>, Vec<u32>)> {
    if num_verts as u64 >= FAN_START as u64 {
        return Err(Error::Invalid(format!(
            "{num_verts} vertices: the normals pass indexes at most {FAN_START}"
        )));
    }
    let (ring_off, ring) = vertex_rings(num_verts, faces);
    let mut off = Vec::with_capacity(num_verts + 1);
    let mut out = Vec::with_capacity(ring.len() + num_verts);
    off.push(0u32);
    for v in 0..num_verts {
        let pairs = &ring[ring_off[v] as usize..ring_off[v + 1] as usize];
        // Faces by their first corner, and how many lead into each corner: a
        // chain step and the test for an open fan's start are then lookups, so
        // a vertex with thousands of faces (a cone's apex) stays linear.
        let mut by_first: std::collections::HashMap<u32, Vec<usize>> = Default::default();
        let mut incoming: std::collections::HashMap<u32, usize> = Default::default();
        for (i, &[a, b]) in pairs.iter().enumerate().rev() {
            by_first.entry(a).or_default().push(i);
            *incoming.entry(b).or_default() += 1;
        }
        let mut used = vec![false; pairs.len()];
        // Open fans first (no unused face leads into their first corner), then
        // whatever is left: cycles.
        for open in [true, false] {
            for i in 0..pairs.len() {
                if used[i] || (open && incoming.get(&pairs[i][0]).is_some_and(|&n| n > 0)) {
                    continue;
                }
                used[i] = true;
                out.push(pairs[i][0] | FAN_START);
                let mut cur = pairs[i][1];
                loop {
                    out.push(cur);
                    *incoming.entry(cur).or_default() -= 1;
                    let next = by_first.get_mut(&cur).and_then(|c| {
                        while c.last().is_some_and(|&k| used[k]) {
                            c.pop();
                        }
                        c.pop()
                    });
                    let Some(next) = next else { break };
                    used[next] = true;
                    cur = pairs[next][1];
                }
            }
        }
        off.push(out.len() as u32);
    }
    Ok((off, out))
}

/// Whether the device reads `format` through uniform texel buffers.
fn texel_format_supported(ctx: &Context, format: vk::Format) -> bool {
    let props = unsafe {
        ctx.instance
            .get_physical_device_format_properties(ctx.physical_device, format)
    };
    props
        .buffer_features
        .contains(vk::FormatFeatureFlags::UNIFORM_TEXEL_BUFFER)
}

fn f32s(x: &[f64]) -> Vec<f32> {
    x.iter().map(|&v| v as f32).collect()
}

impl Skinner {
    /// Uploads the model and builds the pipelines.
    pub fn new(ctx: &Context, model: &BodyModel, opts: SkinOptions) -> Result<Skinner> {
        let k = opts
            .k
            .unwrap_or_else(|| model.max_influences())
            .clamp(1, model.num_joints);
        if k > MAX_K {
            return Err(Error::Invalid(format!(
                "the model has vertices with {k} skin influences; the skinning pass holds at most {MAX_K} \
                 (choose a smaller K, e.g. --k {MAX_K}, and check its error with `odah bench lbs`)"
            )));
        }
        let (idx, wts) = top_k(model, k);
        let (v, j) = (model.num_verts, model.num_joints);
        let p = 9 * (j - 1);
        let use_pd = opts.correctives && model.posedirs.is_some();
        let frame_major = match opts.frame_major {
            Some(true) if use_pd => {
                return Err(Error::Invalid(
                    "the frame-major skinning layout runs without pose correctives only; \
                     skip the correctives or choose the vertex-major layout"
                        .into(),
                ))
            }
            Some(fm) => fm,
            None => auto_frame_major(ctx, use_pd),
        };
        let (idx, wts, chunks) = match frame_major {
            true => {
                let t = frame_major_tables(v, k, &idx, &wts, FRAME_MAJOR_CHUNK);
                let most = ctx.properties.limits.max_compute_work_group_count[1] as usize;
                if t.chunks > most {
                    return Err(Error::Invalid(format!(
                        "{v} vertices make {} frame-major chunks, more than this device's {most} workgroups \
                         along y; choose the vertex-major skinning layout",
                        t.chunks
                    )));
                }
                (t.index, t.weights, t.chunks as u32)
            }
            false => (idx, wts, 0),
        };
        // Files store posedirs [V,3,P]; the shader fetches, per vertex and group
        // of four features, the four's x, y and z offsets as three texels:
        // [V, P4/4, 3, 4], with P4 = P rounded up to 8 (zero features).
        let p4 = p.next_multiple_of(FEAT_STEP);
        let groups = p4 / FEAT_GROUP;
        let pd: Vec<f32> = match (&model.posedirs, use_pd) {
            (Some(pd), true) => {
                let mut out = vec![0f32; v * p4 * 3];
                for vi in 0..v {
                    for c in 0..3 {
                        for pi in 0..p {
                            let (g, e) = (pi / FEAT_GROUP, pi % FEAT_GROUP);
                            out[((vi * groups + g) * 3 + c) * FEAT_GROUP + e] = pd[(vi * 3 + c) * p + pi] as f32;
                        }
                    }
                }
                out
            }
            _ => vec![0f32; 4],
        };
        let (ring_off, fans) = vertex_fans(v, &model.faces)?;
        let parents: Vec<i32> = model.parents.iter().map(|p| p.map_or(-1, |p| p as i32)).collect();
        let limits = &ctx.properties.limits;
        // A batch must fit one storage binding (vertices) and one texel view (frames).
        let by_storage = limits.max_storage_buffer_range as usize / (v * 12).max(1);
        let by_texels = limits.max_texel_buffer_elements as usize / (3 * v).max(1 + 3 * j);
        let max_frames = by_storage.min(by_texels).max(1);
        let feat_stride = if use_pd { p4 } else { FEAT_GROUP };
        let fpi = opts
            .frames_per_invocation
            .unwrap_or_else(|| auto_frames_per_invocation(ctx, use_pd))
            .max(1);
        // The corrective path takes frames in pairs (one feature texel holds two).
        let fpi = if use_pd { fpi.next_multiple_of(2) } else { fpi };
        // Without correctives the pass always holds one vertex per invocation.
        let vpi = match use_pd {
            true => opts
                .verts_per_invocation
                .unwrap_or_else(|| auto_verts_per_invocation(ctx, true)),
            false => 1,
        };
        if !(1..=MAX_VERTS_PER_INVOCATION).contains(&vpi) {
            return Err(Error::Invalid(format!(
                "{vpi} vertices per skinning invocation asked for; the pass holds 1 to {MAX_VERTS_PER_INVOCATION}"
            )));
        }
        let tile = corrective_tile(ctx, fpi);
        let most_lanes = ctx.subgroup_size.min(8);
        let lanes = opts.feature_lanes.unwrap_or(most_lanes);
        // The module declares subgroup shuffles, so even its path without
        // correctives needs them.
        if !ctx.subgroup_shuffle {
            return Err(Error::Gpu(format!(
                "{}: the skinning pass needs subgroup shuffles in compute shaders \
                 (VK_SUBGROUP_FEATURE_SHUFFLE_BIT), which this device lacks; choose another with --device",
                ctx.device_name()
            )));
        }
        if (use_pd || frame_major) && (!lanes.is_power_of_two() || lanes > most_lanes) {
            return Err(Error::Invalid(format!(
                "{lanes} feature lanes asked for; this device's subgroups allow a power of two up to {most_lanes}"
            )));
        }
        let rgb_supported = texel_format_supported(ctx, vk::Format::R32G32B32_SFLOAT);
        if opts.rgb_texels == Some(true) && !rgb_supported {
            return Err(Error::Invalid(format!(
                "RGB32F texels asked for; {} cannot read them from texel buffers",
                ctx.device_name()
            )));
        }
        let rgb_verts = opts.rgb_texels.unwrap_or(rgb_supported);
        use vk::Format as F;
        Ok(Skinner {
            feat_stride,
            num_verts: v,
            num_joints: j,
            num_betas: model.num_betas,
            k,
            num_feat: if use_pd { p } else { 0 },
            shape_p: ComputePipeline::new(ctx, decls::SHAPE)?,
            regress_p: ComputePipeline::new(ctx, decls::REGRESS)?,
            fk_p: ComputePipeline::new(ctx, decls::FK)?,
            skin_p: ComputePipeline::specialized(
                ctx,
                decls::SKIN,
                &[
                    k as u32,
                    if use_pd { p4 as u32 } else { 0 },
                    vpi,
                    tile,
                    // Only these paths fetch for other lanes.
                    if use_pd || frame_major { lanes } else { 1 },
                    frame_major as u32,
                ],
            )?,
            normals_p: ComputePipeline::specialized(ctx, decls::NORMALS, &[rgb_verts as u32])?,
            template: Buffer::from_slice(ctx, "v_template", &f32s(&model.v_template))?,
            shapedirs: Buffer::from_slice(ctx, "shapedirs", &f32s(&model.shapedirs))?,
            j_regressor: Buffer::from_slice(ctx, "J_regressor", &f32s(&model.j_regressor))?,
            parents: Buffer::from_slice(ctx, "parents", &parents)?,
            skin_idx: Viewed::new(ctx, "skin_idx", &idx, F::R32_UINT)?,
            skin_w: Viewed::new(ctx, "skin_w", &wts, F::R32_SFLOAT)?,
            posedirs: Viewed::new(ctx, "posedirs", &pd, F::R32G32B32A32_SFLOAT)?,
            ring_offsets: Viewed::new(ctx, "ring_offsets", &ring_off, F::R32_UINT)?,
            ring: Viewed::new(ctx, "fans", &fans, F::R32_UINT)?,
            max_frames,
            rgb_verts,
            frames_per_invocation: if frame_major { 1 } else { fpi },
            verts_per_invocation: if frame_major { FRAME_MAJOR_CHUNK as u32 } else { vpi },
            frame_major,
            chunks,
            opts,
        })
    }

    /// The largest batch this device holds in one binding (128 MiB of vertices
    /// on lavapipe); longer sequences are posed in several batches.
    pub fn max_frames_per_batch(&self) -> usize {
        self.max_frames
    }

    /// Shape blend and joint regression for one subject (run once, then cached).
    pub fn subject(&self, ctx: &Context, betas: &[f64]) -> Result<Subject> {
        if betas.len() > self.num_betas {
            return Err(Error::Invalid(format!(
                "{} betas given, the model has {}",
                betas.len(),
                self.num_betas
            )));
        }
        let mut b = f32s(betas);
        b.resize(self.num_betas.max(1), 0.0);
        let betas_buf = Buffer::from_slice(ctx, "betas", &b)?;
        let v_shaped = Buffer::storage(ctx, "v_shaped", (self.num_verts * 16) as u64)?;
        let joints_rest = Buffer::storage(ctx, "joints_rest", (self.num_joints * 12) as u64)?;
        let s1 = self
            .shape_p
            .bind(&[&self.template, &self.shapedirs, &betas_buf, &v_shaped])?;
        let s2 = self.regress_p.bind(&[&self.j_regressor, &v_shaped, &joints_rest])?;
        let (v, j) = (self.num_verts as u32, self.num_joints as u32);
        let r = ctx.submit_and_wait(|cb| {
            self.shape_p.dispatch(
                cb,
                s1,
                &Push2 {
                    a: v,
                    b: self.num_betas as u32,
                },
                [self.shape_p.groups_for(v), 1, 1],
            );
            compute_barrier(ctx, cb);
            self.regress_p.dispatch(cb, s2, &Push2 { a: v, b: j }, [j, 1, 1]);
        });
        self.shape_p.free(&[s1]);
        self.regress_p.free(&[s2]);
        r?;
        let v_shaped_view = TexelView::new(ctx, &v_shaped, vk::Format::R32G32B32A32_SFLOAT)?;
        Ok(Subject {
            v_shaped,
            v_shaped_view,
            joints_rest,
        })
    }

    /// Poses a batch of frames of one subject: FK, skinning and (if enabled)
    /// normals, recorded into one command buffer and submitted once.
    pub fn pose(&self, ctx: &Context, subject: &Subject, params: &PoseParams, profile: bool) -> Result<PosedBatch> {
        let mut out = self.pose_many(ctx, &[(subject, params)], profile)?;
        Ok(out.remove(0))
    }

    /// Poses batches of several subjects in one command buffer and one submit:
    /// every FK, then every skinning, then every normals pass, with one barrier
    /// between the phases. Timings (with `profile`) are per phase, for all jobs.
    pub fn pose_many(&self, ctx: &Context, jobs: &[(&Subject, &PoseParams)], profile: bool) -> Result<Vec<PosedBatch>> {
        let mut sets: Vec<(&ComputePipeline, vk::DescriptorSet)> = Vec::new();
        let result = (|| {
            let mut prepared = Vec::with_capacity(jobs.len());
            for (subject, params) in jobs {
                prepared.push(self.prepare(ctx, subject, params, &mut sets)?);
            }
            let mut timer = Timer::new(ctx, 8)?;
            let fpi = self.frames_per_invocation;
            let (v, j) = (self.num_verts as u32, self.num_joints as u32);
            ctx.submit_and_wait(|cb| {
                if profile {
                    timer.begin(cb);
                }
                for job in &prepared {
                    let fkp = FkPush {
                        num_frames: job.frames as u32,
                        num_joints: j,
                        write_feat: (self.num_feat > 0) as u32,
                        feat_stride: self.feat_stride as u32,
                    };
                    self.fk_p
                        .dispatch(cb, job.fk_set, &fkp, [self.fk_p.groups_for(job.frames as u32), 1, 1]);
                }
                compute_barrier(ctx, cb);
                if profile {
                    timer.mark(cb, "fk");
                }
                for job in &prepared {
                    let n = job.frames as u32;
                    let sp = SkinPush {
                        num_verts: v,
                        num_joints: j,
                        num_frames: n,
                        feat_stride: self.feat_stride as u32,
                        frames_per_invocation: fpi,
                    };
                    // Runs of frames along x, groups of vertices along y (see the
                    // shader); frame-major, groups of frames along x, chunks along y.
                    let groups = match self.frame_major {
                        true => [self.skin_p.groups_for(n), self.chunks, 1],
                        false => [
                            n.div_ceil(fpi),
                            self.skin_p.groups_for(v.div_ceil(self.verts_per_invocation)),
                            1,
                        ],
                    };
                    self.skin_p.dispatch(cb, job.skin_set, &sp, groups);
                }
                compute_barrier(ctx, cb);
                if profile {
                    timer.mark(cb, "skin");
                }
                if self.opts.normals {
                    for job in &prepared {
                        if let Some(set) = job.normals_set {
                            let push = Push2 {
                                a: v,
                                b: job.frames as u32,
                            };
                            let groups = [
                                self.normals_p.groups_for(v),
                                (job.frames as u32).div_ceil(NORMALS_FRAMES),
                                1,
                            ];
                            self.normals_p.dispatch(cb, set, &push, groups);
                        }
                    }
                    compute_barrier(ctx, cb);
                    if profile {
                        timer.mark(cb, "normals");
                    }
                }
            })?;
            let timings = if profile { timer.results()? } else { Vec::new() };
            Ok(prepared
                .into_iter()
                .map(|p| PosedBatch {
                    num_frames: p.frames,
                    verts: p.verts,
                    normals: p.normals,
                    joints: p.joints,
                    timings: timings.clone(),
                })
                .collect())
        })();
        for (p, s) in sets {
            p.free(&[s]);
        }
        result
    }

    /// Uploads one job's inputs, allocates its outputs and binds its passes.
    /// The descriptor sets go into `sets` so the caller frees them after the submit.
    fn prepare<'s>(
        &'s self,
        ctx: &Context,
        subject: &Subject,
        params: &PoseParams,
        sets: &mut Vec<(&'s ComputePipeline, vk::DescriptorSet)>,
    ) -> Result<Prepared> {
        let f = params.num_frames();
        if f == 0 {
            return Err(Error::Invalid("no frames to pose".into()));
        }
        if f > self.max_frames {
            return Err(Error::Invalid(format!(
                "{f} frames exceed one batch ({} on this device); split the sequence",
                self.max_frames
            )));
        }
        let (v, j) = (self.num_verts, self.num_joints);
        let mut poses = Vec::with_capacity(f * j * 3);
        for p in &params.poses {
            if p.len() != j {
                return Err(Error::Invalid(format!("a frame has {} joints, the model {j}", p.len())));
            }
            poses.extend(p.iter().flat_map(|&r| wrapped_axis_angle(r)).map(|x| x as f32));
        }
        if params.transl.len() != f {
            return Err(Error::Invalid(format!(
                "{} translations for {f} frames",
                params.transl.len()
            )));
        }
        let transl: Vec<f32> = params.transl.iter().flatten().map(|&x| x as f32).collect();
        let poses_b = Buffer::from_slice(ctx, "poses", &poses)?;
        let transl_b = Buffer::from_slice(ctx, "transl", &transl)?;
        let frames = Buffer::storage(ctx, "frame_transforms", (f * (1 + 3 * j) * 16) as u64)?;
        let frames_view = TexelView::new(ctx, &frames, vk::Format::R32G32B32A32_SFLOAT)?;
        let feat = Buffer::storage(
            ctx,
            "pose_features",
            (f.next_multiple_of(2) * self.feat_stride * 4) as u64,
        )?;
        let feat_view = TexelView::new(ctx, &feat, vk::Format::R32G32_SFLOAT)?;
        let joints = Buffer::storage(ctx, "joints", (f * j * 12) as u64)?;
        let vb = vk::BufferUsageFlags::STORAGE_BUFFER | vk::BufferUsageFlags::VERTEX_BUFFER;
        let verts = Buffer::new(ctx, "posed_vertices", (f * v * 12) as u64, vb, MemoryLocation::GpuOnly)?;
        let (normals, verts_view) = if self.opts.normals {
            let n = Buffer::new(ctx, "posed_normals", (f * v * 12) as u64, vb, MemoryLocation::GpuOnly)?;
            let format = if self.rgb_verts {
                vk::Format::R32G32B32_SFLOAT
            } else {
                vk::Format::R32_SFLOAT
            };
            (Some(n), Some(TexelView::new(ctx, &verts, format)?))
        } else {
            (None, None)
        };
        let fk_set = self.fk_p.bind(&[
            &poses_b,
            &transl_b,
            &subject.joints_rest,
            &self.parents,
            &frames,
            &feat,
            &joints,
        ])?;
        sets.push((&self.fk_p, fk_set));
        let skin_set = self.skin_p.bind_items(&[
            Bind::Texel(&subject.v_shaped_view),
            Bind::Texel(&self.skin_idx.view),
            Bind::Texel(&self.skin_w.view),
            Bind::Texel(&frames_view),
            Bind::Texel(&self.posedirs.view),
            Bind::Texel(&feat_view),
            Bind::Whole(&verts),
        ])?;
        sets.push((&self.skin_p, skin_set));
        let normals_set = match (&normals, &verts_view) {
            (Some(n), Some(vv)) => {
                let set = self.normals_p.bind_items(&[
                    Bind::Texel(vv),
                    Bind::Texel(&self.ring_offsets.view),
                    Bind::Texel(&self.ring.view),
                    Bind::Whole(n),
                ])?;
                sets.push((&self.normals_p, set));
                Some(set)
            }
            _ => None,
        };
        Ok(Prepared {
            frames: f,
            fk_set,
            skin_set,
            normals_set,
            verts,
            normals,
            joints,
            _views: (frames_view, feat_view, verts_view),
            _inputs: (poses_b, transl_b, frames, feat),
        })
    }
}

/// One job of a [`Skinner::pose_many`] submit: its buffers and bound passes.
struct Prepared {
    frames: usize,
    fk_set: vk::DescriptorSet,
    skin_set: vk::DescriptorSet,
    normals_set: Option<vk::DescriptorSet>,
    verts: Buffer,
    normals: Option<Buffer>,
    joints: Buffer,
    /// Views go before the buffers they view (fields drop in order).
    _views: (TexelView, TexelView, Option<TexelView>),
    /// Held until the submit completed: inputs and intermediates of the passes.
    _inputs: (Buffer, Buffer, Buffer, Buffer),
}

impl PosedBatch {
    /// Reads the posed vertices back `[F*V*3]`.
    pub fn read_verts(&self, ctx: &Context, num_verts: usize) -> Result<Vec<f32>> {
        self.verts.read(ctx, self.num_frames * num_verts * 3)
    }
    /// Reads the normals back `[F*V*3]`, if they were computed.
    pub fn read_normals(&self, ctx: &Context, num_verts: usize) -> Result<Option<Vec<f32>>> {
        self.normals
            .as_ref()
            .map(|n| n.read(ctx, self.num_frames * num_verts * 3))
            .transpose()
    }
    /// Reads the posed joints back `[F*J*3]`.
    pub fn read_joints(&self, ctx: &Context, num_joints: usize) -> Result<Vec<f32>> {
        self.joints.read(ctx, self.num_frames * num_joints * 3)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every vertex once, each chunk one joint set and at most `chunk` long,
    /// and each vertex's weights, read back through its chunk's rows, its own
    /// (including a vertex without weights and one with a negative weight).
    #[test]
    fn frame_major_tables_keep_every_vertex_and_weight() {
        let (k, nv, chunk) = (3, 11, 2);
        // Joint lists as top_k gives them: heaviest first, zero-padded.
        let lists: [&[(u32, f32)]; 11] = [
            &[(2, 1.0)],
            &[(1, 0.6), (2, 0.4)],
            &[(2, 0.7), (1, 0.3)],
            &[(2, 1.0)],
            &[],
            &[(0, 0.5), (4, 0.3), (1, 0.2)],
            &[(2, 1.0)],
            &[(1, 1.2), (2, -0.2)],
            &[(4, 0.9), (0, 0.05), (1, 0.05)],
            &[(2, 0.5), (1, 0.5)],
            &[(3, 1.0)],
        ];
        let mut idx = vec![0u32; nv * k];
        let mut wts = vec![0f32; nv * k];
        for (v, l) in lists.iter().enumerate() {
            for (q, &(j, w)) in l.iter().enumerate() {
                idx[v * k + q] = j;
                wts[v * k + q] = w;
            }
        }
        let t = frame_major_tables(nv, k, &idx, &wts, chunk);
        let (order, heads) = t.index.split_at(nv);
        assert_eq!(heads.len(), t.chunks * (2 + k));
        let mut seen = vec![0; nv];
        for h in heads.chunks(2 + k) {
            let (first, end) = (h[0] as usize, h[1] as usize);
            assert!(first < end && end - first <= chunk, "{h:?}");
            for (at, &v) in order.iter().enumerate().take(end).skip(first) {
                let v = v as usize;
                seen[v] += 1;
                let mut got: Vec<(u32, f32)> = (0..k)
                    .filter(|&s| t.weights[at * k + s] != 0.0)
                    .map(|s| ((h[2 + s] - 1) / 3, t.weights[at * k + s]))
                    .collect();
                let mut want = lists[v].to_vec();
                got.sort_by_key(|e| e.0);
                want.sort_by_key(|e| e.0);
                assert_eq!(got, want, "vertex {v}");
            }
        }
        assert!(seen.iter().all(|&n| n == 1), "{seen:?}");
        // Sets {} ×1, {0,1,4} ×2, {1,2} ×4, {2} ×3, {3} ×1: 1 + 1 + 2 + 2 + 1 chunks of at most two.
        assert_eq!(t.chunks, 1 + 1 + 2 + 2 + 1);
        assert_eq!(t, frame_major_tables(nv, k, &idx, &wts, chunk), "deterministic");
    }

    #[test]
    fn shader_interfaces_match_rust_declarations() {
        for d in decls::ALL {
            crate::gpu::shaders::check(&d).unwrap();
        }
    }

    #[test]
    fn naga_cross_checks_every_module_without_texel_buffers() {
        for (name, _) in crate::gpu::shaders::SPIRV {
            let r = crate::gpu::shaders::reflect(name).unwrap();
            let texel = r.bindings.iter().any(|b| {
                b.kind != crate::gpu::shaders::BindingKind::Storage
                    && b.kind != crate::gpu::shaders::BindingKind::Uniform
            });
            let spec_sized = crate::gpu::shaders::spec_sized_arrays(crate::gpu::shaders::spirv(name).unwrap());
            assert_eq!(r.naga_checked, !texel && !spec_sized, "{name}");
        }
    }

    #[test]
    fn push_constant_structs_have_declared_sizes() {
        assert_eq!(std::mem::size_of::<Push2>() as u32, decls::SHAPE.push_constant_size);
        assert_eq!(std::mem::size_of::<Push2>() as u32, decls::REGRESS.push_constant_size);
        assert_eq!(std::mem::size_of::<FkPush>() as u32, decls::FK.push_constant_size);
        assert_eq!(std::mem::size_of::<SkinPush>() as u32, decls::SKIN.push_constant_size);
        assert_eq!(std::mem::size_of::<Push2>() as u32, decls::NORMALS.push_constant_size);
    }

    /// The faces each vertex's fans stand for, as (a, b) pairs.
    fn fan_faces(off: &[u32], fans: &[u32], v: usize) -> Vec<[u32; 2]> {
        let mut faces = Vec::new();
        let mut prev = None;
        for &e in &fans[off[v] as usize..off[v + 1] as usize] {
            let c = e & !FAN_START;
            if e & FAN_START == 0 {
                faces.push([prev.expect("a fan starts with FAN_START"), c]);
            }
            prev = Some(c);
        }
        faces
    }

    #[test]
    fn fans_stand_for_exactly_the_adjacent_faces() {
        // An octahedron (closed), plus a separate strip (boundary) and a bowtie
        // (two faces sharing only vertex 10: two fans there) and a face listed
        // twice (non-manifold edge 14-15).
        #[rustfmt::skip]
        let faces: Vec<u32> = vec![
            0, 2, 4,  2, 1, 4,  1, 3, 4,  3, 0, 4,  2, 0, 5,  1, 2, 5,  3, 1, 5,  0, 3, 5,
            6, 7, 8,  8, 7, 9,
            10, 11, 12,  10, 13, 14,
            14, 15, 16,  14, 15, 16,
        ];
        let nv = 17;
        let (ring_off, ring) = vertex_rings(nv, &faces);
        let (off, fans) = vertex_fans(nv, &faces).unwrap();
        let mut segments = 0;
        for v in 0..nv {
            let mut want: Vec<[u32; 2]> = ring[ring_off[v] as usize..ring_off[v + 1] as usize].to_vec();
            let mut got = fan_faces(&off, &fans, v);
            want.sort();
            got.sort();
            assert_eq!(got, want, "vertex {v}");
            segments += fans[off[v] as usize..off[v + 1] as usize]
                .iter()
                .filter(|&&e| e & FAN_START != 0)
                .count();
        }
        // Closed octahedron: one cycle per vertex (4 faces in 5 entries).
        for v in 0..6 {
            assert_eq!(off[v + 1] - off[v], 5, "vertex {v}");
        }
        assert_eq!(fans.len(), faces.len() + segments);
        // Vertex 10 has two one-face fans; 7 and 8 one two-face fan.
        assert_eq!(off[11] - off[10], 4);
        assert_eq!(off[8] - off[7], 3);
    }

    #[test]
    fn a_cone_apex_with_many_faces_is_one_fan() {
        // 20,000 faces around vertex 0 (where a search over the faces per chain
        // step would be quadratic): one cycle of n + 1 entries.
        let n = 20_000u32;
        let faces: Vec<u32> = (0..n).flat_map(|i| [0, 1 + i, 1 + (i + 1) % n]).collect();
        let (off, fans) = vertex_fans(n as usize + 1, &faces).unwrap();
        assert_eq!(off[1] - off[0], n + 1);
        let mut got = fan_faces(&off, &fans, 0);
        let (ring_off, ring) = vertex_rings(n as usize + 1, &faces);
        let mut want = ring[ring_off[0] as usize..ring_off[1] as usize].to_vec();
        got.sort();
        want.sort();
        assert_eq!(got, want);
    }

    #[test]
    fn a_wrong_declaration_is_caught() {
        // The output declared read-only: the shader writes it.
        const ALL_READONLY: &[crate::gpu::shaders::BindingDecl] =
            &[tex(0), tex(1), tex(2), tex(3), tex(4), tex(5), ro(6)];
        let mut d = decls::SKIN;
        d.bindings = ALL_READONLY;
        assert!(crate::gpu::shaders::check(&d).is_err());
        let mut d = decls::FK;
        d.push_constant_size = 8;
        assert!(crate::gpu::shaders::check(&d).is_err());
    }
}
