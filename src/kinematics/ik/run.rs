//! The logic of `odah ik`: read the setup (or take files directly), solve,
//! write OpenSim's outputs, and report timing and the method's metrics.

use super::{frames_in_range, output, solve_trial, IkModel, IkSetup, IkTasks, TaskSet, TrialSolution};
use crate::formats::{osim, trc};
use crate::kinematics::metrics;
use crate::solve::LmSettings;
use crate::{Error, Result};
use serde::Serialize;
use std::path::{Path, PathBuf};

/// Overrides of what the setup file says (all optional; without a setup
/// file the model, marker file and output must be given).
#[derive(Debug, Clone, Default)]
pub struct IkConfig {
    /// Model instead of `model_file`.
    pub model: Option<PathBuf>,
    /// Marker trajectories instead of `marker_file`.
    pub marker_file: Option<PathBuf>,
    /// Output motion instead of `output_motion_file`.
    pub output_motion: Option<PathBuf>,
    /// Marker-error file (default: OpenSim's `<results_directory>/<name>_ik_marker_errors.sto`).
    pub errors_file: Option<PathBuf>,
    /// Model marker locations file (default: OpenSim's name when the setup asks for it).
    pub locations_file: Option<PathBuf>,
    /// JSON report.
    pub report: Option<PathBuf>,
    /// Solver settings (default: converged far below OpenSim's 1e-8).
    pub settings: Option<LmSettings>,
    /// Trial-selection criteria (default: the method's limits).
    pub criteria: Option<metrics::SelectionCriteria>,
    /// Solve on this Vulkan device, batched ([`super::gpu`]), instead of the
    /// f64 CPU path.
    pub gpu: Option<crate::gpu::ContextOptions>,
    /// Frames per device batch (default [`super::gpu::DEFAULT_CHUNK`]).
    pub chunk: Option<usize>,
    /// Time the device passes by timestamps (into [`IkReport::device`]).
    pub profile: bool,
    /// Write only the outputs named here, none by the setup's
    /// `results_directory` or report flags: the pipeline writes only inside
    /// its dataset, whatever a study's setup file says.
    pub only_these_outputs: bool,
}

/// What the device did in a `--gpu` solve.
#[derive(Debug, Clone, Serialize)]
pub struct DeviceReport {
    /// The device's name.
    pub name: String,
    /// Frames per batch.
    pub chunk: usize,
    /// Building the passes and uploading the model and tasks (s; about 0 when
    /// an earlier trial's were reused), not in [`IkReport::solve_seconds`].
    pub setup_seconds: f64,
    /// Submits, frames evaluated and device time (with `profile`).
    pub stats: super::gpu::DeviceStats,
}

/// What a run did.
#[derive(Debug, Clone, Serialize)]
pub struct IkReport {
    /// Frames solved.
    pub frames: usize,
    /// Marker tasks used.
    pub markers: usize,
    /// Solve time (s), excluding file I/O.
    pub solve_seconds: f64,
    /// Frames per second of the solve.
    pub frames_per_second: f64,
    /// Mean solver proposals per frame.
    pub mean_iterations: f64,
    /// Frames that hit the iteration limit.
    pub unconverged_frames: usize,
    /// Eq. 2 of the method (m).
    pub total_rmse: f64,
    /// Mean over frames of OpenSim's marker_error_RMS (m), over the frames
    /// with marker data.
    pub mean_marker_error_rms: f64,
    /// Times (s) of the frames where no marker a task names has data (a
    /// raw trial's ragged start, say): each keeps the pose of the
    /// neighbouring frame solved before it, and its marker errors are NaN
    /// (missing) in the errors file. Listed so that nothing about them is
    /// silent.
    pub frames_without_data: Vec<f64>,
    /// Largest marker error over the trial (m).
    pub max_marker_error: f64,
    /// Selection with the method's default limits.
    pub selection: metrics::Decision,
    /// The device solve's figures, when it ran on one.
    pub device: Option<DeviceReport>,
    /// Files written.
    pub written: Vec<PathBuf>,
}

impl IkReport {
    /// A few lines for the terminal: what was solved, how fast, how well.
    pub fn summary(&self) -> String {
        let mut s = format!(
            "IK: {} frames, {} markers in {:.3} s ({:.0} frames/s, {:.1} solver proposals/frame, {} unconverged)\n\
             total RMSE (method eq. 2) {:.2} mm, mean marker RMS {:.2} mm, max marker error {:.2} mm\n\
             selection: {}",
            self.frames,
            self.markers,
            self.solve_seconds,
            self.frames_per_second,
            self.mean_iterations,
            self.unconverged_frames,
            self.total_rmse * 1e3,
            self.mean_marker_error_rms * 1e3,
            self.max_marker_error * 1e3,
            if self.selection.passed { "passed" } else { "rejected" }
        );
        if let (Some(first), Some(last)) = (self.frames_without_data.first(), self.frames_without_data.last()) {
            let n = self.frames_without_data.len();
            let (which, have) = match n {
                1 => (format!("1 frame (at {first:.3} s)"), "has"),
                _ => (format!("{n} frames ({first:.3} to {last:.3} s)"), "have"),
            };
            s.push_str(&format!(
                "\n{which} {have} no data for any marker: the pose is the neighbouring solved frame's, the \
                 marker errors are missing (NaN) in the errors file and left out of the means above"
            ));
        }
        if let Some(d) = &self.device {
            s.push_str(&format!(
                "\ndevice: {} ({} frames per batch, {} submits, {:.1} evaluations per frame)",
                d.name,
                d.chunk,
                d.stats.evaluations,
                d.stats.frames as f64 / self.frames.max(1) as f64
            ));
        }
        for v in &self.selection.violations {
            s.push_str(&format!(
                "\n  {}: RMSE {:.2} mm > {:.2} mm in {} frames",
                v.marker,
                v.rmse * 1e3,
                v.limit * 1e3,
                v.frames.len()
            ));
        }
        if !self.selection.total_ok {
            s.push_str(&format!(
                "\n  total RMSE {:.2} mm > {:.2} mm",
                self.selection.total_rmse * 1e3,
                self.selection.total_limit * 1e3
            ));
        }
        for p in &self.written {
            s.push_str(&format!("\nwrote {}", p.display()));
        }
        s
    }
}

/// Runs IK as the setup file (if any) and the overrides say. Without a
/// setup, every marker in both the model and the data is a task of weight 1.
pub fn run(setup: Option<&Path>, opts: &IkConfig) -> Result<IkReport> {
    match &opts.gpu {
        None => run_with(setup, opts, None),
        Some(c) => {
            let ctx = crate::gpu::Context::new(c)?;
            let mut cache = None;
            run_with(setup, opts, Some((&ctx, &mut cache)))
        }
    }
}

/// [`run`] on a device the caller keeps across trials: `device` holds the
/// Vulkan context and the device IK of the previous trial, which is reused
/// when this trial has the same model and task set (a subject's trials
/// usually do), so its passes are built once per subject, not per trial.
/// `None` solves on the CPU whatever `opts.gpu` says.
pub fn run_with<'c>(
    setup: Option<&Path>,
    opts: &IkConfig,
    device: Option<(&'c crate::gpu::Context, &mut Option<super::gpu::DeviceIk<'c>>)>,
) -> Result<IkReport> {
    let setup = setup.map(IkSetup::read).transpose()?;
    let need = |o: &Option<PathBuf>, s: Option<&PathBuf>, what: &str| -> Result<PathBuf> {
        o.clone().or_else(|| s.cloned()).ok_or_else(|| {
            Error::Invalid(format!(
                "no {what}: give it on the command line or in the setup's <{}>",
                match what {
                    "model" => "model_file",
                    "marker file" => "marker_file",
                    _ => "output_motion_file",
                }
            ))
        })
    };
    let st = setup.as_ref();
    let model_path = need(&opts.model, st.and_then(|s| s.model_file.as_ref()), "model")?;
    let trc_path = need(
        &opts.marker_file,
        st.and_then(|s| s.marker_file.as_ref()),
        "marker file",
    )?;
    let out = need(
        &opts.output_motion,
        st.and_then(|s| s.output_motion_file.as_ref()),
        "output motion",
    )?;
    let model = osim::read_osim(&model_path)?;
    let data = trc::read_trc(&trc_path)?;
    let ik = IkModel::new(model)?;
    let ts = match st {
        Some(s) => s.tasks.clone(),
        None => TaskSet {
            markers: ik
                .model
                .markers
                .iter()
                .map(|m| super::setup::MarkerTaskSpec {
                    name: m.name.clone(),
                    apply: true,
                    weight: 1.0,
                })
                .collect(),
            coordinates: vec![],
        },
    };
    let series = match st.and_then(|s| s.coordinate_file.as_ref()) {
        Some(p)
            if ts
                .coordinates
                .iter()
                .any(|c| c.apply && c.value == super::CoordinateValue::FromFile) =>
        {
            Some(super::CoordinateSeries::read(p, &ik.model)?)
        }
        _ => None,
    };
    let tasks = IkTasks::resolve_with(&ik, &ts, &data.markers, series.as_ref()).map_err(|e| match e {
        Error::Invalid(m) => Error::Invalid(format!("{} with {}: {m}", model_path.display(), trc_path.display())),
        e => e,
    })?;
    let frames = frames_in_range(&data, st.and_then(|s| s.time_range));
    if frames.is_empty() {
        return Err(Error::Invalid(format!(
            "{}: no frame lies in the time range {}",
            trc_path.display(),
            match st.and_then(|s| s.time_range) {
                Some([a, b]) => format!("{a} to {b} s (the setup's time_range)"),
                None => "(the whole trial: it has no frames)".into(),
            }
        )));
    }
    let settings = opts.settings.clone().unwrap_or_default();
    let (sol, secs, device) = match device {
        None => {
            let t0 = std::time::Instant::now();
            let sol = solve_trial(&ik, &tasks, &data, &frames, None, &settings)?;
            (sol, t0.elapsed().as_secs_f64(), None)
        }
        Some((ctx, cache)) => {
            let t0 = std::time::Instant::now();
            if !cache.as_ref().is_some_and(|d| d.serves(&ik, &tasks)) {
                *cache = Some(super::gpu::DeviceIk::new(ctx, &ik, &tasks, opts.profile)?);
            }
            let dev = cache.as_ref().expect("built above");
            let setup_seconds = t0.elapsed().as_secs_f64();
            let chunk = opts.chunk.unwrap_or(super::gpu::DEFAULT_CHUNK).max(1);
            let before = dev.stats();
            let t0 = std::time::Instant::now();
            let sol = super::gpu::solve_trial_device(dev, &ik, &tasks, &data, &frames, None, &settings, chunk)?;
            let secs = t0.elapsed().as_secs_f64();
            let after = dev.stats();
            let rep = DeviceReport {
                name: ctx.device_name(),
                chunk,
                setup_seconds,
                stats: super::gpu::DeviceStats {
                    evaluations: after.evaluations - before.evaluations,
                    frames: after.frames - before.frames,
                    device_ms: after.device_ms - before.device_ms,
                },
            };
            (sol, secs, Some(rep))
        }
    };

    let mut written = Vec::new();
    crate::formats::ensure_parent(&out)?;
    output::write_motion(&out, &ik.model, &sol)?;
    written.push(out.clone());
    let results_dir = st.map(|s| s.results_directory.clone());
    let name = st.map(|s| s.name.clone()).unwrap_or_else(|| {
        out.file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_else(|| "ik".into())
    });
    let default_in = |suffix: &str| -> PathBuf {
        let dir = results_dir
            .clone()
            .unwrap_or_else(|| out.parent().map(Path::to_path_buf).unwrap_or_default());
        dir.join(format!("{name}{suffix}"))
    };
    let setup_may = !opts.only_these_outputs;
    let errors = opts
        .errors_file
        .clone()
        .or_else(|| (setup_may && st.is_none_or(|s| s.report_errors)).then(|| default_in("_ik_marker_errors.sto")));
    if let Some(p) = errors {
        crate::formats::ensure_parent(&p)?;
        output::write_marker_errors(&p, &sol)?;
        written.push(p);
    }
    let locations = opts.locations_file.clone().or_else(|| {
        (setup_may && st.is_some_and(|s| s.report_marker_locations))
            .then(|| default_in("_ik_model_marker_locations.sto"))
    });
    if let Some(p) = locations {
        crate::formats::ensure_parent(&p)?;
        output::write_marker_locations(&p, &sol)?;
        written.push(p);
    }
    let criteria = opts.criteria.clone().unwrap_or_default();
    let mut report = summarise(&sol, secs, written, &criteria);
    report.device = device;
    if let Some(p) = &opts.report {
        let json = serde_json::to_string_pretty(&report).map_err(|e| Error::Invalid(e.to_string()))?;
        crate::formats::atomic_write(p, |w| std::io::Write::write_all(w, json.as_bytes()))?;
    }
    Ok(report)
}

/// Metrics and timing of a solved trial.
pub fn summarise(
    sol: &TrialSolution,
    secs: f64,
    written: Vec<PathBuf>,
    criteria: &metrics::SelectionCriteria,
) -> IkReport {
    let res: Vec<Vec<[f64; 3]>> = sol.frames.iter().map(|f| f.residuals.clone()).collect();
    let per = metrics::marker_rmse(&res);
    let n = sol.frames.len().max(1) as f64;
    IkReport {
        frames: sol.frames.len(),
        markers: sol.markers.len(),
        solve_seconds: secs,
        frames_per_second: sol.frames.len() as f64 / secs.max(1e-12),
        mean_iterations: sol.frames.iter().map(|f| f.iterations as f64).sum::<f64>() / n,
        unconverged_frames: sol.frames.iter().filter(|f| !f.converged).count(),
        total_rmse: metrics::total_rmse(&per),
        mean_marker_error_rms: {
            let with: Vec<f64> = sol
                .frames
                .iter()
                .map(|f| f.errors.rms)
                .filter(|r| r.is_finite())
                .collect();
            with.iter().sum::<f64>() / with.len().max(1) as f64
        },
        frames_without_data: sol
            .frames
            .iter()
            .filter(|f| f.errors.rms.is_nan())
            .map(|f| f.time)
            .collect(),
        max_marker_error: sol.frames.iter().map(|f| f.errors.max).fold(0.0, f64::max),
        selection: metrics::select(&sol.markers, &res, criteria),
        written,
        device: None,
    }
}
