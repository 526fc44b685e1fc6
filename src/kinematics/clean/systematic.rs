//! The method's systematic-error correction: a model marker that sits at a
//! constant offset from where the subject's marker really is (misplaced during
//! scaling, or a cluster put on differently) biases every IK frame of every
//! trial the same way. Such an offset shows as a residual that is constant in
//! the marker's body frame across all of the subject's trials, so it is moved
//! on the model by that mean.
//!
//! For each marker task and solved frame, the experimental marker is taken into
//! the marker's frame with the IK pose, `d = X_G(frame)⁻¹ · m − location`.
//! Over all frames of all trials: mean `μ`, frame spread `s_f = √mean‖d − μ‖²`,
//! and trial spread `s_t = √mean‖μ_trial − μ‖²`. The marker moves by `μ` when
//! `|μ| > min_offset`, `s_f < max_relative_spread · |μ|`,
//! `s_t < max_relative_spread · |μ|` and it has at least `min_samples` samples.
//!
//! IK absorbs part of a marker's offset by moving the pose, so one step
//! recovers only part of it; [`correct_subject`] re-solves IK and refines the
//! markers selected in the first step until the refinement is below
//! `tolerance`.

use crate::formats::trc::Trc;
use crate::kinematics::ik::{solve_trial, IkModel, IkTasks, TaskSet, TrialSolution};
use crate::skeleton::{KinematicProgram, Model, Transform};
use crate::solve::LmSettings;
use crate::{Error, Result};
use serde::{Deserialize, Serialize};

/// Thresholds of the correction (metres, ratios).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SystematicConfig {
    /// Smallest mean offset worth moving a marker for (m); default 0.01.
    pub min_offset: f64,
    /// Largest spread (frames, and trial means) relative to |mean|; default 0.5.
    pub max_relative_spread: f64,
    /// Fewest samples (marker-frames with data) to judge a marker; default 20.
    pub min_samples: usize,
    /// Whether markers flagged `fixed` in the model may move (marker placement
    /// leaves them alone because they are anatomical landmarks); default false.
    pub move_fixed: bool,
    /// Only these markers may move (None: any marker task). Restricting the
    /// correction to, say, cluster markers keeps anatomical landmarks as placed.
    pub candidates: Option<Vec<String>>,
    /// Most IK re-solves in [`correct_subject`]; default 6.
    pub max_iterations: usize,
    /// Stop refining when no selected marker moves by more than this (m); default 2e-4.
    pub tolerance: f64,
}

impl Default for SystematicConfig {
    fn default() -> Self {
        SystematicConfig {
            min_offset: 0.01,
            max_relative_spread: 0.5,
            min_samples: 20,
            move_fixed: false,
            candidates: None,
            max_iterations: 6,
            tolerance: 2e-4,
        }
    }
}

impl SystematicConfig {
    /// Rejects thresholds that make no sense before any IK is spent on them.
    pub fn validate(&self) -> Result<()> {
        let ok = |v: f64| v.is_finite() && v >= 0.0;
        if !ok(self.min_offset) || !ok(self.max_relative_spread) || !ok(self.tolerance) || self.tolerance == 0.0 {
            return Err(Error::Invalid(format!(
                "systematic config: min_offset, max_relative_spread must be ≥ 0 and tolerance > 0 (got {}, {}, {})",
                self.min_offset, self.max_relative_spread, self.tolerance
            )));
        }
        if self.max_iterations == 0 {
            return Err(Error::Invalid(
                "systematic config: max_iterations must be at least 1".into(),
            ));
        }
        Ok(())
    }
}

/// One of the subject's trials with its IK solution on the model being corrected.
#[derive(Debug, Clone, Copy)]
pub struct SubjectTrial<'a> {
    /// Experimental markers.
    pub trc: &'a Trc,
    /// IK solution (frames matched to the trial by time).
    pub solution: &'a TrialSolution,
}

/// Offset statistics of one marker.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct MarkerOffset {
    /// Marker name.
    pub name: String,
    /// Marker-frames with data.
    pub samples: usize,
    /// Trials in which the marker has data.
    pub trials: usize,
    /// Mean offset, experimental − model, in the marker's frame (m).
    pub mean: [f64; 3],
    /// `|mean|` (m).
    pub mean_norm: f64,
    /// RMS distance of the per-frame offsets from the mean (m).
    pub frame_spread: f64,
    /// RMS distance of the per-trial means from the mean (m).
    pub trial_spread: f64,
    /// Whether the criteria call it a systematic offset.
    pub consistent: bool,
}

/// A marker moved on the model.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct MovedMarker {
    /// Marker name.
    pub name: String,
    /// Body it is fixed on.
    pub body: String,
    /// Location before (m, in its frame).
    pub from: [f64; 3],
    /// Location after (m, in its frame).
    pub to: [f64; 3],
    /// `to − from` (m).
    pub moved: [f64; 3],
    /// `|to − from|` (m).
    pub distance: f64,
}

/// What the correction found and did.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SystematicReport {
    /// Statistics per marker task (from the first step, before any move).
    pub offsets: Vec<MarkerOffset>,
    /// Markers moved, with the total move.
    pub moved: Vec<MovedMarker>,
    /// Consistent offsets left in place because the marker is `fixed`.
    pub held_fixed: Vec<String>,
    /// IK solves per trial that [`correct_subject`] ran (0 for [`correct_markers`]).
    pub ik_iterations: usize,
    /// Largest marker move of each refinement after the first step (m), so a
    /// slow or stalled convergence shows.
    pub refinements: Vec<f64>,
    /// Whether [`correct_subject`]'s last refinement was within `tolerance`
    /// (false: `max_iterations` reached first; always true for one step).
    pub converged: bool,
}

fn sub(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

fn norm(a: [f64; 3]) -> f64 {
    (a[0] * a[0] + a[1] * a[1] + a[2] * a[2]).sqrt()
}

/// Per-marker offset statistics of the trials' IK solutions on `model`
/// (module documentation), in the order of the markers' first appearance.
pub fn marker_offsets(model: &Model, trials: &[SubjectTrial], cfg: &SystematicConfig) -> Result<Vec<MarkerOffset>> {
    if trials.is_empty() {
        return Err(Error::Invalid("systematic correction: no trials given".into()));
    }
    let prog = KinematicProgram::new(model)?;
    // name → per-trial list of offsets
    let mut names: Vec<String> = Vec::new();
    let mut per: Vec<Vec<Vec<[f64; 3]>>> = Vec::new();
    for (ti, t) in trials.iter().enumerate() {
        let to_m = t
            .trc
            .to_metres()
            .ok_or_else(|| Error::Invalid(format!("TRC units '{}' are not mm, cm or m", t.trc.units)))?;
        let dt = if t.trc.data_rate > 0.0 {
            1.0 / t.trc.data_rate
        } else {
            0.0
        };
        let eps = 1e-3 * dt + 1e-9;
        let cols: Vec<Option<usize>> = t
            .solution
            .markers
            .iter()
            .map(|n| t.trc.markers.iter().position(|m| m == n))
            .collect();
        let model_idx: Vec<usize> = t
            .solution
            .markers
            .iter()
            .map(|n| {
                model.markers.iter().position(|m| &m.name == n).ok_or_else(|| {
                    Error::Invalid(format!("trial {ti}: solved marker '{n}' is not a marker of the model"))
                })
            })
            .collect::<Result<_>>()?;
        for fs in &t.solution.frames {
            let f = t
                .trc
                .times
                .iter()
                .position(|&x| (x - fs.time).abs() <= eps)
                .ok_or_else(|| {
                    Error::Invalid(format!(
                        "trial {ti}: solved time {} is not a frame of the trial",
                        fs.time
                    ))
                })?;
            if fs.q.len() != model.coordinates.len() {
                return Err(Error::Invalid(format!(
                    "trial {ti}: solution has {} coordinates, the model {}",
                    fs.q.len(),
                    model.coordinates.len()
                )));
            }
            let pose = prog.pose(&fs.q)?;
            for (k, name) in t.solution.markers.iter().enumerate() {
                let Some(c) = cols[k] else { continue };
                let p = t.trc.position(f, c);
                if !p.iter().all(|v| v.is_finite()) {
                    continue;
                }
                let mk = &model.markers[model_idx[k]];
                let frame = pose.bodies[mk.frame.body].compose(&Transform::from_translation_xyz(
                    mk.frame.translation,
                    mk.frame.orientation,
                ));
                let local = frame.inverse().apply([p[0] * to_m, p[1] * to_m, p[2] * to_m]);
                let j = match names.iter().position(|n| n == name) {
                    Some(j) => j,
                    None => {
                        names.push(name.clone());
                        per.push(vec![Vec::new(); trials.len()]);
                        names.len() - 1
                    }
                };
                per[j][ti].push(sub(local, mk.location));
            }
        }
    }
    Ok(names
        .into_iter()
        .zip(per)
        .map(|(name, by_trial)| {
            let all: Vec<[f64; 3]> = by_trial.iter().flatten().copied().collect();
            let n = all.len().max(1) as f64;
            let mut mean = [0.0; 3];
            for d in &all {
                for k in 0..3 {
                    mean[k] += d[k] / n;
                }
            }
            let frame_spread = (all.iter().map(|d| norm(sub(*d, mean)).powi(2)).sum::<f64>() / n).sqrt();
            let trial_means: Vec<[f64; 3]> = by_trial
                .iter()
                .filter(|v| !v.is_empty())
                .map(|v| {
                    let mut m = [0.0; 3];
                    for d in v {
                        for k in 0..3 {
                            m[k] += d[k] / v.len() as f64;
                        }
                    }
                    m
                })
                .collect();
            let trial_spread = (trial_means.iter().map(|m| norm(sub(*m, mean)).powi(2)).sum::<f64>()
                / trial_means.len().max(1) as f64)
                .sqrt();
            let mean_norm = norm(mean);
            let limit = cfg.max_relative_spread * mean_norm;
            MarkerOffset {
                consistent: all.len() >= cfg.min_samples
                    && mean_norm > cfg.min_offset
                    && frame_spread < limit
                    && trial_spread < limit,
                name,
                samples: all.len(),
                trials: trial_means.len(),
                mean,
                mean_norm,
                frame_spread,
                trial_spread,
            }
        })
        .collect())
}

fn moved_report(before: &Model, after: &Model, names: &[String]) -> Vec<MovedMarker> {
    names
        .iter()
        .filter_map(|n| {
            let i = before.markers.iter().position(|m| &m.name == n)?;
            let (a, b) = (&before.markers[i], &after.markers[i]);
            let d = sub(b.location, a.location);
            Some(MovedMarker {
                name: n.clone(),
                body: before
                    .bodies
                    .get(a.frame.body)
                    .map(|b| b.name.clone())
                    .unwrap_or_default(),
                from: a.location,
                to: b.location,
                moved: d,
                distance: norm(d),
            })
        })
        .collect()
}

fn shift(model: &mut Model, name: &str, d: [f64; 3]) {
    if let Some(m) = model.markers.iter_mut().find(|m| m.name == name) {
        for (l, dk) in m.location.iter_mut().zip(d) {
            *l += dk;
        }
    }
}

/// One correction step from given IK solutions: moves every marker whose
/// offset is consistent (and that is not `fixed`, unless allowed) by its mean
/// offset. Returns the corrected model and the report.
pub fn correct_markers(
    model: &Model,
    trials: &[SubjectTrial],
    cfg: &SystematicConfig,
) -> Result<(Model, SystematicReport)> {
    cfg.validate()?;
    let offsets = marker_offsets(model, trials, cfg)?;
    let mut out = model.clone();
    let mut moved = Vec::new();
    let mut held_fixed = Vec::new();
    if let Some(c) = cfg
        .candidates
        .as_ref()
        .and_then(|c| c.iter().find(|n| !model.markers.iter().any(|m| &m.name == *n)))
    {
        return Err(Error::Invalid(format!(
            "systematic config: candidate '{c}' is not a marker of the model"
        )));
    }
    let allowed = |n: &str| cfg.candidates.as_ref().is_none_or(|c| c.iter().any(|x| x == n));
    for o in offsets.iter().filter(|o| o.consistent && allowed(&o.name)) {
        let fixed = model.markers.iter().find(|m| m.name == o.name).is_some_and(|m| m.fixed);
        if fixed && !cfg.move_fixed {
            held_fixed.push(o.name.clone());
            continue;
        }
        shift(&mut out, &o.name, o.mean);
        moved.push(o.name.clone());
    }
    let moved = moved_report(model, &out, &moved);
    Ok((
        out,
        SystematicReport {
            offsets,
            moved,
            held_fixed,
            ik_iterations: 0,
            refinements: vec![],
            converged: true,
        },
    ))
}

/// Solves IK on every trial (all frames, CPU reference) with `tasks` on `model`.
pub fn solve_trials(
    model: &Model,
    trials: &[Trc],
    tasks: &TaskSet,
    settings: &LmSettings,
) -> Result<Vec<TrialSolution>> {
    let ik = IkModel::new(model.clone())?;
    trials
        .iter()
        .map(|t| {
            let resolved = IkTasks::resolve(&ik, tasks, &t.markers)?;
            let frames: Vec<usize> = (0..t.num_frames()).collect();
            if frames.is_empty() {
                return Err(Error::Invalid("systematic correction: a trial has no frames".into()));
            }
            solve_trial(&ik, &resolved, t, &frames, None, settings)
        })
        .collect()
}

/// The whole correction for a subject: IK on all trials, one
/// [`correct_markers`] step to select and move the markers, then IK again
/// and refinement of the selected markers by their remaining mean offset,
/// until none moves by more than `tolerance`, a refinement is no smaller
/// than the one before (not applied), or `max_iterations` IK solves. The
/// report's offsets are those of the first step; `moved` holds the total
/// moves.
pub fn correct_subject(
    model: &Model,
    trials: &[Trc],
    tasks: &TaskSet,
    cfg: &SystematicConfig,
    settings: &LmSettings,
) -> Result<(Model, SystematicReport)> {
    cfg.validate()?;
    let sols = solve_trials(model, trials, tasks, settings)?;
    let pairs: Vec<SubjectTrial> = trials
        .iter()
        .zip(&sols)
        .map(|(trc, solution)| SubjectTrial { trc, solution })
        .collect();
    let (mut current, mut report) = correct_markers(model, &pairs, cfg)?;
    report.ik_iterations = 1;
    let selected: Vec<String> = report.moved.iter().map(|m| m.name.clone()).collect();
    report.converged = selected.is_empty();
    while !selected.is_empty() && report.ik_iterations < cfg.max_iterations {
        let sols = solve_trials(&current, trials, tasks, settings)?;
        report.ik_iterations += 1;
        let pairs: Vec<SubjectTrial> = trials
            .iter()
            .zip(&sols)
            .map(|(trc, solution)| SubjectTrial { trc, solution })
            .collect();
        let offsets = marker_offsets(&current, &pairs, cfg)?;
        let picked: Vec<&MarkerOffset> = offsets.iter().filter(|o| selected.contains(&o.name)).collect();
        let largest = picked.iter().map(|o| o.mean_norm).fold(0.0, f64::max);
        let previous = report.refinements.last().copied();
        report.refinements.push(largest);
        report.converged = largest <= cfg.tolerance;
        // Markers on one body trade offsets with the pose (moving them all
        // together is indistinguishable from moving the body), so the
        // iteration can stall; a refinement no smaller than the last one is
        // not applied and ends it.
        if previous.is_some_and(|p| largest >= p) {
            break;
        }
        for o in picked {
            shift(&mut current, &o.name, o.mean);
        }
        if report.converged {
            break;
        }
    }
    report.moved = moved_report(model, &current, &selected);
    Ok((current, report))
}
