//! `odah bench ...`.

use super::{count_up_to, msaa_samples, positive_count};
use clap::Args;
use odah::gpu::ContextOptions;
use std::path::PathBuf;

/// Batched skinning: GPU vs the f64 CPU reference (and smplx on PyTorch if installed).
#[derive(Args)]
pub(crate) struct BenchLbs {
    /// Frames per batch (at most 8,192: the batch is held whole, in f32 and f64).
    #[arg(long, default_value_t = 256, value_parser = count_up_to(8_192))]
    frames: usize,
    /// Body model (.npz) or `default`.
    #[arg(long, default_value = "default")]
    model: String,
    /// Timed repetitions (the median is reported).
    #[arg(long, default_value_t = 5, value_parser = count_up_to(1_000))]
    reps: usize,
    /// Print one JSON object instead of a table.
    #[arg(long)]
    json: bool,
    /// Skip pose correctives (smplx cannot, so its baseline is then skipped).
    #[arg(long)]
    no_correctives: bool,
    /// Frames each skinning invocation processes [default: 16; 256 with
    /// pose correctives on a CPU device]
    #[arg(long)]
    frames_per_invocation: Option<u32>,
    /// Vertices each skinning invocation holds when correctives run, 1 to 8
    /// [default: 1; 3 on a CPU device]
    #[arg(long)]
    verts_per_invocation: Option<u32>,
    /// Skin frame-major (one frame per invocation, chunks of vertices with
    /// one joint set; without correctives only) [default: true on a CPU
    /// device without correctives, else false]
    #[arg(long)]
    frame_major: Option<bool>,
}

impl BenchLbs {
    pub(crate) fn run(self, ctx: ContextOptions, _profile: bool) -> odah::Result<()> {
        let BenchLbs {
            frames,
            model,
            reps,
            json,
            no_correctives,
            frames_per_invocation,
            verts_per_invocation,
            frame_major,
        } = self;
        let skin = odah::body::lbs_gpu::SkinOptions {
            correctives: !no_correctives,
            frames_per_invocation,
            verts_per_invocation,
            frame_major,
            ..Default::default()
        };
        let report = odah::bench::lbs::run(&ctx, &model, frames, reps, skin)?;
        print_report(&report, json, |r| r.table());
        Ok(())
    }
}

/// Stage-1 IK on a trial: odah (CPU f64) vs OpenSim 4.6 run in the same
/// invocation (when ODAH_PYTHON has opensim), angles compared.
#[derive(Args)]
pub(crate) struct BenchIk {
    /// IK setup (default: the Rajagopal walking fixture).
    #[arg(long)]
    setup: Option<PathBuf>,
    /// Scaled model (default: OpenSim's scaled Rajagopal model from the fixtures).
    #[arg(long)]
    model: Option<PathBuf>,
    /// Marker trajectories (default: the fixture walking trial).
    #[arg(long)]
    trc: Option<PathBuf>,
    /// A reference motion to compare with (default: OpenSim's converged 1e-8 IK of the fixture).
    #[arg(long)]
    reference: Option<PathBuf>,
    /// Accuracy the OpenSim baseline runs at: 1e-6 reaches odah's total
    /// RMSE on the walking trial; OpenSim's default 1e-5 is not converged.
    #[arg(long, default_value_t = 1e-6)]
    accuracy: f64,
    /// Frames per device batch.
    #[arg(long, default_value_t = odah::kinematics::ik::gpu::DEFAULT_CHUNK, value_parser = positive_count)]
    chunk: usize,
    /// Runs of each odah path (the median time is reported).
    #[arg(long, default_value_t = 3, value_parser = count_up_to(1_000))]
    reps: usize,
    /// Print one JSON object instead of a table.
    #[arg(long)]
    json: bool,
}

impl BenchIk {
    pub(crate) fn run(self, ctx: ContextOptions, _profile: bool) -> odah::Result<()> {
        let BenchIk {
            setup,
            model,
            trc,
            reference,
            accuracy,
            chunk,
            reps,
            json,
        } = self;
        let (setup, model, trc, reference) = odah::bench::ik::default_inputs(setup, model, trc, reference)?;
        let report = odah::bench::ik::run(&ctx, &setup, &model, &trc, reference.as_deref(), accuracy, chunk, reps)?;
        print_report(&report, json, |r| r.table());
        Ok(())
    }
}

/// Stage-3 render: frames/s raster only, with readback and with PNG encoding, and each part's time.
#[derive(Args)]
pub(crate) struct BenchRender {
    /// Frames timed (at most 10,000).
    #[arg(long, default_value_t = 24, value_parser = count_up_to(10_000))]
    frames: usize,
    /// Image width.
    #[arg(long, default_value_t = 1920, value_parser = clap::value_parser!(u32).range(1..=16_384))]
    width: u32,
    /// Image height.
    #[arg(long, default_value_t = 1080, value_parser = clap::value_parser!(u32).range(1..=16_384))]
    height: u32,
    /// MSAA samples.
    #[arg(long, default_value_t = 4, value_parser = msaa_samples)]
    msaa: u32,
    /// Frames Blender renders per engine for the baseline (its first is not timed).
    #[arg(long, default_value_t = 3, value_parser = count_up_to(1_000))]
    blender_frames: usize,
    /// Print one JSON object instead of a table.
    #[arg(long)]
    json: bool,
}

impl BenchRender {
    pub(crate) fn run(self, ctx: ContextOptions, _profile: bool) -> odah::Result<()> {
        let BenchRender {
            frames,
            width,
            height,
            msaa,
            blender_frames,
            json,
        } = self;
        let b = odah::bench::render::run(&ctx, frames, width, height, msaa, blender_frames)?;
        print_report(&b, json, |r| r.table());
        Ok(())
    }
}

/// Stage-2 pose fit: time against error at 1–10 iterations, device vs the f64 CPU.
#[derive(Args)]
pub(crate) struct BenchFit {
    /// Body model (.npz) or `default`.
    #[arg(long, default_value = "default")]
    body: String,
    /// Frames of the synthetic trial (at most 100,000).
    #[arg(long, default_value_t = 480, value_parser = count_up_to(100_000))]
    frames: usize,
    /// Print one JSON object instead of a table.
    #[arg(long)]
    json: bool,
}

impl BenchFit {
    pub(crate) fn run(self, ctx: ContextOptions, _profile: bool) -> odah::Result<()> {
        let BenchFit { body, frames, json } = self;
        let b = odah::fit::stage::bench(&body, frames, &ctx)?;
        print_report(&b, json, odah::fit::stage::bench_table);
        Ok(())
    }
}

/// Batched OpenSim forward kinematics: GPU vs the f64 CPU path.
#[derive(Args)]
pub(crate) struct BenchFk {
    /// The OpenSim model (.osim); default: the Rajagopal fixture if present,
    /// else a built-in copy of tests/data/all_joints.osim (the output says which).
    #[arg(long)]
    model: Option<PathBuf>,
    /// Frames per batch (at most 262,144: the batch is held whole, in f32 and f64).
    #[arg(long, default_value_t = 1024, value_parser = count_up_to(262_144))]
    frames: usize,
    /// Timed repetitions (the median is reported).
    #[arg(long, default_value_t = 5, value_parser = count_up_to(1_000))]
    reps: usize,
    /// Print one JSON object instead of a table.
    #[arg(long)]
    json: bool,
}

impl BenchFk {
    pub(crate) fn run(self, ctx: ContextOptions, _profile: bool) -> odah::Result<()> {
        let BenchFk {
            model,
            frames,
            reps,
            json,
        } = self;
        let report = odah::bench::fk::run(&ctx, model.as_deref(), frames, reps)?;
        print_report(&report, json, |r| r.table());
        Ok(())
    }
}

/// A benchmark's report: one JSON object with `--json`, else its table.
fn print_report<R: serde::Serialize>(report: &R, json: bool, table: impl FnOnce(&R) -> String) {
    if json {
        println!("{}", serde_json::to_string_pretty(report).expect("serialisable"));
    } else {
        print!("{}", table(report));
    }
}
