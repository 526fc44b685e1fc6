//! `odah body render`: one posed frame of a body through one camera, to a
//! PNG — the quickest look at a body model and its parameters; and the PNG
//! writer the videos' frames share.

use crate::body::lbs_gpu::{SkinOptions, Skinner};
use crate::body::{BodyModel, PoseParams};
use crate::formats::atomic_write;
use crate::gpu::{Context, ContextOptions};
use crate::{Error, Result};
use std::path::Path;

/// Where `odah body render` puts its camera, relative to the posed pelvis.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum View {
    /// In front of the body (looking along −Z).
    Front,
    /// At the body's left side (looking along −X).
    Side,
    /// At the body's right side (looking along +X).
    Right,
    /// Behind the body (looking along +Z).
    Back,
    /// Front-left, 45°.
    ThreeQuarter,
}

/// Options of `odah body render`.
#[derive(Debug, Clone)]
pub struct StillConfig {
    /// Device selection.
    pub ctx: ContextOptions,
    /// Frame of the parameters to draw.
    pub frame: usize,
    /// Image size.
    pub width: u32,
    /// Image size.
    pub height: u32,
    /// Samples per pixel.
    pub msaa: u32,
    /// Lens focal length, mm (36 mm sensor).
    pub focal_mm: f64,
    /// Camera distance from the pelvis, m.
    pub distance: f64,
    /// Camera placement.
    pub view: View,
    /// The placement turned about the vertical through the pelvis, degrees
    /// (counter-clockwise seen from above): 0 puts `front` on +Z; a body's
    /// heading puts it in front of the body however it moves.
    pub yaw_deg: f64,
    /// Draw the rink around the body (the hall too with the look's arena),
    /// the body standing where its parameters put it, its shadow on the ice.
    pub rink: bool,
    /// The skater's look.
    pub look: crate::render::Look,
    /// The body's own texture image (it needs the model's `vt` and `ft`).
    pub texture: Option<std::path::PathBuf>,
}

/// Skins frame `args.frame` on the GPU and rasterises it; returns RGBA8 pixels
/// and the camera used.
pub fn render(model: &BodyModel, params: &PoseParams, args: &StillConfig) -> Result<(Vec<u8>, crate::render::Camera)> {
    if args.frame >= params.num_frames() {
        return Err(Error::Invalid(format!(
            "--frame {} but the parameters hold {} frames",
            args.frame,
            params.num_frames()
        )));
    }
    let texture = args.texture.as_deref().map(crate::render::Texture::load).transpose()?;
    let ctx = Context::new(&args.ctx)?;
    let one = PoseParams {
        betas: params.betas.clone(),
        poses: vec![params.poses[args.frame].clone()],
        transl: vec![params.transl[args.frame]],
    };
    let skinner = Skinner::new(&ctx, model, SkinOptions::default())?;
    let subject = skinner.subject(&ctx, &one.betas)?;
    let posed = skinner.pose(&ctx, &subject, &one, false)?;
    let joints = posed.read_joints(&ctx, model.num_joints)?;
    let pelvis = glam::DVec3::new(joints[0] as f64, joints[1] as f64, joints[2] as f64);
    let dir = match args.view {
        View::Front => glam::DVec3::Z,
        View::Side => glam::DVec3::X,
        View::Right => -glam::DVec3::X,
        View::Back => -glam::DVec3::Z,
        View::ThreeQuarter => glam::DVec3::new(1.0, 0.0, 1.0).normalize(),
    };
    let dir = glam::DQuat::from_rotation_y(args.yaw_deg.to_radians()) * dir;
    let cam = crate::render::Camera::look_at(
        pelvis + dir * args.distance,
        pelvis,
        glam::DVec3::Y,
        args.focal_mm,
        36.0,
        args.width,
        args.height,
    );
    let mesh = crate::render::BodyMesh::painted(&ctx, model, texture.as_ref())?;
    let renderer = crate::render::BodyRenderer::new(&ctx, args.width, args.height, args.msaa)?;
    if !args.rink {
        let rgba = renderer.render(&ctx, &mesh, &posed, 0, &cam, args.look)?;
        return Ok((rgba, cam));
    }
    // The rink 20 m either side of the body along the straight, its lane
    // where the pelvis is; the shadow box around the joints as the videos
    // put it around the markers and joints.
    let (x0, x1, lane) = (pelvis.x - 20.0, pelvis.x + 20.0, pelvis.z);
    let mut r = crate::render::rink::track(x0, x1, lane);
    if args.look.features.contains(crate::render::Features::ARENA) {
        r.append(&crate::render::rink::arena(x0, x1, lane));
    }
    let scene = crate::render::SceneMesh::new(&ctx, &r.positions, &r.normals, &r.parts, &r.faces)?;
    let pts: Vec<glam::DVec3> = joints
        .chunks_exact(3)
        .map(|j| glam::DVec3::new(j[0] as f64, j[1] as f64, j[2] as f64))
        .collect();
    let shadow = crate::render::ShadowBox::around(&crate::render::camera_setups::bounds_corners(&pts, 0.3));
    let rgba = renderer.render_in(&ctx, Some(&scene), &mesh, &posed, 0, &cam, args.look, shadow)?;
    Ok((rgba, cam))
}

/// Writes RGBA8 pixels as an 8-bit sRGB PNG (alpha dropped), atomically.
pub fn write_png(path: &Path, width: u32, height: u32, rgba: &[u8]) -> Result<()> {
    let rgb: Vec<u8> = rgba.chunks_exact(4).flat_map(|p| [p[0], p[1], p[2]]).collect();
    let img = image::RgbImage::from_raw(width, height, rgb)
        .ok_or_else(|| Error::Invalid(format!("{} bytes are not a {width}×{height} image", rgba.len())))?;
    atomic_write(path, |w| {
        let enc = image::codecs::png::PngEncoder::new_with_quality(
            w,
            image::codecs::png::CompressionType::Fast,
            image::codecs::png::FilterType::Adaptive,
        );
        img.write_with_encoder(enc).map_err(std::io::Error::other)
    })
}
