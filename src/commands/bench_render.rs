//! `odah bench render`: frames per second of the stage-3 render at the
//! method's resolution — raster only, with readback, and with PNG encoding —
//! and the time of each part, on a fitted synthetic skater in the rink.
//! Blender (Debian's `blender`, headless) is the baseline where installed.

use super::fit::{solve_trial, synthetic_trial};
use crate::body::PoseParams;
use crate::fit::{self, FitSettings, ShapeOptions, SkeletonFrames, TrialProblem};
use crate::gpu::lbs::{SkinOptions, Skinner};
use crate::gpu::{Context, ContextOptions};
use crate::render::setups::{rig, SetupConfig};
use crate::render::{rink, BodyMesh, BodyRenderer, SceneMesh};
use crate::Result;
use std::time::Instant;

/// `odah bench render` result.
#[derive(Debug, Clone, serde::Serialize)]
pub struct RenderBench {
    /// Device.
    pub device: String,
    /// Image size and samples.
    pub width: u32,
    /// Image height.
    pub height: u32,
    /// MSAA samples.
    pub msaa: u32,
    /// Frames rendered per measurement.
    pub frames: usize,
    /// Body triangles and rink triangles.
    pub triangles: [usize; 2],
    /// Skinning (with normals), milliseconds per frame.
    pub skin_ms: f64,
    /// Raster pass alone (submit and wait), ms per frame.
    pub raster_ms: f64,
    /// Raster with the image copied back to the host, ms per frame.
    pub raster_readback_ms: f64,
    /// PNG encoding of a read-back frame, ms per frame.
    pub encode_ms: f64,
    /// Frames per second: raster only, with readback, with encoding (all
    /// with skinning).
    pub fps: [f64; 3],
    /// The Blender baseline, when installed (else why not).
    pub blender: String,
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// Runs the bench.
pub fn run(ctx_opts: &ContextOptions, frames: usize, width: u32, height: u32, msaa: u32) -> Result<RenderBench> {
    let frames = frames.max(1);
    let (model, _, qs) = synthetic_trial(frames.max(48), 240.0)?;
    let body = crate::body::default_body(&Default::default());
    let stand = SkeletonFrames::new(&model, &[model.default_coordinates()])?;
    let subject = fit::fit_subject(&body, &model, &stand, 0, &ShapeOptions::default())?;
    let sk = SkeletonFrames::new(&model, &qs)?;
    let tp = TrialProblem::new(&body, &subject, &sk)?;
    let sol = solve_trial(
        None,
        &tp,
        &FitSettings {
            iterations: 3,
            ..Default::default()
        },
        false,
        &mut |_, _| {},
    )?;
    let (poses, transl) = tp.unpack(&sol.xs);
    let params = PoseParams {
        betas: subject.betas.clone(),
        poses: poses[..frames]
            .iter()
            .map(|p| p.iter().map(|v| v.to_array()).collect())
            .collect(),
        transl: transl[..frames].iter().map(|v| v.to_array()).collect(),
    };
    let ctx = Context::new(ctx_opts)?;
    let skinner = Skinner::new(&ctx, &body, SkinOptions::default())?;
    let subj = skinner.subject(&ctx, &params.betas)?;
    let cfg = SetupConfig {
        width,
        height,
        ..Default::default()
    };
    let pelvis: Vec<f64> = transl[..frames].iter().map(|t| t.x).collect();
    let mid = 0.5 * (pelvis[0] + pelvis[frames - 1]);
    let lane = transl.iter().map(|t| t.z).sum::<f64>() / transl.len() as f64;
    let cam = rig(&cfg, 1, 0, mid, lane)?.cameras[0].camera.clone();
    let r = rink::straight(mid - 5.0, mid + 5.0, lane);
    let scene = SceneMesh::new(&ctx, &r.positions, &r.normals, &r.parts, &r.faces)?;
    let mesh = BodyMesh::new(&ctx, &body.faces, body.part_labels.as_deref(), body.num_verts)?;
    let renderer = BodyRenderer::new(&ctx, width, height, msaa)?;
    // Warm-up.
    let posed = skinner.pose(&ctx, &subj, &params, false)?;
    renderer.render_in(&ctx, Some(&scene), &mesh, &posed, 0, &cam, 0)?;
    let t = Instant::now();
    let posed = skinner.pose(&ctx, &subj, &params, false)?;
    let skin_ms = t.elapsed().as_secs_f64() * 1e3 / frames as f64;
    let mut raster = Vec::new();
    let mut readback = Vec::new();
    let mut encode = Vec::new();
    for f in 0..frames {
        let t = Instant::now();
        renderer.raster_only(&ctx, Some(&scene), &mesh, &posed, f, &cam, 0)?;
        raster.push(t.elapsed().as_secs_f64() * 1e3);
        let t = Instant::now();
        let rgba = renderer.render_in(&ctx, Some(&scene), &mesh, &posed, f, &cam, 0)?;
        readback.push(t.elapsed().as_secs_f64() * 1e3);
        let t = Instant::now();
        let rgb: Vec<u8> = rgba.chunks_exact(4).flat_map(|p| [p[0], p[1], p[2]]).collect();
        let mut png = Vec::new();
        image::ImageEncoder::write_image(
            image::codecs::png::PngEncoder::new_with_quality(
                &mut png,
                image::codecs::png::CompressionType::Fast,
                image::codecs::png::FilterType::Adaptive,
            ),
            &rgb,
            width,
            height,
            image::ExtendedColorType::Rgb8,
        )
        .map_err(|e| crate::Error::Invalid(format!("PNG encoding: {e}")))?;
        encode.push(t.elapsed().as_secs_f64() * 1e3);
    }
    let (raster_ms, raster_readback_ms, encode_ms) = (median(raster), median(readback), median(encode));
    let blender = match which("blender") {
        Some(p) => format!(
            "blender found at {p}, but the Blender baseline is not automated yet (needs the skater exported as a scene)"
        ),
        None => "blender not installed (apt-get install blender) — baseline skipped".into(),
    };
    Ok(RenderBench {
        device: ctx.device_name(),
        width,
        height,
        msaa,
        frames,
        triangles: [body.faces.len() / 3, r.faces.len() / 3],
        skin_ms,
        raster_ms,
        raster_readback_ms,
        encode_ms,
        fps: [
            1e3 / (skin_ms + raster_ms),
            1e3 / (skin_ms + raster_readback_ms),
            1e3 / (skin_ms + raster_readback_ms + encode_ms),
        ],
        blender,
    })
}

fn which(cmd: &str) -> Option<String> {
    let path = std::env::var_os("PATH")?;
    std::env::split_paths(&path)
        .map(|d| d.join(cmd))
        .find(|p| p.is_file())
        .map(|p| p.display().to_string())
}

impl RenderBench {
    /// The bench as a table.
    pub fn table(&self) -> String {
        format!(
            "render on {} at {}×{}, {}× MSAA, {} frames (body {} + rink {} triangles), medians per frame:\n\
             skinning (with normals)   {:8.2} ms\n\
             raster                    {:8.2} ms   → {:6.1} frames/s with skinning\n\
             raster + readback         {:8.2} ms   → {:6.1} frames/s\n\
             + PNG encoding            {:8.2} ms   → {:6.1} frames/s\n\
             baseline: {}\n",
            self.device,
            self.width,
            self.height,
            self.msaa,
            self.frames,
            self.triangles[0],
            self.triangles[1],
            self.skin_ms,
            self.raster_ms,
            self.fps[0],
            self.raster_readback_ms,
            self.fps[1],
            self.encode_ms,
            self.fps[2],
            self.blender
        )
    }
}
