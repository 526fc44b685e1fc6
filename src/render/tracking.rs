//! Cameras that follow the skater, as an operator on a pan-tilt head (and
//! optionally a zoom) would: each camera stays where its set-up puts it and
//! turns to hold the skater's pelvis at a configured place in the image.
//!
//! A static camera sees a skater at 10–14 m/s for about 0.4 s; a camera that
//! pans keeps the skater in view, and large, for the whole straight. The
//! operator is a critically damped follower of the aim that would put the
//! pelvis exactly at its place, smoothed over the follower's own time scale
//! (no head follows a stroke's flicker), fed the aim's rate and acceleration
//! (an operator sees the skater coming), with the head's limits on angular
//! speed and acceleration: smooth like footage from a fluid head, and behind
//! the skater wherever the limits bind. Everything is f64 and runs in frame
//! order: the same trial gives the same cameras bit for bit.

use super::camera_setups::{CameraConfig, NamedCamera};
use super::Camera;
use glam::DVec3;
use serde::{Deserialize, Serialize};
use std::f64::consts::{PI, TAU};

/// How tracking cameras follow the skater; the defaults keep up with a
/// skater at 14 m/s passing a side camera 5 m away (150°/s at the closest
/// point, 300°/s² as the skater passes).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Tracking {
    /// Where the pelvis is held: fractions of the image's width and height
    /// from its top-left corner; a little above the middle, since the
    /// skater reaches further below the pelvis (to the blades) than above.
    pub place: [f64; 2],
    /// How fast the operator corrects an error (Hz): the natural frequency
    /// of the critically damped follow.
    pub response_hz: f64,
    /// The head's angular speed limit, pan and tilt each (°/s).
    pub max_speed_deg_s: f64,
    /// The head's angular acceleration limit, pan and tilt each (°/s²).
    pub max_accel_deg_s2: f64,
    /// Zoom to hold the skater's height (bounds of markers and joint centres
    /// grown by the margin) at this share of the image height; absent: the
    /// set-up's focal length throughout.
    pub zoom_height: Option<f64>,
    /// The zoom lens's range (mm).
    pub focal_range_mm: [f64; 2],
    /// The zoom's speed limit: the focal length changes by at most this
    /// factor per second.
    pub max_zoom_rate: f64,
    /// A clip lasts while every camera sees the whole skater at least this
    /// tall (px): below about 100 px, detectors stop finding a person.
    pub min_height_px: f64,
}

impl Default for Tracking {
    fn default() -> Self {
        Tracking {
            place: [0.5, 0.45],
            response_hz: 2.0,
            max_speed_deg_s: 180.0,
            max_accel_deg_s2: 720.0,
            zoom_height: None,
            focal_range_mm: [18.0, 300.0],
            max_zoom_rate: 3.0,
            min_height_px: 100.0,
        }
    }
}

impl Tracking {
    /// The ranges the numbers must lie in.
    pub fn check(&self) -> Result<(), String> {
        let t = "'tracking'";
        if !self.place.iter().all(|p| (0.0..=1.0).contains(p)) {
            return Err(format!(
                "{t} 'place' is {:?}; expected fractions of the image from 0 to 1",
                self.place
            ));
        }
        for (n, v) in [
            ("response_hz", self.response_hz),
            ("max_speed_deg_s", self.max_speed_deg_s),
            ("max_accel_deg_s2", self.max_accel_deg_s2),
            ("max_zoom_rate", self.max_zoom_rate - 1.0),
        ] {
            if !(v > 0.0 && v.is_finite()) {
                return Err(format!(
                    "{t} '{n}' is out of range; expected a positive number{}",
                    if n == "max_zoom_rate" { " above 1" } else { "" }
                ));
            }
        }
        if !(self.min_height_px >= 0.0 && self.min_height_px.is_finite()) {
            return Err(format!(
                "{t} 'min_height_px' is {}; expected 0 or more",
                self.min_height_px
            ));
        }
        let [lo, hi] = self.focal_range_mm;
        if !(lo > 0.0 && hi >= lo && hi.is_finite()) {
            return Err(format!(
                "{t} 'focal_range_mm' is {:?}; expected [shortest, longest] in mm",
                self.focal_range_mm
            ));
        }
        if let Some(h) = self.zoom_height {
            if !(h > 0.0 && h < 1.0) {
                return Err(format!(
                    "{t} 'zoom_height' is {h}; expected a share of the image height between 0 and 1"
                ));
            }
        }
        Ok(())
    }
}

/// The direction a head at `pan` (about the vertical, from +x towards +z)
/// and `tilt` (up from the horizontal) looks along.
pub(crate) fn direction(pan: f64, tilt: f64) -> DVec3 {
    DVec3::new(tilt.cos() * pan.cos(), tilt.sin(), tilt.cos() * pan.sin())
}

/// The (pan, tilt) that [`direction`] turns into `d`.
pub(crate) fn angles(d: DVec3) -> (f64, f64) {
    (d.z.atan2(d.x), d.y.atan2(d.x.hypot(d.z)))
}

/// `pan` moved by whole turns to lie within half a turn of `near`, so a
/// pan sequence never jumps by a turn.
pub(crate) fn unwrapped(pan: f64, near: f64) -> f64 {
    near + (pan - near + PI).rem_euclid(TAU) - PI
}

/// The camera at `eye` on a level head (no roll) aimed at (`pan`, `tilt`)
/// with a lens of `focal_mm`, sized and fitted as `cfg` says.
pub fn aimed(cfg: &CameraConfig, eye: DVec3, pan: f64, tilt: f64, focal_mm: f64) -> Camera {
    Camera::look_at(
        eye,
        eye + direction(pan, tilt),
        DVec3::Y,
        focal_mm,
        cfg.sensor_mm,
        cfg.width,
        cfg.height,
    )
}

/// The aim that puts `p` exactly at pixel `want` (Newton on the projection,
/// from the aim straight at `p`), or the straight aim where `p` cannot be
/// put there (a place beyond the image's field of view).
fn aim_at(cfg: &CameraConfig, eye: DVec3, p: DVec3, want: [f64; 2], focal_mm: f64) -> (f64, f64) {
    let (pan, tilt) = angles(p - eye);
    let mut a = [pan, tilt];
    let straight = a;
    let px = |a: [f64; 2]| aimed(cfg, eye, a[0], a[1], focal_mm).project(p).map(|(u, v, _)| [u, v]);
    for _ in 0..8 {
        let Some(x) = px(a) else {
            return (straight[0], straight[1]);
        };
        let r = [x[0] - want[0], x[1] - want[1]];
        if r[0].abs() + r[1].abs() < 1e-9 {
            break;
        }
        // Central differences: the projection is smooth in the aim.
        let h = 1e-6;
        let mut j = [[0.0; 2]; 2];
        for (k, col) in [0, 1].into_iter().zip([[h, 0.0], [0.0, h]]) {
            let (Some(xp), Some(xm)) = (px([a[0] + col[0], a[1] + col[1]]), px([a[0] - col[0], a[1] - col[1]])) else {
                return (straight[0], straight[1]);
            };
            j[0][k] = (xp[0] - xm[0]) / (2.0 * h);
            j[1][k] = (xp[1] - xm[1]) / (2.0 * h);
        }
        let det = j[0][0] * j[1][1] - j[0][1] * j[1][0];
        if det.abs() < 1e-12 {
            return (straight[0], straight[1]);
        }
        a[0] -= (j[1][1] * r[0] - j[0][1] * r[1]) / det;
        a[1] -= (-j[1][0] * r[0] + j[0][0] * r[1]) / det;
    }
    (a[0], a[1])
}

/// One axis of the head (pan, tilt or the zoom's log focal length): a
/// critically damped follower of a target, fed the target's rate and
/// acceleration (so that it follows a smooth target exactly where the
/// limits allow), its acceleration and then its speed clamped to the
/// limits, stepped semi-implicitly from one frame to the next.
#[derive(Debug, Clone, Copy)]
struct Axis {
    x: f64,
    v: f64,
}

impl Axis {
    fn step(&mut self, (target, target_v, target_a): (f64, f64, f64), omega: f64, vmax: f64, amax: f64, dt: f64) {
        let a = (target_a + omega * omega * (target - self.x) + 2.0 * omega * (target_v - self.v)).clamp(-amax, amax);
        self.v = (self.v + a * dt).clamp(-vmax, vmax);
        self.x += self.v * dt;
    }
}

/// A target sequence's value, rate and acceleration at frame `f`, from its
/// neighbours in `x` (central differences; one-sided, without
/// acceleration, at the ends).
fn at(x: &[f64], f: usize, dt: f64) -> (f64, f64, f64) {
    match (f.checked_sub(1), x.get(f + 1)) {
        (Some(a), Some(&b)) => (x[f], (b - x[a]) / (2.0 * dt), (b - 2.0 * x[f] + x[a]) / (dt * dt)),
        (None, Some(&b)) => (x[f], (b - x[f]) / dt, 0.0),
        (Some(a), None) => (x[f], (x[f] - x[a]) / dt, 0.0),
        (None, None) => (x[f], 0.0, 0.0),
    }
}

/// The skater's height in the image (px): the span of v over the bounds.
pub fn height_px(cam: &Camera, corners: &[DVec3]) -> f64 {
    let vs: Vec<f64> = corners.iter().filter_map(|&p| cam.project(p).map(|x| x.1)).collect();
    if vs.len() < corners.len() {
        return 0.0;
    }
    vs.iter().cloned().fold(f64::NEG_INFINITY, f64::max) - vs.iter().cloned().fold(f64::INFINITY, f64::min)
}

/// `x` smoothed by a Gaussian of `sigma` frames: the target an operator
/// follows, without the frame-to-frame flicker of a pelvis or of a skater's
/// bounds that no head could or should follow. Beyond the ends the sequence
/// is continued by point reflection through its end value, so a steady turn
/// stays a steady turn up to the clip's first and last frames.
fn smooth(x: &[f64], sigma: f64) -> Vec<f64> {
    let n = x.len() as isize;
    if n == 0 {
        return Vec::new();
    }
    let r = (3.0 * sigma).ceil() as isize;
    let w: Vec<f64> = (-r..=r).map(|k| (-0.5 * (k as f64 / sigma).powi(2)).exp()).collect();
    let norm: f64 = w.iter().sum();
    let value = |i: isize| -> f64 {
        let last = n - 1;
        match i {
            i if i < 0 => 2.0 * x[0] - x[(-i).min(last) as usize],
            i if i > last => 2.0 * x[last as usize] - x[(2 * last - i).max(0) as usize],
            i => x[i as usize],
        }
    };
    (0..n)
        .map(|f| (-r..=r).zip(&w).map(|(k, wk)| wk * value(f + k)).sum::<f64>() / norm)
        .collect()
}

/// Steps a follower through a whole target sequence: it starts on the
/// target with the target's rate (the operator has the skater framed as the
/// clip starts, already turning with it) and steps from each frame to the
/// next on what it saw at the earlier one. Returns its position per frame.
fn run_axis(target: &[f64], omega: f64, vmax: f64, amax: f64, dt: f64) -> Vec<f64> {
    let Some(&x0) = target.first() else {
        return Vec::new();
    };
    let mut axis = Axis {
        x: x0,
        v: at(target, 0, dt).1.clamp(-vmax, vmax),
    };
    let mut out = vec![x0];
    for f in 1..target.len() {
        axis.step(at(target, f - 1, dt), omega, vmax, amax, dt);
        out.push(axis.x);
    }
    out
}

/// Every camera of a rig through a trial, `[frame][camera]`: each stands
/// where `start` has it and follows `pelvis` (per frame) as `t` says, at
/// `cfg.fps`; `corners` (per frame) are the skater's bounds, for the zoom.
///
/// The zoom is followed first (its target, the focal length that gives the
/// skater its share of the image, does not depend on the head), then pan
/// and tilt towards the aim that puts the pelvis at its place through the
/// lens the zoom has at that frame. Targets are smoothed over the
/// follower's own time scale, 1 / (2π `response_hz`).
pub fn follow(
    cfg: &CameraConfig,
    t: &Tracking,
    start: &[NamedCamera],
    pelvis: &[DVec3],
    corners: &[Vec<DVec3>],
) -> Vec<Vec<Camera>> {
    let n = pelvis.len();
    let dt = 1.0 / cfg.fps;
    let omega = TAU * t.response_hz;
    let sigma = cfg.fps / omega;
    let (vmax, amax) = (t.max_speed_deg_s.to_radians(), t.max_accel_deg_s2.to_radians());
    let want = [t.place[0] * cfg.width as f64, t.place[1] * cfg.height as f64];
    let [lo, hi] = t.focal_range_mm;
    let per_camera: Vec<Vec<Camera>> = start
        .iter()
        .map(|nc| {
            let eye = nc.camera.centre();
            let focal0 = nc.camera.fx / cfg.width as f64 * cfg.sensor_mm;
            let focal: Vec<f64> = match t.zoom_height {
                None => vec![focal0; n],
                Some(share) => {
                    let z: Vec<f64> = (0..n)
                        .map(|f| {
                            let (p, q) = aim_at(cfg, eye, pelvis[f], want, focal0);
                            let h = height_px(&aimed(cfg, eye, p, q, focal0), &corners[f]);
                            let f_mm = if h > 0.0 {
                                focal0 * share * cfg.height as f64 / h
                            } else {
                                hi
                            };
                            f_mm.clamp(lo, hi).ln()
                        })
                        .collect();
                    run_axis(&smooth(&z, sigma), omega, t.max_zoom_rate.ln(), f64::INFINITY, dt)
                        .into_iter()
                        .map(|l| l.clamp(lo.ln(), hi.ln()).exp())
                        .collect()
                }
            };
            // The aims, the pan unwrapped so that it never jumps by a turn.
            let mut pans: Vec<f64> = Vec::with_capacity(n);
            let mut tilts: Vec<f64> = Vec::with_capacity(n);
            for f in 0..n {
                let (mut p, q) = aim_at(cfg, eye, pelvis[f], want, focal[f]);
                if let Some(&pp) = pans.last() {
                    p = unwrapped(p, pp);
                }
                pans.push(p);
                tilts.push(q);
            }
            let pan = run_axis(&smooth(&pans, sigma), omega, vmax, amax, dt);
            let tilt = run_axis(&smooth(&tilts, sigma), omega, vmax, amax, dt);
            (0..n).map(|f| aimed(cfg, eye, pan[f], tilt[f], focal[f])).collect()
        })
        .collect();
    (0..n)
        .map(|f| per_camera.iter().map(|c| c[f].clone()).collect())
        .collect()
}

/// A camera's head angles (pan, tilt) and focal length (mm), read back from
/// its R and K: what a test of the head's limits measures.
pub fn head_of(cfg: &CameraConfig, cam: &Camera) -> (f64, f64, f64) {
    let (pan, tilt) = angles(DVec3::from(cam.r[2]));
    (pan, tilt, cam.fx / cfg.width as f64 * cfg.sensor_mm)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::render::camera_setups::{bounds_corners, rig};

    /// A skater box passing a side camera at `speed` m/s, 240 frames a second.
    fn pass(speed: f64, frames: usize) -> (Vec<DVec3>, Vec<Vec<DVec3>>) {
        let pelvis: Vec<DVec3> = (0..frames)
            .map(|f| {
                let t = f as f64 / 240.0;
                // Side-to-side sway of the strokes, 0.3 m at 1.4 Hz, and
                // a few millimetres of frame-to-frame flicker (a fitted
                // pelvis has some).
                let flicker = 0.004 * ((f * 7919) % 13) as f64 / 13.0;
                DVec3::new(
                    -12.0 + speed * t,
                    0.9 + flicker,
                    0.3 * (std::f64::consts::TAU * 1.4 * t).sin() - flicker,
                )
            })
            .collect();
        let corners = pelvis
            .iter()
            .map(|&p| bounds_corners(&[p - DVec3::new(0.5, 0.9, 0.3), p + DVec3::new(0.5, 0.7, 0.3)], 0.0))
            .collect();
        (pelvis, corners)
    }

    #[test]
    fn the_aim_puts_the_point_at_its_place() {
        let cfg = CameraConfig::default();
        let eye = DVec3::new(0.0, 1.0, -5.0);
        for (p, want) in [
            (DVec3::new(3.0, 0.4, 0.2), [960.0, 540.0]),
            (DVec3::new(-7.0, 2.0, 1.0), [400.0, 800.0]),
        ] {
            let (a, b) = aim_at(&cfg, eye, p, want, 35.0);
            let (u, v, _) = aimed(&cfg, eye, a, b, 35.0).project(p).unwrap();
            assert!((u - want[0]).abs() < 1e-6 && (v - want[1]).abs() < 1e-6, "{u} {v}");
        }
    }

    /// Within its limits the head holds the pelvis near its place; the
    /// speed and acceleration read back from the cameras never exceed the
    /// limits, even where they bind and the skater gets ahead.
    #[test]
    fn the_head_keeps_its_limits_and_the_skater_in_place() {
        let cfg = CameraConfig::default();
        let start = rig(&cfg, 1, 0, 0.0, 0.0, 0.0).unwrap().cameras;
        let (pelvis, corners) = pass(13.0, 480);
        let dt = 1.0 / cfg.fps;
        for (t, free) in [
            (Tracking::default(), true),
            (
                Tracking {
                    max_speed_deg_s: 60.0,
                    max_accel_deg_s2: 120.0,
                    ..Default::default()
                },
                false,
            ),
        ] {
            let cams = follow(&cfg, &t, &start, &pelvis, &corners);
            assert_eq!(cams.len(), pelvis.len());
            for ci in 0..start.len() {
                let heads: Vec<(f64, f64, f64)> = cams.iter().map(|c| head_of(&cfg, &c[ci])).collect();
                let (mut vmax, mut amax, mut off) = (0.0f64, 0.0f64, 0.0f64);
                let mut prev_v = None;
                for f in 1..heads.len() {
                    let v = [heads[f].0 - heads[f - 1].0, heads[f].1 - heads[f - 1].1].map(|d| d / dt);
                    vmax = vmax.max(v[0].abs()).max(v[1].abs());
                    if let Some(pv) = prev_v {
                        let pv: [f64; 2] = pv;
                        amax = amax.max(((v[0] - pv[0]) / dt).abs()).max(((v[1] - pv[1]) / dt).abs());
                    }
                    prev_v = Some(v);
                    off = off.max(
                        cams[f][ci]
                            .project(pelvis[f])
                            .map_or(f64::INFINITY, |(u, v, _)| (u - 960.0).abs().max((v - 486.0).abs())),
                    );
                }
                let (vl, al) = (t.max_speed_deg_s.to_radians(), t.max_accel_deg_s2.to_radians());
                assert!(
                    vmax <= vl * (1.0 + 1e-9),
                    "speed {} > {}",
                    vmax.to_degrees(),
                    t.max_speed_deg_s
                );
                assert!(
                    amax <= al * (1.0 + 1e-6),
                    "accel {} > {}",
                    amax.to_degrees(),
                    t.max_accel_deg_s2
                );
                if free {
                    // Smooth: the flicker does not drive the head to its
                    // limits (followed raw, it does on every frame).
                    assert!(amax < 0.6 * al, "accel {}", amax.to_degrees());
                    // The fastest turn the pass needs is below the limit.
                    assert!(vmax > 0.7 * 13.0 / 5.0, "never turned fast: {}", vmax.to_degrees());
                    // Within a third of the sway (0.3 m at 5 m: 112 px),
                    // most of which the operator follows.
                    assert!(off < 40.0, "pelvis {off} px from its place");
                } else {
                    assert!(vmax > 0.99 * vl, "the limit never bound");
                    assert!(off > 200.0, "a slow head kept up: {off} px");
                }
            }
        }
    }

    #[test]
    fn the_zoom_holds_the_skaters_height() {
        let cfg = CameraConfig::default();
        let start = rig(&cfg, 1, 0, 0.0, 0.0, 0.0).unwrap().cameras;
        let (pelvis, corners) = pass(10.0, 480);
        let t = Tracking {
            zoom_height: Some(0.5),
            ..Default::default()
        };
        let cams = follow(&cfg, &t, &start, &pelvis, &corners);
        let dt = 1.0 / cfg.fps;
        let (mut worst, mut rate_max) = (0.0f64, 0.0f64);
        for f in 1..cams.len() {
            let h = height_px(&cams[f][0], &corners[f]);
            worst = worst.max((h / (0.5 * 1080.0) - 1.0).abs());
            let r = (cams[f][0].fx / cams[f - 1][0].fx).ln().abs() / dt;
            rate_max = rate_max.max(r);
        }
        assert!(worst < 0.1, "height off by {:.1} %", worst * 100.0);
        assert!(rate_max <= t.max_zoom_rate.ln() * (1.0 + 1e-9));
        let fs: Vec<f64> = cams.iter().map(|c| head_of(&cfg, &c[0]).2).collect();
        assert!(fs.iter().all(|&f| (18.0 - 1e-9..=300.0 + 1e-9).contains(&f)));
        // Far at the ends, near in the middle: the lens zooms in and out.
        assert!(
            fs[0] > 1.5 * fs[240] && fs[479] > 1.5 * fs[240],
            "{} {} {}",
            fs[0],
            fs[240],
            fs[479]
        );
    }

    #[test]
    fn the_same_trial_gives_the_same_cameras() {
        let cfg = CameraConfig::default();
        let start = rig(&cfg, 4, 0, 0.0, 0.0, 0.0).unwrap().cameras;
        let (pelvis, corners) = pass(12.0, 200);
        let t = Tracking {
            zoom_height: Some(0.4),
            ..Default::default()
        };
        assert_eq!(
            follow(&cfg, &t, &start, &pelvis, &corners),
            follow(&cfg, &t, &start, &pelvis, &corners)
        );
    }

    #[test]
    fn bad_settings_are_refused_by_name() {
        for (t, word) in [
            (
                Tracking {
                    place: [1.5, 0.5],
                    ..Default::default()
                },
                "place",
            ),
            (
                Tracking {
                    max_speed_deg_s: f64::NAN,
                    ..Default::default()
                },
                "max_speed_deg_s",
            ),
            (
                Tracking {
                    max_zoom_rate: 1.0,
                    ..Default::default()
                },
                "max_zoom_rate",
            ),
            (
                Tracking {
                    focal_range_mm: [50.0, 20.0],
                    ..Default::default()
                },
                "focal_range_mm",
            ),
            (
                Tracking {
                    zoom_height: Some(1.2),
                    ..Default::default()
                },
                "zoom_height",
            ),
        ] {
            let e = t.check().unwrap_err();
            assert!(e.contains(word), "{e}");
        }
        assert!(Tracking::default().check().is_ok());
    }
}
