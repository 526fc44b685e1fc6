//! `odah body pose` and `odah body export`.

use crate::body::{lbs, BodyModel, PoseParams};
use crate::formats::{atomic_write, npy};
use crate::gpu::lbs::{SkinOptions, Skinner};
use crate::gpu::{Context, ContextOptions};
use crate::{Error, Result};
use std::path::Path;

/// Loads `default` (the built-in body) or an SMPL-X layout `.npz`.
pub fn load_body(spec: &str) -> Result<BodyModel> {
    if spec == "default" {
        Ok(crate::body::default_body(&Default::default()))
    } else {
        BodyModel::load_npz(Path::new(spec))
    }
}

/// Reads and checks pose parameters (`betas`, `poses` [F][J][3], `transl` [F][3]).
pub fn load_params(path: &Path, model: &BodyModel) -> Result<PoseParams> {
    let text = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    // serde_json refuses NaN literals; the message names line and column.
    let params: PoseParams = serde_json::from_slice(&text).map_err(|e| {
        Error::format(
            path,
            format!("{e}; expected {{\"betas\": [S], \"poses\": [F][J][3] axis-angle, \"transl\": [F][3]}}"),
        )
    })?;
    params.validate(model, &path.display().to_string())?;
    if params.num_frames() == 0 {
        return Err(Error::format(path, "'poses' holds no frames"));
    }
    Ok(params)
}

/// Options of `odah body pose`.
#[derive(Debug, Clone, Default)]
pub struct PoseArgs {
    /// Device selection and validation.
    pub ctx: ContextOptions,
    /// Skinning options (K, correctives).
    pub skin: SkinOptions,
    /// Use the f64 CPU reference instead of the GPU.
    pub cpu: bool,
    /// Print per-pass GPU times.
    pub profile: bool,
}

/// Poses a model for every frame of `params`; returns float32 vertices and joints.
pub fn pose(model: &BodyModel, params: &PoseParams, args: &PoseArgs) -> Result<(Vec<f32>, Vec<f32>)> {
    if args.cpu {
        let (v, j) = lbs::pose_batch(model, params, args.skin.correctives);
        return Ok((
            v.iter().map(|&x| x as f32).collect(),
            j.iter().map(|&x| x as f32).collect(),
        ));
    }
    let ctx = Context::new(&args.ctx)?;
    let mut skin = args.skin.clone();
    skin.normals = false;
    let skinner = Skinner::new(&ctx, model, skin)?;
    let subject = skinner.subject(&ctx, &params.betas)?;
    let mut verts = Vec::with_capacity(params.num_frames() * model.num_verts * 3);
    let mut joints = Vec::with_capacity(params.num_frames() * model.num_joints * 3);
    let step = skinner.max_frames_per_batch();
    for start in (0..params.num_frames()).step_by(step) {
        let end = (start + step).min(params.num_frames());
        let chunk = PoseParams {
            betas: params.betas.clone(),
            poses: params.poses[start..end].to_vec(),
            transl: params.transl[start..end].to_vec(),
        };
        let posed = skinner.pose(&ctx, &subject, &chunk, args.profile)?;
        verts.extend(posed.read_verts(&ctx, model.num_verts)?);
        joints.extend(posed.read_joints(&ctx, model.num_joints)?);
        for (pass, ms) in &posed.timings {
            eprintln!("frames {start}..{end}: {pass} {ms:.3} ms");
        }
    }
    Ok((verts, joints))
}

/// Writes a float32 `.npy` atomically.
pub fn write_f32_npy(path: &Path, shape: &[usize], data: &[f32]) -> Result<()> {
    atomic_write(path, |w| npy::write_npy_f32(w, shape, data))
}
