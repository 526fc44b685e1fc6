//! Linear blend skinning on the CPU in f64: the reference the GPU passes are held
//! against, written independently of the shaders and following smplx's `lbs.py`.
//!
//! For a subject with shape β and a frame with axis-angle pose θ and translation t:
//!
//! 1. v_shaped = v_template + shapedirs · β
//! 2. J = J_regressor · v_shaped                (before pose correctives)
//! 3. R_j = rodrigues(θ_j); G_j = G_parent(j) · [R_j | J_j − J_parent(j)], G_0 = [R_0 | J_0]
//! 4. v_posed = v_shaped + posedirs · vec(R_j − I, j ≥ 1)   (if the model has posedirs)
//! 5. v = Σ_j w_vj (G_j · [I | −J_j]) · v_posed + t;  joints = translation(G_j) + t

use super::BodyModel;
use crate::{Error, Result};
use glam::{DMat3, DVec3};

/// Shape, pose and translation for a run of frames of one subject, as smplx takes them.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct PoseParams {
    /// Shape coefficients; fewer than the model has are padded with zeros (as smplx
    /// uses the first `num_betas` directions).
    pub betas: Vec<f64>,
    /// Axis-angle per frame and joint, root first: `[F][J][3]`.
    pub poses: Vec<Vec<[f64; 3]>>,
    /// Root translation per frame `[F][3]`, added to vertices and joints.
    pub transl: Vec<[f64; 3]>,
}

impl PoseParams {
    /// Number of frames.
    pub fn num_frames(&self) -> usize {
        self.poses.len()
    }

    /// Checks the parameters against a model: lengths, and every value finite.
    /// `what` names the source (a file) in the error.
    pub fn validate(&self, model: &BodyModel, what: &str) -> Result<()> {
        let err = |m: String| Error::Invalid(format!("{what}: {m}"));
        if self.betas.len() > model.num_betas {
            return Err(err(format!(
                "'betas' has {} values, the model has only {} shape directions",
                self.betas.len(),
                model.num_betas
            )));
        }
        if self.transl.len() != self.poses.len() {
            return Err(err(format!(
                "'poses' has {} frames but 'transl' has {}; expected one translation per frame",
                self.poses.len(),
                self.transl.len()
            )));
        }
        for (f, p) in self.poses.iter().enumerate() {
            if p.len() != model.num_joints {
                return Err(err(format!(
                    "'poses[{f}]' has {} joints, expected {} (root first, axis-angle [J][3])",
                    p.len(),
                    model.num_joints
                )));
            }
        }
        if let Some(i) = self.betas.iter().position(|&b| !beta_ok(b)) {
            return Err(err(format!("'betas[{i}]' is {}; {BETA_RANGE}", self.betas[i])));
        }
        for (f, p) in self.poses.iter().enumerate() {
            if let Some(j) = p.iter().position(|a| !a.iter().all(|&x| angle_ok(x))) {
                let name = model
                    .joint_names
                    .as_ref()
                    .map_or(String::new(), |n| format!(" (joint {})", n[j]));
                return Err(err(format!("'poses[{f}][{j}]'{name} is {:?}; {ANGLE_RANGE}", p[j])));
            }
            if !self.transl[f].iter().all(|&x| transl_ok(x)) {
                return Err(err(format!("'transl[{f}]' is {:?}; {TRANSL_RANGE}", self.transl[f])));
            }
        }
        Ok(())
    }

    /// Betas padded with zeros to the model's S.
    pub fn betas_padded(&self, model: &BodyModel) -> Vec<f64> {
        let mut b = self.betas.clone();
        b.resize(model.num_betas, 0.0);
        b
    }
}

/// Shape coefficients are standard deviations of the shape space: far
/// beyond a few the mesh is no body, and beyond this its vertices leave f32.
pub const MAX_BETA: f64 = 1e3;
/// Axis-angle components are wrapped to one turn before skinning; past this
/// their norm overflows f64.
pub const MAX_ANGLE_RAD: f64 = 1e100;
/// A root translation past this (m) leaves f32 precision for the mesh.
pub const MAX_TRANSL_M: f64 = 1e6;
/// What [`MAX_BETA`] allows, for messages.
pub const BETA_RANGE: &str = "shape coefficients must be finite and within ±1000";
/// What [`MAX_ANGLE_RAD`] allows, for messages.
pub const ANGLE_RANGE: &str = "axis-angle components must be finite and within ±1e100 rad";
/// What [`MAX_TRANSL_M`] allows, for messages.
pub const TRANSL_RANGE: &str = "translations must be finite and within ±1e6 m";

/// Whether a shape coefficient gives a finite body.
pub fn beta_ok(x: f64) -> bool {
    x.abs() <= MAX_BETA
}

/// Whether an axis-angle component gives a finite rotation.
pub fn angle_ok(x: f64) -> bool {
    x.abs() <= MAX_ANGLE_RAD
}

/// Whether a translation component keeps the mesh finite in f32.
pub fn transl_ok(x: f64) -> bool {
    x.abs() <= MAX_TRANSL_M
}

/// Rodrigues' formula, with a Taylor expansion near zero so tiny angles are exact.
pub fn rodrigues(r: [f64; 3]) -> DMat3 {
    let r = DVec3::from(r);
    let th = r.length();
    let k = DMat3::from_cols(
        DVec3::new(0.0, r.z, -r.y),
        DVec3::new(-r.z, 0.0, r.x),
        DVec3::new(r.y, -r.x, 0.0),
    );
    let (a, b) = if th < 1e-6 {
        (1.0 - th * th / 6.0, 0.5 - th * th / 24.0)
    } else {
        (th.sin() / th, (1.0 - th.cos()) / (th * th))
    };
    DMat3::IDENTITY + k * a + (k * k) * b
}

/// Step 1: the shaped template `[V*3]`.
pub fn shape(model: &BodyModel, betas: &[f64]) -> Vec<f64> {
    let s = model.num_betas;
    let mut out = model.v_template.clone();
    for (i, o) in out.iter_mut().enumerate() {
        let row = &model.shapedirs[i * s..(i + 1) * s];
        *o += row.iter().zip(betas).map(|(d, b)| d * b).sum::<f64>();
    }
    out
}

/// Step 2: rest joints `[J]` regressed from a shaped template.
pub fn regress_joints(model: &BodyModel, v_shaped: &[f64]) -> Vec<DVec3> {
    let v = model.num_verts;
    (0..model.num_joints)
        .map(|j| {
            let row = &model.j_regressor[j * v..(j + 1) * v];
            let mut acc = DVec3::ZERO;
            for (i, &w) in row.iter().enumerate() {
                if w != 0.0 {
                    acc += w * DVec3::new(v_shaped[3 * i], v_shaped[3 * i + 1], v_shaped[3 * i + 2]);
                }
            }
            acc
        })
        .collect()
}

/// A subject after steps 1–2: what every frame of it starts from.
pub struct Shaped {
    /// v_shaped `[V*3]`.
    pub verts: Vec<f64>,
    /// Rest joints `[J]`.
    pub joints: Vec<DVec3>,
}

impl Shaped {
    /// Steps 1–2 for shape coefficients `betas` (padded to the model's S).
    pub fn new(model: &BodyModel, betas: &[f64]) -> Shaped {
        let verts = shape(model, betas);
        let joints = regress_joints(model, &verts);
        Shaped { verts, joints }
    }
}

/// Steps 3–5 for one frame: writes vertices `[V*3]` and joints `[J*3]`.
pub fn pose_frame(
    model: &BodyModel,
    subject: &Shaped,
    pose: &[[f64; 3]],
    transl: [f64; 3],
    correctives: bool,
    verts_out: &mut [f64],
    joints_out: &mut [f64],
) {
    let (v_shaped, joints_rest) = (&subject.verts, &subject.joints);
    let nj = model.num_joints;
    let t = DVec3::from(transl);
    let rots: Vec<DMat3> = pose.iter().map(|&r| rodrigues(r)).collect();
    let mut g_rot = vec![DMat3::IDENTITY; nj];
    let mut g_tr = vec![DVec3::ZERO; nj];
    for j in 0..nj {
        match model.parents[j] {
            None => {
                g_rot[j] = rots[j];
                g_tr[j] = joints_rest[j];
            }
            Some(p) => {
                g_rot[j] = g_rot[p] * rots[j];
                g_tr[j] = g_rot[p] * (joints_rest[j] - joints_rest[p]) + g_tr[p];
            }
        }
        let jt = g_tr[j] + t;
        joints_out[3 * j..3 * j + 3].copy_from_slice(&jt.to_array());
    }
    // A_j maps a rest-pose point to its posed position under joint j alone.
    let a_tr: Vec<DVec3> = (0..nj).map(|j| g_tr[j] - g_rot[j] * joints_rest[j]).collect();
    let feat: Option<Vec<f64>> = match (&model.posedirs, correctives) {
        (Some(_), true) => {
            let mut f = Vec::with_capacity(9 * (nj - 1));
            for r in &rots[1..] {
                let d = *r - DMat3::IDENTITY;
                for row in 0..3 {
                    for col in 0..3 {
                        f.push(d.col(col)[row]);
                    }
                }
            }
            Some(f)
        }
        _ => None,
    };
    let p = 9 * (nj - 1);
    for v in 0..model.num_verts {
        let mut x = DVec3::new(v_shaped[3 * v], v_shaped[3 * v + 1], v_shaped[3 * v + 2]);
        if let (Some(f), Some(pd)) = (&feat, &model.posedirs) {
            for c in 0..3 {
                let row = &pd[(3 * v + c) * p..(3 * v + c + 1) * p];
                x[c] += row.iter().zip(f).map(|(a, b)| a * b).sum::<f64>();
            }
        }
        let mut out = DVec3::ZERO;
        let wrow = &model.weights[v * nj..(v + 1) * nj];
        let mut m = DMat3::ZERO;
        let mut tr = DVec3::ZERO;
        for (j, &w) in wrow.iter().enumerate() {
            if w != 0.0 {
                m += g_rot[j] * w;
                tr += a_tr[j] * w;
            }
        }
        out += m * x + tr + t;
        verts_out[3 * v..3 * v + 3].copy_from_slice(&out.to_array());
    }
}

/// The whole batch: vertices `[F*V*3]` and joints `[F*J*3]`.
pub fn pose_batch(model: &BodyModel, params: &PoseParams, correctives: bool) -> (Vec<f64>, Vec<f64>) {
    let subject = Shaped::new(model, &params.betas_padded(model));
    let (v, j, f) = (model.num_verts, model.num_joints, params.num_frames());
    let mut verts = vec![0.0; f * v * 3];
    let mut joints = vec![0.0; f * j * 3];
    for i in 0..f {
        pose_frame(
            model,
            &subject,
            &params.poses[i],
            params.transl[i],
            correctives,
            &mut verts[i * v * 3..(i + 1) * v * 3],
            &mut joints[i * j * 3..(i + 1) * j * 3],
        );
    }
    (verts, joints)
}

/// Area-weighted vertex normals of one posed mesh `[V*3]`.
pub fn vertex_normals(verts: &[f64], faces: &[u32]) -> Vec<f64> {
    let mut n = vec![DVec3::ZERO; verts.len() / 3];
    let p = |i: u32| {
        DVec3::new(
            verts[3 * i as usize],
            verts[3 * i as usize + 1],
            verts[3 * i as usize + 2],
        )
    };
    for t in faces.chunks_exact(3) {
        let c = (p(t[1]) - p(t[0])).cross(p(t[2]) - p(t[0]));
        for &i in t {
            n[i as usize] += c;
        }
    }
    n.iter()
        .flat_map(|x| {
            let l = x.length();
            if l > 0.0 {
                (*x / l).to_array()
            } else {
                [0.0, 1.0, 0.0]
            }
        })
        .collect()
}
