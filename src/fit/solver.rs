//! The per-frame pose fit: the frames of a chunk of a trial are stepped in
//! lock step (one [`LmState`] each), so that one device dispatch evaluates
//! the normal equations of all of them per iteration; the CPU adds the
//! priors, solves the damped steps and accepts or rejects them. Chunks run
//! in order, each warm-started from the frame before it (see [`fit_frames`]):
//! 32 frames keep a dispatch busy and carry the previous solve's correction
//! over a short span (on the synthetic skater one iteration then reaches
//! what two did from the first guess alone).
//!
//! Per frame the cost is
//!
//! ```text
//! Σ_p ω_p² |p(θ, t) − target_p|²  +  λ_pose² Σ_(k non-root) |θ_k|²  +  λ_time² Σ_k |θ_k − θ̄_k|²
//! ```
//!
//! with θ̄ the mean of the neighbouring frames' current poses. The temporal
//! term couples frames; taking the neighbours as they stand at the start of
//! each iteration (a Jacobi sweep) keeps the frames independent within an
//! iteration and so batchable. It penalises the second difference of the
//! pose, which at capture rates is small for real motion, and steadies the
//! joints the markers barely see (the spine split, the neck).

use super::points::{joint_frames, posed_points, Columns, Influence, Tree};
use crate::solve::{Bounds, LmSettings, LmState, NormalEquations, Status};
use crate::{Error, Result};
use glam::DVec3;

/// The data residuals' normal equations for a set of frames: the part the
/// device computes.
pub trait DataNormals {
    /// Parameters per frame.
    fn n_params(&self) -> usize;
    /// Normal equations (cost included) of frame `frames[i]` at `xs[i]`.
    fn evaluate(&mut self, frames: &[usize], xs: &[Vec<f64>]) -> Result<Vec<NormalEquations>>;
}

/// One subject's points and one trial's targets: everything a frame's data
/// residuals need.
#[derive(Debug, Clone)]
pub struct FrameData {
    /// Body joint tree.
    pub tree: Tree,
    /// Rest joints of the shaped subject.
    pub rest_joints: Vec<DVec3>,
    /// Influences per residual point.
    pub points: Vec<Vec<Influence>>,
    /// Residual weight per point.
    pub weights: Vec<f64>,
    /// Parameter layout.
    pub cols: Columns,
    /// Rotations of held joints (and the start of free ones).
    pub held: Vec<DVec3>,
    /// Target per frame and point.
    pub targets: Vec<Vec<DVec3>>,
}

impl FrameData {
    /// Weighted residuals and their Jacobian (`3P × n`) of frame `f` at `x`.
    pub fn residuals(&self, f: usize, x: &[f64], jacobian: bool) -> (Vec<f64>, Vec<f64>) {
        let (theta, t) = self.cols.unpack(x, &self.held);
        let fr = joint_frames(&self.tree, &self.rest_joints, &theta);
        let (p, mut jac) = posed_points(&self.tree, &fr, &self.points, t, jacobian.then_some(&self.cols));
        let n = self.cols.len();
        let mut r = Vec::with_capacity(3 * p.len());
        for (i, (pi, ti)) in p.iter().zip(&self.targets[f]).enumerate() {
            let w = self.weights[i];
            r.extend(((*pi - *ti) * w).to_array());
            if jacobian {
                for v in &mut jac[3 * i * n..3 * (i + 1) * n] {
                    *v *= w;
                }
            }
        }
        (r, jac)
    }

    /// Unweighted distance of every point to its target in frame `f` at `x`.
    pub fn distances(&self, f: usize, x: &[f64]) -> Vec<f64> {
        let (theta, t) = self.cols.unpack(x, &self.held);
        let fr = joint_frames(&self.tree, &self.rest_joints, &theta);
        let (p, _) = posed_points(&self.tree, &fr, &self.points, t, None);
        p.iter()
            .zip(&self.targets[f])
            .map(|(a, b)| (*a - *b).length())
            .collect()
    }
}

/// The f64 CPU evaluation: the reference the device pass is held against.
pub struct CpuNormals<'a> {
    /// The problem.
    pub data: &'a FrameData,
}

impl DataNormals for CpuNormals<'_> {
    fn n_params(&self) -> usize {
        self.data.cols.len()
    }

    fn evaluate(&mut self, frames: &[usize], xs: &[Vec<f64>]) -> Result<Vec<NormalEquations>> {
        let n = self.data.cols.len();
        Ok(frames
            .iter()
            .zip(xs)
            .map(|(&f, x)| {
                let (r, j) = self.data.residuals(f, x, true);
                let mut ne = NormalEquations::from_residuals(&r, &j, n);
                ne.symmetrize();
                ne
            })
            .collect())
    }
}

/// Weights of the priors and the iteration budget.
#[derive(Debug, Clone, PartialEq)]
pub struct FitSettings {
    /// LM iterations (proposals) per frame.
    pub iterations: usize,
    /// λ_pose (metres of marker error per radian of non-root rotation).
    pub pose_prior: f64,
    /// λ_time (metres per radian of second difference).
    pub temporal: f64,
    /// Frames stepped together (one device batch); each chunk warm-starts
    /// from the frame before it. 0: the whole trial at once, no warm start.
    pub chunk: usize,
    /// After the fit, turn the head to look ahead along the track
    /// ([`super::gaze::level_head`]); off keeps the head as the torso
    /// carries it.
    pub level_head: bool,
}

impl Default for FitSettings {
    fn default() -> Self {
        FitSettings {
            iterations: 10,
            pose_prior: 0.002,
            temporal: 0.02,
            chunk: 32,
            level_head: true,
        }
    }
}

/// How each frame's solve ended.
#[derive(Debug, Clone, PartialEq)]
pub struct FrameFit {
    /// Parameters.
    pub x: Vec<f64>,
    /// Total cost (data and priors).
    pub cost: f64,
    /// Proposals made.
    pub iterations: usize,
    /// Whether a tolerance was met before the iteration budget.
    pub converged: bool,
}

/// Mean of each frame's neighbours; `left` is the solved frame before the
/// first (the previous chunk's last), which stays fixed.
fn neighbour_means(xs: &[&[f64]], left: Option<&[f64]>, cols: &Columns) -> Vec<Vec<f64>> {
    let f = xs.len();
    (0..f)
        .map(|i| {
            let mut m = vec![0.0; cols.len()];
            let before = if i == 0 { left } else { Some(xs[i - 1]) };
            let nb: Vec<&[f64]> = [before, xs.get(i + 1).copied()].into_iter().flatten().collect();
            if nb.is_empty() {
                m.copy_from_slice(xs[i]);
            } else {
                for k in &nb {
                    for (a, b) in m.iter_mut().zip(*k) {
                        *a += b / nb.len() as f64;
                    }
                }
            }
            m
        })
        .collect()
}

/// Adds the priors at `x` (neighbour mean `bar`) to data equations.
fn add_priors(ne: &mut NormalEquations, x: &[f64], bar: &[f64], cols: &Columns, root: usize, s: &FitSettings) {
    let n = ne.n;
    for (i, &j) in cols.free.iter().enumerate() {
        for a in 0..3 {
            let c = 3 + 3 * i + a;
            if j != root {
                let l2 = s.pose_prior * s.pose_prior;
                ne.jtj[c * n + c] += l2;
                ne.jtr[c] += l2 * x[c];
                ne.cost += l2 * x[c] * x[c];
            }
            let l2 = s.temporal * s.temporal;
            let d = x[c] - bar[c];
            ne.jtj[c * n + c] += l2;
            ne.jtr[c] += l2 * d;
            ne.cost += l2 * d * d;
        }
    }
}

fn prior_cost(x: &[f64], bar: &[f64], cols: &Columns, root: usize, s: &FitSettings) -> f64 {
    let (lp, lt) = (s.pose_prior * s.pose_prior, s.temporal * s.temporal);
    let mut c = 0.0;
    for (i, &j) in cols.free.iter().enumerate() {
        for k in 3 + 3 * i..6 + 3 * i {
            if j != root {
                c += lp * x[k] * x[k];
            }
            c += lt * (x[k] - bar[k]) * (x[k] - bar[k]);
        }
    }
    c
}

/// Fits all frames from their first guesses `x0`, [`FitSettings::chunk`]
/// frames at a time, calling `progress(frames_done, frames)` after each
/// chunk.
///
/// The warm start: a chunk's frames start from their first guess plus the
/// correction the solve made to the frame before the chunk — the offset
/// between the body and the skeleton changes slowly, so the previous
/// frame's correction is most of this one's. Each frame keeps whichever of
/// the two starts has the lower data cost, so a poor previous frame cannot
/// drag the next chunk down.
pub fn fit_frames(
    eval: &mut dyn DataNormals,
    cols: &Columns,
    root: usize,
    x0: Vec<Vec<f64>>,
    s: &FitSettings,
    progress: &mut dyn FnMut(usize, usize),
) -> Result<Vec<FrameFit>> {
    let nf = x0.len();
    let n = cols.len();
    if eval.n_params() != n || x0.iter().any(|x| x.len() != n) {
        return Err(Error::Invalid(
            "pose fit: start values do not match the parameter layout".into(),
        ));
    }
    if let Some(f) = x0.iter().position(|x| x.iter().any(|v| !v.is_finite())) {
        return Err(Error::Invalid(format!(
            "pose fit: the first guess of frame {f} is not finite"
        )));
    }
    let chunk = if s.chunk == 0 { nf.max(1) } else { s.chunk };
    let mut out: Vec<FrameFit> = Vec::with_capacity(nf);
    let mut f0 = 0;
    while f0 < nf {
        let f1 = (f0 + chunk).min(nf);
        let frames: Vec<usize> = (f0..f1).collect();
        let mut starts: Vec<Vec<f64>> = x0[f0..f1].to_vec();
        let mut start_ne = eval.evaluate(&frames, &starts)?;
        if let Some(prev) = out.last() {
            let g = &x0[f0 - 1];
            let warm: Vec<Vec<f64>> = starts
                .iter()
                .map(|x| x.iter().zip(&prev.x).zip(g).map(|((a, b), c)| a + b - c).collect())
                .collect();
            let warm_ne = eval.evaluate(&frames, &warm)?;
            for (i, (x, ne)) in warm.into_iter().zip(warm_ne).enumerate() {
                if ne.cost < start_ne[i].cost {
                    starts[i] = x;
                    start_ne[i] = ne;
                }
            }
        }
        let left = out.last().map(|p| p.x.clone());
        out.extend(fit_chunk(
            eval,
            cols,
            root,
            &frames,
            starts,
            start_ne,
            left.as_deref(),
            s,
        )?);
        f0 = f1;
        progress(f1, nf);
    }
    Ok(out)
}

/// Steps the frames `frames` (consecutive) in lock step from `x0`, whose
/// data normal equations are `data_ne`; `left` is the solved frame before
/// them, the first frame's fixed neighbour.
#[allow(clippy::too_many_arguments)]
fn fit_chunk(
    eval: &mut dyn DataNormals,
    cols: &Columns,
    root: usize,
    frames_all: &[usize],
    x0: Vec<Vec<f64>>,
    mut data_ne: Vec<NormalEquations>,
    left: Option<&[f64]>,
    s: &FitSettings,
) -> Result<Vec<FrameFit>> {
    let nf = x0.len();
    let n = cols.len();
    let lm = LmSettings {
        max_iterations: s.iterations,
        initial_lambda: 1e-3,
        step_tolerance: 1e-9,
        cost_tolerance: 1e-12,
        gradient_tolerance: 1e-16,
        max_step: f64::INFINITY,
    };
    let bounds = Bounds::unbounded(n);
    let mut st: Vec<LmState> = x0
        .into_iter()
        .zip(&data_ne)
        .map(|(x, ne)| LmState::new(x, ne.cost, &bounds, &lm))
        .collect();
    for _ in 0..s.iterations {
        let xs: Vec<&[f64]> = st.iter().map(|s| s.x.as_slice()).collect();
        let bar = neighbour_means(&xs, left, cols);
        let mut frames = Vec::new();
        let mut cands = Vec::new();
        for f in 0..nf {
            if st[f].status != Status::Running {
                continue;
            }
            let mut ne = data_ne[f].clone();
            add_priors(&mut ne, &st[f].x, &bar[f], cols, root, s);
            // The neighbours moved since this frame's cost was taken.
            st[f].cost = ne.cost;
            if let Some(c) = st[f].propose(&ne, &bounds) {
                frames.push(f);
                cands.push(c);
            }
        }
        if frames.is_empty() {
            break;
        }
        let global: Vec<usize> = frames.iter().map(|&f| frames_all[f]).collect();
        let cand_ne = eval.evaluate(&global, &cands)?;
        for ((f, c), ne) in frames.into_iter().zip(cands).zip(cand_ne) {
            let total = ne.cost + prior_cost(&c, &bar[f], cols, root, s);
            if st[f].update(c, total) {
                data_ne[f] = ne;
            }
        }
    }
    Ok(st
        .into_iter()
        .map(|s| FrameFit {
            converged: s.status == Status::Converged,
            x: s.x,
            cost: s.cost,
            iterations: s.iterations,
        })
        .collect())
}
