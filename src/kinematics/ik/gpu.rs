//! IK on the device: the batched trial solve.
//!
//! Per iteration, one submit evaluates every frame of a batch. First comes
//! glsl/skeleton_fk.comp with its Jacobian outputs: markers, joint centres,
//! and each axis's ground direction and derivative. Then glsl/ik_normals.comp
//! assembles the marker term's `JᵀJ`, `Jᵀr` and cost per frame. The CPU adds
//! the coordinate tasks, and [`LmState`] does the damped solve and step
//! control of each frame in f64, as [`super::solve_frame`] does.
//!
//! Warm starts are sequential, while a batch wants many frames at once. So a
//! trial is solved in chunks of consecutive frames. Every frame of a chunk
//! starts from the previous chunk's last solution, moved on at that
//! solution's velocity (the difference of the last two solutions, `k` frames
//! on for the chunk's `k`-th frame), and projected into the bounds. A frame
//! that lands off its predecessors' course is solved again from that course
//! (`JUMP_RAD`). Without a given start, the first frame of a trial is
//! solved cold on the CPU, from [`super::solve_cold`]'s several starts.
//!
//! The device works in f32, whose spacing at a rink's 100 m is 8 µm, coarser
//! than the residuals it must resolve. So each frame is evaluated about its
//! own root: root translations that act linearly along fixed ground
//! directions (a FreeJoint's, or a CustomJoint's `pelvis_tx/ty/tz`) go to the
//! device as 0, and the ground displacement they make is taken off the
//! targets in f64 instead. Every position the device handles is then within
//! a body's size of its origin.
//!
//! The device's cost carries about 1e-6 relative rounding,
//! so the step and cost tolerances are floored ([`device_settings`]). Every
//! reported figure is computed in f64 at the solution: objective, residuals,
//! marker errors and model markers.

use super::{solve_cold, FrameErrors, FrameSolution, IkModel, IkTasks, TrialSolution};
use crate::formats::trc::Trc;
use crate::gpu::shaders::{ro, rw, tex, PassDecl};
use crate::gpu::{compute_barrier, Bind, Buffer, ComputePipeline, Context, TexelView, Timer};
use crate::skeleton::fk::AxisKind;
use crate::skeleton::fk_gpu::{FkBatch, SkeletonFk};
use crate::solve::{LmSettings, LmState, NormalEquations, Status};
use crate::{Error, Result};
use ash::vk;
use gpu_allocator::MemoryLocation;

/// The interface of the normals pass, checked against the SPIR-V by a test.
pub const DECL: PassDecl = PassDecl {
    shader: "ik_normals.comp",
    bindings: &[tex(0), ro(1), ro(2), ro(3), ro(4), rw(5)],
    push_constant_size: 16,
    local_size_x: 8,
};

#[repr(C)]
#[derive(Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
struct Push {
    num_frames: u32,
    tasks_base: u32,
    groups_base: u32,
    terms_base: u32,
}

/// Parameters the pass holds: its output per frame is the packed upper
/// triangle of `[J r]ᵀ[J r]`, ~2 MB a frame at this size.
const MAX_COLUMNS: usize = 1024;

/// Frames per chunk when the caller does not say: enough frames per submit
/// to amortise it, few enough that the extrapolated starts stay close. On the
/// Rajagopal walking trial (100 Hz), on lavapipe, with tolerance floors of
/// 1e-7 / 1e-6 (tighter than [`device_settings`] now uses): 8 frames ran 724
/// frames/s with 6.7 evaluations per frame; 16 ran 711 (7.2); 32 ran 1,288
/// (7.7); 64 ran 1,305 (9.0).
pub const DEFAULT_CHUNK: usize = 32;

/// The parameter column that coordinate `c` feeds: its own, or, for a
/// coupled coordinate, that of the free coordinate at the start of its
/// coupler chain. None for a locked coordinate or a chain that ends at one.
fn column_of(ik: &IkModel, mut c: usize) -> Option<usize> {
    for _ in 0..=ik.prog.couplers.len() {
        match ik.prog.couplers.iter().find(|cp| cp.dependent == c) {
            Some(cp) => c = cp.independent,
            None => return ik.free.iter().position(|&f| f == c),
        }
    }
    None
}

/// `slope` when `f(x) = slope · x + intercept`.
fn linear_slope(f: &crate::skeleton::functions::Function) -> Option<f64> {
    use crate::skeleton::functions::Function;
    match f {
        Function::Linear { slope, .. } => Some(*slope),
        Function::Polynomial(c) if c.len() == 2 => Some(c[0]),
        Function::Multiplier { scale, inner } => linear_slope(inner).map(|s| s * scale),
        _ => None,
    }
}

/// The root translations the device evaluates at 0 (module documentation):
/// (coordinate, ground displacement per unit of it). A coordinate qualifies
/// when it is a free parameter that drives exactly one axis, a translation of
/// a joint on ground, through a linear function, and no coupler reads it.
/// Only a model with a single joint on ground qualifies, so that every body
/// moves with the shift (markers fixed on ground do not: [`DeviceIk`] leaves
/// their targets alone).
fn root_shifts(ik: &IkModel) -> Vec<(usize, [f64; 3])> {
    let prog = &ik.prog;
    if prog.joints.iter().filter(|op| op.parent_body == 0).count() != 1 {
        return Vec::new();
    }
    let uses = |c: usize| {
        prog.joints
            .iter()
            .flat_map(|op| &op.axes)
            .filter(|ax| ax.coordinate == Some(c))
            .count()
            + prog.couplers.iter().filter(|cp| cp.independent == c).count()
    };
    let mut out = Vec::new();
    for op in prog.joints.iter().filter(|op| op.parent_body == 0) {
        for ax in op.axes.iter().filter(|ax| ax.kind == AxisKind::Translation) {
            let Some(c) = ax.coordinate else { continue };
            let Some(slope) = linear_slope(&ax.function) else {
                continue;
            };
            if !ik.free.contains(&c) || uses(c) != 1 {
                continue;
            }
            let r = &op.parent_offset.r;
            let g = [0, 1, 2].map(|i| slope * (r[i][0] * ax.axis[0] + r[i][1] * ax.axis[1] + r[i][2] * ax.axis[2]));
            out.push((c, g));
        }
    }
    out
}

/// The tolerances a device solve stops at: the caller's, floored where f32
/// rounding of the cost (about 1e-6 relative) would make them unreachable or
/// a waste of evaluations. Measured on the Rajagopal walking trial, chunks of
/// 32: floors of 1e-7 (step) and 1e-6 (relative cost) take 7.7 evaluations
/// per frame and end within 0.041° of the f64 CPU solution; 1e-6 and 1e-5
/// take 5.8 and end within 0.061°; 1e-7 and 1e-7 take 14.3 for 0.030°. The
/// remaining difference sits in the coordinates the markers barely constrain
/// (elbow_flex_r there), where f32 rounding decides it whatever the
/// tolerance.
pub fn device_settings(s: &LmSettings) -> LmSettings {
    LmSettings {
        step_tolerance: s.step_tolerance.max(1e-6),
        cost_tolerance: s.cost_tolerance.max(1e-5),
        max_step: s.max_step.min(super::WARM_MAX_STEP),
        ..s.clone()
    }
}

/// A model and task set resident on the device: the Jacobian-writing FK
/// pass, the normals pass, and the task table that ties them together.
pub struct DeviceIk<'a> {
    ctx: &'a Context,
    fk: SkeletonFk,
    pipe: ComputePipeline,
    table_view: TexelView,
    /// Held for the view above (declared after it: fields drop in order).
    _table: Buffer,
    /// (i, j) of each output entry, i ≤ j, over the parameters and the residual column.
    pair_list: Vec<(usize, usize)>,
    n_tasks: usize,
    n_params: usize,
    /// What the pass was built for: each marker task's (model marker,
    /// weight), the free coordinates, and the model's kinematics.
    built_for: (Vec<(usize, f64)>, Vec<usize>),
    prog: crate::skeleton::KinematicProgram,
    tasks_base: u32,
    groups_base: u32,
    terms_base: u32,
    sqrt_w: Vec<f64>,
    shifts: Vec<(usize, [f64; 3])>,
    /// Per marker task: on a body that moves with the shifts (not ground).
    moves: Vec<bool>,
    stats: std::cell::Cell<DeviceStats>,
    profile: bool,
}

/// What the device did so far ([`DeviceIk::stats`]).
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize)]
pub struct DeviceStats {
    /// Evaluations (submits).
    pub evaluations: usize,
    /// Frames evaluated, summed over the evaluations.
    pub frames: usize,
    /// Device milliseconds by timestamps (FK + normals), when profiling.
    pub device_ms: f64,
}

/// Buffers for up to a fixed number of frames per evaluation.
pub struct DeviceBatch<'b> {
    fk: FkBatch<'b>,
    targets: Buffer,
    /// The normals pass accumulates into `out` (`+=`), so it lives in device
    /// memory: on a discrete GPU each `+=` on host-visible memory would be a
    /// read across the bus. One copy per evaluation brings it to `readback`.
    out: Buffer,
    readback: Buffer,
    set: vk::DescriptorSet,
    pipe: &'b ComputePipeline,
    capacity: usize,
    timer: Option<Timer>,
}

impl Drop for DeviceBatch<'_> {
    fn drop(&mut self) {
        self.pipe.free(&[self.set]);
    }
}

impl<'a> DeviceIk<'a> {
    /// Uploads `ik`'s program and the marker tasks of `tasks`. The task set
    /// is fixed here; the coordinate tasks (and their per-frame values) are
    /// added on the CPU per evaluation.
    pub fn new(ctx: &'a Context, ik: &IkModel, tasks: &IkTasks, profile: bool) -> Result<DeviceIk<'a>> {
        let prog = &ik.prog;
        let fk = SkeletonFk::with_jacobian(ctx, prog)?;
        let np = ik.free.len();
        let nt = tasks.markers.len();
        if let Some(t) = tasks
            .markers
            .iter()
            .find(|t| t.model_marker >= prog.markers.len() || !(t.weight >= 0.0 && t.weight.is_finite()))
        {
            return Err(Error::Invalid(format!(
                "marker task '{}': marker {} of {} with weight {}; expected a model marker and a finite weight ≥ 0",
                t.name,
                t.model_marker,
                prog.markers.len(),
                t.weight
            )));
        }
        if nt == 0 {
            return Err(Error::Invalid(
                "the device IK needs at least one marker task; use the CPU path".into(),
            ));
        }
        if np + 1 > MAX_COLUMNS {
            return Err(Error::Invalid(format!(
                "{np} IK parameters; the device pass holds at most {}",
                MAX_COLUMNS - 1
            )));
        }
        // Per body that carries marker tasks: its tasks, and its (column,
        // terms) groups from walking the body up to ground.
        let mut bodies: Vec<usize> = tasks.markers.iter().map(|t| prog.markers[t.model_marker].0).collect();
        bodies.sort_unstable();
        bodies.dedup();
        let mut heads: Vec<[u32; 4]> = Vec::with_capacity(bodies.len());
        let mut slots: Vec<[u32; 4]> = Vec::with_capacity(nt);
        let mut groups: Vec<[u32; 4]> = Vec::new();
        let mut terms: Vec<[u32; 4]> = Vec::new();
        let mut max_groups = 1;
        for &body in &bodies {
            let first_slot = slots.len();
            for (t, task) in tasks.markers.iter().enumerate() {
                if prog.markers[task.model_marker].0 == body {
                    slots.push([t as u32, fk.marker_slot(task.model_marker) as u32, 0, 0]);
                }
            }
            let mut by_column: Vec<(usize, Vec<[u32; 4]>)> = Vec::new();
            let mut b = body;
            let mut guard = 0;
            while let Some(oi) = prog.body_op[b] {
                let op = &prog.joints[oi];
                for (slot, &ai) in fk.axis_slots()[oi].iter().enumerate() {
                    let ax = &op.axes[ai];
                    let Some(col) = ax.coordinate.and_then(|c| column_of(ik, c)) else {
                        continue;
                    };
                    let term = [
                        op.joint as u32,
                        (oi * 6 + slot) as u32,
                        (ax.kind == AxisKind::Translation) as u32,
                        0,
                    ];
                    match by_column.iter_mut().find(|(c, _)| *c == col) {
                        Some((_, v)) => v.push(term),
                        None => by_column.push((col, vec![term])),
                    }
                }
                b = op.parent_body;
                guard += 1;
                if guard > prog.joints.len() {
                    return Err(Error::Invalid("the model's joint tree has a cycle".into()));
                }
            }
            by_column.sort_by_key(|(c, _)| *c);
            let (n_slots, n_groups) = (slots.len() - first_slot, by_column.len());
            if n_slots > 0xFFFF || n_groups > 0xFFFF {
                return Err(Error::Invalid(format!(
                    "body {body} carries {n_slots} marker tasks and {n_groups} parameters; the device pass holds 65535"
                )));
            }
            max_groups = max_groups.max(n_groups);
            let centre = prog.body_op[body].map_or(u32::MAX, |oi| prog.joints[oi].joint as u32);
            heads.push([
                first_slot as u32,
                (n_slots | n_groups << 16) as u32,
                groups.len() as u32,
                centre,
            ]);
            for (col, ts) in by_column {
                groups.push([col as u32, terms.len() as u32, ts.len() as u32, 0]);
                terms.extend(ts);
            }
        }
        let tasks_base = heads.len() as u32;
        let groups_base = tasks_base + slots.len() as u32;
        let terms_base = groups_base + groups.len() as u32;
        let n_bodies = heads.len();
        let mut table = heads;
        table.extend(slots);
        table.extend(groups);
        table.extend(terms);
        let nc = np + 1;
        let mut pair_list = Vec::with_capacity(nc * (nc + 1) / 2);
        for i in 0..nc {
            for j in i..nc {
                pair_list.push((i, j));
            }
        }
        let ne = pair_list.len();
        let spec = [
            nt,
            np,
            fk.num_marker_slots(),
            fk.num_joints().max(1),
            n_bodies,
            max_groups,
            ne,
        ]
        .map(|v| v as u32);
        let texels = ctx.properties.limits.max_texel_buffer_elements as usize;
        if table.len() > texels {
            return Err(Error::Gpu(format!(
                "the IK task table ({} entries) exceeds the device's texel buffers ({texels} elements)",
                table.len()
            )));
        }
        let pipe = ComputePipeline::specialized(ctx, DECL, &spec)?;
        let table_buf = Buffer::from_slice(ctx, "ik_table", &table)?;
        let table_view = TexelView::new(ctx, &table_buf, vk::Format::R32G32B32A32_UINT)?;
        Ok(DeviceIk {
            ctx,
            fk,
            pipe,
            table_view,
            _table: table_buf,
            pair_list,
            n_tasks: nt,
            n_params: np,
            built_for: (
                tasks.markers.iter().map(|t| (t.model_marker, t.weight)).collect(),
                ik.free.clone(),
            ),
            prog: ik.prog.clone(),
            tasks_base,
            groups_base,
            terms_base,
            sqrt_w: tasks.markers.iter().map(|t| t.weight.max(0.0).sqrt()).collect(),
            shifts: root_shifts(ik),
            moves: tasks
                .markers
                .iter()
                .map(|t| prog.markers[t.model_marker].0 != 0)
                .collect(),
            stats: Default::default(),
            profile,
        })
    }

    /// Whether this device IK was built for `ik` and the marker tasks of
    /// `tasks` (coordinate tasks are added per evaluation, so they may differ).
    pub fn serves(&self, ik: &IkModel, tasks: &IkTasks) -> bool {
        let asked: Vec<(usize, f64)> = tasks.markers.iter().map(|t| (t.model_marker, t.weight)).collect();
        asked == self.built_for.0 && ik.free == self.built_for.1 && ik.prog == self.prog
    }

    /// Evaluations, frames and device time so far.
    pub fn stats(&self) -> DeviceStats {
        self.stats.get()
    }

    /// Buffers for evaluations of up to `frames` frames at once.
    pub fn batch(&self, frames: usize) -> Result<DeviceBatch<'_>> {
        let ctx = self.ctx;
        let range = ctx.properties.limits.max_storage_buffer_range as usize;
        let per_frame = (self.pair_list.len() * 4).max(self.n_tasks * 16);
        if frames.saturating_mul(per_frame) > range {
            return Err(Error::Invalid(format!(
                "{frames} frames of IK normal equations ({per_frame} bytes each) exceed the device's storage \
                 buffers ({range} bytes); use a smaller chunk (at most {})",
                (range / per_frame).max(1)
            )));
        }
        let fk = self.fk.batch(ctx, frames)?;
        let up = vk::BufferUsageFlags::STORAGE_BUFFER;
        let targets = Buffer::new(
            ctx,
            "ik_targets",
            (frames * self.n_tasks * 16) as u64,
            up,
            MemoryLocation::CpuToGpu,
        )?;
        let out_bytes = (frames * self.pair_list.len() * 4) as u64;
        let out = Buffer::new(ctx, "ik_normals", out_bytes, up, MemoryLocation::GpuOnly)?;
        let readback = Buffer::new(
            ctx,
            "ik_normals_readback",
            out_bytes,
            vk::BufferUsageFlags::empty(),
            MemoryLocation::GpuToCpu,
        )?;
        let set = self.pipe.bind_items(&[
            Bind::Texel(&self.table_view),
            Bind::Whole(&fk.markers),
            Bind::Whole(&fk.centres),
            Bind::Whole(&fk.axes),
            Bind::Whole(&targets),
            Bind::Whole(&out),
        ])?;
        let timer = if self.profile { Some(Timer::new(ctx, 3)?) } else { None };
        Ok(DeviceBatch {
            fk,
            targets,
            out,
            readback,
            set,
            pipe: &self.pipe,
            capacity: frames,
            timer,
        })
    }

    /// The marker term's normal equations (`JᵀJ`, `Jᵀr`, weighted cost) at
    /// full coordinate vectors `qs`, one per frame, against `targets` (per
    /// frame and marker task, m; a non-finite target drops that task).
    pub fn evaluate(
        &self,
        batch: &mut DeviceBatch,
        qs: &[Vec<f64>],
        targets: &[&[[f64; 3]]],
    ) -> Result<Vec<NormalEquations>> {
        let n = qs.len();
        if n == 0 || n > batch.capacity || targets.len() != n {
            return Err(Error::Invalid(format!(
                "{n} frames and {} target sets for a device IK batch of {}",
                targets.len(),
                batch.capacity
            )));
        }
        let mut tg = Vec::with_capacity(n * self.n_tasks);
        let mut local = Vec::with_capacity(n);
        for (t, q) in targets.iter().zip(qs) {
            if q.len() != self.fk.num_coordinates() {
                return Err(Error::Invalid(format!(
                    "{} coordinate values given; the model has {}",
                    q.len(),
                    self.fk.num_coordinates()
                )));
            }
            let mut ql = q.clone();
            let mut o = [0.0f64; 3];
            for &(c, g) in &self.shifts {
                for k in 0..3 {
                    o[k] += g[k] * q[c];
                }
                ql[c] = 0.0;
            }
            local.push(ql);
            if t.len() != self.n_tasks {
                return Err(Error::Invalid(format!(
                    "{} marker targets for {} marker tasks",
                    t.len(),
                    self.n_tasks
                )));
            }
            for ((p, &sw), &moves) in t.iter().zip(&self.sqrt_w).zip(&self.moves) {
                let o = if moves { o } else { [0.0; 3] };
                tg.push(if p.iter().all(|v| v.is_finite()) {
                    [
                        (p[0] - o[0]) as f32,
                        (p[1] - o[1]) as f32,
                        (p[2] - o[2]) as f32,
                        sw as f32,
                    ]
                } else {
                    [0.0; 4]
                });
            }
        }
        batch.fk.set_frames(n)?;
        batch.fk.write_coordinates(self.ctx, &local)?;
        batch.targets.write(self.ctx, &tg)?;
        let push = Push {
            num_frames: n as u32,
            tasks_base: self.tasks_base,
            groups_base: self.groups_base,
            terms_base: self.terms_base,
        };
        let (fk, pipe, set) = (&self.fk, &self.pipe, batch.set);
        let ctx = self.ctx;
        let fkb = &batch.fk;
        let timer = &mut batch.timer;
        let (out, readback) = (&batch.out, &batch.readback);
        let nbytes = (n * self.pair_list.len() * 4) as u64;
        ctx.submit_and_wait(|cb| {
            if let Some(t) = timer.as_mut() {
                t.begin(cb);
            }
            fk.record(cb, fkb);
            if let Some(t) = timer.as_mut() {
                t.mark(cb, "skeleton_fk");
            }
            compute_barrier(ctx, cb);
            pipe.dispatch(cb, set, &push, [pipe.groups_for(n as u32), 1, 1]);
            if let Some(t) = timer.as_mut() {
                t.mark(cb, "ik_normals");
            }
            compute_barrier(ctx, cb);
            unsafe {
                ctx.device
                    .cmd_copy_buffer(cb, out.raw, readback.raw, &[vk::BufferCopy::default().size(nbytes)]);
            }
        })?;
        let mut st = self.stats.get();
        st.evaluations += 1;
        st.frames += n;
        if let Some(t) = &batch.timer {
            st.device_ms += t.results()?.iter().map(|(_, ms)| ms).sum::<f64>();
        }
        self.stats.set(st);
        let ne = self.pair_list.len();
        let raw: Vec<f32> = batch.readback.read(self.ctx, n * ne)?;
        let np = self.n_params;
        let mut out = Vec::with_capacity(n);
        for fr in raw.chunks_exact(ne) {
            let mut eq = NormalEquations::zeros(np);
            for (&(i, j), &v) in self.pair_list.iter().zip(fr) {
                let v = v as f64;
                if j == np {
                    if i == np {
                        eq.cost = v;
                    } else {
                        eq.jtr[i] = v;
                    }
                } else {
                    eq.jtj[i * np + j] = v;
                    eq.jtj[j * np + i] = v;
                }
            }
            out.push(eq);
        }
        Ok(out)
    }
}

/// Adds the coordinate tasks to a frame's marker-term equations at `x`.
fn add_coordinate_tasks(eq: &mut NormalEquations, tasks: &IkTasks, x: &[f64]) {
    let n = eq.n;
    for t in &tasks.coordinates {
        let r = x[t.parameter] - t.value;
        eq.jtj[t.parameter * n + t.parameter] += t.weight;
        eq.jtr[t.parameter] += t.weight * r;
        eq.cost += t.weight * r * r;
    }
}

/// A jump off the course of the frames before (a frame's solution against
/// its predecessor moved on at its velocity) that the sequential warm start
/// would not make: 5° in any rotation or 2 cm in any translation. The course,
/// not the predecessor itself, because a skater covers 5 cm a frame at 240 Hz.
/// Extrapolated starts can land a frame in another local minimum than its
/// neighbours (observed on a synthetic trial: an arm rotation 34° off with a
/// 5 % higher objective); such a frame is solved again from that course,
/// close to where the CPU path's warm start would begin it.
const JUMP_RAD: f64 = 5.0 * std::f64::consts::PI / 180.0;
const JUMP_M: f64 = 0.02;

/// One frame's solve in a batch: where it ended, proposals made, status and
/// the device's cost there.
#[derive(Debug, Clone)]
struct Solved {
    x: Vec<f64>,
    iterations: usize,
    status: Status,
    cost: f64,
}

/// Runs Levenberg–Marquardt for every frame of `starts` in lock step, one
/// device evaluation of all frames still running per step.
fn lm_batch(
    dev: &DeviceIk,
    batch: &mut DeviceBatch,
    ik: &IkModel,
    starts: Vec<Vec<f64>>,
    targets: &[&[[f64; 3]]],
    now: &[&IkTasks],
    settings: &LmSettings,
) -> Result<Vec<Solved>> {
    let n = starts.len();
    let mut cand: Vec<Option<Vec<f64>>> = starts
        .into_iter()
        .map(|mut x| {
            ik.bounds.project(&mut x);
            Some(x)
        })
        .collect();
    let mut state: Vec<Option<LmState>> = vec![None; n];
    let mut eqs: Vec<Option<NormalEquations>> = vec![None; n];
    loop {
        let active: Vec<usize> = (0..n).filter(|&i| cand[i].is_some()).collect();
        if active.is_empty() {
            break;
        }
        for part in active.chunks(batch.capacity) {
            let qs: Vec<Vec<f64>> = part
                .iter()
                .map(|&i| ik.coordinates(cand[i].as_ref().unwrap()))
                .collect();
            let tg: Vec<&[[f64; 3]]> = part.iter().map(|&i| targets[i]).collect();
            let got = dev.evaluate(batch, &qs, &tg)?;
            for (&i, mut eq) in part.iter().zip(got) {
                let x = cand[i].take().unwrap();
                add_coordinate_tasks(&mut eq, now[i], &x);
                match &mut state[i] {
                    None => {
                        state[i] = Some(LmState::new(x, eq.cost, &ik.bounds, settings));
                        eqs[i] = Some(eq);
                    }
                    Some(st) => {
                        if st.update(x, eq.cost) {
                            eqs[i] = Some(eq);
                        }
                    }
                }
                if let (Some(st), Some(eq)) = (state[i].as_mut(), eqs[i].as_ref()) {
                    cand[i] = st.propose(eq, &ik.bounds);
                }
            }
        }
    }
    Ok(state
        .into_iter()
        .flatten()
        .map(|st| Solved {
            x: st.x,
            iterations: st.iterations,
            status: st.status,
            cost: st.cost,
        })
        .collect())
}

/// Whether `b` is a jump from `a` ([`JUMP_RAD`], [`JUMP_M`]).
fn jumped(ik: &IkModel, a: &[f64], b: &[f64]) -> bool {
    ik.free.iter().enumerate().any(|(p, &c)| {
        let lim = match ik.model.coordinates[c].motion_type {
            crate::skeleton::model::MotionType::Translational => JUMP_M,
            _ => JUMP_RAD,
        };
        (a[p] - b[p]).abs() > lim
    })
}

/// Solves frames `frames` of `trc` as [`super::solve_trial`] does, with the
/// normal equations of each chunk of `chunk` frames evaluated on the device
/// in one submit per iteration (module documentation).
#[allow(clippy::too_many_arguments)]
pub fn solve_trial_device(
    dev: &DeviceIk,
    ik: &IkModel,
    tasks: &IkTasks,
    trc: &Trc,
    frames: &[usize],
    start: Option<&[f64]>,
    settings: &LmSettings,
    chunk: usize,
) -> Result<TrialSolution> {
    let to_m = super::trial_metres(trc, frames)?;
    if !dev.serves(ik, tasks) {
        return Err(Error::Invalid(
            "the device IK was built for another model or task set".into(),
        ));
    }
    let chunk = chunk.max(1);
    let cols = tasks.trc_columns(trc);
    let ds = device_settings(settings);
    if frames.is_empty() {
        return finish(ik, tasks, trc, frames, Vec::new(), &cols, to_m);
    }
    let seq = Sequence {
        dev,
        ik,
        tasks,
        trc,
        cols: &cols,
        to_m,
        settings: &ds,
        chunk,
    };
    let mut batch = dev.batch(chunk.min(frames.len()))?;
    let solved = match start {
        // Forward from the given start, the first frame included.
        Some(q) => seq.run(&mut batch, frames, Vec::new(), Some(ik.parameters(q)))?,
        None => {
            // Cold at the anchor, then forward to the end and backward to the
            // first frame ([`super::solve_trial`]).
            let a = super::anchor_frame(tasks, trc, &cols, frames);
            let targets = tasks.targets(trc, &cols, frames[a], to_m);
            let (rep, _, _) = solve_cold(ik, &tasks.at_time(trc.times[frames[a]]), &targets, settings)?;
            let anchor = vec![(rep.x, rep.iterations, rep.status)];
            let forward = seq.run(&mut batch, &frames[a + 1..], anchor.clone(), None)?;
            let earlier: Vec<usize> = frames[..a].iter().rev().copied().collect();
            let backward = seq.run(&mut batch, &earlier, anchor, None)?;
            backward.into_iter().skip(1).rev().chain(forward).collect()
        }
    };
    finish(ik, tasks, trc, frames, solved, &cols, to_m)
}

/// What a run of frames in one direction needs (one trial's solve).
struct Sequence<'a> {
    dev: &'a DeviceIk<'a>,
    ik: &'a IkModel,
    tasks: &'a IkTasks,
    trc: &'a Trc,
    cols: &'a [usize],
    to_m: f64,
    settings: &'a LmSettings,
    chunk: usize,
}

impl Sequence<'_> {
    /// Solves `frames` in the order given, each chunk's starts moved on from
    /// the solutions before it: `solved` (extended and returned), else `start`,
    /// else the default pose.
    fn run(
        &self,
        batch: &mut DeviceBatch,
        frames: &[usize],
        mut solved: Vec<(Vec<f64>, usize, Status)>,
        start: Option<Vec<f64>>,
    ) -> Result<Vec<(Vec<f64>, usize, Status)>> {
        let (dev, ik, tasks, trc) = (self.dev, self.ik, self.tasks, self.trc);
        for part in frames.chunks(self.chunk) {
            let targets: Vec<Vec<[f64; 3]>> = part
                .iter()
                .map(|&f| tasks.targets(trc, self.cols, f, self.to_m))
                .collect();
            let tg: Vec<&[[f64; 3]]> = targets.iter().map(|t| t.as_slice()).collect();
            let now_owned: Vec<_> = part.iter().map(|&f| tasks.at_time(trc.times[f])).collect();
            let now: Vec<&IkTasks> = now_owned.iter().map(|c| c.as_ref()).collect();
            // Starts: the last solution moved on at its velocity.
            let before = match solved.last() {
                Some(s) => s.0.clone(),
                None => start
                    .clone()
                    .unwrap_or_else(|| ik.parameters(&ik.model.default_coordinates())),
            };
            let velocity: Option<Vec<f64>> = (solved.len() >= 2).then(|| {
                let (a, b) = (&solved[solved.len() - 1].0, &solved[solved.len() - 2].0);
                a.iter().zip(b).map(|(a, b)| a - b).collect()
            });
            // Frame 0's start is its course exactly (`2a − b`, as `course` below
            // computes it), so that it is not solved from the same point twice.
            let before2 = solved.len().checked_sub(2).map(|k| solved[k].0.clone());
            let starts: Vec<Vec<f64>> = (0..part.len())
                .map(|i| match (&velocity, &before2) {
                    (Some(_), Some(b2)) if i == 0 => before.iter().zip(b2).map(|(a, b)| 2.0 * a - b).collect(),
                    (Some(v), _) => before.iter().zip(v).map(|(a, vp)| a + (i + 1) as f64 * vp).collect(),
                    _ => before.clone(),
                })
                .collect();
            let first_start = starts[0].clone();
            let mut sol = lm_batch(dev, batch, ik, starts, &tg, &now, self.settings)?;
            // Frames that jumped away from their predecessors' course are solved
            // again from it (the predecessor moved on at its velocity), until no
            // frame's predecessors changed since its last such try.
            let mut tried_from: Vec<Option<Vec<f64>>> = vec![None; part.len()];
            tried_from[0] = Some(first_start);
            loop {
                // The course frame i would follow: x_{i−1} + (x_{i−1} − x_{i−2}).
                let course = |i: usize, sol: &[Solved]| -> Vec<f64> {
                    let p1 = if i == 0 { &before } else { &sol[i - 1].x };
                    let p2 = match i {
                        0 => before2.as_ref(),
                        1 => Some(&before),
                        _ => Some(&sol[i - 2].x),
                    };
                    match p2 {
                        Some(p2) => p1.iter().zip(p2).map(|(a, b)| 2.0 * a - b).collect(),
                        None => p1.clone(),
                    }
                };
                let redo: Vec<usize> = (0..part.len())
                    .filter(|&i| {
                        let c = course(i, &sol);
                        jumped(ik, &c, &sol[i].x) && tried_from[i].as_ref() != Some(&c)
                    })
                    .collect();
                if redo.is_empty() {
                    break;
                }
                let starts: Vec<Vec<f64>> = redo.iter().map(|&i| course(i, &sol)).collect();
                let rtg: Vec<&[[f64; 3]]> = redo.iter().map(|&i| tg[i]).collect();
                let rnow: Vec<&IkTasks> = redo.iter().map(|&i| now[i]).collect();
                let again = lm_batch(dev, batch, ik, starts.clone(), &rtg, &rnow, self.settings)?;
                for ((&i, st), a) in redo.iter().zip(starts).zip(again) {
                    tried_from[i] = Some(st);
                    let iterations = sol[i].iterations + a.iterations;
                    if a.cost < sol[i].cost {
                        sol[i] = a;
                    }
                    sol[i].iterations = iterations;
                }
            }
            solved.extend(sol.into_iter().map(|s| (s.x, s.iterations, s.status)));
        }
        Ok(solved)
    }
}

/// The trial's solution from each frame's parameters, every figure in f64.
fn finish(
    ik: &IkModel,
    tasks: &IkTasks,
    trc: &Trc,
    frames: &[usize],
    solved: Vec<(Vec<f64>, usize, Status)>,
    cols: &[usize],
    to_m: f64,
) -> Result<TrialSolution> {
    // Everything reported is f64, at the device's solution.
    let mut out = Vec::with_capacity(frames.len());
    for (&f, (x, iterations, status)) in frames.iter().zip(solved) {
        let targets = tasks.targets(trc, cols, f, to_m);
        let now = tasks.at_time(trc.times[f]);
        // One FK for residuals, objective and model markers, with the same
        // arithmetic as FrameProblem::cost and ::marker_residuals.
        let q = ik.coordinates(&x);
        let pose = ik.prog.pose(&q)?;
        let mut cost = 0.0;
        let residuals: Vec<[f64; 3]> = now
            .markers
            .iter()
            .zip(&targets)
            .map(|(t, m)| {
                if !m.iter().all(|v| v.is_finite()) {
                    return [f64::NAN; 3];
                }
                let p = pose.markers[t.model_marker];
                let r = [p[0] - m[0], p[1] - m[1], p[2] - m[2]];
                cost += t.weight * (r[0].powi(2) + r[1].powi(2) + r[2].powi(2));
                r
            })
            .collect();
        for t in &now.coordinates {
            cost += t.weight * (x[t.parameter] - t.value).powi(2);
        }
        out.push(FrameSolution {
            time: trc.times[f],
            cost,
            errors: FrameErrors::from_residuals(&residuals),
            residuals,
            model_markers: tasks.markers.iter().map(|t| pose.markers[t.model_marker]).collect(),
            q,
            iterations,
            converged: status == Status::Converged,
        });
    }
    Ok(TrialSolution {
        markers: tasks.markers.iter().map(|t| t.name.clone()).collect(),
        frames: out,
    })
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
