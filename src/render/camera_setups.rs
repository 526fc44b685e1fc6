//! The method's on-rink camera set-ups, placed as rigs along the straight.
//!
//! World frame: OpenSim's ground, as the synthetic trials and the method's
//! capture use it — x along the straight in the skating direction, y up, z to
//! the skater's right. The lane is the line the skater's pelvis follows.
//!
//! The four set-ups (the method's §2.5, Fig. 4):
//! 1. two horizontal side views, one on each side of the lane;
//! 2. two oblique side views, each turned 45° towards the oncoming skater;
//! 3. a front view from the curve beyond the straight, facing along it
//!    (120 mm), and a side view (35 mm);
//! 4. four oblique side views, two per side, facing each other in pairs.
//!
//! Cameras stand 1 m high; side cameras 5 m from the lane, which is what the
//! method's "one pixel ≈ 0.267 cm" at 1920 px across a 35 mm / 36 mm lens
//! implies (1920 × 2.67 mm = 5.1 m of lane in view at 5.0 m). One rig of a
//! set-up covers one camera's width of the straight; rigs repeat along the
//! path (the method's Fig. 5) so that every part of it is seen.

use super::tracking::{follow, height_px, Tracking};
use super::Camera;
use crate::{Error, Result};
use glam::DVec3;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// Everything that places and configures the cameras; the defaults are the
/// method's.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CameraConfig {
    /// Which of the method's set-ups (1–4) a configuration file describes,
    /// for `odah render --setup FILE`.
    pub setup: Option<u8>,
    /// Camera height above the ice (m).
    pub height_m: f64,
    /// Height of the point the cameras aim at (m): the crouched skater's middle.
    pub aim_height_m: f64,
    /// Distance of side cameras from the lane (m).
    pub side_distance_m: f64,
    /// Side-camera focal length (mm).
    pub side_focal_mm: f64,
    /// Front-camera focal length (mm).
    pub front_focal_mm: f64,
    /// Distance of the front camera ahead of its rig's centre (m); absent:
    /// where the method puts it, "outside at the curve, facing the straight"
    /// — on the lane's line beyond the end of the straight, in the curve
    /// between the outer lane and the padding (see [`front_eye_x`]), the
    /// same place for every rig along the straight.
    pub front_distance_m: Option<f64>,
    /// Sensor width (mm), fitted to the image width (Blender's "sensor fit").
    pub sensor_mm: f64,
    /// Image width (px).
    pub width: u32,
    /// Image height (px).
    pub height: u32,
    /// Frames per second.
    pub fps: f64,
    /// Turn of the oblique cameras from the lane's normal (degrees).
    pub oblique_deg: f64,
    /// Rig spacing along the straight (m); `None`: a side camera's field of
    /// view at the lane less `margin_m`, so consecutive rigs overlap by the
    /// skater's length.
    pub rig_spacing_m: Option<f64>,
    /// Skater bounds are grown by this much (m) around the skeleton's
    /// markers and joints for the visibility test (the flesh and the blades).
    pub margin_m: f64,
    /// Cameras that pan (and optionally zoom) to follow the skater instead
    /// of the method's static ones: one rig per trial at the middle of the
    /// skater's path, each camera where its set-up puts it.
    pub tracking: Option<Tracking>,
}

impl Default for CameraConfig {
    fn default() -> Self {
        CameraConfig {
            setup: None,
            height_m: 1.0,
            aim_height_m: 0.8,
            side_distance_m: 5.0,
            side_focal_mm: 35.0,
            front_focal_mm: 120.0,
            front_distance_m: None,
            sensor_mm: 36.0,
            width: 1920,
            height: 1080,
            fps: 240.0,
            oblique_deg: 45.0,
            rig_spacing_m: None,
            margin_m: 0.25,
            tracking: None,
        }
    }
}

/// The largest image side a camera may have: what lavapipe and desktop GPUs
/// allow for a 2D image (Vulkan's `maxImageDimension2D`).
pub const MAX_IMAGE_SIDE: u32 = 16_384;

impl CameraConfig {
    /// Reads a JSON file; absent fields keep the method's values.
    pub fn load(path: &Path) -> Result<CameraConfig> {
        let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
        let c: CameraConfig = serde_json::from_str(&text)
            .map_err(|e| Error::format(path, format!("camera set-up (line {}): {e}", e.line())))?;
        c.check().map_err(|m| Error::format(path, m))?;
        Ok(c)
    }

    /// The ranges a camera set-up's numbers must lie in, whatever file they
    /// came from (a set-up JSON, a pipeline's `[cameras]`).
    pub fn check(&self) -> std::result::Result<(), String> {
        for (n, v) in [
            ("height_m", self.height_m),
            ("aim_height_m", self.aim_height_m),
            ("margin_m", self.margin_m),
            ("rig_spacing_m", self.rig_spacing_m.unwrap_or(1.0)),
        ] {
            if !v.is_finite() {
                return Err(format!("'{n}' is {v}; expected a finite number"));
            }
        }
        if self.rig_spacing_m.is_some_and(|v| v <= 0.0) {
            return Err("'rig_spacing_m' must be positive".into());
        }
        if self.width > MAX_IMAGE_SIDE || self.height > MAX_IMAGE_SIDE {
            return Err(format!(
                "'width' × 'height' is {} × {}; each side may be at most {MAX_IMAGE_SIDE} pixels \
                 (the image size Vulkan devices support)",
                self.width, self.height
            ));
        }
        let pos = [
            ("side_distance_m", self.side_distance_m),
            ("side_focal_mm", self.side_focal_mm),
            ("front_focal_mm", self.front_focal_mm),
            ("front_distance_m", self.front_distance_m.unwrap_or(1.0)),
            ("sensor_mm", self.sensor_mm),
            ("fps", self.fps),
        ];
        for (n, v) in pos {
            if !(v > 0.0 && v.is_finite()) {
                return Err(format!("'{n}' is {v}; expected a positive number"));
            }
        }
        if self.width == 0 || self.height == 0 {
            return Err("'width' and 'height' must be positive".into());
        }
        if let Some(n) = self.setup {
            if !(1..=4).contains(&n) {
                return Err(format!("'setup' is {n}; expected 1, 2, 3 or 4"));
            }
        }
        if !(0.0..90.0).contains(&self.oblique_deg) {
            return Err(format!("'oblique_deg' is {}; expected 0 to 90", self.oblique_deg));
        }
        if let Some(t) = &self.tracking {
            t.check()?;
        }
        Ok(())
    }

    /// Horizontal field of view of a side camera at the lane (m).
    pub fn side_coverage_m(&self) -> f64 {
        self.side_distance_m * self.sensor_mm / self.side_focal_mm
    }

    fn spacing(&self) -> f64 {
        self.rig_spacing_m
            .unwrap_or_else(|| (self.side_coverage_m() - 2.0 * self.margin_m - 1.0).max(0.5))
    }
}

/// One camera of a rig, with the name its video and calibration carry.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct NamedCamera {
    /// View name: L / R for the sides, F for the front, a–d for set-up 4.
    pub name: String,
    /// The camera.
    pub camera: Camera,
}

/// The cameras of one set-up at one station along the straight.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Rig {
    /// Set-up number (1–4).
    pub setup: u8,
    /// Index along the straight.
    pub index: usize,
    /// x of the station (m).
    pub station_x: f64,
    /// Its cameras (a tracking rig's as they stand at the trial's first
    /// frame).
    pub cameras: Vec<NamedCamera>,
    /// A tracking rig's cameras at every trial frame, `[frame][camera]`;
    /// empty for a static rig.
    #[serde(skip)]
    pub track: Vec<Vec<Camera>>,
    /// A clip lasts while every camera sees the skater at least this tall
    /// (px).
    pub min_height_px: f64,
}

impl Rig {
    /// Camera `ci` at trial frame `f`.
    pub fn camera(&self, ci: usize, f: usize) -> &Camera {
        match self.track.get(f) {
            Some(cams) => &cams[ci],
            None => &self.cameras[ci].camera,
        }
    }

    /// Whether the cameras follow the skater.
    pub fn is_tracking(&self) -> bool {
        !self.track.is_empty()
    }

    /// The rig's folder in a set-up's: `rigKK` along the straight for the
    /// method's static rigs, `trackKK` for tracking ones, so that both kinds
    /// can share a dataset.
    pub fn folder(&self) -> String {
        let kind = if self.is_tracking() { "track" } else { "rig" };
        format!("{kind}{:02}", self.index)
    }

    /// Whether every camera sees the whole skater (`corners`) at frame `f`,
    /// at least [`Rig::min_height_px`] tall.
    pub fn sees(&self, f: usize, corners: &[DVec3]) -> bool {
        (0..self.cameras.len()).all(|ci| {
            let c = self.camera(ci, f);
            sees_all(c, corners) && (self.min_height_px <= 0.0 || height_px(c, corners) >= self.min_height_px)
        })
    }
}

/// The method's set-up names, for tables.
pub const SETUP_NAMES: [&str; 4] = [
    "two horizontal side views",
    "two oblique side views",
    "front & side views",
    "four oblique side views",
];

/// Radius about the curve's centre at which the method's front camera stands
/// (m): 1.5 m outside the outer lane, 1.1 m inside the padding, so that the
/// 1.2 m boards do not hide the ice from a camera 1 m high.
pub const FRONT_RADIUS_M: f64 = super::rink::CURVE_RADIUS_M + 2.0 * super::rink::LANE_M + 1.5;

/// x of the method's front camera for a straight centred on `straight_mid_x`
/// (the rink is laid out that way around the skater's path): on the lane's
/// line (which runs 2 m outside the inner lane's inner edge, so 28 m from the
/// curve's centre) at [`FRONT_RADIUS_M`] from the curve's centre beyond the
/// straight's end in the skating direction — 21.8 m past the end.
pub fn front_eye_x(straight_mid_x: f64) -> f64 {
    use super::rink::{CURVE_RADIUS_M, LANE_M, STRAIGHT_M};
    let off = 0.5 * LANE_M + CURVE_RADIUS_M;
    straight_mid_x + 0.5 * STRAIGHT_M + (FRONT_RADIUS_M * FRONT_RADIUS_M - off * off).sqrt()
}

/// The cameras of set-up `setup` at station x on a lane at `lane_z`, on a
/// straight centred on `straight_mid_x` (where set-up 3's front camera stands
/// unless `front_distance_m` places it relative to the station).
pub fn rig(
    cfg: &CameraConfig,
    setup: u8,
    index: usize,
    station_x: f64,
    lane_z: f64,
    straight_mid_x: f64,
) -> Result<Rig> {
    rig_placed(cfg, setup, index, station_x, lane_z, straight_mid_x, false)
}

/// [`rig`], the oblique cameras `side_distance_m` from the station
/// (`from_lane` false: the method's) or from the lane (true: a tracking
/// rig's, see [`trial_rigs`]).
fn rig_placed(
    cfg: &CameraConfig,
    setup: u8,
    index: usize,
    station_x: f64,
    lane_z: f64,
    straight_mid_x: f64,
    from_lane: bool,
) -> Result<Rig> {
    let target = DVec3::new(station_x, cfg.aim_height_m, lane_z);
    let d = cfg.side_distance_m;
    let side = |name: &str, s: f64, turn_deg: f64| {
        // s = −1: the skater's left (−z), +1: right. turn > 0: ahead (+x).
        let a = turn_deg.to_radians();
        let d = if from_lane { d / a.cos() } else { d };
        let eye = DVec3::new(station_x + d * a.sin(), cfg.height_m, lane_z + s * d * a.cos());
        NamedCamera {
            name: name.to_string(),
            camera: Camera::look_at(
                eye,
                target,
                DVec3::Y,
                cfg.side_focal_mm,
                cfg.sensor_mm,
                cfg.width,
                cfg.height,
            ),
        }
    };
    let o = cfg.oblique_deg;
    let cameras = match setup {
        1 => vec![side("L", -1.0, 0.0), side("R", 1.0, 0.0)],
        2 => vec![side("L", -1.0, o), side("R", 1.0, o)],
        3 => {
            let x = match cfg.front_distance_m {
                Some(d) => station_x + d,
                None => front_eye_x(straight_mid_x),
            };
            let eye = DVec3::new(x, cfg.height_m, lane_z);
            let front = NamedCamera {
                name: "F".into(),
                camera: Camera::look_at(
                    eye,
                    target,
                    DVec3::Y,
                    cfg.front_focal_mm,
                    cfg.sensor_mm,
                    cfg.width,
                    cfg.height,
                ),
            };
            vec![front, side("L", -1.0, 0.0)]
        }
        4 => vec![
            side("a", -1.0, o),
            side("b", -1.0, -o),
            side("c", 1.0, o),
            side("d", 1.0, -o),
        ],
        n => return Err(Error::Invalid(format!("camera set-up {n}: expected 1, 2, 3 or 4"))),
    };
    Ok(Rig {
        setup,
        index,
        station_x,
        cameras,
        track: Vec::new(),
        min_height_px: 0.0,
    })
}

/// The rigs of a set-up for one trial: the method's static rigs along the
/// skater's path ([`rigs_along`]), or with `cfg.tracking` one rig at the
/// path's middle whose cameras follow `pelvis` (per frame; `corners`: the
/// skater's bounds per frame). A tracking rig's side cameras all stand
/// `side_distance_m` from the lane, the oblique ones that far along the
/// boards from the middle that they see it at `oblique_deg`: a static
/// oblique camera stands `side_distance_m` from its station, nearer the
/// lane (3.5 m at 45°), where a camera that turns to the passing skater
/// would see a crouched skater taller than its image.
pub fn trial_rigs(
    cfg: &CameraConfig,
    setup: u8,
    x_range: [f64; 2],
    lane_z: f64,
    pelvis: &[DVec3],
    corners: &[Vec<DVec3>],
) -> Result<Vec<Rig>> {
    let Some(t) = &cfg.tracking else {
        return rigs_along(cfg, setup, x_range, lane_z);
    };
    let mid = 0.5 * (x_range[0] + x_range[1]);
    let mut r = rig_placed(cfg, setup, 0, mid, lane_z, mid, true)?;
    r.track = follow(cfg, t, &r.cameras, pelvis, corners);
    if let Some(first) = r.track.first() {
        for (nc, c) in r.cameras.iter_mut().zip(first) {
            nc.camera = c.clone();
        }
    }
    r.min_height_px = t.min_height_px;
    Ok(vec![r])
}

/// Rigs of a set-up along the part of the straight the skater covers
/// (`x_range` of the pelvis), spaced so that consecutive rigs overlap.
pub fn rigs_along(cfg: &CameraConfig, setup: u8, x_range: [f64; 2], lane_z: f64) -> Result<Vec<Rig>> {
    let s = cfg.spacing();
    let len = (x_range[1] - x_range[0]).max(0.0);
    let n = ((len / s).ceil() as usize).max(1);
    // Centre the stations on the path.
    let first = 0.5 * (x_range[0] + x_range[1]) - 0.5 * (n - 1) as f64 * s;
    (0..n)
        .map(|i| {
            rig(
                cfg,
                setup,
                i,
                first + i as f64 * s,
                lane_z,
                0.5 * (x_range[0] + x_range[1]),
            )
        })
        .collect()
}

/// Whether every point projects inside the image, in front of the camera.
pub fn sees_all(cam: &Camera, pts: &[DVec3]) -> bool {
    pts.iter().all(|&p| {
        cam.project(p)
            .is_some_and(|(u, v, _)| u >= 0.0 && v >= 0.0 && u <= cam.width as f64 && v <= cam.height as f64)
    })
}

/// The eight corners of the axis-aligned box around `pts`, grown by `m`.
pub fn bounds_corners(pts: &[DVec3], m: f64) -> Vec<DVec3> {
    let lo = pts.iter().fold(DVec3::splat(f64::INFINITY), |a, &p| a.min(p)) - DVec3::splat(m);
    let hi = pts.iter().fold(DVec3::splat(f64::NEG_INFINITY), |a, &p| a.max(p)) + DVec3::splat(m);
    (0..8)
        .map(|i| {
            DVec3::new(
                if i & 1 == 0 { lo.x } else { hi.x },
                if i & 2 == 0 { lo.y } else { hi.y },
                if i & 4 == 0 { lo.z } else { hi.z },
            )
        })
        .collect()
}

/// The longest run of frames in which every camera of the rig sees the
/// whole skater (`corners[f]`; a tracking rig's at least its minimum
/// height): the rig's one video. `None` if no frame.
pub fn visible_span(rig: &Rig, corners: &[Vec<DVec3>]) -> Option<(usize, usize)> {
    let mut best: Option<(usize, usize)> = None;
    let mut start = None;
    for (f, c) in corners.iter().enumerate() {
        let ok = rig.sees(f, c);
        match (ok, start) {
            (true, None) => start = Some(f),
            (false, Some(s)) => {
                if best.is_none_or(|(a, b)| f - s > b - a) {
                    best = Some((s, f));
                }
                start = None;
            }
            _ => {}
        }
    }
    if let Some(s) = start {
        let f = corners.len();
        if best.is_none_or(|(a, b)| f - s > b - a) {
            best = Some((s, f));
        }
    }
    best
}

/// Pose2Sim's calibration world is Z up: its triangulation turns every
/// point it writes with `zup2yup` ((X, Y, Z) → (Y, Z, X)). The world the
/// calibration is written in is therefore OpenSim's ground turned by
/// `p_z = P·p` with `P = [[0,0,1],[1,0,0],[0,1,0]]` (X_z = z, Y_z = x, Z_z =
/// y: height on Z), so that Pose2Sim's TRC comes out in OpenSim's frame.
pub const POSE2SIM_FROM_OPENSIM: [[f64; 3]; 3] = [[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]];

/// A Pose2Sim calibration file for a rig, in Pose2Sim's Z-up world
/// ([`POSE2SIM_FROM_OPENSIM`]): per camera its size, K, zero distortion,
/// rotation (Rodrigues vector, world → camera) and translation (m). A camera
/// `x_cam = R·p + t` in OpenSim's ground is `x_cam = (R·Pᵀ)·p_z + t` there:
/// the rotation's columns are permuted and the translation is unchanged.
/// The cameras are those of trial frame `f` (any frame of a static rig).
pub fn pose2sim_toml(rig: &Rig, f: usize) -> String {
    let p = POSE2SIM_FROM_OPENSIM;
    let pt = glam::DMat3::from_cols(p[0].into(), p[1].into(), p[2].into());
    let mut s = String::from(
        "# Pose2Sim's world, Z up: (X, Y, Z) = (z, x, y) of OpenSim's ground (y up).\n\
         # Pose2Sim's triangulation turns its output back (zup2yup), so its TRC is in OpenSim's frame.\n\n",
    );
    for (ci, nc) in rig.cameras.iter().enumerate() {
        let c = rig.camera(ci, f);
        let r = glam::DMat3::from_cols(c.r[0].into(), c.r[1].into(), c.r[2].into()).transpose();
        let rv = crate::fit::log_rotation(r * pt);
        s += &format!(
            "[{name}]\nname = \"{name}\"\nsize = [ {w}.0, {h}.0]\nmatrix = [ [ {fx:?}, 0.0, {cx:?}], [ 0.0, {fy:?}, {cy:?}], [ 0.0, 0.0, 1.0]]\n\
             distortions = [ 0.0, 0.0, 0.0, 0.0]\nrotation = [ {r0:?}, {r1:?}, {r2:?}]\ntranslation = [ {t0:?}, {t1:?}, {t2:?}]\nfisheye = false\n\n",
            name = nc.name,
            w = c.width,
            h = c.height,
            fx = c.fx,
            fy = c.fy,
            cx = c.cx,
            cy = c.cy,
            r0 = rv.x,
            r1 = rv.y,
            r2 = rv.z,
            t0 = c.t[0],
            t1 = c.t[1],
            t2 = c.t[2],
        );
    }
    s += "[metadata]\nadjusted = false\nerror = 0.0\n";
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn side_camera_frames_the_lane_as_the_method_says() {
        let cfg = CameraConfig::default();
        // 36/35 × 5 m of lane in view: 2.67 mm per pixel, the method's 0.267 cm.
        assert!((cfg.side_coverage_m() / 1920.0 * 1000.0 - 2.68).abs() < 0.02);
        let r = rig(&cfg, 1, 0, 10.0, 0.5, 10.0).unwrap();
        let l = &r.cameras[0].camera;
        let (u, v, z) = l.project(DVec3::new(10.0, 0.8, 0.5)).unwrap();
        assert!((u - 960.0).abs() < 1e-6 && (v - 540.0).abs() < 1e-6);
        assert!((z - (5.0f64 * 5.0 + 0.2 * 0.2).sqrt()).abs() < 1e-9);
        // The left camera stands on the skater's left (−z), 1 m high.
        let c = l.centre();
        assert!((c.z - (0.5 - 5.0)).abs() < 1e-9 && (c.y - 1.0).abs() < 1e-12);
        // Seen from the skater's left, the skater moves leftwards in the image.
        let (u2, _, _) = l.project(DVec3::new(11.0, 0.8, 0.5)).unwrap();
        assert!(u2 < u);
    }

    #[test]
    fn every_setup_has_its_views_and_obliques_face_the_skater() {
        let cfg = CameraConfig::default();
        let n: Vec<usize> = (1..=4)
            .map(|s| rig(&cfg, s, 0, 0.0, 0.0, 0.0).unwrap().cameras.len())
            .collect();
        assert_eq!(n, [2, 2, 2, 4]);
        let r2 = rig(&cfg, 2, 0, 0.0, 0.0, 0.0).unwrap();
        for nc in &r2.cameras {
            // Ahead of the station, looking back at 45°.
            let c = nc.camera.centre();
            assert!(c.x > 3.0 && (c.x - c.z.abs()).abs() < 1e-9);
        }
        let r3 = rig(&cfg, 3, 0, 0.0, 0.0, 0.0).unwrap();
        assert_eq!(r3.cameras[0].name, "F");
        assert!((r3.cameras[0].camera.fx - 120.0 / 36.0 * 1920.0).abs() < 1e-9);
        assert!(rig(&cfg, 5, 0, 0.0, 0.0, 0.0).is_err());
    }

    /// Set-up 3's front camera stands where the method says, outside at the
    /// curve facing the straight: beyond the straight's end, between the
    /// outer lane and the padding, with nothing of the rink between it and
    /// the skater, and it frames a skater anywhere along the straight.
    #[test]
    fn front_camera_stands_in_the_curve_and_sees_the_whole_straight() {
        use crate::render::rink::{CURVE_RADIUS_M, LANE_M, STRAIGHT_M};
        let cfg = CameraConfig::default();
        let (mid, lane) = (20.0, 0.5);
        let xe = mid + 0.5 * STRAIGHT_M;
        let centre = DVec3::new(xe, 0.0, lane - 0.5 * LANE_M - CURVE_RADIUS_M);
        let flat = |p: DVec3| DVec3::new(p.x, 0.0, p.z);
        for station in [mid - 50.0, mid, mid + 50.0] {
            let r = rig(&cfg, 3, 0, station, lane, mid).unwrap();
            let eye = r.cameras[0].camera.centre();
            assert!(eye.x > xe + 20.0, "front camera at x {} (straight ends at {xe})", eye.x);
            let radius = (flat(eye) - centre).length();
            let outer_lane = CURVE_RADIUS_M + 2.0 * LANE_M;
            assert!(
                radius > outer_lane + 1.0 && radius < outer_lane + 3.0 - 0.4,
                "front camera {radius} m from the curve's centre"
            );
            // The sight line to the skater stays inside the boards' radius.
            let skater = DVec3::new(station, 0.8, lane);
            for k in 0..=100 {
                let p = eye + (skater - eye) * (k as f64 / 100.0);
                if p.x > xe {
                    assert!(
                        (flat(p) - centre).length() < outer_lane + 2.6,
                        "sight line crosses the padding"
                    );
                }
            }
            let pts: Vec<DVec3> = [0.0, 1.8]
                .iter()
                .flat_map(|&y| [-0.6, 0.6].map(|dx| DVec3::new(station + dx, y, lane)))
                .collect();
            assert!(
                sees_all(&r.cameras[0].camera, &pts),
                "front camera misses a skater at x {station}"
            );
        }
        // A fixed distance ahead of the station, when configured.
        let near = CameraConfig {
            front_distance_m: Some(14.0),
            ..Default::default()
        };
        let r = rig(&near, 3, 0, 5.0, lane, mid).unwrap();
        assert!((r.cameras[0].camera.centre().x - 19.0).abs() < 1e-9);
    }

    #[test]
    fn rigs_cover_the_path_and_spans_follow_the_skater() {
        let cfg = CameraConfig::default();
        let rigs = rigs_along(&cfg, 1, [0.0, 40.0], 0.0).unwrap();
        assert!(rigs.len() >= 10);
        let span = rigs[1].station_x - rigs[0].station_x;
        assert!(span < cfg.side_coverage_m());
        // A skater box moving at 12 m/s past the stations: each rig sees it
        // for a contiguous run of frames around its station.
        let corners: Vec<Vec<DVec3>> = (0..800)
            .map(|f| {
                let x = f as f64 * 12.0 / 240.0;
                bounds_corners(&[DVec3::new(x - 0.5, 0.0, -0.3), DVec3::new(x + 0.5, 1.4, 0.3)], 0.0)
            })
            .collect();
        for r in &rigs {
            let (a, b) = visible_span(r, &corners).expect("seen");
            let mid = 0.5 * (a + b) as f64 * 12.0 / 240.0;
            assert!(
                (mid - r.station_x).abs() < 0.3,
                "rig at {} seen around {mid}",
                r.station_x
            );
        }
    }

    #[test]
    fn pose2sim_calibration_lists_every_camera() {
        let r = rig(&CameraConfig::default(), 4, 0, 0.0, 0.0, 0.0).unwrap();
        let t = pose2sim_toml(&r, 0);
        for n in ["[a]", "[b]", "[c]", "[d]", "[metadata]"] {
            assert!(t.contains(n), "{n}");
        }
        assert!(t.contains("size = [ 1920.0, 1080.0]"));
    }
}
