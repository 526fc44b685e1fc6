//! What a real camera adds to the picture, each a switch recorded in the
//! labels: motion blur over the shutter's open time, vignetting, sensor
//! noise and the MP4 encoder's quality. Footage at 240 fps has all of them;
//! a network trained on clean renders meets them first in the field.
//!
//! Motion blur is exact in the sense the renderer can be: the skinned mesh
//! (and a tracking camera) at evenly spaced instants of the exposure, each
//! drawn as a frame, averaged in linear light in a fixed order. The number
//! of samples is odd, so the middle one is the frame's mid-exposure instant:
//! labels, depth, masks and visibility describe it, as they do without
//! blur. Vignetting and noise act on linear light after the average, noise
//! drawn from a stream seeded by the frame, camera and trial, so the same
//! seed gives the same bytes.

use super::camera_setups::Rig;
use super::texture::{srgb_fraction_to_linear, srgb_to_linear};
use super::Camera;
use crate::synth::rng::Rng;
use glam::{DQuat, DVec3};
use serde::{Deserialize, Serialize};

/// The capture effects; the defaults are a clean render (everything off)
/// and the MP4 quality odah always used.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Capture {
    /// How long the shutter stays open (s); 0: an instant, no blur. At most
    /// one frame's time (1 / fps).
    pub shutter_s: f64,
    /// Instants drawn over the open shutter: odd, so that one is the
    /// mid-exposure instant.
    pub blur_samples: u32,
    /// Light at the image's corners as a share of the centre's (1: none);
    /// the loss grows with the square of the distance from the principal
    /// point.
    pub vignetting: f64,
    /// Sensor noise: the standard deviation of Gaussian noise added to each
    /// channel in linear light, as a share of full scale (0: none).
    pub noise: f64,
    /// The H.264 encoder's constant rate factor for MP4s (0 lossless – 51).
    pub crf: u32,
}

impl Default for Capture {
    fn default() -> Self {
        Capture {
            shutter_s: 0.0,
            blur_samples: 9,
            vignetting: 1.0,
            noise: 0.0,
            crf: 18,
        }
    }
}

impl Capture {
    /// The ranges the numbers must lie in, for a camera at `fps`.
    pub fn check(&self, fps: f64) -> Result<(), String> {
        if !(self.shutter_s >= 0.0 && self.shutter_s <= 1.0 / fps + 1e-12) {
            return Err(format!(
                "'shutter_s' is {}; expected 0 (no blur) up to one frame's time, {:.6} s at {fps} fps",
                self.shutter_s,
                1.0 / fps
            ));
        }
        if self.blur_samples < 3 || self.blur_samples.is_multiple_of(2) || self.blur_samples > 255 {
            return Err(format!(
                "'blur_samples' is {}; expected an odd number from 3 to 255 (one sample is the \
                 mid-exposure instant the labels describe)",
                self.blur_samples
            ));
        }
        if !(self.vignetting > 0.0 && self.vignetting <= 1.0) {
            return Err(format!(
                "'vignetting' is {}; expected the corners' share of the centre's light, above 0 up to 1 (none)",
                self.vignetting
            ));
        }
        if !(self.noise >= 0.0 && self.noise <= 1.0) {
            return Err(format!(
                "'noise' is {}; expected a share of full scale from 0 (none) to 1",
                self.noise
            ));
        }
        if self.crf > 51 {
            return Err(format!("'crf' is {}; expected 0 to 51 (H.264)", self.crf));
        }
        Ok(())
    }

    /// Whether the shutter blurs.
    pub fn blurs(&self) -> bool {
        self.shutter_s > 0.0
    }

    /// Whether anything changes the rendered pixels.
    pub fn develops(&self) -> bool {
        self.blurs() || self.vignetting < 1.0 || self.noise > 0.0
    }

    /// The sample instants relative to the frame, in frames at `fps`:
    /// evenly spaced over the open shutter, centred on the frame.
    pub fn sample_offsets(&self, fps: f64) -> Vec<f64> {
        if !self.blurs() {
            return vec![0.0];
        }
        let k = self.blur_samples as usize;
        let open = self.shutter_s * fps;
        (0..k)
            .map(|i| (i as f64 - (k - 1) as f64 / 2.0) * open / k as f64)
            .collect()
    }

    /// What the labels record.
    pub fn to_json(&self, fps: f64) -> serde_json::Value {
        serde_json::json!({
            "shutter_s": self.shutter_s,
            "blur_samples": if self.blurs() { self.blur_samples } else { 1 },
            "sample_offsets_frames": self.sample_offsets(fps),
            "vignetting_corner_share": self.vignetting,
            "noise_sd_linear": self.noise,
            "mp4_crf": self.crf,
            "labels_at": "the mid-exposure instant (the frame's time); depth, masks and visibility too",
        })
    }
}

/// Pose and translation at fractional trial frame `t` (clamped to the
/// trial): each joint's rotation slerped between the neighbouring frames,
/// the translation interpolated linearly.
pub fn pose_at(poses: &[Vec<[f64; 3]>], transl: &[[f64; 3]], t: f64) -> (Vec<[f64; 3]>, [f64; 3]) {
    let last = poses.len().saturating_sub(1);
    let t = t.clamp(0.0, last as f64);
    let i = (t.floor() as usize).min(last);
    let w = t - i as f64;
    let j = (i + 1).min(last);
    if w == 0.0 || i == j {
        return (poses[i].clone(), transl[i]);
    }
    let pose = poses[i]
        .iter()
        .zip(&poses[j])
        .map(|(a, b)| {
            let (qa, qb) = (
                DQuat::from_scaled_axis(DVec3::from(*a)),
                DQuat::from_scaled_axis(DVec3::from(*b)),
            );
            qa.slerp(qb, w).to_scaled_axis().to_array()
        })
        .collect();
    let tr = std::array::from_fn(|k| transl[i][k] + w * (transl[j][k] - transl[i][k]));
    (pose, tr)
}

/// Camera `ci` of `rig` at fractional trial frame `t`: a static camera's
/// own; a tracking camera's head angles (pan, tilt) and focal length
/// interpolated between the neighbouring frames, on a level head as the
/// frames' own (its centre never moves).
pub fn camera_at(rig: &Rig, ci: usize, t: f64, frames: usize) -> Camera {
    if !rig.is_tracking() {
        return rig.camera(ci, 0).clone();
    }
    let last = frames.saturating_sub(1);
    let t = t.clamp(0.0, last as f64);
    let i = (t.floor() as usize).min(last);
    let w = t - i as f64;
    let (a, b) = (rig.camera(ci, i), rig.camera(ci, (i + 1).min(last)));
    if w == 0.0 {
        return a.clone();
    }
    use super::tracking::{angles, direction, unwrapped};
    let head = |c: &Camera| angles(DVec3::from(c.r[2]));
    let ((pa, qa), (pb, qb)) = (head(a), head(b));
    let pb = unwrapped(pb, pa);
    let (p, q) = (pa + w * (pb - pa), qa + w * (qb - qa));
    let eye = a.centre();
    let dir = direction(p, q);
    let fx = a.fx + w * (b.fx - a.fx);
    Camera {
        fx,
        fy: fx,
        cx: a.cx,
        cy: a.cy,
        ..Camera::look_at(eye, eye + dir, DVec3::Y, 1.0, 1.0, a.width, a.height)
    }
}

/// The linear-light sum of a frame's samples, added in the order given.
pub struct Exposure {
    sum: Vec<f32>,
    n: u32,
}

/// sRGB level → linear light, as f32 (a table: every sample decodes the same).
fn decode_table() -> &'static [f32; 256] {
    static TABLE: std::sync::OnceLock<[f32; 256]> = std::sync::OnceLock::new();
    TABLE.get_or_init(|| std::array::from_fn(|k| srgb_to_linear(k as u8) as f32))
}

impl Exposure {
    /// An empty exposure of `pixels` pixels.
    pub fn new(pixels: usize) -> Exposure {
        Exposure {
            sum: vec![0.0; pixels * 3],
            n: 0,
        }
    }

    /// Adds one sample (RGBA, sRGB).
    pub fn add(&mut self, rgba: &[u8]) {
        let lut = decode_table();
        for (s, p) in self.sum.chunks_exact_mut(3).zip(rgba.chunks_exact(4)) {
            for c in 0..3 {
                s[c] += lut[p[c] as usize];
            }
        }
        self.n += 1;
    }

    /// The mean of the samples, linear RGB.
    pub fn mean(self) -> Vec<f32> {
        let k = 1.0 / self.n.max(1) as f32;
        self.sum.into_iter().map(|v| v * k).collect()
    }
}

/// Linear RGB of an RGBA sRGB frame.
pub fn to_linear(rgba: &[u8]) -> Vec<f32> {
    let mut e = Exposure::new(rgba.len() / 4);
    e.add(rgba);
    e.mean()
}

/// The linear value at which each sRGB level ends: level k holds
/// [`thresholds`]`[k-1]` ≤ l < `[k]`, the midpoints between levels in sRGB
/// space, so encoding rounds to the nearest level exactly as rounding the
/// sRGB curve would.
fn thresholds() -> &'static [f32; 255] {
    static TABLE: std::sync::OnceLock<[f32; 255]> = std::sync::OnceLock::new();
    TABLE.get_or_init(|| std::array::from_fn(|k| srgb_fraction_to_linear((k as f64 + 0.5) / 255.0) as f32))
}

/// Vignetting, then noise, on linear RGB, encoded back to RGBA sRGB (alpha
/// 255). `stream` seeds the noise (a frame's and camera's own).
pub fn develop(linear: &mut [f32], cam: &Camera, capture: &Capture, seed: u64, stream: &[u64]) -> Vec<u8> {
    let (w, h) = (cam.width as usize, cam.height as usize);
    if capture.vignetting < 1.0 {
        // The farthest corner from the principal point gets `vignetting`.
        let corners = [(0.0, 0.0), (w as f64, 0.0), (0.0, h as f64), (w as f64, h as f64)];
        let r2max = corners
            .iter()
            .map(|(x, y)| (x - cam.cx).powi(2) + (y - cam.cy).powi(2))
            .fold(0.0, f64::max);
        let loss = 1.0 - capture.vignetting;
        for y in 0..h {
            for x in 0..w {
                let r2 = (x as f64 + 0.5 - cam.cx).powi(2) + (y as f64 + 0.5 - cam.cy).powi(2);
                let g = (1.0 - loss * r2 / r2max) as f32;
                for v in &mut linear[(y * w + x) * 3..(y * w + x) * 3 + 3] {
                    *v *= g;
                }
            }
        }
    }
    if capture.noise > 0.0 {
        let mut rng = Rng::new(seed, stream);
        let table = gaussian_table();
        let sd = capture.noise as f32;
        // Four draws from each 64 random bits.
        for chunk in linear.chunks_mut(4) {
            let bits = rng.next_u64();
            for (k, v) in chunk.iter_mut().enumerate() {
                *v += sd * table[((bits >> (16 * k)) & 0xFFFF) as usize];
            }
        }
    }
    let t = thresholds();
    let mut out = Vec::with_capacity(w * h * 4);
    for p in linear.chunks_exact(3) {
        for &v in p {
            out.push(t.partition_point(|&x| x <= v) as u8);
        }
        out.push(255);
    }
    out
}

/// The standard normal's quantiles at (i + ½) / 65536: indexed by 16
/// random bits, a draw from the normal distribution (to ±4.3 σ) at a
/// fraction of the cost of Box–Muller, which the noise of every channel of
/// every pixel of every frame would pay.
fn gaussian_table() -> &'static [f32; 65536] {
    static TABLE: std::sync::OnceLock<Box<[f32; 65536]>> = std::sync::OnceLock::new();
    TABLE.get_or_init(|| {
        let mut t = Box::new([0.0f32; 65536]);
        for (i, v) in t.iter_mut().enumerate() {
            *v = normal_quantile((i as f64 + 0.5) / 65536.0) as f32;
        }
        t
    })
}

/// The standard normal's quantile function (Acklam's rational
/// approximation, relative error below 1.2e-9).
fn normal_quantile(p: f64) -> f64 {
    const A: [f64; 6] = [
        -3.969_683_028_665_376e1,
        2.209_460_984_245_205e2,
        -2.759_285_104_469_687e2,
        1.383_577_518_672_69e2,
        -3.066_479_806_614_716e1,
        2.506_628_277_459_239,
    ];
    const B: [f64; 5] = [
        -5.447_609_879_822_406e1,
        1.615_858_368_580_409e2,
        -1.556_989_798_598_866e2,
        6.680_131_188_771_972e1,
        -1.328_068_155_288_572e1,
    ];
    const C: [f64; 6] = [
        -7.784_894_002_430_293e-3,
        -3.223_964_580_411_365e-1,
        -2.400_758_277_161_838,
        -2.549_732_539_343_734,
        4.374_664_141_464_968,
        2.938_163_982_698_783,
    ];
    const D: [f64; 4] = [
        7.784_695_709_041_462e-3,
        3.224_671_290_700_398e-1,
        2.445_134_137_142_996,
        3.754_408_661_907_416,
    ];
    let tail = |q: f64| {
        (((((C[0] * q + C[1]) * q + C[2]) * q + C[3]) * q + C[4]) * q + C[5])
            / ((((D[0] * q + D[1]) * q + D[2]) * q + D[3]) * q + 1.0)
    };
    if p < 0.02425 {
        tail((-2.0 * p.ln()).sqrt())
    } else if p > 1.0 - 0.02425 {
        -tail((-2.0 * (1.0 - p).ln()).sqrt())
    } else {
        let q = p - 0.5;
        let r = q * q;
        (((((A[0] * r + A[1]) * r + A[2]) * r + A[3]) * r + A[4]) * r + A[5]) * q
            / (((((B[0] * r + B[1]) * r + B[2]) * r + B[3]) * r + B[4]) * r + 1.0)
    }
}

/// A name's stream number for the noise (FNV-1a: stable across builds).
pub fn stream_of(name: &str) -> u64 {
    name.bytes().fold(0xcbf2_9ce4_8422_2325, |h, b| {
        (h ^ b as u64).wrapping_mul(0x1000_0000_01b3)
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn encoding_rounds_like_the_srgb_curve_and_undoes_decoding() {
        let lut = decode_table();
        let cam = Camera::look_at(DVec3::ZERO, DVec3::Z, DVec3::Y, 35.0, 36.0, 16, 16);
        let mut lin: Vec<f32> = (0..256 * 3).map(|i| lut[i / 3]).collect();
        lin.resize(16 * 16 * 3, 0.0);
        let out = develop(&mut lin, &cam, &Capture::default(), 1, &[]);
        for k in 0..256 {
            assert_eq!(out[k * 4] as usize, k, "level {k} does not survive decode + encode");
        }
        // Values between levels go to the nearer one on the sRGB curve.
        for &l in &[0.0001f64, 0.002, 0.01, 0.2, 0.5, 0.77, 0.999] {
            let mut one = vec![l as f32; 16 * 16 * 3];
            let got = develop(&mut one, &cam, &Capture::default(), 1, &[])[0];
            let want = crate::render::texture::linear_to_srgb(l).round() as u8;
            assert!(
                (got as i32 - want as i32).abs() <= 1 && got == want || (got as i32 - want as i32).abs() == 0,
                "{l}: {got} vs {want}"
            );
        }
    }

    #[test]
    fn the_gaussian_table_is_the_normal_distribution() {
        // Known quantiles of N(0, 1).
        for (p, z) in [
            (0.5, 0.0),
            (0.975, 1.959_963_984_540_054),
            (0.001, -3.090_232_306_167_813),
        ] {
            assert!((normal_quantile(p) - z).abs() < 1e-8, "{p}: {}", normal_quantile(p));
        }
        let t = gaussian_table();
        let mean = t.iter().map(|&v| v as f64).sum::<f64>() / 65536.0;
        let var = t.iter().map(|&v| (v as f64 - mean).powi(2)).sum::<f64>() / 65536.0;
        assert!(
            mean.abs() < 1e-6 && (var - 1.0).abs() < 1e-3,
            "mean {mean}, variance {var}"
        );
    }

    #[test]
    fn samples_are_centred_and_span_the_shutter() {
        let c = Capture {
            shutter_s: 1.0 / 480.0,
            blur_samples: 5,
            ..Default::default()
        };
        let o = c.sample_offsets(240.0);
        assert_eq!(o.len(), 5);
        assert_eq!(o[2], 0.0, "the middle sample is the frame");
        assert!((o[4] - o[0] - 0.5 * 4.0 / 5.0).abs() < 1e-12);
        assert!(c.check(240.0).is_ok());
        for bad in [
            Capture {
                shutter_s: 0.01,
                ..c.clone()
            },
            Capture {
                blur_samples: 4,
                ..c.clone()
            },
            Capture {
                vignetting: 0.0,
                ..c.clone()
            },
            Capture {
                noise: -0.1,
                ..c.clone()
            },
            Capture { crf: 60, ..c.clone() },
        ] {
            assert!(bad.check(240.0).is_err(), "{bad:?}");
        }
    }

    /// Halfway between two frames, a joint's rotation is the one halfway
    /// along the great circle (the same angle from both), the translation
    /// the midpoint; at whole frames the frame's own.
    #[test]
    fn sub_frame_poses_interpolate_between_frames() {
        let poses = vec![
            vec![[0.0, 0.0, 0.0], [0.3, 0.0, 0.0]],
            vec![[0.0, 0.8, 0.0], [0.3, 0.4, -0.2]],
        ];
        let transl = vec![[0.0, 1.0, 0.0], [0.1, 1.0, 0.2]];
        assert_eq!(pose_at(&poses, &transl, 1.0), (poses[1].clone(), transl[1]));
        let (p, t) = pose_at(&poses, &transl, 0.5);
        assert!((t[0] - 0.05).abs() < 1e-15 && (t[2] - 0.1).abs() < 1e-15);
        assert!((p[0][1] - 0.4).abs() < 1e-12, "{:?}", p[0]);
        for (j, r) in p.iter().enumerate() {
            let q = DQuat::from_scaled_axis(DVec3::from(*r));
            let (qa, qb) = (
                DQuat::from_scaled_axis(DVec3::from(poses[0][j])),
                DQuat::from_scaled_axis(DVec3::from(poses[1][j])),
            );
            assert!((q.angle_between(qa) - q.angle_between(qb)).abs() < 1e-12);
            assert!((q.angle_between(qa) * 2.0 - qa.angle_between(qb)).abs() < 1e-12);
        }
    }

    /// A tracking camera between frames: its own at whole frames; halfway,
    /// its axis about as far from both frames' (half their angle: the head
    /// turns by its angles, not along the great circle), the same centre,
    /// the mean focal length, level; a static camera never changes.
    #[test]
    fn cameras_between_frames_turn_halfway() {
        use crate::render::camera_setups::{bounds_corners, trial_rigs, CameraConfig};
        let cfg = CameraConfig {
            tracking: Some(crate::render::tracking::Tracking {
                zoom_height: Some(0.5),
                ..Default::default()
            }),
            ..Default::default()
        };
        let pelvis: Vec<DVec3> = (0..120).map(|f| DVec3::new(-6.0 + 0.05 * f as f64, 0.9, 0.0)).collect();
        let corners: Vec<Vec<DVec3>> = pelvis
            .iter()
            .map(|&p| bounds_corners(&[p - DVec3::new(0.5, 0.9, 0.3), p + DVec3::new(0.5, 0.7, 0.3)], 0.0))
            .collect();
        let rig = trial_rigs(&cfg, 1, [-6.0, 0.0], 0.0, &pelvis, &corners)
            .unwrap()
            .remove(0);
        assert_eq!(&camera_at(&rig, 0, 40.0, 120), rig.camera(0, 40));
        let (a, b, m) = (rig.camera(0, 40), rig.camera(0, 41), camera_at(&rig, 0, 40.5, 120));
        let axis = |c: &Camera| DVec3::from(c.r[2]);
        let (da, db) = (axis(&m).angle_between(axis(a)), axis(&m).angle_between(axis(b)));
        let ab = axis(a).angle_between(axis(b));
        assert!(
            da > 0.0 && (da - db).abs() < 1e-3 * ab && (da + db - ab).abs() < 1e-3 * ab,
            "{da} {db} {ab}"
        );
        assert!((m.centre() - a.centre()).length() < 1e-9);
        assert!((m.fx - 0.5 * (a.fx + b.fx)).abs() < 1e-9 && a.fx != b.fx);
        // Still a rotation, and level (no roll): x has no vertical part.
        let x = DVec3::from(m.r[0]);
        assert!((x.length() - 1.0).abs() < 1e-12 && x.y.abs() < 1e-9);
        let still = trial_rigs(&CameraConfig::default(), 1, [-6.0, 0.0], 0.0, &pelvis, &corners).unwrap();
        assert_eq!(&camera_at(&still[0], 1, 3.3, 120), still[0].camera(1, 0));
    }

    /// Vignetting leaves the centre and darkens the farthest corner to its
    /// share; noise has the configured spread, is the same for the same
    /// stream and differs between streams.
    #[test]
    fn vignetting_and_noise_do_what_they_say() {
        let cam = Camera::look_at(DVec3::ZERO, DVec3::Z, DVec3::Y, 35.0, 36.0, 64, 36);
        let grey = vec![0.5f32; 64 * 36 * 3];
        let c = Capture {
            vignetting: 0.5,
            ..Default::default()
        };
        let out = develop(&mut grey.clone(), &cam, &c, 1, &[]);
        let lin = |x: usize, y: usize| srgb_to_linear(out[(y * 64 + x) * 4]);
        assert!((lin(32, 18) - 0.5).abs() < 0.01);
        assert!((lin(0, 0) - 0.25).abs() < 0.01, "corner {}", lin(0, 0));
        let n = Capture {
            noise: 0.02,
            ..Default::default()
        };
        let a = develop(&mut grey.clone(), &cam, &n, 7, &[1, 2]);
        let b = develop(&mut grey.clone(), &cam, &n, 7, &[1, 2]);
        let other = develop(&mut grey.clone(), &cam, &n, 7, &[1, 3]);
        assert_eq!(a, b);
        assert_ne!(a, other);
        let d: Vec<f64> = a
            .chunks_exact(4)
            .flat_map(|p| p[..3].iter().map(|&v| srgb_to_linear(v) - 0.5).collect::<Vec<_>>())
            .collect();
        let mean = d.iter().sum::<f64>() / d.len() as f64;
        let sd = (d.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / d.len() as f64).sqrt();
        assert!(mean.abs() < 0.002 && (sd - 0.02).abs() < 0.002, "mean {mean}, sd {sd}");
    }
}
