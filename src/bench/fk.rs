//! `odah bench fk`: the GPU batch forward kinematics of an OpenSim model
//! against the exact f64 path over the same frames, time and error side by
//! side from one run, with the wall time split into upload, dispatch and
//! readback so a loss on a software device shows where the time goes.

use super::median;
use crate::formats::osim;
use crate::gpu::{Context, ContextOptions};
use crate::skeleton::fk_gpu::{FkOutputs, SkeletonFk};
use crate::skeleton::{KinematicProgram, Model, Pose};
use crate::{Error, Result};
use serde::Serialize;
use std::path::Path;
use std::time::Instant;

/// Everything one run of the benchmark measured.
#[derive(Debug, Serialize)]
pub struct FkReport {
    /// Vulkan device name.
    pub device: String,
    /// The model file.
    pub model: String,
    /// Why this model: given, or which default was found.
    pub model_source: String,
    /// Bodies including ground.
    pub bodies: usize,
    /// Joints (= joint centres per frame).
    pub joints: usize,
    /// Coordinates per frame.
    pub coordinates: usize,
    /// Markers per frame.
    pub markers: usize,
    /// Frames per batch.
    pub frames: usize,
    /// Timed repetitions (medians are reported).
    pub reps: usize,
    /// GPU time of the FK pass from timestamps, median, ms.
    pub gpu_ms: f64,
    /// Wall time of one batch without timestamps: upload + dispatch + readback of
    /// every output (bodies, markers, joint centres), median, ms.
    pub wall_ms: f64,
    /// Of the wall time: converting the coordinates to f32 and writing them, median, ms.
    pub upload_ms: f64,
    /// Of the wall time: recording, submitting and waiting for the pass, median, ms.
    pub dispatch_ms: f64,
    /// Of the wall time: reading back bodies, markers and joint centres into host
    /// vectors kept from the previous repetition, median, ms.
    pub readback_ms: f64,
    /// Allocating the batch's buffers, views and descriptor set (once, not in `wall_ms`), ms.
    pub alloc_ms: f64,
    /// The f64 FK (`KinematicProgram::pose_into`, into vectors kept from the
    /// previous repetition) over the same frames, one thread, median, ms.
    pub cpu_ms: f64,
    /// Frames per second from the GPU timestamps.
    pub gpu_frames_per_s: f64,
    /// Frames per second from the GPU wall time.
    pub wall_frames_per_s: f64,
    /// Frames per second of the f64 path.
    pub cpu_frames_per_s: f64,
    /// Max |GPU − f64| over markers, m.
    pub max_err_markers_m: f64,
    /// Max |GPU − f64| over joint centres, m.
    pub max_err_centres_m: f64,
    /// Max |GPU − f64| over body origins, m.
    pub max_err_bodies_m: f64,
    /// Max |GPU − f64| over body rotation entries.
    pub max_err_rotations: f64,
    /// The largest of the three position errors, m.
    pub max_err_m: f64,
}

impl FkReport {
    /// A human-readable table.
    pub fn table(&self) -> String {
        let mut s = format!(
            "device {} | model {} ({})\nbodies={} joints={} coordinates={} markers={} frames={} reps={}\n",
            self.device,
            self.model,
            self.model_source,
            self.bodies,
            self.joints,
            self.coordinates,
            self.markers,
            self.frames,
            self.reps
        );
        s += &format!("{:<30}{:>12}{:>14}{:>14}\n", "", "ms/batch", "frames/s", "max err (m)");
        s += &format!(
            "{:<30}{:>12.3}{:>14.0}{:>14.2e}\n",
            "GPU (wall)", self.wall_ms, self.wall_frames_per_s, self.max_err_m
        );
        s += &format!(
            "{:<30}{:>12.3}\n{:<30}{:>12.3}\n{:<30}{:>12.3}\n",
            "  upload q", self.upload_ms, "  submit + wait", self.dispatch_ms, "  readback", self.readback_ms
        );
        s += &format!(
            "{:<30}{:>12.3}{:>14.0}\n",
            "GPU (timestamps)", self.gpu_ms, self.gpu_frames_per_s
        );
        s += &format!(
            "{:<30}{:>12.3}{:>14.0}{:>14}\n",
            "CPU f64 (1 thread)", self.cpu_ms, self.cpu_frames_per_s, "(reference)"
        );
        s += &format!(
            "errors: markers {:.2e} m, joint centres {:.2e} m, body origins {:.2e} m, rotations {:.2e}\n",
            self.max_err_markers_m, self.max_err_centres_m, self.max_err_bodies_m, self.max_err_rotations
        );
        s += &format!(
            "batch allocation (once, not in wall): {:.3} ms; wall speed-up over CPU: {:.2}x\n",
            self.alloc_ms,
            self.cpu_ms / self.wall_ms
        );
        s
    }
}

/// The all-joints test model, built in so that the benchmark runs from an
/// installed binary (a container, a GPU host without the repository).
const ALL_JOINTS_OSIM: &str = include_str!("../../tests/data/all_joints.osim");

/// The model `odah bench fk` uses without `--model`: the Rajagopal 2016
/// fixture when the shared fixtures are present ($ODAH_FIXTURES or
/// ../shared/fixtures beside the source), else the built-in copy of
/// tests/data/all_joints.osim. Returns the model, its name and why it was chosen.
pub fn default_model() -> Result<(Model, String, String)> {
    let fixtures = super::fixtures_dir();
    let raj = fixtures.join("opensim/rajagopal/generic_unscaled.osim");
    if raj.is_file() {
        let m = osim::read_osim(&raj)?;
        return Ok((m, raj.display().to_string(), "default: Rajagopal 2016 fixture".into()));
    }
    let name = "tests/data/all_joints.osim (built in)";
    Ok((
        osim::parse_osim(ALL_JOINTS_OSIM, Path::new(name))?,
        name.into(),
        format!(
            "default: Rajagopal fixture not found under {}, using the all-joints test model",
            fixtures.display()
        ),
    ))
}

/// Frames uniform within each coordinate's range (fixed seed), rounded to f32
/// so that both paths evaluate exactly the same inputs.
pub fn bench_frames(model: &Model, frames: usize, seed: u64) -> Vec<Vec<f64>> {
    let mut state = seed;
    let mut next = move || {
        state = state
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (state >> 11) as f64 / (1u64 << 53) as f64
    };
    (0..frames)
        .map(|_| {
            model
                .coordinates
                .iter()
                .map(|c| {
                    let (lo, hi) = (c.range[0].min(c.range[1]), c.range[0].max(c.range[1]));
                    (lo + (hi - lo) * next()) as f32 as f64
                })
                .collect()
        })
        .collect()
}

/// Runs the whole benchmark on `model` (or [`default_model`]).
pub fn run(opts: &ContextOptions, model: Option<&Path>, frames: usize, reps: usize) -> Result<FkReport> {
    if frames == 0 || reps == 0 {
        return Err(Error::Invalid("--frames and --reps must be at least 1".into()));
    }
    let (m, name, source) = match model {
        Some(p) => (osim::read_osim(p)?, p.display().to_string(), "given".to_string()),
        None => default_model()?,
    };
    let prog = KinematicProgram::new(&m)?;
    let ctx = Context::new(opts)?;
    let fk = SkeletonFk::new(&ctx, &prog)?;
    let qs = bench_frames(&m, frames, 42);
    let t = Instant::now();
    let mut batch = fk.batch(&ctx, frames)?;
    let alloc_ms = t.elapsed().as_secs_f64() * 1e3;
    // Warm-up: lavapipe compiles the shader on its first dispatch.
    batch.write_coordinates(&ctx, &qs)?;
    fk.run(&ctx, &mut batch, true)?;
    let (mut up, mut disp, mut down, mut wall, mut gpu) = (vec![], vec![], vec![], vec![], vec![]);
    // One set of host vectors for every repetition, as a caller reading each
    // batch keeps them.
    let mut out = FkOutputs::default();
    // Each repetition times the GPU batch as a user runs it (no timestamps), then
    // once more with timestamps for the GPU time, then the CPU path: interleaved,
    // so that load from other processes affects all three alike.
    // The f64 path likewise poses into vectors kept from the previous repetition.
    let (mut cpu, mut poses) = (Vec::with_capacity(reps), vec![Pose::default(); frames]);
    for _ in 0..reps {
        let t0 = Instant::now();
        batch.write_coordinates(&ctx, &qs)?;
        let t1 = Instant::now();
        fk.run(&ctx, &mut batch, false)?;
        let t2 = Instant::now();
        batch.read_into(&ctx, &mut out)?;
        let t3 = Instant::now();
        let ms = |a: Instant, b: Instant| (b - a).as_secs_f64() * 1e3;
        up.push(ms(t0, t1));
        disp.push(ms(t1, t2));
        down.push(ms(t2, t3));
        wall.push(ms(t0, t3));
        fk.run(&ctx, &mut batch, true)?;
        gpu.push(batch.timings.iter().map(|t| t.1).sum::<f64>());
        let t = Instant::now();
        for (q, pose) in qs.iter().zip(&mut poses) {
            prog.pose_into(q, pose)?;
        }
        cpu.push(t.elapsed().as_secs_f64() * 1e3);
    }
    let (markers, centres, bodies) = (&out.markers, &out.centres, &out.bodies);
    let (nm, nj, nb) = (fk.num_markers(), fk.num_joints(), fk.num_bodies());
    let d3 = |a: [f32; 3], b: [f64; 3]| (0..3).map(|k| (a[k] as f64 - b[k]).abs()).fold(0.0, f64::max);
    let (mut em, mut ec, mut eb, mut er) = (0.0f64, 0.0f64, 0.0f64, 0.0f64);
    for (f, pose) in poses.iter().enumerate() {
        for (i, p) in pose.markers.iter().enumerate() {
            em = em.max(d3(markers[f * nm + i], *p));
        }
        for (i, p) in pose.joint_centres.iter().enumerate() {
            ec = ec.max(d3(centres[f * nj + i], *p));
        }
        for (i, x) in pose.bodies.iter().enumerate() {
            let rows = bodies[f * nb + i];
            eb = eb.max(d3([rows[0][3], rows[1][3], rows[2][3]], x.p));
            for (row, xr) in rows.iter().zip(&x.r) {
                for (a, b) in row.iter().zip(xr) {
                    er = er.max((*a as f64 - b).abs());
                }
            }
        }
    }
    let (gpu_ms, wall_ms, cpu_ms) = (median(gpu), median(wall), median(cpu));
    let per_s = |ms: f64| {
        if ms > 0.0 {
            frames as f64 / (ms * 1e-3)
        } else {
            f64::NAN
        }
    };
    Ok(FkReport {
        device: ctx.device_name(),
        model: name,
        model_source: source,
        bodies: nb,
        joints: nj,
        coordinates: fk.num_coordinates(),
        markers: nm,
        frames,
        reps,
        gpu_ms,
        wall_ms,
        upload_ms: median(up),
        dispatch_ms: median(disp),
        readback_ms: median(down),
        alloc_ms,
        cpu_ms,
        gpu_frames_per_s: per_s(gpu_ms),
        wall_frames_per_s: per_s(wall_ms),
        cpu_frames_per_s: per_s(cpu_ms),
        max_err_markers_m: em,
        max_err_centres_m: ec,
        max_err_bodies_m: eb,
        max_err_rotations: er,
        max_err_m: em.max(ec).max(eb),
    })
}
