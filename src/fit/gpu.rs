//! The pose fit's data term on the device: glsl/fit_normals.comp.
//!
//! Everything that is fixed for a trial — the subject's influences, the
//! joint tree, the targets of every frame — is uploaded once; per iteration
//! only the frames' parameters go up and their 3×3 blocks of `[J r]ᵀ[J r]`
//! come back, which the CPU assembles into `JᵀJ`, `Jᵀr` and the cost in f64.

use super::solver::{DataNormals, FrameData};
use crate::gpu::shaders::{ro, rw, PassDecl};
use crate::gpu::{Buffer, ComputePipeline, Context, Timer};
use crate::solve::NormalEquations;
use crate::{Error, Result};
use ash::vk;
use gpu_allocator::MemoryLocation;

/// The interface of the pass, checked against the SPIR-V by a test.
pub const DECL: PassDecl = PassDecl {
    shader: "fit_normals.comp",
    bindings: &[ro(0), ro(1), ro(2), ro(3), ro(4), ro(5), ro(6), ro(7), rw(8), ro(9)],
    push_constant_size: 24,
    local_size_x: 64,
};

#[repr(C)]
#[derive(Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
struct Push {
    num_frames: u32,
    num_points: u32,
    num_groups: u32,
    num_blocks: u32,
    param_stride: u32,
    pairs_base: u32,
}

#[repr(C)]
#[derive(Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
struct JointGpu {
    rest: [f32; 4],
    parent: i32,
    group: i32,
    gmask: u32,
    pad: u32,
}

#[repr(C)]
#[derive(Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
struct PointGpu {
    w: f32,
    mask: u32,
}

/// Frames per dispatch: bounds the per-iteration buffers (≈11 KB of blocks
/// per frame for a 24-joint body).
const MAX_BATCH: usize = 4096;

/// The device evaluation of a [`FrameData`].
pub struct GpuNormals<'a> {
    ctx: &'a Context,
    data: &'a FrameData,
    pipe: ComputePipeline,
    blocks: Vec<(usize, usize)>,
    groups: usize,
    pairs_base: usize,
    num_joints: usize,
    /// Held for the descriptor set bound to them (read by the device only).
    _inputs: Vec<Buffer>,
    params: Buffer,
    frame_of: Buffer,
    out: Buffer,
    /// Milliseconds of device time per evaluation, when profiling.
    pub device_ms: Vec<f64>,
    /// Frames evaluated, summed over the evaluations `device_ms` timed.
    pub frames_timed: usize,
    /// Bound once: the per-iteration buffers are rewritten, never replaced.
    set: vk::DescriptorSet,
    timer: Option<Timer>,
}

impl<'a> GpuNormals<'a> {
    /// Uploads the trial. Fails when the body has more free joints than the
    /// pass's 32-bit group masks hold (30).
    pub fn new(ctx: &'a Context, data: &'a FrameData, profile: bool) -> Result<GpuNormals<'a>> {
        let nj = data.tree.len();
        let nf = data.cols.free.len();
        let groups = nf + 2;
        if groups > 32 {
            return Err(Error::Invalid(format!(
                "the device pose fit handles at most 30 free joints; this body has {nf} (use --cpu)"
            )));
        }
        let np = data.points.len();
        let l = data.points.iter().map(|p| p.len()).max().unwrap_or(1).max(1);
        let nc = 3 * groups;
        let mut blocks = Vec::new();
        for g1 in 0..groups {
            for g2 in g1..groups {
                blocks.push((g1, g2));
            }
        }
        let qb = blocks.len().div_ceil(64);
        // Points per chunk: as many as fit the device's shared memory.
        let limit = ctx.properties.limits.max_compute_shared_memory_size as usize / 4;
        // mat3 and vec3 in shared memory are laid out with vec4 columns.
        let fixed = nj * 30 + 64;
        let per_point = 5 * l + 12 * groups + 1;
        let ch = ((limit.saturating_sub(fixed)) / per_point).min(32);
        if ch == 0 {
            return Err(Error::Gpu(format!(
                "the device's {} bytes of shared memory are too few for the pose fit",
                limit * 4
            )));
        }
        let spec = [nj, l, ch, nc, qb, qb * 9, ch * l, ch * 3 * groups].map(|v| v as u32);
        let pipe = ComputePipeline::specialized(ctx, DECL, &spec)?;
        // Subject data.
        let group_of: Vec<i32> = (0..nj)
            .map(|j| data.cols.of_joint[j].map_or(-1, |c| (c / 3) as i32))
            .collect();
        let mut gmask = vec![0u32; nj];
        for (j, gm) in gmask.iter_mut().enumerate() {
            let mut a = data.tree.anc[j];
            while a != 0 {
                let k = a.trailing_zeros() as usize;
                a &= a - 1;
                if group_of[k] >= 0 {
                    *gm |= 1 << group_of[k];
                }
            }
        }
        let joints: Vec<JointGpu> = (0..nj)
            .map(|j| {
                let r = data.rest_joints[j];
                JointGpu {
                    rest: [r.x as f32, r.y as f32, r.z as f32, 0.0],
                    parent: data.tree.parents[j].map_or(-1, |p| p as i32),
                    group: group_of[j],
                    gmask: gmask[j],
                    pad: 0,
                }
            })
            .collect();
        let mut infl = vec![[0f32; 4]; np * l];
        let mut infl_j = vec![0u32; np * l];
        let mut points = Vec::with_capacity(np);
        for (p, pt) in data.points.iter().enumerate() {
            let mut mask = 1u32 | 1 << (groups - 1);
            for (i, inf) in pt.iter().enumerate() {
                infl[p * l + i] = [inf.x.x as f32, inf.x.y as f32, inf.x.z as f32, inf.w as f32];
                infl_j[p * l + i] = inf.joint as u32;
                if inf.w != 0.0 {
                    mask |= gmask[inf.joint];
                }
            }
            points.push(PointGpu {
                w: data.weights[p] as f32,
                mask,
            });
        }
        let mut targets = Vec::with_capacity(data.targets.len() * np);
        for fr in &data.targets {
            targets.extend(fr.iter().map(|t| [t.x as f32, t.y as f32, t.z as f32, 0.0]));
        }
        let blocks_u: Vec<u32> = blocks.iter().map(|&(a, b)| (a | b << 8) as u32).collect();
        // Per chunk and block, the chunk's points that touch the block.
        let chunks = np.div_ceil(ch);
        let mut offsets = Vec::with_capacity(chunks * blocks.len() + 1);
        let mut entries = Vec::new();
        let head = (chunks * blocks.len() + 1) as u32;
        for c in 0..chunks {
            for &(g1, g2) in &blocks {
                offsets.push(head + entries.len() as u32);
                for (pl, pt) in points[c * ch..(np).min((c + 1) * ch)].iter().enumerate() {
                    if (pt.mask >> g1) & (pt.mask >> g2) & 1 == 1 {
                        entries.push(pl as u32);
                    }
                }
            }
        }
        offsets.push(head + entries.len() as u32);
        offsets.extend(entries);
        // Per chunk, the (point, group) pairs a point touches.
        let pairs_base = offsets.len();
        let mut pairs = Vec::new();
        let phead = (pairs_base + chunks + 1) as u32;
        for c in 0..chunks {
            offsets.push(phead + pairs.len() as u32);
            for (pl, pt) in points[c * ch..np.min((c + 1) * ch)].iter().enumerate() {
                for g in 0..groups {
                    if (pt.mask >> g) & 1 == 1 {
                        pairs.push((pl | g << 8) as u32);
                    }
                }
            }
        }
        offsets.push(phead + pairs.len() as u32);
        offsets.extend(pairs);
        let bufs = vec![
            Buffer::from_slice(ctx, "fit_targets", &targets)?,
            Buffer::from_slice(ctx, "fit_influences", &infl)?,
            Buffer::from_slice(ctx, "fit_influence_joints", &infl_j)?,
            Buffer::from_slice(ctx, "fit_points", &points)?,
            Buffer::from_slice(ctx, "fit_joints", &joints)?,
            Buffer::from_slice(ctx, "fit_blocks", &blocks_u)?,
            Buffer::from_slice(ctx, "fit_block_points", &offsets)?,
        ];
        let batch = MAX_BATCH.min(data.targets.len().max(1));
        let up = vk::BufferUsageFlags::STORAGE_BUFFER;
        let params = Buffer::new(
            ctx,
            "fit_params",
            (batch * (3 * nj + 3) * 4) as u64,
            up,
            MemoryLocation::CpuToGpu,
        )?;
        let frame_of = Buffer::new(ctx, "fit_frames", (batch * 4) as u64, up, MemoryLocation::CpuToGpu)?;
        let out = Buffer::new(
            ctx,
            "fit_blocks_out",
            (batch * blocks.len() * 36) as u64,
            up,
            MemoryLocation::GpuToCpu,
        )?;
        let set = pipe.bind(&[
            &params, &frame_of, &bufs[0], &bufs[1], &bufs[2], &bufs[3], &bufs[4], &bufs[5], &out, &bufs[6],
        ])?;
        let timer = if profile { Some(Timer::new(ctx, 2)?) } else { None };
        Ok(GpuNormals {
            ctx,
            data,
            pipe,
            groups,
            pairs_base,
            num_joints: nj,
            _inputs: bufs,
            blocks,
            params,
            frame_of,
            out,
            device_ms: Vec::new(),
            frames_timed: 0,
            set,
            timer,
        })
    }

    fn run(&mut self, frames: &[usize], xs: &[Vec<f64>], out: &mut Vec<NormalEquations>) -> Result<()> {
        let nj = self.num_joints;
        let f = frames.len();
        let mut params = Vec::with_capacity(f * (3 * nj + 3));
        for x in xs {
            let (theta, t) = self.data.cols.unpack(x, &self.data.held);
            params.extend(theta.iter().flat_map(|v| [v.x as f32, v.y as f32, v.z as f32]));
            params.extend([t.x as f32, t.y as f32, t.z as f32]);
        }
        let idx: Vec<u32> = frames.iter().map(|&i| i as u32).collect();
        self.params.write(self.ctx, &params)?;
        self.frame_of.write(self.ctx, &idx)?;
        let push = Push {
            num_frames: f as u32,
            num_points: self.data.points.len() as u32,
            num_groups: self.groups as u32,
            num_blocks: self.blocks.len() as u32,
            param_stride: (3 * nj + 3) as u32,
            pairs_base: self.pairs_base as u32,
        };
        let set = self.set;
        let timer = &mut self.timer;
        let pipe = &self.pipe;
        let ctx = self.ctx;
        ctx.submit_and_wait(|cb| {
            if let Some(t) = timer.as_mut() {
                t.begin(cb);
            }
            pipe.dispatch(cb, set, &push, [f as u32, 1, 1]);
            if let Some(t) = timer.as_mut() {
                t.mark(cb, "fit_normals");
            }
        })?;
        if let Some(t) = &self.timer {
            self.device_ms.extend(t.results()?.into_iter().map(|(_, ms)| ms));
            self.frames_timed += f;
        }
        let nb = self.blocks.len();
        let raw: Vec<f32> = self.out.read(self.ctx, f * nb * 9)?;
        let n = self.data.cols.len();
        let g_r = self.groups - 1;
        for fi in 0..f {
            let mut ne = NormalEquations::zeros(n);
            for (bi, &(g1, g2)) in self.blocks.iter().enumerate() {
                let v = &raw[(fi * nb + bi) * 9..(fi * nb + bi + 1) * 9];
                if g1 == g_r {
                    ne.cost = v[0] as f64;
                } else if g2 == g_r {
                    for a in 0..3 {
                        ne.jtr[3 * g1 + a] = v[3 * a] as f64;
                    }
                } else {
                    for a in 0..3 {
                        for c in 0..3 {
                            let (i, j) = (3 * g1 + a, 3 * g2 + c);
                            ne.jtj[i * n + j] = v[3 * a + c] as f64;
                            ne.jtj[j * n + i] = v[3 * a + c] as f64;
                        }
                    }
                }
            }
            out.push(ne);
        }
        Ok(())
    }
}

impl Drop for GpuNormals<'_> {
    fn drop(&mut self) {
        self.pipe.free(&[self.set]);
    }
}

impl DataNormals for GpuNormals<'_> {
    fn n_params(&self) -> usize {
        self.data.cols.len()
    }

    fn evaluate(&mut self, frames: &[usize], xs: &[Vec<f64>]) -> Result<Vec<NormalEquations>> {
        let mut out = Vec::with_capacity(frames.len());
        let batch = (self.params.size as usize / (4 * (3 * self.num_joints + 3))).max(1);
        for (fs, xc) in frames.chunks(batch).zip(xs.chunks(batch)) {
            self.run(fs, xc, &mut out)?;
        }
        Ok(out)
    }
}

#[cfg(test)]
mod tests {
    #[test]
    fn shader_interface_matches_rust_declaration() {
        crate::gpu::shaders::check(&super::DECL).unwrap();
        assert_eq!(
            std::mem::size_of::<super::Push>() as u32,
            super::DECL.push_constant_size
        );
    }
}
