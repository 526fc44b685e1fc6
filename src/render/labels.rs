//! `odah cameras`: the method's camera set-ups placed along each fitted
//! trial's path, their calibration files, the per-frame 2D labels of every
//! OpenSim marker and joint centre and of the body's virtual markers, and
//! the method's eq. 4 (mean marker pixel error) per set-up and arm condition,
//! laid out like its Table 1.
//!
//! Visibility here is "inside the image"; occlusion needs the depth buffer
//! of the render pass.

use crate::body::lbs::Shaped;
use crate::fit::layout::{Layout, Resolved};
use crate::fit::output::SubjectOutput;
use crate::fit::points::{joint_frames, posed_points};
use crate::fit::SkeletonFrames;
use crate::formats::atomic_write;
use crate::formats::npy::{write_npz, Array, DType};
use crate::formats::{mot, osim};
use crate::render::camera_setups::{
    bounds_corners, pose2sim_toml, trial_rigs, visible_span, CameraConfig, Rig, SETUP_NAMES,
};
use crate::{Error, Result};
use glam::DVec3;
use std::io::Write;
use std::path::{Path, PathBuf};

/// Arguments of `odah cameras`.
#[derive(Debug, Clone)]
pub struct CamerasConfig {
    /// An `odah fit` output folder.
    pub fit: PathBuf,
    /// Set-ups to place (1–4).
    pub setups: Vec<u8>,
    /// Camera configuration (JSON; defaults: the method's).
    pub config: CameraConfig,
    /// Output folder.
    pub out: PathBuf,
}

/// Eq. 4 sums for one (set-up, condition) cell.
#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct PixelError {
    /// Σ‖x̂ − x‖ over markers, frames and views (px).
    pub sum_px: f64,
    /// Points counted.
    pub count: usize,
    /// Videos (rigs with a visible span).
    pub videos: usize,
}

impl PixelError {
    /// The mean (px); NaN when nothing was counted.
    pub fn mean(&self) -> f64 {
        self.sum_px / self.count as f64
    }
}

/// The method's three arm conditions, from a trial's name.
pub fn arm_condition(trial: &str) -> &'static str {
    if trial.contains("both") {
        "both-arm movement"
    } else if trial.contains("one") {
        "one arm movement"
    } else if trial.contains("locked") || trial.contains("no_arm") {
        "no arm movement"
    } else {
        "other"
    }
}

/// What one run placed and measured.
#[derive(Debug, Clone, serde::Serialize)]
pub struct CamerasReport {
    /// (set-up, condition, eq. 4 sums).
    pub cells: Vec<(u8, String, PixelError)>,
    /// Videos written per set-up.
    pub videos: Vec<(u8, usize)>,
    /// Each video's length in trial frames, per set-up.
    pub clip_frames: Vec<(u8, Vec<usize>)>,
}

/// One fitted trial as the cameras need it.
pub struct TrialGeometry {
    /// The skeleton per frame.
    pub sk: SkeletonFrames,
    /// Frame times.
    pub times: Vec<f64>,
    /// Coordinates per frame.
    pub qs: Vec<Vec<f64>>,
    /// The body's virtual markers per frame (layout order).
    pub body_markers: Vec<Vec<DVec3>>,
    /// The skater's bounds per frame (8 corners).
    pub corners: Vec<Vec<DVec3>>,
    /// The pelvis per frame: what tracking cameras follow.
    pub pelvis: Vec<DVec3>,
    /// Mean pelvis z: the lane.
    pub lane: f64,
    /// Pelvis x from first to last.
    pub x_range: [f64; 2],
}

impl TrialGeometry {
    /// Skeleton, body markers and bounds of one fitted trial.
    pub fn new(
        model: &crate::skeleton::model::Model,
        trial: &crate::fit::output::TrialOutput,
        res: &Resolved,
        shaped: &Shaped,
        marker_pts: &[Vec<crate::fit::points::Influence>],
        cfg: &CameraConfig,
    ) -> Result<TrialGeometry> {
        let st = mot::read_mot(Path::new(&trial.motion))?;
        let (times, qs) = crate::kinematics::forward::motion_to_coordinates(model, &st)
            .map_err(|e| Error::format(&trial.motion, e.to_string()))?;
        if qs.len() != trial.poses.len() {
            return Err(Error::format(
                &trial.motion,
                format!("{} frames, but the fit has {}", qs.len(), trial.poses.len()),
            ));
        }
        let sk = SkeletonFrames::new(model, &qs)?;
        let body_markers: Vec<Vec<DVec3>> = trial
            .poses
            .iter()
            .zip(&trial.transl)
            .map(|(p, t)| {
                let theta: Vec<DVec3> = p.iter().map(|a| DVec3::from(*a)).collect();
                let fr = joint_frames(&res.tree, &shaped.joints, &theta);
                posed_points(&res.tree, &fr, marker_pts, DVec3::from(*t), None).0
            })
            .collect();
        let pelvis = sk
            .body_names
            .iter()
            .position(|n| n == "pelvis")
            .ok_or_else(|| Error::Invalid("the OpenSim model has no body 'pelvis'".into()))?;
        let pelvis_at: Vec<DVec3> = sk.bodies.iter().map(|b| DVec3::from(b[pelvis].p)).collect();
        let px: Vec<f64> = pelvis_at.iter().map(|p| p.x).collect();
        let lane = sk.bodies.iter().map(|b| b[pelvis].p[2]).sum::<f64>() / sk.len().max(1) as f64;
        let x_range = [
            px.iter().cloned().fold(f64::INFINITY, f64::min),
            px.iter().cloned().fold(f64::NEG_INFINITY, f64::max),
        ];
        let corners: Vec<Vec<DVec3>> = (0..sk.len())
            .map(|f| {
                let all: Vec<DVec3> = sk.markers[f].iter().chain(&sk.centres[f]).copied().collect();
                bounds_corners(&all, cfg.margin_m)
            })
            .collect();
        Ok(TrialGeometry {
            sk,
            times,
            qs,
            body_markers,
            corners,
            pelvis: pelvis_at,
            lane,
            x_range,
        })
    }
}

/// An `odah fit` folder loaded back: the subject's fit, its OpenSim model
/// and body, and the body's marker points.
pub struct FittedSubject {
    /// fit.json.
    pub subject: SubjectOutput,
    /// The scaled OpenSim model it was fitted to.
    pub model: crate::skeleton::model::Model,
    /// The body model.
    pub body: crate::body::BodyModel,
    /// layout.json, resolved against the body.
    pub res: Resolved,
    /// The subject's shaped rest body.
    pub shaped: Shaped,
    /// Residual points of the markers (layout order).
    pub marker_pts: Vec<Vec<crate::fit::points::Influence>>,
    /// The layout's markers as the labels use them.
    pub markers: BodyMarkers,
}

/// The layout's markers as the labels use them.
#[derive(Debug, Clone)]
pub struct BodyMarkers {
    /// The OpenSim marker index of each layout marker.
    pub osim: Vec<usize>,
    /// Whether it is a skin marker (weight above 0): eq. 4, like eq. 3,
    /// counts only those.
    pub skin: Vec<bool>,
}

impl FittedSubject {
    /// Loads `dir` (fit.json, layout.json) and what they name.
    pub fn load(dir: &Path) -> Result<FittedSubject> {
        let fit_json = dir.join("fit.json");
        let text = std::fs::read_to_string(&fit_json).map_err(|e| Error::io(&fit_json, e))?;
        let mut subject: SubjectOutput = serde_json::from_str(&text)
            .map_err(|e| Error::format(&fit_json, format!("not an odah fit output: {e}")))?;
        // fit.json names its model, body and motions relative to its folder.
        let named = |p: &str| crate::formats::resolve_from(dir, p).display().to_string();
        subject.model = named(&subject.model);
        if subject.body != "default" {
            subject.body = named(&subject.body);
        }
        for t in &mut subject.trials {
            t.motion = named(&t.motion);
        }
        let model = osim::read_osim(Path::new(&subject.model))?;
        let body = crate::body::pose::load_body(&subject.body)?;
        check_fit(&subject, &body, &fit_json)?;
        let layout = Layout::load(&dir.join("layout.json"), &body)?;
        let res = Resolved::new(&body, layout.clone())?;
        let shaped = Shaped::new(&body, &subject.betas);
        let mut marker_pts = res.subject_points(&shaped);
        marker_pts.truncate(layout.markers.len());
        let osim_marker =
            layout
                .markers
                .iter()
                .map(|m| {
                    model.markers.iter().position(|x| x.name == m.name).ok_or_else(|| {
                        Error::Invalid(format!("layout marker '{}' is not in {}", m.name, subject.model))
                    })
                })
                .collect::<Result<_>>()?;
        Ok(FittedSubject {
            subject,
            model,
            body,
            res,
            shaped,
            marker_pts,
            markers: BodyMarkers {
                osim: osim_marker,
                skin: layout.markers.iter().map(|m| m.is_skin()).collect(),
            },
        })
    }
}

/// What the later stages index without looking: per trial one pose of every
/// body joint and one translation per frame time, finite, and a trial name
/// that is a plain file name (the outputs go to folders named after it),
/// unique within the subject. A fit.json edited or written by another tool
/// gets an error naming the trial and frame instead of a panic or files
/// outside `--out`.
fn check_fit(s: &SubjectOutput, body: &crate::body::BodyModel, path: &Path) -> Result<()> {
    let bad = |msg: String| Err(Error::format(path, msg));
    use crate::body::lbs::{angle_ok, beta_ok, transl_ok, ANGLE_RANGE, BETA_RANGE, TRANSL_RANGE};
    if s.betas.len() > body.num_betas || !s.betas.iter().all(|&b| beta_ok(b)) {
        return bad(format!(
            "'betas' must be at most {} numbers (the body's shape directions), found {}; {BETA_RANGE}",
            body.num_betas,
            s.betas.len()
        ));
    }
    if s.trials.is_empty() {
        return bad("no trials: nothing to film".into());
    }
    for (i, t) in s.trials.iter().enumerate() {
        if !crate::formats::plain_name(&t.trial) {
            return bad(format!(
                "trial {i}: name '{}' is not a plain file name (the outputs are folders named after it)",
                t.trial
            ));
        }
        if s.trials[..i].iter().any(|o| o.trial == t.trial) {
            return bad(format!("trial '{}' appears twice", t.trial));
        }
        let n = t.times.len();
        if t.poses.len() != n || t.transl.len() != n {
            return bad(format!(
                "trial '{}': {n} times, {} poses and {} translations; expected one of each per frame",
                t.trial,
                t.poses.len(),
                t.transl.len()
            ));
        }
        for (f, (p, tr)) in t.poses.iter().zip(&t.transl).enumerate() {
            if p.len() != body.num_joints {
                return bad(format!(
                    "trial '{}' frame {f}: {} joint rotations, expected {} (the body's joints)",
                    t.trial,
                    p.len(),
                    body.num_joints
                ));
            }
            let ok =
                p.iter().flatten().all(|&x| angle_ok(x)) && tr.iter().all(|&x| transl_ok(x)) && t.times[f].is_finite();
            if !ok {
                return bad(format!(
                    "trial '{}' frame {f}: a pose, translation or time out of range ({ANGLE_RANGE}, \
                     {TRANSL_RANGE}, times finite)",
                    t.trial
                ));
            }
        }
    }
    Ok(())
}

/// `odah cameras`.
pub fn run(args: &CamerasConfig) -> Result<CamerasReport> {
    let fs = FittedSubject::load(&args.fit)?;
    let (subject, model, res, shaped, markers) = (&fs.subject, &fs.model, &fs.res, &fs.shaped, &fs.markers);
    let marker_pts = &fs.marker_pts[..];
    let mut cells: Vec<(u8, String, PixelError)> = Vec::new();
    let mut videos: Vec<(u8, usize)> = args.setups.iter().map(|&s| (s, 0)).collect();
    let mut clip_frames: Vec<(u8, Vec<usize>)> = args.setups.iter().map(|&s| (s, Vec::new())).collect();
    std::fs::create_dir_all(&args.out).map_err(|e| Error::io(&args.out, e))?;
    for trial in &subject.trials {
        let tg = TrialGeometry::new(model, trial, res, shaped, marker_pts, &args.config)?;
        let (sk, times, qs, body_markers, corners, lane, x_range) = (
            &tg.sk,
            &tg.times,
            &tg.qs,
            &tg.body_markers,
            &tg.corners,
            tg.lane,
            tg.x_range,
        );
        let cond = arm_condition(&trial.trial);
        for &setup in &args.setups {
            let rigs = trial_rigs(&args.config, setup, x_range, lane, &tg.pelvis, corners)?;
            let cell = match cells.iter().position(|c| c.0 == setup && c.1 == cond) {
                Some(i) => i,
                None => {
                    cells.push((setup, cond.to_string(), PixelError::default()));
                    cells.len() - 1
                }
            };
            for rig in &rigs {
                let Some((a, b)) = visible_span(rig, corners) else {
                    continue;
                };
                let dir = args
                    .out
                    .join(&trial.trial)
                    .join(format!("setup{setup}"))
                    .join(rig.folder());
                std::fs::create_dir_all(&dir).map_err(|e| Error::io(&dir, e))?;
                let e = write_rig(
                    &dir,
                    rig,
                    &args.config,
                    sk,
                    times,
                    qs,
                    body_markers,
                    markers,
                    a,
                    b,
                    None,
                )?;
                cells[cell].2.sum_px += e.sum_px;
                cells[cell].2.count += e.count;
                cells[cell].2.videos += 1;
                if let Some(v) = videos.iter_mut().find(|v| v.0 == setup) {
                    v.1 += 1;
                }
                if let Some(v) = clip_frames.iter_mut().find(|v| v.0 == setup) {
                    v.1.push(b - a);
                }
            }
        }
    }
    write_table(&args.out.join("pixel_errors.tsv"), &cells, &args.setups)?;
    Ok(CamerasReport {
        cells,
        videos,
        clip_frames,
    })
}

/// One rig's video span: cameras.json, the Pose2Sim calibration,
/// labels.npz and labels.json (with the rendered look's `appearance` when
/// there is one). Returns the eq. 4 sums over its frames and views.
///
/// A tracking rig's cameras move: cameras.json gives each camera's K, R and
/// t per frame (`K_per_frame`, …, index k ↔ trial frame a + k) instead of
/// one `K`, `R`, `t`, so that a reader expecting one camera per clip fails
/// instead of using the first frame's for all; Pose2Sim, which triangulates
/// a trial with one calibration, gets one file per frame
/// (`calibration/NNNNN.toml`, NNNNN the trial frame) instead of
/// `calibration.toml`. labels.npz holds every rig's cameras per frame
/// (`camera_K`, `camera_R`, `camera_t`).
#[allow(clippy::too_many_arguments)]
pub fn write_rig(
    dir: &Path,
    rig: &Rig,
    cfg: &CameraConfig,
    sk: &SkeletonFrames,
    times: &[f64],
    qs: &[Vec<f64>],
    body_markers: &[Vec<DVec3>],
    markers: &BodyMarkers,
    a: usize,
    b: usize,
    appearance: Option<&serde_json::Value>,
) -> Result<PixelError> {
    let k_of = |c: &crate::render::Camera| [[c.fx, 0.0, c.cx], [0.0, c.fy, c.cy], [0.0, 0.0, 1.0]];
    let cams: Vec<serde_json::Value> = rig
        .cameras
        .iter()
        .enumerate()
        .map(|(ci, nc)| {
            let c = &nc.camera;
            let mut j = serde_json::json!({
                "name": nc.name,
                "motion": if rig.is_tracking() { "tracking" } else { "static" },
                "distortion": [0.0, 0.0, 0.0, 0.0, 0.0],
                "width": c.width,
                "height": c.height,
                "fps": cfg.fps,
            });
            if rig.is_tracking() {
                let at: Vec<&crate::render::Camera> = (a..b).map(|f| rig.camera(ci, f)).collect();
                j["K_per_frame"] = serde_json::json!(at.iter().map(|c| k_of(c)).collect::<Vec<_>>());
                j["R_per_frame"] = serde_json::json!(at.iter().map(|c| c.r).collect::<Vec<_>>());
                j["t_per_frame"] = serde_json::json!(at.iter().map(|c| c.t).collect::<Vec<_>>());
            } else {
                j["K"] = serde_json::json!(k_of(c));
                j["R"] = serde_json::json!(c.r);
                j["t"] = serde_json::json!(c.t);
            }
            j
        })
        .collect();
    let text = serde_json::to_string_pretty(&serde_json::json!({
        "setup": rig.setup,
        "setup_name": SETUP_NAMES[rig.setup as usize - 1],
        "station_x_m": rig.station_x,
        "frames": [a, b],
        "frame": "OpenSim ground (x along the straight, y up, z right); x_cam = R x_world + t, OpenCV axes",
        "tracking": cfg.tracking.as_ref().filter(|_| rig.is_tracking()),
        "cameras": cams,
    }))
    .map_err(|e| Error::Invalid(e.to_string()))?;
    atomic_write(&dir.join("cameras.json"), |w| w.write_all(text.as_bytes()))?;
    if rig.is_tracking() {
        let cal = dir.join("calibration");
        std::fs::create_dir_all(&cal).map_err(|e| Error::io(&cal, e))?;
        for f in a..b {
            let toml = pose2sim_toml(rig, f);
            atomic_write(&cal.join(format!("{f:05}.toml")), |w| w.write_all(toml.as_bytes()))?;
        }
    } else {
        let toml = pose2sim_toml(rig, a);
        atomic_write(&dir.join("calibration.toml"), |w| w.write_all(toml.as_bytes()))?;
    }
    let nf = b - a;
    let nc = rig.cameras.len();
    let (osim_marker, skin) = (&markers.osim, &markers.skin);
    let nm = osim_marker.len();
    let (nmk, nj) = (sk.marker_names.len(), sk.joint_names.len());
    let mut err = PixelError::default();
    let mut om2 = Vec::with_capacity(nc * nf * nmk * 2);
    let mut oj2 = Vec::with_capacity(nc * nf * nj * 2);
    let mut bm2 = Vec::with_capacity(nc * nf * nm * 2);
    let proj = |c: &crate::render::Camera, p: DVec3| c.project(p).map(|(u, v, _)| [u, v]).unwrap_or([f64::NAN; 2]);
    let inside = |c: &crate::render::Camera, x: [f64; 2]| {
        x[0] >= 0.0 && x[1] >= 0.0 && x[0] <= c.width as f64 && x[1] <= c.height as f64
    };
    let (mut ck, mut cr, mut ct) = (Vec::new(), Vec::new(), Vec::new());
    for ci in 0..nc {
        for (f, ((markers, centres), bm)) in
            (a..b).zip(sk.markers[a..b].iter().zip(&sk.centres[a..b]).zip(&body_markers[a..b]))
        {
            let c = rig.camera(ci, f);
            ck.extend(k_of(c).iter().flatten());
            cr.extend(c.r.iter().flatten());
            ct.extend(c.t);
            om2.extend(markers.iter().flat_map(|&p| proj(c, p)));
            oj2.extend(centres.iter().flat_map(|&p| proj(c, p)));
            for (k, &om) in osim_marker.iter().enumerate() {
                let xb = proj(c, bm[k]);
                let xo = proj(c, markers[om]);
                bm2.extend(xb);
                if skin[k] && inside(c, xb) && inside(c, xo) {
                    err.sum_px += ((xb[0] - xo[0]).powi(2) + (xb[1] - xo[1]).powi(2)).sqrt();
                    err.count += 1;
                }
            }
        }
    }
    let flat3 = |v: &[Vec<DVec3>]| -> Vec<f64> { v[a..b].iter().flatten().flat_map(|p| p.to_array()).collect() };
    let q: Vec<f64> = qs[a..b].iter().flatten().copied().collect();
    let arrays = [
        (
            "frames",
            Array::new(vec![nf], (a..b).map(|f| f as f64).collect(), DType::U32),
        ),
        ("times", Array::new(vec![nf], times[a..b].to_vec(), DType::F64)),
        ("opensim_markers_2d", Array::new(vec![nc, nf, nmk, 2], om2, DType::F32)),
        ("opensim_joints_2d", Array::new(vec![nc, nf, nj, 2], oj2, DType::F32)),
        ("body_markers_2d", Array::new(vec![nc, nf, nm, 2], bm2, DType::F32)),
        (
            "opensim_markers_3d",
            Array::new(vec![nf, nmk, 3], flat3(&sk.markers), DType::F64),
        ),
        (
            "opensim_joints_3d",
            Array::new(vec![nf, nj, 3], flat3(&sk.centres), DType::F64),
        ),
        (
            "body_markers_3d",
            Array::new(vec![nf, nm, 3], flat3(body_markers), DType::F64),
        ),
        ("coordinates", Array::new(vec![nf, qs[0].len()], q, DType::F64)),
        ("camera_K", Array::new(vec![nc, nf, 3, 3], ck, DType::F64)),
        ("camera_R", Array::new(vec![nc, nf, 3, 3], cr, DType::F64)),
        ("camera_t", Array::new(vec![nc, nf, 3], ct, DType::F64)),
    ];
    let list: Vec<(&str, &Array)> = arrays.iter().map(|(n, a)| (*n, a)).collect();
    write_npz(&dir.join("labels.npz"), &list)?;
    let mut names = serde_json::json!({
        "cameras": rig.cameras.iter().map(|c| c.name.clone()).collect::<Vec<_>>(),
        "opensim_markers": sk.marker_names,
        "opensim_joints": sk.joint_names,
        "body_markers": osim_marker.iter().map(|&i| sk.marker_names[i].clone()).collect::<Vec<_>>(),
        "body_markers_not_skin": osim_marker
            .iter()
            .zip(skin)
            .filter(|(_, &s)| !s)
            .map(|(&i, _)| sk.marker_names[i].clone())
            .collect::<Vec<_>>(),
        "coordinates": "model coordinate order, rad / m (see the .osim)",
        "visibility": "points outside the image are still listed; occlusion needs the render pass's depth",
        "mean_marker_pixel_error_px": err.mean(),
    });
    if let Some(a) = appearance {
        names["appearance"] = a.clone();
    }
    let text = serde_json::to_string_pretty(&names).map_err(|e| Error::Invalid(e.to_string()))?;
    atomic_write(&dir.join("labels.json"), |w| w.write_all(text.as_bytes()))?;
    Ok(err)
}

/// Table 1: eq. 4 per arm condition (rows) and set-up (columns), in pixels.
fn write_table(path: &Path, cells: &[(u8, String, PixelError)], setups: &[u8]) -> Result<()> {
    let conds = ["no arm movement", "one arm movement", "both-arm movement", "other"];
    atomic_write(path, |w| {
        write!(w, "condition")?;
        for &s in setups {
            write!(w, "\t{}", SETUP_NAMES[s as usize - 1])?;
        }
        writeln!(w)?;
        let mut total: Vec<PixelError> = vec![PixelError::default(); setups.len()];
        for c in conds {
            if !cells.iter().any(|x| x.1 == c) {
                continue;
            }
            write!(w, "{c}")?;
            for (i, &s) in setups.iter().enumerate() {
                match cells.iter().find(|x| x.0 == s && x.1 == c) {
                    Some((_, _, e)) if e.count > 0 => {
                        write!(w, "\t{:.2}", e.mean())?;
                        total[i].sum_px += e.sum_px;
                        total[i].count += e.count;
                    }
                    _ => write!(w, "\t-")?,
                }
            }
            writeln!(w)?;
        }
        write!(w, "mean")?;
        for t in &total {
            write!(w, "\t{:.2}", t.mean())?;
        }
        writeln!(w)?;
        Ok(())
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn subject(trials: serde_json::Value) -> SubjectOutput {
        serde_json::from_value(serde_json::json!({
            "body": "default", "model": "m.osim", "betas": [0.5],
            "static_errors_m": [], "trials": trials,
            "participant_marker_error_m": 0.0, "participant_joint_error_m": 0.0,
        }))
        .unwrap()
    }

    fn trial(name: &str, frames: usize, joints: usize, transl: usize) -> serde_json::Value {
        serde_json::json!({
            "trial": name, "motion": "t.mot",
            "times": (0..frames).map(|f| f as f64 / 240.0).collect::<Vec<_>>(),
            "poses": vec![vec![[0.0; 3]; joints]; frames],
            "transl": vec![[0.0; 3]; transl],
            "marker_error_m": [], "joint_error_m": [],
            "mean_marker_error_m": 0.0, "mean_joint_error_m": 0.0, "max_marker_error_m": 0.0,
            "converged_frames": frames,
        })
    }

    /// `trial` with its first frame's `field` (poses or transl) set to `v`:
    /// finite, but past what gives a finite image.
    fn big(mut t: serde_json::Value, field: &str, v: f64) -> serde_json::Value {
        match field {
            "poses" => t["poses"][0][1][0] = v.into(),
            _ => t["transl"][0][0] = v.into(),
        }
        t
    }

    /// A fit.json the later stages would index out of bounds with, or whose
    /// trial name would put files outside `--out`, is refused by name.
    #[test]
    fn inconsistent_fit_json_is_refused_by_trial_and_frame() {
        let body = crate::body::default_body(&crate::body::DefaultBodyOptions {
            target_vertices: 3500,
            ..Default::default()
        });
        let j = body.num_joints;
        let path = Path::new("fit/fit.json");
        let check = |trials| check_fit(&subject(trials), &body, path);
        check(serde_json::json!([trial("T01", 5, j, 5), trial("T02", 3, j, 3)])).unwrap();
        let cases = [
            (
                serde_json::json!([trial("T01", 5, j - 4, 5)]),
                "frame 0: 20 joint rotations, expected 24",
            ),
            (
                serde_json::json!([trial("T01", 5, j, 2)]),
                "5 times, 5 poses and 2 translations",
            ),
            (serde_json::json!([trial("../../x", 5, j, 5)]), "not a plain file name"),
            (serde_json::json!([trial("..", 5, j, 5)]), "not a plain file name"),
            (serde_json::json!([trial("", 5, j, 5)]), "not a plain file name"),
            (
                serde_json::json!([trial("T01", 2, j, 2), trial("T01", 2, j, 2)]),
                "appears twice",
            ),
            (serde_json::json!([]), "no trials"),
            (
                serde_json::json!([big(trial("T01", 2, j, 2), "transl", 1e308)]),
                "frame 0: a pose, translation or time out of range",
            ),
            (
                serde_json::json!([big(trial("T01", 2, j, 2), "poses", 1e200)]),
                "frame 0: a pose, translation or time out of range",
            ),
        ];
        for (trials, want) in cases {
            let e = check(trials).unwrap_err().to_string();
            assert!(e.contains(want) && e.contains("fit.json"), "{e}");
        }
    }
}
