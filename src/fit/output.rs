//! What `odah fit` writes: the body parameters per frame (npz and JSON),
//! the layout it used, and the method's eq. 3 errors like its Tables 3–4.

use super::layout::Layout;
use crate::formats::atomic_write;
use crate::formats::npy::{self, Array, DType};
use crate::Result;
use glam::DVec3;
use serde::Serialize;
use std::io::Write;
use std::path::Path;

/// One fitted trial.
#[derive(Debug, Clone, Serialize, serde::Deserialize)]
pub struct TrialOutput {
    /// Trial name (the motion file's stem).
    pub trial: String,
    /// The motion file fitted (as given), for the stages that follow.
    pub motion: String,
    /// Frame times (s).
    pub times: Vec<f64>,
    /// Axis-angle per frame and joint.
    pub poses: Vec<Vec<[f64; 3]>>,
    /// Root translation per frame.
    pub transl: Vec<[f64; 3]>,
    /// Eq. 3 per skin marker (m), layout order.
    pub marker_error_m: Vec<(String, f64)>,
    /// The same for the markers the fit gave no weight (not applied by the
    /// IK task set), reported apart and left out of every mean.
    #[serde(default)]
    pub unused_marker_error_m: Vec<(String, f64)>,
    /// The same for the joint centres.
    pub joint_error_m: Vec<(String, f64)>,
    /// Mean over the skin markers.
    pub mean_marker_error_m: f64,
    /// Mean over joints.
    pub mean_joint_error_m: f64,
    /// Largest skin-marker distance in any frame.
    pub max_marker_error_m: f64,
    /// Frames whose solve met a tolerance before the iteration budget.
    pub converged_frames: usize,
    /// Seconds spent in the pose fit. Not written to fit.json: a dataset's
    /// files must be the same bytes on every run (timings go to the log).
    #[serde(skip)]
    pub fit_seconds: f64,
}

impl TrialOutput {
    /// Assembles a trial's output from per-frame poses and point distances.
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        trial: &str,
        times: Vec<f64>,
        poses: Vec<Vec<DVec3>>,
        transl: Vec<DVec3>,
        layout: &Layout,
        distances: &[Vec<f64>],
        converged_frames: usize,
        fit_seconds: f64,
    ) -> TrialOutput {
        let per = super::mean_per_point(distances);
        let nm = layout.markers.len();
        let used: Vec<bool> = layout.markers.iter().map(|m| m.is_skin()).collect();
        let named = |keep: bool| -> Vec<(String, f64)> {
            layout
                .markers
                .iter()
                .zip(&per[..nm])
                .zip(&used)
                .filter(|(_, &u)| u == keep)
                .map(|((m, &e), _)| (m.name.clone(), e))
                .collect()
        };
        let (marker_error_m, unused_marker_error_m) = (named(true), named(false));
        let joint_error_m: Vec<(String, f64)> = layout
            .joints
            .iter()
            .zip(&per[nm..])
            .map(|(j, &e)| (j.opensim.clone(), e))
            .collect();
        let max = distances
            .iter()
            .flat_map(|d| d[..nm].iter().zip(&used).filter(|(_, &u)| u).map(|(&e, _)| e))
            .fold(0.0, f64::max);
        let used_mean = super::mean(&marker_error_m.iter().map(|m| m.1).collect::<Vec<_>>());
        TrialOutput {
            trial: trial.to_string(),
            motion: String::new(),
            times,
            poses: poses.iter().map(|p| p.iter().map(|v| v.to_array()).collect()).collect(),
            transl: transl.iter().map(|v| v.to_array()).collect(),
            mean_marker_error_m: used_mean,
            mean_joint_error_m: super::mean(&per[nm..]),
            max_marker_error_m: max,
            marker_error_m,
            unused_marker_error_m,
            joint_error_m,
            converged_frames,
            fit_seconds,
        }
    }

    /// `<trial>.npz`: betas, poses `[F,J,3]`, transl `[F,3]`, times `[F]` —
    /// what `odah body pose/render --params` and smplx read.
    pub fn write_npz(&self, path: &Path, betas: &[f64]) -> Result<()> {
        let f = self.poses.len();
        let j = self.poses.first().map_or(0, |p| p.len());
        let b = Array::new(vec![betas.len()], betas.to_vec(), DType::F64);
        let p = Array::new(
            vec![f, j, 3],
            self.poses.iter().flatten().flatten().copied().collect(),
            DType::F64,
        );
        let t = Array::new(vec![f, 3], self.transl.iter().flatten().copied().collect(), DType::F64);
        let tm = Array::new(vec![f], self.times.clone(), DType::F64);
        npy::write_npz(path, &[("betas", &b), ("poses", &p), ("transl", &t), ("times", &tm)])
    }
}

/// The whole subject: shape, layout and every trial (fit.json).
#[derive(Debug, Clone, Serialize, serde::Deserialize)]
pub struct SubjectOutput {
    /// Body model used.
    pub body: String,
    /// Scaled OpenSim model.
    pub model: String,
    /// Shape coefficients.
    pub betas: Vec<f64>,
    /// Eq. 3 at the standing frame, per point (markers then joints), m.
    pub static_errors_m: Vec<(String, f64)>,
    /// Each joint correspondence's offset calibrated on the standing frame
    /// (its length, m): where the body's joint and OpenSim's differ before
    /// the pose fit.
    #[serde(default)]
    pub joint_offsets_m: Vec<(String, f64)>,
    /// Trials.
    pub trials: Vec<TrialOutput>,
    /// Eq. 3 over all trials (the method's Table 4 figure), m.
    pub participant_marker_error_m: f64,
    /// The same for the joint centres.
    pub participant_joint_error_m: f64,
}

/// Table 3 as CSV: one row per marker and joint with its error per trial.
pub fn write_table(path: &Path, s: &SubjectOutput) -> Result<()> {
    atomic_write(path, |w| {
        write!(w, "point,kind")?;
        for t in &s.trials {
            write!(w, ",{}", t.trial)?;
        }
        writeln!(w, ",mean")?;
        let Some(first) = s.trials.first() else { return Ok(()) };
        let rows = |kind: &str, get: &dyn Fn(&TrialOutput) -> &Vec<(String, f64)>, w: &mut dyn Write| {
            for (i, (name, _)) in get(first).iter().enumerate() {
                write!(w, "{name},{kind}")?;
                let mut sum = 0.0;
                for t in &s.trials {
                    let e = get(t)[i].1;
                    sum += e;
                    write!(w, ",{e:.5}")?;
                }
                writeln!(w, ",{:.5}", sum / s.trials.len() as f64)?;
            }
            std::io::Result::Ok(())
        };
        rows("marker", &|t| &t.marker_error_m, w)?;
        rows("joint", &|t| &t.joint_error_m, w)?;
        rows("unused marker", &|t| &t.unused_marker_error_m, w)?;
        Ok(())
    })
}

/// Writes fit.json.
pub fn write_json(path: &Path, s: &SubjectOutput) -> Result<()> {
    let text = serde_json::to_string_pretty(s).map_err(|e| crate::Error::Invalid(e.to_string()))?;
    atomic_write(path, |w| w.write_all(text.as_bytes()))
}
