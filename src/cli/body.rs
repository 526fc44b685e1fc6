//! `odah body ...`: pose, render and export body models.

use super::{finite, msaa_samples, positive_count, positive_finite};
use clap::Args;
use odah::gpu::ContextOptions;
use std::path::PathBuf;

/// Skin a body for a sequence of poses; writes float32 vertices [F,V,3] as .npy.
#[derive(Args)]
pub(crate) struct BodyPose {
    /// SMPL-X layout .npz, or `default` for the built-in body.
    #[arg(long, default_value = "default")]
    model: String,
    /// JSON with `betas` [S], `poses` [F][J][3] axis-angle (root first), `transl` [F][3].
    #[arg(long)]
    params: PathBuf,
    /// Output vertices (.npy, float32 [F,V,3]).
    #[arg(long)]
    out: PathBuf,
    /// Also write posed joints (.npy, float32 [F,J,3]).
    #[arg(long)]
    joints_out: Option<PathBuf>,
    /// Skin influences per vertex (default: the model's maximum, which is exact).
    #[arg(long, value_parser = positive_count)]
    k: Option<usize>,
    /// Skip pose correctives even if the model has posedirs.
    #[arg(long)]
    no_correctives: bool,
    /// Use the f64 CPU reference instead of the GPU.
    #[arg(long)]
    cpu: bool,
}

impl BodyPose {
    pub(crate) fn run(self, ctx: ContextOptions, profile: bool) -> odah::Result<()> {
        let BodyPose {
            model,
            params,
            out,
            joints_out,
            k,
            no_correctives,
            cpu,
        } = self;
        let m = odah::body::pose::load_body(&model)?;
        let p = odah::body::pose::load_params(&params, &m)?;
        let args = odah::body::pose::PoseConfig {
            ctx,
            skin: odah::body::lbs_gpu::SkinOptions {
                k,
                correctives: !no_correctives,
                ..Default::default()
            },
            cpu,
            profile,
        };
        let f = p.num_frames();
        odah::body::pose::pose_to_files(&m, &p, &args, &out, joints_out.as_deref())?;
        eprintln!("wrote {f} frames × {} vertices to {}", m.num_verts, out.display());
        Ok(())
    }
}

/// What a body model file holds: sizes, and every array with its dtype and
/// shape, used or ignored.
#[derive(Args)]
pub(crate) struct BodyInfo {
    /// SMPL / SMPL-X layout .npz, or `default` for the built-in body.
    model: String,
}

impl BodyInfo {
    pub(crate) fn run(self, _ctx: ContextOptions, _profile: bool) -> odah::Result<()> {
        if self.model == "default" {
            let m = odah::body::pose::load_body("default")?;
            println!("the built-in body\n{}", m.describe());
            return Ok(());
        }
        let path = std::path::Path::new(&self.model);
        let (m, entries) = odah::body::BodyModel::load_npz_listing(path)?;
        println!("{}\n{}", path.display(), m.describe());
        for (used, title) in [(true, "arrays used"), (false, "arrays ignored (not parsed)")] {
            let list: Vec<String> = entries
                .iter()
                .filter(|e| e.used == used)
                .map(|e| format!("  {}", e.info.describe()))
                .collect();
            if !list.is_empty() {
                println!("{title}:\n{}", list.join("\n"));
            }
        }
        Ok(())
    }
}

/// Skin one frame on the GPU and rasterise it (MSAA, reversed-Z) to a PNG.
#[derive(Args)]
pub(crate) struct BodyRender {
    /// SMPL-X layout .npz, or `default` for the built-in body.
    #[arg(long, default_value = "default")]
    model: String,
    /// JSON with `betas`, `poses` [F][J][3], `transl` [F][3] (as for `body pose`).
    #[arg(long)]
    params: PathBuf,
    /// Frame to draw.
    #[arg(long, default_value_t = 0)]
    frame: usize,
    /// Output PNG.
    #[arg(long)]
    out: PathBuf,
    /// Image width.
    #[arg(long, default_value_t = 1280, value_parser = clap::value_parser!(u32).range(1..=16_384))]
    width: u32,
    /// Image height.
    #[arg(long, default_value_t = 720, value_parser = clap::value_parser!(u32).range(1..=16_384))]
    height: u32,
    /// Samples per pixel (1, 2, 4, 8; lavapipe: 1 or 4).
    #[arg(long, default_value_t = 4, value_parser = msaa_samples)]
    msaa: u32,
    /// Focal length in mm on a 36 mm sensor.
    #[arg(long, default_value_t = 35.0, value_parser = positive_finite)]
    focal: f64,
    /// Camera distance from the pelvis, m.
    #[arg(long, default_value_t = 4.0, value_parser = positive_finite)]
    distance: f64,
    /// Camera placement.
    #[arg(long, value_enum, default_value = "three-quarter")]
    view: odah::render::still::View,
    /// Turn the camera placement about the vertical through the pelvis by
    /// this many degrees (counter-clockwise from above; 0: front on +Z).
    #[arg(long, default_value_t = 0.0, allow_negative_numbers = true, value_parser = finite)]
    yaw: f64,
    /// Draw the rink around the body where its parameters place it (and
    /// the hall, with the look's arena), with the body's shadow on the ice.
    #[arg(long)]
    rink: bool,
    /// Suit design (0–5, see `odah render --help`), with skin tone 2, hair 1,
    /// the inner lane's armband and start number 17.
    #[arg(long, default_value_t = 0, value_parser = clap::value_parser!(u8).range(0..=5))]
    outfit: u8,
    /// What of the look to draw: full, plain, or a comma-separated list of
    /// face, suit, specular, relief, arena (its light; the hall with
    /// --rink), reflection, soft-shadow (both need --rink).
    #[arg(long, default_value = "full", value_parser = super::look_features)]
    look: odah::render::Features,
    /// The body's own texture image (PNG or JPEG, sRGB) at the model's
    /// texture coordinates (`vt`, `ft`), instead of the drawn suit and face.
    #[arg(long)]
    texture: Option<std::path::PathBuf>,
}

impl BodyRender {
    pub(crate) fn run(self, ctx: ContextOptions, _profile: bool) -> odah::Result<()> {
        let BodyRender {
            model,
            params,
            frame,
            out,
            width,
            height,
            msaa,
            focal,
            distance,
            view,
            yaw,
            rink,
            outfit,
            look,
            texture,
        } = self;
        let m = odah::body::pose::load_body(&model)?;
        let p = odah::body::pose::load_params(&params, &m)?;
        let args = odah::render::still::StillConfig {
            ctx,
            frame,
            width,
            height,
            msaa,
            focal_mm: focal,
            distance,
            view,
            yaw_deg: yaw,
            rink,
            look: odah::render::Look {
                appearance: odah::render::Appearance::design(outfit),
                features: look,
            },
            texture,
        };
        let (rgba, _) = odah::render::still::render(&m, &p, &args)?;
        odah::render::still::write_png(&out, width, height, &rgba)?;
        eprintln!("wrote {}", out.display());
        Ok(())
    }
}

/// The files `odah body export` can write.
#[derive(Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub(crate) enum ExportFormat {
    /// An SMPL-X layout .npz, as odah and `np.load` read it.
    Npz,
    /// SMPL's pickle in a model folder (`<out>/smpl/SMPL_NEUTRAL.pkl`), for
    /// `smplx.create(out, model_type="smpl", num_betas=N)`.
    Smplx,
    /// The rest mesh with its texture atlas as Wavefront OBJ (v, vt,
    /// f v/vt), to paint a texture for `--texture` in Blender or the like.
    Obj,
}

/// Write the built-in default body as an SMPL-X layout .npz, or as the
/// model folder smplx's own loaders read.
#[derive(Args)]
pub(crate) struct BodyExport {
    /// Output: the .npz (`--format npz`), the model folder (`--format
    /// smplx`) or the .obj (`--format obj`).
    #[arg(long)]
    out: PathBuf,
    /// What to write.
    #[arg(long, value_enum, default_value = "npz")]
    format: ExportFormat,
    /// Target vertex count of the surface (4,000 to 200,000; the
    /// generator's coarsest surface has about 3,600; smplx needs 6,890 or more)
    #[arg(long, default_value_t = 10_000, value_parser = clap::value_parser!(u32).range(4_000..=200_000))]
    verts: u32,
}

impl BodyExport {
    pub(crate) fn run(self, _ctx: ContextOptions, _profile: bool) -> odah::Result<()> {
        let BodyExport { out, format, verts } = self;
        let opts = odah::body::DefaultBodyOptions {
            target_vertices: verts as usize,
            ..Default::default()
        };
        let m = odah::body::default_body(&opts);
        let written = match format {
            ExportFormat::Npz => {
                m.save_npz(&out)?;
                out.clone()
            }
            ExportFormat::Smplx => m.save_smpl_pickle(&out)?,
            ExportFormat::Obj => {
                m.save_obj(&out)?;
                out.clone()
            }
        };
        eprintln!(
            "wrote {}: {} vertices, {} faces, {} joints, {} shape directions",
            written.display(),
            m.num_verts,
            m.faces.len() / 3,
            m.num_joints,
            m.num_betas
        );
        if format == ExportFormat::Smplx {
            eprintln!(
                "load it with smplx.create({:?}, model_type=\"smpl\", num_betas={})",
                out.display().to_string(),
                m.num_betas
            );
        }
        Ok(())
    }
}
