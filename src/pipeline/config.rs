//! `odah pipeline`'s configuration file (TOML). Every table and field is
//! optional except where the study comes from; absent ones take the method's
//! values. Relative paths resolve against the configuration file's folder.

use crate::render::camera_setups::CameraConfig;
use crate::synth::study::StudyConfig;
use crate::{Error, Result};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// The whole configuration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(default, deny_unknown_fields)]
pub struct PipelineConfig {
    /// Where the marker trials come from.
    pub study: StudySource,
    /// Stage 1: cleaning and selection.
    pub stage1: Stage1,
    /// Stage 2: the body fit.
    pub stage2: Stage2,
    /// Stage 3: set-ups and what to render.
    pub stage3: Stage3,
    /// The cameras (the fields of `odah render --config`).
    pub cameras: CameraConfig,
    /// Stage 4's baseline estimator.
    pub baseline: Baseline,
}

/// Exactly one of a study folder or a synthetic study.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(default, deny_unknown_fields)]
pub struct StudySource {
    /// A folder laid out like `odah synth`'s: `ik_setup.xml`, and one folder
    /// per subject with `<S>_scale_setup.xml`, `<S>_static.trc` and the
    /// dynamic trials (`*.trc`).
    pub dir: Option<PathBuf>,
    /// Generate a synthetic study (the fields of `odah synth`) into `input/`.
    pub synthetic: Option<StudyConfig>,
}

/// Stage 1 settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Stage1 {
    /// Cleaning thresholds (JSON, as `odah clean --config`).
    pub clean: Option<PathBuf>,
    /// Selection limits (JSON, as `odah select --limits`).
    pub limits: Option<PathBuf>,
    /// The method's systematic-error correction: move model markers that sit
    /// at a constant offset across all of a subject's cleaned trials before
    /// the final IK.
    pub systematic: bool,
    /// Its thresholds (JSON, the fields of `SystematicConfig`).
    pub systematic_config: Option<PathBuf>,
    /// Solve the selection's IK on the device (`odah ik --gpu`) instead of
    /// the f64 CPU path.
    pub gpu: bool,
}

impl Default for Stage1 {
    fn default() -> Self {
        Stage1 {
            clean: None,
            limits: None,
            systematic: true,
            systematic_config: None,
            gpu: false,
        }
    }
}

/// Stage 2 settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Stage2 {
    /// Body model: `default` or an SMPL-X layout .npz.
    pub body: String,
    /// LM iterations per frame.
    pub iterations: usize,
    /// Marker centres' height above the skin (m), as `odah fit
    /// --distance-from-skin`; absent: measured per marker.
    pub distance_from_skin: Option<f64>,
}

impl Default for Stage2 {
    fn default() -> Self {
        Stage2 {
            body: "default".into(),
            iterations: crate::fit::FitSettings::default().iterations,
            distance_from_skin: None,
        }
    }
}

/// Stage 3 settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Stage3 {
    /// Set-ups to render (1–4).
    pub setups: Vec<u8>,
    /// What to write: rgb, png, mp4, depth, depth16, seg, bbox, flow (as
    /// `odah render --outputs`).
    pub outputs: Vec<String>,
    /// MSAA samples per pixel.
    pub msaa: u32,
    /// Seed of each trial's appearance (recorded in labels.json).
    pub seed: u64,
    /// What of the look to draw: "full", "plain", or a comma-separated
    /// list of face, suit, specular, relief, arena, reflection, soft-shadow
    /// (as `odah render --look`).
    pub look: String,
    /// The body's own texture image (PNG or JPEG), painted at the `[stage2]
    /// body`'s texture coordinates (`vt`, `ft`) instead of the drawn suit.
    pub texture: Option<PathBuf>,
    /// Render only trial frames `[a, b)` (a quick look at a big study).
    pub frames: Option<[usize; 2]>,
    /// Also export every two-camera rig in the layout of the method's
    /// two-view kinematics network (Lin et al. 2024) under
    /// `stage3/two_view/`: 60 fps videos and camera_info.npy. Needs ffmpeg.
    pub two_view: bool,
    /// Motion blur, vignetting, sensor noise and the MP4 encoder's quality
    /// (`[stage3.capture]`; as `odah render --shutter` etc.).
    pub capture: crate::render::capture::Capture,
}

impl Default for Stage3 {
    fn default() -> Self {
        Stage3 {
            setups: vec![1, 2, 3, 4],
            outputs: vec!["rgb".into()],
            msaa: 4,
            seed: 1,
            look: "full".into(),
            texture: None,
            frames: None,
            two_view: false,
            capture: Default::default(),
        }
    }
}

impl Stage3 {
    /// The rendered set-ups for a summary line (`none` when there are none),
    /// with their names when `named`.
    pub fn setup_list(&self, named: bool) -> String {
        if self.setups.is_empty() {
            return "none".into();
        }
        self.setups
            .iter()
            .map(|&x| match named {
                true => format!("{x} ({})", crate::render::camera_setups::SETUP_NAMES[x as usize - 1]),
                false => x.to_string(),
            })
            .collect::<Vec<_>>()
            .join(", ")
    }
}

/// The baseline estimator's settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Baseline {
    /// Run it.
    pub enabled: bool,
    /// Pixel noise levels (σ, px); one evaluation per level.
    pub noise_px: Vec<f64>,
    /// Probability that a detection is dropped.
    pub drop: f64,
    /// Seed of the noise.
    pub seed: u64,
    /// Set-ups to evaluate (default: stage 3's).
    pub setups: Option<Vec<u8>>,
    /// Drop the detections the render's depth buffer shows hidden (a marker
    /// behind the body): uses the rendered rigs, so it scores only rendered
    /// frames and needs every baseline set-up rendered.
    pub occlusion: bool,
}

impl Default for Baseline {
    fn default() -> Self {
        Baseline {
            enabled: true,
            noise_px: vec![0.0, 1.0, 3.0],
            drop: 0.0,
            seed: 1,
            setups: None,
            occlusion: false,
        }
    }
}

/// Samples one camera's multisampled images may hold (8 bytes each:
/// colour and depth).
const MAX_SAMPLES: u64 = 1 << 28;

/// `s` cut to its first `n` characters for a message (a path or a line of
/// a file may be as long as the file), saying how long it was.
fn cut(s: &str, n: usize) -> String {
    match s.char_indices().nth(n) {
        Some((i, _)) => format!("{}… ({} characters)", &s[..i], s.chars().count()),
        None => s.to_string(),
    }
}

/// A TOML error as a line and column and a bounded excerpt: the parser's
/// own text quotes the whole offending line (or value), which may be as long
/// as the file.
fn toml_message(text: &str, e: &toml::de::Error) -> String {
    let msg = cut(e.message().trim(), 200);
    let Some(start) = e.span().map(|s| s.start).filter(|&s| text.is_char_boundary(s)) else {
        return msg;
    };
    let before = &text[..start];
    let line = before.matches('\n').count() + 1;
    let line_start = before.rfind('\n').map_or(0, |i| i + 1);
    let column = before[line_start..].chars().count() + 1;
    let near = cut(text[start..].lines().next().unwrap_or(""), 40);
    format!("line {line}, column {column}: {msg} (at '{near}')")
}

impl PipelineConfig {
    /// Parses and checks a configuration; `base` is its folder.
    pub fn parse(text: &str, path: &Path) -> Result<PipelineConfig> {
        let mut c: PipelineConfig = toml::from_str(text).map_err(|e| Error::format(path, toml_message(text, &e)))?;
        let base = path.parent().unwrap_or(Path::new("."));
        let fix = |p: &mut Option<PathBuf>| {
            if let Some(x) = p {
                if x.is_relative() {
                    *x = base.join(&*x);
                }
            }
        };
        fix(&mut c.study.dir);
        fix(&mut c.stage1.clean);
        fix(&mut c.stage1.limits);
        fix(&mut c.stage1.systematic_config);
        fix(&mut c.stage3.texture);
        if c.stage2.body != "default" && Path::new(&c.stage2.body).is_relative() {
            c.stage2.body = base.join(&c.stage2.body).display().to_string();
        }
        c.check().map_err(|m| Error::format(path, m))?;
        Ok(c)
    }

    /// Reads a configuration file.
    pub fn read(path: &Path) -> Result<(PipelineConfig, Vec<u8>)> {
        let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
        let text = std::str::from_utf8(&bytes).map_err(|_| Error::format(path, "not UTF-8 text"))?;
        let cfg = PipelineConfig::parse(text, path)?;
        // The files it names must be there now, not when a job hours into the
        // run first reads them. (A merge parses a shard's saved copy, whose
        // paths need not resolve there, so this is here and not in parse.)
        let named = [
            ("[study] dir", cfg.study.dir.clone(), true),
            ("[stage1] clean", cfg.stage1.clean.clone(), false),
            ("[stage1] limits", cfg.stage1.limits.clone(), false),
            (
                "[stage1] systematic_config",
                cfg.stage1.systematic_config.clone(),
                false,
            ),
            (
                "[stage2] body",
                (cfg.stage2.body != "default").then(|| PathBuf::from(&cfg.stage2.body)),
                false,
            ),
            ("[stage3] texture", cfg.stage3.texture.clone(), false),
        ];
        for (what, p, dir) in named {
            let Some(p) = p else { continue };
            let ok = if dir { p.is_dir() } else { p.is_file() };
            if !ok {
                let kind = if dir { "folder" } else { "file" };
                let shown = cut(&p.display().to_string(), 200);
                return Err(Error::format(path, format!("{what}: {shown} is not a {kind}")));
            }
        }
        if let Some(t) = &cfg.stage3.texture {
            cfg.check_texture(t).map_err(|m| Error::format(path, m))?;
        }
        Ok((cfg, bytes))
    }

    /// A texture needs an image odah reads and a body with texture
    /// coordinates; both are known before stage 1 starts, not when stage 3
    /// first paints.
    fn check_texture(&self, t: &Path) -> std::result::Result<(), String> {
        let shown = cut(&t.display().to_string(), 200);
        image::image_dimensions(t)
            .map_err(|e| format!("[stage3] texture: {shown} is not a PNG or JPEG odah reads ({e})"))?;
        if self.stage2.body == "default" {
            // Its atlas: `odah body export` writes it for painting.
            return Ok(());
        }
        let body = Path::new(&self.stage2.body);
        let mut npz = crate::formats::npy::Npz::open(body).map_err(|e| format!("[stage2] body: {e}"))?;
        for entry in ["vt", "ft"] {
            if !matches!(npz.header(entry), Ok(Some(_))) {
                return Err(format!(
                    "[stage3] texture needs the body's texture coordinates, and {} has no '{entry}'",
                    cut(&body.display().to_string(), 200)
                ));
            }
        }
        Ok(())
    }

    fn check(&self) -> std::result::Result<(), String> {
        match (&self.study.dir, &self.study.synthetic) {
            (None, None) => return Err("[study]: give dir = \"FOLDER\" or a [study.synthetic] table".into()),
            (Some(_), Some(_)) => return Err("[study]: give dir or [study.synthetic], not both".into()),
            (None, Some(s)) => s.check().map_err(|m| format!("[study.synthetic]: {m}"))?,
            _ => {}
        }
        let setups_ok = |v: &[u8]| v.iter().all(|s| (1..=4).contains(s));
        if !setups_ok(&self.stage3.setups) {
            return Err(format!(
                "[stage3] setups = {:?}: expected values 1 to 4",
                self.stage3.setups
            ));
        }
        if let Some(s) = &self.baseline.setups {
            if !setups_ok(s) {
                return Err(format!("[baseline] setups = {s:?}: expected values 1 to 4"));
            }
        }
        if self.baseline.enabled && self.baseline.occlusion {
            if let Some(s) = self.baseline_setups().iter().find(|s| !self.stage3.setups.contains(s)) {
                return Err(format!(
                    "[baseline] occlusion = true reads the rendered rigs, but set-up {s} is not in [stage3] setups"
                ));
            }
        }
        for o in &self.stage3.outputs {
            if !["rgb", "png", "mp4", "depth", "depth16", "seg", "bbox", "flow"].contains(&o.as_str()) {
                return Err(format!(
                    "[stage3] outputs: '{o}': expected rgb, png, mp4, depth, depth16, seg, bbox or flow"
                ));
            }
        }
        if let Some([a, b]) = self.stage3.frames {
            if a >= b {
                return Err(format!("[stage3] frames = [{a}, {b}]: expected a < b"));
            }
        }
        if !(0.0..1.0).contains(&self.baseline.drop) {
            return Err(format!(
                "[baseline] drop = {}: expected a probability in [0, 1)",
                self.baseline.drop
            ));
        }
        if self.baseline.noise_px.iter().any(|n| !(n.is_finite() && *n >= 0.0)) {
            return Err("[baseline] noise_px: expected non-negative pixel values".into());
        }
        self.cameras.check().map_err(|m| format!("[cameras] {m}"))?;
        self.stage3
            .capture
            .check(self.cameras.fps)
            .map_err(|m| format!("[stage3.capture] {m}"))?;
        if let Err(e) = crate::render::Features::parse(&self.stage3.look) {
            return Err(format!("[stage3] {e}"));
        }
        if ![1, 2, 4, 8].contains(&self.stage3.msaa) {
            return Err(format!("[stage3] msaa = {}: expected 1, 2, 4 or 8", self.stage3.msaa));
        }
        // The multisampled colour and depth images of one camera.
        let samples = self.cameras.width as u64 * self.cameras.height as u64 * self.stage3.msaa as u64;
        if samples > MAX_SAMPLES {
            return Err(format!(
                "[cameras] width × height × [stage3] msaa = {} × {} × {} = {samples} samples; at most {MAX_SAMPLES} \
                 (2 GiB of multisampled colour and depth)",
                self.cameras.width, self.cameras.height, self.stage3.msaa
            ));
        }
        Ok(())
    }

    /// The set-ups stage 4's baseline scores.
    pub fn baseline_setups(&self) -> Vec<u8> {
        if !self.baseline.enabled {
            return Vec::new();
        }
        self.baseline
            .setups
            .clone()
            .unwrap_or_else(|| self.stage3.setups.clone())
    }

    /// The set-ups that need labels: rendered or scored.
    pub fn label_setups(&self) -> Vec<u8> {
        let mut v = self.stage3.setups.clone();
        v.extend(self.baseline_setups());
        v.sort();
        v.dedup();
        v
    }
}

/// The configuration `odah demo` runs: the built-in synthetic skaters, small
/// by default (minutes on two CPU cores with lavapipe), the method's scale
/// with `full`.
pub fn demo_config(full: bool) -> String {
    if full {
        // The method: 6 skaters, 52 trials (6 made bad), all four set-ups at
        // 1920×1080, 240 fps.
        r#"# odah demo --full: the method's scale (6 skaters, 52 trials, set-ups 1-4, 1920x1080 at 240 fps).
[study.synthetic]
skaters = 6
trials = 52
bad_trials = 6
seed = 1

[stage3]
setups = [1, 2, 3, 4]
outputs = ["rgb"]

[baseline]
noise_px = [0.0, 1.0, 3.0]
"#
        .to_string()
    } else {
        r#"# odah demo: two synthetic skaters, six trials (one made bad on purpose),
# all four set-ups at a quarter of the method's resolution, the first
# 120 trial frames rendered, the baseline at 0, 1 and 3 px of noise.
[study.synthetic]
skaters = 2
trials = 6
bad_trials = 1
length = 20.0
seed = 1

[stage3]
setups = [1, 2, 3, 4]
outputs = ["rgb"]
frames = [0, 120]
msaa = 4

[cameras]
width = 480
height = 270

[baseline]
noise_px = [0.0, 1.0, 3.0]
"#
        .to_string()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_look_is_checked_when_the_configuration_is_read() {
        let study = "[study.synthetic]\nskaters = 1\ntrials = 2\nbad_trials = 0\n";
        let path = Path::new("study.toml");
        let ok = PipelineConfig::parse(&format!("{study}[stage3]\nlook = \"face,arena\"\n"), path).unwrap();
        assert_eq!(ok.stage3.look, "face,arena");
        let e = PipelineConfig::parse(&format!("{study}[stage3]\nlook = \"shiny\"\n"), path)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("study.toml") && e.contains("[stage3]") && e.contains("shiny") && e.contains("reflection"),
            "{e}"
        );
    }

    /// A texture is checked when the configuration is read: the image
    /// decodes, and the body has the coordinates to paint it at.
    #[test]
    fn a_texture_needs_an_image_and_a_body_with_texture_coordinates() {
        let dir = std::env::temp_dir().join(format!("odah-config-texture-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        image::RgbImage::from_pixel(4, 4, image::Rgb([9, 9, 9]))
            .save(dir.join("skin.png"))
            .unwrap();
        std::fs::write(dir.join("notes.png"), "text").unwrap();
        let body = crate::body::default_body(&crate::body::DefaultBodyOptions {
            target_vertices: 2000,
            ..Default::default()
        });
        body.save_npz(&dir.join("uv.npz")).unwrap();
        let plain = crate::body::BodyModel { uv: None, ..body };
        plain.save_npz(&dir.join("plain.npz")).unwrap();
        let study = "[study.synthetic]\nskaters = 1\ntrials = 2\nbad_trials = 0\n";
        let read = |body: &str, texture: &str| {
            let p = dir.join("study.toml");
            std::fs::write(
                &p,
                format!("{study}[stage2]\nbody = \"{body}\"\n[stage3]\ntexture = \"{texture}\"\n"),
            )
            .unwrap();
            PipelineConfig::read(&p).map(|(c, _)| c)
        };
        let ok = read("uv.npz", "skin.png").unwrap();
        assert_eq!(ok.stage3.texture, Some(dir.join("skin.png")), "relative to the file");
        // The built-in body has its atlas.
        read("default", "skin.png").unwrap();
        for (body, texture, expect) in [
            ("plain.npz", "skin.png", "has no 'vt'"),
            ("uv.npz", "notes.png", "notes.png is not a PNG or JPEG"),
            ("uv.npz", "none.png", "[stage3] texture"),
        ] {
            let e = read(body, texture).unwrap_err().to_string();
            assert!(e.contains("study.toml") && e.contains(expect), "{body} {texture}: {e}");
        }
        let _ = std::fs::remove_dir_all(&dir);
    }
}
