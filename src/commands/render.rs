//! `odah render`: each fitted trial seen by the method's camera rigs, in the
//! rink — one PNG per camera and frame of every rig's visible span, next to
//! the rig's calibration and labels (as `odah cameras` writes them).
//!
//! The skinned vertex buffer goes straight from the skinning pass to the
//! raster pass; the rink is one static mesh uploaded once per trial.

use super::cameras::{write_rig, TrialGeometry};
use crate::body::lbs::Shaped;
use crate::body::PoseParams;
use crate::fit::layout::{Layout, Resolved};
use crate::fit::output::SubjectOutput;
use crate::formats::osim;
use crate::gpu::lbs::{SkinOptions, Skinner};
use crate::gpu::{Context, ContextOptions};
use crate::render::setups::{rigs_along, visible_span, SetupConfig};
use crate::render::{rink, BodyMesh, BodyRenderer, SceneMesh};
use crate::{Error, Result};
use std::path::{Path, PathBuf};

/// Arguments of `odah render`.
#[derive(Debug, Clone)]
pub struct RenderArgs {
    /// An `odah fit` output folder.
    pub fit: PathBuf,
    /// Camera set-up (1–4).
    pub setup: u8,
    /// Camera configuration.
    pub config: SetupConfig,
    /// Only this rig (index along the straight).
    pub rig: Option<usize>,
    /// Only trial frames in this range (within each rig's span).
    pub frames: Option<(usize, usize)>,
    /// MSAA samples.
    pub msaa: u32,
    /// Seed of the outfit colours.
    pub seed: u64,
    /// Output folder.
    pub out: PathBuf,
    /// Device selection.
    pub ctx: ContextOptions,
}

/// What a render run wrote.
#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct RenderReport {
    /// Videos (rig spans) rendered.
    pub videos: usize,
    /// Images written.
    pub images: usize,
    /// Seconds spent skinning and rasterising with readback, and writing PNGs.
    pub render_seconds: f64,
    /// Seconds spent encoding and writing PNGs.
    pub write_seconds: f64,
}

/// The trial's outfit: one of the four colours, drawn from the seed and the
/// trial name (FNV-1a), so a re-run gives the same suit.
pub fn outfit(seed: u64, trial: &str) -> u32 {
    let mut h: u64 = 0xcbf29ce484222325 ^ seed;
    for b in trial.bytes() {
        h ^= b as u64;
        h = h.wrapping_mul(0x100000001b3);
    }
    (h % 4) as u32
}

/// `odah render`.
pub fn run(args: &RenderArgs) -> Result<RenderReport> {
    let fit_json = args.fit.join("fit.json");
    let text = std::fs::read_to_string(&fit_json).map_err(|e| Error::io(&fit_json, e))?;
    let subject: SubjectOutput =
        serde_json::from_str(&text).map_err(|e| Error::format(&fit_json, format!("not an odah fit output: {e}")))?;
    let model = osim::read_osim(Path::new(&subject.model))?;
    let body = super::body::load_body(&subject.body)?;
    let layout = Layout::load(&args.fit.join("layout.json"), &body)?;
    let res = Resolved::new(&body, layout.clone())?;
    let shaped = Shaped::new(&body, &subject.betas);
    let pts = res.subject_points(&shaped);
    let nm = layout.markers.len();
    let osim_marker: Vec<usize> = layout
        .markers
        .iter()
        .map(|m| model.markers.iter().position(|x| x.name == m.name).unwrap_or(0))
        .collect();
    let ctx = Context::new(&args.ctx)?;
    let skinner = Skinner::new(&ctx, &body, SkinOptions::default())?;
    let subj = skinner.subject(&ctx, &subject.betas)?;
    let mesh = BodyMesh::new(&ctx, &body.faces, body.part_labels.as_deref(), body.num_verts)?;
    let renderer = BodyRenderer::new(&ctx, args.config.width, args.config.height, args.msaa)?;
    let mut report = RenderReport::default();
    for trial in &subject.trials {
        let tg = TrialGeometry::new(&model, trial, &res, &shaped, &pts[..nm], &args.config)?;
        let r = rink::straight(tg.x_range[0], tg.x_range[1], tg.lane);
        let scene = SceneMesh::new(&ctx, &r.positions, &r.normals, &r.parts, &r.faces)?;
        let suit = outfit(args.seed, &trial.trial);
        for rig in rigs_along(&args.config, args.setup, tg.x_range, tg.lane)? {
            if args.rig.is_some_and(|k| k != rig.index) {
                continue;
            }
            let Some((a, b)) = visible_span(&rig, &tg.corners) else {
                continue;
            };
            let (a, b) = match args.frames {
                Some((fa, fb)) => (a.max(fa), b.min(fb)),
                None => (a, b),
            };
            if a >= b {
                continue;
            }
            let dir = args
                .out
                .join(&trial.trial)
                .join(format!("setup{}", args.setup))
                .join(format!("rig{:02}", rig.index));
            std::fs::create_dir_all(&dir).map_err(|e| Error::io(&dir, e))?;
            write_rig(
                &dir,
                &rig,
                &args.config,
                &tg.sk,
                &tg.times,
                &tg.qs,
                &tg.body_markers,
                &osim_marker,
                a,
                b,
            )?;
            report.videos += 1;
            let step = skinner.max_frames_per_batch().clamp(1, 64);
            for c0 in (a..b).step_by(step) {
                let c1 = (c0 + step).min(b);
                let params = PoseParams {
                    betas: subject.betas.clone(),
                    poses: trial.poses[c0..c1].to_vec(),
                    transl: trial.transl[c0..c1].to_vec(),
                };
                let t0 = std::time::Instant::now();
                let posed = skinner.pose(&ctx, &subj, &params, false)?;
                report.render_seconds += t0.elapsed().as_secs_f64();
                for nc in &rig.cameras {
                    let cam_dir = dir.join(&nc.name);
                    std::fs::create_dir_all(&cam_dir).map_err(|e| Error::io(&cam_dir, e))?;
                    for f in c0..c1 {
                        let t1 = std::time::Instant::now();
                        let rgba = renderer.render_in(&ctx, Some(&scene), &mesh, &posed, f - c0, &nc.camera, suit)?;
                        let t2 = std::time::Instant::now();
                        report.render_seconds += (t2 - t1).as_secs_f64();
                        super::body::write_png(
                            &cam_dir.join(format!("{f:05}.png")),
                            args.config.width,
                            args.config.height,
                            &rgba,
                        )?;
                        report.write_seconds += t2.elapsed().as_secs_f64();
                        report.images += 1;
                    }
                }
            }
        }
    }
    Ok(report)
}
