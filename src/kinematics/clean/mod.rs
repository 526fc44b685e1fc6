//! Cleaning of marker trials before IK, because a trial's artefacts (missing
//! samples at its ends, gaps, spikes from ghost or swapped markers, noise)
//! otherwise go straight into the IK angles that are the dataset's ground
//! truth — and a marker placed consistently wrong on the model biases every
//! trial of the subject the same way ([`systematic`]).
//!
//! [`clean_trial`] does, in order:
//! 1. **Trimming**: leading and trailing frames in which any of the listed
//!    markers (all when none are listed) is missing are dropped.
//! 2. **Spikes** (per marker, removed, i.e. turned into gaps):
//!    * velocity: a sample whose speed to *every* adjacent valid sample
//!      (previous and/or next frame) exceeds [`CleanConfig::max_speed`];
//!    * acceleration: with `a_i = (p_{i-1} − 2 p_i + p_{i+1}) / Δt²`, the
//!      sample with the largest `|a_i|` is removed while that exceeds
//!      `T = max(min_spike_acceleration, median|a| + spike_mad_factor · 1.4826 · MAD|a|)`
//!      (T fixed per marker from the data before removal). An isolated spike
//!      of size `s` has `|a| ≈ 2s/Δt²` at itself and `s/Δt²` at its
//!      neighbours, so the largest value is the spike; removing it removes
//!      the neighbours' values too (they lack a neighbour).
//!
//!    Samples next to a gap or a trial end are only checked by the velocity
//!    rule; runs of several bad samples in a row are not spikes in this sense
//!    (they show up as gaps or jitter, or need a look at the data).
//! 3. **Jitter** (reported, not altered): the noise level estimated from the
//!    fourth difference of consecutive valid samples,
//!    `σ̂ = √(mean Δ⁴p² / 70)` per axis and marker (70 = Σ of the squared
//!    binomial weights 1 4 6 4 1, so σ̂ is the standard deviation of white
//!    noise; a smooth movement contributes `Δt⁴ p⁗`, negligible at mocap
//!    rates). Flagged above [`CleanConfig::max_jitter`].
//! 4. **Gap filling**: interior gaps of at most `max_gap_s · rate` frames are
//!    filled from a *natural cubic spline* through all valid samples of the
//!    marker (knots at their times, one spline per axis); longer gaps and
//!    gaps touching a trial end are left missing and reported.

mod run;
pub mod systematic;

pub use run::{run, CleanReport};

use crate::formats::trc::Trc;
use crate::{Error, Result};
use serde::{Deserialize, Serialize};

/// Thresholds of the cleaning. Units: metres, seconds. Defaults are chosen
/// for 100–300 Hz capture of skating (trunk up to ~15 m/s, feet somewhat
/// faster, skin-marker accelerations well below 40 g).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CleanConfig {
    /// Markers whose absence makes a leading/trailing frame be trimmed
    /// (None: every marker of the trial).
    pub trim_markers: Option<Vec<String>>,
    /// Largest plausible marker speed (m/s); default 30 (skating speed plus
    /// the feet's speed relative to the trunk, with margin).
    pub max_speed: f64,
    /// Floor of the acceleration spike threshold (m/s²); default 400 (~40 g):
    /// at 100 Hz this flags isolated spikes above ~2 cm, at 300 Hz above ~2 mm.
    pub min_spike_acceleration: f64,
    /// Robust part of the acceleration threshold: multiples of the scaled MAD
    /// of |a| above its median; default 8 (no false alarm on Gaussian noise).
    pub spike_mad_factor: f64,
    /// Longest gap filled (s); default 0.05 (5 frames at 100 Hz, 15 at 300 Hz).
    pub max_gap_s: f64,
    /// Noise level (m, standard deviation) above which a marker is flagged as
    /// jittery; default 0.0015.
    pub max_jitter: f64,
}

impl Default for CleanConfig {
    fn default() -> Self {
        CleanConfig {
            trim_markers: None,
            max_speed: 30.0,
            min_spike_acceleration: 400.0,
            spike_mad_factor: 8.0,
            max_gap_s: 0.05,
            max_jitter: 0.0015,
        }
    }
}

impl CleanConfig {
    /// Reads a JSON configuration (missing fields take their defaults) and
    /// validates it, so a typo or a negative threshold fails before any data
    /// is touched.
    pub fn read(path: &std::path::Path) -> Result<CleanConfig> {
        let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
        let c: CleanConfig = serde_json::from_str(&text).map_err(|e| Error::format(path, e.to_string()))?;
        c.validate().map_err(|e| match e {
            Error::Invalid(m) => Error::format(path, m),
            e => e,
        })?;
        Ok(c)
    }

    /// Checks every threshold is a positive finite number (zero is allowed for
    /// `max_gap_s`: fill nothing).
    pub fn validate(&self) -> Result<()> {
        let pos = |v: f64, name: &str| -> Result<()> {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(Error::Invalid(format!(
                    "clean config: {name} must be a positive number, got {v}"
                )))
            }
        };
        pos(self.max_speed, "max_speed")?;
        pos(self.min_spike_acceleration, "min_spike_acceleration")?;
        pos(self.spike_mad_factor, "spike_mad_factor")?;
        pos(self.max_jitter, "max_jitter")?;
        if !(self.max_gap_s.is_finite() && self.max_gap_s >= 0.0) {
            return Err(Error::Invalid(format!(
                "clean config: max_gap_s must be a non-negative number, got {}",
                self.max_gap_s
            )));
        }
        if let Some(t) = &self.trim_markers {
            if t.is_empty() {
                return Err(Error::Invalid(
                    "clean config: trim_markers is empty (leave it out to use every marker)".into(),
                ));
            }
        }
        Ok(())
    }
}

/// A run of missing frames of one marker (after spike removal).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Gap {
    /// First missing frame (index in the trimmed trial).
    pub start: usize,
    /// Number of missing frames.
    pub frames: usize,
    /// Whether the gap was filled.
    pub filled: bool,
    /// Whether the gap touches the first or last frame (cannot be interpolated).
    pub at_edge: bool,
}

/// What cleaning found and did for one marker.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct MarkerReport {
    /// Marker label.
    pub name: String,
    /// Frames missing in the trimmed input (before spike removal).
    pub missing_frames: usize,
    /// Frames removed by the velocity rule (trimmed-trial indices).
    pub speed_spikes: Vec<usize>,
    /// Frames removed by the acceleration rule (trimmed-trial indices).
    pub acceleration_spikes: Vec<usize>,
    /// Acceleration threshold used (m/s²).
    pub acceleration_threshold: f64,
    /// Gaps after spike removal.
    pub gaps: Vec<Gap>,
    /// Frames filled.
    pub filled_frames: usize,
    /// Frames still missing in the output.
    pub missing_after: usize,
    /// Estimated noise standard deviation (m); NaN with fewer than 5 consecutive samples.
    pub jitter: f64,
    /// `jitter > max_jitter`.
    pub jittery: bool,
}

/// What cleaning found and did for one trial.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TrialReport {
    /// Frames in the input.
    pub frames_in: usize,
    /// Frames in the output.
    pub frames_out: usize,
    /// Leading frames dropped.
    pub trimmed_start: usize,
    /// Trailing frames dropped.
    pub trimmed_end: usize,
    /// Spikes removed, all markers.
    pub spikes_removed: usize,
    /// Gaps found (after spike removal), all markers.
    pub gaps_found: usize,
    /// Gaps filled, all markers.
    pub gaps_filled: usize,
    /// Gaps left missing, all markers.
    pub gaps_left: usize,
    /// Markers flagged as jittery.
    pub jittery_markers: Vec<String>,
    /// Per marker.
    pub markers: Vec<MarkerReport>,
}

/// What cleaning did for a whole subject: each trial, then the markers the
/// systematic correction moved on the subject's model.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SubjectReport {
    /// Per trial, in the order given.
    pub trials: Vec<TrialReport>,
    /// The systematic-error correction over all of them.
    pub systematic: systematic::SystematicReport,
}

/// Cleans every trial of a subject ([`clean_trial`]) and then corrects the
/// model's systematic marker offsets over all the cleaned trials
/// ([`systematic::correct_subject`], CPU IK with `tasks`), because the
/// correction must see the trials as IK will. Returns the cleaned trials, the
/// corrected model and the report.
pub fn clean_subject(
    model: &crate::skeleton::Model,
    trials: &[Trc],
    tasks: &crate::kinematics::ik::TaskSet,
    cfg: &CleanConfig,
    sys: &systematic::SystematicConfig,
    settings: &crate::solve::LmSettings,
) -> Result<(Vec<Trc>, crate::skeleton::Model, SubjectReport)> {
    let mut cleaned = Vec::with_capacity(trials.len());
    let mut reports = Vec::with_capacity(trials.len());
    for (i, t) in trials.iter().enumerate() {
        let (c, r) = clean_trial(t, cfg).map_err(|e| match e {
            Error::Invalid(m) => Error::Invalid(format!("trial {i}: {m}")),
            e => e,
        })?;
        cleaned.push(c);
        reports.push(r);
    }
    let (model, systematic) = systematic::correct_subject(model, &cleaned, tasks, sys, settings)?;
    Ok((
        cleaned,
        model,
        SubjectReport {
            trials: reports,
            systematic,
        },
    ))
}

/// Leading and trailing frames to drop so that every marker in `columns` has
/// data in the first and last kept frame. Errors when no frame qualifies.
pub fn trim_range(trc: &Trc, columns: &[usize]) -> Result<(usize, usize)> {
    let n = trc.num_frames();
    let nm = trc.markers.len();
    let full = |f: usize| {
        columns.iter().all(|&m| {
            let i = (f * nm + m) * 3;
            trc.data.get(i..i + 3).is_some_and(|p| p.iter().all(|v| v.is_finite()))
        })
    };
    let first = (0..n).find(|&f| full(f));
    let last = (0..n).rev().find(|&f| full(f));
    match (first, last) {
        (Some(a), Some(b)) => Ok((a, n - 1 - b)),
        _ => Err(Error::Invalid(format!(
            "no frame of the trial has all {} trimming markers present",
            columns.len()
        ))),
    }
}

fn valid(p: &[f64; 3]) -> bool {
    p.iter().all(|v| v.is_finite())
}

fn dist(a: &[f64; 3], b: &[f64; 3]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

fn median(v: &mut [f64]) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

/// Velocity-rule spikes of one marker (metres, frame interval `dt`), removed
/// from `p` (set to NaN); returns their frames in increasing order. A sample
/// is a spike when its speed to each valid adjacent sample exceeds `vmax`;
/// repeated until nothing changes, worst first, so one bad sample does not
/// condemn its good neighbours.
pub fn remove_speed_spikes(p: &mut [[f64; 3]], dt: f64, vmax: f64) -> Vec<usize> {
    let n = p.len();
    let mut out = Vec::new();
    loop {
        let mut worst: Option<(usize, f64)> = None;
        for i in 0..n {
            if !valid(&p[i]) {
                continue;
            }
            let mut speeds = Vec::with_capacity(2);
            if i > 0 && valid(&p[i - 1]) {
                speeds.push(dist(&p[i], &p[i - 1]) / dt);
            }
            if i + 1 < n && valid(&p[i + 1]) {
                speeds.push(dist(&p[i], &p[i + 1]) / dt);
            }
            if speeds.is_empty() || speeds.iter().any(|&s| s <= vmax) {
                continue;
            }
            let s = speeds.iter().copied().fold(f64::INFINITY, f64::min);
            if worst.is_none_or(|(_, w)| s > w) {
                worst = Some((i, s));
            }
        }
        match worst {
            Some((i, _)) => {
                p[i] = [f64::NAN; 3];
                out.push(i);
            }
            None => break,
        }
    }
    out.sort_unstable();
    out
}

fn accelerations(p: &[[f64; 3]], dt: f64) -> Vec<Option<f64>> {
    let n = p.len();
    (0..n)
        .map(|i| {
            if i == 0 || i + 1 >= n || !valid(&p[i - 1]) || !valid(&p[i]) || !valid(&p[i + 1]) {
                return None;
            }
            let a: Vec<f64> = (0..3)
                .map(|k| (p[i - 1][k] - 2.0 * p[i][k] + p[i + 1][k]) / (dt * dt))
                .collect();
            Some((a[0] * a[0] + a[1] * a[1] + a[2] * a[2]).sqrt())
        })
        .collect()
}

/// The acceleration threshold of a marker (module documentation): the
/// larger of the floor and the robust `median + k · 1.4826 · MAD` of |a|.
pub fn acceleration_threshold(p: &[[f64; 3]], dt: f64, floor: f64, k: f64) -> f64 {
    let mut a: Vec<f64> = accelerations(p, dt).into_iter().flatten().collect();
    if a.is_empty() {
        return floor;
    }
    let med = median(&mut a);
    let mut dev: Vec<f64> = a.iter().map(|v| (v - med).abs()).collect();
    let mad = median(&mut dev);
    floor.max(med + k * 1.4826 * mad)
}

/// Acceleration-rule spikes of one marker: the sample with the largest |a|
/// is removed while it exceeds `threshold`; returns the frames, increasing.
pub fn remove_acceleration_spikes(p: &mut [[f64; 3]], dt: f64, threshold: f64) -> Vec<usize> {
    let mut out = Vec::new();
    for _ in 0..p.len() {
        let worst = accelerations(p, dt)
            .into_iter()
            .enumerate()
            .filter_map(|(i, a)| a.map(|a| (i, a)))
            .max_by(|x, y| x.1.total_cmp(&y.1));
        match worst {
            Some((i, a)) if a > threshold => {
                p[i] = [f64::NAN; 3];
                out.push(i);
            }
            _ => break,
        }
    }
    out.sort_unstable();
    out
}

/// Noise standard deviation (m) from fourth differences of consecutive
/// valid samples (module documentation); NaN when no 5 consecutive samples.
pub fn jitter(p: &[[f64; 3]]) -> f64 {
    const W: [f64; 5] = [1.0, -4.0, 6.0, -4.0, 1.0];
    let mut sum = 0.0;
    let mut count = 0usize;
    for w in p.windows(5) {
        if !w.iter().all(valid) {
            continue;
        }
        for k in 0..3 {
            let d: f64 = w.iter().zip(W).map(|(s, c)| c * s[k]).sum();
            sum += d * d;
            count += 1;
        }
    }
    if count == 0 {
        f64::NAN
    } else {
        (sum / count as f64 / 70.0).sqrt()
    }
}

/// Runs of missing samples: (start, length).
pub fn find_gaps(p: &[[f64; 3]]) -> Vec<(usize, usize)> {
    let mut gaps = Vec::new();
    let mut i = 0;
    while i < p.len() {
        if valid(&p[i]) {
            i += 1;
            continue;
        }
        let s = i;
        while i < p.len() && !valid(&p[i]) {
            i += 1;
        }
        gaps.push((s, i - s));
    }
    gaps
}

/// A natural cubic spline through `(x, y)` (x strictly increasing, at least
/// two points): second derivatives at the knots.
fn natural_spline(x: &[f64], y: &[f64]) -> Vec<f64> {
    let n = x.len();
    let mut m = vec![0.0; n];
    if n < 3 {
        return m;
    }
    // Tridiagonal system for m[1..n-1] (Thomas algorithm), m[0] = m[n-1] = 0.
    let mut c = vec![0.0; n];
    let mut d = vec![0.0; n];
    for i in 1..n - 1 {
        let h0 = x[i] - x[i - 1];
        let h1 = x[i + 1] - x[i];
        let a = h0;
        let b = 2.0 * (h0 + h1);
        let cc = h1;
        let r = 6.0 * ((y[i + 1] - y[i]) / h1 - (y[i] - y[i - 1]) / h0);
        let denom = b - a * c[i - 1];
        c[i] = cc / denom;
        d[i] = (r - a * d[i - 1]) / denom;
    }
    for i in (1..n - 1).rev() {
        m[i] = d[i] - c[i] * m[i + 1];
    }
    m
}

fn spline_eval(x: &[f64], y: &[f64], m: &[f64], t: f64) -> f64 {
    // Interval j with x[j] <= t <= x[j+1].
    let j = match x.partition_point(|&v| v <= t) {
        0 => 0,
        k => (k - 1).min(x.len() - 2),
    };
    let h = x[j + 1] - x[j];
    let a = (x[j + 1] - t) / h;
    let b = (t - x[j]) / h;
    a * y[j] + b * y[j + 1] + ((a * a * a - a) * m[j] + (b * b * b - b) * m[j + 1]) * h * h / 6.0
}

/// Fills the interior gaps of at most `max_frames` missing samples from a
/// natural cubic spline through all valid samples (per axis, knots at
/// `times`). Returns the gaps with whether each was filled.
pub fn fill_gaps(p: &mut [[f64; 3]], times: &[f64], max_frames: usize) -> Vec<Gap> {
    let n = p.len();
    let gaps: Vec<Gap> = find_gaps(p)
        .into_iter()
        .map(|(s, l)| {
            let at_edge = s == 0 || s + l == n;
            Gap {
                start: s,
                frames: l,
                filled: !at_edge && l <= max_frames,
                at_edge,
            }
        })
        .collect();
    if !gaps.iter().any(|g| g.filled) {
        return gaps;
    }
    let idx: Vec<usize> = (0..n).filter(|&i| valid(&p[i])).collect();
    let x: Vec<f64> = idx.iter().map(|&i| times[i]).collect();
    let fill: Vec<usize> = gaps
        .iter()
        .filter(|g| g.filled)
        .flat_map(|g| g.start..g.start + g.frames)
        .collect();
    let axes: Vec<Vec<f64>> = (0..3)
        .map(|k| {
            let y: Vec<f64> = idx.iter().map(|&i| p[i][k]).collect();
            let m = natural_spline(&x, &y);
            fill.iter().map(|&f| spline_eval(&x, &y, &m, times[f])).collect()
        })
        .collect();
    for (j, &f) in fill.iter().enumerate() {
        p[f] = [axes[0][j], axes[1][j], axes[2][j]];
    }
    gaps
}

/// Cleans one trial (module documentation); returns the cleaned trial
/// (trimmed, spikes removed, short gaps filled; file units kept) and what was
/// done. Errors on an empty trial, a marker without any sample, a bad frame
/// rate or units, or an invalid configuration.
pub fn clean_trial(trc: &Trc, cfg: &CleanConfig) -> Result<(Trc, TrialReport)> {
    cfg.validate()?;
    let n = trc.num_frames();
    let nm = trc.markers.len();
    if n == 0 || nm == 0 {
        return Err(Error::Invalid(format!("the trial is empty ({n} frames, {nm} markers)")));
    }
    if trc.data.len() != n * nm * 3 || trc.frame_numbers.len() != n {
        return Err(Error::Invalid(format!(
            "the trial's table is inconsistent: {} values for {n} frames × {nm} markers",
            trc.data.len()
        )));
    }
    if !(trc.data_rate.is_finite() && trc.data_rate > 0.0) {
        return Err(Error::Invalid(format!(
            "the trial's DataRate {} is not positive",
            trc.data_rate
        )));
    }
    let not_after = |w: &[f64]| w[1].partial_cmp(&w[0]) != Some(std::cmp::Ordering::Greater);
    if let Some(i) = trc.times.windows(2).position(not_after) {
        return Err(Error::Invalid(format!(
            "the trial's times are not strictly increasing: frame {} (Frame# {}) has time {} after {}",
            i + 2,
            trc.frame_numbers.get(i + 1).copied().unwrap_or(0),
            trc.times[i + 1],
            trc.times[i]
        )));
    }
    let to_m = trc
        .to_metres()
        .ok_or_else(|| Error::Invalid(format!("TRC units '{}' are not mm, cm or m", trc.units)))?;
    for (m, name) in trc.markers.iter().enumerate() {
        if (0..n).all(|f| !valid(&trc.position(f, m))) {
            return Err(Error::Invalid(format!("marker '{name}' has no sample in the trial")));
        }
    }
    let columns: Vec<usize> = match &cfg.trim_markers {
        None => (0..nm).collect(),
        Some(names) => names
            .iter()
            .map(|s| {
                trc.markers
                    .iter()
                    .position(|m| m == s)
                    .ok_or_else(|| Error::Invalid(format!("trim marker '{s}' is not in the trial")))
            })
            .collect::<Result<_>>()?,
    };
    let (cut0, cut1) = trim_range(trc, &columns)?;
    let keep = cut0..n - cut1;
    let nf = keep.len();
    let dt = 1.0 / trc.data_rate;
    let times: Vec<f64> = trc.times[keep.clone()].to_vec();
    let max_frames = (cfg.max_gap_s * trc.data_rate + 1e-9).floor() as usize;

    let mut out = trc.clone();
    out.times = times.clone();
    out.frame_numbers = trc.frame_numbers[keep.clone()].to_vec();
    out.data = trc.data[cut0 * nm * 3..(n - cut1) * nm * 3].to_vec();
    out.orig_num_frames = trc.orig_num_frames;

    let mut reports = Vec::with_capacity(nm);
    for (m, name) in trc.markers.iter().enumerate() {
        let mut p: Vec<[f64; 3]> = keep
            .clone()
            .map(|f| {
                let q = trc.position(f, m);
                [q[0] * to_m, q[1] * to_m, q[2] * to_m]
            })
            .collect();
        let missing_frames = p.iter().filter(|q| !valid(q)).count();
        let speed_spikes = remove_speed_spikes(&mut p, dt, cfg.max_speed);
        let thr = acceleration_threshold(&p, dt, cfg.min_spike_acceleration, cfg.spike_mad_factor);
        let acceleration_spikes = remove_acceleration_spikes(&mut p, dt, thr);
        let jit = jitter(&p);
        let gaps = fill_gaps(&mut p, &times, max_frames);
        let filled_frames = gaps.iter().filter(|g| g.filled).map(|g| g.frames).sum();
        let missing_after = p.iter().filter(|q| !valid(q)).count();
        // Only removed and filled samples are written, so untouched ones keep
        // their exact input bits (no unit round trip).
        let filled = gaps
            .iter()
            .filter(|g| g.filled)
            .flat_map(|g| g.start..g.start + g.frames);
        for f in speed_spikes.iter().chain(&acceleration_spikes).copied().chain(filled) {
            let i = (f * nm + m) * 3;
            let q = p[f];
            for k in 0..3 {
                out.data[i + k] = if valid(&q) { q[k] / to_m } else { f64::NAN };
            }
        }
        reports.push(MarkerReport {
            name: name.clone(),
            missing_frames,
            speed_spikes,
            acceleration_spikes,
            acceleration_threshold: thr,
            gaps,
            filled_frames,
            missing_after,
            jitter: jit,
            jittery: jit > cfg.max_jitter,
        });
    }
    let count = |f: &dyn Fn(&Gap) -> bool| reports.iter().flat_map(|r| &r.gaps).filter(|g| f(g)).count();
    let report = TrialReport {
        frames_in: n,
        frames_out: nf,
        trimmed_start: cut0,
        trimmed_end: cut1,
        spikes_removed: reports
            .iter()
            .map(|r| r.speed_spikes.len() + r.acceleration_spikes.len())
            .sum(),
        gaps_found: count(&|_| true),
        gaps_filled: count(&|g| g.filled),
        gaps_left: count(&|g| !g.filled),
        jittery_markers: reports.iter().filter(|r| r.jittery).map(|r| r.name.clone()).collect(),
        markers: reports,
    };
    Ok((out, report))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn natural_spline_reproduces_a_line_and_interpolates_its_knots() {
        let x: Vec<f64> = (0..20).map(|i| i as f64 * 0.01).collect();
        let y: Vec<f64> = x.iter().map(|t| 2.0 * t - 1.0).collect();
        let m = natural_spline(&x, &y);
        for t in [0.005, 0.0731, 0.1899] {
            assert!((spline_eval(&x, &y, &m, t) - (2.0 * t - 1.0)).abs() < 1e-12);
        }
        // Knots of a curved signal are hit exactly; second derivatives vanish at the ends.
        let y: Vec<f64> = x.iter().map(|t| (9.0 * t).sin()).collect();
        let m = natural_spline(&x, &y);
        assert_eq!((m[0], m[19]), (0.0, 0.0));
        for (xi, yi) in x.iter().zip(&y) {
            assert!((spline_eval(&x, &y, &m, *xi) - yi).abs() < 1e-14);
        }
        // Interior second derivatives approach the true −81 sin(9t).
        assert!((m[10] + 81.0 * (9.0 * x[10]).sin()).abs() < 0.05 * 81.0);
    }

    #[test]
    fn gaps_at_edges_are_never_filled() {
        let mut p = vec![[1.0; 3]; 10];
        p[0] = [f64::NAN; 3];
        p[9] = [f64::NAN; 3];
        p[4] = [f64::NAN; 3];
        let t: Vec<f64> = (0..10).map(|i| i as f64).collect();
        let g = fill_gaps(&mut p, &t, 3);
        assert_eq!(g.len(), 3);
        assert!(g[0].at_edge && !g[0].filled);
        assert!(g[1].filled && (p[4][0] - 1.0).abs() < 1e-12);
        assert!(g[2].at_edge && !g[2].filled && p[9][0].is_nan());
    }

    #[test]
    fn median_of_even_and_odd() {
        assert_eq!(median(&mut [3.0, 1.0, 2.0]), 2.0);
        assert_eq!(median(&mut [4.0, 1.0, 2.0, 3.0]), 2.5);
        assert!(median(&mut []).is_nan());
    }

    #[test]
    fn config_rejects_bad_thresholds() {
        let c = CleanConfig {
            max_speed: -1.0,
            ..Default::default()
        };
        assert!(c.validate().is_err());
        let c = CleanConfig {
            max_gap_s: f64::NAN,
            ..Default::default()
        };
        assert!(c.validate().is_err());
        assert!(CleanConfig::default().validate().is_ok());
    }
}
