//! `odah bench ik`: stage-1 IK on a trial, time and error side by side, with
//! OpenSim 4.6's own InverseKinematicsTool run in the same process tree as the
//! baseline when it is installed (`ODAH_PYTHON` with `opensim`).

use crate::formats::mot;
use crate::ik::cli::{run_ik, IkOptions};
use crate::{Error, Result};
use serde::Serialize;
use std::path::{Path, PathBuf};

/// What one run measured.
#[derive(Debug, Serialize)]
pub struct IkBench {
    /// The setup solved.
    pub setup: PathBuf,
    /// Frames solved.
    pub frames: usize,
    /// odah's solve time, s (one thread).
    pub odah_s: f64,
    /// odah frames per second.
    pub odah_frames_per_s: f64,
    /// odah's total RMSE (the method's eq. 2), m.
    pub odah_total_rmse_m: f64,
    /// OpenSim's run() time at the same accuracy, s, when it ran.
    pub opensim_s: Option<f64>,
    /// The accuracy OpenSim was run at.
    pub opensim_accuracy: f64,
    /// Largest |odah − OpenSim (this run)| over coordinates and frames, in the
    /// .mot's units (degrees for rotations), with the coordinate.
    pub max_diff_vs_opensim: Option<(String, f64)>,
    /// Largest |odah − reference .mot|, e.g. OpenSim converged at 1e-8.
    pub max_diff_vs_reference: Option<(String, f64)>,
}

impl IkBench {
    /// A human-readable table.
    pub fn table(&self) -> String {
        let mut s = format!("IK {} ({} frames)\n", self.setup.display(), self.frames);
        s += &format!("{:<34}{:>10}{:>12}\n", "", "s", "frames/s");
        s += &format!(
            "{:<34}{:>10.3}{:>12.0}   total RMSE {:.3} mm\n",
            "odah (CPU f64, 1 thread)",
            self.odah_s,
            self.odah_frames_per_s,
            self.odah_total_rmse_m * 1e3
        );
        match self.opensim_s {
            Some(t) => {
                s += &format!(
                    "{:<34}{:>10.3}{:>12.0}   speed-up {:.0}x\n",
                    format!("OpenSim 4.6 (accuracy {:e})", self.opensim_accuracy),
                    t,
                    self.frames as f64 / t,
                    t / self.odah_s
                )
            }
            None => s +=
                "OpenSim 4.6                        not installed (ODAH_PYTHON with opensim==4.6) — baseline skipped\n",
        }
        if let Some((c, d)) = &self.max_diff_vs_opensim {
            s += &format!("max |odah − OpenSim (this run)|: {d:.4} ({c})\n");
        }
        if let Some((c, d)) = &self.max_diff_vs_reference {
            s += &format!("max |odah − reference .mot|:    {d:.4} ({c})\n");
        }
        s
    }
}

/// Largest difference between two motions over the columns and rows they share.
fn max_diff(a: &mot::Storage, b: &mot::Storage) -> Option<(String, f64)> {
    let rows = a.data.len() / a.labels.len().max(1);
    let rows_b = b.data.len() / b.labels.len().max(1);
    if rows != rows_b {
        return None;
    }
    let mut best: Option<(String, f64)> = None;
    for (i, l) in a.labels.iter().enumerate() {
        if l == "time" {
            continue;
        }
        let Some(j) = b.column(l) else { continue };
        for r in 0..rows {
            let d = (a.row(r)[i] - b.row(r)[j]).abs();
            if best.as_ref().is_none_or(|(_, m)| d > *m) {
                best = Some((l.clone(), d));
            }
        }
    }
    best
}

/// Runs odah's IK and, where available, OpenSim's on the same inputs.
pub fn run(setup: &Path, model: &Path, trc: &Path, reference: Option<&Path>, accuracy: f64) -> Result<IkBench> {
    let dir = std::env::temp_dir().join(format!("odah-bench-ik-{}", std::process::id()));
    std::fs::create_dir_all(&dir).map_err(|e| Error::io(&dir, e))?;
    let out = dir.join("odah.mot");
    let opts = IkOptions {
        model: Some(model.to_path_buf()),
        marker_file: Some(trc.to_path_buf()),
        output_motion: Some(out.clone()),
        errors_file: Some(dir.join("odah_errors.sto")),
        ..Default::default()
    };
    let report = run_ik(Some(setup), &opts)?;
    let ours = mot::read_mot(&out)?;
    let max_diff_vs_reference = match reference {
        Some(r) => max_diff(&ours, &mot::read_mot(r)?),
        None => None,
    };
    let python = std::env::var("ODAH_PYTHON").unwrap_or_else(|_| "python3".into());
    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/tools/bench_opensim_ik.py");
    let os_out = dir.join("opensim.mot");
    let has_opensim = std::process::Command::new(&python)
        .args(["-c", "import opensim"])
        .stderr(std::process::Stdio::null())
        .status()
        .is_ok_and(|s| s.success());
    let (opensim_s, max_diff_vs_opensim) = if has_opensim {
        let o = std::process::Command::new(&python)
            .arg(script)
            .arg("--setup")
            .arg(setup)
            .arg("--model")
            .arg(model)
            .arg("--trc")
            .arg(trc)
            .arg("--out")
            .arg(&os_out)
            .args(["--accuracy", &accuracy.to_string()])
            .output()
            .map_err(|e| Error::io(script, e))?;
        let text = String::from_utf8_lossy(&o.stdout);
        let t = text
            .lines()
            .find_map(|l| l.strip_prefix("s "))
            .and_then(|v| v.trim().parse().ok());
        let d = if t.is_some() {
            max_diff(&ours, &mot::read_mot(&os_out)?)
        } else {
            None
        };
        (t, d)
    } else {
        (None, None)
    };
    let _ = std::fs::remove_dir_all(&dir);
    Ok(IkBench {
        setup: setup.to_path_buf(),
        frames: report.frames,
        odah_s: report.solve_seconds,
        odah_frames_per_s: report.frames_per_second,
        odah_total_rmse_m: report.total_rmse,
        opensim_s,
        opensim_accuracy: accuracy,
        max_diff_vs_opensim,
        max_diff_vs_reference,
    })
}

/// The inputs `odah bench ik` uses for any not given: the Rajagopal walking
/// trial of the shared fixtures, with OpenSim's scaled model and its converged
/// (1e-8) IK as the reference. Returns (setup, model, trc, reference).
pub fn default_inputs(
    setup: Option<PathBuf>,
    model: Option<PathBuf>,
    trc: Option<PathBuf>,
    reference: Option<PathBuf>,
) -> Result<(PathBuf, PathBuf, PathBuf, Option<PathBuf>)> {
    let fx = super::fixtures_dir().join("opensim/rajagopal");
    let pick = |given: Option<PathBuf>, rel: &str| -> Result<PathBuf> {
        given
            .or_else(|| Some(fx.join(rel)).filter(|p| p.exists()))
            .ok_or_else(|| {
                Error::Invalid(format!(
                    "no fixtures at {} to default to: give --setup, --model and --trc",
                    fx.display()
                ))
            })
    };
    let reference = reference.or_else(|| Some(fx.join("opensim-4.6/ik_walk_acc1e-08.mot")).filter(|p| p.exists()));
    Ok((
        pick(setup, "IK/ik_setup_walk.xml")?,
        pick(model, "opensim-4.6/subject_scaled_walk.osim")?,
        pick(trc, "ExpData/motion_capture_walk.trc")?,
        reference,
    ))
}
