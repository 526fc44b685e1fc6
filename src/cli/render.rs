//! Stage 3: `odah cameras` and `odah render`.

use super::msaa_samples;
use clap::Args;
use odah::gpu::ContextOptions;
use std::path::PathBuf;

/// Stage 3's cameras and labels: the method's set-ups placed along each
/// fitted trial (calibration files, per-frame 2D labels) and its eq. 4
/// pixel error per set-up and arm condition (Table 1).
#[derive(Args)]
pub(crate) struct CamerasCmd {
    /// An `odah fit` output folder.
    #[arg(long)]
    fit: PathBuf,
    /// Set-ups: 1, 2, 3, 4 (comma-separated) or all.
    #[arg(long, default_value = "all", value_parser = setup_list)]
    setup: SetupList,
    /// Camera configuration (JSON; absent fields keep the method's values).
    #[arg(long)]
    config: Option<PathBuf>,
    /// Cameras that pan to follow the skater (one rig per trial, each
    /// camera where the set-up puts it) instead of the method's static rigs;
    /// the configuration's "tracking" settings, else the defaults.
    #[arg(long)]
    tracking: bool,
    /// Output folder.
    #[arg(long)]
    out: PathBuf,
}

impl CamerasCmd {
    pub(crate) fn run(self, _ctx: ContextOptions, _profile: bool) -> odah::Result<()> {
        let CamerasCmd {
            fit,
            setup,
            config,
            tracking,
            out,
        } = self;
        let SetupList(setups) = setup;
        let config = with_tracking(
            match config {
                Some(p) => odah::render::camera_setups::CameraConfig::load(&p)?,
                None => Default::default(),
            },
            tracking,
        );
        let args = odah::render::labels::CamerasConfig {
            fit,
            setups,
            config,
            out: out.clone(),
        };
        let r = odah::render::labels::run(&args)?;
        let fps = args.config.fps;
        // The two-view export's 60 fps clips keep every k-th frame.
        let k = (fps / 60.0).round().max(1.0) as usize;
        for ((s, n), (_, lens)) in r.videos.iter().zip(&r.clip_frames) {
            match (lens.iter().min(), lens.iter().max()) {
                (Some(lo), Some(hi)) => {
                    let mean = lens.iter().sum::<usize>() as f64 / lens.len() as f64;
                    println!(
                        "set-up {s}: {n} videos, {mean:.0} frames on average at {fps} fps ({lo}–{hi}); \
                         {:.0} at 60 fps ({}–{})",
                        mean / k as f64,
                        lo.div_ceil(k),
                        hi.div_ceil(k)
                    );
                }
                _ => println!("set-up {s}: {n} videos"),
            }
        }
        print!(
            "{}",
            std::fs::read_to_string(out.join("pixel_errors.tsv")).unwrap_or_default()
        );
        Ok(())
    }
}

/// Stage 3: render each fitted trial through a camera set-up's rigs in the
/// rink (PNG per camera and frame of each rig's visible span, with its
/// calibration and labels).
#[derive(Args)]
pub(crate) struct RenderCmd {
    /// An `odah fit` output folder.
    #[arg(long)]
    fit: PathBuf,
    /// Camera set-up: 1, 2, 3 or 4, or a JSON file naming one ("setup": N)
    /// with any of the configuration's fields.
    #[arg(long, value_parser = setup_or_file)]
    setup: SetupArg,
    /// Camera configuration (JSON; absent fields keep the method's values).
    #[arg(long)]
    config: Option<PathBuf>,
    /// Cameras that pan to follow the skater (one rig per trial, each
    /// camera where the set-up puts it) instead of the method's static rigs;
    /// the configuration's "tracking" settings, else the defaults.
    #[arg(long)]
    tracking: bool,
    /// Only this trial (its name in fit.json).
    #[arg(long)]
    trial: Option<String>,
    /// Only this rig (its index along the straight).
    #[arg(long)]
    rig: Option<usize>,
    /// Only trial frames A..B (end exclusive).
    #[arg(long, value_parser = frame_range)]
    frames: Option<(usize, usize)>,
    /// MSAA samples per pixel.
    #[arg(long, default_value_t = 4, value_parser = msaa_samples)]
    msaa: u32,
    /// Seed of each trial's appearance: suit design (of 6), skin tone (of
    /// 6), hair (of 4), lane armband and start number, recorded in
    /// labels.json.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// What of the look to draw: full, plain (one suit colour, Lambert
    /// shading, the rink alone), or a comma-separated list of face, suit,
    /// specular, relief, arena, reflection, soft-shadow.
    #[arg(long, default_value = "full", value_parser = super::look_features)]
    look: odah::render::Features,
    /// The body's own texture image (PNG or JPEG, sRGB), painted at the
    /// body model's texture coordinates (`vt`, `ft` in its .npz) instead of
    /// the drawn suit and face; recorded in labels.json.
    #[arg(long)]
    texture: Option<PathBuf>,
    /// What to write: rgb (an MP4 per camera when ffmpeg is installed, else
    /// PNG frames), png and/or mp4 to choose, depth (EXR per frame, metres),
    /// depth16 (16-bit PNG per frame, millimetres, 0 = none), seg (part mask
    /// PNG per frame, 0 background, 1 + part index), bbox (bboxes.npz per
    /// rig: the whole skater's box per camera and frame, px), flow (forward
    /// optical flow EXR per frame, pixels, and its occlusion PNG); comma-separated.
    #[arg(long, default_value = "rgb", value_parser = outputs)]
    outputs: Outputs,
    /// Also export two-camera rigs for the two-view kinematics network
    /// (Lin et al. 2024) under this folder (60 fps videos, camera_info.npy; needs ffmpeg).
    #[arg(long)]
    two_view: Option<PathBuf>,
    /// Motion blur: the shutter's open time in seconds (up to one frame's,
    /// 1/240 s at 240 fps); 0: none.
    #[arg(long, default_value_t = 0.0)]
    shutter: f64,
    /// Instants drawn over the open shutter (odd: the middle one is the
    /// frame the labels describe).
    #[arg(long, default_value_t = 9)]
    blur_samples: u32,
    /// Vignetting: the image corners' share of the centre's light (1: none).
    #[arg(long, default_value_t = 1.0)]
    vignetting: f64,
    /// Sensor noise: standard deviation in linear light, share of full
    /// scale (0: none), seeded per frame and camera from --seed.
    #[arg(long, default_value_t = 0.0)]
    noise: f64,
    /// The MP4 encoder's constant rate factor (H.264, 0–51).
    #[arg(long, default_value_t = 18)]
    crf: u32,
    /// Output folder.
    #[arg(long)]
    out: PathBuf,
}

impl RenderCmd {
    pub(crate) fn run(self, ctx: ContextOptions, _profile: bool) -> odah::Result<()> {
        let RenderCmd {
            fit,
            setup,
            config,
            tracking,
            trial,
            rig,
            frames,
            msaa,
            seed,
            look,
            texture,
            outputs,
            two_view,
            shutter,
            blur_samples,
            vignetting,
            noise,
            crf,
            out,
        } = self;
        let capture = odah::render::capture::Capture {
            shutter_s: shutter,
            blur_samples,
            vignetting,
            noise,
            crf,
        };
        if two_view.is_some() && !odah::render::video::ffmpeg_available() {
            return Err(odah::Error::Invalid(
                "--two-view writes videos and needs ffmpeg (apt-get install ffmpeg)".into(),
            ));
        }
        let Outputs {
            png,
            mp4,
            depth,
            depth16,
            seg,
            bbox,
            flow,
        } = outputs;
        // Only `rgb`: MP4 where ffmpeg runs, else PNG (ffmpeg asked once).
        let (png, mp4) = if png || mp4 {
            (png, mp4)
        } else {
            let ff = odah::render::video::ffmpeg_available();
            (!ff, ff)
        };
        let (setup, file_config) = match setup {
            SetupArg::Number(n) => (n, None),
            SetupArg::File(path) => {
                let c = odah::render::camera_setups::CameraConfig::load(&path)?;
                let n = c
                    .setup
                    .ok_or_else(|| odah::Error::format(&path, "names no set-up; add \"setup\": 1, 2, 3 or 4"))?;
                (n, Some(c))
            }
        };
        let config = match (config, file_config) {
            (Some(_), Some(_)) => {
                return Err(odah::Error::Invalid(
                    "--setup FILE already configures the cameras; drop --config".into(),
                ))
            }
            (Some(p), None) => odah::render::camera_setups::CameraConfig::load(&p)?,
            (None, Some(c)) => c,
            (None, None) => Default::default(),
        };
        let config = with_tracking(config, tracking);
        let args = odah::render::video::RenderConfig {
            fit,
            setup,
            config,
            trial,
            rig,
            frames,
            msaa,
            seed,
            features: look,
            texture,
            png,
            mp4,
            ffmpeg: "ffmpeg".into(),
            two_view,
            seg,
            depth,
            depth16,
            bbox,
            flow,
            capture,
            out: out.clone(),
            ctx,
        };
        let r = odah::render::video::run(&args)?;
        println!(
            "{} videos, {} images in {:.1} s rendering + {:.1} s writing ({:.2} images/s); wrote {}",
            r.videos,
            r.images,
            r.render_seconds,
            r.write_seconds,
            r.images as f64 / (r.render_seconds + r.write_seconds).max(1e-9),
            out.display()
        );
        Ok(())
    }
}

/// `--tracking`: the configuration's tracking settings, or the defaults
/// where it has none.
fn with_tracking(
    mut c: odah::render::camera_setups::CameraConfig,
    on: bool,
) -> odah::render::camera_setups::CameraConfig {
    if on && c.tracking.is_none() {
        c.tracking = Some(Default::default());
    }
    c
}

/// `odah cameras --setup`: the set-ups to place.
#[derive(Clone)]
pub(crate) struct SetupList(Vec<u8>);

fn setup_list(s: &str) -> Result<SetupList, String> {
    if s == "all" {
        return Ok(SetupList(vec![1, 2, 3, 4]));
    }
    s.split(',')
        .map(|x| match x.trim().parse::<u8>() {
            Ok(n @ 1..=4) => Ok(n),
            _ => Err(format!("'{x}': expected 1, 2, 3, 4 (comma-separated) or all")),
        })
        .collect::<Result<_, _>>()
        .map(SetupList)
}

/// `odah render --setup`: one of the method's set-ups, or a set-up file.
#[derive(Clone)]
pub(crate) enum SetupArg {
    Number(u8),
    File(PathBuf),
}

fn setup_or_file(s: &str) -> Result<SetupArg, String> {
    match s.trim().parse::<u8>() {
        Ok(n @ 1..=4) => Ok(SetupArg::Number(n)),
        Ok(n) => Err(format!("{n}: expected 1, 2, 3, 4 or a file")),
        Err(_) => Ok(SetupArg::File(PathBuf::from(s))),
    }
}

/// `--frames A..B`: a range of trial frames, end exclusive.
fn frame_range(s: &str) -> Result<(usize, usize), String> {
    let parsed = s
        .split_once("..")
        .and_then(|(a, b)| Some((a.trim().parse::<usize>().ok()?, b.trim().parse::<usize>().ok()?)));
    match parsed {
        Some((a, b)) if a < b => Ok((a, b)),
        _ => Err(format!("'{s}': expected A..B with A < B")),
    }
}

/// `odah render --outputs`: what to write besides the colour frames' format.
#[derive(Clone)]
pub(crate) struct Outputs {
    /// PNG frames asked for (`png`).
    png: bool,
    /// MP4 asked for (`mp4`); with neither, MP4 where ffmpeg runs, else PNG.
    mp4: bool,
    depth: bool,
    depth16: bool,
    seg: bool,
    bbox: bool,
    flow: bool,
}

fn outputs(s: &str) -> Result<Outputs, String> {
    let mut o = Outputs {
        png: false,
        mp4: false,
        depth: false,
        depth16: false,
        seg: false,
        bbox: false,
        flow: false,
    };
    for x in s.split(',').map(str::trim) {
        match x {
            "rgb" => {}
            "png" => o.png = true,
            "mp4" => o.mp4 = true,
            "depth" => o.depth = true,
            "depth16" => o.depth16 = true,
            "seg" => o.seg = true,
            "bbox" => o.bbox = true,
            "flow" => o.flow = true,
            _ => {
                return Err(format!(
                    "'{x}': expected rgb, png, mp4, depth, depth16, seg, bbox or flow"
                ))
            }
        }
    }
    Ok(o)
}
