//! Skinned points and their Jacobians, in f64: the CPU reference of the fit.
//!
//! The fit never skins the whole mesh. Each residual is a *point*: a blend of
//! influences `(x_i, j_i, w_i)` — a rest position, the joint that carries it
//! and a weight. A marker on the surface is the barycentric blend of a
//! triangle's three vertices, each with its skin weights, so its influences
//! are the corners' rest positions with weight `bary · skin`; a joint centre
//! (plus an offset in its rest frame) is one influence of weight 1. Then
//!
//! ```text
//! R_j = R_parent(j) · rodrigues(θ_j)          c_j = c_parent(j) + R_parent(j) (J_j − J_parent(j))
//! y_i = R_(j_i) (x_i − J_(j_i)) + c_(j_i)     p   = Σ_i w_i y_i + t
//! ```
//!
//! [`Influence::x`] stores `x_i − J_(j_i)`. Both `x_i` and `J` are linear in
//! the shape coefficients β and `p` is linear in them for fixed θ, so
//! `∂p/∂β_s` is the same expression evaluated on shape direction s (with
//! t = 0): no separate derivative code.
//!
//! ```text
//! ```
//!
//! and the derivatives (exact, no finite differences):
//!
//! ```text
//! ∂p/∂t      = I
//! ∂p/∂θ_k,a  = Σ_{i : k ∈ anc*(j_i)} w_i · α_k,a × (y_i − c_k),   α_k,a = R_parent(k) · J_l(θ_k) e_a
//! ```
//!
//! where `J_l` is the left Jacobian of SO(3): `exp(θ + δ) ≈ exp([J_l(θ) δ]×) exp(θ)`,
//! so a change of θ_k turns everything below joint k about c_k by `α · δ`.
//! The glsl/fit_normals.comp pass evaluates the same expressions in f32.

use crate::body::lbs::rodrigues;
use glam::{DMat3, DVec3};

/// One influence of a point: rest position, joint, weight.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Influence {
    /// Rest position of the vertex (or joint centre plus offset), shaped,
    /// minus the rest position of `joint`: posing then needs no rest joints.
    pub x: DVec3,
    /// The joint whose transform carries it.
    pub joint: usize,
    /// Barycentric weight times skin weight.
    pub w: f64,
}

/// The skeleton part of a body model that the points need.
#[derive(Debug, Clone)]
pub struct Tree {
    /// Parent per joint (root first).
    pub parents: Vec<Option<usize>>,
    /// Bit k of `anc[j]` is set when k is j or an ancestor of j.
    pub anc: Vec<u64>,
}

impl Tree {
    /// Ancestor masks for a tree of at most 64 joints (SMPL-X has 55).
    pub fn new(parents: &[Option<usize>]) -> crate::Result<Tree> {
        if parents.len() > 64 {
            return Err(crate::Error::Invalid(format!(
                "the body has {} joints; the fit supports at most 64",
                parents.len()
            )));
        }
        let mut anc = vec![0u64; parents.len()];
        for j in 0..parents.len() {
            anc[j] = (1u64 << j) | parents[j].map_or(0, |p| anc[p]);
        }
        Ok(Tree {
            parents: parents.to_vec(),
            anc,
        })
    }

    /// Number of joints.
    pub fn len(&self) -> usize {
        self.parents.len()
    }

    /// True for a tree without joints.
    pub fn is_empty(&self) -> bool {
        self.parents.is_empty()
    }
}

/// The left Jacobian of SO(3) at axis-angle `r`.
pub fn left_jacobian(r: DVec3) -> DMat3 {
    let th2 = r.length_squared();
    let k = DMat3::from_cols(
        DVec3::new(0.0, r.z, -r.y),
        DVec3::new(-r.z, 0.0, r.x),
        DVec3::new(r.y, -r.x, 0.0),
    );
    let (a, b) = if th2 < 1e-8 {
        (0.5 - th2 / 24.0, 1.0 / 6.0 - th2 / 120.0)
    } else {
        let th = th2.sqrt();
        ((1.0 - th.cos()) / th2, (th - th.sin()) / (th2 * th))
    };
    DMat3::IDENTITY + k * a + (k * k) * b
}

/// Forward kinematics of the body's joints for one frame.
#[derive(Debug, Clone)]
pub struct JointFrames {
    /// World rotation per joint.
    pub rot: Vec<DMat3>,
    /// World joint centre per joint (translation not included).
    pub centre: Vec<DVec3>,
    /// `α_k,a` as the columns of one matrix per joint.
    pub axes: Vec<DMat3>,
}

/// FK for pose `theta` (`[J]` axis-angle) on rest joints `rest`.
pub fn joint_frames(tree: &Tree, rest: &[DVec3], theta: &[DVec3]) -> JointFrames {
    let n = tree.len();
    let mut rot = vec![DMat3::IDENTITY; n];
    let mut centre = vec![DVec3::ZERO; n];
    let mut axes = vec![DMat3::IDENTITY; n];
    for j in 0..n {
        let local = rodrigues(theta[j].to_array());
        let jl = left_jacobian(theta[j]);
        match tree.parents[j] {
            None => {
                rot[j] = local;
                centre[j] = rest[j];
                axes[j] = jl;
            }
            Some(p) => {
                rot[j] = rot[p] * local;
                centre[j] = centre[p] + rot[p] * (rest[j] - rest[p]);
                axes[j] = rot[p] * jl;
            }
        }
    }
    JointFrames { rot, centre, axes }
}

/// Which parameters a frame has: translation, then 3 per free joint.
#[derive(Debug, Clone, PartialEq)]
pub struct Columns {
    /// Column of each joint's first angle, `None` for a held joint.
    pub of_joint: Vec<Option<usize>>,
    /// The free joints in column order.
    pub free: Vec<usize>,
}

impl Columns {
    /// Translation first, then the free joints in joint order.
    pub fn new(num_joints: usize, free: &[bool]) -> Columns {
        let mut of_joint = vec![None; num_joints];
        let mut list = Vec::new();
        for j in 0..num_joints {
            if free[j] {
                of_joint[j] = Some(3 + 3 * list.len());
                list.push(j);
            }
        }
        Columns { of_joint, free: list }
    }

    /// Parameters per frame.
    pub fn len(&self) -> usize {
        3 + 3 * self.free.len()
    }

    /// Never empty: translation is always a parameter.
    pub fn is_empty(&self) -> bool {
        false
    }

    /// The full pose `[J]` and translation from frame parameters `x`, with
    /// held joints taken from `held`.
    pub fn unpack(&self, x: &[f64], held: &[DVec3]) -> (Vec<DVec3>, DVec3) {
        let mut theta = held.to_vec();
        for (i, &j) in self.free.iter().enumerate() {
            theta[j] = DVec3::new(x[3 + 3 * i], x[4 + 3 * i], x[5 + 3 * i]);
        }
        (theta, DVec3::new(x[0], x[1], x[2]))
    }

    /// Frame parameters from a full pose and translation.
    pub fn pack(&self, theta: &[DVec3], t: DVec3) -> Vec<f64> {
        let mut x = Vec::with_capacity(self.len());
        x.extend(t.to_array());
        for &j in &self.free {
            x.extend(theta[j].to_array());
        }
        x
    }
}

/// Posed positions of `points` and, with `cols`, their Jacobian
/// (row-major, `3P × cols.len()`).
pub fn posed_points(
    tree: &Tree,
    fr: &JointFrames,
    points: &[Vec<Influence>],
    t: DVec3,
    cols: Option<&Columns>,
) -> (Vec<DVec3>, Vec<f64>) {
    let n = cols.map_or(0, |c| c.len());
    let mut out = Vec::with_capacity(points.len());
    let mut jac = vec![0.0; 3 * points.len() * n];
    for (pi, pt) in points.iter().enumerate() {
        let mut p = t;
        for inf in pt {
            let j = inf.joint;
            let y = fr.rot[j] * inf.x + fr.centre[j];
            p += inf.w * y;
            if let Some(c) = cols {
                let mut anc = tree.anc[j];
                while anc != 0 {
                    let k = anc.trailing_zeros() as usize;
                    anc &= anc - 1;
                    let Some(col) = c.of_joint[k] else { continue };
                    let d = y - fr.centre[k];
                    for a in 0..3 {
                        let g = inf.w * fr.axes[k].col(a).cross(d);
                        for r in 0..3 {
                            jac[(3 * pi + r) * n + col + a] += g[r];
                        }
                    }
                }
            }
        }
        if cols.is_some() {
            for r in 0..3 {
                jac[(3 * pi + r) * n + r] = 1.0;
            }
        }
        out.push(p);
    }
    (out, jac)
}
