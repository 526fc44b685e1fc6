//! Stage 1 and the OpenSim tools: `odah model info`, `fk`, `ik`, `scale`, `clean`, `select`, `augment`.

use super::positive_count;
use clap::Args;
use odah::gpu::ContextOptions;
use std::path::PathBuf;

/// Bodies, joints, coordinates with ranges, markers, constraints, and
/// anything in the file odah does not model.
#[derive(Args)]
pub(crate) struct ModelInfo {
    /// The OpenSim model (.osim).
    model: PathBuf,
}

impl ModelInfo {
    pub(crate) fn run(self, _ctx: ContextOptions, _profile: bool) -> odah::Result<()> {
        print!("{}", odah::kinematics::forward::model_info(&self.model)?);
        Ok(())
    }
}

/// Forward kinematics of an OpenSim model for a motion: marker (and joint
/// centre) trajectories as .trc, the way OpenSim writes them.
#[derive(Args)]
pub(crate) struct FkCmd {
    /// The OpenSim model (.osim).
    #[arg(long)]
    model: PathBuf,
    /// Coordinates over time (.mot or .sto).
    #[arg(long)]
    motion: PathBuf,
    /// Output marker trajectories (.trc).
    #[arg(long)]
    out: PathBuf,
    /// Also write joint-centre trajectories (.trc).
    #[arg(long)]
    joints_out: Option<PathBuf>,
}

impl FkCmd {
    pub(crate) fn run(self, _ctx: ContextOptions, _profile: bool) -> odah::Result<()> {
        let FkCmd {
            model,
            motion,
            out,
            joints_out,
        } = self;
        odah::formats::all_or_nothing(|| odah::kinematics::forward::fk(&model, &motion, &out, joints_out.as_deref()))?;
        eprintln!("wrote {}", out.display());
        Ok(())
    }
}

/// Inverse kinematics as OpenSim's InverseKinematicsTool: joint angles
/// (.mot) and marker errors (.sto) from marker trajectories.
#[derive(Args)]
pub(crate) struct IkCmd {
    /// IK setup file (task set, weights, time range, files).
    #[arg(long)]
    setup: Option<PathBuf>,
    /// The scaled model (.osim), instead of the setup's model_file.
    #[arg(long)]
    model: Option<PathBuf>,
    /// Marker trajectories (.trc), instead of the setup's marker_file.
    #[arg(long)]
    trc: Option<PathBuf>,
    /// Output motion (.mot), instead of the setup's output_motion_file.
    #[arg(long)]
    out: Option<PathBuf>,
    /// Marker errors per frame (.sto); default: OpenSim's name in results_directory.
    #[arg(long)]
    errors: Option<PathBuf>,
    /// Also write a JSON report (timing, the method's RMSE, selection).
    #[arg(long)]
    report: Option<PathBuf>,
    /// Solve on the Vulkan device (--device), frames batched, instead of
    /// the f64 CPU path (the reference).
    #[arg(long)]
    gpu: bool,
    /// Frames per device batch, with --gpu.
    #[arg(long, default_value_t = odah::kinematics::ik::gpu::DEFAULT_CHUNK, value_parser = positive_count)]
    chunk: usize,
}

impl IkCmd {
    pub(crate) fn run(self, ctx: ContextOptions, _profile: bool) -> odah::Result<()> {
        let IkCmd {
            setup,
            model,
            trc,
            out,
            errors,
            report,
            gpu,
            chunk,
        } = self;
        let opts = odah::kinematics::ik::IkConfig {
            model,
            marker_file: trc,
            output_motion: out,
            errors_file: errors,
            report,
            gpu: gpu.then(|| ctx.clone()),
            chunk: Some(chunk),
            ..Default::default()
        };
        let r = odah::formats::all_or_nothing(|| odah::kinematics::ik::run(setup.as_deref(), &opts))?;
        eprintln!("{}", r.summary());
        Ok(())
    }
}

/// Scale a generic model to a subject as OpenSim's ScaleTool does.
#[derive(Args)]
pub(crate) struct ScaleCmd {
    /// Scale setup file.
    #[arg(long)]
    setup: PathBuf,
    /// Generic model (.osim), instead of GenericModelMaker's model_file.
    #[arg(long)]
    model: Option<PathBuf>,
    /// Static trial (.trc) for measurements and marker placement.
    #[arg(long = "static")]
    static_trial: Option<PathBuf>,
    /// Scaled model (.osim), instead of the setup's output model file.
    #[arg(long)]
    out: Option<PathBuf>,
    /// Scale factors file, instead of the setup's output_scale_file.
    #[arg(long)]
    scale_file: Option<PathBuf>,
    /// Static pose (.mot), instead of the MarkerPlacer's output_motion_file.
    #[arg(long)]
    static_pose: Option<PathBuf>,
}

impl ScaleCmd {
    pub(crate) fn run(self, _ctx: ContextOptions, _profile: bool) -> odah::Result<()> {
        let ScaleCmd {
            setup,
            model,
            static_trial,
            out,
            scale_file,
            static_pose,
        } = self;
        let opts = odah::kinematics::scale::ScaleConfig {
            model,
            static_trial,
            out,
            scale_file,
            static_motion: static_pose,
            only_these_outputs: false,
        };
        let r = odah::formats::all_or_nothing(|| odah::kinematics::scale::run(&setup, &opts))?;
        eprintln!("{}", r.summary());
        Ok(())
    }
}

/// Clean a marker trial: trim incomplete ends, remove spikes, fill short
/// gaps (natural cubic spline), report gaps, spikes and jitter per marker.
#[derive(Args)]
pub(crate) struct CleanCmd {
    /// Input marker trajectories (.trc).
    #[arg(long)]
    trc: PathBuf,
    /// Cleaned marker trajectories (.trc).
    #[arg(long)]
    out: PathBuf,
    /// Thresholds (JSON, fields of odah::kinematics::clean::CleanConfig; missing ones take defaults).
    #[arg(long)]
    config: Option<PathBuf>,
    /// Also write the report (JSON).
    #[arg(long)]
    report: Option<PathBuf>,
}

impl CleanCmd {
    pub(crate) fn run(self, _ctx: ContextOptions, _profile: bool) -> odah::Result<()> {
        let CleanCmd {
            trc,
            out,
            config,
            report,
        } = self;
        let cfg = match config {
            Some(p) => odah::kinematics::clean::CleanConfig::read(&p)?,
            None => odah::kinematics::clean::CleanConfig::default(),
        };
        let r = odah::formats::all_or_nothing(|| {
            let r = odah::kinematics::clean::run(&trc, &out, &cfg)?;
            if let Some(p) = &report {
                odah::formats::write_json(&r, p)?;
            }
            Ok(r)
        })?;
        eprintln!("{}", r.summary());
        Ok(())
    }
}

/// Trial selection (stage 1): IK per trial, the method's per-marker and total
/// RMSE, and a table like its Table 2 with the decision and, for rejected
/// trials, the markers and frames that caused it.
#[derive(Args)]
pub(crate) struct SelectCmd {
    /// The subject's scaled model (.osim).
    #[arg(long)]
    model: PathBuf,
    /// Marker trials (.trc), one or more.
    #[arg(long, num_args = 1.., required = true)]
    trc: Vec<PathBuf>,
    /// IK setup for the task set and weights (default: every marker, weight 1).
    #[arg(long)]
    setup: Option<PathBuf>,
    /// Per-marker and total limits as JSON, metres (default: the method's).
    #[arg(long)]
    limits: Option<PathBuf>,
    /// Output folder: motions, marker errors, selection.tsv and selection.json.
    #[arg(long)]
    out: PathBuf,
    /// Also write the report as FILE.md, FILE.csv or FILE.json (repeatable).
    #[arg(long)]
    report: Vec<PathBuf>,
    /// Solve each trial's IK on the Vulkan device (as `odah ik --gpu`).
    #[arg(long)]
    gpu: bool,
}

impl SelectCmd {
    pub(crate) fn run(self, ctx: ContextOptions, _profile: bool) -> odah::Result<()> {
        let SelectCmd {
            model,
            trc,
            setup,
            limits,
            out,
            report,
            gpu,
        } = self;
        let criteria = match limits {
            Some(p) => odah::kinematics::select::read_criteria(&p)?,
            None => Default::default(),
        };
        // A bad report name fails before any IK is spent.
        for r in &report {
            if !matches!(r.extension().and_then(|e| e.to_str()), Some("md" | "csv" | "json")) {
                return Err(odah::Error::Invalid(format!(
                    "--report {}: expected a .md, .csv or .json file name",
                    r.display()
                )));
            }
        }
        let sel = odah::kinematics::select::run(&model, setup.as_deref(), &trc, &out, criteria, gpu.then_some(&ctx))?;
        for r in &report {
            sel.write_report(r)?;
            eprintln!("wrote {}", r.display());
        }
        print!("{}", sel.table());
        eprintln!("wrote {}", out.join("selection.tsv").display());
        Ok(())
    }
}

/// Lock both arms behind the back in a motion with arm movement.
#[derive(Args)]
pub(crate) struct AugmentLockArms {
    /// The skater's model (.osim).
    #[arg(long)]
    model: PathBuf,
    /// Input motion (.mot).
    #[arg(long)]
    motion: PathBuf,
    /// Output motion (.mot).
    #[arg(long)]
    out: PathBuf,
    /// Also write the model's markers for the new motion (.trc, mm).
    #[arg(long)]
    trc: Option<PathBuf>,
}

impl AugmentLockArms {
    pub(crate) fn run(self, _ctx: ContextOptions, _profile: bool) -> odah::Result<()> {
        let AugmentLockArms {
            model,
            motion,
            out,
            trc,
        } = self;
        let n =
            odah::formats::all_or_nothing(|| odah::synth::augment::lock_arms(&model, &motion, &out, trc.as_deref()))?;
        println!("wrote {} ({n} frames, arms locked behind the back)", out.display());
        Ok(())
    }
}
