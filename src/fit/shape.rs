//! The shape fit on one standing frame: β together with that frame's pose,
//! so that the body's surface points and joints sit on the scaled
//! skeleton's markers and joint centres.
//!
//! Besides the point residuals, β is pulled towards the mean shape
//! (`λ_β β`, β in standard deviations) and the body's volume towards the
//! skeleton's mass over body density — the method's "BMI-like" term: the
//! markers fix lengths and bony widths but say little about girth, which the
//! mass does.

use super::layout::Resolved;
use super::points::{joint_frames, posed_points, Columns};
use crate::body::lbs::{regress_joints, Shaped};
use crate::body::BodyModel;
use crate::solve::{NormalEquations, NormalSource};
use crate::Result;
use glam::DVec3;

/// Whole-body density (kg/m³) for the mass term: Krzywicki & Chinn (1967)
/// measured 1.06 g/cm³ at residual lung volume; with the air of normal
/// breathing the body is close to water, so 1.01 is the usual figure.
pub const BODY_DENSITY: f64 = 1010.0;

/// The volume target of the shape fit.
#[derive(Debug, Clone)]
pub struct VolumeTerm {
    /// Target volume (m³).
    pub target: f64,
    /// Residual weight: metres of point error per unit relative volume error.
    pub weight: f64,
    /// Faces that count (not the skates).
    pub faces: Vec<[u32; 3]>,
}

/// The stature target of the shape fit: crown to soles of the rest mesh
/// (skates left out), because no marker of the method's set is on the head
/// and the shape would otherwise stretch the neck to reach the shoulders.
#[derive(Debug, Clone)]
pub struct StatureTerm {
    /// Target stature (m).
    pub target: f64,
    /// Residual weight (metres of point error per metre of stature error).
    pub weight: f64,
    /// Vertices that count (not the skates).
    pub verts: Vec<usize>,
}

/// Signed volume of a closed mesh and its gradient direction helper.
pub fn mesh_volume(verts: &[f64], faces: &[[u32; 3]]) -> f64 {
    let v = |i: u32| {
        DVec3::new(
            verts[3 * i as usize],
            verts[3 * i as usize + 1],
            verts[3 * i as usize + 2],
        )
    };
    faces.iter().map(|t| v(t[0]).dot(v(t[1]).cross(v(t[2])))).sum::<f64>() / 6.0
}

/// The static fit problem: parameters `[frame (cols), β (S)]`.
pub struct ShapeProblem<'a> {
    /// Body model.
    pub model: &'a BodyModel,
    /// Correspondences.
    pub res: &'a Resolved,
    /// Frame parameter layout.
    pub cols: Columns,
    /// Rotations of held joints.
    pub held: Vec<DVec3>,
    /// Target per point.
    pub targets: Vec<DVec3>,
    /// Weight per point (markers can be switched off for the first alignment).
    pub weights: Vec<f64>,
    /// λ_β.
    pub beta_prior: f64,
    /// λ_pose on non-root rotations (keeps redundant chains, like the
    /// three spine joints, from drifting apart).
    pub pose_prior: f64,
    /// The root joint.
    pub root: usize,
    /// The mass term.
    pub volume: Option<VolumeTerm>,
    /// The stature term.
    pub stature: Option<StatureTerm>,
    /// Shape directions `[S][V*3]` and their joints `[S][J]`.
    dirs: Vec<(Vec<f64>, Vec<DVec3>)>,
}

impl<'a> ShapeProblem<'a> {
    /// Sets up the problem; the shape directions are split out once.
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        model: &'a BodyModel,
        res: &'a Resolved,
        cols: Columns,
        targets: Vec<DVec3>,
        weights: Vec<f64>,
        beta_prior: f64,
        pose_prior: f64,
        volume: Option<VolumeTerm>,
    ) -> ShapeProblem<'a> {
        let s = model.num_betas;
        let dirs = (0..s)
            .map(|k| {
                let d: Vec<f64> = (0..model.num_verts * 3).map(|i| model.shapedirs[i * s + k]).collect();
                let dj = regress_joints(model, &d);
                (d, dj)
            })
            .collect();
        ShapeProblem {
            model,
            res,
            held: vec![DVec3::ZERO; model.num_joints],
            cols,
            targets,
            weights,
            beta_prior,
            pose_prior,
            root: model.parents.iter().position(|p| p.is_none()).unwrap_or(0),
            volume,
            stature: None,
            dirs,
        }
    }

    /// Residuals and Jacobian (row-major) at `x`.
    pub fn residuals(&self, x: &[f64], jacobian: bool) -> (Vec<f64>, Vec<f64>) {
        let n = self.cols.len();
        let s = self.model.num_betas;
        let nt = n + s;
        let betas = &x[n..];
        let subj = Shaped::new(self.model, betas);
        let pts = self.res.subject_points(&subj);
        let (theta, t) = self.cols.unpack(&x[..n], &self.held);
        let fr = joint_frames(&self.res.tree, &subj.joints, &theta);
        let (p, jf) = posed_points(&self.res.tree, &fr, &pts, t, jacobian.then_some(&self.cols));
        let np = p.len();
        let priored: Vec<usize> = (0..self.cols.free.len())
            .filter(|&i| self.cols.free[i] != self.root)
            .flat_map(|i| [3 + 3 * i, 4 + 3 * i, 5 + 3 * i])
            .collect();
        let rows =
            3 * np + s + usize::from(self.volume.is_some()) + usize::from(self.stature.is_some()) + priored.len();
        let mut r = Vec::with_capacity(rows);
        let mut jac = if jacobian { vec![0.0; rows * nt] } else { Vec::new() };
        for (i, (pi, ti)) in p.iter().zip(&self.targets).enumerate() {
            let w = self.weights[i];
            r.extend(((*pi - *ti) * w).to_array());
            if jacobian {
                for row in 0..3 {
                    let src = &jf[(3 * i + row) * n..(3 * i + row + 1) * n];
                    let dst = &mut jac[(3 * i + row) * nt..(3 * i + row) * nt + n];
                    for (d, v) in dst.iter_mut().zip(src) {
                        *d = w * v;
                    }
                }
            }
        }
        if jacobian {
            // p is linear in (rest vertices, rest joints) for fixed θ, so the
            // same posing applied to a shape direction is its derivative.
            for (k, (d, dj)) in self.dirs.iter().enumerate() {
                let frd = joint_frames(&self.res.tree, dj, &theta);
                let pd = self.res.influences(d, dj, false);
                let (dp, _) = posed_points(&self.res.tree, &frd, &pd, DVec3::ZERO, None);
                for (i, v) in dp.iter().enumerate() {
                    let w = self.weights[i];
                    for row in 0..3 {
                        jac[(3 * i + row) * nt + n + k] = w * v[row];
                    }
                }
            }
        }
        for k in 0..s {
            r.push(self.beta_prior * betas[k]);
            if jacobian {
                jac[(3 * np + k) * nt + n + k] = self.beta_prior;
            }
        }
        for (q, &c) in priored.iter().enumerate() {
            r.push(self.pose_prior * x[c]);
            if jacobian {
                jac[(3 * np + s + q) * nt + c] = self.pose_prior;
            }
        }
        if let Some(vt) = &self.volume {
            let vol = mesh_volume(&subj.verts, &vt.faces);
            r.push(vt.weight * (vol / vt.target - 1.0));
            if jacobian {
                let row = 3 * np + s + priored.len();
                let vx = |i: u32| {
                    DVec3::new(
                        subj.verts[3 * i as usize],
                        subj.verts[3 * i as usize + 1],
                        subj.verts[3 * i as usize + 2],
                    )
                };
                // ∂V/∂x_a = (x_b × x_c)/6 for each face (a, b, c) and its rotations.
                let mut grad = vec![DVec3::ZERO; self.model.num_verts];
                for f in &vt.faces {
                    let (a, b, c) = (vx(f[0]), vx(f[1]), vx(f[2]));
                    grad[f[0] as usize] += b.cross(c) / 6.0;
                    grad[f[1] as usize] += c.cross(a) / 6.0;
                    grad[f[2] as usize] += a.cross(b) / 6.0;
                }
                for (k, (d, _)) in self.dirs.iter().enumerate() {
                    let dv: f64 = grad
                        .iter()
                        .enumerate()
                        .map(|(i, g)| g.x * d[3 * i] + g.y * d[3 * i + 1] + g.z * d[3 * i + 2])
                        .sum();
                    jac[row * nt + n + k] = vt.weight * dv / vt.target;
                }
            }
        }
        if let Some(st) = &self.stature {
            let y = |v: usize| subj.verts[3 * v + 1];
            let top = st
                .verts
                .iter()
                .copied()
                .max_by(|&a, &b| y(a).total_cmp(&y(b)))
                .unwrap_or(0);
            let bottom = st
                .verts
                .iter()
                .copied()
                .min_by(|&a, &b| y(a).total_cmp(&y(b)))
                .unwrap_or(0);
            r.push(st.weight * (y(top) - y(bottom) - st.target));
            if jacobian {
                let row = 3 * np + s + priored.len() + usize::from(self.volume.is_some());
                for (k, (d, _)) in self.dirs.iter().enumerate() {
                    jac[row * nt + n + k] = st.weight * (d[3 * top + 1] - d[3 * bottom + 1]);
                }
            }
        }
        (r, jac)
    }
}

impl NormalSource for ShapeProblem<'_> {
    fn n_params(&self) -> usize {
        self.cols.len() + self.model.num_betas
    }

    fn cost(&mut self, x: &[f64]) -> Result<f64> {
        Ok(self.residuals(x, false).0.iter().map(|v| v * v).sum())
    }

    fn normal_equations(&mut self, x: &[f64]) -> Result<NormalEquations> {
        let (r, j) = self.residuals(x, true);
        let mut ne = NormalEquations::from_residuals(&r, &j, self.n_params());
        ne.symmetrize();
        Ok(ne)
    }
}
