//! `odah body pose` and `odah body export`.

use crate::body::lbs_gpu::{SkinOptions, Skinner};
use crate::body::{lbs, BodyModel, PoseParams};
use crate::formats::{atomic_write, npy};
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

/// Reads and checks pose parameters (`betas`, `poses` `[F][J][3]`, `transl` `[F][3]`).
pub fn load_params(path: &Path, model: &BodyModel) -> Result<PoseParams> {
    if path.extension().is_some_and(|e| e == "npz") {
        return load_params_npz(path, model);
    }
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

/// Pose parameters from an npz with `betas [S]`, `poses [F,J,3]` and
/// `transl [F,3]` — what `odah fit` writes and smplx users save. Other
/// entries (a `gender` string, a frame rate) are not read.
fn load_params_npz(path: &Path, model: &BodyModel) -> Result<PoseParams> {
    let mut npz = crate::formats::npy::Npz::open(path)?;
    let mut get = |n: &str| {
        npz.array(n)?
            .ok_or_else(|| Error::format(path, format!("array '{n}' is missing (expected betas, poses, transl)")))
    };
    let (b, p, t) = (get("betas")?, get("poses")?, get("transl")?);
    let j = model.num_joints;
    if p.shape.len() != 3 || p.shape[1] != j || p.shape[2] != 3 {
        return Err(Error::format(
            path,
            format!("'poses' has shape {:?}, expected [F,{j},3]", p.shape),
        ));
    }
    let f = p.shape[0];
    if t.shape != [f, 3] {
        return Err(Error::format(
            path,
            format!("'transl' has shape {:?}, expected [{f},3]", t.shape),
        ));
    }
    let params = PoseParams {
        betas: b.data,
        poses: p
            .data
            .chunks(3 * j)
            .map(|fr| fr.chunks(3).map(|a| [a[0], a[1], a[2]]).collect())
            .collect(),
        transl: t.data.chunks(3).map(|a| [a[0], a[1], a[2]]).collect(),
    };
    params.validate(model, &path.display().to_string())?;
    if params.num_frames() == 0 {
        return Err(Error::format(path, "'poses' holds no frames"));
    }
    Ok(params)
}

/// Options of `odah body pose`.
#[derive(Debug, Clone, Default)]
pub struct PoseConfig {
    /// Device selection and validation.
    pub ctx: ContextOptions,
    /// Skinning options (K, correctives).
    pub skin: SkinOptions,
    /// Use the f64 CPU reference instead of the GPU.
    pub cpu: bool,
    /// Print per-pass GPU times.
    pub profile: bool,
}

/// Poses a model for every frame of `params` and writes the float32
/// vertices to `out` (`[F, V, 3]`) and, when asked, the joints to
/// `joints_out` (`[F, J, 3]`). The vertices go to the file a batch at a
/// time: they grow with the input's frames (100,000 frames of a
/// 10,000-vertex body are 12 GB) and need not fit in memory. Both files
/// appear together, complete, or not at all.
pub fn pose_to_files(
    model: &BodyModel,
    params: &PoseParams,
    args: &PoseConfig,
    out: &Path,
    joints_out: Option<&Path>,
) -> Result<()> {
    let (f, v, j) = (params.num_frames(), model.num_verts, model.num_joints);
    // Declared in this order so that they drop in the reverse: the device's
    // objects before the device.
    let ctx = (!args.cpu).then(|| Context::new(&args.ctx)).transpose()?;
    let mut skin = args.skin.clone();
    skin.normals = false;
    let skinner = ctx.as_ref().map(|c| Skinner::new(c, model, skin)).transpose()?;
    let gpu = ctx.as_ref().zip(skinner.as_ref());
    let subject = gpu.map(|(ctx, sk)| sk.subject(ctx, &params.betas)).transpose()?;
    let step = skinner.as_ref().map_or(64, |sk| sk.max_frames_per_batch());
    let mut joints = Vec::with_capacity(if joints_out.is_some() { f * j * 3 } else { 0 });
    // The batch's error, kept whole: the writer's closure can only return I/O errors.
    let mut failed: Option<Error> = None;
    let batches = |w: &mut std::io::BufWriter<std::fs::File>,
                   joints: &mut Vec<f32>,
                   failed: &mut Option<Error>|
     -> std::io::Result<()> {
        npy::write_npy_header(w, &[f, v, 3], npy::DType::F32)?;
        for start in (0..f).step_by(step) {
            let end = (start + step).min(f);
            let chunk = PoseParams {
                betas: params.betas.clone(),
                poses: params.poses[start..end].to_vec(),
                transl: params.transl[start..end].to_vec(),
            };
            let posed: Result<(Vec<f32>, Vec<f32>)> = match (gpu, &subject) {
                (Some((ctx, skinner)), Some(subject)) => (|| {
                    let posed = skinner.pose(ctx, subject, &chunk, args.profile)?;
                    for (pass, ms) in &posed.timings {
                        eprintln!("frames {start}..{end}: {pass} {ms:.3} ms");
                    }
                    // The joints cross back from the device only when asked for.
                    let pj = match joints_out {
                        Some(_) => posed.read_joints(ctx, j)?,
                        None => Vec::new(),
                    };
                    Ok((posed.read_verts(ctx, v)?, pj))
                })(),
                _ => {
                    let (pv, pj) = lbs::pose_batch(model, &chunk, args.skin.correctives);
                    Ok((
                        pv.iter().map(|&x| x as f32).collect(),
                        pj.iter().map(|&x| x as f32).collect(),
                    ))
                }
            };
            // The parameters are bounded (PoseParams::validate), so this
            // holds; it is checked because a NaN in a dataset is silent.
            let posed = posed.and_then(|(pv, pj)| match pv.iter().position(|x| !x.is_finite()) {
                Some(i) => Err(Error::Invalid(format!(
                    "frame {}: vertex {} is not finite; nothing was written",
                    start + i / (3 * v),
                    i / 3 % v
                ))),
                None => Ok((pv, pj)),
            });
            let (pv, pj) = match posed {
                Ok(x) => x,
                Err(e) => {
                    *failed = Some(e);
                    return Err(std::io::Error::other("posing failed"));
                }
            };
            npy::write_f32_values(w, &pv)?;
            if joints_out.is_some() {
                joints.extend(pj);
            }
        }
        Ok(())
    };
    crate::formats::all_or_nothing(|| {
        let written = atomic_write(out, |w| batches(w, &mut joints, &mut failed));
        if let Some(e) = failed.take() {
            return Err(e);
        }
        written?;
        if let Some(jo) = joints_out {
            write_f32_npy(jo, &[f, j, 3], &joints)?;
        }
        Ok(())
    })
}

/// Writes a float32 `.npy` atomically.
pub fn write_f32_npy(path: &Path, shape: &[usize], data: &[f32]) -> Result<()> {
    atomic_write(path, |w| npy::write_npy_f32(w, shape, data))
}
