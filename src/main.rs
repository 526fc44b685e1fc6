//! The `odah` command line: parses arguments, calls the library, prints.

use clap::{Parser, Subcommand};
use odah::gpu::{ContextOptions, DeviceChoice};
use std::process::ExitCode;

mod cli;

#[derive(Parser)]
#[command(
    name = "odah",
    version,
    about = "Virtual multi-camera datasets of speed skaters, with exact biomechanical labels"
)]
struct Cli {
    /// Vulkan device: index or part of its name as `odah devices` lists it
    /// (default: discrete GPU, else integrated, else CPU/lavapipe).
    #[arg(long, global = true, env = "ODAH_DEVICE")]
    device: Option<String>,
    /// Fail instead of running on a software (CPU) Vulkan driver such as
    /// lavapipe: for GPU nodes, where that means the GPU's driver is not
    /// visible (`odah devices --require-gpu` as a health check).
    #[arg(long, global = true, env = "ODAH_REQUIRE_GPU")]
    require_gpu: bool,
    /// Print per-pass GPU times (timestamp queries).
    #[arg(long, global = true)]
    profile: bool,
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Subcommand)]
enum Cmd {
    /// List the Vulkan devices and which one odah picks.
    Devices,
    /// Body models: pose, render, export or inspect one.
    Body {
        #[command(subcommand)]
        cmd: BodyCmd,
    },
    /// OpenSim models: inspect one.
    Model {
        #[command(subcommand)]
        cmd: ModelCmd,
    },
    /// Forward kinematics of an OpenSim model for a motion: marker (and joint
    /// centre) trajectories as .trc, the way OpenSim writes them.
    Fk(cli::kinematics::FkCmd),
    /// Inverse kinematics as OpenSim's InverseKinematicsTool: joint angles
    /// (.mot) and marker errors (.sto) from marker trajectories.
    Ik(cli::kinematics::IkCmd),
    /// Scale a generic model to a subject as OpenSim's ScaleTool does.
    Scale(cli::kinematics::ScaleCmd),
    /// Clean a marker trial: trim incomplete ends, remove spikes, fill short
    /// gaps (natural cubic spline), report gaps, spikes and jitter per marker.
    Clean(cli::kinematics::CleanCmd),
    /// Trial selection (stage 1): IK per trial, the method's per-marker and total
    /// RMSE, and a table like its Table 2 with the decision and, for rejected
    /// trials, the markers and frames that caused it.
    Select(cli::kinematics::SelectCmd),
    /// Generate a synthetic study like the method's: skaters (models with
    /// the truth), static and dynamic marker trials with realistic errors,
    /// some made bad on purpose, ground-truth motions and setups.
    Synth(cli::pipeline::SynthCmd),
    /// Stage 2: fit the body mesh to a scaled OpenSim model's motions (shape
    /// on the standing frame, then pose per frame on the device).
    Fit(cli::fit::FitCmd),
    /// Stage 3's cameras and labels: the method's set-ups placed along each
    /// fitted trial (calibration files, per-frame 2D labels) and its eq. 4
    /// pixel error per set-up and arm condition (Table 1).
    Cameras(cli::render::CamerasCmd),
    /// Stage 3: render each fitted trial through a camera set-up's rigs in the
    /// rink (PNG per camera and frame of each rig's visible span, with its
    /// calibration and labels).
    Render(cli::render::RenderCmd),
    /// The whole job: stages 1–4 over a study as described by a TOML
    /// configuration, into a dataset folder (videos, labels, stage reports,
    /// evaluation, report and a manifest with checksums). Rerun the same
    /// command after an interruption to resume.
    Pipeline(cli::pipeline::PipelineCmd),
    /// `odah pipeline` on the built-in synthetic skaters: small by default
    /// (a few minutes on two cores with lavapipe), the method's scale with --full.
    Demo(cli::pipeline::DemoCmd),
    /// Join the outputs of `odah pipeline --shard` runs into one dataset and
    /// run the jobs that need all of it (evaluation, report).
    Merge(cli::pipeline::MergeCmd),
    /// Stage 4: joint-angle MAE (the method's eq. 5) of predicted motions
    /// against the truth, per coordinate, set-up and arm condition (its
    /// Tables 5 and 6), as CSV, JSON and Markdown.
    Eval(cli::pipeline::EvalCmd),
    /// Verify a dataset against its manifest (sizes and SHA-256 of every file).
    Verify(cli::pipeline::VerifyCmd),
    /// Derive motions from others (the method's data augmentation).
    Augment {
        #[command(subcommand)]
        cmd: AugmentCmd,
    },
    /// Benchmarks that print time and error side by side.
    Bench {
        #[command(subcommand)]
        cmd: BenchCmd,
    },
}

#[derive(Subcommand)]
enum BodyCmd {
    /// Skin a body for a sequence of poses; writes float32 vertices [F,V,3] as .npy.
    Pose(cli::body::BodyPose),
    /// Skin one frame on the GPU and rasterise it (MSAA, reversed-Z) to a PNG.
    Render(cli::body::BodyRender),
    /// Write the built-in default body as an SMPL-X layout .npz.
    Export(cli::body::BodyExport),
    /// What a body model file holds: sizes, and every array used or ignored.
    Info(cli::body::BodyInfo),
}

#[derive(Subcommand)]
enum AugmentCmd {
    /// Lock both arms behind the back in a motion with arm movement.
    LockArms(cli::kinematics::AugmentLockArms),
}

#[derive(Subcommand)]
enum ModelCmd {
    /// Bodies, joints, coordinates with ranges, markers, constraints, and
    /// anything in the file odah does not model.
    Info(cli::kinematics::ModelInfo),
}

#[derive(Subcommand)]
enum BenchCmd {
    /// Stage-3 render: frames/s raster only, with readback and with PNG encoding, and each part's time.
    Render(cli::bench::BenchRender),
    /// Stage-2 pose fit: time against error at 1–10 iterations, device vs the f64 CPU.
    Fit(cli::bench::BenchFit),
    /// Batched skinning: GPU vs the f64 CPU reference (and smplx on PyTorch if installed).
    Lbs(cli::bench::BenchLbs),
    /// Batched OpenSim forward kinematics: GPU vs the f64 CPU path.
    Fk(cli::bench::BenchFk),
    /// Stage-1 IK on a trial: odah (CPU f64) vs OpenSim 4.6 run in the same
    /// invocation (when ODAH_PYTHON has opensim), angles compared.
    Ik(cli::bench::BenchIk),
}

/// `odah devices`: the list, with the one a run would pick marked.
fn devices(ctx: ContextOptions) -> odah::Result<()> {
    let devs = odah::gpu::context::list_devices()?;
    if devs.is_empty() {
        return Err(odah::Error::Gpu(odah::gpu::context::INSTALL_HINT.into()));
    }
    let chosen = odah::gpu::Context::new(&ctx).map(|c| c.device_name());
    for d in devs {
        let mark = if chosen.as_ref().ok() == Some(&d.name) {
            "*"
        } else {
            " "
        };
        println!(
            "{mark} {}: {} ({}, Vulkan {}){}",
            d.index,
            d.name,
            d.kind,
            d.api_version,
            if d.usable {
                ""
            } else {
                " — not usable: needs Vulkan 1.2"
            }
        );
    }
    // The list is shown either way; a --device / ODAH_DEVICE that
    // matches none of it is still an error.
    chosen?;
    Ok(())
}

fn run(cli: Cli) -> odah::Result<()> {
    let ctx = ContextOptions {
        device: DeviceChoice::from_env_or(cli.device.as_deref()),
        validation: false,
        require_gpu: cli.require_gpu,
    };
    let profile = cli.profile;
    // A job told to need a GPU checks for one before it reads or writes
    // anything, so a misconfigured node fails in a second, not after stage 1.
    if ctx.require_gpu && !matches!(cli.cmd, Cmd::Devices) {
        odah::gpu::Context::new(&ctx)?;
    }
    match cli.cmd {
        Cmd::Devices => devices(ctx)?,
        Cmd::Body { cmd } => match cmd {
            BodyCmd::Pose(c) => c.run(ctx, profile)?,
            BodyCmd::Render(c) => c.run(ctx, profile)?,
            BodyCmd::Export(c) => c.run(ctx, profile)?,
            BodyCmd::Info(c) => c.run(ctx, profile)?,
        },
        Cmd::Model { cmd: ModelCmd::Info(c) } => c.run(ctx, profile)?,
        Cmd::Fk(c) => c.run(ctx, profile)?,
        Cmd::Ik(c) => c.run(ctx, profile)?,
        Cmd::Scale(c) => c.run(ctx, profile)?,
        Cmd::Clean(c) => c.run(ctx, profile)?,
        Cmd::Select(c) => c.run(ctx, profile)?,
        Cmd::Fit(c) => c.run(ctx, profile)?,
        Cmd::Cameras(c) => c.run(ctx, profile)?,
        Cmd::Render(c) => c.run(ctx, profile)?,
        Cmd::Synth(c) => c.run(ctx, profile)?,
        Cmd::Pipeline(c) => c.run(ctx, profile)?,
        Cmd::Demo(c) => c.run(ctx, profile)?,
        Cmd::Merge(c) => c.run(ctx, profile)?,
        Cmd::Eval(c) => c.run(ctx, profile)?,
        Cmd::Verify(c) => c.run(ctx, profile)?,
        Cmd::Augment {
            cmd: AugmentCmd::LockArms(c),
        } => c.run(ctx, profile)?,
        Cmd::Bench { cmd } => match cmd {
            BenchCmd::Lbs(c) => c.run(ctx, profile)?,
            BenchCmd::Ik(c) => c.run(ctx, profile)?,
            BenchCmd::Render(c) => c.run(ctx, profile)?,
            BenchCmd::Fit(c) => c.run(ctx, profile)?,
            BenchCmd::Fk(c) => c.run(ctx, profile)?,
        },
    }
    Ok(())
}

fn main() -> ExitCode {
    keep_freed_memory();
    match run(Cli::parse()) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("odah: error: {e}");
            ExitCode::FAILURE
        }
    }
}

/// A render allocates and frees several 8 MB buffers a frame (a 1080p
/// frame's colour and depth, composited into copies of the background's);
/// glibc returns blocks that large to the kernel when freed, so every frame
/// paid for fresh pages (3.5 ms to copy a depth image into a fresh vector
/// against 0.5 ms into reused memory). Kept in the heap, the next frame
/// reuses them.
#[cfg(all(target_os = "linux", target_env = "gnu"))]
fn keep_freed_memory() {
    // SAFETY: mallopt only tunes glibc's allocator; called before any
    // other thread exists.
    unsafe {
        libc::mallopt(libc::M_MMAP_THRESHOLD, 256 << 20);
        libc::mallopt(libc::M_TRIM_THRESHOLD, 1 << 30);
    }
}

#[cfg(not(all(target_os = "linux", target_env = "gnu")))]
fn keep_freed_memory() {}
