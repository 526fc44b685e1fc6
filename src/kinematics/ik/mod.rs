//! Inverse kinematics as OpenSim's InverseKinematicsTool solves it, on the
//! CPU in f64 (the reference any faster path is checked against).
//!
//! Per frame: minimise `Σ wᵢ‖pᵢ(q) − mᵢ‖² + Σ w_c (q_c − v_c)²` over the
//! markers that have data in that frame and the coordinate tasks, where
//! * couplers are hard constraints: dependent coordinates follow their
//!   independent one and are not parameters (the FK Jacobian folds them in);
//! * locked coordinates are not parameters (FK holds them at their value);
//! * clamped coordinates are box-bounded (active-set LM, [`crate::solve`]);
//! * each frame starts from the previous frame's solution, the first from
//!   the model's default pose — OpenSim's warm start, which decides which
//!   local minimum a frame lands in.
//!
//! [`IkModel`] + [`IkTasks`] + one frame's targets form [`FrameProblem`], the
//! per-frame least-squares problem. It exposes residuals and Jacobian rows
//! ([`FrameProblem::residuals_and_jacobian`]) and normal equations, so a
//! batched device pass can produce the same `JᵀJ`/`Jᵀr` for many frames and
//! let [`crate::solve::LmState`] do the damped solves.

pub mod gpu;
pub mod output;
mod run;
pub mod setup;

use crate::formats::trc::Trc;
use crate::skeleton::{KinematicProgram, Model};
use crate::solve::{self, Bounds, LmSettings, NormalEquations, NormalSource, Status};
use crate::{Error, Result};
pub use run::{run, run_with, summarise, DeviceReport, IkConfig, IkReport};
pub use setup::{CoordinateValue, IkSetup, TaskSet};

/// The model prepared for IK: which coordinates are parameters and their bounds.
#[derive(Debug, Clone)]
pub struct IkModel {
    /// The model.
    pub model: Model,
    /// Its kinematic program.
    pub prog: KinematicProgram,
    /// Coordinates that are IK parameters (not locked, not coupler-dependent).
    pub free: Vec<usize>,
    /// Bounds on the parameters (clamped coordinates' ranges, else ±∞).
    pub bounds: Bounds,
}

impl IkModel {
    /// Prepares `model`; fails when its kinematics cannot be evaluated.
    pub fn new(model: Model) -> Result<IkModel> {
        let prog = KinematicProgram::new(&model)?;
        let dependent: Vec<usize> = prog.couplers.iter().map(|c| c.dependent).collect();
        let free: Vec<usize> = (0..model.coordinates.len())
            .filter(|&i| !model.coordinates[i].locked && !dependent.contains(&i))
            .collect();
        let mut bounds = Bounds::unbounded(free.len());
        for (k, &i) in free.iter().enumerate() {
            let c = &model.coordinates[i];
            if c.clamped {
                let [lo, hi] = c.range;
                if lo.is_nan() || hi.is_nan() || lo > hi {
                    return Err(Error::Invalid(format!(
                        "coordinate '{}' is clamped to an empty range [{lo}, {hi}]",
                        c.name
                    )));
                }
                bounds.lo[k] = lo;
                bounds.hi[k] = hi;
            }
        }
        Ok(IkModel {
            model,
            prog,
            free,
            bounds,
        })
    }

    /// Full coordinate vector (couplers and locks applied) from parameters.
    pub fn coordinates(&self, x: &[f64]) -> Vec<f64> {
        let mut q = self.model.default_coordinates();
        for (k, &i) in self.free.iter().enumerate() {
            q[i] = x[k];
        }
        self.prog.apply_couplers(&mut q);
        q
    }

    /// Parameters of a full coordinate vector.
    pub fn parameters(&self, q: &[f64]) -> Vec<f64> {
        self.free.iter().map(|&i| q[i]).collect()
    }
}

/// A marker task resolved against the model.
#[derive(Debug, Clone, PartialEq)]
pub struct MarkerTask {
    /// Marker name.
    pub name: String,
    /// Index into the model's markers.
    pub model_marker: usize,
    /// Weight.
    pub weight: f64,
}

/// A coordinate task resolved against the model.
#[derive(Debug, Clone, PartialEq)]
pub struct CoordinateTask {
    /// Index of the coordinate among the IK parameters.
    pub parameter: usize,
    /// Weight.
    pub weight: f64,
    /// Target value (rad or m); `from_file` tasks get theirs per frame
    /// ([`IkTasks::at_time`]).
    pub value: f64,
    /// For `from_file` tasks: (time, value) samples of the coordinate file.
    pub series: Option<Vec<(f64, f64)>>,
}

/// Coordinate values over time from a tool's `coordinate_file`, as full
/// coordinate vectors (rad / m), for `from_file` coordinate tasks.
#[derive(Debug, Clone, PartialEq)]
pub struct CoordinateSeries {
    /// Sample times (s), increasing.
    pub times: Vec<f64>,
    /// One coordinate vector per sample.
    pub q: Vec<Vec<f64>>,
}

impl CoordinateSeries {
    /// Reads a .mot/.sto against the model (degrees converted where the file
    /// says so; coordinates without a column keep their default).
    pub fn read(path: &std::path::Path, model: &Model) -> Result<CoordinateSeries> {
        let st = crate::formats::mot::read_mot(path)?;
        // motion_to_coordinates refuses times that do not increase strictly.
        let (times, q) = crate::kinematics::forward::motion_to_coordinates(model, &st)
            .map_err(|e| Error::format(path, e.to_string()))?;
        Ok(CoordinateSeries { times, q })
    }
}

/// Linear interpolation in (time, value) samples, held constant outside
/// them. At the sample times this equals OpenSim's interpolating
/// (zero-variance) GCV splines of the coordinate file.
fn interpolate(s: &[(f64, f64)], t: f64) -> f64 {
    match s.iter().position(|&(ti, _)| ti >= t) {
        None => s.last().map_or(f64::NAN, |p| p.1),
        Some(0) => s[0].1,
        Some(i) => {
            let ((t0, v0), (t1, v1)) = (s[i - 1], s[i]);
            v0 + (v1 - v0) * (t - t0) / (t1 - t0)
        }
    }
}

/// The tasks that take part, in task-set order.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct IkTasks {
    /// Marker tasks with apply=true whose marker is in the model and in the data.
    pub markers: Vec<MarkerTask>,
    /// Coordinate tasks with apply=true on parameter coordinates.
    pub coordinates: Vec<CoordinateTask>,
}

impl IkTasks {
    /// Resolves a task set as OpenSim does: tasks with apply=false are
    /// dropped, markers in the model and the data but without a task are
    /// ignored, a task whose marker is missing from the model or the data is
    /// dropped. Coordinate tasks on locked or coupled coordinates are dropped
    /// (IK cannot move them on their own). `data_markers` are the TRC labels.
    pub fn resolve(ik: &IkModel, ts: &TaskSet, data_markers: &[String]) -> Result<IkTasks> {
        IkTasks::resolve_with(ik, ts, data_markers, None)
    }

    /// [`IkTasks::resolve`] with the coordinate file that `from_file`
    /// coordinate tasks take their values from.
    pub fn resolve_with(
        ik: &IkModel,
        ts: &TaskSet,
        data_markers: &[String],
        coordinates: Option<&CoordinateSeries>,
    ) -> Result<IkTasks> {
        let mut out = IkTasks::default();
        for t in ts.markers.iter().filter(|t| t.apply) {
            let Some(m) = ik.model.markers.iter().position(|m| m.name == t.name) else {
                continue;
            };
            if !data_markers.iter().any(|d| d == &t.name) {
                continue;
            }
            if out.markers.iter().any(|x| x.name == t.name) {
                return Err(Error::Invalid(format!("marker task '{}' appears twice", t.name)));
            }
            if !(t.weight >= 0.0 && t.weight.is_finite()) {
                return Err(Error::Invalid(format!(
                    "marker task '{}' has weight {}; expected a finite weight ≥ 0",
                    t.name, t.weight
                )));
            }
            out.markers.push(MarkerTask {
                name: t.name.clone(),
                model_marker: m,
                weight: t.weight,
            });
        }
        for t in ts.coordinates.iter().filter(|t| t.apply) {
            let c = ik.model.coordinate_index(&t.name).ok_or_else(|| {
                Error::Invalid(format!("coordinate task '{}' names no coordinate of the model", t.name))
            })?;
            let Some(p) = ik.free.iter().position(|&i| i == c) else {
                continue;
            };
            if !(t.weight >= 0.0 && t.weight.is_finite()) {
                return Err(Error::Invalid(format!(
                    "coordinate task '{}' has weight {}; expected a finite weight ≥ 0",
                    t.name, t.weight
                )));
            }
            let (value, series) = match t.value {
                CoordinateValue::Default => (ik.model.coordinates[c].default_value, None),
                CoordinateValue::Manual(v) => (v, None),
                CoordinateValue::FromFile => {
                    let cs = coordinates.ok_or_else(|| {
                        Error::Invalid(format!(
                            "coordinate task '{}' takes its value from_file, but no coordinate_file is given",
                            t.name
                        ))
                    })?;
                    let s: Vec<(f64, f64)> = cs.times.iter().zip(&cs.q).map(|(&t, q)| (t, q[c])).collect();
                    (s.first().map_or(f64::NAN, |p| p.1), Some(s))
                }
            };
            out.coordinates.push(CoordinateTask {
                parameter: p,
                weight: t.weight,
                value,
                series,
            });
        }
        if out.markers.is_empty() && out.coordinates.is_empty() {
            return Err(Error::Invalid(
                "no IK task applies: no marker task names a marker present in both the model and the data".into(),
            ));
        }
        Ok(out)
    }

    /// Experimental positions (m) of the task markers in TRC frame `f`, NaN
    /// where missing (also for a column or frame the table lacks).
    pub fn targets(&self, trc: &Trc, columns: &[usize], f: usize, to_m: f64) -> Vec<[f64; 3]> {
        columns
            .iter()
            .map(|&c| {
                if c >= trc.markers.len() || f >= trc.num_frames() {
                    return [f64::NAN; 3];
                }
                let p = trc.position(f, c);
                [p[0] * to_m, p[1] * to_m, p[2] * to_m]
            })
            .collect()
    }

    /// The tasks at time `t`: `from_file` coordinate targets interpolated
    /// (a copy only when there are such tasks).
    pub fn at_time(&self, t: f64) -> std::borrow::Cow<'_, IkTasks> {
        if self.coordinates.iter().all(|c| c.series.is_none()) {
            return std::borrow::Cow::Borrowed(self);
        }
        let mut c = self.clone();
        for ct in &mut c.coordinates {
            if let Some(s) = &ct.series {
                ct.value = interpolate(s, t);
            }
        }
        std::borrow::Cow::Owned(c)
    }

    /// TRC column of each marker task.
    pub fn trc_columns(&self, trc: &Trc) -> Vec<usize> {
        self.markers
            .iter()
            .map(|t| trc.markers.iter().position(|m| m == &t.name).unwrap_or(usize::MAX))
            .collect()
    }
}

/// One frame's least-squares problem in the IK parameters.
pub struct FrameProblem<'a> {
    /// Model and parameters.
    pub ik: &'a IkModel,
    /// Tasks.
    pub tasks: &'a IkTasks,
    /// Target per marker task (NaN: no data this frame, task dropped).
    pub targets: &'a [[f64; 3]],
}

impl FrameProblem<'_> {
    /// A task is used when its target exists and is finite (a short target
    /// list drops the remaining tasks instead of panicking).
    fn present(&self, k: usize) -> bool {
        self.targets.get(k).is_some_and(|t| t.iter().all(|v| v.is_finite()))
    }

    /// Residual vector and row-major Jacobian (rows × parameters):
    /// `√w (p − m)` per present marker and axis, then `√w (q − v)` per
    /// coordinate task. This is what a device pass evaluates per frame.
    pub fn residuals_and_jacobian(&self, x: &[f64]) -> Result<(Vec<f64>, Vec<f64>)> {
        let q = self.ik.coordinates(x);
        let (pos, jac) = self.ik.prog.marker_jacobian(&q)?;
        let n = self.ik.free.len();
        let mut r = Vec::new();
        let mut j = Vec::new();
        for (k, t) in self.tasks.markers.iter().enumerate() {
            if !self.present(k) {
                continue;
            }
            let sw = t.weight.sqrt();
            for a in 0..3 {
                r.push(sw * (pos[t.model_marker][a] - self.targets[k][a]));
                j.extend(self.ik.free.iter().map(|&c| sw * jac[t.model_marker][c][a]));
            }
        }
        for t in &self.tasks.coordinates {
            let sw = t.weight.sqrt();
            r.push(sw * (x[t.parameter] - t.value));
            let mut row = vec![0.0; n];
            row[t.parameter] = sw;
            j.extend(row);
        }
        Ok((r, j))
    }

    /// Per marker task: model − experimental position (m), NaN when missing.
    pub fn marker_residuals(&self, x: &[f64]) -> Result<Vec<[f64; 3]>> {
        let pose = self.ik.prog.pose(&self.ik.coordinates(x))?;
        Ok(self
            .tasks
            .markers
            .iter()
            .enumerate()
            .map(|(k, t)| {
                if self.present(k) {
                    let p = pose.markers[t.model_marker];
                    let m = self.targets[k];
                    [p[0] - m[0], p[1] - m[1], p[2] - m[2]]
                } else {
                    [f64::NAN; 3]
                }
            })
            .collect())
    }
}

impl NormalSource for FrameProblem<'_> {
    fn n_params(&self) -> usize {
        self.ik.free.len()
    }

    fn cost(&mut self, x: &[f64]) -> Result<f64> {
        let pose = self.ik.prog.pose(&self.ik.coordinates(x))?;
        let mut c = 0.0;
        for (k, t) in self.tasks.markers.iter().enumerate() {
            if self.present(k) {
                let p = pose.markers[t.model_marker];
                let m = self.targets[k];
                c += t.weight * ((p[0] - m[0]).powi(2) + (p[1] - m[1]).powi(2) + (p[2] - m[2]).powi(2));
            }
        }
        for t in &self.tasks.coordinates {
            c += t.weight * (x[t.parameter] - t.value).powi(2);
        }
        Ok(c)
    }

    fn normal_equations(&mut self, x: &[f64]) -> Result<NormalEquations> {
        let q = self.ik.coordinates(x);
        let used: Vec<usize> = self.tasks.markers.iter().map(|t| t.model_marker).collect();
        let (pos, jac) = self.ik.prog.markers_jacobian(&q, &used)?;
        let n = self.ik.free.len();
        let mut ne = NormalEquations::zeros(n);
        let mut row = vec![0.0; n];
        let mut idx = Vec::with_capacity(n);
        for (k, t) in self.tasks.markers.iter().enumerate() {
            if !self.present(k) {
                continue;
            }
            let sw = t.weight.sqrt();
            let col = &jac[k];
            // A marker's rows are non-zero only in the columns of its chain.
            idx.clear();
            idx.extend((0..n).filter(|&p| col[self.ik.free[p]] != [0.0; 3]));
            for a in 0..3 {
                for &p in &idx {
                    row[p] = sw * col[self.ik.free[p]][a];
                }
                ne.add_sparse_row(&idx, &row, sw * (pos[k][a] - self.targets[k][a]));
            }
        }
        for t in &self.tasks.coordinates {
            row.iter_mut().for_each(|v| *v = 0.0);
            let sw = t.weight.sqrt();
            row[t.parameter] = sw;
            ne.add_row(&row, sw * (x[t.parameter] - t.value));
        }
        ne.symmetrize();
        Ok(ne)
    }
}

/// Marker errors of one frame as OpenSim reports them (unweighted, over the
/// markers with data).
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct FrameErrors {
    /// `Σ ‖p − m‖²` (m²).
    pub total_squared: f64,
    /// `√(total / n)` (m).
    pub rms: f64,
    /// Largest distance (m).
    pub max: f64,
    /// Task index of the largest distance.
    pub max_marker: Option<usize>,
    /// Markers with data.
    pub n_markers: usize,
}

impl FrameErrors {
    /// Summarises per-marker residual vectors (NaN = missing).
    pub fn from_residuals(res: &[[f64; 3]]) -> FrameErrors {
        let mut e = FrameErrors {
            total_squared: 0.0,
            rms: 0.0,
            max: 0.0,
            max_marker: None,
            n_markers: 0,
        };
        for (k, r) in res.iter().enumerate() {
            if !r.iter().all(|v| v.is_finite()) {
                continue;
            }
            let d2 = r[0] * r[0] + r[1] * r[1] + r[2] * r[2];
            e.total_squared += d2;
            e.n_markers += 1;
            if d2.sqrt() > e.max || e.max_marker.is_none() {
                e.max = d2.sqrt();
                e.max_marker = Some(k);
            }
        }
        if e.n_markers > 0 {
            e.rms = (e.total_squared / e.n_markers as f64).sqrt();
        } else {
            e.rms = f64::NAN;
            e.max = f64::NAN;
        }
        e
    }
}

/// One solved frame.
#[derive(Debug, Clone, PartialEq)]
pub struct FrameSolution {
    /// Time (s).
    pub time: f64,
    /// All coordinates (rad / m; couplers and locks applied).
    pub q: Vec<f64>,
    /// Weighted objective at the solution.
    pub cost: f64,
    /// Model − experimental position per marker task (NaN when missing).
    pub residuals: Vec<[f64; 3]>,
    /// OpenSim-style error summary.
    pub errors: FrameErrors,
    /// Model marker positions in ground, per marker task.
    pub model_markers: Vec<[f64; 3]>,
    /// Solver proposals.
    pub iterations: usize,
    /// Whether a tolerance was met (false: iteration limit).
    pub converged: bool,
}

/// A solved trial.
#[derive(Debug, Clone, PartialEq)]
pub struct TrialSolution {
    /// Marker task names (column order of residuals).
    pub markers: Vec<String>,
    /// Frames in time order.
    pub frames: Vec<FrameSolution>,
}

/// Solves one frame from `x0` (parameters).
pub fn solve_frame(
    ik: &IkModel,
    tasks: &IkTasks,
    targets: &[[f64; 3]],
    x0: Vec<f64>,
    settings: &LmSettings,
) -> Result<(solve::SolveReport, FrameErrors, Vec<[f64; 3]>)> {
    if targets.len() != tasks.markers.len() {
        return Err(Error::Invalid(format!(
            "{} marker targets for {} marker tasks",
            targets.len(),
            tasks.markers.len()
        )));
    }
    let mut p = FrameProblem { ik, tasks, targets };
    let rep = solve::solve(&mut p, x0, &ik.bounds, settings)?;
    let res = p.marker_residuals(&rep.x)?;
    Ok((rep, FrameErrors::from_residuals(&res), res))
}

/// Initial damping of a cold start (the first frame). The default pose can be
/// metres and radians away from the data; an undamped Gauss–Newton step from
/// there lands the arms in a twisted local minimum (observed on the
/// Rajagopal walking trial: left humerus rotated −81° instead of −6°, 3.5 %
/// higher objective), while a strongly damped start descends along the
/// gradient first, as OpenSim's quasi-Newton assembly does, and reaches the
/// minimum OpenSim reports.
pub const COLD_START_LAMBDA: f64 = 1e4;

/// Largest change of a coordinate in one step of a warm-started frame
/// (rad or m; [`LmSettings::max_step`]). A frame starts at its neighbour's
/// solution, a few degrees away; an undamped step near a singular pose can
/// otherwise swing a limb by a half turn into another minimum and carry it
/// through the trial (Pose2Sim's model with arms raised sideways: arm
/// flexion and rotation turned 160° and 200° in two frames, ending at up to
/// 64× OpenSim's objective).
pub const WARM_MAX_STEP: f64 = 0.2;

/// A problem plus an inverse-square barrier at its bounds ([`solve_cold`]'s
/// barrier path). Outside the bounds its cost is infinite, so the solver
/// rejects any step that leaves them.
struct Barrier<'p, 'a> {
    inner: &'p mut FrameProblem<'a>,
    bounds: &'p Bounds,
    mu: f64,
}

impl Barrier<'_, '_> {
    /// Per bounded parameter: (its two residuals, their derivatives).
    fn terms(&self, x: &[f64]) -> Vec<(usize, [f64; 2], [f64; 2])> {
        let sm = self.mu.sqrt();
        (0..x.len())
            .filter_map(|k| {
                let (lo, hi) = (self.bounds.lo[k], self.bounds.hi[k]);
                let w = hi - lo;
                if !(w.is_finite() && w > 0.0) {
                    return None;
                }
                let (a, b) = (x[k] - lo, hi - x[k]);
                Some((k, [sm * w / a, sm * w / b], [-sm * w / (a * a), sm * w / (b * b)]))
            })
            .collect()
    }
}

impl NormalSource for Barrier<'_, '_> {
    fn n_params(&self) -> usize {
        self.inner.n_params()
    }

    fn cost(&mut self, x: &[f64]) -> Result<f64> {
        if (0..x.len()).any(|k| {
            let w = self.bounds.hi[k] - self.bounds.lo[k];
            w.is_finite() && w > 0.0 && (x[k] <= self.bounds.lo[k] || x[k] >= self.bounds.hi[k])
        }) {
            return Ok(f64::INFINITY);
        }
        let mut c = self.inner.cost(x)?;
        for (_, r, _) in self.terms(x) {
            c += r[0] * r[0] + r[1] * r[1];
        }
        Ok(c)
    }

    fn normal_equations(&mut self, x: &[f64]) -> Result<NormalEquations> {
        let mut ne = self.inner.normal_equations(x)?;
        let n = ne.n;
        for (k, r, d) in self.terms(x) {
            for i in 0..2 {
                ne.jtj[k * n + k] += d[i] * d[i];
                ne.jtr[k] += d[i] * r[i];
                ne.cost += r[i] * r[i];
            }
        }
        Ok(ne)
    }
}

/// Solves a frame with no previous solution to start from. A single descent
/// from the default pose can end at a poor constrained minimum — on the
/// Rajagopal static trial (arms abducted ~100°) the arms run into their
/// adduction and rotation limits and stop at 4× OpenSim's objective, while
/// OpenSim's interior-point solver keeps away from the bounds on its way.
/// So five starts are tried and the lowest objective wins: the damped
/// default pose; the root joint's coordinates first (everything else held
/// at the default), then all; an unbounded solve projected into the
/// bounds, then the bounded one; the joints released level by level
/// outward from the root, then all; and a barrier path from the default
/// pose (`Barrier`), the way an interior-point solver approaches the
/// bounds. The last one finds the minimum that OpenSim's MarkerPlacer
/// converges to at accuracy 1e-11 on the Rajagopal step-2 static trial
/// (objective 0.107543 m², where the other starts stop at 0.117760 with an
/// arm on its rotation limit).
pub fn solve_cold(
    ik: &IkModel,
    tasks: &IkTasks,
    targets: &[[f64; 3]],
    settings: &LmSettings,
) -> Result<(solve::SolveReport, FrameErrors, Vec<[f64; 3]>)> {
    let st = LmSettings {
        initial_lambda: settings.initial_lambda.max(COLD_START_LAMBDA),
        ..settings.clone()
    };
    let x0 = ik.parameters(&ik.model.default_coordinates());
    let mut best = solve_frame(ik, tasks, targets, x0.clone(), &st)?;
    let mut p = FrameProblem { ik, tasks, targets };
    // Root first: non-root parameters boxed at their start value.
    let root: Vec<bool> = ik
        .free
        .iter()
        .map(|&c| ik.model.joints[ik.model.coordinates[c].joint].parent.body == 0)
        .collect();
    let mut b = ik.bounds.clone();
    for (k, r) in root.iter().enumerate() {
        if !r {
            b.lo[k] = x0[k].max(ik.bounds.lo[k]).min(ik.bounds.hi[k]);
            b.hi[k] = b.lo[k];
        }
    }
    let mut starts = vec![solve::solve(&mut p, x0.clone(), &b, &st)?.x];
    starts.push(solve::solve(&mut p, x0.clone(), &Bounds::unbounded(ik.free.len()), &st)?.x);
    // Outward from the root: joints released level by level of the tree.
    let depth: Vec<usize> = ik
        .free
        .iter()
        .map(|&c| {
            let mut body = ik.model.joints[ik.model.coordinates[c].joint].parent.body;
            let mut d = 0;
            while body != 0 && d <= ik.model.joints.len() {
                match ik.model.joints.iter().find(|j| j.child.body == body) {
                    Some(j) => body = j.parent.body,
                    None => break,
                }
                d += 1;
            }
            d
        })
        .collect();
    let mut x = x0;
    for level in 0..=depth.iter().copied().max().unwrap_or(0) {
        let mut b = ik.bounds.clone();
        for (k, &dk) in depth.iter().enumerate() {
            if dk > level {
                b.lo[k] = x[k].max(ik.bounds.lo[k]).min(ik.bounds.hi[k]);
                b.hi[k] = b.lo[k];
            }
        }
        x = solve::solve(&mut p, x, &b, &st)?.x;
    }
    starts.push(x);
    // A barrier path from the default pose, as an interior-point solver
    // (OpenSim's IPOPT) takes it: the objective plus μ Σ (w/(x − lo))² +
    // (w/(hi − x))² over the bounded parameters, w their range, for μ
    // falling to 0. Early on the barrier keeps the limbs off their limits,
    // which decides the minimum that a pose with arms near them lands in.
    let mut x = ik.parameters(&ik.model.default_coordinates());
    for ((xk, &lo), &hi) in x.iter_mut().zip(&ik.bounds.lo).zip(&ik.bounds.hi) {
        let w = hi - lo;
        if w.is_finite() && w > 0.0 {
            *xk = xk.clamp(lo + 1e-3 * w, hi - 1e-3 * w);
        }
    }
    for mu in [1e-2, 1e-3, 1e-4, 1e-5, 1e-6] {
        let mut bp = Barrier {
            inner: &mut p,
            bounds: &ik.bounds,
            mu,
        };
        x = solve::solve(&mut bp, x, &Bounds::unbounded(ik.free.len()), &st)?.x;
    }
    starts.push(x);
    for x in starts {
        let cand = solve_frame(ik, tasks, targets, x, &st)?;
        if cand.0.cost < best.0.cost {
            best = cand;
        }
    }
    Ok(best)
}

/// Solves frames `frames` of `trc` (indices, in order), warm-starting each
/// from its neighbour. Without `start`, the solve begins at the trial's
/// [`anchor_frame`] with [`solve_cold`] and runs forward from there to the end
/// and backward to the first frame; with `start`, forward from the first frame.
pub fn solve_trial(
    ik: &IkModel,
    tasks: &IkTasks,
    trc: &Trc,
    frames: &[usize],
    start: Option<&[f64]>,
    settings: &LmSettings,
) -> Result<TrialSolution> {
    let to_m = trial_metres(trc, frames)?;
    let cols = tasks.trc_columns(trc);
    let warm = LmSettings {
        max_step: settings.max_step.min(WARM_MAX_STEP),
        ..settings.clone()
    };
    // A frame's solution, and its parameters for the neighbour's warm start.
    let solve_at = |i: usize, from: Option<Vec<f64>>| -> Result<(FrameSolution, Vec<f64>)> {
        let f = frames[i];
        let targets = tasks.targets(trc, &cols, f, to_m);
        let tasks_now = tasks.at_time(trc.times[f]);
        let (rep, errors, residuals) = match from {
            None => solve_cold(ik, &tasks_now, &targets, settings)?,
            Some(x) => solve_frame(ik, &tasks_now, &targets, x, &warm)?,
        };
        let q = ik.coordinates(&rep.x);
        let pose = ik.prog.pose(&q)?;
        let model_markers = tasks.markers.iter().map(|t| pose.markers[t.model_marker]).collect();
        let fs = FrameSolution {
            time: trc.times[f],
            q,
            cost: rep.cost,
            residuals,
            errors,
            model_markers,
            iterations: rep.iterations,
            converged: rep.status == Status::Converged,
        };
        Ok((fs, rep.x))
    };
    let mut out: Vec<Option<FrameSolution>> = (0..frames.len()).map(|_| None).collect();
    if !frames.is_empty() {
        let a = if start.is_some() {
            0
        } else {
            anchor_frame(tasks, trc, &cols, frames)
        };
        let (first, anchor_x) = solve_at(a, start.map(|q| ik.parameters(q)))?;
        out[a] = Some(first);
        let mut x = anchor_x.clone();
        for (i, slot) in out.iter_mut().enumerate().skip(a + 1) {
            let (fs, next) = solve_at(i, Some(x))?;
            x = next;
            *slot = Some(fs);
        }
        let mut x = anchor_x;
        for i in (0..a).rev() {
            let (fs, next) = solve_at(i, Some(x))?;
            x = next;
            out[i] = Some(fs);
        }
    }
    Ok(TrialSolution {
        markers: tasks.markers.iter().map(|t| t.name.clone()).collect(),
        frames: out.into_iter().flatten().collect(),
    })
}

/// Where a trial's solve begins: the first frame (index into `frames`) with
/// the most task markers present. A raw trial often starts with markers still
/// missing ("ragged" ends); a cold solve on a frame that sees a handful of
/// them finds a pose that fits those and nothing else (an arm flipped, the
/// trunk folded), and warm starts then carry it through the whole trial
/// (observed on synthetic raw trials: 38–70 mm total RMSE instead of 9–10).
/// On a trial whose first frame sees every marker this is frame 0.
pub fn anchor_frame(tasks: &IkTasks, trc: &Trc, cols: &[usize], frames: &[usize]) -> usize {
    let mut best = (0usize, 0usize);
    for (i, &f) in frames.iter().enumerate() {
        // Presence only: the units do not matter.
        let seen = tasks
            .targets(trc, cols, f, 1.0)
            .iter()
            .zip(&tasks.markers)
            .filter(|(p, t)| t.weight > 0.0 && p.iter().all(|v| v.is_finite()))
            .count();
        if seen > best.1 {
            best = (i, seen);
            if seen == tasks.markers.len() {
                break;
            }
        }
    }
    best.0
}

/// The trial's metres per unit, after checking that every frame of `frames`
/// exists: what both trial solves (CPU and device) check before solving.
pub(crate) fn trial_metres(trc: &Trc, frames: &[usize]) -> Result<f64> {
    let to_m = trc
        .to_metres()
        .ok_or_else(|| Error::Invalid(format!("TRC units '{}' are not mm, cm or m", trc.units)))?;
    if let Some(&f) = frames.iter().find(|&&f| f >= trc.num_frames()) {
        return Err(Error::Invalid(format!(
            "frame {f} is beyond the trial's {}",
            trc.num_frames()
        )));
    }
    Ok(to_m)
}

/// Indices of the frames whose time lies in `range` (all frames when None),
/// with a tolerance of a thousandth of a frame so printed times match.
pub fn frames_in_range(trc: &Trc, range: Option<[f64; 2]>) -> Vec<usize> {
    let dt = if trc.data_rate > 0.0 { 1.0 / trc.data_rate } else { 0.0 };
    let eps = 1e-3 * dt + 1e-9;
    (0..trc.num_frames())
        .filter(|&f| match range {
            None => true,
            Some([a, b]) => trc.times[f] >= a - eps && trc.times[f] <= b + eps,
        })
        .collect()
}
