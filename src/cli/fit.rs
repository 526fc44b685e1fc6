//! Stage 2: `odah fit`.

use super::positive_count;
use clap::Args;
use odah::gpu::ContextOptions;
use std::path::PathBuf;

/// Stage 2: fit the body mesh to a scaled OpenSim model's motions (shape
/// on the standing frame, then pose per frame on the device).
#[derive(Args)]
pub(crate) struct FitCmd {
    /// Scaled OpenSim model (.osim).
    #[arg(long)]
    model: PathBuf,
    /// IK motions (.mot) of the subject's trials.
    #[arg(long, num_args = 1.., required = true)]
    motion: Vec<PathBuf>,
    /// Static trial (.trc) for the standing frame (default: the model's default pose).
    #[arg(long = "static")]
    static_trc: Option<PathBuf>,
    /// Body model: `default` or an SMPL-X layout .npz.
    #[arg(long, default_value = "default")]
    body: String,
    /// Marker layout (JSON, as written to OUT/layout.json) instead of automatic placement.
    #[arg(long)]
    layout: Option<PathBuf>,
    /// LM iterations per frame.
    #[arg(long, default_value_t = 10, value_parser = positive_count)]
    iterations: usize,
    /// Frames solved together (one device batch), each batch warm-started from the frame
    /// before it; 0 solves the whole trial at once from the first guesses alone.
    #[arg(long, default_value_t = 32)]
    chunk: usize,
    /// The subject's stature in metres (default: estimated from C7 above the ankles).
    #[arg(long)]
    stature: Option<f64>,
    /// Height of the marker centres above the skin in metres, along the surface normal, for
    /// every marker (MoSh++ assumes 0.0095; 0 puts the body's markers on the skin). Default:
    /// measured per marker on the standing frame, between 0 and 0.04.
    #[arg(long)]
    distance_from_skin: Option<f64>,
    /// The IK setup (.xml) of the trials: markers its task set does not apply, or gives
    /// weight 0, are not skin markers; the fit gives them no weight and eq. 3 reports them
    /// apart (default: every marker of the model is one).
    #[arg(long)]
    ik_setup: Option<PathBuf>,
    /// Keep the joint correspondences' offsets at zero instead of calibrating them on the
    /// standing frame.
    #[arg(long)]
    no_joint_offsets: bool,
    /// Evaluate the normal equations on the CPU in f64 instead of the device.
    #[arg(long)]
    cpu: bool,
    /// Keep the head as the torso carries it instead of turning it to look
    /// ahead along the track (no marker is on the head either way).
    #[arg(long)]
    head_as_fitted: bool,
    /// Also write every frame's fitted mesh (<trial>_mesh.npz).
    #[arg(long)]
    mesh: bool,
    /// Output folder.
    #[arg(long)]
    out: PathBuf,
}

impl FitCmd {
    pub(crate) fn run(self, ctx: ContextOptions, _profile: bool) -> odah::Result<()> {
        let FitCmd {
            model,
            motion,
            static_trc,
            body,
            layout,
            iterations,
            chunk,
            stature,
            distance_from_skin,
            ik_setup,
            no_joint_offsets,
            cpu,
            head_as_fitted,
            mesh,
            out,
        } = self;
        let args = odah::fit::stage::FitConfig {
            model,
            motions: motion,
            static_trc,
            body,
            layout,
            out: out.clone(),
            cpu,
            settings: odah::fit::FitSettings {
                iterations,
                chunk,
                level_head: !head_as_fitted,
                ..Default::default()
            },
            mesh,
            stature,
            distance_from_skin,
            ik_setup,
            joint_offsets: !no_joint_offsets,
            ctx,
        };
        let r = odah::fit::stage::run(&args)?;
        println!(
            "eq. 3 over {} trials: markers {:.1} mm, joint centres {:.1} mm; wrote {}",
            r.trials.len(),
            r.participant_marker_error_m * 1e3,
            r.participant_joint_error_m * 1e3,
            out.display()
        );
        Ok(())
    }
}
