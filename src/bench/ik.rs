//! `odah bench ik`: stage-1 IK on a trial, time and error side by side, with
//! OpenSim 4.6's own InverseKinematicsTool run in the same process tree as the
//! baseline when it is installed (`ODAH_PYTHON` with `opensim`).

use crate::formats::{mot, osim, trc};
use crate::gpu::ContextOptions;
use crate::kinematics::ik::{self, IkConfig, IkReport};
use crate::kinematics::ik::{frames_in_range, FrameProblem, IkModel, IkSetup, IkTasks};
use crate::kinematics::metrics;
use crate::{Error, Result};
use serde::Serialize;
use std::path::{Path, PathBuf};

/// One solver's figures.
#[derive(Debug, Serialize)]
pub struct IkRow {
    /// What ran.
    pub method: String,
    /// Solve time (s).
    pub seconds: f64,
    /// Frames per second.
    pub frames_per_s: f64,
    /// Total RMSE (the method's eq. 2) of its solution, m, computed by odah's
    /// f64 FK for every row alike.
    pub total_rmse_m: f64,
    /// Largest |this − reference .mot| (e.g. OpenSim converged at 1e-8) over
    /// coordinates and frames, in the .mot's units (degrees for rotations),
    /// with the coordinate.
    pub max_diff_vs_reference: Option<(String, f64)>,
}

/// What one run measured.
#[derive(Debug, Serialize)]
pub struct IkBench {
    /// The setup solved.
    pub setup: PathBuf,
    /// Frames solved.
    pub frames: usize,
    /// odah's f64 CPU path, one thread.
    pub cpu: IkRow,
    /// odah's device batch, when a device could be opened.
    pub gpu: Option<IkRow>,
    /// The device and what it did (submits, device time by timestamps).
    pub device: Option<crate::kinematics::ik::DeviceReport>,
    /// Why the device row is missing.
    pub gpu_error: Option<String>,
    /// Largest |device − CPU| over coordinates and frames (the .mot's units).
    pub gpu_vs_cpu: Option<(String, f64)>,
    /// OpenSim 4.6's InverseKinematicsTool, when installed.
    pub opensim: Option<IkRow>,
    /// The accuracy OpenSim was run at.
    pub opensim_accuracy: f64,
    /// Runs of each odah path; their median time is reported (OpenSim runs once).
    pub reps: usize,
}

fn row(method: String, r: &IkReport, ours: &mot::Storage, reference: Option<&mot::Storage>) -> IkRow {
    IkRow {
        method,
        seconds: r.solve_seconds,
        frames_per_s: r.frames_per_second,
        total_rmse_m: r.total_rmse,
        max_diff_vs_reference: reference.and_then(|m| max_diff(ours, m)),
    }
}

impl IkBench {
    /// A human-readable table.
    pub fn table(&self) -> String {
        let mut s = format!(
            "IK {} ({} frames; odah: median of {} runs)\n",
            self.setup.display(),
            self.frames,
            self.reps
        );
        s += &format!(
            "{:<40}{:>9}{:>10}{:>12}{:>11}   {}\n",
            "", "s", "frames/s", "total RMSE", "speed-up", "max |Δ| vs reference (deg / m)"
        );
        let base = self.opensim.as_ref().map(|o| o.seconds);
        let line = |r: &IkRow| {
            let up = base.map_or("".into(), |b| format!("{:.0}x", b / r.seconds));
            let d = r
                .max_diff_vs_reference
                .as_ref()
                .map_or(String::new(), |(c, d)| format!("{d:.4} ({c})"));
            format!(
                "{:<40}{:>9.3}{:>10.0}{:>9.3} mm{:>11}   {d}\n",
                r.method,
                r.seconds,
                r.frames_per_s,
                r.total_rmse_m * 1e3,
                up
            )
        };
        s += &line(&self.cpu);
        match (&self.gpu, &self.device) {
            (Some(g), Some(d)) => {
                s += &line(g);
                let per_eval = d.stats.device_ms / d.stats.evaluations.max(1) as f64;
                s += &format!(
                    "  device: {}, {} frames per batch, {} submits, {:.1} evaluations per frame; \
                     FK + normals passes {:.1} ms by timestamps ({:.3} ms per submit, {:.0} % of the solve)\n",
                    d.name,
                    d.chunk,
                    d.stats.evaluations,
                    d.stats.frames as f64 / self.frames.max(1) as f64,
                    d.stats.device_ms,
                    per_eval,
                    100.0 * d.stats.device_ms / (g.seconds * 1e3)
                );
            }
            _ => {
                s += &format!(
                    "odah device batch: not run ({})\n",
                    self.gpu_error.as_deref().unwrap_or("no device")
                )
            }
        }
        if let Some((c, d)) = &self.gpu_vs_cpu {
            s += &format!("  max |device − CPU|: {d:.4} ({c})\n");
        }
        match &self.opensim {
            Some(o) => s += &line(o),
            None => s += &format!(
                "OpenSim 4.6 (accuracy {:e})               not installed (ODAH_PYTHON with opensim==4.6) — baseline skipped\n",
                self.opensim_accuracy
            ),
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

/// Total RMSE (eq. 2) of `motion` against the trial, by odah's f64 FK, so
/// that OpenSim's solution is scored exactly as odah's are.
fn total_rmse_of(setup: &Path, model: &Path, trc_path: &Path, motion: &mot::Storage) -> Result<f64> {
    let ik = IkModel::new(osim::read_osim(model)?)?;
    let s = IkSetup::read(setup)?;
    let data = trc::read_trc(trc_path)?;
    let tasks = IkTasks::resolve(&ik, &s.tasks, &data.markers)?;
    let cols = tasks.trc_columns(&data);
    let frames = frames_in_range(&data, s.time_range);
    let (_, qs) = crate::kinematics::forward::motion_to_coordinates(&ik.model, motion)?;
    if qs.len() != frames.len() {
        return Err(Error::Invalid(format!(
            "the motion has {} rows for {} frames",
            qs.len(),
            frames.len()
        )));
    }
    let to_m = data.to_metres().unwrap_or(1.0);
    let mut res = Vec::with_capacity(frames.len());
    for (&f, q) in frames.iter().zip(&qs) {
        let targets = tasks.targets(&data, &cols, f, to_m);
        let now = tasks.at_time(data.times[f]);
        let p = FrameProblem {
            ik: &ik,
            tasks: &now,
            targets: &targets,
        };
        res.push(p.marker_residuals(&ik.parameters(q))?);
    }
    Ok(metrics::total_rmse(&metrics::marker_rmse(&res)))
}

/// Runs odah's IK on the CPU and on the device and, where available,
/// OpenSim's, on the same inputs.
#[allow(clippy::too_many_arguments)]
pub fn run(
    ctx: &ContextOptions,
    setup: &Path,
    model: &Path,
    trc: &Path,
    reference: Option<&Path>,
    accuracy: f64,
    chunk: usize,
    reps: usize,
) -> Result<IkBench> {
    let dir = std::env::temp_dir().join(format!("odah-bench-ik-{}", std::process::id()));
    std::fs::create_dir_all(&dir).map_err(|e| Error::io(&dir, e))?;
    let reference = reference.map(mot::read_mot).transpose()?;
    let solve = |name: &str, gpu: Option<ContextOptions>| -> Result<(IkReport, mot::Storage)> {
        let out = dir.join(format!("{name}.mot"));
        let opts = IkConfig {
            model: Some(model.to_path_buf()),
            marker_file: Some(trc.to_path_buf()),
            output_motion: Some(out.clone()),
            errors_file: Some(dir.join(format!("{name}_errors.sto"))),
            gpu,
            chunk: Some(chunk),
            profile: true,
            ..Default::default()
        };
        // The median of `reps` runs (this VM's timings vary by ±30 %); the
        // solutions are identical, and the last one's report is kept.
        let mut times = Vec::with_capacity(reps.max(1));
        let mut r = ik::run(Some(setup), &opts)?;
        times.push(r.solve_seconds);
        for _ in 1..reps.max(1) {
            r = ik::run(Some(setup), &opts)?;
            times.push(r.solve_seconds);
        }
        times.sort_by(f64::total_cmp);
        r.solve_seconds = times[times.len() / 2];
        r.frames_per_second = r.frames as f64 / r.solve_seconds.max(1e-12);
        Ok((r, mot::read_mot(&out)?))
    };
    let (cpu_rep, cpu_mot) = solve("cpu", None)?;
    let cpu = row(
        "odah CPU (f64, 1 thread)".into(),
        &cpu_rep,
        &cpu_mot,
        reference.as_ref(),
    );
    let (gpu, device, gpu_error, gpu_vs_cpu) = match solve("gpu", Some(ctx.clone())) {
        Ok((r, m)) => (
            Some(row("odah device batch".into(), &r, &m, reference.as_ref())),
            r.device.clone(),
            None,
            max_diff(&m, &cpu_mot),
        ),
        Err(e) => (None, None, Some(e.to_string()), None),
    };
    let python = std::env::var("ODAH_PYTHON").unwrap_or_else(|_| "python3".into());
    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/tools/bench_opensim_ik.py");
    let os_out = dir.join("opensim.mot");
    let has_opensim = std::process::Command::new(&python)
        .args(["-c", "import opensim"])
        .stderr(std::process::Stdio::null())
        .status()
        .is_ok_and(|s| s.success());
    let opensim = if has_opensim {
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
        let t: Option<f64> = text
            .lines()
            .find_map(|l| l.strip_prefix("s "))
            .and_then(|v| v.trim().parse().ok());
        match t {
            Some(t) => {
                let m = mot::read_mot(&os_out)?;
                Some(IkRow {
                    method: format!("OpenSim 4.6 (accuracy {accuracy:e})"),
                    seconds: t,
                    frames_per_s: cpu_rep.frames as f64 / t,
                    total_rmse_m: total_rmse_of(setup, model, trc, &m)?,
                    max_diff_vs_reference: reference.as_ref().and_then(|r| max_diff(&m, r)),
                })
            }
            None => None,
        }
    } else {
        None
    };
    let _ = std::fs::remove_dir_all(&dir);
    Ok(IkBench {
        setup: setup.to_path_buf(),
        frames: cpu_rep.frames,
        cpu,
        gpu,
        device,
        gpu_error,
        gpu_vs_cpu,
        opensim,
        opensim_accuracy: accuracy,
        reps: reps.max(1),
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
