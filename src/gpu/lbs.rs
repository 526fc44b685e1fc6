//! Batched linear blend skinning on the device: the passes of glsl/lbs_*.comp.
//!
//! Per subject (once, cached): shape blend → joint regression.
//! Per batch of frames (one command buffer): FK → skinning (+ correctives) → normals.
//! The posed vertices stay in a device buffer that later passes bind directly.

use super::shaders::{ro, rw, PassDecl};
use super::{compute_barrier, Buffer, ComputePipeline, Context, Timer};
use crate::body::{BodyModel, PoseParams};
use crate::{Error, Result};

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
        push_constant_size: 12,
        local_size_x: 32,
    };
    /// glsl/lbs_skin.comp
    pub const SKIN: PassDecl = PassDecl {
        shader: "lbs_skin.comp",
        bindings: &[ro(0), ro(1), ro(2), ro(3), ro(4), ro(5), ro(6), rw(7)],
        push_constant_size: 24,
        local_size_x: 64,
    };
    /// glsl/lbs_normals.comp
    pub const NORMALS: PassDecl = PassDecl {
        shader: "lbs_normals.comp",
        bindings: &[ro(0), ro(1), ro(2), ro(3), rw(4)],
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
    /// Every pass of this module.
    pub const ALL: [PassDecl; 6] = [SHAPE, REGRESS, FK, SKIN, NORMALS, COPY];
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
}

#[repr(C)]
#[derive(Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
struct SkinPush {
    num_verts: u32,
    num_joints: u32,
    num_frames: u32,
    k: u32,
    num_feat: u32,
    frames_per_invocation: u32,
}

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
    pub frames_per_invocation: u32,
}

impl Default for SkinOptions {
    fn default() -> Self {
        SkinOptions {
            k: None,
            correctives: true,
            normals: true,
            frames_per_invocation: 16,
        }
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
    skin_idx: Buffer,
    skin_w: Buffer,
    posedirs: Buffer,
    faces: Buffer,
    adj_offsets: Buffer,
    adj_faces: Buffer,
    max_range: u64,
}

/// A subject's shaped template and rest joints, cached on the device.
pub struct Subject {
    /// v_shaped `[V*3]` f32.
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

/// Top-K influences per vertex: (indices, weights), each `[V*K]`.
pub fn top_k(model: &BodyModel, k: usize) -> (Vec<u32>, Vec<f32>) {
    let nj = model.num_joints;
    let mut idx = Vec::with_capacity(model.num_verts * k);
    let mut wts = Vec::with_capacity(model.num_verts * k);
    let exact = k >= model.max_influences();
    for row in model.weights.chunks(nj) {
        let mut order: Vec<usize> = (0..nj).filter(|&j| row[j] != 0.0).collect();
        // Largest weight first; ties by joint index so the choice is deterministic.
        order.sort_by(|&a, &b| row[b].abs().total_cmp(&row[a].abs()).then(a.cmp(&b)));
        order.truncate(k);
        let sum: f64 = order.iter().map(|&j| row[j]).sum();
        let scale = if exact || sum == 0.0 { 1.0 } else { 1.0 / sum };
        for q in 0..k {
            match order.get(q) {
                Some(&j) => {
                    idx.push(j as u32);
                    wts.push((row[j] * scale) as f32);
                }
                None => {
                    idx.push(0);
                    wts.push(0.0);
                }
            }
        }
    }
    (idx, wts)
}

/// Vertex → adjacent faces, as CSR (offsets `[V+1]`, faces).
pub fn vertex_faces(num_verts: usize, faces: &[u32]) -> (Vec<u32>, Vec<u32>) {
    let mut count = vec![0u32; num_verts + 1];
    for &i in faces {
        count[i as usize + 1] += 1;
    }
    for i in 0..num_verts {
        count[i + 1] += count[i];
    }
    let mut fill = count.clone();
    let mut adj = vec![0u32; faces.len()];
    for (t, tri) in faces.chunks_exact(3).enumerate() {
        for &i in tri {
            adj[fill[i as usize] as usize] = t as u32;
            fill[i as usize] += 1;
        }
    }
    (count, adj)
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
        let (idx, wts) = top_k(model, k);
        let (v, j) = (model.num_verts, model.num_joints);
        let p = 9 * (j - 1);
        let use_pd = opts.correctives && model.posedirs.is_some();
        // Files store posedirs [V,3,P]; the shader reads [V,P,3] so one vertex's
        // three coordinates for a feature are adjacent.
        let pd: Vec<f32> = match (&model.posedirs, use_pd) {
            (Some(pd), true) => {
                let mut out = vec![0f32; v * p * 3];
                for vi in 0..v {
                    for c in 0..3 {
                        for pi in 0..p {
                            out[(vi * p + pi) * 3 + c] = pd[(vi * 3 + c) * p + pi] as f32;
                        }
                    }
                }
                out
            }
            _ => vec![0f32; 4],
        };
        let (adj_off, adj) = vertex_faces(v, &model.faces);
        let parents: Vec<i32> = model
            .parents
            .iter()
            .map(|p| p.map_or(-1, |p| p as i32))
            .collect();
        Ok(Skinner {
            num_verts: v,
            num_joints: j,
            num_betas: model.num_betas,
            k,
            num_feat: if use_pd { p } else { 0 },
            shape_p: ComputePipeline::new(ctx, decls::SHAPE)?,
            regress_p: ComputePipeline::new(ctx, decls::REGRESS)?,
            fk_p: ComputePipeline::new(ctx, decls::FK)?,
            skin_p: ComputePipeline::new(ctx, decls::SKIN)?,
            normals_p: ComputePipeline::new(ctx, decls::NORMALS)?,
            template: Buffer::from_slice(ctx, "v_template", &f32s(&model.v_template))?,
            shapedirs: Buffer::from_slice(ctx, "shapedirs", &f32s(&model.shapedirs))?,
            j_regressor: Buffer::from_slice(ctx, "J_regressor", &f32s(&model.j_regressor))?,
            parents: Buffer::from_slice(ctx, "parents", &parents)?,
            skin_idx: Buffer::from_slice(ctx, "skin_idx", &idx)?,
            skin_w: Buffer::from_slice(ctx, "skin_w", &wts)?,
            posedirs: Buffer::from_slice(ctx, "posedirs", &pd)?,
            faces: Buffer::from_slice(ctx, "faces", &model.faces)?,
            adj_offsets: Buffer::from_slice(ctx, "adj_offsets", &adj_off)?,
            adj_faces: Buffer::from_slice(ctx, "adj_faces", &adj)?,
            max_range: ctx.properties.limits.max_storage_buffer_range as u64,
            opts,
        })
    }

    /// The largest batch whose vertex buffer fits one storage-buffer binding
    /// (128 MiB on lavapipe); longer sequences are posed in several batches.
    pub fn max_frames_per_batch(&self) -> usize {
        (self.max_range / (self.num_verts as u64 * 12)).max(1) as usize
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
        let v_shaped = Buffer::storage(ctx, "v_shaped", (self.num_verts * 12) as u64)?;
        let joints_rest = Buffer::storage(ctx, "joints_rest", (self.num_joints * 12) as u64)?;
        let s1 = self
            .shape_p
            .bind(&[&self.template, &self.shapedirs, &betas_buf, &v_shaped])?;
        let s2 = self
            .regress_p
            .bind(&[&self.j_regressor, &v_shaped, &joints_rest])?;
        let (v, j) = (self.num_verts as u32, self.num_joints as u32);
        let r = ctx.submit_and_wait(|cb| {
            self.shape_p.dispatch(
                cb,
                s1,
                &Push2 {
                    a: v,
                    b: self.num_betas as u32,
                },
                [self.shape_p.groups_for(3 * v), 1, 1],
            );
            compute_barrier(ctx, cb);
            self.regress_p
                .dispatch(cb, s2, &Push2 { a: v, b: j }, [j, 1, 1]);
        });
        self.shape_p.free(&[s1]);
        self.regress_p.free(&[s2]);
        r?;
        Ok(Subject {
            v_shaped,
            joints_rest,
        })
    }

    /// Poses a batch of frames of one subject: FK, skinning and (if enabled)
    /// normals, recorded into one command buffer and submitted once.
    pub fn pose(
        &self,
        ctx: &Context,
        subject: &Subject,
        params: &PoseParams,
        profile: bool,
    ) -> Result<PosedBatch> {
        let f = params.num_frames();
        if f == 0 {
            return Err(Error::Invalid("no frames to pose".into()));
        }
        if f > self.max_frames_per_batch() {
            return Err(Error::Invalid(format!(
                "{f} frames exceed one batch ({} on this device); split the sequence",
                self.max_frames_per_batch()
            )));
        }
        let (v, j) = (self.num_verts, self.num_joints);
        let mut poses = Vec::with_capacity(f * j * 3);
        for p in &params.poses {
            if p.len() != j {
                return Err(Error::Invalid(format!(
                    "a frame has {} joints, the model {j}",
                    p.len()
                )));
            }
            poses.extend(p.iter().flatten().map(|&x| x as f32));
        }
        let transl: Vec<f32> = params.transl.iter().flatten().map(|&x| x as f32).collect();
        let poses_b = Buffer::from_slice(ctx, "poses", &poses)?;
        let transl_b = Buffer::from_slice(ctx, "transl", &transl)?;
        let xf = Buffer::storage(ctx, "transforms", (f * j * 48) as u64)?;
        let feat = Buffer::storage(ctx, "pose_features", (f * self.num_feat.max(1) * 4) as u64)?;
        let joints = Buffer::storage(ctx, "joints", (f * j * 12) as u64)?;
        let verts = Buffer::new(
            ctx,
            "posed_vertices",
            (f * v * 12) as u64,
            ash::vk::BufferUsageFlags::STORAGE_BUFFER | ash::vk::BufferUsageFlags::VERTEX_BUFFER,
            gpu_allocator::MemoryLocation::GpuOnly,
        )?;
        let normals = if self.opts.normals {
            Some(Buffer::new(
                ctx,
                "posed_normals",
                (f * v * 12) as u64,
                ash::vk::BufferUsageFlags::STORAGE_BUFFER
                    | ash::vk::BufferUsageFlags::VERTEX_BUFFER,
                gpu_allocator::MemoryLocation::GpuOnly,
            )?)
        } else {
            None
        };
        let s_fk = self.fk_p.bind(&[
            &poses_b,
            &transl_b,
            &subject.joints_rest,
            &self.parents,
            &xf,
            &feat,
            &joints,
        ])?;
        let s_skin = self.skin_p.bind(&[
            &subject.v_shaped,
            &self.skin_idx,
            &self.skin_w,
            &xf,
            &transl_b,
            &self.posedirs,
            &feat,
            &verts,
        ])?;
        let s_n = match &normals {
            Some(n) => Some(self.normals_p.bind(&[
                &verts,
                &self.faces,
                &self.adj_offsets,
                &self.adj_faces,
                n,
            ])?),
            None => None,
        };
        let mut timer = Timer::new(ctx, 8)?;
        let fpi = self.opts.frames_per_invocation.max(1);
        let r = ctx.submit_and_wait(|cb| {
            if profile {
                timer.begin(cb);
            }
            let fkp = FkPush {
                num_frames: f as u32,
                num_joints: j as u32,
                write_feat: (self.num_feat > 0) as u32,
            };
            self.fk_p
                .dispatch(cb, s_fk, &fkp, [self.fk_p.groups_for(f as u32), 1, 1]);
            compute_barrier(ctx, cb);
            if profile {
                timer.mark(cb, "fk");
            }
            let sp = SkinPush {
                num_verts: v as u32,
                num_joints: j as u32,
                num_frames: f as u32,
                k: self.k as u32,
                num_feat: self.num_feat as u32,
                frames_per_invocation: fpi,
            };
            self.skin_p.dispatch(
                cb,
                s_skin,
                &sp,
                [
                    self.skin_p.groups_for(v as u32),
                    (f as u32).div_ceil(fpi),
                    1,
                ],
            );
            compute_barrier(ctx, cb);
            if profile {
                timer.mark(cb, "skin");
            }
            if let Some(s) = s_n {
                self.normals_p.dispatch(
                    cb,
                    s,
                    &Push2 {
                        a: v as u32,
                        b: f as u32,
                    },
                    [self.normals_p.groups_for(v as u32), f as u32, 1],
                );
                compute_barrier(ctx, cb);
                if profile {
                    timer.mark(cb, "normals");
                }
            }
        });
        self.fk_p.free(&[s_fk]);
        self.skin_p.free(&[s_skin]);
        if let Some(s) = s_n {
            self.normals_p.free(&[s]);
        }
        r?;
        Ok(PosedBatch {
            num_frames: f,
            verts,
            normals,
            joints,
            timings: if profile {
                timer.results()?
            } else {
                Vec::new()
            },
        })
    }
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

    #[test]
    fn shader_interfaces_match_rust_declarations() {
        for d in decls::ALL {
            super::super::shaders::check(&d).unwrap();
        }
    }

    #[test]
    fn push_constant_structs_have_declared_sizes() {
        assert_eq!(
            std::mem::size_of::<Push2>() as u32,
            decls::SHAPE.push_constant_size
        );
        assert_eq!(
            std::mem::size_of::<Push2>() as u32,
            decls::REGRESS.push_constant_size
        );
        assert_eq!(
            std::mem::size_of::<FkPush>() as u32,
            decls::FK.push_constant_size
        );
        assert_eq!(
            std::mem::size_of::<SkinPush>() as u32,
            decls::SKIN.push_constant_size
        );
        assert_eq!(
            std::mem::size_of::<Push2>() as u32,
            decls::NORMALS.push_constant_size
        );
    }

    #[test]
    fn a_wrong_declaration_is_caught() {
        const ALL_READONLY: &[super::super::shaders::BindingDecl] =
            &[ro(0), ro(1), ro(2), ro(3), ro(4), ro(5), ro(6), ro(7)];
        let mut d = decls::SKIN;
        d.bindings = ALL_READONLY;
        assert!(super::super::shaders::check(&d).is_err());
        let mut d = decls::FK;
        d.push_constant_size = 8;
        assert!(super::super::shaders::check(&d).is_err());
    }
}
