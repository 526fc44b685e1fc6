//! The `odah` command line: parses arguments, calls the library, prints.

use clap::{Parser, Subcommand};
use odah::gpu::{ContextOptions, DeviceChoice};
use std::path::PathBuf;
use std::process::ExitCode;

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
    /// Body models: pose or export.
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
    Fk {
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
    },
    /// Inverse kinematics as OpenSim's InverseKinematicsTool: joint angles
    /// (.mot) and marker errors (.sto) from marker trajectories.
    Ik {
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
    },
    /// Scale a generic model to a subject as OpenSim's ScaleTool does.
    Scale {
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
    },
    /// Clean a marker trial: trim incomplete ends, remove spikes, fill short
    /// gaps (natural cubic spline), report gaps, spikes and jitter per marker.
    Clean {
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
    },
    /// Trial selection (stage 1): IK per trial, the method's per-marker and total
    /// RMSE, and a table like its Table 2 with the decision and, for rejected
    /// trials, the markers and frames that caused it.
    Select {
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
    },
    /// Generate a synthetic study like the method's: skaters (models with
    /// the truth), static and dynamic marker trials with realistic errors,
    /// some made bad on purpose, ground-truth motions and setups.
    Synth {
        /// Number of skaters.
        #[arg(long, default_value_t = 6)]
        skaters: usize,
        /// Number of dynamic trials, over all skaters.
        #[arg(long, default_value_t = 52)]
        trials: usize,
        /// Seed (same seed, same files).
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Frames per second.
        #[arg(long, default_value_t = 240.0, value_parser = positive_finite)]
        rate: f64,
        /// Metres of the straight each trial covers.
        #[arg(long, default_value_t = 40.0, value_parser = positive_finite)]
        length: f64,
        /// Trials made bad on purpose (selection must reject them).
        #[arg(long, default_value_t = 6)]
        bad: usize,
        /// Exact markers: no soft tissue, noise, gaps or spikes.
        #[arg(long)]
        clean: bool,
        /// Output folder (must not exist or be empty).
        #[arg(long)]
        out: PathBuf,
    },
    /// Stage 2: fit the body mesh to a scaled OpenSim model's motions (shape
    /// on the standing frame, then pose per frame on the device).
    Fit {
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
        /// measured per marker on the standing frame, between 0 and 0.02.
        #[arg(long)]
        distance_from_skin: Option<f64>,
        /// Evaluate the normal equations on the CPU in f64 instead of the device.
        #[arg(long)]
        cpu: bool,
        /// Also write every frame's fitted mesh (<trial>_mesh.npz).
        #[arg(long)]
        mesh: bool,
        /// Output folder.
        #[arg(long)]
        out: PathBuf,
    },
    /// Stage 3's cameras and labels: the method's set-ups placed along each
    /// fitted trial (calibration files, per-frame 2D labels) and its eq. 4
    /// pixel error per set-up and arm condition (Table 1).
    Cameras {
        /// An `odah fit` output folder.
        #[arg(long)]
        fit: PathBuf,
        /// Set-ups: 1, 2, 3, 4 or all.
        #[arg(long, default_value = "all")]
        setup: String,
        /// Camera configuration (JSON; absent fields keep the method's values).
        #[arg(long)]
        config: Option<PathBuf>,
        /// Output folder.
        #[arg(long)]
        out: PathBuf,
    },
    /// Stage 3: render each fitted trial through a camera set-up's rigs in the
    /// rink (PNG per camera and frame of each rig's visible span, with its
    /// calibration and labels).
    Render {
        /// An `odah fit` output folder.
        #[arg(long)]
        fit: PathBuf,
        /// Camera set-up: 1, 2, 3 or 4, or a JSON file naming one ("setup": N)
        /// with any of the configuration's fields.
        #[arg(long)]
        setup: String,
        /// Camera configuration (JSON; absent fields keep the method's values).
        #[arg(long)]
        config: Option<PathBuf>,
        /// Only this trial (its name in fit.json).
        #[arg(long)]
        trial: Option<String>,
        /// Only this rig (its index along the straight).
        #[arg(long)]
        rig: Option<usize>,
        /// Only trial frames A..B (end exclusive).
        #[arg(long)]
        frames: Option<String>,
        /// MSAA samples per pixel.
        #[arg(long, default_value_t = 4, value_parser = msaa_samples)]
        msaa: u32,
        /// Seed of the outfit colours.
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// What to write: rgb (an MP4 per camera when ffmpeg is installed, else
        /// PNG frames), png or mp4 to choose, depth (EXR per frame, metres), seg
        /// (part mask PNG per frame); comma-separated.
        #[arg(long, default_value = "rgb")]
        outputs: String,
        /// Also export two-camera rigs for the two-view kinematics network
        /// (Lin et al. 2024) under this folder (60 fps videos, camera_info.npy; needs ffmpeg).
        #[arg(long)]
        two_view: Option<PathBuf>,
        /// Output folder.
        #[arg(long)]
        out: PathBuf,
    },
    /// The whole job: stages 1–4 over a study as described by a TOML
    /// configuration, into a dataset folder (videos, labels, stage reports,
    /// evaluation, report and a manifest with checksums). Rerun the same
    /// command after an interruption to resume.
    Pipeline {
        /// The configuration (TOML; see `odah demo --print-config`).
        config: PathBuf,
        /// Dataset folder.
        #[arg(long)]
        out: PathBuf,
        /// Run only shard I of N (1-based), for job arrays; join with `odah merge`.
        #[arg(long)]
        shard: Option<String>,
        /// Print the job list and its estimated cost; run nothing.
        #[arg(long)]
        dry_run: bool,
    },
    /// `odah pipeline` on the built-in synthetic skaters: small by default
    /// (a few minutes on two cores with lavapipe), the method's scale with --full.
    Demo {
        /// Dataset folder.
        #[arg(long, default_value = "odah-demo")]
        out: PathBuf,
        /// The method's scale: 6 skaters, 52 trials, set-ups 1–4 at 1920×1080.
        #[arg(long)]
        full: bool,
        /// Print the configuration and exit (a starting point for your own).
        #[arg(long)]
        print_config: bool,
        /// Print the job list and its estimated cost; run nothing.
        #[arg(long)]
        dry_run: bool,
    },
    /// Join the outputs of `odah pipeline --shard` runs into one dataset and
    /// run the jobs that need all of it (evaluation, report).
    Merge {
        /// Shard dataset folders.
        #[arg(num_args = 1.., required = true)]
        shards: Vec<PathBuf>,
        /// Merged dataset folder.
        #[arg(long)]
        out: PathBuf,
    },
    /// Stage 4: joint-angle MAE (the method's eq. 5) of predicted motions
    /// against the truth, per coordinate, set-up and arm condition (its
    /// Tables 5 and 6), as CSV, JSON and Markdown.
    Eval {
        /// Predicted motion (.mot) or a folder of them (setupN folders give the set-up).
        #[arg(long)]
        pred: PathBuf,
        /// Ground-truth motion (.mot) or a folder of them (paired by file name).
        #[arg(long)]
        truth: PathBuf,
        /// Folder for mae_trials.csv, mae_groups.csv, mae.json and mae.md.
        #[arg(long)]
        out: Option<PathBuf>,
    },
    /// Verify a dataset against its manifest (sizes and SHA-256 of every file).
    Verify {
        /// Dataset folder.
        dir: PathBuf,
    },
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
    Pose {
        /// SMPL-X layout .npz, or `default` for the built-in body.
        #[arg(long, default_value = "default")]
        model: String,
        /// JSON with `betas` [S], `poses` [F][J][3] axis-angle (root first), `transl` [F][3].
        #[arg(long)]
        params: PathBuf,
        /// Output vertices (.npy, float32 [F,V,3]).
        #[arg(long)]
        out: PathBuf,
        /// Also write posed joints (.npy, float32 [F,J,3]).
        #[arg(long)]
        joints_out: Option<PathBuf>,
        /// Skin influences per vertex (default: the model's maximum, which is exact).
        #[arg(long, value_parser = positive_count)]
        k: Option<usize>,
        /// Skip pose correctives even if the model has posedirs.
        #[arg(long)]
        no_correctives: bool,
        /// Use the f64 CPU reference instead of the GPU.
        #[arg(long)]
        cpu: bool,
    },
    /// Skin one frame on the GPU and rasterise it (MSAA, reversed-Z) to a PNG.
    Render {
        /// SMPL-X layout .npz, or `default` for the built-in body.
        #[arg(long, default_value = "default")]
        model: String,
        /// JSON with `betas`, `poses` [F][J][3], `transl` [F][3] (as for `body pose`).
        #[arg(long)]
        params: PathBuf,
        /// Frame to draw.
        #[arg(long, default_value_t = 0)]
        frame: usize,
        /// Output PNG.
        #[arg(long)]
        out: PathBuf,
        /// Image width.
        #[arg(long, default_value_t = 1280, value_parser = clap::value_parser!(u32).range(1..=16_384))]
        width: u32,
        /// Image height.
        #[arg(long, default_value_t = 720, value_parser = clap::value_parser!(u32).range(1..=16_384))]
        height: u32,
        /// Samples per pixel (1, 2, 4, 8; lavapipe: 1 or 4).
        #[arg(long, default_value_t = 4, value_parser = msaa_samples)]
        msaa: u32,
        /// Focal length in mm on a 36 mm sensor.
        #[arg(long, default_value_t = 35.0, value_parser = positive_finite)]
        focal: f64,
        /// Camera distance from the pelvis, m.
        #[arg(long, default_value_t = 4.0, value_parser = positive_finite)]
        distance: f64,
        /// Camera placement.
        #[arg(long, value_enum, default_value = "three-quarter")]
        view: odah::render::still::View,
        /// Suit colour (0–3).
        #[arg(long, default_value_t = 0, value_parser = clap::value_parser!(u32).range(0..=3))]
        outfit: u32,
    },
    /// Write the built-in default body as an SMPL-X layout .npz.
    Export {
        /// Output .npz.
        #[arg(long)]
        out: PathBuf,
        /// Target vertex count of the surface (4,000 to 200,000; the
        /// generator's coarsest surface has about 3,600)
        #[arg(long, default_value_t = 10_000, value_parser = clap::value_parser!(u32).range(4_000..=200_000))]
        verts: u32,
    },
}

#[derive(Subcommand)]
enum AugmentCmd {
    /// Lock both arms behind the back in a motion with arm movement.
    LockArms {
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
    },
}

#[derive(Subcommand)]
enum ModelCmd {
    /// Bodies, joints, coordinates with ranges, markers, constraints, and
    /// anything in the file odah does not model.
    Info {
        /// The OpenSim model (.osim).
        model: PathBuf,
    },
}

#[derive(Subcommand)]
enum BenchCmd {
    /// Stage-3 render: frames/s raster only, with readback and with PNG encoding, and each part's time.
    Render {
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
    },
    /// Stage-2 pose fit: time against error at 1–10 iterations, device vs the f64 CPU.
    Fit {
        /// Body model (.npz) or `default`.
        #[arg(long, default_value = "default")]
        body: String,
        /// Frames of the synthetic trial (at most 100,000).
        #[arg(long, default_value_t = 480, value_parser = count_up_to(100_000))]
        frames: usize,
        /// Print one JSON object instead of a table.
        #[arg(long)]
        json: bool,
    },
    /// Batched skinning: GPU vs the f64 CPU reference (and smplx on PyTorch if installed).
    Lbs {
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
    },
    /// Batched OpenSim forward kinematics: GPU vs the f64 CPU path.
    Fk {
        /// The OpenSim model (.osim); default: the Rajagopal fixture if present,
        /// else tests/data/all_joints.osim (the output says which).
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
    },
    /// Stage-1 IK on a trial: odah (CPU f64) vs OpenSim 4.6 run in the same
    /// invocation (when ODAH_PYTHON has opensim), angles compared.
    Ik {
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
    },
}

fn run(cli: Cli) -> odah::Result<()> {
    let ctx = ContextOptions {
        device: DeviceChoice::from_env_or(cli.device.as_deref()),
        validation: false,
    };
    match cli.cmd {
        Cmd::Devices => {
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
        }
        Cmd::Body { cmd } => match cmd {
            BodyCmd::Pose {
                model,
                params,
                out,
                joints_out,
                k,
                no_correctives,
                cpu,
            } => {
                let m = odah::body::pose::load_body(&model)?;
                let p = odah::body::pose::load_params(&params, &m)?;
                let args = odah::body::pose::PoseArgs {
                    ctx,
                    skin: odah::body::lbs_gpu::SkinOptions {
                        k,
                        correctives: !no_correctives,
                        ..Default::default()
                    },
                    cpu,
                    profile: cli.profile,
                };
                let f = p.num_frames();
                odah::body::pose::pose_to_files(&m, &p, &args, &out, joints_out.as_deref())?;
                eprintln!("wrote {f} frames × {} vertices to {}", m.num_verts, out.display());
            }
            BodyCmd::Render {
                model,
                params,
                frame,
                out,
                width,
                height,
                msaa,
                focal,
                distance,
                view,
                outfit,
            } => {
                let m = odah::body::pose::load_body(&model)?;
                let p = odah::body::pose::load_params(&params, &m)?;
                let args = odah::render::still::RenderArgs {
                    ctx,
                    frame,
                    width,
                    height,
                    msaa,
                    focal_mm: focal,
                    distance,
                    view,
                    outfit,
                };
                let (rgba, _) = odah::render::still::render(&m, &p, &args)?;
                odah::render::still::write_png(&out, width, height, &rgba)?;
                eprintln!("wrote {}", out.display());
            }
            BodyCmd::Export { out, verts } => {
                let opts = odah::body::DefaultBodyOptions {
                    target_vertices: verts as usize,
                    ..Default::default()
                };
                let m = odah::body::default_body(&opts);
                m.save_npz(&out)?;
                eprintln!(
                    "wrote {}: {} vertices, {} faces, {} joints, {} shape directions",
                    out.display(),
                    m.num_verts,
                    m.faces.len() / 3,
                    m.num_joints,
                    m.num_betas
                );
            }
        },
        Cmd::Model {
            cmd: ModelCmd::Info { model },
        } => {
            print!("{}", odah::kinematics::forward::model_info(&model)?);
        }
        Cmd::Fk {
            model,
            motion,
            out,
            joints_out,
        } => {
            odah::formats::all_or_nothing(|| {
                odah::kinematics::forward::fk(&model, &motion, &out, joints_out.as_deref())
            })?;
            eprintln!("wrote {}", out.display());
        }
        Cmd::Ik {
            setup,
            model,
            trc,
            out,
            errors,
            report,
            gpu,
            chunk,
        } => {
            let opts = odah::kinematics::ik::cli::IkOptions {
                model,
                marker_file: trc,
                output_motion: out,
                errors_file: errors,
                report,
                gpu: gpu.then(|| ctx.clone()),
                chunk: Some(chunk),
                ..Default::default()
            };
            let r = odah::formats::all_or_nothing(|| odah::kinematics::ik::cli::run_ik(setup.as_deref(), &opts))?;
            eprintln!("{}", r.summary());
        }
        Cmd::Scale {
            setup,
            model,
            static_trial,
            out,
            scale_file,
            static_pose,
        } => {
            let opts = odah::kinematics::scale::cli::ScaleOptions {
                model,
                static_trial,
                out,
                scale_file,
                static_motion: static_pose,
                only_these_outputs: false,
            };
            let r = odah::formats::all_or_nothing(|| odah::kinematics::scale::cli::run_scale(&setup, &opts))?;
            eprintln!("{}", r.summary());
        }
        Cmd::Clean {
            trc,
            out,
            config,
            report,
        } => {
            let cfg = match config {
                Some(p) => odah::kinematics::clean::CleanConfig::read(&p)?,
                None => odah::kinematics::clean::CleanConfig::default(),
            };
            let r = odah::formats::all_or_nothing(|| {
                let r = odah::kinematics::clean::cli::run(&trc, &out, &cfg)?;
                if let Some(p) = &report {
                    odah::kinematics::clean::cli::write_json(&r, p)?;
                }
                Ok(r)
            })?;
            eprintln!("{}", r.summary());
        }
        Cmd::Select {
            model,
            trc,
            setup,
            limits,
            out,
            report,
            gpu,
        } => {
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
            let sel =
                odah::kinematics::select::run(&model, setup.as_deref(), &trc, &out, criteria, gpu.then_some(&ctx))?;
            for r in &report {
                sel.write_report(r)?;
                eprintln!("wrote {}", r.display());
            }
            print!("{}", sel.table());
            eprintln!("wrote {}", out.join("selection.tsv").display());
        }
        Cmd::Fit {
            model,
            motion,
            static_trc,
            body,
            layout,
            iterations,
            chunk,
            stature,
            distance_from_skin,
            cpu,
            mesh,
            out,
        } => {
            let args = odah::fit::stage::FitArgs {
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
                    ..Default::default()
                },
                mesh,
                stature,
                distance_from_skin,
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
        }
        Cmd::Cameras {
            fit,
            setup,
            config,
            out,
        } => {
            let setups: Vec<u8> = if setup == "all" {
                vec![1, 2, 3, 4]
            } else {
                setup
                    .split(',')
                    .map(|s| match s.trim().parse::<u8>() {
                        Ok(n @ 1..=4) => Ok(n),
                        _ => Err(odah::Error::Invalid(format!(
                            "--setup '{s}': expected 1, 2, 3, 4 (comma-separated) or all"
                        ))),
                    })
                    .collect::<odah::Result<_>>()?
            };
            let config = match config {
                Some(p) => odah::render::setups::SetupConfig::load(&p)?,
                None => Default::default(),
            };
            let args = odah::render::labels::CamerasArgs {
                fit,
                setups,
                config,
                out: out.clone(),
            };
            let r = odah::render::labels::run(&args)?;
            for (s, n) in &r.videos {
                println!("set-up {s}: {n} videos");
            }
            print!(
                "{}",
                std::fs::read_to_string(out.join("pixel_errors.tsv")).unwrap_or_default()
            );
        }
        Cmd::Render {
            fit,
            setup,
            config,
            trial,
            rig,
            frames,
            msaa,
            seed,
            outputs,
            two_view,
            out,
        } => {
            if two_view.is_some() && !odah::render::video::ffmpeg_available() {
                return Err(odah::Error::Invalid(
                    "--two-view writes videos and needs ffmpeg (apt-get install ffmpeg)".into(),
                ));
            }
            let mut depth = false;
            let mut seg = false;
            let mut mp4 = None;
            for o in outputs.split(',').map(str::trim) {
                match o {
                    "rgb" => {}
                    "png" => mp4 = Some(false),
                    "mp4" => mp4 = Some(true),
                    "depth" => depth = true,
                    "seg" => seg = true,
                    _ => {
                        return Err(odah::Error::Invalid(format!(
                            "--outputs '{o}': expected rgb, png, mp4, depth or seg"
                        )))
                    }
                }
            }
            let (setup, file_config) = match setup.trim().parse::<u8>() {
                Ok(n @ 1..=4) => (n, None),
                Ok(n) => {
                    return Err(odah::Error::Invalid(format!(
                        "--setup {n}: expected 1, 2, 3, 4 or a file"
                    )))
                }
                Err(_) => {
                    let path = PathBuf::from(&setup);
                    let c = odah::render::setups::SetupConfig::load(&path)?;
                    let n = c
                        .setup
                        .ok_or_else(|| odah::Error::format(&path, "names no set-up; add \"setup\": 1, 2, 3 or 4"))?;
                    (n, Some(c))
                }
            };
            let frames = match frames {
                None => None,
                Some(f) => {
                    let parsed = f
                        .split_once("..")
                        .and_then(|(a, b)| Some((a.trim().parse::<usize>().ok()?, b.trim().parse::<usize>().ok()?)));
                    match parsed {
                        Some((a, b)) if a < b => Some((a, b)),
                        _ => {
                            return Err(odah::Error::Invalid(format!(
                                "--frames '{f}': expected A..B with A < B"
                            )))
                        }
                    }
                }
            };
            let config = match (config, file_config) {
                (Some(_), Some(_)) => {
                    return Err(odah::Error::Invalid(
                        "--setup FILE already configures the cameras; drop --config".into(),
                    ))
                }
                (Some(p), None) => odah::render::setups::SetupConfig::load(&p)?,
                (None, Some(c)) => c,
                (None, None) => Default::default(),
            };
            let args = odah::render::video::RenderArgs {
                fit,
                setup,
                config,
                trial,
                rig,
                frames,
                msaa,
                seed,
                mp4: mp4.unwrap_or_else(odah::render::video::ffmpeg_available),
                ffmpeg: "ffmpeg".into(),
                two_view,
                seg,
                depth,
                out: out.clone(),
                ctx,
            };
            let r = odah::render::video::run(&args)?;
            println!(
                "{} videos, {} images in {:.1} s rendering + {:.1} s writing ({:.2} images/s); wrote {}",
                r.videos,
                r.images,
                r.render_seconds,
                r.write_seconds,
                r.images as f64 / (r.render_seconds + r.write_seconds).max(1e-9),
                out.display()
            );
        }
        Cmd::Synth {
            skaters,
            trials,
            seed,
            rate,
            length,
            bad,
            clean,
            out,
        } => {
            let cfg = odah::synth::study::StudyConfig {
                skaters,
                trials,
                seed,
                rate,
                length,
                bad_trials: bad,
                artefacts: if clean {
                    odah::synth::markers::ArtefactConfig::none()
                } else {
                    Default::default()
                },
                ..Default::default()
            };
            let study = odah::synth::study::write_study(&cfg, &out)?;
            let frames: usize = study.trials.iter().map(|t| t.frames).sum();
            println!(
                "wrote {}: {} skaters, {} trials ({} made bad on purpose), {frames} frames",
                out.display(),
                study.skaters.len(),
                study.trials.len(),
                study.trials.iter().filter(|t| t.bad).count()
            );
        }
        Cmd::Pipeline {
            config,
            out,
            shard,
            dry_run,
        } => {
            let (cfg, bytes) = odah::pipeline::PipelineConfig::read(&config)?;
            let shard = shard.as_deref().map(odah::pipeline::Shard::parse).transpose()?;
            let opts = odah::pipeline::RunOptions {
                out,
                shard,
                dry_run,
                ctx,
            };
            let s = odah::pipeline::run(&cfg, &bytes, &opts)?;
            if !dry_run {
                print_summary(&opts.out, &s);
            }
        }
        Cmd::Demo {
            out,
            full,
            print_config,
            dry_run,
        } => {
            let text = odah::pipeline::config::demo_config(full);
            if print_config {
                print!("{text}");
                return Ok(());
            }
            let path = PathBuf::from(if full { "odah-demo-full.toml" } else { "odah-demo.toml" });
            let cfg = odah::pipeline::PipelineConfig::parse(&text, &path)?;
            let opts = odah::pipeline::RunOptions {
                out,
                shard: None,
                dry_run,
                ctx,
            };
            let s = odah::pipeline::run(&cfg, text.as_bytes(), &opts)?;
            if !dry_run {
                print_summary(&opts.out, &s);
            }
        }
        Cmd::Merge { shards, out } => {
            let s = odah::pipeline::merge(&shards, &out, &ctx)?;
            print_summary(&out, &s);
        }
        Cmd::Eval { pred, truth, out } => {
            let items = odah::evaluation::pair(&pred, &truth)?;
            let r = odah::evaluation::evaluate(&items)?;
            if let Some(o) = &out {
                r.write(o)?;
                eprintln!("wrote {}", o.display());
            }
            print!("{}", r.markdown());
        }
        Cmd::Verify { dir } => {
            let m = odah::pipeline::manifest::Manifest::load(&dir)?;
            let (bad, unlisted) = m.verify(&dir)?;
            if !bad.is_empty() {
                return Err(odah::Error::Invalid(format!(
                    "{}: {} of {} files missing or changed: {}",
                    dir.display(),
                    bad.len(),
                    m.files.len(),
                    odah::pipeline::manifest::Manifest::preview(&bad)
                )));
            }
            if !unlisted.is_empty() {
                return Err(odah::Error::Invalid(format!(
                    "{}: {} files are not in manifest.json (not made by this run?): {}",
                    dir.display(),
                    unlisted.len(),
                    odah::pipeline::manifest::Manifest::preview(&unlisted)
                )));
            }
            println!("{}: all {} files match manifest.json", dir.display(), m.files.len());
        }
        Cmd::Augment {
            cmd:
                AugmentCmd::LockArms {
                    model,
                    motion,
                    out,
                    trc,
                },
        } => {
            let n = odah::formats::all_or_nothing(|| {
                odah::synth::augment::lock_arms(&model, &motion, &out, trc.as_deref())
            })?;
            println!("wrote {} ({n} frames, arms locked behind the back)", out.display());
        }
        Cmd::Bench { cmd } => match cmd {
            BenchCmd::Lbs {
                frames,
                model,
                reps,
                json,
                no_correctives,
                frames_per_invocation,
                verts_per_invocation,
                frame_major,
            } => {
                let skin = odah::body::lbs_gpu::SkinOptions {
                    correctives: !no_correctives,
                    frames_per_invocation,
                    verts_per_invocation,
                    frame_major,
                    ..Default::default()
                };
                let report = odah::bench::lbs::run(&ctx, &model, frames, reps, skin)?;
                if json {
                    println!("{}", serde_json::to_string_pretty(&report).expect("serialisable"));
                } else {
                    print!("{}", report.table());
                }
            }
            BenchCmd::Ik {
                setup,
                model,
                trc,
                reference,
                accuracy,
                chunk,
                reps,
                json,
            } => {
                let (setup, model, trc, reference) = odah::bench::ik::default_inputs(setup, model, trc, reference)?;
                let report =
                    odah::bench::ik::run(&ctx, &setup, &model, &trc, reference.as_deref(), accuracy, chunk, reps)?;
                if json {
                    println!("{}", serde_json::to_string_pretty(&report).expect("serialisable"));
                } else {
                    print!("{}", report.table());
                }
            }
            BenchCmd::Render {
                frames,
                width,
                height,
                msaa,
                blender_frames,
                json,
            } => {
                let b = odah::bench::render::run(&ctx, frames, width, height, msaa, blender_frames)?;
                if json {
                    println!("{}", serde_json::to_string_pretty(&b).expect("serialisable"));
                } else {
                    print!("{}", b.table());
                }
            }
            BenchCmd::Fit { body, frames, json } => {
                let b = odah::fit::stage::bench(&body, frames, &ctx)?;
                if json {
                    println!("{}", serde_json::to_string_pretty(&b).expect("serialisable"));
                } else {
                    print!("{}", odah::fit::stage::bench_table(&b));
                }
            }
            BenchCmd::Fk {
                model,
                frames,
                reps,
                json,
            } => {
                let report = odah::bench::fk::run(&ctx, model.as_deref(), frames, reps)?;
                if json {
                    println!("{}", serde_json::to_string_pretty(&report).expect("serialisable"));
                } else {
                    print!("{}", report.table());
                }
            }
        },
    }
    Ok(())
}

/// The end-of-run summary: jobs run and skipped, the dataset's size, and
/// where the report is.
fn print_summary(out: &std::path::Path, s: &odah::pipeline::RunSummary) {
    println!(
        "{} jobs run, {} already done; {} files, {:.1} MB in {} ({:.1} s)",
        s.ran.len(),
        s.skipped,
        s.files,
        s.bytes as f64 / 1e6,
        out.display(),
        s.seconds
    );
    let mut slow = s.ran.clone();
    slow.sort_by(|a, b| b.1.total_cmp(&a.1));
    for (id, secs) in slow.iter().take(5) {
        println!("  {id}: {secs:.1} s");
    }
    let report = out.join("report/report.md");
    if report.exists() {
        println!("report: {}", report.display());
    }
    let mae = out.join("stage4/eval/mae.md");
    if let Ok(t) = std::fs::read_to_string(&mae) {
        // The summary table: the first block of the evaluation.
        for line in t.lines().take_while(|l| !l.starts_with("###")) {
            println!("{line}");
        }
    }
}

/// A count that must be at least 1 (frames, iterations, influences).
fn positive_count(s: &str) -> Result<usize, String> {
    match s.parse::<usize>() {
        Ok(0) => Err("expected at least 1".into()),
        Ok(v) => Ok(v),
        Err(e) => Err(format!("'{s}': {e}")),
    }
}

/// A count from 1 to `max`: sizes that set what a command allocates are
/// bounded before it allocates.
fn count_up_to(max: usize) -> impl Fn(&str) -> Result<usize, String> + Clone + Send + Sync + 'static {
    move |s| match positive_count(s)? {
        v if v > max => Err(format!("{v} is more than the {max} allowed")),
        v => Ok(v),
    }
}

/// Samples per pixel: the counts Vulkan devices offer.
fn msaa_samples(s: &str) -> Result<u32, String> {
    match s.parse::<u32>() {
        Ok(v @ (1 | 2 | 4 | 8)) => Ok(v),
        Ok(v) => Err(format!("{v}: expected 1, 2, 4 or 8")),
        Err(e) => Err(format!("'{s}': {e}")),
    }
}

/// A number that must be positive and finite (a focal length, a distance).
fn positive_finite(s: &str) -> Result<f64, String> {
    match s.parse::<f64>() {
        Ok(v) if v.is_finite() && v > 0.0 => Ok(v),
        Ok(v) => Err(format!("{v} is not a positive finite number")),
        Err(e) => Err(format!("'{s}': {e}")),
    }
}

fn main() -> ExitCode {
    match run(Cli::parse()) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("odah: error: {e}");
            ExitCode::FAILURE
        }
    }
}
