//! `odah render`: each fitted trial seen by the method's camera rigs, in the
//! rink — one PNG per camera and frame of every rig's visible span, next to
//! the rig's calibration and labels (as `odah cameras` writes them).
//!
//! The skinned vertex buffer goes straight from the skinning pass to the
//! raster pass; the rink is one static mesh uploaded once per trial.

use super::labels::{write_rig, TrialGeometry};
use crate::body::lbs_gpu::{SkinOptions, Skinner};
use crate::body::PoseParams;
use crate::formats::npy::{Array, DType};
use crate::gpu::{Context, ContextOptions};
use crate::render::body_pass::Under;
use crate::render::camera_setups::{trial_rigs, visible_span, CameraConfig};
use crate::render::{
    capture, rink, Appearance, BodyMesh, BodyRenderer, Camera, Features, Look, SceneMesh, ShadowBox, Texture,
};
use crate::{Error, Result};
use std::path::{Path, PathBuf};

/// Arguments of `odah render`.
#[derive(Debug, Clone)]
pub struct RenderConfig {
    /// An `odah fit` output folder.
    pub fit: PathBuf,
    /// Camera set-up (1–4).
    pub setup: u8,
    /// Camera configuration.
    pub config: CameraConfig,
    /// Only this trial (its name in fit.json), so a long study can be split
    /// into jobs.
    pub trial: Option<String>,
    /// Only this rig (index along the straight).
    pub rig: Option<usize>,
    /// Only trial frames in this range (within each rig's span).
    pub frames: Option<(usize, usize)>,
    /// MSAA samples.
    pub msaa: u32,
    /// Seed of each trial's appearance (suit design, skin, hair, lane
    /// armband, start number).
    pub seed: u64,
    /// The features of the look drawn (default: all).
    pub features: Features,
    /// The body's own texture image, painted at the body model's texture
    /// coordinates (`vt`, `ft`) instead of the procedural suit and face.
    pub texture: Option<PathBuf>,
    /// Write each camera's frames as numbered PNGs in its folder.
    pub png: bool,
    /// Encode each camera's frames as an MP4 through ffmpeg (with `png`,
    /// both are written).
    pub mp4: bool,
    /// The ffmpeg program for MP4s: `ffmpeg` (found on the PATH) unless a
    /// caller has its own build, or a stand-in that tests how failures end.
    pub ffmpeg: PathBuf,
    /// Also export every two-camera rig for the two-view kinematics network
    /// (Lin et al. 2024) under this folder, as its testing scripts read it
    /// with this folder as their `--data_dir`: `ODAH/video/<subject>/<action>_front.mp4`
    /// and `_side.mp4` decimated to 60 fps beside
    /// `<subject>_<action>_camera_info.npy` (K and [R|t] in metres per view),
    /// and the clip's truth `ODAH/ik_groundtruth_sync_final/<subject>/ik_<action>_radians.mot`;
    /// the action is [`two_view_action`]. Needs ffmpeg.
    pub two_view: Option<PathBuf>,
    /// Also write each frame's part-segmentation mask: an 8-bit PNG, 0 for
    /// background and rink, 1 + the part index (`PART_NAMES`) for the body.
    pub seg: bool,
    /// Also write each frame's depth (metres along the optical axis, +∞
    /// where nothing is drawn) as a one-channel EXR next to the image.
    pub depth: bool,
    /// Also write each frame's depth as a 16-bit grey PNG in millimetres
    /// (0 where nothing is drawn or beyond 65.535 m): a quarter of the
    /// EXR's size, read by every image library.
    pub depth16: bool,
    /// Also write each frame's forward optical flow to the next trial frame
    /// (`_flow.exr`, R and G: pixels) and where its points are hidden there
    /// (`_flowocc.png`, 255); none for a trial's last frame.
    pub flow: bool,
    /// Also write each rig's per-frame 2D boxes of the skater (`bboxes.npz`):
    /// every skinned vertex projected, so the box is the whole body's even
    /// where the rink hides part of it.
    pub bbox: bool,
    /// Motion blur, vignetting, sensor noise and the MP4 encoder's quality.
    pub capture: capture::Capture,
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
    /// Seconds the render waited on writing: handing frames to the
    /// writers (and encoders) when their queues are full, and the files
    /// still queued at the end (the rest of the writing overlaps the
    /// render).
    pub write_seconds: f64,
}

/// `odah render`.
pub fn run(args: &RenderConfig) -> Result<RenderReport> {
    let fs = super::labels::FittedSubject::load(&args.fit)?;
    let (subject, model, body, res, shaped) = (&fs.subject, &fs.model, &fs.body, &fs.res, &fs.shaped);
    let (markers, pts) = (&fs.markers, &fs.marker_pts);
    let nm = pts.len();
    // Before any frame is rendered: without ffmpeg the first video would
    // fail only after its rig's folder and labels were written.
    if (args.mp4 || args.two_view.is_some()) && !ffmpeg_runs(&args.ffmpeg) {
        return Err(Error::Invalid(format!(
            "MP4 output needs ffmpeg, and '{}' does not run; install it (apt-get install ffmpeg) \
             or use --outputs png",
            args.ffmpeg.display()
        )));
    }
    args.capture
        .check(args.config.fps)
        .map_err(|m| Error::Invalid(format!("capture effects: {m}")))?;
    let texture = args.texture.as_deref().map(Texture::load).transpose()?;
    let ctx = Context::new(&args.ctx)?;
    let skinner = Skinner::new(&ctx, body, SkinOptions::default())?;
    let subj = skinner.subject(&ctx, &subject.betas)?;
    let mesh = BodyMesh::painted(&ctx, body, texture.as_ref())?;
    let renderer = BodyRenderer::new(&ctx, args.config.width, args.config.height, args.msaa)?;
    let flow_renderer = if args.flow {
        Some(crate::render::flow::FlowRenderer::new(
            &ctx,
            args.config.width,
            args.config.height,
        )?)
    } else {
        None
    };
    // Masks at one sample per pixel, so no edge mixes two parts.
    let seg_renderer = if args.seg {
        Some(BodyRenderer::new(&ctx, args.config.width, args.config.height, 1)?)
    } else {
        None
    };
    if let Some(t) = &args.trial {
        if !subject.trials.iter().any(|x| &x.trial == t) {
            return Err(Error::Invalid(format!(
                "--trial {t}: {} has no such trial (it has {})",
                args.fit.join("fit.json").display(),
                subject
                    .trials
                    .iter()
                    .map(|x| x.trial.as_str())
                    .collect::<Vec<_>>()
                    .join(", ")
            )));
        }
    }
    if args.two_view.is_some() {
        let trials: Vec<&str> = subject.trials.iter().map(|t| t.trial.as_str()).collect();
        check_two_view_names(&two_view_subject(&args.fit), &trials)?;
    }
    let mut report = RenderReport::default();
    // Frame files are encoded and written beside the render.
    let writers = crate::render::writer::Writers::for_this_machine()?;
    let todo = subject
        .trials
        .iter()
        .filter(|t| args.trial.as_ref().is_none_or(|x| x == &t.trial))
        .count();
    let mut done = 0;
    for trial in &subject.trials {
        if args.trial.as_ref().is_some_and(|t| t != &trial.trial) {
            continue;
        }
        crate::progress::line(&format!(
            "[render {}/{todo}] {} set-up {}",
            done + 1,
            trial.trial,
            args.setup
        ));
        let tg = TrialGeometry::new(model, trial, res, shaped, &pts[..nm], &args.config)?;
        let mut r = rink::track(tg.x_range[0], tg.x_range[1], tg.lane);
        if args.features.contains(Features::ARENA) {
            r.append(&rink::arena(tg.x_range[0], tg.x_range[1], tg.lane));
        }
        let scene = SceneMesh::new(&ctx, &r.positions, &r.normals, &r.parts, &r.faces)?;
        let look = Look {
            appearance: Appearance::draw(args.seed, &trial.trial),
            features: args.features,
        };
        let mut appearance = serde_json::json!({
            "seed": args.seed,
            "look": args.features.names(),
            "skater": look.appearance.to_json(),
            "note": "paint only: geometry, labels, masks and depth are the same for every appearance",
        });
        if let Some(t) = &texture {
            // The body's own paint replaces the drawn suit, skin and hair.
            appearance["texture"] = t.to_json();
        }
        appearance["capture"] = args.capture.to_json(args.config.fps);
        let rigs = trial_rigs(&args.config, args.setup, tg.x_range, tg.lane, &tg.pelvis, &tg.corners)?;
        let n_rigs = rigs.len();
        for (ri, rig) in rigs.into_iter().enumerate() {
            crate::progress::fraction(done * n_rigs + ri, todo * n_rigs);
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
                .join(rig.folder());
            std::fs::create_dir_all(&dir).map_err(|e| Error::io(&dir, e))?;
            write_rig(
                &dir,
                &rig,
                &args.config,
                &tg.sk,
                &tg.times,
                &tg.qs,
                &tg.body_markers,
                markers,
                a,
                b,
                Some(&appearance),
            )?;
            report.videos += 1;
            let nf = b - a;
            let mut vis = Visibility::new(
                rig.cameras.len(),
                nf,
                [tg.sk.marker_names.len(), tg.sk.joint_names.len(), nm],
            );
            // The rink as each static camera sees it, drawn once and copied
            // under every frame; a tracking camera's changes every frame.
            let backgrounds = if rig.is_tracking() {
                Vec::new()
            } else {
                rig.cameras
                    .iter()
                    .map(|nc| renderer.background(&ctx, &scene, &nc.camera, look))
                    .collect::<Result<Vec<_>>>()?
            };
            // The two-view export: view 0 is the network's "front", view 1 its "side".
            let decimate = (args.config.fps / 60.0).round().max(1.0) as usize;
            let mut two_view = start_two_view(args, model, &trial.trial, &rig, &tg.qs, (a, b), decimate)?;
            let step = skinner.max_frames_per_batch().clamp(1, 64);
            let mut boxes = args.bbox.then(|| Boxes::new(rig.cameras.len(), nf));
            // The noise's stream: the trial, set-up and rig, then camera and frame.
            let rig_stream = [
                capture::stream_of(&trial.trial),
                args.setup as u64,
                capture::stream_of(&rig.folder()),
            ];
            let (cam_dirs, mut encoders) = camera_outputs(args, &rig, &dir)?;
            for c0 in (a..b).step_by(step) {
                let c1 = (c0 + step).min(b);
                // The flow of the batch's last frame needs the next one.
                let c1e = if args.flow { (c1 + 1).min(trial.poses.len()) } else { c1 };
                let params = PoseParams {
                    betas: subject.betas.clone(),
                    poses: trial.poses[c0..c1e].to_vec(),
                    transl: trial.transl[c0..c1e].to_vec(),
                };
                let t0 = std::time::Instant::now();
                let posed = skinner.pose(&ctx, &subj, &params, false)?;
                report.render_seconds += t0.elapsed().as_secs_f64();
                // The skinned vertices: the boxes, and each frame's extent
                // (what a frame over the background redraws).
                let t = std::time::Instant::now();
                let verts = posed.read_verts(&ctx, body.num_verts)?;
                let frame_verts = |f: usize| &verts[(f - c0) * body.num_verts * 3..(f - c0 + 1) * body.num_verts * 3];
                report.render_seconds += t.elapsed().as_secs_f64();
                if let Some(bb) = &mut boxes {
                    let t = std::time::Instant::now();
                    for f in c0..c1 {
                        for ci in 0..rig.cameras.len() {
                            bb.record(ci, f - a, rig.camera(ci, f), frame_verts(f));
                        }
                    }
                    report.write_seconds += t.elapsed().as_secs_f64();
                }
                // Frame by frame, every camera in turn, so that each camera's
                // encoder always has work while the next frames render.
                for f in c0..c1 {
                    // Every camera of the rig at this frame, one shadow map.
                    let t1 = std::time::Instant::now();
                    // A blurred frame's instants move the body beyond this
                    // instant's extent: they keep the markers' box.
                    let shadow = ShadowBox::around(&tg.corners[f]).map(|b| {
                        if args.capture.blurs() {
                            b
                        } else {
                            b.fitted(frame_verts(f))
                        }
                    });
                    let cams: Vec<_> = (0..rig.cameras.len()).map(|ci| rig.camera(ci, f)).collect();
                    let draw = |posed: &crate::body::lbs_gpu::PosedBatch, k: usize, cams: &[&Camera]| {
                        let views: Vec<_> = cams
                            .iter()
                            .enumerate()
                            .map(|(ci, &c)| match backgrounds.get(ci) {
                                Some(bg) => (Under::Background(bg), c),
                                None => (Under::Scene(&scene), c),
                            })
                            .collect();
                        renderer.render_rig_frame(&ctx, &views, &mesh, posed, k, look, shadow, true)
                    };
                    let frames = if args.capture.blurs() {
                        // The exposure's instants, skinned as one batch and
                        // drawn one by one; the middle one gives the depth.
                        let offsets = args.capture.sample_offsets(args.config.fps);
                        let (poses, transl): (Vec<_>, Vec<_>) = offsets
                            .iter()
                            .map(|o| capture::pose_at(&trial.poses, &trial.transl, f as f64 + o))
                            .unzip();
                        let params = PoseParams {
                            betas: subject.betas.clone(),
                            poses,
                            transl,
                        };
                        let sampled = skinner.pose(&ctx, &subj, &params, false)?;
                        let mut exposures: Vec<_> = cams
                            .iter()
                            .map(|_| capture::Exposure::new((args.config.width * args.config.height) as usize))
                            .collect();
                        let mut depths = Vec::new();
                        for (k, o) in offsets.iter().enumerate() {
                            let at: Vec<Camera> = (0..cams.len())
                                .map(|ci| capture::camera_at(&rig, ci, f as f64 + o, tg.times.len()))
                                .collect();
                            let refs: Vec<&Camera> = at.iter().collect();
                            for (ci, (rgba, depth)) in draw(&sampled, k, &refs)?.into_iter().enumerate() {
                                exposures[ci].add(&rgba);
                                if *o == 0.0 {
                                    depths.push(depth);
                                }
                            }
                        }
                        exposures
                            .into_iter()
                            .zip(depths)
                            .map(|(e, d)| (Developing::Linear(e.mean()), d))
                            .collect::<Vec<_>>()
                    } else {
                        draw(&posed, f - c0, &cams)?
                            .into_iter()
                            .map(|(c, d)| (Developing::Srgb(c), d))
                            .collect()
                    };
                    // Vignetting and noise, each camera's frame its own noise.
                    let frames: Vec<(Vec<u8>, Vec<f32>)> = frames
                        .into_iter()
                        .enumerate()
                        .map(|(ci, (img, depth))| {
                            let stream = [rig_stream[0], rig_stream[1], rig_stream[2], ci as u64, f as u64];
                            let rgba = match img {
                                Developing::Srgb(c) if !args.capture.develops() => c,
                                Developing::Srgb(c) => capture::develop(
                                    &mut capture::to_linear(&c),
                                    cams[ci],
                                    &args.capture,
                                    args.seed,
                                    &stream,
                                ),
                                Developing::Linear(mut l) => {
                                    capture::develop(&mut l, cams[ci], &args.capture, args.seed, &stream)
                                }
                            };
                            (rgba, depth)
                        })
                        .collect();
                    report.render_seconds += t1.elapsed().as_secs_f64();
                    for (ci, (rgba, depth)) in frames.into_iter().enumerate() {
                        let cam_dir = &cam_dirs[ci];
                        let t2 = std::time::Instant::now();
                        let cam = cams[ci];
                        let points = [&tg.sk.markers[f][..], &tg.sk.centres[f], &tg.body_markers[f]];
                        vis.record(ci * nf + (f - a), cam, &depth, points);
                        if !two_view.is_empty() && (f - a) % decimate == 0 {
                            two_view[ci].frame(&rgba)?;
                        }
                        if args.mp4 {
                            encoders[ci].frame(&rgba)?;
                        }
                        if args.png {
                            let path = cam_dir.join(format!("{f:05}.png"));
                            let (w, h) = (args.config.width, args.config.height);
                            writers.submit(move || crate::render::still::write_png(&path, w, h, &rgba))?;
                        }
                        let depth = std::sync::Arc::new(depth);
                        if args.depth {
                            let (path, cam, depth) =
                                (cam_dir.join(format!("{f:05}_depth.exr")), cam.clone(), depth.clone());
                            writers.submit(move || write_depth_exr(&path, &cam, &depth))?;
                        }
                        if args.depth16 {
                            let (path, cam, depth) =
                                (cam_dir.join(format!("{f:05}_depth16.png")), cam.clone(), depth.clone());
                            writers.submit(move || write_depth16(&path, &cam, &depth))?;
                        }
                        if let (Some(fr), true) = (&flow_renderer, f + 1 < c1e) {
                            let flow = fr.render(
                                &ctx,
                                Some(&scene),
                                &mesh,
                                (&posed, f - c0),
                                (&posed, f + 1 - c0),
                                cam,
                                rig.camera(ci, f + 1),
                            )?;
                            let paths = (
                                cam_dir.join(format!("{f:05}_flow.exr")),
                                cam_dir.join(format!("{f:05}_flowocc.png")),
                            );
                            writers.submit(move || crate::render::flow::write_flow(&paths.0, &paths.1, &flow))?;
                        }
                        if let Some(sr) = &seg_renderer {
                            let parts = sr.render_parts(&ctx, Some(&scene), &mesh, &posed, f - c0, cam)?;
                            let (path, cam) = (cam_dir.join(format!("{f:05}_seg.png")), cam.clone());
                            writers.submit(move || write_mask(&path, &cam, &parts))?;
                        }
                        report.write_seconds += t2.elapsed().as_secs_f64();
                        report.images += 1;
                    }
                }
            }
            for e in encoders.into_iter().chain(two_view) {
                e.finish()?;
            }
            vis.write(&dir.join("visibility.npz"))?;
            if let Some(bb) = boxes {
                bb.write(&dir.join("bboxes.npz"))?;
            }
        }
        done += 1;
    }
    // The files still queued: writing the render no longer overlaps.
    let t = std::time::Instant::now();
    writers.finish()?;
    report.write_seconds += t.elapsed().as_secs_f64();
    if ctx.validation_errors() > 0 {
        return Err(Error::Gpu(format!(
            "the Vulkan validation layer reported {} errors while rendering",
            ctx.validation_errors()
        )));
    }
    // A selection that matched nothing is a mistake to report, not an empty
    // success (a set-up's rigs and spans are listed by `odah cameras`).
    if report.videos == 0 && (args.rig.is_some() || args.frames.is_some()) {
        return Err(Error::Invalid(format!(
            "no rig of set-up {} sees the skater{}{}; `odah cameras` lists the rigs and their frame spans",
            args.setup,
            args.rig.map_or(String::new(), |r| format!(" with --rig {r}")),
            args.frames
                .map_or(String::new(), |(a, b)| format!(" in --frames {a}..{b}"))
        )));
    }
    Ok(report)
}

/// A frame's colour on its way out: as rendered (sRGB), or the linear mean
/// of an exposure's samples.
enum Developing {
    Srgb(Vec<u8>),
    Linear(Vec<f32>),
}

/// The dataset folder the two-view network's scripts read (they fix the
/// dataset's name: `<data_dir>/ODAH/video/*/*_front.mp4`).
pub const TWO_VIEW_DATASET: &str = "ODAH";

/// The two-view export's subject: the fit folder's name.
pub fn two_view_subject(fit: &Path) -> String {
    fit.file_name()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "subject".into())
}

/// A clip's action in the two-view export: `<trial>-setup<S>-<rig folder>`
/// (`rigKK`, `trackKK`) with the trial's `_` as `-`. The network's scripts
/// take the action as a video's name up to its first `_`, so the action may
/// hold none: with one, every clip of a trial would be read as the same
/// action and all but the first skipped.
pub fn two_view_action(trial: &str, setup: u8, rig_folder: &str) -> String {
    format!("{}-setup{setup}-{rig_folder}", trial.replace('_', "-"))
}

/// Why a subject's or trial's name cannot go into the two-view export, if
/// it cannot: the scripts find the second view by replacing `view0` in the
/// whole path and list the videos with a glob.
pub fn two_view_name_problem(name: &str) -> Option<String> {
    if name.contains("view0") || name.contains("view1") {
        Some(format!(
            "'{name}' contains view0/view1, which the two-view scripts replace in the whole path"
        ))
    } else if name.contains(['*', '?', '[', ']']) {
        Some(format!(
            "'{name}' contains a glob character (* ? [ ]), which the two-view scripts' glob would expand"
        ))
    } else {
        None
    }
}

/// Refuses names the two-view export cannot carry, and trials whose
/// actions would be the same (`T01_fast` and `T01-fast`).
fn check_two_view_names(subject: &str, trials: &[&str]) -> Result<()> {
    for n in std::iter::once(subject).chain(trials.iter().copied()) {
        if let Some(why) = two_view_name_problem(n) {
            return Err(Error::Invalid(format!("--two-view: {why}; rename it")));
        }
    }
    for (i, a) in trials.iter().enumerate() {
        if let Some(b) = trials[..i].iter().find(|b| b.replace('_', "-") == a.replace('_', "-")) {
            return Err(Error::Invalid(format!(
                "--two-view: trials '{b}' and '{a}' would share the action '{}' (the export writes `_` \
                 as `-`); rename one",
                a.replace('_', "-")
            )));
        }
    }
    Ok(())
}

/// The two-view network's export of a two-camera rig (Lin et al. 2024):
/// its 60 fps videos' encoders, view 0 the network's "front" and view 1 its
/// "side", the rig's `<subject>_<action>_camera_info.npy` and the clip's
/// truth as the network's evaluation reads it. Nothing without
/// `--two-view`, or for a rig of more than two cameras.
fn start_two_view(
    args: &RenderConfig,
    model: &crate::skeleton::model::Model,
    trial: &str,
    rig: &crate::render::camera_setups::Rig,
    qs: &[Vec<f64>],
    (a, b): (usize, usize),
    decimate: usize,
) -> Result<Vec<Mp4>> {
    let (Some(root), 2) = (&args.two_view, rig.cameras.len()) else {
        return Ok(Vec::new());
    };
    let mut two_view = Vec::new();

    let subject_name = two_view_subject(&args.fit);
    let action = two_view_action(trial, args.setup, &rig.folder());
    let root = root.join(TWO_VIEW_DATASET);
    let vdir = root.join("video").join(&subject_name);
    std::fs::create_dir_all(&vdir).map_err(|e| Error::io(&vdir, e))?;
    let cfg60 = CameraConfig {
        fps: args.config.fps / decimate as f64,
        ..args.config.clone()
    };
    let mut items = Vec::new();
    let k_of = |c: &crate::render::Camera| [c.fx, 0.0, c.cx, 0.0, c.fy, c.cy, 0.0, 0.0, 1.0];
    let rt_of = |c: &crate::render::Camera| -> Vec<f64> {
        (0..3).flat_map(|i| [c.r[i][0], c.r[i][1], c.r[i][2], c.t[i]]).collect()
    };
    // The clip's frames at 60 fps, as the videos hold them.
    let frames: Vec<usize> = (a..b).step_by(decimate).collect();
    for (ci, view) in ["front", "side"].iter().enumerate() {
        two_view.push(Mp4::start(
            &args.ffmpeg,
            &vdir.join(format!("{action}_{view}.mp4")),
            &cfg60,
            args.capture.crf,
        )?);
        if rig.is_tracking() {
            // The scripts read one camera per clip; a tracking clip's are
            // per video frame, under their own keys, so that the published
            // scripts stop at the missing key instead of projecting every
            // frame through the first frame's camera.
            let n = frames.len();
            let k: Vec<f64> = frames.iter().flat_map(|&f| k_of(rig.camera(ci, f))).collect();
            let rt: Vec<f64> = frames.iter().flat_map(|&f| rt_of(rig.camera(ci, f))).collect();
            items.push((
                format!("{view}_camera_matrix_per_frame"),
                Array::new(vec![n, 3, 3], k, DType::F64),
            ));
            items.push((
                format!("{view}_camera_rot_trans_per_frame"),
                Array::new(vec![n, 3, 4], rt, DType::F64),
            ));
        } else {
            let c = rig.camera(ci, a);
            items.push((
                format!("{view}_camera_matrix"),
                Array::new(vec![3, 3], k_of(c).to_vec(), DType::F64),
            ));
            items.push((
                format!("{view}_camera_rot_trans"),
                Array::new(vec![3, 4], rt_of(c), DType::F64),
            ));
        }
    }
    if rig.is_tracking() {
        items.push((
            "frames".to_string(),
            Array::new(
                vec![frames.len()],
                frames.iter().map(|&f| f as f64).collect(),
                DType::I32,
            ),
        ));
    }
    let refs: Vec<(&str, &Array)> = items.iter().map(|(n, a)| (n.as_str(), a)).collect();
    // Beside the videos: the scripts load it from the video's folder.
    crate::formats::pickle::write_npy_dict(&vdir.join(format!("{subject_name}_{action}_camera_info.npy")), &refs)?;
    // The clip's ground truth as the network's evaluation reads it
    // (ik_groundtruth_sync_final/<subject>/ik_<action>_radians.mot):
    // the stage-1 angles at the videos' frames, radians, time from
    // the clip's first frame at 60 fps.
    let gdir = root.join("ik_groundtruth_sync_final").join(&subject_name);
    std::fs::create_dir_all(&gdir).map_err(|e| Error::io(&gdir, e))?;
    let labels: Vec<String> = std::iter::once("time".to_string())
        .chain(model.coordinates.iter().map(|c| c.name.clone()))
        .collect();
    let mut st = crate::formats::mot::Storage::new(&format!("ik_{action}_radians"), labels, false);
    for (k, f) in (a..b).step_by(decimate).enumerate() {
        let row: Vec<f64> = std::iter::once(k as f64 / cfg60.fps)
            .chain(qs[f].iter().copied())
            .collect();
        st.push_row(&row)?;
    }
    crate::formats::mot::write_mot(&st, &gdir.join(format!("ik_{action}_radians.mot")))?;
    Ok(two_view)
}

/// Each camera's folder in a rig's, and with MP4 output its encoder.
fn camera_outputs(
    args: &RenderConfig,
    rig: &crate::render::camera_setups::Rig,
    dir: &Path,
) -> Result<(Vec<PathBuf>, Vec<Mp4>)> {
    let mut cam_dirs = Vec::with_capacity(rig.cameras.len());
    let mut encoders = Vec::new();
    // A camera's folder holds its per-frame files; an MP4-only render has none.
    let per_frame = args.png || args.depth || args.depth16 || args.seg || args.flow;
    for nc in &rig.cameras {
        let cam_dir = dir.join(&nc.name);
        if per_frame {
            std::fs::create_dir_all(&cam_dir).map_err(|e| Error::io(&cam_dir, e))?;
        }
        if args.mp4 {
            encoders.push(Mp4::start(
                &args.ffmpeg,
                &dir.join(format!("{}.mp4", nc.name)),
                &args.config,
                args.capture.crf,
            )?);
        }
        cam_dirs.push(cam_dir);
    }
    Ok((cam_dirs, encoders))
}

/// Which labels each camera of a rig sees in each frame, from its depth
/// buffer: the OpenSim markers, the joint centres and the body's virtual
/// markers, each with its own depth tolerance; written as `visibility.npz`.
struct Visibility {
    /// Cameras and frames.
    shape: [usize; 2],
    /// Points per kind: OpenSim markers, joint centres, body markers.
    counts: [usize; 3],
    /// Per kind, `[camera][frame][point]`, 1 where visible.
    seen: [Vec<f64>; 3],
}

impl Visibility {
    fn new(cameras: usize, frames: usize, counts: [usize; 3]) -> Visibility {
        Visibility {
            shape: [cameras, frames],
            counts,
            seen: counts.map(|n| vec![0.0; cameras * frames * n]),
        }
    }

    /// Row `camera * frames + frame`: the three kinds of point of that frame.
    fn record(&mut self, row: usize, cam: &crate::render::Camera, depth: &[f32], points: [&[glam::DVec3]; 3]) {
        let tolerances = [VISIBLE_MARKER_M, VISIBLE_JOINT_M, VISIBLE_BODY_M];
        for (kind, pts) in points.iter().enumerate() {
            let n = self.counts[kind];
            for (k, p) in pts.iter().enumerate() {
                self.seen[kind][row * n + k] = visible(cam, depth, *p, tolerances[kind]) as u8 as f64;
            }
        }
    }

    fn write(self, path: &Path) -> Result<()> {
        use crate::formats::npy::{write_npz, Array, DType};
        let [nc, nf] = self.shape;
        let names = [
            "opensim_markers_visible",
            "opensim_joints_visible",
            "body_markers_visible",
        ];
        let arrays: Vec<Array> = self
            .seen
            .into_iter()
            .zip(self.counts)
            .map(|(v, n)| Array::new(vec![nc, nf, n], v, DType::U8))
            .collect();
        let list: Vec<(&str, &Array)> = names.iter().copied().zip(&arrays).collect();
        write_npz(path, &list)
    }
}

/// Each camera's box around the whole skater per frame: the extremes of
/// every skinned vertex's projection (px, not clipped to the image), NaN
/// where a vertex is behind the camera; written as `bboxes.npz`.
struct Boxes {
    frames: usize,
    /// `[camera][frame]` x0, y0, x1, y1.
    boxes: Vec<[f64; 4]>,
}

impl Boxes {
    fn new(cameras: usize, frames: usize) -> Boxes {
        Boxes {
            frames,
            boxes: vec![[f64::NAN; 4]; cameras * frames],
        }
    }

    fn record(&mut self, ci: usize, row: usize, cam: &crate::render::Camera, verts: &[f32]) {
        self.boxes[ci * self.frames + row] = skater_box(cam, verts);
    }

    fn write(self, path: &Path) -> Result<()> {
        use crate::formats::npy::{write_npz, Array, DType};
        let nc = self.boxes.len() / self.frames.max(1);
        let data: Vec<f64> = self.boxes.iter().flatten().copied().collect();
        let a = Array::new(vec![nc, self.frames, 4], data, DType::F32);
        write_npz(path, &[("body_bbox", &a)])
    }
}

/// The box (x0, y0, x1, y1, px, not clipped to the image) around every
/// vertex of `verts` ([V * 3] world positions) as `cam` sees it; NaN where a
/// vertex is behind the camera.
pub fn skater_box(cam: &crate::render::Camera, verts: &[f32]) -> [f64; 4] {
    let mut b = [f64::INFINITY, f64::INFINITY, f64::NEG_INFINITY, f64::NEG_INFINITY];
    for v in verts.chunks_exact(3) {
        let p = glam::DVec3::new(v[0] as f64, v[1] as f64, v[2] as f64);
        let Some((x, y, _)) = cam.project(p) else {
            return [f64::NAN; 4];
        };
        b = [b[0].min(x), b[1].min(y), b[2].max(x), b[3].max(y)];
    }
    b
}

/// Depth along the optical axis in millimetres as a 16-bit grey PNG: 0
/// where nothing was drawn or the surface lies beyond 65.535 m (the far
/// end of the hall), else the nearest millimetre.
pub fn write_depth16(path: &Path, cam: &crate::render::Camera, depth: &[f32]) -> Result<()> {
    use image::ImageEncoder;
    // The EXR's own metres (f32), so both files agree to the rounding.
    let near = crate::render::body_pass::NEAR as f32;
    let mm: Vec<u8> = depth
        .iter()
        .flat_map(|&d| {
            let z = if d > 0.0 { (near / d) as f64 * 1000.0 } else { 0.0 };
            let v = if z.is_finite() && z > 0.0 && z < 65535.5 {
                z.round() as u16
            } else {
                0
            };
            // The encoder takes native-endian samples and writes PNG's
            // big-endian ones.
            v.to_ne_bytes()
        })
        .collect();
    crate::formats::atomic_write(path, |w| {
        image::codecs::png::PngEncoder::new(w)
            .write_image(&mm, cam.width, cam.height, image::ExtendedColorType::L16)
            .map_err(|e| std::io::Error::other(e.to_string()))
    })
}

/// Whether ffmpeg is on the PATH.
pub fn ffmpeg_available() -> bool {
    ffmpeg_runs(Path::new("ffmpeg"))
}

/// Whether `program -version` runs and succeeds (stdin closed, so a stand-in
/// that reads frames cannot wait on it).
pub fn ffmpeg_runs(program: &Path) -> bool {
    std::process::Command::new(program)
        .arg("-version")
        .stdin(std::process::Stdio::null())
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .status()
        .is_ok_and(|s| s.success())
}

/// One camera's video: raw RGB frames piped to ffmpeg (H.264, yuv420p,
/// the configured CRF (18 by default), one thread so the bytes repeat), written to a temporary name and
/// renamed when ffmpeg finished cleanly.
///
/// A thread of its own converts and writes the frames, behind a short queue,
/// so that rendering never waits on one encoder while another is idle: with
/// every camera of a rig encoding at once, a rig's views cost about one
/// encoder's time, not the sum of them. That matters where the raster is
/// faster than one x264 thread at 1080p, as on a GPU. Each encoder still gets
/// its frames in order, so the bytes are the same.
pub(crate) struct Mp4 {
    queue: Option<std::sync::mpsc::SyncSender<Vec<u8>>>,
    writer: Option<std::thread::JoinHandle<std::io::Result<()>>>,
    child: std::process::Child,
    tmp: PathBuf,
    path: PathBuf,
    /// Set once the video is renamed into place; until then Drop cleans up.
    done: bool,
}

/// Frames waiting per encoder (RGBA; 8.3 MB each at 1920×1080).
const ENCODE_QUEUE: usize = 4;

impl Mp4 {
    pub(crate) fn start(ffmpeg: &Path, path: &Path, cfg: &CameraConfig, crf: u32) -> Result<Mp4> {
        use std::io::Write;
        let tmp = path.with_extension("mp4.part");
        let mut child = std::process::Command::new(ffmpeg)
            .args(["-loglevel", "error", "-y", "-f", "rawvideo", "-pix_fmt", "rgb24", "-s"])
            .arg(format!("{}x{}", cfg.width, cfg.height))
            .arg("-r")
            .arg(format!("{}", cfg.fps))
            .args(["-i", "-", "-c:v", "libx264", "-preset", "veryfast", "-crf"])
            .arg(crf.to_string())
            .args(["-pix_fmt", "yuv420p"])
            .args(["-threads", "1", "-bitexact", "-map_metadata", "-1", "-f", "mp4"])
            .arg(&tmp)
            .stdin(std::process::Stdio::piped())
            .stdout(std::process::Stdio::null())
            .spawn()
            .map_err(|e| Error::Invalid(format!("could not start ffmpeg ({e}); install it or use --outputs png")))?;
        let Some(mut stdin) = child.stdin.take() else {
            stop(&mut child);
            return Err(Error::Invalid("ffmpeg started without an input pipe".into()));
        };
        let (queue, frames) = std::sync::mpsc::sync_channel::<Vec<u8>>(ENCODE_QUEUE);
        let writer = std::thread::Builder::new().name("mp4-writer".into()).spawn(move || {
            let mut rgb = Vec::new();
            for rgba in frames {
                rgb.clear();
                rgb.extend(rgba.chunks_exact(4).flat_map(|p| [p[0], p[1], p[2]]));
                stdin.write_all(&rgb)?;
            }
            // Dropping stdin here ends ffmpeg's input.
            Ok(())
        });
        let writer = match writer {
            Ok(w) => w,
            Err(e) => {
                stop(&mut child);
                return Err(Error::Invalid(format!("could not start a frame writer thread: {e}")));
            }
        };
        Ok(Mp4 {
            queue: Some(queue),
            writer: Some(writer),
            child,
            tmp,
            path: path.to_path_buf(),
            done: false,
        })
    }

    pub(crate) fn frame(&mut self, rgba: &[u8]) -> Result<()> {
        let sent = self.queue.as_ref().is_some_and(|q| q.send(rgba.to_vec()).is_ok());
        if sent {
            return Ok(());
        }
        // The writer ended early: ffmpeg stopped reading.
        let why = self.join_writer().err().unwrap_or_else(|| "its input closed".into());
        Err(Error::Invalid(format!(
            "ffmpeg stopped reading frames for {}: {why}",
            self.path.display()
        )))
    }

    /// Ends the queue and waits for the writer; its error, if it had one.
    fn join_writer(&mut self) -> std::result::Result<(), String> {
        drop(self.queue.take());
        match self.writer.take().map(|w| w.join()) {
            Some(Ok(Err(e))) => Err(e.to_string()),
            Some(Err(_)) => Err("the frame writer panicked".into()),
            _ => Ok(()),
        }
    }

    /// Every early return leaves the clean-up to Drop.
    pub(crate) fn finish(mut self) -> Result<()> {
        let written = self.join_writer();
        let status = self.child.wait().map_err(|e| Error::io(&self.tmp, e))?;
        let failure = match (written, status.success()) {
            (Err(e), _) => Some(e),
            (Ok(()), false) => Some(format!("exit {status}")),
            (Ok(()), true) => None,
        };
        if let Some(e) = failure {
            return Err(Error::Invalid(format!(
                "ffmpeg failed ({e}) writing {}",
                self.path.display()
            )));
        }
        std::fs::rename(&self.tmp, &self.path).map_err(|e| Error::io(&self.path, e))?;
        self.done = true;
        Ok(())
    }
}

impl Drop for Mp4 {
    /// A video abandoned half-way (an error here or elsewhere) leaves no file
    /// behind and no ffmpeg running.
    fn drop(&mut self) {
        if !self.done {
            let _ = self.child.kill();
            let _ = self.join_writer();
            let _ = self.child.wait();
            std::fs::remove_file(&self.tmp).ok();
        }
    }
}

/// Kills and reaps an ffmpeg that will get no frames.
fn stop(child: &mut std::process::Child) {
    let _ = child.kill();
    let _ = child.wait();
}

/// A part mask as an 8-bit grey PNG (values 0–7), atomically.
pub fn write_mask(path: &Path, cam: &crate::render::Camera, parts: &[u8]) -> Result<()> {
    use image::ImageEncoder;
    crate::formats::atomic_write(path, |w| {
        image::codecs::png::PngEncoder::new(w)
            .write_image(parts, cam.width, cam.height, image::ExtendedColorType::L8)
            .map_err(|e| std::io::Error::other(e.to_string()))
    })
}

/// Depth in metres (z along the optical axis) from reversed-Z values, as a
/// one-channel float EXR, ZIP-compressed (lossless; a thirtieth of the raw
/// floats, at the same writing time); +∞ where nothing was drawn. The channel is "Y"
/// (luminance), which ffmpeg and most EXR readers take for a grey image and
/// decode (they refuse a lone "Z"). Written to a
/// temporary name and renamed, like every output.
pub fn write_depth_exr(path: &Path, cam: &crate::render::Camera, depth: &[f32]) -> Result<()> {
    use exr::prelude::*;
    let (w, h) = (cam.width as usize, cam.height as usize);
    let near = crate::render::body_pass::NEAR as f32;
    let z: Vec<f32> = depth
        .iter()
        .map(|&d| if d > 0.0 { near / d } else { f32::INFINITY })
        .collect();
    let pixels = SpecificChannels::build()
        .with_channel("Y")
        .with_pixel_fn(|p: Vec2<usize>| (z[p.y() * w + p.x()],));
    let image = Image::from_encoded_channels((w, h), Encoding::SMALL_LOSSLESS, pixels);
    // One thread: the parallel writer stores the blocks in the order they
    // finish compressing, so the same depth gave different bytes.
    crate::formats::atomic_write(path, |out| {
        image
            .write()
            .non_parallel()
            .to_buffered(out)
            .map_err(|e| std::io::Error::other(e.to_string()))
    })
}

/// How far behind the rendered surface a label may lie and still count as
/// seen (m): OpenSim markers sit up to about a centimetre off the skin plus
/// the fit's error, the body's own markers on it; joint centres are inside
/// the flesh, so a joint is "seen" when the surface in front of it is its
/// own limb's, within a limb's radius.
pub const VISIBLE_MARKER_M: f64 = 0.03;
/// For the body's virtual markers (on the surface).
pub const VISIBLE_BODY_M: f64 = 0.02;
/// For joint centres.
pub const VISIBLE_JOINT_M: f64 = 0.15;

/// Whether world point `p` is in the image and not behind the rendered
/// surface by more than `tol` (depth is reversed Z, `near / z`, 0 = empty).
pub fn visible(cam: &crate::render::Camera, depth: &[f32], p: glam::DVec3, tol: f64) -> bool {
    let Some((u, v, z)) = cam.project(p) else { return false };
    if u < 0.0 || v < 0.0 || u >= cam.width as f64 || v >= cam.height as f64 {
        return false;
    }
    let d = depth[v as usize * cam.width as usize + u as usize] as f64;
    if d <= 0.0 {
        return true;
    }
    let surface = crate::render::body_pass::NEAR / d;
    z <= surface + tol
}
