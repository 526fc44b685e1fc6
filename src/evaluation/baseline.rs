//! A baseline kinematics estimator, so stage 4 has a real subject to score:
//! the annotated 2D marker positions of a set-up's views (the labels `odah
//! cameras` writes), disturbed by Gaussian pixel noise and dropped detections,
//! triangulated (linear least squares over every view that kept the point,
//! the DLT of Hartley & Zisserman §12.2 in its inhomogeneous form) and run
//! through stage 1's IK. Comparing its angles with the truth says which
//! camera set-up gives the best kinematics before any network is trained.
//!
//! A point counts in a view when it projects inside the image and, for a
//! rendered rig (its `visibility.npz`), when the depth buffer shows it: a
//! marker hidden by the body or the rink is not detected. Where a trial
//! frame lies in more than one rig's span, the rig that sees the most points
//! is used.

use crate::formats::npy::read_npz;
use crate::formats::trc::{write_trc, Trc};
use crate::synth::rng::Rng;
use crate::{Error, Result};
use glam::{DMat3, DVec3};
use std::path::{Path, PathBuf};

/// How the 2D detections are disturbed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Detections {
    /// Standard deviation of the Gaussian noise on u and v (px).
    pub noise_px: f64,
    /// Probability that a detection is dropped.
    pub drop: f64,
    /// Seed of the noise and the drops.
    pub seed: u64,
}

/// One camera as cameras.json gives it: P = K [R | t].
#[derive(Debug, Clone)]
pub struct View {
    /// The 3×4 projection matrix, rows.
    pub p: [[f64; 4]; 3],
    /// Image size (px).
    pub size: [f64; 2],
}

impl View {
    /// P = K [R | t] from the intrinsics and the world → camera transform.
    pub fn new(k: [[f64; 3]; 3], r: [[f64; 3]; 3], t: [f64; 3], size: [f64; 2]) -> View {
        let p = std::array::from_fn(|row| {
            let mut out = [0.0; 4];
            for (col, o) in out.iter_mut().enumerate().take(3) {
                *o = (0..3).map(|j| k[row][j] * r[j][col]).sum();
            }
            out[3] = (0..3).map(|j| k[row][j] * t[j]).sum();
            out
        });
        View { p, size }
    }

    /// The view of a renderer camera.
    pub fn from_camera(c: &crate::render::Camera) -> View {
        let k = [[c.fx, 0.0, c.cx], [0.0, c.fy, c.cy], [0.0, 0.0, 1.0]];
        View::new(k, c.r, c.t, [c.width as f64, c.height as f64])
    }
}

/// One rig's views and labels.
#[derive(Debug, Clone)]
pub struct RigLabels {
    /// Each camera at each label frame, `[camera][frame]` (a static
    /// camera's one view repeated).
    pub views: Vec<Vec<View>>,
    /// Trial frame index of each label frame.
    pub frames: Vec<usize>,
    /// Time of each label frame (s).
    pub times: Vec<f64>,
    /// Frames per second.
    pub fps: f64,
    /// Marker names.
    pub markers: Vec<String>,
    /// 2D positions, `[camera][frame][marker]`.
    pub points: Vec<Vec<Vec<[f64; 2]>>>,
    /// Whether each point is seen (not hidden by the body or the rink),
    /// `[camera][frame][marker]`, where the rig was rendered
    /// (`visibility.npz` from the depth buffer); `None`: every point in the
    /// image counts.
    pub visible: Option<Vec<Vec<Vec<bool>>>>,
}

fn json(path: &Path) -> Result<serde_json::Value> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    serde_json::from_str(&text).map_err(|e| Error::format(path, e.to_string()))
}

fn num(v: &serde_json::Value, path: &Path, what: &str) -> Result<f64> {
    v.as_f64()
        .ok_or_else(|| Error::format(path, format!("{what}: expected a number")))
}

/// Reads a rig folder (cameras.json, labels.json, labels.npz).
pub fn load_rig(dir: &Path) -> Result<RigLabels> {
    let cj = dir.join("cameras.json");
    let c = json(&cj)?;
    let cams = c["cameras"]
        .as_array()
        .ok_or_else(|| Error::format(&cj, "no \"cameras\" list"))?;
    let mut views = Vec::new();
    let mut fps = 0.0;
    for (i, cam) in cams.iter().enumerate() {
        // A tracking camera has one K, R and t per frame (checked against
        // the labels' frames below), a static one one of each.
        let tracking = cam.get("K_per_frame").is_some();
        let per = |key: &str| -> Result<Vec<&serde_json::Value>> {
            if !tracking {
                return Ok(vec![&cam[key]]);
            }
            let name = format!("{key}_per_frame");
            cam[&name]
                .as_array()
                .map(|v| v.iter().collect())
                .ok_or_else(|| Error::format(&cj, format!("camera {i} '{name}': expected a list, one per frame")))
        };
        let (ks, rs, ts) = (per("K")?, per("R")?, per("t")?);
        if rs.len() != ks.len() || ts.len() != ks.len() {
            return Err(Error::format(
                &cj,
                format!(
                    "camera {i}: {} K, {} R and {} t; expected one of each per frame",
                    ks.len(),
                    rs.len(),
                    ts.len()
                ),
            ));
        }
        let mut at = Vec::with_capacity(ks.len());
        for f in 0..ks.len() {
            let which = |what: &str| match tracking {
                true => format!("camera {i} {what} (frame {f})"),
                false => format!("camera {i} {what}"),
            };
            let m = |v: &serde_json::Value, r: usize, k: usize, what: &str| num(&v[r][k], &cj, &which(what));
            let mut kk = [[0.0; 3]; 3];
            let mut rr = [[0.0; 3]; 3];
            for r in 0..3 {
                for k in 0..3 {
                    kk[r][k] = m(ks[f], r, k, "K")?;
                    rr[r][k] = m(rs[f], r, k, "R")?;
                }
            }
            let t = [0, 1, 2]
                .map(|k| num(&ts[f][k], &cj, &which("t")))
                .into_iter()
                .collect::<Result<Vec<f64>>>()?;
            at.push((kk, rr, [t[0], t[1], t[2]]));
        }
        let size = [
            num(&cam["width"], &cj, &format!("camera {i} width"))?,
            num(&cam["height"], &cj, &format!("camera {i} height"))?,
        ];
        fps = num(&cam["fps"], &cj, &format!("camera {i} fps"))?;
        let at: Vec<View> = at.into_iter().map(|(k, r, t)| View::new(k, r, t, size)).collect();
        views.push(at);
    }
    let lj = dir.join("labels.json");
    let l = json(&lj)?;
    let markers: Vec<String> = l["opensim_markers"]
        .as_array()
        .ok_or_else(|| Error::format(&lj, "no \"opensim_markers\" list"))?
        .iter()
        .map(|v| v.as_str().unwrap_or_default().to_string())
        .collect();
    let np = dir.join("labels.npz");
    let arrays = read_npz(&np)?;
    let get = |name: &str| {
        arrays
            .iter()
            .find(|(n, _)| n == name)
            .map(|(_, a)| a)
            .ok_or_else(|| Error::format(&np, format!("no array '{name}'")))
    };
    let pts = get("opensim_markers_2d")?;
    let (nc, nm) = (views.len(), markers.len());
    let nf = get("frames")?.data.len();
    for (i, v) in views.iter_mut().enumerate() {
        match v.len() {
            1 => *v = vec![v[0].clone(); nf],
            n if n == nf => {}
            n => {
                return Err(Error::format(
                    &cj,
                    format!("camera {i} has {n} per-frame cameras; labels.npz has {nf} frames"),
                ))
            }
        }
    }
    if pts.shape != [nc, nf, nm, 2] {
        return Err(Error::format(
            &np,
            format!(
                "opensim_markers_2d has shape {:?}; cameras.json and labels.json say [{nc}, {nf}, {nm}, 2]",
                pts.shape
            ),
        ));
    }
    let points = (0..nc)
        .map(|c| {
            (0..nf)
                .map(|f| {
                    (0..nm)
                        .map(|m| {
                            let i = ((c * nf + f) * nm + m) * 2;
                            [pts.data[i], pts.data[i + 1]]
                        })
                        .collect()
                })
                .collect()
        })
        .collect();
    // A rendered rig also knows what the depth buffer hid.
    let vp = dir.join("visibility.npz");
    let visible = if vp.exists() {
        let v = read_npz(&vp)?;
        let a = v
            .iter()
            .find(|(n, _)| n == "opensim_markers_visible")
            .map(|(_, a)| a)
            .ok_or_else(|| Error::format(&vp, "no array 'opensim_markers_visible'"))?;
        if a.shape != [nc, nf, nm] {
            return Err(Error::format(
                &vp,
                format!(
                    "opensim_markers_visible has shape {:?}; expected [{nc}, {nf}, {nm}]",
                    a.shape
                ),
            ));
        }
        Some(
            (0..nc)
                .map(|c| {
                    (0..nf)
                        .map(|f| (0..nm).map(|m| a.data[(c * nf + f) * nm + m] != 0.0).collect())
                        .collect()
                })
                .collect(),
        )
    } else {
        None
    };
    Ok(RigLabels {
        views,
        frames: get("frames")?.data.iter().map(|&f| f as usize).collect(),
        times: get("times")?.data.clone(),
        fps,
        markers,
        points,
        visible,
    })
}

/// The point seen at `obs[i]` by `views[i]`, by linear least squares on
/// u·P₃ − P₁ = 0 and v·P₃ − P₂ = 0 over the views; `None` with fewer than two
/// views or a degenerate geometry.
pub fn triangulate(views: &[&View], obs: &[[f64; 2]]) -> Option<DVec3> {
    if views.len() < 2 {
        return None;
    }
    let mut ata = DMat3::ZERO;
    let mut atb = DVec3::ZERO;
    for (v, o) in views.iter().zip(obs) {
        for (coord, r) in [(o[0], 0), (o[1], 1)] {
            let row: [f64; 4] = std::array::from_fn(|k| coord * v.p[2][k] - v.p[r][k]);
            let a = DVec3::new(row[0], row[1], row[2]);
            ata += DMat3::from_cols(a * a.x, a * a.y, a * a.z);
            atb -= a * row[3];
        }
    }
    let det = ata.determinant();
    if !det.is_finite() || det.abs() < 1e-12 * ata.col(0).length().powi(3).max(1e-300) {
        return None;
    }
    let x = ata.inverse() * atb;
    x.is_finite().then_some(x)
}

/// A kept, disturbed 2D detection, or none.
type Detection = Option<[f64; 2]>;

/// The trial's markers triangulated from a set-up's rigs, one TRC frame per
/// trial frame that some rig sees (mm; NaN where fewer than two views kept a
/// marker). `stream` separates the noise of trials and set-ups.
pub fn triangulate_trial(rigs: &[RigLabels], det: &Detections, stream: &[u64], name: &str) -> Result<Trc> {
    let first = rigs
        .first()
        .ok_or_else(|| Error::Invalid(format!("{name}: no rig sees the trial")))?;
    let markers = first.markers.clone();
    if let Some(r) = rigs.iter().find(|r| r.markers != markers) {
        return Err(Error::Invalid(format!(
            "{name}: rigs disagree on the marker list ({} vs {} markers)",
            r.markers.len(),
            markers.len()
        )));
    }
    let mut rng = Rng::new(det.seed, stream);
    // Noisy, kept observations of every rig: [rig][cam][frame][marker].
    let observed: Vec<Vec<Vec<Vec<Detection>>>> = rigs
        .iter()
        .map(|r| {
            r.views
                .iter()
                .zip(&r.points)
                .enumerate()
                .map(|(ci, (v, frames))| {
                    frames
                        .iter()
                        .enumerate()
                        .map(|(fi, ms)| {
                            ms.iter()
                                .enumerate()
                                .map(|(mi, &x)| {
                                    // Draw for every point, kept or not, so one
                                    // dropped point does not shift the rest.
                                    let (du, dv, keep) = (
                                        rng.normal(0.0, 1.0) * det.noise_px,
                                        rng.normal(0.0, 1.0) * det.noise_px,
                                        rng.unit() >= det.drop,
                                    );
                                    let inside = x[0].is_finite()
                                        && x[1].is_finite()
                                        && (0.0..=v[fi].size[0]).contains(&x[0])
                                        && (0.0..=v[fi].size[1]).contains(&x[1]);
                                    let seen = r.visible.as_ref().is_none_or(|vis| vis[ci][fi][mi]);
                                    (inside && seen && keep).then_some([x[0] + du, x[1] + dv])
                                })
                                .collect()
                        })
                        .collect()
                })
                .collect()
        })
        .collect();
    let last = rigs.iter().flat_map(|r| r.frames.iter().copied()).max().unwrap_or(0);
    let mut trc = Trc::new(markers.clone(), first.fps, "mm", name);
    for f in 0..=last {
        // The rig that sees the most points this frame.
        let mut best: Option<(usize, usize, usize)> = None;
        for (ri, r) in rigs.iter().enumerate() {
            let Some(fi) = r.frames.iter().position(|&x| x == f) else {
                continue;
            };
            let seen = observed[ri]
                .iter()
                .map(|c| c[fi].iter().flatten().count())
                .sum::<usize>();
            if best.is_none_or(|b| seen > b.2) {
                best = Some((ri, fi, seen));
            }
        }
        let Some((ri, fi, _)) = best else { continue };
        let r = &rigs[ri];
        let pos: Vec<[f64; 3]> = (0..markers.len())
            .map(|m| {
                let (vs, os): (Vec<&View>, Vec<[f64; 2]>) = r
                    .views
                    .iter()
                    .zip(&observed[ri])
                    .filter_map(|(v, c)| c[fi][m].map(|o| (&v[fi], o)))
                    .unzip();
                triangulate(&vs, &os).map_or([f64::NAN; 3], |x| (x * 1e3).to_array())
            })
            .collect();
        trc.push_frame(r.times[fi], &pos)?;
    }
    if trc.num_frames() == 0 {
        return Err(Error::Invalid(format!("{name}: no frame of the trial is seen")));
    }
    Ok(trc)
}

/// The rig folders of one trial and set-up (`<labels>/<trial>/setup<S>/rig*`
/// for static rigs, `track*` for tracking ones), in order.
pub fn rig_dirs(labels: &Path, trial: &str, setup: u8) -> Result<Vec<PathBuf>> {
    let d = labels.join(trial).join(format!("setup{setup}"));
    if !d.is_dir() {
        return Ok(Vec::new());
    }
    let mut v: Vec<PathBuf> = std::fs::read_dir(&d)
        .map_err(|e| Error::io(&d, e))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            p.is_dir()
                && p.file_name().is_some_and(|n| {
                    let n = n.to_string_lossy();
                    n.starts_with("rig") || n.starts_with("track")
                })
        })
        .collect();
    v.sort();
    Ok(v)
}

/// Stable stream id of a name (FNV-1a).
pub fn stream_id(s: &str) -> u64 {
    let mut h: u64 = 0xcbf29ce484222325;
    for b in s.bytes() {
        h ^= b as u64;
        h = h.wrapping_mul(0x100000001b3);
    }
    h
}

/// One trial through the baseline: triangulated markers (`<out>/<trial>.trc`),
/// then IK with the subject's scaled model and the study's task set
/// (`<out>/<trial>.mot` and the marker errors). `None` when no rig of the
/// set-up sees the trial.
pub fn run_trial(
    labels: &Path,
    trial: &str,
    setup: u8,
    model: &Path,
    ik_setup: Option<&Path>,
    det: &Detections,
    out: &Path,
) -> Result<Option<PathBuf>> {
    let rigs = rig_dirs(labels, trial, setup)?
        .iter()
        .map(|d| load_rig(d))
        .collect::<Result<Vec<_>>>()?;
    if rigs.is_empty() {
        return Ok(None);
    }
    std::fs::create_dir_all(out).map_err(|e| Error::io(out, e))?;
    let trc_path = out.join(format!("{trial}.trc"));
    let trc = triangulate_trial(&rigs, det, &[stream_id(trial), setup as u64], &format!("{trial}.trc"))?;
    write_trc(&trc, &trc_path)?;
    let mot = out.join(format!("{trial}.mot"));
    let opts = crate::kinematics::ik::IkConfig {
        model: Some(model.to_path_buf()),
        marker_file: Some(trc_path),
        output_motion: Some(mot.clone()),
        errors_file: Some(out.join(format!("{trial}_ik_marker_errors.sto"))),
        // Its outputs are these files in `out`, none the setup names.
        only_these_outputs: true,
        ..Default::default()
    };
    crate::kinematics::ik::run(ik_setup, &opts)?;
    Ok(Some(mot))
}

#[cfg(test)]
#[path = "baseline_tests.rs"]
mod tests;
